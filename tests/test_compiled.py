"""The compiled tick of a per-env system equals its Python objects, tick by tick.

``config.build_system`` runs a built-in controller on :class:`teleop_gym.batch.CompiledTick`
(the kernel's halves, channel and operator, the plant stepping outside): on PyBullet, the
physics of record, and on the numpy plant. Its Python halves, links and operator are the
reference it is held to here, on both backends, for every built-in controller, every agent
role and the channel's features, in free motion and in contact.
"""

from __future__ import annotations

import functools
import warnings

import gymnasium as gym
import numpy as np
import pytest

import teleop_gym  # noqa: F401  (registers the envs)
from teleop_gym import env as env_module
from teleop_gym.arm import ArmParams, jacobian
from teleop_gym.batch import ENGINE_CONTROLLERS
from teleop_gym.config import TeleopConfig, build_system
from teleop_gym.operator import ImpedanceOperator
from teleop_gym.system import Role, Unstable

TOL = 1e-9  # the kernel sums in its own order (BLAS in the Python predictor)
FIELDS = ("q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env", "tau_m", "tau_s", "tau_m_ref",
          "tau_s_ref")  # fmt: skip


def _pair(config: TeleopConfig, seed: int):
    systems = []
    for compiled in (False, True):
        system = build_system(config, compiled=compiled)
        sc = config.scenario
        system.reset(np.random.default_rng(seed), sc.q0_master, sc.q0_slave)
        assert system.compiled is compiled
        systems.append(system)
    return systems


def _packet(packet):
    if packet is None:
        return None
    return packet.stamp, packet.time, np.asarray(packet.payload)


def _assert_ticks_equal(a, b) -> float:
    worst = 0.0
    assert (a.k, a.t) == (b.k, b.t)
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape == (2,), name
        worst = max(worst, float(np.max(np.abs(x - y))))
    for name in ("packet_m", "packet_s"):
        p, q = _packet(getattr(a, name)), _packet(getattr(b, name))
        assert (p is None) == (q is None), name
        if p is not None:
            assert p[:2] == q[:2], name
            assert p[2].shape == q[2].shape, name
            worst = max(worst, float(np.max(np.abs(p[2] - q[2]), initial=0.0)))
    for name in ("view_m", "view_s"):
        v, w = getattr(a, name), getattr(b, name)
        assert (v.tick, v.t) == (w.tick, w.t)
        for field in ("q", "dq", "tau_ext"):
            worst = max(worst, float(np.max(np.abs(getattr(v, field) - getattr(w, field)))))
    return worst


def _assert_objects_equal(py, ck) -> None:
    """After the ticks, what the compiled system hands out equals the Python objects."""
    for side in ("master", "slave"):
        h_py, h_ck = py.controller.half(side), ck.controller.half(side)
        np.testing.assert_allclose(h_ck.state(), h_py.state(), rtol=0, atol=TOL)
        info_py, info_ck = h_py.info(), h_ck.info()
        assert info_py.keys() == info_ck.keys()
        for key, value in info_py.items():
            np.testing.assert_allclose(info_ck[key], value, rtol=0, atol=TOL, err_msg=key)
    for name in ("forward", "backward"):
        a, b = getattr(py, name), getattr(ck, name)
        assert (a.n_sent, a.n_lost, a.buffer_len) == (b.n_sent, b.n_lost, b.buffer_len), name
    if py.operator is not None:
        assert py.operator.info() == ck.operator.info()
    (true_py, m_py), (true_ck, m_ck) = py.sense(), ck.sense()
    assert m_py is None and m_ck is None
    for x, y in zip(true_py, true_ck, strict=True):
        np.testing.assert_allclose(y, x, rtol=0, atol=TOL)


def _run(config: TeleopConfig, seed: int, ticks: int, torques=None, role=None) -> float:
    py, ck = _pair(config, seed)
    worst = 0.0
    try:
        for k in range(ticks):
            torque = None if torques is None else torques[k]
            worst = max(worst, _assert_ticks_equal(py.tick(torque, role), ck.tick(torque, role)))
        assert worst <= TOL, worst
        _assert_objects_equal(py, ck)
    finally:
        py.close()
        ck.close()
    return worst


@pytest.mark.parametrize("backend", ["numpy", "pybullet"])
@pytest.mark.parametrize("controller", ENGINE_CONTROLLERS)
def test_every_controller_in_free_motion_and_contact(controller, backend) -> None:
    """Case 1.1 (free) and case 1.2 (contact from 2 s on) with operator noise: every signal of
    every tick, the packets and views the halves saw, and afterwards the halves' state and
    counters, the links' counts and the operator's saturation report."""
    for case, ticks in (("case1.1", 1500), ("case1.2", 3500)):
        config = TeleopConfig.make(case, controller=controller, backend=backend,
                                   operator_noise=0.1)  # fmt: skip
        _run(config, 7, ticks)


