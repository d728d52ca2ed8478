# The literature's grid: every controller over round-trip delay x packet loss x delay kind x task.
"""A stability-and-performance grid in the manner of Rodriguez-Seda, Lee and Spong (2009).

``python -m benchmarks.grid`` runs every controller (the paper's predictive PD, PD, wave
variables, and the classics of docs/design.md section 16) on one grid:

- round-trip delay ``2 T`` from 8 ms to 1.1 s (:attr:`GridConfig.round_trips`);
- Bernoulli packet loss 0-50 % each way (:attr:`GridConfig.losses`);
- constant delay ``T``, and time-varying ``T(t) = T (1 + 0.4 sin t)`` (``T+ = 0.4 T``);
- free motion (scenario ``case1.1``) and contact (``case1.2``), cut to
  :attr:`GridConfig.durations`;
- :attr:`GridConfig.seeds` operators per cell (torque noise ``NOISE_STD``; loss drawn from the
  seed).

Every controller runs on the batched engine (:func:`benchmarks._common.run_plays`).
Outputs in ``benchmarks/results/``:

- ``grid_runs.csv``: one row per run, every metric;
- ``grid.csv``: per cell, stable seeds and the mean and 95 % interval of the scores;
- ``grid.md``: the leaderboard;
- ``fig_grid.png``: stability-region heat maps, with the Lemma 2 certificate's boundary over
  predictive PD's and PD + damping's gain condition over its own;
- ``fig_passivity.png``: the port and network energies of one contact run per controller;
- ``grid.json``: timing and certificates.

The leaderboard ranks, per task, the controllers in every cell by the cell's mean score
(free motion: ``rms_position_error_free``; contact: ``rms_force_error_contact``); a cell
with an unstable seed ranks last and scores equal to 3 significant digits tie. It reports
each controller's mean rank over the cells.

Bring your own controller: :func:`evaluate` runs a user's ``Controller`` (or factory) over
the same grid, :func:`leaderboard` ranks it with the built-ins' rows of ``grid_runs.csv``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym import checks
from teleop_gym.control import CLASSICS, CONTROLLERS, Controller
from teleop_gym.metrics import SUMMARY_KEYS

from . import report
from ._common import NOISE_STD, Play, default_workers, failures, pyplot, run_plays
from .stats import interval

RESULTS = Path(__file__).resolve().parent / "results"
TASKS = {"free": "case1.1", "contact": "case1.2"}
SCORES = {"free": "rms_position_error_free", "contact": "rms_force_error_contact"}
PROFILES = ("constant", "varying")
VARYING = 0.4  # amplitude of the time-varying delay, relative to its mean
GRID_CONTROLLERS = tuple(c for c in CONTROLLERS if c != "delay_free") + CLASSICS
RUN_COLUMNS = (
    "controller",
    "task",
    "profile",
    "round_trip_s",
    "loss",
    "duration_s",
    "seed",
    *SUMMARY_KEYS,
    "lemma2_certified",
)
CELL_KEYS = ("controller", "task", "profile", "round_trip_s", "loss", "duration_s")


@dataclass(frozen=True)
class GridConfig:
    round_trips: tuple[float, ...] = (0.008, 0.1, 0.2, 0.4, 0.6, 0.8, 1.1)  # s, 2 T
    losses: tuple[float, ...] = (0.0, 0.1, 0.25, 0.5)
    profiles: tuple[str, ...] = PROFILES
    tasks: tuple[str, ...] = ("free", "contact")
    seeds: int = 5
    durations: tuple[tuple[str, float], ...] = (("free", 8.0), ("contact", 10.0))  # s
    controllers: tuple[str, ...] = GRID_CONTROLLERS

    def __post_init__(self) -> None:
        for rt in self.round_trips:
            checks.positive("round trip", rt, "s")
        for p in self.losses:
            if not 0.0 <= p < 1.0:
                raise ValueError(f"loss must be in [0, 1), actual value: {p!r}")
        for p in self.profiles:
            checks.choice("profile", p, PROFILES)
        for t in self.tasks:
            checks.choice("task", t, tuple(TASKS))
        from teleop_gym.control import ALL_CONTROLLERS

        for c in self.controllers:
            checks.choice("controller", c, ALL_CONTROLLERS)
        if not isinstance(self.seeds, int) or self.seeds < 2:
            raise ValueError(
                f"seeds must be an int >= 2 (a confidence interval), got {self.seeds!r}"
            )

    def duration(self, task: str) -> float:
        return dict(self.durations)[task]


QUICK = GridConfig(
    round_trips=(0.1, 1.1),
    losses=(0.0, 0.5),
    profiles=("varying",),
    seeds=2,
    durations=(("free", 4.0), ("contact", 9.0)),
)


def delay_spec(profile: str, round_trip: float) -> Any:
    """The one-way delay of a cell: ``T = round_trip / 2``, constant or ``T (1 + 0.4 sin t)``."""
    t = 0.5 * float(round_trip)
    return t if profile == "constant" else (t, VARYING * t)


def cells(cfg: GridConfig) -> list[tuple[str, str, float, float]]:
    return [
        (task, profile, rt, loss)
        for task in cfg.tasks
        for profile in cfg.profiles
        for rt in cfg.round_trips
        for loss in cfg.losses
    ]


def plays(cfg: GridConfig, controller: str) -> list[tuple[tuple, Play]]:
    out = []
    for task, profile, rt, loss in cells(cfg):
        for seed in range(cfg.seeds):
            p = Play(
                TASKS[task],
                controller,
                seed,
                delay_spec(profile, rt),
                1.0,
                "numpy",
                cfg.duration(task),
                NOISE_STD,
                loss,
            )
            out.append(((controller, task, profile, rt, loss, cfg.duration(task), seed), p))
    return out


def _row(key: tuple, metrics: dict[str, Any]) -> dict[str, Any]:
    controller, task, profile, rt, loss, duration, seed = key
    return {
        "controller": controller,
        "task": task,
        "profile": profile,
        "round_trip_s": rt,
        "loss": loss,
        "duration_s": duration,
        "seed": seed,
        **{k: metrics[k] for k in (*SUMMARY_KEYS, "lemma2_certified")},
    }


def run(cfg: GridConfig, workers: int, progress: bool = True) -> tuple[list[dict], list]:
    """Every built-in controller over the grid: the run rows and the failures."""
    keyed = [kp for c in cfg.controllers for kp in plays(cfg, c)]
    results, _ = run_plays([p for _, p in keyed], workers, progress=progress, series=False)
    rows = [_row(key, results[p]["metrics"]) for key, p in keyed]
    return rows, failures(results)


# --- bring your own controller -------------------------------------------------------------


def _user_play(config, seed: int) -> dict[str, Any]:
    from teleop_gym.runner import run_config

    return run_config(config, seed, delay_free_partner=False).metrics


def evaluate(
    controller: Controller | Callable[[], Controller],
    name: str,
    cfg: GridConfig | None = None,
    workers: int = 1,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run a user's controller over the grid; returns its run rows (``grid_runs.csv``'s
    columns), ready for :func:`leaderboard` beside the built-ins' rows (:func:`load_runs`).

    ``controller``: a :class:`~teleop_gym.control.Controller` (copied per run) or a factory
    returning one; ``name`` labels its rows (not one of the built-in names). ``workers > 1``
    runs in processes, which needs the controller's class importable by module (not defined
    in ``__main__``). Same cells, seeds, operator noise and loss draws as the built-ins::

        from benchmarks import grid
        rows = grid.evaluate(make_controller("pd", gains={"Kd": [8.0, 3.0]}), "pd_kd8", workers=2)
        print(grid.leaderboard_markdown(grid.leaderboard(grid.load_runs() + rows)))
    """
    from teleop_gym.config import TeleopConfig
    from teleop_gym.parallel import TaskFailure, run_tasks

    cfg = cfg or GridConfig()
    if not isinstance(name, str) or not name or name in GRID_CONTROLLERS + CONTROLLERS:
        raise ValueError(f"name must be a new, non-empty label, actual value: {name!r}")
    if not (isinstance(controller, Controller) or callable(controller)):
        raise ValueError(f"controller must be a Controller or a factory, actual: {controller!r}")
    keyed, tasks = [], []
    for key, p in plays(cfg, name):
        config = TeleopConfig.make(
            p.scenario,
            controller=controller,
            delay=p.delay_spec(),
            backend="numpy",
            duration=p.duration,
            operator_kwargs={"noise_std": p.noise_std},
        )
        keyed.append(key)
        tasks.append((config, p.seed))
    labels = [" / ".join(map(str, k)) for k in keyed]
    bar = _bar(len(tasks), progress)
    done = run_tasks(_user_play, tasks, labels, workers=workers, progress=bar.update)
    bar.close()
    rows = []
    for key, metrics in zip(keyed, done, strict=True):
        if isinstance(metrics, TaskFailure):
            metrics = {k: math.nan for k in (*SUMMARY_KEYS, "lemma2_certified")}
            metrics["stable"] = False
        rows.append(_row(key, metrics))
    return rows


