"""Outward-rounded interval arithmetic (pamcert.intervals) against exact rationals.

Every oracle here is exact: the operands are doubles, so their sum, product and quotient are
rationals that :class:`fractions.Fraction` computes without error, and the tightest double
enclosure of a rational is found in this file by comparing neighbouring doubles with the
rational (``tests/_exact.py``, not the module's own ``round_down``/``round_up``). The claim
checked is the module's: inside the safe exponent range every endpoint *is* the directed
rounding of the exact result (so a flipped rounding direction, a missing outward step or a
step too many is an error of one ulp and is seen); outside it the enclosure holds and is at
most one further ulp wide. The sine is compared with its Taylor series summed in rationals
with an explicit remainder bound.
"""

from __future__ import annotations

import math
import operator
from fractions import Fraction

import pytest
from _exact import PI_LO, above, below, sin_bracket
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.intervals import PI, Interval, round_down, round_up

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True)

# doubles in the range where the module promises exact directed rounding: operands and
# results inside 2^±400 (operands within 2^±190 keep products and quotients there)
_MODERATE = st.one_of(
    st.floats(min_value=2.0**-190, max_value=2.0**190),
    st.floats(min_value=-(2.0**190), max_value=-(2.0**-190)),
)
_ANY = st.floats(allow_nan=False, allow_infinity=False, min_value=-(2.0**1000),
                 max_value=2.0**1000)


def _assert_tight(iv: Interval, lo: Fraction, hi: Fraction) -> None:
    """iv is exactly [largest double <= lo, smallest double >= hi]."""
    assert iv.lo == below(lo), (iv, float(lo))
    assert iv.hi == above(hi), (iv, float(hi))


def _assert_encloses_within_one_extra_ulp(iv: Interval, lo: Fraction, hi: Fraction) -> None:
    assert Fraction(iv.lo) <= lo and hi <= Fraction(iv.hi)
    assert iv.lo >= math.nextafter(below(lo), -math.inf)
    assert iv.hi <= math.nextafter(above(hi), math.inf)


_OPS = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv}


# ----------------------------------------------------------------------------------------------
# point operands: each endpoint is the directed rounding of the exact result
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("op", list(_OPS))
@SETTINGS
@given(x=_MODERATE, y=_MODERATE)
def test_point_operation_is_the_directed_rounding_of_the_exact_result(op, x, y):
    exact = _OPS[op](Fraction(x), Fraction(y))
    r = _OPS[op](Interval.point(x), Interval.point(y))
    _assert_tight(r, exact, exact)
    # a point stays a point exactly when the operation is exact
    assert (r.lo == r.hi) == (Fraction(r.lo) == exact)


@pytest.mark.parametrize("op", list(_OPS))
@SETTINGS
@given(x=_ANY, y=_ANY)
def test_point_operation_encloses_over_the_whole_range(op, x, y):
    if op == "/" and y == 0.0:
        return
    exact = _OPS[op](Fraction(x), Fraction(y))
    if abs(exact) > Fraction(2.0**1020):  # the double result would overflow
        return
    r = _OPS[op](Interval.point(x), Interval.point(y))
    _assert_encloses_within_one_extra_ulp(r, exact, exact)


@pytest.mark.parametrize(("x", "y"), [
    (1e-300, 3.3e-300), (1e300, 1.7), (1e-300, 7.1), (2.0**-1074, 0.75), (5e-324, 3.0),
    (2.0**-1000, 2.0**-60), (1.5 * 2.0**1000, 1.25 * 2.0**-3), (-7e-310, 1e-10),
])
def test_extreme_exponents_still_enclose_within_an_ulp(x, y):
    for op in ("+", "-", "*", "/"):
        exact = _OPS[op](Fraction(x), Fraction(y))
        r = _OPS[op](Interval.point(x), Interval.point(y))
        _assert_encloses_within_one_extra_ulp(r, exact, exact)


