"""SB3 baselines: smoke training of PPO and SAC, reload, evaluation rows, shipped models."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("stable_baselines3")

from baselines import evaluate, policies, train  # noqa: E402
from baselines.common import TerminationPenalty, load_config, make_env  # noqa: E402

ENV_ID = "PredPDTeleop-Case2.1-v0"
SHORT = {"duration": 2.0}

TINY = {
    "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 2},
    "sac": {"learning_starts": 50, "batch_size": 32, "buffer_size": 1000},
}


def _tiny_yaml(tmp_path: Path, algo: str) -> Path:
    cfg = load_config(algo, ENV_ID, "residual")
    cfg.update(TINY[algo], n_timesteps=200)
    cfg["env_kwargs"].update(SHORT)
    path = tmp_path / f"{algo}.yml"
    path.write_text(yaml.safe_dump({ENV_ID: {"residual": cfg}}))
    return path


@pytest.mark.integration
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_train_save_reload_evaluate(tmp_path, algo):
    card = train.main(
        ["--algo", algo, "--env", ENV_ID, "--config", "residual", "--seed", "3",
         "--hyperparams", str(_tiny_yaml(tmp_path, algo)), "--eval-freq", "100",
         "--checkpoint-freq", "100", "--log-dir", str(tmp_path), "--name", "run",
         "--no-progress"]
    )  # fmt: skip
    run = tmp_path / "run"
    for name in ("model.zip", "model.json", "monitor.csv", "evaluations.npz", "learning_curve.png"):
        assert (run / name).exists(), name
    assert list((run / "checkpoints").glob("*.zip"))
    assert card["seed"] == 3 and card["n_timesteps"] == 200
    # the card on disk is the one returned; its training time is recorded, never judged
    assert json.loads((run / "model.json").read_text()) == card
    assert isinstance(card["training_time_s"], float) and math.isfinite(card["training_time_s"])
    assert set(card["versions"]) >= {"stable_baselines3", "torch", "teleop_gym", "gymnasium"}

    rows = policies.evaluate_policy_rows(run / "model", seeds=[5], duration=2.0)
    assert [tuple(r) for r in rows] == [policies.COLUMNS]
    assert rows[0]["controller"] == f"predictive_pd+residual_{algo}"
    assert rows[0]["stable"] is True
    assert math.isfinite(rows[0]["rms_coordination_error"])
    assert math.isfinite(rows[0]["rms_delay_free_deviation"])


def test_zero_residual_rows_and_evaluate_cli(tmp_path):
    out = evaluate.main(
        ["--residual", "--operator", "--seeds", "1", "--duration", "2", "--out-dir", str(tmp_path)]
    )
    assert out == {"residual": [], "operator": []}
    assert (tmp_path / "learned.md").exists()
    evaluate.main(["--report-only", "--out-dir", str(tmp_path)])
    rows = policies.evaluate_policy_rows(None, controller="pd", seeds=[0, 1], duration=2.0)
    assert [r["controller"] for r in rows] == ["pd", "pd"]
    assert all(math.isnan(r["rms_prediction_error"]) for r in rows)


def test_scripted_operator_rows():
    rows = policies.evaluate_operator_rows(None, task="reach", seeds=[0], duration=3.0)
    assert tuple(rows[0]) == policies.OPERATOR_COLUMNS
    assert rows[0]["operator"] == "scripted" and rows[0]["stable"]
    assert 0.0 <= rows[0]["task_error"] < 0.5


def _episode(env, seed):
    """Zero residual until the episode ends: (rewards, last info, terminated)."""
    env.reset(seed=seed)
    zero = np.zeros(2, dtype=np.float32)
    rewards = []
    while True:
        _, reward, terminated, truncated, info = env.step(zero)
        rewards.append(reward)
        if terminated or truncated:
            return rewards, info, terminated


def test_termination_penalty_charges_every_step_left():
    """A shipped config (delay-free reward + termination penalty) with a tiny stability bound:
    the episode terminates early and the wrapper subtracts ``penalty`` for the terminating
    step and each step the episode no longer plays; every other step passes unchanged."""
    cfg = load_config("ppo", ENV_ID, "residual")
    assert cfg["reward"]["termination_penalty"] > 0  # the configs trained with it
    kwargs = {**cfg["env_kwargs"], "duration": 2.0, "stability_bound": 0.01}
    reward = {**cfg["reward"], "termination_penalty": 0.5}
    env = make_env(ENV_ID, kwargs, reward)
    plain = make_env(ENV_ID, kwargs, {"delay_free_weight": reward["delay_free_weight"]})
    horizon = round(2.0 / cfg["env_kwargs"]["agent_dt"])  # 40 steps of 50 ms
    assert isinstance(env, TerminationPenalty)
    expected, _, plain_terminated = _episode(plain, seed=0)
    assert plain_terminated and len(expected) < horizon  # the bound does force a termination
    k = len(expected)
    for _ in range(2):  # the count restarts at reset: the second episode pays the same
        got, info, terminated = _episode(env, seed=0)
        assert terminated and info["termination_reason"].startswith("unstable")
        assert got[:-1] == expected[:-1]
        penalty = -0.5 * (horizon - k + 1)
        assert info["reward_terms"]["termination"] == penalty < 0
        assert got[-1] == pytest.approx(expected[-1] + penalty, rel=1e-12)
    assert env.horizon == horizon
    env.close()
    plain.close()


def test_termination_penalty_leaves_truncation_alone_and_uses_the_time_limit():
    kwargs = {"backend": "numpy", "agent_dt": 0.05, "duration": 1.0}
    envs = [gym.make(ENV_ID, **kwargs), make_env(ENV_ID, kwargs, {"termination_penalty": 3.0})]
    (plain, _, _), (got, info, terminated) = (_episode(e, seed=1) for e in envs)
    assert not terminated and got == plain and "termination" not in info["reward_terms"]
    envs.append(TerminationPenalty(gym.make(ENV_ID, **kwargs, max_episode_steps=7)))
    assert envs[-1].horizon == 7  # the shorter of n_steps (20) and the time limit
    for env in envs:
        env.close()
    with pytest.raises(ValueError, match="penalty"):
        TerminationPenalty(gym.make(ENV_ID, **kwargs), penalty=-1.0)


SHIPPED = policies.list_models()
# the study's models (python -m baselines.study), by path
STUDY = sorted(str(p.with_suffix("")) for p in (policies.MODELS / "study").glob("*.json"))


@pytest.mark.parametrize("name", SHIPPED + STUDY)
def test_shipped_model_runs_one_short_episode(name):
    card = policies.load_card(name)
    zip_path = Path(name).with_name(Path(name).name + ".zip")
    if not zip_path.is_absolute():
        zip_path = policies.MODELS / f"{name}.zip"
    # (a repository budget; a 4-frame model's zip is about 470 kB: its data section and the
    # optimizer's state grow with the stacked observation)
    assert zip_path.stat().st_size < (500_000 if "stack" in Path(name).name else 400_000)
    for key in ("command", "seed", "versions", "training_time_s", "env_kwargs"):
        assert key in card
    policy = policies.load_policy(name)
    # (the domain randomisation keywords are the batched engine's, not the single env's)
    from teleop_gym.vector import RANDOMIZE

    kwargs = {k: v for k, v in card["env_kwargs"].items()
              if k != "duration" and k not in RANDOMIZE}  # fmt: skip
    env = gym.make(card["env_id"], **kwargs, duration=2.0)
    obs, _ = env.reset(seed=123)
    while True:
        action = policy(obs)
        assert action.shape == (2,) and np.all(np.isfinite(action))
        assert np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated, info.get("termination_reason")
        if truncated:
            break
    env.close()


def test_shipped_results_are_stable():
    path = ROOT / "baselines" / "results" / "learned.csv"
    if not path.exists():
        pytest.skip("no baselines/results/learned.csv yet")
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == policies.COLUMNS
    learned = [r for r in rows if "+" in r["controller"]]
    assert learned, "the table holds no learned policy"
    assert all(r["stable"] == "True" for r in rows)


@pytest.mark.integration
def test_training_on_the_batched_engine_saves_reloads_and_penalises_termination(tmp_path):
    """``n_envs > 1``: PPO on the batched engine (gym.make_vec + SB3VecEnv + VecMonitor) for a
    few hundred steps, saved, reloaded and evaluated on the single env; a forced termination
    costs the vector penalty as TerminationPenalty's; the delay-free reward is refused."""
    from stable_baselines3 import PPO

    from baselines.common import make_vec_env

    cfg = load_config("ppo", "PredPDTeleopReach-v0", "operator_engine")
    cfg.update(n_timesteps=256, n_envs=8, n_steps=16, batch_size=64, n_epochs=1)
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump({"PredPDTeleopReach-v0": {"operator_engine": cfg}}))
    card = train.main(
        ["--algo", "ppo", "--env", "PredPDTeleopReach-v0", "--config", "operator_engine",
         "--hyperparams", str(path), "--eval-freq", "128", "--log-dir", str(tmp_path),
         "--name", "vec", "--no-progress"]
    )  # fmt: skip
    assert card["n_envs"] == 8 and card["n_timesteps"] == 256
    for name in ("model.zip", "monitor.csv", "evaluations.npz"):
        assert (tmp_path / "vec" / name).exists(), name
    model = PPO.load(tmp_path / "vec" / "model.zip", device="cpu")
    env = gym.make("PredPDTeleopReach-v0", backend="numpy", agent_dt=0.05, role="operator")
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))

    # a forced termination: an unstable env (huge operator torques, a tiny bound) terminates
    venv = make_vec_env("PredPDTeleopReach-v0", 2, 0,
                        {"backend": "numpy", "agent_dt": 0.05, "role": "operator",
                         "stability_bound": 0.05}, {"termination_penalty": 1.0})  # fmt: skip
    venv.reset()
    horizon = venv.horizon
    for step in range(1, 50):
        _, reward, done, infos = venv.step(np.ones((2, 2), dtype=np.float32))
        if done.any():
            i = int(np.flatnonzero(done)[0])
            assert infos[i]["reward_terms"]["termination"] == -(horizon - step + 1)
            assert reward[i] <= -(horizon - step + 1) + 1.0
            break
    else:
        pytest.fail("no env terminated")
    with pytest.raises(ValueError, match="delay_free_weight"):
        make_vec_env("PredPDTeleopReach-v0", 2, 0, {"backend": "numpy", "role": "operator"},
                     {"delay_free_weight": 1.0})  # fmt: skip


