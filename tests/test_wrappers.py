# teleop_gym.wrappers on environments nobody here wrote: CartPole, Pendulum, MuJoCo if present.
"""The delay wrappers against the undelayed env, tick by tick.

* a constant ``k dt`` delay shows exactly the observation of ``k`` steps ago, and delays the
  applied action by exactly ``k`` steps; a time-varying profile (sinusoid, smooth random,
  triangle, trace) shows the observation whose stamp the channel's arrival rule
  ``j dt <= n dt - T(n dt)`` gives, computed here independently;
* loss, jitter, packet periods, the two hold rules and ``initial`` values do what the module
  docstring says; seeding is exact; ``gymnasium.utils.env_checker.check_env`` passes;
* the vector forms (``gym.make_vec(..., wrappers=[...])`` sync and async, and
  :class:`DelayedVectorEnv`) give env ``i`` what the single wrapper gives with seed ``s + i``;
* PPO (stable-baselines3, CPU) runs on delayed Pendulum with finite values.
"""

from __future__ import annotations

import functools
import math
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from teleop_gym.channel import Channel, Link
from teleop_gym.wrappers import (
    DelayedAction,
    DelayedObservation,
    DelayedRoundTrip,
    DelayedVectorEnv,
    resolve_dt,
)

CARTPOLE_DT = 0.02  # CartPole-v1's tau: it has no dt attribute
PENDULUM_DT = 0.05  # Pendulum-v1's dt attribute


def _actions(env_id: str, n: int, seed: int = 0) -> list:
    space = gym.make(env_id).action_space
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def _undelayed(env_id: str, seed: int, actions: list) -> list[np.ndarray]:
    """o_0, o_1, ... of the raw env driven by ``actions``, up to its episode's end."""
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for action in actions:
        obs, _, terminated, truncated, _ = env.step(action)
        out.append(obs)
        if terminated or truncated:
            break
    return out


def _delayed(env: gym.Env, seed: int, actions: list) -> tuple[list, list[dict]]:
    """What the agent sees (reset, then each step) and the infos, up to the episode's end."""
    obs, info = env.reset(seed=seed)
    shown, infos = [obs], [info]
    for action in actions:
        obs, _, terminated, truncated, info = env.step(action)
        shown.append(obs)
        infos.append(info)
        if terminated or truncated:
            break
    return shown, infos


# ----------------------------------------------------------------- observation delay


@pytest.mark.parametrize(("env_id", "dt"), [("CartPole-v1", CARTPOLE_DT), ("Pendulum-v1", None)])
@pytest.mark.parametrize("k", [0, 1, 3])
def test_constant_delay_shows_the_observation_of_k_steps_ago(env_id, dt, k):
    step = dt or PENDULUM_DT
    actions = _actions(env_id, 80)
    truth = _undelayed(env_id, 3, actions)
    shown, infos = _delayed(DelayedObservation(gym.make(env_id), k * step, dt=dt), 3, actions)
    assert len(shown) == len(truth) > 10
    for n, (obs, info) in enumerate(zip(shown, infos, strict=True)):
        j = max(n - k, 0)  # before the first arrival: the reset observation (stamp 0)
        np.testing.assert_array_equal(obs, truth[j])
        assert obs.dtype == truth[j].dtype
        assert info["obs_stamp"] == j
        assert info["obs_age"] == pytest.approx((n - j) * step, abs=1e-12)
        assert info["obs_arrived"] == (1 if n >= k else 0)
        assert info["channel_tick"] == n


PROFILES = {
    "sinusoid": {"type": "sinusoid", "mean": 0.2, "amplitude": 0.1, "omega": 2.0},
    "random": {"type": "random", "t_min": 0.05, "t_max": 0.35, "rate_max": 0.6},
    "triangle": {"type": "triangle", "t_min": 0.0, "t_max": 0.3, "rate_max": 0.45},
    "trace": {"type": "trace", "times": [0.0, 1.0, 2.5, 4.0], "delays": [0.3, 0.05, 0.25, 0.1]},
    "case2": "case2",
}


