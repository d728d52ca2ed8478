# The discriminating grid (benchmarks/grid.py): outcomes, ranks with intervals, boundaries,
# certificates, your own controller, and the shipped findings recomputed from the shipped CSV.
"""benchmarks.grid: the quick command regenerates its tables byte for byte from its runs and
does not depend on the workers; the leaderboard, the boundaries and the Z-width rank what the
cells say; a user's controller joins; bad input is named; and every published finding of
docs/grid.md is recomputed from ``benchmarks/results/grid_runs.csv``."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from benchmarks import grid
from teleop_gym.control import make_controller

RESULTS = Path(grid.__file__).resolve().parent / "results"
# a tiny grid for the mechanics: one task, one cell, no boundaries, the free motion cut to 4 s
TINY = grid.GridConfig(round_trips=(0.2,), losses=("outages_200ms",), profiles=("varying",),
                       tasks=("free",), seeds=2, controllers=("pd", "tdpa"), settings=(),
                       durations=(("free", 4.0),), tuned=())  # fmt: skip


def test_the_quick_grid_writes_every_table_and_regenerates_them_byte_for_byte(tmp_path) -> None:
    """``python -m benchmarks.grid --quick``: every row in every cell and boundary, the whole
    protocols, the tables and figures written; ``--tables-only`` rebuilds the same bytes
    from ``grid_runs.csv``."""
    out = tmp_path / "q"
    assert grid.main(["--quick", "--out", str(out), "--workers", "2"]) == 0
    rows = grid.load_runs(out / "grid_runs.csv")
    q = grid.QUICK
    per_row = (len(grid.cells(q)) * q.seeds + len(q.tasks) * q.seeds
               + sum(len([t for t in s.tasks if t in q.tasks]) for s in grid.SETTINGS
                     if s.name in q.settings) * len(q.ladder) * q.boundary_seeds)  # fmt: skip
    per_tuned = (len([c for c in grid.cells(q) if c[3] in q.tuned_losses]) * q.seeds
                 + len(q.tasks) * q.seeds)  # fmt: skip
    assert len(rows) == per_row * len(q.controllers) + per_tuned * len(q.tuned)
    assert {r["controller"] for r in rows} == set(q.controllers) | set(q.tuned)
    assert {r["outcome"] for r in rows} <= set(grid.OUTCOMES)
    assert {r["duration_s"] for r in rows if r["part"] == "grid"} == {35.0, 42.0}  # whole
    for f in ("fig_grid.png", "fig_boundaries.png", "fig_mechanism.png", "fig_passivity.png"):
        assert (out / f).read_bytes()[:4] == b"\x89PNG"
    written = {f: (out / f).read_bytes() for f in grid.TABLE_FILES}
    assert grid.main(["--quick", "--out", str(out), "--tables-only"]) == 0
    for f, data in written.items():
        assert (out / f).read_bytes() == data, f
    board = grid.leaderboard([r for r in rows if r["controller"] in q.controllers])
    for task in q.tasks:
        ranks = [r["mean_rank"] for r in board if r["task"] == task]
        n = len(q.controllers)
        assert sum(ranks) == pytest.approx(n * (n + 1) / 2)  # the ranks of each cell sum to this


def test_results_do_not_depend_on_the_workers() -> None:
    """The engine's chunks run in processes with ``workers=2`` and in this process with 1:
    the same rows, bit for bit (more plays than one chunk, so both paths split)."""
    cfg = grid.GridConfig(round_trips=(0.2, 1.1), losses=("none", "outages_200ms"),
                          profiles=("constant", "varying"), tasks=("free",), seeds=2,
                          controllers=("pd", "predictive_pd", "wave", "tdpa"),
                          settings=(), durations=(("free", 3.0),))  # fmt: skip
    one, _ = grid.run(cfg, workers=1, progress=False)
    two, _ = grid.run(cfg, workers=2, progress=False)
    assert len(one) > 64
    assert [repr(r) for r in one] == [repr(r) for r in two]


@pytest.mark.parametrize(
    ("controller", "delay", "expected"),
    [("predictive_pd", 0.55, "diverged"), ("predictive_pd", 0.45, "degraded"),
     ("pd", 0.45, "stable"), ("pd_damping", 0.55, "oscillating")],
)  # fmt: skip
def test_outcomes_of_known_contact_runs(controller, delay, expected) -> None:
    """Case 1.2 to its end at a constant one-way delay, operator seed 1: predictive PD
    diverges at 0.55 s (|X| in the hundreds) and at 0.45 s stays bounded with a force error
    above the wall torque itself (8 vs 6 N m RMS); PD is stable; PD + damping keeps moving
    after the operator lets go."""
    from benchmarks._common import NOISE_STD, Play, play_batch

    p = Play("case1.2", controller, 1, delay, 1.0, "numpy", None, NOISE_STD)
    m = play_batch([p], series=False)[0]["metrics"]
    assert grid.outcome(m, contact=True) == expected
    if expected == "degraded":
        assert m["rms_force_error_contact"] > m["rms_force_contact"] > 1.0
    if expected == "oscillating":
        assert m["residual_motion"] >= 0.05 and m["residual_decay"] >= 0.5


def _rows(controller: str, scores: dict[tuple, float], outcome="stable", seeds=(0, 1)):
    out = []
    for (rt, loss), score in scores.items():
        for seed in seeds:
            out.append({"part": "grid", "controller": controller, "task": "free",
                        "setting": "paper", "profile": "varying", "round_trip_s": rt,
                        "loss": loss, "seed": seed, "outcome": outcome, "stable": True,
                        "rms_position_error_free": score, "energy_network_min": 0.0,
                        "transparency_static": math.nan,
                        "lemma2_certified": True})  # fmt: skip
    return out


def test_the_leaderboard_ranks_cell_by_cell_puts_a_failed_cell_last_and_ties_overlaps() -> None:
    cells = [(0.1, "none"), (1.1, "none"), (1.1, "outages_200ms")]
    rows = (_rows("a", dict(zip(cells, (0.1, 0.2, 0.3), strict=True)))
            + _rows("b", dict(zip(cells, (0.2, 0.1, 0.3), strict=True)))
            + _rows("c", dict.fromkeys(cells, 0.01), outcome="oscillating"))  # fmt: skip
    board = {r["controller"]: r for r in grid.leaderboard(rows)}
    assert board["a"]["mean_rank"] == pytest.approx((1 + 2 + 1.5) / 3)  # a tie shares 1.5
    assert board["b"]["mean_rank"] == pytest.approx((2 + 1 + 1.5) / 3)
    assert board["c"]["mean_rank"] == 3.0  # failed everywhere, whatever its score
    assert board["c"]["oscillating"] == 3 and math.isnan(board["c"]["median_score"])
    # identical seeds: no resample moves a rank, so the intervals are points
    assert board["a"]["rank_ci_low"] == board["a"]["rank_ci_high"] == board["a"]["mean_rank"]
    assert board["a"]["place"] == board["b"]["place"] == 1  # their intervals: 1.5 vs 1.5
    assert board["c"]["place"] == 3


def test_rank_intervals_widen_with_seed_noise_and_places_tie_where_they_overlap() -> None:
    """Two rows whose scores swap order from seed to seed overlap (one place); a row better
    on every seed of every cell gets a place of its own."""
    rows = []
    cells = [(rt, "none") for rt in (0.1, 0.2, 0.4, 0.6)]
    for c, scores in (("noisy_a", (0.1, 0.3)), ("noisy_b", (0.3, 0.1)), ("best", (0.01, 0.01))):
        for cell in cells:
            for seed, s in enumerate(scores):
                rows += _rows(c, {cell: s}, seeds=(seed,))
    board = {r["controller"]: r for r in grid.leaderboard(rows)}
    assert board["best"]["place"] == 1 and board["best"]["mean_rank"] == 1.0
    assert board["noisy_a"]["rank_ci_low"] < board["noisy_a"]["rank_ci_high"]
    assert board["noisy_a"]["place"] == board["noisy_b"]["place"] == 2


def _boundary_rows(controller, setting, outcomes: dict[float, str], task="contact"):
    return [{"part": "boundary", "controller": controller, "task": task, "setting": setting,
             "profile": "constant", "round_trip_s": 2 * t, "loss": "none", "seed": 0,
             "outcome": o, "lemma2_certified": True} for t, o in outcomes.items()]  # fmt: skip


def test_a_boundary_is_the_last_delay_before_the_first_failure_and_zwidth_the_last_wall() -> None:
    rows = (_boundary_rows("pd", "paper", {0.1: "stable", 0.3: "degraded", 0.6: "diverged",
                                           1.0: "stable"})
            + _boundary_rows("wave", "paper", {0.1: "growing", 0.3: "stable"})
            + _boundary_rows("pd", "wall_2e4", {0.1: "stable", 0.3: "oscillating"})
            + _boundary_rows("pd", "wall_1e5", {0.1: "diverged", 0.3: "stable"}))  # fmt: skip
    b = {(r["setting"], r["controller"]): r for r in grid.boundaries(rows)}
    assert b[("paper", "pd")]["survives_s"] == 0.3  # 1.0 s stable again does not count
    assert b[("paper", "pd")]["stable_s"] == 0.1 and b[("paper", "pd")]["fails_with"] == "diverged"
    assert b[("paper", "wave")]["survives_s"] == 0.0
    z = {(r["controller"], r["one_way_delay_s"]): r["max_wall_N_per_m"] for r in grid.zwidth(rows)}
    assert z[("pd", 0.1)] == 2e4  # 1e5 diverged
    assert z[("pd", 0.3)] == 5000.0  # 2e4 oscillated, so 1e5 stable does not count


def test_your_own_controller_runs_the_same_cells_and_joins_the_leaderboard() -> None:
    """A user's controller (here PD with more damping) through the tiny grid: the same cells
    and seeds as the built-ins; built by name, 'pd' through :func:`grid.evaluate` gives the
    engine's numbers to 1e-9 (the per-env path and the kernel agree)."""
    builtin, failed = grid.run(TINY, workers=1, progress=False)
    assert not failed
    mine = grid.evaluate(make_controller("pd", gains={"Kd": [8.0, 3.0]}), "pd_kd8", TINY,
                         progress=False)  # fmt: skip
    same = grid.evaluate(lambda: make_controller("pd"), "pd_again", TINY, progress=False)
    key = ("part", "task", "profile", "round_trip_s", "loss", "seed")
    pd = [r for r in builtin if r["controller"] == "pd"]
    assert [tuple(r[k] for k in key) for r in mine] == [tuple(r[k] for k in key) for r in pd]
    for a, b in zip(same, pd, strict=True):
        assert math.isfinite(b["rms_position_error_free"])
        assert a["rms_position_error_free"] == pytest.approx(b["rms_position_error_free"],
                                                             abs=1e-9)  # fmt: skip
        assert a["outcome"] == b["outcome"]
    board = grid.leaderboard(builtin + mine)
    assert {r["controller"] for r in board} == {"pd", "tdpa", "pd_kd8"}
    assert grid.leaderboard_markdown(board, TINY).count("`pd_kd8`") == 1


