"""Cost of one full closed-loop 1 ms tick (physics, both controller halves, channel, operator).

Printed beside the raw PyBullet plant tick of :mod:`.bench_plant` measured in the same run,
with the target's verdict (at most 50 us per tick, 20x real time), a breakdown of the tick
into its parts and, with ``--profile``, a cProfile of the loop.

    python -m benchmarks.bench_env [--ticks 20000] [--repeat 5] [--profile] [--json]

Each of the ``--repeat`` rounds measures every figure once; each figure is the best round.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import time

import numpy as np

from teleop_gym.config import TeleopConfig
from teleop_gym.config import build_system as teleop_system
from teleop_gym.defaults import DT
from teleop_gym.system import TeleopSystem

from .bench_plant import measure_plant_tick


def build_system(
    controller: str = "predictive_pd", backend: str = "pybullet", compiled: bool = True
) -> TeleopSystem:
    """case 1.1 with the paper's delay: what ``gym.make("PredPDTeleop-v0")`` runs each tick
    (``compiled``: on the compiled tick, as it does; False: on the Python halves, channel and
    operator, the path of a user's controller)."""
    config = TeleopConfig.make("case1.1", controller=controller, backend=backend)
    system = teleop_system(config, compiled=compiled)
    sc = config.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    return system


def measure_loop_tick(
    ticks: int, controller: str = "predictive_pd", backend="pybullet", compiled: bool = True
) -> float:
    """Seconds per closed-loop tick (after a 1000-tick warm-up)."""
    system = build_system(controller, backend, compiled)
    if system.compiled != compiled:
        raise RuntimeError(f"asked for compiled={compiled}, the system ran {system.compiled}")
    try:
        for _ in range(1000):
            system.tick()
        start = time.perf_counter()
        for _ in range(ticks):
            system.tick()
        return (time.perf_counter() - start) / ticks
    finally:
        system.close()


def measure_env_tick(ticks: int) -> float:
    """Seconds per control tick through ``gym.make`` (agent step 10 ms, zero residual)."""
    import gymnasium as gym

    import teleop_gym  # noqa: F401

    env = gym.make("PredPDTeleop-v0")
    env.reset(seed=0)
    zero = np.zeros(2, dtype=np.float32)
    steps = max(1, ticks // 10)
    start = time.perf_counter()
    for _ in range(steps):
        env.step(zero)
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed / (steps * 10)


TARGET_US = 50.0  # the env issue's target for one full closed-loop tick
TARGET_RATIO = 1.5  # the engine issue's: the compiled tick at most 1.5x the raw plant tick

STAGES = (
    ("sense (joint states, tau_env)", "plant", ("state", "tau_env")),
    ("operator", "operator", ("torque",)),
    ("master half (emit + act)", "master", ("emit", "act")),
    ("slave half (emit + act)", "slave", ("emit", "act")),
    ("channel (send + receive, both ways)", "links", ("send", "receive")),
    ("physics step (torques in, stepSimulation)", "plant", ("step",)),
)


def stage_breakdown(ticks: int) -> dict[str, float]:
    """Microseconds per tick in each part of the loop, timed by wrapping the parts' methods.

    The timers add about 0.1 us per wrapped call to the part they wrap; "tick loop" is the
    rest of ``TeleopSystem.tick`` (views, the tick record, torque sums).
    """
    system = build_system(compiled=False)
    owners = {
        "plant": [system.plant],
        "operator": [system.operator],
        "master": [system.controller.master],
        "slave": [system.controller.slave],
        "links": [system.forward, system.backward],
    }
    spent = dict.fromkeys([name for name, _, _ in STAGES], 0)
    clock = time.perf_counter_ns

    def timed(name, method):
        def wrapper(*args, **kwargs):
            start = clock()
            try:
                return method(*args, **kwargs)
            finally:
                spent[name] += clock() - start

        return wrapper

    for name, owner, methods in STAGES:
        for obj in owners[owner]:
            for method in methods:
                setattr(obj, method, timed(name, getattr(obj, method)))
    try:
        for _ in range(1000):
            system.tick()
        spent.update(dict.fromkeys(spent, 0))
        start = clock()
        for _ in range(ticks):
            system.tick()
        total = clock() - start
    finally:
        system.close()
    out = {name: ns / ticks / 1e3 for name, ns in spent.items()}
    out["tick loop (the rest)"] = total / ticks / 1e3 - sum(out.values())
    out["total (with timers)"] = total / ticks / 1e3
    return out


def profile_loop(ticks: int) -> str:
    system = build_system()  # the compiled tick
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(ticks):
        system.tick()
    profiler.disable()
    system.close()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(15)
    return out.getvalue()


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5, help="report the best of N rounds")
    parser.add_argument("--profile", action="store_true", help="print a cProfile of the loop")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.ticks < 100:
        parser.error(f"--ticks must be >= 100, got {args.ticks}")
    if args.repeat < 1:
        parser.error(f"--repeat must be >= 1, got {args.repeat}")
    # best of --repeat rounds, each round measuring everything once: a burst of load from a
    # neighbour on this shared machine spoils one round of every figure, not all of one
    rounds = []
    for _ in range(args.repeat):
        rounds.append(
            {
                "plant": measure_plant_tick(args.ticks),
                "loop": measure_loop_tick(args.ticks),
                "loop_python": measure_loop_tick(args.ticks, compiled=False),
                "loop_numpy": measure_loop_tick(args.ticks, backend="numpy"),
                "env": measure_env_tick(args.ticks),
                "stages": stage_breakdown(args.ticks),
            }
        )
    plant, loop, loop_python, loop_numpy, env = (
        min(r[key] for r in rounds) for key in ("plant", "loop", "loop_python", "loop_numpy", "env")
    )
    stages = min((r["stages"] for r in rounds), key=lambda r: r["total (with timers)"])
    result = {
        "plant_tick_us": plant * 1e6,
        "loop_tick_us": loop * 1e6,
        "loop_tick_python_objects_us": loop_python * 1e6,
        "loop_tick_numpy_backend_us": loop_numpy * 1e6,
        "env_tick_us": env * 1e6,
        "loop_over_plant": loop / plant,
        "loop_python_over_plant": loop_python / plant,
        "target_loop_over_plant": TARGET_RATIO,
        "target_ratio_met": loop / plant <= TARGET_RATIO,
        "env_real_time_factor": DT / env,
        "stages_us": stages,
        "target_loop_tick_us": TARGET_US,
        "target_met": loop * 1e6 <= TARGET_US,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"raw PyBullet plant tick:                    {plant * 1e6:7.1f} us")
        print(
            f"closed-loop tick (predictive PD, case 1):  {loop * 1e6:7.1f} us "
            f"({loop / plant:.1f}x the plant, {DT / loop:.0f}x real time)"
        )
        verdict = "met" if result["target_met"] else "NOT met"
        print(f"target: closed-loop tick <= {TARGET_US:.0f} us (20x real time): {verdict}")
        verdict = "met" if result["target_ratio_met"] else "NOT met"
        print(f"target: closed-loop tick <= {TARGET_RATIO}x the plant tick: {verdict}")
        print(
            f"closed-loop tick, Python objects:          {loop_python * 1e6:7.1f} us "
            f"({loop_python / plant:.1f}x the plant; a user's own controller runs so)"
        )
        print(f"closed-loop tick, numpy plant:             {loop_numpy * 1e6:7.1f} us")
        print(
            f"through gym.make (10 ticks per step):      {env * 1e6:7.1f} us/tick "
            f"({DT / env:.0f}x real time)"
        )
        print("where a Python-objects tick goes (us, best of --repeat, timers on each part):")
        for name, us in stages.items():
            print(f"  {name:43s} {us:6.1f}")
    if args.profile:
        print(profile_loop(min(args.ticks, 5000)))
    return result


if __name__ == "__main__":
    main()
