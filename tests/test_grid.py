# The literature's grid (benchmarks/grid.py): one command, twice identical; ranks; your own.
"""benchmarks.grid on a small grid: the command's outputs regenerate byte for byte, the
leaderboard ranks what the cells say, a user's controller joins it, bad input is named."""

from __future__ import annotations

import math

import pytest

from benchmarks import grid
from teleop_gym.control import make_controller

TINY = grid.GridConfig(round_trips=(0.1, 1.1), losses=(0.0, 0.5), profiles=("varying",),
                       tasks=("free",), seeds=2, durations=(("free", 2.0), ("contact", 6.0)),
                       controllers=("pd", "tdpa"))  # fmt: skip


def test_the_quick_grid_regenerates_byte_for_byte(tmp_path) -> None:
    """``python -m benchmarks.grid --quick`` twice: the same CSVs and leaderboard, every
    controller of the grid in every cell, all stable, and the figures written."""
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert grid.main(["--quick", "--out", str(out), "--workers", "2"]) == 0
        outs.append(out)
    for f in ("grid_runs.csv", "grid.csv", "grid.md"):
        assert (outs[0] / f).read_bytes() == (outs[1] / f).read_bytes(), f
    rows = grid.load_runs(outs[0] / "grid_runs.csv")
    cells = grid.cells(grid.QUICK)
    assert len(rows) == len(cells) * len(grid.GRID_CONTROLLERS) * grid.QUICK.seeds
    assert {r["controller"] for r in rows} == set(grid.GRID_CONTROLLERS)
    for f in ("fig_grid.png", "fig_passivity.png"):
        assert (outs[0] / f).read_bytes()[:4] == b"\x89PNG"
    board = grid.leaderboard(rows)
    assert {(r["task"], r["controller"]) for r in board} == {
        (t, c) for t in grid.QUICK.tasks for c in grid.GRID_CONTROLLERS
    }
    for task in grid.QUICK.tasks:
        ranks = [r["mean_rank"] for r in board if r["task"] == task]
        n = len(grid.GRID_CONTROLLERS)
        assert sum(ranks) == pytest.approx(n * (n + 1) / 2)  # ranks of each cell sum to this


def _rows(controller: str, scores: dict[tuple, float], stable=True) -> list[dict]:
    out = []
    for (rt, loss), score in scores.items():
        for seed in (0, 1):
            out.append({"controller": controller, "task": "free", "profile": "varying",
                        "round_trip_s": rt, "loss": loss, "duration_s": 2.0, "seed": seed,
                        "stable": stable, "rms_position_error_free": score,
                        "energy_network_min": 0.0, "transparency_static": math.nan})  # fmt: skip
    return out


def test_the_leaderboard_ranks_cell_by_cell_and_puts_an_unstable_cell_last() -> None:
    cells = [(0.1, 0.0), (1.1, 0.0), (1.1, 0.5)]
    rows = (_rows("a", dict(zip(cells, (0.1, 0.2, 0.3), strict=True)))
            + _rows("b", dict(zip(cells, (0.2, 0.1, 0.3), strict=True)))
            + _rows("c", dict.fromkeys(cells, 0.01), stable=False))  # fmt: skip
    board = {r["controller"]: r for r in grid.leaderboard(rows)}
    assert board["a"]["mean_rank"] == pytest.approx((1 + 2 + 1.5) / 3)  # a tie shares 1.5
    assert board["b"]["mean_rank"] == pytest.approx((2 + 1 + 1.5) / 3)
    assert board["c"]["mean_rank"] == 3.0  # unstable everywhere, whatever its score
    assert board["c"]["stable_cells"] == 0 and math.isnan(board["c"]["median_score"])


def test_your_own_controller_runs_the_same_cells_and_joins_the_leaderboard() -> None:
    """A user's controller (here PD with more damping) through the tiny grid: the same cells
    and seeds as the built-ins; built by name, 'pd' through :func:`grid.evaluate` gives the
    engine's numbers to 1e-9 (the per-env path and the kernel agree)."""
    builtin, failed = grid.run(TINY, workers=1, progress=False)
    assert not failed
    mine = grid.evaluate(make_controller("pd", gains={"Kd": [8.0, 3.0]}), "pd_kd8", TINY,
                         progress=False)  # fmt: skip
    same = grid.evaluate(lambda: make_controller("pd"), "pd_again", TINY, progress=False)
    key = ("task", "profile", "round_trip_s", "loss", "duration_s", "seed")
    assert [tuple(r[k] for k in key) for r in mine] == [
        tuple(r[k] for k in key) for r in builtin if r["controller"] == "pd"
    ]
    for a, b in zip(same, [r for r in builtin if r["controller"] == "pd"], strict=True):
        assert a["rms_position_error_free"] == pytest.approx(b["rms_position_error_free"],
                                                             abs=1e-9)  # fmt: skip
    board = grid.leaderboard(builtin + mine)
    assert {r["controller"] for r in board} == {"pd", "tdpa", "pd_kd8"}
    assert grid.leaderboard_markdown(board, TINY).count("`pd_kd8`") == 1


def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="loss"):
        grid.GridConfig(losses=(1.0,))
    with pytest.raises(ValueError, match="seeds"):
        grid.GridConfig(seeds=1)
    with pytest.raises(ValueError, match="profile"):
        grid.GridConfig(profiles=("sawtooth",))
    with pytest.raises(ValueError, match="name"):
        grid.evaluate(make_controller("pd"), "pd", TINY, progress=False)
    with pytest.raises(ValueError, match="controller"):
        grid.evaluate("pd", "mine", TINY, progress=False)


def test_rows_of_grids_that_share_no_cell_are_refused() -> None:
    rows = _rows("a", {(0.1, 0.0): 0.1}) + [
        dict(r, controller="b", duration_s=4.0) for r in _rows("b", {(0.1, 0.0): 0.2})
    ]
    with pytest.raises(ValueError, match="share no cell"):
        grid.leaderboard(rows)
