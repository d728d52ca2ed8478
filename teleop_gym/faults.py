# Fault injection: delay spikes, outages, loss bursts, sensor noise and bias, plant mismatch.
"""Small composable faults for robustness tests (the safe-control-gym disturbance shape).

Every fault has ``reset(rng)`` (called by :meth:`TeleopSystem.reset` with its own child
generator) and one kind of ``apply``, called at a fixed place of the tick
(docs/design.md section 1):

| fault | where | effect |
|---|---|---|
| :class:`DelaySpike` | link, receive side | ``extra_delay`` s on top of ``T(t)``, beyond ``T*`` |
| :class:`Outage` | link, both ends | the link goes silent, then comes back (``mode`` below) |
| :class:`LossBurst` | link, send side | each packet sent in the window lost with prob. ``p`` |
| :class:`SensorNoise` | the measurement | ``bias + std N(0, 1)`` on a signal the halves see |
| :class:`ParamMismatch` | plant construction | true arm masses and inertias times ``scale`` |
| :class:`WallStiffness` | plant construction | contact stiffness (and damping) of the wall |

Channel faults act on ``direction`` ``"forward"`` (master -> slave), ``"backward"`` or
``"both"``, in a window ``[t_start, t_start + duration)`` s, repeated every ``period`` s if
given. They sit around the :class:`~teleop_gym.channel.Link` and never change its declared
bound: the handshake keeps the nominal ``T*``, so a spike is a delay the controller was not
designed for. Packets stay in stamp order: a receiver never goes back in time.

:class:`Outage` modes: ``"drop"`` (default, a dead UDP link): every packet sent during the
outage is lost, and so is every packet that would have arrived during it; after it the first
packets to arrive are those sent after it ended, so the receiver sees nothing new for the
outage plus one delay. ``"hold"`` (a stalled link or receiver): nothing is lost; packets
that arrive during the outage are delivered when it ends (the receiver holds the newest, and
every one of them is in the link's ``arrivals`` of that tick). Every fault treats each arriving
packet alike, not only the newest one of a tick.

Sensor faults change only what the controller halves measure (``SideView``); the physics and
the logged :class:`~teleop_gym.system.Tick` keep the true values. Plant faults change the true
plant while the controllers keep their estimate (``theta_hat``, the nominal arm by default).

:func:`make_faults` builds a :class:`FaultSet` from a list of dicts, e.g.
``[{"type": "delay_spike", "t_start": 5, "duration": 2, "extra_delay": 0.5},
{"type": "sensor_noise", "signal": "tau_env", "std": 0.05, "bias": 0.1}]``.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import checks
from ._spec import build
from .arm import ArmParams

__all__ = [
    "DIRECTIONS",
    "FAULT_TYPES",
    "SIGNALS",
    "ChannelFault",
    "DelaySpike",
    "Fault",
    "FaultSet",
    "FaultyLink",
    "LossBurst",
    "Outage",
    "ParamMismatch",
    "PlantFault",
    "SensorFault",
    "SensorNoise",
    "WallStiffness",
    "make_faults",
]

DIRECTIONS = ("forward", "backward", "both")
SIGNALS = ("tau_op", "tau_env", "q_m", "dq_m", "q_s", "dq_s")
SIDES = ("master", "slave", "both")
OUTAGE_MODES = ("drop", "hold")
_TOL = 1e-9  # s, as the channel's arrival tolerance


class _Window:
    """``[t_start, t_start + duration)`` s, repeated every ``period`` s when given."""

    def __init__(self, t_start: Any, duration: Any, period: Any = None) -> None:
        self.t_start = checks.nonnegative("t_start", t_start, "s")
        self.duration = checks.positive("duration", duration, "s")
        self.period = None
        if period is not None:
            self.period = checks.positive("period", period, "s")
            if self.period <= self.duration:
                raise ValueError(
                    f"period must be > duration={self.duration!r} s, actual value: {period!r}"
                )

    def contains(self, t: float) -> bool:
        u = t - self.t_start
        if u < -_TOL:
            return False
        if self.period is not None:
            u = math.fmod(u + _TOL, self.period) - _TOL
        return u < self.duration - _TOL

    def end(self, t: float) -> float:
        """End of the window occurrence containing ``t`` (s); call only if it contains ``t``."""
        if self.period is None:
            return self.t_start + self.duration
        n = math.floor((t - self.t_start + _TOL) / self.period)
        return self.t_start + n * self.period + self.duration

    def _repr_args(self) -> str:
        extra = "" if self.period is None else f", period={self.period!r}"
        return f"t_start={self.t_start!r}, duration={self.duration!r}{extra}"


# --- fault kinds -----------------------------------------------------------------------


class Fault:
    """Base class: ``reset(rng)`` draws the fault's random parts for a new episode."""

    type: str = ""

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the random parts (if any) for a new episode."""


class ChannelFault(Fault):
    """A fault on one or both links, active in a time window (see :class:`_Window`).

    Hooks, all at time ``t`` (s): :meth:`drops_send` (the packet sent now is lost),
    :meth:`discards_arrival` (a packet that has just arrived is lost), :meth:`extra_delay`
    (seconds a packet that has arrived is held back before the receiver sees it).
    """

    def __init__(self, t_start: Any, duration: Any, direction: str = "both", period: Any = None):
        self.window = _Window(t_start, duration, period)
        self.direction = checks.choice("direction", direction, DIRECTIONS)

    def acts_on(self, direction: str) -> bool:
        return self.direction in ("both", direction)

    def drops_send(self, t: float) -> bool:
        return False

    def discards_arrival(self, t: float) -> bool:
        return False

    def extra_delay(self, t: float) -> float:
        return 0.0

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.window._repr_args()}, direction={self.direction!r})"


class DelaySpike(ChannelFault):
    """``extra_delay`` s added to the delay while the window lasts; it may exceed ``T*``.

    A packet that has arrived at ``t_a`` reaches the receiver once ``t_a <= t - extra``: at
    the spike's start the receiver keeps its last packet for ``extra_delay`` s, at its end it
    jumps to the newest packet.
    """

    type = "delay_spike"

    def __init__(
        self,
        t_start: Any,
        duration: Any,
        extra_delay: Any,
        direction: str = "both",
        period: Any = None,
    ) -> None:
        super().__init__(t_start, duration, direction, period)
        self.extra = checks.positive("extra_delay", extra_delay, "s")

    def extra_delay(self, t: float) -> float:
        return self.extra if self.window.contains(t) else 0.0

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, extra_delay={self.extra!r})"


class Outage(ChannelFault):
    """The link goes silent during the window and comes back (``mode`` ``drop`` or ``hold``)."""

    type = "outage"

    def __init__(
        self,
        t_start: Any,
        duration: Any,
        direction: str = "both",
        mode: str = "drop",
        period: Any = None,
    ) -> None:
        super().__init__(t_start, duration, direction, period)
        self.mode = checks.choice("mode", mode, OUTAGE_MODES)

    def drops_send(self, t: float) -> bool:
        return self.mode == "drop" and self.window.contains(t)

    def discards_arrival(self, t: float) -> bool:
        return self.mode == "drop" and self.window.contains(t)

    def extra_delay(self, t: float) -> float:
        if self.mode == "hold" and self.window.contains(t):
            return math.inf
        return 0.0

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, mode={self.mode!r})"


class LossBurst(ChannelFault):
    """Each packet sent during the window is lost with probability ``p`` (1: all of them)."""

    type = "loss_burst"

    def __init__(
        self,
        t_start: Any,
        duration: Any,
        p: Any = 1.0,
        direction: str = "both",
        period: Any = None,
    ) -> None:
        super().__init__(t_start, duration, direction, period)
        self.p = checks.finite("p", p)
        if not 0 < self.p <= 1:
            raise ValueError(f"p must be in (0, 1], actual value: {p!r}")
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def drops_send(self, t: float) -> bool:
        if not self.window.contains(t):
            return False
        return self.p >= 1 or self._rng.random() < self.p

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, p={self.p!r})"


class SensorFault(Fault):
    """A fault on one measured signal: ``apply(t, value)`` returns what the half sees."""

    signal: str

    def apply(self, t: float, value: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class SensorNoise(SensorFault):
    """``value + bias + std N(0, 1)`` on ``signal`` (one of :data:`SIGNALS`), per joint.

    ``std`` and ``bias`` are a number or 2 numbers, in the signal's unit (N m for
    ``tau_op``/``tau_env``, rad, rad/s). Active from ``t_start`` for ``duration`` s (default
    the whole episode).
    """

    type = "sensor_noise"

    def __init__(
        self,
        signal: str,
        std: Any = 0.0,
        bias: Any = 0.0,
        t_start: Any = 0.0,
        duration: Any = None,
    ) -> None:
        self.signal = checks.choice("signal", signal, SIGNALS)
        self.std = checks.nonnegative_vector("std", std, broadcast=True)
        self.bias = checks.broadcast_vector("bias", bias)
        self.t_start = checks.nonnegative("t_start", t_start, "s")
        self.duration = math.inf
        if duration is not None:
            self.duration = checks.positive("duration", duration, "s")
        self._t_end = self.t_start + self.duration
        self._noisy = bool(np.any(self.std > 0))
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def apply(self, t: float, value: np.ndarray) -> np.ndarray:
        if not self.t_start - _TOL <= t < self._t_end - _TOL:
            return value
        out = value + self.bias
        if self._noisy:
            out = out + self.std * self._rng.standard_normal(2)
        return out

    def __repr__(self) -> str:
        return (
            f"SensorNoise(signal={self.signal!r}, std={self.std.tolist()!r}, "
            f"bias={self.bias.tolist()!r}, t_start={self.t_start!r}, duration={self.duration!r})"
        )


class PlantFault(Fault):
    """A fault of the true plant, applied to the plant's keyword arguments when it is built."""

    def plant_kwargs(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        raise NotImplementedError


class ParamMismatch(PlantFault):
    """The true arm's masses and inertias times ``scale`` (so ``theta`` times ``scale``).

    The controllers keep their estimate, so ``scale = 1.5`` is a plant 50 % heavier than the
    controller believes. ``side``: ``"master"``, ``"slave"`` or ``"both"``.
    """

    type = "param_mismatch"

    def __init__(self, scale: Any, side: str = "both") -> None:
        self.scale = checks.positive("scale", scale, "(a factor)")
        self.side = checks.choice("side", side, SIDES)

    def plant_kwargs(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        out = dict(kwargs)
        for side in ("master", "slave"):
            if self.side in ("both", side):
                key = f"{side}_params"
                base = out.get(key) or ArmParams()
                out[key] = base.scaled(self.scale)
        return out

    def __repr__(self) -> str:
        return f"ParamMismatch(scale={self.scale!r}, side={self.side!r})"


class WallStiffness(PlantFault):
    """The wall's contact ``stiffness`` (N/m) and optionally ``damping`` (N s/m)."""

    type = "wall_stiffness"

    def __init__(self, stiffness: Any, damping: Any = None) -> None:
        self.stiffness = checks.positive("stiffness", stiffness, "N/m")
        self.damping = None if damping is None else checks.nonnegative("damping", damping, "N s/m")

    def plant_kwargs(self, kwargs: dict[str, Any]) -> dict[str, Any]:
        out = dict(kwargs, wall_stiffness=self.stiffness)
        if self.damping is not None:
            out["wall_damping"] = self.damping
        return out

    def __repr__(self) -> str:
        return f"WallStiffness(stiffness={self.stiffness!r}, damping={self.damping!r})"


FAULT_TYPES: dict[str, type[Fault]] = {
    cls.type: cls
    for cls in (DelaySpike, Outage, LossBurst, SensorNoise, ParamMismatch, WallStiffness)
}


# --- a link with faults around it ---------------------------------------------------------


class FaultyLink:
    """A :class:`~teleop_gym.channel.Link` with channel faults around its send and receive.

    Same ``send(tick, payload)`` / ``receive(tick)`` / :attr:`arrivals` contract as the link.
    The faults act on every packet the link delivers, not only on the newest: each arrival is
    discarded (``discards_arrival`` at its arrival time) or held back (``extra_delay``) on its
    own, and :attr:`arrivals` lists every packet the faults let through at this tick, in stamp
    order (e.g. all the packets held during a ``"hold"`` outage, at its end). Counters since
    the last reset: ``n_sent`` (every packet handed to :meth:`send`), ``n_dropped`` (lost at
    send by a fault), ``n_discarded`` (arrived, then lost by a fault; one per packet) and
    ``n_lost`` (those two plus the link's own loss).
    """

    def __init__(self, link: Any, faults: Sequence[ChannelFault]) -> None:
        self.link = link
        self.faults = tuple(faults)
        self.dt = link.dt
        self.reset()

    def reset(self) -> None:
        """Forget pending packets and counters (the link itself is reset by its channel)."""
        self._pending: deque = deque()  # (arrival time s, packet), in stamp order
        self._seen_stamp = -1  # newest stamp taken from the link
        self._tick = None  # tick of the latest receive
        self._held = None
        self.arrivals: list = []  # packets let through at the latest receive's tick
        self.n_sent = 0
        self.n_dropped = 0
        self.n_discarded = 0

    @property
    def n_lost(self) -> int:
        return self.link.n_lost + self.n_dropped + self.n_discarded

    @property
    def t_max(self) -> float:
        """The link's declared bound (faults may exceed it)."""
        return self.link.t_max

    def delay(self, tick: int) -> float:
        """The nominal delay of the link (s), without faults."""
        return self.link.delay(tick)

    def send(self, tick: int, payload: Any) -> None:
        self.n_sent += 1
        t = tick * self.dt
        for fault in self.faults:
            if fault.drops_send(t):
                self.n_dropped += 1
                return
        self.link.send(tick, payload)

    def receive(self, tick: int):
        """The newest packet the faults let through by ``tick``, or None (see :attr:`arrivals`)."""
        t = tick * self.dt
        arrivals = self.arrivals
        if tick != self._tick:
            self._tick = tick
            if arrivals:
                arrivals.clear()
        link = self.link
        packet = link.receive(tick)
        pending = self._pending
        if packet is not None and packet.stamp > self._seen_stamp:
            last = self._seen_stamp
            self._seen_stamp = packet.stamp
            fresh = [p for p in link.arrivals if p.stamp > last]
            if any(fault.discards_arrival(t) for fault in self.faults):
                self.n_discarded += len(fresh)
            else:
                for p in fresh:
                    pending.append((t, p))
        if pending:
            horizon = t - sum(fault.extra_delay(t) for fault in self.faults) + _TOL
            while pending and pending[0][0] <= horizon:
                self._held = pending.popleft()[1]
                arrivals.append(self._held)
        return self._held

    @property
    def buffer_len(self) -> int:
        """Packets in flight in the link plus those held back by faults."""
        return self.link.buffer_len + len(self._pending)

    def __repr__(self) -> str:
        return f"FaultyLink({self.link!r}, faults={list(self.faults)!r})"


# --- the set of faults of one system ------------------------------------------------------


class FaultSet:
    """The faults of one system, sorted by where they act.

    :meth:`wrap` puts the channel faults around a channel's links, :meth:`measure` applies
    the sensor faults, :meth:`plant_kwargs` the plant faults, :meth:`reset` reseeds them all.
    """

    def __init__(self, faults: Sequence[Fault] = ()) -> None:
        faults = list(faults)
        for fault in faults:
            if not isinstance(fault, Fault):
                raise ValueError(f"faults must be Fault objects, actual value: {fault!r}")
        self.faults = tuple(faults)
        self.channel = tuple(f for f in faults if isinstance(f, ChannelFault))
        self.plant = tuple(f for f in faults if isinstance(f, PlantFault))
        sensors: dict[str, list[SensorFault]] = {}
        for fault in faults:
            if isinstance(fault, SensorFault):
                sensors.setdefault(fault.signal, []).append(fault)
        self.sensors = {k: tuple(v) for k, v in sensors.items()}
        self.links: dict[str, FaultyLink] = {}

    def __bool__(self) -> bool:
        return bool(self.faults)

    def __len__(self) -> int:
        return len(self.faults)

    def reset(self, rng: np.random.Generator) -> None:
        """Reseed every fault from its own child of ``rng`` and clear the wrapped links."""
        for fault, child in zip(self.faults, rng.spawn(len(self.faults)), strict=True):
            fault.reset(child)
        for link in self.links.values():
            link.reset()

    def wrap(self, channel: Any) -> tuple[Any, Any]:
        """``(forward, backward)``: the channel's links, wrapped where a fault acts on them."""
        out = []
        for direction in ("forward", "backward"):
            link = getattr(channel, direction)
            faults = [f for f in self.channel if f.acts_on(direction)]
            if faults:
                link = FaultyLink(link, faults)
                self.links[direction] = link
            out.append(link)
        return out[0], out[1]

    def measure(self, t: float, **signals: np.ndarray) -> dict[str, np.ndarray]:
        """The signals as the halves measure them (keys among :data:`SIGNALS`)."""
        for name, faults in self.sensors.items():
            if name in signals:
                value = signals[name]
                for fault in faults:
                    value = fault.apply(t, value)
                signals[name] = value
        return signals

    def plant_kwargs(self, kwargs: Mapping[str, Any]) -> dict[str, Any]:
        """``kwargs`` of :func:`~teleop_gym.system.make_plant` with the plant faults applied."""
        out = dict(kwargs)
        for fault in self.plant:
            out = fault.plant_kwargs(out)
        return out

    def counts(self) -> dict[str, int]:
        """Packets lost by faults per direction: dropped at send and discarded on arrival."""
        out = {}
        for direction in ("forward", "backward"):
            link = self.links.get(direction)
            out[f"dropped_{direction}"] = 0 if link is None else link.n_dropped
            out[f"discarded_{direction}"] = 0 if link is None else link.n_discarded
        return out

    def __repr__(self) -> str:
        return f"FaultSet({list(self.faults)!r})"


def _build(spec: Mapping[str, Any], index: int) -> Fault:
    kind = spec.get("type")
    if not isinstance(kind, str) or kind not in FAULT_TYPES:
        raise ValueError(
            f"faults[{index}]: unknown fault type {kind!r}, expected one of {sorted(FAULT_TYPES)}"
        )
    params = {k: v for k, v in spec.items() if k != "type"}
    return build(kind, FAULT_TYPES[kind], params, context=f"faults[{index}]")


def make_faults(spec: Any) -> FaultSet:
    """A fresh :class:`FaultSet` from ``None`` (no faults), a :class:`FaultSet`, a
    :class:`Fault`, a dict ``{"type": ..., **params}`` (types: :data:`FAULT_TYPES`) or a
    list of those. Fault objects are copied, so one spec can serve many environments."""
    if spec is None:
        return FaultSet()
    if isinstance(spec, FaultSet):
        return FaultSet(copy.deepcopy(list(spec.faults)))
    if isinstance(spec, (Fault, Mapping)):
        spec = [spec]
    if isinstance(spec, (str, bytes)) or not isinstance(spec, Sequence):
        raise ValueError(
            f"faults must be None, a Fault, a dict with 'type' among {sorted(FAULT_TYPES)}, "
            f"or a list of those, actual value: {spec!r}"
        )
    faults = []
    for i, item in enumerate(spec):
        if isinstance(item, Fault):
            faults.append(copy.deepcopy(item))
        elif isinstance(item, Mapping):
            faults.append(_build(item, i))
        else:
            raise ValueError(
                f"faults[{i}] must be a Fault or a dict with 'type', actual value: {item!r}"
            )
    return FaultSet(faults)
