"""The sweep file (``SPEC.toml``): a base design, axes over its keys, filters.

A sweep file is TOML::

    base = "certified.toml"          # the base design, relative to this file
    name = "bandwidth"               # optional, default: the file's stem
    simulate = false                 # run the design's scenarios at every point
    scenario = "step-8deg"           # optional: simulate only this scenario

    [[axis]]
    key = "gains.omega_c"            # any key of the design file (dotted; list items by index)
    start = 5
    stop = 40
    num = 12
    scale = "linear"                 # or "log"
    unit = "rad/s"                   # optional: values are written as "<v> rad/s"

    [[axis]]
    key = "mpc.horizon"
    values = [3, 5, 8]               # or explicit values, as they would be written in a design

    [[filter]]                       # keep only the points where  left op scale * right
    left = "gains.omega_o"
    op = ">="
    right = "gains.omega_c"          # another axis key, or a number
    scale = 2

The grid is the Cartesian product of the axes (the first axis varies slowest); filters drop
points before anything is computed. Every problem of the file is reported in one
:class:`~pamcert.errors.DesignFileError` naming the file, the key and its line, like the
design loader. The command-line shorthand ``--axis KEY=START:STOP:NUM[:log]`` or
``--axis KEY=V1,V2,...`` gives the same axes (:func:`parse_axis_option`).

Examples
--------
>>> s = parse_sweep_text('base = "d.toml"\\n[[axis]]\\nkey = "gains.omega_c"\\n'
...                      'start = 5\\nstop = 10\\nnum = 3\\n', path="s.toml")
>>> s.axes[0].values
(5.0, 7.5, 10.0)
>>> parse_axis_option("gains.omega_o=10:40:4").values
(10.0, 20.0, 30.0, 40.0)
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pamcert.errors import DesignFileError

__all__ = [
    "MAX_POINTS",
    "Axis",
    "Filter",
    "SweepSpec",
    "load_sweep",
    "parse_axis_option",
    "parse_sweep_text",
]

#: Most points a sweep file may ask for (the product of the axis lengths, before filters).
MAX_POINTS = 1_000_000
_OPS = (">=", ">", "<=", "<", "==", "!=")
_TOP_KEYS = {"base", "name", "description", "simulate", "scenario", "axis", "filter"}
_AXIS_KEYS = {"key", "values", "start", "stop", "num", "scale", "unit"}
_FILTER_KEYS = {"left", "op", "right", "scale"}


@dataclass(frozen=True)
class Axis:
    """One axis: a design key and the values it takes, as written in a design file.

    ``unit`` (optional) is appended to numeric values (``"10.5 rad/s"``); ``numbers`` are the
    values before that, used for plots and filters.
    """

    key: str
    values: tuple[Any, ...]
    unit: str | None = None
    scale: str = "linear"

    @property
    def numbers(self) -> tuple[Any, ...]:
        return self.values

    def written(self, value: Any) -> Any:
        """The value as the design file gets it."""
        if self.unit and isinstance(value, int | float) and not isinstance(value, bool):
            return f"{value:.12g} {self.unit}"
        return value


@dataclass(frozen=True)
class Filter:
    """Keep a point when ``left op scale · right`` (right: an axis key or a number)."""

    left: str
    op: str
    right: str | float
    scale: float = 1.0

    def keeps(self, numbers: Mapping[str, Any]) -> bool:
        a = numbers[self.left]
        b = numbers[self.right] if isinstance(self.right, str) else self.right
        b = self.scale * b
        return {">=": a >= b, ">": a > b, "<=": a <= b, "<": a < b, "==": a == b,
                "!=": a != b}[self.op]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base design path, axes, filters, options."""

    base: Path
    axes: tuple[Axis, ...]
    filters: tuple[Filter, ...] = ()
    simulate: bool = False
    scenario: str | None = None
    name: str = "sweep"
    description: str = ""
    path: str = "<string>"
    key_lines: Mapping[str, int] = field(default_factory=dict)

    @property
    def size(self) -> int:
        """Points of the full grid (before filters)."""
        return math.prod(len(a.values) for a in self.axes)


def _line_of(text: str, needle: str, start: int = 0) -> int | None:
    for i, ln in enumerate(text.splitlines()[start:], start + 1):
        if ln.strip().startswith(needle):
            return i
    return None


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _range_values(start: float, stop: float, num: int, scale: str) -> tuple[float, ...]:
    if num == 1:
        return (float(start),)
    if scale == "log":
        a, b = math.log(start), math.log(stop)
        vals = [math.exp(a + (b - a) * i / (num - 1)) for i in range(num)]
        vals[0], vals[-1] = float(start), float(stop)
    else:
        vals = [start + (stop - start) * i / (num - 1) for i in range(num)]
    return tuple(round(v, 12) for v in vals)


