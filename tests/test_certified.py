"""Runs outside the Lemma 2 certificate say so: in the env's info and in the runner's row."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import teleop_gym  # noqa: F401  (registers the envs)
from teleop_gym.runner import run_scenario
from teleop_gym.stability import certificate


def test_env_reports_whether_the_declared_bounds_are_certified():
    inside = gym.make("PredPDTeleop-v0", backend="numpy")  # case 1: T* 0.35 s, T+ 0.1
    outside = gym.make(
        "PredPDTeleop-v0",
        backend="numpy",
        delay={"type": "sinusoid", "mean": 1.2, "amplitude": 0.3},
    )
    try:
        _, info = inside.reset(seed=0)
        assert info["lemma2_certified"] is True
        assert info["lemma2"]["t_max"] == 0.35 and info["lemma2"]["rate_max"] == 0.1
        _, info = outside.reset(seed=0)
        assert info["lemma2_certified"] is False
        assert "does not hold" in info["lemma2"]["reason"]
        *_, info = outside.step(np.zeros(2, dtype=np.float32))
        assert info["lemma2_certified"] is False  # on every step, not only at reset
    finally:
        inside.close()
        outside.close()


def test_runner_row_carries_the_certificate():
    short = dict(backend="numpy", duration=0.2, delay_free_partner=False)
    assert run_scenario("case2.1", "predictive_pd", **short).metrics["lemma2_certified"] is True
    far = run_scenario("case2.1", "pd", delay=2.5, **short)
    assert far.metrics["lemma2_certified"] is False
    assert far.info["lemma2"] == certificate(2.5, 0.0)
    # the delay-free oracle runs over a zero-delay channel: nothing to certify
    oracle = run_scenario("case2.1", "delay_free", **short)
    assert oracle.metrics["lemma2_certified"] is True and oracle.info["lemma2"]["t_max"] == 0.0


def test_without_cvxpy_runs_still_work_and_say_the_certificate_was_not_computed():
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['cvxpy'] = None\n"  # as if the extra were not installed
        "import gymnasium as gym, numpy as np, teleop_gym\n"
        "env = gym.make('PredPDTeleop-v0', backend='numpy')\n"
        "obs, info = env.reset(seed=0)\n"
        "env.step(np.zeros(2, dtype=np.float32))\n"
        "print(info['lemma2_certified'], info['lemma2']['reason'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("None not computed: cvxpy not installed"), out.stdout
