# A device at the master: the operator seam as a protocol, a UDP bridge, and a reference peer.
"""A haptic device (or any process that plays one) as the master's operator.

The seam is :class:`Device`, four methods: ``start()`` (the handshake, before t = 0),
``read(t)`` (the hand's newest sample: a position in ``"position"`` mode, a force in
``"force"`` mode; never blocks), ``write(t, feedback)`` (the force reflected onto the hand,
and the master tip's motion; never blocks) and ``close()``. :class:`DeviceOperator` makes any
device the master's operator: it is the GUI's :class:`~teleop_gym.play.HumanOperator` (the same
spring ``K``, damper ``D`` and force limit at the master tip) whose target the device sets
instead of the mouse, so it goes wherever an operator object goes (``build_system(config,
operator=...)``, ``run_config(..., operator=...)``) and enters the tick where the scripted
operator does.

:class:`UDPDevice` is the one transport shipped: a non-blocking UDP socket towards a driver in
another process, with fixed little-endian packets (docs/device.md has them byte by byte), a
handshake with a timeout (:class:`DevicePeerMissing`), hold-newest when a packet is late, and
a watchdog (:class:`DevicePeerLost` when the peer is silent for ``timeout_s``).
:class:`DeviceLink` is the driver's end of the same bridge, :class:`VirtualHand` a hand that
plays a device, and ``python -m teleop_gym.device peer`` runs the two together: the reference
peer, a template for real drivers. :func:`run_session` runs the 1 kHz physics at wall-clock
pace (``realtime`` > 1: faster) with a device at the master and records the session as
:mod:`teleop_gym.play` records the GUI's, scored with the same metrics.

Command line::

    python -m teleop_gym.device session --listen 127.0.0.1:9870 --delay 0.1 --seconds 5
    python -m teleop_gym.device peer --connect 127.0.0.1:9870 --record peer.csv
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import select
import socket
import struct
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from . import checks, defaults
from .arm import ArmParams, forward_kinematics, jacobian
from .operator import MinJerk
from .play import HumanOperator

__all__ = [
    "DEFAULT_MOVE",
    "FLAG_HELD",
    "FLAG_LIMITED",
    "MODES",
    "PACKET_SIZES",
    "PROTOCOL_VERSION",
    "Bye",
    "Device",
    "DeviceError",
    "DeviceLink",
    "DeviceOperator",
    "DevicePeerLost",
    "DevicePeerMissing",
    "DeviceProtocolError",
    "DeviceSession",
    "Feedback",
    "HandSample",
    "Hello",
    "LocalDevice",
    "UDPDevice",
    "VirtualHand",
    "Welcome",
    "decode",
    "encode_bye",
    "encode_feedback",
    "encode_hand",
    "encode_hello",
    "encode_welcome",
    "main",
    "parse_address",
    "run_peer",
    "run_session",
]

MODES = ("position", "force")  # what the device reads: the hand's position (m), or its force (N)
PROTOCOL_VERSION = 1
DEFAULT_TIMEOUT_S = 0.5  # s of silence from the peer that end a session
DEFAULT_CONNECT_TIMEOUT_S = 10.0  # s to wait for the peer's hello and first hand packet
HELLO_EVERY_S = 0.1  # s between a driver's hellos until the session welcomes it
# case 1.2's push: the scripted hand's push point minus the master tip's start (m)
DEFAULT_MOVE = (0.12, -0.053)
FLAG_LIMITED = 1  # feedback flag: the hand force was limited to max_force this tick
FLAG_HELD = 2  # feedback flag: no new hand packet this tick, the newest one was held
_DRAIN_MAX = 256  # datagrams read per tick at most (a flood cannot hold the tick)
RECEIVE_BUFFER = 1 << 22  # bytes of a socket's receive buffer asked for (4 MiB)
_NONE = 0xFFFFFFFF  # u32 "none" (an ack before any hand packet)


# ---------------------------------------------------------------------------- errors


class DeviceError(Exception):
    """A device at the master failed; the message says which peer and why."""


class DevicePeerMissing(DeviceError, TimeoutError):
    """No peer completed the handshake within ``connect_timeout_s``."""


class DevicePeerLost(DeviceError, TimeoutError):
    """The peer went silent for more than ``timeout_s`` (or said bye) during a session.

    ``address`` (host, port), ``silence_s`` (s of wall time without a packet when the
    watchdog fired), ``timeout_s``, ``t`` (session time, s), ``detected_at``
    (``time.monotonic()`` when it fired); ``session``: the :class:`DeviceSession` recorded up
    to the loss when :func:`run_session` raises it."""

    def __init__(
        self, message: str, address=None, silence_s=math.nan, timeout_s=math.nan, t=math.nan
    ) -> None:
        super().__init__(message)
        self.address = address
        self.silence_s = silence_s
        self.timeout_s = timeout_s
        self.t = t
        self.detected_at = time.monotonic()
        self.session: DeviceSession | None = None

    def __str__(self) -> str:  # (TimeoutError's own str shows errno fields)
        return str(self.args[0])


class DeviceProtocolError(DeviceError, ValueError):
    """A packet that is not what the protocol says (size, magic, version, kind, mode)."""


# ---------------------------------------------------------------------------- the seam


class HandSample(NamedTuple):
    """What the device read from the hand. ``seq``: the device's counter (increasing);
    ``stamp``: its own clock, s; ``value`` (2,): the hand's position in the device frame (m,
    position mode) or its force on the master tip in the master base frame (N, force mode);
    ``rate`` (2,): the position's rate (m/s; zeros where the device has none, and in force
    mode)."""

    seq: int
    stamp: float
    value: np.ndarray
    rate: np.ndarray


class Feedback(NamedTuple):
    """What the master writes back at tick ``k`` (time ``t`` s). ``force`` (2,): the force on
    the hand at the master tip, N in the master base frame (the reflected force: minus the
    hand's force on the master, ``J_m^T (-force) = tau_op``); ``x``, ``dx`` (2,): the master
    tip's position (m) and velocity (m/s), master base frame; ``ack``: the ``seq`` of the hand
    sample this tick used; ``flags``: :data:`FLAG_LIMITED`, :data:`FLAG_HELD`."""

    k: int
    t: float
    force: np.ndarray
    x: np.ndarray
    dx: np.ndarray
    ack: int
    flags: int = 0


@runtime_checkable
class Device(Protocol):
    """A hand at the master (docs/device.md). ``mode``: ``"position"`` or ``"force"``."""

    mode: str

    def start(self) -> None:
        """Before t = 0: wait (up to the device's own timeout) until the first hand sample
        exists; raise :class:`DevicePeerMissing` otherwise."""
        ...

    def read(self, t: float) -> HandSample:
        """The newest hand sample, at once (hold the newest when none is new); raise
        :class:`DevicePeerLost` when the hand has been silent too long."""
        ...

    def write(self, t: float, feedback: Feedback) -> None:
        """Send this tick's :class:`Feedback` to the hand, at once (drop it rather than wait)."""
        ...

    def close(self) -> None:
        """End the session (idempotent)."""
        ...


# ---------------------------------------------------------------------------- packets
#
# Every packet starts with an 8-byte header: magic b"TG", version (u8), kind (u8), seq (u32,
# the sender's counter); all little-endian, no padding. docs/device.md has each byte.

KIND_HELLO, KIND_WELCOME, KIND_HAND, KIND_FEEDBACK, KIND_BYE = 1, 2, 3, 4, 5
_MAGIC = b"TG"
_STRUCTS = {
    KIND_HELLO: struct.Struct("<2sBBIII"),  # + mode (u32), reserved (u32)
    KIND_WELCOME: struct.Struct("<2sBBIIIdd"),  # + mode, reserved, dt (s), timeout_s (s)
    KIND_HAND: struct.Struct("<2sBBId4d"),  # + stamp (s), value (2), rate (2)
    KIND_FEEDBACK: struct.Struct("<2sBBIIId6dII"),  # + k, ack, t, force, x, dx, flags, reserved
    KIND_BYE: struct.Struct("<2sBBIII"),  # + reason (u32), reserved
}
_NAMES = {
    KIND_HELLO: "hello",
    KIND_WELCOME: "welcome",
    KIND_HAND: "hand",
    KIND_FEEDBACK: "feedback",
    KIND_BYE: "bye",
}
PACKET_SIZES = {_NAMES[kind]: s.size for kind, s in _STRUCTS.items()}  # bytes per kind


class Hello(NamedTuple):
    """A driver asks to join a session in ``mode``."""

    seq: int
    mode: str


class Welcome(NamedTuple):
    """The session accepts the driver: its ``mode``, tick ``dt`` (s), watchdog ``timeout_s``."""

    seq: int
    mode: str
    dt: float
    timeout_s: float


class Bye(NamedTuple):
    """Either end leaves (``reason``: 0 the session's end, 1 the sender stopped)."""

    seq: int
    reason: int


def _mode_code(mode: str) -> int:
    return MODES.index(checks.choice("mode", mode, MODES))


def encode_hello(seq: int, mode: str) -> bytes:
    return _STRUCTS[KIND_HELLO].pack(_MAGIC, PROTOCOL_VERSION, KIND_HELLO, seq, _mode_code(mode), 0)


def encode_welcome(seq: int, mode: str, dt: float, timeout_s: float) -> bytes:
    return _STRUCTS[KIND_WELCOME].pack(
        _MAGIC, PROTOCOL_VERSION, KIND_WELCOME, seq, _mode_code(mode), 0, dt, timeout_s
    )


def encode_hand(sample: HandSample) -> bytes:
    (v1, v2), (r1, r2) = np.asarray(sample.value, float), np.asarray(sample.rate, float)
    return _STRUCTS[KIND_HAND].pack(
        _MAGIC, PROTOCOL_VERSION, KIND_HAND, sample.seq, sample.stamp, v1, v2, r1, r2
    )


def encode_feedback(seq: int, fb: Feedback) -> bytes:
    body = (fb.k, fb.ack, fb.t, *map(float, (*fb.force, *fb.x, *fb.dx)), fb.flags, 0)
    return _STRUCTS[KIND_FEEDBACK].pack(_MAGIC, PROTOCOL_VERSION, KIND_FEEDBACK, seq, *body)


def encode_bye(seq: int, reason: int = 0) -> bytes:
    return _STRUCTS[KIND_BYE].pack(_MAGIC, PROTOCOL_VERSION, KIND_BYE, seq, reason, 0)


def _where(sender) -> str:
    return f" from {sender[0]}:{sender[1]}" if sender else ""


def decode(data: bytes, sender=None):
    """One datagram as :class:`Hello`, :class:`Welcome`, :class:`HandSample`, ``(seq,
    Feedback)`` or :class:`Bye`; :class:`DeviceProtocolError` naming what is wrong
    (``sender``, (host, port), goes into the message)."""
    n = len(data)
    if n < 8 or data[:2] != _MAGIC:
        raise DeviceProtocolError(
            f"a {n}-byte datagram{_where(sender)} that is not a teleop_gym device packet: "
            f"expected at least 8 bytes starting with the magic {_MAGIC!r}, got {bytes(data[:8])!r}"
        )
    version, kind = data[2], data[3]
    if version != PROTOCOL_VERSION:
        raise DeviceProtocolError(
            f"protocol version {version}{_where(sender)}, expected {PROTOCOL_VERSION}"
        )
    layout = _STRUCTS.get(kind)
    if layout is None:
        raise DeviceProtocolError(
            f"packet kind {kind}{_where(sender)}, expected one of {dict(sorted(_NAMES.items()))}"
        )
    if n != layout.size:
        raise DeviceProtocolError(
            f"a {_NAMES[kind]} packet of {n} bytes{_where(sender)}, expected {layout.size} "
            f"bytes (docs/device.md: the packet format)"
        )
    fields = layout.unpack(data)
    seq = fields[3]
    if kind in (KIND_HELLO, KIND_WELCOME):
        if fields[4] >= len(MODES):
            raise DeviceProtocolError(
                f"mode code {fields[4]}{_where(sender)}, expected 0 (position) or 1 (force)"
            )
        mode = MODES[fields[4]]
        return Hello(seq, mode) if kind == KIND_HELLO else Welcome(seq, mode, *fields[6:8])
    if kind == KIND_HAND:
        return HandSample(seq, fields[4], np.array(fields[5:7]), np.array(fields[7:9]))
    if kind == KIND_FEEDBACK:
        k, ack, t = fields[4:7]
        force, x, dx = (np.array(fields[i : i + 2]) for i in (7, 9, 11))
        return seq, Feedback(k, t, force, x, dx, ack, fields[13])
    return Bye(seq, fields[4])


def parse_address(value: Any, name: str = "address", any_port: bool = False) -> tuple[str, int]:
    """``"HOST:PORT"`` (or a ``(host, port)`` pair) as a resolved IPv4 ``(host, port)``;
    ``ValueError`` naming ``name``, the value and what was expected. ``any_port``: port 0
    (the system picks a free one) is allowed, for a socket that listens."""
    low = 0 if any_port else 1
    expected = f"'HOST:PORT' with PORT an integer in [{low}, 65535]"
    if isinstance(value, tuple) and len(value) == 2:
        host, port_text = value
    elif isinstance(value, str) and value.count(":") == 1:
        host, port_text = value.split(":")
    else:
        raise ValueError(f"{name} must be {expected}, actual value: {value!r}")
    try:
        port = int(port_text)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} port must be an integer in [{low}, 65535], actual value: "
            f"{port_text!r} (in {value!r})"
        ) from None
    if isinstance(port_text, bool) or not low <= port <= 65535:
        raise ValueError(
            f"{name} port must be an integer in [{low}, 65535], actual value: "
            f"{port_text!r} (in {value!r})"
        )
    if not isinstance(host, str) or not host:
        raise ValueError(
            f"{name} host must be a host name or an IPv4 address, actual value: "
            f"{host!r} (in {value!r})"
        )
    if host.replace(".", "").isdigit():  # a dotted number: an IPv4 address or nothing
        try:
            socket.inet_pton(socket.AF_INET, host)
        except OSError:
            raise ValueError(
                f"{name} host {host!r} is not an IPv4 address (four numbers in "
                f"[0, 255]), actual value: {value!r}"
            ) from None
    try:
        resolved = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as err:
        raise ValueError(
            f"{name} host {host!r} does not resolve to an IPv4 address ({err}), "
            f"expected {expected}, actual value: {value!r}"
        ) from None
    return resolved[0][4][0], port


