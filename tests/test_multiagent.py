# The two-agent env: PettingZoo's API, the information-structure rule, exact delays, seeds.
"""``teleop_gym.multiagent``: master and slave as two agents of one delayed teleoperator.

* PettingZoo's ``parallel_api_test`` passes (residual and torque actions, one per agent);
* neither agent's observation changes when the other side's current state changes (its action
  or its arm moved directly) until a packet sent after the change arrives, and then it does;
* under a constant delay of ``n`` ticks the master's observation holds exactly the payload
  the slave sent ``n + 1`` ticks before (and the reverse), with age ``(n + 1)`` ms;
* each agent's view and rewards equal the single env's with the other agent at 0 (``residual``
  and ``controller`` roles), the runner's playback of :func:`agent_controller` equals the env,
  the vector forms equal single envs seeded ``s + i``;
* the same seed gives the same trajectory bit for bit; bad input is refused by name;
* ``python -m baselines.two_agents --smoke`` runs and writes its results with its command.
"""

from __future__ import annotations

import json
import time

import gymnasium as gym
import numpy as np
import pytest

import teleop_gym  # noqa: F401  (registers the ids)
from teleop_gym.multiagent import (
    AGENTS,
    TeleopParallelEnv,
    agent_controller,
    engine_vector_env,
    parallel_env,
    parallel_vector_env,
)

PAYLOAD = ("q_d1", "q_d2", "dq_d1", "dq_d2", "tau_ext1", "tau_ext2")


def _random_actions(rng: np.random.Generator, scale: float = 1.0) -> dict[str, np.ndarray]:
    return {a: rng.uniform(-scale, scale, 2) for a in AGENTS}


def _rollout(env: TeleopParallelEnv, seed: int, steps: int, action_seed: int = 7):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    out = {a: [obs[a]] for a in AGENTS}
    rewards = {a: [] for a in AGENTS}
    states = [env.state()]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(_random_actions(rng, 0.5))
        for a in AGENTS:
            out[a].append(obs[a])
            rewards[a].append(r[a])
        states.append(env.state())
        if term["master"] or trunc["master"]:
            break
    return {a: np.array(v) for a, v in out.items()}, rewards, np.array(states)


# ---------------------------------------------------------------- PettingZoo's API


@pytest.mark.parametrize(
    "action", ["residual", "torque", {"master": "residual", "slave": "torque"}]
)
def test_parallel_api_test_passes(action) -> None:
    api = pytest.importorskip(
        "pettingzoo.test", reason="pettingzoo is not installed (extra `multiagent`)"
    )
    env = parallel_env(action=action, backend="numpy", duration=2.0)
    api.parallel_api_test(env, num_cycles=300)
    assert env.possible_agents == ["master", "slave"]
    for agent in AGENTS:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent).shape == (2,)
    env.close()


def test_spaces_layouts_and_an_episode_end() -> None:
    env = parallel_env(backend="numpy", scenario="case1.2", duration=0.05)
    obs, infos = env.reset(seed=0)
    for side in AGENTS:  # the single env's view of that side
        single = gym.make("PredPDTeleop-v0", backend="numpy", side=side).unwrapped
        assert env.obs_layout[side] == single.obs_layout
    for agent in AGENTS:
        assert env.observation_space(agent).contains(obs[agent])
        assert set(infos[agent]) >= {"t", "delay_forward", "delay_backward"}
    zero = {a: np.zeros(2) for a in AGENTS}
    for _ in range(4):
        _, _, term, trunc, _ = env.step(zero)
        assert env.agents == ["master", "slave"] and not any(trunc.values())
    obs, rewards, term, trunc, infos = env.step(zero)  # 5 steps of 10 ms: the end
    assert trunc == {"master": True, "slave": True} and term == {"master": False, "slave": False}
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step(zero)
    assert env.state().shape == (8,)


# ---------------------------------------------------------------- the information structure