@pytest.mark.integration
def test_study_trains_evaluates_and_reports_paired_effects(tmp_path):
    """``python -m baselines.study`` end to end at a tiny budget: two training seeds on the
    batched engine (one rollout each), shipped with card and curve, evaluated with the
    reference on the same seeds on the twin and on PyBullet, a CI over the two seeds; a
    second run finds the models and does not train again."""
    from baselines import study

    cfg = load_config("ppo", "PredPDTeleop-Case2.2-v0", "residual_master_engine")
    cfg.update(n_timesteps=768, n_envs=4, n_steps=192, batch_size=256, n_epochs=1)
    cfg["env_kwargs"]["duration"] = 8.0
    hyper = tmp_path / "ppo.yml"
    hyper.write_text(yaml.safe_dump({"PredPDTeleop-Case2.2-v0": {"residual_master_engine": cfg}}))
    argv = ["--study", "force_reflection", "--seeds", "0", "1", "--episodes", "2",
            "--pybullet-episodes", "1", "--duration", "8.0", "--models-dir",
            str(tmp_path / "models"), "--log-dir", str(tmp_path / "logs"), "--out-dir",
            str(tmp_path / "out"), "--no-readme", "--classics", "pd", "--classic-episodes",
            "1", "--classic-pybullet-episodes", "1", "--hyperparams", str(hyper)]  # fmt: skip
    out = study.main(argv)
    for seed in (0, 1):
        name = f"force_reflection_ppo_seed{seed}"
        card = json.loads((tmp_path / "models" / f"{name}.json").read_text())
        assert card["seed"] == seed and card["n_envs"] == 4 and "command" in card
        assert (tmp_path / "models" / f"{name}.zip").exists()
        curve = (tmp_path / "models" / f"{name}_curve.csv").read_text().splitlines()
        assert curve[0] == "kind,timesteps,mean_return" and len(curve) > 1
    rows = out["rows"]
    profiles = study.STUDIES["force_reflection"].profiles
    # reference and two models on every profile (twin), and on the trained one (PyBullet);
    # the classic (PD) on the first seed of each, through the reference's own evaluation
    assert len(rows) == 3 * 2 * len(profiles) + 3 * 1 + 1 * (len(profiles) + 1)
    assert {r["backend"] for r in rows} == {"numpy", "pybullet"}
    for label in profiles:
        ref = {r["seed"] for r in rows if r["profile"] == label and r["model"] == "reference"}
        assert ref == {1000, 1001}
        pd = [r for r in rows if r["profile"] == label and r["model"] == "classic:pd"]
        assert [(r["seed"], r["backend"], r["controller"]) for r in pd if r["backend"] == "numpy"
                ] == [(1000, "numpy", "pd")]  # fmt: skip
    effects = [e for e in out["effects"] if e["named"] and e["backend"] == "numpy"]
    assert len(effects) == len(profiles)
    for e in effects:
        assert e["training_seeds"] == 2 and e["episodes"] == 2
        assert e["ci_low"] <= e["effect"] <= e["ci_high"] and e["effect_unit"] == "%"
        assert e["verdict"] in ("better", "worse", "no clear change")
        # the best of PD and the reference on seed 1000, and the verdict against both
        assert e["best_classic"] in ("pd", "predictive_pd", "none finished")
        assert e["against_classics"] in study.AGAINST or e["against_classics"].startswith(
            "undecided"
        )
    assert "Against the classics" in (tmp_path / "out" / "study.md").read_text()
    for name in ("study.csv", "study_runs.csv", "study.md", "study_curves.png"):
        assert (tmp_path / "out" / name).exists(), name
    # the report rebuilt from the episode CSV gives the same effects
    again = study.main([*argv, "--report-only"])["effects"]
    assert [e["verdict"] for e in again] == [e["verdict"] for e in out["effects"]]
    for key in ("best_classic", "against_classics"):
        assert [e.get(key) for e in again] == [e.get(key) for e in out["effects"]]
    np.testing.assert_allclose([e["effect"] for e in again], [e["effect"] for e in out["effects"]],
                               rtol=1e-5)  # fmt: skip
    # the models are found: the second run does not train (its log dir stays empty)
    study.main([*argv[:-2], "--log-dir", str(tmp_path / "logs2"), "--study", "force_reflection"])
    assert not (tmp_path / "logs2").exists()
    # --merge: the gated study (the same models, no training) added beside the first one,
    # whose episodes stay as they were, byte for byte
    runs = tmp_path / "out" / "study_runs.csv"
    before = runs.read_text().splitlines()
    merged = study.main([*argv[:-2], "--study", "force_reflection_gated", "--merge"])
    assert {r["study"] for r in merged["rows"]} == {"force_reflection", "force_reflection_gated"}
    after = runs.read_text().splitlines()
    assert after[: len(before)] == before and len(after) == 2 * len(before) - 1
    assert all(r["model"].endswith("+gate") for r in merged["rows"]
               if r["study"] == "force_reflection_gated"
               and study.is_policy(r["model"]))  # fmt: skip
    assert "--merge" in (tmp_path / "out" / "study.md").read_text()
    # --classics-only: the models' and the reference's episodes kept, the classics' again
    kept = [r for r in merged["rows"] if not study.is_classic(r["model"])]
    only = study.main([*argv[:-2], "--classics-only", "--classics", "wave"])
    again = [r for r in only["rows"] if not study.is_classic(r["model"])]
    ids = ("study", "profile", "backend", "model", "seed")
    assert [tuple(r[k] for k in ids) for r in again] == [tuple(r[k] for k in ids) for r in kept]
    np.testing.assert_allclose([r["rms_force_error_contact"] for r in again],
                               [r["rms_force_error_contact"] for r in kept], rtol=1e-9)  # fmt: skip
    # (only the named study's: the gated one keeps its PD episodes)
    assert {(r["study"], r["model"]) for r in only["rows"] if study.is_classic(r["model"])} == {
        ("force_reflection", "classic:wave"),
        ("force_reflection_gated", "classic:pd"),
    }


