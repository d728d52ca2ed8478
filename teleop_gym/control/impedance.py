# Adaptive impedance layer, eqs (6)-(13): trajectory generator plus Slotine-Li adaptive tracking.
"""The impedance layer of one side (Lu et al. 1991, the paper's section 3.2).

The trajectory generator (12)/(13) ``Mbar ddq_d + Bbar dq_d = tau_c + sign tau_ext`` is
integrated with a zero-order hold over each tick (exact for the held input), and the
adaptive controller (6)-(11) makes the arm track ``q_d`` whatever its true parameters,
so that the arm behaves as the target impedance ``Mbar, Bbar`` (Lemma 1).
``sign`` is +1 at the master (``tau_op`` drives it) and -1 at the slave (``tau_env`` resists).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ..arm import regressor
from .gains import Gains

__all__ = ["ImpedanceLayer", "zoh"]


def zoh(Mbar: np.ndarray, Bbar: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation ``z+ = Phi z + Gam u`` of ``Mbar ddq + Bbar dq = u``, ``z = [q; dq]``."""
    n = Mbar.shape[0]
    minv = np.linalg.inv(Mbar)
    a = np.zeros((3 * n, 3 * n))
    a[:n, n : 2 * n] = np.eye(n)
    a[n : 2 * n, n : 2 * n] = -minv @ Bbar
    a[n : 2 * n, 2 * n :] = minv
    big = expm(a * dt)
    return big[: 2 * n, : 2 * n].copy(), big[: 2 * n, 2 * n :].copy()


class ImpedanceLayer:
    """Trajectory generator and adaptive controller of one side.

    ``theta_hat0`` is the initial parameter estimate (kg m^2), possibly wrong; it adapts
    by (7)/(9) with gain ``Gam``.
    """

    def __init__(self, side: str, gains: Gains, theta_hat0: np.ndarray, dt: float) -> None:
        theta_hat0 = np.asarray(theta_hat0, dtype=float)
        if theta_hat0.shape != (3,) or not np.all(np.isfinite(theta_hat0)):
            raise ValueError(f"theta_hat0 must be 3 finite numbers, got {theta_hat0!r}")
        s = "m" if side == "master" else "s"
        self.sign = 1.0 if s == "m" else -1.0
        self.Mbar_inv = np.linalg.inv(gains.Mbar(s))
        self.Bbar = gains.Bbar(s)
        self.K = gains.K_m if s == "m" else gains.K_s
        self.Gam = gains.Gam_m if s == "m" else gains.Gam_s
        self.Lam = gains.Lam_m if s == "m" else gains.Lam_s
        self.Phi, self.Gam_u = zoh(gains.Mbar(s), self.Bbar, dt)
        self.dt = dt
        self.theta_hat0 = theta_hat0.copy()
        self.z_d = np.zeros(4)
        self.theta_hat = theta_hat0.copy()

    def reset(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        self.z_d = np.concatenate([q0, dq0]).astype(float)  # q_id(0) = q_i(0), dq_id(0) = dq_i(0)
        self.theta_hat = self.theta_hat0.copy()

    def torque(self, q: np.ndarray, dq: np.ndarray, tau_ext: np.ndarray, tau_c: np.ndarray):
        """This tick's joint torque for coupling torque ``tau_c``; advances ``z_d``, ``theta_hat``."""
        u = tau_c + self.sign * tau_ext
        q_d, dq_d = self.z_d[:2], self.z_d[2:]
        ddq_d = self.Mbar_inv @ (u - self.Bbar @ dq_d)  # (12)/(13)
        e = q - q_d
        de = dq - dq_d
        dqr = dq_d - self.Lam @ e  # (10)
        ddqr = ddq_d - self.Lam @ de
        r = de + self.Lam @ e  # (11)
        Y = regressor(q, dq, dqr, ddqr)
        tau = -self.sign * tau_ext + Y @ self.theta_hat - self.K @ r  # (6)/(8)
        self.theta_hat = self.theta_hat - self.dt * (self.Gam @ (Y.T @ r))  # (7)/(9)
        self.z_d = self.Phi @ self.z_d + self.Gam_u @ u
        return tau
