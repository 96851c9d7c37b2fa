"""The local bound of docs/derivation.md §15 against brute force, the real MPC and references.

Reference values are those of docs/derivation.md §15 (certified example, q only): ρ(A_cl) =
0.8958, |θ − v1| ≤ 0.01855 rad (the computed 0.0185539 rounded to the printed digits), the
settled-step level 0.00275 rad, the tightest absolute room ≈ 1.3e-4 on a terminal row.
Support functions are compared with brute-force maximisation over ± disturbance sequences and
with extended-precision sums; the QP's solution at states of F is the real solver's.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pamcert.certificate.invariance as inv
import pamcert.certificate.local_bound as lb
from pamcert.design.loader import load_design
from pamcert.pipeline import certify
from pamcert.simulation.mpc import problem_from_certificate

# the q-only reference design of docs/derivation.md §15 (fixed; the shipped example evolves)
CERTIFIED = Path(__file__).resolve().parent / "data" / "reference_q_only.toml"


class _Inputs:
    """What the tests need: law, rows, both levels, q̄, q̄_ss, s̄3 and the simulated MPC."""

    def __init__(self, d, r):
        t = r.tightening
        _, self.law, self.rows, lv = lb.local_bound_inputs(d, r.model, t, r.terminal, r.lmi.P)
        self.levels = {k: v[0] for k, v in lv.items()}
        self.q_max = float(t.q_max)
        self.q_ss = float(self.levels["q_ss"][0].w_max[0])
        self.s3_max = float(r.model.w_max + float(d.constraints.eps_max[2]))
        self.mpc = problem_from_certificate(
            r.model, P=r.lmi.P, tightening=t, terminal=r.terminal, Q=d.mpc.Q, R=d.mpc.R,
            horizon=d.mpc.horizon, formulation=t.formulation, u_max=d.constraints.u_max)


@pytest.fixture(scope="module")
def cert():
    d = load_design(CERTIFIED)
    return d, certify(d, simulate=False)


@pytest.fixture(scope="module")
def inputs(cert):
    return _Inputs(*cert)


@pytest.fixture(scope="module")
def result(inputs):
    return lb.level_bound(inputs.law, inputs.rows, inputs.levels["q_max"],
                          s3_max=inputs.s3_max, label="q_max", with_O=True,
                          lp_solver=inv.daqp_lp)


def _sample_F(law, dist, rng, n_terms=400, signs=True):
    """x = Σ_j C_j w(j) with admissible w: a point of F (finite sum)."""
    Cs, w = inv.impulse_coefficients(law.A_cl, dist, n_terms)
    if signs:
        ws = rng.choice([-1.0, 1.0], size=(n_terms, len(w))) * w
    else:
        ws = rng.uniform(-1.0, 1.0, size=(n_terms, len(w))) * w
    return np.einsum("jnm,jm->n", Cs, ws)


def _worst_state(law, dist, g, n_terms=600):
    """The x ∈ F that (nearly) maximises g x: w(j) = w̄ sign(g C_j)."""
    Cs, w = inv.impulse_coefficients(law.A_cl, dist, n_terms)
    sg = np.sign(np.einsum("n,jnm->jm", g, Cs))
    return np.einsum("jnm,jm->n", Cs, sg * w)


def _step(cert, inputs, x, s3, q, H):
    """One step of the design-model loop driven by the MPC decision H (full vector)."""
    m = cert[1].model
    z, lbar = x[:8], x[8:]
    h0 = H[:4]
    z_next = m.loop.A @ z + m.loop.B @ h0 + m.loop.C @ lbar + m.loop.D[:, 0] * q
    return np.concatenate([z_next, h0[1:4], lbar[:3]])


# ------------------------------------------------------------------------------------------
# 1. the law and the closed loop
# ------------------------------------------------------------------------------------------


def test_law_ignores_s3_and_dead_coordinates(inputs):
    law = inputs.law
    # H* depends on neither ŝ3 nor ε2(i), ε3(i), ε1(i−3): A_ζ has zero columns there and the
    # QP's cost on ζ̂(0) does not involve H
    assert law.ignored_parameters == (3, 4, 7, 14)
    assert np.all(law.K_H[:, 14] == 0.0)


def test_closed_loop_matches_qp_step(cert, inputs):
    """A_cl x equals one step of the prediction model driven by H* (incl. the l̄ shift)."""
    law = inputs.law
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.standard_normal(14) * 1e-3
        H = law.K_H @ law.parameters(x, 0.0)
        assert np.allclose(law.A_cl @ x, _step(cert, inputs, x, 0.0, 0.0, H),
                           rtol=1e-12, atol=1e-15)


def test_lbar_update_matches_controller(cert, inputs):
    """l̄⁺ = [l*(0); l(i−1)] and u as the simulated controller (RhEsoMpc) computes them."""
    from pamcert.simulation.controllers import Observation, RhEsoMpc

    d, r = cert
    law, mpc = inputs.law, inputs.mpc
    m = r.model
    ctl = RhEsoMpc(mpc, k=tuple(d.gains.k), beta=tuple(d.gains.beta), T=d.T,
                   b0=m.coefficients.b0, b1=m.coefficients.b1, initial_state="oracle")
    rng = np.random.default_rng(7)
    x = _sample_F(law, inputs.levels["q_max"], rng)
    ctl.start(1, eps0_true=(x[2], x[3], x[4]))
    ctl._e1 = [x[2], x[5], x[6], x[7]]
    ctl._l1, ctl._l2 = tuple(x[8:11]), tuple(x[11:14])
    s3 = 0.3 * inputs.s3_max
    # ŝ = (0, 0, s3): r = (v1, v2), ε1 = θ
    u, c, lv = ctl.decide(0, Observation(0.0, x[0], x[1], x[2], (0.0, 0.0, s3), (x[3], x[4])))
    x_next = law.A_cl @ x
    assert np.allclose(np.r_[ctl._l1, ctl._l2], x_next[8:], rtol=1e-6, atol=1e-12)
    H = law.K_H @ law.parameters(x, s3)
    assert c == pytest.approx(H[0], abs=1e-9)
    assert u == pytest.approx(d.gains.k[0] * x[0] + d.gains.k[1] * x[1] + H[0]
                              - s3 / m.coefficients.b0, abs=1e-8)


# ------------------------------------------------------------------------------------------
# 2. support functions
# ------------------------------------------------------------------------------------------


def _brute_force(A, dists, G, k):
    """max over all ± disturbance sequences of G x(k), x(0) = 0, no pre-history."""
    taps, w, tmax = inv.stack_disturbances(dists, A.shape[0])
    M = len(w)
    best = np.full(G.shape[0], -np.inf)
    for signs in itertools.product((-1.0, 1.0), repeat=k * M):
        ws = np.array(signs).reshape(k, M) * w
        x = np.zeros(A.shape[0])
        for i in range(k):
            x = A @ x + sum(taps[t] @ ws[i - t] for t in range(tmax + 1) if i - t >= 0)
        best = np.maximum(best, G @ x)
    return best


def test_support_equals_brute_force_q(inputs):
    law = inputs.law
    dist = inputs.levels["q_max"]
    G = np.vstack([inputs.rows.L_x[::7], *lb.tracking_directions(14).values()])
    k = 10
    h = inv.finite_support(law.A_cl, dist, G, k)[k]
    bf = _brute_force(law.A_cl, dist, G, k)
    assert np.allclose(h, bf, rtol=1e-12, atol=1e-300)


def test_support_equals_brute_force_grouped():
    rng = np.random.default_rng(11)
    A = rng.standard_normal((5, 5))
    A *= 0.8 / np.max(np.abs(np.linalg.eigvals(A)))
    grouped = inv.Disturbance.grouped([rng.standard_normal(5) for _ in range(3)], 0.7, "dd")
    plain = inv.Disturbance.independent(rng.standard_normal((5, 2)), [0.2, 1.3], "q")
    G = rng.standard_normal((6, 5))
    k = 5  # 2^(3·5) sequences
    h = inv.finite_support(A, [grouped, plain], G, k)[k]
    bf = _brute_force(A, [grouped, plain], G, k)
    assert np.allclose(h, bf, rtol=1e-12)
    # the independent-taps form (today's tightening) is never smaller
    indep = [inv.Disturbance.scalar(E[:, 0], 0.7) for E in grouped.taps]
    h_ind = sum(inv.finite_support(A, [inv.Disturbance(  # shift tap t by t steps
        (np.zeros((5, 1)),) * t + (E.taps[0],), E.w_max)], G, k)[k] for t, E in
        enumerate(indep)) + inv.finite_support(A, [plain], G, k)[k]
    assert np.all(h_ind >= h - 1e-12)


def test_augmented_impulse_response_matches():
    rng = np.random.default_rng(5)
    A = 0.5 * rng.standard_normal((4, 4))
    dists = [inv.Disturbance.grouped([rng.standard_normal(4) for _ in range(3)], 1.0),
             inv.Disturbance.scalar(rng.standard_normal(4), 2.0)]
    Cs, _ = inv.impulse_coefficients(A, dists, 8)
    A_aug, E_aug, _, w_past = inv.augment(A, dists)
    assert len(w_past) == 2  # memory 2 of the filtered one; the plain one adds nothing
    v = E_aug.copy()
    for j in range(8):
        assert np.allclose(v[:4], Cs[j], atol=1e-14)
        v = A_aug @ v


def test_independent_equals_sum_of_scalars():
    rng = np.random.default_rng(2)
    A = 0.9 * np.linalg.qr(rng.standard_normal((4, 4)))[0]
    E = rng.standard_normal((4, 3))
    G = rng.standard_normal((3, 4))
    one = inv.mrpi_support(A, [inv.Disturbance.independent(E, [1, 2, 3])], G)
    three = inv.mrpi_support(A, [inv.Disturbance.scalar(E[:, k], k + 1) for k in range(3)], G)
    assert np.allclose(one.partial, three.partial, rtol=1e-13)


def _long_sum_longdouble(A, E, w, G, n):
    A = A.astype(np.longdouble)
    v = E.astype(np.longdouble)
    G = G.astype(np.longdouble)
    S = np.zeros(G.shape[0], dtype=np.longdouble)
    for _ in range(n):
        S += np.abs(G @ v) * w
        v = A @ v
    return S


def test_tail_bound_covers_the_remainder(inputs):
    """Stop early (loose rtol): partial + tail must still bound the long sum (extended
    precision, 3000 terms, remainder < 1e-130 there)."""
    law = inputs.law
    dist = inputs.levels["q_max"]
    G = np.vstack([inputs.rows.L_x[::5], *lb.tracking_directions(14).values()])
    long = _long_sum_longdouble(law.A_cl, dist[0].taps[0][:, 0], dist[0].w_max[0], G, 3000)
    for rtol in (1e-1, 1e-3, 1e-6):
        sb = inv.mrpi_support(law.A_cl, dist, G, rtol=rtol)
        assert sb.converged
        assert np.all(sb.partial <= long * (1 + 1e-12))
        assert np.all(sb.upper >= long), rtol
        assert np.all(sb.tail <= rtol * sb.partial + 1e-300)
    tight = inv.mrpi_support(law.A_cl, dist, G)
    assert np.allclose(tight.upper, np.asarray(long, dtype=float), rtol=1e-8)
    # rounding: float64 partial sums agree with extended precision far below the margin
    rel = np.max(np.abs(tight.partial - long) / long)
    assert rel < 1e-3 * inv.ROUNDING_MARGIN


def test_contraction_bound_extended_precision(inputs):
    """The tail's block: a = ‖A^L‖_∞ ≤ 1/2 with L a power of 2, checked in extended precision.

    The float64 power by squaring (log2 L squarings of a 14×14 matrix) is exact up to the
    rounding of each product, n·ε·|X||X| entrywise, and a relative error doubles with each
    later squaring: the tolerance sums that over the squarings (≈ 1.5e-11 here; the BLAS
    kernel decides the summation order, so the error itself differs between machines, 1.3e-12
    on one OpenBLAS kernel, its bound does not)."""
    A = inputs.law.A_cl
    sb = inv.mrpi_support(A, inputs.levels["q_max"], np.eye(14)[:2])
    L, a = sb.block_length, sb.contraction
    assert L & (L - 1) == 0 and a <= 0.5
    # the squarings X_{j+1} = X_j X_j in extended precision; a product's rounding is at most
    # n·ε·|X_j||X_j| entrywise, and each later squaring doubles a relative error
    k = int(L).bit_length() - 1
    X = A.astype(np.longdouble)
    tol = 0.0
    for j in range(k):
        nxt = X @ X
        growth = float(np.max(np.sum(np.abs(X) @ np.abs(X), axis=1))
                       / np.max(np.sum(np.abs(nxt), axis=1)))
        tol += 2.0 ** (k - 1 - j) * 14 * np.finfo(float).eps * growth
        X = nxt
    exact = float(np.max(np.sum(np.abs(X), axis=1)))
    assert tol < 1e-6  # still far below the margin to 1/2 the proof needs
    assert exact <= a * (1 + tol) and exact >= a * (1 - tol)
    # and the tail really is a/(1−a) × the last block's norms (per unit ‖g‖₁ = 1)
    np.testing.assert_allclose(sb.tail, sb.tail_factor, rtol=1e-15)


def test_rakovic_form_is_an_upper_bound(inputs, result):
    rk = result.rakovic
    assert 0 < rk.alpha < 1
    for q, v in result.rakovic_tracking.items():
        assert v >= result.tracking_partial[q] * (1 - 1e-12)
        assert v <= result.tracking_partial[q] * (1 + 2e-3)
    assert rk.residual < 1e-10


def test_grouped_mrpi_vs_rakovic():
    rng = np.random.default_rng(8)
    A = rng.standard_normal((5, 5))
    A *= 0.85 / np.max(np.abs(np.linalg.eigvals(A)))
    dists = [inv.Disturbance.grouped([rng.standard_normal(5) for _ in range(3)], 0.5)]
    G = np.eye(5)
    ex = inv.mrpi_support(A, dists, G)
    rk = inv.rakovic_support(A, dists, G)
    assert np.all(rk.upper >= ex.partial * (1 - 1e-12))
    assert np.allclose(rk.upper, ex.upper, rtol=2e-3)


# ------------------------------------------------------------------------------------------
# 3. the rows on F, the real QP, one step
# ------------------------------------------------------------------------------------------


def test_states_in_F_give_unconstrained_solution(inputs):
    """At states in F (and random |ŝ3| ≤ s̄3) Clarabel's solution of the real QP is H*."""
    law, mpc = inputs.law, inputs.mpc
    rng = np.random.default_rng(1)
    for t in range(25):
        x = _sample_F(law, inputs.levels["q_max"], rng, signs=t % 2 == 0)
        s3 = rng.uniform(-1, 1) * inputs.s3_max
        sol = mpc.solve(x[:8], x[8:], s3)
        assert sol.status == "solved"
        Hs = law.K_H @ law.parameters(x, s3)
        assert np.max(np.abs(sol.H - Hs)) <= 1e-8 * (1 + np.max(np.abs(Hs)))


