"""The disturbance model: the columns of E, their bounds, and the assumption each rests on."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import DEG, make_design

from pamcert.certificate.assumptions import analyse_assumptions
from pamcert.certificate.disturbance_bounds import nominal_coefficients
from pamcert.certificate.disturbances import disturbance_model, disturbance_stage
from pamcert.certificate.tightening import tighten
from pamcert.design.types import CertificateSettings
from pamcert.model import build_model

PAPER = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)


def _q_by_hand(design) -> float:
    """q̄ = T r_s + T b1 (s̄1 + r̄1) with the paper's plant (docs/derivation.md §4)."""
    b1 = nominal_coefficients(PAPER)["b1"]
    return design.T * 100 * DEG + design.T * b1 * (15 * DEG + 20 * DEG)


def test_q_only_when_dd_is_neglected_in_design_model_scope():
    d = make_design("fast")
    m = build_model(d)
    dm, checks = disturbance_stage(d, m)
    assert checks == []
    assert dm.sources == ("q",) and dm.dd_max is None and dm.eta1_max is None
    assert dm.eta1 is not None  # computed for the ledger, not used by the sets
    np.testing.assert_array_equal(dm.E[:, 0], m.loop.D[:, 0])
    # one product and two sums of floats: a few ulps
    np.testing.assert_allclose(dm.w_max, [_q_by_hand(d)], rtol=1e-14)


def test_dd_columns_are_the_fe_taps_with_their_powers_of_T():
    d = make_design("fast", dw_max=7.5)
    m = build_model(d)
    dm = disturbance_model(d, m)
    T = d.T
    assert dm.sources == ("q", "dw", "dw", "dw") and dm.dd_max == 7.5
    np.testing.assert_array_equal(dm.E[:2, 1:], 0.0)
    np.testing.assert_array_equal(dm.E[2:, 1:], m.lifted.Fe[:, :3])
    np.testing.assert_allclose(dm.w_max[1:], [T**3 * 7.5, T**2 * 7.5, T * 7.5], rtol=1e-15)


def test_sampled_plant_scope_adds_three_eta1_columns():
    base = make_design("fast")
    d = dataclasses.replace(base, certificate=CertificateSettings(
        scope="sampled-plant", neglect=("dw",)))
    dm = disturbance_model(d, build_model(d))
    assert dm.sources == ("q", "sampled_data", "sampled_data", "sampled_data")
    # η̄1 = (T/2) θ̈̄, θ̈̄ = b0 ū + b1 s̄1 + w̄d (given w̄d = 10), by hand
    c = nominal_coefficients(PAPER)
    eta = 0.005 * (c["b0"] * 1000 + c["b1"] * 15 * DEG + 10.0)
    # the bound is rounded outward over the parameter box: equal to a few ulps at a point box
    assert dm.eta1_max == pytest.approx(eta, rel=1e-12)
    np.testing.assert_array_equal(dm.w_max[1:], [dm.eta1_max] * 3)


def test_tightening_and_ledger_read_the_given_model():
    """A model with a different Δ̄d changes what tighten and the ledger use: they read it
    instead of computing their own."""
    d = make_design("fast", dw_max=7.5)
    m = build_model(d)
    dm = disturbance_model(d, m)
    own, _ = tighten(d, m)
    given, _ = tighten(d, m, disturbances=dm)
    np.testing.assert_array_equal(own.phi, given.phi)
    other = dataclasses.replace(dm, dd_max=2 * dm.dd_max, w_max=dm.w_max * np.array([1, 2, 2, 2]))
    t2, _ = tighten(d, m, disturbances=other)
    assert t2.dd_max == 15.0 and np.all(t2.phi[1:, 2:5] > own.phi[1:, 2:5])
    assert analyse_assumptions(d, m, disturbances=other, eta1_ratios=False).dd_used == 15.0
