# Delay sweep: every controller on free motion (case x.1) from T = 0 to beyond 1 s, with Lemma 2.
"""Stage 3 of the benchmark: metrics and stability against the mean delay.

Each point is ``T(t) = mean + a sin t`` with ``a = 0.6 mean`` (case 2's ratio 0.3 / 0.5), capped
at ``a = 0.9`` (``T+ = a`` must stay below 1); ``T* = mean + a``. The scenario is the free
motion of cases 1.1 / 2.1 with the delay overridden, on the numpy plant (the ``backend``
column says so). Each delayed run is paired with the same controller at ``T = 0``.

Lemma 2 (the predictor's certificate, :mod:`teleop_gym.stability`) is evaluated at each point's
``(T*, T+)``; it concerns predictive PD's prediction error and is the same in every row of a
point. ``lemma2_boundary_mean`` (sweep.json) is the mean delay along the ratio line where it
stops holding, by bisection.

Run on its own: ``python -m benchmarks.sweep [--quick] [--workers N] [--out DIR]``; the full
benchmark (``python -m benchmarks.paper``) runs it as one of its stages.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym import stability
from teleop_gym.control import CONTROLLERS, Gains
from teleop_gym.metrics import SUMMARY_KEYS

from . import report
from ._common import FIG_DPI, Play, metric_row, play_duration, pyplot, sweep_delay, twin

__all__ = ["COLUMNS", "SweepConfig", "assemble", "certificates", "plan", "plot"]

RATIO = 0.6  # amplitude / mean, as in case 2 (0.3 / 0.5)
AMPLITUDE_CAP = 0.9  # s; T+ = amplitude (omega = 1 rad/s) must stay < 1
SCENARIO = "case1.1"

# A point is "degraded" when any of these holds (thresholds fixed before looking at results):
DEGRADED_FINAL = 1e-2  # rad, final coordination error: no coordination after release
DEGRADED_DEVIATION = 0.1  # rad, RMS delay-free deviation (the q2 motion is +-0.4 rad)

COLUMNS = (
    "scenario",
    "controller",
    "seed",
    "backend",
    "duration_s",
    "mean_delay_s",
    "amplitude_s",
    "t_max_s",
    "t_rate",
    *SUMMARY_KEYS,
    "degraded",
    "lemma2_feasible",
    "lemma2_min_gamma",
    "lemma2_max_t_max_s",
)


@dataclass(frozen=True)
class SweepConfig:
    means: tuple[float, ...] = (0.0, 0.15, 0.3, 0.5, 0.7, 0.85, 1.0, 1.2)
    backend: str = "numpy"
    # s: driven to 25 s, released at 25 s; the final error needs >= 5 s after release
    duration: float | None = 31.0
    seed: int = 0
    controllers: tuple[str, ...] = CONTROLLERS


def point_delay(mean: float) -> tuple[float, float]:
    return sweep_delay(mean, RATIO, AMPLITUDE_CAP)


def plan(cfg: SweepConfig) -> list[Play]:
    plays = []
    for mean in cfg.means:
        for c in cfg.controllers:
            p = Play(SCENARIO, c, cfg.seed, point_delay(mean), 1.0, cfg.backend, cfg.duration)
            plays += [p, twin(p)]
    return plays


@cache
def _lemma2_point(t_max: float, t_rate: float) -> tuple[bool, float, float]:
    """(feasible for some gamma, minimal gamma with the +I of block (1,1), largest T* at this
    T+); memoised: a point's certificate is asked for by every controller's row."""
    gains = Gains()
    if t_max == 0:
        # No delay: (24) is dz~ = (A + E) z~ + d, and A + E is Hurwitz (Gains checks it).
        return True, math.nan, stability.max_feasible_t_max(gains, t_rate, tol=1e-2)
    ok, _ = stability.feasible_any_gamma(gains, t_max, t_rate)
    gamma = stability.lemma2(gains, t_max, t_rate).min_gamma if ok else None
    bound = stability.max_feasible_t_max(gains, t_rate, tol=1e-2)
    return ok, (math.nan if gamma is None else float(gamma)), bound


def _boundary_mean(hi: float = 2.0, tol: float = 1e-3) -> float:
    """Mean delay (s) on the sweep's ratio line where Lemma 2 stops holding (bisection; the
    LMI's feasibility is monotone in T* and T+, and both grow with the mean)."""
    gains = Gains()

    def ok(mean: float) -> bool:
        m, a = point_delay(mean)
        return stability.feasible_any_gamma(gains, m + a, a)[0]

    lo = tol
    if not ok(lo):
        return 0.0
    if ok(hi):
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def certificates(cfg: SweepConfig) -> dict[str, Any]:
    """Lemma 2 at every sweep point and the boundary: the cvxpy part, run beside the pool."""
    points = {}
    for mean in cfg.means:
        m, a = point_delay(mean)
        points[mean] = _lemma2_point(m + a, a)
    return {"points": points, "boundary_mean_s": _boundary_mean()}


