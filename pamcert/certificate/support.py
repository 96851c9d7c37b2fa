"""Support functions of disturbances that enter through a short filter: one implementation each.

A disturbance d that enters the closed loop as J(i) = Σ_t E_t d(i − t) (Δd of
docs/derivation.md §13 and the sampled-data residual η1 of §14, three taps each) appears in
several successive steps with the same value. The two series every support computation of the
package goes through are here:

- :func:`finite_sum` — Σ_{j<s} Σ_m w̄_m |g C_j e_m| for s = 0..horizon, zero disturbance
  before the start (the s-step reachable set);
- :func:`infinite_sum` — the same for s → ∞, in blocks, with a proven geometric tail.

On top of them: :func:`filtered_support` gives the exact worst case of a row over |d| ≤ d̄
when the L−1 values *before* the start are bounded too (grouped by the value d(m): the finite
sum plus boundary terms); :func:`independent_support` the older form that treats every tap of
every step as independent (never smaller, by the triangle inequality);
:func:`filtered_support_infinite` the grouped support over an infinite horizon, in floating
point or as a rigorous enclosure in exact dyadic arithmetic. :func:`delta_d_directions`,
:func:`eta1_directions` and :func:`zeta_directions` are the taps of §13, §14 and their image
in ζ = [r; ε_s] (§4). The mRPI support and the k-step support of the local bound
(:mod:`pamcert.certificate.invariance`) call the same two series.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from pamcert.certificate.exact import dyadic
from pamcert.certificate.intervals import round_down as _round_down
from pamcert.certificate.intervals import round_up as _round_up

__all__ = [
    "InfiniteSum",
    "InfiniteSupport",
    "delta_d_directions",
    "eta1_directions",
    "filtered_support",
    "filtered_support_infinite",
    "finite_sum",
    "independent_support",
    "infinite_sum",
    "zeta_directions",
]

# ----------------------------------------------------------------------------------------------
# Exact support of a filtered disturbance (docs/derivation.md §13)
# ----------------------------------------------------------------------------------------------

def _prep(A: np.ndarray, G: np.ndarray, E: np.ndarray | list) -> tuple[np.ndarray, ...]:
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got {A.shape}")
    G = np.atleast_2d(np.asarray(G, dtype=float))
    if G.shape[1] != n:
        raise ValueError(f"G must have {n} columns, got {G.shape}")
    if isinstance(E, (list, tuple)):
        E = np.column_stack([np.asarray(e, dtype=float).reshape(n) for e in E])
    E = np.asarray(E, dtype=float)
    if E.ndim == 1:
        E = E.reshape(n, 1)
    if E.shape[0] != n:
        raise ValueError(f"E must have {n} rows (one column per tap E_t), got {E.shape}")
    return A, G, E


def _rows_AkE(A: np.ndarray, G: np.ndarray, E: np.ndarray, steps: int) -> np.ndarray:
    """X[k] = G A^k E for k < steps, shape (steps, nrows, L)."""
    X = np.empty((steps, G.shape[0], E.shape[1]))
    Y = E.copy()
    for k in range(steps):
        X[k] = G @ Y
        Y = A @ Y
    return X


def filtered_support(A: np.ndarray, G: np.ndarray, E: np.ndarray | list, w_max: float,
                     horizon: int) -> np.ndarray:
    """Exact worst case of a filtered disturbance, for every row and every step s = 0..Ts.

    The disturbance enters as x(j+1) = A x(j) + Σ_t E_t d(j − t) (t = 0..L−1, L = 3 for Δd
    and η1) with |d(m)| ≤ w̄ for every m, including the L−1 values before the prediction
    starts. The response at step s is g Σ_{j=0}^{s−1} A^{s−1−j} Σ_t E_t d(j−t), whose exact
    maximum over the box is

        S_g(s) = w̄ Σ_{m=−(L−1)}^{s−1} | Σ_t [0 ≤ m+t ≤ s−1] g A^{s−1−m−t} E_t |.

    Computed as Σ_{a<s} |g H(a)| (H(a) = Σ_{t≤a} A^{a−t} E_t, the filter's impulse response,
    cumulative in s) plus the L−1 boundary terms of the pre-horizon values m < 0.

    The boundary terms matter: for η1 on the certified example (T = 10 ms) the ε3 row gets
    |g E_1| + |g E_2| = 2/T per unit η̄1 at s = 1 (33.7× hε3), against 4.7× for s → ∞,
    because the 1/T entries of the pre-horizon taps cancel only through later states.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    G : ndarray, shape (nrows, n) or (n,)
        Rows g.
    E : ndarray, shape (n, L), or list of L vectors
        Taps E_0..E_{L−1} (already in the coordinates of A).
    w_max : float
        w̄ ≥ 0.
    horizon : int
        Ts ≥ 0.

    Returns
    -------
    ndarray, shape (horizon + 1, nrows)
        S[s, k]; S[0] = 0.
    """
    A, G, E = _prep(A, G, E)
    L = E.shape[1]
    out = np.zeros((horizon + 1, G.shape[0]))
    if horizon == 0:
        return out
    X = _rows_AkE(A, G, E, horizon)
    inner_all = finite_sum(A, G, [E[:, t:t + 1] for t in range(L)], np.ones(1), horizon)
    for s in range(1, horizon + 1):
        inner = inner_all[s]
        boundary = np.zeros(G.shape[0])
        for a in range(s, s + L - 1):
            ts = range(a - s + 1, min(L - 1, a) + 1)
            if len(ts):
                boundary += np.abs(sum(X[a - t][:, t] for t in ts))
        out[s] = w_max * (inner + boundary)
    return out


def independent_support(A: np.ndarray, G: np.ndarray, E: np.ndarray | list, w_max: float,
                        horizon: int) -> np.ndarray:
    """Today's over-approximation: every tap an independent input, S[s] = w̄ Σ_t Σ_{j<s} |g A^j E_t|.

    Same arguments and shape as :func:`filtered_support`; never smaller than it.
    """
    A, G, E = _prep(A, G, E)
    return w_max * finite_sum(A, G, [E], np.ones(E.shape[1]), horizon)


def finite_sum(A: np.ndarray, G: np.ndarray, taps: list[np.ndarray], w: np.ndarray,
               horizon: int) -> np.ndarray:
    """S[s] = Σ_{j<s} Σ_m w̄_m |g C_j e_m| for s = 0..horizon: the one finite-horizon support.

    C_j = Σ_{t≤min(j,T')} A^{j−t} E_t (``taps[t]`` = E_t, shape (n, M)) are the impulse
    coefficients of x⁺ = A x + Σ_t E_t w(i−t) from x(0) = 0 with *zero* disturbance before the
    start (w(i) = 0 for i < 0), so S[s] is the support of the s-step reachable set. The
    bounded-past convention of :func:`filtered_support` adds its boundary terms to this;
    :func:`independent_support` is this with every tap an independent component at lag 0.

    Returns
    -------
    ndarray, shape (horizon + 1, nrows)
        S[0] = 0, cumulative in s.
    """
    A = np.asarray(A, dtype=float)
    G = np.atleast_2d(np.asarray(G, dtype=float))
    w = np.asarray(w, dtype=float).ravel()
    horizon = int(horizon)
    tmax = len(taps) - 1
    out = np.zeros((horizon + 1, G.shape[0]))
    Cj = np.asarray(taps[0], dtype=float)
    for j in range(horizon):
        out[j + 1] = out[j] + np.abs(G @ Cj) @ w
        Cj = A @ Cj + (taps[j + 1] if j + 1 <= tmax else 0.0)
    return out


@dataclass(frozen=True)
class InfiniteSupport:
    """Enclosure of the infinite-horizon grouped support w̄ Σ_{a≥0} |g H(a)|.

    Attributes
    ----------
    lower, upper : ndarray, shape (nrows,)
        lower = the partial sum, upper = partial sum + geometric tail bound.
    terms : int
        Number of terms a summed.
    block : int
        p of the tail bound (‖A^p‖_∞ ≤ α < 1).
    alpha : float
        ‖A^p‖_∞ (rounded up).
    exact : bool
        Whether the sums were done in exact rational arithmetic (then lower/upper are rigorous
        bounds for the given doubles A, G, E, w̄; otherwise they carry floating-point rounding,
        whose size the tests measure against the exact mode).
    converged : bool
        Every tail ≤ rtol·partial + atol. When False the term cap was reached first: ``upper``
        still holds the (added) tail bound, so it is a valid upper bound, only less tight.
    """

    lower: np.ndarray
    upper: np.ndarray
    terms: int
    block: int
    alpha: float
    exact: bool
    converged: bool = True


def _find_block(A: np.ndarray, max_doublings: int) -> tuple[int, np.ndarray]:
    P = A.copy()
    p = 1
    for _ in range(max_doublings):
        nrm = float(np.max(np.abs(P).sum(axis=1)))
        if nrm <= 0.5:
            return p, P
        if not nrm < 1e150:  # diverging (or NaN): squaring again would overflow
            break
        P = P @ P
        p *= 2
    raise ValueError("A does not look Schur: no p = 2^j with ||A^p||_inf <= 1/2 found")


def filtered_support_infinite(A: np.ndarray, G: np.ndarray, E: np.ndarray | list,
                              w_max: float, *, rtol: float = 1e-12, atol: float = 0.0,
                              max_terms: int = 1_000_000, exact: bool = False,
                              max_doublings: int = 30) -> InfiniteSupport:
    """The grouped support for s → ∞, with a rigorous geometric tail bound (A Schur).

    The boundary terms of :func:`filtered_support` vanish as s → ∞, leaving
    S_g(∞) = w̄ Σ_{a≥0} |g H(a)|, H(a) = Σ_{t≤a} A^{a−t} E_t. For a ≥ L−1,
    H(a) = A^{a−L+1} h with h = Σ_t A^{L−1−t} E_t, so with Y_k = A^k h and any p with
    α = ‖A^p‖_∞ < 1 (found by repeated squaring; it exists iff A is Schur):

        Σ_{k ≥ K+p} |g Y_k| ≤ ‖g‖₁ Σ_{r<p} Σ_{n≥1} α^n ‖Y_{K+r}‖_∞
                           = ‖g‖₁ α/(1−α) Σ_{r<p} ‖Y_{K+r}‖_∞.

    Summation runs in blocks of p terms and stops when the tail bound computed from the
    last block (its p norms summed directly, not as a running window) is ≤ rtol·partial + atol
    for every row, or after ``max_terms`` terms. The tail is always *added* to ``upper``, so
    reaching the cap gives a valid (less tight) bound with ``converged = False``, never an
    error.

    Parameters
    ----------
    A, G, E, w_max
        As in :func:`filtered_support`.
    rtol, atol : float
        Stopping rule for the tail (relative to the partial sum / absolute, before × w̄).
    max_terms : int
        Cap on the number of terms (rounded up to a whole block of p).
    exact : bool
        Do the partial sums, α and the tail in exact dyadic-rational arithmetic (Python
        integers): the result is then a rigorous enclosure for the given double inputs, at the
        cost of ~1 s for an 8-state A with a few hundred terms. (A midpoint-radius float
        enclosure is useless here: ρ(|A_ζ|) ≈ 2.3 while ρ(A_ζ) ≈ 0.9.)
    max_doublings : int

    Returns
    -------
    InfiniteSupport

    Raises
    ------
    ValueError
        A is not Schur (no block p found).
    """
    A, G, E = _prep(A, G, E)
    if exact:
        return _infinite_exact(A, G, E, float(w_max), rtol, atol, max_terms, max_doublings)
    taps = [E[:, t:t + 1] for t in range(E.shape[1])]
    res = infinite_sum(A, G, taps, np.array([1.0]), rtol=rtol, atol=atol, max_terms=max_terms,
                       max_doublings=max_doublings)
    return InfiniteSupport(w_max * res.partial, w_max * (res.partial + res.tail), res.terms,
                           res.block, res.alpha, False, res.converged)


@dataclass(frozen=True)
class InfiniteSum:
    """Σ_{j≥0} Σ_m w̄_m |g C_j e_m| per row g, as a partial sum and a proven tail bound.

    Attributes
    ----------
    partial, tail : ndarray (nrows,)
        The sum of the first ``terms`` terms, and the bound of the rest (see
        :func:`infinite_sum`).
    terms : int
    block : int
        p with α = ‖A^p‖_∞ ≤ 1/2.
    alpha : float
        ‖A^p‖_∞ (floating point).
    window : float
        Σ_{i in the last block} Σ_m w̄_m ‖C_i e_m‖_∞: tail = ‖g‖₁ · α/(1−α) · window.
    converged : bool
        Every tail ≤ rtol·partial + atol (False: the term cap came first; still a bound).
    """

    partial: np.ndarray
    tail: np.ndarray
    terms: int
    block: int
    alpha: float
    window: float
    converged: bool


def infinite_sum(A: np.ndarray, G: np.ndarray, taps: list[np.ndarray], w: np.ndarray, *,
                 rtol: float = 1e-12, atol: float = 0.0, max_terms: int = 1_000_000,
                 max_doublings: int = 30) -> InfiniteSum:
    """The one infinite-horizon support series of the package, with its proven tail.

    For x⁺ = A x + Σ_{t≤T'} E_t w(i−t), |w_m| ≤ w̄_m, the impulse coefficients are
    C_j = Σ_{t≤min(j,T')} A^{j−t} E_t (``taps[t]`` = E_t, shape (n, M)), and the support of the
    reachable set in direction g is Σ_{j≥0} Σ_m w̄_m |g C_j e_m|. For j ≥ T', C_{j+1} = A C_j.
    With p = 2^i such that α = ‖A^p‖_∞ ≤ 1/2 (repeated squaring; exists iff A is Schur), every
    term after a block of p terms N−p … N−1 (all with index ≥ T') satisfies
    |g C_{N−p+r+qp} e_m| ≤ ‖g‖₁ α^q ‖C_{N−p+r} e_m‖_∞ (q ≥ 1), so

        Σ_{j≥N} Σ_m w̄_m |g C_j e_m| ≤ ‖g‖₁ · α/(1−α) · Σ_{r<p} Σ_m w̄_m ‖C_{N−p+r} e_m‖_∞.

    The sum runs in blocks of p terms (a block is propagated by A^p); after each block the
    tail is computed from that block's norms summed directly, and the series stops when it is
    ≤ rtol·partial + atol for every row or after ``max_terms`` terms. The tail is always
    returned to be *added*: reaching the cap gives a valid bound, never an error. Floating
    point throughout (the caller adds its rounding margin, or uses the exact mode of
    :func:`filtered_support_infinite`).

    Raises
    ------
    ValueError
        A is not Schur (no block p found).
    """
    A = np.asarray(A, dtype=float)
    G = np.atleast_2d(np.asarray(G, dtype=float))
    w = np.asarray(w, dtype=float).ravel()
    tmax = len(taps) - 1
    p, Ap = _find_block(A, max_doublings)
    alpha = float(np.max(np.abs(Ap).sum(axis=1)))
    q = alpha / (1.0 - alpha)
    g1 = np.abs(G).sum(axis=1)
    partial = np.zeros(G.shape[0])
    Cj = np.asarray(taps[0], dtype=float)
    for j in range(tmax):  # the coefficients before every tap has entered
        partial += np.abs(G @ Cj) @ w
        Cj = A @ Cj + taps[j + 1]
    # one block = C_j .. C_{j+p−1} side by side (n × pM), propagated by A^p; the tail after a
    # block is bounded from that block's own norms, summed directly (a running window sum
    # would keep a rounding residue that never falls below the tolerance once the true terms
    # underflow, and the stopping test could then never pass)
    # the first block by doubling: [C_j … C_{j+2^k−1}] → [that, A^{2^k} · that] (log2 p
    # products instead of p)
    M = len(w)
    Y, Apow = np.array(Cj, dtype=float), A
    while Y.shape[1] < p * M:
        Y = np.hstack([Y, Apow @ Y])
        Apow = Apow @ Apow
    wt = np.tile(w, p)
    terms = tmax
    # the block's products go into buffers allocated once (a block is megabytes for a slow
    # loop, and fresh memory per product costs more than the product)
    GY = np.empty((G.shape[0], Y.shape[1]))
    Y_next = np.empty_like(Y)
    absY = np.empty_like(Y)
    while True:
        np.abs(np.dot(G, Y, out=GY), out=GY)
        partial += GY @ wt
        terms += p
        window = float(np.abs(Y, out=absY).max(axis=0) @ wt)
        tail = g1 * (q * window)
        converged = bool(np.all(tail <= rtol * partial + atol))
        if converged or terms >= max_terms:
            return InfiniteSum(partial, tail, terms, p, alpha, window, converged)
        np.dot(Ap, Y, out=Y_next)
        Y, Y_next = Y_next, Y


# -- exact dyadic arithmetic for the rigorous mode ---------------------------------------------

def _dyadic(M: np.ndarray) -> tuple[list, int]:
    """Integers N and exponent e with M = N · 2^e exactly (e = −k of :func:`exact.dyadic`)."""
    ints, k = dyadic(M)
    return ints, -k


def _matvec(M: list, v: list) -> list:
    return [sum(a * b for a, b in zip(row, v, strict=True) if a) for row in M]


def _matmul(M: list, N: list) -> list:
    cols = list(zip(*N, strict=True))
    return [[sum(a * b for a, b in zip(row, c, strict=True) if a) for c in cols] for row in M]


def _exact_contracting_block(A: np.ndarray, Ai: list, eA: int, max_doublings: int
                             ) -> tuple[Fraction, int]:
    """(α, p): a power of two p with exact α = ||A^p||_inf ≤ 1/2.

    Starts from the floating-point guess of :func:`_find_block` and verifies exactly on the
    dyadic ``A = Ai · 2^eA``, doubling p at most ``max_doublings`` times.

    Raises
    ------
    ValueError
        When no such block is found (A is not Schur).
    """
    p_guess, _ = _find_block(A, max_doublings)
    P, eP, p = Ai, eA, 1
    while p < p_guess:
        P, eP, p = _matmul(P, P), 2 * eP, 2 * p
    for _ in range(max_doublings):
        alpha = max(Fraction(sum(abs(x) for x in row)) for row in P) * Fraction(2) ** eP
        if alpha <= Fraction(1, 2):
            break
        P, eP, p = _matmul(P, P), 2 * eP, 2 * p
    else:
        raise ValueError("A is not Schur (exact check)")
    return alpha, p


def _infinite_exact(A: np.ndarray, G: np.ndarray, E: np.ndarray, w: float, rtol: float,
                    atol: float, max_terms: int, max_doublings: int) -> InfiniteSupport:
    n, L = E.shape
    Ai, eA = _dyadic(A)
    Gi, eG = _dyadic(G)
    alpha, p = _exact_contracting_block(A, Ai, eA, max_doublings)
    q = alpha / (1 - alpha)
    g1 = [Fraction(sum(abs(x) for x in row)) * Fraction(2) ** eG for row in Gi]
    # columns A^k E_t, exact
    cols = []
    for t in range(L):
        c, e = _dyadic(E[:, t])
        cols.append((c, e))

    def power_times(vec: tuple[list, int], k: int) -> tuple[list, int]:
        v, e = vec
        for _ in range(k):
            v, e = _matvec(Ai, v), e + eA
        return v, e

    def rows_abs(vec: tuple[list, int]) -> list:
        v, e = vec
        return [abs(Fraction(x) * Fraction(2) ** (e + eG)) for x in _matvec(Gi, v)]

    def add(u: tuple[list, int], v: tuple[list, int]) -> tuple[list, int]:
        (a, ea), (b, eb) = u, v
        m = min(ea, eb)
        return [x * 2 ** (ea - m) + y * 2 ** (eb - m) for x, y in zip(a, b, strict=True)], m

    nr = len(Gi)
    partial = [Fraction(0)] * nr
    for a in range(L - 1):
        acc = None
        for t in range(a + 1):
            term = power_times(cols[t], a - t)
            acc = term if acc is None else add(acc, term)
        partial = [s + x for s, x in zip(partial, rows_abs(acc), strict=True)]
    y = None
    for t in range(L):
        term = power_times(cols[t], L - 1 - t)
        y = term if y is None else add(y, term)
    # integer accumulators at a moving exponent: avoid Fraction in the loop
    v, e = y
    acc_int = [0] * nr  # partial (from a ≥ L−1) = acc_int · 2^(e_acc + eG)
    e_acc = e
    norms: list[tuple[int, int]] = []
    win_int = 0  # Σ_{last p} ||Y||_inf = win_int · 2^e (same moving exponent as acc_int)
    cap = max(int(max_terms), p)  # a tail bound needs a full window of p terms
    for k in range(cap):
        gv = _matvec(Gi, v)
        shift = e_acc - e
        if shift:
            acc_int = [x << shift for x in acc_int]
            win_int <<= shift
            e_acc = e
        acc_int = [s + abs(x) for s, x in zip(acc_int, gv, strict=True)]
        nk = (max(abs(x) for x in v), e)
        norms.append(nk)
        win_int += nk[0]
        if k >= p:
            old_int, old_e = norms[k - p]
            win_int -= old_int << (old_e - e)
        last = k + 1 == cap
        if last or (k + 1 >= p and (k + 1 - p) % max(1, p // 8) == 0):
            scale = Fraction(2) ** (e_acc + eG)
            part = [ps + x * scale for ps, x in zip(partial, acc_int, strict=True)]
            window = win_int * Fraction(2) ** e
            tail = [gg * q * window for gg in g1]
            rt, at = Fraction(rtol), Fraction(atol)
            converged = all(tl <= rt * pt + at for tl, pt in zip(tail, part, strict=True))
            if converged or last:
                W = Fraction(w)
                lower = np.array([_round_down(W * pt) for pt in part])
                upper = np.array([_round_up(W * (pt + tl))
                                  for pt, tl in zip(part, tail, strict=True)])
                return InfiniteSupport(lower, upper, L - 1 + k + 1, p, _round_up(alpha), True,
                                       converged)
        v, e = _matvec(Ai, v), e + eA
    raise AssertionError("unreachable: the loop returns at its last term")


# ----------------------------------------------------------------------------------------------
# The J directions of docs/derivation.md §13 and §14
# ----------------------------------------------------------------------------------------------

def delta_d_directions(T: float) -> np.ndarray:
    """Taps of Δd in the lifted model, ε_s coordinates before F_e (docs/derivation.md §13).

    J(i) = J0 Δd(i) + J1 Δd(i−1) + J2 Δd(i−2) with J0 = T e3, J1 = T² e2, J2 = T³ e1.

    Returns
    -------
    ndarray, shape (6, 3)
        Columns J0, J1, J2.
    """
    J = np.zeros((6, 3))
    J[2, 0], J[1, 1], J[0, 2] = T, T**2, T**3
    return J


def eta1_directions(T: float) -> np.ndarray:
    """Taps of the sampled-data residual η1 in the lifted model (docs/derivation.md §14).

    J_η(i) = J0 η1(i) + J1 η1(i−1) + J2 η1(i−2), J0 = [T, −2, 1/T, 0, 0, 0],
    J1 = [−2T, 1, 0, 0, 0, 0], J2 = [T, 0, 0, 0, 0, 0] (ε_s coordinates, before F_e). They
    follow from ε1+ = (1 − Tβ1) ε1 + T ε2 − T l1 + T η1 of the 3-state ESO error: η1 enters
    ε1's recursion through the cofactor (z − 1)² (row 1: T, −2T, T), and rows 2–3 of the lifted
    model, which rebuild ε2(i+1), ε3(i+1) from the ε1 history, inherit it.

    η1 does not enter the tracking error r = v − ŝ directly (v comes from the TD, ŝ from the
    observer, neither from the plant): its ζ directions have zero r rows
    (:func:`zeta_directions`); it reaches r only through ε1 and B_r.

    Returns
    -------
    ndarray, shape (6, 3)
        Columns J0, J1, J2.
    """
    J = np.zeros((6, 3))
    J[:3, 0] = T, -2.0, 1.0 / T
    J[:2, 1] = -2.0 * T, 1.0
    J[0, 2] = T
    return J


def zeta_directions(Fe: np.ndarray, J: np.ndarray) -> np.ndarray:
    """E_t = [0₂; F_e J_t]: the taps in the closed-loop coordinates ζ = [r; ε_s] of §4.

    Parameters
    ----------
    Fe : ndarray, shape (6, 6)
        (I − G)⁻¹ of the lifted model.
    J : ndarray, shape (6, L)
        Taps in ε_s coordinates (:func:`delta_d_directions`, :func:`eta1_directions`).

    Returns
    -------
    ndarray, shape (8, L)
    """
    Fe = np.asarray(Fe, dtype=float)
    J = np.asarray(J, dtype=float)
    return np.vstack([np.zeros((2, J.shape[1])), Fe @ J])

