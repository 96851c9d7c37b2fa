"""Tightening stage (docs/derivation.md §6): q̄, φ(s), χ(s), input room, non-emptiness checks.

φ and χ are compared with brute force: the worst case over every sign sequence of the
disturbance, propagated through A_ζ step by step (no support-function formula involved).
"""

import itertools
import json
import math

import numpy as np
import pytest
from _designs import DEG, make_design, stages

from pamcert.certificate.tightening import DD_NEGLECTED, PAPER_ROWS, SOUND_ROWS, tighten
from pamcert.model import simulate_eso_errors

B0_TABLE1 = 0.0497359  # docs/derivation.md §1
B1_TABLE1 = 0.497359


def q_max_reference() -> float:
    """q̄ = T r_s + T b1 (s̄1 + r̄1) with the Table 1 numbers of docs/derivation.md §4."""
    return 0.01 * 100 * DEG + 0.01 * B1_TABLE1 * (15 * DEG + 20 * DEG)


def brute_force_phi(A, D, rows, q_max, s):
    """max over q ∈ {±q̄}^s of |rows ζ(s)|, ζ(0) = 0, ζ(j+1) = A ζ(j) + D q(j)."""
    best = np.zeros(rows.shape[0])
    for signs in itertools.product((-1.0, 1.0), repeat=s):
        z = np.zeros(8)
        for sg in signs:
            z = A @ z + D * sg * q_max
        best = np.maximum(best, np.abs(rows @ z))
    return best


def test_q_max_matches_math_md_formula():
    st = stages(make_design("table2"))
    np.testing.assert_allclose(st.sound.q_max, q_max_reference(), rtol=1e-6)


