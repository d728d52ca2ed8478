# Robustness (issue 8): fault injection, input validation properties, memory, leaks, pickling.
from __future__ import annotations

import csv
import gc
import math
import multiprocessing
import pickle
import tracemalloc

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import teleop_gym  # noqa: F401  (registers the ids)
from teleop_gym import metrics
from teleop_gym.channel import Link, make_channel
from teleop_gym.control import CONTROLLERS, Controller, make_controller
from teleop_gym.faults import (
    DelaySpike,
    FaultSet,
    FaultyLink,
    LossBurst,
    Outage,
    SensorNoise,
    make_faults,
)
from teleop_gym.plants import make_plant
from teleop_gym.scenarios import get_scenario
from teleop_gym.system import TeleopSystem

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ZERO = np.zeros(2, dtype=np.float32)


def _numpy_env(**kwargs):
    kwargs.setdefault("backend", "numpy")
    return gym.make("PredPDTeleop-v0", **kwargs)


def _system(controller="predictive_pd", delay="case1", faults=None, scenario="case1.2", seed=0):
    sc = get_scenario(scenario)
    fs = make_faults(faults)
    plant = make_plant(
        "numpy", **fs.plant_kwargs({"wall": sc.contact, "wall_distance": sc.wall_distance})
    )
    system = TeleopSystem(plant, delay, make_controller(controller), sc.make_operator(), faults=fs)
    system.reset(np.random.default_rng(seed), sc.q0_master, sc.q0_slave)
    return system


def _drive(link, n, payload=lambda k: [float(k)]):
    """Send and receive on ``link`` for ``n`` ticks; the stamp seen at each tick (-1: none)."""
    seen = []
    for k in range(n):
        link.send(k, payload(k))
        packet = link.receive(k)
        seen.append(-1 if packet is None else packet.stamp)
    return np.array(seen)


# ---------------------------------------------------------------------------- channel faults


def test_delay_spike_exceeds_declared_bound_then_recovers():
    link = Link(0.1)
    faulty = FaultyLink(link, [DelaySpike(t_start=1.0, duration=1.0, extra_delay=0.5)])
    seen = _drive(faulty, 3000)
    age = np.arange(3000) - seen
    assert np.all(np.diff(seen) >= 0), "the receiver went back in time"
    assert age[900] == 100 and age[2900] == 100  # 0.1 s before and after
    assert age[1000:2000].max() == 600 > link.t_max / link.dt  # 0.6 s: beyond T* = 0.1 s
    assert faulty.n_lost == 0 and faulty.t_max == link.t_max  # the declared bound is unchanged


def test_outage_drop_loses_everything_in_it_and_link_comes_back():
    faulty = FaultyLink(Link(0.1), [Outage(t_start=1.0, duration=0.5)])
    seen = _drive(faulty, 2500)
    assert faulty.n_dropped == 500
    assert faulty.n_discarded > 0
    # nothing new from the outage's start until a packet sent after it has arrived
    assert np.all(seen[1000:1600] == seen[999])
    assert seen[1600] == 1500 and seen[2499] == 2399


def test_outage_hold_loses_nothing_and_delivers_at_its_end():
    faulty = FaultyLink(Link(0.1), [Outage(t_start=1.0, duration=0.5, mode="hold")])
    seen = _drive(faulty, 2000)
    assert faulty.n_lost == 0
    assert np.all(seen[1000:1500] == seen[999])
    assert seen[1500] == 1400  # the newest arrived packet, at once


def test_loss_burst_periodic_counts():
    faulty = FaultyLink(Link(0.05), [LossBurst(t_start=0.5, duration=0.2, period=1.0)])
    _drive(faulty, 3000)
    assert faulty.n_dropped == 3 * 200 and faulty.n_sent == 3000


def test_faultset_wraps_only_the_faulty_direction():
    channel = make_channel("case1")
    fs = make_faults({"type": "outage", "t_start": 0.1, "duration": 0.1, "direction": "backward"})
    forward, backward = fs.wrap(channel)
    assert forward is channel.forward and isinstance(backward, FaultyLink)


# ---------------------------------------------------------------------------- sensor faults


