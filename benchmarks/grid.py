# The discriminating grid: outcomes, stability boundaries, Z-width, certificates and ranks.
"""A stability-and-performance benchmark of every controller, in the manner of
Rodriguez-Seda, Lee and Spong (2009) and Colgate and Brown (1994); docs/grid.md explains it.

``python -m benchmarks.grid`` runs, on the batched engine (:func:`benchmarks._common.run_plays`),
every protocol to its end (free motion: case 1.1, 35 s; contact: case 1.2, 42 s with approach,
push, retract and release) and classifies every run by its outcome
(:func:`teleop_gym.metrics.outcome`: stable, degraded, oscillating, growing, diverged):

1. **The grid** (:class:`GridConfig`): each row of :data:`ROWS` (predictive PD in its
   paper's ``auto`` mode and in ``max`` mode as two rows, PD, wave variables and the classics of
   docs/design.md section 16) x round trip ``2 T`` 8 ms-1.1 s x constant or time-varying
   ``T (1 + 0.4 sin t)`` x the loss cells of :data:`LOSSES` (none, Gilbert-Elliott bursts
   whose outages last tens to hundreds of ms, a 100 Hz network) x free motion and contact, with
   :attr:`GridConfig.seeds` operators per cell, plus every row's delay-free run (the delay's
   cost is the score minus it, seed by seed).
2. **Stability boundaries** (:data:`SETTINGS`): one knob at a time away from the paper (the
   target damping Bbar down to 3 %, couplings three times stiffer, a position-only coupling,
   a relaxed and a stiff operator, stiffer walls, a delay whose rate is 0.9, long outages, a
   250 Hz network)
   over the one-way delay ladder :data:`LADDER`; per row and setting, the largest delay it
   survives (no seed diverged, growing or oscillating at it or at any shorter delay).
3. **Z-width**: per row and delay, the stiffest wall of :data:`WALLS` it renders without a
   failure (the wall settings of 2.).
4. **Certificates**: per delay cell, whether Lemma 2 holds at its ``(T*, T+)`` and what that
   covers (:data:`COVERS`): the prediction error converges, and ``X`` stays bounded for
   *bounded exogenous* operator and environment torques (Assumption 3). The scripted operator
   (a spring-damper) and the wall (a spring) close loops that the lemma does not cover, and
   loss stretches the delay past ``T*``: a lossy cell is "not covered".

Outputs in ``benchmarks/results/``: ``grid_runs.csv`` (one row per run, every metric and its
outcome), ``grid.csv`` (per cell: outcome counts, score and delay's cost with 95 % intervals),
``grid_boundaries.csv``, ``grid_zwidth.csv``, ``grid_certificates.csv``, ``grid.md`` (the
leaderboard, with bootstrap intervals on the mean rank), ``grid.json`` (timing, config,
findings), ``fig_grid.png`` (outcome maps), ``fig_boundaries.png``, ``fig_mechanism.png`` (one
certified run of predictive PD that diverges, its energy, prediction error and torques) and
``fig_passivity.png``.

Bring your own controller: :func:`evaluate` runs a user's ``Controller`` (or factory) over
the grid's cells, :func:`leaderboard` ranks it with the built-ins' rows of ``grid_runs.csv``.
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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym import checks
from teleop_gym.control import Controller, common_tuning, coupling_stiffness
from teleop_gym.metrics import OUTCOME_KEYS, OUTCOMES, SUMMARY_KEYS, outcome

from . import report
from ._common import NOISE_STD, Play, default_workers, failures, pyplot, run_plays
from .stats import interval

RESULTS = Path(__file__).resolve().parent / "results"
TASKS = {"free": "case1.1", "contact": "case1.2"}
SCORES = {"free": "rms_position_error_free", "contact": "rms_force_error_contact"}
PROFILES = ("constant", "varying")
VARYING = 0.4  # amplitude of the time-varying delay, relative to its mean
# Each row of the grid: (controller, predictive PD's compensation mode). ``auto`` is the
# paper's mode ('measured' on a symmetric channel) and switches to ``max`` as soon as the
# channel is asymmetric, which any loss makes it: the ``max`` row separates the mode from the
# loss.
ROWS = {
    "predictive_pd": ("predictive_pd", "auto"),
    "predictive_pd_max": ("predictive_pd", "max"),
    "pd": ("pd", "auto"),
    "wave": ("wave", "auto"),
    "pd_damping": ("pd_damping", "auto"),
    "tdpa": ("tdpa", "auto"),
    "smith": ("smith", "auto"),
    "wave_matched": ("wave_matched", "auto"),
}
GRID_CONTROLLERS = tuple(ROWS)
# The common tuning rule (teleop_gym.control.common_tuning): every scheme's coupling gives the
# operator the same delay-free static stiffness, eq (40)'s Kp. A row whose scheme the rule
# changes (the wave schemes: b) gets a row '<row>_common' over the grid's cells; the others
# meet the rule with the paper's gains, so their paper row is their common row (COMMON_ROWS).
TUNED_ROWS = {f"{r}_common": r for r, (c, _) in ROWS.items() if common_tuning(c)}
COMMON_ROWS = tuple(f"{r}_common" if f"{r}_common" in TUNED_ROWS else r for r in ROWS)
ALL_ROWS = (*GRID_CONTROLLERS, *TUNED_ROWS)
RULE_TOLERANCE = 0.1  # relative: a row meets the rule if its felt stiffness is within 10 %
PASSIVE = ("wave", "wave_matched", "tdpa", "pd_damping")  # the passivity-based schemes
# Loss cells: name -> Play.loss (gilbert_elliott: long-run rate, mean burst in 1 ms packets;
# packet_rate: one packet in `every` sent).
LOSSES: dict[str, Any] = {
    "none": 0.0,
    "bursts_50ms": ("gilbert_elliott", 0.1, 50.0),
    "outages_200ms": ("gilbert_elliott", 0.2, 200.0),
    "rate_100hz": ("packet_rate", 10),
}
# What each loss cell means in time without data (1 packet per 1 ms tick).
LOSS_MEANING = {
    "none": "every packet arrives",
    "bursts_50ms": "10 % of packets lost, in outages of 50 ms on average (2 per second)",
    "outages_200ms": "20 % of packets lost, in outages of 200 ms on average (1 per second)",
    "outages_500ms": "20 % of packets lost, in outages of 500 ms on average (one per 2.5 s)",
    "rate_100hz": "a 100 Hz network: one packet in 10 sent, each held 10 ms by the receiver",
    "rate_250hz": "a 250 Hz network: one packet in 4 sent, each held 4 ms by the receiver",
}
LADDER = (0.004, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0)  # s, one-way delays of the boundaries
WALLS = (5000.0, 2e4, 1e5, 1e6)  # N/m, wall stiffnesses of the Z-width (5000: the paper's)
FAST_RATE = 0.9  # |dT/dt| of the fast-varying delay setting (Assumption 1 needs < 1)
SURVIVED = ("stable", "degraded")  # the outcomes a boundary counts as surviving


@dataclass(frozen=True)
class Setting:
    """A regime of the stability boundaries: ``knobs`` are :class:`Play` fields away from the
    paper's; ``delay`` ``"constant"`` (``T``) or ``"fast"`` (a triangle between 0 and ``2 T``
    with slope ``+-FAST_RATE``); ``loss`` a :data:`LOSSES`-style spec; ``tasks`` where it
    runs."""

    name: str
    meaning: str
    knobs: tuple[tuple[str, Any], ...] = ()
    delay: str = "constant"
    loss: Any = 0.0
    tasks: tuple[str, ...] = ("contact",)


SETTINGS = (
    Setting("paper", "the paper's gains (eq 40), operator and 5000 N/m wall", (),
            tasks=("free", "contact")),
    Setting("bbar_0.3", "target damping Bbar x 0.3", (("bbar", 0.3),)),
    Setting("bbar_0.1", "target damping Bbar x 0.1", (("bbar", 0.1),), tasks=("free", "contact")),
    Setting("bbar_0.03", "target damping Bbar x 0.03 (nearly undamped impedance layer)",
            (("bbar", 0.03),)),
    Setting("coupling_x3", "coupling gains Kp, Kd x 3", (("coupling", 3.0),)),
    Setting("p_coupling", "Kd x 0.01: a position-only (P) coupling", (("kd", 0.01),)),
    Setting("operator_x0.25", "operator stiffness x 0.25 (a relaxed grip)",
            (("operator_stiffness", 0.25),), tasks=("free", "contact")),
    Setting("operator_x4", "operator stiffness x 4 (a stiff grip)",
            (("operator_stiffness", 4.0),), tasks=("free", "contact")),
    Setting("wall_2e4", "wall 2e4 N/m", (("wall_stiffness", 2e4),)),
    Setting("wall_1e5", "wall 1e5 N/m", (("wall_stiffness", 1e5),)),
    Setting("wall_1e6", "wall 1e6 N/m", (("wall_stiffness", 1e6),)),
    Setting("fast_delay", f"T(t) a triangle 0-2T, |dT/dt| = {FAST_RATE} (T+ near 1)",
            delay="fast"),
    Setting("outages_500ms", LOSS_MEANING["outages_500ms"],
            loss=("gilbert_elliott", 0.2, 500.0)),
    Setting("rate_250hz", LOSS_MEANING["rate_250hz"], loss=("packet_rate", 4)),
)  # fmt: skip
SETTING_NAMES = tuple(s.name for s in SETTINGS)
WALL_SETTINGS = {5000.0: "paper", 2e4: "wall_2e4", 1e5: "wall_1e5", 1e6: "wall_1e6"}

RUN_COLUMNS = (
    "part",
    "controller",
    "task",
    "setting",
    "profile",
    "round_trip_s",
    "loss",
    "seed",
    "duration_s",
    "outcome",
    *SUMMARY_KEYS,
    *OUTCOME_KEYS,
    "lemma2_certified",
)
CELL_KEYS = ("part", "controller", "task", "setting", "profile", "round_trip_s", "loss")


@dataclass(frozen=True)
class GridConfig:
    """What ``python -m benchmarks.grid`` runs. ``boundaries``: run the stability-boundary
    settings (:data:`SETTINGS`) over ``ladder`` with ``boundary_seeds`` operators each."""

    round_trips: tuple[float, ...] = (0.008, 0.2, 0.4, 0.6, 0.8, 1.1)  # s, 2 T
    losses: tuple[str, ...] = tuple(LOSSES)
    profiles: tuple[str, ...] = PROFILES
    tasks: tuple[str, ...] = ("free", "contact")
    seeds: int = 4
    controllers: tuple[str, ...] = GRID_CONTROLLERS
    settings: tuple[str, ...] = SETTING_NAMES
    ladder: tuple[float, ...] = LADDER
    boundary_seeds: int = 2
    durations: tuple[tuple[str, float], ...] = field(default=())  # s; () the whole protocols
    # the common tuning rule's rows (TUNED_ROWS) and the loss cells they run (every grid cell
    # of those losses, with the rows' delay-free runs; no boundaries)
    tuned: tuple[str, ...] = tuple(TUNED_ROWS)
    tuned_losses: tuple[str, ...] = tuple(LOSSES)

    def __post_init__(self) -> None:
        for rt in self.round_trips:
            checks.positive("round trip", rt, "s")
        for t in self.ladder:
            checks.positive("ladder delay", t, "s")
        for p in (*self.losses, *self.tuned_losses):
            checks.choice("loss", p, tuple(LOSSES))
        for r in self.tuned:
            checks.choice("tuned row", r, tuple(TUNED_ROWS))
        for p in self.profiles:
            checks.choice("profile", p, PROFILES)
        for t in self.tasks:
            checks.choice("task", t, tuple(TASKS))
        for c in self.controllers:
            checks.choice("controller", c, GRID_CONTROLLERS)
        for s in self.settings:
            checks.choice("setting", s, SETTING_NAMES)
        for name, n in (("seeds", self.seeds), ("boundary_seeds", self.boundary_seeds)):
            if not isinstance(n, int) or n < 2:
                raise ValueError(f"{name} must be an int >= 2 (a confidence interval), got {n!r}")
        for task, d in self.durations:
            checks.choice("task", task, tuple(TASKS))
            checks.positive("duration", d, "s")

    def duration(self, task: str) -> float | None:
        """The simulated length of ``task`` (s); None: the scenario's whole protocol."""
        return dict(self.durations).get(task)


