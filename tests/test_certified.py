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


# ------------------------------------------------------------ the certificates' store on disk


def _solve_in_a_fresh_process(store, t_max: float, cwd=None) -> dict:
    """Lemma 2's certificate of (t_max, 0.1) in a new interpreter with ``store`` as the store;
    what it returned and whether cvxpy was imported."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, sys\n"
        "from teleop_gym.stability import certificate\n"
        f"cert = certificate({t_max!r}, 0.1)\n"
        "print(json.dumps({'cert': cert, 'cvxpy': 'cvxpy' in sys.modules}))\n"
    )
    env = {**os.environ, "TELEOP_GYM_CACHE_DIR": str(store)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env=env, cwd=cwd)  # fmt: skip
    return json.loads(done.stdout.splitlines()[-1])


def test_a_solved_certificate_is_kept_on_disk_and_read_without_cvxpy(tmp_path, monkeypatch):
    """The first process solves and stores one file; the next returns the same answer, bit for
    bit, without importing cvxpy (what makes a warm env's reset fast); a torn file is a miss
    that is solved and written again; ``off`` keeps nothing. (Three fresh interpreters, for what
    only a new process shows; the torn file and ``off`` in this one, counting the solves: seven
    interpreters took 12 s of the suite's CPU.)"""
    from teleop_gym import stability as st

    first = _solve_in_a_fresh_process(tmp_path, 0.35)
    assert first["cvxpy"] is True and first["cert"]["certified"] is True
    (stored,) = (tmp_path / "certificates").glob("*.json")
    second = _solve_in_a_fresh_process(tmp_path, 0.35)
    assert second["cvxpy"] is False and second["cert"] == first["cert"]
    assert second["cert"]["min_gamma"] > 0  # a real solve's answer, not a default

    solves = []
    real = st._solve
    monkeypatch.setattr(st, "_solve", lambda *a: solves.append(a[1]) or real(*a))

    def in_this_process(store) -> dict:
        monkeypatch.setenv("TELEOP_GYM_CACHE_DIR", str(store))
        st._certificate_cached.cache_clear()  # a new process, as far as memory goes
        return st.certificate(0.35, 0.1)

    try:
        assert in_this_process(tmp_path) == first["cert"] and not solves  # read, not solved
        stored.write_text('{"certificate": [["t_max"')  # torn by a crash mid-write
        third = in_this_process(tmp_path)
        assert solves and third["certified"] == first["cert"]["certified"]
        assert abs(third["min_gamma"] - first["cert"]["min_gamma"]) < 1e-6
        n = len(solves)
        assert in_this_process(tmp_path) == third and len(solves) == n  # rewritten whole
        assert _solve_in_a_fresh_process(tmp_path, 0.35)["cvxpy"] is False  # ... for others too
        monkeypatch.chdir(tmp_path)
        for _ in range(2):  # off: no store, so every process solves again
            n = len(solves)
            assert in_this_process("off")["certified"] is True and len(solves) > n
        assert not (tmp_path / "off").exists()
    finally:
        st._certificate_cached.cache_clear()


def test_the_store_is_keyed_by_the_bounds_the_code_and_the_solvers(tmp_path, monkeypatch):
    """Other bounds or another stamp (this module's source, cvxpy's or clarabel's version) are
    other files; an infeasible answer is stored too, a solver failure is not."""
    from teleop_gym import stability as st

    monkeypatch.setenv("TELEOP_GYM_CACHE_DIR", str(tmp_path))
    st.certificate.cache_clear()
    try:
        assert st.certificate(0.35, 0.1)["certified"] is True
        assert st.certificate(60.0, 0.1)["certified"] is False  # far past any feasible T*
        assert len(list((tmp_path / "certificates").glob("*.json"))) == 2
        st._certificate_cached.cache_clear()  # a new process, as far as memory goes
        monkeypatch.setattr(st, "_store_stamp", lambda: "another solver version")
        monkeypatch.setattr(st, "_solve", lambda problem, solver: ("solver_error: test", 0.0))
        failed = st.certificate(0.35, 0.1)
        assert failed["certified"] is None and failed["outcome"] == st.SOLVER_FAILED
        assert len(list((tmp_path / "certificates").glob("*.json"))) == 2  # not stored
    finally:
        st._certificate_cached.cache_clear()
