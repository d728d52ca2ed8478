# The delay channel on any Gymnasium environment: observation, action and round-trip wrappers.
"""The project's delay channel (:mod:`teleop_gym.channel`) around any :class:`gymnasium.Env`.

Three wrappers, one rule::

    env = gym.make("Pendulum-v1")
    env = DelayedObservation(env, delay={"type": "sinusoid", "mean": 0.2, "amplitude": 0.1})
    obs, info = env.reset(seed=0)  # info["obs_age"]: how old the observation is, s

* :class:`DelayedObservation` carries each observation from the env to the agent over one
  :class:`~teleop_gym.channel.Link` (the channel's *backward* direction, slave -> master);
* :class:`DelayedAction` carries each action from the agent to the env (the *forward*
  direction, master -> slave);
* :class:`DelayedRoundTrip` does both, over one :class:`~teleop_gym.channel.Channel` built by
  :func:`~teleop_gym.channel.make_channel` (asymmetric directions, a profile shared by both);
* :class:`DelayedVectorEnv` does any of the three around a :class:`gymnasium.vector.VectorEnv`
  (this project's :class:`~teleop_gym.vector.TeleopVectorEnv` included); with
  ``gym.make_vec(..., wrappers=[functools.partial(DelayedObservation, ...)])`` the single
  wrappers also run inside Gymnasium's sync and async vector envs.

Every delay profile, loss model and jitter of :mod:`teleop_gym.channel` works: a delay spec is
anything :func:`~teleop_gym.channel.make_profile` takes (seconds, ``"case1"``, a dict with
``type`` ``constant``, ``sinusoid``, ``random``, ``triangle`` or ``trace``, a CSV path, a
:class:`~teleop_gym.channel.DelayProfile`), a loss spec anything
:func:`~teleop_gym.channel.make_loss` takes (a probability, ``bernoulli``,
``gilbert_elliott``, ``packet_rate``), jitter a bound in s.

**Time.** The wrapped env's step is the channel's tick: reset is tick 0, the ``k``-th call of
``step`` (from 0) sends the agent's action at tick ``k``, steps the env, and sends the new
observation at tick ``k + 1``. The tick length ``dt`` (s) is the ``dt=`` argument, else the
env's ``dt`` attribute (Pendulum, MuJoCo envs), else its ``agent_dt`` (this project's envs),
else ``metadata["dt"]``; with none of them the wrapper refuses with an error that says to pass
``dt=`` (``render_fps`` is a display rate, not the step: Pendulum renders at 30 fps and steps
at 20 Hz). CartPole-v1 has none: pass ``dt=0.02``, its ``tau``. A packet sent at tick ``j``
has arrived at tick ``n`` iff ``j dt + jitter_j <= n dt - T(n dt)`` (to 1e-9 s): a constant
delay of ``k dt`` shows the agent exactly the observation of ``k`` steps ago. With
``packet_period`` (s, a whole number ``m`` of steps) a packet goes out only at ticks
``0, m, 2m, ...``; the steps between send nothing (not counted as lost).

**What the receiver holds** (``hold``):

* ``"newest"`` (default, the channel's own rule and a zero-order hold of the newest arrival):
  every tick the receiver delivers the newest packet (by send stamp) that has arrived so far,
  until a newer one arrives; it never goes back in time. Before the first packet arrives (a
  delay at tick 0, a lost first packet) it delivers ``initial``: for observations the reset
  observation by default (``initial_obs="reset"``, stamp 0: the state at reset is known to
  both sides), or a value you give; for actions ``initial_action``, which defaults to the zero
  action only for a :class:`~gymnasium.spaces.Box` that contains it and must be given for
  every other space (CartPole's action 0 pushes left: it is no neutral action).
* ``"fill"``: a tick on which no packet arrives delivers ``fill`` (``fill_obs`` /
  ``fill_action``, no default: you say what "nothing arrived" looks like, e.g. ``"zeros"``),
  the first ticks included; a tick with arrivals delivers the newest of them. This is the
  zero-filling rule of Gymnasium's ``DelayObservation``, made explicit.

Nothing is ever zero-filled unless you ask for it. ``"zeros"`` as an ``initial`` or ``fill``
value is the zero element of a Box space (refused if the Box does not contain it).

**Time stamps.** Each packet carries its send tick; ``info`` reports, per direction used
(prefix ``obs_`` or ``action_``): ``_stamp`` (send step of what is delivered, ``-1`` for an
``initial`` value you gave or a fill), ``_age`` (s: ``t - stamp dt``, ``-1`` with stamp
``-1``), ``_arrived`` (packets that arrived this tick), ``_sent`` and ``_lost`` (packets sent
and lost since reset) and ``_delay`` (the profile's nominal delay now, s); ``channel_tick``
and ``channel_time`` (s) are the tick of the delivered observation. ``stamp=True`` also
appends the observation's age (s) to a 1-D Box observation (space bound ``[-1, inf)``).

The reward, ``terminated``, ``truncated`` and the env's own ``info`` pass through undelayed:
they are the training signal, not a measurement. Rendering shows the env as it is.

**Seeding.** ``reset(seed=s)`` seeds the env with ``s`` and the channel (profile draws, loss,
jitter) from ``SeedSequence([s, 0x7E1E0])``; later resets without a seed continue both
streams, so a seeded sequence of episodes replays exactly. The wrapper keeps its own copy of
the channel spec (a :class:`~teleop_gym.channel.LossModel` or profile object passed in is
copied), so wrappers never share state.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

from . import checks
from .channel import Channel, Link, make_channel

__all__ = [
    "CHANNEL_SEED_TAG",
    "DelayedAction",
    "DelayedObservation",
    "DelayedRoundTrip",
    "DelayedVectorEnv",
    "channel_rng",
    "resolve_dt",
]

CHANNEL_SEED_TAG = 0x7E1E0  # mixed into the env's seed: the channel's streams are its own
HOLDS = ("newest", "fill")
DIRECTIONS = ("both", "observation", "action")


def channel_rng(seed: int) -> np.random.Generator:
    """The generator a wrapper's channel is reset from after ``reset(seed=seed)``."""
    seed = checks.count("seed", seed, minimum=0)
    return np.random.default_rng(np.random.SeedSequence([seed, CHANNEL_SEED_TAG]))


