# The Benchmark page's findings: every figure its prose quotes, written from the results CSVs.
"""What the tables say, as sentences whose every number is read from the shipped results.

:func:`markdown` reads ``paper_cases.csv`` (PyBullet, seeds 0..), ``stats.csv``,
``stats_paired.csv`` and ``stats_runs.csv`` (the statistical rows) and ``cross_backend.csv``
from a results folder and returns the findings as a markdown list; ``python -m
benchmarks.paper`` puts it between the ``findings`` markers of the Benchmark page
(``docs/benchmark.md``), and ``python -m benchmarks.paper --render-only`` does so from the
shipped CSVs without simulating. ``tests/test_published.py`` recomputes the page's text from
the CSVs, so an edited figure or a changed CSV fails there.

A figure is printed with the number of runs it rests on wherever fewer runs than the cell's
enter it (``18/32``); a value that does not exist prints as ``n/a``, never as a number.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import cross_backend, report

__all__ = ["MARKERS", "markdown", "update"]

MARKERS = ("<!-- findings:start -->", "<!-- findings:end -->")


def _g(x: float, digits: int = 3) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{digits}g}"


def _sig(x: float, digits: int = 2) -> str:
    """``digits`` significant digits, never in exponent form (``373``, ``6.6``, ``0.041``)."""
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.0f}" if abs(x) >= 10**digits else f"{x:.{digits}g}"


def _pct(x: float) -> str:
    """A ratio as a percentage, ``0.066 -> "6.6 %"``."""
    return "n/a" if not math.isfinite(x) else f"{_sig(100 * x)} %"


def _one(rows: Sequence[dict[str, Any]], **match: Any) -> dict[str, Any]:
    found = [r for r in rows if all(r[k] == v for k, v in match.items())]
    if len(found) != 1:
        raise ValueError(f"expected one row for {match}, found {len(found)}")
    return found[0]


def _seed_values(paper: Sequence[dict[str, Any]], case: str, controller: str, key: str):
    rows = sorted((r for r in paper if (r["scenario"], r["controller"]) == (case, controller)),
                  key=lambda r: r["seed"])  # fmt: skip
    return [r["seed"] for r in rows], [float(r[key]) for r in rows]


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if len(finite) == len(values) and finite else math.nan


def _interval(row: dict[str, Any], metric: str) -> str:
    """A stats.csv cell of a ratio, in percent: ``"6.6 % [6.4, 6.8] (32 operators)"``, with
    ``18/32`` when fewer operators than the cell's entered."""
    mean, lo, hi = (100 * row[f"{metric}{s}"] for s in ("", "_ci_low", "_ci_high"))
    n, of = row[f"{metric}_n"], row["seeds"]
    text = f"{_sig(mean)} % [{_sig(lo)}, {_sig(hi)}]"
    return text + (f" ({n}/{of} operators)" if n < of else f" ({of} operators)")


def _paired(pairs, case: str, b: str, metric: str, scale: float = 1.0) -> str:
    r = _one(pairs, scenario=case, a="predictive_pd", b=b, metric=metric)
    mean, lo, hi = (r[k] * scale for k in ("mean_difference", "ci_low", "ci_high"))
    return f"{mean:+.3g} [{lo:.3g}, {hi:.3g}]", r["n"]


def _overlap(cells, case: str, metric: str) -> bool:
    a = _one(cells, scenario=case, controller="predictive_pd")
    b = _one(cells, scenario=case, controller="pd")
    return (
        a[f"{metric}_ci_low"] <= b[f"{metric}_ci_high"]
        and b[f"{metric}_ci_low"] <= a[f"{metric}_ci_high"]
    )


def _paired_bullet(cells, pairs) -> str:
    seeds = {r["seeds"] for r in cells}
    of = max(seeds)
    m = "rms_coordination_error"
    parts = []
    for case in ("case1.1", "case2.1", "case1.2", "case2.2"):
        text, n = _paired(pairs, case, "pd", m)
        pd = _one(cells, scenario=case, controller="pd")[m]
        pm = _one(pairs, scenario=case, a="predictive_pd", b="pd", metric=m)["mean_difference"]
        note = f"{100 * pm / pd:+.2g} % of PD's {_g(pd)} rad"
        if _overlap(cells, case, m):
            note += ", where the two cells' own intervals overlap"
        parts.append(f"{case} {text} rad ({note}{'' if n == of else f'; {n}/{of} operators'})")
    force = []
    for case in ("case1.2", "case2.2"):
        text, n = _paired(pairs, case, "pd", "static_force_reflection_error", 100.0)
        force.append(f"{case} {text} points" + ("" if n == of else f" ({n}/{of} operators)"))
    return (
        f"**Paired by operator** (`stats_paired.csv`, {of} operators per cell, predictive PD "
        f"minus PD, mean and 95 % interval): RMS coordination error "
        + "; ".join(parts)
        + ". Static force error (percentage points): "
        + "; ".join(force)
        + "."
    )