def _expected_stamps(profile, n_ticks: int, dt: float) -> list[int]:
    """The channel's arrival rule, computed here: the newest j with j dt <= n dt - T(n dt)."""
    stamps, newest = [], 0  # the reset observation until a packet arrives
    for n in range(n_ticks):
        horizon = n * dt - profile(n * dt) + 1e-9
        newest = max(newest, min(n, math.floor(horizon / dt + 1e-12)))
        stamps.append(newest)
    return stamps


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_time_varying_delay_follows_the_arrival_rule(name):
    actions = _actions("Pendulum-v1", 199)
    truth = _undelayed("Pendulum-v1", 11, actions)
    env = DelayedObservation(gym.make("Pendulum-v1"), PROFILES[name])
    shown, infos = _delayed(env, 11, actions)
    profile = env.channel.backward.profile  # as drawn at this reset (random: seeded)
    stamps = _expected_stamps(profile, len(shown), PENDULUM_DT)
    assert len(set(n - j for n, j in enumerate(stamps))) > 2, "the delay should vary"
    for n, (obs, info) in enumerate(zip(shown, infos, strict=True)):
        assert info["obs_stamp"] == stamps[n], n
        np.testing.assert_array_equal(obs, truth[stamps[n]])
        assert info["obs_delay"] == pytest.approx(profile(n * PENDULUM_DT))


@pytest.mark.parametrize(
    "loss", [0.3, {"type": "gilbert_elliott", "rate": 0.25, "burst": 4}], ids=["bernoulli", "ge"]
)
def test_loss_and_jitter_hold_the_newest_packet(loss):
    actions = _actions("Pendulum-v1", 199)
    truth = _undelayed("Pendulum-v1", 2, actions)
    env = DelayedObservation(gym.make("Pendulum-v1"), 0.1, loss=loss, jitter=0.07)
    shown, infos = _delayed(env, 2, actions)
    stamps = [info["obs_stamp"] for info in infos]
    assert stamps == sorted(stamps), "hold-newest never goes back in time"
    for n, (obs, info) in enumerate(zip(shown, infos, strict=True)):
        np.testing.assert_array_equal(obs, truth[info["obs_stamp"]])
        if info["obs_stamp"] > 0:  # an arrived packet is at least the profile's delay old
            assert info["obs_age"] >= 0.1 - 1e-9
        assert info["obs_sent"] == n + 1
    lost = infos[-1]["obs_lost"]
    assert 0.15 * len(shown) < lost < 0.45 * len(shown)
    assert max(info["obs_age"] for info in infos) > 0.1 + 0.07  # a loss, or jitter, shows


def test_hold_fill_delivers_the_fill_on_ticks_without_arrival():
    actions = _actions("Pendulum-v1", 120)
    truth = _undelayed("Pendulum-v1", 4, actions)
    env = DelayedObservation(gym.make("Pendulum-v1"), 0.1, loss=0.4, hold="fill", fill="zeros")
    shown, infos = _delayed(env, 4, actions)
    empty = [n for n, info in enumerate(infos) if info["obs_arrived"] == 0]
    assert empty[:2] == [0, 1]  # the first two ticks: nothing yet, the fill (no reset obs)
    for n, (obs, info) in enumerate(zip(shown, infos, strict=True)):
        if info["obs_arrived"] == 0:
            np.testing.assert_array_equal(obs, np.zeros(3, np.float32))
            assert info["obs_stamp"] == -1 and info["obs_age"] == -1.0
        else:
            assert info["obs_stamp"] == n - 2
            np.testing.assert_array_equal(obs, truth[n - 2])


def test_an_initial_value_and_stamp_are_explicit():
    initial = np.array([1.0, 0.0, 0.0], np.float32)
    env = DelayedObservation(gym.make("Pendulum-v1"), 0.15, initial=initial, stamp=True)
    assert env.observation_space.shape == (4,)
    shown, infos = _delayed(env, 0, _actions("Pendulum-v1", 6))
    for n in range(3):  # nothing arrived: the given value, stamp -1, age -1
        np.testing.assert_array_equal(shown[n], np.append(initial, -1.0).astype(np.float32))
        assert infos[n]["obs_stamp"] == -1
    assert shown[3][-1] == np.float32(0.15) and infos[3]["obs_stamp"] == 0
    assert all(env.observation_space.contains(obs) for obs in shown)


