# The benchmark: the paper's four cases, its claims, a delay sweep and the Mbar, Bbar scaling.
"""Reproduce section 5 of "Predictive PD Control for Teleoperation with Communication Time Delay".

Usage::

    python -m benchmarks.paper [--quick] [--workers N] [--seeds K] [--out benchmarks/results]
                               [--ray [ADDRESS]] [--render-only]

One command, six stages; the simulations of the first five run in one process pool (every distinct
simulation once):

1. paper cases 1.1, 1.2, 2.1, 2.2 x {predictive_pd, pd, wave, delay_free} x seeds, PyBullet:
   ``paper_cases.csv`` / ``.json``, one figure per case and controller (seed 0,
   ``fig_<case>_<controller>.png``), ``summary.md`` (mean ± std over seeds);
2. the paper's claims, with verdicts computed from ``paper_cases.csv`` and ``scaling.csv``
   against the thresholds in :data:`THRESHOLDS`: ``claims.md`` / ``.json``;
3. the delay sweep (:mod:`.sweep`): ``delay_sweep.csv`` / ``.json`` / ``.png``;
4. the Mbar, Bbar scaling (:mod:`.scaling`): ``scaling.csv`` / ``.md`` / ``.png``;
5. the paper cases on both plants (:mod:`.cross_backend`): ``cross_backend.csv`` / ``.md``;
6. one clip per paper case, predictive PD and PD side by side, with the overlays
   (:mod:`.clips`): ``clips/<case>.mp4`` and the still ``clips/case2.2.png``.

Seeds: seed 0 is the paper's noiseless scripted operator; seeds 1.. add band-limited torque
noise of std :data:`_common.NOISE_STD` N m to the operator (the only source of variation: the
plant and channel are deterministic). ``--quick`` is a smoke run (about a minute: numpy
plant, 6 s runs, one seed, three sweep points): same files and columns, numbers not
meaningful (no release, no static contact). Timings go to ``timing.json`` only, so two runs
write identical CSVs; rows are sorted, so they do not depend on ``--workers`` either.

``--ray [ADDRESS]`` runs every run as a Ray task (:mod:`teleop_gym.parallel`): on a local Ray
with ``--workers`` CPUs, or on the cluster at ``ADDRESS``; the files are the same bytes. A run
that raises is reported with its cell (also in ``failures.json``, exit status 1); its rows hold
NaN and every other result is written.

``--render-only`` simulates nothing: it rewrites ``stats.md``, ``cross_backend.md`` and the
docs' generated sections (the README's table, the Benchmark page's statistical rows and
findings, :mod:`.findings`) from the CSVs already in ``--out``.

This module is stage 1 and 2 (the paper cases and the claims) and the published tables they
write; the command line, the stage registry and the orchestration live in
:mod:`benchmarks.run` (``python -m benchmarks.paper`` is that command line), which imports
the stages: no stage imports it.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from teleop_gym.control import CONTROLLERS
from teleop_gym.metrics import OUTCOME_KEYS, SUMMARY_KEYS, UNITS, UNITS_OUTCOME, outcome
from teleop_gym.scenarios import get_scenario

from . import report
from ._common import (
    LEARNED,
    NOISE_STD,
    Play,
    metric_row,
    noise_for_seed,
    play_duration,
    twin,
)
from .claim_rules import CASES, THRESHOLDS
from .claim_rules import fmt as _fmt
from .claim_rules import per_run_claims as _claims

__all__ = ["COLUMNS", "THRESHOLDS", "PaperConfig", "claims", "table_from_csv"]

# the shipped residuals were trained on free motion under case-2-sized delays
LEARNED_CASES = ("case2.1",)
RESULTS = Path(__file__).resolve().parent / "results"

COLUMNS = ("scenario", "controller", "seed", "operator_noise_std", "backend", "duration_s",
           "outcome", *SUMMARY_KEYS, *OUTCOME_KEYS, "lemma2_certified")  # fmt: skip

table_from_csv = report.table_from_csv


@dataclass(frozen=True)
class PaperConfig:
    """What the paper stage reads of the suite's configuration (:class:`benchmarks.run.Config`
    extends it with the other stages' configs)."""

    seeds: int = 2  # seed 0: the noiseless operator; seed 1: with torque noise
    backend: str = "pybullet"
    duration: float | None = None
    quick: bool = False
    learned: bool = False  # rows for the shipped learned residuals (needs stable-baselines3)