def test_worst_case_states_give_unconstrained_solution(inputs, result):
    """At the states of F that maximise the tightest rows, the QP is still unconstrained."""
    law, mpc, rows = inputs.law, inputs.mpc, inputs.rows
    picks = {result.rows.tightest, result.rows.tightest_absolute, result.rows.scale_row}
    for k in picks:
        for side in (1.0, -1.0):
            x = _worst_state(law, inputs.levels["q_max"], side * rows.L_x[k])
            s3 = side * np.sign(rows.l_s3[k]) * inputs.s3_max if rows.l_s3[k] else 0.0
            value = rows.L_x[k] @ x + rows.l_s3[k] * s3
            assert abs(value) <= result.rows.sup[k]
            # The sup is attained up to the proven tail and the rounding margin: sup is
            # (partial + tail)(1 + margin), so the attained value is compared with the exact
            # partial sum S_N (a lower bound of the same supremum), which the 600 terms of the
            # worst state contain (N ≤ 600). The float sum of 600 terms errs by ≲ 600·eps.
            assert result.support.terms <= 600
            attained = result.support.partial[k] + abs(rows.l_s3[k]) * inputs.s3_max
            assert abs(value) >= attained * (1 - 600 * np.finfo(float).eps)
            assert result.support.tail[k] <= 1e-9 * result.support.partial[k] + 1e-300
            sol = mpc.solve(x[:8], x[8:], s3)
            assert sol.status == "solved"
            Hs = law.K_H @ law.parameters(x, s3)
            assert np.max(np.abs(sol.H - Hs)) <= 1e-8 * (1 + np.max(np.abs(Hs)))


