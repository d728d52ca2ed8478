# Scripted human operators: reference trajectories and an impedance model of the human arm.
"""Scripted operators that produce ``tau_op`` on the master (pure numpy).

A *reference* is a callable ``ref(t) -> (value, rate)`` of the time ``t`` in s, returning two
arrays of the same shape: joint angles (rad) and rates (rad/s), or tip positions in the master
base frame (m) and velocities (m/s). The space is chosen by the operator that uses it.
References with random content have ``reset(rng)``; the others ignore it.

The operator, :class:`ImpedanceOperator`, is the human arm as a spring-damper pulling the
master towards the reference. It sees only master-local signals (``t``, ``q_m``, ``dq_m``):
the information-structure rule of docs/design.md section 1. A list of :class:`Phase` tags the run;
in a ``"release"`` phase the operator lets go and ``tau_op`` is exactly zero.

The per-tick arithmetic is the compiled kernel :mod:`teleop_gym.kernels.operator`, once: each
object here checks its inputs and writes its parameters into a row of that module's layout
(a reference's parameters; the operator's gains, reference, phases, noise and counters), and
the batched engine copies the operator's row into its env's (:meth:`ImpedanceOperator.write_row`).
A reference the kernel cannot run (:class:`SmoothRandom`, a user's callable) is called in
Python and its value handed to the kernel.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple, Protocol, runtime_checkable

import numpy as np

from teleop_gym import checks
from teleop_gym.arm import ArmParams, forward_kinematics, jacobian

__all__ = [
    "DEFAULT_JOINT_DAMPING",
    "DEFAULT_JOINT_STIFFNESS",
    "DEFAULT_TASK_DAMPING",
    "DEFAULT_TASK_STIFFNESS",
    "DEFAULT_TAU_MAX",
    "PHASE_KINDS",
    "Hold",
    "ImpedanceOperator",
    "MinJerk",
    "Phase",
    "Piecewise",
    "Reference",
    "ReferencePoint",
    "Sinusoid",
    "SmoothRandom",
    "inverse_kinematics",
    "phase_at",
]

# Human arm holding the master handle (joint space). It drags the master impedance
# (Mbar = Bbar = diag(1.5, 0.5)) and, through Kp = Kd = diag(6, 2), the slave impedance, so it
# moves twice Mbar: with diag(8, 3) the pair resonates near 1.7 rad/s and a 6 s sinusoid is
# tracked with ~0.6 relative error; diag(15, 6) halves that (delay-free master error 0.07 rad
# RMS on a 0.4 rad joint-2 sinusoid of 6 s period) and stays a moderate human joint stiffness.
DEFAULT_JOINT_STIFFNESS = (15.0, 6.0)  # K_h, N m/rad
DEFAULT_JOINT_DAMPING = (3.0, 1.2)  # B_h, N m s/rad
DEFAULT_TASK_STIFFNESS = (150.0, 150.0)  # K_x, N/m (isotropic hand stiffness)
DEFAULT_TASK_DAMPING = (20.0, 20.0)  # B_x, N s/m
# A human's force is bounded: about 30 N at the hand on a 0.3-0.5 m arm. Saturation is a
# model of that, not a controller nonlinearity; the operator counts how often it happens.
DEFAULT_TAU_MAX = (10.0, 5.0)  # N m per joint

PHASE_KINDS = ("free", "approach", "push", "hold", "retract", "release")

FloatArray = np.ndarray


@runtime_checkable
class Reference(Protocol):
    """``ref(t) -> (value, rate)``; both arrays have the same shape."""

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray]: ...


class ReferencePoint(NamedTuple):
    """The operator's reference at one instant, in both spaces (master base frame).

    ``q`` (rad), ``dq`` (rad/s), ``x`` (m), ``dx`` (m/s). Values that cannot be computed (a
    task-space reference outside the workspace or at a singularity) are NaN.
    """

    q: FloatArray
    dq: FloatArray
    x: FloatArray
    dx: FloatArray


_K = None  # the kernels.operator module, loaded when the first reference or operator is built


def _kernels():
    global _K
    if _K is None:  # (numba loads here, not when the package is imported)
        from .kernels import operator

        _K = operator
    return _K


class _Row:
    """A reference of the kernel's kinds: its parameters as one row (the layout of
    :func:`teleop_gym.kernels.operator.component`) and the shape of its value."""

    def _set_row(self, kind: int, shape: tuple[int, ...], *parts) -> None:
        self._kind, self._shape = kind, shape
        self._n = math.prod(shape)
        self._p = np.concatenate([np.broadcast_to(np.asarray(x, dtype=float), shape).ravel()
                                  for x in parts])  # fmt: skip

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray]:
        value, rate = np.empty(self._shape), np.empty(self._shape)
        _kernels().evaluate(self._kind, self._p, self._n, float(t), value.reshape(-1),
                            rate.reshape(-1))  # fmt: skip
        return value, rate


def _reset_child(reference: object, rng: np.random.Generator) -> None:
    reset = getattr(reference, "reset", None)
    if callable(reset):
        reset(rng)


class Hold(_Row):
    """A constant reference ``value`` with zero rate."""

    def __init__(self, value) -> None:
        self.value = checks.finite_array("value", value)
        self._set_row(_kernels().HOLD, self.value.shape, self.value)

    def __repr__(self) -> str:
        return f"Hold({self.value.tolist()})"


class Sinusoid(_Row):
    """``center + amplitude * sin(2 pi t / period + phase)``, per component.

    ``period`` in s (> 0), ``phase`` in rad; all four broadcast against each other, so one
    period may serve both joints or each joint may have its own. They are fixed at
    construction (the kernel's row is written from them): build a new one to change.
    """

    def __init__(self, center, amplitude, period, phase=0.0) -> None:
        self.center = checks.finite_array("center", center)
        self.amplitude = checks.finite_array("amplitude", amplitude)
        self.period = checks.finite_array("period", period)
        self.phase = checks.finite_array("phase", phase)
        if not np.all(self.period > 0):
            raise ValueError(f"period must be > 0 s, actual value: {period!r}")
        omega = 2.0 * math.pi / self.period
        shape = np.broadcast_shapes(
            self.center.shape, self.amplitude.shape, omega.shape, self.phase.shape
        )
        self._set_row(_kernels().SINE_REF, shape, self.center, self.amplitude, omega, self.phase)


class MinJerk(_Row):
    """Minimum-jerk move from ``start`` (at ``t0``) to ``goal`` (at ``t0 + duration``).

    ``s = (t - t0) / duration`` clipped to [0, 1]; ``value = start + (goal - start) p(s)`` with
    ``p = 10 s^3 - 15 s^4 + 6 s^5``: zero rate and acceleration at both ends, constant outside.
    Fixed at construction, as :class:`Sinusoid`.
    """

    def __init__(self, start, goal, t0: float, duration: float) -> None:
        self.start = checks.finite_array("start", start)
        self.goal = checks.finite_array("goal", goal)
        if self.start.shape != self.goal.shape:
            raise ValueError(f"start {self.start.shape} and goal {self.goal.shape} shapes differ")
        self.t0 = checks.finite("t0", t0)
        self.duration = checks.positive("duration", duration, "s")
        self._set_row(_kernels().MINJERK, self.start.shape, self.start, self.goal)
        self._p = np.append(self._p, (self.t0, self.duration))


class SmoothRandom:
    """A seeded smooth random signal: ``center`` plus a sum of random-phase sinusoids.

    Each component ``k`` of ``n_components`` has a frequency drawn uniformly in
    ``[bandwidth / 10, bandwidth]`` Hz, a uniform phase and a random positive weight; the
    weights sum to one per output, so ``|value - center| <= amplitude`` always (useful against
    joint limits). ``reset(rng)`` draws a new signal; the constructor draws one from ``seed``.
    """

    def __init__(
        self, center, amplitude, bandwidth: float, n_components: int = 6, seed: int = 0
    ) -> None:
        self.center = checks.finite_array("center", center)
        self.amplitude = checks.finite_array("amplitude", amplitude) * np.ones_like(self.center)
        self.bandwidth = checks.positive("bandwidth", bandwidth, "Hz")
        self.n_components = checks.count("n_components", n_components)
        self.reset(np.random.default_rng(seed))

    def reset(self, rng: np.random.Generator) -> None:
        shape = (self.n_components, *self.center.shape)
        self._omega = 2.0 * math.pi * rng.uniform(self.bandwidth / 10.0, self.bandwidth, shape)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, shape)
        weights = rng.uniform(0.5, 1.0, shape)
        self._gain = self.amplitude * weights / weights.sum(axis=0)

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray]:
        angle = self._omega * t + self._phase
        value = self.center + np.sum(self._gain * np.sin(angle), axis=0)
        rate = np.sum(self._gain * self._omega * np.cos(angle), axis=0)
        return value, rate


class Piecewise:
    """Switches between references by time: ``segments = [(t_start, ref), ...]``.

    At time ``t`` the segment with the latest ``t_start <= t`` is used (the first one before its
    start). Each reference receives the absolute time ``t``. Continuity at the switches is the
    caller's job (e.g. a :class:`MinJerk` that starts where the previous segment ends).
    """

    def __init__(self, segments: Sequence[tuple[float, Reference]]) -> None:
        if not segments:
            raise ValueError("Piecewise needs at least one (t_start, reference) segment")
        starts = [float(t) for t, _ in segments]
        if any(b <= a for a, b in zip(starts, starts[1:], strict=False)):
            raise ValueError(f"segment start times must increase strictly, actual: {starts}")
        self.starts = starts
        self.references = [ref for _, ref in segments]

    def reset(self, rng: np.random.Generator) -> None:
        for reference in self.references:
            _reset_child(reference, rng)

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray]:
        index = 0
        for i, start in enumerate(self.starts):
            if t >= start:
                index = i
        return self.references[index](t)


@dataclass(frozen=True)
class Phase:
    """A named time interval ``[t_start, t_end)`` s of a scenario, of a kind in PHASE_KINDS."""

    name: str
    t_start: float
    t_end: float
    kind: str

    def __post_init__(self) -> None:
        checks.choice("phase kind", self.kind, PHASE_KINDS)
        if not (math.isfinite(self.t_start) and self.t_start < self.t_end):
            raise ValueError(
                f"phase {self.name!r} needs finite t_start < t_end, actual: "
                f"[{self.t_start}, {self.t_end})"
            )


def phase_at(phases: Sequence[Phase], t: float) -> Phase:
    """The phase that holds at ``t``: the last with ``t_start <= t`` (the first before it).

    Phases are taken as ordered; the last one lasts beyond its ``t_end``.
    """
    current = phases[0]
    for phase in phases:
        if t >= phase.t_start:
            current = phase
    return current


def inverse_kinematics(params: ArmParams, x, elbow: float = 1.0) -> FloatArray:
    """Joint angles (rad) that put the tip at ``x`` (m); ``elbow`` picks the sign of ``q2``.

    ``q1`` is wrapped into [-pi, pi]; NaN where ``x`` is out of reach.
    """
    x = np.asarray(x, dtype=float)
    r2 = float(x @ x)
    c2 = (r2 - params.l1**2 - params.l2**2) / (2.0 * params.l1 * params.l2)
    if not -1.0 <= c2 <= 1.0:
        return np.full(2, np.nan)
    q2 = math.copysign(math.acos(c2), elbow)
    q1 = math.atan2(x[1], x[0]) - math.atan2(
        params.l2 * math.sin(q2), params.l1 + params.l2 * math.cos(q2)
    )
    return np.array([math.remainder(q1, 2.0 * math.pi), q2])


def _gain_matrix(value, name: str) -> FloatArray:
    """A 2x2 gain from a scalar, a diagonal (2,) or a full (2, 2) array; symmetric PSD."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a number, 2 numbers or a 2x2 matrix, actual value: {value!r}"
        ) from None
    matrix = array if array.shape == (2, 2) else np.diag(checks.broadcast_vector(name, value))
    if not np.all(np.isfinite(matrix)) or not np.allclose(matrix, matrix.T):
        raise ValueError(f"{name} must be a finite symmetric 2x2 gain, actual value: {value!r}")
    if np.min(np.linalg.eigvalsh(matrix)) < 0:
        raise ValueError(f"{name} must be positive semi-definite, actual value: {value!r}")
    return matrix


