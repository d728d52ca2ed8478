# Fixtures shared by several test modules.
"""Session fixtures: ``quick_out``, one quick benchmark run (``python -m benchmarks.paper
--quick --workers 2``) that the benchmark tests read and the Ray test compares against."""

from __future__ import annotations

from pathlib import Path

import pytest

QUICK_ARGS = ("--quick", "--workers", "2", "--no-progress")


@pytest.fixture(scope="session")
def quick_args() -> tuple[str, ...]:
    """The options of the ``quick_out`` run (without ``--out``)."""
    return QUICK_ARGS


@pytest.fixture(scope="session")
def quick_out(tmp_path_factory) -> Path:
    from benchmarks import paper

    out = tmp_path_factory.mktemp("bench_quick")
    assert paper.main([*QUICK_ARGS, "--out", str(out)]) == 0
    return out
