# The layout of a link's kernel row: its slots, named once (no numba: objects size rows early).
"""The row of a :class:`teleop_gym.channel.Link` that :mod:`teleop_gym.kernels.channel` runs:
its blocks' slots, the kinds of profile and loss, the statuses a link sets (docs/design.md
section 14). This module imports nothing, so that building a channel (the scenarios do at
import) does not load numba; the kernel and the engine's env rows take the slots from here."""

CONSTANT, SINUSOID, SMOOTH, TRIANGLE, TRACE = 0, 1, 2, 3, 4  # profile kinds
NO_LOSS, BERNOULLI, GILBERT, PACKET_RATE = 0, 1, 2, 3  # loss kinds
TOL = 1e-9  # s, the links' arrival and bound tolerance (channel._TOL)
SMOOTH_TERMS = 32  # the sines a row holds of a smooth random delay
# a profile's float parameters, per kind: CONSTANT delay; SINUSOID mean, amplitude, omega,
# phase; SMOOTH centre, t_min, t_max, term count, then amplitude, omega, phase per term;
# TRIANGLE t_min, range (t_max - t_min), slope, phase; TRACE none (its table)
PROFILE_W = 4 + 3 * SMOOTH_TERMS
# a link's float parameters: its profile's, the bound on the profile's delay (t_max + TOL),
# the jitter bound (s), the loss model's (Bernoulli p; Gilbert-Elliott p_gb, p_bg, loss_good,
# loss_bad; packet rate every)
PL_PROF, PL_BOUND, PL_JITTER, PL_LOSS = 0, PROFILE_W, PROFILE_W + 1, PROFILE_W + 2
PL_W = PL_LOSS + 4
# a link's int parameters: the profile's kind, the loss model's kind, the trace's length
QL_PROF, QL_LOSS, QL_TRACE_N, QL_W = 0, 1, 2, 3
# a link's float state: the arrival horizon (s), the held payload (7), the tick's delay (s)
LF_HORIZON, LF_HELD, LF_DELAY, LF_W = 0, 1, 8, 9
# a link's int state: the held stamp, packets sent and lost, the packet ring's head and
# length, the Gilbert state (or the packet rate's count), the loss (0) and jitter (1) variate
# rings' read and write counts
LS_HELD_STAMP, LS_N_SENT, LS_N_LOST, LS_HEAD, LS_LEN, LS_BAD = range(6)
LS_UREAD, LS_UWRITE, LS_W = 6, 8, 10  # (two of each)
# a row of one link's own (channel.Link, a loss model) has its status after the int state and
# the status's value after the float state (the engine's env rows have theirs elsewhere)
LS_STATUS, LF_STATUS_V = LS_W, LF_W
# statuses a link sets (kernels.loop's env statuses 3 to 6): a delay outside [0, T*], a
# horizon t - T(t) that went back (Assumption 1), a variate ring read empty, a full packet ring
DELAY_RANGE, DELAY_RATE, NO_VARIATES, OVERFLOW = 3, 4, 5, 6
# the packet ring buf[l, slot, :]: arrival key (s), send stamp, the payload (the engine's)
B_KEY, B_STAMP, B_PAYLOAD = 0, 1, 2
# a trace delay's table trace[l, row, :n]: sample times, delays, the segments' slopes
TR_TIMES, TR_DELAYS, TR_SLOPES, TR_W = 0, 1, 2, 3
