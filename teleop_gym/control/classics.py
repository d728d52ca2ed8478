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
from .base import Handshake
from .couplings import _THETA_HAT, _Z_D, PDHalf, _CouplingHalf, _loop, _slot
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

    kind = "PD_DAMPING"
    packet_fields = ("q_d1", "q_d2")
    state_fields = (*_Z_D, "q_rd1", "q_rd2", *_THETA_HAT)
    row_state = (("REM", 2),)
    remote_q = _slot("REM", 2, "The newest received remote ``q_d`` (rad).")

    def __init__(self, side: str, gains: Gains | None = None, theta_hat0=None, dt: float = DT,
                 damping=DEFAULT_DAMPING) -> None:  # fmt: skip
        super().__init__(side, gains, theta_hat0, dt)
        self.damping = checks.nonnegative_vector("damping D", damping, 2, "N m s/rad")

    def total_damping(self) -> np.ndarray:
        """``Bbar_i + D`` (N m s/rad, 2x2): the side's whole damping in the condition."""
        return self.gains.Bbar(self.side[0]) + np.diag(self.damping)

    def reset(self, handshake: Handshake) -> None:
        L = _loop()
        self._reset_rows(handshake)
        self._pf[L.P_DAMP : L.P_DAMP + 2] = self.damping
        self._side[L.REM : L.REM + 2] = handshake.q0(self.remote_side)


