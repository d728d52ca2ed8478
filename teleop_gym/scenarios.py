# Named scenarios: the paper's cases 1.1, 1.2, 2.1, 2.2 (section 5) and two tasks for RL operators.
"""Scenarios: timing, delay, wall, start state, phases, metric windows and the scripted operator.

| name | delay | duration | wall | operator reference | phases (s) |
|---|---|---|---|---|---|
| `case1.1` | `"case1"`: 0.25 + 0.1 sin t | 35 | off | joint sinusoids | free 0-25, release 25-35 |
| `case2.1` | `"case2"`: 0.5 + 0.3 sin t | 35 | off | joint sinusoids | free 0-25, release 25-35 |
| `case1.2` | `"case1"` | 42 | on | task min-jerk into the wall | see below |
| `case2.2` | `"case2"` | 42 | on | task min-jerk into the wall | see below |
| `reach` | `"case1"` | 10 | off | task min-jerk to `target` (slave tip, m) | free 0-10 |
| `press` | `"case1"` | 15 | on | task push for `target` (force, N) | approach 0-3, push 3-15 |

Cases x.2: approach 0-5 s, push 5-32 s, retract 32-34 s, release 34-42 s; static force reflection
is measured in ``contact_window = (8, 31)`` s.

The free-motion reference starts at ``q0`` with zero rate: ``q_ref = q0 + A (1 - cos(2 pi t / P))``
with ``A = (0.15, -0.4)`` rad and ``P = (9, 6)`` s: joint 2 opens the elbow from 1.6 to 0.8 rad,
away from its stop at 2.6 rad (the reference keeps 1 rad from every stop), so that the largest
excursion of the reference controllers (predictive PD under case 2: joint 2 between 0.39 and
1.76 rad) stays clear of every joint stop by more than 0.8 rad (``min_stop_margin`` in the
results). There is no wall in free motion (the extended arm would
reach past it). The contact reference is a task-space
minimum-jerk move of the hand towards the point that, in static equilibrium, makes the slave
press the wall with ``push_force`` N (:func:`push_reference`); the operator does not see the
wall, it pushes its hand forward and feels the reflected force.

Positions are in each arm's base frame (master and slave are identical arms); the wall fills
``x >= wall_distance`` in the slave base frame and the tip sphere (radius :data:`TIP_RADIUS`)
touches it when its centre reaches ``x = wall_distance - TIP_RADIUS``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from teleop_gym import arm, checks, defaults
from teleop_gym.arm import ArmParams, forward_kinematics, jacobian
from teleop_gym.channel import make_channel
from teleop_gym.operator import (
    Hold,
    ImpedanceOperator,
    MinJerk,
    Phase,
    Piecewise,
    Sinusoid,
    inverse_kinematics,
)

__all__ = [
    "DELAY_CASES",
    "JOINT_LIMITS",
    "Q0",
    "SCENARIOS",
    "TIP_RADIUS",
    "Scenario",
    "get_scenario",
    "push_reference",
]

Q0 = (-0.4, 1.6)  # rad, default start of both arms (tip at (0.367, 0.116) m)
JOINT_LIMITS = tuple(hi for _, hi in arm.JOINT_LIMITS)  # rad, |q_i| < limit (symmetric stops)
TIP_RADIUS = defaults.TIP_RADIUS  # m, the tip sphere of planar_2link.urdf
WALL_STIFFNESS = defaults.WALL_STIFFNESS  # N/m, the plants' default (penetration = F / k)
COUPLING_KP = (6.0, 2.0)  # N m/rad, Kp of eq (40): sets how far the master must pass the wall
DELAY_CASES = {"case1": "0.25 + 0.1 sin t", "case2": "0.5 + 0.3 sin t"}  # s

FREE_AMPLITUDE = (0.15, -0.4)  # rad: joint 2 opens the elbow, away from its stop at 2.6
FREE_PERIOD = (9.0, 6.0)  # s
PUSH_FORCE = 2.0  # N, normal force of cases x.2 (the hand force is about 2.3 N)
APPROACH_STANDOFF = 0.03  # m, the hand's last approach starts this far from the contact point

OperatorFactory = Callable[..., ImpedanceOperator]


@dataclass(frozen=True)
class Scenario:
    """One experiment: everything but the controller.

    | field | unit | meaning |
    |---|---|---|
    | `name` | | key in :data:`SCENARIOS` |
    | `delay` | s | any spec :func:`~teleop_gym.channel.make_channel` takes (`"case1"`, `0.3`) |
    | `duration` | s | episode length |
    | `operator_factory` | | ``f(scenario, params, target, **kw) -> ImpedanceOperator`` |
    | `contact` | | whether the wall exists |
    | `wall_distance` | m | wall face in the slave base frame |
    | `q0_master`, `q0_slave` | rad | start configurations (zero velocity) |
    | `phases` | s | ordered, contiguous :class:`Phase` list from 0 to at least `duration` |
    | `driven_window` | s | ``(start, end)`` for RMS metrics while the operator drives |
    | `t_release` | s | start of the `"release"` phase, or None |
    | `contact_window` | s | ``(start, end)`` of static contact for force reflection, or None |
    | `push_force` | N | normal force the scripted push is designed for, or None |
    | `target` | m or N | task target (reach: slave tip ``(x, y)``; press: normal force), or None |
    | `target_sampler` | | ``f(rng) -> target`` for tasks, or None |
    """

    name: str
    delay: Any
    duration: float
    operator_factory: OperatorFactory
    contact: bool
    phases: tuple[Phase, ...]
    driven_window: tuple[float, float]
    t_release: float | None = None
    contact_window: tuple[float, float] | None = None
    wall_distance: float = defaults.WALL_DISTANCE
    q0_master: tuple[float, float] = Q0
    q0_slave: tuple[float, float] = Q0
    push_force: float | None = None
    target: Any = None
    target_sampler: Callable[[np.random.Generator], Any] | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name):
            raise ValueError(f"name must be a non-empty string, actual value: {self.name!r}")
        _check_delay(self.delay)
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be > 0 s, actual value: {self.duration}")
        if not callable(self.operator_factory):
            raise ValueError(f"operator_factory must be callable, got {self.operator_factory!r}")
        if not math.isfinite(self.wall_distance):
            raise ValueError(f"wall_distance must be finite, actual value: {self.wall_distance}")
        for field in ("q0_master", "q0_slave"):
            q0 = tuple(float(v) for v in getattr(self, field))
            if len(q0) != 2 or not all(math.isfinite(v) for v in q0):
                raise ValueError(f"{field} must be 2 finite angles (rad), actual: {q0}")
            object.__setattr__(self, field, q0)
        object.__setattr__(self, "phases", tuple(self.phases))
        self._check_phases()
        for field in ("driven_window", "contact_window"):
            window = getattr(self, field)
            if window is None:
                continue
            window = (float(window[0]), float(window[1]))
            if not 0.0 <= window[0] < window[1]:
                raise ValueError(f"{field} must satisfy 0 <= start < end, actual: {window}")
            object.__setattr__(self, field, window)
        if self.contact_window is not None and not self.contact:
            raise ValueError(f"scenario {self.name!r}: contact_window needs contact=True")
        if self.push_force is not None and not self.push_force > 0:
            raise ValueError(f"push_force must be > 0 N, actual value: {self.push_force}")

    def _check_phases(self) -> None:
        phases = self.phases
        if not phases or not all(isinstance(p, Phase) for p in phases):
            raise ValueError(f"phases must be a non-empty list of Phase, actual: {phases!r}")
        if phases[0].t_start != 0.0:
            raise ValueError(f"the first phase must start at 0 s, actual: {phases[0]}")
        for before, after in zip(phases, phases[1:], strict=False):
            if before.t_end != after.t_start:
                raise ValueError(f"phases must be contiguous: {before} then {after}")
        if phases[-1].t_end < self.duration:
            raise ValueError(
                f"phases end at {phases[-1].t_end} s, before the duration {self.duration} s"
            )
        releases = [p.t_start for p in phases if p.kind == "release"]
        if self.t_release is None:
            if releases:
                raise ValueError(f"a release phase at {releases[0]} s needs t_release set")
        elif releases[:1] != [self.t_release]:
            raise ValueError(
                f"t_release = {self.t_release} s must be the start of the first release phase, "
                f"release phases start at {releases}"
            )

    def phase_span(self, kind: str) -> tuple[float, float]:
        """``(start, end)`` in s of the first phase of ``kind``; ValueError if there is none."""
        for phase in self.phases:
            if phase.kind == kind:
                return phase.t_start, phase.t_end
        raise ValueError(f"scenario {self.name!r} has no {kind!r} phase")

    def make_operator(
        self, params: ArmParams | None = None, target: Any = None, **kwargs
    ) -> ImpedanceOperator:
        """Build the scripted operator (call its ``reset(rng)`` before use).

        ``target`` defaults to the scenario's; ``kwargs`` go to :class:`ImpedanceOperator`
        (e.g. ``noise_std``, ``tau_max``, ``stiffness``).
        """
        params = ArmParams() if params is None else params
        target = self.target if target is None else target
        return self.operator_factory(self, params, target, **kwargs)

    def sample_target(self, rng: np.random.Generator) -> Any:
        """A task target drawn from ``rng``; ValueError for scenarios without targets."""
        if self.target_sampler is None:
            raise ValueError(f"scenario {self.name!r} has no target to sample")
        return self.target_sampler(rng)


def _check_delay(delay: Any) -> None:
    """The same rule as everywhere: a spec :func:`~teleop_gym.channel.make_channel` takes."""
    make_channel(copy.deepcopy(delay))


def push_reference(
    force: float,
    y_contact: float,
    wall_distance: float,
    params: ArmParams | None = None,
    kp=COUPLING_KP,
    k_x: float = 150.0,
    wall_stiffness: float = WALL_STIFFNESS,
    elbow: float = 1.0,
) -> np.ndarray:
    """Hand reference (m, master base frame) that makes the slave press the wall with ``force`` N.

    Static equilibrium of the impedance layer with the PD coupling (docs/design.md section 9.3, all
    rates zero, a frictionless contact at height ``y_contact``): the slave tip sits at
    ``x = wall_distance - TIP_RADIUS + force / wall_stiffness``; ``tau_env = J_s^T (force, 0)``
    balances ``Kp (q_m - q_s)``; the master balances ``tau_op = tau_env`` (Proposition 1); the
    hand spring ``k_x`` (N/m) supplies it: ``x_ref = x_m + J_m^-T tau_op / k_x``.
    """
    params = ArmParams() if params is None else params
    kp = np.diag(np.array(kp, dtype=float) * np.ones(2))
    x_s = np.array([wall_distance - TIP_RADIUS + force / wall_stiffness, y_contact])
    q_s = inverse_kinematics(params, x_s, elbow)
    if not np.all(np.isfinite(q_s)):
        raise ValueError(f"contact point {x_s} m is out of the slave's reach")
    tau_env = jacobian(params, q_s).T @ np.array([force, 0.0])
    q_m = q_s + np.linalg.solve(kp, tau_env)
    hand_force = np.linalg.solve(jacobian(params, q_m).T, tau_env)
    return forward_kinematics(params, q_m) + hand_force / k_x


def _task_gain(kwargs: dict) -> float:
    stiffness = np.array(kwargs.get("stiffness", 150.0), dtype=float)
    return float(np.mean(np.diag(stiffness) if stiffness.ndim == 2 else stiffness))


def _free_motion_operator(
    scenario: Scenario, params: ArmParams, target: Any, **kwargs
) -> ImpedanceOperator:
    q0 = np.array(scenario.q0_master)
    amplitude = np.array(FREE_AMPLITUDE)
    if "amplitude_scale" in kwargs:  # the operator's amplitude, e.g. randomised per episode
        amplitude = amplitude * checks.positive("amplitude_scale", kwargs.pop("amplitude_scale"))
    reference = Sinusoid(q0 + amplitude, amplitude, FREE_PERIOD, -math.pi / 2)
    return ImpedanceOperator(reference, "joint", phases=scenario.phases, params=params, **kwargs)


def _push_operator(
    scenario: Scenario, params: ArmParams, force: float, **kwargs
) -> ImpedanceOperator:
    x0 = forward_kinematics(params, np.array(scenario.q0_master))
    elbow = math.copysign(1.0, scenario.q0_master[1])
    x_push = push_reference(
        force, x0[1], scenario.wall_distance, params, k_x=_task_gain(kwargs), elbow=elbow
    )
    t_approach, t_push = scenario.phase_span("approach")
    # Approach along the line through the designed contact point and x_push, so that the
    # slave, which follows the master's path, first touches the wall at the designed point:
    # friction then holds it there and the static force is the designed one.
    contact = np.array([scenario.wall_distance - TIP_RADIUS, x0[1]])
    pre = contact + APPROACH_STANDOFF * _unit(contact - x_push)
    t_mid = t_approach + 0.5 * (t_push - t_approach)
    segments: list = [
        (0.0, MinJerk(x0, pre, t_approach + 0.5, t_mid - t_approach - 0.5)),
        # the last approach is slow and runs into the push phase: a slow slave follows the
        # master's straight line, and touches where it was designed to
        (t_mid + 0.5, MinJerk(pre, x_push, t_mid + 0.5, t_push - t_mid + 1.0)),
    ]
    if any(p.kind == "retract" for p in scenario.phases):
        t_retract, t_retracted = scenario.phase_span("retract")
        segments.append((t_retract, MinJerk(x_push, x0, t_retract, t_retracted - t_retract)))
    return ImpedanceOperator(
        Piecewise(segments), "task", phases=scenario.phases, params=params, elbow=elbow, **kwargs
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / float(np.linalg.norm(v))


def _contact_operator(
    scenario: Scenario, params: ArmParams, target: Any, **kwargs
) -> ImpedanceOperator:
    force = PUSH_FORCE if scenario.push_force is None else scenario.push_force
    return _push_operator(scenario, params, force, **kwargs)


def _press_operator(
    scenario: Scenario, params: ArmParams, target: Any, **kwargs
) -> ImpedanceOperator:
    if target is None:
        raise ValueError("press needs a target normal force (N): pass target= or sample_target")
    return _push_operator(scenario, params, float(target), **kwargs)


def _reach_operator(
    scenario: Scenario, params: ArmParams, target: Any, **kwargs
) -> ImpedanceOperator:
    if target is None:
        raise ValueError("reach needs a target tip position (m): pass target= or sample_target")
    x0 = forward_kinematics(params, np.array(scenario.q0_master))
    goal = np.array(target, dtype=float)
    reference = Piecewise([(0.0, MinJerk(x0, goal, 0.5, 2.5)), (3.0, Hold(goal))])
    elbow = math.copysign(1.0, scenario.q0_master[1])
    return ImpedanceOperator(
        reference, "task", phases=scenario.phases, params=params, elbow=elbow, **kwargs
    )


REACH_BOX = ((-0.9, 0.3), (0.8, 2.2))  # rad, joint box the reach targets are drawn from
REACH_MAX_X = 0.40  # m, reach targets stay clear of the wall face (tip contact at 0.43)
PRESS_FORCES = (0.5, 3.5)  # N, range of press targets


def _sample_reach(rng: np.random.Generator) -> np.ndarray:
    params = ArmParams()
    while True:
        q = np.array([rng.uniform(*REACH_BOX[0]), rng.uniform(*REACH_BOX[1])])
        x = forward_kinematics(params, q)
        if x[0] <= REACH_MAX_X:
            return x


def _sample_press(rng: np.random.Generator) -> float:
    return float(rng.uniform(*PRESS_FORCES))


def _free_motion(name: str, delay: str) -> Scenario:
    return Scenario(
        name=name,
        delay=delay,
        duration=35.0,
        operator_factory=_free_motion_operator,
        contact=False,
        phases=(Phase("drive", 0.0, 25.0, "free"), Phase("release", 25.0, 35.0, "release")),
        driven_window=(0.0, 25.0),
        t_release=25.0,
    )


def _contact(name: str, delay: str) -> Scenario:
    return Scenario(
        name=name,
        delay=delay,
        duration=42.0,
        operator_factory=_contact_operator,
        contact=True,
        phases=(
            Phase("approach", 0.0, 5.0, "approach"),
            Phase("push", 5.0, 32.0, "push"),
            Phase("retract", 32.0, 34.0, "retract"),
            Phase("release", 34.0, 42.0, "release"),
        ),
        driven_window=(0.0, 34.0),
        t_release=34.0,
        contact_window=(8.0, 31.0),
        push_force=PUSH_FORCE,
    )


SCENARIOS: dict[str, Scenario] = {
    "case1.1": _free_motion("case1.1", "case1"),
    "case2.1": _free_motion("case2.1", "case2"),
    "case1.2": _contact("case1.2", "case1"),
    "case2.2": _contact("case2.2", "case2"),
    "reach": Scenario(
        name="reach",
        delay="case1",
        duration=10.0,
        operator_factory=_reach_operator,
        contact=False,
        phases=(Phase("reach", 0.0, 10.0, "free"),),
        driven_window=(0.0, 10.0),
        target_sampler=_sample_reach,
    ),
    "press": Scenario(
        name="press",
        delay="case1",
        duration=15.0,
        operator_factory=_press_operator,
        contact=True,
        phases=(Phase("approach", 0.0, 3.0, "approach"), Phase("push", 3.0, 15.0, "push")),
        driven_window=(0.0, 15.0),
        contact_window=(6.0, 15.0),
        target_sampler=_sample_press,
    ),
}


def get_scenario(name_or_obj: str | Scenario, **overrides) -> Scenario:
    """A named (or given) scenario with ``overrides`` applied and validated.

    ``get_scenario("case1.2", delay=0.0)`` is the delay-free twin of case 1.2.
    """
    if isinstance(name_or_obj, Scenario):
        scenario = name_or_obj
    elif name_or_obj in SCENARIOS:
        scenario = SCENARIOS[name_or_obj]
    else:
        raise ValueError(f"unknown scenario {name_or_obj!r}; known: {sorted(SCENARIOS)}")
    known = {f.name for f in dataclasses.fields(Scenario)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown Scenario field(s) {unknown}; known: {sorted(known)}")
    return dataclasses.replace(scenario, **overrides) if overrides else scenario
