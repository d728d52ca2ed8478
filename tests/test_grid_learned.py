"""Issue 36's grid stage of the study: the verdict rule on constructed runs, the held-out
labels, and the shipped tables regenerated from the shipped CSV."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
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
    models = study.STUDY_MODELS
    got = study.grid_report(learned, tmp_path, study.load_training_kwargs(), rules=rules,
                            cards=study.grid_cards(models), models_dir=models)  # fmt: skip
    names = ["grid_learned.csv", "grid_learned_leaderboard.csv", "grid_learned.md"]
    if (RESULTS / "grid_learned_configs.csv").exists():
        names += ["grid_learned_configs.csv", "grid_learned_configs.md"]
    for name in names:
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


def _tiny_yaml(tmp_path, **extra):
    """hyperparams/ppo.yml's large-batch grid configs at a test's size: 2 envs x 8 steps."""
    import yaml

    from baselines.common import HYPERPARAMS

    table = yaml.safe_load((HYPERPARAMS / "ppo.yml").read_text())
    entry = table[study.GRID_ENV]
    for config in ("residual_grid_large", "residual_grid_large_stack4"):
        entry[config].update(n_envs=2, n_steps=8, batch_size=16, n_epochs=1, **extra)
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump({study.GRID_ENV: entry}))
    return path


@pytest.mark.integration  # (it trains)
def test_frame_stacked_policy_sees_the_history_it_was_trained_on(tmp_path):
    """A residual trained behind VecFrameStack: ``load_policy`` keeps the same stack (oldest
    first, zeros before the first observation) from the raw observations, so it acts as the
    model does on VecFrameStack's observations; ``reset`` forgets the history."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecFrameStack

    from baselines import train
    from baselines.common import make_vec_env
    from baselines.policies import load_policy

    yml = _tiny_yaml(tmp_path)
    card = train.main(["--algo", "ppo", "--env", study.GRID_ENV, "--config",
                       "residual_grid_large_stack4", "--timesteps", "16", "--hyperparams",
                       str(yml), "--log-dir", str(tmp_path), "--name", "stack",
                       "--no-progress"])  # fmt: skip
    assert card["hyperparams"]["frame_stack"] == 4
    path = tmp_path / "stack" / "model"
    model = PPO.load(str(path) + ".zip", device="cpu")
    assert model.observation_space.shape[0] % 4 == 0
    raw = make_vec_env(study.GRID_ENV, 1, 7, card["env_kwargs"], card["reward"])
    stacked = VecFrameStack(make_vec_env(study.GRID_ENV, 1, 7, card["env_kwargs"],
                                         card["reward"]), 4)  # fmt: skip
    policy = load_policy(path)
    for _ in range(2):  # two episodes' starts: reset clears the history
        policy.reset()
        obs, obs_stack = raw.reset(), stacked.reset()
        for _ in range(6):
            want, _ = model.predict(obs_stack, deterministic=True)
            got = policy(obs[0])
            np.testing.assert_allclose(got, want[0], rtol=1e-6, atol=1e-7)
            obs, *_ = raw.step(want)
            obs_stack, *_ = stacked.step(want)
    policy.reset()
    first = policy(obs[0])  # after reset: the zeros again, not the previous steps
    history_free = load_policy(path)(obs[0])
    np.testing.assert_allclose(first, history_free)


def test_frame_stack_refuses_normalize_and_bad_values(tmp_path):
    from baselines import train
    from baselines.common import frame_stack

    assert frame_stack({}) == 1 and frame_stack({"frame_stack": 3}) == 3
    for bad in (0, -1, 2.5, True, "4"):
        with pytest.raises(ValueError, match="frame_stack"):
            frame_stack({"frame_stack": bad})
    yml = _tiny_yaml(tmp_path, normalize=True)
    with pytest.raises(ValueError, match="frame_stack with normalize"):
        train.main(["--algo", "ppo", "--env", study.GRID_ENV, "--config",
                    "residual_grid_large_stack4", "--timesteps", "16", "--hyperparams",
                    str(yml), "--log-dir", str(tmp_path), "--no-progress"])  # fmt: skip


@pytest.mark.integration  # (it trains)
def test_grid_rates_measures_each_config_in_one_run(tmp_path):
    yml = _tiny_yaml(tmp_path)
    got = study.main(["--grid-rates", "residual_grid_large", "residual_grid_large_stack4",
                      "--timesteps", "32", "--seeds", "5", "--hyperparams", str(yml),
                      "--log-dir", str(tmp_path / "logs"), "--out-dir", str(tmp_path)])  # fmt: skip
    rows = got["rates"]
    assert [r["config"] for r in rows] == ["residual_grid_large", "residual_grid_large_stack4"]
    assert [r["frame_stack"] for r in rows] == [1, 4]
    for r in rows:
        assert r["agent_steps"] == 32 and r["seed"] == 5 and r["n_envs"] == 2
        if r["training_time_s"] > 0:  # (the card's time is rounded to 0.1 s)
            assert r["agent_steps_per_s"] == pytest.approx(32 / r["training_time_s"], rel=1e-2)
        else:
            assert math.isnan(r["agent_steps_per_s"])
    md = (tmp_path / "grid_learned_rates.md").read_text()
    assert "| `residual_grid_large_stack4` | 2 | 8 | 16 | 1 | 4 | 32 |" in md
    assert "x the rate of `residual_grid_large`" in md
    assert (tmp_path / "grid_learned_rates.csv").read_text().count("\n") == 3


