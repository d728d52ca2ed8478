# The paper's last experiment: Mbar, Bbar scaled by 1, 2, 4 on cases 2.2 (force) and 2.1 (motion).
"""Stage 4 of the benchmark: the impedance scaling of the paper's last paragraph.

"The prediction error is decreased and the force reflection can be achieved if Mbar, Bbar are
increased. However, [this causes] degradation of performance in free motion." We scale both
sides' ``Mbar`` and ``Bbar`` of eq (40) by each factor (:meth:`Gains.scaled_impedance`) and run
predictive PD on case 2.2 (static force reflection error, prediction error) and case 2.1
(coordination error, delay-free deviation), seed 0 (the noiseless operator), on the paper
cases' backend, so that factor 1 is the paper-case run itself.

Run on its own: ``python -m benchmarks.scaling [--quick] [--workers N] [--out DIR]``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym.metrics import SUMMARY_KEYS, UNITS

from . import report
from ._common import FIG_DPI, Play, metric_row, play_duration, pyplot, twin

__all__ = ["COLUMNS", "ScalingConfig", "assemble", "plan", "plot", "table"]

SCENARIOS = ("case2.1", "case2.2")
CONTROLLER = "predictive_pd"

COLUMNS = ("impedance_factor", "scenario", "controller", "seed", "backend", "duration_s",
           *SUMMARY_KEYS, "lemma2_certified")  # fmt: skip


@dataclass(frozen=True)
class ScalingConfig:
    factors: tuple[float, ...] = (1.0, 2.0, 4.0)
    backend: str = "pybullet"
    duration: float | None = None
    seed: int = 0


def _play(cfg: ScalingConfig, scenario: str, factor: float) -> Play:
    return Play(scenario, CONTROLLER, cfg.seed, None, float(factor), cfg.backend, cfg.duration)


def plan(cfg: ScalingConfig) -> list[Play]:
    plays = []
    for factor in cfg.factors:
        for scenario in SCENARIOS:
            p = _play(cfg, scenario, factor)
            plays += [p, twin(p)]
    return plays


def assemble(cfg: ScalingConfig, results: dict) -> list[dict[str, Any]]:
    rows = []
    for scenario in SCENARIOS:
        for factor in cfg.factors:
            p = _play(cfg, scenario, factor)
            rows.append({
                "impedance_factor": float(factor),
                "scenario": scenario,
                "controller": CONTROLLER,
                "seed": cfg.seed,
                "backend": cfg.backend,
                "duration_s": play_duration(p),
                **metric_row(p, results),
            })  # fmt: skip
    return rows


_TABLE = (
    ("case2.2", "static_force_reflection_error"),
    ("case2.2", "rms_prediction_error"),
    ("case2.1", "rms_coordination_error"),
    ("case2.1", "rms_delay_free_deviation"),
    ("case2.1", "rms_prediction_error"),
)


def _value(rows, scenario: str, factor: float, key: str) -> float:
    for r in rows:
        if r["scenario"] == scenario and r["impedance_factor"] == factor:
            return float(r[key])
    return float("nan")


def table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: one row per impedance factor, the metrics the paper's paragraph is about."""
    factors = sorted({r["impedance_factor"] for r in rows})
    head = ["Mbar, Bbar factor"] + [f"{s}: {k} ({UNITS[k]})" for s, k in _TABLE]
    lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for f in factors:
        cells = [f"{f:g}"] + [f"{_value(rows, s, f, k):.3g}" for s, k in _TABLE]
        lines.append("| " + " | ".join(cells) + " |")
    seeds = sorted({r["seed"] for r in rows})
    backend = rows[0]["backend"] if rows else ""
    lines.append("")
    lines.append(
        f"Predictive PD, seed {', '.join(map(str, seeds))} (one run per cell: an indication, "
        f"not a statistic), {backend} backend; factor 1 is eq (40)."
    )
    return "\n".join(lines) + "\n"


def plot(path: str | Path, rows: Sequence[dict[str, Any]]) -> None:
    plt = pyplot()
    factors = np.array(sorted({r["impedance_factor"] for r in rows}))
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), constrained_layout=True)
    ax = axes[0]
    for key, style in (("static_force_reflection_error", "o-"), ("rms_prediction_error", "s--")):
        ax.plot(factors, [_value(rows, "case2.2", f, key) for f in factors], style, label=key)
    ax.set_title("case 2.2 (contact)", fontsize=10)
    ax.set_ylabel("force err (1) / pred. err (rad, rad/s)")
    ax = axes[1]
    for key, style in (("rms_coordination_error", "o-"), ("rms_delay_free_deviation", "s--")):
        ax.plot(factors, [_value(rows, "case2.1", f, key) for f in factors], style, label=key)
    ax.set_title("case 2.1 (free motion)", fontsize=10)
    ax.set_ylabel("rad")
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xticks(factors, [f"{f:g}" for f in factors])
        ax.set_xlabel("factor on Mbar, Bbar")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_ylim(bottom=0)
    fig.suptitle("Scaling Mbar, Bbar (predictive PD, seed 0)")
    fig.savefig(path, dpi=FIG_DPI)
    plt.close(fig)


def write(out: Path, rows: list[dict[str, Any]]) -> None:
    report.write_csv(out / "scaling.csv", rows, COLUMNS)
    (out / "scaling.md").write_text("# Mbar, Bbar scaling (paper, section 5, last paragraph)\n\n"
                                    + table(rows))  # fmt: skip
    plot(out / "scaling.png", rows)


QUICK = ScalingConfig(factors=(1.0, 4.0), backend="numpy", duration=6.0)


if __name__ == "__main__":
    # The program ``python -m benchmarks.scaling``: the benchmark's main with this stage only
    # (same options). Imported here, never at import time: run imports this module.
    from .run import main

    sys.exit(main(["--only", "scaling", *sys.argv[1:]]))
