"""Design files (schema 1): read, parse, validate -> :class:`pamcert.design.types.Design`.

The load & validate stage of the pipeline. A design file is TOML (read with :mod:`tomllib`),
at most :data:`MAX_FILE_BYTES`, validated by pydantic v2 models that reject unknown keys.
Every physical quantity is a number in SI units or a string with a unit (``"15 deg"``,
``"1 kPa"``, ``"10 ms"``, ``"30 deg/s"``, ``"100 deg/s^2"``) read by
:func:`pamcert.design.units.to_si`; angles come out in radians. All problems of a file are reported
together in one :class:`~pamcert.errors.DesignFileError` whose message lists each one as
``key.path: expected ..., got ...``; its ``key`` and ``line`` are those of the first problem
in the file.

Public API
----------
load_design(path) -> Design
parse_design_text(text, path="<string>") -> Design
design_json_schema() -> dict
EXAMPLE_DESIGN : str
scan_key_lines(text) -> dict[str, int]
flatten_values(data) -> dict[str, object]
validation_error_to_design_error(err, *, path, key_prefix="", key_lines=None, model=None)
error_problems(err, *, key_prefix="", model=None) -> list[(key, message)]
problems_to_error(problems, *, path, key_lines=None) -> DesignFileError
quantity_type(kind, ...), quantity_list_type(...), number_list_type(...), positive_int_type(...),
choice_type(...), text_type(...), StrictModel, Expect   (building blocks for other validators)

Examples
--------
>>> d = parse_design_text(EXAMPLE_DESIGN, path="example.toml")
>>> round(d.constraints.s1_max, 6), d.T, d.plant.p0
(0.261799, 0.01, 1000.0)
>>> d.source.key_lines["constraints.s1_max"] > d.source.key_lines["constraints"]
True
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import difflib
import functools
import hashlib
import math
import os
import re
import stat
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, get_args, get_origin

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PlainValidator, ValidationError, WithJsonSchema
from pydantic_core import PydanticCustomError

from pamcert.design.types import (
    Constraints,
    Design,
    Gains,
    MPCSettings,
    Plant,
    Requirements,
    Source,
    TrackingDifferentiator,
)
from pamcert.design.units import (
    KINDS,
    MAX_QUANTITY_CHARS,
    NUMBER_TEXT,
    QuantityError,
    describe_value,
    expected_text,
    finite_number,
)
from pamcert.design.units import to_si as _to_si
from pamcert.errors import DesignFileError

__all__ = [
    "EXAMPLE_DESIGN",
    "MAX_FILE_BYTES",
    "SCHEMA_VERSION",
    "Expect",
    "StrictModel",
    "choice_type",
    "design_json_schema",
    "error_problems",
    "flatten_values",
    "load_design",
    "number_list_type",
    "parse_design_text",
    "positive_int_type",
    "invalid_value",
    "problems_to_error",
    "quantity_list",
    "quantity_list_type",
    "quantity_type",
    "scan_key_lines",
    "text_type",
    "validation_error_to_design_error",
]

#: Largest design file accepted, in bytes (1 MiB).
MAX_FILE_BYTES = 1024 * 1024
#: The design-file format version this module reads.
SCHEMA_VERSION = 1
#: Deepest nesting (parts of a key path, arrays, inline tables) and longest inline array
#: accepted; the scanner rejects more before tomllib sees it. The schema needs depth 5 and
#: arrays of 8.
_MAX_DEPTH = 64
_MAX_ARRAY_ITEMS = 1000

_NUMBER_PATTERN = rf"^\s*{NUMBER_TEXT}\s*\S.*$"


# --------------------------------------------------------------------------------------------
# Building blocks: annotated field types with their own validators, messages and JSON schema
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Expect:
    """Annotation marker: what a key expects, for "missing key" messages."""

    text: str


def invalid_value(detail: str, subkey: Sequence[int | str] = ()) -> PydanticCustomError:
    """A pydantic error carrying pamcert's message (and an optional sub-key, e.g. a list index).

    Raise it from a validator: :func:`error_problems` reports ``detail`` verbatim at the key of
    the value, extended by ``subkey`` (``("1",)`` → ``constraints.r_max.1``).
    """
    return PydanticCustomError(
        "pamcert", "{detail}", {"detail": detail, "subkey": ".".join(str(s) for s in subkey)}
    )


def _is_number(x: Any) -> bool:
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
                "pattern": _NUMBER_PATTERN,
                "description": f'number and unit, e.g. "{KINDS[kind][2]}"',
            },
        ]
    }


def _check_quantity(
    value: Any, kind: str, positive: bool, maximum: float | None, maximum_text: str | None
) -> float:
    x = _to_si(value, kind)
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


def quantity_list(
    value: Any, kinds: Sequence[str], want: str, *, positive: bool = True
) -> tuple[float, ...]:
    """Validator body of a list of ``len(kinds)`` quantities: a tuple of SI floats.

    Raises :func:`invalid_value` with ``expected {want}`` for a wrong shape, or the item's
    message at sub-key ``i`` for a bad item ``i``.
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
    """Annotated type for a list of exactly ``n`` finite plain numbers; validates to a tuple."""
    want = f"a list of {n} numbers such as {describe_value(list(example))}"

    def validate(value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != n:
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        out = []
        for i, item in enumerate(value):
            x = finite_number(item)
            if x is None:
                why = " (not a finite number)" if _is_number(item) else ""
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
    """Annotated type for an integer >= 1 (and <= ``maximum``); 8.5, 8.0, "8" and true rejected."""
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
    """Annotated type for one of a few strings."""
    want = "one of " + ", ".join(f'"{o}"' for o in options)

    def validate(value: Any) -> str:
        if not isinstance(value, str) or value not in options:
            raise invalid_value(f"expected {want}, got {describe_value(value)}")
        return value

    schema = {"type": "string", "enum": list(options)}
    return Annotated[str, PlainValidator(validate), WithJsonSchema(schema), Expect(want)]


def text_type(*, max_length: int = 2000, nonempty: bool = False) -> Any:
    """Annotated type for a string (optionally non-blank)."""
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


def _weight_matrix_type(n: int, example: str) -> Any:
    """Annotated type for an MPC weight: scalar s (s I), n diagonal entries, or n x n SPD."""
    want = (
        f"a number s > 0 (s·I{n}), a list of {n} positive diagonal entries, "
        f"or a symmetric positive definite {n}x{n} matrix (list of {n} rows), such as {example}"
    )

    def validate(value: Any) -> np.ndarray:
        if _is_number(value):
            s = finite_number(value)
            if s is None:
                raise invalid_value(f"expected {want}, got {describe_value(value)} (not finite)")
            if not s > 0:
                raise invalid_value(f"must be positive definite: s·I{n} needs s > 0, got {value}")
            M = s * np.eye(n)
        elif isinstance(value, list) and len(value) == n and all(_is_number(v) for v in value):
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


def _schema_version(value: Any) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise invalid_value(f"expected the integer {SCHEMA_VERSION}, got {describe_value(value)}")
    if value != SCHEMA_VERSION:
        raise invalid_value(
            f"unsupported schema {value}: this version of pamcert reads schema {SCHEMA_VERSION}"
        )
    return value


class StrictModel(BaseModel):
    """Base of every design-file model: unknown keys rejected, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def _f(description: str, example: Any = None, **kw: Any) -> Any:
    """Field with a description and (optionally) an example."""
    if example is not None:
        kw["examples"] = [example]
    return Field(description=description, **kw)


# --------------------------------------------------------------------------------------------
# Schema 1
# --------------------------------------------------------------------------------------------

Length = quantity_type("length")
Pressure = quantity_type("pressure")
Mass = quantity_type("mass")
Acceleration = quantity_type("acceleration")
Time = quantity_type("time")
Angle = quantity_type("angle")
AngularRate = quantity_type("angular_rate")
AngularAcceleration = quantity_type("angular_acceleration")
AngularJerk = quantity_type("angular_jerk")
PositiveNumber = quantity_type("dimensionless")
SamplingPeriod = quantity_type("time", maximum=1.0, maximum_text="1 s")
TrackingBounds = quantity_list_type(("angle", "angular_rate"), ["20 deg", "50 deg/s"])
ESOBounds = quantity_list_type(
    ("angle", "angular_rate", "angular_acceleration"), ["1 deg", "10 deg/s", "100 deg/s^2"]
)
TrackingGains = number_list_type(2, [70, 10])
ESOGains = number_list_type(3, [150, 550, 100])
PositiveInteger = positive_int_type(8)
Horizon = positive_int_type(5, maximum=50)
StateWeight = _weight_matrix_type(8, "1")
InputWeight = _weight_matrix_type(4, "0.5")
Formulation = choice_type(("sound", "paper"))
InitialState = choice_type(("reconstructed", "oracle"))
Name = text_type(max_length=200, nonempty=True)
Text = text_type()


class DesignSection(StrictModel):
    """[design]: what the design is."""

    name: Name = _f(
        "Short name of the design, used in reports.", "paper-table2"
    )
    description: Text = _f(
        "Free text (optional).", "Table 2 gains of Xu et al. 2025", default=""
    )


class PlantSection(StrictModel):
    """[plant]: parameters of the pneumatic-muscle manipulator, eq. (1) (MATH.md §1)."""

    R: Length = _f("Moment arm R̃: a length (SI: m). Number in m or string with unit.", "0.1 m")
    l: Length = _f("Driving-link length l̃: a length (SI: m).", "0.3 m")  # noqa: E741
    L0: Length = _f("PAM rest length L0: a length (SI: m).", "0.3 m")
    b: Length = _f("Rayon (fibre) length b: a length (SI: m); 3 L0² − b² must be > 0.", "0.3 m")
    p0: Pressure = _f("Preload pressure p0: a pressure (SI: Pa).", "1 kPa")
    m: Mass = _f("Mass m: a mass (SI: kg).", "1 kg")
    g: Acceleration = _f(
        "Gravitational acceleration g (SI: m/s^2); optional, default 9.8.", "9.8 m/s^2", default=9.8
    )
    k0: PositiveNumber = _f("Valve gain k0: a plain number > 0.", 100)
    N: PositiveInteger = _f("Number of fibre turns N: a positive integer.", 8)


class SamplingSection(StrictModel):
    """[sampling]: the discrete-time controller."""

    T: SamplingPeriod = _f("Sampling period T: a time (SI: s), 0 < T <= 1 s.", "10 ms")


class ConstraintsSection(StrictModel):
    """[constraints]: bounds of MATH.md §1 and §6 (all > 0)."""

    s1_max: Angle = _f("Bound s̄1 on |θ|: an angle (SI: rad).", "15 deg")
    s2_max: AngularRate = _f("Bound s̄2 on |θ'|: an angular rate (SI: rad/s).", "30 deg/s")
    u_max: PositiveNumber = _f("Bound ū on |u|: a plain number (valve command).", 1000)
    w_max: AngularAcceleration = _f(
        "Bound w̄d on |w_d|: an angular acceleration (SI: rad/s^2); optional, default: "
        "kw s̄1² ū + (g/l̃) sin s̄1 from the model (MATH.md §1).",
        10,
        default=None,
    )
    r_max: TrackingBounds = _f(
        "Bounds [r̄1, r̄2] on the tracking error r = (v1 − ŝ1, v2 − ŝ2): "
        "[angle (rad), angular rate (rad/s)].",
        ["20 deg", "50 deg/s"],
    )
    eps_max: ESOBounds = _f(
        "Bounds [hε1, hε2, hε3] on the ESO errors ε: "
        "[angle (rad), angular rate (rad/s), angular acceleration (rad/s^2)].",
        ["1 deg", "10 deg/s", "100 deg/s^2"],
    )
    dw_max: AngularJerk = _f(
        "Bound Δ̄d on the disturbance rate |Δd|: an angular jerk (SI: rad/s^3); optional: "
        "when absent Δd is neglected, as in the paper (MATH.md correction 2).",
        "1000 deg/s^3",
        default=None,
    )


class GainsSection(StrictModel):
    """[gains]: the candidate gains (plain numbers, SI)."""

    k: TrackingGains = _f(
        "Tracking gains [k1, k2] (SI: per rad, per rad/s).", [70, 10]
    )
    beta: ESOGains = _f(
        "ESO gains [β1, β2, β3] (SI: 1/s, 1/s^2, 1/s^3).", [150, 550, 100]
    )


class TDSection(StrictModel):
    """[td]: Han's tracking differentiator (MATH.md §10)."""

    r: AngularAcceleration = _f(
        "TD speed r_s: an angular acceleration (SI: rad/s^2).", "100 deg/s^2"
    )
    h0: Time = _f(
        "TD filter step h0: a time (SI: s); optional, default T.", "10 ms", default=None
    )


class MPCSection(StrictModel):
    """[mpc]: the receding-horizon problem (MATH.md §9)."""

    horizon: Horizon = _f(
        "Prediction horizon Ts: an integer, 1 <= Ts <= 50.", 5
    )
    Q: StateWeight = _f(
        "State weight Q (8x8, symmetric positive definite): a scalar s (s·I8), "
        "8 diagonal entries, or 8 rows of 8.",
        1,
    )
    R: InputWeight = _f(
        "Input weight R (4x4, symmetric positive definite): a scalar s (s·I4), "
        "4 diagonal entries, or 4 rows of 4.",
        0.5,
    )
    formulation: Formulation = _f(
        'MPC constraint rows: "sound" (MATH.md corrections 3-5) or "paper" (as printed); '
        'default "sound".',
        "sound",
        default="sound",
    )
    initial_state: InitialState = _f(
        'Initial ζ of the MPC: "reconstructed" (implementable) or "oracle" (true ε, as the '
        'paper assumes); default "reconstructed".',
        "reconstructed",
        default="reconstructed",
    )


class RequirementsSection(StrictModel):
    """[requirements]: optional performance requirements, used by later stages."""

    tracking_error_max: Angle = _f(
        "Largest acceptable |tracking error|: an angle (SI: rad); optional.",
        "0.05 deg",
        default=None,
    )
    settle_time: Time = _f(
        "Time after which the tracking requirement applies: a time (SI: s); optional.",
        "10 s",
        default=None,
    )


class DesignFileModel(StrictModel):
    """A pamcert design file, schema 1 (TOML). Quantities: SI numbers or strings with a unit."""

    schema_version: Annotated[
        int,
        PlainValidator(_schema_version),
        WithJsonSchema({"type": "integer", "const": SCHEMA_VERSION}),
        Expect(f"schema = {SCHEMA_VERSION} (the design-file format version)"),
    ] = Field(alias="schema", description="Design-file format version: 1.", examples=[1])
    design: DesignSection = _f("[design] table: name and description.")
    plant: PlantSection = _f("[plant] table: plant parameters of eq. (1).")
    sampling: SamplingSection = _f("[sampling] table: sampling period.")
    constraints: ConstraintsSection = _f("[constraints] table: bounds.")
    gains: GainsSection = _f("[gains] table: candidate gains.")
    td: TDSection = _f("[td] table: tracking differentiator.")
    mpc: MPCSection = _f("[mpc] table: MPC settings.")
    requirements: RequirementsSection = Field(
        default_factory=RequirementsSection,
        description="[requirements] table (optional): performance requirements.",
    )
    scenario: list[dict[str, Any]] | None = Field(
        default=None,
        description="[[scenario]] tables (optional): simulation scenarios, validated by the "
        "simulation stage (pamcert.design.scenario).",
    )
    monte_carlo: dict[str, Any] | None = Field(
        default=None,
        description="[monte_carlo] table (optional): validated by the simulation stage.",
    )


# --------------------------------------------------------------------------------------------
# Key lines and values as written
# --------------------------------------------------------------------------------------------


class _ScanError(Exception):
    pass


class _TooLarge(Exception):
    """Nesting deeper than :data:`_MAX_DEPTH` or an array longer than :data:`_MAX_ARRAY_ITEMS`."""

    def __init__(self, message: str, key: str, line: int) -> None:
        self.message = message
        self.key = key[:80]
        self.line = line
        super().__init__(message)

    @classmethod
    def too_deep(cls, key: str, line: int) -> _TooLarge:
        """The error for ``key`` nested too deeply (named by its first three parts)."""
        return cls(
            f"nested more than {_MAX_DEPTH} levels deep (tables, dotted keys, arrays or inline "
            "tables); a design file needs at most a few",
            ".".join(key.split(".", 3)[:3]),
            line,
        )


_WS_RE = re.compile(r"[ \t\r]*")
_PLAIN_VALUE_RE = re.compile(r"[^,\]}#\n]*")
_BASIC_STRING_RE = re.compile(r'"((?:[^"\\\n]|\\[^\n])*)"')
_LITERAL_STRING_RE = re.compile(r"'([^'\n]*)'")
_MULTILINE_BASIC_END_RE = re.compile(r'\\.|"""', re.DOTALL)
_ESCAPE_RE = re.compile(r"\\(u[0-9A-Fa-f]{4}|U[0-9A-Fa-f]{8}|.)", re.DOTALL)
_ESCAPES = {"b": "\b", "t": "\t", "n": "\n", "f": "\f", "r": "\r", '"': '"', "\\": "\\"}


def _unescape(m: re.Match[str]) -> str:
    code = m.group(1)
    if len(code) > 1:
        try:
            return chr(int(code[1:], 16))
        except (ValueError, OverflowError):
            return code
    return _ESCAPES.get(code, code)


class _KeyLineScanner:
    """A small scanner of TOML text that records the line of every dotted key path.

    It runs before :mod:`tomllib` and raises :class:`_TooLarge` for a key path or a value nested
    deeper than :data:`_MAX_DEPTH`, or an array longer than :data:`_MAX_ARRAY_ITEMS` (tomllib is
    quadratic in the length of a dotted key and recursive in nested arrays).
    """

    _BARE = re.compile(r"[A-Za-z0-9_-]+")

    def __init__(self, text: str) -> None:
        self.s = text
        self.n = len(text)
        self.i = 0
        self.line = 1
        self.lines: dict[str, int] = {}
        self.duplicates: list[tuple[str, int]] = []
        self.arrays: dict[str, int] = {}
        self.explicit: set[str] = set()
        self.too_large: _TooLarge | None = None

    # -- low level
    def peek(self, k: int = 0) -> str:
        j = self.i + k
        return self.s[j] if j < self.n else ""

    def goto(self, j: int) -> None:
        self.line += self.s.count("\n", self.i, j)
        self.i = j

    def skip_ws(self) -> None:
        self.i = _WS_RE.match(self.s, self.i).end()  # type: ignore[union-attr]

    def skip_line(self) -> None:
        j = self.s.find("\n", self.i)
        self.i = self.n if j < 0 else j

    def skip_ws_nl_comments(self) -> None:
        while True:
            self.skip_ws()
            c = self.peek()
            if c == "#":
                self.skip_line()
            elif c == "\n":
                self.i += 1
                self.line += 1
            else:
                return

    def record(self, key: str, line: int) -> None:
        """Record an explicitly defined key (a second definition is a duplicate)."""
        if key in self.explicit:
            self.duplicates.append((key, line))
            return
        self.explicit.add(key)
        self.lines.setdefault(key, line)

    def check_depth(self, key: str) -> str:
        """``key``, unless it has more than :data:`_MAX_DEPTH` parts."""
        if key.count(".") >= _MAX_DEPTH:
            raise _TooLarge.too_deep(key, self.line)
        return key

    # -- pieces
    def string(self) -> str:
        s, i = self.s, self.i
        q = s[i]
        if s.startswith(q * 3, i):
            if q == "'":
                end = s.find("'''", i + 3)
            else:
                end, pos = -1, i + 3
                while (m := _MULTILINE_BASIC_END_RE.search(s, pos)) is not None:
                    if m.group() == '"""':
                        end = m.start()
                        break
                    pos = m.end()
            if end < 0:
                raise _ScanError("unterminated string")
            stop = end + 3
            while stop < end + 5 and s.startswith(q, stop):  # up to two quotes of content
                stop += 1
            self.goto(stop)
            return s[i + 3 : end]
        m = (_BASIC_STRING_RE if q == '"' else _LITERAL_STRING_RE).match(s, i)
        if m is None:
            raise _ScanError("unterminated string")
        self.i = m.end()
        text = m.group(1)
        return _ESCAPE_RE.sub(_unescape, text) if q == '"' and "\\" in text else text

    def key(self, prefix: str = "") -> list[str]:
        """The parts of a (dotted) key; ``prefix`` is the path it extends, for messages."""
        parts = []
        while True:
            self.skip_ws()
            if self.peek() in ('"', "'"):
                parts.append(self.string())
            else:
                m = self._BARE.match(self.s, self.i)
                if not m:
                    raise _ScanError("bad key")
                parts.append(m.group())
                self.i = m.end()
            if len(parts) > _MAX_DEPTH:
                raise _TooLarge.too_deep(".".join([prefix, *parts][not prefix :]), self.line)
            self.skip_ws()
            if self.peek() == ".":
                self.i += 1
                continue
            return parts

    def value(self, key: str) -> None:
        """Skip the value of ``key``, recording its array items and inline-table keys."""
        self.check_depth(key)
        self.skip_ws()
        c = self.peek()
        if c in ('"', "'"):
            self.string()
        elif c == "[":
            self.i += 1
            idx = 0
            while True:
                self.skip_ws_nl_comments()
                if self.peek() == "]":
                    self.i += 1
                    return
                if not self.peek():
                    raise _ScanError("unterminated array")
                if idx == _MAX_ARRAY_ITEMS:
                    raise _TooLarge(
                        f"an array of more than {_MAX_ARRAY_ITEMS} items; no design-file key "
                        "takes more than a few", key, self.line,
                    )
                sub = f"{key}.{idx}"
                self.record(sub, self.line)
                self.value(sub)
                idx += 1
                self.skip_ws_nl_comments()
                if self.peek() == ",":
                    self.i += 1
                elif self.peek() != "]":
                    raise _ScanError("bad array")
        elif c == "{":
            self.i += 1
            while True:
                self.skip_ws()
                if self.peek() == "}":
                    self.i += 1
                    return
                parts = self.key(key)
                sub = self.check_depth(".".join([key, *parts]))
                for j in range(1, len(parts)):
                    self.lines.setdefault(".".join([key, *parts[:j]]), self.line)
                self.record(sub, self.line)
                if self.peek() != "=":
                    raise _ScanError("expected =")
                self.i += 1
                self.value(sub)
                self.skip_ws()
                if self.peek() == ",":
                    self.i += 1
                elif self.peek() != "}":
                    raise _ScanError("bad inline table")
        else:
            end = _PLAIN_VALUE_RE.match(self.s, self.i).end()  # type: ignore[union-attr]
            if end == self.i:
                raise _ScanError("missing value")
            self.i = end

    def resolve(self, parts: list[str]) -> str:
        """Dotted path of a header, with the current index of each array of tables on it."""
        path = ""
        for p in parts:
            path = f"{path}.{p}" if path else p
            if path in self.arrays:
                path = f"{path}.{self.arrays[path]}"
        return path

    def header(self) -> str:
        line = self.line
        self.i += 1
        is_array = self.peek() == "["
        if is_array:
            self.i += 1
        parts = self.key()
        if is_array:
            if not (self.peek() == "]" and self.peek(1) == "]"):
                raise _ScanError("bad header")
            self.i += 2
            parent = self.resolve(parts[:-1])
            base = f"{parent}.{parts[-1]}" if parent else parts[-1]
            idx = self.arrays.get(base, -1) + 1
            self.arrays[base] = idx
            self.lines.setdefault(base, line)
            prefix = f"{base}.{idx}"
            self.lines.setdefault(prefix, line)
        else:
            if self.peek() != "]":
                raise _ScanError("bad header")
            self.i += 1
            prefix = self.resolve(parts)
            for j in range(1, len(parts)):
                self.lines.setdefault(self.resolve(parts[:j]), line)
            self.record(prefix, line)
        return self.check_depth(prefix)

    def run(self) -> None:
        prefix = ""
        while self.i < self.n:
            start_line = self.line
            try:
                self.skip_ws_nl_comments()
                if not self.peek():
                    return
                if self.peek() == "[":
                    prefix = self.header()
                else:
                    line = self.line
                    parts = self.key(prefix)
                    full = [prefix, *parts] if prefix else parts
                    key = self.check_depth(".".join(full))
                    base = len(full) - len(parts)
                    for j in range(base + 1, len(full)):
                        self.lines.setdefault(".".join(full[:j]), line)
                    self.record(key, line)
                    if self.peek() != "=":
                        raise _ScanError("expected =")
                    self.i += 1
                    self.value(key)
                self.skip_ws()
                if self.peek() == "#":
                    self.skip_line()
            except _ScanError:
                if self.line == start_line or self.peek() != "\n":
                    self.skip_line()


def _scan(text: str) -> _KeyLineScanner:
    """Scan ``text``; too deep a nesting or too long an array stops it (``too_large`` set)."""
    scanner = _KeyLineScanner(text)
    try:
        scanner.run()
    except _TooLarge as exc:
        scanner.too_large = exc
    return scanner


def scan_key_lines(text: str) -> dict[str, int]:
    """Map every dotted key path of a TOML text to its 1-based line.

    Table headers (``[plant]`` → ``"plant"``), arrays of tables (``[[scenario]]`` →
    ``"scenario"``, ``"scenario.0"``, ...), ``key = value`` lines (``"plant.R"``), and the
    items of arrays and inline tables (``"constraints.r_max.1"``). A line scanner, exact for
    well-formed files; on malformed text it skips what it cannot read.

    Examples
    --------
    >>> scan_key_lines('schema = 1\\n[plant]\\nR = "0.1 m"\\n[[scenario]]\\nname = "a"\\n')
    {'schema': 1, 'plant': 2, 'plant.R': 3, 'scenario': 4, 'scenario.0': 4, 'scenario.0.name': 5}
    """
    return _scan(text).lines


def flatten_values(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted key path → value as written (tables are descended into; lists kept and indexed).

    Dates and times are given as ISO strings.

    Examples
    --------
    >>> flatten_values({"constraints": {"s1_max": "15 deg", "r_max": ["20 deg", 1.0]}})
    {'constraints.s1_max': '15 deg', 'constraints.r_max': ['20 deg', 1.0], \
'constraints.r_max.0': '20 deg', 'constraints.r_max.1': 1.0}
    """
    out: dict[str, Any] = {}

    def plain(v: Any) -> Any:
        if isinstance(v, (_dt.date, _dt.time)):
            return v.isoformat()
        if isinstance(v, list):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    def walk(v: Any, key: str, depth: int) -> None:
        if depth > _MAX_DEPTH:
            return
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{key}.{k}" if key else str(k), depth + 1)
        elif isinstance(v, list):
            if not all(isinstance(x, dict) for x in v) or not v:
                out[key] = plain(v)
            for i, x in enumerate(v):
                walk(x, f"{key}.{i}", depth + 1)
        else:
            out[key] = plain(v)

    walk(dict(data), prefix.rstrip("."), 0)  # depth bounded by _MAX_DEPTH
    return out


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


#: Most problems listed in one error message (the count says how many there are).
MAX_PROBLEMS_LISTED = 50


def problems_to_error(
    problems: Iterable[tuple[str, str]],
    *,
    path: str | None,
    key_lines: Mapping[str, int] | None = None,
) -> DesignFileError:
    """One DesignFileError listing every ``(key, message)`` problem, in file order.

    With one problem the message is that problem's; with several it is ``"N problems:"``
    followed by one ``key.path: message (line L)`` line each. ``key`` and ``line`` of the
    error are those of the first problem in the file.

    Examples
    --------
    >>> e = problems_to_error([("plant.N", "expected a positive integer such as 8, got 8.5")],
    ...                       path="d.toml", key_lines={"plant.N": 9})
    >>> str(e)
    'd.toml:9: plant.N: expected a positive integer such as 8, got 8.5'
    """
    lines_of = Source(path="", sha256="", key_lines=dict(key_lines or {})).line_of
    seen: set[tuple[str, str]] = set()
    items: list[tuple[float, int, str, str, int | None]] = []
    for order, (key, msg) in enumerate(problems):
        if (key, msg) in seen:
            continue
        seen.add((key, msg))
        line = lines_of(key)
        items.append((line if line is not None else math.inf, order, key, msg, line))
    if not items:
        raise ValueError("problems_to_error needs at least one problem")
    items.sort()
    _, _, key0, msg0, line0 = items[0]
    if len(items) == 1:
        return DesignFileError(msg0, path=path, key=key0 or None, line=line0)
    lines = [f"{len(items)} problems:"]
    for _, _, key, msg, line in items[:MAX_PROBLEMS_LISTED]:
        where = f" (line {line})" if line is not None else ""
        lines.append(f"  {key or '<file>'}: {msg}{where}")
    if len(items) > MAX_PROBLEMS_LISTED:
        lines.append(f"  ... and {len(items) - MAX_PROBLEMS_LISTED} more")
    return DesignFileError("\n".join(lines), path=path, key=key0 or None, line=line0)


@functools.cache
def _model_fields_by_alias(model: type[BaseModel]) -> dict[str, Any]:
    return {(f.alias or name): f for name, f in model.model_fields.items()}


def _submodel(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def _lists_tables(annotation: Any) -> bool:
    """True if ``annotation`` (or a member of its union) is a list of tables."""
    for a in (annotation, *get_args(annotation)):
        if get_origin(a) is list:
            item = (get_args(a) or (None,))[0]
            item = get_origin(item) or item
            return isinstance(item, type) and issubclass(item, (dict, BaseModel))
    return False


def _walk(model: type[BaseModel] | None, loc: Sequence[Any]) -> tuple[Any, type | None]:
    """(FieldInfo at ``loc``, model that holds it) by walking nested models; Nones if unknown."""
    field, holder = None, None
    current = model
    for part in loc:
        if current is None:
            return None, None
        fields = _model_fields_by_alias(current)
        if part not in fields:
            return None, None
        field, holder = fields[part], current
        current = _submodel(field.annotation)
    return field, holder


def _expect_of(field: Any) -> str | None:
    for meta in getattr(field, "metadata", ()) or ():
        if isinstance(meta, Expect):
            return meta.text
    return None


def _message(
    err: Mapping[str, Any], model: type[BaseModel] | None, key: str, hint: bool = True
) -> str:
    etype = err.get("type", "")
    loc = tuple(err.get("loc", ()))
    value = err.get("input")
    if etype == "pamcert":
        return str(err.get("ctx", {}).get("detail", err.get("msg", "")))
    if etype == "missing":
        field, _ = _walk(model, loc)
        if field is not None and _submodel(field.annotation) is not None:
            return f"missing required table [{key}]"
        expect = _expect_of(field)
        return "missing required key" + (f"; expected {expect}" if expect else "")
    if etype == "extra_forbidden":
        parent_field, _ = _walk(model, loc[:-1]) if loc[:-1] else (None, None)
        parent = _submodel(parent_field.annotation) if parent_field is not None else None
        if not loc[:-1]:
            parent = model
        allowed = sorted(_model_fields_by_alias(parent)) if parent is not None else []
        name = str(loc[-1]) if loc else ""
        close = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6) if hint else []
        msg = "unknown key"
        if close:
            msg += f' (did you mean "{close[0]}"?)'
        if allowed:
            msg += "; allowed here: " + ", ".join(allowed)
        return msg
    if etype in ("model_type", "model_attributes_type", "dict_type"):
        field, _ = _walk(model, loc)
        if field is not None and _submodel(field.annotation) is not None:
            return f"expected a table [{key}], got {describe_value(value)}"
        return f"expected a table, got {describe_value(value)}"
    if etype == "list_type":
        field, _ = _walk(model, loc)
        if field is not None and _lists_tables(field.annotation):
            return f"expected an array of tables [[{key}]], got {describe_value(value)}"
        return f"expected {_expect_of(field) or 'an array [...]'}, got {describe_value(value)}"
    msg = str(err.get("msg", "invalid value"))
    msg = msg[:1].lower() + msg[1:]
    return f"{msg}, got {describe_value(value)}"


def validation_error_to_design_error(
    err: ValidationError,
    *,
    path: str | None,
    key_prefix: str | Sequence[str | int] = "",
    key_lines: Mapping[str, int] | None = None,
    model: type[BaseModel] | None = None,
) -> DesignFileError:
    """Convert a pydantic ``ValidationError`` into one DesignFileError (see problems_to_error).

    Parameters
    ----------
    err : pydantic.ValidationError
    path : str
        The design file.
    key_prefix : str or sequence
        Prepended to every error location, e.g. ``"scenario.1"`` gives keys such as
        ``"scenario.1.reference.value"``.
    key_lines : mapping, optional
        Key → line, to give lines and order problems by position in the file.
    model : pydantic model class, optional
        The model that was validated; used to say what a missing key expects and which keys
        are allowed next to an unknown one.
    """
    return problems_to_error(
        error_problems(err, key_prefix=key_prefix, model=model), path=path, key_lines=key_lines
    )


def error_problems(
    err: ValidationError,
    *,
    key_prefix: str | Sequence[str | int] = "",
    model: type[BaseModel] | None = None,
) -> list[tuple[str, str]]:
    """The ``(key, message)`` problems of a pydantic ``ValidationError`` (see above)."""
    if isinstance(key_prefix, str):
        prefix = [p for p in key_prefix.split(".") if p]
    else:
        prefix = [str(p) for p in key_prefix]
    out = []
    for i, e in enumerate(err.errors(include_url=False)):
        loc = [str(p) for p in e.get("loc", ())]
        sub = e.get("ctx", {}).get("subkey", "") if e.get("type") == "pamcert" else ""
        parts = prefix + loc + ([p for p in str(sub).split(".") if p] if sub else [])
        key = ".".join(parts)
        out.append((key, _message(e, model, key, hint=i < MAX_PROBLEMS_LISTED)))
    return out


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

_TOML_POS = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_TOML_END = re.compile(r"\s*\(at end of document\)\s*$")


def _syntax_error(
    exc: Exception, text: str, path: str, scan: _KeyLineScanner
) -> DesignFileError:
    msg = str(exc)
    line = column = None
    m = _TOML_POS.search(msg)
    if m:
        line, column = int(m.group(1)), int(m.group(2))
        msg = msg[: m.start()]
    at_end = _TOML_END.search(msg) is not None
    if at_end:
        msg = _TOML_END.sub("", msg) + " (at end of document)"
        lines = text.split("\n")
        line, column = len(lines), len(lines[-1]) + 1
    key = None  # a best-effort hint from the scanner: a duplicate, or a key on that line
    if msg.startswith(("Cannot overwrite", "Cannot declare")) and scan.duplicates:
        key, line = scan.duplicates[0]
        column = None
    elif at_end and scan.lines:
        last = max(scan.lines.values())
        key = min((k for k, n in scan.lines.items() if n == last), key=len)
    elif line is not None:
        on_line = [k for k, n in scan.lines.items() if n == line]
        if on_line:
            key = max(on_line, key=len)
    return DesignFileError(
        f"TOML syntax error: {msg}", path=path, key=key, line=line, column=column
    )


def _warnings(d: Design, written: Mapping[str, Any]) -> tuple[str, ...]:
    out: list[str] = []
    c = d.constraints
    angles = {
        "constraints.s1_max": c.s1_max,
        "constraints.r_max.0": float(c.r_max[0]),
        "constraints.eps_max.0": float(c.eps_max[0]),
        "requirements.tracking_error_max": d.requirements.tracking_error_max,
    }
    for sc in d.scenarios:  # pamcert.design.scenario.Scenario
        ref = sc.reference
        angles[f"{sc.key}.reference.value"] = ref.value if ref.kind == "step" else None
        angles[f"{sc.key}.reference.amplitude"] = ref.amplitude if ref.kind == "sine" else None
        angles[f"{sc.key}.reference.offset"] = ref.offset
        angles[f"{sc.key}.initial.s.0"] = sc.s0[0]
    for key, x in angles.items():
        if x is None or abs(x) <= 2 * math.pi:
            continue
        raw = written.get(key)
        if _is_number(raw):
            out.append(
                f'{key} = {raw} is read as {raw} rad (SI), more than a full turn; '
                f'did you mean "{raw} deg"?'
            )
        else:
            hint = "" if "deg" in str(raw) else "; did you mean deg?"
            out.append(
                f"{key} = {describe_value(raw)} is {x:.4g} rad, more than a full turn (2π rad)"
                f"{hint}"
            )
    rates = {
        "constraints.s2_max": ("deg/s", "rad/s"),
        "constraints.r_max.1": ("deg/s", "rad/s"),
        "constraints.eps_max.1": ("deg/s", "rad/s"),
        "constraints.eps_max.2": ("deg/s^2", "rad/s^2"),
        "constraints.w_max": ("deg/s^2", "rad/s^2"),
        "constraints.dw_max": ("deg/s^3", "rad/s^3"),
        "td.r": ("deg/s^2", "rad/s^2"),
    }
    for key, (deg, rad) in rates.items():
        raw = written.get(key)
        if _is_number(raw) and abs(raw) > 1e4:
            out.append(
                f"{key} = {raw} is a bare number, read as {raw} {rad} (SI); "
                f'if you meant degrees write "{raw} {deg}"'
            )
    if d.td.h0 < d.T:
        out.append(
            f"td.h0 = {d.td.h0:g} s is shorter than the sampling period T = {d.T:g} s; "
            "Han's TD normally uses h0 >= T"
        )
    return tuple(out)


def _cross_checks(m: DesignFileModel) -> list[tuple[str, str]]:
    problems = []
    p = m.plant
    if not 3 * p.L0**2 - p.b**2 > 0:
        problems.append(
            (
                "plant.b",
                f"3 L0² − b² must be > 0 so that b0 > 0 (eq. 2); got L0 = {p.L0:g} m, "
                f"b = {p.b:g} m (b must be < √3·L0 = {math.sqrt(3) * p.L0:g} m)",
            )
        )
    return problems


def _build(text: str, raw_bytes: bytes, path: str) -> Design:
    scan = _scan(text)  # first: it bounds the nesting and arrays tomllib and pydantic see
    if scan.too_large is not None:
        big = scan.too_large
        raise DesignFileError(big.message, path=path, key=big.key, line=big.line)
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise DesignFileError("TOML nesting too deep", path=path) from None
    except ValueError as exc:  # tomllib.TOMLDecodeError, or a huge integer literal
        raise _syntax_error(exc, text, path, scan) from None
    key_lines = scan.lines
    try:
        model = DesignFileModel.model_validate(data)
    except ValidationError as exc:
        raise validation_error_to_design_error(
            exc, path=path, key_lines=key_lines, model=DesignFileModel
        ) from None
    except RecursionError:
        raise DesignFileError("design file nested too deeply", path=path) from None
    problems = _cross_checks(model)
    if problems:
        raise problems_to_error(problems, path=path, key_lines=key_lines)

    c = model.constraints
    # [[scenario]] and [monte_carlo] are validated by pamcert.design.scenario (imported here: it
    # builds on this module's helpers)
    from pamcert.design.scenario import parse_monte_carlo, parse_scenarios

    raw_scenarios = [dict(s) for s in (model.scenario or [])]
    scenarios = tuple(parse_scenarios(raw_scenarios, path=path, key_lines=key_lines))
    monte_carlo: Any = None
    if model.monte_carlo is not None:
        monte_carlo = parse_monte_carlo(dict(model.monte_carlo), scenarios, path=path,
                                        key_lines=key_lines)

    written = flatten_values(data)
    source = Source(
        path=path,
        sha256=hashlib.sha256(raw_bytes).hexdigest(),
        key_lines=key_lines,
        as_written=written,
    )
    design = Design(
        name=model.design.name,
        description=model.design.description,
        plant=Plant(
            R=model.plant.R,
            l=model.plant.l,
            L0=model.plant.L0,
            b=model.plant.b,
            p0=model.plant.p0,
            m=model.plant.m,
            g=model.plant.g,
            k0=model.plant.k0,
            N=model.plant.N,
        ),
        T=model.sampling.T,
        constraints=Constraints(
            s1_max=c.s1_max,
            s2_max=c.s2_max,
            u_max=c.u_max,
            w_max=c.w_max,
            r_max=np.array(c.r_max),
            eps_max=np.array(c.eps_max),
            dw_max=c.dw_max,
        ),
        gains=Gains(k=np.array(model.gains.k), beta=np.array(model.gains.beta)),
        td=TrackingDifferentiator(
            r=model.td.r, h0=model.td.h0 if model.td.h0 is not None else model.sampling.T
        ),
        mpc=MPCSettings(
            horizon=model.mpc.horizon,
            Q=model.mpc.Q,
            R=model.mpc.R,
            formulation=model.mpc.formulation,  # type: ignore[arg-type]
            initial_state=model.mpc.initial_state,  # type: ignore[arg-type]
        ),
        requirements=Requirements(
            tracking_error_max=model.requirements.tracking_error_max,
            settle_time=model.requirements.settle_time,
        ),
        scenarios=scenarios,
        monte_carlo=monte_carlo,
        source=source,
    )
    return dataclasses.replace(design, warnings=_warnings(design, written))


def _decode(raw: bytes, path: str) -> str:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DesignFileError(
            f"not UTF-8 text (invalid byte at offset {exc.start}); a design file is TOML",
            path=path,
        ) from None
    return text[1:] if text.startswith("\ufeff") else text


def _too_big(size: int) -> str:
    return f"file is {size} bytes; design files are limited to 1 MiB ({MAX_FILE_BYTES} bytes)"


def parse_design_text(text: str, path: str = "<string>") -> Design:
    """Validate a design given as TOML text (same checks as :func:`load_design`).

    Parameters
    ----------
    text : str
        The TOML document.
    path : str
        Name used in messages and in ``Design.source.path``.

    Returns
    -------
    Design
        ``source.sha256`` is that of the UTF-8 encoding of ``text``.

    Raises
    ------
    pamcert.errors.DesignFileError
    """
    if not isinstance(text, str):
        raise TypeError(f"parse_design_text expects str, got {type(text).__name__}")
    raw = text.encode("utf-8", errors="surrogatepass")
    if len(raw) > MAX_FILE_BYTES:
        raise DesignFileError(_too_big(len(raw)), path=path)
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DesignFileError("text contains unpaired surrogate characters", path=path) from None
    return _build(text[1:] if text.startswith("\ufeff") else text, raw, path)


def load_design(path: str | os.PathLike[str]) -> Design:
    """Load & validate stage: read a design file (schema 1) and return the typed Design.

    Parameters
    ----------
    path : str or os.PathLike
        A TOML file of at most :data:`MAX_FILE_BYTES` bytes.

    Returns
    -------
    Design
        SI units, angles in radians; ``source`` holds the path, the sha256 of the bytes, the
        line of every key and every value as written; ``warnings`` the suspicious values.

    Raises
    ------
    pamcert.errors.DesignFileError
        Missing, unreadable, a directory, too big, not UTF-8, TOML syntax (with line and
        column), or schema violations (every problem, each with its key path).
    """
    name = os.fspath(path)
    if isinstance(name, bytes):
        name = os.fsdecode(name)
    try:
        st = os.stat(name)
    except FileNotFoundError:
        raise DesignFileError("no such file", path=name) from None
    except OSError as exc:
        raise DesignFileError(f"cannot read: {exc.strerror or exc}", path=name) from None
    if stat.S_ISDIR(st.st_mode):
        raise DesignFileError("is a directory, expected a design file (TOML)", path=name)
    if st.st_size > MAX_FILE_BYTES:
        raise DesignFileError(_too_big(st.st_size), path=name)
    try:
        with open(name, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except IsADirectoryError:
        raise DesignFileError("is a directory, expected a design file (TOML)", path=name) from None
    except OSError as exc:
        raise DesignFileError(f"cannot read: {exc.strerror or exc}", path=name) from None
    if len(raw) > MAX_FILE_BYTES:
        raise DesignFileError(_too_big(len(raw)) + " or more", path=name)
    return _build(_decode(raw, name), raw, name)


def design_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a schema-1 design file, for editor validation.

    Generated from the pydantic models: every key has a description with its unit and an
    example; objects have ``"additionalProperties": false``.

    Examples
    --------
    >>> s = design_json_schema()
    >>> s["additionalProperties"], "plant" in s["properties"], s["required"][0]
    (False, True, 'schema')
    """
    schema = DesignFileModel.model_json_schema(by_alias=True)
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://pamcert.invalid/schema/design-1.json",
        **schema,
    }
    schema["title"] = "pamcert design file, schema 1"
    # the [[scenario]] and [monte_carlo] tables are validated by pamcert.design.scenario's models
    from pamcert.design.scenario import scenario_json_schemas

    scenario, monte_carlo, defs = scenario_json_schemas()
    schema.setdefault("$defs", {}).update(defs)
    schema["properties"]["scenario"] = {
        "type": "array", "items": scenario,
        "description": schema["properties"]["scenario"].get("description", "")}
    schema["properties"]["monte_carlo"] = {
        **monte_carlo,
        "description": schema["properties"]["monte_carlo"].get("description", "")}
    return schema


# --------------------------------------------------------------------------------------------
# The commented example (pamcert init)
# --------------------------------------------------------------------------------------------

EXAMPLE_DESIGN = '''\
# pamcert design file (schema 1): the Table 2 design of Xu et al., Actuators 2025, 14, 343.
#
# Every physical quantity is either a number in SI units (m, Pa, kg, s, rad) or a string with
# a unit, e.g. "15 deg", "1 kPa", "10 ms", "30 deg/s", "100 deg/s^2". Angles are converted to
# radians; a bare number for an angle IS radians. Check with:  pamcert check <this file>
# JSON Schema for editors:  pamcert schema

schema = 1                      # design-file format version (required)

[design]
name = "paper-table2"           # short name used in reports
description = "Xu et al. 2025, Table 2 gains with the Table 1 plant and bounds"  # optional

[plant]                         # eq. (1): θ'' = b0 u − b1 θ + w_d   (MATH.md §1)
R = "0.1 m"                     # moment arm R̃ (length)
l = "0.3 m"                     # driving-link length l̃ (length)
L0 = "0.3 m"                    # rest length of the pneumatic muscle (length)
b = "0.3 m"                     # rayon (fibre) length (length); needs 3·L0² − b² > 0
p0 = "1 kPa"                    # preload pressure (pressure)
m = "1 kg"                      # mass (mass)
g = "9.8 m/s^2"                 # gravity (acceleration); optional, default 9.8
k0 = 100                        # valve gain (plain number > 0)
N = 8                           # fibre turns (positive integer)

[sampling]
T = "10 ms"                     # sampling period (time), 0 < T <= 1 s

[constraints]                   # bounds, all > 0   (MATH.md §1, §6)
s1_max = "15 deg"               # |θ|  (angle)
s2_max = "30 deg/s"             # |θ'| (angular rate)
u_max = 1000                    # |u|  (plain number)
w_max = 10                      # |w_d| (angular acceleration, here 10 rad/s^2); optional:
                                #   omitted -> kw·s̄1²·ū + (g/l̃)·sin s̄1 from the model
r_max = ["20 deg", "50 deg/s"]  # [|r1| (angle), |r2| (angular rate)]: tracking error
eps_max = ["1 deg", "10 deg/s", "100 deg/s^2"]  # [|ε1|, |ε2|, |ε3|]: ESO errors
# dw_max = "1000 deg/s^3"       # optional bound on the disturbance rate |Δd| (angular jerk);
                                #   omitted -> Δd neglected, as in the paper

[gains]                         # the candidate gains: plain numbers in SI
k = [70, 10]                    # tracking [k1 (1/rad), k2 (s/rad)]
beta = [150, 550, 100]          # ESO [β1 (1/s), β2 (1/s^2), β3 (1/s^3)]

[td]                            # Han's tracking differentiator (MATH.md §10)
r = "100 deg/s^2"               # speed r_s (angular acceleration)
h0 = "10 ms"                    # filter step (time); optional, default T

[mpc]                           # MATH.md §9
horizon = 5                     # prediction horizon Ts (integer, 1..50)
Q = 1                           # state weight: scalar s -> s·I8, 8 diagonal entries, or 8x8
R = 0.5                         # input weight: scalar s -> s·I4, 4 diagonal entries, or 4x4
formulation = "sound"           # "sound" (MATH.md corrections 3-5) or "paper" (as printed)
initial_state = "reconstructed" # "reconstructed" (implementable) or "oracle" (true ε)

[requirements]                  # optional, used by the simulation stage
tracking_error_max = "0.05 deg" # |θ − v0| after settle_time (angle); the paper's §4.3 claim
settle_time = "10 s"            # (time)
'''
