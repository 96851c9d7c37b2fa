"""What "best" means: the objectives of ``pamcert tune`` and of the sweep report's table.

Every objective is a column of a sweep row (:mod:`pamcert.sweep.evaluate`) and a sense. The
verdict is never traded: only certified rows compete.

Examples
--------
>>> rows = [{"verdict": "certified", "room_min": 0.5}, {"verdict": "certified",
...          "room_min": 0.7}, {"verdict": "not_certified", "room_min": 0.9}]
>>> best_row(rows, OBJECTIVES["room"])["room_min"]
0.7
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["OBJECTIVES", "Objective", "best_row", "objective_value"]


@dataclass(frozen=True)
class Objective:
    """An objective: ``column`` of a row (``fallback`` when it is null), minimised or not."""

    name: str
    column: str
    minimise: bool
    label: str
    unit: str
    needs_simulation: bool = False
    fallback: str | None = None


OBJECTIVES: dict[str, Objective] = {
    "room": Objective("room", "room_min", False,
                      "smallest tightened room (state and input rows, §6)",
                      "fraction of its bound"),
    "bound": Objective("bound", "local_bound", True,
                       "local tracking-error bound |θ − v1| for a settled step (§15; σ of §8, "
                       "in ‖ζ‖²_P, where the local bound is not claimed)",
                       "rad", fallback="sigma"),
    "tracking": Objective("tracking", "sim_max_tracking_error", True,
                          "largest simulated tracking error after the settle time", "rad",
                          needs_simulation=True),
    "smoothness": Objective("smoothness", "sim_tv_u", True,
                            "total variation of u per second after the settle time",
                            "1/s", needs_simulation=True),
}


def objective_value(row: Mapping[str, Any], obj: Objective) -> float | None:
    """The row's value of ``obj`` (None when missing or not finite)."""
    for col in (obj.column, obj.fallback):
        if col is None:
            continue
        v = row.get(col)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            return float(v)
    return None


def best_row(rows: Iterable[Mapping[str, Any]], obj: Objective) -> Mapping[str, Any] | None:
    """The certified row with the best value of ``obj`` (None when there is none)."""
    best, best_v = None, None
    for r in rows:
        if r.get("verdict") != "certified":
            continue
        v = objective_value(r, obj)
        if v is None:
            continue
        if best_v is None or (v < best_v if obj.minimise else v > best_v):
            best, best_v = r, v
    return best
