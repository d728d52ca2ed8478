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
   by enumerating which rows are active and whether friction sticks or slips). The tick is the
   compiled kernel :func:`teleop_gym.kernels.plant.arm_step`, which the batched engine runs
   too (:func:`~teleop_gym.kernels.plant.step_batch`): one implementation. PyBullet runs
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

import math
from collections.abc import Sequence

import numpy as np

from .. import checks, defaults
from ..arm import JOINT_LIMITS, ArmParams, forward_kinematics, jacobian
from ..kernels.plant import CONTACT_MARGIN, SCRATCH, STOP_ERP, step_env
from . import PlantState, checked_world, set_world, top_view_extent

__all__ = ["CONTACT_MARGIN", "STOP_ERP", "AnalyticPlant"]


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
        set_world(self, world, master_params, slave_params, wall)
        # Bullet's soft contact: error reduction and compliance (per impulse) of the normal row
        kdt = self.k * self.dt
        self._erp = kdt / (kdt + self.c)
        self._cfm = 1.0 / ((kdt + self.c) * self.dt)
        # the kernel's arguments (kernels.plant.step_env), built once
        self._s = np.zeros(8)  # q_m, dq_m, q_s, dq_s
        self._tau = np.zeros(4)
        self._limits = np.array([*JOINT_LIMITS[0], *JOINT_LIMITS[1]], dtype=float)
        p = self.slave_params
        self._geometry = np.array([p.l1, p.l2, *self.wall_normal, self.wall_distance,
                                   self.tip_radius], dtype=float)  # fmt: skip
        self._contact = np.array([self._erp, self._cfm, self.mu], dtype=float)
        self._wrench = np.zeros(3)  # the wall's force on the tip (x, y) and its moment
        self._scratch = np.zeros(SCRATCH)  # the kernel's workspace
        self.reset(np.zeros(2), np.zeros(2))

    def reset(self, q_master, q_slave, dq_master=None, dq_slave=None) -> None:
        """Place both arms (rad, rad/s); no contact force until the next step."""
        s = self._s
        s[0:2] = checks.vector("q_master", q_master, 2, "rad")
        s[4:6] = checks.vector("q_slave", q_slave, 2, "rad")
        s[2:4] = 0.0 if dq_master is None else checks.vector("dq_master", dq_master)
        s[6:8] = 0.0 if dq_slave is None else checks.vector("dq_slave", dq_slave)
        self._wrench[:] = 0.0

    def step(self, tau_master, tau_slave) -> None:
        self.step_unchecked((*_torque(tau_master, "tau_master"), *_torque(tau_slave, "tau_slave")))

    _viewer = None  # no GUI: the compiled tick may hand over its checked torques as they are

    def step_unchecked(self, tau) -> None:
        """:meth:`step` with ``tau = (tau_m1, tau_m2, tau_s1, tau_s2)``, four finite floats the
        caller has checked (the compiled tick's): no conversion."""
        self._tau[:] = tau
        step_env(self._s, self._tau, self.theta_m, self.theta_s, self._limits, self.dt,
                 self.wall_enabled, self._geometry, self._contact, self._wrench,
                 self._scratch)  # fmt: skip

    def read_state(self, out: np.ndarray) -> None:
        """``q_m, dq_m, q_s, dq_s`` and the wall's wrench on the tip (``F_x, F_y`` in N, the
        friction moment in N m) into ``out`` (11,): what a compiled system measures."""
        out[0:8] = self._s
        out[8:11] = self._wrench

    # copies of the state the kernel steps in place (rad, rad/s)
    q_m = property(lambda self: self._s[0:2].copy(), doc="master joint angles (rad)")
    dq_m = property(lambda self: self._s[2:4].copy(), doc="master joint velocities (rad/s)")
    q_s = property(lambda self: self._s[4:6].copy(), doc="slave joint angles (rad)")
    dq_s = property(lambda self: self._s[6:8].copy(), doc="slave joint velocities (rad/s)")

    def state(self) -> PlantState:
        """``(q_m, dq_m, q_s, dq_s)`` in rad and rad/s."""
        return PlantState(self.q_m, self.dq_m, self.q_s, self.dq_s)

    def contact_force(self) -> np.ndarray:
        """Force the wall exerted on the slave tip in the last step (N, world frame, (3,))."""
        return np.array([self._wrench[0], self._wrench[1], 0.0])

    def tau_env(self, q_s: np.ndarray | None = None) -> np.ndarray:
        """``J_s(q_s)^T F_env`` plus the friction moment (N m), as ``TeleopSim.tau_env``.

        ``F_env = -contact_force()[:2]`` acted over the last step; ``J_s`` is taken at the
        current ``q_s`` (an O(dt |dq_s|) lag, like PyBullet's contact report and a sensor).
        """
        f1, f2, moment = self._wrench.tolist()
        if not (f1 or f2):
            return np.zeros(2)
        q = self.q_s if q_s is None else np.asarray(q_s, dtype=float)
        return jacobian(self.slave_params, q).T @ np.array((-f1, -f2)) - moment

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


def _torque(value, name: str) -> np.ndarray:
    tau = np.asarray(value, dtype=float)
    if tau.shape != (2,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"{name} must be 2 finite torques (N m), got {value!r}")
    return tau