def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="loss"):
        grid.GridConfig(losses=("0.5",))
    with pytest.raises(ValueError, match="seeds"):
        grid.GridConfig(seeds=1)
    with pytest.raises(ValueError, match="profile"):
        grid.GridConfig(profiles=("sawtooth",))
    with pytest.raises(ValueError, match="setting"):
        grid.GridConfig(settings=("bbar_0",))
    with pytest.raises(ValueError, match="name"):
        grid.evaluate(make_controller("pd"), "pd", TINY, progress=False)
    with pytest.raises(ValueError, match="controller"):
        grid.evaluate("pd", "mine", TINY, progress=False)


def test_rows_of_grids_that_share_no_cell_are_refused() -> None:
    rows = _rows("a", {(0.1, "none"): 0.1}) + [
        dict(r, round_trip_s=0.2) for r in _rows("b", {(0.1, "none"): 0.2})
    ]
    with pytest.raises(ValueError, match="share no cell"):
        grid.leaderboard(rows)


# --- the shipped results ------------------------------------------------------------------


@pytest.fixture(scope="module")
def shipped() -> list[dict]:
    return grid.load_runs(RESULTS / "grid_runs.csv")


def test_the_shipped_grid_runs_whole_protocols_and_every_cell(shipped) -> None:
    cfg = grid.GridConfig()
    for r in shipped:
        assert r["duration_s"] == {"free": 35.0, "contact": 42.0}[r["task"]], r
    g = [r for r in shipped if r["part"] == "grid"]
    tuned = len([c for c in grid.cells(cfg) if c[3] in cfg.tuned_losses]) * cfg.seeds
    assert len(g) == (len(grid.cells(cfg)) * cfg.seeds * len(cfg.controllers)
                      + tuned * len(cfg.tuned))  # fmt: skip
    assert {r["controller"] for r in g} == set(cfg.controllers) | set(cfg.tuned)
    assert {r["outcome"] for r in shipped} <= set(grid.OUTCOMES)


