# Shared pieces of the baselines: config loading, env construction, reward wrappers, rollouts.
"""Config, environments and rollouts shared by :mod:`baselines.train`, :mod:`baselines.evaluate`
and :mod:`baselines.policies`.

Rollouts sample the plant once per agent step (``agent_dt``, 50 ms for the shipped models) and
feed :mod:`teleop_gym.metrics` through the same summary as :func:`teleop_gym.runner.run_scenario`,
so the columns match the benchmark's; the 1 kHz runner samples more finely, so compare learned
rows with the zero-residual rows computed here, not with the runner's numbers.
"""

from __future__ import annotations

import copy
import math
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import teleop_gym
from teleop_gym import checks
from teleop_gym.arm import ArmParams, forward_kinematics
from teleop_gym.runner import summarize_series  # the benchmark's windows and metrics

HERE = Path(__file__).resolve().parent
HYPERPARAMS = HERE / "hyperparams"
MODELS = HERE / "models"
RESULTS = HERE / "results"
ALGOS = ("ppo", "sac")
RESERVED = (
    "n_timesteps",
    "policy",
    "env_kwargs",
    "reward",
    "eval",
    "n_envs",
    "normalize",
    "frame_stack",
)
# the ``reward`` options of a config: training-side wrappers around the env's own reward
REWARD_OPTIONS = (
    "delay_free_weight",
    "termination_penalty",
    "precision",
    "task_error_cap",
    "task_precision",
)

Policy = Callable[[np.ndarray], np.ndarray]


def load_config(algo: str, env_id: str, key: str, path: str | Path | None = None) -> dict:
    """The hyperparameters of ``algo`` for ``env_id`` and config ``key`` (a role, maybe
    ``role_variant``) from ``hyperparams/<algo>.yml`` (or ``path``)."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    path = HYPERPARAMS / f"{algo}.yml" if path is None else Path(path)
    with open(path) as fh:
        table = yaml.safe_load(fh)
    if env_id not in table:
        raise ValueError(f"{path} has no entry for env id {env_id!r}; it has {sorted(table)}")
    if key not in table[env_id]:
        raise ValueError(
            f"{path}[{env_id!r}] has no config {key!r}; it has {sorted(table[env_id])}"
        )
    return copy.deepcopy(table[env_id][key])


def role_of(key: str) -> str:
    """``"residual_pd" -> "residual"``: the config key's role."""
    return key.split("_")[0]


class DelayFreeDeviationReward(gym.Wrapper):
    """Adds ``-w |[q_m - q_m^free; q_s - q_s^free]|`` (rad) per step to the reward.

    The delay-free twin (same scenario, controller, operator and seed, ``T = 0``, zero action;
    docs/design.md section 8) is played once per reset and cached: without operator noise or targets
    it is the same every episode, so it costs one episode in all.
    """

    def __init__(self, env: gym.Env, make_twin: Callable[[], gym.Env], weight: float = 1.0):
        super().__init__(env)
        self.make_twin, self.weight = make_twin, float(weight)
        self._cache: dict[Any, np.ndarray] = {}
        self._free = np.zeros((0, 4))
        self._k = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        key = None
        if base.operator_noise > 0 or base.target is not None:
            key = (seed, None if base.target is None else tuple(np.ravel(base.target)))
        if key not in self._cache:
            self._cache[key] = free_trajectory(self.make_twin, seed, base.target)
        self._free, self._k = self._cache[key], 0
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        # TODO(info): both arms' joint angles after the step are not in info (only |q_m - q_s|
        # of the step's last tick); read info["q_m"], info["q_s"] once the env returns them.
        q_m, _, q_s, _ = self.env.unwrapped.system.plant.state()
        free = self._free[min(self._k, len(self._free) - 1)]
        dev = float(np.linalg.norm(np.concatenate([q_m, q_s]) - free))
        self._k += 1
        term = -self.weight * dev if math.isfinite(dev) else 0.0
        info["reward_terms"] = {**info.get("reward_terms", {}), "delay_free": term}
        return obs, reward + term, terminated, truncated, info


