# Stability certificates (cvxpy): Lemma 2 (26)-(28) as corrected, Theorem 1 LMI (33), E design.
"""LMI certificates of the predictive PD teleoperator.

* :func:`lemma2` — Lemma 2, LMI (26)-(28), for the prediction-error dynamics (24)
  ``dz~ = A z~ + E z~(t - T) + d`` with ``0 <= T(t) <= T*`` and ``dT/dt <= T+``.
  Corrections (docs/design.md section 7): block (3,3) is ``psi_2`` (the paper prints ``psi_1``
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
* :func:`certificate` — cached yes/no/unknown answer "does Lemma 2 certify these declared
  delay bounds for these gains", for other modules (an env built many times solves once).

Every result is checked a posteriori with numpy: the LMI matrix is rebuilt from the
solver's values and its largest eigenvalue must be below ``-margin``; the solver's status
is reported but not trusted. Units: ``t_max`` (T*) in seconds, ``rate_max`` (T+) dimensionless.

Each solve has one of three outcomes (``outcome`` of the results):

* ``"feasible"``: a certificate that passed the numpy check, whatever the solver's status;
* ``"infeasible"``: the solver reported ``infeasible``; or it solved the (always feasible)
  margin problem to ``optimal`` accuracy and its optimum shows no margin; or, for Lemma 2, a
  Farkas certificate (a dual point, see ``_farkas_3x3``) verified with numpy proves that no
  gamma exists;
* ``"solver_failed"``: anything else (``*_inaccurate`` without a verified certificate either
  way, ``solver_error``, an exception, missing values, a solver optimum that the numpy check
  contradicts).

A failure is retried once with the other installed solver (CLARABEL preferred); if that fails
too it is reported as ``"solver_failed"``, never as infeasible. cvxpy is imported inside the
functions that solve, so importing this module does not import it.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from teleop_gym import checks
from teleop_gym.control.gains import Gains

if TYPE_CHECKING:
    import cvxpy as cp

__all__ = [
    "FEASIBLE",
    "INFEASIBLE",
    "SOLVERS",
    "SOLVER_FAILED",
    "DesignEResult",
    "Lemma2Result",
    "Theorem1Result",
    "certificate",
    "channel_certificate",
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
_FARKAS_MARGIN = 1e-9  # a Farkas (dual) certificate, trace 1, must have this much slack
_BACKOFF = 1.001  # on a failed check of a minimum, gamma^2 is relaxed by this factor once
_SCS_OPTS = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 20_000}
_OK = ("optimal", "optimal_inaccurate")
FEASIBLE, INFEASIBLE, SOLVER_FAILED = "feasible", "infeasible", "solver_failed"
_RETRY_ORDER = ("CLARABEL", "SCS")  # the solver a failure is retried with: first other one here

Array = np.ndarray


# --- input checks ----------------------------------------------------------------------------


def _check_solver(solver: str) -> str:
    name = str(solver).upper()
    if name not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, actual value: {solver!r}")
    return name


def _check_E(gains: Gains, E: Array | None) -> Array:
    if E is None:
        return gains.E_full()
    E = np.asarray(E, dtype=float)
    if E.shape != (8, 8) or not np.all(np.isfinite(E)):
        raise ValueError(f"E must be a finite 8x8 matrix diag(E_m, E_s), actual shape: {E.shape}")
    return E


# --- solving -----------------------------------------------------------------------------------


def _solve(problem: cp.Problem, solver: str) -> tuple[str, float]:
    """Solve, returning (cvxpy status or 'solver_error: ...', wall time in s); never raises.

    Any exception of the solve (a ``SolverError``, or anything a solver interface raises) is
    a solver failure, reported in the status, not an infeasibility.
    """
    import cvxpy as cp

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
    except Exception as exc:  # a crash inside a solver interface is a failure, reported
        status = f"solver_error: {type(exc).__name__}: {exc}"
    return status, time.perf_counter() - start


def _fallback_solver(solver: str) -> str | None:
    """The installed solver a failed solve of ``solver`` is retried with (None if none)."""
    import cvxpy as cp

    installed = set(cp.installed_solvers())
    return next((s for s in _RETRY_ORDER if s != solver and s in installed), None)


def _with_retry(attempt: Callable[[str], object], solver: str):
    """``attempt(solver)``; on ``outcome == SOLVER_FAILED`` once more with the other solver.

    ``attempt`` returns a frozen dataclass with ``outcome``, ``status``, ``solver`` and
    ``solve_time_s``. The answer of the retry is returned with both statuses and the summed
    time; if the retry fails too, the result stays ``SOLVER_FAILED`` (never infeasible).
    """
    first = attempt(solver)
    if first.outcome != SOLVER_FAILED:
        return first
    other = _fallback_solver(solver)
    if other is None:
        return dataclasses.replace(first, status=f"{solver}: {first.status}; no other solver")
    second = attempt(other)
    status = f"{solver} failed: {first.status}; retried with {other}: {second.status}"
    elapsed = first.solve_time_s + second.solve_time_s
    if second.outcome == SOLVER_FAILED:
        return dataclasses.replace(first, status=status, solve_time_s=elapsed)
    return dataclasses.replace(second, status=status, solve_time_s=elapsed)


def _has_values(*variables) -> bool:
    return all(v.value is not None and np.all(np.isfinite(v.value)) for v in variables)


def _sym(expr: cp.Expression) -> cp.Expression:
    return (expr + expr.T) / 2


def _max_eig(matrix: Array) -> float:
    return float(np.linalg.eigvalsh((matrix + matrix.T) / 2).max())


# --- Lemma 2 -----------------------------------------------------------------------------------


def _c1_blocks(A, E, P1, r1, r2, g, t_max, rate_max, identity, n_blocks=5):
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
        + (t_max / (1 - rate_max) + t_max) * r2 * (E.T @ E)
    )
    xi = xi + identity * eye
    pe = P1 @ E
    ep = E.T @ P1
    psi_1 = -r1 * (1 - rate_max) / t_max * eye
    psi_2 = -r2 * (1 - rate_max) ** 2 / t_max * eye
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
    rate_max: float,
    strict_decrease: bool = True,
) -> Array:
    """The 40x40 matrix C1 of (26) (corrected) at given numeric values; negative definite = OK."""
    rows = _c1_blocks(A, E, P1, r1, r2, gamma**2, t_max, rate_max, float(strict_decrease))
    return np.block(rows)


@dataclass(frozen=True)
class Lemma2Result:
    """Outcome of :func:`lemma2`.

    ``feasible`` is True only if the solver succeeded *and* the rebuilt LMI matrix passed the
    numpy check (``max_eig < -margin``, ``P1 > 0``, ``r1, r2 > 0``). ``min_gamma`` is the
    smallest verified gamma (None for a fixed-gamma test or when infeasible); ``gamma`` the
    gamma at which the returned certificate holds. ``outcome`` is ``"feasible"``,
    ``"infeasible"`` or ``"solver_failed"`` (then ``feasible`` is False but nothing is known:
    see ``status``); ``solver`` is the solver whose answer this is (after a retry, the other).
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
    rate_max: float
    solve_time_s: float
    outcome: str = SOLVER_FAILED


