"""The assumption ledger A1–A6 (docs/derivation.md §11): statuses, rules, outputs, and the
simulation evidence, including Monte Carlo plants drawn from ``[plant.range]``."""

from __future__ import annotations

import dataclasses
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import CERTIFIED_CORE, DEG, EXAMPLES, make_design

from pamcert.certificate.assumptions import assumption_checks, assumption_ledger
from pamcert.certificate.disturbance_bounds import (
    disturbance_rate_bound,
    lumped_disturbance_bound,
    nominal_coefficients,
    plant_coefficient_ranges,
)
from pamcert.design.loader import load_design, parse_design_text
from pamcert.design.types import CertificateSettings
from pamcert.model import build_model
from pamcert.pipeline import certify
from pamcert.render.console import summary_line


def ledger_checks(design, simulation=None):
    model = build_model(design)
    ledger, checks = assumption_checks(design, assumption_ledger(design, model), simulation)
    return {a.name: a for a in ledger}, {c.id: c for c in checks}


def fake_simulation(scenario="s", **arrays):
    """A stand-in for SimulationResult: one rh-eso-mpc run with the given trajectories."""
    n = len(next(iter(arrays.values())))
    fields = {k: None for k in ("theta", "omega", "v1", "v2", "w_d", "dd", "u_applied")}
    fields.update({k: np.asarray(v, dtype=float) for k, v in arrays.items()})
    run = SimpleNamespace(controller="rh-eso-mpc", scenario=scenario,
                          qp_status=np.array(["solved"] * n),
                          metrics=SimpleNamespace(), **fields)
    return SimpleNamespace(runs=(run,), scenarios=(SimpleNamespace(name=scenario),),
                           monte_carlo=None)


def test_neglected_dw_fails_unless_listed():
    design = make_design("fast", neglect=(), l_weight=50.0)
    result = certify(design, simulate=False)
    dw = next(c for c in result.checks if c.id == "assume.dw")
    assert dw.status == "fail" and 'neglect = ["dw"]' in dw.message
    assert result.verdict == "not_certified"
    accepted = certify(make_design("fast", l_weight=50.0), simulate=False)  # lists "dw"
    dw = next(c for c in accepted.checks if c.id == "assume.dw")
    assert dw.status == "warn" and "accepted" in dw.message
    assert accepted.verdict == "certified"
    assert accepted.verdict_text == "CERTIFIED, NEGLECTING dw"
    assert "CERTIFIED, NEGLECTING dw" in summary_line(accepted)
    data = accepted.to_dict()
    assert data["verdict_text"] == "CERTIFIED, NEGLECTING dw"
    names = [a["name"] for a in data["assumptions"]]
    assert names == ["plant_box", "w_bound", "dw", "sampled_data", "initial_state",
                     "parameter_ranges"]
    dwj = data["assumptions"][2]
    assert dwj["status"] == "neglected" and dwj["accepted"] is True and dwj["value"] is None
    # the a-priori bound of §13, nominal plant, Δū = 2ū, θ̄ = 15°, θ̄' = 30°/s
    np.testing.assert_allclose(dwj["derived"], 133.5258, rtol=1e-6)
    json.dumps(data)


def test_given_dw_warns_and_fails_when_a_simulation_exceeds_it():
    design = make_design("fast", dw_max=20.0)
    led, checks = ledger_checks(design)
    assert led["dw"].status == "given" and checks["assume.dw"].status == "warn"
    assert "not simulated" in checks["assume.dw"].message
    sim = fake_simulation(dd=[0.0, 12.0, -15.0, 3.0])
    led, checks = ledger_checks(design, sim)
    assert checks["assume.dw"].status == "warn"
    assert led["dw"].observed.value == 15.0 and led["dw"].observed.step == 2
    np.testing.assert_allclose(checks["assume.dw"].margin, (20 - 15) / 20, rtol=1e-12)
    led, checks = ledger_checks(design, fake_simulation(dd=[0.0, 25.0]))
    assert checks["assume.dw"].status == "fail"
    assert "|Δd| = 25 > Δ̄d = 20" in checks["assume.dw"].message


