# Shipped and trained SB3 models as callables, and their evaluation as benchmark rows.
"""Load learned policies and evaluate them with the benchmark's metrics.

    from baselines.policies import load_residual, evaluate_policy_rows
    policy = load_residual("residual_sac_seed0")          # callable(obs) -> action in [-1, 1]
    rows = evaluate_policy_rows("residual_sac_seed0", delay="case2", seeds=range(1000, 1010))

Rows carry the columns of the benchmark's ``paper_cases.csv`` (:data:`COLUMNS`); ``controller``
reads ``predictive_pd+residual_sac`` (the reference controller plus the learned residual).
Operator policies (``reach_*``, ``press_*``) are compared with the scripted operator by
:func:`evaluate_operator_rows` on the same targets and the same task error.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from teleop_gym.defaults import DT
from teleop_gym.metrics import SUMMARY_KEYS, time_on_stop

from .common import (
    MODELS,
    Policy,
    frame_stack,
    normalize_observation,
    rollout,
    summarize_rollout,
    zero_policy,
)

__all__ = [
    "COLUMNS",
    "OPERATOR_COLUMNS",
    "evaluate_operator_rows",
    "evaluate_policy_rows",
    "list_models",
    "load_card",
    "load_operator",
    "load_policy",
    "load_residual",
    "residual_controller",
]

# the benchmark's paper_cases.csv columns: the run's keys and every summary metric but max |X|
COLUMNS = ("scenario", "controller", "seed", *(k for k in SUMMARY_KEYS if k != "max_abs_X"))
OPERATOR_COLUMNS = (
    "task", "operator", "seed", "target", "task_error", "final_task_error",
    "rms_coordination_error", "stable", "time_on_stop_master", "time_on_stop_slave",
)  # fmt: skip
# env_kwargs that evaluation sets itself, and the batched engine's domain randomisation
# (teleop_gym.vector.RANDOMIZE: a single env evaluates one cell)
TRAINING_ONLY = ("duration", "delay", "delay_choices", "wall_stiffness_range",
                 "mass_scale_range", "operator_noise_range",
                 "operator_amplitude_range")  # fmt: skip
NO_LIMIT = 10**9  # max_episode_steps: the env's own duration ends the episode at any agent_dt
_TWINS: dict[tuple, dict] = {}


def _path(name: str | Path, suffix: str) -> Path:
    path = Path(name)
    if path.suffix in (".zip", ".json"):
        path = path.with_suffix("")
    if not path.parent.parts or str(path.parent) == ".":
        path = MODELS / path
    return path.with_suffix(suffix)


def list_models(role: str | None = None) -> list[str]:
    """Names of the shipped models in ``baselines/models`` (optionally of one role)."""
    names = sorted(p.stem for p in MODELS.glob("*.json"))
    return [n for n in names if role is None or load_card(n)["role"] == role]


def load_card(name: str | Path) -> dict:
    """The model card (JSON next to the zip): command, seed, versions, env_kwargs..."""
    path = _path(name, ".json")
    if not path.exists():
        raise FileNotFoundError(f"no model card {path}; shipped models: {list_models()}")
    return json.loads(path.read_text())


@lru_cache(maxsize=16)
def _load_model(path: str, algo: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo].load(path, device="cpu")


def load_policy(name: str | Path) -> Policy:
    """``callable(obs) -> action`` (deterministic) of the model ``name`` (shipped name or path)."""
    card = load_card(name)
    model = _load_model(str(_path(name, ".zip")), card["algo"])
    stats = card.get("obs_normalization")  # trained behind VecNormalize: its frozen statistics

    stack = frame_stack(card.get("hyperparams"))
    history: list[np.ndarray] = []  # trained behind VecFrameStack: the last `stack` inputs

    def policy(obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if stats is not None:
            obs = normalize_observation(obs, stats)
        if stack > 1:  # oldest first, zeros before the episode's first (VecFrameStack's)
            if not history:
                history.append(np.zeros(stack * obs.size, dtype=np.float32))
            history[0] = np.concatenate([history[0][obs.size :], obs.ravel()])
            obs = history[0]
        action, _ = model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)

    def reset() -> None:
        """Forget the history (a new episode); a no-op without frame stacking."""
        history.clear()

    policy.card = card  # type: ignore[attr-defined]
    policy.reset = reset  # type: ignore[attr-defined]
    return policy


def load_residual(name: str | Path) -> Policy:
    """A residual policy: ``callable(obs) -> action`` for role ``residual`` on the card's side."""
    card = load_card(name)
    if card["role"] != "residual":
        raise ValueError(f"model {name!r} has role {card['role']!r}, not 'residual'")
    return load_policy(name)


