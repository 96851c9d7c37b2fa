"""The plant object: coefficient formulas, lumped disturbance, right-hand side, interval extensions.

Oracles are independent of :mod:`pamcert.plant`: exact rational arithmetic (fractions) for the
coefficients, the plain formula of eq. (2) written out here for w_d and θ'', and random samples
of the true plant inside one-sided, asymmetric parameter boxes for the interval bounds.
"""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.intervals import PI
from pamcert.plant import (
    PARAMETERS,
    Coefficients,
    PlantModel,
    acceleration_fn,
    acceleration_terms,
    acceleration_theta_slope,
    coefficient_intervals,
    coefficients,
    disturbance_terms,
    lumped_disturbance,
    lumped_disturbance_fn,
)

NOMINAL = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)


def exact_coefficients(p: dict[str, float], pi: Fraction) -> dict[str, Fraction]:
    """Eq. (2) in exact rationals for the doubles ``p`` and a rational π."""
    q = {k: Fraction(v) for k, v in p.items()}
    den = pi * q["N"] ** 2 * q["m"] * q["l"] ** 2
    return {
        "b0": q["R"] * q["k0"] * (3 * q["L0"] ** 2 - q["b"] ** 2) / (2 * den),
        "b1": 3 * q["R"] ** 2 * q["L0"] * q["p0"] / den,
        "kw": 3 * q["R"] ** 3 * q["k0"] / (2 * den),
        "g_over_l": q["g"] / q["l"],
        "den": den,
    }


def test_reference_values_of_the_table1_plant():
    # den = π·64·0.09 = 18.0956, b0 = 0.1·100·(0.27 − 0.09)/(2 den), b1 = 3·0.01·0.3·1000/den
    c = coefficients(NOMINAL)
    den = math.pi * 64 * 0.3**2
    assert c.den == pytest.approx(18.0956, abs=5e-5)
    assert c.b0 == pytest.approx(0.1 * 100 * 0.18 / (2 * den), rel=1e-14)
    assert c.b1 == pytest.approx(9.0 / den, rel=1e-14)
    assert c.kw == pytest.approx(3 * 0.001 * 100 / (2 * den), rel=1e-14)
    assert c.g_over_l == pytest.approx(9.8 / 0.3, rel=1e-15)


def test_enclosures_contain_the_exact_rationals_for_both_ends_of_pi():
    box = coefficient_intervals(NOMINAL)
    for pi in (Fraction(PI.lo), Fraction(PI.hi)):  # the exact π lies between them
        exact = exact_coefficients(NOMINAL, pi)
        for k, v in exact.items():
            assert box[k].contains(v), (k, box[k], float(v))
    # a point box is a few ulps wide: relative width below 1e-14 (about 10 roundings)
    for k, iv in box.items():
        assert iv.width <= 1e-14 * abs(iv.hi), k


