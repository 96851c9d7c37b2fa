"""Closed-loop simulation (pamcert.simulation): the simulator against the lifted model, the
reconstructed initial state, feasibility and the Lyapunov inequality, checks, baselines, Monte
Carlo, CSV and JSON output, the step count shared with the budget.

Design: the fast design of docs/derivation.md's reference designs (k = 2217, 422; β = 90, 2700,
27000) with the Table 1 plant and bounds read in degrees; P = Lyapunov solution with
(1 + 1e-6) Q (what the LMI stage certifies for it); the real tightening, terminal-set and bound
stages.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math

import numpy as np
import pytest
from _designs import lyapunov_P, make_design, stages

from pamcert.certificate.bound import ultimate_bound
from pamcert.certificate.terminal import terminal_sets
from pamcert.design.scenario import parse_monte_carlo, parse_scenarios
from pamcert.model import eso_error_matrix, lifted_coefficients, simulate_eso_errors
from pamcert.render.csv_output import trajectory_csv
from pamcert.simulation import simulate_design
from pamcert.simulation.checks import scenario_checks
from pamcert.simulation.controllers import reconstruct_eps
from pamcert.simulation.run import SimSetup, run_scenario

DEG = math.pi / 180
T = 0.01


@pytest.fixture(scope="module")
def cert():
    st = stages(make_design("fast"))
    term, _ = terminal_sets(st.design, st.model, st.sound, st.paper)
    P = lyapunov_P(st.model.loop.A, st.design.mpc.Q, 1e-6)
    bound, _ = ultimate_bound(st.design, st.model, st.sound, P)
    return st, term, P, bound.sigma


def _scen(**kw):
    table = {"name": "s", "duration": "1 s", "plant": "model1",
             "reference": {"kind": "step", "value": "5 deg"}}
    table.update(kw)
    return parse_scenarios([table], path="t.toml", key_lines={})[0]


def _setup(cert, *, initial_state="reconstructed", sigma=None, certified=None,
           formulation="sound", solver="clarabel"):
    st, term, P, sg = cert
    d = st.design
    d = dataclasses.replace(d, mpc=dataclasses.replace(d.mpc, initial_state=initial_state,
                                                       formulation=formulation))
    t = st.sound if formulation == "sound" else st.paper
    return SimSetup(design=d, model=st.model, P=P, tightening=t, terminal=term,
                    sigma=sg if sigma is None else sigma, solver=solver, certified=certified)


def _true_eps_s(run):
    e = run.eps
    n = len(e)
    es = np.full((n, 6), np.nan)
    es[:, :3] = e
    for k in (1, 2, 3):
        es[k:, 2 + k] = e[:-k, 0]
    return es


def test_eso_errors_from_the_simulator_follow_the_lifted_model_step_by_step(cert):
    """Design plant (Euler model 3): ε_s(i+1) = A_ε ε_s(i) + B_ε l(i) + D_ε l̄(i) + F_e J(i)."""
    st = cert[0]
    lm = st.model.lifted
    run = run_scenario(_setup(cert), _scen(plant="design", duration="1.5 s"), "rh-eso-mpc")
    es, ll, dd = _true_eps_s(run), run.l, run.dd
    assert np.abs(ll).max() > 1e-3  # the MPC does use the decisions l
    n = len(es)
    worst = 0.0
    for i in range(3, n - 1):
        J = np.array([T**3 * dd[i - 2], T**2 * dd[i - 1], T * dd[i], 0, 0, 0])
        pred = (lm.A_eps @ es[i] + lm.B_eps @ ll[i]
                + lm.D_eps @ np.concatenate([ll[i - 1], ll[i - 2]]) + lm.Fe @ J)
        scale = np.abs(es[i + 1]).max() + np.abs(lm.Fe @ J).max() + 1e-12
        worst = max(worst, np.abs(pred - es[i + 1]).max() / scale)
    assert worst < 1e-8
    # and the whole ζ model (26) with q(i), when the input is not saturated
    loop = st.model.loop
    zeta = np.column_stack([run.r, es])
    h = np.column_stack([run.c, ll])
    assert run.metrics.saturated_steps == 0
    for i in range(3, n - 1):
        J = np.array([T**3 * dd[i - 2], T**2 * dd[i - 1], T * dd[i], 0, 0, 0])
        pred = (loop.A @ zeta[i] + loop.B @ h[i] + loop.C @ np.concatenate([ll[i - 1],
                                                                             ll[i - 2]])
                + loop.D[:, 0] * run.q[i] + np.concatenate([[0, 0], lm.Fe @ J]))
        np.testing.assert_allclose(pred, zeta[i + 1], rtol=0,
                                   atol=1e-8 * (1 + np.abs(zeta[i + 1]).max()))


def test_reconstruction_is_exact_without_disturbance_rate():
    """Rows 2–3 of the lifted model rebuild ε2, ε3 from the ε1 history when Δd = 0, and miss
    exactly T²Δd(i−2) and T(Δd(i−2) + Δd(i−1)) otherwise."""
    b1, beta = 0.497359, np.array([90.0, 2700.0, 27000.0])
    m = lifted_coefficients(T, b1, beta)
    rng = np.random.default_rng(3)
    n = 40
    ls = rng.normal(size=(n, 3)) * np.array([0.01, 1.0, 100.0])
    eps0 = np.array([0.01, 0.2, 3.0])
    for dd in (np.zeros(n), rng.normal(size=n) * 50.0):
        eps = simulate_eso_errors(T, b1, beta, eps0, ls, dd)
        for i in range(2, n):
            e2, e3 = reconstruct_eps((eps[i, 0], eps[i - 1, 0], eps[i - 2, 0]),
                                     tuple(ls[i - 1]), tuple(ls[i - 2]), m)
            miss2 = T**2 * dd[i - 2]
            miss3 = T * (dd[i - 2] + dd[i - 1])
            assert e2 + miss2 == pytest.approx(eps[i, 1], rel=1e-9, abs=1e-9)
            assert e3 + miss3 == pytest.approx(eps[i, 2], rel=1e-9, abs=1e-7)


def test_closed_loop_reconstructed_and_oracle_states(cert):
    st = cert[0]
    sc = _scen(plant="design", duration="1 s",
               initial={"s_hat": ["0.2 deg", 0, 0]})
    rec = run_scenario(_setup(cert), sc, "rh-eso-mpc")
    dd = rec.dd
    # reconstructed ε2, ε3 (what the MPC used) vs the true ones: only the neglected terms
    for i in range(2, len(dd) - 1):
        zh, e = rec.zeta_hat[i], rec.eps[i]
        np.testing.assert_allclose(zh[3] + T**2 * dd[i - 2], e[1], rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(zh[4] + T * (dd[i - 2] + dd[i - 1]), e[2], rtol=1e-9,
                                   atol=1e-7)
    assert np.nanmax(np.abs(dd)) * T > 1e-3  # the neglected terms are not zero here
    # the oracle is the true ε, except that ε3 uses u(i−1) (u(i) depends on the MPC)
    orc = run_scenario(_setup(cert, initial_state="oracle"), sc, "rh-eso-mpc")
    kw = st.model.coefficients.kw
    np.testing.assert_allclose(orc.zeta_hat[:, 3], orc.eps[:, 1], rtol=0, atol=1e-12)
    du = np.diff(np.concatenate([[0.0], orc.u_applied]))
    np.testing.assert_allclose(orc.zeta_hat[:, 4] + kw * orc.theta**2 * du, orc.eps[:, 2],
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(orc.zeta_hat[:, [0, 1, 2]], np.column_stack([orc.r, orc.eps[:, 0]]),
                               rtol=0, atol=0)


@pytest.mark.parametrize("plant", ["model1", "design"])
def test_sound_formulation_certified_design_feasible_and_lyapunov_holds(cert, plant):
    setup = _setup(cert)
    sc = _scen(plant=plant, duration="1.5 s")
    run = run_scenario(setup, sc, "rh-eso-mpc")
    assert set(run.qp_status) == {"solved"}
    slack = run.lyapunov_slack[:-1]
    assert np.all(np.isfinite(slack)) and np.all(slack <= 0)
    by = {c.id.rsplit(".", 1)[1]: c for c in scenario_checks(setup, sc, run)}
    for kind in ("feasible", "constraints", "assumptions"):
        assert by[kind].status == "pass", by[kind].message
    # σ ≈ 3e7 contains the whole constraint box (max ‖ζ‖²_Q = 3.96 there): the σ-based
    # checks could not have failed, so they say they cannot decide instead of passing
    for kind in ("lyapunov", "bound"):
        assert by[kind].status == "warn" and by[kind].margin is None, by[kind].message
        assert "cannot decide on this design" in by[kind].message
    assert by["requirement"].status == "skip"
    assert by["constraints"].margin > 0


def test_lyapunov_check_can_fail_and_reports_a_contradiction(cert):
    """With σ = 0 the decrease J*(i+1) − J*(i) ≤ −‖ζ‖²_Q − ‖h‖²_R cannot hold with q ≠ 0."""
    setup = _setup(cert, sigma=0.0, certified=True)
    sc = _scen(duration="1 s")
    run = run_scenario(setup, sc, "rh-eso-mpc")
    slack = run.lyapunov_slack[np.isfinite(run.lyapunov_slack)]
    assert slack.max() > 0
    by = {c.id.rsplit(".", 1)[1]: c for c in scenario_checks(setup, sc, run)}
    assert by["lyapunov"].status == "fail"
    assert "certified certificate contradicted by the simulation" in by["lyapunov"].message


def test_observer_started_outside_the_eps_rows_is_reported_honestly(cert):
    """Table 4 case 2 (ŝ1(0) = 5°): |ε1(0)| = 5° > hε1 = 1°."""
    for formulation in ("sound", "paper"):
        setup = _setup(cert, formulation=formulation)
        sc = _scen(duration="0.5 s", initial={"s_hat": ["5 deg", 0, 0]})
        run = run_scenario(setup, sc, "rh-eso-mpc")
        assert run.qp_status[0] == "infeasible"
        by = {c.id.rsplit(".", 1)[1]: c for c in scenario_checks(setup, sc, run)}
        assert by["feasible"].status == "fail"
        assert "step 0" in by["feasible"].message
        assert by["constraints"].status == "fail"
        assert "initial state is outside" in by["constraints"].message


def test_baselines_follow_their_laws(cert):
    st = cert[0]
    b0 = st.model.coefficients.b0
    sc = _scen(plant="model37", duration="1 s", controllers=["adrc", "pd"],
               pd={"kp": 100, "kd": 2}, adrc={"k": [130, 10]}, d="2*sin(t/20)",
               f="sin(theta/2)")
    setup = _setup(cert)
    adrc = run_scenario(setup, sc, "adrc")
    assert np.all(adrc.c == 0) and np.all(adrc.l == 0)
    np.testing.assert_allclose(adrc.u, 130 * adrc.r[:, 0] + 10 * adrc.r[:, 1]
                               - adrc.s_hat[:, 2] / b0, rtol=1e-12, atol=1e-9)
    assert adrc.info["gains"]["beta"] == list(st.design.gains.beta)
    pd = run_scenario(setup, sc, "pd")
    e = pd.reference - pd.theta
    de = np.diff(np.concatenate([[e[0]], e])) / T
    np.testing.assert_allclose(pd.u, 100 * e + 2 * de, rtol=1e-12, atol=1e-12)
    assert np.all(np.isnan(pd.s_hat)) and np.all(np.isnan(pd.J_star))
    # the paper's cost, recomputed from the trajectories (rad² s + 0.01 u² s)
    for run in (adrc, pd):
        J = T * np.sum((run.theta - run.reference) ** 2 + 0.01 * run.u_applied**2)
        assert run.metrics.cost_J == pytest.approx(J, rel=1e-12)


def test_saturation_and_divergence_are_recorded_not_hidden(cert):
    setup = _setup(cert)
    sc = _scen(duration="0.5 s", controllers=["pd"], pd={"kp": 1e6, "kd": 0})
    run = run_scenario(setup, sc, "pd")
    assert run.metrics.saturated_steps > 0
    assert np.abs(run.u_applied).max() == 1000.0 and np.abs(run.u).max() > 1000.0
    assert run.metrics.constraints.rows["u"].violations > 0
    # Table 1's β1 = 300 makes the Euler ESO unstable (T β1 = 3 > 2): the ADRC diverges
    sc = _scen(duration="10 s", controllers=["adrc"], adrc={"beta": [300, 7000, 1750]})
    run = run_scenario(setup, sc, "adrc")
    assert run.info["diverged_at_step"] is not None
    assert run.metrics.steps_simulated < 1000


def test_simulate_design_outputs_csv_json_and_monte_carlo_independent_of_jobs(cert):
    st, term, P, sigma = cert
    scen = parse_scenarios(
        [{"name": "step", "duration": "0.4 s", "reference": {"kind": "step", "value": "5 deg"},
          "controllers": ["rh-eso-mpc", "adrc"]},
         {"name": "sine", "duration": "0.3 s", "plant": "model37",
          "reference": {"kind": "sine", "amplitude": "5 deg", "frequency": 0.06,
                        "phase": "90 deg"}, "controllers": ["rh-eso-mpc", "pd"],
          "pd": {"kp": 100, "kd": 2}, "d": "2*sin(t/20)", "f": "sin(theta/2)"}],
        path="t.toml", key_lines={})
    mc = parse_monte_carlo({"runs": 3, "seed": 5, "scenario": "sine",
                            "initial_s": [["-0.2 deg", "0.2 deg"], [0, 0]],
                            "disturbance_scale": [0.5, 1.5]}, scen, path="t.toml", key_lines={})
    d = dataclasses.replace(st.design, scenarios=scen, monte_carlo=mc)
    seen = []
    res, checks = simulate_design(d, st.model, P=P, tightening=st.sound, terminal=term,
                                  sigma=sigma, progress=lambda a, b, s: seen.append((a, b)))
    assert [(r.scenario, r.controller) for r in res.runs] == [
        ("step", "rh-eso-mpc"), ("step", "adrc"), ("sine", "rh-eso-mpc"), ("sine", "pd")]
    ids = [c.id for c in checks]
    assert "sim.step.feasible" in ids and "sim.sine.lyapunov" in ids
    # seven cross-checks and smoothness per scenario, seven for Monte Carlo
    assert "sim.monte_carlo.feasible" in ids and len(ids) == 23
    assert "sim.step.smoothness" in ids and "sim.sine.smoothness" in ids
    # progress counts steps: 2 x 40 (step) + 2 x 30 (sine) + 3 x 30 (Monte Carlo)
    assert seen[-1] == (230, 230)
    assert [a for a, _ in seen] == sorted(a for a, _ in seen)
    text = json.dumps(res.to_dict(include_trajectories=True), allow_nan=False)
    assert '"trajectories"' in text
    assert '"trajectories"' not in json.dumps(res.to_dict(), allow_nan=False)
    assert res.qp_stats["solves"] == 70 and res.qp_stats["variables"] == 14
    # CSV of one run
    run = res.run("step")
    rows = list(csv.reader(io.StringIO(trajectory_csv(run))))
    assert rows[0][:3] == ["time_s", "reference_rad", "v1_rad"] and "qp_status" in rows[0]
    assert len(rows) == 1 + len(run.t)
    col = rows[0].index("theta_rad")
    np.testing.assert_array_equal([float(r[col]) for r in rows[1:]], run.theta)
    assert rows[5][rows[0].index("qp_status")] == "solved"
    pd_rows = list(csv.reader(io.StringIO(trajectory_csv(res.run("sine", "pd")))))
    assert pd_rows[3][pd_rows[0].index("s1_hat_rad")] == ""
    # Monte Carlo: same result with 2 worker processes
    res2, checks2 = simulate_design(d, st.model, P=P, tightening=st.sound, terminal=term,
                                    sigma=sigma, jobs=2, scenario="sine",
                                    keep_trajectories=False)
    a, b = res.monte_carlo, res2.monte_carlo
    assert [r["seed"] for r in a["per_run"]] == [r["seed"] for r in b["per_run"]]
    assert [r["cost_J"] for r in a["per_run"]] == [r["cost_J"] for r in b["per_run"]]
    assert a["worst"]["cost_J"] == b["worst"]["cost_J"]
    assert [c.status for c in checks if c.id.startswith("sim.monte")] == [
        c.status for c in checks2 if c.id.startswith("sim.monte")]
    assert not res2.runs[0].has_trajectories


def test_observer_on_the_plant_and_formulation_override(cert):
    st, term, P, sigma = cert
    scen = parse_scenarios(
        [{"name": "plant-start", "duration": "0.3 s", "initial": {"s": ["2 deg", "1 deg/s"],
                                                                    "s_hat": "plant"},
          "reference": {"kind": "step", "value": "5 deg"}},
         {"name": "paper-rows", "duration": "0.3 s", "formulation": "paper",
          "reference": {"kind": "step", "value": "5 deg"}}], path="t.toml", key_lines={})
    d = dataclasses.replace(st.design, scenarios=scen)
    res, checks = simulate_design(d, st.model, P=P, tightening=st.sound, terminal=term,
                                  sigma=sigma, certified=True)
    a, b = res.run("plant-start"), res.run("paper-rows")
    # ε(0) = 0 except the input term of w_d: ŝ3(0) = w_d(0) at u = 0, ε3 uses the applied u(0)
    kw = st.model.coefficients.kw
    assert a.eps[0] == pytest.approx([0.0, 0.0, kw * (2 * DEG) ** 2 * a.u_applied[0]],
                                     rel=1e-12, abs=1e-15)
    assert a.s_hat[0][:2] == pytest.approx([2 * DEG, 1 * DEG])
    assert (a.info["formulation"], b.info["formulation"]) == ("sound", "paper")
    assert "other_formulations" in res.qp_stats and res.qp_stats["formulation"] == "sound"
    # the paper's rows include s = 0: the reconstructed ε3 (Δd neglected) leaves hε3 at a few
    # steps, and such a step is infeasible whatever the decisions
    assert set(b.qp_status) == {"solved", "infeasible"}
    by = {c.id: c for c in checks}
    assert by["sim.paper-rows.feasible"].status == "fail"
    assert "eps3@s=0" in by["sim.paper-rows.feasible"].message
    # the certificate speaks for the design's (sound) formulation: no contradiction claimed
    assert "contradicted" not in by["sim.paper-rows.feasible"].message
    # the paper's rows leave the delayed copies unbounded: σ = inf, nothing to compare
    assert by["sim.paper-rows.lyapunov"].status == "inconclusive"
    assert b.metrics.lyapunov.worst_decrease is not None


def test_shipped_certified_example_passes_its_cross_checks_on_shortened_scenarios():
    """examples/certified.toml end to end (pipeline), with 1.5 s scenarios and 2 MC runs."""
    from conftest import EXAMPLES

    from pamcert.design.loader import load_design
    from pamcert.design.types import Requirements
    from pamcert.pipeline import certify

    d = load_design(EXAMPLES / "certified.toml")
    assert len(d.scenarios) >= 3 and d.monte_carlo is not None
    short = tuple(dataclasses.replace(s, duration=min(s.duration, 1.5)) for s in d.scenarios)
    # the requirement's settle time (5 s) is longer than the shortened runs: drop it here
    d = dataclasses.replace(d, scenarios=short, requirements=Requirements(),
                            monte_carlo=dataclasses.replace(d.monte_carlo, runs=2))
    res = certify(d)
    sim = [c for c in res.checks if c.id.startswith("sim.")]
    # the real sampled loop's cross-check where the certificate proved it: every scenario
    # that runs the design's controller (not the oracle-initialised one)
    sampled = [c for c in sim if c.id.endswith(".sampled_local")]
    own = [s for s in short if s.initial_state in (None, d.mpc.initial_state)
           and s.formulation in (None, d.mpc.formulation)]
    assert len(sampled) == len(own)
    assert all(c.status in ("pass", "skip") for c in sampled), [c.message for c in sampled]
    sim = [c for c in sim if not c.id.endswith(".sampled_local")]
    assert len(sim) == 8 * len(short) + 7  # seven cross-checks + smoothness; seven for MC
    # a run on a continuous plant is outside the local bound's assumptions (the sampled-data
    # residual is outside the design model's scope), which its check says (a warning, not a
    # contradiction); on the design plant it passes
    local = [c for c in sim if c.id.endswith(".local_bound")]
    assert len(local) == len(short) + 1
    assert all(c.status == "pass" or (c.status == "warn" and "outside the local bound's "
                                      "assumptions" in c.message) for c in local)
    sim = [c for c in sim if not c.id.endswith(".local_bound")]
    vacuous = (".lyapunov", ".bound")  # σ contains the constraint box on this design
    bad = [(c.id, c.status, c.message) for c in sim if c.status not in ("pass", "skip")
           and not (c.id.endswith(vacuous) and c.status == "warn")]
    assert bad == []
    assert all(c.status == "pass" for c in sim
               if not c.id.endswith((".requirement", ".smoothness", *vacuous)))
    assert all(c.status == "warn" and "cannot decide" in c.message for c in sim
               if c.id.endswith(vacuous))


def test_metrics_agree_with_an_independent_computation_from_the_trajectories(cert):
    """Errors after the settle time, cost J, the Lyapunov slack, the time in {‖ζ‖²_Q ≤ σ} and
    the constraint violations, recomputed here from the kept trajectories."""
    from pamcert.design.types import Requirements

    st, _, _, sigma = cert
    setup = _setup(cert)
    setup = dataclasses.replace(setup, design=dataclasses.replace(
        setup.design, requirements=Requirements(settle_time=0.4)))
    sc = _scen(duration="1 s", reference={"kind": "sine", "amplitude": "5 deg",
                                          "frequency": 0.5, "phase": "90 deg"})
    run = run_scenario(setup, sc, "rh-eso-mpc")
    m = run.metrics
    e = np.abs(run.theta - run.reference)[run.t >= 0.4 - 1e-12]
    assert len(e) == 60
    assert m.max_tracking_error == pytest.approx(e.max(), rel=1e-12)
    assert m.rms_tracking_error == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-12)
    J = T * np.sum((run.theta - run.reference) ** 2 + 0.01 * run.u_applied**2)
    assert m.cost_J == pytest.approx(J, rel=1e-12)
    # Lyapunov slack: J*(i+1) − J*(i) + ‖ζ̂(0,i)‖²_Q + ‖h*(0,i)‖²_R − σ
    Q, R = np.asarray(st.design.mpc.Q), np.asarray(st.design.mpc.R)
    h = np.column_stack([run.c, run.l])
    for i in (0, 17, len(run.t) - 2):
        zh = run.zeta_hat[i]
        ref = run.J_star[i + 1] - run.J_star[i] + zh @ Q @ zh + h[i] @ R @ h[i] - sigma
        assert run.lyapunov_slack[i] == pytest.approx(ref, rel=1e-12, abs=1e-9 * sigma)
    # ‖ζ(i)‖²_Q of the true ζ (delayed ε1 copies: virtual past of ε(0) before i = 0)
    es = _true_eps_s(run)
    Ae = np.linalg.inv(eso_error_matrix(T, st.model.coefficients.b1, st.design.gains.beta))
    past = [(np.linalg.matrix_power(Ae, j) @ run.eps[0])[0] for j in (1, 2, 3)]
    for k in (1, 2, 3):
        es[:k, 2 + k] = [past[k - 1 - j] for j in range(k)]
    zeta = np.column_stack([run.r, es])
    znq = np.einsum("ij,jk,ik->i", zeta, Q, zeta)
    np.testing.assert_allclose(run.zeta_norm_Q, znq, rtol=1e-12, atol=0)
    assert m.invariant_set.time_in_set == pytest.approx(T * np.sum(znq <= sigma), abs=1e-12)
    # violations (count, first step) of a saturating PD loop, rows θ, θ', u
    sc = _scen(duration="0.5 s", controllers=["pd"], pd={"kp": 1e6, "kd": 0})
    pd = run_scenario(setup, sc, "pd")
    c = st.design.constraints
    X = np.abs(np.column_stack([pd.theta, pd.omega, pd.u]))
    bad = np.any(X > np.array([c.s1_max, c.s2_max, c.u_max]) * (1 + 1e-9), axis=1)
    cm = pd.metrics.constraints
    assert bad.sum() > 0 and cm.violation_steps == int(bad.sum())
    assert cm.first_violation_step == int(np.flatnonzero(bad)[0])
    assert pd.metrics.saturated_steps == int(np.sum(np.abs(pd.u) > c.u_max))


def test_reconstruction_at_step_0_returns_the_virtual_past_state(cert):
    """At i = 0 the measured history is the virtual past ε(−j) = A_e^{−j} [ε1(0), 0, 0]: the
    lifted-model rows give back ε̂2(0) = ε̂3(0) = 0 and the MPC sees those delayed copies."""
    st = cert[0]
    sc = _scen(plant="design", duration="0.05 s", initial={"s_hat": ["0.05 deg", 0, 0]})
    run = run_scenario(_setup(cert), sc, "rh-eso-mpc")
    e1 = run.eps[0, 0]
    assert e1 == pytest.approx(-0.05 * DEG, rel=1e-12)
    Ae_inv = np.linalg.inv(eso_error_matrix(T, st.model.coefficients.b1,
                                            st.design.gains.beta))
    past = [(np.linalg.matrix_power(Ae_inv, j) @ [e1, 0.0, 0.0])[0] for j in (1, 2, 3)]
    np.testing.assert_allclose(run.zeta_hat[0, 5:], past, rtol=1e-9, atol=0)
    np.testing.assert_allclose(run.zeta_hat[0, 3:5], [0.0, 0.0], rtol=0,
                               atol=1e-9 * np.abs(past).max() / T**2)


@pytest.mark.parametrize("duration, steps", [("0.014 s", 1), ("0.015 s", 2), ("0.025 s", 3),
                                             ("0.3 s", 30), ("1 ms", 1)])
def test_the_budget_counts_the_steps_that_are_run(cert, duration, steps):
    """One rule (steps_of: D/T rounded half up, at least 1) for the budget and the run."""
    from pamcert.pipeline import simulation_steps
    from pamcert.simulation.steps import steps_of

    st = cert[0]
    sc = _scen(duration=duration, controllers=["rh-eso-mpc", "adrc"])
    d = dataclasses.replace(st.design, scenarios=(sc,), monte_carlo=None)
    run = run_scenario(_setup(cert), sc, "adrc")
    assert steps_of(sc.duration, T) == steps == run.info["steps"] == len(run.t)
    assert simulation_steps(d) == 2 * steps


def test_controllers_are_made_once_from_their_names(cert):
    from pamcert.simulation.controllers import Adrc, Pd, RhEsoMpc, make_controller

    setup = _setup(cert)
    sc = _scen(controllers=["rh-eso-mpc", "adrc", "pd"], pd={"kp": 100, "kd": 2},
               adrc={"k": [130, 10], "beta": [90, 2700, 27000]})
    mpc = setup.build_mpc()
    made = {n: make_controller(n, setup, sc, mpc) for n in sc.controllers}
    assert isinstance(made["rh-eso-mpc"], RhEsoMpc) and made["rh-eso-mpc"].mpc is mpc
    assert isinstance(made["adrc"], Adrc) and made["adrc"].k == (130.0, 10.0)
    assert isinstance(made["pd"], Pd) and made["pd"].gains() == {"kp": 100.0, "kd": 2.0}
    assert [c.uses_eso for c in made.values()] == [True, True, False]
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("lqr", setup, sc)
    with pytest.raises(ValueError, match="no pd gains"):
        make_controller("pd", setup, _scen())


def test_metrics_json_keys_per_controller(cert):
    sc = _scen(duration="0.2 s", controllers=["rh-eso-mpc", "adrc", "pd"],
               pd={"kp": 100, "kd": 2})
    setup = _setup(cert)
    keys = {c: list(run_scenario(setup, sc, c, keep_trajectories=False).to_dict()["metrics"])
            for c in sc.controllers}
    common = ["cost_J", "cost_J_tracking", "cost_J_input", "settle_time_s",
              "max_tracking_error", "rms_tracking_error", "final_tracking_error", "max_abs_u",
              "saturated_steps", "max_abs_theta", "max_abs_omega", "max_abs_w_d",
              "steps_simulated", "max_abs_dd", "constraints"]
    eso = ["max_abs_q", "set_first_entry_time", "time_in_set",
           "time_in_set_after_entry_fraction", "max_tracking_norm_after_entry",
           "max_zeta_norm_Q"]
    timing = ["wall_time_s", "steps_per_second"]
    assert keys["pd"] == common + ["smoothness"] + timing
    assert keys["adrc"] == common + eso + ["smoothness"] + timing
    assert keys["rh-eso-mpc"] == common + eso + ["qp", "lyapunov", "smoothness"] + timing


def test_monte_carlo_runs_through_a_given_map(cert):
    """A caller's ordered map (here the built-in one) serves the Monte Carlo runs."""
    st, term, P, sigma = cert
    scen = parse_scenarios([{"name": "sine", "duration": "0.2 s",
                             "reference": {"kind": "sine", "amplitude": "5 deg",
                                           "frequency": 0.06}}], path="t.toml", key_lines={})
    mc = parse_monte_carlo({"runs": 2, "seed": 7, "scenario": "sine",
                            "initial_s": [["-0.2 deg", "0.2 deg"], [0, 0]]}, scen,
                           path="t.toml", key_lines={})
    d = dataclasses.replace(st.design, scenarios=scen, monte_carlo=mc)
    calls = []

    def my_map(fn, items):
        calls.append(len(items))
        return map(fn, items)

    kw = dict(P=P, tightening=st.sound, terminal=term, sigma=sigma, keep_trajectories=False)
    res, _ = simulate_design(d, st.model, map_fn=my_map, **kw)
    ref, _ = simulate_design(d, st.model, **kw)
    assert calls == [2]
    assert res.monte_carlo["per_run"] == ref.monte_carlo["per_run"]


