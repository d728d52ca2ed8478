"""The composition root and the plant contract: one builder, one criterion, one more backend."""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from toy_plant import ToyPlant

import teleop_gym  # noqa: F401  (registers the envs)
from teleop_gym.config import TeleopConfig, build_system, delay_free_twin
from teleop_gym.plants import Plant, backends, make_plant, register_plant
from teleop_gym.runner import run_scenario

REPO = Path(__file__).resolve().parent.parent


def _python_files(*folders: str) -> list[Path]:
    return [p for folder in folders for p in sorted((REPO / folder).rglob("*.py"))]


def _calls(path: Path, name: str) -> list[int]:
    tree = ast.parse(path.read_text())
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            called = (
                f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            )
            if called == name:
                lines.append(node.lineno)
    return lines


def test_only_build_system_constructs_a_teleop_system():
    found = {
        str(p.relative_to(REPO)): _calls(p, "TeleopSystem")
        for p in _python_files("teleop_gym", "benchmarks", "baselines")
    }
    found = {k: v for k, v in found.items() if v}
    assert list(found) == ["teleop_gym/config.py"], found


def test_one_instability_criterion():
    """No module but metrics.py compares |X| with the stability bound itself."""
    offenders = []
    for p in _python_files("teleop_gym", "benchmarks", "baselines"):
        if p.name == "metrics.py":
            continue
        text = p.read_text()
        # the criteria there were before: |dq_s| > 1e3, |X| against the bound written out
        patterns = (r"dq\w*\W.*>\s*1e3", r"stability_bound\s*\*\*\s*2", r"norm\(x\)\s*>=",
                    r"STABILITY_BOUND\s*\*")  # fmt: skip
        if any(re.search(pattern, text) for pattern in patterns):
            offenders.append(str(p.relative_to(REPO)))
    assert not offenders, offenders


def test_both_plants_satisfy_the_contract_with_the_same_keywords():
    for backend in ("numpy", "pybullet"):
        plant = make_plant(backend, wall=True, wall_friction=0.5, dt=1e-3)
        try:
            assert isinstance(plant, Plant)
            plant.reset([0.1, 1.0], [0.1, 1.0])
            plant.step(np.zeros(2), np.zeros(2))
            state = plant.state()
            assert type(state).__name__ == "PlantState" and state.q_s.shape == (2,)
            assert plant.tau_env().shape == (2,) and plant.contact_force().shape == (3,)
            assert plant.render_rgb(64, 36).shape == (36, 64, 3)
        finally:
            plant.close()
    with pytest.raises(ValueError, match="unknown plant keyword"):
        make_plant("numpy", wall_x=0.4)
    with pytest.raises(ValueError, match="backend must be one of"):
        make_plant("no_such_engine")


def test_a_third_backend_is_one_file():
    register_plant("toy", ToyPlant)
    assert "toy" in backends()
    env = gym.make("PredPDTeleop-v0", backend="toy", duration=1.0)
    try:
        obs, _ = env.reset(seed=0)
        assert isinstance(env.unwrapped.system.plant, ToyPlant)
        assert isinstance(env.unwrapped.system.plant, Plant)
        for _ in range(100):
            obs, *_ = env.step(np.zeros(2, dtype=np.float32))
        assert np.all(np.isfinite(obs))
    finally:
        env.close()
    # the same free-motion run on the toy plant (explicit Euler) and the numpy plant
    # (semi-implicit Euler): close, but not the same numbers
    toy = run_scenario("case1.1", "pd", backend="toy", duration=3.0, delay_free_partner=False)
    ref = run_scenario("case1.1", "pd", backend="numpy", duration=3.0, delay_free_partner=False)
    a, b = toy.metrics["rms_coordination_error"], ref.metrics["rms_coordination_error"]
    assert a != b and abs(a - b) < 0.02 * b


def test_config_parses_once_and_the_twin_is_the_same_system_at_zero_delay():
    config = TeleopConfig.make("case2.2", gains={"Kp": np.diag([5.0, 2.0])}, backend="numpy")
    assert config.wall and config.delay == "case2" and config.duration == 42.0
    twin = delay_free_twin(config)
    assert twin.delay == 0.0 and twin.gains is config.gains and twin.wall == config.wall
    system = build_system(twin)
    try:
        assert system.channel.t_max == 0.0
        assert system.controller.master.gains is config.gains
    finally:
        system.close()
    with pytest.raises(ValueError, match="unknown gains key"):
        TeleopConfig.make(gains={"Kq": 1})
    with pytest.raises(ValueError, match="wall_stiffness"):
        TeleopConfig.make(wall_stiffness=-1.0)


def test_a_controller_that_diverges_at_once_is_an_unstable_run_not_a_crash():
    from teleop_gym.control import Controller, Half

    class Broken(Half):
        def reset(self, handshake):
            pass

        def emit(self, view):
            return np.zeros(0)

        def act(self, view, packet):
            return np.array([np.inf, 0.0])

    res = run_scenario(
        "case1.1", Controller(Broken("master"), Broken("slave"), "broken"), backend="numpy",
        duration=0.5,
    )  # fmt: skip
    assert res.metrics["stable"] is False
    assert res.info["termination_reason"].startswith("unstable: non-finite torque at t = 0.000")

    def broken():
        return Controller(Broken("master"), Broken("slave"), "broken")

    env = gym.make("PredPDTeleop-v0", backend="numpy", controller=broken)
    try:
        env.reset(seed=0)
        *_, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert terminated and "non-finite torque" in info["termination_reason"]
    finally:
        env.close()


def test_bad_inputs_of_the_new_api_are_named():
    with pytest.raises(ValueError, match="duration must be at least one control tick"):
        TeleopConfig.make(duration=0.0004)
    plant = make_plant("numpy")
    with pytest.raises(ValueError, match="q_master must be 2 finite numbers"):
        plant.reset([0.0, 0.0, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="q_master must be 2 finite numbers"):
        plant.reset([np.nan, 0.0], [0.0, 0.0])
    from teleop_gym.system import Role

    system = build_system(TeleopConfig.make(backend="numpy"))
    try:
        sc = system.operator and TeleopConfig.make().scenario
        system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
        with pytest.raises(ValueError, match="torque of the residual role"):
            system.tick(None, Role("residual", "slave"))
    finally:
        system.close()
    with pytest.raises(ValueError, match="needs backend='pybullet'"):
        gym.make("PredPDTeleop-v0", backend="numpy", render_mode="human")
    from teleop_gym.tasks import TASKS

    with pytest.raises(ValueError, match="press target"):
        TASKS["press"].check_target(True, None)


def test_an_early_stopped_run_is_measured_up_to_where_it_stopped():
    from teleop_gym.runner import summarize_series

    res = run_scenario("case1.2", "pd", backend="numpy", duration=12.0, delay_free_partner=False)
    series = {k: v.copy() for k, v in res.series.items()}
    for v in series.values():
        v[11000:] = np.nan  # as _record leaves a run that became unstable at 11 s
    summary = summarize_series("case1.2", series, None, 12.0)
    from teleop_gym import metrics

    keep = slice(0, 11000)
    names = ("t", "q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env")
    expected = metrics.summarize(
        {k: res.series[k][keep] for k in names}, window=(0.0, 34.0), contact_window=(8.0, 10.999)
    )  # the scenario's contact window (8, 31 s), cut where the run stopped
    got = summary["static_force_reflection_error"]
    assert math.isfinite(got) and got == expected["static_force_reflection_error"]
    assert summary["stable"] is False
