"""The proof of ``sampled.stability`` (docs/derivation.md §17): robust to tiny changes of the
design's numbers, the SDP fallback proves what the Lyapunov candidates cannot, a box without
one common P is proved in pieces, and a proved bound of ρ is never below a computed ρ.

References are independent of the proof: spectral radii from numpy's eigenvalues of the loop
built with scipy's matrix exponential (not the power series the proof uses), on grids finer
than the evidence grid of the stage.
"""

from __future__ import annotations

import math
import tomllib
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pamcert.certificate.sampled as sl
from pamcert.certificate.exact import lmi_residual_positive_exact, lmi_verify_exact
from pamcert.certificate.local_bound import local_bound_inputs
from pamcert.design.loader import load_design
from pamcert.pipeline import certify
from pamcert.sweep.points import design_of_point

ROOT = Path(__file__).resolve().parents[1]
CERTIFIED = ROOT / "examples" / "certified.toml"
TABLE2 = ROOT / "examples" / "paper_table2.toml"


def _maps(d, r, P=None):
    """The controller maps for the main LMI's P (or another P), as the pipeline builds them."""
    _, law, _, _ = local_bound_inputs(d, r.model, r.tightening, r.terminal,
                                      r.lmi.P if P is None else P)
    return sl.controller_maps(d, r.model, law.K0), law.K0


def _bandwidth_design(omega_c: float, omega_o: float):
    """A point of examples/sweep_bandwidth.toml: the certified example in bandwidth form."""
    with CERTIFIED.open("rb") as f:
        base = tomllib.load(f)
    return design_of_point(base, {"gains.omega_c": f"{omega_c} rad/s",
                                  "gains.omega_o": f"{omega_o} rad/s"})


def _loop_rhos(maps, box, T, n: int) -> np.ndarray:
    """ρ of the loop on an n × n grid of the box, exact hold by scipy's expm."""
    out = []
    for a in np.linspace(box.a_lo, box.a_hi, n):
        for b in np.linspace(box.beta_lo, box.beta_hi, n):
            M = sl.sampled_loop(maps, a, b, T).M_loop
            out.append(float(np.max(np.abs(np.linalg.eigvals(M)))))
    return np.array(out)


def _rho_change_first_order(maps0, maps1, box, T) -> float:
    """max over the stage's 5 × 5 evidence grid of the first-order change of the dominant
    eigenvalue's modulus, |Re(z̄ yᴴ ΔM x)| / (|z| |yᴴ x|) with x, y its right and left
    eigenvectors and ΔM = M₁ − M₀ (perturbation theory of a simple eigenvalue): the change
    of ρ_max to first order."""
    worst = 0.0
    for a in np.linspace(box.a_lo, box.a_hi, 5):
        for b in np.linspace(box.beta_lo, box.beta_hi, 5):
            zoh = sl.plant_zoh_series(a, T)
            M0 = sl.sampled_loop(maps0, a, b, T, zoh=zoh).M_loop
            M1 = sl.sampled_loop(maps1, a, b, T, zoh=zoh).M_loop
            ev, X = np.linalg.eig(M0)
            evl, Y = np.linalg.eig(M0.conj().T)
            k = int(np.argmax(np.abs(ev)))
            j = int(np.argmin(np.abs(evl.conj() - ev[k])))
            x, y = X[:, k], Y[:, j]
            dz = np.vdot(y, (M1 - M0) @ x) / np.vdot(y, x)
            worst = max(worst, abs(float(np.real(np.conj(ev[k]) * dz))) / abs(ev[k]))
    return worst


