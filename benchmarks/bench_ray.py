# What Ray costs against the local process pool, for the quick and the full benchmark grid.
"""Ray's overhead on this machine: ``python -m benchmarks.bench_ray [--quick-only]``.

Runs ``python -m benchmarks.paper`` (every stage) twice per grid in the same session: with
the local process pool (``--workers N``) and with ``--ray`` (a local Ray with N CPUs, started
by the run, so its start-up is included), first the quick grid, then the full one. Prints the
wall seconds of each and the difference, checks that the two runs wrote the same bytes, and
measures what is sent per task (the pickled arguments of one run and its pickled result) and
what joining a cluster ships (the repository less results and history). Writes
``benchmarks/results/ray_overhead.json``. The full grid takes about 3 minutes per run here.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from teleop_gym.parallel import ray_available, shipped_code

from . import report
from ._common import Play, default_workers, play

RESULTS = Path(__file__).resolve().parent / "results"


def _timed_run(args: list[str], out: Path) -> float:
    """Wall seconds of one benchmark run in a fresh interpreter (as a user runs it)."""
    start = time.perf_counter()
    cmd = [sys.executable, "-m", "benchmarks.paper", *args, "--out", str(out), "--no-progress"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   cwd=Path(__file__).resolve().parent.parent)  # fmt: skip
    return time.perf_counter() - start


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                  if p.is_file() and p.name != "timing.json")  # fmt: skip


def _same_bytes(a: Path, b: Path) -> bool:
    names = _files(a)
    return names == _files(b) and all((a / n).read_bytes() == (b / n).read_bytes() for n in names)


def _ray_start_s(workers: int) -> float:
    code = (
        "import time; t = time.perf_counter(); from teleop_gym import parallel; "
        f"parallel.connect('local', {workers}); import ray; "
        "ray.get(ray.remote(lambda: 1).remote()); print(time.perf_counter() - t)"
    )
    done = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                          text=True)  # fmt: skip
    return float(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick-only", action="store_true", help="the quick grid only")
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--out", type=Path, default=RESULTS / "ray_overhead.json")
    args = parser.parse_args(argv)
    missing = ray_available()
    if missing:
        print(missing)
        return 2
    grids = {"quick": ["--quick"]} if args.quick_only else {"quick": ["--quick"], "full": []}
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in grids.items():
            base = [*extra, "--workers", str(args.workers)]
            pool_s = _timed_run(base, Path(tmp) / f"{name}_pool")
            ray_s = _timed_run([*base, "--ray"], Path(tmp) / f"{name}_ray")
            same = _same_bytes(Path(tmp) / f"{name}_pool", Path(tmp) / f"{name}_ray")
            timing = json.loads((Path(tmp) / f"{name}_pool" / "timing.json").read_text())
            runs = timing["runs"]
            rows[name] = {"runs": runs, "pool_s": pool_s, "ray_s": ray_s,
                          "overhead_s": ray_s - pool_s, "overhead_ratio": ray_s / pool_s,
                          "same_bytes": same}  # fmt: skip
            print(f"{name:>5} grid, {runs} runs: pool {pool_s:6.1f} s, Ray {ray_s:6.1f} s, "
                  f"overhead {ray_s - pool_s:+5.1f} s ({ray_s / pool_s:.2f}x), files "
                  f"{'identical' if same else 'DIFFER'}")  # fmt: skip
    start_s = _ray_start_s(args.workers)
    sample = Play("case1.1", "predictive_pd", 0)
    args_bytes = len(pickle.dumps((play, (sample, ()), "label")))
    result_bytes = len(pickle.dumps(play(sample)))
    code = shipped_code()
    print(
        f"local Ray start (init + first task): {start_s:.1f} s; per task: arguments "
        f"{args_bytes} B, result {result_bytes / 2**20:.2f} MiB (one 35 s paper run); "
        f"joining a cluster ships {code['files']} files, {code['bytes'] / 2**20:.1f} MiB"
    )
    report.write_json(args.out, {
        "grids": rows, "ray_start_s": start_s, "task_args_bytes": args_bytes,
        "task_result_bytes": result_bytes, "shipped_files": code["files"],
        "shipped_bytes": code["bytes"], "workers": args.workers, "cpu_count": os.cpu_count(),
    })  # fmt: skip
    ok = all(r["same_bytes"] for r in rows.values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
