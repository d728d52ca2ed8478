# Ahead-of-time warm-up: compile every numba kernel and solve the default certificates once.
"""``python -m teleop_gym.compile``: fill the caches a first run would otherwise fill.

A first episode pays two one-off costs that later processes load from disk: numba compiles
the kernels (:mod:`teleop_gym.kernels`, 60-120 s on 2 cores; ``cache=True`` keeps them
beside the sources, or in ``$NUMBA_CACHE_DIR``) and cvxpy solves the Lemma 2 certificate of
the env's declared delay bounds (:func:`teleop_gym.stability.certificate`, kept in
:func:`teleop_gym.stability.cache_dir`). This command pays both now, by playing the paths
that users take: the single env on PyBullet and on the numpy plant (the compiled per-env
tick), and ``gym.make_vec`` (the batched engine, ``prange``). The two parts compile in two
processes at once, one per core; a last pass in this process plays every part again, which
loads the kernels from the cache and compiles any overload that one process's index write lost
to the other's, so that after it a first episode compiles nothing. It prints how long that
pass took per part: a second or so where everything loaded.

The README's install commands run it. It prints each part's wall time and exits non-zero if
a part fails. ``--part single|vector|certificates`` runs one part in this process.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

PARTS = ("single", "vector", "certificates")


def _warm_single() -> None:
    """The per-env paths: ``gym.make`` on both plants, the compiled tick of the built-in
    controllers and the Python tick (a controller object) with its impedance, operator and
    link kernels."""
    import gymnasium as gym
    import numpy as np

    import teleop_gym  # noqa: F401  (registers the envs)
    from teleop_gym.control import make_controller
    from teleop_gym.operator import ImpedanceOperator, Sinusoid

    for backend in ("pybullet", "numpy"):
        for controller in ("predictive_pd", "wave", make_controller("pd")):
            env = gym.make("PredPDTeleop-v0", backend=backend, controller=controller)
            env.reset(seed=0)
            for _ in range(3):
                env.step(np.zeros(2, dtype=np.float32))
            env.close()
    # the scripted operator's own entry points: a reference's call, its torque and noise
    operator = ImpedanceOperator(Sinusoid([0.0, 0.0], 0.1, 1.0), noise_std=0.1)
    operator.reset(np.random.default_rng(0))
    operator.torque(0.0, np.zeros(2), np.zeros(2))
    operator.noise(0.0)
    operator.reference_fn(0.0)
    # the links' own entry points: a profile's T(t), a loss model's draw, send and receive
    from teleop_gym.channel import Link

    link = Link({"type": "triangle", "t_max": 0.1, "rate_max": 0.5}, loss=0.1, jitter=0.001)
    link.delay(0)
    for k in range(3):
        link.send(k, np.zeros(2))
        link.receive(k)


def _warm_vector() -> None:
    """The batched engine: ``gym.make_vec`` with the vector entry point."""
    import gymnasium as gym
    import numpy as np

    import teleop_gym  # noqa: F401

    envs = gym.make_vec("PredPDTeleop-v0", num_envs=2, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    for _ in range(3):
        envs.step(np.zeros((2, 2), dtype=np.float32))
    envs.close()


def _warm_certificates() -> None:
    """The Lemma 2 certificate of every registered env's declared delay bounds."""
    import gymnasium as gym

    import teleop_gym

    for env_id in teleop_gym.ENV_IDS:
        env = gym.make(env_id, backend="numpy")
        env.reset(seed=0)  # solves (or loads) its certificate
        env.close()


_RUN = {"single": _warm_single, "vector": _warm_vector, "certificates": _warm_certificates}


def _timed(part: str) -> float:
    start = time.perf_counter()
    _RUN[part]()
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m teleop_gym.compile",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--part", choices=PARTS, help="run one part in this process")
    parser.add_argument("--kernels-only", action="store_true",
                        help="leave the certificates out (the test suite: each worker has a "
                        "store of its own)")  # fmt: skip
    args = parser.parse_args(argv)
    if args.part:
        print(f"teleop_gym.compile: {args.part} {_timed(args.part):.1f} s", flush=True)
        return 0
    start = time.perf_counter()
    # single and vector compile at once (one core each); the certificates need the single
    # part's kernels and are cheap, so they run after it in the same process
    procs = {
        part: subprocess.Popen([sys.executable, "-m", "teleop_gym.compile", "--part", part])
        for part in ("single", "vector")
    }
    failed = [name for name, proc in procs.items() if proc.wait() != 0]
    if failed:
        print(f"teleop_gym.compile: part(s) {', '.join(failed)} failed", file=sys.stderr)
        return 1
    check = {
        part: _timed(part) for part in PARTS if part != "certificates" or not args.kernels_only
    }
    total = time.perf_counter() - start
    solved = "" if args.kernels_only else " and the default certificates solved"
    print(
        f"teleop_gym.compile: every kernel cached{solved} in "
        f"{total:.1f} s; reloading took "
        + ", ".join(f"{part} {seconds:.1f} s" for part, seconds in check.items()),
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