def _axis(raw: Any, where: str, problems: list[tuple[str, str]]) -> Axis | None:
    if not isinstance(raw, Mapping):
        problems.append((where, f"expected a table [[axis]], got {type(raw).__name__}"))
        return None
    for k in sorted(set(raw) - _AXIS_KEYS):
        problems.append((f"{where}.{k}", f"unknown key; an axis has {sorted(_AXIS_KEYS)}"))
    key = raw.get("key")
    if not isinstance(key, str) or not key.strip() or any(not p for p in key.split(".")):
        problems.append((f"{where}.key", f"expected a dotted design key such as "
                                         f"\"gains.omega_c\", got {key!r}"))
        return None
    unit = raw.get("unit")
    if unit is not None and not isinstance(unit, str):
        problems.append((f"{where}.unit", f"expected a unit string such as \"rad/s\", "
                                          f"got {unit!r}"))
        unit = None
    scale = raw.get("scale", "linear")
    if scale not in ("linear", "log"):
        problems.append((f"{where}.scale", f"expected \"linear\" or \"log\", got {scale!r}"))
        return None
    has_values = "values" in raw
    has_range = any(k in raw for k in ("start", "stop", "num"))
    if has_values == has_range:
        problems.append((where, "give either values = [...] or start, stop, num "
                                "(exactly one of the two)"))
        return None
    if has_values:
        vals = raw["values"]
        if not isinstance(vals, list) or not vals:
            problems.append((f"{where}.values", f"expected a non-empty list, got {vals!r}"))
            return None
        return Axis(key=key, values=tuple(vals), unit=unit, scale=scale)
    missing = [k for k in ("start", "stop", "num") if k not in raw]
    if missing:
        problems.append((where, f"a range axis needs start, stop and num; missing "
                                f"{', '.join(missing)}"))
        return None
    start, stop, num = raw["start"], raw["stop"], raw["num"]
    bad = False
    for k, v in (("start", start), ("stop", stop)):
        if not _is_number(v):
            problems.append((f"{where}.{k}", f"expected a finite number, got {v!r}"))
            bad = True
    if not isinstance(num, int) or isinstance(num, bool) or num < 1:
        problems.append((f"{where}.num", f"expected an integer >= 1, got {num!r}"))
        bad = True
    if bad:
        return None
    if scale == "log" and (start <= 0 or stop <= 0):
        problems.append((f"{where}.start", f"a log axis needs start, stop > 0, got "
                                           f"{start}, {stop}"))
        return None
    return Axis(key=key, values=_range_values(start, stop, num, scale), unit=unit, scale=scale)


def _filter(raw: Any, where: str, keys: set[str],
            problems: list[tuple[str, str]]) -> Filter | None:
    if not isinstance(raw, Mapping):
        problems.append((where, f"expected a table [[filter]], got {type(raw).__name__}"))
        return None
    for k in sorted(set(raw) - _FILTER_KEYS):
        problems.append((f"{where}.{k}", f"unknown key; a filter has {sorted(_FILTER_KEYS)}"))
    left, op, right = raw.get("left"), raw.get("op"), raw.get("right")
    scale = raw.get("scale", 1.0)
    ok = True
    if left not in keys:
        problems.append((f"{where}.left", f"expected the key of an axis ({sorted(keys)}), "
                                          f"got {left!r}"))
        ok = False
    if op not in _OPS:
        problems.append((f"{where}.op", f"expected one of {', '.join(_OPS)}, got {op!r}"))
        ok = False
    if not (right in keys or _is_number(right)):
        problems.append((f"{where}.right", f"expected an axis key or a number, got {right!r}"))
        ok = False
    if not _is_number(scale):
        problems.append((f"{where}.scale", f"expected a finite number, got {scale!r}"))
        ok = False
    if not ok:
        return None
    return Filter(left=left, op=op, right=right if isinstance(right, str) else float(right),
                  scale=float(scale))