class TerminationPenalty(gym.Wrapper):
    """On termination (instability) subtracts ``penalty`` for the terminating step and for
    every step the episode would still have had, so that blowing up never pays better than
    finishing with a reward of ``-penalty`` per step.

    The wrapper counts its own steps since :meth:`reset`: terminating at the ``k``-th step
    (1-based) subtracts ``penalty * (horizon - k + 1)``, where ``horizon`` is the episode
    length in steps (the env's ``n_steps``, capped by the registration's
    ``max_episode_steps``). ``info["reward_terms"]["termination"]`` holds the amount
    subtracted (<= 0), so the reward stays the sum of its terms. Truncation and ordinary steps
    pass through unchanged.
    """

    def __init__(self, env: gym.Env, penalty: float = 1.0):
        super().__init__(env)
        self.penalty = float(penalty)
        if not (math.isfinite(self.penalty) and self.penalty >= 0):
            raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
        limits = [getattr(env.unwrapped, "n_steps", None)]
        if env.spec is not None:
            limits.append(env.spec.max_episode_steps)
        limits = [int(n) for n in limits if n is not None]
        if not limits:
            raise ValueError(
                "TerminationPenalty needs the episode length: an env with n_steps or a "
                "registration with max_episode_steps"
            )
        self.horizon = min(limits)
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._steps = 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        if terminated:
            left = max(0, self.horizon - self._steps)  # steps the episode no longer plays
            term = -self.penalty * (left + 1)
            reward += term
            info["reward_terms"] = {**info.get("reward_terms", {}), "termination": term}
        return obs, reward, terminated, truncated, info


def free_trajectory(make_twin: Callable[[], gym.Env], seed: int | None, target: Any) -> np.ndarray:
    """``[q_m, q_s]`` (rad) after every step of the delay-free twin with zero action."""
    twin = make_twin()
    try:
        options = None if target is None else {"target": target}
        twin.reset(seed=seed, options=options)
        rows = []
        zero = np.zeros(twin.action_space.shape, dtype=np.float32)
        while True:
            _, _, terminated, truncated, _ = twin.step(zero)
            # TODO(info): info["q_m"], info["q_s"] (joint angles after the step), not in info yet
            q_m, _, q_s, _ = twin.unwrapped.system.plant.state()
            rows.append(np.concatenate([q_m, q_s]))
            if terminated or truncated:
                return np.array(rows)
    finally:
        twin.close()


