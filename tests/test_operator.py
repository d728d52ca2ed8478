# Tests of the scripted operators (teleop_gym.operator) and the named scenarios.
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleop_gym.arm import ArmParams, forward_kinematics, jacobian
from teleop_gym.operator import (
    Hold,
    ImpedanceOperator,
    MinJerk,
    Phase,
    Piecewise,
    Sinusoid,
    SmoothRandom,
    inverse_kinematics,
    phase_at,
)
from teleop_gym.scenarios import (
    JOINT_LIMITS,
    SCENARIOS,
    TIP_RADIUS,
    Scenario,
    get_scenario,
    push_reference,
)

PARAMS = ArmParams()


def test_min_jerk_ends_at_rest_and_is_monotone():
    ref = MinJerk(start=[0.2], goal=[1.0], t0=1.0, duration=2.0)
    for t in (0.0, 1.0):
        value, rate = ref(t)
        assert value[0] == pytest.approx(0.2) and rate[0] == 0.0
    for t in (3.0, 10.0):
        value, rate = ref(t)
        assert value[0] == pytest.approx(1.0, abs=1e-15) and rate[0] == pytest.approx(0.0)
    times = np.linspace(0.0, 4.0, 401)
    values = np.array([ref(t)[0][0] for t in times])
    assert np.all(np.diff(values) >= 0.0)
    # midpoint and peak rate of the quintic: half way, 15/8 * distance / duration
    assert ref(2.0)[0][0] == pytest.approx(0.6)
    assert ref(2.0)[1][0] == pytest.approx(15.0 / 8.0 * 0.8 / 2.0)