def test_sensor_faults_change_what_halves_see_not_the_physics():
    bias = [{"type": "sensor_noise", "signal": "tau_env", "bias": 0.5}]
    clean, biased = _system("pd"), _system("pd", faults=bias)
    for _ in range(50):
        a, b = clean.tick(), biased.tick()
    assert np.all(b.tau_env == 0) and np.all(a.tau_env == 0)  # logged: true (no contact yet)
    assert not np.allclose(a.tau_s, b.tau_s)  # the slave half saw the bias
    fs = SensorNoise("tau_op", std=[0.0, 0.1], bias=1.0, t_start=1.0, duration=1.0)
    fs.reset(np.random.default_rng(0))
    assert np.array_equal(fs.apply(0.5, np.zeros(2)), np.zeros(2))
    inside = fs.apply(1.5, np.zeros(2))
    assert inside[0] == 1.0 and inside[1] != 1.0


# ---------------------------------------------------------------------------- never NaN nor raise

fault_specs = st.lists(
    st.one_of(
        st.fixed_dictionaries(
            {
                "type": st.just("delay_spike"),
                "t_start": st.floats(0, 2),
                "duration": st.floats(0.01, 2),
                "extra_delay": st.floats(0.001, 3),
                "direction": st.sampled_from(["forward", "backward", "both"]),
            }
        ),
        st.fixed_dictionaries(
            {
                "type": st.just("outage"),
                "t_start": st.floats(0, 2),
                "duration": st.floats(0.01, 3),
                "mode": st.sampled_from(["drop", "hold"]),
            }
        ),
        st.fixed_dictionaries(
            {
                "type": st.just("loss_burst"),
                "t_start": st.floats(0, 2),
                "duration": st.floats(0.01, 3),
                "p": st.floats(0.01, 1),
            }
        ),
        st.fixed_dictionaries(
            {
                "type": st.just("sensor_noise"),
                "signal": st.sampled_from(["tau_op", "tau_env", "q_s", "dq_m"]),
                "std": st.floats(0, 1),
                "bias": st.floats(-1, 1),
            }
        ),
        st.fixed_dictionaries(
            {
                "type": st.just("param_mismatch"),
                "scale": st.floats(0.5, 1.5),
                "side": st.sampled_from(["master", "slave", "both"]),
            }
        ),
        st.fixed_dictionaries(
            {"type": st.just("wall_stiffness"), "stiffness": st.floats(500, 5e4)}
        ),
    ),
    min_size=1,
    max_size=3,
)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    spec=fault_specs,
    controller=st.sampled_from(["predictive_pd", "pd", "wave", "delay_free"]),
    compensation=st.sampled_from(["measured", "max"]),
)
def test_faults_never_raise_nor_give_nan(spec, controller, compensation):
    if controller != "predictive_pd":
        compensation = "measured"
    env = _numpy_env(
        scenario="case1.2", controller=controller, compensation=compensation, faults=spec,
        duration=3.0, agent_dt=0.05,
    )  # fmt: skip
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(ZERO)
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        done = terminated or truncated
    if terminated:
        assert info["termination_reason"].startswith("unstable")
    env.close()


@pytest.mark.parametrize("compensation", ["measured", "max"])
def test_predictive_pd_counts_stale_packets_past_declared_bound(compensation):
    # beyond T* plus the halves' history margin (HISTORY_MARGIN = 3 s)
    spike = {"type": "delay_spike", "t_start": 0.5, "duration": 5.0, "extra_delay": 5.0}
    sc = get_scenario("case1.1")
    ctrl = make_controller("predictive_pd", compensation=compensation)
    system = TeleopSystem(make_plant("numpy", wall=False), "case1", ctrl, sc.make_operator(),
                          faults=[spike])  # fmt: skip
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    for _ in range(7000):
        tick = system.tick()
    assert np.all(np.isfinite(tick.q_s))
    assert ctrl.master.stale_packets > 0 and ctrl.slave.stale_packets > 0


def test_predictor_copies_stay_consistent_through_a_spike_within_the_margin():
    spike = {"type": "delay_spike", "t_start": 0.5, "duration": 1.0, "extra_delay": 1.5}
    sc = get_scenario("case1.1")
    ctrl = make_controller("predictive_pd")
    system = TeleopSystem(make_plant("numpy", wall=False), "case1", ctrl, sc.make_operator(),
                          faults=[spike])  # fmt: skip
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    for _ in range(2500):
        system.tick()
        np.testing.assert_allclose(ctrl.master.zhat, ctrl.slave.zhat, atol=1e-12, rtol=0)
    assert ctrl.master.stale_packets == 0