def test_one_step_stays_in_F(cert, inputs, result):
    """x ∈ F, the real MPC decides, admissible q: every support bound still holds at x⁺."""
    law, mpc = inputs.law, inputs.mpc
    G, up = result.support.directions, result.support.upper
    rng = np.random.default_rng(4)
    q_max = inputs.q_max
    for t in range(25):
        x = _sample_F(law, inputs.levels["q_max"], rng, signs=t % 3 != 0)
        s3 = rng.uniform(-1, 1) * inputs.s3_max
        sol = mpc.solve(x[:8], x[8:], s3)
        assert sol.status == "solved"
        q = rng.choice([-1.0, 1.0, rng.uniform(-1, 1)]) * q_max
        x_next = _step(cert, inputs, x, s3, q, sol.H)
        assert np.all(np.abs(G @ x_next) <= up)
        # the linear loop differs only by the solver's error in h(0), mapped through B_ζ
        lin = law.A_cl @ x + law.lift(cert[1].model.loop.D[:, 0]) * q
        dh = np.abs(sol.H[:4] - (law.K_H @ law.parameters(x, s3))[:4])
        B_x = np.vstack([np.abs(cert[1].model.loop.B), np.eye(4)[1:], np.zeros((3, 4))])
        assert np.all(np.abs(x_next - lin) <= 1.01 * B_x @ dh + 1e-15)


