# Independent checks of the LMI certificates: matrices built here from the paper, not the module's.
"""Independent checks of :mod:`teleop_gym.stability`.

Nothing here uses the module's block builders (``_c1_blocks``, ``_thm1_blocks``,
``lemma2_matrix``, ``theorem1_matrix``) nor the matrices of ``Gains`` (``A_full``, ``A_e``, ...):
every matrix is written out below from the paper's eqs (20)-(30), (33), (40) and the errata of
docs/design.md section 7, with numpy. Only the module's *answers* (gammas, certificates) are
compared.

* Theorem 1: LMI (33) with ``gamma1 = gamma2 = gamma`` is the bounded-real lemma of
  ``dX = A_e X + [B_e D_e] w``, output ``X`` (``C = I``, ``D = 0``), so its minimal gamma is the
  H-infinity norm ``max_w sigma_max((jw I - A_e)^-1 [B_e D_e])``. That norm is computed here by a
  frequency sweep (w = 0 plus 4001 log-spaced points on [1e-4, 1e4] rad/s, refined with scipy's
  bounded scalar minimiser between the neighbours of the best grid point): no cvxpy. Tolerance:
  the LMI gamma is a verified upper bound (a strict LMI holds), so ``norm <= gamma`` and
  ``(gamma - norm) / norm < 1e-5`` (measured 5e-7 for both gain sets: the module's margins).
* Lemma 2 (corrected: block (3,3) ``psi_2``, block (4,4) ``-gamma^2 T*^-1 I``, ``Xi + I``)
  is assembled here in a *different order of the variables*, ``(d, w4, z~, w3, w2)`` instead of
  ``(z~, w2, w3, w4, d)`` (a congruence by a permutation, so the same LMI), and its gamma is
  minimised directly in ``g = gamma^2`` (the module maximises ``1/gamma^2`` in scaled
  variables). Compared with the module's minimal gamma to ``rel 1e-5`` (measured about 1e-6;
  the module's gamma is slightly larger because of its verification margins).

Deliberate errors tried (temporarily, in ``teleop_gym/stability.py``, then reverted); each
made these tests fail:

* ``_c1_blocks``, block (3,3) ``psi_1`` instead of ``psi_2`` (the paper's misprint): module min
  gamma case 1 1.31197 -> 1.19850, case 2 2.97497 -> 1.56580; all three
  ``test_lemma2_min_gamma_own_construction`` and all three
  ``test_module_certificate_in_own_matrix`` cases fail.
* ``_c1_blocks``, block (4,4) ``-g I`` instead of ``-g T*^-1 I``: case 1 -> 1.36076, case 2 ->
  3.03127; the three ``test_lemma2_min_gamma_own_construction`` cases fail (the certificates,
  now conservative, still pass the own matrix: that test alone would not see this error).
* ``_thm1_blocks``, block (1,1) without ``+ I``: Theorem 1 gamma 6.0 -> 0.0052; and
  ``P2 D_e`` replaced by ``0.5 P2 D_e`` (and its transpose): 6.0 -> 3.4641; both
  ``test_theorem1_gamma_is_hinf_norm`` cases fail each time.
"""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from teleop_gym import stability as st
from teleop_gym.control.gains import Gains

cp = pytest.importorskip("cvxpy")

I2, Z2 = np.eye(2), np.zeros((2, 2))

# eq (40)
MBAR = np.diag([1.5, 0.5])
BBAR = np.diag([1.5, 0.5])
KP = np.diag([6.0, 2.0])
KD = np.diag([6.0, 2.0])
# E_m = E_s of section 5, state order (q1, q2, dq1, dq2)
E_HALF = np.array(
    [
        [-0.3196, 0.0, 0.2615, 0.0],
        [0.0, -0.3196, 0.0, 0.2615],
        [0.2635, 0.0, -0.3031, 0.0],
        [0.0, 0.2635, 0.0, -0.3031],
    ]
)
# a second, asymmetric gain set: Mbar_s != Mbar_m makes the Mbar_m / Mbar_s errata visible
MBAR_S2 = np.diag([2.0, 0.8])
BBAR_S2 = np.diag([1.0, 0.4])