@pytest.mark.parametrize("path", [CERTIFIED, TABLE2], ids=["certified", "paper_table2"])
def test_status_survives_a_1e_9_change_of_the_main_lmi_P(path):
    """A relative change of 1e-9 of the main LMI's P (far below anything the design means)
    moves K0 through the ill-conditioned QP (cond(P) ~ 1e10), hence the loop; the check keeps
    its status, and its margin 1 − ρ_max moves by no more than the first-order change of the
    dominant eigenvalues allows (2× for the second-order terms and a switch of the worst grid
    point, plus 1e-12 for the float noise of eig on these ~1-norm matrices)."""
    d = load_design(path)
    r = certify(d, simulate=False)
    c0 = next(c for c in r.checks if c.id == "sampled.stability")
    assert c0.status == "pass"
    maps0, _ = _maps(d, r)
    box = sl.parameter_box(d)
    rng = np.random.default_rng(18)
    for _ in range(3):
        P = r.lmi.P * (1.0 + 1e-9 * rng.standard_normal(r.lmi.P.shape))
        P = 0.5 * (P + P.T)
        maps1, K0 = _maps(d, r, P)
        res, checks = sl.sampled_stability(d, r.model, K0)
        assert checks[0].status == "pass", checks[0].message
        assert res.proved and res.slack > 0
        tol = 2.0 * _rho_change_first_order(maps0, maps1, box, float(d.T)) + 1e-12
        assert abs(checks[0].margin - c0.margin) <= tol


def test_sdp_proves_a_point_the_lyapunov_candidates_cannot():
    """(ω_c, ω_o) = (12.3, 3.15) rad/s, one of the slow-observer points of the sweep map: ρ is
    below 1 (0.997) but no Lyapunov candidate of the mean corner plant proves it; the SDP's
    common P does, with one P for the whole box, and the proved bound of ρ is above every ρ
    computed independently on a 9 × 9 grid."""
    d = _bandwidth_design(12.3, 3.15)
    r = certify(d, simulate=False)
    maps, _ = _maps(d, r)
    box = sl.parameter_box(d)
    T = float(d.T)
    lyap = sl.robust_stability(maps, box, T, sdp=False, split_depth=0)
    assert not lyap.proved and lyap.rho_max < 1.0
    res = sl.robust_stability(maps, box, T)
    assert res.proved and res.method == "sdp" and res.pieces == 1
    rhos = _loop_rhos(maps, box, T, 9)
    assert rhos.max() < 1.0 - res.slack
    assert res.rate < 1.0 and res.lambda_min > 0 and res.lambda_max > res.lambda_min
    c = next(c for c in r.checks if c.id == "sampled.stability")
    assert c.status == "pass" and "SDP" in c.message


def test_a_box_without_one_common_P_is_proved_in_pieces():
    """(ω_c, ω_o) = (1, 3.15) rad/s: ρ = 0.9997 and the SDP finds no common P for the whole box
    (infeasible at both rates), but each half in a1 has one; the proved bound still dominates
    the independently computed ρ."""
    d = _bandwidth_design(1.0, 3.154)
    r = certify(d, simulate=False)
    maps, _ = _maps(d, r)
    box = sl.parameter_box(d)
    T = float(d.T)
    whole = sl.robust_stability(maps, box, T, split_depth=0)
    assert not whole.proved and whole.rho_max < 1.0
    assert "not proved" in whole.message
    res = sl.robust_stability(maps, box, T)
    assert res.proved and res.pieces >= 2
    assert _loop_rhos(maps, box, T, 9).max() < 1.0 - res.slack


def test_exact_check_rejects_a_contraction_that_does_not_hold():
    """The exact check is not a rubber stamp: the shipped design's best candidate with the
    decrease c doubled beyond its float value (so r² = 1 − c is below the true contraction
    of P at the corners) is refused at a corner."""
    d = load_design(CERTIFIED)
    r = certify(d, simulate=False)
    maps, _ = _maps(d, r)
    box = sl.parameter_box(d)
    T = float(d.T)
    Ms, E = sl.stability._corner_matrices(maps, box, T)
    eps = float(np.linalg.norm(E))
    method, P, sc = next(sl.stability._candidates(Ms, 0.99, eps, {"sdp": "", "sdp_tried": False},
                                        sdp=False))
    assert sl.stability._verify_exact(P, Ms, sc, eps, box.corners()) == ""
    too_much = sl.stability._Score(c=4.0 * sc.c / 3.0 * 1.5, lam_lo=sc.lam_lo, lam_hi=sc.lam_hi,
                         slack=sc.slack)
    assert "not verified exactly" in sl.stability._verify_exact(P, Ms, too_much, eps, box.corners())
    wrong_lambda = sl.stability._Score(c=sc.c, lam_lo=sc.lam_hi, lam_hi=sc.lam_hi, slack=sc.slack)
    assert "lambda_min" in sl.stability._verify_exact(P, Ms, wrong_lambda, eps, box.corners())