def residual_controller(name: str | Path, label: str | None = None,
                        energy_budget: float | None = None):  # fmt: skip
    """The shipped residual ``name`` as a :class:`~teleop_gym.control.Controller`: its card's
    reference controller with the policy on its side, acting every ``agent_dt`` at the card's
    ``max_residual`` scale, as in training; it runs in ``run_scenario`` and the benchmarks.
    ``energy_budget`` (J): behind the safety layer (:class:`~teleop_gym.control.ResidualHalf`:
    the residual never injects more than that); None: unbounded, as trained."""
    from teleop_gym.channel import make_channel
    from teleop_gym.control import make_controller, with_residual

    card = load_card(name)
    if card["role"] != "residual":
        raise ValueError(f"model {name!r} has role {card['role']!r}, not 'residual'")
    kwargs = card["env_kwargs"]
    base = kwargs.get("controller", "predictive_pd")
    ticks = int(round(float(kwargs.get("agent_dt", 0.01)) / DT))
    channel = make_channel(kwargs.get("delay", "case1"))  # the training delay's T+ (wave only)
    rate = max(channel.forward.profile.rate_max, channel.backward.profile.rate_max)
    return with_residual(
        make_controller(base, rate_max=rate),
        load_policy(name),
        side=kwargs.get("side", "slave"),
        scale=kwargs.get("max_residual", (1.0, 0.5)),
        ticks_per_action=ticks,
        name=label or f"{base}+residual_{card['algo']}",
        energy_budget=energy_budget,
    )


def load_operator(name: str | Path) -> Policy:
    """An RL operator: ``callable(obs) -> action`` (``tau_op`` or, with ``operator_space``
    ``"task"``, the tip force, scaled to [-1, 1]) for role ``operator``."""
    card = load_card(name)
    if card["role"] != "operator":
        raise ValueError(f"model {name!r} has role {card['role']!r}, not 'operator'")
    return load_policy(name)


def hand_on_master(policy: Policy, layout: Sequence[str], side: str) -> Policy:
    """A master-side residual that acts only while a hand is on the master: zero wherever the
    master's measured operator torque (``tau_ext1``, ``tau_ext2`` of its view, ``layout``) is
    exactly 0, the scripted operator's release phase (``tau_op`` is exactly 0 there and never
    elsewhere while its noise is on). A dead-man rule from the side's own view: an assist
    that keeps pushing a master nobody holds moves the slave for nobody. The first step of
    an episode sees no torque yet (zeros) and is gated too. ``side``: the residual's."""
    if side != "master" or "tau_ext1" not in layout:
        raise ValueError(
            "the hand-on-master gate needs a master-side residual (its view's tau_ext is the "
            f"operator's torque), actual side {side!r} with observation {list(layout)}"
        )
    i, j = layout.index("tau_ext1"), layout.index("tau_ext2")

    def gated(obs: np.ndarray) -> np.ndarray:
        action = np.asarray(policy(obs), dtype=np.float32)
        if obs[i] == 0.0 and obs[j] == 0.0:
            return np.zeros_like(action)
        return action

    return gated


def _label(card: dict | None, controller: str) -> str:
    if card is None:
        return controller
    config = card["config"].split("_")[0]
    return f"{controller}+{config}_{card['algo']}"


def _delay_label(delay: Any) -> str:
    if isinstance(delay, str):
        return delay
    if isinstance(delay, dict):
        return f"{delay.get('type', 'random')}[{delay.get('t_min', 0)}-{delay.get('t_max')}]"
    return f"const{delay}"


