"""A-priori disturbance bounds (pamcert.certificate.disturbance_bounds) against oracles that do
not call the module: the formulas of docs/derivation.md §1, §11–§14 evaluated again here in
exact rationals (π bracketed by 50 decimals, sin by its Taylor series), the coefficient
extremes found at the vertices of the box (each coefficient is monotone in every parameter,
§12), and dense sampling of the box.

Each bound is checked on one-sided and asymmetric parameter boxes (m ∈ [1.0, 1.3] kg with the
nominal 1.0 at one end: there b0' − b0 ≤ 0 everywhere, so an upper end taken without the
absolute value is 0 instead of 0.23 b0), and every additive term is compared on its own, so a
dropped term or a wrong coefficient cannot hide behind the others. Tolerances: the rational
oracle is exact, so the bound must be ≥ it (rigour) and within 1e-14 relative above it (the
outward rounding of a few operations, ~4e-16 each; any formula error here is ≥ 1e-4).
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from _exact import PI_HI, PI_LO, sin_bracket

from pamcert.certificate.disturbance_bounds import (
    disturbance_rate_bound,
    envelope_box,
    intersample_box,
    lumped_disturbance_bound,
    nominal_coefficients,
    plant_coefficient_intervals,
    plant_coefficient_ranges,
    sampled_residual_bound,
)
from pamcert.certificate.intervals import Interval

DEG = math.pi / 180
NOMINAL = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
S1, S2, U_MAX, T10 = 15 * DEG, 30 * DEG, 1000.0, 0.01

BOXES = {
    "point": {},
    "m-up": {"m": (1.0, 1.3)},  # nominal at the lower end: b0' <= b0, b1' <= b1
    "m-down": {"m": (0.8, 1.0)},  # nominal at the upper end
    "l-up": {"l": (0.3, 0.36)},  # moves every coefficient, g/l̃ as well
    "asym": {"R": (0.1, 0.104), "k0": (95.0, 100.0), "l": (0.29, 0.33), "p0": (1000.0, 1200.0),
             "b": (0.25, 0.3)},
    "sym10": {"R": (0.095, 0.105), "k0": (90.0, 110.0), "p0": (900.0, 1100.0),
              "l": (0.29, 0.31), "m": (0.95, 1.05)},
}


def _controller() -> dict[str, float]:
    """The controller's nominal float coefficients, by the §1 formulas (test's own code)."""
    p = NOMINAL
    den = math.pi * p["N"] ** 2 * p["m"] * p["l"] ** 2
    return {"b0": p["R"] * p["k0"] * (3 * p["L0"] ** 2 - p["b"] ** 2) / (2 * den),
            "b1": 3 * p["R"] ** 2 * p["L0"] * p["p0"] / den,
            "kw": 3 * p["R"] ** 3 * p["k0"] / (2 * den), "g_over_l": p["g"] / p["l"]}


CTRL = _controller()


def _exact_coefficients(p: dict, pi: Fraction) -> dict[str, Fraction]:
    q = {k: Fraction(v) for k, v in p.items()}
    den = pi * q["N"] ** 2 * q["m"] * q["l"] ** 2
    return {"b0": q["R"] * q["k0"] * (3 * q["L0"] ** 2 - q["b"] ** 2) / (2 * den),
            "b1": 3 * q["R"] ** 2 * q["L0"] * q["p0"] / den,
            "kw": 3 * q["R"] ** 3 * q["k0"] / (2 * den), "g_over_l": q["g"] / q["l"]}


def exact_box(ranges: dict) -> dict[str, tuple[Fraction, Fraction]]:
    """Rational lo <= every coefficient <= hi over the box: vertex extremes, with π
    bracketed so that the bracket only widens the range (by 1e-50 relative)."""
    lo: dict[str, Fraction] = {}
    hi: dict[str, Fraction] = {}
    for corner in itertools.product(*ranges.values()):
        p = dict(NOMINAL)
        p.update(zip(ranges, corner, strict=True))
        for pi in (PI_LO, PI_HI):
            for k, v in _exact_coefficients(p, pi).items():
                lo[k] = min(lo.get(k, v), v)
                hi[k] = max(hi.get(k, v), v)
    return {k: (lo[k], hi[k]) for k in lo}


def max_abs_mismatch(box, k: str) -> Fraction:
    c = Fraction(CTRL[k])
    return max(abs(box[k][0] - c), abs(box[k][1] - c))


def assert_rigorous_and_tight(value: float, exact: Fraction, *, rel: float = 1e-14,
                              abs_: float = 1e-15) -> None:
    """exact <= value <= exact (1 + rel) + abs_: a rigorous upper bound, a few ulps above."""
    assert Fraction(value) >= exact, (value, float(exact))
    assert value <= float(exact) * (1 + rel) + abs_, (value, float(exact))


# ----------------------------------------------------------------------------------------------
# coefficients over the box
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(BOXES))
def test_coefficient_ranges_are_the_vertex_extremes_rounded_outward(name):
    ex = exact_box(BOXES[name])
    iv = plant_coefficient_intervals(NOMINAL, BOXES[name])
    for k in ("b0", "b1", "kw", "g_over_l"):
        lo, hi = ex[k]
        assert Fraction(iv[k].lo) <= lo and hi <= Fraction(iv[k].hi), k
        # tight: within 1e-14 relative of the exact extremes (a dozen roundings at most)
        assert iv[k].lo >= float(lo) * (1 - 1e-14) and iv[k].hi <= float(hi) * (1 + 1e-14), k
    assert plant_coefficient_ranges(NOMINAL, BOXES[name])["b0"] == iv["b0"].as_tuple()


def test_one_sided_mass_box_moves_b0_b1_kw_down_and_leaves_gravity():
    iv = plant_coefficient_intervals(NOMINAL, {"m": (1.0, 1.3)})
    for k in ("b0", "b1", "kw"):
        assert iv[k].hi == pytest.approx(CTRL[k], rel=1e-15)
        assert iv[k].lo == pytest.approx(CTRL[k] / 1.3, rel=1e-14)
    assert iv["g_over_l"].contains(Fraction(98, 3)) and iv["g_over_l"].hi < 32.67


def test_nominal_coefficients_are_the_float_formulas():
    assert nominal_coefficients(NOMINAL) == {**CTRL, "den": math.pi * 64 * 1.0 * 0.3**2}


def test_bad_boxes_are_rejected():
    with pytest.raises(ValueError, match="3 L0"):
        plant_coefficient_intervals(NOMINAL, {"b": (0.3, 0.6)})
    with pytest.raises(ValueError, match="positive"):
        plant_coefficient_intervals(NOMINAL, {"m": (0.0, 1.0)})
    with pytest.raises(KeyError):
        plant_coefficient_intervals(NOMINAL, {"mass": (0.9, 1.1)})
    with pytest.raises(KeyError):
        plant_coefficient_intervals({k: v for k, v in NOMINAL.items() if k != "g"})
    with pytest.raises(KeyError):
        lumped_disturbance_bound({"b0": (1.0, 2.0)}, CTRL, S1, U_MAX)


# ----------------------------------------------------------------------------------------------
# w̄ (§12)
# ----------------------------------------------------------------------------------------------

def exact_wbar_terms(ranges, theta, u, d=0.0, f=0.0) -> dict[str, Fraction]:
    box = exact_box(ranges)
    th, uu = Fraction(theta), Fraction(u)
    return {"b0_mismatch": max_abs_mismatch(box, "b0") * uu,
            "b1_mismatch": max_abs_mismatch(box, "b1") * th,
            "kw": box["kw"][1] * th * th * uu,
            "gravity": box["g_over_l"][1] * sin_bracket(theta)[1],
            "d": Fraction(d), "f": Fraction(f)}


@pytest.mark.parametrize("name", list(BOXES))
@pytest.mark.parametrize(("theta", "u", "d", "f"), [(S1, U_MAX, 0.0, 0.0),
                                                    (0.4, 350.0, 2.5, 0.75)])
def test_wbar_every_term_equals_the_formula(name, theta, u, d, f):
    box = plant_coefficient_ranges(NOMINAL, BOXES[name])
    w = lumped_disturbance_bound(box, CTRL, theta, u, d_max=d, f_max=f)
    ex = exact_wbar_terms(BOXES[name], theta, u, d, f)
    assert set(w.terms) == set(ex)
    for k, v in ex.items():
        assert_rigorous_and_tight(w.terms[k], v, abs_=1e-13)
    assert_rigorous_and_tight(w.total, sum(ex.values()), abs_=1e-13)


def test_wbar_reference_values():
    # docs/derivation.md §12: nominal 9.02290; m ∈ [0.9, 1.1]: 14.6267 = 5.53 + 0.0145 + 0.63
    # + 8.4548
    box = plant_coefficient_ranges(NOMINAL)
    assert lumped_disturbance_bound(box, CTRL, S1, U_MAX).total == pytest.approx(9.02290,
                                                                                 abs=5e-6)
    w = lumped_disturbance_bound(plant_coefficient_ranges(NOMINAL, {"m": (0.9, 1.1)}), CTRL, S1,
                                 U_MAX)
    assert w.total == pytest.approx(14.6267, abs=5e-5)
    assert w.terms["b0_mismatch"] == pytest.approx(5.53, abs=5e-3)
    assert w.terms["b1_mismatch"] == pytest.approx(0.0145, abs=5e-5)
    assert w.terms["kw"] == pytest.approx(0.63, abs=5e-3)
    assert w.terms["gravity"] == pytest.approx(8.4548, abs=5e-5)
    # one-sided m ∈ [1.0, 1.3]: |b0' − b0| peaks at m = 1.3, (1 − 1/1.3) b0 ū
    up = lumped_disturbance_bound(plant_coefficient_ranges(NOMINAL, {"m": (1.0, 1.3)}), CTRL, S1,
                                  U_MAX)
    assert up.terms["b0_mismatch"] == pytest.approx((1 - 1 / 1.3) * CTRL["b0"] * U_MAX,
                                                    rel=1e-13)
    assert up.terms["b0_mismatch"] > 11.0


def _coefficients_float(p: dict) -> dict:
    den = np.pi * p["N"] ** 2 * p["m"] * p["l"] ** 2
    return {"b0": p["R"] * p["k0"] * (3 * p["L0"] ** 2 - p["b"] ** 2) / (2 * den),
            "b1": 3 * p["R"] ** 2 * p["L0"] * p["p0"] / den,
            "kw": 3 * p["R"] ** 3 * p["k0"] / (2 * den), "g_over_l": p["g"] / p["l"]}


def _sample_box(rng, n: int, ranges: dict) -> dict:
    """n parameter vectors: uniform in the box, half of them at random vertices."""
    out = {}
    for k, v in NOMINAL.items():
        if k in ranges:
            lo, hi = ranges[k]
            x = rng.uniform(lo, hi, n)
            x[: n // 2] = np.where(rng.random(n // 2) < 0.5, lo, hi)
        else:
            x = np.full(n, float(v))
        out[k] = x
    return _coefficients_float(out)


def _pm(rng, n, bound, vertex_share=0.5):
    x = rng.uniform(-bound, bound, n)
    k = int(n * vertex_share)
    x[:k] = np.where(rng.random(k) < 0.5, -bound, bound)
    return x


@pytest.mark.parametrize("name", ["m-up", "m-down", "asym"])
def test_wbar_is_never_below_a_sampled_disturbance(name):
    rng = np.random.default_rng(11)
    box = plant_coefficient_ranges(NOMINAL, BOXES[name])
    wbar = lumped_disturbance_bound(box, CTRL, S1, U_MAX).total
    n = 100_000
    c = _sample_box(rng, n, BOXES[name])
    th, u = _pm(rng, n, S1), _pm(rng, n, U_MAX)
    w = ((c["b0"] - CTRL["b0"]) * u - (c["b1"] - CTRL["b1"]) * th + c["kw"] * th**2 * u
         - c["g_over_l"] * np.sin(th))
    assert np.max(np.abs(w)) <= wbar
    assert np.max(np.abs(w)) >= 0.6 * wbar  # not vacuous


def test_wbar_rejects_bad_arguments():
    box = plant_coefficient_ranges(NOMINAL)
    with pytest.raises(ValueError):
        lumped_disturbance_bound(box, CTRL, 1.6, U_MAX)  # θ̄ > π/2
    with pytest.raises(ValueError):
        lumped_disturbance_bound(box, CTRL, -0.1, U_MAX)
    with pytest.raises(ValueError):
        lumped_disturbance_bound(box, CTRL, S1, math.nan)
    with pytest.raises(ValueError):
        lumped_disturbance_bound(box, CTRL, S1, U_MAX, d_max=-1.0)


# ----------------------------------------------------------------------------------------------
# Δ̄d (§13)
# ----------------------------------------------------------------------------------------------

def exact_dd_terms(ranges, theta, omega, u, T, du=None, d_rate=0.0, f_lip=0.0):
    """docs/derivation.md §13: (max|b0'−b0| + max kw' θ̄²) Δū/T + 2 max kw' ū θ̄ θ̄'
    + (max b1' + b1 + max g/l̃') θ̄' + ḋ̄ + L_f θ̄', each term in rationals."""
    box = exact_box(ranges)
    th, om, uu, TT = (Fraction(x) for x in (theta, omega, u, T))
    du_ = 2 * uu if du is None else Fraction(du)
    return {
        "input_rate": (max_abs_mismatch(box, "b0") + box["kw"][1] * th * th) * du_ / TT,
        "kw_motion": 2 * box["kw"][1] * uu * th * om,
        "motion": (box["b1"][1] + abs(Fraction(CTRL["b1"])) + box["g_over_l"][1]) * om,
        "d_rate": Fraction(d_rate),
        "f_motion": Fraction(f_lip) * om,
    }


@pytest.mark.parametrize("name", list(BOXES))
@pytest.mark.parametrize(("theta", "omega", "du", "d_rate", "f_lip"), [
    (S1, S2, None, 0.0, 0.0),
    (S1, 90 * DEG, 200.0, 0.0, 0.0),
    (0.3, 1.1, 0.0, 3.5, 7.25),
])
def test_delta_d_every_term_equals_the_formula(name, theta, omega, du, d_rate, f_lip):
    box = plant_coefficient_ranges(NOMINAL, BOXES[name])
    r = disturbance_rate_bound(box, CTRL, theta, omega, U_MAX, T10, du_max=du,
                               d_rate_max=d_rate, f_lipschitz=f_lip)
    ex = exact_dd_terms(BOXES[name], theta, omega, U_MAX, T10, du, d_rate, f_lip)
    assert set(r.terms) == set(ex)
    for k, v in ex.items():
        assert_rigorous_and_tight(r.terms[k], v, abs_=1e-11)
    assert_rigorous_and_tight(r.total, sum(ex.values()), abs_=1e-11)
    assert r.extra["du_max"] == (2 * U_MAX if du is None else du)


def test_delta_d_reference_values():
    # docs/derivation.md §13: 113.63 with θ̄' = 0; 133.53 with θ̄' = 30°/s (input rate 113.63,
    # kw motion 2.27, motion 17.63); 173.32 with θ̄' = 90°/s; b0 ± 10 %: 1108.4 (θ̄' = 0)
    box = plant_coefficient_ranges(NOMINAL)
    assert disturbance_rate_bound(box, CTRL, S1, 0.0, U_MAX, T10).total == pytest.approx(
        113.63, abs=5e-3)
    r = disturbance_rate_bound(box, CTRL, S1, S2, U_MAX, T10)
    assert r.total == pytest.approx(133.53, abs=5e-3)
    assert r.terms["input_rate"] == pytest.approx(113.63, abs=5e-3)
    assert r.terms["kw_motion"] == pytest.approx(2.27, abs=5e-3)
    assert r.terms["motion"] == pytest.approx(17.63, abs=5e-3)
    assert disturbance_rate_bound(box, CTRL, S1, 90 * DEG, U_MAX, T10).total == pytest.approx(
        173.32, abs=5e-3)
    b10 = dict(box, b0=(0.9 * CTRL["b0"], 1.1 * CTRL["b0"]))
    # by hand: (0.1 b0 + kw θ̄²) 2ū/T = (0.00497359 + 0.00828932 · 0.0685389) · 2e5 = 1108.35
    assert disturbance_rate_bound(b10, CTRL, S1, 0.0, U_MAX, T10).total == pytest.approx(
        1108.35, abs=5e-3)


def _rk4_two_periods(c, th0, om0, u0, u1, T, sub):
    """θ, θ' at the three samples of two periods (u held per period), vectorised RK4."""
    h = T / sub

    def f(x, uu):
        return c["b0"] * uu - c["b1"] * x + c["kw"] * x * x * uu - c["g_over_l"] * np.sin(x)

    th, om = th0.copy(), om0.copy()
    s1, s2, inside = [th.copy()], [om.copy()], np.ones(len(th), bool)
    for uu in (u0, u1):
        for _ in range(sub):
            x1, v1 = om, f(th, uu)
            x2, v2 = om + 0.5 * h * v1, f(th + 0.5 * h * x1, uu)
            x3, v3 = om + 0.5 * h * v2, f(th + 0.5 * h * x2, uu)
            x4, v4 = om + h * v3, f(th + h * x3, uu)
            th = th + h / 6 * (x1 + 2 * x2 + 2 * x3 + x4)
            om = om + h / 6 * (v1 + 2 * v2 + 2 * v3 + v4)
            inside &= (np.abs(th) <= S1) & (np.abs(om) <= S2)
        s1.append(th.copy())
        s2.append(om.copy())
    return s1, s2, inside