def make_env(env_id: str, env_kwargs: dict | None = None, reward: dict | None = None) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)`` with the reward wrappers of ``reward``
    (``delay_free_weight``, ``termination_penalty``)."""
    env_kwargs = dict(env_kwargs or {})
    reward = dict(reward or {})
    unknown = sorted(set(reward) - set(REWARD_OPTIONS))
    if unknown:
        raise ValueError(f"unknown reward option(s) {unknown}, expected some of {REWARD_OPTIONS}")
    env = gym.make(env_id, **env_kwargs)
    _check_task_options(reward, env.unwrapped.role, env.unwrapped.task)
    if reward.get("delay_free_weight"):
        twin_kwargs = {**env_kwargs, "delay": 0.0}
        if role_of(env_kwargs.get("role", env.unwrapped.role)) == "operator":
            twin_kwargs["role"] = "residual"  # the scripted operator drives the twin
        env = DelayFreeDeviationReward(
            env, lambda: gym.make(env_id, **twin_kwargs), reward["delay_free_weight"]
        )
    if reward.get("precision"):
        env = PrecisionReward(env, **reward["precision"])
    if reward.get("task_error_cap") is not None:
        env = TaskErrorCap(env, reward["task_error_cap"])
    if reward.get("task_precision"):
        env = TaskPrecision(env, **reward["task_precision"])
    if reward.get("termination_penalty"):
        env = TerminationPenalty(env, reward["termination_penalty"])
    return env


def make_vec_env(
    env_id: str,
    n_envs: int,
    seed: int,
    env_kwargs: dict | None = None,
    reward: dict | None = None,
    monitor: str | None = None,
):
    """``n_envs`` envs of ``env_id`` on the batched engine as one stable-baselines3 ``VecEnv``
    (``gym.make_vec`` with the vector entry point, :class:`teleop_gym.sb3.SB3VecEnv`, a
    ``VecMonitor`` writing ``monitor``), env ``i`` seeded ``seed + i``; ``reward`` as
    :func:`make_env`, where ``termination_penalty`` is :class:`VecTerminationPenalty` and
    ``delay_free_weight`` is refused (it needs a delay-free twin per env, a per-env feature)."""
    from teleop_gym.sb3 import SB3VecEnv
    from teleop_gym.vector import TeleopVectorEnv

    reward = dict(reward or {})
    unknown = sorted(set(reward) - set(REWARD_OPTIONS))
    if unknown:
        raise ValueError(f"unknown reward option(s) {unknown}, expected some of {REWARD_OPTIONS}")
    if reward.get("delay_free_weight"):
        raise ValueError(
            "reward delay_free_weight needs a delay-free twin of every env, which the batched "
            f"engine does not run: train with n_envs = 1, actual n_envs: {n_envs!r}"
        )
    venv = gym.make_vec(env_id, num_envs=int(n_envs), vectorization_mode="vector_entry_point",
                        **dict(env_kwargs or {}))  # fmt: skip
    venv = venv if isinstance(venv, TeleopVectorEnv) else venv.unwrapped
    _check_task_options(reward, venv.role, venv.task)
    return wrap_vec_env(SB3VecEnv(venv, seed=seed), venv.obs_layout, venv.n_steps, reward,
                        monitor)  # fmt: skip


def wrap_vec_env(env, obs_layout, horizon: int, reward: dict, monitor: str | None = None):
    """The wrappers of a training ``VecEnv``, innermost first: ``VecMonitor`` (writing
    ``monitor``), ``VecPrecisionReward``, ``VecTaskErrorCap``, ``VecTaskPrecision`` and
    ``VecTerminationPenalty`` (``horizon`` steps an episode) as ``reward`` asks. The training
    env and, behind VecNormalize, its evaluation env get the same chain (SB3 copies the
    statistics wrapper by wrapper)."""
    from stable_baselines3.common.vec_env import VecMonitor

    env = VecMonitor(env, filename=monitor)
    if reward.get("precision"):
        env = VecPrecisionReward(env, obs_layout, **reward["precision"])
    if reward.get("task_error_cap") is not None:
        env = VecTaskErrorCap(env, reward["task_error_cap"])
    if reward.get("task_precision"):
        env = VecTaskPrecision(env, **reward["task_precision"])
    if reward.get("termination_penalty"):
        env = VecTerminationPenalty(env, reward["termination_penalty"], horizon)
    return env


def _vec_wrapper_base():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    return VecEnvWrapper


class VecTerminationPenalty:
    """:class:`TerminationPenalty` for a stable-baselines3 ``VecEnv``: an env that terminates
    (not truncates) at its ``k``-th step loses ``penalty * (horizon - k + 1)``; each env's step
    count restarts at its autoreset. ``info["reward_terms"]["termination"]`` holds the amount.
    Built lazily (SB3 is the ``rl`` extra): ``VecTerminationPenalty(venv, penalty, horizon)``."""

    def __new__(cls, venv, penalty: float, horizon: int):
        base = _vec_wrapper_base()

        class _Penalty(base):
            def __init__(self, venv, penalty, horizon):
                super().__init__(venv)
                self.penalty = float(penalty)
                if not (math.isfinite(self.penalty) and self.penalty >= 0):
                    raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
                self.horizon = int(horizon)
                self._steps = np.zeros(self.num_envs, dtype=np.int64)

            def reset(self):
                self._steps[:] = 0
                return self.venv.reset()

            def step_wait(self):
                obs, reward, done, infos = self.venv.step_wait()
                self._steps += 1
                reward = np.array(reward, dtype=np.float32)
                for i in np.flatnonzero(done):
                    if not infos[i].get("TimeLimit.truncated", False):
                        cut = self.penalty * (self.horizon - self._steps[i] + 1)
                        reward[i] -= cut
                        infos[i].setdefault("reward_terms", {})["termination"] = -cut
                    self._steps[i] = 0
                return obs, reward, done, infos

        return _Penalty(venv, penalty, horizon)


def normalization_card(venv) -> dict:
    """What a policy trained behind SB3's ``VecNormalize`` needs to see its observations as
    in training: the running mean and variance at the end of training, the clip and epsilon
    (the model card keeps them, so a shipped model needs no pickle beside it)."""
    return {
        "mean": np.asarray(venv.obs_rms.mean, dtype=float).tolist(),
        "var": np.asarray(venv.obs_rms.var, dtype=float).tolist(),
        "clip_obs": float(venv.clip_obs),
        "epsilon": float(venv.epsilon),
    }


def normalize_observation(obs: np.ndarray, stats: dict) -> np.ndarray:
    """``VecNormalize``'s observation transform with the frozen ``stats`` of
    :func:`normalization_card`: ``clip((obs - mean) / sqrt(var + epsilon), +-clip_obs)``."""
    mean, var = np.asarray(stats["mean"]), np.asarray(stats["var"])
    out = (np.asarray(obs, dtype=float) - mean) / np.sqrt(var + stats["epsilon"])
    return np.clip(out, -stats["clip_obs"], stats["clip_obs"]).astype(np.float32)


def _log_weights(option: str, weight, scale) -> tuple[float, float]:
    """The ``weight`` and ``scale`` of a log shaping option, each a number > 0."""
    return (checks.positive(f"reward {option} weight", weight),
            checks.positive(f"reward {option} scale", scale))  # fmt: skip


def _precision_indices(obs_layout) -> tuple[list[int], list[int]]:
    layout = list(obs_layout)
    missing = [k for k in ("x_m1", "x_m2", "target1", "target2") if k not in layout]
    if missing:
        raise ValueError(f"reward precision needs the operator's observation {missing}")
    tip = [layout.index("x_m1"), layout.index("x_m2")]
    return tip, [layout.index("target1"), layout.index("target2")]


def precision_term(obs: np.ndarray, tip, target, weight: float, scale: float) -> np.ndarray:
    """``-weight * log(1 + d / scale)``, ``d`` the master tip's distance (m) to the target in
    the observation(s) ``obs`` (the reach shaping of :class:`PrecisionReward`)."""
    obs = np.asarray(obs, dtype=float)
    d = np.linalg.norm(obs[..., tip] - obs[..., target], axis=-1)
    return -weight * np.log1p(d / scale)


class _RewardTerm(gym.Wrapper):
    """A training-side reward term: ``term(obs, info)`` of each step (``obs`` the step's
    observation) is stored as ``info["reward_terms"][key]``, replacing a term of that name
    the env already has (the reward changes by the difference), so the terms still sum to the
    reward. :func:`_vec_reward_term` is the same for a ``VecEnv``."""

    key = ""

    def term(self, obs, info) -> float:
        raise NotImplementedError

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        terms = dict(info.get("reward_terms", {}))
        new = float(self.term(obs, info))
        reward = reward + (new - terms.get(self.key, 0.0))
        info["reward_terms"] = {**terms, self.key: new}
        return obs, reward, terminated, truncated, info


def _vec_reward_term(venv, key: str, term):
    """:class:`_RewardTerm` for a stable-baselines3 ``VecEnv``: ``term(after, infos)`` gives
    every env's term, ``after`` the observations the step ended on (an env that just reset:
    its terminal observation). Built lazily (SB3 is the ``rl`` extra)."""
    base = _vec_wrapper_base()

    class _Term(base):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, reward, done, infos = self.venv.step_wait()
            after = np.array(obs, dtype=float)
            for i in np.flatnonzero(done):
                after[i] = infos[i].get("terminal_observation", after[i])
            new = term(after, infos)
            old = np.array([info.get("reward_terms", {}).get(key, 0.0) for info in infos])
            for i, info in enumerate(infos):
                info.setdefault("reward_terms", {})[key] = float(new[i])
            reward = (np.asarray(reward, dtype=np.float64) + (new - old)).astype(np.float32)
            return obs, reward, done, infos

    return _Term(venv)


class PrecisionReward(_RewardTerm):
    """Reach shaping: adds ``-weight * log(1 + d / scale)`` per step, ``d`` the distance (m) of
    the master's tip from the target as the operator observes them at the step's end
    (``x_m1, x_m2``, ``target1, target2``). Its slope near the target is ``weight / scale``
    per m where the task term's is constant, so the last centimetre pays; the slave follows
    the master's tip within the coordination error. ``info["reward_terms"]["precision"]``
    holds it. :class:`VecPrecisionReward` is the same for a ``VecEnv``."""

    key = "precision"

    def __init__(self, env: gym.Env, weight: float = 1.0, scale: float = 0.005):
        super().__init__(env)
        self.tip, self.target = _precision_indices(env.unwrapped.obs_layout)
        self.weight, self.scale = _log_weights("precision", weight, scale)

    def term(self, obs, info) -> float:
        return float(precision_term(obs, self.tip, self.target, self.weight, self.scale))


def VecPrecisionReward(venv, obs_layout, weight: float = 1.0, scale: float = 0.005):
    """:class:`PrecisionReward` for a stable-baselines3 ``VecEnv`` (an env that just reset
    is charged on its terminal observation)."""
    tip, target = _precision_indices(obs_layout)
    weight, scale = _log_weights("precision", weight, scale)
    return _vec_reward_term(
        venv, "precision", lambda after, infos: precision_term(after, tip, target, weight, scale)
    )


def _check_task_options(reward: dict, role: str, task) -> None:
    """The task-error options need a task an operator is given: refuse them elsewhere (the
    step's task error is then always 0 and the option would do nothing)."""
    used = [k for k in ("task_error_cap", "task_precision") if reward.get(k) is not None]
    if used and (role != "operator" or task is None):
        raise ValueError(
            f"reward {used} needs an operator task (PredPDTeleopReach-v0 or "
            f"PredPDTeleopPress-v0, role 'operator'), actual role: {role!r}, task: "
            f"{getattr(task, 'name', None)!r}"
        )


def task_error_cap(option) -> tuple[float, float]:
    """The reward option ``task_error_cap``: a number ``cap``, or ``{cap, slope}`` (slope
    0 unless given), as ``(cap, slope)``; refuses anything else by name."""
    spec = option if isinstance(option, dict) else {"cap": option}
    unknown = sorted(set(spec) - {"cap", "slope"})
    if unknown:
        raise ValueError(f"reward task_error_cap takes cap and slope, actual keys: {unknown}")
    return (checks.positive("reward task_error_cap cap", spec.get("cap", 1.0)),
            checks.nonnegative("reward task_error_cap slope", spec.get("slope", 0.0)))  # fmt: skip


def capped_task_term(term, error, cap: float, slope: float = 0.0):
    """The task term ``term = -w * e`` of a step with its error ``e`` counted as
    ``min(e, cap) + slope * max(e - cap, 0)``: ``term`` times that over ``e``."""
    term, error = np.asarray(term, dtype=float), np.asarray(error, dtype=float)
    over = error > cap
    e = np.where(over, error, 1.0)
    return np.where(over, term * (cap + slope * (e - cap)) / e, term)


def _step_values(infos, name: str, key: str | None = None) -> np.ndarray:
    """Every env's ``info[name]`` (or ``info[name][key]``) of a ``VecEnv`` step."""
    return np.array([info[name] if key is None else info[name][key] for info in infos])


class TaskErrorCap(_RewardTerm):
    """A bounded task error: the step's task term ``-w * e`` (``e`` the task's error, mean
    over the step, ``info["task_error"]``) becomes ``-w * (min(e, cap) + slope * max(e - cap,
    0))``. For the press task with ``cap = 1``, the error of not touching the wall: a hard
    press on a low target, whose relative error is several times 1, then costs little more
    than staying away (``slope`` keeps a pull towards the target from above).
    ``info["reward_terms"]["task"]`` holds the new term, so the terms still sum to the
    reward. :class:`VecTaskErrorCap` is the same for a ``VecEnv``."""

    key = "task"

    def __init__(self, env: gym.Env, option=1.0):
        super().__init__(env)
        self.cap, self.slope = task_error_cap(option)

    def term(self, obs, info) -> float:
        terms = info["reward_terms"]
        return float(capped_task_term(terms["task"], info["task_error"], self.cap, self.slope))


def VecTaskErrorCap(venv, option=1.0):
    """:class:`TaskErrorCap` for a stable-baselines3 ``VecEnv`` over the batched engine (its
    infos carry ``task_error`` and ``reward_terms`` per env)."""
    cap, slope = task_error_cap(option)
    return _vec_reward_term(
        venv, "task", lambda after, infos: capped_task_term(
            _step_values(infos, "reward_terms", "task"), _step_values(infos, "task_error"),
            cap, slope),
    )  # fmt: skip


class TaskPrecision(_RewardTerm):
    """Task shaping from the step's task error ``e`` (``info["task_error"]``, the press
    task's relative force error): adds ``-weight * log(1 + e / scale)``. Its slope is
    ``weight / scale`` near the target and falls as ``1 / e`` far from it, so the last few
    per cent pay and a hard press costs only logarithmically more than no contact (``e = 1``).
    ``info["reward_terms"]["task_precision"]`` holds it. :class:`VecTaskPrecision` is the
    same for a ``VecEnv``."""

    key = "task_precision"

    def __init__(self, env: gym.Env, weight: float = 1.0, scale: float = 0.1):
        super().__init__(env)
        self.weight, self.scale = _log_weights("task_precision", weight, scale)

    def term(self, obs, info) -> float:
        return -self.weight * math.log1p(info["task_error"] / self.scale)


def VecTaskPrecision(venv, weight: float = 1.0, scale: float = 0.1):
    """:class:`TaskPrecision` for a stable-baselines3 ``VecEnv`` over the batched engine."""
    weight, scale = _log_weights("task_precision", weight, scale)
    return _vec_reward_term(
        venv, "task_precision",
        lambda after, infos: -weight * np.log1p(_step_values(infos, "task_error") / scale),
    )  # fmt: skip


def frame_stack(hyperparams: dict | None) -> int:
    """The observation history of a config (or a card's ``hyperparams``): ``frame_stack`` k,
    the policy sees its last k observations, oldest first, zeros before the episode's first
    (SB3's ``VecFrameStack``); 1 without it."""
    k = (hyperparams or {}).get("frame_stack")
    k = 1 if k is None else k
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"frame_stack must be an integer >= 1, actual value: {k!r}")
    return k


