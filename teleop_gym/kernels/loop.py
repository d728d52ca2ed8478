# The whole closed-loop tick of N teleoperators, compiled: operator, halves, channel, plant.
"""One tick of :class:`teleop_gym.system.TeleopSystem` for ``N`` environments, in numba.

The batched engine (:mod:`teleop_gym.batch`, docs/design.md section 15) keeps the state of
``N`` teleoperators in arrays and steps them here, ``prange`` over environments. A tick is the
system's order (its module docstring): the sides measure, the scripted operator (or the agent)
gives ``tau_op``, each half emits its packet, the two links carry them (delay profile, loss,
jitter, newest packet held), each half acts on its side's view and the newest packet, and the
plant steps (:func:`teleop_gym.kernels.plant.step_env`, the numpy plant's own kernel). The
impedance layer is :func:`teleop_gym.kernels.impedance.impedance_step`, the per-env halves'
own kernel, the operator's :func:`teleop_gym.kernels.operator.torque`, the operator
object's own, the links' :mod:`teleop_gym.kernels.channel`, the Link objects' own, and the
halves' :func:`_emit` and :func:`_act` the built-in Half objects' own (:func:`emit_side`,
:func:`act_side` on a half's rows).
Parameters and every random draw come from a per-env system that the engine builds and
resets in Python (:func:`teleop_gym.batch.pack`), so the engine parses no
configuration and draws no random number of its own: the loss and jitter variates are the
links' own generators' streams, copied into ring buffers between calls.

Indices: side ``h`` is 0 (master) or 1 (slave); link ``l`` is 0 (forward, sent by the master,
received by the slave) or 1 (backward), so link ``l`` is sent by side ``l`` and received by
side ``1 - l``. Controller kinds: :data:`PREDICTIVE`, :data:`PD`, :data:`WAVE`, and the
classics of control.classics: :data:`PD_DAMPING`, :data:`TDPA`, :data:`SMITH`,
:data:`WAVE_INT`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from . import channel as _ch
from . import channel_row as _cr
from . import impedance as _imp
from . import operator as _op
from .channel import ring as _ring
from .channel_row import DELAY_RANGE, DELAY_RATE, NO_VARIATES, OVERFLOW
from .impedance import impedance_step_trig
from .plant import SCRATCH, step_rows_trig, tip_trig
from .plant import tip_jacobian as _tip
from .plant import tip_jacobian_trig as _tip_trig

PREDICTIVE, PD, WAVE, PD_DAMPING, TDPA, SMITH, WAVE_INT = 0, 1, 2, 3, 4, 5, 6
ROLE_NONE, ROLE_RESIDUAL, ROLE_OPERATOR, ROLE_CONTROLLER = -1, 0, 1, 2
ROLE_OPERATOR_TASK = 3  # the operator's action is a hand force on the master tip (N)
# the side an agent acts on (role_side): the master, the slave, or both (two agents, an action
# row of 4: the master's pair, then the slave's, each by the same residual/controller rule)
SIDE_MASTER, SIDE_SLAVE, SIDE_BOTH = 0, 1, 2
TASK_NONE, TASK_REACH, TASK_PRESS = 0, 1, 2
# status of an environment: running, or why it stopped
RUNNING, UNSTABLE_STATE, UNSTABLE_TORQUE = 0, 1, 2  # and the links' (kernels.channel): a delay
# outside its range, a horizon that went back, a variate ring read empty, a full packet ring
assert (DELAY_RANGE, DELAY_RATE, NO_VARIATES, OVERFLOW) == (3, 4, 5, 6)
PAYLOAD = 7  # widest packet (the Smith predictor's slave: z_d, tau_ext, the stamp it used)
PRED = 6  # predictive PD's packet: z_d, tau_ext
# columns of a recorded tick (rec[e, i, :]), the runner's series
REC_COLUMNS = (
    "t", "q_m1", "q_m2", "dq_m1", "dq_m2", "q_s1", "q_s2", "dq_s1", "dq_s2",
    "tau_op1", "tau_op2", "tau_env1", "tau_env2", "tau_m1", "tau_m2", "tau_s1", "tau_s2",
    "z_md1", "z_md2", "z_md3", "z_md4", "z_sd1", "z_sd2", "z_sd3", "z_sd4",
    "zhat1", "zhat2", "zhat3", "zhat4", "zhat5", "zhat6", "zhat7", "zhat8",
    "age_m", "age_s", "delay_forward", "delay_backward",
)  # fmt: skip
N_REC = len(REC_COLUMNS)
# after the record, the per-env tick (tick_external) snapshots each half's own torque (4), the
# links' held stamps (2) and held payloads (2 x PAYLOAD): what its Tick hands out
SNAP_REF, SNAP_STAMP, SNAP_HELD = 0, 4, 6
N_SNAP = SNAP_HELD + 2 * PAYLOAD
# per-env accumulators of one agent step (acc[e, :])
ACC_COORD, ACC_FORCE, ACC_TASK, ACC_N, ACC_COORD_SQ, ACC_TICKS, ACC_STOP_M, ACC_STOP_S = range(8)
ACC_APPROACH = 8
N_ACC = 9
# rows of a tick's workspace (work[row, :SCRATCH]): the state at the tick's start (8), the
# measured tau_env (2), a packet being sent (PAYLOAD), the predictor's input (28), the remote
# reference (4), the plant's torques tau_m + tau_op, tau_s (4), the sines and cosines of
# the start's angles (TRIG_*)
W_X, W_TAU_ENV, W_PAYLOAD, W_V, W_ZR, W_TAU, W_TRIG, N_WORK = range(8)
# work[W_TRIG]: sin, cos of the master's q2; of the slave's q1, q2, q1 + q2 (its first and last
# pair only where the slave's tip is needed: a wall, a task or a wrench). The impedance layers,
# the plant, tau_env and the tasks' tip all read them: each is computed once a tick
TRIG_SM2, TRIG_CM2, TRIG_S1, TRIG_C1, TRIG_S2, TRIG_C2, TRIG_S12, TRIG_C12 = range(8)

# --- layouts of the per-env rows (each env is a row of every array) -----------------------
# F, float state (N, NF): the plant's q_m, dq_m, q_s, dq_s, the wall's wrench, two sides, two
# links, the tick's torques and the stop's time and value
F_S, F_WRENCH, F_SIDE = 0, 8, 11
ZD, TH, ZHAT, REM, WOUT, ENERGY, AGE, INIT_OWN, INIT_ZHAT, INIT_REC, SIDE_W = (
    0,
    4,
    7,
    15,
    19,
    21,
    22,
    23,
    29,
    37,
    43,
)  # within a side; REM: PD's remote z (4), or the
# wave's incoming wave (2) and remote q_d (2), or pd_damping's remote q_d (2)
# TDPA's energies (J) sit in the predictor's slots, which only PREDICTIVE uses: put in, taken
# out, the newest remote E_in received, dissipated by the passivity controller, smallest W
T_EIN, T_EOUT, T_ERX, T_DISS, T_MINW = ZHAT, ZHAT + 1, ZHAT + 2, ZHAT + 3, ZHAT + 4
# The Smith master: the model zm (4) and the prediction zhat (4) in the predictor's slots, its
# own z_md history in H_OWN and the model's in H_ZHAT; A^m (16) in the slave's history rows;
# the model's A, B, G in the predictor map's rows 0-3 (columns 0-3, 4-7, 8-9)
S_ZM, S_ZHAT = ZHAT, ZHAT + 4
# The matched wave: wave_in in REM, wave_out in WOUT, the port's energy in ENERGY, the rest in
# the predictor's slots: sent integral (2), sent energy, received integral (2), received
# energy, applied integral (2), and the energy taken out in INIT_OWN
W_SENT, W_SENT_E, W_RX, W_RX_E = ZHAT, ZHAT + 2, ZHAT + 3, ZHAT + 5
W_APPLIED, W_TAKEN = ZHAT + 6, INIT_OWN
F_LINK = F_SIDE + 2 * SIDE_W
# within a link: kernels.channel's float state (horizon, held payload (7), delay)
HORIZON, HELD, DELAY, LINK_W = _cr.LF_HORIZON, _cr.LF_HELD, _cr.LF_DELAY, _cr.LF_W
F_TAU_OP = F_LINK + 2 * LINK_W  # (2)
F_TAU_REF = F_TAU_OP + 2  # (2, 2): each half's own torque
F_TAU_OUT = F_TAU_REF + 4  # (2, 2): each side's torque after the agent's
F_STATUS_T = F_TAU_OUT + 4
F_STATUS_V = F_STATUS_T + 1
NF = F_STATUS_V + 1
# I, int state (N, NI): tick, status, per side newest own and received stamp and stale count,
# per link held stamp, counts, ring buffer, Gilbert state and variate counters, operator counts
I_K, I_STATUS, I_SIDE = 0, 1, 2
OWN_NEWEST, REC_NEWEST, STALE, ISIDE_W = 0, 1, 2, 3
I_LINK = I_SIDE + 2 * ISIDE_W
# within a link: kernels.channel's int state (LS_*)
HELD_STAMP, N_SENT, N_LOST, HEAD, LEN = _cr.LS_HELD_STAMP, _cr.LS_N_SENT, _cr.LS_N_LOST, 3, 4
BAD, UREAD, UWRITE, ILINK_W = _cr.LS_BAD, _cr.LS_UREAD, _cr.LS_UWRITE, _cr.LS_W
assert (HEAD, LEN) == (_cr.LS_HEAD, _cr.LS_LEN)
I_OP = I_LINK + 2 * ILINK_W  # the operator's state (kernels.operator's OST_* block)
NI = I_OP + _op.OST_W
# PF, float parameters (N, NPF)
P_THETA_M, P_THETA_S, P_WALL, P_GEOMETRY, P_CONTACT, P_SIDE = 0, 3, 6, 7, 13, 16
MINV, BBAR, GAIN, GAM, LAM, PHIG, SIGN, PSIDE_W = 0, 4, 8, 12, 21, 25, 49, 50
P_KP = P_SIDE + 2 * PSIDE_W  # (4)
P_KD = P_KP + 4  # (4)
P_WB = P_KD + 4  # (2)
P_WSQRT2B = P_WB + 2  # (2)
P_WKW = P_WSQRT2B + 2  # (2)
P_WSCALE = P_WKW + 2
P_DAMP = P_WB  # pd_damping's D (2) in the wave's b slots, which only WAVE uses
P_LINK = P_WSCALE + 1
# within a link: kernels.channel's float parameters (profile, bound, jitter, loss)
PROF, BOUND, JITTER, LOSS, PLINK_W = _cr.PL_PROF, _cr.PL_BOUND, _cr.PL_JITTER, _cr.PL_LOSS, _cr.PL_W
P_OP = P_LINK + 2 * PLINK_W  # the operator's parameters (kernels.operator's OPF_* block)
P_TARGET = P_OP + _op.OPF_W  # (2)
P_BOUND = P_TARGET + 2
P_MASTER_L = P_BOUND + 1  # (2) the master's link lengths (m), for a tip-force operator
NPF = P_MASTER_L + 2
# PI, int parameters (N, NPI)
Q_KIND, Q_MEASURED, Q_KMAX, Q_HLEN = 0, 1, 2, 3
Q_LINK = 4  # the links' int parameters (kernels.channel's QL_* block, each)
Q_OP = Q_LINK + 2 * _cr.QL_W  # the operator's int parameters (kernels.operator's OPI_* block)
Q_TASK = Q_OP + _op.OPI_W
Q_PROF_SAME = Q_TASK + 1  # 1: both links have one delay profile (computed once a tick)
NPI = Q_PROF_SAME + 1
# G, constants of the batch (NG,): joint stops, the off-stop bands, the contact threshold
G_LIMITS, G_BANDS, G_CONTACT, NG = 0, 4, 8, 9
# other arrays: hist (N, 2, H, 20): per side and tick the own payload (6), the prediction (8)
# and the received payload (6); rstamp (N, 2, H) the received stamps; buf (N, 2, B, 8) the
# links' packets in flight (arrival key, stamp, payload); ub (N, 2, 2, U) the loss and jitter
# variates; lmat (N, 8, 28) the predictor maps; noise (N, n, kernels.operator.NOISE_W) the
# operator's noise table; trace (N, 2, 3, n) trace delays (times, delays, slopes)
H_OWN, H_ZHAT, H_REC, H_W = 0, PAYLOAD, PAYLOAD + 8, 2 * PAYLOAD + 8
# a side's z_d, theta_hat and its parameters are kernels.impedance's rows, in place
assert (TH - ZD, MINV, BBAR, GAIN, GAM, LAM, PHIG, SIGN) == (
    _imp.TH,
    _imp.MINV,
    _imp.BBAR,
    _imp.GAIN,
    _imp.GAM,
    _imp.LAM,
    _imp.PHIG,
    _imp.SIGN,
)


@intrinsic
def _borrow(typingctx, arr):
    """``arr`` without its reference count: the same data, shape and strides, no meminfo.

    numba counts a reference (an atomic add, and an atomic subtract with a fence) for every
    array argument of a function it does not inline, on entry and on each exit; a tick calls
    some twenty functions with up to fourteen arrays each, and these counts once took about
    a third of the tick. On an array without meminfo the count is a null test.

    Only ever borrow a parameter of the enclosing function, or a row of one (``hist[e]``):
    the caller holds those over the whole call. A local array is freed right after its last
    use by name, which is the ``_borrow`` call itself, so its borrowed copy would write to
    memory malloc has handed back (:func:`_run_env` passes its private copies to
    :func:`_ticks` for that reason; ``tests/test_kernels.py`` checks the rule)."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        out = context.make_array(arr)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(out, name, getattr(src, name))
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        return out._getvalue()

    return arr(arr), codegen


