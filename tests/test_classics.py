"""The literature's classics (``teleop_gym/control/classics.py``) hold their defining properties.

Every run is on the numpy plant with a fixed seed. ``WORST`` is the worst cell of the classics'
grid: a time-varying delay ``0.55 + 0.22 sin t`` (T* = 0.77 s, the 1.1 s round trip of
benchmarks.grid) with 50 % Bernoulli loss each way.
Figures quoted in comments were measured with these exact runs.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from teleop_gym.arm import ArmParams
from teleop_gym.config import TeleopConfig, build_system
from teleop_gym.control import (
    CLASSICS,
    SmithMasterHalf,
    SmithSlaveHalf,
    make_controller,
    pd_damping_condition,
)
from teleop_gym.runner import run_config

THETA = ArmParams().theta
WORST = {"delay": {"type": "sinusoid", "mean": 0.55, "amplitude": 0.22}, "loss": 0.5}
TOL = 1e-12  # J: rounding of the energy sums


def _system(scenario, controller, delay, duration, seed=0):
    """A built and reset system (scripted operator without noise) and its config."""
    cfg = TeleopConfig.make(
        scenario,
        controller=controller,
        backend="numpy",
        delay=delay,
        duration=duration,
        operator_noise=0.0,
    )
    # the Python halves, read tick by tick: the reference implementation, which
    # tests/test_compiled.py holds the compiled tick to
    system = build_system(cfg, compiled=False)
    system.reset(np.random.default_rng(seed), cfg.scenario.q0_master, cfg.scenario.q0_slave)
    return cfg, system


def _halves(system):
    return system.controller.master, system.controller.slave


# --- layouts ------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore:PD \\+ damping gain condition")  # T* = 0.77 s: it fails
@pytest.mark.parametrize("name", CLASSICS)
@pytest.mark.parametrize("delay", [0.0, WORST], ids=["zero_delay", "worst"])
def test_packet_and_state_layouts_match_their_field_names(name, delay):
    cfg, system = _system("case1.2", name, delay, 1.0)
    for _ in range(cfg.n_ticks):
        tick = system.tick()
        assert np.all(np.isfinite(tick.tau_m)) and np.all(np.isfinite(tick.tau_s))
    # each half's packet, as the other side received it, and its state
    for half, packet in zip(_halves(system), (tick.packet_s, tick.packet_m), strict=True):
        assert packet is not None
        assert packet.payload.shape == (half.packet_size,) == (len(half.packet_fields),)
        assert half.state().shape == (len(half.state_fields),)
        assert np.all(np.isfinite(half.state()))


# --- TDPA ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tdpa_runs():
    """TDPA under WORST: case1.1 for 10 s and case1.2 to 33 s (through the start of the retract
    at 32 s, where the passivity controller first has to act: before it the observer margin is
    never used up, the dissipation is ~1e-23 J, rounding). Per tick, after the tick, per side
    (master, slave): observer, E_in, E_out, newest remote E_in, dissipated."""
    runs = {}
    for scenario, duration in (("case1.1", 10.0), ("case1.2", 33.0)):
        cfg, system = _system(scenario, "tdpa", WORST, duration)
        halves = _halves(system)
        rec = {key: np.empty((cfg.n_ticks, 2)) for key in ("W", "E_in", "E_out", "rx", "diss")}
        for k in range(cfg.n_ticks):
            system.tick()
            for i, h in enumerate(halves):
                rec["W"][k, i] = h.observer()
                rec["E_in"][k, i] = h.energy_in
                rec["E_out"][k, i] = h.energy_out
                rec["rx"][k, i] = h.remote_energy_in
                rec["diss"][k, i] = h.dissipated
        rec["min_observer"] = np.array([h.min_observer for h in halves])
        runs[scenario] = rec
    return runs


@pytest.mark.parametrize("scenario", ["case1.1", "case1.2"])
def test_tdpa_observer_never_negative_under_worst_cell(tdpa_runs, scenario):
    rec = tdpa_runs[scenario]
    # measured: min W = 0.0 J on both sides in both runs (W = 0 until energy has arrived)
    assert rec["W"].min() >= -TOL
    assert np.all(rec["min_observer"] >= -TOL)
    assert np.all(rec["min_observer"] <= rec["W"].min(axis=0) + TOL)
    np.testing.assert_allclose(rec["W"], rec["rx"] - rec["E_out"], rtol=0, atol=0)
    for key in ("E_in", "E_out", "rx", "diss"):
        assert np.all(np.diff(rec[key], axis=0) >= 0.0), key  # sums of nonnegative terms
    # the network is passive: what a side took out never exceeds what the other put in
    assert np.all(rec["E_out"][:, 0] <= rec["E_in"][:, 1] + TOL)
    assert np.all(rec["E_out"][:, 1] <= rec["E_in"][:, 0] + TOL)
    # energy did flow: the observer was exercised, not vacuously zero
    # (measured: case1.1 master E_in 2.31 J, slave E_out 0.328 J; case1.2 0.232 / 0.033 J)
    assert rec["E_in"][-1, 0] > 0.1 and rec["E_out"][-1, 1] > 0.01


def test_tdpa_passivity_controller_acts_at_retract(tdpa_runs):
    contact = tdpa_runs["case1.2"]["diss"]
    # measured: master dissipates 1.15e-3 J between 32.55 and 33 s of case1.2; before the
    # retract (and in all of the 10 s of case1.1) at most ~1e-23 J, rounding
    assert contact[-1, 0] > 1e-3
    assert contact[32_000, 0] < 1e-9  # nothing to do before the retract
    # and it holds the master's observer at its limit: W = 1.2e-14 J at 33 s (E_out 5.1e-3 J)
    assert 0.0 <= tdpa_runs["case1.2"]["W"][-1, 0] < 1e-9


def test_plain_pd_observer_goes_negative_where_tdpa_acts():
    """Without the passivity controller (plain "pd", same channel draws) the same observer,
    computed from the PD coupling's own port flows, goes negative at the retract."""
    cfg, system = _system("case1.2", "pd", WORST, 33.0)
    n = cfg.n_ticks
    e_in = np.zeros((2, n + 1))  # [side, k]: the sums over ticks < k, what a packet of stamp k
    e_out = np.zeros((2, n + 1))  # would carry (emit comes before act)
    for i, half in enumerate(_halves(system)):
        act = half.act

        def metered(view, packet, i=i, half=half, act=act):
            remote = half.remote_z if packet is None else packet.payload
            z_d = half.layer.z_d  # the PD coupling Kp (q_r - q_d) + Kd (dq_r - dq_d)
            g = half.gains
            c1, c2 = g.Kp @ (remote[:2] - z_d[:2]) + g.Kd @ (remote[2:] - z_d[2:])
            _, _, v1, v2 = z_d.tolist()
            flow = half.dt * (c1 * v1 + c2 * v2)  # J out of the network into this side
            k = view.tick
            e_in[i, k + 1] = e_in[i, k] + max(-flow, 0.0)
            e_out[i, k + 1] = e_out[i, k] + max(flow, 0.0)
            return act(view, packet)

        half.act = metered
    w = np.empty((n, 2))
    for k in range(n):
        tick = system.tick()
        for i, packet in enumerate((tick.packet_m, tick.packet_s)):
            remote_in = 0.0 if packet is None else e_in[1 - i, packet.stamp]
            w[k, i] = remote_in - e_out[i, k + 1]
    # measured: master min W = -0.95e-3 J at t = 32.66 s (slave -1e-23 J, rounding)
    assert w[:, 0].min() < -5e-4
    assert 32.0 < np.argmin(w[:, 0]) * cfg.dt < 33.0
    assert w[:32_000].min() > -1e-9