def test_min_jerk_rate_is_the_derivative():
    ref = MinJerk([0.0, 1.0], [0.5, -1.0], t0=0.5, duration=1.5)
    h = 1e-6
    for t in (0.6, 1.0, 1.7):
        numeric = (ref(t + h)[0] - ref(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(ref(t)[1], numeric, atol=1e-7)


def test_sinusoid_values():
    ref = Sinusoid(center=[1.0, -0.5], amplitude=[0.2, 0.4], period=[4.0, 2.0], phase=[0.0, 0.5])
    value, rate = ref(1.0)
    np.testing.assert_allclose(value, [1.0 + 0.2, -0.5 + 0.4 * math.sin(math.pi + 0.5)])
    np.testing.assert_allclose(rate, [0.0, 0.4 * math.pi * math.cos(math.pi + 0.5)], atol=1e-15)
    with pytest.raises(ValueError, match="period"):
        Sinusoid(0.0, 1.0, 0.0)


@pytest.mark.parametrize("period", [3.0, [4.0, 2.0]])
def test_sinusoid_is_its_formula_for_any_number_of_components(period):
    """``center + amplitude sin(omega t + phase)`` and its rate ``amplitude omega cos(...)``,
    per component, at any time (float, numpy, float32; inf gives NaN): the kernel's
    ``component``, whose bits do not depend on how many components the reference has."""
    center, amplitude, phase = np.array([1.0, -0.5]), np.array([0.2, 0.4]), np.array([0.3, 0.5])
    ref = Sinusoid(center, amplitude, period, phase)
    period3 = np.append(np.broadcast_to(period, 2), 1.0)
    wide = Sinusoid([1.0, -0.5, 0.0], [0.2, 0.4, 0.1], period3, [0.3, 0.5, 0.0])
    omega = (2 * math.pi / np.broadcast_to(np.asarray(period, dtype=float), 2)).tolist()
    times = [*np.linspace(0.0, 50.0, 101).tolist(), 1234.5678, np.float64(3.25), np.float32(1000.3)]
    for t in times:
        angle = [w * float(t) + p for w, p in zip(omega, phase.tolist(), strict=True)]
        value = [c + a * math.sin(x) for c, a, x in zip(center, amplitude, angle, strict=True)]
        rate = [a * w * math.cos(x) for a, w, x in zip(amplitude, omega, angle, strict=True)]
        got, got_rate = ref(t)
        assert got.shape == got_rate.shape == (2,)
        np.testing.assert_allclose(got, value, rtol=1e-15, atol=1e-16)
        np.testing.assert_allclose(got_rate, rate, rtol=1e-15, atol=1e-16)
        assert wide(t)[0][:2].tobytes() == got.tobytes()
        assert wide(t)[1][:2].tobytes() == got_rate.tobytes()
    assert np.isnan(ref(math.inf)[0]).all() and np.isnan(ref(math.inf)[1]).all()


def test_joint_operator_broadcasts_scalar_measurements():
    """The float fast path only takes (2,) arrays; a scalar q_m broadcasts as numpy does."""
    op = ImpedanceOperator(Hold([0.3, -0.2]), stiffness=(10.0, 6.0), damping=(1.0, 1.0))
    np.testing.assert_allclose(op.torque(0.5, 0.1, 0.0), [10.0 * 0.2, 6.0 * -0.3])
    np.testing.assert_array_equal(op.torque(0.5, 0.1, 0.0), op.torque(0.5, [0.1, 0.1], [0, 0]))


def test_hold_and_piecewise_switch_by_time():
    ref = Piecewise([(0.0, Hold([1.0, 2.0])), (2.0, MinJerk([1.0, 2.0], [0.0, 0.0], 2.0, 1.0))])
    np.testing.assert_array_equal(ref(1.999)[0], [1.0, 2.0])
    np.testing.assert_array_equal(ref(1.999)[1], [0.0, 0.0])
    np.testing.assert_allclose(ref(3.5)[0], [0.0, 0.0], atol=1e-15)
    with pytest.raises(ValueError, match="increase"):
        Piecewise([(1.0, Hold(0.0)), (1.0, Hold(1.0))])


def test_smooth_random_is_bounded_and_seeded():
    a = SmoothRandom([0.0, 1.0], [0.3, 0.1], bandwidth=0.5, seed=3)
    b = SmoothRandom([0.0, 1.0], [0.3, 0.1], bandwidth=0.5, seed=3)
    times = np.linspace(0.0, 60.0, 2001)
    values = np.array([a(t)[0] for t in times])
    assert np.all(np.abs(values - [0.0, 1.0]) <= [0.3, 0.1])
    np.testing.assert_array_equal(values, [b(t)[0] for t in times])
    b.reset(np.random.default_rng(4))
    assert not np.array_equal(a(1.0)[0], b(1.0)[0])


def test_joint_impedance_torque_matches_hand_numbers():
    ref = Hold([0.5, 1.0])
    op = ImpedanceOperator(ref, "joint", stiffness=[10.0, 4.0], damping=[2.0, 1.0])
    op.reset(np.random.default_rng(0))
    # K (q_ref - q) + B (dq_ref - dq) = [10 * 0.3 + 2 * (-0.5), 4 * (-0.2) + 1 * 0.25]
    tau = op.torque(0.0, [0.2, 1.2], [0.5, -0.25])
    np.testing.assert_allclose(tau, [2.0, -0.55], rtol=0, atol=1e-15)


def test_task_impedance_torque_is_jacobian_transpose():
    q = np.array([0.0, math.pi / 2])
    # tip at (0.30, 0.25) m; J = [[-0.25, -0.25], [0.30, 0.0]] m/rad
    np.testing.assert_allclose(forward_kinematics(PARAMS, q), [0.30, 0.25], atol=1e-15)
    np.testing.assert_allclose(jacobian(PARAMS, q), [[-0.25, -0.25], [0.30, 0.0]], atol=1e-15)
    op = ImpedanceOperator(Hold([0.32, 0.25]), "task", stiffness=150.0, damping=20.0)
    op.reset(np.random.default_rng(0))
    dq = np.array([0.1, 0.0])  # tip velocity J dq = (-0.025, 0.03) m/s
    # F = 150 (0.02, 0) + 20 (0.025, -0.03) = (3.5, -0.6) N; J^T F = (-0.875 - 0.18, -0.875)
    tau = op.torque(0.0, q, dq)
    np.testing.assert_allclose(tau, [-1.055, -0.875], atol=1e-12)


def test_release_gives_exact_zero_and_no_noise():
    phases = [Phase("drive", 0.0, 1.0, "free"), Phase("let go", 1.0, 2.0, "release")]
    op = ImpedanceOperator(Hold([1.0, 1.0]), phases=phases, noise_std=0.5)
    op.reset(np.random.default_rng(1))
    assert np.any(op.torque(0.5, [0.0, 0.0], [0.0, 0.0]) != 0.0)
    for t in (1.0, 1.5, 5.0):
        tau = op.torque(t, [0.0, 0.0], [3.0, -3.0])
        assert np.array_equal(tau, np.zeros(2))
        assert op.phase(t) == "release"
    assert op.phase(0.2) == "free" and op.phase_at(0.2).name == "drive"


def _torques(seed: int, noise_std: float) -> np.ndarray:
    op = ImpedanceOperator(
        SmoothRandom([0.0, 1.0], 0.3, 0.5), noise_std=noise_std, noise_bandwidth=3.0
    )
    op.reset(np.random.default_rng(seed))
    rng = np.random.default_rng(99)
    out = []
    for k in range(200):
        q, dq = rng.normal(size=2), rng.normal(size=2)
        out.append(op.torque(0.01 * k, q, dq))
    return np.array(out)


def test_same_seed_identical_torques_different_seed_differs():
    np.testing.assert_array_equal(_torques(7, 0.2), _torques(7, 0.2))
    assert not np.array_equal(_torques(7, 0.2), _torques(8, 0.2))


def test_noise_std_and_time_function():
    op = ImpedanceOperator(Hold([0.0, 0.0]), noise_std=[0.3, 0.1], tau_max=math.inf)
    op.reset(np.random.default_rng(2))
    times = np.arange(0.0, 200.0, 0.02)
    noise = np.array([op.noise(t) for t in times])
    np.testing.assert_allclose(noise.std(axis=0), [0.3, 0.1], rtol=0.15)
    np.testing.assert_array_equal(op.noise(3.0), op.noise(3.0))


def test_noise_requires_reset():
    op = ImpedanceOperator(Hold([0.0, 0.0]), noise_std=0.1)
    with pytest.raises(RuntimeError, match="reset"):
        op.torque(0.0, [0.0, 0.0], [0.0, 0.0])


def test_saturation_is_bounded_and_counted():
    op = ImpedanceOperator(Hold([2.0, 2.0]), tau_max=[1.0, 0.5])
    op.reset(np.random.default_rng(0))
    tau = op.torque(0.0, [0.0, 0.0], [0.0, 0.0])
    np.testing.assert_array_equal(tau, [1.0, 0.5])
    op.torque(0.0, [2.0, 2.0], [0.0, 0.0])
    info = op.info()
    assert info["tau_op_saturation_count"] == 1 and info["tau_op_active_count"] == 2
    assert info["tau_op_saturation_fraction"] == 0.5 and info["tau_op_saturated"] is False


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-2.5, 2.5, allow_nan=False),
    st.floats(0.2, 2.5, allow_nan=False),
)
def test_inverse_kinematics_round_trip(q1, q2):
    q = np.array([q1, q2])
    np.testing.assert_allclose(
        inverse_kinematics(PARAMS, forward_kinematics(PARAMS, q)), q, atol=1e-9
    )


