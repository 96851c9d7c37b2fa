"""A safe evaluator for the disturbance expressions of a scenario (``d``, ``f``).

Design files may give the external disturbance d(t) and the model uncertainty f(θ) of eq. (37)
as expressions in ``t``, ``theta`` and ``omega``. They are parsed with :mod:`ast` and checked
against a whitelist; nothing is ever passed to ``eval``/``exec``/``compile``. The checked tree
is turned into a chain of small Python closures, so evaluating it in the plant's RK4 loop costs a
few microseconds.

Allowed: numbers, ``+ - * / **``, unary ``+``/``-``, parentheses, the names ``t``, ``theta``,
``omega`` (those a caller allows), the constant ``pi`` (and ``e``), and calls of ``sin``,
``cos``, ``tan``, ``exp``, ``log``, ``sqrt``, ``abs``, ``sign``, ``tanh`` with one positional
argument. Anything else — attribute access, subscripts, lambdas, comprehensions, keyword
arguments, strings, comparisons, unknown names — is a
:class:`~pamcert.errors.DesignFileError` naming the offending token.

Examples
--------
>>> e = parse_expression("2*sin(t/20)")
>>> round(e(t=10.0), 6)
0.958851
>>> parse_expression("sin(theta/2)").variables
('theta',)
"""

from __future__ import annotations

import ast
import math
import warnings
from collections.abc import Callable

from pamcert.errors import DesignFileError

__all__ = [
    "CONSTANTS",
    "FUNCTIONS",
    "MAX_LENGTH",
    "MAX_NODES",
    "VARIABLES",
    "Expression",
    "parse_expression",
]

VARIABLES: tuple[str, ...] = ("t", "theta", "omega")
CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e}
MAX_LENGTH = 500
MAX_NODES = 200


def _sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def _guard(fn: Callable[[float], float]) -> Callable[[float], float]:
    def call(x: float) -> float:
        try:
            return fn(x)
        except (ValueError, OverflowError):
            return math.nan

    return call


FUNCTIONS: dict[str, Callable[[float], float]] = {
    "sin": _guard(math.sin),  # sin, cos, tan: ValueError on ±inf
    "cos": _guard(math.cos),
    "tan": _guard(math.tan),
    "exp": _guard(math.exp),
    "log": _guard(math.log),
    "sqrt": _guard(math.sqrt),
    "abs": abs,
    "sign": _sign,
    "tanh": math.tanh,
}

_Fn = Callable[[float, float, float], float]


def _div(a: float, b: float) -> float:
    return math.nan if b == 0.0 else a / b


def _pow(a: float, b: float) -> float:
    try:
        r = float(a) ** float(b)  # floats: an int argument must not give an exact 10**10**10
    except (ZeroDivisionError, OverflowError):
        return math.inf
    if isinstance(r, complex):
        return math.nan
    return r


class Expression:
    """A validated expression, callable as ``expr(t=..., theta=..., omega=...)``.

    Attributes
    ----------
    source : str
        The text as written in the design file.
    variables : tuple of str
        The variable names it uses, in the order of :data:`VARIABLES`.

    Notes
    -----
    Evaluation never raises: a domain error (``log(-1)``, ``1/0``) gives ``nan`` or ``inf``;
    the caller decides what a non-finite value means (the plant reports it as a design-file
    error naming the key, the time and the state).
    """

    __slots__ = ("source", "variables", "_fn")

    def __init__(self, source: str, variables: tuple[str, ...], fn: _Fn) -> None:
        self.source = source
        self.variables = variables
        self._fn = fn

    def __call__(self, t: float = 0.0, theta: float = 0.0, omega: float = 0.0) -> float:
        return self._fn(t, theta, omega)

    @property
    def fn(self) -> _Fn:
        """The positional callable ``fn(t, theta, omega)`` (fastest form for inner loops)."""
        return self._fn

    @property
    def is_zero(self) -> bool:
        """True when the expression is the literal constant 0."""
        return not self.variables and self._fn(0.0, 0.0, 0.0) == 0.0

    def __reduce__(self):  # pickled as its text, rebuilt (and re-vetted) in worker processes
        return (parse_expression, (self.source,))

    def __repr__(self) -> str:
        return f"Expression({self.source!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Expression) and other.source == self.source

    def __hash__(self) -> int:
        return hash(self.source)


