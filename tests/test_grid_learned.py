"""Issue 36's grid stage of the study: the verdict rule on constructed runs, the held-out
labels, and the shipped tables regenerated from the shipped CSV."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from baselines import study
from benchmarks import grid

RESULTS = Path(study.__file__).parent / "results"
CELL = dict(part="grid", task="contact", setting="paper", profile="constant", round_trip_s=0.8,
            loss="none")  # fmt: skip


def _runs(controller, scores, outcomes=None, cell=CELL):
    outcomes = outcomes or ["stable"] * len(scores)
    return [{**cell, "controller": controller, "seed": s, "outcome": o,
             "rms_force_error_contact": x}
            for s, (x, o) in enumerate(zip(scores, outcomes, strict=True))]  # fmt: skip


def _verdict(learned, builtin):
    got = study.grid_verdicts(learned, builtin, {})
    assert len(got) == 1
    return got[0]


def test_better_than_every_classic_needs_each_interval_below_zero():
    builtin = _runs("predictive_pd", [1.0, 1.1, 0.9]) + _runs("pd", [0.50, 0.52, 0.49])
    v = _verdict(_runs("mine", [0.30, 0.31, 0.29]), builtin)
    assert v["verdict"] == "better than every classic"
    assert v["best_classic"] == "pd" and v["classics_beaten"] == 2 == v["classics"]
    assert v["vs_best_n"] == 3 and v["vs_best_high"] < 0
    assert v["vs_best"] == pytest.approx(-0.61 / 3)


def test_better_than_the_reference_only():
    builtin = _runs("predictive_pd", [1.0, 1.1, 0.9]) + _runs("pd", [0.20, 0.21, 0.19])
    v = _verdict(_runs("mine", [0.30, 0.31, 0.29]), builtin)
    assert v["verdict"] == "better than the reference only"
    assert v["vs_reference_high"] < 0 and v["vs_best_low"] > 0


def test_fewer_failed_runs_win_and_more_lose():
    diverged = ["diverged"] * 3
    builtin = _runs("predictive_pd", [math.nan] * 3, diverged) + _runs("pd", [0.2, 0.21, 0.19])
    v = _verdict(_runs("mine", [0.5, 0.6, 0.55]), builtin)
    assert v["verdict"] == "better than the reference only"  # stable where predictive PD fails
    assert v["reference_unstable"] == 3 and v["unstable"] == 0
    builtin = _runs("predictive_pd", [1.0, 1.1, 0.9]) + _runs("pd", [0.2, 0.21, 0.19])
    v = _verdict(_runs("mine", [0.1, 0.1, math.nan], ["stable", "stable", "growing"]), builtin)
    assert v["verdict"] == "no better than the reference"  # lower scores, one run grew


def test_an_undecided_difference_is_no_win():
    builtin = _runs("predictive_pd", [1.0, 0.2, 0.6]) + _runs("pd", [0.2, 0.21, 0.19])
    v = _verdict(_runs("mine", [0.5, 0.5, 0.5]), builtin)
    assert v["vs_reference_low"] < 0 < v["vs_reference_high"]
    assert v["verdict"] == "no better than the reference"
    nan = _runs("mine", [math.nan] * 3)  # no finite pair: no interval, no win
    assert _verdict(nan, builtin)["verdict"] == "no better than the reference"


def test_held_out_labels_follow_the_training_ranges():
    training = study.load_training_kwargs()
    inside = study.held_out({**CELL, "round_trip_s": 0.4}, training)
    assert inside == "delay interpolation, loss trained, wall interpolation"
    far = study.held_out({**CELL, "round_trip_s": 1.1, "loss": "outages_200ms"}, training)
    assert far.startswith("delay extrapolation, loss held out (outages_200ms)")
    wall = study.held_out({**CELL, "part": "boundary", "setting": "wall_1e5",
                           "round_trip_s": 0.2, "loss": "none"}, training)  # fmt: skip
    assert wall.endswith("wall extrapolation")


def test_randomisation_needs_the_batched_engine(tmp_path):
    from baselines import train

    with pytest.raises(ValueError, match="n_envs must be > 1"):
        train.main(["--algo", "ppo", "--env", study.GRID_ENV, "--config", study.GRID_CONFIG,
                    "--n-envs", "1", "--log-dir", str(tmp_path)])  # fmt: skip


@pytest.mark.skipif(not (RESULTS / "grid_learned_runs.csv").exists(), reason="not shipped")
def test_shipped_grid_tables_regenerate_from_the_shipped_runs(tmp_path):
    learned = grid.load_runs(RESULTS / "grid_learned_runs.csv")
    rules = study.read_rule(RESULTS / "grid_learned_rule.csv")
    got = study.grid_report(learned, tmp_path, study.load_training_kwargs(), rules=rules)
    for name in ("grid_learned.csv", "grid_learned_leaderboard.csv", "grid_learned.md"):
        assert (tmp_path / name).read_text() == (RESULTS / name).read_text(), name
    page = (Path(study.__file__).resolve().parent.parent / "docs" / "learned.md").read_text()
    body = (tmp_path / "grid_learned.md").read_text().split("\n\n", 1)[1].rstrip("\n")
    assert body in page
    # every learned run is counted once in the summary, and each cell has one verdict
    policies = {r["controller"] for r in learned}
    assert {s["policy"] for s in got["summary"]} == policies
    for s in got["summary"]:
        assert sum(s[w] for w in study.GRID_VERDICTS) == s["cells"] > 0
    # the safety layer's record: the observed energy never passes the budget
    assert rules and all(r["energy_max_J"] <= r["budget_J"] + 1e-12 for r in rules)
    assert all(math.isfinite(r["energy_end_J"]) and r["ticks"] > 0 for r in rules)


def test_evaluation_drops_every_randomisation_keyword():
    from baselines.policies import TRAINING_ONLY
    from teleop_gym.vector import RANDOMIZE

    assert set(RANDOMIZE) <= set(TRAINING_ONLY)
