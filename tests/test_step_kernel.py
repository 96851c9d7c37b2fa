"""The closed loop's step against the equations, and the simulation stage's options.

The reference loop below is written from the equations alone (Han's fhan, the TD, the RH-ESO
(9)-(11) with l = 0, the ADRC law (25) with c = 0 and the Euler design plant (3) with
w_d = kw θ² u − (g/l̃) sin θ), without any function of pamcert.simulation, so a wrong
operation, a wrong order of updates or a record taken at the wrong time in the run loop shows
as a mismatch.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _designs import lyapunov_P, make_design, stages

from pamcert.certificate.terminal import terminal_sets
from pamcert.design.scenario import parse_scenarios
from pamcert.simulation import SimulationOptions, simulate_design
from pamcert.simulation.run import SimSetup, run_scenario


@pytest.fixture(scope="module")
def cert():
    st = stages(make_design("fast"))
    term, _ = terminal_sets(st.design, st.model, st.sound, st.paper)
    return st, term, lyapunov_P(st.model.loop.A, st.design.mpc.Q, 1e-6)


def _fhan(x1: float, x2: float, r: float, h: float) -> float:
    """Han's fhan, transcribed from its definition (sign written out)."""
    d = r * h
    d0 = h * d
    y = x1 + h * x2
    if abs(y) <= d0:
        a = x2 + y / h
    else:
        a = x2 + 0.5 * (math.sqrt(d * d + 8 * r * abs(y)) - d) * math.copysign(1.0, y)
    return -r * a / d if abs(a) <= d else -r * math.copysign(1.0, a)


def _reference_adrc(design, coef, scenario, n: int) -> dict[str, np.ndarray]:
    """θ, θ', ŝ, u, v and ε of the ADRC loop on the Euler plant, from the equations."""
    T = design.T
    k1, k2 = design.gains.k
    b1_, b2_, b3_ = design.gains.beta
    b0, b1, kw, gl = coef.b0, coef.b1, coef.kw, coef.g_over_l
    u_max = design.constraints.u_max
    th, om = scenario.s0
    s1, s2, s3 = scenario.s_hat0
    v1, v2 = th, om
    out = {k: [] for k in ("theta", "omega", "s_hat", "u", "v", "eps")}
    for i in range(n):
        v0 = scenario.reference(i * T)
        u = k1 * (v1 - s1) + k2 * (v2 - s2) - s3 / b0
        ua = max(-u_max, min(u_max, u))
        wd = kw * th**2 * ua - gl * math.sin(th)
        for key, val in (("theta", th), ("omega", om), ("s_hat", (s1, s2, s3)), ("u", u),
                         ("v", (v1, v2)), ("eps", (th - s1, om - s2, wd - s3))):
            out[key].append(val)
        e1 = th - s1
        s1, s2, s3 = (s1 + T * s2 + T * b1_ * e1,
                      -T * b1 * s1 + s2 + T * s3 + T * b0 * ua + T * b2_ * e1,
                      s3 + T * b3_ * e1)
        th, om = th + T * om, -T * b1 * th + om + T * b0 * ua + T * wd
        v1, v2 = v1 + T * v2, v2 + T * _fhan(v1 - v0, v2, design.td.r, design.td.h0)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize(("start", "u_max"), [((0.0, 0.0), None), ((0.02, -0.1), None),
                                             ((0.0, 0.0), 20.0)])
