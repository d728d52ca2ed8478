"""The Gymnasium environment: API checks, determinism, roles, bad input, vector envs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import teleop_gym
from teleop_gym.control import Controller, Half
from teleop_gym.metrics import CONTACT_THRESHOLD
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


def _spy_ticks(env) -> list[tuple[np.ndarray, ...]]:
    """Record ``(q_m, q_s, tau_op, tau_env)`` of every control tick: the joint angles and
    ``tau_env`` read from the plant before the tick, and the operator's torque it applied."""
    system = env.unwrapped.system
    rows: list[tuple[np.ndarray, ...]] = []
    tick = system.tick

    def spied(*args, **kwargs):
        q_m, _, q_s, _ = system.plant.state()
        tau_env = np.array(system.plant.tau_env(), dtype=float)
        record = tick(*args, **kwargs)
        rows.append((np.array(q_m), np.array(q_s), np.array(record.tau_op), tau_env))
        return record

    system.tick = spied
    return rows


def _terms_from_ticks(rows, action, weights, free_rows=None) -> dict[str, float]:
    """The reward terms of one step, recomputed from the ticks of the step (the env's
    docstring): per-tick errors averaged over the ticks, the action term from the
    action; ``free_rows``: the same ticks of a delay-free run (the delay-free term)."""
    q_m, q_s, tau_op, tau_env = (np.array(x) for x in zip(*rows, strict=True))
    contact = np.abs(tau_env).max(axis=1) > CONTACT_THRESHOLD
    terms = {
        "coordination": -weights.get("coordination", 1.0)
        * np.linalg.norm(q_m - q_s, axis=1).mean(),
        "force": -weights.get("force", 0.5)
        * np.where(contact, np.linalg.norm(tau_op - tau_env, axis=1), 0.0).mean(),
        "action": -weights.get("action", 0.01) * float(np.sum(np.square(action, dtype=float))),
    }
    if free_rows is not None:
        q_m_free, q_s_free = (np.array(x) for x in list(zip(*free_rows, strict=True))[:2])
        gap = np.hstack([q_m - q_m_free, q_s - q_s_free])
        terms["delay_free"] = -weights["delay_free"] * np.linalg.norm(gap, axis=1).mean()
    return terms


def test_reward_terms_recomputed_from_the_ticks():
    """Each term against its definition, evaluated on the plant's own states and torques of
    the ticks of the step (not the env's accumulators); the reward is their sum."""
    weights = {"coordination": 2.0, "force": 0.3, "action": 0.1}
    env = gym.make("PredPDTeleopContact-v0", duration=8.0, reward_weights=weights)
    rows = _spy_ticks(env)
    env.reset(seed=0)
    action = np.array([0.3, -0.2], dtype=np.float32)
    in_contact = 0
    for _ in range(700):
        start = len(rows)
        _, r, term, trunc, info = env.step(action)
        assert len(rows) - start == 10  # agent_dt 10 ms: ten 1 ms ticks
        expected = _terms_from_ticks(rows[start:], action, weights)
        got = info["reward_terms"]
        for key, value in expected.items():
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
        assert got["task"] == 0.0 and got["delay_free"] == 0.0  # residual role, weight 0
        assert r == pytest.approx(sum(expected.values()), rel=1e-9, abs=1e-15)
        in_contact += expected["force"] < 0
        if term or trunc:
            break
    assert not term
    assert 0 < in_contact < 700  # both free motion and contact steps were checked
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
        ({"backend": "no_such_engine"}, "backend"),
        ({"max_residual": (1.0, -1.0)}, "max_residual"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"slave_params": {"m9": 1.0}}, "m9"),
        ({"duration": float("nan")}, "duration"),
        ({"operator_space": "task"}, "operator_space 'task' is for the 'operator' role"),
        ({"role": "operator", "operator_space": "polar"}, "operator_space must be one of"),
        ({"role": "operator", "operator_space": "task", "max_force_op": (0, 1)}, "max_force_op"),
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