def _run(seed, value, stable=True, model="m0", **kw):
    return {"model": model, "seed": seed, "stable": stable, "x": value, **kw}


def test_best_classic_paired_comparison_and_verdict_against_the_classics():
    """The best classic is the lowest mean over its finished runs (a classic unstable in every
    run is out, the reference counts as predictive PD on the classics' seeds); a learned
    policy is compared over the runs that both finished, and the verdict reads from both."""
    from baselines import study

    ref = [_run(s, 4.0 + 0.1 * (s % 3), model="reference") for s in range(10)]
    pd = [_run(s, 0.10 + 0.01 * s, model="classic:pd") for s in range(3)]
    wave = [_run(s, 0.01, stable=False, model="classic:wave") for s in range(3)]
    tdpa = [_run(s, 0.2 + 0.01 * s, model="classic:tdpa") for s in range(3)]
    learned = [_run(s, 0.18 + 0.001 * m + 0.002 * s, model=f"m{m}") for m in range(3)
               for s in range(10)]  # fmt: skip
    sel = ref + pd + wave + tdpa + learned
    best = study.best_classic(sel, "x")
    assert best["name"] == "pd" and best["score"] == pytest.approx(0.11)
    assert (best["stable"], best["runs"]) == (3, 3)
    # the reference alone: predictive PD on the classics' seeds (0-2)
    slow = [_run(s, 9.0, model="classic:wave") for s in range(3)]
    only_ref = study.best_classic(ref + slow, "x")
    assert only_ref["name"] == "predictive_pd" and only_ref["runs"] == 3
    assert only_ref["score"] == pytest.approx(np.mean([4.0, 4.1, 4.2]))
    assert study.best_classic(ref + wave, "x")["name"] == "predictive_pd"
    assert study.best_classic(ref, "x") is None
    vs_ref = study.paired(sel, ref, "x")
    assert vs_ref["n"] == 30 and vs_ref["verdict"] == "better" and vs_ref["high"] < 0
    vs_pd = study.paired(sel, pd, "x")
    assert vs_pd["n"] == 9 and vs_pd["verdict"] == "worse" and vs_pd["low"] > 0
    # runs that did not both finish are left out: learned unstable on seed 1, pd on seed 2
    sel2 = [{**r, "stable": r["seed"] != 1} if r["model"] == "m0" else r for r in sel]
    sel2 = [{**r, "stable": False} if r["model"] == "classic:pd" and r["seed"] == 2 else r
            for r in sel2]  # fmt: skip
    pd2 = [r for r in sel2 if r["model"] == "classic:pd"]
    assert study.paired(sel2, pd2, "x")["n"] == 3 * 2 - 1
    toy = study.Study(key="s", title="", env_id="", config="", scenario="", metric="x",
                      others=())  # fmt: skip
    got = study._classic_columns(toy, sel, "x")
    assert got["best_classic"] == "pd" and got["vs_best_classic_n"] == 9
    assert got["against_classics"] == "beats the reference only"
    assert got["policy_finished_mean"] == pytest.approx(np.mean([r["x"] for r in learned]))
    assert study.against_classics("better", "better") == "beats every classic"
    assert study.against_classics("better", "no clear change") == "beats the reference only"
    assert study.against_classics("worse", "worse") == "neither"
    assert study.against_classics("no clear change", "better") == "neither"
    assert study.against_classics("n/a", "worse").startswith("undecided: no interval against t")
    assert study.against_classics("better", "n/a").endswith("the best classic")