def test_w_bound_rules():
    # given w̄d = 10 above the derived 9.0229 (nominal plant, θ̄ = s̄1): proved
    led, checks = ledger_checks(make_design("fast"))
    assert led["w_bound"].status == "proved" and checks["assume.w_bound"].status == "pass"
    # independent reference: kw s̄1² ū + (g/l) sin s̄1
    c = nominal_coefficients(dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8,
                                  k0=100.0, N=8))
    ref = c["kw"] * (15 * DEG) ** 2 * 1000 + 9.8 / 0.3 * math.sin(15 * DEG)
    assert ref <= led["w_bound"].derived <= ref * (1 + 1e-14)
    # a mass range makes b0' differ from b0: the given 10 is below the derived bound: given,
    # and the design itself refutes it (the vertex m = 0.9 kg at ±15°, ±ū reaches ~14.6), so
    # the check fails with that witness
    design = dataclasses.replace(make_design("fast"), plant_range={"m": (0.9, 1.1)})
    led, checks = ledger_checks(design)
    assert led["w_bound"].status == "given" and checks["assume.w_bound"].status == "fail"
    assert "refuted by the design itself: at m = 0.9 kg" in checks["assume.w_bound"].message
    b0 = c["b0"]
    ref = (b0 / 0.9 - b0) * 1000 + abs(c["b1"] / 0.9 - c["b1"]) * 15 * DEG \
        + c["kw"] / 0.9 * (15 * DEG) ** 2 * 1000 + 9.8 / 0.3 * math.sin(15 * DEG)
    np.testing.assert_allclose(led["w_bound"].derived, ref, rtol=1e-12)
    assert led["w_bound"].derived >= ref
    # without w_max the certificate's w̄d is the nominal model's: given, and it says what to write
    design = dataclasses.replace(design, constraints=dataclasses.replace(
        design.constraints, w_max=None))
    led, checks = ledger_checks(design)
    assert led["w_bound"].status == "given"
    assert "write constraints.w_max = 14.62" in checks["assume.w_bound"].message


def test_plant_box_from_the_reference_envelope():
    base = make_design("fast")
    env = dataclasses.replace(base.constraints, ref_max=np.array([10 * DEG, 30 * DEG]),
                              r_max=np.array([4 * DEG, 50 * DEG]))
    led, checks = ledger_checks(dataclasses.replace(base, constraints=env))
    a = led["plant_box"]
    assert a.status == "proved" and checks["assume.plant_box"].status == "pass"
    np.testing.assert_allclose(a.extra["theta_max"], 15 * DEG, rtol=1e-12)  # 10 + 4 + 1
    np.testing.assert_allclose(a.extra["omega_max"], 90 * DEG, rtol=1e-12)  # 30 + 50 + 10
    assert a.extra["angle_within_s1"] and not a.extra["rate_within_s2"]
    assert "uses θ̄, θ̄' instead of s̄1, s̄2" in checks["assume.plant_box"].message
    # a TD output above ref_max contradicts the envelope: fail
    sim = fake_simulation(theta=[0.0, 0.1], omega=[0.0, 0.1], v1=[0.0, 11 * DEG],
                          v2=[0.0, 0.1])
    _, checks = ledger_checks(dataclasses.replace(base, constraints=env), sim)
    assert checks["assume.plant_box"].status == "fail"
    assert "exceeds constraints.ref_max" in checks["assume.plant_box"].message
    # Table 1's r̄1 = 20°: θ̄ = 31° > s̄1, and the derived w̄ uses 31°
    env20 = dataclasses.replace(env, r_max=np.array([20 * DEG, 50 * DEG]))
    led, _ = ledger_checks(dataclasses.replace(base, constraints=env20))
    assert led["plant_box"].status == "proved"
    c = nominal_coefficients(dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8,
                                  k0=100.0, N=8))
    ref = c["kw"] * (31 * DEG) ** 2 * 1000 + 9.8 / 0.3 * math.sin(31 * DEG)
    np.testing.assert_allclose(led["w_bound"].derived, ref, rtol=1e-12)
    assert led["w_bound"].status == "given"  # 10 < 19.2
    # marked given: s̄1, s̄2 are the box, and a simulation beyond them fails
    given = dataclasses.replace(base, constraints=env,
                                certificate=CertificateSettings(neglect=("dw",),
                                                                given=("plant_box",)))
    led, checks = ledger_checks(given, fake_simulation(theta=[0.0, 16 * DEG],
                                                       omega=[0.0, 0.0]))
    assert led["plant_box"].status == "given" and checks["assume.plant_box"].status == "fail"