# --- PD + damping -------------------------------------------------------------------------


def test_pd_damping_condition_matches_hand_computation():
    kp, b_m, b_s = np.diag([6.0, 2.0]), np.diag([3.0, 1.0]), np.diag([2.0, 1.5])
    c = pd_damping_condition(kp, b_m, b_s, (0.3, 0.4))
    # 4 B_m B_s = (24, 6), (T_f^2 + T_b^2) Kp^2 = 0.25 (36, 4)
    assert c.ratio == pytest.approx((24 / 9, 6 / 1), rel=1e-12)
    assert c.holds
    assert c.delay_bounds == (0.3, 0.4)
    # equal bounds T: 2 T^2 Kp^2 < 4 B_m B_s, T < sqrt(2 B_m B_s) / Kp = (sqrt(12)/6, sqrt(3)/2)
    assert c.max_delay == pytest.approx(min(math.sqrt(12) / 6, math.sqrt(3) / 2), rel=1e-12)
    assert c.max_delay == pytest.approx(1 / math.sqrt(3), rel=1e-12)

    # the brief's example: B = diag(3, 1) both sides, ratio 1 / (T_f^2 + T_b^2) on both joints
    same = pd_damping_condition(kp, b_m, b_m, (0.6, 0.7))
    assert same.ratio == pytest.approx((1 / 0.85, 1 / 0.85), rel=1e-12)
    assert same.holds
    assert same.max_delay == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    assert not pd_damping_condition(kp, b_m, b_m, (0.8, 0.8)).holds  # ratio 1 / 1.28

    md = c.max_delay
    assert pd_damping_condition(kp, b_m, b_s, (md * (1 - 1e-9),) * 2).holds
    assert not pd_damping_condition(kp, b_m, b_s, (md * (1 + 1e-9),) * 2).holds
    # only T_f^2 + T_b^2 matters: all of it on one side
    assert pd_damping_condition(kp, b_m, b_s, (0.0, math.sqrt(2) * md * (1 - 1e-9))).holds
    assert not pd_damping_condition(kp, b_m, b_s, (0.0, math.sqrt(2) * md * (1 + 1e-9))).holds
    zero = pd_damping_condition(kp, b_m, b_s, (0.0, 0.0))
    assert zero.holds and zero.ratio == (math.inf, math.inf)
    assert "holds" in str(c) and "does NOT hold" not in str(c)