QUICK = GridConfig(
    round_trips=(0.2, 1.1),
    losses=("none", "outages_200ms"),
    profiles=("constant",),
    seeds=2,
    controllers=("predictive_pd", "predictive_pd_max", "pd", "wave"),
    settings=("paper", "bbar_0.1", "wall_1e5"),
    ladder=(0.1, 0.55),
    tuned=("wave_common",),
    tuned_losses=("none",),
)


def delay_spec(profile: str, round_trip: float) -> Any:
    """The one-way delay of a cell: ``T = round_trip / 2``, constant or ``T (1 + 0.4 sin t)``."""
    t = 0.5 * float(round_trip)
    return t if profile == "constant" else (t, VARYING * t)


def ladder_delay(setting: Setting, t: float) -> Any:
    """The delay of a boundary cell at one-way ``t`` (s): ``t``, or the fast triangle."""
    return t if setting.delay == "constant" else ("triangle", 0.0, 2.0 * t, FAST_RATE)


def cells(cfg: GridConfig) -> list[tuple[str, str, float, str]]:
    """The grid's cells: (task, profile, round trip, loss)."""
    return [
        (task, profile, rt, loss)
        for task in cfg.tasks
        for profile in cfg.profiles
        for rt in cfg.round_trips
        for loss in cfg.losses
    ]


def _play(row: str, task: str, seed: int, delay: Any, loss: Any, cfg: GridConfig,
          knobs=()) -> Play:  # fmt: skip
    tuning = "common" if row in TUNED_ROWS else "paper"
    controller, compensation = ROWS[TUNED_ROWS.get(row, row)]
    return replace(
        Play(TASKS[task], controller, seed, delay, 1.0, "numpy", cfg.duration(task), NOISE_STD,
             loss, compensation, tuning=tuning),
        **dict(knobs),
    )  # fmt: skip


def plays(cfg: GridConfig, controller: str) -> list[tuple[tuple, Play]]:
    """``(key, play)`` of one row over the grid, its delay-free cells and the boundary
    settings; ``key`` is :data:`CELL_KEYS` + (seed,). A common tuning row
    (:data:`TUNED_ROWS`): the grid's cells of ``cfg.tuned_losses`` and its delay-free runs."""
    tuned = controller in TUNED_ROWS
    out = []
    for task, profile, rt, loss in cells(cfg):
        if tuned and loss not in cfg.tuned_losses:
            continue
        for seed in range(cfg.seeds):
            p = _play(controller, task, seed, delay_spec(profile, rt), LOSSES[loss], cfg)
            out.append((("grid", controller, task, "paper", profile, rt, loss, seed), p))
    for task in cfg.tasks:
        for seed in range(cfg.seeds):
            p = _play(controller, task, seed, 0.0, 0.0, cfg)
            out.append((("delay_free", controller, task, "paper", "constant", 0.0, "none", seed),
                        p))  # fmt: skip
    for setting in (s for s in SETTINGS if s.name in cfg.settings and not tuned):
        for task in (t for t in setting.tasks if t in cfg.tasks):
            for t in cfg.ladder:
                for seed in range(cfg.boundary_seeds):
                    p = _play(controller, task, seed, ladder_delay(setting, t), setting.loss, cfg,
                              setting.knobs)  # fmt: skip
                    profile = "constant" if setting.delay == "constant" else "fast"
                    loss = "none" if not setting.loss else setting.name
                    key = ("boundary", controller, task, setting.name, profile, 2 * t, loss, seed)
                    out.append((key, p))
    return out


def _row(key: tuple, metrics: dict[str, Any], duration: float) -> dict[str, Any]:
    """A run row: the cell and seed of ``key``, the simulated length ``duration`` (s; the
    protocol's, also for a run that diverged before its end), the outcome and the metrics."""
    row = dict(zip((*CELL_KEYS, "seed"), key, strict=True))
    row["duration_s"] = float(duration)
    row["outcome"] = outcome(metrics, row["task"] == "contact")
    row.update({k: metrics[k] for k in (*SUMMARY_KEYS, *OUTCOME_KEYS, "lemma2_certified")})
    return row


