"""The polytope O_s of the real sampled loop (``pamcert.certificate.sampled.polytope``).

Its invariance is tested on the linear real loop built here from its blocks (not by the code
under test): points of O_s found by independent LPs (HiGHS through scipy), stepped with the
worst-sign remainder, stay in O_s; the increment form's O_Z likewise with remainders whose
increment respects the proved rate; and the held-remainder inversion returns a known remainder
on samples of the linear ZOH plant.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from _sampled import loop_by_hand
from scipy.optimize import linprog

from pamcert.pipeline import _sampled_polytope


def test_polytope_is_robustly_invariant_for_the_linear_real_loop(sampled_k200):
    """Points of O_s on its boundary (LP maxima of random combinations of its rows, with
    v2 = 0 and |v1| ≤ v̄1), stepped with the worst-sign remainder: the successor is in O_s.
    The loop here is the ZOH plant rows put on the controller rows by hand (not
    :func:`sl.sampled_loop`)."""
    d, r, poly = sampled_k200
    maps, Gam, M = loop_by_hand(d, r)
    rng = np.random.default_rng(3)
    bounds = [(-1e3, 1e3)] * 16
    bounds[5] = (-poly.v_max[0], poly.v_max[0])
    bounds[6] = (0.0, 0.0)
    worst = -np.inf
    for _ in range(25):
        c = rng.standard_normal(len(poly.g)) @ poly.G
        lp = linprog(-c, A_ub=poly.G, b_ub=poly.g, bounds=bounds, method="highs")
        assert lp.status == 0
        X = lp.x
        for _ in range(4):
            rho = rng.choice([-1.0, 1.0], 2) * poly.rho_O
            Xn = M @ X
            Xn[0:2] += Gam * rho
            worst = max(worst, float(poly.excess(Xn)[0]))
    # the LP vertex is feasible to HiGHS's 1e-7 primal tolerance (relative to 1 + |g|)
    assert worst <= 1e-6


def test_no_polytope_without_a_proof(sampled_k200):
    """Nothing proved (no invariant level): no polytope, so no cross-check."""
    d, r, _ = sampled_k200
    res = r.sampled_local
    none = dataclasses.replace(res, levels={k: dataclasses.replace(v, invariant=False)
                                            for k, v in res.levels.items()})
    assert _sampled_polytope(d, r.model, (r.sampled, none)) is None


def test_increment_polytope_is_invariant_for_the_linear_real_loop(sampled_shipped):
    """Points (X, ρ̃(i−1)) of O_Z found by LPs (v2 = 0, |v1| ≤ v̄1, |ρ̃(i−1)| ≤ ρ_O), stepped
    with ρ̃(i) = ρ̃(i−1) ± D_O: the successor (X⁺, ρ̃(i)) is in O_Z."""
    d, r, poly = sampled_shipped
    maps, Gam, M = loop_by_hand(d, r)
    A = np.hstack([poly.G, poly.G_rho])
    # O_Z is a cylinder along the directions no row sees: a box keeps the LP points at the
    # scale of the states (unbounded ones lose the rows' precision to cancellation)
    bounds = [(-1e3, 1e3)] * 18
    bounds[5] = (-poly.v_max[0], poly.v_max[0])
    bounds[6] = (0.0, 0.0)
    bounds[16] = bounds[17] = (-poly.rho_O, poly.rho_O)
    rng = np.random.default_rng(5)
    worst = -np.inf
    for _ in range(25):
        c = rng.standard_normal(len(poly.g)) @ A
        lp = linprog(-c, A_ub=A, b_ub=poly.g, bounds=bounds, method="highs")
        assert lp.status == 0
        X, rho_prev = lp.x[:16], lp.x[16:]
        for _ in range(4):
            rho = rho_prev + rng.choice([-1.0, 1.0], 2) * poly.rate_O
            Xn = M @ X
            Xn[0:2] += Gam * rho
            worst = max(worst, float(poly.excess(Xn, rho)[0]))
    assert worst <= 1e-6  # HiGHS's primal feasibility tolerance, relative to 1 + |g|


def test_held_remainder_is_the_plant_remainder_on_a_linear_plant(sampled_shipped):
    """On samples of the linear ZOH plant driven by a known ρ̃, the inversion returns it."""
    _, _, poly = sampled_shipped
    Phi, Gam, b0 = poly.zoh
    rng = np.random.default_rng(2)
    u = rng.uniform(-100, 100, 50)
    rho = rng.uniform(-0.05, 0.05, (49, 2))
    x = np.zeros((50, 2))
    for i in range(49):
        x[i + 1] = Phi @ x[i] + Gam * (b0 * u[i]) + Gam * rho[i]
    # x ~ 1e-2, Γ1 = 5e-5: rounding 1e-17/5e-5 ≈ 1e-13 relative, far below 1e-9
    np.testing.assert_allclose(poly.held_remainder(x, u), rho, rtol=0, atol=1e-9)
