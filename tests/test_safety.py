"""The residual's safety layer (issue 36): a passivity observer of the energy the residual
injects at its side and the rule that keeps it within a budget (control/residual.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_gym.control import make_controller, with_residual
from teleop_gym.runner import run_scenario

BUDGET = 0.5  # J


def energy_pump(obs: np.ndarray) -> np.ndarray:
    """An adversarial residual: full torque along the side's own velocity (obs[2:4] = dq), a
    negative damping that pumps energy into the arm every tick."""
    return np.sign(np.asarray(obs[2:4], dtype=float))


def _run(policy, budget, duration=6.0, scenario="case1.1", seed=1):
    ctrl = with_residual(make_controller("predictive_pd"), policy, side="slave",
                         scale=(60.0, 30.0), ticks_per_action=1,
                         energy_budget=budget)  # fmt: skip
    result = run_scenario(scenario, ctrl, seed, backend="numpy", duration=duration,
                          delay_free_partner=False)  # fmt: skip
    return result, ctrl.slave


def test_bounded_residual_keeps_the_energy_budget_where_the_unbounded_one_diverges():
    free, free_half = _run(energy_pump, None)
    bounded, half = _run(energy_pump, BUDGET)
    reference = run_scenario("case1.1", "predictive_pd", 1, backend="numpy", duration=6.0,
                             delay_free_partner=False)  # fmt: skip
    # unbounded: the pump injects hundreds of J and the loop leaves |X| < 100
    assert free.metrics["stable"] is False
    assert free_half.energy_max > 100 * BUDGET
    # bounded: the observed energy never passes the budget, the run stays bounded, near the
    # reference's own |X| (a residual of at most BUDGET J cannot move it far)
    assert half.energy_max <= BUDGET + 1e-12
    assert half.energy_max > 0.9 * BUDGET  # the pump does reach the budget: the rule acted
    assert half.cut_ticks > 0
    assert bounded.metrics["stable"] is True
    ref_x = reference.metrics["max_abs_X"]
    assert math.isfinite(ref_x) and bounded.metrics["max_abs_X"] < ref_x + 10.0


def test_zero_budget_lets_the_residual_only_dissipate():
    def damper(obs):  # a residual against the velocity: it only dissipates
        return -np.sign(np.asarray(obs[2:4], dtype=float))

    _, pump = _run(energy_pump, 0.0, duration=2.0)
    _, damp = _run(damper, 0.0, duration=2.0)
    assert pump.energy_max <= 0.0 and pump.cut_ticks > 0
    assert damp.energy < -0.1 and damp.cut_ticks == 0  # dissipation is never cut


def test_zero_residual_with_the_safety_layer_is_the_reference_bit_for_bit():
    def zero(obs):
        return np.zeros(2)

    # the reference as a Controller instance (by name the runner builds it on another path,
    # which differs from any instance's run by rounding, 6e-15 rad here)
    ref = run_scenario("case1.2", make_controller("predictive_pd"), 3, backend="numpy",
                       duration=8.0, delay_free_partner=False)  # fmt: skip
    ctrl = with_residual(make_controller("predictive_pd"), zero, side="master",
                         scale=(4.0, 2.0), energy_budget=BUDGET)  # fmt: skip
    got = run_scenario("case1.2", ctrl, 3, backend="numpy", duration=8.0,
                       delay_free_partner=False)  # fmt: skip
    # (the runner records zhat only of a bare predictive PD half, not through a wrapper)
    shared = set(got.series) & set(ref.series)
    assert {"q_m", "q_s", "dq_m", "dq_s", "tau_m", "tau_s", "tau_op", "tau_env"} <= shared
    for key in shared:
        assert np.array_equal(got.series[key], ref.series[key], equal_nan=True), key
    assert ctrl.master.energy == 0.0 and ctrl.master.cut_ticks == 0


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, "1"])
def test_bad_budget_is_refused(bad):
    with pytest.raises(ValueError, match="energy_budget"):
        with_residual(make_controller("pd"), energy_pump, energy_budget=bad)