def run(cfg: GridConfig, workers: int, progress: bool = True) -> tuple[list[dict], list]:
    """Every row over the grid and the boundaries: the run rows and the failures."""
    keyed = [kp for c in (*cfg.controllers, *cfg.tuned) for kp in plays(cfg, c)]
    results, _ = run_plays([p for _, p in keyed], workers, progress=progress, series=False)
    from ._common import canonical, play_duration

    rows = [_row(key, results[canonical(p)]["metrics"], play_duration(p)) for key, p in keyed]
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
    """Run a user's controller over the grid's cells (and, with ``cfg.settings``, the
    boundaries); returns its run rows (``grid_runs.csv``'s columns), ready for
    :func:`leaderboard` beside the built-ins' rows (:func:`load_runs`).

    ``controller``: a :class:`~teleop_gym.control.Controller` (copied per run) or a factory
    returning one; ``name`` labels its rows (not a built-in row's name). ``workers > 1`` runs
    in processes, which needs the controller's class importable by module (not defined in
    ``__main__``). Same cells, seeds, operator noise and loss draws as the built-ins::

        from benchmarks import grid
        rows = grid.evaluate(make_controller("pd", gains={"Kd": [8.0, 3.0]}), "pd_kd8", workers=2)
        print(grid.leaderboard_markdown(grid.leaderboard(grid.load_runs() + rows)))
    """
    from teleop_gym.parallel import TaskFailure, run_tasks

    from ._common import play_config, play_duration

    cfg = cfg or GridConfig()
    if not isinstance(name, str) or not name or name in ALL_ROWS:
        raise ValueError(f"name must be a new, non-empty label, actual value: {name!r}")
    if not (isinstance(controller, Controller) or callable(controller)):
        raise ValueError(f"controller must be a Controller or a factory, actual: {controller!r}")
    keyed, tasks = [], []
    for key, p in plays(cfg, "pd"):
        keyed.append((key[0], name, *key[2:]))
        tasks.append((play_config(p, controller), p.seed))
    labels = [" / ".join(map(str, k)) for k in keyed]
    bar = _bar(len(tasks), progress)
    done = run_tasks(_user_play, tasks, labels, workers=workers, progress=bar.update)
    bar.close()
    rows = []
    durations = [play_duration(p) for _, p in plays(cfg, "pd")]
    for key, metrics, duration in zip(keyed, done, durations, strict=True):
        if isinstance(metrics, TaskFailure):
            metrics = {k: math.nan for k in (*SUMMARY_KEYS, *OUTCOME_KEYS, "lemma2_certified")}
            metrics["stable"] = False
        rows.append(_row(key, metrics, duration))
    return rows


def _bar(total: int, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc="grid runs", unit="run", disable=not progress)


_TEXT = ("part", "controller", "task", "setting", "profile", "loss", "outcome")


def load_runs(
    path: Path = RESULTS / "grid_runs.csv", text: tuple[str, ...] = ()
) -> list[dict[str, Any]]:
    """The run rows of a ``grid_runs.csv`` (numbers parsed, booleans as bool); ``text``: more
    columns kept as text (a stage's own, e.g. ``grid_engines``' ``engine``)."""
    text = _TEXT + tuple(text)
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in text:
                    row[k] = v
                elif v in ("True", "False"):
                    row[k] = v == "True"
                elif v == "":
                    row[k] = math.nan
                else:
                    row[k] = float(v) if k != "seed" else int(v)
            rows.append(row)
    return rows


# --- cells ---------------------------------------------------------------------------------


def worst(outcomes: Sequence[str]) -> str:
    """The worst of ``outcomes`` (:data:`~teleop_gym.metrics.OUTCOMES` order)."""
    return max(outcomes, key=OUTCOMES.index)


def _groups(rows: Sequence[dict[str, Any]]) -> dict[tuple, list[dict]]:
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in CELL_KEYS), []).append(r)
    return groups


def _free_scores(rows: Sequence[dict[str, Any]]) -> dict[tuple, float]:
    """``(controller, task, seed) -> score`` of the delay-free runs."""
    return {(r["controller"], r["task"], r["seed"]): r[SCORES[r["task"]]]
            for r in rows if r["part"] == "delay_free"}  # fmt: skip


def cell_table(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per cell: runs, the count of each outcome and the cell's (worst) outcome; the mean
    with 95 % interval of the task's score over the runs that did not diverge (``n_scored``)
    and of the delay's cost (the score minus the same row's delay-free score, seed by seed),
    the network's minimum energy and the static transparency."""
    free = _free_scores(rows)
    out = []
    for key, mine in _groups(rows).items():
        row = dict(zip(CELL_KEYS, key, strict=True))
        row["runs"] = len(mine)
        for o in OUTCOMES:
            row[o] = sum(r["outcome"] == o for r in mine)
        row["outcome"] = worst([r["outcome"] for r in mine])
        metric = SCORES[row["task"]]
        row["score_metric"] = metric
        scored = [r for r in mine if r["outcome"] != "diverged" and math.isfinite(r[metric])]
        row["n_scored"] = len(scored)
        cost = [r[metric] - free.get((r["controller"], r["task"], r["seed"]), math.nan)
                for r in scored]  # fmt: skip
        for name, values in (
            ("score", [r[metric] for r in scored]),
            ("delay_cost", cost),
            ("energy_network_min", [r["energy_network_min"] for r in scored]),
            ("transparency_static", [r["transparency_static"] for r in scored]),
        ):
            finite = [v for v in values if math.isfinite(v)]
            mean, lo, hi, _ = interval(finite) if finite else (math.nan,) * 4
            row.update({name: mean, f"{name}_ci_low": lo, f"{name}_ci_high": hi})
        row["lemma2_certified"] = mine[0]["lemma2_certified"]
        out.append(row)
    return out


CELL_COLUMNS = (
    *CELL_KEYS,
    "runs",
    *OUTCOMES,
    "outcome",
    "score_metric",
    "n_scored",
    "score",
    "score_ci_low",
    "score_ci_high",
    "delay_cost",
    "delay_cost_ci_low",
    "delay_cost_ci_high",
    "energy_network_min",
    "energy_network_min_ci_low",
    "energy_network_min_ci_high",
    "transparency_static",
    "transparency_static_ci_low",
    "transparency_static_ci_high",
    "lemma2_certified",
)


# --- leaderboard with rank intervals -------------------------------------------------------

BOOTSTRAP = 1000  # resamples of the seeds for the rank intervals
FAILED = ("oscillating", "growing", "diverged")  # a cell with one of these ranks last


def _cell_ranks(scores: np.ndarray, failed: np.ndarray) -> np.ndarray:
    """Ranks (1 best) of the rows of one or many cells: ``scores`` (..., rows); a failed row
    ranks after every other, ties share the mean of their ranks."""
    key = np.where(failed | ~np.isfinite(scores), np.inf, scores)
    less = (key[..., None, :] < key[..., :, None]).sum(-1)
    equal = (key[..., None, :] == key[..., :, None]).sum(-1)
    return less + 1 + (equal - 1) / 2


