"""The closed loop's fast paths against plain reference implementations.

The loop (:func:`pamcert.simulation.run.run_scenario`) records into flat lists, the MPC solves
DAQP steps on a fused path (:class:`pamcert.simulation.mpc.MPCProblem` with ``fast=True``)
and the plant integrates RK4 with the right-hand side written into the stepper. Each is
compared here with a straightforward version written in this file or with the general path
kept in the package (``fast=False``, ``reference_stepper``), which shares none of the fast
code. The fast paths are meant to give the same numbers: the plant and the DAQP data bit for
bit; the optimal cost J* is evaluated by another product and may differ by a few ulps
(asserted below 1e-12 relative: ~10 roundings of sums of ~100 terms of the cost's size).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _designs import lyapunov_P, make_design, stages
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.certificate.terminal import terminal_sets
from pamcert.design.expr import parse_expression
from pamcert.design.scenario import parse_scenarios
from pamcert.plant import Coefficients, acceleration_fn, period_stepper
from pamcert.simulation.controllers import Observation, RhEsoMpc, eso_step
from pamcert.simulation.mpc import NP, MPCProblem, qp_from_certificate
from pamcert.simulation.plant import make_plant
from pamcert.simulation.run import SimSetup, run_scenario
from pamcert.simulation.td import td_step

TRUE = Coefficients(b0=0.0497, b1=0.497, kw=0.0083, g_over_l=32.6, den=math.nan)


def plain_rk4(acc, t, th, om, u, T, n):
    """Textbook RK4 on the state (θ, θ') with n substeps."""
    h = T / n
    for k in range(n):
        tk = t + k * h
        a1 = acc(tk, th, om, u)
        a2 = acc(tk + h / 2, th + h / 2 * om, om + h / 2 * a1, u)
        om2 = om + h / 2 * a1
        a3 = acc(tk + h / 2, th + h / 2 * om2, om + h / 2 * a2, u)
        om3 = om + h / 2 * a2
        a4 = acc(tk + h, th + h * om3, om + h * a3, u)
        om4 = om + h * a3
        th, om = (th + h / 6 * (om + 2 * om2 + 2 * om3 + om4),
                  om + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4))
    return th, om


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-3.0, 3.0), st.floats(-1000.0, 1000.0),
       st.integers(1, 6), st.booleans())
def test_period_stepper_is_rk4_of_the_right_hand_side(theta, omega, u, substeps, with_extra):
    extra = (lambda t, th, om: 2.0 * math.sin(t / 0.3) + 0.5 * math.sin(th)) if with_extra \
        else None
    fast = period_stepper(TRUE, 0.01, substeps, extra)
    ref = plain_rk4(acceleration_fn(TRUE, extra), 0.37, theta, omega, u, 0.01, substeps)
    got = fast(0.37, theta, omega, u)
    # the textbook form groups h/2·om differently: a few roundings of |θ|, |θ'| (≤ 3, 1e3 h)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)


def test_fast_and_reference_steppers_agree_bit_for_bit_over_a_long_run():
    kw = dict(T=0.01, true=TRUE, u_max=1e3)
    for kind, extra in (("model1", {}),
                        ("model37", {"d": parse_expression("2*sin(t/0.5)"),
                                     "f": parse_expression("0.5*sin(theta)")})):
        p = make_plant(kind, **kw, **extra)
        a, b = p.stepper(), p.reference_stepper()
        th = om = 0.0
        rng = np.random.default_rng(3)
        for i in range(3000):
            u = float(np.clip(-4000 * (th - 0.1) - 300 * om + rng.uniform(-100, 100), -1e3, 1e3))
            x, y = a(i * 0.01, th, om, u), b(i * 0.01, th, om, u)
            assert x == y
            th, om = x


@pytest.fixture(scope="module")
def fast_design():
    s = stages(make_design("fast"))
    term, _ = terminal_sets(s.design, s.model, s.sound, s.paper)
    P = lyapunov_P(s.model.loop.A, s.design.mpc.Q, 1e-6)
    return s, term, P


def _mpc(fast_design, formulation, fast):
    """DAQP on the fused path (``fast``) or on the general path every solver uses."""
    s, term, P = fast_design
    t = s.sound if formulation == "sound" else s.paper
    d = s.design
    data, notes = qp_from_certificate(s.model, P=P, tightening=t, terminal=term, Q=d.mpc.Q,
                                      R=d.mpc.R, horizon=d.mpc.horizon,
                                      formulation=formulation, u_max=d.constraints.u_max)
    return MPCProblem(data, d.mpc.horizon, solver="daqp", formulation=formulation,
                      notes=notes, fast=fast)


