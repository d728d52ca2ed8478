"""The MuJoCo plant (``backend="mujoco"``): the same world as the numpy and PyBullet plants.

Held to the arm model (mass matrix), to the numpy plant (free motion, the stops' rows), to
physics (k x penetration, Coulomb's cone, J^T F) and to the plant contract; the paper's
contact cases run end to end. Every test but the refusal needs the ``mujoco`` extra and skips
without it.
"""

from __future__ import annotations

import math
import sys

import gymnasium as gym
import numpy as np
import pytest

from teleop_gym.arm import JOINT_LIMITS, ArmParams, forward_kinematics, jacobian, mass_matrix
from teleop_gym.operator import inverse_kinematics
from teleop_gym.plants import PLANT_KEYWORDS, Plant, make_plant
from teleop_gym.plants.analytic import AnalyticPlant
from teleop_gym.runner import run_scenario

PARAMS = ArmParams.from_urdf()
K, C, MU = 5000.0, 50.0, 0.8
SKIP = "mujoco is not installed (the 'mujoco' extra: pip install 'teleop_gym[mujoco]')"


@pytest.fixture
def MujocoPlant():  # noqa: N802 - the class
    pytest.importorskip("mujoco", reason=SKIP)
    from teleop_gym.plants.mujoco import MujocoPlant

    return MujocoPlant


def _at_wall(plant, y=0.12, gap=0.0):
    q = inverse_kinematics(PARAMS, np.array([plant.wall_distance - plant.tip_radius - gap, y]), 1.0)
    plant.reset(q, q)
    return q


# --- the refusal, without mujoco ---------------------------------------------------------


def test_refused_by_name_without_mujoco(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    monkeypatch.delitem(sys.modules, "teleop_gym.plants.mujoco", raising=False)
    with pytest.raises(ImportError, match=r"backend 'mujoco' needs the mujoco package.*"
                                          r"pip install 'teleop_gym\[mujoco\]'"):  # fmt: skip
        make_plant("mujoco")


# --- the model -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [PARAMS, ArmParams(l1=0.35, l2=0.2, m1=1.5, m2=1.1, lc1=0.2, lc2=0.09, I1=0.02, I2=0.004)],
)
def test_mass_matrix_is_the_arm_models(MujocoPlant, params):
    plant = MujocoPlant(master_params=params, slave_params=params.scaled(1.3))
    rng = np.random.default_rng(0)
    worst = 0.0
    for q in rng.uniform(-2.5, 2.5, size=(40, 2)):
        for side, p in (("master", params), ("slave", params.scaled(1.3))):
            worst = max(worst, np.abs(plant.mass_matrix(side, q) - mass_matrix(p.theta, q)).max())
    assert worst < 1e-9, worst
    plant.close()


