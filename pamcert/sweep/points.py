"""Sweep points: the grid of a sweep file as small override dicts, and their designs.

A point is ``{dotted key: value as written in a design file}``, e.g.
``{"gains.omega_c": 10.5, "gains.omega_o": 40}``; that is all that is sent to a worker.
:func:`apply_overrides` writes such a dict into the base design's parsed TOML data and
:func:`design_of_point` validates the result with the design loader
(:func:`pamcert.parse_design_data`), so a point is checked exactly like a design file: a point
that makes an invalid design raises the loader's :class:`~pamcert.errors.DesignFileError`,
which the sweep records as that point's error row.

Setting one form of the gains replaces the other (docs/derivation.md §16): ``gains.omega_c``
removes ``gains.k`` and vice versa, ``gains.omega_o`` removes ``gains.beta`` and vice versa.
A numeric path part indexes a list: ``constraints.r_max.1``.

Examples
--------
>>> data = {"gains": {"k": [70, 10], "beta": [150, 550, 100]}}
>>> apply_overrides(data, {"gains.omega_c": "10 rad/s"})["gains"]
{'beta': [150, 550, 100], 'omega_c': '10 rad/s'}
>>> data["gains"]["k"]  # the base is not changed
[70, 10]
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Iterator, Mapping
from typing import Any

import pamcert
from pamcert.errors import DesignFileError
from pamcert.sweep.spec import SweepSpec

__all__ = ["GAIN_FORMS", "apply_overrides", "design_of_point", "grid_points"]

#: Each gains key and the key of the other form it replaces.
GAIN_FORMS = {"gains.omega_c": "gains.k", "gains.k": "gains.omega_c",
              "gains.omega_o": "gains.beta", "gains.beta": "gains.omega_o"}


def grid_points(spec: SweepSpec) -> Iterator[dict[str, Any]]:
    """Every point of the grid that the filters keep, first axis slowest.

    Examples
    --------
    >>> from pamcert.sweep.spec import Axis, Filter, SweepSpec
    >>> from pathlib import Path
    >>> s = SweepSpec(base=Path("d.toml"), axes=(Axis("a", (1, 2)), Axis("b", (1, 3))),
    ...               filters=(Filter("b", ">", "a"),))
    >>> list(grid_points(s))
    [{'a': 1, 'b': 3}, {'a': 2, 'b': 3}]
    """
    keys = [a.key for a in spec.axes]
    for combo in itertools.product(*(a.values for a in spec.axes)):
        numbers = dict(zip(keys, combo, strict=True))
        if all(f.keeps(numbers) for f in spec.filters):
            yield {a.key: a.written(v) for a, v in zip(spec.axes, combo, strict=True)}


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of design data ``data`` with every ``dotted key: value`` of ``overrides`` set.

    Raises
    ------
    pamcert.errors.DesignFileError
        A key whose parent is a value rather than a table (or a list index out of range).
    """
    out = copy.deepcopy(dict(data))
    for key, value in overrides.items():
        other = GAIN_FORMS.get(key)
        if other is not None:
            out.get("gains", {}).pop(other.split(".")[1], None)
        node: Any = out
        parts = key.split(".")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            where = ".".join(parts[: i + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise DesignFileError(f"{where}: expected a list index below {len(node)}, "
                                          f"got {part!r}", key=key)
                if last:
                    node[int(part)] = copy.deepcopy(value)
                else:
                    node = node[int(part)]
            elif isinstance(node, dict):
                if last:
                    node[part] = copy.deepcopy(value)
                else:
                    node = node.setdefault(part, {})
            else:
                raise DesignFileError(f"{'.'.join(parts[:i])} is a value, not a table: cannot "
                                      f"set {key}", key=key)
    return out


def design_of_point(data: Mapping[str, Any], overrides: Mapping[str, Any],
                    name: str = "<sweep point>") -> Any:
    """The validated :class:`pamcert.Design` of one point (the loader's checks).

    Raises
    ------
    pamcert.errors.DesignFileError
        The loader's message when the point makes an invalid design.
    """
    return pamcert.parse_design_data(apply_overrides(data, overrides), path=name)
