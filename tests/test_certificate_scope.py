# Where the Lemma 2 certificate applies (issue 31, item 4): bounded exogenous torques only.
"""The Lemma 2 certificate checked where its assumptions hold, and where they stop.

Lemma 2 and Theorem 1 treat the operator's and the environment's torques as bounded
exogenous inputs (Assumption 3). Here predictive PD (numpy plant, case 1.1 free motion: no
wall, ``tau_env = 0``) is driven at the master by an open-loop torque that ignores the state:
:class:`teleop_gym.exogenous.BandLimitedTorque`, 8 sinusoids per joint with frequencies in
0.05-1 Hz, ``|tau_1| <= 1`` N m and ``|tau_2| <= 0.5`` N m, drawn from the seed. Cells: the
constant one-way delays 0.1, 0.5, 1.0 and 1.3 s and a sinusoidal delay 0.5 + 0.2 sin(t) s
(declared ``T* = 0.7`` s, ``T+ = 0.2``), seeds 0, 1, 2, the whole 35 s each. Every cell is
certified (min gamma 1.09, 1.43, 2.47, 5.71 and 1.99); every run stays finite with
``|X| = |[dq_m; dq_s; q_m - q_s]|`` and the prediction error ``|zhat - [z_md; z_sd]|``
bounded (measured maxima in ``MEASURED`` below).

The contrasting test runs the same 1.0 s cell with the scenario's scripted impedance
operator, which is certified as well and diverges: the certificate says nothing about a loop
the operator closes around the master.

The open-loop runs tick on the compiled kernel (about 1.2-2 s per 35 s run on 2 shared
cores); :func:`test_open_loop_run_is_the_runners` holds that path to the runner's Python one.
Measured runtime of this file: 28 s (``pytest -p no:xdist``, 2 shared cores, kernels cached;
the five Lemma 2 solves and cvxpy's import about 2.5 s of it).
"""

from __future__ import annotations

import functools
import importlib.util
import math

import numpy as np
import pytest

from teleop_gym.channel import make_channel
from teleop_gym.config import TeleopConfig
from teleop_gym.exogenous import BandLimitedTorque, run_open_loop
from teleop_gym.metrics import STABILITY_BOUND
from teleop_gym.runner import run_config

HAVE_CVXPY = importlib.util.find_spec("cvxpy") is not None
NO_CVXPY = "cvxpy (the `certificates` extra) is not installed: Lemma 2 cannot be solved"

TORQUE_BOUND = (1.0, 0.5)  # N m, joint 1 and joint 2
SEEDS = (0, 1, 2)
SINUSOID = {"type": "sinusoid", "mean": 0.5, "amplitude": 0.2}
CELLS = {"0.1s": 0.1, "0.5s": 0.5, "1.0s": 1.0, "1.3s": 1.3, "sin0.5+-0.2": SINUSOID}

# Measured (numpy plant, this commit), per cell: the largest over seeds 0-2 of max_k |X_k|,
# of max_k |zhat_k - z_k| (8 values, rad and rad/s summed unweighted, as in Lemma 2) and of the
# RMS prediction error (metrics' rms_prediction_error). Per seed (0, 1, 2), max |X|:
#   0.1 s: 0.233, 0.198, 0.142     0.5 s: 0.194, 0.152, 0.154     1.0 s: 0.217, 0.173, 0.195
#   1.3 s: 0.239, 0.168, 0.190     sinusoid 0.5 +- 0.2 s: 0.207, 0.178, 0.175
MEASURED = {  # cell: (max |X|, max |prediction error|, max RMS prediction error)
    "0.1s": (0.233, 0.058, 0.031),
    "0.5s": (0.194, 0.255, 0.127),
    "1.0s": (0.217, 0.236, 0.121),
    "1.3s": (0.239, 0.245, 0.132),
    "sin0.5+-0.2": (0.207, 0.273, 0.121),
}
# the bounds asserted: about twice the largest measured value of any cell
X_BOUND = 0.5  # measured at most 0.239
PREDICTION_ERROR_BOUND = 0.6  # max_k |zhat_k - z_k|, measured at most 0.273
PREDICTION_RMS_BOUND = 0.3  # measured at most 0.132


