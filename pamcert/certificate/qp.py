"""Prob 1 as a condensed quadratic program (docs/derivation.md §9): the pure construction.

The decision is H = [h(0); …; h(Ts−1)] ∈ R^{4Ts}, h(s) = [c(s); l(s)], and the parameter
vector p = [ζ̂(0, i) (8); l̄(i) (6); ŝ3(i) (1)] ∈ R^15. :func:`build_qp` condenses the cost and
every row of Prob 1 into :class:`QPData` (affine in p); :func:`qp_from_certificate` picks the
rows of a formulation from the certificate stages (tightening, terminal set). This module
holds no solver: the simulated MPC (:mod:`pamcert.simulation.mpc`) and the local bound of
docs/derivation.md §15 (:mod:`pamcert.certificate.local_bound`) use the same construction.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, partial

import numpy as np

__all__ = [
    "EMPTY_TERMINAL_ROW",
    "InputRows",
    "NH",
    "NL",
    "NP",
    "NZ",
    "QPData",
    "QPWeights",
    "SparseQP",
    "StateRows",
    "TerminalRows",
    "build_qp",
    "l_history_maps",
    "prediction_maps",
    "qp_from_certificate",
]

#: the name of the one row (0 ≤ −1) that stands for an empty terminal set in Prob 1
EMPTY_TERMINAL_ROW = "empty terminal set"

NZ, NH, NL = 8, 4, 3  # ζ, h = [c; l], l
NP = NZ + 2 * NL + 1  # parameters p = [ζ̂(0); l̄; ŝ3]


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
    build_sparse: Callable[[], SparseQP] | None = field(default=None, repr=False,
                                                        compare=False)

    @cached_property
    def sparse(self) -> SparseQP | None:
        """The state-space form :class:`SparseQP` (None without ``build_sparse``), built when
        first read: only an interior-point solver reads it, so the certificate's local
        analysis and a DAQP loop never pay for it."""
        return None if self.build_sparse is None else self.build_sparse()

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


@dataclass(frozen=True)
class QPWeights:
    """The cost of Prob 1: stage weights Q (8×8), R (4×4) and terminal weight P (8×8)."""

    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray


@dataclass(frozen=True)
class StateRows:
    """The symmetric state rows |G ζ̂(s)| ≤ bounds[s, k] of Prob 1, imposed at ``steps``.

    Attributes
    ----------
    G : ndarray (nrows, 8)
    bounds : ndarray (Ts+1, nrows)
        bound − φ(s).
    steps : tuple of int
        Steps s at which the rows are imposed.
    names : tuple of str, optional
        One name per row of G (default ``row0``, ``row1``, …).
    """

    G: np.ndarray
    bounds: np.ndarray
    steps: tuple[int, ...]
    names: tuple[str, ...] | None = None


@dataclass(frozen=True)
class InputRows:
    """The input rows of Prob 1, u = K_u ζ + c − ŝ3/b0.

    Attributes
    ----------
    K_u : ndarray (8,)
    b0, u_max : float
    room : ndarray (Ts+1,)
        Room for |K_u ζ̂(s) + ĉ(s)| at s ≥ 1 (and at s = 0 when not ``exact_at_0``).
    exact_at_0 : bool
        Impose |K_u ζ̂(0) + ĉ(0) − ŝ3/b0| ≤ ū at s = 0 (sound) instead of the room.
    """

    K_u: np.ndarray
    b0: float
    u_max: float
    room: np.ndarray
    exact_at_0: bool


@dataclass(frozen=True)
class TerminalRows:
    """The one-sided terminal rows G_T ζ̂(Ts) ≤ g_T of Prob 1 (``names``: one per row,
    default ``terminal0``, …)."""

    G: np.ndarray
    g: np.ndarray
    names: tuple[str, ...] | None = None


def build_qp(A: np.ndarray, B: np.ndarray, C: np.ndarray, *, weights: QPWeights, horizon: int,
             state: StateRows, inputs: InputRows, terminal: TerminalRows,
             zero_l_steps: tuple[int, ...] = (),
             zeta_scale: np.ndarray | None = None) -> QPData:
    """Condense Prob 1 into :class:`QPData`.

    Parameters
    ----------
    A, B, C : ndarray
        A_ζ (8×8), B_ζ (8×4), C_ζ (8×6) of eq. (26).
    weights : QPWeights
        Stage and terminal weights.
    horizon : int
        Ts ≥ 1.
    state, inputs, terminal : StateRows, InputRows, TerminalRows
        The constraint rows.
    zero_l_steps : tuple of int
        Steps s whose l-part of ĥ(s) is fixed to 0 (sound: Ts−2, Ts−1).
    zeta_scale : ndarray (8,), optional
        Scale of each ζ entry (the state bounds) for the state-space form :class:`SparseQP`.
    """
    Q, R, P = weights.Q, weights.R, weights.P
    G, state_bounds, state_steps = state.G, state.bounds, state.steps
    K_u, b0, u_max = inputs.K_u, inputs.b0, inputs.u_max
    input_room, exact_input_at_0 = inputs.room, inputs.exact_at_0
    G_T, g_T, terminal_names = terminal.G, terminal.g, terminal.names
    row_names = state.names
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
    sparse = partial(_sparse_form, A, B, C, Q=Q, R=R, P=P, horizon=N, free=free, rows=sp_rows,
                     scale=zeta_scale)
    return QPData(
        P_qp=P_qp, F=F, A=arr(rows_A, nf), lo0=np.array(lo0, dtype=float),
        hi0=np.array(hi0, dtype=float), E=E, row_names=tuple(names),
        free=free, n_full=n, Z_H=Z_H, Z_p=Z_p, W=W, Rbar=Rbar, M0=arr(M0, NP),
        lo_p=np.array(lo_p, dtype=float), hi_p=np.array(hi_p, dtype=float),
        names_p=tuple(names_p), build_sparse=sparse,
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
    # assembled dense (a few hundred rows) and compressed once: item assignment into a
    # scipy sparse matrix costs tens of microseconds per block
    A_eq = np.zeros((NZ * (N + 1), ny))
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
                A_eq[r, col[j]] = -Mh[:, j]
        E_eq[r, NZ: NZ + 2 * NL] = Si @ C @ Lp[s]
    A_in = np.zeros((len(rows), ny))
    E_in = np.zeros((len(rows), NP))
    for k, (s, g, h_dir, p_dir) in enumerate(rows):
        A_in[k, zc(s)] = g @ S
        for j in np.flatnonzero(h_dir):
            A_in[k, col[j]] = h_dir[j]
        E_in[k] = -p_dir
    W = [Q] * N + [P]
    Rf = np.kron(np.eye(N), R)[np.ix_(free, free)]
    Ps = sp.block_diag([sp.csc_matrix(2.0 * Rf)] + [sp.csc_matrix(2.0 * S @ w @ S) for w in W])
    Ps = sp.triu((Ps + Ps.T) * 0.5).tocsc()
    return SparseQP(P=Ps, A_eq=sp.csc_matrix(A_eq), E_eq=E_eq, A_in=sp.csc_matrix(A_in),
                    E_in=E_in, nz=nz)


def qp_from_certificate(model, *, P: np.ndarray, tightening, terminal, Q: np.ndarray,
                        R: np.ndarray, horizon: int, formulation: str, u_max: float
                        ) -> tuple[QPData, tuple[str, ...]]:
    """The rows of Prob 1 of a formulation from the certificate stages, condensed.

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
        and a note says so. Terminal rows are named ``"terminal <row of the set>"``.
    Q, R : ndarray (8, 8), (4, 4)
        Stage weights of Prob 1.
    horizon : int
        Ts.
    formulation : {"sound", "paper"}
    u_max : float
        ū.

    Returns
    -------
    (QPData, notes)
        ``notes`` say which terminal constraint replaced a missing or unconverged set.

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
    term = None if terminal is None else (terminal.sound if formulation == "sound"
                                          else terminal.paper)
    G_T = None if term is None else term.G
    # the sound set is an iteration with a status; the paper's box set is a fixed set
    status = term.status if term is not None and formulation == "sound" else None
    tnames = None
    if status == "empty":
        # the maximal RPI set is empty: no ζ̂(Ts) can satisfy it, Prob 1 is infeasible
        G_T, g_T = np.zeros((1, NZ)), np.array([-1.0])
        tnames = (EMPTY_TERMINAL_ROW,)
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
        rn = tuple(term.row_names)
        if len(rn) == len(g_T):
            tnames = tuple(f"terminal {name}" for name in rn)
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
    data = build_qp(
        loop.A, loop.B, loop.C,
        weights=QPWeights(np.asarray(Q, float), np.asarray(R, float), np.asarray(P, float)),
        horizon=N,
        state=StateRows(np.asarray(t.G, float), bounds, steps, tuple(t.row_names)),
        inputs=InputRows(np.asarray(t.K_u, float), model.coefficients.b0, float(u_max), room,
                         exact0),
        terminal=TerminalRows(G_T, g_T, tnames),
        zero_l_steps=zero_l, zeta_scale=_zeta_scale(t))
    return data, tuple(notes)


def _zeta_scale(t) -> np.ndarray:
    """The untightened bound of every ζ entry (r̄1, r̄2, hε1, hε2, hε3, hε1, hε1, hε1)."""
    b = np.asarray(t.bounds, dtype=float)
    if len(b) < NZ:  # paper rows: the delayed ε1 copies have ε1's bound
        b = np.concatenate([b, np.full(NZ - len(b), b[2])])
    return b[:NZ]
