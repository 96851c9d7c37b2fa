"""The real sampled loop near the reference (docs/derivation.md §17).

The certificate stages prove properties of the Euler design model (3). The arm is a continuous
plant under a zero-order hold, and near the reference, where no row of Prob 1 is active, the
whole loop — plant, RH-ESO, TD, the MPC's unconstrained law with its l̄ memory and the
reconstruction of ζ̂(0) — is linear. This module builds that loop exactly and proves (or
refutes) its stability over the plant-parameter box.

State (16 entries, :data:`STATE_NAMES`), one sample:

    X = [θ, θ' | ŝ1, ŝ2, ŝ3 | v1, v2 | ε1(i−1), ε1(i−2), ε1(i−3) | l(i−1) | l(i−2)]

Plant: on [t_i, t_i + T) with u(i) held, θ'' = −a1 θ + b0' u + ρ(t), a1 = b1' + (g/l̃') cos θ0
− 2 kw' θ0 u0 and b0' (+ kw' θ0²) the true plant linearised about an operating point (θ0, u0);
ρ collects the remainder (the gravity curvature, kw' (θ² u − θ0² u − 2 θ0 u0 (θ − θ0)),
model 37's d and f, the constant of the linearisation). Exact zero-order hold:

    [θ; θ'](i+1) = Φ(a1) [θ; θ'](i) + Γ(a1) (b0' u(i)) + diag(Γ(a1)) ρ̃(i),

Φ = expm(A_c T), Γ = ∫₀ᵀ expm(A_c τ) dτ e2, A_c = [[0, 1], [−a1, 0]], |ρ̃_k(i)| ≤ sup |ρ| on
the period (the two entries of Γ are positive for √a1 T < π/2, so the held-equivalent input of
each plant row is a weighted mean of ρ).

Controller (nominal b0, b1, as the simulator runs it): ε1(i) = θ − ŝ1; r = (v1 − ŝ1, v2 − ŝ2);
ε2(i), ε3(i) reconstructed from rows 2–3 of the lifted model (Δd = 0); p = [ζ̂(0); l̄; ŝ3];
[c; l] = K0 p (the first move of the unconstrained QP, :func:`~pamcert.certificate.local_bound
.unconstrained_law`); u = k1 r1 + k2 r2 + c − ŝ3/b0; the ESO (9)–(11) with e1 = ε1(i); the TD
v1⁺ = v1 + T v2, v2⁺ = v2 + T fhan with fhan a bounded input (|fhan| ≤ r_s).

Closed loop: X(i+1) = M(a1, b0') X(i) + N w(i), w = [fhan, ρ̃1, ρ̃2].

Stability over the box (:func:`robust_stability`): M is affine in the six plant numbers
(Φ11, Φ12, Φ21, Φ22, b0'Γ1, b0'Γ2); Φ and Γ are power series in a1 (entire functions), so on
the box a1 ∈ [a_lo, a_hi], b0' ∈ [β_lo, β_hi] every M equals a convex combination Σ λ_k M_k
of the four corner matrices (bilinear interpolation reproduces b0'·(linear function of a1)
exactly) plus a remainder Δ with ‖Δ‖₂ ≤ ε (the second-derivative bound of the series in the
plant rows, and the rounding of the corners to a short grid in every row). With P ≻ 0,
λ_ I ⪯ P ⪯ λ̄ I and M_kᵀ P M_k ⪯ r² P at every corner, all proved in exact rational
arithmetic, the P-norm ‖x‖_P = √(xᵀPx) gives, for every plant of the box,

    ‖M x‖_P ≤ Σ λ_k ‖M_k x‖_P + ‖Δ x‖_P ≤ (r + ε √(λ̄/λ_)) ‖x‖_P,

so ρ(M) ≤ r + ε √(λ̄/λ_) < 1 when the slack 1 − r − ε √(λ̄/λ_) is positive (decided exactly
too). The margins are relative to P, so they survive the rounding of P and small changes of
the corners. P comes first from Lyapunov equations of the mean corner matrix (fast), else from
an SDP that asks every corner for the decrease rate r² = 1 − δ (:func:`_sdp_candidates`); a
box without one such P is halved (the parameters are constants, so one P per piece is enough
for ρ(M) < 1 on the box) up to :data:`SPLIT_DEPTH` times. Without ``[plant.range]`` the box
still spans the operating angles |θ0| ≤ s̄1.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.model import Model, lifted_coefficients

__all__ = [
    "INPUT_NAMES",
    "STATE_NAMES",
    "ControllerMaps",
    "Mode",
    "ParameterBox",
    "RobustStability",
    "SampledLoop",
    "controller_maps",
    "dominant_mode",
    "parameter_box",
    "plant_zoh",
    "plant_zoh_series",
    "remainder_bound",
    "robust_stability",
    "SampledLevel",
    "SampledLocalBound",
    "SampledPolytope",
    "PlantTerms",
    "intersample_bounds",
    "plant_terms",
    "remainder_slopes",
    "sampled_local_bound",
    "sampled_local_checks",
    "sampled_loop",
    "sampled_polytope",
    "sampled_stability",
]

Array = np.ndarray

STATE_NAMES: tuple[str, ...] = (
    "theta", "dtheta", "s1_hat", "s2_hat", "s3_hat", "v1", "v2",
    "eps1(i-1)", "eps1(i-2)", "eps1(i-3)",
    "l1(i-1)", "l2(i-1)", "l3(i-1)", "l1(i-2)", "l2(i-2)", "l3(i-2)")
"""The entries of X, in order."""

INPUT_NAMES: tuple[str, ...] = ("fhan", "rho_theta", "rho_dtheta")
"""The entries of w: the TD's fhan and the held-equivalent plant remainder of each plant row."""

N_X = len(STATE_NAMES)
LOOP_STATES: tuple[int, ...] = tuple(k for k in range(N_X) if k not in (5, 6))
"""Indices of X without the TD state (v1, v2): the TD is an autonomous block of M (its rows
do not depend on the loop), driven by fhan; the loop's stability is that of the rest."""
_TH, _OM, _S1, _S2, _S3, _V1, _V2, _E1, _E2, _E3 = range(10)
_L1 = slice(10, 13)
_L2 = slice(13, 16)

_SERIES_TERMS = 12


# ------------------------------------------------------------------------------------------
# plant: exact zero-order hold
# ------------------------------------------------------------------------------------------


def plant_zoh(a1: float, T: float) -> tuple[Array, Array]:
    """Φ = expm(A_c T) and Γ = ∫₀ᵀ expm(A_c τ) dτ e2 of θ'' = −a1 θ + v, A_c = [[0,1],[−a1,0]].

    Computed as one matrix exponential of the augmented matrix [[A_c, e2], [0, 0]] T (the
    standard zero-order-hold construction).

    Examples
    --------
    >>> Phi, Gam = plant_zoh(0.0, 0.1)   # double integrator
    >>> Phi.round(12).tolist(), Gam.round(12).tolist()
    ([[1.0, 0.1], [0.0, 1.0]], [0.005, 0.1])
    """
    from scipy.linalg import expm

    Maug = np.zeros((3, 3))
    Maug[0, 1] = 1.0
    Maug[1, 0] = -float(a1)
    Maug[1, 2] = 1.0
    E = expm(Maug * float(T))
    return E[:2, :2].copy(), E[:2, 2].copy()


@functools.lru_cache(maxsize=64)
def _series_coefficients(T: float, n: int = _SERIES_TERMS) -> dict[str, Array]:
    """Coefficients c_j of the five plant functions as power series Σ c_j a1^j.

    cos(√a T) = Σ (−a)^j T^{2j}/(2j)!, sin(√a T)/√a = Σ (−a)^j T^{2j+1}/(2j+1)!,
    −√a sin(√a T) = −a · sin(√a T)/√a, (1 − cos(√a T))/a = Σ (−a)^j T^{2j+2}/(2j+2)!.
    """
    j = np.arange(n)           # (cached per T: the arrays are read-only)
    sgn = (-1.0) ** j
    c11 = sgn * np.array([T ** (2 * k) / math.factorial(2 * k) for k in j])
    c12 = sgn * np.array([T ** (2 * k + 1) / math.factorial(2 * k + 1) for k in j])
    c21 = np.concatenate([[0.0], -c12[:-1]])
    g1 = sgn * np.array([T ** (2 * k + 2) / math.factorial(2 * k + 2) for k in j])
    out = {"phi11": c11, "phi12": c12, "phi21": c21, "phi22": c11.copy(), "gamma1": g1,
           "gamma2": c12.copy()}
    for v in out.values():
        v.flags.writeable = False
    return out