@pytest.mark.parametrize("name", ["m-up", "m-down"])
def test_delta_d_is_never_below_a_simulated_one_on_one_sided_boxes(name):
    rng = np.random.default_rng(12)
    n, sub = 8000, 20
    c = _sample_box(rng, n, BOXES[name])
    th0 = _pm(rng, n, S1) * rng.uniform(0.9, 1.0, n)
    om0 = rng.uniform(-S2, S2, n)
    u0 = _pm(rng, n, U_MAX)
    u1 = -u0 * np.where(rng.random(n) < 0.7, 1.0, rng.uniform(-1, 1, n))
    s1, s2, inside = _rk4_two_periods(c, th0, om0, u0, u1, T10, sub)
    w0 = (s2[1] - s2[0]) / T10 + CTRL["b1"] * s1[0] - CTRL["b0"] * u0
    w1 = (s2[2] - s2[1]) / T10 + CTRL["b1"] * s1[1] - CTRL["b0"] * u1
    dd = np.abs((w1 - w0) / T10)[inside]
    assert len(dd) > 500
    bound = disturbance_rate_bound(plant_coefficient_ranges(NOMINAL, BOXES[name]), CTRL, S1, S2,
                                   U_MAX, T10).total
    assert dd.max() <= bound
    assert dd.max() >= 0.5 * bound  # the one-sided b0 mismatch dominates both


