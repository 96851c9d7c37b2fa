"""Ultimate bound (docs/derivation.md §8): Θ, Ω, σ, σ_paper (deviation D6), tracking-error bound."""

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest
from _designs import DEG, lyapunov_P, make_design, stages

from pamcert.certificate.bound import ultimate_bound
from pamcert.design.types import Requirements


def vertex_max_norm(half: np.ndarray) -> float:
    """max ‖ζ‖ over the vertices of the box |ζ_i| ≤ half_i (enumerated)."""
    return max(np.linalg.norm(np.array(sg) * half)
               for sg in itertools.product((-1.0, 1.0), repeat=len(half)))


def run(design, formulation="sound"):
    s = stages(design)
    P = lyapunov_P(s.model.loop.A, np.asarray(design.mpc.Q))
    t = s.sound if formulation == "sound" else s.paper
    b, checks = ultimate_bound(design, s.model, t, P)
    return s, P, b, {c.id: c for c in checks}


@pytest.fixture(scope="module")
def table2():
    return run(make_design("table2"))


def test_table2_sigma_matches_math_md(table2):
    _, P, b, checks = table2
    np.testing.assert_allclose(b.sigma, 4.6e9, rtol=0.01)
    np.testing.assert_allclose(b.sigma_paper, 2.7e20, rtol=0.01)
    assert 5e4 < b.tracking_bound < 2e5  # "~1e5 rad"
    assert b.vacuous
    assert checks["bound.finite"].status == "pass"
    c = checks["bound.informative"]
    assert c.status == "warn" and "vacuous" in c.message
    orders = math.log10(b.tracking_bound / (15 * DEG))
    assert f"{orders:.1f} orders of magnitude" in c.message
    np.testing.assert_allclose(c.margin, -orders, rtol=1e-12)


def test_theta_against_vertex_enumeration_on_small_boxes():
    # boxes only slightly larger than the tightening: r̄ = 1.1 φ(Ts), small ε bounds
    base = stages(make_design("table2"))
    phi5 = base.sound.phi[5]
    d = make_design("table2", r_max=(1.1 * phi5[0], 1.1 * phi5[1]),
                    eps_max=(0.01 * DEG, 0.1 * DEG, 0.5 * DEG))
    s, _, b, _ = run(d)
    for i, sstep in enumerate(range(1, 6)):
        half = s.sound.bounds - s.sound.phi[sstep]
        assert np.all(half > 0)
        np.testing.assert_allclose(b.Theta[i], vertex_max_norm(half), rtol=1e-12)


def test_omega_against_enumeration_with_and_without_delta_d():
    for dw in (None, 80.0):
        d = make_design("fast", dw_max=dw)
        s, _, b, _ = run(d)
        A, D = s.model.loop.A, s.model.loop.D[:, 0]
        q = s.sound.q_max
        T = 0.01
        cols = [D * q]
        if dw is not None:
            Fe = s.model.lifted.Fe
            cols += [np.concatenate([[0, 0], Fe[:, m]]) * T ** (3 - m) * dw for m in range(3)]
        V = np.column_stack(cols)
        for i, sstep in enumerate(range(1, 6)):
            An = np.linalg.matrix_power(A, sstep - 1)
            best = max(np.linalg.norm(An @ V @ np.array(sg))
                       for sg in itertools.product((-1.0, 1.0), repeat=V.shape[1]))
            np.testing.assert_allclose(b.Omega[i], best, rtol=1e-12)
        if dw is None:
            np.testing.assert_allclose(b.Omega[0], q, rtol=1e-15)  # ‖D‖ = 1


def test_sigma_formula_and_paper_relation_on_constructed_case():
    # horizon 1: σ = λ̄(P)(2ΘΩ + Ω²), the paper's form has λ̄(P)², so σ_paper/σ = λ̄(P)
    d = make_design("fast", horizon=1)
    s, P, b, _ = run(d)
    lam_P = np.linalg.eigvalsh(P)[-1]
    th, om = b.Theta[0], b.Omega[0]
    np.testing.assert_allclose(b.sigma, lam_P * (2 * th * om + om**2), rtol=1e-12)
    np.testing.assert_allclose(b.sigma_paper / b.sigma, lam_P, rtol=1e-12)
    # Ts = 5 with Q = 2 I: the λ̄(Q) terms differ by λ̄(Q)² / λ̄(Q) = 2
    d = dataclasses.replace(make_design("fast"), mpc=dataclasses.replace(
        make_design("fast").mpc, Q=2 * np.eye(8)))
    s, P, b, _ = run(d)
    lam_P = np.linalg.eigvalsh(P)[-1]
    terms = 2 * b.Theta * b.Omega + b.Omega**2
    np.testing.assert_allclose(b.sigma, lam_P * terms[-1] + 2 * terms[:-1].sum(), rtol=1e-12)
    np.testing.assert_allclose(b.sigma_paper, lam_P**2 * terms[-1] + 4 * terms[:-1].sum(),
                               rtol=1e-12)
    # tracking bound ‖M‖ λmin(Q)^-1/2 σ^1/2 with ‖M‖ = √2 (M Mᵀ = 2 I)
    np.testing.assert_allclose(b.tracking_bound, math.sqrt(2) * math.sqrt(b.sigma / 2),
                               rtol=1e-12)


