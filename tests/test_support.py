"""The grouped support of a filtered disturbance over an infinite horizon (certificate/support.py).

The oracles here are independent of the code under test: closed-form geometric sums evaluated
in exact rational arithmetic (``fractions.Fraction`` on the dyadic values of the doubles), and
long partial sums written out term by term in the test.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from conftest import CERTIFIED_CORE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pamcert.certificate import support
from pamcert.design.loader import load_design
from pamcert.model import build_model


def _long_sum(A, G, E, terms):
    """Σ_{a<terms} |G H(a)|, H(a) = Σ_{t≤a} A^{a−t} E_t, written out directly (no blocks)."""
    L = E.shape[1]
    powers = [E[:, t].copy() for t in range(L)]  # A^{a−t} E_t for the current a
    total = np.zeros(G.shape[0])
    for a in range(terms):
        H = sum(powers[t] for t in range(min(a, L - 1) + 1))
        total += np.abs(G @ H)
        for t in range(min(a, L - 1) + 1):
            powers[t] = A @ powers[t]
    return total


# ----------------------------------------------------------------------------------------------
# the sweep point that never stopped
# ----------------------------------------------------------------------------------------------

def _design_at(tmp_path, omega_c: str, omega_o: str):
    text = CERTIFIED_CORE.replace('omega_c = "12 rad/s"', f'omega_c = "{omega_c} rad/s"')
    text = text.replace('omega_o = "80 rad/s"', f'omega_o = "{omega_o} rad/s"')
    assert text != CERTIFIED_CORE
    path = tmp_path / "point.toml"
    path.write_text(text)
    return load_design(path)


def test_sweep_point_with_underflowing_terms_stops(tmp_path):
    """ω_c = 7.670637, ω_o = 150 rad/s: the terms fall to ~1e-317 while a running window sum
    kept a rounding residue of ~3e-12 above tolerance, so the series ran to its 10⁶-term cap and
    raised. The blocked sum stops after a few hundred terms."""
    d = _design_at(tmp_path, "7.670637", "150")
    m = build_model(d)
    assert m.spectral_radius < 1
    E = support.zeta_directions(m.lifted.Fe, support.eta1_directions(d.T))
    sup = support.filtered_support_infinite(m.loop.A, np.eye(8), E, 1.0)
    assert sup.converged and sup.terms < 5_000
    # the float enclosure agrees with the exact-arithmetic one (rigorous for these doubles)
    # to the requested rtol (1e-12) plus the rounding of a few hundred float sums (~1e-13)
    ex = support.filtered_support_infinite(m.loop.A, np.eye(8), E, 1.0, exact=True)
    assert ex.converged
    np.testing.assert_allclose(sup.upper, ex.upper, rtol=2e-12)
    # and both enclose a long sum written out term by term (boundary terms ~0.93^3000 ≈ 0)
    long = _long_sum(m.loop.A, np.eye(8), E, 3000)
    assert np.all(ex.lower <= long * (1 + 1e-12)) and np.all(long <= ex.upper * (1 + 1e-12))
    # the assumption analysis now gets its η1 ratios at this point (it gave None before)
    from pamcert.certificate.assumptions import analyse_assumptions
    assert analyse_assumptions(d, m).eta1_ratio is not None


# ----------------------------------------------------------------------------------------------
# the tail where it matters: exact geometric sums
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("a", [0.9, -0.9, 0.5, 0.99])
def test_truncated_tail_is_the_exact_geometric_remainder(a):
    """One state, one tap: Σ_k |a|^k = 1/(1−|a|). Stopped after one block of p terms, the
    tail bound α/(1−α)·Σ_{r<p}|a|^r equals the true remainder |a|^p/(1−|a|) exactly, so the
    rigorous upper end must be the double just above 1/(1−|a|) (the exact dyadic value of a).
    A tail of α instead of α/(1−α), or no tail, lands far below it."""
    A = np.array([[a]])
    one = np.ones((1, 1))
    ex = support.filtered_support_infinite(A, one, one, 1.0, exact=True, max_terms=1)
    p = ex.block
    assert not ex.converged and ex.terms == p  # one block only: the tail is not negligible
    aq = abs(Fraction(a))
    total = 1 / (1 - aq)
    partial = (1 - aq**p) / (1 - aq)
    assert total - partial > Fraction(1, 10**6) * partial  # the tail is far above any margin
    # rounding at the ulp: lower is the double at or below the exact partial sum, upper the
    # double at or above the exact total, each within one ulp
    lo, up = float(ex.lower[0]), float(ex.upper[0])
    assert Fraction(lo) <= partial < Fraction(np.nextafter(lo, math.inf))
    assert Fraction(np.nextafter(up, -math.inf)) < total <= Fraction(up)
    # the float mode gives the same numbers up to its rounding (p ≤ 512 additions: < 1e-13)
    fl = support.filtered_support_infinite(A, one, one, 1.0, max_terms=1)
    assert fl.terms == p and not fl.converged
    np.testing.assert_allclose([fl.lower[0], fl.upper[0]], [float(partial), float(total)],
                               rtol=1e-13)


def test_tail_scales_with_the_one_norm_of_the_row():
    """A = 0.9 I, E = (1, 1), g = (1, 1): |g A^k E| = 2·0.9^k and ‖A^k E‖_∞ = 0.9^k, so the
    tail bound ‖g‖₁ α/(1−α) Σ_block ‖·‖_∞ is exactly the remainder; with ‖g‖_∞ it would be half
    of it. Total Σ 2·0.9^k = 20 (up to the rounding of the double 0.9)."""
    A = 0.9 * np.eye(2)
    G = np.array([[1.0, 1.0]])
    E = np.array([[1.0], [1.0]])
    res = support.filtered_support_infinite(A, G, E, 1.0, max_terms=1)
    assert not res.converged
    a = Fraction(0.9)
    total = float(2 / (1 - a))
    partial = float(2 * (1 - a**res.block) / (1 - a))
    assert total - partial > 1e-3 * total  # the tail matters here
    np.testing.assert_allclose([res.lower[0], res.upper[0]], [partial, total], rtol=1e-13)


def test_cap_gives_an_upper_bound_not_an_error():
    """A tolerance that cannot be met (rtol = 0, terms never exactly 0) ends at the cap with a
    bound that still encloses the infinite sum (here in closed form)."""
    A = np.array([[0.5, 0.25], [0.0, 0.5]])
    G = np.eye(2)
    E = np.array([[1.0], [1.0]])
    res = support.filtered_support_infinite(A, G, E, 2.0, rtol=0.0, max_terms=64)
    assert not res.converged and res.terms >= 64
    # exact infinite sums: A^k e = [0.5^k + k 0.25·0.5^(k−1), 0.5^k]; rows sum to
    # Σ 0.5^k (1 + k/2) = 2 + 1 = 3 and Σ 0.5^k = 2, times w̄ = 2
    np.testing.assert_allclose(res.upper, [6.0, 4.0], rtol=1e-14)
    assert np.all(res.lower <= res.upper)
    assert np.all(res.upper >= np.array([6.0, 4.0]) * (1 - 1e-15))


def test_grouped_taps_and_boundary_terms_against_a_written_out_sum():
    """Three taps (the pre-horizon terms a < L−1 are summed separately from the tail part)."""
    rng = np.random.default_rng(3)
    M = rng.standard_normal((4, 4))
    A = 0.8 * M / max(abs(np.linalg.eigvals(M)))
    G = rng.standard_normal((3, 4))
    E = rng.standard_normal((4, 3))
    ex = support.filtered_support_infinite(A, G, E, 1.5, exact=True, rtol=1e-14)
    long = 1.5 * _long_sum(A, G, E, 600)  # 0.8^600 ≈ 1e-58: the rest is negligible
    # ex is rigorous for these doubles; the long float sum carries ~600 ulps of rounding
    assert np.all(ex.lower <= long * (1 + 1e-12)) and np.all(long <= ex.upper * (1 + 1e-12))
    np.testing.assert_allclose(ex.upper, long, rtol=1e-12)


def test_non_schur_is_rejected():
    with pytest.raises(ValueError):
        support.filtered_support_infinite(1.01 * np.eye(3), np.eye(3), np.ones((3, 3)), 1.0)


# ----------------------------------------------------------------------------------------------
# property: random stable matrices, including entries near underflow
# ----------------------------------------------------------------------------------------------

_tiny = st.sampled_from([1e-300, 1e-305, 1e-308, 5e-320, 5e-324])


@st.composite
def _stable_systems(draw):
    n = draw(st.integers(1, 5))
    L = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rho = draw(st.floats(0.0, 0.95))
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    r = max(abs(np.linalg.eigvals(M)))
    A = M * (rho / r) if r > 0 else M
    # some entries scaled to (or below) the subnormal range
    mask = rng.random((n, n)) < draw(st.floats(0.0, 0.5))
    A = np.where(mask, A * draw(_tiny), A)
    E = rng.standard_normal((n, L))
    E = np.where(rng.random((n, L)) < 0.2, E * draw(_tiny), E)
    G = rng.standard_normal((draw(st.integers(1, 3)), n))
    return A, G, E


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_stable_systems(), st.floats(0.1, 10.0))
def test_series_stops_and_encloses_a_long_sum(system, w):
    A, G, E = system
    if not max(abs(np.linalg.eigvals(A))) < 0.96:  # the tiny entries may move ρ a little
        return
    res = support.filtered_support_infinite(A, G, E, w)
    assert res.converged  # never blocked by rounding residue
    assert np.all(np.isfinite(res.upper)) and np.all(res.lower <= res.upper)
    # a long sum written out directly (0.96^3000 < 1e-50; non-normal transients are at most
    # a few orders of magnitude here)
    long = w * _long_sum(A, G, E, 3000)
    scale = np.abs(long).max() + 1e-300
    assert np.all(res.lower <= long * (1 + 1e-11) + 1e-11 * scale)
    assert np.all(long <= res.upper * (1 + 1e-11) + 1e-11 * scale)
