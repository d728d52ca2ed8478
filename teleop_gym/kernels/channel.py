# A link of the channel, compiled: its row's layout and its delay profiles' T(t), once.
"""The per-tick math of a :class:`teleop_gym.channel.Link`, in numba: its delay profiles'
``T(t)``, its loss models' draws, the jitter, the packet ring, the arrival horizon and the
held packet, once.

A link's row is four blocks and a table, laid out in :mod:`teleop_gym.kernels.channel_row`
and nowhere else: the float parameters (``PL_*``: its profile's ``PROFILE_W`` parameters, the
bound on the profile's delay, the jitter bound, the loss model's parameters), the int
parameters (``QL_*``: the profile's kind, the loss model's kind, the trace's length), the
float state (``LF_*``: the arrival horizon, the held payload, the delay of the tick) and the
int state (``LS_*``: the held stamp, the counters, the packet ring's head and length, the
Gilbert state, the variate rings' read and write counts); a trace delay's samples are a table
of ``TR_W`` rows (times, delays, slopes). The batched engine keeps two of them in each env
row (:mod:`teleop_gym.kernels.loop`'s ``F_LINK``, ``I_LINK``, ``P_LINK``, ``Q_LINK``) and its
tick calls :func:`delay`, :func:`lost`, :func:`send` and :func:`receive` with the env's
offsets. Each built-in :class:`~teleop_gym.channel.DelayProfile` owns a parameter row and its
``__call__`` is :func:`profile_delay` of it; each built-in loss model's ``lost`` is
:func:`loss_lost` of its own row; a ``Link``'s ``send`` and ``receive`` are :func:`link_send`
and :func:`link_receive` of its own row (its payloads kept by slot in Python). The objects
copy their rows into the engine's themselves (``write_row``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .channel_row import (
    B_KEY,
    B_PAYLOAD,
    B_STAMP,
    BERNOULLI,
    CONSTANT,
    DELAY_RANGE,
    DELAY_RATE,
    GILBERT,
    LF_DELAY,
    LF_HELD,
    LF_HORIZON,
    LF_STATUS_V,
    LS_BAD,
    LS_HEAD,
    LS_HELD_STAMP,
    LS_LEN,
    LS_N_LOST,
    LS_N_SENT,
    LS_STATUS,
    LS_UREAD,
    LS_UWRITE,
    NO_VARIATES,
    OVERFLOW,
    PACKET_RATE,
    PL_BOUND,
    PL_JITTER,
    PL_LOSS,
    QL_LOSS,
    QL_PROF,
    QL_TRACE_N,
    SINUSOID,
    SMOOTH,
    TOL,
    TR_DELAYS,
    TR_SLOPES,
    TR_TIMES,
    TRIANGLE,
)


@njit(cache=True, error_model="numpy", inline="always")
def delay(pf, po, pi, io, trace, l, t):
    """The delay ``T(t)`` (s) at receive time ``t`` of the profile whose parameters are
    ``pf[po : po + PROFILE_W]`` and ``pi[io : io + QL_W]`` (a trace's samples in
    ``trace[l]``): ``DelayProfile.__call__``."""
    kind = pi[io + QL_PROF]
    o = po
    if kind == CONSTANT:
        return pf[o]
    if kind == SINUSOID:  # mean + amplitude sin(omega t + phase)
        return pf[o] + pf[o + 1] * math.sin(pf[o + 2] * t + pf[o + 3])
    if kind == SMOOTH:  # centre + sum_k a_k sin(w_k t + phi_k), clamped to [t_min, t_max]
        value = pf[o]
        for i in range(int(pf[o + 3])):
            value += pf[o + 4 + 3 * i] * math.sin(pf[o + 5 + 3 * i] * t + pf[o + 6 + 3 * i])
        return min(max(value, pf[o + 1]), pf[o + 2])
    if kind == TRIANGLE:  # t_min + the rise (slope (t + phase)) folded into [0, range]
        span = pf[o + 1]
        rise = (pf[o + 2] * (t + pf[o + 3])) % (2.0 * span)
        if rise > span:
            rise = 2.0 * span - rise
        return pf[o] + rise
    # TRACE: linear between samples, held before the first and after the last
    n = pi[io + QL_TRACE_N]
    if t <= trace[l, TR_TIMES, 0]:
        return trace[l, TR_DELAYS, 0]
    if t >= trace[l, TR_TIMES, n - 1]:
        return trace[l, TR_DELAYS, n - 1]
    lo, hi = 0, n - 1  # times[lo] <= t < times[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if trace[l, TR_TIMES, mid] <= t:
            lo = mid
        else:
            hi = mid
    return trace[l, TR_DELAYS, lo] + (t - trace[l, TR_TIMES, lo]) * trace[l, TR_SLOPES, lo]


@njit(cache=True, error_model="numpy", inline="always")
def ring(a, m):
    """``a % m`` for ``m > 0`` (Python's, in ``[0, m)``): a compare and an add or subtract where
    ``a`` is in ``[-m, 2 m)``, which every ring index of a tick is; a division otherwise. An
    integer division costs some 40 cycles, and a tick took about a dozen."""
    if a >= m:
        if a < 2 * m:
            return a - m
        return a % m
    if a < 0:
        if a >= -m:
            return a + m
        return a % m
    return a


@njit(cache=True, error_model="numpy", inline="always")
def uniform(st, so, ub, l, stream, sx):
    """The next variate of the loss (``stream`` 0) or jitter (1) ring ``ub[l, stream]`` whose
    read and write counts are the int state's at ``so``; NaN and status ``st[sx]``
    :data:`NO_VARIATES` when it is read empty."""
    i = st[so + LS_UREAD + stream]
    if i >= st[so + LS_UWRITE + stream]:
        st[sx] = NO_VARIATES
        return math.nan
    st[so + LS_UREAD + stream] = i + 1
    return ub[l, stream, i % ub.shape[2]]


@njit(cache=True, error_model="numpy", inline="always")
def lost(st, so, pf, po, pi, io, ub, l, sx):
    """Whether the loss model of the row (``pi[io + QL_LOSS]``, its parameters at ``po +
    PL_LOSS``) loses the next packet (``LossModel.lost``): Bernoulli ``u < p``; Gilbert-Elliott
    ``u < loss_bad`` or ``loss_good`` by the state, then one step of the chain (bad -> good
    where ``u >= p_bg``, good -> bad where ``u < p_gb``); the packet rate: all but one in
    ``every`` (``LS_BAD`` counts them)."""
    kind = pi[io + QL_LOSS]
    if kind == BERNOULLI:
        return uniform(st, so, ub, l, 0, sx) < pf[po + PL_LOSS]
    if kind == GILBERT:  # p_gb, p_bg, loss_good, loss_bad
        bad = st[so + LS_BAD] != 0
        out = uniform(st, so, ub, l, 0, sx) < (
            pf[po + PL_LOSS + 3] if bad else pf[po + PL_LOSS + 2]
        )
        u = uniform(st, so, ub, l, 0, sx)
        st[so + LS_BAD] = (u >= pf[po + PL_LOSS + 1]) if bad else (u < pf[po + PL_LOSS])
        return out
    if kind == PACKET_RATE:
        count = st[so + LS_BAD]
        st[so + LS_BAD] = count + 1 if count + 1 < pf[po + PL_LOSS] else 0
        return count != 0
    return False


@njit(cache=True, error_model="numpy", inline="always")
def send(st, so, pf, po, buf, ub, l, k, dt, dropped, sx):
    """The link of the row sends a packet stamped ``k`` (``Link.send``): counted, and lost where
    ``dropped``; else its arrival key ``k dt`` plus the jitter bound times the jitter stream's
    variate, the pending packets it overtakes dropped (they can never be the newest arrived),
    and its key and stamp appended to the ring ``buf[l]``. Returns the slot the packet took
    (the caller puts its payload there), or -1 (lost, or the ring full: status
    :data:`OVERFLOW`, which cannot happen when the link receives every tick)."""
    st[so + LS_N_SENT] += 1
    if dropped:
        st[so + LS_N_LOST] += 1
        return -1
    key = k * dt
    cap = buf.shape[1]
    head = st[so + LS_HEAD]
    jitter = pf[po + PL_JITTER]
    if jitter != 0.0:
        key += jitter * uniform(st, so, ub, l, 1, sx)
        while st[so + LS_LEN] > 0 and buf[l, ring(head + st[so + LS_LEN] - 1, cap), B_KEY] >= key:
            st[so + LS_LEN] -= 1
    n = st[so + LS_LEN]
    if n >= cap:
        st[sx] = OVERFLOW
        return -1
    slot = ring(head + n, cap)  # (scalar indexing: no views of the shared arrays per tick)
    buf[l, slot, B_KEY] = key
    buf[l, slot, B_STAMP] = k
    st[so + LS_LEN] = n + 1
    return slot


@njit(cache=True, error_model="numpy", inline="always")
def receive(f, fo, st, so, pf, po, buf, l, t, delay, sx, vx):
    """The link of the row at receive time ``t`` with its profile's ``delay`` (s) at ``t``
    (``Link.receive``): the delay checked against ``[0, T*]`` (status :data:`DELAY_RANGE`,
    ``f[vx]`` the delay) and the horizon ``t - T(t)`` against going back (Assumption 1:
    :data:`DELAY_RATE`, ``f[vx]`` the new horizon), then every pending packet whose key is
    within the horizon arrives, in stamp order; the last one is held (its stamp, and the
    payload columns ``buf[l, slot, B_PAYLOAD:]`` where the ring has them). Returns how many
    arrived: the ring slots just before the new head."""
    f[fo + LF_DELAY] = delay
    if not (0.0 <= delay <= pf[po + PL_BOUND]):
        st[sx] = DELAY_RANGE
        f[vx] = delay
        return 0
    horizon = t - delay + TOL
    if horizon < f[fo + LF_HORIZON] - TOL:
        st[sx] = DELAY_RATE
        f[vx] = horizon - TOL
        return 0
    if horizon > f[fo + LF_HORIZON]:
        f[fo + LF_HORIZON] = horizon
    else:
        horizon = f[fo + LF_HORIZON]
    cap = buf.shape[1]
    count = 0
    slot = 0
    while st[so + LS_LEN] > 0 and buf[l, st[so + LS_HEAD], B_KEY] <= horizon:
        slot = st[so + LS_HEAD]
        st[so + LS_HELD_STAMP] = np.int64(buf[l, slot, B_STAMP])
        st[so + LS_HEAD] = ring(slot + 1, cap)
        st[so + LS_LEN] -= 1
        count += 1
    if count:
        for i in range(buf.shape[2] - B_PAYLOAD):
            f[fo + LF_HELD + i] = buf[l, slot, B_PAYLOAD + i]
    return count


@njit(cache=True, error_model="numpy")
def profile_delay(pf, pi, trace, t):
    """:func:`delay` of one profile's own row (``trace``: its table, one link of them)."""
    return delay(pf, 0, pi, 0, trace, 0, t)


@njit(cache=True, error_model="numpy")
def loss_lost(st, pf, pi, ub):
    """:func:`lost` of one loss model's own row (its variates in ``ub[0, 0]``)."""
    return lost(st, 0, pf, 0, pi, 0, ub, 0, LS_STATUS)


@njit(cache=True, error_model="numpy")
def link_send(st, pf, buf, ub, k, dt, dropped):
    """:func:`send` of one link's own row (its packets' keys and stamps in ``buf[0]``, its
    jitter variates in ``ub[0, 1]``)."""
    return send(st, 0, pf, 0, buf, ub, 0, k, dt, dropped, LS_STATUS)


@njit(cache=True, error_model="numpy")
def link_receive(f, st, pf, ppf, ppi, table, buf, k, dt, given):
    """:func:`receive` of one link's own row at tick ``k``, its delay the profile's row's
    (``ppf``, ``ppi``, ``table``) at ``t = k dt``, or ``given`` where that row's kind is -1 (a
    profile the kernel cannot run, called by the caller)."""
    t = k * dt
    if ppi[QL_PROF] >= 0:
        given = delay(ppf, 0, ppi, 0, table, 0, t)
    return receive(f, 0, st, 0, pf, 0, buf, 0, t, given, LS_STATUS, LF_STATUS_V)