# --- stage 1: paper cases ------------------------------------------------------------------


def _paper_play(cfg: PaperConfig, case: str, controller: str, seed: int) -> Play:
    return Play(case, controller, seed, None, 1.0, cfg.backend, cfg.duration, noise_for_seed(seed))


def _cells(cfg: PaperConfig) -> list[tuple[str, str]]:
    """(case, controller) cells of the paper table; learned residuals where they can run."""
    cells = [(case, c) for case in CASES for c in CONTROLLERS]
    if cfg.learned:
        cells += [(case, c) for case in LEARNED_CASES for c in LEARNED]
    return cells


def paper_plan(cfg: PaperConfig) -> list[Play]:
    plays = []
    for case, c in _cells(cfg):
        for seed in range(cfg.seeds):
            p = _paper_play(cfg, case, c, seed)
            plays += [p, twin(p)]
    return plays


def paper_figures(cfg: PaperConfig, out: Path) -> list[tuple[Play, str]]:
    return [(_paper_play(cfg, case, c, 0), str(out / f"fig_{case}_{c}.png"))
            for case in CASES for c in CONTROLLERS]  # fmt: skip


def paper_rows(cfg: PaperConfig, results: dict) -> list[dict[str, Any]]:
    rows = []
    for case, c in _cells(cfg):
        for seed in range(cfg.seeds):
            p = _paper_play(cfg, case, c, seed)
            rows.append({
                "scenario": case,
                "controller": c,
                "seed": seed,
                "operator_noise_std": p.noise_std,
                "backend": p.backend,
                "duration_s": play_duration(p),
                **metric_row(p, results),
            })  # fmt: skip
            rows[-1]["outcome"] = outcome(rows[-1], get_scenario(case).contact)
    return rows


# --- stage 2: claims -------------------------------------------------------------------------


def _seed0(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if r["seed"] == 0]


def claims(paper: Sequence[dict[str, Any]], scale: Sequence[dict[str, Any]]) -> list[dict]:
    """The paper's claims with verdicts over all seeds (``verdict``) and for seed 0 alone
    (``verdict_seed0``, the paper's noiseless operator); see :func:`_claims`."""
    found = _claims(paper, scale)
    for c, c0 in zip(found, _claims(_seed0(paper), scale), strict=True):
        c["verdict_seed0"] = c0["verdict"]
        if c["verdict"] != "holds" and c["id"] in NOTES:
            c["note"] = NOTES[c["id"]].format(**note_figures(paper, scale))
        c["joint_stops"] = _on_stops(paper if c["id"] in CLAIM_RUNS else scale, c["id"])
    return found


# The runs each claim reads: (scenarios, controllers) of paper_cases.csv; the last claim reads
# scaling.csv (predictive PD on cases 2.1 and 2.2, every factor).
CLAIM_RUNS = {
    "coordination_after_release": (CASES, ("predictive_pd",)),
    "prediction_reduces_coordination_error": (("case1.1",), ("predictive_pd", "pd")),
    "static_force_reflection_case1.2": (("case1.2",), ("predictive_pd",)),
    "force_reflection_inaccurate_case2.2": (("case1.2", "case2.2"), ("predictive_pd",)),
}


def _on_stops(rows: Sequence[dict[str, Any]], claim: str) -> list[str]:
    """The runs a claim reads that had a joint on a stop: its numbers are shaped by the stop."""
    scenarios, controllers = CLAIM_RUNS.get(claim, (("case2.1", "case2.2"), ("predictive_pd",)))
    found = []
    for r in rows:
        if r["scenario"] not in scenarios or r["controller"] not in controllers:
            continue
        m, s = float(r.get("time_on_stop_master", 0.0)), float(r.get("time_on_stop_slave", 0.0))
        if m > 0 or s > 0:
            where = f"factor {r['impedance_factor']:g}" if "impedance_factor" in r else ""
            found.append(
                f"{r['scenario']} {r['controller']} seed {r['seed']}{' ' + where if where else ''}"
                f": master {m:.3g} s, slave {s:.3g} s on a stop"
            )
    return found


