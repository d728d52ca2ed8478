# The batched engine: every env of a batch is the per-env path with its seed and configuration.
"""teleop_gym.batch on kernels/loop.py against the per-env numpy path (runner._play), tick by
tick, over the paper's scenarios, every built-in controller and every channel feature; and what
it refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_gym import runner
from teleop_gym.arm import ArmParams
from teleop_gym.batch import BatchEngine, batch_series
from teleop_gym.config import TeleopConfig
from teleop_gym.control import Controller, PDHalf

TOL = 1e-9  # the kernel sums in its own order: equal to rounding, not bit for bit
CONTROLLERS = ("predictive_pd", "pd", "wave", "delay_free")


def _configs(entries):
    return [TeleopConfig.make(sc, backend="numpy", **kw) for sc, kw in entries]


def _assert_batch_equals_per_env(configs, seeds) -> list[float]:
    engine = BatchEngine(configs)
    engine.reset(range(len(configs)), [np.random.default_rng(s) for s in seeds])
    n = max(c.n_ticks for c in configs)
    got = batch_series(engine, n)
    worst = []
    for config, seed, series in zip(configs, seeds, got, strict=True):
        ref, _ = runner._play(config, seed)
        m = config.n_ticks
        diff = 0.0
        for name, value in ref.items():
            mine = series[name][:m]
            assert mine.shape == value.shape, name
            np.testing.assert_array_equal(np.isnan(mine), np.isnan(value), err_msg=name)
            if np.isfinite(value).any():
                diff = max(diff, float(np.nanmax(np.abs(mine - value))))
        assert diff <= TOL, (config.scenario.name, config.controller, diff)
        worst.append(diff)
    return worst


def test_every_paper_case_and_controller_equals_the_per_env_path() -> None:
    """One batch of 16 envs: the four cases (full length for predictive PD and for case 2.2,
    12 s otherwise) with predictive PD, PD, wave and the delay-free oracle, each with operator
    noise and its own seed, in one kernel call per 1024 ticks: every series of the runner
    (q, dq, torques, desired and predicted states, packet ages, delays) to 1e-9."""
    entries = []
    for case in ("case1.1", "case2.1", "case1.2", "case2.2"):
        for c in CONTROLLERS:
            full = c == "predictive_pd" or case == "case2.2"
            kw = {"controller": c, "operator_noise": 0.1}
            if not full:
                kw["duration"] = 12.0
            entries.append((case, kw))
    configs = _configs(entries)
    worst = _assert_batch_equals_per_env(configs, range(len(configs)))
    assert max(worst) <= TOL


CHANNELS = {
    "asymmetric_bursty_jitter": {"forward": "case1", "backward": 0.2, "jitter": 0.002,
                                 "loss": {"type": "gilbert_elliott", "rate": 0.05, "burst": 4}},
    "packet_rate_100hz": {"delay": 0.05, "loss": {"type": "packet_rate", "every": 10}},
    "bernoulli_loss": {"delay": "case2", "loss": 0.2},
    "random_smooth": {"type": "random", "t_max": 0.6, "rate_max": 0.5, "t_min": 0.05},
    "triangle": {"type": "triangle", "t_min": 0.1, "t_max": 0.5, "rate_max": 0.9},
    "trace": {"type": "trace", "times": [0.0, 2.0, 4.0, 6.0], "delays": [0.1, 0.4, 0.2, 0.3]},
    "constant": 0.15,
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(CHANNELS))
def test_every_channel_feature_equals_the_per_env_path(name) -> None:
    """Each channel feature under each controller (predictive PD in both compensation modes),
    free motion and contact, 6 s: loss decisions and jitter come from the links' own streams."""
    spec = CHANNELS[name]
    entries = [("case1.2", {"controller": c, "delay": spec, "duration": 6.0})
               for c in ("pd", "wave", "delay_free")]  # fmt: skip
    for mode in ("measured", "max"):
        entries.append(("case1.1", {"delay": spec, "duration": 6.0, "compensation": mode}))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "measured" forced on an asymmetric link
        _assert_batch_equals_per_env(_configs(entries), [11, 12, 13, 14, 15])