def _shipped(name: str) -> Path:
    path = ROOT / "baselines" / "results" / name
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    return path


def test_shipped_study_best_classic_and_verdict_recomputed_from_the_runs():
    """study.csv's best classic, its score and the verdict against the classics, recomputed
    here from study_runs.csv on their own: every classic on the same seeds, the lowest mean of
    the named metric over finished runs, the paired changes over runs both finished (a t
    interval over training seeds). NaN fails every comparison."""
    from scipy import stats as st

    from baselines import study

    runs = study.read_runs(_shipped("study_runs.csv"))
    with open(_shipped("study.csv")) as fh:
        named = [e for e in csv.DictReader(fh) if e["named"] == "True"]
    assert len(named) == sum(1 + 0 for s in study.STUDIES.values()
                             for _ in s.profiles) + len(study.STUDIES)  # fmt: skip
    names = list(study.classics())
    assert "predictive_pd" in names and "delay_free" not in names and len(names) == 7

    def below_zero(other, sel, metric):
        by = {r["seed"]: r for r in other}
        per_seed, n = [], 0
        for m in sorted({r["model"] for r in sel if study.is_policy(r["model"])}):
            pairs = [(r[metric], by[r["seed"]][metric]) for r in sel if r["model"] == m
                     and r["seed"] in by and r["stable"] and by[r["seed"]]["stable"]]  # fmt: skip
            pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
            if pairs:
                a, b = np.array(pairs).T
                n += len(pairs)
                per_seed.append(100 * (a.mean() - b.mean()) / b.mean())
        if len(per_seed) < 2:
            return None, n
        x = np.array(per_seed)
        high = x.mean() + st.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
        low = 2 * x.mean() - high
        return (high < 0, low > 0), n

    verdicts = {}
    for e in named:
        sel = [r for r in runs if (r["study"], r["profile"], r["backend"])
               == (e["study"], e["profile"], e["backend"])]  # fmt: skip
        metric = e["metric"]
        classic = [r for r in sel if study.is_classic(r["model"])]
        assert classic, f"no classic on {e['study']} / {e['profile']} / {e['backend']}"
        seeds = {r["seed"] for r in classic}
        scores, of = {}, {}
        for name in names:
            if name == "predictive_pd":
                rows = [r for r in sel if r["model"] == "reference" and r["seed"] in seeds]
            else:
                rows = [r for r in classic if r["model"] == f"classic:{name}"]
            assert sorted(r["seed"] for r in rows) == sorted(seeds), name
            done = [r[metric] for r in rows if r["stable"] and math.isfinite(r[metric])]
            if done:
                scores[name], of[name] = float(np.mean(done)), rows
        best = min(scores, key=lambda k: (scores[k], names.index(k)))
        assert e["best_classic"] == best
        assert math.isclose(float(e["best_classic_score"]), scores[best], rel_tol=1e-9)
        k, n = (int(v) for v in e["best_classic_stable"].split("/"))
        assert (k, n) == (sum(r["stable"] for r in of[best]), len(seeds))
        ref = [r for r in sel if r["model"] == "reference"]
        vs_ref, n_ref = below_zero(ref, sel, metric)
        vs_best, n_best = (vs_ref, n_ref) if best == "predictive_pd" else below_zero(
            of[best], sel, metric)  # fmt: skip
        assert int(float(e["vs_reference_n"])) == n_ref
        assert int(float(e["vs_best_classic_n"])) == n_best
        if vs_ref is None or vs_best is None:
            assert e["against_classics"].startswith("undecided"), e
            assert not (vs_ref and vs_ref[0] and vs_best and vs_best[0])
        elif vs_ref[0] and vs_best[0]:
            assert e["against_classics"] == "beats every classic"
        elif vs_ref[0]:
            assert e["against_classics"] == "beats the reference only"
        else:
            assert e["against_classics"] == "neither"
        # the learned policy's and the reference's unstable runs, counted on their own
        pol = [r for r in sel if study.is_policy(r["model"])]
        assert e["stable"] == f"{sum(r['stable'] for r in pol)}/{len(pol)}"
        assert e["reference_stable"] == f"{sum(r['stable'] for r in ref)}/{len(ref)}"
        verdicts[e["study"], e["profile"], e["backend"]] = (best, e["against_classics"])
    # issue 31: a PD scheme, not predictive PD, is the classic to beat on the force reflection
    best, word = verdicts["force_reflection", "case2 (trained)", "numpy"]
    assert best not in ("predictive_pd", "none finished") and word == "beats the reference only"