@pytest.mark.parametrize("changed", AGENTS)
def test_an_agent_never_sees_the_other_sides_current_state(changed: str) -> None:
    """Two envs, same seed and actions, until one side's state is changed in one of them: its
    action from step 5 on, and its arm moved directly once. The other agent's observation
    stays the same, bit for bit, until the first packet sent after the change arrives (a
    constant 20-tick delay, 1 ms steps: 21 steps later), and differs after that. The slave
    starts in contact (the wall at 0.38 m): its packets carry the measured tau_env, which
    depends on its arm (its desired state, the rest of its payload, does not)."""
    n = 20
    kwargs = dict(
        backend="numpy",
        delay=n * 1e-3,
        agent_dt=1e-3,
        duration=0.2,
        scenario="case1.2",
        wall_distance=0.38,
    )
    envs = [parallel_env(**kwargs), parallel_env(**kwargs)]
    other = "slave" if changed == "master" else "master"
    obs = [e.reset(seed=3)[0] for e in envs]
    rng = np.random.default_rng(0)
    seen = []
    for step in range(60):
        actions = _random_actions(rng, 0.5)
        twisted = dict(actions)
        if step == 5:  # the change: a different action from now on, and the arm moved once
            plant = envs[1].system.plant
            q_m, dq_m, q_s, dq_s = plant.state()
            if changed == "slave":
                plant.reset(q_m, q_s + 0.05, dq_m, dq_s)
            else:
                plant.reset(q_m + 0.05, q_s, dq_m, dq_s)
        if step >= 5:
            twisted[changed] = -actions[changed]
        obs = [envs[0].step(actions)[0], envs[1].step(twisted)[0]]
        seen.append(np.array_equal(obs[0][other], obs[1][other]))
        if step >= 5:
            assert not np.array_equal(obs[0][changed], obs[1][changed])
    # steps 0..5+n: nothing sent after the change has arrived at the other side
    assert all(seen[: 5 + n + 1]), seen.index(False)
    assert not all(seen[5 + n + 1 :])  # once it has, the other side sees it


@pytest.mark.parametrize("controller", ["predictive_pd", "pd"])
def test_the_master_sees_exactly_what_the_slave_sent_n_ticks_earlier(controller: str) -> None:
    """Constant delay of n ticks, 1 ms agent steps: the observation after step j is the view at
    the start of tick j, whose newest packet is the one of tick j - 1 - n (received at tick
    j - 1). Its payload is what the sender's own observation held at that tick: the desired
    state q_d, dq_d and the measured external torque (the master's tau_op is measured in the
    tick itself: its observation shows it one step later)."""
    n = 15
    env = parallel_env(
        backend="numpy", controller=controller, delay=n * 1e-3, agent_dt=1e-3, duration=0.3
    )
    history, _, _ = _rollout(env, seed=1, steps=300)
    lay = env.obs_layout
    fields = [f for f in PAYLOAD if f"rx_{f}" in lay["master"]]
    rx = {a: [lay[a].index(f"rx_{f}") for f in fields] for a in AGENTS}
    own = {a: [lay[a].index(f) for f in fields] for a in AGENTS}
    age = {a: lay[a].index("rx_age") for a in AGENTS}
    m, s = history["master"], history["slave"]
    assert len(m) == 301
    for j in range(n + 1):  # nothing has arrived yet
        assert m[j, age["master"]] == -1.0 and not m[j, rx["master"]].any()
        assert s[j, age["slave"]] == -1.0 and not s[j, rx["slave"]].any()
    for j in range(n + 1, 301):
        i = j - 1 - n
        assert m[j, age["master"]] == np.float32((n + 1) * 1e-3)
        assert np.array_equal(m[j, rx["master"]], s[i, own["slave"]])  # the slave's, as sent
        zd = [k for k, f in enumerate(fields) if not f.startswith("tau_ext")]
        assert np.array_equal(s[j, np.array(rx["slave"])[zd]], m[i, np.array(own["master"])[zd]])
        tau = [k for k, f in enumerate(fields) if f.startswith("tau_ext")]
        if tau:  # the master's tau_op of tick i, in its own view after step i + 1
            assert np.array_equal(
                s[j, np.array(rx["slave"])[tau]], m[i + 1, np.array(own["master"])[tau]]
            )
    assert np.abs(m[-1, rx["master"]]).max() > 0  # real numbers, not zeros