def test_sampled_plant_scope_puts_eta1_into_the_sets():
    base = make_design("fast")
    led, checks = ledger_checks(base)
    assert led["sampled_data"].status == "out_of_scope"
    assert checks["assume.sampled_data"].status == "warn"
    sampled = dataclasses.replace(base, certificate=CertificateSettings(
        scope="sampled-plant", neglect=("dw",)))
    led, checks = ledger_checks(sampled)
    assert led["sampled_data"].status == "proved"
    # η̄1 = (T/2) θ̈̄, θ̈̄ = b0 ū + b1 s̄1 + w̄d (given w̄d = 10), by hand
    c = nominal_coefficients(dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8,
                                  k0=100.0, N=8))
    acc = c["b0"] * 1000 + c["b1"] * 15 * DEG + 10.0
    np.testing.assert_allclose(led["sampled_data"].value, 0.005 * acc, rtol=1e-12)
    # the ε3 row at s = 1 is tightened by 2 η̄1 / T = θ̈̄ from η1 alone (the ε3 entries of
    # F_e J_η are 0, -1/T, 1/T): this is what makes every sampled-plant certificate fail
    result = certify(sampled, simulate=False)
    t = result.tightening
    k = t.row_names.index("eps3")
    assert t.phi[1, k] >= acc
    assert next(c for c in result.checks if c.id == "sets.state_nonempty").status == "fail"
    assert result.verdict == "not_certified"


def test_initial_state_fails_when_step_0_is_infeasible():
    design = make_design("fast")
    sim = fake_simulation(theta=[0.0, 0.0])
    sim.runs[0].qp_status = np.array(["infeasible", "solved"])
    _, checks = ledger_checks(design, sim)
    assert checks["assume.initial_state"].status == "fail"
    assert "not feasible at step 0" in checks["assume.initial_state"].message


def test_certified_example_certifies_with_nothing_neglected():
    design = parse_design_text(CERTIFIED_CORE, path="certified.toml")
    result = certify(design, simulate=False)
    assert result.verdict == "certified" and result.neglecting == []
    statuses = {a.name: a.status for a in result.assumptions}
    assert statuses == {"plant_box": "proved", "w_bound": "proved", "dw": "given",
                        "sampled_data": "out_of_scope", "initial_state": "given",
                        "parameter_ranges": "given"}
    eta = next(a for a in result.assumptions if a.name == "sampled_data")
    assert eta.extra["ratio"]["eps3"] > 1  # the sampled-plant scope would not certify it


def test_sampled_data_ratios_of_the_reference_design():
    # docs/derivation.md §14: for the reference design (ω_c = 10.5, ω_o = 40 rad/s) at
    # T = 10 ms the ε3 row needs 4.7× its bound and ε2 3.0× (w̄d = 10 given)
    design = load_design(EXAMPLES.parent / "tests" / "data" / "reference_dw_given.toml")
    result = certify(design, simulate=False)
    eta = next(a for a in result.assumptions if a.name == "sampled_data")
    assert round(eta.extra["ratio"]["eps3"], 1) == 4.7
    assert round(eta.extra["ratio"]["eps2"], 1) == 3.0
    assert "eps3 row needs 4.7× its bound" in next(
        c for c in result.checks if c.id == "assume.sampled_data").message


def test_paper_examples_list_their_neglect_and_stay_not_certified():
    for n in (1, 2, 3):
        d = load_design(EXAMPLES / f"paper_table{n}.toml")
        assert d.certificate.neglect == ("dw",)
        result = certify(d, simulate=False)
        assert result.verdict == "not_certified"
        dw = next(c for c in result.checks if c.id == "assume.dw")
        assert dw.status == "warn"


def test_html_report_has_the_ledger_and_lists_conditions_first():
    from pamcert.render.html.context import render_html

    result = certify(make_design("fast", l_weight=50.0), simulate=False)
    html = render_html(result)
    assert 'id="assumption-ledger"' in html
    for name in ("assume.plant_box", "assume.w_bound", "assume.dw", "assume.sampled_data",
                 "assume.initial_state", "assume.parameter_ranges"):
        assert f'<tr id="{name}">' in html
    box = html[html.index('id="verdict"'):html.index('class="headline"')]
    assert "CERTIFIED, NEGLECTING dw" in box
    assert box.index("NEGLECTED") < box.index("GIVEN")  # neglected first, then given
    assert 'id="verdict-assumptions"' in box


