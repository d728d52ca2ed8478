# The closed loop and its tick order (docs/design.md sections 1-2): operator, halves, channel.
"""One teleoperation system: a plant, a channel, a controller and an operator.

:class:`TeleopSystem` owns the order of each 1 ms tick ``k``:

1. the sides measure: ``q_m, dq_m`` and ``tau_op`` at the master, ``q_s, dq_s`` and
   ``tau_env`` at the slave (with optional sensor faults);
2. each half emits its packet (made from its own state at the start of the tick);
3. the channel carries them: forward (master -> slave) and backward, each side receiving
   the newest packet that has arrived; a half with the optional ``deliver`` hook
   (:mod:`teleop_gym.control.base`) first gets every packet that arrived this tick, in
   stamp order (the link's ``arrivals``);
4. each half computes its torque from local signals and what it received only;
5. physics steps with ``tau_m + tau_op`` on the master and ``tau_s`` on the slave.

At construction (and at each reset) the system tells the controller one bit about its
channel, whether it is symmetric (:attr:`Channel.symmetric
<teleop_gym.channel.Channel.symmetric>`), so that a predictive PD built with
``compensation="auto"`` settles on ``"measured"`` or ``"max"``
(:func:`~teleop_gym.control.couplings.resolve_compensation`); the halves never see the
channel itself.

Faults (:mod:`teleop_gym.faults`) act at fixed places: sensor faults on the values of
step 1 that the halves see (physics and the returned :class:`Tick` keep the true ones),
channel faults around the links' send and receive in step 3. Plant faults change the plant
itself, so they are applied where the plant is built (``TeleopConfig.plant_kwargs``).

The plant is anything that satisfies :class:`teleop_gym.plants.Plant`; this module knows no
backend. Systems are built by :func:`teleop_gym.config.build_system` (the env, the runner and
the benchmarks all go through it).
"""

from __future__ import annotations

from math import isfinite

import numpy as np

from . import checks, defaults
from .arm import jacobian
from .channel import Channel, make_channel
from .control.base import Controller, Handshake, SideView
from .control.couplings import resolve_compensation
from .faults import make_faults
from .signals import OPERATOR_SPACES, ROLE_KINDS, Role, Tick, Unstable, Unsupported

__all__ = ["OPERATOR_SPACES", "ROLE_KINDS", "Role", "TeleopSystem", "Tick", "Unstable"]


_PACKED = ("controller", "operator", "forward", "backward")  # what a compiled tick runs