def test_packet_period_sends_every_mth_step():
    actions = _actions("Pendulum-v1", 60)
    truth = _undelayed("Pendulum-v1", 1, actions)
    env = DelayedObservation(gym.make("Pendulum-v1"), 0.05, packet_period=3 * PENDULUM_DT)
    assert env.packet_every == 3
    shown, infos = _delayed(env, 1, actions)
    for n, obs in enumerate(shown):
        j = max(3 * ((n - 1) // 3), 0)  # the newest packet tick (multiple of 3) a step ago
        np.testing.assert_array_equal(obs, truth[j])
    assert infos[-1]["obs_lost"] == 0 and infos[-1]["obs_sent"] == 21


# ----------------------------------------------------------------- action delay, round trip


def test_constant_action_delay_applies_the_action_of_k_steps_ago():
    k = 3
    actions = _actions("Pendulum-v1", 150)
    shifted = [np.zeros(1, np.float32)] * k + actions[:-k]  # zeros: Box default initial
    truth = _undelayed("Pendulum-v1", 5, shifted)
    shown, infos = _delayed(DelayedAction(gym.make("Pendulum-v1"), k * PENDULUM_DT), 5, actions)
    for obs, expected in zip(shown, truth, strict=True):
        np.testing.assert_array_equal(obs, expected)
    assert [info["action_stamp"] for info in infos[1:6]] == [-1, -1, -1, 0, 1]
    assert infos[5]["action_age"] == pytest.approx(k * PENDULUM_DT)


@pytest.mark.parametrize("hold", ["newest", "fill"])
def test_lossy_action_link_applies_what_arrived(hold):
    """The env applies the action whose stamp info reports (the fill, zeros, where none)."""
    actions = _actions("Pendulum-v1", 150)
    fill = {"fill": "zeros"} if hold == "fill" else {}
    env = DelayedAction(gym.make("Pendulum-v1"), 0.1, loss=0.3, jitter=0.04, hold=hold, **fill)
    shown, infos = _delayed(env, 6, actions)
    stamps = [info["action_stamp"] for info in infos[1:]]
    zero = np.zeros(1, np.float32)
    truth = _undelayed("Pendulum-v1", 6, [actions[j] if j >= 0 else zero for j in stamps])
    for obs, expected in zip(shown, truth, strict=True):
        np.testing.assert_array_equal(obs, expected)
    assert infos[-1]["action_lost"] > 20
    if hold == "newest":
        assert stamps == sorted(stamps)
    else:
        assert sum(j < 0 for j in stamps) > 40  # the ticks without an arrival got the fill


def test_cartpole_action_delay_needs_an_initial_action_and_then_holds_it():
    with pytest.raises(ValueError, match="initial=None"):
        DelayedAction(gym.make("CartPole-v1"), 0.04, dt=CARTPOLE_DT)
    actions = _actions("CartPole-v1", 100, seed=1)
    truth = _undelayed("CartPole-v1", 0, [1, 1] + actions[:-2])
    env = DelayedAction(gym.make("CartPole-v1"), 0.04, dt=CARTPOLE_DT, initial=1)
    shown, _ = _delayed(env, 0, actions)
    assert len(shown) == len(truth) > 5
    for obs, expected in zip(shown, truth, strict=True):
        np.testing.assert_array_equal(obs, expected)


def test_asymmetric_round_trip_delays_each_direction_by_its_own_profile():
    kf, kb = 2, 3
    actions = _actions("Pendulum-v1", 150)
    truth = _undelayed("Pendulum-v1", 8, [np.zeros(1, np.float32)] * kf + actions[:-kf])
    channel = {"forward": kf * PENDULUM_DT, "backward": kb * PENDULUM_DT}
    shown, infos = _delayed(DelayedRoundTrip(gym.make("Pendulum-v1"), channel), 8, actions)
    for n, obs in enumerate(shown):
        np.testing.assert_array_equal(obs, truth[max(n - kb, 0)])
    assert infos[10]["obs_delay"] == pytest.approx(kb * PENDULUM_DT)
    assert infos[10]["action_delay"] == pytest.approx(kf * PENDULUM_DT)


# ----------------------------------------------------------------- seeding, checker, errors

LOSSY = {
    "forward": {"delay": {"type": "random", "t_max": 0.3, "rate_max": 0.5}, "loss": 0.2},
    "backward": {"delay": "case1", "loss": {"type": "gilbert_elliott", "rate": 0.2, "burst": 3}},
    "jitter": 0.04,
}


def _trajectory(env: gym.Env, seed: int | None, actions: list) -> list:
    obs, info = env.reset(seed=seed)
    out = [(obs.tolist(), info["obs_stamp"], info["obs_lost"])]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs.tolist(), reward, info["obs_stamp"], info["action_stamp"],
                    info["obs_lost"], info["action_lost"]))  # fmt: skip
    return out


