# Two learned halves on the batched engine: side="both" and the two-agent form over it.
"""The engine's two-agent form (issue 34 part 2's "vectorised form on the engine").

* ``BatchEngine(side="both")`` is the one agent mechanism with an action row of 4 (the
  master's pair, then the slave's): with the master's pair at 0 a residual on both sides is
  the slave-side residual bit for bit, and the master-side one the same way round; a torque
  on both sides replaces both halves' outputs;
* :func:`teleop_gym.multiagent.engine_parallel_vector_env`'s env ``i`` is
  :func:`teleop_gym.multiagent.parallel_env` seeded ``s + i``, step by step, with the same
  actions for both agents (residual and torque): the plant's state, rewards and ``t`` to
  1e-9, terminations and truncations equal, autoresets included, the float32 observations to
  their rounding (the tolerance of ``tests/test_multiagent.py``'s one-agent engine form: the
  engine ticks the compiled kernel, the two-agent env the Python halves); an env that turns
  unstable terminates alone, on both paths at the same step with the same reason;
* bad input is refused naming the value.
"""

from __future__ import annotations

import numpy as np
import pytest

from teleop_gym.batch import BatchEngine
from teleop_gym.config import TeleopConfig
from teleop_gym.multiagent import AGENTS, engine_parallel_vector_env, parallel_env


def _engine(side: str, role: str = "residual", n: int = 2) -> BatchEngine:
    config = TeleopConfig.make("case1.2", backend="numpy", operator_noise=0.05)
    engine = BatchEngine(config, n, role=role, side=side)
    engine.reset(range(n), [np.random.default_rng(40 + i) for i in range(n)])
    return engine


def _state(engine: BatchEngine) -> np.ndarray:
    return np.concatenate([engine.F, engine.I.astype(float)], axis=1)


# ---------------------------------------------------------------- the kernel's side code


@pytest.mark.parametrize("acting", ["master", "slave"])
def test_both_sides_with_one_pair_at_zero_is_the_one_sided_residual_bit_for_bit(acting):
    both, one = _engine("both"), _engine(acting)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-0.5, 0.5, (2, 2))
        row = np.zeros((2, 4))
        row[:, (0, 1) if acting == "master" else (2, 3)] = a
        both.step(10, actions=row)
        one.step(10, actions=a)
        assert np.array_equal(_state(both), _state(one), equal_nan=True)  # (the stop's NaNs)
    assert (both.status == 0).all()


def test_a_torque_on_both_sides_replaces_both_halves_outputs() -> None:
    from teleop_gym.kernels import loop as L

    engine = _engine("both", role="controller")
    actions = np.array([[1.0, -0.5, 0.25, 0.125], [0.0, 0.0, 0.0, 0.0]])
    engine.step(1, actions=actions)
    out = engine.F[:, L.F_TAU_OUT : L.F_TAU_OUT + 4]
    np.testing.assert_array_equal(out, actions)  # the agents' torques, the halves' none
    assert np.abs(engine.F[:, L.F_TAU_REF : L.F_TAU_REF + 4]).max() > 0  # the halves ran


# ---------------------------------------------------------------- against parallel_env


def _compare(action: str, kwargs: dict, steps: int, n: int = 3, scale: float = 0.5):
    """Step the engine's two-agent form and ``n`` two-agent envs (seeds 50 + i) with the same
    actions; assert equality each step; return the ends seen (step, env, terminated)."""
    venv = engine_parallel_vector_env(n, action=action, **kwargs)
    envs = [parallel_env(action=action, backend="numpy", **kwargs) for _ in range(n)]
    obs, info = venv.reset(seed=50)
    for i, e in enumerate(envs):
        first, first_info = e.reset(seed=50 + i)
        for a in AGENTS:
            np.testing.assert_allclose(obs[a][i], first[a], rtol=1e-6, atol=1e-6)
        assert info["master"]["t"][i] == first_info["master"]["t"]
    assert venv.obs_layout == envs[0].obs_layout
    rng = np.random.default_rng(3)
    needs_reset = np.zeros(n, dtype=bool)
    ends = []
    for step in range(steps):
        batch = {a: rng.uniform(-scale, scale, (n, 2)) for a in AGENTS}
        obs, rew, term, trunc, info = venv.step(batch)
        x = venv.engine.F[:, :8]  # the plant's q_m, dq_m, q_s, dq_s (float64)
        for i, e in enumerate(envs):
            if needs_reset[i]:  # NEXT_STEP: the env restarts, its actions ignored, reward 0
                o, _ = e.reset()
                r = dict.fromkeys(AGENTS, 0.0)
                te = tr = dict.fromkeys(AGENTS, False)
                reason = ""
            else:
                o, r, te, tr, inf = e.step({a: batch[a][i] for a in AGENTS})
                reason = inf["master"].get("termination_reason", "")
                rms = inf["master"]["rms_coordination_error"]
                assert abs(info["slave"]["rms_coordination_error"][i] - rms) <= 1e-9
            for a in AGENTS:
                np.testing.assert_allclose(obs[a][i], o[a], rtol=1e-6, atol=1e-6)
                assert abs(rew[a][i] - r[a]) <= 1e-9, (step, i, a, rew[a][i], r[a])
                assert (bool(term[a][i]), bool(trunc[a][i])) == (te[a], tr[a]), (step, i)
            (q_m, dq_m, q_s, dq_s, _), _ = e.system.sense()
            if not te["master"]:
                np.testing.assert_allclose(
                    x[i], np.concatenate([q_m, dq_m, q_s, dq_s]), rtol=0, atol=1e-9
                )
            assert abs(info["master"]["t"][i] - e.system.t) <= 1e-9
            if te["master"]:
                assert info["master"]["termination_reason"][i] == reason != ""
            if te["master"] or tr["master"]:
                ends.append((step, i, te["master"]))
        needs_reset = term["master"] | trunc["master"]
    venv.close()
    return ends