def evaluate_policy_rows(
    policy: str | Path | Policy | None,
    *,
    scenario: str = "case2.1",
    delay: Any = None,
    seeds: Iterable[int] = range(1000, 1010),
    controller: str | None = None,
    operator_noise: float = 0.1,
    duration: float | None = None,
    backend: str = "numpy",
    agent_dt: float | None = None,
    max_residual: Any = None,
    label: str | None = None,
    role: str | None = None,
    side: str | None = None,
    gate: bool = False,
) -> list[dict]:
    """Benchmark rows (:data:`COLUMNS`) of a residual policy, one per seed.

    ``policy``: a shipped model name (its card supplies controller, ``agent_dt``,
    ``max_residual``), a callable, or None for the zero residual. ``role="controller"`` runs a
    callable as the ``side``'s whole controller (a cloned half, :mod:`baselines.offline`).
    ``delay`` defaults to the scenario's; a non-default delay is appended to the ``scenario`` column
    (``case2.1@random[0.2-0.8]``). The delay-free deviation is measured against the same
    controller at ``T = 0`` with zero residual, same seed (docs/design.md section 8).
    ``gate``: the policy acts only while a hand is on the master (:func:`hand_on_master`);
    the label gains ``+gate``.
    """
    card = None
    if isinstance(policy, (str, Path)):
        card = load_card(policy)
        policy = load_residual(policy)
    elif policy is None:
        policy = zero_policy
    env_kwargs: dict[str, Any] = {}
    if card is not None:
        env_kwargs = {k: v for k, v in card["env_kwargs"].items() if k not in TRAINING_ONLY}
    env_kwargs.update(scenario=scenario, backend=backend, operator_noise=operator_noise)
    env_kwargs.setdefault("role", "residual")
    env_kwargs.setdefault("agent_dt", 0.05)
    for key, value in (("controller", controller), ("agent_dt", agent_dt),
                       ("max_residual", max_residual), ("duration", duration),
                       ("role", role), ("side", side)):  # fmt: skip
        if value is not None:
            env_kwargs[key] = value
    env_kwargs.setdefault("controller", "predictive_pd")
    if delay is not None:
        env_kwargs["delay"] = delay
    name = label or _label(card, env_kwargs["controller"])
    # the env truncates at its own duration; the registration's step limit assumes 10 ms steps
    env = gym.make("PredPDTeleop-v0", max_episode_steps=NO_LIMIT, **env_kwargs)
    base = env.unwrapped
    if gate:
        policy = hand_on_master(policy, base.obs_layout, base.side)
        name = label or f"{name}+gate"
    same = delay is None or delay == base.scenario.delay
    column = scenario if same else f"{scenario}@{_delay_label(delay)}"
    rows = []
    try:
        for seed in seeds:
            series = rollout(env, policy, int(seed))
            if "zhat" in series and series["zhat"].shape[-1] != 8:
                # a Smith predictor's zhat is the slave's state alone, not predictive PD's of
                # both arms (what rms_prediction_error compares with z): left out, NaN
                for key in ("zhat", "z_md", "z_sd"):
                    series.pop(key, None)
            free = _twin(env_kwargs, int(seed))
            m = summarize_rollout(base.scenario, series, free, base.duration)
            row = {"scenario": column, "controller": name, "seed": int(seed)}
            for key in COLUMNS[3:]:
                row[key] = m.get(key, math.nan)
            row["stable"] = bool(row["stable"])
            rows.append(row)
    finally:
        env.close()
    return rows


def _twin(env_kwargs: dict, seed: int) -> dict:
    kwargs = {**env_kwargs, "delay": 0.0, "role": "residual"}  # the reference itself at T = 0
    kwargs.pop("max_residual", None)
    kwargs.pop("max_torque", None)
    key = (json.dumps(kwargs, sort_keys=True, default=str), seed)
    if key not in _TWINS:
        twin = gym.make("PredPDTeleop-v0", max_episode_steps=NO_LIMIT, **kwargs)
        try:
            _TWINS[key] = rollout(twin, zero_policy, seed)
        finally:
            twin.close()
    return _TWINS[key]