@njit(cache=True, error_model="numpy", inline="always")
def _profile(pf, pi, trace, l, t):
    """The delay (s) of link ``l`` at receive time ``t`` (kernels.channel.delay of its row)."""
    return _ch.delay(pf, P_LINK + l * PLINK_W + PROF, pi, Q_LINK + l * _cr.QL_W, trace, l, t)


@njit(cache=True, error_model="numpy", inline="always")
def _row(kr, k, j, m):
    """The ring row ``j % m`` of tick ``j``, given ``kr = k % m`` of the tick ``k`` (a tick
    ``k - j`` ago, usually less than ``m``: no division)."""
    return _ring(kr - (k - j), m)


@njit(cache=True, error_model="numpy", inline="always")
def _send(f, st, pf, pi, buf, ub, l, k, dt, work):
    """Link ``l`` sends the packet in ``work[W_PAYLOAD]`` stamped ``k``: its loss model's
    draw and the send of kernels.channel on the link's blocks, then the payload into the slot
    the packet took."""
    so, po = I_LINK + l * ILINK_W, P_LINK + l * PLINK_W
    dropped = _ch.lost(st, so, pf, po, pi, Q_LINK + l * _cr.QL_W, ub, l, I_STATUS)
    slot = _ch.send(st, so, pf, po, buf, ub, l, k, dt, dropped, I_STATUS)
    if slot >= 0:
        for i in range(PAYLOAD):
            buf[l, slot, _cr.B_PAYLOAD + i] = work[W_PAYLOAD, i]