def resolve_dt(env: gym.Env | VectorEnv, dt: Any = None) -> float:
    """The env's step in seconds: ``dt`` if given, else the unwrapped env's ``dt`` or
    ``agent_dt`` attribute, else ``metadata["dt"]``; a :class:`gymnasium.vector.SyncVectorEnv`
    is asked through its first sub-env. Raises ``ValueError`` when none is found."""
    if dt is not None:
        return checks.positive("dt", dt, "s")
    base = env.unwrapped
    for name in ("dt", "agent_dt"):
        value = getattr(base, name, None)
        if value is not None:
            return checks.positive(f"{type(base).__name__}.{name}", value, "s")
    metadata = getattr(base, "metadata", None) or {}
    if metadata.get("dt") is not None:
        return checks.positive(f"{type(base).__name__}.metadata['dt']", metadata["dt"], "s")
    sub_envs = getattr(base, "envs", None)  # SyncVectorEnv; AsyncVectorEnv's are out of reach
    if isinstance(env, VectorEnv) and sub_envs:
        return resolve_dt(sub_envs[0])
    raise ValueError(
        f"cannot tell the step of {env} in seconds: it has no dt or agent_dt attribute and no "
        "metadata['dt'] (its render_fps is a display rate, not the step); pass dt=... in s, "
        "e.g. dt=0.02 for CartPole-v1 (its tau); actual value: dt=None"
    )


def _packet_every(packet_period: Any, dt: float) -> int:
    """Steps between two packets: 1 without a period, else ``packet_period / dt`` (whole)."""
    if packet_period is None:
        return 1
    period = checks.positive("packet_period", packet_period, "s")
    steps = period / dt
    every = round(steps)
    if every < 1 or abs(steps - every) > 1e-9 * max(1.0, steps):
        raise ValueError(
            f"packet_period must be a whole number of env steps (dt={dt!r} s), "
            f"actual value: {packet_period!r}"
        )
    return int(every)