def test_model_is_gravity_free_planar_semi_implicit_euler_with_the_stops(MujocoPlant):
    import mujoco

    plant = MujocoPlant(dt=2e-3)
    m = plant._model
    assert np.all(m.opt.gravity == 0.0)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert m.opt.timestep == 2e-3
    assert m.njnt == 4 and np.all(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    np.testing.assert_array_equal(m.jnt_axis, np.tile([0.0, 0.0, 1.0], (4, 1)))
    np.testing.assert_array_equal(m.jnt_range, [*JOINT_LIMITS, *JOINT_LIMITS])
    assert np.all(m.dof_damping == 0.0) and np.all(m.dof_armature == 0.0)
    assert m.npair == 1 and m.pair_friction[0][0] == pytest.approx(0.8)


def test_free_motion_is_the_numpy_plants_to_rounding(MujocoPlant):
    """Same integrator (semi-implicit Euler), no wall, off the stops: 1e-9 over 5 s."""
    a = AnalyticPlant(master_params=PARAMS, slave_params=PARAMS, wall=False)
    b = MujocoPlant(master_params=PARAMS, slave_params=PARAMS, wall=False)
    q0, dq0 = (0.2, 1.0), (0.5, -0.3)
    for p in (a, b):
        p.reset(q0, (0.1, 0.8), dq0, (-0.2, 0.4))
    worst, reach = 0.0, 0.0
    for k in range(5000):  # a PD pull towards a moving target keeps both arms off the stops
        ref = np.array([0.5 * math.sin(0.002 * k), 1.0 + 0.8 * math.cos(0.003 * k)])
        s = b.state()
        a.step(4.0 * (ref - s.q_m) - 0.3 * s.dq_m, 3.0 * (-ref - s.q_s) - 0.2 * s.dq_s)
        b.step(4.0 * (ref - s.q_m) - 0.3 * s.dq_m, 3.0 * (-ref - s.q_s) - 0.2 * s.dq_s)
        worst = max(worst, np.abs(np.concatenate(a.state()) - np.concatenate(b.state())).max())
        reach = max(reach, np.abs(np.concatenate((s.q_m, s.q_s))).max())
    assert worst < 1e-9, worst
    assert 1.0 < reach < 2.5  # it moved, and stayed off the stops


# --- joint stops ---------------------------------------------------------------------------


def test_stop_is_inelastic_with_bullets_error_reduction(MujocoPlant):
    from teleop_gym.plants.mujoco import STOP_ERP

    plant = MujocoPlant(wall=False)
    numpy_plant = AnalyticPlant(wall=False)
    hi = JOINT_LIMITS[1][1]
    for p in (plant, numpy_plant):
        p.reset((0.0, hi - 0.001), (0.0, 0.0), (0.0, 2.0), None)  # 2 mm/tick into the stop
        p.step((0.0, 0.0), (0.0, 0.0))
    depth = plant.state().q_m[1] - hi
    assert depth > 0  # the step that reaches the stop passes it (no lookahead)
    plant.step((0.0, 0.0), (0.0, 0.0))
    numpy_plant.step((0.0, 0.0), (0.0, 0.0))
    # the impact velocity is gone in one tick; the joint is asked back at erp * depth / dt, up
    # to MuJoCo's regularisation (1 - d of STOP_IMPEDANCE): 2.4e-3 of the rebound measured
    dq = plant.state().dq_m[1]
    assert dq == pytest.approx(-STOP_ERP * depth / plant.dt, rel=5e-3)
    assert dq == pytest.approx(numpy_plant.dq_m[1], rel=5e-3)
    plant.step((0.0, 0.0), (0.0, 0.0))
    assert plant.state().dq_m[1] < 0  # and it then moves off the stop, slowly


def test_pushed_into_a_stop_it_comes_to_rest_on_it(MujocoPlant):
    plant = MujocoPlant(wall=False)
    hi = JOINT_LIMITS[1][1]
    plant.reset((0.0, 2.4), (0.0, 2.4), (0.0, 0.5), (0.0, 0.5))
    for _ in range(1000):
        plant.step((0.0, 0.5), (0.0, 0.5))
    s = plant.state()
    assert abs(s.q_m[1] - hi) < 1e-3 and abs(s.dq_m[1]) < 1e-3


# --- the wall ------------------------------------------------------------------------------


@pytest.mark.parametrize("force, stiffness", [(2.0, K), (10.0, K), (5.0, 2000.0)])
def test_wall_k_times_penetration_at_rest(MujocoPlant, force, stiffness):
    plant = MujocoPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=0.0,
                        wall_stiffness=stiffness)  # fmt: skip
    q = _at_wall(plant)
    for _ in range(3000):
        s = plant.state()
        tau = jacobian(PARAMS, s.q_s).T @ np.array([force, 0.0]) - 2.0 * s.dq_s  # settle
        plant.step(np.zeros(2), tau)
    q_s = plant.state().q_s
    penetration = forward_kinematics(PARAMS, q_s)[0] + plant.tip_radius - plant.wall_distance
    f = plant.contact_force()
    assert f[0] == pytest.approx(-force, rel=1e-6)  # the wall pushes the tip back (-x)
    assert -f[0] == pytest.approx(stiffness * penetration, rel=0.01)  # the acceptance: 1 %
    assert -f[0] == pytest.approx(stiffness * penetration, rel=1e-6)  # measured: exact
    np.testing.assert_allclose(plant.tau_env(), jacobian(PARAMS, q_s).T @ [force, 0.0],
                               rtol=1e-6, atol=1e-9)  # fmt: skip
    assert np.all(np.abs(q_s - q) < 0.05)


def test_wall_friction_sticks_inside_the_cone_and_slips_outside(MujocoPlant):
    plant = MujocoPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=MU)
    normal = 2.0
    for lateral, sticks in ((0.5 * MU * normal, True), (1.5 * MU * normal, False)):
        _at_wall(plant)
        y0 = forward_kinematics(PARAMS, plant.state().q_s)[1]
        for _ in range(1000):
            tau = jacobian(PARAMS, plant.state().q_s).T @ np.array([normal, lateral])
            plant.step(np.zeros(2), tau)
        y = forward_kinematics(PARAMS, plant.state().q_s)[1]
        f = plant.contact_force()
        if sticks:
            # MuJoCo's friction is soft: it creeps at R_f dt F_t, about 1e-5 m/s per N
            assert abs(y - y0) < 1e-4
            np.testing.assert_allclose(plant.tau_env(), tau, rtol=1e-3)
            assert f[1] == pytest.approx(-lateral, rel=0.05)
        else:
            assert y - y0 > 0.01  # slides along the wall, in the pushed direction
            assert f[1] == pytest.approx(-MU * abs(f[0]), rel=1e-4)  # kinetic: on the cone
        assert abs(f[1]) <= MU * abs(f[0]) * (1 + 1e-6)


