"""The local-bound stage, its checks, the pipeline wiring and the simulation's cross-check.

The stage (docs/derivation.md §15) on the certified example: both checks pass, the bounds are
those of the derivation's reference values, the JSON carries them; a design whose tightened
row is active on F fails ``bound.local_invariant`` and claims nothing; the requirement rules
of ``bound.local``; ``sim.<name>.local_bound`` on runs inside and outside its assumptions.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import pamcert.certificate.local_bound as lb
from pamcert.design.loader import load_design
from pamcert.design.types import Requirements
from pamcert.pipeline import certify
from pamcert.simulation.local import LocalBoundTest, local_bound_metrics

# the q-only reference design of docs/derivation.md §15 (fixed; the shipped example evolves)
CERTIFIED = Path(__file__).resolve().parent / "data" / "reference_q_only.toml"


@pytest.fixture(scope="module")
def cert():
    d = load_design(CERTIFIED)
    return d, certify(d, simulate=False)


def _checks(checks):
    return {c.id: c for c in checks}


def test_certified_example_stage_and_json(cert):
    d, r = cert
    res = r.local_bound
    assert res is not None and res.invariant
    c = _checks(r.checks)
    assert c["bound.local_invariant"].status == "pass"
    assert c["bound.local"].status == "pass"
    assert c["bound.informative"].status == "warn"  # σ's statement stays beside it
    # docs/derivation.md §15: 0.01855 rad (any reference), 0.0028 rad (settled step)
    assert res.bound("theta-v1", "q_max") == pytest.approx(0.0185539, rel=1e-5)
    assert res.bound("theta-v1", "q_ss") == pytest.approx(0.002751, rel=1e-3)
    # both below s̄1, and the settled one below the example's requirement 0.5 deg
    assert res.bound("theta-v1", "q_max") < d.constraints.s1_max
    assert res.bound("theta-v1", "q_ss") < d.requirements.tracking_error_max
    # q̄_ss = T b1 (s̄1 + r̄1), independently
    q_ss = d.T * r.model.coefficients.b1 * (d.constraints.s1_max + float(d.constraints.r_max[0]))
    assert res.q_ss == pytest.approx(q_ss, rel=1e-12)
    j = r.to_dict()["bound"]["local"]
    assert j["invariant"] is True
    assert set(j["levels"]) == {"q_max", "q_ss"}
    lv = j["levels"]["q_max"]
    assert lv["bounds"]["theta-v1"] == pytest.approx(0.0185539, rel=1e-5)
    assert 0 < lv["rakovic"]["alpha"] < 1 and lv["rakovic"]["s"] > 0
    assert lv["tightest_row"]["name"] == "u@s=0"
    assert lv["tightest_row_absolute"]["name"].startswith("terminal")
    assert "any reference" in lv["assumption"]
    assert "settled step" in j["levels"]["q_ss"]["assumption"]
    assert j["O"]["status"] == "converged" and j["O"]["observable_dimensions"] == 7


def test_active_row_fails_and_claims_no_bound(cert):
    """Tighten r2 at s = 1 below its supremum on F: the row is active, nothing is claimed."""
    d, r = cert
    t = r.tightening
    k_row = t.row_names.index("r2")
    i = r.local_bound.rows.names.index("r2@s=1")
    sup = r.local_bound.levels["q_max"].rows.sup[i]
    phi = t.phi.copy()
    phi[1, k_row] = t.bounds[k_row] - 0.8 * sup
    res, checks = lb.local_bound(d, r.model, dataclasses.replace(t, phi=phi), r.terminal,
                                 r.lmi.P, with_O=False)
    c = _checks(checks)
    assert c["bound.local_invariant"].status == "fail"
    assert "r2@s=1" in c["bound.local_invariant"].message
    assert c["bound.local_invariant"].margin < 0
    assert c["bound.local"].status == "skip"
    assert not res.invariant and res.bound("theta-v1", "q_max") is None


@pytest.mark.parametrize(("moving", "settled", "status"), [
    (None, None, "pass"),        # no requirement: compared with s̄1
    (0.05, 0.005, "pass"),       # both above the bounds (0.01855, 0.00275)
    (0.01, 0.005, "fail"),       # the moving requirement is below the any-reference bound
    (None, 0.002, "fail"),       # the settled requirement is below the settled bound
])
def test_local_check_requirement_rules(cert, moving, settled, status):
    d, r = cert
    d2 = dataclasses.replace(d, requirements=Requirements(
        tracking_error_max=settled, tracking_error_max_moving=moving))
    _, checks = lb.local_bound(d2, r.model, r.tightening, r.terminal, r.lmi.P, with_O=False)
    c = _checks(checks)["bound.local"]
    assert c.status == status
    assert "0.002751" in c.message and "0.01855" in c.message  # both numbers, always
    if settled is not None or moving is not None:
        lims = [x for x in (settled, moving) if x is not None]
        b = {settled: 0.0027512, moving: 0.0185539}
        assert c.margin == pytest.approx(min((x - b[x]) / x for x in lims), rel=1e-3)


def test_paper_formulation_is_skipped_with_a_reason(cert):
    d, _ = cert
    d2 = dataclasses.replace(d, mpc=dataclasses.replace(d.mpc, formulation="paper"))
    r2 = certify(d2, simulate=False)
    c = _checks(r2.checks)
    assert c["bound.local_invariant"].status == "skip"
    assert "sound formulation" in c["bound.local_invariant"].message
    assert r2.local_bound is None and "local" not in r2.to_dict().get("bound", {})


def test_metrics_on_the_linear_loop_stay_in_O_and_within_the_transient_bound(cert):
    """Trajectories of x⁺ = A_cl x + E q from points of O, |q| ≤ q̄: inside O at every step and
    within B_k; with O shrunk the same trajectory leaves it (the test can fail)."""
    _, r = cert
    res = r.local_bound
    test = LocalBoundTest.of(res)
    A = res.law.A_cl
    E = res.levels["q_max"].disturbances[0].taps[0][:, 0]
    o = res.polytope
    rng = np.random.default_rng(3)
    from scipy.optimize import linprog

    for _ in range(5):
        y = linprog(-rng.standard_normal(o.G_y.shape[1]), A_ub=o.G_y, b_ub=o.g,
                    bounds=[(None, None)] * o.G_y.shape[1], method="highs").x
        x0 = 0.999 * y @ o.basis  # a point of O near a vertex
        xs = [x0, x0, x0, x0]  # entry is searched from step 3 on
        for _k in range(300):
            xs.append(A @ xs[-1] + E * rng.choice([-1.0, 1.0]) * res.q_max)
        m = local_bound_metrics(test, np.array(xs), T=0.01, last=len(xs))
        assert m.entry_step == 3 and m.exits == 0 and m.transient_violations == 0
        assert m.worst_ratio <= 1.0
        assert m.max_settled["theta-v1"] <= res.bound("theta-v1") * (1 + 1e-3)
    shrunk = dataclasses.replace(test, g=0.5 * test.g)
    m = local_bound_metrics(shrunk, np.array(xs[:3] + [0.4 * xs[3] / 0.999] + xs[4:]),
                            T=0.01, last=len(xs))
    assert m.entry_step == 3 and m.exits > 0


def test_sim_check_passes_inside_its_assumptions_and_warns_outside():
    """The certified example with constraints.dw_max = 20 rad/s³ (Δd in F and O), on the
    design plant with the oracle initial state: inside the assumptions, every step after
    entry is in O and within the transient bound. The same example without dw_max warns."""
    d = load_design(CERTIFIED)
    scen = tuple(dataclasses.replace(s, duration=2.0) for s in d.scenarios
                 if s.name == "step-design-plant-oracle")
    d20 = dataclasses.replace(d, scenarios=scen, monte_carlo=None, requirements=Requirements(),
                              constraints=dataclasses.replace(d.constraints, dw_max=20.0))
    c = _checks(certify(d20).checks)
    assert c["bound.local_invariant"].status == "pass"
    chk = c["sim.step-design-plant-oracle.local_bound"]
    assert chk.status == "pass", chk.message
    assert 0 < chk.margin < 1
    d0 = dataclasses.replace(d20, constraints=d.constraints)
    chk0 = _checks(certify(d0).checks)["sim.step-design-plant-oracle.local_bound"]
    assert chk0.status == "warn" and "neglects" in chk0.message
