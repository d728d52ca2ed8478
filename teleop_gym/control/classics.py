# The literature's classical schemes beside the paper's: PD + damping, TDPA, a Smith predictor,
# matched wave variables with wave-integral transmission. Equations: docs/design.md section 16.
"""Classical delayed-teleoperation controllers, as halves on the same impedance layer.

Every half here wraps the side's :class:`~teleop_gym.control.impedance.ImpedanceLayer`, like
the paper's predictive PD: the scheme only decides the coupling torque ``tau_c`` that drives
the side's target dynamics ``Mbar ddq_d + Bbar dq_d = tau_c + sign tau_ext``, from the side's
own state and what has arrived. The *network port* of a side is ``(dq_d, tau_c)``: the power
``tau_c . dq_d`` flows out of the communication block (couplings and channel) into the side.

- :class:`PDDampingHalf`: P coupling on the delayed remote position plus local damping
  (Nuno, Basanez, Ortega and Spong 2009; Lee and Spong 2006). Position coordination is proved
  for time-varying delays ``T_i(t) <= T*_i`` under the gain condition
  ``4 B_m B_s > (T*_f^2 + T*_b^2) Kp^2`` per joint, ``B_i = Bbar_i + D_i`` the side's whole
  damping (:func:`pd_damping_condition`, checked when the controller is built).
- :class:`TDPAHalf`: PD coupling (as :class:`~teleop_gym.control.couplings.PDHalf`) made
  passive by the time-domain passivity approach in its network form for time-varying delay
  and loss (Ryu and Preusche 2007; Artigas et al. 2010): each side sends the energy it has put
  into the network; the observer ``W = E_in,remote(t - T) - E_out,local(t)`` must stay >= 0,
  and where a tick's outflow would make it negative the passivity controller adds the
  damping that dissipates exactly the excess.
- :class:`SmithMasterHalf` / :class:`SmithSlaveHalf`: a Smith predictor of the slave on the
  master. The slave is a PD follower of the delayed master; the master runs a model of the
  slave's target dynamics (known exactly: they are the impedance layer's ``Mbar, Bbar``) and
  of the environment (the last measured ``tau_env``, held), driven by the master's own
  history at the forward delay the slave reported, and corrects it with each delayed
  measurement ``z_sd(j)``: ``zhat(k) = zm(k) + A^(k-j) (z_sd(j) - zm(j))``.
- :class:`WaveIntegralHalf`: wave variables with the wave impedance matched to the
  termination (``b = Bbar``, no reflection at the target dynamics) and the transmission of
  wave integrals with an energy-limited reconstruction (Niemeyer and Slotine 2004): lost or
  late packets delay the wave but do not lose it, so the position it encodes does not drift,
  and the receiver never takes out more energy than the sender put in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import checks
from ..defaults import DT
from .base import Handshake, SideView
from .couplings import _THETA_HAT, _Z_D, PDHalf, _CouplingHalf, _History
from .gains import Gains
from .impedance import zoh

__all__ = [
    "GainCondition",
    "PDDampingHalf",
    "SmithMasterHalf",
    "SmithSlaveHalf",
    "TDPAHalf",
    "WaveIntegralHalf",
    "pd_damping_condition",
]

DEFAULT_DAMPING = (1.5, 0.5)  # N m s/rad: doubles the target damping Bbar of eq (40)


@dataclass(frozen=True)
class GainCondition:
    """The PD + damping condition ``4 B_m B_s > (T*_f^2 + T*_b^2) Kp^2``, per joint.

    ``ratio``: per joint, ``4 B_m B_s / ((T*_f^2 + T*_b^2) Kp^2)`` (> 1 where it holds; inf at
    zero delay). ``max_delay``: the largest equal bound ``T*_f = T*_b`` (s) for which it holds.
    """

    holds: bool
    ratio: tuple[float, float]
    max_delay: float
    delay_bounds: tuple[float, float]

    def __str__(self) -> str:
        state = "holds" if self.holds else "does NOT hold"
        return (
            f"PD + damping gain condition 4 B_m B_s > (T*_f^2 + T*_b^2) Kp^2 {state} for "
            f"T* = {self.delay_bounds} s: ratio per joint {tuple(round(r, 3) for r in self.ratio)}"
            f", holds up to T*_f = T*_b = {self.max_delay:.3f} s"
        )


def _diagonal(name: str, m: np.ndarray) -> np.ndarray:
    m = np.asarray(m, dtype=float)
    if m.shape != (2, 2) or m[0, 1] != 0 or m[1, 0] != 0:
        raise ValueError(f"{name} must be a diagonal 2x2 matrix for this condition, actual: {m!r}")
    return np.diag(m).copy()


def pd_damping_condition(Kp, B_m, B_s, delay_bounds: tuple[float, float]) -> GainCondition:
    """Nuno et al. (2009)'s condition for ``tau_i = Kp (q_j(t - T_j) - q_i) - B_i dq_i`` with
    ``T_j(t) <= T*_j``: ``4 B_m B_s > (T*_f^2 + T*_b^2) Kp^2`` per joint (diagonal gains)."""
    kp = _diagonal("Kp", Kp)
    b_m, b_s = _diagonal("B_m", B_m), _diagonal("B_s", B_s)
    if not isinstance(delay_bounds, (tuple, list)) or len(delay_bounds) != 2:
        raise ValueError(f"delay_bounds must be (T*_f, T*_b) in s, actual value: {delay_bounds!r}")
    t_f = checks.nonnegative("T*_f", delay_bounds[0], "s")
    t_b = checks.nonnegative("T*_b", delay_bounds[1], "s")
    lhs = 4.0 * b_m * b_s
    rhs = (t_f**2 + t_b**2) * kp**2
    ratio = tuple(float(a / b) if b > 0 else math.inf for a, b in zip(lhs, rhs, strict=True))
    max_delay = float(np.min(np.sqrt(lhs / 2.0) / kp))
    return GainCondition(all(r > 1.0 for r in ratio), ratio, max_delay, (t_f, t_b))


class PDDampingHalf(_CouplingHalf):
    """P coupling plus damping: ``tau_c = Kp (q_rd(t - T) - q_d) - D dq_d``.

    Packets carry the side's desired position ``q_d``. ``damping`` ``D`` (N m s/rad, diagonal)
    adds to the target dynamics' own ``Bbar``; the condition is checked by
    ``make_controller("pd_damping", delay_bounds=...)`` (:func:`pd_damping_condition`).
    """

    packet_fields = ("q_d1", "q_d2")
    state_fields = (*_Z_D, "q_rd1", "q_rd2", *_THETA_HAT)
    row_fields = (("remote_q", "REM", 2),)
    row_state = (("REM", 2),)

    def __init__(self, side: str, gains: Gains | None = None, theta_hat0=None, dt: float = DT,
                 damping=DEFAULT_DAMPING) -> None:  # fmt: skip
        super().__init__(side, gains, theta_hat0, dt)
        self.damping = checks.nonnegative_vector("damping D", damping, 2, "N m s/rad")
        self._damping = self.damping.tolist()

    def total_damping(self) -> np.ndarray:
        """``Bbar_i + D`` (N m s/rad, 2x2): the side's whole damping in the condition."""
        return self.gains.Bbar(self.side[0]) + np.diag(self.damping)

    def reset(self, handshake: Handshake) -> None:
        self._reset_layer(handshake)
        self.remote_q = np.array(handshake.q0(self.remote_side), dtype=float)

    def emit(self, view: SideView) -> np.ndarray:
        return self.layer.z_d[:2]

    def act(self, view: SideView, packet) -> np.ndarray:
        if packet is not None:
            self.remote_q = packet.payload
            self.last_age = view.t - packet.time
        qd1, qd2, vd1, vd2 = self.layer._zd.tolist()
        r1, r2 = self.remote_q.tolist()
        p11, p12, p21, p22 = self._Kp
        d1, d2 = self._damping
        e1, e2 = r1 - qd1, r2 - qd2
        tau_c = (p11 * e1 + p12 * e2 - d1 * vd1, p21 * e1 + p22 * e2 - d2 * vd2)
        return self.layer.torque(view.q, view.dq, view.tau_ext, tau_c)

    def state(self) -> np.ndarray:
        return np.concatenate([self.layer.z_d, self.remote_q, self.layer.theta_hat])