def parse_sweep_text(text: str, path: str = "<string>",
                     extra_axes: tuple[Axis, ...] = ()) -> SweepSpec:
    """Validate a sweep file given as text.

    Parameters
    ----------
    text : str
        The TOML document.
    path : str
        The file's name, for messages; ``base`` is relative to its folder.
    extra_axes : tuple of Axis
        Axes from the command line (``--axis``), after the file's.

    Raises
    ------
    pamcert.errors.DesignFileError
        Every problem, each as ``key: what was expected, got what``.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignFileError(f"TOML syntax error: {exc}", path=path) from None
    problems: list[tuple[str, str]] = []
    for k in sorted(set(data) - _TOP_KEYS):
        problems.append((k, f"unknown key; a sweep file has {sorted(_TOP_KEYS)}"))
    base = data.get("base")
    if not isinstance(base, str) or not base:
        problems.append(("base", f"expected the path of the base design file, got {base!r}"))
    simulate = data.get("simulate", False)
    if not isinstance(simulate, bool):
        problems.append(("simulate", f"expected true or false, got {simulate!r}"))
    scenario = data.get("scenario")
    if scenario is not None and not isinstance(scenario, str):
        problems.append(("scenario", f"expected a scenario name, got {scenario!r}"))
    name = data.get("name", Path(path).stem if path != "<string>" else "sweep")
    if not isinstance(name, str) or not name:
        problems.append(("name", f"expected a non-empty string, got {name!r}"))
    raw_axes = data.get("axis", [])
    if not isinstance(raw_axes, list):
        problems.append(("axis", "expected [[axis]] tables"))
        raw_axes = []
    axes = [a for i, r in enumerate(raw_axes) if (a := _axis(r, f"axis.{i}", problems))]
    axes += list(extra_axes)
    seen: set[str] = set()
    for i, a in enumerate(axes):
        if a.key in seen:
            problems.append((f"axis.{i}.key", f"{a.key} is swept by two axes"))
        seen.add(a.key)
    if not axes and not problems:
        problems.append(("axis", "a sweep needs at least one [[axis]] (or --axis)"))
    raw_filters = data.get("filter", [])
    if not isinstance(raw_filters, list):
        problems.append(("filter", "expected [[filter]] tables"))
        raw_filters = []
    filters = [f for i, r in enumerate(raw_filters)
               if (f := _filter(r, f"filter.{i}", seen, problems))]
    size = math.prod(len(a.values) for a in axes) if axes else 0
    if size > MAX_POINTS:
        problems.append(("axis", f"the grid has {size} points; at most {MAX_POINTS} "
                                 "(split the sweep)"))
    if problems:
        lines = {}
        for key, _ in problems:
            head = key.split(".")[0]
            lines[key] = _line_of(text, f"{key.split('.')[-1]} ") or _line_of(text, head)
        first = problems[0][0]
        msg = "; ".join(f"{k}: {m}" for k, m in problems)
        raise DesignFileError(msg, path=path, key=first, line=lines.get(first))
    folder = Path(path).parent if path != "<string>" else Path(".")
    return SweepSpec(base=(folder / base), axes=tuple(axes), filters=tuple(filters),
                     simulate=simulate, scenario=scenario, name=name,
                     description=str(data.get("description", "")), path=path)


def load_sweep(path: str | os.PathLike[str], extra_axes: tuple[Axis, ...] = ()) -> SweepSpec:
    """Read and validate a sweep file (see :func:`parse_sweep_text`)."""
    name = os.fspath(path)
    try:
        text = Path(name).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DesignFileError("no such file", path=name) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignFileError(f"cannot read: {exc}", path=name) from None
    return parse_sweep_text(text, path=name, extra_axes=extra_axes)


def _number(text: str, option: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise DesignFileError(f"--axis {option}: expected a number, got {text!r}") from None
    if not math.isfinite(x):
        raise DesignFileError(f"--axis {option}: expected a finite number, got {text!r}")
    return x


def parse_axis_option(option: str) -> Axis:
    """The command-line shorthand of one axis.

    ``KEY=START:STOP:NUM`` (linear), ``KEY=START:STOP:NUM:log``, or ``KEY=V1,V2,...``
    (numbers, else the text as written). Numbers are SI (``gains.omega_c=5:40:36`` is
    5..40 rad/s).

    Raises
    ------
    pamcert.errors.DesignFileError
        A malformed option, with what was expected.
    """
    key, sep, rest = option.partition("=")
    key = key.strip()
    if not sep or not key or not rest or any(not p for p in key.split(".")):
        raise DesignFileError(f"--axis {option!r}: expected KEY=START:STOP:NUM or "
                              "KEY=V1,V2,... (e.g. gains.omega_c=5:40:36)")
    if ":" in rest:
        parts = rest.split(":")
        if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("linear", "log")):
            raise DesignFileError(f"--axis {option!r}: expected START:STOP:NUM[:log]")
        start, stop = _number(parts[0], option), _number(parts[1], option)
        try:
            num = int(parts[2])
        except ValueError:
            raise DesignFileError(f"--axis {option!r}: NUM must be an integer, "
                                  f"got {parts[2]!r}") from None
        scale = parts[3] if len(parts) == 4 else "linear"
        if num < 1 or (scale == "log" and (start <= 0 or stop <= 0)):
            raise DesignFileError(f"--axis {option!r}: need NUM >= 1 (and START, STOP > 0 "
                                  "for log)")
        return Axis(key=key, values=_range_values(start, stop, num, scale), scale=scale)
    vals: list[Any] = []
    for v in rest.split(","):
        v = v.strip()
        try:
            x = float(v)
            vals.append(int(x) if x.is_integer() and "." not in v and "e" not in v.lower()
                        else x)
        except ValueError:
            vals.append(v)
    return Axis(key=key, values=tuple(vals))
