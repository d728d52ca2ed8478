# Cost of one physics tick of the two-arm world (the baseline every other benchmark sits on).
"""Time one 1 ms tick of :class:`teleop_gym.plants.bullet.TeleopSim`: torques in, step, states out,
contact force read; in free motion and with the slave tip pressed into the wall.

Usage: ``python -m benchmarks.bench_plant --ticks 20000``. Other benchmarks import
:func:`measure_plant_tick` to measure the same baseline on their machine.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from teleop_gym.arm import jacobian
from teleop_gym.plants.bullet import DEFAULT_DT, HOME_Q, TIP_RADIUS, TeleopSim

__all__ = ["main", "measure_plant_tick"]

_WARMUP_TICKS = 500
_PRESS_FORCE = 10.0  # N, normal tip force in the contact case (2 mm at 5000 N/m)


def _pressing_pose(sim: TeleopSim) -> np.ndarray:
    """Slave joint angles (rad) with the tip centre 1 mm short of the wall face."""
    p = sim.slave_params
    x, y = sim.wall_distance - TIP_RADIUS - 1e-3, 0.05
    c2 = (x * x + y * y - p.l1**2 - p.l2**2) / (2 * p.l1 * p.l2)
    q2 = math.acos(c2)
    q1 = math.atan2(y, x) - math.atan2(p.l2 * math.sin(q2), p.l1 + p.l2 * c2)
    return np.array([q1, q2])


def measure_plant_tick(ticks: int = 20000, contact: bool = False) -> float:
    """Seconds of wall-clock time per tick (torques in, step, both states out, contact force).

    ``contact=True`` holds the slave tip pressed into the wall with a constant joint torque
    ``J^T F``, F = 10 N along the wall normal; raises RuntimeError if contact is lost.
    """
    if not (isinstance(ticks, int) and ticks >= 1):
        raise ValueError(f"ticks must be an int >= 1, actual value: {ticks!r}")
    with TeleopSim() as sim:
        tau_m = np.array([0.05, -0.02])
        if contact:
            q_s = _pressing_pose(sim)
            sim.reset(HOME_Q, q_s)
            tau_s = jacobian(sim.slave_params, q_s).T @ np.array([_PRESS_FORCE, 0.0])
        else:
            tau_s = np.array([-0.05, 0.02])
        step, state, contact_force = sim.step, sim.state, sim.contact_force
        for _ in range(_WARMUP_TICKS):
            step(tau_m, tau_s)
        touching = 0
        start = time.perf_counter()
        for _ in range(ticks):
            step(tau_m, tau_s)
            state()
            touching += contact_force()[0] != 0.0
        elapsed = time.perf_counter() - start
    if contact and touching < ticks:
        raise RuntimeError(f"contact lost in {ticks - touching} of {ticks} ticks")
    return elapsed / ticks


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Print the tick cost in microseconds and as a real-time factor; return the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000, help="ticks per measurement")
    args = parser.parse_args(argv)
    if args.ticks < 1:
        parser.error(f"--ticks must be >= 1, actual value: {args.ticks}")
    dt = DEFAULT_DT
    results = {}
    for name, contact in (("free", False), ("contact", True)):
        seconds = measure_plant_tick(args.ticks, contact=contact)
        results[f"{name}_us_per_tick"] = seconds * 1e6
        results[f"{name}_real_time_factor"] = dt / seconds
        print(
            f"{name:8s} {seconds * 1e6:8.1f} us per {dt * 1e3:g} ms tick, "
            f"real-time factor {dt / seconds:6.1f} ({args.ticks} ticks)"
        )
    return results


if __name__ == "__main__":
    main()
