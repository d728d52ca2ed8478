# The scripted operator's tick, compiled: references, impedance torque, saturation, noise; once.
"""One tick of the scripted operator (:class:`teleop_gym.operator.ImpedanceOperator`), in numba.

The operator's row is three blocks and a table, laid out here and nowhere else: the float
parameters (``OPF_*``), the int parameters (``OPI_*``), the int state (``OST_*``) and the noise
table (``NOISE_W`` columns a sinusoid). :class:`~teleop_gym.operator.ImpedanceOperator` owns a
row of its own and calls :func:`operator_torque` (a batch of one); the batched engine keeps
the blocks in its env rows (``kernels.loop``'s ``P_OP``, ``Q_OP``, ``I_OP``), filled by the
operator itself (``ImpedanceOperator.write_row``), and calls :func:`torque` per env. The
references :class:`~teleop_gym.operator.Hold`, :class:`~teleop_gym.operator.Sinusoid` and
:class:`~teleop_gym.operator.MinJerk` are :func:`component` of their parameter rows, which a
``Piecewise`` of them (:func:`reference`) and their own ``__call__`` (:func:`evaluate`) run.
"""

from __future__ import annotations

import math

from numba import njit

from .plant import tip_jacobian

HOLD, SINE_REF, MINJERK = 0, 1, 2  # reference kinds
SEG_W = 8  # a two-component reference's parameters: Hold value (2); Sinusoid center,
# amplitude, omega, phase (2 each); MinJerk start (2), goal (2), t0, duration
SEGMENTS, PHASES = 4, 8  # the segments a row holds; the phases the engine's rows hold
# float parameters: K, B (2x2 row by row), tau_max, noise gain, the master's link lengths,
# each segment's start time and parameters, each phase's start time (as many as it has)
OPF_K, OPF_B, OPF_TMAX, OPF_NGAIN, OPF_L, OPF_SEG_START = 0, 4, 8, 10, 12, 14
OPF_SEG = OPF_SEG_START + SEGMENTS
OPF_PH_START = OPF_SEG + SEG_W * SEGMENTS
OPF_W = OPF_PH_START + PHASES  # the engine's block
# int parameters: on, task space, noise on, noise terms, each segment's kind, the segment
# count (0: the caller gives the reference), the phase count, each phase's release flag
OPI_ON, OPI_SPACE, OPI_NOISE_ON, OPI_NOISE_N, OPI_SEG_KIND = 0, 1, 2, 3, 4
OPI_N_SEG = OPI_SEG_KIND + SEGMENTS
OPI_N_PH = OPI_N_SEG + 1
OPI_PH_RELEASE = OPI_N_PH + 1
OPI_W = OPI_PH_RELEASE + PHASES  # the engine's block
# int state: calls outside a release, saturated calls, the last call saturated, the tick
# whose sinusoids the noise table's N_SC columns hold (-1: none)
OST_ACTIVE, OST_SATURATED, OST_LAST, OST_NOISE_K, OST_W = 0, 1, 2, 3, 4
# noise table (n, NOISE_W): omega, phase per joint; one tick's rotation (cos, sin of omega dt
# per joint); the sinusoids' sin and cos per joint at tick OST_NOISE_K
N_OMEGA, N_PHASE, N_ROT, N_SC, NOISE_W = 0, 2, 4, 8, 12
NOISE_ANCHOR = 64  # ticks between the noise's exact sin/cos (the rotations in between)


@njit(cache=True, error_model="numpy", inline="always")
def component(kind, p, o, n, i, t):
    """Value and rate of component ``i`` of an ``n``-component reference of ``kind`` whose
    parameters are ``p[o:]`` (Hold: value (n); Sinusoid: center, amplitude, omega, phase (n
    each); MinJerk: start (n), goal (n), t0, duration), at ``t`` s."""
    if kind == HOLD:
        return p[o + i], 0.0
    if kind == SINE_REF:  # center + amplitude sin(omega t + phase)
        a = p[o + 2 * n + i] * t + p[o + 3 * n + i]
        return p[o + i] + p[o + n + i] * math.sin(a), p[o + n + i] * p[o + 2 * n + i] * math.cos(a)
    # MINJERK: start + (goal - start) (10 s^3 - 15 s^4 + 6 s^5), s = (t - t0) / duration in [0, 1]
    duration = p[o + 2 * n + 1]
    s = min(max((t - p[o + 2 * n]) / duration, 0.0), 1.0)
    pp = s**3 * (10.0 + s * (-15.0 + 6.0 * s))
    dp = 30.0 * s**2 * (1.0 - s) ** 2 / duration
    d = p[o + n + i] - p[o + i]
    return p[o + i] + d * pp, d * dp