def _lemma2_min_problem(A, E, t_max, rate_max):
    """Minimal gamma, solved scaled: ``C1(P1, r, g) = C^(P^, r^, mu) / mu`` with ``mu = 1/g``,
    ``P^ = mu P1``, ``r^ = mu r``. ``C^`` has ``mu I`` in block (1,1) and ``-I`` (no g) in
    blocks (4,4), (5,5), so it is linear in ``(P^, r^, mu)``; maximising ``mu`` keeps every
    variable O(1) even near the feasibility boundary, where gamma -> infinity. The margins
    are scaled by ``mu`` so that they mean the same for C1, P1, r as unscaled."""
    import cvxpy as cp

    n = A.shape[0]
    P1, r1, r2, mu = (
        cp.Variable((n, n), symmetric=True),
        cp.Variable(),
        cp.Variable(),
        cp.Variable(),
    )
    c1 = cp.bmat(_c1_blocks(A, E, P1, r1, r2, 1.0, t_max, rate_max, mu))
    cons = [
        _sym(c1) + _SOLVE_MARGIN * mu * np.eye(c1.shape[0]) << 0,
        P1 >> _SOLVE_MARGIN * mu * np.eye(n),
        r1 >= _SOLVE_MARGIN * mu,
        r2 >= _SOLVE_MARGIN * mu,
        mu >= -1,  # mu < 0 means no gamma; allowing it keeps a strictly feasible point (Slater)
    ]
    return cp.Problem(cp.Maximize(mu), cons), P1, r1, r2, mu


def _lemma2_problem(A, E, t_max, rate_max, strict_decrease, g_fixed):
    import cvxpy as cp

    n = A.shape[0]
    P1 = cp.Variable((n, n), symmetric=True)
    r1, r2 = cp.Variable(), cp.Variable()
    g = g_fixed
    c1 = cp.bmat(_c1_blocks(A, E, P1, r1, r2, g, t_max, rate_max, float(strict_decrease)))
    size = c1.shape[0]
    cons = [P1 >> _SOLVE_MARGIN * np.eye(n), r1 >= _SOLVE_MARGIN, r2 >= _SOLVE_MARGIN]
    # At fixed gamma: push the largest eigenvalue down (bounded below by -1). The problem is
    # always feasible, so "infeasible" is read off the margin, not off a solver failure, and
    # the point returned lies inside the LMI region rather than on its boundary.
    s = cp.Variable()
    cons += [_sym(c1) << s * np.eye(size), s >= -1]
    return cp.Problem(cp.Minimize(s), cons), P1, r1, r2, s


def lemma2(
    gains: Gains,
    t_max: float,
    rate_max: float,
    E: Array | None = None,
    gamma: float | None = None,
    solver: str = "CLARABEL",
    strict_decrease: bool = True,
) -> Lemma2Result:
    """Lemma 2 (26)-(28), corrected, for delay bound ``t_max`` (T*, s) and rate bound ``rate_max``.

    ``E`` is the 8x8 ``diag(E_m, E_s)`` (default: the gains' own). With ``gamma`` given the LMI
    is tested at that gamma (the largest eigenvalue is minimised, so a failure is a measured
    margin, not a solver crash); without, gamma is minimised, solved as ``max 1/gamma^2`` in
    scaled variables (see ``_lemma2_min_problem``) and relaxed once by ``_BACKOFF`` if the
    boundary point fails the numpy check. ``strict_decrease=False`` drops the ``+I`` of block
    (1,1): a pure feasibility test. That LMI is homogeneous in ``(P1, r1, r2, g)``, so its gamma
    means nothing (the infimum is 0 by scaling) and ``gamma=None`` runs
    :func:`feasible_any_gamma` (the returned ``P1, r1, r2, max_eig`` then belong to its
    normalised 3x3-block LMI). An unverified solve that is not an accurate "no margin" is
    checked for a Farkas certificate (no gamma at all); if there is none it is a failure,
    retried once with the other solver. See the module docstring for the three outcomes.
    """
    t_max = checks.positive("t_max", t_max, "s")
    rate_max = checks.rate_bound("rate_max", rate_max)
    solver = _check_solver(solver)
    gamma = None if gamma is None else checks.positive("gamma", gamma)
    E = _check_E(gains, E)
    A = gains.A_full()

    if gamma is None and not strict_decrease:
        ok, _, info = feasible_any_gamma(gains, t_max, rate_max, E=E, solver=solver, details=True)
        return Lemma2Result(
            ok, None, None, info["status"], info["P1"], info["r1"], info["r2"],
            info["max_eig"], info["solver"], t_max, rate_max, info["solve_time_s"],
            outcome=info["outcome"],
        )  # fmt: skip

    def attempt(name: str) -> Lemma2Result:
        return _lemma2_once(A, E, t_max, rate_max, gamma, name, strict_decrease)

    return _with_retry(attempt, solver)