@njit(cache=True, error_model="numpy", inline="always")
def _receive(f, st, pf, pi, buf, hist, rstamp, l, k, kr, dt, delay):
    """Link ``l`` at tick ``k`` (``kr``: its history row) with its profile's ``delay`` (s) at
    ``t = k dt``: kernels.channel's receive on the link's blocks, then a receiving predictive
    half in ``"max"`` mode keeps each arrival by stamp (PredictivePDHalf.deliver)."""
    so = I_LINK + l * ILINK_W
    n = _ch.receive(f, F_LINK + l * LINK_W, st, so, pf, P_LINK + l * PLINK_W, buf, l, k * dt,
                    delay, I_STATUS, F_STATUS_V)  # fmt: skip
    _keep(st, pi, buf, hist, rstamp, l, st[so + HEAD] - n, n, k, kr)


@njit(cache=True, error_model="numpy", inline="always")
def _keep(st, pi, buf, hist, rstamp, l, first, n, k, kr):
    """A predictive half in ``"max"`` mode receiving on link ``l`` keeps each of the ``n``
    arrivals of tick ``k`` by stamp (its ``deliver``): the packets in ``buf[l]``'s ring slots
    ``first .. first + n - 1``, in stamp order."""
    if n == 0 or not (pi[Q_KIND] == PREDICTIVE and pi[Q_MEASURED] == 0):
        return
    h = 1 - l  # the receiving side
    length = pi[Q_HLEN]
    cap = buf.shape[1]
    newest = I_SIDE + h * ISIDE_W + REC_NEWEST
    for j in range(n):
        slot = _ring(first + j, cap)
        stamp = np.int64(buf[l, slot, _cr.B_STAMP])
        if stamp > st[newest]:
            r = _row(kr, k, stamp, length)
            for i in range(PAYLOAD):
                hist[h, r, H_REC + i] = buf[l, slot, _cr.B_PAYLOAD + i]
            rstamp[h, r] = stamp
            st[newest] = stamp


@njit(cache=True, error_model="numpy", inline="always")
def _emit(f, st, pf, pi, hist, h, k, kr, dt, x1, x2, work):
    """Side ``h``'s packet at tick ``k`` (each half's ``emit``; ``kr = k % pi[Q_HLEN]``, its
    history row; ``x1, x2`` its measured external torque) into ``work[W_PAYLOAD, :PAYLOAD]``."""
    b = F_SIDE + h * SIDE_W
    kind = pi[Q_KIND]
    for i in range(PAYLOAD):
        work[W_PAYLOAD, i] = 0.0
    if kind == PREDICTIVE:
        for i in range(4):
            work[W_PAYLOAD, i] = f[b + ZD + i]
        work[W_PAYLOAD, 4], work[W_PAYLOAD, 5] = x1, x2
        r = kr
        for i in range(PAYLOAD):
            hist[h, r, H_OWN + i] = work[W_PAYLOAD, i]
        for i in range(8):
            hist[h, r, H_ZHAT + i] = f[b + ZHAT + i]
        st[I_SIDE + h * ISIDE_W + OWN_NEWEST] = k
    elif kind == PD:
        for i in range(4):
            work[W_PAYLOAD, i] = f[b + ZD + i]
    elif kind == PD_DAMPING:  # q_d
        work[W_PAYLOAD, 0], work[W_PAYLOAD, 1] = f[b + ZD], f[b + ZD + 1]
    elif kind == TDPA:  # z_d, E_in
        for i in range(4):
            work[W_PAYLOAD, i] = f[b + ZD + i]
        work[W_PAYLOAD, 4] = f[b + T_EIN]
    elif kind == SMITH:
        r = kr
        for i in range(4):
            work[W_PAYLOAD, i] = f[b + ZD + i]
        if h == 0:  # the master keeps its own z_md by tick
            for i in range(4):
                hist[0, r, H_OWN + i] = work[W_PAYLOAD, i]
            st[I_SIDE + OWN_NEWEST] = k
        else:  # the slave: tau_env and the stamp of the master packet it used last tick
            work[W_PAYLOAD, 4], work[W_PAYLOAD, 5] = x1, x2
            work[W_PAYLOAD, 6] = float(st[I_LINK + HELD_STAMP])  # link 0 (forward) is its inbox
    elif kind == WAVE_INT:  # the wave integral and energy sent (WaveIntegralHalf.emit)
        o1 = pf[P_WSQRT2B] * f[b + ZD + 2] - f[b + REM]
        o2 = pf[P_WSQRT2B + 1] * f[b + ZD + 3] - f[b + REM + 1]
        f[b + WOUT], f[b + WOUT + 1] = o1, o2
        f[b + W_SENT] = f[b + W_SENT] + dt * o1
        f[b + W_SENT + 1] = f[b + W_SENT + 1] + dt * o2
        f[b + W_SENT_E] += 0.5 * dt * (o1 * o1 + o2 * o2)
        work[W_PAYLOAD, 0], work[W_PAYLOAD, 1], work[W_PAYLOAD, 2] = (
            f[b + W_SENT],
            f[b + W_SENT + 1],
            f[b + W_SENT_E],
        )
    else:  # WAVE: u_m = sqrt(2b) dq_md - v_m (and its mirror at the slave), then q_d
        for j in range(2):
            out = pf[P_WSQRT2B + j] * f[b + ZD + 2 + j] - f[b + REM + j]
            f[b + WOUT + j] = out
            work[W_PAYLOAD, j] = out
            work[W_PAYLOAD, 2 + j] = f[b + ZD + j]


@njit(cache=True, error_model="numpy", inline="always")
def _pd(pf, f, b, r0, r1, r2, r3):
    """``Kp (q_r - q_d) + Kd (dq_r - dq_d)``: the PD coupling of every scheme but the waves."""
    e1, e2 = r0 - f[b + ZD], r1 - f[b + ZD + 1]
    v1, v2 = r2 - f[b + ZD + 2], r3 - f[b + ZD + 3]
    p, d = P_KP, P_KD
    return (
        pf[p] * e1 + pf[p + 1] * e2 + pf[d] * v1 + pf[d + 1] * v2,
        pf[p + 2] * e1 + pf[p + 3] * e2 + pf[d + 2] * v1 + pf[d + 3] * v2,
    )