@pytest.mark.parametrize(
    "args, match",
    [
        (([[6.0, 1.0], [1.0, 2.0]], np.eye(2), np.eye(2), (0.1, 0.1)), "Kp must be a diagonal"),
        ((np.eye(2), [[1.0, 0.2], [0.2, 1.0]], np.eye(2), (0.1, 0.1)), "B_m must be a diagonal"),
        ((np.eye(2), np.eye(2), np.diag([1.0, 1.0, 1.0]), (0.1, 0.1)), "B_s must be a diagonal"),
        ((np.eye(2), np.eye(2), np.eye(2), (-0.1, 0.1)), r"T\*_f must be >= 0 s.*-0.1"),
        ((np.eye(2), np.eye(2), np.eye(2), (0.1, math.nan)), r"T\*_b must be a finite number"),
        ((np.eye(2), np.eye(2), np.eye(2), (0.1,)), r"delay_bounds must be.*\(0.1,\)"),
    ],
)
def test_pd_damping_condition_refuses_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        pd_damping_condition(*args)


def test_make_controller_checks_the_gain_condition():
    with pytest.warns(UserWarning, match="does NOT hold") as record:
        ctrl = make_controller("pd_damping", delay_bounds=(0.8, 0.8))
    assert "0.707" in str(record[0].message)  # max_delay in the message
    # default damping D = (1.5, 0.5): B = Bbar + D = (3, 1), Kp = (6, 2): ratio 1 / 1.28
    c = ctrl.gain_condition
    assert not c.holds
    assert c.ratio == pytest.approx((1 / 1.28, 1 / 1.28), rel=1e-12)
    assert c.max_delay == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    np.testing.assert_allclose(ctrl.master.total_damping(), np.diag([3.0, 1.0]))

    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        ok = make_controller("pd_damping", delay_bounds=(0.1, 0.1))
        # more damping widens the bound: B = (4.5, 1.5), max_delay = 4.5 sqrt(2) / 6
        wide = make_controller("pd_damping", delay_bounds=(0.8, 0.8), options={"damping": (3, 1)})
        plain = make_controller("pd_damping")
    assert ok.gain_condition.holds
    assert ok.gain_condition.ratio == pytest.approx((50.0, 50.0), rel=1e-12)
    assert wide.gain_condition.holds
    assert wide.gain_condition.max_delay == pytest.approx(4.5 * math.sqrt(2) / 6, rel=1e-12)
    assert plain.gain_condition is None  # no bounds given: nothing checked


