# Controller gains of eq (40) and the linear matrices built from them (eqs 20-25, 30), errata fixed.
"""Gains of the predictive PD controller and the matrices derived from them.

All matrices are in SI units: ``Mbar`` kg m^2 (joint space), ``Bbar`` and ``Kd`` N m s/rad,
``Kp`` N m/rad, ``K`` N m s/rad, ``Lam`` 1/s, ``Gam`` (adaptation gain), ``E`` 1/s.
State vectors ``z = [q; dq]`` are ordered ``(q1, q2, dq1, dq2)``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import checks

__all__ = ["PAPER_E", "Gains"]

N = 2  # joints per arm

# E_m = E_s of the paper (section 5), kron([[-0.3196, 0.2615], [0.2635, -0.3031]], I2).
PAPER_E = np.kron(np.array([[-0.3196, 0.2615], [0.2635, -0.3031]]), np.eye(N))


def _diag(*values: float) -> np.ndarray:
    return np.diag(np.array(values, dtype=float))


@dataclass(frozen=True)
class Gains:
    """Every gain of eq (40) plus the predictor correction gains ``E_m``, ``E_s``.

    Any field may be overridden; arrays are validated for shape, finiteness, symmetry and
    positive definiteness, and the predictor matrices ``A_i`` and ``A_i + E_i`` for being
    Hurwitz. A 1-D value of length 2 (3 for ``Gam``) is read as a diagonal.
    """

    Mbar_m: np.ndarray = field(default_factory=lambda: _diag(1.5, 0.5))
    Mbar_s: np.ndarray = field(default_factory=lambda: _diag(1.5, 0.5))
    Bbar_m: np.ndarray = field(default_factory=lambda: _diag(1.5, 0.5))
    Bbar_s: np.ndarray = field(default_factory=lambda: _diag(1.5, 0.5))
    Kp: np.ndarray = field(default_factory=lambda: _diag(6.0, 2.0))
    Kd: np.ndarray = field(default_factory=lambda: _diag(6.0, 2.0))
    K_m: np.ndarray = field(default_factory=lambda: _diag(10.0, 5.0))
    K_s: np.ndarray = field(default_factory=lambda: _diag(10.0, 5.0))
    Gam_m: np.ndarray = field(default_factory=lambda: np.eye(3))
    Gam_s: np.ndarray = field(default_factory=lambda: np.eye(3))
    Lam_m: np.ndarray = field(default_factory=lambda: _diag(5.0, 3.0))
    Lam_s: np.ndarray = field(default_factory=lambda: _diag(5.0, 3.0))
    E_m: np.ndarray = field(default_factory=lambda: PAPER_E.copy())
    E_s: np.ndarray = field(default_factory=lambda: PAPER_E.copy())

    _SQUARE = {"Gam_m": 3, "Gam_s": 3, "E_m": 2 * N, "E_s": 2 * N}
    _NOT_PD = ("E_m", "E_s")  # E may be any matrix that keeps A + E Hurwitz

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            size = self._SQUARE.get(f.name, N)
            try:
                value = np.array(getattr(self, f.name), dtype=float)
            except (TypeError, ValueError):
                raise ValueError(
                    f"gain {f.name} must be a matrix of numbers, actual value: "
                    f"{getattr(self, f.name)!r}"
                ) from None
            if value.ndim == 1 and f.name not in self._NOT_PD:
                value = np.diag(value)
            if value.shape != (size, size):
                raise ValueError(
                    f"gain {f.name} must be a {size}x{size} matrix (or a length-{size} "
                    f"diagonal), actual shape: {value.shape}"
                )
            if not np.all(np.isfinite(value)):
                raise ValueError(f"gain {f.name} must be finite, actual value: {value.tolist()}")
            if f.name not in self._NOT_PD:
                if not np.allclose(value, value.T, atol=1e-12):
                    raise ValueError(
                        f"gain {f.name} must be symmetric, actual value: {value.tolist()}"
                    )
                eig = np.linalg.eigvalsh(value)
                if eig.min() <= 0:
                    raise ValueError(
                        f"gain {f.name} must be positive definite, actual value: {value.tolist()}"
                        f" (eigenvalues {eig.tolist()})"
                    )
            value.setflags(write=False)
            object.__setattr__(self, f.name, value)
        for side in ("m", "s"):
            a = self.A(side)
            for name, mat in ((f"A_{side}", a), (f"A_{side} + E_{side}", a + self.E(side))):
                eig = np.linalg.eigvals(mat)
                if eig.real.max() >= 0:
                    raise ValueError(
                        f"{name} must be Hurwitz (all eigenvalues with negative real part), "
                        f"actual eigenvalues: {np.round(eig, 6).tolist()}"
                    )

    @classmethod
    def from_spec(cls, spec: Any) -> Gains:
        """The gains a user's ``spec`` asks for, parsed in one place for every caller.

        ``None``: eq (40) (``Gains()``); a :class:`Gains`: itself; a dict: overrides of eq (40)
        by field name, e.g. ``{"Kp": [8.0, 3.0]}`` (unknown names are refused with the list of
        the known ones). Anything else is a ``ValueError``.
        """
        if spec is None:
            return cls()
        if isinstance(spec, Gains):
            return spec
        if isinstance(spec, Mapping):
            checks.keys("gains", spec, [f.name for f in dataclasses.fields(cls)])
            return cls(**spec)
        raise ValueError(
            f"gains must be None, a Gains or a dict of overrides of eq (40), actual value: {spec!r}"
        )

    @classmethod
    def paper(cls, **overrides) -> Gains:
        """Eq (40) with optional overrides, e.g. ``Gains.paper(E_m=np.zeros((4, 4)))``."""
        return cls(**overrides)

    def replace(self, **overrides) -> Gains:
        return dataclasses.replace(self, **overrides)

    def scaled_impedance(self, factor: float) -> Gains:
        """``Mbar``, ``Bbar`` of both sides times ``factor`` (the paper's last paragraph)."""
        checks.positive("impedance scale factor", factor)
        return self.replace(
            Mbar_m=self.Mbar_m * factor,
            Mbar_s=self.Mbar_s * factor,
            Bbar_m=self.Bbar_m * factor,
            Bbar_s=self.Bbar_s * factor,
        )

    # --- matrices of the linear (impedance-shaped) system, eqs (20)-(25) -----------------

    def Mbar(self, side: str) -> np.ndarray:
        return self.Mbar_m if _side(side) == "m" else self.Mbar_s

    def Bbar(self, side: str) -> np.ndarray:
        return self.Bbar_m if _side(side) == "m" else self.Bbar_s

    def E(self, side: str) -> np.ndarray:
        return self.E_m if _side(side) == "m" else self.E_s

    def A(self, side: str) -> np.ndarray:
        """``A_i = [[0, I], [-Mbar^-1 Kp, -Mbar^-1 (Bbar + Kd)]]``."""
        minv = np.linalg.inv(self.Mbar(side))
        return np.block(
            [[np.zeros((N, N)), np.eye(N)], [-minv @ self.Kp, -minv @ (self.Bbar(side) + self.Kd)]]
        )

    def A_full(self) -> np.ndarray:
        """Block-diagonal ``A = diag(A_m, A_s)`` of the prediction-error dynamics (24)."""
        return _blkdiag(self.A("m"), self.A("s"))

    def E_full(self) -> np.ndarray:
        """Block-diagonal ``E = diag(E_m, E_s)`` of (24)."""
        return _blkdiag(self.E_m, self.E_s)

    def A_e(self) -> np.ndarray:
        """``A_e`` of (30) for ``X_d = [dq_md; dq_sd; q_md - q_sd]``; (2,3) block uses Mbar_s."""
        mm, ms = np.linalg.inv(self.Mbar_m), np.linalg.inv(self.Mbar_s)
        eye, zero = np.eye(N), np.zeros((N, N))
        return np.block(
            [
                [-mm @ (self.Bbar_m + self.Kd), mm @ self.Kd, -mm @ self.Kp],
                [ms @ self.Kd, -ms @ (self.Bbar_s + self.Kd), ms @ self.Kp],
                [eye, -eye, zero],
            ]
        )

    def B_e(self) -> np.ndarray:
        """``B_e`` of (30), input ``[tau_op; -tau_env]``."""
        zero = np.zeros((N, N))
        return np.block(
            [
                [np.linalg.inv(self.Mbar_m), zero],
                [zero, np.linalg.inv(self.Mbar_s)],
                [zero, zero],
            ]
        )

    def D_e(self) -> np.ndarray:
        """``D_e`` of (30), input ``z~_d = [z~_md; z~_sd]``; (2,2) block uses Mbar_s."""
        mm, ms = np.linalg.inv(self.Mbar_m), np.linalg.inv(self.Mbar_s)
        zero = np.zeros((N, N))
        return np.block(
            [
                [zero, zero, mm @ self.Kp, mm @ self.Kd],
                [ms @ self.Kp, ms @ self.Kd, zero, zero],
                [zero, zero, zero, zero],
            ]
        )


def _side(side: str) -> str:
    """``"m"`` or ``"s"`` for a side named ``"master"``/``"m"`` or ``"slave"``/``"s"``."""
    return checks.choice("side", side, ("master", "slave", "m", "s"))[0]


def _blkdiag(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0] + b.shape[0], a.shape[1] + b.shape[1]))
    out[: a.shape[0], : a.shape[1]] = a
    out[a.shape[0] :, a.shape[1] :] = b
    return out