@settings(max_examples=200, deadline=None)
@given(c=st.floats(1e-6, 1.0), s=st.floats(0.0, 0.999))
def test_exact_box_slack_agrees_with_the_float_formula(c, s):
    """r + s < 1 with r = √(1 − c), decided in rationals without square roots, agrees with the
    float formula wherever the float value is not within rounding (1e-9) of the boundary."""
    lam_lo = 1.0
    eps = s                      # s² = ε² λ̄/λ_ with λ̄ = λ_ = 1
    f = 1.0 - math.sqrt(1.0 - c) - s
    if abs(f) < 1e-9:
        return
    assert sl.stability._box_slack_positive(c, eps, lam_lo, 1.0) == (f > 0)


@pytest.mark.parametrize(("lam_lo", "lam_hi", "proved"),
                         [(1.0, 9.0, True), (1.0, 16.0, False), (4.0, 64.0, False),
                          (1.0, 36.0, False), (2.0, 2.0, True)])
def test_exact_box_slack_uses_the_condition_number_of_P(lam_lo, lam_hi, proved):
    """The remainder is bounded in the P-norm by ε √(λ̄/λ_) (‖Δ‖_P ≤ ‖Δ‖₂ √(λ_max/λ_min)).
    Hand cases with exact dyadic inputs: c = 3/4 gives r = √(1 − c) = 1/2 and ε = 1/8, so
    s = √(λ̄/λ_)/8 is 3/8 (ratio 9: r + s = 7/8 < 1), exactly 1/2 (ratio 16, also at λ_ = 4:
    r + s = 1, not < 1: refused), 3/4 (ratio 36: refused) and 1/8 (ratio 1). The answers are
    decided in rationals, so no tolerance enters; the ratio taken upside down (s = ε √(λ_/λ̄))
    would accept ratios 16 and 36."""
    assert sl.stability._box_slack_positive(0.75, 0.125, lam_lo, lam_hi) is proved


def test_float_score_by_hand():
    """P = diag(1, 4) and one corner M = I/2: MᵀPM = P/4, so the best contraction is
    c_f = 3/4 and the exact check asks for c = (3/4) c_f = 9/16 (a 16-bit dyadic, kept
    exactly). λ_ and λ̄ must bracket the eigenvalues 1 and 4 of P, so λ̄/λ_ ≥ 4, and the slack
    is 1 − √(1 − c) − ε √(λ̄/λ_) = 1 − √7/4 − ε √(λ̄/λ_): the remainder's P-norm grows with the
    condition number. The float formula has a few roundings of relative 1e-16, amplified by
    the cancellation 1/slack ≈ 20: 1e-13 is far above that and far below the change an
    inverted ratio would make (√(λ_/λ̄) ≤ 1/2 instead of √(λ̄/λ_) ≥ 2)."""
    P = np.diag([1.0, 4.0])
    eps = 0.1
    sc = sl.stability._float_score(P, [0.5 * np.eye(2)], eps)
    assert sc is not None
    assert sc.c == 0.5625 and 0.0 < sc.lam_lo <= 1.0 and sc.lam_hi >= 4.0
    want = 1.0 - math.sqrt(7.0) / 4.0 - eps * math.sqrt(sc.lam_hi / sc.lam_lo)
    assert want > 0 and sc.slack == pytest.approx(want, rel=1e-13)
    # a remainder that eats the whole decrease leaves no score at all
    assert sl.stability._float_score(P, [0.5 * np.eye(2)], 0.2) is None


