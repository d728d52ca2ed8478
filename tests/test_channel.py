# Tests of the delay channel: profiles, arrival semantics, loss, jitter, bounds and validation.
import copy
import importlib.util
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleop_gym.channel import (
    DT,
    BernoulliLoss,
    Channel,
    ConstantDelay,
    DelayProfile,
    GilbertElliottLoss,
    Link,
    Packet,
    RandomSmoothDelay,
    SinusoidalDelay,
    TraceDelay,
    TriangleDelay,
    make_channel,
    make_loss,
    make_profile,
)


def run_link(link: Link, ticks: int, seed: int = 0) -> list[Packet | None]:
    """Send the tick index each tick and collect what is received."""
    link.reset(np.random.default_rng(seed))
    received = []
    for n in range(ticks):
        link.send(n, [float(n)])
        received.append(link.receive(n))
    return received


def stamps(received: list[Packet | None]) -> np.ndarray:
    return np.array([-1 if p is None else p.stamp for p in received])


# --- paper values and profiles -----------------------------------------------------------


def test_paper_cases_and_bounds():
    case1, case2 = make_profile("case1"), make_profile("case2")
    assert (case1.t_max, case1.rate_max) == pytest.approx((0.35, 0.1))
    assert (case2.t_max, case2.rate_max) == pytest.approx((0.8, 0.3))
    t = np.linspace(0, 20, 2001)
    assert [case1(x) for x in t] == pytest.approx(0.25 + 0.1 * np.sin(t))
    assert [case2(x) for x in t] == pytest.approx(0.5 + 0.3 * np.sin(t))
    assert make_profile("none")(3.0) == 0.0
    assert make_profile(0.2)(1.0) == 0.2


def test_dict_spec_sinusoid_matches_preset():
    spec = {"type": "sinusoid", "mean": 0.5, "amplitude": 0.3, "omega": 1.0}
    profile = make_profile(spec)
    assert isinstance(profile, SinusoidalDelay)
    assert profile(1.3) == make_profile("case2")(1.3)
    assert make_profile(profile) is profile
    assert make_profile({"type": "preset", "name": "case1"})(2.0) == make_profile("case1")(2.0)


def test_random_smooth_delay_respects_both_bounds():
    for seed in range(10):
        profile = RandomSmoothDelay(t_max=0.4, rate_max=0.2, t_min=0.05, omega_max=5.0)
        profile.reset(np.random.default_rng(seed))
        t = np.arange(0, 30, 1e-3)
        values = np.array([profile(x) for x in t])
        assert values.min() >= 0.05 and values.max() <= 0.4
        assert np.max(np.abs(np.diff(values))) / 1e-3 <= 0.2 + 1e-6
        assert values.std() > 0.01  # it does vary


def test_random_smooth_delay_is_seeded():
    a, b = RandomSmoothDelay(0.3, 0.5), RandomSmoothDelay(0.3, 0.5)
    a.reset(np.random.default_rng(7))
    b.reset(np.random.default_rng(7))
    assert [a(x) for x in np.linspace(0, 10, 50)] == [b(x) for x in np.linspace(0, 10, 50)]
    b.reset(np.random.default_rng(8))
    assert [a(x) for x in np.linspace(0, 10, 50)] != [b(x) for x in np.linspace(0, 10, 50)]


def test_sinusoid_random_phase():
    profile = make_profile(
        {"type": "sinusoid", "mean": 0.3, "amplitude": 0.1, "random_phase": True}
    )
    profile.reset(np.random.default_rng(0))
    first = profile(0.0)
    profile.reset(np.random.default_rng(1))
    assert profile(0.0) != first
    assert profile.t_max == pytest.approx(0.4)


def test_trace_interpolates_and_holds(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("time,delay\n1.0,0.1\n1.5,0.2\n2.0,0.15\n")
    profile = TraceDelay.from_csv(path)
    assert profile(0.0) == 0.1 and profile(1.0) == 0.1
    assert profile(1.25) == pytest.approx(0.15)
    assert profile(1.75) == pytest.approx(0.175)
    assert profile(5.0) == 0.15
    assert profile(1.1) == pytest.approx(0.12)  # going back in t uses bisection
    assert (profile.t_max, profile.rate_max) == pytest.approx((0.2, 0.2))
    assert make_profile(str(path))(1.25) == pytest.approx(0.15)
    assert make_profile({"type": "trace", "path": path, "t_max": 0.3}).t_max == 0.3


def test_trace_columns_in_any_order_with_extras(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("seq, Delay ,time\n0,0.05,0\n1,0.05,0.01\n\n")
    assert TraceDelay.from_csv(path)(0.005) == pytest.approx(0.05)


# --- arrival semantics -------------------------------------------------------------------


@pytest.mark.parametrize("k", [0, 1, 7, 250])
def test_constant_k_tick_delay_is_exact(k):
    received = run_link(Link(k * DT), 2000)
    for n, packet in enumerate(received):
        if n < k:
            assert packet is None
        else:
            assert packet.stamp == n - k
            assert packet.payload[0] == n - k
            assert packet.time == pytest.approx((n - k) * DT)


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 5e-4])
def test_constant_delay_exact_for_other_ticks(dt):
    received = run_link(Link(0.1, dt=dt), 1000)
    k = round(0.1 / dt)
    assert all(p.stamp == n - k for n, p in enumerate(received) if n >= k)


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_sinusoid_returns_value_sent_at_t_minus_T_within_one_tick(name):
    link = Link(name)
    received = run_link(link, 20_000)
    for n, packet in enumerate(received):
        t = n * DT
        sent_at = t - link.profile(t)
        if sent_at < 0:
            assert packet is None
            continue
        assert sent_at - DT < packet.time <= sent_at + 1e-9
        assert packet.payload[0] == packet.stamp