def test_wall_force_direction_and_moment(MujocoPlant):
    # a tip pushed in +x and +y, held by friction: the wall pushes it out (-x) and back (-y);
    # the friction acts on the tip's surface (MuJoCo's contact point, half the penetration
    # inside the sphere), so tau_env holds its moment about the tip centre on both joints
    plant = MujocoPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=MU)
    _at_wall(plant)
    for _ in range(300):
        tau = jacobian(PARAMS, plant.state().q_s).T @ np.array([3.0, 1.5])
        plant.step(np.zeros(2), tau)
    f = plant.contact_force()
    assert f[0] < 0 and f[1] < 0
    moment = plant._wrench[2]
    arm = plant.tip_radius - 0.5 * abs(f[0]) / K  # contact point: r - p / 2 from the centre
    assert moment == pytest.approx(arm * f[1], rel=1e-4)
    J = jacobian(PARAMS, plant.state().q_s)
    np.testing.assert_allclose(plant.tau_env(), J.T @ -f[:2] - moment, rtol=1e-12)


def test_a_slide_lifts_the_tip_off_the_wall(MujocoPlant):
    """MuJoCo's convex contact: a tip sliding along the wall (lateral push beyond the cone)
    gets a normal force well above k p + c dp/dt and leaves the wall, where the numpy plant
    (and PyBullet) keep it on with F_n = k p + c dp/dt (docs/mujoco.md)."""
    plant = MujocoPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=MU)
    _at_wall(plant)
    inflated, lost = 0.0, False
    for _ in range(300):
        s = plant.state()
        plant.step(np.zeros(2), jacobian(PARAMS, s.q_s).T @ np.array([3.0, 5.0]))
        x = forward_kinematics(PARAMS, s.q_s)[0] + plant.tip_radius - plant.wall_distance
        f = plant.contact_force()
        if f[0] < 0:
            inflated = max(inflated, -f[0] / max(K * x + C * (jacobian(PARAMS, s.q_s) @ s.dq_s)[0],
                                                 1e-9))  # fmt: skip
            assert abs(f[1]) <= MU * abs(f[0]) * (1 + 1e-6)
        elif inflated:
            lost = True
    assert inflated > 2.0 and lost, (inflated, lost)


def test_tau_env_is_mujocos_constraint_torque_at_the_steps_start(MujocoPlant):
    """J^T F plus the moment, at the configuration the force acted in, is MuJoCo's own
    joint-space constraint force on the slave (no stop active)."""
    plant = MujocoPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=MU)
    _at_wall(plant)
    for _ in range(200):
        q_before = plant.state().q_s
        tau = jacobian(PARAMS, q_before).T @ np.array([4.0, 2.0])
        plant.step(np.zeros(2), tau)
    constraint = plant._data.qfrc_constraint[2:4]
    np.testing.assert_allclose(-constraint, plant.tau_env(q_before), rtol=1e-9, atol=1e-12)


# --- the contract ------------------------------------------------------------------------


def test_the_plant_contract_with_every_keyword(MujocoPlant):
    kwargs = {"dt": 1e-3, "master_params": PARAMS, "slave_params": PARAMS,
              "master_base": (-1.0, 0.0, 0.1), "slave_base": (1.0, 0.0, 0.1), "wall": True,
              "wall_distance": 0.45, "wall_angle": 0.0, "wall_stiffness": K,
              "wall_damping": C, "wall_friction": 0.5, "gui": False}  # fmt: skip
    assert set(kwargs) == set(PLANT_KEYWORDS)
    plant = make_plant("mujoco", **kwargs)
    assert isinstance(plant, MujocoPlant) and isinstance(plant, Plant)
    plant.reset([0.1, 1.0], [0.1, 1.0])
    plant.step(np.zeros(2), np.zeros(2))
    state = plant.state()
    assert type(state).__name__ == "PlantState" and state.q_s.shape == (2,)
    assert plant.tau_env().shape == (2,) and plant.contact_force().shape == (3,)
    out = np.zeros(11)
    plant.read_state(out)
    np.testing.assert_array_equal(out[:8], np.concatenate(state))
    # a reset inside the wall: no contact force until the next step
    _at_wall(plant, gap=-0.003)
    assert not plant.contact_force().any() and not plant.tau_env().any()
    plant.step(np.zeros(2), np.zeros(2))
    assert plant.contact_force()[0] < 0
    plant.close()
    plant.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        plant.state()
    with pytest.raises(ValueError, match="gui must be False"):
        MujocoPlant(gui=True)
    with pytest.raises(ValueError, match="tau_slave"):
        MujocoPlant().step(np.zeros(2), [np.nan, 0.0])