def _lemma2_once(A, E, t_max, rate_max, gamma, solver, strict_decrease) -> Lemma2Result:
    """One solver's attempt at :func:`lemma2` (no retry), with its outcome."""

    def no_certificate(outcome, status, elapsed, max_eig=None):
        if outcome == SOLVER_FAILED:
            # not solved; a Farkas certificate may still prove that no gamma works
            proved, slack, f_status, f_elapsed = _farkas_3x3(A, E, t_max, rate_max, solver)
            elapsed += f_elapsed
            status = f"{status}; Farkas certificate: {f_status}, verified slack {slack:.3g}"
            status += " (proof that no gamma works)" if proved else " (no proof)"
            outcome = INFEASIBLE if proved else SOLVER_FAILED
        return Lemma2Result(
            False, None, None, status, None, None, None, max_eig, solver, t_max, rate_max,
            elapsed, outcome=outcome,
        )  # fmt: skip

    minimise = gamma is None
    if minimise:
        prob, P1s, r1s, r2s, mu = _lemma2_min_problem(A, E, t_max, rate_max)
        solved = (P1s, r1s, r2s, mu)
    else:
        g_val = gamma**2
        prob, P1, r1, r2, s = _lemma2_problem(A, E, t_max, rate_max, strict_decrease, g_val)
        solved = (P1, r1, r2, s)
    status, elapsed = _solve(prob, solver)
    first_status = status
    if status == "infeasible":  # cannot happen for these always-feasible problems, but say so
        return no_certificate(INFEASIBLE, status, elapsed)
    if status not in _OK or not _has_values(*solved):
        return no_certificate(SOLVER_FAILED, f"{status}: no usable solution", elapsed)
    if minimise:
        mu_val = float(mu.value)
        if not mu_val > 0:
            status = f"{status}; max 1/gamma^2 = {mu_val:.3g}: no gamma makes the LMI hold"
            if first_status == "optimal":
                return no_certificate(INFEASIBLE, status, elapsed)
            return no_certificate(SOLVER_FAILED, f"{status} (inaccurate: not a proof)", elapsed)
        g_val = 1.0 / mu_val
        P1, r1, r2 = (_Scaled(v.value / mu_val) for v in (P1s, r1s, r2s))
    result = _verify_lemma2(A, E, P1.value, r1.value, r2.value, g_val, t_max, rate_max,
                            strict_decrease)  # fmt: skip
    if not result[0] and minimise:
        # The minimiser sits on the boundary; relax gamma^2 once and ask for an interior point.
        g_val *= _BACKOFF
        prob, P1, r1, r2, _ = _lemma2_problem(A, E, t_max, rate_max, strict_decrease, g_val)
        status2, elapsed2 = _solve(prob, solver)
        elapsed += elapsed2
        status = f"{status}; backoff: {status2}"
        if status2 in _OK and _has_values(P1, r1, r2):
            result = _verify_lemma2(A, E, P1.value, r1.value, r2.value, g_val, t_max, rate_max,
                                    strict_decrease)  # fmt: skip
    ok, max_eig = result
    if not ok:
        status = f"{status}; LMI not negative definite (max eig {max_eig:.3g} >= -{MARGIN:g})"
        # At a fixed gamma an accurate optimum without margin means infeasible at that gamma.
        # For the minimum, the solver found a gamma that the numpy check does not confirm: a
        # numerical failure, not a proof that no gamma exists.
        accurate_no_margin = (
            not minimise and first_status == "optimal" and float(s.value) >= -_SOLVE_MARGIN
        )
        outcome = INFEASIBLE if accurate_no_margin else SOLVER_FAILED
        return no_certificate(outcome, status, elapsed, max_eig)
    gam = math.sqrt(g_val)
    return Lemma2Result(
        True, gam if minimise else None, gam, status, np.array(P1.value), float(r1.value),
        float(r2.value), max_eig, solver, t_max, rate_max, elapsed, outcome=FEASIBLE,
    )  # fmt: skip


@dataclass(frozen=True)
class _Scaled:
    """A solved value in the shape of a cvxpy variable (``.value``)."""

    value: Array


def _verify_lemma2(A, E, P1, r1, r2, g, t_max, rate_max, strict_decrease) -> tuple[bool, float]:
    if P1 is None or r1 is None or r2 is None:
        return False, math.inf
    P1 = (np.asarray(P1) + np.asarray(P1).T) / 2
    r1, r2 = float(r1), float(r2)
    c1 = np.block(_c1_blocks(A, E, P1, r1, r2, g, t_max, rate_max, float(strict_decrease)))
    max_eig = _max_eig(c1)
    ok = max_eig < -MARGIN and np.linalg.eigvalsh(P1).min() > 0 and r1 > 0 and r2 > 0
    return bool(ok), max_eig


@dataclass(frozen=True)
class _AnyGamma:
    """One solver's answer of :func:`feasible_any_gamma` (internal)."""

    ok: bool
    margin: float
    outcome: str
    status: str
    solver: str
    solve_time_s: float
    P1: Array | None = None
    r1: float | None = None
    r2: float | None = None
    max_eig: float | None = None


def feasible_any_gamma(
    gains: Gains,
    t_max: float,
    rate_max: float,
    E: Array | None = None,
    solver: str = "CLARABEL",
    details: bool = False,
):
    """Whether Lemma 2 holds for *some* gamma, and the normalised margin ``t``.

    Solves ``max t`` s.t. ``C1_3x3 <= -t I``, ``P1 >= t I``, ``r1, r2 >= t``, ``trace P1 = 1``
    (``C1_3x3``: upper-left three block rows of (26) without ``+I``). Feasible iff ``t > MARGIN``
    and the numpy check of the rebuilt matrix passes. Returns ``(feasible, t)``, plus a dict
    of the certificate if ``details`` (keys ``status``, ``outcome``, ``solver``, ``P1``,
    ``r1``, ``r2``, ``max_eig``, ``solve_time_s``). ``feasible`` is False both when
    infeasible and when the solvers failed; ``details`` tells which (``outcome``). Infeasible
    means an ``optimal`` solve with ``t <= 10 MARGIN`` (no margin to solver precision) or,
    after any other unverified solve, a verified Farkas certificate (``_farkas_3x3``); what is
    neither is a failure, retried once with the other solver. ``t`` is NaN when no solver
    returned a point.
    """
    t_max = checks.positive("t_max", t_max, "s")
    rate_max = checks.rate_bound("rate_max", rate_max)
    solver = _check_solver(solver)
    E = _check_E(gains, E)
    A = gains.A_full()
    res = _with_retry(lambda name: _any_gamma_once(A, E, t_max, rate_max, name), solver)
    if not details:
        return res.ok, res.margin
    info = {
        "status": res.status, "outcome": res.outcome, "solver": res.solver, "P1": res.P1,
        "r1": res.r1, "r2": res.r2, "max_eig": res.max_eig, "solve_time_s": res.solve_time_s,
    }  # fmt: skip
    return res.ok, res.margin, info


