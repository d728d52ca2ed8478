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


@njit(cache=True)
def impedance_step(zd, th, q, dq, tau_ext, c1, c2, sign, minv, bbar, gain, gam, lam, phig,
                   out):  # fmt: skip
    """Joint torque ``out`` (N m, (2,)) for coupling torque ``(c1, c2)``; advances the desired
    state ``zd`` (4,) and the estimate ``th`` (3,) in place.

    ``minv``, ``bbar``, ``gain`` (K), ``lam`` (Lambda): 2x2 matrices row by row (4,); ``gam``:
    ``-dt Gamma`` row by row (9,); ``phig``: ``[Phi | Gam_u]`` (4, 6); ``sign``: +1 master, -1
    slave.
    """
    q1, q2 = q[0], q[1]
    w1, w2 = dq[0], dq[1]
    x1, x2 = tau_ext[0], tau_ext[1]
    sg = sign
    u1 = c1 + sg * x1
    u2 = c2 + sg * x2
    qd1, qd2, vd1, vd2 = zd[0], zd[1], zd[2], zd[3]
    f1 = u1 - (bbar[0] * vd1 + bbar[1] * vd2)
    f2 = u2 - (bbar[2] * vd1 + bbar[3] * vd2)
    ad1 = minv[0] * f1 + minv[1] * f2  # ddq_d of (12)/(13)
    ad2 = minv[2] * f1 + minv[3] * f2
    l11, l12, l21, l22 = lam[0], lam[1], lam[2], lam[3]
    e1, e2 = q1 - qd1, q2 - qd2
    de1, de2 = w1 - vd1, w2 - vd2
    le1, le2 = l11 * e1 + l12 * e2, l21 * e1 + l22 * e2
    dqr1, dqr2 = vd1 - le1, vd2 - le2  # (10)
    ddqr1 = ad1 - (l11 * de1 + l12 * de2)
    ddqr2 = ad2 - (l21 * de1 + l22 * de2)
    r1, r2 = de1 + le1, de2 + le2  # (11)
    cq, sq = math.cos(q2), math.sin(q2)  # the regressor Y (arm.regressor_entries)
    y11 = ddqr1
    y12 = cq * (2.0 * ddqr1 + ddqr2) - sq * (w2 * dqr1 + (w1 + w2) * dqr2)
    y13 = ddqr2
    y21 = 0.0
    y22 = cq * ddqr1 + sq * w1 * dqr1
    y23 = ddqr1 + ddqr2
    th1, th2, th3 = th[0], th[1], th[2]
    out[0] = -sg * x1 + (y11 * th1 + y12 * th2 + y13 * th3) - (gain[0] * r1 + gain[1] * r2)
    out[1] = -sg * x2 + (y21 * th1 + y22 * th2 + y23 * th3) - (gain[2] * r1 + gain[3] * r2)
    g1 = y11 * r1 + y21 * r2  # Y^T r
    g2 = y12 * r1 + y22 * r2
    g3 = y13 * r1 + y23 * r2
    th[0] = th1 + gam[0] * g1 + gam[1] * g2 + gam[2] * g3  # (7)/(9)
    th[1] = th2 + gam[3] * g1 + gam[4] * g2 + gam[5] * g3
    th[2] = th3 + gam[6] * g1 + gam[7] * g2 + gam[8] * g3
    for i in range(4):
        p = phig[i]
        zd[i] = p[0] * qd1 + p[1] * qd2 + p[2] * vd1 + p[3] * vd2 + p[4] * u1 + p[5] * u2