def test_env_reports_fault_counts_and_same_seed_same_faults():
    spec = [{"type": "loss_burst", "t_start": 0.1, "duration": 0.2, "p": 0.5},
            {"type": "sensor_noise", "signal": "tau_op", "std": 0.1}]  # fmt: skip
    runs = []
    for _ in range(2):
        env = _numpy_env(faults=spec, duration=0.5)
        env.reset(seed=3)
        obs = [env.step(ZERO) for _ in range(50)]
        runs.append(obs)
        env.close()
    a, b = runs
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(a, b, strict=True))
    counts = a[-1][4]["fault_counts"]
    assert 0 < counts["dropped_forward"] < 200
    assert counts == b[-1][4]["fault_counts"]


def test_plant_faults_reach_the_true_plant_only():
    env = _numpy_env(faults=[{"type": "param_mismatch", "scale": 0.5, "side": "slave"},
                             {"type": "wall_stiffness", "stiffness": 500.0}])  # fmt: skip
    plant = env.unwrapped.system.plant
    assert plant.k == 500.0
    assert np.allclose(plant.theta_s, 0.5 * plant.theta_m)
    assert np.allclose(env.unwrapped.system.controller.slave.layer.theta_hat, plant.theta_m)
    env.close()


# ---------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ({"type": "spike"}, "unknown fault type 'spike'"),
        ({"type": "delay_spike", "t_start": 1, "duration": 1}, r"needs key\(s\) \['extra_delay'\]"),
        ({"type": "outage", "t_start": 1, "duration": 1, "mode": "pause"}, "mode must be one of"),
        ({"type": "outage", "t_start": -1, "duration": 1}, "t_start must be >= 0"),
        ({"type": "outage", "t_start": 0, "duration": 0}, "duration must be > 0"),
        ({"type": "loss_burst", "t_start": 0, "duration": 1, "p": 0}, r"p must be in \(0, 1\]"),
        ({"type": "loss_burst", "t_start": 0, "duration": 1, "period": 0.5}, "period must be >"),
        ({"type": "sensor_noise", "signal": "force"}, "signal must be one of"),
        ({"type": "sensor_noise", "signal": "tau_op", "std": -1}, "std must be .* >= 0"),
        ({"type": "sensor_noise", "signal": "tau_op", "bias": [1, 2, 3]}, "bias must be a number"),
        ({"type": "param_mismatch", "scale": 0}, "scale must be > 0"),
        ({"type": "wall_stiffness", "stiffness": float("nan")}, "stiffness must be a finite"),
        ({"type": "delay_spike", "t_start": 0, "duration": 1, "extra_delay": 1, "x": 1}, "unknown"),
        ("outage", "faults must be None, a Fault"),
        ([3], r"faults\[0\] must be a Fault"),
    ],
)
def test_bad_fault_specs_name_the_value(spec, match):
    with pytest.raises(ValueError, match=match):
        make_faults(spec)
    with pytest.raises(ValueError, match=match):
        _numpy_env(faults=spec)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"wall": "yes"}, "wall must be True"),
        ({"agent_dt": True}, "agent_dt must be"),
        ({"reward_weights": [1]}, "reward_weights must be a dict"),
        ({"delay": 1e300}, r"delay bound T\* must be <= 60"),
        ({"delay": {"forward": 0.1, "backward": 120.0}}, r"delay bound T\* must be <= 60"),
    ],
)
def test_env_keyword_gaps_are_closed(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _numpy_env(**kwargs)


def test_env_accepts_numpy_scalars():
    env = _numpy_env(duration=np.float32(0.5), agent_dt=np.float64(0.01), wall=np.bool_(False),
                     wall_stiffness=np.int64(3000), operator_noise=np.float32(0.01))  # fmt: skip
    env.reset(seed=0)
    env.step(ZERO)
    env.close()


_scalar = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
    st.text(alphabet="abcex_12", max_size=6),
)  # fmt: skip
_delay_leaf = st.one_of(_scalar, st.sampled_from(["case1", "case2", "none"]))
_profile = st.fixed_dictionaries(
    {"type": st.sampled_from(["constant", "sinusoid", "random", "preset", "trace", "bogus"])},
    optional={
        "delay": _scalar, "mean": _scalar, "amplitude": _scalar, "omega": _scalar,
        "t_max": _scalar, "rate_max": _scalar, "name": _delay_leaf, "times": st.lists(_scalar),
        "delays": st.lists(_scalar), "n_terms": _scalar,
    },
)  # fmt: skip
_direction = st.one_of(_delay_leaf, _profile)
_loss = st.one_of(
    _scalar,
    st.fixed_dictionaries(
        {"type": st.sampled_from(["bernoulli", "gilbert", "x"])},
        optional={"p": _scalar, "rate": _scalar, "burst": _scalar, "p_gb": _scalar},
    ),
)
channel_specs = st.one_of(
    _direction,
    st.fixed_dictionaries(
        {},
        optional={
            "delay": _direction, "forward": _direction, "backward": _direction, "loss": _loss,
            "jitter": _scalar, "bogus": _scalar,
        },
    ),
)  # fmt: skip