def test_smoothness_metric_on_synthetic_signals():
    """Total variation and the share of reversing large steps, by hand: a period-2 swing of
    |Δu| = 60 gives share 1 and TV 60/T; a slow sine none; reversals below 1 % of the scale do
    not count."""
    from pamcert.simulation.metrics import signal_smoothness

    n, Tn = 400, 0.01
    after = np.arange(n) * Tn >= 1.0
    alt = 100.0 + 30.0 * (-1.0) ** np.arange(n)
    m = signal_smoothness(alt, Tn, after, 1000.0)
    assert m.alternation_share == 1.0 and m.max_step_after_settle == 60.0
    assert m.tv_per_s_after_settle == pytest.approx(60.0 / Tn, rel=1e-12)
    sine = 100.0 * np.sin(2 * np.pi * 0.5 * np.arange(n) * Tn)
    m = signal_smoothness(sine, Tn, after, 1000.0)
    assert m.alternation_share == 0.0
    # TV of A sin(2π f t) per second is 4 A f
    assert m.tv_per_s_after_settle == pytest.approx(4 * 100.0 * 0.5, rel=0.05)
    small = 1e-3 * (-1.0) ** np.arange(n)
    assert signal_smoothness(small, Tn, after, 1000.0).alternation_share == 0.0


