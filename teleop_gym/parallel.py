# Independent tasks run one way (docs/design.md section 12): here, in a process pool, or on Ray.
"""Run independent tasks (benchmark runs, training trials) in parallel, failures kept apart.

:func:`run_tasks` is the one mechanism the benchmark stages use (``benchmarks._common.run_plays``,
``benchmarks.robustness``): it calls ``fn(*args)`` for every task and returns the results in
the order of the tasks, whatever order they finished in, so what is written from them does not
depend on where they ran. A task that raises does not stop the others: its slot holds a
:class:`TaskFailure` that names the task (its ``label``) and the error.

Where the tasks run:

* ``workers == 1`` and no ``ray``: in this process, one after the other;
* ``workers > 1`` and no ``ray``: a local process pool whose workers start from a clean
  interpreter (:func:`worker_context`);
* ``ray``: each task is a Ray task (the optional extra ``cluster``, ``pip install
  'teleop_gym[cluster]'``). ``ray="local"`` starts a Ray instance on this machine with
  ``workers`` CPUs; any other string is the address of a running cluster to join (``"auto"``
  for one started on this machine with ``ray start --head``, or ``"HOST:6379"``). Joining a
  cluster ships the repository's code to the workers (:func:`connect`).

Every Ray worker process runs :func:`worker_setup` first (Ray's ``worker_process_setup_hook``):
it imports :mod:`teleop_gym`, which registers the environments in that worker's Gymnasium
registry (Ray's workers do not see the driver's), and keeps numeric libraries to one thread per
task. Each task builds its own plant, so each worker owns its own physics clients.
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "RAY_MISSING",
    "TaskFailure",
    "connect",
    "failures",
    "ray_available",
    "run_tasks",
    "shipped_code",
    "worker_context",
    "worker_setup",
]

RAY_MISSING = "Ray is not installed: pip install 'teleop_gym[cluster]' (ray[tune])"
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
# what a cluster's workers get of the repository: its code, not its results, logs or history
_EXCLUDES = [".git", "**/__pycache__", "benchmarks/results", "baselines/logs", "*.egg-info",
             ".hypothesis", ".venv", "venv", ".pytest_cache", ".ruff_cache", "build",
             "dist"]  # fmt: skip
_REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised: ``label`` names it (a benchmark cell, a trial), ``error`` is
    ``"ExceptionType: message"`` and ``traceback`` the worker's traceback."""

    label: str
    error: str
    traceback: str = ""

    def __str__(self) -> str:
        return f"{self.label}: {self.error}"


def failures(done: list) -> list[TaskFailure]:
    """The :class:`TaskFailure` slots of a :func:`run_tasks` result, in task order."""
    return [d for d in done if isinstance(d, TaskFailure)]


def worker_context():
    """A start method whose workers begin from a clean interpreter: a worker forked from a
    parent that has started threads (torch, BLAS, cvxpy in a test session) can deadlock."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def ray_available() -> str | None:
    """None when Ray can be imported here, else the reason it cannot."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return RAY_MISSING
    return None


def worker_setup() -> None:
    """Run by every Ray worker process before its first task (``worker_process_setup_hook``):
    register the environments and keep numeric libraries to one thread."""
    for name in _THREAD_VARS:
        os.environ.setdefault(name, "1")
    import teleop_gym  # noqa: F401  (registers PredPDTeleop-v0 and friends in this worker)


def shipped_code() -> dict[str, Any]:
    """What joining a cluster sends to each worker: the repository folder less
    :data:`_EXCLUDES`; returns ``{"path", "excludes", "files", "bytes"}`` (measured here)."""
    files, size = 0, 0
    for path in _REPO.rglob("*"):
        rel = path.relative_to(_REPO)
        if not path.is_file() or _excluded(rel):
            continue
        files += 1
        size += path.stat().st_size
    return {"path": str(_REPO), "excludes": list(_EXCLUDES), "files": files, "bytes": size}


def _excluded(rel: Path) -> bool:
    parts = rel.parts
    for pattern in _EXCLUDES:
        bare = pattern.removeprefix("**/")
        if "/" in bare:
            if rel.as_posix().startswith(bare + "/") or rel.as_posix() == bare:
                return True
        elif bare.startswith("*"):
            if any(p.endswith(bare[1:]) for p in parts):
                return True
        elif bare in parts:
            return True
    return False


