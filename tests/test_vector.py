# The vector env over the batched engine: N single envs, step by step; its checks and adapter.
"""gym.make_vec(..., vectorization_mode="vector_entry_point") against N single numpy envs
with seeds s + i; Gymnasium's env checker on one engine env; autoreset; bad input; an unstable
env terminating alone; domain randomisation; and SB3's PPO on the VecEnv adapter."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import teleop_gym  # noqa: F401  (registers the ids)
from teleop_gym.vector import EngineEnv, TeleopVectorEnv


def _compare(env_id: str, n: int, steps: int, seed: int = 5, **kw) -> int:
    """Step a vector env and n single envs with the same random actions; returns resets."""
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(env_id, backend="numpy", **kw).unwrapped for _ in range(n)]
    rng = np.random.default_rng(0)
    obs, _ = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        np.testing.assert_allclose(obs[i], env.reset(seed=seed + i)[0], rtol=0, atol=1e-9)
    done = np.zeros(n, dtype=bool)
    resets = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 2))
        obs, reward, terminated, truncated, vinfo = venv.step(a)
        assert venv.observation_space.contains(obs)
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: the vector env restarts this env now
                o, r, t, tr = env.reset()[0], 0.0, False, False
                resets += 1
            else:
                o, r, t, tr, info = env.step(a[i])
                for key in ("delay_forward", "delay_backward", "rms_coordination_error"):
                    assert abs(vinfo[key][i] - info[key]) <= 1e-9, key
            np.testing.assert_allclose(obs[i], o, rtol=0, atol=1e-9)
            assert abs(reward[i] - r) <= 1e-9
            assert (terminated[i], truncated[i]) == (t, tr)
            done[i] = t or tr
    venv.close()
    return resets


@pytest.mark.parametrize(
    ("env_id", "steps", "kw"),
    [
        ("PredPDTeleop-v0", 300, {}),
        ("PredPDTeleop-v0", 300, {"side": "master", "controller": "wave"}),
        ("PredPDTeleopContact-v0", 600, {"role": "controller", "max_torque": (3.0, 1.0)}),
        ("PredPDTeleopPress-v0", 300, {"controller": "pd", "operator_noise": 0.2}),
        ("PredPDTeleopPress-v0", 300, {"reward_weights": {"approach": 2.0}}),
        # a task-space operator: its tip force through J_m(q_m)^T at every tick
        ("PredPDTeleopPress-v0", 300, {"operator_space": "task", "max_force_op": (4.0, 2.0)}),
        # the classics (docs/design.md section 16), each side's view of each: observation
        # layouts differ per scheme (the Smith master receives 7 numbers, its slave 4)
        ("PredPDTeleopContact-v0", 150, {"controller": "pd_damping", "side": "master"}),
        (
            "PredPDTeleopContact-v0",
            150,
            {"controller": "tdpa", "delay": {"delay": 0.3, "loss": 0.3}},
        ),
        ("PredPDTeleop-v0", 150, {"controller": "smith", "side": "master"}),
        ("PredPDTeleop-v0", 150, {"controller": "smith"}),
        (
            "PredPDTeleopContact-v0",
            150,
            {"controller": "wave_matched", "delay": {"delay": "case1", "loss": 0.2}},
        ),
        # loss and jitter both drawing: the envs of one config share the objects the engine
        # resets and packs, each keeping its own variate streams
        ("PredPDTeleop-v0", 150, {"delay": {"delay": 0.1, "loss": 0.2, "jitter": 0.003}}),
    ],
)
def test_each_env_of_the_vector_env_is_the_single_env_with_seed_s_plus_i(env_id, steps, kw):
    _compare(env_id, 3, steps, **kw)


def test_autoreset_and_task_targets_follow_the_single_env() -> None:
    """Reach episodes of 2 s (200 steps): over 650 steps each env ends three times and is reset
    on the next step from its own generator (new target), as a single env reset without seed."""
    assert _compare("PredPDTeleopReach-v0", 2, 650, duration=2.0) == 6


def test_the_engine_env_passes_gymnasiums_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    env = EngineEnv(scenario="case1.2", duration=1.0)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    single = gym.make("PredPDTeleopContact-v0", backend="numpy", duration=1.0).unwrapped
    np.testing.assert_allclose(obs, single.reset(seed=3)[0], atol=1e-9)


def test_bad_input_names_the_value() -> None:
    venv = TeleopVectorEnv(3, duration=1.0)
    venv.reset(seed=0)
    for bad, words in (
        (np.zeros((2, 2)), r"shape \(3, 2\)"),
        (np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0]]), r"finite.*env\(s\) \[1\]"),
        (np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 3.0]]), r"\[-1, 1\].*env\(s\) \[2\]"),
    ):
        with pytest.raises(ValueError, match=words):
            venv.step(bad)
    with pytest.raises(ValueError, match="unknown keyword.*'wal_stiffness'"):
        TeleopVectorEnv(2, wal_stiffness=1.0)
    with pytest.raises(ValueError, match="backend must be 'numpy'"):
        TeleopVectorEnv(2, backend="pybullet")
    with pytest.raises(ValueError, match="num_envs"):
        TeleopVectorEnv(0)
    with pytest.raises(ValueError, match="per-env path"):
        TeleopVectorEnv(2, faults=[{"type": "outage", "t_start": 0.1, "duration": 0.1}]).reset()
    with pytest.raises(ValueError, match="mass_scale_range"):
        TeleopVectorEnv(2, mass_scale_range=(1.2, 0.8))
    with pytest.raises(ValueError, match="free-motion"):
        TeleopVectorEnv(2, scenario="case1.2", operator_amplitude_range=(0.5, 1.5))
    for seed in (1.5, [0, 1], "3"):
        with pytest.raises(ValueError, match="seed must be"):
            venv.reset(seed=seed)
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": [True, False]})
    with pytest.raises(ValueError, match="reach and press"):
        venv.reset(options={"target": [0.3, 0.2]})
    with pytest.raises(ValueError, match="stability_bound"):
        TeleopVectorEnv(2, stability_bound=-1.0)


def test_an_unstable_env_terminates_alone_with_its_reason() -> None:
    venv = TeleopVectorEnv(3, role="controller", max_torque=(3000.0, 3000.0), duration=2.0)
    venv.reset(seed=0)
    a = np.zeros((3, 2))
    a[1] = 1.0
    for _ in range(50):
        _, _, terminated, truncated, info = venv.step(a)
        if terminated.any():
            break
    assert terminated.tolist() == [False, True, False]
    assert info["_termination_reason"].tolist() == [False, True, False]
    assert info["termination_reason"][1].startswith("unstable")
    single = gym.make(
        "PredPDTeleopContact-v0",
        scenario="case1.1",
        backend="numpy",
        role="controller",
        max_torque=(3000.0, 3000.0),
        duration=2.0,
    ).unwrapped
    single.reset(seed=1)
    while True:
        *_, t, _, sinfo = single.step(np.ones(2))
        if t:
            break
    assert sinfo["termination_reason"] == info["termination_reason"][1]
    # the step that ends it: the same reward (the tick that crossed the bound counts, empty)
    assert (
        abs(sinfo["reward_terms"]["coordination"] - info["reward_terms"]["coordination"][1]) <= 1e-9
    )
    obs, reward, terminated, truncated, _ = venv.step(np.zeros((3, 2)))  # env 1 restarts
    assert not terminated.any() and reward[1] == 0.0 and np.isfinite(obs).all()


def test_domain_randomisation_draws_each_env_and_episode_from_its_seed() -> None:
    kw = dict(delay_choices=[0.05, "case1", {"type": "random", "t_max": 0.5, "rate_max": 0.4}],
              wall_stiffness_range=(2000.0, 8000.0), mass_scale_range=(0.8, 1.25),
              operator_noise_range=(0.0, 0.3), operator_amplitude_range=(0.5, 1.5),
              duration=0.5)  # fmt: skip
    a, b = TeleopVectorEnv(8, **kw), TeleopVectorEnv(8, **kw)
    a.reset(seed=4)
    b.reset(seed=4)
    configs = a.engine.configs
    assert len({c.wall_stiffness for c in configs}) == 8
    assert all(2000.0 <= c.wall_stiffness <= 8000.0 for c in configs)
    assert len({repr(c.delay) for c in configs}) > 1
    assert [c.wall_stiffness for c in configs] == [c.wall_stiffness for c in b.engine.configs]
    for _ in range(60):
        act = np.full((8, 2), 0.1)
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
    # what was drawn is what the kernel runs: the true slave's inertias, the noise, the wall
    from teleop_gym.kernels import loop as L

    for e, c in enumerate(configs):
        pf = a.engine.PF[e]
        np.testing.assert_array_equal(pf[L.P_THETA_S : L.P_THETA_S + 3], c.slave_params.theta)
        assert 0.5 <= c.operator_kwargs["amplitude_scale"] <= 1.5
        k, b, dt = c.wall_stiffness, c.wall_damping, c.dt  # Bullet's erp and cfm of this wall
        assert pf[L.P_CONTACT] == pytest.approx(k * dt / (k * dt + b), rel=1e-15)
        assert pf[L.P_CONTACT + 1] == pytest.approx(1.0 / ((k * dt + b) * dt), rel=1e-15)
        noise = c.operator_kwargs["noise_std"] * np.sqrt(2.0 / 16)
        np.testing.assert_allclose(pf[L.P_OP + L._op.OPF_NGAIN :][:2], [noise, noise])


def test_ppo_trains_on_the_sb3_adapter_saves_and_reloads(tmp_path) -> None:
    pytest.importorskip("stable_baselines3", reason="needs the rl extra")
    from stable_baselines3 import PPO

    from teleop_gym.sb3 import SB3VecEnv

    venv = SB3VecEnv(16, seed=0, duration=0.3, operator_noise=0.1)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=128, n_epochs=1, device="cpu", seed=0)
    model.learn(1024)  # 2 rollouts, each crossing an episode end (30 steps)
    model.save(tmp_path / "ppo")
    again = PPO.load(tmp_path / "ppo", device="cpu")
    obs = venv.reset()
    action, _ = again.predict(obs, deterministic=True)
    obs, reward, done, infos = venv.step(action)
    assert obs.shape == (16, len(venv.venv.obs_layout)) and np.isfinite(reward).all()


def test_sb3_adapter_takes_both_halves_actions() -> None:
    """Over the two-agent vector env (both halves act: actions (N, 4)) the SB3 adapter steps
    with 4-wide actions and gives what the vector env itself gives for them."""
    pytest.importorskip("stable_baselines3", reason="needs the rl extra")
    from teleop_gym.multiagent import _both_sides_class
    from teleop_gym.sb3 import SB3VecEnv

    keywords = dict(role="residual", duration=0.2, operator_noise=0.1)
    venv = SB3VecEnv(_both_sides_class()(3, **keywords), seed=4)
    ref = _both_sides_class()(3, **keywords)
    assert venv.action_space.shape == (4,)
    obs, (ref_obs, _) = venv.reset(), ref.reset(seed=4)
    np.testing.assert_array_equal(obs, ref_obs)
    actions = np.tile([0.5, -0.25, 0.75, -1.0], (3, 1))
    venv.step_async(actions)
    obs, reward, done, infos = venv.step_wait()
    ref_obs, ref_reward, *_ = ref.step(actions)
    np.testing.assert_array_equal(obs, ref_obs)
    np.testing.assert_array_equal(reward, ref_reward.astype(np.float32))
    assert not done.any() and infos[0]["reward_terms"]["action"] < 0
