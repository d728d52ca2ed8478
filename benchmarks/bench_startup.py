# First contact: cold and warm start of the single env, the vector env and the first engine test.
"""Start-up times, this tree beside a previous release: ``python -m benchmarks.bench_startup``.

Each figure is the wall time of a fresh interpreter (``subprocess``), so imports, numba's
cache loading and the Lemma 2 certificate are all in it. Both trees run in the same session,
interleaved, each with its own empty caches (``NUMBA_CACHE_DIR``, ``TELEOP_GYM_CACHE_DIR`` in a
temporary folder); the previous release is ``git archive REF`` unpacked beside it and put first
on ``PYTHONPATH`` (``--baseline REF``, default :data:`PREVIOUS_RELEASE`).

* ``single``: the README's 30-second example, import to the last step of case 1.1
  (``gym.make("PredPDTeleop-v0")``, 3500 agent steps on PyBullet);
* ``vector``: ``gym.make_vec("PredPDTeleop-v0", num_envs=1024, vectorization_mode=
  "vector_entry_point")``, reset and 10 agent steps (0.1 s of simulated time per env: the
  start-up, not the throughput, which ``bench_vector`` measures);
* ``first engine test``: one test of ``tests/test_batch.py`` run by pytest the way each tree's
  README test command runs the suite (this tree: ``-n auto``, whose controller runs
  ``python -m teleop_gym.compile`` before the worker starts).

Rows: ``cold`` (empty caches: what a first run pays when nothing was warmed), ``after install``
(this tree only: the first run after the README's install line, which runs
``python -m teleop_gym.compile``, once per benchmark, each probe starting from a copy of the
caches it filled; its own time is the ``warm-up`` column) and ``warm`` (a second
run, caches filled). The targets (issue 33): the first episode after an install within 15 s,
a warm one within 3 s, for the single and the vector env. Writes
``benchmarks/results/startup.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from benchmarks.report import update_readme_section

REPO = Path(__file__).resolve().parent.parent
RESULTS = REPO / "benchmarks" / "results"
PREVIOUS_RELEASE = "526c8a3"  # main before issue 33 (the kernels as issue 14 left them)
TARGET_AFTER_INSTALL_S, TARGET_WARM_S = 15.0, 3.0

SINGLE = """
import gymnasium as gym
import numpy as np
import teleop_gym
env = gym.make("PredPDTeleop-v0")
obs, info = env.reset(seed=0)
done = False
while not done:
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    done = terminated or truncated
assert info["coordination_error"] < 1e-3, info["coordination_error"]
env.close()
"""

VECTOR = """
import gymnasium as gym
import numpy as np
import teleop_gym
envs = gym.make_vec("PredPDTeleop-v0", num_envs=1024, vectorization_mode="vector_entry_point")
obs, info = envs.reset(seed=0)
for _ in range(10):
    obs, reward, terminated, truncated, info = envs.step(np.zeros((1024, 2), dtype=np.float32))