@njit(cache=True, error_model="numpy", inline="always")
def _act(f, st, pf, pi, hist, rstamp, lmat, h, k, kr, dt, q1, q2, dq1, dq2, x1, x2, cq, sq,
         work):  # fmt: skip
    """Side ``h``'s torque at tick ``k`` (``kr``: its history row) from its view (``q``,
    ``dq``, the measured external torque ``x``; ``cq, sq``: cos and sin of ``q2``) and the
    newest packet (each half's ``act``) into ``f[F_TAU_REF + 2 h]``
    (2); ``work[W_V]``, ``work[W_ZR]``: the predictor's input and the remote reference."""
    kind = pi[Q_KIND]
    l = 1 - h  # the link this side receives on
    stamp = st[I_LINK + l * ILINK_W + HELD_STAMP]
    held = F_LINK + l * LINK_W + HELD
    b = F_SIDE + h * SIDE_W
    ib = I_SIDE + h * ISIDE_W
    if kind == PREDICTIVE:
        length = pi[Q_HLEN]
        remote_row = -1  # -1: the initial value; -2: the held packet; else a history row
        if pi[Q_MEASURED]:
            j = -1
            if stamp >= 0:
                j = stamp
                remote_row = -2
        else:
            if stamp >= 0 and stamp > st[ib + REC_NEWEST]:  # a packet deliver did not keep
                r = _row(kr, k, stamp, length)
                for i in range(PAYLOAD):
                    hist[h, r, H_REC + i] = f[held + i]
                rstamp[h, r] = stamp
                st[ib + REC_NEWEST] = stamp
            j = k - pi[Q_KMAX]
            if j >= 0:
                found = False
                s = j
                sr = _row(kr, k, j, length)  # s % length
                while s > max(-1, j - length):
                    if rstamp[h, sr] == s:
                        remote_row = sr
                        found = True
                        break
                    s -= 1
                    sr = sr - 1 if sr > 0 else length - 1
                if not found:
                    st[ib + STALE] += 1
                    newest = st[ib + REC_NEWEST]
                    remote_row = -1 if newest < 0 else _row(kr, k, newest, length)
        newest_own = st[ib + OWN_NEWEST]
        if 0 <= j <= newest_own - length:  # older than the history
            st[ib + STALE] += 1
            j = max(0, newest_own - length + 1)
        f[b + AGE] = (k - j) * dt
        for i in range(8):
            work[W_V, i] = f[b + ZHAT + i]
        own_at = 8 if h == 0 else 14  # master: [zhat, own, remote, zhat(j)]
        rem_at = 14 if h == 0 else 8  # slave: [zhat, remote, own, zhat(j)]
        jr = _row(kr, k, j, length)
        for i in range(PRED):
            work[W_V, own_at + i] = f[b + INIT_OWN + i] if j < 0 else hist[h, jr, H_OWN + i]
            if remote_row == -1:
                work[W_V, rem_at + i] = f[b + INIT_REC + i]
            elif remote_row == -2:
                work[W_V, rem_at + i] = f[held + i]
            else:
                work[W_V, rem_at + i] = hist[h, remote_row, H_REC + i]
        for i in range(8):
            work[W_V, 20 + i] = f[b + INIT_ZHAT + i] if j < 0 else hist[h, jr, H_ZHAT + i]
        first = 4 if h == 0 else 0  # the predicted remote state used in (16)/(17)
        for i in range(4):
            work[W_ZR, i] = f[b + ZHAT + first + i]
        # the predictors (22)/(23), one tick: the eight rows' sums side by side, each in the
        # order c = 0..27 (the same bits as one row at a time), so that they are eight
        # independent chains of additions rather than one chain of 224
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
        for c in range(28):
            x = work[W_V, c]
            a0 += lmat[0, c] * x
            a1 += lmat[1, c] * x
            a2 += lmat[2, c] * x
            a3 += lmat[3, c] * x
            a4 += lmat[4, c] * x
            a5 += lmat[5, c] * x
            a6 += lmat[6, c] * x
            a7 += lmat[7, c] * x
        z = b + ZHAT
        f[z], f[z + 1], f[z + 2], f[z + 3] = a0, a1, a2, a3
        f[z + 4], f[z + 5], f[z + 6], f[z + 7] = a4, a5, a6, a7
        c1, c2 = _pd(pf, f, b, work[W_ZR, 0], work[W_ZR, 1], work[W_ZR, 2], work[W_ZR, 3])
    elif kind == PD:
        if stamp >= 0:
            for i in range(4):
                f[b + REM + i] = f[held + i]
            f[b + AGE] = k * dt - stamp * dt
        c1, c2 = _pd(pf, f, b, f[b + REM], f[b + REM + 1], f[b + REM + 2], f[b + REM + 3])
    elif kind == PD_DAMPING:  # Kp (q_rd - q_d) - D dq_d
        if stamp >= 0:
            f[b + REM], f[b + REM + 1] = f[held], f[held + 1]
            f[b + AGE] = k * dt - stamp * dt
        e1, e2 = f[b + REM] - f[b + ZD], f[b + REM + 1] - f[b + ZD + 1]
        c1 = pf[P_KP] * e1 + pf[P_KP + 1] * e2 - pf[P_DAMP] * f[b + ZD + 2]
        c2 = pf[P_KP + 2] * e1 + pf[P_KP + 3] * e2 - pf[P_DAMP + 1] * f[b + ZD + 3]
    elif kind == TDPA:  # PD, then the passivity observer and controller (TDPAHalf.act)
        if stamp >= 0:
            for i in range(4):
                f[b + REM + i] = f[held + i]
            f[b + T_ERX] = max(f[b + T_ERX], f[held + 4])
            f[b + AGE] = k * dt - stamp * dt
        c1, c2 = _pd(pf, f, b, f[b + REM], f[b + REM + 1], f[b + REM + 2], f[b + REM + 3])
        v1, v2 = f[b + ZD + 2], f[b + ZD + 3]
        flow = dt * (c1 * v1 + c2 * v2)
        if flow > 0.0:
            allowed = max(f[b + T_ERX] - f[b + T_EOUT], 0.0)
            if flow > allowed:
                alpha = (flow - allowed) / (dt * (v1 * v1 + v2 * v2))
                c1, c2 = c1 - alpha * v1, c2 - alpha * v2
                f[b + T_DISS] += flow - allowed
                flow = allowed
            f[b + T_EOUT] += flow
        else:
            f[b + T_EIN] -= flow
        f[b + T_MINW] = min(f[b + T_MINW], f[b + T_ERX] - f[b + T_EOUT])
    elif kind == SMITH and h == 1:  # the slave: PD on the held master z_md
        if stamp >= 0:
            for i in range(4):
                f[b + REM + i] = f[held + i]
            f[b + AGE] = k * dt - stamp * dt
        c1, c2 = _pd(pf, f, b, f[b + REM], f[b + REM + 1], f[b + REM + 2], f[b + REM + 3])
    elif kind == SMITH:  # the master (SmithMasterHalf.act)
        length = pi[Q_HLEN]
        d = pi[Q_KMAX]  # the forward delay (ticks) before the slave reports one
        for i in range(4):
            work[W_ZR, i] = f[b + S_ZM + i]
        if stamp >= 0:
            f[b + AGE] = k * dt - stamp * dt
            if f[held + 6] >= 0.0:
                d = stamp - 1 - np.int64(f[held + 6])
            m = k - stamp
            if m < length:
                jr = _row(kr, k, stamp, length)
                pr = m  # 0 <= m < length
                for r in range(4):
                    acc = 0.0
                    for c in range(4):
                        acc += hist[1, pr, 4 * r + c] * (f[held + c] - hist[0, jr, H_ZHAT + c])
                    work[W_ZR, r] = f[b + S_ZM + r] + acc
            else:
                st[ib + STALE] += 1
        for i in range(4):
            f[b + S_ZHAT + i] = work[W_ZR, i]
        c1, c2 = _pd(pf, f, b, work[W_ZR, 0], work[W_ZR, 1], work[W_ZR, 2], work[W_ZR, 3])
        # the slave's tick k as the model expects it: master stamp k - d, tau_env held
        if d >= length:  # an outage longer than the history: the oldest input kept
            d = length - 1
            st[ib + STALE] += 1
        u = k - d
        ur = _row(kr, k, u, length)
        t1 = f[held + 4] if stamp >= 0 else 0.0
        t2 = f[held + 5] if stamp >= 0 else 0.0
        for r in range(4):
            work[W_V, r] = f[b + INIT_OWN + r] if u < 0 else hist[0, ur, H_OWN + r]
        for r in range(4):
            a_z, b_u = 0.0, 0.0
            for c in range(4):
                a_z += lmat[r, c] * f[b + S_ZM + c]
                b_u += lmat[r, 4 + c] * work[W_V, c]
            work[W_V, 4 + r] = a_z + b_u - (lmat[r, 8] * t1 + lmat[r, 9] * t2)
        nr = _ring(kr + 1, length)
        for r in range(4):
            f[b + S_ZM + r] = work[W_V, 4 + r]
            hist[0, nr, H_ZHAT + r] = work[W_V, 4 + r]
    elif kind == WAVE_INT:  # WaveIntegralHalf.act
        if stamp >= 0:
            f[b + W_RX], f[b + W_RX + 1] = f[held], f[held + 1]
            f[b + W_RX_E] = max(f[b + W_RX_E], f[held + 2])
            f[b + AGE] = k * dt - stamp * dt
        w1 = (f[b + W_RX] - f[b + W_APPLIED]) / dt
        w2 = (f[b + W_RX + 1] - f[b + W_APPLIED + 1]) / dt
        cost = 0.5 * dt * (w1 * w1 + w2 * w2)
        available = f[b + W_RX_E] - f[b + W_TAKEN]
        if cost > available and cost > 0.0:
            scale = math.sqrt(max(available, 0.0) / cost)
            w1, w2 = w1 * scale, w2 * scale
            cost = max(available, 0.0)
        f[b + W_TAKEN] += cost
        f[b + W_APPLIED] = f[b + W_APPLIED] + dt * w1
        f[b + W_APPLIED + 1] = f[b + W_APPLIED + 1] + dt * w2
        f[b + REM], f[b + REM + 1] = w1, w2
        o1, o2 = f[b + WOUT], f[b + WOUT + 1]
        f[b + ENERGY] += 0.5 * dt * (o1 * o1 + o2 * o2) - cost
        c1 = pf[P_WSQRT2B] * w1 - pf[P_WB] * f[b + ZD + 2]
        c2 = pf[P_WSQRT2B + 1] * w2 - pf[P_WB + 1] * f[b + ZD + 3]
    else:  # WAVE
        w = b + REM  # incoming wave (2), remote q_d (2)
        if stamp >= 0:
            for j in range(2):
                f[w + j] = pf[P_WSCALE] * f[held + j]
                f[w + 2 + j] = f[held + 2 + j]
            f[b + AGE] = k * dt - stamp * dt
        o1, o2, i1, i2 = f[b + WOUT], f[b + WOUT + 1], f[w], f[w + 1]
        f[b + ENERGY] += 0.5 * dt * ((o1 * o1 + o2 * o2) - (i1 * i1 + i2 * i2))
        c1 = (pf[P_WSQRT2B] * i1 - pf[P_WB] * f[b + ZD + 2]
              + pf[P_WKW] * (f[w + 2] - f[b + ZD]))  # fmt: skip
        c2 = (pf[P_WSQRT2B + 1] * i2 - pf[P_WB + 1] * f[b + ZD + 3]
              + pf[P_WKW + 1] * (f[w + 3] - f[b + ZD + 1]))  # fmt: skip
    pb = P_SIDE + h * PSIDE_W
    # the side's state (z_d, theta_hat) and parameters in kernels.impedance's layouts
    impedance_step_trig(f, b + ZD, pf, pb, q1, q2, dq1, dq2, x1, x2, c1, c2, cq, sq, f,
                        F_TAU_REF + 2 * h)  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def _tau_env(pf, q1, q2, f1, f2, moment):
    """``J_s(q_s)^T F_env`` minus the friction moment (AnalyticPlant.tau_env)."""
    s1, c1, s12, c12 = tip_trig(q1, q2)
    return _tau_env_trig(pf, s1, c1, s12, c12, f1, f2, moment)


