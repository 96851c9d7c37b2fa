"""Prob 1 as a quadratic program in the stacked decisions H (docs/derivation.md §9).

The decision is H = [h(0); …; h(Ts−1)] ∈ R^{4Ts}, h(s) = [c(s); l(s)]. The prediction model
is the nominal ζ model (26),

    ζ̂(s+1) = A_ζ ζ̂(s) + B_ζ ĥ(s) + C_ζ l̂(s),     ζ̂(0) = ζ̂(0, i)

with the l̂ history of §9: l̂(0) = l̄(i) = [l(i−1); l(i−2)], l̂(1) = [l(ĥ(0)); l(i−1)] and
l̂(s) = [l(ĥ(s−1)); l(ĥ(s−2))]. Everything is affine in H and in the parameter vector

    p = [ζ̂(0, i) (8); l̄(i) (6); ŝ3(i) (1)] ∈ R^15,

so the matrices are built once per design (:class:`MPCProblem`) and per step only the linear
cost term and the constraint bounds change (``solver.update(q=…, b=…)`` in Clarabel).

Cost: Σ_{s<Ts} ‖ζ̂(s)‖²_Q + ‖ĥ(s)‖²_R + ‖ζ̂(Ts)‖²_P.

Constraints (formulation "sound", deviations D3–D5 of docs/derivation.md):

- state rows |g_kᵀ ζ̂(s)| ≤ bound_k − φ_k(s) for s = 1..Ts−1 (all 8 rows of the tightening);
- input: exact at s = 0, |K_u ζ̂(0) + ĉ(0) − ŝ3/b0| ≤ ū; |K_u ζ̂(s) + ĉ(s)| ≤ input_room(s)
  for s = 1..Ts−1;
- l̂-part of ĥ(Ts−2) and ĥ(Ts−1) equal to zero (deviation D5 (docs/derivation.md));
- terminal set (the maximal RPI set) G_T ζ̂(Ts) ≤ g_T.

Formulation "paper": the printed rows literally — state rows for s = 0..Ts−1 (at s = 0 they
only test the given ζ̂(0); a violation makes the problem infeasible, see
:meth:`MPCProblem.solve`), input rows |K_u ζ̂(s) + ĉ(s)| ≤ ū + (w̄d + hε3) − χ(s) for
s = 0..Ts−1, and the paper's box terminal set; no l̂ = 0 requirement.

Solvers: ``"clarabel"`` (default; the interior-point solver on the state-space form
:class:`SparseQP`, data updated in place; a step is first solved with iterative refinement off
and re-solved with Clarabel's defaults when that is not a verified solution), ``"daqp"`` (a
dual active-set solver on the condensed form, warm-started from the previous active set),
``"auto"`` (DAQP, Clarabel for the steps DAQP does not solve) and ``"clarabel-condensed"``
(Clarabel on the condensed form). The condensed form is dense: its KKT system has
n = 4Ts − 6 variables and O(16 Ts) rows, all coupled, so one interior-point iteration costs
O(Ts³) (Ts = 50: 194 variables, 936 one-sided rows, ~40 ms per iteration, ~0.3 s per step);
its Hessian is well conditioned (cond ≈ 8e2 at Ts = 50 although cond(P) ≈ 5e8), and the
iteration count (7–10) does not grow with Ts, so tolerances, equilibration or a change of
variables do not help. The state-space form keeps the prediction model as equality rows
(sparse, banded) and costs O(Ts) per iteration.

A solution is accepted as ``"solved"`` only when the solver says so *and* the returned H
satisfies every row to ``feas_tol·(1 + |b|)`` (checked here in floating point; the
verification always uses the condensed rows, whichever form was solved).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pamcert.errors import SolverError

__all__ = [
    "FEAS_TOL",
    "NP",
    "SOLVERS",
    "MPCProblem",
    "OneSided",
    "QPData",
    "QPSolution",
    "build_qp",
    "l_history_maps",
    "prediction_maps",
    "problem_from_certificate",
]

NZ, NH, NL = 8, 4, 3  # ζ, h = [c; l], l
NP = NZ + 2 * NL + 1  # parameters p = [ζ̂(0); l̄; ŝ3]

SOLVERS = ("clarabel", "daqp", "auto", "clarabel-condensed")
"""QP solvers: "clarabel" solves the state-space form (:class:`SparseQP`; cost per step linear
in Ts), "daqp" the condensed form with a warm-started active-set method, "auto" DAQP with
Clarabel (state-space form) re-solving every step DAQP does not solve and verify,
"clarabel-condensed" Clarabel on the condensed form (dense KKT, cost ~Ts³ per iteration; kept
for comparison)."""

FEAS_TOL = 1e-6
"""Accepted constraint residual of a returned solution, relative to 1 + |bound| per row."""


@dataclass(frozen=True)
class QPSolution:
    """One solve of Prob 1.

    Attributes
    ----------
    status : str
        "solved" (solver optimal and every row verified), "infeasible" (the solver proved it,
        or the given ζ̂(0) violates the paper's s = 0 state rows), "inaccurate" (solver
        "almost solved" or the verification failed), "failed" (iteration limit, numerical
        error, solver exception).
    H : ndarray (4 Ts,) or None
        The decisions when status is "solved" or "inaccurate".
    J : float
        The cost Σ‖ζ̂(s)‖²_Q + ‖ĥ(s)‖²_R + ‖ζ̂(Ts)‖²_P of H (NaN if no H).
    solver_status : str
        The solver's own status text.
    residual : float
        Largest relative row violation of H (≤ 0 means every row holds); NaN if no H.
    solve_time : float
        Wall-clock time of the solver call [s].
    iterations : int
    """

    status: str
    H: np.ndarray | None
    J: float
    solver_status: str
    residual: float
    solve_time: float
    iterations: int


@dataclass(frozen=True)
class QPData:
    """The condensed QP in the free decisions z = H[free]:

        minimize ½ zᵀ P_qp z + (F p)ᵀ z     subject to  lo0 + E p ≤ A z ≤ hi0 + E p

    (±inf where a row has one side only). Decisions fixed to zero (the l-parts of ĥ(Ts−2),
    ĥ(Ts−1) in the sound formulation, deviation D5 (docs/derivation.md)) are eliminated:
    H = ``expand(z)``. Rows that do not depend on H at all (the paper's s = 0 state rows, and
    the delayed ε1 copies at s = 1..3, which are measured past values) are kept apart as
    parameter-only rows
    ``lo_p ≤ M0 p ≤ hi_p``: when one is violated the problem is infeasible whatever H.

    ``Z_H`` (columns of the full H), ``Z_p`` give the stacked predictions
    [ζ̂(0); …; ζ̂(Ts)] = Z_H H + Z_p p; ``W`` is blkdiag(Q, …, Q, P) and ``Rbar`` = I ⊗ R, so the
    cost of Prob 1 is ‖Z_H H + Z_p p‖²_W + ‖H‖²_Rbar.
    """

    P_qp: np.ndarray
    F: np.ndarray
    A: np.ndarray
    lo0: np.ndarray
    hi0: np.ndarray
    E: np.ndarray
    row_names: tuple[str, ...]
    free: np.ndarray  # indices of the free entries of H
    n_full: int
    Z_H: np.ndarray
    Z_p: np.ndarray
    W: np.ndarray
    Rbar: np.ndarray
    M0: np.ndarray
    lo_p: np.ndarray
    hi_p: np.ndarray
    names_p: tuple[str, ...]
    sparse: SparseQP | None = None

    def expand(self, z: np.ndarray) -> np.ndarray:
        """The full H (4 Ts,) from the free decisions z."""
        H = np.zeros(self.n_full)
        H[self.free] = z
        return H


@dataclass(frozen=True)
class SparseQP:
    """The same Prob 1 in state-space (non-condensed) form, for interior-point solvers.

    Variables y = [z (the free decisions, as in :class:`QPData`); ζ̂(0); …; ζ̂(Ts)]. Cost
    ½ yᵀ P y (q = 0: every parameter enters through the equality rows), equality rows
    ``A_eq y = E_eq p`` (ζ̂(0) = p[:8] and the prediction model (26) step by step), and the
    same two-sided rows as :class:`QPData` written on ζ̂(s) instead of on z:
    ``lo0 + E_in p ≤ A_in y ≤ hi0 + E_in p`` (row k of ``A_in`` is row k of ``QPData.A`` before
    condensing). Every matrix is sparse (≤ 26 entries per equality row, ≤ 9 per inequality
    row), so an interior-point step costs O(Ts) instead of the condensed form's
    O(rows · n²) with n = 4Ts − 6: at Ts = 50 the condensed KKT system is dense (194 variables,
    936 one-sided rows, nnz(A) = 85k) and Clarabel spends ~40 ms per iteration on it.
    """

    P: object  # scipy.sparse.csc_matrix (ny, ny), upper triangle
    A_eq: object  # scipy.sparse.csc_matrix (8 (Ts+1), ny)
    E_eq: np.ndarray  # (8 (Ts+1), NP)
    A_in: object  # scipy.sparse.csc_matrix (nrows, ny)
    E_in: np.ndarray  # (nrows, NP)
    nz: int  # number of free decisions (first entries of y)


def l_history_maps(horizon: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Maps (LH[s], Lp[s]) with l̂(s) = LH[s] H + Lp[s] l̄(i) (docs/derivation.md §9).

    Parameters
    ----------
    horizon : int
        Ts.

    Returns
    -------
    (LH, Lp) : lists of Ts arrays (6, 4 Ts) and (6, 6), for s = 0..Ts−1
    """
    n = NH * horizon
    LH, Lp = [], []
    for s in range(horizon):
        mh = np.zeros((2 * NL, n))
        mp = np.zeros((2 * NL, 2 * NL))
        for blk, j in enumerate((s - 1, s - 2)):  # l̂(s) = [l(j=s−1); l(j=s−2)]
            rows = slice(NL * blk, NL * blk + NL)
            if j >= 0:
                mh[rows, NH * j + 1: NH * j + 4] = np.eye(NL)
            else:  # l(i−1) is l̄[0:3], l(i−2) is l̄[3:6]
                mp[rows, NL * (-j - 1): NL * (-j - 1) + NL] = np.eye(NL)
        LH.append(mh)
        Lp.append(mp)
    return LH, Lp


