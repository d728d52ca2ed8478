# benchmarks/bench_startup.py's suite timing: what it runs is the README's test command.
"""``python -m benchmarks.bench_startup --suite`` times the pytest part of the README's test
command (read from the README, not typed again), then the ``integration`` group that command
leaves out and ``.ci/run`` runs after it; the line it writes names both."""

from __future__ import annotations

import sys

from benchmarks import bench_startup


def test_the_suite_timing_runs_the_readme_test_command() -> None:
    command = bench_startup.readme_test_command()
    assert command[0] == sys.executable and command[1:3] == ["-m", "pytest"]
    assert command[-2:] == ["-m", "not integration"]
    readme = bench_startup.README.read_text()
    assert " ".join(["python", *command[1:-1]]) + ' "not integration"' in readme


def test_the_warm_up_before_pytest_is_the_compile_command() -> None:
    steps = bench_startup.readme_test_steps()
    assert [s[1:3] for s in steps] == [["-m", "teleop_gym.compile"], ["-m", "pytest"]]
    assert steps[0][-1] == "--kernels-only"


def test_the_suite_line_names_both_groups() -> None:
    row = {"warm_up_s": 55.0, "suite_s": 240.0, "closing_line": "1060 passed in 230.00s",
           "integration_s": 150.0, "integration_closing_line": "25 passed in 140.00s"}  # fmt: skip
    text = bench_startup.suite_line(row, "2026-12-22", 2)
    assert "4.0 minutes" in text and "`1060 passed in 230.00s`" in text
    assert "compiled the kernels in 55 s" in text
    assert "`integration` group" in text and "2.5 minutes" in text and "25 passed" in text


def test_the_integration_group_runs_with_the_same_options() -> None:
    """(A filter that dropped every ``-m`` once ran ``python pytest ...``: no test at all.)"""
    core, rest = bench_startup.group_commands()
    assert rest[:3] == [sys.executable, "-m", "pytest"] and rest[-2:] == ["-m", "integration"]
    assert rest[:-1] == core[:-1]
    ci = (bench_startup.REPO / ".ci" / "run").read_text()
    assert " ".join(["python", *rest[1:]]) in ci
