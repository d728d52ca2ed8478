# Tests of teleop_gym.metrics against hand-made series with known answers.
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from teleop_gym import metrics

DT = 1e-3


def _time(duration: float) -> np.ndarray:
    return np.arange(round(duration / DT) + 1) * DT


def _sine(t: np.ndarray, amplitude: float, omega: float = 2 * np.pi) -> np.ndarray:
    return amplitude * np.column_stack([np.sin(omega * t), np.zeros_like(t)])


# --- coordination error and RMS --------------------------------------------------------------


def test_identical_series_have_zero_error():
    t = _time(10.0)
    q = _sine(t, 0.3) + 0.1
    assert np.all(metrics.coordination_error(q, q) == 0.0)
    assert metrics.rms_coordination_error(t, q, q) == 0.0
    assert metrics.final_coordination_error(t, q, q, t_release=4.0) == 0.0
    dev = metrics.delay_free_deviation(q, q, q, q)
    assert (dev.master, dev.slave, dev.combined) == (0.0, 0.0, 0.0)
    z = np.column_stack([q, q])
    assert metrics.prediction_error_rms(z, z) == 0.0


def test_constant_offset_gives_its_norm():
    t = _time(2.0)
    q_s = _sine(t, 0.5)
    q_m = q_s + np.array([0.03, 0.04])
    np.testing.assert_allclose(metrics.coordination_error(q_m, q_s), 0.05, rtol=1e-12)
    assert metrics.rms_coordination_error(t, q_m, q_s) == pytest.approx(0.05, rel=1e-12)
    assert metrics.rms(np.tile([0.03, 0.04], (7, 1))) == pytest.approx(0.05, rel=1e-15)


def test_sinusoid_rms_is_amplitude_over_sqrt2():
    t = _time(10.0)[:-1]  # ten whole periods, no repeated end point
    amplitude = 0.2
    e = _sine(t, amplitude)
    assert metrics.rms(e) == pytest.approx(amplitude / math.sqrt(2), rel=1e-9)
    assert metrics.rms(e[:, 0]) == pytest.approx(amplitude / math.sqrt(2), rel=1e-9)
    assert metrics.rms_coordination_error(t, e, np.zeros_like(e)) == pytest.approx(
        amplitude / math.sqrt(2), rel=1e-9
    )


def test_rms_coordination_error_uses_only_the_window():
    t = _time(10.0)
    q_s = np.zeros((t.size, 2))
    q_m = np.where((t >= 2.0)[:, None], [0.0, 0.1], [5.0, 0.0])
    assert metrics.rms_coordination_error(t, q_m, q_s, window=(2.0, 8.0)) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="no sample"):
        metrics.rms_coordination_error(t, q_m, q_s, window=(20.0, 30.0))


def test_window_mask_is_closed_interval():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(metrics.window_mask(t, 1.0, 2.0), [False, True, True, False])
    np.testing.assert_array_equal(metrics.window_mask(t, 2.5, math.inf), [0, 0, 0, 1])
    with pytest.raises(ValueError, match="start <= end"):
        metrics.window_mask(t, 2.0, 1.0)


def test_rms_of_empty_mask_is_nan():
    assert math.isnan(metrics.rms(np.ones((5, 2)), np.zeros(5, dtype=bool)))


def test_rms_mask_must_be_boolean():
    with pytest.raises(ValueError, match="boolean"):
        metrics.rms(np.ones(3), np.array([0, 1, 2]))


# --- final coordination error ----------------------------------------------------------------


def test_final_coordination_error_is_mean_over_last_second():
    t = _time(30.0)
    q_s = np.zeros((t.size, 2))
    # Decays after release at 20 s; over the last second |e| is 0.01 on [29, 29.5), 0.03 after.
    q_m = np.zeros((t.size, 2))
    q_m[t < 20.0, 1] = 1.0
    q_m[(t >= 29.0) & (t < 29.5), 1] = 0.01
    q_m[t >= 29.5, 1] = 0.03
    value = metrics.final_coordination_error(t, q_m, q_s, t_release=20.0)
    assert value == pytest.approx((500 * 0.01 + 501 * 0.03) / 1001)


