"""The simulation's test of the local bound (docs/derivation.md §15): entry into O and after.

:class:`LocalBoundTest` is what a run needs of the certificate's
:class:`~pamcert.certificate.local_bound.LocalBoundResult`: the polytope O = {G x ≤ g} (the
maximal RPI subset, for the linear loop, of the region where every QP row is inactive) and
the nonincreasing transient bounds B_k of every tracking quantity (q̄ level). A run records
x(i) = [ζ(i); l(i−1); l(i−2)] of the *true* ζ; :func:`local_bound_metrics` finds the first
step in O (exact polytope test; from step 3 on, when the ε1 history is measured rather than
the virtual past), then checks that every later step is in O (to :data:`MEMBERSHIP_TOL`) and
that every later |quantity| is within its transient bound B_{i−entry}.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcert.jsonutil import finite_or_none

__all__ = [
    "FIRST_TESTED_STEP",
    "MEMBERSHIP_TOL",
    "LocalBoundMetrics",
    "LocalBoundTest",
    "local_bound_metrics",
    "state_history",
]

MEMBERSHIP_TOL = 1e-6
"""Accepted excess of a row of O (or of a transient bound) after entry, relative to
1 + |bound|: the QP is solved to about 1e-8, so the MPC is the linear law up to that."""

FIRST_TESTED_STEP = 3
"""Entry is searched from this step on: before it the MPC's ε1(i−1..i−3) are the virtual past
of docs/derivation.md §9, not measured values."""


@dataclass(frozen=True)
class LocalBoundTest:
    """O and the transient bounds, for the runs of one design (picklable).

    Attributes
    ----------
    G, g : ndarray
        O = {x : G x ≤ g}, x = [ζ; l̄] ∈ R¹⁴.
    directions : dict of str to ndarray (14,)
        The tracking quantities (:data:`~pamcert.certificate.local_bound.TRACKING_DIRECTIONS`).
    transient : dict of str to ndarray
        B_k, k = 0..K (B_K for every later k).
    bounds : dict of str to float
        h_F of each quantity at the q̄ level (the limit of B_k).
    bounds_settled : dict of str to float
        h_F at the q̄_ss level.
    """

    G: np.ndarray
    g: np.ndarray
    directions: dict[str, np.ndarray]
    transient: dict[str, np.ndarray]
    bounds: dict[str, float]
    bounds_settled: dict[str, float]

    @classmethod
    def of(cls, result: Any) -> LocalBoundTest | None:
        """From a LocalBoundResult (None when O is missing or the bound is not claimed)."""
        from pamcert.certificate.local_bound import tracking_directions, transient_bounds

        if result is None or not result.invariant:
            return None
        o = result.polytope
        if o is None or o.status != "converged" or o.n_past:
            return None
        tr = transient_bounds(result)
        return cls(G=np.asarray(o.G, dtype=float), g=np.asarray(o.g, dtype=float),
                   directions=tracking_directions(result.law.n_x, list(tr)),
                   transient=tr, bounds=dict(result.levels["q_max"].tracking),
                   bounds_settled=dict(result.levels["q_ss"].tracking))

    def inside(self, x: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Per row of ``x`` (n, 14): G x ≤ g + tol (1 + |g|)."""
        return np.all(x @ self.G.T <= self.g + tol * (1.0 + np.abs(self.g)), axis=1)