# ----------------------------------------------------------------------------------------------
# η̄1 (§14)
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(BOXES))
@pytest.mark.parametrize("w_plant", [None, 10.0])
def test_eta1_every_term_equals_the_formula(name, w_plant):
    box = plant_coefficient_ranges(NOMINAL, BOXES[name])
    d, f = (0.5, 0.25) if w_plant is None else (0.0, 0.0)
    r = sampled_residual_bound(box, S1, U_MAX, T10, d_max=d, f_max=f, w_plant_max=w_plant)
    ex = exact_box(BOXES[name])
    th, u = Fraction(S1), Fraction(U_MAX)
    terms = {"b0": ex["b0"][1] * u, "b1": ex["b1"][1] * th}
    if w_plant is None:
        terms.update(kw=ex["kw"][1] * th * th * u,
                     gravity=ex["g_over_l"][1] * sin_bracket(S1)[1], d=Fraction(d),
                     f=Fraction(f))
    else:
        terms["w_plant"] = Fraction(w_plant)
    assert set(r.terms) == set(terms)
    for k, v in terms.items():
        assert_rigorous_and_tight(r.terms[k], v, abs_=1e-13)
    acc = sum(terms.values())
    assert_rigorous_and_tight(r.extra["theta_ddot_max"], acc, abs_=1e-13)
    assert_rigorous_and_tight(r.total, Fraction(T10) / 2 * acc, abs_=1e-15)