def _pybullet_bullet(paper) -> str:
    seeds = sorted({r["seed"] for r in paper})
    m = "rms_coordination_error"
    parts = []
    for case in ("case1.1", "case2.1"):
        pred = _mean(_seed_values(paper, case, "predictive_pd", m)[1])
        pd = _mean(_seed_values(paper, case, "pd", m)[1])
        parts.append(f"{_g(pred)} vs {_g(pd)} rad ({100 * (pred - pd) / pd:+.2g} %) in {case}")
    d = "rms_delay_free_deviation"
    dev = [_mean(_seed_values(paper, "case2.1", c, d)[1]) for c in ("predictive_pd", "pd")]
    return (
        f"**On PyBullet** (`paper_cases.csv`, mean of seeds {', '.join(map(str, seeds))}): "
        f"RMS coordination error of predictive PD vs PD "
        + "; ".join(parts)
        + f"; against the delay-free run (RMS delay-free deviation) in case2.1: "
        f"{_g(dev[0])} vs {_g(dev[1])} rad."
    )


def _force_bullet(paper, cells, runs) -> str:
    f = "static_force_reflection_error"
    p = "rms_prediction_error"
    seeds, pred = _seed_values(paper, "case2.2", "predictive_pd", f)
    _, pd = _seed_values(paper, "case2.2", "pd", f)
    p12 = _mean(_seed_values(paper, "case1.2", "predictive_pd", p)[1])
    p22 = _mean(_seed_values(paper, "case2.2", "predictive_pd", p)[1])
    cell = _one(cells, scenario="case2.2", controller="predictive_pd")
    mine = [r for r in runs if (r["scenario"], r["controller"]) == ("case2.2", "predictive_pd")]
    kept = [r for r in mine if math.isfinite(r[f])]
    dropped = [r for r in mine if not math.isfinite(r[f])]
    e = "rms_force_error_contact"
    text = (
        f"**Case 2.2, force reflection**: predictive PD's static force error "
        f"{' and '.join(_pct(v) for v in pred)} (seeds {', '.join(map(str, seeds))}), "
        f"{_interval(cell, f)} in the statistical rows"
    )
    if dropped:
        ek = _mean([r[e] for r in kept])
        ed = _mean([r[e] for r in dropped])
        text += (
            f"; the {len(dropped)} operators without a static window are left out of that cell "
            f"and had the {'larger' if ed > ek else 'smaller'} contact force error "
            f"(`{e}` {_g(ed)} vs {_g(ek)} N m), so the cell "
            f"{'understates' if ed > ek else 'overstates'} the failure"
        )
    pd_cell = _one(cells, scenario="case2.2", controller="pd")
    return text + (
        f"; its prediction error is {_g(p22 / p12, 2)}x that of case 1.2 ({_g(p22)} vs "
        f"{_g(p12)}, seeds' mean). PD without prediction: "
        f"{' and '.join(_pct(v) for v in pd)} (seeds {', '.join(map(str, seeds))}), "
        f"{_interval(pd_cell, f)}."
    )


def _stops_bullet(paper, runs) -> str:
    on = [r for r in paper if r["time_on_stop_master"] > 0 or r["time_on_stop_slave"] > 0]
    margins = {}
    for kind, cases in (
        ("free motion", ("case1.1", "case2.1")),
        ("contact", ("case1.2", "case2.2")),
    ):
        rows = [r for r in paper if r["scenario"] in cases]
        if not rows:
            continue
        r = min(rows, key=lambda r: r["min_stop_margin"])
        where = f"{r['scenario']} {r['controller']} seed {r['seed']}"
        margins[kind] = f"{_g(r['min_stop_margin'], 2)} rad in {kind} ({where})"
    text = (
        f"**Joint stops**: {len(on)} of the {len(paper)} PyBullet runs spent time on a stop; "
        f"the smallest margin to one: " + ", ".join(margins.values())
    )
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in runs:
        cells.setdefault((r["scenario"], r["controller"]), []).append(r)
    hit = []
    for (case, controller), mine in cells.items():
        t = [max(r["time_on_stop_master"], r["time_on_stop_slave"]) for r in mine]
        k = sum(v > 0 for v in t)
        if k:
            hit.append(f"{case} {controller} {k}/{len(mine)} (up to {_g(max(t), 2)} s)")
    if hit:
        text += (
            ". In the statistical rows (`stats_runs.csv`) operators reach a stop in "
            + "; ".join(hit)
            + ", and their numbers include the stop's effect"
        )
    else:
        text += "; no run of the statistical rows reaches one"
    return text + "."


def _cross_bullet(cross) -> str:
    return (
        "**One world on both backends** (`cross_backend.csv`, seed 0, every case and controller "
        "on the PyBullet and the numpy plant): " + cross_backend.summary(cross)
    )


def markdown(out: Path) -> str:
    """The findings, one bullet each, from the CSVs in ``out``."""
    paper = report.read_csv(out / "paper_cases.csv")
    cells = report.read_csv(out / "stats.csv")
    pairs = report.read_csv(out / "stats_paired.csv")
    runs = report.read_csv(out / "stats_runs.csv")
    cross = report.read_csv(out / "cross_backend.csv")
    bullets = [
        _paired_bullet(cells, pairs),
        _pybullet_bullet(paper),
        _force_bullet(paper, cells, runs),
        _stops_bullet(paper, runs),
        _cross_bullet(cross),
    ]
    head = (
        "Generated by `python -m benchmarks.paper` (or `--render-only`, from the shipped CSVs) "
        "from `benchmarks/results/`; every figure below is read from the file named."
    )
    return head + "\n\n" + "\n".join(f"- {b}" for b in bullets) + "\n"


def update(page: Path, out: Path) -> None:
    """Put :func:`markdown` of ``out`` between the :data:`MARKERS` of ``page``."""
    report.update_readme_section(page, MARKERS, markdown(out), "findings")
