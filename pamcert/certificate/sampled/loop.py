"""The real sampled loop near the reference as a linear system (docs/derivation.md §17).

The plant's exact zero-order hold (:func:`plant_zoh`, its power series
:func:`plant_zoh_series`), the controller's linear maps (:func:`controller_maps`), the closed
loop X(i+1) = M X(i) + N w(i) (:func:`sampled_loop`), the box of plant numbers it ranges over
(:func:`parameter_box`) and its dominant mode (:func:`dominant_mode`). The state and the
inputs are described in :mod:`pamcert.certificate.sampled`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from pamcert.design.types import Design
from pamcert.model import Model, lifted_coefficients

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
    from pamcert.plant import PlantModel

    box = PlantModel.of(design.plant, design.plant_range).coefficient_ranges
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
                        theta_op=th, u_op=u_op,
                        ranges=dict(design.plant_range or {}))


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