def assemble(cfg: SweepConfig, results: dict, certs: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for mean in cfg.means:
        m, a = point_delay(mean)
        feasible, gamma, bound = certs["points"][mean]
        for c in cfg.controllers:
            p = Play(SCENARIO, c, cfg.seed, (m, a), 1.0, cfg.backend, cfg.duration)
            row = {
                "scenario": SCENARIO,
                "controller": c,
                "seed": cfg.seed,
                "backend": cfg.backend,
                "duration_s": play_duration(p),
                "mean_delay_s": m,
                "amplitude_s": a,
                "t_max_s": m + a,
                "t_rate": a,
                **metric_row(p, results),
                "lemma2_feasible": feasible,
                "lemma2_min_gamma": gamma,
                "lemma2_max_t_max_s": bound,
            }
            row["degraded"] = is_degraded(row)
            rows.append(row)
    return rows


def is_degraded(row: dict[str, Any]) -> bool:
    final, dev = row["final_coordination_error"], row["rms_delay_free_deviation"]
    stable = row["stable"]
    if isinstance(stable, float) and math.isnan(stable):  # the run failed (failures.json)
        return True
    return bool(
        not stable
        or (math.isfinite(final) and final > DEGRADED_FINAL)
        or (math.isfinite(dev) and dev > DEGRADED_DEVIATION)
    )


_PANELS = (
    ("rms_coordination_error", "RMS coordination error (rad)", False),
    ("final_coordination_error", "final coordination error (rad)", True),
    ("rms_delay_free_deviation", "RMS delay-free deviation (rad)", False),
    ("rms_prediction_error", "RMS prediction error (rad, rad/s)", False),
)
_STYLE = {"predictive_pd": "o-", "pd": "s-", "wave": "^-", "delay_free": "k:"}


def plot(path: str | Path, rows: Sequence[dict[str, Any]], boundary_mean: float) -> None:
    """One figure, four panels against the mean delay; open markers: degraded, red x:
    unstable; grey: where the Lemma 2 certificate no longer holds."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(9.0, 6.4), sharex=True, constrained_layout=True)
    means = sorted({r["mean_delay_s"] for r in rows})
    x_hi = max(means) * 1.05 if means else 1.0
    for ax, (key, label, log) in zip(axes.flat, _PANELS, strict=True):
        for c in dict.fromkeys(r["controller"] for r in rows):
            sel = [r for r in rows if r["controller"] == c]
            x = np.array([r["mean_delay_s"] for r in sel])
            y = np.array([r[key] for r in sel], dtype=float)
            if not np.isfinite(y).any():
                continue
            (line,) = ax.plot(x, y, _STYLE.get(c, "o-"), label=c, ms=5, lw=1.2)
            bad = np.array([r["degraded"] for r in sel])
            if bad.any():
                ax.plot(x[bad], y[bad], "o", mfc="white", mec=line.get_color(), ms=8, lw=0)
            unstable = np.array([not r["stable"] for r in sel])
            if unstable.any():
                ax.plot(x[unstable], np.nan_to_num(y[unstable], nan=0.0), "rx", ms=10, mew=2)
        if boundary_mean < x_hi:
            ax.axvspan(boundary_mean, x_hi, color="0.5", alpha=0.15, lw=0)
            ax.axvline(boundary_mean, color="0.4", lw=1, ls="--")
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.set_xlim(0, x_hi)
    for ax in axes[1]:
        ax.set_xlabel("mean delay (s);  T(t) = mean + 0.6 mean sin t")
    axes[0, 0].legend(fontsize=8, loc="upper left")
    axes[0, 1].text(
        0.02, 0.97,
        f"grey: Lemma 2 fails (mean > {boundary_mean:.2f} s)\nopen marker: degraded\n"
        "red x: unstable",
        transform=axes[0, 1].transAxes, va="top", fontsize=8,
    )  # fmt: skip
    backend = rows[0]["backend"] if rows else ""
    fig.suptitle(f"Delay sweep, free motion ({SCENARIO} with the delay overridden, {backend})")
    fig.savefig(path, dpi=FIG_DPI)
    plt.close(fig)


def write(out: Path, rows: list[dict[str, Any]], certs: dict[str, Any], cfg: SweepConfig):
    report.write_csv(out / "delay_sweep.csv", rows, COLUMNS)
    plot(out / "delay_sweep.png", rows, certs["boundary_mean_s"])
    report.write_json(
        out / "delay_sweep.json",
        {
            "ratio_amplitude_to_mean": RATIO,
            "amplitude_cap_s": AMPLITUDE_CAP,
            "lemma2_boundary_mean_s": certs["boundary_mean_s"],
            "degraded_if": {
                "stable": False,
                "final_coordination_error_above_rad": DEGRADED_FINAL,
                "rms_delay_free_deviation_above_rad": DEGRADED_DEVIATION,
            },
            "first_degraded_mean_s": first_degraded(rows),
            "rows": rows,
        },
    )


def first_degraded(rows: Sequence[dict[str, Any]]) -> dict[str, float | None]:
    """Per controller, the smallest mean delay (s) of a degraded point (None: none)."""
    out: dict[str, float | None] = {}
    for r in sorted(rows, key=lambda r: r["mean_delay_s"]):
        out.setdefault(r["controller"], None)
        if r["degraded"] and out[r["controller"]] is None:
            out[r["controller"]] = r["mean_delay_s"]
    return out


QUICK = SweepConfig(means=(0.0, 0.5, 1.2), duration=6.0)


if __name__ == "__main__":
    # The program ``python -m benchmarks.sweep``: the benchmark's main with this stage only
    # (same options). Imported here, never at import time: run imports this module.
    from .run import main

    sys.exit(main(["--only", "sweep", *sys.argv[1:]]))