def test_a_task_space_operator_sees_the_slave_push_as_rx_force():
    """``rx_force`` is the slave tip's push as its newest packet reports it, arm.tip_force at
    the received q_d of the received tau_ext. Statics: a hand that pushes the slave into the
    wall with a constant 2 N comes to rest with rx_force equal to the slave's F_env (the
    wall's force on the tip, reversed) to the friction moment's 1 %, which is not the hand's
    2 N: the master's own J_m(q_m)^-T would report that. A joint-space operator, and a
    controller whose slave packet has no tau_ext (PD), have no rx_force."""
    from teleop_gym.arm import ArmParams, jacobian, tip_force

    push = np.array([2.0, 0.0])
    env = gym.make("PredPDTeleopPress-v0", backend="numpy", agent_dt=0.05,
                   operator_space="task", max_force_op=(5.0, 5.0))  # fmt: skip
    layout = env.unwrapped.obs_layout
    assert layout[-2:] == ["rx_force1", "rx_force2"]
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs[-2:], 0.0)  # no packet yet
    for _ in range(200):  # 10 s
        obs, *_ = env.step((push / 5.0).astype(np.float32))
    o = obs.astype(float)

    def entries(*names):
        return o[[layout.index(n) for n in names]]

    rx_q, rx_tau = entries("rx_q_d1", "rx_q_d2"), entries("rx_tau_ext1", "rx_tau_ext2")
    # from the float32 observation's own entries, so to float32's precision
    np.testing.assert_allclose(o[-2:], tip_force(ArmParams(), rx_q, rx_tau), rtol=0, atol=1e-5)
    f_env = -env.unwrapped.system.plant.contact_force()[:2]
    assert 1.7 < np.linalg.norm(f_env) < 1.9  # the slave presses less than the hand pushes
    np.testing.assert_allclose(o[-2:], f_env, rtol=0, atol=0.02 * np.linalg.norm(f_env))
    q_m = entries("q_m1", "q_m2")
    at_master = np.linalg.solve(jacobian(ArmParams(), q_m).T, rx_tau)
    np.testing.assert_allclose(at_master, push, rtol=0, atol=0.01)  # the hand's own push
    env.close()
    for kw in ({}, {"operator_space": "task", "controller": "pd"}):
        env = gym.make("PredPDTeleopPress-v0", backend="numpy", **kw)
        assert not any(name.startswith("rx_force") for name in env.unwrapped.obs_layout)
        env.close()


