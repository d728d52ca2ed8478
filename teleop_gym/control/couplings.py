# The couplings: predictive PD (16)-(23), PD without prediction, wave variables; their halves.
"""Controller halves of the paper's predictive PD and of the classical baselines.

Every half wraps one :class:`~teleop_gym.control.impedance.ImpedanceLayer` and differs only
in the coupling torque ``tau_md`` / ``tau_sd`` it feeds it and in what it sends.

Predictive PD (the paper): each side runs its own copy of the predictors (22)/(23) for
``zhat = [zhat_md; zhat_sd]`` with its own history. The delayed inputs are the same on
both sides: the side that receives a signal through the channel uses the packet's value,
the other delays its own copy by the same measured delay (``compensation="measured"``,
Assumption 2), or both use everything delayed to the bound ``T*``
(``compensation="max"``, Remark 1). The correction ``E (zhat(t-T) - z(t-T))`` uses the
side's own stored prediction at the packet's time stamp.

``"measured"`` keeps the two copies equal only when both directions carry the same delay at
the same stamps: the master feeds its copy the inputs of the backward packet's stamp, the
slave those of the forward packet's. Under asymmetric delays the copies diverge (a common-mode
position offset that nothing pulls back: 0.3 rad of final coordination error in scenario
case1.1 with forward 0.1 s, backward case 1). ``"max"`` feeds both copies the inputs of the
same stamp ``t - T*`` and needs every packet by stamp (the half's ``deliver`` hook), so the
copies agree exactly whatever the two delays are, as long as each is within ``T*``.

``compensation="auto"`` (the default) is ``"measured"`` when the channel is symmetric and
``"max"`` otherwise. The halves never see the channel: whoever builds the system resolves
``"auto"`` from one bit, ``symmetric`` (:func:`resolve_compensation`, called by
:class:`~teleop_gym.system.TeleopSystem` at construction and reset, and by ``make_controller``
when given ``symmetric``), which is :attr:`Channel.symmetric
<teleop_gym.channel.Channel.symmetric>`: the same delay profile both ways *and* no loss and no
jitter. Loss or jitter on a symmetric profile counts as asymmetric, because what the copies
need equal is not the profile but the stamp each side receives: a packet lost (or delayed by
jitter) in one direction only makes the master's newest stamp differ from the slave's, each
such tick feeds the two copies different inputs, and the common-mode drift that follows is
never corrected. ``"max"`` reads both copies' inputs at the one stamp ``t - T*`` and differs
only where that very packet was lost (or overtaken under jitter). Neither mode keeps the
copies exact then; ``"max"`` bounds the damage better (case 1.1, 35 s, 3 seeds, largest copy
difference: 5 % Bernoulli loss 3e-5..2.9e-3 measured vs 5e-5..7.5e-5 max; 20 % loss up to
2.9e-3 vs 2.7e-4; 2 ms jitter up to 1.4e-3 vs 1.2e-4; bursty 5 % loss ~6e-4 both) at the
price of a larger coordination error while driven (rms 0.127 vs 0.113 rad: it waits T*, not
T(t)). A half still on ``"auto"`` at :meth:`PredictivePDHalf.reset` (driven outside a
``TeleopSystem`` and never resolved) runs ``"max"``, the mode that is right for any channel.
Channel faults (:mod:`teleop_gym.faults`) are not part of the decision: like the declared
``T*``, it is made from the channel the controller was designed for.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import checks
from ..defaults import DT
from .base import Controller, Half, Handshake, SideView
from .gains import Gains
from .impedance import ImpedanceLayer, zoh

__all__ = ["PDHalf", "PredictivePDHalf", "WaveHalf", "predictor_map", "resolve_compensation"]

COMPENSATION_MODES = ("auto", "measured", "max")
# WaveHalf's published parameters: wave impedance b (N m s/rad), drift gain K_w (N m/rad)
WAVE_DEFAULTS = {"b": (3.0, 1.0), "K_w": (1.0, 0.3)}
ASYMMETRIC_MEASURED_WARNING = (
    "compensation='measured' on a channel whose two directions do not carry the same delay "
    "(different delay profiles, or loss or jitter): the master feeds its predictor copy the "
    "inputs of the backward packet's stamp and the slave those of the forward packet's, so the "
    "two copies diverge and the arms drift apart; use compensation='max' (or 'auto', which "
    "picks 'max' here)"
)
# the impedance layer's part of every half's state (and of most packets): z_d, theta_hat
_Z_D = ("q_d1", "q_d2", "dq_d1", "dq_d2")
_THETA_HAT = ("theta_hat1", "theta_hat2", "theta_hat3")


class _History:
    """Ring buffer of per-tick vectors, indexed by tick; ticks < 0 read the initial value.

    Rows are copied into preallocated storage, so memory is fixed at reset.
    """

    def __init__(self, length: int, initial: np.ndarray) -> None:
        self.length = length
        self.initial = np.array(initial, dtype=float)
        self.data = np.empty((length, self.initial.size))
        self.newest = -1

    def put(self, tick: int, value: np.ndarray) -> None:
        self.data[tick % self.length] = value
        self.newest = tick

    def get(self, tick: int) -> np.ndarray:
        if tick < 0:
            return self.initial
        return self.data[tick % self.length]

    def oldest(self) -> int:
        return max(0, self.newest - self.length + 1)


def predictor_map(gains: Gains, dt: float) -> np.ndarray:
    """The one-tick predictor update (22)/(23) as one matrix ``L`` (8 x 28).

    ``zhat+ = L @ [zhat (8), z_md(j), tau_op(j) (6), z_sd(j), tau_env(j) (6), zhat(j) (8)]``
    where ``j`` is the stamp of the delayed inputs. Each half is integrated like the
    trajectory generator (zero-order hold of ``Mbar ddq + Bbar dq = u``) with the coupling
    torques of the predicted states, ``u_md = Kp (qhat_sd - qhat_md) + Kd (...) + tau_op(j)``,
    plus the correction ``dt E (zhat(j) - z(j))``.
    """
    phi_m, gam_m = zoh(gains.Mbar_m, gains.Bbar_m, dt)
    phi_s, gam_s = zoh(gains.Mbar_s, gains.Bbar_s, dt)
    kk = np.hstack([gains.Kp, gains.Kd])  # tau_c = kk @ (z_remote - z_own)
    dte_m, dte_s = dt * gains.E_m, dt * gains.E_s
    L = np.zeros((8, 28))
    L[:4, 0:4] = phi_m - gam_m @ kk
    L[:4, 4:8] = gam_m @ kk
    L[4:, 0:4] = gam_s @ kk
    L[4:, 4:8] = phi_s - gam_s @ kk
    L[:4, 8:12] = -dte_m  # z_md(j)
    L[:4, 12:14] = gam_m  # tau_op(j)
    L[4:, 14:18] = -dte_s  # z_sd(j)
    L[4:, 18:20] = -gam_s  # tau_env(j)
    L[:4, 20:24] = dte_m  # zhat_md(j)
    L[4:, 24:28] = dte_s  # zhat_sd(j)
    return L


class _CouplingHalf(Half):
    """Common plumbing: the impedance layer, received-packet bookkeeping, diagnostics.

    A built-in half also says where it lives in the compiled kernel's side row (slots of
    :mod:`teleop_gym.kernels.loop` by name, ``"NAME"`` or ``"NAME+k"``), so that the batched
    engine, the compiled tick and the vector env's observations read it from this one place:
    ``row_fields``, its state attributes there (``(attribute, slot, width)``, width 0 a float;
    written at reset, read back when the Python half is handed out), and ``row_state``, the
    part of :meth:`state` between ``z_d`` and ``theta_hat`` read off a row (``(slot, width)``,
    or ``("A-B", width)`` for a difference of two slots).
    """

    row_fields: tuple[tuple[str, str, int], ...] = ()
    row_state: tuple[tuple[str, int], ...] = ()

    def __init__(self, side: str, gains: Gains | None, theta_hat0, dt: float) -> None:
        super().__init__(side)
        self.gains = Gains() if gains is None else gains
        if theta_hat0 is None:
            raise ValueError("theta_hat0 (the controller's parameter estimate) is required")
        self.dt = checks.positive("dt", dt, "s")
        self.layer = ImpedanceLayer(side, self.gains, theta_hat0, self.dt)
        self._Kp = self.gains.Kp.ravel().tolist()
        self._Kd = self.gains.Kd.ravel().tolist()
        self.stale_packets = 0
        self.last_age = math.nan

    def _reset_layer(self, handshake: Handshake) -> None:
        if abs(handshake.dt - self.dt) > 1e-12:
            raise ValueError(f"handshake dt {handshake.dt} differs from the half's dt {self.dt}")
        self.layer.reset(handshake.q0(self.side), handshake.dq0(self.side))
        self.stale_packets = 0
        self.last_age = math.nan

    def info(self) -> dict[str, float]:
        return {"stale_packets": float(self.stale_packets), "packet_age": self.last_age}

    def _pd(self, zr) -> tuple[float, float]:
        """``Kp (q_r - q_d) + Kd (dq_r - dq_d)`` against a remote (or predicted) state ``zr``."""
        qd1, qd2, vd1, vd2 = self.layer._zd.tolist()
        p11, p12, p21, p22 = self._Kp
        d11, d12, d21, d22 = self._Kd
        e1, e2, v1, v2 = zr[0] - qd1, zr[1] - qd2, zr[2] - vd1, zr[3] - vd2
        return (
            p11 * e1 + p12 * e2 + d11 * v1 + d12 * v2,
            p21 * e1 + p22 * e2 + d21 * v1 + d22 * v2,
        )


class PredictivePDHalf(_CouplingHalf):
    """One side of the predictive PD controller (16)-(23).

    Packets carry ``[q_d (2), dq_d (2), tau_ext (2)]``: the side's desired trajectory and its
    measured external torque at the send tick.
    """

    packet_fields = (*_Z_D, "tau_ext1", "tau_ext2")
    state_fields = (
        *_Z_D,
        "qhat_md1", "qhat_md2", "dqhat_md1", "dqhat_md2",
        "qhat_sd1", "qhat_sd2", "dqhat_sd1", "dqhat_sd2",
        *_THETA_HAT,
    )  # fmt: skip
    row_fields = (("zhat", "ZHAT", 8),)
    row_state = (("ZHAT", 8),)

    def __init__(
        self,
        side: str,
        gains: Gains | None = None,
        theta_hat0=None,
        dt: float = DT,
        compensation: str = "auto",
    ) -> None:
        super().__init__(side, gains, theta_hat0, dt)
        self.compensation = compensation
        self.L = predictor_map(self.gains, self.dt)
        self.master = self.side == "master"

    @property
    def compensation(self) -> str:
        """The mode in use: ``"measured"`` (the packet's own delay) or ``"max"`` (everything
        delayed to T*); ``"auto"`` only until it is resolved (see the module docstring).
        Setting it sets :attr:`requested_compensation` too."""
        return self._compensation

    @compensation.setter
    def compensation(self, mode: str) -> None:
        checks.choice("compensation", mode, COMPENSATION_MODES)
        self.requested_compensation = mode  # what was asked for: "auto" stays resolvable
        self._resolved_for: bool | None = None  # the `symmetric` it was resolved for
        self._use(mode)

    def _use(self, mode: str) -> None:
        self._compensation = mode
        self.measured = mode == "measured"

    def resolve_compensation(self, symmetric: bool) -> bool:
        """Fix the mode for a channel that is (``symmetric=True``) or is not symmetric.

        ``"auto"`` becomes ``"measured"`` or ``"max"``; a forced mode stays. Returns True when
        ``"measured"`` was forced onto an asymmetric channel (newly: the caller warns once).
        """
        symmetric = bool(symmetric)
        requested = self.requested_compensation
        if requested == "auto":
            self._use("measured" if symmetric else "max")
        new = self._resolved_for is not symmetric
        self._resolved_for = symmetric
        return new and requested == "measured" and not symmetric

    def deliver(self, packets) -> None:
        """Keep every packet that arrived this tick (stamp order), for ``"max"`` mode.

        ``"measured"`` mode uses only the newest packet, which :meth:`act` gets anyway.
        """
        if self.measured:
            return
        received = self.received
        stamps = self.received_stamps
        length = received.length
        for packet in packets:
            stamp = packet.stamp
            if stamp > received.newest:
                received.put(stamp, packet.payload)
                stamps[stamp % length] = stamp

    def reset(self, handshake: Handshake) -> None:
        if self._compensation == "auto":  # never resolved: the mode right for any channel
            self._use("max")
        self._reset_layer(handshake)
        z_m0 = np.concatenate([handshake.q0_master, handshake.dq0_master])
        z_s0 = np.concatenate([handshake.q0_slave, handshake.dq0_slave])
        self.zhat = np.concatenate([z_m0, z_s0])
        h = handshake.history_ticks
        # "max" mode uses the packet sent T* ago; a whole number of ticks, never less than T*
        self.k_max = int(math.ceil(handshake.t_max / self.dt - 1e-9))
        own_z0 = z_m0 if self.master else z_s0
        remote_z0 = z_s0 if self.master else z_m0
        self.own = _History(h, np.concatenate([own_z0, np.zeros(2)]))  # [z_d, tau_ext]
        self.zhat_hist = _History(h, self.zhat)
        self.received = _History(h, np.concatenate([remote_z0, np.zeros(2)]))
        self.received_stamps = np.full(h, -1, dtype=np.int64)
        self._v = np.empty(self.L.shape[1])  # the predictor's input, rebuilt every tick

    def emit(self, view: SideView) -> np.ndarray:
        payload = np.concatenate((self.layer._zd, view.tau_ext))
        self.own.put(view.tick, payload)
        self.zhat_hist.put(view.tick, self.zhat)
        return payload

    def _delayed(self, tick: int, packet) -> tuple[int, np.ndarray]:
        """The stamp ``j`` the predictors are fed with and the remote payload at ``j``."""
        if self.measured:
            if packet is None:
                return -1, self.received.initial
            j, remote = packet.stamp, packet.payload
        else:  # "max": keep what arrived, use the packet sent exactly T* ago
            # deliver() has stored every arrival; this keeps a caller without it working
            if packet is not None and packet.stamp > self.received.newest:
                self.received.put(packet.stamp, packet.payload)
                self.received_stamps[packet.stamp % self.received.length] = packet.stamp
            j = tick - self.k_max
            remote = self._received_at(j)
        own = self.own
        if 0 <= j <= own.newest - own.length:  # older than the history (j < 0: before t = 0)
            self.stale_packets += 1
            j = own.oldest()
        return j, remote

    def _received_at(self, j: int) -> np.ndarray:
        """Newest received payload with stamp <= j (the packet itself unless it was lost)."""
        if j < 0:
            return self.received.initial
        for stamp in range(j, max(-1, j - self.received.length), -1):
            if self.received_stamps[stamp % self.received.length] == stamp:
                return self.received.get(stamp)
        self.stale_packets += 1
        return (
            self.received.initial
            if self.received.newest < 0
            else self.received.get(self.received.newest)
        )

    def act(self, view: SideView, packet) -> np.ndarray:
        k = view.tick
        j, remote = self._delayed(k, packet)
        self.last_age = (k - j) * self.dt
        own = self.own.get(j)
        zhat = self.zhat
        if self.master:
            v = np.concatenate((zhat, own, remote, self.zhat_hist.get(j)), out=self._v)
            zr = zhat.tolist()[4:]  # the predicted slave state zhat_sd, used in (16)
        else:
            v = np.concatenate((zhat, remote, own, self.zhat_hist.get(j)), out=self._v)
            zr = zhat.tolist()[:4]  # zhat_md, used in (17)
        self.zhat = np.dot(self.L, v)  # predictors (22)/(23), one tick (dot: less overhead)
        return self.layer.torque(view.q, view.dq, view.tau_ext, self._pd(zr))

    def state(self) -> np.ndarray:
        return np.concatenate([self.layer.z_d, self.zhat, self.layer.theta_hat])


def resolve_compensation(controller: Controller, symmetric: bool) -> Controller:
    """Resolve ``compensation="auto"`` of ``controller``'s predictive PD halves (if any).

    ``symmetric``: whether both directions of the channel carry the same delay with no loss
    and no jitter (:attr:`teleop_gym.channel.Channel.symmetric`), the one bit about the channel
    the halves get. ``"auto"`` becomes ``"measured"`` if so, ``"max"`` otherwise; a
    ``"measured"`` forced onto an asymmetric channel stays, with a ``UserWarning`` (once per
    controller and channel kind). Other halves are left alone. Returns ``controller``.
    """
    if not isinstance(controller, Controller):
        raise ValueError(f"controller must be a Controller, actual value: {controller!r}")
    warn = False
    for half in (controller.master, controller.slave):
        resolve = getattr(half, "resolve_compensation", None)  # wrappers forward it
        if resolve is not None:
            warn = resolve(symmetric) or warn
    if warn:
        warnings.warn(ASYMMETRIC_MEASURED_WARNING, UserWarning, stacklevel=3)
    return controller


class PDHalf(_CouplingHalf):
    """PD without prediction (Kawada et al. 2008): the received, delayed remote ``z_d``."""

    packet_fields = _Z_D
    state_fields = (*_Z_D, "q_rd1", "q_rd2", "dq_rd1", "dq_rd2", *_THETA_HAT)
    row_fields = (("remote_z", "REM", 4),)
    row_state = (("REM", 4),)

    def __init__(self, side: str, gains: Gains | None = None, theta_hat0=None, dt: float = DT):
        super().__init__(side, gains, theta_hat0, dt)

    def reset(self, handshake: Handshake) -> None:
        self._reset_layer(handshake)
        remote = self.remote_side
        self.remote_z = np.concatenate([handshake.q0(remote), handshake.dq0(remote)])

    def emit(self, view: SideView) -> np.ndarray:
        return self.layer.z_d

    def act(self, view: SideView, packet) -> np.ndarray:
        if packet is not None:
            self.remote_z = packet.payload
            self.last_age = view.t - packet.time
        return self.layer.torque(view.q, view.dq, view.tau_ext, self._pd(self.remote_z.tolist()))

    def state(self) -> np.ndarray:
        return np.concatenate([self.layer.z_d, self.remote_z, self.layer.theta_hat])


class WaveHalf(_CouplingHalf):
    """Wave variables / scattering (Niemeyer-Slotine) with position-drift correction.

    Wave impedance ``b`` (N m s/rad, diagonal). The master sends ``u_m = sqrt(2b) dq_md -
    v_m`` and applies ``tau_md = sqrt(2b) v_m - b dq_md``; the slave sends ``v_s =
    sqrt(2b) dq_sd - u_s`` and applies ``tau_sd = sqrt(2b) u_s - b dq_sd``. The received
    wave is scaled by ``sqrt(1 - T+)`` (Chopra et al. 2003) so the channel stays passive
    under a delay whose rate is bounded by ``T+``. Drift correction: ``K_w (q_rd - q_d)``
    with the received (delayed) remote desired position, as in Chopra et al. 2003.
    Packets carry ``[wave (2), q_d (2)]``. :attr:`energy_in` accumulates the energy this
    side put into the channel (J): the channel stores ``master.energy_in + slave.energy_in``.
    """

    packet_fields = ("wave1", "wave2", "q_d1", "q_d2")
    state_fields = (*_Z_D, "wave_in1", "wave_in2", "q_rd1", "q_rd2", *_THETA_HAT)
    # the incoming wave, the remote q_d, the outgoing wave and the port's energy
    row_fields = (("wave_in", "REM", 2), ("remote_q", "REM+2", 2), ("wave_out", "WOUT", 2),
                  ("energy_in", "ENERGY", 0))  # fmt: skip
    row_state = (("REM", 4),)

    def __init__(
        self,
        side: str,
        gains: Gains | None = None,
        theta_hat0=None,
        dt: float = DT,
        b=WAVE_DEFAULTS["b"],
        K_w=WAVE_DEFAULTS["K_w"],
        rate_max: float = 0.0,
    ) -> None:
        super().__init__(side, gains, theta_hat0, dt)
        b = checks.positive_vector("wave impedance b", b, 2, "N m s/rad")
        K_w = checks.nonnegative_vector("drift gain K_w", K_w, 2, "N m/rad")
        rate_max = checks.rate_bound("rate_max", rate_max)
        self.b = b
        self.sqrt2b = np.sqrt(2.0 * b)
        self.K_w = K_w
        self.scale = math.sqrt(1.0 - rate_max)

    def reset(self, handshake: Handshake) -> None:
        self._reset_layer(handshake)
        self.wave_in = np.zeros(2)
        self.remote_q = np.array(handshake.q0(self.remote_side), dtype=float)
        self.wave_out = np.zeros(2)
        self.energy_in = 0.0

    def emit(self, view: SideView) -> np.ndarray:
        self.wave_out = self.sqrt2b * self.layer.z_d[2:] - self.wave_in
        return np.concatenate([self.wave_out, self.layer.z_d[:2]])

    def act(self, view: SideView, packet) -> np.ndarray:
        if packet is not None:
            self.wave_in = self.scale * packet.payload[:2]
            self.remote_q = packet.payload[2:]
            self.last_age = view.t - packet.time
        # what this port put into the channel store this tick: (out^2 - in^2) / 2 (J/s)
        out, inn = self.wave_out, self.wave_in
        self.energy_in += 0.5 * self.dt * float(out @ out - inn @ inn)
        z_d = self.layer.z_d
        tau_c = self.sqrt2b * self.wave_in - self.b * z_d[2:] + self.K_w * (self.remote_q - z_d[:2])
        return self.layer.torque(view.q, view.dq, view.tau_ext, tau_c.tolist())

    def state(self) -> np.ndarray:
        return np.concatenate([self.layer.z_d, self.wave_in, self.remote_q, self.layer.theta_hat])

    def info(self) -> dict[str, float]:
        return {**super().info(), "wave_energy_in": self.energy_in}
