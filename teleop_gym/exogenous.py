# Open-loop exogenous torques (the paper's Assumption 3) and a run driven by one at the master.
"""Bounded operator torques that do not depend on the state, and a run they drive.

Lemma 2 and Theorem 1 treat the operator's and the environment's torques as bounded
exogenous inputs (Assumption 3). The scripted :class:`~teleop_gym.operator.ImpedanceOperator`
is not one: its torque is a spring-damper on the master's own ``q_m, dq_m``, so it closes a
loop of its own around the master. :class:`BandLimitedTorque` is: a band-limited sum of
sinusoids per joint, drawn from a generator, with ``|tau_j(t)| <= bound_j`` for every ``t``.

:func:`run_open_loop` plays a :class:`~teleop_gym.config.TeleopConfig` with that torque as
``tau_op`` on the master (the operator role of :class:`~teleop_gym.system.Role`, as the
env's ``role="operator"`` applies an agent's torque), records the runner's series
(:func:`teleop_gym.runner.run_config`'s names and NaN rules, without the delay-free partner)
and returns a :class:`~teleop_gym.runner.RunResult` with the runner's metrics, the Lemma 2
certificate of the run's channel included (``metrics["lemma2_certified"]``). Built-in
controllers tick on the compiled kernel (about 1 s per 35 s run on the numpy plant, where
``run_config`` with an operator object ticks the Python objects, a few times slower); the
numbers are the same either way.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import checks

__all__ = ["BandLimitedTorque", "run_open_loop"]


class BandLimitedTorque:
    """``tau_j(t) = sum_i a_ij sin(2 pi f_ij t + phi_ij)``, ``|tau_j(t)| <= bound_j`` (N m).

    ``reset(rng)`` draws ``n_terms`` frequencies per joint uniformly in ``band`` (Hz, both
    ends > 0, so the torque has zero mean), uniform phases, and nonnegative amplitudes that
    sum to ``bound_j`` (the bound is reached only where every term peaks at once). Calling the
    object with a time (s) or an array of times gives shape ``(2,)`` or ``(N, 2)``. It also
    has the operator protocol (``reset``, ``torque(t, q_m, dq_m)``, ``info``), ignoring the
    state, so that :func:`teleop_gym.runner.run_config` accepts it as ``operator``.
    """

    def __init__(self, bound=(1.0, 0.5), n_terms: int = 8, band=(0.05, 1.0)) -> None:
        bound = checks.nonnegative_vector("bound", bound, 2, "N m", broadcast=True)
        self.bound = np.array(bound, dtype=float)
        self.n_terms = checks.count("n_terms", n_terms)
        low, high = (float(v) for v in band)
        if not (0.0 < low <= high and math.isfinite(high)):
            raise ValueError(f"band must be (low, high) Hz with 0 < low <= high, actual value: "
                             f"{band!r}")  # fmt: skip
        self.band = (low, high)
        self._omega = self._phase = self._amp = None

    def reset(self, rng: np.random.Generator) -> None:
        """Draw frequencies, phases and amplitudes from ``rng``."""
        shape = (self.n_terms, 2)
        self._omega = 2.0 * math.pi * rng.uniform(*self.band, shape)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, shape)
        weights = rng.uniform(0.0, 1.0, shape) + 1e-12
        self._amp = weights / weights.sum(axis=0) * self.bound

    def __call__(self, t) -> np.ndarray:
        if self._omega is None:
            raise RuntimeError("BandLimitedTorque: call reset(rng) before sampling it")
        t = np.asarray(t, dtype=float)
        terms = self._amp * np.sin(self._omega * t[..., None, None] + self._phase)
        return np.ascontiguousarray(terms.sum(axis=-2))

    def torque(self, t: float, q_m=None, dq_m=None) -> np.ndarray:
        """``tau_op`` at ``t`` s; the master's state is ignored (open loop)."""
        return self(t)

    def info(self) -> dict[str, Any]:
        return {"bound": self.bound.tolist(), "n_terms": self.n_terms, "band_hz": list(self.band)}


