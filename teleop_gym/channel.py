# Delay profiles, packet loss and jitter, and the two-way packet channel between master and slave.
"""The communication channel of a bilateral teleoperator (no physics).

A :class:`DelayProfile` gives the delay ``T(t)`` (seconds) experienced by a packet that is
received at time ``t``; it declares its bounds ``T*`` (``t_max``) and ``T+`` (``rate_max``)
of the paper's Assumption 1, eq (3): ``0 <= T(t) <= T*`` and ``|dT/dt| <= T+ < 1``.

What ``rate_max`` means, per profile (a declared bound is never below the realised rate; the
realised rate is the largest ``|dT/dt|`` the profile actually produces):

| profile | ``rate_max`` (T+) | realised peak ``|dT/dt|`` |
|---|---|---|
| :class:`ConstantDelay` | 0 | 0 |
| :class:`SinusoidalDelay` | ``|amplitude omega|`` unless declared larger | ``|amplitude omega|`` |
| :class:`RandomSmoothDelay` | an upper bound by construction | below it, often far below |
| :class:`TraceDelay` | the steepest segment unless declared larger | the steepest segment |
| :class:`TriangleDelay` | the slope | the slope: exactly ``rate_max`` |

:class:`RandomSmoothDelay` only ever *slows* its sum of sines down to meet ``rate_max``, never
speeds it up, and its phases rarely align: with the default frequencies a spec with
``t_max=0.6, rate_max=0.95`` realises 0.18 to 0.33. To stress Assumption 1 at a given ``T+`` use
:class:`TriangleDelay` (spec ``{"type": "triangle", "t_min": ..., "t_max": ..., "rate_max":
...}``), whose slope is ``+-rate_max`` everywhere but at its corners. The declared ``T+`` is
what the controllers use (the wave scheme's ``sqrt(1 - T+)``); a :class:`Link` checks the
realised values at run time (``t - T(t)`` must never go back), whatever is declared.

A :class:`Link` carries packets in one direction. Within tick ``n`` the sender calls
``send(n, payload)``, then the receiver calls ``receive(n)``. A packet sent at tick ``j`` has
arrived at tick ``n`` iff ``j dt + jitter_j <= n dt - T(n dt)`` (to within ``1e-9`` s, so that a
constant delay of ``k dt`` yields exactly the packet of tick ``n - k``). The receiver holds the
newest arrived packet by send stamp until a newer one arrives, so it never goes back in time;
each packet carries its send stamp, from which the receiver measures the delay (Assumption 2).
``receive(n)`` returns the held packet; :attr:`Link.arrivals` lists *every* packet that arrived
at tick ``n``, in stamp order (while ``T(t)`` shrinks, two or more arrive in one tick).

A :class:`Channel` is two links, ``forward`` (master -> slave) and ``backward``
(slave -> master). :func:`make_channel` builds one from a compact spec, e.g. ``0.1``,
``"case1"``, ``{"type": "sinusoid", "mean": 0.5, "amplitude": 0.3}`` or
``{"forward": "case1", "backward": 0.2, "loss": {"type": "gilbert_elliott", "rate": 0.05,
"burst": 4}, "jitter": 0.002}``.
"""

from __future__ import annotations

import copy
import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import checks
from ._spec import build
from .defaults import DT
from .kernels import channel_row as _kc

__all__ = [
    "DT",
    "PRESETS",
    "BernoulliLoss",
    "Channel",
    "ConstantDelay",
    "DelayProfile",
    "GilbertElliottLoss",
    "Link",
    "LossModel",
    "PacketRate",
    "Packet",
    "RandomSmoothDelay",
    "SinusoidalDelay",
    "TraceDelay",
    "TriangleDelay",
    "delay_argument",
    "make_channel",
    "make_loss",
    "make_profile",
]

_TOL = 1e-9  # s; arrival and bound tolerance, far below one tick
_BLOCK = 1024  # uniform variates drawn from the generator at a time
_RING = 2 * _BLOCK  # the variates a row's own ring holds (a tick reads 2 at most)
_KC = None  # kernels.channel, loaded on the first call of a link's kernel


def _k():
    """:mod:`teleop_gym.kernels.channel`, the links' kernels (numba loads with it: on first
    use, not when the scenarios build their channels at import)."""
    global _KC
    if _KC is None:
        from .kernels import channel

        _KC = channel
    return _KC


# the profile row of a delay the caller gives the link's kernel (kind -1), and the packet
# ring of a link that has sent nothing yet
_GIVEN = (np.zeros(1), np.full(_kc.QL_W, -1, np.int64), np.zeros((1, _kc.TR_W, 1)))
_EMPTY = np.zeros((1, 1, 2))


