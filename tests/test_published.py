"""Every figure the README and the Benchmark page publish, recomputed from the shipped CSVs.

The generated sections (between markers) must equal what their generator writes now from
``benchmarks/results/``, so an edited figure in a doc or a changed CSV fails here; the few
figures quoted in prose are checked against the file that measured them. Every assert fails on
NaN (a figure that does not exist is never a pass).
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import pytest

from benchmarks import cross_backend, findings, paper, report, run, stats

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
README = ROOT / "README.md"
BENCHMARK = ROOT / "docs" / "benchmark.md"


def _section(path: Path, markers: tuple[str, str]) -> str:
    text = path.read_text()
    start, end = markers
    assert start in text and end in text, f"{path.name}: markers {markers} missing"
    return text.split(start, 1)[1].split(end, 1)[0].strip()


def _finite(*values: float) -> None:
    for v in values:
        assert isinstance(v, (int, float)) and math.isfinite(v), v


def _cell(rows, **match):
    found = [r for r in rows if all(r[k] == v for k, v in match.items())]
    assert len(found) == 1, (match, len(found))
    return found[0]


# --- generated sections equal their generators -------------------------------------------------


def test_readme_benchmark_table_is_the_generators():
    body = paper.readme_table(RESULTS, run.config(False, None))
    assert _section(README, paper._TABLE_MARKERS) == body.strip()


def test_stats_table_is_the_generators_from_the_runs():
    rows = report.read_csv(RESULTS / "stats_runs.csv")
    cfg = stats.StatsConfig(seeds=len({r["seed"] for r in rows}))
    text = stats.markdown(stats.cells(rows), cfg, stats.paired(rows))
    assert _section(BENCHMARK, paper._STATS_MARKERS) == text.strip()
    assert (RESULTS / "stats.md").read_text() == text


def test_stats_csv_is_the_cells_of_the_runs():
    """stats.csv and stats_paired.csv are what stats.py computes from stats_runs.csv."""
    rows = report.read_csv(RESULTS / "stats_runs.csv")
    shipped = report.read_csv(RESULTS / "stats.csv")
    recomputed = stats.cells(rows)
    assert len(shipped) == len(recomputed) == 16
    for a, b in zip(shipped, recomputed, strict=True):
        for key, value in a.items():
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(b[key]), (a["scenario"], a["controller"], key)
            elif isinstance(value, (str, bool)):  # (pytest >= 9 refuses approx of a str)
                assert b[key] == value, (a["scenario"], key)
            else:
                assert b[key] == pytest.approx(value, rel=1e-12, abs=0), (a["scenario"], key)
    pairs = report.read_csv(RESULTS / "stats_paired.csv")
    for a, b in zip(pairs, stats.paired(rows), strict=True):
        assert (a["scenario"], a["a"], a["b"], a["metric"], a["n"]) == (
            b["scenario"], b["a"], b["b"], b["metric"], b["n"]
        )  # fmt: skip
        _finite(a["mean_difference"], a["ci_low"], a["ci_high"])
        assert b["mean_difference"] == pytest.approx(a["mean_difference"], rel=1e-12)


def test_findings_are_the_generators():
    text = findings.markdown(RESULTS)
    assert _section(BENCHMARK, findings.MARKERS) == text.strip()
    # every figure exists: a NaN prints as n/a (or nan) and fails here
    assert "n/a" not in text and "nan" not in text.lower().replace("nanos", "")


def test_cross_backend_page_is_the_generators():
    rows = report.read_csv(RESULTS / "cross_backend.csv")
    assert (RESULTS / "cross_backend.md").read_text() == cross_backend._page(rows)


def test_render_only_rewrites_the_markdown_and_leaves_the_csvs(tmp_path: Path):
    for name in (*run._FINDINGS_CSVS, "stats.md", "cross_backend.md"):
        shutil.copy(RESULTS / name, tmp_path / name)
    (tmp_path / "stats.md").write_text("stale\n")
    (tmp_path / "cross_backend.md").write_text("stale\n")
    before = {n: (tmp_path / n).read_bytes() for n in run._FINDINGS_CSVS}
    assert run.main(["--render-only", "--no-learned", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "stats.md").read_text() == (RESULTS / "stats.md").read_text()
    assert (tmp_path / "cross_backend.md").read_text() == (RESULTS / "cross_backend.md").read_text()
    assert {n: (tmp_path / n).read_bytes() for n in run._FINDINGS_CSVS} == before
    (tmp_path / "stats.csv").unlink()
    assert run.main(["--render-only", "--no-learned", "--out", str(tmp_path)]) == 1


# --- the specific figures of issue 31 ---------------------------------------------------------


def test_case22_predictive_force_cell_prints_its_count():
    """18 of 32 operators have a static window in case 2.2 under predictive PD: the cell, the
    paired rows and the finding say so, and the 14 left out are the worse ones."""
    cells = report.read_csv(RESULTS / "stats.csv")
    c = _cell(cells, scenario="case2.2", controller="predictive_pd")
    m = "static_force_reflection_error"
    _finite(c[m], c[f"{m}_ci_low"], c[f"{m}_ci_high"])
    assert c["seeds"] == 32 and c[f"{m}_n"] == 18
    row = next(
        line
        for line in _section(BENCHMARK, paper._STATS_MARKERS).splitlines()
        if line.startswith("| case2.2 | predictive_pd |")
    )
    assert f"{c[m]:.3g} [{c[f'{m}_ci_low']:.3g}, {c[f'{m}_ci_high']:.3g}] (18/32)" in row
    runs = [
        r
        for r in report.read_csv(RESULTS / "stats_runs.csv")
        if (r["scenario"], r["controller"]) == ("case2.2", "predictive_pd")
    ]
    kept = [r["rms_force_error_contact"] for r in runs if math.isfinite(r[m])]
    dropped = [r["rms_force_error_contact"] for r in runs if not math.isfinite(r[m])]
    _finite(*kept, *dropped)
    assert len(kept) == 18 and len(dropped) == 14
    ek, ed = sum(kept) / len(kept), sum(dropped) / len(dropped)
    assert ed > ek
    assert f"`rms_force_error_contact` {ed:.3g} vs {ek:.3g} N m" in _section(
        BENCHMARK, findings.MARKERS
    )


def test_pd_force_reflection_in_case22_is_quoted_from_the_csvs():
    """PD without prediction in case 2.2: 6.6 % [6.4, 6.8] over 32 operators, 7.2 % for seed 1
    (the page said "within 4 %")."""
    cells = report.read_csv(RESULTS / "stats.csv")
    c = _cell(cells, scenario="case2.2", controller="pd")
    m = "static_force_reflection_error"
    _finite(c[m], c[f"{m}_ci_low"], c[f"{m}_ci_high"])
    assert c[f"{m}_n"] == c["seeds"] == 32
    seed1 = _cell(report.read_csv(RESULTS / "paper_cases.csv"), scenario="case2.2",
                  controller="pd", seed=1)[m]  # fmt: skip
    _finite(seed1)
    text = BENCHMARK.read_text()
    assert (
        f"{100 * c[m]:.2g} % [{100 * c[f'{m}_ci_low']:.2g}, {100 * c[f'{m}_ci_high']:.2g}]" in text
    )
    assert f"and {100 * seed1:.2g} % (seeds 0, 1)" in text
    assert "within 4 %" not in text


def test_cross_backend_agreement_is_one_figure_from_the_csv():
    """The free-motion and contact gaps are read from cross_backend.csv, the same on both pages;
    over every metric the contact gap is larger than on the table's five."""
    rows = report.read_csv(RESULTS / "cross_backend.csv")
    table = cross_backend.largest(rows, cross_backend._TABLE_METRICS)
    every = cross_backend.largest(rows)
    for kind in ("free motion", "contact"):
        _finite(table[kind]["relative_difference"], every[kind]["relative_difference"])
        assert every[kind]["relative_difference"] >= table[kind]["relative_difference"]
    assert every["contact"]["relative_difference"] > 0.05  # environment stiffness, transparency
    line = cross_backend.summary(rows)
    assert line in (RESULTS / "cross_backend.md").read_text()
    assert line in _section(BENCHMARK, findings.MARKERS)
    for stale in ("3.1e-3 relative in contact", "1.1e-9", "4e-13"):
        for path in (BENCHMARK, RESULTS / "cross_backend.md", ROOT / "benchmarks" / "stats.py"):
            assert stale not in path.read_text(), (stale, path.name)


