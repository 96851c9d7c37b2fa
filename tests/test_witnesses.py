"""A given number the design itself refutes fails with a witness (a point of the design's own
admissible set); hints and keys name the quantity that was exceeded.

Oracles: the plant coefficients are written out again here from the physical parameters
(den = π N² m l̃², docs/derivation.md §1), the two-period Δd and one-period η1 are integrated
again with scipy's adaptive RK45 at tight tolerances, and the a-priori interval bounds of the
certificate must never be below a witness (they are rigorous upper bounds).
"""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import CERTIFIED_CORE
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.certificate.assumptions import assumption_checks, assumption_ledger
from pamcert.certificate.disturbance_bounds import (
    disturbance_rate_bound,
    lumped_disturbance_bound,
    nominal_coefficients,
    plant_coefficient_ranges,
    sampled_residual_bound,
)
from pamcert.certificate.witnesses import (
    disturbance_rate_witness,
    lumped_disturbance_witness,
    sampled_residual_witness,
)
from pamcert.design.loader import parse_design_text
from pamcert.model import build_model
from pamcert.pipeline import certify

NOM = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
DEG = math.pi / 180


def coefficients(p):
    """b0, b1, kw, g/l̃ written out from eq. (1)'s parameters (docs/derivation.md §1)."""
    den = math.pi * p["N"] ** 2 * p["m"] * p["l"] ** 2
    return (p["R"] * p["k0"] * (3 * p["L0"] ** 2 - p["b"] ** 2) / (2 * den),
            3 * p["R"] ** 2 * p["L0"] * p["p0"] / den, 3 * p["R"] ** 3 * p["k0"] / (2 * den),
            p["g"] / p["l"])


def with_range(text: str, lines: str) -> str:
    return text.replace("[sampling]", f"[plant.range]\n{lines}\n\n[sampling]", 1)


def ledger_checks(design):
    model = build_model(design)
    _, checks = assumption_checks(design, assumption_ledger(design, model), None)
    return {c.id: c for c in checks}


def test_wide_mass_fails_assume_w_bound_without_simulation():
    text = with_range(CERTIFIED_CORE, 'm = ["0.2 kg", "5 kg"]')
    design = parse_design_text(text, path="wide.toml")
    result = certify(design, simulate=False)
    check = next(c for c in result.checks if c.id == "assume.w_bound")
    assert result.verdict == "not_certified" and check.status == "fail"
    assert check.key == "constraints.w_max"
    # the oracle: at m = 0.2 kg every coefficient is 5x the nominal (den ∝ m), and the worst
    # signs are θ = -15°, u = +1000 (or both flipped): every term then adds
    b0, b1, kw, gl = coefficients(NOM)
    b0w, b1w, kww, glw = coefficients({**NOM, "m": 0.2})
    th, u = -15 * DEG, 1000.0
    w = (b0w - b0) * u - (b1w - b1) * th + kww * th * th * u - glw * math.sin(th)
    assert w == pytest.approx(210.76, abs=0.01)
    assert f"|w_d| = {w:.4g} > w̄d = 10" in check.message
    assert "at m = 0.2 kg, θ = -15°, u = 1000" in check.message
    # margin (value - witness)/value; the witness equals w up to rounding of a few operations
    assert check.margin == pytest.approx((10 - w) / 10, rel=1e-12)


def test_covering_w_max_is_not_refuted():
    # m ± 1 %: the interval bound (about 9.7) is below the given 10, so A2 is proved; every
    # witness is below the interval bound, so nothing can refute it
    text = with_range(CERTIFIED_CORE, 'm = ["0.99 kg", "1.01 kg"]')
    checks = ledger_checks(parse_design_text(text, path="narrow.toml"))
    assert checks["assume.w_bound"].status == "pass"
    assert "refuted" not in checks["assume.w_bound"].message


@settings(max_examples=25, deadline=None)
@given(m=st.tuples(st.floats(0.3, 1.0), st.floats(1.0, 3.0)),
       k0=st.tuples(st.floats(50.0, 100.0), st.floats(100.0, 150.0)),
       theta=st.floats(1.0, 80.0), u=st.floats(10.0, 2000.0))