@dataclass(frozen=True)
class LocalBoundMetrics:
    """The run against the local bound (``"local_bound"`` in the run's JSON metrics).

    Attributes
    ----------
    entry_step, entry_time : int or None, float or None
        First step (from :data:`FIRST_TESTED_STEP`) with x(i) ∈ O.
    steps_after_entry : int
    exits : int
        Steps after entry with x(i) ∉ O (beyond :data:`MEMBERSHIP_TOL`); 0 is the claim.
    first_exit_step : int or None
    worst_row_excess : float or None
        max over steps after entry and rows of (G x − g)/(1 + |g|) (≤ 0: inside).
    transient_violations : int
        (step, quantity) pairs after entry with |q| > B_k (beyond the tolerance).
    worst_ratio : float or None
        max |q(i)| / B_{i−entry} over steps after entry and quantities (≤ 1 holds).
    worst_quantity, worst_step : str or None, int or None
    max_after_entry : dict of str to float
        Largest |quantity| from the entry on.
    max_settled : dict of str to float
        Largest |quantity| from K steps after the entry on, K the length of its transient
        bound (where B_K ≤ (1 + 1e-3) h_F): the number comparable with the local bound.
    bounds : dict of str to float
        h_F at the q̄ level, for the table.
    """

    entry_step: int | None
    entry_time: float | None
    steps_after_entry: int
    exits: int
    first_exit_step: int | None
    worst_row_excess: float | None
    transient_violations: int
    worst_ratio: float | None
    worst_quantity: str | None
    worst_step: int | None
    max_after_entry: dict[str, float]
    bounds: dict[str, float]
    max_settled: dict[str, float] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-native."""
        return {
            "entry_step": self.entry_step,
            "entry_time": self.entry_time,
            "steps_after_entry": self.steps_after_entry,
            "exits": self.exits,
            "first_exit_step": self.first_exit_step,
            "worst_row_excess": finite_or_none(self.worst_row_excess),
            "transient_violations": self.transient_violations,
            "worst_ratio": finite_or_none(self.worst_ratio),
            "worst_quantity": self.worst_quantity,
            "worst_step": self.worst_step,
            "max_after_entry": {k: finite_or_none(v) for k, v in self.max_after_entry.items()},
            "bounds": {k: finite_or_none(v) for k, v in self.bounds.items()},
            "max_settled": {k: finite_or_none(v) for k, v in self.max_settled.items()},
        }


def state_history(zeta: np.ndarray, l_hist: np.ndarray) -> np.ndarray:
    """x(i) = [ζ(i); l(i−1); l(i−2)] (n, 14) with l(−1) = l(−2) = 0 (the MPC's start)."""
    n = zeta.shape[0]
    lp = np.vstack([np.zeros((2, l_hist.shape[1])), l_hist])
    return np.hstack([zeta, lp[1:n + 1], lp[0:n]])


def local_bound_metrics(test: LocalBoundTest, x: np.ndarray, *, T: float, last: int
                        ) -> LocalBoundMetrics:
    """Entry into O, exits after it and the transient bounds on a run's x (n, 14).

    Parameters
    ----------
    test : LocalBoundTest
    x : ndarray (n, 14)
        :func:`state_history` of the true ζ and the applied l.
    T : float
    last : int
        Steps simulated (the rest is undefined).
    """
    x = np.asarray(x, dtype=float)[:last]
    ok = np.all(np.isfinite(x), axis=1)
    strict = test.inside(np.where(ok[:, None], x, 0.0)) & ok
    strict[:FIRST_TESTED_STEP] = False
    hits = np.flatnonzero(strict)
    names = list(test.directions)
    if not len(hits):
        return LocalBoundMetrics(None, None, 0, 0, None, None, 0, None, None, None,
                                 {}, dict(test.bounds))
    j = int(hits[0])
    xa = x[j:]
    excess = (xa @ test.G.T - test.g) / (1.0 + np.abs(test.g))
    row_ex = np.where(np.isfinite(excess), excess, np.inf).max(axis=1)
    outside = row_ex > MEMBERSHIP_TOL
    exits = int(outside.sum())
    first_exit = int(j + np.flatnonzero(outside)[0]) if exits else None
    k = np.arange(len(xa))
    worst_ratio, worst_q, worst_step, viol = -math.inf, None, None, 0
    max_after: dict[str, float] = {}
    settled: dict[str, float] = {}
    for name in names:
        vals = np.abs(xa @ test.directions[name])
        B = test.transient[name]
        Bk = B[np.minimum(k, len(B) - 1)]
        max_after[name] = float(np.nanmax(vals)) if np.any(np.isfinite(vals)) else math.nan
        late = vals[len(B) - 1:]
        if late.size and np.any(np.isfinite(late)):
            settled[name] = float(np.nanmax(late))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.isfinite(Bk), vals / Bk, 0.0)
        ratio = np.where(np.isfinite(vals), ratio, np.inf)
        viol += int(np.sum(vals > Bk * (1.0 + MEMBERSHIP_TOL) + 1e-15))
        i_max = int(np.argmax(ratio))
        if ratio[i_max] > worst_ratio:
            worst_ratio, worst_q, worst_step = float(ratio[i_max]), name, j + i_max
    return LocalBoundMetrics(
        entry_step=j, entry_time=j * T, steps_after_entry=int(len(xa)), exits=exits,
        first_exit_step=first_exit, worst_row_excess=float(row_ex.max()),
        transient_violations=viol, worst_ratio=worst_ratio, worst_quantity=worst_q,
        worst_step=worst_step, max_after_entry=max_after, bounds=dict(test.bounds),
        max_settled=settled)