# --------------------------------------------------------------------------------------------
# The true plant drawn from the box (docs/derivation.md §12, §13)
# --------------------------------------------------------------------------------------------

def test_sample_plant_takes_the_vertices_first():
    from pamcert.simulation.montecarlo import sample_plant

    ranges = {"m": (0.9, 1.1), "k0": (90.0, 110.0)}
    vertices = [sample_plant(ranges, k, 7) for k in range(4)]
    assert sorted((v["k0"], v["m"]) for v in vertices) == [
        (90.0, 0.9), (90.0, 1.1), (110.0, 0.9), (110.0, 1.1)]
    inner = sample_plant(ranges, 4, 7)
    assert 90 <= inner["k0"] <= 110 and 0.9 <= inner["m"] <= 1.1
    assert sample_plant({}, 0, 7) == {}


@pytest.mark.parametrize("mass", [0.9, 1.1])
def test_simulated_true_plant_stays_below_the_derived_bounds(mass):
    """Δ̄d and w̄ of §12–§13 over the box m ∈ [0.9, 1.1] are never below what the simulator
    measures on a vertex plant, with the controller on the nominal b0, b1."""
    from pamcert.certificate.lmi import certify_lmi
    from pamcert.certificate.terminal import terminal_sets
    from pamcert.certificate.tightening import tighten
    from pamcert.simulation.run import SimSetup, run_scenario

    design = load_design(EXAMPLES / "certified.toml")
    design = dataclasses.replace(design, plant_range={"m": (0.9, 1.1)})
    model = build_model(design)
    lmi, _ = certify_lmi(model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius)
    tight, _ = tighten(design, model)
    tight_paper, _ = tighten(design, model, formulation="paper")
    terminal, _ = terminal_sets(design, model, tight, tight_paper)
    setup = SimSetup(design=design, model=model, P=lmi.P, tightening=tight,
                     terminal=terminal, sigma=None)
    scenario = dataclasses.replace(design.scenarios[0], duration=3.0)  # the 8° step
    run = run_scenario(setup, scenario, "rh-eso-mpc", plant_parameters={"m": mass})
    nominal = run_scenario(setup, scenario, "rh-eso-mpc")
    assert run.metrics.max_abs_w_d != nominal.metrics.max_abs_w_d  # the plant did change
    nom = {k: float(getattr(design.plant, k)) for k in ("R", "l", "L0", "b", "p0", "m", "g",
                                                        "k0", "N")}
    ctrl = nominal_coefficients(nom)
    box = plant_coefficient_ranges(nom, design.plant_range)
    theta = float(np.max(np.abs(run.theta)))
    omega = float(np.max(np.abs(run.omega)))
    # w_d as the simulator defines it, against w̄ over the box at the simulated |θ|
    w_bar = lumped_disturbance_bound(box, ctrl, theta, design.constraints.u_max).total
    assert run.metrics.max_abs_w_d <= w_bar
    dd_bar = disturbance_rate_bound(box, ctrl, theta, omega, design.constraints.u_max,
                                    design.T).total
    assert run.metrics.max_abs_dd <= dd_bar
    # η1(i) = (θ(i+1) − θ(i))/T − θ'(i) of the simulated plant, against η̄1 = (T/2) θ̈̄
    from pamcert.certificate.disturbance_bounds import sampled_residual_bound

    eta = np.abs(np.diff(run.theta) / design.T - run.omega[:-1])
    eta_bar = sampled_residual_bound(box, theta, design.constraints.u_max, design.T).total
    assert 0 < float(np.max(eta)) <= eta_bar
    # the simulator's w_d contains (b0' − b0) u: check it on one step by hand
    i = 50
    true = nominal_coefficients({**nom, "m": mass})
    th, u = float(run.theta[i]), float(run.u_applied[i])
    hand = ((true["b0"] - ctrl["b0"]) * u - (true["b1"] - ctrl["b1"]) * th
            + true["kw"] * th * th * u - true["g_over_l"] * math.sin(th))
    np.testing.assert_allclose(run.w_d[i], hand, rtol=1e-12, atol=1e-12)