# ------------------------------------------------------------------------------------------
# 4. the reference numbers of docs/derivation.md §15
# ------------------------------------------------------------------------------------------


def test_certified_reference_numbers(inputs, result):
    assert inputs.q_max == pytest.approx(0.02049, abs=1e-5)
    assert result.spectral_radius == pytest.approx(0.8958, abs=5e-5)
    assert result.status == "invariant"
    # docs/derivation.md §15 prints 0.01855: the computed 0.0185539 rounded (relative 2.1e-4,
    # within half a unit of the printed last digit, 2.7e-4; a 1e-4 relative tolerance against
    # the printed value would be stricter than its precision, so the full value is pinned)
    assert round(result.tracking["theta-v1"], 5) == 0.01855
    assert result.tracking["theta-v1"] == pytest.approx(0.0185539, rel=1e-5)
    ref = {"r1": 0.0186, "r2": 0.152, "eps1": 9.6e-7, "eps2": 3.5e-4, "eps3": 1.4e-3}
    for q, v in ref.items():  # to the printed digits
        assert result.tracking[q] == pytest.approx(v, rel=0.03), q
    k, name, room, rel = result.tightest_row(absolute=True)
    assert room == pytest.approx(1.3e-4, rel=0.05)
    assert name.startswith("terminal")
    # and the claim is a rigorous upper bound, the partial sums a lower bound
    assert result.support.converged
    assert np.all(result.support.upper >= result.support.partial)


