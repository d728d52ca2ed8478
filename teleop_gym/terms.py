# The env's observation layouts and reward terms, once: the single env and the vector env.
"""Observations and reward terms of ``PredPDTeleop-v0``, over one env or ``N`` rows.

:class:`teleop_gym.env.PredPDTeleopEnv` calls them on one row of its objects' values and its
step's sums (Python floats), :class:`teleop_gym.vector.PredPDTeleopVectorEnv` on the engine's
``N`` rows and accumulators; the per-tick sums themselves are the kernel's
(``kernels.loop._account``). The views are unbounded (``control.bounded_observation``).
"""

from __future__ import annotations

import numpy as np

from .arm import tip_force

__all__ = ["operator_layout", "operator_view", "packet_row", "reward_terms", "side_layout",
           "side_view"]  # fmt: skip


def side_layout(half) -> list[str]:
    """Names of a side's observation entries in the ``residual`` and ``controller`` roles
    (:func:`teleop_gym.control.side_observation`)."""
    return (
        ["q1", "q2", "dq1", "dq2", "tau_ext1", "tau_ext2"]
        + [f"rx_{f}" for f in half.received_fields]
        + ["rx_age"]
        + list(half.state_fields)
    )


def packet_row(packet, size: int, t: float):
    """One env's newest packet as a row of its payload (zeros before the first) and its age
    at ``t`` (-1 before the first): the ``rx, age`` of :func:`side_view`, :func:`operator_view`."""
    if packet is None:
        return np.zeros((1, size)), np.array([-1.0])
    return np.reshape(packet.payload, (1, -1)), np.array([t - packet.time])


def side_view(q, dq, tau_ext, rx, age, state) -> np.ndarray:
    """Rows (N, n) of a side's observation (:func:`side_layout`) from its parts, each (N, .),
    ``age`` (N,)."""
    return np.concatenate([q, dq, tau_ext, rx, age[:, None], state], axis=1)


def operator_view(q, dq, rx, age, target, tip, params, columns) -> np.ndarray:
    """Rows (N, n) of the ``operator`` role's observation (:func:`operator_layout`): the
    master's ``q, dq``, its newest packet ``rx`` and ``age``, the task ``target`` and the master
    tip; with ``columns`` (where ``q_d`` and ``tau_ext`` lie in ``rx``) the slave's reported
    push as a tip force of the master arm (``params``), ``rx_force``."""
    parts = [q, dq, rx, age[:, None], target, tip]
    if columns is not None:
        parts.append(tip_force(params, rx[:, columns[0]], rx[:, columns[1]]))
    return np.concatenate(parts, axis=1)


def operator_layout(half, rx_force: bool) -> list[str]:
    """Names of the ``operator`` role's observation entries (``half``: the master's)."""
    return (
        ["q_m1", "q_m2", "dq_m1", "dq_m2"]
        + [f"rx_{f}" for f in half.received_fields]
        + ["rx_age", "target1", "target2", "x_m1", "x_m2"]
        + (["rx_force1", "rx_force2"] if rx_force else [])
    )


def reward_terms(coord, force, task, free, approach, n, weights: dict, action_sq) -> dict:
    """The step's weighted reward terms from its sums over ``n`` ticks (floats, or arrays of
    ``N`` envs): coordination (rad), force (N m), task, delay-free (rad; None: no twin, the
    term 0) and approach (m), and the action's ``|a|^2``. The reward is their sum."""
    w = weights
    return {
        "coordination": -w["coordination"] * coord / n,
        "force": -w["force"] * force / n,
        "task": -w["task"] * task / n,
        "delay_free": -w["delay_free"] * free / n if free is not None else 0.0 * n,
        "approach": -w["approach"] * approach / n,
        "action": -w["action"] * action_sq,
    }