def test_reach_and_press_operators_and_plant_parameters() -> None:
    """The task operators (task-space min-jerk through a Piecewise), wrong parameter
    estimates, other true plants and a stiffer wall: each env as its per-env run."""
    slow = ArmParams().scaled(1.3)
    configs = [
        TeleopConfig.make("reach", backend="numpy", duration=4.0),
        TeleopConfig.make("press", backend="numpy", duration=6.0, wall_stiffness=9000.0,
                          slave_params=slow, theta_hat=ArmParams().scaled(0.8).theta),
    ]  # fmt: skip
    targets = [np.array([0.3, 0.25]), 2.5]
    engine = BatchEngine(configs)
    engine.reset([0, 1], [np.random.default_rng(3), np.random.default_rng(4)], targets=targets)
    got = batch_series(engine, 6000)
    for config, target, series, seed in zip(configs, targets, got, (3, 4), strict=True):
        ref, _ = runner._play(config.replace(), seed, operator=config.make_operator(target))
        for name, value in ref.items():
            mine = series[name][: len(value)]
            np.testing.assert_array_equal(np.isnan(mine), np.isnan(value), err_msg=name)
            assert np.nanmax(np.abs(mine - value)) <= TOL, name


def test_an_unstable_env_stops_alone_with_the_per_env_reason() -> None:
    """An agent in the ``controller`` role that commands 3000 N m on the slave drives its env
    past |X| = 100: that env stops at the tick and with the reason of the per-env system
    driven the same way, with NaN after it; its neighbour (no torque) runs to the end."""
    from teleop_gym import metrics
    from teleop_gym.config import build_system
    from teleop_gym.system import Role

    config = TeleopConfig.make("case1.1", backend="numpy", duration=2.0)
    engine = BatchEngine(config, 2, role="controller", side="slave")
    engine.reset([0, 1], [np.random.default_rng(0), np.random.default_rng(1)])
    torque = np.array([[3000.0, 3000.0], [0.0, 0.0]])
    engine.step(2000, actions=torque)
    system = build_system(config)
    sc = config.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    reason = None
    for _ in range(2000):
        tick = system.tick(torque[0], Role("controller", "slave"))
        norm_sq = metrics.state_norm_sq(tick.q_m, tick.dq_m, tick.q_s, tick.dq_s)
        reason = metrics.instability(norm_sq, tick.t)
        if reason is not None:
            break
    assert reason is not None and engine.reasons()[0] == reason
    assert engine.ticks[0] == system.k
    assert engine.reasons()[1] is None and engine.ticks[1] == 2000


def test_what_the_engine_cannot_run_is_refused_with_the_reason() -> None:
    config = TeleopConfig.make("case1.1", backend="numpy", duration=1.0)
    mine = Controller(PDHalf("master", theta_hat0=ArmParams().theta),
                      PDHalf("slave", theta_hat0=ArmParams().theta), "mine")  # fmt: skip
    for bad, words in (
        (config.replace(controller=mine), "per-env path"),
        (TeleopConfig.make("case1.1", backend="numpy",
                           faults=[{"type": "outage", "t_start": 0.1, "duration": 0.1}]), "faults"),
    ):  # fmt: skip
        with pytest.raises(ValueError, match=words):
            BatchEngine(bad)
    with pytest.raises(ValueError, match="num_envs"):
        BatchEngine(config, 0)
    engine = BatchEngine(config, 2)
    with pytest.raises(ValueError, match=r"never reset"):
        engine.step(1)
    engine.reset([0, 1], [np.random.default_rng(0)] * 2)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 2\)"):
        engine.step(1, actions=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="n_ticks"):
        engine.step(0)
    with pytest.raises(ValueError, match="env ids"):
        engine.reset([2], [np.random.default_rng(0)])
    with pytest.raises(ValueError, match="capacity"):  # a longer delay needs a longer history
        engine.reset([0], [np.random.default_rng(0)], configs=[config.replace(delay=2.0)])
    with pytest.raises(ValueError, match="stability_bound"):
        BatchEngine(config, 1, stability_bound=float("nan"))
    with pytest.raises(ValueError, match="role"):
        BatchEngine(config, 2, role="pilot")
    from teleop_gym import batch, system  # the engine's copies of the names (no import cycle)

    assert (batch._ROLES, batch._SPACES) == (system.ROLE_KINDS, system.OPERATOR_SPACES)
    for role, space in (("residual", "task"), (None, "task"), ("operator", "polar")):
        with pytest.raises(ValueError, match=f"actual value: {space!r} with role {role!r}"):
            BatchEngine(config, 2, role=role, space=space)