def leaderboard(rows: Sequence[dict[str, Any]], resamples: int = BOOTSTRAP,
                seed: int = 0) -> list[dict[str, Any]]:  # fmt: skip
    """Per task, each row's mean rank over the grid's cells that every row ran (1 is best;
    ranked by the cell's mean score; a cell where a seed oscillated, grew or diverged ranks
    last, tied), with a 95 % bootstrap interval: the seeds of every cell are resampled
    together (paired across rows, ``resamples`` times, from ``seed``) and the ranks
    recomputed. ``place`` is 1 + the rows whose interval lies wholly below this row's: rows
    whose intervals overlap share it. Also per row: cells, cells per outcome, the median score
    and median delay's cost over the cells it did not fail. A task whose rows share no cell is a
    ``ValueError``."""
    grid_rows = [r for r in rows if r["part"] == "grid"]
    free = _free_scores(rows)
    rng = np.random.default_rng(seed)
    out = []
    for task in TASKS:
        mine = [r for r in grid_rows if r["task"] == task]
        if not mine:
            continue
        controllers = sorted({r["controller"] for r in mine})
        by_cell: dict[tuple, dict[str, list]] = {}
        for r in mine:
            cell = (r["profile"], r["round_trip_s"], r["loss"])
            by_cell.setdefault(cell, {}).setdefault(r["controller"], []).append(r)
        shared = {k: v for k, v in by_cell.items() if len(v) == len(controllers)}
        if not shared:
            raise ValueError(
                f"the {task} rows of {controllers} share no cell (delay kind, round trip and "
                "loss): run them on the same GridConfig"
            )
        seeds = sorted({r["seed"] for v in shared.values() for runs in v.values() for r in runs})
        metric = SCORES[task]
        # (cells, rows, seeds) arrays of score and failure, NaN / True where a seed is missing
        score = np.full((len(shared), len(controllers), len(seeds)), np.nan)
        fail = np.ones_like(score, dtype=bool)
        for i, v in enumerate(shared.values()):
            for j, c in enumerate(controllers):
                for r in v[c]:
                    k = seeds.index(r["seed"])
                    score[i, j, k] = r[metric]
                    fail[i, j, k] = r["outcome"] in FAILED
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a cell with no finite score
            ranks = _cell_ranks(np.nanmean(score, -1), fail.any(-1)).mean(0)
            pick = rng.integers(0, len(seeds), size=(resamples, len(seeds)))
            s_b, f_b = score[:, :, pick], fail[:, :, pick]  # (cells, rows, B, seeds)
            boot = _cell_ranks(np.nanmean(s_b, -1).transpose(2, 0, 1),
                               f_b.any(-1).transpose(2, 0, 1)).mean(1)  # (B, rows)  # fmt: skip
        lo, hi = np.percentile(boot, 2.5, axis=0), np.percentile(boot, 97.5, axis=0)
        for j, c in enumerate(controllers):
            ok = [v[c] for v in shared.values() if not any(r["outcome"] in FAILED for r in v[c])]
            # per cell the mean over the runs with a score (a run that never touched the wall
            # has none), then the median over the cells that have one
            scores = _finite_means([[r[metric] for r in runs] for runs in ok])
            costs = _finite_means([[r[metric] - free.get((c, task, r["seed"]), math.nan)
                                    for r in runs] for runs in ok])  # fmt: skip
            counts = {o: sum(worst([r["outcome"] for r in v[c]]) == o for v in shared.values())
                      for o in OUTCOMES}  # fmt: skip
            out.append({"task": task, "controller": c, "mean_rank": float(ranks[j]),
                        "rank_ci_low": float(lo[j]), "rank_ci_high": float(hi[j]),
                        "place": 1 + int(np.sum(hi < lo[j])), "cells": len(shared),
                        "seeds": len(seeds), **counts,
                        "median_score": float(np.median(scores)) if scores else math.nan,
                        "median_delay_cost": float(np.median(costs)) if costs else math.nan,
                        "score_metric": metric})  # fmt: skip
    out.sort(key=lambda r: (list(TASKS).index(r["task"]), r["mean_rank"], r["controller"]))
    return out


def _finite_means(groups: Sequence[Sequence[float]]) -> list[float]:
    """The mean of the finite values of each group that has one."""
    out = []
    for values in groups:
        finite = [v for v in values if math.isfinite(v)]
        if finite:
            out.append(float(np.mean(finite)))
    return out


LEADER_COLUMNS = (
    "task",
    "place",
    "controller",
    "mean_rank",
    "rank_ci_low",
    "rank_ci_high",
    "cells",
    "seeds",
    *OUTCOMES,
    "median_score",
    "median_delay_cost",
    "score_metric",
)


def _g(x: float, digits: int = 3) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{digits}g}"


def leaderboard_markdown(board: Sequence[dict[str, Any]], cfg: GridConfig | None = None) -> str:
    cfg = cfg or GridConfig()
    rts = ", ".join(f"{r:g}" for r in cfg.round_trips)
    losses = ", ".join(cfg.losses)
    lines = [
        f"Mean rank over the grid's cells (round trip {rts} s x loss cells {losses} x constant "
        f"and time-varying delay; {cfg.seeds} operators per cell; the whole protocols), with a "
        f"95 % bootstrap interval over the seeds ({BOOTSTRAP} resamples, paired across rows). "
        "A cell where a seed oscillated, grew or diverged ranks last; rows whose intervals "
        "overlap share a place. Outcome columns count cells by their worst run. Free motion is "
        "scored by `rms_position_error_free` (rad), contact by `rms_force_error_contact` "
        "(N m); the delay's cost is the score minus the same scheme's delay-free score. "
        "Generated by `python -m benchmarks.grid` from `benchmarks/results/grid_runs.csv`.",
        "",
        *_board_table(board),
    ]
    return "\n".join(lines) + "\n"


