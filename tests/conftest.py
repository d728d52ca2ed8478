# Fixtures shared by several test modules, and the suite's set-up for running on every core.
"""Session set-up and fixtures.

* The suite runs on every core with pytest-xdist (the README's test command passes
  ``-n auto --dist loadgroup``). Before the workers start, the controlling process runs
  ``python -m teleop_gym.compile --kernels-only`` once, so the numba kernels compile once
  (two processes, one per core) and every worker loads them from the cache instead of
  compiling them again.
* Each process of the run keeps its Lemma 2 certificates in a store of its own in a temporary
  folder (``TELEOP_GYM_CACHE_DIR``), never in the user's cache: tests that clear the store or
  inject solver failures cannot see another worker's answers.
* Two groups: the README's test command runs the suite without the marker ``integration``
  (``-m "not integration"``); ``.ci/run`` runs the ``integration`` group after it, so CI runs
  every test. The group holds the end-to-end runs of the optional extras and of packaging
  (Ray, the documentation site in Chromium, the GUI session, training, video files, the wheel
  and sdist installs).
* ``quick_out``: one quick benchmark run (``python -m benchmarks.paper --quick --workers 2``)
  that the benchmark tests read and the Ray test compares against, made once per run: the
  first worker that needs it makes it under a file lock, the others read it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

os.environ["TELEOP_GYM_CACHE_DIR"] = tempfile.mkdtemp(prefix="teleop_gym_test_store_")
# MuJoCo picks its OpenGL platform when it is first imported, in whichever test imports it
# first (gymnasium's MuJoCo envs in tests/test_wrappers.py do): headless, that must be EGL, as
# teleop_gym.plants.mujoco sets it, or the render test finds no context and skips
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")


def pytest_configure(config: pytest.Config) -> None:
    """In the controlling process of an xdist run: compile the kernels once for all workers."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    command = [sys.executable, "-m", "teleop_gym.compile", "--kernels-only"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=900)
    if done.returncode != 0:
        raise pytest.UsageError(
            "python -m teleop_gym.compile failed before the tests started (exit "
            f"{done.returncode}):\n{done.stdout}\n{done.stderr}"
        )
    lines = [line for line in done.stdout.splitlines() if line.startswith("teleop_gym.compile")]
    config._teleop_gym_compile = lines[-1] if lines else ""  # reported in the header


# The fixtures whose tests are end-to-end runs of an optional extra (marker ``integration``,
# pyproject.toml): a local Ray instance, the built documentation site in Chromium, the GUI
# session on a virtual display. Further such tests carry the marker themselves (training,
# video files, the wheel and sdist installs).
INTEGRATION_FIXTURES = {"local_ray", "site", "served", "virtual_display"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The tests of ``quick_out`` and of the local Ray instance (``local_ray``) run on one
    worker (``--dist loadgroup``), one after the other: no second worker waits on the lock
    while the first makes ``quick_out``, and Ray starts once, not once per worker. The tests
    of :data:`INTEGRATION_FIXTURES` join the ``integration`` group."""
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        if {"quick_out", "local_ray"} & fixtures:
            item.add_marker(pytest.mark.xdist_group("quick_out_and_ray"))
        if INTEGRATION_FIXTURES & fixtures:
            item.add_marker(pytest.mark.integration)


def pytest_report_header(config: pytest.Config) -> str | None:
    return getattr(config, "_teleop_gym_compile", None)


QUICK_ARGS = ("--quick", "--workers", "2", "--no-progress")


@pytest.fixture(scope="session")
def quick_args() -> tuple[str, ...]:
    """The options of the ``quick_out`` run (without ``--out``)."""
    return QUICK_ARGS


@pytest.fixture(scope="session")
def quick_out(tmp_path_factory) -> Path:
    from filelock import FileLock

    from benchmarks import run

    # the folder all workers of this run share: under xdist each worker's basetemp is a child
    # of the run's own folder; without it the basetemp is the run's own folder (its parent is
    # shared by every run, whose bench_quick an older tree may have written)
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    out, done = shared / "bench_quick", shared / "bench_quick.done"
    with FileLock(str(shared / "bench_quick.lock")):
        if not done.is_file():
            out.mkdir(exist_ok=True)
            assert run.main([*QUICK_ARGS, "--out", str(out)]) == 0
            done.write_text("ok")
    return out