def _token(node: ast.AST, source: str) -> str:
    seg = ast.get_source_segment(source, node)
    if seg:
        return seg if len(seg) <= 40 else seg[:37] + "..."
    return type(node).__name__


def parse_expression(
    text: object,
    *,
    allowed: tuple[str, ...] | None = None,
    path: str | None = None,
    key: str | None = None,
) -> Expression:
    """Parse and vet ``text``; return an :class:`Expression`.

    Parameters
    ----------
    text : str or number
        The expression. A bare int/float is accepted as a constant.
    allowed : tuple of str, optional
        Variable names that may appear (default: ``t``, ``theta``, ``omega``).
    path, key : str, optional
        Where the expression is, for the error message.

    Raises
    ------
    DesignFileError
        The text is not a string or number, is too long, does not parse, or contains anything
        outside the whitelist (the message names the offending token).

    Examples
    --------
    >>> try:
    ...     parse_expression("__import__('os')", key="scenario.1.d")
    ... except DesignFileError as exc:
    ...     print(exc.key, "|", exc.message.split(" (")[0])
    scenario.1.d | function '__import__' is not allowed
    """
    allowed_vars = VARIABLES if allowed is None else tuple(allowed)

    def fail(msg: str) -> DesignFileError:
        return DesignFileError(msg, path=path, key=key)

    if isinstance(text, bool):
        raise fail(f"expected an expression (string or number), found {text!r}")
    if isinstance(text, int | float):
        if not math.isfinite(float(text)):
            raise fail(f"expression constant {text!r} is not finite")
        value = float(text)
        return Expression(repr(value), (), lambda t, th, om: value)
    if not isinstance(text, str):
        raise fail(f"expected an expression (string or number), found {type(text).__name__}")
    stripped, tree = _vetted_tree(text, fail)
    builder = _Builder(stripped, allowed_vars, fail)
    fn = builder.build(tree.body)
    variables = tuple(v for v in allowed_vars if v in builder.used)
    return Expression(stripped, variables, fn)


def _vetted_tree(text: str, fail: Callable[[str], DesignFileError]
                 ) -> tuple[str, ast.Expression]:
    """The stripped text and its syntax tree, after the length, ASCII and size checks."""
    if len(text) > MAX_LENGTH:
        raise fail(f"expression is {len(text)} characters long (at most {MAX_LENGTH})")
    stripped = text.strip()
    if not stripped:
        raise fail("expression is empty")
    if not stripped.isascii():  # Python would fold look-alikes such as "𝐭" into "t"
        c = next(c for c in stripped if not c.isascii())
        raise fail(f"character {c!r} is not allowed in expression (ASCII only)")
    try:
        with warnings.catch_warnings():  # e.g. "invalid decimal literal": the error says it
            warnings.simplefilter("ignore")
            tree = ast.parse(stripped, mode="eval")
    except SyntaxError as exc:
        where = f" at column {exc.offset}" if exc.offset else ""
        raise fail(f"cannot parse expression {stripped!r}{where}: {exc.msg}") from None
    except (ValueError, RecursionError, MemoryError, OverflowError) as exc:
        raise fail(f"cannot parse expression: {type(exc).__name__}") from None

    count = 0
    for _ in ast.walk(tree):
        count += 1
        if count > MAX_NODES:
            raise fail(f"expression has more than {MAX_NODES} syntax nodes")
    return stripped, tree


#: Names of the syntax an expression may not use, for the error message.
_REFUSED_SYNTAX = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscripts",
    ast.Lambda: "lambdas",
    ast.ListComp: "comprehensions",
    ast.SetComp: "comprehensions",
    ast.DictComp: "comprehensions",
    ast.GeneratorExp: "comprehensions",
    ast.Compare: "comparisons",
    ast.BoolOp: "boolean operators",
    ast.IfExp: "conditional expressions",
    ast.NamedExpr: "assignments",
}


