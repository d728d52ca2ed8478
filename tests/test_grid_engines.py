# The grid's verdicts on numpy and MuJoCo (benchmarks.grid_engines), from the shipped CSVs.
"""Checks of ``python -m benchmarks.grid_engines`` that read its shipped results:

* the runs are exactly the subset that the documented rule picks from the shipped
  ``grid_runs.csv`` (the grid's own cells, keys and order), the rule itself holds (the
  straddle points, the rows, the round trips);
* the numpy runs equal ``grid_runs.csv`` and their cells ``grid.csv``, bit for bit;
* every table (``grid_engines.csv``, ``grid_engines_cells.csv``, ``grid_engines.md``) and the
  section of docs/mujoco.md are what the runs CSV gives, byte for byte;
* on numpy the passivity findings of the subset are the grid's own;
* the contact records are the runs behind the verdicts that change between surviving and
  failing, with the outcomes of the runs CSV;
* one MuJoCo run (where a verdict changes, if one does) reproduces its shipped row (needs the
  mujoco extra; a few seconds).
"""

from __future__ import annotations

import math

import pytest

from benchmarks import grid, report
from benchmarks import grid_engines as ge

RESULTS = ge.RESULTS
KEY = (*grid.CELL_KEYS, "seed")


@pytest.fixture(scope="module")
def rows() -> list[dict]:
    return ge.load_runs()


@pytest.fixture(scope="module")
def grid_rows() -> list[dict]:
    return grid.load_runs()


def test_the_runs_are_the_subset_the_rule_picks(rows, grid_rows) -> None:
    assert [(r["engine"], *(r[k] for k in KEY)) for r in rows] == ge.plan(grid_rows, rows)
    keyed = ge.subset(grid_rows)
    # the rule: every row in setting paper, the named rows elsewhere, the straddle points
    bounds = {(b["task"], b["setting"], b["controller"]): b for b in grid.boundaries(grid_rows)}
    chosen = ge.boundary_rows(grid_rows)
    assert chosen[("free", "paper")] == chosen[("contact", "paper")] == grid.GRID_CONTROLLERS
    named = {(p["task"], p["setting"]) for p in grid.findings(grid_rows)["passive_survives"]}
    assert set(chosen) == named | {("free", "paper"), ("contact", "paper")}
    points = {}
    for key, _ in keyed:
        part, c, task, setting, profile, rt, loss, _ = key
        if part == "boundary":
            points.setdefault((task, setting, c), set()).add(0.5 * rt)
        elif part == "grid":
            assert profile == "constant"
            assert rt in (ge.CONTACT_ROUND_TRIPS if task == "contact" else ge.FREE_ROUND_TRIPS)
    assert set(points) == {(t, s, c) for (t, s), cs in chosen.items() for c in cs}
    for (task, setting, c), ts in points.items():
        b = bounds[(task, setting, c)]
        assert ts == set(ge.straddle(b))
        assert all(t == b["survives_s"] or t > b["survives_s"] for t in ts)
    cells = {(k[2], k[5], k[6]) for k, _ in keyed if k[0] == "grid"}
    assert len(cells) == len(grid.LOSSES) * (len(ge.CONTACT_ROUND_TRIPS) + len(ge.FREE_ROUND_TRIPS))


def test_the_numpy_runs_are_the_grid_bit_for_bit(rows) -> None:
    check = ge.numpy_check(rows)
    assert check["equal"], {k: v for k, v in check.items() if k != "equal"}
    assert check["grid_runs.csv"]["rows"] == sum(r["engine"] == "numpy" for r in rows)