CHANNELS = {
    "asymmetric_bursty_jitter": {"forward": "case1", "backward": 0.2, "jitter": 0.002,
                                 "loss": {"type": "gilbert_elliott", "rate": 0.05, "burst": 4}},
    "packet_rate_100hz": {"delay": 0.05, "loss": {"type": "packet_rate", "every": 10}},
    "bernoulli_loss_time_varying": {"delay": "case2", "loss": 0.3},
    "random_smooth": {"type": "random", "t_max": 0.6, "rate_max": 0.5, "t_min": 0.05},
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(CHANNELS))
def test_channel_features_on_pybullet(name) -> None:
    """Loss decisions and jitter come from the links' own streams on both paths, past the
    first refill of the kernel's variates (1024 ticks), with predictive PD in both modes."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "measured" forced on an asymmetric link
        for kw in ({"compensation": "max"}, {"compensation": "measured"},
                   {"controller": "tdpa"}):  # fmt: skip
            config = TeleopConfig.make("case1.2", backend="pybullet", delay=CHANNELS[name], **kw)
            _run(config, 3, 2600)


@pytest.mark.parametrize("kind,side,space", [("residual", "slave", "joint"),
                                             ("controller", "master", "joint"),
                                             ("operator", "master", "joint"),
                                             ("operator", "master", "task")])  # fmt: skip
def test_agent_roles(kind, side, space) -> None:
    """An agent's torque enters where its role says, on both paths; a task-space operator's
    tip force becomes J_m(q_m)^T F at every tick on both."""
    rng = np.random.default_rng(0)
    scale = {"joint": 2.0, "task": 4.0}[space] if kind == "operator" else 0.3  # N m or N
    torques = scale * rng.uniform(-1, 1, (1200, 2))
    if kind == "controller":
        torques += np.array([0.5, 0.1])
    if space == "task":  # a push towards the wall, so that the contact is exercised too
        torques += np.array([3.0, 0.0])
    config = TeleopConfig.make("case1.2", backend="pybullet")
    _run(config, 5, 1200, torques, Role(kind, side, space))


def test_a_task_space_operator_pushes_with_the_master_jacobian_transpose() -> None:
    """A tip force F becomes tau_op = J_m(q_m)^T F at the tick's q_m (arm.jacobian, with a
    master of other link lengths than the slave's), on both paths; the space is the operator's
    alone."""
    master = ArmParams(l1=0.35, l2=0.2)
    config = TeleopConfig.make("case1.2", backend="numpy", master_params=master)
    force = np.array([2.0, -1.0])
    role = Role("operator", "master", "task")
    for system in _pair(config, 0):
        first = system.tick(force, role)
        for _ in range(300):
            tick = system.tick(force, role)
            expected = jacobian(master, tick.q_m).T @ force
            np.testing.assert_allclose(tick.tau_op, expected, rtol=0, atol=1e-12)
        # the arm moved under the push, and the torque followed its Jacobian
        assert np.max(np.abs(tick.q_m - first.q_m)) > 0.01
        assert np.max(np.abs(tick.tau_op - first.tau_op)) > 1e-3
    for kind in ("residual", "controller"):
        with pytest.raises(ValueError, match="space 'task' is for the operator role"):
            Role(kind, "slave", "task")
    with pytest.raises(ValueError, match=r"space must be one of \['joint', 'task'\]"):
        Role("operator", "master", "cartesian")


def test_unstable_and_bad_input_as_on_the_python_path() -> None:
    """A non-finite agent torque ends the run with the same words; a torque of the wrong shape
    is refused by name, on both paths."""
    config = TeleopConfig.make("case1.1", backend="numpy")
    py, ck = _pair(config, 0)
    role = Role("residual", "slave")
    for _ in range(5):
        py.tick(np.zeros(2), role)
        ck.tick(np.zeros(2), role)
    messages = []
    for system in (py, ck):
        with pytest.raises(Unstable) as err:
            system.tick(np.array([np.nan, 0.0]), role)
        messages.append(str(err.value))
        with pytest.raises(ValueError, match="torque of the residual role"):
            system.tick(np.zeros(3), role)
    assert messages[0] == messages[1] == "unstable: non-finite torque at t = 0.005 s"


def test_what_the_kernel_cannot_run_ticks_on_the_python_objects() -> None:
    """Faults, a user's operator subclass and a plant without ``read_state`` run on the Python
    objects (``compiled`` is False), and a user's controller object as well."""
    faulty = TeleopConfig.make("case1.1", backend="numpy",
                               faults=[{"type": "delay_spike", "t_start": 1.0, "duration": 0.5,
                                        "extra_delay": 0.2}])  # fmt: skip
    system = build_system(faulty)
    sc = faulty.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    assert not system.compiled

    class Mine(ImpedanceOperator):
        pass

    config = TeleopConfig.make("case1.1", backend="numpy")
    system = build_system(config, operator=None)
    mine = config.make_operator()
    mine.__class__ = Mine  # the scenario's operator, as a user's subclass
    system.operator = mine
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    assert not system.compiled
    system.operator = config.make_operator()
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    assert system.compiled