def _linear_interpolation_error(f, a_lo, a_hi, n=81):
    """max over a grid of |f(a) − linear interpolation of f between a_lo and a_hi|."""
    f_lo, f_hi = f(a_lo), f(a_hi)
    worst = np.zeros_like(f_lo)
    for a in np.linspace(a_lo, a_hi, n):
        s = (a - a_lo) / (a_hi - a_lo)
        worst = np.maximum(worst, np.abs(f(a) - ((1.0 - s) * f_lo + s * f_hi)))
    return worst


@pytest.mark.parametrize("box", [
    "certified",
    sl.ParameterBox(a_lo=10.0, a_hi=50.0, beta_lo=0.04, beta_hi=0.06, theta_op=0.1, u_op=1.0),
])
def test_interpolation_remainder_covers_the_true_interpolation_error(box):
    """The remainder E bounds M(a1, b0') minus the bilinear interpolation of the corners. The
    reference is the exact hold by scipy's expm (not the power series of the proof), sampled
    on a grid of a1: for the Φ entries directly, for b0' Γ through its worst b0' = β̄ (the
    interpolation in b0' is exact, b0' Γ is linear in b0'). The expm values carry ~1e-16
    absolute error, below the 64-ulp allowance E contains. Linear interpolation of a smooth
    f errs by up to (Δa)²/8 max|f''|, attained at the midpoint when f'' is nearly constant:
    for Φ11 = cos(√a T), f'' = T⁴/12 + O(T⁶ a), so the bound is attained within 1 %
    (T² a_max/10 < 3e-3 relative variation of f''). (Δa)/8 instead of (Δa)²/8 would be below
    the true error for Δa > 1 (the certified box has Δa = 2.6)."""
    if box == "certified":
        box = sl.parameter_box(load_design(CERTIFIED))
    T = 0.01
    K_u = np.zeros(16)
    j = sl.LOOP_STATES[2]
    K_u[j] = 1.0
    E = sl.stability._interpolation_remainder(box, T, K_u)
    err_phi = _linear_interpolation_error(lambda a: sl.plant_zoh(a, T)[0], box.a_lo, box.a_hi)
    err_gam = box.beta_hi * _linear_interpolation_error(lambda a: sl.plant_zoh(a, T)[1],
                                                        box.a_lo, box.a_hi)
    assert np.all(err_phi <= E[0:2, 0:2])
    assert np.all(err_gam <= E[0:2, 2])
    assert err_phi[0, 0] >= 0.99 * E[0, 0] - 64 * np.finfo(float).eps * 2


def test_residual_only_check_agrees_with_the_full_one():
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = 0.3 * rng.standard_normal((5, 5))
        G = rng.standard_normal((5, 5))
        P = G @ G.T + 0.5 * np.eye(5)
        Q = float(rng.uniform(0.0, 0.3)) * np.eye(5)
        full = lmi_verify_exact(A, P, Q)[1]
        alone = lmi_residual_positive_exact(A, P, Q)
        assert alone.positive_definite == full.positive_definite
    assert not lmi_residual_positive_exact(np.eye(2), np.eye(2), np.full((2, 2), np.nan)
                                           ).positive_definite


def test_rounding_grids_are_exact():
    """P on its grid is exactly symmetric and c P is exact for a 16-bit c (the exact check
    reads Q = c P as the product it stands for)."""
    rng = np.random.default_rng(5)
    G = rng.standard_normal((14, 14)) * np.exp2(rng.integers(-30, 30, (14, 1)))
    P = sl.stability._rounded(G @ G.T)
    assert np.array_equal(P, P.T)
    c = math.ldexp(40503, -23)
    Q = c * P
    assert all(Fraction(q) == Fraction(c) * Fraction(p)
               for q, p in zip(Q.ravel(), P.ravel(), strict=True))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shift=st.floats(-2.0, 2.0),
       log_cond=st.floats(0.0, 14.0))
