"""Outward-rounded interval arithmetic (re-exported from :mod:`pamcert.intervals`).

The implementation lives in the foundation layer so that the plant model
(:mod:`pamcert.plant`) can give interval extensions of its formulas; this module keeps the
certificate's imports working. Tests of the implementation's internals import
:mod:`pamcert.intervals` itself.
"""

from __future__ import annotations

from pamcert.intervals import PI, Interval, round_down, round_up

__all__ = ["PI", "Interval", "round_down", "round_up"]
