# Pure-numpy plant: the two arms of arm.py, their joint stops and the slave's wall, as PyBullet.
"""A PyBullet-free twin of :class:`teleop_gym.plants.bullet.TeleopSim`: the same world in numpy.

Both arms follow the analytic model ``M(q) ddq + C(q, dq) dq = tau + G^T P / dt`` where the
last term collects the constraint impulses ``P`` of the tick. A tick is what one PyBullet
``stepSimulation`` does with a fixed-base multibody (measured against PyBullet tick by tick in
``tests/test_fidelity.py``; the design document, section "Plant", states the model):

1. **Free step.** ``v = dq + dt M^-1 (tau - C dq)`` (the torques act first).
2. **Constraint rows** from the state at the start of the tick, each a generalised direction
   ``g`` (a row of ``G``), a velocity target and a compliance:

   * a **joint stop** on joint ``i`` is active when ``q_i`` is at or past a limit of
     :data:`~teleop_gym.arm.JOINT_LIMITS` (PyBullet's ``btMultiBodyJointLimitConstraint``):
     it may only push back (``P >= 0``) and asks that the joint move back inside at the rate
     ``erp * depth / dt`` with :data:`STOP_ERP` ``= 0.2`` (Bullet's default ``erp``), no
     compliance. A joint that runs into a stop therefore loses its velocity into the stop
     in one tick (an inelastic stop), and sits there while pushed;
   * the **wall** (slave only) is active when the tip sphere penetrates it by ``p > 0`` (and,
     as a speculative row that only stops the tip at the surface, within
     :data:`CONTACT_MARGIN` of it): the normal row is Bullet's soft contact with
     ``contactStiffness`` ``k`` and ``contactDamping`` ``c``: ``erp = k dt / (k dt + c)``,
     compliance
     ``cfm = 1 / ((k dt + c) dt)``, so that at convergence the normal force is
     ``F = k p' + c dp'/dt`` with ``p'`` the penetration at the *end* of the tick (an implicit
     spring-damper, ``F = k p`` at rest; ``P >= 0``: no adhesion); the friction row acts on
     the velocity of the tip's surface point in contact, along the wall
     (``t . J dq + r (dq1 + dq2)`` with ``t`` the in-plane tangent and ``r`` the tip radius),
     asks for zero slip and is bounded by Coulomb's ``|P_t| <= mu P_n``.
3. **Solve** the rows exactly (a linear complementarity problem of at most four rows, solved
   by enumerating which rows are active and whether friction sticks or slips). PyBullet runs
   projected Gauss-Seidel on the same rows (50 iterations), which converges to this solution;
   the cross-backend table (``benchmarks/cross_backend.py``) measures what is left.
4. **Integrate** ``dq' = v + M^-1 G^T P``, ``q' = q + dt dq'`` (semi-implicit Euler, as PyBullet).

``contact_force()`` is the force of the last tick on the tip (world frame), ``tau_env()`` its
joint torque ``J_s(q_s)^T F_env`` at the current ``q_s`` plus the friction moment about the
tip centre, exactly as :meth:`~teleop_gym.plants.bullet.TeleopSim.tau_env` computes it from
PyBullet's contact points. What is approximated: within :data:`CONTACT_MARGIN` of the
surface a speculative normal row lets the tip close the gap in one tick but not pass it, as
Bullet's does, yet PyBullet applies a smaller impulse on that impact tick (0.15 N against
0.64 N in ``tests/test_fidelity.py``'s push), so the tick of an impact differs slightly; and
Gauss-Seidel's residual after 50 iterations (up to 1e-5 rad with both stops of an arm active).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from .. import checks, defaults
from ..arm import JOINT_LIMITS, ArmParams, forward_kinematics, jacobian
from . import PlantState, checked_world, top_view_extent

__all__ = ["CONTACT_MARGIN", "STOP_ERP", "AnalyticPlant"]

STOP_ERP = 0.2  # Bullet's default error reduction of joint-limit rows (btContactSolverInfo)
CONTACT_MARGIN = 0.02  # m, Bullet's contact breaking threshold: gaps below it make a row
_FREE, _STICK, _SLIP_POS, _SLIP_NEG = 0, 1, 2, 3


class AnalyticPlant:
    """Master and slave arms, their joint stops and the slave's wall, integrated in numpy."""

    def __init__(
        self,
        *,
        dt: float = defaults.DT,
        master_params: ArmParams | None = None,
        slave_params: ArmParams | None = None,
        master_base: Sequence[float] = (-1.0, 0.0, 0.1),
        slave_base: Sequence[float] = (1.0, 0.0, 0.1),
        wall: bool = True,
        wall_distance: float = defaults.WALL_DISTANCE,
        wall_angle: float = 0.0,
        wall_stiffness: float = defaults.WALL_STIFFNESS,
        wall_damping: float = defaults.WALL_DAMPING,
        wall_friction: float = defaults.WALL_FRICTION,
        gui: bool = False,
    ) -> None:
        world = checked_world(
            dt=dt, master_base=master_base, slave_base=slave_base, wall_distance=wall_distance,
            wall_angle=wall_angle, wall_stiffness=wall_stiffness, wall_damping=wall_damping,
            wall_friction=wall_friction,
        )  # fmt: skip
        self.dt = world["dt"]
        if checks.boolean("gui", gui):
            raise ValueError(
                "gui must be False for the numpy plant (it has no GUI; render_rgb draws it), "
                f"actual value: {gui!r}"
            )
        for name, params in (("master_params", master_params), ("slave_params", slave_params)):
            if params is not None and not isinstance(params, ArmParams):
                raise ValueError(f"{name} must be an ArmParams or None, actual value: {params!r}")
        self.joint_limits = JOINT_LIMITS
        self.master_params = master_params or ArmParams()
        self.slave_params = slave_params or ArmParams()
        self.master_base = world["master_base"]
        self.slave_base = world["slave_base"]
        self.theta_m = self.master_params.theta
        self.theta_s = self.slave_params.theta
        self.wall_enabled = bool(wall)
        self.wall_distance = world["wall_distance"]
        angle = world["wall_angle"]
        self.wall_normal = np.array([math.cos(angle), math.sin(angle)])
        self.k = world["wall_stiffness"]
        self.c = world["wall_damping"]
        self.mu = world["wall_friction"]
        self.tip_radius = defaults.TIP_RADIUS
        # Bullet's soft contact: error reduction and compliance (per impulse) of the normal row
        kdt = self.k * self.dt
        self._erp = kdt / (kdt + self.c)
        self._cfm = 1.0 / ((kdt + self.c) * self.dt)
        self.reset(np.zeros(2), np.zeros(2))

    def reset(self, q_master, q_slave, dq_master=None, dq_slave=None) -> None:
        """Place both arms (rad, rad/s); no contact force until the next step."""
        self.q_m = checks.vector("q_master", q_master, 2, "rad")
        self.q_s = checks.vector("q_slave", q_slave, 2, "rad")
        self.dq_m = np.zeros(2) if dq_master is None else checks.vector("dq_master", dq_master)
        self.dq_s = np.zeros(2) if dq_slave is None else checks.vector("dq_slave", dq_slave)
        self._force = np.zeros(3)
        self._moment = 0.0

    def step(self, tau_master, tau_slave) -> None:
        tau_m = _torque(tau_master, "tau_master")
        tau_s = _torque(tau_slave, "tau_slave")
        self.q_m, self.dq_m, _ = self._step_arm(self.theta_m, self.q_m, self.dq_m, tau_m, None)
        wall = self.slave_params if self.wall_enabled else None
        self.q_s, self.dq_s, (pn, pt) = self._step_arm(
            self.theta_s, self.q_s, self.dq_s, tau_s, wall
        )
        if pn or pt:
            n1, n2 = self.wall_normal.tolist()
            f1 = (-n1 * pn - n2 * pt) / self.dt  # -n Pn + t Pt, t = (-n2, n1)
            f2 = (-n2 * pn + n1 * pt) / self.dt
            self._force = np.array([f1, f2, 0.0])
            self._moment = self.tip_radius * pt / self.dt  # r (n x f), about the tip centre
        else:
            self._force = np.zeros(3)
            self._moment = 0.0

    def _step_arm(self, theta, q, dq, tau, wall_params):
        """One tick of one arm; returns ``q', dq'`` and the wall impulses ``(P_n, P_t)``."""
        dt = self.dt
        th1, th2, th3 = theta.tolist()
        q1, q2 = q.tolist()
        w1, w2 = dq.tolist()
        c2, s2 = math.cos(q2), math.sin(q2)
        m11 = th1 + 2.0 * th2 * c2
        m12 = th3 + th2 * c2
        h = th2 * s2  # C dq = h [-(2 w1 w2 + w2^2), w1^2]
        b1 = tau[0] + h * (2.0 * w1 * w2 + w2 * w2)
        b2 = tau[1] - h * w1 * w1
        det = m11 * th3 - m12 * m12
        v1 = w1 + dt * (th3 * b1 - m12 * b2) / det
        v2 = w2 + dt * (m11 * b2 - m12 * b1) / det
        rows = []  # (g1, g2, target, cfm, kind)
        for i, (value, (lo, hi)) in enumerate(zip((q1, q2), self.joint_limits, strict=True)):
            if value >= hi:
                rows.append((*_unit(i, -1.0), STOP_ERP * (value - hi) / dt, 0.0, "stop"))
            elif value <= lo:
                rows.append((*_unit(i, 1.0), STOP_ERP * (lo - value) / dt, 0.0, "stop"))
        if wall_params is not None:
            rows += self._wall_rows(wall_params, q)
        if not rows:
            return np.array((q1 + dt * v1, q2 + dt * v2)), np.array((v1, v2)), (0.0, 0.0)
        i11, i12, i22 = th3 / det, -m12 / det, m11 / det  # M^-1
        kinds = [r[4] for r in rows]
        if kinds in (["stop"], ["normal", "friction"]):  # the usual cases, in scalars
            impulses = _solve_scalar(rows, i11, i12, i22, v1, v2, self.mu)
            pn = pt = 0.0
            if kinds[0] == "normal":
                pn, pt = impulses
            (g1, g2), (h1, h2) = rows[0][:2], rows[-1][:2]
            f1 = g1 * impulses[0] + (h1 * impulses[1] if len(rows) == 2 else 0.0)
            f2 = g2 * impulses[0] + (h2 * impulses[1] if len(rows) == 2 else 0.0)
            v1 += i11 * f1 + i12 * f2
            v2 += i12 * f1 + i22 * f2
            return np.array((q1 + dt * v1, q2 + dt * v2)), np.array((v1, v2)), (pn, pt)
        minv = np.array([[i11, i12], [i12, i22]])
        G = np.array([r[:2] for r in rows])
        impulses = _solve(
            G @ minv @ G.T,
            np.array([r[2] for r in rows]) - G @ np.array((v1, v2)),
            np.array([r[3] for r in rows]),
            [r[4] for r in rows],
            self.mu,
        )
        v1, v2 = (np.array((v1, v2)) + minv @ (G.T @ impulses)).tolist()
        pn = float(impulses[kinds.index("normal")]) if "normal" in kinds else 0.0
        pt = float(impulses[kinds.index("friction")]) if "friction" in kinds else 0.0
        return np.array((q1 + dt * v1, q2 + dt * v2)), np.array((v1, v2)), (pn, pt)

    def _wall_rows(self, params: ArmParams, q: np.ndarray) -> list:
        n = self.wall_normal
        pen = float(n @ forward_kinematics(params, q)) + self.tip_radius - self.wall_distance
        if pen <= -CONTACT_MARGIN:
            return []
        # penetrating: push out at erp * depth per tick; within the margin: a speculative row
        # that lets the tip close the gap in this tick but not pass the surface (Bullet's)
        target = self._erp * pen / self.dt if pen >= 0.0 else pen / self.dt
        J = jacobian(params, q)
        gn = -(n @ J)  # separating velocity of the tip centre along -n
        t = np.array([-n[1], n[0]])
        gt = t @ J + self.tip_radius  # slip of the surface point in contact, along t
        return [
            (float(gn[0]), float(gn[1]), target, self._cfm, "normal"),
            (float(gt[0]), float(gt[1]), 0.0, 0.0, "friction"),
        ]

    def state(self) -> PlantState:
        """``(q_m, dq_m, q_s, dq_s)`` in rad and rad/s."""
        return PlantState(self.q_m.copy(), self.dq_m.copy(), self.q_s.copy(), self.dq_s.copy())

    def contact_force(self) -> np.ndarray:
        """Force the wall exerted on the slave tip in the last step (N, world frame, (3,))."""
        return self._force.copy()

    def tau_env(self, q_s: np.ndarray | None = None) -> np.ndarray:
        """``J_s(q_s)^T F_env`` plus the friction moment (N m), as ``TeleopSim.tau_env``.

        ``F_env = -contact_force()[:2]`` acted over the last step; ``J_s`` is taken at the
        current ``q_s`` (an O(dt |dq_s|) lag, like PyBullet's contact report and a sensor).
        """
        f1, f2, _ = self._force.tolist()
        if not (f1 or f2):
            return np.zeros(2)
        q = self.q_s if q_s is None else np.asarray(q_s, dtype=float)
        return jacobian(self.slave_params, q).T @ np.array((-f1, -f2)) - self._moment

    def render_rgb(
        self,
        width: int = 640,
        height: int = 360,
        targets: Sequence[Sequence[float]] | None = None,
    ) -> np.ndarray:
        """Top view of both arms and the wall drawn with matplotlib, uint8 (height, width, 3);
        ``targets``: world points (m) drawn as red stars, as :meth:`TeleopSim.render_rgb`."""
        try:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure
        except ImportError as err:
            raise ImportError(
                "the numpy plant draws its frames with matplotlib: pip install 'teleop_gym[render]'"
            ) from err

        for name, value in (("width", width), ("height", height)):
            if not (isinstance(value, int) and 1 <= value <= 4096):
                raise ValueError(f"{name} must be an int in [1, 4096], actual value: {value!r}")
        fig = Figure(figsize=(width / 100, height / 100), dpi=100)
        canvas = FigureCanvasAgg(fig)
        # the whole canvas is the camera's view (top_view_extent), as PyBullet's top view
        x0, x1, y0, y1 = top_view_extent(self.master_base, self.slave_base, width, height)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_facecolor("0.93")
        for q, params, base, colour in (
            (self.q_m, self.master_params, self.master_base, "tab:blue"),
            (self.q_s, self.slave_params, self.slave_base, "tab:orange"),
        ):
            elbow = np.array([params.l1 * math.cos(q[0]), params.l1 * math.sin(q[0])])
            tip = forward_kinematics(params, q)
            pts = np.array([[0.0, 0.0], elbow, tip]) + base[:2]
            ax.plot(pts[:, 0], pts[:, 1], "-o", color=colour, lw=3)
        if self.wall_enabled:
            x = self.slave_base[0] + self.wall_distance
            ax.fill_between([x, x + 0.04], -0.4, 0.4, color="0.2")
        for point in targets or ():
            ax.plot(point[0], point[1], "r*", ms=12)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_xticks([])
        ax.set_yticks([])
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()

    def close(self) -> None:
        """Nothing to release; present for the plant contract."""