assert np.isfinite(obs).all()
envs.close()
"""

PROBES = ("single", "vector", "first engine test")
FIRST_TEST = "tests/test_batch.py::test_an_unstable_env_stops_alone_with_the_per_env_reason"


def _unpack(ref: str, into: Path) -> Path:
    archive = subprocess.run(["git", "-C", str(REPO), "archive", ref], check=True,
                             capture_output=True).stdout  # fmt: skip
    tree = into / f"tree_{ref}"
    tree.mkdir()
    archive_path = into / f"{ref}.tar"
    archive_path.write_bytes(archive)
    with tarfile.open(archive_path) as tar:
        tar.extractall(tree, filter="data")
    return tree


def _env(tree: Path, caches: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(caches / "numba"),
           "TELEOP_GYM_CACHE_DIR": str(caches / "store")}  # fmt: skip
    env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _timed(args: list[str], tree: Path, caches: Path) -> float:
    start = time.perf_counter()
    done = subprocess.run(args, cwd=tree, env=_env(tree, caches), capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed in {tree}:\n{done.stdout}\n{done.stderr}")
    return seconds


def _probe(name: str, tree: Path, caches: Path, new: bool) -> float:
    if name == "first engine test":
        extra = ["-n", "auto"] if new else []
        args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *extra, FIRST_TEST]
        return _timed(args, tree, caches)
    return _timed([sys.executable, "-c", SINGLE if name == "single" else VECTOR], tree, caches)


def measure(baseline: str, probes: tuple[str, ...], progress: bool = True) -> dict:
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmp:
        tmp_path = Path(tmp)
        # this tree is the working tree itself (uncommitted changes included)
        trees = {"this tree": REPO, f"previous release ({baseline})": _unpack(baseline, tmp_path)}
        # the README's install line runs the warm-up: once, into a folder each probe's
        # "after install" run gets a copy of, as if it came right after the install
        installed = tmp_path / "installed"
        warm_up_s = _timed([sys.executable, "-m", "teleop_gym.compile"], REPO, installed)
        for name in probes:
            for label, tree in trees.items():
                new = tree == REPO
                caches = tmp_path / f"caches_{name.replace(' ', '_')}_{'new' if new else 'old'}"
                row = {"probe": name, "tree": label, "cold_s": _probe(name, tree, caches, new)}
                if new:
                    fresh = tmp_path / f"install_{name.replace(' ', '_')}"
                    shutil.copytree(installed, fresh)
                    row["warm_up_s"] = warm_up_s
                    row["after_install_s"] = _probe(name, tree, fresh, new)
                row["warm_s"] = _probe(name, tree, caches, new)
                rows.append(row)
                if progress:
                    print(_line(row), flush=True)
    targets = {"after_install": TARGET_AFTER_INSTALL_S, "warm": TARGET_WARM_S}
    return {"baseline": baseline, "date": time.strftime("%Y-%m-%d"), "cpus": os.cpu_count(),
            "rows": rows, "targets_s": targets}  # fmt: skip


def _line(row: dict) -> str:
    parts = [f"cold {row['cold_s']:6.1f} s"]
    if "after_install_s" in row:
        parts.append(
            f"warm-up {row['warm_up_s']:5.1f} s, then first run {row['after_install_s']:5.1f} s"
        )
    parts.append(f"warm {row['warm_s']:5.1f} s")
    return f"{row['probe']:<18} {row['tree']:<28} " + ", ".join(parts)


def verdicts(result: dict) -> list[str]:
    """The targets of issue 33 for this tree's single and vector env."""
    out = []
    for row in result["rows"]:
        if row["tree"] != "this tree" or row["probe"] == "first engine test":
            continue
        after, warm = row["after_install_s"], row["warm_s"]
        out.append(
            f"{row['probe']}: first run after install {after:.1f} s "
            f"({'meets' if after <= TARGET_AFTER_INSTALL_S else 'misses'} <= "
            f"{TARGET_AFTER_INSTALL_S:g} s), warm {warm:.1f} s "
            f"({'meets' if warm <= TARGET_WARM_S else 'misses'} <= {TARGET_WARM_S:g} s)"
        )
    return out


PAGE, README = REPO / "docs" / "speed.md", REPO / "README.md"
TABLE_MARKERS = ("<!-- startup-table:start -->", "<!-- startup-table:end -->")
LINE_MARKERS = ("<!-- startup-line:start -->", "<!-- startup-line:end -->")


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} s"


def table(result: dict) -> str:
    """The Markdown table of ``startup.json`` (the Speed page shows it)."""
    lines = [
        f"Generated by `python -m benchmarks.bench_startup` (`benchmarks/results/startup.json`), "
        f"{result['date']}, {result['cpus']} cores; every figure the wall time of one fresh "
        "interpreter, both trees in the same run. 'Cold': empty numba cache and certificate "
        "store; 'after install': the first run after the README's install line, whose "
        "`python -m teleop_gym.compile` is the 'warm-up'; 'warm': a second run.",
        "",
        "| probe | tree | cold | warm-up | after install | warm |",
        "|---|---|---:|---:|---:|---:|",
    ]
    dated = len({row.get("date", result["date"]) for row in result["rows"]}) > 1
    if dated:  # rows of two runs (--probes measured some again): each says when it was
        lines[0] = lines[0].replace(f", {result['date']},", ",") + " Rows measured in another "
        lines[0] += (
            "run than the others carry that run's date beside the probe ('both trees in the "
        )
        lines[0] += "same run' holds within each)."
    for row in result["rows"]:
        when = f" ({row.get('date', result['date'])})" if dated else ""
        lines.append(
            f"| {row['probe']}{when} | {row['tree']} | {_s(row['cold_s'])} | "
            f"{_s(row.get('warm_up_s'))} | {_s(row.get('after_install_s'))} | "
            f"{_s(row['warm_s'])} |"
        )
    lines += ["", *[f"- {line}" for line in verdicts(result)]]
    return "\n".join(lines)


