# Env-ticks per second of the compiled plant kernel, batched over N envs, beside the per-env path.
"""Throughput of the analytic plant: ``python -m benchmarks.bench_batch_plant``.

The per-env path is :class:`teleop_gym.plants.analytic.AnalyticPlant` (the compiled kernel as a
batch of one, called from Python once per tick and env); the batched path is
:func:`teleop_gym.kernels.plant.step_batch` over ``N`` envs (``prange`` over the cores), both
measured in this run on the same free-motion torques (the slave clear of the wall, no joint
on a stop). Prints env-ticks per second against N, and the JIT's cold (empty cache) and warm
import times. Only the plant: the channel, controllers and operators are not in the kernel yet.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from teleop_gym.kernels.plant import step_batch
from teleop_gym.plants.analytic import AnalyticPlant


def per_env(ticks: int) -> float:
    """Env-ticks per second of one AnalyticPlant stepped from Python."""
    plant = AnalyticPlant()
    plant.reset([0.1, 1.2], [-0.3, 1.0])
    tau_m, tau_s = np.array([0.05, -0.02]), np.array([-0.05, 0.02])
    plant.step(tau_m, tau_s)
    start = time.perf_counter()
    for _ in range(ticks):
        plant.step(tau_m, tau_s)
    return ticks / (time.perf_counter() - start)


def batched(n: int, ticks: int) -> float:
    """Env-ticks per second of step_batch over ``n`` envs."""
    plant = AnalyticPlant()
    plant.reset([0.1, 1.2], [-0.3, 1.0])
    state = np.tile(plant._s, (n, 1))
    tau = np.tile([0.05, -0.02, -0.05, 0.02], (n, 1))
    args = (np.tile(plant.theta_m, (n, 1)), np.tile(plant.theta_s, (n, 1)), plant._limits,
            plant.dt, np.ones(n, dtype=bool), np.tile(plant._geometry, (n, 1)),
            np.tile(plant._contact, (n, 1)), np.zeros((n, 3)))  # fmt: skip
    step_batch(state, tau, *args)
    start = time.perf_counter()
    for _ in range(ticks):
        step_batch(state, tau, *args)
    return n * ticks / (time.perf_counter() - start)


PLANT_TICK = (
    "import time; t = time.perf_counter(); from teleop_gym.plants.analytic import "
    "AnalyticPlant; AnalyticPlant().step([0, 0], [0, 0]); print(time.perf_counter() - t)"
)


def import_seconds(cold: bool, code: str = PLANT_TICK) -> float:
    """Wall seconds of a fresh interpreter that runs ``code`` (which prints its own seconds:
    by default, import the plant and run one tick); ``cold`` with an empty numba cache
    (NUMBA_CACHE_DIR pointed at an empty folder)."""
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as empty:
        if cold:
            env["NUMBA_CACHE_DIR"] = empty
        done = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                              capture_output=True, text=True)  # fmt: skip
    return float(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000, help="ticks per measurement")
    args = parser.parse_args(argv)
    if args.ticks < 1:
        parser.error(f"--ticks must be >= 1, actual value: {args.ticks}")
    base = max(per_env(args.ticks * 5) for _ in range(3))
    print(f"per-env AnalyticPlant: {base / 1e3:8.1f} k env-ticks/s ({1e6 / base:.1f} us per tick)")
    out = {"per_env_ticks_per_s": base, "batched": {}}
    for n in (1, 16, 256, 1024, 4096):
        ticks = max(20, args.ticks * 16 // n)
        rate = max(batched(n, ticks) for _ in range(3))
        out["batched"][n] = rate
        print(f"step_batch N = {n:5d}: {rate / 1e6:8.2f} M env-ticks/s ({rate / base:6.1f}x)")
    out["jit_cold_s"], out["jit_warm_s"] = import_seconds(True), import_seconds(False)
    print(
        f"first tick in a fresh interpreter: {out['jit_cold_s']:.1f} s with an empty numba "
        f"cache (compiling), {out['jit_warm_s']:.1f} s with the cache"
    )
    return out


if __name__ == "__main__":
    main()