def test_witness_never_above_the_rigorous_bound(m, k0, theta, u):
    ranges = {"m": m, "k0": k0}
    box = plant_coefficient_ranges(NOM, ranges)
    bound = lumped_disturbance_bound(box, nominal_coefficients(NOM), theta * DEG, u).total
    wit = lumped_disturbance_witness(NOM, ranges, theta * DEG, u)
    assert wit.value <= bound * (1 + 1e-12)
    # and the witness is the plant's w_d at its own point (oracle coefficients)
    p = {**NOM, **wit.parameters}
    b0, b1, kw, gl = coefficients(NOM)
    b0w, b1w, kww, glw = coefficients(p)
    th, uu = wit.state["theta"], wit.state["u"]
    w = (b0w - b0) * uu - (b1w - b1) * th + kww * th * th * uu - glw * math.sin(th)
    assert abs(w) == pytest.approx(wit.value, rel=1e-12)  # same few operations, reordered


def _integrate(p, th0, om0, inputs, T):
    """Samples (θ, θ') after each held input, scipy RK45 at rtol 1e-12 (the oracle)."""
    from scipy.integrate import solve_ivp

    b0, b1, kw, gl = coefficients(p)
    out = [(th0, om0)]
    for u in inputs:
        sol = solve_ivp(lambda t, x, u=u: [x[1], b0 * u - b1 * x[0] + kw * x[0] ** 2 * u
                                           - gl * math.sin(x[0])],
                        (0.0, T), out[-1], rtol=1e-12, atol=1e-14)
        out.append((float(sol.y[0, -1]), float(sol.y[1, -1])))
    return out


def test_disturbance_rate_witness_matches_an_independent_integration_and_the_bound():
    T, u_max, du = 0.01, 1000.0, 300.0
    ranges = {"m": (0.8, 1.25)}
    wit = disturbance_rate_witness(NOM, ranges, 15 * DEG, 90 * DEG, u_max, T, du)
    s = wit.state
    (th0, om0), (th1, om1), (th2, om2) = _integrate({**NOM, **wit.parameters}, s["theta"],
                                                    s["omega"], (s["u"], s["u_next"]), T)
    b0, b1, _, _ = coefficients(NOM)
    w0 = (om1 - om0) / T + b1 * th0 - b0 * s["u"]
    w1 = (om2 - om1) / T + b1 * th1 - b0 * s["u_next"]
    # the 1/T² amplifies the integration error: RK45 at rtol 1e-12 on θ' ~ 1 rad/s gives
    # ~1e-12/1e-4 = 1e-8 rad/s³ absolute, against values of order 10–100
    assert abs(w1 - w0) / T == pytest.approx(wit.value, rel=1e-6)
    assert abs(s["u_next"] - s["u"]) <= du
    box = plant_coefficient_ranges(NOM, ranges)
    bound = disturbance_rate_bound(box, nominal_coefficients(NOM), 15 * DEG, 90 * DEG, u_max, T,
                                   du_max=du).total
    assert wit.value <= bound


def test_sampled_residual_witness_matches_an_independent_integration_and_the_bound():
    T, u_max = 0.01, 1000.0
    wit = sampled_residual_witness(NOM, {"m": (0.9, 1.1)}, 15 * DEG, 90 * DEG, u_max, T)
    s = wit.state
    (th0, om0), (th1, _) = _integrate({**NOM, **wit.parameters}, s["theta"], s["omega"],
                                      (s["u"],), T)
    assert abs((th1 - th0) / T - om0) == pytest.approx(wit.value, rel=1e-8)
    box = plant_coefficient_ranges(NOM, {"m": (0.9, 1.1)})
    assert wit.value <= sampled_residual_bound(box, 15 * DEG, u_max, T).total


def test_given_dw_max_refuted_with_an_input_rate_bound():
    # du_max = 300 makes the input steps known; dw_max = 5 rad/s^3 is below the rate the
    # nominal plant reaches for one admissible step at the edge of the box
    text, n = re.subn(r"^dw_max = 20 ", "du_max = 300\ndw_max = 5 ", CERTIFIED_CORE,
                      flags=re.M)
    assert n == 1
    checks = ledger_checks(parse_design_text(text, path="dw.toml"))
    c = checks["assume.dw"]
    assert c.status == "fail" and c.key == "constraints.dw_max"
    assert "refuted by the design itself" in c.message and "|Δd| = " in c.message
    assert "du_max = 300" in c.message and c.margin < 0


def test_given_dw_max_without_input_rate_bound_has_no_witness():
    checks = ledger_checks(parse_design_text(CERTIFIED_CORE, path="certified.toml"))
    assert checks["assume.dw"].status == "warn"
    assert "refuted" not in checks["assume.dw"].message