def test_paper_form_sigma_is_infinite():
    _, _, b, checks = run(make_design("table2", formulation="paper"), formulation="paper")
    assert math.isinf(b.sigma) and math.isinf(b.sigma_paper) and np.all(np.isinf(b.Theta))
    assert checks["bound.finite"].status == "fail"
    assert "[5, 6, 7]" in checks["bound.finite"].message
    assert checks["bound.informative"].status == "skip"
    d = b.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["sigma"] is None and d["tracking_bound"] is None and d["Theta"][0] is None


def test_requirement_decides_informative(table2):
    s, P, b, _ = table2
    for req, status in ((1e6, "pass"), (0.01, "warn")):
        d = dataclasses.replace(s.design, requirements=Requirements(tracking_error_max=req))
        _, checks = ultimate_bound(d, s.model, s.sound, P)
        c = {c.id: c for c in checks}["bound.informative"]
        assert c.status == status
        np.testing.assert_allclose(c.margin, math.log10(req / b.tracking_bound), rtol=1e-12)


def test_informative_pass_below_s1_max_on_constructed_small_disturbance(table2):
    s, P, _, _ = table2
    tiny = dataclasses.replace(s.sound, disturbance_max=s.sound.disturbance_max * 1e-14)
    b, checks = ultimate_bound(s.design, s.model, tiny, P)
    assert b.tracking_bound < 15 * DEG and not b.vacuous
    assert {c.id: c for c in checks}["bound.informative"].status == "pass"


def test_to_dict_keys(table2):
    d = table2[2].to_dict()
    json.dumps(d, allow_nan=False)
    for key in ("Theta", "Omega", "sigma", "sigma_paper", "tracking_bound", "vacuous"):
        assert key in d
    assert len(d["Theta"]) == 5


def test_tracking_matrix_maps_zeta_to_the_tracking_error():
    """e_s = v − s = (v − ŝ) − (s − ŝ) = r − ε: M ζ reproduces it for a random state."""
    from pamcert.certificate.bound import M_TRACKING

    rng = np.random.default_rng(3)
    v, s, s_hat = rng.standard_normal(2), rng.standard_normal(2), rng.standard_normal(3)
    r = v - s_hat[:2]
    eps = np.array([s[0] - s_hat[0], s[1] - s_hat[1], 0.0])
    zeta = np.concatenate([r, eps, rng.standard_normal(3)])
    np.testing.assert_allclose(M_TRACKING @ zeta, v - s, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(M_TRACKING, 2), np.sqrt(2), rtol=1e-12)


def test_sigma_from_by_hand():
    from pamcert.certificate.bound import sigma_from

    # s = 1, 2 with λ̄(Q) = 1: (2·1·0.5 + 0.25) + (2·2·1 + 1); s = Ts = 3 with Ω = 0 adds 0
    # even with Θ = inf (λ̄(P) = 10)
    assert sigma_from(np.array([1.0, 2.0, np.inf]), np.array([0.5, 1.0, 0.0]), 10.0,
                      1.0) == 6.25
    # the terminal term carries λ̄(P): 10 (2·3·0.5 + 0.25)
    assert sigma_from(np.array([1.0, 3.0]), np.array([0.0, 0.5]), 10.0, 1.0) == 32.5


def test_disturbance_radius_by_hand():
    from pamcert.certificate.bound import disturbance_radius

    A = np.diag([0.5, 2.0])
    E = np.array([[1.0, 1.0], [0.0, 1.0]])
    w = np.array([1.0, 2.0])
    # s = 2: A E diag(w) = [[0.5, 1], [0, 4]]; vertices ±: (1.5, 4) and (−0.5, −4)
    assert disturbance_radius(A, E, w, 2) == pytest.approx(math.hypot(1.5, 4.0), rel=1e-15)
    # s = 1: E diag(w) = [[1, 2], [0, 2]]: (3, 2)
    assert disturbance_radius(A, E, w, 1) == pytest.approx(math.hypot(3.0, 2.0), rel=1e-15)


def test_box_radius_counts_an_empty_row_as_zero():
    from pamcert.certificate.bound import box_radius

    s = stages(make_design("table2"))
    t = s.sound
    phi = t.phi.copy()
    phi[1] = 0.0
    phi[1, 0] = 2 * t.bounds[0]  # r1 row empty at s = 1: contributes 0, not −r̄1
    b = box_radius(dataclasses.replace(t, phi=phi), 1)
    assert b == pytest.approx(float(np.linalg.norm(np.r_[0.0, t.bounds[1:]])), rel=1e-15)


def test_tracking_bound_uses_the_smallest_eigenvalue_of_Q():
    Q = np.diag(np.linspace(0.5, 4.0, 8))
    base = make_design("fast")
    d = dataclasses.replace(base, mpc=dataclasses.replace(base.mpc, Q=Q))
    _, _, b, _ = run(d)
    assert (b.lambda_min_Q, b.lambda_max_Q) == (0.5, 4.0)
    np.testing.assert_allclose(b.tracking_bound, math.sqrt(2) * math.sqrt(b.sigma / 0.5),
                               rtol=1e-12)