class TDPAHalf(PDHalf):
    """PD coupling with the time-domain passivity observer and controller (network form).

    Packets carry ``[q_d, dq_d, E_in]``: ``E_in`` (J) is the energy this side has put into
    the network so far, ``sum_k dt max(0, -tau_c . dq_d)``. The observer of this side is
    ``W = E_in,remote - E_out`` with the newest ``E_in`` received (monotone, so a lost or late
    packet only makes it more cautious) and ``E_out = sum_k dt max(0, tau_c . dq_d)`` what this
    side has taken out. Before a tick whose outflow would make ``W < 0`` the controller adds
    the damping ``-alpha dq_d`` that leaves exactly ``W = 0`` (:attr:`dissipated` counts it).
    """

    packet_fields = (*_Z_D, "energy_in")
    state_fields = (*_Z_D, "q_rd1", "q_rd2", "dq_rd1", "dq_rd2", "observer", *_THETA_HAT)
    # the energies (J) sit in the predictor's slots; the observer W = E_in,remote - E_out
    row_fields = (("remote_z", "REM", 4), ("energy_in", "T_EIN", 0), ("energy_out", "T_EOUT", 0),
                  ("remote_energy_in", "T_ERX", 0), ("dissipated", "T_DISS", 0),
                  ("min_observer", "T_MINW", 0))  # fmt: skip
    row_state = (("REM", 4), ("T_ERX-T_EOUT", 1))

    def reset(self, handshake: Handshake) -> None:
        super().reset(handshake)
        self.energy_in = 0.0  # J put into the network by this side
        self.energy_out = 0.0  # J taken out of it by this side
        self.remote_energy_in = 0.0  # newest E_in of the other side received
        self.dissipated = 0.0  # J the passivity controller removed
        self.min_observer = 0.0  # smallest W seen (J); >= 0 by construction

    def emit(self, view: SideView) -> np.ndarray:
        return np.concatenate((self.layer._zd, (self.energy_in,)))

    def act(self, view: SideView, packet) -> np.ndarray:
        if packet is not None:
            self.remote_z = packet.payload[:4]
            self.remote_energy_in = max(self.remote_energy_in, float(packet.payload[4]))
            self.last_age = view.t - packet.time
        c1, c2 = self._pd(self.remote_z.tolist())
        _, _, v1, v2 = self.layer._zd.tolist()
        flow = self.dt * (c1 * v1 + c2 * v2)  # J out of the network into this side, this tick
        if flow > 0.0:
            allowed = max(self.remote_energy_in - self.energy_out, 0.0)
            if flow > allowed:  # passivity controller: damp exactly the excess
                alpha = (flow - allowed) / (self.dt * (v1 * v1 + v2 * v2))
                c1, c2 = c1 - alpha * v1, c2 - alpha * v2
                self.dissipated += flow - allowed
                flow = allowed
            self.energy_out += flow
        else:
            self.energy_in -= flow
        self.min_observer = min(self.min_observer, self.remote_energy_in - self.energy_out)
        return self.layer.torque(view.q, view.dq, view.tau_ext, (c1, c2))

    def observer(self) -> float:
        """``W = E_in,remote - E_out`` (J), this side's passivity observer."""
        return self.remote_energy_in - self.energy_out

    def state(self) -> np.ndarray:
        return np.concatenate([super().state()[:8], (self.observer(),), self.layer.theta_hat])

    def info(self) -> dict[str, float]:
        return {**super().info(), "tdpa_observer": self.observer(),
                "tdpa_min_observer": self.min_observer, "tdpa_dissipated": self.dissipated,
                "tdpa_energy_in": self.energy_in, "tdpa_energy_out": self.energy_out}  # fmt: skip


