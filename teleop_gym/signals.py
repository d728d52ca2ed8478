# The signal types every layer shares (docs/design.md sections 1-2): a leaf of the project.
"""What a tick exchanges between its layers: a side's :class:`SideView`, the agent's
:class:`Role`, the :class:`Tick` record, and the two refusals (:class:`Unstable`,
:class:`Unsupported`).

At run time this module imports only :mod:`teleop_gym.checks` (which imports nothing of the
project), so the system (``teleop_gym.system``), the batched engine (``teleop_gym.batch``),
the env and the runner all take these types from one place without importing one another.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from . import checks

if TYPE_CHECKING:  # (annotations only)
    import numpy as np

__all__ = [
    "OPERATOR_SPACES", "ROLE_KINDS", "Role", "SideView", "Tick", "Unstable", "Unsupported",
]  # fmt: skip

ROLE_KINDS = ("residual", "operator", "controller")
OPERATOR_SPACES = ("joint", "task")  # what the operator role's action is: tau_op, or a tip force


@dataclass(slots=True)
class SideView:
    """What one side measures at the start of tick ``tick``.

    ``tau_ext`` is the measured external torque: ``tau_op`` at the master, ``tau_env`` at the
    slave (N m). ``q`` in rad, ``dq`` in rad/s, ``t = tick * dt`` in s.
    """

    tick: int
    t: float
    q: np.ndarray
    dq: np.ndarray
    tau_ext: np.ndarray


@dataclass(frozen=True, slots=True)
class Role:
    """Where an agent's torque enters a tick (the one mechanism of every agent).

    ``kind``: ``"operator"`` (the torque is the operator's ``tau_op`` on the master, instead
    of the scripted operator's), ``"residual"`` (added to ``side``'s half output) or
    ``"controller"`` (replaces ``side``'s half output; the half still runs, so its packets and
    state stay what the reference controller would have). ``side``: ``"master"`` or
    ``"slave"`` (the operator acts on the master). ``space`` (the operator only): ``"joint"``,
    the torque is ``tau_op`` itself, or ``"task"``, it is the operator's hand force on the
    master tip (N, the master base frame) and ``tau_op = J_m(q_m)^T F`` with the master's
    Jacobian at each tick's true ``q_m`` (the plant's, as the scripted operator's task space).
    """

    kind: str
    side: str = "slave"
    space: str = "joint"

    def __post_init__(self) -> None:
        checks.choice("role", self.kind, ROLE_KINDS)
        checks.choice("side", self.side, ("master", "slave"))
        checks.choice("space", self.space, OPERATOR_SPACES)
        if self.space != "joint" and self.kind != "operator":
            raise ValueError(
                f"space {self.space!r} is for the operator role (a hand force on the master "
                f"tip); the {self.kind!r} role's torque is a joint torque"
            )

    def combine(self, reference, torque):
        """The half's torque with the agent's: ``reference + torque`` or ``torque``."""
        return reference + torque if self.kind == "residual" else torque


class Unstable(ArithmeticError):
    """A tick whose commanded torques are not finite: the run is unstable (its message is
    the reason, as :func:`teleop_gym.metrics.instability` words it)."""


class Unsupported(ValueError):
    """What the batched engine cannot run (``teleop_gym.batch.UNSUPPORTED``'s words): such a
    system runs on the per-env Python path."""


@dataclass(slots=True)
class Tick:
    """Signals of one tick (all at the start of the tick, torques applied during it)."""

    k: int
    t: float
    q_m: np.ndarray
    dq_m: np.ndarray
    q_s: np.ndarray
    dq_s: np.ndarray
    tau_op: np.ndarray
    tau_env: np.ndarray
    tau_m: np.ndarray
    tau_s: np.ndarray
    tau_m_ref: np.ndarray
    tau_s_ref: np.ndarray
    packet_m: object  # newest packet received at the master (from the slave), or None
    packet_s: object  # newest packet received at the slave (from the master), or None
    view_m: SideView  # what the master half measured (sensor faults included)
    view_s: SideView  # what the slave half measured
