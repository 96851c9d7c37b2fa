"""Hand-built CertificationResult objects for the renderer and diff tests (no pipeline run)."""

from __future__ import annotations

from dataclasses import replace

from conftest import make_design

from pamcert.checks import Check
from pamcert.design.types import Source
from pamcert.model import build_model
from pamcert.result import CertificationResult

KEY_LINES = {"design": 2, "design.name": 3, "gains": 10, "gains.k": 11, "gains.beta": 12,
             "sampling": 6, "sampling.T": 7, "scenario": 30, "scenario.0": 30}

ALL_STATUSES = (
    Check("model.stability", "pass", 0.0019, "rho(A_zeta) = 0.998 < 1", key="gains"),
    Check("lmi.exact", "fail", -0.25, "S has a negative pivot -0.25: reduce k1", key="gains.k"),
    Check("sets.state_nonempty", "inconclusive", None, "LP solver status 'inaccurate'",
          key="constraints.s1_max"),
    Check("bound.finite", "skip", None, "no P", key=None),
    Check("bound.informative", "warn", -8.0, "bound vacuous", key="requirements"),
)


def make_result(checks=ALL_STATUSES, *, path="designs/gains.toml", name="arm",
                key_lines=None, as_written=None, timings=None, gains="table2",
                warnings=()) -> CertificationResult:
    design = make_design(gains)
    design = replace(design, name=name, warnings=tuple(warnings), source=Source(
        path=path, sha256="ab" * 32, key_lines=dict(KEY_LINES if key_lines is None
                                                    else key_lines),
        as_written=dict(as_written or {})))
    return CertificationResult(design=design, checks=tuple(checks), model=build_model(design),
                               timings=dict(timings or {"model": 0.25, "lmi": 1.5}),
                               provenance={"timestamp": "2025-06-01T12:00:00+00:00"})