@pytest.mark.parametrize("action", ["residual", "torque"])
def test_the_engine_two_agent_form_is_parallel_env_step_by_step(action) -> None:
    """3 envs, 0.3 s episodes (30 agent steps), 70 steps: two autoresets per env; a random
    delay with loss and jitter on the forward link, operator noise, contact (case 1.2)."""
    kwargs = dict(
        scenario="case1.2",
        operator_noise=0.02,
        duration=0.3,
        delay={
            "forward": {"delay": "case1", "loss": 0.1, "jitter": 0.002},
            "backward": {"type": "random", "t_min": 0.1, "t_max": 0.3, "rate_max": 0.3},
        },
    )
    ends = _compare(action, kwargs, steps=70)
    assert sorted(ends) == [(s, i, False) for s in (29, 60) for i in range(3)]


def test_an_unstable_env_terminates_alone_on_both_paths() -> None:
    """Large torques and a small ``stability_bound``: the envs end when ``|X|`` crosses it, at
    the same step and with the same reason on the engine and on ``parallel_env``."""
    kwargs = dict(scenario="case1.1", operator_noise=0.02, duration=1.0, stability_bound=4.0)
    ends = _compare("torque", kwargs, steps=40, scale=1.0)
    steps = [step for step, _, terminated in ends if terminated]
    assert len(steps) >= 5 and min(steps) >= 1  # after some steps of diverging torques
    assert len(set(steps)) > len(steps) // 3  # not all envs at once


# ---------------------------------------------------------------- bad input


def test_bad_input_is_refused_naming_the_value() -> None:
    config = TeleopConfig.make("case1.1", backend="numpy")
    with pytest.raises(
        ValueError, match=r"side must be one of \['master', 'slave', 'both'\].*'up'"
    ):
        BatchEngine(config, 1, role="residual", side="up")
    with pytest.raises(ValueError, match=r"side='both'.*'residual' or 'controller'.*'operator'"):
        BatchEngine(config, 1, role="operator", side="both")
    with pytest.raises(ValueError, match=r"side='both'.*None"):
        BatchEngine(config, 1, side="both")
    engine = _engine("both")
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 4\).*master's pair.*"
                       r"actual shape \(2, 2\)"):  # fmt: skip
        engine.step(1, actions=np.zeros((2, 2)))
    one = _engine("slave")
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 2\) \(N m\), actual shape "
                       r"\(2, 4\)"):  # fmt: skip
        one.step(1, actions=np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"one rule to both halves.*'torque'"):
        engine_parallel_vector_env(1, action={"master": "residual", "slave": "torque"})
    with pytest.raises(ValueError, match=r"\['side'\].*'master'"):
        engine_parallel_vector_env(1, side="master")
    with pytest.raises(ValueError, match="backend must be 'numpy'"):
        engine_parallel_vector_env(1, backend="pybullet")
    venv = engine_parallel_vector_env(2, duration=0.1)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions\['slave'\] must have shape \(2, 2\), actual "
                       r"shape \(2, 4\)"):  # fmt: skip
        venv.step({"master": np.zeros((2, 2)), "slave": np.zeros((2, 4))})
    with pytest.raises(
        ValueError, match=r"actions\['master'\] must lie in \[-1, 1\].*env\(s\) \[1\]"
    ):
        venv.step({"master": [[0.0, 0.0], [1.5, 0.0]], "slave": np.zeros((2, 2))})
    with pytest.raises(ValueError, match=r"actions\['slave'\] must be finite.*\[0\]"):
        venv.step({"master": np.zeros((2, 2)), "slave": [[np.nan, 0.0], [0.0, 0.0]]})
    with pytest.raises(ValueError, match=r"for each agent \['master', 'slave'\]"):
        venv.step({"master": np.zeros((2, 2))})
    venv.close()


# ---------------------------------------------------------------- the example on the engine


@pytest.mark.integration
def test_the_two_policy_example_trains_on_the_engine_at_smoke_size(tmp_path) -> None:
    pytest.importorskip("torch", reason="the example trains torch policies (extra `rl`)")
    import json

    from baselines import two_agents

    result = two_agents.main(["--smoke", "--engine", "--out", str(tmp_path)])
    card = json.loads((tmp_path / "two_agents.json").read_text())
    assert card["command"] == f"python -m baselines.two_agents --smoke --engine --out {tmp_path}"
    assert card["settings"]["engine"] is True
    assert all(r["stable"] for r in result["rows"])
    assert "trained on the batched engine" in (tmp_path / "two_agents.md").read_text()
