# A learned residual as a controller half: the reference half plus policy(obs) every agent step.
"""Run a residual policy inside a controller, so it plays in any runner at 1 kHz.

:class:`ResidualHalf` wraps a reference half and adds ``scale * policy(obs)`` to its torque,
with ``obs`` built exactly as the env's ``residual`` role builds it
(:func:`~teleop_gym.control.base.side_observation`) and a new action every
``ticks_per_action`` ticks. A policy trained in ``gym.make(..., role="residual")`` therefore
runs unchanged in :func:`teleop_gym.runner.run_scenario` and the benchmarks.

The safety layer (``energy_budget``, docs/design.md section 5.9): a passivity observer of the
energy the residual injects at its own side, ``E_k = sum_{j <= k} tau_res,j . dq_j dt`` (the
side's measured velocity at each tick), and the rule that scales the residual of tick ``k``
by ``alpha_k in [0, 1]`` so that ``E_k <= E_max`` at every tick: the residual port is passive
with the initial storage ``E_max`` (J), whatever the policy outputs. Without a budget the
observer only watches (``energy``); the torque is the unbounded residual's.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .. import checks
from .base import Controller, Half, Handshake, SideView, side_observation

__all__ = ["ResidualHalf", "with_residual"]


class ResidualHalf(Half):
    """``base`` half plus a learned residual torque (N m) on the same side."""

    def __init__(
        self,
        base: Half,
        policy: Callable[[np.ndarray], np.ndarray],
        scale,
        ticks_per_action: int,
        energy_budget: float | None = None,
    ) -> None:
        super().__init__(base.side)
        scale = checks.positive_vector("residual scale", scale, 2, "N m")
        ticks_per_action = checks.count("ticks_per_action", ticks_per_action)
        if not callable(policy):
            raise ValueError(f"policy must be callable obs -> action, actual value: {policy!r}")
        self.base = base
        self.policy = policy
        self.scale = scale
        self.ticks_per_action = ticks_per_action
        if energy_budget is not None:
            energy_budget = checks.nonnegative("energy_budget", energy_budget, "J")
        self.energy_budget = energy_budget
        self.packet_fields = base.packet_fields
        self.remote_packet_fields = base.remote_packet_fields
        self.state_fields = base.state_fields

    def reset(self, handshake: Handshake) -> None:
        self.base.reset(handshake)
        if callable(getattr(self.policy, "reset", None)):  # a policy with a history: afresh
            self.policy.reset()
        self._packet = None  # the newest packet as of the previous tick (the env's view)
        self._tau_ext_prev = np.zeros(2)
        self._residual = np.zeros(2)
        self._dt = float(handshake.dt)
        # the passivity observer: energy the applied residual has put in at this side (J),
        # its largest value so far, and the ticks at which the rule scaled the residual down
        self.energy = 0.0
        self.energy_max = 0.0
        self.cut_ticks = 0

    def emit(self, view: SideView) -> np.ndarray:
        return self.base.emit(view)

    def act(self, view: SideView, packet) -> np.ndarray:
        if view.tick % self.ticks_per_action == 0:
            # the env observes after the previous step: the slave's tau_env is already the
            # current one, the master's tau_op the one measured in the step's last tick
            tau_ext = view.tau_ext if self.side == "slave" else self._tau_ext_prev
            obs = side_observation(view.q, view.dq, tau_ext, self._packet, view.t, self.base)
            action = checks.vector("policy output", np.ravel(self.policy(obs)), 2)
            self._residual = np.clip(action, -1.0, 1.0) * self.scale
        residual = self._residual
        power = float(residual @ view.dq)  # W the residual would inject at this velocity
        step = power * self._dt
        budget = self.energy_budget
        if budget is not None and step > 0.0 and self.energy + step > budget:
            # the rule: scale this tick's residual so that E reaches the budget, no further
            alpha = max(0.0, (budget - self.energy) / step)
            residual = alpha * residual
            step = alpha * step
            self.cut_ticks += 1
        self.energy += step
        self.energy_max = max(self.energy_max, self.energy)
        tau = self.base.act(view, packet) + residual
        self._packet = packet
        self._tau_ext_prev = view.tau_ext
        return tau

    def __getattr__(self, name: str):
        # the wrapped half's attributes (impedance layer, predictions, ...) read through
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    def state(self) -> np.ndarray:
        return self.base.state()

    def info(self) -> dict[str, float]:
        return self.base.info()


def with_residual(
    controller: Controller,
    policy: Callable[[np.ndarray], np.ndarray],
    side: str = "slave",
    scale=(1.0, 0.5),
    ticks_per_action: int = 10,
    name: str | None = None,
    energy_budget: float | None = None,
) -> Controller:
    """``controller`` with a learned residual on ``side`` (``scale``: N m per unit action);
    ``energy_budget`` (J): the safety layer, a residual that never injects more than that
    (:class:`ResidualHalf`); None: unbounded."""
    halves = {"master": controller.master, "slave": controller.slave}
    checks.choice("side", side, tuple(halves))
    halves[side] = ResidualHalf(halves[side], policy, scale, ticks_per_action, energy_budget)
    return Controller(
        halves["master"],
        halves["slave"],
        name or f"{controller.name}+residual",
        zero_delay=controller.zero_delay,
    )
