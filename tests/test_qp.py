"""The condensed QP of Prob 1 (pamcert.certificate.qp) against a step-by-step simulation.

The oracle is the prediction model (26) run forward in this file, one step at a time:
ζ̂(s+1) = A ζ̂(s) + B h(s) + C l̂(s), h(s) = [c(s); l(s)], l̂(s) = [l(s−1); l(s−2)] with the
pre-horizon values l(−1), l(−2) taken from the parameter vector. For random decisions and
parameters every row value A z − E p of the condensed form, every bound, the cost and the
state-space (sparse) form must equal what the simulation gives: a wrong history index, a
dropped ĉ(s) or ŝ3/b0 term, a wrong sign or an off-by-one in the fixed l-steps changes a row
value by O(1). Tolerance 1e-9 relative to the size of the terms: the condensed matrices are
products of up to Ts powers of A (entries ≤ 1.5 here), so rounding is ~Ts · 1e-16 · scale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import make_design

from pamcert.certificate.qp import (
    EMPTY_TERMINAL_ROW,
    NH,
    NL,
    NP,
    NZ,
    InputRows,
    QPWeights,
    StateRows,
    TerminalRows,
    build_qp,
    qp_from_certificate,
)
from pamcert.certificate.tightening import tighten
from pamcert.model import build_model

N = 5
RTOL = 1e-9


def _system(rng):
    A = rng.standard_normal((NZ, NZ))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((NZ, NH)), rng.standard_normal((NZ, 2 * NL))


def _spd(rng, n):
    M = rng.standard_normal((n, n))
    return M @ M.T + n * np.eye(n)


def _simulate(A, B, C, H, p, horizon):
    """ζ̂(0..Ts) of model (26) for decisions H (4 Ts,) and parameters p (15,)."""
    lbar = p[NZ: NZ + 2 * NL]

    def l_of(j):
        if j >= 0:
            return H[NH * j + 1: NH * j + NH]
        return lbar[NL * (-j - 1): NL * (-j)]  # l(−1) = l̄[0:3], l(−2) = l̄[3:6]

    z = [p[:NZ].copy()]
    for s in range(horizon):
        lhat = np.concatenate([l_of(s - 1), l_of(s - 2)])
        z.append(A @ z[s] + B @ H[NH * s: NH * s + NH] + C @ lhat)
    return z


def _cost(z, H, Q, R, P, horizon):
    J = sum(z[s] @ Q @ z[s] for s in range(horizon)) + z[horizon] @ P @ z[horizon]
    return J + sum(H[NH * s: NH * s + NH] @ R @ H[NH * s: NH * s + NH] for s in range(horizon))


@pytest.fixture(params=[("sound", 1), ("paper", 2), ("sound-with-s0", 3)], ids=lambda x: x[0])
def case(request):
    kind, seed = request.param
    rng = np.random.default_rng(seed)
    A, B, C = _system(rng)
    Q, R, P = _spd(rng, NZ), _spd(rng, NH), _spd(rng, NZ)
    G = np.eye(NZ)[:5] if kind == "paper" else np.eye(NZ)
    bounds = rng.uniform(1.0, 2.0, (N + 1, G.shape[0]))
    steps = tuple(range(0, N)) if kind == "paper" else tuple(range(1, N))
    if kind == "sound-with-s0":
        steps = (0, *steps)
    K_u = np.concatenate([rng.standard_normal(2), np.zeros(6)])
    room = rng.uniform(3.0, 4.0, N + 1)
    G_T, g_T = rng.standard_normal((4, NZ)), rng.uniform(0.5, 1.0, 4)
    exact0 = kind != "paper"
    zero_l = (N - 2, N - 1) if exact0 else ()
    b0, u_max = 0.05, 1000.0
    data = build_qp(A, B, C, weights=QPWeights(Q, R, P), horizon=N,
                    state=StateRows(G, bounds, steps, tuple(f"g{k}" for k in range(G.shape[0]))),
                    inputs=InputRows(K_u, b0, u_max, room, exact0),
                    terminal=TerminalRows(G_T, g_T, tuple(f"T{k}" for k in range(4))),
                    zero_l_steps=zero_l, zeta_scale=rng.uniform(0.5, 2.0, NZ))
    return dict(rng=rng, A=A, B=B, C=C, Q=Q, R=R, P=P, G=G, bounds=bounds, steps=steps, K_u=K_u,
                room=room, G_T=G_T, g_T=g_T, exact0=exact0, zero_l=zero_l, b0=b0, u_max=u_max,
                data=data)


def _expected_rows(c, z, H, p):
    """name -> (value, lo, hi) of every row of Prob 1, from the simulation."""
    out = {}
    for s in c["steps"]:
        for k in range(c["G"].shape[0]):
            b = c["bounds"][s, k]
            out[f"g{k}@s={s}"] = (c["G"][k] @ z[s], -b, b)
    for s in range(N):
        u = c["K_u"] @ z[s] + H[NH * s]
        if s == 0 and c["exact0"]:
            out["u@s=0"] = (u - p[NP - 1] / c["b0"], -c["u_max"], c["u_max"])
        else:
            out[f"u@s={s}"] = (u, -c["room"][s], c["room"][s])
    for k in range(4):
        out[f"T{k}"] = (c["G_T"][k] @ z[N], -math.inf, c["g_T"][k])
    return out


def _random_point(c):
    d = c["data"]
    rng = c["rng"]
    zfree = rng.standard_normal(len(d.free))
    p = rng.standard_normal(NP)
    return zfree, d.expand(zfree), p


def test_fixed_l_steps_are_eliminated(case):
    d = case["data"]
    fixed = {NH * s + 1 + m for s in case["zero_l"] for m in range(NL)}
    assert d.n_full == NH * N
    assert sorted(d.free.tolist()) == [j for j in range(NH * N) if j not in fixed]
    zfree = np.arange(1.0, len(d.free) + 1)
    H = d.expand(zfree)
    assert np.all(H[sorted(fixed)] == 0) and np.array_equal(H[d.free], zfree)


def test_every_row_value_and_bound_equals_the_simulation(case):
    d = case["data"]
    for _ in range(3):
        zfree, H, p = _random_point(case)
        z = _simulate(case["A"], case["B"], case["C"], H, p, N)
        want = _expected_rows(case, z, H, p)
        rows = dict(zip(d.row_names, d.A @ zfree - d.E @ p, strict=True))
        rows.update(zip(d.names_p, d.M0 @ p, strict=True))
        assert set(rows) == set(want)
        lo = dict(zip(d.row_names + d.names_p, np.concatenate([d.lo0, d.lo_p]), strict=True))
        hi = dict(zip(d.row_names + d.names_p, np.concatenate([d.hi0, d.hi_p]), strict=True))
        for name, (value, lo_w, hi_w) in want.items():
            scale = 1.0 + abs(value)
            assert abs(rows[name] - value) <= RTOL * scale, name
            assert lo[name] == lo_w and hi[name] == hi_w, name


def test_rows_that_do_not_depend_on_the_decisions_are_parameter_rows(case):
    d = case["data"]
    # the s = 0 state rows depend on p only; everything else on H
    want = {f"g{k}@s=0" for k in range(case["G"].shape[0])} if 0 in case["steps"] else set()
    assert set(d.names_p) == want
    assert np.all(np.any(d.A != 0, axis=1))
    # terminal rows are upper-only: lo = −inf, hi finite
    t = [i for i, n in enumerate(d.row_names) if n.startswith("T")]
    assert np.all(np.isneginf(d.lo0[t])) and np.all(np.isfinite(d.hi0[t]))


def test_predictions_and_cost_equal_the_simulation(case):
    d = case["data"]
    for _ in range(3):
        zfree, H, p = _random_point(case)
        z = _simulate(case["A"], case["B"], case["C"], H, p, N)
        np.testing.assert_allclose(d.Z_H @ H + d.Z_p @ p, np.concatenate(z), rtol=RTOL,
                                   atol=RTOL)
        # ½ zᵀ P_qp z + (F p)ᵀ z is the cost up to a term in p alone
        z0 = _simulate(case["A"], case["B"], case["C"], np.zeros(NH * N), p, N)
        dJ = (_cost(z, H, case["Q"], case["R"], case["P"], N)
              - _cost(z0, np.zeros(NH * N), case["Q"], case["R"], case["P"], N))
        qp = 0.5 * zfree @ d.P_qp @ zfree + (d.F @ p) @ zfree
        assert qp == pytest.approx(dJ, rel=RTOL, abs=RTOL)
    assert np.allclose(d.P_qp, d.P_qp.T) and np.all(np.linalg.eigvalsh(d.P_qp) > 0)


def test_sparse_form_is_the_same_problem(case):
    d = case["data"]
    sp = d.sparse
    assert sp is not None and sp.nz == len(d.free)
    S = None
    for _ in range(3):
        zfree, H, p = _random_point(case)
        z = _simulate(case["A"], case["B"], case["C"], H, p, N)
        if S is None:  # ζ̃ = S⁻¹ ζ̂: read S from the first equality block (ζ̃(0) = S⁻¹ p[:8])
            S = np.diag(1.0 / np.diag(sp.E_eq[:NZ, :NZ]))
        y = np.concatenate([zfree, *[np.linalg.solve(S, zs) for zs in z]])
        np.testing.assert_allclose(sp.A_eq @ y, sp.E_eq @ p, rtol=RTOL, atol=RTOL)
        np.testing.assert_allclose(sp.A_in @ y - sp.E_in @ p, d.A @ zfree - d.E @ p, rtol=RTOL,
                                   atol=RTOL)
        Pu = sp.P.toarray()
        Pfull = Pu + Pu.T - np.diag(np.diag(Pu))
        assert 0.5 * y @ Pfull @ y == pytest.approx(
            _cost(z, H, case["Q"], case["R"], case["P"], N), rel=RTOL)


def test_horizon_must_be_positive():
    rng = np.random.default_rng(0)
    A, B, C = _system(rng)
    with pytest.raises(ValueError):
        build_qp(A, B, C, weights=QPWeights(np.eye(8), np.eye(4), np.eye(8)), horizon=0,
                 state=StateRows(np.eye(8), np.ones((1, 8)), ()),
                 inputs=InputRows(np.zeros(8), 1.0, 1.0, np.ones(1), True),
                 terminal=TerminalRows(np.eye(8), np.ones(8)))


# ----------------------------------------------------------------------------------------------
# from the certificate stages
# ----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def stages():
    d = make_design("table2", horizon=4)
    m = build_model(d)
    return d, m, tighten(d, m, formulation="sound")[0], tighten(d, m, formulation="paper")[0]


@pytest.mark.parametrize("formulation", ["sound", "paper"])
def test_qp_from_certificate_without_terminal_set_uses_the_tightened_box(stages, formulation):
    d, m, sound, paper = stages
    t = sound if formulation == "sound" else paper
    data, notes = qp_from_certificate(m, P=np.eye(8), tightening=t, terminal=None, Q=np.eye(8),
                                      R=np.eye(4), horizon=4, formulation=formulation,
                                      u_max=1000.0)
    assert any("no " + formulation in n for n in notes)
    term = [i for i, n in enumerate(data.row_names) if n.startswith("terminal box")]
    nr = len(t.row_names)
    assert len(term) == 2 * nr + 2  # ± every state row and ± the input row
    b = t.state_bounds(4)
    np.testing.assert_array_equal(data.hi0[term], np.concatenate([b, b, [t.room(4)] * 2]))
    assert np.all(np.isneginf(data.lo0[term]))
    # state rows at the formulation's steps, with bound − φ(s), symmetric
    steps = range(1, 4) if formulation == "sound" else range(0, 4)
    state_rows = {n for n in data.row_names + data.names_p if "@s=" in n and not
                  n.startswith("u@")}
    assert state_rows == {f"{name}@s={s}" for s in steps for name in t.row_names}
    for s in steps:
        for k, name in enumerate(t.row_names):
            key = f"{name}@s={s}"
            i = data.row_names.index(key) if key in data.row_names else None
            if i is None:
                j = data.names_p.index(key)
                assert data.hi_p[j] == -data.lo_p[j] == t.state_bounds(s)[k]
            else:
                assert data.hi0[i] == -data.lo0[i] == t.state_bounds(s)[k]
    u = data.row_names.index("u@s=1")
    assert data.hi0[u] == t.room(1)
    u0 = data.row_names.index("u@s=0")
    assert data.hi0[u0] == (1000.0 if formulation == "sound" else t.room(0))


def test_qp_from_certificate_with_an_empty_terminal_set_is_infeasible(stages):
    d, m, sound, _ = stages

    class Empty:
        status = "empty"
        G = np.zeros((0, 8))
        g = np.zeros(0)

    class Sets:
        sound = Empty()

    data, notes = qp_from_certificate(m, P=np.eye(8), tightening=sound, terminal=Sets(),
                                      Q=np.eye(8), R=np.eye(4), horizon=4, formulation="sound",
                                      u_max=1000.0)
    assert any("empty" in n for n in notes)
    # the row 0·ζ ≤ −1 cannot hold whatever H: a parameter-only row with bound −1
    i = data.names_p.index(EMPTY_TERMINAL_ROW)
    assert data.hi_p[i] == -1.0 and not np.any(data.M0[i])


def test_qp_from_certificate_rejects_mismatches(stages):
    d, m, sound, _ = stages
    with pytest.raises(ValueError, match="tightening is for"):
        qp_from_certificate(m, P=np.eye(8), tightening=sound, terminal=None, Q=np.eye(8),
                            R=np.eye(4), horizon=4, formulation="paper", u_max=1000.0)
    with pytest.raises(ValueError, match="unknown formulation"):
        qp_from_certificate(m, P=np.eye(8), tightening=sound, terminal=None, Q=np.eye(8),
                            R=np.eye(4), horizon=4, formulation="fast", u_max=1000.0)