# ---------------------------------------------------------------- against the single env


@pytest.mark.parametrize(
    ("agent", "action", "role"),
    [
        ("slave", "residual", "residual"),
        ("master", "residual", "residual"),
        ("slave", "torque", "controller"),
        ("master", "torque", "controller"),
    ],
)
def test_one_agent_acting_is_the_single_envs_role(agent, action, role) -> None:
    """With the other agent's residual at 0, ``agent``'s observations, rewards and the
    trajectory are the single env's in ``role`` on ``agent``'s side, with the same seed and
    actions, to 1e-9 (the single env ticks the compiled kernel, the two-agent env the Python
    halves; the float32 observations to their rounding)."""
    other = "slave" if agent == "master" else "master"
    kwargs = dict(backend="numpy", scenario="case1.2", operator_noise=0.02,
                  delay={"type": "random", "t_min": 0.1, "t_max": 0.3, "rate_max": 0.3},
                  duration=3.0)  # fmt: skip
    two = parallel_env(action={agent: action, other: "residual"}, **kwargs)
    single = gym.make("PredPDTeleop-v0", role=role, side=agent, **kwargs)
    rng = np.random.default_rng(5)
    obs2, _ = two.reset(seed=11)
    obs1, _ = single.reset(seed=11)
    np.testing.assert_array_equal(obs2[agent], obs1)
    w = single.unwrapped.weights["action"]
    for _ in range(300):
        a = rng.uniform(-0.3, 0.3, 2)
        obs2, r2, term2, trunc2, info2 = two.step({agent: a, other: np.zeros(2)})
        obs1, r1, term1, trunc1, info1 = single.step(a)
        # the plant's state (float64) to 1e-9; the float32 observation to its rounding
        x2, x1 = (np.concatenate(e.system.sense()[0][:4]) for e in (two, single.unwrapped))
        np.testing.assert_allclose(x2, x1, rtol=0, atol=1e-9)
        np.testing.assert_allclose(obs2[agent], obs1, rtol=1e-6, atol=1e-6)
        assert abs(r2[agent] - r1) <= 1e-9
        assert abs(r2[other] - (r1 + w * float(a @ a))) <= 1e-9  # no action cost of its own
        np.testing.assert_allclose(info2[agent]["tau_m_ref"], info1["tau_m_ref"], atol=1e-9)
        np.testing.assert_allclose(info2[agent]["tau_s_ref"], info1["tau_s_ref"], atol=1e-9)
        assert (term2[agent], trunc2[agent]) == (term1, trunc1)
        if term1 or trunc1:
            break
    assert trunc1
    single.close()


def test_the_runner_plays_agent_controller_as_the_env_does() -> None:
    """Two deterministic policies of the observation: in the env (actions from the returned
    observations) and in the runner (:func:`agent_controller`, the policies called by the
    halves at every agent step) give the same trajectory bit for bit, and the halves' policies
    see exactly the observations the env returned."""
    from teleop_gym.channel import make_channel
    from teleop_gym.config import TeleopConfig
    from teleop_gym.runner import run_config

    w = {a: np.random.default_rng(i).normal(0, 0.02, (2, 28)) for i, a in enumerate(AGENTS)}

    def policy(agent, log):
        def act(obs):
            log.append(np.array(obs))
            return np.tanh(w[agent] @ obs)

        return act

    env = parallel_env(backend="numpy", duration=1.0)
    obs, _ = env.reset(seed=0)
    env_obs = {a: [obs[a]] for a in AGENTS}
    states = []
    done = False
    while not done:
        obs, _, term, trunc, _ = env.step({a: np.tanh(w[a] @ obs[a]) for a in AGENTS})
        states.append(env.state())
        done = term["master"] or trunc["master"]
        for a in AGENTS:
            env_obs[a].append(obs[a])
    config = TeleopConfig.make("case1.1", backend="numpy", duration=1.0)
    base = config.make_controller(make_channel(config.delay, dt=config.dt))
    logs = {a: [] for a in AGENTS}
    ctrl = agent_controller(base, {a: policy(a, logs[a]) for a in AGENTS})
    result = run_config(config.replace(controller=ctrl), 0, delay_free_partner=False)
    series = result.series
    for a in AGENTS:
        assert len(logs[a]) == 100
        np.testing.assert_array_equal(np.array(logs[a]), np.array(env_obs[a][:100]))
    x = np.concatenate([series["q_m"], series["dq_m"], series["q_s"], series["dq_s"]], axis=1)
    # the env's state after step j is the runner's at the start of tick 10 j
    np.testing.assert_array_equal(np.array(states[:-1]), x[10::10].astype(np.float32))


