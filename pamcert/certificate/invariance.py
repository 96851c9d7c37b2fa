"""Support functions and robust positively invariant sets of x⁺ = A x + (bounded disturbance).

The generic machinery of the local bound (docs/derivation.md §15), on arrays given as
arguments (no design, no model):

- :class:`Disturbance` — bounded, possibly filtered disturbances Σ_t E_t w(i−t), |w_m| ≤ w̄_m;
- :func:`mrpi_support` — rigorous upper bounds of the support function h_F(g) of the minimal
  RPI set F = ⊕_{j≥0} A^j W: the exact support sums truncated at N terms plus a *proven*
  geometric tail bound (the proof is in its docstring) and a relative rounding margin;
  :func:`finite_support` — the k-step reachable sets F_k exactly;
- :func:`rakovic_support` — the (1 − α)⁻¹ outer bound of Raković, Kerrigan, Kouramas and
  Mayne (2005) with α and s chosen automatically (reported for comparison);
- :func:`maximal_rpi` — the maximal RPI subset O of a polyhedron {H x ≤ h}
  (Kolmanovsky–Gilbert iteration in the observable subspace, redundancy by dual-verified LP
  bounds from the kernel of :mod:`pamcert.certificate.sets`, HiGHS or DAQP back end);
- :func:`transient_bound` — |g x(j+k)| ≤ max_{x∈O} |g A^k x| + h_{F_k}(g) after x(j) ∈ O.

Soundness: the support bounds are rigorous in exact arithmetic; floating-point rounding of the
matrix powers and sums is covered by :data:`ROUNDING_MARGIN` (relative), about 10⁴ times the
error measured against extended precision for the certified example (tests/test_local_bound.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pamcert.certificate.sets.kg import kolmanovsky_gilbert
from pamcert.certificate.sets.lp import (
    Backend,
    LPSolver,
    daqp_lp,
    highs_backend,
    lp_max,
    scipy_lp,
    stateless_backend,
)

__all__ = [
    "ROUNDING_MARGIN",
    "Disturbance",
    "LPSolver",
    "RPIPolytope",
    "RakovicBound",
    "SupportBound",
    "augment",
    "daqp_lp",
    "finite_support",
    "impulse_coefficients",
    "lp_max",
    "maximal_rpi",
    "mrpi_support",
    "observable_basis",
    "rakovic_support",
    "scipy_lp",
    "stack_disturbances",
    "transient_bound",
]

Array = np.ndarray

ROUNDING_MARGIN = 1e-9
"""Relative margin added to every support bound for floating-point rounding (see module doc)."""

# ------------------------------------------------------------------------------------------
# disturbances
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Disturbance:
    """A bounded, possibly filtered, additive disturbance of x⁺ = A x + ….

    The disturbance enters as

        x(i+1) = A x(i) + Σ_{t=0}^{T'} E_t w(i−t),    |w_m(i)| ≤ w̄_m  (every m, every i),

    with the components of w and the successive steps independent. A plain ("scalar")
    disturbance has one tap (T' = 0); a *grouped* one (docs/derivation.md §13: Δd and η1
    enter the lifted model as J0 w(i) + J1 w(i−1) + J2 w(i−2)) has one matrix per delay, and
    its exact support couples the taps of the same w(m) instead of treating them as
    independent inputs.

    Attributes
    ----------
    taps : tuple of ndarray, each (n, m)
        E_0, …, E_{T'} (E_t multiplies w(i−t)).
    w_max : ndarray (m,)
        Bounds w̄ ≥ 0.
    name : str
    """

    taps: tuple[Array, ...]
    w_max: Array
    name: str = "w"

    def __post_init__(self) -> None:
        taps = tuple(np.atleast_2d(np.asarray(E, dtype=float).T).T for E in self.taps)
        if not taps:
            raise ValueError("a disturbance needs at least one tap")
        shapes = {E.shape for E in taps}
        if len(shapes) != 1:
            raise ValueError(f"taps of {self.name!r} have different shapes {sorted(shapes)}")
        w = np.atleast_1d(np.asarray(self.w_max, dtype=float)).ravel()
        if w.shape != (taps[0].shape[1],):
            raise ValueError(f"w_max of {self.name!r} has {w.size} entries, the taps "
                             f"{taps[0].shape[1]} columns")
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError(f"w_max of {self.name!r} must be finite and >= 0")
        object.__setattr__(self, "taps", taps)
        object.__setattr__(self, "w_max", w)

    @classmethod
    def scalar(cls, direction: Array, bound: float, name: str = "w") -> Disturbance:
        """One scalar disturbance E w, |w| ≤ bound (``direction`` of shape (n,))."""
        return cls((np.asarray(direction, dtype=float).reshape(-1, 1),), np.array([bound]),
                   name)

    @classmethod
    def independent(cls, directions: Array, bounds: Array, name: str = "w") -> Disturbance:
        """Several independent scalar disturbances Σ_k E_k w_k, |w_k| ≤ w̄_k.

        ``directions`` is (n, K) with column k = E_k, ``bounds`` is (K,).
        """
        return cls((np.asarray(directions, dtype=float),), np.asarray(bounds, dtype=float),
                   name)

    @classmethod
    def grouped(cls, taps: Sequence[Array], bound: float | Array,
                name: str = "w") -> Disturbance:
        """A filtered disturbance Σ_t E_t w(i−t) (``taps[t]`` is (n,) or (n, m))."""
        taps = tuple(np.atleast_2d(np.asarray(E, dtype=float).T).T for E in taps)
        m = taps[0].shape[1]
        return cls(taps, np.broadcast_to(np.asarray(bound, dtype=float), (m,)).copy(), name)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.taps[0].shape[0]

    @property
    def m(self) -> int:
        """Number of components of w."""
        return self.taps[0].shape[1]

    @property
    def memory(self) -> int:
        """T' (number of delayed taps)."""
        return len(self.taps) - 1

    def scaled(self, factor: float, name: str | None = None) -> Disturbance:
        """The same disturbance with w̄ multiplied by ``factor``."""
        return Disturbance(self.taps, self.w_max * float(factor), name or self.name)


def stack_disturbances(disturbances: Sequence[Disturbance], n: int
                       ) -> tuple[list[Array], Array, int]:
    """Taps of all disturbances side by side: (taps[t] (n, M), w̄ (M,), T'max)."""
    if not disturbances:
        raise ValueError("no disturbance given")
    for d in disturbances:
        if d.n != n:
            raise ValueError(f"disturbance {d.name!r} has dimension {d.n}, the system {n}")
    tmax = max(d.memory for d in disturbances)
    taps = []
    for t in range(tmax + 1):
        taps.append(np.column_stack([d.taps[t] if t <= d.memory else np.zeros((n, d.m))
                                     for d in disturbances]))
    w = np.concatenate([d.w_max for d in disturbances])
    return taps, w, tmax


def impulse_coefficients(A: Array, disturbances: Sequence[Disturbance], count: int
                         ) -> tuple[Array, Array]:
    """C_j = Σ_{t ≤ min(j, T')} A^{j−t} E_t for j < ``count``: array (count, n, M), and w̄.

    x(k) = Σ_{j<k} C_j w(k−1−j) from x(0) = 0 and w(i) = 0 for i < 0, so the finite-horizon
    support is h_{F_k}(g) = Σ_{j<k} Σ_m w̄_m |g C_j e_m|. For j ≥ T', C_{j+1} = A C_j.
    """
    A = np.asarray(A, dtype=float)
    taps, w, tmax = stack_disturbances(disturbances, A.shape[0])
    out = np.empty((count, A.shape[0], len(w)))
    Cj = taps[0]
    for j in range(count):
        out[j] = Cj
        Cj = A @ Cj + (taps[j + 1] if j + 1 <= tmax else 0.0)
    return out, w


# ------------------------------------------------------------------------------------------
# 2. support function of the minimal RPI set: exact sums + rigorous tail
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SupportBound:
    """Upper bounds of h_F(g) for the mRPI set F of a disturbance (see :func:`mrpi_support`).

    Attributes
    ----------
    directions : ndarray (r, n)
    partial : ndarray (r,)
        S_N(g) = Σ_{j<N} Σ_m w̄_m |g C_j e_m| (a lower bound of h_F(g)).
    tail : ndarray (r,)
        Proven bound of Σ_{j≥N}: ‖g‖₁ · a/(1−a) · Σ_{i=N−L}^{N−1} ν_i with
        ν_i = Σ_m w̄_m ‖C_i e_m‖_∞.
    upper : ndarray (r,)
        (partial + tail)(1 + rounding_margin): the bound used for the claim.
    terms : int
        N, the number of exact terms.
    block_length : int
        L = 2^i, with a = ‖A^L‖_∞ ≤ 1/2.
    contraction : float
        a (floating point; its rounding is covered by ``rounding_margin``).
    tail_factor : float
        a/(1−a) Σ_{i=N−L}^{N−1} ν_i (the tail per unit ‖g‖₁).
    converged : bool
        Every tail ≤ rtol·partial + atol (otherwise ``max_terms`` was reached; the bound is
        still valid, only less tight).
    rounding_margin : float
    method : str
    """

    directions: Array
    partial: Array
    tail: Array
    upper: Array
    terms: int
    block_length: int
    contraction: float
    tail_factor: float
    converged: bool
    rounding_margin: float
    method: str = "exact support sums + geometric tail bound"

    def value(self, g: Array) -> float:
        """The bound for a direction that is one of ``directions`` (exact match)."""
        g = np.asarray(g, dtype=float)
        hit = np.flatnonzero(np.all(self.directions == g, axis=1))
        if not len(hit):
            raise KeyError("direction not among the computed ones")
        return float(self.upper[hit[0]])


def mrpi_support(A: Array, disturbances: Sequence[Disturbance], directions: Array, *,
                 rtol: float = 1e-12, atol: float = 0.0, max_terms: int = 1_000_000,
                 rounding_margin: float = ROUNDING_MARGIN) -> SupportBound:
    """Rigorous upper bounds of the support function of the minimal RPI set.

    For x⁺ = A x + Σ_t E_t w(i−t) (:class:`Disturbance`, several stacked side by side) the
    minimal RPI set is the closure F of ⊕_{j≥0} C_j W with C_j the impulse coefficients of
    :func:`impulse_coefficients`, W the box |w_m| ≤ w̄_m: the closure of the set of states
    reachable from the origin. For plain disturbances A F ⊕ E W ⊆ F (F is RPI and contained in
    every closed RPI set); for filtered ones F is the x-projection of the mRPI set of the
    augmented state of :func:`augment` (invariance holds for ξ = [x; past w]). In both cases

        h_F(g) = Σ_{j≥0} Σ_m w̄_m |g C_j e_m|                                    (1)

    (support of a Minkowski sum = sum of supports; of a segment [−w̄, w̄]·c = w̄ |g c|). For a
    filtered disturbance, (1) is the exact grouped support of docs/derivation.md §13 on the
    infinite horizon: the coefficient of w(m) at lag j collects all taps.

    The series and its proven tail are :func:`pamcert.certificate.support.infinite_sum` (the
    one implementation; its docstring has the proof): with p = 2^i and a = ‖A^p‖_∞ ≤ 1/2,
    after N terms the rest is at most ‖g‖₁ · a/(1−a) · Σ_{last p terms} Σ_m w̄_m ‖C_i e_m‖_∞.
    So S_N(g) ≤ h_F(g) ≤ S_N(g) + tail; the sums run until every tail ≤ rtol·S_N(g) + atol (or
    ``max_terms``); the tail is always *added*, so the result is an upper bound whether or not
    it converged. Finally (partial + tail) is multiplied by 1 + ``rounding_margin`` (floating
    point).

    Parameters
    ----------
    A : ndarray (n, n)
        Schur matrix (A_cl).
    disturbances : sequence of Disturbance
    directions : ndarray (r, n) or (n,)
        The g's (rows).
    rtol, atol : float
        Stop when every tail ≤ rtol·partial + atol.
    max_terms : int
        Cap on N.
    rounding_margin : float

    Returns
    -------
    SupportBound

    Raises
    ------
    ValueError
        A is not Schur.

    Notes
    -----
    The mRPI set of an interval disturbance is symmetric, h_F(−g) = h_F(g), so |g x| ≤ h_F(g)
    on F.
    """
    from pamcert.certificate.support import infinite_sum

    A = np.asarray(A, dtype=float)
    G = np.atleast_2d(np.asarray(directions, dtype=float))
    taps, w, _tmax = stack_disturbances(disturbances, A.shape[0])
    res = infinite_sum(A, G, taps, w, rtol=rtol, atol=atol, max_terms=max_terms)
    tail_factor = res.alpha / (1.0 - res.alpha) * res.window
    upper = (res.partial + res.tail) * (1.0 + rounding_margin)
    return SupportBound(directions=G, partial=res.partial, tail=res.tail, upper=upper,
                        terms=res.terms, block_length=res.block, contraction=res.alpha,
                        tail_factor=tail_factor, converged=res.converged,
                        rounding_margin=rounding_margin)


def finite_support(A: Array, disturbances: Sequence[Disturbance], directions: Array,
                   horizon: int) -> Array:
    """h_{F_k}(g) for k = 0..horizon: array (horizon+1, r), exact (no tail).

    F_k = {x(k) : x(0) = 0, w(i) = 0 for i < 0, |w_m(i)| ≤ w̄_m}, the k-step reachable set;
    h_{F_k}(g) = Σ_{j<k} Σ_m w̄_m |g C_j e_m| (:func:`pamcert.certificate.support.finite_sum`,
    the one implementation).
    """
    from pamcert.certificate.support import finite_sum

    A = np.asarray(A, dtype=float)
    taps, w, _tmax = stack_disturbances(disturbances, A.shape[0])
    return finite_sum(A, directions, taps, w, horizon)


# ------------------------------------------------------------------------------------------
# 2b. the Raković (1 − α)⁻¹ form, for comparison
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RakovicBound:
    """h_F(g) ≤ h_{pre}(g) + (1 − α)⁻¹ h_{F'_s}(g) (see :func:`rakovic_support`).

    Attributes
    ----------
    s : int
    alpha : float
        α with A^s F'_s ⊆ α F'_s (up to ``residual``).
    upper : ndarray (r,)
    candidates : tuple of (int, float)
        The (s, α) pairs tried.
    residual : float
        Relative residual of the containment certificate A^s G_s = G_s Γ (floating point;
        nonzero because the reachable subspace is found numerically). Not rigorous: this form
        is reported for comparison only.
    rank : int
        Dimension of the reachable subspace (numerical rank of G_s).
    """

    s: int
    alpha: float
    upper: Array
    candidates: tuple[tuple[int, float], ...]
    residual: float
    rank: int
    method: str = "Rakovic et al. 2005 (1-alpha)^-1 form, comparison only"


def rakovic_support(A: Array, disturbances: Sequence[Disturbance], directions: Array, *,
                    accuracy: float = 1e-3, s_start: int | None = None, s_step: int = 10,
                    s_max: int = 2000, rank_rtol: float = 1e-10) -> RakovicBound:
    """The (1 − α)⁻¹ outer bound of Raković, Kerrigan, Kouramas, Mayne (2005), α and s automatic.

    Raković et al. require A^s W ⊆ α W, which no α < 1 satisfies when W is lower-dimensional
    (a segment D_ζ·[−q̄, q̄] in R¹⁴: A^s D is not parallel to D). The same argument works with
    the s-step set F'_s = ⊕_{j<s} A^j W' in place of W: if A^s F'_s ⊆ α F'_s then
    F' = ⊕_{q≥0} A^{qs} F'_s ⊆ ⊕_q α^q F'_s = (1 − α)⁻¹ F'_s (F'_s convex, 0 ∈ F'_s), so

        h_{F'}(g) ≤ (1 − α)⁻¹ h_{F'_s}(g) = (1 − α)⁻¹ Σ_{j<s} Σ_m |g A^j W'_m|.

    F'_s is the zonotope G_s B∞ (generators G_s = [W', A W', …, A^{s−1} W']). Containment
    A^s G_s B∞ ⊆ α G_s B∞ holds if A^s G_s = G_s Γ with max_i Σ_j |Γ_ij| ≤ α (then
    A^s G_s ξ = G_s (Γ ξ) with ‖Γ ξ‖∞ ≤ α). Γ is the minimum-Frobenius-norm solution on the
    reachable subspace (G_s = U Σ Vᵀ, rank r, Γ = V Σ⁻¹ Uᵀ A^s G_s); the subspace is
    A-invariant once it stops growing, and the equation's residual is reported.

    A filtered disturbance (memory T') is first made plain: C_j = A^{j−T'} C_{T'} for j ≥ T',
    so F = ⊕_{j<T'} C_j W ⊕ F' with W' = C_{T'} W; the first part is added exactly.

    s runs from ``s_start`` (default 2 n) in steps of ``s_step`` until
    α/(1 − α) ≤ ``accuracy`` (the overbound relative to h_{F'_s} ≤ h_F).
    """
    A = np.asarray(A, dtype=float)
    G = np.atleast_2d(np.asarray(directions, dtype=float))
    n = A.shape[0]
    taps, w, tmax = stack_disturbances(disturbances, n)
    Cs, _ = impulse_coefficients(A, disturbances, tmax + 1)
    pre = np.zeros(G.shape[0])
    for j in range(tmax):
        pre += np.abs(G @ Cs[j]) @ w
    Wp = Cs[tmax] * w  # generators of W' (columns scaled by w̄)
    s = int(s_start or 2 * n)
    cands: list[tuple[int, float]] = []
    best = None
    gens = [Wp]  # W', A W', A² W', … (extended as s grows)
    while s <= s_max:
        while len(gens) < 2 * s:
            gens.append(A @ gens[-1])
        Gs = np.hstack(gens[:s])
        AsG = np.hstack(gens[s: 2 * s])  # A^s G_s
        U, sv, Vt = np.linalg.svd(Gs, full_matrices=False)
        r = int(np.sum(sv > rank_rtol * sv[0]))
        U, sv, Vt = U[:, :r], sv[:r], Vt[:r]
        UtA = U.T @ AsG
        resid = float(np.linalg.norm(AsG - U @ UtA) / max(np.linalg.norm(AsG), 1e-300))
        Gamma = Vt.T @ (UtA / sv[:, None])
        alpha = float(np.max(np.sum(np.abs(Gamma), axis=1)))
        cands.append((s, alpha))
        if alpha < 1.0:
            hs = np.sum(np.abs(G @ Gs), axis=1)
            up = pre + hs / (1.0 - alpha)
            best = (s, alpha, up, resid, r)
            if alpha / (1.0 - alpha) <= accuracy:
                break
        s += s_step
    if best is None:
        raise ValueError(f"no s <= {s_max} gave alpha < 1")
    s, alpha, up, resid, r = best
    return RakovicBound(s=s, alpha=alpha, upper=up, candidates=tuple(cands), residual=resid,
                        rank=r)


# ------------------------------------------------------------------------------------------
# 5. the polytope O and the transient bound
# ------------------------------------------------------------------------------------------


def observable_basis(A: Array, H: Array, *, rtol: float = 1e-9) -> Array:
    """Orthonormal rows B spanning the observable row space of (A, H): span{H A^k, k ≥ 0}.

    Rows are normalised before each rank decision (singular values > rtol · largest). The
    complement N = ker B is A-invariant and invisible to every H A^k, so a polyhedron defined
    by rows H A^k is a cylinder along N and can be studied in y = B x.
    """
    def orth(M: Array) -> Array:
        M = M[np.linalg.norm(M, axis=1) > 0]
        if not len(M):
            return np.zeros((0, A.shape[0]))
        M = M / np.linalg.norm(M, axis=1)[:, None]
        _, sv, Vt = np.linalg.svd(M, full_matrices=False)
        return Vt[: int(np.sum(sv > rtol * sv[0]))]

    Bm = orth(np.asarray(H, dtype=float))
    while True:
        nxt = orth(np.vstack([Bm, Bm @ A]))
        if nxt.shape[0] == Bm.shape[0]:
            return Bm
        Bm = nxt


def augment(A: Array, disturbances: Sequence[Disturbance]
            ) -> tuple[Array, Array, Array, Array]:
    """Plain form of filtered disturbances: ξ = [x; past w of every filtered disturbance].

    For each disturbance with memory T' > 0 the coordinates w(i−1), …, w(i−T') are appended,
    so that ξ⁺ = A_aug ξ + E_aug w(i), |w_m| ≤ w̄_m (w stacked as in :func:`_stack`). The x
    part of the impulse response of (A_aug, E_aug) is C_j of :func:`impulse_coefficients`.

    Returns
    -------
    A_aug : ndarray (n + n_past, n + n_past)
    E_aug : ndarray (n + n_past, M)
    w_max : ndarray (M,)
    w_past : ndarray (n_past,)
        The bound of each appended coordinate (|w(i−t)| ≤ w̄).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    stack_disturbances(disturbances, n)  # shape checks
    na = sum(d.memory * d.m for d in disturbances)
    M = sum(d.m for d in disturbances)
    A_aug = np.zeros((n + na, n + na))
    A_aug[:n, :n] = A
    E_aug = np.zeros((n + na, M))
    w_past = np.zeros(na)
    col, slot = 0, n
    for d in disturbances:
        cols = slice(col, col + d.m)
        E_aug[:n, cols] = d.taps[0]
        for t in range(1, d.memory + 1):
            rows = slice(slot + (t - 1) * d.m, slot + t * d.m)
            A_aug[:n, rows] = d.taps[t]
            w_past[rows.start - n: rows.stop - n] = d.w_max
            if t == 1:
                E_aug[rows, cols] = np.eye(d.m)
            else:
                prev = slice(slot + (t - 2) * d.m, slot + (t - 1) * d.m)
                A_aug[rows, prev] = np.eye(d.m)
        col += d.m
        slot += d.memory * d.m
    w = np.concatenate([d.w_max for d in disturbances])
    return A_aug, E_aug, w, w_past


@dataclass(frozen=True)
class RPIPolytope:
    """O: the maximal RPI subset of {H x ≤ h} for x⁺ = A x + disturbance (see :func:`maximal_rpi`).

    Attributes
    ----------
    status : {"converged", "empty", "cap", "unbounded"}
        "converged": O = {G x ≤ g} (in the augmented state ξ when a disturbance is filtered).
        "empty": a right-hand side became negative (no state satisfies all rows robustly).
        "cap": iteration cap; {G x ≤ g} is then an outer approximation, *not* invariant.
        "unbounded": the constraint set is unbounded on the observable subspace (no
        verified redundancy test possible).
    iterations : int
    G, g : ndarray
        One-sided rows in (augmented) x coordinates (constant along the unobservable
        subspace).
    basis : ndarray (d, n)
        Orthonormal rows of the observable subspace; G = G_y basis.
    G_y : ndarray (m, d)
        The rows in the coordinates y = basis · x.
    names : tuple of str
    lp_count : int
    box : ndarray (d,) or None
        Verified bounding box of the constraint set in y.
    symmetric : bool
    n_past : int
        Appended past-disturbance coordinates (0 for plain disturbances).
    A_y : ndarray (d, d)
        The dynamics in y = basis · x.
    pruned : int
        Rows of the constraint set removed as redundant before the iteration.
    """

    status: str
    iterations: int
    G: Array
    g: Array
    basis: Array
    G_y: Array
    names: tuple[str, ...]
    lp_count: int
    box: Array | None
    symmetric: bool
    n_past: int
    A_y: Array = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    pruned: int = 0

    def contains(self, x: Array, tol: float = 0.0) -> bool:
        """x (or ξ = [x; past w]) satisfies every row to ``tol``·(1 + |g|)."""
        x = np.asarray(x, dtype=float)
        if x.shape[0] < self.G.shape[1]:
            x = np.concatenate([x, np.zeros(self.G.shape[1] - x.shape[0])])
        return bool(np.all(self.G @ x <= self.g + tol * (1.0 + np.abs(self.g))))


def _mates(H: Array, h: Array, tol: float = 1e-12) -> Array:
    """mate[k] = index of the row −H[k] with the same (normalised) bound, or −1."""
    nrm = np.linalg.norm(H, axis=1)
    Hn, hn = H / nrm[:, None], h / nrm
    dev = np.abs(Hn[:, None, :] + Hn[None, :, :]).max(axis=2) + np.abs(hn[:, None] - hn[None, :])
    kk = np.argmin(dev, axis=1)
    ok = dev[np.arange(len(h)), kk] <= tol * (1.0 + np.abs(hn))
    return np.where(ok, kk, -1)


def _distinct_rows_smallest_bound(H_y: Array, h: Array) -> list[int]:
    """Indices (ascending) keeping one row of each group of equal normalised rows.

    Of equal rows (within 1e-12 in every entry) the one with the smallest bound is kept.
    """
    uniq: list[int] = []
    for k in np.argsort(h, kind="stable"):
        if not uniq or np.min(np.abs(H_y[uniq] - H_y[k]).max(axis=1)) > 1e-12:
            uniq.append(int(k))
    uniq.sort()
    return uniq


def _make_pairs_exactly_symmetric(H_y: Array, h: Array, mate: Array) -> None:
    """In place: each pair's second row is the negated first, both with the smaller bound."""
    for k in range(len(h)):
        if mate[k] > k:
            H_y[mate[k]] = -H_y[k]
            h[k] = h[mate[k]] = min(h[k], h[mate[k]])


def _rows_with_both_pair_members(base_H: Array, c: Array, base_names: list[str],
                                 added: Sequence, reps: Array, mate: Array
                                 ) -> tuple[list, list, list[str]]:
    """The base rows plus each row the iteration added and its mirror (the pair's mate)."""
    rows, rhs, rnames = list(base_H), list(c), list(base_names)
    for j, p, v, b in added:
        k = int(reps[p])
        km = int(mate[k])
        rows.append(v)
        rhs.append(b)
        rnames.append(f"{base_names[k]} A^{j}")
        if km != k:
            rows.append(-v)
            rhs.append(b)
            rnames.append(f"{base_names[km]} A^{j}")
    return rows, rhs, rnames


def maximal_rpi(A: Array, disturbances: Sequence[Disturbance], H: Array, h: Array, *,
                names: Sequence[str] | None = None, max_iterations: int = 300,
                rank_rtol: float = 1e-9, lp_solver: LPSolver | None = None,
                prune: bool = False, backend: Backend | None = None) -> RPIPolytope:
    """Kolmanovsky–Gilbert iteration for the maximal RPI subset of X = {H x ≤ h}.

    O_0 = X, O_k = O_{k−1} ∩ {H A^k x ≤ h − Σ_{t<k} h_W((H A^t)ᵀ)} (every row of H); when every
    new row is redundant on O_{k−1}, O_∞ = O_{k−1} (status "converged"). A new row is
    redundant when a box bound or a dual-verified LP bound (:func:`lp_max`) shows
    max_{O_{k−1}} ≤ its right-hand side; an LP that fails keeps the row (safe).

    Steps, all exact reformulations:

    - filtered disturbances: the augmented state of :func:`augment` (rows |w(i−t)| ≤ w̄
      added); O then lives in ξ = [x; w(i−1); …];
    - observable subspace: the rows see only span{H A^k} (for pamcert 7 of 14 dimensions:
      ε2(i), ε3(i), ε1(i−3) and parts of l̄ never influence a row), so X is a cylinder; the
      iteration runs in y = B x (:func:`observable_basis`), where X must be bounded;
    - a verified bounding box of X in y (crude: y = H_y⁺ (H_y y) with |H_y y| ≤ h; then one
      LP per coordinate) is *added as rows*: X ∩ box = X, so O_∞ is unchanged, and every LP
      region contains the box rows, which makes the box-based verification valid;
    - ``prune``: rows of X that are redundant in X (verified) are dropped *before* the
      iteration. Their images stay redundant: if H_k ≤ Σ λ_i H_i (λ ≥ 0) with
      h_k ≥ Σ λ_i h_i, then acc_k ≤ Σ λ_i acc_i by the triangle inequality, so the k-th row of
      every O_j is implied by the others;
    - symmetric X (every row with its negative and the same bound; the disturbances are
      symmetric): one LP decides each ± pair.

    Parameters
    ----------
    A : ndarray (n, n)
    disturbances : sequence of Disturbance
    H, h : ndarray
        X = {H x ≤ h} (h ≥ 0 needed for 0 ∈ X).
    names : sequence of str, optional
    max_iterations : int
    rank_rtol : float
        Rank threshold of :func:`observable_basis`.
    lp_solver : LPSolver, optional
        An LP function (:func:`~pamcert.certificate.sets.lp.daqp_lp`,
        :func:`~pamcert.certificate.sets.lp.scipy_lp`) solving every LP from scratch; default
        (None): one incremental HiGHS model per LP region.
    prune : bool
    backend : Backend, optional
        The LP back end of the iteration itself (overrides ``lp_solver`` there).
    """
    A = np.asarray(A, dtype=float)
    H = np.atleast_2d(np.asarray(H, dtype=float))
    h = np.asarray(h, dtype=float)
    names = list(names) if names is not None else [f"row{k}" for k in range(len(h))]
    A_aug, E_aug, w, w_past = augment(A, disturbances)
    n, na = A.shape[0], len(w_past)
    lp_count = 0
    if backend is None:
        backend = highs_backend if lp_solver is None else stateless_backend(lp_solver)

    def lp(c, Hm, hm, bx):
        nonlocal lp_count
        lp_count += 1
        return lp_max(c, Hm, hm, bx, lp_solver)

    def empty(status, Bm=None, d=0, nm=(), A_y=None):
        return RPIPolytope(status, 0, np.zeros((0, n + na)), np.zeros(0),
                           np.zeros((0, n + na)) if Bm is None else Bm, np.zeros((0, d)),
                           tuple(nm), lp_count, None, True, na,
                           np.zeros((0, 0)) if A_y is None else A_y)

    if na:
        past = np.eye(n + na)[n:]
        H = np.vstack([np.hstack([H, np.zeros((len(h), na))]), past, -past])
        h = np.concatenate([h, w_past, w_past])
        names += [f"past w[{k}] (upper)" for k in range(na)]
        names += [f"past w[{k}] (lower)" for k in range(na)]
    keep = np.linalg.norm(H, axis=1) > 0
    if np.any(h[~keep] < 0) or np.any(h < 0):
        return empty("empty")
    H, h = H[keep], h[keep]
    names = [nm for nm, k in zip(names, keep, strict=True) if k]
    Bm = observable_basis(A_aug, H, rtol=rank_rtol)
    d = Bm.shape[0]
    A_y = Bm @ A_aug @ Bm.T
    E_y = Bm @ E_aug
    H_y = H @ Bm.T
    nrm = np.linalg.norm(H_y, axis=1)
    H_y, h = H_y / nrm[:, None], h / nrm
    # duplicates (the same normalised row twice, e.g. a delayed ε1 copy that is also a
    # parameter row): keep the smallest bound
    uniq = _distinct_rows_smallest_bound(H_y, h)
    H_y, h = H_y[uniq], h[uniq]
    names = [names[k] for k in uniq]
    mate = _mates(H_y, h)
    if not np.all(mate >= 0) or not np.all(mate[mate] == np.arange(len(h))):
        raise NotImplementedError("maximal_rpi needs a symmetric constraint set (every row "
                                  "with its negative); interval disturbances keep it so")
    # make the symmetry exact: the row of a pair's second member is the negated first row,
    # both with the smaller bound (a subset of X by at most rounding: safe)
    _make_pairs_exactly_symmetric(H_y, h, mate)
    if np.linalg.matrix_rank(H_y) < d:
        # X unbounded along an observable direction: no box for the verified LP bounds
        return RPIPolytope("unbounded", 0, H_y @ Bm, h, Bm, H_y, tuple(names), 0, None, True,
                           na, A_y)
    crude = np.abs(np.linalg.pinv(H_y)) @ h
    box = crude.copy()
    box_session = backend(H_y, h, crude)
    for i in range(d):
        box[i] = min(box_session.maximize(np.eye(d)[i]).upper, crude[i])
    lp_count += box_session.count
    # base family: (pruned) rows of X plus the box rows (X ∩ box = X)
    alive = np.ones(len(h), dtype=bool)
    if prune:
        for k in range(len(h)):
            if mate[k] < k:  # decided together with its mate (pairs share the verdict)
                continue
            trial = alive.copy()
            trial[k] = trial[mate[k]] = False
            Hb = np.vstack([H_y[trial], np.eye(d), -np.eye(d)])
            hb = np.concatenate([h[trial], box, box])
            if lp(H_y[k], Hb, hb, box).upper <= h[k]:
                alive[k] = alive[mate[k]] = False
    n_pruned = int(np.sum(~alive))
    base_H = np.vstack([H_y[alive], np.eye(d), -np.eye(d)])
    c = np.concatenate([h[alive], box, box])
    idx = np.flatnonzero(alive)
    pos = {int(k): i for i, k in enumerate(idx)}
    nb = len(idx)
    mate = np.concatenate([[pos[int(mate[k])] for k in idx],
                           np.arange(nb + d, nb + 2 * d), np.arange(nb, nb + d)]).astype(int)
    base_names = [nm for nm, k in zip(names, alive, strict=True) if k]
    base_names += [f"box y{i} (upper)" for i in range(d)]
    base_names += [f"box y{i} (lower)" for i in range(d)]
    reps = np.flatnonzero(mate >= np.arange(len(c)))  # one row of each ± pair
    kg = kolmanovsky_gilbert(A_y, base_H[reps], c[reps], E_y, w, box,
                             max_iterations=max_iterations, backend=backend,
                             skip_redundant=True)
    lp_count += kg.lp_count
    status, iterations = kg.status, kg.iterations
    rows, rhs, rnames = _rows_with_both_pair_members(base_H, c, base_names, kg.added, reps,
                                                     mate)
    if status == "empty":
        return RPIPolytope("empty", iterations, np.zeros((0, n + na)), np.zeros(0), Bm,
                           np.zeros((0, d)), (), lp_count, box, True, na, A_y, n_pruned)
    Gy = np.array(rows)
    g = np.array(rhs)
    return RPIPolytope(status, iterations, Gy @ Bm, g, Bm, Gy, tuple(rnames), lp_count, box,
                       True, na, A_y, n_pruned)


def transient_bound(poly: RPIPolytope, A: Array, disturbances: Sequence[Disturbance], g: Array,
                    horizon: int, *, lp_solver: LPSolver | None = None,
                    backend: Backend | None = None,
                    stop_below: float | None = None) -> Array:
    """b_k ≥ |g x(j+k)| for k = 0..horizon when x(j) ∈ O (docs/derivation.md §15).

    x(j+k) = A^k x(j) + (response to the k disturbances since j), so
    |g x(j+k)| ≤ max_{x∈O} |g A^k x| + h_{F_k}(g). The first term is a dual-verified LP over
    O (symmetric: one LP per k, all on one LP region: ``backend``, or ``lp_solver`` solved from
    scratch, default one incremental HiGHS model); it is +inf while g A^k has a component
    outside the observable subspace (that part of x is not bounded by O). b_k tends to h_F(g).
    With ``stop_below`` the array ends at the first k with min_{k'≤k} b_{k'} ≤ stop_below.
    (The one implementation: :func:`pamcert.certificate.local_bound.transient_bounds` takes
    the running minimum of it per tracking quantity.)
    """
    if poly.status != "converged":
        raise ValueError(f"O is not a converged RPI set (status {poly.status!r})")
    if backend is None:
        backend = highs_backend if lp_solver is None else stateless_backend(lp_solver)
    g = np.asarray(g, dtype=float)
    A_aug = augment(A, disturbances)[0]
    v = np.concatenate([g, np.zeros(A_aug.shape[0] - g.shape[0])])
    hk = finite_support(A, disturbances, g, horizon)[:, 0]
    out: list[float] = []
    Bm = poly.basis
    session = None
    best = math.inf
    for k in range(horizon + 1):
        vy = Bm @ v
        if np.linalg.norm(v - vy @ Bm) > 1e-9 * max(float(np.linalg.norm(v)), 1e-300):
            bk = math.inf
        else:
            if session is None:
                session = backend(poly.G_y, poly.g, poly.box)
            bk = session.maximize(vy).upper + float(hk[k])
        out.append(bk)
        best = min(best, bk)
        if stop_below is not None and best <= stop_below:
            break
        v = v @ A_aug
    return np.asarray(out)
