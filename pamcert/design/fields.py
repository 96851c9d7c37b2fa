"""Field types of the design-file models: pydantic annotated types with pamcert's messages.

Each factory returns an ``Annotated`` type with its own validator (raising
:func:`invalid_value` with the message the user sees), its JSON schema, and an :class:`Expect`
marker saying what a missing key expects. Quantities validate to SI floats
(:func:`pamcert.design.units.to_si`). :class:`StrictModel` is the base of every model of
:mod:`pamcert.design.schema`.

Examples
--------
>>> class M(StrictModel):
...     T: quantity_type("time")
...     N: positive_int_type(8) = 1
>>> M(T="10 ms").T
0.01
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PlainValidator, WithJsonSchema
from pydantic_core import PydanticCustomError

from pamcert.design.units import (
    KINDS,
    MAX_QUANTITY_CHARS,
    NUMBER_TEXT,
    QuantityError,
    describe_value,
    expected_text,
    finite_number,
    parse_frequency,
    to_si,
)

__all__ = [
    "NUMBER_PATTERN",
    "Expect",
    "StrictModel",
    "choice_type",
    "described",
    "expression_type",
    "frequency_type",
    "invalid_value",
    "is_number",
    "nonnegative_number_type",
    "number_list_type",
    "positive_int_type",
    "quantity_array_type",
    "quantity_list",
    "quantity_list_type",
    "quantity_type",
    "seed_type",
    "text_type",
    "weight_matrix_type",
]

#: JSON-schema pattern of a quantity string: a number, then a unit.
NUMBER_PATTERN = rf"^\s*{NUMBER_TEXT}\s*\S.*$"


@dataclass(frozen=True)
class Expect:
    """Annotation marker: what a key expects, for "missing key" messages."""

    text: str


class StrictModel(BaseModel):
    """Base of every design-file model: unknown keys rejected, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def described(description: str, example: Any = None, **kw: Any) -> Any:
    """A pydantic ``Field`` with a description and (optionally) one example.

    Parameters
    ----------
    description : str
        The key's description in the JSON schema (with its unit).
    example : optional
        A value as written in a design file, e.g. ``"10 ms"``.
    **kw
        Passed to :func:`pydantic.Field` (``default=...``, ``alias=...``).
    """
    if example is not None:
        kw["examples"] = [example]
    return Field(description=description, **kw)


def invalid_value(detail: str, subkey: Sequence[int | str] = ()) -> PydanticCustomError:
    """A pydantic error carrying pamcert's message (and an optional sub-key, e.g. a list index).

    Raise it from a validator: :func:`pamcert.design.problems.error_problems` reports ``detail``
    verbatim at the key of the value, extended by ``subkey`` (``("1",)`` →
    ``constraints.r_max.1``).

    Parameters
    ----------
    detail : str
        The message, e.g. ``"must be > 0, got -1"``.
    subkey : sequence of int or str
        Parts appended to the key of the value.
    """
    return PydanticCustomError(
        "pamcert", "{detail}", {"detail": detail, "subkey": ".".join(str(s) for s in subkey)}
    )


def is_number(x: object) -> bool:
    """True for an int or float that is not a bool.

    Examples
    --------
    >>> is_number(1.5), is_number(True), is_number("1")
    (True, False, False)
    """
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _quantity_schema(kind: str, positive: bool, maximum: float | None) -> dict[str, Any]:
    si = KINDS[kind][1] or "dimensionless"
    num: dict[str, Any] = {"type": "number", "description": f"SI value in {si}"}
    if positive:
        num["exclusiveMinimum"] = 0
    if maximum is not None:
        num["maximum"] = maximum
    return {
        "anyOf": [
            num,
            {
                "type": "string",
                "maxLength": MAX_QUANTITY_CHARS,
                "pattern": NUMBER_PATTERN,
                "description": f'number and unit, e.g. "{KINDS[kind][2]}"',
            },
        ]
    }


def _check_quantity(
    value: Any, kind: str, positive: bool, maximum: float | None, maximum_text: str | None
) -> float:
    x = to_si(value, kind)
    if positive and not x > 0:
        raise QuantityError(f"must be > 0, got {describe_value(value)}")
    if maximum is not None and x > maximum:
        limit = maximum_text or f"{maximum:g}"
        raise QuantityError(f"must be at most {limit}, got {describe_value(value)}")
    return x