def _zeros(space: spaces.Space, name: str) -> np.ndarray:
    if not isinstance(space, spaces.Box):
        raise ValueError(
            f"{name}='zeros' needs a Box space, actual space: {space} (give the value itself)"
        )
    value = np.zeros(space.shape, dtype=space.dtype)
    if not space.contains(value):
        raise ValueError(f"{name}='zeros' is outside the space {space}: give a value in it")
    return value


def _value(space: spaces.Space, name: str, given: Any) -> np.ndarray:
    """A user's initial or fill value, flattened as the link carries it."""
    value = given
    if isinstance(given, str) and given == "zeros":
        value = _zeros(space, name)
    elif isinstance(space, spaces.Box):
        try:
            value = np.asarray(given, dtype=space.dtype)
        except (TypeError, ValueError):
            value = None
    if value is None or not space.contains(value):
        raise ValueError(f"{name} must be a value in {space} or 'zeros', actual value: {given!r}")
    return np.asarray(spaces.flatten(space, value), dtype=np.float64)


def _flattenable(space: spaces.Space, what: str) -> None:
    try:
        spaces.flatdim(space)
    except (NotImplementedError, ValueError, TypeError):
        raise ValueError(
            f"the {what} space must be flattenable (Box, Discrete, MultiDiscrete, MultiBinary, "
            f"Dict or Tuple of them) to travel as a packet, actual space: {space}"
        ) from None


class _Direction:
    """One direction in use: its link, the space its payloads unflatten to, what it holds."""

    __slots__ = ("arrived", "every", "fill", "hold", "initial", "link", "payload", "space", "stamp")

    def __init__(self, link: Link, space, hold, initial, fill, every) -> None:
        self.link, self.space, self.hold = link, space, hold
        self.initial, self.fill, self.every = initial, fill, every
        self.payload: np.ndarray | None = None
        self.stamp = -1
        self.arrived = 0

    def start(self, first: np.ndarray | None = None) -> None:
        """Nothing arrived yet: hold ``initial`` (``"reset"``: ``first``, stamp 0)."""
        if isinstance(self.initial, str):  # "reset"
            self.payload, self.stamp = first, 0
        else:
            self.payload, self.stamp = self.initial, -1
        self.arrived = 0

    def carry(self, tick: int, flat: np.ndarray) -> np.ndarray:
        """Send ``flat`` at ``tick`` (on a packet tick), receive; the payload delivered now."""
        link = self.link
        if tick % self.every == 0:
            link.send(tick, flat)
        packet = link.receive(tick)
        arrivals = link.arrivals
        self.arrived = len(arrivals)
        if self.hold == "newest":
            if packet is not None and packet.stamp > self.stamp:
                self.payload, self.stamp = packet.payload, packet.stamp
        elif arrivals:
            self.payload, self.stamp = arrivals[-1].payload, arrivals[-1].stamp
        else:
            self.payload, self.stamp = self.fill, -1
        return self.payload

    def value(self) -> Any:
        return spaces.unflatten(self.space, np.array(self.payload))

    def info(self, prefix: str, tick: int, out: dict) -> None:
        link = self.link
        stamp = self.stamp
        out[f"{prefix}_stamp"] = stamp
        out[f"{prefix}_age"] = (tick - stamp) * link.dt if stamp >= 0 else -1.0
        out[f"{prefix}_arrived"] = self.arrived
        out[f"{prefix}_sent"] = link.n_sent
        out[f"{prefix}_lost"] = link.n_lost
        out[f"{prefix}_delay"] = link.delay(tick)


