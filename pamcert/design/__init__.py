"""The design layer: the design file's schema, units, expressions, and the typed design.

A design file (TOML, schema 1) is read and validated by :func:`load_design` /
:func:`parse_design` into a frozen :class:`Design`; every later layer consumes only that.
"""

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

__all__ = [
    "Constraints",
    "Design",
    "Gains",
    "MPCSettings",
    "Plant",
    "Requirements",
    "Source",
    "TrackingDifferentiator",
]