def test_final_coordination_error_requires_settle_time():
    t = _time(24.0)
    q = np.zeros((t.size, 2))
    assert metrics.final_coordination_error(t, q, q, t_release=19.0) == 0.0  # exactly 5 s
    with pytest.raises(ValueError, match="settle"):
        metrics.final_coordination_error(t, q, q, t_release=20.0)
    with pytest.raises(ValueError, match="settle"):
        metrics.final_coordination_error(t, q, q, t_release=10.0, settle=15.0)


# --- delay-free deviation --------------------------------------------------------------------


def test_delay_free_deviation_known_values():
    n = 100
    q_free = np.zeros((n, 2))
    q_m = q_free + [0.03, 0.04]  # 0.05
    q_s = q_free + [0.0, 0.12]  # 0.12
    dev = metrics.delay_free_deviation(q_m, q_s, q_free, q_free)
    assert dev.master == pytest.approx(0.05)
    assert dev.slave == pytest.approx(0.12)
    assert dev.combined == pytest.approx(0.13)


def test_delay_free_deviation_mask_and_shapes():
    q = np.zeros((10, 2))
    q_s = q.copy()
    q_s[5:] = 1.0
    mask = np.arange(10) < 5
    assert metrics.delay_free_deviation(q, q_s, q, q, mask).slave == 0.0
    with pytest.raises(ValueError, match="q_s_free"):
        metrics.delay_free_deviation(q, q, q, np.zeros((9, 2)))


# --- static windows and force reflection -----------------------------------------------------


def _contact_series():
    """Approach, ramp in (pressing), hold 3 s still, ramp out, free motion; 7 s at 1 kHz."""
    t = _time(7.0)
    ramp_in, hold = t < 1.5, t < 4.5
    dq = np.where(ramp_in[:, None], [0.0, 0.1], [0.0, 0.0])
    dq = np.where(~hold[:, None], [0.0, -0.1], dq)
    tau = np.zeros((t.size, 2))
    tau[:, 1] = np.interp(t, [1.0, 1.5, 4.5, 5.0], [0.0, 1.0, 1.0, 0.0])
    tau[:, 0] = 0.5 * tau[:, 1]
    in_hold = (t >= 1.5) & hold
    return t, dq, tau, in_hold


def test_static_windows_exactly_the_hold():
    t, dq, tau, in_hold = _contact_series()
    mask = metrics.static_windows(t, dq, dq, tau)
    np.testing.assert_array_equal(mask, in_hold)


def test_static_windows_reject_short_pauses_and_free_pauses():
    t, dq, tau, in_hold = _contact_series()
    dq = dq.copy()
    short = (t >= 1.1) & (t < 1.4)  # 0.3 s still while in contact: shorter than min_duration
    free = (t >= 0.2) & (t < 0.9)  # 0.7 s still, but not in contact
    dq[short | free] = 0.0
    mask = metrics.static_windows(t, dq, dq, tau, min_duration=0.5)
    np.testing.assert_array_equal(mask, in_hold)
    assert np.any(metrics.static_windows(t, dq, dq, tau, min_duration=0.25) & short)


def test_static_windows_need_both_sides_still():
    t, dq, tau, in_hold = _contact_series()
    dq_m = dq.copy()
    dq_m[in_hold] = [0.05, 0.0]  # master still drifting
    assert not np.any(metrics.static_windows(t, dq_m, dq, tau))


def test_force_reflection_error_known_value():
    t, dq, tau_env, _ = _contact_series()
    mask = metrics.static_windows(t, dq, dq, tau_env)
    err = metrics.static_force_reflection_error(1.1 * tau_env, tau_env, mask)
    np.testing.assert_allclose(err.per_joint, [0.1, 0.1], rtol=1e-12)
    assert err.norm == pytest.approx(0.1, rel=1e-12)
    exact = metrics.static_force_reflection_error(tau_env, tau_env, mask)
    np.testing.assert_array_equal(exact.per_joint, [0.0, 0.0])


def test_force_reflection_error_is_nan_without_static_contact():
    tau = np.ones((50, 2))
    err = metrics.static_force_reflection_error(tau, tau, np.zeros(50, dtype=bool))
    assert np.all(np.isnan(err.per_joint)) and math.isnan(err.norm)


def test_force_reflection_error_nan_for_unloaded_joint():
    tau_env = np.column_stack([np.zeros(10), np.ones(10)])
    err = metrics.static_force_reflection_error(tau_env + 0.2, tau_env, np.ones(10, dtype=bool))
    assert math.isnan(err.per_joint[0])
    assert err.per_joint[1] == pytest.approx(0.2)