def _any_gamma_once(A, E, t_max, rate_max, solver) -> _AnyGamma:
    import cvxpy as cp

    n = A.shape[0]
    P1 = cp.Variable((n, n), symmetric=True)
    r1, r2, t = cp.Variable(), cp.Variable(), cp.Variable()
    c3 = cp.bmat(_c1_blocks(A, E, P1, r1, r2, None, t_max, rate_max, 0.0, n_blocks=3))
    cons = [
        _sym(c3) << -t * np.eye(3 * n),
        P1 >> t * np.eye(n),
        r1 >= t,
        r2 >= t,
        cp.trace(P1) == 1,
    ]
    prob = cp.Problem(cp.Maximize(t), cons)
    status, elapsed = _solve(prob, solver)
    if status == "infeasible":  # the problem is always feasible (t -> -inf); say it anyway
        return _AnyGamma(False, -math.inf, INFEASIBLE, status, solver, elapsed)
    if status not in _OK or not _has_values(P1, r1, r2, t):
        return _farkas_or_failed(
            A, E, t_max, rate_max, solver,
            _AnyGamma(False, math.nan, SOLVER_FAILED, f"{status}: no usable solution",
                      solver, elapsed),
        )  # fmt: skip
    margin = float(t.value)
    P1v = (P1.value + P1.value.T) / 2
    c3v = np.block(
        _c1_blocks(A, E, P1v, float(r1.value), float(r2.value), None, t_max, rate_max, 0.0, 3)
    )
    max_eig = _max_eig(c3v)
    ok = bool(
        margin > MARGIN
        and max_eig < -MARGIN
        and np.linalg.eigvalsh(P1v).min() > 0
        and min(r1.value, r2.value) > 0
    )
    if ok:
        outcome = FEASIBLE
    elif status == "optimal" and margin <= _SOLVE_MARGIN:
        outcome = INFEASIBLE  # an accurate optimum with no margin
    else:
        outcome = SOLVER_FAILED  # inaccurate, or a margin that the numpy check contradicts
    if not ok:
        status = f"{status}; margin {margin:.3g} or numpy check failed"
    res = _AnyGamma(ok, margin, outcome, status, solver, elapsed, P1v, float(r1.value),
                    float(r2.value), max_eig)  # fmt: skip
    return (
        _farkas_or_failed(A, E, t_max, rate_max, solver, res) if outcome == SOLVER_FAILED else res
    )


def _c3_adjoint(A, E, Z, t_max, rate_max) -> tuple[Array, float, float]:
    """``(G, g1, g2)`` with ``<Z, C1_3x3(P1, r1, r2)> = <G, P1> + g1 r1 + g2 r2`` for every
    ``(P1, r1, r2)`` (``C1_3x3`` without ``+I``), evaluated with numpy on a basis through the
    same block builder as the LMI itself."""
    n = A.shape[0]

    def pair(P1, r1, r2):
        m = np.block(_c1_blocks(A, E, P1, r1, r2, None, t_max, rate_max, 0.0, 3))
        return float(np.sum(Z * m))

    G = np.zeros((n, n))
    for k in range(n):
        for l in range(k, n):
            S = np.zeros((n, n))
            S[k, l] = S[l, k] = 1.0
            value = pair(S, 0.0, 0.0)
            G[k, l] = G[l, k] = value if k == l else value / 2
    zero = np.zeros((n, n))
    return G, pair(zero, 1.0, 0.0), pair(zero, 0.0, 1.0)


def _farkas_3x3(A, E, t_max, rate_max, solver) -> tuple[bool, float, str, float]:
    """A numpy-verified proof that Lemma 2 holds for *no* gamma (theorem of alternatives).

    ``C1_3x3`` (without ``+I``) is linear and homogeneous in ``x = (P1, r1, r2)``. If some
    ``Z >= 0``, ``Z != 0`` has ``<Z, C1_3x3(x)> = <G, P1> + g1 r1 + g2 r2`` with ``G > 0`` and
    ``g1, g2 > 0``, then no ``x`` with ``C1_3x3(x) < 0, P1 > 0, r > 0`` exists (the left side
    would be < 0, the right side > 0), hence no gamma either (``C1 < 0`` implies its upper-left
    part, with or without ``+I``, is < 0). Solved as ``max s``: ``Z >= 0``, ``trace Z = 1``,
    ``G(Z) >= s I``, ``g_i(Z) >= s``; the solution is projected onto ``Z >= 0`` and ``G, g``
    are recomputed with numpy (:func:`_c3_adjoint`); proof iff their minimum exceeds
    ``_FARKAS_MARGIN``. This problem stays well conditioned where the primal margin problem
    is not (its optimum sits at a tiny negative margin); it is solved with CLARABEL when
    installed, whatever ``solver`` is. Returns ``(proved, verified slack, status, time)``.
    """
    import cvxpy as cp

    n = A.shape[0]
    Z, s = cp.Variable((3 * n, 3 * n), symmetric=True), cp.Variable()
    Z11, Z12, Z13 = Z[:n, :n], Z[:n, n : 2 * n], Z[:n, 2 * n :]
    Z22, Z33 = Z[n : 2 * n, n : 2 * n], Z[2 * n :, 2 * n :]
    AE = A + E
    c = t_max / (1 - rate_max) + t_max
    G = AE @ Z11 + Z11 @ AE.T + E @ Z12.T + Z12 @ E.T + E @ Z13.T + Z13 @ E.T
    g1 = t_max * cp.trace(Z11 @ (A.T @ A)) - (1 - rate_max) / t_max * cp.trace(Z22)
    g2 = c * cp.trace(Z11 @ (E.T @ E)) - (1 - rate_max) ** 2 / t_max * cp.trace(Z33)
    cons = [Z >> 0, cp.trace(Z) == 1, _sym(G) >> s * np.eye(n), g1 >= s, g2 >= s]
    # Any solver may find Z (numpy verifies it): CLARABEL, which solves this one accurately.
    solver = next((x for x in _RETRY_ORDER if x in cp.installed_solvers()), solver)
    raw, elapsed = _solve(cp.Problem(cp.Maximize(s), cons), solver)
    status = f"{raw} ({solver})"
    if raw not in _OK or not _has_values(Z):
        return False, math.nan, status, elapsed
    w, V = np.linalg.eigh((Z.value + Z.value.T) / 2)
    Zp = (V * np.clip(w, 0, None)) @ V.T
    if not np.trace(Zp) > 0:
        return False, math.nan, status, elapsed
    Gv, g1v, g2v = _c3_adjoint(A, E, Zp / np.trace(Zp), t_max, rate_max)
    slack = min(float(np.linalg.eigvalsh(Gv).min()), g1v, g2v)
    return slack > _FARKAS_MARGIN, slack, status, elapsed