@FAST
@given(spec=channel_specs)
@example(spec=1.797693134862316e305)  # t_max / dt overflowed to inf: once an OverflowError
def test_channel_specs_build_or_raise_value_error(spec):
    try:
        channel = make_channel(spec)
    except ValueError as err:
        assert str(err)
        return
    channel.reset(np.random.default_rng(0))
    assert 0 <= channel.t_max < math.inf
    for k in range(5):
        channel.forward.send(k, [1.0])
        channel.forward.receive(k)


env_keywords = st.fixed_dictionaries(
    {},
    optional={
        "delay": st.one_of(st.floats(-1, 2), st.sampled_from(["case1", "case9"])),
        "controller": st.sampled_from(["predictive_pd", "pd", "wave", "delay_free", "x", 3]),
        "role": st.sampled_from(["residual", "operator", "controller", "pilot"]),
        "side": st.sampled_from(["master", "slave", 1]),
        "compensation": st.sampled_from(["measured", "max", "min"]),
        "wall": st.one_of(st.booleans(), st.none(), st.just("on")),
        "wall_stiffness": _scalar,
        "wall_damping": _scalar,
        "agent_dt": st.one_of(st.sampled_from([0.001, 0.01, 0.0015, 0.0]), _scalar),
        "duration": _scalar,
        "max_residual": st.one_of(_scalar, st.lists(st.floats(-1, 2), max_size=3)),
        "operator_noise": _scalar,
        "stability_bound": _scalar,
        "theta_hat": st.one_of(st.none(), st.lists(st.floats(0.01, 1), min_size=3, max_size=3)),
        "master_params": st.one_of(st.none(), st.fixed_dictionaries({"m1": _scalar})),
        "faults": st.one_of(st.none(), fault_specs, _scalar),
    },
)


@FAST
@given(kwargs=env_keywords)
def test_env_keywords_make_or_raise_value_error(kwargs):
    try:
        env = _numpy_env(**kwargs)
    except ValueError as err:
        assert str(err)
        return
    env.reset(seed=0)
    obs, *_ = env.step(ZERO)
    assert np.all(np.isfinite(obs))
    env.close()


@pytest.fixture(scope="module")
def stepping_env():
    env = _numpy_env()
    env.reset(seed=0)
    yield env
    env.close()


@FAST
@given(
    action=st.one_of(
        st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=3),
        st.lists(st.floats(-1, 1, width=32), min_size=2, max_size=2).map(np.float32),
        _scalar,
    )
)
def test_actions_step_or_raise_value_error(stepping_env, action):
    try:
        obs, reward, terminated, truncated, _ = stepping_env.step(action)
    except ValueError as err:
        assert "action" in str(err)
        return
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)
    if terminated or truncated:
        stepping_env.reset(seed=0)


# ---------------------------------------------------------------------------- long runs, leaks


def _traced_growth(run, warm: int, settle: int, measure: int) -> int:
    """Bytes still held after ``measure`` calls of ``run`` (untraced ``warm`` calls, then
    ``settle`` traced ones that fill ring buffers and in-flight packets to steady state)."""
    for _ in range(warm):
        run()
    tracemalloc.start()
    try:
        for _ in range(settle):
            run()
        gc.collect()
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(measure):
            run()
        gc.collect()
        return tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()


def test_memory_flat_over_simulated_time_with_faults():
    """tracemalloc over 12 simulated s (after 9 s) of the numpy harness with periodic faults:
    a leak of 8 bytes a tick would show as 96 kB. The benchmark's long run covers an hour."""
    spec = [
        {"type": "loss_burst", "t_start": 1.0, "duration": 0.5, "period": 3.0},
        {"type": "delay_spike", "t_start": 2.0, "duration": 1.0, "extra_delay": 0.7, "period": 5},
        {"type": "outage", "t_start": 0.5, "duration": 0.4, "mode": "hold", "period": 4.0},
        {"type": "sensor_noise", "signal": "tau_env", "std": 0.01},
    ]
    system = _system("predictive_pd", faults=spec, scenario="case1.1")
    # the settle part outlasts the halves' history (T* + HISTORY_MARGIN = 3.35 s); 9 s and
    # 21 s: the same phase of every fault period (3, 4 s; the 5 s spike is idle at both)
    growth = _traced_growth(system.tick, warm=5000, settle=4000, measure=12000)
    assert growth < 60_000, f"{growth} bytes held after 12000 ticks"