def test_env_on_pybullet_equals_the_python_objects(monkeypatch) -> None:
    """``gym.make`` on PyBullet: observations, rewards, terminations and infos of the compiled
    env equal those of the env on the Python objects, for a residual and the reach operator."""
    for env_id, kw in (("PredPDTeleop-v0", {"scenario": "case1.2"}),
                       ("PredPDTeleopReach-v0", {})):  # fmt: skip
        runs = []
        for compiled in (False, True):
            monkeypatch.setattr(env_module, "build_system",
                                functools.partial(build_system, compiled=compiled))  # fmt: skip
            env = gym.make(env_id, backend="pybullet", **kw)
            obs, info = env.reset(seed=4)
            assert env.unwrapped.system.compiled is compiled
            rng = np.random.default_rng(1)
            steps = [(obs, 0.0, False, False, info)]
            for _ in range(150):
                steps.append(env.step(rng.uniform(-1, 1, 2).astype(np.float32)))
                if steps[-1][2] or steps[-1][3]:
                    break
            env.close()
            runs.append(steps)
        assert len(runs[0]) == len(runs[1])
        for a, b in zip(*runs, strict=True):
            np.testing.assert_allclose(b[0], a[0], rtol=0, atol=1e-6)  # float32 observations
            assert abs(a[1] - b[1]) <= TOL and a[2:4] == b[2:4]
            assert a[4].keys() == b[4].keys()
            for key in ("t", "delay_forward", "delay_backward", "rms_coordination_error"):
                assert abs(a[4][key] - b[4][key]) <= TOL, key
            for key in ("tau_op", "tau_env", "tau_m_ref", "tau_s_ref"):
                if key in a[4]:
                    np.testing.assert_allclose(b[4][key], a[4][key], rtol=0, atol=TOL)


def test_a_fallback_keeps_the_links_streams_and_the_operators_limits() -> None:
    """A system that cannot run compiled (here: a user's operator class, or more noise terms
    than its config's) ticks on its Python objects exactly as one built with
    ``compiled=False``: the kernel takes no loss variate before it refuses."""
    loss = {"type": "gilbert_elliott", "rate": 0.2, "burst": 4}
    config = TeleopConfig.make("case1.1", backend="numpy", delay={"delay": "case1", "loss": loss})

    class Mine(ImpedanceOperator):
        pass

    def operators():
        mine = config.make_operator()
        mine.__class__ = Mine  # the scenario's operator, as a user's subclass
        noisy = config.replace(operator_kwargs={"noise_std": 0.1, "n_noise": 64}).make_operator()
        return mine, noisy

    sc = config.scenario
    runs = []
    for compiled in (True, False):
        out = []
        for operator in operators():
            system = build_system(config, operator=operator, compiled=compiled)
            system.reset(np.random.default_rng(3), sc.q0_master, sc.q0_slave)
            assert not system.compiled
            out.append(np.array([system.tick().q_s for _ in range(1500)]))
            out.append((system.forward.n_lost, system.backward.n_lost))
        runs.append(out)
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_copies_of_a_compiled_system_and_of_its_ticks() -> None:
    """A deep copy taken mid-episode goes on as the original does; a tick copies and pickles
    as a plain Tick with the same fields."""
    import copy
    import pickle

    config = TeleopConfig.make("case1.2", backend="numpy", operator_noise=0.1)
    system = build_system(config)
    sc = config.scenario
    system.reset(np.random.default_rng(2), sc.q0_master, sc.q0_slave)
    for _ in range(700):
        tick = system.tick()
    twin = copy.deepcopy(system)
    assert twin.compiled
    for _ in range(1500):
        a, b = system.tick(), twin.tick()
        np.testing.assert_array_equal(a.q_s, b.q_s)
        np.testing.assert_array_equal(a.tau_m, b.tau_m)
    for clone in (copy.copy(tick), pickle.loads(pickle.dumps(tick))):
        assert type(clone).__name__ == "Tick"
        assert clone.k == tick.k and clone.packet_m.stamp == tick.packet_m.stamp
        np.testing.assert_array_equal(clone.q_m, tick.q_m)
        np.testing.assert_array_equal(clone.packet_m.payload, tick.packet_m.payload)