def test_two_levels(inputs):
    a = lb.level_bound(inputs.law, inputs.rows, inputs.levels["q_max"], s3_max=inputs.s3_max,
                       with_rakovic=False)
    b = lb.level_bound(inputs.law, inputs.rows, inputs.levels["q_ss"], s3_max=inputs.s3_max,
                       with_rakovic=False)
    ratio = inputs.q_max / inputs.q_ss
    assert ratio == pytest.approx(6.74, abs=0.01)  # "~7x smaller" (docs/derivation.md §15)
    assert b.status == "invariant"
    for q in a.tracking:  # the support is linear in the bound
        assert a.tracking[q] / b.tracking[q] == pytest.approx(ratio, rel=1e-8)


# ------------------------------------------------------------------------------------------
# "not invariant"
# ------------------------------------------------------------------------------------------


def test_scaled_disturbance_flips_at_the_scale_margin(inputs, result):
    f = result.rows.scale_margin
    assert f > 1
    dist = inputs.levels["q_max"]
    below = lb.level_bound(inputs.law, inputs.rows, [d.scaled(0.99 * f) for d in dist],
                           s3_max=inputs.s3_max, with_rakovic=False)
    above = lb.level_bound(inputs.law, inputs.rows, [d.scaled(1.01 * f) for d in dist],
                           s3_max=inputs.s3_max, with_rakovic=False)
    assert below.status == "invariant"
    assert above.status == "not_invariant"
    assert above.rows.room[result.rows.scale_row] < 0