def _bar(total: int, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc="grid runs", unit="run", disable=not progress)


def load_runs(path: Path = RESULTS / "grid_runs.csv") -> list[dict[str, Any]]:
    """The run rows of a ``grid_runs.csv`` (numbers parsed, booleans as bool)."""
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in ("controller", "task", "profile"):
                    row[k] = v
                elif v in ("True", "False"):
                    row[k] = v == "True"
                elif v == "":
                    row[k] = math.nan
                else:
                    row[k] = float(v) if k != "seed" else int(v)
            rows.append(row)
    return rows


# --- tables --------------------------------------------------------------------------------


def cell_table(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per cell: seeds, stable seeds, and mean with 95 % interval of the task's score and of
    the network's minimum energy and the static transparency."""
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in CELL_KEYS), []).append(r)
    out = []
    for key, mine in groups.items():
        row = dict(zip(CELL_KEYS, key, strict=True))
        row["seeds"] = len(mine)
        row["stable"] = sum(bool(r["stable"]) for r in mine)
        row["score_metric"] = SCORES[row["task"]]
        for name, metric in (
            ("score", SCORES[row["task"]]),
            ("energy_network_min", "energy_network_min"),
            ("transparency_static", "transparency_static"),
        ):
            mean, lo, hi, _ = interval([r[metric] for r in mine if r["stable"]])
            row.update({name: mean, f"{name}_ci_low": lo, f"{name}_ci_high": hi})
        out.append(row)
    return out