def test_prose_outside_the_generated_sections_quotes_no_measured_figure():
    """The Benchmark page's hand-written prose names no percentage, radian or relative
    difference: those live between markers."""
    text = BENCHMARK.read_text().split("## Figures", 1)[0]
    for markers in (paper._STATS_MARKERS, findings.MARKERS):
        head, rest = text.split(markers[0], 1)
        text = head + rest.split(markers[1], 1)[1]
    text = text.replace("95 % interval", "the interval")  # the interval's level, not a figure
    found = re.findall(r"\d\s*%|\d[eE]-?\d|\d\s*rad\b|\d\s*N m\b", text)
    assert not found, found


# --- figures the README quotes in prose --------------------------------------------------------


def test_readme_counts_and_timing_are_the_results():
    text = README.read_text()
    cells = report.read_csv(RESULTS / "stats.csv")
    assert {c["seeds"] for c in cells} == {32}
    assert text.count("32 operators per cell") == 2
    timing = json.loads((RESULTS / "timing.json").read_text())
    _finite(timing["wall_s"])
    assert timing["stages"] == list(run.STAGES) and not timing["quick"]
    assert f"{timing['wall_s']:.0f} s here" in text


def test_readme_example_output_is_the_seed0_row():
    """The 30-second example (case 1.1, predictive PD, the noiseless operator) prints a final
    error below 1e-5 rad and an RMS error of about 0.1 rad after 35 simulated seconds: the
    seed-0 row of paper_cases.csv."""
    row = _cell(report.read_csv(RESULTS / "paper_cases.csv"), scenario="case1.1",
                controller="predictive_pd", seed=0)  # fmt: skip
    _finite(row["final_coordination_error"], row["rms_coordination_error"], row["duration_s"])
    assert row["final_coordination_error"] < 1e-5
    assert round(row["rms_coordination_error"], 1) == 0.1
    assert row["duration_s"] == 35.0
    text = README.read_text()
    assert "below 1e-5 rad after release and an RMS error of about 0.1 rad" in text
    assert "after 35 simulated seconds" in text


