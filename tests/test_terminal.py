"""Terminal sets (docs/derivation.md §7): the paper's X_T invariance test, the sound MRPI set.

Reference numbers from docs/derivation.md §7: with the Table 1 bounds in degrees, the fast design
(k = 2217, 422; β = 90, 2700, 27000) converges at j = 15 with 68 rows; the Table 2 gains empty
out at j = 57; the paper's box terminal set fails invariance on the ε3 row.
"""

import json

import numpy as np
import pytest
from _designs import make_design, stages
from hypothesis import given, settings
from hypothesis import strategies as st_
from scipy.optimize import linprog

from pamcert.certificate.terminal import sound_terminal, terminal_sets

Q_SIGNS = st_.lists(st_.one_of(st_.sampled_from([-1.0, 1.0]), st_.floats(-1.0, 1.0)),
                    min_size=50, max_size=50)


@pytest.fixture(scope="module")
def fast():
    s = stages(make_design("fast"))
    ts, checks = terminal_sets(s.design, s.model, s.sound, s.paper)
    return s, ts, {c.id: c for c in checks}


@pytest.fixture(scope="module")
def table2():
    s = stages(make_design("table2"))
    ts, checks = terminal_sets(s.design, s.model, s.sound, s.paper)
    return s, ts, {c.id: c for c in checks}


@pytest.fixture(scope="module")
def fast_extreme_points(fast):
    """Vertices of O_∞ found by LPs in fixed random directions (independent of pamcert)."""
    _, ts, _ = fast
    G, g = ts.sound.G, ts.sound.g
    rng = np.random.default_rng(1)
    pts = []
    for _ in range(24):
        d = rng.standard_normal(8) / g[:8]  # rows 0..7 are +e_i: scale by the box
        res = linprog(-d, A_ub=G, b_ub=g, bounds=[(None, None)] * 8, method="highs")
        assert res.status == 0
        pts.append(res.x)
    return np.array(pts)


def test_fast_design_converges_at_15_with_68_rows(fast):
    s, ts, checks = fast
    snd = ts.sound
    assert snd.status == "converged"
    assert snd.iterations == 15
    assert snd.G.shape == (68, 8) and snd.g.shape == (68,)
    assert checks["terminal.sound"].status == "pass"
    assert 0 < checks["terminal.sound"].margin <= 1
    assert snd.lp_count < snd.naive_lp_count
    assert "LMI" in checks["terminal.sound"].message


def test_terminal_set_lies_in_the_tightened_set_at_Ts(fast):
    s, ts, _ = fast
    H, h, _ = s.sound.one_sided(5, with_input=True)
    G, g = ts.sound.G, ts.sound.g
    # every row of X (tightened state rows and input rows at Ts) is a row of O_∞
    for row, rhs in zip(H, h, strict=True):
        hit = np.where(np.all(np.isclose(G, row, rtol=0, atol=0), axis=1))[0]
        assert hit.size == 1 and g[hit[0]] == rhs


def test_chebyshev_radius_is_the_inradius_at_the_origin(fast):
    _, ts, _ = fast
    snd = ts.sound
    inr = np.min(snd.g / np.linalg.norm(snd.G, axis=1))  # symmetric set: centre 0
    assert inr > 0
    np.testing.assert_allclose(snd.chebyshev_radius, inr, rtol=1e-6)


@settings(max_examples=25, deadline=None)
@given(weights=st_.lists(st_.floats(0.0, 1.0), min_size=24, max_size=24),
       scale=st_.floats(0.0, 1.0), q=Q_SIGNS)
def test_sound_terminal_set_is_invariant_in_simulation(fast, fast_extreme_points, weights,
                                                       scale, q):
    s, ts, _ = fast
    G, g = ts.sound.G, ts.sound.g
    w = np.array(weights)
    if w.sum() == 0:
        w[0] = 1.0
    z = scale * (1 - 1e-9) * (w / w.sum()) @ fast_extreme_points  # a point of O_∞
    assert np.all(G @ z <= g + 1e-12)
    A = s.model.loop.A
    w5 = np.linalg.matrix_power(A, 5) @ s.model.loop.D[:, 0]
    tol = 1e-9 * np.abs(g)
    for qi in q:
        z = A @ z + w5 * qi * s.sound.q_max
        assert np.all(G @ z <= g + tol)


