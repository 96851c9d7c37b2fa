"""Physical quantities in design files: numbers in SI, or strings with a unit parsed by pint.

A design-file value such as ``"30 deg/s"`` is read by :func:`parse_quantity` (or the
exception-neutral :func:`to_si`) into a float in SI units, angles in radians. Numbers given
without a unit are taken to be SI already. The unit part of a string is parsed by pint's own
unit parser (never ``eval``); before it reaches pint the string is checked against a whitelist
(letters, ``* / ( )``, small integer exponents) so that it cannot, e.g., ask for ``9^9^9``.

pint models the radian as dimensionless, so ``"30 deg"`` and ``"30"`` have the same pint
dimensionality, as do ``"30 deg/s"`` and ``"30 Hz"``. The dimension check here therefore
compares the SI *base units* (metre, kilogram, second and radian) including the power of the
radian: an angular rate must come out as rad/s exactly.

The unit texts found in nearly every design file ("deg", "deg/s", "kPa", "ms", ...) are read
from a small table holding pint's own answers, so a command imports pint only for a design
that writes some other unit.

Examples
--------
>>> round(to_si("15 deg", "angle"), 9)
0.261799388
>>> to_si("1 kPa", "pressure"), to_si("10 ms", "time")
(1000.0, 0.01)
>>> to_si(0.3, "length")
0.3
"""

from __future__ import annotations

import functools
import json
import math
import re
from typing import Any, Literal

from pamcert.errors import DesignFileError

__all__ = [
    "KINDS",
    "MAX_QUANTITY_CHARS",
    "MAX_UNIT_POWER",
    "NUMBER_TEXT",
    "Kind",
    "QuantityError",
    "describe_value",
    "expected_text",
    "finite_number",
    "parse_frequency",
    "parse_quantity",
    "to_si",
    "unit_registry",
]

Kind = Literal[
    "length",
    "pressure",
    "mass",
    "acceleration",
    "time",
    "angle",
    "angular_rate",
    "angular_acceleration",
    "angular_jerk",
    "dimensionless",
]

#: For every kind: SI base units (name -> power), SI unit text, and an example string.
KINDS: dict[str, tuple[dict[str, int], str, str]] = {
    "length": ({"meter": 1}, "m", "0.3 m"),
    "pressure": ({"kilogram": 1, "meter": -1, "second": -2}, "Pa", "1 kPa"),
    "mass": ({"kilogram": 1}, "kg", "1 kg"),
    "acceleration": ({"meter": 1, "second": -2}, "m/s^2", "9.8 m/s^2"),
    "time": ({"second": 1}, "s", "10 ms"),
    "angle": ({"radian": 1}, "rad", "15 deg"),
    "angular_rate": ({"radian": 1, "second": -1}, "rad/s", "30 deg/s"),
    "angular_acceleration": ({"radian": 1, "second": -2}, "rad/s^2", "100 deg/s^2"),
    "angular_jerk": ({"radian": 1, "second": -3}, "rad/s^3", "1000 deg/s^3"),
    "dimensionless": ({}, "", "100"),
}

_NOUNS: dict[str, str] = {
    "length": "a length",
    "pressure": "a pressure",
    "mass": "a mass",
    "acceleration": "an acceleration",
    "time": "a time",
    "angle": "an angle",
    "angular_rate": "an angular rate",
    "angular_acceleration": "an angular acceleration",
    "angular_jerk": "an angular jerk",
    "dimensionless": "a plain number",
}

# Names for base-unit combinations that are not one of the kinds, for "got ..." messages.
_OTHER_NOUNS: dict[frozenset, str] = {
    frozenset({("second", -1)}): "a frequency without an angle unit; write rad/s or deg/s",
    frozenset({("second", -2)}): "1/s^2 without an angle unit; write rad/s^2 or deg/s^2",
    frozenset({("second", -3)}): "1/s^3 without an angle unit; write rad/s^3 or deg/s^3",
    frozenset({("meter", 1), ("second", -1)}): "a velocity",
    frozenset({("radian", 2)}): "a solid angle",
}

#: Longest string accepted as a quantity.
MAX_QUANTITY_CHARS = 100

#: Largest absolute power of a unit name after parsing (``s^3`` is fine, ``(min^99)^99`` is
#: not: converting it would compute 60**9801 exactly).
MAX_UNIT_POWER = 12

#: A decimal number as written in a quantity string (shared by the JSON Schema pattern).
NUMBER_TEXT = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"