@settings(max_examples=40, deadline=None)
@given(st.fixed_dictionaries({k: st.floats(0.0, 0.2) for k in ("R", "m", "k0", "p0")}),
       st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_enclosures_over_one_sided_boxes_contain_sampled_plants(widths, s1, s2):
    # one-sided boxes: [nominal, nominal·(1 + w)] never below the nominal value
    ranges = {k: (NOMINAL[k], NOMINAL[k] * (1 + w)) for k, w in widths.items()}
    box = coefficient_intervals(NOMINAL, ranges)
    for s in (0.0, s1, s2, 1.0):
        p = dict(NOMINAL)
        p.update({k: lo + s * (hi - lo) for k, (lo, hi) in ranges.items()})
        for pi in (Fraction(PI.lo), Fraction(PI.hi)):
            for k, v in exact_coefficients(p, pi).items():
                assert box[k].contains(v), (k, s)


def test_bad_boxes_are_refused():
    with pytest.raises(ValueError, match="3 L0"):
        coefficient_intervals(NOMINAL, {"b": (0.3, 0.6)})
    with pytest.raises(ValueError, match="positive"):
        coefficient_intervals(NOMINAL, {"m": (-1.0, 1.0)})
    with pytest.raises(KeyError):
        coefficient_intervals(NOMINAL, {"mass": (0.9, 1.1)})


def test_plant_model_reads_attributes_and_draws_plants():
    class Params:
        pass

    obj = Params()
    for k, v in NOMINAL.items():
        setattr(obj, k, v)
    plant = PlantModel.of(obj, {"m": (0.9, 1.1)})
    assert plant.nominal == coefficients(NOMINAL)
    heavy = plant.drawn({"m": 1.1})
    assert heavy.b0 == pytest.approx(plant.nominal.b0 / 1.1, rel=1e-14)
    assert heavy.g_over_l == plant.nominal.g_over_l
    lo, hi = plant.coefficient_ranges["b1"]
    assert lo <= plant.nominal.b1 / 1.1 and hi >= plant.nominal.b1 / 0.9
    assert set(plant.parameters) == set(PARAMETERS)


def test_model_disturbance_bound_by_hand():
    c = coefficients(NOMINAL)
    s1 = math.radians(15)
    assert c.model_disturbance_bound(s1, 1000.0) == pytest.approx(
        c.kw * s1**2 * 1000.0 + 9.8 / 0.3 * math.sin(s1), rel=1e-15)
    # beyond π/2 the sine is capped at 1
    assert c.model_disturbance_bound(2.0, 0.0) == pytest.approx(9.8 / 0.3, rel=1e-15)


TRUE = Coefficients(b0=0.055, b1=0.45, kw=0.009, g_over_l=31.0, den=math.nan)
CTRL = coefficients(NOMINAL)


@settings(max_examples=60, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1000.0, 1000.0), st.floats(-5.0, 5.0))
def test_disturbance_is_what_the_controller_model_misses(theta, u, extra):
    # θ'' of the true plant = b0 u − b1 θ (controller's model) + w: the defining identity
    acc = acceleration_fn(TRUE, lambda t, th, om: extra)(0.0, theta, 0.0, u)
    w = lumped_disturbance_fn(TRUE, CTRL, lambda t, th, om: extra)(0.0, theta, 0.0, u)
    model = CTRL.b0 * u - CTRL.b1 * theta
    scale = abs(TRUE.b0 * u) + abs(TRUE.b1 * theta) + abs(TRUE.kw * theta**2 * u) + 31.0 + 5.0
    assert acc == pytest.approx(model + w, abs=1e-14 * scale)  # a few roundings of `scale`
    # with the same plant w is w_d of eq. (2), written out by hand
    wd = lumped_disturbance(theta, u, TRUE)
    assert wd == pytest.approx(TRUE.kw * theta**2 * u - TRUE.g_over_l * math.sin(theta),
                               abs=1e-14 * scale)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 0.25), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_interval_extensions_bound_sampled_plants(width, s, t, a, b):
    # asymmetric, one-sided box on k0 and l (the box does not contain a plant below nominal)
    ranges = {"k0": (100.0, 100.0 * (1 + width)), "l": (0.3, 0.3 * (1 + width / 2))}
    plant = PlantModel(dict(NOMINAL), ranges)
    box = plant.coefficient_box
    theta_max, u_max = math.radians(20), 800.0
    from pamcert.intervals import Interval

    th_i, u_i = Interval.point(theta_max), Interval.point(u_max)
    w_bound = sum(v.hi for v in disturbance_terms(box, plant.nominal, th_i, u_i).values())
    a_bound = sum(v.hi for v in acceleration_terms(box, th_i, u_i).values())
    slope = acceleration_theta_slope(box, th_i, u_i).hi
    true = plant.drawn({"k0": ranges["k0"][0] + s * (ranges["k0"][1] - 100.0),
                        "l": 0.3 + t * (ranges["l"][1] - 0.3)})
    theta, u = a * theta_max, b * u_max
    w = lumped_disturbance_fn(true, plant.nominal)(0.0, theta, 0.0, u)
    acc = acceleration_fn(true)(0.0, theta, 0.0, u)
    assert abs(w) <= w_bound
    assert abs(acc) <= a_bound
    d_acc = -true.b1 + 2 * true.kw * theta * u - true.g_over_l * math.cos(theta)
    assert abs(d_acc) <= slope
    # the mismatch term is really there: a drawn plant away from nominal needs it
    if s > 0.5 and abs(b) > 0.5 and width > 0.1:
        terms = disturbance_terms(box, plant.nominal, th_i, u_i)
        assert terms["b0_mismatch"].hi >= abs(true.b0 - plant.nominal.b0) * u_max