def test_adrc_run_follows_the_equations_step_by_step(cert, start, u_max):
    st, term, P = cert
    d = st.design
    if u_max is not None:  # saturating: the plant and the ESO take the clipped input
        d = dataclasses.replace(d, constraints=dataclasses.replace(d.constraints, u_max=u_max))
    sc = parse_scenarios([{"name": "eq", "duration": 150 * d.T, "plant": "design",
                           "reference": {"kind": "step", "value": "6 deg"},
                           "initial": {"s": list(start), "s_hat": [0.01, 0.0, 0.5]},
                           "controllers": ["adrc"]}], path="t", key_lines={})[0]
    setup = SimSetup(design=d, model=st.model, P=P, tightening=st.sound, terminal=term,
                     sigma=None)
    run = run_scenario(setup, sc, "adrc")
    ref = _reference_adrc(d, st.model.coefficients, sc, 150)
    # the same formulas, some evaluated in another order (a few ulps a step); the ESO and the
    # loop are contractive here, so the difference stays near the rounding of the state
    # (|θ| ≲ 0.1, |ŝ3| ≲ 1e3): rtol 1e-9 with atol 1e-9 is far below any wrong term
    tol = {"rtol": 1e-9, "atol": 1e-9}
    np.testing.assert_allclose(run.theta, ref["theta"], **tol)
    np.testing.assert_allclose(run.omega, ref["omega"], **tol)
    np.testing.assert_allclose(run.s_hat, ref["s_hat"], **tol)
    np.testing.assert_allclose(run.u, ref["u"], **tol)
    np.testing.assert_allclose(np.column_stack([run.v1, run.v2]), ref["v"], **tol)
    np.testing.assert_allclose(run.eps, ref["eps"], **tol)
    np.testing.assert_allclose(run.r, ref["v"] - ref["s_hat"][:, :2], **tol)
    assert np.all(run.c == 0) and np.all(run.l == 0)
    assert (run.metrics.saturated_steps > 0) == (u_max is not None)


def test_options_object_and_keywords_run_the_same_stage(cert):
    st, term, P = cert
    d = st.design
    scen = parse_scenarios(
        [{"name": "a", "duration": 40 * d.T, "reference": {"kind": "step", "value": "4 deg"},
          "controllers": ["rh-eso-mpc", "adrc"]},
         {"name": "b", "duration": 30 * d.T, "reference": {"kind": "step", "value": "2 deg"},
          "controllers": ["adrc"]}], path="t", key_lines={})
    d = dataclasses.replace(d, scenarios=tuple(scen))
    kw = {"P": P, "tightening": st.sound, "terminal": term, "sigma": None}
    by_kw, checks_kw = simulate_design(d, st.model, scenario="a", keep_trajectories=False, **kw)
    opts = SimulationOptions(scenario="a", keep_trajectories=False)
    by_opt, checks_opt = simulate_design(d, st.model, options=opts, **kw)
    assert [r.scenario for r in by_opt.runs] == ["a", "a"]
    assert [(c.id, c.status, c.margin) for c in checks_opt] == \
        [(c.id, c.status, c.margin) for c in checks_kw]
    for a, b in zip(by_kw.runs, by_opt.runs, strict=True):
        np.testing.assert_array_equal(a.metrics.without_wall_clock().to_dict()["cost_J"],
                                      b.metrics.without_wall_clock().to_dict()["cost_J"])
        assert a.theta is None and b.theta is None
    # a keyword overrides the options object; an unknown keyword is an error
    both, _ = simulate_design(d, st.model, options=opts, scenario="b", **kw)
    assert [r.scenario for r in both.runs] == ["b"]
    with pytest.raises(TypeError):
        simulate_design(d, st.model, options=opts, no_such_option=1, **kw)


def _mpc_setup(cert, formulation="sound"):
    st, term, P = cert
    d = dataclasses.replace(st.design, mpc=dataclasses.replace(st.design.mpc,
                                                               formulation=formulation))
    t = st.sound if formulation == "sound" else st.paper
    setup = SimSetup(design=d, model=st.model, P=P, tightening=t, terminal=term, sigma=None,
                     solver="daqp")
    sc = parse_scenarios([{"name": "step", "duration": 200 * d.T, "plant": "model1",
                           "reference": {"kind": "step", "value": "8 deg"},
                           "controllers": ["rh-eso-mpc"]}], path="t", key_lines={})[0]
    return setup, sc