def test_shipped_study_gate_counts_the_unstable_runs_with_and_without_it():
    """The gate table's unstable runs, per study, and its paired change over the runs that
    both finished, recomputed from study_runs.csv."""
    import warnings

    from baselines import study

    runs = study.read_runs(_shipped("study_runs.csv"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no "Mean of empty slice"
        got = study.gate_rows(runs)
        for s in study.STUDIES.values():
            study.effects(s, [r for r in runs if r["study"] == s.key])
    assert {r["study"] for r in got} == {"force_reflection_gated", "lossy_gated"}
    for g in got:
        for key, who in (("gated_unstable", g["study"]), ("ungated_unstable", g["ungated"])):
            cell = [r for r in runs if study.is_policy(r["model"])
                    and (r["study"], r["profile"], r["backend"])
                    == (who, g["profile"], g["backend"])]  # fmt: skip
            assert cell and g[key] == f"{sum(not r['stable'] for r in cell)}/{len(cell)}"
        plain = {(r["training_seed"], r["seed"]): r for r in runs
                 if r["study"] == g["ungated"] and r["profile"] == g["profile"]
                 and r["backend"] == g["backend"] and study.is_policy(r["model"])}  # fmt: skip
        both = [r for r in runs if r["study"] == g["study"] and r["profile"] == g["profile"]
                and r["backend"] == g["backend"] and study.is_policy(r["model"])
                and r["stable"] and plain[(r["training_seed"], r["seed"])]["stable"]]  # fmt: skip
        assert g["n"] == len(both) > 0
    random_ = next(g for g in got if g["study"] == "force_reflection_gated"
                   and g["profile"].startswith("random"))  # fmt: skip
    assert (random_["ungated_unstable"], random_["gated_unstable"]) == ("7/50", "3/50")


def test_study_verdict_and_interval():
    from baselines import study

    mean, low, high = study.interval([-30.0, -25.0, -35.0])
    assert mean == -30.0 and low < -30.0 < high < 0.0
    # t(0.975, 2) = 4.303: half width 4.303 * 5 / sqrt(3)
    assert high - mean == pytest.approx(4.302652729911275 * 5.0 / math.sqrt(3.0))
    assert study.verdict(low, high) == "better"
    assert study.verdict(-1.0, 2.0) == "no clear change"
    assert study.verdict(0.5, 2.0) == "worse"
    assert study.verdict(math.nan, math.nan) == "n/a"


@pytest.mark.integration
def test_training_behind_vecnormalize_ships_its_statistics_in_the_card(tmp_path):
    """``normalize: true``: SB3's VecNormalize in training; the card keeps the observation
    statistics, and the loaded policy applies them (the same action as the model on the
    normalised observation)."""
    from stable_baselines3 import PPO

    from baselines.common import normalize_observation

    cfg = load_config("ppo", "PredPDTeleopReach-v0", "operator_engine")
    cfg.update(n_timesteps=256, n_envs=8, n_steps=32, batch_size=64, n_epochs=1,
               normalize=True)  # fmt: skip
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump({"PredPDTeleopReach-v0": {"operator_engine": cfg}}))
    card = train.main(
        ["--algo", "ppo", "--env", "PredPDTeleopReach-v0", "--config", "operator_engine",
         "--hyperparams", str(path), "--eval-freq", "128", "--log-dir", str(tmp_path),
         "--name", "norm", "--no-progress"]
    )  # fmt: skip
    stats = card["obs_normalization"]
    env = gym.make("PredPDTeleopReach-v0", backend="numpy", agent_dt=0.05, role="operator")
    n = env.observation_space.shape[0]
    assert len(stats["mean"]) == len(stats["var"]) == n
    assert np.any(np.asarray(stats["mean"]) != 0.0) and stats["clip_obs"] == 10.0
    obs, _ = env.reset(seed=2)
    model = PPO.load(tmp_path / "norm" / "model.zip", device="cpu")
    expected, _ = model.predict(normalize_observation(obs, stats), deterministic=True)
    np.testing.assert_array_equal(policies.load_policy(tmp_path / "norm" / "model")(obs), expected)
    raw, _ = model.predict(obs, deterministic=True)
    assert not np.array_equal(raw, expected)  # the statistics matter
    env.close()


def test_precision_reward_is_the_log_distance_of_the_masters_tip_in_both_wrappers():
    """``reward: {precision: ...}``: -w log(1 + d / s) of the observed master tip's distance
    to the target, the same number per env and on the batched engine."""
    from baselines.common import PrecisionReward, make_vec_env

    kw = {"backend": "numpy", "agent_dt": 0.05, "role": "operator", "duration": 1.0}
    env = make_env("PredPDTeleopReach-v0", kw, {"precision": {"weight": 2.0, "scale": 0.01}})
    assert isinstance(env, PrecisionReward)
    layout = env.unwrapped.obs_layout
    env.reset(seed=4)
    obs, reward, *_, info = env.step(np.array([0.3, -0.2], dtype=np.float32))
    tip = obs[[layout.index("x_m1"), layout.index("x_m2")]]
    target = obs[[layout.index("target1"), layout.index("target2")]]
    expected = -2.0 * math.log1p(float(np.linalg.norm(tip - target)) / 0.01)
    assert info["reward_terms"]["precision"] == pytest.approx(expected, rel=1e-6)
    assert reward == pytest.approx(sum(info["reward_terms"].values()), rel=1e-6)
    venv = make_vec_env("PredPDTeleopReach-v0", 2, 4, kw,
                        {"precision": {"weight": 2.0, "scale": 0.01}})  # fmt: skip
    venv.reset()
    _, vreward, _, vinfos = venv.step(np.array([[0.3, -0.2], [0.0, 0.0]], dtype=np.float32))
    assert vinfos[0]["reward_terms"]["precision"] == pytest.approx(expected, rel=1e-5)
    assert vreward[0] == pytest.approx(reward, rel=1e-5)
    with pytest.raises(ValueError, match="precision scale must be > 0"):
        make_env("PredPDTeleopReach-v0", kw, {"precision": {"scale": 0.0}})
    with pytest.raises(ValueError, match=r"x_m1"):
        make_env(ENV_ID, {"backend": "numpy"}, {"precision": {"weight": 1.0}})


def _pressed_in_lockstep(kw: dict, option: dict, steps: int):
    """The press task with the reward ``option`` per env, without it, and on the batched
    engine (2 envs, seeds 4 and 5), all driven into the wall from seed 4: yields ``(env,
    reward, info, raw reward, raw info, vector rewards, vector infos)`` each step until the
    wrapped env's episode ends; closes the envs."""
    from baselines.common import make_vec_env

    env = make_env("PredPDTeleopPress-v0", kw, option)
    plain = make_env("PredPDTeleopPress-v0", kw)
    venv = make_vec_env("PredPDTeleopPress-v0", 2, 4, kw, option)
    env.reset(seed=4)
    plain.reset(seed=4)
    venv.reset()
    push = np.array([-1.0, -1.0], dtype=np.float32)  # into the wall, far above the target
    try:
        for _ in range(steps):
            _, reward, terminated, truncated, info = env.step(push)
            _, raw, *_, raw_info = plain.step(push)
            _, vreward, _, vinfos = venv.step(np.stack([push, push]))
            yield env, reward, info, raw, raw_info, vreward, vinfos
            if terminated or truncated:
                break
    finally:
        env.close()
        plain.close()
        venv.close()


def test_task_error_cap_bounds_the_press_error_in_both_wrappers():
    """``reward: {task_error_cap: {cap, slope}}``: a step's task term ``-w e`` becomes
    ``-w (min(e, cap) + slope max(e - cap, 0))``, per env and on the batched engine alike; a
    step below the cap is unchanged; the terms still sum to the reward."""
    from baselines.common import TaskErrorCap, make_vec_env

    kw = {"backend": "numpy", "agent_dt": 0.05, "role": "operator", "duration": 4.0,
          "max_tau_op": [2.0, 1.0], "reward_weights": {"task": 5.0}}  # fmt: skip
    option = {"task_error_cap": {"cap": 1.0, "slope": 0.25}}
    errors = []
    for env, reward, info, raw, raw_info, vreward, vinfos in _pressed_in_lockstep(kw, option, 80):
        assert isinstance(env, TaskErrorCap)
        e = raw_info["task_error"]
        errors.append(e)
        assert info["task_error"] == e
        counted = min(e, 1.0) + 0.25 * max(e - 1.0, 0.0)
        assert info["reward_terms"]["task"] == pytest.approx(-5.0 * counted, rel=1e-12)
        assert reward == pytest.approx(raw + 5.0 * (e - counted), rel=1e-12)
        assert reward == pytest.approx(sum(info["reward_terms"].values()), rel=1e-12)
        assert vinfos[0]["task_error"] == pytest.approx(e, rel=1e-9)
        assert vinfos[0]["reward_terms"]["task"] == pytest.approx(-5.0 * counted, rel=1e-9)
        assert vreward[0] == pytest.approx(reward, rel=1e-5)
        for i in range(2):  # each env's own terms, which sum to its reward
            v = vinfos[i]
            c = min(v["task_error"], 1.0) + 0.25 * max(v["task_error"] - 1.0, 0.0)
            assert v["reward_terms"]["task"] == pytest.approx(-5.0 * c, rel=1e-9)
            assert vreward[i] == pytest.approx(sum(v["reward_terms"].values()), rel=1e-5)
    assert min(errors) <= 1.0 < max(errors)  # steps below and above the cap were checked
    with pytest.raises(ValueError, match="needs an operator task.*'residual'"):
        make_env(ENV_ID, {"backend": "numpy"}, option)
    with pytest.raises(ValueError, match="needs an operator task"):
        make_vec_env(ENV_ID, 2, 0, {"backend": "numpy"}, option)
    for bad, match in (({"cap": 0.0}, "cap must be > 0, actual value: 0.0"),
                       ({"cap": "1"}, "cap must be a finite number, actual value: '1'"),
                       ({"cap": 1.0, "slope": -1}, "slope must be >= 0, actual value: -1"),
                       ({"knee": 1.0}, "takes cap and slope")):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            make_env("PredPDTeleopPress-v0", kw, {"task_error_cap": bad})


def test_task_precision_is_the_log_of_the_steps_task_error_in_both_wrappers():
    """``reward: {task_precision: {weight, scale}}`` adds ``-w log(1 + e / s)`` of the step's
    task error, per env and on the batched engine alike (no contact: ``e = 1``)."""
    from baselines.common import TaskPrecision

    kw = {"backend": "numpy", "agent_dt": 0.05, "role": "operator", "duration": 2.0,
          "max_tau_op": [2.0, 1.0]}  # fmt: skip
    option = {"task_precision": {"weight": 2.0, "scale": 0.1}}
    errors = set()
    for env, reward, info, raw, raw_info, vreward, vinfos in _pressed_in_lockstep(kw, option, 40):
        assert isinstance(env, TaskPrecision)
        term = -2.0 * math.log1p(raw_info["task_error"] / 0.1)
        errors.add(round(raw_info["task_error"], 6))
        assert info["reward_terms"]["task_precision"] == pytest.approx(term, rel=1e-12)
        assert reward == pytest.approx(raw + term, rel=1e-12)
        assert vinfos[0]["reward_terms"]["task_precision"] == pytest.approx(term, rel=1e-6)
        assert vreward[0] == pytest.approx(reward, rel=1e-5)
        for i in range(2):
            v = vinfos[i]
            own = -2.0 * math.log1p(v["task_error"] / 0.1)
            assert v["reward_terms"]["task_precision"] == pytest.approx(own, rel=1e-6)
            assert vreward[i] == pytest.approx(sum(v["reward_terms"].values()), rel=1e-5)
    assert 1.0 in errors and len(errors) > 2  # steps off the wall and in contact
    with pytest.raises(ValueError, match="task_precision scale must be > 0"):
        make_env("PredPDTeleopPress-v0", kw, {"task_precision": {"scale": 0}})


def test_linear_learning_rate_schedule():
    """``learning_rate: lin_X`` decays from X to 0 over training (SB3 passes the fraction
    left); a number stays a number; anything else is refused by value."""
    schedule = train.learning_rate("lin_0.001")
    assert schedule(1.0) == 0.001 and schedule(0.25) == pytest.approx(0.00025) and schedule(0) == 0
    assert train.learning_rate(3e-4) == 3e-4
    for bad in ("lin_x", "lin_-1", "fast", 0, True):
        with pytest.raises(ValueError, match="learning_rate"):
            train.learning_rate(bad)


@pytest.mark.integration
@pytest.mark.filterwarnings("error:Mean of empty slice:RuntimeWarning")  # (NaN metrics: no warning)
def test_offline_records_a_minari_dataset_clones_it_and_evaluates_the_clone(tmp_path):
    """``python -m baselines.offline`` at a tiny size: the dataset's actions are the slave
    half's own torque over max_torque (its infos say so, tick by tick), BC trains on it, and
    the clone runs in the controller role beside the reference on the same seeds."""
    minari = pytest.importorskip("minari")
    from baselines import offline

    argv = ["--duration", "1.0", "--episodes", "2", "--epochs", "2", "--eval-episodes", "1",
            "--pybullet-episodes", "1", "--data-dir", str(tmp_path / "data"),
            "--models-dir", str(tmp_path / "models"),
            "--out-dir", str(tmp_path / "out")]  # fmt: skip
    out = offline.main(argv)  # DART by default
    plain = offline.main(argv[:-6] + ["--data-dir", str(tmp_path / "data"), "--perturb", "0",
                                      "--stage", "record"])  # fmt: skip
    dataset = minari.load_dataset("teleop_gym/case1_1-predictive_pd-slave-dart-v0")
    assert dataset.total_episodes == 2 and dataset.total_steps == 2 * 1000
    episode = next(dataset.iterate_episodes())
    assert episode.observations.shape == (1001, 28) and episode.actions.shape == (1000, 2)
    # the labels are the reference's own torque, without the perturbation it was run under
    np.testing.assert_allclose(episode.actions * np.array([10.0, 5.0]),
                               episode.infos["tau_s_ref"][1:], rtol=1e-6, atol=1e-6)  # fmt: skip
    assert np.abs(episode.actions).max() <= 1.0 and np.abs(episode.actions).max() > 0.0
    # the recording ran the perturbation through a residual bounded at PERTURB_BOUND stds
    assert dataset.spec.env_spec.kwargs["max_residual"] == pytest.approx([0.8, 0.4])
    np.testing.assert_allclose(offline.recorded_perturbation(dataset), [0.2, 0.1])
    # the same seed unperturbed: the slave went elsewhere (rad), the master did not move first
    reference = next(plain["dataset"].iterate_episodes())
    assert plain["dataset"].spec.dataset_id == "teleop_gym/case1_1-predictive_pd-slave-v0"
    moved = np.abs(episode.observations[:, :2] - reference.observations[:, :2]).max()
    assert moved > 1e-3 and np.array_equal(episode.observations[0], reference.observations[0])
    assert offline.recorded_perturbation(plain["dataset"]) is None
    with pytest.raises(ValueError, match="recorded with perturbation std None"):
        offline.main(argv[:-6] + ["--data-dir", str(tmp_path / "data"), "--stage", "train",
                                  "--dataset-id", plain["dataset"].spec.dataset_id])  # fmt: skip
    card = out["card"]
    assert card["perturb"] == [0.2, 0.1] and card["perturb_time"] == 0.2
    assert card["samples"] == 1000 and card["validation_episodes"] == 1
    assert math.isfinite(card["final_validation_mse"])
    rows = out["rows"]
    assert [(r["backend"], r["controller"]) for r in rows] == [
        ("numpy", "predictive_pd"), ("numpy", "bc(predictive_pd)"),
        ("pybullet", "predictive_pd"), ("pybullet", "bc(predictive_pd)")]  # fmt: skip
    assert all(r["seed"] == 1000 for r in rows)
    report = (tmp_path / "out" / "offline.md").read_text()
    assert report.count("| numpy |") == report.count("| pybullet |") == 4


def test_dart_perturbation_is_a_seeded_bounded_ou_process():
    """The recording's perturbation: an Ornstein-Uhlenbeck torque with the asked std per joint
    and correlation time, the same for the same seed, bounded at PERTURB_BOUND stds (the
    residual's action scale, so the action lies in [-1, 1]); a bad --perturb is refused."""
    from baselines import offline

    std = np.array([0.2, 0.1])
    p = offline.Perturbation(std, tau=0.2)
    p.reset(7)
    x = np.array([p.step() for _ in range(200_000)]) * offline.PERTURB_BOUND * std
    assert np.abs(x / (offline.PERTURB_BOUND * std)).max() <= 1.0
    np.testing.assert_allclose(x.std(axis=0), std, rtol=0.1)
    lag = round(0.2 / 0.001)  # the autocorrelation at one correlation time is 1/e
    corr = [np.corrcoef(x[:-lag, j], x[lag:, j])[0, 1] for j in range(2)]
    np.testing.assert_allclose(corr, math.exp(-1.0), atol=0.1)
    q = offline.Perturbation(std, tau=0.2)
    q.reset(7)
    p.reset(7)
    assert all(np.array_equal(p.step(), q.step()) for _ in range(100))
    parser = offline._parser()
    for bad in (["-1"], ["0.1", "0.1", "0.1"], ["nan"], ["0.2", "0"]):
        with pytest.raises(ValueError, match="--perturb must be"):
            offline.perturbation_std(parser.parse_args(["--perturb", *bad]))
    assert offline.perturbation_std(parser.parse_args(["--perturb", "0"])) is None
    # each perturbation has its own dataset (and clone): the default, none, another size
    runs = ([], ["--perturb", "0"], ["--perturb", "0.02", "0.01"], ["--perturb-time", "0.05"])
    ids = [offline._dataset_id(parser.parse_args(a)) for a in runs]
    assert ids == ["teleop_gym/case1_1-predictive_pd-slave-dart-v0",
                   "teleop_gym/case1_1-predictive_pd-slave-v0",
                   "teleop_gym/case1_1-predictive_pd-slave-dart20_10mNm_200ms-v0",
                   "teleop_gym/case1_1-predictive_pd-slave-dart200_100mNm_50ms-v0"]  # fmt: skip
    assert all(re.fullmatch(r"teleop_gym/[-_\w]+-v0", i) for i in ids)  # Minari's charset


def test_the_reference_torque_in_info_excludes_the_residual():
    """What DART's labels rest on: ``info["tau_s_ref"]`` is the slave half's own torque, the
    residual added after it. From the same state a large residual and none give the same
    ``tau_s_ref`` at the first step, and different states after it."""
    kw = dict(scenario="case1.1", side="slave", backend="numpy", agent_dt=0.001,
              operator_noise=0.1, role="residual")  # fmt: skip
    a, b = gym.make("PredPDTeleop-v0", **kw), gym.make("PredPDTeleop-v0", **kw)
    a.reset(seed=3)
    b.reset(seed=3)
    _, _, _, _, ia = a.step(np.zeros(2, dtype=np.float32))
    ob, _, _, _, ib = b.step(np.ones(2, dtype=np.float32))
    np.testing.assert_array_equal(ia["tau_s_ref"], ib["tau_s_ref"])
    oa, *_ = a.step(np.zeros(2, dtype=np.float32))
    ob, *_ = b.step(np.zeros(2, dtype=np.float32))
    assert not np.array_equal(oa[:4], ob[:4])  # the residual acted on the slave
    a.close()
    b.close()


def test_the_reference_torque_replayed_in_the_controller_role_reproduces_the_reference():
    """What the offline dataset calls the action: the slave half's own torque over
    max_torque. Fed back through the ``controller`` role it reproduces the reference run
    tick by tick (to the float32 rounding of the action), so a clone of it is a controller."""
    kw = dict(scenario="case1.1", side="slave", backend="numpy", agent_dt=0.001,
              operator_noise=0.1, duration=1.5, max_episode_steps=policies.NO_LIMIT)  # fmt: skip
    ref = gym.make("PredPDTeleop-v0", role="residual", **kw)
    ctl = gym.make("PredPDTeleop-v0", role="controller", **kw)
    o_ref, _ = ref.reset(seed=5)
    o_ctl, _ = ctl.reset(seed=5)
    scale = ctl.unwrapped.scales
    moved = 0.0
    for _ in range(1500):
        o_ref, _, _, trunc, info = ref.step(np.zeros(2, dtype=np.float32))
        o_ctl, *_ = ctl.step((info["tau_s_ref"] / scale).astype(np.float32))
        np.testing.assert_allclose(o_ctl, o_ref, rtol=0, atol=1e-5)
        moved = max(moved, float(np.abs(o_ref[:2]).max()))
        if trunc:
            break
    assert trunc and moved > 0.1  # a whole episode, the slave driven well away from rest
    ref.close()
    ctl.close()


def test_hand_on_master_gate():
    """The gated residual is the policy's action while the master's measured operator torque
    is nonzero and exactly zero once it is 0 (the release); a slave-side view is refused."""
    env = gym.make("PredPDTeleop-Case2.2-v0", role="residual", side="master", backend="numpy")
    layout = env.unwrapped.obs_layout
    gated = policies.hand_on_master(lambda obs: np.array([0.5, -0.25]), layout, "master")
    obs = np.ones(len(layout), dtype=np.float32)
    assert gated(obs).tolist() == [0.5, -0.25]
    obs[layout.index("tau_ext2")] = 0.0  # one joint's torque at 0 is not a release
    assert gated(obs).tolist() == [0.5, -0.25]
    obs[layout.index("tau_ext1")] = 0.0
    assert gated(obs).tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="master-side residual"):
        policies.hand_on_master(gated, layout, "slave")  # the slave's tau_ext is the wall's
    env.close()
    # the gate's premise: the master's measured operator torque is exactly 0 from the
    # release (34 s in case 2.2) on, and never both joints at 0 before it (noise 0.1 N m)
    from baselines.common import rollout

    kwargs = dict(role="residual", side="master", backend="numpy", agent_dt=0.05)
    env = gym.make("PredPDTeleop-Case2.2-v0", **kwargs, operator_noise=0.1, duration=36.0,
                   max_episode_steps=10**6)  # fmt: skip
    series = rollout(env, lambda obs: np.zeros(2), 1000)
    env.close()
    t, tau_op = series["t"], series["tau_op"]
    assert (tau_op[t > 34.0] == 0.0).all() and (tau_op[t < 34.0] != 0.0).any(axis=1).all()


