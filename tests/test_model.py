"""Model stage: reference numbers of docs/derivation.md §1–4 and independent computations."""

import math

import numpy as np
import pytest

from pamcert.design.types import Plant
from pamcert.model import (
    closed_loop,
    consistency_error,
    discrete_pole,
    eso_error_matrix,
    lifted_coefficients,
    lifted_model,
    plant_coefficients,
)

PLANT = Plant(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
T = 0.01
TABLE1 = (np.array([100.0, 30.0]), np.array([300.0, 7000.0, 1750.0]))
TABLE2 = (np.array([70.0, 10.0]), np.array([150.0, 550.0, 100.0]))


def coef():
    return plant_coefficients(PLANT, math.radians(15), 1000.0)


def test_plant_coefficients_match_math_md():
    c = coef()
    np.testing.assert_allclose(c.b0, 0.0497359, rtol=1e-6)
    np.testing.assert_allclose(c.b1, 0.497359, rtol=1e-6)
    np.testing.assert_allclose(c.kw, 0.00828932, rtol=1e-6)
    np.testing.assert_allclose(c.w_max_model, 9.023, rtol=1e-4)


def test_plant_coefficients_by_hand():
    # den = pi * 64 * 1 * 0.09; b0 = 0.1*100*(0.27-0.09)/(2 den)
    den = math.pi * 64 * 0.09
    np.testing.assert_allclose(coef().b0, 0.1 * 100 * 0.18 / (2 * den), rtol=1e-14)


def _closed(k, beta):
    c = coef()
    lm = lifted_model(T, c.b1, beta)
    return lm, closed_loop(T, c.b0, k, lm, beta)


def test_table1_spectral_radius_and_eso_pole():
    _, cl = _closed(*TABLE1)
    eig = np.linalg.eigvals(cl.A)
    np.testing.assert_allclose(np.max(np.abs(eig)), 1.745226, atol=5e-7)
    assert np.min(eig.real) == pytest.approx(-1.745226, abs=5e-7)


def test_table2_poles():
    _, cl = _closed(*TABLE2)
    eig = np.linalg.eigvals(cl.A)
    np.testing.assert_allclose(np.max(np.abs(eig)), 0.998084, atol=5e-7)
    ar = np.sort_complex(np.linalg.eigvals(cl.A_r))
    np.testing.assert_allclose(ar, [0.997513 - 0.018492j, 0.997513 + 0.018492j], atol=1e-6)
    eso = np.sort(np.linalg.eigvals(eso_error_matrix(T, coef().b1, TABLE2[1])).real)
    np.testing.assert_allclose(eso, [-0.462403, 0.96432, 0.998084], atol=1e-5)


def test_lifted_characteristic_polynomial_matches_eso():
    """eig(A_eps) = roots of z^3 - m11 z^2 - m12 z - m13 and three zeros."""
    beta = TABLE2[1]
    m = lifted_coefficients(T, coef().b1, beta)
    roots = np.roots([1.0, -m["m11"], -m["m12"], -m["m13"]])
    lm = lifted_model(T, coef().b1, beta)
    eig = np.linalg.eigvals(lm.A_eps)
    nonzero = np.sort_complex(eig[np.abs(eig) > 1e-8])
    np.testing.assert_allclose(nonzero, np.sort_complex(roots), atol=1e-7)
    assert np.sum(np.abs(eig) <= 1e-8) == 3
    # and the same polynomial is the 3-state ESO error matrix's characteristic polynomial
    np.testing.assert_allclose(np.poly(eso_error_matrix(T, coef().b1, beta)),
                               [1.0, -m["m11"], -m["m12"], -m["m13"]], rtol=1e-10, atol=1e-12)


def test_closed_loop_block_triangular_spectrum():
    lm, cl = _closed(*TABLE2)
    eig = np.sort_complex(np.linalg.eigvals(cl.A))
    expected = np.sort_complex(np.concatenate([np.linalg.eigvals(cl.A_r),
                                               np.linalg.eigvals(lm.A_eps)]))
    np.testing.assert_allclose(eig, expected, atol=1e-7)


@pytest.mark.parametrize("gains", [TABLE1, TABLE2])
def test_consistency_derived_vs_paper_printed(gains):
    beta = gains[1]
    b1 = coef().b1
    assert consistency_error(lifted_model(T, b1, beta), T, b1, beta) < 1e-9
    assert consistency_error(lifted_model(T, b1, beta, paper_printed_B=True), T, b1, beta) > 1e-4


def test_r_dynamics_reproduce_observer_and_td_equations():
    """r(i+1) from A_r, B_r, C_r, D_r, E_r equals the TD/observer recursions directly."""
    rng = np.random.default_rng(1)
    k, beta = TABLE2
    c = coef()
    lm, cl = _closed(k, beta)
    s_hat = rng.standard_normal(3)
    v = rng.standard_normal(2)
    eps1 = rng.standard_normal()
    cc, ell, fhan = rng.standard_normal(), rng.standard_normal(3), rng.standard_normal()
    r = v - s_hat[:2]
    u = k[0] * r[0] + k[1] * r[1] + cc - s_hat[2] / c.b0
    s1n = s_hat[0] + T * s_hat[1] + T * beta[0] * eps1 + T * ell[0]
    s2n = (-T * c.b1 * s_hat[0] + s_hat[1] + T * s_hat[2] + T * c.b0 * u
           + T * beta[1] * eps1 + T * ell[1])
    vn = np.array([v[0] + T * v[1], v[1] + T * fhan])
    q = T * fhan + T * c.b1 * s_hat[0]
    zeta = np.concatenate([r, [eps1, 0, 0, 0, 0, 0]])
    h = np.concatenate([[cc], ell])
    pred = cl.A @ zeta + cl.B @ h + cl.D[:, 0] * q
    np.testing.assert_allclose(pred[:2], vn - [s1n, s2n], rtol=1e-12, atol=1e-12)


def test_discrete_pole_matches_python_control_damp():
    import control
    _, cl = _closed(*TABLE2)
    sys = control.ss(cl.A_r, np.zeros((2, 1)), np.eye(2), np.zeros((2, 1)), T)
    wn, zeta, poles = control.damp(sys, doprint=False)
    for w, z, p in zip(wn, zeta, poles, strict=True):
        ours = discrete_pole("tracking", p, T)
        np.testing.assert_allclose([ours.wn, ours.damping], [w, z], rtol=1e-10)


def test_stability_check_names_eso_pole_and_hint():
    from conftest import make_design

    from pamcert.model import build_model, check_stability

    d = make_design("table1")
    model = build_model(d)
    check = check_stability(model, d.gains.beta, d.gains.k)
    assert check.status == "fail"
    assert "ESO pole at -1.74523" in check.message
    assert "T*beta1 = 3 > 2" in check.message
    np.testing.assert_allclose(check.margin, 1 - 1.745226, atol=1e-6)
    ok = check_stability(build_model(make_design("table2")), d.gains.beta, d.gains.k)
    assert ok.status == "pass" and ok.margin == pytest.approx(1 - 0.998084, abs=1e-6)