def plant_zoh_series(a1: float, T: float) -> tuple[Array, Array]:
    """Φ, Γ of :func:`plant_zoh` from their power series in a1 (valid for any real a1)."""
    c = _series_coefficients(T)
    powers = float(a1) ** np.arange(_SERIES_TERMS)
    v = {k: float(ck @ powers) for k, ck in c.items()}
    return (np.array([[v["phi11"], v["phi12"]], [v["phi21"], v["phi22"]]]),
            np.array([v["gamma1"], v["gamma2"]]))


def _second_derivative_bound(coef: Array, a_max: float) -> float:
    """max over |a| ≤ a_max of |f''(a)| for f = Σ c_j a^j (a term-wise upper bound)."""
    j = np.arange(len(coef))
    terms = j * (j - 1) * np.abs(coef) * np.where(j >= 2, a_max ** np.maximum(j - 2, 0), 0.0)
    # the truncated tail of the series is below the last kept term by orders of magnitude
    return float(terms.sum() * (1.0 + 1e-12))


# ------------------------------------------------------------------------------------------
# controller: fixed linear maps
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ControllerMaps:
    """The controller's linear maps on X (nominal b0, b1; the plant enters only through θ).

    Attributes
    ----------
    P_map : ndarray (15, 16)
        p = [ζ̂(0) (8); l̄ (6); ŝ3] = P_map X, ζ̂(0) reconstructed as the simulator does.
    H_map : ndarray (4, 16)
        h = [c; l] = K0 p = H_map X.
    K_u : ndarray (16,)
        u = K_u X (u = k1 r1 + k2 r2 + c − ŝ3/b0, unsaturated).
    M_ctrl : ndarray (16, 16)
        Rows 2.. of the closed loop (ESO, TD, histories); rows 0, 1 (plant) are zero.
    N_ctrl : ndarray (16, 3)
        The fhan column (T in the v2 row); the plant-remainder columns are added per plant.
    """

    P_map: Array
    H_map: Array
    K_u: Array
    M_ctrl: Array
    N_ctrl: Array


def controller_maps(design: Design, model: Model, K0: Array) -> ControllerMaps:
    """The fixed part of the real loop for the unconstrained first move h*(0) = K0 p.

    Parameters
    ----------
    design, model
    K0 : ndarray (4, 15)
        :attr:`~pamcert.certificate.local_bound.LinearLaw.K0` (its ŝ3 column must be zero).
    """
    T = float(design.T)
    b0, b1 = float(model.coefficients.b0), float(model.coefficients.b1)
    k1, k2 = (float(x) for x in design.gains.k)
    be = [float(x) for x in design.gains.beta]
    m = lifted_coefficients(T, b1, np.asarray(be))
    e = np.eye(N_X)
    eps1 = e[_TH] - e[_S1]
    l1p, l2p = e[_L1], e[_L2]            # rows: l(i−1) components, l(i−2) components
    eps2 = (m["m21"] * eps1 + m["m22"] * e[_E1] + m["m23"] * e[_E2]
            + m["m24"] * l1p[0] + m["m25"] * l2p[0] + m["m26"] * l1p[1] + m["m27"] * l2p[1]
            + m["m28"] * l2p[2])
    eps3 = (m["m31"] * eps1 + m["m32"] * e[_E1] + m["m33"] * eps2
            + m["m34"] * l1p[0] + m["m35"] * l1p[1] + m["m36"] * l1p[2])
    r1 = e[_V1] - e[_S1]
    r2 = e[_V2] - e[_S2]
    P_map = np.vstack([r1, r2, eps1, eps2, eps3, e[_E1], e[_E2], e[_E3], l1p, l2p, e[_S3]])
    K0 = np.asarray(K0, dtype=float)
    if K0.shape != (4, 15):
        raise ValueError(f"K0 must have shape (4, 15), got {K0.shape}")
    H_map = K0 @ P_map
    c_row, l_rows = H_map[0], H_map[1:4]
    K_u = k1 * r1 + k2 * r2 + c_row - e[_S3] / b0
    M = np.zeros((N_X, N_X))
    M[_S1] = e[_S1] + T * e[_S2] + T * be[0] * eps1 + T * l_rows[0]
    M[_S2] = -T * b1 * e[_S1] + e[_S2] + T * e[_S3] + T * b0 * K_u + T * be[1] * eps1 \
        + T * l_rows[1]
    M[_S3] = e[_S3] + T * be[2] * eps1 + T * l_rows[2]
    M[_V1] = e[_V1] + T * e[_V2]
    M[_V2] = e[_V2]
    M[_E1] = eps1
    M[_E2] = e[_E1]
    M[_E3] = e[_E2]
    M[_L1] = l_rows
    M[_L2] = l1p
    N = np.zeros((N_X, len(INPUT_NAMES)))
    N[_V2, 0] = T
    return ControllerMaps(P_map=P_map, H_map=H_map, K_u=K_u, M_ctrl=M, N_ctrl=N)


# ------------------------------------------------------------------------------------------
# the closed loop for one plant
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SampledLoop:
    """X(i+1) = M X(i) + N w(i) for one plant (a1, b0').

    Attributes
    ----------
    M : ndarray (16, 16)
    N : ndarray (16, 3)
        Columns :data:`INPUT_NAMES`.
    Phi, Gamma : ndarray (2, 2), (2,)
        The plant's zero-order hold.
    a1, b0_true : float
    maps : ControllerMaps
    """

    M: Array
    N: Array
    Phi: Array
    Gamma: Array
    a1: float
    b0_true: float
    maps: ControllerMaps

    @property
    def M_loop(self) -> Array:
        """M without the TD (its rows do not depend on the rest: an autonomous block whose
        eigenvalues 1, 1 belong to the TD driven by fhan, not to the loop); (14, 14)."""
        return self.M[np.ix_(LOOP_STATES, LOOP_STATES)]

    @property
    def spectral_radius(self) -> float:
        """ρ of the loop (:attr:`M_loop`; the TD block is excluded)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.M_loop))))

    def u(self, X: Array) -> Array:
        """The (unsaturated) input u = K_u X of states X (..., 16)."""
        return np.asarray(X) @ self.maps.K_u

    def simulate(self, X0: Array, w: Array) -> Array:
        """X(0..n) for inputs w (n, 3)."""
        w = np.asarray(w, dtype=float)
        out = np.empty((len(w) + 1, N_X))
        out[0] = X0
        for i in range(len(w)):
            out[i + 1] = self.M @ out[i] + self.N @ w[i]
        return out


def sampled_loop(maps: ControllerMaps, a1: float, b0_true: float, T: float, *,
                 zoh: tuple[Array, Array] | None = None) -> SampledLoop:
    """The real loop for the plant θ'' = −a1 θ + b0' u (+ ρ), zero-order hold.

    Parameters
    ----------
    maps : ControllerMaps
    a1, b0_true : float
        The true plant's linearised stiffness and input gain.
    T : float
    zoh : (Φ, Γ), optional
        Another discretisation of the plant (default: :func:`plant_zoh`, exact); the tests
        use the Euler pair (I + A_c T, [0, T]) to show that the difference is visible.
    """
    Phi, Gam = plant_zoh(a1, T) if zoh is None else (np.asarray(zoh[0]), np.asarray(zoh[1]))
    M = maps.M_ctrl.copy()
    M[_TH, _TH:_OM + 1] = Phi[0]
    M[_OM, _TH:_OM + 1] = Phi[1]
    M[_TH] += Gam[0] * b0_true * maps.K_u
    M[_OM] += Gam[1] * b0_true * maps.K_u
    N = maps.N_ctrl.copy()
    N[_TH, 1] = Gam[0]
    N[_OM, 2] = Gam[1]
    return SampledLoop(M=M, N=N, Phi=Phi, Gamma=Gam, a1=float(a1), b0_true=float(b0_true),
                       maps=maps)


# ------------------------------------------------------------------------------------------
# the parameter box
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParameterBox:
    """a1 ∈ [a_lo, a_hi], b0' ∈ [beta_lo, beta_hi] and how they were obtained."""

    a_lo: float
    a_hi: float
    beta_lo: float
    beta_hi: float
    theta_op: float
    u_op: float
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)

    def corners(self) -> list[tuple[float, float]]:
        """(a1, b0') at the four corners."""
        return [(a, b) for a in (self.a_lo, self.a_hi) for b in (self.beta_lo, self.beta_hi)]

    @property
    def nominal_only(self) -> bool:
        """No ``[plant.range]``: only the operating point varies."""
        return not self.ranges

    def describe(self) -> str:
        rng = ("nominal plant" if not self.ranges else "plant ranges " + ", ".join(
            f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in self.ranges.items()))
        return (f"{rng}; operating angles |theta0| <= {math.degrees(self.theta_op):.4g} deg "
                f"(|u0| <= {self.u_op:.4g}): a1 in [{self.a_lo:.6g}, {self.a_hi:.6g}] 1/s^2, "
                f"b0' in [{self.beta_lo:.6g}, {self.beta_hi:.6g}]")