def test_issue_test_of_a_residual():
    """Issue 15's test: the named metric >= 20 % better with its interval below 0, no other
    interval above +10 % (or above the near-0 level where the change is in the unit)."""
    from baselines import study

    def row(metric, effect, low, high, unit="%", named=False):
        return {"study": "s", "profile": "p", "backend": "numpy", "metric": metric,
                "named": named, "effect": effect, "ci_low": low, "ci_high": high,
                "effect_unit": unit}  # fmt: skip

    named = row("rms_force_error_contact", -95.0, -96.0, -94.0, named=True)
    ok = [named, row("rms_coordination_error", 5.0, -2.0, 9.9),
          row("final_coordination_error", 1e-5, 5e-6, 2e-5, unit="rad")]  # fmt: skip
    assert study.issue_test(ok)[0]["test"] == "met"
    worse = [named, row("final_coordination_error", 0.1, 0.08, 0.11, unit="rad")]
    assert study.issue_test(worse)[0]["test"].startswith("not met: final_coordination_error")
    small = [row("rms_delay_free_deviation", -8.0, -9.0, -7.0, named=True)]
    assert study.issue_test(small)[0]["test"].startswith("not met: rms_delay_free_deviation")
    wide = [row("rms_delay_free_deviation", -30.0, -60.0, 1.0, named=True)]
    assert study.issue_test(wide)[0]["test"].startswith("not met")
    nan = [named, row("final_coordination_error", math.nan, math.nan, math.nan, unit="rad")]
    assert study.issue_test(nan)[0]["test"].startswith("undecided")
    no_named = [row("rms_coordination_error", -30.0, -40.0, -20.0)]
    assert study.issue_test(no_named)[0]["test"] == "undecided: no named metric"
    in_rad = [row("final_coordination_error", -1e-4, -2e-4, -5e-5, unit="rad", named=True)]
    assert study.issue_test(in_rad)[0]["test"].startswith("undecided: no interval in %")
    unstable = [{**r, "stable": "47/50", "reference_stable": "8/10"} for r in ok]
    assert study.issue_test(unstable)[0]["test"] == (
        "undecided: 47 of 50 runs with the residual stable; 8 of 10 runs of the reference alone"
        " stable"
    )