def test_tightened_row_is_active_and_the_qp_says_so(cert, inputs, result):
    """Tighten r2 at s = 1 (a valid QP) below its supremum on F: "not invariant", and at the
    worst state of F the real QP's solution is no longer H*."""
    d, r = cert
    t = r.tightening
    k_row = t.row_names.index("r2")
    phi = t.phi.copy()
    i = inputs.rows.names.index("r2@s=1")
    sup = result.rows.sup[i]
    phi[1, k_row] = t.bounds[k_row] - 0.8 * sup  # bound at s = 1 becomes 0.8·sup
    t2 = dataclasses.replace(t, phi=phi)
    mpc2 = problem_from_certificate(r.model, P=r.lmi.P, tightening=t2, terminal=r.terminal,
                                    Q=d.mpc.Q, R=d.mpc.R, horizon=d.mpc.horizon,
                                    formulation="sound", u_max=d.constraints.u_max)
    dd = mpc2.data
    law = inputs.law
    rows2 = lb.rows_from_qp(law, dd.A, dd.E, dd.lo0, dd.hi0, dd.row_names, M0=dd.M0,
                            lo_p=dd.lo_p, hi_p=dd.hi_p, names_p=dd.names_p)
    res = lb.level_bound(law, rows2, inputs.levels["q_max"], s3_max=inputs.s3_max,
                         with_rakovic=False)
    assert res.status == "not_invariant"
    assert res.row_names[res.rows.tightest] == "r2@s=1"
    assert res.rows.room[i] == pytest.approx(-0.2 * sup, rel=1e-6)
    x = _worst_state(law, inputs.levels["q_max"], rows2.L_x[i])
    sol = mpc2.solve(x[:8], x[8:], 0.0)
    Hs = law.K_H @ law.parameters(x, 0.0)
    assert sol.status == "solved"
    assert np.max(np.abs(sol.H - Hs)) > 1e-6 * (1 + np.max(np.abs(Hs)))


# ------------------------------------------------------------------------------------------
# 5. the polytope O and the transient bound
# ------------------------------------------------------------------------------------------


def test_O_converges_and_contains_F(inputs, result):
    poly = result.polytope
    assert poly.status == "converged"
    assert poly.basis.shape[0] == 7  # the QP rows see 7 of the 14 dimensions of x
    rng = np.random.default_rng(9)
    for _ in range(50):
        assert poly.contains(_sample_F(inputs.law, inputs.levels["q_max"], rng))
    # F ⊆ O along every facet of O: h_F(G_k) ≤ g_k
    hF = inv.mrpi_support(inputs.law.A_cl, inputs.levels["q_max"], poly.G).upper
    assert np.all(hF <= poly.g)


def _vertices(poly, rng, count):
    """Points of O that maximise random directions (LP vertices, y coordinates → x)."""
    from scipy.optimize import linprog

    d = poly.G_y.shape[1]
    out = []
    for _ in range(count):
        c = rng.standard_normal(d)
        res = linprog(-c, A_ub=poly.G_y, b_ub=poly.g, bounds=[(None, None)] * d, method="highs")
        y = res.x
        viol = poly.G_y @ y - poly.g  # pull in slightly so that the point is inside
        if np.any(viol > 0):
            y = y * (1 - 2 * np.max(viol / np.maximum(poly.g, 1e-300)))
        out.append(y @ poly.basis)
    return out


def test_O_is_robustly_invariant(inputs, result):
    poly, law = result.polytope, inputs.law
    E = inputs.levels["q_max"][0].taps[0][:, 0]
    q = inputs.q_max
    rng = np.random.default_rng(12)
    for x in _vertices(poly, rng, 40):
        assert poly.contains(x, tol=1e-9)
        for w in (-q, q, rng.uniform(-q, q)):
            assert poly.contains(law.A_cl @ x + E * w, tol=1e-9)


def test_O_is_inside_the_inactive_region(inputs, result):
    H, h, _ = inputs.rows.one_sided(inputs.s3_max)
    rng = np.random.default_rng(13)
    for x in _vertices(result.polytope, rng, 40):
        assert np.all(H @ x <= h + 1e-9 * (1 + np.abs(h)))


def test_transient_bound(inputs, result):
    """From points of poly, simulated trajectories respect b_k, and b_k decreases to h_F."""
    poly, law = result.polytope, inputs.law
    g = lb.tracking_directions(14)["theta-v1"]
    K = 120
    b = inv.transient_bound(poly, law.A_cl, inputs.levels["q_max"], g, K, lp_solver=inv.daqp_lp)
    assert np.all(np.isfinite(b))
    h_F = result.tracking["theta-v1"]
    assert b[0] > 5 * h_F  # O is much larger than F (|θ − v1| ≈ 0.2 rad on poly)
    assert result.tracking_partial["theta-v1"] <= b[K] <= 1.001 * h_F
    E = inputs.levels["q_max"][0].taps[0][:, 0]
    rng = np.random.default_rng(14)
    for x in _vertices(poly, rng, 10):
        assert abs(g @ x) <= b[0] * (1 + 1e-9)
        xs = x.copy()
        for k in range(1, K + 1):
            xs = law.A_cl @ xs + E * rng.choice([-1.0, 1.0]) * inputs.q_max
            assert abs(g @ xs) <= b[k] * (1 + 1e-9)


