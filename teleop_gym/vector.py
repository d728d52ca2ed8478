# The vector env over the batched engine, and its adapter to stable-baselines3's VecEnv.
"""``gymnasium.make_vec("PredPDTeleop-v0", num_envs=N, vectorization_mode="vector_entry_point")``.

:class:`TeleopVectorEnv` is a :class:`gymnasium.vector.VectorEnv` of ``N`` copies of
:class:`~teleop_gym.env.PredPDTeleopEnv` stepped together by the batched engine
(:mod:`teleop_gym.batch`, docs/design.md section 15). It takes the single env's keywords and
gives env ``i`` what the single env gives with the same seed and keywords, step by step, to
1e-9 (observations, rewards, terminations, delays; ``tests/test_vector.py``), on the analytic plant
(``backend="numpy"``: the engine has no PyBullet; use ``vectorization_mode="sync"`` for
PyBullet envs). Gymnasium 1.x semantics: ``reset(seed=s)`` seeds env ``i`` with ``s + i``;
autoreset is ``NEXT_STEP`` (the step after an episode ends resets that env and returns its
first observation, reward 0); an env that turns unstable terminates alone, with
``info["termination_reason"]``, and the others go on.

Domain randomisation, per env and episode, drawn from the env's own generator at its reset
(in this order, before the task target):

| keyword | distribution | what it changes |
|---|---|---|
| `delay_choices` | uniform over the list | the channel spec (anything `make_channel` takes) |
| `wall_stiffness_range` | log-uniform on `(lo, hi)` N/m | the wall's contact stiffness |
| `mass_scale_range` | uniform, `(lo, hi)` | the true slave's `m1, m2, I1, I2` (not its estimate) |
| `operator_noise_range` | uniform on `(lo, hi)` N m | the scripted operator's torque noise std |
| `operator_amplitude_range` | uniform on `(lo, hi)` | the free-motion amplitude (cases x.1) |

:class:`teleop_gym.sb3.SB3VecEnv` adapts it to stable-baselines3's ``VecEnv`` (autoreset in
the same step, ``info["terminal_observation"]``, ``TimeLimit.truncated``), so PPO and SAC train
on it directly.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv

from . import checks, metrics
from .arm import ArmParams
from .batch import BatchEngine, _kernel
from .control import OBS_BOUND
from .control.couplings import side_state
from .env import PredPDTeleopEnv
from .terms import operator_view, reward_terms, side_layout, side_view

__all__ = ["RANDOMIZE", "EngineEnv", "TeleopVectorEnv"]

RANDOMIZE = (
    "delay_choices",
    "wall_stiffness_range",
    "mass_scale_range",
    "operator_noise_range",
    "operator_amplitude_range",
)
_ENV_KEYWORDS = tuple(inspect.signature(PredPDTeleopEnv.__init__).parameters)[1:]


class TeleopVectorEnv(VectorEnv):
    """``num_envs`` teleoperators on the batched engine, with the single env's keywords."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    # True in teleop_gym.multiagent's two-agent form: both halves act (the engine's
    # side="both", actions (N, 4): the master's pair, then the slave's) and an env's
    # observation is the master's side observation followed by the slave's
    _both_sides = False

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any):
        unknown = sorted(set(kwargs) - set(_ENV_KEYWORDS) - set(RANDOMIZE))
        if unknown:
            raise ValueError(
                f"unknown keyword(s) {unknown} for the vector env; it takes the env's "
                f"{list(_ENV_KEYWORDS)} and the randomisations {list(RANDOMIZE)}"
            )
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs must be an int >= 1, actual value: {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, actual value: {num_envs!r}")
        randomize = {k: kwargs.pop(k) for k in RANDOMIZE if k in kwargs}
        backend = kwargs.pop("backend", "numpy")
        if backend != "numpy":
            raise ValueError(
                "the vector env runs the batched engine on the analytic plant: backend must be "
                f"'numpy' (for PyBullet use vectorization_mode='sync'), actual value: {backend!r}"
            )
        if kwargs.get("render_mode") is not None:
            raise ValueError(f"the vector env does not render, actual render_mode: "
                             f"{kwargs['render_mode']!r}")  # fmt: skip
        # the single env parses and checks every keyword; it is the template of each env
        self.template = PredPDTeleopEnv(backend="numpy", **kwargs)
        env = self.template
        if env.twin is not None:
            raise ValueError(
                "reward_weights['delay_free'] needs the delay-free twin, which the vector env "
                "does not run; use gymnasium.make for it"
            )
        self.num_envs = int(num_envs)
        self.role, self.side = env.role, env.side
        if self._both_sides:
            if env.role not in ("residual", "controller"):
                raise ValueError(f"both halves act with role 'residual' or 'controller', "
                                 f"actual value: {env.role!r}")  # fmt: skip
            self.side = "both"
        # the sides whose observations an env gives, in order (the operator's is its own)
        self._sides = (0, 1) if self._both_sides else (0 if env.side == "master" else 1,)
        width = 2 * len(self._sides)  # one action pair per half that acts
        self.n_sub, self.agent_dt = env.n_sub, env.agent_dt
        self.n_steps = env.n_steps
        if max_episode_steps is not None:
            self.n_steps = min(self.n_steps, checks.count("max_episode_steps", max_episode_steps))
        self.scales, self.weights = env.scales, env.weights
        if self._both_sides:  # the same pair for each half (multiagent sets one per agent)
            self.scales = np.concatenate([env.scales, env.scales])
        self.task, self.scenario = env.task, env.scenario
        self.obs_layout = env.obs_layout
        # the halves every env runs (the template's): where their state sits in the rows
        self._half_types = tuple(type(h) for h in (env.system.controller.master,
                                                    env.system.controller.slave))  # fmt: skip
        self._randomize = _check_randomize(randomize, env.config)
        base = env.config
        capacity = [base.replace(delay=d) for d in self._randomize.get("delay_choices", ())]
        self.engine = BatchEngine(
            base, self.num_envs, role=env.role, side=self.side, space=env.agent.space,
            accumulate=True, stability_bound=env.stability_bound, capacity=capacity,
        )  # fmt: skip
        self.single_observation_space = env.observation_space
        self.single_action_space = env.action_space
        if self._both_sides:  # "master.q1", ..., "slave.q1", ...: each side's own layout
            ctrl = env.system.controller
            self.obs_layout = [f"{s}.{name}" for s in ("master", "slave")
                               for name in side_layout(ctrl.half(s))]  # fmt: skip
            self.single_observation_space = spaces.Box(
                -OBS_BOUND, OBS_BOUND, (len(self.obs_layout),), np.float32
            )
            self.single_action_space = spaces.Box(-1.0, 1.0, (width,), np.float32)
        n = self.num_envs
        single = self.single_observation_space
        shape = (n, *single.shape)
        self.observation_space = spaces.Box(
            np.broadcast_to(single.low, shape),
            np.broadcast_to(single.high, shape),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(-1.0, 1.0, (n, width), np.float32)
        self._width = width
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._needs_reset = np.ones(n, dtype=bool)
        self._last_obs = np.zeros((n, len(self.obs_layout)), dtype=np.float32)
        self._sum_sq = np.zeros(n)
        self._ticks = np.zeros(n)
        self._stops = np.zeros((n, 2))
        self.render_mode = None
        self._ready = False

    # ---------------------------------------------------------------- gym API

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        options = dict(options or {})
        checks.keys("reset option", options, ["target", "reset_mask"])
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif _is_int(seed):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed) if isinstance(seed, (list, tuple, np.ndarray)) else []
            if len(seeds) != n or not all(s is None or _is_int(s) for s in seeds):
                raise ValueError(f"seed must be an int, None or a list of {n} ints (or None), "
                                 f"actual value: {seed!r}")  # fmt: skip
        mask = options.pop("reset_mask", None)
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != bool:
                raise ValueError(f"reset_mask must be {n} booleans, actual value: {mask!r}")
        ids = range(n) if mask is None else np.flatnonzero(mask)
        for i in ids:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._reset_envs(list(ids), options.get("target"))
        self._ready = True
        return self._observe(), self._reset_info()

    def step(self, actions):
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        a = _actions(actions, self.num_envs, self._width)
        resetting = self._needs_reset.copy()
        if resetting.any():  # NEXT_STEP autoreset: these envs restart and ignore their action
            self._reset_envs(list(np.flatnonzero(resetting)), None)
        obs, reward, terminated, truncated, info = self._advance(a, ~resetting)
        reward[resetting] = 0.0
        terminated[resetting] = False
        truncated[resetting] = False
        self._needs_reset = terminated | truncated
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self.template.close()

    # ---------------------------------------------------------------- engine

    def _reset_envs(self, ids: list[int], target: Any) -> None:
        engine, env = self.engine, self.template
        if target is not None and env.task is None:
            raise ValueError(
                f"reset option 'target' is for the reach and press tasks; scenario "
                f"{self.scenario.name!r} has none, actual value: {target!r}"
            )
        for i in ids:
            rng = self._rngs[i]
            config = self._draw_config(rng)
            if target is not None:
                tgt = env.task.check_target(target, config.slave_params or ArmParams())
            elif self.scenario.target_sampler is not None:
                tgt = self.scenario.sample_target(rng)
            else:
                tgt = self.scenario.target
            engine.reset([i], [rng.spawn(1)[0]], targets=[tgt], configs=[config])
            self._sum_sq[i] = 0.0
            self._ticks[i] = 0.0
            self._stops[i] = 0.0
            self._needs_reset[i] = False
        if ids:  # their first observations, all at once
            self._last_obs[ids] = self._observe(ids)

    def _draw_config(self, rng: np.random.Generator):
        r = self._randomize
        config = self.template.config
        if not r:
            return config
        changes: dict[str, Any] = {}
        if "delay_choices" in r:
            choices = r["delay_choices"]
            changes["delay"] = choices[int(rng.integers(len(choices)))]
        if "wall_stiffness_range" in r:
            lo, hi = r["wall_stiffness_range"]
            changes["wall_stiffness"] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        if "mass_scale_range" in r:
            scale = float(rng.uniform(*r["mass_scale_range"]))
            p = config.slave_params or ArmParams()
            changes["slave_params"] = dataclasses.replace(
                p, m1=p.m1 * scale, m2=p.m2 * scale, I1=p.I1 * scale, I2=p.I2 * scale
            )
        op = dict(config.operator_kwargs)
        if "operator_noise_range" in r:
            op["noise_std"] = float(rng.uniform(*r["operator_noise_range"]))
        if "operator_amplitude_range" in r:
            op["amplitude_scale"] = float(rng.uniform(*r["operator_amplitude_range"]))
        if op != dict(config.operator_kwargs):
            changes["operator_kwargs"] = op
        return config.replace(**changes)

    def _advance(self, a: np.ndarray, active: np.ndarray):
        engine, w, n_sub = self.engine, self.weights, self.n_sub
        L = _kernel()

        engine.acc[:] = 0.0
        engine.step(n_sub, actions=a * self.scales, active=active)
        acc = engine.acc
        n = np.maximum(acc[:, L.ACC_N], 1.0)
        terms = reward_terms(acc[:, L.ACC_COORD], acc[:, L.ACC_FORCE], acc[:, L.ACC_TASK], None,
                             acc[:, L.ACC_APPROACH], n, w, np.einsum("ij,ij->i", a, a))  # fmt: skip
        reward = (
            terms["coordination"]
            + terms["force"]
            + terms["task"]
            + terms["delay_free"]
            + terms["approach"]
        )
        reward = reward + terms["action"]
        self._sum_sq += acc[:, L.ACC_COORD_SQ]
        self._ticks += acc[:, L.ACC_TICKS]
        self._stops += acc[:, [L.ACC_STOP_M, L.ACC_STOP_S]]
        reasons = engine.reasons()
        # the end of the step: |X| of the state the next step starts from (as the env)
        x = engine.F[:, L.F_S : L.F_S + 8]
        e = x[:, 0:2] - x[:, 4:6]
        norm_sq = (e * e).sum(axis=1) + (x[:, 2:4] ** 2).sum(axis=1) + (x[:, 6:8] ** 2).sum(axis=1)
        t = engine.t
        running = engine.status == L.RUNNING
        # metrics.instability's criterion, screened over all envs at once (NaN fails "<")
        unstable = active & running & ~(norm_sq < engine.bound * engine.bound)
        for i in np.flatnonzero(unstable):
            reasons[i] = metrics.instability(float(norm_sq[i]), float(t[i]), engine.bound)
        terminated = (~running | unstable) & active
        truncated = ~terminated & (engine.ticks >= self.n_steps * n_sub) & active
        obs = self._observe()
        obs[terminated] = self._last_obs[terminated]  # the last finite observation
        self._last_obs[~terminated] = obs[~terminated]
        info = self._step_info(terms, reasons, terminated)
        info["task_error"] = acc[:, L.ACC_TASK] / n  # as the single env's
        return obs, reward.astype(np.float64), terminated, truncated, info

    # ---------------------------------------------------------------- views

    def _observe(self, env: int | list[int] | None = None) -> np.ndarray:
        """Each env's observation (the single env's ``_observe``): all envs, one, or a list."""
        from .control import bounded_observation

        L = _kernel()

        eng = self.engine
        if env is None:
            rows = slice(None)
        else:
            rows = slice(env, env + 1) if isinstance(env, int) else np.asarray(env)
        F, I, PI = eng.F[rows], eng.I[rows], eng.PI[rows]
        dt = eng.dt
        t = I[:, L.I_K] * dt
        x = F[:, L.F_S : L.F_S + 8]
        if self.role == "operator":
            rx, age = self._received(0, F, I, t, dt)
            target = np.zeros((len(t), 2))
            ids = range(eng.n) if env is None else [env] if isinstance(env, int) else env
            if self.task is not None:
                target = np.array([self.task.vector(eng.targets[i]) for i in ids])
            params = self.template.master_params
            q = x[:, 0:2]
            q12 = q[:, 0] + q[:, 1]
            tip = np.stack(
                [params.l1 * np.cos(q[:, 0]) + params.l2 * np.cos(q12),
                 params.l1 * np.sin(q[:, 0]) + params.l2 * np.sin(q12)], axis=1
            )  # fmt: skip
            obs = operator_view(q, x[:, 2:4], rx, age, target, tip, params,
                                self.template._rx_force)  # fmt: skip
        else:
            sides = [self._side_view(h, F, I, PI, rows, t, x, dt) for h in self._sides]
            obs = sides[0] if len(sides) == 1 else np.concatenate(sides, axis=1)
        return bounded_observation(obs)

    def _received(self, h: int, F, I, t, dt):
        """The newest packet side ``h`` has received (zeros before the first) and its age (-1
        before the first), in the layout of its half's ``received_fields`` (the template's
        controller is the one every env runs)."""
        L = _kernel()

        size = len(self.template.system.controller.half(("master", "slave")[h]).received_fields)
        link = 1 - h
        stamp = I[:, L.I_LINK + link * L.ILINK_W + L.HELD_STAMP]
        held = F[:, L.F_LINK + link * L.LINK_W + L.HELD :][:, :size]
        none = stamp < 0
        rx = np.where(none[:, None], 0.0, held)
        age = np.where(none, -1.0, t - stamp * dt)
        return rx, age

    def _side_view(self, h: int, F, I, PI, rows, t, x, dt) -> np.ndarray:
        """Side ``h``'s observation (``control.side_observation``) of the envs ``rows``."""
        L = _kernel()

        eng = self.engine
        rx, age = self._received(h, F, I, t, dt)
        if h == 0:
            tau_ext = F[:, L.F_TAU_OP : L.F_TAU_OP + 2]
        else:
            tau_ext = np.empty((len(F), 2))
            L.tau_env_rows(F, eng.PF[rows], tau_ext)
        b = L.F_SIDE + h * L.SIDE_W
        state = side_state(self._half_types[h], F[:, b : b + L.SIDE_W])
        return side_view(
            x[:, 4 * h : 4 * h + 2], x[:, 4 * h + 2 : 4 * h + 4], tau_ext, rx, age, state
        )

    def _reset_info(self) -> dict[str, Any]:
        eng = self.engine
        return {"t": eng.t.copy()}

    def _step_info(self, terms, reasons, terminated) -> dict[str, Any]:
        L = _kernel()

        eng = self.engine
        ticks = np.maximum(self._ticks, 1.0)
        info: dict[str, Any] = {
            "t": eng.t.copy(),
            "reward_terms": {k: np.asarray(v, dtype=float) for k, v in terms.items()},
            "rms_coordination_error": np.where(
                self._ticks > 0, np.sqrt(self._sum_sq / ticks), 0.0
            ),  # fmt: skip
            "time_on_stop": {
                "master": self._stops[:, 0] * eng.dt,
                "slave": self._stops[:, 1] * eng.dt,
            },  # fmt: skip
            "tau_op": eng.F[:, L.F_TAU_OP : L.F_TAU_OP + 2].copy(),
            "tau_m_ref": eng.F[:, L.F_TAU_REF : L.F_TAU_REF + 2].copy(),
            "tau_s_ref": eng.F[:, L.F_TAU_REF + 2 : L.F_TAU_REF + 4].copy(),
        }
        delays = np.empty((eng.n, 2))  # the nominal delays at the next tick, as the env
        L.delays_at(eng.PF, eng.PI, eng.trace_table, eng.ticks.copy(), eng.dt, delays)
        info["delay_forward"], info["delay_backward"] = delays[:, 0], delays[:, 1]
        if terminated.any():
            info["termination_reason"] = np.array(
                [r if r is not None else "" for r in reasons], dtype=object
            )
            info["_termination_reason"] = terminated.copy()
        return info


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _actions(actions: Any, n: int, width: int = 2) -> np.ndarray:
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"actions must be {n} x {width} numbers in [-1, 1], actual value: "
                         f"{actions!r}") from None  # fmt: skip
    if a.shape != (n, width):
        raise ValueError(f"actions must have shape ({n}, {width}), actual shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = sorted({int(i) for i in np.argwhere(~np.isfinite(a))[:, 0]})
        raise ValueError(f"actions must be finite, actual value: non-finite in env(s) {bad}")
    if np.any(np.abs(a) > 1.0 + 1e-6):
        bad = sorted({int(i) for i in np.argwhere(np.abs(a) > 1.0 + 1e-6)[:, 0]})
        raise ValueError(f"actions must lie in [-1, 1], actual value: out of range in env(s) "
                         f"{bad}: {a[bad].tolist()}")  # fmt: skip
    return a


def _check_randomize(randomize: dict, config) -> dict:
    out: dict[str, Any] = {}
    for key, value in randomize.items():
        if value is None:
            continue
        if key == "delay_choices":
            if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or not value:
                raise ValueError(f"delay_choices must be a non-empty list of delay specs, "
                                 f"actual value: {value!r}")  # fmt: skip
            from .channel import make_channel

            for spec in value:
                make_channel(spec)  # a bad spec fails here, naming it
            out[key] = list(value)
            continue
        try:
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"{key} must be a pair (lo, hi), actual value: {value!r}") from None
        positive = key in ("wall_stiffness_range", "mass_scale_range", "operator_amplitude_range")
        low_ok = lo > 0 if positive else lo >= 0
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and low_ok):
            raise ValueError(f"{key} must be finite with {'0 <' if positive else '0 <='} lo <= "
                             f"hi, actual value: {value!r}")  # fmt: skip
        if key == "operator_amplitude_range" and (
            config.scenario.contact or config.scenario.target_sampler is not None
        ):
            raise ValueError(
                "operator_amplitude_range scales the free-motion reference of cases x.1; "
                f"scenario {config.scenario.name!r} has none"
            )
        out[key] = (lo, hi)
    return out