def _spawn(rng: np.random.Generator, n: int) -> list[np.random.Generator]:
    """``n`` independent child generators drawn from ``rng`` (any numpy >= 1.24)."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, actual value: {rng!r}")
    entropy = rng.integers(0, 2**63, size=4).tolist()
    return [np.random.default_rng(s) for s in np.random.SeedSequence(entropy).spawn(n)]


class _Variates:
    """Uniform variates on [0, 1) of stream ``stream`` of a kernel row (a loss model's or a
    link's): drawn from ``rng`` in blocks of ``_BLOCK`` into the row's ring ``ub[0, stream]``,
    whose read and write counts are the row's ``st[LS_UREAD + stream]``,
    ``st[LS_UWRITE + stream]``; the kernel reads them one at a time."""

    __slots__ = ("_rng", "_st", "_stream", "_ub")

    def __init__(self, rng: np.random.Generator, st: np.ndarray, ub: np.ndarray, stream: int):
        self._rng, self._st, self._ub, self._stream = rng, st, ub, stream
        st[_kc.LS_UREAD + stream] = st[_kc.LS_UWRITE + stream] = 0

    def need(self, n: int) -> None:
        """At least ``n`` unread variates in the ring (a block drawn where fewer are)."""
        st, w = self._st, _kc.LS_UWRITE + self._stream
        if st[w] - st[_kc.LS_UREAD + self._stream] < n:
            size = self._ub.shape[2]
            self._ub[0, self._stream, (st[w] + np.arange(_BLOCK)) % size] = self._rng.random(_BLOCK)
            st[w] += _BLOCK

    def left(self) -> np.ndarray:
        """The unread variates, in order (a copy: the ring stays as it is)."""
        st, s = self._st, self._stream
        read = np.arange(st[_kc.LS_UREAD + s], st[_kc.LS_UWRITE + s])
        return self._ub[0, s, read % self._ub.shape[2]]


# --- delay profiles ---------------------------------------------------------------------


class DelayProfile:
    """Base class: a delay ``T(t)`` in seconds at receive time ``t`` (seconds).

    Subclasses set ``t_max`` (T*, s) and ``rate_max`` (T+, bound on ``|dT/dt|``, < 1) so that
    eq (3) holds for every ``t``; a :class:`Link` also checks the values it gets at run time.
    """

    t_max: float
    rate_max: float

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the random parts (if any) of the profile for a new episode."""

    def __call__(self, t: float) -> float:
        raise NotImplementedError

    def check_dt(self, dt: float) -> None:
        """Raise ``ValueError`` if the profile cannot be used with control tick ``dt``."""

    def _identity(self) -> tuple | None:
        """A key equal for profiles that give the same ``T(t)`` whatever the rng; None if random."""
        return None


class _RowProfile(DelayProfile):
    """A built-in profile: its parameters are a row of :mod:`teleop_gym.kernels.channel`
    (``_pf``, ``_pi``, ``_table``, written from :meth:`_row` at construction, at :meth:`reset`
    and when a public attribute is assigned), and ``T(t)`` is the kernel's ``delay`` of it."""

    _KIND: int

    def _row(self) -> list[float]:
        """The profile's float parameters (its kind's, as ``kernels.channel`` lays them out)."""
        raise NotImplementedError

    def _write(self) -> None:
        pf = np.array(self._row(), dtype=float)
        pi = np.zeros(_kc.QL_W, dtype=np.int64)
        pi[_kc.QL_PROF] = self._KIND
        trace = getattr(self, "_trace", None)
        if trace is None:
            trace = np.zeros((1, _kc.TR_W, 1))
        pi[_kc.QL_TRACE_N] = trace.shape[2]
        object.__setattr__(self, "_pf", pf)
        object.__setattr__(self, "_pi", pi)
        object.__setattr__(self, "_table", trace)

    def __setattr__(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)
        if name[0] != "_" and "_pf" in self.__dict__:
            self._write()

    def __call__(self, t: float) -> float:
        return _k().profile_delay(self._pf, self._pi, self._table, float(t))

    def write_row(self, pf: np.ndarray, pi: np.ndarray, trace: np.ndarray) -> None:
        """Copy the profile's row into a link's: ``pf`` its ``kernels.channel.PROFILE_W``
        float parameters, ``pi`` its ``QL_W`` int parameters, ``trace`` its table (3, n)."""
        if self._pf.size > pf.size:
            raise ValueError(
                f"a smooth random delay of {(self._pf.size - 4) // 3} terms: the batched engine "
                f"holds at most {(_kc.PROFILE_W - 4) // 3}"
            )
        pf[:] = 0.0
        pf[: self._pf.size] = self._pf
        pi[_kc.QL_PROF] = self._pi[_kc.QL_PROF]
        pi[_kc.QL_TRACE_N] = self._pi[_kc.QL_TRACE_N]
        n = self._table.shape[2]
        trace[:] = 0.0
        trace[:, :n] = self._table[0]


class ConstantDelay(_RowProfile):
    """``T(t) = delay`` seconds; ``t_max`` may be declared larger than ``delay``."""

    _KIND = _kc.CONSTANT

    def __init__(self, delay: float, t_max: float | None = None) -> None:
        self.delay = checks.nonnegative("delay", delay, "s")
        self.t_max = checks.declared_bound("t_max", t_max, self.delay, _TOL)
        self.rate_max = 0.0
        self._write()

    def _row(self) -> list[float]:
        return [self.delay]

    def _identity(self) -> tuple:
        return ("constant", self.delay)

    def __repr__(self) -> str:
        return f"ConstantDelay({self.delay!r})"


class SinusoidalDelay(_RowProfile):
    """``T(t) = mean + amplitude sin(omega t + phase)`` (s, rad/s, rad), as in the paper's cases.

    The bounds are ``T* = mean + |amplitude|`` and ``T+ = |amplitude omega|`` unless declared
    larger. With ``random_phase=True`` each :meth:`reset` draws the phase uniformly in [0, 2 pi).
    """

    _KIND = _kc.SINUSOID

    def __init__(
        self,
        mean: float,
        amplitude: float,
        omega: float = 1.0,
        phase: float = 0.0,
        t_max: float | None = None,
        rate_max: float | None = None,
        random_phase: bool = False,
    ) -> None:
        self.mean = checks.finite("mean", mean)
        self.amplitude = checks.finite("amplitude", amplitude)
        self.omega = checks.finite("omega", omega)
        self.phase = checks.finite("phase", phase)
        self.random_phase = checks.boolean("random_phase", random_phase)
        if self.mean - abs(self.amplitude) < 0:
            raise ValueError(
                f"delay must be >= 0 s (its least value is mean - |amplitude|), actual value: "
                f"{self.mean - abs(self.amplitude)!r} (mean={self.mean!r}, "
                f"amplitude={self.amplitude!r})"
            )
        own_rate = checks.rate_bound("|amplitude * omega|", abs(self.amplitude * self.omega))
        self.t_max = checks.declared_bound("t_max", t_max, self.mean + abs(self.amplitude), _TOL)
        self.rate_max = checks.rate_bound(
            "rate_max", checks.declared_bound("rate_max", rate_max, own_rate, _TOL)
        )
        self._write()

    @classmethod
    def case1(cls) -> SinusoidalDelay:
        """The paper's case 1: ``T(t) = 0.25 + 0.1 sin t`` (T* = 0.35 s, T+ = 0.1)."""
        return cls(0.25, 0.1)

    @classmethod
    def case2(cls) -> SinusoidalDelay:
        """The paper's case 2: ``T(t) = 0.5 + 0.3 sin t`` (T* = 0.8 s, T+ = 0.3)."""
        return cls(0.5, 0.3)

    def reset(self, rng: np.random.Generator) -> None:
        if self.random_phase:
            self.phase = float(rng.uniform(0.0, 2 * math.pi))

    def _row(self) -> list[float]:
        return [self.mean, self.amplitude, self.omega, self.phase]

    def _identity(self) -> tuple | None:
        if self.random_phase:
            return None
        return ("sinusoid", self.mean, self.amplitude, self.omega, self.phase)

    def __repr__(self) -> str:
        return (
            f"SinusoidalDelay(mean={self.mean!r}, amplitude={self.amplitude!r}, "
            f"omega={self.omega!r}, phase={self.phase!r})"
        )


class RandomSmoothDelay(_RowProfile):
    """A smooth random delay in ``[t_min, t_max]`` with ``|dT/dt| <= rate_max``, for training.

    ``T(t) = c + sum_k a_k sin(w_k t + phi_k)`` with ``c = (t_min + t_max) / 2``, positive
    weights ``a_k`` summing to ``(t_max - t_min) / 2``, frequencies ``w_k`` drawn in
    ``[omega_min, omega_max]`` rad/s and phases in [0, 2 pi), all drawn at :meth:`reset`.
    Then ``|T - c| <= sum a_k`` and ``|dT/dt| <= sum a_k w_k``; where the latter would exceed
    ``rate_max`` all frequencies are scaled down by the same factor (the signal is slowed), so
    both bounds hold by construction. Until the first reset it behaves as if reset with
    ``numpy.random.default_rng(0)``.

    ``rate_max`` is a declared bound, not a target: the frequencies are never scaled *up*, and
    the terms' peaks rarely coincide, so the realised ``max |dT/dt|`` is usually well below it
    (about ``(t_max - t_min) / 2`` times a typical frequency: 0.18 to 0.33 over five seeds for
    ``t_max=0.6`` and any ``rate_max`` from 0.6 up). Use :class:`TriangleDelay` to realise a
    given ``T+``.
    """

    _KIND = _kc.SMOOTH

    def __init__(
        self,
        t_max: float,
        rate_max: float,
        t_min: float = 0.0,
        n_terms: int = 6,
        omega_min: float = 0.1,
        omega_max: float = 2.0,
    ) -> None:
        self.t_max = checks.nonnegative("t_max", t_max, "s")
        self.rate_max = checks.rate_bound("rate_max", rate_max)
        self.t_min = checks.nonnegative("t_min", t_min, "s")
        if self.t_min > self.t_max:
            raise ValueError(f"t_min must be <= t_max={self.t_max!r}, actual value: {t_min!r}")
        self.n_terms = checks.count("n_terms", n_terms)
        self.omega_min = checks.positive("omega_min", omega_min, "rad/s")
        self.omega_max = checks.finite("omega_max", omega_max)
        if not self.omega_min <= self.omega_max:
            raise ValueError(
                f"omega_max must be >= omega_min={self.omega_min!r} rad/s, actual value: "
                f"{omega_max!r}"
            )
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        half_range = 0.5 * (self.t_max - self.t_min)
        weights = rng.uniform(0.5, 1.0, self.n_terms)
        amplitudes = half_range * weights / weights.sum()
        omegas = rng.uniform(self.omega_min, self.omega_max, self.n_terms)
        phases = rng.uniform(0.0, 2 * math.pi, self.n_terms)
        rate = float(np.sum(amplitudes * omegas))
        if rate > self.rate_max:
            omegas = omegas * (self.rate_max / rate)
        # the kernel's row: centre, range, count, then each term's (a_k, w_k, phi_k); the
        # clamp to the range keeps the rate bound and removes rounding outside it
        self._terms = np.stack([amplitudes, omegas, phases], axis=1).ravel().tolist()
        self._write()

    def _row(self) -> list[float]:
        centre = 0.5 * (self.t_min + self.t_max)
        return [centre, self.t_min, self.t_max, float(self.n_terms), *self._terms]

    def __repr__(self) -> str:
        return (
            f"RandomSmoothDelay(t_max={self.t_max!r}, rate_max={self.rate_max!r}, "
            f"t_min={self.t_min!r}, n_terms={self.n_terms!r})"
        )


class TriangleDelay(_RowProfile):
    """A triangle wave between ``t_min`` and ``t_max`` (s) with slope ``+-rate_max`` (s/s).

    ``T(t)`` rises from ``t_min`` at slope ``rate_max`` to ``t_max``, falls back at the same
    slope, and repeats with period ``2 (t_max - t_min) / rate_max`` s. Its realised peak
    ``|dT/dt|`` *is* the declared ``T+``, so it stresses Assumption 1 at exactly that rate
    (with ``rate_max`` near 1 the arrival horizon ``t - T(t)`` nearly stops while ``T`` rises,
    and about two packets arrive per tick while it falls). ``phase`` (s) shifts the wave:
    ``T(t) = tri(t + phase)``; with ``random_phase=True`` each :meth:`reset` draws it uniformly
    over one period.
    """

    _KIND = _kc.TRIANGLE

    def __init__(
        self,
        t_max: float,
        rate_max: float,
        t_min: float = 0.0,
        phase: float = 0.0,
        random_phase: bool = False,
    ) -> None:
        self.t_max = checks.nonnegative("t_max", t_max, "s")
        self.t_min = checks.nonnegative("t_min", t_min, "s")
        if not self.t_min < self.t_max:
            raise ValueError(
                f"t_min must be < t_max={self.t_max!r} s (a triangle needs a range), "
                f"actual value: {t_min!r}"
            )
        self.rate_max = checks.rate_bound("rate_max", rate_max)
        if self.rate_max == 0:
            raise ValueError(
                f"rate_max (the triangle's slope) must be in (0, 1) s/s, actual value: {rate_max!r}"
            )
        self.phase = checks.finite("phase", phase)
        self.random_phase = checks.boolean("random_phase", random_phase)
        self.period = 2.0 * (self.t_max - self.t_min) / self.rate_max
        self._write()

    def reset(self, rng: np.random.Generator) -> None:
        if self.random_phase:
            self.phase = float(rng.uniform(0.0, self.period))

    def _row(self) -> list[float]:
        return [self.t_min, self.t_max - self.t_min, self.rate_max, self.phase]

    def _identity(self) -> tuple | None:
        if self.random_phase:
            return None
        return ("triangle", self.t_min, self.t_max, self.rate_max, self.phase)

    def __repr__(self) -> str:
        return (
            f"TriangleDelay(t_max={self.t_max!r}, rate_max={self.rate_max!r}, "
            f"t_min={self.t_min!r}, phase={self.phase!r})"
        )


class TraceDelay(_RowProfile):
    """Replay of a recorded delay trace: ``delays[i]`` (s) at receive times ``times[i]`` (s).

    Linearly interpolated between samples, held constant before the first and after the last.
    Times must increase strictly; every segment's slope must be < 1 in magnitude (Assumption
    1). ``t_max`` and ``rate_max`` default to the trace's own maximum delay and slope. The
    sample spacing must be a multiple of the control tick (checked by :meth:`check_dt`).
    Evaluation is O(log n) (a bisection of the sample times).
    """

    _KIND = _kc.TRACE

    def __init__(
        self,
        times: Sequence[float] | np.ndarray,
        delays: Sequence[float] | np.ndarray,
        t_max: float | None = None,
        rate_max: float | None = None,
    ) -> None:
        try:
            times_arr = np.asarray(times, dtype=float)
            delays_arr = np.asarray(delays, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"trace times and delays must be numbers (s), actual values: {times!r}, {delays!r}"
            ) from None
        if times_arr.ndim != 1 or delays_arr.shape != times_arr.shape or times_arr.size < 1:
            raise ValueError(
                f"trace times and delays must be 1-D of the same length >= 1, actual shapes: "
                f"{times_arr.shape} and {delays_arr.shape}"
            )
        for name, arr in (("time", times_arr), ("delay", delays_arr)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(
                    f"trace {name} must be finite, actual value at sample {bad[0]}: {arr[bad[0]]!r}"
                )
        negative = np.flatnonzero(delays_arr < 0)
        if negative.size:
            i = negative[0]
            raise ValueError(
                f"trace delay must be >= 0 s, actual value at sample {i}: {delays_arr[i]!r}"
            )
        steps = np.diff(times_arr)
        back = np.flatnonzero(steps <= 0)
        if back.size:
            i = back[0] + 1
            raise ValueError(
                f"trace times must increase strictly, actual value at sample {i}: "
                f"{times_arr[i]!r} after {times_arr[i - 1]!r}"
            )
        slopes = np.diff(delays_arr) / steps if steps.size else np.zeros(0)
        steep = np.flatnonzero(np.abs(slopes) >= 1)
        if steep.size:
            i = steep[0]
            raise ValueError(
                f"trace slope |dT/dt| must be < 1 (Assumption 1, else packets reorder), actual "
                f"value {slopes[i]!r} between t={times_arr[i]!r} and t={times_arr[i + 1]!r} s"
            )
        own_rate = float(np.max(np.abs(slopes))) if slopes.size else 0.0
        self.t_max = checks.declared_bound("t_max", t_max, float(np.max(delays_arr)), _TOL)
        self.rate_max = checks.rate_bound(
            "rate_max", checks.declared_bound("rate_max", rate_max, own_rate, _TOL)
        )
        self._times = times_arr.tolist()
        self._delays = delays_arr.tolist()
        self._trace = np.zeros((1, _kc.TR_W, times_arr.size))  # the kernel's table
        self._trace[0, _kc.TR_TIMES] = times_arr
        self._trace[0, _kc.TR_DELAYS] = delays_arr
        self._trace[0, _kc.TR_SLOPES, : slopes.size] = slopes
        self._write()

    @classmethod
    def from_csv(cls, path: str | os.PathLike, **bounds: float | None) -> TraceDelay:
        """Read a CSV file with a header naming columns ``time`` and ``delay`` (seconds)."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"delay trace file {str(path)!r} does not exist")
        with path.open(newline="") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            if header is None:
                raise ValueError(f"{path}: empty trace file, expected a header 'time,delay'")
            names = [name.strip().lower() for name in header]
            missing = [c for c in ("time", "delay") if c not in names]
            if missing:
                raise ValueError(
                    f"{path}: trace file lacks column(s) {missing}, expected 'time' and 'delay',"
                    f" actual header: {header}"
                )
            i_time, i_delay = names.index("time"), names.index("delay")
            times, delays = [], []
            for line, row in enumerate(reader, start=2):
                if not row or all(not cell.strip() for cell in row):
                    continue
                try:
                    times.append(float(row[i_time]))
                    delays.append(float(row[i_delay]))
                except (IndexError, ValueError):
                    raise ValueError(
                        f"{path}, line {line}: expected numbers in columns time and delay, "
                        f"actual row: {row}"
                    ) from None
        if not times:
            raise ValueError(f"{path}: trace file has a header but no samples")
        try:
            return cls(times, delays, **bounds)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None

    def check_dt(self, dt: float) -> None:
        if len(self._times) < 2:
            return
        ticks = np.diff(np.asarray(self._times)) / dt
        off = np.flatnonzero(
            (np.abs(ticks - np.round(ticks)) > 1e-6 * np.maximum(1, ticks)) | (ticks < 1 - 1e-6)
        )
        if off.size:
            i = off[0]
            raise ValueError(
                f"trace sample spacing must be a multiple of dt={dt!r} s, actual spacing "
                f"{self._times[i + 1] - self._times[i]!r} s at t={self._times[i]!r} s"
            )

    def _row(self) -> list[float]:
        return []

    def _identity(self) -> tuple:
        return ("trace", tuple(self._times), tuple(self._delays))

    def __repr__(self) -> str:
        return f"TraceDelay(<{len(self._times)} samples>, t_max={self.t_max!r})"


PRESETS = {
    "none": lambda: ConstantDelay(0.0),
    "case1": SinusoidalDelay.case1,
    "case2": SinusoidalDelay.case2,
}

_PROFILE_TYPES: dict[str, type[DelayProfile]] = {
    "constant": ConstantDelay,
    "sinusoid": SinusoidalDelay,
    "sinusoidal": SinusoidalDelay,
    "random": RandomSmoothDelay,
    "random_smooth": RandomSmoothDelay,
    "trace": TraceDelay,
    "triangle": TriangleDelay,
}


def delay_argument(text: str | None) -> Any:
    """A delay spec from a command line: a number of seconds (``"0.3"`` -> 0.3), else the text
    itself (a name such as ``"case2"`` or a trace path), checked later by :func:`make_channel`;
    None stays None (the scenario's delay)."""
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        return text


def make_profile(spec: Any) -> DelayProfile:
    """A :class:`DelayProfile` from a spec.

    - a number: constant delay in seconds;
    - a name: ``"none"`` (zero delay), ``"case1"``, ``"case2"`` (the paper's sinusoids), or the
      path of a CSV trace (ending in ``.csv``);
    - a dict with ``"type"`` one of ``constant`` (``delay``), ``sinusoid`` (``mean``,
      ``amplitude``, ``omega``, ``phase``, ``t_max``, ``rate_max``, ``random_phase``),
      ``random`` (``t_max``, ``rate_max``, ``t_min``, ``n_terms``, ``omega_min``,
      ``omega_max``), ``triangle`` (``t_max``, ``rate_max``, ``t_min``, ``phase``,
      ``random_phase``: slope exactly ``+-rate_max``) or ``trace`` (``path``, or ``times``
      and ``delays``; ``t_max``, ``rate_max``); a ``preset`` type takes ``name``;
    - a :class:`DelayProfile`, returned as is.
    """
    if isinstance(spec, DelayProfile):
        return spec
    if isinstance(spec, (int, float, np.integer, np.floating)) and not isinstance(spec, bool):
        return ConstantDelay(spec)
    if isinstance(spec, os.PathLike) or (isinstance(spec, str) and spec.endswith(".csv")):
        return TraceDelay.from_csv(spec)
    if isinstance(spec, str):
        if spec not in PRESETS:
            raise ValueError(
                f"unknown delay name {spec!r}, expected one of {sorted(PRESETS)} or a .csv path"
            )
        return PRESETS[spec]()
    if isinstance(spec, Mapping):
        if "type" not in spec:
            raise ValueError(
                f"a delay profile dict needs a 'type' among {sorted(_PROFILE_TYPES)}, "
                f"actual keys: {sorted(spec)}"
            )
        kind = spec["type"]
        if not isinstance(kind, str):
            raise ValueError(
                f"delay 'type' must be one of {sorted(_PROFILE_TYPES)}, actual value: {kind!r}"
            )
        params = {k: v for k, v in spec.items() if k != "type"}
        if kind == "preset":
            if set(params) != {"name"}:
                raise ValueError(
                    f"a 'preset' delay takes only 'name', actual keys: {sorted(params)}"
                )
            if params["name"] not in PRESETS:
                raise ValueError(
                    f"preset name must be one of {sorted(PRESETS)}, actual value: "
                    f"{params['name']!r}"
                )
            return make_profile(params["name"])
        if kind == "trace" and "path" in params:
            path = params.pop("path")
            unknown = sorted(set(params) - {"t_max", "rate_max"})
            if unknown:
                raise ValueError(f"unknown key(s) {unknown} for 'trace' with a path")
            return TraceDelay.from_csv(path, **params)
        if kind not in _PROFILE_TYPES:
            raise ValueError(
                f"unknown delay type {kind!r}, expected one of {sorted(_PROFILE_TYPES)}"
            )
        return build(kind, _PROFILE_TYPES[kind], params)
    raise ValueError(
        f"cannot build a delay profile from {spec!r}: expected a number (s), a name "
        f"{sorted(PRESETS)}, a dict with 'type', or a DelayProfile"
    )


# --- packet loss ------------------------------------------------------------------------


class LossModel:
    """Base class of seeded packet-loss models; ``rate`` is the long-run loss probability."""

    rate: float

    def reset(self, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def lost(self) -> bool:
        """Whether the next packet sent is lost (one call per packet)."""
        raise NotImplementedError


class _RowLoss(LossModel):
    """A built-in loss model: its parameters and state are a link row of
    :mod:`teleop_gym.kernels.channel` (``_pf``, ``_pi``, ``_st``, its variates in ``_ub``),
    and :meth:`lost` is the kernel's ``lost`` of it."""

    _KIND: int
    _DRAWS = 1  # variates one packet takes (0: none, no stream)

    def _row(self, *params: float) -> None:
        self._pf = np.zeros(_kc.PL_W)
        self._pf[_kc.PL_LOSS : _kc.PL_LOSS + len(params)] = params
        self._pi = np.zeros(_kc.QL_W, dtype=np.int64)
        self._pi[_kc.QL_LOSS] = self._KIND
        self._st = np.zeros(_kc.LS_W + 1, dtype=np.int64)
        self._ub = np.zeros((1, 1, _RING))
        self._variates: _Variates | None = None

    def reset(self, rng: np.random.Generator) -> None:
        self._st[:] = 0
        self._variates = _Variates(rng, self._st, self._ub, 0)

    def lost(self) -> bool:
        if self._variates is not None:
            self._variates.need(self._DRAWS)
        return bool(_k().loss_lost(self._st, self._pf, self._pi, self._ub))

    def write_row(self, pf: np.ndarray, pi: np.ndarray, st: np.ndarray) -> None:
        """Copy the model's parameters and state into a link's blocks (its variates are the
        engine's to copy: ``_variates.left()``)."""
        pf[_kc.PL_LOSS : _kc.PL_LOSS + 4] = self._pf[_kc.PL_LOSS : _kc.PL_LOSS + 4]
        pi[_kc.QL_LOSS] = self._pi[_kc.QL_LOSS]
        st[_kc.LS_BAD] = self._st[_kc.LS_BAD]


class BernoulliLoss(_RowLoss):
    """Each packet is lost independently with probability ``p`` in [0, 1)."""

    _KIND = _kc.BERNOULLI

    def __init__(self, p: float) -> None:
        self.p = checks.probability("loss probability p", p)
        self.rate = self.p
        self._row(self.p)
        self.reset(np.random.default_rng(0))

    def __repr__(self) -> str:
        return f"BernoulliLoss(p={self.p!r})"


class GilbertElliottLoss(_RowLoss):
    """Bursty loss: a two-state (good/bad) Markov chain, one step per packet.

    ``p_gb`` and ``p_bg`` are the per-packet probabilities of moving good -> bad and
    bad -> good; a packet is lost with probability ``loss_good`` in the good state and
    ``loss_bad`` in the bad one (1 by default: the Gilbert model). The long-run loss rate is
    ``pi_b loss_bad + (1 - pi_b) loss_good`` with ``pi_b = p_gb / (p_gb + p_bg)``; the state at
    reset is drawn from that stationary distribution. :meth:`from_rate` builds the Gilbert
    model from a loss rate and a mean burst length (packets).
    """

    _KIND, _DRAWS = _kc.GILBERT, 2

    def __init__(
        self, p_gb: float, p_bg: float, loss_good: float = 0.0, loss_bad: float = 1.0
    ) -> None:
        self.p_gb = checks.probability("p_gb (good -> bad)", p_gb, upper_closed=True)
        self.p_bg = checks.probability("p_bg (bad -> good)", p_bg, upper_closed=True)
        if self.p_bg == 0:
            raise ValueError(
                f"p_bg (bad -> good) must be > 0 (else the link dies for good), actual value: "
                f"{p_bg!r}"
            )
        self.loss_good = checks.probability("loss_good", loss_good)
        self.loss_bad = checks.probability("loss_bad", loss_bad, upper_closed=True)
        self.pi_bad = self.p_gb / (self.p_gb + self.p_bg)
        self.rate = self.pi_bad * self.loss_bad + (1 - self.pi_bad) * self.loss_good
        if self.rate >= 1:
            raise ValueError(f"long-run loss rate must be < 1, actual value: {self.rate!r}")
        self._row(self.p_gb, self.p_bg, self.loss_good, self.loss_bad)
        self.reset(np.random.default_rng(0))

    @classmethod
    def from_rate(cls, rate: float, burst: float) -> GilbertElliottLoss:
        """Gilbert model with long-run loss ``rate`` in [0, 1) and mean burst ``burst`` >= 1."""
        rate = checks.probability("loss rate", rate)
        burst = checks.finite("burst", burst)
        if burst < 1:
            raise ValueError(f"mean burst length must be >= 1 packet, actual value: {burst!r}")
        shortest = rate / (1 - rate)  # the burst at which p_gb reaches 1
        if burst < shortest:
            raise ValueError(
                f"loss rate {rate!r} needs a mean burst >= rate / (1 - rate) = "
                f"{shortest!r} packets, actual value: {burst!r}"
            )
        p_bg = 1.0 / burst
        # at burst == shortest the quotient can round to just above 1: that is p_gb = 1
        p_gb = min(rate * p_bg / (1 - rate), 1.0)
        return cls(p_gb=p_gb, p_bg=p_bg)

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)  # the first variate draws the state, stationary
        self._variates.need(1)
        self._st[_kc.LS_UREAD] += 1
        self._st[_kc.LS_BAD] = self._ub[0, 0, 0] < self.pi_bad

    def __repr__(self) -> str:
        return (
            f"GilbertElliottLoss(p_gb={self.p_gb!r}, p_bg={self.p_bg!r}, "
            f"loss_good={self.loss_good!r}, loss_bad={self.loss_bad!r})"
        )


class PacketRate(_RowLoss):
    """A network slower than the tick: one packet in ``every`` is sent, the others never
    leave (they count as lost), so packets go out at ``1 / (every dt)`` Hz, 100 Hz for
    ``every=10`` at 1 kHz. Deterministic: the first packet after a reset goes, then every
    ``every``-th; the receiver holds the newest one in between (up to ``(every - 1) dt`` of
    extra delay, a zero-order hold at the packet rate)."""

    _KIND, _DRAWS = _kc.PACKET_RATE, 0

    def __init__(self, every: int) -> None:
        self.every = checks.count("packet period every", every)
        if self.every < 2:
            raise ValueError(
                f"packet period every must be >= 2 ticks (1 is every tick: no loss model), "
                f"actual value: {every!r}"
            )
        self.rate = 1.0 - 1.0 / self.every
        self._row(float(self.every))
        self._st[:] = 0

    def reset(self, rng: np.random.Generator) -> None:  # noqa: ARG002 - deterministic
        self._st[:] = 0  # no variates: the first packet after a reset goes

    def __repr__(self) -> str:
        return f"PacketRate(every={self.every!r})"


_LOSS_TYPES: dict[str, type[LossModel]] = {
    "bernoulli": BernoulliLoss,
    "gilbert_elliott": GilbertElliottLoss,
    "gilbert": GilbertElliottLoss,
    "packet_rate": PacketRate,
}


def make_loss(spec: Any) -> LossModel | None:
    """A loss model from a spec: ``None`` or ``0`` (no loss), a probability (Bernoulli), a dict
    ``{"type": "bernoulli", "p": ...}``, ``{"type": "gilbert_elliott", "p_gb": ..., "p_bg":
    ..., "loss_good": ..., "loss_bad": ...}``, ``{"type": "gilbert_elliott", "rate": ...,
    "burst": ...}`` or ``{"type": "packet_rate", "every": ...}`` (:class:`PacketRate`), or a
    :class:`LossModel` (returned as is)."""
    if spec is None or isinstance(spec, LossModel):
        return spec
    if isinstance(spec, (int, float, np.integer, np.floating)) and not isinstance(spec, bool):
        p = checks.probability("loss probability", spec)
        return None if p == 0 else BernoulliLoss(p)
    if isinstance(spec, Mapping):
        kind = spec.get("type")
        params = {k: v for k, v in spec.items() if k != "type"}
        if not isinstance(kind, str) or kind not in _LOSS_TYPES:
            raise ValueError(f"unknown loss type {kind!r}, expected one of {sorted(_LOSS_TYPES)}")
        if _LOSS_TYPES[kind] is GilbertElliottLoss and ("rate" in params or "burst" in params):
            return build(kind, GilbertElliottLoss.from_rate, params)
        return build(kind, _LOSS_TYPES[kind], params)
    raise ValueError(
        f"cannot build a loss model from {spec!r}: expected None, a probability in [0, 1), "
        f"a dict with 'type' among {sorted(_LOSS_TYPES)}, or a LossModel"
    )


# --- packets, links, channel -------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class Packet:
    """One packet as received: send tick ``stamp``, send ``time`` (s) and a read-only payload."""

    stamp: int  # send tick index
    time: float  # send time in s (= stamp * dt)
    payload: np.ndarray  # read-only copy


class Link:
    """One direction of the channel: delay ``profile``, optional ``loss`` and ``jitter``.

    ``jitter`` (s) is the bound of an extra delay drawn uniformly in ``[0, jitter]`` per packet.
    ``t_max`` is the bound on the delay including jitter. Pending packets are kept in a ring
    ordered by stamp with strictly increasing arrival keys (a packet overtaken by a newer
    one can never be the newest arrived, so it is dropped at once): at most
    ``max_buffer = ceil(t_max / dt) + 2`` packets, O(1) amortised work per tick. The link's
    per-tick math is :mod:`teleop_gym.kernels.channel`'s, run on the link's own row (the
    batched engine runs the same on its env rows).
    ``n_sent`` and ``n_lost`` count packets since the last reset.

    :attr:`arrivals` is the list of every packet that arrived at the tick of the latest
    :meth:`receive` (stamp order, the last one is the held packet; empty when none arrived).
    The list object is reused from tick to tick: read it before the next ``receive``, copy it
    to keep it. Call ``receive`` every tick to see every arrival.
    """

    def __init__(self, profile: Any, dt: float = DT, loss: Any = None, jitter: float = 0.0) -> None:
        self.profile = make_profile(profile)
        self.dt = checks.positive("dt", dt, "s")
        self.profile.check_dt(self.dt)
        self.loss = make_loss(loss)
        self.jitter = checks.nonnegative("jitter", jitter, "s")
        self.t_max = self.profile.t_max + self.jitter
        if not math.isfinite(self.t_max / self.dt):
            raise ValueError(
                f"the delay bound t_max = {self.t_max!r} s (profile {self.profile.t_max!r} s + "
                f"jitter {self.jitter!r} s) is too large to count in ticks of dt = {self.dt!r} s"
            )
        self.max_buffer = math.ceil(self.t_max / self.dt - _TOL) + 2
        # the link's kernel row (kernels.channel): parameters, state, the packets' keys and
        # stamps in a ring (their payloads in _payloads, by slot), the jitter's variates
        self._pf = np.zeros(_kc.PL_W)
        self._pf[_kc.PL_BOUND] = self.profile.t_max + _TOL
        self._pf[_kc.PL_JITTER] = self.jitter
        self._f = np.zeros(_kc.LF_W + 1)
        self._st = np.zeros(_kc.LS_W + 1, dtype=np.int64)
        self._own, self._bound = (self._f, self._st), None
        self._buf = _EMPTY  # grown as packets are in flight (to max_buffer, which may be huge)
        self._ub = np.zeros((1, 2, _RING))
        self._payloads: list[np.ndarray | None] = []
        # Usable before the first reset, with independent loss and jitter streams.
        self.reset(np.random.default_rng(0), reset_profile=False)

    def _clear(self) -> None:
        self._f[:] = 0.0
        self._f[_kc.LF_HORIZON] = -math.inf
        self._f[_kc.LF_DELAY] = math.nan
        self._st[: _kc.LS_UREAD] = 0
        self._st[_kc.LS_HELD_STAMP] = -1
        self._held: Packet | None = None
        self.arrivals: list[Packet] = []
        self._last_sent = -math.inf
        self._last_tick = -math.inf

    def reset(self, rng: np.random.Generator, reset_profile: bool = True) -> None:
        """Empty the link and reseed the profile, loss and jitter from children of ``rng``.

        ``reset_profile=False`` keeps the profile's current draw (a profile shared with the
        other direction is reset once, by the channel).
        """
        profile_rng, loss_rng, jitter_rng = _spawn(rng, 3)
        (self._f, self._st), self._bound = self._own, None  # its own rows again (_bind)
        if reset_profile:
            self.profile.reset(profile_rng)
        if self.loss is not None:
            self.loss.reset(loss_rng)
        self._jitter = _Variates(jitter_rng, self._st, self._ub, 1)
        self._clear()

    @property
    def n_sent(self) -> int:
        """Packets sent since the last reset."""
        return int(self._st[_kc.LS_N_SENT])

    @property
    def n_lost(self) -> int:
        """Packets lost since the last reset."""
        return int(self._st[_kc.LS_N_LOST])

    def write_row(self, f: np.ndarray, st: np.ndarray, pf: np.ndarray) -> None:
        """Copy the link's row into an engine's link blocks: float state, int state (all but
        the variate rings' counts, which are the engine's), float parameters (the profile's
        and the loss model's are theirs to write)."""
        f[: _kc.LF_W] = self._f[: _kc.LF_W]
        st[: _kc.LS_UREAD] = self._st[: _kc.LS_UREAD]
        pf[_kc.PL_BOUND] = self._pf[_kc.PL_BOUND]
        pf[_kc.PL_JITTER] = self._pf[_kc.PL_JITTER]

    def _bind(self, F: np.ndarray, I: np.ndarray, fb: int, ib: int) -> None:  # noqa: E741
        """Read the state (counts, packets in flight, the held packet's stamp and payload)
        from the link blocks at ``fb``, ``ib`` of row 0 of a compiled tick's arrays ``F``,
        ``I`` (just packed from this link's rows), which step it from now on; the next reset
        takes the link's own rows back. :meth:`send` and :meth:`receive` refuse a bound link
        (the compiled tick runs them: its ticks bound the calls' ticks from below)."""
        self._f, self._st = F[0, fb : fb + _kc.LF_W], I[0, ib : ib + _kc.LS_W]
        self._bound = (F, I, fb, ib)
        self._last_sent = self._last_tick = math.inf

    def _refuse_bound(self) -> None:
        if self._bound is not None:
            raise RuntimeError("this link runs on a compiled tick's row until its next reset: "
                               "send() and receive() are the compiled tick's")  # fmt: skip

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        if self._bound is not None:  # views of a compiled tick's rows: made again
            del state["_f"], state["_st"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self._bound is not None:  # (a copy's: of the copied tick's arrays)
            self._bind(*self._bound)

    def send(self, tick: int, payload: Any) -> None:
        """Send a copy of ``payload`` (a float vector) stamped with ``tick``."""
        if tick <= self._last_sent:
            self._refuse_bound()
            raise ValueError(
                f"send tick must increase, actual value: {tick!r} after {self._last_sent!r}"
            )
        self._last_sent = tick
        dropped = self.loss is not None and bool(self.loss.lost())
        if not dropped:
            if self.jitter:
                self._jitter.need(1)
            cap = len(self._payloads)
            if self._st[_kc.LS_LEN] >= cap:
                if cap < self.max_buffer:  # the ring grows as packets are in flight
                    self._grow(min(max(2 * cap, 16), self.max_buffer))
                else:  # only when receive() is not called every tick: memory stays bounded
                    self.receive(tick)
        slot = _k().link_send(self._st, self._pf, self._buf, self._ub, tick, self.dt, dropped)
        if slot >= 0:
            data = np.array(payload, dtype=np.float64)
            data.setflags(write=False)
            self._payloads[slot] = data

    def _grow(self, cap: int) -> None:
        """The packet ring (keys and stamps, payloads) at ``cap`` slots, its head at 0."""
        n, head = int(self._st[_kc.LS_LEN]), int(self._st[_kc.LS_HEAD])
        order = (head + np.arange(n)) % max(len(self._payloads), 1)
        buf = np.zeros((1, cap, 2))
        buf[0, :n] = self._buf[0, order]
        self._payloads = [self._payloads[i] for i in order] + [None] * (cap - n)
        self._buf = buf
        self._st[_kc.LS_HEAD] = 0

    def receive(self, tick: int) -> Packet | None:
        """The newest packet arrived by ``tick`` (held until a newer one arrives), or None.

        Every packet that arrived at ``tick`` is in :attr:`arrivals`, in stamp order.
        """
        if tick < self._last_tick:
            self._refuse_bound()
            raise ValueError(
                f"receive tick must not decrease, actual value: {tick!r} after {self._last_tick!r}"
            )
        profile, f, st = self.profile, self._f, self._st
        if tick == self._last_tick:  # the delay of this tick again
            row, given = _GIVEN, f[_kc.LF_DELAY]
        elif type(profile).__call__ is _RowProfile.__call__:
            row, given = (profile._pf, profile._pi, profile._table), 0.0
        else:  # a profile the kernel cannot run: called here
            row, given = _GIVEN, float(profile(tick * self.dt))
        n = _k().link_receive(f, st, self._pf, *row, self._buf, tick, self.dt, given)
        if st[_kc.LS_STATUS]:
            self._raise(tick)
        if tick != self._last_tick:
            self._last_tick = tick
            self.arrivals.clear()
        if n:
            cap, head, dt = len(self._payloads), int(st[_kc.LS_HEAD]), self.dt
            for j in range(head - n, head):
                stamp = int(self._buf[0, j % cap, _kc.B_STAMP])
                self._held = Packet(stamp, stamp * dt, self._payloads[j % cap])
                self.arrivals.append(self._held)
        return self._held

    def _raise(self, tick: int) -> None:
        """The error of the status the kernel set (eq (3) broken at ``tick``)."""
        status = int(self._st[_kc.LS_STATUS])
        self._st[_kc.LS_STATUS] = 0
        t = tick * self.dt
        if status == _kc.DELAY_RANGE:
            raise ValueError(
                f"delay at t={t!r} s must be in [0, t_max={self.profile.t_max!r}] s, "
                f"actual value: {float(self._f[_kc.LF_DELAY])!r}"
            )
        if status == _kc.DELAY_RATE:
            raise ValueError(
                f"delay profile violates Assumption 1 (|dT/dt| < 1) at t={t!r} s: t - T(t) "
                f"went back from {float(self._f[_kc.LF_HORIZON]) - _TOL!r} to "
                f"{float(self._f[_kc.LF_STATUS_V])!r} s"
            )
        raise RuntimeError(f"link status {status} at tick {tick} (a bug: the ring's bound)")

    def delay(self, tick: int) -> float:
        """The nominal profile delay (s) at tick ``tick`` (without jitter)."""
        return self.profile(tick * self.dt)

    @property
    def buffer_len(self) -> int:
        """Packets in flight (sent, not lost, not yet arrived nor overtaken)."""
        return int(self._st[_kc.LS_LEN])

    @property
    def max_age_ticks(self) -> int:
        """Bound on ``tick - stamp`` of the held packet once one has arrived, without loss."""
        return math.ceil(self.t_max / self.dt - _TOL)

    def __repr__(self) -> str:
        return f"Link({self.profile!r}, dt={self.dt!r}, loss={self.loss!r}, jitter={self.jitter!r})"


class Channel:
    """Two links: ``forward`` (master -> slave) and ``backward`` (slave -> master)."""

    def __init__(self, forward: Link, backward: Link) -> None:
        if not (isinstance(forward, Link) and isinstance(backward, Link)):
            raise ValueError(
                f"Channel needs two Link objects, actual values: {forward!r}, {backward!r}"
            )
        if forward.dt != backward.dt:
            raise ValueError(
                f"both links need the same dt, actual: {forward.dt!r}, {backward.dt!r}"
            )
        if forward is backward:
            raise ValueError("forward and backward must be distinct Link objects")
        self.forward = forward
        self.backward = backward
        self.dt = forward.dt
        self.t_max = max(forward.t_max, backward.t_max)

    @property
    def symmetric(self) -> bool:
        """Both directions share the same delay ``T(t)``, with no jitter and no loss.

        The one bit about the channel that a predictive PD built with ``compensation="auto"``
        gets (:func:`teleop_gym.control.resolve_compensation`): ``"measured"`` if True.
        """
        f, b = self.forward, self.backward
        same = f.profile is b.profile or (
            f.profile._identity() is not None and f.profile._identity() == b.profile._identity()
        )
        clean = f.loss is None and b.loss is None and f.jitter == 0 and b.jitter == 0
        return same and clean

    def reset(self, rng: np.random.Generator) -> None:
        """Reset both links from independent child generators of ``rng``."""
        forward_rng, backward_rng = _spawn(rng, 2)
        self.forward.reset(forward_rng)
        self.backward.reset(
            backward_rng, reset_profile=self.backward.profile is not self.forward.profile
        )

    def __repr__(self) -> str:
        return f"Channel(forward={self.forward!r}, backward={self.backward!r})"


_CHANNEL_KEYS = ("forward", "backward", "delay", "loss", "jitter")
_LINK_KEYS = ("delay", "loss", "jitter")


def _link_parts(spec: Any) -> tuple[Any, Any, Any]:
    """(delay, loss, jitter) of a direction spec: a profile spec or a dict of _LINK_KEYS."""
    if isinstance(spec, Mapping) and "type" not in spec:
        unknown = sorted(set(spec) - set(_LINK_KEYS))
        if unknown or "delay" not in spec:
            raise ValueError(
                f"a direction spec is a delay spec or a dict with 'delay' and optional 'loss',"
                f" 'jitter'; actual keys: {sorted(spec)}"
            )
        return spec["delay"], spec.get("loss", _UNSET), spec.get("jitter", _UNSET)
    return spec, _UNSET, _UNSET


_UNSET = object()


def make_channel(spec: Any, dt: float = DT) -> Channel:
    """A :class:`Channel` from a spec.

    - anything :func:`make_profile` takes: the same delay both ways (one shared profile);
    - a dict with keys among ``forward``, ``backward`` (each a delay spec or a dict with
      ``delay``, ``loss``, ``jitter``), ``delay`` (both ways, default of the two), ``loss``
      and ``jitter`` (defaults for both directions; loss as :func:`make_loss`, jitter bound
      in s). Each direction gets its own profile, loss and jitter, drawn independently;
    - a :class:`Channel` (its ``dt`` must equal ``dt``), returned as is.
    """
    dt = checks.positive("dt", dt, "s")
    if isinstance(spec, Channel):
        if spec.dt != dt:
            raise ValueError(f"channel dt={spec.dt!r} s differs from the requested dt={dt!r} s")
        return spec
    is_channel_dict = isinstance(spec, Mapping) and "type" not in spec
    if not is_channel_dict:
        profile = make_profile(spec)
        return Channel(Link(profile, dt), Link(profile, dt))
    unknown = sorted(set(spec) - set(_CHANNEL_KEYS))
    if unknown:
        raise ValueError(
            f"unknown channel key(s) {unknown}, expected some of {list(_CHANNEL_KEYS)}"
        )
    if "forward" not in spec and "backward" not in spec:
        if "delay" not in spec:
            raise ValueError(
                "channel spec needs 'delay', or 'forward' and 'backward', "
                f"actual keys: {sorted(spec)}"
            )
        shared = make_profile(spec["delay"])
        directions = [(shared, _UNSET, _UNSET)] * 2
    else:
        directions = []
        for direction in ("forward", "backward"):
            if direction not in spec and "delay" not in spec:
                raise ValueError(
                    f"channel spec needs '{direction}' or 'delay', actual keys: {sorted(spec)}"
                )
            delay, loss, jitter = _link_parts(spec.get(direction, spec.get("delay")))
            directions.append((make_profile(delay), loss, jitter))
    links: list[Link] = []
    for profile, loss, jitter in directions:
        loss_model = make_loss(spec.get("loss") if loss is _UNSET else loss)
        if loss_model is not None and any(loss_model is link.loss for link in links):
            loss_model = copy.deepcopy(loss_model)
        jitter = spec.get("jitter", 0.0) if jitter is _UNSET else jitter
        links.append(Link(profile, dt, loss=loss_model, jitter=jitter))
    return Channel(*links)