def zero_policy(obs: np.ndarray) -> np.ndarray:
    """The zero residual (the reference controller alone)."""
    return np.zeros(2, dtype=np.float32)


def rollout(env: gym.Env, policy: Policy, seed: int, options: dict | None = None) -> dict:
    """Play one episode; per-step series of the plant, torques, predictions and task signals."""
    obs, info = env.reset(seed=seed, options=options)
    if callable(getattr(policy, "reset", None)):  # a policy with a history starts afresh
        policy.reset()
    base = env.unwrapped
    # TODO(info): the predictor state (master's zhat, both halves' desired states z_md, z_sd)
    # is not in info; read info["zhat"], info["z_md"], info["z_sd"] once the env returns them
    # (predictive controllers only: their presence says the controller predicts).
    ctrl = base.system.controller
    predictive = hasattr(ctrl.master, "zhat")
    params = base.slave_params or ArmParams()
    rows: dict[str, list] = {k: [] for k in ("t", "q_m", "dq_m", "q_s", "dq_s", "tau_op",
                                            "tau_env", "x_s", "force", "action")}  # fmt: skip
    if predictive:
        rows["zhat"], rows["z_md"], rows["z_sd"] = [], [], []
    terminated = False
    while True:
        action = np.asarray(policy(obs), dtype=np.float32).reshape(2)
        action = np.clip(action, -1.0, 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated:
            break
        # TODO(info): the plant state after the step (q_m, dq_m, q_s, dq_s) is not in info
        q_m, dq_m, q_s, dq_s = base.system.plant.state()
        rows["t"].append(info["t"])
        for name, value in (("q_m", q_m), ("dq_m", dq_m), ("q_s", q_s), ("dq_s", dq_s)):
            rows[name].append(np.array(value, dtype=float))
        rows["tau_op"].append(info["tau_op"])
        rows["tau_env"].append(info["tau_env"])
        rows["x_s"].append(forward_kinematics(params, q_s))
        # TODO(info): the slave tip's contact force (N) after the step is not in info
        rows["force"].append(float(np.linalg.norm(base.system.plant.contact_force())))
        rows["action"].append(action)
        if predictive:
            ctrl = base.system.controller  # (a compiled tick's halves read its row)
            rows["zhat"].append(np.array(ctrl.master.zhat, dtype=float))
            rows["z_md"].append(np.array(ctrl.master.layer.z_d, dtype=float))
            rows["z_sd"].append(np.array(ctrl.slave.layer.z_d, dtype=float))
        if truncated:
            break
    series = {k: np.array(v, dtype=float) for k, v in rows.items()}
    series["terminated"] = bool(terminated)
    series["target"] = base.target
    return series


def summarize_rollout(scenario, series: dict, free: dict | None, duration: float) -> dict:
    """The benchmark's metrics (:data:`teleop_gym.metrics.SUMMARY_KEYS`) of a rollout;
    ``free`` is the delay-free twin's rollout (same seed, zero residual) or None."""
    keys = ("t", "q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env", "zhat", "z_md", "z_sd")
    n = len(series["t"])
    if free is not None:
        n = min(n, len(free["t"]))
    if n < 2:
        return {"stable": False}
    s = {k: series[k][:n] for k in keys if k in series}
    twin = None if free is None else {"q_m": free["q_m"][:n], "q_s": free["q_s"][:n]}
    summary = summarize_series(scenario, s, twin, duration)
    summary["stable"] = bool(summary["stable"]) and not series["terminated"]
    return summary


def versions() -> dict[str, str]:
    """Versions of everything a shipped model depends on."""
    import stable_baselines3
    import torch

    return {
        "python": platform.python_version(),
        "teleop_gym": teleop_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
    }
