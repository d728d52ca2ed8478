# The grid's verdicts on a second engine: a documented subset of the grid's cells, numpy and MuJoCo.
"""Do the grid's verdicts survive MuJoCo? ``python -m benchmarks.grid_engines`` reruns a
documented subset of :mod:`benchmarks.grid`'s own cells (its :func:`~benchmarks.grid.plays`,
filtered by :func:`subset`; nothing is redefined here) on the numpy plant and on MuJoCo
(``backend="mujoco"``, docs/mujoco.md), classifies every run with the grid's rules and compares
the verdicts engine by engine.

**The subset** (:func:`subset`, derived from the shipped ``grid_runs.csv`` by a fixed rule):

1. *Boundaries* (2 operators per point, as in the grid): in setting ``paper`` on both tasks,
   every row of the grid; in every other (task, setting) where the grid finds a
   passivity-based scheme surviving a longer delay than PD or predictive PD
   (:func:`benchmarks.grid.findings`, ``passive_survives``), the rows that finding names (the
   schemes and the references). Per (task, setting, row), the ladder points that straddle its
   numpy boundary: the largest one-way delay it survives (left out when 0) and the next point
   of the ladder (its first failure; none when it survives the whole ladder).
2. *Grid cells* (4 operators, as in the grid): every row at constant delay under every loss
   cell (none, bursts_50ms, outages_200ms, rate_100hz), on the contact task at the round
   trips :data:`CONTACT_ROUND_TRIPS` (0.8 and 1.1 s: where the grid's contact outcomes change,
   predictive PD degrading, growing or diverging and PD + damping oscillating) and on free
   motion at :data:`FREE_ROUND_TRIPS` (1.1 s: PD + damping oscillates, wave_matched degrades).
3. Every row's delay-free runs on the numpy plant (for the delay's cost of ``grid.csv``).
4. *Following MuJoCo's boundary* (:func:`follow`): where MuJoCo's boundary over the points run
   is not exact (it survives the longest point short of the ladder's end, or fails at the
   shortest above its start), the next ladder point past it, on both engines, round after
   round until every boundary is exact.

The numpy runs of the subset must equal the shipped ``grid_runs.csv`` rows bit for bit, and
their cells ``grid.csv``'s (:func:`numpy_check`): the subset is the grid's own cells. The
verdicts compared (:func:`verdicts`), each per engine with the numbers that decide it:

* ``outcome``: each row's outcome per cell (the worst over its operators);
* ``best``: per grid cell, the row with the lowest mean score of those that did not fail;
* ``ranking``: per grid cell, the order of the rows (:func:`benchmarks.grid._cell_ranks`: a
  row that failed ranks last, ties share);
* ``boundary``: per (task, setting, row), the largest delay survived over the ladder points
  in the subset (``< t``: it failed at the subset's shortest point ``t``);
* ``passive``: each ``passive_survives`` finding of the subset's settings (the scheme
  outlasts the reference: holds, does not hold, or undetermined on the subset's points).

Outputs in ``benchmarks/results/``: ``grid_engines_runs.csv`` (one row per run and engine,
``grid_runs.csv``'s columns after ``engine``), ``grid_engines_cells.csv`` (per engine and
cell, ``grid.csv``'s columns), ``grid_engines.csv`` (every verdict on each engine, whether it
changes, the deciding numbers), ``grid_engines_contact.csv`` (:func:`contact_record`: what the
wall did in the runs behind each verdict that changes between surviving and failing, on both
engines), ``grid_engines.md`` (the subset, the tables, the changes, the records) and
``grid_engines.json`` (timing, the subset, the numpy check); the changes table and the
boundaries go into docs/mujoco.md between its ``grid-engines`` markers. ``--tables-only``
rewrites the tables from the CSVs without simulating; ``--explain`` reruns only the contact
records (the full run's last step) from the runs CSV.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym.metrics import OUTCOMES

from . import grid, report
from ._common import Play, default_workers, failures, run_plays

RESULTS = grid.RESULTS
ENGINES = ("numpy", "mujoco")
COMMAND = "python -m benchmarks.grid_engines --workers 2"
CONTACT_ROUND_TRIPS = (0.8, 1.1)  # s, the grid's contact cells of the subset
FREE_ROUND_TRIPS = (1.1,)  # s, its free-motion cells
GRID_PROFILES = ("constant",)
PAGE = grid.PAGE.parent / "mujoco.md"
MARKERS = ("<!-- grid-engines:start -->", "<!-- grid-engines:end -->")
RUN_COLUMNS = ("engine", *grid.RUN_COLUMNS)
CELL_COLUMNS = ("engine", *grid.CELL_COLUMNS)
VERDICT_COLUMNS = ("kind", "part", "task", "setting", "profile", "round_trip_s", "loss",
                   "controller", "numpy", "mujoco", "changes", "crosses_failure",
                   "numpy_numbers", "mujoco_numbers")  # fmt: skip
KINDS = ("outcome", "best", "ranking", "boundary", "passive")


# --- the subset ----------------------------------------------------------------------------


def straddle(bound: dict[str, Any], ladder: Sequence[float] = grid.LADDER) -> tuple[float, ...]:
    """The ladder points that straddle one boundary row (``grid_boundaries.csv``): the largest
    delay survived (none when 0) and the next point (none past the ladder's end)."""
    s = float(bound["survives_s"])
    above = [t for t in ladder if t > s]
    return tuple(([s] if s > 0 else []) + above[:1])


def boundary_rows(rows: Sequence[dict[str, Any]]) -> dict[tuple[str, str], tuple[str, ...]]:
    """``(task, setting) -> rows`` of the subset's boundaries: every row in ``paper``; in every
    other setting with a ``passive_survives`` finding, the schemes and references it names."""
    found = grid.findings(rows)["passive_survives"]
    out: dict[tuple[str, str], set[str]] = {}
    for s in grid.SETTINGS:
        if s.name == "paper":
            for task in s.tasks:
                out[(task, "paper")] = set(grid.GRID_CONTROLLERS)
    for p in found:
        if p["setting"] != "paper":
            out.setdefault((p["task"], p["setting"]), set()).update((p["scheme"], p["reference"]))
    return {k: tuple(c for c in grid.GRID_CONTROLLERS if c in v) for k, v in out.items()}


def subset(rows: Sequence[dict[str, Any]] | None = None) -> list[tuple[tuple, Play]]:
    """The subset's ``(key, play)`` on the numpy plant, in :func:`benchmarks.grid.plays`'s
    order (``key``: :data:`benchmarks.grid.CELL_KEYS` + seed), chosen by the rule of the
    module's docstring from the grid's run rows ``rows`` (default: the shipped
    ``grid_runs.csv``)."""
    rows = grid.load_runs() if rows is None else rows
    points: dict[tuple[str, str, str], tuple[float, ...]] = {}
    bounds = {(b["task"], b["setting"], b["controller"]): b for b in grid.boundaries(rows)}
    for (task, setting), controllers in boundary_rows(rows).items():
        for c in controllers:
            points[(task, setting, c)] = straddle(bounds[(task, setting, c)])
    round_trips = {"contact": CONTACT_ROUND_TRIPS, "free": FREE_ROUND_TRIPS}
    out = []
    for c in grid.GRID_CONTROLLERS:
        for key, p in grid.plays(grid.GridConfig(), c):
            part, _, task, setting, profile, rt, _, _ = key
            keep = (
                part == "delay_free"
                or (part == "grid" and profile in GRID_PROFILES and rt in round_trips[task])
                or (part == "boundary" and 0.5 * rt in points.get((task, setting, c), ()))
            )
            if keep:
                out.append((key, p))
    return out


def on(engine: str, keyed: Sequence[tuple[tuple, Play]]) -> list[tuple[tuple, Play]]:
    """The subset's plays on ``engine``; MuJoCo leaves out the delay-free runs (the delay's
    cost is not a verdict)."""
    if engine == "numpy":
        return list(keyed)
    return [(k, replace(p, backend=engine)) for k, p in keyed if k[0] != "delay_free"]


def play_of(key: tuple, engine: str) -> Play:
    """The grid's play of ``key`` (:data:`benchmarks.grid.CELL_KEYS` + seed) on ``engine``."""
    found = dict(grid.plays(grid.GridConfig(), key[1]))[key]
    return found if engine == "numpy" else replace(found, backend=engine)


# --- running -------------------------------------------------------------------------------


def follow(rows: Sequence[dict[str, Any]]) -> list[tuple[tuple, Play]]:
    """The boundary points to add after a round of runs ``rows``: where MuJoCo's boundary over
    the points run so far is not exact (it survived the longest, short of the ladder's end,
    or failed at the shortest, above the ladder's start), the next ladder point past it, for
    every operator, on both engines (in :func:`benchmarks.grid.plays`'s order)."""
    wanted = set()
    for (task, setting, c), b in boundary_table(rows).items():
        text = b["mujoco"][0]
        points = sorted(
            0.5 * r["round_trip_s"]
            for r in rows
            if r["engine"] == "mujoco"
            and r["part"] == "boundary"
            and (r["task"], r["setting"], r["controller"]) == (task, setting, c)
        )
        if text.startswith(">="):
            nxt = [t for t in grid.LADDER if t > points[-1]][:1]
        elif text.startswith("<"):
            nxt = [t for t in grid.LADDER if t < points[0]][-1:]
        else:
            nxt = []
        wanted.update((task, setting, c, t) for t in nxt)
    out = []
    for c in grid.GRID_CONTROLLERS:
        for key, p in grid.plays(grid.GridConfig(), c):
            part, _, task, setting, _, rt, _, _ = key
            if part == "boundary" and (task, setting, c, 0.5 * rt) in wanted:
                out.append((key, p))
    return out


def run(engines: Sequence[str], workers: int, rows: Sequence[dict] | None = None,
        progress: bool = True) -> tuple[list[dict], list, dict[str, float]]:  # fmt: skip
    """Every play of the subset on each engine, then the points :func:`follow` adds, round
    after round until it adds none: the run rows (``engine`` first; each round's numpy rows,
    then its MuJoCo rows), the failures and the wall seconds per engine (``<engine>_cpu_s``:
    the CPU seconds of its plays)."""
    from ._common import canonical, play_duration

    keyed = subset(rows)
    out, failed = [], []
    wall = {e: 0.0 for e in engines} | {f"{e}_cpu_s": 0.0 for e in engines}
    while keyed:
        for engine in engines:
            mine = on(engine, keyed)
            start = time.perf_counter()
            results, _ = run_plays([p for _, p in mine], workers, progress=progress,
                                   series=False)  # fmt: skip
            wall[engine] += time.perf_counter() - start
            # the plays' own CPU seconds: the wall time they would take on idle cores
            wall[f"{engine}_cpu_s"] += sum(r["cpu_s"] for r in results.values())
            failed += failures(results)
            for key, p in mine:
                row = grid._row(key, results[canonical(p)]["metrics"], play_duration(p))
                out.append({"engine": engine, **row})
        keyed = follow(out) if "mujoco" in engines else []
    return out, failed, wall


def plan(grid_rows: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]]) -> list[tuple]:
    """The ``(engine, *key)`` of every run :func:`run` makes, in its order, when its runs give
    ``rows`` (the shipped ``grid_engines_runs.csv``): the subset's, then :func:`follow`'s
    rounds (``tests/test_grid_engines.py`` checks the shipped rows against it)."""
    index = {(r["engine"], *(r[k] for k in (*grid.CELL_KEYS, "seed"))): r for r in rows}
    keyed, out, done = subset(grid_rows), [], []
    while keyed:
        for engine in ENGINES:
            for key, _ in on(engine, keyed):
                out.append((engine, *key))
                done.append(index[(engine, *key)])
        keyed = follow(done)
    return out