class _Pipe:
    """The channel state of one env: the two directions (either may be off), tick, seed."""

    def __init__(self, config: _Config) -> None:
        self.config = config
        self.channel: Channel = make_channel(copy.deepcopy(config.spec), config.dt)
        c = config
        self.action = (
            _Direction(
                self.channel.forward,
                c.action_space,
                c.hold,
                c.initial_action,
                c.fill_action,
                c.every,
            )
            if c.directions in ("both", "action")
            else None
        )
        self.obs = (
            _Direction(
                self.channel.backward,
                c.env_observation_space,
                c.hold,
                c.initial_obs,
                c.fill_obs,
                c.every,
            )
            if c.directions in ("both", "observation")
            else None
        )
        self.rng: np.random.Generator | None = None
        self.tick = 0
        self.started = False

    def start(self, obs: Any, seed: int | None) -> Any:
        """After the env's reset: reset the channel, send the reset observation at tick 0."""
        if seed is not None:
            self.rng = channel_rng(seed)
        elif self.rng is None:
            self.rng = np.random.default_rng()
        self.channel.reset(self.rng)
        self.tick = 0
        self.started = True
        if self.action is not None:
            self.action.start()
        if self.obs is None:
            return obs
        flat = np.asarray(spaces.flatten(self.obs.space, obs), dtype=np.float64)
        self.obs.start(flat)
        self.obs.carry(0, flat)
        return self._shown(obs)

    def act(self, action: Any) -> Any:
        """The action the env applies at this tick, the agent's ``action`` sent."""
        if not self.started:
            raise gym.error.ResetNeeded("call reset() before step() on a delay wrapper")
        if self.action is None:
            return action
        space = self.action.space
        if isinstance(space, spaces.Box):
            ok = np.shape(action) == space.shape
        else:
            ok = space.contains(action)
        if not ok:
            raise ValueError(
                f"action must be in the action space {space}, actual value: {action!r}"
            )
        self.action.carry(self.tick, np.asarray(spaces.flatten(space, action), dtype=np.float64))
        return self.action.value()

    def observe(self, obs: Any) -> Any:
        """The observation the agent gets one tick later, the env's ``obs`` sent."""
        self.tick += 1
        if self.obs is None:
            return obs
        self.obs.carry(self.tick, np.asarray(spaces.flatten(self.obs.space, obs), np.float64))
        return self._shown(obs)

    def _shown(self, obs: Any) -> Any:
        value = self.obs.value()
        if self.config.stamp:
            dtype = self.config.observation_space.dtype
            age = (self.tick - self.obs.stamp) * self.config.dt if self.obs.stamp >= 0 else -1.0
            value = np.concatenate([value, np.array([age], dtype=dtype)])
        return value

    def info(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "channel_tick": self.tick,
            "channel_time": self.tick * self.config.dt,
        }
        if self.obs is not None:
            self.obs.info("obs", self.tick, out)
        if self.action is not None:
            # the action applied in the latest step, at the tick it was applied
            self.action.info("action", max(self.tick - 1, 0), out)
        return out


