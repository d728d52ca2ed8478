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

from .. import checks
from ..arm import regressor_entries
from .gains import Gains

__all__ = ["ImpedanceLayer", "zoh"]


def zoh(Mbar: np.ndarray, Bbar: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``z+ = Phi z + Gam u`` of ``Mbar ddq + Bbar dq = u`` with ``z = [q; dq]``."""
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
    by (7)/(9) with gain ``Gam``. The per-tick arithmetic runs on Python floats: with 2x2
    matrices that is several times faster than numpy calls.
    """

    def __init__(self, side: str, gains: Gains, theta_hat0: np.ndarray, dt: float) -> None:
        theta = checks.vector("theta_hat0", theta_hat0, 3, "kg m^2")
        if theta[0] <= 0 or theta[2] <= 0:
            raise ValueError(
                f"theta_hat0 = [th1, th2, th3] must have inertias th1 > 0 and th3 > 0 (kg m^2), "
                f"actual value: {theta_hat0!r}"
            )
        theta_hat0 = theta
        s = "m" if side == "master" else "s"
        self.sign = 1.0 if s == "m" else -1.0
        self.Phi, self.Gam_u = zoh(gains.Mbar(s), gains.Bbar(s), dt)
        self._Minv = np.linalg.inv(gains.Mbar(s)).ravel().tolist()
        self._Bbar = gains.Bbar(s).ravel().tolist()
        self._K = (gains.K_m if s == "m" else gains.K_s).ravel().tolist()
        self._Gam = (-dt * (gains.Gam_m if s == "m" else gains.Gam_s)).ravel().tolist()
        self._Lam = (gains.Lam_m if s == "m" else gains.Lam_s).ravel().tolist()
        self._PhiG = np.hstack([self.Phi, self.Gam_u]).tolist()  # rows of [Phi | Gam_u]
        self.dt = dt
        self.theta_hat0 = theta_hat0.copy()
        self._zd = [0.0, 0.0, 0.0, 0.0]
        self._th = theta_hat0.tolist()

    @property
    def z_d(self) -> np.ndarray:
        """Desired state ``[q_d; dq_d]`` (rad, rad/s) at the start of the current tick."""
        return np.array(self._zd)

    @property
    def theta_hat(self) -> np.ndarray:
        """Current parameter estimate (kg m^2)."""
        return np.array(self._th)

    def reset(self, q0: np.ndarray, dq0: np.ndarray) -> None:
        # q_id(0) = q_i(0), dq_id(0) = dq_i(0)
        self._zd = [float(q0[0]), float(q0[1]), float(dq0[0]), float(dq0[1])]
        self._th = self.theta_hat0.tolist()

    def torque(self, q: np.ndarray, dq: np.ndarray, tau_ext: np.ndarray, tau_c) -> np.ndarray:
        """Joint torque for coupling torque ``tau_c`` (N m); advances ``z_d`` and ``theta_hat``."""
        q1, q2 = q.tolist()
        w1, w2 = dq.tolist()
        x1, x2 = tau_ext.tolist()
        c1, c2 = tau_c
        sg = self.sign
        u1 = c1 + sg * x1
        u2 = c2 + sg * x2
        qd1, qd2, vd1, vd2 = self._zd
        m11, m12, m21, m22 = self._Minv
        b11, b12, b21, b22 = self._Bbar
        f1 = u1 - (b11 * vd1 + b12 * vd2)
        f2 = u2 - (b21 * vd1 + b22 * vd2)
        ad1 = m11 * f1 + m12 * f2  # ddq_d of (12)/(13)
        ad2 = m21 * f1 + m22 * f2
        l11, l12, l21, l22 = self._Lam
        e1, e2 = q1 - qd1, q2 - qd2
        de1, de2 = w1 - vd1, w2 - vd2
        le1, le2 = l11 * e1 + l12 * e2, l21 * e1 + l22 * e2
        dqr1, dqr2 = vd1 - le1, vd2 - le2  # (10)
        ddqr1 = ad1 - (l11 * de1 + l12 * de2)
        ddqr2 = ad2 - (l21 * de1 + l22 * de2)
        r1, r2 = de1 + le1, de2 + le2  # (11)
        y11, y12, y13, y21, y22, y23 = regressor_entries(q2, w1, w2, dqr1, dqr2, ddqr1, ddqr2)
        th1, th2, th3 = self._th
        k11, k12, k21, k22 = self._K
        tau1 = -sg * x1 + (y11 * th1 + y12 * th2 + y13 * th3) - (k11 * r1 + k12 * r2)  # (6)/(8)
        tau2 = -sg * x2 + (y21 * th1 + y22 * th2 + y23 * th3) - (k21 * r1 + k22 * r2)
        g1 = y11 * r1 + y21 * r2  # Y^T r
        g2 = y12 * r1 + y22 * r2
        g3 = y13 * r1 + y23 * r2
        G = self._Gam  # -dt Gam, (7)/(9)
        self._th = [
            th1 + G[0] * g1 + G[1] * g2 + G[2] * g3,
            th2 + G[3] * g1 + G[4] * g2 + G[5] * g3,
            th3 + G[6] * g1 + G[7] * g2 + G[8] * g3,
        ]
        p, r, s, w = self._PhiG  # z_d+ = [Phi | Gam_u] [z_d; u], written out
        self._zd = [
            p[0] * qd1 + p[1] * qd2 + p[2] * vd1 + p[3] * vd2 + p[4] * u1 + p[5] * u2,
            r[0] * qd1 + r[1] * qd2 + r[2] * vd1 + r[3] * vd2 + r[4] * u1 + r[5] * u2,
            s[0] * qd1 + s[1] * qd2 + s[2] * vd1 + s[3] * vd2 + s[4] * u1 + s[5] * u2,
            w[0] * qd1 + w[1] * qd2 + w[2] * vd1 + w[3] * vd2 + w[4] * u1 + w[5] * u2,
        ]
        return np.array((tau1, tau2))