# --- prediction error ------------------------------------------------------------------------


def test_prediction_error_rms_shapes():
    z = np.zeros((20, 8))
    zhat = z.copy()
    zhat[:, 2] = 0.3
    zhat[:, 7] = 0.4
    assert metrics.prediction_error_rms(zhat, z) == pytest.approx(0.5)
    assert metrics.prediction_error_rms(zhat[:, :4], z[:, :4]) == pytest.approx(0.3)
    with pytest.raises(ValueError, match=r"\(N, 4\) or \(N, 8\)"):
        metrics.prediction_error_rms(np.zeros((20, 2)), np.zeros((20, 2)))
    with pytest.raises(ValueError, match="shapes must match"):
        metrics.prediction_error_rms(np.zeros((20, 4)), np.zeros((20, 8)))


# --- stability -------------------------------------------------------------------------------


def test_stability_bounded_run():
    t = _time(5.0)
    q_m = _sine(t, 0.3)
    q_s = q_m + [0.0, 0.4]
    dq_m = np.zeros_like(q_m)
    dq_m[:, 0] = 0.3
    out = metrics.stability(q_m, dq_m, q_s, np.zeros_like(q_m))
    assert out["stable"] is True and out["first_failure"] is None
    assert out["max_abs_X"] == pytest.approx(0.5)  # |(0.3, 0, 0, 0, 0, -0.4)|


def test_stability_detects_nan_at_its_index():
    q = np.zeros((100, 2))
    dq_s = q.copy()
    dq_s[37, 1] = np.nan
    out = metrics.stability(q, q, q, dq_s)
    assert out["stable"] is False
    assert out["first_failure"] == 37
    assert out["max_abs_X"] == math.inf


def test_stability_detects_blow_up_at_its_index():
    t = _time(10.0)
    q_m = np.zeros((t.size, 2))
    q_m[:, 1] = 1e-3 * np.exp(2.0 * t)  # crosses 100 rad at t = ln(1e5) / 2
    q = np.zeros_like(q_m)
    out = metrics.stability(q_m, q, q, q, bound=100.0)
    expected = int(np.argmax(q_m[:, 1] >= 100.0))
    assert out["stable"] is False
    assert out["first_failure"] == expected
    assert t[expected] == pytest.approx(math.log(1e5) / 2, abs=DT)
    assert out["max_abs_X"] == pytest.approx(q_m[-1, 1])


# --- power and energy ------------------------------------------------------------------------


def test_energy_of_constant_power():
    t = _time(3.0)
    tau_op = np.tile([2.0, 1.0], (t.size, 1))
    dq_m = np.tile([0.5, 1.0], (t.size, 1))
    power = metrics.operator_power(tau_op, dq_m)
    np.testing.assert_allclose(power, 2.0)
    np.testing.assert_allclose(metrics.energy(t, power), 2.0 * t, rtol=1e-12, atol=1e-15)


def test_energy_of_linear_power_is_exact():
    t = np.sort(np.random.default_rng(0).uniform(0, 2, 50))
    np.testing.assert_allclose(metrics.energy(t, 3.0 * t), 1.5 * (t**2 - t[0] ** 2), rtol=1e-12)