@pytest.mark.parametrize(("expr", "value"), [
    (lambda: Interval.point(2.0) * 1000.0, 2000.0),
    (lambda: Interval.point(0.5) + 0.25, 0.75),
    (lambda: Interval.point(1.0) / 4.0, 0.25),
    (lambda: Interval.point(3.0) - 3.0, 0.0),
    (lambda: Interval.point(-6.0) / -1.5, 4.0),
    (lambda: Interval.point(-1.5).sqr(), 2.25),
    (lambda: Interval.point(2.0) ** 10, 1024.0),
    (lambda: 2 * Interval.point(0.125), 0.25),
    (lambda: 1 - Interval.point(0.25), 0.75),
    (lambda: 3 / Interval.point(4.0), 0.75),
    (lambda: Interval.point(2.0**-1074) * 0.0, 0.0),
])
def test_exact_results_stay_points(expr, value):
    assert expr() == Interval(value, value)


# ----------------------------------------------------------------------------------------------
# interval operands (mixed signs): the exact range, rounded outward and nothing more
# ----------------------------------------------------------------------------------------------

def _interval(a: float, b: float) -> Interval:
    return Interval(min(a, b), max(a, b))


@pytest.mark.parametrize("op", ["+", "-", "*"])
@SETTINGS
@given(a=_MODERATE, b=_MODERATE, c=_MODERATE, d=_MODERATE)
def test_interval_operation_is_the_rounded_exact_range(op, a, b, c, d):
    X, Y = _interval(a, b), _interval(c, d)
    vals = [_OPS[op](Fraction(x), Fraction(y)) for x in (X.lo, X.hi) for y in (Y.lo, Y.hi)]
    _assert_tight(_OPS[op](X, Y), min(vals), max(vals))


@SETTINGS
@given(a=_MODERATE, b=_MODERATE, c=_MODERATE, d=_MODERATE)
def test_interval_division_is_the_rounded_exact_range(a, b, c, d):
    X = _interval(a, b)
    if (c > 0) != (d > 0):
        d = -d  # a divisor interval of one sign (not containing 0)
    Y = _interval(c, d)
    vals = [Fraction(x) / Fraction(y) for x in (X.lo, X.hi) for y in (Y.lo, Y.hi)]
    _assert_tight(X / Y, min(vals), max(vals))


@pytest.mark.parametrize(("X", "Y", "lo", "hi"), [
    # every sign pattern of the product's endpoints (the four-product rule, not the fast path)
    ((-1.0, 2.0), (3.0, 4.0), -4, 8),
    ((-2.0, -1.0), (3.0, 4.0), -8, -3),
    ((-2.0, -1.0), (-4.0, -3.0), 3, 8),
    ((-2.0, 3.0), (-5.0, 7.0), -15, 21),
    ((1.0, 2.0), (-4.0, 3.0), -8, 6),
    ((0.0, 2.0), (-4.0, -3.0), -8, 0),
])
def test_products_of_one_sided_and_mixed_intervals(X, Y, lo, hi):
    assert Interval(*X) * Interval(*Y) == Interval(lo, hi)
    assert Interval(*Y) * Interval(*X) == Interval(lo, hi)


@pytest.mark.parametrize(("X", "Y", "lo", "hi"), [
    ((-1.0, 2.0), (4.0, 8.0), Fraction(-1, 4), Fraction(1, 2)),
    ((1.0, 2.0), (-8.0, -4.0), Fraction(-1, 2), Fraction(-1, 8)),
    ((-2.0, -1.0), (-8.0, -4.0), Fraction(1, 8), Fraction(1, 2)),
    ((-3.0, 1.0), (3.0, 10.0), -1, Fraction(1, 3)),
])
def test_quotients_of_one_sided_and_mixed_intervals(X, Y, lo, hi):
    _assert_tight(Interval(*X) / Interval(*Y), Fraction(lo), Fraction(hi))