@njit(cache=True, error_model="numpy", inline="always")
def _tau_env_trig(pf, s1, c1, s12, c12, f1, f2, moment):
    """:func:`_tau_env` from the sines and cosines of ``q1`` and ``q1 + q2``."""
    if f1 == 0.0 and f2 == 0.0:
        return 0.0, 0.0
    _, _, j11, j12, j21, j22 = _tip_trig(pf[P_GEOMETRY], pf[P_GEOMETRY + 1], s1, c1, s12, c12)
    return (j11 * -f1 + j21 * -f2) - moment, (j12 * -f1 + j22 * -f2) - moment


@njit(cache=True, error_model="numpy")
def _tick(f, st, pf, pi, g, hist, rstamp, buf, ub, lmat, noise, trace, dt, action, role,
          role_side, accumulate, acc, recording, rec, i_rec, work, scratch):  # fmt: skip
    """One tick of one env in the system's order; False once the env has stopped."""
    if not _control(f, st, pf, pi, hist, rstamp, buf, ub, lmat, noise, trace, dt, action, role,
                    role_side, recording, rec, i_rec, work):  # fmt: skip
        return False
    t, p, ge, c, tr = W_TAU, P_THETA_M, P_GEOMETRY, P_CONTACT, W_TRIG
    step_rows_trig(f, F_S, f, F_WRENCH, work[t, 0], work[t, 1], work[t, 2], work[t, 3], pf[p],
                   pf[p + 1], pf[p + 2], pf[p + 3], pf[p + 4], pf[p + 5], g[G_LIMITS],
                   g[G_LIMITS + 1], g[G_LIMITS + 2], g[G_LIMITS + 3], dt, pf[P_WALL] != 0.0,
                   pf[ge], pf[ge + 1], pf[ge + 2], pf[ge + 3], pf[ge + 4], pf[ge + 5], pf[c],
                   pf[c + 1], pf[c + 2], work[tr, TRIG_SM2], work[tr, TRIG_CM2], work[tr, TRIG_S1],
                   work[tr, TRIG_C1], work[tr, TRIG_S2], work[tr, TRIG_C2], work[tr, TRIG_S12],
                   work[tr, TRIG_C12], scratch)  # fmt: skip
    return _account(f, st, pf, pi, g, dt, accumulate, acc, recording, rec, i_rec, work, True)


