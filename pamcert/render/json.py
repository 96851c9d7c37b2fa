"""JSON renderer (result schema 1)."""

from __future__ import annotations

import json

from pamcert.result import CertificationResult


def render_json(results: list[CertificationResult], *,
                include_trajectories: bool = False) -> str:
    """One design: its result object. Several: ``{"schema": 1, "designs": [...]}``."""
    dicts = [r.to_dict(include_trajectories=include_trajectories) for r in results]
    if len(dicts) == 1:
        payload = dicts[0]
    else:
        worst = max((r.exit_code for r in results), default=0)
        payload = {"schema": 1, "exit_code": worst, "designs": dicts}
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"
