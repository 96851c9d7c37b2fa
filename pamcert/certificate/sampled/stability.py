"""Robust stability of the real sampled loop over the plant box (docs/derivation.md §17).

A quadratic Lyapunov function that contracts every corner matrix of the box, with the
interpolation remainder bounded in its norm, proved in exact rational arithmetic
(:func:`robust_stability`), and the stage that reports it (:func:`sampled_stability`). The
argument is written out in :mod:`pamcert.certificate.sampled`.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from pamcert.certificate.sampled.loop import (
    LOOP_STATES,
    Array,
    ControllerMaps,
    Mode,
    ParameterBox,
    _second_derivative_bound,
    _series_coefficients,
    controller_maps,
    dominant_mode,
    parameter_box,
    plant_zoh_series,
    sampled_loop,
)
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.model import Model

# ------------------------------------------------------------------------------------------
# robust stability: a common quadratic Lyapunov function, proved exactly
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobustStability:
    """Outcome of :func:`robust_stability`.

    Attributes
    ----------
    proved : bool
        ρ(M) < 1 for every plant of the box (proved).
    rho_corners : list of float
        ρ(M_k) at the corners (floating point).
    rho_max : float
        max of ``rho_corners`` and of a 5×5 grid of the box (a lower bound of the worst ρ,
        evidence, not proof).
    worst : Mode
        The dominant mode at the plant with the largest ρ found.
    worst_plant : (a1, b0')
    nominal : Mode
        The dominant mode of the nominal plant at θ0 = 0.
    epsilon : float
        ‖Δ‖₂ bound of the interpolation remainder (plus rounding allowance).
    q, lambda_max : float
        P − M_kᵀ P M_k ⪰ (1 − rate²) P ⪰ q I at every corner and λ_max(P) ≤ lambda_max
        (exact).
    slack : float
        1 − rate − ε √(λ_max/λ_min) (> 0 for a proof): ρ(M) ≤ 1 − slack on the box.
    message : str
    seconds : float
    method : str
        Where the proved P came from: "lyapunov" (a Lyapunov equation of the mean corner
        matrix, tried first) or "sdp" (the common-P SDP, the fallback); "" when not proved.
    sdp_status : str
        The SDP's last solver status ("not run" when a Lyapunov candidate proved it).
    pieces : int
        Into how many pieces the box was cut, one quadratic Lyapunov function each (1: one
        common P for the whole box); q, lambda_max, slack, rate, lambda_min are then the
        weakest piece's, epsilon the largest.
    rate : float
        r with M_kᵀ P M_k ⪯ r² P at every corner (exact; r² = 1 − c, c dyadic).
    lambda_min : float
        λ_min(P) ≥ lambda_min (exact).
    parts : dict
        Seconds per part: "corners" (loop matrices at the corners, every piece), "grid" (the
        evidence grid), "candidates" (Lyapunov candidates and their float scores, SDP
        included), "sdp" (the SDP solves alone), "exact" (the rational checks). Not in
        :meth:`to_dict` (a time is not a property of the design).
    """

    proved: bool
    rho_corners: list[float]
    rho_max: float
    worst: Mode
    worst_plant: tuple[float, float]
    nominal: Mode
    epsilon: float
    q: float
    lambda_max: float
    slack: float
    message: str
    seconds: float
    method: str = ""
    sdp_status: str = "not run"
    pieces: int = 1
    rate: float = math.nan
    lambda_min: float = math.nan
    parts: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"proved": self.proved, "rho_corners": [float(r) for r in self.rho_corners],
                "rho_max": float(self.rho_max), "worst_mode": self.worst.to_dict(),
                "worst_plant": {"a1": self.worst_plant[0], "b0": self.worst_plant[1]},
                "nominal_mode": self.nominal.to_dict(), "epsilon": float(self.epsilon),
                "q": float(self.q), "lambda_max_P": float(self.lambda_max),
                "slack": float(self.slack), "message": self.message, "method": self.method,
                "sdp_status": self.sdp_status, "pieces": self.pieces,
                "rate": float(self.rate), "lambda_min_P": float(self.lambda_min)}


def _interpolation_remainder(box: ParameterBox, T: float, K_u: Array) -> Array:
    """Entry-wise bound |Δ| (14×14, loop coordinates) of M(a1, b0') minus the bilinear
    interpolation of the corners: nonzero in the two plant rows only.

    Φ_ij(a1) − (linear interpolation) ≤ (Δa)²/8 max|Φ_ij''|, and b0' Γ_r(a1) minus its
    bilinear interpolation is b0' (Γ_r − linear interpolation), ≤ b̄0' (Δa)²/8 max|Γ_r''|
    (each times |K_u| in the row's input part). A rounding allowance of the float corner rows
    (64 ulp of each entry's magnitude) is added.
    """
    c = _series_coefficients(T)
    amax = max(abs(box.a_lo), abs(box.a_hi))
    h2 = (box.a_hi - box.a_lo) ** 2 / 8.0
    dphi = np.array([[h2 * _second_derivative_bound(c["phi11"], amax),
                      h2 * _second_derivative_bound(c["phi12"], amax)],
                     [h2 * _second_derivative_bound(c["phi21"], amax),
                      h2 * _second_derivative_bound(c["phi22"], amax)]])
    dgam = np.array([box.beta_hi * h2 * _second_derivative_bound(c[k], amax)
                     for k in ("gamma1", "gamma2")])
    Phi, Gam = plant_zoh_series(amax, T)
    ku = np.abs(np.asarray(K_u, dtype=float)[list(LOOP_STATES)])
    n = len(LOOP_STATES)
    E = np.zeros((n, n))
    ulp = 64.0 * np.finfo(float).eps
    for r in (0, 1):
        E[r] = (dgam[r] + ulp * box.beta_hi * abs(Gam[r])) * ku
        E[r, 0:2] += dphi[r] + ulp * (np.abs(Phi[r]) + 1.0)
    return E


def _candidate_P(Ms: Sequence[Array]) -> list[Array]:
    """Lyapunov matrices to try first (fast): of the average corner matrix, scaled towards the
    unit circle (M/r for r between ρ and 1: a P whose decrease is robust to the corner
    differences)."""
    from pamcert.certificate.lmi import lyapunov_solution

    Mc = sum(Ms) / len(Ms)
    rho = max(float(np.max(np.abs(np.linalg.eigvals(M)))) for M in Ms)
    out = []
    eye = np.eye(Mc.shape[0])
    for t in (0.5, 0.25, 0.75, 0.1, 0.9, 1.0):
        r = rho + t * (1.0 - rho)
        if not r > rho:
            continue
        try:
            out.append(lyapunov_solution(Mc / r, eye))
        except (np.linalg.LinAlgError, ValueError):
            continue
    return [P for P in out if np.all(np.isfinite(P))]


SDP_RATE_FRACTIONS: tuple[float, ...] = (0.5, 0.05)
"""Decrease rates δ the common-P SDP asks for, as fractions of 1 − ρ_c² (ρ_c the largest
corner spectral radius; no common P can have δ ≥ 1 − ρ_c²), tried in order."""


def _sdp_candidates(Ms: Sequence[Array], rho_c: float, info: dict) -> Iterator[Array]:
    """Common Lyapunov matrices of the corners from an SDP (cvxpy + Clarabel), one per rate.

    In the coordinates of the congruence P = L X Lᵀ, L the Cholesky factor of the Lyapunov
    solution P0 of the mean corner matrix (so that X ≈ I is well scaled): minimise trace X
    subject to X ⪰ I and (1 − δ) X − Ãₖᵀ X Ãₖ ⪰ 0 at every corner (Ãₖ = Lᵀ Mₖ L⁻ᵀ), i.e.
    Mₖᵀ P Mₖ ⪯ (1 − δ) P. For δ below the best common rate the problem is strictly feasible,
    so its solution keeps a decrease δ P under the rounding of P and under perturbations of
    the corners of relative size ≪ δ / cond(P). Every answer (also "optimal_inaccurate") is
    only a candidate: the caller checks it in floating point and then exactly. ``info``
    receives the status of the last solve.
    """
    from pamcert.certificate.lmi import lyapunov_solution

    n = Ms[0].shape[0]
    Mc = sum(Ms) / len(Ms)
    try:
        import cvxpy as cp

        P0 = lyapunov_solution(Mc / (rho_c + 0.5 * (1.0 - rho_c)), np.eye(n))
        L = np.linalg.cholesky(0.5 * (P0 + P0.T))
    except (ImportError, np.linalg.LinAlgError, ValueError) as exc:
        info["sdp"] = f"not run ({type(exc).__name__}: {exc})"
        return
    L_inv = np.linalg.inv(L)
    As = [L.T @ M @ L_inv.T for M in Ms]
    eye = np.eye(n)
    X = cp.Variable((n, n), symmetric=True)
    d = cp.Parameter(nonneg=True)
    cons = [X >> eye]
    for A in As:
        S = (1.0 - d) * X - A.T @ X @ A
        cons.append(0.5 * (S + S.T) >> 0)
    prob = cp.Problem(cp.Minimize(cp.trace(X)), cons)
    for frac in SDP_RATE_FRACTIONS:
        d.value = frac * (1.0 - rho_c * rho_c)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():      # "solution may be inaccurate": the exact
                warnings.simplefilter("ignore")  # check decides, a warning would be noise
                prob.solve(solver=cp.CLARABEL)
            info["sdp"] = f"{prob.status} (rate fraction {frac:g})"
        except Exception as exc:  # noqa: BLE001 - any solver failure: no candidate, say why
            info["sdp"] = f"solver error ({type(exc).__name__}: {exc})"
            continue
        finally:
            info["sdp_s"] = info.get("sdp_s", 0.0) + time.perf_counter() - t0
        if X.value is not None and np.all(np.isfinite(X.value)):
            Xv = 0.5 * (X.value + X.value.T)
            yield L @ Xv @ L.T


def _on_grid(X: Array, bits: int) -> tuple[Array, float]:
    """X rounded to the grid g = 2^(⌊log2 max|X|⌋ − bits) and g (exact: scaling by a power of
    two and rounding to an integer are exact in floating point; |X − X̃| ≤ g/2 entry-wise).

    Few bits below the largest entry make small integers in the exact arithmetic (the cost
    of the exact LDLᵀ grows with their length); the dyadic denominators of a float matrix
    are otherwise set by its *smallest* entries."""
    top = float(np.max(np.abs(X)))
    if not (np.isfinite(top) and top > 0):
        return X.copy(), 0.0
    g = math.ldexp(1.0, math.frexp(top)[1] - 1 - bits)
    return np.round(X / g) * g, g


_P_BITS = 32
"""Bits of the candidate P below its largest entry (any symmetric P serves as the certificate:
the rounding only moves its decrease by ~2^-32 λ̄ (1 + ‖M‖²), which the score then sees)."""
_M_BITS = 40
"""Bits of the corner matrices below their largest entry (the rounding is an input of the
remainder ε: ≤ 2^-41 max|M| per entry)."""


def _rounded(P: Array) -> Array:
    """P symmetrised and put on the grid of :data:`_P_BITS` (exactly symmetric)."""
    return _on_grid(0.5 * (P + P.T), _P_BITS)[0]


@dataclass(frozen=True)
class _Score:
    """A candidate P in floating point: the contraction it shows at the corners
    (Mₖᵀ P Mₖ ⪯ (1 − c) P) and its eigenvalue range, with the margins the exact checks use."""

    c: float           # dyadic, 16 significant bits, below the float decrease c_f
    lam_lo: float      # below λ_min(P)
    lam_hi: float      # above λ_max(P)
    slack: float       # 1 − r − s, r = √(1 − c), s = ε √(λ̄/λ_) (float, for ranking)


def _float_score(P: Array, Ms: Sequence[Array], eps: float) -> _Score | None:
    """The :class:`_Score` of a (rounded) candidate, or None when it cannot prove anything:
    P not positive definite, no contraction, or a margin below the floating-point error.

    c_f = 1 − max_k λ_max(L⁻¹ MₖᵀPMₖ L⁻ᵀ), P = L Lᵀ (the best contraction of P at the
    corners); the exact check asks for c = ¾ c_f, so its margin is ¼ c_f P. That margin must
    exceed the error of the float estimate, about u cond(P) relative to P (u the unit
    roundoff; asked 64× over). The gate only spares hopeless exact checks: the exact check
    alone decides.
    """
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return None
    lam = np.linalg.eigvalsh(P)
    if not (np.all(np.isfinite(lam)) and lam[0] > 0):
        return None
    L_inv = np.linalg.inv(L)
    r2 = max(float(np.linalg.eigvalsh(L_inv @ (M.T @ P @ M) @ L_inv.T)[-1]) for M in Ms)
    c_f = 1.0 - r2
    kappa = float(lam[-1] / lam[0])
    err = 64.0 * np.finfo(float).eps * kappa
    if not (np.isfinite(c_f) and 0.25 * c_f > err):
        return None
    c = math.ldexp(math.floor(math.ldexp(0.75 * c_f, 16 - math.frexp(0.75 * c_f)[1])),
                   math.frexp(0.75 * c_f)[1] - 16)
    lam_lo, lam_hi = 0.5 * float(lam[0]), 1.01 * float(lam[-1])
    slack = 1.0 - math.sqrt(1.0 - c) - eps * math.sqrt(lam_hi / lam_lo)
    if not slack > 0:
        return None
    return _Score(c, lam_lo, lam_hi, slack)


def _box_slack_positive(c: float, eps: float, lam_lo: float, lam_hi: float) -> bool:
    """Decide r + s < 1 exactly, r = √(1 − c), s² = ε² λ̄/λ_ (rationals read from the floats):
    with s < 1 it is (1 − s)² > 1 − c, i.e. c + s² > 2 s, i.e. (c + s²)² > 4 s²."""
    from fractions import Fraction

    s2 = Fraction(eps) ** 2 * Fraction(lam_hi) / Fraction(lam_lo)
    cf = Fraction(c)
    return s2 < 1 and 0 < cf <= 1 and (cf + s2) ** 2 > 4 * s2


def _product_is_exact(c: float, P: Array) -> bool:
    """Whether the float product c·P is exact entry by entry: the significant bits of c and
    of each entry add up to at most 53, and no product leaves the normal range."""
    num = abs(c.as_integer_ratio()[0])
    bits_c = num.bit_length() - ((num & -num).bit_length() - 1)
    mant = np.abs(np.frexp(P)[0][P != 0])
    if mant.size == 0:
        return True
    ints = np.ldexp(mant, 53).astype(np.int64)
    bits_p = 53 - np.log2((ints & -ints).astype(float)).astype(int)
    lo = float(np.min(np.abs(P[P != 0]))) * abs(c)
    hi = float(np.max(np.abs(P))) * abs(c)
    return bool(np.all(bits_p + bits_c <= 53) and lo > 1e-300 and hi < 1e300)


def _shift_exact(P: Array, lam: float, sign: float) -> Array:
    """sign (P − lam I) in floating point, checked exact on the diagonal (the only entries
    that change); if not, the exact matrix as Fractions."""
    from fractions import Fraction

    n = P.shape[0]
    sg = Fraction(1 if sign > 0 else -1)     # a Fraction: a float factor would round
    F = float(sg) * (P - lam * np.eye(n))
    want = [sg * (Fraction(float(P[i, i])) - Fraction(lam)) for i in range(n)]
    if all(Fraction(float(F[i, i])) == want[i] for i in range(n)):
        return F
    G = np.array([[sg * Fraction(float(x)) for x in row] for row in P], dtype=object)
    for i in range(n):
        G[i, i] = want[i]
    return G


def _verify_exact(P: Array, Ms: Sequence[Array], sc: _Score, eps: float,
                  corners: Sequence[tuple[float, float]]) -> str:
    """Exact rational checks (module docstring): P − λ_ I ≻ 0, λ̄ I − P ≻ 0, the box slack
    r + ε √(λ̄/λ_) < 1 and (1 − c) P − MₖᵀPMₖ ≻ 0 at every corner: "" when all hold, else
    the first failure. The cheap checks (no products) come first; each positive-definiteness
    test tries the exact congruence first (:func:`~pamcert.certificate.exact
    .positive_definite_exact`)."""
    from pamcert.certificate.exact import (
        lmi_residual_positive_exact,
        positive_definite_exact,
        positive_definite_float_exact,
    )

    for F, what in ((_shift_exact(P, sc.lam_lo, 1.0), "lambda_min"),
                    (_shift_exact(P, sc.lam_hi, -1.0), "lambda_max")):
        name = f"{what} bound of P"
        r = (positive_definite_float_exact(F, name=name, congruence=True) if F.dtype != object
             else positive_definite_exact(F, name=name, congruence=True))
        if not r.positive_definite:
            return f"{what}(P) bound not verified: {r.message}"
    if not _box_slack_positive(sc.c, eps, sc.lam_lo, sc.lam_hi):
        return "the interpolation remainder is too large for the contraction (exact)"
    if not _product_is_exact(sc.c, P):
        return "c P is not exact in floating point"        # never with the grids used
    Q = sc.c * P
    for k, M in enumerate(Ms):
        rs = lmi_residual_positive_exact(M, P, Q, name="(1 - c) P - M'PM", congruence=True)
        if not rs.positive_definite:
            return (f"corner {k + 1} (a1 = {corners[k][0]:.6g}, b0' = {corners[k][1]:.6g}) "
                    f"not verified exactly: {rs.message}")
    return ""


def _worst_mode_on_grid(maps: ControllerMaps, box: ParameterBox, T: float,
                        first_corner: tuple[float, float], first_M: Array
                        ) -> tuple[float, tuple[float, float], Array]:
    """(ρ, (a1, b0'), M) of the largest spectral radius on a 5 × 5 grid of the box.

    Starts from the first corner (returned only when no grid point has ρ > −1).
    """
    worst_rho, worst_pl, worst_M = -1.0, first_corner, first_M
    for a in np.linspace(box.a_lo, box.a_hi, 5):
        for b in np.linspace(box.beta_lo, box.beta_hi, 5):
            M = sampled_loop(maps, a, b, T, zoh=plant_zoh_series(a, T)).M_loop
            r = float(np.max(np.abs(np.linalg.eigvals(M))))
            if r > worst_rho:
                worst_rho, worst_pl, worst_M = r, (float(a), float(b)), M
    return worst_rho, worst_pl, worst_M


def _corner_matrices(maps: ControllerMaps, box: ParameterBox, T: float
                     ) -> tuple[list[Array], Array]:
    """The loop matrices M_k at the corners (plant rows from the power series) and the
    entry-wise interpolation remainder, both balanced by one diagonal similarity of powers
    of two (exact in floating point; ρ and the Lyapunov argument are invariant under it);
    the M_k rounded to the grid of :data:`_M_BITS`, the rounding added to the remainder."""
    from scipy.linalg import matrix_balance

    Ms = []
    for a, b in box.corners():
        Ms.append(sampled_loop(maps, a, b, T, zoh=plant_zoh_series(a, T)).M_loop)
    _, (scale, _perm) = matrix_balance(sum(Ms) / len(Ms), permute=False, separate=True)
    scale = np.exp2(np.round(np.log2(scale)))
    E = _interpolation_remainder(box, T, maps.K_u) / scale[:, None] * scale[None, :]
    Ms = [M / scale[:, None] * scale[None, :] for M in Ms]
    # one grid for the four corners (a convex combination of grid matrices stays within g/2
    # of the combination of the unrounded ones, entry by entry)
    _, g = _on_grid(np.stack(Ms), _M_BITS)
    return [np.round(M / g) * g for M in Ms], E + 0.5 * g


def _candidates(Ms: Sequence[Array], rho_c: float, eps: float, info: dict, *, sdp: bool
                ) -> Iterator[tuple[str, Array, _Score]]:
    """(method, rounded P, float score) of every candidate worth an exact check, in order:
    the Lyapunov candidates by decreasing slack (fast), then the SDP's (the fallback)."""
    scored = []
    for P in _candidate_P(Ms):
        P = _rounded(P)
        s = _float_score(P, Ms, eps)
        if s is not None:
            scored.append((s.slack, P, s))
    scored.sort(key=lambda item: -item[0])
    for _, P, s in scored:
        yield "lyapunov", P, s
    if not sdp:
        return
    info["sdp_tried"] = True
    for P in _sdp_candidates(Ms, rho_c, info):
        P = _rounded(P)
        s = _float_score(P, Ms, eps)
        if s is not None:
            yield "sdp", P, s


@dataclass(frozen=True)
class _Proof:
    """Outcome of the Lyapunov argument on one box (or on the pieces of a split box)."""

    proved: bool
    rate: float
    lam_lo: float
    lam_hi: float
    slack: float
    c: float
    eps: float
    message: str
    method: str = ""
    sdp_status: str = "not run"
    pieces: int = 1


def _tick(clock: dict[str, float], part: str, since: float) -> float:
    """Add the seconds since ``since`` to ``clock[part]``; returns now."""
    now = time.perf_counter()
    clock[part] = clock.get(part, 0.0) + now - since
    return now


def _prove_piece(maps: ControllerMaps, box: ParameterBox, T: float, *, exact: bool,
                 sdp: bool, clock: dict[str, float],
                 corner_matrices: tuple[list[Array], Array] | None = None) -> _Proof:
    """One quadratic Lyapunov function for the whole of ``box`` (module docstring); seconds
    per part are added to ``clock``; ``corner_matrices``: :func:`_corner_matrices` of the
    box when the caller has them."""
    corners = box.corners()
    t0 = time.perf_counter()
    Ms, E = _corner_matrices(maps, box, T) if corner_matrices is None else corner_matrices
    _tick(clock, "corners", t0)
    rho_c = max(float(np.max(np.abs(np.linalg.eigvals(M)))) for M in Ms)
    eps = float(np.linalg.norm(E)) * (1.0 + 1e-12)    # Frobenius ≥ spectral norm
    info: dict = {"sdp": "not run", "sdp_tried": False}
    nan = math.nan
    last = ("no common quadratic Lyapunov function found for the corner plants "
            "(floating point)")
    t0 = time.perf_counter()
    for method, P, sc in _candidates(Ms, rho_c, eps, info, sdp=sdp):
        _tick(clock, "candidates", t0)
        rate = math.sqrt(1.0 - sc.c)
        if not exact:
            return _Proof(False, rate, sc.lam_lo, sc.lam_hi, sc.slack, sc.c, eps,
                          "floating-point estimate only (not a proof)", method, info["sdp"])
        t1 = time.perf_counter()
        why = _verify_exact(P, Ms, sc, eps, corners)
        t0 = _tick(clock, "exact", t1)
        if why:
            last = why
            continue
        clock["sdp"] = clock.get("sdp", 0.0) + info.get("sdp_s", 0.0)
        how = ("SDP (cvxpy + Clarabel)" if method == "sdp"
               else "Lyapunov equation of the mean corner plant")
        s = eps * math.sqrt(sc.lam_hi / sc.lam_lo)
        return _Proof(True, rate, sc.lam_lo, sc.lam_hi, sc.slack, sc.c, eps,
                      f"quadratic Lyapunov function ({how}) proved in exact rational "
                      f"arithmetic: M_k'PM_k <= {rate:.6g}^2 P at the 4 corners, "
                      f"{sc.lam_lo:.4g} I <= P <= {sc.lam_hi:.4g} I, interpolation remainder "
                      f"epsilon = {eps:.3g} (at most {s:.3g} in the P-norm), so "
                      f"rho(M) <= {rate + s:.6g} < 1 on the box", method, info["sdp"])
    _tick(clock, "candidates", t0)
    clock["sdp"] = clock.get("sdp", 0.0) + info.get("sdp_s", 0.0)
    tried = f"; SDP for a common P: {info['sdp']}" if info["sdp_tried"] else ""
    return _Proof(False, nan, nan, nan, nan, nan, eps, f"{last}{tried}", "", info["sdp"])


SPLIT_DEPTH = 2
"""How many times a box without one common P is halved (at most 2^SPLIT_DEPTH pieces)."""


def _halves(box: ParameterBox, rho_corners: Sequence[float]) -> tuple[str, list[ParameterBox]]:
    """The box halved across the parameter ρ varies more with at the corners (order of
    :meth:`ParameterBox.corners`: (a_lo, β_lo), (a_lo, β_hi), (a_hi, β_lo), (a_hi, β_hi))."""
    r = list(rho_corners)
    along_a = max(abs(r[2] - r[0]), abs(r[3] - r[1])) >= max(abs(r[1] - r[0]),
                                                             abs(r[3] - r[2]))
    if along_a:
        mid = 0.5 * (box.a_lo + box.a_hi)
        return "a1", [replace(box, a_hi=mid), replace(box, a_lo=mid)]
    mid = 0.5 * (box.beta_lo + box.beta_hi)
    return "b0'", [replace(box, beta_hi=mid), replace(box, beta_lo=mid)]


def _prove(maps: ControllerMaps, box: ParameterBox, T: float, *, exact: bool, sdp: bool,
           depth: int, clock: dict[str, float],
           corner_matrices: tuple[list[Array], Array] | None = None) -> _Proof:
    """:func:`_prove_piece` on the box, else on its two halves (recursively, ``depth``
    times), one Lyapunov function per piece: the plant parameters are constants, so ρ(M) < 1
    on each piece is ρ(M) < 1 on the box. The weakest piece's numbers are reported."""
    whole = _prove_piece(maps, box, T, exact=exact, sdp=sdp, clock=clock,
                         corner_matrices=corner_matrices)
    if whole.proved or depth <= 0 or not exact:
        return whole
    rho = [float(np.max(np.abs(np.linalg.eigvals(sampled_loop(
        maps, a, b, T, zoh=plant_zoh_series(a, T)).M_loop)))) for a, b in box.corners()]
    axis, halves = _halves(box, rho)
    parts = [_prove(maps, h, T, exact=exact, sdp=sdp, depth=depth - 1, clock=clock)
             for h in halves]
    if not all(p.proved for p in parts):
        bad = next(p for p in parts if not p.proved)
        return replace(whole, message=f"{whole.message}; halved in {axis}: {bad.message}")
    weak = min(parts, key=lambda p: p.slack)
    n = sum(p.pieces for p in parts)
    method = "sdp" if any(p.method == "sdp" for p in parts) else "lyapunov"
    return _Proof(True, weak.rate, weak.lam_lo, weak.lam_hi, weak.slack, weak.c,
                  max(p.eps for p in parts),
                  f"no one common P for the whole box, so it is cut into {n} pieces (halved "
                  f"in {axis} first), one quadratic Lyapunov function each (the plant is "
                  f"constant: rho(M) < 1 on every piece is rho(M) < 1 on the box); weakest "
                  f"piece: {weak.message}", method, weak.sdp_status, n)


def robust_stability(maps: ControllerMaps, box: ParameterBox, T: float, *,
                     exact: bool = True, sdp: bool = True,
                     split_depth: int = SPLIT_DEPTH) -> RobustStability:
    """Prove ρ(M(a1, b0')) < 1 on the whole box, or say why not (module docstring).

    Parameters
    ----------
    maps : ControllerMaps
    box : ParameterBox
    T : float
    exact : bool
        Decide the matrix inequalities in exact rational arithmetic (the proof); False uses
        floating-point eigenvalues only (a quick estimate, never called a proof).
    sdp : bool
        When no Lyapunov candidate proves it, search a common P by an SDP
        (:func:`_sdp_candidates`; default). False: the Lyapunov candidates only.
    split_depth : int
        When the box has no common P, prove its halves separately, up to this many times
        (:data:`SPLIT_DEPTH`; 0: one P for the whole box).
    """
    t0 = time.perf_counter()
    clock: dict[str, float] = {}
    corners = box.corners()
    Ms, E = _corner_matrices(maps, box, T)
    rho_c = [float(np.max(np.abs(np.linalg.eigvals(M)))) for M in Ms]
    t1 = _tick(clock, "corners", t0)
    # evidence: a grid of the box (and the corners); the worst mode found
    worst_rho, worst_pl, worst_M = _worst_mode_on_grid(maps, box, T, corners[0], Ms[0])
    worst = dominant_mode(worst_M, T)
    nominal = dominant_mode(sampled_loop(maps, 0.5 * (box.a_lo + box.a_hi),
                                         0.5 * (box.beta_lo + box.beta_hi), T).M_loop, T)
    _tick(clock, "grid", t1)
    if worst_rho >= 1.0:
        eps = float(np.linalg.norm(E))
        pr = _Proof(False, math.nan, math.nan, math.nan, math.nan, math.nan, eps,
                    f"rho(M) = {worst_rho:.6g} >= 1 at a1 = {worst_pl[0]:.6g}, "
                    f"b0' = {worst_pl[1]:.6g}: the real loop is unstable there")
    else:
        pr = _prove(maps, box, T, exact=exact, sdp=sdp, depth=split_depth, clock=clock,
                    corner_matrices=(Ms, E))
        if not pr.proved and exact:
            pr = replace(pr, message=f"{pr.message}: stability over the box is not proved")
    return RobustStability(pr.proved, rho_c, worst_rho, worst, worst_pl, nominal, pr.eps,
                           pr.c * pr.lam_lo, pr.lam_hi, pr.slack, pr.message,
                           time.perf_counter() - t0, pr.method, pr.sdp_status, pr.pieces,
                           pr.rate, pr.lam_lo, clock)


# ------------------------------------------------------------------------------------------
# the stage
# ------------------------------------------------------------------------------------------


def _moves(mode: Mode) -> str:
    if mode.alternating:
        return ("it is the sampled plant's O(T^2) feed-through of u into theta(i+1) against the "
                "MPC's l acting on the eps1 history: a larger weight on l (mpc.R entries 2-4), "
                "a smaller omega_o or a smaller T moves it inside")
    return ("a smaller omega_c or omega_o, a larger weight on l (mpc.R) or a smaller T moves "
            "it inside")


def sampled_stability(design: Design, model: Model, K0: Array
                      ) -> tuple[RobustStability, list[Check]]:
    """Stage: the real sampled loop is stable for every plant of the box (check
    ``sampled.stability``).

    Parameters
    ----------
    design, model
    K0 : ndarray (4, 15)
        The unconstrained MPC's first move (:class:`~pamcert.certificate.local_bound.LinearLaw`).

    Checks
    ------
    ``sampled.stability``
        Pass when ρ(M) < 1 is proved over the box (exact quadratic Lyapunov function, one per
        piece of the box; the message gives the proved bound of ρ); margin 1 − ρ_max (the
        largest ρ found on the box, evidence). Fail when ρ ≥ 1 somewhere (margin
        1 − ρ_max < 0; the message names the mode: z, |z|, period, "alternates every sample:
        u will chatter", and what moves it) or when stability is not proved (margin 0).
    """
    maps = controller_maps(design, model, K0)
    box = parameter_box(design)
    res = robust_stability(maps, box, float(design.T))
    mode = res.worst
    margin = float(1.0 - res.rho_max)
    where = (f"at a1 = {res.worst_plant[0]:.5g} 1/s^2, b0' = {res.worst_plant[1]:.5g} "
             f"({box.describe()})")
    if res.proved:
        return res, [Check("sampled.stability", "pass", margin,
                           f"the real sampled loop (continuous plant under zero-order hold, "
                           f"RH-ESO, TD, unconstrained MPC law, reconstructed zeta_hat(0)) is "
                           f"stable for every plant of the box: largest rho = "
                           f"{res.rho_max:.6g}, dominant mode {mode.describe()} {where}; "
                           f"{res.message}", key="gains")]
    if res.rho_max >= 1.0:
        alt = ": u will chatter" if mode.alternating else ""
        return res, [Check("sampled.stability", "fail", margin,
                           f"the real sampled loop is unstable near the reference: dominant "
                           f"mode {mode.describe()}{alt} {where}; the "
                           f"design model (3) cannot show this; {_moves(mode)}",
                           key="gains")]
    # not proved: no positive margin can be claimed (the largest ρ found is in the message)
    return res, [Check("sampled.stability", "fail", 0.0,
                       f"stability of the real sampled loop not proved over the box: largest "
                       f"rho found {res.rho_max:.6g} < 1 (dominant mode {mode.describe()} "
                       f"{where}), but {res.message}; {_moves(mode)}", key="gains")]
