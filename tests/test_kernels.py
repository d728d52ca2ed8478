# The compiled kernels: the batched plant equals the per-env plant, env by env, tick by tick.
"""teleop_gym.kernels.plant: one implementation of the analytic plant's tick, run per env by
AnalyticPlant and batched over environments by step_batch (each env its own parameters)."""

from __future__ import annotations

import numpy as np
import pytest

from teleop_gym.arm import ArmParams
from teleop_gym.kernels.plant import step_batch
from teleop_gym.plants.analytic import AnalyticPlant


def _plants(n: int, rng: np.random.Generator) -> list[AnalyticPlant]:
    plants = []
    for i in range(n):
        scale = rng.uniform(0.6, 1.6)
        plants.append(AnalyticPlant(
            master_params=ArmParams().scaled(rng.uniform(0.6, 1.6)),
            slave_params=ArmParams().scaled(scale),
            wall=bool(i % 4 != 3),
            wall_distance=rng.uniform(0.35, 0.5),
            wall_stiffness=rng.uniform(500.0, 20000.0),
            wall_damping=rng.uniform(5.0, 100.0),
            wall_friction=rng.uniform(0.0, 1.2),
        ))  # fmt: skip
    return plants


def _pack(plants: list[AnalyticPlant]):
    return (
        np.array([p._s for p in plants]),
        np.array([p.theta_m for p in plants]),
        np.array([p.theta_s for p in plants]),
        plants[0]._limits.copy(),
        np.array([p.wall_enabled for p in plants]),
        np.array([p._geometry for p in plants]),
        np.array([p._contact for p in plants]),
    )


def test_the_batch_equals_each_env_of_the_per_env_plant_bit_for_bit() -> None:
    """64 envs, each with its own masses, wall (or none), stiffness, damping and friction,
    driven by random torques that push slaves into the wall and arms onto their stops: the
    batched kernel gives the per-env plant's states, contact forces and moments exactly."""
    rng = np.random.default_rng(7)
    n, ticks = 64, 1500
    plants = _plants(n, rng)
    for p in plants:
        p.reset(rng.uniform(-0.5, 0.5, 2) + [0.0, 1.0], rng.uniform(-0.5, 0.5, 2) + [0.0, 0.8])
    state, theta_m, theta_s, limits, wall, geometry, contact = _pack(plants)
    force = np.zeros((n, 3))
    drive = rng.normal(0.0, 1.5, size=(n, 4))
    kinds = set()
    for k in range(ticks):
        tau = drive * np.sin(0.004 * k + np.arange(4))
        for e, p in enumerate(plants):
            p.step(tau[e, :2], tau[e, 2:])
        step_batch(state, tau, theta_m, theta_s, limits, 1e-3, wall, geometry, contact, force)
        np.testing.assert_array_equal(state, np.array([p._s for p in plants]))
        np.testing.assert_array_equal(force, np.array([p._wrench for p in plants]))
        kinds |= {"contact" for f in force if f[0] != 0.0}
        for s in state:
            if np.any(np.abs(s[[0, 1, 4, 5]]) >= [2.7, 2.6, 2.7, 2.6]):
                kinds.add("stop")
    assert kinds == {"contact", "stop"}  # both kinds of constraint rows were exercised


