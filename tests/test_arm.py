# Tests of the analytic arm model (pure numpy): regressor, skew symmetry, Jacobian, URDF parameters.
import dataclasses
import math

import numpy as np
import pytest

from teleop_gym import arm
from teleop_gym.arm import ArmParams

RNG_SEED = 20240601
PERTURBED = ArmParams(l1=0.33, l2=0.27, m1=2.4, m2=0.95, lc1=0.17, lc2=0.15, I1=0.04, I2=0.011)


def random_points(n: int, seed: int = RNG_SEED) -> np.ndarray:
    """Rows (q, dq, dqr, ddqr), each of shape (2,), spanning the joint range and fast motion."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-3.0, 3.0, size=(n, 4, 2))


@pytest.mark.parametrize("params", [ArmParams(), PERTURBED], ids=["nominal", "perturbed"])
def test_regressor_times_theta_is_m_ddqr_plus_c_dqr(params):
    theta = params.theta
    for q, dq, dqr, ddqr in random_points(200):
        expected = arm.mass_matrix(theta, q) @ ddqr + arm.coriolis(theta, q, dq) @ dqr
        np.testing.assert_allclose(arm.regressor(q, dq, dqr, ddqr) @ theta, expected, atol=1e-13)


def test_theta_formula_of_design_section_2():
    p = PERTURBED
    th3 = p.m2 * p.lc2**2 + p.I2
    th1 = p.m1 * p.lc1**2 + p.m2 * (p.l1**2 + p.lc2**2) + p.I1 + p.I2
    np.testing.assert_allclose(p.theta, [th1, p.m2 * p.l1 * p.lc2, th3], rtol=1e-15)


def test_mass_matrix_is_symmetric_positive_definite():
    theta = PERTURBED.theta
    for q, *_ in random_points(100):
        m = arm.mass_matrix(theta, q)
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0


def test_mdot_minus_2c_is_skew_symmetric():
    theta = PERTURBED.theta
    h = 1e-6
    for q, dq, *_ in random_points(100):
        # dM/dt = dM/dq . dq, by central differences along dq.
        m_dot = (arm.mass_matrix(theta, q + h * dq) - arm.mass_matrix(theta, q - h * dq)) / (2 * h)
        n = m_dot - 2.0 * arm.coriolis(theta, q, dq)
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-8)
        # Not vacuous: C is not zero there.
        assert np.abs(arm.coriolis(theta, q, dq)).max() > 1e-4


def test_inverse_and_forward_dynamics_are_inverse():
    theta = ArmParams().theta
    for q, dq, ddq, _ in random_points(50):
        tau = arm.inverse_dynamics(theta, q, dq, ddq)
        np.testing.assert_allclose(arm.forward_dynamics(theta, q, dq, tau), ddq, atol=1e-11)


@pytest.mark.parametrize("params", [ArmParams(), PERTURBED], ids=["nominal", "perturbed"])
def test_jacobian_matches_finite_differences_of_forward_kinematics(params):
    h = 1e-6
    for q, *_ in random_points(100):
        numeric = np.column_stack(
            [
                (
                    arm.forward_kinematics(params, q + h * e)
                    - arm.forward_kinematics(params, q - h * e)
                )
                / (2 * h)
                for e in np.eye(2)
            ]
        )
        np.testing.assert_allclose(arm.jacobian(params, q), numeric, atol=1e-9)


def test_forward_kinematics_known_poses():
    p = ArmParams()
    np.testing.assert_allclose(arm.forward_kinematics(p, np.zeros(2)), [p.l1 + p.l2, 0.0])
    np.testing.assert_allclose(
        arm.forward_kinematics(p, np.array([math.pi / 2, -math.pi / 2])), [p.l2, p.l1], atol=1e-15
    )


def test_from_urdf_gives_hand_computed_theta():
    # link 2 (0.7 kg at 0.12 m, Izz 0.008) + tip (0.1 kg at 0.25 m, Izz 1.6e-5):
    # m2 = 0.8, lc2 = 0.109 / 0.8 = 0.13625, I2 = 0.00949475 about the joint-2 body's COM.
    params = ArmParams.from_urdf()
    np.testing.assert_allclose(params.theta, [0.176346, 0.0327, 0.024346], rtol=1e-12)
    assert params.l1 == pytest.approx(0.30)
    assert params.l2 == pytest.approx(0.25)
    assert params.m2 == pytest.approx(0.8)
    assert params.lc2 == pytest.approx(0.13625)
    np.testing.assert_allclose(params.theta, ArmParams().theta, rtol=1e-12)


def test_from_urdf_rejects_off_axis_centre_of_mass(tmp_path):
    text = arm.asset_path("planar_2link.urdf").read_text()
    broken = tmp_path / "off_axis.urdf"
    broken.write_text(text.replace('<origin xyz="0.12 0 0"/>', '<origin xyz="0.12 0.01 0"/>'))
    with pytest.raises(ValueError, match="off the link axis"):
        ArmParams.from_urdf(broken)


@pytest.mark.parametrize(
    ("field", "value"),
    [("m1", 0.0), ("m2", -1.0), ("l1", 0.0), ("I2", -0.01), ("lc1", -0.1), ("l2", math.nan)],
)
def test_params_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"ArmParams.{field}"):
        dataclasses.replace(ArmParams(), **{field: value})


def test_params_validation_rejects_non_numbers():
    with pytest.raises(ValueError, match="ArmParams.m1"):
        ArmParams(m1="2.0")


def test_zero_com_distance_is_allowed():
    assert ArmParams(lc1=0.0).theta[0] > 0


def test_scaled_scales_masses_and_inertias():
    p = ArmParams().scaled(1.2)
    assert p.m1 == pytest.approx(2.4)
    assert p.I2 == pytest.approx(0.00949475 * 1.2)
    np.testing.assert_allclose(p.theta, 1.2 * ArmParams().theta, rtol=1e-12)


@pytest.mark.parametrize("params", [ArmParams(), PERTURBED], ids=["nominal", "perturbed"])
def test_tip_force_inverts_the_jacobian_transpose_and_stays_bounded_when_straight(params):
    """``tip_force`` is the F with ``J^T F = tau`` away from the straight arm (to the damping's
    d^2 / s^2), row by row as for one point, and bounded by |tau| / (2 d) at q2 = 0."""
    rng = np.random.default_rng(RNG_SEED)
    q = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(0.6, 2.5, 50)])
    tau = rng.uniform(-2.0, 2.0, (50, 2))
    rows = arm.tip_force(params, q, tau)
    d = arm.TIP_FORCE_DAMPING
    for i in range(50):
        jac = arm.jacobian(params, q[i])
        exact = np.linalg.solve(jac.T, tau[i])
        s = np.linalg.svd(jac, compute_uv=False)[-1]
        assert s > 0.05  # these poses are far from singular
        bound = (d / s) ** 2 * np.linalg.norm(exact)  # the error along the small singular vector
        assert np.linalg.norm(rows[i] - exact) <= bound
        np.testing.assert_array_equal(arm.tip_force(params, q[i], tau[i]), rows[i])
        assert np.linalg.norm(jac.T @ rows[i] - tau[i]) <= 1e-2 * np.linalg.norm(tau[i])
    straight = arm.tip_force(params, np.array([0.4, 0.0]), np.array([0.0, 1.0]))
    assert np.all(np.isfinite(straight))
    assert np.linalg.norm(straight) <= 1.0 / (2 * d) + 1e-9