def test_sampled_plant_eta1_refuted_when_the_given_w_max_is_too_small():
    text = CERTIFIED_CORE.replace('scope = "design-model"', 'scope = "sampled-plant"')
    text, n = re.subn(r"^w_max = 10 ", "w_max = 1 ", text, flags=re.M)
    assert n == 1
    checks = ledger_checks(parse_design_text(text, path="eta.toml"))
    assert checks["assume.w_bound"].status == "fail"
    c = checks["assume.sampled_data"]
    assert c.status == "fail" and c.key == "constraints.w_max"
    assert "|η1| = " in c.message


# ---- the simulation's assumption check: the hint follows the exceeded quantity -------------

def _sim_check(w=1.0, q=0.001, dd=1.0):
    from pamcert.simulation.checks import check_assumptions

    setup = SimpleNamespace(model=SimpleNamespace(w_max=10.0),
                            tightening=SimpleNamespace(q_max=0.02),
                            design=SimpleNamespace(constraints=SimpleNamespace(dw_max=20.0)))
    run = SimpleNamespace(metrics=SimpleNamespace(max_abs_w_d=w, max_abs_q=q, max_abs_dd=dd),
                          info={})
    return check_assumptions(setup, SimpleNamespace(name="s"), run, "sim.s")


@pytest.mark.parametrize("kw, key, phrase", [
    ({"dd": 25.0}, "constraints.dw_max", "Increase constraints.dw_max"),
    ({"w": 12.0}, "constraints.w_max", "Increase constraints.w_max"),
    ({"q": 0.03}, "constraints.r_max", "q_max"),
])
def test_sim_assumption_hint_names_the_exceeded_key(kw, key, phrase):
    c = _sim_check(**kw)
    assert c.status == "fail" and c.key == key and phrase in c.message
    others = {"constraints.dw_max", "constraints.w_max"} - {key}
    for k in others:
        assert f"Increase {k}" not in c.message


def test_sim_assumption_pass_keeps_its_key():
    c = _sim_check()
    assert c.status == "pass" and np.isfinite(c.margin)


# ---- the assume.* checks: the key of a failure is the exceeded quantity's ------------------

def _fake_simulation(**arrays):
    n = len(next(iter(arrays.values())))
    fields = {k: None for k in ("theta", "omega", "v1", "v2", "w_d", "dd", "u_applied")}
    fields.update({k: np.asarray(v, dtype=float) for k, v in arrays.items()})
    run = SimpleNamespace(controller="rh-eso-mpc", scenario="s",
                          qp_status=np.array(["solved"] * n), metrics=SimpleNamespace(),
                          **fields)
    return SimpleNamespace(runs=(run,), scenarios=(SimpleNamespace(name="s"),),
                           monte_carlo=None)


def _checks_with(text, sim):
    design = parse_design_text(text, path="k.toml")
    _, checks = assumption_checks(design, assumption_ledger(design, build_model(design)), sim)
    return {c.id: c for c in checks}


def test_assume_dw_from_du_max_exceeded_input_rate_points_at_du_max():
    # no dw_max, du_max = 300: Δ̄d is derived from du_max (given); a simulated input step of
    # 500 exceeds du_max, so the key to change is constraints.du_max
    text, n = re.subn(r"^dw_max = 20 [^\n]*", "du_max = 300", CERTIFIED_CORE, flags=re.M)
    assert n == 1
    c = _checks_with(text, _fake_simulation(u_applied=[0.0, 500.0, 500.0], dd=[0, 1, 0]))
    dw = c["assume.dw"]
    assert dw.status == "fail" and dw.key == "constraints.du_max"
    assert "|Δu| = 500 > du_max = 300" in dw.message and "(constraints.du_max)" in dw.message


def test_assume_dw_exceeded_rate_points_at_dw_max():
    c = _checks_with(CERTIFIED_CORE, _fake_simulation(dd=[0.0, 25.0, 3.0]))
    assert c["assume.dw"].status == "fail" and c["assume.dw"].key == "constraints.dw_max"


def test_assume_plant_box_exceeded_reference_points_at_ref_max():
    # the TD output above constraints.ref_max (10°): the key is ref_max
    c = _checks_with(CERTIFIED_CORE, _fake_simulation(v1=[0.0, 12 * DEG, 0.0]))
    box = c["assume.plant_box"]
    assert box.status == "fail" and box.key == "constraints.ref_max"
