# The adaptive impedance layer's tick, compiled: eqs (6)-(13) of control/impedance.py, once.
"""One tick of one side's impedance layer (docs/design.md section 5.1), in numba.

The trajectory generator ``Mbar ddq_d + Bbar dq_d = tau_c + sign tau_ext`` held over the tick
(``z_d+ = [Phi | Gam_u] [z_d; u]``) and the Slotine-Li adaptive controller (6)-(11) with the
update (7)/(9): :class:`teleop_gym.control.impedance.ImpedanceLayer` calls
:func:`impedance_step` (a batch of one); the batched engine will call it per environment.
The arithmetic is written in the order of the Python it replaced, so results are the same bits.
"""

from __future__ import annotations

import math

from numba import njit

# the layouts both callers keep: the state (z_d, theta_hat) and the parameters of one side
ZD, TH, STATE = 0, 4, 7  # state: q_d, dq_d (4), theta_hat (3)
MINV, BBAR, GAIN, GAM, LAM, PHIG, SIGN, PARAMS = 0, 4, 8, 12, 21, 25, 49, 50
# params: Mbar^-1, Bbar, K, -dt Gamma (row by row), Lambda, [Phi | Gam_u] (4 x 6), sign


@njit(cache=True, error_model="numpy")
def impedance_step(x, xo, p, po, q1, q2, w1, w2, x1, x2, c1, c2, out, oo):
    """Joint torque ``out[oo : oo + 2]`` (N m) for coupling torque ``(c1, c2)``; advances the
    desired state and the estimate in place.

    ``x[xo:xo + STATE]``: ``q_d, dq_d`` and ``theta_hat``; ``p[po:po + PARAMS]``: the side's
    parameters (the layout above; 2x2 matrices row by row); ``q1, q2, w1, w2``: the joint
    angles and rates; ``x1, x2``: the measured external torque. Rows and offsets, not views, so
    that a call from the batched kernel makes no array (the per-env layer passes offsets 0).
    """
    impedance_step_trig(x, xo, p, po, q1, q2, w1, w2, x1, x2, c1, c2, math.cos(q2),
                        math.sin(q2), out, oo)  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def impedance_step_trig(x, xo, p, po, q1, q2, w1, w2, x1, x2, c1, c2, cq, sq, out, oo):
    """:func:`impedance_step` with ``cq, sq = cos(q2), sin(q2)`` given: the batched tick has
    them from the plant's step of the same state (kernels.loop, ``W_TRIG``)."""
    sg = p[po + SIGN]
    u1 = c1 + sg * x1
    u2 = c2 + sg * x2
    qd1, qd2, vd1, vd2 = x[xo + ZD], x[xo + ZD + 1], x[xo + ZD + 2], x[xo + ZD + 3]
    b, m = po + BBAR, po + MINV
    f1 = u1 - (p[b] * vd1 + p[b + 1] * vd2)
    f2 = u2 - (p[b + 2] * vd1 + p[b + 3] * vd2)
    ad1 = p[m] * f1 + p[m + 1] * f2  # ddq_d of (12)/(13)
    ad2 = p[m + 2] * f1 + p[m + 3] * f2
    lm = po + LAM
    l11, l12, l21, l22 = p[lm], p[lm + 1], p[lm + 2], p[lm + 3]
    e1, e2 = q1 - qd1, q2 - qd2
    de1, de2 = w1 - vd1, w2 - vd2
    le1, le2 = l11 * e1 + l12 * e2, l21 * e1 + l22 * e2
    dqr1, dqr2 = vd1 - le1, vd2 - le2  # (10)
    ddqr1 = ad1 - (l11 * de1 + l12 * de2)
    ddqr2 = ad2 - (l21 * de1 + l22 * de2)
    r1, r2 = de1 + le1, de2 + le2  # (11)
    # the regressor Y (arm.regressor_entries)
    y11 = ddqr1
    y12 = cq * (2.0 * ddqr1 + ddqr2) - sq * (w2 * dqr1 + (w1 + w2) * dqr2)
    y13 = ddqr2
    y21 = 0.0
    y22 = cq * ddqr1 + sq * w1 * dqr1
    y23 = ddqr1 + ddqr2
    t = xo + TH
    th1, th2, th3 = x[t], x[t + 1], x[t + 2]
    k = po + GAIN
    out[oo] = -sg * x1 + (y11 * th1 + y12 * th2 + y13 * th3) - (p[k] * r1 + p[k + 1] * r2)
    out[oo + 1] = -sg * x2 + (y21 * th1 + y22 * th2 + y23 * th3) - (p[k + 2] * r1 + p[k + 3] * r2)
    g1 = y11 * r1 + y21 * r2  # Y^T r
    g2 = y12 * r1 + y22 * r2
    g3 = y13 * r1 + y23 * r2
    g = po + GAM
    x[t] = th1 + p[g] * g1 + p[g + 1] * g2 + p[g + 2] * g3  # (7)/(9)
    x[t + 1] = th2 + p[g + 3] * g1 + p[g + 4] * g2 + p[g + 5] * g3
    x[t + 2] = th3 + p[g + 6] * g1 + p[g + 7] * g2 + p[g + 8] * g3
    for i in range(4):
        r = po + PHIG + 6 * i
        x[xo + ZD + i] = (p[r] * qd1 + p[r + 1] * qd2 + p[r + 2] * vd1 + p[r + 3] * vd2
                          + p[r + 4] * u1 + p[r + 5] * u2)  # fmt: skip