_NUMBER_RE = re.compile(
    rf"^\s*(?P<num>{NUMBER_TEXT}|[+-]?(?i:nan|inf(?:inity)?))\s*(?P<unit>.*?)\s*$",
    re.DOTALL,
)
# Unit expressions: names, * / ( ), whitespace, superscript digits, and small integer
# exponents written ^n or **n directly after a name or a closing parenthesis.
_UNIT_TOKEN_RE = re.compile(
    r"\s+|[A-Za-zµμΩ°%_]+|[¹²³⁻]+|\*\*|[*/()^]|[-+]?[0-9]{1,2}"
)
_NAME_RE = re.compile(r"[A-Za-zµμΩ°%_]+")


class QuantityError(ValueError):
    """A value is not a valid quantity of the requested kind (message: expected ..., got ...).

    Raised by :func:`to_si`; :func:`parse_quantity` turns it into a
    :class:`~pamcert.errors.DesignFileError` that names the file and the key.
    """

    def __init__(self, message: str) -> None:
        self.message = message
        super().__init__(message)


@functools.cache
def unit_registry() -> Any:
    """The single pint ``UnitRegistry`` of pamcert, created on first use (pint is imported here).

    Examples
    --------
    >>> unit_registry() is unit_registry()
    True
    """
    import pint

    return pint.UnitRegistry()