def test_congruence_test_never_accepts_what_ldl_refuses(seed, shift, log_cond):
    """The congruence shortcut is sufficient only: on symmetric matrices from well to badly
    conditioned, definite or not, a True of the shortcut is always a True of the exact LDLᵀ,
    and the combined test equals the LDLᵀ's answer."""
    from pamcert.certificate.exact import (
        _congruence_dominant,
        dyadic,
        positive_definite_exact,
        positive_definite_float_exact,
    )

    rng = np.random.default_rng(seed)
    Qm, _ = np.linalg.qr(rng.standard_normal((8, 8)))
    ev = np.logspace(0.0, -log_cond, 8) + shift * 10.0 ** (-log_cond)
    S = (Qm * ev) @ Qm.T
    S = 0.5 * (S + S.T)
    ints, _ = dyadic(S)
    ldl = positive_definite_exact(S).positive_definite
    if _congruence_dominant(ints):
        assert ldl
    assert positive_definite_float_exact(S, congruence=True).positive_definite == ldl
    assert positive_definite_exact(S, congruence=True).positive_definite == ldl


def test_product_exactness_is_detected():
    """c P exact when the significant bits add up to ≤ 53 (checked against Fractions), and a
    53-bit c times full-mantissa entries is recognised as inexact."""
    P = sl.stability._rounded(np.array([[3.0, 1.0 / 3.0], [1.0 / 3.0, 2.0]]))
    c = math.ldexp(0b1011011, -9)
    assert sl.stability._product_is_exact(c, P)
    assert all(Fraction(float(q)) == Fraction(c) * Fraction(float(p))
               for q, p in zip((c * P).ravel(), P.ravel(), strict=True))
    full = np.array([[1.0 / 3.0, 0.0], [0.0, 1.0 / 7.0]])
    assert not sl.stability._product_is_exact(1.0 / 3.0, full)


def test_shift_of_P_is_exact():
    """P − λ I as the proof reads it is exactly P − λ I, also when the float subtraction
    would round (then the Fractions are used)."""
    P = np.array([[1.0 + 2.0 ** -52, 0.25], [0.25, 3.0]])
    for lam, sign in ((0.5, 1.0), (1e-30, 1.0), (7.0, -1.0)):
        F = sl.stability._shift_exact(P, lam, sign)
        for i in range(2):
            want = Fraction(int(sign)) * (Fraction(P[i, i]) - Fraction(lam))
            got = F[i, i] if F.dtype == object else Fraction(float(F[i, i]))
            assert got == want
    assert sl.stability._shift_exact(P, 1e-30, 1.0).dtype == object     # 1 + 2^-52 − 1e-30 rounds


def test_box_is_halved_across_the_parameter_rho_moves_most():
    box = sl.ParameterBox(a_lo=30.0, a_hi=34.0, beta_lo=0.04, beta_hi=0.06, theta_op=0.1,
                          u_op=1.0)
    # corners in the order (a_lo, β_lo), (a_lo, β_hi), (a_hi, β_lo), (a_hi, β_hi)
    axis, (lo, hi) = sl.stability._halves(box, [0.90, 0.90, 0.99, 0.99])
    assert axis == "a1" and lo.a_hi == hi.a_lo == 32.0
    assert (lo.a_lo, hi.a_hi, lo.beta_lo, lo.beta_hi) == (30.0, 34.0, 0.04, 0.06)
    axis, (lo, hi) = sl.stability._halves(box, [0.90, 0.99, 0.90, 0.99])
    assert axis == "b0'" and lo.beta_hi == hi.beta_lo == 0.05
    assert (lo.a_lo, lo.a_hi) == (30.0, 34.0)
