"""Rigorous bounds of a scenario's d, f expressions and of their partial derivatives.

A scenario of eq. (37) adds d(t) + f(θ, θ') to the plant (the expressions of
:mod:`pamcert.design.expr`). The real sampled loop's remainder (docs/derivation.md §17) needs
sup |d + f| over the scenario's time span and a box of angles and rates, and, for its
increment form, sup |∂/∂t|, |∂/∂θ|, |∂/∂θ'| over the same box. Both come from interval
arithmetic with forward-mode derivatives over the expression's syntax tree (re-parsed from
its vetted source with :mod:`ast`; nothing is evaluated as code): every node gives an interval
enclosure of its value and of its three partial derivatives. Additions, products and
quotients use the outward-rounded :class:`~pamcert.intervals.Interval`; the elementary
functions are enclosed from their monotone pieces with a padding of 4 units in the last place
(the platform's libm is accurate to 1 ulp). The box is split into sub-boxes (finer along the
variables the expression uses) and the enclosures combined, which keeps the dependency effect
small. A construct the enclosure does not handle (a power with a non-integer exponent of a
non-positive base, ``sign`` across 0, ``tan`` across a pole, a quotient by an interval around 0)
gives an infinite bound, never a wrong one.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Sequence
from dataclasses import dataclass

from pamcert.intervals import Interval

__all__ = ["ExpressionBounds", "expression_bounds"]

_PAD = 4


class _Unbounded(Exception):
    """The enclosure is not finite (the caller reports an infinite bound)."""


def _down(x: float) -> float:
    for _ in range(_PAD):
        x = math.nextafter(x, -math.inf)
    return x


def _up(x: float) -> float:
    for _ in range(_PAD):
        x = math.nextafter(x, math.inf)
    return x


def _iv(lo: float, hi: float) -> Interval:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _Unbounded
    return Interval(_down(lo), _up(hi))


def _point(x: float) -> Interval:
    return Interval(x, x)


_ZERO = Interval(0.0, 0.0)


def _sin(x: Interval) -> Interval:
    """{sin y : y ∈ x}: the end values, and ±1 where x contains π/2 + kπ."""
    if x.hi - x.lo >= 2 * math.pi:
        return Interval(-1.0, 1.0)
    lo, hi = sorted((math.sin(x.lo), math.sin(x.hi)))
    # a maximum at π/2 + 2kπ, a minimum at −π/2 + 2kπ inside x (tested with margin: safe)
    k_max = math.ceil((x.lo - math.pi / 2) / (2 * math.pi) - 1e-12)
    if math.pi / 2 + 2 * math.pi * k_max <= x.hi + 1e-12:
        hi = 1.0
    k_min = math.ceil((x.lo + math.pi / 2) / (2 * math.pi) - 1e-12)
    if -math.pi / 2 + 2 * math.pi * k_min <= x.hi + 1e-12:
        lo = -1.0
    out = _iv(lo, hi)
    return Interval(max(out.lo, -1.0), min(out.hi, 1.0))


def _cos(x: Interval) -> Interval:
    return _sin(x + Interval(_down(math.pi / 2), _up(math.pi / 2)))


def _monotone(fn, x: Interval, increasing: bool = True) -> Interval:
    a, b = fn(x.lo), fn(x.hi)
    return _iv(a, b) if increasing else _iv(b, a)


def _abs(x: Interval) -> Interval:
    if x.lo >= 0:
        return x
    if x.hi <= 0:
        return -x
    return Interval(0.0, max(-x.lo, x.hi))


def _recip_sq(x: Interval) -> Interval:
    if x.lo <= 0.0 <= x.hi:
        raise _Unbounded
    return _point(1.0) / x.sqr()


def _function(name: str, x: Interval) -> tuple[Interval, Interval]:
    """(f(x), f'(x)) enclosures for the whitelisted functions."""
    if name == "sin":
        return _sin(x), _cos(x)
    if name == "cos":
        return _cos(x), -_sin(x)
    if name == "exp":
        e = _monotone(math.exp, x)
        return e, e
    if name == "log":
        if x.lo <= 0:
            raise _Unbounded
        return _monotone(math.log, x), _point(1.0) / x
    if name == "sqrt":
        if x.lo <= 0:
            raise _Unbounded
        s = _monotone(math.sqrt, x)
        return s, _point(0.5) / s
    if name == "tanh":
        th = _monotone(math.tanh, x)
        return th, _point(1.0) - _abs(th).sqr()
    if name == "abs":
        d = (_point(1.0) if x.lo >= 0 else _point(-1.0) if x.hi <= 0 else Interval(-1.0, 1.0))
        return _abs(x), d
    if name == "sign":
        if x.lo > 0:
            return _point(1.0), _ZERO
        if x.hi < 0:
            return _point(-1.0), _ZERO
        raise _Unbounded
    if name == "tan":
        if not (-math.pi / 2 + 1e-9 < x.lo and x.hi < math.pi / 2 - 1e-9):
            raise _Unbounded
        t = _monotone(math.tan, x)
        return t, _point(1.0) + _abs(t).sqr()
    raise _Unbounded


_Dual = tuple[Interval, tuple[Interval, Interval, Interval]]
_VARS = ("t", "theta", "omega")
_CONST = {"pi": math.pi, "e": math.e}


def _eval(node: ast.AST, box: dict[str, Interval]) -> _Dual:
    if isinstance(node, ast.Constant):
        return _point(float(node.value)), (_ZERO, _ZERO, _ZERO)
    if isinstance(node, ast.Name):
        if node.id in _CONST:
            c = _CONST[node.id]
            return Interval(_down(c), _up(c)), (_ZERO, _ZERO, _ZERO)
        k = _VARS.index(node.id)
        return box[node.id], tuple(_point(1.0) if j == k else _ZERO for j in range(3))
    if isinstance(node, ast.UnaryOp):
        v, g = _eval(node.operand, box)
        return (-v, tuple(-x for x in g)) if isinstance(node.op, ast.USub) else (v, g)
    if isinstance(node, ast.BinOp):
        return _binary(node, box)
    if isinstance(node, ast.Call):
        v, g = _eval(node.args[0], box)
        fv, fd = _function(node.func.id, v)
        return fv, tuple(fd * x for x in g)
    raise _Unbounded


def _binary(node: ast.BinOp, box: dict[str, Interval]) -> _Dual:
    a, ga = _eval(node.left, box)
    op = node.op
    if isinstance(op, ast.Pow):
        expo = node.right
        neg = isinstance(expo, ast.UnaryOp) and isinstance(expo.op, ast.USub)
        if isinstance(expo, ast.Constant) and float(expo.value).is_integer() \
                and float(expo.value) >= 0:
            n = int(expo.value)
            if n == 0:
                return _point(1.0), (_ZERO, _ZERO, _ZERO)
            d = _point(float(n)) * a ** (n - 1)
            return a ** n, tuple(d * x for x in ga)
        if neg or a.lo <= 0:
            raise _Unbounded
        b, gb = _eval(expo, box)            # a**b = exp(b log a), a > 0
        la, dla = _function("log", a)
        v, dv = _function("exp", b * la)
        return v, tuple(dv * (gbk * la + b * dla * gak) for gak, gbk in zip(ga, gb,
                                                                              strict=True))
    b, gb = _eval(node.right, box)
    if isinstance(op, ast.Add):
        return a + b, tuple(x + y for x, y in zip(ga, gb, strict=True))
    if isinstance(op, ast.Sub):
        return a - b, tuple(x - y for x, y in zip(ga, gb, strict=True))
    if isinstance(op, ast.Mult):
        return a * b, tuple(x * b + a * y for x, y in zip(ga, gb, strict=True))
    if isinstance(op, ast.Div):
        if b.lo <= 0.0 <= b.hi:
            raise _Unbounded
        inv2 = _recip_sq(b)
        return a / b, tuple((x * b - a * y) * inv2 for x, y in zip(ga, gb, strict=True))
    raise _Unbounded


@dataclass(frozen=True)
class ExpressionBounds:
    """sup |e| and sup |∂e/∂t|, |∂e/∂θ|, |∂e/∂θ'| over a box (inf: not bounded)."""

    value: float
    d_t: float
    d_theta: float
    d_omega: float


def _splits(lo: float, hi: float, n: int) -> list[tuple[float, float]]:
    edges = [lo + (hi - lo) * k / n for k in range(n + 1)]
    edges[-1] = hi
    return list(zip(edges[:-1], edges[1:], strict=True))


def expression_bounds(exprs: Sequence[object], t_range: tuple[float, float],
                      theta_max: float, omega_max: float) -> ExpressionBounds:
    """Bounds of the sum of ``exprs`` (:class:`~pamcert.design.expr.Expression` or None)
    over t ∈ ``t_range``, |θ| ≤ θ̄, |θ'| ≤ θ̄'.

    Examples
    --------
    >>> from pamcert.design.expr import parse_expression
    >>> b = expression_bounds([parse_expression("2*sin(t/20)")], (0.0, 50.0), 0.2, 1.0)
    >>> round(b.value, 9), round(b.d_t, 9), b.d_theta
    (2.0, 0.1, 0.0)
    """
    srcs = [e.source for e in exprs if e is not None]
    if not srcs:
        return ExpressionBounds(0.0, 0.0, 0.0, 0.0)
    tree = ast.parse("(" + ") + (".join(srcs) + ")", mode="eval").body
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id in _VARS}
    # about 600 sub-boxes at most: finer along a variable the expression uses alone
    one = len(used) <= 1
    pieces = {"t": _splits(*t_range, (64 if one else 16) if "t" in used else 1),
              "theta": _splits(-theta_max, theta_max,
                               (32 if one else 6) if "theta" in used else 1),
              "omega": _splits(-omega_max, omega_max,
                               (32 if one else 6) if "omega" in used else 1)}
    best = [0.0, 0.0, 0.0, 0.0]
    try:
        for tl, th in pieces["t"]:
            for al, ah in pieces["theta"]:
                for wl, wh in pieces["omega"]:
                    box = {"t": Interval(tl, th), "theta": Interval(al, ah),
                           "omega": Interval(wl, wh)}
                    v, g = _eval(tree, box)
                    for k, x in enumerate((v, *g)):
                        best[k] = max(best[k], x.mag())
    except (_Unbounded, ZeroDivisionError, OverflowError, ValueError):
        return ExpressionBounds(math.inf, math.inf, math.inf, math.inf)
    return ExpressionBounds(*best)