def test_the_tables_and_the_docs_section_are_the_runs(rows, tmp_path) -> None:
    records = ge.load_records()
    made = ge.write_tables(tmp_path, rows, ge._timing(RESULTS / "grid_engines.json"), records)
    for name in ("grid_engines.csv", "grid_engines_cells.csv", "grid_engines.md"):
        assert (tmp_path / name).read_bytes() == (RESULTS / name).read_bytes(), name
    text = ge.PAGE.read_text()
    start, end = ge.MARKERS
    assert text.count(start) == text.count(end) == 1
    assert text.split(start, 1)[1].split(end, 1)[0].strip() == made["section"].strip()
    shipped = report.read_csv(RESULTS / "grid_engines.csv")
    assert len(shipped) == len(made["verdicts"])
    for v in made["verdicts"]:
        assert v["changes"] == (v["numpy"] != v["mujoco"])
        assert not v["crosses_failure"] or v["changes"]


def test_the_contact_records_are_the_runs_behind_the_flips(rows) -> None:
    """One record per engine and third of the push for each run :func:`explained` picks, the
    outcome the runs CSV gives for that run."""
    picked = ge.explained(rows)
    records = ge.load_records()
    assert len(records) == 3 * len(ge.ENGINES) * len(picked)
    index = {(r["engine"], *(r[k] for k in KEY)): r for r in rows}
    for r in records:
        key = next(
            k
            for k in picked
            if (k[1], k[2], k[3], k[5], k[7])
            == (r["controller"], r["task"], r["setting"], float(r["round_trip_s"]), r["seed"])
        )
        assert r["outcome"] == index[(r["engine"], *key)]["outcome"]


def test_on_numpy_the_passivity_findings_are_the_grid_s(rows, grid_rows) -> None:
    holds = {(v["task"], v["setting"], v["controller"]) for v in ge.verdicts(rows)
             if v["kind"] == "passive" and v["numpy"] == "holds"}  # fmt: skip
    found = {(p["task"], p["setting"], f"{p['scheme']} vs {p['reference']}")
             for p in grid.findings(grid_rows)["passive_survives"]}  # fmt: skip
    assert holds == found


def test_boundary_over_the_subset_points() -> None:
    assert ge.boundary_value({0.45: "stable", 0.6: "diverged"}) == ("0.45", 0.45, 0.45)
    assert ge.boundary_value({0.45: "oscillating", 0.6: "diverged"}) == ("< 0.45", 0.0, 0.3)
    assert ge.boundary_value({0.45: "degraded", 0.6: "stable"}) == (">= 0.6", 0.6, 1.0)
    assert ge.boundary_value({1.0: "stable"}) == ("1", 1.0, 1.0)
    assert ge.boundary_value({1.0: "growing"}) == ("< 1", 0.0, 0.8)
    assert ge.boundary_value({0.004: "diverged"}) == ("0", 0.0, 0.0)


def test_one_mujoco_run_reproduces_its_row(rows) -> None:
    """The MuJoCo run behind the first verdict that changes (else the first MuJoCo run) gives
    its shipped row again: the same outcome, every metric to 1e-9."""
    pytest.importorskip("mujoco", reason="the mujoco extra is not installed")
    from benchmarks._common import play, play_duration

    changed = [v for v in ge.verdicts(rows) if v["kind"] == "outcome" and v["changes"]]
    mujoco = [r for r in rows if r["engine"] == "mujoco"]
    target = mujoco[0]
    if changed:
        v = changed[0]
        target = next(r for r in mujoco if (r["task"], r["setting"], r["loss"], r["controller"],
                                            r["outcome"]) == (v["task"], v["setting"], v["loss"],
                                                              v["controller"], v["mujoco"])
                      and r["profile"] == v["profile"]
                      and r["round_trip_s"] == float(v["round_trip_s"]))  # fmt: skip
    key = tuple(target[k] for k in KEY)
    p = ge.play_of(key, "mujoco")
    again = grid._row(key, play(p, series=False)["metrics"], play_duration(p))
    assert again["outcome"] == target["outcome"]
    for k in (*grid.RUN_COLUMNS[grid.RUN_COLUMNS.index("outcome") + 1 :],):
        a, b = again[k], target[k]
        if isinstance(b, float) and math.isnan(b):
            assert isinstance(a, float) and math.isnan(a), k
        elif isinstance(b, bool):
            assert a == b, k
        else:
            assert float(a) == pytest.approx(float(b), rel=1e-9, abs=1e-12), k
