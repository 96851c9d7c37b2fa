"""Prob 1 as a QP (pamcert.simulation.mpc) against an independent cvxpy formulation.

Derivation: docs/derivation.md §9.

The reference problem is written here from the definitions, not from pamcert's condensed
matrices: state variables ζ̂(0..Ts) with the dynamics ζ̂(s+1) = A ζ̂(s) + B ĥ(s) + C l̂(s) as
equality constraints, the l̂ history spelled out, and the rows of the tightening and terminal
objects. Tolerances: objective relative 1e-6, decisions ‖H − H_ref‖∞ ≤ 1e-4 (1 + ‖H_ref‖∞)
(both solvers are interior-point/active-set solutions of a problem with cond(P_qp) ~ 1e2).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from _designs import lyapunov_P, make_design, stages

from pamcert.certificate.terminal import terminal_sets
from pamcert.simulation.mpc import NP, l_history_maps, problem_from_certificate

sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))
from cvxpy_mpc import CvxpyMPC  # noqa: E402 - the benchmark's baseline, benchmarks/cvxpy_mpc.py


@pytest.fixture(scope="module")
def fast():
    st = stages(make_design("fast"))
    term, _ = terminal_sets(st.design, st.model, st.sound, st.paper)
    P = lyapunov_P(st.model.loop.A, st.design.mpc.Q, 1e-6)
    return st, term, P


def _mpc(fast, formulation="sound", solver="clarabel"):
    st, term, P = fast
    t = st.sound if formulation == "sound" else st.paper
    d = st.design
    return problem_from_certificate(st.model, P=P, tightening=t, terminal=term, Q=d.mpc.Q,
                                    R=d.mpc.R, horizon=d.mpc.horizon, formulation=formulation,
                                    u_max=d.constraints.u_max, solver=solver)


def reference_solution(fast, formulation, x0, lbar, s3):
    """Prob 1 from its definition, solved with cvxpy (Clarabel)."""
    st, term, P = fast
    d, loop = st.design, st.model.loop
    t = st.sound if formulation == "sound" else st.paper
    N = d.mpc.horizon
    Q, R = d.mpc.Q, d.mpc.R
    b0, umax = st.model.coefficients.b0, d.constraints.u_max
    z = cp.Variable((N + 1, 8))  # ζ̂(s) scaled by the state bounds (for the solver's accuracy)
    Z = [cp.multiply(st.sound.bounds, z[s]) for s in range(N + 1)]
    h = cp.Variable((N, 4))  # h(s) = [c(s); l(s)]
    cons = [Z[0] == x0]
    cost = 0
    for s in range(N):
        if s == 0:
            lhat = lbar
        elif s == 1:
            lhat = cp.hstack([h[0, 1:], lbar[:3]])
        else:
            lhat = cp.hstack([h[s - 1, 1:], h[s - 2, 1:]])
        cons.append(Z[s + 1] == loop.A @ Z[s] + loop.B @ h[s] + loop.C @ lhat)
        cost += cp.quad_form(Z[s], Q) + cp.quad_form(h[s], R)
    cost += cp.quad_form(Z[N], cp.psd_wrap(P))
    Ku = t.K_u
    if formulation == "sound":
        for s in range(1, N):
            cons.append(cp.abs(t.G @ Z[s]) <= t.state_bounds(s))
        cons.append(cp.abs(Ku @ Z[0] + h[0, 0] - s3 / b0) <= umax)
        for s in range(1, N):
            cons.append(cp.abs(Ku @ Z[s] + h[s, 0]) <= t.input_room[s])
        cons.append(term.sound.G @ Z[N] <= term.sound.g)
        cons.append(h[N - 2, 1:] == 0)
        cons.append(h[N - 1, 1:] == 0)
    else:
        for s in range(0, N):
            cons.append(cp.abs(t.G @ Z[s]) <= t.state_bounds(s))
            cons.append(cp.abs(Ku @ Z[s] + h[s, 0]) <= t.input_room_paper[s])
        cons.append(term.paper.G @ Z[N] <= term.paper.g)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver="CLARABEL")
    H = None if h.value is None else np.asarray(h.value).reshape(-1)
    return prob.status, H, prob.value


def _random_states(fast, rng, k, scale=0.4):
    st = fast[0]
    b = st.sound.bounds
    out = []
    for _ in range(k):
        x0 = rng.uniform(-scale, scale, 8) * b
        x0[5:] = rng.uniform(-scale, scale, 3) * b[2]
        lbar = rng.normal(0, 1, 6) * np.array([0.05, 1, 20, 0.05, 1, 20]) * 0.2
        out.append((x0, lbar, float(rng.uniform(-8, 8))))
    return out


@pytest.mark.parametrize("solver", ["clarabel", "daqp", "auto", "clarabel-condensed"])
@pytest.mark.parametrize("formulation", ["sound", "paper"])
def test_qp_matches_independent_cvxpy_formulation(fast, formulation, solver):
    mpc = _mpc(fast, formulation, solver)
    rng = np.random.default_rng(4 if formulation == "sound" else 5)
    solved = infeasible = 0
    for x0, lbar, s3 in _random_states(fast, rng, 14):
        status, H_ref, J_ref = reference_solution(fast, formulation, x0, lbar, s3)
        sol = mpc.solve(x0, lbar, s3)
        if status == "infeasible":
            assert sol.status == "infeasible", sol.solver_status
            infeasible += 1
            continue
        assert status == "optimal"
        assert sol.status == "solved", sol.solver_status
        assert sol.J == pytest.approx(J_ref, rel=1e-6)
        np.testing.assert_allclose(sol.H, H_ref, rtol=0,
                                   atol=1e-4 * (1 + np.max(np.abs(H_ref))))
        solved += 1
    assert solved >= 5 and infeasible >= 1  # both outcomes exercised


def test_cvxpy_parameter_baseline_agrees(fast):
    mpc = _mpc(fast)
    base = CvxpyMPC(mpc)
    rng = np.random.default_rng(11)
    for x0, lbar, s3 in _random_states(fast, rng, 6, scale=0.2):
        sol = mpc.solve(x0, lbar, s3)
        status, H = base.solve(x0, lbar, s3)
        if sol.status != "solved":
            continue
        assert status == "optimal"
        np.testing.assert_allclose(H, sol.H, rtol=0, atol=1e-4 * (1 + np.max(np.abs(H))))


def test_prediction_maps_reproduce_the_l_history_of_section_9(fast):
    st = fast[0]
    loop = st.model.loop
    mpc = _mpc(fast)
    N = mpc.horizon
    rng = np.random.default_rng(2)
    H = rng.normal(size=4 * N)
    x0, lbar = rng.normal(size=8), rng.normal(size=6)
    p = mpc.parameters(x0, lbar, 0.3)
    pred = mpc.predict(H, p)
    z = x0.copy()
    hs = H.reshape(N, 4)
    hist = [lbar[:3], lbar[3:]]  # l(i−1), l(i−2)
    for s in range(N):
        lhat = np.concatenate(hist)
        np.testing.assert_allclose(pred[s], z, rtol=1e-12, atol=1e-12 * (1 + np.abs(z).max()))
        z = loop.A @ z + loop.B @ hs[s] + loop.C @ lhat
        hist = [hs[s, 1:], hist[0]]
    np.testing.assert_allclose(pred[N], z, rtol=1e-12, atol=1e-12 * (1 + np.abs(z).max()))
    LH, Lp = l_history_maps(N)
    np.testing.assert_array_equal(Lp[1][3:], np.eye(3, 6))
    assert p.shape == (NP,)


def test_sound_formulation_fixes_the_last_two_l_and_has_the_exact_input_row(fast):
    mpc = _mpc(fast)
    N = mpc.horizon
    assert mpc.n == 4 * N - 6
    x0 = np.zeros(8)
    sol = mpc.solve(x0, np.zeros(6), 0.0)
    assert sol.status == "solved" and np.allclose(sol.J, 0.0, atol=1e-9)
    assert np.all(sol.H.reshape(N, 4)[N - 2:, 1:] == 0.0)
    # ŝ3/b0 beyond ū: the exact s = 0 input row needs c(0) ≈ ŝ3/b0 − ū ... still feasible
    b0 = fast[0].model.coefficients.b0
    sol = mpc.solve(x0, np.zeros(6), 1.2 * 1000 * b0)
    assert sol.status == "solved"
    u0 = fast[0].sound.K_u @ x0 + sol.H[0] - 1.2 * 1000
    assert abs(u0) <= 1000 * (1 + 1e-6)


def test_paper_formulation_is_infeasible_when_the_initial_state_violates_its_rows(fast):
    mpc = _mpc(fast, "paper")
    x0 = np.zeros(8)
    x0[2] = 1.5 * fast[0].paper.bounds[2]  # |ε1(0)| > hε1
    sol = mpc.solve(x0, np.zeros(6), 0.0)
    assert sol.status == "infeasible" and "eps1@s=0" in sol.solver_status
    x0[2] = 0.0
    assert mpc.solve(x0, np.zeros(6), 0.0).status == "solved"


def test_empty_terminal_set_makes_every_step_infeasible():
    st = stages(make_design("table2"))
    term, _ = terminal_sets(st.design, st.model, st.sound, st.paper)
    assert term.sound.status == "empty"
    P = lyapunov_P(st.model.loop.A, st.design.mpc.Q)
    mpc = problem_from_certificate(st.model, P=P, tightening=st.sound, terminal=term,
                                   Q=st.design.mpc.Q, R=st.design.mpc.R, horizon=5,
                                   formulation="sound", u_max=1000.0)
    sol = mpc.solve(np.zeros(8), np.zeros(6), 0.0)
    assert sol.status == "infeasible" and "empty" in sol.solver_status
    assert any("empty" in n for n in mpc.notes)


def test_fallback_terminal_box_keeps_the_input_rows(fast):
    """Without a terminal set the tightened set at Ts is used, with its input pair
    |K_u ζ̂(Ts)| ≤ room(Ts) (the shifted candidate applies ĉ = 0 from ζ̂(Ts))."""
    st, _, P = fast
    d = st.design
    N = d.mpc.horizon
    mpc = problem_from_certificate(st.model, P=P, tightening=st.sound, terminal=None,
                                   Q=d.mpc.Q, R=d.mpc.R, horizon=N, formulation="sound",
                                   u_max=d.constraints.u_max)
    assert any("tightened box" in n for n in mpc.notes)
    names = mpc.data.row_names
    rng = np.random.default_rng(8)
    H, p = rng.normal(size=4 * N), rng.normal(size=NP)
    H[np.setdiff1d(np.arange(4 * N), mpc.data.free)] = 0.0  # l̂(Ts−2) = l̂(Ts−1) = 0
    zN = mpc.predict(H, p)[N]
    Az = mpc.data.A @ H[mpc.data.free] - mpc.data.E @ p  # = a_h H + a_p p of every row
    room = st.sound.input_room[N]
    for sign, name in ((1.0, "terminal box +u"), (-1.0, "terminal box -u")):
        k = names.index(name)
        assert mpc.data.hi0[k] == room
        assert Az[k] == pytest.approx(sign * st.sound.K_u @ zN, rel=1e-9, abs=1e-9)


def test_state_space_form_matches_the_condensed_form_at_long_horizons():
    """The default Clarabel path solves the state-space form (pamcert.mpc.SparseQP): same
    decisions and cost as the condensed QP, and a problem size linear in Ts (the condensed
    constraint matrix grows like Ts², its KKT factorisation like Ts³: 0.28 s per step at
    Ts = 50 against 1.7 ms for the state-space form)."""
    nnz, dense = {}, {}
    for Ts in (10, 30):
        st = stages(make_design("fast", horizon=Ts))
        term, _ = terminal_sets(st.design, st.model, st.sound, st.paper)
        P = lyapunov_P(st.model.loop.A, st.design.mpc.Q, 1e-6)
        fast_ = (st, term, P)
        sparse_ = _mpc(fast_, "sound", "clarabel")
        cond_ = _mpc(fast_, "sound", "clarabel-condensed")
        rng = np.random.default_rng(Ts)
        solved = 0
        for x0, lbar, s3 in _random_states(fast_, rng, 8, scale=0.05):
            a, b = sparse_.solve(x0, lbar, s3), cond_.solve(x0, lbar, s3)
            assert a.status == b.status, (a.solver_status, b.solver_status)
            if a.status == "solved":
                solved += 1
                assert a.J == pytest.approx(b.J, rel=1e-6)
                np.testing.assert_allclose(a.H, b.H, rtol=0,
                                           atol=1e-4 * (1 + np.max(np.abs(b.H))))
        assert solved >= 3
        sq = sparse_.data.sparse
        nnz[Ts] = sq.P.nnz + sq.A_eq.nnz + sq.A_in.nnz
        dense[Ts] = int(np.count_nonzero(cond_.data.A))
    assert nnz[30] < 3.5 * nnz[10]  # linear in Ts
    assert dense[30] > 6 * dense[10]  # quadratic in Ts


def test_daqp_and_clarabel_agree_on_every_shipped_scenario():
    """DAQP is the simulation's default QP solver because it agrees with Clarabel (the
    state-space form) on every scenario of every shipped example: the same status for every
    check, and trajectories within |Δu| <= 1e-6 ū and |Δθ| <= 1e-8 rad (measured: 2e-7 and
    4e-10 at most)."""
    import dataclasses

    from conftest import EXAMPLES

    from pamcert.design.loader import load_design
    from pamcert.pipeline import certify

    compared = 0
    for path in sorted(p for p in EXAMPLES.glob("*.toml") if not p.name.startswith("sweep_")):
        d = load_design(path)
        mc = d.monte_carlo
        d = dataclasses.replace(d, monte_carlo=None if mc is None
                                else dataclasses.replace(mc, runs=2))
        a, b = certify(d, qp_solver="clarabel"), certify(d, qp_solver="daqp")
        assert [(c.id, c.status) for c in a.checks] == [(c.id, c.status) for c in b.checks]
        if a.simulation is None:
            continue
        u_max = d.constraints.u_max
        for ra in a.simulation.runs:
            rb = b.simulation.run(ra.scenario, ra.controller)
            np.testing.assert_allclose(rb.u, ra.u, rtol=0, atol=1e-6 * u_max)
            np.testing.assert_allclose(rb.theta, ra.theta, rtol=0, atol=1e-8)
            compared += ra.controller == "rh-eso-mpc"
    assert compared >= 8