@pytest.mark.parametrize("formulation", ["sound", "paper"])
def test_fused_daqp_step_gives_the_general_paths_solutions(fast_design, formulation):
    fast, general = _mpc(fast_design, formulation, True), _mpc(fast_design, formulation, False)
    assert fast._fast is not None and general._fast is None
    b = fast_design[0].sound.bounds
    rng = np.random.default_rng(7)
    statuses = set()
    # from small states (solved) to states far outside the rows (paper: the s = 0 rows are
    # violated, infeasible without a solve; sound: the terminal set cannot be reached)
    for scale in (0.05, 0.3, 0.8, 3.0, 30.0):
        for _ in range(25):
            p = np.empty(NP)
            p[:8] = rng.uniform(-scale, scale, 8) * b
            p[8:14] = rng.normal(0, 1, 6) * np.array([0.05, 1, 20, 0.05, 1, 20]) * 0.2
            p[14] = rng.uniform(-8, 8)
            a, g = fast.solve_parameters(p), general.solve_parameters(p)
            statuses.add(g.status)
            assert a.status == g.status, (scale, a.solver_status, g.solver_status)
            assert a.solver_status == g.solver_status
            if g.H is None:
                assert a.H is None
                continue
            np.testing.assert_array_equal(a.H, g.H)
            assert a.J == pytest.approx(g.J, rel=1e-12)
            assert a.residual == pytest.approx(g.residual, rel=1e-9, abs=1e-12)
    assert "solved" in statuses and len(statuses) >= 2  # both branches were exercised


def reference_loop(setup, scenario, mpc):
    """The closed loop of run_scenario written plainly (arrays indexed per step, the plant's
    reference stepper, the general QP path): θ, θ', u, ŝ of every step."""
    d, model = setup.design, setup.model
    T, coef = d.T, model.coefficients
    n = int(round(scenario.duration / T))
    plant = make_plant(scenario.plant, T=T, true=coef, u_max=d.constraints.u_max,
                       d=scenario.d, f=scenario.f, substeps=scenario.substeps)
    step, wd_of = plant.reference_stepper(), plant.disturbance_fn()
    ctrl = RhEsoMpc(mpc, k=tuple(d.gains.k), beta=tuple(d.gains.beta), T=T, b0=coef.b0,
                    b1=coef.b1, initial_state=d.mpc.initial_state)
    beta = ctrl.beta
    theta, omega = (float(x) for x in scenario.s0)
    sh = tuple(float(x) for x in scenario.s_hat0)
    v1, v2 = theta, omega
    ctrl.start(n, (theta - sh[0], omega - sh[1], wd_of(0.0, theta, omega, 0.0) - sh[2]))
    out = np.full((n, 6), np.nan)
    for i in range(n):
        t = i * T
        v0 = scenario.reference(t)
        v1n, v2n, _ = td_step(v1, v2, v0, d.td.r, d.td.h0, T)
        u, _c, lv = ctrl.decide(i, Observation(v0, v1, v2, theta, sh, None))
        ua = min(max(u, -d.constraints.u_max), d.constraints.u_max)
        out[i] = (theta, omega, u, *sh)
        e1 = theta - sh[0]
        theta, omega = step(t, theta, omega, ua)
        sh = eso_step(sh, e1, ua, lv, T, coef.b0, coef.b1, beta)
        v1, v2 = v1n, v2n
    return out, ctrl.qp


@pytest.mark.parametrize("formulation", ["sound", "paper"])
def test_run_scenario_reproduces_the_plain_loop(fast_design, formulation):
    s, term, P = fast_design
    d = dataclasses.replace(s.design, mpc=dataclasses.replace(s.design.mpc,
                                                              formulation=formulation))
    t = s.sound if formulation == "sound" else s.paper
    setup = SimSetup(design=d, model=s.model, P=P, tightening=t, terminal=term, sigma=None,
                     solver="daqp")
    sc = parse_scenarios([{"name": "step", "duration": 300 * d.T, "plant": "model1",
                           "reference": {"kind": "step", "value": "8 deg"},
                           "controllers": ["rh-eso-mpc"]}], path="t", key_lines={})[0]
    run = run_scenario(setup, sc, "rh-eso-mpc", mpc=_mpc(fast_design, formulation, True))
    ref, rec = reference_loop(setup.for_scenario(sc), sc, _mpc(fast_design, formulation, False))
    got = np.column_stack([run.theta, run.omega, run.u, run.s_hat])
    np.testing.assert_array_equal(got, ref)  # the same operations in the same order
    np.testing.assert_array_equal(run.qp_status, rec.status.astype(str))
    np.testing.assert_allclose(run.J_star, rec.J_star, rtol=1e-12)
    np.testing.assert_array_equal(run.zeta_hat, rec.zeta_hat)