def line(result: dict) -> str:
    """The README's sentence on the 30-second example's start-up."""
    (row,) = [r for r in result["rows"] if r["tree"] == "this tree" and r["probe"] == "single"]
    (old,) = [r for r in result["rows"] if r["tree"] != "this tree" and r["probe"] == "single"]
    return (
        f"Measured by `python -m benchmarks.bench_startup` ({result['date']}, "
        f"{result['cpus']} cores): {_s(row['after_install_s'])} the first time after the install "
        f"command (whose `python -m teleop_gym.compile` took {_s(row['warm_up_s'])}), "
        f"{_s(row['warm_s'])} warm, import to last step; with empty caches and no warm-up "
        f"{_s(row['cold_s'])} (the previous release: {_s(old['cold_s'])} cold, "
        f"{_s(old['warm_s'])} warm). [Start-up](docs/speed.md#start-up) has the vector env and "
        "the test suite's first engine test."
    )


SUITE_PAGE = REPO / "docs" / "index.md"
SUITE_MARKERS = ("<!-- suite-line:start -->", "<!-- suite-line:end -->")


def readme_test_steps() -> list[list[str]]:
    """The steps of the README's test command (command 2) after its pip installs, as
    arguments: the kernels' warm-up (``python -m teleop_gym.compile``), then pytest."""
    text = README.read_text().split("## Two commands", 1)[1].split("```bash", 1)[1]
    lines = [ln for ln in text.split("```", 1)[0].splitlines() if ln and not ln.startswith("#")]
    steps = [shlex.split(part) for part in lines[1].split(" && ")]
    steps = [s for s in steps if s[:4] != ["python", "-m", "pip", "install"]]
    if not steps or steps[-1][:3] != ["python", "-m", "pytest"]:
        raise ValueError(f"the README's test command does not end in pytest: {lines[1]!r}")
    return [[sys.executable, *s[1:]] for s in steps]


def readme_test_command() -> list[str]:
    """The pytest part of the README's test command (command 2), as arguments."""
    return readme_test_steps()[-1]


def group_commands() -> tuple[list[str], list[str]]:
    """The README's test command (its pytest part) and the one of the ``integration`` group
    it leaves out (the same options, ``-m integration``), as ``.ci/run`` runs them."""
    command = readme_test_command()
    if command[-2:] != ["-m", "not integration"]:
        raise ValueError(f"the README's test command no longer leaves out the integration "
                         f"group: {command!r}")  # fmt: skip
    return command, [*command[:-1], "integration"]


def _group(args: list[str], clone: Path, caches: Path) -> dict:
    start = time.perf_counter()
    extra = ["-p", "no:cacheprovider"] if args[1:3] == ["-m", "pytest"] else []
    done = subprocess.run([*args, *extra], cwd=clone, env=_env(clone, caches),
                          capture_output=True, text=True)  # fmt: skip
    seconds = time.perf_counter() - start
    closing = [ln for ln in done.stdout.splitlines() if " passed" in ln or " failed" in ln]
    return {"s": seconds, "returncode": done.returncode,
            "closing_line": closing[-1].strip("= ") if closing else ""}  # fmt: skip


def suite(progress: bool = True) -> dict:
    """The README's test command after its pip installs, on a fresh ``git clone`` of this
    repository's HEAD with empty caches: its warm-up step (the kernels' compile) and its pytest
    part, each timed, with pytest's closing line; then, in the same clone, the
    ``integration`` group that command leaves out and ``.ci/run`` runs after it."""
    command, rest = group_commands()
    with tempfile.TemporaryDirectory(prefix="bench_suite_") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        caches = Path(tmp) / "caches"
        warm_up = 0.0
        for step in readme_test_steps()[:-1]:  # the install line's warm-up: compile
            done = _group(step, clone, caches)
            if done["returncode"]:
                raise RuntimeError(f"{' '.join(step)} failed (exit {done['returncode']})")
            warm_up += done["s"]
        if progress:
            print(f"the test command's warm-up (python -m teleop_gym.compile): {warm_up:.0f} s",
                  flush=True)  # fmt: skip
        core = _group(command, clone, caches)
        if progress:
            print(f"test command on a fresh clone: {core['s']:.0f} s, {core['closing_line']}",
                  flush=True)  # fmt: skip
        group = _group(rest, clone, caches)
        if progress:
            print(f"then the integration group: {group['s']:.0f} s, {group['closing_line']}",
                  flush=True)  # fmt: skip
    return {
        "warm_up_s": warm_up,
        "suite_s": core["s"],
        "returncode": core["returncode"] or group["returncode"],
        "closing_line": core["closing_line"],
        "command": shlex.join(["python", *command[1:]]),
        "integration_s": group["s"],
        "integration_closing_line": group["closing_line"],
    }


