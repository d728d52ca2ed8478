# Tests of the LMI certificates: Lemma 2 (corrected), Theorem 1 (33), eigenvalues, E design, CLI.
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from teleop_gym import stability as st
from teleop_gym.control.gains import PAPER_E, Gains

CASE1 = (0.35, 0.1)  # T(t) = 0.25 + 0.1 sin t
CASE2 = (0.8, 0.3)  # T(t) = 0.5 + 0.3 sin t


@pytest.fixture(scope="module")
def gains():
    return Gains.paper()


@pytest.fixture(scope="module")
def lemma2_paper(gains):
    return {case: st.lemma2(gains, *case) for case in (CASE1, CASE2)}


def _quadratic_roots(trace, det):
    disc = trace**2 - 4 * det
    return sorted([(trace - math.sqrt(disc)) / 2, (trace + math.sqrt(disc)) / 2])


def test_eigenvalues_by_hand(gains):
    # eq (40): Mbar^-1 Kp = 4 I and Mbar^-1 (Bbar + Kd) = 5 I, so A_m = kron([[0, 1], [-4, -5]], I2)
    # and A_m + E_m = kron([[-0.3196, 1.2615], [-3.7365, -5.3031]], I2).
    trace = -0.3196 - 5.3031
    det = (-0.3196) * (-5.3031) - 1.2615 * (-3.7365)
    lo, hi = _quadratic_roots(trace, det)
    assert lo == pytest.approx(-4.03414, abs=1e-4) and hi == pytest.approx(-1.58856, abs=1e-4)
    eig = st.eigenvalues(gains)
    ape = eig["A_plus_E"]
    assert np.all(ape.real < 0)
    np.testing.assert_allclose(np.sort(ape.real), [lo] * 4 + [hi] * 4, atol=1e-9)
    np.testing.assert_allclose(ape.imag, 0, atol=1e-9)
    np.testing.assert_allclose(np.sort(eig["A"].real), [-4] * 4 + [-1] * 4, atol=1e-9)
    # A_e: per joint the relative mode s^2 + 2*(Bbar + 2 Kd)/(2 Mbar) s + 2 Kp/Mbar -> -8, -1
    # and the common mode -Bbar/Mbar = -1.
    np.testing.assert_allclose(np.sort(eig["A_e"].real), [-8, -8, -1, -1, -1, -1], atol=1e-7)


@pytest.mark.parametrize("case", [CASE1, CASE2])
def test_lemma2_feasible_with_paper_E(gains, lemma2_paper, case):
    res = lemma2_paper[case]
    assert res.feasible, res.status
    assert res.solver == "CLARABEL"
    assert math.isfinite(res.min_gamma) and res.min_gamma > 0
    # independent numpy check of the returned certificate
    c1 = st.lemma2_matrix(
        gains.A_full(), gains.E_full(), res.P1, res.r1, res.r2, res.min_gamma, *case
    )
    assert c1.shape == (40, 40)
    assert np.linalg.eigvalsh(c1).max() < -st.MARGIN
    assert np.linalg.eigvalsh(res.P1).min() > 0 and res.r1 > 0 and res.r2 > 0


def test_lemma2_values(lemma2_paper):
    # measured values (CLARABEL and SCS agree to 1e-7); a regression anchor
    assert lemma2_paper[CASE1].min_gamma == pytest.approx(1.31197, rel=1e-4)
    assert lemma2_paper[CASE2].min_gamma == pytest.approx(2.97497, rel=1e-4)


def test_lemma2_min_gamma_is_the_boundary(gains, lemma2_paper):
    g = lemma2_paper[CASE1].min_gamma
    above = st.lemma2(gains, *CASE1, gamma=g * 1.01)
    below = st.lemma2(gains, *CASE1, gamma=g * 0.99)
    assert above.feasible and above.min_gamma is None and above.gamma == pytest.approx(g * 1.01)
    assert not below.feasible and below.P1 is None


def test_lemma2_scs_agrees(gains, lemma2_paper):
    res = st.lemma2(gains, *CASE1, solver="scs")
    assert res.feasible and res.solver == "SCS"
    assert res.min_gamma == pytest.approx(lemma2_paper[CASE1].min_gamma, rel=1e-4)