@SETTINGS
@given(a=_MODERATE, b=_MODERATE)
def test_square_respects_the_dependency_and_rounds_outward(a, b):
    X = _interval(a, b)
    lo, hi = Fraction(X.lo), Fraction(X.hi)
    top = max(lo * lo, hi * hi)
    bottom = Fraction(0) if lo <= 0 <= hi else min(lo * lo, hi * hi)
    _assert_tight(X.sqr(), bottom, top)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 5, 7])
@SETTINGS
@given(x=st.floats(min_value=-1e20, max_value=1e20).filter(lambda v: v == 0 or abs(v) > 1e-20))
def test_integer_power_of_a_point_encloses_within_a_few_ulps(n, x):
    exact = Fraction(x) ** n
    r = Interval.point(x) ** n
    assert r.contains(exact)
    # n − 1 roundings, each at most one ulp of an intermediate of the result's size: ≤ 2n ulp
    # relative to |x^n| (exact powers of two stay points)
    assert Fraction(r.hi) - Fraction(r.lo) <= 2 * n * Fraction(math.ulp(float(exact)))


def test_power_range_of_a_sign_changing_interval():
    assert Interval(-3.0, 2.0) ** 2 == Interval(0.0, 9.0)
    assert Interval(-3.0, 2.0) ** 4 == Interval(0.0, 81.0)
    cube = Interval(-3.0, 2.0) ** 3
    assert cube.contains(Fraction(-27)) and cube.contains(Fraction(8))  # an enclosure
    with pytest.raises(ValueError):
        Interval(1.0, 2.0) ** -1
    with pytest.raises(ValueError):
        Interval(1.0, 2.0) ** 1.5


# ----------------------------------------------------------------------------------------------
# constructors, queries
# ----------------------------------------------------------------------------------------------

@SETTINGS
@given(num=st.integers(min_value=-(10**30), max_value=10**30),
       den=st.integers(min_value=1, max_value=10**30))
def test_from_rational_is_the_tightest_enclosure(num, den):
    q = Fraction(num, den)
    iv = Interval.from_rational(q)
    _assert_tight(iv, q, q)
    assert (iv.lo == iv.hi) == (Fraction(iv.lo) == q)
    assert round_down(q) == below(q) and round_up(q) == above(q)


@pytest.mark.parametrize("text", ["0.1", "0.3", "-2.675", "1e-5", "9.8", "1000", "0.5",
                                  "123456789.123456789"])
def test_from_decimal_and_int_operands(text):
    q = Fraction(text)
    iv = Interval.from_decimal(text)
    _assert_tight(iv, q, q)
    # ints and Fractions as operands are enclosed exactly, not rounded to nearest first
    third = Interval.point(1.0) * Fraction(1, 3)
    _assert_tight(third, Fraction(1, 3), Fraction(1, 3))
    big = Interval.point(1.0) * (2**60 + 1)  # not a double: enclosed, not rounded
    assert big.contains(Fraction(2**60 + 1)) and big.lo < big.hi


def test_pi_is_bracketed_by_adjacent_doubles():
    assert Fraction(PI.lo) < PI_LO and PI_LO + Fraction(1, 10**50) < Fraction(PI.hi)
    assert math.nextafter(PI.lo, 4.0) == PI.hi


def test_queries_neg_abs_mag_mig_width_contains():
    X = Interval(-3.0, 2.0)
    assert -X == Interval(-2.0, 3.0)
    assert X.mag() == 3.0 and X.mig() == 0.0
    assert Interval(2.0, 5.0).mig() == 2.0 and Interval(-5.0, -2.0).mig() == 2.0
    assert Interval(-5.0, -2.0).mag() == 5.0
    assert Interval(-5.0, -2.0).abs() == Interval(2.0, 5.0)
    assert X.abs() == Interval(0.0, 3.0)
    assert X.width == 5.0
    w = Interval(0.1, 0.7).width  # rounded up: never below the exact width
    assert Fraction(w) >= Fraction(0.7) - Fraction(0.1)
    assert w == above(Fraction(0.7) - Fraction(0.1))
    assert X.contains(Fraction(-3)) and X.contains(2.0) and not X.contains(Fraction(201, 100))
    assert X.contains(Interval(-1.0, 2.0)) and not X.contains(Interval(-1.0, 2.5))
    assert X.as_tuple() == (-3.0, 2.0)