def finite_number(value: Any) -> float | None:
    """``float(value)`` if ``value`` is a finite int or float (a boolean is not), else None.

    Examples
    --------
    >>> finite_number(3), finite_number(True), finite_number(float("nan")), finite_number(10**400)
    (3.0, None, None, None)
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def describe_value(value: Any, limit: int = 60) -> str:
    """Short text of a raw design-file value for messages: strings in double quotes, JSON style.

    Examples
    --------
    >>> describe_value("30 deg"), describe_value(True), describe_value([1, 2.5])
    ('"30 deg"', 'true', '[1, 2.5]')
    """
    try:
        text = json.dumps(value, ensure_ascii=False, default=str)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text


def expected_text(kind: str) -> str:
    """What a value of ``kind`` looks like, for messages.

    Examples
    --------
    >>> expected_text("angular_rate")
    'an angular rate such as "30 deg/s"'
    """
    if kind == "dimensionless":
        return "a plain number such as 100"
    return f'{_NOUNS[kind]} such as "{KINDS[kind][2]}"'


def _fail(kind: str, value: Any, why: str | None = None) -> QuantityError:
    msg = f"expected {expected_text(kind)}, got {describe_value(value)}"
    if why:
        msg += f" ({why})"
    return QuantityError(msg)


def _check_unit_syntax(unit: str) -> str | None:
    """Why ``unit`` is not an acceptable unit expression, or None if it is."""
    pos, prev = 0, ""
    while pos < len(unit):
        m = _UNIT_TOKEN_RE.match(unit, pos)
        if m is None:
            return f"unexpected character {unit[pos]!r} in the unit"
        tok = m.group()
        pos = m.end()
        if tok.isspace():
            continue
        if tok[-1] in "0123456789":
            if prev not in ("^", "**") and not (tok == "1" and prev == ""):
                return "numbers inside a unit are allowed only as small exponents such as s^2"
        elif tok in ("^", "**"):
            if not (_NAME_RE.fullmatch(prev) or prev == ")"):
                return "an exponent must follow a unit name or a parenthesis"
        prev = tok
    if prev in ("^", "**"):
        return "the unit ends with an exponent sign"
    return None


# The unit texts of nearly every design file, with pint's own answer for each (SI factor and
# base-unit powers, as _pint_unit_base returns them; tests/test_units_table.py checks every
# entry against pint, to the bit). A text found here does not need pint at all, which saves
# its import and registry (~0.5-1 s of a command's start); any other text goes to pint.
_KNOWN_UNITS: dict[str, tuple[float, dict[str, float]]] = {
    "m": (1.0, {"meter": 1.0}),
    "mm": (0.001, {"meter": 1.0}),
    "cm": (0.01, {"meter": 1.0}),
    "km": (1000.0, {"meter": 1.0}),
    "kg": (1.0, {"kilogram": 1.0}),
    "g": (0.001, {"kilogram": 1.0}),
    "s": (1.0, {"second": 1.0}),
    "ms": (0.001, {"second": 1.0}),
    "us": (1e-06, {"second": 1.0}),
    "min": (60.0, {"second": 1.0}),
    "h": (3600.0, {"second": 1.0}),
    "rad": (1.0, {"radian": 1.0}),
    "deg": (0.017453292519943295, {"radian": 1.0}),
    "mrad": (0.001, {"radian": 1.0}),
    "deg/s": (0.017453292519943295, {"radian": 1.0, "second": -1.0}),
    "rad/s": (1.0, {"radian": 1.0, "second": -1.0}),
    "deg/s^2": (0.017453292519943295, {"radian": 1.0, "second": -2.0}),
    "rad/s^2": (1.0, {"radian": 1.0, "second": -2.0}),
    "deg/s^3": (0.017453292519943295, {"radian": 1.0, "second": -3.0}),
    "rad/s^3": (1.0, {"radian": 1.0, "second": -3.0}),
    "rpm": (0.10471975511965977, {"radian": 1.0, "second": -1.0}),
    "Pa": (1.0, {"kilogram": 1.0, "meter": -1.0, "second": -2.0}),
    "kPa": (1000.0, {"kilogram": 1.0, "meter": -1.0, "second": -2.0}),
    "MPa": (1000000.0, {"kilogram": 1.0, "meter": -1.0, "second": -2.0}),
    "bar": (100000.0, {"kilogram": 1.0, "meter": -1.0, "second": -2.0}),
    "m/s^2": (1.0, {"meter": 1.0, "second": -2.0}),
    "Hz": (1.0, {"second": -1.0}),
    "kHz": (1000.0, {"second": -1.0}),
    "1/s": (1.0, {"second": -1.0}),
    "1/s^2": (1.0, {"second": -2.0}),
    "1/s^3": (1.0, {"second": -3.0}),
    "N": (1.0, {"kilogram": 1.0, "meter": 1.0, "second": -2.0}),
}


def _unit_base(unit: str, kind: str, value: Any) -> tuple[float, dict[str, float]]:
    """SI factor and base-unit powers of a unit expression (the table, else pint's parser)."""
    reason = _check_unit_syntax(unit)
    if reason:
        raise _fail(kind, value, reason)
    known = _KNOWN_UNITS.get(unit)
    if known is not None:
        return known[0], dict(known[1])
    return _pint_unit_base(unit, kind, value)


def _pint_unit_base(unit: str, kind: str, value: Any) -> tuple[float, dict[str, float]]:
    """SI factor and base-unit powers of a unit expression by pint's parser."""
    ureg = unit_registry()
    try:
        container = ureg.parse_units_as_container(unit)
        if any(abs(p) > MAX_UNIT_POWER for _, p in container.items()):
            raise _fail(kind, value, f"a unit power above {MAX_UNIT_POWER}")
        base = (1.0 * ureg.Unit(container)).to_base_units()
        factor = float(base.magnitude)
        powers = {str(k): float(p) for k, p in base.unit_items()}
    except QuantityError:
        raise
    except Exception as exc:  # pint raises many types (UndefinedUnitError, TokenError, ...)
        names = getattr(exc, "unit_names", None)
        if names:
            name = names[0] if isinstance(names, (list, tuple)) else names
            raise _fail(kind, value, f'unknown unit "{name}"') from None
        raise _fail(kind, value, "cannot read the unit") from None
    return factor, powers


def _noun_of(powers: dict[str, float]) -> str:
    items = frozenset((k, int(p)) for k, p in powers.items() if p != 0)
    for kind, (base, _, _) in KINDS.items():
        if items == frozenset(base.items()):
            return _NOUNS[kind]
    if items in _OTHER_NOUNS:
        return _OTHER_NOUNS[items]
    short = {"meter": "m", "kilogram": "kg", "second": "s", "radian": "rad", "kelvin": "K"}
    text = " ".join(f"{short.get(k, k)}^{p:g}" for k, p in sorted(powers.items()) if p != 0)
    return f"units of {text}" if text else "a plain number"


def to_si(value: Any, kind: str) -> float:
    """Read ``value`` as a quantity of ``kind`` and return it in SI units (angles in radians).

    Parameters
    ----------
    value : int, float or str
        A number (taken as SI already) or a string ``"<number> <unit>"`` such as ``"30 deg/s"``.
    kind : str
        One of :data:`KINDS`: length, pressure, mass, acceleration, time, angle, angular_rate,
        angular_acceleration, angular_jerk, dimensionless.

    Returns
    -------
    float
        The finite value in SI.

    Raises
    ------
    QuantityError
        Wrong type (booleans are not numbers), NaN or infinity, a string longer than
        :data:`MAX_QUANTITY_CHARS`, an unknown unit or a unit of the wrong dimension.

    Examples
    --------
    >>> to_si("100 deg/s^2", "angular_acceleration") == 100 * 3.141592653589793 / 180
    True
    >>> to_si("30 deg", "angular_rate")
    Traceback (most recent call last):
    ...
    pamcert.design.units.QuantityError: expected an angular rate such as "30 deg/s", got "30 deg" (an angle)
    """  # noqa: E501
    if kind not in KINDS:
        raise ValueError(f"unknown quantity kind {kind!r}")
    if isinstance(value, bool):
        raise _fail(kind, value, "a boolean is not a number")
    if isinstance(value, (int, float)):
        x = finite_number(value)
        if x is None:
            raise _fail(kind, value, "not a finite number")
        return x
    if not isinstance(value, str):
        raise _fail(kind, value)
    if len(value) > MAX_QUANTITY_CHARS:
        raise _fail(kind, value, f"longer than {MAX_QUANTITY_CHARS} characters")
    m = _NUMBER_RE.match(value)
    if m is None:
        raise _fail(kind, value, "a quantity is a number followed by a unit")
    number = float(m.group("num"))
    if not math.isfinite(number):
        raise _fail(kind, value, "not a finite number")
    unit = m.group("unit")
    if unit.startswith("/"):
        unit = "1" + unit
    target, si_unit, _ = KINDS[kind]
    if not unit:
        if kind != "dimensionless":
            raise _fail(
                kind, value, f"no unit: write a bare number for SI ({si_unit}) or add a unit"
            )
        return number
    factor, powers = _unit_base(unit, kind, value)
    if {k: p for k, p in powers.items() if p != 0} != target:
        raise _fail(kind, value, _noun_of(powers))
    x = number * factor
    if not math.isfinite(x):
        raise _fail(kind, value, "not finite in SI units")
    return x


def parse_quantity(
    value: Any,
    kind: str,
    *,
    path: str | None,
    key: str | None,
    positive: bool = False,
) -> float:
    """Read a design-file quantity into SI (angles in radians), raising DesignFileError.

    Parameters
    ----------
    value : int, float or str
        Number (SI) or ``"<number> <unit>"``, e.g. ``"15 deg"``, ``"1 kPa"``, ``"10 ms"``.
    kind : str
        See :func:`to_si`.
    path, key : str or None
        File and dotted key path, for the error message.
    positive : bool
        Also require the value to be > 0.

    Raises
    ------
    pamcert.errors.DesignFileError
        With ``key`` set, message ``expected ..., got ...``.

    Examples
    --------
    >>> parse_quantity("1 kPa", "pressure", path="d.toml", key="plant.p0")
    1000.0
    >>> parse_quantity("30 deg", "angular_rate", path="d.toml", key="constraints.s2_max")
    Traceback (most recent call last):
    ...
    pamcert.errors.DesignFileError: d.toml: constraints.s2_max: expected an angular rate such as "30 deg/s", got "30 deg" (an angle)
    """  # noqa: E501
    try:
        x = to_si(value, kind)
    except QuantityError as exc:
        raise DesignFileError(exc.message, path=path, key=key) from None
    if positive and not x > 0:
        raise DesignFileError(
            f"must be > 0, got {describe_value(value)}", path=path, key=key
        )
    return x


_HZ_RE = re.compile(rf"^\s*({NUMBER_TEXT})\s*(Hz|hz|kHz|mHz)?\s*$")


def parse_frequency(value: Any) -> float:
    """A frequency in Hz: a bare number (Hz), ``"0.06 Hz"``, or ``"0.377 rad/s"`` (÷ 2π).

    Parameters
    ----------
    value : int, float or str
        A number in Hz, a string in Hz, kHz or mHz, or an angular frequency with its unit.

    Returns
    -------
    float
        The frequency in Hz, finite and >= 0.

    Raises
    ------
    QuantityError
        Not a frequency, not finite, or negative.

    Examples
    --------
    >>> parse_frequency("0.06 Hz"), parse_frequency(0.5)
    (0.06, 0.5)
    >>> round(parse_frequency("360 deg/s"), 12)
    1.0
    """
    if isinstance(value, bool):
        raise QuantityError(f"expected a frequency such as \"0.06 Hz\", got {value}")
    if isinstance(value, int | float):
        x = float(value)
    elif isinstance(value, str):
        m = _HZ_RE.match(value)
        if m:
            x = float(m.group(1)) * {"kHz": 1e3, "mHz": 1e-3}.get(m.group(2) or "", 1.0)
        else:
            try:
                x = to_si(value, "angular_rate") / (2 * math.pi)
            except QuantityError:
                raise QuantityError(
                    f"expected a frequency such as \"0.06 Hz\" (or an angular frequency such "
                    f"as \"0.377 rad/s\"), got {describe_value(value)}") from None
    else:
        raise QuantityError(f"expected a frequency such as \"0.06 Hz\", got "
                            f"{describe_value(value)}")
    if not math.isfinite(x) or x < 0:
        raise QuantityError(f"frequency must be finite and >= 0, got {describe_value(value)}")
    return x
