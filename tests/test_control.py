"""Closed-loop tests of the controllers on the pure-numpy harness (no PyBullet)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from teleop_gym.arm import ArmParams
from teleop_gym.channel import make_channel
from teleop_gym.control import Gains, make_controller
from teleop_gym.plants.analytic import AnalyticPlant
from teleop_gym.system import TeleopSystem

Q0 = np.array([-0.4, 1.6])
THETA = ArmParams().theta


class ScriptedTorque:
    """Operator torque that is a fixed function of time, then zero after ``t_release``."""

    def __init__(self, amplitude=(0.6, 0.25), period=(6.0, 4.0), t_release=np.inf, const=None):
        self.amplitude = np.array(amplitude)
        self.omega = 2 * np.pi / np.array(period)
        self.t_release = t_release
        self.const = None if const is None else np.array(const, dtype=float)

    def reset(self, rng):
        pass

    def torque(self, t, q_m, dq_m):
        if t >= self.t_release:
            return np.zeros(2)
        if self.const is not None:
            return self.const.copy()
        return self.amplitude * np.sin(self.omega * t)


def build(controller="predictive_pd", delay=0.25, operator=None, wall=False, **kw):
    channel = make_channel(delay)
    ctrl = make_controller(controller, rate_max=channel.forward.profile.rate_max, **kw)
    plant = AnalyticPlant(wall=wall)
    system = TeleopSystem(plant, channel, ctrl, operator or ScriptedTorque())
    system.reset(np.random.default_rng(0), Q0, Q0)
    return system


def run(system, seconds, every=None):
    rows = []
    for _ in range(int(round(seconds / system.dt))):
        tick = system.tick()
        rows.append(every(system, tick) if every else tick)
    return rows


def trajectory(system, seconds):
    ticks = run(system, seconds)
    return np.array([np.concatenate([t.q_m, t.q_s, t.dq_m, t.dq_s]) for t in ticks])


def test_zero_delay_all_pd_variants_agree():
    traj = {c: trajectory(build(c, delay=0.0), 3.0) for c in ("predictive_pd", "pd", "delay_free")}
    assert np.abs(traj["predictive_pd"]).max() > 0.05  # it moved
    np.testing.assert_allclose(traj["predictive_pd"], traj["pd"], atol=1e-10, rtol=0)
    np.testing.assert_allclose(traj["predictive_pd"], traj["delay_free"], atol=0, rtol=0)


def test_delay_free_ignores_the_channel_delay():
    a = trajectory(build("delay_free", delay="case2"), 2.0)
    b = trajectory(build("predictive_pd", delay=0.0), 2.0)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("delay", ["case1", "case2", 0.1])
def test_predictor_copies_agree_under_symmetric_measured_delay(delay):
    system = build("predictive_pd", delay=delay, operator=ScriptedTorque(t_release=4.0))

    def copies(s, tick):
        return s.controller.master.zhat.copy(), s.controller.slave.zhat.copy()

    pairs = run(system, 6.0, copies)
    master = np.array([p[0] for p in pairs])
    slave = np.array([p[1] for p in pairs])
    assert np.abs(master - master[0]).max() > 0.05
    np.testing.assert_allclose(master, slave, atol=1e-12, rtol=0)


def test_predictor_copies_differ_under_asymmetric_delay_unless_max_mode():
    spec = {"forward": 0.1, "backward": 0.3}
    diffs = {}
    for mode in ("measured", "max"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # measured on an asymmetric channel warns
            system = build("predictive_pd", delay=spec, compensation=mode)
        pairs = run(system, 3.0, lambda s, t: s.controller.master.zhat - s.controller.slave.zhat)
        diffs[mode] = np.abs(np.array(pairs)).max()
    assert diffs["measured"] > 1e-4
    assert diffs["max"] < 1e-12


def _prediction_error(system, seconds):
    """|zhat - z| at the master copy against the true desired states of both sides."""

    def err(s, tick):
        true = np.concatenate([s.controller.master.layer.z_d, s.controller.slave.layer.z_d])
        return np.linalg.norm(s.controller.master.zhat - true)

    return np.array(run(system, seconds, err))


def test_prediction_error_converges_for_constant_torques_and_E_speeds_it_up():
    op = ScriptedTorque(const=(0.5, 0.2))
    e_paper = _prediction_error(build("predictive_pd", delay=0.5, operator=op), 12.0)
    zero = np.zeros((4, 4))
    op = ScriptedTorque(const=(0.5, 0.2))
    e_zero = _prediction_error(
        build("predictive_pd", delay=0.5, operator=op, gains=Gains(E_m=zero, E_s=zero)), 12.0
    )
    peak = e_paper.max()
    assert peak > 1e-3  # the step in tau_op does disturb the prediction while t < T
    assert e_paper[-1] < 1e-4 * peak
    # convergence rate: the paper's E reaches the tolerance first
    tol = 1e-3 * peak
    first = lambda e: np.argmax((e < tol) & (np.arange(e.size) > 500))  # noqa: E731
    assert first(e_paper) < first(e_zero)
    assert np.sum(e_paper[500:]) < np.sum(e_zero[500:])


def _tracking_errors(gam, seconds):
    gains = Gains(Gam_m=gam * np.eye(3), Gam_s=gam * np.eye(3))
    op = ScriptedTorque(amplitude=(1.0, 0.4))
    system = build("predictive_pd", delay="case1", theta_hat=0.5 * THETA, gains=gains, operator=op)

    def errors(s, tick):
        q_m, _, q_s, _ = s.plant.state()  # q(k+1) against z_d(k+1)
        c = s.controller
        return np.concatenate([q_m - c.master.layer.z_d[:2], q_s - c.slave.layer.z_d[:2]])

    e = np.array(run(system, seconds, errors))
    return e, system.controller


def test_adaptive_layer_tracks_with_wrong_parameters():
    """Lemma 1 with a 50 % wrong estimate: e_m, e_s shrink and theta_hat approaches theta.

    With the paper's Gam = I the adaptation is slow for these arms (the tracking error is
    already ~1e-4 rad because K dominates), so the test uses Gam = 300 I.
    """
    e_fixed, _ = _tracking_errors(1e-12, 20.0)  # adaptation switched off
    e_adapt, ctrl = _tracking_errors(300.0, 20.0)
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(e_fixed[-8000:]) > 1e-4
    assert rms(e_adapt[-8000:]) < 0.25 * rms(e_fixed[-8000:])
    assert rms(e_adapt[-8000:]) < 0.5 * rms(e_adapt[:4000])
    for half in (ctrl.master, ctrl.slave):
        err0 = np.linalg.norm(0.5 * THETA - THETA)
        assert np.linalg.norm(half.layer.theta_hat - THETA) < 0.15 * err0


@pytest.mark.parametrize("controller", ["predictive_pd", "pd"])
@pytest.mark.parametrize("delay", ["case1", "case2"])
def test_coordination_after_release(controller, delay):
    system = build(controller, delay=delay, operator=ScriptedTorque(t_release=10.0))
    err = np.array(run(system, 30.0, lambda s, t: np.linalg.norm(t.q_m - t.q_s)))
    assert err[5000:10000].max() > 0.02  # there was a coordination error while driven
    assert err[-1] < 2e-3
    assert err[-1] < 0.05 * err[5000:10000].max()


def test_wave_channel_energy_never_negative():
    system = build("wave", delay="case2", operator=ScriptedTorque(t_release=12.0))
    energy = np.array(
        run(
            system,
            20.0,
            lambda s, t: s.controller.master.energy_in + s.controller.slave.energy_in,
        )
    )
    assert energy.max() > 1e-3
    assert energy.min() >= -1e-12


@pytest.mark.parametrize("delay", ["case1", "case2", 0.25])
def test_wave_ports_passive_without_drift_correction(delay):
    """Port passivity: with K_w = 0 the channel delivers no net energy to the two sides.

    Power at each port is the coupling torque a half feeds its impedance layer times the
    desired velocity it acts on during the tick (mid-point of the zero-order-hold step);
    the energy delivered, summed from t = 0, stays <= 0 at every tick (1e-4 of the energy
    that flowed through the ports allows for the discretisation), and it matches minus the
    channel's stored wave energy (sent minus received) to 1e-3 of that flow.
    """
    system = build(
        "wave", delay=delay, operator=ScriptedTorque(t_release=12.0), wave={"K_w": (0.0, 0.0)}
    )
    powers: dict[str, list[float]] = {"master": [], "slave": []}
    halves = (system.controller.master, system.controller.slave)
    for _ in range(int(round(20.0 / system.dt))):
        before = [half.layer.z_d[2:] for half in halves]  # dq_d at the start of the tick
        system.tick()
        for half, v0 in zip(halves, before, strict=True):
            # the port's coupling torque of the tick, by the scheme's equation (K_w = 0):
            # tau_c = sqrt(2b) w_in - b dq_d, the wave received this tick
            tau_c = half.sqrt2b * half.wave_in - half.b * v0
            powers[half.side].append(float(np.dot(tau_c, 0.5 * (v0 + half.layer.z_d[2:]))))
    p_m, p_s = np.array(powers["master"]), np.array(powers["slave"])
    delivered = np.cumsum(p_m + p_s) * system.dt
    flowed = np.sum(np.abs(p_m) + np.abs(p_s)) * system.dt
    assert flowed > 0.1  # the operator drove energy through the ports
    assert delivered.max() <= 1e-4 * flowed
    stored = system.controller.master.energy_in + system.controller.slave.energy_in
    assert abs(delivered[-1] + stored) <= 1e-3 * flowed  # two discretisations of one energy


def test_wave_coordination_with_drift_correction():
    system = build("wave", delay="case1", operator=ScriptedTorque(t_release=10.0))
    err = np.array(run(system, 30.0, lambda s, t: np.linalg.norm(t.q_m - t.q_s)))
    assert err[-1] < 0.1 * err[5000:10000].max()


def test_controller_names_and_bad_configs():
    with pytest.raises(ValueError, match="controller must be one of"):
        make_controller("lqr")
    with pytest.raises(ValueError, match="compensation"):
        make_controller("predictive_pd", compensation="guess")
    with pytest.raises(ValueError, match="theta_hat0"):
        make_controller("pd", theta_hat=[1.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="wave impedance"):
        make_controller("wave", wave={"b": (-1.0, 1.0)})
    # a built-in half handed a packet of the wrong layout (e.g. paired with a user's half)
    from teleop_gym.channel import Packet
    from teleop_gym.control import SideView

    system = build("pd")
    view = SideView(0, 0.0, Q0, np.zeros(2), np.zeros(2))
    for payload in (np.zeros(2), np.zeros(8)):
        with pytest.raises(ValueError, match="a packet of .* values for a half that reads 4"):
            system.controller.master.act(view, Packet(0, 0.0, payload))


def test_compensation_mode_can_be_changed_and_is_checked():
    half = make_controller("predictive_pd").master
    assert half.compensation == "auto" == half.requested_compensation  # until resolved
    half.compensation = "measured"
    assert half.compensation == "measured" and half.measured
    half.compensation = "max"
    assert not half.measured
    with pytest.raises(ValueError, match="compensation must be one of"):
        half.compensation = "guess"
    assert half.compensation == "max"


# --- compensation="auto" (the default) --------------------------------------------------

ASYMMETRIC = {"forward": 0.1, "backward": "case1"}


@pytest.mark.parametrize(
    "delay, mode",
    [
        ("case1", "measured"),
        (0.2, "measured"),
        ({"forward": "case2", "backward": "case2"}, "measured"),  # equal profiles, drawn apart
        (ASYMMETRIC, "max"),
        ({"forward": 0.2, "backward": 0.3}, "max"),
        ({"delay": "case1", "loss": 0.05}, "max"),  # loss/jitter: the stamps differ
        ({"delay": "case1", "jitter": 0.002}, "max"),
        ({"type": "random", "t_max": 0.6, "rate_max": 0.3}, "measured"),  # one shared profile
        ({"forward": {"type": "random", "t_max": 0.6, "rate_max": 0.3},
          "backward": {"type": "random", "t_max": 0.6, "rate_max": 0.3}}, "max"),  # two draws
    ],
)  # fmt: skip
def test_auto_compensation_is_measured_on_symmetric_channels_else_max(delay, mode):
    channel = make_channel(delay)
    assert channel.symmetric == (mode == "measured")
    for ctrl in (
        make_controller("predictive_pd"),  # the default, resolved by the system
        make_controller("predictive_pd", compensation="auto"),
    ):
        assert ctrl.master.compensation == "auto"
        TeleopSystem(AnalyticPlant(wall=False), channel, ctrl, ScriptedTorque())
        assert ctrl.master.compensation == ctrl.slave.compensation == mode
        assert ctrl.master.requested_compensation == "auto"
    # resolved where the controller is built, when told whether the channel is symmetric
    ctrl = make_controller("predictive_pd", symmetric=channel.symmetric)
    assert ctrl.master.compensation == ctrl.slave.compensation == mode
    # the delay-free oracle runs over a zero-delay channel: always measured
    oracle = make_controller("delay_free", symmetric=channel.symmetric)
    assert oracle.master.compensation == "measured"


def test_auto_is_resolved_again_for_another_channel_and_is_never_left_at_reset():
    ctrl = make_controller("predictive_pd")
    TeleopSystem(AnalyticPlant(wall=False), "case1", ctrl, ScriptedTorque())
    assert ctrl.master.compensation == "measured"
    TeleopSystem(AnalyticPlant(wall=False), ASYMMETRIC, ctrl, ScriptedTorque())
    assert ctrl.master.compensation == "max"
    # driven without a system and never resolved: the mode right for any channel
    from teleop_gym.control import Handshake

    ctrl = make_controller("predictive_pd")
    ctrl.reset(Handshake(1e-3, 0.35, Q0, Q0, np.zeros(2), np.zeros(2)))
    assert ctrl.master.compensation == ctrl.slave.compensation == "max"
    # other controllers take "auto" (and "measured") and ignore it
    for name in ("pd", "wave"):
        make_controller(name, compensation="auto", symmetric=False)
        with pytest.raises(ValueError, match="applies to 'predictive_pd' only"):
            make_controller(name, compensation="max")
    with pytest.raises(ValueError, match="symmetric must be True or False"):
        make_controller("predictive_pd", symmetric="yes")


def test_forcing_measured_on_an_asymmetric_channel_warns_once_and_says_why():
    with pytest.warns(UserWarning, match="diverge.*compensation='max'.*'auto'"):
        system = build("predictive_pd", delay=ASYMMETRIC, compensation="measured")
    assert system.controller.master.compensation == "measured"  # forced: kept
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        system.reset(np.random.default_rng(1), Q0, Q0)  # not again for the same channel
        build("predictive_pd", delay="case1", compensation="measured")  # symmetric: silent
        build("predictive_pd", delay=ASYMMETRIC)  # auto: silent
        build("predictive_pd", delay=ASYMMETRIC, compensation="max")
        build("pd", delay=ASYMMETRIC)
    with pytest.warns(UserWarning, match="diverge"):
        make_controller("predictive_pd", compensation="measured", symmetric=False)
    with pytest.warns(UserWarning, match="diverge") as record:
        build("predictive_pd", delay={"delay": "case1", "loss": 0.1}, compensation="measured")
    assert len(record) == 1  # one warning for the two halves


def _coordination_after_release(**controller_kw) -> float:
    """case 1.1 (released at 25 s, run to 35 s) over forward 0.1 s, backward case 1."""
    from teleop_gym.scenarios import get_scenario

    sc = get_scenario("case1.1")
    ctrl = make_controller("predictive_pd", **controller_kw)
    plant = AnalyticPlant(wall=sc.contact, wall_distance=sc.wall_distance)
    system = TeleopSystem(plant, ASYMMETRIC, ctrl, sc.make_operator())
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    release = sc.driven_window[1]
    assert sc.duration >= release + 10.0
    for _ in range(int(round((release + 10.0) / system.dt))):
        tick = system.tick()
    return float(np.linalg.norm(tick.q_m - tick.q_s))


def test_default_compensation_keeps_an_asymmetric_teleoperator_coordinated():
    """The old default (measured) left 0.30 rad 10 s after release; auto picks max."""
    assert _coordination_after_release() < 1e-3
    assert _coordination_after_release(compensation="auto") < 1e-3
    with pytest.warns(UserWarning, match="diverge"):
        assert _coordination_after_release(compensation="measured") > 0.1


_MAX_MODE_DELAYS = {
    "case1": "case1",
    "case2": "case2",
    "random": {"type": "random", "t_max": 0.6, "rate_max": 0.3},
    "asymmetric": ASYMMETRIC,
    "triangle_0.9": {"forward": {"type": "triangle", "t_max": 0.4, "rate_max": 0.9},
                     "backward": 0.05},
}  # fmt: skip


@pytest.mark.parametrize("delay", list(_MAX_MODE_DELAYS))
def test_max_mode_copies_agree_tick_by_tick_while_the_delay_shrinks(delay):
    """Every arrived packet reaches the half (``deliver``): with only the newest one of each
    tick, ~2 % were never seen while T(t) shrank and the copies differed by ~1.5e-4."""
    system = build(
        "predictive_pd", delay=_MAX_MODE_DELAYS[delay], compensation="max",
        operator=ScriptedTorque(amplitude=(1.0, 0.4), period=(3.0, 2.0)),
    )  # fmt: skip
    master, slave = system.controller.master, system.controller.slave
    several, last = 0, {"m": -1, "s": -1}
    for _ in range(8000):  # through case 1's and case 2's shrinking half period (1.6..4.7 s)
        tick = system.tick()
        np.testing.assert_allclose(master.zhat, slave.zhat, atol=1e-12, rtol=0)
        for side, packet in (("m", tick.packet_m), ("s", tick.packet_s)):
            if packet is not None:
                several += packet.stamp - last[side] > 1 and last[side] >= 0
                last[side] = packet.stamp
    assert several > 0  # some ticks did bring two packets or more
    initial = np.concatenate([Q0, np.zeros(2), Q0, np.zeros(2)])  # zhat(0): the start state
    assert np.abs(master.zhat - initial).max() > 0.05  # it moved
    assert master.stale_packets == 0 and slave.stale_packets == 0


def test_max_mode_copies_agree_with_a_residual_wrapped_half():
    """The ``deliver`` hook reaches a half wrapped by ``with_residual`` (it forwards it)."""
    from teleop_gym.control import with_residual

    ctrl = with_residual(
        make_controller("predictive_pd", compensation="max"), lambda obs: np.zeros(2), "slave"
    )
    system = TeleopSystem(AnalyticPlant(wall=False), "case2", ctrl, ScriptedTorque())
    system.reset(np.random.default_rng(0), Q0, Q0)
    for _ in range(5000):
        system.tick()
        np.testing.assert_allclose(ctrl.master.zhat, ctrl.slave.zhat, atol=1e-12, rtol=0)


def test_gains_validation():
    with pytest.raises(ValueError, match="Kp must be positive definite"):
        Gains(Kp=np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="shape"):
        Gains(Mbar_m=np.eye(3))
    with pytest.raises(ValueError, match="A_m \\+ E_m must be Hurwitz"):
        Gains(E_m=5 * np.eye(4))
    with pytest.raises(ValueError, match="finite"):
        Gains(Kd=np.array([[np.nan, 0], [0, 1.0]]))
    with pytest.raises(ValueError, match="symmetric"):
        Gains(K_m=np.array([[1.0, 0.5], [0.0, 1.0]]))
    g = Gains(Kp=[3.0, 1.0])
    np.testing.assert_array_equal(g.Kp, np.diag([3.0, 1.0]))


def test_paper_matrices():
    g = Gains()
    eig = np.sort_complex(np.linalg.eigvals(g.A("m") + g.E_m))
    # A_m + E_m for eq (40): hand-checked eigenvalues, all real and negative
    assert np.all(eig.real < 0)
    np.testing.assert_allclose(g.E_m[0], [-0.3196, 0, 0.2615, 0])
    np.testing.assert_allclose(g.E_m[2], [0.2635, 0, -0.3031, 0])
    # A_e (2,3) block is +Mbar_s^-1 Kp (erratum)
    np.testing.assert_allclose(g.A_e()[2:4, 4:6], np.linalg.inv(g.Mbar_s) @ g.Kp)


def test_residual_half_reproduces_the_env_residual_role():
    """A policy in gym.make(role="residual") and the same policy as a ResidualHalf agree."""
    import gymnasium as gym

    import teleop_gym  # noqa: F401
    from teleop_gym.control import with_residual

    w = np.random.default_rng(3).standard_normal((2, 28)) * 0.05

    def policy(obs):
        return np.tanh(w @ obs.astype(float))

    for side in ("slave", "master"):
        env = gym.make(
            "PredPDTeleop-v0", backend="numpy", side=side, agent_dt=0.02, duration=2.0,
            max_residual=(0.5, 0.25),
        )  # fmt: skip
        obs, _ = env.reset(seed=0)
        q_env = []
        for _ in range(100):
            obs, *_ = env.step(policy(obs).astype(np.float32))
            q_env.append(env.unwrapped.system.plant.state()[2].copy())
        env.close()
        sc = teleop_gym.scenarios.get_scenario("case1.1")
        ctrl = with_residual(
            make_controller("predictive_pd", rate_max=0.1), policy, side, (0.5, 0.25), 20
        )
        system = TeleopSystem(AnalyticPlant(wall=False), "case1", ctrl, sc.make_operator())
        system.reset(np.random.default_rng(0).spawn(1)[0], sc.q0_master, sc.q0_slave)
        q_sys = []
        for k in range(2000):
            system.tick()
            if k % 20 == 19:
                q_sys.append(system.plant.state()[2].copy())
        np.testing.assert_allclose(np.array(q_env), np.array(q_sys), atol=1e-6, rtol=0)
        assert np.abs(np.array(q_env) - np.array(q_env)[0]).max() > 1e-3


@pytest.mark.parametrize("delay", ["case1", 0.3504])
def test_max_mode_copies_agree_from_the_first_tick(delay):
    """Remark 1 mode: before T* both copies read the initial values; T* off the tick grid."""
    op = ScriptedTorque(const=(1.0, 0.5))
    system = build("predictive_pd", delay=delay, operator=op, compensation="max")
    diff = run(system, 1.5, lambda s, t: s.controller.master.zhat - s.controller.slave.zhat)
    assert np.abs(np.array(diff)).max() < 1e-12
    assert system.controller.master.stale_packets == 0
    assert system.controller.slave.stale_packets == 0


def test_bounded_observation_matches_nan_to_num_then_clip():
    """The observation bound: NaN -> 0, +-inf and large entries -> +-OBS_BOUND, float32;
    byte for byte the value of the plain numpy formula it replaces."""
    from teleop_gym.control import OBS_BOUND, bounded_observation

    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 3e4, 200)
    x[:6] = [np.nan, np.inf, -np.inf, 2 * OBS_BOUND, -0.0, -2 * OBS_BOUND]
    reference = np.clip(np.nan_to_num(x, nan=0.0), -OBS_BOUND, OBS_BOUND).astype(np.float32)
    out = bounded_observation(x)
    assert out.dtype == np.float32 and out.tobytes() == reference.tobytes()
    np.testing.assert_array_equal(out[:6], [0.0, OBS_BOUND, -OBS_BOUND, OBS_BOUND, 0.0, -OBS_BOUND])
    assert np.isnan(x[0])  # the input is left as it was
    for other in (np.float32(np.nan), np.array(np.inf), -3e9, x.astype(np.float32), [1, -20000]):
        want = np.clip(np.nan_to_num(other, nan=0.0), -OBS_BOUND, OBS_BOUND).astype(np.float32)
        got = bounded_observation(other)
        assert got.shape == want.shape and got.tobytes() == want.tobytes()


def test_a_copied_or_pickled_controller_runs_like_one_built_by_name() -> None:
    """A Controller object given to a config is deep-copied per system (and pickled to worker
    processes): the copy's impedance layers must keep ``_zd``/``_th`` as views of their own
    state row, or the desired trajectory that is sent and read freezes at q0 while the kernel
    updates the row (a bug of 7e54609). Same series as the controller built by name."""
    import copy
    import pickle

    from teleop_gym.config import TeleopConfig
    from teleop_gym.control import make_controller
    from teleop_gym.runner import run_config

    ref = run_config(TeleopConfig.make("case1.2", controller="predictive_pd", backend="numpy",
                                       duration=3.0), 0, delay_free_partner=False)  # fmt: skip
    for clone in (copy.deepcopy, lambda c: pickle.loads(pickle.dumps(c))):
        ctrl = clone(make_controller("predictive_pd"))
        layer = ctrl.master.layer
        assert np.shares_memory(layer._zd, layer._state)
        assert np.shares_memory(layer._th, layer._state)
        cfg = TeleopConfig.make("case1.2", controller=ctrl, backend="numpy", duration=3.0)
        got = run_config(cfg, 0, delay_free_partner=False)
        # (the object runs on its Python halves, the name on the compiled tick: equal to
        # rounding; the bug froze z_d at q0, 0.2 rad off)
        for name in ("q_m", "q_s", "z_md", "z_sd", "tau_m", "tau_s"):
            np.testing.assert_allclose(got.series[name], ref.series[name], rtol=0, atol=1e-9,
                                       err_msg=name)  # fmt: skip


def test_zoh_kept_per_exact_input_gives_the_same_bits_and_its_own_copies() -> None:
    """``zoh`` keeps its matrix exponential per exact (Mbar, Bbar, dt): the kept answer is the
    one computed afresh, bit for bit (scipy's expm of the same matrix), each call gets arrays
    of its own, and another input (another Bbar, another dt) is another answer."""
    from scipy.linalg import expm

    from teleop_gym.control.impedance import _zoh_exact, zoh

    g = Gains()
    mbar, bbar, dt = g.Mbar_s, g.Bbar_s, 1e-3
    n = mbar.shape[0]
    a = np.zeros((3 * n, 3 * n))
    a[:n, n : 2 * n] = np.eye(n)
    a[n : 2 * n, n : 2 * n] = -np.linalg.inv(mbar) @ bbar
    a[n : 2 * n, 2 * n :] = np.linalg.inv(mbar)
    big = expm(a * dt)
    _zoh_exact.cache_clear()
    phi, gam = zoh(mbar, bbar, dt)
    np.testing.assert_array_equal(phi, big[: 2 * n, : 2 * n])
    np.testing.assert_array_equal(gam, big[: 2 * n, 2 * n :])
    phi[0, 0] = np.nan  # a caller that writes into its copy changes no one else's
    again, _ = zoh(mbar, bbar, dt)
    assert np.isfinite(again).all() and _zoh_exact.cache_info().hits == 1
    nudged = bbar * (1.0 + 1e-3)
    assert not np.array_equal(zoh(mbar, nudged, dt)[0], again)
    assert not np.array_equal(zoh(mbar, bbar, 2e-3)[0], again)
    assert _zoh_exact.cache_info().misses == 3
