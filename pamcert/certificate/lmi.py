"""The Lyapunov LMI of Theorem 1 and its certificate (docs/derivation.md §5).

Find P = Pᵀ ≻ 0 with A_ζᵀ P A_ζ − P + Q ≺ 0, i.e. S = P − A_ζᵀ P A_ζ − Q ≻ 0.

For the closed loop of pamcert P is very ill-conditioned (cond(P) ≈ 6e10 for the paper's
Table 2 gains with Q = I), so the certificate is built and checked with care:

1. If ρ(A_ζ) ≥ 1 the LMI is infeasible and no solver is run: for an eigenpair A_ζ v = λ v with
   |λ| ≥ 1 and any P ≻ 0, v*(A_ζᵀPA_ζ − P + Q)v = (|λ|² − 1) v*Pv + v*Qv > 0.
2. SDP (cvxpy + Clarabel), made well-scaled by a congruence with the Cholesky factor L of the
   Lyapunov solution P₀ (A_ζᵀP₀A_ζ − P₀ + Q = 0, P₀ = LLᵀ): with P = L X Lᵀ and
   Ã = Lᵀ A_ζ L⁻ᵀ, Q̃ = L⁻¹ Q L⁻ᵀ the LMI reads X − ÃᵀXÃ − Q̃ ≻ 0, whose solution is X ≈ I.
   The SDP is: minimise trace X subject to X − ÃᵀXÃ − Q̃ ⪰ δ I (i.e. S ⪰ δ P₀), searching δ
   upward. The margin is relative to P₀ on purpose: a margin δQ becomes δQ̃ in the scaled
   problem, whose smallest eigenvalue is δ/λmax(P₀) ≈ 1e-11·δ, far below interior-point
   accuracy (~1e-8) — that is why an SDP with margin δQ or δI returns P that fail the exact
   check (docs/derivation.md §5). Only solver status "optimal" can lead to a pass, and only
   after the returned P (transformed back, symmetrised) passes the floating-point and the
   exact check.
3. Discrete Lyapunov solution of A_ζᵀ P A_ζ − P + (1 + δ) Q = 0 (scipy), symmetrised, with δ
   searched upward over 1e-8, 1e-7, …, 1e-1 until the floating-point and the exact check both
   pass (the naive float S has rounding errors ~1e-6 for Table 2, so for small δ the two can
   disagree; the exact check is the one that proves): cross-check of the SDP and fallback.
   With δ → 0 it is the smallest feasible P in the Loewner order, hence it also minimises
   λmax(P); the SDP's P is slightly larger (S ⪰ δP₀ costs λmax(P) ≈ +0.03 % at δ = 1e-6).

The certificate is the verified SDP P if there is one, else the verified Lyapunov P.
Verification (:mod:`pamcert.certificate.exact`) reads A_ζ, P, Q exactly and proves P ≻ 0 and
S ≻ 0 by exact LDLᵀ; it is one-sided, a failure means "not verified", never "infeasible".

The SDP is written with cvxpy parameters (Ã enters as the n²×n² matrix Ãᵀ ⊗ Ãᵀ acting on
vec X, which keeps the problem DPP), so it is canonicalised once per matrix size, process and
thread and only re-solved afterwards (each solve from a fresh Clarabel instance, so the answer
does not depend on earlier solves): about 4 ms per certificate after the first (about 20 ms)
instead of 11–20 ms, the same solution to about 1e-6 relative in the worst-conditioned
example (Table 2, cond(P) ≈ 6e10) and to rounding otherwise.

Timing (8×8 A_ζ, after imports): ~5–10 ms with the SDP once its problem is built. The first
call in a process also pays the imports: scipy.linalg ~0.2 s, cvxpy ~0.3–1 s (imported lazily,
only when the SDP is attempted).
"""

from __future__ import annotations

import threading
import time
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from pamcert.certificate.exact import ExactPDResult, lmi_verify_exact
from pamcert.checks import Check
from pamcert.jsonutil import finite_or_none, jsonable

if TYPE_CHECKING:
    from pamcert.design.types import Design
    from pamcert.model import Model