def _board_table(board: list[dict]) -> list[str]:
    """A leaderboard's markdown table: its header and a line per row."""
    lines = [
        "| task | place | controller | mean rank [95 % CI] | cells | stable | degraded | "
        "oscillating | growing | diverged | median score | median delay's cost |",
        "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in board:
        lines.append(
            f"| {r['task']} | {r['place']} | `{r['controller']}` | {r['mean_rank']:.2f} "
            f"[{r['rank_ci_low']:.2f}, {r['rank_ci_high']:.2f}] | {r['cells']} | "
            + " | ".join(str(r[o]) for o in OUTCOMES)
            + f" | {_g(r['median_score'])} | {_g(r['median_delay_cost'])} |"
        )
    return lines


# --- the common tuning rule ----------------------------------------------------------------


def _rule_parameters(row: str) -> dict[str, Any]:
    """The scheme parameters a row runs with (:func:`~teleop_gym.control.common_tuning`'s for
    a common row; {}: the gains of eq (40) and the scheme's published parameters)."""
    if row not in TUNED_ROWS:
        return {}
    rule = common_tuning(ROWS[TUNED_ROWS[row]][0])
    return dict(rule.get("wave") or rule.get("options") or {})


def _published(scheme: str) -> dict[str, Any]:
    """A scheme's own published parameters beside eq (40)'s gains (the paper rows')."""
    from teleop_gym.control import WAVE_DEFAULTS, Gains
    from teleop_gym.control.classics import DEFAULT_DAMPING

    return {"wave": dict(WAVE_DEFAULTS), "wave_matched": {"b": tuple(np.diag(Gains().Bbar_m))},
            "pd_damping": {"damping": DEFAULT_DAMPING}}.get(scheme, {})  # fmt: skip


def tuning_table(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rule checked on the grid's own delay-free runs: per row, its scheme, tuning and
    parameters, the delay-free static coupling stiffness the rule computes
    (:func:`~teleop_gym.control.coupling_stiffness`, N m/rad per joint), the stiffness the
    operator felt in the delay-free contact runs (``felt_stiffness``, N/m, mean with 95 %
    interval over the seeds), its ratio to predictive PD's (the rule's reference: eq (40)'s
    ``Kp``), whether that ratio is within :data:`RULE_TOLERANCE` of 1, and the delay-free
    scores of both tasks."""
    free = [r for r in rows if r["part"] == "delay_free"]
    felt = {}
    for r in free:
        if r["task"] == "contact" and math.isfinite(r["felt_stiffness"]):
            felt.setdefault(r["controller"], []).append(r["felt_stiffness"])
    if "predictive_pd" not in felt:
        return []
    target = float(np.mean(felt["predictive_pd"]))
    out = []
    for row in (c for c in ALL_ROWS if c in felt):
        scheme = ROWS[TUNED_ROWS.get(row, row)][0]
        params = _rule_parameters(row)
        k = coupling_stiffness(scheme, **params)
        mean, lo, hi, _ = interval(felt[row])
        scores = {task: [r[SCORES[task]] for r in free if r["controller"] == row
                         and r["task"] == task] for task in TASKS}  # fmt: skip
        shown = params or _published(scheme)
        out.append({
            "row": row, "scheme": scheme, "tuning": "common" if row in TUNED_ROWS else "paper",
            "parameters": "; ".join(f"{n} = {' '.join(f'{v:g}' for v in vals)}"
                                    for n, vals in shown.items()) or "eq (40)",
            "coupling_stiffness_1": float(k[0]), "coupling_stiffness_2": float(k[1]),
            "n": len(felt[row]), "felt_stiffness": mean, "felt_stiffness_ci_low": lo,
            "felt_stiffness_ci_high": hi, "felt_ratio": mean / target,
            "meets_rule": bool(abs(mean / target - 1.0) <= RULE_TOLERANCE),
            "delay_free_free_score": float(np.mean(scores["free"])),
            "delay_free_contact_score": float(np.mean(scores["contact"])),
        })  # fmt: skip
    return out


TUNING_COLUMNS = ("row", "scheme", "tuning", "parameters", "coupling_stiffness_1",
                  "coupling_stiffness_2", "n", "felt_stiffness", "felt_stiffness_ci_low",
                  "felt_stiffness_ci_high", "felt_ratio", "meets_rule", "delay_free_free_score",
                  "delay_free_contact_score")  # fmt: skip


def common_markdown(board: Sequence[dict[str, Any]], table: Sequence[dict[str, Any]],
                    cfg: GridConfig | None = None) -> str:  # fmt: skip
    """The common tuning section of docs/grid.md: the rule checked on the delay-free runs and
    the leaderboard of :data:`COMMON_ROWS`."""
    cfg = cfg or GridConfig()
    lines = [
        "Generated by `python -m benchmarks.grid` from `benchmarks/results/grid_runs.csv`.",
        "",
        "**The rule, checked** (delay-free contact runs, case 1.2, "
        f"{table[0]['n'] if table else 0} operators per row): `coupling` is the delay-free "
        "static stiffness the rule computes per joint (N m/rad), `felt` the stiffness the "
        "operator felt at the master against the 5000 N/m wall (N/m, mean [95 % CI]), `ratio` "
        f"felt over predictive PD's; the rule holds within {RULE_TOLERANCE:.0%} where it says "
        "yes. Delay-free scores: free motion `rms_position_error_free` (rad), contact "
        "`rms_force_error_contact` (N m).",
        "",
        "| row | tuning | parameters | coupling (N m/rad) | felt (N/m) | ratio | holds | "
        "delay-free free | delay-free contact |",
        "|---|---|---|---|---|---:|---|---:|---:|",
    ]
    for t in table:
        lines.append(
            f"| `{t['row']}` | {t['tuning']} | {t['parameters']} | "
            f"{t['coupling_stiffness_1']:.4g}, {t['coupling_stiffness_2']:.4g} | "
            f"{t['felt_stiffness']:.4g} [{t['felt_stiffness_ci_low']:.4g}, "
            f"{t['felt_stiffness_ci_high']:.4g}] | {t['felt_ratio']:.3f} | "
            f"{'yes' if t['meets_rule'] else '**no**'} | {_g(t['delay_free_free_score'])} | "
            f"{_g(t['delay_free_contact_score'])} |"
        )
    losses = ", ".join(cfg.tuned_losses)
    rts = ", ".join(f"{r:g}" for r in cfg.round_trips)
    names = ", ".join(f"`{r}`" for r in COMMON_ROWS)
    lines += [
        "",
        f"**Leaderboard under the common rule**: the rows {names} "
        f"over the cells the common rows ran (round trip {rts} s x loss cells "
        f"{losses} x constant and time-varying delay; {cfg.seeds} operators per cell), ranked "
        "as the leaderboard above (mean rank, 95 % bootstrap interval over the seeds, places "
        "shared where intervals overlap).",
        "",
        *_board_table(board),
    ]
    return "\n".join(lines) + "\n"


# --- boundaries, Z-width, certificates -----------------------------------------------------


def boundaries(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (task, setting, row): ``survives_s``, the largest one-way delay of the ladder
    such that at it and at every shorter one no seed oscillated, grew or diverged (0: not even
    the shortest); ``stable_s`` the same with every seed stable; ``fails_with`` the worst
    outcome at the first delay past ``survives_s`` ("" if none)."""
    table: dict[tuple, dict[float, str]] = {}
    for key, mine in _groups([r for r in rows if r["part"] == "boundary"]).items():
        _, controller, task, setting, _, rt, _ = key
        table.setdefault((task, setting, controller), {})[0.5 * rt] = worst(
            [r["outcome"] for r in mine]
        )
    out = []
    for (task, setting, controller), by_t in table.items():
        ladder = sorted(by_t)
        row = {"task": task, "setting": setting, "controller": controller,
               "ladder_s": " ".join(f"{t:g}" for t in ladder)}  # fmt: skip
        for name, ok in (("survives_s", SURVIVED), ("stable_s", ("stable",))):
            reached = 0.0
            for t in ladder:
                if by_t[t] not in ok:
                    break
                reached = t
            row[name] = reached
        past = [t for t in ladder if t > row["survives_s"]]
        row["fails_with"] = by_t[past[0]] if past else ""
        row["outcomes"] = " ".join(by_t[t] for t in ladder)
        out.append(row)
    order = {s: i for i, s in enumerate(SETTING_NAMES)}
    out.sort(
        key=lambda r: (
            list(TASKS).index(r["task"]),
            order[r["setting"]],
            GRID_CONTROLLERS.index(r["controller"]) if r["controller"] in GRID_CONTROLLERS else 99,
            r["controller"],
        )
    )
    return out  # fmt: skip


BOUNDARY_COLUMNS = ("task", "setting", "controller", "survives_s", "stable_s", "fails_with",
                    "ladder_s", "outcomes")  # fmt: skip


def zwidth(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (row, one-way delay): ``max_wall_N_per_m``, the stiffest wall of :data:`WALLS`
    rendered without a failure (no seed oscillated, grew or diverged) at that delay, with every
    softer wall also passed (0: not even the paper's 5000 N/m); from the wall settings."""
    cellwise: dict[tuple, str] = {}
    for key, mine in _groups([r for r in rows if r["part"] == "boundary"
                              and r["task"] == "contact"]).items():  # fmt: skip
        _, controller, _, setting, _, rt, _ = key
        cellwise[(controller, setting, 0.5 * rt)] = worst([r["outcome"] for r in mine])
    out = []
    controllers = sorted({k[0] for k in cellwise}, key=lambda c: GRID_CONTROLLERS.index(c)
                         if c in GRID_CONTROLLERS else 99)  # fmt: skip
    delays = sorted({k[2] for k in cellwise})
    for c in controllers:
        for t in delays:
            walls = [k for k in WALLS if (c, WALL_SETTINGS[k], t) in cellwise]
            if len(walls) < 2:
                continue
            best = 0.0
            for k in walls:
                if cellwise[(c, WALL_SETTINGS[k], t)] not in SURVIVED:
                    break
                best = k
            out.append({"controller": c, "one_way_delay_s": t, "max_wall_N_per_m": best,
                        "walls_tested": " ".join(f"{k:g}" for k in walls)})  # fmt: skip
    return out


ZWIDTH_COLUMNS = ("controller", "one_way_delay_s", "max_wall_N_per_m", "walls_tested")

COVERS = {
    True: "prediction error converges; X bounded for bounded exogenous torques (Assumption 3)",
    False: "not certified: Lemma 2's LMI has no solution at these bounds",
    None: "not computed (cvxpy not installed)",
    "loss": "not covered: loss stretches the delay past T* and makes dT/dt = 1 while packets "
    "are missing (Assumption 1)",
}


def certificate_table(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per delay cell of predictive PD's runs (grid and boundaries): its ``(T*, T+)``, whether
    Lemma 2 holds there, what that covers, and the outcomes predictive PD actually had (free
    motion and contact, the worst over seeds), which the certificate does not predict: the
    scripted operator and the wall close loops outside Assumption 3."""
    from teleop_gym.channel import make_channel

    cells_: dict[tuple, dict] = {}
    for key, mine in _groups([r for r in rows if r["controller"] == "predictive_pd"
                              and r["part"] != "delay_free"]).items():  # fmt: skip
        part, _, task, setting, profile, rt, loss = key
        if setting not in ("paper", "fast_delay", "outages_500ms"):
            continue
        cell = cells_.setdefault(
            (profile, rt, loss),
            {"free": "", "contact": "", "certified": mine[0]["lemma2_certified"]},
        )
        cell[task] = worst([r["outcome"] for r in mine] + ([cell[task]] if cell[task] else []))
    out = []
    for (profile, rt, loss), cell in sorted(
        cells_.items(),
        key=lambda kv: (
            PROFILES.index(kv[0][0]) if kv[0][0] in PROFILES else 9,
            kv[0][1],
            kv[0][2],
        ),
    ):
        t = 0.5 * rt
        spec = (delay_spec(profile, rt) if profile in PROFILES
                else ("triangle", 0.0, 2 * t, FAST_RATE))  # fmt: skip
        play = Play("case1.1", "predictive_pd", 0, spec)
        ch = make_channel(play.delay_spec())
        certified = cell["certified"]
        certified = None if isinstance(certified, float) and math.isnan(certified) else certified
        lossy = loss != "none"
        out.append({"profile": profile, "round_trip_s": rt, "loss": loss,
                    "t_max_s": ch.t_max, "rate_max": max(ch.forward.profile.rate_max,
                                                         ch.backward.profile.rate_max),
                    "lemma2": "n/a" if lossy else certified,
                    "covers": COVERS["loss" if lossy else certified],
                    "outcome_free": cell["free"], "outcome_contact": cell["contact"]})  # fmt: skip
    return out


CERT_COLUMNS = ("profile", "round_trip_s", "loss", "t_max_s", "rate_max", "lemma2", "covers",
                "outcome_free", "outcome_contact")  # fmt: skip


# --- findings ------------------------------------------------------------------------------


def findings(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The verdicts the documentation quotes, computed from the run rows (and recomputed by
    ``tests/test_grid.py`` from the shipped CSV):

    - ``passive_survives``: (task, setting) where a passivity-based scheme (:data:`PASSIVE`)
      survives a longer delay than PD or predictive PD, with both boundaries;
    - ``predictive_best``: grid cells (all seeds stable) where predictive PD (either mode)
      has the best score of every row that did not fail there;
    - ``certified_failures``: delay cells that Lemma 2 certifies where predictive PD
      oscillated, grew or diverged (the certificate is not a closed-loop stability boundary);
    - ``mode_cost``: per task, predictive PD's median score in ``max`` mode over ``auto`` mode
      at 0 loss, and ``loss_cost``: ``max`` mode's median score at each loss over none.

    Over the paper's rows: the common tuning rows (:data:`TUNED_ROWS`) are left out."""
    rows = [r for r in rows if r["controller"] not in TUNED_ROWS]
    bounds = boundaries(rows)
    by = {(b["task"], b["setting"], b["controller"]): b for b in bounds}
    passive = []
    for (task, setting, c), b in by.items():
        if c not in PASSIVE:
            continue
        for ref in ("pd", "predictive_pd"):
            r = by.get((task, setting, ref))
            if r is not None and b["survives_s"] > r["survives_s"]:
                passive.append({"task": task, "setting": setting, "scheme": c,
                                "survives_s": b["survives_s"], "reference": ref,
                                "reference_survives_s": r["survives_s"]})  # fmt: skip
    best = []
    table = [c for c in cell_table(rows) if c["part"] == "grid"]
    by_cell: dict[tuple, list] = {}
    for c in table:
        by_cell.setdefault((c["task"], c["profile"], c["round_trip_s"], c["loss"]), []).append(c)
    for key, cs in by_cell.items():
        ok = [c for c in cs if c["outcome"] not in FAILED and math.isfinite(c["score"])]
        if not ok:
            continue
        top = min(ok, key=lambda c: c["score"])
        if top["controller"].startswith("predictive_pd") and top["outcome"] == "stable":
            runner_up = min((c["score"] for c in ok if not c["controller"].startswith(
                "predictive_pd")), default=math.nan)  # fmt: skip
            best.append({"task": key[0], "profile": key[1], "round_trip_s": key[2],
                         "loss": key[3], "controller": top["controller"],
                         "score": top["score"], "best_other": runner_up})  # fmt: skip
    certified = [
        {k: c[k] for k in ("profile", "round_trip_s", "loss", "outcome_free", "outcome_contact")}
        for c in certificate_table(rows)
        if c["lemma2"] is True and (c["outcome_free"] in FAILED or c["outcome_contact"] in FAILED)
    ]
    mode, loss_cost = {}, {}
    for task in TASKS:

        def med(controller, loss, task=task):
            vals = [c["score"] for c in table if c["task"] == task and c["controller"] ==
                    controller and c["loss"] == loss and math.isfinite(c["score"])]  # fmt: skip
            return float(np.median(vals)) if vals else math.nan

        if any(c["task"] == task for c in table):
            mode[task] = {"auto": med("predictive_pd", "none"),
                          "max": med("predictive_pd_max", "none")}  # fmt: skip
            loss_cost[task] = {loss: med("predictive_pd_max", loss) for loss in LOSSES}
    return {"passive_survives": passive, "predictive_best": best,
            "certified_failures": certified, "mode_cost": mode, "loss_cost": loss_cost}  # fmt: skip


def findings_markdown(found: dict[str, Any], bounds: Sequence[dict[str, Any]]) -> str:
    """The findings section of docs/grid.md: every figure from :func:`findings`."""
    lines = ["Generated by `python -m benchmarks.grid` from `benchmarks/results/grid_runs.csv`.",
             ""]  # fmt: skip
    ps = found["passive_survives"]
    lines.append(
        f"- **Passivity pays where the damping goes** ({len(ps)} setting x scheme x "
        "reference pairs): a passivity-based scheme survives a longer delay than PD or "
        "predictive PD in "
        + (", ".join(sorted({f"{p['setting']} ({p['task']})" for p in ps})) or "no setting")
        + "."
    )
    for p in ps[:12]:
        lines.append(
            f"  - {p['setting']}, {p['task']}: `{p['scheme']}` survives "
            f"{p['survives_s']:g} s one way, `{p['reference']}` "
            f"{p['reference_survives_s']:g} s"
        )
    pb = found["predictive_best"]
    lines.append(
        f"- **Where predictive PD is best**: {len(pb)} grid cells (all seeds stable, "
        "lowest mean score of every row that did not fail)"
        + (
            ": "
            + "; ".join(
                f"{b['task']} {b['profile']} {b['round_trip_s']:g} s "
                f"{b['loss']} (`{b['controller']}` {b['score']:.3g} vs "
                f"{_g(b['best_other'])})"
                for b in pb[:10]
            )
            if pb
            else ": none; the physics here gives it no cell"
        )
        + "."
    )
    cf = found["certified_failures"]
    lines.append(f"- **The certificate is not a stability boundary**: in {len(cf)} delay cells "
                 "that Lemma 2 certifies, predictive PD with the scripted operator or the wall "
                 "oscillates, grows or diverges"
                 + (": " + "; ".join(f"{c['profile']} {c['round_trip_s']:g} s (free: "
                                     f"{c['outcome_free'] or '-'}, contact: "
                                     f"{c['outcome_contact'] or '-'})" for c in cf) if cf else "")
                 + ".")  # fmt: skip
    for task, m in found["mode_cost"].items():
        lc = found["loss_cost"][task]
        lines.append(
            f"- **Mode and loss, {task}** (median over the cells, `{SCORES[task]}`): "
            f"predictive PD `auto` {_g(m['auto'])}, `max` {_g(m['max'])} at no loss; "
            "`max` under " + ", ".join(f"{k} {_g(v)}" for k, v in lc.items()) + "."
        )
    lines += ["", "| task | setting | " + " | ".join(f"`{c}`" for c in GRID_CONTROLLERS) + " |",
              "|---|---|" + "---:|" * len(GRID_CONTROLLERS)]  # fmt: skip
    by = {(b["task"], b["setting"], b["controller"]): b for b in bounds}
    for task in TASKS:
        for s in SETTINGS:
            if not any((task, s.name, c) in by for c in GRID_CONTROLLERS):
                continue
            vals = [by.get((task, s.name, c)) for c in GRID_CONTROLLERS]
            lines.append(f"| {task} | {s.name} | " + " | ".join(
                "-" if b is None else f"{b['survives_s']:g}" for b in vals) + " |")  # fmt: skip
    lines.append("")
    ladder = sorted({float(t) for b in bounds for t in b["ladder_s"].split()})
    lines.append(
        "Largest one-way delay (s) each scheme survives per setting (no seed "
        "oscillating, growing or diverging at it or any shorter delay of the ladder "
        f"{', '.join(f'{t:g}' for t in ladder)} s; 0: not even the shortest)."
    )
    return "\n".join(lines) + "\n"


# --- figures -------------------------------------------------------------------------------

OUTCOME_COLOURS = ("#2ca02c", "#bcbd22", "#ff7f0e", "#d62728", "#5a0d0d")


def heatmaps(path: Path, rows: Sequence[dict[str, Any]], cfg: GridConfig) -> None:
    """Outcome maps: one row per scheme, one column per (task, delay kind); each cell coloured
    by its worst run's outcome with its mean score written in it; on predictive PD's maps the
    cells Lemma 2 certifies are outlined, labelled for what it proves."""
    plt = pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch, Rectangle

    table = {tuple(c[k] for k in CELL_KEYS): c for c in cell_table(rows) if c["part"] == "grid"}
    controllers = [c for c in cfg.controllers if any(r["controller"] == c for r in rows)]
    cols = [(t, p) for t in cfg.tasks for p in cfg.profiles]
    fig, axes = plt.subplots(
        len(controllers),
        len(cols),
        squeeze=False,
        layout="constrained",
        figsize=(3.4 * len(cols) + 0.5, 1.45 * len(controllers) + 1.4),
    )
    rts, losses = list(cfg.round_trips), list(cfg.losses)
    cmap = ListedColormap(OUTCOME_COLOURS)
    norm = BoundaryNorm(np.arange(len(OUTCOMES) + 1) - 0.5, len(OUTCOMES))
    for j, (task, profile) in enumerate(cols):
        for i, controller in enumerate(controllers):
            ax = axes[i][j]
            img = np.full((len(losses), len(rts)), np.nan)
            for a, loss in enumerate(losses):
                for b, rt in enumerate(rts):
                    c = table.get(("grid", controller, task, "paper", profile, rt, loss))
                    if c is None:
                        continue
                    img[a, b] = OUTCOMES.index(c["outcome"])
                    ax.text(
                        b,
                        a,
                        _g(c["score"], 2),
                        ha="center",
                        va="center",
                        fontsize=5.5,
                        color="white" if c["outcome"] in ("growing", "diverged") else "k",
                    )
                    if controller.startswith("predictive_pd") and c["lemma2_certified"] is True \
                            and loss == "none":  # fmt: skip
                        ax.add_patch(Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False, lw=1.4,
                                               ls="--", ec="k"))  # fmt: skip
            ax.imshow(img, origin="lower", aspect="auto", cmap=cmap, norm=norm)
            ax.set_xticks(range(len(rts)), [f"{r:g}" for r in rts], fontsize=6)
            ax.set_yticks(range(len(losses)), [s.replace("_", " ") for s in losses], fontsize=6)
            if i == 0:
                ax.set_title(f"{task}, {profile} delay\n(score: {SCORES[task]})", fontsize=8)
            if j == 0:
                ax.set_ylabel(controller, fontsize=7)
            if i == len(controllers) - 1:
                ax.set_xlabel("round trip (s)", fontsize=7)
    handles = [Patch(color=c, label=o) for c, o in zip(OUTCOME_COLOURS, OUTCOMES, strict=True)]
    handles.append(
        Patch(
            fill=False,
            ls="--",
            ec="k",
            label="Lemma 2 holds: prediction error "
            "bounded for bounded exogenous torques (not closed-loop stability)",
        )
    )
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=7)
    fig.suptitle("Outcome of each cell (worst seed), mean score written in it", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def boundary_figure(path: Path, bounds: Sequence[dict[str, Any]], zw: Sequence[dict]) -> None:
    """Largest surviving delay per scheme and setting (one panel per task), and the Z-width."""
    plt = pyplot()
    tasks = [t for t in TASKS if any(b["task"] == t for b in bounds)]
    fig, axes = plt.subplots(1, len(tasks) + 1, figsize=(6 * len(tasks) + 5, 4.6),
                             layout="constrained", squeeze=False)  # fmt: skip
    by = {(b["task"], b["setting"], b["controller"]): b for b in bounds}
    controllers = [c for c in GRID_CONTROLLERS if any(b["controller"] == c for b in bounds)]
    for ax, task in zip(axes[0], tasks, strict=False):
        settings = [s.name for s in SETTINGS if any((task, s.name, c) in by for c in controllers)]
        img = np.array([[by[(task, s, c)]["survives_s"] if (task, s, c) in by else np.nan
                         for s in settings] for c in controllers])  # fmt: skip
        im = ax.imshow(img, aspect="auto", cmap="viridis", vmin=0, vmax=max(LADDER))
        for a in range(img.shape[0]):
            for b in range(img.shape[1]):
                if math.isfinite(img[a, b]):
                    ax.text(
                        b,
                        a,
                        f"{img[a, b]:g}",
                        ha="center",
                        va="center",
                        fontsize=6,
                        color="w" if img[a, b] < 0.5 * max(LADDER) else "k",
                    )
        ax.set_xticks(range(len(settings)), settings, rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(controllers)), controllers, fontsize=7)
        ax.set_title(f"{task}: largest one-way delay survived (s)", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.7)
    ax = axes[0][-1]
    for c in controllers:
        pts = sorted((z["one_way_delay_s"], z["max_wall_N_per_m"]) for z in zw
                     if z["controller"] == c)  # fmt: skip
        if pts:
            t, k = zip(*pts, strict=True)
            ax.plot(t, [max(v, 1e3) for v in k], marker="o", label=c, lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("one-way delay (s)")
    ax.set_ylabel("stiffest wall rendered without failure (N/m)")
    ax.set_title("Z-width (1e3: not even 5000 N/m)", fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=90)
    plt.close(fig)


MECHANISM = ("case1.2", 0.55)  # predictive PD, constant one-way delay (s), certified by Lemma 2


def mechanism_figure(path: Path) -> dict[str, Any]:
    """One certified run of predictive PD that diverges (case 1.2, constant 0.55 s, seed 1):
    |X|, the prediction error, the torques and the network energy. Returns its figures."""
    from teleop_gym import metrics
    from teleop_gym.config import TeleopConfig
    from teleop_gym.runner import run_config

    plt = pyplot()
    scenario, t = MECHANISM
    config = TeleopConfig.make(scenario, controller="predictive_pd", delay=t, backend="numpy",
                               operator_kwargs={"noise_std": NOISE_STD})  # fmt: skip
    res = run_config(config, 1, delay_free_partner=False)
    s = res.series
    keep = np.isfinite(s["q_s"]).all(axis=1)
    s = {k: np.asarray(v)[keep] for k, v in s.items() if np.ndim(v) and len(v) == len(keep)}
    tt = s["t"]
    X = np.linalg.norm(np.column_stack([s["dq_m"], s["dq_s"], s["q_m"] - s["q_s"]]), axis=1)
    z = np.concatenate([s["z_md"], s["z_sd"]], axis=1)
    pred = np.linalg.norm(s["zhat"] - z, axis=1)
    g = config.gains
    tau_md = metrics.coupling_torque(s["z_md"], s["tau_op"], g.Mbar_m, g.Bbar_m, config.dt, 1)
    tau_sd = metrics.coupling_torque(s["z_sd"], s["tau_env"], g.Mbar_s, g.Bbar_s, config.dt, -1)
    e_net = metrics.network_energy(config.dt, s["z_md"][:, 2:], tau_md, s["z_sd"][:, 2:], tau_sd)
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True, layout="constrained")
    axes[0].semilogy(tt, X)
    axes[0].set_ylabel("|X|")
    axes[1].semilogy(tt, np.maximum(pred, 1e-12))
    axes[1].set_ylabel("|zhat - z|")
    axes[2].plot(tt, s["tau_op"][:, 1], label="tau_op,2")
    axes[2].plot(tt, s["tau_env"][:, 1], label="tau_env,2")
    axes[2].set_ylabel("N m")
    axes[2].legend(fontsize=7)
    axes[3].plot(tt, e_net)
    axes[3].set_ylabel("network energy (J)")
    axes[3].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    m = res.metrics
    fig.suptitle(
        f"predictive PD, {scenario}, constant {t:g} s one way, seed 1: Lemma 2 "
        f"certified = {m['lemma2_certified']}, outcome {outcome(m, True)}",
        fontsize=9,
    )
    fig.savefig(path, dpi=85)
    plt.close(fig)
    first = float(tt[np.argmax(X > 1.0)]) if (X > 1.0).any() else math.nan
    return {"scenario": scenario, "one_way_delay_s": t, "seed": 1,
            "lemma2_certified": m["lemma2_certified"], "outcome": outcome(m, True),
            "max_abs_X": m["max_abs_X"], "first_X_above_1_s": first,
            "max_prediction_error": float(np.max(pred)),
            "min_network_energy_J": float(np.min(e_net)) if e_net.size else math.nan}  # fmt: skip


def passivity_record(path: Path, cfg: GridConfig) -> dict[str, float]:
    """Energy of the operator's port, the wall's port and the network (couplings and
    channel) over one contact run per row (case 1.2, seed 0, round trip 0.6 s time-varying,
    outages of 200 ms); returns each row's minimum network energy (J)."""
    from teleop_gym import metrics
    from teleop_gym.runner import run_config

    from ._common import play_config

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), sharex=True)
    mins = {}
    for row in cfg.controllers:
        p = _play(row, "contact", 0, delay_spec("varying", 0.6), LOSSES["outages_200ms"], cfg)
        config = play_config(replace(p, noise_std=0.0))
        s = run_config(config, 0, delay_free_partner=False).series
        keep = np.isfinite(s["q_s"]).all(axis=1)  # a diverged run: up to its failure
        s = {k: np.asarray(v)[keep] for k, v in s.items() if np.ndim(v) and len(v) == len(keep)}
        t = s["t"]
        g = config.gains
        tau_md = metrics.coupling_torque(s["z_md"], s["tau_op"], g.Mbar_m, g.Bbar_m, config.dt, 1)
        tau_sd = metrics.coupling_torque(s["z_sd"], s["tau_env"], g.Mbar_s, g.Bbar_s, config.dt, -1)
        e_net = metrics.network_energy(
            config.dt, s["z_md"][:, 2:], tau_md, s["z_sd"][:, 2:], tau_sd
        )
        finite = e_net[np.isfinite(e_net)]
        mins[row] = float(min(0.0, np.min(finite))) if finite.size else math.nan
        axes[0].plot(t, metrics.energy(t, metrics.operator_power(s["tau_op"], s["dq_m"])),
                     label=row)  # fmt: skip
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
    fig.suptitle("Passivity record, case 1.2, round trip 0.6 s time-varying, outages of 200 ms, "
                 "seed 0", fontsize=10)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return mins


