"""Prob 1 as a quadratic program in the stacked decisions H (docs/derivation.md §9).

The decision is H = [h(0); …; h(Ts−1)] ∈ R^{4Ts}, h(s) = [c(s); l(s)]. The prediction model
is the nominal ζ model (26),

    ζ̂(s+1) = A_ζ ζ̂(s) + B_ζ ĥ(s) + C_ζ l̂(s),     ζ̂(0) = ζ̂(0, i)

with the l̂ history of §9: l̂(0) = l̄(i) = [l(i−1); l(i−2)], l̂(1) = [l(ĥ(0)); l(i−1)] and
l̂(s) = [l(ĥ(s−1)); l(ĥ(s−2))]. Everything is affine in H and in the parameter vector

    p = [ζ̂(0, i) (8); l̄(i) (6); ŝ3(i) (1)] ∈ R^15,

so the matrices are built once per design (:class:`MPCProblem`) and per step only the linear
cost term and the constraint bounds change (``solver.update(q=…, b=…)`` in Clarabel). The
condensation itself (:func:`build_qp`, :class:`QPData`, :func:`qp_from_certificate`) lives in
:mod:`pamcert.certificate.qp`, shared with the local bound of docs/derivation.md §15; this
module adds the solver back ends.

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
verification always uses the condensed rows, whichever form was solved). In the closed loop
with DAQP's fused step that check (and the cost J) is made once for all the solved steps of a
run (:meth:`_FastDaqpStep.verify_deferred`); a run that fails it is repeated with the check at
every step, so the statuses are the per-step ones.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from pamcert.certificate.qp import (
    EMPTY_TERMINAL_ROW,
    NL,
    NP,
    NZ,
    QPData,
    build_qp,
    l_history_maps,
    prediction_maps,
    qp_from_certificate,
)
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
    "infeasible_row_text",
    "l_history_maps",
    "prediction_maps",
    "problem_from_certificate",
    "qp_from_certificate",
]


def infeasible_row_text(row: str | None, violation: float) -> str:
    """Why Prob 1 is infeasible before any decision: a row of the parameters (the state)
    violated, as a sentence.

    Examples
    --------
    >>> infeasible_row_text("terminal +eps3 A^1", 0.25)
    'the given state violates row terminal +eps3 A^1 (relative 0.25); no decision can change it'
    >>> infeasible_row_text(EMPTY_TERMINAL_ROW, 1.0)[:60]
    'the terminal set (the maximal RPI subset) is empty, so no st'
    """
    if row == EMPTY_TERMINAL_ROW:
        return ("the terminal set (the maximal RPI subset) is empty, so no state satisfies "
                "Prob 1's terminal constraint; no decision can change it")
    return (f"the given state violates row {row} (relative {violation:.3g}); no decision can "
            f"change it")


SOLVERS = ("clarabel", "daqp", "auto", "clarabel-condensed")
"""QP solvers: "clarabel" solves the state-space form (:class:`SparseQP`; cost per step linear
in Ts), "daqp" the condensed form with a warm-started active-set method, "auto" DAQP with
Clarabel (state-space form) re-solving every step DAQP does not solve and verify,
"clarabel-condensed" Clarabel on the condensed form (dense KKT, cost ~Ts³ per iteration; kept
for comparison)."""

FEAS_TOL = 1e-6
"""Accepted constraint residual of a returned solution, relative to 1 + |bound| per row."""


class QPSolution(NamedTuple):
    """One solve of Prob 1 (a named tuple: built once per closed-loop step).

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
        # set up with every row open: the bounds of a step come with solve(); rows whose
        # parameter-free bounds cross (lo0 > hi0: a tightened row with negative room) would
        # make the setup itself "infeasible", where the steps must report it instead
        m = len(d.lo0)
        flag, _ = self._model.setup(self._H, np.zeros(n), self._A, np.full(m, self.BIG),
                                    np.full(m, -self.BIG), np.zeros(m, dtype=np.int32))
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
    fast : bool
        With DAQP, solve a step on the fused path of :class:`_FastDaqpStep` (the same
        decisions, fewer array operations); False: the general path every solver uses.

    Examples
    --------
    See :func:`problem_from_certificate` and ``tests/test_mpc.py``.
    """

    def __init__(self, data: QPData, horizon: int, *, solver: str = "clarabel",
                 feas_tol: float = FEAS_TOL, solver_settings: dict | None = None,
                 formulation: str = "sound", notes: tuple[str, ...] = (),
                 fast: bool = True) -> None:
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
        self._fast = (_FastDaqpStep(self, self._backend, Mp)
                      if solver == "daqp" and fast else None)

    @property
    def deferred(self) -> _FastDaqpStep | None:
        """DAQP's fused step with the checks deferred to the end of a run
        (:meth:`_FastDaqpStep.solve_deferred`); None for another solver or ``fast=False``."""
        return self._fast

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
        return self.solve_parameters(self.parameters(x0, lbar, s3_hat))

    def solve_parameters(self, p: np.ndarray) -> QPSolution:
        """Solve Prob 1 for the parameter vector p = [ζ̂(0); l̄(i); ŝ3(i)] (:meth:`parameters`)."""
        if self._fast is not None:
            return self._fast.solve(np.append(p, 1.0))
        return self._solve_general(p)

    def solve_augmented(self, pa: np.ndarray) -> QPSolution:
        """:meth:`solve_parameters` for p̃ = [p; 1] (length NP + 1; the loop's form)."""
        if self._fast is not None:
            return self._fast.solve(pa)
        return self._solve_general(pa[:NP])

    def _solve_general(self, p: np.ndarray) -> QPSolution:
        q, b, v, mp = self._split(p)
        viol, row = self._parameter_rows_violation(v)
        if viol > self.feas_tol:
            return QPSolution("infeasible", None, math.nan, infeasible_row_text(row, viol),
                              math.nan, 0.0, 0)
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


class _FastDaqpStep:
    """One step of :meth:`MPCProblem.solve` with DAQP in as few array operations as possible.

    One product ``S p + c`` gives every parameter-dependent vector of a step: the linear cost
    F p, DAQP's two-sided bounds (the constant parts c hold ±1e30 for a missing side; the sums
    are the general path's, so DAQP sees the same data) and the parameter-only rows with
    their normalisation folded into the rows. After the solve, with p̃ = [p; 1], one product
    ``V [z; p̃]`` gives the normalised row residuals (A z − b0 − E p)/(1 + |b0|) and the
    factored cost vector [Mz; Rc] z + [Mp; 0] p. The folded forms differ from the general
    path's by a few rounding errors of terms no larger than the normalised row values;
    whenever a residual comes within half of the tolerance of the threshold (or is not finite)
    the step's verdict is taken with the general path's own formulas, so every status is the one
    :meth:`MPCProblem._solve_general` gives.
    """

    BIG = _DaqpBackend.BIG

    def __init__(self, mpc: MPCProblem, backend: _DaqpBackend, Mp: np.ndarray) -> None:
        d, rows = mpc.data, mpc._rows
        self.mpc, self.backend = mpc, backend
        self.model = backend._model
        self.tol = mpc.feas_tol
        self.half_tol = 0.5 * mpc.feas_tol
        hi_fin, lo_fin = np.isfinite(d.hi0), np.isfinite(d.lo0)
        ih, il = mpc._inv_hi_p[:, None], mpc._inv_lo_p[:, None]

        def aug(M: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return M, np.asarray(c, dtype=float)

        blocks = [
            aug(d.F, np.zeros(len(d.F))),
            aug(np.where(hi_fin[:, None], d.E, 0.0), np.where(hi_fin, d.hi0, self.BIG)),
            aug(np.where(lo_fin[:, None], d.E, 0.0), np.where(lo_fin, d.lo0, -self.BIG)),
            aug(ih * d.M0, -(d.hi_p * mpc._inv_hi_p)),
            aug(-(il * d.M0), d.lo_p * mpc._inv_lo_p),
        ]
        self.S = np.ascontiguousarray(np.vstack([b[0] for b in blocks]))
        self.c = np.concatenate([b[1] for b in blocks])
        self.cuts = tuple(int(x) for x in np.cumsum([0] + [len(b[1]) for b in blocks]))
        self.has_param_rows = len(d.names_p) > 0
        self.n_rows = nr = len(rows.b0)
        n = mpc.n
        sc = rows.scale[:, None]
        res_rows = np.hstack([sc * rows.A, -(sc * rows.E), -(rows.scale * rows.b0)[:, None]])
        self.has_cost = mpc._Mzr is not None
        cost_rows = (np.hstack([mpc._Mzr, Mp, np.zeros((len(Mp), 1))]) if self.has_cost
                     else np.zeros((0, n + NP + 1)))
        self.V = np.ascontiguousarray(np.vstack([res_rows, cost_rows]))
        self.n_full, self.free = d.n_full, d.free
        self.nr = nr
        self.names = backend._names
        self.optimal = backend._names[1]
        # the deferred path (solve_deferred / verify_deferred): the products of solve written
        # into one buffer, whose views DAQP is given every step
        k = self.cuts
        self._y = np.empty(k[5])
        self._f, self._bu, self._bl = self._y[:k[1]], self._y[k[1]:k[2]], self._y[k[2]:k[3]]
        self._pr = self._y[k[3]:k[5]]
        self.V_res = np.ascontiguousarray(self.V[:nr])
        self.V_cost = np.ascontiguousarray(self.V[nr:])
        self.head_free = bool(len(self.free) >= 4 and np.array_equal(self.free[:4], np.arange(4)))

    def solve(self, pa: np.ndarray) -> QPSolution:
        """:meth:`MPCProblem.solve_augmented` on the fused path."""
        # ndarray.dot, argmax and a fancy assignment instead of @, max and z @ X: the same
        # numbers, a fraction of the call overhead on vectors this small
        y = self.S.dot(pa[:NP])
        y += self.c  # added after the product: DAQP's data are the general path's, bit for bit
        k = self.cuts
        pr = y[k[3]:k[5]]
        if self.has_param_rows and not pr[pr.argmax()] <= self.half_tol:
            return self.mpc._solve_general(pa[:NP])  # near or over the threshold, or NaN
        t0 = time.perf_counter()
        try:
            self.model.update(f=y[:k[1]], bupper=y[k[1]:k[2]], blower=y[k[2]:k[3]])
            z, _fval, flag, info = self.model.solve()
        except Exception as exc:  # noqa: BLE001 - any solver exception is a failed step
            return QPSolution("failed", None, math.nan, f"{type(exc).__name__}: {exc}",
                              math.nan, time.perf_counter() - t0, 0)
        if flag != 1:
            return self._finish_general(pa[:NP], flag, z, info, t0)
        w = self.V.dot(np.concatenate((z, pa)))
        nr = self.nr
        rr = w[:nr]
        res = float(rr[rr.argmax()]) if nr else -math.inf
        if not res <= self.half_tol:  # near or over the threshold, or not finite
            return self._finish_general(pa[:NP], flag, z, info, t0)
        if self.has_cost:
            v = w[nr:]
            J = float(v.dot(v))
        else:
            J = self.mpc.cost(self.mpc.data.expand(z), pa[:NP])
        dt = time.perf_counter() - t0
        H = np.zeros(self.n_full)
        H[self.free] = z
        return QPSolution("solved", H, J, self.optimal, res, dt,
                          int(info["iterations"]))

    def solve_deferred(self, p: np.ndarray) -> tuple[np.ndarray | None, float, int,
                                                      QPSolution | None]:
        """:meth:`solve` on p = [ζ̂(0); l̄; ŝ3] (length NP) with the check of a solution deferred.

        Everything :meth:`solve` does before DAQP's answer is done here, on the same data: the
        parameter-only rows (a step near or over their threshold goes to the general path) and
        DAQP's update and solve. Returns ``(z, solve_time, iterations, None)`` when DAQP reports
        an optimum: z is *provisionally* solved, and :meth:`verify_deferred` checks its rows and
        computes its cost after the run. Otherwise ``(None, solve_time, iterations, solution)``
        with the general path's verdict (as :meth:`solve` gives it).
        """
        y = self._y
        np.dot(self.S, p, out=y)
        y += self.c  # added after the product, as in solve: the same data, bit for bit
        pr = self._pr
        if self.has_param_rows and not pr[pr.argmax()] <= self.half_tol:
            sol = self.mpc._solve_general(p)  # near or over the threshold, or NaN
            return None, sol.solve_time, sol.iterations, sol
        t0 = time.perf_counter()
        try:
            self.model.update(f=self._f, bupper=self._bu, blower=self._bl)
            z, _fval, flag, info = self.model.solve()
        except Exception as exc:  # noqa: BLE001 - any solver exception is a failed step
            dt = time.perf_counter() - t0
            return None, dt, 0, QPSolution("failed", None, math.nan,
                                           f"{type(exc).__name__}: {exc}", math.nan, dt, 0)
        if flag != 1:
            sol = self._finish_general(p, flag, z, info, t0)
            return None, sol.solve_time, sol.iterations, sol
        return z, time.perf_counter() - t0, info["iterations"], None

    def verify_deferred(self, p: np.ndarray, z: np.ndarray) -> np.ndarray | None:
        """The check of the provisionally solved steps of a run (:meth:`solve_deferred`).

        Parameters
        ----------
        p : ndarray (m, NP)
            Their parameters.
        z : ndarray (m, n)
            DAQP's optimum at each.

        Returns
        -------
        ndarray (m,) or None
            The costs J when every row holds at every step with the margin :meth:`solve`
            requires for its fast verdict (half the tolerance); None otherwise — then the run
            must be repeated with :meth:`solve`. Rows and costs are evaluated in one product
            over the run. A row value differs from the per-step product by a rounding error,
            far inside the half-tolerance margin, so every step of a run that passes is one
            :meth:`solve` calls "solved". J is the same sum of squares of the same affine map
            of (z, p) as :meth:`solve`'s, its products grouped differently: it can differ in
            its last bits (a few ulps; :meth:`solve`'s own fused and general paths differ by
            as much), and it is a record only — no decision of the loop reads it.
        """
        m, n = z.shape
        zp = np.empty((m, n + NP + 1))
        zp[:, :n] = z
        zp[:, n:-1] = p
        zp[:, -1] = 1.0
        if m and self.nr and not (zp @ self.V_res.T).max() <= self.half_tol:
            return None  # over the margin, or NaN
        if self.has_cost:  # the factored cost ‖[Mz; Rc] z + [Mp; 0] p‖² of solve, all at once
            W = zp @ self.V_cost.T
            return np.einsum("ij,ij->i", W, W)
        mpc = self.mpc
        return np.array([mpc.cost(mpc.data.expand(z[j]), p[j]) for j in range(m)])

    def _finish_general(self, p: np.ndarray, flag: int, x: np.ndarray, info: dict,
                        t0: float) -> QPSolution:
        """The general path's verdict on this DAQP result (no second solve)."""
        mpc = self.mpc
        _q, b, _v, mp = mpc._split(p)
        text = self.names.get(int(flag), f"exitflag {int(flag)}")
        status = "solved" if flag == 1 else "infeasible" if flag == -1 else "failed"
        iters = int(info.get("iterations", 0))
        z = np.array(x, dtype=float) if status == "solved" else None
        if z is None or not np.isfinite(z).all():
            return QPSolution(status if status != "solved" else "failed", None, math.nan, text,
                              math.nan, time.perf_counter() - t0, iters)
        res = mpc._residual(z, b)
        if res > self.tol:
            status = "inaccurate"
            text = f"{text}; row residual {res:.2e} > {self.tol:.0e}"
        J = mpc._cost_free(z, p, mp)
        return QPSolution(status, mpc.data.expand(z), J, text, res, time.perf_counter() - t0,
                          iters)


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
    data, notes = qp_from_certificate(model, P=P, tightening=tightening, terminal=terminal,
                                      Q=Q, R=R, horizon=horizon, formulation=formulation,
                                      u_max=u_max)
    return MPCProblem(data, int(horizon), solver=solver, feas_tol=feas_tol,
                      solver_settings=solver_settings, formulation=formulation, notes=notes)