def _udp_socket(bind: tuple[str, int], what: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(bind)
    except OSError as err:
        sock.close()
        raise DeviceError(f"cannot {what} on {bind[0]}:{bind[1]}: {err.strerror or err}") from None
    sock.setblocking(False)
    # room for seconds of 1 kHz packets (the kernel caps it at net.core.rmem_max): a reader
    # that a busy host starves for a while reads them late instead of losing them
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
    return sock


def _wait(sock: socket.socket, timeout: float) -> bool:
    """Whether a datagram is ready within ``timeout`` s (only outside the ticks)."""
    return bool(select.select([sock], [], [], max(timeout, 0.0))[0])


# ---------------------------------------------------------------------------- the session end


class UDPDevice:
    """A device in another process, over UDP: the session listens, the driver sends first.

    | argument | default | meaning |
    |---|---|---|
    | `listen` | `"127.0.0.1:9870"` | ``HOST:PORT`` to bind (port 0: a free one, :attr:`address`) |
    | `mode` | `"position"` | what the driver sends: the hand's position (m) or force (N) |
    | `timeout_s` | 0.5 | s of silence from the peer that make :meth:`read` raise |
    | `connect_timeout_s` | 10 | s :meth:`start` waits for the hello and the first hand packet |

    :meth:`start` waits for a hello in the session's mode (another mode:
    :class:`DeviceProtocolError`), answers it with a welcome and waits for the first hand
    packet; nothing in time: :class:`DevicePeerMissing`. :meth:`read` drains the socket without
    waiting, keeps the hand packet with the highest ``seq`` (older ones are counted as stale,
    a tick without a new one holds the newest) and checks the watchdog: no *new* hand packet
    for ``timeout_s`` (a silent peer, or one that restarted and counts from 0 again) raises
    :class:`DevicePeerLost`; datagrams from other addresses are ignored and counted.
    :meth:`write` sends without waiting (a full buffer drops the packet and counts it).
    :meth:`close` says bye.
    """

    def __init__(
        self,
        listen: Any = "127.0.0.1:9870",
        mode: str = "position",
        timeout_s: float = DEFAULT_TIMEOUT_S,
        connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    ) -> None:
        self.mode = checks.choice("mode", mode, MODES)
        self.timeout_s = checks.positive("timeout_s", timeout_s, "s")
        self.connect_timeout_s = checks.positive("connect_timeout_s", connect_timeout_s, "s")
        self._sock: socket.socket | None = _udp_socket(
            parse_address(listen, "listen", any_port=True), "listen"
        )
        self.address: tuple[str, int] = self._sock.getsockname()
        self.peer: tuple[str, int] | None = None
        self.dt = defaults.DT  # the tick every session runs (docs/design.md section 2)
        self._newest: HandSample | None = None
        self._last_rx = math.nan
        self._tx_seq = 0
        self.counts = dict.fromkeys(
            ("received", "stale", "strangers", "sent", "send_dropped", "send_errors"), 0
        )
        self.last_send_error = ""

    def __repr__(self) -> str:
        return f"UDPDevice({self.label!r}, mode={self.mode!r})"

    @property
    def label(self) -> str:
        host, port = self.address
        return f"udp {host}:{port}"

    def _peer_text(self) -> str:
        return f"{self.peer[0]}:{self.peer[1]}" if self.peer else "(none)"

    def _send(self, data: bytes, to) -> None:
        try:
            self._sock.sendto(data, to)
            self.counts["sent"] += 1
        except (BlockingIOError, InterruptedError):
            self.counts["send_dropped"] += 1
        except OSError as err:
            self.counts["send_errors"] += 1
            self.last_send_error = str(err)

    def _welcome(self) -> None:
        self._send(encode_welcome(self._tx_seq, self.mode, self.dt, self.timeout_s), self.peer)
        self._tx_seq += 1

    def start(self) -> None:
        if self._sock is None:
            raise DeviceError(f"{self!r} is closed: make a new UDPDevice for a new session")
        if self.peer is not None:
            raise DeviceError(
                f"{self!r} has already started a session with {self._peer_text()}: "
                "make a new UDPDevice for a new session"
            )
        host, port = self.address
        deadline = time.monotonic() + self.connect_timeout_s
        while self._newest is None:
            if not _wait(self._sock, deadline - time.monotonic()):
                if self.peer is None:
                    raise DevicePeerMissing(
                        f"no device peer said hello to {host}:{port} within "
                        f"connect_timeout_s = {self.connect_timeout_s:g} s: start the device's "
                        f"driver pointed at this address (the reference peer: python -m "
                        f"teleop_gym.device peer --connect {host}:{port} --mode {self.mode})"
                    )
                raise DevicePeerMissing(
                    f"the device peer {self._peer_text()} said hello to {host}:{port} but sent "
                    f"no hand packet within connect_timeout_s = {self.connect_timeout_s:g} s"
                )
            try:
                data, sender = self._sock.recvfrom(512)
            except (BlockingIOError, InterruptedError):
                continue
            if self.peer is not None and sender != self.peer:
                self.counts["strangers"] += 1
                continue
            packet = decode(data, sender)
            if isinstance(packet, Hello):
                if packet.mode != self.mode:
                    raise DeviceProtocolError(
                        f"the device peer {sender[0]}:{sender[1]} asked for mode "
                        f"{packet.mode!r}, this session on {host}:{port} expects mode "
                        f"{self.mode!r}"
                    )
                self.peer = sender
                self._welcome()  # (again for a repeated hello: the first may be lost)
            elif isinstance(packet, HandSample) and self.peer is not None:
                self._newest = packet
                self.counts["received"] += 1
            elif isinstance(packet, Bye) and self.peer is not None:
                raise DevicePeerMissing(
                    f"the device peer {self._peer_text()} said bye during the handshake"
                )
            else:  # stale packets of an earlier session, before any hello
                self.counts["strangers"] += 1
        self._last_rx = math.nan  # the watchdog starts at the first tick's read

    def read(self, t: float) -> HandSample:
        sock = self._sock
        if self._newest is None or sock is None:
            raise DeviceError(f"{self!r}: call start() before read() (and not after close())")
        fresh = False
        for _ in range(_DRAIN_MAX):
            try:
                data, sender = sock.recvfrom(512)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. an ICMP error queued on the socket: the watchdog decides
                continue
            if sender != self.peer:
                self.counts["strangers"] += 1
                continue
            packet = decode(data, sender)
            if isinstance(packet, HandSample):
                self.counts["received"] += 1
                if packet.seq > self._newest.seq:
                    self._newest = packet
                    fresh = True
                else:
                    self.counts["stale"] += 1
            elif isinstance(packet, Bye):
                raise DevicePeerLost(
                    f"the device peer {self._peer_text()} said bye at t = {t:.3f} s of the session",
                    self.peer,
                    0.0,
                    self.timeout_s,
                    t,
                )
            elif isinstance(packet, Hello):  # a straggler of the handshake (a network may
                self.counts["stale"] += 1  # reorder): only new hand packets feed the watchdog
            else:
                raise DeviceProtocolError(
                    f"a {_NAMES[data[3]]} packet from the device peer "
                    f"{self._peer_text()}: a driver sends hello, hand "
                    "and bye packets only"
                )
        now = time.monotonic()
        if fresh or math.isnan(self._last_rx):  # (NaN: the first read)
            self._last_rx = now
        silence = now - self._last_rx
        if silence > self.timeout_s:
            stale = self.counts["stale"]
            raise DevicePeerLost(
                f"the device peer {self._peer_text()} went silent: no new hand packet for "
                f"{silence:.3f} s (timeout_s = {self.timeout_s:g} s) at t = {t:.3f} s of the "
                f"session; the newest was seq {self._newest.seq}"
                + (f" ({stale} stale ones since the start)" if stale else ""),
                self.peer,
                silence,
                self.timeout_s,
                t,
            )
        return self._newest

    def write(self, t: float, feedback: Feedback) -> None:
        if self._sock is not None and self.peer is not None:
            self._send(encode_feedback(self._tx_seq, feedback), self.peer)
            self._tx_seq += 1

    def close(self) -> None:
        if self._sock is None:
            return
        if self.peer is not None:
            self._send(encode_bye(self._tx_seq, 0), self.peer)
        self._sock.close()
        self._sock = None

    def stats(self) -> dict[str, Any]:
        """Packet counts and the addresses (for the session's summary)."""
        return {
            "device": self.label,
            "peer": self._peer_text(),
            "mode": self.mode,
            "timeout_s": self.timeout_s,
            **self.counts,
        }

    def __enter__(self) -> UDPDevice:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------- the operator


class DeviceOperator(HumanOperator):
    """A device's hand as the master's operator (a :class:`~teleop_gym.play.HumanOperator`
    whose target the device sets, where the GUI's mouse sets it).

    Position mode: the device's position ``p`` (m, device frame) and rate ``dp`` set the
    target ``x_target = x_0 + scale (p - p_0)`` (``x_0``: the master tip and ``p_0``: the
    device at the first tick, so the session starts without a pull), and the hand's force on
    the master tip is the HumanOperator's spring and damper, on the relative velocity::

        F = K (x_target - x_m) + D (scale dp - dx_m),   |F| <= max_force

    (with ``dp = 0`` exactly ``HumanOperator.torque`` at that target). Force mode: ``F`` is the
    device's force (N, master base frame), limited to ``max_force``. Then ``tau_op = J_m^T F``,
    and the device is written ``Feedback(force = -F, x_m, dx_m)``: the reaction on the hand (a
    virtual coupling's, in position mode). ``tau_op`` is zero from the tick the device is lost:
    the hand lets go, :attr:`lost` holds the :class:`DevicePeerLost`, and the next call raises
    it (:func:`run_session` ends the run at that tick instead). ``reset(rng)`` starts the
    device (its handshake, before t = 0). One call of :meth:`torque` per tick (``k`` counts
    them); :meth:`series` has what each tick read and wrote.
    """

    def __init__(
        self,
        device: Device,
        params: ArmParams | None = None,
        K: float = 150.0,
        D: float = 8.0,
        max_force: float = 15.0,
        scale: float = 1.0,
    ) -> None:
        if not isinstance(device, Device):
            raise ValueError(
                "device must implement the Device protocol (mode, start(), "
                f"read(t), write(t, feedback), close()), actual value: {device!r}"
            )
        super().__init__(ArmParams() if params is None else params, K, D, max_force)
        self.device = device
        self.mode = checks.choice("device mode", device.mode, MODES)
        self.scale = checks.positive("scale", scale)
        self.source = getattr(device, "label", type(device).__name__)
        self.lost: DevicePeerLost | None = None
        self._clear()

    def _clear(self) -> None:
        self.k = 0
        self.target = None
        self._anchor = None
        self._seq = -1
        self._log: list[tuple] = []

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self.lost = None
        self._clear()
        self.device.start()

    def phase(self, t: float) -> str:
        return (
            f"device lost ({self.source})" if self.lost else f"device ({self.mode}, {self.source})"
        )

    def info(self) -> dict[str, Any]:
        stats = getattr(self.device, "stats", None)
        return {
            **super().info(),
            "mode": self.mode,
            "scale": self.scale,
            **(stats() if callable(stats) else {}),
        }

    def torque(self, t: float, q_m, dq_m) -> np.ndarray:
        if self.lost is not None:
            raise self.lost
        k = self.k
        self.k = k + 1
        clock = time.perf_counter()
        try:
            sample = self.device.read(t)
        except DevicePeerLost as err:
            self.lost = err
            nan2 = (math.nan, math.nan)
            self._log.append((nan2, -1, 1, nan2, (0.0, 0.0), (time.perf_counter() - clock) * 1e6))
            return np.zeros(2)
        q_m = np.asarray(q_m, dtype=float)
        J = jacobian(self.params, q_m)
        x = forward_kinematics(self.params, q_m)
        dx = J @ np.asarray(dq_m, dtype=float)
        value = np.asarray(sample.value, dtype=float)
        if self.mode == "position":
            if self._anchor is None:  # the target starts at the tip (as the mouse's does)
                self._anchor = (x, value)
            x_0, p_0 = self._anchor
            self.target = x_0 + self.scale * (value - p_0)
            rate = self.scale * np.asarray(sample.rate, dtype=float)
            force = self.K * (self.target - x) + self.D * (rate - dx)
            target = self.target
        else:
            force = value.copy()
            target = (math.nan, math.nan)
        flags = FLAG_HELD if sample.seq == self._seq else 0
        self._seq = sample.seq
        norm = math.hypot(force[0], force[1])
        if norm > self.max_force:
            force *= self.max_force / norm
            flags |= FLAG_LIMITED
        reflected = -force
        self.device.write(t, Feedback(k, t, reflected, x, dx, sample.seq, flags))
        spent = (time.perf_counter() - clock) * 1e6
        self._log.append(
            (tuple(value), sample.seq, flags >> 1, tuple(target), tuple(reflected), spent)
        )
        return J.T @ force

    def series(self, n: int | None = None) -> dict[str, np.ndarray]:
        """Per tick (the first ``n``): ``hand`` (2, the device's value: m or N), ``hand_seq``
        (the sample's seq, -1 once lost), ``hand_held`` (1: no new sample, the newest held),
        ``hand_x`` (2, the target in the master base frame, m; NaN in force mode), ``f_hand``
        (2, the force written to the device, N) and ``device_us`` (µs spent reading and
        writing the device in the tick)."""
        log = self._log[:n]
        if not log:
            return {
                "hand": np.empty((0, 2)),
                "hand_seq": np.empty(0),
                "hand_held": np.empty(0),
                "hand_x": np.empty((0, 2)),
                "f_hand": np.empty((0, 2)),
                "device_us": np.empty(0),
            }
        hand, seq, held, target, reflected, spent = zip(*log, strict=True)
        return {
            "hand": np.array(hand, dtype=float),
            "hand_seq": np.array(seq, dtype=float),
            "hand_held": np.array(held, dtype=float),
            "hand_x": np.array(target, dtype=float),
            "f_hand": np.array(reflected, dtype=float),
            "device_us": np.array(spent, dtype=float),
        }


# ---------------------------------------------------------------------------- a hand


class VirtualHand:
    """A person's hand on a device, for the reference peer (and :class:`LocalDevice`).

    Position mode: the hand and the device's handle, mass ``mass`` kg, held by the person's arm
    (a spring ``K`` N/m and damper ``B`` N s/m towards the reference) and pushed by the
    device's motors with the reflected force; it reports its position and velocity (device
    frame, 0 at the start). Force mode: the person's arm as a spring-damper towards the
    reference placed at the master tip's first reported position, felt against the tip's
    reported motion; it reports that force (N). The reference is a minimum-jerk move by
    ``move`` (m) from ``t_move[0]`` over ``t_move[1]`` s, then a hold (the default: case
    1.2's push into the wall). :meth:`sample` is the hand now, :meth:`feel` one tick of the
    device's feedback.
    """

    def __init__(
        self,
        mode: str = "position",
        move=DEFAULT_MOVE,
        t_move=(0.5, 2.0),
        mass: float = 0.3,
        K: float | None = None,
        B: float | None = None,
    ) -> None:
        self.mode = checks.choice("mode", mode, MODES)
        move = checks.vector("move", move, 2, "m")
        t0, duration = checks.vector("t_move", t_move, 2, "s")
        self.reference = MinJerk(
            np.zeros(2),
            move,
            checks.nonnegative("t_move[0]", t0, "s"),
            checks.positive("t_move[1]", duration, "s"),
        )
        self.mass = checks.positive("mass", mass, "kg")
        position = self.mode == "position"
        self.K = checks.positive("K", (300.0 if position else 150.0) if K is None else K, "N/m")
        self.B = checks.nonnegative("B", (15.0 if position else 20.0) if B is None else B, "N s/m")
        self.t = 0.0
        self.x = np.zeros(2)
        self.v = np.zeros(2)
        self.felt = np.zeros(2)  # the newest force the device put on the hand, N
        self._tip: tuple[np.ndarray, np.ndarray] | None = None  # master tip (x, dx), force mode
        self._anchor: np.ndarray | None = None

    def sample(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(stamp, value, rate)``: the hand's time (s) and what the device reads now."""
        if self.mode == "position":
            return self.t, self.x.copy(), self.v.copy()
        if self._tip is None:
            return self.t, np.zeros(2), np.zeros(2)  # nothing felt yet: no push
        r, dr = self.reference(self.t)
        x_m, dx_m = self._tip
        return self.t, self.K * (self._anchor + r - x_m) + self.B * (dr - dx_m), np.zeros(2)

    def feel(self, feedback: Feedback, dt: float) -> None:
        """The device's feedback of tick ``k`` over that tick (``dt`` s)."""
        self.felt = np.asarray(feedback.force, dtype=float)
        self.t = feedback.t
        if self.mode == "position":
            r, dr = self.reference(self.t)
            a = (self.K * (r - self.x) + self.B * (dr - self.v) + self.felt) / self.mass
            self.v = self.v + a * dt  # semi-implicit Euler
            self.x = self.x + self.v * dt
        else:
            if self._anchor is None:
                self._anchor = np.asarray(feedback.x, dtype=float).copy()
            self._tip = (np.asarray(feedback.x, float), np.asarray(feedback.dx, float))
        self.t = feedback.t + dt


class LocalDevice:
    """A :class:`VirtualHand` in this process, as a :class:`Device` (no network): each
    :meth:`write` moves the hand one tick ``dt``, each :meth:`read` returns it. The same hand
    and arithmetic as the reference peer's, so a UDP session whose every hand packet arrived in
    time equals this one bit for bit."""

    def __init__(self, hand: VirtualHand | None = None, dt: float = defaults.DT) -> None:
        self.hand = VirtualHand() if hand is None else hand
        self.mode = self.hand.mode
        self.dt = checks.positive("dt", dt, "s")
        self.label = "local virtual hand"
        self._sample: HandSample | None = None

    def _take(self, seq: int) -> None:
        stamp, value, rate = self.hand.sample()
        self._sample = HandSample(seq, stamp, value, rate)

    def start(self) -> None:
        self._take(0)

    def read(self, t: float) -> HandSample:
        if self._sample is None:
            raise DeviceError("LocalDevice: call start() before read()")
        return self._sample

    def write(self, t: float, feedback: Feedback) -> None:
        self.hand.feel(feedback, self.dt)
        self._take(self._sample.seq + 1)

    def close(self) -> None:
        pass


# ---------------------------------------------------------------------------- the driver end


class DeviceLink:
    """The driver's end of the UDP bridge (what a process attached to a real device uses).

    :meth:`connect` sends a hello every 0.1 s until the session at ``connect`` (``HOST:PORT``)
    welcomes it (none within ``connect_timeout_s``: :class:`DevicePeerMissing`; another mode:
    :class:`DeviceProtocolError`); :meth:`send` sends a hand sample; :meth:`poll` waits up to
    ``wait`` s for packets and returns the feedback and bye packets that came, raising
    :class:`DevicePeerLost` when the session has been silent for ``timeout_s`` since its
    last feedback (before the first one, which may take the session a moment to build its
    first tick, :class:`DevicePeerMissing` after ``connect_timeout_s``).
    """

    def __init__(
        self,
        connect: Any,
        mode: str = "position",
        timeout_s: float = 2.0,
        connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
        bind: Any = "0.0.0.0:0",
    ) -> None:
        self.session = parse_address(connect, "connect")
        self.mode = checks.choice("mode", mode, MODES)
        self.timeout_s = checks.positive("timeout_s", timeout_s, "s")
        self.connect_timeout_s = checks.positive("connect_timeout_s", connect_timeout_s, "s")
        self._sock: socket.socket | None = _udp_socket(parse_address(bind, "bind", True), "bind")
        self.welcome: Welcome | None = None
        self.seq = 0
        self._welcomed = math.nan
        self._last_rx = math.nan
        self.counts = dict.fromkeys(("sent", "feedback", "strangers"), 0)

    @property
    def where(self) -> str:
        return f"{self.session[0]}:{self.session[1]}"

    def connect(self) -> Welcome:
        deadline = time.monotonic() + self.connect_timeout_s
        hello_seq = 0
        while self.welcome is None:
            now = time.monotonic()
            if now >= deadline:
                raise DevicePeerMissing(
                    f"no teleop_gym session welcomed this device at {self.where} within "
                    f"connect_timeout_s = {self.connect_timeout_s:g} s: start the session "
                    f"(python -m teleop_gym.device session --listen {self.where}) first"
                )
            try:
                self._sock.sendto(encode_hello(hello_seq, self.mode), self.session)
            except OSError:
                pass  # (nobody there yet: the deadline decides)
            hello_seq += 1
            until = min(now + HELLO_EVERY_S, deadline)
            while self.welcome is None and _wait(self._sock, until - time.monotonic()):
                try:
                    data, sender = self._sock.recvfrom(512)
                except OSError:
                    break
                if sender != self.session:
                    self.counts["strangers"] += 1
                    continue
                packet = decode(data, sender)
                if isinstance(packet, Welcome):
                    if packet.mode != self.mode:
                        raise DeviceProtocolError(
                            f"the session at {self.where} runs mode "
                            f"{packet.mode!r}, this device sends "
                            f"{self.mode!r}"
                        )
                    self.welcome = packet
        self._welcomed = time.monotonic()
        self._last_rx = math.nan  # the watchdog starts at the first feedback
        return self.welcome

    def send(self, stamp: float, value, rate=(0.0, 0.0)) -> int:
        """Send one hand sample (the next ``seq``, returned)."""
        seq = self.seq
        data = encode_hand(
            HandSample(seq, float(stamp), np.asarray(value, float), np.asarray(rate, float))
        )
        try:
            self._sock.sendto(data, self.session)
            self.counts["sent"] += 1
        except (BlockingIOError, InterruptedError):
            pass
        self.seq = seq + 1
        return seq

    def poll(self, wait: float) -> list:
        """The ``(seq, Feedback)`` pairs and :class:`Bye` packets that arrived within
        ``wait`` s (the first one ends the wait), in arrival order."""
        out = []
        if _wait(self._sock, wait):
            while True:
                try:
                    data, sender = self._sock.recvfrom(512)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue
                if sender != self.session:
                    self.counts["strangers"] += 1
                    continue
                packet = decode(data, sender)
                kind = data[3]
                if kind == KIND_WELCOME:
                    continue  # a repeated welcome (the answer to a repeated hello)
                if kind not in (KIND_FEEDBACK, KIND_BYE):
                    raise DeviceProtocolError(
                        f"a {_NAMES[kind]} packet from the session at "
                        f"{self.where}: a session sends welcome, "
                        "feedback and bye packets only"
                    )
                self.counts["feedback"] += kind == KIND_FEEDBACK
                out.append(packet)
        now = time.monotonic()
        if out:
            self._last_rx = now
        elif math.isnan(self._last_rx):  # welcomed, the first tick not yet run
            if now - self._welcomed > self.connect_timeout_s:
                raise DevicePeerMissing(
                    f"the session at {self.where} welcomed this device but sent no feedback "
                    f"within connect_timeout_s = {self.connect_timeout_s:g} s"
                )
        elif now - self._last_rx > self.timeout_s:
            raise DevicePeerLost(
                f"the session at {self.where} went silent: no packet for "
                f"{now - self._last_rx:.3f} s (timeout_s = {self.timeout_s:g} s)",
                self.session,
                now - self._last_rx,
                self.timeout_s,
            )
        return out

    def close(self, bye: bool = True) -> None:
        if self._sock is None:
            return
        if bye and self.welcome is not None:
            try:
                self._sock.sendto(encode_bye(self.seq, 1), self.session)
            except OSError:
                pass
        self._sock.close()
        self._sock = None


def run_peer(
    connect: Any,
    mode: str = "position",
    hand: VirtualHand | None = None,
    record: str | Path | None = None,
    timeout_s: float = 2.0,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    say=print,
) -> dict[str, Any]:
    """The reference peer: a :class:`VirtualHand` on a :class:`DeviceLink`, until the
    session says bye. It answers each feedback packet with the hand's next sample; a driver of
    a real device reads the device where this reads the hand, and commands the feedback's
    ``force`` to the device's motors where this lets the hand feel it (docs/device.md).
    ``record``: a CSV (:func:`teleop_gym.play.write_session`) with one row per hand packet
    sent: ``seq``, ``hand`` (2), ``hand_rate`` (2), and the feedback it answered (``k``,
    ``t``, ``ack``, ``f_hand`` (2), ``x_m`` (2), ``dx_m`` (2), ``flags``; the first row
    answers the welcome, ``k = -1``) with ``rtt`` (s, from sending the hand packet ``ack`` to
    receiving the feedback that used it; NaN where unknown). Returns the counts."""
    hand = VirtualHand(mode) if hand is None else hand
    if hand.mode != mode:
        raise ValueError(f"hand mode must be the peer's mode {mode!r}, actual value: {hand.mode!r}")
    link = DeviceLink(connect, mode, timeout_s, connect_timeout_s)
    rows: list[tuple] = []
    sent_at: list[float] = []
    nan2 = (math.nan, math.nan)
    ended = "stopped"
    try:
        welcome = link.connect()
        say(f"connected to {link.where} (mode {mode}, dt {welcome.dt:g} s)", flush=True)
        stamp, value, rate = hand.sample()
        sent_at.append(time.perf_counter())
        seq = link.send(stamp, value, rate)
        rows.append((seq, *value, *rate, -1, math.nan, -1, *nan2, *nan2, *nan2, 0, math.nan))
        while ended == "stopped":
            for packet in link.poll(0.05):
                if isinstance(packet, Bye):
                    ended = "bye"
                    break
                _, fb = packet
                now = time.perf_counter()
                rtt = now - sent_at[fb.ack] if 0 <= fb.ack < len(sent_at) else math.nan
                hand.feel(fb, welcome.dt)
                stamp, value, rate = hand.sample()
                sent_at.append(time.perf_counter())
                seq = link.send(stamp, value, rate)
                rows.append(
                    (
                        seq,
                        *value,
                        *rate,
                        fb.k,
                        fb.t,
                        fb.ack,
                        *fb.force,
                        *fb.x,
                        *fb.dx,
                        fb.flags,
                        rtt,
                    )
                )
    finally:
        link.close(bye=ended != "bye")
        if record is not None:
            from .play import write_session

            names = (
                "seq",
                "hand1",
                "hand2",
                "hand_rate1",
                "hand_rate2",
                "k",
                "t",
                "ack",
                "f_hand1",
                "f_hand2",
                "x_m1",
                "x_m2",
                "dx_m1",
                "dx_m2",
                "flags",
                "rtt",
            )
            table = np.array(rows, dtype=float).reshape(len(rows), len(names))
            write_session(record, {name: table[:, i] for i, name in enumerate(names)})
    return {"ended": ended, "rows": len(rows), **link.counts}


# ---------------------------------------------------------------------------- a session


@dataclass
class DeviceSession:
    """A recorded session with a device at the master. ``series``: the runner's series (one row
    per tick, as :mod:`teleop_gym.play` records the GUI's) plus :meth:`DeviceOperator.series`
    and ``wall`` (s of wall time at each tick's end since the first tick's start);
    ``metrics``: :func:`teleop_gym.play.score` of them; ``ended``: ``"time up"`` or why it
    ended; ``device``: the device's counts; ``timing``: ``wall_s`` (from the first tick's start
    to the last tick's end), ``realtime``, ``late_ticks`` (ticks that ended more than a tick
    behind the wall-clock schedule), ``max_behind_s``, ``device_us_max`` and
    ``device_us_median`` (µs per tick in the device's read and write)."""

    scenario: str
    series: dict[str, np.ndarray]
    metrics: dict[str, Any]
    ended: str
    device: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        """The CSV at ``path`` (:func:`teleop_gym.play.write_session`) and a JSON beside it
        (metrics, ended, device, timing, the command line); returns the JSON's path."""
        from .play import write_session

        path = Path(path)
        write_session(path, self.series)
        summary = path.with_suffix(".json")
        summary.write_text(
            json.dumps(
                {
                    "scenario": self.scenario,
                    "metrics": self.metrics,
                    "ended": self.ended,
                    "device": self.device,
                    "timing": self.timing,
                    "command": sys.argv,
                },
                indent=1,
                default=float,
            )
            + "\n"
        )
        return summary


class _Pacer:
    """The run's observer: holds each tick to the wall clock (``realtime`` simulated s per
    wall s), ends the run at the tick the device is lost, says bye at the last tick."""

    def __init__(self, operator: DeviceOperator, n: int, realtime: float) -> None:
        self.operator = operator
        self.n = n
        self.realtime = realtime
        self.wall = np.full(n, np.nan)
        self.started: float | None = None
        self.late = 0
        self.max_behind = 0.0

    def __call__(self, system, tick) -> bool:
        period = system.dt / self.realtime
        now = time.perf_counter()
        if self.started is None:
            self.started = now - period  # tick 0 took its share
        k = tick.k
        self.wall[k] = now - self.started
        ahead = (k + 1) * period - (now - self.started)
        if ahead > 0:
            time.sleep(ahead)  # the next tick reads what the device sent meanwhile
        elif -ahead > period:
            self.late += 1
            self.max_behind = max(self.max_behind, -ahead)
        if self.operator.lost is not None:
            return True
        if k == self.n - 1:
            self.operator.device.close()  # bye now, not after the runner's bookkeeping
        return False


def _warm(config) -> None:
    """What the run costs once per process, before the handshake: two ticks of the session's
    system with a still hand (the first tick in a process loads compiled code, 0.5 s here,
    after the device has been written: the driver would see the session fall silent for that
    long) and the Lemma 2 certificate the runner reports (a solve of seconds when it is not on
    disk yet: it would delay the end of the session, and the error of a lost device)."""
    from .stability import channel_certificate

    system = config.build_system(operator=HumanOperator(config.master_params or ArmParams()))
    try:
        sc = config.scenario
        system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
        system.tick()
        system.tick()
        channel_certificate(system.channel, getattr(system.controller.master, "gains", None))
    finally:
        system.close()


def run_session(
    device: Device,
    scenario: str = "case1.2",
    *,
    delay: Any = None,
    controller: Any = "predictive_pd",
    seconds: float | None = None,
    backend: str = "pybullet",
    realtime: float = 1.0,
    seed: int = 0,
    out: str | Path | None = None,
    K: float = 150.0,
    D: float = 8.0,
    max_force: float = 15.0,
    scale: float = 1.0,
) -> DeviceSession:
    """A session of ``scenario``'s world (arms, wall, delay unless ``delay`` is given) for
    ``seconds`` (default: the scenario's) with ``device`` at the master, the physics held to
    the wall clock (``realtime``: simulated s per wall s; > 1 runs faster, for tests), recorded
    by the runner as the GUI's session is and scored with :func:`teleop_gym.play.score`.
    ``out``: save it (:meth:`DeviceSession.save`). ``K``, ``D``, ``max_force``, ``scale``: the
    :class:`DeviceOperator`'s. What runs once per process runs first, without the device (two
    ticks, the Lemma 2 certificate), then the handshake. The device is closed at the end. A
    lost device ends the session at that tick: the :class:`DevicePeerLost` is raised with
    ``session`` (saved to ``out``) holding what was recorded; :class:`DevicePeerMissing` comes
    from the handshake."""
    from .config import TeleopConfig
    from .play import score
    from .runner import run_config

    realtime = checks.positive("realtime", realtime)
    try:
        config = TeleopConfig.make(
            scenario, delay=delay, controller=controller, backend=backend, duration=seconds
        )
        operator = DeviceOperator(device, config.master_params, K, D, max_force, scale)
        pacer = _Pacer(operator, config.n_ticks, realtime)
        _warm(config)
        result = run_config(
            config, seed, delay_free_partner=False, observe=pacer, operator=operator
        )
    finally:
        device.close()
    series = dict(result.series)
    n = len(series["t"])
    series.update(operator.series(n))
    series["wall"] = pacer.wall[:n]
    spent = series["device_us"]
    stats = getattr(device, "stats", None)
    lost = operator.lost
    session = DeviceSession(
        config.scenario.name,
        series,
        score(series, config.scenario.name),
        f"device lost: {lost}" if lost else "time up",
        stats() if callable(stats) else {},
        {
            "wall_s": float(pacer.wall[n - 1]) if n else 0.0,
            "realtime": realtime,
            "late_ticks": pacer.late,
            "max_behind_s": pacer.max_behind,
            "device_us_max": float(np.max(spent)) if n else math.nan,
            "device_us_median": float(np.median(spent)) if n else math.nan,
        },
    )
    if out is not None:
        session.save(out)
    if lost is not None:
        lost.session = session
        raise lost
    return session


# ---------------------------------------------------------------------------- command line


def _move_argument(text: str) -> np.ndarray:
    """``--move DX,DY`` (m): two finite numbers (:func:`teleop_gym.checks.vector`, as
    :class:`VirtualHand` checks ``move``), else a usage error naming the value (exit 2)."""
    try:
        value: Any = [float(v) for v in text.split(",")]
    except ValueError:
        value = text  # (not numbers: refused below with the text as given)
    try:
        return checks.vector("--move", value, 2, "m")
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m teleop_gym.device", description=__doc__.splitlines()[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("session", help="run a session with a device at the master")
    run.add_argument("--listen", default="127.0.0.1:9870", help="HOST:PORT to listen on")
    run.add_argument("--mode", default="position", help="position or force")
    run.add_argument("--scenario", default="case1.2", help="world and delay (default: wall)")
    run.add_argument("--delay", default=None, help="delay spec: seconds, 'case1', 'case2'")
    run.add_argument("--controller", default="predictive_pd")
    run.add_argument("--backend", default="pybullet")
    run.add_argument("--seconds", type=float, default=60.0, help="session length (s)")
    run.add_argument(
        "--realtime", type=float, default=1.0, help="simulated seconds per wall second (default 1)"
    )
    run.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        help="s of silence from the device that end the session",
    )
    run.add_argument(
        "--connect-timeout",
        type=float,
        default=DEFAULT_CONNECT_TIMEOUT_S,
        help="s to wait for the device's hello",
    )
    run.add_argument("--max-force", type=float, default=15.0, help="hand force limit (N)")
    run.add_argument("--scale", type=float, default=1.0, help="master m per device m")
    run.add_argument("--out", type=Path, default=Path("device_session.csv"))
    peer = sub.add_parser("peer", help="play a device: a virtual hand (the reference driver)")
    peer.add_argument("--connect", default="127.0.0.1:9870", help="the session's HOST:PORT")
    peer.add_argument("--mode", default="position", help="position or force")
    peer.add_argument(
        "--move",
        type=_move_argument,
        default=DEFAULT_MOVE,
        help="the hand's move DX,DY (m; default: case 1.2's push)",
    )
    peer.add_argument("--record", type=Path, default=None, help="CSV of what it sent and got")
    peer.add_argument(
        "--timeout", type=float, default=2.0, help="s of silence from the session that end the peer"
    )
    peer.add_argument("--connect-timeout", type=float, default=DEFAULT_CONNECT_TIMEOUT_S)
    args = parser.parse_args(argv)
    from .channel import delay_argument

    try:
        if args.command == "peer":
            counts = run_peer(
                args.connect,
                args.mode,
                VirtualHand(args.mode, args.move),
                args.record,
                args.timeout,
                args.connect_timeout,
            )
            print(
                f"peer done ({counts['ended']}): {counts['sent']} hand packets sent, "
                f"{counts['feedback']} feedback packets received"
            )
            return 0
        if not (math.isfinite(args.seconds) and args.seconds > 0):
            raise ValueError(f"--seconds must be > 0, actual value: {args.seconds!r}")
        device = UDPDevice(args.listen, args.mode, args.timeout, args.connect_timeout)
    except DeviceError as err:  # (before ValueError: a protocol error is both)
        print(f"teleop_gym.device: {err}", file=sys.stderr)
        return 1
    except ValueError as err:
        parser.error(str(err))
    host, port = device.address
    print(
        f"listening on {host}:{port} (mode {args.mode}): start the device's driver, e.g. "
        f"python -m teleop_gym.device peer --connect {host}:{port} --mode {args.mode}",
        flush=True,
    )
    try:
        session = run_session(
            device,
            args.scenario,
            delay=delay_argument(args.delay),
            controller=args.controller,
            seconds=args.seconds,
            backend=args.backend,
            realtime=args.realtime,
            out=args.out,
            max_force=args.max_force,
            scale=args.scale,
        )
    except DeviceError as err:
        saved = f" (recorded up to the loss: {args.out})" if getattr(err, "session", None) else ""
        print(f"teleop_gym.device: {err}{saved}", file=sys.stderr)
        return 1
    except ValueError as err:
        parser.error(str(err))
    print(
        f"{len(session.series['t'])} ticks recorded -> {args.out} (metrics: "
        f"{args.out.with_suffix('.json')}); RMS coordination error "
        f"{session.metrics['rms_coordination_error']:.4f} rad"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