def test_memory_flat_over_thousands_of_resets():
    env = _numpy_env(faults=[{"type": "sensor_noise", "signal": "tau_op", "std": 0.1}])
    seeds = iter(range(10**6))

    def cycle():
        env.reset(seed=next(seeds))
        env.step(ZERO)

    growth = _traced_growth(cycle, warm=400, settle=100, measure=1000)
    env.close()
    assert growth < 50_000, f"{growth} bytes held after 1000 more resets (1500 in all)"


def _live_bullet_clients() -> int:
    import pybullet

    return sum(pybullet.isConnected(physicsClientId=i) for i in range(64))


def test_no_leaked_physics_clients_after_make_close():
    before = _live_bullet_clients()
    for i in range(15):
        env = gym.make("PredPDTeleop-v0")
        env.reset(seed=i)
        env.step(ZERO)
        env.close()
        env.close()  # twice is fine
    assert _live_bullet_clients() == before
    vec = gym.vector.SyncVectorEnv([lambda: gym.make("PredPDTeleop-v0") for _ in range(2)])
    vec.reset(seed=0)
    assert _live_bullet_clients() == before + 2
    vec.close()
    assert _live_bullet_clients() == before


def _faulty_env_fn():
    return gym.make("PredPDTeleop-v0", backend="numpy")


# the worker's error is wanted here; gymnasium reports it as warnings before raising it
@pytest.mark.filterwarnings("ignore:.*ERROR:")
def test_async_vector_env_leaves_no_process_even_after_a_worker_raised():
    ctx = "fork" if "fork" in multiprocessing.get_all_start_methods() else None
    vec = gym.vector.AsyncVectorEnv([_faulty_env_fn] * 2, context=ctx)
    vec.reset(seed=0)
    vec.step(np.zeros((2, 2), dtype=np.float32))
    processes = list(vec.processes)
    with pytest.raises(ValueError, match="action must lie in"):
        vec.step(np.full((2, 2), 5.0, dtype=np.float32))  # raises inside the workers
    vec.close()
    for p in processes:
        p.join(timeout=10)
        assert not p.is_alive()
    assert not [c for c in multiprocessing.active_children() if c in processes]


# ---------------------------------------------------------------------------- pickling, sharing


def test_pickle_round_trip_reproduces_rollout():
    kwargs = {
        "delay": {"delay": "case1", "loss": {"type": "gilbert", "rate": 0.1, "burst": 5}},
        "faults": [{"type": "delay_spike", "t_start": 0.1, "duration": 0.2, "extra_delay": 0.5},
                   {"type": "sensor_noise", "signal": "tau_op", "std": 0.05}],
    }  # fmt: skip
    env = _numpy_env(**kwargs)
    env.reset(seed=1)
    env.step(ZERO)  # mid-episode: EzPickle rebuilds from the constructor arguments
    clone = pickle.loads(pickle.dumps(env))
    for e in (env, clone):
        e.reset(seed=7)
    for _ in range(40):
        a, b = env.step(ZERO), clone.step(ZERO)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]
    env.close()
    clone.close()


def test_one_spec_object_serves_several_envs_without_crosstalk():
    channel = make_channel({"delay": "case1", "loss": 0.2})
    controller = make_controller("pd")
    faults = FaultSet([LossBurst(0.1, 0.3, p=0.5), SensorNoise("tau_env", std=0.1)])
    kwargs = {"delay": channel, "controller": controller, "faults": faults, "duration": 0.5}
    alone = _numpy_env(**kwargs)
    alone.reset(seed=0)
    expected = [alone.step(ZERO)[0] for _ in range(30)]
    vec = gym.vector.SyncVectorEnv([lambda: _numpy_env(**kwargs) for _ in range(2)])
    vec.reset(seed=[0, 0])
    for k in range(30):
        obs = vec.step(np.zeros((2, 2), dtype=np.float32))[0]
        np.testing.assert_array_equal(obs[0], expected[k])
        np.testing.assert_array_equal(obs[1], expected[k])
    vec.close()
    alone.close()
    assert isinstance(controller, Controller)


# ---------------------------------------------------------------------------- the report