def _farkas_or_failed(A, E, t_max, rate_max, solver, res: _AnyGamma) -> _AnyGamma:
    """``res`` (a failed solve) turned into INFEASIBLE if a Farkas certificate verifies."""
    proved, slack, status, elapsed = _farkas_3x3(A, E, t_max, rate_max, solver)
    text = f"{res.status}; Farkas certificate: {status}, verified slack {slack:.3g}"
    text += " (proof of infeasibility)" if proved else " (no proof)"
    return dataclasses.replace(
        res, outcome=INFEASIBLE if proved else SOLVER_FAILED, status=text,
        solve_time_s=res.solve_time_s + elapsed,
    )  # fmt: skip


class _BisectionFailed(Exception):
    def __init__(self, t_max: float, status: str) -> None:
        super().__init__(t_max, status)
        self.t_max, self.status = t_max, status


def max_feasible_t_max(
    gains: Gains,
    rate_max: float,
    E: Array | None = None,
    solver: str = "CLARABEL",
    upper: float = 10.0,
    tol: float = 1e-3,
    details: bool = False,
):
    """Largest T* (s) at which Lemma 2 holds for some gamma, at rate bound ``rate_max``.

    Bisection on ``[0, upper]`` with :func:`feasible_any_gamma` until the bracket is shorter
    than ``tol`` (s); returns the feasible end of the bracket, so the value is a certified
    lower estimate within ``tol`` of the boundary. Returns ``upper`` if feasible there, 0.0
    if infeasible at ``tol``. Feasibility is monotone in T* (every T*-dependent term of the
    Schur-complemented LMI grows with T*) and in T+, so bisection is sound, and the result
    is non-increasing in ``rate_max``; the same inputs give the same bisection path and value.

    A probe whose solve fails (after the retry with the other solver) is not taken as
    infeasible: the bisection stops and the bound is NaN (unknown). With ``details`` the
    return is ``(value, info)``, ``info`` with ``status`` (``"ok"`` or ``"solver_failed"``),
    ``reason`` (text), ``probes`` (``(T*, outcome, solver)`` per probe) and ``retried``
    (how many probes the other solver answered).
    """
    checks.positive("upper", upper, "s")
    checks.positive("tol", tol, "s")
    if not tol < upper:
        raise ValueError(f"tol must be < upper = {upper!r} s, actual value: {tol!r}")
    checks.rate_bound("rate_max", rate_max)
    solver = _check_solver(solver)
    probes: list[tuple[float, str, str]] = []

    def feasible(t: float) -> bool:
        ok, _, info = feasible_any_gamma(gains, t, rate_max, E=E, solver=solver, details=True)
        probes.append((t, info["outcome"], info["solver"]))
        if info["outcome"] == SOLVER_FAILED:
            raise _BisectionFailed(t, info["status"])
        return ok

    try:
        if feasible(upper):
            value, reason = float(upper), f"feasible at the search limit upper = {upper:g} s"
        elif not feasible(tol):
            value, reason = 0.0, f"infeasible already at T* = tol = {tol:g} s"
        else:
            lo, hi = tol, float(upper)
            while hi - lo > tol:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
            value, reason = lo, f"feasible end of the last bracket [{lo:.6g}, {hi:.6g}] s"
        status = "ok"
    except _BisectionFailed as exc:
        value, status = math.nan, SOLVER_FAILED
        reason = (
            f"solver failed at probe T* = {exc.t_max:.6g} s ({exc.status}); "
            "the bound is unknown, not 0"
        )
    if not details:
        return value
    retried = sum(1 for _, _, name in probes if name != solver)
    return value, {"status": status, "reason": reason, "probes": probes, "retried": retried}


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
    """Outcome of :func:`theorem1`; ``feasible`` requires the numpy check to pass.

    ``outcome`` is ``"feasible"``, ``"infeasible"`` (the solver reported ``infeasible``) or
    ``"solver_failed"``; ``solver`` the solver whose answer this is.
    """

    feasible: bool
    gamma1: float | None
    gamma2: float | None
    status: str
    P2: Array | None
    max_eig: float | None
    solver: str
    solve_time_s: float
    outcome: str = SOLVER_FAILED

    @property
    def min_gamma(self) -> float | None:
        """With ``gamma1 = gamma2`` (as :func:`theorem1` solves), their common value."""
        return self.gamma2


def _theorem1_solve(gains: Gains, g1_fixed: float | None, solver: str) -> Theorem1Result:
    """:func:`_theorem1_once`, retried once with the other solver on a failure."""
    return _with_retry(lambda name: _theorem1_once(gains, g1_fixed, name), solver)