__all__ = [
    "LYAPUNOV_DELTAS",
    "SDP_DELTAS",
    "LmiResult",
    "certify_lmi",
    "lmi_stage",
    "lyapunov_solution",
]

#: Strictness margins δ tried for the Lyapunov solution of AᵀPA − P + (1+δ)Q = 0, in order.
LYAPUNOV_DELTAS: tuple[float, ...] = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)
#: Strictness margins δ tried for the scaled SDP, S ⪰ δ P₀, in order.
SDP_DELTAS: tuple[float, ...] = (1e-6, 1e-4, 1e-2)

_DELTA_MEANING = {
    "lyapunov": "P solves A'PA - P + (1+delta) Q = 0, so S = delta*Q up to rounding",
    "sdp": "SDP constraint S >= delta * P0 with P0 the Lyapunov solution for Q",
}


@dataclass(frozen=True)
class LmiResult:
    """The P that carries the Theorem 1 certificate (or the best candidate), with its numbers.

    Attributes
    ----------
    method : {"sdp", "lyapunov"}
        Which computation produced :attr:`P`.
    solver_status : str
        Status of the SDP attempt: the cvxpy status of its last solve ("optimal",
        "optimal_inaccurate", …), "not run" or "error: …". Informational: no pass is ever
        derived from it.
    delta : float
        Strictness margin used to compute :attr:`P`; its meaning depends on the method
        (:attr:`delta_meaning`).
    P : numpy.ndarray, n×n
        The symmetrised candidate (P + Pᵀ)/2 — exactly the matrix that was verified.
    lambda_max_P, lambda_min_P, cond_P : float
        Extreme eigenvalues of P and their ratio (floating point).
    max_eig_residual : float
        λmax(AᵀPA − P + Q) in floating point; negative when the LMI holds.
    min_eig_S : float
        λmin(S), S = P − AᵀPA − Q, in floating point (= −max_eig_residual).
    exact_verified : bool
        True iff the exact rational LDLᵀ proved P ≻ 0 and S ≻ 0 for the floats A, P, Q.
    exact_message : str
        The exact check's finding (the failing matrix and pivot, or the smallest pivots).
    sdp_attempt : dict
        ``status``, ``time_s`` (model building and solves, import excluded), ``import_time_s``,
        ``verified``, ``delta`` and per-δ ``tries`` of the SDP.
    lyapunov_attempt : dict
        ``deltas_tried``, ``verified_delta`` (first δ for which both the float and the exact
        check pass; None if none) and ``lambda_max_P`` of that P, ``lambda_max_P0`` of the
        Lyapunov solution for Q itself, ``time_s``, ``error``.
    time_s : float
        Wall-clock time of :func:`certify_lmi` (including a first cvxpy import).
    """

    method: str
    solver_status: str
    delta: float
    P: np.ndarray
    lambda_max_P: float
    lambda_min_P: float
    cond_P: float
    max_eig_residual: float
    min_eig_S: float
    exact_verified: bool
    exact_message: str
    sdp_attempt: dict = field(default_factory=dict)
    lyapunov_attempt: dict = field(default_factory=dict)
    time_s: float = 0.0

    def __post_init__(self) -> None:
        P = np.array(self.P, dtype=float)
        P.setflags(write=False)
        object.__setattr__(self, "P", P)

    @property
    def delta_meaning(self) -> str:
        """What :attr:`delta` means for :attr:`method`."""
        return _DELTA_MEANING.get(self.method, "")

    def to_dict(self) -> dict:
        """JSON-native form: the schema-1 ``lmi`` keys plus extras.

        Schema-1 keys: ``method, solver_status, delta, P, lambda_max_P, lambda_min_P,
        max_eig_residual, exact_verified``; extras: ``delta_meaning, cond_P, min_eig_S,
        exact_message, sdp_attempt, lyapunov_attempt, time_s``.
        """
        return {
            "method": self.method,
            "solver_status": self.solver_status,
            "delta": finite_or_none(self.delta),
            "P": [[finite_or_none(x) for x in row] for row in self.P.tolist()],
            "lambda_max_P": finite_or_none(self.lambda_max_P),
            "lambda_min_P": finite_or_none(self.lambda_min_P),
            "max_eig_residual": finite_or_none(self.max_eig_residual),
            "exact_verified": bool(self.exact_verified),
            "delta_meaning": self.delta_meaning,
            "cond_P": finite_or_none(self.cond_P),
            "min_eig_S": finite_or_none(self.min_eig_S),
            "exact_message": self.exact_message,
            "sdp_attempt": jsonable(self.sdp_attempt),
            "lyapunov_attempt": jsonable(self.lyapunov_attempt),
            "time_s": finite_or_none(self.time_s),
        }