@njit(cache=True, error_model="numpy")
def _control(f, st, pf, pi, hist, rstamp, buf, ub, lmat, noise, trace, dt, action, role,
             role_side, recording, rec, i_rec, work):  # fmt: skip
    """A tick up to the plant: measure (the state and wall wrench in ``f``), operator, emit,
    channel, act; the plant's torques ``tau_m + tau_op, tau_s`` into ``work[W_TAU, 0:4]``.
    False once the env has stopped (a channel error or a non-finite torque). Every array is
    indexed by scalars, none sliced: a view counts a reference (an atomic operation) each
    time it is made, and the views of a tick once cost about a third of it."""
    k = st[I_K]
    t = k * dt
    kr = k % pi[Q_HLEN]  # the tick's row of the histories, once (_row gives the others)
    for i in range(8):  # q_m, dq_m, q_s, dq_s at the start of the tick
        work[W_X, i] = f[F_S + i]
    qm1, qm2, wm1, wm2 = f[F_S], f[F_S + 1], f[F_S + 2], f[F_S + 3]
    qs1, qs2, ws1, ws2 = f[F_S + 4], f[F_S + 5], f[F_S + 6], f[F_S + 7]
    w, tr = F_WRENCH, W_TRIG
    # the angles' sines and cosines, once (work[W_TRIG]): the slave's q1 and q1 + q2 where its
    # tip is needed (the plant's wall, tau_env of a wrench, the tasks' rewards)
    work[tr, TRIG_SM2], work[tr, TRIG_CM2] = math.sin(qm2), math.cos(qm2)
    work[tr, TRIG_S2], work[tr, TRIG_C2] = math.sin(qs2), math.cos(qs2)
    if pf[P_WALL] != 0.0 or pi[Q_TASK] != TASK_NONE or f[w] != 0.0 or f[w + 1] != 0.0:
        s1, c1, s12, c12 = tip_trig(qs1, qs2)
        work[tr, TRIG_S1], work[tr, TRIG_C1] = s1, c1
        work[tr, TRIG_S12], work[tr, TRIG_C12] = s12, c12
    else:
        for i in range(TRIG_S1, TRIG_C1 + 1):
            work[tr, i] = 0.0
        work[tr, TRIG_S12], work[tr, TRIG_C12] = 0.0, 0.0
    e1, e2 = _tau_env_trig(pf, work[tr, TRIG_S1], work[tr, TRIG_C1], work[tr, TRIG_S12],
                           work[tr, TRIG_C12], f[w], f[w + 1], f[w + 2])  # fmt: skip
    work[W_TAU_ENV, 0], work[W_TAU_ENV, 1] = e1, e2
    if role == ROLE_OPERATOR:
        o1, o2 = action[0], action[1]
    elif role == ROLE_OPERATOR_TASK:  # tau_op = J_m(q_m)^T F (TeleopSystem._tip_force_torque)
        _, _, j11, j12, j21, j22 = _tip(pf[P_MASTER_L], pf[P_MASTER_L + 1], qm1, qm2)
        f1, f2 = action[0], action[1]
        o1, o2 = j11 * f1 + j21 * f2, j12 * f1 + j22 * f2
    elif pi[Q_OP + _op.OPI_ON]:
        o1, o2 = _op.torque(st, I_OP, pf, P_OP, pi, Q_OP, noise, t, k, dt, qm1, qm2, wm1, wm2,
                            0.0, 0.0, 0.0, 0.0)  # fmt: skip
    else:
        o1, o2 = 0.0, 0.0
    f[F_TAU_OP], f[F_TAU_OP + 1] = o1, o2
    if recording:  # the desired states and the master's prediction at the start of the tick
        for i in range(4):
            rec[i_rec, 17 + i] = f[F_SIDE + ZD + i]
            rec[i_rec, 21 + i] = f[F_SIDE + SIDE_W + ZD + i]
        for i in range(8):
            rec[i_rec, 25 + i] = f[F_SIDE + ZHAT + i]
    # each side in turn through one inlined copy of emit and send, then of act below: two
    # copies (side 0, side 1) doubled the tick's compile time for nothing measurable at run time
    for h in range(2):
        x1, x2 = (o1, o2) if h == 0 else (e1, e2)
        _emit(f, st, pf, pi, hist, h, k, kr, dt, x1, x2, work)
        _send(f, st, pf, pi, buf, ub, h, k, dt, work)
    delay = 0.0
    for l in range(2):  # each link in turn (one copy of receive); one T(t) if the same profile
        if l == 0 or not pi[Q_PROF_SAME]:
            delay = _profile(pf, pi, trace, l, t)
        _receive(f, st, pf, pi, buf, hist, rstamp, l, k, kr, dt, delay)
    if st[I_STATUS] != RUNNING:
        f[F_STATUS_T] = t
        return False
    for h in range(2):
        if h == 0:
            a1, a2, v1, v2, x1, x2 = qm1, qm2, wm1, wm2, o1, o2
            cq, sq = work[tr, TRIG_CM2], work[tr, TRIG_SM2]
        else:
            a1, a2, v1, v2, x1, x2 = qs1, qs2, ws1, ws2, e1, e2
            cq, sq = work[tr, TRIG_C2], work[tr, TRIG_S2]
        _act(f, st, pf, pi, hist, rstamp, lmat, h, k, kr, dt, a1, a2, v1, v2, x1, x2, cq, sq,
             work)  # fmt: skip
    out = F_TAU_OUT  # tau_m, tau_s after the agent's torque
    for i in range(4):
        f[out + i] = f[F_TAU_REF + i]
    if role == ROLE_RESIDUAL or role == ROLE_CONTROLLER:
        if role_side == SIDE_BOTH:  # two agents: action[0:2] the master's, [2:4] the slave's
            for i in range(4):
                f[out + i] = action[i] + (f[out + i] if role == ROLE_RESIDUAL else 0.0)
        else:
            o = out + 2 * role_side
            for i in range(2):
                f[o + i] = action[i] + (f[o + i] if role == ROLE_RESIDUAL else 0.0)
    t0, t1 = f[out] + o1, f[out + 1] + o2
    t2, t3 = f[out + 2], f[out + 3]
    work[W_TAU, 0], work[W_TAU, 1], work[W_TAU, 2], work[W_TAU, 3] = t0, t1, t2, t3
    if not (math.isfinite(t0) and math.isfinite(t1) and math.isfinite(t2)
            and math.isfinite(t3)):  # fmt: skip
        st[I_STATUS] = UNSTABLE_TORQUE
        f[F_STATUS_T] = t
        return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _account(f, st, pf, pi, g, dt, accumulate, acc, recording, rec, i_rec, work, stepped):
    """The rest of a tick once its torques are known: the tick count, the record, the bound on
    ``|X|`` and the env's reward sums (its one implementation: the single env's and the vector
    env's), all of the state at the tick's start (``work[W_X]``, ``work[W_TAU_ENV]`` from
    :func:`_control`); only the press task's force is the plant's after its step. With
    ``stepped`` False (a plant that steps outside, :func:`tick_external`) the two force terms
    are the caller's: the press task's is that plant's own, and the force error's
    ``math.hypot`` is CPython's on the single env's per-tick path, which the libm hypot here
    can differ from in the last bit."""
    k = st[I_K]
    t = k * dt
    x = W_X
    qm1, qm2, wm1, wm2 = work[x, 0], work[x, 1], work[x, 2], work[x, 3]
    qs1, qs2, ws1, ws2 = work[x, 4], work[x, 5], work[x, 6], work[x, 7]
    e1, e2 = work[W_TAU_ENV, 0], work[W_TAU_ENV, 1]
    o1, o2 = f[F_TAU_OP], f[F_TAU_OP + 1]
    st[I_K] = k + 1
    # the tick's |X|^2 (eq 31) from the state at its start, as the runner and the env
    d1, d2 = qm1 - qs1, qm2 - qs2
    e_sq = d1 * d1 + d2 * d2
    norm_sq = e_sq + wm1 * wm1 + wm2 * wm2 + ws1 * ws1 + ws2 * ws2
    if recording:
        rec[i_rec, 0] = t
        for i in range(8):
            rec[i_rec, 1 + i] = work[x, i]
        rec[i_rec, 9], rec[i_rec, 10] = o1, o2
        rec[i_rec, 11], rec[i_rec, 12] = e1, e2
        for i in range(4):
            rec[i_rec, 13 + i] = f[F_TAU_OUT + i]
        st_m = st[I_LINK + ILINK_W + HELD_STAMP]  # the master receives on the backward link
        st_s = st[I_LINK + HELD_STAMP]
        rec[i_rec, 33] = t - st_m * dt if st_m >= 0 else math.nan
        rec[i_rec, 34] = t - st_s * dt if st_s >= 0 else math.nan
        rec[i_rec, 35], rec[i_rec, 36] = f[F_LINK + DELAY], f[F_LINK + LINK_W + DELAY]
    bound = pf[P_BOUND]
    if not (math.isfinite(norm_sq) and norm_sq < bound * bound):
        if accumulate:  # the env counts the tick that crossed the bound, with no terms
            acc[ACC_N] += 1.0
        st[I_STATUS] = UNSTABLE_STATE
        f[F_STATUS_T] = t
        f[F_STATUS_V] = norm_sq
        return False
    if accumulate:  # the env's reward terms, summed in its order (env.PredPDTeleopEnv.step)
        b = G_BANDS
        if not (g[b] < qm1 < g[b + 1] and g[b + 2] < qm2 < g[b + 3]):
            acc[ACC_STOP_M] += 1.0
        if not (g[b] < qs1 < g[b + 1] and g[b + 2] < qs2 < g[b + 3]):
            acc[ACC_STOP_S] += 1.0
        acc[ACC_COORD] += math.sqrt(e_sq)
        acc[ACC_COORD_SQ] += e_sq
        acc[ACC_TICKS] += 1.0
        acc[ACC_N] += 1.0
        if stepped and pf[P_WALL] != 0.0 and max(abs(e1), abs(e2)) > g[G_CONTACT]:
            acc[ACC_FORCE] += math.hypot(o1 - e1, o2 - e2)
        task = pi[Q_TASK]
        ge, tr = P_GEOMETRY, W_TRIG
        if task == TASK_REACH:
            px, py, _, _, _, _ = _tip_trig(pf[ge], pf[ge + 1], work[tr, TRIG_S1],
                                           work[tr, TRIG_C1], work[tr, TRIG_S12],
                                           work[tr, TRIG_C12])  # fmt: skip
            r1, r2 = px - pf[P_TARGET], py - pf[P_TARGET + 1]
            acc[ACC_TASK] += math.sqrt(r1 * r1 + r2 * r2)
        elif task == TASK_PRESS:
            if stepped:
                fx, fy = f[F_WRENCH], f[F_WRENCH + 1]
                acc[ACC_TASK] += abs(math.sqrt(fx * fx + fy * fy) - pf[P_TARGET]) / pf[P_TARGET]
            # the gap of the tip's sphere to the wall face (tasks.PressTask.approach)
            px, py, _, _, _, _ = _tip_trig(pf[ge], pf[ge + 1], work[tr, TRIG_S1],
                                           work[tr, TRIG_C1], work[tr, TRIG_S12],
                                           work[tr, TRIG_C12])  # fmt: skip
            gap = pf[ge + 4] - pf[ge + 5] - (pf[ge + 2] * px + pf[ge + 3] * py)
            if gap > 0.0:
                acc[ACC_APPROACH] += gap
    return True


