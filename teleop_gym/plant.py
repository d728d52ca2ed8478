# Pure-numpy plant: the two arms of arm.py and a penalty-contact wall, a PyBullet-free backend.
"""A fast, PyBullet-free twin of :class:`teleop_gym.sim.TeleopSim`.

Both arms follow the analytic model ``M(q) ddq + C(q, dq) dq = tau`` (semi-implicit Euler at
``dt``, the scheme PyBullet uses). The wall is the plane ``n . x = wall_distance`` of the
slave's base frame, ``n = (cos wall_angle, sin wall_angle)`` pointing into the wall, as in
:class:`~teleop_gym.sim.TeleopSim`; with the tip sphere of radius ``tip_radius`` the
penetration is ``p = n . x_tip + r - wall_distance`` and the normal force is
``max(0, k p + c dp/dt)`` for ``p > 0`` (no adhesion, no friction).
``tau_env = J_s(q_s)^T F`` with ``F`` the force the tip applies to the wall, so the slave
obeys ``M ddq + C dq = tau_s - tau_env`` (eq 1).
"""

from __future__ import annotations

import math

import numpy as np

from .arm import ArmParams, forward_kinematics, jacobian

__all__ = ["AnalyticPlant"]


class AnalyticPlant:
    """Master and slave arms and the slave's wall, integrated in numpy."""

    def __init__(
        self,
        master_params: ArmParams | None = None,
        slave_params: ArmParams | None = None,
        dt: float = 1e-3,
        wall: bool = True,
        wall_distance: float = 0.45,
        wall_angle: float = 0.0,
        wall_stiffness: float = 5000.0,
        wall_damping: float = 50.0,
        tip_radius: float = 0.02,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        for name, value in (("wall_stiffness", wall_stiffness), ("wall_damping", wall_damping)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        for name, value in (("wall_distance", wall_distance), ("wall_angle", wall_angle)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        self.master_params = master_params or ArmParams()
        self.slave_params = slave_params or ArmParams()
        self.theta_m = self.master_params.theta
        self.theta_s = self.slave_params.theta
        self.dt = float(dt)
        self.wall_enabled = bool(wall)
        self.wall_distance = float(wall_distance)
        self.wall_normal = np.array([math.cos(wall_angle), math.sin(wall_angle)])
        self.k = float(wall_stiffness)
        self.c = float(wall_damping)
        self.tip_radius = float(tip_radius)
        self.reset(np.zeros(2), np.zeros(2))

    def reset(self, q_master, q_slave, dq_master=None, dq_slave=None) -> None:
        self.q_m = np.array(q_master, dtype=float)
        self.q_s = np.array(q_slave, dtype=float)
        self.dq_m = np.zeros(2) if dq_master is None else np.array(dq_master, dtype=float)
        self.dq_s = np.zeros(2) if dq_slave is None else np.array(dq_slave, dtype=float)
        self._update_contact()

    def _update_contact(self) -> None:
        if not self.wall_enabled:
            self._force = np.zeros(3)
            self._tau_env = np.zeros(2)
            return
        p = self.slave_params
        q, dq = self.q_s, self.dq_s
        n = self.wall_normal
        pen = n @ forward_kinematics(p, q) + self.tip_radius - self.wall_distance
        if pen <= 0.0:
            self._force = np.zeros(3)
            self._tau_env = np.zeros(2)
            return
        J = jacobian(p, q)
        pen_rate = n @ (J @ dq)
        fn = max(0.0, self.k * pen + self.c * pen_rate)
        on_wall = fn * n  # force of the tip on the wall
        self._force = np.array([-on_wall[0], -on_wall[1], 0.0])
        self._tau_env = J.T @ on_wall

    def step(self, tau_master, tau_slave) -> None:
        tau_m = _torque(tau_master, "tau_master")
        tau_s = _torque(tau_slave, "tau_slave") - self._tau_env
        self.q_m, self.dq_m = _euler(self.theta_m, self.q_m, self.dq_m, tau_m, self.dt)
        self.q_s, self.dq_s = _euler(self.theta_s, self.q_s, self.dq_s, tau_s, self.dt)
        self._update_contact()

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q_m, dq_m, q_s, dq_s)`` in rad and rad/s."""
        return self.q_m.copy(), self.dq_m.copy(), self.q_s.copy(), self.dq_s.copy()

    def contact_force(self) -> np.ndarray:
        """Force the wall exerts on the slave tip (N, world-aligned frame), as in TeleopSim."""
        return self._force.copy()

    def tau_env(self, q_s: np.ndarray | None = None) -> np.ndarray:
        """``J_s(q_s)^T F`` (N m); ``q_s`` is accepted for symmetry with TeleopSim."""
        return self._tau_env.copy()

    def close(self) -> None:
        """Nothing to release; present for symmetry with the PyBullet plant."""


def _euler(theta, q, dq, tau, dt):
    """One semi-implicit Euler step of ``M ddq + C dq = tau``, in scalar arithmetic."""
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
    a1 = (th3 * b1 - m12 * b2) / det
    a2 = (m11 * b2 - m12 * b1) / det
    w1 += dt * a1
    w2 += dt * a2
    return np.array((q1 + dt * w1, q2 + dt * w2)), np.array((w1, w2))


def _torque(value, name: str) -> np.ndarray:
    tau = np.asarray(value, dtype=float)
    if tau.shape != (2,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"{name} must be 2 finite torques (N m), got {value!r}")
    return tau