def test_reference_gives_both_spaces():
    op = ImpedanceOperator(MinJerk([0.35, 0.1], [0.4, 0.0], 0.0, 1.0), "task")
    point = op.reference(0.5)
    np.testing.assert_allclose(forward_kinematics(PARAMS, point.q), point.x, atol=1e-12)
    np.testing.assert_allclose(jacobian(PARAMS, point.q) @ point.dq, point.dx, atol=1e-12)
    assert np.all(np.isnan(ImpedanceOperator(Hold([1.0, 0.0]), "task").reference(0.0).q))


def test_push_reference_static_balance():
    """The hand spring at x_ref balances the coupling that presses the slave with 2 N."""
    x_ref = push_reference(2.0, 0.116, 0.45)
    x_s = np.array([0.45 - TIP_RADIUS + 2.0 / 5000.0, 0.116])
    q_s = inverse_kinematics(PARAMS, x_s)
    tau_env = jacobian(PARAMS, q_s).T @ [2.0, 0.0]
    q_m = q_s + tau_env / np.array([6.0, 2.0])
    tau_op = jacobian(PARAMS, q_m).T @ (150.0 * (x_ref - forward_kinematics(PARAMS, q_m)))
    np.testing.assert_allclose(tau_op, tau_env, atol=1e-12)
    assert x_ref[0] > 0.45


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_scenario_is_self_consistent(name):
    sc = SCENARIOS[name]
    assert sc.name == name
    phases = sc.phases
    assert phases[0].t_start == 0.0 and phases[-1].t_end >= sc.duration
    assert all(a.t_end == b.t_start for a, b in zip(phases, phases[1:], strict=False))
    assert 0.0 <= sc.driven_window[0] < sc.driven_window[1] <= sc.duration
    if sc.t_release is not None:
        assert sc.t_release <= sc.duration - 5.0
        assert sc.driven_window[1] <= sc.t_release
    if sc.contact_window is not None:
        assert sc.contact
        pushes = [p for p in phases if p.kind in ("push", "hold")]
        assert any(
            p.t_start <= sc.contact_window[0] < sc.contact_window[1] <= p.t_end for p in pushes
        )
    for q0 in (sc.q0_master, sc.q0_slave):
        assert np.all(np.abs(q0) < JOINT_LIMITS)
        assert forward_kinematics(PARAMS, np.array(q0))[0] < sc.wall_distance - TIP_RADIUS
    rng = np.random.default_rng(0)
    target = sc.sample_target(rng) if sc.target_sampler is not None else None
    op = sc.make_operator(target=target)
    op.reset(rng)
    # the reference starts at the master's start, at rest, so tau_op(0) = 0
    np.testing.assert_allclose(op.torque(0.0, sc.q0_master, [0.0, 0.0]), 0.0, atol=1e-12)
    times = np.arange(0.0, sc.duration, 0.05)
    refs = [op.reference(t) for t in times if op.phase(t) != "release"]
    q_refs = np.array([r.q for r in refs])
    assert np.all(np.isfinite(q_refs)) and np.all(np.abs(q_refs) < JOINT_LIMITS)
    tips = np.array([r.x for r in refs])
    if sc.contact:
        assert tips[:, 0].max() > sc.wall_distance  # the hand pushes past the wall face
    else:
        # free motion keeps well clear of the joint stops (the tip may pass the wall's x:
        # free-motion scenarios have no wall)
        margin = np.min(np.array(JOINT_LIMITS) - np.abs(q_refs), axis=0)
        assert np.all(margin > (0.99 if sc.name.startswith("case") else 0.0)), margin
    if sc.t_release is not None:
        assert op.phase(sc.t_release) == "release"
        assert np.array_equal(op.torque(sc.t_release + 1.0, [0.0, 0.0], [1.0, 1.0]), [0.0, 0.0])


