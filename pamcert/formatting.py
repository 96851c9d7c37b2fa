"""How pamcert writes numbers and places: one definition each, used by every layer.

* :func:`format_number` — a number for a message or a table (significant digits, units kept
  outside, ``"n/a"`` for a missing or non-finite value unless asked otherwise);
* :func:`format_margin` — a check's margin (signed, three significant digits);
* :func:`format_value` — a design-file value the way TOML writes it;
* :func:`location` — ``path[:line[:column]]:[ key:]``, the prefix of every message about a
  place in a design file (errors, warnings, check lines, CI annotations).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from numbers import Integral, Real
from typing import Any

__all__ = ["format_margin", "format_number", "format_value", "location",
           "written_values"]


def format_number(x: object, digits: int = 4, *, missing: str = "n/a") -> str:
    """``x`` with ``digits`` significant digits; ``missing`` for None, NaN and ±inf.

    Examples
    --------
    >>> format_number(0.0497359213), format_number(12), format_number(None)
    ('0.04974', '12', 'n/a')
    >>> format_number(float("inf"), missing="unbounded")
    'unbounded'
    """
    if x is None or isinstance(x, bool):
        return missing if x is None else str(x).lower()
    if isinstance(x, Integral):
        return str(int(x))
    if isinstance(x, Real):
        v = float(x)
        return f"{v:.{digits}g}" if math.isfinite(v) else missing
    return str(x)


def format_margin(margin: float | None, missing: str = "-") -> str:
    """A check's margin as a short signed number, or ``missing`` when the check has none.

    Margins are positive when a condition holds by that much and negative when it is
    violated; a margin is always finite or None.

    Examples
    --------
    >>> format_margin(0.00192), format_margin(-574.0), format_margin(None)
    ('+0.00192', '-574', '-')
    """
    if margin is None or not math.isfinite(margin):
        return missing
    return f"{margin:+.3g}"


def location(path: str | None, line: int | None = None, column: int | None = None,
             key: str | None = None) -> str:
    """``path[:line[:column]]:[ key:]`` — where a message about a design file points.

    Examples
    --------
    >>> location("g.toml", 7, None, "sampling.T")
    'g.toml:7: sampling.T:'
    >>> location(None)
    '<design>:'
    """
    where = path or "<design>"
    if line is not None:
        where += f":{line}"
        if column is not None:
            where += f":{column}"
    return f"{where}:" + (f" {key}:" if key else "")


def format_value(value: Any) -> str:
    """A design-file value the way TOML writes it (strings quoted, lists bracketed).

    Examples
    --------
    >>> format_value("15 deg"), format_value(0.01), format_value([1, "2 s"]), format_value(None)
    ('"15 deg"', '0.01', '[1, "2 s"]', '(absent)')
    """
    if value is None:
        return "(absent)"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {format_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def written_values(as_written: Mapping[str, Any]) -> dict[str, Any]:
    """The design file's keys and values as written, arrays shown once.

    :attr:`pamcert.design.types.Source.as_written` has an entry for an array (``"gains.k"``) and
    one per element (``"gains.k.0"``, ...); the elements are dropped here, since a reader sees
    them in the array's value.

    Examples
    --------
    >>> written_values({"gains.k": [70, 10], "gains.k.0": 70, "gains.k.1": 10, "td.r": "1"})
    {'gains.k': [70, 10], 'td.r': '1'}
    """
    return {key: value for key, value in as_written.items()
            if not isinstance(as_written.get(key.rpartition(".")[0]), list)}
