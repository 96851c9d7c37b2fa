"""Outward-rounded interval arithmetic for the rigorous bounds of the assumption ledger.

:class:`Interval` encloses the exact real result of +, −, ×, ÷, squares, integer powers and
sin of its operands; :data:`PI` encloses π. docs/derivation.md §12 uses it for w̄ over a box of
plant parameters, §13 for Δ̄d and §14 for η̄1 (:mod:`pamcert.plant`,
:mod:`pamcert.certificate.disturbance_bounds`).

Why a home-made interval type
---------------------------
*Correctness.* Every operation here is one IEEE-754 double operation in the default
round-to-nearest mode, whose exact result lies within half an ulp of the computed one; stepping
the computed endpoint outward with :func:`math.nextafter` therefore encloses the exact result.
The step is taken only when needed: the exact rounding error of +, × and ÷ is computed with
error-free transformations (Knuth's TwoSum, Dekker's TwoProduct), and its sign says whether the
rounded value already is the directed-rounded one. This emulates round-down/round-up exactly
(exact operations such as 2·1000 stay points) without touching the FPU rounding mode, which
Python does not expose; outside a safe exponent range (2^±400, where the splitting could
overflow or the error term underflow) both ends are simply stepped outward. The only transcendental
functions, sin and π, are not taken from the platform's libm (whose accuracy is not
guaranteed by C or Python): sin is an alternating Taylor series in 160-bit integer fixed point
with an explicit error budget, rounded outward once, and π is bracketed by two adjacent doubles
(checked in the tests against 50 decimal digits). Every expression of §1 uses each parameter
once, so interval evaluation gives the exact range (up to the outward rounding); no vertex
enumeration or monotonicity argument is needed. A general-purpose interval package would do
the same job, but the whole task needs four arithmetic operations, squares and one sine, and
one dependency less is one version drift less; one interval multiply-add costs ~6 µs here, a
rigorous sine ~55 µs, a whole coefficient box + w̄ + Δ̄d ~0.35 ms (irrelevant for one
certificate; the sweeps of §16 evaluate these bounds per grid point).

*Tests.* ``tests/test_intervals.py`` compares every operation with exact
:class:`fractions.Fraction` arithmetic: inside the safe exponent range each endpoint must be
the directed rounding of the exact result (equal to the neighbouring double, not merely on the
right side), outside it the enclosure must hold within one further ulp; the sine is compared
with its Taylor series summed in rationals with a remainder bound.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

__all__ = ["PI", "Interval", "round_down", "round_up"]

_INF = math.inf


# ----------------------------------------------------------------------------------------------
# 1. Outward-rounded intervals
# ----------------------------------------------------------------------------------------------

def _down(x: float) -> float:
    return math.nextafter(x, -_INF)


def _up(x: float) -> float:
    return math.nextafter(x, _INF)


# Directed rounding emulated with error-free transformations: the rounded-to-nearest result r
# and the sign of the exact error (exact − r) decide whether r itself is the bound or its
# neighbour. Exact operations (2·1000, 0.5 + 0.25) therefore stay points. Outside the safe
# exponent range (possible overflow in the splitting, or underflow of the error term) both
# sides are widened by one ulp instead, which is always outward.
_SAFE_HI = 2.0**400
_SAFE_LO = 2.0**-400
_SPLIT = 134217729.0  # 2^27 + 1 (Veltkamp)


def _safe(a: float, b: float, c: float) -> bool:
    return (_SAFE_LO <= abs(a) <= _SAFE_HI and _SAFE_LO <= abs(b) <= _SAFE_HI
            and _SAFE_LO <= abs(c) <= _SAFE_HI)


def _two_sum_err(a: float, b: float, s: float) -> float:
    """e with a + b = s + e exactly (Knuth's TwoSum; s = fl(a + b))."""
    bb = s - a
    return (a - (s - bb)) + (b - bb)


def _split(a: float) -> tuple[float, float]:
    c = _SPLIT * a
    hi = c - (c - a)
    return hi, a - hi


def _two_prod_err(a: float, b: float, p: float) -> float:
    """e with a·b = p + e exactly (Dekker's TwoProduct; p = fl(a·b))."""
    ah, al = _split(a)
    bh, bl = _split(b)
    return ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _directed(r: float, err_sign: float, up: bool) -> float:
    if err_sign == 0.0:
        return r
    if up:
        return _up(r) if err_sign > 0 else r
    return _down(r) if err_sign < 0 else r


def _add_dir(a: float, b: float, up: bool) -> float:
    s = a + b
    if not (math.isfinite(s) and abs(a) <= 2.0**1000 and abs(b) <= 2.0**1000):
        return _up(s) if up else _down(s)
    return _directed(s, _two_sum_err(a, b, s), up)


def _mul_dir(a: float, b: float, up: bool) -> float:
    p = a * b
    if a == 0.0 or b == 0.0:
        return 0.0
    if not _safe(a, b, p):
        return _up(p) if up else _down(p)
    return _directed(p, _two_prod_err(a, b, p), up)


def _div_dir(a: float, b: float, up: bool) -> float:
    q = a / b
    if a == 0.0:
        return 0.0
    if not _safe(a, b, q):
        return _up(q) if up else _down(q)
    # a/b − q = r/b with r = a − q·b = (a − p) − e, q·b = p + e exactly; a − p is exact
    # (Sterbenz) and the rounded difference keeps the sign of the exact one.
    pq = q * b
    r = (a - pq) - _two_prod_err(q, b, pq)
    return _directed(q, r if b > 0 else -r, up)


def _round_down(q: Fraction) -> float:
    """Largest double ≤ q (exact rational in, exact comparison)."""
    f = float(q)  # int/int true division: correctly rounded, but re-checked below anyway
    while Fraction(f) > q:
        f = _down(f)
    return f


def _round_up(q: Fraction) -> float:
    """Smallest double ≥ q."""
    f = float(q)
    while Fraction(f) < q:
        f = _up(f)
    return f


def _as_interval(x: Interval | float | int | Fraction) -> Interval:
    if isinstance(x, Interval):
        return x
    if isinstance(x, float):
        return Interval(x, x)
    if isinstance(x, (int, Fraction)) and not isinstance(x, bool):
        return Interval.from_rational(Fraction(x))
    if isinstance(x, np.floating):
        return Interval(float(x), float(x))
    if isinstance(x, np.integer):
        return Interval.from_rational(Fraction(int(x)))
    raise TypeError(f"cannot make an Interval from {type(x).__name__}")


_F = float
_isfinite = math.isfinite
_nextafter = math.nextafter


class Interval:
    """A closed interval [lo, hi] of reals with double endpoints and outward rounding.

    Arithmetic (+, −, ×, ÷, integer powers, :meth:`sin`) returns an interval that contains
    every exact result for operands in the operand intervals. Plain floats are exact points
    (the double *is* the value); ``int`` and :class:`~fractions.Fraction` operands are
    enclosed exactly with :meth:`from_rational`; use :meth:`from_decimal` for decimal strings
    such as ``"0.1"`` whose value is not a double. Instances are immutable and hashable.

    Parameters
    ----------
    lo, hi : float
        Finite endpoints, ``lo <= hi``.

    Examples
    --------
    >>> x = Interval.from_decimal("0.1")
    >>> x.lo < 0.1 <= x.hi or x.lo <= 0.1 < x.hi
    True
    >>> (x * 3).contains(Fraction(3, 10))
    True
    >>> Interval(-1.0, 2.0).sqr()        # exact products stay exact (directed rounding)
    Interval(lo=0.0, hi=4.0)
    >>> Interval.point(1.0) / 3.0        # inexact: one ulp wide
    Interval(lo=0.3333333333333333, hi=0.33333333333333337)
    """

    __slots__ = ("lo", "hi")
    lo: float
    hi: float

    def __init__(self, lo: float, hi: float) -> None:
        lo, hi = _F(lo), _F(hi)
        if not (_isfinite(lo) and _isfinite(hi)):
            raise ValueError(f"interval endpoints must be finite, got [{lo}, {hi}]")
        if lo > hi:
            raise ValueError(f"empty interval [{lo}, {hi}]")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("Interval is immutable")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Interval):
            return NotImplemented
        return self.lo == other.lo and self.hi == other.hi

    def __hash__(self) -> int:
        return hash((self.lo, self.hi))

    def __reduce__(self):  # pickling (e.g. for a distributed sweep)
        return (Interval, (self.lo, self.hi))

    # -- constructors --------------------------------------------------------------------------
    @classmethod
    def point(cls, x: float) -> Interval:
        """The degenerate interval [x, x] of a double."""
        return cls(x, x)

    @classmethod
    def from_rational(cls, q: Fraction) -> Interval:
        """The tightest double interval containing the rational q."""
        q = Fraction(q)
        return cls(_round_down(q), _round_up(q))

    @classmethod
    def from_decimal(cls, s: str) -> Interval:
        """The tightest double interval containing the decimal number written in ``s``."""
        return cls.from_rational(Fraction(s))

    # -- queries -------------------------------------------------------------------------------
    def contains(self, x: float | Fraction | Interval) -> bool:
        """Whether x (a number, compared exactly, or an interval) lies in the interval."""
        if isinstance(x, Interval):
            return self.lo <= x.lo and x.hi <= self.hi
        q = Fraction(x)
        return Fraction(self.lo) <= q <= Fraction(self.hi)

    def mag(self) -> float:
        """max |x| over the interval (exact: no rounding involved)."""
        return max(abs(self.lo), abs(self.hi))

    def mig(self) -> float:
        """min |x| over the interval."""
        return 0.0 if self.lo <= 0.0 <= self.hi else min(abs(self.lo), abs(self.hi))

    def abs(self) -> Interval:
        """{|x|}."""
        return Interval(self.mig(), self.mag())

    @property
    def width(self) -> float:
        """hi − lo (rounded up)."""
        return _add_dir(self.hi, -self.lo, True)

    def as_tuple(self) -> tuple[float, float]:
        """(lo, hi)."""
        return (self.lo, self.hi)

    # -- arithmetic ----------------------------------------------------------------------------
    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __add__(self, other: Interval | float) -> Interval:
        o = other if isinstance(other, Interval) else _as_interval(other)
        return Interval(_add_dir(self.lo, o.lo, False), _add_dir(self.hi, o.hi, True))

    __radd__ = __add__

    def __sub__(self, other: Interval | float) -> Interval:
        o = other if isinstance(other, Interval) else _as_interval(other)
        return Interval(_add_dir(self.lo, -o.hi, False), _add_dir(self.hi, -o.lo, True))

    def __rsub__(self, other: Interval | float) -> Interval:
        return _as_interval(other) - self

    def __mul__(self, other: Interval | float) -> Interval:
        o = other if isinstance(other, Interval) else _as_interval(other)
        a, b, c, d = self.lo, self.hi, o.lo, o.hi
        if a >= 0.0 and c >= 0.0:  # the common case here: positive parameters
            return Interval(_mul_dir(a, c, False), _mul_dir(b, d, True))
        lo = min(_mul_dir(a, c, False), _mul_dir(a, d, False), _mul_dir(b, c, False),
                 _mul_dir(b, d, False))
        hi = max(_mul_dir(a, c, True), _mul_dir(a, d, True), _mul_dir(b, c, True),
                 _mul_dir(b, d, True))
        return Interval(lo, hi)

    __rmul__ = __mul__

    def __truediv__(self, other: Interval | float) -> Interval:
        o = other if isinstance(other, Interval) else _as_interval(other)
        if o.lo <= 0.0 <= o.hi:
            raise ZeroDivisionError(f"division by an interval containing 0: {o}")
        a, b, c, d = self.lo, self.hi, o.lo, o.hi
        if a >= 0.0 and c > 0.0:
            return Interval(_div_dir(a, d, False), _div_dir(b, c, True))
        lo = min(_div_dir(a, c, False), _div_dir(a, d, False), _div_dir(b, c, False),
                 _div_dir(b, d, False))
        hi = max(_div_dir(a, c, True), _div_dir(a, d, True), _div_dir(b, c, True),
                 _div_dir(b, d, True))
        return Interval(lo, hi)

    def __rtruediv__(self, other: Interval | float) -> Interval:
        return _as_interval(other) / self

    def sqr(self) -> Interval:
        """{x²} (not x·x: the dependency is respected, [−1, 2]² = [0, 4])."""
        a, b = self.lo, self.hi
        if a >= 0.0:
            return Interval(_mul_dir(a, a, False), _mul_dir(b, b, True))
        if b <= 0.0:
            return Interval(_mul_dir(b, b, False), _mul_dir(a, a, True))
        return Interval(0.0, max(_mul_dir(a, a, True), _mul_dir(b, b, True)))

    def __pow__(self, n: int) -> Interval:
        if not isinstance(n, int) or n < 0:
            raise ValueError("only non-negative integer powers")
        if n == 0:
            return Interval(1.0, 1.0)
        if n % 2 == 0:
            return (self ** (n // 2)).sqr()
        return self * self ** (n - 1)

    def sin(self) -> Interval:
        """{sin x} for an interval inside [−π/2, π/2] (where sin is increasing).

        Raises
        ------
        ValueError
            If the interval is not inside [−math.pi/2, math.pi/2] (math.pi/2 < π/2, so this
            test is conservative).
        """
        half = math.pi / 2
        if self.lo < -half or self.hi > half:
            raise ValueError(f"Interval.sin needs an interval inside [-pi/2, pi/2], got {self}")
        return Interval(_sin_enclosure(self.lo)[0], _sin_enclosure(self.hi)[1])

    def __repr__(self) -> str:
        return f"Interval(lo={self.lo!r}, hi={self.hi!r})"


_SIN_BITS = 160  # fixed-point precision of the sine series (≥ 2^-100 relative for |x| ≥ 2^-30)


def _sin_enclosure(x: float) -> tuple[float, float]:
    """Doubles lo ≤ sin(x) ≤ hi for a double |x| ≤ π/2, independent of the platform libm.

    |x| < 2^-30: sin x lies between x − x³/6 and x (alternating series, exact rationals).
    Otherwise the alternating Taylor series is summed in integer fixed point with
    P = 160 fraction bits: X = |x|·2^P is exact, every later product is floored, and the
    floors are charged to an explicit error budget: term k carries an absolute error below
    2k units (the multiplier X²/2^P/((2k)(2k+1)) is < 1, so old errors do not grow and each
    step adds < 2), and the series is stopped at a term below one unit, whose exact successor
    (< 1 + 2K units) bounds the remainder. The enclosure [S − E, S + E]·2^−P is rounded
    outward once.
    """
    if x == 0.0:
        return (0.0, 0.0)
    ax = abs(x)
    if ax < 2.0**-30:
        q = Fraction(ax)
        lo_q, hi_q = q - q**3 / 6, q
    else:
        P = _SIN_BITS
        num, den = ax.as_integer_ratio()  # den is a power of two ≤ 2^1074; here ≤ 2^83
        X = (num << P) // den  # exact: den | num·2^P since den ≤ 2^83 < 2^P
        X2 = (X * X) >> P  # floor: X2 ≤ X²/2^P < X2 + 1
        S = X
        t = X
        k = 1
        while t >= 1:
            t = (t * X2 >> P) // ((2 * k) * (2 * k + 1))
            S = S - t if k % 2 else S + t
            k += 1
        K = k
        E = 2 * K * K + 2 * K + 4  # Σ_k 2k (floors) + remainder (< 1 + 2K) + slack
        scale = Fraction(1, 1 << P)
        lo_q, hi_q = (S - E) * scale, (S + E) * scale
    lo, hi = max(_round_down(lo_q), -1.0), min(_round_up(hi_q), 1.0)
    return (lo, hi) if x > 0 else (-hi, -lo)


# π lies between these two adjacent doubles: math.pi = 3.141592653589793115997... < π.
PI = Interval(math.pi, _up(math.pi))
"""An enclosure of π by two adjacent doubles."""


def round_down(q: Fraction) -> float:
    """The largest double ≤ the rational q."""
    return _round_down(q)


def round_up(q: Fraction) -> float:
    """The smallest double ≥ the rational q."""
    return _round_up(q)