def parameter_box(design: Design) -> ParameterBox:
    """The box of (a1, b0') the real loop must be stable on.

    a1 = b1' + (g/l̃') cos θ0 − 2 kw' θ0 u0 and b0' + kw' θ0² over the parameter box and every
    operating point |θ0| ≤ s̄1 with its equilibrium input |u0| ≤ (b1' s̄1 + (g/l̃') sin s̄1)/b0'
    (outward-rounded interval bounds of the coefficients).
    """
    from pamcert.certificate.disturbance_bounds import PARAMETERS, plant_coefficient_ranges

    nom = {k: float(getattr(design.plant, k)) for k in PARAMETERS}
    rng = dict(design.plant_range or {})
    box = plant_coefficient_ranges(nom, rng or None)
    th = min(float(design.constraints.s1_max), math.pi / 2)
    b0lo, b0hi = box["b0"]
    b1lo, b1hi = box["b1"]
    kwlo, kwhi = box["kw"]
    gllo, glhi = box["g_over_l"]
    u_op = (b1hi * th + glhi * math.sin(th)) / b0lo
    kw_term = 2.0 * kwhi * th * u_op
    up = 1.0 + 1e-15
    return ParameterBox(a_lo=(b1lo + gllo * math.cos(th) - kw_term) / up,
                        a_hi=(b1hi + glhi + kw_term) * up,
                        beta_lo=b0lo / up, beta_hi=(b0hi + kwhi * th * th) * up,
                        theta_op=th, u_op=u_op, ranges=rng)


# ------------------------------------------------------------------------------------------
# the dominant mode
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Mode:
    """An eigenvalue z of the real loop, described for a reviewer."""

    z: complex
    T: float

    @property
    def modulus(self) -> float:
        return float(abs(self.z))

    @property
    def period_samples(self) -> float:
        """2π / |arg z| (2 for a real negative z, inf for a real positive one)."""
        ang = abs(math.atan2(self.z.imag, self.z.real))
        return math.inf if ang == 0.0 else 2.0 * math.pi / ang

    @property
    def alternating(self) -> bool:
        """Real negative (within 1e-9): the sign flips every sample."""
        return self.z.real < 0 and abs(self.z.imag) <= 1e-9 * abs(self.z)

    def describe(self) -> str:
        z = self.z
        zs = (f"{z.real:.6g}" if abs(z.imag) <= 1e-9 * abs(z)
              else f"{z.real:.6g} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4g}j")
        per = self.period_samples
        if self.alternating:
            kind = "alternates every sample (period 2 samples)"
        elif math.isinf(per):
            kind = "real positive (no oscillation)"
        else:
            kind = (f"period {per:.3g} samples = {per * self.T:.3g} s "
                    f"({1 / (per * self.T):.3g} Hz)")
        return f"z = {zs}, |z| = {self.modulus:.6g}, {kind}"

    def to_dict(self) -> dict:
        per = self.period_samples
        return {"z": [float(self.z.real), float(self.z.imag)], "modulus": self.modulus,
                "period_samples": None if math.isinf(per) else float(per),
                "alternating": self.alternating}


def dominant_mode(M: Array, T: float) -> Mode:
    """The eigenvalue of largest modulus (the one with the smallest period among ties)."""
    ev = np.linalg.eigvals(M)
    k = int(np.argmax(np.abs(ev) - 1e-12 * np.abs(np.angle(ev))))
    z = complex(ev[k])
    if abs(z.imag) > 0 and z.imag < 0:
        z = z.conjugate()
    return Mode(z=z, T=float(T))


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


# ------------------------------------------------------------------------------------------
# the robust invariant outer bound of the real loop (local invariance and tracking bound)
# ------------------------------------------------------------------------------------------

_V = [5, 6]


@dataclass(frozen=True)
class SampledLevel:
    """The real loop's invariant outer bound F at one reference level.

    Attributes
    ----------
    name : str
        ``"q_ss"`` (settled step: v2 = 0, fhan = 0) or ``"q_max"`` (any TD output).
    w_max : ndarray (3,)
        Bounds of [fhan, ρ̃1, ρ̃2].
    v_max : (v̄1, v̄2)
    theta_v1 : float
        |θ − v1| ≤ this on F (the tracking bound on the arm).
    sup : dict of str to float
        sup |θ|, |θ'|, |u| on F.
    row_room : ndarray
        Room of every QP row (bound − sup on F), both sides.
    row_names : tuple of str
    consistent : bool
        sup |θ| ≤ θ̄, sup |θ'| ≤ θ̄', sup |u| ≤ ū on F (the remainder bound ρ̄ assumed them).
    invariant : bool
        Every QP row strictly inactive on F and ``consistent``.
    method : {"bounded", "rate"}
        ``"bounded"``: the remainder is an arbitrary sequence |ρ̃| ≤ ρ̄; ``"rate"``: split into
        its previous value (|ρ̃| ≤ ρ̄, absorbed by the loop's static response) and its
        increment |Δρ̃| ≤ ``rate`` (:func:`_rate_form_level`).
    rate : float or None
        The bound D of the remainder's increment per sample (``"rate"`` only).
    """

    name: str
    w_max: Array
    v_max: tuple[float, float]
    theta_v1: float
    sup: dict[str, float]
    row_room: Array
    row_names: tuple[str, ...]
    consistent: bool
    invariant: bool
    method: str = "bounded"
    rate: float | None = None

    def tightest(self) -> tuple[str, float]:
        k = int(np.argmin(self.row_room))
        return self.row_names[k], float(self.row_room[k])

    def to_dict(self) -> dict:
        name, room = self.tightest()
        return {"w_max": [float(x) for x in self.w_max], "v_max": list(self.v_max),
                "theta_v1": float(self.theta_v1), "sup": dict(self.sup),
                "tightest_row": name, "tightest_room": room, "consistent": self.consistent,
                "invariant": self.invariant, "method": self.method,
                "rate": None if self.rate is None else float(self.rate)}


@dataclass(frozen=True)
class SampledLocalBound:
    """Outcome of :func:`sampled_local_bound` (both levels)."""

    levels: dict[str, SampledLevel]
    rho_bar: float
    rho_terms: dict[str, float]
    theta_max: float
    omega_max: float
    spectral_radius: float
    K0: Array | None = field(default=None, repr=False, compare=False)
    rows: Any = field(default=None, repr=False, compare=False)
    rate_level: SampledLevel | None = None

    @property
    def invariant(self) -> bool:
        return all(lv.invariant for lv in self.levels.values())

    def to_dict(self) -> dict:
        return {"rho_bar": float(self.rho_bar), "rho_terms": dict(self.rho_terms),
                "theta_max": float(self.theta_max), "omega_max": float(self.omega_max),
                "spectral_radius": float(self.spectral_radius),
                "invariant": self.invariant,
                "levels": {k: v.to_dict() for k, v in self.levels.items()},
                "rate_level": None if self.rate_level is None else self.rate_level.to_dict()}