def test_eta1_reference_values():
    # docs/derivation.md §14: θ̈̄ = 58.89 with the derived w̄_plant, 59.87 with the given w̄d = 10
    box = plant_coefficient_ranges(NOMINAL)
    assert sampled_residual_bound(box, S1, U_MAX, T10).extra["theta_ddot_max"] == pytest.approx(
        58.889, abs=1e-3)
    assert sampled_residual_bound(box, S1, U_MAX, T10, w_plant_max=10.0).extra[
        "theta_ddot_max"] == pytest.approx(59.87, abs=5e-3)
    with pytest.raises(ValueError):
        sampled_residual_bound(box, 1.6, U_MAX, T10)


# ----------------------------------------------------------------------------------------------
# the plant box θ̄, θ̄' (§11) and the inter-sample bounds
# ----------------------------------------------------------------------------------------------

def test_envelope_box_sums_round_upward_and_compare_with_the_declared_box():
    v, r, e = (0.1, 0.7), (0.2, 0.3), (0.3, 0.11, 5.0)
    b = envelope_box(v, r, e)
    exact_th = Fraction(0.1) + Fraction(0.2) + Fraction(0.3)
    exact_om = Fraction(0.7) + Fraction(0.3) + Fraction(0.11)
    assert Fraction(b.theta_max) >= exact_th and Fraction(b.omega_max) >= exact_om
    assert b.theta_max <= math.nextafter(float(exact_th), 1.0) + 0.0
    assert (b.s1_max, b.angle_proved, b.proved, b.status) == (None, None, None, "given")
    # the declared box equal to the sum: proved (the 1e-12 slack absorbs degree conversions)
    eq = envelope_box(v, r, e, (float(exact_th), float(exact_om)))
    assert eq.angle_proved is True and eq.rate_proved is True and eq.status == "proved"
    # a declared box 1e-9 below the sum: not proved, per half
    lo_th, lo_om = float(exact_th) * (1 - 1e-9), float(exact_om) * (1 - 1e-9)
    a = envelope_box(v, r, e, (lo_th, float(exact_om)))
    assert (a.angle_proved, a.rate_proved, a.proved, a.status) == (
        False, True, False, "rate proved, angle given")
    o = envelope_box(v, r, e, (float(exact_th), lo_om))
    assert (o.angle_proved, o.rate_proved, o.status) == (True, False, "angle proved, rate given")
    n = envelope_box(v, r, e, (lo_th, lo_om))
    assert (n.proved, n.status) == (False, "given")