@pytest.mark.parametrize("gains", ["table2", "fast"])
def test_phi_and_chi_match_brute_force_sign_enumeration(gains):
    st = stages(make_design(gains))
    A, D = st.model.loop.A, st.model.loop.D[:, 0]
    K_u = np.array([*st.design.gains.k, 0, 0, 0, 0, 0, 0])
    for s in range(0, 5):
        phi_bf = brute_force_phi(A, D, np.eye(8), st.sound.q_max, s)
        chi_bf = brute_force_phi(A, D, K_u[None, :], st.sound.q_max, s)[0]
        np.testing.assert_allclose(st.sound.phi[s], phi_bf, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(st.sound.chi[s], chi_bf, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(st.paper.phi[s], phi_bf[:5], rtol=1e-12, atol=1e-15)
    # q enters r2 only, and the ESO block does not see r: phi of every eps row is 0 without Δd
    assert np.all(st.sound.phi[:, 2:] == 0)
    np.testing.assert_allclose(st.sound.phi[1], [0, st.sound.q_max, 0, 0, 0, 0, 0, 0])


def test_input_room_formulas_sound_and_paper():
    st = stages(make_design("fast"))
    t = st.sound
    k2 = 422.0
    offset = (10.0 + 100 * DEG) / B0_TABLE1  # (w̄d + hε3)/b0, reference b0 of derivation §1
    np.testing.assert_allclose(t.input_offset, offset, rtol=1e-6)
    np.testing.assert_allclose(t.chi[1], q_max_reference() * k2, rtol=1e-6)  # K_u D = k2
    np.testing.assert_allclose(t.input_room[1:], 1000.0 - offset - t.chi[1:], rtol=1e-6)
    assert t.input_room[0] == 1000.0  # exact at s = 0
    np.testing.assert_allclose(t.input_room_paper, 1000.0 + 10.0 + 100 * DEG - t.chi,
                               rtol=1e-12)


def test_sound_and_paper_rows():
    st = stages(make_design("table2"))
    assert st.sound.row_names == SOUND_ROWS and len(SOUND_ROWS) == 8
    assert st.paper.row_names == PAPER_ROWS and len(PAPER_ROWS) == 5
    np.testing.assert_allclose(st.sound.bounds, [20 * DEG, 50 * DEG, DEG, 10 * DEG,
                                                 100 * DEG, DEG, DEG, DEG], rtol=1e-15)
    H, h, names = st.paper.one_sided(5)
    assert H.shape == (10, 8) and len(names) == 10  # "the paper's 10 rows"
    H, h, names = st.sound.one_sided(3, with_input=True)
    assert H.shape == (18, 8) and names[-2:] == ("+u", "-u")
    z = np.zeros(8)
    z[1] = st.sound.state_bounds(3)[1]  # on the +r2 face
    np.testing.assert_allclose((H @ z - h)[1], 0.0, atol=1e-15)
    assert h[-1] == st.sound.input_room[3]


def test_checks_pass_with_relative_room_margin():
    st = stages(make_design("fast"))
    _, checks = tighten(st.design, st.model)
    by = {c.id: c for c in checks}
    assert by["sets.state_nonempty"].status == "pass"
    assert by["sets.input_nonempty"].status == "pass"
    phi_bf = brute_force_phi(st.model.loop.A, st.model.loop.D[:, 0], np.eye(8),
                             st.sound.q_max, 5)
    rel = (st.sound.bounds - phi_bf) / st.sound.bounds  # φ is largest at s = Ts
    np.testing.assert_allclose(by["sets.state_nonempty"].margin, rel.min(), rtol=1e-9)
    assert "r2" in by["sets.state_nonempty"].message  # the binding row
    np.testing.assert_allclose(by["sets.input_nonempty"].margin,
                               st.sound.input_room[1:].min() / 1000.0, rtol=1e-12)


def test_bounds_too_tight_report_first_empty_step():
    q = q_max_reference()
    # φ_r2(1) = q̄ < 1.5 q̄ < φ_r2(2) = q̄ (1 + |1 − T b0 k2|)  (Table 2: k2 = 10)
    assert 1.5 * q < q * (1 + abs(1 - 0.01 * B0_TABLE1 * 10))
    d = make_design("table2", r_max=(20 * DEG, 1.5 * q))
    st = stages(d)
    _, checks = tighten(d, st.model)
    c = {c.id: c for c in checks}["sets.state_nonempty"]
    assert c.status == "fail" and c.margin < 0
    assert "r2" in c.message and "s = 2" in c.message
    assert c.key == "constraints.r_max[1]"


def test_input_room_empty_in_sound_form_but_not_in_paper_form():
    d = make_design("table2", u_max=200.0)  # (w̄d + hε3)/b0 ≈ 236 > 200
    st = stages(d)
    c = {c.id: c for c in tighten(d, st.model)[1]}["sets.input_nonempty"]
    assert c.status == "fail" and "s = 1" in c.message and c.margin < 0
    c = {c.id: c for c in tighten(d, st.model, formulation="paper")[1]}["sets.input_nonempty"]
    assert c.status == "pass"  # the paper's loosening (deviation D4) hides it


def test_delta_d_neglected_is_recorded():
    st = stages(make_design("table2"))
    assert DD_NEGLECTED in st.sound.assumptions and st.sound.dd_max is None


def test_delta_d_enters_like_q_and_covers_the_true_eso_response():
    dw = 50.0
    d = make_design("fast", dw_max=dw)
    st = stages(d)
    t = st.sound
    assert t.dd_max == dw and not any(a == DD_NEGLECTED for a in t.assumptions)
    T = 0.01
    beta = d.gains.beta
    # the 3-state ESO error (12)-(14) driven by Δd only, from a zero history: its worst case
    # over Δd ∈ {±dw}^s must be covered by phi of the eps rows (a sound over-approximation)
    for s in range(1, 5):
        worst = np.zeros(3)
        for signs in itertools.product((-1.0, 1.0), repeat=s):
            eps = simulate_eso_errors(T, st.model.coefficients.b1, beta, np.zeros(3),
                                      np.zeros((s, 3)), dw * np.array(signs))
            worst = np.maximum(worst, np.abs(eps[-1]))
        assert np.all(worst <= t.phi[s, 2:5] * (1 + 1e-9))
        assert np.all(t.phi[s, 2:5] > 0)
    # exactness for the documented over-approximation: independent inputs q, T³Δd, T²Δd, TΔd
    A, D, Fe = st.model.loop.A, st.model.loop.D[:, 0], st.model.lifted.Fe
    E = np.column_stack([D, np.vstack([np.zeros((2, 3)), Fe[:, :3]])])
    wmax = np.array([t.q_max, T**3 * dw, T**2 * dw, T * dw])
    for s in (1, 2):
        best = np.zeros(8)
        for seq in itertools.product(itertools.product((-1.0, 1.0), repeat=4), repeat=s):
            z = np.zeros(8)
            for w in seq:
                z = A @ z + E @ (np.array(w) * wmax)
            best = np.maximum(best, np.abs(z))
        np.testing.assert_allclose(t.phi[s], best, rtol=1e-12, atol=1e-15)


def test_to_dict_is_json_native_with_issue_keys():
    st = stages(make_design("table2"))
    for t in (st.sound, st.paper):
        d = t.to_dict()
        json.dumps(d, allow_nan=False)
        for key in ("q_max", "rows", "bounds", "phi", "chi", "input_room", "input_room_paper",
                    "assumptions"):
            assert key in d
        assert len(d["phi"]) == 6 and len(d["phi"][0]) == len(d["rows"])
        assert all(isinstance(x, float) and math.isfinite(x) for x in d["chi"])


def test_unknown_formulation_is_a_design_error():
    from pamcert.errors import DesignFileError

    st = stages(make_design("table2"))
    with pytest.raises(DesignFileError, match="mpc.formulation"):
        tighten(st.design, st.model, formulation="literal")


def test_q_max_uses_a_reference_envelope_above_s1():
    # |ŝ1| ≤ v̄1 + r̄1 with v̄1 = max(s̄1, ref_max[0]): the envelope's 20° replaces s̄1 = 15°
    d = make_design("table2", ref_max=(20 * DEG, 40 * DEG))
    st = stages(d)
    want = 0.01 * 100 * DEG + 0.01 * st.model.coefficients.b1 * (20 * DEG + 20 * DEG)
    assert st.sound.q_max == pytest.approx(want, rel=1e-14)
    below = stages(make_design("table2", ref_max=(10 * DEG, 40 * DEG)))
    assert below.sound.q_max == pytest.approx(q_max_reference(), rel=1e-6)  # s̄1 kept


def test_delta_d_columns_carry_t3_t2_t_bounds():
    dw, T = 50.0, 0.01
    t = stages(make_design("fast", dw_max=dw)).sound
    np.testing.assert_allclose(t.disturbance_max, [t.q_max, T**3 * dw, T**2 * dw, T * dw],
                               rtol=1e-15)


def test_state_check_fails_at_exactly_zero_room():
    """A row whose tightened bound is exactly 0 is empty as a strict inequality: fail."""
    import dataclasses

    from pamcert.certificate import tightening

    t = stages(make_design("table2")).sound
    phi = t.phi.copy()
    phi[2, 1] = t.bounds[1]  # room exactly 0 on r2 at s = 2
    c = tightening._state_check(dataclasses.replace(t, phi=phi))
    assert c.status == "fail" and c.margin == 0.0
    assert "from step s = 2" in c.message and "constraints.r_max[1]" in c.message
    phi[2, 1] = math.nextafter(t.bounds[1], 0.0)  # one ulp of room: pass
    c = tightening._state_check(dataclasses.replace(t, phi=phi))
    assert c.status == "pass" and 0.0 < c.margin < 1e-15
