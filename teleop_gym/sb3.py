# The stable-baselines3 adapter of the vector env (the `rl` extra).
"""``SB3VecEnv``: :class:`teleop_gym.vector.TeleopVectorEnv` as a stable-baselines3 ``VecEnv``.

``SB3VecEnv(num_envs, seed=0, **keywords)`` builds the vector env with the single env's
keywords (and its domain randomisations); ``SB3VecEnv(vector_env)`` wraps one already built.
SB3's conventions, not Gymnasium's: an env whose episode ends is reset within the same
``step_wait`` (its first observation is returned, the last one is in
``info["terminal_observation"]``), ``info["TimeLimit.truncated"]`` says a time limit ended it,
rewards are float32; actions outside ``[-1, 1]`` are clipped, as SB3's policies expect of a
Box action space. Each env's ``info`` also carries ``rms_coordination_error``, ``task_error``,
``reward_terms`` and, when it turned unstable, ``termination_reason``.

This module needs stable-baselines3 (``pip install "teleop_gym[rl]"``); the vector env itself
does not. ``PPO("MlpPolicy", SB3VecEnv(256))`` trains on the batched engine directly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .vector import TeleopVectorEnv, _actions

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # the rl extra
    raise ImportError(
        "teleop_gym.sb3 needs stable-baselines3: pip install 'teleop_gym[rl]' "
        "(see the README for a CPU build of torch)"
    ) from exc

__all__ = ["SB3VecEnv"]


class SB3VecEnv(VecEnv):
    """stable-baselines3 ``VecEnv`` over :class:`~teleop_gym.vector.TeleopVectorEnv`."""

    def __init__(self, env: Any = 1, seed: int | None = None, **kwargs: Any) -> None:
        self.venv = env if isinstance(env, TeleopVectorEnv) else TeleopVectorEnv(env, **kwargs)
        v = self.venv
        super().__init__(v.num_envs, v.single_observation_space, v.single_action_space)
        self._seed = seed
        self._actions = np.zeros((v.num_envs, v.single_action_space.shape[0]))

    def reset(self):
        obs, _ = self.venv.reset(seed=self._seed)
        self._seed = None  # later resets continue each env's generator
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions) -> None:
        self._actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)

    def step_wait(self):
        v = self.venv
        obs, reward, terminated, truncated, info = v._advance(
            _actions(self._actions, v.num_envs, v.single_action_space.shape[0]),
            np.ones(v.num_envs, dtype=bool),
        )
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(v.num_envs)]
        reasons = info.get("termination_reason")
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if reasons is not None and terminated[i]:
                infos[i]["termination_reason"] = reasons[i]
        if done.any():  # SB3's autoreset: in the same step
            v._reset_envs(list(np.flatnonzero(done)), None)
            obs[done] = v._last_obs[done]
        terms = info["reward_terms"]
        for i in range(v.num_envs):
            infos[i]["rms_coordination_error"] = float(info["rms_coordination_error"][i])
            infos[i]["task_error"] = float(info["task_error"][i])
            infos[i]["reward_terms"] = {k: float(x[i]) for k, x in terms.items()}
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]

    def seed(self, seed: int | None = None):
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]