def _config(delay, duration=None) -> TeleopConfig:
    return TeleopConfig.make("case1.1", delay=delay, backend="numpy", wall=False,
                             duration=duration)  # fmt: skip


@functools.cache
def _open_loop(cell: str, seed: int):
    """The open-loop run of ``cell`` and ``seed`` (cached: the contrast test reuses one)."""
    return run_open_loop(_config(CELLS[cell]), seed, BandLimitedTorque(bound=TORQUE_BOUND))


def _prediction_errors(series) -> np.ndarray:
    z = np.concatenate([series["z_md"], series["z_sd"]], axis=1)
    return np.linalg.norm(series["zhat"] - z, axis=1)


@pytest.mark.parametrize("cell", list(CELLS))
def test_open_loop_cell_is_certified_by_lemma2(cell: str) -> None:
    """Each cell's declared bounds (T*, T+) lie where Lemma 2 certifies predictive PD."""
    pytest.importorskip("cvxpy", reason=NO_CVXPY)
    from teleop_gym.stability import channel_certificate

    cert = channel_certificate(make_channel(CELLS[cell]))
    assert cert["certified"] is True, cert["reason"]
    assert cert["outcome"] == "feasible"
    gamma = cert["min_gamma"]
    assert gamma is not None and math.isfinite(gamma) and gamma > 0.0, cert


@pytest.mark.parametrize("cell", list(CELLS))
def test_open_loop_bounded_torque_keeps_predictive_pd_bounded(cell: str) -> None:
    """Predictive PD, driven at the master by a bounded open-loop torque (no operator
    impedance; free motion, ``tau_env = 0``), stays finite and bounded over the whole 35 s
    of every seed: ``|X|`` below :data:`X_BOUND` and the prediction error below
    :data:`PREDICTION_ERROR_BOUND` (max) and :data:`PREDICTION_RMS_BOUND` (RMS)."""
    n = _config(CELLS[cell]).n_ticks
    for seed in SEEDS:
        r = _open_loop(cell, seed)
        s, m, where = r.series, r.metrics, f"{cell} seed {seed}"
        assert r.info["termination_reason"] == "", where
        assert len(s["t"]) == n and s["t"][-1] == pytest.approx(35.0 - 1e-3), where
        # the input is what the test says: open loop, within its bound, and the wall is off
        tau = np.abs(s["tau_op"]).max(axis=0)
        assert all(math.isfinite(v) for v in tau), where
        assert tau[0] <= TORQUE_BOUND[0] and tau[1] <= TORQUE_BOUND[1], (where, tau)
        assert tau[0] > 0.5 * TORQUE_BOUND[0] and tau[1] > 0.5 * TORQUE_BOUND[1], (where, tau)
        assert np.array_equal(s["tau_env"], np.zeros_like(s["tau_env"])), where
        # finite and bounded state, over every tick (NaN fails every comparison below)
        for name in ("q_m", "dq_m", "q_s", "dq_s", "zhat", "z_md", "z_sd"):
            assert np.isfinite(s[name]).all(), (where, name)
        x = np.column_stack([s["dq_m"], s["dq_s"], s["q_m"] - s["q_s"]])
        max_x = float(np.linalg.norm(x, axis=1).max())
        assert math.isfinite(max_x) and max_x < X_BOUND, (where, max_x)
        assert m["stable"] is True, where
        assert math.isfinite(m["max_abs_X"]) and m["max_abs_X"] == pytest.approx(max_x), where
        # the prediction error (Lemma 2's z~ = zhat - z_d) stays bounded
        max_e = float(_prediction_errors(s).max())
        assert math.isfinite(max_e) and max_e < PREDICTION_ERROR_BOUND, (where, max_e)
        rms_e = m["rms_prediction_error"]
        assert math.isfinite(rms_e) and rms_e < PREDICTION_RMS_BOUND, (where, rms_e)
        # free motion, clear of the joint stops: the plant the lemma models (measured >= 0.75 rad)
        assert math.isfinite(m["min_stop_margin"]) and m["min_stop_margin"] > 0.5, where
        if HAVE_CVXPY:  # what the run itself reports
            assert m["lemma2_certified"] is True, (where, r.info["lemma2"]["reason"])