def _acc_bound(box, theta, u, extra=0.0):
    """θ̈̄(Θ) = max b0' ū + max b1' Θ + max kw' Θ² ū + max g/l̃' sin Θ + d̄ + f̄ (floats)."""
    hi = {k: float(box[k][1]) for k in box}
    return (hi["b0"] * u + hi["b1"] * theta + hi["kw"] * theta**2 * u
            + hi["g_over_l"] * math.sin(theta) + extra)


def _jerk_bound(box, theta, omega, u, d_rate=0.0, f_lip=0.0):
    """(max b1' + 2 max kw' Θ ū + max g/l̃' + L_f) Ω + ḋ̄ (floats)."""
    hi = {k: float(box[k][1]) for k in box}
    return (hi["b1"] + 2 * hi["kw"] * theta * u + hi["g_over_l"] + f_lip) * omega + d_rate


@pytest.mark.parametrize("name", ["point", "m-up", "l-up", "asym"])
def test_intersample_box_equals_its_formulas(name):
    ex = exact_box(BOXES[name])
    box = plant_coefficient_ranges(NOMINAL, BOXES[name])
    ib = intersample_box(S1, S2, box, U_MAX, T10, d_max=0.5, f_max=0.25, d_rate_max=2.0,
                         f_lipschitz=3.0)
    T = T10
    # coarse: Θ strictly inside the map, and close to its least fixed point
    Th = ib.coarse_theta_max
    assert S1 + T * S2 + T * T / 2 * _acc_bound(ex, Th, U_MAX, 0.75) < Th
    fix = S1 + T * S2
    for _ in range(200):
        fix = S1 + T * S2 + T * T / 2 * _acc_bound(ex, fix, U_MAX, 0.75)
    assert Th == pytest.approx(fix, rel=1e-9) and Th >= fix
    assert ib.coarse_omega_max == pytest.approx(S2 + T * _acc_bound(ex, Th, U_MAX, 0.75),
                                                rel=1e-13)
    # refinement: three passes of the interpolation bounds
    th, om = Th, ib.coarse_omega_max
    acc = _acc_bound(ex, th, U_MAX, 0.75)
    jerk = _jerk_bound(ex, th, om, U_MAX, 2.0, 3.0)
    for _ in range(3):
        th = min(th, S1 + T * T / 8 * acc)
        acc = min(acc, _acc_bound(ex, th, U_MAX, 0.75))
        jerk = min(jerk, _jerk_bound(ex, th, om, U_MAX, 2.0, 3.0))
        om = min(om, S2 + T * T / 8 * jerk)
    for got, want in ((ib.theta_max, th), (ib.omega_max, om), (ib.theta_ddot_max, acc),
                      (ib.jerk_max, jerk)):
        assert got == pytest.approx(want, rel=1e-13)
    assert ib.theta_max < ib.coarse_theta_max and ib.omega_max < ib.coarse_omega_max


