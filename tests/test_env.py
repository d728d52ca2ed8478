"""The Gymnasium environment: API checks, determinism, roles, bad input, vector envs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import teleop_gym
from teleop_gym.control import Controller, Half
from teleop_gym.runner import run_scenario

FAST = {"duration": 1.0}


@pytest.mark.parametrize("env_id", teleop_gym.ENV_IDS)
def test_check_env_every_id(env_id):
    env = gym.make(env_id, **FAST)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"role": "residual", "side": "master"},
        {"role": "residual", "side": "slave"},
        {"role": "controller", "side": "slave"},
        {"role": "operator", "scenario": "reach"},
        {"controller": "pd"},
        {"controller": "wave"},
        {"controller": "delay_free", "backend": "numpy"},
    ],
)
def test_check_env_roles_gymnasium_and_sb3(kwargs):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("PredPDTeleop-v0", **FAST, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    env.close()


def test_make_without_prior_import_string():
    env = gym.make("teleop_gym:PredPDTeleop-v0", **FAST)
    assert env.spec.max_episode_steps == 3500
    env.close()


def _rollout(env, steps, seed, action_fn):
    obs, info = env.reset(seed=seed)
    out = [obs]
    rewards = []
    infos = [info]
    for i in range(steps):
        obs, r, term, trunc, info = env.step(action_fn(i))
        out.append(obs)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), infos


def test_determinism_same_seed_bit_identical():
    kwargs = {"operator_noise": 0.05, "delay": {"delay": "case2", "loss": 0.05, "jitter": 0.002}}
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (1000, 2)).astype(np.float32)
    envs = [gym.make("PredPDTeleop-v0", **kwargs) for _ in range(2)]
    results = [_rollout(e, 1000, 7, lambda i: actions[i]) for e in envs]
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    for a, b in zip(results[0][2], results[1][2], strict=True):
        assert gym.utils.env_checker.data_equivalence(a, b, exact=True)
    other = _rollout(envs[0], 200, 8, lambda i: actions[i])
    assert not np.array_equal(other[0][:200], results[0][0][:200])
    for e in envs:
        e.close()


def test_zero_residual_reproduces_reference_controller():
    env = gym.make("PredPDTeleop-v0", duration=5.0)
    obs, _ = env.reset(seed=0)
    qs = []
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        qs.append(env.unwrapped.system.plant.state().q_s.copy())
        done = term or trunc
    env.close()
    ref = run_scenario("case1.1", "predictive_pd", seed=0, duration=5.0, delay_free_partner=False)
    # the env's plant state after each 10-tick step is the runner's q_s ten ticks later
    np.testing.assert_array_equal(np.array(qs)[:-1], ref.series["q_s"][10::10])


def test_case11_coordination_after_release():
    env = gym.make("PredPDTeleop-v0")
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        done = term or trunc
    assert not term
    assert info["coordination_error"] < 1e-3  # rad, 10 s after the release at 25 s
    assert info["rms_coordination_error"] > 1e-2  # the driven phase did have an error
    env.close()


def test_reward_terms_sum_to_reward():
    env = gym.make("PredPDTeleopContact-v0", duration=8.0)
    env.reset(seed=0)
    for _ in range(700):
        _, r, term, trunc, info = env.step(np.array([0.3, -0.2], dtype=np.float32))
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        if term or trunc:
            break
    assert info["reward_terms"]["force"] < 0  # in contact by now
    env.close()


def test_bad_actions_raise_and_env_stays_usable():
    env = gym.make("PredPDTeleop-v0", **FAST)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf, 0.0], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        env.step(np.array([2.0, 0.0], dtype=np.float32))
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.all(np.isfinite(obs))
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"agent_dt": 0.0105}, "multiple of the 0.001 s control tick"),
        ({"agent_dt": -1}, "agent_dt"),
        ({"role": "pilot"}, "role must be one of"),
        ({"side": "left"}, "side must be one of"),
        ({"controller": "lqr"}, "controller must be one of"),
        ({"scenario": "case9"}, "case9"),
        ({"delay": -0.2}, "-0.2"),
        ({"wall_stiffness": 0}, "wall_stiffness"),
        ({"gains": {"Kq": 1}}, "Kq"),
        ({"reward_weights": {"speed": 1}}, "speed"),
        ({"backend": "mujoco"}, "backend"),
        ({"max_residual": (1.0, -1.0)}, "max_residual"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"slave_params": {"m9": 1.0}}, "m9"),
        ({"duration": float("nan")}, "duration"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*render_mode")  # gym.make warns before the env refuses
def test_bad_keywords_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("PredPDTeleop-v0", **kwargs)


def test_unknown_keyword_is_refused():
    with pytest.raises(TypeError, match="wall_hardness"):
        gym.make("PredPDTeleop-v0", wall_hardness=3)


def test_plant_differs_from_estimate_and_numpy_backend_matches_pybullet():
    results = []
    for backend in ("pybullet", "numpy"):
        env = gym.make("PredPDTeleop-v0", backend=backend, duration=3.0)
        env.reset(seed=0)
        for _ in range(300):
            obs, *_ = env.step(np.zeros(2, dtype=np.float32))
        results.append(obs)
        env.close()
    np.testing.assert_allclose(results[0], results[1], atol=1e-6)
    env = gym.make("PredPDTeleop-v0", slave_params={"m2": 1.2}, duration=3.0)
    env.reset(seed=0)
    for _ in range(300):
        obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert np.abs(obs - results[0]).max() > 1e-6
    env.close()


def test_user_controller_runs_in_env():
    class Spring(Half):
        packet_fields = ("q1", "q2")

        def reset(self, handshake):
            self.remote_q = handshake.q0(self.remote_side)

        def emit(self, view):
            return view.q.copy()

        def act(self, view, packet):
            if packet is not None:
                self.remote_q = packet.payload
            return 2.0 * (self.remote_q - view.q) - 0.5 * view.dq

    factory = lambda: Controller(Spring("master"), Spring("slave"), name="spring")  # noqa: E731
    env = gym.make("PredPDTeleop-v0", controller=factory, duration=2.0)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.obs_layout[6:8] == ["rx_q1", "rx_q2"]
    for _ in range(200):
        obs, r, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
    assert np.all(np.isfinite(obs))
    env.close()


def test_operator_role_reach_task_and_target_option():
    env = gym.make("PredPDTeleopReach-v0", duration=2.0)
    obs, _ = env.reset(seed=3, options={"target": [0.3, 0.2]})
    layout = env.unwrapped.obs_layout
    i = layout.index("target1")
    np.testing.assert_allclose(obs[i : i + 2], [0.3, 0.2])
    _, r, *_, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["reward_terms"]["task"] < 0
    env.close()


def test_instability_terminates_with_reason():
    env = gym.make(
        "PredPDTeleop-v0", role="controller", side="slave", max_torque=(40.0, 20.0), duration=5.0
    )
    env.reset(seed=0)
    for _ in range(500):
        obs, r, term, trunc, info = env.step(np.array([1.0, -1.0], dtype=np.float32))
        assert np.all(np.isfinite(obs))
        if term:
            break
    assert term and info["termination_reason"].startswith("unstable")
    env.close()


def test_render_rgb_array_both_backends():
    for backend in ("pybullet", "numpy"):
        env = gym.make("PredPDTeleopReach-v0", render_mode="rgb_array", backend=backend, **FAST)
        env.reset(seed=0)
        image = env.render()
        assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
        assert image.std() > 1.0  # not blank
        env.close()


def test_vector_envs_sync_and_async():
    fns = [lambda: gym.make("PredPDTeleop-v0", **FAST) for _ in range(2)]
    for cls in (gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv):
        venv = cls(fns)
        obs, _ = venv.reset(seed=[1, 2])
        for _ in range(20):
            obs, r, term, trunc, info = venv.step(np.zeros((2, 2), dtype=np.float32))
        assert obs.shape == (2, 28) and np.all(np.isfinite(obs))
        venv.close()


def test_close_twice():
    env = gym.make("PredPDTeleop-v0", **FAST)
    env.reset(seed=0)
    env.close()
    env.close()


def test_delay_free_reward_term_uses_a_twin_at_zero_delay():
    env = gym.make("PredPDTeleop-v0", reward_weights={"delay_free": 1.0}, duration=3.0)
    env.reset(seed=0)
    for _ in range(200):
        _, r, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
    assert info["reward_terms"]["delay_free"] < -1e-3  # the delayed system deviates
    twin = env.unwrapped.twin
    assert twin.channel.t_max == 0.0
    env.close()
    free = gym.make("PredPDTeleop-v0", controller="delay_free", duration=3.0)
    free.reset(seed=0)
    for _ in range(200):
        free.step(np.zeros(2, dtype=np.float32))
    q_free = free.unwrapped.system.plant.state().q_s
    env2 = gym.make("PredPDTeleop-v0", reward_weights={"delay_free": 1.0}, duration=3.0)
    env2.reset(seed=0)
    for _ in range(200):
        env2.step(np.zeros(2, dtype=np.float32))
    np.testing.assert_array_equal(env2.unwrapped.twin.plant.state().q_s, q_free)
    free.close()
    env2.close()


def test_delay_free_reward_refused_for_the_operator_role():
    with pytest.raises(ValueError, match="delay_free"):
        gym.make("PredPDTeleopReach-v0", reward_weights={"delay_free": 1.0})
