# The couplings: predictive PD (16)-(23), PD without prediction, wave variables; their halves.
"""Controller halves of the paper's predictive PD and of the classical baselines.

Every half wraps one :class:`~teleop_gym.control.impedance.ImpedanceLayer` and differs only
in the coupling torque ``tau_md`` / ``tau_sd`` it feeds it and in what it sends. The per-tick
arithmetic is the batched engine's (:mod:`teleop_gym.kernels.loop`, ``_emit`` and ``_act``),
run on the half's own rows (:class:`_CouplingHalf`); the classes check their parameters,
write them into the rows at reset and read their state from them.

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


_LOOP = None  # kernels.loop, once loaded (numba loads with it: when a half is built)


def _loop():
    global _LOOP
    if _LOOP is None:
        from ..kernels import loop

        _LOOP = loop
    return _LOOP


def side_state(half_type: type, side: np.ndarray) -> np.ndarray:
    """``half_type``'s :meth:`~Half.state` of side rows ``side`` (N, ``kernels.loop.SIDE_W``):
    ``z_d``, the slots its ``row_state`` names, ``theta_hat`` (the vector env's observations
    and each half's own state)."""
    L = _loop()
    out = [side[:, L.ZD : L.ZD + 4]]
    for slot, width in half_type.row_state:
        first, _, minus = slot.partition("-")
        at = getattr(L, first)
        cols = side[:, at : at + width]
        if minus:
            at = getattr(L, minus)
            cols = cols - side[:, at : at + width]
        out.append(cols)
    out.append(side[:, L.TH : L.TH + 3])
    return np.concatenate(out, axis=1)


def _slot(name: str, width: int = 0, doc: str = ""):
    """A property reading the half's side row at slot ``name`` (kernels.loop), ``width``
    floats (0: one float)."""

    base, _, plus = name.partition("+")

    def read(self):
        at = getattr(_loop(), base) + int(plus or 0)
        return np.array(self._side[at : at + width]) if width else float(self._side[at])

    return property(read, doc=doc or f"The side row's ``{name}`` slot (``kernels.loop``).")


class _CouplingHalf(Half):
    """Common plumbing: the half's kernel rows, its impedance layer in them, diagnostics.

    A built-in half is a face over :func:`teleop_gym.kernels.loop.emit_side` and
    :func:`~teleop_gym.kernels.loop.act_side`, the batched engine's own ``_emit`` and ``_act``:
    it keeps the engine's arrays of one env in two rows (``kernels.loop.HF_*``, ``HI_*``: its
    side's blocks, the held slots of the link it receives on, its parameters and history),
    writes its parameters and initial state there at reset, and reads its state from them.
    ``kind``: its ``kernels.loop`` controller kind; ``row_state``: the part of :meth:`state`
    between ``z_d`` and ``theta_hat`` in its side row (``(slot, width)``, or ``("A-B",
    width)`` for a difference of two slots), which the vector env reads as well.
    """

    kind = ""
    row_state: tuple[tuple[str, int], ...] = ()
    _hist_sides: tuple[int, ...] = ()  # the sides of the history rows it keeps

    def _hist_written(self, side: int) -> int:
        """How many leading rows of history ``side`` the reset writes (the rest is read only
        after a tick of the episode wrote it, so a row's older content is never seen)."""
        return 0

    def __init__(self, side: str, gains: Gains | None, theta_hat0, dt: float) -> None:
        super().__init__(side)
        self.gains = Gains() if gains is None else gains
        if theta_hat0 is None:
            raise ValueError("theta_hat0 (the controller's parameter estimate) is required")
        self.dt = checks.positive("dt", dt, "s")
        self.layer = ImpedanceLayer(side, self.gains, theta_hat0, self.dt)
        self._h = 0 if self.side == "master" else 1
        self._fr, self._bound = None, None
        self._rows(1)

    def _rows(self, length: int) -> None:
        """The rows for ``length`` ticks of history (new ones if the length changed, the
        impedance layer's state and parameters moved into them), the coupling's gains."""
        L = _loop()
        nf, ni = L.half_row_sizes(length)
        if self._fr is None or self._fr.size != nf:
            self._fr, self._ir = np.zeros(nf), np.zeros(ni, dtype=np.int64)
            self._ir[L.HI_PI + L.Q_HLEN] = length
            self._views()
        pf = self._pf
        pf[L.P_KP : L.P_KP + 4] = self.gains.Kp.ravel()
        pf[L.P_KD : L.P_KD + 4] = self.gains.Kd.ravel()
        self._pi[L.Q_KIND] = getattr(L, self.kind)
        self._pi[L.Q_MEASURED] = 1

    def _views(self) -> None:
        L = _loop()
        fr, ir, h = self._fr, self._ir, self._h
        self._pf, self._pi = fr[L.HF_PF : L.HF_PF + L.NPF], ir[L.HI_PI : L.HI_PI + L.NPI]
        self._held_stamp = L.I_LINK + (1 - h) * L.ILINK_W + L.HELD_STAMP
        w = L.HF_WORK + L.W_PAYLOAD * L.SCRATCH
        self._payload = fr[w : w + self.packet_size]
        self._tau = fr[L.F_TAU_REF + 2 * h : L.F_TAU_REF + 2 * h + 2]
        length = int(ir[L.HI_PI + L.Q_HLEN])
        self._hist = fr[L.HF_HIST :].reshape(2, length, L.H_W)
        self._rstamp = ir[L.HI_RSTAMP :].reshape(2, length)
        self._lmat = fr[L.HF_LMAT : L.HF_HIST].reshape(8, 28)
        self._arrived = np.zeros((2, 4, 2 + L.PAYLOAD))  # deliver()'s packets of a tick
        self._n_arrived = 0
        self._packet = False  # the packet last written into the held slots (False: none)
        self._state_rows(fr[: L.NF], ir[: L.NI])
        self._bound = None

    def _state_rows(self, f: np.ndarray, st: np.ndarray) -> None:
        """The views of the half's state: of its side's blocks and held packet in the float
        and int state rows ``f``, ``st`` (its own, or a compiled tick's, :meth:`_bind`)."""
        L = _loop()
        h = self._h
        b = L.F_SIDE + h * L.SIDE_W
        self._f, self._st = f, st
        self._side = f[b : b + L.SIDE_W]
        self._iside = st[L.I_SIDE + h * L.ISIDE_W : L.I_SIDE + (h + 1) * L.ISIDE_W]
        held = L.F_LINK + (1 - h) * L.LINK_W + L.HELD  # the link it receives on
        self._held = f[held : held + L.PAYLOAD]
        pb = L.P_SIDE + h * L.PSIDE_W
        self.layer._bind(self._side[L.ZD : L.TH + 3], self._pf[pb : pb + L.PSIDE_W])

    def _bind(self, F: np.ndarray, I: np.ndarray) -> None:  # noqa: E741 (the engine's names)
        """Read the state from row 0 of a compiled tick's arrays ``F``, ``I`` (its engine of
        one, just packed from this half's rows), which steps it from now on: ``state()``,
        ``info()`` and the attributes are live there. The next reset takes the half's own
        rows back."""
        self._state_rows(F[0], I[0])
        self._bound = (F, I)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        for name in ("_f", "_st", "_side", "_iside", "_pf", "_pi", "_held", "_payload", "_tau",
                     "_hist", "_rstamp", "_lmat", "_arrived", "_packet"):  # fmt: skip
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        # a copy or an unpickled half: the views (the layer's among them) of *its* rows, or of
        # the copied compiled tick's arrays (the same copies as the tick's, in one copy)
        self.__dict__.update(state)
        bound = self._bound
        self._views()
        if bound is not None:
            self._bind(*bound)

    def _reset_rows(self, handshake: Handshake, length: int = 1) -> None:
        """The rows cleared for an episode, the layer reset in them."""
        if abs(handshake.dt - self.dt) > 1e-12:
            raise ValueError(f"handshake dt {handshake.dt} differs from the half's dt {self.dt}")
        L = _loop()
        if self._bound is not None:  # the state back from a compiled tick's rows
            self._views()
        self._rows(length)
        self._fr[: L.NF] = 0.0
        self._ir[: L.NI] = 0
        self._rstamp[:] = -1
        self._iside[L.OWN_NEWEST] = self._iside[L.REC_NEWEST] = -1
        self._st[self._held_stamp] = -1
        self._side[L.AGE] = math.nan
        self._n_arrived = 0
        self._packet = False
        self.layer.reset(handshake.q0(self.side), handshake.dq0(self.side))

    def emit(self, view: SideView) -> np.ndarray:
        x1, x2 = view.tau_ext.tolist()
        _loop().emit_side(self._fr, self._ir, self._h, view.tick, self.dt, x1, x2)
        return self._payload.copy()

    def act(self, view: SideView, packet) -> np.ndarray:
        if packet is not self._packet:  # the newest packet into the held slots
            self._packet = packet
            if packet is None:
                self._st[self._held_stamp] = -1
            else:
                payload = packet.payload
                if not len(self.received_fields) <= len(payload) <= len(self._held):
                    raise ValueError(f"a packet of {len(payload)} values for a half that reads "
                                     f"{len(self.received_fields)} ({self.received_fields}): "
                                     f"{packet!r}")  # fmt: skip
                self._held[: len(payload)] = payload
                self._st[self._held_stamp] = packet.stamp
        (q1, q2), (w1, w2), (x1, x2) = view.q.tolist(), view.dq.tolist(), view.tau_ext.tolist()
        _loop().act_side(self._fr, self._ir, self._arrived, self._n_arrived, self._h, view.tick,
                         self.dt, q1, q2, w1, w2, x1, x2)  # fmt: skip
        self._n_arrived = 0
        return self._tau.copy()

    def state(self) -> np.ndarray:
        return side_state(type(self), self._side[None])[0]

    @property
    def stale_packets(self) -> int:
        """Packets (or predictor inputs) older than the history could hold, since reset."""
        return int(self._iside[_loop().STALE])

    last_age = _slot("AGE", 0, "Age (s) of the newest packet this half used (NaN before one).")

    def info(self) -> dict[str, float]:
        return {"stale_packets": float(self.stale_packets), "packet_age": self.last_age}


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
    kind = "PREDICTIVE"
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
        self._hist_sides = (self._h,)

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
        self._pi[_loop().Q_MEASURED] = int(self.measured)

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
        """Keep every packet that arrived this tick (stamp order), for ``"max"`` mode: they
        go to the kernel with the next :meth:`act`, which keeps them by stamp as the engine's
        receive does. ``"measured"`` mode uses only the newest packet, which ``act`` gets."""
        if self.measured:
            return
        B_STAMP, B_PAYLOAD = 1, 2  # kernels.channel_row's packet layout
        l, n = 1 - self._h, self._n_arrived
        arrived = self._arrived
        if n + len(packets) > arrived.shape[1]:
            grown = np.zeros((2, 2 * (n + len(packets)), arrived.shape[2]))
            grown[:, :n] = arrived[:, :n]
            arrived = self._arrived = grown
        for packet in packets:
            arrived[l, n, B_STAMP] = packet.stamp
            payload = packet.payload
            arrived[l, n, B_PAYLOAD : B_PAYLOAD + len(payload)] = payload
            n += 1
        self._n_arrived = n

    def reset(self, handshake: Handshake) -> None:
        if self._compensation == "auto":  # never resolved: the mode right for any channel
            self._use("max")
        L = _loop()
        self._reset_rows(handshake, handshake.history_ticks)
        z_m0 = np.concatenate([handshake.q0_master, handshake.dq0_master])
        z_s0 = np.concatenate([handshake.q0_slave, handshake.dq0_slave])
        side = self._side
        side[L.ZHAT : L.ZHAT + 8] = side[L.INIT_ZHAT : L.INIT_ZHAT + 8] = np.concatenate(
            [z_m0, z_s0]
        )
        own, remote = (z_m0, z_s0) if self.master else (z_s0, z_m0)
        side[L.INIT_OWN : L.INIT_OWN + 4] = own  # [z_d, tau_ext] before t = 0
        side[L.INIT_REC : L.INIT_REC + 4] = remote
        self._lmat[:] = self.L
        # "max" mode uses the packet sent T* ago; a whole number of ticks, never less than T*
        self._pi[L.Q_KMAX] = int(math.ceil(handshake.t_max / self.dt - 1e-9))
        self._use(self._compensation)

    @property
    def k_max(self) -> int:
        """Ticks ``"max"`` mode delays everything by: ``ceil(T* / dt)``."""
        return int(self._pi[_loop().Q_KMAX])

    zhat = _slot("ZHAT", 8, "The prediction ``[zhat_md; zhat_sd]`` (eqs 22, 23), this side's copy.")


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

    kind = "PD"
    packet_fields = _Z_D
    state_fields = (*_Z_D, "q_rd1", "q_rd2", "dq_rd1", "dq_rd2", *_THETA_HAT)
    row_state = (("REM", 4),)
    remote_z = _slot("REM", 4, "The newest received remote ``z_d``.")

    def __init__(self, side: str, gains: Gains | None = None, theta_hat0=None, dt: float = DT):
        super().__init__(side, gains, theta_hat0, dt)

    def reset(self, handshake: Handshake) -> None:
        self._reset_rows(handshake)
        remote, at = self.remote_side, _loop().REM
        self._side[at : at + 4] = np.concatenate([handshake.q0(remote), handshake.dq0(remote)])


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

    kind = "WAVE"
    packet_fields = ("wave1", "wave2", "q_d1", "q_d2")
    state_fields = (*_Z_D, "wave_in1", "wave_in2", "q_rd1", "q_rd2", *_THETA_HAT)
    row_state = (("REM", 4),)  # the incoming wave, the remote q_d
    wave_in = _slot("REM", 2, "The newest incoming wave, scaled by ``sqrt(1 - T+)``.")
    remote_q = _slot("REM+2", 2, "The newest received remote ``q_d`` (rad).")
    wave_out = _slot("WOUT", 2, "The outgoing wave of the latest emit.")
    energy_in = _slot("ENERGY", 0, "Energy this port has put into the channel (J).")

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
        L = _loop()
        self._reset_rows(handshake)
        pf = self._pf
        pf[L.P_WB : L.P_WB + 2], pf[L.P_WSQRT2B : L.P_WSQRT2B + 2] = self.b, self.sqrt2b
        pf[L.P_WKW : L.P_WKW + 2], pf[L.P_WSCALE] = self.K_w, self.scale
        self._side[L.REM + 2 : L.REM + 4] = handshake.q0(self.remote_side)

    def info(self) -> dict[str, float]:
        return {**super().info(), "wave_energy_in": self.energy_in}