class _Config:
    """The validated arguments of a wrapper, from which each env's pipe is built."""

    def __init__(
        self,
        directions: str,
        spec: Any,
        dt: float,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        packet_period: Any,
        hold: Any,
        initial_obs: Any,
        initial_action: Any,
        fill_obs: Any,
        fill_action: Any,
        stamp: Any,
        names: Mapping[str, str] | None = None,
    ) -> None:
        self.names = dict(names or {})
        self.directions = checks.choice("directions", directions, DIRECTIONS)
        self.dt = dt
        self.hold = checks.choice("hold", hold, HOLDS)
        self.stamp = checks.boolean("stamp", stamp)
        self.every = _packet_every(packet_period, dt)
        self.env_observation_space = observation_space
        self.action_space = action_space
        uses_obs = self.directions in ("both", "observation")
        uses_action = self.directions in ("both", "action")
        self.spec = spec
        make_channel(copy.deepcopy(spec), dt)  # refuse a bad spec now, naming the value
        self.initial_obs = self.fill_obs = self.initial_action = self.fill_action = None
        if uses_obs:
            _flattenable(observation_space, "observation")
            self.initial_obs, self.fill_obs = self._ends(
                observation_space, "obs", initial_obs, fill_obs, allow_reset=True
            )
        if uses_action:
            _flattenable(action_space, "action")
            if initial_action is None and self.hold == "newest":
                if not isinstance(action_space, spaces.Box):
                    name = self.names.get("initial_action", "initial_action")
                    raise ValueError(
                        f"pass {name}=..., the action the env applies before the first action "
                        f"packet arrives: the action space {action_space} has no neutral action "
                        f"to assume; actual value: {name}=None"
                    )
                initial_action = "zeros"
            self.initial_action, self.fill_action = self._ends(
                action_space, "action", initial_action, fill_action, allow_reset=False
            )
        self.observation_space = observation_space
        if self.stamp:
            space = observation_space
            if not uses_obs or not isinstance(space, spaces.Box) or len(space.shape) != 1:
                raise ValueError(
                    "stamp=True appends the observation's age to a 1-D Box observation that "
                    f"travels the channel, actual space: {space} (directions={directions!r})"
                )
            self.observation_space = spaces.Box(
                np.append(space.low, -1.0).astype(space.dtype),
                np.append(space.high, np.inf).astype(space.dtype),
                dtype=space.dtype,
            )

    def _ends(self, space, what, initial, fill, allow_reset):
        """(initial, fill) as flat payloads (initial may stay "reset")."""
        name_i = self.names.get(f"initial_{what}", f"initial_{what}")
        name_f = self.names.get(f"fill_{what}", f"fill_{what}")
        if self.hold == "fill":
            if fill is None:
                raise ValueError(
                    f"hold='fill' needs {name_f}=..., what a tick without an arrival delivers "
                    f"(a value in {space}, or 'zeros'); actual value: {name_f}=None"
                )
            return None, _value(space, name_f, fill)
        if fill is not None:
            raise ValueError(
                f"{name_f} is what hold='fill' delivers; with hold='newest' the receiver holds "
                f"its newest packet instead; actual value: {name_f}={fill!r}"
            )
        if allow_reset and isinstance(initial, str) and initial == "reset":
            return "reset", None
        return _value(space, name_i, initial), None


def _channel_spec(directions: str, delay: Any, loss: Any, jitter: Any) -> dict:
    """A make_channel spec with the one direction in use (the other is never used)."""
    link = {"delay": delay, "loss": loss, "jitter": jitter}
    if directions == "observation":
        return {"forward": 0.0, "backward": link}
    return {"forward": link, "backward": 0.0}


class _ChannelWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """One env, one pipe: see the module docstring."""

    def __init__(
        self,
        env: gym.Env,
        directions: str,
        spec: Any,
        dt: Any,
        names: Mapping[str, str] | None = None,
        **options: Any,
    ) -> None:
        if not isinstance(env, gym.Env):
            raise ValueError(f"env must be a gymnasium.Env, actual value: {env!r}")
        gym.Wrapper.__init__(self, env)
        self.dt = resolve_dt(env, dt)
        self.config = _Config(
            directions,
            spec,
            self.dt,
            env.observation_space,
            env.action_space,
            names=names,
            **options,
        )
        self._pipe = _Pipe(self.config)
        self.observation_space = self.config.observation_space

    @property
    def channel(self) -> Channel:
        """This wrapper's channel: ``forward`` carries actions, ``backward`` observations."""
        return self._pipe.channel

    @property
    def packet_every(self) -> int:
        """Env steps between two packets (1: every step)."""
        return self.config.every

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        shown = self._pipe.start(obs, seed)
        info = dict(info)
        info.update(self._pipe.info())
        return shown, info

    def step(self, action):
        applied = self._pipe.act(action)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        shown = self._pipe.observe(obs)
        info = dict(info)
        info.update(self._pipe.info())
        return shown, reward, terminated, truncated, info


class DelayedObservation(_ChannelWrapper):
    """Observations reach the agent over a delay link (the channel's backward direction).

    ``delay``: a delay spec (s; anything :func:`~teleop_gym.channel.make_profile` takes);
    ``loss``: a loss spec (:func:`~teleop_gym.channel.make_loss`); ``jitter``: bound (s) of a
    uniform extra delay per packet. ``initial`` (``"reset"``, a value or ``"zeros"``) is what
    the agent sees before the first packet arrives under ``hold="newest"``; ``fill`` what it
    sees on every tick without an arrival under ``hold="fill"``; see the module docstring.
    """

    def __init__(
        self,
        env: gym.Env,
        delay: Any = 0.0,
        *,
        loss: Any = None,
        jitter: float = 0.0,
        dt: float | None = None,
        packet_period: float | None = None,
        hold: str = "newest",
        initial: Any = "reset",
        fill: Any = None,
        stamp: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            delay=delay,
            loss=loss,
            jitter=jitter,
            dt=dt,
            packet_period=packet_period,
            hold=hold,
            initial=initial,
            fill=fill,
            stamp=stamp,
        )
        super().__init__(
            env,
            "observation",
            _channel_spec("observation", delay, loss, jitter),
            dt,
            names={"initial_obs": "initial", "fill_obs": "fill"},
            packet_period=packet_period,
            hold=hold,
            initial_obs=initial,
            initial_action=None,
            fill_obs=fill,
            fill_action=None,
            stamp=stamp,
        )