def suite_line(row: dict, date: str, cpus: int | None) -> str:
    return (
        f"Command 2's test run, measured by `python -m benchmarks.bench_startup --suite` on "
        f"a fresh clone with empty caches ({date}, {cpus} cores): after its install line, "
        f"whose `python -m teleop_gym.compile --kernels-only` compiled the kernels in "
        f"{row['warm_up_s']:.0f} s, pytest took {row['suite_s'] / 60:.1f} minutes wall on "
        f"pytest-xdist's `-n auto` workers and closed with `{row['closing_line']}`. The "
        f"`integration` group that `.ci/run` runs after it, in the same clone: "
        f"{row['integration_s'] / 60:.1f} minutes, `{row['integration_closing_line']}`."
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--baseline", default=PREVIOUS_RELEASE, help="git ref of the release to compare with"
    )
    parser.add_argument("--probes", nargs="+", default=list(PROBES), choices=PROBES)
    parser.add_argument("--out", type=Path, default=RESULTS / "startup.json")
    parser.add_argument("--no-docs", action="store_true", help="leave docs/ and README alone")
    parser.add_argument(
        "--suite", action="store_true", help="only time the test suite on a fresh clone (7 min)"
    )
    parser.add_argument(
        "--render-only", action="store_true", help="rewrite the docs from the JSON files"
    )
    args = parser.parse_args(argv)
    if args.render_only:
        for name, write in (("startup.json", _render_startup), ("suite.json", _render_suite)):
            path = args.out.with_name(name)
            if path.is_file():
                write(json.loads(path.read_text()))
        return 0
    if args.suite:
        row = suite()
        date, cpus = time.strftime("%Y-%m-%d"), os.cpu_count()
        path = args.out.with_name("suite.json")
        path.write_text(json.dumps({**row, "date": date, "cpus": cpus}, indent=2) + "\n")
        print(f"wrote {path}")
        if not args.no_docs and row["returncode"] == 0:
            _render_suite({**row, "date": date, "cpus": cpus})
        return row["returncode"]
    result = measure(args.baseline, tuple(args.probes))
    for text in verdicts(result):
        print(text)
    if set(args.probes) != set(PROBES) and args.out.is_file():
        result = merged(json.loads(args.out.read_text()), result)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    if not args.no_docs and {row["probe"] for row in result["rows"]} == set(PROBES):
        _render_startup(result)
    return 0


def merged(old: dict, new: dict) -> dict:
    """``new``'s rows in place of ``old``'s for the probes it measured, the other probes'
    rows kept; every row carries the date it was measured on (the table shows it where the
    rows' dates differ: the new rows' with the hour, as the kept rows may be of the same day),
    and a kept row keeps its own baseline."""
    measured = {row["probe"] for row in new["rows"]}
    kept = [{"date": old["date"], "baseline": old["baseline"], **row} for row in old["rows"]
            if row["probe"] not in measured]  # fmt: skip
    when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    rows = [{"date": when, "baseline": new["baseline"], **row} for row in new["rows"]]
    order = {probe: i for i, probe in enumerate(PROBES)}
    rows = sorted(kept + rows, key=lambda row: order[row["probe"]])  # stable: trees stay put
    return {**new, "rows": rows}


def _render_startup(result: dict) -> None:
    update_readme_section(PAGE, TABLE_MARKERS, table(result), "startup-table")
    update_readme_section(README, LINE_MARKERS, line(result), "startup-line")


def _render_suite(row: dict) -> None:
    update_readme_section(SUITE_PAGE, SUITE_MARKERS, suite_line(row, row["date"], row["cpus"]),
                          "suite")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