def test_not_schur_is_reported(inputs):
    law = dataclasses.replace(inputs.law, spectral_radius=1.2)
    res = lb.level_bound(law, inputs.rows, inputs.levels["q_max"], s3_max=inputs.s3_max)
    assert res.status == "not_schur"
    with pytest.raises(ValueError):
        inv.mrpi_support(np.diag([1.1, 0.5]), [inv.Disturbance.scalar([1.0, 0.0], 1.0)],
                         np.eye(2))


def test_grouped_disturbance_through_every_stage(inputs):
    """Δd as a grouped disturbance (docs/derivation.md §13) goes through F, the rows and O."""
    T = 0.01  # three taps into ε3, ε2, ε1 (the structure of the Δd input)
    J = [T * np.eye(8)[4], T**2 * np.eye(8)[3], T**3 * np.eye(8)[2]]
    dd = inv.Disturbance.grouped([inputs.law.lift(j) for j in J], 5.0, "dd")
    dist = (*inputs.levels["q_max"], dd)
    res = lb.level_bound(inputs.law, inputs.rows, dist, s3_max=inputs.s3_max, with_O=True,
                         lp_solver=inv.daqp_lp, with_rakovic=False)
    assert res.support.converged
    assert res.polytope is not None and res.polytope.n_past == 2
    base = lb.level_bound(inputs.law, inputs.rows, inputs.levels["q_max"],
                          s3_max=inputs.s3_max, with_rakovic=False)
    assert res.tracking["eps3"] > base.tracking["eps3"]
    assert math.isfinite(res.tracking["theta-v1"])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 4), m=st.integers(1, 2),
       k=st.integers(1, 5), rho=st.floats(0.3, 0.95))