@dataclass(frozen=True)
class _Candidate:
    """A symmetrised P with its floating-point and exact verification."""

    method: str
    delta: float
    P: np.ndarray
    lam_min_P: float
    lam_max_P: float
    lam_min_S: float
    exact_P: ExactPDResult
    exact_S: ExactPDResult

    @property
    def float_ok(self) -> bool:
        return self.lam_min_P > 0 and self.lam_min_S > 0

    @property
    def exact_ok(self) -> bool:
        return self.exact_P.positive_definite and self.exact_S.positive_definite

    @property
    def float_margin(self) -> float:
        """λmin(S)/λmax(P): the relative strictness of the LMI (positive = holds)."""
        if not np.isfinite(self.lam_max_P) or self.lam_max_P <= 0:
            return -np.inf
        return self.lam_min_S / self.lam_max_P


def _evaluate(method: str, delta: float, P: np.ndarray, A: np.ndarray,
              Q: np.ndarray) -> _Candidate:
    """Symmetrise P, then verify it in floating point and exactly."""
    P = (P + P.T) / 2  # float addition commutes: this P is exactly symmetric
    if not np.all(np.isfinite(P)):
        bad = ExactPDResult(False, "P has non-finite entries")
        return _Candidate(method, delta, P, -np.inf, np.inf, -np.inf, bad, bad)
    lam_P = np.linalg.eigvalsh(P)
    with np.errstate(over="ignore", invalid="ignore"):
        S = P - A.T @ P @ A - Q
    lam_S_min = (float(np.linalg.eigvalsh((S + S.T) / 2)[0]) if np.all(np.isfinite(S))
                 else -np.inf)  # overflow: the float check cannot pass
    exact_P, exact_S = lmi_verify_exact(A, P, Q)
    return _Candidate(method, delta, P, float(lam_P[0]), float(lam_P[-1]), lam_S_min,
                      exact_P, exact_S)