@dataclass(frozen=True)
class PlantTerms:
    """Model (37)'s d(t) + f(θ, θ') as the design's scenarios declare them.

    Attributes
    ----------
    scenarios : tuple of (str, tuple of Expression or None, float, float)
        (name, (d, f), duration [s], largest factor on d and f: the Monte Carlo
        ``disturbance_scale`` upper end for its scenario, else 1).
    caps : tuple of (θ_cap, ω_cap)
        The boxes |θ| ≤ θ_cap, |θ'| ≤ ω_cap on which the bounds are computed (increasing);
        a query outside the largest gets an infinite bound.
    """

    scenarios: tuple[tuple[str, tuple[Any, ...], float, float], ...]
    caps: tuple[tuple[float, float], ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(nm for nm, *_ in self.scenarios)

    def _bounds(self, theta: float, omega: float):
        from pamcert.certificate.expression_bounds import ExpressionBounds

        cap = next((c for c in self.caps if theta <= c[0] and omega <= c[1]), None)
        if cap is None:
            return [(ExpressionBounds(math.inf, math.inf, math.inf, math.inf), 1.0)]
        return [(_expression_bounds_cached(tuple(e.source for e in ex if e is not None),
                                           dur, cap), scale)
                for _, ex, dur, scale in self.scenarios]

    def bound(self, theta: float, omega: float) -> float:
        """sup |d + f| over every declared scenario, |θ| ≤ θ, |θ'| ≤ ω."""
        return max(sc * b.value for b, sc in self._bounds(theta, omega))

    def increment(self, theta: float, omega: float, acc: float, T: float) -> float:
        """sup |(d + f)(t + T) − (d + f)(t)| along a motion with |θ'| ≤ ω, |θ''| ≤ acc."""
        return max(sc * T * (b.d_t + b.d_theta * omega + b.d_omega * acc)
                   for b, sc in self._bounds(theta, omega))


@functools.lru_cache(maxsize=256)
def _expression_bounds_cached(sources: tuple[str, ...], duration: float,
                              cap: tuple[float, float]):
    """|d| + |f| bounds (each expression separately, then summed) on one box."""
    from pamcert.certificate.expression_bounds import ExpressionBounds, expression_bounds
    from pamcert.design.expr import parse_expression

    parts = [expression_bounds([parse_expression(src)], (0.0, duration), *cap)
             for src in sources]
    return ExpressionBounds(*(float(sum(getattr(b, k) for b in parts) * (1 + 1e-12))
                              for k in ("value", "d_t", "d_theta", "d_omega")))


def plant_terms(design: Design) -> PlantTerms | None:
    """The d, f of the design's model-(37) scenarios and of its ``[falsify]`` search (when it
    searches model (37) with d or f); None when none declares any."""
    mc = getattr(design, "monte_carlo", None)
    out = []
    for sc in design.scenarios or ():
        if getattr(sc, "plant", None) != "model37" or (sc.d is None and sc.f is None):
            continue
        scale = 1.0
        if mc is not None and getattr(mc, "scenario", None) == sc.name \
                and getattr(mc, "disturbance_scale", None) is not None:
            scale = max(1.0, abs(float(mc.disturbance_scale[0])),
                        abs(float(mc.disturbance_scale[1])))
        out.append((sc.name, (sc.d, sc.f), float(sc.duration), scale))
    fz = getattr(design, "falsify", None)
    if fz is not None and "model37" in tuple(fz.plants) and (fz.d is not None
                                                             or fz.f is not None):
        # the scenarios `pamcert falsify` searches: its d, f times any factor of its range
        out.append(("[falsify]", (fz.d, fz.f), float(fz.duration),
                    max(abs(float(x)) for x in fz.disturbance_scale)))
    if not out:
        return None
    c = design.constraints
    caps = ((float(c.s1_max), float(c.s2_max)), (math.pi / 2, 10.0 * float(c.s2_max) + 10.0))
    return PlantTerms(scenarios=tuple(out), caps=caps)


def remainder_bound(design: Design, model: Model, theta_max: float, u_max: float,
                    omega_max: float = 0.0) -> tuple[float, dict[str, float]]:
    """ρ̄ ≥ |ρ| for the nominal linearisation θ'' = −(b1 + g/l̃) θ + b0 u + ρ about θ0 = 0.

    ρ = (b0' − b0) u − (b1' − b1) θ + kw' θ² u − ((g/l̃') sin θ − (g/l̃) θ) [+ d + f] over the
    parameter box and |θ| ≤ θ̄, |u| ≤ ū, |θ'| ≤ θ̄' (outward-rounded coefficient ranges): the
    parameter mismatch, the kw term and the gravity curvature, (g/l̃') sin θ − (g/l̃) θ
    bounded by |g/l̃' − g/l̃| θ̄ + max(g/l̃') (θ̄ − sin θ̄); with model (37) scenarios
    (:func:`plant_terms`) also sup |d + f| over their time spans (``"d_f"``).
    """
    box = _plant_box(design)
    c = model.coefficients
    gl = float(design.plant.g) / float(design.plant.l)
    th = min(float(theta_max), math.pi / 2)
    terms = {
        "b0_mismatch": max(abs(box["b0"][0] - c.b0), abs(box["b0"][1] - c.b0)) * u_max,
        "b1_mismatch": max(abs(box["b1"][0] - c.b1), abs(box["b1"][1] - c.b1)) * th,
        "kw": box["kw"][1] * th * th * u_max,
        "gravity": (max(abs(box["g_over_l"][0] - gl), abs(box["g_over_l"][1] - gl)) * th
                    + box["g_over_l"][1] * (th - math.sin(th)) * (1 + 1e-12)),
    }
    pt = plant_terms(design)
    if pt is not None:
        terms["d_f"] = pt.bound(float(theta_max), float(omega_max))
    return float(sum(terms.values()) * (1 + 1e-12)), terms


def _plant_box(design: Design) -> dict[str, tuple[float, float]]:
    from pamcert.certificate.disturbance_bounds import PARAMETERS, plant_coefficient_ranges

    nom = {k: float(getattr(design.plant, k)) for k in PARAMETERS}
    return plant_coefficient_ranges(nom, dict(design.plant_range or {}) or None)


def intersample_bounds(design: Design, theta_s: float, omega_s: float, u_s: float
                       ) -> tuple[float, float]:
    """(θ̂, ω̂) ≥ sup |θ(t)|, |θ'(t)| over a period that starts at |θ| ≤ θ_s, |θ'| ≤ ω_s with
    |u| ≤ u_s held, for every plant of the box.

    |θ''| ≤ A(θ̂, ω̂) = b0' u_s + b1' θ̂ + kw' θ̂² u_s + (g/l̃') θ̂ [+ sup |d + f|] while
    |θ| ≤ θ̂, |θ'| ≤ ω̂; the pair is accepted when θ_s + T ω_s + T²/2 A < θ̂ and
    ω_s + T A < ω̂ (then neither bound can be reached within the period: at the first time
    one was, the bounds before it would give a smaller value). Returns (inf, inf) when no
    θ̂ < π/2 is accepted.
    """
    box = _plant_box(design)
    T = float(design.T)
    b0, b1, kw, gl = (box[k][1] for k in ("b0", "b1", "kw", "g_over_l"))
    pt = plant_terms(design)

    def acc(th: float, om: float) -> float:
        extra = 0.0 if pt is None else pt.bound(th, om)
        return (b0 * u_s + b1 * th + kw * th * th * u_s + gl * th + extra) * (1 + 1e-12)

    base = theta_s + T * omega_s
    th = base * (1 + 1e-9) + 1e-15
    om = omega_s * (1 + 1e-9) + 1e-15
    for _ in range(50):
        a = acc(th, om)
        if not math.isfinite(a):
            break
        nth = (base + 0.5 * T * T * a) * (1 + 1e-9) + 1e-15
        nom = (omega_s + T * a) * (1 + 1e-9) + 1e-15
        if nth <= th and nom <= om:
            return th, om
        th, om = max(th, nth), max(om, nom)
        if th >= math.pi / 2:
            break
    return math.inf, math.inf


def _terms_increment(design: Design, th_hat: float, om_hat: float, om_s: float) -> float:
    """The d, f part of the remainder's increment per sample (0 without model (37) terms):
    |θ''| over the period is at most (ω̂ − ω_s)/T (:func:`intersample_bounds`)."""
    pt = plant_terms(design)
    if pt is None:
        return 0.0
    T = float(design.T)
    return pt.increment(th_hat, om_hat, max(om_hat - om_s, 0.0) / T, T)


def remainder_slopes(design: Design, model: Model, theta_max: float, u_max: float
                     ) -> tuple[float, float]:
    """(L_θ, L_u): Lipschitz constants of the remainder ρ(θ, u) of :func:`remainder_bound` in
    θ and in u over |θ| ≤ θ̄, |u| ≤ ū and the parameter box.

    ∂ρ/∂θ = −(b1' − b1) + 2 kw' θ u − ((g/l̃') cos θ − g/l̃), so
    L_θ = |b1' − b1| + 2 kw' θ̄ ū + |g/l̃' − g/l̃| + (g/l̃')(1 − cos θ̄);
    ∂ρ/∂u = (b0' − b0) + kw' θ², so L_u = |b0' − b0| + kw' θ̄².
    """
    box = _plant_box(design)
    c = model.coefficients
    gl = float(design.plant.g) / float(design.plant.l)
    th = min(float(theta_max), math.pi / 2)

    def dev(k: str, nominal: float) -> float:
        return max(abs(box[k][0] - nominal), abs(box[k][1] - nominal))

    L_th = (dev("b1", c.b1) + 2 * box["kw"][1] * th * u_max + dev("g_over_l", gl)
            + box["g_over_l"][1] * (1 - math.cos(th)))
    L_u = dev("b0", c.b0) + box["kw"][1] * th * th
    return L_th * (1 + 1e-12), L_u * (1 + 1e-12)


def _rate_form_level(design: Design, model: Model, lc: _LoopCoordinates, rows
                     ) -> SampledLevel:
    """The settled-reference level with the remainder split into its value and its increment.

    For a settled reference (v constant, fhan = 0) let G0 = (I − M_loop)⁻¹ E_ρ (the loop's
    static response to a constant remainder; E_ρ the two plant-remainder columns of E) and
    Z(i) = Y(i) − G0 ρ̃(i−1). Then Z⁺ = M_loop Z + (E_ρ − G0) Δρ̃(i), Δρ̃(i) = ρ̃(i) − ρ̃(i−1):
    Z is driven by the increments only, and every output is g Z + g G0 ρ̃(i−1) + (v term).
    With |ρ̃| ≤ ρ̄ and |Δρ̃| ≤ D, F_Z the minimal RPI set of Z, each output is bounded by
    h_{F_Z}(g) D + Σ_k |g G0 e_k| ρ̄ + |g_v| v̄; the input increment
    Δu(i) = K_u (M_loop − I) Z(i−1) + K_u E_ρ Δρ̃(i−1) by h_{F_Z}(K_u (M − I)) D + |K_u E_ρ| D.
    The remainder's increment between two periods, at the same offset into each, is at most
    L_θ T ω̂ + L_u |Δu| (:func:`remainder_slopes`, :func:`intersample_bounds`); ρ̄ is
    :func:`remainder_bound` at the intersample θ̂. The least fixed point (ρ̄, D) of those two
    maps is found by monotone iteration and accepted only when both maps are at or below it;
    then, by induction over the samples, a state of the set keeps every QP row inactive, its
    remainder within ρ̄ and its increment within D (docs/derivation.md §17).
    """
    from pamcert.certificate.invariance import Disturbance, mrpi_support

    Ml, E, GL = lc.Ml, lc.E, lc.GL
    n = Ml.shape[0]
    E_rho = E[:, 1:3]
    G0 = np.linalg.solve(np.eye(n) - Ml, E_rho)
    Er = E_rho - G0
    Ku = GL[_OUTPUTS.index("u")]
    dirs = np.vstack([GL, Ku @ (Ml - np.eye(n))])
    hZ = mrpi_support(Ml, (Disturbance.independent(Er, np.ones(2), "increment"),),
                      dirs).upper
    h_out = hZ[:len(GL)]
    h_du = float(hZ[len(GL)] + np.abs(Ku @ E_rho).sum())
    stat = np.abs(GL @ G0).sum(axis=1)
    vmax = (lc.v1max, 0.0)
    vterm = np.abs(lc.Gv) @ np.asarray(vmax)
    u_max = float(design.constraints.u_max)
    idx = {k: j for j, k in enumerate(_OUTPUTS)}

    def maps(rb: float, D: float) -> tuple[float, float, Array, float]:
        sp = vterm + stat * rb + h_out * D
        th_hat, om_hat = intersample_bounds(design, sp[idx["theta"]], sp[idx["dtheta"]],
                                            sp[idx["u"]])
        if not math.isfinite(th_hat):
            return math.inf, math.inf, sp, th_hat
        u_s = min(sp[idx["u"]], u_max)
        L_th, L_u = remainder_slopes(design, model, th_hat, u_s)
        inc = _terms_increment(design, th_hat, om_hat, sp[idx["dtheta"]])
        return (remainder_bound(design, model, th_hat, u_s, om_hat)[0],
                (L_th * lc.T * om_hat + L_u * h_du * D + inc) * (1 + 1e-12), sp, th_hat)

    rb, D, ok = 0.0, 0.0, False
    for _ in range(200):
        rb_n, D_n, sp, _th = maps(rb, D)
        if not (math.isfinite(rb_n) and math.isfinite(D_n)):
            break
        if rb_n <= rb and D_n <= D:
            ok = True
            break
        rb, D = max(rb, rb_n) * (1 + 1e-9), max(D, D_n) * (1 + 1e-9)
        if D > 1e6 or sp[idx["u"]] > 10 * u_max:
            break
    sp = vterm + stat * rb + h_out * D
    consistent = bool(ok and sp[idx["u"]] <= u_max)
    rs = sp[len(_OUTPUTS):]
    with np.errstate(invalid="ignore"):
        room = np.minimum(np.where(np.isfinite(rows.hi), rows.hi - rs, np.inf),
                          np.where(np.isfinite(rows.lo), -rs - rows.lo, np.inf))
    return SampledLevel(
        name="q_ss", w_max=np.array([0.0, rb, rb]), v_max=(float(vmax[0]), 0.0),
        theta_v1=float(sp[idx["theta-v1"]]),
        sup={k: float(sp[idx[k]]) for k in ("theta", "dtheta", "u")}, row_room=room,
        row_names=tuple(rows.names), consistent=consistent,
        invariant=bool(consistent and np.all(room > 0)), method="rate", rate=float(D))


@dataclass(frozen=True)
class _LoopCoordinates:
    """The real loop at the nominal linearisation in the coordinates Y = X_loop − S v.

    ``Y = to_Y @ X``; ``Y⁺ = Ml Y + E w``; an output or row g X equals ``GL Y + Gv v``.
    Rows of ``GL``/``Gv``: the outputs :data:`_OUTPUTS`, then the QP rows.
    """

    T: float
    maps: ControllerMaps
    loop: SampledLoop
    Ml: Array
    S: Array
    E: Array
    to_Y: Array
    GL: Array
    Gv: Array
    v1max: float
    v2max: float


_OUTPUTS = ("theta-v1", "theta", "dtheta", "u")


def _loop_coordinates(design: Design, model: Model, K0: Array, rows) -> _LoopCoordinates:
    """:class:`_LoopCoordinates` of the design (see :func:`sampled_local_bound`)."""
    from scipy.linalg import solve_sylvester

    T = float(design.T)
    c = design.constraints
    coef = model.coefficients
    gl = float(design.plant.g) / float(design.plant.l)
    maps = controller_maps(design, model, K0)
    loop = sampled_loop(maps, coef.b1 + gl, coef.b0, T)
    L = list(LOOP_STATES)
    Ml = loop.M[np.ix_(L, L)]
    Bv = loop.M[np.ix_(L, _V)]
    Av = np.array([[1.0, T], [0.0, 1.0]])
    S = solve_sylvester(Ml, -Av, -Bv)
    E = np.zeros((len(L), 3))
    E[:, 0] = -T * S[:, 1]
    E[0, 1] = loop.Gamma[0]
    E[1, 2] = loop.Gamma[1]
    e = np.eye(N_X)
    to_Y = e[L] - S @ e[_V]
    outs = np.vstack([e[0] - e[5], e[0], e[1], maps.K_u])
    Lfull = np.hstack([rows.L_x, rows.l_s3[:, None]])          # on p = [ζ̂(0); l̄; ŝ3]
    G = np.vstack([outs, Lfull @ maps.P_map])                  # outputs and rows on X
    GL = G[:, L]
    v1max = float(c.ref_max[0]) if c.ref_max is not None else float(c.s1_max)
    v2max = float(c.ref_max[1]) if c.ref_max is not None else float(c.s2_max)
    return _LoopCoordinates(T=T, maps=maps, loop=loop, Ml=Ml, S=S, E=E, to_Y=to_Y, GL=GL,
                            Gv=GL @ S + G[:, _V], v1max=v1max, v2max=v2max)


def sampled_local_bound(design: Design, model: Model, K0: Array, rows) -> SampledLocalBound:
    """The invariant outer bound of the real loop around the tracking manifold.

    The TD enters the loop through v = (v1, v2); with S the solution of
    M_loop S − S A_v + B_v = 0 (A_v = [[1, T], [0, 1]], B_v the v-columns of the loop rows),
    Y = X_loop − S v obeys Y⁺ = M_loop Y − T S e2 fhan + diag(Γ) ρ̃: the reference level
    disappears and only fhan and the remainder drive Y. F is the minimal RPI set of that system
    (:func:`~pamcert.certificate.invariance.mrpi_support`); every quantity is g Y + (g S + ...) v
    on F, so its bound is h_F(g) plus the v term at the reference envelope.

    Parameters
    ----------
    design, model
    K0 : ndarray (4, 15)
    rows : ConstraintRows
        The QP rows at the unconstrained solution (:func:`~pamcert.certificate.local_bound
        .rows_from_qp`), L_x on [ζ̂(0); l̄] and l_s3 on ŝ3.
    """
    from pamcert.certificate.invariance import Disturbance, mrpi_support

    lc = _loop_coordinates(design, model, K0, rows)
    Ml, E, GL, Gv = lc.Ml, lc.E, lc.GL, lc.Gv
    u_max = float(design.constraints.u_max)
    v1max, v2max = lc.v1max, lc.v2max
    idx = {k: j for j, k in enumerate(_OUTPUTS)}
    no = len(_OUTPUTS)
    # the support is linear in the bounds: one sum per input, combined per level
    unit = {nm: mrpi_support(Ml, (Disturbance.independent(E, wk, nm),), GL).upper
            for nm, wk in (("fhan", np.array([1.0, 0.0, 0.0])),
                           ("rho", np.array([0.0, 1.0, 1.0])))}
    h_rho = unit["rho"]
    levels = {}
    rho_bar, terms = math.nan, {}
    for name, fh, vmax in (("q_ss", 0.0, (v1max, 0.0)),
                           ("q_max", float(design.td.r), (v1max, v2max))):
        base = np.abs(Gv) @ np.asarray(vmax) + unit["fhan"] * fh

        def sups(rb: float, base=base) -> Array:
            return base + h_rho * rb

        def needed(rb: float) -> tuple[float, dict[str, float], Array]:
            sp = sups(rb)
            # θ over the whole period (the samples' sup plus the intersample motion)
            th, om = intersample_bounds(design, sp[idx["theta"]], sp[idx["dtheta"]],
                                        sp[idx["u"]])
            if not math.isfinite(th):
                return math.inf, {}, sp
            r, t = remainder_bound(design, model, th, min(sp[idx["u"]], u_max), om)
            return r, t, sp

        # least fixed point of ρ̄ = R(sup on F(ρ̄)) by monotone iteration; the final ρ̄ is
        # accepted only when R at its own supremum is below it (then F is self-consistent)
        rb, t_rb, sp = needed(0.0)
        ok = False
        for _ in range(60):
            r_next, t_next, sp_next = needed(rb)
            if not math.isfinite(r_next):
                break
            if r_next <= rb:
                ok = True
                break
            rb, t_rb = r_next * (1 + 1e-9), t_next
            if not (sp_next[idx["theta"]] < math.pi / 2 and sp_next[idx["u"]] < 10 * u_max):
                break
        sp = sups(rb)
        consistent = bool(ok and sp[idx["u"]] <= u_max and sp[idx["theta"]] < math.pi / 2)
        if name == "q_max" or math.isnan(rho_bar):
            rho_bar, terms = rb, t_rb
        rs = sp[no:]
        with np.errstate(invalid="ignore"):
            room_hi = np.where(np.isfinite(rows.hi), rows.hi - rs, np.inf)
            room_lo = np.where(np.isfinite(rows.lo), -rs - rows.lo, np.inf)
        room = np.minimum(room_hi, room_lo)
        levels[name] = SampledLevel(
            name=name, w_max=np.array([fh, rb, rb]), v_max=(float(vmax[0]), float(vmax[1])),
            theta_v1=float(sp[idx["theta-v1"]]),
            sup={k: float(sp[idx[k]]) for k in ("theta", "dtheta", "u")},
            row_room=room, row_names=tuple(rows.names), consistent=consistent,
            invariant=bool(consistent and np.all(room > 0)))
    # the settled level with the remainder's increment (the sharper form, when it proves)
    rate = _rate_form_level(design, model, lc, rows)
    if rate.invariant and not (levels["q_ss"].invariant
                               and levels["q_ss"].theta_v1 <= rate.theta_v1):
        levels["q_ss"] = rate
    theta_max = levels["q_max"].sup["theta"]
    omega_max = levels["q_max"].sup["dtheta"]
    rho = float(np.max(np.abs(np.linalg.eigvals(Ml))))
    return SampledLocalBound(levels=levels, rho_bar=rho_bar, rho_terms=terms,
                             theta_max=theta_max, omega_max=omega_max, spectral_radius=rho,
                             K0=np.asarray(K0, dtype=float), rows=rows, rate_level=rate)


def _deg(x: float) -> str:
    return f"{x:.4g} rad ({math.degrees(x):.4g} deg)"


def sampled_local_checks(design: Design, res: SampledLocalBound | None, why: str = "", *,
                         decided: bool = False) -> list[Check]:
    """``sampled.local_invariant`` and ``sampled.local_bound`` of :func:`sampled_local_bound`.

    In the ``sampled-plant`` scope they decide the tracking claim (fail when not proved); in
    the ``design-model`` scope they are reported beside the design-model bound (warn).
    """
    sampled_scope = design.certificate.scope == "sampled-plant"
    bad = "fail" if sampled_scope else "warn"
    beside = "" if sampled_scope else " (design-model scope: reported beside bound.local)"
    if res is None:
        msg = f"not computed: {why}"
        st = bad if decided else "skip"
        return [Check("sampled.local_invariant", st, None, msg + beside, key="gains"),
                Check("sampled.local_bound", "skip", None, msg, key="gains")]
    ss, mv = res.levels["q_ss"], res.levels["q_max"]
    terms = ", ".join(f"{k} {v:.3g}" for k, v in res.rho_terms.items())
    pt = plant_terms(design)
    df = ("no scenario declares model (37)'s d, f" if pt is None else
          "d_f: model (37)'s d, f of scenario" + ("s " if len(pt.names) > 1 else " ")
          + ", ".join(repr(n) for n in pt.names))
    head = (f"real sampled loop (nominal linearisation at theta0 = 0, rho = "
            f"{res.spectral_radius:.6g}); remainder |rho| <= {res.rho_bar:.4g} rad/s^2 "
            f"({terms}; {df})")
    rl = res.rate_level
    if ss.method == "rate":
        head += (f"; at the settled-reference level the remainder is split into its previous "
                 f"value (|rho| <= {ss.w_max[1]:.4g}, absorbed by the loop's static response) "
                 f"and its increment per sample (|d rho| <= {ss.rate:.3g})")
    if ss.invariant:
        rn, room = ss.tightest()
        tail = ("; at the any-reference level too" if mv.invariant else
                f"; at the any-reference level (fhan <= r_s, |v2| <= {mv.v_max[1]:.3g}) not "
                f"invariant: " + ("row " + mv.tightest()[0] + " active" if mv.consistent else
                                  f"sup|u| = {mv.sup['u']:.4g} or the remainder bound is "
                                  f"not self-consistent"))
        inv = Check("sampled.local_invariant", "pass", None,
                    f"{head}: for a settled step reference every QP row is inactive on the "
                    f"invariant outer bound F of the real loop (tightest {rn}, room "
                    f"{room:.4g}), so the MPC equals its linear law there on the sampled "
                    f"plant{tail}", key="gains")
    else:
        if not ss.consistent:
            why_t = (f"the remainder bound is not self-consistent on F (sup|theta| = "
                     f"{_deg(ss.sup['theta'])}, sup|u| = {ss.sup['u']:.4g})")
        else:
            rn, room = ss.tightest()
            why_t = (f"row {rn} becomes active on F (its supremum exceeds the bound by "
                     f"{-room:.4g})")
        if rl is None:
            rate_t = ""
        elif not rl.consistent:
            rate_t = ("; split into its value and its increment per sample, the remainder "
                      "bounds are not self-consistent either")
        else:
            rate_t = (f"; split into its value and its increment per sample (|d rho| <= "
                      f"{rl.rate:.3g}), row {rl.tightest()[0]} still exceeds its bound by "
                      f"{-rl.tightest()[1]:.4g}")
        inv = Check("sampled.local_invariant", bad, None,
                    f"{head}: not proved invariant for the constrained MPC on the sampled plant "
                    f"at the settled-reference level: {why_t}; the remainder is treated as an "
                    f"arbitrary bounded sequence, so the slowest real-loop mode amplifies it"
                    f"{rate_t}{beside}", key="gains")
    if not ss.invariant:
        return [inv, Check("sampled.local_bound", "skip", None,
                           "no tracking bound on the sampled plant: sampled.local_invariant "
                           "is not proved", key="requirements.tracking_error_max")]
    b = ss.theta_v1
    req = design.requirements.tracking_error_max
    both = (f"|theta - v1| <= {_deg(b)} on the sampled plant for a settled step reference "
            f"(|v1| <= {_deg(ss.v_max[0])})" + (f", <= {_deg(mv.theta_v1)} for any reference"
                                                 if mv.invariant else ""))
    if req is None:
        return [inv, Check("sampled.local_bound", "pass", None,
                           f"{both}; no requirements.tracking_error_max given",
                           key="requirements")]
    margin = float((req - b) / req)
    st = "pass" if margin >= 0 else bad
    return [inv, Check("sampled.local_bound", st, margin,
                       f"{both}; requirements.tracking_error_max = {_deg(req)}{beside}",
                       key="requirements.tracking_error_max")]


# ------------------------------------------------------------------------------------------
# an explicit invariant polytope of the real loop (what the simulation tests)
# ------------------------------------------------------------------------------------------

_SCALES = (8.0, 4.0, 2.0, 1.5, 1.2, 1.05)


@dataclass(frozen=True)
class SampledPolytope:
    """O_s: a robust positively invariant polytope of the real constrained loop.

    O_s = {X : G X ≤ g} is the maximal RPI subset, for the real loop's linear dynamics in the
    coordinates Y = X_loop − S v, of the region C where every QP row is inactive and
    |θ|, |θ'|, |u| stay within the bounds ``assumed`` that the remainder bound ``rho_O``
    rests on (for every reference level |v1| ≤ v̄1 and, at the ``"q_ss"`` level, v2 = 0,
    fhan = 0). On C the MPC is its linear law and the plant is the linear loop driven by
    |ρ̃| ≤ ρ_O, so a state of O_s has its successor in O_s: once the real loop is in O_s it
    stays there (docs/derivation.md §17).

    Attributes
    ----------
    level : {"q_ss", "q_max"}
    G : ndarray (m, 16)
        Rows on X (:data:`STATE_NAMES`), X in absolute coordinates (no shift).
    g : ndarray (m,)
    v_max : (v̄1, v̄2)
        The reference envelope the polytope holds for (v̄2 = 0 at ``"q_ss"``).
    fhan_max : float
    rho_O : float
        The remainder bound on C (≥ the bound of the minimal set F).
    assumed : dict of str to float
        sup |θ|, |θ'|, |u| allowed on C (with the reference term).
    scale : float
        ρ_a/ρ̄: C's bounds are the supports of F at the remainder level ρ_a = scale · ρ̄.
    transient : ndarray (K+1,)
        B_k ≥ |θ − v1| k steps after a step in O_s (nonincreasing; B_K for every later k).
    bound : float
        h_F(θ − v1) of the level (the claim of ``sampled.local_bound`` at that level).
    iterations : int
    G_rho, rate_O, zoh
        The increment form only: the rows' coefficients of ρ̃(i−1) (m, 2), the increment
        bound D_O, and (Φ, Γ, b0) of the nominal hold that measures ρ̃ from samples.
    covered : tuple of str
        The scenarios whose model (37) d, f are in the remainder bound.
    """

    level: str
    G: Array
    g: Array
    v_max: tuple[float, float]
    fhan_max: float
    rho_O: float
    assumed: dict[str, float]
    scale: float
    transient: Array
    bound: float
    iterations: int
    G_rho: Array | None = None
    rate_O: float | None = None
    zoh: tuple[Array, Array, float] | None = None
    covered: tuple[str, ...] = ()

    @property
    def method(self) -> str:
        """``"bounded"`` (X alone) or ``"rate"`` (X and the previous remainder ρ̃(i−1))."""
        return "bounded" if self.G_rho is None else "rate"

    def excess(self, X: Array, rho_prev: Array | None = None) -> Array:
        """max over rows of (G X [+ G_rho ρ̃(i−1)] − g)/(1 + |g|) per row of X (n, 16)
        (≤ 0: inside); ``rho_prev`` (n, 2) is needed in the increment form."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        val = X @ self.G.T
        if self.G_rho is not None:
            val = val + np.atleast_2d(np.asarray(rho_prev, dtype=float)) @ self.G_rho.T
        return ((val - self.g) / (1.0 + np.abs(self.g))).max(axis=1)

    def held_remainder(self, x: Array, u: Array) -> Array:
        """ρ̃(i) (n−1, 2) from the samples x = (θ, θ') (n, 2) and the applied u (n,):
        diag(Γ) ρ̃(i) = x(i+1) − Φ x(i) − Γ b0 u(i) (the nominal linearisation's exact
        zero-order hold, solved row by row)."""
        Phi, Gam, b0 = self.zoh
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        return (x[1:] - x[:-1] @ Phi.T - np.outer(b0 * u[:-1], Gam)) / Gam


def sampled_polytope(design: Design, model: Model, res: SampledLocalBound, *,
                     max_iterations: int = 300) -> SampledPolytope | None:
    """O_s for the widest level of ``res`` that is invariant (None when none is, or the
    iteration does not converge to a non-empty set at any of :data:`_SCALES`).

    For a trial ρ_a = scale · ρ̄ the region C bounds θ, θ', u by their supports on F(ρ_a),
    its remainder bound is ρ_O = R(those bounds) (:func:`remainder_bound`); it is accepted when
    ρ_O ≤ ρ_a (so F(ρ_O) ⊆ C) and every QP row keeps room on F(ρ_O); then the
    Kolmanovsky–Gilbert iteration (:func:`~pamcert.certificate.invariance.maximal_rpi`) gives
    O_s ⊇ F(ρ_O). Every row of C is symmetric: a row lo ≤ r ≤ hi is kept as
    |r| ≤ min(hi, −lo) minus its reference term (a subset: sound).
    """
    from pamcert.certificate.invariance import Disturbance, maximal_rpi, mrpi_support

    if res.K0 is None or res.rows is None or not res.invariant and not res.levels[
            "q_ss"].invariant:
        return None
    name = "q_max" if res.levels["q_max"].invariant else "q_ss"
    lv = res.levels[name]
    if lv.method != "bounded":  # the increment form: a polytope in (X, ρ̃(i−1))
        return _rate_polytope(design, model, res, lv, max_iterations=max_iterations)
    rows = res.rows
    lc = _loop_coordinates(design, model, res.K0, rows)
    vmax = np.asarray(lv.v_max)
    fh = float(lv.w_max[0])
    u_max = float(design.constraints.u_max)
    no = len(_OUTPUTS)
    idx = {k: j for j, k in enumerate(_OUTPUTS)}
    unit = {nm: mrpi_support(lc.Ml, (Disturbance.independent(lc.E, wk, nm),), lc.GL).upper
            for nm, wk in (("fhan", np.array([1.0, 0.0, 0.0])),
                           ("rho", np.array([0.0, 1.0, 1.0])))}
    vterm = np.abs(lc.Gv) @ vmax
    half = np.minimum(rows.hi, -rows.lo)
    for scale in _SCALES:
        rho_a = scale * float(lv.w_max[1])
        sup_a = vterm + unit["fhan"] * fh + unit["rho"] * rho_a
        th, om = intersample_bounds(design, sup_a[idx["theta"]], sup_a[idx["dtheta"]],
                                    sup_a[idx["u"]])
        if not (math.isfinite(th) and sup_a[idx["u"]] <= u_max):
            continue
        rho_O = remainder_bound(design, model, th, sup_a[idx["u"]], om)[0]
        sup_O = vterm + unit["fhan"] * fh + unit["rho"] * rho_O
        if not (rho_O <= rho_a and np.all(sup_O[no:] < half)):
            continue
        c_all = np.concatenate([sup_a[1:no], half]) - vterm[1:]
        H = lc.GL[1:]
        poly = maximal_rpi(lc.Ml, (Disturbance.independent(lc.E, np.array(
            [fh, rho_O, rho_O]), "w"),), np.vstack([H, -H]), np.concatenate([c_all, c_all]),
            max_iterations=max_iterations)
        if poly.status != "converged":
            continue
        dist = (Disturbance.independent(lc.E, np.array([fh, rho_O, rho_O]), "w"),)
        from pamcert.certificate.invariance import transient_bound

        b = transient_bound(poly, lc.Ml, dist, lc.GL[0], 400,
                            stop_below=float(unit["fhan"][0] * fh + unit["rho"][0] * rho_O)
                            * (1 + 1e-3))
        B = np.minimum.accumulate(b) + vterm[0]
        return SampledPolytope(
            level=name, G=poly.G @ lc.to_Y, g=np.asarray(poly.g, dtype=float),
            v_max=(float(vmax[0]), float(vmax[1])), fhan_max=fh, rho_O=float(rho_O),
            assumed={k: float(sup_a[idx[k]]) for k in ("theta", "dtheta", "u")},
            scale=scale, transient=B, bound=float(lv.theta_v1), iterations=poly.iterations,
            covered=_covered(design))
    return None


def _rate_polytope(design: Design, model: Model, res: SampledLocalBound, lv: SampledLevel, *,
                   max_iterations: int = 300) -> SampledPolytope | None:
    """O_Z: the increment form's invariant set as a polytope (the settled level).

    In Z = Y − G0 ρ̃(i−1) (:func:`_rate_form_level`) the region C bounds θ, θ', u and the
    Z(i−1) part of Δu by their supports at (ρ_a, D_a) = scale · (ρ̄, D), and every QP row by
    its bound less the static and reference terms; with ρ_O = R(θ̂, ū) and
    D_O = (L_θ T ω̂ + L_u h_Δu D_a)/(1 − L_u |K_u E_ρ|) it is accepted when ρ_O ≤ ρ_a and
    D_O ≤ D_a; O_Z is the maximal RPI subset of C for Z⁺ = M Z + (E_ρ − G0) Δρ̃,
    |Δρ̃| ≤ D_O. A state with Z(j) ∈ O_Z, |ρ̃(j−1)| ≤ ρ_O and |Δρ̃(j−1)| ≤ D_O keeps all three
    from then on (the induction of :func:`_rate_form_level` with O_Z for F_Z).
    """
    from pamcert.certificate.invariance import (
        Disturbance,
        maximal_rpi,
        mrpi_support,
        transient_bound,
    )

    rows = res.rows
    lc = _loop_coordinates(design, model, res.K0, rows)
    Ml, GL, T = lc.Ml, lc.GL, lc.T
    n = Ml.shape[0]
    E_rho = lc.E[:, 1:3]
    G0 = np.linalg.solve(np.eye(n) - Ml, E_rho)
    Er = E_rho - G0
    Ku = GL[_OUTPUTS.index("u")]
    Kdu = Ku @ (Ml - np.eye(n))
    unit = Disturbance.independent(Er, np.ones(2), "increment")
    hZ = mrpi_support(Ml, (unit,), np.vstack([GL, Kdu])).upper
    h_out, h_du = hZ[:len(GL)], float(hZ[len(GL)])
    ku_e = float(np.abs(Ku @ E_rho).sum())
    stat = np.abs(GL @ G0).sum(axis=1)
    vmax = np.array([lc.v1max, 0.0])
    vterm = np.abs(lc.Gv) @ vmax
    half = np.minimum(rows.hi, -rows.lo)
    u_max = float(design.constraints.u_max)
    idx = {k: j for j, k in enumerate(_OUTPUTS)}
    no = len(_OUTPUTS)
    for scale in _SCALES:
        rho_a, D_a = scale * float(lv.w_max[1]), scale * float(lv.rate)
        sup_a = vterm + stat * rho_a + h_out * D_a
        th_hat, om_hat = intersample_bounds(design, sup_a[idx["theta"]],
                                            sup_a[idx["dtheta"]], sup_a[idx["u"]])
        if not (math.isfinite(th_hat) and sup_a[idx["u"]] <= u_max):
            continue
        rho_O = remainder_bound(design, model, th_hat, sup_a[idx["u"]], om_hat)[0]
        L_th, L_u = remainder_slopes(design, model, th_hat, sup_a[idx["u"]])
        if L_u * ku_e >= 1.0:
            continue
        inc = _terms_increment(design, th_hat, om_hat, sup_a[idx["dtheta"]])
        D_O = ((L_th * T * om_hat + L_u * h_du * D_a + inc) / (1.0 - L_u * ku_e)
               * (1 + 1e-12))
        c_rows = half - vterm[no:] - stat[no:] * rho_a
        if not (rho_O <= rho_a and D_O <= D_a and np.all(c_rows > 0)):
            continue
        H = np.vstack([GL[1:no], Kdu[None, :], GL[no:]])
        c = np.concatenate([h_out[1:no] * D_a, [h_du * D_a], c_rows])
        dist = (unit.scaled(D_O),)
        poly = maximal_rpi(Ml, dist, np.vstack([H, -H]), np.concatenate([c, c]),
                           max_iterations=max_iterations)
        if poly.status != "converged":
            continue
        g0 = GL[0]
        b = transient_bound(poly, Ml, dist, g0, 400,
                            stop_below=float(h_out[0] * D_O) * (1 + 1e-3))
        B = np.minimum.accumulate(b) + vterm[0] + stat[0] * rho_O
        Gy = poly.G                       # rows on Z = to_Y X − G0 ρ̃(i−1)
        loop = lc.loop
        return SampledPolytope(
            level="q_ss", G=Gy @ lc.to_Y, g=np.asarray(poly.g, dtype=float),
            v_max=(float(vmax[0]), 0.0), fhan_max=0.0, rho_O=float(rho_O),
            assumed={k: float(sup_a[idx[k]]) for k in ("theta", "dtheta", "u")},
            scale=scale, transient=B, bound=float(lv.theta_v1), iterations=poly.iterations,
            G_rho=-(Gy @ G0), rate_O=float(D_O),
            zoh=(loop.Phi.copy(), loop.Gamma.copy(), float(model.coefficients.b0)),
            covered=_covered(design))
    return None


def _covered(design: Design) -> tuple[str, ...]:
    pt = plant_terms(design)
    return () if pt is None else pt.names
