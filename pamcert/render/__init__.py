"""Every output of a result: console text, JSON, JUnit XML, GitHub annotations, CSV, HTML.

Renderers are pure functions of a :class:`~pamcert.result.CertificationResult` (or of a
:class:`~pamcert.comparison.DesignDiff`) that return text; writing it anywhere is the caller's
business. They are loaded lazily, so importing this package is cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> module
_RENDERERS = {
    "InputError": "pamcert.render.common",
    "VERDICT_TEXT": "pamcert.render.common",
    "total_line": "pamcert.render.common",
    "written_values": "pamcert.render.common",
    "paint": "pamcert.render.console",
    "render_text": "pamcert.render.console",
    "summary_line": "pamcert.render.console",
    "render_diff_text": "pamcert.render.diff_text",
    "render_json": "pamcert.render.json_output",
    "render_error_json": "pamcert.render.json_output",
    "render_junit": "pamcert.render.junit",
    "render_diff_junit": "pamcert.render.junit",
    "render_github": "pamcert.render.github",
    "render_diff_github": "pamcert.render.github",
    "error_annotation": "pamcert.render.github",
    "trajectory_csv": "pamcert.render.csv_output",
    "render_metrics": "pamcert.render.simtext",
    "render_html": "pamcert.render.html.context",
}

__all__ = sorted(_RENDERERS)


def __getattr__(name: str) -> Any:
    module = _RENDERERS.get(name)
    if module is None:
        raise AttributeError(f"module 'pamcert.render' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_RENDERERS))