def quantity_type(
    kind: str,
    *,
    positive: bool = True,
    maximum: float | None = None,
    maximum_text: str | None = None,
) -> Any:
    """An annotated pydantic type for a quantity of ``kind``; validates to an SI float.

    Parameters
    ----------
    kind : str
        A :data:`pamcert.design.units.KINDS` key, e.g. ``"angular_rate"``.
    positive : bool
        Require > 0 (the default: bounds and physical parameters are positive).
    maximum : float, optional
        Largest SI value accepted; ``maximum_text`` is how the message shows it (``"1 s"``).
    maximum_text : str, optional
        See ``maximum``.

    Returns
    -------
    typing.Annotated
        ``float`` with its validator, JSON schema and :class:`Expect` marker.

    Examples
    --------
    >>> class M(StrictModel):
    ...     T: quantity_type("time")
    >>> M(T="10 ms").T
    0.01
    """

    def validate(value: Any) -> float:
        try:
            return _check_quantity(value, kind, positive, maximum, maximum_text)
        except QuantityError as exc:
            raise invalid_value(exc.message) from None

    return Annotated[
        float,
        PlainValidator(validate),
        WithJsonSchema(_quantity_schema(kind, positive, maximum)),
        Expect(expected_text(kind)),
    ]


def quantity_list_type(
    kinds: Sequence[str], example: Sequence[Any], *, positive: bool = True
) -> Any:
    """Annotated type for a fixed-length list of quantities, e.g. ``[angle, angular rate]``.

    Validates to a tuple of SI floats; an error in item ``i`` is reported at ``key.i``.

    Parameters
    ----------
    kinds : sequence of str
        The :data:`~pamcert.design.units.KINDS` of the items, in order.
    example : sequence
        A valid list as written, shown in messages.
    positive : bool
        Require every item > 0.
    """
    n = len(kinds)
    nouns = ", ".join(expected_text(k).split(" such as ")[0].split(" ", 1)[1] for k in kinds)
    want = f"a list [{nouns}] such as {describe_value(list(example))}"

    def validate(value: Any) -> tuple[float, ...]:
        return quantity_list(value, kinds, want, positive=positive)

    schema = {
        "type": "array",
        "prefixItems": [_quantity_schema(k, positive, None) for k in kinds],
        "minItems": n,
        "maxItems": n,
    }
    return Annotated[tuple, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def quantity_array_type(
    kind: str, example: Sequence[Any], *, positive: bool = True, max_items: int = 1000
) -> Any:
    """Annotated type for a list of 1 to ``max_items`` quantities of one ``kind``.

    Validates to a tuple of SI floats; an error in item ``i`` is reported at ``key.i``.

    Parameters
    ----------
    kind : str
        The :data:`~pamcert.design.units.KINDS` of every item.
    example : sequence
        A valid list as written, shown in messages.
    positive : bool
        Require every item > 0.
    max_items : int
        Longest list accepted.

    Examples
    --------
    >>> class M(StrictModel):
    ...     t: quantity_array_type("time", ["0 s", "2 s"], positive=False)
    >>> M(t=["0 s", "500 ms"]).t
    (0.0, 0.5)
    """
    noun = expected_text(kind).split(" such as ")[0].split(" ", 1)[1]
    want = f"a list of 1 to {max_items} {noun} values such as {describe_value(list(example))}"

    def validate(value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or not 1 <= len(value) <= max_items:
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        return quantity_list(value, (kind,) * len(value), want, positive=positive)

    schema = {"type": "array", "items": _quantity_schema(kind, positive, None),
              "minItems": 1, "maxItems": max_items}
    return Annotated[tuple, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def quantity_list(
    value: Any, kinds: Sequence[str], want: str, *, positive: bool = True
) -> tuple[float, ...]:
    """Validator body of a list of ``len(kinds)`` quantities: a tuple of SI floats.

    Parameters
    ----------
    value
        The value as written.
    kinds : sequence of str
        The kinds of the items.
    want : str
        What the key expects, for the message of a wrong shape.
    positive : bool
        Require every item > 0.

    Raises
    ------
    pydantic_core.PydanticCustomError
        :func:`invalid_value` with ``expected {want}`` for a wrong shape, or the item's message
        at sub-key ``i`` for a bad item ``i``.
    """
    if not isinstance(value, list) or len(value) != len(kinds):
        raise invalid_value(f"expected {want}, got {describe_value(value)}")
    out = []
    for i, (item, kind) in enumerate(zip(value, kinds, strict=True)):
        try:
            out.append(_check_quantity(item, kind, positive, None, None))
        except QuantityError as exc:
            raise invalid_value(exc.message, (i,)) from None
    return tuple(out)


def number_list_type(n: int, example: Sequence[float]) -> Any:
    """Annotated type for a list of exactly ``n`` finite plain numbers; validates to a tuple.

    Parameters
    ----------
    n : int
        The length of the list.
    example : sequence of float
        A valid list, shown in messages (item ``i`` in the message of a bad item ``i``).
    """
    want = f"a list of {n} numbers such as {describe_value(list(example))}"

    def validate(value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != n:
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        out = []
        for i, item in enumerate(value):
            x = finite_number(item)
            if x is None:
                why = " (not a finite number)" if is_number(item) else ""
                raise invalid_value(
                    f"expected a plain number such as {example[i]}, got {describe_value(item)}"
                    f"{why}",
                    (i,),
                )
            out.append(x)
        return tuple(out)

    schema = {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}
    return Annotated[tuple, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def positive_int_type(example: int, *, maximum: int | None = None) -> Any:
    """Annotated type for an integer >= 1 (and <= ``maximum``); 8.5, 8.0, "8" and true rejected.

    Parameters
    ----------
    example : int
        Shown in messages.
    maximum : int, optional
        Largest value accepted.
    """
    want = f"a positive integer such as {example}"

    def validate(value: Any) -> int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        if value < 1:
            raise invalid_value(f"must be >= 1, got {value}")
        if maximum is not None and value > maximum:
            raise invalid_value(f"must be at most {maximum}, got {value}")
        return value

    schema: dict[str, Any] = {"type": "integer", "minimum": 1}
    if maximum is not None:
        schema["maximum"] = maximum
    return Annotated[int, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def choice_type(options: Sequence[str]) -> Any:
    """Annotated type for one of a few strings.

    Parameters
    ----------
    options : sequence of str
        The strings accepted, in the order messages list them.
    """
    want = "one of " + ", ".join(f'"{o}"' for o in options)

    def validate(value: Any) -> str:
        if not isinstance(value, str) or value not in options:
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        return value

    schema = {"type": "string", "enum": list(options)}
    return Annotated[str, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def choice_list_type(options: Sequence[str]) -> Any:
    """Annotated type for a list of distinct strings, each one of ``options``.

    Validates to a tuple of str; an error in item ``i`` is reported at ``key.i``.

    Examples
    --------
    >>> class M(StrictModel):
    ...     x: choice_list_type(("a", "b"))
    >>> M(x=["b"]).x
    ('b',)
    """
    want = "a list of distinct names from " + ", ".join(f'"{o}"' for o in options)

    def validate(value: Any) -> tuple[str, ...]:
        if not isinstance(value, list):
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        seen: list[str] = []
        for i, item in enumerate(value):
            if not isinstance(item, str) or item not in options:
                raise invalid_value(f"expected one of {', '.join(repr(o) for o in options)}, "
                                    f"got {describe_value(item)}", (i,))
            if item in seen:
                raise invalid_value(f"{item!r} is listed twice", (i,))
            seen.append(item)
        return tuple(seen)

    schema = {"type": "array", "items": {"type": "string", "enum": list(options)},
              "uniqueItems": True}
    return Annotated[tuple, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def text_type(*, max_length: int = 2000, nonempty: bool = False) -> Any:
    """Annotated type for a string (optionally non-blank).

    Parameters
    ----------
    max_length : int
        Longest string accepted, in characters.
    nonempty : bool
        Reject an empty or blank string.
    """
    want = "a non-empty string" if nonempty else "a string"

    def validate(value: Any) -> str:
        if not isinstance(value, str):
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        if nonempty and not value.strip():
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        if len(value) > max_length:
            raise invalid_value(f"must be at most {max_length} characters, got {len(value)}")
        return value

    schema: dict[str, Any] = {"type": "string", "maxLength": max_length}
    if nonempty:
        schema["minLength"] = 1
    return Annotated[str, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def _weight_matrix(value: Any, n: int, want: str) -> np.ndarray:
    """Validator body of :func:`weight_matrix_type`: a read-only n x n SPD matrix."""
    if is_number(value):
        s = finite_number(value)
        if s is None:
            raise invalid_value(f"expected {want}, got {describe_value(value)} (not finite)")
        if not s > 0:
            raise invalid_value(f"must be positive definite: s·I{n} needs s > 0, got {value}")
        M = s * np.eye(n)
    elif isinstance(value, list) and len(value) == n and all(is_number(v) for v in value):
        d = [finite_number(v) for v in value]
        for i, di in enumerate(d):
            if di is None:
                raise invalid_value(f"expected a finite number, got {value[i]}", (i,))
            if not di > 0:
                raise invalid_value(
                    f"diagonal entry must be > 0 (positive definite), got {value[i]}", (i,)
                )
        M = np.diag(np.array(d, dtype=float))
    elif (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(r, list) and len(r) == n for r in value)
    ):
        M = np.empty((n, n))
        for i, row in enumerate(value):
            for j, v in enumerate(row):
                x = finite_number(v)
                if x is None:
                    raise invalid_value(
                        f"expected a finite number, got {describe_value(v)}", (i, j)
                    )
                M[i, j] = x
        asym = np.abs(M - M.T)
        if asym.max() > 0:
            i, j = np.unravel_index(int(np.argmax(asym)), asym.shape)
            raise invalid_value(
                f"must be symmetric: entry [{i}][{j}] = {M[i, j]:g} but [{j}][{i}] = "
                f"{M[j, i]:g}"
            )
        lam = float(np.linalg.eigvalsh(M).min())
        if not lam > 0:
            raise invalid_value(
                f"must be positive definite: its smallest eigenvalue is {lam:.6g} (need > 0)"
            )
    else:
        shape = ""
        if isinstance(value, list):
            shape = f" (a list of {len(value)} items)"
        raise invalid_value(f"expected {want}, got {describe_value(value)}{shape}")
    M.setflags(write=False)
    return M


def weight_matrix_type(n: int, example: str) -> Any:
    """Annotated type for an MPC weight: scalar s (s I), n diagonal entries, or n x n SPD.

    Validates to a read-only ``(n, n)`` numpy array.

    Parameters
    ----------
    n : int
        The size of the matrix.
    example : str
        A valid value as written, shown in messages.
    """
    want = (
        f"a number s > 0 (s·I{n}), a list of {n} positive diagonal entries, "
        f"or a symmetric positive definite {n}x{n} matrix (list of {n} rows), such as {example}"
    )

    def validate(value: Any) -> np.ndarray:
        return _weight_matrix(value, n, want)

    schema = {
        "anyOf": [
            {"type": "number", "exclusiveMinimum": 0},
            {
                "type": "array",
                "items": {"type": "number", "exclusiveMinimum": 0},
                "minItems": n,
                "maxItems": n,
            },
            {
                "type": "array",
                "items": {
                    "type": "array",
                    "items": {"type": "number"},
                    "minItems": n,
                    "maxItems": n,
                },
                "minItems": n,
                "maxItems": n,
            },
        ]
    }
    return Annotated[Any, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def frequency_type() -> Any:
    """Annotated type for a frequency in Hz (:func:`pamcert.design.units.parse_frequency`)."""

    def validate(value: Any) -> float:
        try:
            return parse_frequency(value)
        except QuantityError as exc:
            raise invalid_value(exc.message) from None

    schema = {"anyOf": [{"type": "number", "minimum": 0}, {"type": "string"}]}
    return Annotated[float, PlainValidator(validate), WithJsonSchema(schema)]


def expression_type(max_length: int) -> Any:
    """Annotated type for the text of an expression (a string) or a number, kept as written.

    Only the type is checked here: the caller vets the expression itself
    (:func:`pamcert.design.expr.parse_expression`), where it can name the scenario.

    Parameters
    ----------
    max_length : int
        Longest text, for the JSON schema.
    """

    def validate(value: Any) -> str | int | float:
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise invalid_value(f"expected an expression such as \"2*sin(t/20)\" (a string) or "
                                f"a number, got {describe_value(value)}")
        return value

    schema = {"anyOf": [{"type": "string", "maxLength": max_length}, {"type": "number"}]}
    return Annotated[Any, PlainValidator(validate), WithJsonSchema(schema)]


def nonnegative_number_type() -> Any:
    """Annotated type for a finite plain number >= 0 (e.g. a controller gain)."""

    def validate(value: Any) -> float:
        x = finite_number(value)
        if x is None or x < 0:
            raise invalid_value(f"expected a finite plain number >= 0, got "
                                f"{describe_value(value)}")
        return x

    return Annotated[float, PlainValidator(validate),
                     WithJsonSchema({"type": "number", "minimum": 0})]


def seed_type() -> Any:
    """Annotated type for a random seed: an integer with 0 <= seed < 2**63."""

    def validate(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < 0 \
                or value >= 2**63:
            raise invalid_value(f"expected an integer seed >= 0, got {describe_value(value)}")
        return int(value)

    return Annotated[int, PlainValidator(validate),
                     WithJsonSchema({"type": "integer", "minimum": 0})]
