"""Shared cases of the real-sampled-loop tests (the polytope, the simulation's cross-check).

Two designs: the certified example with the slower tracking gain k2 = 200 (both sampled local
checks are proved for it in the direct form) and the shipped example itself (its settled level
is proved only in the increment form).
"""

from __future__ import annotations

import re

import numpy as np
from conftest import CERTIFIED_CORE, EXAMPLES

import pamcert.certificate.sampled as sl
from pamcert.design.loader import load_design
from pamcert.pipeline import certify

__all__ = ["k200_case", "loop_by_hand", "shipped_case"]


def k200_case(folder):
    """(design, result, polytope) of the k2 = 200 variant, written into ``folder``."""
    text = re.sub(r'omega_c = .*\n', 'k = [2895, 200]\n', CERTIFIED_CORE)
    p = folder / "k200.toml"
    p.write_text(text, encoding="utf-8")
    d = load_design(p)
    r = certify(d, simulate=False)
    status = {c.id: c.status for c in r.checks}
    assert status["sampled.local_invariant"] == "pass"
    poly = sl.sampled_polytope(d, r.model, r.sampled_local)
    assert poly is not None
    return d, r, poly


def shipped_case():
    """(design, result, polytope) of ``examples/certified.toml`` (increment form, q_ss)."""
    d = load_design(EXAMPLES / "certified.toml")
    r = certify(d, simulate=False)
    poly = sl.sampled_polytope(d, r.model, r.sampled_local)
    assert poly is not None and poly.method == "rate" and poly.level == "q_ss"
    return d, r, poly


def loop_by_hand(d, r):
    """The nominal real loop at θ0 = 0: the ZOH plant rows put on the controller rows by hand
    (not :func:`sl.sampled_loop`). Returns (maps, Γ, M)."""
    coef = r.model.coefficients
    maps = sl.controller_maps(d, r.model, r.sampled_local.K0)
    Phi, Gam = sl.plant_zoh(coef.b1 + d.plant.g / d.plant.l, d.T)
    M = maps.M_ctrl.copy()
    M[0:2, 0:2] = Phi
    M[0:2] += np.outer(Gam, coef.b0 * maps.K_u)
    return maps, Gam, M