def lyapunov_solution(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The solution P of the discrete Lyapunov equation AᵀPA − P + Q = 0, symmetrised.

    scipy's ``solve_discrete_lyapunov`` solves a X aᴴ − X + q = 0, so it is called with a = Aᵀ.
    Its "direct" method (default for n < 10) warns about the conditioning of the Kronecker
    system for pamcert's A_ζ; the warning is silenced because the result is verified anyway.

    Examples
    --------
    >>> lyapunov_solution(np.array([[0.5]]), np.array([[3.0]]))
    array([[4.]])
    """
    from scipy.linalg import LinAlgWarning, solve_discrete_lyapunov

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        P = solve_discrete_lyapunov(np.asarray(A, float).T, np.asarray(Q, float))
    P = np.real_if_close(P)
    return (P + P.T) / 2


def _lyapunov_search(A: np.ndarray, Q: np.ndarray,
                     deltas: tuple[float, ...]) -> tuple[list[_Candidate], dict]:
    t0 = time.perf_counter()
    tried: list[float] = []
    cands: list[_Candidate] = []
    info: dict = {"deltas_tried": tried, "verified_delta": None, "error": None}
    for delta in deltas:
        tried.append(delta)
        try:
            P = lyapunov_solution(A, (1.0 + delta) * Q)
        except (np.linalg.LinAlgError, ValueError) as exc:
            info["error"] = f"{type(exc).__name__}: {exc}"
            break
        cand = _evaluate("lyapunov", delta, P, A, Q)
        cands.append(cand)
        if cand.exact_ok and cand.float_ok:  # stop when both checks agree on this P
            info["verified_delta"] = delta
            info["lambda_max_P"] = cand.lam_max_P
            break
    info["time_s"] = time.perf_counter() - t0
    return cands, info


_SDP_PROBLEMS = threading.local()
"""The scaled SDP's cvxpy problem per matrix size, per thread (a cvxpy problem holds its
parameter values and solution, so threads must not share one)."""


def _scaled_sdp(cp, n: int, A_s: np.ndarray, Q_s: np.ndarray):
    """(problem, X, δ) of: minimise trace X s.t. (M + Mᵀ)/2 ⪰ δ I, M = X − ÃᵀXÃ − Q̃.

    Built once per n in this thread with Ãᵀ ⊗ Ãᵀ (vec(ÃᵀXÃ) = (Ãᵀ ⊗ Ãᵀ) vec X, column-major)
    and Q̃ as parameters, so later calls skip cvxpy's canonicalisation; this call sets the
    parameters to ``A_s`` and ``Q_s``.
    """
    problems = getattr(_SDP_PROBLEMS, "by_size", None)
    if problems is None:
        problems = _SDP_PROBLEMS.by_size = {}
    if n not in problems:
        X = cp.Variable((n, n), symmetric=True)
        K = cp.Parameter((n * n, n * n))
        Qp = cp.Parameter((n, n), symmetric=True)
        d = cp.Parameter(nonneg=True)
        ATXA = cp.reshape(K @ cp.vec(X, order="F"), (n, n), order="F")
        M = X - ATXA - Qp
        prob = cp.Problem(cp.Minimize(cp.trace(X)), [(M + M.T) / 2 >> d * np.eye(n)])
        problems[n] = (prob, X, K, Qp, d)
    prob, X, K, Qp, d = problems[n]
    K.value = np.kron(A_s.T, A_s.T)
    Qp.value = Q_s
    return prob, X, d


def _sdp_search(A: np.ndarray, Q: np.ndarray, P0: np.ndarray,
                deltas: tuple[float, ...]) -> tuple[_Candidate | None, dict]:
    """The scaled SDP; returns the verified candidate (or None) and the attempt record."""
    info: dict = {"status": "not run", "time_s": 0.0, "import_time_s": 0.0, "verified": False,
                  "delta": None, "tries": []}
    t_imp = time.perf_counter()
    try:
        import cvxpy as cp
    except ImportError as exc:  # pragma: no cover - cvxpy is a dependency
        info["status"] = f"error: cvxpy not importable ({exc})"
        return None, info
    info["import_time_s"] = time.perf_counter() - t_imp
    t0 = time.perf_counter()
    n = A.shape[0]
    try:
        L = np.linalg.cholesky(P0)
    except np.linalg.LinAlgError:
        info["status"] = ("error: no congruence, the Lyapunov solution P0 is not positive "
                          "definite in floating point")
        info["time_s"] = time.perf_counter() - t0
        return None, info
    L_inv = np.linalg.inv(L)
    A_s = L.T @ A @ L_inv.T  # Ã = Lᵀ A L⁻ᵀ
    Q_s = L_inv @ Q @ L_inv.T
    Q_s = (Q_s + Q_s.T) / 2
    found: _Candidate | None = None
    try:
        prob, X, d = _scaled_sdp(cp, n, A_s, Q_s)
        for delta in deltas:
            d.value = delta
            try:
                # no warm start: cvxpy would otherwise keep Clarabel's solver (and its state)
                # from the previous solve, and the answer would depend on what the process
                # certified before (a sweep's chunk order, --jobs)
                prob.solve(solver=cp.CLARABEL, warm_start=False)
                status = str(prob.status)
            except cp.error.SolverError as exc:
                status = f"error: {exc}"
            info["status"] = status
            rec: dict = {"delta": delta, "status": status, "verified": False}
            info["tries"].append(rec)
            if status != cp.OPTIMAL or X.value is None:
                continue  # "optimal_inaccurate" and friends never pass
            Xv = (X.value + X.value.T) / 2
            cand = _evaluate("sdp", delta, L @ Xv @ L.T, A, Q)
            rec["verified"] = bool(cand.float_ok and cand.exact_ok)
            rec["lambda_max_P"] = cand.lam_max_P
            if rec["verified"]:
                found = cand
                info["verified"] = True
                info["delta"] = delta
                break
    except Exception as exc:  # noqa: BLE001 - any cvxpy failure: record it, fall back
        info["status"] = f"error: {type(exc).__name__}: {exc}"
    info["time_s"] = time.perf_counter() - t0
    return found, info


def _fmt_sdp(info: dict) -> str:
    status = info.get("status", "not run")
    if status == "not run":
        return "SDP not run"
    verdict = "verified" if info.get("verified") else "not verified"
    # no solve time here: a check's message is a function of the design (times are in the
    # JSON's "lmi" section and "timings")
    return f"SDP (cvxpy+Clarabel, scaled) status {status}, {verdict}"


def certify_lmi(A: np.ndarray, Q: np.ndarray, *, spectral_radius: float | None = None,
                try_sdp: bool = True,
                lyapunov_deltas: tuple[float, ...] = LYAPUNOV_DELTAS,
                sdp_deltas: tuple[float, ...] = SDP_DELTAS,
                ) -> tuple[LmiResult | None, list[Check]]:
    """Certificate stage for Theorem 1: find and prove P = Pᵀ ≻ 0 with AᵀPA − P + Q ≺ 0.

    Parameters
    ----------
    A : numpy.ndarray, n×n
        The closed-loop matrix A_ζ (eq. 26).
    Q : numpy.ndarray, n×n
        The MPC state weight (symmetric positive definite).
    spectral_radius : float, optional
        ρ(A) if already known (model stage); computed with numpy otherwise. It only decides
        whether the solvers are skipped (ρ ≥ 1): a pass always rests on the exact check, so a
        wrong value can never produce a wrong pass.
    try_sdp : bool
        Attempt the SDP (default: a design review asks for the LMI solved by cvxpy and
        Clarabel). The Lyapunov search always runs.
    lyapunov_deltas, sdp_deltas : tuple of float
        Margins searched, in order (see the module docstring).

    Returns
    -------
    (LmiResult or None, list of Check)
        None when A is not Schur or no candidate P could be computed. The checks are

        ``lmi.feasible``
            pass when a P satisfies λmin(P) > 0 and λmin(S) > 0 in floating point,
            S = P − AᵀPA − Q. margin = λmin(S)/λmax(P) (relative strictness; > 0 holds).
            fail when ρ(A) ≥ 1 (infeasible), inconclusive when A is Schur but no P passed.
        ``lmi.exact``
            pass only when the exact rational LDLᵀ proves P ≻ 0 and S ≻ 0 for the carrying P.
            margin = smallest exact LDLᵀ pivot of S divided by λmax(P) (failed pivot on fail).

    Raises
    ------
    ValueError
        If A or Q is not a finite square matrix of the same size.

    Examples
    --------
    >>> res, checks = certify_lmi(np.array([[0.5, 1.0], [0.0, 0.25]]), np.eye(2),
    ...                           try_sdp=False)
    >>> res.method, res.exact_verified, [c.status for c in checks]
    ('lyapunov', True, ['pass', 'pass'])
    """
    t0 = time.perf_counter()
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or Q.shape != A.shape:
        raise ValueError(f"A and Q must be square of the same size, got {A.shape} and {Q.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(Q))):
        raise ValueError("A and Q must be finite")
    rho = (float(np.max(np.abs(np.linalg.eigvals(A)))) if spectral_radius is None
           else float(spectral_radius))
    if not rho < 1.0:
        return None, _not_schur_checks(rho)

    search = _search(A, Q, try_sdp, tuple(lyapunov_deltas), tuple(sdp_deltas))
    chosen = search.chosen
    if chosen is None:
        why = search.lyapunov_info.get("error") or "no candidate"
        return None, [
            Check("lmi.feasible", "inconclusive", None,
                  f"A_zeta is Schur (rho = {rho:.6f}) so the LMI is feasible in exact "
                  f"arithmetic, but no P could be computed ({why}; {search.sdp_text})",
                  key="gains"),
            Check("lmi.exact", "fail", None, "not verified: no candidate P", key="gains"),
        ]
    cond = chosen.lam_max_P / chosen.lam_min_P if chosen.lam_min_P > 0 else np.inf
    checks = [_feasible_check(chosen, rho, cond, search.sdp_text),
              _exact_check(chosen, rho, cond, search)]
    result = LmiResult(
        method=chosen.method,
        solver_status=str(search.sdp_info["status"]),
        delta=float(chosen.delta),
        P=chosen.P,
        lambda_max_P=chosen.lam_max_P,
        lambda_min_P=chosen.lam_min_P,
        cond_P=float(cond),
        max_eig_residual=-chosen.lam_min_S,
        min_eig_S=chosen.lam_min_S,
        exact_verified=chosen.exact_ok,
        exact_message=f"{chosen.exact_P.message}; {chosen.exact_S.message}",
        sdp_attempt=search.sdp_info,
        lyapunov_attempt=search.lyapunov_info,
        time_s=time.perf_counter() - t0,
    )
    return result, checks


def lmi_stage(design: Design, model: Model) -> tuple[LmiResult | None, list[Check]]:
    """The Theorem 1 stage in the common shape ``stage(design, model) -> (result, [Check])``:
    :func:`certify_lmi` for the closed-loop matrix A_ζ of ``model`` and the MPC weight Q of
    ``design``, with the model's spectral radius."""
    return certify_lmi(model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius)