def test_paper_cases_timing_and_delays():
    assert SCENARIOS["case1.1"].delay == "case1" and SCENARIOS["case2.2"].delay == "case2"
    for name in ("case1.2", "case2.2"):
        sc = SCENARIOS[name]
        assert sc.phase_span("push") == (5.0, 32.0) and sc.t_release == 34.0
    for name in ("case1.1", "case2.1"):
        assert SCENARIOS[name].duration - SCENARIOS[name].t_release >= 8.0


def test_task_targets_are_seeded_and_reachable():
    reach, press = SCENARIOS["reach"], SCENARIOS["press"]
    a = [reach.sample_target(np.random.default_rng(5)) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])
    rng = np.random.default_rng(6)
    for _ in range(50):
        x = reach.sample_target(rng)
        assert np.all(np.isfinite(inverse_kinematics(PARAMS, x)))
        assert x[0] <= 0.40
        assert 0.5 <= press.sample_target(rng) <= 3.5
    with pytest.raises(ValueError, match="target"):
        reach.make_operator()
    with pytest.raises(ValueError, match="no target"):
        SCENARIOS["case1.1"].sample_target(rng)


def test_get_scenario_unknown_name_lists_names():
    with pytest.raises(ValueError, match="case9") as err:
        get_scenario("case9")
    for name in SCENARIOS:
        assert name in str(err.value)


