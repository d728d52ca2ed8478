"""Cost per 1 ms tick of both halves of each controller (emit + act, master and slave).

Each controller runs on synthetic signals: sinusoidal local states, packets delivered with a
constant 250-tick delay through a plain list, so only the controller itself is timed. The
reference beside it is a bare numpy 4x4 mat-vec measured in the same run.

    python -m benchmarks.bench_controllers [--ticks 20000] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from teleop_gym.channel import Packet
from teleop_gym.control import CONTROLLERS, Handshake, SideView, make_controller
from teleop_gym.defaults import DT

DELAY_TICKS = 250


def _signals(ticks: int):
    t = np.arange(ticks) * DT
    q = np.stack([0.3 * np.sin(t), 0.5 * np.sin(0.7 * t)], axis=1)
    dq = np.stack([0.3 * np.cos(t), 0.35 * np.cos(0.7 * t)], axis=1)
    tau = np.stack([0.4 * np.sin(1.3 * t), 0.1 * np.cos(t)], axis=1)
    return t, q, dq, tau


def measure_controller(name: str, ticks: int = 20000) -> float:
    """Seconds per tick for both halves of controller ``name`` (emit + act on each side)."""
    # the halves run without a TeleopSystem (no channel): say the channel is case 1's, symmetric,
    # so that predictive PD times its default mode there ("auto" -> "measured")
    ctrl = make_controller(name, rate_max=0.1, symmetric=True)
    z = np.zeros(2)
    q0 = np.array([-0.4, 1.6])
    ctrl.reset(Handshake(DT, 0.35, q0, q0, z, z))
    t, q, dq, tau = _signals(ticks)
    views = [SideView(k, t[k], q[k], dq[k], tau[k]) for k in range(ticks)]
    sent_m: list = []
    sent_s: list = []
    master, slave = ctrl.master, ctrl.slave
    start = time.perf_counter()
    for k in range(ticks):
        view = views[k]
        sent_m.append(master.emit(view))
        sent_s.append(slave.emit(view))
        j = k - DELAY_TICKS
        pm = Packet(j, j * DT, sent_s[j]) if j >= 0 else None
        ps = Packet(j, j * DT, sent_m[j]) if j >= 0 else None
        master.act(view, pm)
        slave.act(view, ps)
    elapsed = time.perf_counter() - start
    # the bookkeeping above (packet construction, list append) is part of what is timed
    return elapsed / ticks


def measure_matvec(ticks: int = 20000) -> float:
    """Seconds per bare numpy 4x4 mat-vec (the reference)."""
    a = np.random.default_rng(0).standard_normal((4, 4))
    x = np.ones(4)
    start = time.perf_counter()
    for _ in range(ticks):
        x = a @ x
        x /= 2.0
    return (time.perf_counter() - start) / ticks / 2  # two numpy calls per iteration


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.ticks < 300:
        parser.error(f"--ticks must be >= 300 (the delay is {DELAY_TICKS} ticks), got {args.ticks}")
    ref = measure_matvec(args.ticks)
    result = {"numpy_4x4_matvec_us": ref * 1e6}
    for name in CONTROLLERS:
        result[f"{name}_pair_us"] = measure_controller(name, args.ticks) * 1e6
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"bare numpy 4x4 mat-vec: {ref * 1e6:7.2f} us")
        for name in CONTROLLERS:
            us = result[f"{name}_pair_us"]
            print(f"{name:>14} pair: {us:7.2f} us/tick  ({us / (ref * 1e6):5.1f} mat-vecs)")
    return result


if __name__ == "__main__":
    main()
