"""Bounds of a scenario's d, f expressions (value and partial derivatives), and their place in
the real sampled loop's remainder.

The reference is independent: dense sampling of the expression (values) and central
differences (derivatives) on a grid, which give lower bounds of the suprema; the enclosure
must lie above them and, for expressions without dependency effects, within a small factor.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import EXAMPLES

import pamcert.certificate.sampled as sl
from pamcert.certificate.expression_bounds import expression_bounds
from pamcert.design.expr import parse_expression
from pamcert.design.loader import load_design
from pamcert.simulation.sampled_crosscheck import _outside

CASES = [
    ("2*sin(t/20)", (0.0, 50.0), 0.3, 1.0),
    ("sin(theta/2)", (0.0, 10.0), 0.26, 0.5),
    ("0.5*cos(3*t)*theta + omega**2", (0.0, 5.0), 0.2, 0.8),
    ("exp(-t)*tanh(theta) - abs(omega)/(2 + theta)", (0.0, 4.0), 0.3, 1.0),
    ("sqrt(1 + theta**2) - 1 + log(2 + sin(t))", (0.0, 7.0), 0.5, 0.1),
    # cos next to terms that are not cosines, and the derivative of sin times a variable: the
    # sign of the cos enclosure matters here (a cosine alone, or a sum of cosines only, has the
    # same magnitude as its negative, so −cos in place of cos would pass the cases above)
    ("1 + cos(t) + theta*sin(theta)", (0.0, 1.0), 0.5, 1.0),
]


def _grid(expr, t_range, th, om, n=15):
    t = np.linspace(*t_range, 6 * n)
    a = np.linspace(-th, th, n)
    w = np.linspace(-om, om, n)
    T, A, W = np.meshgrid(t, a, w, indexing="ij")
    f = np.vectorize(lambda x, y, z: expr(t=x, theta=y, omega=z))
    h = 1e-6
    vals = f(T, A, W)
    d = [np.abs(f(T + h, A, W) - f(T - h, A, W)) / (2 * h),
         np.abs(f(T, A + h, W) - f(T, A - h, W)) / (2 * h),
         np.abs(f(T, A, W + h) - f(T, A, W - h)) / (2 * h)]
    return float(np.abs(vals).max()), [float(x.max()) for x in d]


@pytest.mark.parametrize(("src", "t_range", "th", "om"), CASES)
def test_enclosure_is_above_the_sampled_suprema_and_not_loose(src, t_range, th, om):
    e = parse_expression(src)
    b = expression_bounds([e], t_range, th, om)
    v, (dt, dth, dom) = _grid(e, t_range, th, om)
    # central differences: error O(h²) ≈ 1e-12 relative, far below the 1e-6 slack
    for got, seen in ((b.value, v), (b.d_t, dt), (b.d_theta, dth), (b.d_omega, dom)):
        assert got >= seen * (1 - 1e-6) - 1e-9
        # sub-boxes keep the dependency effect small: within 25 % (+ a small absolute part)
        assert got <= 1.25 * seen + 0.02


def test_unbounded_constructs_give_infinite_bounds():
    for src in ("sign(theta)", "1/theta", "theta**0.5", "tan(3*t)"):
        b = expression_bounds([parse_expression(src)], (0.0, 2.0), 0.3, 1.0)
        assert math.isinf(b.value), src


def test_remainder_includes_the_declared_d_and_f():
    """examples/certified.toml declares d = 2 sin(t/20), f = sin(θ/2) on a 50 s scenario and
    a 10 s Monte Carlo base scaled by up to 1.5: the bound is on the box |θ| ≤ s̄1."""
    d = load_design(EXAMPLES / "certified.toml")
    pt = sl.plant_terms(d)
    # the falsify search defaults to the first model (37) scenario's d, f (10 s, factor 1)
    assert pt is not None and set(pt.names) == {"sine-model37", "mc-sine", "[falsify]"}
    s1 = d.constraints.s1_max
    expected = max(2.0 + math.sin(s1 / 2), 1.5 * (2 * math.sin(10 / 20) + math.sin(s1 / 2)))
    assert pt.bound(0.1, 0.1) == pytest.approx(expected, rel=1e-9)
    # the increment per sample: d' = cos(t/20)/10, f' = cos(θ/2)/2 (at most)
    T = d.T
    inc = pt.increment(0.1, 0.2, 3.0, T)
    assert inc == pytest.approx(max(1.0, 1.5) * T * (0.1 + 0.5 * 0.2), rel=1e-6)
    r0, t0 = sl.remainder_bound(d, _model(d), 0.1, 100.0, 0.1)
    assert t0["d_f"] == pytest.approx(expected, rel=1e-9)
    assert r0 >= sum(v for k, v in t0.items())
    # outside the largest box: no bound
    assert math.isinf(pt.bound(2.0, 0.1))


def _model(d):
    from pamcert.model import build_model

    return build_model(d)


def test_simulation_counts_a_covered_scenario_as_inside():
    d = load_design(EXAMPLES / "certified.toml")
    sc = next(s for s in d.scenarios if s.name == "sine-model37")

    class Poly:
        covered = ("sine-model37",)

    assert _outside(sc, Poly()) == []
    assert _outside(sc, object())  # a polytope that covers nothing: outside


def test_falsify_table_terms_are_included(tmp_path):
    """A ``[falsify]`` search on model (37) with d and f scaled up to 2: its d, f times 2."""
    from conftest import CERTIFIED_CORE

    text = CERTIFIED_CORE + '''
[falsify]
plants = ["model1", "model37"]
disturbance_scale = [0.5, 2.0]
d = "0.5*sin(t)"
f = "0.1*theta"
duration = "5 s"
'''
    p = tmp_path / "f.toml"
    p.write_text(text, encoding="utf-8")
    d = load_design(p)
    pt = sl.plant_terms(d)
    assert pt is not None and pt.names == ("[falsify]",)
    s1 = d.constraints.s1_max
    assert pt.bound(0.1, 0.1) == pytest.approx(2.0 * (0.5 + 0.1 * s1), rel=1e-9)
    assert pt.increment(0.1, 0.3, 1.0, d.T) == pytest.approx(2.0 * d.T * (0.5 + 0.1 * 0.3),
                                                            rel=1e-9)