def test_sound_terminal_set_invariant_from_vertices_with_worst_case_q(fast,
                                                                       fast_extreme_points):
    """Start at vertices and choose q(i) = ±q̄ to push the most active row outwards."""
    s, ts, _ = fast
    G, g = ts.sound.G, ts.sound.g
    A = s.model.loop.A
    w5 = np.linalg.matrix_power(A, 5) @ s.model.loop.D[:, 0] * s.sound.q_max
    for z in fast_extreme_points * (1 - 1e-9):
        for _ in range(50):
            cand = [A @ z + w5, A @ z - w5]
            z = max(cand, key=lambda v: np.max((G @ v - g) / np.abs(g)))
            assert np.all(G @ z <= g + 1e-9 * np.abs(g))


def test_truncated_set_is_not_invariant_and_cap_is_inconclusive(fast):
    """The simulation test has teeth: the set after 5 iterations is left by some trajectory."""
    s, _, _ = fast
    calls = []
    capped = sound_terminal(s.model.loop.A, s.sound, max_iterations=5,
                            progress=lambda j, total, label: calls.append(
                                (j, int(label.removesuffix(" rows")))))
    assert capped.status == "cap" and capped.iterations == 5
    assert [j for j, _ in calls] == [1, 2, 3, 4, 5]
    assert all(r2 >= r1 for (_, r1), (_, r2) in zip(calls, calls[1:], strict=False))
    G, g = capped.G, capped.g
    A = s.model.loop.A
    w5 = np.linalg.matrix_power(A, 5) @ s.model.loop.D[:, 0] * s.sound.q_max
    left = False
    for k in range(G.shape[0]):
        v = G[k] @ np.linalg.matrix_power(A, 1)
        res = linprog(-v, A_ub=G, b_ub=g, bounds=[(None, None)] * 8, method="highs")
        if -res.fun + abs(G[k] @ w5) > g[k] * (1 + 1e-6):
            left = True
            break
    assert left

    d = make_design("fast")
    from pamcert.certificate.terminal import _sound_check

    c = _sound_check(capped, d.mpc.formulation, s.sound)
    assert c.status == "inconclusive" and c.margin is None


def test_table2_sound_terminal_set_empties_at_57(table2):
    _, ts, checks = table2
    assert ts.sound.status == "empty"
    assert ts.sound.iterations == 57
    c = checks["terminal.sound"]
    assert c.status == "fail" and c.margin < 0
    assert "iteration 57" in c.message and ts.sound.empty_row in c.message


def test_paper_terminal_set_fails_on_eps3_row_table2(table2):
    s, ts, checks = table2
    p = ts.paper
    assert not p.invariant
    assert p.worst_row == "eps3"
    # independent value: the ε3 row of A_ζ has no r entries, and the input row of X_T only
    # involves r, so the LP separates: max over X' = Σ_j |A[eps3, j]| box_j (ε coordinates)
    A = s.model.loop.A
    assert np.all(A[4, :2] == 0) and np.all(s.paper.K_u[2:] == 0)
    box = np.concatenate([s.paper.state_bounds(5), s.sound.state_bounds(5)[5:]])
    push = s.paper.q_max * abs((np.linalg.matrix_power(A, 5) @ s.model.loop.D[:, 0])[4])
    slack = box[4] - (np.abs(A[4, 2:]) @ box[2:] + push)
    np.testing.assert_allclose(p.worst_slack, slack, rtol=1e-7)
    # the witness is a genuine counterexample: in X', and mapped outside the ε3 row
    x = p.witness
    assert np.all(p.G @ x <= p.g) and np.all(np.abs(x[5:]) <= box[5:])
    assert abs((A @ x)[4]) + push > box[4]
    assert checks["terminal.paper_invariant"].status == "warn"  # sound formulation
    assert p.G.shape == (12, 8)  # the paper's 10 state rows and 2 input rows


def test_paper_formulation_decides_on_paper_set_and_reports_sound_set():
    s = stages(make_design("fast", formulation="paper"))
    _, checks = terminal_sets(s.design, s.model, s.sound, s.paper)
    by = {c.id: c for c in checks}
    assert by["terminal.paper_invariant"].status == "fail"
    assert "eps3" in by["terminal.paper_invariant"].message
    assert by["terminal.sound"].status == "skip"  # computed (converged), not deciding