# --- command line --------------------------------------------------------------------------

_MARKERS = ("<!-- grid-leaderboard:start -->", "<!-- grid-leaderboard:end -->")
_FINDINGS = ("<!-- grid-findings:start -->", "<!-- grid-findings:end -->")
_COMMON = ("<!-- grid-common:start -->", "<!-- grid-common:end -->")
# the documentation site's page of the grid, which shows the leaderboard between _MARKERS
PAGE = Path(__file__).resolve().parent.parent / "docs" / "grid.md"


def update_readme(page: Path, table: str, found: str | None = None,
                  common: str | None = None) -> None:  # fmt: skip
    """Put the leaderboard (and the findings, and the common tuning section) between the
    markers of ``page`` (:data:`PAGE`)."""
    report.update_readme_section(page, _MARKERS, table, "grid-leaderboard")
    if found is not None:
        report.update_readme_section(page, _FINDINGS, found, "grid-findings")
    if common is not None:
        report.update_readme_section(page, _COMMON, common, "grid-common")


# the files write_tables makes from grid_runs.csv alone (tests/test_grid.py rebuilds them)
TABLE_FILES = ("grid.csv", "grid_leaderboard.csv", "grid.md", "grid_boundaries.csv",
               "grid_zwidth.csv", "grid_certificates.csv", "grid_tuning.csv",
               "grid_leaderboard_common.csv")  # fmt: skip