def test_press_approach_term_is_the_tip_gap_to_the_wall_and_vanishes_in_contact():
    """The press task's shaping term: the gap (m) between the slave tip's sphere and the wall
    face, from the arm's geometry (0.45 m face, 0.02 m sphere), 0 once the tip touches."""
    from teleop_gym.arm import ArmParams, forward_kinematics
    from teleop_gym.defaults import TIP_RADIUS, WALL_DISTANCE

    weight = 3.0
    env = gym.make("PredPDTeleopPress-v0", backend="numpy", duration=15.0,
                   reward_weights={"approach": weight})  # fmt: skip
    env.reset(seed=0)
    plant = env.unwrapped.system.plant
    gaps, contact_gaps = [], []
    for _ in range(600):  # 6 s of a constant torque that opens the elbow into the wall
        q_s = plant.state()[2]
        _, _, term, trunc, info = env.step(np.array([0.0, -0.6], dtype=np.float32))
        tip_x = forward_kinematics(ArmParams(), q_s)[0]
        gaps.append((info["reward_terms"]["approach"], tip_x))
        if np.linalg.norm(plant.contact_force()) > 1.0:
            contact_gaps.append(info["reward_terms"]["approach"])
        if term or trunc:
            break
    first, tip_x = gaps[0]
    # the step's mean gap over its ticks; the tip moves little in the first 10 ms
    assert -first / weight == pytest.approx(WALL_DISTANCE - TIP_RADIUS - tip_x, abs=2e-3)
    assert -first / weight > 0.05
    # the first step in contact still averages the ticks before the touch; after it, 0
    assert len(contact_gaps) > 100 and max(abs(g) for g in contact_gaps[1:]) == 0.0
    assert all(g <= 0.0 for g, _ in gaps)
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
    """The delay-free term against an independent delay-free run (the ``delay_free``
    controller, its own env), tick by tick; the reward is the sum of the recomputed terms."""
    weights = {"delay_free": 1.0}
    env = gym.make("PredPDTeleop-v0", reward_weights=weights, duration=3.0)
    free = gym.make("PredPDTeleop-v0", controller="delay_free", duration=3.0)
    rows, free_rows = _spy_ticks(env), _spy_ticks(free)
    env.reset(seed=0)
    free.reset(seed=0)
    zero = np.zeros(2, dtype=np.float32)
    for _ in range(200):
        start = len(rows)
        _, r, _, _, info = env.step(zero)
        free.step(zero)
        expected = _terms_from_ticks(rows[start:], zero, weights, free_rows[start:])
        assert info["reward_terms"]["delay_free"] == pytest.approx(
            expected["delay_free"], rel=1e-9, abs=1e-15
        )
        assert r == pytest.approx(sum(expected.values()), rel=1e-9, abs=1e-15)
    assert info["reward_terms"]["delay_free"] < -1e-3  # the delayed system deviates
    twin = env.unwrapped.twin
    assert twin.channel.t_max == 0.0
    np.testing.assert_array_equal(twin.plant.state().q_s, free.unwrapped.system.plant.state().q_s)
    env.close()
    free.close()


def test_delay_free_reward_refused_for_the_operator_role():
    with pytest.raises(ValueError, match="delay_free"):
        gym.make("PredPDTeleopReach-v0", reward_weights={"delay_free": 1.0})


def _info_equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_info_equal(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b or (a != a and b != b)  # (NaN == NaN here)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(scenario="case1.1", operator_noise=0.1),
        dict(scenario="case1.2", role="residual"),
        dict(scenario="case2.2", role="residual", side="master", controller="pd"),
        dict(scenario="case2.1", role="controller", controller="tdpa"),
        dict(
            scenario="case1.2", role="operator", delay={"delay": 0.2, "loss": 0.3, "jitter": 0.004}
        ),
        # a run that turns unstable within a step: test_instability_terminates_with_reason's
        dict(scenario="case1.1", role="controller", side="slave", max_torque=(40.0, 20.0)),
        dict(scenario="reach", role="operator"),  # the task's error summed in the kernel
    ],
)
def test_the_compiled_step_in_one_kernel_call_is_the_tick_by_tick_step(kwargs, monkeypatch):
    """On the numpy plant ``step`` plays all its ticks but the last in one kernel call
    (``TeleopSystem.advance``): observations, rewards, terminations and infos are those of
    the tick-by-tick step, bit for bit, to the end of the episode or its termination."""
    from teleop_gym.system import TeleopSystem

    fast = gym.make("PredPDTeleop-v0", backend="numpy", duration=3.0, **kwargs).unwrapped
    slow = gym.make("PredPDTeleop-v0", backend="numpy", duration=3.0, **kwargs).unwrapped
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (fast.n_steps, *fast.action_space.shape)).astype(np.float32)
    unstable = "max_torque" in kwargs
    if unstable:
        actions[:] = (1.0, -1.0)
    ended_in_a_block = []
    advance = TeleopSystem.advance

    def counted(self, *args):
        played, tick, reason = advance(self, *args)
        ended_in_a_block.append(reason is not None)
        return played, tick, reason

    runs = []
    for env, blocks in ((fast, True), (slow, False)):
        with monkeypatch.context() as m:
            if not blocks:
                m.setattr(TeleopSystem, "can_advance", property(lambda self: False))
            else:
                m.setattr(TeleopSystem, "advance", counted)
                assert env.system.can_advance is False  # (before the first reset)
            steps = [env.reset(seed=7)]
            assert env.system.can_advance is blocks
            for a in actions:
                steps.append(env.step(a))
                if steps[-1][2] or steps[-1][3]:
                    break
            runs.append(steps)
    assert len(runs[0]) == len(runs[1]) > 2
    for got, want in zip(*runs, strict=True):
        for x, y in zip(got, want, strict=True):
            assert _info_equal(x, y)
    assert len(ended_in_a_block) == len(runs[0]) - 1  # every step went through advance()
    if unstable:
        assert runs[0][-1][2] and "unstable" in runs[0][-1][4]["termination_reason"]
        assert ended_in_a_block[-1]  # the run ended within the kernel call


