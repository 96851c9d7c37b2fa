"""Exact rational verification: hand matrices, exactness, an independent LDLᵀ."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.certificate.exact import (
    is_positive_definite_exact,
    lmi_residual_exact,
    lmi_verify_exact,
    positive_definite_exact,
)

EPS = 2.0**-52


def fraction_ldl_pivots(M) -> list[Fraction]:
    """Independent LDLᵀ in Fractions (plain Gaussian elimination), stopping at a pivot <= 0."""
    a = [[Fraction(x) if not isinstance(x, Fraction) else x for x in row] for row in M]
    n = len(a)
    pivots = []
    for k in range(n):
        d = a[k][k]
        pivots.append(d)
        if d <= 0:
            break
        for i in range(k + 1, n):
            f = a[i][k] / d
            for j in range(k + 1, n):
                a[i][j] -= f * a[k][j]
    return pivots


# --- hand matrices --------------------------------------------------------------------------


def test_indefinite_2x2_fails_at_second_pivot():
    ok, msg = is_positive_definite_exact(np.array([[1.0, 2.0], [2.0, 1.0]]))
    assert ok is False
    # LDLᵀ by hand: d1 = 1, d2 = 1 - 2*2/1 = -3
    assert "pivot 2 of 2 is -3" in msg
    r = positive_definite_exact(np.array([[1.0, 2.0], [2.0, 1.0]]))
    assert r.failed_pivot == 2
    np.testing.assert_allclose(r.pivot_value, -3.0, rtol=0, atol=0)


def test_positive_definite_2x2_passes():
    ok, msg = is_positive_definite_exact(np.array([[2.0, 1.0], [1.0, 2.0]]))
    assert ok is True
    # pivots 2 and 2 - 1/2 = 3/2: the smallest is 3/2
    r = positive_definite_exact(np.array([[2.0, 1.0], [1.0, 2.0]]))
    np.testing.assert_allclose(r.pivot_value, 1.5, rtol=0, atol=0)
    assert "positive definite" in msg


def test_singular_psd_3x3_is_not_pd():
    # graph Laplacian of a triangle: PSD with eigenvalues 0, 3, 3; pivots 2, 3/2, 0
    L = np.array([[2.0, -1.0, -1.0], [-1.0, 2.0, -1.0], [-1.0, -1.0, 2.0]])
    assert np.min(np.linalg.eigvalsh(L)) > -1e-14  # PSD in floating point
    r = positive_definite_exact(L)
    assert r.positive_definite is False
    assert r.failed_pivot == 3
    assert r.pivot_value == 0.0
    ok, msg = is_positive_definite_exact(L)
    assert not ok and "pivot 3 of 3 is 0 <= 0" in msg


def test_congruence_shortcut_needs_strict_dominance_whatever_the_factor(monkeypatch):
    """The shortcut's proof holds for *any* float W (T = WᵀMW exact, then Gershgorin and
    Sylvester's law of inertia), also when the float Cholesky factor is useless. Forcing the
    factor L = I makes W = I and T = M: [[1, 1], [1, 1]] (singular, eigenvalues 0 and 2) is
    weakly but not strictly diagonally dominant, and weak dominance proves only T ⪰ 0, so it
    must be refused (and the exact LDLᵀ then finds pivot 2 = 0); [[2, 1], [1, 2]] is strictly
    dominant and is accepted through the same forced factor (it is positive definite)."""
    from pamcert.certificate import exact

    monkeypatch.setattr(exact.np.linalg, "cholesky", lambda M: np.eye(M.shape[0]))
    assert not exact._congruence_dominant([[1, 1], [1, 1]])
    r = positive_definite_exact([[1, 1], [1, 1]], congruence=True)
    assert not r.positive_definite and r.failed_pivot == 2 and r.pivot_value == 0.0
    assert exact._congruence_dominant([[2, 1], [1, 2]])


def test_not_exactly_symmetric_is_not_verified():
    M = np.array([[2.0, 1.0], [1.0 + EPS, 2.0]])
    ok, msg = is_positive_definite_exact(M)
    assert not ok
    assert "not exactly symmetric" in msg and "(1,2)" in msg


def test_non_finite_entries_are_not_verified():
    ok, msg = is_positive_definite_exact(np.array([[1.0, np.nan], [np.nan, 1.0]]))
    assert not ok and "not finite" in msg
    ok, msg = is_positive_definite_exact(np.array([[np.inf, 0.0], [0.0, 1.0]]))
    assert not ok and "not finite" in msg


def test_fraction_and_int_entries():
    third = Fraction(1, 3)
    # [[1/3, 1/3], [1/3, 1/3 + 1e-30]] is PD: d2 = 1e-30 exactly (as a Fraction)
    tiny = Fraction(1, 10**30)
    M = np.array([[third, third], [third, third + tiny]], dtype=object)
    r = positive_definite_exact(M)
    assert r.positive_definite
    M2 = np.array([[third, third], [third, third - tiny]], dtype=object)
    assert not positive_definite_exact(M2).positive_definite
    assert positive_definite_exact([[3, 1], [1, 1]]).positive_definite


def test_float_ambiguous_exact_decides():
    # det = (1 + 2e) - (1 + e)^2 = -e^2 < 0: not PD, but the float eigenvalue is 0 (ambiguous)
    M_bad = np.array([[1.0, 1.0 + EPS], [1.0 + EPS, 1.0 + 2 * EPS]])
    # det = (1 + 3e) - (1 + e)^2 = e - e^2 > 0: PD, float eigenvalue also at rounding level
    M_good = np.array([[1.0, 1.0 + EPS], [1.0 + EPS, 1.0 + 3 * EPS]])
    for M in (M_bad, M_good):
        assert abs(np.min(np.linalg.eigvalsh(M))) < 1e-15  # float cannot tell
    r_bad = positive_definite_exact(M_bad)
    assert not r_bad.positive_definite
    expected = float(Fraction(-1, 2**104))  # d2 = det / 1
    np.testing.assert_allclose(r_bad.pivot_value, expected, rtol=1e-15)
    r_good = positive_definite_exact(M_good)
    assert r_good.positive_definite
    np.testing.assert_allclose(r_good.pivot_value, float(Fraction(2**52 - 1, 2**104)),
                               rtol=1e-15)


def test_extreme_scales_are_read_exactly():
    assert positive_definite_exact(np.diag([1e-300, 1e300, 5e-324])).positive_definite
    assert not positive_definite_exact(np.diag([1e-300, 1e300, -5e-324])).positive_definite


# --- the LMI residual ----------------------------------------------------------------------


def test_lmi_residual_hand_example():
    # A'PA by hand: PA = [[1, 2.5], [0.5, 2.5]], A'PA = [[0.5, 1.25], [1.25, 3.75]]
    A = np.array([[0.5, 1.0], [0.0, 0.5]])
    P = np.array([[2.0, 1.0], [1.0, 3.0]])
    S = lmi_residual_exact(A, P, np.eye(2))
    assert S.tolist() == [[Fraction(1, 2), Fraction(-1, 4)], [Fraction(-1, 4), Fraction(-7, 4)]]
    rp, rs = lmi_verify_exact(A, P, np.eye(2))
    assert rp.positive_definite and not rs.positive_definite
    assert rs.failed_pivot == 2  # d2 = -7/4 - (1/16)/(1/2) = -15/8
    np.testing.assert_allclose(rs.pivot_value, -15 / 8, rtol=0, atol=0)


def test_lmi_residual_reads_floats_exactly():
    # 0.1 is not 1/10 in binary: S must use the float's exact value, not the decimal
    a, p = 0.1, 1 / 0.99
    S = lmi_residual_exact(np.array([[a]]), np.array([[p]]), np.array([[1.0]]))
    expected = Fraction(p) - Fraction(a) * Fraction(p) * Fraction(a) - 1
    assert S[0, 0] == expected
    assert S[0, 0] != Fraction(p) - Fraction(1, 100) * Fraction(p) - 1
    _rp, rs = lmi_verify_exact(np.array([[a]]), np.array([[p]]), np.array([[1.0]]))
    assert rs.positive_definite == (expected > 0)


def test_float_residual_zero_but_exact_positive():
    # scalar Lyapunov inequality at the boundary: the float residual rounds to exactly 0
    # (not > 0: the float check cannot pass) while the exact residual is positive.
    a = 0.1
    p = 1 / (1 - a * a)
    assert p - a * p * a - 1.0 == 0.0
    exact = Fraction(p) - Fraction(a) ** 2 * Fraction(p) - 1
    assert exact > 0
    _rp, rs = lmi_verify_exact(np.array([[a]]), np.array([[p]]), np.array([[1.0]]))
    assert rs.positive_definite


# --- property: agrees with an independent Fraction LDLᵀ and with float eigenvalues -----------


small_ints = st.integers(min_value=-8, max_value=8)


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=1, max_value=5).flatmap(
    lambda n: st.lists(st.lists(small_ints, min_size=n, max_size=n), min_size=n, max_size=n)),
    st.integers(min_value=-60, max_value=60))
def test_matches_independent_ldl(rows, exponent):
    B = np.array(rows, dtype=float)
    M = (B @ B.T - 2.0 * np.eye(len(B))) * 2.0**exponent  # exact in floats, often singular
    pivots = fraction_ldl_pivots(M.tolist())
    expected = len(pivots) == len(M) and all(d > 0 for d in pivots)
    r = positive_definite_exact(M)
    assert r.positive_definite == expected
    if not expected:
        assert r.failed_pivot == len(pivots)
        assert r.pivot_value == float(pivots[-1])
    lam = np.linalg.eigvalsh(M)
    scale = max(np.max(np.abs(lam)), 2.0**exponent)
    if np.min(np.abs(lam)) > 1e-9 * scale:  # well-separated from 0: float agrees
        assert r.positive_definite == bool(lam[0] > 0)


def test_dyadic_splitting_is_exact_for_vectors_matrices_and_subnormals():
    """M = M_int · 2^(−k) exactly, with the smallest such k (oracle: Fraction of each double)."""
    from pamcert.certificate.exact import dyadic

    rng = np.random.default_rng(4)
    for M in (rng.standard_normal(5), rng.standard_normal((3, 4)) * 1e-200,
              np.array([[5e-324, 1.0], [-3.0, 2.5]]), np.array([4.0, -8.0])):
        ints, k = dyadic(M)
        flat_int = np.array(ints, dtype=object).ravel()
        for x, n in zip(M.ravel(), flat_int, strict=True):
            assert Fraction(int(n), 2**k) == Fraction(float(x))
        # k is minimal: with k − 1 some entry would not be an integer (unless k = 0)
        if k:
            assert any(Fraction(float(x)) * 2 ** (k - 1) != int(Fraction(float(x))
                                                                 * 2 ** (k - 1))
                       for x in M.ravel())
    assert dyadic(np.array([4.0, -8.0]))[1] == 0