# --- the cell formatter -----------------------------------------------------------------------


def test_stats_cell_prints_the_count_and_never_a_nan():
    assert stats.cell(2.7, 2.19, 3.2, 18, 32) == "2.7 [2.19, 3.2] (18/32)"
    assert stats.cell(2.7, 2.19, 3.2, 32, 32) == "2.7 [2.19, 3.2]"
    assert stats.cell(1.5, math.nan, math.nan, 1, 32) == "1.5 (1/32)"
    assert stats.cell(math.nan, math.nan, math.nan, 0, 32) == "n/a"


def test_claims_page_and_its_notes_are_the_generators():
    """claims.md (verdicts and the notes' figures) is what paper.py computes from the CSVs."""
    paper_rows = report.read_csv(RESULTS / "paper_cases.csv")
    scale = report.read_csv(RESULTS / "scaling.csv")
    found = paper.claims(paper_rows, scale)
    seeds = len({r["seed"] for r in paper_rows})
    assert (RESULTS / "claims.md").read_text() == paper.claims_md(found, seeds)
    figures = paper.note_figures(paper_rows, scale)
    assert "n/a" not in figures.values()
    force = {r["impedance_factor"]: r["static_force_reflection_error"] for r in scale
             if r["scenario"] == "case2.2"}  # fmt: skip
    _finite(*force.values())
    assert figures["scaled_force"] == (
        f"{100 * force[1.0]:.0f} % at factor 1, {100 * force[2.0]:.2g} % at 2, "
        f"{100 * force[4.0]:.2g} % at 4"
    )


def test_cluster_page_quotes_ray_overhead_json():
    """The More-than-one-machine page's table and sizes are benchmarks/results/ray_overhead.json's
    (``python -m benchmarks.bench_ray``)."""
    data = json.loads((RESULTS / "ray_overhead.json").read_text())
    text = (ROOT / "docs" / "cluster.md").read_text()
    for name, label in (("quick", "`--quick`"), ("full", "full")):
        g = data["grids"][name]
        _finite(g["pool_s"], g["ray_s"], g["overhead_s"], g["overhead_ratio"])
        assert g["same_bytes"] is True
        row = (
            f"| {label} | {g['runs']} | {g['pool_s']:.1f} s | {g['ray_s']:.1f} s | "
            f"+{g['overhead_s']:.1f} s ({g['overhead_ratio']:.2f}x) |"
        )
        assert row in text, row
        assert f"{100 * (g['overhead_ratio'] - 1):.0f} %" in text
    _finite(data["ray_start_s"])
    assert f"\n{data['ray_start_s']:.1f} s. On one machine" in text
    assert f"({data['shipped_files']} files, {data['shipped_bytes'] / 2**20:.1f} MiB today)" in text
    assert f"{data['task_args_bytes']} bytes of arguments" in text
    assert f"about {data['task_result_bytes'] / 2**20:.1f} MiB comes back" in text
