"""Outward-rounded interval arithmetic: the module :mod:`pamcert.intervals`, under its old name.

The implementation moved to the foundation layer so that the plant model (:mod:`pamcert.plant`)
can give interval extensions of its formulas. This name is the same module object (not a copy
of its names), so imports, attributes and monkeypatching in tests act on the implementation.
"""

from __future__ import annotations

import sys

from pamcert import intervals as _intervals

sys.modules[__name__] = _intervals