def prediction_maps(A: np.ndarray, B: np.ndarray, C: np.ndarray, horizon: int
                    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(XH[s], Xp[s]) with ζ̂(s) = XH[s] H + Xp[s] p for s = 0..Ts (nominal model (26)).

    Parameters
    ----------
    A, B, C : ndarray
        A_ζ (8×8), B_ζ (8×4), C_ζ (8×6) of eq. (26).
    horizon : int
        Ts.

    Returns
    -------
    (XH, Xp) : lists of Ts + 1 arrays (8, 4 Ts) and (8, 15)
    """
    N = int(horizon)
    n = NH * N
    LH, Lp = l_history_maps(N)
    XH = [np.zeros((NZ, n))]
    Xp = [np.hstack([np.eye(NZ), np.zeros((NZ, NP - NZ))])]
    for s in range(N):
        Es = np.zeros((NH, n))
        Es[:, NH * s: NH * s + NH] = np.eye(NH)
        LpS = np.zeros((2 * NL, NP))
        LpS[:, NZ: NZ + 2 * NL] = Lp[s]
        XH.append(A @ XH[s] + B @ Es + C @ LH[s])
        Xp.append(A @ Xp[s] + C @ LpS)
    return XH, Xp


def build_qp(A: np.ndarray, B: np.ndarray, C: np.ndarray, *, Q: np.ndarray, R: np.ndarray,
             P: np.ndarray, horizon: int, G: np.ndarray, state_bounds: np.ndarray,
             state_steps: tuple[int, ...], K_u: np.ndarray, b0: float, u_max: float,
             input_room: np.ndarray, exact_input_at_0: bool, G_T: np.ndarray, g_T: np.ndarray,
             zero_l_steps: tuple[int, ...], row_names: tuple[str, ...] | None = None,
             terminal_names: tuple[str, ...] | None = None,
             zeta_scale: np.ndarray | None = None) -> QPData:
    """Condense Prob 1 into :class:`QPData`.

    Parameters
    ----------
    A, B, C : ndarray
        A_ζ (8×8), B_ζ (8×4), C_ζ (8×6) of eq. (26).
    Q, R, P : ndarray
        Stage weights (8×8, 4×4) and terminal weight (8×8).
    horizon : int
        Ts ≥ 1.
    G : ndarray (nrows, 8)
        Symmetric state rows |G ζ̂(s)| ≤ state_bounds[s].
    state_bounds : ndarray (Ts+1, nrows)
        bound − φ(s).
    state_steps : tuple of int
        Steps s at which the state rows are imposed.
    K_u, b0, u_max : ndarray, float, float
        Input u = K_u ζ + c − ŝ3/b0.
    input_room : ndarray (Ts+1,)
        Room for |K_u ζ̂(s) + ĉ(s)| at s ≥ 1 (and at s = 0 when not ``exact_input_at_0``).
    exact_input_at_0 : bool
        Impose |K_u ζ̂(0) + ĉ(0) − ŝ3/b0| ≤ ū at s = 0 (sound) instead of the room.
    G_T, g_T : ndarray
        Terminal rows G_T ζ̂(Ts) ≤ g_T (one-sided).
    zero_l_steps : tuple of int
        Steps s whose l-part of ĥ(s) is fixed to 0 (sound: Ts−2, Ts−1).
    zeta_scale : ndarray (8,), optional
        Scale of each ζ entry (the state bounds) for the state-space form :class:`SparseQP`.
    """
    N = int(horizon)
    if N < 1:
        raise ValueError("horizon must be >= 1")
    n = NH * N
    XH, Xp = prediction_maps(A, B, C, N)
    Z_H = np.vstack(XH)
    Z_p = np.vstack(Xp)
    W = np.zeros(((N + 1) * NZ, (N + 1) * NZ))
    for s in range(N):
        W[NZ * s: NZ * s + NZ, NZ * s: NZ * s + NZ] = Q
    W[NZ * N:, NZ * N:] = P
    Rbar = np.kron(np.eye(N), R)

    fixed = set()
    for s in zero_l_steps:
        if 0 <= s < N:
            fixed.update(NH * s + 1 + m for m in range(NL))
    free = np.array([j for j in range(n) if j not in fixed], dtype=int)

    hess = Z_H.T @ W @ Z_H + Rbar
    hess = 0.5 * (hess + hess.T)
    P_qp = 2.0 * hess[np.ix_(free, free)]
    F = 2.0 * (Z_H.T @ W @ Z_p)[free]

    rows_A: list[np.ndarray] = []
    lo0: list[float] = []
    hi0: list[float] = []
    Ep: list[np.ndarray] = []
    names: list[str] = []
    M0: list[np.ndarray] = []
    lo_p: list[float] = []
    hi_p: list[float] = []
    names_p: list[str] = []
    rn = row_names or tuple(f"row{k}" for k in range(G.shape[0]))

    sp_rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []  # (s, g, h-part, p-part)

    def add(a_h: np.ndarray, a_p: np.ndarray, lo: float, hi: float, name: str,
            s: int = 0, g: np.ndarray | None = None, h_dir: np.ndarray | None = None,
            p_dir: np.ndarray | None = None) -> None:
        # lo ≤ a_h H + a_p p ≤ hi  ⇔  lo − a_p p ≤ a_h H ≤ hi − a_p p
        # state-space form of the same row: a_h H + a_p p = g ζ̂(s) + h_dir H + p_dir p
        a = a_h[free]
        if not np.any(a):
            M0.append(a_p)
            lo_p.append(lo)
            hi_p.append(hi)
            names_p.append(name)
            return
        rows_A.append(a)
        sp_rows.append((s, np.zeros(NZ) if g is None else g,
                        np.zeros(n) if h_dir is None else h_dir,
                        np.zeros(NP) if p_dir is None else p_dir))
        lo0.append(lo)
        hi0.append(hi)
        Ep.append(-a_p)
        names.append(name)

    for s in state_steps:
        for k in range(G.shape[0]):
            b = float(state_bounds[s, k])
            add(G[k] @ XH[s], G[k] @ Xp[s], -b, b, f"{rn[k]}@s={s}", s, G[k])
    for s in range(N):
        a_h = (K_u @ XH[s]).copy()
        a_h[NH * s] += 1.0  # + ĉ(s)
        a_p = (K_u @ Xp[s]).copy()
        h_dir = np.zeros(n)
        h_dir[NH * s] = 1.0
        p_dir = np.zeros(NP)
        if s == 0 and exact_input_at_0:
            a_p[NP - 1] -= 1.0 / b0  # − ŝ3/b0
            p_dir[NP - 1] = -1.0 / b0
            add(a_h, a_p, -u_max, u_max, "u@s=0", s, K_u, h_dir, p_dir)
        else:
            room = float(input_room[s])
            add(a_h, a_p, -room, room, f"u@s={s}", s, K_u, h_dir, p_dir)
    for k in range(G_T.shape[0]):
        tname = terminal_names[k] if terminal_names else f"terminal{k}"
        add(G_T[k] @ XH[N], G_T[k] @ Xp[N], -math.inf, float(g_T[k]), tname, N, G_T[k])

    nf = len(free)

    def arr(x: list, width: int) -> np.ndarray:
        return np.array(x, dtype=float).reshape(len(x), width)

    E = arr(Ep, NP)
    sparse = _sparse_form(A, B, C, Q=Q, R=R, P=P, horizon=N, free=free, rows=sp_rows,
                          scale=zeta_scale)
    return QPData(
        P_qp=P_qp, F=F, A=arr(rows_A, nf), lo0=np.array(lo0, dtype=float),
        hi0=np.array(hi0, dtype=float), E=E, row_names=tuple(names),
        free=free, n_full=n, Z_H=Z_H, Z_p=Z_p, W=W, Rbar=Rbar, M0=arr(M0, NP),
        lo_p=np.array(lo_p, dtype=float), hi_p=np.array(hi_p, dtype=float),
        names_p=tuple(names_p), sparse=sparse,
    )


def _sparse_form(A: np.ndarray, B: np.ndarray, C: np.ndarray, *, Q: np.ndarray, R: np.ndarray,
                 P: np.ndarray, horizon: int, free: np.ndarray,
                 rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]],
                 scale: np.ndarray | None = None) -> SparseQP:
    """:class:`SparseQP` of Prob 1 (the rows as recorded by :func:`build_qp`).

    The state variables are ζ̃(s) = S⁻¹ ζ̂(s), S = diag(``scale``) (the state bounds: every
    ζ̃ entry is then of order 1, as in the cvxpy reference of the tests); without it the
    interior-point iterates mix entries from 1e-2 (ε1) to 1e2 and Clarabel reports
    InsufficientProgress instead of PrimalInfeasible on infeasible steps.
    """
    import scipy.sparse as sp

    S = np.eye(NZ) if scale is None else np.diag(np.asarray(scale, dtype=float))

    N = int(horizon)
    n = NH * N
    nz = len(free)
    col = np.full(n, -1)
    col[free] = np.arange(nz)  # column of H[j] in y (−1: fixed to 0)
    ny = nz + NZ * (N + 1)

    def zc(s: int) -> slice:  # columns of ζ̂(s) in y
        return slice(nz + NZ * s, nz + NZ * s + NZ)

    LH, Lp = l_history_maps(N)
    A_eq = sp.lil_matrix((NZ * (N + 1), ny))
    E_eq = np.zeros((NZ * (N + 1), NP))
    Si = np.linalg.inv(S)
    A_eq[0:NZ, zc(0)] = np.eye(NZ)  # ζ̃(0) = S⁻¹ p[:8]
    E_eq[0:NZ, 0:NZ] = Si
    for s in range(N):
        r = slice(NZ * (s + 1), NZ * (s + 2))
        # ζ̃(s+1) − S⁻¹A S ζ̃(s) − S⁻¹(B h(s) + C LH[s] H) = S⁻¹ C Lp[s] l̄
        A_eq[r, zc(s + 1)] = np.eye(NZ)
        A_eq[r, zc(s)] = -(Si @ A @ S)
        Mh = np.zeros((NZ, n))
        Mh[:, NH * s: NH * s + NH] = B
        Mh = Si @ (Mh + C @ LH[s])
        for j in np.flatnonzero(np.any(Mh != 0, axis=0)):
            if col[j] >= 0:
                A_eq[r, col[j]] = -Mh[:, j].reshape(NZ, 1)
        E_eq[r, NZ: NZ + 2 * NL] = Si @ C @ Lp[s]
    A_in = sp.lil_matrix((len(rows), ny))
    E_in = np.zeros((len(rows), NP))
    for k, (s, g, h_dir, p_dir) in enumerate(rows):
        A_in[k, zc(s)] = (g @ S).reshape(1, NZ)
        for j in np.flatnonzero(h_dir):
            A_in[k, col[j]] = h_dir[j]
        E_in[k] = -p_dir
    W = [Q] * N + [P]
    Rf = np.kron(np.eye(N), R)[np.ix_(free, free)]
    Ps = sp.block_diag([sp.csc_matrix(2.0 * Rf)] + [sp.csc_matrix(2.0 * S @ w @ S) for w in W])
    Ps = sp.triu((Ps + Ps.T) * 0.5).tocsc()
    return SparseQP(P=Ps, A_eq=A_eq.tocsc(), E_eq=E_eq, A_in=A_in.tocsc(), E_in=E_in, nz=nz)


@dataclass(frozen=True)
class OneSided:
    """The rows of :class:`QPData` with a finite side as ``A z ≤ b0 + E p``.

    First the upper sides (``hi_rows``), then the negated lower sides (``lo_rows``); ``scale``
    is 1/(1 + |b0|) per row, the normalisation of the row residual (:data:`FEAS_TOL`). Every
    back end reads its bounds from ``b = b0 + E p`` and the verification uses the same rows.
    """

    A: np.ndarray
    b0: np.ndarray
    E: np.ndarray
    scale: np.ndarray
    hi_rows: np.ndarray
    lo_rows: np.ndarray

    @classmethod
    def of(cls, d: QPData) -> OneSided:
        hi = np.flatnonzero(np.isfinite(d.hi0))
        lo = np.flatnonzero(np.isfinite(d.lo0))
        b0 = np.concatenate([d.hi0[hi], -d.lo0[lo]])
        return cls(A=np.vstack([d.A[hi], -d.A[lo]]), b0=b0, E=np.vstack([d.E[hi], -d.E[lo]]),
                   scale=1.0 / (1.0 + np.abs(b0)), hi_rows=hi, lo_rows=lo)


@dataclass
class _ClarabelBackend:
    """Clarabel with the data updated in place.

    Two solver objects share the data: a fast one with iterative refinement off (about 30 %
    faster on these small dense QPs) and a careful one with Clarabel's defaults, used for a step
    whose fast solve is not a verified "solved" (:meth:`MPCProblem.solve`).
    """

    data: QPData
    rows: OneSided
    settings: dict = field(default_factory=dict)

    FAST = {"iterative_refinement_enable": False}

    def __post_init__(self) -> None:
        fast = {**self.FAST, **self.settings}
        self.has_careful = fast != self.settings
        self._fast = self._make(fast)
        self._careful = None
        self._status_map = {
            "Solved": "solved",
            "AlmostSolved": "inaccurate",
            "PrimalInfeasible": "infeasible",
            "AlmostPrimalInfeasible": "infeasible",
            "DualInfeasible": "failed",
            "AlmostDualInfeasible": "failed",
        }

    def _make(self, settings: dict):
        import clarabel
        import scipy.sparse as sp

        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False  # keep every row so that update(b=...) stays valid
        for k, v in settings.items():
            setattr(s, k, v)
        n = self.data.P_qp.shape[0]
        P = sp.triu(sp.csc_matrix(self.data.P_qp)).tocsc()
        rows = self.rows
        return clarabel.DefaultSolver(P, np.zeros(n), sp.csc_matrix(rows.A), rows.b0.copy(),
                                      [clarabel.NonnegativeConeT(len(rows.b0))], s)

    def solve(self, q: np.ndarray, b: np.ndarray, careful: bool = False,
              p: np.ndarray | None = None) -> tuple[str, str, np.ndarray | None, int]:
        """Solve with linear cost q and one-sided bounds b (``rows.b0 + rows.E p``)."""
        if careful:
            if self._careful is None:
                self._careful = self._make(dict(self.settings))
            solver = self._careful
        else:
            solver = self._fast
        solver.update(q=q, b=b)
        sol = solver.solve()
        text = str(sol.status)
        status = self._status_map.get(text, "failed")
        x = np.array(sol.x) if status in ("solved", "inaccurate") else None
        return status, text, x, int(sol.iterations)


@dataclass
class _ClarabelSparseBackend(_ClarabelBackend):
    """Clarabel on the state-space form :class:`SparseQP` (same rows, same verification).

    Per step only the right-hand side changes: b = [E_eq p; hi0 + E_in p; −(lo0 + E_in p)]
    (zero cone for the prediction model, non-negative cone for the finite sides).
    """

    def __post_init__(self) -> None:
        sq = self.data.sparse
        if sq is None:
            raise SolverError("the QP has no state-space form (QPData.sparse is None)")
        d = self.data
        self._hi = np.flatnonzero(np.isfinite(d.hi0))
        self._lo = np.flatnonzero(np.isfinite(d.lo0))
        self._neq = sq.A_eq.shape[0]
        super().__post_init__()

    def _make(self, settings: dict):
        import clarabel
        import scipy.sparse as sp

        sq = self.data.sparse
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False  # keep every row so that update(b=...) stays valid
        for k, v in settings.items():
            setattr(s, k, v)
        A = sp.vstack([sq.A_eq, sq.A_in[self._hi], -sq.A_in[self._lo]]).tocsc()
        b = self._rhs(np.zeros(NP))
        cones = [clarabel.ZeroConeT(self._neq),
                 clarabel.NonnegativeConeT(len(self._hi) + len(self._lo))]
        return clarabel.DefaultSolver(sq.P, np.zeros(sq.P.shape[0]), A, b, cones, s)

    def _rhs(self, p: np.ndarray) -> np.ndarray:
        sq, d = self.data.sparse, self.data
        ep = sq.E_in @ p
        return np.concatenate([sq.E_eq @ p, d.hi0[self._hi] + ep[self._hi],
                               -(d.lo0[self._lo] + ep[self._lo])])

    def solve(self, q: np.ndarray, b: np.ndarray, careful: bool = False,
              p: np.ndarray | None = None) -> tuple[str, str, np.ndarray | None, int]:
        """Solve for the parameters p (q and b of the condensed form are not used)."""
        if p is None:
            raise ValueError("the state-space form needs the parameters p")
        if careful:
            if self._careful is None:
                self._careful = self._make(dict(self.settings))
            solver = self._careful
        else:
            solver = self._fast
        solver.update(b=self._rhs(p))
        sol = solver.solve()
        text = str(sol.status)
        status = self._status_map.get(text, "failed")
        x = (np.array(sol.x)[: self.data.sparse.nz] if status in ("solved", "inaccurate")
             else None)
        return status, text, x, int(sol.iterations)


@dataclass
class _DaqpBackend:
    """DAQP on the two-sided rows of :class:`QPData` (±1e30 for a missing side)."""

    data: QPData
    rows: OneSided
    settings: dict = field(default_factory=dict)

    BIG = 1e30

    def __post_init__(self) -> None:
        import daqp

        d = self.data
        self._A = np.ascontiguousarray(d.A, dtype=np.float64)
        self._lo = np.where(np.isfinite(d.lo0), d.lo0, -self.BIG)
        self._hi = np.where(np.isfinite(d.hi0), d.hi0, self.BIG)
        self._nh = len(self.rows.hi_rows)
        self._H = np.ascontiguousarray(d.P_qp, dtype=np.float64)
        self._model = daqp.Model()
        n = self._H.shape[0]
        flag, _ = self._model.setup(self._H, np.zeros(n), self._A, self._hi.copy(),
                                    self._lo.copy(), np.zeros(len(d.lo0), dtype=np.int32))
        if flag < 0:
            raise SolverError(f"DAQP setup failed with exit flag {flag}")
        for k, v in self.settings.items():
            self._model.settings[k] = v
        self._names = {1: "optimal", 2: "soft_optimal", -1: "infeasible", -2: "cycling",
                       -3: "unbounded", -4: "iteration_limit", -5: "nonconvex",
                       -6: "initial_infeasible"}

    has_careful = False

    def solve(self, q: np.ndarray, b: np.ndarray, careful: bool = False,
              p: np.ndarray | None = None) -> tuple[str, str, np.ndarray | None, int]:
        """Solve with linear cost q and one-sided bounds b (``rows.b0 + rows.E p``)."""
        hi, lo, nh = self._hi.copy(), self._lo.copy(), self._nh  # fresh arrays for DAQP
        hi[self.rows.hi_rows] = b[:nh]
        lo[self.rows.lo_rows] = -b[nh:]
        self._model.update(f=q, bupper=hi, blower=lo)
        x, _fval, flag, info = self._model.solve()
        text = self._names.get(int(flag), f"exitflag {int(flag)}")
        if flag == 1:
            status = "solved"
        elif flag == -1:
            status = "infeasible"
        else:
            status = "failed"
        xs = np.array(x, dtype=float) if status == "solved" else None
        return status, text, xs, int(info.get("iterations", 0))


class _AutoBackend:
    """DAQP first; Clarabel on the state-space form for a step DAQP does not solve (including
    the steps DAQP calls infeasible: "infeasible" then rests on Clarabel's certificate)."""

    has_careful = True

    def __init__(self, data: QPData, rows: OneSided, settings: dict) -> None:
        self._daqp = _DaqpBackend(data, rows, dict(settings.get("daqp", {})))
        self._clarabel = _ClarabelSparseBackend(data, rows, dict(settings.get("clarabel", {})))

    def solve(self, q: np.ndarray, b: np.ndarray, careful: bool = False,
              p: np.ndarray | None = None) -> tuple[str, str, np.ndarray | None, int]:
        if careful:
            status, text, x, it = self._clarabel.solve(q, b, True, p)
            return status, f"clarabel: {text}", x, it
        status, text, x, it = self._daqp.solve(q, b, False, p)
        return status, f"daqp: {text}", x, it


class MPCProblem:
    """Prob 1 for one design: the QP built once, solved per step with new data.

    Parameters
    ----------
    data : QPData
        From :func:`build_qp` (use :func:`problem_from_certificate`).
    horizon : int
    solver : {"clarabel", "daqp", "auto", "clarabel-condensed"}
        See :data:`SOLVERS`.
    feas_tol : float
        Accepted relative row residual of a returned solution.
    solver_settings : dict, optional
        Passed to the solver (Clarabel ``DefaultSettings`` attributes, DAQP settings).

    Examples
    --------
    See :func:`problem_from_certificate` and ``tests/test_mpc.py``.
    """

    def __init__(self, data: QPData, horizon: int, *, solver: str = "clarabel",
                 feas_tol: float = FEAS_TOL, solver_settings: dict | None = None,
                 formulation: str = "sound", notes: tuple[str, ...] = ()) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"unknown QP solver {solver!r} (one of {', '.join(SOLVERS)})")
        self.data = data
        self.horizon = int(horizon)
        self.solver = solver
        self.feas_tol = float(feas_tol)
        self.formulation = formulation
        self.notes = notes
        self._rows = rows = OneSided.of(data)
        backend = {"clarabel": _ClarabelSparseBackend, "clarabel-condensed": _ClarabelBackend,
                   "daqp": _DaqpBackend, "auto": _AutoBackend}[solver]
        self._backend = backend(data, rows, dict(solver_settings or {}))
        self._inv_lo_p = 1.0 / (1.0 + np.abs(np.where(np.isfinite(data.lo_p), data.lo_p, 0.0)))
        self._inv_hi_p = 1.0 / (1.0 + np.abs(np.where(np.isfinite(data.hi_p), data.hi_p, 0.0)))
        # cost as ‖Mz z + Mp p‖² + ‖Rc z‖² = ‖[Mz; Rc] z + [Mp; 0] p‖² (W = Lw Lwᵀ,
        # Rbar = Lr Lrᵀ), z = H[free]
        try:
            Lw = np.linalg.cholesky(data.W)
            Lr = np.linalg.cholesky(data.Rbar)
            self._Mzr = np.vstack([Lw.T @ data.Z_H[:, data.free], Lr.T[:, data.free]])
            Mp = np.vstack([Lw.T @ data.Z_p, np.zeros((Lr.shape[0], NP))])
        except np.linalg.LinAlgError:  # W or Rbar not numerically PD: direct formula
            self._Mzr = None
            Mp = np.zeros((0, NP))
        # every parameter-dependent vector of a step from one product S p:
        # [F p (linear cost); E p (one-sided bounds); M0 p (parameter-only rows); Mp p (cost)]
        blocks = (data.F, rows.E, data.M0, Mp)
        self._S = np.vstack(blocks)
        self._cut = tuple(int(c) for c in np.cumsum([len(b) for b in blocks[:-1]]))

    @property
    def n(self) -> int:
        """Number of free decision variables (4 Ts minus the ones fixed to zero)."""
        return self.data.P_qp.shape[0]

    @staticmethod
    def parameters(x0: np.ndarray, lbar: np.ndarray, s3_hat: float) -> np.ndarray:
        """p = [ζ̂(0); l̄; ŝ3]."""
        p = np.empty(NP)
        p[:NZ] = x0
        p[NZ: NZ + 2 * NL] = lbar
        p[NP - 1] = s3_hat
        return p

    def _split(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(F p, one-sided bounds b0 + E p, M0 p, [Mp; 0] p) from one matrix product."""
        y = self._S @ p
        c1, c2, c3 = self._cut
        return y[:c1], self._rows.b0 + y[c1:c2], y[c2:c3], y[c3:]

    def cost(self, H: np.ndarray, p: np.ndarray) -> float:
        """Σ‖ζ̂(s)‖²_Q + ‖ĥ(s)‖²_R + ‖ζ̂(Ts)‖²_P of H, evaluated on the predicted trajectory."""
        d = self.data
        z = d.Z_H @ H + d.Z_p @ p
        return float(z @ (d.W @ z) + H @ (d.Rbar @ H))

    def _cost_free(self, z: np.ndarray, p: np.ndarray, mp: np.ndarray) -> float:
        """:meth:`cost` of the free decisions z (factored form; H's fixed entries are 0);
        ``mp`` is [Mp; 0] p from :meth:`_split`."""
        if self._Mzr is None:
            return self.cost(self.data.expand(z), p)
        y = self._Mzr @ z + mp
        return float(y @ y)

    def residual(self, z: np.ndarray, p: np.ndarray) -> float:
        """Largest relative row violation max((Az − hi)/(1+|hi|), (lo − Az)/(1+|lo|)).

        ``z`` are the free decisions (``H[data.free]``); the fixed ones are zero by
        construction. hi, lo are the bounds at p; the normalisation uses their constant parts.
        """
        rows = self._rows
        return self._residual(z, rows.b0 + rows.E @ p)

    def _residual(self, z: np.ndarray, b: np.ndarray) -> float:
        """:meth:`residual` for the one-sided bounds b of :class:`OneSided`."""
        if not len(b):
            return -math.inf
        return float(((self._rows.A @ z - b) * self._rows.scale).max())

    def parameter_rows_violation(self, p: np.ndarray) -> tuple[float, str | None]:
        """Worst violation of the rows that do not depend on H, relative to 1 + |bound|.

        Returns (violation, row name); violation ≤ 0 when every such row holds.
        """
        return self._parameter_rows_violation(self.data.M0 @ p)

    def _parameter_rows_violation(self, v: np.ndarray) -> tuple[float, str | None]:
        """:meth:`parameter_rows_violation` for v = M0 p."""
        d = self.data
        if not len(d.names_p):
            return -math.inf, None
        viol = np.maximum((v - d.hi_p) * self._inv_hi_p, (d.lo_p - v) * self._inv_lo_p)
        k = int(viol.argmax())
        return float(viol[k]), d.names_p[k]

    def predict(self, H: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Predicted states ζ̂(0..Ts) as an array (Ts+1, 8)."""
        return (self.data.Z_H @ H + self.data.Z_p @ p).reshape(self.horizon + 1, NZ)

    def solve(self, x0: np.ndarray, lbar: np.ndarray, s3_hat: float) -> QPSolution:
        """Solve Prob 1 for ζ̂(0) = x0, l̄(i) = lbar and ŝ3(i) = s3_hat."""
        p = self.parameters(x0, lbar, s3_hat)
        q, b, v, mp = self._split(p)
        viol, row = self._parameter_rows_violation(v)
        if viol > self.feas_tol:
            return QPSolution("infeasible", None, math.nan,
                              f"the given state violates row {row} (relative {viol:.3g}); no "
                              f"decision can change it", math.nan, 0.0, 0)
        t0 = time.perf_counter()
        status, text, z, iters, res = self._attempt(q, b, False, p)
        if status != "solved" and self._backend.has_careful:
            s2, t2, z2, it2, r2 = self._attempt(q, b, True, p)
            status, text, z, res = s2, f"{t2} (fast settings: {text})", z2, r2
            iters += it2
        dt = time.perf_counter() - t0
        if z is None:
            return QPSolution(status, None, math.nan, text, math.nan, dt, iters)
        return QPSolution(status, self.data.expand(z), self._cost_free(z, p, mp), text, res,
                          dt, iters)

    def _attempt(self, q: np.ndarray, b: np.ndarray, careful: bool, p: np.ndarray):
        try:
            status, text, z, iters = self._backend.solve(q, b, careful, p)
        except Exception as exc:  # noqa: BLE001 - any solver exception is a failed step
            return "failed", f"{type(exc).__name__}: {exc}", None, 0, math.nan
        if z is None or not np.isfinite(z).all():
            return (status if status != "solved" else "failed"), text, None, iters, math.nan
        res = self._residual(z, b)
        if status == "solved" and res > self.feas_tol:
            status = "inaccurate"
            text = f"{text}; row residual {res:.2e} > {self.feas_tol:.0e}"
        return status, text, z, iters, res


def problem_from_certificate(model, *, P: np.ndarray, tightening, terminal, Q: np.ndarray,
                             R: np.ndarray, horizon: int, formulation: str, u_max: float,
                             solver: str = "clarabel", feas_tol: float = FEAS_TOL,
                             solver_settings: dict | None = None) -> MPCProblem:
    """Build :class:`MPCProblem` from the model and the certificate stages.

    Parameters
    ----------
    model : pamcert.model.Model
    P : ndarray (8, 8)
        Terminal weight (the LMI stage's P).
    tightening : pamcert.certificate.tightening.Tightening
        Its formulation must be ``formulation``.
    terminal : pamcert.certificate.terminal.TerminalSets or None
        ``terminal.sound`` (G, g) for "sound", ``terminal.paper`` for "paper". When the
        needed set is missing, the tightened box at Ts (with the input row for "paper") is used
        and a note says so.
    Q, R : ndarray (8, 8), (4, 4)
        Stage weights of Prob 1.
    horizon : int
        Ts.
    formulation : {"sound", "paper"}
    u_max : float
        ū.
    solver, feas_tol, solver_settings
        As in :class:`MPCProblem`.

    Returns
    -------
    MPCProblem

    Raises
    ------
    ValueError
        An unknown formulation, or a tightening of another formulation.
    """
    if formulation not in ("sound", "paper"):
        raise ValueError(f"unknown formulation {formulation!r}")
    N = int(horizon)
    t = tightening
    if t.formulation != formulation:
        raise ValueError(f"tightening is for {t.formulation!r}, MPC formulation {formulation!r}")
    bounds = np.vstack([t.state_bounds(s) for s in range(N + 1)])
    notes: list[str] = []
    term = None if terminal is None else getattr(terminal, formulation, None)
    G_T = None if term is None else getattr(term, "G", None)
    status = getattr(term, "status", None)
    tnames = None
    if status == "empty":
        # the maximal RPI set is empty: no ζ̂(Ts) can satisfy it, Prob 1 is infeasible
        G_T, g_T = np.zeros((1, NZ)), np.array([-1.0])
        tnames = ("terminal set (maximal RPI subset) is empty",)
        notes.append("the sound terminal set is empty: Prob 1 is infeasible at every step")
    elif G_T is None or len(np.atleast_2d(G_T)) == 0:
        # the tightened set at Ts, input pair included: the shifted candidate of Lemma 1 applies
        # ĉ = 0 from ζ̂(Ts) (the base set of both terminal sets, pamcert.certificate.terminal)
        G_T, g_T, box_names = t.one_sided(N, with_input=True)
        tnames = tuple(f"terminal box {name}" for name in box_names)
        notes.append(f"no {formulation} terminal set given: the tightened box at Ts (with its "
                     f"input rows) is used as terminal constraint")
    else:
        G_T = np.atleast_2d(np.asarray(G_T, dtype=float))
        g_T = np.asarray(term.g, dtype=float).ravel()
        if status not in (None, "converged"):
            notes.append(f"{formulation} terminal set status: {status} (the rows used are "
                         f"those of the last iteration)")
    if formulation == "sound":
        steps = tuple(range(1, N))
        room = t.input_room
        zero_l = tuple(s for s in (N - 2, N - 1) if s >= 0)
        exact0 = True
    else:
        steps = tuple(range(0, N))
        room = t.input_room_paper
        zero_l = ()
        exact0 = False
    loop = model.loop
    data = build_qp(loop.A, loop.B, loop.C, Q=np.asarray(Q, float), R=np.asarray(R, float),
                    P=np.asarray(P, float), horizon=N, G=np.asarray(t.G, float),
                    state_bounds=bounds, state_steps=steps, K_u=np.asarray(t.K_u, float),
                    b0=model.coefficients.b0, u_max=float(u_max), input_room=room,
                    exact_input_at_0=exact0, G_T=G_T, g_T=g_T, zero_l_steps=zero_l,
                    row_names=tuple(t.row_names), terminal_names=tnames,
                    zeta_scale=_zeta_scale(t))
    return MPCProblem(data, N, solver=solver, feas_tol=feas_tol,
                      solver_settings=solver_settings, formulation=formulation,
                      notes=tuple(notes))


def _zeta_scale(t) -> np.ndarray:
    """The untightened bound of every ζ entry (r̄1, r̄2, hε1, hε2, hε3, hε1, hε1, hε1)."""
    b = np.asarray(t.bounds, dtype=float)
    if len(b) < NZ:  # paper rows: the delayed ε1 copies have ε1's bound
        b = np.concatenate([b, np.full(NZ - len(b), b[2])])
    return b[:NZ]
