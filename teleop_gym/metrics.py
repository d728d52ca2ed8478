# Metrics of docs/design.md section 8: coordination, delay-free deviation, force reflection.
"""Pure-numpy metrics over logged time series, shared by tests, benchmarks and rewards.

Inputs are arrays over ``N`` samples: the time ``t`` (N,) in s, strictly increasing; joint
series (N, 2); predictor states (N, 4) ordered ``(q1, q2, dq1, dq2)`` or (N, 8) for both
sides stacked. A "norm" is the Euclidean norm over the joints of one sample; an RMS is taken
over samples of that norm, ``sqrt(mean_k |x_k|^2)``. Masks are boolean arrays of shape (N,).

=================================  ===========  ===============================================
quantity                           unit         meaning
=================================  ===========  ===============================================
``t``                              s            sample times
``q_m``, ``q_s``                   rad          master / slave joint angles
``dq_m``, ``dq_s``                 rad/s        master / slave joint velocities
``tau_op``, ``tau_env``            N m          operator / environment joint torques
``z``, ``zhat``                    rad, rad/s   true / predicted ``[q; dq]`` (eqs 22, 23)
``rms_coordination_error``         rad          RMS of ``|q_m - q_s|`` over the driven window
``final_coordination_error``       rad          mean ``|q_m - q_s|`` over the last 1 s
``rms_delay_free_deviation``       rad          RMS of ``|[q_m - q_m^free; q_s - q_s^free]|``
``static_force_reflection_error``  1            ``mean|tau_op - tau_env| / mean|tau_env|``
``rms_prediction_error``           mixed        RMS of ``|zhat - z|`` (rad and rad/s summed)
``stable``                         bool         all finite and ``|X| < bound`` (eq 31)
``max_abs_X``                      mixed        ``max_k |X_k|``, ``X = [dq_m; dq_s; q_m - q_s]``
``time_on_stop_master``           s            time a master joint is within ``STOP_TOLERANCE``
                                                of a joint stop (``time_on_stop_slave``: slave)
``min_stop_margin``                rad          smallest distance of any joint to its stop
``*_position_error_free``           rad          RMS / peak of ``|q_m - q_s|``, driven, no contact
``*_position_error_contact``        rad          the same over the contact window, in contact
``rms_force_error_free``           N m          RMS of ``|tau_op - tau_env|`` driven, no contact
``*_force_error_contact``           N m          RMS / peak of it in contact
``energy_operator``                J            ``int tau_op . dq_m``: what the operator put in
``energy_environment``             J            ``int tau_env . dq_s``: what the wall received
``energy_network_*``               J            the communication block's stored energy
                                                ``-sum dt (tau_md . dq_md + tau_sd . dq_sd)``:
                                                final and minimum (< 0: not passive)
``felt_stiffness``                 N/m          hand force over the master's depth past the
                                                wall face, static contact (least squares)
``environment_stiffness``          N/m          the same at the slave: the wall it pushes
``transparency_static``            1            ``felt / environment`` stiffness (1: transparent)
``transparency_lowfreq``           1            the same over the whole contact, 1 s average
operator power                     W            ``tau_op . dq_m``
energy                             J            trapezoidal integral of a power
=================================  ===========  ===============================================

Metrics that do not apply (no prediction, no delay-free partner, no static contact, no release)
are NaN, never 0, so that "did not happen" and "perfect" stay apart.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import checks
from .arm import JOINT_LIMITS

__all__ = [
    "CONTACT_THRESHOLD",
    "STABILITY_BOUND",
    "STOP_TOLERANCE",
    "OUTCOMES",
    "OUTCOME_KEYS",
    "SUMMARY_KEYS",
    "UNITS",
    "DelayFreeDeviation",
    "ForceReflectionError",
    "coordination_error",
    "coupling_torque",
    "delay_free_deviation",
    "energy",
    "final_coordination_error",
    "network_energy",
    "stiffness",
    "transparency",
    "instability",
    "operator_power",
    "outcome",
    "prediction_error_rms",
    "rms",
    "rms_coordination_error",
    "stability",
    "static_force_reflection_error",
    "state_norm_sq",
    "static_windows",
    "stop_bands",
    "stop_margin",
    "summarize",
    "time_on_stop",
    "window_mask",
]

# |tau_env| (N m) above which a sample counts as in contact: well above sensor noise, well
# below the paper's contact torques (about 1 N m on joint 2).
CONTACT_THRESHOLD = 0.05

# |X| (rad, rad/s) that no working teleoperator reaches: a blow-up detector, not a tolerance.
STABILITY_BOUND = 100.0

# rad: a joint this close to (or past) a stop of JOINT_LIMITS counts as on the stop. PyBullet's
# stop lets a joint that hit it sit up to a few 1e-5 rad inside or outside the limit.
STOP_TOLERANCE = 1e-3

SUMMARY_KEYS = (
    "rms_coordination_error",
    "final_coordination_error",
    "rms_delay_free_deviation",
    "static_force_reflection_error",
    "rms_prediction_error",
    "stable",
    "max_abs_X",
    "time_on_stop_master",
    "time_on_stop_slave",
    "min_stop_margin",
    # the literature's measures (docs/design.md section 16)
    "rms_position_error_free",
    "peak_position_error_free",
    "rms_position_error_contact",
    "peak_position_error_contact",
    "rms_force_error_free",
    "rms_force_error_contact",
    "peak_force_error_contact",
    "energy_operator",
    "energy_environment",
    "energy_network_final",
    "energy_network_min",
    "felt_stiffness",
    "environment_stiffness",
    "transparency_static",
    "transparency_lowfreq",
)

UNITS = {
    "rms_coordination_error": "rad",
    "final_coordination_error": "rad",
    "rms_delay_free_deviation": "rad",
    "static_force_reflection_error": "1",
    "rms_prediction_error": "rad, rad/s",
    "stable": "bool",
    "max_abs_X": "rad, rad/s",
    "time_on_stop_master": "s",
    "time_on_stop_slave": "s",
    "min_stop_margin": "rad",
    "rms_position_error_free": "rad",
    "peak_position_error_free": "rad",
    "rms_position_error_contact": "rad",
    "peak_position_error_contact": "rad",
    "rms_force_error_free": "N m",
    "rms_force_error_contact": "N m",
    "peak_force_error_contact": "N m",
    "energy_operator": "J",
    "energy_environment": "J",
    "energy_network_final": "J",
    "energy_network_min": "J",
    "felt_stiffness": "N/m",
    "environment_stiffness": "N/m",
    "transparency_static": "1",
    "transparency_lowfreq": "1",
}

# --- outcomes of a run (docs/design.md section 18) ------------------------------------------
# The measures summarize() adds beside SUMMARY_KEYS, from which outcome() classifies a run.
OUTCOME_KEYS = (
    "growth_ratio",  # 1: peak |X| over the last third of the growth window / its middle third
    "late_peak_X",  # rad, rad/s: peak |X| over the last third of the growth window
    "residual_motion",  # rad/s: RMS |[dq_m; dq_s]| over the run's last RESIDUAL_WINDOW s
    "residual_decay",  # 1: that RMS / the RMS over the RESIDUAL_WINDOW s before it
    "residual_reversals",  # 1: sign changes of the most reversing moving joint velocity over
    # the last 2 RESIDUAL_WINDOW s
    "rms_force_contact",  # N m: RMS |tau_env| over the contact samples (what is to be reflected)
    "rms_motion_free",  # rad: RMS |q_m - mean q_m| over the free samples (what is to be followed)
)
# From best to worst; a cell of several runs takes its worst run's outcome.
OUTCOMES = ("stable", "degraded", "oscillating", "growing", "diverged")
GROWTH_RATIO = 2.0  # the envelope of |X| at least doubled from the middle to the last third ...
GROWTH_FLOOR = 0.5  # ... and ends above this |X| (rad, rad/s): not a ripple of the noise floor
RESIDUAL_WINDOW = 3.0  # s, the run's end (at least 5 s after the operator let go)
RESIDUAL_MOTION = 0.05  # rad/s RMS: the arms still move this fast ...
RESIDUAL_DECAY = 0.5  # ... did not halve over the window before ...
RESIDUAL_REVERSALS = 3  # ... and goes back and forth (a joint moving at >= half RESIDUAL_MOTION
# RMS over the last 2 RESIDUAL_WINDOW s reverses at least 3 times there: 1.5 cycles in 6 s,
# >= 0.25 Hz, a delay-induced cycle of a 1-2 s round trip included): an oscillation that is
# sustained or decays with a time constant of 4.3 s or more, not an arm coasting to rest
UNITS_OUTCOME = {"growth_ratio": "1", "late_peak_X": "rad, rad/s", "residual_motion": "rad/s",
                 "residual_decay": "1", "residual_reversals": "1", "rms_force_contact": "N m",
                 "rms_motion_free": "rad"}  # fmt: skip


def outcome(m: Mapping[str, Any], contact: bool) -> str:
    """The outcome of one run from its :func:`summarize` measures, the first that applies:

    - ``diverged``: a sample non-finite or ``|X| >= STABILITY_BOUND`` (``stable`` False);
    - ``growing``: over the growth window (the scenario's longest phase, the push or the free
      motion, where the operator's input is stationary) the ``|X|`` envelope grew
      (``growth_ratio >= GROWTH_RATIO``) to ``late_peak_X >= GROWTH_FLOOR``: bounded only
      because the phase ended;
    - ``oscillating``: after the operator let go the arms do not come to rest
      (``residual_motion >= RESIDUAL_MOTION`` over the last ``RESIDUAL_WINDOW`` s), their
      motion does not die out (``residual_decay >= RESIDUAL_DECAY``) and it goes back and
      forth (``residual_reversals >= RESIDUAL_REVERSALS``): a limit cycle, not an arm that
      coasts to rest slowly on a lightly damped impedance layer;
    - ``degraded``: bounded and at rest, but the error is as large as the signal: in contact
      (``contact``) the RMS force error reaches the RMS wall torque it should reflect, or no
      sample touched the wall; in free motion the RMS position error reaches the RMS motion
      the slave should follow;
    - ``stable``: none of these.

    A NaN measure (e.g. no release, so no residual motion) does not trigger its outcome."""
    if not m["stable"] or not math.isfinite(float(m["max_abs_X"])):
        return "diverged"
    if m["growth_ratio"] >= GROWTH_RATIO and m["late_peak_X"] >= GROWTH_FLOOR:
        return "growing"
    if (
        m["residual_motion"] >= RESIDUAL_MOTION
        and m["residual_decay"] >= RESIDUAL_DECAY
        and m["residual_reversals"] >= RESIDUAL_REVERSALS
    ):
        return "oscillating"
    if contact:
        err = float(m["rms_force_error_contact"])
        if not math.isfinite(err) or err >= m["rms_force_contact"]:
            return "degraded"
    elif m["rms_position_error_free"] >= m["rms_motion_free"]:
        return "degraded"
    return "stable"


def _outcome_measures(t, X_norm, dq_m, dq_s, window, t_release) -> dict[str, float]:
    """``growth_ratio``, ``late_peak_X``, ``residual_motion``, ``residual_decay`` and
    ``residual_reversals`` of :data:`OUTCOME_KEYS`; ``window`` (bool mask) the growth
    window."""
    idx = np.flatnonzero(window & np.isfinite(X_norm))
    growth = late = math.nan
    if idx.size >= 3:
        n = idx.size
        mid, last = X_norm[idx[n // 3 : 2 * n // 3]], X_norm[idx[2 * n // 3 :]]
        late = float(np.max(last))
        peak = float(np.max(mid))
        growth = late / peak if peak > 0 else (math.inf if late > 0 else 1.0)
    residual = decay = reversals = math.nan
    if t_release is not None and t[-1] - t_release >= 2 * RESIDUAL_WINDOW - _TIME_TOL:
        v = np.column_stack([np.asarray(dq_m), np.asarray(dq_s)])
        speed_sq = np.sum(v * v, axis=1)
        tail = t > t[-1] - RESIDUAL_WINDOW + _TIME_TOL
        before = (t > t[-1] - 2 * RESIDUAL_WINDOW + _TIME_TOL) & ~tail
        residual = float(np.sqrt(np.mean(speed_sq[tail])))
        earlier = float(np.sqrt(np.mean(speed_sq[before])))
        decay = residual / earlier if earlier > 0 else math.nan
        both = v[tail | before].T
        moving = [c for c in both if np.sqrt(np.mean(c * c)) >= 0.5 * RESIDUAL_MOTION]
        signs = [np.sign(c)[c != 0] for c in moving]  # a sample at exactly 0 is no reversal
        reversals = float(max((np.sum(g[1:] != g[:-1]) for g in signs), default=0))
    return {"growth_ratio": growth, "late_peak_X": late, "residual_motion": residual,
            "residual_decay": decay, "residual_reversals": reversals}  # fmt: skip


# Slack when comparing times built as k * dt, so that 40.000000000000004 - 35 counts as 5.
_TIME_TOL = 1e-9


def _series(name: str, x: Any, *, ncols: tuple[int, ...] | None = None) -> np.ndarray:
    """``x`` as a float array of shape (N,) or (N, k); ``ncols`` restricts k (2-D only)."""
    a = np.asarray(x, dtype=float)
    if ncols is None:
        if a.ndim not in (1, 2):
            raise ValueError(f"{name} must have shape (N,) or (N, k), actual shape: {a.shape}")
    elif a.ndim != 2 or a.shape[1] not in ncols:
        want = " or ".join(f"(N, {k})" for k in ncols)
        raise ValueError(f"{name} must have shape {want}, actual shape: {a.shape}")
    return a


def _same_shape(**arrays: np.ndarray) -> None:
    shapes = {name: a.shape for name, a in arrays.items()}
    if len(set(shapes.values())) > 1:
        raise ValueError(f"shapes must match, actual shapes: {shapes}")


def _same_length(**arrays: np.ndarray) -> int:
    lengths = {name: a.shape[0] for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"sample counts must match, actual lengths: {lengths}")
    return next(iter(lengths.values()))


def _time(t: Any) -> np.ndarray:
    a = np.asarray(t, dtype=float)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"t must have shape (N,) with N >= 1, actual shape: {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("t must be finite")
    if np.any(np.diff(a) <= 0):
        k = int(np.argmax(np.diff(a) <= 0))
        raise ValueError(f"t must be strictly increasing, actual t[{k}:{k + 2}] = {a[k : k + 2]}")
    return a


def _mask(mask: Any, n: int) -> np.ndarray:
    if mask is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(mask)
    if m.dtype != bool:
        raise ValueError(f"mask must be boolean, actual dtype: {m.dtype}")
    if m.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), actual shape: {m.shape}")
    return m


def _norms(x: np.ndarray) -> np.ndarray:
    if x.ndim == 2 and x.shape[1] == 2:
        # np.linalg.norm(x, axis=1)'s own sum for two columns (x0^2 + x1^2, then sqrt), bit
        # for bit, without its per-row reduction loop
        sq = x * x
        return np.sqrt(sq[:, 0] + sq[:, 1])
    return np.linalg.norm(x, axis=1) if x.ndim == 2 else np.abs(x)


def coordination_error(q_m: Any, q_s: Any) -> np.ndarray:
    """Position coordination error ``|q_m - q_s|`` (rad) per sample, shape (N,).

    ``q_m``, ``q_s``: master and slave joint angles (rad), equal shapes (N, k).
    """
    q_m = _series("q_m", q_m)
    q_s = _series("q_s", q_s)
    _same_shape(q_m=q_m, q_s=q_s)
    return _norms(q_m - q_s)


def rms(x: Any, mask: Any = None) -> float:
    """Root mean square over samples of ``x`` (same unit as ``x``).

    ``x`` (N,) or (N, k); for (N, k) the per-sample Euclidean norm is averaged, so a constant
    offset ``(0.03, 0.04)`` gives 0.05. ``mask`` (N,) boolean selects samples; an empty
    selection gives NaN.
    """
    x = _series("x", x)
    m = _mask(mask, x.shape[0])
    if not np.any(m):
        return math.nan
    n = _norms(x[m])
    scale = np.max(n)
    if not 0 < scale < math.inf:  # all zero, or inf / NaN to propagate
        return float(np.sqrt(np.mean(n**2)))
    # Scaled so that tiny or huge values neither underflow nor overflow when squared.
    return float(scale * np.sqrt(np.mean((n / scale) ** 2)))


def window_mask(t: Any, start: float, end: float) -> np.ndarray:
    """Boolean mask (N,) of samples with ``start <= t <= end`` (s); ``end`` may be ``inf``."""
    t = _time(t)
    if math.isnan(start) or math.isnan(end) or not start <= end:
        raise ValueError(f"window must have start <= end (s), actual value: ({start}, {end})")
    return (t >= start) & (t <= end)


def rms_coordination_error(
    t: Any, q_m: Any, q_s: Any, window: tuple[float, float] | None = None
) -> float:
    """RMS of ``|q_m - q_s|`` (rad) over the driven window ``(start, end)`` (s), default all.

    Raises ValueError if the window holds no sample: a window outside the run is a caller bug.
    """
    t = _time(t)
    e = coordination_error(q_m, q_s)
    _same_length(t=t, q_m=e)
    m = np.ones_like(t, dtype=bool) if window is None else window_mask(t, *window)
    if not np.any(m):
        raise ValueError(f"window {window} holds no sample of t in [{t[0]}, {t[-1]}]")
    return rms(e, m)


def final_coordination_error(
    t: Any, q_m: Any, q_s: Any, t_release: float, settle: float = 5.0, tail: float = 1.0
) -> float:
    """Mean ``|q_m - q_s|`` (rad) over the last ``tail`` seconds of the run (objective 2).

    The operator is released at ``t_release`` (s); the run must extend at least ``settle`` s
    past it, else ValueError. The mean (not the RMS) is used: it is the plain "how far apart
    are they at the end" number, and on a converged tail the two agree.
    """
    t = _time(t)
    e = coordination_error(q_m, q_s)
    _same_length(t=t, q_m=e)
    checks.nonnegative("settle", settle, "s")
    checks.positive("tail", tail, "s")
    if not t[-1] - t_release >= settle - _TIME_TOL:
        raise ValueError(
            f"the series must extend settle = {settle} s past t_release = {t_release} s, "
            f"actual end: {t[-1]} s"
        )
    return float(np.mean(e[t >= t[-1] - tail - _TIME_TOL]))


@dataclass(frozen=True)
class DelayFreeDeviation:
    """RMS deviation (rad) from the delay-free run (objective 4).

    ``combined`` is the RMS of the stacked ``[q_m - q_m^free; q_s - q_s^free]``, i.e.
    ``sqrt(master^2 + slave^2)``.
    """

    master: float
    slave: float
    combined: float


def delay_free_deviation(
    q_m: Any, q_s: Any, q_m_free: Any, q_s_free: Any, mask: Any = None
) -> DelayFreeDeviation:
    """RMS of ``|q_m - q_m^free|`` and ``|q_s - q_s^free|`` (rad) over ``mask``.

    The ``*_free`` series come from the same scenario, operator and seed run with ``T = 0``
    and the same controller; all four have equal shapes (N, k).
    """
    arrays = {
        "q_m": _series("q_m", q_m),
        "q_s": _series("q_s", q_s),
        "q_m_free": _series("q_m_free", q_m_free),
        "q_s_free": _series("q_s_free", q_s_free),
    }
    _same_shape(**arrays)
    m = _mask(mask, arrays["q_m"].shape[0])
    master = rms(arrays["q_m"] - arrays["q_m_free"], m)
    slave = rms(arrays["q_s"] - arrays["q_s_free"], m)
    return DelayFreeDeviation(master=master, slave=slave, combined=math.hypot(master, slave))


def static_windows(
    t: Any,
    dq_m: Any,
    dq_s: Any,
    tau_env: Any,
    vel_threshold: float = 0.02,
    min_duration: float = 0.5,
    contact_threshold: float = CONTACT_THRESHOLD,
) -> np.ndarray:
    """Boolean mask (N,) of samples in static contact (objective 3, Proposition 1).

    A sample is static-contact when ``|dq_m| < vel_threshold`` and ``|dq_s| < vel_threshold``
    (rad/s) and ``|tau_env| > contact_threshold`` (N m); a contiguous run of such samples is
    kept only if it spans ``t[last] - t[first] >= min_duration`` (s).
    """
    t = _time(t)
    dq_m = _series("dq_m", dq_m)
    dq_s = _series("dq_s", dq_s)
    tau_env = _series("tau_env", tau_env)
    _same_shape(dq_m=dq_m, dq_s=dq_s, tau_env=tau_env)
    _same_length(t=t, dq_m=dq_m)
    checks.nonnegative("vel_threshold", vel_threshold, "rad/s")
    checks.nonnegative("min_duration", min_duration, "s")
    checks.nonnegative("contact_threshold", contact_threshold, "N m")
    candidate = (
        (_norms(dq_m) < vel_threshold)
        & (_norms(dq_s) < vel_threshold)
        & (_norms(tau_env) > contact_threshold)
    )
    edges = np.diff(np.concatenate(([0], candidate.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1  # inclusive last index of each run
    out = np.zeros_like(candidate)
    for i, j in zip(starts, ends, strict=True):
        if t[j] - t[i] >= min_duration - _TIME_TOL:
            out[i : j + 1] = True
    return out


@dataclass(frozen=True)
class ForceReflectionError:
    """Relative static force reflection error (dimensionless).

    ``per_joint[j] = mean|tau_op_j - tau_env_j| / mean|tau_env_j|`` over the mask, and
    ``norm`` the same with per-sample Euclidean norms. NaN where it does not apply: an empty
    mask, or a joint whose ``tau_env`` is zero over the whole mask.
    """

    per_joint: np.ndarray
    norm: float


def _relative(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), math.nan)


def static_force_reflection_error(tau_op: Any, tau_env: Any, mask: Any) -> ForceReflectionError:
    """Relative error of ``tau_op`` against ``tau_env`` (N m, (N, k)) over ``mask``.

    Proposition 1 asks for ``tau_op = tau_env`` in static contact, so ``tau_op = 1.1 tau_env``
    gives 0.1. ``mask`` is usually :func:`static_windows`; an empty mask gives all NaN, so
    "no static contact" is not mistaken for perfect reflection.
    """
    tau_op = _series("tau_op", tau_op)
    tau_env = _series("tau_env", tau_env)
    _same_shape(tau_op=tau_op, tau_env=tau_env)
    if tau_op.ndim == 1:
        tau_op, tau_env = tau_op[:, None], tau_env[:, None]
    m = _mask(mask, tau_op.shape[0])
    k = tau_op.shape[1]
    if not np.any(m):
        return ForceReflectionError(per_joint=np.full(k, math.nan), norm=math.nan)
    diff = tau_op[m] - tau_env[m]
    per_joint = _relative(np.mean(np.abs(diff), axis=0), np.mean(np.abs(tau_env[m]), axis=0))
    norm = _relative(np.mean(_norms(diff)), np.mean(_norms(tau_env[m])))
    return ForceReflectionError(per_joint=per_joint, norm=float(norm))


def prediction_error_rms(z_hat: Any, z: Any, mask: Any = None) -> float:
    """RMS of ``|zhat - z|`` over samples; (N, 4) for one predictor, (N, 8) for both stacked.

    Angles (rad) and velocities (rad/s) enter one norm unweighted, as in Lemma 2.
    """
    z_hat = _series("z_hat", z_hat, ncols=(4, 8))
    z = _series("z", z, ncols=(4, 8))
    _same_shape(z_hat=z_hat, z=z)
    return rms(z_hat - z, mask)


def stability(
    q_m: Any, dq_m: Any, q_s: Any, dq_s: Any, bound: float = STABILITY_BOUND
) -> dict[str, Any]:
    """Boundedness of ``X = [dq_m; dq_s; q_m - q_s]`` (eq 31; rad/s and rad).

    Returns ``stable`` (every sample finite and ``|X| < bound``), ``max_abs_X`` (the largest
    Euclidean norm ``|X_k|``; ``inf`` if any sample is non-finite), ``first_failure`` (index
    of the first non-finite or out-of-bound sample, or None) and ``norm_X`` (``|X_k|`` per
    sample, ``inf`` where non-finite).
    """
    arrays = {
        "q_m": _series("q_m", q_m),
        "dq_m": _series("dq_m", dq_m),
        "q_s": _series("q_s", q_s),
        "dq_s": _series("dq_s", dq_s),
    }
    _same_shape(**arrays)
    checks.positive("bound", bound)
    X = np.column_stack([arrays["dq_m"], arrays["dq_s"], arrays["q_m"] - arrays["q_s"]])  # eq (31)
    finite = np.all(np.isfinite(X), axis=1)
    norm_X = np.where(finite, np.linalg.norm(np.where(np.isfinite(X), X, 0.0), axis=1), math.inf)
    failed = norm_X >= bound
    first = int(np.argmax(failed)) if np.any(failed) else None
    max_abs_X = float(np.max(norm_X)) if norm_X.size else 0.0
    return {"stable": first is None, "max_abs_X": max_abs_X, "first_failure": first,
            "norm_X": norm_X}  # fmt: skip


def operator_power(tau_op: Any, dq_m: Any) -> np.ndarray:
    """Power the operator puts into the master, ``tau_op . dq_m`` (W) per sample, (N,)."""
    tau_op = _series("tau_op", tau_op)
    dq_m = _series("dq_m", dq_m)
    _same_shape(tau_op=tau_op, dq_m=dq_m)
    return tau_op * dq_m if tau_op.ndim == 1 else np.sum(tau_op * dq_m, axis=1)


def energy(t: Any, power: Any) -> np.ndarray:
    """Cumulative trapezoidal integral of ``power`` (W) over ``t`` (s): energy (J), (N,).

    Starts at 0 J on ``t[0]``; exact for piecewise-linear power.
    """
    t = _time(t)
    p = np.asarray(power, dtype=float)
    if p.shape != t.shape:
        raise ValueError(f"power must have shape {t.shape} like t, actual shape: {p.shape}")
    return np.concatenate(([0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))))


def stop_bands(limits=JOINT_LIMITS, tolerance: float = STOP_TOLERANCE) -> tuple:
    """Per joint ``(lo, hi)`` (rad): a joint angle strictly inside is off its stops, one at or
    beyond either end is on a stop (the rule of :func:`time_on_stop` and the env's info)."""
    return tuple((lo + tolerance, hi - tolerance) for lo, hi in limits)


def _on_stop(q: Any, limits, tolerance: float) -> np.ndarray:
    q = _series("q", q, ncols=(2,))
    on = np.zeros(q.shape[0], dtype=bool)
    for j, (lo, hi) in enumerate(stop_bands(limits, tolerance)):
        on |= (q[:, j] >= hi) | (q[:, j] <= lo)
    return on


def time_on_stop(t: Any, q: Any, limits=JOINT_LIMITS, tolerance: float = STOP_TOLERANCE) -> float:
    """Time (s) during which a joint of one arm is on a stop: within ``tolerance`` (rad) of a
    limit of ``limits`` (``((lo1, hi1), (lo2, hi2))``, rad) or past it.

    Each sample counts for the sampling interval that follows it (the last for the median
    interval), so a run at 1 kHz counts 1 ms per sample on the stop.
    """
    t = _time(t)
    on = _on_stop(q, limits, tolerance)
    _same_length(t=t, q=on)
    if t.size == 1:
        return 0.0
    widths = np.append(np.diff(t), np.median(np.diff(t)))
    return float(np.sum(widths[on]))


def stop_margin(q: Any, limits=JOINT_LIMITS) -> float:
    """Smallest distance (rad) of any joint angle in ``q`` (N, 2) to its stops; < 0 past one."""
    q = _series("q", q, ncols=(2,))
    margins = [np.minimum(q[:, j] - lo, hi - q[:, j]) for j, (lo, hi) in enumerate(limits)]
    return float(np.min(margins)) if q.shape[0] else math.nan


def coupling_torque(z_d: Any, tau_ext: Any, Mbar: Any, Bbar: Any, dt: float,
                    sign: float) -> np.ndarray:  # fmt: skip
    """The coupling torque ``tau_c`` (N m, (N, 2)) that drove a side's target dynamics
    ``Mbar ddq_d + Bbar dq_d = tau_c + sign tau_ext`` from sample k to k + 1, recovered exactly
    from the zero-order-hold step of the impedance layer: ``dq_d+ = Phi dq_d + Gam u``, so
    ``u = Gam^-1 (dq_d+ - Phi dq_d)``. ``z_d`` (N, 4) the desired states at each tick's
    start; ``sign`` +1 at the master, -1 at the slave. The last row is NaN (no next state)."""
    z_d = _series("z_d", z_d, ncols=(4,))
    tau_ext = _series("tau_ext", tau_ext, ncols=(2,))
    _same_length(z_d=z_d, tau_ext=tau_ext)
    dt = checks.positive("dt", dt, "s")
    Mbar = np.ascontiguousarray(Mbar, dtype=float)
    Bbar = np.ascontiguousarray(Bbar, dtype=float)
    phi, gam = _velocity_zoh(Mbar.shape, Mbar.tobytes(), Bbar.shape, Bbar.tobytes(), float(dt))
    out = np.full_like(tau_ext, np.nan)
    dq = z_d[:, 2:]
    u = np.linalg.solve(gam, (dq[1:] - dq[:-1] @ phi.T).T).T
    out[:-1] = u - sign * tau_ext[:-1]
    return out


@functools.lru_cache(maxsize=64)
def _velocity_zoh(m_shape, m_bytes, b_shape, b_bytes, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gam)`` of ``Mbar ddq + Bbar dq = u`` over one tick, velocity part, kept per
    exact input (the arrays' bytes: the same bits as computing it again; read-only)."""
    from scipy.linalg import expm

    minv = np.linalg.inv(np.frombuffer(m_bytes).reshape(m_shape))
    a = np.zeros((4, 4))
    a[:2, :2] = -minv @ np.frombuffer(b_bytes).reshape(b_shape)
    a[:2, 2:] = minv
    big = expm(a * dt)  # [[Phi, Gam], [0, I]] of the velocity subsystem
    phi, gam = big[:2, :2].copy(), big[:2, 2:].copy()
    phi.setflags(write=False)
    gam.setflags(write=False)
    return phi, gam


def network_energy(dt: float, dq_md: Any, tau_md: Any, dq_sd: Any, tau_sd: Any) -> np.ndarray:
    """Energy (J) stored in the communication block (couplings and channel) after each tick,
    ``E(k) = -sum_{i<=k} dt (tau_md . dq_md + tau_sd . dq_sd)``: what the two sides' target
    dynamics put into it minus what they took out (the discrete observer of the TDPA). A
    passive block keeps ``E >= 0``. NaN rows (the last) count as 0."""
    dt = checks.positive("dt", dt, "s")
    named = {"dq_md": dq_md, "tau_md": tau_md, "dq_sd": dq_sd, "tau_sd": tau_sd}
    parts = [_series(n, x, ncols=(2,)) for n, x in named.items()]
    _same_shape(**dict(zip(named, parts, strict=True)))
    p = np.sum(parts[0] * parts[1], axis=1) + np.sum(parts[2] * parts[3], axis=1)
    return -dt * np.cumsum(np.nan_to_num(p, nan=0.0))


def stiffness(force: Any, depth: Any, mask: Any = None) -> float:
    """Least-squares stiffness ``sum F d / sum d^2`` (N/m) through the contact point, over the
    samples of ``mask`` where the depth ``d`` (m) past the contact point is positive; NaN if
    there are none."""
    f = _series("force", force)
    d = _series("depth", depth)
    _same_shape(force=f, depth=d)
    keep = d > 0 if mask is None else _mask(mask, d.size) & (d > 0)
    if not keep.any():
        return math.nan
    return float(np.sum(f[keep] * d[keep]) / np.sum(d[keep] ** 2))


def transparency(
    q_m: Any, tau_op: Any, q_s: Any, tau_env: Any, wall_distance: float, mask: Any,
    params=None, tip_radius: float | None = None,
) -> tuple[float, float]:  # fmt: skip
    """``(felt, environment)`` stiffness (N/m) along the wall normal ``x`` over ``mask``: the
    hand force ``F_x`` (from ``tau = J^T F``) against the tip's depth past the contact point
    ``x = wall_distance - tip_radius``, the operator's at the master, the wall's at the slave.
    Their ratio is the transparency (Lawrence 1993: the impedance transmitted to the operator
    against the environment's; 1 is transparent). ``params``: the arms' ``ArmParams``, one for
    both or ``(master, slave)`` (None: the nominal arm). ``tau_env`` includes the wall's
    friction moment at the tip, whose share of ``F_x`` is not separated out."""
    from .arm import ArmParams
    from .defaults import TIP_RADIUS

    pair = params if isinstance(params, tuple) else (params, params)
    pair = tuple(ArmParams() if p is None else p for p in pair)
    contact_x = float(wall_distance) - (TIP_RADIUS if tip_radius is None else tip_radius)
    out = []
    for (q, tau), arm in zip(((q_m, tau_op), (q_s, tau_env)), pair, strict=True):
        l1, l2 = arm.l1, arm.l2
        q = _series("q", q, ncols=(2,))
        tau = _series("tau", tau, ncols=(2,))
        _same_length(q=q, tau=tau)
        keep = _mask(mask, q.shape[0])
        # only the samples of the mask: the same values, element by element, as over the whole
        # series (which costs a trigonometric pass over every tick of a 40 s run)
        q, tau = q[keep], tau[keep]
        q1, q12 = q[:, 0], q[:, 0] + q[:, 1]
        s1, s12, c1, c12 = np.sin(q1), np.sin(q12), np.cos(q1), np.cos(q12)
        j11, j12 = -l1 * s1 - l2 * s12, -l2 * s12
        j21, j22 = l1 * c1 + l2 * c12, l2 * c12
        with np.errstate(divide="ignore", invalid="ignore"):  # singular poses: not in contact
            force = (j22 * tau[:, 0] - j21 * tau[:, 1]) / (j11 * j22 - j12 * j21)  # J^-T tau, x
        depth = l1 * c1 + l2 * c12 - contact_x
        out.append(stiffness(force, depth))
    return out[0], out[1]


def _lowpass(t: np.ndarray, x: np.ndarray, width: float, at: Any = None) -> np.ndarray:
    """Centred moving average of ``x`` (N, k) over ``width`` s (a ~1/width Hz low-pass), by
    cumulative sums; near the ends the box holds only the samples that exist (no padding).
    ``at``: a boolean mask of the outputs wanted (their rows only; None: every row)."""
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    n = max(1, int(round(width / step))) if step > 0 else 1
    m = x.shape[0]
    c = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])  # c[i] = sum x[:i]
    rows = np.arange(m) if at is None else np.flatnonzero(_mask(at, m))
    end = rows + (n - 1) // 2 + 1  # the box of output i is x[end - n : end]
    lo, hi = np.maximum(end - n, 0), np.minimum(end, m)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def _rms_peak(x: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    if not mask.any():
        return math.nan, math.nan
    n = _norms(x[mask])
    return float(np.sqrt(np.mean(n * n))), float(np.max(n))


def _literature(series, t, driven, contact_window, static, contact_threshold, wall_distance,
                params, dt) -> dict[str, float]:  # fmt: skip
    """The literature's measures of :func:`summarize` (docs/design.md section 16)."""
    q_m, q_s = np.asarray(series["q_m"]), np.asarray(series["q_s"])
    tau_op, tau_env = np.asarray(series["tau_op"]), np.asarray(series["tau_env"])
    touching = _norms(tau_env) > contact_threshold
    free = driven & ~touching
    contact = touching & (
        np.ones_like(touching) if contact_window is None else window_mask(t, *contact_window)
    )
    e = q_m - q_s
    f = tau_op - tau_env
    out = {}
    out["rms_position_error_free"], out["peak_position_error_free"] = _rms_peak(e, free)
    out["rms_position_error_contact"], out["peak_position_error_contact"] = _rms_peak(e, contact)
    out["rms_force_error_free"] = _rms_peak(f, free)[0]
    out["rms_force_error_contact"], out["peak_force_error_contact"] = _rms_peak(f, contact)
    out["rms_force_contact"] = _rms_peak(tau_env, contact)[0]
    q_free = q_m[free]
    out["rms_motion_free"] = (
        float(np.sqrt(np.mean(np.sum((q_free - q_free.mean(axis=0)) ** 2, axis=1))))
        if q_free.size
        else math.nan
    )
    out["energy_operator"] = float(energy(t, operator_power(tau_op, series["dq_m"]))[-1])
    out["energy_environment"] = float(energy(t, operator_power(tau_env, series["dq_s"]))[-1])
    out["energy_network_final"] = out["energy_network_min"] = math.nan
    if "tau_md" in series and dt is not None:
        e_net = network_energy(dt, np.asarray(series["z_md"])[:, 2:], series["tau_md"],
                               np.asarray(series["z_sd"])[:, 2:], series["tau_sd"])  # fmt: skip
        if np.isfinite(e_net).all() and e_net.size:
            out["energy_network_final"] = float(e_net[-1])
            out["energy_network_min"] = float(min(0.0, e_net.min()))
    felt = env = low = math.nan
    if wall_distance is not None and contact.any():
        felt, env = transparency(q_m, tau_op, q_s, tau_env, wall_distance, static, params)
        # the low-passed signals at the contact samples only (all that the stiffness reads)
        lp = {k: _lowpass(t, np.asarray(series[k]), 1.0, contact)
              for k in ("q_m", "tau_op", "q_s")}  # fmt: skip
        lp_env = _lowpass(t, tau_env, 1.0, contact)
        lf_felt, lf_env = transparency(lp["q_m"], lp["tau_op"], lp["q_s"], lp_env,
                                       wall_distance, None, params)  # fmt: skip
        low = lf_felt / lf_env if lf_env and math.isfinite(lf_env) else math.nan
    out["felt_stiffness"], out["environment_stiffness"] = felt, env
    out["transparency_static"] = felt / env if env and math.isfinite(env) else math.nan
    out["transparency_lowfreq"] = low
    return out


def summarize(
    series: Mapping[str, Any],
    *,
    window: tuple[float, float] | None = None,
    t_release: float | None = None,
    contact_window: tuple[float, float] | None = None,
    settle: float = 5.0,
    vel_threshold: float = 0.02,
    min_duration: float = 0.5,
    contact_threshold: float = CONTACT_THRESHOLD,
    bound: float = STABILITY_BOUND,
    wall_distance: float | None = None,
    params=None,
    dt: float | None = None,
    growth_window: tuple[float, float] | None = None,
) -> dict[str, float | bool]:
    """Every scalar metric of one run, keyed by :data:`SUMMARY_KEYS` (units in :data:`UNITS`),
    then the measures of :data:`OUTCOME_KEYS` from which :func:`outcome` classifies the run.

    ``series`` holds ``t, q_m, dq_m, q_s, dq_s, tau_op, tau_env`` and optionally ``zhat`` with
    ``z`` (prediction and truth) and ``q_m_free`` with ``q_s_free`` (the delay-free run).
    ``window`` (s) is the driven window, default the whole run, used for the coordination and
    delay-free RMS; ``t_release`` (s) the time the operator lets go, None if never;
    ``contact_window`` (s) limits the static-contact search, default the whole run (free motion
    finds none, as ``|tau_env|`` stays below ``contact_threshold``); ``growth_window`` (s)
    where :func:`outcome` looks for a growing ``|X|``, default the driven window.

    The literature's measures (``*_position_error_*``, ``*_force_error_*``, energies,
    transparency; docs/design.md section 16) split the driven window into samples without
    contact and the contact window's samples in contact (``|tau_env| > contact_threshold``).
    The network energy needs ``z_md``, ``z_sd``, ``tau_md``, ``tau_sd`` in ``series``
    (:func:`coupling_torque`) and ``dt``; the stiffnesses need ``wall_distance`` (m, the wall
    face in the slave's base frame) and the arms' ``params`` (one ``ArmParams`` or ``(master,
    slave)``; None: the nominal arm).

    NaN marks a metric that does not apply: ``final_coordination_error`` without a release,
    ``rms_delay_free_deviation`` without the free run, ``rms_prediction_error`` without a
    prediction, ``static_force_reflection_error`` (the norm-wise value) without static contact.
    """
    required = ("t", "q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env")
    missing = [k for k in required if k not in series]
    if missing:
        raise ValueError(f"series lacks keys {missing}, actual keys: {sorted(series)}")
    for a, b in (("zhat", "z"), ("q_m_free", "q_s_free")):
        if (a in series) != (b in series):
            raise ValueError(f"series must hold both {a!r} and {b!r} or neither")
    t = _time(series["t"])
    q_m, q_s = series["q_m"], series["q_s"]
    driven = np.ones_like(t, dtype=bool) if window is None else window_mask(t, *window)

    static = static_windows(
        t,
        series["dq_m"],
        series["dq_s"],
        series["tau_env"],
        vel_threshold=vel_threshold,
        min_duration=min_duration,
        contact_threshold=contact_threshold,
    )
    if contact_window is not None:
        static &= window_mask(t, *contact_window)

    final = math.nan
    if t_release is not None:
        final = final_coordination_error(t, q_m, q_s, t_release, settle=settle)
    free = math.nan
    if "q_m_free" in series:
        free = delay_free_deviation(
            q_m, q_s, series["q_m_free"], series["q_s_free"], driven
        ).combined
    pred = math.nan
    if "zhat" in series:
        pred = prediction_error_rms(series["zhat"], series["z"])
    stab = stability(q_m, series["dq_m"], q_s, series["dq_s"], bound=bound)
    literature = _literature(
        series, t, driven, contact_window, static, contact_threshold, wall_distance, params, dt
    )
    outcome_inputs = {k: literature.pop(k) for k in ("rms_force_contact", "rms_motion_free")}
    return {
        "rms_coordination_error": rms_coordination_error(t, q_m, q_s, window),
        "final_coordination_error": final,
        "rms_delay_free_deviation": free,
        "static_force_reflection_error": static_force_reflection_error(
            series["tau_op"], series["tau_env"], static
        ).norm,
        "rms_prediction_error": pred,
        "stable": bool(stab["stable"]),
        "max_abs_X": stab["max_abs_X"],
        "time_on_stop_master": time_on_stop(t, q_m),
        "time_on_stop_slave": time_on_stop(t, q_s),
        "min_stop_margin": min(stop_margin(q_m), stop_margin(q_s)),
        **literature,
        **_outcome_measures(
            t,
            stab["norm_X"],
            series["dq_m"],
            series["dq_s"],
            driven if growth_window is None else window_mask(t, *growth_window),
            t_release,
        ),  # fmt: skip
        **outcome_inputs,
    }


def state_norm_sq(q_m: Any, dq_m: Any, q_s: Any, dq_s: Any) -> float:
    """``|X|^2`` of one sample, ``X = [dq_m; dq_s; q_m - q_s]`` (eq 31), in scalar arithmetic
    (it runs every tick)."""
    qm1, qm2 = q_m.tolist()
    qs1, qs2 = q_s.tolist()
    vm1, vm2 = dq_m.tolist()
    vs1, vs2 = dq_s.tolist()
    e1, e2 = qm1 - qs1, qm2 - qs2
    return e1 * e1 + e2 * e2 + vm1 * vm1 + vm2 * vm2 + vs1 * vs1 + vs2 * vs2


def instability(norm_sq: float, t: float, bound: float = STABILITY_BOUND) -> str | None:
    """The one instability criterion of every run (the env, the runner, the benchmarks):
    ``X`` non-finite or ``|X| >= bound`` (:func:`stability` applied to one sample). ``norm_sq``
    is ``|X|^2`` (:func:`state_norm_sq`); returns the reason, with the time ``t`` (s), or None.
    """
    if not math.isfinite(norm_sq):
        return f"unstable: non-finite state at t = {t:.3f} s"
    if norm_sq >= bound * bound:
        return f"unstable: |X| = {math.sqrt(norm_sq):.3g} >= {bound} at t = {t:.3f} s"
    return None
