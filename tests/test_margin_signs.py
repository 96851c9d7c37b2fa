"""One margin convention for every check: positive = holds by that much, negative = violated,
always finite or None.

Every shipped example (with shortened scenarios and two Monte Carlo runs, so that every sim
check is produced) and a set of designs like the ones the test suite builds (the paper's gain
tables and the fast design at several horizons and both formulations, plus seeded random gains)
are certified; for every check, a pass never has a negative margin, a fail never a positive
one, and no margin or message is infinite.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from conftest import EXAMPLES, GAINS, make_design

from pamcert.design.loader import load_design
from pamcert.pipeline import certify

INF_TEXT = re.compile(r"(?<![A-Za-z_])[-+]?inf(?![A-Za-z_])")


def _sign_problems(result) -> list[tuple]:
    out = []
    for c in result.checks:
        m = c.margin
        if m is not None and not math.isfinite(m):
            out.append((c.id, c.status, m, "margin not finite"))
        elif m is not None and c.status == "pass" and m < 0:
            out.append((c.id, c.status, m, "pass with a negative margin"))
        elif m is not None and c.status == "fail" and m > 0:
            out.append((c.id, c.status, m, "fail with a positive margin"))
        if INF_TEXT.search(c.message):
            out.append((c.id, c.status, m, f"infinite value in the message: {c.message}"))
    return out


def _shortened(design):
    scen = tuple(dataclasses.replace(s, duration=min(s.duration, 0.6)) for s in design.scenarios)
    mc = design.monte_carlo
    return dataclasses.replace(design, scenarios=scen,
                               monte_carlo=None if mc is None else dataclasses.replace(mc, runs=2))


@pytest.mark.parametrize("path", sorted(p for p in EXAMPLES.glob("*.toml")  # design files
                                         if not p.name.startswith("sweep_")),
                         ids=lambda p: p.stem)
def test_margin_sign_agrees_with_status_on_every_example(path):
    result = certify(_shortened(load_design(path)))
    assert len(result.checks) >= 10
    assert _sign_problems(result) == []


def _designs():
    out = [(f"{g}-N{h}-{f}", make_design(g, horizon=h, formulation=f))
           for g in GAINS for h in (1, 2, 5) for f in ("sound", "paper")]
    rng = np.random.default_rng(20250601)
    for k in range(8):
        gains = (tuple(rng.uniform([20.0, 2.0], [3000.0, 500.0])),
                 tuple(rng.uniform([50.0, 100.0, 50.0], [400.0, 8000.0, 30000.0])))
        out.append((f"random{k}", make_design(gains, horizon=int(rng.integers(1, 8)))))
    return out


def test_margin_sign_agrees_with_status_on_the_suite_designs():
    problems = []
    statuses = set()
    for name, design in _designs():
        result = certify(design, simulate=False)
        statuses |= {c.status for c in result.checks}
        problems += [(name, *p) for p in _sign_problems(result)]
    assert problems == []
    assert {"pass", "fail"} <= statuses  # the designs exercise both sides