def test_no_design_certifies_in_sampled_plant_scope():
    """The proof of examples/certified_sampled.toml: the ε3 row at s = 1 needs
    h_eps3 > θ̈̄ ≥ b0 u_max + b1 θ̄ + w̄d, the input rows h_eps3 < b0 u_max − w̄d. Random
    periods, gains (bandwidth form), input bounds and ESO bounds: one of the two always fails."""
    from pamcert.certificate.tightening import tighten

    rng = np.random.default_rng(11)
    tried = 0
    for _ in range(12):
        T = float(rng.uniform(0.0005, 0.02))
        wc, wo = float(rng.uniform(2, 20)), float(rng.uniform(10, 200))
        b0 = 0.0497359197162173
        design = make_design(((wc**2 / b0, 2 * wc / b0), (3 * wo, 3 * wo**2, wo**3)), T=T,
                             u_max=float(rng.uniform(50, 5000)),
                             eps_max=(1 * DEG, float(rng.uniform(0.1, 10)),
                                      float(rng.uniform(0.5, 300))))
        design = dataclasses.replace(design, certificate=CertificateSettings(
            scope="sampled-plant", neglect=("dw",)))
        model = build_model(design)
        if model.spectral_radius >= 1:
            continue
        t, checks = tighten(design, model)
        statuses = {c.id: c.status for c in checks}
        assert "fail" in (statuses["sets.state_nonempty"], statuses["sets.input_nonempty"])
        k = t.row_names.index("eps3")
        assert t.phi[1, k] >= b0 * design.constraints.u_max  # the s = 1 term alone
        tried += 1
    assert tried >= 8


def test_grouped_support_never_above_the_tightening_and_why_the_sets_keep_the_step_form():
    """On random designs the grouped support of §13 is never above the per-step support the
    tightening uses; for η1 its increments fall below the one-step support, which is the room
    the shift argument of Lemma 1 needs, so the sets cannot use it."""
    from pamcert.certificate.support import (
        delta_d_directions,
        eta1_directions,
        filtered_support,
        independent_support,
        zeta_directions,
    )
    from pamcert.certificate.tightening import support_sums

    rng = np.random.default_rng(5)
    deficits = []
    for _ in range(6):
        wc, wo = float(rng.uniform(3, 15)), float(rng.uniform(20, 80))
        b0 = 0.0497359197162173
        design = make_design(((wc**2 / b0, 2 * wc / b0), (3 * wo, 3 * wo**2, wo**3)),
                             dw_max=20.0)
        model = build_model(design)
        A, Fe, T = model.loop.A, model.lifted.Fe, design.T
        for J, w in ((delta_d_directions(T), 20.0), (eta1_directions(T), 0.3)):
            E = zeta_directions(Fe, J)
            grouped = filtered_support(A, np.eye(8), E, w, 6)
            independent = independent_support(A, np.eye(8), E, w, 6)
            assert np.all(grouped <= independent * (1 + 1e-12) + 1e-300)
            steps = support_sums(np.eye(8), A, E, np.full(3, w), 6)
            np.testing.assert_allclose(independent, steps, rtol=1e-12, atol=1e-300)
            one_step = np.array([np.abs(np.linalg.matrix_power(A, s) @ E).sum(axis=1) * w
                                 for s in range(6)])
            deficits.append(float(np.min(np.diff(grouped, axis=0) - one_step)))
    assert min(deficits) < -1.0  # η1: the grouped increment misses the one-step room