def connect(ray: str, workers: int | None = None) -> None:
    """Start (``ray="local"``) or join (an address) Ray, unless this process already has.

    A local instance gets ``workers`` CPUs (default: all of this machine's) and no dashboard.
    Joining a cluster ships this repository as the job's ``working_dir``
    (:func:`shipped_code`), so workers on other machines run the same code; they must have
    the package's dependencies installed (``pip install 'teleop_gym[cluster,...]'``).
    """
    try:
        import ray as ray_module
    except ImportError as err:
        raise ImportError(RAY_MISSING) from err
    if not isinstance(ray, str) or not ray:
        raise ValueError(f"ray must be 'local' or a cluster address, actual value: {ray!r}")
    if ray_module.is_initialized():
        return
    runtime_env: dict[str, Any] = {
        "worker_process_setup_hook": "teleop_gym.parallel.worker_setup",
        "env_vars": {name: "1" for name in _THREAD_VARS},
    }
    if ray == "local":
        cpus = workers or os.cpu_count() or 1
        ray_module.init(
            num_cpus=cpus,
            include_dashboard=False,
            log_to_driver=False,
            object_store_memory=min(2 * 2**30, max(256 * 2**20, cpus * 256 * 2**20)),
            runtime_env=runtime_env,
        )
    else:
        runtime_env["working_dir"] = str(_REPO)
        runtime_env["excludes"] = list(_EXCLUDES)
        ray_module.init(address=ray, log_to_driver=False, runtime_env=runtime_env)


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[tuple],
    labels: Sequence[str],
    workers: int = 1,
    ray: str | None = None,
    progress: Callable[[], None] | None = None,
) -> list[Any]:
    """``[fn(*args) for args in tasks]``, in parallel; a task that raised gives a
    :class:`TaskFailure` in its slot. ``labels[i]`` names task ``i`` in its failure;
    ``progress()`` is called once per finished task (e.g. a tqdm bar's ``update``)."""
    if len(labels) != len(tasks):
        raise ValueError(f"labels must have one entry per task ({len(tasks)}), got {len(labels)}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, actual value: {workers!r}")
    tick = progress or (lambda: None)
    out: list[Any] = [None] * len(tasks)
    if ray is not None:
        return _run_ray(fn, tasks, labels, workers, ray, tick)
    if workers == 1:
        for i, args in enumerate(tasks):
            out[i] = _call(fn, args, labels[i])
            tick()
        return out
    with ProcessPoolExecutor(max_workers=workers, mp_context=worker_context()) as pool:
        pending = {pool.submit(_call, fn, args, labels[i]): i for i, args in enumerate(tasks)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                i = pending.pop(future)
                try:
                    out[i] = future.result()
                except Exception as err:  # the worker itself died (its task could not report)
                    out[i] = TaskFailure(labels[i], _error(err), traceback.format_exc())
                tick()
    return out


def _call(fn, args, label):
    """``fn(*args)``, or the :class:`TaskFailure` of what it raised (in the worker)."""
    try:
        return fn(*args)
    except Exception as err:
        return TaskFailure(label, _error(err), traceback.format_exc())


def _error(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


def _run_ray(fn, tasks, labels, workers, address, tick) -> list[Any]:
    connect(address, workers)
    import ray as ray_module

    remote = ray_module.remote(num_cpus=1, max_retries=1)(_call)
    fn_ref = ray_module.put(fn)
    refs = [remote.remote(fn_ref, args, labels[i]) for i, args in enumerate(tasks)]
    index = {ref: i for i, ref in enumerate(refs)}
    out: list[Any] = [None] * len(tasks)
    pending = list(refs)
    while pending:
        done, pending = ray_module.wait(pending, num_returns=1)
        for ref in done:
            i = index[ref]
            try:
                out[i] = ray_module.get(ref)
            except Exception as err:  # a worker crash or a task Ray could not run
                out[i] = TaskFailure(labels[i], _error(err), traceback.format_exc())
            tick()
    return out