def test_lemma2_without_plus_identity_is_feasibility_only(gains):
    res = st.lemma2(gains, *CASE2, strict_decrease=False)
    assert res.feasible and res.min_gamma is None


def test_huge_delay_reported_infeasible(gains):
    for solver in st.SOLVERS:
        res = st.lemma2(gains, 50.0, 0.1, solver=solver)
        assert not res.feasible and res.min_gamma is None and res.P1 is None, res.status
    assert not st.feasible_any_gamma(gains, 50.0, 0.1)[0]


def test_theorem1(gains):
    res = st.theorem1(gains)
    assert res.feasible, res.status
    assert math.isfinite(res.min_gamma) and res.min_gamma > 0
    assert res.gamma1 == res.gamma2 == res.min_gamma
    assert res.min_gamma == pytest.approx(6.0, rel=1e-4)
    m = st.theorem1_matrix(gains, res.P2, res.gamma1, res.gamma2)
    assert m.shape == (18, 18)
    assert np.linalg.eigvalsh(m).max() < -st.MARGIN
    assert np.linalg.eigvalsh(res.P2).min() > 0


def test_theorem1_tradeoff(gains):
    gamma1 = [0.5, 3.0, 6.0, 20.0]
    gamma2 = st.theorem1_tradeoff(gains, gamma1)
    assert gamma2[0] is None  # gamma1 below the tau -> X_d gain: infeasible at any gamma2
    finite = gamma2[1:]
    assert all(g is not None and g > 0 for g in finite)
    assert finite[0] > finite[1] > finite[2]  # more room on tau leaves less needed on z~
    assert finite[1] == pytest.approx(6.0, rel=1e-3)  # consistent with theorem1()


def test_max_feasible_t_max_monotone_and_reproducible(gains):
    t01 = st.max_feasible_t_max(gains, 0.1)
    t03 = st.max_feasible_t_max(gains, 0.3)
    assert st.max_feasible_t_max(gains, 0.1) == t01
    assert t01 >= t03 > 0
    assert t01 == pytest.approx(1.381, abs=2e-3) and t03 == pytest.approx(1.105, abs=2e-3)
    # both paper cases lie inside; the bracket is tight to within tol
    assert t01 > CASE1[0] and t03 > CASE2[0]
    assert st.feasible_any_gamma(gains, t03, 0.3)[0]
    assert not st.feasible_any_gamma(gains, t03 + 1e-3, 0.3)[0]
    # just inside the boundary Lemma 2 holds, with a gamma that blows up towards it
    near = st.lemma2(gains, t03 - 0.005, 0.3)
    assert near.feasible and near.min_gamma > 100
    assert not st.lemma2(gains, t03 + 1e-3, 0.3).feasible


def test_max_feasible_t_max_monotone_coarse(gains):
    values = [st.max_feasible_t_max(gains, r, tol=0.02) for r in (0.0, 0.3, 0.6, 0.9)]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))
    assert st.max_feasible_t_max(gains, 0.1, upper=0.3, tol=0.01) == 0.3


@pytest.mark.parametrize("case", [CASE1, CASE2])
def test_design_E_beats_paper_E(gains, lemma2_paper, case):
    des = st.design_E(gains, *case)
    assert des.feasible, des.status
    paper = lemma2_paper[case].min_gamma
    assert des.start_gamma == pytest.approx(paper, rel=1e-6)
    assert des.gamma <= paper
    assert des.gamma < 0.95 * paper  # the paper's E is feasible, not optimal
    # E is block-diagonal and usable as gains; the claim is re-verified from scratch
    assert np.all(des.E[:4, 4:] == 0) and np.all(des.E[4:, :4] == 0)
    designed = gains.replace(E_m=des.E_m, E_s=des.E_s)
    check = st.lemma2(designed, *case)
    assert check.feasible and check.min_gamma == pytest.approx(des.gamma, rel=1e-4)
    assert des.history == sorted(des.history, reverse=True)


