# Tasks for an RL operator: what a target is, how far the teleoperator is from it, how it is shown.
"""Task objects of the ``operator`` role (in the manner of panda-gym's ``RobotTaskEnv``).

A task knows its target (a scenario samples one at reset, or the user passes it), checks it,
turns it into the two numbers of the operator's observation, measures the per-tick task error
the reward uses, and says what to draw. :data:`TASKS` maps scenario names to tasks; a scenario
without an entry has no task (the paper's cases).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import defaults
from .arm import ArmParams, forward_kinematics

__all__ = ["TASKS", "PressTask", "ReachTask", "Task"]


class Task:
    """Base class: a target, its check, its observation, its error."""

    name = ""

    def check_target(self, target: Any, params: ArmParams) -> Any:
        raise NotImplementedError

    def vector(self, target: Any) -> np.ndarray:
        """The target as the operator's 2 observation entries."""
        if target is None:
            return np.zeros(2)
        flat = np.atleast_1d(np.asarray(target, dtype=float))
        return np.concatenate([flat, np.zeros(2 - flat.size)])[:2]

    def error(self, target: Any, q_s: np.ndarray, plant, params: ArmParams) -> float:
        """The task error of one tick (the reward's ``task`` term is minus its weight times
        this)."""
        raise NotImplementedError

    def approach(self, q_s: np.ndarray, plant, params: ArmParams) -> float:
        """The distance left before the task can be felt (the reward's ``approach`` term is
        minus its weight times this); 0 for a task that needs none."""
        return 0.0

    def render_targets(self, target: Any, plant) -> list[np.ndarray] | None:
        """World points to mark in a rendered frame."""
        return None


class ReachTask(Task):
    """Bring the slave's tip to a point: the target is ``(x, y)`` in m, slave base frame."""

    name = "reach"

    def check_target(self, target: Any, params: ArmParams) -> np.ndarray:
        try:
            x = np.asarray(target, dtype=float)
        except (TypeError, ValueError):
            x = np.full(0, np.nan)
        if x.shape != (2,) or not np.all(np.isfinite(x)):
            raise ValueError(
                f"reach target must be a tip position (x, y) in m, actual value: {target!r}"
            )
        reach = (abs(params.l1 - params.l2), params.l1 + params.l2)
        if not reach[0] < float(np.linalg.norm(x)) < reach[1]:
            raise ValueError(
                f"reach target must lie within the arm's reach, at a distance in "
                f"({reach[0]:.3g}, {reach[1]:.3g}) m from the base, actual value: {target!r}"
            )
        return x

    def error(self, target, q_s, plant, params) -> float:
        """Distance (m) of the slave tip from the target."""
        x = forward_kinematics(params, q_s)
        return float(np.linalg.norm(x - np.asarray(target, dtype=float)))

    def render_targets(self, target, plant):
        return [plant.slave_base + np.append(np.asarray(target, float), 0.0)]


class PressTask(Task):
    """Press the wall with a normal force: the target is a force in N."""

    name = "press"

    def check_target(self, target: Any, params: ArmParams) -> float:
        number = isinstance(target, (int, float, np.number)) and not isinstance(target, bool)
        if not (number and 0 < float(target) < 1e3):
            raise ValueError(
                f"press target must be a force in (0, 1000) N, actual value: {target!r}"
            )
        return float(target)

    def error(self, target, q_s, plant, params) -> float:
        """Relative error of the contact force against the target."""
        force = float(np.linalg.norm(plant.contact_force()))
        return abs(force - float(target)) / float(target)

    def approach(self, q_s, plant, params) -> float:
        """Gap (m) between the slave tip's sphere and the wall face, 0 once they touch: before
        contact the force error is 1 wherever the tip is, so only this term says which way
        the wall is (a shaping term, off unless ``reward_weights["approach"] > 0``)."""
        x = forward_kinematics(params, q_s)
        angle = plant.wall_angle
        reach = math.cos(angle) * float(x[0]) + math.sin(angle) * float(x[1])
        return max(0.0, plant.wall_distance - defaults.TIP_RADIUS - reach)


TASKS: dict[str, Task] = {"reach": ReachTask(), "press": PressTask()}