@pytest.mark.filterwarnings("ignore:PD \\+ damping gain condition")  # T* = 0.77 s: it fails
@pytest.mark.parametrize("controller", ["pd_damping", "tdpa", "smith", "wave_matched"])
def test_classics_on_the_engine_equal_the_per_env_path(controller) -> None:
    """The classics (control.classics) on the kernel: free motion and contact, a
    constant, a time-varying and a lossy (50 %, the grid's worst) delay, 8 s with operator
    noise; TDPA's energies (observer, dissipation) are part of its state, so every series
    agreeing means its passivity controller acted on the same ticks."""
    varying = {"type": "sinusoid", "mean": 0.55, "amplitude": 0.22}
    delays = (0.3, varying, {"delay": varying, "loss": 0.5})
    entries = [(case, {"controller": controller, "delay": d, "duration": 8.0,
                       "operator_noise": 0.05})
               for case in ("case1.1", "case1.2") for d in delays]  # fmt: skip
    configs = _configs(entries)
    worst = _assert_batch_equals_per_env(configs, range(len(configs)))
    assert max(worst) <= TOL


def test_the_operator_noise_is_its_sinusoids_at_each_tick_whatever_ticks_were_skipped() -> None:
    """The engine's noise (exact sin every NOISE_ANCHOR ticks, one tick's rotation in between)
    is the exact sum of the operator's sinusoids ``gain sum sin(omega k dt + phase)`` (its
    ``noise``): the same bits at the anchors, within 1e-12 N m in between, over 15 s of ticks;
    and a tick reached by a jump (as after a release phase) gives the same value as the same
    tick reached tick by tick: a function of the tick alone."""
    from teleop_gym.kernels import loop as L
    from teleop_gym.kernels import operator as K

    config = TeleopConfig.make("case1.1", backend="numpy", operator_noise=0.3)
    engine = BatchEngine(config, 1)
    engine.reset([0], [np.random.default_rng(7)])
    operator = engine.systems[0].operator
    st, pf, pi, noise = engine.I[0], engine.PF[0], engine.PI[0], engine.noise[0]
    assert pi[L.Q_OP + K.OPI_NOISE_ON] == 1 and pi[L.Q_OP + K.OPI_NOISE_N] == 16
    omega = noise[:16, K.N_OMEGA : K.N_OMEGA + 2]
    phase = noise[:16, K.N_PHASE : K.N_PHASE + 2]
    gain = 0.3 * math.sqrt(2.0 / 16)
    dt = config.dt
    consecutive = {}
    for k in range(15_000):
        value = K.noise_tick(st, L.I_OP, pf, L.P_OP, pi, L.Q_OP, noise, k, dt)
        consecutive[k] = value
        exact = operator.noise(k * dt)
        if k % K.NOISE_ANCHOR == 0:
            assert value == tuple(exact)
        if k % 97 == 0 or k % K.NOISE_ANCHOR in (0, K.NOISE_ANCHOR - 1):
            np.testing.assert_allclose(value, exact, rtol=0, atol=1e-12)
            formula = gain * np.sin(omega * (k * dt) + phase).sum(axis=0)
            np.testing.assert_allclose(exact, formula, rtol=0, atol=1e-13)
    assert np.std([v[0] for v in consecutive.values()]) > 0.2  # noise_std 0.3 N m
    for k in (14_999, 3, 5_000, 5_001, 5_063, 5_064, 130, 129, 12_345):  # jumps, both ways
        assert K.noise_tick(st, L.I_OP, pf, L.P_OP, pi, L.Q_OP, noise, k, dt) == consecutive[k]