def _measured_md(measured: dict[str, Any]) -> str:
    items = []
    for k, v in measured.items():
        if isinstance(v, dict):
            items.append(f"{k}: " + ", ".join(f"{a} {b}" for a, b in v.items()))
        elif isinstance(v, list) and v and isinstance(v[0], bool):
            items.append(f"{k}: {v}")
        elif isinstance(v, list):
            items.append(f"{k}: {_fmt(v)}")
        else:
            items.append(f"{k}: {v}")
    return "; ".join(items)


def claims_md(found: Sequence[dict[str, Any]], seeds: int) -> str:
    lines = [
        "# The paper's claims, checked in simulation",
        "",
        f"Verdicts computed from `paper_cases.csv` ({seeds} seed(s) per cell; per-seed claims "
        "must hold for every seed) and `scaling.csv` (seed 0), with the thresholds stated in "
        "each test. Generated by `python -m benchmarks.paper`; never tuned into agreement.",
        "",
        "| claim | test | verdict (all seeds) | verdict (seed 0, noiseless) |",
        "|---|---|---|---|",
    ]
    for c in found:
        verdict = c["verdict"] + (" (runs on a joint stop, see below)" if c["joint_stops"] else "")
        lines.append(f"| {c['claim']} | {c['test']} | **{verdict}** | {c['verdict_seed0']} |")
    lines += ["", "## Measured values", ""]
    for c in found:
        lines.append(f"- `{c['id']}` ({c['verdict']}): {_measured_md(c['measured'])}")
        if "note" in c:
            lines.append(f"  - Why: {c['note']}")
        if c["joint_stops"]:
            lines.append(
                "  - Shaped by joint stops (the controller's own excursion reaches a stop of "
                "the URDF; the numbers include the stop's effect): " + "; ".join(c["joint_stops"])
            )
    return "\n".join(lines) + "\n"


# Why a claim does not (fully) hold, keyed by claim id. Written after reading the numbers of
# the full run: they explain a verdict, they never change one (shown only when it is not
# "holds").
NOTES: dict[str, str] = {
    "static_force_reflection_case1.2": (
        "It holds for the noiseless operator (seed 0, the paper's setting). With operator "
        "torque noise (seeds > 0) the error is dominated by the noise itself: tau_op carries "
        "band-limited noise that tau_env, a delay later, cannot follow, and even the "
        "delay-free oracle measures about {oracle_noisy} on those seeds, i.e. the threshold "
        "sits at the noise floor. Predictive PD's bias adds to it; PD without prediction does "
        "better in static contact (compare the pd rows)."
    ),
    "force_reflection_inaccurate_case2.2": (
        "A NaN means that run never held still in contact long enough (|dq| < 0.02 rad/s for "
        ">= 0.5 s) for a static window (the slave bounces on the wall): the static metric "
        "does not apply, and a NaN counts as a failed check."
    ),
    "larger_impedance_improves_case2.2_costs_free_motion": (
        "Force reflection and the prediction error improve strongly and the free-motion "
        "coordination error rises, as the paper says (seed 0: static force error "
        "{scaled_force}). The delay-free deviation is not "
        "monotone in the factor: it is measured against the delay-free run with the same "
        "scaled impedance, which is itself more sluggish, so it measures what the delay does "
        "to the scaled system rather than the loss of free-motion performance relative to "
        "eq (40)."
    ),
}