def _theorem1_once(gains: Gains, g1_fixed: float | None, solver: str) -> Theorem1Result:
    import cvxpy as cp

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
    if status == "infeasible":
        return Theorem1Result(False, None, None, status, None, None, solver, elapsed,
                              outcome=INFEASIBLE)  # fmt: skip
    if status not in _OK or not _has_values(P2, g2):
        return Theorem1Result(False, None, None, f"{status}: no usable solution", None, None,
                              solver, elapsed, outcome=SOLVER_FAILED)  # fmt: skip
    g2v = float(g2.value)
    ok, max_eig, P2v = check(P2.value, g2v)
    if not ok:
        g2v *= _BACKOFF
        prob, P2, _ = build(g2v)
        status2, elapsed2 = _solve(prob, solver)
        elapsed += elapsed2
        status = f"{status}; backoff: {status2}"
        if status2 in _OK and _has_values(P2):
            ok, max_eig, P2v = check(P2.value, g2v)
    if not ok:
        # the minimum was found but cannot be confirmed: numerical trouble, not infeasibility
        status = f"{status}; numpy check failed (max eig {max_eig:.3g})"
        return Theorem1Result(False, None, None, status, None, max_eig, solver, elapsed,
                              outcome=SOLVER_FAILED)  # fmt: skip
    g1v = g2v if g1_fixed is None else g1_fixed
    return Theorem1Result(
        True, math.sqrt(g1v), math.sqrt(g2v), status, P2v, max_eig, solver, elapsed,
        outcome=FEASIBLE,
    )  # fmt: skip


def theorem1(gains: Gains, solver: str = "CLARABEL") -> Theorem1Result:
    """Smallest ``gamma = gamma1 = gamma2`` for which LMI (33) holds (delay-independent)."""
    return _theorem1_solve(gains, None, _check_solver(solver))


def theorem1_tradeoff(
    gains: Gains, gamma1_values: Sequence[float], solver: str = "CLARABEL"
) -> list[float | None]:
    """For each ``gamma1`` the smallest ``gamma2`` with LMI (33) feasible.

    None where no ``gamma2`` makes it hold (infeasible), NaN where both solvers failed (unknown).
    """
    solver = _check_solver(solver)
    out: list[float | None] = []
    for value in gamma1_values:
        gamma1 = checks.positive("gamma1", value)
        res = _theorem1_solve(gains, gamma1**2, solver)
        if res.outcome == SOLVER_FAILED:
            out.append(math.nan)
        else:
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
    rate_max: float,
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
    import cvxpy as cp

    t_max = checks.positive("t_max", t_max, "s")
    rate_max = checks.rate_bound("rate_max", rate_max)
    solver = _check_solver(solver)
    checks.count("max_iter", max_iter)
    E0 = _check_E(gains, E0)
    A = gains.A_full()
    n, h = A.shape[0], A.shape[0] // 2
    c = t_max / (1 - rate_max) + t_max
    total_time = 0.0

    start = lemma2(gains, t_max, rate_max, E=E0, solver=solver)
    total_time += start.solve_time_s
    if not start.feasible:
        return DesignEResult(
            False, None, None, None, None, None, None, 0, [],
            f"starting E {start.outcome} in Lemma 2: {start.status}", solver, total_time,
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
        psi_1 = -r1 * (1 - rate_max) / t_max * eye
        psi_2 = -r2 * (1 - rate_max) ** 2 / t_max * eye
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
    final = lemma2(gains, t_max, rate_max, E=E_best, solver=solver)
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


# --- cached certificate for other modules ------------------------------------------------------


def _gains_digest(gains: Gains) -> str:
    """A hashable digest of every field of ``gains`` (names, shapes and exact float bytes)."""
    h = hashlib.sha256()
    for f in dataclasses.fields(gains):
        value = np.ascontiguousarray(getattr(gains, f.name), dtype=float)
        h.update(f"{f.name}:{value.shape};".encode())
        h.update(value.tobytes())
    return h.hexdigest()


class _GainsKey:
    """Gains made hashable by their digest, so that they can key :func:`functools.lru_cache`."""

    __slots__ = ("digest", "gains")

    def __init__(self, gains: Gains) -> None:
        self.gains, self.digest = gains, _gains_digest(gains)

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _GainsKey) and other.digest == self.digest


def _key_float(value: float) -> float:
    """12 significant digits: merges float noise (0.35 vs 0.35000000000000003) in the key."""
    return float(f"{value:.12g}")


# The store on disk: a certificate is a pure function of (T*, T+, gains), of this module's code
# and of the solvers' versions, so a solved one is kept between processes (as numba keeps its
# compiled kernels) and a warm env's reset imports no cvxpy. One JSON file per key, written
# whole then renamed, so processes that solve the same key at once cannot tear it. Only definite
# outcomes are stored; a solver failure is solved again by the next process.
CACHE_ENV = "TELEOP_GYM_CACHE_DIR"