# ---------------------------------------------------------------- seeds


def test_the_same_seed_gives_the_same_trajectory_bit_for_bit() -> None:
    kwargs = dict(backend="numpy", scenario="case1.2", operator_noise=0.05, duration=1.0,
                  delay={"forward": {"delay": "case1", "loss": 0.1, "jitter": 0.002},
                         "backward": {"type": "random", "t_min": 0.1, "t_max": 0.3,
                                      "rate_max": 0.3}})  # fmt: skip
    a = _rollout(parallel_env(**kwargs), seed=4, steps=100)
    b = _rollout(parallel_env(**kwargs), seed=4, steps=100)
    env = parallel_env(**kwargs)
    _rollout(env, seed=9, steps=20)
    c = _rollout(env, seed=4, steps=100)  # the same env again, reseeded
    for other in (b, c):
        for agent in AGENTS:
            assert np.array_equal(a[0][agent], other[0][agent])
            assert a[1][agent] == other[1][agent]
        assert np.array_equal(a[2], other[2])
    d = _rollout(parallel_env(**kwargs), seed=5, steps=100)
    assert not np.array_equal(a[2], d[2])  # another seed: another operator noise and channel


# ---------------------------------------------------------------- vector forms


def test_the_vector_env_is_single_envs_seeded_s_plus_i_with_next_step_autoreset() -> None:
    kwargs = dict(backend="numpy", operator_noise=0.02, duration=0.05)
    venv = parallel_vector_env(3, **kwargs)
    singles = [parallel_env(**kwargs) for _ in range(3)]
    obs, _ = venv.reset(seed=20)
    for i, e in enumerate(singles):
        first = e.reset(seed=20 + i)[0]
        for a in AGENTS:
            assert np.array_equal(obs[a][i], first[a])
    rng = np.random.default_rng(1)
    for step in range(12):  # episodes of 5 steps: step 5 and 11 reset every env
        batch = {a: rng.uniform(-1, 1, (3, 2)) for a in AGENTS}
        obs, rew, term, trunc, _ = venv.step(batch)
        for i, e in enumerate(singles):
            if step in (5, 11):
                o, r, tr = e.reset()[0], {a: 0.0 for a in AGENTS}, False
            else:
                o, r, _, t, _ = e.step({a: batch[a][i] for a in AGENTS})
                tr = t["master"]
            for a in AGENTS:
                assert np.array_equal(obs[a][i], o[a])
                assert rew[a][i] == r[a]
            assert trunc["slave"][i] == tr
        assert trunc["master"].all() == (step in (4, 10))
    venv.close()


@pytest.mark.parametrize(("agent", "action"), [("slave", "residual"), ("master", "torque")])
def test_the_engine_form_is_the_two_agent_env_with_the_other_half_built_in(agent, action):
    """``engine_vector_env``: env i on the batched engine is the two-agent env seeded s + i
    with the other agent's residual at 0: rewards to 1e-9, the float32 observations to their
    rounding (the engine ticks the compiled kernel, the two-agent env the Python halves)."""
    other = "slave" if agent == "master" else "master"
    kwargs = dict(scenario="case1.2", operator_noise=0.02, duration=0.5)
    venv = engine_vector_env(agent, 2, action=action, **kwargs)
    envs = [parallel_env(action={agent: action, other: "residual"}, backend="numpy", **kwargs)
            for _ in range(2)]  # fmt: skip
    obs, _ = venv.reset(seed=30)
    for i, e in enumerate(envs):
        np.testing.assert_allclose(obs[i], e.reset(seed=30 + i)[0][agent], rtol=1e-6, atol=1e-6)
    rng = np.random.default_rng(2)
    for _ in range(49):
        a = rng.uniform(-0.5, 0.5, (2, 2))
        obs, rew, _, _, _ = venv.step(a)
        for i, e in enumerate(envs):
            o, r, *_ = e.step({agent: a[i], other: np.zeros(2)})
            np.testing.assert_allclose(obs[i], o[agent], rtol=1e-6, atol=1e-6)
            assert abs(rew[i] - r[agent]) <= 1e-9
    venv.close()


