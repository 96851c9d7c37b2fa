"""JSON renderer (result schema 1)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

from pamcert.result import CertificationResult

if TYPE_CHECKING:
    from pamcert.render.common import InputError


def _dumps(payload: dict) -> str:
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"


def render_json(results: Sequence[CertificationResult], errors: Sequence[InputError] = (), *,
                include_trajectories: bool = False) -> str:
    """One design: its result object. Several, or a file that gave no result:
    ``{"schema": 1, "exit_code": worst, "designs": [...]}`` with ``"errors": [...]`` (each
    :meth:`InputError.to_dict`) when there are any; the exit code is then 2."""
    dicts = [r.to_dict(include_trajectories=include_trajectories) for r in results]
    if len(dicts) == 1 and not errors:
        return _dumps(dicts[0])
    worst = 2 if errors else max((r.exit_code for r in results), default=0)
    payload = {"schema": 1, "exit_code": worst, "designs": dicts}
    if errors:
        payload["errors"] = [e.to_dict() for e in errors]
    return _dumps(payload)


def render_error_json(error: InputError) -> str:
    """The JSON document of one design file that gave no result (``--json-dir``): the result
    object's ``design`` with only its path, ``"verdict": null`` and the ``"error"``."""
    from pamcert import __version__

    return _dumps({"schema": 1, "pamcert_version": __version__,
                   "design": {"name": None, "path": error.path, "sha256": None},
                   "verdict": None, "error": error.to_dict()})