class DelayedAction(_ChannelWrapper):
    """Actions reach the env over a delay link (the channel's forward direction).

    ``delay``, ``loss``, ``jitter`` as :class:`DelayedObservation`. ``initial`` is the action
    the env applies before the first action packet arrives under ``hold="newest"`` (default:
    the zero action of a Box space that contains it; required for any other space), ``fill``
    the action it applies on every tick without an arrival under ``hold="fill"``.
    """

    def __init__(
        self,
        env: gym.Env,
        delay: Any = 0.0,
        *,
        loss: Any = None,
        jitter: float = 0.0,
        dt: float | None = None,
        packet_period: float | None = None,
        hold: str = "newest",
        initial: Any = None,
        fill: Any = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            delay=delay,
            loss=loss,
            jitter=jitter,
            dt=dt,
            packet_period=packet_period,
            hold=hold,
            initial=initial,
            fill=fill,
        )
        super().__init__(
            env,
            "action",
            _channel_spec("action", delay, loss, jitter),
            dt,
            names={"initial_action": "initial", "fill_action": "fill"},
            packet_period=packet_period,
            hold=hold,
            initial_obs="reset",
            initial_action=initial,
            fill_obs=None,
            fill_action=fill,
            stamp=False,
        )


class DelayedRoundTrip(_ChannelWrapper):
    """Actions over the channel's forward link, observations over its backward link.

    ``channel``: anything :func:`~teleop_gym.channel.make_channel` takes: one delay spec for
    both directions (one shared profile), or a dict with ``forward`` (actions) and
    ``backward`` (observations), each a delay spec or ``{"delay", "loss", "jitter"}``, and
    defaults ``delay``, ``loss``, ``jitter``; or a :class:`~teleop_gym.channel.Channel` with
    this ``dt`` (copied). The other keywords as :class:`DelayedObservation` and
    :class:`DelayedAction`, per direction.
    """

    def __init__(
        self,
        env: gym.Env,
        channel: Any = 0.0,
        *,
        dt: float | None = None,
        packet_period: float | None = None,
        hold: str = "newest",
        initial_obs: Any = "reset",
        initial_action: Any = None,
        fill_obs: Any = None,
        fill_action: Any = None,
        stamp: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            channel=channel,
            dt=dt,
            packet_period=packet_period,
            hold=hold,
            initial_obs=initial_obs,
            initial_action=initial_action,
            fill_obs=fill_obs,
            fill_action=fill_action,
            stamp=stamp,
        )
        super().__init__(
            env,
            "both",
            channel,
            dt,
            packet_period=packet_period,
            hold=hold,
            initial_obs=initial_obs,
            initial_action=initial_action,
            fill_obs=fill_obs,
            fill_action=fill_action,
            stamp=stamp,
        )