def load_runs(path: Path = RESULTS / "grid_engines_runs.csv") -> list[dict[str, Any]]:
    """The rows of a ``grid_engines_runs.csv``, parsed by :func:`benchmarks.grid.load_runs`
    (``engine`` a text column)."""
    return grid.load_runs(path, text=("engine",))


def _engine(rows: Sequence[dict[str, Any]], engine: str) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "engine"} for r in rows if r["engine"] == engine]


def cell_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """``grid.csv``'s cells of each engine (:func:`benchmarks.grid.cell_table`)."""
    return [{"engine": e, **c} for e in ENGINES for c in grid.cell_table(_engine(rows, e))]


# --- the numpy check -----------------------------------------------------------------------


def numpy_check(rows: Sequence[dict[str, Any]], results: Path = RESULTS) -> dict[str, Any]:
    """Whether the numpy rows equal the shipped ``grid_runs.csv`` and their cells ``grid.csv``,
    every column as the CSV writes it (bit for bit); with the keys that differ."""
    import csv

    def index(path: Path, keys: Sequence[str]) -> dict[tuple, dict[str, str]]:
        with open(path, newline="") as f:
            return {tuple(r[k] for k in keys): r for r in csv.DictReader(f)}

    def text(row: dict[str, Any], columns: Sequence[str]) -> dict[str, str]:
        return {c: report._cell(row[c]) for c in columns}

    out: dict[str, Any] = {}
    for name, mine, columns, keys in (
        ("grid_runs.csv", _engine(rows, "numpy"), grid.RUN_COLUMNS, (*grid.CELL_KEYS, "seed")),
        ("grid.csv", grid.cell_table(_engine(rows, "numpy")), grid.CELL_COLUMNS, grid.CELL_KEYS),
    ):
        shipped = index(results / name, keys)
        differ = []
        for r in mine:
            t = text(r, columns)
            if shipped.get(tuple(t[k] for k in keys)) != t:
                differ.append(" / ".join(t[k] for k in keys))
        out[name] = {"rows": len(mine), "equal": len(mine) - len(differ), "differ": differ}
    out["equal"] = all(not v["differ"] and v["rows"] for v in out.values())
    return out


