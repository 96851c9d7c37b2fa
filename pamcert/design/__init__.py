"""The design layer: the design file's schema, units, expressions, and the typed design.

A design file (TOML, schema 1) is read and validated by :func:`load_design` /
:func:`parse_design` into a frozen :class:`Design`; every later layer consumes only that.

Modules: :mod:`~pamcert.design.types` (the typed design), :mod:`~pamcert.design.loader`
(reading a file), :mod:`~pamcert.design.schema` (the pydantic models and the JSON Schema),
:mod:`~pamcert.design.fields` (their field types), :mod:`~pamcert.design.scenario`
(``[[scenario]]`` and ``[monte_carlo]``), :mod:`~pamcert.design.keylines` (key → line),
:mod:`~pamcert.design.problems` (error messages), :mod:`~pamcert.design.units`,
:mod:`~pamcert.design.expr` and :mod:`~pamcert.design.example`.

The functions that read files import pydantic; they are loaded on first use, so that importing
this package (``pamcert --help``) stays fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from pamcert.design.types import (
    Constraints,
    Design,
    Gains,
    MonteCarlo,
    MPCSettings,
    Plant,
    Requirements,
    Scenario,
    Source,
    TrackingDifferentiator,
)

if TYPE_CHECKING:
    from pamcert.design.example import example_design_text
    from pamcert.design.loader import (
        load_design,
        parse_design,
        parse_design_data,
        parse_design_text,
    )
    from pamcert.design.schema import design_json_schema

__all__ = [
    "Constraints",
    "Design",
    "Gains",
    "MPCSettings",
    "MonteCarlo",
    "Plant",
    "Requirements",
    "Scenario",
    "Source",
    "TrackingDifferentiator",
    "design_json_schema",
    "example_design_text",
    "load_design",
    "parse_design",
    "parse_design_data",
    "parse_design_text",
]

# name -> module that defines it, imported on first access
_LAZY = {
    "design_json_schema": "pamcert.design.schema",
    "example_design_text": "pamcert.design.example",
    "load_design": "pamcert.design.loader",
    "parse_design": "pamcert.design.loader",
    "parse_design_data": "pamcert.design.loader",
    "parse_design_text": "pamcert.design.loader",
}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
