"""Theorem 1 LMI certificate: paper designs, soundness, fallbacks, properties."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg
from hypothesis import event, example, given, settings
from hypothesis import strategies as st

import pamcert.certificate.lmi as lmi
from pamcert.certificate.exact import lmi_verify_exact
from pamcert.certificate.lmi import LmiResult, certify_lmi, lyapunov_solution
from pamcert.design.types import Plant
from pamcert.model import closed_loop, lifted_model, plant_coefficients

PLANT = Plant(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
COEF = plant_coefficients(PLANT, s1_max=math.radians(15), u_max=1000.0)

TABLE1 = ((100.0, 30.0), (300.0, 7000.0, 1750.0))
TABLE2 = ((70.0, 10.0), (150.0, 550.0, 100.0))
TABLE3 = ((130.0, 10.0), (150.0, 550.0, 100.0))
FAST = ((2217.0, 422.0), (90.0, 2700.0, 27000.0))

SCHEMA_KEYS = {"method", "solver_status", "delta", "P", "lambda_max_P", "lambda_min_P",
               "max_eig_residual", "exact_verified"}


def a_zeta(k, beta, T=0.01) -> np.ndarray:
    beta = np.array(beta, dtype=float)
    lifted = lifted_model(T, COEF.b1, beta)
    return closed_loop(T, COEF.b0, np.array(k, dtype=float), lifted, beta).A


def rho(A) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def independent_exact_lmi(A, P, Q) -> bool:
    """Exact check written independently of pamcert.certificate.exact: Fractions, plain LDLᵀ."""
    n = len(A)
    Af = [[Fraction(float(x)) for x in row] for row in A]
    Pf = [[Fraction(float(x)) for x in row] for row in P]
    Qf = [[Fraction(float(x)) for x in row] for row in Q]

    def pd(M):
        if any(M[i][j] != M[j][i] for i in range(n) for j in range(n)):
            return False
        a = [row[:] for row in M]
        for k in range(n):
            if a[k][k] <= 0:
                return False
            for i in range(k + 1, n):
                f = a[i][k] / a[k][k]
                for j in range(k + 1, n):
                    a[i][j] -= f * a[k][j]
        return True

    PA = [[sum(Pf[i][m] * Af[m][j] for m in range(n)) for j in range(n)] for i in range(n)]
    APA = [[sum(Af[m][i] * PA[m][j] for m in range(n)) for j in range(n)] for i in range(n)]
    S = [[Pf[i][j] - APA[i][j] - Qf[i][j] for j in range(n)] for i in range(n)]
    return pd(Pf) and pd(S)


def by_id(checks):
    return {c.id: c for c in checks}


# --- paper designs --------------------------------------------------------------------------


def test_table2_certified_with_reference_numbers():
    A = a_zeta(*TABLE2)
    np.testing.assert_allclose(rho(A), 0.998084, atol=1e-6)  # docs/derivation.md §4
    res, checks = certify_lmi(A, np.eye(8))
    c = by_id(checks)
    assert c["lmi.feasible"].status == "pass" and c["lmi.feasible"].margin > 0
    assert c["lmi.exact"].status == "pass" and c["lmi.exact"].margin > 0
    assert res.exact_verified
    assert independent_exact_lmi(A, res.P, np.eye(8))
    # docs/derivation.md §5: lambda_max(P) ≈ 5.8e10 with Q = I; independent solve (bilinear method)
    P_ref = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(8), method="bilinear")
    lam_ref = np.linalg.eigvalsh((P_ref + P_ref.T) / 2)[-1]
    np.testing.assert_allclose(lam_ref, 5.8e10, rtol=0.02)
    np.testing.assert_allclose(res.lambda_max_P, lam_ref, rtol=1e-3)
    assert res.lambda_max_P >= lam_ref * (1 - 1e-9)  # the Lyapunov P is Loewner-minimal
    np.testing.assert_allclose(res.cond_P, res.lambda_max_P / res.lambda_min_P, rtol=1e-12)
    assert res.cond_P > 1e10
    # docs/derivation.md §5: the Lyapunov fallback needs delta = 1e-4 (within a decade)
    assert 1e-5 <= res.lyapunov_attempt["verified_delta"] <= 1e-3
    assert res.max_eig_residual < 0 and res.min_eig_S == -res.max_eig_residual
    assert "lambda_max(P)" in c["lmi.exact"].message and "cond(P)" in c["lmi.exact"].message
    assert "delta" in c["lmi.exact"].message and res.method in c["lmi.exact"].message
    # the SDP attempt is recorded; a P from the SDP carries the certificate only if verified
    assert isinstance(res.sdp_attempt["status"], str)
    if res.method == "sdp":
        assert res.solver_status == "optimal" and res.sdp_attempt["verified"]


def _direct_sdp_P(A: np.ndarray, Q: np.ndarray, delta: float) -> np.ndarray:
    """The scaled SDP written out directly (ÃᵀXÃ as a product, a new problem per call)."""
    import cvxpy as cp

    P0 = lyapunov_solution(A, Q)
    L = np.linalg.cholesky(P0)
    Li = np.linalg.inv(L)
    As, Qs = L.T @ A @ Li.T, Li @ Q @ Li.T
    Qs = (Qs + Qs.T) / 2
    X = cp.Variable((8, 8), symmetric=True)
    M = X - As.T @ X @ As - Qs
    cp.Problem(cp.Minimize(cp.trace(X)), [(M + M.T) / 2 >> delta * np.eye(8)]).solve(
        solver=cp.CLARABEL)
    Xv = (X.value + X.value.T) / 2
    return L @ Xv @ L.T


@pytest.mark.parametrize("design", [TABLE2, FAST], ids=["table2", "fast"])
def test_sdp_p_is_the_directly_written_sdp_and_independent_of_earlier_solves(design):
    # the certificate's SDP is built once and re-solved with new parameters (Ãᵀ ⊗ Ãᵀ on
    # vec X); its P must be the SDP's as written out directly, and must not depend on what
    # was solved before it in the process (a sweep's order, --jobs)
    A, other = a_zeta(*design), a_zeta(*(FAST if design is TABLE2 else TABLE3))
    first, _ = certify_lmi(A, np.eye(8))
    certify_lmi(other, np.eye(8))
    again, _ = certify_lmi(A, np.eye(8))
    assert first.method == "sdp" and again.method == "sdp"
    assert np.array_equal(first.P, again.P)
    # interior-point accuracy (~1e-8 relative in the scaled variable X ≈ I), mapped back by
    # the congruence: relative to λmax(P)
    P_direct = _direct_sdp_P(A, np.eye(8), first.delta)
    np.testing.assert_allclose(first.P, P_direct, rtol=0, atol=1e-6 * first.lambda_max_P)


@pytest.mark.parametrize("design", [TABLE3, FAST], ids=["table3", "fast"])
def test_table3_and_fast_design_certified(design):
    A = a_zeta(*design)
    res, checks = certify_lmi(A, np.eye(8))
    assert [c.status for c in checks] == ["pass", "pass"]
    assert independent_exact_lmi(A, res.P, np.eye(8))
    P_ref = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(8), method="bilinear")
    np.testing.assert_allclose(res.lambda_max_P, np.linalg.eigvalsh(P_ref)[-1], rtol=1e-3)
    assert res.lyapunov_attempt["verified_delta"] <= 1e-2


def test_table1_not_schur_no_solver(monkeypatch):
    A = a_zeta(*TABLE1)
    np.testing.assert_allclose(rho(A), 1.745226, atol=1e-6)  # docs/derivation.md §2

    def forbidden(*args, **kwargs):
        raise AssertionError("no solver may run for a non-Schur A_zeta")

    monkeypatch.setitem(sys.modules, "cvxpy", None)  # any `import cvxpy` would fail
    monkeypatch.setattr(lmi, "lyapunov_solution", forbidden)
    monkeypatch.setattr(lmi, "_sdp_search", forbidden)
    monkeypatch.setattr(lmi, "_lyapunov_search", forbidden)
    res, checks = certify_lmi(A, np.eye(8))
    assert res is None
    c = by_id(checks)
    assert c["lmi.feasible"].status == "fail"
    assert "not Schur" in c["lmi.feasible"].message and "1.745226" in c["lmi.feasible"].message
    np.testing.assert_allclose(c["lmi.feasible"].margin, 1 - 1.745226, atol=1e-6)
    assert c["lmi.exact"].status != "pass"


def test_wrong_spectral_radius_hint_cannot_produce_a_pass():
    # hint says Schur, A is not: the solvers run, the exact check refuses
    res, checks = certify_lmi(a_zeta(*TABLE1), np.eye(8), spectral_radius=0.5, try_sdp=False)
    assert by_id(checks)["lmi.exact"].status == "fail"
    assert by_id(checks)["lmi.feasible"].status != "pass"
    assert res is None or not res.exact_verified


# --- the exact check on P just short of / just inside feasibility ----------------------------


@pytest.mark.parametrize("sign", [-1, 1], ids=["short", "inside"])
def test_exact_check_rejects_p_1e12_short(sign):
    A = a_zeta(*TABLE2)
    Q = np.eye(8)
    lam_max = np.linalg.eigvalsh(lyapunov_solution(A, Q))[-1]
    eta = 1e-12 * lam_max  # ≈ 0.058 absolute: 1e-12 relative to ||P||
    delta = 1.0  # > eta, so the e1 direction carries the smallest eigenvalue of S
    e1 = np.zeros(8)
    e1[0] = 1.0
    # A'PA - P + Qs = 0 with Qs = Q + delta*I - (delta - sign*eta) e1 e1'
    # => S = P - A'PA - Q = delta*I - (delta - sign*eta) e1 e1' (up to rounding):
    #    lambda_min(S) = sign*eta
    Qs = (1 + delta) * Q - (delta - sign * eta) * np.outer(e1, e1)
    P = lyapunov_solution(A, Qs)
    S = P - A.T @ P @ A - Q
    lam_S = np.linalg.eigvalsh((S + S.T) / 2)
    np.testing.assert_allclose(lam_S[0] / lam_max, sign * 1e-12, rtol=1e-3)
    rp, rs = lmi_verify_exact(A, P, Q)
    assert rp.positive_definite
    assert rs.positive_definite == (sign > 0)
    assert independent_exact_lmi(A, P, Q) == (sign > 0)
    if sign < 0:
        assert "S = P - A'PA - Q is not positive definite" in rs.message


def test_exact_and_independent_agree_on_borderline_lyapunov_solutions():
    # Near the strictness boundary float and exact may disagree; both exact
    # implementations must agree with each other for every delta.
    A = a_zeta(*TABLE2)
    for delta in (0.0, 1e-8, 1e-6, 1e-5, 1e-4):
        P = lyapunov_solution(A, (1 + delta) * np.eye(8))
        rp, rs = lmi_verify_exact(A, P, np.eye(8))
        assert (rp.positive_definite and rs.positive_definite) == independent_exact_lmi(
            A, P, np.eye(8))


# --- SDP failure modes: never a pass from a status ------------------------------------------


def test_solver_error_falls_back_to_lyapunov(monkeypatch):
    import cvxpy as cp

    def broken(self, *args, **kwargs):
        raise cp.error.SolverError("simulated failure")

    monkeypatch.setattr(cp.Problem, "solve", broken)
    A = a_zeta(*FAST)
    res, checks = certify_lmi(A, np.eye(8))
    assert res.method == "lyapunov"
    assert res.solver_status.startswith("error:") and "simulated failure" in res.solver_status
    assert res.sdp_attempt["verified"] is False
    assert [c.status for c in checks] == ["pass", "pass"]
    assert "error" in by_id(checks)["lmi.feasible"].message


def test_optimal_inaccurate_never_passes(monkeypatch):
    import cvxpy as cp

    original = cp.Problem.solve

    def inaccurate(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        self._status = cp.OPTIMAL_INACCURATE
        return out

    monkeypatch.setattr(cp.Problem, "solve", inaccurate)
    res, _checks = certify_lmi(a_zeta(*FAST), np.eye(8))
    assert res.method == "lyapunov"
    assert res.solver_status == "optimal_inaccurate"
    assert not any(t["verified"] for t in res.sdp_attempt["tries"])


def test_optimal_status_with_wrong_p_is_not_used(monkeypatch):
    import cvxpy as cp

    original = cp.Problem.solve

    def wrong(self, *args, **kwargs):
        out = original(self, *args, **kwargs)
        for v in self.variables():
            v.value = 0.5 * np.eye(v.shape[0])  # P = P0/2: S = -Q/2, infeasible
        return out

    monkeypatch.setattr(cp.Problem, "solve", wrong)
    A = a_zeta(*FAST)
    res, checks = certify_lmi(A, np.eye(8))
    assert res.solver_status == "optimal"
    assert res.sdp_attempt["verified"] is False
    assert res.method == "lyapunov"
    assert by_id(checks)["lmi.exact"].status == "pass"
    assert independent_exact_lmi(A, res.P, np.eye(8))


# --- result object --------------------------------------------------------------------------


def test_to_dict_is_json_native_with_schema_keys():
    res, _ = certify_lmi(a_zeta(*FAST), np.eye(8), try_sdp=False)
    d = res.to_dict()
    assert SCHEMA_KEYS <= set(d)
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    np.testing.assert_array_equal(np.array(back["P"]), res.P)  # floats round-trip exactly
    assert back["solver_status"] == "not run" and back["method"] == "lyapunov"
    assert isinstance(res, LmiResult) and not res.P.flags.writeable


def test_try_sdp_false_does_not_import_cvxpy():
    code = (
        "import sys, numpy as np\n"
        "from pamcert.certificate.lmi import certify_lmi\n"
        "r, c = certify_lmi(np.array([[0.5, 1.0], [0.0, 0.25]]), np.eye(2), try_sdp=False)\n"
        "print(c[1].status, 'cvxpy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["pass", "False"]


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        certify_lmi(np.eye(3), np.eye(2))
    with pytest.raises(ValueError):
        certify_lmi(np.array([[np.nan]]), np.eye(1))


# --- hypothesis property: random gains -----------------------------------------------------------


@st.composite
def designs(draw):
    """(k, beta, T): stable-by-construction (pole placement + ESO bandwidth) or fully random."""
    T = draw(st.floats(min_value=0.005, max_value=0.05))
    b0 = COEF.b0
    if draw(st.sampled_from(["placed", "placed", "random"])) == "placed":
        wT = draw(st.floats(min_value=0.01, max_value=1.2))  # ESO bandwidth w, beta=(3w,3w²,w³)
        w = wT / T
        beta = (3 * w, 3 * w**2, w**3)
        if draw(st.booleans()):
            z1 = draw(st.floats(min_value=-0.9, max_value=0.999))
            z2 = draw(st.floats(min_value=-0.9, max_value=0.999))
            s, p = z1 + z2, z1 * z2
        else:
            r = draw(st.floats(min_value=0.2, max_value=0.999))
            th = draw(st.floats(min_value=0.0, max_value=1.5))
            s, p = 2 * r * math.cos(th), r * r
        # char. poly of A_r: z² − (2 − T b0 k2) z + (1 − T b0 k2 + T² b0 k1)
        k2 = (2 - s) / (T * b0)
        k1 = (p - 1 + T * b0 * k2) / (T**2 * b0)
    else:
        k1 = draw(st.floats(min_value=-1e3, max_value=1e5))
        k2 = draw(st.floats(min_value=-1e3, max_value=1e4))
        beta = (draw(st.floats(min_value=0.0, max_value=3.0 / T)),
                draw(st.floats(min_value=0.0, max_value=1e5)),
                draw(st.floats(min_value=0.0, max_value=1e6)))
    return (k1, k2), beta, T


@settings(max_examples=50, deadline=None)
@given(designs())
@example(((3.76819680062208e-244, 0.0), (0.0, 1.0, 0.0), 0.03125))  # pivot beyond float range
def test_exact_pass_iff_schur_property(design):
    k, beta, T = design
    A = a_zeta(k, beta, T)
    r = rho(A)  # independent: numpy eig here, the model's poles are not used
    event("rho <= 0.995" if r <= 0.995 else ("rho < 1" if r < 1 else "rho >= 1"))
    res, checks = certify_lmi(A, np.eye(8), try_sdp=False)
    exact_pass = by_id(checks)["lmi.exact"].status == "pass"
    if exact_pass:
        assert r < 1
        assert independent_exact_lmi(A, res.P, np.eye(8))
    if r <= 0.995:
        assert exact_pass, by_id(checks)["lmi.exact"].message
        assert res.lyapunov_attempt["verified_delta"] <= 0.01
    if r >= 1:
        # also with a lying "Schur" hint the exact check refuses (soundness of the check itself)
        _res2, checks2 = certify_lmi(A, np.eye(8), spectral_radius=0.0, try_sdp=False)
        assert by_id(checks2)["lmi.exact"].status != "pass"


def _lmi_method(design):
    from pamcert.certificate.lmi import certify_lmi
    from pamcert.model import build_model

    model = build_model(design)
    res, checks = certify_lmi(model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius)
    return res.method, {c.id: c for c in checks}


def _lmi_designs():
    from conftest import EXAMPLES, make_design

    from pamcert.design.loader import load_design

    return {"table2": make_design("table2"), "table3": make_design("table3"),
            "certified": load_design(EXAMPLES / "certified.toml")}


@pytest.mark.parametrize("name", ["table2", "table3", "certified"])
def test_the_sdp_carries_the_certificate_on_the_paper_designs_and_the_certified_example(name):
    """docs/derivation.md §5: the scaled SDP's P is the certificate on Table 2, Table 3 and the
    shipped certified design (the Lyapunov P is the cross-check); the checks say so."""
    method, checks = _lmi_method(_lmi_designs()[name])
    assert method == "sdp"
    assert checks["lmi.exact"].status == "pass" and "method sdp" in checks["lmi.exact"].message
    assert "method sdp" in checks["lmi.feasible"].message


def test_skipping_the_symmetrisation_of_P_is_noticed(monkeypatch):
    """Mutation: without P = (P + Pᵀ)/2 in the candidate evaluation the SDP's P is not exactly
    symmetric, fails the exact check, and the certificate falls back to the Lyapunov P; the
    method assertion above catches it (the verdict alone would not)."""
    import inspect
    import textwrap

    import pamcert.certificate.lmi as lmi

    line = "    P = (P + P.T) / 2"
    src = textwrap.dedent(inspect.getsource(lmi._evaluate))
    assert line in src
    ns = dict(vars(lmi))
    exec(compile(src.replace(line, "    pass", 1), "<mutant>", "exec"), ns)  # noqa: S102
    monkeypatch.setattr(lmi, "_evaluate", ns["_evaluate"])
    for name, design in _lmi_designs().items():
        method, checks = _lmi_method(design)
        assert method == "lyapunov", name
        assert checks["lmi.exact"].status == "pass"  # still certified: only the method shows it