class TDPAHalf(PDHalf):
    """PD coupling with the time-domain passivity observer and controller (network form).

    Packets carry ``[q_d, dq_d, E_in]``: ``E_in`` (J) is the energy this side has put into
    the network so far, ``sum_k dt max(0, -tau_c . dq_d)``. The observer of this side is
    ``W = E_in,remote - E_out`` with the newest ``E_in`` received (monotone, so a lost or late
    packet only makes it more cautious) and ``E_out = sum_k dt max(0, tau_c . dq_d)`` what this
    side has taken out. Before a tick whose outflow would make ``W < 0`` the controller adds
    the damping ``-alpha dq_d`` that leaves exactly ``W = 0`` (:attr:`dissipated` counts it).
    """

    kind = "TDPA"
    packet_fields = (*_Z_D, "energy_in")
    state_fields = (*_Z_D, "q_rd1", "q_rd2", "dq_rd1", "dq_rd2", "observer", *_THETA_HAT)
    # the energies (J) sit in the predictor's slots; the observer W = E_in,remote - E_out
    row_state = (("REM", 4), ("T_ERX-T_EOUT", 1))
    energy_in = _slot("T_EIN", 0, "J put into the network by this side.")
    energy_out = _slot("T_EOUT", 0, "J taken out of it by this side.")
    remote_energy_in = _slot("T_ERX", 0, "The newest E_in of the other side received (J).")
    dissipated = _slot("T_DISS", 0, "J the passivity controller removed.")
    min_observer = _slot("T_MINW", 0, "The smallest W seen (J); >= 0 by construction.")

    def observer(self) -> float:
        """``W = E_in,remote - E_out`` (J), this side's passivity observer."""
        return self.remote_energy_in - self.energy_out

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

    kind = "SMITH"
    packet_fields = (*_Z_D, "tau_ext1", "tau_ext2", "used_stamp")
    remote_packet_fields = _Z_D

    def __init__(self, side: str = "slave", gains: Gains | None = None, theta_hat0=None,
                 dt: float = DT) -> None:  # fmt: skip
        if side != "slave":
            raise ValueError(f"SmithSlaveHalf is the slave's half, actual side: {side!r}")
        super().__init__(side, gains, theta_hat0, dt)

    @property
    def used_stamp(self) -> int:
        """The stamp of the master packet the latest act used (-1: none yet)."""
        return int(self._st[self._held_stamp])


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

    kind = "SMITH"
    packet_fields = _Z_D
    remote_packet_fields = SmithSlaveHalf.packet_fields
    state_fields = (*_Z_D, "qhat_sd1", "qhat_sd2", "dqhat_sd1", "dqhat_sd2", *_THETA_HAT)
    row_state = (("S_ZHAT", 4),)
    # its own z_md by tick and the model's in history side 0, A^m in side 1
    _hist_sides = (0, 1)
    zm = _slot("S_ZM", 4, "The model's slave state ``zm(k)``.")
    zhat = _slot("S_ZHAT", 4, "The predicted slave state ``zhat_sd``.")

    def _hist_written(self, side: int) -> int:
        # side 1: A^m for every m it holds; side 0: the model's state at tick 0 (row 0)
        return self._hist.shape[1] if side == 1 else 1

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

    def reset(self, handshake: Handshake) -> None:
        L = _loop()
        h = handshake.history_ticks
        self._reset_rows(handshake, h)
        powers = self._hist[1, :, :16].reshape(h, 4, 4)  # A^m for every horizon it can hold
        powers[0] = np.eye(4)
        for m in range(1, h):
            np.matmul(self.A, powers[m - 1], out=powers[m])
        z_m0 = np.concatenate([handshake.q0_master, handshake.dq0_master])
        z_s0 = np.concatenate([handshake.q0_slave, handshake.dq0_slave])
        self._hist[0, 0, L.H_ZHAT : L.H_ZHAT + 4] = z_s0  # the model at tick 0
        side = self._side
        side[L.INIT_OWN : L.INIT_OWN + 4] = z_m0
        side[L.S_ZM : L.S_ZM + 4] = side[L.S_ZHAT : L.S_ZHAT + 4] = z_s0
        self._pi[L.Q_KMAX] = int(math.ceil(handshake.t_max / self.dt - 1e-9))
        lmat = self._lmat
        lmat[:] = 0.0
        lmat[:4, :4], lmat[:4, 4:8], lmat[:4, 8:10] = self.A, self.B, self.G

    @property
    def delay_ticks(self) -> int:
        """The forward delay (ticks) the model runs at: the slave's newest report, or
        ``ceil(T* / dt)`` before one."""
        stamp, used = int(self._st[self._held_stamp]), self._held[6]
        return stamp - 1 - int(used) if stamp >= 0 and used >= 0 else int(self._pi[_loop().Q_KMAX])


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

    kind = "WAVE_INT"
    packet_fields = ("wave_integral1", "wave_integral2", "wave_energy")
    state_fields = (*_Z_D, "wave_in1", "wave_in2", "wave_debt1", "wave_debt2", *_THETA_HAT)
    # wave_in, then the debt: the wave received and not yet applied
    row_state = (("REM", 2), ("W_RX-W_APPLIED", 2))
    wave_in = _slot("REM", 2, "The wave applied at the latest act.")
    wave_out = _slot("WOUT", 2, "The outgoing wave of the latest emit.")
    sent_integral = _slot("W_SENT", 2, "``U``, the integral of the waves sent.")
    sent_energy = _slot("W_SENT_E", 0, "``E``, the energy of the waves sent (J).")
    rx_integral = _slot("W_RX", 2, "The newest ``U`` received.")
    rx_energy = _slot("W_RX_E", 0, "The newest ``E`` received (J).")
    applied_integral = _slot("W_APPLIED", 2, "The integral of the waves applied.")
    taken_energy = _slot("W_TAKEN", 0, "The energy of the waves applied (J).")
    energy_in = _slot("ENERGY", 0, "This port's net energy into the channel (J).")

    def __init__(self, side: str, gains: Gains | None = None, theta_hat0=None, dt: float = DT,
                 b=None) -> None:  # fmt: skip
        super().__init__(side, gains, theta_hat0, dt)
        if b is None:
            b = np.diag(self.gains.Bbar(self.side[0]))
        self.b = checks.positive_vector("wave impedance b", b, 2, "N m s/rad")
        self.sqrt2b = np.sqrt(2.0 * self.b)

    def reset(self, handshake: Handshake) -> None:
        L = _loop()
        self._reset_rows(handshake)
        self._pf[L.P_WB : L.P_WB + 2], self._pf[L.P_WSQRT2B : L.P_WSQRT2B + 2] = self.b, self.sqrt2b

    def info(self) -> dict[str, float]:
        return {**super().info(), "wave_energy_in": self.energy_in,
                "wave_energy_available": self.rx_energy - self.taken_energy}  # fmt: skip