def test_table1_not_schur_is_not_iterated_and_fails():
    s = stages(make_design("table1"))  # ESO pole −1.745 (docs/derivation.md §2)
    ts, checks = terminal_sets(s.design, s.model, s.sound, s.paper)
    assert ts.sound.status == "not_schur" and ts.sound.G.shape == (0, 8)
    c = {c.id: c for c in checks}["terminal.sound"]
    assert c.status == "fail" and "not Schur" in c.message
    assert not ts.paper.invariant and ts.paper.worst_row == "eps3"


def test_empty_tightened_set_is_empty_at_iteration_zero():
    s = stages(make_design("fast", u_max=200.0))  # input room < 0 at Ts
    snd = sound_terminal(s.model.loop.A, s.sound)
    assert snd.status == "empty" and snd.iterations == 0 and snd.empty_row == "u"


def test_to_dict_json(fast, table2):
    for _, ts, _ in (fast, table2):
        d = ts.to_dict()
        json.dumps(d, allow_nan=False)
        assert set(d) == {"paper", "sound"}
        for key in ("invariant", "worst_row", "worst_slack"):
            assert key in d["paper"]
        for key in ("status", "iterations", "G", "g", "chebyshev_radius"):
            assert key in d["sound"]
    assert fast[1].to_dict()["sound"]["chebyshev_radius"] > 0
    assert table2[1].to_dict()["sound"]["chebyshev_radius"] is None


def _support(snd, k: int) -> float:
    res = linprog(-np.eye(8)[k], A_ub=snd.G, b_ub=snd.g, bounds=[(None, None)] * 8,
                  method="highs")
    assert res.status == 0
    return -res.fun


@pytest.mark.parametrize("dw_max", [None, 5.0])
def test_tightened_and_terminal_sets_change_with_horizon(dw_max):
    """Ts enters through φ(Ts), χ(Ts) (the base set X at Ts) and the disturbance A^Ts D of the
    terminal iteration. Without Δd, q reaches only the r coordinates (D_ζ = e_r2, A_ζ block
    upper triangular): the ε rows, and with them the Chebyshev radius set by an ε row, are the
    same for every Ts, although the set itself changes (issue: Ts = 1 reported the same
    iterations and radius as Ts = 5)."""
    out = {}
    for Ts in (1, 2, 5, 10):
        st = stages(make_design("fast", horizon=Ts, dw_max=dw_max))
        ts, checks = terminal_sets(st.design, st.model, st.sound, st.paper)
        assert ts.sound.status == "converged"
        out[Ts] = (st.sound, ts.sound, {c.id: c for c in checks})
    hs = sorted(out)
    for a, b in zip(hs, hs[1:], strict=False):
        (ta, sa, _), (tb, sb, _) = out[a], out[b]
        assert np.all(tb.state_bounds(b)[:2] < ta.state_bounds(a)[:2])  # r rows tighten
        assert tb.room(b) < ta.room(a)
        assert _support(sb, 1) < _support(sa, 1)  # O_inf shrinks along r2
        assert not (sa.G.shape == sb.G.shape and np.allclose(sa.g, sb.g))
    radii = [out[Ts][1].chebyshev_radius for Ts in hs]
    if dw_max is None:
        for Ts in hs:
            np.testing.assert_array_equal(out[Ts][0].phi[:, 2:], 0.0)
        assert max(radii) == pytest.approx(min(radii), rel=1e-9)
        assert out[5][1].binding_row.lstrip("+-").startswith("eps")
        assert "do not depend on Ts" in out[5][2]["terminal.sound"].message
    else:  # Δd enters the ε rows: the radius shrinks with Ts
        assert all(x > y for x, y in zip(radii, radii[1:], strict=False))


@pytest.mark.parametrize("Ts", [1, 2, 5])
def test_zero_l_message_matches_the_horizon(Ts):
    st = stages(make_design("fast", horizon=Ts))
    _, checks = terminal_sets(st.design, st.model, st.sound, st.paper)
    msg = {c.id: c for c in checks}["terminal.sound"].message
    assert f"Ts = {Ts}" in msg
    if Ts == 1:
        assert "l(i-1)" in msg and "Ts-2" not in msg
    elif Ts == 2:
        assert "l(0) = l(1) = 0" in msg
    else:
        assert f"s = Ts-2, Ts-1 = {Ts - 2}, {Ts - 1}" in msg