CASE1 = (0.35, 0.1)
CASE2 = (0.8, 0.3)


def _blkdiag(a, b):
    out = np.zeros((a.shape[0] + b.shape[0], a.shape[1] + b.shape[1]))
    out[: a.shape[0], : a.shape[1]] = a
    out[a.shape[0] :, a.shape[1] :] = b
    return out


def _predictor_A(mbar, bbar):
    """A_i of (20)(21): [[0, I], [-Mbar^-1 Kp, -Mbar^-1 (Bbar + Kd)]]."""
    mi = np.linalg.inv(mbar)
    return np.block([[Z2, I2], [-mi @ KP, -mi @ (bbar + KD)]])


def _error_dynamics(mbar_s=MBAR, bbar_s=BBAR):
    """A = diag(A_m, A_s), E = diag(E_m, E_s) of (24)."""
    A = _blkdiag(_predictor_A(MBAR, BBAR), _predictor_A(mbar_s, bbar_s))
    return A, _blkdiag(E_HALF, E_HALF)


def _eq30(mbar_s=MBAR, bbar_s=BBAR):
    """A_e, B_e, D_e of (30), errata fixed: A_e (2,3) = +Mbar_s^-1 Kp, D_e (2,2) = Mbar_s^-1 Kd."""
    mi, si = np.linalg.inv(MBAR), np.linalg.inv(mbar_s)
    Ae = np.block(
        [
            [-mi @ (BBAR + KD), mi @ KD, -mi @ KP],
            [si @ KD, -si @ (bbar_s + KD), si @ KP],
            [I2, -I2, Z2],
        ]
    )
    Be = np.block([[mi, Z2], [Z2, si], [Z2, Z2]])
    De = np.block([[Z2, Z2, mi @ KP, mi @ KD], [si @ KP, si @ KD, Z2, Z2], [Z2, Z2, Z2, Z2]])
    return Ae, Be, De


def _gains(asymmetric):
    return Gains.paper(Mbar_s=MBAR_S2, Bbar_s=BBAR_S2) if asymmetric else Gains.paper()


# --- Theorem 1 vs a frequency sweep ------------------------------------------------------------


def _sigma_max(A, B, w):
    return float(
        np.linalg.svd(np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B), compute_uv=False)[0]
    )


def _hinf_sweep(A, B):
    """max over w >= 0 of sigma_max((jw I - A)^-1 B), A Hurwitz: grid, then local refinement."""
    assert np.linalg.eigvals(A).real.max() < 0
    ws = np.concatenate([[0.0], np.logspace(-4, 4, 4001)])
    values = np.array([_sigma_max(A, B, w) for w in ws])
    k = int(values.argmax())
    best_w, best = float(ws[k]), float(values[k])
    lo, hi = ws[max(k - 1, 0)], ws[min(k + 1, len(ws) - 1)]
    res = minimize_scalar(
        lambda w: -_sigma_max(A, B, w), bounds=(lo, hi), method="bounded", options={"xatol": 1e-12}
    )
    if -res.fun > best:
        best_w, best = float(res.x), float(-res.fun)
    return best, best_w


@pytest.mark.parametrize("asymmetric", [False, True], ids=["paper", "asymmetric"])
def test_theorem1_gamma_is_hinf_norm(asymmetric):
    Ae, Be, De = _eq30(*((MBAR_S2, BBAR_S2) if asymmetric else ()))
    norm, w_peak = _hinf_sweep(Ae, np.hstack([Be, De]))
    res = st.theorem1(_gains(asymmetric))
    assert res.feasible, res.status
    gamma = res.min_gamma
    assert norm <= gamma  # a verified strict bounded-real LMI bounds the norm from above
    assert (gamma - norm) / norm < 1e-5, (gamma, norm, w_peak)
    if not asymmetric:
        assert norm == pytest.approx(6.0, rel=1e-9)  # attained at w -> 0 for eq (40)


# --- Lemma 2 by an own construction ------------------------------------------------------------