def test_reconstructed_eps2_eps3_do_not_change_the_decision():
    """In initial_state = "reconstructed" mode ζ̂(0) differs from ζ only in ε2, ε3 (r = v − ŝ
    and the ε1 history are exact: θ is measured). Columns 3, 4 of A_ζ are zero, K_u has no ε
    entries and the sound rows start at s = 1, so the decision of Prob 1 does not depend on
    them: the reconstruction error in Δd and η1 never reaches the plant (docs/derivation.md §11)."""
    from pamcert.certificate.lmi import certify_lmi
    from pamcert.certificate.terminal import terminal_sets
    from pamcert.certificate.tightening import tighten
    from pamcert.simulation.mpc import problem_from_certificate

    design = parse_design_text(CERTIFIED_CORE, path="certified.toml")
    model = build_model(design)
    np.testing.assert_array_equal(model.loop.A[:, 3:5], 0.0)
    lmi, _ = certify_lmi(model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius)
    tight, _ = tighten(design, model)
    tight_paper, _ = tighten(design, model, formulation="paper")
    terminal, _ = terminal_sets(design, model, tight, tight_paper)
    assert np.all(tight.K_u[2:] == 0)
    mpc = problem_from_certificate(model, P=lmi.P, tightening=tight, terminal=terminal,
                                   Q=design.mpc.Q, R=design.mpc.R,
                                   horizon=design.mpc.horizon, formulation="sound",
                                   u_max=design.constraints.u_max)
    rng = np.random.default_rng(3)
    solved = 0
    for _ in range(5):
        x0 = rng.uniform(-0.3, 0.3, 8) * np.concatenate([tight.bounds[:3], [0, 0],
                                                         tight.bounds[5:]])
        lbar = np.zeros(6)
        a = mpc.solve(x0, lbar, 0.5)
        x1 = x0.copy()
        x1[3:5] = rng.uniform(-1, 1, 2) * tight.bounds[3:5] * 3  # far outside its own rows
        b = mpc.solve(x1, lbar, 0.5)
        assert a.status == b.status
        if a.status == "solved":
            solved += 1
            np.testing.assert_allclose(a.H, b.H, rtol=1e-6, atol=1e-8)
    assert solved >= 3


def test_du_max_derives_the_delta_d_the_sets_use():
    """§13 with Δū = 200 (nominal plant, θ̄ = 15°, θ̄' = 30°/s): Δ̄d = 31.26 rad/s³ enters the
    tightening; the input rate is a given assumption that the simulation checks."""
    from pamcert.certificate.tightening import tighten

    design = make_design("fast", du_max=200.0, neglect=())
    model = build_model(design)
    tight, _ = tighten(design, model)
    c = nominal_coefficients(dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8,
                                  k0=100.0, N=8))
    th, om, T = 15 * DEG, 30 * DEG, 0.01
    ref = (c["kw"] * th**2 * 200 / T + 2 * c["kw"] * 1000 * th * om
           + (2 * c["b1"] + c["g_over_l"]) * om)
    np.testing.assert_allclose(tight.dd_max, ref, rtol=1e-12)
    np.testing.assert_allclose(tight.dd_max, 31.260, atol=5e-4)
    np.testing.assert_allclose(tight.disturbance_max[1:], [T**3 * ref, T**2 * ref, T * ref],
                               rtol=1e-12)
    led, checks = ledger_checks(design)
    assert led["dw"].status == "given" and checks["assume.dw"].status == "warn"
    _, checks = ledger_checks(design, fake_simulation(dd=[0.0, 1.0, 2.0],
                                                      u_applied=[0.0, 150.0, -100.0]))
    assert checks["assume.dw"].status == "fail"
    assert "|Δu| = 250 > du_max = 200" in checks["assume.dw"].message


def test_assumption_checks_reach_junit_and_github():
    from pamcert.render.github import check_annotation
    from pamcert.render.junit import render_junit

    result = certify(make_design("fast", neglect=()), simulate=False)
    xml = render_junit([result])
    for name in ("assume.plant_box", "assume.dw", "assume.sampled_data"):
        assert f'name="{name}"' in xml
    dw = next(c for c in result.checks if c.id == "assume.dw")
    note = check_annotation(result, dw)
    assert note.startswith("::error") and "title=assume.dw" in note


def test_q_bound_follows_a_reference_envelope_above_s1():
    from pamcert.certificate.tightening import q_bound

    base = make_design("fast")
    model = build_model(base)
    b1, T = model.coefficients.b1, base.T
    np.testing.assert_allclose(q_bound(base, model), T * 100 * DEG + T * b1 * 35 * DEG,
                               rtol=1e-14)
    wide = dataclasses.replace(base, constraints=dataclasses.replace(
        base.constraints, ref_max=np.array([25 * DEG, 30 * DEG])))
    np.testing.assert_allclose(q_bound(wide, model), T * 100 * DEG + T * b1 * 45 * DEG,
                               rtol=1e-14)
    narrow = dataclasses.replace(base, constraints=dataclasses.replace(
        base.constraints, ref_max=np.array([5 * DEG, 30 * DEG])))
    assert q_bound(narrow, model) == q_bound(base, model)


