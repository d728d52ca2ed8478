# Stage 5 of the benchmark: the paper cases on the three plants, metric by metric, and the gaps.
"""Are the PyBullet, numpy and MuJoCo plants the same world? Every paper case and controller
(seed 0, the noiseless operator) runs on each; ``cross_backend.csv`` holds one row per (case,
controller, metric) with the three values and their differences, ``cross_backend.md`` the
table and the verdicts per engine. In free motion the PyBullet and the numpy plant integrate the
same equations with the same operations (the joint stops included), so they agree to rounding;
in contact the numpy plant solves the contact rows exactly where PyBullet runs Gauss-Seidel,
and PyBullet's speculative contact row applies a smaller impulse on the tick of an impact.
MuJoCo (``teleop_gym/plants/mujoco.py``, docs/mujoco.md) integrates free motion as the numpy
plant does (semi-implicit Euler) but its contact is its own: a soft constraint mapped to the
same static stiffness, explicit in the penetration, with an added mass, no speculative row and
soft (creeping) friction. The table says how much that moves each metric, the lines under it
the largest gaps, written from the CSV, and the verdict table which verdicts change with the
engine.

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


def _mujoco_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("mujoco") is not None


# the MuJoCo column needs the mujoco extra; without it the column is NaN
BACKENDS = ("pybullet", "numpy", "mujoco") if _mujoco_installed() else ("pybullet", "numpy")
ENGINES = ("pybullet", "numpy", "mujoco")
CASES = ("case1.1", "case1.2", "case2.1", "case2.2")
# the metrics compared ("stable" as 0 / 1)
METRICS = tuple(k for k in SUMMARY_KEYS if k != "stable") + ("stable",)

# difference, relative_difference: numpy against pybullet; mujoco_*: mujoco against pybullet
# and (mujoco_numpy_relative_difference) against numpy
COLUMNS = ("scenario", "controller", "seed", "metric", "unit", "pybullet", "numpy",
           "difference", "relative_difference", "mujoco", "mujoco_difference",
           "mujoco_relative_difference", "mujoco_numpy_relative_difference")  # fmt: skip


@dataclass(frozen=True)
class CrossConfig:
    cases: tuple[str, ...] = CASES
    controllers: tuple[str, ...] = CONTROLLERS
    duration: float | None = None
    seed: int = 0
    backends: tuple[str, ...] = BACKENDS


def _play(cfg: CrossConfig, case: str, controller: str, backend: str) -> Play:
    return Play(case, controller, cfg.seed, None, 1.0, backend, cfg.duration)


def plan(cfg: CrossConfig) -> list[Play]:
    plays = []
    for case in cfg.cases:
        for controller in cfg.controllers:
            for backend in cfg.backends:
                p = _play(cfg, case, controller, backend)
                plays += [p, twin(p)]
    return plays


def assemble(cfg: CrossConfig, results: dict) -> list[dict[str, Any]]:
    rows = []
    for case in cfg.cases:
        for controller in cfg.controllers:
            by_backend = {b: metric_row(_play(cfg, case, controller, b), results)
                          for b in cfg.backends}  # fmt: skip
            for metric in METRICS:
                a, b, c = (float(by_backend[e][metric]) if e in by_backend else math.nan
                           for e in ENGINES)  # fmt: skip
                rows.append({
                    "scenario": case, "controller": controller, "seed": cfg.seed,
                    "metric": metric, "unit": UNITS[metric], "pybullet": a, "numpy": b,
                    "difference": b - a, "relative_difference": _relative(b, a),
                    "mujoco": c, "mujoco_difference": c - a,
                    "mujoco_relative_difference": _relative(c, a),
                    "mujoco_numpy_relative_difference": _relative(c, b),
                })  # fmt: skip
    return rows


def _relative(x: float, reference: float) -> float:
    """``|x - reference| / max(|x|, |reference|)`` (0 when both are 0, NaN with a NaN)."""
    diff = x - reference
    scale = max(abs(x), abs(reference))
    return abs(diff) / scale if scale > 0 else (0.0 if diff == 0 else math.nan)


_TABLE_METRICS = (
    "rms_coordination_error",
    "final_coordination_error",
    "rms_delay_free_deviation",
    "static_force_reflection_error",
    "time_on_stop_slave",
)


def table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: per case and controller, the key metrics on the three plants and the relative
    gaps of numpy and of MuJoCo to PyBullet."""
    head = ["scenario", "controller"] + [
        f"{m} ({UNITS[m]}): pybullet / numpy / mujoco; rel. diff numpy, mujoco"
        for m in _TABLE_METRICS
    ]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * len(_TABLE_METRICS)]
    index = {(r["scenario"], r["controller"], r["metric"]): r for r in rows}
    order = {case: i for i, case in enumerate(CASES)}
    cells_done = {(r["scenario"], r["controller"]) for r in rows}
    for case, controller in sorted(cells_done, key=lambda k: (order.get(k[0], 99), k[1])):
        cells = [case, controller]
        for m in _TABLE_METRICS:
            r = index[(case, controller, m)]
            values = [float(r.get(e, math.nan)) for e in ENGINES]
            if all(math.isnan(v) for v in values):
                cells.append("–")
                continue
            rels = [float(r.get(k, math.nan)) for k in
                    ("relative_difference", "mujoco_relative_difference")]  # fmt: skip
            gaps = ", ".join("nan" if math.isnan(x) else f"{x:.1e}" for x in rels)
            cells.append(" / ".join(f"{v:.4g}" for v in values) + "; " + gaps)
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Seed {rows[0]['seed'] if rows else 0}; " + summary(rows)]
    lines += ["", summary_mujoco(rows)]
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