@pytest.mark.parametrize("R, chatters", [(0.5, True), ([0.5, 50, 50, 50], False)])
def test_certified_example_chatters_on_the_sampled_plant_unless_l_is_weighted(R, chatters):
    """The reference design (tests/data/reference_q_only.toml, docs/derivation.md §9) on the
    RK4 plant (model1): with R = 0.5 the MPC settles into a
    period-2 cycle (u 59.2 <-> 125.0, |Δu| = 65.75; the linearised loop with the exact ZOH
    plant has an eigenvalue -1.23, on the Euler design model 0.93); the example's weight 50 on
    l removes it and the design stays certified. With requirements.du_max = 10 the chattering
    design fails sim.<name>.smoothness, the smooth one passes."""
    from conftest import EXAMPLES

    from pamcert.design.loader import load_design
    from pamcert.pipeline import certify

    d = load_design(EXAMPLES.parent / "tests" / "data" / "reference_q_only.toml")
    Rm = np.diag(np.broadcast_to(np.asarray(R, dtype=float), (4,)))
    d = dataclasses.replace(d, mpc=dataclasses.replace(d.mpc, R=Rm), monte_carlo=None,
                            scenarios=tuple(dataclasses.replace(s, duration=6.0)
                                            for s in d.scenarios if s.name == "step-8deg"))
    res = certify(d)
    c = {c.id: c for c in res.checks}["sim.step-8deg.smoothness"]
    # the certificate sees the chattering loop before any simulation (docs/derivation.md §17)
    stab = {c.id: c for c in res.checks}["sampled.stability"]
    assert res.verdict == ("not_certified" if chatters else "certified")
    assert stab.status == ("fail" if chatters else "pass")
    if chatters:
        assert "z = -1.23" in stab.message and "alternates every sample" in stab.message
    sm = res.simulation.run("step-8deg").metrics.smoothness.signals
    if chatters:
        assert c.status == "warn" and c.margin < 0 and "chatters" in c.message
        assert sm["u"].alternation_share > 0.99 and sm["l3"].alternation_share > 0.99
        assert sm["u"].tv_per_s_after_settle > 6000
        assert sm["u"].max_step_after_settle == pytest.approx(65.75, rel=0.01)
    else:
        assert c.status == "skip" and "no chattering" in c.message
        assert sm["u"].alternation_share == 0.0 and sm["u"].tv_per_s_after_settle < 1.0
    strict = dataclasses.replace(d, requirements=dataclasses.replace(d.requirements,
                                                                     du_max=10.0))
    res = certify(strict)
    c = {c.id: c for c in res.checks}["sim.step-8deg.smoothness"]
    assert c.key == "requirements.du_max"
    if chatters:
        assert c.status == "fail" and res.verdict == "not_certified"
        assert c.margin == pytest.approx((10.0 - sm["u"].max_step_after_settle) / 10.0)
    else:
        assert c.status == "pass" and c.margin > 0.99 and res.verdict == "certified"