class _Builder:
    """Turns a vetted syntax tree into a closure ``f(t, theta, omega)``, whitelist only.

    ``used`` collects the variable names the expression reads.
    """

    def __init__(self, stripped: str, allowed_vars: tuple[str, ...],
                 fail: Callable[[str], DesignFileError]) -> None:
        self.stripped = stripped
        self.allowed_vars = allowed_vars
        self.fail = fail
        self.used: set[str] = set()
        self.allowed_desc = (", ".join(allowed_vars) or "no variables") + ", pi"
        self.funcs_desc = ", ".join(FUNCTIONS)

    def build(self, node: ast.AST, depth: int = 0) -> _Fn:
        fail, stripped = self.fail, self.stripped
        if depth > 60:
            raise fail("expression is nested too deeply")
        if isinstance(node, ast.Constant):
            return self._constant(node)
        if isinstance(node, ast.Name):
            return self._name(node)
        if isinstance(node, ast.UnaryOp):
            return self._unary(node, depth)
        if isinstance(node, ast.BinOp):
            return self._binary(node, depth)
        if isinstance(node, ast.Call):
            return self._call(node, depth)
        what = next((v for k, v in _REFUSED_SYNTAX.items() if isinstance(node, k)),
                    f"{type(node).__name__} syntax")
        raise fail(f"{what} not allowed: {_token(node, stripped)!r} (only numbers, "
                   f"+ - * / **, parentheses, {self.allowed_desc} and {self.funcs_desc})")

    def _constant(self, node: ast.Constant) -> _Fn:
        fail, stripped = self.fail, self.stripped
        v = node.value
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise fail(f"constant {_token(node, stripped)} is not allowed "
                       f"(only real numbers)")
        try:
            value = float(v)
        except OverflowError:
            raise fail(f"number {_token(node, stripped)} is too large") from None
        if not math.isfinite(value):
            raise fail(f"number {_token(node, stripped)} is not finite")
        return lambda t, th, om: value

    def _name(self, node: ast.Name) -> _Fn:
        fail = self.fail
        name = node.id
        if name in self.allowed_vars:
            self.used.add(name)
            if name == "t":
                return lambda t, th, om: t
            if name == "theta":
                return lambda t, th, om: th
            return lambda t, th, om: om
        if name in CONSTANTS:
            value = CONSTANTS[name]
            return lambda t, th, om: value
        if name in FUNCTIONS:
            raise fail(f"function {name!r} must be called, e.g. {name}(t)")
        raise fail(f"unknown name {name!r} (allowed: {self.allowed_desc}; functions: "
                   f"{self.funcs_desc})")

    def _unary(self, node: ast.UnaryOp, depth: int) -> _Fn:
        inner = self.build(node.operand, depth + 1)
        if isinstance(node.op, ast.USub):
            return lambda t, th, om: -inner(t, th, om)
        if isinstance(node.op, ast.UAdd):
            return inner
        raise self.fail(f"operator in {_token(node, self.stripped)!r} is not allowed "
                        f"(only + - * / **)")

    def _binary(self, node: ast.BinOp, depth: int) -> _Fn:
        a = self.build(node.left, depth + 1)
        b = self.build(node.right, depth + 1)
        op = node.op
        if isinstance(op, ast.Add):
            return lambda t, th, om: a(t, th, om) + b(t, th, om)
        if isinstance(op, ast.Sub):
            return lambda t, th, om: a(t, th, om) - b(t, th, om)
        if isinstance(op, ast.Mult):
            return lambda t, th, om: a(t, th, om) * b(t, th, om)
        if isinstance(op, ast.Div):
            return lambda t, th, om: _div(a(t, th, om), b(t, th, om))
        if isinstance(op, ast.Pow):
            return lambda t, th, om: _pow(a(t, th, om), b(t, th, om))
        raise self.fail(f"operator in {_token(node, self.stripped)!r} is not allowed "
                        f"(only + - * / **)")

    def _call(self, node: ast.Call, depth: int) -> _Fn:
        fail, stripped, funcs_desc = self.fail, self.stripped, self.funcs_desc
        func = node.func
        if not isinstance(func, ast.Name):
            raise fail(f"call of {_token(func, stripped)!r} is not allowed "
                       f"(functions: {funcs_desc})")
        if func.id not in FUNCTIONS:
            raise fail(f"function {func.id!r} is not allowed (functions: {funcs_desc})")
        if node.keywords:
            raise fail(f"keyword arguments are not allowed in "
                       f"{_token(node, stripped)!r}")
        if len(node.args) != 1 or isinstance(node.args[0], ast.Starred):
            raise fail(f"{func.id}() takes exactly one argument in "
                       f"{_token(node, stripped)!r}")
        arg = self.build(node.args[0], depth + 1)
        f = FUNCTIONS[func.id]
        return lambda t, th, om: f(arg(t, th, om))