def test_cli_json(capsys):
    assert st.main(["--t-max", "0.35", "--rate-max", "0.1", "--json", "--tol", "0.05"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "lemma2_feasible",
        "lemma2_min_gamma",
        "theorem1_min_gamma",
        "eig_A_plus_E",
        "max_feasible_t_max",
        "t_max",
        "rate_max",
        "solver",
    ):
        assert key in data
    assert (
        data["lemma2_feasible"] is True and data["t_max"] == 0.35 and data["solver"] == "CLARABEL"
    )
    assert all(len(p) == 2 and p[0] < 0 for p in data["eig_A_plus_E"])
    assert "t_rate" not in data and data["rate_max"] == 0.1


def test_cli_t_rate_is_an_alias_of_rate_max(monkeypatch):
    calls = []
    monkeypatch.setattr(st, "_report", lambda *a: calls.append(a) or {"solver_failed": []})
    for option in ("--rate-max", "--t-rate"):
        assert st.main(["--t-max", "0.35", option, "0.1", "--json"], out=lambda s: None) == 0
    assert len(calls) == 2 and calls[0] == calls[1] and calls[0][:2] == (0.35, 0.1)


def test_cli_module_and_table():
    out = subprocess.run(
        [sys.executable, "-m", "teleop_gym.stability", "--t-max", "0.8", "--rate-max", "0.3",
         "--json", "--tol", "0.1"],
        capture_output=True, text=True, check=True, timeout=60,
    ).stdout  # fmt: skip
    assert len(out.strip().splitlines()) == 1
    assert json.loads(out)["lemma2_min_gamma"] == pytest.approx(2.97497, rel=1e-4)
    lines = []
    st.main(["--t-max", "0.35", "--rate-max", "0.1", "--tol", "0.1"], out=lines.append)
    assert any(line.startswith("Lemma 2 min gamma") for line in lines)


@pytest.mark.parametrize(
    ("t_max", "rate_max", "word"),
    [
        (0.0, 0.1, "t_max"),
        (-1.0, 0.1, "t_max"),
        (math.inf, 0.1, "t_max"),
        (math.nan, 0.1, "t_max"),
        (0.35, 1.0, "rate_max"),
        (0.35, -0.1, "rate_max"),
        (0.35, math.nan, "rate_max"),
    ],
)
def test_bad_delay_bounds(gains, t_max, rate_max, word):
    with pytest.raises(ValueError, match=word):
        st.lemma2(gains, t_max, rate_max)
    with pytest.raises(ValueError, match=word):
        st.design_E(gains, t_max, rate_max)


def test_bad_arguments(gains):
    with pytest.raises(ValueError, match="MOSEK"):
        st.lemma2(gains, *CASE1, solver="MOSEK")
    with pytest.raises(ValueError, match="MOSEK"):
        st.theorem1(gains, solver="MOSEK")
    with pytest.raises(ValueError, match="gamma"):
        st.lemma2(gains, *CASE1, gamma=-1.0)
    with pytest.raises(ValueError, match="gamma1"):
        st.theorem1_tradeoff(gains, [0.0])
    with pytest.raises(ValueError, match="rate_max"):
        st.max_feasible_t_max(gains, 1.2)
    with pytest.raises(ValueError, match="E must be"):
        st.lemma2(gains, *CASE1, E=PAPER_E)
    with pytest.raises(SystemExit) as exc:  # a usage error now, exit status 2 (was ValueError)
        st.main(["--t-max", "-1", "--rate-max", "0.1"])
    assert exc.value.code == 2


# --- solver failure is not infeasibility -----------------------------------------------------


def _failing_solve(fail_for=None):
    """A stand-in for ``st._solve`` that fails for the solvers in ``fail_for`` (None: all)."""
    real = st._solve

    def solve(problem, solver):
        if fail_for is None or solver in fail_for:
            return "solver_error: injected failure", 0.0
        return real(problem, solver)

    return solve


@pytest.fixture
def fresh_cache():
    st.certificate.cache_clear()
    yield
    st.certificate.cache_clear()


def test_cli_scs_bound_is_not_zero(capsys):
    # The reported case: with SCS the first probes (T* = upper, T* = tol) end inaccurate, and
    # the old code called that infeasible: "feasible: true" together with a largest T* of 0.0.
    argv = ["--solver", "scs", "--t-max", "0.35", "--rate-max", "0.1", "--json",
            "--upper", "1.4", "--tol", "0.004"]  # fmt: skip
    assert st.main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["lemma2_feasible"] is True and data["lemma2_outcome"] == "feasible"
    assert data["lemma2_solver"] == "SCS"
    assert data["max_feasible_t_max_status"] == "ok" and data["solver_failed"] == []
    # whether SCS leaves some probes inaccurate (then answered by CLARABEL) depends on its
    # version (SCS 3.3.2 answers them all); the retry itself is tested with injected failures
    assert data["max_feasible_t_max"] == pytest.approx(1.381, abs=0.004)
    assert data["max_feasible_t_max"] >= data["t_max"]


def test_scs_probe_failure_is_retried(gains, monkeypatch):
    # A probe SCS cannot answer (SCS before 3.3.2 was inaccurate at these tiny T*; a failure is
    # injected here so the test does not depend on the version): old result 0.0
    # ("infeasible at tol"); CLARABEL decides.
    monkeypatch.setattr(st, "_solve", _failing_solve({"SCS"}))
    value, info = st.max_feasible_t_max(gains, 0.1, solver="scs", upper=0.004, tol=0.002,
                                        details=True)  # fmt: skip
    assert value == 0.004 and info["status"] == "ok"
    assert info["probes"] == [(0.004, "feasible", "CLARABEL")] and info["retried"] == 1


def test_failed_solver_retried_with_the_other(gains, lemma2_paper, monkeypatch):
    monkeypatch.setattr(st, "_solve", _failing_solve({"SCS"}))
    res = st.lemma2(gains, *CASE1, solver="scs")
    assert res.feasible and res.outcome == "feasible" and res.solver == "CLARABEL"
    assert "SCS failed" in res.status and "retried with CLARABEL" in res.status
    assert res.min_gamma == lemma2_paper[CASE1].min_gamma
    t1 = st.theorem1(gains, solver="scs")
    assert t1.feasible and t1.solver == "CLARABEL" and t1.min_gamma == pytest.approx(6.0, rel=1e-4)


def test_all_solvers_failing_is_reported_not_infeasible(gains, monkeypatch, fresh_cache, capsys):
    monkeypatch.setattr(st, "_solve", _failing_solve())
    res = st.lemma2(gains, *CASE1)
    assert not res.feasible and res.outcome == "solver_failed" and res.min_gamma is None
    assert "injected failure" in res.status and "retried with SCS" in res.status
    assert st.lemma2(gains, *CASE1, gamma=2.0).outcome == "solver_failed"
    ok, margin, info = st.feasible_any_gamma(gains, *CASE1, details=True)
    assert not ok and math.isnan(margin) and info["outcome"] == "solver_failed"
    assert st.theorem1(gains).outcome == "solver_failed"
    assert all(math.isnan(g) for g in st.theorem1_tradeoff(gains, [3.0, 6.0]))
    value, info = st.max_feasible_t_max(gains, 0.1, details=True)
    assert math.isnan(value) and info["status"] == "solver_failed"
    assert "solver failed at probe T* = 10" in info["reason"] and "unknown" in info["reason"]
    assert math.isnan(st.max_feasible_t_max(gains, 0.1))
    cert = st.certificate(*CASE1)
    assert cert["certified"] is None and cert["outcome"] == "solver_failed"
    assert "solver failed" in cert["reason"]
    # the CLI: no "feasible: false", no bound of 0, a warning on stderr
    assert st.main(["--t-max", "0.35", "--rate-max", "0.1", "--json", "--tol", "0.1"]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert data["lemma2_feasible"] is None and data["lemma2_outcome"] == "solver_failed"
    assert data["theorem1_feasible"] is None and data["max_feasible_t_max"] is None
    assert data["max_feasible_t_max_status"] == "solver_failed"
    assert "unknown" in data["max_feasible_t_max_note"]
    assert set(data["solver_failed"]) == {"lemma2", "theorem1", "max_feasible_t_max"}
    assert "solver failed" in captured.err
    lines = []
    st.main(["--t-max", "0.35", "--rate-max", "0.1", "--tol", "0.1"], out=lines.append)
    assert any(line.startswith("Lemma 2 feasible") and "unknown" in line for line in lines)


def test_bisection_stops_at_a_failed_probe(gains, monkeypatch):
    # fail both solvers at one probe in the middle of the bisection (T* = 1.8758125)
    real = st._any_gamma_once

    def once(A, E, t_max, rate_max, solver):
        if abs(t_max - 1.8758125) < 1e-9:
            return st._AnyGamma(False, math.nan, "solver_failed", "solver_error: injected",
                                solver, 0.0)  # fmt: skip
        return real(A, E, t_max, rate_max, solver)

    monkeypatch.setattr(st, "_any_gamma_once", once)
    value, info = st.max_feasible_t_max(gains, 0.1, details=True)
    assert math.isnan(value) and info["status"] == "solver_failed"
    t_last, outcome, solver = info["probes"][-1]
    assert t_last == pytest.approx(1.8758125) and (outcome, solver) == ("solver_failed", "CLARABEL")
    assert "1.87581" in info["reason"]


def test_inaccurate_status_is_not_infeasible_without_proof(gains, monkeypatch):
    # Every status degraded to "optimal_inaccurate": infeasibility is then no longer read off
    # the solver's optimum; it must come from the numpy-verified Farkas certificate.
    real = st._solve

    def inaccurate(problem, solver):
        status, elapsed = real(problem, solver)
        return status.replace("optimal", "optimal_inaccurate"), elapsed

    monkeypatch.setattr(st, "_solve", inaccurate)
    far = st.lemma2(gains, 50.0, 0.1, solver="scs")
    assert far.outcome == "infeasible" and not far.feasible
    assert "Farkas certificate" in far.status and "proof" in far.status
    ok, _, info = st.feasible_any_gamma(gains, 2.5, 0.1, details=True)
    assert not ok and info["outcome"] == "infeasible" and "Farkas" in info["status"]
    near = st.lemma2(gains, *CASE1)  # a verified certificate stands, whatever the status
    assert near.feasible and near.outcome == "feasible"


def test_solve_exception_is_a_failure():
    class Broken:
        status = None

        def solve(self, **_):
            raise RuntimeError("segfault-ish")

    status, elapsed = st._solve(Broken(), "CLARABEL")
    assert status.startswith("solver_error") and "RuntimeError" in status and elapsed >= 0


def test_farkas_certificate_is_a_proof(gains):
    A, E = gains.A_full(), gains.E_full()
    proved, slack, status, _ = st._farkas_3x3(A, E, 5.0, 0.1, "CLARABEL")
    assert proved and slack > 1e-6, status
    proved, slack, _, _ = st._farkas_3x3(A, E, *CASE1, "CLARABEL")
    assert not proved and slack < 0  # Lemma 2 holds there: no certificate can exist
    # the adjoint used to verify it: <Z, C1_3x3(x)> = <G, P1> + g1 r1 + g2 r2 for random data
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(24, 24))
    Z = Z @ Z.T
    P = rng.normal(size=(8, 8))
    P = P + P.T
    G, g1, g2 = st._c3_adjoint(A, E, Z, *CASE1)
    c3 = np.block(st._c1_blocks(A, E, P, 0.7, 1.3, None, *CASE1, 0.0, 3))
    assert np.sum(Z * c3) == pytest.approx(np.sum(G * P) + 0.7 * g1 + 1.3 * g2, rel=1e-12)


def test_cli_note_explains_bound_below_t_max(capsys):
    # T* just below the boundary 1.381: Lemma 2 feasible; with tol 0.1 the bisection's lower
    # estimate lies below T*, and the JSON says why
    assert st.main(["--t-max", "1.37", "--rate-max", "0.1", "--json", "--tol", "0.1"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["lemma2_feasible"] is True
    assert data["max_feasible_t_max"] < data["t_max"]
    assert "within the bisection tolerance" in data["max_feasible_t_max_note"]


# --- command-line values ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "value", "expected"),
    [
        ("--rate-max", "1.0", "[0, 1)"),
        ("--rate-max", "1.5", "[0, 1)"),
        ("--rate-max", "-0.1", "[0, 1)"),
        ("--rate-max", "nan", "[0, 1)"),
        ("--rate-max", "inf", "[0, 1)"),
        ("--rate-max", "fast", "[0, 1)"),
        ("--t-max", "0", "> 0"),
        ("--t-max", "-1", "> 0"),
        ("--t-max", "-inf", "> 0"),
        ("--t-max", "nan", "> 0"),
        ("--t-max", "inf", "> 0"),
        ("--t-max", "1e400", "> 0"),
        ("--t-max", "abc", "> 0"),
        ("--upper", "0", "> 0"),
        ("--upper", "-2", "> 0"),
        ("--upper", "nan", "> 0"),
        ("--upper", "inf", "> 0"),
        ("--upper", "ten", "> 0"),
        ("--tol", "0", "> 0"),
        ("--tol", "-0.01", "> 0"),
        ("--tol", "nan", "> 0"),
        ("--tol", "inf", "> 0"),
        ("--tol", "x", "> 0"),
        ("--tol", "20", "tol < upper"),
        ("--solver", "mosek", "CLARABEL"),
    ],
)
def test_cli_bad_values_are_usage_errors(capsys, monkeypatch, option, value, expected):
    monkeypatch.setattr(st, "_report", lambda *a: pytest.fail("must not solve"))
    argv = {"--t-max": "0.35", "--rate-max": "0.1"}
    argv[option] = value
    with pytest.raises(SystemExit) as exc:  # "--opt=value": argparse reads "-inf" as an option
        st.main([f"{key}={item}" for key, item in argv.items()])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage:") and "Traceback" not in err
    assert f"argument {option}" in err and value in err and expected in err


def test_cli_bad_value_subprocess():
    proc = subprocess.run(
        [sys.executable, "-m", "teleop_gym.stability", "--t-max", "0.35", "--rate-max", "1.0"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert (
        "argument --rate-max/--t-rate: invalid value '1.0': expected T+, a number in [0, 1)"
        in proc.stderr
    )


# --- cached certificate -------------------------------------------------------------------------


def _counting_solve(monkeypatch):
    calls = []
    real = st._solve

    def solve(problem, solver):
        calls.append(solver)
        return real(problem, solver)

    monkeypatch.setattr(st, "_solve", solve)
    return calls


def test_certificate_paper_cases(fresh_cache, lemma2_paper):
    for case in (CASE1, CASE2):
        cert = st.certificate(*case)
        assert {"certified", "t_max", "rate_max", "min_gamma", "reason"} <= set(cert)
        assert cert["certified"] is True and cert["outcome"] == "feasible"
        assert (cert["t_max"], cert["rate_max"]) == case
        assert cert["min_gamma"] == lemma2_paper[case].min_gamma
        assert "Lemma 2 holds" in cert["reason"]
    far = st.certificate(50.0, 0.1)
    assert far["certified"] is False and far["min_gamma"] is None
    assert "does not hold" in far["reason"]


def test_certificate_is_cached(fresh_cache, monkeypatch):
    calls = _counting_solve(monkeypatch)
    first = st.certificate(*CASE1)
    n = len(calls)
    assert n >= 1
    for _ in range(5):  # an env built many times, with equal but new gains objects
        again = st.certificate(0.35, 0.1 + 1e-15, Gains.paper())
        assert again == first
    assert len(calls) == n
    again["certified"] = "mutated"  # the caller's copy, not the cache
    assert st.certificate(*CASE1)["certified"] is True
    other = Gains.paper(Kd=np.diag([7.0, 2.0]))
    assert st.certificate(*CASE1, gains=other)["certified"] is True
    assert len(calls) > n  # other gains: solved anew
    assert st.certificate.cache_info().hits >= 6


def test_certificate_no_delay_without_solve(fresh_cache, monkeypatch):
    monkeypatch.setattr(st, "_solve", lambda *a: pytest.fail("T* = 0 must not solve"))
    cert = st.certificate(0.0, 0.0)
    assert cert["certified"] is True and cert["solve_time_s"] == 0.0
    assert "no delay" in cert["reason"]


@pytest.mark.parametrize(
    ("t_max", "rate_max", "word"),
    [
        (-0.1, 0.1, "t_max"),
        (math.nan, 0.1, "t_max"),
        (math.inf, 0.1, "t_max"),
        ("soon", 0.1, "t_max"),
        (0.35, 1.0, "rate_max"),
        (0.35, -0.5, "rate_max"),
        (0.35, math.nan, "rate_max"),
    ],
)
def test_certificate_bad_bounds(t_max, rate_max, word):
    with pytest.raises(ValueError, match=word):
        st.certificate(t_max, rate_max)


def test_certificate_bad_gains():
    with pytest.raises(ValueError, match="gains must be"):
        st.certificate(*CASE1, gains={"Kp": 6.0})


def test_import_does_not_load_cvxpy():
    code = "import sys, teleop_gym.stability; print('cvxpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60).stdout  # fmt: skip
    assert out.strip() == "False"