# ---------------------------------------------------------------- bad input


def test_bad_input_is_refused_naming_the_value() -> None:
    with pytest.raises(ValueError, match=r"\['role'\].*one agent per side.*'residual'"):
        parallel_env(role="residual")
    with pytest.raises(ValueError, match=r"action must be one of \['residual', 'torque'\].*'pd'"):
        parallel_env(action="pd")
    with pytest.raises(ValueError, match=r"missing \['slave'\]"):
        parallel_env(action={"master": "torque"})
    with pytest.raises(ValueError, match=r"max_residual\['slave'\]"):
        parallel_env(max_residual={"slave": (1.0, -1.0)})
    with pytest.raises(ValueError, match="backend"):
        parallel_env(backend="bullet3")
    env = parallel_env(backend="numpy", duration=0.1)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(2) for a in AGENTS})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"missing \['slave'\], unknown \[\]"):
        env.step({"master": np.zeros(2)})
    with pytest.raises(ValueError, match=r"unknown \['operator'\]"):
        env.step({"master": np.zeros(2), "slave": np.zeros(2), "operator": np.zeros(2)})
    with pytest.raises(ValueError, match=r"action of 'slave' must lie in \[-1, 1\].*1\.5"):
        env.step({"master": np.zeros(2), "slave": [1.5, 0.0]})
    with pytest.raises(ValueError, match=r"action of 'master' must have shape \(2,\)"):
        env.step({"master": np.zeros(3), "slave": np.zeros(2)})
    with pytest.raises(ValueError, match="action of 'master' must be finite"):
        env.step({"master": [np.nan, 0.0], "slave": np.zeros(2)})
    with pytest.raises(ValueError, match="agent must be one of"):
        env.observation_space("operator")
    with pytest.raises(ValueError, match=r"agent must be one of \['master', 'slave'\].*'op'"):
        engine_vector_env("op", 1)
    with pytest.raises(ValueError, match=r"actions\['slave'\] must have shape \(2, 2\)"):
        v = parallel_vector_env(2, backend="numpy", duration=0.1)
        v.reset(seed=0)
        v.step({"master": np.zeros((2, 2)), "slave": np.zeros(2)})


def test_per_agent_scales_and_torque_actions() -> None:
    """``max_residual`` per agent; ``action="torque"`` applies ``max_torque * a`` instead of
    the half's torque (the half still runs: its reference is reported)."""
    env = parallel_env(
        backend="numpy",
        action={"master": "residual", "slave": "torque"},
        max_residual={"master": (0.2, 0.1)},
        max_torque=(4.0, 2.0),
        duration=0.1,
    )
    env.reset(seed=0)
    np.testing.assert_array_equal(env.scales["master"], [0.2, 0.1])
    np.testing.assert_array_equal(env.scales["slave"], [4.0, 2.0])
    _, _, _, _, info = env.step({"master": np.array([1.0, -1.0]), "slave": np.array([0.5, 0.25])})
    system = env.system
    half_m, half_s = env.halves["master"], env.halves["slave"]
    assert np.any(half_s.reference != 0.0)
    np.testing.assert_array_equal(info["slave"]["tau_s_ref"], half_s.reference)
    np.testing.assert_array_equal(info["master"]["tau_m_ref"], half_m.reference)
    assert system.controller.master is half_m


# ---------------------------------------------------------------- the example


