"""One world on both backends: joint stops, the wall's contact model, and full contact runs.

The numpy plant (:mod:`teleop_gym.plants.analytic`) models PyBullet's joint stops and soft
contact with Coulomb friction; these tests hold it to PyBullet tick by tick and to physics
(k x penetration, Coulomb's cone, J^T F), and run the paper's contact cases end to end on both.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from teleop_gym.arm import JOINT_LIMITS, ArmParams, forward_kinematics, jacobian
from teleop_gym.metrics import stop_margin, time_on_stop
from teleop_gym.operator import inverse_kinematics
from teleop_gym.plants.analytic import STOP_ERP, AnalyticPlant
from teleop_gym.runner import run_scenario

PARAMS = ArmParams.from_urdf()
K, C, MU = 5000.0, 50.0, 0.8


def _pair(**kwargs):
    from teleop_gym.plants.bullet import TeleopSim

    sim = TeleopSim(**kwargs)
    plant = AnalyticPlant(master_params=PARAMS, slave_params=PARAMS, **kwargs)
    return sim, plant


def _drive(sim, plant, torque, n):
    worst = 0.0
    for k in range(n):
        tau = torque(k)
        sim.step(tau, tau)
        plant.step(tau, tau)
        a, b = np.concatenate(sim.state()), np.concatenate(plant.state())
        worst = max(worst, float(np.max(np.abs(a - b))))
    return worst


# --- joint stops ------------------------------------------------------------------------


def test_urdf_limits_are_the_models():
    import xml.etree.ElementTree as ET

    from teleop_gym.arm import asset_path

    root = ET.parse(asset_path("planar_2link.urdf")).getroot()
    limits = [
        (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
        for j in root.findall("joint")
        if j.get("type") == "revolute"
    ]
    assert tuple(limits) == JOINT_LIMITS


@pytest.mark.parametrize(
    "q0, dq0, tau",
    [
        ((0.0, 2.4), (0.0, 2.0), (0.0, 0.0)),  # hits the joint-2 stop and bounces off slowly
        ((0.0, 2.4), (0.0, 0.5), (0.0, 0.5)),  # pushed into the stop: comes to rest on it
        ((0.3, -2.4), (1.0, -5.0), (0.2, -0.3)),  # the lower stop, fast
        ((2.5, 0.5), (3.0, 0.0), (0.4, 0.0)),  # joint 1's stop
    ],
)
def test_numpy_stops_match_pybullet_tick_by_tick(q0, dq0, tau):
    sim, plant = _pair(wall=False)
    try:
        for p in (sim, plant):
            p.reset(q0, q0, dq0, dq0)

        def torque(k):
            return np.array(tau) + 0.3 * math.sin(0.01 * k) * np.array([1.0, -1.0])

        worst = _drive(sim, plant, torque, 800)
        q_m = sim.state().q_m
    finally:
        sim.close()
    assert worst < 1e-12, worst  # one stop at a time: the same rows, solved exactly by both
    assert stop_margin(np.array([q_m])) > -1e-3


def test_stop_is_inelastic_with_bullets_error_reduction():
    plant = AnalyticPlant(wall=False)
    hi = JOINT_LIMITS[1][1]
    plant.reset((0.0, hi - 0.001), (0.0, 0.0), (0.0, 2.0), None)  # 2 mm/tick into the stop
    plant.step((0.0, 0.0), (0.0, 0.0))
    depth = plant.q_m[1] - hi
    assert depth > 0  # the step that reaches the stop passes it (no lookahead)
    plant.step((0.0, 0.0), (0.0, 0.0))
    # the stop row asks for dq2 = -erp * depth / dt: the impact velocity is gone in one tick
    assert plant.dq_m[1] == pytest.approx(-STOP_ERP * depth / plant.dt, rel=1e-12)
    plant.step((0.0, 0.0), (0.0, 0.0))
    assert plant.dq_m[1] < 0  # and it then moves off the stop, slowly


def test_time_on_stop_counts_ticks_near_a_stop():
    t = np.arange(5) * 1e-3
    hi = JOINT_LIMITS[1][1]
    q = np.array([[0.0, 1.0], [0.0, hi - 2e-3], [0.0, hi - 5e-4], [0.0, hi + 1e-5], [0.0, 1.0]])
    assert time_on_stop(t, q) == pytest.approx(2e-3)
    assert stop_margin(q) == pytest.approx(-1e-5)


# --- the wall ------------------------------------------------------------------------------


def _at_wall(plant, y=0.12, gap=0.0):
    q = inverse_kinematics(PARAMS, np.array([plant.wall_distance - plant.tip_radius - gap, y]), 1.0)
    plant.reset(q, q)
    return q


@pytest.mark.parametrize("force", [2.0, 10.0])
def test_numpy_wall_k_times_penetration_at_rest(force):
    plant = AnalyticPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=0.0)
    q = _at_wall(plant)
    for _ in range(3000):
        tau = jacobian(PARAMS, plant.q_s).T @ np.array([force, 0.0])
        plant.step(np.zeros(2), tau)
    x = forward_kinematics(PARAMS, plant.q_s)
    penetration = x[0] + plant.tip_radius - plant.wall_distance
    f = plant.contact_force()
    assert f[0] == pytest.approx(-force, rel=1e-6)  # the wall pushes the tip back (-x)
    assert penetration == pytest.approx(force / K, rel=1e-6)
    # tau_env = J^T F_env with F_env = -contact force: it balances the applied torque
    np.testing.assert_allclose(plant.tau_env(), tau, rtol=1e-6, atol=1e-9)
    assert np.all(np.abs(plant.q_s - q) < 0.05)


def test_numpy_wall_friction_sticks_inside_the_cone_and_slips_outside():
    plant = AnalyticPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=MU)
    _at_wall(plant)
    normal = 2.0
    for lateral, sticks in ((0.5 * MU * normal, True), (1.5 * MU * normal, False)):
        _at_wall(plant)
        y0 = forward_kinematics(PARAMS, plant.q_s)[1]
        for _ in range(1000):
            tau = jacobian(PARAMS, plant.q_s).T @ np.array([normal, lateral])
            plant.step(np.zeros(2), tau)
        y = forward_kinematics(PARAMS, plant.q_s)[1]
        f = plant.contact_force()
        if sticks:
            assert abs(y - y0) < 1e-4  # held by friction
            # static friction balances the push: tau_env (with the friction's moment about
            # the tip centre) equals the applied torque
            np.testing.assert_allclose(plant.tau_env(), tau, rtol=1e-3)
            assert f[1] == pytest.approx(-lateral, rel=0.05)
        else:
            assert y - y0 > 0.01  # slides along the wall, in the pushed direction
            assert f[1] == pytest.approx(-MU * abs(f[0]), rel=1e-6)  # kinetic: on the cone
        assert abs(f[1]) <= MU * abs(f[0]) * (1 + 1e-9)


def test_numpy_wall_force_direction_and_moment():
    # a tip sliding in +y with friction: the wall pushes it out (-x) and back (-y); the
    # friction acts on the tip's surface, so tau_env holds its moment r * F_t on both joints
    plant = AnalyticPlant(master_params=PARAMS, slave_params=PARAMS, wall_friction=MU)
    q = _at_wall(plant)
    for _ in range(300):
        tau = jacobian(PARAMS, plant.q_s).T @ np.array([3.0, 5.0])
        plant.step(np.zeros(2), tau)
    f = plant.contact_force()
    assert f[0] < 0 and f[1] < 0
    J = jacobian(PARAMS, plant.q_s)
    expected = J.T @ -f[:2] - plant.tip_radius * f[1] * np.array([1.0, 1.0])
    np.testing.assert_allclose(plant.tau_env(), expected, rtol=1e-12)
    assert not np.allclose(plant.q_s, q)


@pytest.mark.parametrize("mu", [0.0, MU])
def test_numpy_wall_matches_pybullet_in_a_push(mu):
    sim, plant = _pair(wall_friction=mu)
    try:
        q0 = inverse_kinematics(PARAMS, np.array([0.425, 0.12]), 1.0)
        for p in (sim, plant):
            p.reset(q0, q0)
        J = jacobian(PARAMS, q0)

        def torque(k):
            return J.T @ np.array([2.0, 1.5 if mu else 0.0]) * min(1.0, k / 300)

        worst = _drive(sim, plant, torque, 1500)
        f_sim, f_np = sim.contact_force(), plant.contact_force()
        tau_sim, tau_np = sim.tau_env(), plant.tau_env()
    finally:
        sim.close()
    # the impact tick differs (PyBullet's speculative row applies a smaller impulse than the
    # numpy plant's), then both settle together
    assert worst < 1e-2, worst
    np.testing.assert_allclose(f_np, f_sim, atol=2e-3 * np.linalg.norm(f_sim))
    np.testing.assert_allclose(tau_np, tau_sim, atol=2e-3 * np.linalg.norm(tau_sim))
    assert np.linalg.norm(f_sim) > 1.0


# --- the paper's contact cases, end to end, on both backends ------------------------------

# Derived from the full runs of benchmarks/paper.py (seed 0) with a factor of margin; a sign
# error in tau_env in a predictor or an impedance layer, swapped links or a flipped wall
# force make these runs blow up or drift far outside them.
CONTACT_BOUNDS = {
    # case: controller: (final coordination error rad, static force reflection error)
    "case1.2": {"predictive_pd": (1e-4, 0.02), "pd": (1e-3, 0.01)},
    "case2.2": {"predictive_pd": (1e-3, None), "pd": (1e-3, 0.01)},
}


@pytest.mark.parametrize("backend", ["pybullet", "numpy"])
@pytest.mark.parametrize("case", sorted(CONTACT_BOUNDS))
def test_contact_case_end_to_end(case, backend):
    rows = {}
    for controller, (final, force) in CONTACT_BOUNDS[case].items():
        res = run_scenario(case, controller, 0, backend=backend, delay_free_partner=False)
        m = res.metrics
        rows[controller] = m
        assert m["stable"], (controller, m)
        assert m["final_coordination_error"] < final, (controller, m)
        if force is not None:
            assert m["static_force_reflection_error"] < force, (controller, m)
        # the slave really pushes the wall: tau_env is that of a ~2 N push on joint 2
        tau_env = res.series["tau_env"]
        window = (res.series["t"] >= 8.0) & (res.series["t"] <= 31.0)
        assert 0.1 < np.mean(np.abs(tau_env[window, 1])) < 2.0, controller
    if case == "case2.2":
        # the paper's point: prediction makes static force reflection inaccurate at the large
        # delay, where PD without prediction reflects it well
        pred = rows["predictive_pd"]["static_force_reflection_error"]
        assert math.isfinite(pred) and pred > 0.1, pred  # a static window, and a large error


def test_the_kernel_contact_solver_equals_the_enumeration_in_numpy():
    """The compiled LCP (kernels.plant._solve_general) against the plain numpy enumeration it
    replaced (_reference_solve below), on random stop, wall and mixed rows."""
    from teleop_gym.kernels.plant import _FRICTION, _NORMAL, _STOP, _solve_general

    codes = {"stop": _STOP, "normal": _NORMAL, "friction": _FRICTION}
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(2000):
        L = rng.normal(size=(2, 2))
        minv = L @ L.T + 0.1 * np.eye(2)
        v = rng.normal(size=2)
        kind = rng.integers(4)
        rows = []
        if kind in (0, 2, 3):
            rows.append((*rng.normal(size=2), rng.normal(), 0.0, "stop"))
        if kind == 3:
            rows.append((*rng.normal(size=2), rng.normal(), 0.0, "stop"))
        if kind in (1, 2, 3):
            rows.append((*rng.normal(size=2), rng.normal(), rng.uniform(0, 20), "normal"))
            rows.append((*rng.normal(size=2), 0.0, 0.0, "friction"))
        G = np.array([r[:2] for r in rows])
        expected = _reference_solve(
            G @ minv @ G.T,
            np.array([r[2] for r in rows]) - G @ v,
            np.array([r[3] for r in rows]),
            [r[4] for r in rows],
            MU,
        )
        m = len(rows)
        Gk, target, cfm = np.zeros((4, 2)), np.zeros(4), np.zeros(4)
        kinds = np.zeros(4, dtype=np.int64)
        for i, r in enumerate(rows):
            Gk[i], target[i], cfm[i], kinds[i] = r[:2], r[2], r[3], codes[r[4]]
        P = np.zeros(4)
        _solve_general(Gk, target, cfm, kinds, m, minv[0, 0], minv[0, 1], minv[1, 1], v[0],
                       v[1], MU, P)  # fmt: skip
        np.testing.assert_allclose(P[:m], expected, rtol=1e-9, atol=1e-12)
        if rows[-1][4] == "friction":
            pn, pt = P[m - 2], P[m - 1]
            seen.add("free" if pn == 0 else ("stick" if abs(pt) < MU * pn * 0.999 else "slip"))
    assert seen == {"free", "stick", "slip"}


_FREE, _STICK, _SLIP_POS, _SLIP_NEG = 0, 1, 2, 3


def _reference_solve(A, b, cfm, kinds, mu) -> np.ndarray:
    """Impulses ``P`` of the constraint rows: ``w = (A + diag(cfm)) P - b``.

    Stops and the normal are unilateral (``P >= 0``, ``w >= 0``, ``P w = 0``); friction
    (``kinds`` ``"friction"``, right after ``"normal"``) sticks (``w = 0``, ``|P| <= mu P_n``)
    or slips (``P = +-mu P_n``, ``w`` of the opposite sign). Every combination of active rows
    is tried, fewest first; the first consistent one is the solution (unique here: the
    matrix is positive definite and friction enters only through its cone).
    """
    m = len(kinds)
    K = A + np.diag(cfm)
    uni = [i for i, k in enumerate(kinds) if k != "friction"]
    fric = kinds.index("friction") if "friction" in kinds else None
    normal = kinds.index("normal") if "normal" in kinds else None
    tol = 1e-12 * (1.0 + float(np.max(np.abs(b))))
    best = None
    for n_active in range(len(uni), -1, -1):  # most rows active first: contact usually holds
        for active in itertools.combinations(uni, n_active):
            modes = [_FREE]
            if fric is not None and normal in active:
                modes = [_STICK, _SLIP_POS, _SLIP_NEG]
            for mode in modes:
                P = _try(K, b, active, fric, normal, mode, mu)
                if P is None:
                    continue
                w = K @ P - b
                ok = all(P[i] >= -tol for i in active) and all(
                    w[i] >= -tol for i in uni if i not in active
                )
                if mode == _STICK:
                    ok = ok and abs(P[fric]) <= mu * P[normal] + tol
                elif mode in (_SLIP_POS, _SLIP_NEG):
                    sigma = 1.0 if mode == _SLIP_POS else -1.0
                    ok = ok and sigma * w[fric] <= tol
                if ok:
                    return P
                best = P if best is None else best
    return np.zeros(m) if best is None else best  # not reached for a positive-definite K


def _try(K, b, active, fric, normal, mode, mu) -> np.ndarray | None:
    """Solve the rows ``active`` (plus friction by ``mode``) as equalities; others at 0."""
    m = K.shape[0]
    P = np.zeros(m)
    unknowns = list(active) + ([fric] if mode == _STICK else [])
    if not unknowns:
        return P
    cols = K[:, unknowns].copy()
    if mode in (_SLIP_POS, _SLIP_NEG):
        sigma = 1.0 if mode == _SLIP_POS else -1.0
        cols[:, unknowns.index(normal)] += sigma * mu * K[:, fric]
    try:
        x = np.linalg.solve(cols[unknowns], b[unknowns])
    except np.linalg.LinAlgError:
        return None
    P[unknowns] = x
    if mode in (_SLIP_POS, _SLIP_NEG):
        P[fric] = (1.0 if mode == _SLIP_POS else -1.0) * mu * P[normal]
    return P