def test_the_shipped_tables_are_what_the_runs_give(shipped, tmp_path) -> None:
    """Every table of benchmarks/results recomputed from grid_runs.csv, byte for byte, and
    docs/grid.md's generated sections are the ones written from it."""
    made = grid.write_tables(tmp_path, shipped, grid.GridConfig())
    for f in grid.TABLE_FILES:
        assert (tmp_path / f).read_bytes() == (RESULTS / f).read_bytes(), f
    page = grid.PAGE.read_text()
    assert made["table"].strip() in page
    assert made["findings_text"].strip() in page
    assert made["common_text"].strip() in page


def test_a_passivity_based_scheme_survives_where_pd_or_predictive_pd_does_not(shipped) -> None:
    found = grid.findings(shipped)["passive_survives"]
    assert found, "the CSV no longer shows a regime where passivity pays"
    for f in found:
        assert f["scheme"] in grid.PASSIVE
        assert math.isfinite(f["survives_s"]) and f["survives_s"] > f["reference_survives_s"]


def test_the_certificate_holds_in_cells_where_predictive_pd_fails(shipped) -> None:
    """Lemma 2 certifies cells where the closed loops (operator impedance, wall) make
    predictive PD fail: the certificate is not a stability boundary; lossy cells are not
    covered."""
    table = grid.certificate_table(shipped)
    assert grid.findings(shipped)["certified_failures"]
    for c in table:
        if c["loss"] != "none":
            assert c["lemma2"] == "n/a" and c["covers"].startswith("not covered")