def test_get_scenario_overrides():
    sc = get_scenario("case1.2", delay=0.0, push_force=3.0)
    assert sc.delay == 0.0 and sc.push_force == 3.0 and SCENARIOS["case1.2"].delay == "case1"
    assert get_scenario(sc) is sc
    with pytest.raises(ValueError, match="bogus"):
        get_scenario("case1.1", bogus=1)
    with pytest.raises(ValueError, match="delay"):
        get_scenario("case1.1", delay=-0.1)
    with pytest.raises(ValueError, match="delay"):
        get_scenario("case1.1", delay="case3")
    with pytest.raises(ValueError, match="phases end"):
        get_scenario("case1.1", duration=50.0)
    with pytest.raises(ValueError, match="t_release"):
        get_scenario("case1.1", t_release=20.0)
    assert isinstance(get_scenario("case1.1", duration=10.0), Scenario)


def test_phase_validation():
    with pytest.raises(ValueError, match="kind"):
        Phase("x", 0.0, 1.0, "wander")
    with pytest.raises(ValueError, match="t_start < t_end"):
        Phase("x", 1.0, 1.0, "free")
    with pytest.raises(ValueError, match="contiguous"):
        get_scenario(
            "case1.1",
            phases=(Phase("a", 0.0, 10.0, "free"), Phase("b", 11.0, 40.0, "release")),
            t_release=11.0,
        )


@pytest.mark.parametrize(
    "starts", [(0.0, 2.0, 5.0), (1.0, 2.0, 5.0), (0.0, 5.0, 2.0), (3.0, 1.0, 1.0)]
)
def test_operator_phase_matches_phase_at_in_any_call_order(starts):
    """The operator keeps the interval where its last answer holds; it must agree with
    :func:`phase_at` for sorted, unsorted and repeated starts, forwards and backwards in t."""
    phases = [Phase(f"p{i}", t0, t0 + 1.0, "free") for i, t0 in enumerate(starts)]
    op = ImpedanceOperator(Hold([0.0, 0.0]), phases=phases)
    times = np.concatenate([np.linspace(-1, 7, 161), np.linspace(7, -1, 161)])
    rng = np.random.default_rng(0)
    for t in [*times, *rng.uniform(-1, 7, 200)]:
        assert op.phase_at(float(t)) is phase_at(phases, float(t))
    # new phases drop the cached interval: a release assigned later takes effect at once
    op.phases = [Phase("let go", -5.0, 50.0, "release")]
    assert op.phase(3.0) == "release"
    np.testing.assert_array_equal(op.torque(3.0, [1.0, 1.0], [0.0, 0.0]), [0.0, 0.0])
    with pytest.raises(ValueError, match="at least one"):
        op.phases = []


def _spring(K, B, e, de):
    return np.asarray(K) @ e + np.asarray(B) @ de


def test_joint_torque_is_the_spring_damper_plus_the_noise_at_chosen_states():
    """``K (q_ref - q) + B (dq_ref - dq) + noise(t)`` with full 2x2 gains, a sinusoid and the
    noise on (no bound), at random states and times: to 1e-12 N m (the kernel's sums)."""
    K = [[12.0, 2.0], [2.0, 5.0]]
    B = [[2.5, -0.4], [-0.4, 1.0]]
    ref = Sinusoid([0.2, 0.9], [0.3, 0.1], [5.0, 3.0], [0.1, 0.4])
    op = ImpedanceOperator(ref, stiffness=K, damping=B, tau_max=math.inf, noise_std=[0.4, 0.2])
    op.reset(np.random.default_rng(5))
    rng = np.random.default_rng(6)
    for t in rng.uniform(0.0, 30.0, 50):
        q, dq = rng.normal(size=2), rng.normal(size=2)
        value, rate = ref(t)
        want = _spring(K, B, value - q, rate - dq) + op.noise(t)
        got = op.torque(t, q, dq)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        assert np.all(np.abs(op.noise(t)) > 0)
    assert op.info()["tau_op_active_count"] == 50 and op.info()["tau_op_saturation_count"] == 0