def test_given_dw_max_without_a_derivable_bound_stays_given():
    """θ̄ > 90°: no a-priori Δ̄d exists, so a given dw_max cannot be 'proved' by it."""
    led, _ = ledger_checks(make_design("fast", dw_max=5.0, s1_max=100 * DEG))
    assert led["dw"].derived is None and led["dw"].status == "given"
    assert led["w_bound"].status == "given" and led["w_bound"].derived is None
    # the same dw_max above the derivable bound (θ̄ = 15°) is proved; below it, given
    led, _ = ledger_checks(make_design("fast", dw_max=1e4))
    assert led["dw"].status == "proved" and led["dw"].derived < 1e4
    led, _ = ledger_checks(make_design("fast", dw_max=5.0))
    assert led["dw"].status == "given" and led["dw"].derived > 5.0


def test_sampled_data_with_a_given_w_max_below_the_plant_terms_is_given():
    """η̄1 = (T/2)(max b0' ū + max b1' θ̄ + w̄d) with the given w̄d in place of the plant's own
    kw θ̄² ū + (g/l̃) sin θ̄ = 9.0229 (nominal plant, θ̄ = 15°): w̄d = 9 is below it, so the
    η̄1 the sets use is not implied by the box and cannot be 'proved'."""
    def sampled(w_max):
        d = make_design("fast", w_max=w_max)
        return dataclasses.replace(d, certificate=dataclasses.replace(d.certificate,
                                                                      scope="sampled-plant"))

    th, u, T = 15 * DEG, 1000.0, 0.01
    c = nominal_coefficients(dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8,
                                  k0=100.0, N=8))
    plant_terms = c["kw"] * th**2 * u + c["g_over_l"] * math.sin(th)
    assert 9.0 < plant_terms < 10.0
    eta_box = T / 2 * (c["b0"] * u + c["b1"] * th + plant_terms)
    led, checks = ledger_checks(sampled(9.0))
    a = led["sampled_data"]
    # given, and refuted by the design itself: one period of the true plant from a point of
    # the plant box reaches |η1| above the η̄1 that rests on the low w̄d (a witness), so it fails
    assert a.status == "given" and checks["assume.sampled_data"].status == "fail"
    assert "refuted by the design itself" in checks["assume.sampled_data"].message
    assert a.value == pytest.approx(T / 2 * (c["b0"] * u + c["b1"] * th + 9.0), rel=1e-12)
    assert a.derived == pytest.approx(eta_box, rel=1e-12) and a.derived > a.value
    assert "raise constraints.w_max" in checks["assume.sampled_data"].message
    led, checks = ledger_checks(sampled(10.0))
    assert led["sampled_data"].status == "proved"
    assert checks["assume.sampled_data"].status == "pass"


def test_accepted_only_marks_a_neglected_assumption():
    # dw listed under neglect, but dw_max is given: the assumption is not neglected, so the
    # listing accepts nothing (and the JSON says so)
    led, checks = ledger_checks(make_design("fast", dw_max=5.0, neglect=("dw",)))
    assert led["dw"].status == "given" and led["dw"].accepted is False
    assert led["dw"].to_dict()["accepted"] is False
    led, checks = ledger_checks(make_design("fast", neglect=("dw",)))
    assert led["dw"].status == "neglected" and led["dw"].accepted is True
    assert checks["assume.dw"].status == "warn"


def test_effective_dd_max_is_none_unless_a_bound_is_given_or_derivable():
    from pamcert.certificate.disturbances import effective_dd_max

    assert effective_dd_max(make_design("fast")) is None  # neglected, not 0
    assert effective_dd_max(make_design("fast", dw_max=7.5)) == 7.5
    assert effective_dd_max(make_design("fast", du_max=200.0)) == pytest.approx(31.260,
                                                                               abs=5e-4)
    assert effective_dd_max(make_design("fast", du_max=200.0, s1_max=100 * DEG)) is None