def _not_schur_checks(rho: float) -> list[Check]:
    """Both LMI checks failed: ρ(A_ζ) ≥ 1, so no P exists and no solver is run."""
    return [
        Check("lmi.feasible", "fail", 1.0 - rho,
              f"infeasible: A_zeta is not Schur (rho = {rho:.6f}): no P can satisfy "
              f"A'PA - P + Q < 0 (for any P > 0 the Lyapunov difference is >= 0 along "
              f"the unstable eigenvector); no solver was run. Make A_zeta Schur first "
              f"(see model.stability)", key="gains"),
        Check("lmi.exact", "fail", None,
              "no certificate: A_zeta is not Schur, so there is no P to verify "
              "(see lmi.feasible)", key="gains"),
    ]


@dataclass(frozen=True)
class _Search:
    """The outcome of both searches: the carrying candidate and the attempt records."""

    chosen: _Candidate | None
    lyapunov_info: dict
    sdp_info: dict
    sdp_text: str


def _search(A: np.ndarray, Q: np.ndarray, try_sdp: bool, lyapunov_deltas: tuple[float, ...],
            sdp_deltas: tuple[float, ...]) -> _Search:
    """Run the Lyapunov search and (if asked) the scaled SDP, and choose the carrying P: the
    verified SDP P, else the first verified Lyapunov P, else the first exactly verified one,
    else the candidate of largest floating-point margin."""
    lyap_cands, lyap_info = _lyapunov_search(A, Q, lyapunov_deltas)
    sdp_info: dict = {"status": "not run", "time_s": 0.0, "import_time_s": 0.0,
                      "verified": False, "delta": None, "tries": []}
    sdp_cand: _Candidate | None = None
    try:
        P0 = lyapunov_solution(A, Q)
        lyap_info["lambda_max_P0"] = float(np.linalg.eigvalsh(P0)[-1])
    except (np.linalg.LinAlgError, ValueError) as exc:
        P0 = None
        lyap_info["lambda_max_P0"] = None
        sdp_info["status"] = f"error: no Lyapunov solution to scale the SDP ({exc})"
    if try_sdp and P0 is not None and np.all(np.isfinite(P0)):
        sdp_cand, sdp_info = _sdp_search(A, Q, P0, sdp_deltas)

    lyap_verified = next((c for c in lyap_cands if c.exact_ok and c.float_ok), None)
    lyap_exact = next((c for c in lyap_cands if c.exact_ok), None)
    if sdp_cand is not None:
        chosen = sdp_cand
    elif lyap_verified is not None:
        chosen = lyap_verified
    elif lyap_exact is not None:
        chosen = lyap_exact
    elif lyap_cands:
        chosen = max(lyap_cands, key=lambda c: c.float_margin)
    else:
        chosen = None

    sdp_text = _fmt_sdp(sdp_info)
    if lyap_verified is not None:
        sdp_text += (f"; Lyapunov cross-check verified with delta = {lyap_verified.delta:g}, "
                     f"lambda_max(P) = {lyap_verified.lam_max_P:.4g}")
    else:
        sdp_text += "; Lyapunov cross-check not verified"
    return _Search(chosen, lyap_info, sdp_info, sdp_text)