# --- verdicts ------------------------------------------------------------------------------


def _f(x: float) -> str:
    return grid._g(float(x), 3)


def evidence(run: dict[str, Any]) -> str:
    """The measures that decide one run's outcome (:func:`teleop_gym.metrics.outcome`)."""
    o, seed = run["outcome"], run["seed"]
    if o == "diverged":
        return f"s{seed} diverged (max_abs_X {_f(run['max_abs_X'])})"
    if o == "growing":
        return (f"s{seed} growing (growth {_f(run['growth_ratio'])}, "
                f"late_peak_X {_f(run['late_peak_X'])})")  # fmt: skip
    if o == "oscillating":
        return (f"s{seed} oscillating (residual {_f(run['residual_motion'])} rad/s, "
                f"decay {_f(run['residual_decay'])}, "
                f"{run['residual_reversals']:g} reversals)")  # fmt: skip
    if run["task"] == "contact":
        return (f"s{seed} {o} (force error {_f(run['rms_force_error_contact'])} / force "
                f"{_f(run['rms_force_contact'])} N m)")  # fmt: skip
    return (f"s{seed} {o} (position error {_f(run['rms_position_error_free'])} / motion "
            f"{_f(run['rms_motion_free'])} rad)")  # fmt: skip


def _cells(rows: Sequence[dict[str, Any]]) -> dict[str, dict[tuple, list[dict]]]:
    return {e: grid._groups(_engine(rows, e)) for e in ENGINES}


def boundary_value(by_t: dict[float, str]) -> tuple[str, float, float]:
    """One boundary over the subset's ladder points ``{one-way delay: worst outcome}``: its
    text and the range ``[low, high]`` (s) of the whole ladder's boundary that it allows, the
    ladder's delays below the subset's shortest point taken as survived (as the numpy grid
    found them). ``"0.45"``: survived 0.45 s and failed at the next point; ``"< 0.45"``:
    failed at the subset's shortest point, 0.45 s; ``">= 0.6"``: survived every point, the
    longest 0.6 s, short of the ladder's end; ``"0"``: failed at the ladder's shortest."""
    points = sorted(by_t)
    reached = None
    for t in points:
        if by_t[t] not in grid.SURVIVED:
            break
        reached = t
    failing = [t for t in points if reached is None or t > reached]
    if failing:
        high = max((t for t in (0.0, *grid.LADDER) if t < failing[0]), default=0.0)
        if reached is None:
            return ("0" if failing[0] <= grid.LADDER[0] else f"< {failing[0]:g}"), 0.0, high
        return f"{reached:g}", reached, high
    top = max(grid.LADDER)
    return (f"{reached:g}" if reached >= top else f">= {reached:g}"), reached, top