def test_teleop_config_checks_the_condition_at_the_channel_bound():
    cfg2 = TeleopConfig.make("case2.1", controller="pd_damping", backend="numpy", duration=1.0)
    with pytest.warns(UserWarning, match="does NOT hold"):
        system = build_system(cfg2)
    assert system.controller.gain_condition.delay_bounds == pytest.approx((0.8, 0.8))
    assert not system.controller.gain_condition.holds

    cfg1 = TeleopConfig.make("case1.1", controller="pd_damping", backend="numpy", duration=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        system = build_system(cfg1)
    c = system.controller.gain_condition
    assert c.delay_bounds == pytest.approx((0.35, 0.35))
    assert c.holds and c.ratio == pytest.approx((1 / 0.245, 1 / 0.245), rel=1e-9)


def test_pd_damping_converges_after_release_where_the_condition_holds():
    cfg = TeleopConfig.make("case1.1", controller="pd_damping", backend="numpy")
    r = run_config(cfg, 0, delay_free_partner=False)
    assert r.metrics["stable"]
    # measured: 1.49e-3 rad 10 s after the release at 25 s (the driven rms is 0.206 rad)
    assert r.metrics["final_coordination_error"] < 0.01
    q_err = np.abs(r.series["q_m"] - r.series["q_s"]).max(axis=1)
    assert q_err[-1] < 0.05 * q_err[:25_000].max()


# --- Smith predictor ----------------------------------------------------------------------


def _smith_errors(delay, duration=5.0):
    """Per tick k: |zhat(k) - z_sd(k)|_inf with zhat read after tick k (master.act of tick k
    computes it) and z_sd, the slave's desired state, read before tick k (the start of tick k)
    and after it (the start of tick k + 1); and the first tick a packet was at the master."""
    cfg, system = _system("case1.1", "smith", delay, duration)
    master, slave = _halves(system)
    same, next_, first = np.empty(cfg.n_ticks), np.empty(cfg.n_ticks), None
    for k in range(cfg.n_ticks):
        z_sd = slave.layer.z_d  # a copy: the slave's state at the start of tick k
        tick = system.tick()
        if first is None and tick.packet_m is not None:
            first = k
        same[k] = np.abs(master.zhat - z_sd).max()
        next_[k] = np.abs(master.zhat - slave.layer.z_d).max()
    return same, next_, first, master


def test_smith_prediction_is_exact_under_constant_delay():
    same, next_, first, master = _smith_errors(0.2)
    assert first == 200  # the slave's stamp-0 packet, 0.2 s late
    assert master.delay_ticks == 200
    assert master.stale_packets == 0
    # zhat(k) is the slave's z_d at the start of tick k, to rounding (measured 6.4e-15) ...
    assert same[first:].max() <= 1e-9
    assert same[:first].max() <= 1e-9  # (before any packet too: the model alone is exact)
    # ... and not the state one tick later (measured 4.6e-4): the alignment is the right one
    assert next_[first:].max() > 1e-5


@pytest.mark.parametrize("forward, backward", [(0.3, 0.1), (0.1, 0.3)])
def test_smith_prediction_is_exact_under_constant_asymmetric_delays(forward, backward):
    same, _, first, master = _smith_errors({"forward": forward, "backward": backward})
    d_f, d_b = round(forward / 0.001), round(backward / 0.001)
    assert first == d_b
    assert master.delay_ticks == d_f
    if d_f == max(d_f, d_b):  # the initial guess ceil(T* / dt) is the forward delay: exact
        assert same.max() <= 1e-9
        return
    # T* is the larger, backward bound, so the model first assumes a forward delay of 300
    # ticks, not 100 (measured error 1.1e-2). The first packet telling the forward delay is the
    # slave's stamp d_f + 1 (its previous tick used the master's stamp 0), at the master at tick
    # d_f + 1 + d_b; exact once the correction's stamp k - d_b is past that: k >= 701
    exact_from = d_f + 1 + 2 * d_b
    assert same[:exact_from].max() > 1e-4
    assert same[exact_from:].max() <= 1e-9


def test_smith_prediction_error_is_bounded_under_time_varying_delay():
    same, _, first, master = _smith_errors("case1")  # 0.25 + 0.1 sin t
    # the model runs at the forward delay the slave reported a round trip ago, so it is no
    # longer exact; measured max 6.1e-3 (q part 1.4e-3 rad) over 5 s
    err = same[first:].max()
    assert 1e-4 < err < 0.02
    assert 150 <= master.delay_ticks <= 350


# --- wave variables, matched, wave integrals ----------------------------------------------


def test_wave_matched_does_not_drift_after_release():
    final = {}
    for name in ("wave", "wave_matched"):
        cfg = TeleopConfig.make("case1.1", controller=name, backend="numpy")
        r = run_config(cfg, 0, delay_free_partner=False)
        assert r.metrics["stable"], name
        final[name] = r.metrics["final_coordination_error"]
    # measured under case1's time-varying delay: wave 0.238 rad, wave_matched 0.0015 rad
    assert final["wave"] > 0.1
    assert final["wave_matched"] < 0.02
    assert final["wave_matched"] < final["wave"] / 10


@pytest.mark.parametrize("scenario", ["case1.1", "case1.2"])
def test_wave_matched_receiver_takes_no_more_energy_than_was_sent(scenario):
    cfg, system = _system(scenario, "wave_matched", WORST, 8.0)
    halves = _halves(system)
    largest_debt = 0.0
    for _ in range(cfg.n_ticks):
        system.tick()
        for i, h in enumerate(halves):
            other = halves[1 - i]
            assert h.taken_energy <= h.rx_energy + TOL
            assert h.rx_energy <= other.sent_energy + TOL  # received: an older sent value
            assert h.energy_in == pytest.approx(h.sent_energy - h.taken_energy, abs=1e-9)
            largest_debt = max(
                largest_debt, float(np.abs(h.rx_integral - h.applied_integral).max())
            )
        assert halves[0].energy_in + halves[1].energy_in >= -TOL  # the channel stores >= 0
    # the limiter did act (wave left for later ticks); measured 0.28 (case1.1), 0.12 (case1.2)
    assert largest_debt > 1e-2
    # (and energy did flow: measured case1.1 received 0.68 / 1.08 J at master / slave)
    assert min(h.rx_energy for h in halves) > 0.05


@pytest.mark.parametrize("scenario", ["case1.1", "case1.2"])
def test_wave_matched_is_the_plain_wave_scheme_under_constant_delay(scenario):
    """Constant 0.2 s, no loss: the applied wave is the sent wave 200 ticks late, and the run is
    the plain wave scheme's with the same impedance b = Bbar and no drift correction."""
    # a factory, not a Controller object: TeleopConfig deep-copies those, and a deep-copied
    # ImpedanceLayer's _zd / _th are no longer views of its kernel state (its z_d stays at q0)
    plain = lambda: make_controller("wave", wave={"b": (1.5, 0.5), "K_w": (0.0, 0.0)})  # noqa: E731
    runs = {}
    for name, ctrl in (("plain", plain), ("matched", "wave_matched")):
        cfg, system = _system(scenario, ctrl, 0.2, 4.0)
        m, s = _halves(system)
        rows = []
        for _ in range(cfg.n_ticks):
            tick = system.tick()
            out_m, out_s = m.wave_out, s.wave_out
            rows.append(np.concatenate([tick.q_m, tick.q_s, m.wave_in, s.wave_in, out_m, out_s]))
        runs[name] = np.array(rows)
    a, b, d = runs["plain"], runs["matched"], 200
    assert np.abs(b[:, 8:]).max() > 0.05  # waves did travel
    # slave applies the master's wave of tick k - 200, the master the slave's (measured 1.8e-13)
    np.testing.assert_allclose(b[d:, 6:8], b[:-d, 8:10], rtol=0, atol=1e-10)
    np.testing.assert_allclose(b[d:, 4:6], b[:-d, 10:12], rtol=0, atol=1e-10)
    assert np.all(b[:d, 4:8] == 0.0)  # nothing before the first packet
    # the plain scheme's run (measured: q 4.5e-15 rad, waves 3.7e-13 apart)
    np.testing.assert_allclose(b[:, :4], a[:, :4], rtol=0, atol=1e-10)
    np.testing.assert_allclose(b[:, 4:], a[:, 4:], rtol=0, atol=1e-9)


# --- bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"spec": "pd_damping", "options": {"dampng": 1.0}}, r"unknown pd_damping options.*dampng"),
        ({"spec": "wave_matched", "options": {"K_w": 1.0}}, r"unknown wave_matched options.*K_w"),
        ({"spec": "pd_damping", "options": {"damping": (-1.0, 0.5)}}, r"damping D.*-1\.0"),
        ({"spec": "pd_damping", "options": {"damping": (1.0, math.inf)}}, r"damping D.*inf"),
        ({"spec": "wave_matched", "options": {"b": (0.0, 1.0)}}, r"wave impedance b.*0\.0"),
        ({"spec": "pd_damping", "options": [1.0]}, r"pd_damping options must be a dict"),
        ({"spec": "smith", "options": {"damping": 1}}, r"controller 'smith'; it takes none"),
        ({"spec": "pd", "options": {"damping": 1}}, r"controller 'pd'; it takes none"),
        ({"spec": "wave_matched", "wave": {"b": 1.0}}, r"'wave_matched'; they apply to 'wave'"),
        ({"spec": "tdpa", "compensation": "max"}, r"compensation='max'.*'tdpa'"),
        ({"spec": "pd_dampin"}, r"controller must be one of .*'pd_dampin'"),
    ],
)
def test_make_controller_refuses_bad_classics_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_controller(**kwargs)


def test_smith_halves_refuse_the_wrong_side():
    with pytest.raises(ValueError, match=r"SmithMasterHalf is the master's half.*'slave'"):
        SmithMasterHalf("slave", theta_hat0=THETA)
    with pytest.raises(ValueError, match=r"SmithSlaveHalf is the slave's half.*'master'"):
        SmithSlaveHalf("master", theta_hat0=THETA)
    # the right sides build, and so does the pair
    make_controller("smith")