@njit(cache=True, parallel=True, error_model="numpy")
def run(F, I, PF, PI, G, hist, rstamp, buf, ub, lmat, noise, trace, n_ticks, dt, actions,
        role, role_side, active, accumulate, acc, record, rec, rec_at):  # fmt: skip
    """Advance every env with ``active[e]`` by up to ``n_ticks`` ticks, ``prange`` over envs.

    ``actions`` (N, 2): the agent's torque (N m; ROLE_OPERATOR_TASK: a tip force, N), held
    over the ticks; ``role``: a ROLE_* code, ``role_side``: 0 master, 1 slave, or
    :data:`SIDE_BOTH` (ROLE_RESIDUAL or ROLE_CONTROLLER on both halves, ``actions`` (N, 4):
    the master's pair, then the slave's); ``acc`` (N,
    N_ACC): the env's reward sums, added to if ``accumulate``; ``rec`` (N, >= rec_at +
    n_ticks, N_REC): every tick's signals from row ``rec_at`` on, if ``record`` (else any
    (N, 1, N_REC)). An env stops at the tick that ends it (``I[e, I_STATUS]``); its ticks
    played are ``I[e, I_K]``.
    """
    for e in prange(F.shape[0]):
        if not active[e] or I[e, I_STATUS] != RUNNING:
            continue
        # e as int64, the type the single env's kernel call passes: one _run_env, not two
        _run_env(F, I, PF, PI, G, hist, rstamp, buf, ub, lmat, noise, trace, n_ticks, dt,
                 actions, role, role_side, accumulate, acc, record, rec, rec_at,
                 np.int64(e))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _run_env(F, I, PF, PI, G, hist, rstamp, buf, ub, lmat, noise, trace, n_ticks, dt, actions,
             role, role_side, accumulate, acc, record, rec, rec_at, e):  # fmt: skip
    """Env ``e``'s ticks of :func:`run`, compiled on their own: the body of a ``prange`` loop
    is lowered as a parallel region, where the tick ran about 3x slower than in a plain
    function (4.3 against 2.4 us a tick, one thread)."""
    work = np.empty((N_WORK, SCRATCH))
    scratch = np.empty(SCRATCH)  # the plant's
    # the env's rows as private copies: views of the shared arrays inside the tick would
    # count references on one shared counter from every thread
    f, st, pf, pi, a = F[e].copy(), I[e].copy(), PF[e].copy(), PI[e].copy(), acc[e].copy()
    g, action = G.copy(), actions[e].copy()
    # passed as arguments, so this frame holds every one of them until _ticks returns: a
    # local borrowed here would be freed after its last use (numba drops a variable's
    # reference there, and the tick writes to memory malloc has handed back)
    _ticks(f, st, pf, pi, g, hist[e], rstamp[e], buf[e], ub[e], lmat[e], noise[e], trace[e],
           n_ticks, dt, action, role, role_side, accumulate, a, record, rec[e], rec_at, work,
           scratch)  # fmt: skip
    F[e] = f
    I[e] = st
    acc[e] = a


@njit(cache=True, error_model="numpy")
def _ticks(f, st, pf, pi, g, hist, rstamp, buf, ub, lmat, noise, trace, n_ticks, dt, action,
           role, role_side, accumulate, acc, record, rec, rec_at, work, scratch):  # fmt: skip
    """Up to ``n_ticks`` ticks of one env (its rows), every array borrowed (:func:`_borrow`):
    the caller (:func:`_run_env`) holds each of them over this call."""
    fb, sb, pfb, pib, ab, gb, actb = (_borrow(f), _borrow(st), _borrow(pf), _borrow(pi),
                                      _borrow(acc), _borrow(g), _borrow(action))  # fmt: skip
    h, rs, b, u, lm = (_borrow(hist), _borrow(rstamp), _borrow(buf), _borrow(ub),
                       _borrow(lmat))  # fmt: skip
    nz, tr, r = _borrow(noise), _borrow(trace), _borrow(rec)
    wb, scb = _borrow(work), _borrow(scratch)
    for i in range(n_ticks):
        if not _tick(fb, sb, pfb, pib, gb, h, rs, b, u, lm, nz, tr, dt, actb, role, role_side,
                     accumulate, ab, record, r, rec_at + i if record else 0, wb,
                     scb):  # fmt: skip
            break