class DelayedVectorEnv(VectorWrapper):
    """The delay channel on each env of a :class:`gymnasium.vector.VectorEnv`.

    ``directions``: ``"both"`` (``channel`` as :class:`DelayedRoundTrip`), ``"observation"``
    or ``"action"`` (``channel`` a direction spec: a delay spec or ``{"delay", "loss",
    "jitter"}``, as :class:`DelayedObservation` / :class:`DelayedAction` take). Env ``i`` gets
    its own channel, and after ``reset(seed=s)`` equals the single wrapper reset with seed
    ``s + i`` step by step, autoresets included (the vector env's ``NEXT_STEP`` or
    ``DISABLED`` mode with ``reset_mask``; ``SAME_STEP`` is refused: wrap the sub-envs through
    ``gym.make_vec(..., wrappers=[...])`` there). ``info`` holds the single wrapper's keys as
    arrays with their ``_key`` masks. ``dt`` as :func:`resolve_dt` (an async vector env's
    sub-envs are out of reach: pass ``dt=``).
    """

    def __init__(
        self,
        env: VectorEnv,
        channel: Any = 0.0,
        *,
        directions: str = "both",
        dt: float | None = None,
        packet_period: float | None = None,
        hold: str = "newest",
        initial_obs: Any = "reset",
        initial_action: Any = None,
        fill_obs: Any = None,
        fill_action: Any = None,
        stamp: bool = False,
    ) -> None:
        if not isinstance(env, VectorEnv):
            raise ValueError(f"env must be a gymnasium.vector.VectorEnv, actual value: {env!r}")
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        mode = AutoresetMode(mode) if isinstance(mode, str) else mode
        if mode == AutoresetMode.SAME_STEP:
            raise ValueError(
                "DelayedVectorEnv supports the NEXT_STEP and DISABLED autoreset modes, actual "
                "value: SAME_STEP; use gym.make_vec(..., wrappers=[functools.partial("
                "DelayedRoundTrip, ...)]) for a SAME_STEP vector env"
            )
        self.autoreset_mode = mode
        directions = checks.choice("directions", directions, DIRECTIONS)
        spec = channel
        if directions != "both":
            parts = channel if isinstance(channel, Mapping) and "type" not in channel else None
            if parts is not None:
                checks.keys("channel", parts, ("delay", "loss", "jitter"))
            delay = parts.get("delay", 0.0) if parts else channel
            loss = parts.get("loss") if parts else None
            jitter = parts.get("jitter", 0.0) if parts else 0.0
            spec = _channel_spec(directions, delay, loss, jitter)
        self.dt = resolve_dt(env, dt)
        self.config = _Config(
            directions,
            spec,
            self.dt,
            env.single_observation_space,
            env.single_action_space,
            packet_period=packet_period,
            hold=hold,
            initial_obs=initial_obs,
            initial_action=initial_action,
            fill_obs=fill_obs,
            fill_action=fill_action,
            stamp=stamp,
        )
        self.pipes = [_Pipe(self.config) for _ in range(self.num_envs)]
        self.single_observation_space = self.config.observation_space
        self.observation_space = batch_space(self.config.observation_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._shown: list[Any] = [None] * self.num_envs

    def _batch(self, items: Sequence[Any]) -> Any:
        out = create_empty_array(self.single_observation_space, self.num_envs)
        return concatenate(self.single_observation_space, items, out)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options=None):
        n = self.num_envs
        if seed is None or isinstance(seed, (int, np.integer)):
            seeds = [None if seed is None else int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
        mask = np.ones(n, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)  # read before the env pops it
        obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        for i, single in enumerate(iterate(self.env.observation_space, obs)):
            if mask[i]:
                self._shown[i] = self.pipes[i].start(single, seeds[i])
                info = self._add_info(info, self.pipes[i].info(), i)
        self._autoreset[mask] = False
        return self._batch(self._shown), info

    def step(self, actions):
        applied = []
        for i, action in enumerate(iterate(self.action_space, actions)):
            # NEXT_STEP: an env that ended last step resets now and ignores its action
            applied.append(action if self._autoreset[i] else self.pipes[i].act(action))
        batch = concatenate(
            self.env.single_action_space,
            applied,
            create_empty_array(self.env.single_action_space, self.num_envs),
        )
        obs, reward, terminated, truncated, info = self.env.step(batch)
        info = dict(info)
        for i, single in enumerate(iterate(self.env.observation_space, obs)):
            if self._autoreset[i]:
                self._shown[i] = self.pipes[i].start(single, None)
            else:
                self._shown[i] = self.pipes[i].observe(single)
            info = self._add_info(info, self.pipes[i].info(), i)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = np.logical_or(terminated, truncated)
        return self._batch(self._shown), reward, terminated, truncated, info