def test_the_impedance_kernel_is_eqs_6_to_13() -> None:
    """kernels.impedance.impedance_step against the equations in matrix form (arm.regressor):
    tau = -sign tau_ext + Y theta_hat - K r, theta_hat+ = theta_hat - dt Gam Y^T r,
    z_d+ = Phi z_d + Gam_u u, with u = tau_c + sign tau_ext."""
    from teleop_gym.arm import regressor
    from teleop_gym.control import Gains
    from teleop_gym.control.impedance import ImpedanceLayer

    rng = np.random.default_rng(11)
    gains = Gains()
    for side, sign, s in (("master", 1.0, "m"), ("slave", -1.0, "s")):
        layer = ImpedanceLayer(side, gains, ArmParams().theta * 0.8, 1e-3)
        layer.reset(rng.normal(size=2), rng.normal(size=2))
        for _ in range(200):
            q, dq, tau_ext, tau_c = (rng.normal(size=2) for _ in range(4))
            zd, th = layer.z_d, layer.theta_hat
            u = tau_c + sign * tau_ext
            Minv = np.linalg.inv(gains.Mbar(s))
            ddqd = Minv @ (u - gains.Bbar(s) @ zd[2:])
            lam = gains.Lam_m if s == "m" else gains.Lam_s
            e, de = q - zd[:2], dq - zd[2:]
            dqr, ddqr, r = zd[2:] - lam @ e, ddqd - lam @ de, de + lam @ e
            Y = regressor(q, dq, dqr, ddqr)
            K = gains.K_m if s == "m" else gains.K_s
            Gam = gains.Gam_m if s == "m" else gains.Gam_s
            expected = -sign * tau_ext + Y @ th - K @ r
            tau = layer.torque(q, dq, tau_ext, tuple(tau_c))
            np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(layer.theta_hat, th - 1e-3 * Gam @ Y.T @ r, rtol=1e-12,
                                       atol=1e-15)  # fmt: skip
            np.testing.assert_allclose(layer.z_d, layer.Phi @ zd + layer.Gam_u @ u, rtol=1e-12,
                                       atol=1e-15)  # fmt: skip


def _borrowed_names() -> list[tuple[str, str, bool]]:
    """Each ``_borrow(x)`` in the kernels: (function, what is borrowed, is it a parameter of
    the function or a row of one)."""
    import ast
    from pathlib import Path

    import teleop_gym.kernels as kernels

    found = []
    for path in sorted(Path(kernels.__file__).parent.glob("*.py")):
        for fn in ast.walk(ast.parse(path.read_text())):
            if not isinstance(fn, ast.FunctionDef):
                continue
            # a parameter bound again in the body is a local from there on
            assigned = set()
            for node in ast.walk(fn):
                if isinstance(node, ast.Assign):
                    targets = node.targets
                elif isinstance(node, (ast.AugAssign, ast.AnnAssign, ast.For)):
                    targets = [node.target]
                else:
                    continue
                for target in targets:
                    assigned |= {t.id for t in ast.walk(target) if isinstance(t, ast.Name)}
            params = {a.arg for a in fn.args.args} - assigned
            for call in ast.walk(fn):
                if not (isinstance(call, ast.Call) and getattr(call.func, "id", "") == "_borrow"):
                    continue
                (arg,) = call.args
                base = arg.value if isinstance(arg, ast.Subscript) else arg
                ok = isinstance(base, ast.Name) and base.id in params
                found.append((fn.name, ast.unparse(arg), ok))
    return found


def test_only_parameters_are_borrowed() -> None:
    """``_borrow`` drops the reference count, so what it borrows must outlive the borrowed
    copy: a parameter (the caller holds it over the call) or a row of one, never a local, which
    numba frees right after its last use by name (this once freed the tick's workspace
    before its first tick: ``_run_env``)."""
    found = _borrowed_names()
    assert len(found) >= 20  # the batched ticks and tick_external
    assert [(fn, what) for fn, what, ok in found if not ok] == []


