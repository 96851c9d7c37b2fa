"""Exact rational verification of the Theorem 1 LMI (docs/derivation.md §5).

Every IEEE double is a dyadic rational m·2^e, so a float matrix can be read *exactly*. This module
reads A_ζ, P and Q exactly, forms S = P − A_ζᵀ P A_ζ − Q with no rounding and decides positive
definiteness with exact integer arithmetic:

* all entries of a float matrix M share one power-of-two denominator, M = M_int / 2^k with M_int a
  matrix of Python integers; S is formed the same way, S = S_int / 2^k;
* a symmetric matrix is positive definite iff all its leading principal minors are positive
  (Sylvester's criterion); the minors are the pivots of the fraction-free (Bareiss) elimination of
  the integer matrix, and the LDLᵀ pivots are d_j = Δ_j / Δ_{j−1}.

Bareiss elimination does only exact integer divisions, so it is much faster than LDLᵀ on
:class:`fractions.Fraction` (no gcd per operation); on the 8×8 matrices of pamcert both S and the
LDLᵀ take about a millisecond.

**The check is one-sided.** A pass *proves* that the floats read exactly satisfy P ≻ 0 and
A_ζᵀ P A_ζ − P + Q ≺ 0 (no rounding anywhere). A failure only means "not verified": P may be a
slightly inaccurate float approximation of a valid certificate, and a different P (a larger
strictness margin δ, a better solver) may verify. A failure never shows the LMI infeasible; that
follows only from ρ(A_ζ) ≥ 1. Note also what is proved: the LMI for the *float* A_ζ and Q, i.e.
the matrices as pamcert computed them from the design, not for the real-number A_ζ the exact
design parameters define (they differ by rounding, relative ~1e-16 per entry).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from math import lcm
from numbers import Integral

import numpy as np

__all__ = [
    "ExactPDResult",
    "dyadic",
    "is_positive_definite_exact",
    "lmi_residual_exact",
    "lmi_residual_positive_exact",
    "positive_definite_exact",
    "positive_definite_float_exact",
]


@dataclass(frozen=True)
class ExactPDResult:
    """Outcome of an exact positive-definiteness test.

    Attributes
    ----------
    positive_definite : bool
        True only if the matrix is exactly symmetric and every LDLᵀ pivot is > 0 (proved).
    message : str
        What was found; on failure which entry or pivot failed (1-based indices).
    failed_pivot : int or None
        1-based index j of the first pivot d_j ≤ 0, None if none failed.
    pivot_value : float or None
        The failed pivot d_j = Δ_j/Δ_{j−1} (rounded to float), or the smallest pivot on success.
    """

    positive_definite: bool
    message: str
    failed_pivot: int | None = None
    pivot_value: float | None = None


def _as_rational_matrix(M: np.ndarray | Sequence[Sequence[object]]) -> list[list[Fraction]]:
    """Read a matrix exactly: floats as the dyadic rational they are, ints and Fractions as such.

    Raises
    ------
    ValueError
        If the matrix is not 2-D, or an entry is not finite or not a number.
    """
    arr = np.asarray(M, dtype=object)
    if arr.ndim != 2:
        raise ValueError(f"expected a 2-D matrix, got an array of shape {arr.shape}")
    out: list[list[Fraction]] = []
    for i, row in enumerate(arr):
        out_row: list[Fraction] = []
        for j, x in enumerate(row):
            if isinstance(x, bool | np.bool_):
                raise ValueError(f"entry ({i + 1},{j + 1}) is a bool, not a number")
            if isinstance(x, Fraction):
                out_row.append(x)
                continue
            if isinstance(x, Integral):
                out_row.append(Fraction(int(x)))
                continue
            try:
                xf = float(x)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"entry ({i + 1},{j + 1}) = {x!r} is not a number") from exc
            if not np.isfinite(xf):
                raise ValueError(f"entry ({i + 1},{j + 1}) = {xf} is not finite")
            out_row.append(Fraction(xf))
        out.append(out_row)
    return out


def _common_denominator(R: list[list[Fraction]]) -> tuple[list[list[int]], int]:
    """Write a rational matrix as M_int / den with integer entries and one positive den."""
    den = lcm(*(x.denominator for row in R for x in row))
    return [[x.numerator * (den // x.denominator) for x in row] for row in R], den


def dyadic(M: np.ndarray) -> tuple[list, int]:
    """Write a finite float array exactly as M_int · 2^(−k), k ≥ 0, M_int integers.

    The one dyadic splitting of the package (this module's exact tests and the exact mode of
    :func:`pamcert.certificate.support.filtered_support_infinite` use it). ``M_int`` is nested
    lists shaped like ``M`` (a list for a vector, a list of rows for a matrix); k is the
    smallest exponent that makes every entry an integer (0 when all entries are integers).
    """
    arr = np.asarray(M, dtype=float)
    flat = [float(x).as_integer_ratio() for x in arr.ravel()]
    k = max((d.bit_length() - 1 for _, d in flat), default=0)
    ints = [n << (k - (d.bit_length() - 1)) for n, d in flat]
    return np.array(ints, dtype=object).reshape(arr.shape).tolist(), k


def _leading_minors_positive(M: list[list[int]]) -> tuple[int | None, list[int]]:
    """Bareiss fraction-free elimination of a square integer matrix, without pivoting.

    Returns ``(failed, minors)``: ``minors[j]`` is the leading principal minor Δ_{j+1} for the
    minors computed; ``failed`` is the 0-based index of the first Δ_{j+1} ≤ 0, or None.
    Every division is exact (Bareiss' theorem), so this is exact integer arithmetic.
    """
    n = len(M)
    a = [row[:] for row in M]
    minors: list[int] = []
    prev = 1
    for k in range(n):
        pivot = a[k][k]
        minors.append(pivot)
        if pivot <= 0:
            return k, minors
        for i in range(k + 1, n):
            aik = a[i][k]
            row_i, row_k = a[i], a[k]
            for j in range(k + 1, n):
                row_i[j] = (pivot * row_i[j] - aik * row_k[j]) // prev
        prev = pivot
    return None, minors


def _to_float(x: Fraction) -> float:
    """Nearest float of a Fraction, ±inf beyond the float range (never OverflowError)."""
    try:
        return float(x)
    except OverflowError:
        return float("inf") if x > 0 else float("-inf")


def _congruence_dominant(M: list[list[int]]) -> bool:
    """A sufficient exact test of M ≻ 0 for a symmetric integer matrix M, cheaper than the
    LDLᵀ of long integers.

    W = L⁻ᵀ from a floating-point Cholesky factor L of (a float image of) M is any float
    matrix, read exactly; T = Wᵀ M W is computed in exact integer arithmetic. If T has a
    positive diagonal and is strictly diagonally dominant, T ≻ 0 (Gershgorin), so W is
    nonsingular (T would be singular otherwise) and M ≻ 0 (Sylvester's law of inertia).
    False says nothing (the float factorisation failed or was not accurate enough).
    """
    n = len(M)
    top = max((abs(x) for row in M for x in row), default=0)
    if top == 0:
        return False
    shift = max(top.bit_length() - 60, 0)
    Mf = np.array([[float(x >> shift) for x in row] for row in M])
    try:
        L = np.linalg.cholesky(Mf)
        W = np.linalg.inv(L).T
    except np.linalg.LinAlgError:
        return False
    if not np.all(np.isfinite(W)):
        return False
    W_int, _ = dyadic(W)            # the scale 2^(2k) > 0 does not change any sign below
    Wo = np.array(W_int, dtype=object)
    T = Wo.T.dot(np.array(M, dtype=object)).dot(Wo)
    for i in range(n):
        off = sum(abs(T[i, j]) for j in range(n) if j != i)
        if not T[i, i] > off:
            return False
    return True


def _pd_integer_matrix(M: list[list[int]], name: str, den: int = 1, *,
                       congruence: bool = False) -> ExactPDResult:
    """Exact PD test of the matrix M/den (M integer, den > 0: the signs are those of M's).

    ``congruence``: try :func:`_congruence_dominant` first (a proof when it succeeds; the
    exact LDLᵀ otherwise)."""
    n = len(M)
    if any(len(row) != n for row in M):
        raise ValueError(f"{name} is not square")
    for i in range(n):
        for j in range(i + 1, n):
            if M[i][j] != M[j][i]:
                return ExactPDResult(False, f"{name} is not exactly symmetric: entry "
                                     f"({i + 1},{j + 1}) != ({j + 1},{i + 1})")
    if n == 0:
        return ExactPDResult(False, f"{name} is empty")
    if congruence and _congruence_dominant(M):
        return ExactPDResult(True, f"{name} is positive definite: its exact congruence W'SW "
                             f"by a float inverse Cholesky factor W is strictly diagonally "
                             f"dominant with a positive diagonal")
    failed, minors = _leading_minors_positive(M)
    pivots = [Fraction(minors[0], den)] + [Fraction(minors[j], minors[j - 1] * den)
                                           for j in range(1, len(minors))]
    if failed is not None:
        d = _to_float(pivots[failed])
        return ExactPDResult(False, f"{name} is not positive definite: exact LDL' pivot "
                             f"{failed + 1} of {n} is {d:.6g} <= 0", failed + 1, d)
    smallest = min(pivots)
    return ExactPDResult(True, f"{name} is positive definite: all {n} exact LDL' pivots > 0 "
                         f"(smallest {_to_float(smallest):.6g})", None, _to_float(smallest))


def positive_definite_exact(M: np.ndarray | Sequence[Sequence[object]], *,
                            name: str = "M", congruence: bool = False) -> ExactPDResult:
    """Exact positive-definiteness test with a detailed result.

    Parameters
    ----------
    M : array_like, n×n
        Floats (read exactly as the dyadic rationals they are), ints or Fractions.
    name : str
        How the matrix is named in the message.
    congruence : bool
        Try the cheaper sufficient test first (an exact congruence by a float inverse
        Cholesky factor, then strict diagonal dominance); the LDLᵀ decides when it does not
        succeed. Either way a True is a proof.

    Returns
    -------
    ExactPDResult
        ``positive_definite`` is True iff M is exactly symmetric and all leading principal
        minors Δ_j (equivalently all LDLᵀ pivots d_j = Δ_j/Δ_{j−1}) are > 0. Non-finite entries
        give False (not verified), never an exception.

    Examples
    --------
    >>> positive_definite_exact([[2.0, 1.0], [1.0, 2.0]]).positive_definite
    True
    >>> positive_definite_exact([[1.0, 2.0], [2.0, 1.0]]).message
    "M is not positive definite: exact LDL' pivot 2 of 2 is -3 <= 0"
    """
    arr = np.asarray(M, dtype=object)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {arr.shape}")
    try:
        R = _as_rational_matrix(arr)
    except ValueError as exc:
        return ExactPDResult(False, f"{name} not verified: {exc}")
    M_int, den = _common_denominator(R)  # den > 0 does not change the signs of the minors
    return _pd_integer_matrix(M_int, name, den, congruence=congruence)


def positive_definite_float_exact(M: np.ndarray, *, name: str = "M",
                                  congruence: bool = False) -> ExactPDResult:
    """:func:`positive_definite_exact` for a finite float matrix, read by :func:`dyadic`
    (M = M_int 2^(−k), faster than one Fraction per entry; the same exact test)."""
    arr = np.asarray(M, dtype=float)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        return ExactPDResult(False, f"{name} not verified: non-finite entries")
    M_int, k = dyadic(arr)
    return _pd_integer_matrix(M_int, name, 1 << k, congruence=congruence)


def is_positive_definite_exact(M: np.ndarray | Sequence[Sequence[object]]) -> tuple[bool, str]:
    """Prove (or fail to prove) that a matrix is symmetric positive definite, exactly.

    Every float is read exactly (``fractions.Fraction(float)``: no rounding), symmetry is
    compared exactly, and the LDLᵀ pivots are computed in exact integer arithmetic
    (fraction-free Bareiss elimination of the matrix scaled to integers; pivot j is
    Δ_j/Δ_{j−1}, the ratio of leading principal minors). M ≻ 0 iff every pivot is > 0.

    One-sided: True proves M ≻ 0. False means only "not verified" for *these* floats.

    Returns
    -------
    (bool, str)
        Whether M is proved positive definite, and a message naming the failing entry or
        pivot (1-based).

    Examples
    --------
    >>> is_positive_definite_exact(np.array([[2.0, 1.0], [1.0, 2.0]]))[0]
    True
    >>> ok, why = is_positive_definite_exact(np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0],
    ...                                                [0.0, 0.0, 1.0]]))
    >>> ok, why
    (False, "M is not positive definite: exact LDL' pivot 2 of 3 is 0 <= 0")
    """
    r = positive_definite_exact(M)
    return r.positive_definite, r.message


def _matmul_int(X: list[list[int]], Y: list[list[int]]) -> list[list[int]]:
    """X Y of integer matrices, exactly (Python integers; numpy's object dot loops in C)."""
    return np.array(X, dtype=object).dot(np.array(Y, dtype=object)).tolist()


def lmi_residual_scaled(A: np.ndarray, P: np.ndarray, Q: np.ndarray) -> tuple[list[list[int]], int]:
    """S = P − AᵀPA − Q exactly, as an integer matrix S_int and exponent k with S = S_int·2^(−k).

    A, P, Q must be finite float matrices; each is read exactly as M_int·2^(−k_M). Then
    S·2^(2k_A + k_P + k_Q) = P_int 2^(2k_A+k_Q) − A_intᵀ P_int A_int 2^(k_Q) − Q_int 2^(2k_A+k_P)
    is an integer matrix computed with Python integers (no rounding).

    Raises
    ------
    ValueError
        On shape mismatch or non-finite entries.
    """
    A, P, Q = (np.asarray(X, dtype=float) for X in (A, P, Q))
    n = A.shape[0]
    for name, X in (("A", A), ("P", P), ("Q", Q)):
        if X.shape != (n, n):
            raise ValueError(f"{name} must be {n}x{n}, got shape {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ValueError(f"{name} has non-finite entries")
    Ai, ka = dyadic(A)
    Pi, kp = dyadic(P)
    Qi, kq = dyadic(Q)
    At = [list(col) for col in zip(*Ai, strict=True)]
    APA = _matmul_int(_matmul_int(At, Pi), Ai)  # scale 2^(2ka + kp)
    sp, sa, sq = 2 * ka + kq, kq, 2 * ka + kp
    S = [[(Pi[i][j] << sp) - (APA[i][j] << sa) - (Qi[i][j] << sq) for j in range(n)]
         for i in range(n)]
    return S, 2 * ka + kp + kq


def lmi_residual_exact(A: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The Theorem 1 residual S = P − AᵀPA − Q in exact rational arithmetic.

    A, P, Q are read exactly from their floats. The LMI A'PA − P + Q ≺ 0 holds iff S ≻ 0.

    Returns
    -------
    numpy.ndarray of dtype object, n×n
        Entries are :class:`fractions.Fraction` (denominators powers of two).

    Examples
    --------
    >>> S = lmi_residual_exact(np.array([[0.5]]), np.array([[2.0]]), np.array([[1.0]]))
    >>> S[0, 0]
    Fraction(1, 2)
    """
    S_int, k = lmi_residual_scaled(A, P, Q)
    den = 1 << k
    out = np.empty((len(S_int), len(S_int)), dtype=object)
    for i, row in enumerate(S_int):
        for j, x in enumerate(row):
            out[i, j] = Fraction(x, den)
    return out


def lmi_residual_positive_exact(A: np.ndarray, P: np.ndarray, Q: np.ndarray, *,
                                name: str = "S = P - A'PA - Q",
                                congruence: bool = False) -> ExactPDResult:
    """Exact test of S = P − AᵀPA − Q ≻ 0 alone (float A, P, Q read exactly).

    :func:`lmi_verify_exact` without its P ≻ 0 test: for several A with one P (the corners
    of a polytope), P ≻ 0 is checked once by :func:`positive_definite_exact` instead.
    A non-finite entry or a shape mismatch gives "not verified", never an exception.
    ``congruence`` as in :func:`positive_definite_exact`.

    Examples
    --------
    >>> lmi_residual_positive_exact(np.array([[0.5]]), np.array([[2.0]]),
    ...                             np.array([[1.0]])).positive_definite
    True
    """
    try:
        S_int, k = lmi_residual_scaled(A, P, Q)
    except ValueError as exc:
        return ExactPDResult(False, f"{name} not verified: {exc}")
    return _pd_integer_matrix(S_int, name, 1 << k, congruence=congruence)


def lmi_verify_exact(A: np.ndarray, P: np.ndarray, Q: np.ndarray) -> tuple[ExactPDResult,
                                                                          ExactPDResult]:
    """Exact check of Theorem 1 for float A, P, Q: (P ≻ 0 result, S ≻ 0 result).

    Both must be ``positive_definite`` for a proof of P = Pᵀ ≻ 0 and AᵀPA − P + Q ≺ 0.
    A non-finite entry makes both results "not verified".

    Examples
    --------
    >>> rp, rs = lmi_verify_exact(np.array([[0.5]]), np.array([[2.0]]), np.array([[1.0]]))
    >>> rp.positive_definite, rs.positive_definite
    (True, True)
    """
    rp = positive_definite_exact(P, name="P")
    try:
        S_int, k = lmi_residual_scaled(A, P, Q)
    except ValueError as exc:
        return rp, ExactPDResult(False, f"S not verified: {exc}")
    return rp, _pd_integer_matrix(S_int, "S = P - A'PA - Q", 1 << k)