class EngineEnv:
    """One env of the batched engine as a plain :class:`gymnasium.Env` (no autoreset): the
    single env's keywords and numbers, the compiled tick (``gymnasium.utils.env_checker``
    passes on it). Built lazily so that ``gymnasium.Env`` is its base."""

    def __new__(cls, **kwargs: Any):
        return _engine_env_class()(**kwargs)


_ENGINE_ENV = None


def _engine_env_class():
    global _ENGINE_ENV
    if _ENGINE_ENV is not None:
        return _ENGINE_ENV
    import gymnasium as gym

    class _EngineEnv(gym.Env):
        metadata = {"render_modes": []}

        def __init__(self, **kwargs: Any) -> None:
            self.venv = TeleopVectorEnv(1, **kwargs)
            self.observation_space = self.venv.single_observation_space
            self.action_space = self.venv.single_action_space
            self.obs_layout = self.venv.obs_layout
            self._ready = False

        def reset(self, *, seed: int | None = None, options: dict | None = None):
            options = dict(options or {})
            checks.keys("reset option", options, ["target"])
            super().reset(seed=seed)
            self.venv._rngs[0] = self.np_random  # the env's own generator, as the single env
            self.venv._reset_envs([0], options.get("target"))
            self._ready = True
            return self.venv._last_obs[0].copy(), {"t": 0.0}

        def step(self, action):
            if not self._ready:
                raise RuntimeError("call reset() before step(), and again after an episode ends")
            a = _actions(np.asarray(action, dtype=np.float64).reshape(1, -1)
                         if np.ndim(action) == 1 else action, 1)  # fmt: skip
            obs, reward, terminated, truncated, info = self.venv._advance(a, np.ones(1, bool))
            if terminated[0] or truncated[0]:
                self._ready = False
            out = {k: (v[0] if isinstance(v, np.ndarray) else
                       {kk: vv[0] for kk, vv in v.items()}) for k, v in info.items()
                   if not k.startswith("_")}  # fmt: skip
            if not terminated[0]:
                out.pop("termination_reason", None)
            return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), out

        def close(self) -> None:
            self.venv.close()

    _ENGINE_ENV = _EngineEnv
    return _ENGINE_ENV