def _unit(i: int, sign: float) -> tuple[float, float]:
    return (sign, 0.0) if i == 0 else (0.0, sign)


def _solve_scalar(rows, i11, i12, i22, v1, v2, mu) -> tuple[float, ...]:
    """:func:`_solve` for one stop row, or for the wall's normal and friction rows, in scalars
    (the same solution: stick if it is inside the cone, else slip on it, else no contact)."""

    def a(g, h):  # g M^-1 h^T
        return g[0] * (i11 * h[0] + i12 * h[1]) + g[1] * (i12 * h[0] + i22 * h[1])

    g = rows[0][:2]
    b_g = rows[0][2] - (g[0] * v1 + g[1] * v2)
    k_gg = a(g, g) + rows[0][3]
    if len(rows) == 1:
        return (max(0.0, b_g / k_gg),)
    h = rows[1][:2]
    b_h = -(h[0] * v1 + h[1] * v2)
    k_gh, k_hh = a(g, h), a(h, h)
    det = k_gg * k_hh - k_gh * k_gh
    pn = (k_hh * b_g - k_gh * b_h) / det  # stick: both rows as equalities
    pt = (k_gg * b_h - k_gh * b_g) / det
    if pn >= 0.0 and abs(pt) <= mu * pn:
        return pn, pt
    for sigma in (1.0, -1.0):  # slip: P_t = sigma mu P_n, slip velocity against it
        pn = b_g / (k_gg + sigma * mu * k_gh)
        if pn >= 0.0 and sigma * ((k_gh * pn + k_hh * sigma * mu * pn) - b_h) <= 1e-12 * (
            1.0 + abs(b_h)
        ):
            return pn, sigma * mu * pn
    return 0.0, 0.0  # separating: no impulse


