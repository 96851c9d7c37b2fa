"""The settled-reference level of the real sampled loop with the remainder's increment.

``sampled.local_invariant`` for ``examples/certified.toml`` rests on three bounds, each
tested here against an independent computation: the intersample motion of the nonlinear plant
(a fine RK4 integration over one period), the remainder's slopes (finite differences of the
remainder on a grid), and the set itself (the linear real loop, stepped from its equilibrium
at the envelope's edge with remainder sequences that respect |ρ̃| ≤ ρ̄ and |Δρ̃| ≤ D, never
leaves the row bounds or the tracking bound, while sequences with larger increments do).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import EXAMPLES

import pamcert.certificate.sampled as sl
from pamcert.design.loader import load_design
from pamcert.pipeline import certify


@pytest.fixture(scope="module")
def shipped():
    d = load_design(EXAMPLES / "certified.toml")
    r = certify(d, simulate=False)
    return d, r


def _plant(d, r):
    c = r.model.coefficients
    gl = d.plant.g / d.plant.l
    return c, gl


def test_shipped_example_proves_the_settled_level_in_increment_form(shipped):
    d, r = shipped
    st = {c.id: c.status for c in r.checks}
    assert st["sampled.local_invariant"] == "pass"
    assert st["sampled.local_bound"] == "pass"
    ss = r.sampled_local.levels["q_ss"]
    assert ss.method == "rate" and ss.invariant
    assert r.sampled_local.rate_level is ss
    # well within the requirement (0.5 deg), above the linear loop's static error at 10 deg
    assert ss.theta_v1 < math.radians(0.5)


def test_intersample_bounds_cover_a_fine_integration(shipped):
    d, r = shipped
    c, gl = _plant(d, r)
    T = d.T

    def acc(th, u):
        return c.b0 * u - c.b1 * th + c.kw * th * th * u - gl * math.sin(th)

    for th_s, om_s, u_s in ((0.174, 0.002, 120.0), (0.17, 0.9, 1000.0), (0.01, 0.5, 300.0)):
        th_hat, om_hat = sl.intersample_bounds(d, th_s, om_s, u_s)
        worst_th, worst_om = 0.0, 0.0
        for s_th, s_om, s_u in ((1, 1, 1), (1, 1, -1), (1, -1, 1), (-1, 1, 1)):
            x, v, h = s_th * th_s, s_om * om_s, T / 400
            for _ in range(400):  # RK4, step T/400: error ~1e-14, far below the slack
                k1 = (v, acc(x, s_u * u_s))
                k2 = (v + h / 2 * k1[1], acc(x + h / 2 * k1[0], s_u * u_s))
                k3 = (v + h / 2 * k2[1], acc(x + h / 2 * k2[0], s_u * u_s))
                k4 = (v + h * k3[1], acc(x + h * k3[0], s_u * u_s))
                x += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
                v += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
                worst_th, worst_om = max(worst_th, abs(x)), max(worst_om, abs(v))
        assert worst_th <= th_hat and worst_om <= om_hat
        # not loose: the bound's excess over the start is within 3x the motion's
        # (|θ''| is bounded by its value at the period's largest angle, then doubled at most)
        assert om_hat - om_s <= 3 * (worst_om - om_s) + 1e-9 or worst_om < om_s


def test_remainder_slopes_bound_finite_differences(shipped):
    d, r = shipped
    c, gl = _plant(d, r)
    th_max, u_max = 0.18, 400.0
    L_th, L_u = sl.remainder_slopes(d, r.model, th_max, u_max)

    def rho(th, u):  # the nominal plant's remainder about the linearisation at θ0 = 0
        return c.kw * th * th * u - gl * (np.sin(th) - th)

    th = np.linspace(-th_max, th_max, 401)
    u = np.linspace(-u_max, u_max, 201)
    TH, U = np.meshgrid(th, u)
    h = 1e-6
    d_th = np.abs(rho(TH + h / 2, U) - rho(TH - h / 2, U)) / h
    d_u = np.abs(rho(TH, U + h / 2) - rho(TH, U - h / 2)) / h
    # central differences of a smooth function: error O(h²) ≈ 1e-12, far below the 1e-6 slack
    assert d_th.max() <= L_th * (1 + 1e-6) and d_u.max() <= L_u * (1 + 1e-6)
    # attained at the corner |θ| = θ̄, |u| = ū (within the grid's resolution)
    assert d_th.max() >= 0.99 * L_th and d_u.max() >= 0.99 * L_u


def test_remainder_bound_encloses_the_remainder_and_is_attained(shipped):
    """ρ̄ against the remainder itself on a grid of |θ| ≤ θ̄, |u| ≤ ū. The shipped plant is
    nominal (no ``[plant.range]``), so the remainder about the linearisation at θ0 = 0 is
    ρ = kw θ² u − (g/l̃)(sin θ − θ), whose two parts have the same sign at θ = θ̄, u = ū:
    sup |ρ| = kw θ̄² ū + (g/l̃)(θ̄ − sin θ̄), attained on the grid's corner. The plant terms of
    ρ̄ (all but the scenarios' d, f) must enclose it and equal it up to the outward rounding of
    the coefficient box (a few ulps of the mismatch terms) and the relative 1e-12 of the
    gravity term; the grid values carry ~1e-15 relative error (sin θ − θ cancels two digits),
    so 1e-13 separates a correct bound from one that misses the gravity curvature
    ((g/l̃)(θ̄ − sin θ̄) ≈ 0.03 of ρ̄ ≈ 0.14 here)."""
    d, r = shipped
    c, gl = _plant(d, r)
    th_max, u_max = 0.18, 400.0
    rb, terms = sl.remainder_bound(d, r.model, th_max, u_max)

    def rho(th, u):
        return c.kw * th * th * u - gl * (np.sin(th) - th)

    TH, U = np.meshgrid(np.linspace(-th_max, th_max, 401), np.linspace(-u_max, u_max, 201))
    seen = float(np.abs(rho(TH, U)).max())
    plant_part = sum(v for k, v in terms.items() if k != "d_f")
    assert seen <= plant_part * (1 + 1e-13)
    assert seen >= plant_part * (1 - 1e-11)
    assert rb >= plant_part + terms.get("d_f", 0.0)


def _loop(d, r):
    maps = sl.controller_maps(d, r.model, r.sampled_local.K0)
    c, gl = _plant(d, r)
    return maps, sl.sampled_loop(maps, c.b1 + gl, c.b0, d.T)


def _worst(d, r, increment, rng, steps=1500, runs=6):
    """Largest row use (value / bound) and |θ − v1| on remainder sequences with
    |ρ̃| ≤ ρ̄ and |Δρ̃| ≤ ``increment``, from the equilibrium at v1 = v̄1."""
    ss = r.sampled_local.levels["q_ss"]
    rows = r.sampled_local.rows
    maps, loop = _loop(d, r)
    Grows = np.hstack([rows.L_x, rows.l_s3[:, None]]) @ maps.P_map
    half = np.minimum(rows.hi, -rows.lo)
    rb = ss.w_max[1]
    X0 = np.zeros(16)
    X0[5] = ss.v_max[0]
    for _ in range(4000):
        X0 = loop.M @ X0
    use, err = 0.0, 0.0
    for _ in range(runs):
        X = X0.copy()
        w = np.zeros(2)
        for _ in range(steps):
            w = np.clip(w + rng.choice([-1.0, 1.0], 2) * increment, -rb, rb)
            X = loop.M @ X + loop.N[:, 1:] @ w
            use = max(use, float(np.max(np.abs(Grows @ X) / half)))
            err = max(err, abs(X[0] - X[5]))
    return use, err


def _equilibrium(d, r):
    ss = r.sampled_local.levels["q_ss"]
    maps, loop = _loop(d, r)
    X0 = np.zeros(16)
    X0[5] = ss.v_max[0]
    for _ in range(4000):
        X0 = loop.M @ X0
    return maps, loop, X0


def test_increment_bounded_remainders_stay_within_the_rows(shipped):
    d, r = shipped
    ss = r.sampled_local.levels["q_ss"]
    use, err = _worst(d, r, ss.rate, np.random.default_rng(11))
    assert use <= 1.0 and err <= ss.theta_v1


def test_worst_increments_stay_within_the_rows_arbitrary_remainders_do_not(shipped):
    """Per QP row, the remainder sequence that pushes it hardest, from the row's impulse
    response computed here by stepping the 16-state loop: with increments ≤ D (signs of the
    cumulative response, clipped to |ρ̃| ≤ ρ̄) every row stays within its bound; an arbitrary
    sequence |ρ̃| ≤ ρ̄ (what the bounded-sequence form allows) breaks at least one — the row
    the old analysis reported active."""
    d, r = shipped
    ss = r.sampled_local.levels["q_ss"]
    rows = r.sampled_local.rows
    maps, loop, X0 = _equilibrium(d, r)
    G = np.hstack([rows.L_x, rows.l_s3[:, None]]) @ maps.P_map
    half = np.minimum(rows.hi, -rows.lo)
    N = 800
    resp = np.zeros((N, G.shape[0], 2))            # g M^{N-1-j} N_m for each row g
    V = G.copy()
    for j in range(N - 1, -1, -1):
        resp[j] = V @ loop.N[:, 1:]
        V = V @ loop.M
    cum = np.cumsum(resp[::-1], axis=0)[::-1]      # Σ_{j ≥ m} c_j: the increment's weight
    rb, D = ss.w_max[1], ss.rate

    def row_use(k: int, w: np.ndarray) -> float:
        X = X0.copy()
        for j in range(N):
            X = loop.M @ X + loop.N[:, 1:] @ w[j]
        return abs(float(G[k] @ X)) / half[k]

    rate_use, free_use = [], []
    for k in range(G.shape[0]):
        w_rate = np.clip(np.cumsum(np.sign(cum[:, k]) * D, axis=0), -rb, rb)
        rate_use.append(row_use(k, w_rate))
        free_use.append(row_use(k, np.sign(resp[:, k]) * rb))
    assert max(rate_use) <= 1.0
    # measured: 0.117 of the bound with increments <= D, 2.29x with an arbitrary sequence
    assert max(free_use) > 1.0