class ImpedanceOperator:
    """A human arm modelled as a spring-damper pulling the master along a reference.

    Joint space (``space="joint"``; the reference gives ``q_ref`` rad, ``dq_ref`` rad/s)::

        tau_op = K (q_ref - q_m) + B (dq_ref - dq_m) + noise

    Task space (``space="task"``; the reference gives the tip ``x_ref`` m, ``dx_ref`` m/s in the
    master base frame, ``x_m = FK(q_m)``)::

        tau_op = J_m(q_m)^T (K (x_ref - x_m) + B (dx_ref - dx_m)) + noise,   dx_m = J_m dq_m

    then each joint is clipped to ``[-tau_max, tau_max]``. In a ``"release"`` phase
    ``tau_op = 0`` exactly (no noise, no spring).

    | argument | default | meaning |
    |---|---|---|
    | `reference` | required | callable ``t -> (value, rate)`` in the chosen space |
    | `space` | `"joint"` | `"joint"` or `"task"` |
    | `stiffness` | joint `diag(15, 6)` N m/rad, task `150 I` N/m | ``K``: scalar, (2,) or (2, 2) |
    | `damping` | joint `diag(3, 1.2)` N m s/rad, task `20 I` N s/m | ``B``, same forms |
    | `phases` | one `"free"` phase from 0 s | the scenario's :class:`Phase` list |
    | `tau_max` | `(10, 5)` N m | human torque bound per joint; `inf` disables it |
    | `noise_std` | `0` N m | std of the operator's torque noise per joint (scalar or (2,)) |
    | `noise_bandwidth` | `2` Hz | noise frequencies lie in ``(0, bandwidth]`` |
    | `params` | `ArmParams()` | master kinematics (FK, Jacobian) |
    | `elbow` | `+1` | elbow sign for the joint-space view of a task-space reference |

    The noise is band-limited and a function of ``t`` (not of how often ``torque`` is called):
    ``n_noise`` sinusoids per joint with equal amplitudes, uniform random phases and
    frequencies, scaled so that the std over time is ``noise_std``. ``reset(rng)`` draws it
    (and resets random references); the same generator state gives bit-identical torques.
    """

    def __init__(
        self,
        reference: Reference,
        space: Literal["joint", "task"] = "joint",
        stiffness=None,
        damping=None,
        phases: Sequence[Phase] | None = None,
        tau_max=DEFAULT_TAU_MAX,
        noise_std=0.0,
        noise_bandwidth: float = 2.0,
        params: ArmParams | None = None,
        elbow: float = 1.0,
        n_noise: int = 16,
    ) -> None:
        checks.choice("space", space, ("joint", "task"))
        if not callable(reference):
            raise ValueError(
                f"reference must be callable t -> (value, rate), actual value: {reference!r}"
            )
        self.space = space
        joint = space == "joint"
        default_k = DEFAULT_JOINT_STIFFNESS if joint else DEFAULT_TASK_STIFFNESS
        default_b = DEFAULT_JOINT_DAMPING if joint else DEFAULT_TASK_DAMPING
        self.K = _gain_matrix(default_k if stiffness is None else stiffness, "stiffness")
        self.B = _gain_matrix(default_b if damping is None else damping, "damping")
        tau_max = np.array(tau_max, dtype=float) * np.ones(2)
        if tau_max.shape != (2,) or not np.all(tau_max > 0):
            raise ValueError(f"tau_max must be > 0 N m per joint, actual value: {tau_max}")
        self.tau_max = tau_max
        self.noise_std = checks.nonnegative_vector("noise_std", noise_std, 2, "N m", broadcast=True)
        self.noise_bandwidth = checks.positive("noise_bandwidth", noise_bandwidth, "Hz")
        self.n_noise = checks.count("n_noise", n_noise)
        self.params = ArmParams() if params is None else params
        self.elbow = float(elbow)
        self._noise_on = bool(np.any(self.noise_std > 0))
        self._drawn = False  # the noise's sinusoids drawn (reset)
        # the kernel's rows (kernels.operator's layout): the state (the counters, the noise's
        # tick) and the noise table here; the parameters, which follow the reference and the
        # phases, in _write
        k = _kernels()
        self._st = np.zeros(k.OST_W, dtype=np.int64)
        self._st[k.OST_NOISE_K] = -1
        self._own_st, self._bound = self._st, None
        self._noise = np.zeros((self.n_noise, k.NOISE_W))
        self._reference_fn = reference
        self.phases = (Phase("free", 0.0, math.inf, "free"),) if not phases else tuple(phases)

    def _write(self) -> None:
        """The parameter rows (kernels.operator's OPF_* and OPI_* blocks) from the gains, the
        reference and the phases."""
        k = _kernels()
        phases = self._phases
        pf = np.zeros(k.OPF_PH_START + len(phases))
        pi = np.zeros(k.OPI_PH_RELEASE + len(phases), dtype=np.int64)
        pf[k.OPF_K : k.OPF_K + 4] = self.K.ravel()
        pf[k.OPF_B : k.OPF_B + 4] = self.B.ravel()
        pf[k.OPF_TMAX : k.OPF_TMAX + 2] = self.tau_max
        pf[k.OPF_NGAIN : k.OPF_NGAIN + 2] = self.noise_std * math.sqrt(2.0 / self.n_noise)
        pf[k.OPF_L : k.OPF_L + 2] = (self.params.l1, self.params.l2)
        pi[k.OPI_ON] = 1
        pi[k.OPI_SPACE] = self.space == "task"
        pi[k.OPI_NOISE_ON] = self._noise_on
        pi[k.OPI_NOISE_N] = self.n_noise
        ref = self._reference_fn
        segments = [(0.0, ref)]
        if type(ref) is Piecewise:
            segments = list(zip(ref.starts, ref.references, strict=True))
        # a reference the kernel cannot run is called in Python (torque), and _refused says
        # why the batched engine takes no such operator
        self._refused = None
        if len(segments) > k.SEGMENTS:
            self._refused = (f"{len(segments)} reference segments: the batched engine holds "
                             f"<= {k.SEGMENTS}")  # fmt: skip
        for i, (start, seg) in enumerate(segments):
            if self._refused is None and (
                type(seg) not in (Hold, Sinusoid, MinJerk) or seg._shape != (2,)
            ):
                self._refused = f"an operator reference {type(seg).__name__}"
            if self._refused is not None:
                break
            pf[k.OPF_SEG_START + i] = start
            pi[k.OPI_SEG_KIND + i] = seg._kind
            o = k.OPF_SEG + k.SEG_W * i
            pf[o : o + seg._p.size] = seg._p
        pi[k.OPI_N_SEG] = len(segments) if self._refused is None else 0
        pi[k.OPI_N_PH] = len(phases)
        for i, phase in enumerate(phases):
            pf[k.OPF_PH_START + i] = phase.t_start
            pi[k.OPI_PH_RELEASE + i] = phase.kind == "release"
        self._pf, self._pi = pf, pi

    def write_row(self, pf, pi, st, noise, dt: float) -> None:
        """Copy this operator's rows into another store's: the batched engine's env rows
        (``pf``, ``pi``, ``st``: its blocks; ``noise``: its table), with the noise's rotation
        of one tick of ``dt`` s (:func:`teleop_gym.kernels.operator.noise_tick`)."""
        k = _kernels()
        pf[: self._pf.size] = self._pf
        pi[: self._pi.size] = self._pi
        st[: k.OST_W] = self._st
        if self._noise_on:
            n = self.n_noise
            noise[:n, : k.N_ROT] = self._noise[:, : k.N_ROT]
            step = self._noise[:, k.N_OMEGA : k.N_OMEGA + 2] * dt  # one tick's rotation
            noise[:n, k.N_ROT : k.N_ROT + 4 : 2] = np.cos(step)
            noise[:n, k.N_ROT + 1 : k.N_ROT + 4 : 2] = np.sin(step)

    def _bind(self, I: np.ndarray, at: int) -> None:  # noqa: E741 (the engine's name)
        """Read the state (the saturation counters) from the block at ``at`` of row 0 of a
        compiled tick's int state ``I`` (just packed from this operator's rows), which steps
        it from now on (:meth:`torque` refuses it); the next reset takes the operator's own row
        back."""
        self._st = I[0, at : at + _kernels().OST_W]
        self._bound = (I, at)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        if self._bound is not None:  # a view of a compiled tick's row: made again
            del state["_st"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self._bound is not None:  # (a copy's: of the copied tick's arrays)
            self._bind(*self._bound)

    @property
    def reference_fn(self) -> Callable[[float], tuple[FloatArray, FloatArray]]:
        """The reference ``t -> (value, rate)`` (assigning one rewrites the kernel's row)."""
        return self._reference_fn

    @reference_fn.setter
    def reference_fn(self, reference) -> None:
        if not callable(reference):
            raise ValueError(
                f"reference must be callable t -> (value, rate), actual value: {reference!r}"
            )
        self._reference_fn = reference
        self._write()

    @property
    def n_active(self) -> int:
        """Calls of :meth:`torque` outside a release phase since the reset."""
        return int(self._st[_kernels().OST_ACTIVE])

    @property
    def n_saturated(self) -> int:
        """Of those, the calls whose torque was clipped to ``tau_max``."""
        return int(self._st[_kernels().OST_SATURATED])

    @property
    def last_saturated(self) -> bool:
        """Whether the last call was clipped (False after a call in a release phase)."""
        return bool(self._st[_kernels().OST_LAST])

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the noise and any random reference from ``rng``; zero the saturation counters."""
        k = _kernels()
        shape = (self.n_noise, 2)
        omega = 2.0 * math.pi * rng.uniform(0.0, self.noise_bandwidth, shape)
        self._noise[:, k.N_OMEGA : k.N_OMEGA + 2] = omega
        self._noise[:, k.N_PHASE : k.N_PHASE + 2] = rng.uniform(0.0, 2.0 * math.pi, shape)
        self._drawn = True
        _reset_child(self._reference_fn, rng)
        self._st, self._bound = self._own_st, None  # its own row again (_bind)
        self._st[:] = 0
        self._st[k.OST_NOISE_K] = -1

    @property
    def phases(self) -> tuple[Phase, ...]:
        """The scenario's phases (assigning new ones rewrites the kernel's row)."""
        return self._phases

    @phases.setter
    def phases(self, phases: Sequence[Phase]) -> None:
        phases = tuple(phases)
        if not phases:
            raise ValueError("phases must hold at least one Phase")
        self._phases = phases
        self._phase_window = (math.inf, -math.inf, phases[0])  # (start, end, phase): empty
        self._write()

    def phase_at(self, t: float) -> Phase:
        """The :class:`Phase` that holds at ``t`` s."""
        start, end, phase = self._phase_window
        if start <= t < end:  # called every tick: keep the interval where the answer holds
            return phase
        phases = self.phases
        i = max((j for j, p in enumerate(phases) if t >= p.t_start), default=None)
        start = -math.inf if i is None else phases[i].t_start  # None: before every start
        i = 0 if i is None else i
        end = min((p.t_start for p in phases[i + 1 :]), default=math.inf)
        self._phase_window = (start, end, phases[i])  # phase_at(phases, t) on [start, end)
        return phases[i]

    def phase(self, t: float) -> str:
        """The kind of the phase at ``t`` s (one of PHASE_KINDS)."""
        return self.phase_at(t).kind

    def _check_drawn(self) -> None:
        if not self._drawn:
            raise RuntimeError("operator noise is on: call reset(rng) before torque()")

    def noise(self, t: float) -> FloatArray:
        """The operator's torque noise at ``t`` (N m); zeros when ``noise_std`` is 0."""
        if not self._noise_on:
            return np.zeros(2)
        self._check_drawn()
        return np.array(_kernels().operator_noise(self._pf, self._pi, self._noise, float(t)))

    def torque(self, t: float, q_m, dq_m) -> FloatArray:
        """``tau_op`` (N m, shape (2,)) from the master's own joint angles and rates only (the
        kernel :func:`teleop_gym.kernels.operator.torque`, its noise exact at ``t``)."""
        if self._bound is not None:
            raise RuntimeError("this operator runs on a compiled tick's row until its next "
                               "reset: its torque is the compiled tick's")  # fmt: skip
        q_m = np.asarray(q_m, dtype=float)
        dq_m = np.asarray(dq_m, dtype=float)
        if q_m.shape != (2,) or dq_m.shape != (2,):
            q_m, dq_m = np.broadcast_to(q_m, (2,)), np.broadcast_to(dq_m, (2,))
        q1, q2 = q_m.tolist()
        w1, w2 = dq_m.tolist()
        t = float(t)
        r0 = r1 = r2 = r3 = 0.0
        if self._refused is not None or self._noise_on:
            released = self.phase(t) == "release"
            if self._noise_on and not released:
                self._check_drawn()
            if self._refused is not None and not released:  # the reference runs in Python
                value, rate = self._reference_fn(t)
                r0, r1 = np.broadcast_to(np.asarray(value, dtype=float), (2,)).tolist()
                r2, r3 = np.broadcast_to(np.asarray(rate, dtype=float), (2,)).tolist()
        c1, c2 = _kernels().operator_torque(self._st, self._pf, self._pi, self._noise, t, q1, q2,
                                            w1, w2, r0, r1, r2, r3)  # fmt: skip
        return np.array((c1, c2))

    def info(self) -> dict[str, float | int | bool]:
        """Saturation report: last call, counts and fraction of the non-released calls."""
        n_active, n_saturated = self.n_active, self.n_saturated
        return {
            "tau_op_saturated": self.last_saturated,
            "tau_op_saturation_count": n_saturated,
            "tau_op_active_count": n_active,
            "tau_op_saturation_fraction": n_saturated / n_active if n_active else 0.0,
        }

    def reference(self, t: float) -> ReferencePoint:
        """The reference at ``t`` in joint and task space (for plots and targets)."""
        value, rate = self.reference_fn(t)
        value = np.asarray(value, dtype=float)
        rate = np.asarray(rate, dtype=float)
        if self.space == "joint":
            J = jacobian(self.params, value)
            x = forward_kinematics(self.params, value)
            return ReferencePoint(value.copy(), rate.copy(), x, J @ rate)
        q = inverse_kinematics(self.params, value, self.elbow)
        dq = np.full(2, np.nan)
        if np.all(np.isfinite(q)):
            J = jacobian(self.params, q)
            if abs(np.linalg.det(J)) > 1e-9:
                dq = np.linalg.solve(J, rate)
        return ReferencePoint(q, dq, value.copy(), rate.copy())