def test_the_two_policy_example_runs_at_smoke_size(tmp_path) -> None:
    pytest.importorskip("torch", reason="the example trains torch policies (extra `rl`)")
    from baselines import two_agents

    start = time.perf_counter()
    result = two_agents.main(["--smoke", "--out", str(tmp_path)])
    elapsed = time.perf_counter() - start
    assert elapsed < 20.0, elapsed
    report = json.loads((tmp_path / "two_agents.json").read_text())
    assert report["command"] == f"python -m baselines.two_agents --smoke --out {tmp_path}"
    rows = result["rows"]
    assert {r["controller"] for r in rows} == {"predictive_pd", "predictive_pd+ippo"}
    assert all(r["stable"] for r in rows)
    rms = {r["controller"]: r["rms_coordination_error"] for r in rows}
    assert 0.0 < rms["predictive_pd"] < 0.2 and 0.0 < rms["predictive_pd+ippo"] < 0.2
    curve = (tmp_path / "two_agents_curves.csv").read_text().splitlines()
    assert curve[0].startswith("case,seed,iteration") and len(curve) == 1 + 2 * 2
    assert "| case1.1 | RMS coordination error (rad) |" in (tmp_path / "two_agents.md").read_text()


# the shipped runs: the per-env one, and the larger budget trained on the batched engine
SHIPPED = {
    "two_agents": "python -m baselines.two_agents",
    "two_agents_engine": "python -m baselines.two_agents --engine --num-envs 64 "
    "--minibatches 32 --timesteps 524288 --name two_agents_engine --plot",
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_the_shipped_result_is_the_table_its_episodes_make(tmp_path, name) -> None:
    """``baselines/results/{name}.*`` holds the full run with its command; rebuilding the
    summary from its episodes (``--report-only``, no training) gives the shipped table, which
    is the one between its markers on docs/multiagent.md."""
    import shutil

    from baselines import two_agents

    shipped = two_agents.RESULTS
    if not (shipped / f"{name}.csv").is_file():
        pytest.skip(f"no baselines/results/{name}.csv yet")
    for suffix in (".csv", ".json"):
        shutil.copy(shipped / f"{name}{suffix}", tmp_path / f"{name}{suffix}")
    two_agents.main(["--report-only", "--out", str(tmp_path), "--name", name])
    table = (tmp_path / f"{name}.md").read_text()
    assert table == (shipped / f"{name}.md").read_text()
    card = json.loads((shipped / f"{name}.json").read_text())
    assert card["command"] == SHIPPED[name]
    assert card["summary"] == json.loads((tmp_path / f"{name}.json").read_text())["summary"]
    assert {(r["case"], r["metric"]) for r in card["summary"]} >= {
        ("case1.1", "rms_coordination_error"),
        ("case1.2", "rms_coordination_error"),
    }
    assert len(card["settings"]["seeds"]) >= 3 and all(r["training_seeds"] >= 3
                                                      for r in card["summary"])  # fmt: skip
    assert card["settings"]["eval_seeds"] == [1000, 1001, 1002]
    assert card["settings"].get("engine", False) == (name == "two_agents_engine")
    curves = (shipped / f"{name}_curves.csv").read_text().splitlines()
    iterations = card["settings"]["timesteps"] // (
        card["settings"]["num_envs"] * card["settings"]["n_steps"]
    )
    assert len(curves) == 1 + len(card["settings"]["cases"]) * 3 * 2 * iterations
    page = two_agents.PAGE.read_text()
    start, end = two_agents.markers(name)
    body = page.split(start, 1)[1].split(end, 1)[0]
    assert body.strip() == table.split("\n", 2)[2].strip()


def test_the_engine_run_scores_on_the_shipped_runs_baseline() -> None:
    """The engine run's predictive PD episodes are the shipped run's, value for value: the
    same scenarios, evaluation seeds and runner, so the two tables share their reference."""
    import csv

    from baselines import two_agents

    shipped = two_agents.RESULTS
    if not (shipped / "two_agents_engine.csv").is_file():
        pytest.skip("no baselines/results/two_agents_engine.csv yet")

    def baseline(name: str) -> list[dict]:
        with open(shipped / f"{name}.csv", newline="") as fh:
            return [r for r in csv.DictReader(fh) if r["controller"] == "predictive_pd"]

    assert baseline("two_agents_engine") == baseline("two_agents")