class TeleopSystem:
    """Plant + channel + controller halves + operator, stepped one tick at a time."""

    def __init__(
        self,
        plant,
        channel,
        controller: Controller,
        operator=None,
        dt: float = defaults.DT,
        faults=None,
        compiled=None,
    ):
        if not isinstance(controller, Controller):
            raise ValueError(f"controller must be a Controller, got {controller!r}")
        self._kernel = None  # the compiled tick, once packed (see compiled below)
        self.plant = plant
        self.controller = controller
        self.channel: Channel = make_channel(0.0 if controller.zero_delay else channel, dt=dt)
        self.operator = operator
        self.faults = make_faults(faults)  # a fresh copy: FaultSet, Fault, dict or list of them
        self.forward, self.backward = self.faults.wrap(self.channel)
        self.dt = float(dt)
        self.k = 0
        self._sensed = None
        # compiled: the TeleopConfig this system was built from (config.build_system), whose
        # built-in pieces then tick on the compiled kernel; None: the Python objects tick
        self._compiled_config = compiled
        resolve_compensation(controller, self.channel.symmetric)
        self._hooks()

    @property
    def tick_record(self) -> np.ndarray | None:
        """The last compiled tick's signals at its start (``kernels.loop.REC_COLUMNS``: the
        desired states, the master's prediction, packet ages, delays); None on the Python
        path."""
        return self._kernel.record if self._kernel is not None else None

    @property
    def compiled(self) -> bool:
        """Whether this episode ticks on the compiled kernel (the built-in controllers,
        channel and scripted operator of a config, no faults, a plant with ``read_state``);
        otherwise the Python objects tick, with the same numbers."""
        return self._kernel is not None

    def _hooks(self) -> None:
        """Look up the halves' optional ``deliver`` hooks (once, not every tick)."""
        self._deliver_m = getattr(self.controller.master, "deliver", None)
        self._deliver_s = getattr(self.controller.slave, "deliver", None)

    def reset(self, rng: np.random.Generator, q0_master, q0_slave, dq0_master=None, dq0_slave=None):
        """Place the arms, reset channel, halves and operator from child generators of ``rng``."""
        kernel, self._kernel = self._kernel, None
        z = np.zeros(2)
        q0_m = np.array(q0_master, dtype=float)
        q0_s = np.array(q0_slave, dtype=float)
        dq0_m = z.copy() if dq0_master is None else np.array(dq0_master, dtype=float)
        dq0_s = z.copy() if dq0_slave is None else np.array(dq0_slave, dtype=float)
        self.plant.reset(q0_m, q0_s, dq0_m, dq0_s)
        channel_rng, operator_rng = rng.spawn(2)
        self.channel.reset(channel_rng)
        if self.operator is not None:
            self.operator.reset(operator_rng)
        if self.faults:
            self.faults.reset(rng.spawn(1)[0])  # a third child: fault-free streams stay the same
        self.handshake = Handshake(
            dt=self.dt,
            t_max=self.channel.t_max,
            q0_master=q0_m,
            q0_slave=q0_s,
            dq0_master=dq0_m,
            dq0_slave=dq0_s,
        )
        # again: the compensation may have been set since construction
        resolve_compensation(self.controller, self.channel.symmetric)
        self._hooks()
        self.controller.reset(self.handshake)
        self.k = 0
        self._sensed = None
        if self._compiled_config is not None and not self.faults:
            from .batch import CompiledTick

            try:
                kernel = kernel or CompiledTick(self._compiled_config)
                if hasattr(self.plant, "read_state"):
                    kernel.pack(self)  # the objects read their state from its row from now on
                    self._kernel = kernel
                    self._packed = (self.controller, self.operator, self.forward, self.backward)
            except Unsupported:  # e.g. a user's operator object: the Python objects tick
                self._kernel = None

    def tick(self, torque=None, role: Role | None = None) -> Tick:
        """Advance one tick; an agent's ``torque`` (N m, shape (2,); a tip force in N for a
        task-space operator) enters where ``role`` says (:class:`Role`); without a role the
        scripted operator and the halves run alone.
        """
        k = self.k
        t = k * self.dt
        torque = self._agent_torque(torque, role)
        if self._kernel is not None:
            tick = self._kernel.tick(self, torque, role)
            self.k = k + 1
            return tick
        (q_m, dq_m, q_s, dq_s, tau_env), m = self.sense()
        if role is not None and role.kind == "operator":
            tau_op = torque if role.space == "joint" else self._tip_force_torque(q_m, torque)
        else:
            tau_op = (
                self.operator.torque(t, q_m, dq_m) if self.operator is not None else np.zeros(2)
            )
        if self.faults.sensors:
            tau_op_measured = self.faults.measure(t, tau_op=tau_op)["tau_op"]
            view_m = SideView(k, t, m["q_m"], m["dq_m"], tau_op_measured)
            view_s = SideView(k, t, m["q_s"], m["dq_s"], m["tau_env"])
        else:
            view_m = SideView(k, t, q_m, dq_m, tau_op)
            view_s = SideView(k, t, q_s, dq_s, tau_env)
        master, slave = self.controller.master, self.controller.slave
        self.forward.send(k, master.emit(view_m))
        self.backward.send(k, slave.emit(view_s))
        packet_s = self.forward.receive(k)
        packet_m = self.backward.receive(k)
        if self._deliver_m is not None:
            arrivals = self.backward.arrivals
            if arrivals:
                self._deliver_m(arrivals)
        if self._deliver_s is not None:
            arrivals = self.forward.arrivals
            if arrivals:
                self._deliver_s(arrivals)
        tau_m_ref = master.act(view_m, packet_m)
        tau_s_ref = slave.act(view_s, packet_s)
        tau_m, tau_s = tau_m_ref, tau_s_ref
        if role is not None and role.kind != "operator":
            if role.side == "master":
                tau_m = role.combine(tau_m_ref, torque)
            else:
                tau_s = role.combine(tau_s_ref, torque)
        tau_master_total = tau_m + tau_op
        try:
            (a, b), (c, d) = tau_master_total, tau_s
            finite = isfinite(a) and isfinite(b) and isfinite(c) and isfinite(d)
        except (TypeError, ValueError):
            finite = True  # not two pairs of numbers: the plant's check says what is wrong
        if not finite:
            # a diverging controller (e.g. an arm pinned on a joint stop while its half's
            # state runs away): an instability, not a bad input
            raise Unstable(f"unstable: non-finite torque at t = {t:.3f} s")
        self.plant.step(tau_master_total, tau_s)
        self.k = k + 1
        return Tick(
            k, t, q_m, dq_m, q_s, dq_s, tau_op, tau_env, tau_m, tau_s,
            tau_m_ref, tau_s_ref, packet_m, packet_s, view_m, view_s,
        )  # fmt: skip

    @property
    def can_advance(self) -> bool:
        """Whether :meth:`advance` may run: a compiled episode on the numpy plant."""
        return self._kernel is not None and self._kernel.can_advance(self.plant)

    def account(self, acc: np.ndarray, bound: float, task: str | None = None, target=None):
        """The compiled tick of this episode, its ticks from now to the next reset adding the
        env's reward sums into ``acc`` and bounded by ``bound`` (its ``unstable`` says why a
        tick ended the run; :meth:`teleop_gym.batch.CompiledTick.account`); None if the
        episode is not compiled."""
        if self._kernel is not None:
            self._kernel.account(acc, bound, task, target)
        return self._kernel

    def _agent_torque(self, torque, role: Role | None):
        """The agent's torque checked (a non-finite one of the right shape ends the run as
        Unstable), and a compiled episode whose objects were replaced refused."""
        if role is not None and (type(torque) is not np.ndarray or torque.shape != (2,)):
            what, unit = ("tip force", "N") if role.space == "task" else ("torque", "N m")
            torque = checks.vector(f"{what} of the {role.kind} role", torque, 2, unit)
        if self._kernel is not None:
            # a compiled episode runs what was packed at its reset: a new controller, operator
            # or link is the next episode's (ticking before that reset is refused, not
            # silently ignored)
            c, o, f, b = self._packed
            if (self.controller is not c or self.operator is not o or self.forward is not f
                    or self.backward is not b):  # fmt: skip
                name = next(n for n, v in zip(_PACKED, self._packed, strict=True)
                            if getattr(self, n) is not v)  # fmt: skip
                raise RuntimeError(f"system.{name} was replaced during a compiled episode: it "
                                   "takes effect at the next reset()")  # fmt: skip
        return torque

    def advance(self, n: int, torque, role: Role | None):
        """``n`` ticks in one call of the compiled kernel, the numpy plant stepped in its row
        (:attr:`can_advance`): the numbers of ``n`` calls of :meth:`tick`, without their
        :class:`Tick` objects, summed and bounded as :meth:`account` set up. Returns
        ``(played, tick, reason)``: the ticks played, and None, None, or the last played tick
        and why the run ended (:meth:`teleop_gym.batch.CompiledTick.advance`)."""
        if not self.can_advance:
            raise RuntimeError("advance() needs a compiled episode on the numpy plant "
                               "(system.can_advance)")  # fmt: skip
        torque = self._agent_torque(torque, role)
        played, tick, reason = self._kernel.advance(self, checks.count("n", n), torque, role)
        self.k += played
        return played, tick, reason

    def _tip_force_torque(self, q_m, force) -> np.ndarray:
        """``J_m(q_m)^T F``: the master's joint torque of a hand force ``F`` on its tip (N),
        term by term as the compiled tick (``kernels.loop._control``) computes it."""
        j = jacobian(self.plant.master_params, q_m)
        f1, f2 = float(force[0]), float(force[1])
        return np.array((j[0, 0] * f1 + j[1, 0] * f2, j[0, 1] * f1 + j[1, 1] * f2))

    def sense(self):
        """This tick's plant signals, true and as measured: ``((q_m, dq_m, q_s, dq_s,
        tau_env), measured)`` with ``measured`` a dict of the same names after sensor faults.

        Computed once per tick, so an observer (the env, before the agent acts) and the halves
        see the same measurement; ``tau_op`` is measured in :meth:`tick`, once it exists.
        """
        if self._sensed is not None and self._sensed[0] == self.k:
            return self._sensed[1]
        if self._kernel is not None:  # no faults: measured as true
            self._sensed = (self.k, (self._kernel.measured(), None))
            return self._sensed[1]
        q_m, dq_m, q_s, dq_s = self.plant.state()
        true = (q_m, dq_m, q_s, dq_s, self.plant.tau_env(q_s))
        if self.faults.sensors:
            names = ("q_m", "dq_m", "q_s", "dq_s", "tau_env")
            measured = self.faults.measure(self.k * self.dt, **dict(zip(names, true, strict=True)))
        else:
            measured = None
        self._sensed = (self.k, (true, measured))
        return self._sensed[1]

    @property
    def t(self) -> float:
        """Time of the next tick (s)."""
        return self.k * self.dt

    def close(self) -> None:
        self.plant.close()
