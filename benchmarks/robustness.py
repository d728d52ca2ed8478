# Robustness report: every fault of teleop_gym.faults against every controller, and a long run.
"""Fault-injection benchmark (issue 8): writes ``results/robustness.md`` and ``.csv``.

For each controller (``predictive_pd``, ``pd``, ``wave``, ``delay_free``) and each fault of
:data:`FAULTS` it plays a shortened paper case 1.2 (approach, push the wall, retract, release)
on the numpy plant, seed 0, and compares it with the same controller's fault-free run:
stability (and the termination reason), coordination error while driven and after release,
static force reflection, the RMS deviation of the arms from the fault-free trajectories, and
what was lost (stale packets counted by the halves, packets lost on the links). A long run
steps one env (``gym.make``, numpy backend, predictive PD, periodic faults) for
``--long-run-s`` simulated seconds over repeated episodes and samples its resident memory.

    python -m benchmarks.robustness            # full report with a simulated hour, ~5 min
    python -m benchmarks.robustness --long-run-s 1200   # a shorter long run
    python -m benchmarks.robustness --quick    # fewer faults, shorter runs (CI smoke)
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym import defaults, metrics
from teleop_gym.config import TeleopConfig, build_system
from teleop_gym.control import CONTROLLERS
from teleop_gym.operator import Phase
from teleop_gym.parallel import failures, run_tasks
from teleop_gym.runner import growth_window
from teleop_gym.scenarios import get_scenario
from teleop_gym.system import Unstable

RESULTS = Path(__file__).resolve().parent / "results"
DT = defaults.DT  # s, the control tick

# (approach end, push end) s; retract takes 1 s, release 6.5 s (the final error needs 5 s, the
# outcome's residual motion the last 2 x metrics.RESIDUAL_WINDOW = 6 s after the release).
TIMINGS = {"full": (3.0, 11.0), "quick": (2.0, 6.0)}


def faults_for(mode: str) -> dict[str, list[dict]]:
    """Named fault specs; channel faults start 3 s into the push (static contact)."""
    a, p = TIMINGS[mode]
    t0 = a + 3.0 if mode == "full" else a + 1.5
    full = {
        "none": [],
        "delay_spike +0.5 s, 2 s": [
            {"type": "delay_spike", "t_start": t0, "duration": 2.0, "extra_delay": 0.5}
        ],
        "delay_spike +2 s, 1 s": [
            {"type": "delay_spike", "t_start": t0, "duration": 1.0, "extra_delay": 2.0}
        ],
        "outage drop 1 s": [{"type": "outage", "t_start": t0, "duration": 1.0}],
        "outage hold 1 s": [{"type": "outage", "t_start": t0, "duration": 1.0, "mode": "hold"}],
        "outage drop 3 s": [{"type": "outage", "t_start": t0 - 1.0, "duration": 3.0}],
        "loss_burst 2 s": [{"type": "loss_burst", "t_start": t0, "duration": 2.0}],
        "loss_burst p=0.5, 0.5 s every 1.5 s": [
            {"type": "loss_burst", "t_start": 0.5, "duration": 0.5, "p": 0.5, "period": 1.5}
        ],
        "tau_env noise 0.05 + bias 0.2 N m": [
            {"type": "sensor_noise", "signal": "tau_env", "std": 0.05, "bias": 0.2}
        ],
        "tau_op noise 0.2 + bias 0.3 N m": [
            {"type": "sensor_noise", "signal": "tau_op", "std": 0.2, "bias": 0.3}
        ],
        "slave params x0.5": [{"type": "param_mismatch", "scale": 0.5, "side": "slave"}],
        "slave params x1.5": [{"type": "param_mismatch", "scale": 1.5, "side": "slave"}],
        "both params x1.5": [{"type": "param_mismatch", "scale": 1.5, "side": "both"}],
        "wall 500 N/m": [{"type": "wall_stiffness", "stiffness": 500.0}],
        "wall 50000 N/m": [{"type": "wall_stiffness", "stiffness": 50000.0}],
    }
    if mode == "full":
        return full
    keep = (
        "none",
        "delay_spike +0.5 s, 2 s",
        "outage drop 1 s",
        "loss_burst 2 s",
        "tau_env noise 0.05 + bias 0.2 N m",
        "slave params x1.5",
        "wall 50000 N/m",
    )
    return {k: full[k] for k in keep}


LONG_RUN_FAULTS = [
    {"type": "loss_burst", "t_start": 2.0, "duration": 0.5, "period": 7.0},
    {"type": "delay_spike", "t_start": 4.0, "duration": 1.0, "extra_delay": 0.5, "period": 11.0},
    {"type": "outage", "t_start": 9.0, "duration": 0.3, "mode": "hold", "period": 13.0},
    {"type": "sensor_noise", "signal": "tau_env", "std": 0.01},
]


def scenario_for(mode: str):
    """Paper case 1.2 shortened: approach, push, retract (1 s), release (6.5 s)."""
    a, p = TIMINGS[mode]
    phases = (
        Phase("approach", 0.0, a, "approach"),
        Phase("push", a, p, "push"),
        Phase("retract", p, p + 1.0, "retract"),
        Phase("release", p + 1.0, p + 7.5, "release"),
    )
    return get_scenario(
        "case1.2",
        duration=p + 7.5,
        phases=phases,
        driven_window=(0.0, p + 1.0),
        t_release=p + 1.0,
        contact_window=(a + 2.0, p - 0.5),
    )


# ---------------------------------------------------------------------------- one run


def run_case(controller: str, fault: str, spec: list, mode: str, seed: int = 0) -> dict:
    """Play the scenario with ``controller`` under ``spec``; metrics and the q series."""
    sc = scenario_for(mode)
    config = TeleopConfig.make(sc, controller=controller, faults=spec, backend="numpy")
    system = build_system(config)
    n = config.n_ticks
    names = ("q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env")
    out = {k: np.full((n, 2), np.nan) for k in names}
    t = np.arange(n) * DT
    reason = ""
    max_age = 0.0
    started = time.perf_counter()
    try:
        system.reset(np.random.default_rng(seed), sc.q0_master, sc.q0_slave)
        for k in range(n):
            tick = system.tick()
            for name in names:
                out[name][k] = getattr(tick, name)
            for packet in (tick.packet_m, tick.packet_s):
                if packet is not None:
                    max_age = max(max_age, tick.t - packet.time)
            # the one instability criterion, on the state after the tick
            norm_sq = metrics.state_norm_sq(*system.plant.state())
            reason = metrics.instability(norm_sq, tick.t + DT) or ""
            if reason:
                break
    except Unstable as err:
        reason = str(err)
    except Exception as err:  # the report must show it: faults must never raise
        reason = f"exception {type(err).__name__}: {err}"
    finally:
        system.close()
    keep = np.isfinite(out["q_s"]).all(axis=1) & np.isfinite(out["q_m"]).all(axis=1)
    series = {k: v[keep] for k, v in out.items()}
    series["t"] = t[keep]
    row: dict[str, Any] = {"controller": controller, "fault": fault, "stable": not reason}
    row["reason"] = reason
    if keep.sum() > 1:
        s = metrics.summarize(
            series,
            window=sc.driven_window,
            t_release=sc.t_release if not reason else None,
            contact_window=sc.contact_window,
            growth_window=growth_window(sc, float(series["t"][-1])),
        )
        row.update(s)
        row["stable"] = bool(s["stable"]) and not reason
    # the grid's classifier (docs/grid.md): a run that stopped or raised is diverged
    row["outcome"] = metrics.outcome(row, contact=True) if row["stable"] else "diverged"
    ctrl = system.controller
    stale = sum(h.info().get("stale_packets", 0.0) for h in (ctrl.master, ctrl.slave))
    row["stale_packets"] = int(stale)
    row["lost_packets"] = int(
        system.forward.n_lost + system.backward.n_lost
    )  # link loss plus faults' drops
    row["max_packet_age_s"] = max_age
    row["wall_s"] = time.perf_counter() - started
    row["q_m"], row["q_s"] = out["q_m"], out["q_s"]
    return row


# ---------------------------------------------------------------------------- long run


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def _job(kind: str, *args) -> dict:
    """One task of the report: ``("long", seconds)`` or ``("case", controller, fault, spec,
    mode)``."""
    return long_run(*args) if kind == "long" else run_case(*args)


def long_run(seconds: float, seed: int = 0) -> dict:
    """Step one env for ``seconds`` simulated s; resident memory sampled every simulated min."""
    import gymnasium as gym

    import teleop_gym  # noqa: F401  (registers the ids)

    agent_dt = 0.1
    env = gym.make(
        "PredPDTeleop-v0", backend="numpy", agent_dt=agent_dt, faults=LONG_RUN_FAULTS
    ).unwrapped  # the TimeLimit is the env's own duration here
    action = np.zeros(2, dtype=np.float32)
    env.reset(seed=seed)
    steps = int(round(seconds / agent_dt))
    per_minute = max(1, int(round(min(60.0, seconds / 4) / agent_dt)))  # sample interval
    samples, episodes, terminated = [], 1, 0
    started = time.perf_counter()
    for i in range(1, steps + 1):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            terminated += int(term)
            env.reset()
            episodes += 1
        if i % per_minute == 0:
            samples.append((i * agent_dt, _rss_mib()))
    env.close()
    rss = np.array([r for _, r in samples])
    first = rss[min(1, len(rss) - 1)] if len(rss) else math.nan  # after a warm-up minute
    return {
        "simulated_s": seconds,
        "episodes": episodes,
        "terminated": terminated,
        "rss_first_mib": float(first),
        "rss_last_mib": float(rss[-1]) if len(rss) else math.nan,
        "rss_max_mib": float(rss.max()) if len(rss) else math.nan,
        "samples": samples,
        "wall_s": time.perf_counter() - started,
    }


# ---------------------------------------------------------------------------- report

COLUMNS = (
    "controller", "fault", "stable", "reason", "outcome", "rms_coordination_error",
    "coord_ratio", "final_coordination_error", "static_force_reflection_error",
    "rms_deviation_from_nominal", "max_abs_X", "time_on_stop_master", "time_on_stop_slave",
    "min_stop_margin", "stale_packets", "lost_packets", "max_packet_age_s",
    "rms_force_error_contact", "rms_force_contact", *metrics.OUTCOME_KEYS, "wall_s",
)  # fmt: skip


def _deviation(row: dict, nominal: dict) -> float:
    d = np.concatenate([row["q_m"] - nominal["q_m"], row["q_s"] - nominal["q_s"]], axis=1)
    d = d[np.all(np.isfinite(d), axis=1)]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))) if len(d) else math.nan


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "**no**"
    if isinstance(value, float):
        return "n/a" if math.isnan(value) else f"{value:.3g}"
    return str(value)


def write_report(rows: list[dict], long: dict, mode: str, seconds: float, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    nominal = {r["controller"]: r for r in rows if r["fault"] == "none"}
    for row in rows:
        base = nominal[row["controller"]]
        row["coord_ratio"] = row.get("rms_coordination_error", math.nan) / base.get(
            "rms_coordination_error", math.nan
        )
        row["rms_deviation_from_nominal"] = _deviation(row, base)
    with open(out / "robustness.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for row in rows:
            writer.writerow([row.get(c, math.nan) for c in COLUMNS])
    faults = list(dict.fromkeys(r["fault"] for r in rows))
    controllers = [c for c in CONTROLLERS if any(r["controller"] == c for r in rows)]
    by = {(r["controller"], r["fault"]): r for r in rows}
    sc = scenario_for(mode)
    lines = [
        "# Robustness report",
        "",
        f"Generated by `python -m benchmarks.robustness{' --quick' if mode == 'quick' else ''}`"
        f" in {seconds:.0f} s. Scenario: paper case 1.2 shortened to {sc.duration:g} s "
        f"(phases {', '.join(f'{p.name} {p.t_start:g}-{p.t_end:g}' for p in sc.phases)} s), "
        "delay `case1` (T* = 0.35 s), numpy plant, seed 0, one run per cell: "
        "one run is not a benchmark.",
        "",
        "## Survival and outcome",
        "",
        "`yes` = bounded, finite, no exception; in brackets the run's outcome by the grid's "
        "classifier (`teleop_gym.metrics.outcome`, docs/grid.md: `stable`, `degraded` = the "
        "RMS force error in contact reaches the RMS wall torque, `oscillating` = still moving "
        "back and forth after release, `growing` = the `|X|` envelope doubles over the push, "
        "`diverged`), from the measures in `robustness.csv`.",
        "",
        "| fault | " + " | ".join(controllers) + " |",
        "|---|" + "---|" * len(controllers),
    ]
    for fault in faults:
        cells = []
        for c in controllers:
            r = by[(c, fault)]
            if r["stable"]:
                cells.append(f"yes ({r['outcome']})")
            else:
                cells.append(f"**no** ({r['outcome']}: {r['reason']})")
        lines.append(f"| {fault} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Degradation relative to the fault-free run of the same controller",
        "",
        "`coord` = RMS |q_m - q_s| while driven (rad) and its ratio to the fault-free run; "
        "`final` = |q_m - q_s| 5 s after release (rad); `force` = static force reflection "
        "error (1); `dev` = RMS deviation of both arms from the fault-free trajectories (rad); "
        "`stale` = packets older than the halves' T* history; `lost` = packets lost on the "
        "links (faults included); `age` = largest packet age seen (s).",
        "",
        "| controller | fault | outcome | coord | ratio | final | force | dev | stale | lost "
        "| age |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in controllers:
        for fault in faults:
            r = by[(c, fault)]
            keys = (
                "rms_coordination_error", "coord_ratio", "final_coordination_error",
                "static_force_reflection_error", "rms_deviation_from_nominal",
                "stale_packets", "lost_packets", "max_packet_age_s",
            )  # fmt: skip
            lines.append(f"| {c} | {fault} | {r['outcome']} | "
                         + " | ".join(_fmt(r.get(k)) for k in keys) + " |")  # fmt: skip
    lines += [
        "",
        "## Long run (memory)",
        "",
        f"One env (`PredPDTeleop-v0`, numpy backend, predictive PD, agent_dt 0.1 s, periodic "
        f"loss bursts, delay spikes, held outages and tau_env noise) stepped for "
        f"{long['simulated_s']:g} simulated s over {long['episodes']} episodes "
        f"({long['terminated']} terminated) in {long['wall_s']:.0f} s. Resident memory after "
        f"the first simulated minute {long['rss_first_mib']:.1f} MiB, at the end "
        f"{long['rss_last_mib']:.1f} MiB, largest {long['rss_max_mib']:.1f} MiB.",
        "",
        "| simulated min | RSS (MiB) |",
        "|---|---|",
    ]
    step = max(1, len(long["samples"]) // 12)
    for s, rss in long["samples"][::step]:
        lines.append(f"| {s / 60:.0f} | {rss:.1f} |")
    (out / "robustness.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer faults, shorter runs")
    parser.add_argument("--long-run-s", type=float, default=None, help="simulated s (long run)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (>= 1)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="output folder")
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run on Ray: a local instance with --jobs CPUs, or join ADDRESS",
    )
    args = parser.parse_args(argv)
    mode = "quick" if args.quick else "full"
    seconds = args.long_run_s if args.long_run_s is not None else (120.0 if args.quick else 3600.0)
    if not (math.isfinite(seconds) and seconds >= 10):
        parser.error(f"--long-run-s must be >= 10 simulated s, actual value: {seconds!r}")
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, actual value: {args.jobs!r}")
    started = time.perf_counter()
    cases = [(c, name, spec) for name, spec in faults_for(mode).items() for c in CONTROLLERS]
    tasks = [("long", seconds)] + [("case", c, name, spec, mode) for c, name, spec in cases]
    labels = [f"long run ({seconds:g} s)"] + [f"{c} / {name}" for c, name, _ in cases]
    finished = [0]

    def progress() -> None:
        finished[0] += 1
        print(f"\r{finished[0]}/{len(tasks)} runs", end="", file=sys.stderr, flush=True)

    done = run_tasks(_job, tasks, labels, workers=args.jobs, ray=args.ray, progress=progress)
    print(file=sys.stderr)
    problems = failures(done)
    if problems:  # a robustness report with holes would read as a result: report, write nothing
        for failure in problems:
            print(f"failed: {failure}", file=sys.stderr)
        return 1
    long, rows = done[0], done[1:]
    write_report(rows, long, mode, time.perf_counter() - started, args.out)
    survived = sum(r["stable"] for r in rows)
    print(f"{survived}/{len(rows)} runs stable; report in {args.out / 'robustness.md'}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