def test_config_rows_read_the_curve_and_the_card(tmp_path):
    rows = [("training", t, r) for t, r in ((100, -9.0), (450, -5.0), (480, -3.0), (950, -1.0),
                                            (1000, -2.0))]  # fmt: skip
    rows += [("evaluation", 500, -4.0), ("evaluation", 1000, -0.5)]
    with open(tmp_path / "grid_large_ppo_seed7_curve.csv", "w") as fh:
        fh.write("kind,timesteps,mean_return\n")
        fh.writelines(f"{k},{t},{r}\n" for k, t, r in rows)
    card = {"name": "grid_large_ppo_seed7", "config": "residual_grid_large", "seed": 7,
            "hyperparams": {"frame_stack": 4}, "n_envs": 256, "n_timesteps": 1000,
            "training_time_s": 2.0, "agent_steps_per_s": 500.0,
            "range_return": {"episodes": 32, "mean": -1.5, "unstable": 1},
            "range_reference": {"episodes": 32, "mean": -2.5, "unstable": 0}}  # fmt: skip
    summary = [{"policy": "grid_large_s7", "cells": 7, study.GRID_VERDICTS[0]: 1,
                study.GRID_VERDICTS[1]: 2, study.GRID_VERDICTS[2]: 4, "unstable_runs": 3,
                "runs": 14}]  # fmt: skip
    (row,) = study.config_rows([card], summary, tmp_path)
    assert row["train_return_40_50"] == pytest.approx(-3.0)  # the 3rd of 5 points
    assert row["train_return_90_100"] == pytest.approx(-2.0)  # the last of 5
    assert row["eval_return_half"] == -4.0 and row["eval_return_final"] == -0.5
    assert row["frame_stack"] == 4 and row["range_return"] == -1.5
    assert row["range_reference"] == -2.5
    assert row["better_than_every_classic"] == 1 and row["unstable_runs"] == 3
    md = study.config_markdown([row])
    assert "| `grid_large_s7` | `residual_grid_large` | 4 | 1,000 |" in md
    assert "| mean of 1 seeds (sums of counts) |" in md and "| 1/7 | 2/7 | 3/14 |" in md
    assert "| -1.5 | -2.5 | 1/32 |" in md


def test_policy_names_and_order_follow_the_configs():
    assert study.policy_name(Path("m/grid_stack4_ppo_seed200"), True) == "grid_stack4_s200_bounded"
    names = ["grid_stack4_s100", "grid_large_s300", "grid_residual_s200", "grid_large_s100_bounded"]
    assert sorted(names, key=study.policy_order) == [
        "grid_residual_s200",
        "grid_large_s100_bounded",
        "grid_large_s300",
        "grid_stack4_s100",
    ]


def test_stacking_pairs_each_seed_with_its_twin_without_history():
    def row(policy, config, seed, steps, ret, stack=1):
        return {"policy": policy, "config": config, "seed": seed, "n_timesteps": steps,
                "frame_stack": stack, "range_return": ret, "eval_return_final": ret / 2,
                "better_than_the_reference_only": 3, "unstable_runs": 2, "runs": 14}  # fmt: skip

    rows = [
        row("grid_large_s1", "residual_grid_large", 1, 100, -10.0),
        row("grid_large_s2", "residual_grid_large", 2, 100, -12.0),
        row("grid_large_s3", "residual_grid_large", 3, 100, -11.0),  # no stacked twin
        row("grid_stack4_s1", "residual_grid_large_stack4", 1, 100, -14.0, 4),
        row("grid_stack4_s2", "residual_grid_large_stack4", 2, 100, -13.0, 4),
        row("grid_stack4_s3", "residual_grid_large_stack4", 3, 50, -9.0, 4),
    ]  # other budget
    got = study.stack_rows(rows)
    assert [(r["none"], r["stacked"]) for r in got] == [
        ("grid_large_s1", "grid_stack4_s1"),
        ("grid_large_s2", "grid_stack4_s2"),
    ]
    assert [r["range_change"] for r in got] == [-4.0, -1.0]
    md = study.stack_markdown(got)
    assert "| 1 | 100 | `grid_large_s1` | `grid_stack4_s1` | -10 | -14 | -4 |" in md
    assert "stacked minus none: -2.5 [" in md and "(n 2)" in md