def test_open_loop_run_is_the_runners() -> None:
    """:func:`~teleop_gym.exogenous.run_open_loop` (the compiled tick, operator role) records
    what :func:`teleop_gym.runner.run_config` records with the same torque as an operator
    object (the Python objects tick), on 2 s of the time-varying cell (measured: equal to
    3e-14)."""
    config = _config(SINUSOID, duration=2.0)
    ours = run_open_loop(config, 2, BandLimitedTorque(bound=TORQUE_BOUND))
    torque = BandLimitedTorque(bound=TORQUE_BOUND)
    torque.reset(np.random.default_rng(2).spawn(2)[1])  # run_open_loop's draw for seed 2

    class Fixed:  # the same draw as an operator object (run_config resets it with its own rng)
        def reset(self, rng):
            pass

        def torque(self, t, q_m, dq_m):
            return torque(t)

    theirs = run_config(config, 2, delay_free_partner=False, operator=Fixed())
    assert np.array_equal(ours.series["tau_op"], theirs.series["tau_op"])
    for name in ("q_m", "dq_m", "q_s", "dq_s", "tau_m", "tau_s", "z_md", "z_sd", "zhat"):
        assert np.allclose(ours.series[name], theirs.series[name], rtol=0, atol=1e-9), name
    assert ours.metrics["max_abs_X"] == pytest.approx(theirs.metrics["max_abs_X"], abs=1e-9)


def test_impedance_operator_is_certified_yet_diverges_at_one_second() -> None:
    """Where the certificate stops: the same cell (1.0 s each way, certified by Lemma 2)
    with the scenario's scripted impedance operator diverges.

    The impedance operator's torque ``K (q_ref - q_m) + B (dq_ref - dq_m)`` is bounded (it is
    clipped to (10, 5) N m), but it is a function of the master's own state: it closes a
    loop around the master that Assumption 3, and so Lemma 2 and Theorem 1, do not cover (they
    take the operator's torque as an exogenous input). The certificate is about the delayed
    prediction error of the controller under such inputs, not about the loop the operator
    adds. Measured: the run crosses ``|X| = 100`` (the stability bound) at t = 13.478 s with
    ``|X| = 234.5`` and ends there (the operator is deterministic: every seed gives the same);
    the open-loop runs of the same cell stay below 0.22, seed 0 at 0.217. For comparison,
    not asserted here: an open-loop torque with the impedance operator's own bound (10, 5)
    N m at this delay stays bounded (max |X| 5.5, pressed on the joint stops), and open-loop
    (1, 0.5) N m stays bounded even at 2 and 3 s, which are not certified: the certificate is
    sufficient, not necessary.
    """
    pytest.importorskip("cvxpy", reason=NO_CVXPY)
    config = TeleopConfig.make("case1.1", delay=1.0, backend="numpy")
    r = run_config(config, 0, delay_free_partner=False)
    m = r.metrics
    assert m["lemma2_certified"] is True, r.info["lemma2"]["reason"]
    assert m["stable"] is False
    assert r.info["stopped_early"] is True
    assert r.info["termination_reason"].startswith("unstable: |X| = "), r.info
    # max_abs_X: inf (a non-finite state) counts as diverged too; NaN fails the comparison
    assert m["max_abs_X"] >= STABILITY_BOUND, m["max_abs_X"]
    open_loop = _open_loop("1.0s", 0).metrics["max_abs_X"]
    assert math.isfinite(open_loop) and open_loop < X_BOUND
    assert m["max_abs_X"] > 100.0 * open_loop, (m["max_abs_X"], open_loop)
