# One runner: play a scenario to the end and return its full time series and metrics.
"""Play a scenario (operator, delay, controller, seed, plant parameters) to the end.

:func:`run_scenario` drives :class:`~teleop_gym.system.TeleopSystem` tick by tick, records
every signal (q, dq, desired and predicted states, tau_op, tau_env, delays, packet ages)
and computes the metrics of docs/design.md section 8 with :mod:`teleop_gym.metrics`. With
``delay_free_partner=True`` it also runs the same scenario, operator and seed at ``T = 0``
with the same controller, for the delay-free deviation (the paper's objective 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import defaults, metrics
from .arm import ArmParams
from .config import TeleopConfig, build_system, delay_free_twin
from .control import Controller, PredictivePDHalf
from .metrics import instability, state_norm_sq
from .scenarios import Scenario, get_scenario
from .system import TeleopSystem, Unstable

__all__ = ["RunResult", "delay_free_deviation", "run_config", "run_scenario", "summarize_series"]


@dataclass
class RunResult:
    """Time series (arrays with one row per tick, SI units) and metrics of one run."""

    scenario: str
    controller: str
    seed: int
    series: dict[str, np.ndarray]
    metrics: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)


def run_scenario(
    scenario: str | Scenario = "case1.1",
    controller: str | Controller = "predictive_pd",
    seed: int = 0,
    *,
    delay: Any = None,
    backend: str = "pybullet",
    gains: Any = None,
    theta_hat: Any = None,
    master_params: ArmParams | None = None,
    slave_params: ArmParams | None = None,
    wall_stiffness: float = defaults.WALL_STIFFNESS,
    wall_damping: float = defaults.WALL_DAMPING,
    duration: float | None = None,
    compensation: str = "auto",
    delay_free_partner: bool = True,
    operator_kwargs: dict | None = None,
    faults: Any = None,
) -> RunResult:
    """Run ``scenario`` with ``controller`` and return series and metrics.

    ``delay`` overrides the scenario's delay spec (anything the channel accepts);
    ``duration`` shortens the run (s). ``backend``: ``"pybullet"`` or ``"numpy"``.
    ``faults``: a :func:`~teleop_gym.faults.make_faults` spec. Every knob is parsed by
    :meth:`TeleopConfig.make`, as in the env.
    """
    config = TeleopConfig.make(
        scenario,
        delay=delay,
        controller=controller,
        gains=gains,
        theta_hat=theta_hat,
        compensation=compensation,
        master_params=master_params,
        slave_params=slave_params,
        wall_stiffness=wall_stiffness,
        wall_damping=wall_damping,
        faults=faults,
        backend=backend,
        operator_kwargs=operator_kwargs,
        duration=duration,
    )
    return run_config(config, seed, delay_free_partner=delay_free_partner)


def run_config(
    config: TeleopConfig,
    seed: int = 0,
    delay_free_partner: bool = True,
    observe=None,
    operator: Any = "scripted",
) -> RunResult:
    """:func:`run_scenario` for a built :class:`~teleop_gym.config.TeleopConfig`.

    ``observe(system, tick)``, if given, is called after every tick of the run (not of its
    delay-free partner), with the plant live: a video recorder or a live display reads the
    system there. It returns None, or True to end the run after this tick (the series are
    then cut to the ticks played). ``operator``: the scripted operator of the scenario, or an
    operator object (e.g. a person's, :mod:`teleop_gym.play`).
    """
    series, info = _play(config, seed, observe, operator)
    controller = config.controller
    name = controller if isinstance(controller, str) else info["controller"]
    free = None
    if delay_free_partner and isinstance(controller, str):
        free = series if name == "delay_free" else _play(delay_free_twin(config), seed)[0]
    summary = summarize_series(config.scenario, series, free, config.duration, config=config,
                               gains=info["gains"])  # fmt: skip
    # whether the run's declared delay bounds (T*, T+) lie where Lemma 2 certifies predictive
    # PD's prediction error (None: the solvers failed); info["lemma2"] says why
    summary["lemma2_certified"] = info["lemma2"]["certified"]
    return RunResult(config.scenario.name, name, int(seed), series, summary, info)


def delay_free_deviation(
    scenario: str | Scenario, series: dict[str, np.ndarray], free: dict[str, np.ndarray]
) -> float:
    """``rms_delay_free_deviation`` (rad) of a run from its ``T = 0`` partner's series.

    The same number :func:`run_scenario` reports with ``delay_free_partner=True``, for callers
    that run the partner once and pair it with several delayed runs (e.g. a delay sweep).
    ``series`` and ``free`` need ``t``, ``q_m`` and ``q_s`` on the same tick grid; ticks after a
    run stopped early (NaN) are left out, the driven window is the scenario's.
    """
    sc = get_scenario(scenario)
    n = len(series["t"])
    if len(free["t"]) != n:
        raise ValueError(f"series and free must have equal lengths, got {n} and {len(free['t'])}")
    keep = np.isfinite(series["q_s"]).all(axis=1)
    t = series["t"][keep]
    if t.size == 0:
        return math.nan
    driven = metrics.window_mask(t, sc.driven_window[0], min(sc.driven_window[1], t[-1]))
    q_m, q_s = series["q_m"][keep], series["q_s"][keep]
    return metrics.delay_free_deviation(
        q_m, q_s, free["q_m"][keep], free["q_s"][keep], driven
    ).combined


def _play(
    config: TeleopConfig, seed: int, observe=None, operator: Any = "scripted"
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    # a Controller object is used as given (run once): learned residuals hold their policy
    system = build_system(config, operator=operator, copy_controller=False)
    sc = config.scenario
    try:
        system.reset(np.random.default_rng(seed), sc.q0_master, sc.q0_slave)
        series, info = _record(system, config.n_ticks, observe)
    finally:
        system.close()
    info["lemma2"] = _lemma2(system)
    info["controller"] = system.controller.name
    return series, info


def _lemma2(system: TeleopSystem) -> dict[str, Any]:
    """Lemma 2 at the bounds the run's channel declares, with the controller's gains."""
    from .stability import channel_certificate  # cvxpy on first use

    return channel_certificate(system.channel, getattr(system.controller.master, "gains", None))


def _record(
    system: TeleopSystem, n: int, observe=None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    from .batch import REC_PAIRS, record_series
    from .kernels.loop import N_REC, N_SNAP, REC_COLUMNS

    ctrl = system.controller
    predictive = isinstance(ctrl.master, PredictivePDHalf)
    # one row a tick in the compiled tick's record columns (its record as it is, or the same
    # signals read from the Python objects), made series as the batched engine's at the end
    rec = np.full((n, N_REC + N_SNAP), np.nan)  # (a tick not played: NaN)
    col = {name: i for i, name in enumerate(REC_COLUMNS)}
    pairs = [(col[name + "1"], name) for name in REC_PAIRS]
    md, sd, zh = col["z_md1"], col["z_sd1"], col["zhat1"]
    ages = [col[name] for name in ("age_m", "age_s", "delay_forward", "delay_backward")]
    fwd, bwd = system.channel.forward, system.channel.backward
    # desired trajectories of halves built on the impedance layer; NaN for other halves
    layer_m, layer_s = getattr(ctrl.master, "layer", None), getattr(ctrl.slave, "layer", None)
    compiled = system.compiled
    reason = None
    end = n
    for k in range(n):
        r = rec[k]
        if not compiled:  # the signals at the tick's start, as the kernel records them
            if layer_m is not None:
                r[md : md + 4] = layer_m.z_d
            if layer_s is not None:
                r[sd : sd + 4] = layer_s.z_d
            if predictive:
                r[zh : zh + 8] = ctrl.master.zhat
        try:
            tick = system.tick()
        except Unstable as err:
            reason = str(err)
            r[:] = np.nan
            break
        t = tick.t
        if compiled:
            r[:] = system.tick_record
        else:
            r[0] = t
            for at, name in pairs:
                r[at : at + 2] = getattr(tick, name)
            packet_m, packet_s = tick.packet_m, tick.packet_s
            r[ages[0]] = np.nan if packet_m is None else t - packet_m.time
            r[ages[1]] = np.nan if packet_s is None else t - packet_s.time
            r[ages[2]] = fwd.delay(k)
            r[ages[3]] = bwd.delay(k)
        reason = instability(state_norm_sq(tick.q_m, tick.dq_m, tick.q_s, tick.dq_s), t)
        if reason is not None:
            break
        if observe is not None and observe(system, tick):
            end = k + 1  # ended by the observer
            break
    out = record_series(rec[:end], predictive)
    ctrl = system.controller  # (a compiled system's halves read its row)
    info = {
        "stopped_early": reason is not None,
        "termination_reason": reason or "",
        # the halves' own gains (a user's Controller object may differ from the config's):
        # the network energy inverts their target dynamics (summarize_series)
        "gains": (getattr(ctrl.master, "gains", None), getattr(ctrl.slave, "gains", None)),
        "master": ctrl.master.info(),
        "slave": ctrl.slave.info(),
        "operator": system.operator.info() if hasattr(system.operator, "info") else {},
    }
    return out, info


def summarize_series(
    sc: str | Scenario, series, free, duration: float, whole: bool = False, config=None,
    gains=None,
) -> dict[str, Any]:  # fmt: skip
    """The metrics of one run's ``series`` (and its ``T = 0`` partner ``free``, or None) with
    the scenario's windows: the row :func:`run_scenario` reports, for other recorders.
    ``whole``: measure over the whole series instead (driven and, with a wall, contact window;
    no release), for a run that follows no script, e.g. a person's (:mod:`teleop_gym.play`).
    ``config``: the run's :class:`~teleop_gym.config.TeleopConfig`, whose gains, tick, wall
    and arms the network energy and the stiffnesses need (NaN without it; the wall and arms
    default to the scenario's and the nominal arm). ``gains``: ``(master, slave)``
    :class:`~teleop_gym.control.Gains` of the halves that ran, when they are not the config's
    (a user's Controller object); None entries: the network energy is NaN."""
    sc = get_scenario(sc)
    s = dict(series)
    keep = np.isfinite(s["q_s"]).all(axis=1)
    if not keep.any():  # unstable from the first tick: nothing to measure
        summary = {k: math.nan for k in (*metrics.SUMMARY_KEYS, *metrics.OUTCOME_KEYS)}
        summary.update(stable=False, simulated_s=float(duration))
        return summary
    if not keep.all():  # (a stable run keeps every tick: no copy of its series)
        s = {k: v[keep] for k, v in s.items()}
    end = s["t"][-1]  # the last sample measured (a run that stopped early ends there)
    if free is not None:
        whole_run = keep.all() and len(free["q_m"]) == len(keep)
        s["q_m_free"] = free["q_m"] if whole_run else free["q_m"][keep]
        s["q_s_free"] = free["q_s"] if whole_run else free["q_s"][keep]
    if "zhat" in s:
        s["z"] = np.concatenate([s["z_md"], s["z_sd"]], axis=1)
    driven = (sc.driven_window[0], min(sc.driven_window[1], end))
    t_release = sc.t_release if sc.t_release is not None and end - sc.t_release >= 5.0 else None
    contact = None
    if sc.contact_window is not None and sc.contact_window[0] < end:
        contact = (sc.contact_window[0], min(sc.contact_window[1], end))
    if whole:
        driven, t_release = (float(s["t"][0]), end), None
        contact = driven if sc.contact else None
    wall_distance, params, dt = (sc.wall_distance if sc.contact else None), None, None
    if config is not None:
        wall_distance = config.wall_distance if config.wall else None
        params, dt = (config.master_params, config.slave_params), config.dt
        g_m, g_s = (config.gains, config.gains) if gains is None else gains
        if ("z_md" in s and g_m is not None and g_s is not None
                and np.isfinite(s["z_md"]).all() and np.isfinite(s["z_sd"]).all()):  # fmt: skip
            s["tau_md"] = metrics.coupling_torque(s["z_md"], s["tau_op"], g_m.Mbar_m, g_m.Bbar_m,
                                                  dt, 1.0)  # fmt: skip
            s["tau_sd"] = metrics.coupling_torque(s["z_sd"], s["tau_env"], g_s.Mbar_s, g_s.Bbar_s,
                                                  dt, -1.0)  # fmt: skip
    summary = metrics.summarize(
        {k: s[k] for k in _SUMMARY_INPUTS if k in s},
        window=driven,
        t_release=t_release,
        contact_window=contact,
        wall_distance=wall_distance,
        params=params,
        dt=dt,
        growth_window=None if whole else growth_window(sc, end),
    )
    summary["stable"] = bool(summary["stable"]) and bool(keep.all())
    summary["simulated_s"] = float(duration)
    return summary


def growth_window(sc: Scenario, end: float) -> tuple[float, float] | None:
    """The window over which :func:`teleop_gym.metrics.outcome` looks for a growing ``|X|``:
    the scenario's longest phase (the push, or the free motion), where the operator's input is
    stationary, cut at ``end`` (s); None (the driven window) when no phase lasts 3 s."""
    phases = [(min(p.t_end, end) - p.t_start, p.t_start, min(p.t_end, end)) for p in sc.phases
              if p.kind not in ("release",) and p.t_start < end]  # fmt: skip
    if not phases or max(phases)[0] < 3.0:
        return None
    _, start, stop = max(phases)
    return (start, stop)


_SUMMARY_INPUTS = (
    "t", "q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env", "zhat", "z", "q_m_free", "q_s_free",
    "z_md", "z_sd", "tau_md", "tau_sd",
)  # fmt: skip