def test_where_predictive_pd_is_best_is_what_the_cells_say(shipped) -> None:
    """The cells where predictive PD scores best (or none) are recomputed from the CSV: each
    listed cell is stable for it and its score is below every other row's there."""
    best = grid.findings(shipped)["predictive_best"]
    cells = [c for c in grid.cell_table(shipped) if c["part"] == "grid"
             and c["controller"] in grid.GRID_CONTROLLERS]  # fmt: skip
    for b in best:
        here = [c for c in cells if (c["task"], c["profile"], c["round_trip_s"], c["loss"])
                == (b["task"], b["profile"], b["round_trip_s"], b["loss"])]  # fmt: skip
        mine = next(c for c in here if c["controller"] == b["controller"])
        assert mine["outcome"] == "stable" and math.isfinite(mine["score"])
        others = [c["score"] for c in here if not c["controller"].startswith("predictive_pd")
                  and c["outcome"] not in grid.FAILED]  # fmt: skip
        assert all(mine["score"] < s for s in others if math.isfinite(s))


# --- the common tuning rule -----------------------------------------------------------------


def test_the_common_rule_gives_every_scheme_the_paper_stiffness_and_refuses_bad_input() -> None:
    """:func:`common_tuning` inverts :func:`coupling_stiffness`: every scheme's delay-free
    static stiffness is eq (40)'s Kp; the published wave parameters are 500 times stiffer;
    the halves get the rule's b; bad input is named."""
    import numpy as np

    from teleop_gym.config import TeleopConfig
    from teleop_gym.control import ALL_CONTROLLERS, Gains, common_tuning, coupling_stiffness

    kp = np.diag(Gains().Kp)
    for spec in ALL_CONTROLLERS:
        rule = common_tuning(spec)
        params = dict(rule.get("wave") or rule.get("options") or {})
        assert coupling_stiffness(spec, **params) == pytest.approx(kp, rel=1e-12), spec
    assert coupling_stiffness("wave") == pytest.approx((3001.0, 1000.3))  # b / dt + K_w
    wave = make_controller("wave", tuning="common")
    assert wave.master.b == pytest.approx((kp - (1.0, 0.3)) * 1e-3)
    assert make_controller("wave_matched", tuning="common").slave.b == pytest.approx(kp * 1e-3)
    assert make_controller("pd", tuning="common").master.gains.Kp == pytest.approx(Gains().Kp)
    with pytest.raises(ValueError, match="tuning"):
        make_controller("pd", tuning="equal")
    with pytest.raises(ValueError, match="wave="):
        make_controller("wave", tuning="common", wave={"b": (1.0, 1.0)})
    with pytest.raises(ValueError, match="Controller object"):
        make_controller(make_controller("pd"), tuning="common")
    with pytest.raises(ValueError, match="Kp > K_w"):
        common_tuning("wave", gains={"Kp": [0.5, 2.0]})
    with pytest.raises(ValueError, match="tuning"):
        TeleopConfig.make("case1.2", controller=make_controller("pd"), tuning="common")
    with pytest.raises(ValueError, match="tuned row"):
        grid.GridConfig(tuned=("pd_common",))