def test_a_borrowed_local_is_freed_under_it() -> None:
    """The hazard that rule guards against is real: a local that is only borrowed is freed
    there, and the next allocation of its size gets the same memory. (In a subprocess, so
    that the allocator's state does not depend on what the test process ran before.)"""
    import subprocess
    import sys

    code = """
import numpy as np
import pytest
from numba import njit
from teleop_gym.kernels.loop import _borrow

@njit
def borrow_a_local():
    w = np.empty(1000)
    wb = _borrow(w)
    x = np.empty(1000)
    return wb.ctypes.data == x.ctypes.data

@njit
def borrow_a_parameter(w):
    wb = _borrow(w)
    x = np.empty(1000)
    return wb.ctypes.data == x.ctypes.data

print(borrow_a_local(), borrow_a_parameter(np.zeros(1000)))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    # glibc's allocator hands the freed block straight back; the parameter's is never freed
    assert done.stdout.split() == ["True", "False"], done.stdout


@pytest.mark.parametrize("mode", ["measured", "max"])
def test_a_predictive_half_is_eqs_16_to_23_tick_by_tick(mode) -> None:
    """PredictivePDHalf (kernels.loop's _emit and _act) against the predictors (22)/(23) and
    the coupling (16)/(17) written out by hand: each half of ``zhat`` held over the tick
    (zero-order hold of ``Mbar ddq + Bbar dq = u``) with the coupling torque of the predicted
    states and the delayed input of stamp ``j``, plus the correction ``dt E (zhat(j) - z(j))``;
    ``j`` the packet's stamp ("measured") or ``k - ceil(T*/dt)`` ("max", every arrival kept by
    stamp through ``deliver``); the torque the impedance layer's for ``tau_c = Kp (qhat_r -
    q_d) + Kd (dqhat_r - dq_d)``."""
    from teleop_gym.channel import Packet
    from teleop_gym.control import Gains, Handshake, PredictivePDHalf, SideView
    from teleop_gym.control.impedance import ImpedanceLayer, zoh

    rng = np.random.default_rng(5)
    gains, dt, theta, lag = Gains(), 1e-3, ArmParams().theta * 0.9, 3
    z0 = {"master": np.array([-0.4, 1.6, 0.1, -0.2]), "slave": np.array([-0.3, 1.5, 0.0, 0.2])}
    hs = Handshake(dt, 0.02, z0["master"][:2], z0["slave"][:2], z0["master"][2:],
                   z0["slave"][2:])  # fmt: skip
    phi_m, gam_m = zoh(gains.Mbar_m, gains.Bbar_m, dt)
    phi_s, gam_s = zoh(gains.Mbar_s, gains.Bbar_s, dt)
    kk = np.hstack([gains.Kp, gains.Kd])
    for side in ("master", "slave"):
        master = side == "master"
        remote_side = "slave" if master else "master"
        half = PredictivePDHalf(side, gains, theta, dt, compensation=mode)
        half.reset(hs)
        k_max = half.k_max if mode == "max" else None
        assert k_max in (None, 20)
        twin = ImpedanceLayer(side, gains, theta, dt)
        twin.reset(hs.q0(side), hs.dq0(side))
        sent, zhats, remote = {}, {}, {}
        initial = (np.concatenate([z0[side], [0.0, 0.0]]),
                   np.concatenate([z0[remote_side], [0.0, 0.0]]),
                   np.concatenate([z0["master"], z0["slave"]]))  # fmt: skip
        for k in range(80):
            q, dq, tau_ext = (0.3 * rng.normal(size=2) for _ in range(3))
            view = SideView(k, k * dt, q, dq, tau_ext)
            zhat = half.zhat
            zhats[k] = zhat
            sent[k] = half.emit(view)
            np.testing.assert_array_equal(sent[k], np.concatenate([twin.z_d, tau_ext]))
            remote[k] = 0.3 * rng.normal(size=6)  # what the other side sent at tick k
            packet = None
            if k >= lag:
                packet = Packet(k - lag, (k - lag) * dt, remote[k - lag])
                half.deliver([packet])
            j = (-1 if packet is None else packet.stamp) if mode == "measured" else k - k_max
            own_j, remote_j, zhat_j = (
                initial if j < 0 else (sent[j], remote[j], zhats[j])
            )  # fmt: skip
            (z_md, tau_op), (z_sd, tau_env) = (
                ((own_j[:4], own_j[4:]), (remote_j[:4], remote_j[4:])) if master
                else ((remote_j[:4], remote_j[4:]), (own_j[:4], own_j[4:]))
            )  # fmt: skip
            md, sd = zhat[:4], zhat[4:]
            e_m, e_s = dt * gains.E_m, dt * gains.E_s
            expected = np.concatenate([
                phi_m @ md + gam_m @ (kk @ (sd - md) + tau_op) + e_m @ (zhat_j[:4] - z_md),
                phi_s @ sd + gam_s @ (kk @ (md - sd) - tau_env) + e_s @ (zhat_j[4:] - z_sd),
            ])  # fmt: skip
            zr, zd = (sd if master else md), twin.z_d
            tau_c = gains.Kp @ (zr[:2] - zd[:2]) + gains.Kd @ (zr[2:] - zd[2:])
            tau = half.act(view, packet)
            np.testing.assert_allclose(half.zhat, expected, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(tau, twin.torque(q, dq, tau_ext, tuple(tau_c)),
                                       rtol=1e-11, atol=1e-13)  # fmt: skip
            assert half.last_age == pytest.approx((k - j) * dt)
        assert half.stale_packets == 0
