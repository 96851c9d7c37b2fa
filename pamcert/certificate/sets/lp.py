"""max cᵀy over a polyhedron inside a box, with a dual-verified upper bound.

The bound (weak duality made robust): for any multipliers λ ≥ 0 of the rows of H and
r = c − Hᵀλ, every y of {H y ≤ h} ∩ {|y_i| ≤ box_i} satisfies

    cᵀy = λᵀ H y + rᵀ y ≤ λᵀ h + Σ_i |r_i| box_i,

whatever the solver's accuracy or status; a relative 1e-12 of the magnitudes summed is added
for the rounding of these sums. A row is declared redundant only when this bound is at most
its right-hand side. A failed solve gives +inf (the row is kept: always safe).

Back ends: a *session* holds one LP region that grows by rows (``add_rows``) while the
objective changes (``maximize``). :class:`HighsSession` keeps one incremental ``highspy``
model (no model rebuild per LP, warm-started simplex); :class:`StatelessSession` wraps any
:data:`LPSolver` function (``scipy_lp``, ``daqp_lp``, or a test's own), which is solved from
scratch on every call. A :data:`Backend` is any callable ``backend(H, h, box) -> session``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Backend",
    "HighsSession",
    "LPMax",
    "LPSolver",
    "StatelessSession",
    "daqp_lp",
    "highs_backend",
    "lp_max",
    "scipy_lp",
    "stateless_backend",
    "verified_upper",
]

Array = np.ndarray

LPSolver = Callable[[Array, Array, Array, Array], tuple[str, "Array | None", "Array | None"]]
"""An LP function: ``solver(c, H, h, box) -> (status, y, dual)`` for max cᵀy over
{H y ≤ h, |y_i| ≤ box_i}; status "optimal", "infeasible" or "failed"; ``dual`` ≥ 0 are the
multipliers of the rows of H (only used to *verify* a bound, so any accuracy is safe)."""


@dataclass(frozen=True)
class LPMax:
    """Result of :func:`lp_max` / a session's ``maximize``.

    Attributes
    ----------
    value : float
        cᵀy at the solver's point (−inf: infeasible; nan: failed).
    upper : float
        Verified upper bound of max cᵀy over the set (−inf: infeasible; +inf: not verified).
    x : ndarray or None
        The solver's point.
    """

    value: float
    upper: float
    x: Array | None


def verified_upper(c: Array, H: Array, h: Array, box: Array, dual: Array) -> float:
    """λᵀh + Σ|r_i| box_i (r = c − Hᵀλ, λ = max(dual, 0)) plus the rounding allowance."""
    y = np.maximum(np.asarray(dual, dtype=float), 0.0)
    r = c - H.T @ y
    upper = float(y @ h) + float(np.abs(r) @ box)
    return upper + 1e-12 * (float(np.abs(y) @ np.abs(h)) + abs(upper))


def _result(status: str, x: Array | None, dual: Array | None, c: Array, H: Array, h: Array,
            box: Array) -> LPMax:
    if status == "infeasible":
        return LPMax(-math.inf, -math.inf, None)
    if status != "optimal" or dual is None or x is None:
        return LPMax(math.nan, math.inf, None)
    return LPMax(float(c @ x), verified_upper(c, H, h, box, dual), x)


def scipy_lp(c: Array, H: Array, h: Array, box: Array) -> tuple[str, Array | None,
                                                                 Array | None]:
    """:data:`LPSolver` with scipy's ``linprog(method="highs")`` (rebuilds the model per LP)."""
    from scipy.optimize import linprog

    bounds = [(-float(b), float(b)) for b in box]
    res = linprog(-c, A_ub=H, b_ub=h, bounds=bounds, method="highs")
    if res.status == 2:
        return "infeasible", None, None
    if res.status != 0:
        return "failed", None, None
    return "optimal", res.x, np.maximum(-res.ineqlin.marginals, 0.0)


def daqp_lp(c: Array, H: Array, h: Array, box: Array) -> tuple[str, Array | None,
                                                                Array | None]:
    """:data:`LPSolver` with DAQP (proximal iterations; multipliers polished on the active rows).

    DAQP's multipliers satisfy Hᵀλ = c only to ~1e-6; they are polished by least squares on
    the active rows (kept when nonnegative), which makes the verified bound tight.
    """
    import daqp

    d, m = H.shape[1], H.shape[0]
    x, _f, flag, info = daqp.solve(np.zeros((d, d)), -np.asarray(c, dtype=float),
                                   np.ascontiguousarray(H, dtype=float),
                                   np.concatenate([box, h]),
                                   np.concatenate([-box, np.full(m, -1e30)]))
    if flag == -1:
        return "infeasible", None, None
    if flag not in (1, 2):
        return "failed", None, None
    lam = np.maximum(np.asarray(info["lam"], dtype=float)[d:], 0.0)
    act = np.flatnonzero(lam > 0)
    if 0 < len(act) <= d:
        Ha = H[act]
        try:  # square: exact multipliers; fewer rows: normal equations (a polish only)
            y_act = (np.linalg.solve(Ha.T, c) if len(act) == d
                     else np.linalg.solve(Ha @ Ha.T, Ha @ c))
        except np.linalg.LinAlgError:
            y_act = -np.ones(1)
        if np.all(y_act >= 0):
            lam = np.zeros(m)
            lam[act] = y_act
    return "optimal", np.asarray(x, dtype=float), lam