def test_the_common_rule_holds_in_a_simulation() -> None:
    """Delay-free case 1.2 (operator seed 1) on the engine: under the rule the wave schemes'
    felt stiffness is predictive PD's within the rule's tolerance; with their published b it
    is tens of times stiffer (the check fails if the rule's b does not reach the halves)."""
    from benchmarks._common import NOISE_STD, Play, play_batch

    plays = [Play("case1.2", c, 1, 0.0, 1.0, "numpy", None, NOISE_STD, tuning=t)
             for c, t in (("predictive_pd", "paper"), ("wave", "common"),
                          ("wave_matched", "common"), ("wave", "paper"))]  # fmt: skip
    felt = [r["metrics"]["felt_stiffness"] for r in play_batch(plays, series=False)]
    assert 10.0 < felt[0] < 1000.0  # N/m, finite and a spring
    for f in felt[1:3]:
        assert abs(f / felt[0] - 1.0) <= grid.RULE_TOLERANCE
    assert felt[3] / felt[0] > 10.0


def test_the_shipped_rule_check_and_common_leaderboard(shipped) -> None:
    """From the shipped CSV: every row of the common leaderboard meets the rule (its
    delay-free felt stiffness within 10 % of predictive PD's), the published wave rows do
    not, and the common leaderboard ranks exactly those rows over the tuned rows' cells."""
    table = {t["row"]: t for t in grid.tuning_table(shipped)}
    assert set(grid.COMMON_ROWS) <= set(table)
    for row in grid.COMMON_ROWS:
        t = table[row]
        assert t["n"] == grid.GridConfig().seeds and math.isfinite(t["felt_stiffness"])
        assert abs(t["felt_ratio"] - 1.0) <= grid.RULE_TOLERANCE and t["meets_rule"], t
    for row in grid.TUNED_ROWS.values():
        assert table[row]["felt_ratio"] > 10.0 and not table[row]["meets_rule"]
    board = grid.leaderboard([r for r in shipped if r["controller"] in grid.COMMON_ROWS])
    assert {r["controller"] for r in board} == set(grid.COMMON_ROWS)
    cfg = grid.GridConfig()
    cells = len([c for c in grid.cells(cfg) if c[3] in cfg.tuned_losses]) // len(cfg.tasks)
    assert all(r["cells"] == cells for r in board)