def summary_mujoco(rows: Sequence[dict[str, Any]]) -> str:
    """How far MuJoCo is from PyBullet and from the numpy plant: the largest relative
    difference per kind of case over every metric, with where it is."""
    parts = []
    for column, against in (("mujoco_relative_difference", "pybullet"),
                            ("mujoco_numpy_relative_difference", "numpy")):  # fmt: skip
        worst: dict[str, dict[str, Any]] = {}
        for r in rows:
            rel = float(r.get(column, math.nan))
            if math.isnan(rel) or max(abs(float(r["mujoco"])), abs(float(r[against]))) < FLOOR:
                continue
            kind = _kind(r["scenario"])
            if kind not in worst or rel > float(worst[kind][column]):
                worst[kind] = r
        found = [f"{kind} {float(worst[kind][column]):.1e} ({worst[kind]['scenario']} "
                 f"{worst[kind]['controller']} {worst[kind]['metric']})"
                 for kind in ("free motion", "contact") if kind in worst]  # fmt: skip
        if found:
            parts.append(f"against {against}: " + ", ".join(found))
    if not parts:
        return "MuJoCo: not run (the mujoco extra is not installed)."
    return (
        "MuJoCo, relative difference |mujoco - x| / max(|.|) over every metric; largest "
        + "; ".join(parts)
        + f" (values below {FLOOR:g} on both plants left out)."
    )


_VERDICT_METRICS = ("rms_coordination_error", "static_force_reflection_error")


def _engine_rows(rows: Sequence[dict[str, Any]], engine: str) -> list[dict[str, Any]]:
    """The rows of one engine as paper_cases.csv rows (scenario, controller, seed, metrics)."""
    cells: dict[tuple[str, str], dict[str, Any]] = {}
    for r in rows:
        key = (r["scenario"], r["controller"])
        cell = cells.setdefault(key, {"scenario": key[0], "controller": key[1],
                                      "seed": r["seed"]})  # fmt: skip
        cell[r["metric"]] = float(r.get(engine, math.nan))
    return list(cells.values())