def test_a_compiled_systems_objects_read_its_row_live() -> None:
    """The links and the operator of a compiled episode are faces over the kernel's row: their
    counts move with each tick (no copy on demand), reading them changes nothing, and a deep
    copy's objects follow the copy's row; after the next reset they are their own again."""
    import copy

    config = TeleopConfig.make("case1.1", backend="numpy", delay={
        "forward": {"delay": 0.1, "loss": 0.05, "jitter": 0.002}, "backward": "case1"})  # fmt: skip
    system = build_system(config)
    sc = config.scenario
    system.reset(np.random.default_rng(4), sc.q0_master, sc.q0_slave)
    assert system.compiled
    fwd, op = system.forward, system.operator

    def counts(s):
        return (s.forward.n_sent, s.forward.n_lost, s.forward.buffer_len, s.backward.n_sent,
                s.operator.n_active)  # fmt: skip

    for k in range(1, 400):
        system.tick()
        assert fwd.n_sent == k and op.n_active == k
    assert counts(system) == counts(system)
    twin = copy.deepcopy(system)
    for _ in range(300):
        system.tick(), twin.tick()
    assert counts(twin) == counts(system) and system.forward.n_lost > 0
    assert twin.forward.n_sent == 699 and twin.forward is not fwd
    with pytest.raises(RuntimeError, match="compiled tick's row"):  # (it would step the row)
        fwd.receive(10_000)
    with pytest.raises(RuntimeError, match="compiled tick's row"):
        system.backward.send(10_000, np.zeros(6))
    with pytest.raises(RuntimeError, match="compiled tick's row"):
        op.torque(0.5, np.zeros(2), np.zeros(2))
    system.reset(np.random.default_rng(4), sc.q0_master, sc.q0_slave)
    assert counts(system) == (0, 0, 0, 0, 0) and counts(twin)[0] == 699
    assert counts(system) == counts(system)  # (bound to the new episode's row)
    fwd.reset(np.random.default_rng(0))  # an object's own reset takes its own rows back
    op.reset(np.random.default_rng(0))
    fwd.send(0, np.zeros(6))
    op.torque(0.0, np.zeros(2), np.zeros(2))
    assert fwd.n_sent == 1 and op.n_active == 1 and system.forward is fwd


@pytest.mark.parametrize("link", ["forward", "backward"])
def test_a_link_replaced_mid_episode_is_refused_then_applied(link: str) -> None:
    """A link swapped during a compiled episode is not silently ignored: the next tick is
    refused with a RuntimeError naming it; after the next reset the new link runs (here a
    link of 5 ticks instead of case 1.1's delay: the half's received stamp is 5 ticks old)."""
    from teleop_gym.channel import make_channel

    config = TeleopConfig.make("case1.1", backend="numpy")
    system = build_system(config)
    sc = config.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    assert system.compiled
    system.tick()
    fixed = getattr(make_channel(0.005, dt=config.dt), link)
    setattr(system, link, fixed)
    with pytest.raises(RuntimeError, match=f"system.{link} was replaced during a compiled"):
        system.tick()
    assert getattr(system, link) is fixed
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    assert system.compiled
    for _ in range(50):
        tick = system.tick()
    packet = tick.packet_s if link == "forward" else tick.packet_m
    assert tick.k == 49 and packet is not None and packet.stamp == 44


def test_an_operator_replaced_mid_episode_is_the_next_episodes() -> None:
    """The kernel runs what was packed at reset: a tick after the operator was replaced is
    refused with a RuntimeError that says so, until the next reset applies it; float32 agent
    torques run as float64 ones."""
    config = TeleopConfig.make("case1.1", backend="numpy")
    system = build_system(config)
    sc = config.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    system.tick()
    system.operator = config.make_operator()
    with pytest.raises(RuntimeError, match="operator was replaced during a compiled episode"):
        system.tick()
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    role = Role("residual", "slave")
    a = system.tick(np.array([0.1, -0.2], dtype=np.float32), role)
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    b = system.tick(np.array([0.1, -0.2], dtype=np.float32).astype(float), role)
    np.testing.assert_array_equal(a.tau_s, b.tau_s)
