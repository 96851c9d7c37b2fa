"""The Kolmanovsky–Gilbert iteration (certificate/sets/kg.py).

Oracles: the 1-D iteration solved by hand, and invariance checked by LPs posed directly with
scipy's ``linprog`` in the test (not through the package's LP layer).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from pamcert.certificate.sets import kg, lp


def _rows(P, c, res):
    """The one-sided rows of O: X's pairs and the added pairs, both signs."""
    V = np.vstack([P, *[v for _, _, v, _ in res.added]]) if res.added else P
    b = np.concatenate([c, [b for _, _, _, b in res.added]])
    return np.vstack([V, -V]), np.concatenate([b, b])


def _max(cvec, H, h):
    r = linprog(-cvec, A_ub=H, b_ub=h, bounds=[(None, None)] * H.shape[1], method="highs")
    assert r.status == 0
    return -r.fun


def test_one_state_by_hand():
    """y⁺ = a y + w, |w| ≤ w̄, X = {|y| ≤ 1}: the rows are |a^j y| ≤ 1 − w̄ Σ_{t<j} |a|^t.
    With w̄ ≤ 1 − |a| every row is implied by |y| ≤ 1 (O = X at iteration 1); with w̄ above it
    the right-hand side tends to 1 − w̄/(1 − |a|) < 0 and the set empties."""
    one = np.ones((1, 1))
    res = kg.kolmanovsky_gilbert(np.array([[0.5]]), one, np.array([1.0]), one,
                                 np.array([0.4]), np.array([1.0]))
    assert (res.status, res.iterations, res.added, res.lp_count) == ("converged", 1, (), 0)
    # a = 0.5, w̄ = 0.6: rhs_j = 1 − 1.2 (1 − 0.5^j) = 0.4, 0.1, −0.05 → empty at j = 3
    res = kg.kolmanovsky_gilbert(np.array([[0.5]]), one, np.array([1.0]), one,
                                 np.array([0.6]), np.array([1.0]))
    assert (res.status, res.iterations, res.empty_pair, res.lp_count) == ("empty", 3, 0, 0)
    assert res.empty_rhs == pytest.approx(-0.05, abs=1e-15)
    # the same without the prescan: the loop finds it at the same iteration
    res2 = kg.kolmanovsky_gilbert(np.array([[0.5]]), one, np.array([1.0]), one,
                                  np.array([0.6]), np.array([1.0]), prescan=False)
    assert (res2.status, res2.iterations, res2.empty_rhs) == ("empty", 3, res.empty_rhs)


def test_a_zero_right_hand_side_does_not_empty_the_set():
    """A right-hand side that reaches exactly 0 leaves the set {|v y| ≤ 0}, which contains the
    origin: only a negative one empties it. All numbers are dyadic, so the sums are exact.

    1-D, a = 1/2, w̄ = 1: rhs_j = 1 − 2 (1 − 2^-j) is 0 at j = 1 (O_1 = {0}) and −1/2 at
    j = 2, so the set empties at iteration 2, not 1.

    2-D, y⁺ = diag(0, 1/2) y + e1 w, |w| ≤ 1, X = {|y1 + y2| ≤ 1, |y1| ≤ 1, |y2| ≤ 1}: by hand
    the maximal RPI set is the segment S = {|y1| ≤ 1, y2 = 0} (from y ∈ S, y⁺ = (w, 0) ∈ S;
    from y2 ≠ 0 some w gives y1⁺ + y2⁺ = w + y2/2 outside [−1, 1] one step on). The
    row pair (1, 1) gets rhs 1 − 1 = 0 at j = 1 and keeps it (A E = 0): the iteration adds
    |y2| ≤ 0 and converges at j = 2, never "empty"."""
    one = np.ones((1, 1))
    res = kg.kolmanovsky_gilbert(np.array([[0.5]]), one, np.array([1.0]), one,
                                 np.array([1.0]), np.array([1.0]))
    assert (res.status, res.iterations, res.empty_rhs) == ("empty", 2, -0.5)
    assert kg.first_empty_iteration(np.array([[0.5]]), one, np.array([1.0]), one,
                                    np.array([1.0]), 50) == (2, 0, -0.5)
    A = np.array([[0.0, 0.0], [0.0, 0.5]])
    P = np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    E = np.array([[1.0], [0.0]])
    assert kg.first_empty_iteration(A, P, np.ones(3), E, np.ones(1), 50) is None
    for backend in (None, lp.stateless_backend(lp.scipy_lp)):
        res = kg.kolmanovsky_gilbert(A, P, np.ones(3), E, np.ones(1), np.ones(2),
                                     backend=backend)
        assert (res.status, res.iterations) == ("converged", 2)
        assert [(j, k, b) for j, k, _, b in res.added] == [(1, 0, 0.0)]
        np.testing.assert_array_equal(np.abs(res.added[0][2]), [0.0, 1.0])


