"""pamcert: design verification and LMI certification for the RH-ESO + MPC controller.

The controller is the one of Xu et al., "Model Predictive Control for Pneumatic Manipulator
via Receding-Horizon-Based Extended State Observers", Actuators 2025, 14(7), 343. The
mathematics pamcert certifies, and where it departs from the paper's printed formulas, is in
``docs/derivation.md`` of the repository.

The public API is loaded lazily (``import pamcert`` imports neither numpy nor cvxpy):

>>> import pamcert
>>> result = pamcert.certify("examples/certified.toml", simulate=False)  # doctest: +SKIP
>>> result.verdict                                                         # doctest: +SKIP
'certified'

The layers, each importing only the ones before it: ``pamcert.design`` (the design file) →
``pamcert.model`` → ``pamcert.certificate`` → ``pamcert.simulation`` → ``pamcert.result``
(one typed result; :func:`certify` runs the stages) → ``pamcert.render`` → ``pamcert.cli``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from pamcert._version import __version__

#: public name -> the module that defines it
_API = {
    "load_design": "pamcert.design",
    "parse_design": "pamcert.design",
    "parse_design_data": "pamcert.design",
    "design_json_schema": "pamcert.design",
    "example_design_text": "pamcert.design",
    "Design": "pamcert.design",
    "certify": "pamcert.pipeline",
    "simulate": "pamcert.pipeline",
    "CertificationResult": "pamcert.result",
    "Check": "pamcert.checks",
    "compare": "pamcert.comparison",
    "DesignDiff": "pamcert.comparison",
    "render_html": "pamcert.render",
    "render_text": "pamcert.render",
    "render_json": "pamcert.render",
    "PamcertError": "pamcert.errors",
    "DesignFileError": "pamcert.errors",
    "SolverError": "pamcert.errors",
    "UsageError": "pamcert.errors",
}

__all__ = [
    "CertificationResult",
    "Check",
    "Design",
    "DesignDiff",
    "DesignFileError",
    "PamcertError",
    "SolverError",
    "UsageError",
    "__version__",
    "certify",
    "compare",
    "design_json_schema",
    "example_design_text",
    "load_design",
    "parse_design",
    "parse_design_data",
    "render_html",
    "render_json",
    "render_text",
    "simulate",
]

if TYPE_CHECKING:
    from pamcert.checks import Check
    from pamcert.comparison import DesignDiff, compare
    from pamcert.design import (
        Design,
        design_json_schema,
        example_design_text,
        load_design,
        parse_design,
        parse_design_data,
    )
    from pamcert.errors import DesignFileError, PamcertError, SolverError, UsageError
    from pamcert.pipeline import certify, simulate
    from pamcert.render import render_html, render_json, render_text
    from pamcert.result import CertificationResult


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'pamcert' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
