# Master and slave as two agents: a PettingZoo ParallelEnv over the single env's system.
"""The teleoperator as two agents, ``"master"`` and ``"slave"`` (PettingZoo's ``ParallelEnv``).

::

    from teleop_gym.multiagent import parallel_env

    env = parallel_env(scenario="case1.2", delay="case1")  # the keywords of gym.make
    obs, infos = env.reset(seed=0)
    obs, rewards, terminated, truncated, infos = env.step({"master": a_m, "slave": a_s})

Each agent is one half of the controller (docs/design.md section 1): it observes only its own
side's measurements, the newest packet its side has received (payload and age) and its half's
state, :func:`~teleop_gym.control.base.side_observation` exactly as the single env's
``residual`` role builds it for that side; it never sees the other side's current state. It
acts with its half's torque: ``action="residual"`` (default) adds ``max_residual * a`` (N m)
to the built-in half's output, ``action="torque"`` replaces it with ``max_torque * a`` (the
built-in half still runs, so its packets and state stay the reference controller's, as the
single env's ``controller`` role). ``action`` may differ per agent: ``{"master": "residual",
"slave": "torque"}``.

Mechanism: the env is a :class:`~teleop_gym.env.PredPDTeleopEnv` (every keyword of
``gym.make("PredPDTeleop-v0", ...)`` but the single agent's ``role`` and ``side``), whose
system runs both halves as :class:`AgentHalf`, the residual hook of
:mod:`teleop_gym.control.residual` with its torque set by the agent; that env's step drives
the ticks, rewards, terminations and ``info``. A half driven by an agent is a user's half, so
the tick runs on the Python objects (the compiled kernel runs built-in halves only); the
numbers are the same to rounding (``tests/test_compiled.py``).

Rewards are the single env's, per agent: the shared terms (coordination, force, task,
delay-free, approach) plus the agent's own action cost ``-w |a|^2``. ``info`` is the same for
both agents (the env's diagnostics: true coordination error, delays, ``tau_m_ref`` and
``tau_s_ref`` being each half's torque before its agent's): a training signal like the reward,
not an observation. :meth:`TeleopParallelEnv.state` is the true global state, for a
centralised critic during training; a policy that reads it at execution breaks the rule.

Vector forms: :class:`TeleopParallelVectorEnv` (both agents, the per-env path),
:class:`TeleopEngineParallelVectorEnv` (both agents on the batched engine, its ``side="both"``:
the same numbers to rounding, many times faster) and :func:`engine_vector_env` (one agent on the
engine, the other half built in); docs/multiagent.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from . import checks
from .control import OBS_BOUND, Controller, Half, side_observation
from .control.residual import ResidualHalf
from .env import PredPDTeleopEnv

try:  # the extra `multiagent`; without it the same API, duck-typed
    from pettingzoo import ParallelEnv as _ParallelBase
except ImportError:  # pragma: no cover - pettingzoo is installed wherever the tests run
    _ParallelBase = object

__all__ = [
    "ACTIONS",
    "AGENTS",
    "AgentHalf",
    "TeleopEngineParallelVectorEnv",
    "TeleopParallelEnv",
    "TeleopParallelVectorEnv",
    "agent_controller",
    "engine_parallel_vector_env",
    "engine_vector_env",
    "parallel_env",
    "parallel_vector_env",
]

AGENTS = ("master", "slave")
ACTIONS = ("residual", "torque")
# the single env's keywords that name its one agent: here there is one agent per side
_SINGLE_AGENT_KEYWORDS = ("role", "side")
_SCALE_KEYWORD = {"residual": "max_residual", "torque": "max_torque"}
_SCALE_DEFAULT = {"residual": (1.0, 0.5), "torque": (10.0, 5.0)}  # PredPDTeleopEnv's, N m


def _held(obs: np.ndarray) -> np.ndarray:  # (never called: an AgentHalf without a policy)
    raise AssertionError("an AgentHalf without a policy takes its action from command()")


def _refuse_single_agent_keywords(kwargs: Mapping[str, Any], hint: str = "") -> None:
    """A ValueError naming the keywords that choose the single env's one agent (``role``,
    ``side``...): the two-agent envs have one agent per side."""
    given = sorted(k for k in _SINGLE_AGENT_KEYWORDS if k in kwargs)
    if given:
        raise ValueError(
            f"keyword(s) {given} choose the single env's one agent; the two-agent env has "
            f"one agent per side, {list(AGENTS)}{hint}, actual value(s): "
            f"{[kwargs[k] for k in given]}"
        )


class AgentHalf(ResidualHalf):
    """A half driven by an agent: the residual hook (:class:`ResidualHalf`) with either
    ``action="residual"`` (``base`` half plus ``scale * a``, N m) or ``action="torque"``
    (``scale * a`` replaces the base half's output; the base half still runs).

    ``policy``: a callable ``obs -> a`` called every ``ticks_per_action`` ticks with the
    side's view (:meth:`observation`), as :class:`ResidualHalf`; or None, and the action is
    set from outside with :meth:`command` (the two-agent env does so every agent step).
    ``reference``: the base half's torque of the latest tick (N m).
    """

    def __init__(
        self,
        base: Half,
        policy: Callable[[np.ndarray], np.ndarray] | None,
        scale,
        ticks_per_action: int,
        action: str = "residual",
    ) -> None:
        if policy is not None and not callable(policy):
            raise ValueError(
                f"policy must be callable obs -> action or None, actual value: {policy!r}"
            )
        super().__init__(base, _held if policy is None else policy, scale, ticks_per_action)
        self.action = checks.choice("action", action, ACTIONS)
        self._driven = policy is not None

    def reset(self, handshake) -> None:
        super().reset(handshake)  # the base half, the newest packet (None), residual 0
        self.reference = np.zeros(2)

    def command(self, action: np.ndarray) -> None:
        """The agent's action for the ticks from now on: 2 numbers in [-1, 1] (clipped)."""
        self._residual = np.clip(action, -1.0, 1.0) * self.scale

    def observation(self, q, dq, tau_ext, t: float) -> np.ndarray:
        """This side's view at the start of the tick at ``t`` (s) from its measured ``q, dq``
        and ``tau_ext``: the single env's ``residual`` role's observation of this side (the
        master's ``tau_op`` of a tick exists only once that tick runs: it sees the one
        measured in the previous tick), the newest packet as of the previous tick."""
        if self.side == "master":
            tau_ext = self._tau_ext_prev
        return side_observation(q, dq, tau_ext, self._packet, t, self.base)

    def act(self, view, packet) -> np.ndarray:
        if self._driven and view.tick % self.ticks_per_action == 0:
            obs = self.observation(view.q, view.dq, view.tau_ext, view.t)
            self.command(checks.vector("policy output", np.ravel(self.policy(obs)), 2))
        reference = self.base.act(view, packet)
        self.reference = reference
        self._packet = packet
        self._tau_ext_prev = view.tau_ext
        if self.action == "residual":
            return reference + self._residual
        return self._residual.copy()


def agent_controller(
    controller: Controller,
    policies: Mapping[str, Callable[[np.ndarray], np.ndarray] | None],
    action: str | Mapping[str, str] = "residual",
    scale: Any = None,
    ticks_per_action: int = 10,
    name: str | None = None,
) -> Controller:
    """``controller`` with each half an :class:`AgentHalf`: ``policies`` maps ``"master"`` and
    ``"slave"`` to a callable ``obs -> a`` (or None: commanded from outside). Played by
    :func:`teleop_gym.runner.run_config` it runs two trained policies at 1 kHz, as the env
    does. ``action``: ``"residual"`` or ``"torque"``, or one per agent; ``scale``: N m per unit
    action (2 numbers, or one pair per agent; default the env's ``max_residual`` (1.0, 0.5) or
    ``max_torque`` (10, 5))."""
    if not isinstance(controller, Controller):
        raise ValueError(f"controller must be a Controller, actual value: {controller!r}")
    policies = dict(checks.keys("policies", policies, AGENTS))
    kinds = _per_agent_actions(action)
    scales = _per_agent("scale", scale, {a: _SCALE_DEFAULT[kinds[a]] for a in AGENTS})
    halves = {
        side: AgentHalf(
            controller.half(side), policies.get(side), scales[side], ticks_per_action, kinds[side]
        )
        for side in AGENTS
    }
    label = name or f"{controller.name}+agents"
    return Controller(halves["master"], halves["slave"], label, zero_delay=controller.zero_delay)


def _per_agent_actions(action: Any) -> dict[str, str]:
    if isinstance(action, str):
        checks.choice("action", action, ACTIONS)
        return dict.fromkeys(AGENTS, action)
    if isinstance(action, Mapping):
        checks.keys("action", action, AGENTS)
        missing = [a for a in AGENTS if a not in action]
        if missing:
            raise ValueError(
                f"action must name one of {list(ACTIONS)} for each agent "
                f"{list(AGENTS)}, missing {missing}: {dict(action)!r}"
            )
        return {a: checks.choice(f"action[{a!r}]", action[a], ACTIONS) for a in AGENTS}
    raise ValueError(
        f"action must be one of {list(ACTIONS)} or a dict of them per agent "
        f"{list(AGENTS)}, actual value: {action!r}"
    )


def _per_agent(name: str, value: Any, default: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """``value`` (2 positive numbers, or a dict of them per agent) as one pair per agent."""
    if value is None:
        value = default
    if isinstance(value, Mapping):
        checks.keys(name, value, AGENTS)
        return {
            a: checks.positive_vector(f"{name}[{a!r}]", value.get(a, default[a]), 2, "N m")
            for a in AGENTS
        }
    pair = checks.positive_vector(name, value, 2, "N m")
    return {a: pair.copy() for a in AGENTS}


def _agent_scales(kwargs: dict[str, Any], kinds: Mapping[str, str]) -> dict[str, np.ndarray]:
    """Each agent's N m per unit action from ``max_residual`` / ``max_torque`` (a pair, or one
    per agent); a per-agent value is taken out of ``kwargs`` (the inner env keeps its own
    default pair)."""
    scales = {}
    for kind, keyword in _SCALE_KEYWORD.items():
        value = kwargs.get(keyword)
        if isinstance(value, Mapping):  # per agent: the inner env takes its default pair
            kwargs.pop(keyword)
        scales[kind] = _per_agent(keyword, value, dict.fromkeys(AGENTS, _SCALE_DEFAULT[kind]))
    return {a: scales[kinds[a]][a] for a in AGENTS}


def _layout(half: Half) -> list[str]:
    """Names of a side's observation entries (the single env's ``obs_layout`` of that side)."""
    return (
        ["q1", "q2", "dq1", "dq2", "tau_ext1", "tau_ext2"]
        + [f"rx_{f}" for f in half.received_fields]
        + ["rx_age"]
        + list(half.state_fields)
    )


class TeleopParallelEnv(_ParallelBase):
    """``"master"`` and ``"slave"`` as two agents of one delayed teleoperator.

    Keywords: ``action`` (``"residual"``, ``"torque"`` or one per agent), and every keyword
    of ``gym.make("PredPDTeleop-v0", ...)`` (:class:`~teleop_gym.env.PredPDTeleopEnv`) except
    ``role`` and ``side``; ``max_residual`` and ``max_torque`` may also be one pair per agent.
    Spaces per agent: ``observation_space(agent)`` a ``Box(-1e4, 1e4, (n,), float32)`` laid
    out as ``obs_layout[agent]``, ``action_space(agent)`` ``Box(-1, 1, (2,), float32)``.
    """

    metadata = {
        "name": "teleop_parallel_v0",
        "render_modes": list(PredPDTeleopEnv.metadata["render_modes"]),
        "render_fps": PredPDTeleopEnv.metadata["render_fps"],
        "is_parallelizable": True,
    }

    def __init__(self, action: str | Mapping[str, str] = "residual", **kwargs: Any) -> None:
        _refuse_single_agent_keywords(kwargs, " (use gym.make for a single agent)")
        self.actions = _per_agent_actions(action)
        self.scales = _agent_scales(kwargs, self.actions)
        # the single env parses every keyword and owns the tick loop, rewards, terminations;
        # its own agent (a residual on the slave) always acts with 0
        self.env = PredPDTeleopEnv(role="residual", side="slave", **kwargs)
        system = self.env.system
        reference = system.controller
        self.controller = agent_controller(
            reference,
            dict.fromkeys(AGENTS),
            self.actions,
            self.scales,
            self.env.n_sub,
            name=f"{reference.name}+agents",
        )
        system.controller = self.controller  # (before any reset: the Python halves tick)
        self.halves = {"master": self.controller.master, "slave": self.controller.slave}
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.obs_layout = {a: _layout(self.halves[a].base) for a in AGENTS}
        self.observation_spaces = {
            a: spaces.Box(-OBS_BOUND, OBS_BOUND, (len(self.obs_layout[a]),), np.float32)
            for a in AGENTS
        }
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in AGENTS}
        self.state_space = spaces.Box(-np.inf, np.inf, (8,), np.float32)
        self.render_mode = self.env.render_mode
        self.agent_dt = self.env.agent_dt
        self.n_steps = self.env.n_steps
        self._zero = np.zeros(2, dtype=np.float32)
        self._obs = {a: np.zeros(self.observation_spaces[a].shape, np.float32) for a in AGENTS}

    # ---------------------------------------------------------------- spaces

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[_agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[_agent(agent)]

    @property
    def unwrapped(self) -> TeleopParallelEnv:
        return self

    @property
    def system(self):
        """The :class:`~teleop_gym.system.TeleopSystem` both agents act in."""
        return self.env.system

    # ---------------------------------------------------------------- API

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Reset the teleoperator (``options``: the single env's, e.g. ``{"target": ...}``;
        PettingZoo's API test passes ``{"options": 1}``, which is ignored)."""
        options = {k: v for k, v in dict(options or {}).items() if k != "options"}
        _, info = self.env.reset(seed=seed, options=options)
        self.agents = list(AGENTS)
        self._observe()
        return self._copy_obs(), {a: dict(info) for a in AGENTS}

    def step(self, actions: Mapping[str, Any]):
        if not self.agents:
            raise RuntimeError("call reset() before step(), and again after an episode ends")
        a = _actions(actions, self.agents)
        for agent in AGENTS:
            self.halves[agent].command(a[agent])
        _, reward, terminated, truncated, info = self.env.step(self._zero)
        terms = info["reward_terms"]  # (its own agent's action cost is 0: it acted with 0)
        shared = reward - terms["action"]
        w = self.env.weights["action"]
        rewards, infos = {}, {}
        info["tau_m_ref"] = self.halves["master"].reference.copy()
        info["tau_s_ref"] = self.halves["slave"].reference.copy()
        for agent in AGENTS:
            cost = -w * float(a[agent] @ a[agent])
            rewards[agent] = float(shared + cost)
            infos[agent] = {**info, "reward_terms": {**terms, "action": cost}}
        if not terminated:  # the last finite observation otherwise
            self._observe()
        done = terminated or truncated
        obs = self._copy_obs()
        term = dict.fromkeys(AGENTS, bool(terminated))
        trunc = dict.fromkeys(AGENTS, bool(truncated))
        if done:
            self.agents = []
        return obs, rewards, term, trunc, infos

    def observe(self, agent: str) -> np.ndarray:
        """``agent``'s newest observation (what the last ``reset`` or ``step`` returned)."""
        return self._obs[_agent(agent)].copy()

    def state(self) -> np.ndarray:
        """The true global state ``(q_m, dq_m, q_s, dq_s)`` (rad, rad/s), float32: for a
        centralised critic while training. No agent observes it."""
        (q_m, dq_m, q_s, dq_s, _), _ = self.env.system.sense()
        return np.concatenate([q_m, dq_m, q_s, dq_s]).astype(np.float32)

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    # ---------------------------------------------------------------- views

    def _observe(self) -> None:
        """Each side's view at the start of the next tick, from its own measurements (sensor
        faults included) and what its half has received: nothing of the other side."""
        system = self.env.system
        true, measured = system.sense()
        if measured is not None:
            true = tuple(measured[k] for k in ("q_m", "dq_m", "q_s", "dq_s", "tau_env"))
        q_m, dq_m, q_s, dq_s, tau_env = true
        t = system.t
        self._obs["master"] = self.halves["master"].observation(q_m, dq_m, None, t)
        self._obs["slave"] = self.halves["slave"].observation(q_s, dq_s, tau_env, t)

    def _copy_obs(self) -> dict[str, np.ndarray]:
        return {a: self._obs[a].copy() for a in AGENTS}


def parallel_env(**kwargs: Any) -> TeleopParallelEnv:
    """The two-agent env (:class:`TeleopParallelEnv`), PettingZoo's ``parallel_env``
    convention: ``action=`` and the keywords of ``gym.make("PredPDTeleop-v0", ...)``."""
    return TeleopParallelEnv(**kwargs)


def _agent(agent: Any) -> str:
    if agent not in AGENTS:
        raise ValueError(f"agent must be one of {list(AGENTS)}, actual value: {agent!r}")
    return agent


def _actions(actions: Any, live: list[str]) -> dict[str, np.ndarray]:
    """One action per live agent: 2 finite numbers in [-1, 1] each."""
    if not isinstance(actions, Mapping):
        raise ValueError(
            f"actions must be a dict agent -> action for the agents {live}, "
            f"actual value: {actions!r}"
        )
    unknown = sorted(set(actions) - set(live), key=str)
    missing = [a for a in live if a not in actions]
    if unknown or missing:
        raise ValueError(
            f"actions must give one action per live agent {live}; missing "
            f"{missing}, unknown {unknown}: {dict(actions)!r}"
        )
    out = {}
    for agent in live:
        value = actions[agent]
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"action of {agent!r} must be 2 numbers in [-1, 1], actual value: {value!r}"
            ) from None
        if a.shape != (2,):
            raise ValueError(
                f"action of {agent!r} must have shape (2,), actual shape {a.shape}: {value!r}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action of {agent!r} must be finite, actual value: {value!r}")
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError(f"action of {agent!r} must lie in [-1, 1], actual value: {value!r}")
        out[agent] = a
    return out


# ---------------------------------------------------------------------------- vector forms


class TeleopParallelVectorEnv:
    """``num_envs`` two-agent envs stepped together, each on its own system (the per-env path:
    any plant, mixed actions, the reference :class:`TeleopEngineParallelVectorEnv` is held
    to; docs/multiagent.md). Observations, rewards, terminations
    and truncations are dicts agent -> array with one row per env; ``step`` takes a dict agent
    -> ``(num_envs, 2)`` actions. Gymnasium's vector semantics, as
    :class:`~teleop_gym.vector.TeleopVectorEnv`: ``reset(seed=s)`` seeds env ``i`` with
    ``s + i``; autoreset ``NEXT_STEP`` (the step after an env's episode ends resets it, ignores
    its actions and returns its first observation with reward 0); an env that turns unstable
    terminates alone. ``infos[agent]`` holds per-env arrays: ``t`` (s),
    ``rms_coordination_error`` (rad, the episode's so far) and, where an env terminated,
    ``termination_reason``."""

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        self.num_envs = checks.count("num_envs", num_envs)
        self.envs = [TeleopParallelEnv(**kwargs) for _ in range(self.num_envs)]
        first = self.envs[0]
        self.possible_agents = list(AGENTS)
        self.agents = list(AGENTS)
        self.obs_layout = first.obs_layout
        self.observation_spaces = first.observation_spaces
        self.action_spaces = first.action_spaces
        self.agent_dt, self.n_steps = first.agent_dt, first.n_steps
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._ready = False

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[_agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[_agent(agent)]

    def reset(self, seed: int | list | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)):
            seeds = [None if seed is None else int(seed) + i for i in range(n)]
        elif isinstance(seed, (list, tuple)) and len(seed) == n:
            seeds = [None if s is None else checks.count("seed", s, minimum=0) for s in seed]
        else:
            raise ValueError(
                f"seed must be an int, None or a list of {n} ints (or None), actual value: {seed!r}"
            )
        rows = [
            env.reset(seed=s, options=options)[0] for env, s in zip(self.envs, seeds, strict=True)
        ]
        self._needs_reset[:] = False
        self._ready = True
        t = np.zeros(n)
        return self._stack(rows), {a: {"t": t.copy()} for a in AGENTS}

    def step(self, actions: Mapping[str, Any]):
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        if not isinstance(actions, Mapping) or set(actions) != set(AGENTS):
            raise ValueError(
                f"actions must be a dict with an array of shape ({n}, 2) for each "
                f"agent {list(AGENTS)}, actual value: {actions!r}"
            )
        batch = {}
        for agent in AGENTS:
            a = np.asarray(actions[agent], dtype=np.float64)
            if a.shape != (n, 2):
                raise ValueError(
                    f"actions[{agent!r}] must have shape ({n}, 2), actual shape {a.shape}"
                )
            batch[agent] = a
        rows, reward = [], {a: np.zeros(n) for a in AGENTS}
        terminated, truncated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        t, rms = np.zeros(n), np.zeros(n)
        reasons = np.full(n, "", dtype=object)
        for i, env in enumerate(self.envs):
            if self._needs_reset[i]:  # NEXT_STEP autoreset: the env's generator continues
                obs, info = env.reset()
                rows.append(obs)
                info = info["master"]
            else:
                obs, r, term, trunc, info = env.step({a: batch[a][i] for a in AGENTS})
                info = info["master"]
                rows.append(obs)
                for agent in AGENTS:
                    reward[agent][i] = r[agent]
                terminated[i], truncated[i] = term["master"], trunc["master"]
                reasons[i] = info.get("termination_reason", "")
            t[i] = info["t"]
            rms[i] = info["rms_coordination_error"]
        self._needs_reset = terminated | truncated
        infos: dict[str, dict[str, Any]] = {}
        for agent in AGENTS:
            infos[agent] = {"t": t.copy(), "rms_coordination_error": rms.copy()}
            if terminated.any():
                infos[agent]["termination_reason"] = reasons.copy()
        term = {a: terminated.copy() for a in AGENTS}
        trunc = {a: truncated.copy() for a in AGENTS}
        return self._stack(rows), reward, term, trunc, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    @staticmethod
    def _stack(rows: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {a: np.stack([row[a] for row in rows]) for a in AGENTS}


def parallel_vector_env(num_envs: int = 1, **kwargs: Any) -> TeleopParallelVectorEnv:
    """:class:`TeleopParallelVectorEnv`: ``num_envs`` two-agent envs, both agents learned."""
    return TeleopParallelVectorEnv(num_envs, **kwargs)


def engine_vector_env(agent: str, num_envs: int = 1, action: str = "residual", **kwargs: Any):
    """One agent's side on the batched engine (:class:`~teleop_gym.vector.TeleopVectorEnv`),
    the other side's half the built-in one: env ``i`` is the two-agent env seeded ``s + i``
    with the other agent acting ``"residual"`` 0 (``tests/test_multiagent.py`` checks it to
    1e-9). ``agent``'s observation and action are the two-agent env's, as fast as the engine
    runs (docs/engine.md); both agents on the engine: :func:`engine_parallel_vector_env`.
    ``backend`` defaults to ``"numpy"`` (the engine's plant)."""
    from .vector import TeleopVectorEnv

    agent = _agent(agent)
    checks.choice("action", action, ACTIONS)
    given = sorted(k for k in _SINGLE_AGENT_KEYWORDS if k in kwargs)
    if given:
        raise ValueError(
            f"keyword(s) {given} are set by engine_vector_env from agent={agent!r} "
            f"and action={action!r}"
        )
    role = "residual" if action == "residual" else "controller"
    kwargs.setdefault("backend", "numpy")
    return TeleopVectorEnv(num_envs, role=role, side=agent, **kwargs)


class TeleopEngineParallelVectorEnv:
    """``num_envs`` two-agent envs on the batched engine, both agents learned: the API of
    :class:`TeleopParallelVectorEnv` (dicts agent -> one row per env, ``(num_envs, 2)``
    actions per agent, Gymnasium's vector semantics: ``reset(seed=s)`` seeds env ``i`` with
    ``s + i``, ``NEXT_STEP`` autoreset, an unstable env terminates alone) and its numbers: env
    ``i`` is :func:`parallel_env` seeded ``s + i`` (rewards, terminations and truncations to
    1e-9, the float32 observations to their rounding, ``tests/test_multiagent.py``), on the
    compiled kernel. Both halves act by one rule (``action="residual"`` or ``"torque"``, the
    engine's ``side="both"``: an action row of 4, the master's pair then the slave's); each
    agent's observation is its side's, read from the engine's arrays as
    :class:`~teleop_gym.vector.TeleopVectorEnv` reads one side's. The keywords are
    :func:`parallel_env`'s and the vector env's (``backend`` ``"numpy"``, the engine's plant;
    the randomisations of :mod:`teleop_gym.vector`). ``infos[agent]``: ``t`` (s),
    ``rms_coordination_error`` (rad) and, where an env terminated, ``termination_reason``."""

    def __init__(
        self, num_envs: int = 1, action: str | Mapping[str, str] = "residual", **kwargs: Any
    ) -> None:
        _refuse_single_agent_keywords(kwargs)
        kinds = _per_agent_actions(action)
        if kinds["master"] != kinds["slave"]:
            raise ValueError(
                "the engine's two-agent form applies one rule to both halves: action must be "
                f"'residual' or 'torque' for both agents (mixed actions run on "
                f"parallel_vector_env), actual value: {action!r}"
            )
        self.actions = kinds
        self.scales = _agent_scales(kwargs, kinds)
        kwargs.setdefault("backend", "numpy")
        role = "residual" if kinds["master"] == "residual" else "controller"
        self.num_envs = checks.count("num_envs", num_envs)
        self.venv = _both_sides_class()(self.num_envs, role=role, side="slave", **kwargs)
        venv = self.venv
        venv.scales = np.concatenate([self.scales["master"], self.scales["slave"]])
        controller = venv.template.system.controller
        self.possible_agents = list(AGENTS)
        self.agents = list(AGENTS)
        self.obs_layout = {a: _layout(controller.half(a)) for a in AGENTS}
        self._split = len(self.obs_layout["master"])
        self.observation_spaces = {
            a: spaces.Box(-OBS_BOUND, OBS_BOUND, (len(self.obs_layout[a]),), np.float32)
            for a in AGENTS
        }
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in AGENTS}
        self.agent_dt, self.n_steps = venv.agent_dt, venv.n_steps
        self._weight = venv.weights["action"]

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[_agent(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[_agent(agent)]

    @property
    def engine(self):
        """The :class:`~teleop_gym.batch.BatchEngine` (``side="both"``) the envs run on."""
        return self.venv.engine

    def reset(self, seed: int | list | None = None, options: dict | None = None):
        obs, info = self.venv.reset(seed=seed, options=options)
        return self._split_obs(obs), {a: {"t": info["t"].copy()} for a in AGENTS}

    def step(self, actions: Mapping[str, Any]):
        n = self.num_envs
        if not isinstance(actions, Mapping) or set(actions) != set(AGENTS):
            raise ValueError(
                f"actions must be a dict with an array of shape ({n}, 2) for each "
                f"agent {list(AGENTS)}, actual value: {actions!r}"
            )
        batch = {a: _agent_batch(a, actions[a], n) for a in AGENTS}
        resetting = self.venv._needs_reset.copy()  # NEXT_STEP: these envs restart, reward 0
        obs, _, terminated, truncated, info = self.venv.step(
            np.concatenate([batch["master"], batch["slave"]], axis=1)
        )
        terms = info["reward_terms"]
        shared = (
            terms["coordination"]
            + terms["force"]
            + terms["task"]
            + terms["delay_free"]
            + terms["approach"]
        )
        reward = {}
        for agent in AGENTS:
            a = batch[agent]
            reward[agent] = shared + -self._weight * np.einsum("ij,ij->i", a, a)
            reward[agent][resetting] = 0.0
        infos: dict[str, dict[str, Any]] = {}
        for agent in AGENTS:
            infos[agent] = {
                "t": info["t"].copy(),
                "rms_coordination_error": info["rms_coordination_error"].copy(),
            }
            if terminated.any():
                infos[agent]["termination_reason"] = info["termination_reason"].copy()
        term = {a: terminated.copy() for a in AGENTS}
        trunc = {a: truncated.copy() for a in AGENTS}
        return self._split_obs(obs), reward, term, trunc, infos

    def state(self) -> np.ndarray:
        """Every env's true global state ``(q_m, dq_m, q_s, dq_s)`` (rad, rad/s), ``(num_envs,
        8)`` float32, for a centralised critic while training; no agent observes it."""
        from .kernels import loop as L

        return self.engine.F[:, L.F_S : L.F_S + 8].astype(np.float32)

    def close(self) -> None:
        self.venv.close()

    def _split_obs(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        k = self._split
        return {"master": obs[:, :k].copy(), "slave": obs[:, k:].copy()}


def _agent_batch(agent: str, value: Any, n: int) -> np.ndarray:
    """``agent``'s actions of ``n`` envs: ``(n, 2)`` finite numbers in [-1, 1]."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"actions[{agent!r}] must be {n} x 2 numbers in [-1, 1], actual value: {value!r}"
        ) from None
    if a.shape != (n, 2):
        raise ValueError(f"actions[{agent!r}] must have shape ({n}, 2), actual shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = sorted({int(i) for i in np.argwhere(~np.isfinite(a))[:, 0]})
        raise ValueError(f"actions[{agent!r}] must be finite, actual value: non-finite in env(s) "
                         f"{bad}")  # fmt: skip
    if np.any(np.abs(a) > 1.0 + 1e-6):
        bad = sorted({int(i) for i in np.argwhere(np.abs(a) > 1.0 + 1e-6)[:, 0]})
        raise ValueError(f"actions[{agent!r}] must lie in [-1, 1], actual value: out of range "
                         f"in env(s) {bad}: {a[bad].tolist()}")  # fmt: skip
    return a


_BOTH_SIDES = None


def _both_sides_class():
    """:class:`~teleop_gym.vector.TeleopVectorEnv` with both halves acting (its
    ``_both_sides``; built lazily, as the vector env imports the engine)."""
    global _BOTH_SIDES
    if _BOTH_SIDES is None:
        from .vector import TeleopVectorEnv

        class _BothSidesVectorEnv(TeleopVectorEnv):
            _both_sides = True

        _BOTH_SIDES = _BothSidesVectorEnv
    return _BOTH_SIDES


def engine_parallel_vector_env(
    num_envs: int = 1, action: str | Mapping[str, str] = "residual", **kwargs: Any
) -> TeleopEngineParallelVectorEnv:
    """:class:`TeleopEngineParallelVectorEnv`: ``num_envs`` two-agent envs on the batched
    engine, both agents learned (``parallel_vector_env``'s API and numbers, the engine's
    speed; docs/multiagent.md)."""
    return TeleopEngineParallelVectorEnv(num_envs, action=action, **kwargs)