def _numbers(chosen: _Candidate, cond: float) -> tuple[str, str]:
    """The candidate's eigenvalue summary and where it came from, for the check messages."""
    numbers = (f"lambda_max(P) = {chosen.lam_max_P:.4g}, lambda_min(P) = "
               f"{chosen.lam_min_P:.4g}, cond(P) = {cond:.3g}, lambda_min(S) = "
               f"{chosen.lam_min_S:.3g}")
    where = f"method {chosen.method}, delta = {chosen.delta:g}"
    return numbers, where


def _feasible_check(chosen: _Candidate, rho: float, cond: float, sdp_text: str) -> Check:
    """``lmi.feasible`` for the carrying candidate (see :func:`certify_lmi`)."""
    numbers, where = _numbers(chosen, cond)
    if chosen.float_ok:
        return Check("lmi.feasible", "pass", chosen.float_margin,
                     f"P = P' > 0 with A'PA - P + Q < 0 in floating point ({where}): "
                     f"{numbers}; margin lambda_min(S)/lambda_max(P) = "
                     f"{chosen.float_margin:.3g}; {sdp_text}", key="gains")
    if chosen.exact_ok:
        margin = (chosen.exact_S.pivot_value or 0.0) / chosen.lam_max_P
        return Check("lmi.feasible", "pass", margin,
                     f"P = P' > 0 with A'PA - P + Q < 0 proved exactly ({where}) although "
                     f"the floating-point eigenvalues are ambiguous: {numbers}; margin "
                     f"(smallest exact pivot of S)/lambda_max(P) = {margin:.3g}; "
                     f"{sdp_text}", key="gains")
    return Check("lmi.feasible", "inconclusive", finite_or_none(chosen.float_margin),
                 f"A_zeta is Schur (rho = {rho:.6f}) so the LMI is feasible, but no "
                 f"computed P satisfies it in floating point (best: {where}, "
                 f"{numbers}); A_zeta is too close to instability for double "
                 f"precision: move its poles away from the unit circle; {sdp_text}",
                 key="gains")


