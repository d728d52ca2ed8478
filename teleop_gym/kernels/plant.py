# One tick of the analytic plant, compiled: the physics of plants/analytic.py, written once.
"""One tick of one arm of :class:`teleop_gym.plants.analytic.AnalyticPlant`, in numba.

The model is the design document's section 4.3: a free step with the torques, constraint
rows for the joint stops (unilateral, ``erp = STOP_ERP``, no compliance) and the wall (Bullet's
soft contact: normal row with ``erp = k dt / (k dt + c)`` and compliance ``cfm``, friction row
bounded by ``mu P_n``), solved exactly as a small LCP, then semi-implicit Euler. ``arm_step``
is that tick for one arm; ``step_batch`` steps both arms of ``N`` environments in parallel
(``prange``), each with its own parameters.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

STOP_ERP = 0.2  # Bullet's default error reduction of joint-limit rows (btContactSolverInfo)
CONTACT_MARGIN = 0.02  # m, Bullet's contact breaking threshold: gaps below it make a row
_STOP, _NORMAL, _FRICTION = 0, 1, 2
SCRATCH = 30  # floats of workspace a tick needs (constraint rows, impulses, one arm's result)
_FREE, _STICK, _SLIP_POS, _SLIP_NEG = 0, 1, 2, 3
# the workspace of a tick: constraint rows G (4 x 2), their targets, cfm and kinds, the
# impulses, one arm's result (q1', q2', dq1', dq2', P_n, P_t)
_G, _TARGET, _CFM, _KINDS, _P, _OUT = 0, 8, 12, 16, 20, 24


@njit(cache=True)
def _try(K, b, m, active, n_active, fric, normal, mode, mu, P):
    """Solve the rows ``active`` (plus friction by ``mode``) as equalities, others at 0; False
    if singular. ``P`` (length ``m``) receives the impulses."""
    for i in range(m):
        P[i] = 0.0
    unknowns = np.empty(4, dtype=np.int64)
    n = 0
    for i in range(n_active):
        unknowns[n] = active[i]
        n += 1
    if mode == _STICK:
        unknowns[n] = fric
        n += 1
    if n == 0:
        return True
    sigma = 1.0 if mode == _SLIP_POS else -1.0
    A = np.empty((n, n))
    rhs = np.empty(n)
    for r in range(n):
        row = unknowns[r]
        rhs[r] = b[row]
        for c in range(n):
            A[r, c] = K[row, unknowns[c]]
            if (mode == _SLIP_POS or mode == _SLIP_NEG) and unknowns[c] == normal:
                A[r, c] += sigma * mu * K[row, fric]
    x = _gauss(A, rhs, n)
    if x is None:
        return False
    for r in range(n):
        P[unknowns[r]] = x[r]
    if mode == _SLIP_POS or mode == _SLIP_NEG:
        P[fric] = sigma * mu * P[normal]
    return True


@njit(cache=True)
def _gauss(A, b, n):
    """``A x = b`` by Gaussian elimination with partial pivoting (n <= 4); None if singular."""
    A = A.copy()
    x = b.copy()
    for col in range(n):
        pivot = col
        for r in range(col + 1, n):
            if abs(A[r, col]) > abs(A[pivot, col]):
                pivot = r
        if A[pivot, col] == 0.0:
            return None
        if pivot != col:
            for c in range(n):
                A[col, c], A[pivot, c] = A[pivot, c], A[col, c]
            x[col], x[pivot] = x[pivot], x[col]
        for r in range(col + 1, n):
            f = A[r, col] / A[col, col]
            for c in range(col, n):
                A[r, c] -= f * A[col, c]
            x[r] -= f * x[col]
    for r in range(n - 1, -1, -1):
        s = x[r]
        for c in range(r + 1, n):
            s -= A[r, c] * x[c]
        x[r] = s / A[r, r]
    return x


@njit(cache=True)
def _solve_general(G, target, cfm, kinds, m, i11, i12, i22, v1, v2, mu, P):
    """The impulses of ``m`` rows: ``w = (G M^-1 G^T + diag(cfm)) P - b``, stops and the
    normal unilateral, friction in its cone (stick or slip); every combination of active rows
    is tried, most first; the first consistent one is the solution (unique: K is positive
    definite and friction enters only through its cone)."""
    K = np.empty((m, m))
    b = np.empty(m)
    for r in range(m):
        b[r] = target[r] - (G[r, 0] * v1 + G[r, 1] * v2)
        a1 = i11 * G[r, 0] + i12 * G[r, 1]
        a2 = i12 * G[r, 0] + i22 * G[r, 1]
        for c in range(m):
            K[r, c] = G[c, 0] * a1 + G[c, 1] * a2
        K[r, r] += cfm[r]
    uni = np.empty(4, dtype=np.int64)
    n_uni = 0
    fric, normal = -1, -1
    for r in range(m):
        if kinds[r] == _FRICTION:
            fric = r
        else:
            uni[n_uni] = r
            n_uni += 1
            if kinds[r] == _NORMAL:
                normal = r
    big = 0.0
    for r in range(m):
        big = max(big, abs(b[r]))
    tol = 1e-12 * (1.0 + big)
    active = np.empty(4, dtype=np.int64)
    w = np.empty(m)
    for n_active in range(n_uni, -1, -1):
        for mask in range(1 << n_uni):  # subsets of n_active rows, in lexicographic order
            count = 0
            for i in range(n_uni):
                if mask & (1 << i):
                    count += 1
            if count != n_active:
                continue
            k = 0
            normal_active = False
            for i in range(n_uni):
                if mask & (1 << i):
                    active[k] = uni[i]
                    k += 1
                    if uni[i] == normal:
                        normal_active = True
            n_modes = 3 if fric >= 0 and normal_active else 1
            for mi in range(n_modes):
                mode = _FREE if n_modes == 1 else mi + 1
                if not _try(K, b, m, active, n_active, fric, normal, mode, mu, P):
                    continue
                for r in range(m):
                    s = -b[r]
                    for c in range(m):
                        s += K[r, c] * P[c]
                    w[r] = s
                ok = True
                for i in range(n_uni):
                    row = uni[i]
                    if mask & (1 << i):
                        ok = ok and P[row] >= -tol
                    else:
                        ok = ok and w[row] >= -tol
                if mode == _STICK:
                    ok = ok and abs(P[fric]) <= mu * P[normal] + tol
                elif mode == _SLIP_POS:
                    ok = ok and w[fric] <= tol
                elif mode == _SLIP_NEG:
                    ok = ok and -w[fric] <= tol
                if ok:
                    return
    for r in range(m):  # not reached for a positive-definite K
        P[r] = 0.0


@njit(cache=True)
def _a(g1, g2, h1, h2, i11, i12, i22):
    """``g M^-1 h^T``."""
    return g1 * (i11 * h1 + i12 * h2) + g2 * (i12 * h1 + i22 * h2)


@njit(cache=True)
def _solve_scalar(w, m, i11, i12, i22, v1, v2, mu):
    """:func:`_solve_general` for one stop row, or for the wall's normal and friction rows
    alone, in closed form (the same solution: stick if it is inside the cone, else slip on
    it, else no contact). Rows and impulses in the workspace ``w`` (:func:`arm_step`'s layout),
    read and written by index: no array views, so a tick counts no references."""
    g1, g2 = w[_G], w[_G + 1]
    b_g = w[_TARGET] - (g1 * v1 + g2 * v2)
    k_gg = _a(g1, g2, g1, g2, i11, i12, i22) + w[_CFM]
    if m == 1:
        w[_P] = max(0.0, b_g / k_gg)
        return
    h1, h2 = w[_G + 2], w[_G + 3]
    b_h = -(h1 * v1 + h2 * v2)
    k_gh = _a(g1, g2, h1, h2, i11, i12, i22)
    k_hh = _a(h1, h2, h1, h2, i11, i12, i22)
    det = k_gg * k_hh - k_gh * k_gh
    pn = (k_hh * b_g - k_gh * b_h) / det  # stick: both rows as equalities
    pt = (k_gg * b_h - k_gh * b_g) / det
    if pn >= 0.0 and abs(pt) <= mu * pn:
        w[_P], w[_P + 1] = pn, pt
        return
    for sigma in (1.0, -1.0):  # slip: P_t = sigma mu P_n, slip velocity against it
        pn = b_g / (k_gg + sigma * mu * k_gh)
        if pn >= 0.0 and sigma * ((k_gh * pn + k_hh * sigma * mu * pn) - b_h) <= 1e-12 * (
            1.0 + abs(b_h)
        ):
            w[_P], w[_P + 1] = pn, sigma * mu * pn
            return
    w[_P], w[_P + 1] = 0.0, 0.0  # separating: no impulse


@njit(cache=True, inline="always")
def tip_trig(q1, q2):
    """``sin q1, cos q1, sin(q1 + q2), cos(q1 + q2)``: what a 2-link arm's tip and Jacobian
    need (arm.forward_kinematics, arm.jacobian), computed once by each caller and shared."""
    q12 = q1 + q2
    return math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12)


@njit(cache=True, error_model="numpy", inline="always")
def tip_jacobian(l1, l2, q1, q2):
    """The tip ``(x, y)`` and Jacobian ``j11, j12, j21, j22`` of a 2-link arm (arm.py's
    forward_kinematics and jacobian, in the same operations)."""
    s1, c1, s12, c12 = tip_trig(q1, q2)
    return tip_jacobian_trig(l1, l2, s1, c1, s12, c12)


@njit(cache=True, error_model="numpy", inline="always")
def tip_jacobian_trig(l1, l2, s1, c1, s12, c12):
    """:func:`tip_jacobian` from the sines and cosines of ``q1`` and ``q1 + q2``."""
    x = l1 * c1 + l2 * c12
    y = l1 * s1 + l2 * s12
    return x, y, -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12


@njit(cache=True)
def arm_step(th1, th2, th3, q1, q2, w1, w2, tau1, tau2, dt, lo1, hi1, lo2, hi2, wall, l1, l2,
             n1, n2, wall_distance, tip_radius, erp, cfm, mu, s1, c1, s2, c2, s12, c12,
             w):  # fmt: skip
    """One tick of one arm into the workspace ``w`` (:data:`SCRATCH` floats, so that a tick
    allocates nothing): its constraint rows (``_G`` (4, 2) row by row, ``_TARGET``, ``_CFM``,
    ``_KINDS``), impulses ``_P`` and the result ``w[_OUT : _OUT + 6] = q1', q2', dq1', dq2',
    P_n, P_t`` (the wall's normal and friction impulses, N s; zero without ``wall`` or
    contact). Scalar indexing only: a view of ``w`` would count a reference (an atomic
    operation) each time it is made, about a third of the batched tick's cost when each tick
    made dozens; the rare general solve makes its views. ``s1, c1, s2, c2, s12, c12``: the
    sines and cosines of ``q1``, ``q2`` and ``q1 + q2`` (the first and last pair, from
    :func:`tip_trig`, read only with ``wall``), computed once a tick by the caller, which
    shares them."""
    m11 = th1 + 2.0 * th2 * c2
    m12 = th3 + th2 * c2
    h = th2 * s2  # C dq = h [-(2 w1 w2 + w2^2), w1^2]
    b1 = tau1 + h * (2.0 * w1 * w2 + w2 * w2)
    b2 = tau2 - h * w1 * w1
    det = m11 * th3 - m12 * m12
    v1 = w1 + dt * (th3 * b1 - m12 * b2) / det
    v2 = w2 + dt * (m11 * b2 - m12 * b1) / det
    for i in range(24):
        w[i] = 0.0
    m = 0
    for joint in range(2):  # a stop row per joint at or past a limit: it may only push back
        value, lo, hi = (q1, lo1, hi1) if joint == 0 else (q2, lo2, hi2)
        if value >= hi:
            w[_G + 2 * m + joint], w[_TARGET + m] = -1.0, STOP_ERP * (value - hi) / dt
            w[_KINDS + m] = _STOP
            m += 1
        elif value <= lo:
            w[_G + 2 * m + joint], w[_TARGET + m] = 1.0, STOP_ERP * (lo - value) / dt
            w[_KINDS + m] = _STOP
            m += 1
    has_wall = False
    if wall:
        x = l1 * c1 + l2 * c12
        y = l1 * s1 + l2 * s12
        pen = (n1 * x + n2 * y) + tip_radius - wall_distance
        if pen > -CONTACT_MARGIN:
            has_wall = True
            # penetrating: push out at erp * depth per tick; within the margin: a speculative
            # row that lets the tip close the gap in this tick but not pass the surface
            tgt = erp * pen / dt if pen >= 0.0 else pen / dt
            j11, j12 = -l1 * s1 - l2 * s12, -l2 * s12
            j21, j22 = l1 * c1 + l2 * c12, l2 * c12
            w[_G + 2 * m], w[_G + 2 * m + 1] = -(n1 * j11 + n2 * j21), -(n1 * j12 + n2 * j22)
            w[_TARGET + m], w[_CFM + m], w[_KINDS + m] = tgt, cfm, _NORMAL
            m += 1
            # slip of the surface point in contact along t = (-n2, n1)
            w[_G + 2 * m] = (-n2 * j11 + n1 * j21) + tip_radius
            w[_G + 2 * m + 1] = (-n2 * j12 + n1 * j22) + tip_radius
            w[_KINDS + m] = _FRICTION
            m += 1
    pn = 0.0
    pt = 0.0
    if m > 0:
        i11, i12, i22 = th3 / det, -m12 / det, m11 / det  # M^-1
        if m == 1 and w[_KINDS] == _STOP or m == 2 and w[_KINDS] == _NORMAL:
            _solve_scalar(w, m, i11, i12, i22, v1, v2, mu)  # the usual cases
        else:
            G = w[_G : _G + 8].reshape((4, 2))
            _solve_general(G, w[_TARGET : _TARGET + 4], w[_CFM : _CFM + 4],
                           w[_KINDS : _KINDS + 4], m, i11, i12, i22, v1, v2, mu,
                           w[_P : _P + 4])  # fmt: skip
        f1 = w[_G] * w[_P]
        f2 = w[_G + 1] * w[_P]
        for r in range(1, m):
            f1 += w[_G + 2 * r] * w[_P + r]
            f2 += w[_G + 2 * r + 1] * w[_P + r]
        v1 += i11 * f1 + i12 * f2
        v2 += i12 * f1 + i22 * f2
        if has_wall:
            pn, pt = w[_P + m - 2], w[_P + m - 1]
    w[_OUT] = q1 + dt * v1
    w[_OUT + 1] = q2 + dt * v2
    w[_OUT + 2] = v1
    w[_OUT + 3] = v2
    w[_OUT + 4] = pn
    w[_OUT + 5] = pt


@njit(cache=True)
def step_env(s, tau, theta_m, theta_s, limits, dt, wall, geometry, contact, force, scratch):
    """Both arms of one environment, one tick (the per-env plant calls this directly).

    ``s`` (8,): ``q_m, dq_m, q_s, dq_s``, updated in place; ``tau`` (4,): ``tau_m + tau_op,
    tau_s`` (N m); ``theta_m``, ``theta_s`` (3,); ``limits`` (4,): the joint stops ``lo1, hi1,
    lo2, hi2`` (rad); ``wall``: whether the wall exists; ``geometry`` (6,): the slave's ``l1,
    l2`` (m), the wall normal ``n1, n2``, its distance and the tip radius (m); ``contact`` (3,):
    ``erp, cfm, mu`` of the wall; ``force`` (3,): written, the wall's force on the tip (N,
    world frame, x and y) and the friction moment about the tip centre (N m); ``scratch``: a
    float workspace of at least :data:`SCRATCH` entries. :func:`step_rows` on these arrays.
    """
    g = geometry
    step_rows(s, 0, force, 0, tau[0], tau[1], tau[2], tau[3], theta_m[0], theta_m[1],
              theta_m[2], theta_s[0], theta_s[1], theta_s[2], limits[0], limits[1], limits[2],
              limits[3], dt, wall, g[0], g[1], g[2], g[3], g[4], g[5], contact[0], contact[1],
              contact[2], scratch)  # fmt: skip


@njit(cache=True)
def step_rows(s, so, force, fo, t1, t2, t3, t4, tm1, tm2, tm3, ts1, ts2, ts3, lo1, hi1, lo2,
              hi2, dt, wall, l1, l2, n1, n2, wall_distance, tip_radius, erp, cfm, mu,
              w):  # fmt: skip
    """:func:`step_env` with the state at ``s[so : so + 8]``, the wall's wrench written at
    ``force[fo : fo + 3]`` and every parameter a scalar, making no array view."""
    qs1, qs2 = s[so + 4], s[so + 5]
    s1 = c1 = s12 = c12 = 0.0
    if wall:
        s1, c1, s12, c12 = tip_trig(qs1, qs2)
    step_rows_trig(s, so, force, fo, t1, t2, t3, t4, tm1, tm2, tm3, ts1, ts2, ts3, lo1, hi1,
                   lo2, hi2, dt, wall, l1, l2, n1, n2, wall_distance, tip_radius, erp, cfm, mu,
                   math.sin(s[so + 1]), math.cos(s[so + 1]), s1, c1, math.sin(qs2),
                   math.cos(qs2), s12, c12, w)  # fmt: skip


@njit(cache=True)
def step_rows_trig(s, so, force, fo, t1, t2, t3, t4, tm1, tm2, tm3, ts1, ts2, ts3, lo1, hi1,
                   lo2, hi2, dt, wall, l1, l2, n1, n2, wall_distance, tip_radius, erp, cfm, mu,
                   sm2, cm2, s1, c1, s2, c2, s12, c12, w):  # fmt: skip
    """:func:`step_rows` with the sines and cosines of the state's angles given (the batched
    tick's, ``kernels.loop.W_TRIG``): the master's ``q2`` (``sm2, cm2``), the slave's ``q1``,
    ``q2`` and ``q1 + q2`` (the first and last pair read only with ``wall``)."""
    arm_step(tm1, tm2, tm3, s[so], s[so + 1], s[so + 2], s[so + 3], t1, t2, dt, lo1, hi1, lo2,
             hi2, False, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sm2, cm2, 0.0,
             0.0, w)  # fmt: skip
    for i in range(4):
        s[so + i] = w[_OUT + i]
    arm_step(ts1, ts2, ts3, s[so + 4], s[so + 5], s[so + 6], s[so + 7], t3, t4, dt, lo1, hi1,
             lo2, hi2, wall, l1, l2, n1, n2, wall_distance, tip_radius, erp, cfm, mu, s1, c1, s2,
             c2, s12, c12, w)  # fmt: skip
    for i in range(4):
        s[so + 4 + i] = w[_OUT + i]
    pn, pt = w[_OUT + 4], w[_OUT + 5]
    if pn != 0.0 or pt != 0.0:
        force[fo] = (-n1 * pn - n2 * pt) / dt  # -n Pn + t Pt, t = (-n2, n1)
        force[fo + 1] = (-n2 * pn + n1 * pt) / dt
        force[fo + 2] = tip_radius * pt / dt  # r (n x f), about the tip centre
    else:
        force[fo] = 0.0
        force[fo + 1] = 0.0
        force[fo + 2] = 0.0


@njit(cache=True, parallel=True)
def step_batch(state, tau, theta_m, theta_s, limits, dt, wall, geometry, contact, force):
    """:func:`step_env` for ``N`` environments in parallel (``prange``), each with its own
    parameters: ``state`` (N, 8), ``tau`` (N, 4), ``theta_m``, ``theta_s`` (N, 3), ``wall``
    (N,) bool, ``geometry`` (N, 6), ``contact`` (N, 3), ``force`` (N, 3); ``limits`` (4,)."""
    for e in prange(state.shape[0]):
        scratch = np.empty(SCRATCH)
        step_env(state[e], tau[e], theta_m[e], theta_s[e], limits, dt, wall[e], geometry[e],
                 contact[e], force[e], scratch)  # fmt: skip