def test_seeding_is_exact():
    actions = _actions("Pendulum-v1", 120)
    env = DelayedRoundTrip(gym.make("Pendulum-v1"), LOSSY)
    first = _trajectory(env, 21, actions) + _trajectory(env, None, actions)
    again = DelayedRoundTrip(gym.make("Pendulum-v1"), LOSSY)
    assert _trajectory(again, 21, actions) + _trajectory(again, None, actions) == first
    assert _trajectory(env, 21, actions) == first[: len(actions) + 1]
    assert _trajectory(env, 22, actions) != first[: len(actions) + 1]


def _warnings_of_check(env: gym.Env) -> set[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return {str(w.message) for w in caught}


def _check(env: gym.Env, also: tuple[str, ...] = ()) -> None:
    """check_env passes, warning about nothing the raw env is not warned about (CartPole's
    infinite bounds), but the wrapper itself and ``also``."""
    raw = _warnings_of_check(gym.make(env.spec.id).unwrapped)
    new = {m for m in _warnings_of_check(env) - raw if "different from the unwrapped" not in m}
    assert all(any(a in m for a in also) for m in new), new


def test_env_checker_passes():
    _check(DelayedObservation(gym.make("CartPole-v1"), 0.06, dt=CARTPOLE_DT, loss=0.1))
    _check(DelayedAction(gym.make("Pendulum-v1"), PROFILES["sinusoid"], jitter=0.02))
    _check(
        DelayedRoundTrip(gym.make("Pendulum-v1"), LOSSY, stamp=True), ("maximum value is infinity",)
    )
    _check(DelayedAction(gym.make("CartPole-v1"), 0.04, dt=CARTPOLE_DT, hold="fill", fill=0))


def test_mujoco_env_delays_exactly():
    pytest.importorskip("mujoco", reason="mujoco is not installed: no MuJoCo env to wrap")
    actions = _actions("InvertedPendulum-v5", 60)
    truth = _undelayed("InvertedPendulum-v5", 0, actions)
    env = DelayedObservation(gym.make("InvertedPendulum-v5"), 2 * resolve_dt(gym.make(
        "InvertedPendulum-v5")))  # fmt: skip
    shown, _ = _delayed(env, 0, actions)
    for n, obs in enumerate(shown):
        np.testing.assert_array_equal(obs, truth[max(n - 2, 0)])
    _check(DelayedRoundTrip(gym.make("InvertedPendulum-v5"), 0.08))


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: DelayedObservation(gym.make("CartPole-v1"), 0.1), "pass dt="),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), -0.1), "-0.1"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), "case7"), "'case7'"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), 0.1, loss=1.5), "1.5"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), 0.1, dt=0), "dt must be > 0"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), 0.1, hold="last"), "'last'"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), hold="fill"), "fill=None"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), fill="zeros"), "hold='fill'"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), initial=[9, 9, 9]), r"\[9, 9, 9\]"),
        (lambda: DelayedObservation(gym.make("Pendulum-v1"), packet_period=0.07), "0.07"),
        (lambda: DelayedAction(gym.make("Pendulum-v1"), 0.1, initial="zeros", fill=1), "fill"),
        (lambda: DelayedObservation(gym.make("FrozenLake-v1"), dt=1.0, stamp=True), "1-D Box"),
        (lambda: DelayedRoundTrip(gym.make("Pendulum-v1"), {"forwrd": 0.1}), "'forwrd'"),
        (lambda: DelayedRoundTrip(gym.make("Pendulum-v1"), Channel(Link(0.1), Link(0.1))), "dt"),
        (lambda: DelayedObservation("CartPole-v1"), "'CartPole-v1'"),
    ],
)
def test_bad_input_is_refused_naming_the_value(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_step_before_reset_and_a_wrong_action_are_refused():
    env = DelayedAction(gym.make("Pendulum-v1"), 0.1)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(1, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actual value: array\(\[0., 0.\]"):
        env.step(np.zeros(2))


# ----------------------------------------------------------------- vector forms


def _compare_with_singles(vec, make_single, seed: int, n_steps: int, keys: tuple) -> None:
    """Env i of ``vec`` (NEXT_STEP autoreset) equals ``make_single()`` seeded ``seed + i``."""
    n = vec.num_envs
    singles = [make_single() for _ in range(n)]
    vec.action_space.seed(seed)
    obs, info = vec.reset(seed=seed)
    expected = [s.reset(seed=seed + i) for i, s in enumerate(singles)]
    done = [False] * n
    ends = 0
    for t in range(n_steps + 1):
        for i, (single_obs, single_info) in enumerate(expected):
            np.testing.assert_array_equal(obs[i], single_obs, err_msg=f"env {i}, step {t}")
            for key in keys:
                assert info[key][i] == single_info[key], (key, i, t)
        if t == n_steps:
            break
        actions = vec.action_space.sample()
        obs, reward, terminated, truncated, info = vec.step(actions)
        for i, single in enumerate(singles):
            if done[i]:  # NEXT_STEP: this step reset env i
                expected[i] = single.reset()
                assert reward[i] == 0
                done[i] = False
                continue
            single_obs, r, term, trunc, single_info = single.step(actions[i])
            expected[i] = (single_obs, single_info)
            assert (reward[i], terminated[i], truncated[i]) == (r, term, trunc), (i, t)
            done[i] = bool(term or trunc)
            ends += done[i]
    assert ends >= 1, "the run should cross an autoreset"
    vec.close()


KEYS = ("obs_stamp", "obs_age", "obs_lost", "action_stamp", "action_lost", "channel_tick")


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_with_wrappers_equals_single_envs_seeded_s_plus_i(mode):
    wrap = functools.partial(DelayedRoundTrip, channel=LOSSY)
    vec = gym.make_vec("Pendulum-v1", num_envs=3, vectorization_mode=mode, wrappers=[wrap])
    _compare_with_singles(vec, lambda: wrap(gym.make("Pendulum-v1")), 7, 205, KEYS)


def test_delayed_vector_env_equals_single_envs_seeded_s_plus_i():
    vec = DelayedVectorEnv(gym.make_vec("Pendulum-v1", 3, vectorization_mode="sync"), LOSSY)
    wrap = functools.partial(DelayedRoundTrip, channel=LOSSY)
    _compare_with_singles(vec, lambda: wrap(gym.make("Pendulum-v1")), 7, 205, KEYS)
    # CartPole's episodes end at different steps; the observation direction alone
    spec = {"delay": PROFILES["sinusoid"], "loss": 0.2}
    vec = DelayedVectorEnv(
        gym.make_vec("CartPole-v1", 4, vectorization_mode="sync"), spec,
        directions="observation", dt=CARTPOLE_DT,
    )  # fmt: skip
    wrap = functools.partial(DelayedObservation, dt=CARTPOLE_DT, **spec)
    _compare_with_singles(vec, lambda: wrap(gym.make("CartPole-v1")), 3, 120, KEYS[:3])


def test_delayed_vector_env_refuses_same_step_autoreset():
    vec = gym.make_vec("Pendulum-v1", 2, vectorization_mode="sync",
                       vector_kwargs={"autoreset_mode": "SameStep"})  # fmt: skip
    with pytest.raises(ValueError, match="SAME_STEP"):
        DelayedVectorEnv(vec, 0.1)


# ----------------------------------------------------------------- PPO smoke


@pytest.mark.integration
def test_ppo_runs_on_delayed_pendulum():
    """4096 PPO steps on Pendulum with a 0.1 s observation delay (and its age as a stamp): the
    run completes with finite losses and returns. (It is far too short to learn Pendulum; the
    returns before and after are printed, not asserted.)"""
    sb3 = pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)
    env = Monitor(DelayedObservation(gym.make("Pendulum-v1"), 0.1, stamp=True))
    model = sb3.PPO("MlpPolicy", env, n_steps=1024, batch_size=128, n_epochs=4, seed=0,
                    device="cpu", verbose=0)  # fmt: skip
    before, _ = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True)
    start = time.perf_counter()
    model.learn(total_timesteps=4096)
    seconds = time.perf_counter() - start
    after, _ = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True)
    losses = model.logger.name_to_value
    assert math.isfinite(before) and math.isfinite(after)
    assert all(math.isfinite(v) for v in losses.values()) and "train/loss" in losses
    assert all(torch.isfinite(p).all() for p in model.policy.parameters())
    print(f"PPO 4096 steps on delayed Pendulum: {seconds:.1f} s, mean return {before:.0f} -> "
          f"{after:.0f}")  # fmt: skip