_FORMULAS = {  # T(t) of a profile spec, written here from its definition (not the kernel)
    "case1": ("case1", lambda t: 0.25 + 0.1 * np.sin(t)),
    "triangle": (
        {"type": "triangle", "t_min": 0.05, "t_max": 0.35, "rate_max": 0.9, "phase": 0.1},
        lambda t: 0.05 + 0.3 - np.abs((0.9 * (t + 0.1)) % 0.6 - 0.3),
    ),
    "trace": (
        {"type": "trace", "times": [0.0, 1.0, 2.5, 4.0], "delays": [0.1, 0.4, 0.2, 0.3]},
        lambda t: np.interp(t, [0.0, 1.0, 2.5, 4.0], [0.1, 0.4, 0.2, 0.3]),
    ),
}


def _equation_stamps(formula, n: int) -> np.ndarray:
    """The newest stamp arrived at each tick: the largest ``j`` with ``j dt <= t - T(t)``
    (1e-9 s of tolerance), -1 before the first; away from the rounding boundaries only."""
    t = np.arange(n) * DT
    horizon = np.maximum.accumulate(t - formula(t) + 1e-9)
    return np.where(horizon >= 0, np.floor(horizon / DT), -1).astype(int), horizon / DT % 1


@pytest.mark.parametrize("name", sorted(_FORMULAS))
def test_link_and_engine_hold_the_packet_the_arrival_equation_names(name):
    """A packet sent at tick ``k`` arrives at the first tick ``t`` with ``t - T(t) >= k dt``
    and the newest by stamp is held: the Python link and the compiled engine (the runner's
    ``age_s``, the slave's forward link) both hold the stamp of the equation, ``T`` computed
    here from each profile's formula, at every tick of a 5 s run (a triangle at T+ = 0.9)."""
    from teleop_gym.runner import run_scenario

    spec, formula = _FORMULAS[name]
    n = 5000
    expected, frac = _equation_stamps(formula, n)
    clear = (frac > 1e-8) & (frac < 1 - 1e-8)  # not within rounding (1e-11 s) of a boundary
    assert clear.mean() > 0.99
    link_stamps = stamps(run_link(Link(spec), n))
    np.testing.assert_array_equal(link_stamps[clear], expected[clear])
    series = run_scenario("case1.1", "pd", delay=spec, backend="numpy", duration=n * DT,
                          delay_free_partner=False).series  # fmt: skip
    age = np.asarray(series["age_s"])
    engine = np.where(np.isnan(age), -1, np.rint((series["t"] - np.nan_to_num(age)) / DT))
    np.testing.assert_array_equal(engine[clear], expected[clear])


def test_payload_is_copied_and_read_only():
    link = Link(0.0)
    payload = np.array([1.0, 2.0])
    link.send(0, payload)
    payload[0] = 99.0
    packet = link.receive(0)
    assert packet.payload.tolist() == [1.0, 2.0]
    with pytest.raises(ValueError):
        packet.payload[0] = 3.0
    assert link.receive(0) is packet  # same tick, same packet


def test_receiver_holds_last_packet():
    link = Link(0.002)
    link.reset(np.random.default_rng(0))
    for n in range(5):
        link.send(n, [n])
        link.receive(n)
    held = link.receive(10)
    assert held.stamp == 4
    assert link.receive(11) is held


def test_delay_reports_nominal_profile():
    link = Link("case1")
    assert link.delay(1000) == pytest.approx(0.25 + 0.1 * math.sin(1.0))


def test_stamps_non_decreasing_under_jitter_and_loss():
    link = Link("case2", loss={"type": "gilbert_elliott", "rate": 0.2, "burst": 5}, jitter=0.02)
    s = stamps(run_link(link, 30_000, seed=3))
    assert np.all(np.diff(s) >= 0)
    assert np.any(np.diff(s) > 1)  # losses and jitter skip some