def test_report_smoke(tmp_path):
    from benchmarks import robustness

    rows = [
        robustness.run_case("pd", "none", [], "quick"),
        robustness.run_case("pd", "outage", [{"type": "outage", "t_start": 3, "duration": 1}],
                            "quick"),
    ]  # fmt: skip
    assert all(r["stable"] for r in rows) and rows[1]["lost_packets"] > 0
    # the grid's classifier on the run's own measures: the release is long enough for the
    # residual motion (NaN would hide an oscillation) and the push for the growth window
    for r in rows:
        assert math.isfinite(r["residual_motion"]) and math.isfinite(r["growth_ratio"])
        assert r["outcome"] == metrics.outcome(r, contact=True) == "stable"
    long = robustness.long_run(8.0)
    robustness.write_report(rows, long, "quick", 1.0, tmp_path)
    text = (tmp_path / "robustness.md").read_text()
    assert "| outage | yes (stable) |" in text and "Long run" in text
    assert "| pd | outage | stable |" in text
    with open(tmp_path / "robustness.csv", newline="") as f:
        written = list(csv.DictReader(f))
    assert [r["outcome"] for r in written] == ["stable", "stable"]
    with pytest.raises(SystemExit):
        robustness.main(["--jobs", "0"])
    with pytest.raises(SystemExit):
        robustness.main(["--long-run-s", "nan"])


def test_shipped_report_outcomes_recompute_from_its_measures():
    """Every row of the shipped robustness.csv carries the outcome that the grid's classifier
    gives its own measures, and the markdown report shows it per controller and fault."""
    from benchmarks import robustness

    with open(robustness.RESULTS / "robustness.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    text = (robustness.RESULTS / "robustness.md").read_text()
    assert len(rows) == len(robustness.faults_for("full")) * len(CONTROLLERS)
    for r in rows:
        m = {k: (r[k] == "True") if k == "stable" else float(r[k] or "nan")
             for k in ("stable", "max_abs_X", "rms_force_error_contact", "rms_force_contact",
                       *metrics.OUTCOME_KEYS)}  # fmt: skip
        if m["stable"]:
            # every measure the classifier reads is there (a NaN would pass as 'stable')
            assert all(math.isfinite(m[k]) for k in m if k != "stable"), r
        want = metrics.outcome(m, contact=True) if m["stable"] else "diverged"
        assert r["outcome"] == want in metrics.OUTCOMES, r
        assert f"| {r['controller']} | {r['fault']} | {r['outcome']} |" in text


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"type": ["x"]}, "type"),
        ({"type": "preset", "name": 3}, "preset name"),
        ({"type": "sinusoid", "mean": 0.5, "amplitude": 0.1, "random_phase": "no"}, "random_phase"),
        ("/nonexistent/trace.csv", "does not exist"),
        ({"type": "trace", "times": "ab", "delays": [0.1, 0.2]}, "numbers"),
    ],
)
def test_channel_specs_found_by_the_robustness_pass_raise_value_error(spec, match):
    from teleop_gym.channel import make_profile

    with pytest.raises(ValueError, match=match):
        make_profile(spec)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"gains": {"Kp": "a"}}, "gain Kp"),
        ({"theta_hat": "abc"}, "theta_hat0"),
        ({"theta_hat": [-1.0, 0.1, 0.1]}, "th1 > 0"),
    ],
)
def test_controller_keywords_name_the_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("PredPDTeleop-v0", duration=1.0, **kwargs)


@pytest.mark.parametrize(
    "env_id, target, match",
    [
        ("PredPDTeleopReach-v0", [1000, 1000], "arm's reach"),
        ("PredPDTeleopReach-v0", "x", "tip position"),
        ("PredPDTeleopPress-v0", -2.0, "force"),
        ("PredPDTeleop-v0", [0.3, 0.2], "option 'target'"),
    ],
)
def test_reset_target_is_checked(env_id, target, match):
    env = gym.make(env_id, duration=1.0)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"target": target})
    env.reset(seed=0)  # still usable
    env.close()


def test_observation_shows_measured_not_true_signals_under_sensor_faults():
    """With a sensor bias the agent sees what the halves see, not the true q_s."""
    bias = {"type": "sensor_noise", "signal": "q_s", "std": 0.0, "bias": 0.1}
    env = gym.make("PredPDTeleop-v0", backend="numpy", duration=1.0, faults=[bias])
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    true_q_s = env.unwrapped.system.plant.state()[2]
    np.testing.assert_allclose(obs[:2], true_q_s + 0.1, atol=1e-6)
    env.close()