# --- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: metrics.coordination_error(np.zeros((5, 2)), np.zeros((4, 2))), "shapes"),
        (lambda: metrics.coordination_error(np.zeros((5, 2, 1)), np.zeros((5, 2))), "q_m"),
        (lambda: metrics.rms_coordination_error(np.arange(4.0), *[np.zeros((5, 2))] * 2), "'t': 4"),
        (lambda: metrics.rms(np.ones(4), np.ones(5, dtype=bool)), r"\(4,\)"),
        (lambda: metrics.window_mask(np.array([0.0, 2.0, 1.0]), 0.0, 1.0), "increasing"),
        (lambda: metrics.energy(np.arange(3.0), np.ones(4)), "power"),
        (lambda: metrics.operator_power(np.ones((3, 2)), np.ones((3, 1))), "dq_m"),
        (
            lambda: metrics.static_windows(
                np.arange(3.0), *[np.zeros((3, 2))] * 2, np.ones((4, 2))
            ),
            "tau_env",
        ),
        (lambda: metrics.stability(*[np.zeros((3, 2))] * 3, np.zeros((3, 2)), bound=0.0), "bound"),
        (
            lambda: metrics.static_force_reflection_error(
                np.ones((3, 2)), np.ones((3, 2)), np.ones(2, dtype=bool)
            ),
            "mask",
        ),
    ],
)
def test_validation_errors_name_the_value(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --- summarize -------------------------------------------------------------------------------


def _run(duration: float = 40.0) -> dict[str, np.ndarray]:
    t = _time(duration)
    q_m = np.zeros((t.size, 2))
    q_m[:, 1] = np.where(t < 30.0, 0.05, 0.0)
    q_s = np.zeros_like(q_m)
    dq = np.zeros_like(q_m)
    tau_env = np.zeros_like(q_m)
    contact = (t >= 5.0) & (t <= 25.0)
    tau_env[contact, 1] = 1.0
    return {
        "t": t,
        "q_m": q_m,
        "dq_m": dq,
        "q_s": q_s,
        "dq_s": dq,
        "tau_op": 1.2 * tau_env,
        "tau_env": tau_env,
    }


def test_summarize_keys_values_and_nans():
    out = metrics.summarize(_run(), window=(0.0, 30.0), t_release=30.0)
    assert tuple(out) == metrics.SUMMARY_KEYS + metrics.OUTCOME_KEYS
    assert set(metrics.UNITS) == set(metrics.SUMMARY_KEYS)
    assert out["rms_coordination_error"] == pytest.approx(0.05, rel=1e-3)
    assert out["final_coordination_error"] == 0.0
    assert out["static_force_reflection_error"] == pytest.approx(0.2)
    assert math.isnan(out["rms_delay_free_deviation"])
    assert math.isnan(out["rms_prediction_error"])
    assert out["stable"] is True
    assert out["max_abs_X"] == pytest.approx(0.05)
    assert all(isinstance(v, (float, bool)) for v in out.values())


def test_summarize_optional_series_and_no_release():
    run = _run()
    n = run["t"].size
    run["q_m_free"] = run["q_m"]
    run["q_s_free"] = run["q_s"] + [0.0, 0.01]
    run["z"] = np.zeros((n, 8))
    run["zhat"] = np.full((n, 8), 0.5)
    out = metrics.summarize(run, contact_window=(30.0, 40.0))
    assert out["rms_delay_free_deviation"] == pytest.approx(0.01)
    assert out["rms_prediction_error"] == pytest.approx(0.5 * math.sqrt(8))
    assert math.isnan(out["final_coordination_error"])
    assert math.isnan(out["static_force_reflection_error"])  # contact lies outside the window


def test_summarize_rejects_incomplete_series():
    run = _run()
    del run["tau_env"]
    with pytest.raises(ValueError, match="tau_env"):
        metrics.summarize(run)
    run = _run()
    run["zhat"] = np.zeros((run["t"].size, 8))
    with pytest.raises(ValueError, match="'z'"):
        metrics.summarize(run)
    with pytest.raises(ValueError, match="settle"):
        metrics.summarize(_run(), t_release=38.0)


# --- properties ------------------------------------------------------------------------------

_finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
_series = arrays(np.float64, st.tuples(st.integers(1, 40), st.integers(1, 3)), elements=_finite)


@given(_series)
def test_rms_is_nonnegative_and_at_most_max_norm(x):
    value = metrics.rms(x)
    assert value >= 0.0
    assert value <= np.max(np.linalg.norm(x, axis=1)) * (1 + 1e-12)


@given(_series, st.floats(min_value=-1e3, max_value=1e3, allow_nan=False))
def test_rms_is_absolutely_homogeneous(x, c):
    assert metrics.rms(c * x) == pytest.approx(abs(c) * metrics.rms(x), rel=1e-9)


@given(_series)
def test_coordination_error_is_symmetric_and_zero_on_self(x):
    y = x[::-1].copy()
    np.testing.assert_array_equal(
        metrics.coordination_error(x, y), metrics.coordination_error(y, x)
    )
    assert np.all(metrics.coordination_error(x, x) == 0.0)


@pytest.mark.parametrize(
    ("x", "expected"),
    [
        (1e200 * np.array([1.0, -1.0, 1.0]), 1e200),
        (1e-200 * np.array([1.0, -1.0, 1.0]), 1e-200),
        (1e-200 * np.tile([0.6, 0.8], (3, 1)), 1e-200),
    ],
)
def test_rms_neither_underflows_nor_overflows(x, expected):
    assert metrics.rms(x) == pytest.approx(expected, rel=1e-12)


# --- the literature's measures (docs/design.md section 16) -----------------------------------


def test_coupling_torque_recovers_the_torque_that_drove_the_layer() -> None:
    """Drive the layer's zero-order-hold step with known coupling torques: recovered exactly."""
    from teleop_gym.control.gains import Gains
    from teleop_gym.control.impedance import zoh

    g = Gains()
    dt = 1e-3
    phi, gam = zoh(g.Mbar_s, g.Bbar_s, dt)
    rng = np.random.default_rng(3)
    n = 400
    u = rng.normal(size=(n, 2))
    tau_ext = rng.normal(size=(n, 2))
    z = np.zeros((n, 4))
    for k in range(n - 1):
        z[k + 1] = phi @ z[k] + gam @ (u[k] - tau_ext[k])  # the slave: sign -1
    got = metrics.coupling_torque(z, tau_ext, g.Mbar_s, g.Bbar_s, dt, -1.0)
    np.testing.assert_allclose(got[:-1], u[:-1], atol=1e-9)
    assert np.isnan(got[-1]).all()
    # energy into the network: a coupling that only takes energy out of the sides stores it
    e = metrics.network_energy(dt, z[:, 2:], -z[:, 2:], z[:, 2:], -z[:, 2:])
    assert (np.diff(e) >= 0).all() and e[-1] > 0


def test_stiffness_and_lowpass() -> None:
    depth = np.array([-0.01, 0.001, 0.002, 0.004])
    force = 5000.0 * depth
    assert metrics.stiffness(force, depth) == pytest.approx(5000.0)  # samples past the wall
    assert math.isnan(metrics.stiffness(force, -np.abs(depth)))
    t = np.arange(3000) * 1e-3
    x = np.random.default_rng(0).normal(size=(3000, 2))
    for width in (1.0, 0.01):
        n = int(round(width / 1e-3))
        ref = np.stack([np.convolve(x[:, j], np.ones(n) / n, mode="same") for j in range(2)], 1)
        got = metrics._lowpass(t, x, width)
        inner = slice(n, -n)  # where the box is whole
        np.testing.assert_allclose(got[inner], ref[inner], atol=1e-12)
        np.testing.assert_allclose(got[0], x[: (n - 1) // 2 + 1].mean(axis=0), atol=1e-12)


def test_the_slave_meets_the_walls_stiffness_and_the_operator_a_softer_one() -> None:
    """Physics: in static contact the slave's hand force over its depth past the wall face is
    the wall's stiffness (F = k x penetration, 5000 N/m by default); the operator, coupled
    through Kp, feels a much softer wall (transparency well below 1); the energy the wall
    received is small and positive; PD's network stores energy (passive)."""
    from teleop_gym.config import TeleopConfig
    from teleop_gym.runner import run_config

    cfg = TeleopConfig.make("case1.2", controller="pd", backend="numpy", delay=0.1,
                            duration=14.0)  # fmt: skip
    m = run_config(cfg, 0, delay_free_partner=False).metrics
    assert m["environment_stiffness"] == pytest.approx(cfg.wall_stiffness, rel=0.02)
    assert 0.0 < m["transparency_static"] < 0.1
    assert m["transparency_lowfreq"] == pytest.approx(m["transparency_static"], rel=0.2)
    assert m["energy_environment"] > 0 and m["energy_operator"] > m["energy_environment"]
    assert m["energy_network_min"] == 0.0 and m["energy_network_final"] > 0
    assert m["rms_force_error_contact"] < 0.1 and m["peak_force_error_contact"] > 0
    assert m["rms_position_error_free"] > 0 and m["peak_position_error_free"] > 0


def test_the_network_energy_of_a_controller_object_uses_its_own_gains() -> None:
    """A user's Controller built with other target dynamics than the config's gains: the
    network energy inverts the halves' own Mbar, Bbar (the run's), as the same controller
    built by name from the config does."""
    from teleop_gym.config import TeleopConfig
    from teleop_gym.control import make_controller
    from teleop_gym.runner import run_config

    gains = {"Mbar_m": [3.0, 1.0], "Mbar_s": [3.0, 1.0], "Bbar_m": [2.0, 0.8],
             "Bbar_s": [2.0, 0.8]}  # fmt: skip
    kw = {"backend": "numpy", "delay": 0.2, "duration": 4.0}
    by_name = run_config(TeleopConfig.make("case1.1", controller="pd", gains=gains, **kw), 0,
                         delay_free_partner=False).metrics  # fmt: skip
    obj = run_config(TeleopConfig.make("case1.1", controller=make_controller("pd", gains=gains),
                                       **kw), 0, delay_free_partner=False).metrics  # fmt: skip
    assert by_name["energy_network_final"] > 0
    assert obj["energy_network_final"] == by_name["energy_network_final"]
    assert obj["energy_network_min"] == by_name["energy_network_min"]


def _measures(**over) -> dict:
    base = {"stable": True, "max_abs_X": 0.5, "growth_ratio": 1.0, "late_peak_X": 0.5,
            "residual_motion": 0.001, "residual_decay": 0.3, "residual_reversals": 0,
            "rms_force_error_contact": 0.03,
            "rms_force_contact": 0.45, "rms_position_error_free": 0.05,
            "rms_motion_free": 0.3}  # fmt: skip
    base.update(over)
    return base


def test_outcome_takes_the_first_rule_that_applies() -> None:
    """Each outcome of design section 18.1 at its threshold, the worse rule first, and a NaN
    measure (no release, no contact) neither triggers nor hides the others."""
    o = metrics.outcome
    assert o(_measures(), contact=True) == "stable"
    assert o(_measures(), contact=False) == "stable"
    assert o(_measures(stable=False), contact=True) == "diverged"
    assert o(_measures(max_abs_X=math.inf), contact=True) == "diverged"
    assert o(_measures(growth_ratio=2.0, late_peak_X=0.5), contact=True) == "growing"
    assert o(_measures(growth_ratio=2.0, late_peak_X=0.49), contact=True) == "stable"  # ripple
    assert o(_measures(growth_ratio=1.99, late_peak_X=5.0), contact=True) == "stable"
    ring = {"residual_motion": 0.05, "residual_decay": 0.5, "residual_reversals": 3}
    assert o(_measures(**ring), contact=True) == "oscillating"
    assert o(_measures(**dict(ring, residual_decay=0.49)), contact=True) == "stable"  # dies out
    assert o(_measures(**dict(ring, residual_reversals=2)), contact=True) == "stable"  # coasts
    assert o(_measures(residual_motion=math.nan), contact=True) == "stable"
    assert o(_measures(rms_force_error_contact=0.45), contact=True) == "degraded"
    assert o(_measures(rms_force_error_contact=math.nan), contact=True) == "degraded"  # no touch
    assert o(_measures(rms_force_error_contact=math.nan), contact=False) == "stable"
    assert o(_measures(rms_position_error_free=0.3), contact=False) == "degraded"
    # the worse outcome wins where several apply
    assert o(_measures(growth_ratio=3.0, **ring), contact=True) == "growing"  # fmt: skip


def test_outcome_measures_of_a_growing_and_a_ringing_series() -> None:
    """summarize() measures the envelope growth over the growth window and the residual
    motion after release on series whose answers are known."""
    t = np.arange(0.0, 42.0, 1e-3)
    grow = np.where(t < 34.0, np.exp((t - 5.0) / 8.0) * 0.01 * np.sin(2 * np.pi * t), 0.0)
    ring = np.where(t > 34.0, 0.2 * np.sin(2 * np.pi * t), 0.0)  # a limit cycle after release
    zero = np.zeros((t.size, 2))
    for signal, growth, residual in ((grow, True, False), (ring, False, True)):
        q = np.column_stack([signal, np.zeros_like(t)])
        dq = np.column_stack([np.gradient(signal, t), np.zeros_like(t)])
        s = {"t": t, "q_m": q, "dq_m": dq, "q_s": zero, "dq_s": zero, "tau_op": zero,
             "tau_env": zero}  # fmt: skip
        m = metrics.summarize(s, window=(0.0, 34.0), t_release=34.0, growth_window=(5.0, 32.0))
        assert math.isfinite(m["growth_ratio"]) and math.isfinite(m["residual_motion"])
        assert (m["growth_ratio"] >= metrics.GROWTH_RATIO) is growth
        assert (m["residual_motion"] >= metrics.RESIDUAL_MOTION) is residual
        if residual:  # a sustained 1 Hz sine: the same RMS in both windows, 12 reversals in 6 s
            assert m["residual_decay"] == pytest.approx(1.0, abs=0.01)
            assert m["residual_reversals"] in (11.0, 12.0, 13.0)