@pytest.mark.parametrize("formulation", ["sound", "paper"])
def test_deferred_checks_give_the_per_step_checked_run(cert, formulation):
    """The loop defers the check of DAQP's solutions to the end of the run; a run whose
    controller checks every step as it is taken (``mpc.solve``) is the same run."""
    setup, sc = _mpc_setup(cert, formulation)
    mpc = setup.build_mpc()
    fast = run_scenario(setup, sc, "rh-eso-mpc", mpc=mpc)
    checked_mpc = setup.build_mpc()
    checked_mpc._fast = None  # no deferred path: every step through MPCProblem.solve
    checked = run_scenario(setup, sc, "rh-eso-mpc", mpc=checked_mpc)
    for name in ("theta", "omega", "u", "s_hat", "zeta_hat", "l", "c"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(checked, name), name)
    np.testing.assert_array_equal(fast.qp_status, checked.qp_status)
    # J* from the fused product on the deferred path, the general formula on the checked
    # one: a few roundings of a sum of ~100 terms of J's size apart (1e-12 relative)
    np.testing.assert_allclose(fast.J_star, checked.J_star, rtol=1e-12)


def test_a_failed_deferred_check_repeats_the_run_checked(cert, monkeypatch):
    setup, sc = _mpc_setup(cert)
    mpc = setup.build_mpc()
    want = run_scenario(setup, sc, "rh-eso-mpc", mpc=setup.build_mpc())
    calls = []
    verify = mpc.deferred.verify_deferred

    def failing(p, z):
        calls.append(len(p))
        return None if len(calls) == 1 else verify(p, z)

    monkeypatch.setattr(mpc.deferred, "verify_deferred", failing)
    got = run_scenario(setup, sc, "rh-eso-mpc", mpc=mpc)
    assert calls == [200]  # verified once, failed, repeated without deferring
    for name in ("theta", "u", "zeta_hat", "J_star"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12,
                                   err_msg=name)


def test_deferred_verification_rejects_a_violated_row_and_gives_the_solve_cost(cert):
    setup, sc = _mpc_setup(cert)
    mpc = setup.build_mpc()
    dq = mpc.deferred
    p = np.zeros(15)
    p[0], p[1] = 0.05, -0.1  # a small tracking error: solved with some rows near active
    sol = mpc.solve_parameters(p)
    assert sol.status == "solved"
    z = sol.H[mpc.data.free]
    J = dq.verify_deferred(p[None, :], z[None, :])
    # the same sum of squares, its products grouped differently: a few roundings of a sum of
    # ~100 terms of J's size apart (1e-12 relative)
    assert J is not None and J[0] == pytest.approx(sol.J, rel=1e-12)
    # move z until one row is violated by 1e-5 of its scale (> the 1e-6 tolerance)
    rows = mpc._rows
    j = int(np.argmax(np.abs(rows.A).sum(axis=1)))
    a = rows.A[j]
    slack = rows.b0[j] + rows.E[j] @ p - a @ z
    z_bad = z + a * (slack + 1e-5 * (1 + abs(rows.b0[j]))) / (a @ a)
    assert mpc.residual(z_bad, p) > mpc.feas_tol  # the general path calls it not solved
    assert dq.verify_deferred(np.vstack([p, p]), np.vstack([z, z_bad])) is None


def test_an_estimate_that_turns_nan_stops_the_run_at_that_step(cert):
    """A NaN in ŝ2 alone (ŝ1 still finite) is an unstable observer at the step it appears."""
    from pamcert.simulation.controllers import Adrc
    from pamcert.simulation.run import _initial_state, _StepKernel, _true_plant

    st, term, P = cert
    d = st.design
    setup = SimSetup(design=d, model=st.model, P=P, tightening=st.sound, terminal=term,
                     sigma=None)
    sc = parse_scenarios([{"name": "nan", "duration": 20 * d.T, "plant": "design",
                           "reference": {"kind": "step", "value": "2 deg"},
                           "controllers": ["adrc"]}], path="t", key_lines={})[0]

    class NanAtFive(Adrc):
        def decide(self, i, obs):
            u, c, lv = super().decide(i, obs)
            return u, c, ((0.0, math.nan, 0.0) if i == 5 else lv)

    b0 = st.model.coefficients.b0
    ctrl = NanAtFive(k=tuple(d.gains.k), beta=tuple(d.gains.beta), b0=b0)
    kernel = _StepKernel(setup, sc, ctrl, _true_plant(setup, sc, None, 1.0))
    x0, eps0 = _initial_state(sc, sc.s0, sc.s_hat0, kernel.wd_of)
    _, end = kernel.run(x0, 20, eps0)
    assert end.diverged_at == 5 and end.last == 6
    assert "observer is unstable" in end.diverged
