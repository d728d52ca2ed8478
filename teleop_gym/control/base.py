# The narrow interface between a controller's two halves and the system that runs them.
"""Controller halves: what each side may know, and what it sends.

A teleoperator is two computers joined by a network (docs/design.md section 1). A controller is
a pair of :class:`Half` objects, one per side. Each 1 ms tick ``k`` the system calls, on
each half, first :meth:`Half.emit` (the packet this side sends at tick ``k``, made from its
own state at the start of the tick), then, once the channel has delivered, :meth:`Half.act`
with the side's local measurements and the newest packet that has *arrived* from the other
side (or ``None`` before the first one). A half never sees the other side's current state.

Optional hook ``deliver(packets)``: a half that defines it gets, each tick before
:meth:`Half.act` and only when something arrived, the list of *every* packet that arrived from
the other side at this tick, in stamp order (the last one is the packet ``act`` then gets).
While the delay shrinks two or more packets arrive in one tick and ``act`` sees only the
newest; a half that must keep them all (the predictive PD's ``"max"`` mode reads the remote
signal by stamp) defines ``deliver``. The list is the channel's and is reused next tick: read
it, do not keep it. Halves without the hook, like the ``Spring`` below, run unchanged. The
hook is looked up with ``getattr(half, "deliver", None)`` when the system is built and reset
(it is deliberately not a method of :class:`Half`, so a wrapper half that forwards unknown
attributes to the half it wraps forwards the hook as well).

Writing your own controller::

    class Spring(Half):
        packet_fields = ("q1", "q2")

        def reset(self, handshake):
            self.remote_q = handshake.q0(self.remote_side)

        def emit(self, view):
            return view.q.copy()

        def act(self, view, packet):
            if packet is not None:
                self.remote_q = packet.payload
            return 5.0 * (self.remote_q - view.q) - 0.5 * view.dq

    controller = Controller(Spring("master"), Spring("slave"), name="spring")
    env = gymnasium.make("PredPDTeleop-v0", controller=controller)

The master's :meth:`Half.act` returns ``tau_m`` and the system applies ``tau_m + tau_op``
to the master arm (eq 1); the slave's returns ``tau_s``. Torques in N m.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import checks
from ..signals import SideView  # (a signal type: defined with Tick, used by every half)
from ..terms import packet_row, side_view

__all__ = [
    "OBS_BOUND",
    "Controller",
    "Half",
    "Handshake",
    "SideView",
    "bounded_observation",
    "side_observation",
]

SIDES = ("master", "slave")
HISTORY_MARGIN = 3.0  # s of history kept beyond the declared delay bound T*
OBS_BOUND = 1e4  # |entry| bound of observation vectors; unstable runs stop long before


@dataclass(frozen=True)
class Handshake:
    """What both sides agree on before t = 0: the tick, the delay bound, initial states."""

    dt: float
    t_max: float
    q0_master: np.ndarray
    q0_slave: np.ndarray
    dq0_master: np.ndarray
    dq0_slave: np.ndarray

    def __post_init__(self) -> None:
        checks.positive("dt", self.dt, "s")
        checks.nonnegative("t_max", self.t_max, "s")

    def q0(self, side: str) -> np.ndarray:
        return self.q0_master if _check_side(side) == "master" else self.q0_slave

    def dq0(self, side: str) -> np.ndarray:
        return self.dq0_master if _check_side(side) == "master" else self.dq0_slave

    @property
    def history_ticks(self) -> int:
        """Ticks of history a side keeps: :func:`history_ticks` of this handshake's bound."""
        return history_ticks(self.t_max, self.dt)


def history_ticks(t_max: float, dt: float) -> int:
    """Ticks of history a side keeps for a delay bound ``t_max`` (s): the longest delay plus
    :data:`HISTORY_MARGIN`, which lets both predictor copies stay consistent through delay
    spikes and outages of up to that many seconds beyond the declared bound."""
    return int(math.ceil((t_max + HISTORY_MARGIN) / dt - 1e-9)) + 2