def test_jitter_keeps_newest_by_stamp():
    link = Link(0.0, jitter=0.01)
    received = run_link(link, 5000, seed=1)
    s = stamps(received)
    ages = np.arange(len(s)) - s
    assert np.all(np.diff(s) >= 0)
    assert ages.max() <= link.max_age_ticks == 10
    assert ages.min() == 1 and ages.mean() > 2  # a zero age needs a jitter below 1e-9 s


@pytest.mark.parametrize("p", [0.05, 0.3])
def test_bernoulli_loss_rate(p):
    n = 100_000
    link = Link(0.0, loss=p)
    s = stamps(run_link(link, n, seed=11))
    measured = np.mean(s != np.arange(n))  # the same-tick packet did not arrive
    assert link.n_lost / link.n_sent == measured
    assert abs(measured - p) < 5 * math.sqrt(p * (1 - p) / n)


def test_gilbert_elliott_rate_and_bursts():
    n = 200_000
    loss = GilbertElliottLoss.from_rate(0.1, burst=8)
    assert loss.rate == pytest.approx(0.1)
    link = Link(0.0, loss=loss)
    lost = stamps(run_link(link, n, seed=5)) != np.arange(n)
    rho = 1 - loss.p_gb - loss.p_bg  # lag-one correlation of the state chain
    sigma = math.sqrt(0.1 * 0.9 / n * (1 + rho) / (1 - rho))
    assert abs(lost.mean() - 0.1) < 5 * sigma
    edges = np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0]))
    bursts = edges[1::2] - edges[::2]
    assert bursts.mean() == pytest.approx(8, rel=0.1)
    assert lost.mean() > 0 and BernoulliLoss(0.1).rate == 0.1