@njit(cache=True, error_model="numpy")
def evaluate(kind, p, n, t, value, rate):
    """A reference's ``value`` and ``rate`` (n) at ``t`` (the references' ``__call__``)."""
    for i in range(n):
        value[i], rate[i] = component(kind, p, 0, n, i, t)


@njit(cache=True, error_model="numpy", inline="always")
def reference(pf, po, pi, io, t):
    """The row's reference value (2) and rate (2) at ``t``: the segment with the latest start
    ``<= t`` (the first before every start)."""
    index = 0
    for i in range(pi[io + OPI_N_SEG]):
        if t >= pf[po + OPF_SEG_START + i]:
            index = i
    kind = pi[io + OPI_SEG_KIND + index]
    o = po + OPF_SEG + SEG_W * index
    r0, r2 = component(kind, pf, o, 2, 0, t)
    r1, r3 = component(kind, pf, o, 2, 1, t)
    return r0, r1, r2, r3


@njit(cache=True, error_model="numpy", inline="always")
def noise_exact(pf, po, pi, io, noise, t):
    """The torque noise at ``t`` s: ``gain * sum_n sin(omega_n t + phase_n)`` per joint."""
    n1 = 0.0
    n2 = 0.0
    for n in range(pi[io + OPI_NOISE_N]):
        n1 += math.sin(noise[n, N_OMEGA] * t + noise[n, N_PHASE])
        n2 += math.sin(noise[n, N_OMEGA + 1] * t + noise[n, N_PHASE + 1])
    return pf[po + OPF_NGAIN] * n1, pf[po + OPF_NGAIN + 1] * n2


@njit(cache=True, error_model="numpy", inline="always")
def noise_tick(st, so, pf, po, pi, io, noise, k, dt):
    """The torque noise at tick ``k`` (``t = k dt``), for a table whose ``N_ROT`` columns hold
    the rotation of one tick of ``dt``.

    Each sinusoid ``sin(omega t + phase)`` is exact (libm) at every ``NOISE_ANCHOR``-th tick
    (:func:`noise_exact`'s bits there) and advanced by one tick's rotation in between
    (``sin(a + w dt) = s cos(w dt) + c sin(w dt)``, and ``cos`` likewise): 6 flops a sinusoid
    a tick instead of a ``sin``, within about 1e-14 of it (64 rotations' rounding). The value
    is a function of ``k`` alone: a tick that does not follow the one held (a release phase
    skipped some) starts again from its anchor."""
    n_terms = pi[io + OPI_NOISE_N]
    held = st[so + OST_NOISE_K]
    if held != k:
        base = k - k % NOISE_ANCHOR
        if held >= base and held < k:  # advance from the tick held
            first = held
        else:  # exact at the anchor
            first = base
            tb = base * dt
            for n in range(n_terms):
                a1 = noise[n, N_OMEGA] * tb + noise[n, N_PHASE]
                a2 = noise[n, N_OMEGA + 1] * tb + noise[n, N_PHASE + 1]
                noise[n, N_SC] = math.sin(a1)
                noise[n, N_SC + 1] = math.cos(a1)
                noise[n, N_SC + 2] = math.sin(a2)
                noise[n, N_SC + 3] = math.cos(a2)
        for _ in range(k - first):
            for n in range(n_terms):
                r1, i1 = noise[n, N_ROT], noise[n, N_ROT + 1]
                r2, i2 = noise[n, N_ROT + 2], noise[n, N_ROT + 3]
                s1, c1 = noise[n, N_SC], noise[n, N_SC + 1]
                s2, c2 = noise[n, N_SC + 2], noise[n, N_SC + 3]
                noise[n, N_SC] = s1 * r1 + c1 * i1
                noise[n, N_SC + 1] = c1 * r1 - s1 * i1
                noise[n, N_SC + 2] = s2 * r2 + c2 * i2
                noise[n, N_SC + 3] = c2 * r2 - s2 * i2
        st[so + OST_NOISE_K] = k
    n1 = 0.0
    n2 = 0.0
    for n in range(n_terms):
        n1 += noise[n, N_SC]
        n2 += noise[n, N_SC + 2]
    return pf[po + OPF_NGAIN] * n1, pf[po + OPF_NGAIN + 1] * n2