def cache_dir() -> Path | None:
    """The folder of the certificates' store on disk: ``$TELEOP_GYM_CACHE_DIR`` if set
    (``off`` or empty: no store, every process solves), else ``$XDG_CACHE_HOME/teleop_gym``,
    else ``~/.cache/teleop_gym``; a ``certificates`` folder inside it holds the files."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return None if value.strip().lower() in ("", "off") else Path(value) / "certificates"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "teleop_gym" / "certificates"


@functools.lru_cache(maxsize=1)
def _store_stamp() -> str | None:
    """What a stored answer depends on besides its key: this module's source and the versions
    of cvxpy and clarabel (None when cvxpy is not installed: then nothing is stored or read)."""
    from importlib import metadata, util

    try:  # find_spec locates cvxpy without importing it (ValueError: blocked in sys.modules)
        if util.find_spec("cvxpy") is None:
            return None
        versions = [f"{name}={metadata.version(name)}" for name in ("cvxpy", "clarabel")]
    except (ValueError, metadata.PackageNotFoundError):
        return None
    source = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
    return ";".join([source, *versions])


def _store_path(t_max: float, rate_max: float, key: _GainsKey) -> Path | None:
    folder, stamp = cache_dir(), _store_stamp()
    if folder is None or stamp is None:
        return None
    name = hashlib.sha256(f"{t_max!r};{rate_max!r};{key.digest};{stamp}".encode()).hexdigest()
    return folder / f"{name[:32]}.json"


def _store_load(path: Path | None) -> tuple | None:
    if path is None:
        return None
    try:
        items = json.loads(path.read_text())["certificate"]
    except (OSError, ValueError, KeyError, TypeError):  # absent, or torn by a crash: solve
        return None
    return tuple((str(k), v) for k, v in items)


def _store_save(path: Path | None, items: tuple) -> None:
    if path is None:
        return
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps({"certificate": [list(item) for item in items]}))
        os.replace(tmp, path)
    except OSError as err:  # a read-only home: the answer stands, the next process solves
        warnings.warn(f"certificate not stored in {path.parent}: {err}", stacklevel=3)


def _store_clear() -> None:
    folder = cache_dir()
    if folder is not None and folder.is_dir():
        for path in folder.glob("*.json"):
            path.unlink(missing_ok=True)


@functools.lru_cache(maxsize=256)
def _certificate_cached(t_max: float, rate_max: float, key: _GainsKey) -> tuple:
    path = _store_path(t_max, rate_max, key) if t_max != 0 else None
    stored = _store_load(path)
    if stored is not None:
        return stored
    items = _certificate_solved(t_max, rate_max, key)
    if dict(items)["outcome"] in (FEASIBLE, INFEASIBLE):
        _store_save(path, items)
    return items


def _certificate_solved(t_max: float, rate_max: float, key: _GainsKey) -> tuple:
    base = {"t_max": t_max, "rate_max": rate_max}
    if t_max == 0:
        return tuple({
            **base, "certified": True, "min_gamma": None, "outcome": FEASIBLE,
            "solver": None, "status": "no solve", "solve_time_s": 0.0,
            "reason": "T* = 0: no delay, so no prediction error dynamics to certify",
        }.items())  # fmt: skip
    res = lemma2(key.gains, t_max, rate_max)
    if res.outcome == FEASIBLE:
        certified = True
        reason = f"Lemma 2 holds, min gamma {res.min_gamma:.6g} ({res.solver})"
    elif res.outcome == INFEASIBLE:
        certified = False
        reason = f"Lemma 2 does not hold for any gamma at T* = {t_max:g} s, T+ = {rate_max:g}"
    else:
        certified = None
        reason = f"solver failed, nothing certified either way: {res.status}"
    return tuple({
        **base, "certified": certified, "min_gamma": res.min_gamma, "outcome": res.outcome,
        "solver": res.solver, "status": res.status, "solve_time_s": res.solve_time_s,
        "reason": reason,
    }.items())  # fmt: skip


def certificate(t_max: float, rate_max: float, gains: Gains | None = None) -> dict:
    """Whether Lemma 2 (corrected, with ``+I``) certifies the declared delay bounds of a run.

    ``t_max`` is the declared bound T* (s, >= 0) and ``rate_max`` the bound T+ on dT/dt
    (``0 <= T+ < 1``); ``gains`` default to eq (40) (``Gains()``). Returns a new dict with
    ``certified`` (True, False, or None when the solvers failed), ``t_max``, ``rate_max``,
    ``min_gamma`` (None unless certified by a solve), ``reason`` (short text), ``outcome``,
    ``solver``, ``status`` and ``solve_time_s`` (of the solve that produced it; 0 for T* = 0).
    T* = 0 (no delay) is certified without a solve. Results, failures included (they are
    deterministic), are cached in-process on (T*, T+) to 12 significant digits and a digest
    of the gains, so building an environment many times solves once; definite answers are
    also kept on disk between processes (:func:`cache_dir`), keyed as well by this module's
    source and the solvers' versions. ``certificate.cache_clear()`` empties both.
    """
    if gains is None:
        gains = Gains()
    elif not isinstance(gains, Gains):
        raise ValueError(
            f"gains must be a teleop_gym.control.Gains or None, actual value: {gains!r}"
        )
    t_max = checks.nonnegative("t_max", t_max, "s")
    rate_max = checks.rate_bound("rate_max", rate_max)
    key = (_key_float(t_max), _key_float(rate_max), _GainsKey(gains))
    return dict(_certificate_cached(*key))


def channel_certificate(channel, gains: Gains | None = None) -> dict:
    """:func:`certificate` of the bounds a :class:`~teleop_gym.channel.Channel` declares:
    ``T*`` its ``t_max`` (jitter included) and ``T+`` the larger ``rate_max`` of its two
    directions. What a run reports as ``lemma2_certified``: whether its delays stay inside
    the region where Lemma 2 bounds predictive PD's prediction error."""
    rate = max(channel.forward.profile.rate_max, channel.backward.profile.rate_max)
    try:
        return certificate(channel.t_max, rate, gains)
    except ImportError as err:  # the `certificates` extra (cvxpy, clarabel) is not installed
        return {
            "certified": None,
            "t_max": float(channel.t_max),
            "rate_max": float(rate),
            "min_gamma": None,
            "reason": f"not computed: {err.name or 'cvxpy'} not installed "
            "(pip install 'teleop_gym[certificates]')",
            "outcome": "not_computed",
            "solver": None,
            "status": "",
            "solve_time_s": 0.0,
        }


def _cache_clear() -> None:
    _certificate_cached.cache_clear()
    _store_clear()


certificate.cache_clear = _cache_clear  # type: ignore[attr-defined]
certificate.cache_info = _certificate_cached.cache_info  # type: ignore[attr-defined]


# --- command line ------------------------------------------------------------------------------


def _pairs(values: Array) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _t_max_note(l2: Lemma2Result, bound: float, info: dict, t_max: float, tol: float) -> str:
    """Why the largest feasible T* and the Lemma 2 answer at T* read as they do."""
    if info["status"] != "ok":
        return f"largest feasible T* unknown: {info['reason']}"
    if l2.feasible and bound < t_max:
        if t_max - bound <= tol:
            return (
                f"T* = {t_max:g} s lies within the bisection tolerance ({tol:g} s) of the "
                "boundary; the largest feasible T* is a certified lower estimate"
            )
        return (
            f"inconsistent: Lemma 2 is certified at T* = {t_max:g} s but the bisection "
            f"found {bound:g} s ({info['reason']}); the certificate at T* was verified"
        )
    return info["reason"]