def verdicts(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every verdict the cross stage can make, per engine: the paper's four per-run claims
    (:func:`benchmarks.claim_rules.per_run_claims` on this stage's seed-0 runs; the fifth reads the
    scaling stage and is not recomputed), each run's stability, and per case the best
    controller on each of :data:`_VERDICT_METRICS`. ``changes``: whether the engines differ."""
    from .claim_rules import per_run_claims as _claims

    by_engine = {e: _engine_rows(rows, e) for e in ENGINES}
    ran = [e for e in ENGINES if any(not math.isnan(float(r.get(e, math.nan))) for r in rows)]
    out: list[dict[str, Any]] = []

    def add(what: str, values: dict[str, str]) -> None:
        seen = {values[e] for e in ran}
        out.append({"verdict": what, **values, "changes": len(seen) > 1})

    claims = {e: _claims(by_engine[e], []) for e in ENGINES}
    for i, c in enumerate(claims["pybullet"][:4]):
        add(f"claim {c['id']}", {e: claims[e][i]["verdict"] for e in ENGINES})
    cells = sorted({(r["scenario"], r["controller"]) for r in rows},
                   key=lambda k: (CASES.index(k[0]) if k[0] in CASES else 99, k[1]))  # fmt: skip
    for case, controller in cells:
        values = {}
        for e in ENGINES:
            row = next(
                r for r in by_engine[e] if (r["scenario"], r["controller"]) == (case, controller)
            )
            stable = row.get("stable", math.nan)
            values[e] = "n/a" if math.isnan(stable) else ("stable" if stable else "unstable")
        add(f"{case} {controller}: stable", values)
    for case in CASES:
        for metric in _VERDICT_METRICS:
            values = {}
            for e in ENGINES:
                scored = [(r[metric], r["controller"]) for r in by_engine[e]
                          if r["scenario"] == case and r["controller"] != "delay_free"
                          and not math.isnan(r.get(metric, math.nan))]  # fmt: skip
                values[e] = min(scored)[1] if scored else "n/a"
            if any(values[e] != "n/a" for e in ran):
                add(f"{case}: lowest {metric} (delayed controllers)", values)
    return out


def verdict_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: each verdict on the three engines, the ones that change marked."""
    found = verdicts(rows)
    lines = ["| verdict | pybullet | numpy | mujoco | changes with the engine |",
             "|---|---|---|---|---|"]  # fmt: skip
    for v in found:
        mark = "**yes**" if v["changes"] else "no"
        lines.append(
            f"| {v['verdict']} | {v['pybullet']} | {v['numpy']} | {v['mujoco']} | {mark} |"
        )
    changed = [v["verdict"] for v in found if v["changes"]]
    lines += ["", f"{len(changed)} of {len(found)} verdicts change with the engine"
              + (": " + "; ".join(changed) + "." if changed else ".")]  # fmt: skip
    return "\n".join(lines) + "\n"


def write(out: Path, rows: list[dict[str, Any]]) -> None:
    report.write_csv(out / "cross_backend.csv", rows, COLUMNS)
    (out / "cross_backend.md").write_text(_page(rows))


def _page(rows: Sequence[dict[str, Any]]) -> str:
    return (
        "# One world on three engines: paper cases on the PyBullet, numpy and MuJoCo plants\n\n"
        + (__doc__ or "").split("\n\n")[0].replace("\n", " ")
        + "\n\n"
        + table(rows)
        + "\n## Verdicts per engine\n\n"
        + "Seed 0, the runs of the table (`python -m benchmarks.cross_backend`); the claims are "
        + "those of `claims.md` tested on these runs alone.\n\n"
        + verdict_table(rows)
    )


def render(out: Path) -> None:
    """Rewrite ``cross_backend.md`` from the shipped ``cross_backend.csv`` (no simulation)."""
    rows = report.read_csv(out / "cross_backend.csv")
    (out / "cross_backend.md").write_text(_page(rows))


QUICK = CrossConfig(cases=("case1.1", "case1.2"), controllers=("predictive_pd", "pd"),
                    duration=6.0)  # fmt: skip


if __name__ == "__main__":
    # The program ``python -m benchmarks.cross_backend``: the benchmark's main with this stage only
    # (same options). Imported here, never at import time: run imports this module.
    from .run import main

    sys.exit(main(["--only", "cross", *sys.argv[1:]]))