@pytest.mark.parametrize("name", ["point", "m-up", "m-down"])
def test_intersample_jerk_is_never_below_a_sampled_third_derivative(name):
    """θ''' = (−b1' + 2 kw' θ u − (g/l̃') cos θ) θ' with u held: sampled over the box."""
    rng = np.random.default_rng(13)
    box = plant_coefficient_ranges(NOMINAL, BOXES[name])
    ib = intersample_box(S1, S2, box, U_MAX, T10)
    n = 100_000
    c = _sample_box(rng, n, BOXES[name])
    th, u = _pm(rng, n, ib.theta_max), _pm(rng, n, U_MAX)
    om = _pm(rng, n, ib.omega_max, 0.9)
    jerk = np.abs((-c["b1"] + 2 * c["kw"] * th * u - c["g_over_l"] * np.cos(th)) * om)
    assert jerk.max() <= ib.jerk_max
    assert jerk.max() >= 0.9 * ib.jerk_max
    acc = np.abs(c["b0"] * u - c["b1"] * th + c["kw"] * th**2 * u - c["g_over_l"] * np.sin(th))
    assert acc.max() <= ib.theta_ddot_max


def test_intersample_without_rate_bounds_keeps_the_coarse_rate():
    box = plant_coefficient_ranges(NOMINAL)
    ib = intersample_box(S1, S2, box, U_MAX, T10, d_max=1.0)
    assert ib.jerk_max == math.inf and ib.omega_max == ib.coarse_omega_max
    assert ib.theta_max < ib.coarse_theta_max
    coarse = intersample_box(S1, S2, box, U_MAX, T10, refinements=0)
    assert (coarse.theta_max, coarse.omega_max) == (coarse.coarse_theta_max,
                                                    coarse.coarse_omega_max)
    with pytest.raises(ValueError):
        intersample_box(1.5, S2, box, U_MAX, 0.2)  # the period is too long for the box


def test_hand_made_interval_boxes_are_accepted():
    box = {k: Interval(0.9 * v, 1.1 * v) for k, v in CTRL.items()}
    as_tuples = {k: (v.lo, v.hi) for k, v in box.items()}
    assert (lumped_disturbance_bound(box, CTRL, S1, U_MAX).total
            == lumped_disturbance_bound(as_tuples, CTRL, S1, U_MAX).total)
