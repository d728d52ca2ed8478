# Stability certificates (cvxpy): Lemma 2 (26)-(28) as corrected, Theorem 1 LMI (33), E design.
"""LMI certificates of the predictive PD teleoperator.

* :func:`lemma2` — Lemma 2, LMI (26)-(28), for the prediction-error dynamics (24)
  ``dz~ = A z~ + E z~(t - T) + d`` with ``0 <= T(t) <= T*`` and ``dT/dt <= T+``.
  Corrections (DESIGN.md section 2): block (3,3) is ``psi_2`` (the paper prints ``psi_1``
  twice), block (4,4) is ``-gamma^2 T*^-1 I``, and block (1,1) is ``Xi + I`` so that a
  feasible point gives ``dV_p <= -|z~|^2 + gamma^2 (...)|d|^2``, which is what the proof of
  Theorem 1 uses. Written out, with all blocks 8x8::

      [[Xi + I,  P1 E,  P1 E,  P1 E,            P1       ],
       [E^T P1,  psi_1, 0,     0,               0        ],
       [E^T P1,  0,     psi_2, 0,               0        ],
       [E^T P1,  0,     0,     -g T*^-1 I,      0        ],
       [P1,      0,     0,     0,               -g I     ]]  < 0,      g = gamma^2,

      Xi    = (A + E)^T P1 + P1 (A + E) + T* r1 A^T A + (T*/(1 - T+) + T*) r2 E^T E
      psi_1 = -r1 (1 - T+) T*^-1 I,    psi_2 = -r2 (1 - T+)^2 T*^-1 I.

  For fixed ``E`` every block is affine in ``(P1, r1, r2, g)``, so minimising ``g`` is an SDP.
* :func:`feasible_any_gamma` / :func:`max_feasible_t_max` — the LMI holds for *some* gamma
  iff (Schur complement, ``g -> infinity``; the ``+I`` is then absorbed by scaling ``P1``)
  the upper-left 3x3-block part, without ``+I``, is strictly feasible. That homogeneous test is
  solved normalised (``trace P1 = 1``, maximise the margin ``t``), which stays well posed
  near the feasibility boundary where the minimal gamma blows up.
* :func:`theorem1`, :func:`theorem1_tradeoff` — the bounded-real LMI (33) with ``A_e``,
  ``B_e``, ``D_e`` of (30) (errata fixed in :class:`~teleop_gym.control.gains.Gains`); it does
  not depend on the delay.
* :func:`design_E` — minimise gamma of Lemma 2 over ``(P1, Y = P1 E, r1, r2)``; see there for
  how the term ``r2 E^T E`` (not linear in ``Y``) is handled.

Every result is checked a posteriori with numpy: the LMI matrix is rebuilt from the
solver's values and its largest eigenvalue must be below ``-margin``; the solver's status
is reported but not trusted. Units: ``t_max`` (T*) in seconds, ``t_rate`` (T+) dimensionless.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from teleop_gym.control.gains import Gains

__all__ = [
    "SOLVERS",
    "DesignEResult",
    "Lemma2Result",
    "Theorem1Result",
    "design_E",
    "eigenvalues",
    "feasible_any_gamma",
    "lemma2",
    "lemma2_matrix",
    "main",
    "max_feasible_t_max",
    "theorem1",
    "theorem1_matrix",
    "theorem1_tradeoff",
]

SOLVERS = ("CLARABEL", "SCS")
MARGIN = 1e-7  # a posteriori: largest eigenvalue of an LMI matrix must be below -MARGIN
_SOLVE_MARGIN = 10 * MARGIN  # what the solver is asked for, so that the check has slack
_BACKOFF = 1.001  # on a failed check of a minimum, gamma^2 is relaxed by this factor once
_SCS_OPTS = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 20_000}
_OK = ("optimal", "optimal_inaccurate")

Array = np.ndarray


# --- input checks ----------------------------------------------------------------------------


def _check_delay(t_max: float, t_rate: float) -> tuple[float, float]:
    t_max, t_rate = float(t_max), float(t_rate)
    if not (math.isfinite(t_max) and t_max > 0):
        raise ValueError(f"t_max (T*, s) must be finite and > 0, actual value: {t_max}")
    if not (math.isfinite(t_rate) and 0 <= t_rate < 1):
        raise ValueError(f"t_rate (T+) must satisfy 0 <= t_rate < 1, actual value: {t_rate}")
    return t_max, t_rate


def _check_solver(solver: str) -> str:
    name = str(solver).upper()
    if name not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, actual value: {solver!r}")
    return name


def _check_gamma(gamma: float | None, name: str = "gamma") -> float | None:
    if gamma is None:
        return None
    gamma = float(gamma)
    if not (math.isfinite(gamma) and gamma > 0):
        raise ValueError(f"{name} must be finite and > 0, actual value: {gamma}")
    return gamma


def _check_E(gains: Gains, E: Array | None) -> Array:
    if E is None:
        return gains.E_full()
    E = np.asarray(E, dtype=float)
    if E.shape != (8, 8) or not np.all(np.isfinite(E)):
        raise ValueError(f"E must be a finite 8x8 matrix diag(E_m, E_s), got shape {E.shape}")
    return E


# --- solving -----------------------------------------------------------------------------------


def _solve(problem: cp.Problem, solver: str) -> tuple[str, float]:
    """Solve, returning (cvxpy status or 'solver_error: ...', wall time in s); never raises."""
    opts = _SCS_OPTS if solver == "SCS" else {}
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": the status says so, and the numpy check decides
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=solver, **opts)
        status = str(problem.status)
    except cp.error.SolverError as exc:
        status = f"solver_error: {exc}"
    return status, time.perf_counter() - start


def _sym(expr: cp.Expression) -> cp.Expression:
    return (expr + expr.T) / 2


def _max_eig(matrix: Array) -> float:
    return float(np.linalg.eigvalsh((matrix + matrix.T) / 2).max())


# --- Lemma 2 -----------------------------------------------------------------------------------


def _c1_blocks(A, E, P1, r1, r2, g, t_max, t_rate, identity, n_blocks=5):
    """Blocks of C1 in (26); works for numpy values and cvxpy expressions alike.

    ``identity`` is the weight of the ``+I`` in block (1,1): 1 or 0 (``strict_decrease``), or
    a cvxpy variable in the scaled minimisation. ``g`` may be None when ``n_blocks == 3`` (the
    gamma-free part). ``E`` is numeric.
    """
    n = A.shape[0]
    eye, zero = np.eye(n), np.zeros((n, n))
    AE = A + E
    xi = (
        AE.T @ P1
        + P1 @ AE
        + t_max * r1 * (A.T @ A)
        + (t_max / (1 - t_rate) + t_max) * r2 * (E.T @ E)
    )
    xi = xi + identity * eye
    pe = P1 @ E
    ep = E.T @ P1
    psi_1 = -r1 * (1 - t_rate) / t_max * eye
    psi_2 = -r2 * (1 - t_rate) ** 2 / t_max * eye
    rows = [[xi, pe, pe], [ep, psi_1, zero], [ep, zero, psi_2]]
    if n_blocks == 3:
        return rows
    rows[0] += [pe, P1]
    rows[1] += [zero, zero]
    rows[2] += [zero, zero]
    rows.append([ep, zero, zero, -g / t_max * eye, zero])
    rows.append([P1, zero, zero, zero, -g * eye])
    return rows


def lemma2_matrix(
    A: Array,
    E: Array,
    P1: Array,
    r1: float,
    r2: float,
    gamma: float,
    t_max: float,
    t_rate: float,
    strict_decrease: bool = True,
) -> Array:
    """The 40x40 matrix C1 of (26) (corrected) at given numeric values; negative definite = OK."""
    rows = _c1_blocks(A, E, P1, r1, r2, gamma**2, t_max, t_rate, float(strict_decrease))
    return np.block(rows)


@dataclass(frozen=True)
class Lemma2Result:
    """Outcome of :func:`lemma2`.

    ``feasible`` is True only if the solver succeeded *and* the rebuilt LMI matrix passed the
    numpy check (``max_eig < -margin``, ``P1 > 0``, ``r1, r2 > 0``). ``min_gamma`` is the
    smallest verified gamma (None for a fixed-gamma test or when infeasible); ``gamma`` the
    gamma at which the returned certificate holds.
    """

    feasible: bool
    min_gamma: float | None
    gamma: float | None
    status: str
    P1: Array | None
    r1: float | None
    r2: float | None
    max_eig: float | None
    solver: str
    t_max: float
    t_rate: float
    solve_time_s: float


def _lemma2_min_problem(A, E, t_max, t_rate):
    """Minimal gamma, solved scaled: ``C1(P1, r, g) = C^(P^, r^, mu) / mu`` with ``mu = 1/g``,
    ``P^ = mu P1``, ``r^ = mu r``. ``C^`` has ``mu I`` in block (1,1) and ``-I`` (no g) in
    blocks (4,4), (5,5), so it is linear in ``(P^, r^, mu)``; maximising ``mu`` keeps every
    variable O(1) even near the feasibility boundary, where gamma -> infinity. The margins
    are scaled by ``mu`` so that they mean the same for C1, P1, r as unscaled."""
    n = A.shape[0]
    P1, r1, r2, mu = (
        cp.Variable((n, n), symmetric=True),
        cp.Variable(),
        cp.Variable(),
        cp.Variable(),
    )
    c1 = cp.bmat(_c1_blocks(A, E, P1, r1, r2, 1.0, t_max, t_rate, mu))
    cons = [
        _sym(c1) + _SOLVE_MARGIN * mu * np.eye(c1.shape[0]) << 0,
        P1 >> _SOLVE_MARGIN * mu * np.eye(n),
        r1 >= _SOLVE_MARGIN * mu,
        r2 >= _SOLVE_MARGIN * mu,
        mu >= -1,  # mu < 0 means no gamma; allowing it keeps a strictly feasible point (Slater)
    ]
    return cp.Problem(cp.Maximize(mu), cons), P1, r1, r2, mu


def _lemma2_problem(A, E, t_max, t_rate, strict_decrease, g_fixed):
    n = A.shape[0]
    P1 = cp.Variable((n, n), symmetric=True)
    r1, r2 = cp.Variable(), cp.Variable()
    g = g_fixed
    c1 = cp.bmat(_c1_blocks(A, E, P1, r1, r2, g, t_max, t_rate, float(strict_decrease)))
    size = c1.shape[0]
    cons = [P1 >> _SOLVE_MARGIN * np.eye(n), r1 >= _SOLVE_MARGIN, r2 >= _SOLVE_MARGIN]
    # At fixed gamma: push the largest eigenvalue down (bounded below by -1). The problem is
    # always feasible, so "infeasible" is read off the margin, not off a solver failure, and
    # the point returned lies inside the LMI region rather than on its boundary.
    s = cp.Variable()
    cons += [_sym(c1) << s * np.eye(size), s >= -1]
    return cp.Problem(cp.Minimize(s), cons), P1, r1, r2


def lemma2(
    gains: Gains,
    t_max: float,
    t_rate: float,
    E: Array | None = None,
    gamma: float | None = None,
    solver: str = "CLARABEL",
    strict_decrease: bool = True,
) -> Lemma2Result:
    """Lemma 2 (26)-(28), corrected, for delay bound ``t_max`` (T*, s) and rate bound ``t_rate``.

    ``E`` is the 8x8 ``diag(E_m, E_s)`` (default: the gains' own). With ``gamma`` given the LMI
    is tested at that gamma (the largest eigenvalue is minimised, so a failure is a measured
    margin, not a solver crash); without, gamma is minimised, solved as ``max 1/gamma^2`` in
    scaled variables (see ``_lemma2_min_problem``) and relaxed once by ``_BACKOFF`` if the
    boundary point fails the numpy check. ``strict_decrease=False`` drops the ``+I`` of block
    (1,1): a pure feasibility test. That LMI is homogeneous in ``(P1, r1, r2, g)``, so its gamma
    means nothing (the infimum is 0 by scaling) and ``gamma=None`` runs
    :func:`feasible_any_gamma` (the returned ``P1, r1, r2, max_eig`` then belong to its
    normalised 3x3-block LMI).
    """
    t_max, t_rate = _check_delay(t_max, t_rate)
    solver = _check_solver(solver)
    gamma = _check_gamma(gamma)
    E = _check_E(gains, E)
    A = gains.A_full()

    if gamma is None and not strict_decrease:
        ok, _, info = feasible_any_gamma(gains, t_max, t_rate, E=E, solver=solver, details=True)
        return Lemma2Result(
            ok, None, None, info["status"], info["P1"], info["r1"], info["r2"],
            info["max_eig"], solver, t_max, t_rate, info["solve_time_s"],
        )  # fmt: skip

    minimise = gamma is None
    if minimise:
        prob, P1s, r1s, r2s, mu = _lemma2_min_problem(A, E, t_max, t_rate)
    else:
        g_val = gamma**2
        prob, P1, r1, r2 = _lemma2_problem(A, E, t_max, t_rate, strict_decrease, g_val)
    status, elapsed = _solve(prob, solver)
    if status not in _OK:
        return Lemma2Result(
            False, None, None, status, None, None, None, None, solver, t_max, t_rate, elapsed
        )
    if minimise:
        mu_val = float(mu.value)
        if not mu_val > 0:
            status = f"{status}; max 1/gamma^2 = {mu_val:.3g}: no gamma makes the LMI hold"
            return Lemma2Result(
                False, None, None, status, None, None, None, None, solver, t_max, t_rate, elapsed
            )
        g_val = 1.0 / mu_val
        P1, r1, r2 = (_Scaled(v.value / mu_val) for v in (P1s, r1s, r2s))
    result = _verify_lemma2(A, E, P1.value, r1.value, r2.value, g_val, t_max, t_rate,
                            strict_decrease)  # fmt: skip
    if not result[0] and minimise:
        # The minimiser sits on the boundary; relax gamma^2 once and ask for an interior point.
        g_val *= _BACKOFF
        prob, P1, r1, r2 = _lemma2_problem(A, E, t_max, t_rate, strict_decrease, g_val)
        status2, elapsed2 = _solve(prob, solver)
        elapsed += elapsed2
        status = f"{status}; backoff: {status2}"
        if status2 in _OK:
            result = _verify_lemma2(A, E, P1.value, r1.value, r2.value, g_val, t_max, t_rate,
                                    strict_decrease)  # fmt: skip
    ok, max_eig = result
    if not ok:
        status = f"{status}; LMI not negative definite (max eig {max_eig:.3g} >= -{MARGIN:g})"
        return Lemma2Result(
            False, None, None, status, None, None, None, max_eig, solver, t_max, t_rate, elapsed
        )
    gam = math.sqrt(g_val)
    return Lemma2Result(
        True, gam if minimise else None, gam, status, np.array(P1.value), float(r1.value),
        float(r2.value), max_eig, solver, t_max, t_rate, elapsed,
    )  # fmt: skip


@dataclass(frozen=True)
class _Scaled:
    """A solved value in the shape of a cvxpy variable (``.value``)."""

    value: Array


def _verify_lemma2(A, E, P1, r1, r2, g, t_max, t_rate, strict_decrease) -> tuple[bool, float]:
    if P1 is None or r1 is None or r2 is None:
        return False, math.inf
    P1 = (np.asarray(P1) + np.asarray(P1).T) / 2
    r1, r2 = float(r1), float(r2)
    c1 = np.block(_c1_blocks(A, E, P1, r1, r2, g, t_max, t_rate, float(strict_decrease)))
    max_eig = _max_eig(c1)
    ok = max_eig < -MARGIN and np.linalg.eigvalsh(P1).min() > 0 and r1 > 0 and r2 > 0
    return bool(ok), max_eig


def feasible_any_gamma(
    gains: Gains,
    t_max: float,
    t_rate: float,
    E: Array | None = None,
    solver: str = "CLARABEL",
    details: bool = False,
):
    """Whether Lemma 2 holds for *some* gamma, and the normalised margin ``t``.

    Solves ``max t`` s.t. ``C1_3x3 <= -t I``, ``P1 >= t I``, ``r1, r2 >= t``, ``trace P1 = 1``
    (``C1_3x3``: upper-left three block rows of (26) without ``+I``). Feasible iff ``t > MARGIN``
    and the numpy check of the rebuilt matrix passes. Returns ``(feasible, t)``, plus a dict
    of the certificate if ``details``.
    """
    t_max, t_rate = _check_delay(t_max, t_rate)
    solver = _check_solver(solver)
    E = _check_E(gains, E)
    A = gains.A_full()
    n = A.shape[0]
    P1 = cp.Variable((n, n), symmetric=True)
    r1, r2, t = cp.Variable(), cp.Variable(), cp.Variable()
    c3 = cp.bmat(_c1_blocks(A, E, P1, r1, r2, None, t_max, t_rate, 0.0, n_blocks=3))
    cons = [
        _sym(c3) << -t * np.eye(3 * n),
        P1 >> t * np.eye(n),
        r1 >= t,
        r2 >= t,
        cp.trace(P1) == 1,
    ]
    prob = cp.Problem(cp.Maximize(t), cons)
    status, elapsed = _solve(prob, solver)
    info = {"status": status, "P1": None, "r1": None, "r2": None, "max_eig": None,
            "solve_time_s": elapsed}  # fmt: skip
    ok, margin = False, -math.inf
    if status in _OK and t.value is not None:
        margin = float(t.value)
        P1v = (P1.value + P1.value.T) / 2
        c3v = np.block(
            _c1_blocks(A, E, P1v, float(r1.value), float(r2.value), None, t_max, t_rate, 0.0, 3)
        )
        max_eig = _max_eig(c3v)
        ok = bool(
            margin > MARGIN
            and max_eig < -MARGIN
            and np.linalg.eigvalsh(P1v).min() > 0
            and min(r1.value, r2.value) > 0
        )
        info.update(P1=P1v, r1=float(r1.value), r2=float(r2.value), max_eig=max_eig)
        if not ok:
            info["status"] = f"{status}; margin {margin:.3g} or numpy check failed"
    return (ok, margin, info) if details else (ok, margin)


def max_feasible_t_max(
    gains: Gains,
    t_rate: float,
    E: Array | None = None,
    solver: str = "CLARABEL",
    upper: float = 10.0,
    tol: float = 1e-3,
) -> float:
    """Largest T* (s) at which Lemma 2 holds for some gamma, at rate bound ``t_rate``.

    Bisection on ``[0, upper]`` with :func:`feasible_any_gamma` until the bracket is shorter
    than ``tol`` (s); returns the feasible end of the bracket, so the value is a certified
    lower estimate within ``tol`` of the boundary. Returns ``upper`` if feasible there, 0.0
    if infeasible at ``tol``. Feasibility is monotone in T* (every T*-dependent term of the
    Schur-complemented LMI grows with T*) and in T+, so bisection is sound, and the result
    is non-increasing in ``t_rate``; the same inputs give the same bisection path and value.
    """
    if not (math.isfinite(upper) and upper > 0):
        raise ValueError(f"upper must be finite and > 0, actual value: {upper}")
    if not (math.isfinite(tol) and 0 < tol < upper):
        raise ValueError(f"tol must satisfy 0 < tol < upper, actual value: {tol}")
    _check_delay(upper, t_rate)
    solver = _check_solver(solver)

    def feasible(t: float) -> bool:
        return feasible_any_gamma(gains, t, t_rate, E=E, solver=solver)[0]

    if feasible(upper):
        return float(upper)
    if not feasible(tol):
        return 0.0
    lo, hi = tol, float(upper)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return lo


# --- Theorem 1 ---------------------------------------------------------------------------------


def _thm1_blocks(Ae, Be, De, P2, g1, g2):
    n, m, k = Ae.shape[0], Be.shape[1], De.shape[1]
    return [
        [Ae.T @ P2 + P2 @ Ae + np.eye(n), P2 @ Be, P2 @ De],
        [Be.T @ P2, -g1 * np.eye(m), np.zeros((m, k))],
        [De.T @ P2, np.zeros((k, m)), -g2 * np.eye(k)],
    ]


def theorem1_matrix(gains: Gains, P2: Array, gamma1: float, gamma2: float) -> Array:
    """The 18x18 matrix of LMI (33) at numeric values; negative definite = OK."""
    return np.block(_thm1_blocks(gains.A_e(), gains.B_e(), gains.D_e(), P2, gamma1**2, gamma2**2))


@dataclass(frozen=True)
class Theorem1Result:
    """Outcome of :func:`theorem1`; ``feasible`` requires the numpy check to pass."""

    feasible: bool
    gamma1: float | None
    gamma2: float | None
    status: str
    P2: Array | None
    max_eig: float | None
    solver: str
    solve_time_s: float

    @property
    def min_gamma(self) -> float | None:
        """With ``gamma1 = gamma2`` (as :func:`theorem1` solves), their common value."""
        return self.gamma2


def _theorem1_solve(gains: Gains, g1_fixed: float | None, solver: str) -> Theorem1Result:
    Ae, Be, De = gains.A_e(), gains.B_e(), gains.D_e()
    n = Ae.shape[0]

    def build(g_value):
        P2 = cp.Variable((n, n), symmetric=True)
        g2 = cp.Variable() if g_value is None else g_value
        g1 = g2 if g1_fixed is None else g1_fixed
        lmi = cp.bmat(_thm1_blocks(Ae, Be, De, P2, g1, g2))
        cons = [_sym(lmi) << -_SOLVE_MARGIN * np.eye(lmi.shape[0]), P2 >> _SOLVE_MARGIN * np.eye(n)]
        obj = cp.Minimize(g2) if g_value is None else cp.Minimize(0)
        return cp.Problem(obj, cons), P2, g2

    def check(P2v, g2v):
        P2v = (P2v + P2v.T) / 2
        g1v = g2v if g1_fixed is None else g1_fixed
        max_eig = _max_eig(np.block(_thm1_blocks(Ae, Be, De, P2v, g1v, g2v)))
        return bool(max_eig < -MARGIN and np.linalg.eigvalsh(P2v).min() > 0), max_eig, P2v

    prob, P2, g2 = build(None)
    status, elapsed = _solve(prob, solver)
    if status not in _OK:
        return Theorem1Result(False, None, None, status, None, None, solver, elapsed)
    g2v = float(g2.value)
    ok, max_eig, P2v = check(P2.value, g2v)
    if not ok:
        g2v *= _BACKOFF
        prob, P2, _ = build(g2v)
        status2, elapsed2 = _solve(prob, solver)
        elapsed += elapsed2
        status = f"{status}; backoff: {status2}"
        if status2 in _OK:
            ok, max_eig, P2v = check(P2.value, g2v)
    if not ok:
        status = f"{status}; numpy check failed (max eig {max_eig:.3g})"
        return Theorem1Result(False, None, None, status, None, max_eig, solver, elapsed)
    g1v = g2v if g1_fixed is None else g1_fixed
    return Theorem1Result(
        True, math.sqrt(g1v), math.sqrt(g2v), status, P2v, max_eig, solver, elapsed
    )


def theorem1(gains: Gains, solver: str = "CLARABEL") -> Theorem1Result:
    """Smallest ``gamma = gamma1 = gamma2`` for which LMI (33) holds (delay-independent)."""
    return _theorem1_solve(gains, None, _check_solver(solver))


def theorem1_tradeoff(
    gains: Gains, gamma1_values: Sequence[float], solver: str = "CLARABEL"
) -> list[float | None]:
    """For each ``gamma1`` the smallest ``gamma2`` with LMI (33) feasible (None if none is)."""
    solver = _check_solver(solver)
    out: list[float | None] = []
    for value in gamma1_values:
        gamma1 = _check_gamma(value, "gamma1")
        res = _theorem1_solve(gains, gamma1**2, solver)
        out.append(res.gamma2 if res.feasible else None)
    return out


# --- eigenvalues -------------------------------------------------------------------------------


def eigenvalues(gains: Gains) -> dict[str, Array]:
    """Eigenvalues of ``A`` (predictor), ``A + E`` (Lemma 2's assumption) and ``A_e`` (30)."""

    def eig(m: Array) -> Array:
        values = np.linalg.eigvals(m)
        return values[np.lexsort((values.imag, values.real))]

    A = gains.A_full()
    return {"A": eig(A), "A_plus_E": eig(A + gains.E_full()), "A_e": eig(gains.A_e())}


# --- designing E -------------------------------------------------------------------------------


@dataclass(frozen=True)
class DesignEResult:
    """Outcome of :func:`design_E`.

    ``E`` (8x8) = ``diag(E_m, E_s)``; ``gamma`` is Lemma 2's minimal gamma *for that E*,
    re-solved and verified by :func:`lemma2`; ``design_gamma`` the (conservative) gamma of the
    last design LMI; ``start_gamma`` the verified gamma of the starting E; ``history`` the
    design gamma per iteration.
    """

    feasible: bool
    E: Array | None
    E_m: Array | None
    E_s: Array | None
    gamma: float | None
    design_gamma: float | None
    start_gamma: float | None
    iterations: int
    history: list[float]
    status: str
    solver: str
    solve_time_s: float


def design_E(
    gains: Gains,
    t_max: float,
    t_rate: float,
    E0: Array | None = None,
    solver: str = "CLARABEL",
    max_iter: int = 30,
    rtol: float = 1e-4,
) -> DesignEResult:
    """Minimise Lemma 2's gamma over ``E = diag(E_m, E_s)`` (with ``P1 = diag(P1_m, P1_s)``).

    With ``Y = P1 E`` every block of (26) is linear except ``c r2 E^T E = Y^T (P1 S^-1 P1)^-1 Y``
    (``c = T*/(1 - T+) + T*``, ``S = c r2 I``). By Schur complement it becomes an extra block
    row ``[Y, 0, 0, 0, 0, -P1 S^-1 P1]``; that block is still not linear, so it is replaced by
    the upper bound ``-P1 S^-1 P1 <= c r2 X^2 - X P1 - P1 X`` (from
    ``(P1 - S X)^T S^-1 (P1 - S X) >= 0``), valid for any symmetric ``X`` and tight at
    ``X = P1/(c r2)``. Each design LMI is therefore a *sufficient* condition (an SDP in
    ``P1, Y, r1, r2, g``). Iterating with ``X`` set from the previous solution (a
    convex-concave procedure) keeps the previous point feasible, so the design gamma is
    non-increasing. Start: ``E0`` (default the gains' E) with its Lemma 2 certificate, so the
    result is never worse than ``E0``. Stops when gamma improves by less than ``rtol``
    (relative) or after ``max_iter`` iterations. Finally E is fixed and :func:`lemma2` re-solved.
    """
    t_max, t_rate = _check_delay(t_max, t_rate)
    solver = _check_solver(solver)
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ValueError(f"max_iter must be an int >= 1, actual value: {max_iter!r}")
    E0 = _check_E(gains, E0)
    A = gains.A_full()
    n, h = A.shape[0], A.shape[0] // 2
    c = t_max / (1 - t_rate) + t_max
    total_time = 0.0

    start = lemma2(gains, t_max, t_rate, E=E0, solver=solver)
    total_time += start.solve_time_s
    if not start.feasible:
        return DesignEResult(
            False, None, None, None, None, None, None, 0, [],
            f"starting E infeasible in Lemma 2: {start.status}", solver, total_time,
        )  # fmt: skip
    P1_prev = _blockdiag_part(start.P1, h)
    r2_prev = start.r2
    E_best, g_best = E0, start.min_gamma**2
    history: list[float] = []
    status = "start"
    zero, eye = np.zeros((n, n)), np.eye(n)
    for _ in range(max_iter):
        X = P1_prev / (c * r2_prev)
        Pm, Ps = cp.Variable((h, h), symmetric=True), cp.Variable((h, h), symmetric=True)
        Ym, Ys = cp.Variable((h, h)), cp.Variable((h, h))
        zh = np.zeros((h, h))
        P1 = cp.bmat([[Pm, zh], [zh, Ps]])
        Y = cp.bmat([[Ym, zh], [zh, Ys]])
        r1, r2, g = cp.Variable(), cp.Variable(), cp.Variable()
        xi = (
            A.T @ P1 + P1 @ A + Y + Y.T + t_max * r1 * (A.T @ A) + eye
        )  # (27) with P1 E = Y, the r2 E^T E term moved to block 6
        psi_1 = -r1 * (1 - t_rate) / t_max * eye
        psi_2 = -r2 * (1 - t_rate) ** 2 / t_max * eye
        last = c * r2 * (X @ X) - X @ P1 - P1 @ X
        lmi = cp.bmat(
            [
                [xi, Y, Y, Y, P1, Y.T],
                [Y.T, psi_1, zero, zero, zero, zero],
                [Y.T, zero, psi_2, zero, zero, zero],
                [Y.T, zero, zero, -g / t_max * eye, zero, zero],
                [P1, zero, zero, zero, -g * eye, zero],
                [Y, zero, zero, zero, zero, last],
            ]
        )
        cons = [
            _sym(lmi) << -_SOLVE_MARGIN * np.eye(6 * n),
            P1 >> _SOLVE_MARGIN * eye,
            r1 >= _SOLVE_MARGIN,
            r2 >= _SOLVE_MARGIN,
        ]
        prob = cp.Problem(cp.Minimize(g), cons)
        status, elapsed = _solve(prob, solver)
        total_time += elapsed
        if status not in _OK:
            break
        P1v = (P1.value + P1.value.T) / 2
        E_new = np.linalg.solve(P1v, Y.value)
        g_new = float(g.value)
        history.append(math.sqrt(g_new))
        improved = g_new < g_best * (1 - rtol)
        if g_new < g_best:
            E_best, g_best = E_new, g_new
        P1_prev, r2_prev = P1v, float(r2.value)
        if not improved:
            break
    E_best = _blockdiag_part(E_best, h)
    final = lemma2(gains, t_max, t_rate, E=E_best, solver=solver)
    total_time += final.solve_time_s
    if not final.feasible or final.min_gamma > start.min_gamma:
        # the re-solve should only confirm or improve; fall back to the certified start
        E_best, final = E0, start
    return DesignEResult(
        True, E_best, E_best[:h, :h].copy(), E_best[h:, h:].copy(), final.min_gamma,
        history[-1] if history else None, start.min_gamma, len(history), history,
        f"last design solve: {status}; final lemma2: {final.status}", solver, total_time,
    )  # fmt: skip


def _blockdiag_part(M: Array, h: int) -> Array:
    out = np.zeros_like(M)
    out[:h, :h] = M[:h, :h]
    out[h:, h:] = M[h:, h:]
    return out


# --- command line ------------------------------------------------------------------------------


def _pairs(values: Array) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _report(t_max: float, t_rate: float, solver: str, upper: float, tol: float) -> dict:
    gains = Gains.paper()
    l2 = lemma2(gains, t_max, t_rate, solver=solver)
    t1 = theorem1(gains, solver=solver)
    eig = eigenvalues(gains)
    return {
        "t_max": t_max,
        "t_rate": t_rate,
        "solver": solver,
        "lemma2_feasible": l2.feasible,
        "lemma2_min_gamma": l2.min_gamma,
        "lemma2_status": l2.status,
        "theorem1_feasible": t1.feasible,
        "theorem1_min_gamma": t1.min_gamma,
        "eig_A": _pairs(eig["A"]),
        "eig_A_plus_E": _pairs(eig["A_plus_E"]),
        "eig_A_e": _pairs(eig["A_e"]),
        "max_feasible_t_max": max_feasible_t_max(
            gains, t_rate, solver=solver, upper=upper, tol=tol
        ),
        "max_feasible_t_max_tol": tol,
        "max_feasible_t_max_upper": upper,
    }


def _fmt_eigs(pairs: list[list[float]]) -> str:
    return ", ".join(f"{re:.4f}{im:+.4f}j" for re, im in pairs)


def main(argv: Sequence[str] | None = None, out: Callable[[str], None] = print) -> int:
    """``python -m teleop_gym.stability --t-max 0.35 --t-rate 0.1 [--json]`` (paper gains)."""
    parser = argparse.ArgumentParser(
        prog="python -m teleop_gym.stability",
        description="Lemma 2 / Theorem 1 certificates for the paper's gains (eq 40).",
    )
    parser.add_argument("--t-max", type=float, required=True, help="delay bound T* (s)")
    parser.add_argument("--t-rate", type=float, required=True, help="delay rate bound T+ (< 1)")
    parser.add_argument("--solver", default="CLARABEL", help=f"one of {SOLVERS}")
    parser.add_argument("--upper", type=float, default=10.0, help="T* search limit (s)")
    parser.add_argument("--tol", type=float, default=1e-3, help="T* bisection tolerance (s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    t_max, t_rate = _check_delay(args.t_max, args.t_rate)
    report = _report(t_max, t_rate, _check_solver(args.solver), args.upper, args.tol)
    if args.json:
        out(json.dumps(report))
        return 0
    rows = [
        ("T* (s)", f"{t_max:g}"),
        ("T+", f"{t_rate:g}"),
        ("solver", report["solver"]),
        ("Lemma 2 feasible", str(report["lemma2_feasible"])),
        ("Lemma 2 min gamma", f"{report['lemma2_min_gamma']}"),
        ("Theorem 1 min gamma", f"{report['theorem1_min_gamma']}"),
        (f"max feasible T* at T+ (s, tol {args.tol:g})", f"{report['max_feasible_t_max']:.4f}"),
        ("eig(A)", _fmt_eigs(report["eig_A"])),
        ("eig(A + E)", _fmt_eigs(report["eig_A_plus_E"])),
        ("eig(A_e)", _fmt_eigs(report["eig_A_e"])),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        out(f"{key:<{width}}  {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
