# Statistical rows of the paper cases: 32 seeds per cell on the batched engine, 95 % intervals.
"""The paper's four cases x {predictive_pd, pd, wave, delay_free}, each cell with ``seeds``
operators, run on the batched engine (:mod:`teleop_gym.batch`, the analytic plant).

Seed ``s`` of a cell is the scripted operator with band-limited torque noise of std
:data:`~benchmarks._common.NOISE_STD` N m (drawn from ``s``, as every run of the project) and,
in the free-motion cases, a reference amplitude scaled by a factor drawn uniformly from
``amplitude`` with the generator ``default_rng([AMPLITUDE_STREAM, s])`` (the contact cases
push for the designed force: their amplitude is not randomised). Each run is paired with its
delay-free partner (same controller, operator and seed at ``T = 0``, in the same batch) for
the delay-free deviation. Every metric of the per-env path (:func:`teleop_gym.runner.
summarize_series` of the engine's series) is written per run (``stats_runs.csv``) and per
cell as mean with a 95 % confidence interval (Student's t over the seeds, ``stats.csv``,
``stats.md``). PyBullet stays the physics of record: the rows of ``paper_cases.csv`` are
PyBullet's; these rows measure the spread over operators on the analytic twin (how far the
two plants differ, metric by metric: ``cross_backend.md``).

    python -m benchmarks.stats [--quick] [--stats-seeds 32]
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym.batch import BatchEngine, batch_series
from teleop_gym.config import TeleopConfig, delay_free_twin
from teleop_gym.control import CONTROLLERS
from teleop_gym.metrics import OUTCOME_KEYS, OUTCOMES, SUMMARY_KEYS, UNITS, outcome
from teleop_gym.runner import summarize_series

from . import report
from ._common import NOISE_STD

__all__ = ["QUICK", "StatsConfig", "cell", "interval", "paired", "render", "run", "write"]

CASES = ("case1.1", "case1.2", "case2.1", "case2.2")
AMPLITUDE_STREAM = 7021  # the amplitude factors' stream, apart from every other draw
METRICS = ("rms_coordination_error", "final_coordination_error", "rms_delay_free_deviation",
           "static_force_reflection_error", "rms_prediction_error")  # fmt: skip
# stats.csv carries every measure (the Benchmark page's table shows METRICS): the literature's too
CSV_METRICS = METRICS + tuple(
    k for k in SUMMARY_KEYS if k not in METRICS and k != "stable" and not k.startswith("time_on")
)
RUN_COLUMNS = ("scenario", "controller", "seed", "amplitude_scale", "operator_noise_std",
               "backend", "duration_s", "outcome", *SUMMARY_KEYS, *OUTCOME_KEYS)  # fmt: skip


@dataclass(frozen=True)
class StatsConfig:
    seeds: int = 32
    duration: float | None = None  # s; None: the scenario's
    amplitude: tuple[float, float] = (0.8, 1.2)
    batch_seeds: int = 16  # seeds per kernel batch (with their partners: twice the envs)


QUICK = StatsConfig(seeds=4, duration=6.0)


def amplitude_scale(cfg: StatsConfig, case: str, seed: int) -> float:
    if case not in ("case1.1", "case2.1"):
        return 1.0
    return float(np.random.default_rng([AMPLITUDE_STREAM, seed]).uniform(*cfg.amplitude))


def _config(cfg: StatsConfig, case: str, controller: str, seed: int) -> TeleopConfig:
    scale = amplitude_scale(cfg, case, seed)
    kwargs = {"amplitude_scale": scale} if scale != 1.0 else {}
    return TeleopConfig.make(case, controller=controller, backend="numpy",
                             operator_noise=NOISE_STD, operator_kwargs=kwargs,
                             duration=cfg.duration)  # fmt: skip


def run(cfg: StatsConfig, progress: bool = True) -> list[dict[str, Any]]:
    """Every run of every cell: the per-run rows (sorted by cell and seed)."""
    rows: list[dict[str, Any]] = []
    cells = [(case, c) for case in CASES for c in CONTROLLERS]
    start = time.perf_counter()
    for n_cell, (case, controller) in enumerate(cells):
        for first in range(0, cfg.seeds, cfg.batch_seeds):
            seeds = list(range(first, min(cfg.seeds, first + cfg.batch_seeds)))
            configs = [_config(cfg, case, controller, s) for s in seeds]
            partners = [delay_free_twin(c) for c in configs]
            engine = BatchEngine(configs + partners)
            engine.reset(range(2 * len(seeds)), [np.random.default_rng(s) for s in seeds * 2])
            n = configs[0].n_ticks
            series = batch_series(engine, n)
            for i, (s, config) in enumerate(zip(seeds, configs, strict=True)):
                free = series[len(seeds) + i]
                summary = summarize_series(case, series[i], free, config.duration, config=config)
                summary["outcome"] = outcome(summary, config.scenario.contact)
                rows.append({
                    "scenario": case, "controller": controller, "seed": s,
                    "amplitude_scale": amplitude_scale(cfg, case, s),
                    "operator_noise_std": NOISE_STD, "backend": "numpy (batched)",
                    "duration_s": config.duration, **summary,
                })  # fmt: skip
        if progress:
            elapsed = time.perf_counter() - start
            print(f"\rstats: {n_cell + 1}/{len(cells)} cells, {elapsed:.0f} s", end="", flush=True)
    if progress:
        print()
    return rows


def interval(values: Sequence[float]) -> tuple[float, float, float, int]:
    """Mean and 95 % confidence interval (Student's t) of the finite ``values``; NaN if fewer
    than two."""
    from scipy import stats as st

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, math.nan, 0
    mean = float(x.mean())
    if x.size < 2:
        return mean, math.nan, math.nan, int(x.size)
    half = float(st.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return mean, mean - half, mean + half, int(x.size)


def cells(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    keys = sorted({(r["scenario"], r["controller"]) for r in rows},
                  key=lambda k: (CASES.index(k[0]), CONTROLLERS.index(k[1])))  # fmt: skip
    for case, controller in keys:
        mine = [r for r in rows if r["scenario"] == case and r["controller"] == controller]
        row: dict[str, Any] = {"scenario": case, "controller": controller, "seeds": len(mine),
                               "stable": sum(bool(r["stable"]) for r in mine)}  # fmt: skip
        if all("outcome" in r for r in mine):  # (the worst run's, and the runs per outcome)
            found = [r["outcome"] for r in mine]
            row["outcome"] = max(found, key=OUTCOMES.index)
            row["outcomes"] = report.outcome_counts(found)
        for m in CSV_METRICS:
            mean, lo, hi, n = interval([r[m] for r in mine])
            row.update({m: mean, f"{m}_ci_low": lo, f"{m}_ci_high": hi, f"{m}_n": n})
        out.append(row)
    return out


PAIRED = (("predictive_pd", "pd"), ("predictive_pd", "delay_free"))  # (a, b): a - b by seed
PAIRED_METRICS = ("rms_coordination_error", "static_force_reflection_error")


def paired(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """``a - b`` per seed (the same operator) for each case, pair and metric, with its mean
    and 95 % interval: the paired effect, tighter than comparing the cells' intervals."""
    out = []
    for case in CASES:
        for a, b in PAIRED:
            for m in PAIRED_METRICS:
                va = {
                    r["seed"]: r[m] for r in rows if (r["scenario"], r["controller"]) == (case, a)
                }
                vb = {
                    r["seed"]: r[m] for r in rows if (r["scenario"], r["controller"]) == (case, b)
                }
                diff = [va[s] - vb[s] for s in sorted(set(va) & set(vb))]
                mean, lo, hi, n = interval(diff)
                if n == 0:
                    continue
                out.append({"scenario": case, "a": a, "b": b, "metric": m, "mean_difference": mean,
                            "ci_low": lo, "ci_high": hi, "n": n})  # fmt: skip
    return out


def markdown(table: Sequence[dict[str, Any]], cfg: StatsConfig, pairs=()) -> str:
    with_outcome = bool(table) and all("outcomes" in r for r in table)
    head = ["scenario", "controller", "outcome (runs)" if with_outcome else "stable"]
    head += [f"{m} ({UNITS.get(m, '')})" for m in METRICS]
    lines = [
        f"Mean and 95 % confidence interval over {cfg.seeds} operators per cell (torque noise "
        f"{NOISE_STD} N m; free-motion amplitude x U{cfg.amplitude}), batched engine on the "
        "analytic plant. Generated by `python -m benchmarks.paper` (stage `stats`) from "
        "`benchmarks/results/stats.csv`."
        + (
            " 'Outcome (runs)': each run's outcome over its whole protocol (stable, degraded, "
            "oscillating, growing or diverged; docs/design.md section 18)."
            if with_outcome
            else ""
        ),
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    partial = []  # (scenario, controller, metric, k, n): cells resting on fewer operators
    for r in table:
        runs = r["outcomes"] if with_outcome else f"{r['stable']}/{r['seeds']}"
        cols = [r["scenario"], r["controller"], runs]
        for m in METRICS:
            cols.append(cell(r[m], r[f"{m}_ci_low"], r[f"{m}_ci_high"], r[f"{m}_n"], r["seeds"]))
            if 0 < r[f"{m}_n"] < r["seeds"]:
                partial.append((r["scenario"], r["controller"], m, r[f"{m}_n"], r["seeds"]))
        lines.append("| " + " | ".join(cols) + " |")
    if partial:
        lines += [
            "",
            "'(k/n)': the cell's mean and interval are over the k of its n operators where the "
            "metric applies; the others have no value (NaN in `stats_runs.csv`; the static "
            "force error has none where the slave never held still in contact for 0.5 s): "
            + "; ".join(f"{c} {ctl} {m} {k}/{n}" for c, ctl, m, k, n in partial)
            + ".",
        ]
    if pairs:
        lines += [
            "",
            "Paired by seed (the same operator under both controllers): mean difference a - b "
            "and its 95 % interval; an interval that excludes 0 is a difference"
            + (
                "; '(k/n)': over the k of n seeds where both runs have the metric."
                if any(r["n"] < cfg.seeds for r in pairs)
                else "."
            ),
            "",
            "| scenario | a - b | metric | mean difference [95 % interval] |",
            "|---|---|---|---|",
        ]
        for r in pairs:
            effect = cell(r["mean_difference"], r["ci_low"], r["ci_high"], r["n"], cfg.seeds)
            cols = [r["scenario"], f"{r['a']} - {r['b']}", r["metric"], effect]
            lines.append("| " + " | ".join(cols) + " |")
    return "\n".join(lines) + "\n"


def cell(mean: float, low: float, high: float, n: int, of: int) -> str:
    """``"2.7 [2.19, 3.2] (18/32)"``: mean, 95 % interval and, when fewer than the ``of``
    operators entered, how many did; ``"n/a"`` when the metric applies to none."""
    if n == 0 or not math.isfinite(mean):
        return "n/a"
    text = f"{mean:.3g}" if not math.isfinite(low) else f"{mean:.3g} [{low:.3g}, {high:.3g}]"
    return text + (f" ({n}/{of})" if n < of else "")


def write(out: Path, rows: Sequence[dict[str, Any]], cfg: StatsConfig) -> list[dict[str, Any]]:
    report.write_csv(out / "stats_runs.csv", rows, RUN_COLUMNS)
    table = cells(rows)
    columns = ["scenario", "controller", "seeds", "stable", "outcome", "outcomes"]
    for m in CSV_METRICS:
        columns += [m, f"{m}_ci_low", f"{m}_ci_high", f"{m}_n"]
    report.write_csv(out / "stats.csv", table, columns)
    pairs = paired(rows)
    columns = ("scenario", "a", "b", "metric", "mean_difference", "ci_low", "ci_high", "n")
    report.write_csv(out / "stats_paired.csv", pairs, columns)
    (out / "stats.md").write_text(markdown(table, cfg, pairs))
    return table


def render(out: Path, cfg: StatsConfig | None = None) -> str:
    """Rewrite ``stats.md`` from the shipped ``stats_runs.csv`` (no simulation; the CSVs are
    left alone) and return it: the cells and pairs are recomputed from the runs, as
    :func:`write` computes them. ``cfg``: the run's settings (default: the full run's, with
    as many seeds as the file holds)."""
    rows = report.read_csv(out / "stats_runs.csv")
    if cfg is None:
        cfg = StatsConfig(seeds=len({r["seed"] for r in rows}))
    text = markdown(cells(rows), cfg, paired(rows))
    (out / "stats.md").write_text(text)
    return text


if __name__ == "__main__":
    # The program ``python -m benchmarks.stats``: the benchmark's main with this stage only
    # (same options). Imported here, never at import time: run imports this module.
    import sys

    from .run import main

    sys.exit(main(["--only", "stats", *sys.argv[1:]]))
