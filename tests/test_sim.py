# Tests of the PyBullet plant against the analytic model: M, C, free motion, soft wall, lifecycle.
import gc
import importlib.util
import itertools
import math
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pybullet
import pytest
from scipy.integrate import solve_ivp

from teleop_gym import arm
from teleop_gym.arm import ArmParams
from teleop_gym.plants.bullet import HOME_Q, TIP_RADIUS, TeleopSim

REPO = Path(__file__).resolve().parent.parent
NOMINAL = ArmParams.from_urdf()
PERTURBED = ArmParams(l1=0.33, l2=0.27, m1=2.4, m2=0.95, lc1=0.17, lc2=0.15, I1=0.04, I2=0.011)
PLANTS = pytest.mark.parametrize("plant", [None, PERTURBED], ids=["urdf", "perturbed"])


@pytest.fixture
def sim():
    with TeleopSim() as world:
        yield world


def inverse_kinematics(params: ArmParams, tip: np.ndarray) -> np.ndarray:
    """Elbow-up joint angles (rad) that put the tip centre at ``tip`` (base frame, m)."""
    x, y = tip
    c2 = (x * x + y * y - params.l1**2 - params.l2**2) / (2 * params.l1 * params.l2)
    q2 = math.acos(c2)
    q1 = math.atan2(y, x) - math.atan2(params.l2 * math.sin(q2), params.l1 + params.l2 * c2)
    return np.array([q1, q2])


# ------------------------------------------------------------------------------ construction


def test_defaults_gravity_step_and_home_pose(sim):
    c = sim._client
    assert sim.dt == 1e-3
    assert c.getPhysicsEngineParameters()["fixedTimeStep"] == pytest.approx(1e-3)
    assert c.getPhysicsEngineParameters()["gravityAccelerationZ"] == pytest.approx(-9.81)
    state = sim.state()
    for q in (state.q_m, state.q_s):
        np.testing.assert_allclose(q, HOME_Q)
    np.testing.assert_array_equal(sim.contact_force(), 0.0)