def test_packet_rate_sends_one_packet_in_every_and_holds_it():
    """A 100 Hz network at 1 kHz behind a 3-tick delay: at tick n the receiver holds the
    packet of the newest tick j <= n - 3 with j % 10 == 0 (the first after reset goes), the
    other nine in ten count as lost, and a reset starts the schedule over."""
    from teleop_gym.channel import PacketRate

    n = 200
    link = Link(0.003, loss={"type": "packet_rate", "every": 10})
    s = stamps(run_link(link, n, seed=3))
    k = np.arange(n)
    expected = np.where(k >= 3, ((k - 3) // 10) * 10, -1)
    assert np.array_equal(s, expected)
    assert link.n_sent == n and link.n_lost == n - 20
    loss = PacketRate(4)
    assert [loss.lost() for _ in range(6)] == [False, True, True, True, False, True]
    loss.reset(np.random.default_rng(0))
    assert loss.lost() is False and loss.rate == 0.75


def test_gilbert_elliott_at_the_shortest_burst():
    """The documented minimum burst ``rate / (1 - rate)`` is accepted (p_gb = 1: a lost packet
    always follows a received one), not refused because the quotient rounds above 1 (found by
    the property test below on a CI run); one packet shorter is refused with the bound."""
    rate = 0.5862270244587204
    loss = GilbertElliottLoss.from_rate(rate, burst=rate / (1 - rate))
    assert loss.p_gb == 1.0 and loss.rate == pytest.approx(rate)
    with pytest.raises(ValueError, match="needs a mean burst >= rate / \\(1 - rate\\)"):
        GilbertElliottLoss.from_rate(rate, burst=rate / (1 - rate) - 0.01)


def test_same_seed_same_packet_timings():
    spec = {
        "forward": {"type": "random", "t_max": 0.3, "rate_max": 0.4},
        "backward": "case1",
        "loss": {"type": "gilbert_elliott", "rate": 0.05, "burst": 3},
        "jitter": 0.005,
    }

    def trace(seed):
        channel = make_channel(spec)
        channel.reset(np.random.default_rng(seed))
        out = []
        for n in range(5000):
            channel.forward.send(n, [n])
            channel.backward.send(n, [n])
            f, b = channel.forward.receive(n), channel.backward.receive(n)
            out.append((f and f.stamp, b and b.stamp))
        return out

    assert trace(42) == trace(42)
    assert trace(42) != trace(43)


def test_asymmetric_directions_are_independent():
    def forward_stamps(backward, seed=9):
        channel = make_channel({"forward": "case1", "backward": backward, "loss": 0.2})
        channel.reset(np.random.default_rng(seed))
        f, b = [], []
        for n in range(20_000):
            channel.forward.send(n, [n])
            channel.backward.send(n, [n])
            f.append(channel.forward.receive(n))
            b.append(channel.backward.receive(n))
        return stamps(f), stamps(b)

    f1, b1 = forward_stamps(0.05)
    f2, b2 = forward_stamps({"type": "sinusoid", "mean": 0.6, "amplitude": 0.2})
    np.testing.assert_array_equal(f1, f2)  # the backward spec does not touch the forward link
    assert not np.array_equal(b1, b2)
    channel = make_channel({"delay": 0.0, "loss": 0.2})
    channel.reset(np.random.default_rng(0))
    lost = np.zeros((2, 20_000), bool)
    for n in range(20_000):
        for i, link in enumerate((channel.forward, channel.backward)):
            link.send(n, [n])
            lost[i, n] = link.receive(n) is None or link.receive(n).stamp != n
    assert abs(np.corrcoef(lost)[0, 1]) < 0.05  # independent loss draws
    assert channel.forward.loss is not channel.backward.loss


def test_channel_shapes_and_symmetry():
    channel = make_channel("case1")
    assert channel.symmetric and channel.t_max == pytest.approx(0.35)
    assert channel.forward.profile is channel.backward.profile
    assert make_channel({"forward": 0.1, "backward": 0.1}).symmetric
    assert not make_channel({"forward": 0.1, "backward": 0.2}).symmetric
    assert not make_channel({"delay": 0.1, "jitter": 0.001}).symmetric
    assert not make_channel({"delay": 0.1, "loss": 0.01}).symmetric
    assert make_channel({"delay": 0.1, "loss": 0.0}).symmetric
    both = make_channel({"forward": "case2", "backward": {"delay": 0.1, "jitter": 0.01}})
    assert both.t_max == pytest.approx(0.8) and both.backward.t_max == pytest.approx(0.11)
    assert make_channel(channel) is channel
    random = make_channel({"type": "random", "t_max": 0.3, "rate_max": 0.5})
    random.reset(np.random.default_rng(0))
    assert random.symmetric  # one shared random draw both ways
    independent = make_channel(
        {"forward": {"type": "random", "t_max": 0.3, "rate_max": 0.5}, "backward": "case1"}
    )
    independent.reset(np.random.default_rng(0))
    assert not independent.symmetric


def test_channel_survives_pickle_and_deepcopy_mid_episode():
    spec = {"forward": "case1", "backward": {"delay": 0.1, "loss": 0.2, "jitter": 0.01}}
    channel = make_channel(spec)
    channel.reset(np.random.default_rng(4))

    def step(c, ticks):
        out = []
        for n in ticks:
            c.forward.send(n, [n])
            c.backward.send(n, [n])
            f, b = c.forward.receive(n), c.backward.receive(n)
            out.append((f and f.stamp, b and b.stamp))
        return out

    step(channel, range(500))
    clones = [pickle.loads(pickle.dumps(channel)), copy.deepcopy(channel)]
    expected = step(channel, range(500, 3000))
    assert all(step(clone, range(500, 3000)) == expected for clone in clones)


def test_channel_reset_gives_independent_random_directions():
    spec = {"type": "random", "t_max": 0.3, "rate_max": 0.5}
    channel = make_channel({"forward": spec, "backward": spec})
    channel.reset(np.random.default_rng(0))
    assert channel.forward.delay(1234) != channel.backward.delay(1234)
    assert not channel.symmetric


def test_send_only_still_bounded():
    link = Link("case1")
    link.reset(np.random.default_rng(0))
    for n in range(5000):
        link.send(n, [n])
        assert link.buffer_len <= link.max_buffer
    assert link.receive(5000).stamp >= 5000 - link.max_age_ticks


def test_memory_bounded_over_ten_simulated_minutes():
    """10 simulated minutes at 1 kHz; an hour (3.6e6 ticks) took 6-11 s here, by machine load."""
    link = Link("case2", jitter=0.005)
    link.reset(np.random.default_rng(0))
    payload = np.zeros(4)
    ticks = 600_000
    longest = 0
    for n in range(ticks):
        link.send(n, payload)
        if link.buffer_len > longest:
            longest = link.buffer_len
        link.receive(n)
    assert longest <= link.max_buffer == math.ceil(0.805 / DT) + 2
    assert link.receive(ticks - 1).stamp >= ticks - 1 - link.max_age_ticks


# --- hypothesis properties ---------------------------------------------------------------


@st.composite
def link_specs(draw):
    kind = draw(st.sampled_from(["constant", "sinusoid", "random", "preset"]))
    if kind == "constant":
        delay = draw(st.floats(0.0, 0.2))
    elif kind == "sinusoid":
        mean = draw(st.floats(0.0, 0.3))
        amplitude = draw(st.floats(0.0, mean))
        omega_cap = 0.95 / amplitude if amplitude > 0 else 50.0
        omega = draw(st.floats(0.0, min(50.0, omega_cap)))
        phase = draw(st.floats(0.0, 2 * math.pi))
        delay = {"type": kind, "mean": mean, "amplitude": amplitude, "omega": omega, "phase": phase}
    elif kind == "random":
        t_max = draw(st.floats(0.0, 0.3))
        rate_max = draw(st.floats(0.0, 0.95))
        delay = {"type": kind, "t_max": t_max, "rate_max": rate_max, "omega_max": 20.0}
    else:
        delay = draw(st.sampled_from(["case1", "case2", "none"]))
    jitter = draw(st.sampled_from([0.0, 0.0, 1e-3, 0.0137]))
    dt = draw(st.sampled_from([1e-3, 2e-3, 5e-4]))
    return delay, jitter, dt


@settings(max_examples=60, deadline=None)
@given(spec=link_specs(), seed=st.integers(0, 2**32 - 1))
def test_property_stamps_monotone_and_age_bounded(spec, seed):
    delay, jitter, dt = spec
    link = Link(delay, dt=dt, jitter=jitter)
    s = stamps(run_link(link, 1500, seed=seed))
    assert np.all(np.diff(s) >= 0)
    arrived = s >= 0
    ages = (np.arange(len(s)) - s)[arrived]
    assert np.all(ages >= 0)
    assert np.all(ages * dt <= link.t_max + dt + 1e-9)  # one tick of discretisation
    assert np.all(ages <= link.max_age_ticks)
    first = np.argmax(arrived) if arrived.any() else len(s)
    assert first <= link.max_age_ticks  # without loss something arrives by T* + jitter


@settings(max_examples=30, deadline=None)
@given(
    spec=link_specs(),
    p=st.floats(0.0, 0.6),
    burst=st.floats(1.0, 10.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_lossy_stamps_monotone(spec, p, burst, seed):
    delay, jitter, dt = spec
    loss = {"type": "gilbert_elliott", "rate": p, "burst": max(burst, p / (1 - p))}
    link = Link(delay, dt=dt, jitter=jitter, loss=loss)
    received = run_link(link, 1500, seed=seed)
    s = stamps(received)
    assert np.all(np.diff(s) >= 0)
    assert np.all((np.arange(len(s)) - s)[s >= 0] >= 0)
    assert all(p.payload[0] == p.stamp for p in received if p is not None)


# --- validation ---------------------------------------------------------------------------


class _TooLong(DelayProfile):
    t_max, rate_max = 0.1, 0.0

    def __call__(self, t):
        return 0.2


class _TooFast(DelayProfile):
    t_max, rate_max = 1.0, 0.5

    def __call__(self, t):
        return 0.5 + 0.4 * math.sin(5 * t)  # |dT/dt| up to 2


@pytest.mark.parametrize("profile", [_TooLong(), _TooFast()])
def test_runtime_check_of_custom_profiles(profile):
    link = Link(profile)
    with pytest.raises(ValueError, match="t_max|Assumption 1"):
        run_link(link, 2000)


@pytest.mark.parametrize(
    "spec, match",
    [
        (-0.1, "delay must be >= 0"),
        (float("nan"), "finite"),
        (float("inf"), "finite"),
        (True, "cannot build"),
        ([0.1], "cannot build"),
        ("case3", "unknown delay name"),
        ({"mean": 0.1}, "needs a 'type'"),
        ({"type": "wave"}, "unknown delay type"),
        ({"type": "constant", "delay": 0.1, "typo": 1}, "unknown key"),
        ({"type": "constant"}, r"needs key\(s\) \[.delay.\]"),
        ({"type": "sinusoid", "mean": 0.1, "amplitude": 0.2}, "delay must be >= 0"),
        ({"type": "sinusoid", "mean": 0.5, "amplitude": 0.5, "omega": 2.0}, "Assumption 1"),
        ({"type": "sinusoid", "mean": 0.5, "amplitude": 0.3, "t_max": 0.7}, "t_max must be at"),
        ({"type": "sinusoid", "mean": 0.5, "amplitude": 0.3, "rate_max": 0.2}, "rate_max"),
        ({"type": "sinusoid", "mean": 0.5, "amplitude": 0.3, "rate_max": 1.0}, "rate_max"),
        ({"type": "constant", "delay": 0.3, "t_max": 0.2}, "at least its own bound 0.3"),
        ({"type": "random", "t_max": 0.3, "rate_max": 1.0}, "rate_max must be < 1"),
        ({"type": "random", "t_max": 0.3, "rate_max": 0.5, "t_min": 0.4}, "t_min"),
        ({"type": "random", "t_max": 0.3, "rate_max": 0.5, "n_terms": 0}, "n_terms"),
        ({"type": "random", "t_max": 0.3, "rate_max": 0.5, "omega_min": 0}, "omega_min"),
        ({"type": "trace", "times": [0, 1], "delays": [0.1, -0.1]}, "delay must be >= 0"),
        ({"type": "trace", "times": [0, 0.1], "delays": [0.0, 0.2]}, "Assumption 1"),
        ({"type": "trace", "times": [0, 1], "delays": [0.1]}, "same length"),
        ({"type": "trace", "times": [], "delays": []}, "same length"),
        ({"type": "trace", "times": [0, 1], "delays": [0.1, 0.2], "t_max": 0.15}, "at least its"),
        ({"type": "preset", "name": "case1", "x": 1}, "only 'name'"),
    ],
)
def test_invalid_profile_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        make_profile(spec)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty trace file"),
        ("time\n0\n", r"lacks column\(s\) \['delay'\]"),
        ("t,d\n0,0.1\n", "lacks column"),
        ("time,delay\n", "no samples"),
        ("time,delay\n0,0.1\n0.5,0.1\n0.4,0.1\n", "increase strictly"),
        ("time,delay\n0,0.1\n0.1,0.1\n0.1,0.1\n", "increase strictly"),
        ("time,delay\n0,0.1\n1,nan\n", "finite"),
        ("time,delay\n0,0.1\nnan,0.1\n", "finite"),
        ("time,delay\n0,0.1\n1,abc\n", "line 3"),
        ("time,delay\n0,0.1\n1\n", "line 3"),
    ],
)
def test_malformed_trace_files(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        TraceDelay.from_csv(path)


def test_trace_spacing_must_be_multiple_of_dt():
    trace = TraceDelay([0.0, 0.0105, 0.02], [0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match=r"multiple of dt=0.001"):
        Link(trace)
    with pytest.raises(ValueError, match="multiple of dt"):
        Link(TraceDelay([0.0, 0.0005], [0.1, 0.1]))
    Link(TraceDelay([0.0, 0.01, 0.5], [0.1, 0.1, 0.1]))
    Link(TraceDelay([0.0, 0.0105], [0.1, 0.1]), dt=5e-4)
    Link(TraceDelay([1.0], [0.1]))


@pytest.mark.parametrize(
    "loss, match",
    [
        (1.0, r"in \[0, 1\)"),
        (-0.1, r"in \[0, 1\)"),
        (float("nan"), "finite"),
        ("high", "cannot build a loss"),
        ({"type": "bernoulli", "p": 1.5}, r"\[0, 1\)"),
        ({"type": "burst"}, "unknown loss type"),
        ({"type": "gilbert_elliott", "p_gb": 0.1, "p_bg": 0.0}, "p_bg"),
        ({"type": "gilbert_elliott", "p_gb": 1.2, "p_bg": 0.5}, "p_gb"),
        ({"type": "gilbert_elliott", "p_gb": 0.1, "p_bg": 0.5, "loss_good": 1.0}, "loss_good"),
        ({"type": "gilbert_elliott", "rate": 1.0, "burst": 3}, "loss rate"),
        ({"type": "gilbert_elliott", "rate": 0.1, "burst": 0.5}, "burst"),
        ({"type": "gilbert_elliott", "rate": 0.6, "burst": 1.2}, "needs a mean burst >="),
        ({"type": "gilbert_elliott", "rate": 0.1, "burst": 2, "p_bg": 0.1}, "unknown key"),
        ({"type": "packet_rate", "every": 1}, ">= 2 ticks"),
        ({"type": "packet_rate", "every": 2.5}, "every"),
    ],
)
def test_invalid_loss(loss, match):
    with pytest.raises(ValueError, match=match):
        make_loss(loss)
    with pytest.raises(ValueError, match=match):
        make_channel({"delay": 0.1, "loss": loss})


@pytest.mark.parametrize(
    "spec, dt, match",
    [
        ({"delay": 0.1, "jitter": -0.01}, DT, "jitter must be >= 0"),
        ({"delay": 0.1, "jitter": float("nan")}, DT, "jitter must be a finite"),
        (0.1, 0.0, "dt must be > 0"),
        (0.1, float("nan"), "dt must be a finite"),
        ({"delay": 0.1, "lag": 2}, DT, "unknown channel key"),
        ({"loss": 0.1}, DT, "needs 'delay'"),
        ({"forward": 0.1}, DT, "needs 'backward' or 'delay'"),
        ({"forward": {"delay": 0.1, "bogus": 1}, "backward": 0.1}, DT, "direction spec"),
        ({"forward": {"loss": 0.1}, "backward": 0.1}, DT, "direction spec"),
        (make_channel(0.1, dt=2e-3), DT, "differs from the requested dt"),
    ],
)
def test_invalid_channel_specs(spec, dt, match):
    with pytest.raises(ValueError, match=match):
        make_channel(spec, dt=dt)


def test_invalid_use_of_links():
    link = Link(0.01)
    link.send(5, [0.0])
    with pytest.raises(ValueError, match="send tick must increase"):
        link.send(5, [0.0])
    link.receive(10)
    with pytest.raises(ValueError, match="receive tick must not decrease"):
        link.receive(9)
    with pytest.raises(ValueError, match="numpy.random.Generator"):
        link.reset(42)
    with pytest.raises(ValueError, match="two Link objects"):
        Channel(link, "case1")
    with pytest.raises(ValueError, match="distinct"):
        Channel(link, link)
    with pytest.raises(ValueError, match="same dt"):
        Channel(Link(0.1), Link(0.1, dt=2e-3))


def test_delay_defaults():
    assert DT == 1e-3
    assert isinstance(make_profile(0), ConstantDelay)
    assert make_loss(0) is None and make_loss(None) is None
    assert make_channel("none").t_max == 0.0


def test_benchmark_smoke(capsys):
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_channel.py"
    spec = importlib.util.spec_from_file_location("bench_channel", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    figures = bench.main(["--ticks", "500", "--repeat", "1", "--delay", '{"delay": 0.01}'])
    assert figures["one_direction_us"] > 0 and figures["deque_us"] > 0
    assert "ratio to the deque" in capsys.readouterr().out


# --- every arrival, in stamp order (Link.arrivals) ---------------------------------------


def run_link_arrivals(link: Link, ticks: int, seed: int = 0) -> list[list[Packet]]:
    """Like :func:`run_link`, collecting a copy of ``link.arrivals`` at each tick."""
    link.reset(np.random.default_rng(seed))
    out = []
    for n in range(ticks):
        link.send(n, [float(n)])
        held = link.receive(n)
        arrived = list(link.arrivals)
        assert link.receive(n) is held and link.arrivals == arrived  # same tick, same answer
        if arrived:
            assert arrived[-1] is held  # the newest arrival is the held packet
        out.append(arrived)
    return out


@pytest.mark.parametrize(
    "spec",
    ["case1", "case2", 0.1, {"type": "triangle", "t_max": 0.4, "t_min": 0.05, "rate_max": 0.9}],
)
def test_link_arrivals_are_every_packet_once_in_stamp_order(spec):
    link = Link(spec)
    per_tick = run_link_arrivals(link, 12_000)
    flat = [p.stamp for arrived in per_tick for p in arrived]
    newest = max(p.stamp for arrived in per_tick for p in arrived)
    assert flat == list(range(newest + 1))  # none skipped, none twice, in order
    assert all(p.payload[0] == p.stamp and p.time == p.stamp * DT for a in per_tick for p in a)
    if not isinstance(spec, float):
        # while T(t) shrinks several packets arrive in one tick: the newest alone misses some
        assert max(len(a) for a in per_tick) >= 2
        assert len(set(stamps(run_link(Link(spec), 12_000)))) - 1 < len(flat)


def test_link_arrivals_under_loss_and_jitter_are_what_was_not_lost_in_order():
    link = Link("case2", loss={"type": "gilbert_elliott", "rate": 0.2, "burst": 5}, jitter=0.02)
    per_tick = run_link_arrivals(link, 20_000, seed=3)
    flat = np.array([p.stamp for a in per_tick for p in a])
    assert np.all(np.diff(flat) > 0)  # strictly increasing: across ticks too
    # lost packets, and (a 20 ms jitter bound at 1 ms ticks) most are overtaken by newer ones
    assert 0.1 * 20_000 < flat.size < 20_000 - link.n_lost
    held = stamps(run_link(link, 20_000, seed=3))
    assert set(held[held >= 0]) <= set(flat.tolist())


def test_link_arrivals_empty_on_quiet_ticks_and_after_reset():
    link = Link(0.005)
    link.send(0, [0.0])
    assert link.receive(0) is None and link.arrivals == []
    for n in range(1, 6):
        link.receive(n)
    assert [p.stamp for p in link.arrivals] == [0]
    link.receive(6)
    assert link.arrivals == [] and link.receive(6).stamp == 0  # held, not arrived again
    link.reset(np.random.default_rng(0))
    assert link.arrivals == [] and link.receive(0) is None


def test_faulty_link_passes_every_arrival_through_its_faults():
    from teleop_gym.faults import DelaySpike, FaultyLink, Outage

    def drive(faulty, ticks):
        per_tick = []
        for n in range(ticks):
            faulty.send(n, [float(n)])
            held = faulty.receive(n)
            per_tick.append(list(faulty.arrivals))
            if per_tick[-1]:
                assert per_tick[-1][-1] is held
        return per_tick

    # a "hold" outage loses nothing: at its end every held packet arrives at once
    faulty = FaultyLink(Link("case1"), [Outage(t_start=2.0, duration=0.5, mode="hold")])
    per_tick = drive(faulty, 6000)
    flat = [p.stamp for a in per_tick for p in a]
    assert flat == list(range(flat[-1] + 1)) and faulty.n_lost == 0
    assert all(not a for a in per_tick[2000:2500]) and len(per_tick[2500]) > 400
    # a delay spike holds each packet back by its extra delay, and drops none
    faulty = FaultyLink(Link("case1"), [DelaySpike(t_start=2.0, duration=1.0, extra_delay=0.3)])
    flat = [p.stamp for a in drive(faulty, 6000) for p in a]
    assert flat == list(range(flat[-1] + 1))
    # a "drop" outage discards every packet that arrives during it, each one counted
    link = Link("case1")
    faulty = FaultyLink(link, [Outage(t_start=2.0, duration=0.5)])
    per_tick = drive(faulty, 6000)
    flat = [p.stamp for a in per_tick for p in a]
    assert np.all(np.diff(flat) > 0) and all(not a for a in per_tick[2000:2500])
    assert faulty.n_dropped == 500
    lost = set(range(flat[-1] + 1)) - set(flat)
    assert len(lost) == faulty.n_dropped + faulty.n_discarded
    assert faulty.n_discarded > 1  # every packet arrived in the outage, not one a tick


# --- T+ realised: the triangle profile --------------------------------------------------


def _realised_rate(profile, seconds: float, dt: float = 1e-3) -> float:
    values = np.array([profile(n * dt) for n in range(int(round(seconds / dt)) + 1)])
    return float(np.max(np.abs(np.diff(values))) / dt)


@pytest.mark.parametrize("rate", [0.05, 0.3, 0.6, 0.9, 0.95])
def test_triangle_realises_its_declared_rate_and_the_link_accepts_it(rate):
    profile = make_profile({"type": "triangle", "t_min": 0.05, "t_max": 0.4, "rate_max": rate})
    assert isinstance(profile, TriangleDelay) and profile.rate_max == rate
    seconds = 2.5 * profile.period
    realised = _realised_rate(profile, seconds)
    assert realised == pytest.approx(rate, rel=0.01)
    values = [profile(n * 1e-3) for n in range(int(seconds / 1e-3))]
    assert min(values) == pytest.approx(0.05, abs=1e-3) and max(values) <= 0.4 + 1e-12
    assert max(values) == pytest.approx(0.4, abs=rate * 1e-3 + 1e-12)
    link = Link(profile)
    per_tick = run_link_arrivals(link, int(seconds / 1e-3))  # no Assumption-1 error
    flat = [p.stamp for a in per_tick for p in a]
    assert flat == list(range(flat[-1] + 1))
    if rate >= 0.9:  # falling at T+ ~ 1: about two packets arrive per tick
        assert max(len(a) for a in per_tick) == 2
    # through a channel spec as well, both ways
    channel = make_channel({"forward": {"type": "triangle", "t_max": 0.4, "rate_max": rate},
                            "backward": 0.1})  # fmt: skip
    assert channel.forward.profile.rate_max == rate and channel.t_max == 0.4


def test_random_profile_rate_max_is_a_bound_not_what_it_realises():
    """The documented gap: a declared T+ = 0.95 realises far less; the triangle reaches it."""
    for seed in range(3):
        profile = RandomSmoothDelay(t_max=0.6, rate_max=0.95)
        profile.reset(np.random.default_rng(seed))
        assert _realised_rate(profile, 60.0) < 0.5
    triangle = TriangleDelay(t_max=0.6, rate_max=0.95)
    assert _realised_rate(triangle, 3.0) == pytest.approx(0.95, rel=0.01)


def test_triangle_phase_and_identity():
    a = TriangleDelay(0.3, 0.5, t_min=0.1)
    assert a(0.0) == pytest.approx(0.1) and a(0.4) == pytest.approx(0.3)  # rises at 0.5 s/s
    assert a(0.8) == pytest.approx(0.1) and a.period == pytest.approx(0.8)
    assert TriangleDelay(0.3, 0.5, t_min=0.1, phase=0.4)(0.0) == pytest.approx(0.3)
    same = make_channel(
        {
            "forward": {"type": "triangle", "t_max": 0.3, "rate_max": 0.5},
            "backward": {"type": "triangle", "t_max": 0.3, "rate_max": 0.5},
        }
    )
    assert same.symmetric
    r = TriangleDelay(0.3, 0.5, random_phase=True)
    r.reset(np.random.default_rng(1))
    phase = r.phase
    r.reset(np.random.default_rng(2))
    assert 0 <= phase < r.period and r.phase != phase and r._identity() is None


@pytest.mark.parametrize(
    "spec, match",
    [
        ({"type": "triangle", "t_max": 0.3, "rate_max": 1.0}, "rate_max must be < 1"),
        ({"type": "triangle", "t_max": 0.3, "rate_max": 0.0}, r"rate_max .*must be in \(0, 1\)"),
        ({"type": "triangle", "t_max": 0.3, "rate_max": -0.1}, "rate_max must be >= 0"),
        ({"type": "triangle", "t_max": 0.3, "rate_max": 0.5, "t_min": 0.3}, "t_min must be <"),
        ({"type": "triangle", "t_max": -0.3, "rate_max": 0.5}, "t_max must be >= 0"),
        ({"type": "triangle", "t_max": 0.3, "rate_max": float("nan")}, "finite"),
        ({"type": "triangle", "t_max": 0.3, "rate_max": 0.5, "phase": "x"}, "phase"),
        ({"type": "triangle", "t_max": 0.3, "rate_max": 0.5, "random_phase": 1}, "random_phase"),
        ({"type": "triangle", "t_max": 0.3}, "rate_max"),
    ],
)
def test_invalid_triangle_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        make_profile(spec)