class SmithSlaveHalf(PDHalf):
    """The slave of the Smith predictor: PD follower of the delayed master ``z_md``.

    Packets carry ``[z_sd, tau_env, i]``: the desired state and measured torque at the send
    tick and ``i``, the stamp of the master packet its previous tick used (-1: none yet), from
    which the master learns the forward delay.
    """

    packet_fields = (*_Z_D, "tau_ext1", "tau_ext2", "used_stamp")
    remote_packet_fields = _Z_D

    def __init__(self, side: str = "slave", gains: Gains | None = None, theta_hat0=None,
                 dt: float = DT) -> None:  # fmt: skip
        if side != "slave":
            raise ValueError(f"SmithSlaveHalf is the slave's half, actual side: {side!r}")
        super().__init__(side, gains, theta_hat0, dt)

    def reset(self, handshake: Handshake) -> None:
        super().reset(handshake)
        self.used_stamp = -1

    def emit(self, view: SideView) -> np.ndarray:
        return np.concatenate((self.layer._zd, view.tau_ext, (float(self.used_stamp),)))

    def act(self, view: SideView, packet) -> np.ndarray:
        if packet is not None:
            self.used_stamp = packet.stamp
        return super().act(view, packet)


class SmithMasterHalf(_CouplingHalf):
    """The master of the Smith predictor: couples to a corrected model of the slave.

    The model is the slave's target dynamics under its PD coupling, one tick exact (zero-order
    hold, as the slave's own layer): ``zm+ = A zm + B z_md(k - d) - G tau_env_hat`` with the
    forward delay ``d`` the slave's newest packet reports (``ceil(T* / dt)`` before one) and
    ``tau_env_hat`` the newest measured ``tau_env`` (the environment model: held, so static
    contact is exact and a new contact is learnt one round trip late). With a packet of stamp
    ``j``: ``zhat = zm(k) + A^(k-j) (z_sd(j) - zm(j))``; ``tau_md = Kp (qhat - q_md) + Kd (...)``.
    With a constant delay, no loss and a known environment the prediction is exact.
    """

    packet_fields = _Z_D
    remote_packet_fields = SmithSlaveHalf.packet_fields
    state_fields = (*_Z_D, "qhat_sd1", "qhat_sd2", "dqhat_sd1", "dqhat_sd2", *_THETA_HAT)
    row_fields = (("zm", "S_ZM", 4), ("zhat", "S_ZHAT", 4))
    row_state = (("S_ZHAT", 4),)

    def __init__(self, side: str = "master", gains: Gains | None = None, theta_hat0=None,
                 dt: float = DT) -> None:  # fmt: skip
        if side != "master":
            raise ValueError(f"SmithMasterHalf is the master's half, actual side: {side!r}")
        super().__init__(side, gains, theta_hat0, dt)
        phi, gam = zoh(self.gains.Mbar_s, self.gains.Bbar_s, self.dt)
        kk = np.hstack([self.gains.Kp, self.gains.Kd])
        self.A = phi - gam @ kk
        self.B = gam @ kk
        self.G = gam
        self._powers = np.eye(4)[None]

    def reset(self, handshake: Handshake) -> None:
        self._reset_layer(handshake)
        h = handshake.history_ticks
        if self._powers.shape[0] < h:  # A^m for every horizon the history can hold
            powers = np.empty((h, 4, 4))
            powers[0] = np.eye(4)
            for m in range(1, h):
                powers[m] = self.A @ powers[m - 1]
            self._powers = powers
        z_m0 = np.concatenate([handshake.q0_master, handshake.dq0_master])
        z_s0 = np.concatenate([handshake.q0_slave, handshake.dq0_slave])
        self.own = _History(h, z_m0)
        self.model = _History(h, z_s0)
        self.model.put(0, z_s0)
        self.zm = z_s0.copy()
        self.zhat = z_s0.copy()
        self.delay_ticks = int(math.ceil(handshake.t_max / self.dt - 1e-9))
        self.tau_env = np.zeros(2)
        self.received = None  # (stamp, z_sd) of the newest packet

    def emit(self, view: SideView) -> np.ndarray:
        payload = self.layer.z_d
        self.own.put(view.tick, payload)
        return payload

    def act(self, view: SideView, packet) -> np.ndarray:
        k = view.tick
        if packet is not None:
            p = packet.payload
            self.received = (packet.stamp, p[:4])
            self.tau_env = p[4:6]
            if p[6] >= 0:
                self.delay_ticks = packet.stamp - 1 - int(p[6])
            self.last_age = view.t - packet.time
        zhat = self.zm
        if self.received is not None:
            j, z_j = self.received
            if k - j < self.model.length and j >= self.model.oldest():
                zhat = zhat + self._powers[k - j] @ (z_j - self.model.get(j))
            else:
                self.stale_packets += 1
        self.zhat = zhat
        tau_c = self._pd(zhat.tolist())
        # the slave's tick k, as the model expects it: master stamp k - d, tau_env held
        d = self.delay_ticks
        if d >= self.own.length:  # an outage longer than the history: the oldest input kept
            d = self.own.length - 1
            self.stale_packets += 1
        u = self.own.get(k - d)
        self.zm = self.A @ self.zm + self.B @ u - self.G @ self.tau_env
        self.model.put(k + 1, self.zm)
        return self.layer.torque(view.q, view.dq, view.tau_ext, tau_c)

    def state(self) -> np.ndarray:
        return np.concatenate([self.layer.z_d, self.zhat, self.layer.theta_hat])


