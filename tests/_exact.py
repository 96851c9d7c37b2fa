"""Exact-arithmetic oracles shared by the rigorous-bound tests (intervals, disturbance bounds).

Nothing here calls the code under test: the directed roundings of a rational are found by
comparing neighbouring doubles with it, the sine by its Taylor series in rationals, π by a
50-digit decimal bracket.
"""

from __future__ import annotations

import math
from fractions import Fraction

__all__ = ["PI_HI", "PI_LO", "above", "below", "sin_bracket"]

# π to 50 decimals, and the next decimal up: PI_LO < π < PI_HI
PI_LO = Fraction("3.14159265358979323846264338327950288419716939937510")
PI_HI = PI_LO + Fraction(1, 10**50)


def below(q: Fraction) -> float:
    """The largest double <= q (neighbour comparison)."""
    f = float(q)
    if Fraction(f) > q:
        f = math.nextafter(f, -math.inf)
    assert Fraction(f) <= q < Fraction(math.nextafter(f, math.inf))
    return f


def above(q: Fraction) -> float:
    """The smallest double >= q."""
    f = float(q)
    if Fraction(f) < q:
        f = math.nextafter(f, math.inf)
    assert Fraction(math.nextafter(f, -math.inf)) < q <= Fraction(f)
    return f


def sin_bracket(x: float) -> tuple[Fraction, Fraction]:
    """Rationals lo <= sin x <= hi for a double |x| <= π/2.

    A Taylor sum S and S + t, t the first omitted term: the series alternates with decreasing
    terms for |x| <= π/2, so sin x lies between the two. Stopped once |t| < 2^-200 |x|.
    """
    q = Fraction(x)
    s, t, k = Fraction(0), q, 0
    while t != 0 and abs(t) >= abs(q) / 2**200:
        s += t
        t = -t * q * q / ((2 * k + 2) * (2 * k + 3))
        k += 1
    return min(s, s + t), max(s, s + t)
