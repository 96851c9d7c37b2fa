"""Support of the minimal RPI set and the transient bound (certificate/invariance.py).

Oracles: closed-form geometric sums in exact rational arithmetic on one- and two-state systems,
where the truncated tail is large enough that dropping it or weakening it shows.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from pamcert.certificate import invariance as inv


def test_mrpi_support_tail_where_it_matters():
    """x⁺ = a x + w, |w| ≤ w̄: h_F(±1) = w̄/(1−|a|). Stopped after one block (max_terms=1) the
    partial sum is w̄ (1−|a|^p)/(1−|a|) and the upper bound must still reach the total."""
    for a in (0.9, -0.95):
        d = inv.Disturbance.scalar([1.0], 0.3)
        sb = inv.mrpi_support(np.array([[a]]), [d], np.array([[1.0], [-1.0]]), max_terms=1)
        assert not sb.converged
        aq = abs(Fraction(a))
        total = Fraction(0.3) / (1 - aq)
        partial = Fraction(0.3) * (1 - aq**sb.block_length) / (1 - aq)
        assert float(total - partial) > 1e-3 * float(total)
        # partial: float sum of p terms (p ≤ 64 here: < 1e-14 relative); upper ≥ the exact
        # total, and at most the rounding margin above it
        np.testing.assert_allclose(sb.partial, float(partial), rtol=1e-13)
        assert np.all(sb.upper >= float(total) * (1 - 1e-15))
        assert np.all(sb.upper <= float(total) * (1 + 2 * sb.rounding_margin))


def test_mrpi_support_grouped_two_components():
    """Two independent components and a two-tap filter on a diagonal A: the support is the sum
    of the one-dimensional closed forms (the taps of one component add up before |·|)."""
    A = np.diag([0.5, -0.8])
    # component 0: taps E0 = e1, E1 = e1 (w(i) + w(i−1) into x1); component 1: w into x2
    d0 = inv.Disturbance.grouped([np.array([1.0, 0.0]), np.array([1.0, 0.0])], 0.2)
    d1 = inv.Disturbance.scalar([0.0, 1.0], 0.1)
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    sb = inv.mrpi_support(A, [d0, d1], G, rtol=1e-14)
    # x1: C_0 = 1, C_j = 0.5^j + 0.5^(j−1) = 3·0.5^j (j ≥ 1): Σ = 1 + 3 = 4, × 0.2 = 0.8
    # x2: Σ 0.8^j = 5, × 0.1 = 0.5; g = (1, 1): 0.8 + 0.5
    np.testing.assert_allclose(sb.upper, [0.8, 0.5, 1.3], rtol=2e-9)
    assert np.all(sb.upper >= np.array([0.8, 0.5, 1.3]) * (1 - 1e-14))


def test_transient_bound_by_hand():
    """x⁺ = a x + w, O = {|x| ≤ 1} (invariant when w̄ ≤ 1 − a): b_k = a^k + w̄ (1−a^k)/(1−a),
    decreasing to w̄/(1−a)."""
    a, wbar = 0.5, 0.2
    d = inv.Disturbance.scalar([1.0], wbar)
    poly = inv.maximal_rpi(np.array([[a]]), [d], np.array([[1.0], [-1.0]]), np.ones(2))
    assert poly.status == "converged"
    b = inv.transient_bound(poly, np.array([[a]]), [d], np.array([1.0]), 12)
    k = np.arange(13)
    expect = a**k + wbar * (1 - a**k) / (1 - a)
    np.testing.assert_allclose(b, expect, rtol=1e-9)
    assert np.all(b >= expect * (1 - 1e-12))
    # the early stop ends the array at the first k with b_k below the threshold
    short = inv.transient_bound(poly, np.array([[a]]), [d], np.array([1.0]), 12,
                                stop_below=0.5)
    first = int(np.flatnonzero(expect <= 0.5)[0])
    assert len(short) == first + 1


def test_nearly_symmetric_pair_keeps_the_smaller_bound():
    """X = {x ≤ 1, −x ≤ 1 + 1e-13} is symmetric within the pairing tolerance (1e-12), and the
    iteration makes the pair exactly symmetric. O ⊆ X is what the certificate relies on, so the
    pair must keep the smaller bound 1: x = 1 + 5e-14 and the double just above 1 violate the
    row x ≤ 1 and must not be in O (a pair with the larger bound would admit both). With
    a = 1/2, w̄ = 1/4 every later row |a^j x| ≤ 1 − w̄ Σ_{t<j} a^t is implied (O = X ∩ box)."""
    d = inv.Disturbance.scalar([1.0], 0.25)
    poly = inv.maximal_rpi(np.array([[0.5]]), [d], np.array([[1.0], [-1.0]]),
                           np.array([1.0, 1.0 + 1e-13]))
    assert poly.status == "converged"
    for x in (1.0 + 5e-14, float(np.nextafter(1.0, 2.0))):
        assert not poly.contains(np.array([x]))
    assert poly.contains(np.array([1.0 - 1e-12])) and poly.contains(np.array([-1.0 + 1e-12]))


def test_not_schur_is_rejected():
    with pytest.raises(ValueError):
        inv.mrpi_support(np.diag([1.1, 0.5]), [inv.Disturbance.scalar([1.0, 0.0], 1.0)],
                         np.eye(2))