@pytest.mark.parametrize("dt", [0.0, -1e-3, 0.02, math.inf, math.nan])
def test_dt_is_validated(dt):
    with pytest.raises(ValueError, match="dt"):
        TeleopSim(dt=dt)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"wall_stiffness": 0.0}, "wall_stiffness"),
        ({"wall_damping": -1.0}, "wall_damping"),
        ({"wall_friction": math.nan}, "wall_friction"),
        ({"wall_distance": math.inf}, "wall_distance"),
        ({"slave_base": (1.0, 0.0)}, "slave_base"),
    ],
)
def test_configuration_is_validated(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TeleopSim(**kwargs)


def test_params_must_be_arm_params():
    with pytest.raises(TypeError, match="slave_params"):
        TeleopSim(slave_params=(1, 2, 3))


@pytest.mark.parametrize("as_array", [False, True])  # arrays take the per-tick fast path
@pytest.mark.parametrize("bad", [[1.0], [1.0, 2.0, 3.0], [math.nan, 0.0], [0.0, math.inf]])
def test_step_rejects_bad_torques_naming_them(sim, bad, as_array):
    bad = np.array(bad) if as_array else bad
    with pytest.raises(ValueError, match="tau_slave"):
        sim.step([0.0, 0.0], bad)
    with pytest.raises(ValueError, match="tau_master"):
        sim.step(bad, [0.0, 0.0])


def test_reset_sets_positions_and_velocities(sim):
    sim.reset([0.1, 0.2], [0.3, 0.4], dq_master=[1.0, -1.0], dq_slave=[0.5, 0.25])
    state = sim.state()
    np.testing.assert_array_equal(state.q_m, [0.1, 0.2])
    np.testing.assert_array_equal(state.dq_m, [1.0, -1.0])
    np.testing.assert_array_equal(state.q_s, [0.3, 0.4])
    np.testing.assert_array_equal(state.dq_s, [0.5, 0.25])
    with pytest.raises(ValueError, match="dq_slave"):
        sim.reset([0.0, 0.0], [0.0, 0.0], dq_slave=[math.nan, 0.0])


# ------------------------------------------------------------------------------ dynamics


@PLANTS
def test_mass_matrix_equals_analytic(plant):
    params = NOMINAL if plant is None else plant
    rng = np.random.default_rng(1)
    with TeleopSim(master_params=plant, slave_params=plant) as world:
        for q in rng.uniform(-2.6, 2.6, size=(50, 2)):
            expected = arm.mass_matrix(params.theta, q)
            for side in ("master", "slave"):
                m = world.mass_matrix(side, q)
                np.testing.assert_allclose(m, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_sides_may_differ():
    with TeleopSim(slave_params=PERTURBED) as world:
        q = np.array([0.3, 0.7])
        np.testing.assert_allclose(
            world.mass_matrix("master", q), arm.mass_matrix(NOMINAL.theta, q)
        )
        np.testing.assert_allclose(
            world.mass_matrix("slave", q), arm.mass_matrix(PERTURBED.theta, q)
        )
        assert world.slave_params is PERTURBED
        with pytest.raises(ValueError, match="side"):
            world.mass_matrix("operator", q)


@PLANTS
def test_coriolis_and_inverse_dynamics_match_calculate_inverse_dynamics(plant):
    params = NOMINAL if plant is None else plant
    rng = np.random.default_rng(2)
    with TeleopSim(slave_params=plant) as world:
        for q, dq, ddq in rng.uniform(-2.5, 2.5, size=(50, 3, 2)):
            c_dq = arm.coriolis(params.theta, q, dq) @ dq
            got = world.inverse_dynamics("slave", q, dq, np.zeros(2))
            np.testing.assert_allclose(got, c_dq, rtol=0, atol=1e-9 * (1 + np.abs(c_dq).max()))
            tau = arm.inverse_dynamics(params.theta, q, dq, ddq)
            got = world.inverse_dynamics("slave", q, dq, ddq)
            np.testing.assert_allclose(got, tau, rtol=0, atol=1e-9 * (1 + np.abs(tau).max()))


def test_forward_kinematics_matches_tip_link(sim):
    for plant in (None, PERTURBED):
        with TeleopSim(slave_params=plant) as world:
            params = world.slave_params
            world.reset([0.0, 0.0], [0.4, -1.1])
            tip = world._client.getLinkState(world._slave, 2)[0]
            np.testing.assert_allclose(tip, world.slave_tip(), atol=1e-12)
            np.testing.assert_allclose(
                world.slave_tip()[:2] - world.slave_base[:2],
                arm.forward_kinematics(params, np.array([0.4, -1.1])),
            )


def _torque_profile(t: float) -> np.ndarray:
    return np.array(
        [0.25 * math.sin(2 * math.pi * 0.7 * t), 0.08 * math.cos(2 * math.pi * 1.1 * t)]
    )


@PLANTS
def test_free_motion_matches_analytic_model_to_first_order_in_dt(plant):
    """A 2 s trajectory under sinusoidal torques, PyBullet vs solve_ivp (rtol 1e-10).

    PyBullet integrates with semi-implicit Euler and holds the torque over each step, so its
    global error is O(dt). The test checks that: the error at 1 ms is small, it halves at
    0.5 ms (ratio 2 +/- 5 %), and the Richardson extrapolation 2 z(dt/2) - z(dt), which
    cancels the O(dt) term, matches the analytic solution 50 times better. A wrong
    parameter, a leftover damping or motor would leave an O(1) error that does not halve.
    """
    params = NOMINAL if plant is None else plant
    q0, dq0 = np.array([-0.4, 1.2]), np.array([0.5, -0.3])
    duration = 2.0

    def rhs(t, z):
        return np.concatenate(
            [z[2:], arm.forward_dynamics(params.theta, z[:2], z[2:], _torque_profile(t))]
        )

    exact = solve_ivp(
        rhs, (0.0, duration), np.concatenate([q0, dq0]), method="DOP853", rtol=1e-10, atol=1e-12
    ).y[:, -1]

    def simulate(dt: float) -> np.ndarray:
        with TeleopSim(dt=dt, wall=False, master_params=plant, slave_params=plant) as world:
            world.reset(q0, q0, dq0, dq0)
            for k in range(round(duration / dt)):
                tau = _torque_profile(k * dt)
                world.step(tau, tau)
                q_s = world.slave_state()[0]
                assert np.all(np.abs(q_s) < [2.5, 2.4]), "trajectory must stay off the joint stops"
            state = world.state()
        np.testing.assert_array_equal(state.q_m, state.q_s)  # same plant, same torques
        return np.concatenate([state.q_s, state.dq_s])

    coarse, fine = simulate(1e-3), simulate(5e-4)
    err_coarse = np.abs(coarse - exact).max()
    err_fine = np.abs(fine - exact).max()
    assert 1e-5 < err_coarse < 2e-2  # rad, rad/s over 2 s at 1 ms
    assert err_coarse / err_fine == pytest.approx(2.0, rel=0.05)
    assert np.abs(2 * fine - coarse - exact).max() < err_coarse / 50


def test_one_step_is_semi_implicit_euler_of_the_analytic_model(sim):
    """Exact to rounding, so no velocity motor, joint or link damping is left on."""
    theta = NOMINAL.theta
    q, dq, tau = np.array([0.3, 1.8]), np.array([1.5, -2.0]), np.array([0.7, -0.2])
    sim.reset(q, q, dq, dq)
    sim.step(tau, tau)
    q1, dq1 = sim.slave_state()
    dq_expected = dq + sim.dt * arm.forward_dynamics(theta, q, dq, tau)
    np.testing.assert_allclose(dq1, dq_expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(q1, q + sim.dt * dq_expected, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------ the wall


def _press(world: TeleopSim, force: float, tangential: float = 0.0, ticks: int = 1500):
    """Start the slave tip 1 mm off the wall and push with a constant tip force (N).

    ``tau_s = J^T (force n + tangential t) - D dq``; the joint damping D = 5 N m s/rad
    settles the motion and vanishes at rest.
    Returns the per-tick history of ``(q, dq, tau_s)`` before each step.
    """
    params = world.slave_params
    n = np.array([math.cos(world.wall_angle), math.sin(world.wall_angle)])
    t = np.array([-n[1], n[0]])
    start = (world.wall_distance - TIP_RADIUS - 1e-3) * n + 0.08 * t
    q0 = inverse_kinematics(params, start)
    world.reset(HOME_Q, q0)
    history = []
    for _ in range(ticks):
        q, dq = world.slave_state()
        tau = arm.jacobian(params, q).T @ (force * n + tangential * t) - 5.0 * dq
        history.append((q, dq, tau))
        world.step([0.0, 0.0], tau)
    return n, history


@pytest.mark.parametrize(
    ("stiffness", "angle"), [(5000.0, 0.0), (20000.0, 0.0), (5000.0, 0.6)], ids=str
)
def test_static_press_normal_force_is_stiffness_times_penetration(stiffness, angle):
    f = 10.0
    with TeleopSim(wall_stiffness=stiffness, wall_angle=angle, wall_friction=0.0) as world:
        n, history = _press(world, f)
        q, dq = world.slave_state()
        assert np.abs(dq).max() < 1e-6, "the tip must have settled"
        force = world.contact_force()
        # Statics: the wall balances the applied tip force exactly.
        np.testing.assert_allclose(force[:2], -f * n, rtol=0, atol=1e-6)
        assert abs(force[2]) < 1e-9
        # Penetration of the tip sphere into the face; the stiffness is the wall's alone
        # (in series with a second stiffness it would be halved and the depth doubled).
        depth = n @ (world.slave_tip()[:2] - world.slave_base[:2]) + TIP_RADIUS
        depth -= world.wall_distance
        assert f / stiffness * 0.98 < depth < f / stiffness * 1.02
        # tau_env = J^T F (frictionless contact, force through the tip centre), and at rest
        # it balances the slave torque (M ddq + C dq = tau_s - tau_env = 0).
        jac = arm.jacobian(world.slave_params, q)
        np.testing.assert_allclose(world.tau_env(), jac.T @ (f * n), rtol=1e-6)
        np.testing.assert_allclose(world.tau_env(), history[-1][2], atol=1e-6)


def test_contact_damping_opposes_approach_velocity():
    # Same penetration, approaching vs at rest: the damped force is larger while moving in.
    with TeleopSim(wall_friction=0.0, wall_damping=200.0) as world:
        n = np.array([1.0, 0.0])
        q0 = inverse_kinematics(world.slave_params, (world.wall_distance - TIP_RADIUS - 1e-3) * n)
        jac = arm.jacobian(world.slave_params, q0)
        world.reset(HOME_Q, q0, dq_slave=np.linalg.solve(jac, 0.2 * n))  # 0.2 m/s towards it
        first_force = None
        for _ in range(100):
            world.step([0.0, 0.0], [0.0, 0.0])
            force = world.contact_force()
            if first_force is None and np.any(force):
                first_force = force
                depth = n @ (world.slave_tip()[:2] - world.slave_base[:2]) + TIP_RADIUS
                depth -= world.wall_distance
        # Right at first touch the penetration is < 0.2 mm (spring < 1 N) but the damper
        # sees ~0.2 m/s: about 200 N s/m x 0.2 m/s = 40 N, pushing the tip back (-x).
        assert first_force is not None
        assert first_force[0] < -10.0
        assert depth < 2e-4


def test_tau_env_closes_the_slave_dynamics_while_sliding_with_friction():
    """M ddq + C dq = tau_s - tau_env tick by tick, with friction and sliding.

    Friction acts on the tip surface, one radius from the tip centre, so tau_env carries a
    moment term that J^T F alone misses (radius x friction force ~ 0.02 m x 4 N).
    """
    theta = NOMINAL.theta
    push = np.array([10.0, -6.0])  # N; sliding needs |tangential| > friction x normal
    with TeleopSim(wall_friction=0.4) as world:
        _press(world, push[0], tangential=push[1], ticks=100)
        errors, lagged_errors, misses = [], [], []
        for _ in range(200):
            q, dq = world.slave_state()
            tau = arm.jacobian(NOMINAL, q).T @ push - 0.5 * dq
            world.step([0.0, 0.0], tau)
            q1, dq1 = world.slave_state()
            implied = tau - arm.inverse_dynamics(theta, q, dq, (dq1 - dq) / world.dt)
            force = world.contact_force()[:2]
            tau_env = world.tau_env()
            # The physics applied the force over the step from q; tau_env() uses q1.
            moment_part = tau_env - arm.jacobian(NOMINAL, q1).T @ -force
            errors.append(np.abs(arm.jacobian(NOMINAL, q).T @ -force + moment_part - implied).max())
            lagged_errors.append(np.abs(tau_env - implied).max())
            misses.append(np.abs(arm.jacobian(NOMINAL, q).T @ -force - implied).max())
            np.testing.assert_allclose(moment_part, moment_part[0])  # a pure moment: [m, m]
        assert np.linalg.norm(force) > 5.0, "still in contact"
        assert abs(force[1] / force[0]) == pytest.approx(0.4, rel=1e-3), "sliding friction"
        assert abs(dq1).max() > 0.1, "still sliding"
        assert max(errors) < 1e-6
        assert max(lagged_errors) < 0.02  # O(dt |dq| |J'| |F|)
        assert min(misses) > 0.05


def test_no_wall_means_no_contact():
    with TeleopSim(wall=False) as world:
        q0 = inverse_kinematics(world.slave_params, np.array([0.5, 0.0]))
        world.reset(HOME_Q, q0)
        for _ in range(50):
            world.step([0.0, 0.0], [1.0, 0.0])
        np.testing.assert_array_equal(world.contact_force(), 0.0)
        np.testing.assert_array_equal(world.tau_env(), 0.0)


def test_master_never_touches_the_slave_or_the_wall():
    # Put both bases on top of each other and the master tip inside the wall: no contact.
    with TeleopSim(master_base=(1.0, 0.0, 0.1), wall_distance=0.54) as world:
        c = world._client
        world.reset([0.0, 0.0], [0.0, 0.0])
        world.step([0.0, 0.0], [0.0, 0.0])
        assert c.getContactPoints(world._master, world._slave) == ()
        assert c.getContactPoints(world._master, world._wall) == ()
        assert c.getContactPoints(world._slave, world._wall) != ()


# ------------------------------------------------------------------------------ rendering


def test_render_rgb_shape_and_target_marker(sim):
    sim.reset(HOME_Q, [0.2, 1.0])
    plain = sim.render_rgb(width=160, height=96)
    assert plain.shape == (96, 160, 3) and plain.dtype == np.uint8
    assert plain.std() > 5, "the arms and the wall must be visible"
    marked = sim.render_rgb(width=160, height=96, targets=[(1.3, -0.3)])
    red = (marked[:, :, 0] > 180) & (marked[:, :, 1] < 80) & (marked[:, :, 2] < 80)
    assert red.sum() >= 2
    again = sim.render_rgb(width=160, height=96)
    np.testing.assert_array_equal(again, plain)  # unused markers are parked out of view
    with pytest.raises(ValueError, match="width"):
        sim.render_rgb(width=0)


# ------------------------------------------------------------------------------ lifecycle


def test_close_twice_and_use_after_close():
    world = TeleopSim()
    world.close()
    world.close()
    assert world.closed
    with pytest.raises(RuntimeError, match="closed"):
        world.step([0.0, 0.0], [0.0, 0.0])
    with pytest.raises(RuntimeError, match="closed"):
        world.state()


def test_open_close_cycles_leave_no_client():
    # 200 cycles (1000 before: 8 s more of the suite's CPU for nothing more): a client that
    # close() left connected is a new id every cycle and stays connected, so both asserts
    # fail (checked by making close() a no-op)
    ids = set()
    for _ in range(200):
        world = TeleopSim()
        ids.add(world.client_id)
        world.close()
    for _ in range(20):  # dropped without close(): __del__ disconnects
        ids.add(TeleopSim().client_id)
    gc.collect()
    assert len(ids) <= 3, f"client ids are not reused: {sorted(ids)[:10]}..."
    assert not any(pybullet.isConnected(physicsClientId=i) for i in ids)


def test_two_worlds_are_independent():
    with TeleopSim() as a, TeleopSim() as b:
        assert a.client_id != b.client_id
        a.reset([0.0, 1.0], [0.0, 1.0])
        b.reset([0.0, 1.0], [0.0, 1.0])
        for _ in range(100):
            a.step([1.0, 0.0], [0.0, 0.0])
        np.testing.assert_array_equal(b.master_state()[0], [0.0, 1.0])
        assert a.master_state()[0][0] > 0.01


def test_assets_ship_in_the_wheel(tmp_path):
    """Non-editable install: the URDFs load from inside the install folder (runs in CI)."""
    source = tmp_path / "src"
    source.mkdir()
    shutil.copy(REPO / "pyproject.toml", source)
    shutil.copy(REPO / "LICENSE", source)  # pyproject's license-files
    readme = REPO / "README.md"
    (source / "README.md").write_text(readme.read_text() if readme.is_file() else "teleop_gym\n")
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(REPO / "teleop_gym", source / "teleop_gym", ignore=ignore)
    shutil.copytree(REPO / "assets", source / "assets", ignore=ignore)
    target = tmp_path / "target"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", str(source), "--no-deps", "--no-build-isolation",
         "--target", str(target), "--quiet", "--disable-pip-version-check"],
        check=True, capture_output=True, cwd=tmp_path,
    )  # fmt: skip
    script = textwrap.dedent(
        """
        import sys
        from pathlib import Path
        import teleop_gym
        from teleop_gym.arm import ArmParams, asset_path
        from teleop_gym.plants.bullet import TeleopSim
        target = Path(sys.argv[1]).resolve()
        paths = [asset_path(name) for name in ("planar_2link.urdf", "wall.urdf")]
        for path in [Path(teleop_gym.__file__), *paths]:
            assert target in path.resolve().parents, (path, target)
        assert abs(ArmParams.from_urdf().theta[0] - 0.176346) < 1e-9
        with TeleopSim() as world:
            world.step([0.0, 0.0], [0.0, 0.0])
        print("ok")
        """
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    result = subprocess.run(
        [sys.executable, "-c", script, str(target)],
        cwd=tmp_path, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("ok")


def test_bench_plant_smoke(capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("bench_plant", REPO / "benchmarks/bench_plant.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    results = bench.main(["--ticks", "50"])  # the contact case raises if contact is lost
    assert set(results) == {
        "free_us_per_tick",
        "free_real_time_factor",
        "contact_us_per_tick",
        "contact_real_time_factor",
    }
    assert "real-time factor" in capsys.readouterr().out
    # The figures, not the machine's speed: with a clock that advances 50 ms at every read,
    # a measurement (two reads) spans 50 ms, so 50 ticks cost 1 ms each, i.e. real time.
    reads = itertools.count()
    monkeypatch.setattr(bench.time, "perf_counter", lambda: next(reads) * 0.05)
    assert bench.measure_plant_tick(20) == pytest.approx(0.05 / 20, rel=1e-12)
    results = bench.main(["--ticks", "50"])
    for case in ("free", "contact"):
        assert results[f"{case}_us_per_tick"] == pytest.approx(1000.0, rel=1e-12)
        assert results[f"{case}_real_time_factor"] == pytest.approx(1.0, rel=1e-12)


def test_gui_without_a_display_is_refused_not_fatal(monkeypatch):
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("the DISPLAY check applies to Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match="needs a display"):
        TeleopSim(gui=True)