def _exact_check(chosen: _Candidate, rho: float, cond: float, search: _Search) -> Check:
    """``lmi.exact`` for the carrying candidate (see :func:`certify_lmi`)."""
    numbers, where = _numbers(chosen, cond)
    if chosen.exact_ok:
        smallest = chosen.exact_S.pivot_value or 0.0
        return Check("lmi.exact", "pass", smallest / chosen.lam_max_P,
                     f"proved by exact rational LDL' ({where}): {chosen.exact_P.message}; "
                     f"{chosen.exact_S.message}; {numbers}", key="gains")
    failed = chosen.exact_S if chosen.exact_P.positive_definite else chosen.exact_P
    margin = (failed.pivot_value / chosen.lam_max_P
              if failed.pivot_value is not None and chosen.lam_max_P > 0 else None)
    deltas = ", ".join(f"{d:g}" for d in search.lyapunov_info["deltas_tried"])
    return Check("lmi.exact", "fail", finite_or_none(margin),
                 f"not verified (this does not show infeasibility): {failed.message} "
                 f"for the best candidate ({where}; Lyapunov deltas tried: {deltas}; "
                 f"{search.sdp_text}); {numbers}. A_zeta (rho = {rho:.6f}) is too "
                 f"ill-conditioned for a double-precision certificate: move its poles "
                 f"away from the unit circle or rescale Q", key="gains")
