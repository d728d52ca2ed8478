# Shared by the benchmark stages: run specs, the process pool, delay-free pairing, figures.
"""What :mod:`.paper`, :mod:`.sweep`, :mod:`.scaling` and :mod:`.cross_backend` share.

A :class:`Play` is one simulation (scenario, controller, seed, delay, impedance scale, backend,
duration, operator noise). Stages *plan* the plays they need; :func:`run_plays` runs the union
once, in parallel processes, so a play two stages need (the paper's case 2.1 at scale factor 1,
a ``T = 0`` partner shared by cases 1.1 and 2.1) is simulated once. Each delayed play is paired
afterwards with its ``T = 0`` twin (:func:`twin`) for the delay-free deviation, which
:func:`teleop_gym.runner.delay_free_deviation` computes exactly as ``run_scenario`` does.

Two identities keep the number of plays down, both true by construction of the runner:

* at ``T = 0`` the two free-motion cases (1.1, 2.1) are the same experiment, and so are the two
  contact cases (1.2, 2.2): the scenarios differ only in their delay;
* the ``delay_free`` oracle is predictive PD on a channel forced to ``T = 0``, so it *is*
  predictive PD's ``T = 0`` twin (``tests/test_benchmarks.py`` checks it tick by tick).
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from teleop_gym import defaults
from teleop_gym.control import Gains
from teleop_gym.metrics import OUTCOME_KEYS, SUMMARY_KEYS
from teleop_gym.parallel import TaskFailure, run_tasks
from teleop_gym.runner import delay_free_deviation, run_config
from teleop_gym.scenarios import get_scenario

__all__ = [
    "LEARNED",
    "NOISE_STD",
    "learned_available",
    "Play",
    "canonical",
    "default_workers",
    "deviation",
    "failures",
    "play",
    "run_plays",
    "sweep_delay",
    "twin",
]

# N m, std of the scripted operator's torque noise for seeds > 0; seed 0 is the paper's
# noiseless operator (the paper's experiments have one human run per case; we have one
# deterministic script, so variation over seeds comes from this noise alone).
NOISE_STD = 0.02

# The T = 0 twin of a scenario: the scenario whose dynamics at T = 0 are the same.
_FAMILY = {"case1.1": "case1.1", "case2.1": "case1.1", "case1.2": "case1.2", "case2.2": "case1.2"}

_DECIMATE = 10  # plot every 10th tick (10 ms): smooth at the figures' size, 10x smaller


@dataclass(frozen=True)
class Play:
    """One simulation. ``delay``: None (the scenario's), a constant (s), ``(mean, amplitude)``
    (s) of ``T(t) = mean + amplitude sin t``, or ``("triangle", t_min, t_max, rate)`` (s, s, 1)
    of a triangle wave whose slope is ``+-rate`` (the channel's :class:`TriangleDelay`).
    ``impedance``: the factor on Mbar, Bbar of eq (40). ``noise_std`` (N m): the operator's
    torque noise. ``loss`` (needs a ``delay``): the probability that a packet is lost, each
    way (Bernoulli), ``("gilbert_elliott", rate, burst)``: bursty loss of long-run ``rate``
    and mean burst ``burst`` packets (1 ms each), or ``("packet_rate", every)``: one packet in
    ``every`` sent (a ``1000 / every`` Hz network).

    The regime knobs (the discriminating grid, docs/grid.md): ``compensation`` (predictive
    PD's ``auto``, ``measured`` or ``max``), ``bbar`` the factor on the target damping Bbar
    alone, ``coupling`` the factor on Kp and Kd, ``kd`` a further factor on Kd (0.01: a
    nearly position-only coupling), ``wall_stiffness`` (N/m; None: the default) and
    ``operator_stiffness`` the factor on the scripted operator's stiffness K (its damping B
    scales by its square root: the same damping ratio); ``tuning`` ``"paper"`` or
    ``"common"``, the common tuning rule (:func:`teleop_gym.control.common_tuning`: the same
    delay-free static stiffness for every scheme)."""

    scenario: str
    controller: str
    seed: int
    delay: Any = None
    impedance: float = 1.0
    backend: str = "pybullet"
    duration: float | None = None
    noise_std: float = 0.0
    loss: Any = 0.0
    compensation: str = "auto"
    bbar: float = 1.0
    coupling: float = 1.0
    kd: float = 1.0
    wall_stiffness: float | None = None
    operator_stiffness: float = 1.0
    tuning: str = "paper"

    def delay_spec(self) -> Any:
        delay = self.delay
        if isinstance(delay, tuple) and delay and delay[0] == "triangle":
            _, t_min, t_max, rate = delay
            delay = {"type": "triangle", "t_min": t_min, "t_max": t_max, "rate_max": rate}
        elif isinstance(delay, tuple):
            mean, amplitude = delay
            delay = float(mean) if amplitude == 0 else {
                "type": "sinusoid", "mean": mean, "amplitude": amplitude}  # fmt: skip
        if self.loss:
            if delay is None:
                raise ValueError(f"a play with loss {self.loss!r} needs an explicit delay")
            if isinstance(self.loss, tuple) and self.loss[0] == "packet_rate":
                return {"delay": delay, "loss": {"type": "packet_rate", "every": self.loss[1]}}
            if isinstance(self.loss, tuple):
                kind, rate, burst = self.loss
                return {"delay": delay, "loss": {"type": kind, "rate": rate, "burst": burst}}
            return {"delay": delay, "loss": float(self.loss)}
        return delay

    def is_delay_free(self) -> bool:
        return self.controller == "delay_free" or (self.delay_spec() == 0.0 and not self.loss)


# Learned residuals shipped in baselines/models (seed 0 of each): benchmark label -> model.
LEARNED = {
    "predictive_pd+residual_sac": "residual_sac_seed0",
    "predictive_pd+residual_ppo": "residual_ppo_seed0",
    "pd+residual_sac": "residual_pd_sac_seed0",
}


def learned_available() -> str | None:
    """None when the shipped residuals can run here, else the reason they cannot."""
    try:
        import stable_baselines3  # noqa: F401

        from baselines.policies import load_card
    except ImportError as err:
        return f"stable-baselines3 or baselines/ not importable ({err})"
    try:
        for model in LEARNED.values():
            load_card(model)
    except FileNotFoundError as err:
        return str(err)
    return None


def _controller(name: str):
    """A controller name, or the Controller of a learned residual (:data:`LEARNED`)."""
    if name not in LEARNED:
        return name
    from baselines.policies import residual_controller

    return residual_controller(LEARNED[name], label=name)


def noise_for_seed(seed: int) -> float:
    """Operator torque noise (N m) used with ``seed``: 0 for seed 0, :data:`NOISE_STD` after."""
    return 0.0 if seed == 0 else NOISE_STD


def canonical(p: Play) -> Play:
    """The play actually simulated for ``p`` (same result, shared with other specs)."""
    if not p.is_delay_free():
        if p.controller == "predictive_pd" and p.compensation == "auto" and p.loss:
            # any loss makes the channel asymmetric, which resolves 'auto' to 'max'
            # (control.couplings.resolve_compensation): the same run as 'max'
            return dataclasses.replace(p, compensation="max")
        return p
    controller = "delay_free" if p.controller in ("predictive_pd", "delay_free") else p.controller
    return dataclasses.replace(
        p,
        scenario=_FAMILY.get(p.scenario, p.scenario),
        controller=controller,
        delay=0.0,
        loss=0.0,
        # at T = 0 without loss every compensation mode is the delay-free controller
        compensation="auto" if controller == "delay_free" else p.compensation,
    )


def twin(p: Play) -> Play:
    """The canonical ``T = 0`` partner of ``p`` (same scenario, controller, seed, settings).

    A learned residual's partner is its reference controller at ``T = 0``: the delay-free
    dynamics the residual is meant to bring the delayed system towards (objective 4).
    """
    base = p.controller.split("+")[0]
    return canonical(dataclasses.replace(p, controller=base, delay=0.0, loss=0.0))


def sweep_delay(mean: float, ratio: float, cap: float) -> tuple[float, float]:
    """``(mean, amplitude)`` (s) of a sweep point: amplitude ``ratio * mean``, at most ``cap``
    (with ``T(t) = mean + a sin t`` the rate bound is ``T+ = a``, which must stay < 1)."""
    return float(mean), float(min(ratio * mean, cap))


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def play(p: Play, figures: Sequence[tuple[str, Play]] = (), series: bool = True) -> dict[str, Any]:
    """Simulate ``p``; return its metrics and the joint series needed for pairing.

    ``figures``: ``(path, shown)`` pairs; a case figure (paper Figs. 3-7 style) titled after
    the play ``shown`` (one that :func:`canonical` maps to ``p``) is drawn for each path and
    returned as PNG bytes (``"figures"``: ``{path: bytes}``), for the caller to write: a worker
    on another machine cannot write into the caller's folder. ``series``: False leaves the
    joint series out of the result (no pairing; a grid of thousands of runs keeps its memory).
    """
    start, cpu = time.perf_counter(), time.process_time()
    res = run_config(play_config(p), p.seed, delay_free_partner=False)
    return _result(res.series, res.metrics, figures, time.perf_counter() - start,
                   time.process_time() - cpu, series)  # fmt: skip


def _result(series, metrics, figures, wall_s: float, cpu_s: float,
            keep: bool = True) -> dict[str, Any]:  # fmt: skip
    """A play's result slot: the case figures drawn from ``series`` (PNG bytes by path), the
    metrics, the joint series needed for pairing (None unless ``keep``) and the run's wall and
    CPU seconds."""
    drawn = {}
    for path, shown in figures:
        buffer = io.BytesIO()
        case_figure(buffer, shown, series)
        drawn[path] = buffer.getvalue()
    return {
        "figures": drawn,
        "metrics": {k: metrics[k] for k in (*SUMMARY_KEYS, *OUTCOME_KEYS, "lemma2_certified")},
        "simulated_s": float(metrics["simulated_s"]),
        "series": {k: series[k] for k in ("t", "q_m", "q_s")} if keep else None,
        "wall_s": wall_s,
        "cpu_s": cpu_s,
    }


def batchable(p: Play) -> bool:
    """Whether the batched engine runs ``p``: the numpy plant and a controller of its kernel."""
    from teleop_gym.batch import ENGINE_CONTROLLERS

    return p.backend == "numpy" and p.controller in ENGINE_CONTROLLERS


def play_config(p: Play, controller: Any = None):
    """The :class:`~teleop_gym.config.TeleopConfig` that :func:`play` runs for ``p``;
    ``controller`` (a Controller or factory) replaces ``p.controller`` (a user's, e.g.
    :func:`benchmarks.grid.evaluate`)."""
    from teleop_gym.config import TeleopConfig

    gains = Gains().scaled_impedance(p.impedance) if p.impedance != 1.0 else None
    if (p.bbar, p.coupling, p.kd) != (1.0, 1.0, 1.0):
        g = gains or Gains()
        gains = g.replace(Bbar_m=g.Bbar_m * p.bbar, Bbar_s=g.Bbar_s * p.bbar,
                          Kp=g.Kp * p.coupling, Kd=g.Kd * p.coupling * p.kd)  # fmt: skip
    operator = {"noise_std": p.noise_std} if p.noise_std else {}
    if p.operator_stiffness != 1.0:
        scripted = get_scenario(p.scenario).make_operator()
        operator["stiffness"] = scripted.K * p.operator_stiffness
        operator["damping"] = scripted.B * math.sqrt(p.operator_stiffness)
    wall = {} if p.wall_stiffness is None else {"wall_stiffness": float(p.wall_stiffness)}
    return TeleopConfig.make(
        p.scenario, controller=_controller(p.controller) if controller is None else controller,
        delay=p.delay_spec(), backend=p.backend, gains=gains, duration=p.duration,
        compensation=p.compensation, tuning=p.tuning,
        operator_kwargs=operator or None, **wall,
    )  # fmt: skip


def play_batch(plays: Sequence[Play], drawings=None, chunk: int = 64,
               series: bool = True, progress=None) -> list[Any]:  # fmt: skip
    """:func:`play` for many numpy plays at once, on the batched engine (both cores in this
    process): the same configs (:func:`play_config`), seeds, metrics and figures
    (``drawings``: ``{play: [(path, shown), ...]}``); an env of a batch equals its per-env run
    to 1e-9 (``tests/test_batch.py``). A play whose config cannot be built gets its
    :class:`~teleop_gym.parallel.TaskFailure`; the others run. ``progress(n)`` is called after
    each chunk of ``n`` plays (e.g. a tqdm bar's ``update``)."""
    import traceback

    from teleop_gym.batch import BatchEngine, batch_series
    from teleop_gym.runner import summarize_series
    from teleop_gym.stability import channel_certificate

    drawings = drawings or {}
    out: list[Any] = [None] * len(plays)
    configs = {}
    for i, p in enumerate(plays):
        try:
            configs[i] = play_config(p)
        except Exception as err:  # noqa: BLE001 - reported in the play's slot
            out[i] = TaskFailure(_label(p), f"{type(err).__name__}: {err}", traceback.format_exc())
    order = sorted(configs, key=lambda i: configs[i].n_ticks)  # like lengths together
    for first in range(0, len(order), chunk):
        ids = order[first : first + chunk]
        start, cpu = time.perf_counter(), time.process_time()
        engine = BatchEngine([configs[i] for i in ids])
        engine.reset(range(len(ids)), [np.random.default_rng(plays[i].seed) for i in ids])
        series = batch_series(engine, max(configs[i].n_ticks for i in ids))
        wall, cpu_s = (
            (time.perf_counter() - start) / len(ids),
            (time.process_time() - cpu) / len(ids),
        )
        for e, i in enumerate(ids):
            config = configs[i]
            s = {k: v[: config.n_ticks] for k, v in series[e].items()}
            metrics = summarize_series(config.scenario, s, None, config.duration, config=config)
            system = engine.systems[e]
            metrics["lemma2_certified"] = channel_certificate(
                system.channel, system.controller.master.gains)["certified"]  # fmt: skip
            out[i] = _result(s, metrics, drawings.get(plays[i], ()), wall, cpu_s, series)
        if progress is not None:
            progress(len(ids))
    return out


def deviation(p: Play, results: dict[Play, dict]) -> float:
    """``rms_delay_free_deviation`` (rad) of ``p`` against its ``T = 0`` twin; 0 for a twin."""
    own, free = canonical(p), twin(p)
    if own == free:
        return 0.0
    if results[own]["series"] is None or results[free]["series"] is None:
        return math.nan  # one of the two runs failed (see failures())
    return delay_free_deviation(p.scenario, results[own]["series"], results[free]["series"])


def failed(p: Play, failure: TaskFailure) -> dict[str, Any]:
    """The result slot of a play whose run raised: every metric NaN, no series."""
    metrics = {k: math.nan for k in (*SUMMARY_KEYS, *OUTCOME_KEYS, "lemma2_certified")}
    return {"metrics": metrics, "simulated_s": 0.0, "series": None, "figures": {},
            "wall_s": 0.0, "cpu_s": 0.0, "failure": failure}  # fmt: skip


def failures(results: dict[Play, dict]) -> list[TaskFailure]:
    """The runs of ``results`` that raised, in a stable order (their rows hold NaN)."""
    found = [r["failure"] for r in results.values() if r.get("failure") is not None]
    return sorted(found, key=lambda f: f.label)


def run_plays(
    plays: Iterable[Play],
    workers: int,
    figures: Iterable[tuple[Play, str]] = (),
    side_work=None,
    progress: bool = True,
    ray: str | None = None,
    batch: bool = True,
    series: bool = True,
) -> tuple[dict[Play, dict], Any]:
    """Run every distinct canonical play of ``plays``; returns ``{canonical play: result}``.

    ``workers`` processes (1: in this process, in order), or Ray tasks where ``ray`` is set
    (``"local"`` or a cluster address, :func:`teleop_gym.parallel.run_tasks`). ``figures``:
    ``(play, path)`` pairs; each PNG is drawn by the worker that runs the play and written
    here. ``side_work()`` (e.g. the cvxpy certificates) runs in a thread of this process
    while the workers work; its return value is returned second. Longest plays are submitted
    first, so the tail stays short; results do not depend on ``workers`` or ``ray``. A play
    that raises does not stop the others: its result holds NaN metrics and the failure
    (:func:`failures`). ``batch``: run the numpy plays of built-in controllers on the batched
    engine in this process (:func:`play_batch`, figures included), the rest as above.
    ``series``: False keeps only the metrics of each play (see :func:`play`).
    """
    drawings: dict[Play, list[tuple[str, Play]]] = {}
    for shown, path in figures:
        drawings.setdefault(canonical(shown), []).append((path, shown))
    todo = sorted({canonical(p) for p in plays}, key=lambda p: (-_cost(p), repr(p)))
    bar = tqdm(total=len(todo), desc="runs", unit="run", disable=not progress, smoothing=0)
    # numpy plays of built-in controllers run on the batched engine (figures included), so
    # a play's numbers do not depend on which stages ran
    batched = [p for p in todo if batchable(p)] if batch else []
    pooled = [p for p in todo if not (batch and batchable(p))]
    tasks = [(p, drawings.get(p, ()), series) for p in pooled]
    labels = [_label(p) for p in pooled]
    with ThreadPoolExecutor(max_workers=1) as thread:
        side_future = thread.submit(side_work) if side_work and (workers > 1 or ray) else None
        side = side_work() if side_work and side_future is None else None
        done = run_tasks(play, tasks, labels, workers=workers, ray=ray, progress=bar.update)
        if batched:
            done += _run_batched(batched, drawings, series, workers if ray is None else 1, bar)
        side = side_future.result() if side_future else side
    bar.close()
    results: dict[Play, dict] = {}
    for p, result in zip(pooled + batched, done, strict=True):
        results[p] = failed(p, result) if isinstance(result, TaskFailure) else result
        for path, png in results[p]["figures"].items():
            Path(path).write_bytes(png)
    return results, side


BATCH_CHUNK = 64  # envs per engine of play_batch


def _batch_task(plays: Sequence[Play], drawings, series: bool) -> list[Any]:
    """One chunk of :func:`play_batch` in a worker process, on one numba thread (the
    processes share the cores)."""
    import numba

    numba.set_num_threads(1)
    return play_batch(plays, drawings, chunk=BATCH_CHUNK, series=series)


def _run_batched(batched: Sequence[Play], drawings, series: bool, workers: int, bar) -> list:
    """:func:`play_batch` over ``batched``; with ``workers > 1``, its chunks in that many
    processes. The chunks are the same either way (the plays sorted by length, then cut every
    :data:`BATCH_CHUNK`) and an env's run does not depend on the others of its engine, so the
    results do not depend on ``workers``. A chunk that raises fails its plays, reported."""
    import traceback

    def failed_all(plays, err, tb):
        return [TaskFailure(_label(p), repr(err), tb) for p in plays]

    if workers == 1 or len(batched) <= BATCH_CHUNK:
        try:
            return play_batch(batched, drawings, chunk=BATCH_CHUNK, series=series,
                              progress=bar.update)  # fmt: skip
        except Exception as err:  # noqa: BLE001 - every play of the batch fails, reported
            return failed_all(batched, err, traceback.format_exc())
    order = sorted(range(len(batched)), key=lambda i: play_duration(batched[i]))
    chunks = [order[i : i + BATCH_CHUNK] for i in range(0, len(order), BATCH_CHUNK)]
    tasks = [([batched[i] for i in c], {batched[i]: drawings.get(batched[i], ()) for i in c},
              series) for c in chunks]  # fmt: skip
    labels = [f"batch of {len(c)} plays from {_label(batched[c[0]])}" for c in chunks]
    sizes = iter([len(c) for c in chunks])
    done = run_tasks(_batch_task, tasks, labels, workers=workers,
                     progress=lambda: bar.update(next(sizes, 0)))  # fmt: skip
    out: list[Any] = [None] * len(batched)
    for c, result in zip(chunks, done, strict=True):
        for k, i in enumerate(c):
            if isinstance(result, TaskFailure):
                out[i] = TaskFailure(_label(batched[i]), result.error, result.traceback)
            else:
                out[i] = result[k]
    return out


def _label(p: Play) -> str:
    """The benchmark cell of a play, as a failure report names it."""
    delay = "scenario delay" if p.delay is None else f"delay {p.delay!r}"
    if p.loss:
        delay += f" / loss {p.loss!r}"
    knobs = [f"{k} {getattr(p, k)!r}" for k, default in _KNOBS.items() if getattr(p, k) != default]
    if knobs:
        delay += " / " + " / ".join(knobs)
    return (f"{p.scenario} / {p.controller} / seed {p.seed} / {delay} / impedance "
            f"{p.impedance:g} / {p.backend}")  # fmt: skip


_KNOBS = {"compensation": "auto", "bbar": 1.0, "coupling": 1.0, "kd": 1.0,
          "wall_stiffness": None, "operator_stiffness": 1.0, "tuning": "paper"}  # fmt: skip


def play_duration(p: Play) -> float:
    """Simulated length (s) of ``p``."""
    return float(get_scenario(p.scenario).duration if p.duration is None else p.duration)


def _cost(p: Play) -> float:
    return play_duration(p) * (1.0 if p.backend == "pybullet" else 0.8)


def metric_row(p: Play, results: dict[Play, dict], paired: bool = True) -> dict[str, Any]:
    """The metrics of ``p`` (SUMMARY_KEYS), with the delay-free deviation if ``paired``
    (its twin must then be among ``results``; NaN otherwise)."""
    row = dict(results[canonical(p)]["metrics"])
    row["rms_delay_free_deviation"] = deviation(p, results) if paired else float("nan")
    return row


def simulated_seconds(results: dict[Play, dict]) -> float:
    return float(sum(r["simulated_s"] for r in results.values()))


# --- figures ---------------------------------------------------------------------------------


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (imported late: workers that draw
    nothing never pay for it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


FIG_DPI = 80

_SHADES = {"push": ("tab:orange", "push (contact) phase"), "release": ("tab:green", "released")}


def shade_phases(ax, scenario: str, t_end: float, label: bool = False) -> None:
    """Shade the contact (push) and release phases of ``scenario`` on ``ax``."""
    for phase in get_scenario(scenario).phases:
        if phase.kind in _SHADES and phase.t_start < t_end:
            color, name = _SHADES[phase.kind]
            ax.axvspan(phase.t_start, min(phase.t_end, t_end), color=color, alpha=0.12,
                       lw=0, label=name if label else None)  # fmt: skip


def case_figure(path: str, p: Play, series: dict[str, np.ndarray]) -> None:
    """Paper Figs. 3-7 style: 2nd joint angles, 2nd joint torques, predicted vs desired."""
    plt = pyplot()
    keep = np.isfinite(series["q_s"]).all(axis=1)
    idx = np.flatnonzero(keep)[::_DECIMATE]
    t = series["t"][idx]
    t_end = float(series["t"][keep][-1]) if keep.any() else 0.0
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 6.4), sharex=True, constrained_layout=True)
    ax = axes[0]
    ax.plot(t, series["q_m"][idx, 1], label="$q_{m2}$ (master)", lw=1.2)
    ax.plot(t, series["q_s"][idx, 1], "--", label="$q_{s2}$ (slave)", lw=1.2)
    ax.set_ylabel("angle (rad)")
    ax = axes[1]
    ax.plot(t, series["tau_op"][idx, 1], label=r"$\tau_{op,2}$", lw=1.2)
    ax.plot(t, series["tau_env"][idx, 1], "--", label=r"$\tau_{env,2}$", lw=1.2)
    ax.set_ylabel("torque (N m)")
    ax = axes[2]
    if "zhat" in series:
        ax.plot(t, series["z_sd"][idx, 1], label="$q_{sd2}$ (slave, actual)", lw=1.2)
        ax.plot(t, series["zhat"][idx, 5], "--", label=r"$\hat q_{sd2}$ (predicted at master)",
                lw=1.2)  # fmt: skip
        ax.plot(t, series["z_md"][idx, 1], label="$q_{md2}$ (master, actual)", lw=1.0)
        ax.plot(t, series["zhat"][idx, 1], ":", label=r"$\hat q_{md2}$ (predicted)", lw=1.2)
        ax.set_ylabel("desired (rad)")
    else:
        # No predictor: what the master couples to is the slave's delayed desired state.
        age = np.nan_to_num(series["age_m"], nan=0.0)
        k = np.arange(len(age))
        lag = np.clip(k - np.round(age / defaults.DT).astype(int), 0, None)
        ax.plot(t, series["z_sd"][idx, 1], label="$q_{sd2}(t)$ (actual)", lw=1.2)
        ax.plot(t, series["z_sd"][lag[idx], 1], "--", label="$q_{sd2}(t - T)$ (received)",
                lw=1.2)  # fmt: skip
        ax.set_ylabel("desired (rad)")
        ax.text(0.01, 0.04, "no predictor: delayed value shown", transform=ax.transAxes,
                fontsize=8, color="0.3")  # fmt: skip
    ax.set_xlabel("time (s)")
    for i, ax in enumerate(axes):
        shade_phases(ax, p.scenario, t_end, label=i == 0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    noise = f", operator noise {p.noise_std:g} N m" if p.noise_std else ""
    fig.suptitle(f"{p.scenario} — {p.controller} (seed {p.seed}, {p.backend}{noise})")
    fig.savefig(path, dpi=FIG_DPI)
    plt.close(fig)