@njit(cache=True, error_model="numpy", inline="always")
def torque(st, so, pf, po, pi, io, noise, t, k, dt, q1, q2, w1, w2, r0, r1, r2, r3):
    """``tau_op`` (2) at ``t`` s from the master's ``q, dq`` (``ImpedanceOperator.torque``):
    zero in a release phase, else the spring-damper towards the reference (the row's segments,
    or ``r0, r1`` value and ``r2, r3`` rate where it has none), in joint or task space, plus the
    noise (:func:`noise_tick` at tick ``k`` of ``dt``, or :func:`noise_exact` at ``t`` where
    ``k < 0``), clipped to ``tau_max``; counts the calls and the saturated ones."""
    index = 0
    for i in range(pi[io + OPI_N_PH]):
        if t >= pf[po + OPF_PH_START + i]:
            index = i
    if pi[io + OPI_PH_RELEASE + index]:
        st[so + OST_LAST] = 0
        return 0.0, 0.0
    if pi[io + OPI_N_SEG] > 0:
        r0, r1, r2, r3 = reference(pf, po, pi, io, t)
    j11 = j12 = j21 = j22 = 0.0
    task = pi[io + OPI_SPACE] != 0
    if not task:  # joint space
        e1, e2, de1, de2 = r0 - q1, r1 - q2, r2 - w1, r3 - w2
    else:  # task space: the tip in the master base frame
        x1, x2, j11, j12, j21, j22 = tip_jacobian(pf[po + OPF_L], pf[po + OPF_L + 1], q1, q2)
        e1, e2 = r0 - x1, r1 - x2
        de1, de2 = r2 - (j11 * w1 + j12 * w2), r3 - (j21 * w1 + j22 * w2)
    K, B = po + OPF_K, po + OPF_B
    u1 = pf[K] * e1 + pf[K + 1] * e2 + pf[B] * de1 + pf[B + 1] * de2
    u2 = pf[K + 2] * e1 + pf[K + 3] * e2 + pf[B + 2] * de1 + pf[B + 3] * de2
    if task:
        u1, u2 = j11 * u1 + j21 * u2, j12 * u1 + j22 * u2  # J^T force
    if pi[io + OPI_NOISE_ON]:
        if k >= 0:
            n1, n2 = noise_tick(st, so, pf, po, pi, io, noise, k, dt)
        else:
            n1, n2 = noise_exact(pf, po, pi, io, noise, t)
        u1 += n1
        u2 += n2
    m1, m2 = pf[po + OPF_TMAX], pf[po + OPF_TMAX + 1]
    c1 = min(max(u1, -m1), m1)
    c2 = min(max(u2, -m2), m2)
    saturated = c1 != u1 or c2 != u2
    st[so + OST_LAST] = saturated
    st[so + OST_ACTIVE] += 1
    st[so + OST_SATURATED] += saturated
    return c1, c2


@njit(cache=True, error_model="numpy")
def operator_torque(st, pf, pi, noise, t, q1, q2, w1, w2, r0, r1, r2, r3):
    """:func:`torque` of one operator's own row at ``t`` (the noise exact at ``t``)."""
    return torque(st, 0, pf, 0, pi, 0, noise, t, -1, 0.0, q1, q2, w1, w2, r0, r1, r2, r3)


@njit(cache=True, error_model="numpy")
def operator_noise(pf, pi, noise, t):
    """:func:`noise_exact` of one operator's own row (``ImpedanceOperator.noise``)."""
    return noise_exact(pf, 0, pi, 0, noise, t)
