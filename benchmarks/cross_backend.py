# Stage 5 of the benchmark: the paper cases on both plants, metric by metric, and how far apart.
"""Are the PyBullet plant and the numpy plant the same world? Every paper case and controller
(seed 0, the noiseless operator) runs on both; ``cross_backend.csv`` holds one row per
(case, controller, metric) with both values and their difference, ``cross_backend.md`` the
table. In free motion the two plants integrate the same equations with the same operations
(the joint stops included), so they agree to rounding; in contact the numpy plant solves the
contact rows exactly where PyBullet runs Gauss-Seidel, and PyBullet's speculative contact row
applies a smaller impulse on the tick of an impact: the table says how much that moves each
metric, and the line under it the largest gaps, written from the CSV.

Run on its own: ``python -m benchmarks.cross_backend [--quick] [--workers N] [--out DIR]``.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from teleop_gym.control import CONTROLLERS
from teleop_gym.metrics import SUMMARY_KEYS, UNITS

from . import report
from ._common import Play, metric_row, twin

__all__ = [
    "COLUMNS",
    "CrossConfig",
    "assemble",
    "largest",
    "plan",
    "render",
    "summary",
    "table",
    "write",
]

BACKENDS = ("pybullet", "numpy")
CASES = ("case1.1", "case1.2", "case2.1", "case2.2")
# the metrics compared ("stable" as 0 / 1)
METRICS = tuple(k for k in SUMMARY_KEYS if k != "stable") + ("stable",)

COLUMNS = ("scenario", "controller", "seed", "metric", "unit", "pybullet", "numpy",
           "difference", "relative_difference")  # fmt: skip


@dataclass(frozen=True)
class CrossConfig:
    cases: tuple[str, ...] = CASES
    controllers: tuple[str, ...] = CONTROLLERS
    duration: float | None = None
    seed: int = 0


def _play(cfg: CrossConfig, case: str, controller: str, backend: str) -> Play:
    return Play(case, controller, cfg.seed, None, 1.0, backend, cfg.duration)


def plan(cfg: CrossConfig) -> list[Play]:
    plays = []
    for case in cfg.cases:
        for controller in cfg.controllers:
            for backend in BACKENDS:
                p = _play(cfg, case, controller, backend)
                plays += [p, twin(p)]
    return plays


def assemble(cfg: CrossConfig, results: dict) -> list[dict[str, Any]]:
    rows = []
    for case in cfg.cases:
        for controller in cfg.controllers:
            by_backend = {b: metric_row(_play(cfg, case, controller, b), results) for b in BACKENDS}
            for metric in METRICS:
                a = float(by_backend["pybullet"][metric])
                b = float(by_backend["numpy"][metric])
                diff = b - a
                scale = max(abs(a), abs(b))
                rel = abs(diff) / scale if scale > 0 else (0.0 if diff == 0 else math.nan)
                rows.append({
                    "scenario": case, "controller": controller, "seed": cfg.seed,
                    "metric": metric, "unit": UNITS[metric], "pybullet": a, "numpy": b,
                    "difference": diff, "relative_difference": rel,
                })  # fmt: skip
    return rows


_TABLE_METRICS = (
    "rms_coordination_error",
    "final_coordination_error",
    "rms_delay_free_deviation",
    "static_force_reflection_error",
    "time_on_stop_slave",
)


def table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: per case and controller, the key metrics on both plants and their gap."""
    head = ["scenario", "controller"] + [f"{m} ({UNITS[m]}): pybullet / numpy / rel. diff"
                                         for m in _TABLE_METRICS]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * len(_TABLE_METRICS)]
    index = {(r["scenario"], r["controller"], r["metric"]): r for r in rows}
    order = {case: i for i, case in enumerate(CASES)}
    cells_done = {(r["scenario"], r["controller"]) for r in rows}
    for case, controller in sorted(cells_done, key=lambda k: (order.get(k[0], 99), k[1])):
        cells = [case, controller]
        for m in _TABLE_METRICS:
            r = index[(case, controller, m)]
            if math.isnan(r["pybullet"]) and math.isnan(r["numpy"]):
                cells.append("–")
                continue
            rel = r["relative_difference"]
            cells.append(
                f"{r['pybullet']:.4g} / {r['numpy']:.4g} / "
                + ("nan" if math.isnan(rel) else f"{rel:.1e}")
            )
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Seed {rows[0]['seed'] if rows else 0}; " + summary(rows)]
    return "\n".join(lines) + "\n"


# Values this small on both plants are rounding (the delay-free oracle's prediction error is
# about 1e-14 rad): their relative difference says nothing and is left out of the largest gaps.
FLOOR = 1e-9


def _kind(scenario: str) -> str:
    return "contact" if scenario.endswith(".2") else "free motion"


def largest(rows: Sequence[dict[str, Any]], metrics: Sequence[str] | None = None,
            ) -> dict[str, dict[str, Any]]:  # fmt: skip
    """The row of the largest relative difference in free motion and in contact (keys "free
    motion", "contact"), over ``metrics`` (default: every metric of the rows), leaving out
    NaN and values below :data:`FLOOR` on both plants."""
    worst: dict[str, dict[str, Any]] = {}
    for r in rows:
        rel = r["relative_difference"]
        if metrics is not None and r["metric"] not in metrics:
            continue
        if math.isnan(rel) or max(abs(r["pybullet"]), abs(r["numpy"])) < FLOOR:
            continue
        kind = _kind(r["scenario"])
        if kind not in worst or rel > worst[kind]["relative_difference"]:
            worst[kind] = r
    return worst


def summary(rows: Sequence[dict[str, Any]]) -> str:
    """How far apart the two plants are: the largest relative difference per kind of case on
    the table's metrics and on every metric of the CSV, with where it is."""

    def where(r: dict[str, Any]) -> str:
        return f"{r['relative_difference']:.1e} ({r['scenario']} {r['controller']} {r['metric']})"

    parts = []
    for label, metrics in (("the table's metrics", _TABLE_METRICS), ("every metric", None)):
        worst = largest(rows, metrics)
        found = [f"{kind} {where(worst[kind])}" for kind in ("free motion", "contact")
                 if kind in worst]  # fmt: skip
        if found:
            parts.append(f"on {label}: " + ", ".join(found))
    return (
        "relative difference |numpy - pybullet| / max(|.|); largest "
        + "; ".join(parts)
        + f" (values below {FLOOR:g} on both plants, rounding, left out)."
    )


def write(out: Path, rows: list[dict[str, Any]]) -> None:
    report.write_csv(out / "cross_backend.csv", rows, COLUMNS)
    (out / "cross_backend.md").write_text(_page(rows))


def _page(rows: Sequence[dict[str, Any]]) -> str:
    return (
        "# One world on both backends: paper cases on the PyBullet and the numpy plant\n\n"
        + (__doc__ or "").split("\n\n")[0].replace("\n", " ")
        + "\n\n"
        + table(rows)
    )


def render(out: Path) -> None:
    """Rewrite ``cross_backend.md`` from the shipped ``cross_backend.csv`` (no simulation)."""
    rows = report.read_csv(out / "cross_backend.csv")
    (out / "cross_backend.md").write_text(_page(rows))


QUICK = CrossConfig(cases=("case1.1", "case1.2"), controllers=("predictive_pd", "pd"),
                    duration=6.0)  # fmt: skip


if __name__ == "__main__":
    # The program ``python -m benchmarks.cross_backend``: the benchmark's main with this stage only
    # (same options). Imported here, never at import time: paper imports this module.
    from .paper import main

    sys.exit(main(["--only", "cross", *sys.argv[1:]]))