def test_wall_clock_budget_stops_the_runs_and_says_what_ran(cert):
    """A budget that has passed before the second scenario: the first scenario's checks stay,
    the second is not run, Monte Carlo neither, and sim.budget (inconclusive) lists both."""
    st, term, P, sigma = cert
    scen = parse_scenarios(
        [{"name": "first", "duration": "0.2 s", "reference": {"kind": "step", "value": "5 deg"}},
         {"name": "second", "duration": "2 s", "reference": {"kind": "step", "value": "5 deg"}}],
        path="t.toml", key_lines={})
    mc = parse_monte_carlo({"runs": 2, "seed": 5, "scenario": "second",
                            "initial_s": [["-0.2 deg", "0.2 deg"], [0, 0]]}, scen,
                           path="t.toml", key_lines={})
    d = dataclasses.replace(st.design, scenarios=scen, monte_carlo=mc)
    # a budget of 0 s: the deadline is checked every PROGRESS_EVERY = 50 steps, so the 20-step
    # first scenario completes and the second stops at its step 50
    res, checks = simulate_design(d, st.model, P=P, tightening=st.sound, terminal=term,
                                  sigma=sigma, max_seconds=0.0)
    ids = [c.id for c in checks]
    budget = {c.id: c for c in checks}["sim.budget"]
    assert budget.status == "inconclusive" and budget.margin <= 0
    assert "stopped in second / rh-eso-mpc at step 50 of 200" in budget.message
    assert "scenarios checked: first; not run: second; Monte Carlo (2 runs)" in budget.message
    assert "sim.first.feasible" in ids and "sim.first.smoothness" in ids
    assert not any(i.startswith(("sim.second.", "sim.monte_carlo")) for i in ids)
    assert [r.scenario for r in res.runs] == ["first"]
    res, checks = simulate_design(d, st.model, P=P, tightening=st.sound, terminal=term,
                                  sigma=sigma, max_seconds=1e6)
    assert "sim.budget" not in [c.id for c in checks]
    assert res.monte_carlo["runs_completed"] == 2