class WaveIntegralHalf(_CouplingHalf):
    """Wave variables with matched impedance and wave-integral transmission.

    Wave impedance ``b`` defaults to the side's ``Bbar`` diagonal (matched to the target
    dynamics' damping). The side sends its outgoing wave's integral ``U = sum dt w_out`` and
    energy ``E = sum dt w_out^2 / 2`` with ``w_out = sqrt(2b) dq_d - w_in`` (as
    :class:`~teleop_gym.control.couplings.WaveHalf`). The receiver applies ``w_in = (U_rx -
    U_applied) / dt``, the wave it has not yet applied, limited so that the energy it takes out,
    ``sum dt w_in^2 / 2``, never exceeds the ``E`` received (then scaled down, the rest kept for
    later ticks); ``tau_c = sqrt(2b) w_in - b dq_d``. Under a constant delay without loss this
    is the plain wave scheme; no ``sqrt(1 - T+)`` scaling is needed. Packets carry
    ``[U (2), E]``. :attr:`energy_in`: this port's net energy into the channel (J).
    """

    packet_fields = ("wave_integral1", "wave_integral2", "wave_energy")
    state_fields = (*_Z_D, "wave_in1", "wave_in2", "wave_debt1", "wave_debt2", *_THETA_HAT)
    # wave_in, then the integrals and energies in the predictor's slots; the debt: the wave
    # received and not yet applied
    row_fields = (("wave_in", "REM", 2), ("sent_integral", "W_SENT", 2),
                  ("sent_energy", "W_SENT_E", 0), ("rx_integral", "W_RX", 2),
                  ("rx_energy", "W_RX_E", 0), ("applied_integral", "W_APPLIED", 2),
                  ("taken_energy", "W_TAKEN", 0), ("energy_in", "ENERGY", 0))  # fmt: skip
    row_state = (("REM", 2), ("W_RX-W_APPLIED", 2))

    def __init__(self, side: str, gains: Gains | None = None, theta_hat0=None, dt: float = DT,
                 b=None) -> None:  # fmt: skip
        super().__init__(side, gains, theta_hat0, dt)
        if b is None:
            b = np.diag(self.gains.Bbar(self.side[0]))
        self.b = checks.positive_vector("wave impedance b", b, 2, "N m s/rad")
        self.sqrt2b = np.sqrt(2.0 * self.b)

    def reset(self, handshake: Handshake) -> None:
        self._reset_layer(handshake)
        self.sent_integral = np.zeros(2)
        self.sent_energy = 0.0
        self.rx_integral = np.zeros(2)
        self.rx_energy = 0.0
        self.applied_integral = np.zeros(2)
        self.taken_energy = 0.0
        self.wave_in = np.zeros(2)
        self.energy_in = 0.0

    def emit(self, view: SideView) -> np.ndarray:
        wave_out = self.sqrt2b * self.layer._zd[2:] - self.wave_in
        self.sent_integral = self.sent_integral + self.dt * wave_out
        self.sent_energy += 0.5 * self.dt * float(wave_out @ wave_out)
        self._wave_out = wave_out
        return np.concatenate((self.sent_integral, (self.sent_energy,)))

    def act(self, view: SideView, packet) -> np.ndarray:
        if packet is not None:
            p = packet.payload
            self.rx_integral = p[:2].copy()  # packets arrive in stamp order
            self.rx_energy = max(self.rx_energy, float(p[2]))
            self.last_age = view.t - packet.time
        wave = (self.rx_integral - self.applied_integral) / self.dt
        cost = 0.5 * self.dt * float(wave @ wave)
        available = self.rx_energy - self.taken_energy
        if cost > available and cost > 0.0:  # energy limiter: never take out more than sent
            wave = wave * math.sqrt(max(available, 0.0) / cost)
            cost = max(available, 0.0)
        self.taken_energy += cost
        self.applied_integral = self.applied_integral + self.dt * wave
        self.wave_in = wave
        self.energy_in += 0.5 * self.dt * float(self._wave_out @ self._wave_out) - cost
        z_d = self.layer._zd
        tau_c = self.sqrt2b * wave - self.b * z_d[2:]
        return self.layer.torque(view.q, view.dq, view.tau_ext, tau_c.tolist())

    def state(self) -> np.ndarray:
        debt = self.rx_integral - self.applied_integral
        return np.concatenate([self.layer.z_d, self.wave_in, debt, self.layer.theta_hat])

    def info(self) -> dict[str, float]:
        return {**super().info(), "wave_energy_in": self.energy_in,
                "wave_energy_available": self.rx_energy - self.taken_energy}  # fmt: skip