def test_a_slightly_negative_limit_still_empties():
    """a = 0.5, w̄ = 0.5 + 1e-4: rhs_j = 1 − 2 w̄ (1 − 0.5^j) tends to −2e-4 and first goes
    negative at j = 13 (hand: 0.5^j < 1 − 1/(2 w̄) ≈ 2.0e-4 ⇔ j ≥ 13), by about −8e-5."""
    one = np.ones((1, 1))
    wbar = 0.5 + 1e-4
    res = kg.kolmanovsky_gilbert(np.array([[0.5]]), one, np.array([1.0]), one,
                                 np.array([wbar]), np.array([1.0]))
    assert (res.status, res.iterations) == ("empty", 13)
    assert res.empty_rhs == pytest.approx(1 - 2 * wbar * (1 - 0.5**13), rel=1e-9)
    assert -1e-4 < res.empty_rhs < 0


def _rotation_system(seed):
    rng = np.random.default_rng(seed)
    th = rng.uniform(0.3, 1.2)
    r = rng.uniform(0.8, 0.97)
    A = r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    A = A @ np.diag([1.0, rng.uniform(0.6, 1.0)])  # not normal
    P = np.vstack([np.eye(2), rng.standard_normal((1, 2))])
    c = np.array([1.0, 1.0, rng.uniform(0.8, 1.5)])
    E = rng.standard_normal((2, 1))
    w = np.array([rng.uniform(0.0, 0.05)])
    return A, P, c, E, w, np.ones(2)


@pytest.mark.parametrize("seed", range(6))
def test_result_is_robustly_invariant_and_inside_X(seed):
    """Every one-sided row (v, b) of O: max_{y∈O} v A y + Σ|v E_m| w̄_m ≤ b (checked by an
    independent LP); and O ⊆ X by construction (X's rows are rows of O)."""
    A, P, c, E, w, box = _rotation_system(seed)
    res = kg.kolmanovsky_gilbert(A, P, c, E, w, box, max_iterations=200)
    if res.status == "empty":
        pytest.skip("this draw empties the set")
    assert res.status == "converged"
    H, h = _rows(P, c, res)
    for v, b in zip(H, h, strict=True):
        assert _max(v @ A, H, h) + float(np.abs(v @ E) @ w) <= b + 1e-9 * (1 + abs(b))
    # the added rows have unit norm (the stated convention)
    for _, _, v, _ in res.added:
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_back_ends_prescan_and_retesting_give_the_same_set(seed):
    A, P, c, E, w, box = _rotation_system(seed)
    ref = kg.kolmanovsky_gilbert(A, P, c, E, w, box, max_iterations=200)
    scipy = kg.kolmanovsky_gilbert(A, P, c, E, w, box, max_iterations=200,
                                   backend=lp.stateless_backend(lp.scipy_lp), prescan=False)
    assert (scipy.status, scipy.iterations) == (ref.status, ref.iterations)
    assert [(j, k) for j, k, _, _ in scipy.added] == [(j, k) for j, k, _, _ in ref.added]
    # retesting rows found redundant: the same set (every row of one is implied by the other)
    full = kg.kolmanovsky_gilbert(A, P, c, E, w, box, max_iterations=200, skip_redundant=False)
    assert full.status == ref.status
    if ref.status == "converged":
        H1, h1 = _rows(P, c, ref)
        H2, h2 = _rows(P, c, full)
        for (Ha, ha), (Hb, hb) in (((H1, h1), (H2, h2)), ((H2, h2), (H1, h1))):
            for v, b in zip(Ha, ha, strict=True):
                assert _max(v, Hb, hb) <= b + 1e-9 * (1 + abs(b))
        assert full.lp_count >= ref.lp_count


def test_cap_is_reported_not_converged():
    A, P, c, E, w, box = _rotation_system(0)
    A = 0.999 * A / max(abs(np.linalg.eigvals(A)))
    res = kg.kolmanovsky_gilbert(A, P, c, E, np.zeros(1), box, max_iterations=3)
    assert res.status == "cap" and res.iterations == 3


def test_prescan_agrees_with_the_loop_on_random_systems():
    rng = np.random.default_rng(5)
    for _ in range(30):
        n = int(rng.integers(1, 5))
        M = rng.standard_normal((n, n))
        A = rng.uniform(0.5, 0.98) * M / max(abs(np.linalg.eigvals(M)))
        P = np.vstack([np.eye(n), rng.standard_normal((2, n))])
        c = rng.uniform(0.5, 2.0, n + 2)
        E = rng.standard_normal((n, 2))
        w = rng.uniform(0, 0.3, 2)
        box = c[:n]
        a = kg.kolmanovsky_gilbert(A, P, c, E, w, box, max_iterations=60)
        b = kg.kolmanovsky_gilbert(A, P, c, E, w, box, max_iterations=60, prescan=False)
        assert (a.status, a.iterations, a.empty_pair) == (b.status, b.iterations, b.empty_pair)
        assert len(a.added) == len(b.added)
        if a.status == "empty":
            assert a.lp_count == 0 and a.empty_rhs == b.empty_rhs