def _task_errors(task: str, series: dict, target: Any, scenario) -> tuple[float, float]:
    t = series["t"]
    if len(t) == 0:
        return math.nan, math.nan
    end = t[-1]
    if task == "press":
        err = np.abs(series["force"] - float(target)) / float(target)
        window = (t >= scenario.contact_window[0]) & (t <= scenario.contact_window[1])
    else:
        err = np.linalg.norm(series["x_s"] - np.asarray(target, dtype=float), axis=1)
        window = np.ones_like(t, dtype=bool)
    final = t >= end - 2.0
    return float(np.mean(err[window])), float(np.mean(err[final]))


def evaluate_operator_rows(
    policy: str | Path | Policy | None,
    *,
    task: str = "reach",
    seeds: Iterable[int] = range(1000, 1010),
    delay: Any = None,
    backend: str = "numpy",
    agent_dt: float | None = None,
    duration: float | None = None,
    label: str | None = None,
    controller: str | None = None,
) -> list[dict]:
    """Task errors (:data:`OPERATOR_COLUMNS`) of an RL operator, or of the scripted operator
    (``policy=None``), on the targets that ``reset(seed)`` draws.

    ``task_error``: reach, mean tip distance to the target over the episode (m); press, mean
    ``|F - target| / target`` over the scenario's contact window (6-15 s). ``final_task_error``:
    the same over the last 2 s. The scripted operator is the scenario's own, run in role
    ``residual`` with zero action and the same target (``reset(options={"target": ...})``).
    ``delay`` (default: the task's, ``case1``) evaluates under another delay profile.
    ``controller`` (default: the card's, else ``predictive_pd``): the teleoperation scheme
    between operator and slave (the study runs the scripted operator through each classic).
    """
    if task not in ("reach", "press"):
        raise ValueError(f"task must be 'reach' or 'press', got {task!r}")
    env_id = {"reach": "PredPDTeleopReach-v0", "press": "PredPDTeleopPress-v0"}[task]
    card = None
    if isinstance(policy, (str, Path)):
        card = load_card(policy)
        policy = load_operator(policy)
    kwargs: dict[str, Any] = {"backend": backend, "agent_dt": 0.05}
    if card is not None:
        kwargs.update({k: v for k, v in card["env_kwargs"].items() if k not in TRAINING_ONLY})
    for key, value in (("agent_dt", agent_dt), ("duration", duration), ("delay", delay),
                       ("controller", controller)):  # fmt: skip
        if value is not None:
            kwargs[key] = value
    scripted = policy is None
    if scripted:
        kwargs["role"] = "residual"
    name = label or ("scripted" if scripted else f"rl_{card['algo'] if card else 'policy'}")
    sampler = gym.make(env_id, **{**kwargs, "role": "operator"})
    env = gym.make(env_id, **kwargs)
    rows = []
    try:
        for seed in seeds:
            sampler.reset(seed=int(seed))
            target = sampler.unwrapped.target
            series = rollout(
                env, zero_policy if scripted else policy, int(seed), {"target": target}
            )
            err, final = _task_errors(task, series, target, env.unwrapped.scenario)
            coord = (
                np.linalg.norm(series["q_m"] - series["q_s"], axis=1) if len(series["t"]) else []
            )
            rows.append(
                {
                    "task": task,
                    "operator": name,
                    "seed": int(seed),
                    "target": json.dumps(np.round(np.ravel(target), 4).tolist()),
                    "task_error": err,
                    "final_task_error": final,
                    "rms_coordination_error": float(np.sqrt(np.mean(np.square(coord))))
                    if len(coord)
                    else math.nan,
                    "stable": not series["terminated"],
                    **_stop_times(series),
                }
            )
    finally:
        env.close()
        sampler.close()
    return rows


def _stop_times(series: dict) -> dict[str, float]:
    """Time (s) each arm spent on a joint stop, from the rollout's samples (one per agent
    step: each counts for its interval)."""
    if len(series["t"]) == 0:
        return {"time_on_stop_master": math.nan, "time_on_stop_slave": math.nan}
    return {
        "time_on_stop_master": time_on_stop(series["t"], series["q_m"]),
        "time_on_stop_slave": time_on_stop(series["t"], series["q_s"]),
    }