def _order(key: tuple) -> tuple:
    """Sort key of a cell of :data:`benchmarks.grid.CELL_KEYS` (controller second)."""
    part, c, task, setting, profile, rt, loss = key
    return (("grid", "boundary", "delay_free").index(part), list(grid.TASKS).index(task),
            grid.SETTING_NAMES.index(setting), profile, rt, list(grid.LOSSES).index(loss)
            if loss in grid.LOSSES else 9, loss, grid.GRID_CONTROLLERS.index(c))  # fmt: skip


def _cell_numbers(mine: Sequence[dict[str, Any]]) -> str:
    """The count of each outcome over a cell's runs and its worst run's deciding measures."""
    counts = " ".join(f"{n} {o}" for o in OUTCOMES if (n := sum(r["outcome"] == o for r in mine)))
    worst = max(mine, key=lambda r: (OUTCOMES.index(r["outcome"]), -r["seed"]))
    return f"{counts}; {evidence(worst)}"


def verdicts(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every verdict of the subset on each engine (:data:`KINDS`, the module's docstring), in a
    fixed order; ``changes``: the engines differ; ``crosses_failure``: an ``outcome`` verdict
    where one engine's row survived (stable, degraded) and the other's failed; per engine the
    numbers that decide it."""
    runs = {e: grid._groups(_engine(rows, e)) for e in ENGINES}
    table = {e: {tuple(c[k] for k in grid.CELL_KEYS): c for c in grid.cell_table(_engine(rows, e))}
             for e in ENGINES}  # fmt: skip
    keys = sorted((k for k in runs["numpy"] if k[0] != "delay_free"
                   and all(k in runs[e] for e in ENGINES)), key=_order)  # fmt: skip
    out: list[dict[str, Any]] = []

    def add(kind, part, task, setting, profile, rt, loss, controller, values, numbers,
            crosses=False):  # fmt: skip
        out.append({"kind": kind, "part": part, "task": task, "setting": setting,
                    "profile": profile, "round_trip_s": rt, "loss": loss, "controller": controller,
                    **{e: values[e] for e in ENGINES},
                    "changes": len({values[e] for e in ENGINES}) > 1,
                    "crosses_failure": bool(crosses),
                    **{f"{e}_numbers": numbers[e] for e in ENGINES}})  # fmt: skip

    for k in keys:  # the outcome of each row per cell
        part, c, task, setting, profile, rt, loss = k
        values = {e: table[e][k]["outcome"] for e in ENGINES}
        crosses = len({v in grid.SURVIVED for v in values.values()}) > 1
        add("outcome", part, task, setting, profile, rt, loss, c, values,
            {e: _cell_numbers(runs[e][k]) for e in ENGINES}, crosses)  # fmt: skip
    cells = []  # per grid cell: the best row and the ranking
    for k in keys:
        if k[0] == "grid" and (k[2], k[4], k[5], k[6]) not in cells:
            cells.append((k[2], k[4], k[5], k[6]))
    for task, profile, rt, loss in cells:
        best, ranking, nb, nr = {}, {}, {}, {}
        for e in ENGINES:
            mine = [table[e][("grid", c, task, "paper", profile, rt, loss)]
                    for c in grid.GRID_CONTROLLERS]  # fmt: skip
            scores = np.array([c["score"] for c in mine], dtype=float)
            failed = np.array([c["outcome"] in grid.FAILED for c in mine])
            ranks = grid._cell_ranks(scores, failed)
            order = sorted(range(len(mine)), key=lambda i: (ranks[i], i))
            name = [c["controller"] + (" (failed)" if f else "")
                    for c, f in zip(mine, failed, strict=True)]  # fmt: skip
            ranking[e] = " > ".join(mine[i]["controller"] for i in order)
            nr[e] = ", ".join(f"{name[i]} {_f(scores[i])}" for i in order)
            ok = [i for i in order if not failed[i] and math.isfinite(scores[i])]
            best[e] = mine[ok[0]]["controller"] if ok else "none"
            nb[e] = ", ".join(f"{mine[i]['controller']} {_f(scores[i])}" for i in ok[:2]) or \
                "every row failed"  # fmt: skip
        add("best", "grid", task, "paper", profile, rt, loss, "", best, nb)
        add("ranking", "grid", task, "paper", profile, rt, loss, "", ranking, nr)
    found = boundary_table(rows)  # the boundaries over the subset's points
    for (task, setting, c), b in found.items():
        add("boundary", "boundary", task, setting, "", "", "", c, {e: b[e][0] for e in ENGINES},
            {e: b[e][3] for e in ENGINES})  # fmt: skip
    for task, setting in dict.fromkeys((t, s) for t, s, _ in found):  # passivity findings
        for scheme in grid.PASSIVE:
            for ref in ("pd", "predictive_pd"):
                a, b = found.get((task, setting, scheme)), found.get((task, setting, ref))
                if a is None or b is None:
                    continue
                values = {e: "holds" if a[e][1] > b[e][2] else
                          ("does not hold" if a[e][2] <= b[e][1] else "undetermined")
                          for e in ENGINES}  # fmt: skip
                add("passive", "boundary", task, setting, "", "", "", f"{scheme} vs {ref}", values,
                    {e: f"{scheme} {a[e][0]} s, {ref} {b[e][0]} s" for e in ENGINES})  # fmt: skip
    return out


def boundary_table(rows: Sequence[dict[str, Any]]) -> dict[tuple, dict[str, tuple]]:
    """``(task, setting, row) -> {engine: (text, low, high, outcomes)}``: each boundary over
    the subset's ladder points (:func:`boundary_value`), with the worst outcome at each."""
    by: dict[tuple, dict[str, dict[float, str]]] = {}
    for e in ENGINES:
        for k, mine in grid._groups(
            [r for r in _engine(rows, e) if r["part"] == "boundary"]
        ).items():
            _, c, task, setting, _, rt, _ = k
            by.setdefault((task, setting, c), {}).setdefault(e, {})[0.5 * rt] = grid.worst(
                [r["outcome"] for r in mine])  # fmt: skip
    out = {}
    for key in sorted(by, key=lambda k: (list(grid.TASKS).index(k[0]),
                                         grid.SETTING_NAMES.index(k[1]),
                                         grid.GRID_CONTROLLERS.index(k[2]))):  # fmt: skip
        if all(e in by[key] for e in ENGINES):
            out[key] = {e: (*boundary_value(by[key][e]),
                            ", ".join(f"{t:g} s {o}" for t, o in sorted(by[key][e].items())))
                        for e in ENGINES}  # fmt: skip
    return out


# --- the runs behind the flips -------------------------------------------------------------

RECORD_COLUMNS = ("task", "setting", "profile", "round_trip_s", "loss", "controller", "seed",
                  "engine", "outcome", "window_s", "max_abs_X", "strikes", "contact_s",
                  "sliding_s", "slide_mm", "mean_normal_force_N", "peak_tau_env")  # fmt: skip
SLIDING = 1e-3  # m/s: a tip in contact moving this fast along the wall slides


def contact_record(key: tuple, engine: str) -> list[dict[str, Any]]:
    """One run of the subset (``key``: :data:`benchmarks.grid.CELL_KEYS` + seed) on ``engine``,
    what its contact did over each third of its growth window (the push, where
    :func:`teleop_gym.metrics.outcome` reads the growth): the peak ``|X|``, the strikes (contact
    onsets), the time in contact and sliding along the wall (tip speed along it above
    :data:`SLIDING`), the distance slid, the mean normal force in contact
    (:func:`teleop_gym.arm.tip_force` of ``tau_env``; the wall normal is the base's x, as in
    every scenario) and the peak ``|tau_env|``."""
    from teleop_gym.arm import ArmParams, jacobian, tip_force
    from teleop_gym.metrics import CONTACT_THRESHOLD
    from teleop_gym.runner import run_config
    from teleop_gym.scenarios import get_scenario

    from ._common import play_config

    part, c, task, setting, profile, rt, loss, seed = key
    p = play_of(key, engine)
    config = play_config(p)
    res = run_config(config, seed, delay_free_partner=False)
    s = {k: np.asarray(v) for k, v in res.series.items() if np.ndim(v)}
    keep = np.isfinite(s["q_s"]).all(axis=1) & np.isfinite(s["q_m"]).all(axis=1)
    t, q, dq, tau = s["t"][keep], s["q_s"][keep], s["dq_s"][keep], s["tau_env"][keep]
    X = np.linalg.norm(np.column_stack([s["dq_m"][keep], dq, s["q_m"][keep] - q]), axis=1)
    params = config.slave_params or ArmParams()
    v = np.array([jacobian(params, x) @ y for x, y in zip(q, dq, strict=True)])
    force = tip_force(params, q, tau)
    touch = np.linalg.norm(tau, axis=1) > CONTACT_THRESHOLD
    onset = np.concatenate([[False], touch[1:] & ~touch[:-1]])
    push = max(get_scenario(p.scenario).phases, key=lambda ph: ph.t_end - ph.t_start)
    edges = np.linspace(push.t_start, push.t_end, 4)
    outcome_ = grid.outcome(res.metrics, task == "contact")
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (t >= a) & (t < b)
        mc = m & touch
        slide = mc & (np.abs(v[:, 1]) > SLIDING)
        dt = config.dt
        out.append({
            "task": task, "setting": setting, "profile": profile, "round_trip_s": rt,
            "loss": loss, "controller": c, "seed": seed, "engine": engine,
            "outcome": outcome_, "window_s": f"{a:g}-{b:g}",
            "max_abs_X": float(X[m].max()) if m.any() else math.nan,
            "strikes": int(onset[m].sum()), "contact_s": float(mc.sum() * dt),
            "sliding_s": float(slide.sum() * dt),
            "slide_mm": float(np.abs(v[mc, 1]).sum() * dt * 1e3),
            "mean_normal_force_N": float(np.abs(force[mc, 0]).mean()) if mc.any() else math.nan,
            "peak_tau_env": float(np.linalg.norm(tau[m], axis=1).max()) if m.any() else math.nan,
        })  # fmt: skip
    return out


def explained(rows: Sequence[dict[str, Any]]) -> list[tuple]:
    """The runs behind the outcome verdicts that change between surviving and failing: per such
    cell, its worst operator on the engine where it failed (key: CELL_KEYS + seed)."""
    out, seen = [], set()
    cells = _cells(rows)
    for v in verdicts(rows):
        if v["kind"] != "outcome" or not v["crosses_failure"]:
            continue
        key = next(k for k in cells["numpy"] if k[0] == v["part"] and (k[1], k[2], k[3], k[4],
                   k[5], k[6]) == (v["controller"], v["task"], v["setting"], v["profile"],
                   float(v["round_trip_s"]), v["loss"]))  # fmt: skip
        failing = "numpy" if v["numpy"] in grid.FAILED else "mujoco"
        worst = max(cells[failing][key], key=lambda r: (OUTCOMES.index(r["outcome"]), -r["seed"]))
        # predictive PD's auto mode is max mode under loss: the same runs, recorded once
        same = tuple(report._cell(worst[k])
                     for k in grid.RUN_COLUMNS[grid.RUN_COLUMNS.index("outcome") :])  # fmt: skip
        if same not in seen:
            seen.add(same)
            out.append((*key, worst["seed"]))
    return out


def records_markdown(records: Sequence[dict[str, Any]]) -> str:
    """The contact records (:func:`contact_record`) as a table, one row per run and window."""
    if not records:
        return ""
    lines = ["| run | engine: outcome | push window (s) | peak X | strikes | in contact (s) | "
             "sliding (s) | slid (mm) | mean normal force (N) | peak tau_env (N m) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in records:
        where = (f"{r['task']}, {r['setting']}, {r['controller']}, "
                 f"{0.5 * float(r['round_trip_s']):g} s one way, {r['profile']}, {r['loss']}, "
                 f"seed {r['seed']}")  # fmt: skip
        lines.append(f"| {where} | {r['engine']}: {r['outcome']} | {r['window_s']} | "
                     f"{_f(r['max_abs_X'])} | {r['strikes']} | {float(r['contact_s']):.3f} | "
                     f"{float(r['sliding_s']):.3f} | {_f(r['slide_mm'])} | "
                     f"{_f(r['mean_normal_force_N'])} | {_f(r['peak_tau_env'])} |")  # fmt: skip
    return "\n".join(lines) + "\n"


# --- tables --------------------------------------------------------------------------------


def _where(v: dict[str, Any]) -> str:
    """A verdict's cell in words: a grid cell by its round trip, a boundary point by its
    one-way delay."""
    if v["kind"] in ("boundary", "passive"):
        return f"{v['task']}, {v['setting']}"
    if v["part"] == "boundary":
        return f"{v['task']}, {v['setting']}, {0.5 * float(v['round_trip_s']):g} s one way"
    return f"{v['task']}, {v['profile']}, {float(v['round_trip_s']):g} s round trip, {v['loss']}"


def summary(found: Sequence[dict[str, Any]]) -> list[str]:
    """One line per kind: how many verdicts, how many change, and which."""
    lines = []
    for kind in KINDS:
        mine = [v for v in found if v["kind"] == kind]
        changed = [v for v in mine if v["changes"]]
        extra = ""
        if kind == "outcome":
            crosses = sum(v["crosses_failure"] for v in changed)
            extra = f" ({crosses} between surviving and failing)"
        lines.append(f"- `{kind}`: {len(changed)} of {len(mine)} change{extra}.")
    return lines


def changes_markdown(found: Sequence[dict[str, Any]]) -> str:
    """The table of every verdict that changes between the engines, with its numbers."""
    changed = [v for v in found if v["changes"]]
    lines = [f"{sum(v['changes'] for v in found)} of {len(found)} verdicts change with the "
             "engine:", "", *summary(found), ""]  # fmt: skip
    if not changed:
        return "\n".join(lines) + "\n"
    lines += ["| verdict | cell | row | numpy | mujoco | numpy's numbers | MuJoCo's numbers |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for v in changed:
        mark = " (survives / fails)" if v["crosses_failure"] else ""
        row = f"`{v['controller']}`" if v["controller"] else ""
        lines.append(f"| {v['kind']}{mark} | {_where(v)} | {row} | {v['numpy']} | "
                     f"{v['mujoco']} | {v['numpy_numbers']} | {v['mujoco_numbers']} |")  # fmt: skip
    return "\n".join(lines) + "\n"


_SHORT = {"stable": "S", "degraded": "d", "oscillating": "O", "growing": "G", "diverged": "D"}


def outcome_markdown(found: Sequence[dict[str, Any]]) -> str:
    """Per cell of the subset, each row's outcome on numpy / MuJoCo (one letter; one when they
    agree), the best row of the grid cells per engine."""
    by: dict[str, dict[str, dict]] = {}
    for v in found:
        if v["kind"] == "outcome":
            by.setdefault(_where(v), {})[v["controller"]] = v
    best = {_where(v): v for v in found if v["kind"] == "best"}
    lines = [
        "| cell | "
        + " | ".join(f"`{c}`" for c in grid.GRID_CONTROLLERS)
        + " | best (numpy / mujoco) |",
        "|---|" + "---|" * (len(grid.GRID_CONTROLLERS) + 1),
    ]
    for where, mine in by.items():
        cells = []
        for c in grid.GRID_CONTROLLERS:
            v = mine.get(c)
            if v is None:
                cells.append("")
            elif v["changes"]:
                cells.append(f"**{_SHORT[v['numpy']]} / {_SHORT[v['mujoco']]}**")
            else:
                cells.append(_SHORT[v["numpy"]])
        b = best.get(where)
        tail = "" if b is None else (f"**{b['numpy']} / {b['mujoco']}**" if b["changes"]
                                     else f"{b['numpy']}")  # fmt: skip
        lines.append(f"| {where} | " + " | ".join(cells) + f" | {tail} |")
    lines += ["", "S stable, d degraded, O oscillating, G growing, D diverged (the worst of the "
              "cell's operators); bold: the engines differ (numpy / MuJoCo). Boundary cells: "
              "one-way delay = round trip / 2."]  # fmt: skip
    return "\n".join(lines) + "\n"


def boundary_markdown(found: Sequence[dict[str, Any]]) -> str:
    """The boundaries per (task, setting) and row on both engines, and the passivity findings."""
    bounds = [v for v in found if v["kind"] == "boundary"]
    settings = list(dict.fromkeys((v["task"], v["setting"]) for v in bounds))
    lines = ["| task | setting | " + " | ".join(f"`{c}`" for c in grid.GRID_CONTROLLERS) + " |",
             "|---|---|" + "---:|" * len(grid.GRID_CONTROLLERS)]  # fmt: skip
    for task, setting in settings:
        mine = {v["controller"]: v for v in bounds if (v["task"], v["setting"]) == (task, setting)}
        cells = []
        for c in grid.GRID_CONTROLLERS:
            v = mine.get(c)
            cells.append("" if v is None else (f"**{v['numpy']} / {v['mujoco']}**" if v["changes"]
                                               else v["numpy"]))  # fmt: skip
        lines.append(f"| {task} | {setting} | " + " | ".join(cells) + " |")
    lines += ["", "Largest one-way delay (s) survived over the subset's ladder points (both "
              "engines the same unless bold, numpy / MuJoCo); `< t`: failed at the subset's "
              "shortest point t; `>= t`: survived its longest, t."]  # fmt: skip
    return "\n".join(lines) + "\n"


def counts(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Runs and cells per engine and part."""
    out: dict[str, Any] = {}
    for e in ENGINES:
        mine = _engine(rows, e)
        out[e] = {p: {"runs": sum(r["part"] == p for r in mine),
                      "cells": len({tuple(r[k] for k in grid.CELL_KEYS) for r in mine
                                    if r["part"] == p})}
                  for p in ("grid", "boundary", "delay_free")}  # fmt: skip
    return out


RECORDS_TEXT = (
    "Per outcome verdict that changes between surviving and failing, its worst "
    "operator on the engine where it failed, rerun on both engines "
    "(`grid_engines.contact_record`, `grid_engines_contact.csv`): over each third of "
    "the push (the window the growth rule reads), the peak `|X|`, the strikes (contact "
    "onsets), the time in contact and sliding along the wall (> 1 mm/s), the "
    "distance slid, the mean normal force in contact and the peak `|tau_env|`."
)


def page(rows: Sequence[dict[str, Any]], check: dict[str, Any], timing: dict[str, Any],
         records: Sequence[dict[str, Any]] = ()) -> str:  # fmt: skip
    """``grid_engines.md``: the subset, the check, the changes, the outcome and boundary
    tables."""
    found = verdicts(rows)
    n = counts(rows)
    rule = (__doc__ or "").split("**The subset**", 1)[1].split("The numpy runs", 1)[0]
    rule = re.sub(r":\w+:`([^`]+)`", r"`\1`", rule).replace("``", "`")  # reST to Markdown
    runs = ", ".join(f"{e} {sum(v['runs'] for v in n[e].values())}" for e in ENGINES)
    walls = ", ".join(
        f"{e} {timing[e]:.0f} s"
        + (f" ({timing[e + '_cpu_s']:.0f} CPU s)" if e + "_cpu_s" in timing else "")
        for e in ENGINES
        if e in timing
    )
    text = [
        "# The grid's verdicts on two engines: numpy and MuJoCo",
        "",
        f"Generated by `{COMMAND}` (docs/mujoco.md); `--tables-only` rewrites this page from "
        "`grid_engines_runs.csv`.",
        "",
        "**The subset**" + rule.rstrip(),
        "",
        f"Cells: {n['numpy']['grid']['cells']} grid cells (a row in a cell) and "
        f"{n['numpy']['boundary']['cells']} boundary points (a row at a delay); runs: {runs}"
        + (
            f"; simulation wall time on {timing.get('workers')} workers: {walls}, "
            f"{timing.get('total_wall_s', math.nan):.0f} s in all"
            if walls
            else ""
        )
        + ".",
        "",
        numpy_sentence(check),
        "",
        "## Verdicts that change with the engine",
        "",
        changes_markdown(found).rstrip(),
        "",
        "## Outcome per cell",
        "",
        outcome_markdown(found).rstrip(),
        "",
        "## Stability boundaries",
        "",
        boundary_markdown(found).rstrip(),
        "",
    ]
    if records:
        text += ["## The runs behind the changes between surviving and failing", "",
                 RECORDS_TEXT, "", records_markdown(records).rstrip(), ""]  # fmt: skip
    return "\n".join(text)


def numpy_sentence(check: dict[str, Any]) -> str:
    runs, cells = check["grid_runs.csv"], check["grid.csv"]
    if check["equal"]:
        return (f"The subset's {runs['rows']} numpy runs equal their rows of the shipped "
                f"`grid_runs.csv` and their {cells['rows']} cells `grid.csv`'s, every column bit "
                "for bit: the subset is the grid's own cells.")  # fmt: skip
    return (
        f"The numpy runs do **not** reproduce the shipped grid: {len(runs['differ'])} of "
        f"{runs['rows']} runs and {len(cells['differ'])} of {cells['rows']} cells differ."
    )


def docs_section(rows: Sequence[dict[str, Any]], check: dict[str, Any], timing: dict[str, Any],
                 records: Sequence[dict[str, Any]] = ()) -> str:  # fmt: skip
    """The generated section of docs/mujoco.md: the check, the changes table, the boundaries."""
    found = verdicts(rows)
    n = counts(rows)
    runs = {e: sum(v["runs"] for v in n[e].values()) for e in ENGINES}
    return "\n".join([
        f"Generated by `{COMMAND}` from `benchmarks/results/grid_engines_runs.csv` "
        f"({n['numpy']['grid']['cells']} grid cells, {n['numpy']['boundary']['cells']} boundary "
        f"points; {runs['mujoco']} MuJoCo runs, {runs['numpy']} numpy runs"
        + (f"; {timing['total_wall_s']:.0f} s on {timing['workers']} workers"
           if "total_wall_s" in timing else "") + "). " + numpy_sentence(check),
        "",
        changes_markdown(found).rstrip(),
        "",
        boundary_markdown(found).rstrip(),
        *(["", RECORDS_TEXT, "", records_markdown(records).rstrip()] if records else []),
    ]) + "\n"  # fmt: skip


def write_tables(out: Path, rows: Sequence[dict[str, Any]], timing: dict[str, Any],
                 records: Sequence[dict[str, Any]] = (),
                 results: Path = RESULTS) -> dict[str, Any]:  # fmt: skip
    """``grid_engines_cells.csv``, ``grid_engines.csv`` and ``grid_engines.md`` from the run
    rows (and the contact ``records``); returns the verdicts, the numpy check and the docs
    section."""
    check = numpy_check(rows, results)
    report.write_csv(out / "grid_engines_cells.csv", cell_rows(rows), CELL_COLUMNS)
    found = verdicts(rows)
    report.write_csv(out / "grid_engines.csv", found, VERDICT_COLUMNS)
    (out / "grid_engines.md").write_text(page(rows, check, timing, records))
    return {"verdicts": found, "check": check,
            "section": docs_section(rows, check, timing, records)}  # fmt: skip


def load_records(path: Path = RESULTS / "grid_engines_contact.csv") -> list[dict[str, Any]]:
    """The rows of ``grid_engines_contact.csv`` ([] without it)."""
    return report.read_csv(path) if path.is_file() else []


def _timing(path: Path) -> dict[str, Any]:
    """The timing recorded in ``grid_engines.json`` ({} without it)."""
    import json

    return json.loads(path.read_text()).get("timing", {}) if path.is_file() else {}


# --- command line --------------------------------------------------------------------------


def _meta(path: Path) -> dict[str, Any]:
    import json

    return json.loads(path.read_text()) if path.is_file() else {}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--workers", type=int, default=min(2, default_workers()))
    parser.add_argument("--no-docs", action="store_true", help="leave docs/mujoco.md alone")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--tables-only",
        action="store_true",
        help="rewrite the tables and the docs section from the --out folder's "
        "grid_engines_runs.csv and grid_engines_contact.csv, without running",
    )
    mode.add_argument("--explain", action="store_true",
                      help="from the --out folder's grid_engines_runs.csv, rerun only the runs "
                      "behind the changed verdicts (the contact records, the full run's last "
                      "step) and rewrite the tables")  # fmt: skip
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    args.out.mkdir(parents=True, exist_ok=True)
    os.environ["PYTHONWARNINGS"] = "ignore:PD + damping gain condition"
    warnings.filterwarnings("ignore", message="PD \\+ damping gain condition")
    meta_path, records_path = args.out / "grid_engines.json", args.out / "grid_engines_contact.csv"
    meta = _meta(meta_path)
    start = time.perf_counter()
    if not args.tables_only:
        from .cross_backend import _mujoco_installed

        if not _mujoco_installed():
            parser.error("MuJoCo is not installed: pip install 'teleop_gym[mujoco]'")
    if args.tables_only or args.explain:
        rows, failed = load_runs(args.out / "grid_engines_runs.csv"), []
        timing = dict(meta.get("timing", {}))
    else:
        rows, failed, wall = run(ENGINES, args.workers)
        timing = {**{e: round(w, 1) for e, w in wall.items()}, "workers": args.workers,
                  "total_wall_s": round(time.perf_counter() - start, 1)}  # fmt: skip
        report.write_csv(args.out / "grid_engines_runs.csv", rows, RUN_COLUMNS)
        print(f"{len(rows)} runs ({len(failed)} failed); simulation wall per engine {wall}")
        meta["failed"] = len(failed)
    for f in failed:
        print(f"FAILED {f}", file=sys.stderr)
    if args.tables_only:
        records = load_records(records_path)
    else:
        t0 = time.perf_counter()
        records = [r for key in explained(rows) for e in ENGINES for r in contact_record(key, e)]
        timing["records_wall_s"] = round(time.perf_counter() - t0, 1)
        report.write_csv(records_path, records, RECORD_COLUMNS)
        records = load_records(records_path)  # as --tables-only reads them: the same tables
    made = write_tables(args.out, rows, timing, records)
    if not args.tables_only:
        report.write_json(meta_path, {
            "command": COMMAND, "timing": timing, "failed": meta.get("failed", 0),
            "subset": {"contact_round_trips_s": CONTACT_ROUND_TRIPS,
                       "free_round_trips_s": FREE_ROUND_TRIPS, "profiles": GRID_PROFILES,
                       "boundary_rows": {f"{t} {s}": list(c) for (t, s), c in
                                         boundary_rows(grid.load_runs()).items()},
                       "followed": [list(k) for k in sorted({
                           tuple(k[1:]) for k in plan(grid.load_runs(), rows)
                           if k[0] == "mujoco"} - {tuple(k) for k, _ in subset()})]},
            "counts": counts(rows), "numpy_check": made["check"],
            "changes": {k: sum(v["changes"] for v in made["verdicts"] if v["kind"] == k)
                        for k in KINDS},
            "explained": [list(k) for k in explained(rows)],
        })  # fmt: skip
    if not args.no_docs and args.out == RESULTS:
        report.update_readme_section(PAGE, MARKERS, made["section"], "grid-engines")
    print(made["section"])
    if not made["check"]["equal"]:
        print("the numpy runs do not reproduce the shipped grid", file=sys.stderr)
        return 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
