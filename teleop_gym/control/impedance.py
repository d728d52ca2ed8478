# Adaptive impedance layer, eqs (6)-(13): trajectory generator plus Slotine-Li adaptive tracking.
"""The impedance layer of one side (Lu et al. 1991, the paper's section 3.2).

The trajectory generator (12)/(13) ``Mbar ddq_d + Bbar dq_d = tau_c + sign tau_ext`` is
integrated with a zero-order hold over each tick (exact for the held input), and the
adaptive controller (6)-(11) makes the arm track ``q_d`` whatever its true parameters,
so that the arm behaves as the target impedance ``Mbar, Bbar`` (Lemma 1).
``sign`` is +1 at the master (``tau_op`` drives it) and -1 at the slave (``tau_env`` resists).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.linalg import expm

from .. import checks
from .gains import Gains

__all__ = ["ImpedanceLayer", "zoh"]


def zoh(Mbar: np.ndarray, Bbar: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``z+ = Phi z + Gam u`` of ``Mbar ddq + Bbar dq = u`` with ``z = [q; dq]``.

    Each system is built with the same few ``(Mbar, Bbar, dt)`` (a batch of 1024 envs asks
    6144 times), so the matrix exponential is kept per exact input (the arrays' bytes) and
    each call gets its own copies: the same bits as computing it again."""
    Mbar, Bbar = np.ascontiguousarray(Mbar, dtype=float), np.ascontiguousarray(Bbar, dtype=float)
    key = (Mbar.shape, Mbar.tobytes(), Bbar.shape, Bbar.tobytes(), float(dt))
    phi, gam = _zoh_exact(key)
    return phi.copy(), gam.copy()


@functools.lru_cache(maxsize=64)
def _zoh_exact(key: tuple) -> tuple[np.ndarray, np.ndarray]:
    m_shape, m_bytes, b_shape, b_bytes, dt = key
    Mbar = np.frombuffer(m_bytes).reshape(m_shape)
    Bbar = np.frombuffer(b_bytes).reshape(b_shape)
    n = Mbar.shape[0]
    minv = np.linalg.inv(Mbar)
    a = np.zeros((3 * n, 3 * n))
    a[:n, n : 2 * n] = np.eye(n)
    a[n : 2 * n, n : 2 * n] = -minv @ Bbar
    a[n : 2 * n, 2 * n :] = minv
    big = expm(a * dt)
    return big[: 2 * n, : 2 * n].copy(), big[: 2 * n, 2 * n :].copy()


_STEP = None  # kernels.impedance.impedance_step, once loaded
_K = None  # the kernels.impedance module (its layout constants)


def _load_kernel() -> None:
    global _STEP, _K
    if _STEP is None:
        from ..kernels import impedance

        _STEP, _K = impedance.impedance_step, impedance


class ImpedanceLayer:
    """Trajectory generator and adaptive controller of one side.

    ``theta_hat0`` is the initial parameter estimate (kg m^2), possibly wrong; it adapts
    by (7)/(9) with gain ``Gam``. The per-tick arithmetic is the compiled kernel
    :func:`teleop_gym.kernels.impedance.impedance_step` (docs/design.md section 14).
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
        # the kernel (numba) is loaded when the first layer is built, not at import
        _load_kernel()
        self.dt = dt
        self.theta_hat0 = theta_hat0.copy()
        # the kernel's rows (kernels.impedance's layout): the parameters and the state, of which
        # _zd and _th are views
        k = _K
        self._params = np.zeros(k.PARAMS)
        gain, gam, lam = ((gains.K_m, gains.Gam_m, gains.Lam_m) if s == "m"
                          else (gains.K_s, gains.Gam_s, gains.Lam_s))  # fmt: skip
        for at, value in ((k.MINV, np.linalg.inv(gains.Mbar(s))), (k.BBAR, gains.Bbar(s)),
                          (k.GAIN, gain), (k.GAM, -dt * gam), (k.LAM, lam),
                          (k.PHIG, np.hstack([self.Phi, self.Gam_u]))):  # fmt: skip
            self._params[at : at + value.size] = value.ravel()
        self._params[k.SIGN] = self.sign
        self._state = np.zeros(k.STATE)
        self._zd = self._state[k.ZD : k.ZD + 4]
        self._th = self._state[k.TH : k.TH + 3]
        self._th[:] = theta_hat0
        self._tau = np.empty(2)

    def __setstate__(self, state: dict) -> None:
        # a copy or an unpickled layer: _zd and _th must be views of *its* state row again
        # (deepcopy and pickle copy each array on its own, so the views would come back as
        # detached arrays that the kernel never updates)
        self.__dict__.update(state)
        _load_kernel()
        k = _K
        self._zd = self._state[k.ZD : k.ZD + 4]
        self._th = self._state[k.TH : k.TH + 3]

    def _bind(self, state: np.ndarray, params: np.ndarray) -> None:
        """Keep the state and parameters in ``state`` and ``params`` (a half's kernel rows,
        kernels.impedance's layouts): the values copied there, ``_zd`` and ``_th`` views."""
        state[:] = self._state
        params[:] = self._params
        self._state, self._params = state, params
        k = _K
        self._zd = state[k.ZD : k.ZD + 4]
        self._th = state[k.TH : k.TH + 3]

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
        self._zd[:] = (float(q0[0]), float(q0[1]), float(dq0[0]), float(dq0[1]))
        self._th[:] = self.theta_hat0

    def torque(self, q: np.ndarray, dq: np.ndarray, tau_ext: np.ndarray, tau_c) -> np.ndarray:
        """Joint torque for coupling torque ``tau_c`` (N m); advances ``z_d`` and ``theta_hat``
        (the compiled kernel :func:`teleop_gym.kernels.impedance.impedance_step`)."""
        c1, c2 = tau_c
        tau = self._tau
        (q1, q2), (w1, w2), (x1, x2) = q.tolist(), dq.tolist(), tau_ext.tolist()
        _STEP(self._state, 0, self._params, 0, q1, q2, w1, w2, x1, x2, float(c1), float(c2),
              tau, 0)  # fmt: skip
        return tau.copy()