CELL_COLUMNS = (
    *CELL_KEYS,
    "seeds",
    "stable",
    "score_metric",
    "score",
    "score_ci_low",
    "score_ci_high",
    "energy_network_min",
    "energy_network_min_ci_low",
    "energy_network_min_ci_high",
    "transparency_static",
    "transparency_static_ci_low",
    "transparency_static_ci_high",
)


def leaderboard(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per task, each controller's mean rank over the cells every controller ran (1 is best;
    scores equal to :data:`TIE_DIGITS` significant digits tie and share the mean of their
    ranks; a cell with an unstable seed ranks last), and over those same cells its stable
    cells and median score. A task whose controllers share no cell (e.g. rows of grids with
    other durations) is a ``ValueError``."""
    table = cell_table(rows)
    out = []
    for task in TASKS:
        mine = [c for c in table if c["task"] == task]
        if not mine:
            continue
        controllers = sorted({c["controller"] for c in mine})
        by_cell: dict[tuple, dict[str, dict]] = {}
        for c in mine:
            cell = (c["profile"], c["round_trip_s"], c["loss"], c["duration_s"])
            by_cell.setdefault(cell, {})[c["controller"]] = c
        shared = [v for v in by_cell.values() if len(v) == len(controllers)]
        if not shared:
            raise ValueError(
                f"the {task} rows of {controllers} share no cell (task, delay kind, round trip, "
                "loss and duration): run them on the same GridConfig"
            )
        ranks = {c: [] for c in controllers}
        for cells in shared:
            scores = {c: _score(x) for c, x in cells.items()}
            for c, score in scores.items():
                ranks[c].append(_rank(score, list(scores.values())))
        for c in controllers:
            stable = [v[c] for v in shared if math.isfinite(_score(v[c]))]
            scores = [x["score"] for x in stable]
            out.append({"task": task, "controller": c, "mean_rank": float(np.mean(ranks[c])),
                        "cells": len(shared), "stable_cells": len(stable),
                        "median_score": float(np.median(scores)) if scores else math.nan,
                        "score_metric": SCORES[task]})  # fmt: skip
    out.sort(key=lambda r: (list(TASKS).index(r["task"]), r["mean_rank"], r["controller"]))
    return out


TIE_DIGITS = 3  # scores equal to 3 significant digits tie (TDPA is PD where its controller rests)


def _score(cell: dict[str, Any]) -> float:
    """A cell's score for ranking: its mean to :data:`TIE_DIGITS` significant digits; inf
    when a seed was unstable or the score is undefined."""
    ok = cell["stable"] == cell["seeds"] and math.isfinite(cell["score"])
    return float(f"{cell['score']:.{TIE_DIGITS}g}") if ok else math.inf


def _rank(score: float, scores: Sequence[float]) -> float:
    """1 + the scores strictly better than ``score`` + half the others equal to it (NaN and
    inf, unstable or undefined, tie with each other, last)."""
    key = [math.inf if math.isnan(s) else s for s in scores]
    score = math.inf if math.isnan(score) else score
    return sum(s < score for s in key) + 1 + (sum(s == score for s in key) - 1) / 2


LEADER_COLUMNS = (
    "task",
    "controller",
    "mean_rank",
    "cells",
    "stable_cells",
    "median_score",
    "score_metric",
)


def leaderboard_markdown(board: Sequence[dict[str, Any]], cfg: GridConfig | None = None) -> str:
    cfg = cfg or GridConfig()
    rts = ", ".join(f"{r:g}" for r in cfg.round_trips)
    losses = ", ".join(f"{p:.0%}" for p in cfg.losses)
    lines = [
        f"Mean rank over the grid's cells (round trip {rts} s x loss {losses} x constant and "
        "time-varying "
        f"delay; {cfg.seeds} operators per cell; a cell with an unstable seed ranks last, "
        "scores equal to 3 significant digits tie). "
        "Free motion is scored by `rms_position_error_free` (rad), contact by "
        "`rms_force_error_contact` (N m). Generated by `python -m benchmarks.grid` from "
        "`benchmarks/results/grid_runs.csv`.",
        "",
        "| task | rank | controller | mean rank | stable cells | median score |",
        "|---|---:|---|---:|---:|---:|",
    ]
    place: dict[str, int] = {}
    previous: dict[str, float] = {}
    count = 0
    for n, r in enumerate(board):
        first = n == 0 or board[n - 1]["task"] != r["task"]
        count = 1 if first else count + 1
        if first or r["mean_rank"] != previous[r["task"]]:  # a tie keeps the place above
            place[r["task"]] = count
        previous[r["task"]] = r["mean_rank"]
        med = "n/a" if not math.isfinite(r["median_score"]) else f"{r['median_score']:.3g}"
        lines.append(
            f"| {r['task']} | {place[r['task']]} | `{r['controller']}` | "
            f"{r['mean_rank']:.2f} | {r['stable_cells']}/{r['cells']} | {med} |"
        )
    return "\n".join(lines) + "\n"


# --- figures -------------------------------------------------------------------------------


def certified_round_trips(cfg: GridConfig) -> dict[str, dict[float, bool | None]]:
    """Per delay kind and round trip, whether Lemma 2 certifies predictive PD's prediction
    error at that cell's ``(T*, T+)`` (the paper's gains; None if the solvers failed)."""
    from teleop_gym.stability import certificate

    out: dict[str, dict[float, bool | None]] = {}
    for profile in cfg.profiles:
        out[profile] = {}
        for rt in cfg.round_trips:
            d = delay_spec(profile, rt)
            t_max, rate = (d, 0.0) if profile == "constant" else (d[0] + d[1], d[1])
            try:
                out[profile][rt] = certificate(t_max, rate)["certified"]
            except ImportError:
                out[profile][rt] = None
    return out


def heatmaps(path: Path, rows: Sequence[dict[str, Any]], cfg: GridConfig, certified) -> None:
    """Stability-region heat maps: one row per controller, one column per (task, delay kind);
    colour the task's score (log scale), an unstable cell crossed; the Lemma 2 boundary on
    predictive PD's maps, the gain condition's on PD + damping's."""
    plt = pyplot()
    from matplotlib.colors import LogNorm

    from teleop_gym.control import pd_damping_condition
    from teleop_gym.control.classics import DEFAULT_DAMPING
    from teleop_gym.control.gains import Gains

    table = {tuple(c[k] for k in CELL_KEYS): c for c in cell_table(rows)}
    controllers = [c for c in cfg.controllers if any(r["controller"] == c for r in rows)]
    cols = [(t, p) for t in cfg.tasks for p in cfg.profiles]
    fig, axes = plt.subplots(
        len(controllers),
        len(cols),
        squeeze=False,
        layout="constrained",
        figsize=(3.2 * len(cols) + 1, 1.9 * len(controllers) + 0.8),
    )
    rts, losses = list(cfg.round_trips), list(cfg.losses)
    g = Gains()
    damping = g.Bbar_m + np.diag(DEFAULT_DAMPING)  # both sides: the default PD + damping
    for j, (task, profile) in enumerate(cols):
        scores = [
            c["score"]
            for c in table.values()
            if c["task"] == task and math.isfinite(c["score"]) and c["score"] > 0
        ]
        norm = LogNorm(min(scores), max(scores)) if scores else None
        for i, controller in enumerate(controllers):
            ax = axes[i][j]
            img = np.full((len(losses), len(rts)), np.nan)
            for a, loss in enumerate(losses):
                for b, rt in enumerate(rts):
                    c = table.get((controller, task, profile, rt, loss, cfg.duration(task)))
                    if c is None:
                        continue
                    if c["stable"] == c["seeds"] and math.isfinite(c["score"]):
                        img[a, b] = max(c["score"], 1e-12)
                    else:
                        ax.text(b, a, "x", ha="center", va="center", color="red", fontsize=12)
            im = ax.imshow(img, origin="lower", aspect="auto", cmap="viridis", norm=norm)
            if i == len(controllers) - 1:
                fig.colorbar(im, ax=axes[:, j].tolist(), shrink=0.5, pad=0.02)
            ax.set_xticks(range(len(rts)), [f"{r:g}" for r in rts], fontsize=7)
            ax.set_yticks(range(len(losses)), [f"{p:.0%}" for p in losses], fontsize=7)
            if controller == "predictive_pd" and profile in certified:
                ok = [b for b, rt in enumerate(rts) if certified[profile].get(rt)]
                _boundary(ax, ok, len(losses), "Lemma 2", "--")
            if controller == "pd_damping":
                t_star = [0.5 * rt * (1 + (VARYING if profile == "varying" else 0)) for rt in rts]
                ok = [b for b, t in enumerate(t_star)
                      if pd_damping_condition(g.Kp, damping, damping, (t, t)).holds]  # fmt: skip
                _boundary(ax, ok, len(losses), "gain cond.", ":")
            if i == 0:
                ax.set_title(f"{task}, {profile} delay\n({SCORES[task]})", fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{controller}\nloss", fontsize=8)
            if i == len(controllers) - 1:
                ax.set_xlabel("round trip (s)", fontsize=8)
    fig.suptitle("Stability regions and scores (x: a seed unstable; darker is better)", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _boundary(ax, ok: Sequence[int], n_losses: int, label: str, style: str) -> None:
    """A white line right of the last round-trip column in ``ok`` (where a condition holds),
    labelled ``label``; nothing when it holds nowhere."""
    if not ok:
        return
    ax.axvline(max(ok) + 0.5, color="white", lw=2, ls=style)
    ax.text(max(ok) + 0.45, n_losses - 0.6, label, color="white", fontsize=7, ha="right")


def passivity_record(path: Path, cfg: GridConfig) -> dict[str, float]:
    """Energy of the operator's port, the wall's port and the network (couplings and
    channel) over one contact run per controller (case 1.2, seed 0, round trip 0.6 s
    time-varying, 20 % loss); returns each controller's minimum network energy (J)."""
    from teleop_gym import metrics
    from teleop_gym.config import TeleopConfig
    from teleop_gym.runner import run_config

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), sharex=True)
    mins = {}
    delay = {"delay": {"type": "sinusoid", "mean": 0.3, "amplitude": VARYING * 0.3}, "loss": 0.2}
    for controller in cfg.controllers:
        config = TeleopConfig.make(
            "case1.2",
            controller=controller,
            delay=delay,
            backend="numpy",
            duration=cfg.duration("contact"),
        )
        s = run_config(config, 0, delay_free_partner=False).series
        t = s["t"]
        g = config.gains
        tau_md = metrics.coupling_torque(s["z_md"], s["tau_op"], g.Mbar_m, g.Bbar_m, config.dt, 1)
        tau_sd = metrics.coupling_torque(s["z_sd"], s["tau_env"], g.Mbar_s, g.Bbar_s, config.dt, -1)
        e_net = metrics.network_energy(
            config.dt, s["z_md"][:, 2:], tau_md, s["z_sd"][:, 2:], tau_sd
        )
        mins[controller] = float(min(0.0, np.min(e_net)))
        axes[0].plot(
            t, metrics.energy(t, metrics.operator_power(s["tau_op"], s["dq_m"])), label=controller
        )
        axes[1].plot(t, metrics.energy(t, metrics.operator_power(s["tau_env"], s["dq_s"])))
        axes[2].plot(t, e_net)
    for ax, title in zip(
        axes,
        (
            "operator port: int tau_op . dq_m",
            "wall port: int tau_env . dq_s",
            "network (couplings + channel): stored energy",
        ),
        strict=True,
    ):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    axes[2].axhline(0.0, color="k", lw=0.8)
    axes[0].set_ylabel("J")
    axes[0].legend(fontsize=7)
    fig.suptitle(
        "Passivity record, case 1.2, round trip 0.6 s time-varying, 20 % loss, seed 0", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return mins


# --- command line --------------------------------------------------------------------------

_MARKERS = ("<!-- grid-leaderboard:start -->", "<!-- grid-leaderboard:end -->")
# the documentation site's page of the grid, which shows the leaderboard between _MARKERS
PAGE = Path(__file__).resolve().parent.parent / "docs" / "grid.md"


def update_readme(page: Path, table: str) -> None:
    """Put the leaderboard between the markers of ``page`` (:data:`PAGE`)."""
    report.update_readme_section(page, _MARKERS, table, "grid-leaderboard")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a 2 x 2 grid of short runs")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--seeds", type=int, default=None, help="operators per cell (>= 2)")
    parser.add_argument("--no-readme", action="store_true", help="leave docs/grid.md alone")
    parser.add_argument(
        "--tables-only",
        action="store_true",
        help="rewrite grid.csv, grid.md, fig_grid.png and the docs/grid.md table from "
        "the --out folder's grid_runs.csv, without running",
    )
    args = parser.parse_args(argv)
    cfg = QUICK if args.quick else GridConfig()
    if args.seeds is not None:
        if args.seeds < 2:
            parser.error(f"--seeds must be >= 2 (a confidence interval), got {args.seeds}")
        cfg = replace(cfg, seeds=args.seeds)
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    args.out.mkdir(parents=True, exist_ok=True)
    # PD + damping past its gain condition is part of the grid (the heat map draws where it
    # holds): its warning would print once per run, in the workers too
    os.environ["PYTHONWARNINGS"] = "ignore:PD + damping gain condition"
    warnings.filterwarnings("ignore", message="PD \\+ damping gain condition")
    start = time.perf_counter()
    if args.tables_only:
        rows, failed = load_runs(args.out / "grid_runs.csv"), []
    else:
        rows, failed = run(cfg, args.workers)
    runs_s = time.perf_counter() - start
    for f in failed:
        print(f"FAILED {f}", file=sys.stderr)
    if not args.tables_only:
        report.write_csv(args.out / "grid_runs.csv", rows, RUN_COLUMNS)
    report.write_csv(args.out / "grid.csv", cell_table(rows), CELL_COLUMNS)
    board = leaderboard(rows)
    table = leaderboard_markdown(board, cfg)
    (args.out / "grid.md").write_text(table)
    certified = certified_round_trips(cfg)
    heatmaps(args.out / "fig_grid.png", rows, cfg, certified)
    if args.tables_only:
        print(table)
        if not args.quick and not args.no_readme and args.out == RESULTS:
            update_readme(PAGE, table)
        return 0
    mins = passivity_record(args.out / "fig_passivity.png", cfg)
    report.write_json(
        args.out / "grid.json",
        {
            "runs": len(rows),
            "failed": len(failed),
            "runs_wall_s": round(runs_s, 1),
            "total_wall_s": round(time.perf_counter() - start, 1),
            "workers": args.workers,
            "config": {
                "round_trips_s": cfg.round_trips,
                "losses": cfg.losses,
                "profiles": cfg.profiles,
                "seeds": cfg.seeds,
                "durations_s": dict(cfg.durations),
                "varying_amplitude": VARYING,
                "operator_noise_std": NOISE_STD,
            },
            "lemma2_certified": {
                p: {f"{rt:g}": v for rt, v in c.items()} for p, c in certified.items()
            },
            "passivity_min_network_energy_J": mins,
        },
    )
    print(table)
    print(
        f"{len(rows)} runs in {runs_s:.0f} s ({len(failed)} failed); total "
        f"{time.perf_counter() - start:.0f} s; results in {args.out}"
    )
    if not args.quick and not args.no_readme and args.out == RESULTS:
        update_readme(PAGE, table)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