def test_invalid_intervals_and_division_by_zero():
    with pytest.raises(ValueError):
        Interval(1.0, 0.0)
    with pytest.raises(ValueError):
        Interval(0.0, math.inf)
    with pytest.raises(ValueError):
        Interval(math.nan, 1.0)
    for zero_inside in (Interval(-1.0, 2.0), Interval(0.0, 2.0), Interval(-2.0, 0.0)):
        with pytest.raises(ZeroDivisionError):
            Interval(1.0, 2.0) / zero_inside
    with pytest.raises(AttributeError):
        Interval(1.0, 2.0).lo = 0.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        Interval(1.0, 2.0) + "1"  # type: ignore[operator]


# ----------------------------------------------------------------------------------------------
# sine, against its Taylor series in exact rationals
# ----------------------------------------------------------------------------------------------

_SIN_POINTS = st.one_of(
    st.floats(min_value=-math.pi / 2, max_value=math.pi / 2),
    st.floats(min_value=-(2.0**-25), max_value=2.0**-25),
)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(x=_SIN_POINTS)
def test_sine_is_the_directed_rounding_of_the_exact_sine(x):
    lo_q, hi_q = sin_bracket(x)
    s = Interval.point(x).sin()
    assert Fraction(s.lo) <= lo_q and hi_q <= Fraction(s.hi)  # encloses
    if below(lo_q) == below(hi_q):  # sin x is not within 1e-70 of a double: tight
        assert s.lo == below(lo_q) or (x == 0.0 and s.lo == 0.0)
        assert s.hi == above(hi_q) or (x == 0.0 and s.hi == 0.0)


@pytest.mark.parametrize("x", [0.0, 5e-324, 1e-300, 2.0**-31, 2.0**-30, 1e-8, 0.2617993877991494,
                               0.5, 1.0, 1.5, math.pi / 2, -0.7, -math.pi / 2])
def test_sine_at_chosen_points(x):
    lo_q, hi_q = sin_bracket(x)
    s = Interval.point(x).sin()
    assert Fraction(s.lo) <= lo_q and hi_q <= Fraction(s.hi)
    assert -1.0 <= s.lo <= s.hi <= 1.0
    if x != 0.0:
        assert math.nextafter(s.lo, math.inf) == s.hi  # sin x is never a double for x ≠ 0


def test_sine_of_an_interval_is_monotone_range_and_checks_its_domain():
    a, b = -0.4, 1.2
    s = Interval(a, b).sin()
    assert s.lo == Interval.point(a).sin().lo and s.hi == Interval.point(b).sin().hi
    with pytest.raises(ValueError):
        Interval(0.0, 2.0).sin()
    with pytest.raises(ValueError):
        Interval(-1.6, 0.0).sin()



@pytest.mark.parametrize("bits", [54, 56, 58])
def test_sine_error_budget_is_sound_at_low_fixed_point_precision(bits, monkeypatch):
    """At the module's 160 bits the budget is far below an ulp, so no double test could see
    it missing; at 54–58 bits it is a few ulps and must still enclose (x ∈ [0.5, 1.5], where the
    fixed-point conversion of x stays exact at these precisions)."""
    import pamcert.intervals as mod

    monkeypatch.setattr(mod, "_SIN_BITS", bits)
    for k in range(200):
        x = 0.5 + k / 200
        lo_q, hi_q = sin_bracket(x)
        s = Interval.point(x).sin()
        assert Fraction(s.lo) <= lo_q and hi_q <= Fraction(s.hi), x
        assert s.hi - s.lo <= 2.0**-40  # still an enclosure of sin, not of [−1, 1]