def test_task_torque_is_the_jacobian_transpose_of_the_hand_force_at_chosen_states():
    """``J^T (K (x_ref - FK(q)) + B (dx_ref - J dq)) + noise(t)`` (arm.py's FK and Jacobian),
    for a min-jerk tip move in a Piecewise, to 1e-12 N m."""
    params = ArmParams(l1=0.35, l2=0.3)
    ref = Piecewise([(0.0, Hold([0.3, 0.25])), (1.0, MinJerk([0.3, 0.25], [0.4, 0.1], 1.0, 2.0))])
    op = ImpedanceOperator(ref, "task", stiffness=[[150.0, 10.0], [10.0, 120.0]], damping=20.0,
                           tau_max=math.inf, noise_std=0.1, params=params)  # fmt: skip
    op.reset(np.random.default_rng(1))
    rng = np.random.default_rng(2)
    for t in [0.0, 0.5, 1.0, 1.7, 2.9, 3.0, 8.0]:
        q, dq = rng.uniform(-1.0, 1.0, 2), rng.normal(size=2)
        value, rate = ref(t)
        J = jacobian(params, q)
        force = _spring(op.K, op.B, value - forward_kinematics(params, q), rate - J @ dq)
        np.testing.assert_allclose(op.torque(t, q, dq), J.T @ force + op.noise(t), atol=1e-12)


def test_phases_switch_at_their_start_times():
    """A release phase gives exactly zero from its start time on, and the spring is back at
    the next phase's start; only the calls outside a release are counted."""
    phases = [Phase("a", 0.0, 1.0, "free"), Phase("b", 1.0, 2.0, "release"),
              Phase("c", 2.0, 3.0, "hold")]  # fmt: skip
    op = ImpedanceOperator(Hold([1.0, -1.0]), stiffness=(10.0, 6.0), damping=0.0, phases=phases)
    op.reset(np.random.default_rng(0))
    q = [0.0, 0.0]
    spring = [10.0, -5.0]  # K (q_ref - q) = (10, -6), the second clipped to tau_max 5
    np.testing.assert_array_equal(op.torque(math.nextafter(1.0, 0.0), q, q), spring)
    np.testing.assert_array_equal(op.torque(1.0, q, q), [0.0, 0.0])
    np.testing.assert_array_equal(op.torque(math.nextafter(2.0, 0.0), q, q), [0.0, 0.0])
    assert op.info()["tau_op_saturated"] is False  # a release call clears the flag
    np.testing.assert_array_equal(op.torque(2.0, q, q), spring)
    info = op.info()
    assert info["tau_op_active_count"] == 2 and info["tau_op_saturation_count"] == 2
    assert info["tau_op_saturated"] is True and info["tau_op_saturation_fraction"] == 1.0


def test_a_python_reference_is_called_and_its_value_used():
    """A reference the kernel cannot run (a user's callable, SmoothRandom) is called in
    Python, its value and rate go through the same kernel: the bits of the kernel's Hold for
    the same numbers, and the spring-damper of SmoothRandom's value at each t; the engine
    says why it refuses such an operator, and a release never calls the reference."""
    calls = []

    def user(t):
        calls.append(t)
        return np.array([0.4, -0.3]), np.array([0.1, 0.2])

    phases = [Phase("a", 0.0, 1.0, "free"), Phase("b", 1.0, 2.0, "release")]
    mine = ImpedanceOperator(user, noise_std=0.3, phases=phases)
    built_in = ImpedanceOperator(Hold([0.4, -0.3]), noise_std=0.3, phases=phases)
    for op in (mine, built_in):
        op.reset(np.random.default_rng(3))
    assert mine._refused == "an operator reference function" and built_in._refused is None
    q, dq = np.array([0.1, 0.2]), np.array([-0.5, 0.3])
    got = mine.torque(0.5, q, dq)
    want = built_in.torque(0.5, q, dq) + mine.B @ np.array([0.1, 0.2])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(mine.torque(1.5, q, dq), [0.0, 0.0])
    assert calls == [0.5]
    smooth = SmoothRandom([0.0, 1.0], 0.3, 0.5)
    op = ImpedanceOperator(smooth, tau_max=math.inf)
    op.reset(np.random.default_rng(4))
    assert op._refused == "an operator reference SmoothRandom"
    for t in (0.0, 0.3, 7.0):
        value, rate = smooth(t)
        np.testing.assert_allclose(op.torque(t, q, dq), _spring(op.K, op.B, value - q, rate - dq),
                                   rtol=0, atol=1e-13)  # fmt: skip
