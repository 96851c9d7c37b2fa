"""JSON renderer (result schema 1)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

from pamcert.result import RESULT_SCHEMA, CertificationResult

__all__ = ["render_error_json", "render_json"]

if TYPE_CHECKING:
    from pamcert.render.common import InputError


def _dumps(payload: dict) -> str:
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"


def render_json(results: Sequence[CertificationResult], errors: Sequence[InputError] = (), *,
                include_trajectories: bool = False, exit_code: int | None = None) -> str:
    """One design: its result object. Several, or a file that gave no result:
    ``{"schema": 1, "exit_code": N, "designs": [...]}`` with ``"errors": [...]`` (each
    :meth:`InputError.to_dict`) when there are any. ``exit_code`` is the caller's (the
    command line decides exit codes); it is left out when None."""
    dicts = [r.to_dict(include_trajectories=include_trajectories) for r in results]
    if len(dicts) == 1 and not errors:
        return _dumps(dicts[0])
    payload: dict = {"schema": RESULT_SCHEMA}
    if exit_code is not None:
        payload["exit_code"] = exit_code
    payload["designs"] = dicts
    if errors:
        payload["errors"] = [e.to_dict() for e in errors]
    return _dumps(payload)


def render_error_json(error: InputError) -> str:
    """The JSON document of one design file that gave no result (``--json-dir``): the result
    object's ``design`` with only its path, ``"verdict": null`` and the ``"error"``."""
    from pamcert._version import __version__

    return _dumps({"schema": RESULT_SCHEMA, "pamcert_version": __version__,
                   "design": {"name": None, "path": error.path, "sha256": None},
                   "verdict": None, "error": error.to_dict()})