@njit(cache=True, error_model="numpy")
def tau_env_rows(F, PF, out):
    """Each env's measured ``tau_env`` at the start of its next tick (what the tick computes
    from the wall's wrench and ``q_s``) into ``out`` (N, 2)."""
    for e in range(F.shape[0]):
        w = F_WRENCH
        out[e, 0], out[e, 1] = _tau_env(PF[e], F[e, F_S + 4], F[e, F_S + 5], F[e, w], F[e, w + 1],
                                        F[e, w + 2])  # fmt: skip


@njit(cache=True, error_model="numpy")
def delays_at(PF, PI, trace, ticks, dt, out):
    """Each env's nominal delay of both links at its tick ``ticks[e]`` into ``out`` (N, 2)
    (``Link.delay``: the profile without jitter)."""
    for e in range(PF.shape[0]):
        for l in range(2):
            out[e, l] = _profile(PF[e], PI[e], trace[e], l, ticks[e] * dt)


@njit(cache=True, error_model="numpy")
def tick_external(F, I, PF, PI, G, hist, rstamp, buf, ub, lmat, noise, trace, dt, action, role,
                  role_side, acc, rec, work):  # fmt: skip
    """One tick of env 0 whose plant steps outside (PyBullet, or any :class:`Plant`): the tick
    of :func:`run` up to the plant, then its record and count (``rec[0, 0]``) and its reward
    sums into ``acc`` (N_ACC,) but the force terms (:func:`_account`'s ``stepped``). The caller
    applies ``work[W_TAU, 0:4]`` (``tau_m + tau_op, tau_s``) to its plant and writes the new state
    and wall wrench into ``F[0, F_S : F_WRENCH + 3]`` before the next tick. The per-env
    system's tick (:class:`teleop_gym.system.TeleopSystem`); False once the env has stopped.
    """
    # every array borrowed (_borrow): the caller holds them over the call
    f, st, pf, pi = _borrow(F[0]), _borrow(I[0]), _borrow(PF[0]), _borrow(PI[0])
    rb = _borrow(rec[0])
    h, rs, b, u, lm = (_borrow(hist[0]), _borrow(rstamp[0]), _borrow(buf[0]), _borrow(ub[0]),
                       _borrow(lmat[0]))  # fmt: skip
    nz, tr, wb, act = _borrow(noise[0]), _borrow(trace[0]), _borrow(work), _borrow(action)
    # `recording` and the record's row as plain bool and int64, not the literals True and 0:
    # _control is compiled for the types of its arguments, and literals would make this a
    # second specialisation of the whole tick beside _tick's (about 40 s of a cold compile)
    recording, row = np.bool_(True), np.int64(0)
    if not _control(f, st, pf, pi, h, rs, b, u, lm, nz, tr, dt, act, role, role_side,
                    recording, rb, row, wb):  # fmt: skip
        return False
    ok = _account(f, st, pf, pi, _borrow(G), dt, True, _borrow(acc), True, rb, 0, wb, False)
    if rec.shape[2] >= N_REC + N_SNAP:  # what the caller's Tick needs beside the record
        x = rb[0]
        for i in range(4):
            x[N_REC + SNAP_REF + i] = f[F_TAU_REF + i]
        for l in range(2):
            x[N_REC + SNAP_STAMP + l] = st[I_LINK + l * ILINK_W + HELD_STAMP]
            for i in range(PAYLOAD):
                x[N_REC + SNAP_HELD + l * PAYLOAD + i] = f[F_LINK + l * LINK_W + HELD + i]
    return ok


# --- one half's own rows (teleop_gym.control's built-in halves, one env, one side) ---------
# A half keeps the engine's arrays of one env in two flat rows, so that a call passes two: the
# float row [f (NF) | pf (NPF) | work (N_WORK, SCRATCH) | lmat (8, 28) | hist (2, H, H_W)] and
# the int row [st (NI) | pi (NPI) | rstamp (2, H)], H = pi[Q_HLEN]. It uses its side's blocks
# and the held slots of the link it receives on; the rest stays zero.
HF_PF = NF
HF_WORK = HF_PF + NPF
HF_LMAT = HF_WORK + N_WORK * SCRATCH
HF_HIST = HF_LMAT + 8 * 28
HI_PI = NI
HI_RSTAMP = HI_PI + NPI


def half_row_sizes(length: int) -> tuple[int, int]:
    """The lengths of a half's float and int rows for ``length`` ticks of history."""
    return HF_HIST + 2 * length * H_W, HI_RSTAMP + 2 * length


@njit(cache=True, error_model="numpy", inline="always")
def _half_rows(fr, ir):
    """The engine's arrays of one env as views of a half's rows (see HF_*, HI_*)."""
    length = ir[HI_PI + Q_HLEN]
    f, pf = fr[:NF], fr[HF_PF : HF_PF + NPF]
    work = fr[HF_WORK:HF_LMAT].reshape((N_WORK, SCRATCH))
    lmat = fr[HF_LMAT:HF_HIST].reshape((8, 28))
    hist = fr[HF_HIST : HF_HIST + 2 * length * H_W].reshape((2, length, H_W))
    st, pi = ir[:NI], ir[HI_PI : HI_PI + NPI]
    rstamp = ir[HI_RSTAMP : HI_RSTAMP + 2 * length].reshape((2, length))
    return f, pf, work, lmat, hist, st, pi, rstamp


@njit(cache=True, error_model="numpy")
def emit_side(fr, ir, h, k, dt, x1, x2):
    """Side ``h``'s packet at tick ``k`` (:func:`_emit` on a half's rows; ``x1, x2`` its
    measured external torque) into its work row ``W_PAYLOAD``."""
    f, pf, work, lmat, hist, st, pi, rstamp = _half_rows(fr, ir)
    _emit(f, st, pf, pi, hist, h, k, k % pi[Q_HLEN], dt, x1, x2, work)


@njit(cache=True, error_model="numpy")
def act_side(fr, ir, arrived, n, h, k, dt, q1, q2, dq1, dq2, x1, x2):
    """Side ``h``'s torque at tick ``k`` into ``f[F_TAU_REF + 2 h]`` (:func:`_act` on a half's
    rows, the newest packet in the held slots of link ``1 - h``), after keeping the ``n``
    packets that arrived this tick (``arrived[1 - h, :n]``, the engine's packet layout) as
    the engine's receive does (:func:`_keep`)."""
    f, pf, work, lmat, hist, st, pi, rstamp = _half_rows(fr, ir)
    kr = k % pi[Q_HLEN]
    _keep(st, pi, arrived, hist, rstamp, 1 - h, 0, n, k, kr)
    _act(f, st, pf, pi, hist, rstamp, lmat, h, k, kr, dt, q1, q2, dq1, dq2, x1, x2,
         math.cos(q2), math.sin(q2), work)  # fmt: skip