def write_tables(out: Path, rows: Sequence[dict[str, Any]], cfg: GridConfig) -> dict[str, Any]:
    """Every table and figure made from the run rows; returns the findings and the texts.
    The common tuning rows (:data:`TUNED_ROWS`) enter the cell table, the rule's check and
    the common leaderboard only; every other table and figure is the paper rows'."""
    report.write_csv(out / "grid.csv", cell_table(rows), CELL_COLUMNS)
    tuned = tuning_table(rows)
    report.write_csv(out / "grid_tuning.csv", tuned, TUNING_COLUMNS)
    common_rows = [r for r in rows if r["controller"] in COMMON_ROWS]
    common = leaderboard(common_rows) if any(r["controller"] in TUNED_ROWS for r in rows) else []
    report.write_csv(out / "grid_leaderboard_common.csv", common, LEADER_COLUMNS)
    common_text = common_markdown(common, tuned, cfg)
    rows = [r for r in rows if r["controller"] not in TUNED_ROWS]
    board = leaderboard(rows)
    report.write_csv(out / "grid_leaderboard.csv", board, LEADER_COLUMNS)
    table = leaderboard_markdown(board, cfg)
    (out / "grid.md").write_text(table + "\n## Under the common tuning rule\n\n" + common_text)
    bounds = boundaries(rows)
    report.write_csv(out / "grid_boundaries.csv", bounds, BOUNDARY_COLUMNS)
    zw = zwidth(rows)
    report.write_csv(out / "grid_zwidth.csv", zw, ZWIDTH_COLUMNS)
    report.write_csv(out / "grid_certificates.csv", certificate_table(rows), CERT_COLUMNS)
    found = findings(rows)
    text = findings_markdown(found, bounds)
    heatmaps(out / "fig_grid.png", rows, cfg)
    boundary_figure(out / "fig_boundaries.png", bounds, zw)
    return {"findings": found, "table": table, "findings_text": text, "common_text": common_text}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a small grid (whole protocols)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--seeds", type=int, default=None, help="operators per cell (>= 2)")
    parser.add_argument("--no-readme", action="store_true", help="leave docs/grid.md alone")
    parser.add_argument(
        "--tables-only",
        action="store_true",
        help="rewrite the tables, figures and the docs/grid.md sections from the --out "
        "folder's grid_runs.csv, without running",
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
    # PD + damping past its gain condition and predictive PD's 'measured' warnings would print
    # once per run, in the workers too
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
    made = write_tables(args.out, rows, cfg)
    publish = not args.quick and not args.no_readme and args.out == RESULTS
    if args.tables_only:
        print(made["table"])
        if publish:
            update_readme(PAGE, made["table"], made["findings_text"], made["common_text"])
        return 0
    mechanism = mechanism_figure(args.out / "fig_mechanism.png")
    mins = passivity_record(args.out / "fig_passivity.png", cfg)
    report.write_json(
        args.out / "grid.json",
        {
            "runs": len(rows),
            "failed": len(failed),
            "runs_wall_s": round(runs_s, 1),
            "load_average": [round(x, 2) for x in os.getloadavg()],
            "total_wall_s": round(time.perf_counter() - start, 1),
            "workers": args.workers,
            "config": {
                "round_trips_s": cfg.round_trips,
                "losses": {k: LOSSES[k] for k in cfg.losses},
                "loss_meaning": {k: LOSS_MEANING[k] for k in cfg.losses},
                "profiles": cfg.profiles,
                "seeds": cfg.seeds,
                "durations_s": dict(cfg.durations) or "whole protocols",
                "varying_amplitude": VARYING,
                "operator_noise_std": NOISE_STD,
                "settings": {s.name: s.meaning for s in SETTINGS if s.name in cfg.settings},
                "ladder_one_way_s": cfg.ladder,
                "boundary_seeds": cfg.boundary_seeds,
                "tuned_rows": {r: TUNED_ROWS[r] for r in cfg.tuned},
                "tuned_losses": cfg.tuned_losses,
            },
            "findings": made["findings"],
            "mechanism": mechanism,
            "passivity_min_network_energy_J": mins,
        },
    )
    print(made["table"])
    print(made["findings_text"])
    print(
        f"{len(rows)} runs in {runs_s:.0f} s ({len(failed)} failed); total "
        f"{time.perf_counter() - start:.0f} s; results in {args.out}"
    )
    if publish:
        update_readme(PAGE, made["table"], made["findings_text"], made["common_text"])
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
