"""JSON-native conversion shared by every result object's ``to_dict``.

JSON has no NaN, infinity, numpy scalars or complex numbers: non-finite floats become
``null``, numpy values become Python ones, complex numbers ``[re, im]``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "finite_or_none",
    "jsonable",
]


def finite_or_none(x: Any) -> float | None:
    """``float(x)``, or None for None, NaN and ±inf.

    Examples
    --------
    >>> finite_or_none(np.float64(2.5)), finite_or_none(float("inf")), finite_or_none(None)
    (2.5, None, None)
    """
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def jsonable(obj: Any) -> Any:
    """Convert nested dicts, lists, tuples, numpy arrays and scalars to JSON-native values.

    Examples
    --------
    >>> jsonable({"a": np.array([1.0, np.nan]), "b": (np.int64(3), True), "z": 1 + 2j})
    {'a': [1.0, None], 'b': [3, True], 'z': [1.0, 2.0]}
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return finite_or_none(obj)
    if isinstance(obj, complex | np.complexfloating):
        return [finite_or_none(obj.real), finite_or_none(obj.imag)]
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)
