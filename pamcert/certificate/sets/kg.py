"""The Kolmanovsky–Gilbert iteration for the maximal RPI subset of a symmetric polyhedron.

For y⁺ = A y + E w, |w_m| ≤ w̄_m, and X = {y : |P_k y| ≤ c_k} (pair rows P_k), the maximal
robust positively invariant subset of X is O_∞ = ∩_j O_j with O_0 = X and

    O_j = O_{j−1} ∩ {y : |P_k A^j y| ≤ c_k − Σ_{t<j} Σ_m w̄_m |P_k A^t E_m|}   (every k).

Only the new rows of iteration j are tested, against O_{j−1}: a new pair is *redundant* when a
box bound (Σ_i |v_i| box_i ≤ b) or a dual-verified LP bound over O_{j−1}
(:mod:`pamcert.certificate.sets.lp`) shows max v y ≤ b; by symmetry one LP decides the pair.
When every new pair is redundant, O_{j−1} = O_∞ (status "converged"). A pair found redundant
at iteration j stays redundant at every later iteration (O_{j−1} ⊆ {row} implies
O_j = X ∩ Pre(O_{j−1}) ⊆ Pre({row}) = {successor row}), so with ``skip_redundant`` it is not
tested again. Without it every pair is tested at every iteration: the set is the same, but a
successor that is redundant only with equality (no verified slack) is then kept as a row, so
the description can have a few more (redundant) rows. A negative right-hand
side empties the (symmetric) set: since the right-hand sides do not depend on the LPs, that
test runs first, over the iterations up to the cap, before any LP (status "empty"), and again
at each iteration as it is reached.

Rows whose image P_k A^j vanishes (norm ≤ 1e-13 of the base row's) have left the observable
state: they are dropped, and they empty the set only if their right-hand side is negative
beyond rounding (−1e-12 (1 + c_k)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pamcert.certificate.sets.lp import Backend, highs_backend
from pamcert.progress import StageProgress

__all__ = ["KGResult", "first_empty_iteration", "kolmanovsky_gilbert"]

Array = np.ndarray

_ZERO_ROW = 1e-13


@dataclass(frozen=True)
class KGResult:
    """Result of :func:`kolmanovsky_gilbert`.

    Attributes
    ----------
    status : {"converged", "empty", "cap"}
    iterations : int
        The iteration that converged / emptied the set, or the cap.
    added : tuple of (int, int, ndarray, float)
        The pairs added, in order: (iteration j, base pair k, unit row v, bound b), meaning
        |v y| ≤ b.
    lp_count : int
        LPs solved.
    naive_lp_count : int
        LPs of a naive implementation (every one-sided row, every iteration).
    empty_pair : int or None
        The base pair whose right-hand side went negative first (smallest at that iteration).
    empty_rhs : float or None
        That right-hand side.
    """

    status: str
    iterations: int
    added: tuple[tuple[int, int, Array, float], ...]
    lp_count: int
    naive_lp_count: int
    empty_pair: int | None = None
    empty_rhs: float | None = None


def _rhs_sequence(A: Array, P: Array, c: Array, E: Array, w: Array):
    """Yield (j, P A^j, c − Σ_{t<j} |P A^t E| w̄, zero-row mask, last increment), j = 1, 2, …."""
    base_sq = np.einsum("ij,ij->i", P, P)
    Ht = P.copy()
    acc = np.zeros(len(c))
    j = 0
    while True:
        j += 1
        inc = np.abs(Ht @ E) @ w
        acc = acc + inc
        Ht = Ht @ A
        zero = np.einsum("ij,ij->i", Ht, Ht) <= _ZERO_ROW**2 * base_sq
        yield j, Ht, c - acc, zero, inc


def _emptied(rhs: Array, zero: Array, c: Array) -> bool:
    return bool(np.any((rhs < 0) & ~zero) or np.any(rhs[zero] < -1e-12 * (1 + c[zero])))


def first_empty_iteration(A: Array, P: Array, c: Array, E: Array, w: Array,
                          max_iterations: int) -> tuple[int, int, float] | None:
    """(j, k, rhs): the first iteration ≤ ``max_iterations`` whose right-hand sides empty X.

    No LP: the right-hand sides c − Σ_{t<j} |P A^t E| w̄ depend on A, E, w̄ only. k is the pair
    with the smallest right-hand side at j. None when no iteration up to the cap empties it, or
    when the scan stops early because the remaining decrease looks negligible: every
    right-hand side exceeds 10 × its last increment × ρ/(1 − ρ) (ρ the spectral radius of A),
    a geometric estimate, not a proof — :func:`kolmanovsky_gilbert` tests every iteration's
    right-hand sides again, so an early stop can only cost LPs, never change the result.
    (X itself, j = 0, is the caller's to test: a negative c_k shows at j = 1 here.)
    """
    A = np.asarray(A, dtype=float)
    P = np.atleast_2d(np.asarray(P, dtype=float))
    c = np.asarray(c, dtype=float)
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    ratio = 10.0 * rho / (1.0 - rho) if rho < 1 else np.inf
    seq = _rhs_sequence(A, P, c, np.asarray(E, dtype=float), np.asarray(w, dtype=float))
    for j, _Ht, rhs, zero, inc in seq:
        if j > max_iterations:
            return None
        if _emptied(rhs, zero, c):
            k = int(np.argmin(rhs))
            return j, k, float(rhs[k])
        if np.all(rhs > ratio * inc):
            return None
    return None  # pragma: no cover (the generator never ends)


def kolmanovsky_gilbert(A: Array, P: Array, c: Array, E: Array, w: Array, box: Array, *,
                        max_iterations: int = 500, backend: Backend | None = None,
                        skip_redundant: bool = True, prescan: bool = True,
                        progress: StageProgress | None = None) -> KGResult:
    """O_∞ of {|P_k y| ≤ c_k} under y⁺ = A y + E w, |w| ≤ w̄ (see the module docstring).

    Parameters
    ----------
    A : ndarray (d, d)
    P : ndarray (m, d)
        Pair rows of X (each stands for ±P_k).
    c : ndarray (m,)
        Their bounds (≥ 0 for a non-empty X).
    E : ndarray (d, M)
    w : ndarray (M,)
        w̄ ≥ 0.
    box : ndarray (d,)
        X lies in |y_i| ≤ box_i (the caller guarantees it: the box rows are rows of X).
    max_iterations : int
    backend : Backend, optional
        LP back end (default: one incremental HiGHS model, rows added per iteration).
    skip_redundant : bool
        Do not test again a pair found redundant at an earlier iteration (fewer LPs, the same
        set; see the module docstring).
    prescan : bool
        Run the empty-set test over the iterations before any LP (:func:`first_empty_iteration`).
        Each iteration's right-hand sides are tested again when it is reached, so the result
        is the same without it; an empty set then costs the LPs of every iteration before.
    progress : callable, optional
        ``progress(iteration, None, "<one-sided rows> rows")`` after every iteration.

    Returns
    -------
    KGResult
        The set O_∞ (or O_cap) is X ∩ {|v y| ≤ b for every added (j, k, v, b)}.
    """
    A = np.asarray(A, dtype=float)
    P = np.atleast_2d(np.asarray(P, dtype=float))
    c = np.asarray(c, dtype=float)
    E = np.asarray(E, dtype=float)
    w = np.asarray(w, dtype=float)
    box = np.asarray(box, dtype=float)
    m = len(c)
    pairs = m
    empty = first_empty_iteration(A, P, c, E, w, max_iterations) if prescan else None
    if empty is not None:
        j, k, r = empty
        if progress is not None and j:
            progress(j, None, f"{2 * pairs} rows")
        return KGResult("empty", j, (), 0, 0, k, r)
    session = (backend or highs_backend)(np.vstack([P, -P]), np.concatenate([c, c]), box)
    dead = np.zeros(m, dtype=bool)
    added: list[tuple[int, int, Array, float]] = []
    naive = 0
    status, iterations = "cap", max_iterations
    for j, Ht, rhs, zero, _inc in _rhs_sequence(A, P, c, E, w):
        if j > max_iterations:
            break
        naive += 2 * (pairs + m)
        if _emptied(rhs, zero, c):  # always tested: the prescan may have stopped early
            k = int(np.argmin(rhs))
            if progress is not None:
                progress(j, None, f"{2 * pairs} rows")
            return KGResult("empty", j, (), session.count, naive, k, float(rhs[k]))
        dead |= zero
        new: list[tuple[int, int, Array, float]] = []
        for k in np.flatnonzero(~dead):
            nk = float(np.linalg.norm(Ht[k]))
            v, b = Ht[k] / nk, float(rhs[k]) / nk
            redundant = (float(np.abs(v) @ box) <= b
                         or session.maximize(v).upper <= b)
            dead[k] = redundant and skip_redundant
            if not redundant:
                new.append((j, int(k), v, b))
        if new:
            V = np.array([v for _, _, v, _ in new])
            bb = np.array([b for _, _, _, b in new])
            session.add_rows(np.vstack([V, -V]), np.concatenate([bb, bb]))
            added.extend(new)
            pairs += len(new)
        if progress is not None:
            progress(j, None, f"{2 * pairs} rows")
        if not new:
            status, iterations = "converged", j
            break
    return KGResult(status, iterations, tuple(added), session.count, naive)