def run_open_loop(config, seed: int = 0, torque: Any = None, compiled: bool = True):
    """Play ``config`` with the open-loop ``tau_op = torque(t)`` on the master.

    ``torque``: a :class:`BandLimitedTorque` (default: ``BandLimitedTorque()``), or any object
    with ``reset(rng)`` and ``__call__(t_array) -> (N, 2)`` N m. ``np.random.default_rng(seed)``
    spawns two children: the first resets the system (channel, halves), the second draws the
    torque. ``compiled=False`` ticks the Python objects (the reference the kernel is held to).
    Returns a :class:`~teleop_gym.runner.RunResult` (series as the runner records them; the
    metrics of :func:`~teleop_gym.runner.summarize_series` plus ``lemma2_certified``; ``info``
    with ``lemma2``, ``stopped_early``, ``termination_reason`` and ``torque``).
    """
    from .config import build_system
    from .control import PredictivePDHalf
    from .metrics import instability, state_norm_sq
    from .runner import RunResult, _lemma2, summarize_series
    from .system import Role, Unstable

    torque = BandLimitedTorque() if torque is None else torque
    system_rng, torque_rng = np.random.default_rng(seed).spawn(2)
    torque.reset(torque_rng)
    n = config.n_ticks
    tau = np.ascontiguousarray(torque(np.arange(n) * config.dt), dtype=float)
    if tau.shape != (n, 2) or not np.isfinite(tau).all():
        raise ValueError(f"torque must give finite (N, 2) N m for N times, got shape {tau.shape}")
    system = build_system(config, operator=None, compiled=compiled)
    role = Role("operator", "master")
    sc = config.scenario
    names = ("q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env", "tau_m", "tau_s")
    out = {name: np.full((n, 2), np.nan) for name in names}
    out["t"] = np.full(n, np.nan)
    out["z_md"] = np.full((n, 4), np.nan)
    out["z_sd"] = np.full((n, 4), np.nan)
    reason = None
    try:
        system.reset(system_rng, sc.q0_master, sc.q0_slave)
        ctrl = system.controller
        predictive = isinstance(ctrl.master, PredictivePDHalf)
        if predictive:
            out["zhat"] = np.full((n, 8), np.nan)
        if system.compiled:
            from .kernels.loop import REC_COLUMNS

            col = {name: i for i, name in enumerate(REC_COLUMNS)}
            md, sd, zh = col["z_md1"], col["z_sd1"], col["zhat1"]
        nan4 = np.full(4, np.nan)
        layer_m = getattr(ctrl.master, "layer", None)
        layer_s = getattr(ctrl.slave, "layer", None)
        for k in range(n):
            if not system.compiled:  # the state at the tick's start, as the kernel records it
                out["z_md"][k] = layer_m.z_d if layer_m is not None else nan4
                out["z_sd"][k] = layer_s.z_d if layer_s is not None else nan4
                if predictive:
                    out["zhat"][k] = ctrl.master.zhat
            try:
                tick = system.tick(tau[k], role)
            except Unstable as err:
                reason = str(err)
                for arr in out.values():
                    arr[k:] = np.nan
                break
            out["t"][k] = tick.t
            for name in names:
                out[name][k] = getattr(tick, name)
            if system.compiled:
                r = system.tick_record
                out["z_md"][k] = r[md : md + 4]
                out["z_sd"][k] = r[sd : sd + 4]
                if predictive:
                    out["zhat"][k] = r[zh : zh + 8]
            reason = instability(state_norm_sq(tick.q_m, tick.dq_m, tick.q_s, tick.dq_s), tick.t)
            if reason is not None:
                break  # (the tick that crossed the bound is kept, as in the runner)
        ctrl = system.controller
        gains = (getattr(ctrl.master, "gains", None), getattr(ctrl.slave, "gains", None))
        lemma2 = _lemma2(system)
        name = ctrl.name
    finally:
        system.close()
    summary = summarize_series(sc, out, None, config.duration, config=config, gains=gains)
    summary["lemma2_certified"] = lemma2["certified"]
    info = {
        "lemma2": lemma2,
        "stopped_early": reason is not None,
        "termination_reason": reason or "",
        "torque": torque.info() if hasattr(torque, "info") else {},
    }
    return RunResult(sc.name, name, int(seed), out, summary, info)