def _solve(A, b, cfm, kinds, mu) -> np.ndarray:
    """Impulses ``P`` of the constraint rows: ``w = (A + diag(cfm)) P - b``.

    Stops and the normal are unilateral (``P >= 0``, ``w >= 0``, ``P w = 0``); friction
    (``kinds`` ``"friction"``, right after ``"normal"``) sticks (``w = 0``, ``|P| <= mu P_n``)
    or slips (``P = +-mu P_n``, ``w`` of the opposite sign). Every combination of active rows
    is tried, fewest first; the first consistent one is the solution (unique here: the
    matrix is positive definite and friction enters only through its cone).
    """
    m = len(kinds)
    K = A + np.diag(cfm)
    uni = [i for i, k in enumerate(kinds) if k != "friction"]
    fric = kinds.index("friction") if "friction" in kinds else None
    normal = kinds.index("normal") if "normal" in kinds else None
    tol = 1e-12 * (1.0 + float(np.max(np.abs(b))))
    best = None
    for n_active in range(len(uni), -1, -1):  # most rows active first: contact usually holds
        for active in itertools.combinations(uni, n_active):
            modes = [_FREE]
            if fric is not None and normal in active:
                modes = [_STICK, _SLIP_POS, _SLIP_NEG]
            for mode in modes:
                P = _try(K, b, active, fric, normal, mode, mu)
                if P is None:
                    continue
                w = K @ P - b
                ok = all(P[i] >= -tol for i in active) and all(
                    w[i] >= -tol for i in uni if i not in active
                )
                if mode == _STICK:
                    ok = ok and abs(P[fric]) <= mu * P[normal] + tol
                elif mode in (_SLIP_POS, _SLIP_NEG):
                    sigma = 1.0 if mode == _SLIP_POS else -1.0
                    ok = ok and sigma * w[fric] <= tol
                if ok:
                    return P
                best = P if best is None else best
    return np.zeros(m) if best is None else best  # not reached for a positive-definite K


def _try(K, b, active, fric, normal, mode, mu) -> np.ndarray | None:
    """Solve the rows ``active`` (plus friction by ``mode``) as equalities; others at 0."""
    m = K.shape[0]
    P = np.zeros(m)
    unknowns = list(active) + ([fric] if mode == _STICK else [])
    if not unknowns:
        return P
    cols = K[:, unknowns].copy()
    if mode in (_SLIP_POS, _SLIP_NEG):
        sigma = 1.0 if mode == _SLIP_POS else -1.0
        cols[:, unknowns.index(normal)] += sigma * mu * K[:, fric]
    try:
        x = np.linalg.solve(cols[unknowns], b[unknowns])
    except np.linalg.LinAlgError:
        return None
    P[unknowns] = x
    if mode in (_SLIP_POS, _SLIP_NEG):
        P[fric] = (1.0 if mode == _SLIP_POS else -1.0) * mu * P[normal]
    return P


def _torque(value, name: str) -> np.ndarray:
    tau = np.asarray(value, dtype=float)
    if tau.shape != (2,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"{name} must be 2 finite torques (N m), got {value!r}")
    return tau