def test_a_turned_wall_pushes_along_its_normal(MujocoPlant):
    angle = 0.3
    plant = MujocoPlant(master_params=PARAMS, slave_params=PARAMS, wall_angle=angle,
                        wall_friction=0.0)  # fmt: skip
    n = np.array([math.cos(angle), math.sin(angle)])
    target = (plant.wall_distance - plant.tip_radius) * n
    q = inverse_kinematics(PARAMS, target, 1.0)
    plant.reset(q, q)
    for _ in range(2000):
        s = plant.state()
        plant.step(np.zeros(2), jacobian(PARAMS, s.q_s).T @ (5.0 * n) - 2.0 * s.dq_s)
    f = plant.contact_force()[:2]
    np.testing.assert_allclose(f, -5.0 * n, rtol=1e-5, atol=1e-6)


def test_render_rgb_uses_the_shared_top_view(MujocoPlant):
    from teleop_gym.plants import top_view_extent

    plant = MujocoPlant()
    try:
        blank = plant.render_rgb(64, 36)
    except Exception as err:  # noqa: BLE001 - no OpenGL (EGL) context on this machine
        pytest.skip(f"MuJoCo cannot render here: {type(err).__name__}: {err}")
    assert blank.shape == (36, 64, 3) and blank.dtype == np.uint8
    # a target marker lands where the shared camera maps its world point
    width, height = 320, 180
    x0, x1, y0, y1 = top_view_extent(plant.master_base, plant.slave_base, width, height)
    point = (0.0, 0.5)  # between the arms, above them in the image
    img = plant.render_rgb(width, height, targets=[point])
    red = (img[:, :, 0] > 180) & (img[:, :, 1] < 80) & (img[:, :, 2] < 80)
    assert red.any()
    rows, cols = np.nonzero(red)
    # the marker sits at the arms' height (0.1 m), 2.9 m from the camera: scale by 3 / 2.9
    scale = 3.0 / 2.9
    u = (point[0] * scale - x0) / (x1 - x0) * width
    v = (y1 - point[1] * scale) / (y1 - y0) * height
    assert abs(cols.mean() - u) < 3 and abs(rows.mean() - v) < 3
    plant.close()


# --- end to end --------------------------------------------------------------------------


def test_env_and_runner_take_backend_mujoco(MujocoPlant):
    env = gym.make("PredPDTeleop-v0", backend="mujoco", duration=1.0)
    try:
        obs, _ = env.reset(seed=0)
        assert isinstance(env.unwrapped.system.plant, MujocoPlant)
        for _ in range(100):
            obs, *_ = env.step(np.zeros(2, dtype=np.float32))
        assert np.all(np.isfinite(obs))
    finally:
        env.close()
    # free motion off the stops: the numpy plant's numbers to rounding, end to end
    mj = run_scenario("case1.1", "pd", backend="mujoco", duration=3.0, delay_free_partner=False)
    ref = run_scenario("case1.1", "pd", backend="numpy", duration=3.0, delay_free_partner=False)
    for key in ("q_m", "q_s"):
        np.testing.assert_allclose(mj.series[key], ref.series[key], rtol=0, atol=1e-9)
    assert mj.metrics["rms_coordination_error"] == pytest.approx(
        ref.metrics["rms_coordination_error"], rel=1e-9
    )


def test_contact_case_end_to_end(MujocoPlant):
    """case1.2 (the paper's static contact) on MuJoCo: stable, coordinated, the force reflected,
    a ~2 N push on the wall (the bounds of tests/test_fidelity.py's contact cases)."""
    for controller, (final, force) in {"predictive_pd": (1e-4, 0.02), "pd": (1e-3, 0.01)}.items():
        res = run_scenario("case1.2", controller, 0, backend="mujoco", delay_free_partner=False)
        m = res.metrics
        assert m["stable"], (controller, m)
        assert m["final_coordination_error"] < final, (controller, m)
        assert m["static_force_reflection_error"] < force, (controller, m)
        window = (res.series["t"] >= 8.0) & (res.series["t"] <= 31.0)
        assert 0.1 < np.mean(np.abs(res.series["tau_env"][window, 1])) < 2.0, controller