def _lemma2_own(A, E, t_max, rate_max, P, r1, r2, g, eye, zero):
    """Corrected (26)-(28) in the variable order (d, w4, z~, w3, w2); works for numpy and cvxpy.

    The module's order is (z~, w2, w3, w4, d) with diagonal blocks
    (Xi + I, psi_1, psi_2, -g T*^-1 I, -g I); here the rows and columns are permuted.
    """
    c = t_max / (1 - rate_max) + t_max
    xi = (A + E).T @ P + P @ (A + E) + t_max * r1 * (A.T @ A) + c * r2 * (E.T @ E) + eye
    psi_1 = -r1 * (1 - rate_max) / t_max * eye
    psi_2 = -r2 * (1 - rate_max) ** 2 / t_max * eye
    pe, ep = P @ E, E.T @ P
    return [
        [-g * eye, zero, P, zero, zero],  # d
        [zero, -(g / t_max) * eye, ep, zero, zero],  # w4 (block 4 of the paper)
        [P, pe, xi, pe, pe],  # z~
        [zero, zero, ep, psi_2, zero],  # w3 (block 3: psi_2, the erratum)
        [zero, zero, ep, zero, psi_1],  # w2 (block 2: psi_1)
    ]


def _min_gamma_own(A, E, t_max, rate_max, eps=1e-9):
    n = A.shape[0]
    eye, zero = np.eye(n), np.zeros((n, n))
    P = cp.Variable((n, n), symmetric=True)
    r1, r2, g = cp.Variable(), cp.Variable(), cp.Variable()
    M = cp.bmat(_lemma2_own(A, E, t_max, rate_max, P, r1, r2, g, eye, zero))
    cons = [(M + M.T) / 2 << -eps * np.eye(5 * n), P >> eps * eye, r1 >= eps, r2 >= eps]
    prob = cp.Problem(cp.Minimize(g), cons)
    prob.solve(solver="CLARABEL")
    assert prob.status in ("optimal", "optimal_inaccurate"), prob.status
    return math.sqrt(float(g.value))


LEMMA2_CASES = [
    pytest.param(CASE1, False, 1.312, id="case1"),
    pytest.param(CASE2, False, 2.975, id="case2"),
    pytest.param(CASE1, True, None, id="case1-asymmetric"),
]


@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
@pytest.mark.parametrize(("case", "asymmetric", "known"), LEMMA2_CASES)
def test_lemma2_min_gamma_own_construction(case, asymmetric, known):
    A, E = _error_dynamics(*((MBAR_S2, BBAR_S2) if asymmetric else ()))
    own = _min_gamma_own(A, E, *case)
    res = st.lemma2(_gains(asymmetric), *case)
    assert res.feasible, res.status
    assert res.min_gamma == pytest.approx(own, rel=1e-5)
    assert own <= res.min_gamma * (1 + 1e-7)  # the module's verified gamma is not below the inf
    if known is not None:
        assert round(own, 3) == known and round(res.min_gamma, 3) == known


@pytest.mark.parametrize(("case", "asymmetric", "known"), LEMMA2_CASES)
def test_module_certificate_in_own_matrix(case, asymmetric, known):
    """The module's (P1, r1, r2, gamma) make the independently built matrix negative definite."""
    A, E = _error_dynamics(*((MBAR_S2, BBAR_S2) if asymmetric else ()))
    res = st.lemma2(_gains(asymmetric), *case)
    assert res.feasible, res.status
    n = A.shape[0]
    M = np.block(
        _lemma2_own(
            A, E, *case, res.P1, res.r1, res.r2, res.min_gamma**2, np.eye(n), np.zeros((n, n))
        )
    )
    assert np.allclose(M, M.T)
    assert np.linalg.eigvalsh(M).max() < 0
    assert np.linalg.eigvalsh(res.P1).min() > 0 and res.r1 > 0 and res.r2 > 0


def test_own_matrices_by_hand():
    """Sanity of the matrices built here: eigenvalues known in closed form for eq (40)."""
    A, E = _error_dynamics()
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A).real), [-4] * 4 + [-1] * 4, atol=1e-9)
    assert np.linalg.eigvals(A + E).real.max() < 0  # Lemma 2's assumption
    Ae, _, _ = _eq30()
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(Ae).real), [-8, -8, -1, -1, -1, -1], atol=1e-7
    )