def test_delayed_vector_env_on_this_projects_vector_env():
    """The batched engine's vector env (vector_entry_point) with a 3-tick observation delay:
    each env's observation is the undelayed one of 3 steps ago, exactly."""
    make = functools.partial(gym.make_vec, "teleop_gym:PredPDTeleop-v0", num_envs=2,
                             vectorization_mode="vector_entry_point")  # fmt: skip
    vec = DelayedVectorEnv(make(), 0.03, directions="observation")
    assert vec.dt == 0.01  # the env's agent_dt
    raw = make()
    shown, truth = [vec.reset(seed=3)[0]], [raw.reset(seed=3)[0]]
    rng = np.random.default_rng(0)
    for _ in range(12):
        action = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        obs, *_, info = vec.step(action)
        shown.append(obs)
        truth.append(raw.step(action)[0])
    for n, obs in enumerate(shown):
        np.testing.assert_array_equal(obs, truth[max(n - 3, 0)])
    np.testing.assert_array_equal(info["obs_stamp"], [9, 9])
    vec.close()
    raw.close()


def test_delayed_vector_env_with_disabled_autoreset_and_a_reset_mask():
    vec = gym.make_vec("CartPole-v1", 3, vectorization_mode="sync",
                       vector_kwargs={"autoreset_mode": "Disabled"})  # fmt: skip
    vec = DelayedVectorEnv(vec, {"delay": 0.06, "loss": 0.2}, directions="observation",
                           dt=CARTPOLE_DT)  # fmt: skip
    singles = [DelayedObservation(gym.make("CartPole-v1"), 0.06, loss=0.2, dt=CARTPOLE_DT)
               for _ in range(3)]  # fmt: skip
    obs, _ = vec.reset(seed=40)
    expected = [s.reset(seed=40 + i)[0] for i, s in enumerate(singles)]
    vec.action_space.seed(0)
    resets = 0
    for _ in range(150):
        np.testing.assert_array_equal(obs, np.stack(expected))
        actions = vec.action_space.sample()
        obs, _, terminated, truncated, info = vec.step(actions)
        expected = [s.step(a)[0] for s, a in zip(singles, actions, strict=True)]
        done = terminated | truncated
        if done.any():
            np.testing.assert_array_equal(obs, np.stack(expected))
            obs, info = vec.reset(options={"reset_mask": done})
            resets += 1
            for i in np.flatnonzero(done):
                expected[i] = singles[i].reset()[0]
                assert info["obs_stamp"][i] == 0 and info["_obs_stamp"][i]
            assert not info["_obs_stamp"][~done].any()
    assert resets >= 3
    vec.close()