def test_support_is_the_brute_force_maximum_property(seed, n, m, k, rho):
    """For random Schur A, inputs and directions, h_{F_k} is the maximum over all ±w̄
    sequences, and the infinite-horizon bound lies above every finite one."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= rho / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-12)
    dist = [inv.Disturbance.independent(rng.standard_normal((n, m)),
                                        rng.uniform(0.1, 2.0, m))]
    G = rng.standard_normal((3, n))
    h = inv.finite_support(A, dist, G, k)[k]
    np.testing.assert_allclose(h, _brute_force(A, dist, G, k), rtol=1e-12, atol=1e-14)
    up = inv.mrpi_support(A, dist, G).upper
    assert np.all(up >= h * (1 - 1e-12))


# ------------------------------------------------------------------------------------------
# 4. row margins on constructed rows (upper-only, lower-only, two-sided, with ŝ3)
# ------------------------------------------------------------------------------------------

# rows lo ≤ L_x x + l_s3 ŝ3 ≤ hi: two-sided; upper-only with an ŝ3 term; lower-only with
# lo > 0 (violated on a symmetric F, which contains 0); two-sided with an ŝ3 term; and one
# two-sided row whose room is exactly 0 (active, not inactive)
_ROWS = lb.ConstraintRows(
    L_x=np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0], [3.0, -1.0], [0.5, 0.5]]),
    l_s3=np.array([0.0, -2.0, 0.0, 0.5, 0.0]),
    lo=np.array([-1.0, -np.inf, 0.5, -3.0, -0.25]),
    hi=np.array([1.0, 4.0, np.inf, 2.0, 0.25]),
    names=("two", "upper", "lower", "two+s3", "tight"),
    kinds=("qp",) * 5,
)
_H_ROWS = np.array([0.3, 1.0, 0.2, 1.5, 0.25])  # h_F of each row (given)
_S3 = 0.5


def test_row_margins_by_hand():
    m = lb.row_margins(_ROWS, _H_ROWS, _S3)
    # sup = h_F + |l_s3| s̄3
    np.testing.assert_array_equal(m.sup, [0.3, 2.0, 0.2, 1.75, 0.25])
    # upper rooms hi − sup, lower rooms −sup − lo (+inf for a missing side)
    np.testing.assert_array_equal(m.room_hi, [0.7, 2.0, np.inf, 0.25, 0.0])
    np.testing.assert_allclose(m.room_lo, [0.7, np.inf, -0.7, 1.25, 0.0], rtol=1e-15)
    np.testing.assert_allclose(m.room, [0.7, 2.0, -0.7, 0.25, 0.0], rtol=1e-15)
    # relative to the binding side's bound: |hi| = 1, 4, (lower-only) |lo| = 0.5, |hi| = 2
    np.testing.assert_allclose(m.relative_room, [0.7, 0.5, -1.4, 0.125, 0.0], rtol=1e-15)
    assert m.inactive.tolist() == [True, True, False, True, False]  # room 0 is active
    assert not m.all_inactive
    assert (m.tightest, m.tightest_absolute) == (2, 2)
    # scale margin: (bound − |l_s3| s̄3)/h_F per row; the violated lower-only row gives −2.5
    assert m.scale_row == 2 and m.scale_margin == pytest.approx(-2.5, rel=1e-15)


def test_row_margins_all_inactive_scale_margin():
    keep = [0, 1, 3]
    rows = lb.ConstraintRows(_ROWS.L_x[keep], _ROWS.l_s3[keep], _ROWS.lo[keep], _ROWS.hi[keep],
                             tuple(_ROWS.names[k] for k in keep), ("qp",) * 3)
    m = lb.row_margins(rows, _H_ROWS[keep], _S3)
    assert m.all_inactive
    # (1 − 0)/0.3, (4 − 1)/1, (2 − 0.25)/1.5: the smallest is the ŝ3 row's 1.1667
    assert m.scale_row == 2 and m.scale_margin == pytest.approx(1.75 / 1.5, rel=1e-15)
    assert m.tightest == 2 and m.tightest_absolute == 2
    # scaling every disturbance by the margin leaves exactly zero room on that row
    m2 = lb.row_margins(rows, _H_ROWS[keep] * m.scale_margin, _S3)
    assert m2.room[2] == pytest.approx(0.0, abs=1e-15)


def test_one_sided_rows_push_both_sides_inward_by_the_s3_term():
    H, h, names = _ROWS.one_sided(_S3)
    # upper sides of rows with a finite hi, then lower sides (−L_x x ≤ −lo) of finite lo
    assert names == ("two (upper)", "upper (upper)", "two+s3 (upper)", "tight (upper)",
                     "two (lower)", "lower (lower)", "two+s3 (lower)", "tight (lower)")
    np.testing.assert_array_equal(H, np.vstack([_ROWS.L_x[[0, 1, 3, 4]],
                                                -_ROWS.L_x[[0, 2, 3, 4]]]))
    np.testing.assert_array_equal(h, [1.0, 4.0 - 1.0, 2.0 - 0.25, 0.25,
                                      1.0, -0.5, 3.0 - 0.25, 0.25])


def test_rows_from_qp_evaluates_rows_at_the_unconstrained_solution():
    from types import SimpleNamespace

    rng = np.random.default_rng(5)
    n_x, nz, nr = 3, 4, 5
    law = SimpleNamespace(n_x=n_x, K_z=rng.standard_normal((nz, n_x + 1)))
    A, E = rng.standard_normal((nr, nz)), rng.standard_normal((nr, n_x + 1))
    lo0, hi0 = -rng.uniform(1, 2, nr), rng.uniform(1, 2, nr)
    M0 = rng.standard_normal((2, n_x + 1))
    rows = lb.rows_from_qp(law, A, E, lo0, hi0, [f"r{k}" for k in range(nr)], M0=M0,
                           lo_p=np.array([-1.0, -np.inf]), hi_p=np.array([1.0, 3.0]),
                           names_p=("p0", "p1"))
    p = rng.standard_normal(n_x + 1)  # [x; ŝ3]
    z = law.K_z @ p
    # a QP row lo0 + E p ≤ A z ≤ hi0 + E p is lo0 ≤ A z − E p ≤ hi0
    want = np.concatenate([A @ z - E @ p, M0 @ p])
    np.testing.assert_allclose(rows.L_x @ p[:n_x] + rows.l_s3 * p[n_x], want, rtol=1e-13)
    assert rows.kinds == ("qp",) * nr + ("parameter",) * 2
    assert rows.names[-2:] == ("p0", "p1")
    np.testing.assert_array_equal(rows.lo, np.r_[lo0, -1.0, -np.inf])
    np.testing.assert_array_equal(rows.hi, np.r_[hi0, 1.0, 3.0])
