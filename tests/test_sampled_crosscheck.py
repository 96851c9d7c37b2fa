"""The simulation's cross-check of ``sampled.local_invariant`` / ``sampled.local_bound``.

The design is the certified example with the slower tracking gain k2 = 200 (both sampled local
checks are proved for it). Three things are tested: the polytope O_s is robustly invariant for
the real loop's linear dynamics (checked on points of O_s found by independent LPs, with
the loop matrix built here from its blocks), the simulation's trajectory passes the
cross-check, and a polytope or a bound deliberately shrunk makes the same trajectory fail.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from conftest import CERTIFIED_CORE
from scipy.optimize import linprog

import pamcert.certificate.sampled as sl
from pamcert.design.loader import load_design
from pamcert.design.scenario import parse_scenarios
from pamcert.pipeline import _sampled_polytope, certify
from pamcert.simulation.checks import scenario_checks
from pamcert.simulation.run import SimSetup, run_scenario
from pamcert.simulation.sampled_crosscheck import (
    TD_REST_TOL,
    real_loop_states,
    sampled_local_metrics,
)


@pytest.fixture(scope="module")
def k200(tmp_path_factory):
    text = re.sub(r'omega_c = .*\n', 'k = [2895, 200]\n', CERTIFIED_CORE)
    p = tmp_path_factory.mktemp("k200") / "k200.toml"
    p.write_text(text, encoding="utf-8")
    d = load_design(p)
    r = certify(d, simulate=False)
    status = {c.id: c.status for c in r.checks}
    assert status["sampled.local_invariant"] == "pass"
    poly = sl.sampled_polytope(d, r.model, r.sampled_local)
    assert poly is not None
    return d, r, poly


def _run(d, r, poly, value="8 deg", duration="4 s"):
    setup = SimSetup(design=d, model=r.model, P=r.lmi.P, tightening=r.tightening,
                     terminal=r.terminal, sigma=None, solver="daqp", sampled_local=poly)
    sc = parse_scenarios([{"name": "step", "duration": duration, "plant": "model1",
                           "reference": {"kind": "step", "value": value}}],
                         path="t.toml", key_lines={})[0]
    return setup, sc, run_scenario(setup, sc, "rh-eso-mpc")


def _states(run):
    return real_loop_states(run.theta, run.omega, run.s_hat, run.v1, run.v2, run.l)



def _loop_by_hand(d, r):
    """The nominal real loop at θ0 = 0: the ZOH plant rows put on the controller rows by hand
    (not :func:`sl.sampled_loop`). Returns (maps, Γ, M)."""
    coef = r.model.coefficients
    maps = sl.controller_maps(d, r.model, r.sampled_local.K0)
    Phi, Gam = sl.plant_zoh(coef.b1 + d.plant.g / d.plant.l, d.T)
    M = maps.M_ctrl.copy()
    M[0:2, 0:2] = Phi
    M[0:2] += np.outer(Gam, coef.b0 * maps.K_u)
    return maps, Gam, M

def test_polytope_is_robustly_invariant_for_the_linear_real_loop(k200):
    """Points of O_s on its boundary (LP maxima of random combinations of its rows, with
    v2 = 0 and |v1| ≤ v̄1), stepped with the worst-sign remainder: the successor is in O_s.
    The loop here is the ZOH plant rows put on the controller rows by hand (not
    :func:`sl.sampled_loop`)."""
    d, r, poly = k200
    maps, Gam, M = _loop_by_hand(d, r)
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


def test_simulation_passes_the_cross_check(k200):
    d, r, poly = k200
    setup, sc, run = _run(d, r, poly)
    m = run.metrics.sampled_local
    assert m is not None and m.entry_step is not None
    assert m.exits == 0 and m.transient_violations == 0
    assert m.steps_after_entry > 300
    # the settled error is well within the certified bound, and not vacuous by decades
    assert m.max_settled <= poly.bound
    (chk,) = [c for c in scenario_checks(setup, sc, run) if c.id.endswith(".sampled_local")]
    assert chk.status == "pass", chk.message


def test_shrunken_polytope_or_bound_makes_it_fail(k200):
    d, r, poly = k200
    setup, sc, run = _run(d, r, poly)
    X = _states(run)
    n = run.metrics.steps_simulated
    # the state's largest excess over the run, relative: shrink g until the state leaves
    ex = poly.excess(X[3:n])
    assert ex.max() <= 0
    small = dataclasses.replace(poly, g=poly.g * 0.2)
    m = sampled_local_metrics(small, X, T=d.T, last=n)
    assert m.entry_step is not None and m.exits > 0
    tight = dataclasses.replace(poly, transient=poly.transient * 0.05)
    m2 = sampled_local_metrics(tight, X, T=d.T, last=n)
    assert m2.exits == 0 and m2.transient_violations > 0
    run_small = dataclasses.replace(run, metrics=dataclasses.replace(run.metrics,
                                                                      sampled_local=m))
    (chk,) = [c for c in scenario_checks(dataclasses.replace(setup, sampled_local=small), sc,
                                         run_small) if c.id.endswith(".sampled_local")]
    assert chk.status == "fail" and "contradicts" in chk.message


def test_settled_level_tests_only_steps_with_the_td_at_rest(k200):
    d, r, poly = k200
    _, _, run = _run(d, r, poly)
    X = _states(run)
    n = run.metrics.steps_simulated
    ss = dataclasses.replace(poly, level="q_ss", v_max=(poly.v_max[0], 0.0))
    m = sampled_local_metrics(ss, X, T=d.T, last=n)
    # after the TD's last move v2 alternates ±1e-15 (rounding): counted as at rest
    moving = np.abs(run.v2[:n]) > TD_REST_TOL
    last_move = int(np.flatnonzero(moving)[-1])
    # tested: from the first step at rest to the one before the last (fhan(n−1) unknown)
    assert m.tested_steps == (n - 1) - (last_move + 1)
    assert m.entry_step == last_move + 1


def test_no_polytope_without_a_proof(k200):
    """Nothing proved (no invariant level): no polytope, so no cross-check."""
    d, r, _ = k200
    res = r.sampled_local
    none = dataclasses.replace(res, levels={k: dataclasses.replace(v, invariant=False)
                                            for k, v in res.levels.items()})
    assert _sampled_polytope(d, r.model, (r.sampled, none)) is None


# ------------------------------------------------------------------------------------------
# the increment form (the shipped example: the settled level is proved only that way)
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shipped():
    d = load_design_text_core()
    r = certify(d, simulate=False)
    poly = sl.sampled_polytope(d, r.model, r.sampled_local)
    assert poly is not None and poly.method == "rate" and poly.level == "q_ss"
    return d, r, poly


def load_design_text_core():
    from conftest import EXAMPLES

    return load_design(EXAMPLES / "certified.toml")


def test_increment_polytope_is_invariant_for_the_linear_real_loop(shipped):
    """Points (X, ρ̃(i−1)) of O_Z found by LPs (v2 = 0, |v1| ≤ v̄1, |ρ̃(i−1)| ≤ ρ_O), stepped
    with ρ̃(i) = ρ̃(i−1) ± D_O: the successor (X⁺, ρ̃(i)) is in O_Z."""
    d, r, poly = shipped
    maps, Gam, M = _loop_by_hand(d, r)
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


def test_held_remainder_is_the_plant_remainder_on_a_linear_plant(shipped):
    """On samples of the linear ZOH plant driven by a known ρ̃, the inversion returns it."""
    _, _, poly = shipped
    Phi, Gam, b0 = poly.zoh
    rng = np.random.default_rng(2)
    u = rng.uniform(-100, 100, 50)
    rho = rng.uniform(-0.05, 0.05, (49, 2))
    x = np.zeros((50, 2))
    for i in range(49):
        x[i + 1] = Phi @ x[i] + Gam * (b0 * u[i]) + Gam * rho[i]
    # x ~ 1e-2, Γ1 = 5e-5: rounding 1e-17/5e-5 ≈ 1e-13 relative, far below 1e-9
    np.testing.assert_allclose(poly.held_remainder(x, u), rho, rtol=0, atol=1e-9)


def test_shipped_step_passes_and_a_shrunken_bound_fails(shipped):
    d, r, poly = shipped
    setup, sc, run = _run(d, r, poly, duration="5 s")
    m = run.metrics.sampled_local
    assert m.entry_step is not None and m.exits == 0 and m.transient_violations == 0
    assert m.max_settled <= poly.bound
    (chk,) = [c for c in scenario_checks(setup, sc, run) if c.id.endswith(".sampled_local")]
    assert chk.status == "pass", chk.message
    X = _states(run)
    n = run.metrics.steps_simulated
    tight = dataclasses.replace(poly, transient=poly.transient * 0.3)
    assert sampled_local_metrics(tight, X, T=d.T, last=n, u=run.u_applied).transient_violations
    # a smaller remainder allowance is left by the measured remainder: exits
    small = dataclasses.replace(poly, rate_O=poly.rate_O * 1e-3)
    assert sampled_local_metrics(small, X, T=d.T, last=n, u=run.u_applied).exits