def _nullable(value: float | None) -> float | None:
    """NaN (unknown) as JSON null: JSON has no NaN."""
    return None if value is None or not math.isfinite(value) else value


def _report(t_max: float, rate_max: float, solver: str, upper: float, tol: float) -> dict:
    gains = Gains.paper()
    l2 = lemma2(gains, t_max, rate_max, solver=solver)
    t1 = theorem1(gains, solver=solver)
    eig = eigenvalues(gains)
    bound, info = max_feasible_t_max(
        gains, rate_max, solver=solver, upper=upper, tol=tol, details=True
    )
    failed = [
        name
        for name, outcome in (
            ("lemma2", l2.outcome),
            ("theorem1", t1.outcome),
            ("max_feasible_t_max", FEASIBLE if info["status"] == "ok" else SOLVER_FAILED),
        )
        if outcome == SOLVER_FAILED
    ]
    return {
        "t_max": t_max,
        "rate_max": rate_max,
        "solver": solver,
        "lemma2_feasible": None if l2.outcome == SOLVER_FAILED else l2.feasible,
        "lemma2_min_gamma": l2.min_gamma,
        "lemma2_outcome": l2.outcome,
        "lemma2_solver": l2.solver,
        "lemma2_status": l2.status,
        "theorem1_feasible": None if t1.outcome == SOLVER_FAILED else t1.feasible,
        "theorem1_min_gamma": t1.min_gamma,
        "theorem1_outcome": t1.outcome,
        "theorem1_solver": t1.solver,
        "eig_A": _pairs(eig["A"]),
        "eig_A_plus_E": _pairs(eig["A_plus_E"]),
        "eig_A_e": _pairs(eig["A_e"]),
        "max_feasible_t_max": _nullable(bound),
        "max_feasible_t_max_status": info["status"],
        "max_feasible_t_max_note": _t_max_note(l2, bound, info, t_max, tol),
        "max_feasible_t_max_probes": len(info["probes"]),
        "max_feasible_t_max_retried": info["retried"],
        "max_feasible_t_max_tol": tol,
        "max_feasible_t_max_upper": upper,
        "solver_failed": failed,
    }


def _fmt_eigs(pairs: list[list[float]]) -> str:
    return ", ".join(f"{re:.4f}{im:+.4f}j" for re, im in pairs)


def _number(expected: str, ok: Callable[[float], bool]) -> Callable[[str], float]:
    """An argparse ``type``: a float for which ``ok`` holds, else a usage error (exit 2)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"invalid value {text!r}: expected {expected}"
            ) from None
        if not (math.isfinite(value) and ok(value)):
            raise argparse.ArgumentTypeError(f"invalid value {text!r}: expected {expected}")
        return value

    return parse


def _solver_arg(text: str) -> str:
    try:
        return _check_solver(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid value {text!r}: expected one of {', '.join(SOLVERS)} (any case)"
        ) from None


def main(argv: Sequence[str] | None = None, out: Callable[[str], None] = print) -> int:
    """``python -m teleop_gym.stability --t-max 0.35 --rate-max 0.1 [--json]`` (paper gains).

    ``--t-rate`` is accepted as another name of ``--rate-max`` (T+), its former name.

    Invalid values are usage errors (message on stderr, exit status 2). A solve that failed
    with both solvers is reported as such (``solver_failed`` in the JSON, ``unknown`` in the
    table, a warning on stderr), never as infeasible; the exit status is still 0.
    """
    parser = argparse.ArgumentParser(
        prog="python -m teleop_gym.stability",
        description="Lemma 2 / Theorem 1 certificates for the paper's gains (eq 40).",
    )
    parser.add_argument(
        "--t-max", required=True, help="delay bound T* (s, finite, > 0)",
        type=_number("T* in seconds, a finite number > 0", lambda v: v > 0),
    )  # fmt: skip
    parser.add_argument(
        "--rate-max", "--t-rate", dest="rate_max", required=True,
        help="delay rate bound T+ (0 <= T+ < 1); --t-rate is its former name",
        type=_number("T+, a number in [0, 1)", lambda v: 0 <= v < 1),
    )  # fmt: skip
    parser.add_argument("--solver", default="CLARABEL", type=_solver_arg,
                        help=f"one of {SOLVERS}")  # fmt: skip
    parser.add_argument(
        "--upper", default=10.0, help="T* search limit (s, finite, > 0)",
        type=_number("the T* search limit in seconds, a finite number > 0", lambda v: v > 0),
    )  # fmt: skip
    parser.add_argument(
        "--tol", default=1e-3, help="T* bisection tolerance (s, 0 < tol < upper)",
        type=_number("the bisection tolerance in seconds, a finite number > 0", lambda v: v > 0),
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if not args.tol < args.upper:
        parser.error(
            f"argument --tol: invalid value {args.tol:g}: expected 0 < tol < upper "
            f"(--upper {args.upper:g})"
        )
    t_max, rate_max = args.t_max, args.rate_max  # checked by their argparse types
    report = _report(t_max, rate_max, args.solver, args.upper, args.tol)
    for name in report["solver_failed"]:
        print(f"warning: {name}: solver failed with every solver tried; result unknown",
              file=sys.stderr)  # fmt: skip
    if args.json:
        out(json.dumps(report))
        return 0

    def show(outcome: str, value) -> str:
        return "unknown (solver failed)" if outcome == SOLVER_FAILED else f"{value}"

    bound = report["max_feasible_t_max"]
    rows = [
        ("T* (s)", f"{t_max:g}"),
        ("T+", f"{rate_max:g}"),
        ("solver", report["solver"]),
        ("Lemma 2 feasible", show(report["lemma2_outcome"], report["lemma2_feasible"])),
        ("Lemma 2 min gamma", show(report["lemma2_outcome"], report["lemma2_min_gamma"])),
        ("Theorem 1 min gamma", show(report["theorem1_outcome"], report["theorem1_min_gamma"])),
        (
            f"max feasible T* at T+ (s, tol {args.tol:g})",
            "unknown (solver failed)" if bound is None else f"{bound:.4f}",
        ),
        ("  note", report["max_feasible_t_max_note"]),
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