@pytest.mark.parametrize("backend", ["pybullet", "numpy"])
@pytest.mark.parametrize(
    "kwargs",
    [
        dict(scenario="case1.1", operator_noise=0.1),
        dict(scenario="case2.2", role="residual", side="master", controller="pd"),
        dict(scenario="case2.1", role="controller", controller="tdpa", agent_dt=0.003),
        dict(scenario="case1.2", duration=9.0),  # in contact from about 6 s
        dict(scenario="reach", role="operator"),
        dict(scenario="press", role="operator", reward_weights={"approach": 1.0}),
        dict(scenario="press", role="operator", operator_space="task"),
        dict(scenario="case1.1", reward_weights={"delay_free": 1.0}),
        dict(scenario="case1.1", role="controller", side="slave", max_torque=(40.0, 20.0)),
    ],
)
def test_the_kernels_reward_sums_are_the_python_terms_bit_for_bit(backend, kwargs, monkeypatch):
    """A compiled system's ticks add the reward sums in the kernel (``kernels.loop._account``
    into the env's accumulators, ``TeleopSystem.account``); a system that is not compiled
    adds them in Python (``PredPDTeleopEnv._accumulate``). The two give every step's
    observation, reward, flags and info bit for bit, on both plants, for every role, the
    reach and press tasks, contact and a run that turns unstable."""
    from teleop_gym.system import TeleopSystem

    runs = []
    for python_terms in (False, True):
        make = {"duration": 2.0, **kwargs}
        env = gym.make("PredPDTeleop-v0", backend=backend, **make).unwrapped
        rng = np.random.default_rng(5)
        with monkeypatch.context() as m:
            # tick by tick (the numpy plant's steps in one kernel call: the test above)
            m.setattr(TeleopSystem, "can_advance", property(lambda self: False))
            if python_terms:  # the compiled tick, its sums left to the env's Python terms
                m.setattr(TeleopSystem, "account", lambda self, *args: None)
            steps = [env.reset(seed=11)]
            assert env.system.compiled and (env._compiled is None) is python_terms
            for _ in range(env.n_steps):
                a = rng.uniform(-1, 1, 2).astype(np.float32)
                if "max_torque" in kwargs:
                    a[:] = (1.0, -1.0)
                steps.append(env.step(a))
                if steps[-1][2] or steps[-1][3]:
                    break
        env.close()
        runs.append(steps)
    assert len(runs[0]) == len(runs[1]) > 2
    for got, want in zip(*runs, strict=True):
        for x, y in zip(got, want, strict=True):
            assert _info_equal(x, y)
    if "max_torque" in kwargs:
        assert runs[0][-1][2] and "unstable" in runs[0][-1][4]["termination_reason"]
    terms = [s[4]["reward_terms"] for s in runs[0][1:]]
    for key in [*kwargs.get("reward_weights", ()), *(["force"] if "duration" in kwargs else [])]:
        assert any(t[key] != 0.0 for t in terms), key  # the term was summed
