"""Simulated plants (pamcert.simulation.plant): eq. (3) exactly, eqs. (1)/(37) against
scipy's ODE solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import DEG, PAPER_PLANT
from scipy.integrate import solve_ivp

from pamcert.design.expr import parse_expression
from pamcert.errors import DesignFileError
from pamcert.model import plant_coefficients
from pamcert.plant import Coefficients
from pamcert.simulation.plant import PlantDiverged, make_plant

COEF = plant_coefficients(PAPER_PLANT, 15 * DEG, 1000.0)
GL = PAPER_PLANT.g / PAPER_PLANT.l
#: the simulated plant's coefficients (g/l̃ as the paper's g/l)
TRUE = Coefficients(b0=COEF.b0, b1=COEF.b1, kw=COEF.kw, g_over_l=GL, den=math.nan)
T = 0.01


def _plant(kind, **kw):
    return make_plant(kind, T=T, true=TRUE, u_max=1000.0, **kw)


def _rhs(d=None, f=None, scale=1.0):
    def rhs(t, y, u):
        th, om = y
        extra = 0.0 if d is None else scale * d(t, th, om)
        extra += 0.0 if f is None else scale * f(t, th, om)
        return [om, COEF.b0 * u - COEF.b1 * th + COEF.kw * th**2 * u - GL * math.sin(th)
                + extra]
    return rhs


def test_design_plant_is_the_euler_model_3():
    p = _plant("design")
    th, om, u = 0.1, -0.2, 150.0
    wd = COEF.kw * th**2 * u - GL * math.sin(th)
    th1, om1 = p.stepper()(0.0, th, om, u)
    assert th1 == pytest.approx(th + T * om, rel=1e-15)
    assert om1 == pytest.approx(-T * COEF.b1 * th + om + T * COEF.b0 * u + T * wd, rel=1e-14)
    assert p.disturbance(0.0, th, om, u) == pytest.approx(wd, rel=1e-15)


@pytest.mark.parametrize("kind", ["model1", "model37"])
def test_rk4_matches_scipy_over_many_periods(kind):
    d = f = None
    if kind == "model37":
        d, f = parse_expression("2*sin(t/20)"), parse_expression("sin(theta/2)")
    p = _plant(kind, d=d, f=f, substeps=4)
    step = p.stepper()
    th, om = 0.05, 0.0
    us = 120 * np.sin(np.arange(100) * 0.3)
    ref_y = np.array([0.05, 0.0])
    rhs = _rhs(d, f)
    for i, u in enumerate(us):
        t = i * T
        th, om = step(t, th, om, float(u))
        sol = solve_ivp(rhs, (t, t + T), ref_y, args=(float(u),), rtol=1e-12, atol=1e-14,
                        method="DOP853")
        ref_y = sol.y[:, -1]
    np.testing.assert_allclose([th, om], ref_y, rtol=0, atol=1e-9)


def test_rk4_is_fourth_order_in_the_substep():
    p1, p2 = _plant("model1", substeps=1), _plant("model1", substeps=2)
    y0, u = np.array([0.2, 1.0]), 400.0
    sol = solve_ivp(_rhs(), (0.0, T), y0, args=(u,), rtol=1e-13, atol=1e-15, method="DOP853")
    exact = sol.y[:, -1]
    e1 = np.abs(np.array(p1.stepper()(0.0, *y0, u)) - exact).max()
    e2 = np.abs(np.array(p2.stepper()(0.0, *y0, u)) - exact).max()
    assert 10 < e1 / e2 < 40  # ~2⁴ = 16 (one period: local error h⁵, n steps: n h⁵)


def test_saturation_and_disturbance_scale():
    p = _plant("model37", d=parse_expression("2"), disturbance_scale=0.5)
    assert p.saturate(1500.0) == (1000.0, True)
    assert p.saturate(-1e9) == (-1000.0, True)
    assert p.saturate(999.0) == (999.0, False)
    assert p.disturbance(0.0, 0.0, 0.0, 0.0) == pytest.approx(1.0)


def test_model1_rejects_disturbance_terms_and_bad_kinds():
    with pytest.raises(DesignFileError, match="model37"):
        _plant("model1", d=parse_expression("sin(t)"))
    with pytest.raises(DesignFileError, match="plant must be one of"):
        _plant("model2")
    with pytest.raises(DesignFileError, match="substeps"):
        _plant("model1", substeps=0)


def test_nonfinite_expression_is_a_design_file_error_naming_the_key():
    p = make_plant("model37", T=T, true=TRUE, u_max=1000.0, d=parse_expression("log(theta)"),
                   key="scenario.2", path="d.toml")
    with pytest.raises(DesignFileError) as exc:
        p.stepper()(0.0, -0.1, 0.0, 0.0)
    assert exc.value.key == "scenario.2.d"
    assert "log(theta)" in exc.value.message


def test_divergence_is_reported():
    p = _plant("design")
    with pytest.raises(PlantDiverged):
        p.stepper()(0.0, 1e200, 1e300, 1e300)