class Half(ABC):
    """One side of a controller. Subclasses set ``packet_fields`` and implement the methods.

    A subclass may also define ``deliver(packets)`` (see the module docstring): every packet
    that arrived this tick, in stamp order, before :meth:`act`.
    """

    packet_fields: tuple[str, ...] = ()
    state_fields: tuple[str, ...] = ()
    # the layout of the packets this half *receives*, where it differs from its own (a scheme
    # whose two sides send different things, e.g. the Smith predictor); None: packet_fields
    remote_packet_fields: tuple[str, ...] | None = None

    def __init__(self, side: str) -> None:
        self.side = _check_side(side)

    @property
    def remote_side(self) -> str:
        return "slave" if self.side == "master" else "master"

    @property
    def packet_size(self) -> int:
        return len(self.packet_fields)

    @property
    def received_fields(self) -> tuple[str, ...]:
        """The layout of the packets this half receives (its own unless declared)."""
        return (
            self.packet_fields if self.remote_packet_fields is None else self.remote_packet_fields
        )

    @abstractmethod
    def reset(self, handshake: Handshake) -> None:
        """Start a new episode."""

    @abstractmethod
    def emit(self, view: SideView) -> np.ndarray:
        """The payload this side sends at ``view.tick`` (layout ``packet_fields``)."""

    @abstractmethod
    def act(self, view: SideView, packet: Any) -> np.ndarray:
        """This side's torque (N m, shape (2,)) from local signals and the newest packet."""

    def state(self) -> np.ndarray:
        """The half's internal state as a flat vector (layout ``state_fields``)."""
        return np.zeros(0)

    def info(self) -> dict[str, float]:
        """Scalar diagnostics (e.g. counters of stale packets)."""
        return {}


class Controller:
    """A pair of halves built from one configuration.

    ``zero_delay=True`` asks the system to run it over a channel with no delay (the
    delay-free oracle of the paper's objective 4).
    """

    def __init__(self, master: Half, slave: Half, name: str, zero_delay: bool = False):
        if not isinstance(master, Half) or master.side != "master":
            raise ValueError(f"master must be a Half with side 'master', actual value: {master!r}")
        if not isinstance(slave, Half) or slave.side != "slave":
            raise ValueError(f"slave must be a Half with side 'slave', actual value: {slave!r}")
        self.master = master
        self.slave = slave
        self.name = str(name)
        self.zero_delay = bool(zero_delay)

    def half(self, side: str) -> Half:
        return self.master if _check_side(side) == "master" else self.slave

    def reset(self, handshake: Handshake) -> None:
        self.master.reset(handshake)
        self.slave.reset(handshake)

    def __repr__(self) -> str:
        return f"Controller({self.name!r})"


def _check_side(side: str) -> str:
    return checks.choice("side", side, SIDES)


def side_observation(q, dq, tau_ext, packet, t: float, half: Half) -> np.ndarray:
    """One side's view as a flat float32 vector: what a learned residual or half may see.

    Layout: ``q (2), dq (2), tau_ext (2)``, the newest received packet's payload (layout
    ``half.received_fields``; zeros before the first one), its age in s (-1 before the first
    one) and ``half.state()``.
    NaN entries become 0 and entries are bounded by :data:`OBS_BOUND`.
    """
    rx, age = packet_row(packet, len(half.received_fields), t)
    obs = side_view(q[None], dq[None], tau_ext[None], rx, age, half.state()[None])
    return bounded_observation(obs[0])


def bounded_observation(obs: np.ndarray) -> np.ndarray:
    """``obs`` as float32 with NaN -> 0 and every entry in ``[-OBS_BOUND, OBS_BOUND]``.

    The same values as ``np.clip(np.nan_to_num(obs, nan=0.0), -B, B)``, about 4x faster:
    maximum/minimum keep NaN (and send +-inf to the bounds), then NaN becomes 0.
    """
    out = np.asarray(np.minimum(np.maximum(obs, -OBS_BOUND), OBS_BOUND))  # 0-d: an array
    np.copyto(out, 0.0, where=np.isnan(out))
    return out.astype(np.float32)
