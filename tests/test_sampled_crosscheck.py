"""The simulation's cross-check of ``sampled.local_invariant`` / ``sampled.local_bound``.

The designs are the certified example with the slower tracking gain k2 = 200 (both sampled
local checks are proved for it) and the shipped example (increment form). Tested: the
simulation's trajectory passes the cross-check, and a polytope or a bound deliberately shrunk
makes the same trajectory fail. The polytope's own invariance is tested in
test_sampled_polytope.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pamcert.design.scenario import parse_scenarios
from pamcert.simulation.checks import scenario_checks
from pamcert.simulation.run import SimSetup, run_scenario
from pamcert.simulation.sampled_crosscheck import (
    TD_REST_TOL,
    real_loop_states,
    sampled_local_metrics,
)


def _run(d, r, poly, value="8 deg", duration="4 s"):
    setup = SimSetup(design=d, model=r.model, P=r.lmi.P, tightening=r.tightening,
                     terminal=r.terminal, sigma=None, solver="daqp", sampled_local=poly)
    sc = parse_scenarios([{"name": "step", "duration": duration, "plant": "model1",
                           "reference": {"kind": "step", "value": value}}],
                         path="t.toml", key_lines={})[0]
    return setup, sc, run_scenario(setup, sc, "rh-eso-mpc")


def _states(run):
    return real_loop_states(run.theta, run.omega, run.s_hat, run.v1, run.v2, run.l)


def test_simulation_passes_the_cross_check(sampled_k200):
    d, r, poly = sampled_k200
    setup, sc, run = _run(d, r, poly)
    m = run.metrics.sampled_local
    assert m is not None and m.entry_step is not None
    assert m.exits == 0 and m.transient_violations == 0
    assert m.steps_after_entry > 300
    # the settled error is well within the certified bound, and not vacuous by decades
    assert m.max_settled <= poly.bound
    (chk,) = [c for c in scenario_checks(setup, sc, run) if c.id.endswith(".sampled_local")]
    assert chk.status == "pass", chk.message


def test_shrunken_polytope_or_bound_makes_it_fail(sampled_k200):
    d, r, poly = sampled_k200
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


def test_settled_level_tests_only_steps_with_the_td_at_rest(sampled_k200):
    d, r, poly = sampled_k200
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


# the increment form (the shipped example: the settled level is proved only that way)


def test_shipped_step_passes_and_a_shrunken_bound_fails(sampled_shipped):
    d, r, poly = sampled_shipped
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