def lp_max(c: Array, H: Array, h: Array, box: Array, solver: LPSolver | None = None) -> LPMax:
    """max cᵀy over {H y ≤ h} (a set inside |y_i| ≤ box_i) with a dual-verified upper bound.

    One LP solved from scratch (default :func:`scipy_lp`); for many LPs over one growing region
    use a session (:func:`highs_backend`).
    """
    c = np.asarray(c, dtype=float)
    status, x, y = (solver or scipy_lp)(c, H, h, box)
    return _result(status, x, y, c, H, h, box)


class StatelessSession:
    """A growing LP region solved from scratch by an :data:`LPSolver` at every ``maximize``."""

    def __init__(self, solver: LPSolver, H: Array, h: Array, box: Array) -> None:
        self.solver = solver
        self.box = np.asarray(box, dtype=float)
        self._H = [np.atleast_2d(np.asarray(H, dtype=float))]
        self._h = [np.asarray(h, dtype=float).ravel()]
        self.count = 0

    def add_rows(self, H: Array, h: Array) -> None:
        """Append rows H y ≤ h to the region."""
        if len(h):
            self._H.append(np.atleast_2d(np.asarray(H, dtype=float)))
            self._h.append(np.asarray(h, dtype=float).ravel())

    def rows(self) -> tuple[Array, Array]:
        """The region's rows (H, h)."""
        return np.vstack(self._H), np.concatenate(self._h)

    def maximize(self, c: Array) -> LPMax:
        """max cᵀy over the region, verified."""
        self.count += 1
        H, h = self.rows()
        return lp_max(c, H, h, self.box, self.solver)


class HighsSession:
    """One incremental ``highspy`` model: rows are added, the objective changes.

    Columns carry the box as bounds (the region lies in it, so they change no optimum; they
    keep every LP bounded); the row multipliers feed :func:`verified_upper`.
    """

    def __init__(self, H: Array, h: Array, box: Array) -> None:
        import highspy

        self._hs = highspy
        self.box = np.asarray(box, dtype=float)
        d = len(self.box)
        self._idx = np.arange(d, dtype=np.int32)
        m = highspy.Highs()
        m.setOptionValue("output_flag", False)
        m.addVars(d, -self.box, self.box)
        m.changeObjectiveSense(highspy.ObjSense.kMaximize)
        self._model = m
        self._H: list[Array] = []
        self._h: list[Array] = []
        self._cache: tuple[Array, Array] | None = None
        self.count = 0
        self.add_rows(H, h)

    def add_rows(self, H: Array, h: Array) -> None:
        """Append rows H y ≤ h to the model."""
        H = np.atleast_2d(np.asarray(H, dtype=float))
        h = np.asarray(h, dtype=float).ravel()
        k, d = H.shape
        if not k:
            return
        self._model.addRows(k, np.full(k, -self._hs.kHighsInf), h, k * d,
                            np.arange(0, k * d, d, dtype=np.int32), np.tile(self._idx, k),
                            np.ascontiguousarray(H).ravel())
        self._H.append(H)
        self._h.append(h)
        self._cache = None

    def rows(self) -> tuple[Array, Array]:
        """The region's rows (H, h), in the model's order."""
        if self._cache is None:
            self._cache = (np.vstack(self._H), np.concatenate(self._h))
        return self._cache

    def maximize(self, c: Array) -> LPMax:
        """max cᵀy over the region, verified from the row duals."""
        self.count += 1
        c = np.asarray(c, dtype=float)
        m = self._model
        m.changeColsCost(len(c), self._idx, c)
        m.run()
        st = m.getModelStatus()
        H, h = self.rows()
        if st == self._hs.HighsModelStatus.kInfeasible:
            return _result("infeasible", None, None, c, H, h, self.box)
        if st != self._hs.HighsModelStatus.kOptimal:
            return _result("failed", None, None, c, H, h, self.box)
        sol = m.getSolution()
        return _result("optimal", np.asarray(sol.col_value), np.asarray(sol.row_dual),
                       c, H, h, self.box)


Backend = Callable[[Array, Array, Array], "HighsSession | StatelessSession"]
"""``backend(H, h, box) -> session`` with ``add_rows(H, h)``, ``maximize(c) -> LPMax``,
``rows()`` and ``count`` (LPs solved)."""


def highs_backend(H: Array, h: Array, box: Array) -> HighsSession:
    """:data:`Backend` of one incremental HiGHS model (the default)."""
    return HighsSession(H, h, box)


def stateless_backend(solver: LPSolver) -> Backend:
    """:data:`Backend` that solves every LP from scratch with ``solver``."""
    def open_session(H: Array, h: Array, box: Array) -> StatelessSession:
        return StatelessSession(solver, H, h, box)
    return open_session