def _percent(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    v = 100 * x
    return f"{v:.0f} %" if abs(v) >= 100 else f"{v:.2g} %"


def note_figures(paper: Sequence[dict[str, Any]], scale: Sequence[dict[str, Any]]) -> dict:
    """The figures :data:`NOTES` quote, read from the rows (``{name}`` in a note)."""
    f = "static_force_reflection_error"
    oracle_rows = [
        r for r in paper if (r["scenario"], r["controller"]) == ("case1.2", "delay_free")
    ]
    noisy = [float(r[f]) for r in oracle_rows if r["seed"] > 0]
    finite = [v for v in noisy if math.isfinite(v)]
    oracle = sum(finite) / len(finite) if finite and len(finite) == len(noisy) else math.nan
    points = sorted((r["impedance_factor"], float(r[f])) for r in scale
                    if r["scenario"] == "case2.2")  # fmt: skip
    scaled = ", ".join(
        f"{_percent(v)} at {'factor ' if i == 0 else ''}{k:g}" for i, (k, v) in enumerate(points)
    )
    return {"oracle_noisy": f"{oracle * 100:.1g} %" if math.isfinite(oracle) else "n/a",
            "scaled_force": scaled or "n/a"}  # fmt: skip


# --- outputs ---------------------------------------------------------------------------------


def _units() -> dict[str, str]:
    return {
        "scenario": "",
        "controller": "",
        "seed": "",
        "operator_noise_std": "N m",
        "backend": "",
        "duration_s": "s",
        "outcome": "stable, degraded, oscillating, growing or diverged (metrics.outcome)",
        **UNITS,
        **UNITS_OUTCOME,
        "lemma2_certified": "bool",
    }


def write_paper(out: Path, cfg: PaperConfig, rows: list[dict[str, Any]]) -> None:
    report.write_csv(out / "paper_cases.csv", rows, COLUMNS)
    report.write_json(out / "paper_cases.json", {"units": _units(), "seeds": cfg.seeds,
                                                  "noise_std_seeds_above_0": NOISE_STD,
                                                  "rows": rows})  # fmt: skip


def summary_md(out: Path, cfg: PaperConfig, found: Sequence[dict[str, Any]]) -> str:
    lines = [
        "# Benchmark summary",
        "",
        f"Paper cases on the {cfg.backend} plant; seed 0: noiseless scripted operator, seeds "
        f"1..{cfg.seeds - 1}: operator torque noise std {NOISE_STD} N m."
        if cfg.seeds > 1
        else f"Paper cases on the {cfg.backend} plant; seed 0 only.",
        "",
        table_from_csv(out / "paper_cases.csv"),
        "## Claims",
        "",
        "| claim | verdict (all seeds) | verdict (seed 0) |",
        "|---|---|---|",
        *[f"| `{c['id']}` | {c['verdict']} | {c['verdict_seed0']} |" for c in found],
        "",
        "Details: `claims.md`; delay sweep: `delay_sweep.csv` / `.png`; Mbar, Bbar scaling: "
        "`scaling.md`.",
    ]
    if cfg.quick:
        lines[2:2] = ["**Quick (smoke) run: short runs on the numpy plant; numbers not "
                      "meaningful.**", ""]  # fmt: skip
    return "\n".join(lines) + "\n"


_METRIC_MEANING = {
    "rms_coordination_error": "RMS of |q_m - q_s| over the driven window (before release)",
    "final_coordination_error": "mean |q_m - q_s| over the last 1 s (>= 5 s after release)",
    "rms_delay_free_deviation": "RMS of |[q_m - q_m^free; q_s - q_s^free]| over the driven "
    "window, against the same scenario, controller, seed at T = 0",
    "static_force_reflection_error": "mean|tau_op - tau_env| / mean|tau_env| in static contact "
    "(|dq| < 0.02 rad/s, |tau_env| > 0.05 N m, >= 0.5 s) inside the contact window",
    "rms_prediction_error": "RMS of |zhat - z| of the master's predictor copy (both sides' "
    "desired states, rad and rad/s in one norm)",
    "stable": "all states finite and |X| < 100 (X = [dq_m; dq_s; q_m - q_s], eq 31)",
    "max_abs_X": "largest |X| over the run",
    "time_on_stop_master": "time a master joint spent within 1 mrad of (or past) a joint stop "
    "of the URDF (metrics.STOP_TOLERANCE)",
    "time_on_stop_slave": "the same for the slave",
    "min_stop_margin": "smallest distance of any joint of either arm to its stop over the run "
    "(negative: past it)",
    "rms_position_error_free": "RMS of |q_m - q_s| over the driven window's samples out of "
    "contact (|tau_env| <= 0.05 N m)",
    "peak_position_error_free": "largest |q_m - q_s| over those samples",
    "rms_position_error_contact": "RMS of |q_m - q_s| over the contact window's samples in contact",
    "peak_position_error_contact": "largest |q_m - q_s| over those samples",
    "rms_force_error_free": "RMS of |tau_op - tau_env| out of contact: the operator's effort",
    "rms_force_error_contact": "RMS of |tau_op - tau_env| over the contact window's samples in "
    "contact",
    "peak_force_error_contact": "largest |tau_op - tau_env| over those samples",
    "energy_operator": "int tau_op . dq_m dt over the run: energy the operator put in",
    "energy_environment": "int tau_env . dq_s dt over the run: energy the wall received",
    "energy_network_final": "energy stored in the couplings and channel at the end, "
    "-sum dt (tau_md . dq_md + tau_sd . dq_sd) (docs/design.md section 16)",
    "energy_network_min": "its minimum over the run, with 0 at t = 0 (< 0: the network "
    "produced energy, not passive)",
    "felt_stiffness": "hand force along the wall normal over the master tip's depth past the "
    "contact plane, static contact, least squares",
    "environment_stiffness": "the same at the slave: the wall it pushes",
    "transparency_static": "felt_stiffness / environment_stiffness (1: transparent)",
    "transparency_lowfreq": "the same over the whole contact after a 1 s centred moving "
    "average (about 0.44 Hz at -3 dB)",
}

_EXTRA_UNITS = {
    "operator_noise_std": ("N m", "std of the scripted operator's torque noise"),
    "duration_s": ("s", "simulated length of the run"),
    "mean_delay_s": ("s", "sweep: mean of T(t) = mean + a sin t (both directions)"),
    "amplitude_s": ("s", "sweep: a = min(0.6 mean, 0.9)"),
    "t_max_s": ("s", "sweep: T* = mean + a"),
    "t_rate": ("1", "sweep: T+ = a (bound of dT/dt)"),
    "degraded": (
        "bool",
        "sweep: unstable, or final coordination error > 1e-2 rad, or RMS "
        "delay-free deviation > 0.1 rad",
    ),
    "lemma2_feasible": ("bool", "sweep: Lemma 2 (corrected) holds for some gamma at (T*, T+)"),
    "lemma2_min_gamma": ("1", "sweep: smallest gamma of Lemma 2 with the +I term (NaN: none)"),
    "lemma2_max_t_max_s": ("s", "sweep: largest T* certified by Lemma 2 at this T+ (+-0.01 s)"),
    "impedance_factor": ("1", "scaling: factor on Mbar, Bbar of eq (40), both sides"),
}


README = Path(__file__).resolve().parent.parent / "README.md"
# the documentation site's page of the statistical rows (the README keeps the benchmark table,
# which that page shows too, included from the README)
STATS_PAGE = README.parent / "docs" / "benchmark.md"
_TABLE_MARKERS = ("<!-- benchmark-table:start -->", "<!-- benchmark-table:end -->")
_STATS_MARKERS = ("<!-- stats-table:start -->", "<!-- stats-table:end -->")


def update_readme_stats(page: Path, out: Path) -> None:
    """Put ``stats.md`` (the statistical rows) between the stats markers of ``page``
    (:data:`STATS_PAGE`, the documentation's Benchmark page)."""
    report.update_readme_section(page, _STATS_MARKERS, (out / "stats.md").read_text(),
                                 "stats-table")  # fmt: skip


def update_readme(readme: Path, out: Path, cfg: PaperConfig) -> None:
    """Put the benchmark table of ``paper_cases.csv`` between the README's markers."""
    report.update_readme_section(readme, _TABLE_MARKERS, readme_table(out, cfg), "benchmark-table")


def readme_table(out: Path, cfg: PaperConfig) -> str:
    """The README's benchmark section: the table of ``paper_cases.csv`` and its caption."""
    table = table_from_csv(out / "paper_cases.csv")
    return (
        f"Generated by `python -m benchmarks.paper` from `benchmarks/results/paper_cases.csv`: "
        f"paper cases on the {cfg.backend} plant; seed 0 is the paper's noiseless scripted "
        f"operator, seeds >= 1 add {NOISE_STD} N m of operator torque noise. Units and "
        f"definitions: `benchmarks/results/README.md`; claims: `benchmarks/results/claims.md`."
        f"\n\n"
        f"{table.strip()}"
    )


if __name__ == "__main__":
    # The program ``python -m benchmarks.paper``: the whole suite (benchmarks.run's command
    # line). Imported here, never at import time: run imports this module.
    from .run import main

    sys.exit(main())
