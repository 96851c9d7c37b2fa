"""Verified LP maxima (certificate/sets/lp.py): the bound is a proof whatever the solver says.

Oracles: hand-solved LPs, and the vertices of 2-D polygons enumerated directly in the test
(every pair of rows intersected, feasible points kept), independent of any LP solver.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pamcert.certificate.sets import lp


def _vertex_max(c, H, h):
    """max cᵀy over a bounded 2-D polygon {H y ≤ h} by enumerating its vertices."""
    best = -math.inf
    for i, j in itertools.combinations(range(len(h)), 2):
        M = H[[i, j]]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        y = np.linalg.solve(M, h[[i, j]])
        if np.all(H @ y <= h + 1e-9 * (1 + np.abs(h))):
            best = max(best, float(c @ y))
    return best


def _square_with_cut():
    # |y_i| ≤ 1 and y1 + y2 ≤ 1.5: max y1 + y2 = 1.5, multiplier 1 on the cut
    H = np.array([[1.0, 0], [0, 1], [-1, 0], [0, -1], [1, 1]])
    h = np.array([1.0, 1, 1, 1, 1.5])
    return H, h, np.ones(2)


def test_verified_upper_by_hand():
    H, h, box = _square_with_cut()
    c = np.array([1.0, 1.0])
    exact = lp.verified_upper(c, H, h, box, np.array([0, 0, 0, 0, 1.0]))
    assert 1.5 <= exact <= 1.5 * (1 + 1e-11)  # the 1e-12 rounding allowance, no more
    # no multipliers at all: the box alone bounds cᵀy by Σ|c_i| box_i = 2
    assert lp.verified_upper(c, H, h, box, np.zeros(5)) == pytest.approx(2.0, rel=1e-11)
    # negative multipliers are clipped to 0: unclipped, λ = −1 on y1 ≤ 1 would "prove"
    # max(−y1 + y2) ≤ −1 + |0|·1 + |1|·1 = 0, below the true maximum 2 at (−1, 1)
    c2 = np.array([-1.0, 1.0])
    assert lp.verified_upper(c2, H, h, box, np.array([-1.0, 0, 0, 0, 0])) >= 2.0
    assert lp.verified_upper(c, H, h, box, np.array([0, 0, 0, 0, -5.0])) >= 2.0


def test_rounding_allowance_covers_the_float_sums():
    """λᵀh rounds down in floating point (1 + 2^-60 is 1.0): the bound must still be at or
    above the exact value λᵀh + Σ|r_i| box_i, checked in rational arithmetic."""
    from fractions import Fraction

    H = np.array([[1.0], [1.0]])
    h = np.array([1.0, 2.0**-60])
    lam = np.array([0.5, 0.5])
    c = np.array([1.0])  # r = c − Hᵀλ = 0 exactly
    exact = Fraction(1, 2) + Fraction(1, 2) * Fraction(2) ** -60
    assert float(lam @ h) < exact  # the plain float sum is below the exact one
    assert Fraction(lp.verified_upper(c, H, h, np.array([10.0]), lam)) >= exact


def test_a_wrong_dual_still_gives_an_upper_bound():
    """An injected solver that returns a wrong point and arbitrary multipliers: the verified
    bound never falls below the true maximum (it only gets looser)."""
    rng = np.random.default_rng(0)
    H, h, box = _square_with_cut()
    c = np.array([1.0, 1.0])

    def liar(c_, H_, h_, box_):
        return "optimal", np.zeros(2), rng.uniform(0, 3, len(h_))

    for _ in range(200):
        res = lp.lp_max(c, H, h, box, liar)
        assert res.upper >= 1.5


def test_lower_only_rows_and_one_sided_boxes():
    """Rows that bound a coordinate from one side only (y1 ≥ −0.25, y2 ≥ 0.5): the maximum of
    −y1 − y2 is 0.25 − 0.5 = −0.25, attained on the two lower-only rows."""
    H = np.array([[1.0, 0], [0, 1], [-1, 0], [0, -1]])
    h = np.array([1.0, 1.0, 0.25, -0.5])
    box = np.ones(2)
    c = np.array([-1.0, -1.0])
    for session in (lp.highs_backend(H, h, box), lp.stateless_backend(lp.scipy_lp)(H, h, box),
                    lp.stateless_backend(lp.daqp_lp)(H, h, box)):
        res = session.maximize(c)
        assert -0.25 <= res.upper <= -0.25 + 1e-9
        assert res.value == pytest.approx(-0.25, abs=1e-9)


def test_infeasible_and_failed():
    H = np.array([[1.0], [-1.0]])
    h = np.array([-1.0, -1.0])  # y ≤ −1 and y ≥ 1
    box = np.array([2.0])
    assert lp.highs_backend(H, h, box).maximize(np.array([1.0])).upper == -math.inf
    assert lp.lp_max(np.array([1.0]), H, h, box, lp.scipy_lp).upper == -math.inf

    def broken(c, H_, h_, box_):
        return "failed", None, None

    res = lp.lp_max(np.array([1.0]), np.array([[1.0]]), np.array([1.0]), box, broken)
    assert res.upper == math.inf  # not verified: a redundancy test keeps the row


@pytest.mark.parametrize("seed", range(4))
def test_sessions_agree_with_the_vertices_and_grow_by_rows(seed):
    rng = np.random.default_rng(seed)
    box = np.array([2.0, 3.0])
    H = np.vstack([np.eye(2), -np.eye(2), rng.standard_normal((6, 2))])
    h = np.concatenate([box, box, rng.uniform(0.5, 2.0, 6)])
    sessions = [lp.highs_backend(H, h, box), lp.stateless_backend(lp.scipy_lp)(H, h, box),
                lp.stateless_backend(lp.daqp_lp)(H, h, box)]
    extra = rng.standard_normal((3, 2))
    extra_h = rng.uniform(0.2, 1.0, 3)
    for step in range(2):
        Hn = H if step == 0 else np.vstack([H, extra])
        hn = h if step == 0 else np.concatenate([h, extra_h])
        for _ in range(5):
            c = rng.standard_normal(2)
            truth = _vertex_max(c, Hn, hn)
            for s in sessions:
                res = s.maximize(c)
                assert res.upper >= truth - 1e-12 * (1 + abs(truth))  # a bound, always
                if s is not sessions[2]:
                    # HiGHS' multipliers are exact to ~1e-9: the bound is tight
                    assert res.upper <= truth + 1e-8 * (1 + abs(truth))
                # DAQP's bound is valid but may be loose when a box bound is active: its
                # simple-bound multipliers are not rows of H, and the polish on the active
                # rows leaves a residual that Σ|r_i| box_i charges in full
        if step == 0:
            for s in sessions:
                s.add_rows(extra, extra_h)
    assert sessions[0].count == 10 and sessions[0].rows()[0].shape == (13, 2)
