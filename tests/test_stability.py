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
    assert st.main(["--t-max", "0.35", "--t-rate", "0.1", "--json", "--tol", "0.05"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in (
        "lemma2_feasible",
        "lemma2_min_gamma",
        "theorem1_min_gamma",
        "eig_A_plus_E",
        "max_feasible_t_max",
        "t_max",
        "t_rate",
        "solver",
    ):
        assert key in data
    assert (
        data["lemma2_feasible"] is True and data["t_max"] == 0.35 and data["solver"] == "CLARABEL"
    )
    assert all(len(p) == 2 and p[0] < 0 for p in data["eig_A_plus_E"])


def test_cli_module_and_table():
    out = subprocess.run(
        [sys.executable, "-m", "teleop_gym.stability", "--t-max", "0.8", "--t-rate", "0.3",
         "--json", "--tol", "0.1"],
        capture_output=True, text=True, check=True, timeout=60,
    ).stdout  # fmt: skip
    assert len(out.strip().splitlines()) == 1
    assert json.loads(out)["lemma2_min_gamma"] == pytest.approx(2.97497, rel=1e-4)
    lines = []
    st.main(["--t-max", "0.35", "--t-rate", "0.1", "--tol", "0.1"], out=lines.append)
    assert any(line.startswith("Lemma 2 min gamma") for line in lines)


@pytest.mark.parametrize(
    ("t_max", "t_rate", "word"),
    [
        (0.0, 0.1, "t_max"),
        (-1.0, 0.1, "t_max"),
        (math.inf, 0.1, "t_max"),
        (math.nan, 0.1, "t_max"),
        (0.35, 1.0, "t_rate"),
        (0.35, -0.1, "t_rate"),
        (0.35, math.nan, "t_rate"),
    ],
)
def test_bad_delay_bounds(gains, t_max, t_rate, word):
    with pytest.raises(ValueError, match=word):
        st.lemma2(gains, t_max, t_rate)
    with pytest.raises(ValueError, match=word):
        st.design_E(gains, t_max, t_rate)


def test_bad_arguments(gains):
    with pytest.raises(ValueError, match="MOSEK"):
        st.lemma2(gains, *CASE1, solver="MOSEK")
    with pytest.raises(ValueError, match="MOSEK"):
        st.theorem1(gains, solver="MOSEK")
    with pytest.raises(ValueError, match="gamma"):
        st.lemma2(gains, *CASE1, gamma=-1.0)
    with pytest.raises(ValueError, match="gamma1"):
        st.theorem1_tradeoff(gains, [0.0])
    with pytest.raises(ValueError, match="t_rate"):
        st.max_feasible_t_max(gains, 1.2)
    with pytest.raises(ValueError, match="E must be"):
        st.lemma2(gains, *CASE1, E=PAPER_E)
    with pytest.raises(ValueError, match="t_max"):
        st.main(["--t-max", "-1", "--t-rate", "0.1"])