def test_steady_offset_of_the_eso_controllers_is_b1_theta_over_k1_b0():
    """Both ESO controllers settle with θ = v0 − b1θ/(k1b0) (law (25) does not compensate b1θ):
    ADRC on the certified example's 8 deg step ends 0.000626970544 rad below v0, which is
    b1 v0/(k1 b0 + b1) to 1e-9 relative; the requirement message states the value."""
    from conftest import EXAMPLES

    from pamcert.design.loader import load_design
    from pamcert.pipeline import certify
    from pamcert.simulation.checks import steady_offset

    # the reference design of docs/derivation.md (its gains give the reference offset)
    d = load_design(EXAMPLES.parent / "tests" / "data" / "reference_q_only.toml")
    d = dataclasses.replace(d, monte_carlo=None, scenarios=tuple(
        s for s in d.scenarios if s.name == "step-8deg"))
    res = certify(d)
    run = res.simulation.run("step-8deg", "adrc")
    c = res.model.coefficients
    v0 = 8 * math.pi / 180
    expected = c.b1 * v0 / (float(d.gains.k[0]) * c.b0 + c.b1)
    assert run.reference[-1] - run.theta[-1] == pytest.approx(expected, rel=1e-9)
    assert expected == pytest.approx(0.000626970544, rel=1e-8)
    setup = SimSetup(design=d, model=res.model, P=res.lmi.P, tightening=res.tightening,
                     terminal=res.terminal, sigma=None)
    assert steady_offset(setup, d.scenarios[0])[0] == pytest.approx(expected, rel=1e-12)
    msg = {c.id: c.message for c in res.checks}["sim.step-8deg.requirement"]
    assert "b1*theta/(k1*b0) = 0.000627 rad" in msg
