"""Plant coefficients, the lifted ESO error model and the closed-loop matrices.

The derivation is in docs/derivation.md §1–4.

Everything here is a pure function of a :class:`~pamcert.design.types.Design` (or of plain numbers)
and returns numpy arrays. The lifted matrices are built from the re-derived coefficients
m11..m36 (deviations D1–D2 of docs/derivation.md), never from the paper's printed B̃ε.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcert.checks import Check
from pamcert.design.types import Design, Plant
from pamcert.plant import coefficients

__all__ = [
    "CONSISTENCY_TOL",
    "ClosedLoop",
    "LiftedModel",
    "Model",
    "PlantCoefficients",
    "Pole",
    "build_model",
    "check_consistency",
    "check_stability",
    "closed_loop",
    "consistency_error",
    "discrete_pole",
    "eso_error_matrix",
    "lifted_coefficients",
    "lifted_model",
    "plant_coefficients",
    "simulate_eso_errors",
]


@dataclass(frozen=True)
class PlantCoefficients:
    """b0, b1, kw, g/l̃ of eq. (2) and the disturbance bound w̄d (docs/derivation.md §1)."""

    b0: float
    b1: float
    kw: float
    w_max_model: float  # w̄d implied by |θ| ≤ s̄1 and |u| ≤ ū
    g_over_l: float = math.nan


def plant_coefficients(plant: Plant, s1_max: float, u_max: float) -> PlantCoefficients:
    """Coefficients of θ'' = b0 u − b1 θ + w_d, w_d = kw θ² u − (g/l̃) sin θ (eq. 2).

    The formulas are :func:`pamcert.plant.coefficients`; w̄d is
    :meth:`pamcert.plant.Coefficients.model_disturbance_bound`.

    Examples
    --------
    >>> from pamcert.design.types import Plant
    >>> p = Plant(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
    >>> c = plant_coefficients(p, s1_max=math.radians(15), u_max=1000.0)
    >>> round(c.b0, 7), round(c.b1, 6), round(c.w_max_model, 3)
    (0.0497359, 0.497359, 9.023)
    """
    c = coefficients(plant)
    return PlantCoefficients(b0=c.b0, b1=c.b1, kw=c.kw,
                             w_max_model=c.model_disturbance_bound(s1_max, u_max),
                             g_over_l=c.g_over_l)


def lifted_coefficients(T: float, b1: float, beta: np.ndarray) -> dict[str, float]:
    """The coefficients m11..m36 of the lifted error model (eqs. 18–22, signs restored).

    Examples
    --------
    >>> m = lifted_coefficients(0.01, 0.5, np.array([100.0, 0.0, 0.0]))
    >>> round(m["m11"], 12), m["m21"], m["m31"]
    (2.0, 200.0, -10000.0)
    """
    b1_, (B1, B2, B3) = b1, (float(x) for x in beta)
    m13 = 1 + T**2 * b1_ - T * B1 + T**2 * B2 - T**3 * B3
    return {
        "m11": 3 - T * B1,
        "m12": -(T**2) * b1_ - T**2 * B2 + 2 * T * B1 - 3,
        "m13": m13,
        "m14": -T,
        "m15": 2 * T,
        "m16": -T,
        "m17": -(T**2),
        "m18": T**2,
        "m19": -(T**3),
        "m21": 2 / T,
        "m22": -T * b1_ - T * B2 + 2 * B1 - 3 / T,
        "m23": m13 / T,
        "m24": 2.0,
        "m25": -1.0,
        "m26": -T,
        "m27": T,
        "m28": -(T**2),
        "m31": -1 / T**2,
        "m32": m13 / T**2,
        "m33": 1 / T,
        "m34": -1 / T,
        "m35": 1.0,
        "m36": -T,
    }


@dataclass(frozen=True)
class LiftedModel:
    """ε_s(i+1) = A_ε ε_s(i) + B_ε l(i) + D_ε l̄(i) + F_e J(i)  (eq. 22 with deviations D1–D2)."""

    G: np.ndarray  # 6×6
    A_tilde: np.ndarray  # 6×6
    B_tilde: np.ndarray  # 6×3
    D_tilde: np.ndarray  # 6×6
    Fe: np.ndarray  # (I − G)⁻¹
    A_eps: np.ndarray
    B_eps: np.ndarray
    D_eps: np.ndarray


def lifted_model(T: float, b1: float, beta: np.ndarray, *,
                 paper_printed_B: bool = False) -> LiftedModel:
    """Build the lifted ESO error model of docs/derivation.md §3.

    Parameters
    ----------
    paper_printed_B : bool
        Use the paper's printed B̃ε row 2 = [m24 0 0] instead of the derived [m24 m26 0].
        Only for demonstrating that :func:`consistency_error` detects it (deviation D1).
    """
    m = lifted_coefficients(T, b1, beta)
    G = np.zeros((6, 6))
    G[1, 0], G[2, 0], G[2, 1] = m["m21"], m["m31"], m["m33"]
    At = np.zeros((6, 6))
    At[0, [0, 3, 4]] = m["m11"], m["m12"], m["m13"]
    At[1, [0, 3]] = m["m22"], m["m23"]
    At[2, 0] = m["m32"]
    At[3, 0] = At[4, 3] = At[5, 4] = 1.0
    Bt = np.zeros((6, 3))
    Bt[0, 0] = m["m14"]
    Bt[1, :2] = m["m24"], (0.0 if paper_printed_B else m["m26"])
    Bt[2, :] = m["m34"], m["m35"], m["m36"]
    Dt = np.zeros((6, 6))
    Dt[0, :] = m["m15"], m["m17"], 0.0, m["m16"], m["m18"], m["m19"]
    Dt[1, :3] = m["m25"], m["m27"], m["m28"]
    Fe = np.linalg.inv(np.eye(6) - G)
    return LiftedModel(G, At, Bt, Dt, Fe, Fe @ At, Fe @ Bt, Fe @ Dt)


def eso_error_matrix(T: float, b1: float, beta: np.ndarray) -> np.ndarray:
    """The 3-state ESO error matrix of eqs. (12)–(14): ε(i+1) = A_e ε(i) − T l(i) + T Δd e3."""
    B1, B2, B3 = (float(x) for x in beta)
    return np.array(
        [[1 - T * B1, T, 0.0], [-T * b1 - T * B2, 1.0, T], [-T * B3, 0.0, 1.0]]
    )


def simulate_eso_errors(
    T: float, b1: float, beta: np.ndarray, eps0: np.ndarray, ell: np.ndarray, dd: np.ndarray
) -> np.ndarray:
    """Iterate eqs. (12)–(14) directly: rows ε(0..n) for inputs l = ``ell`` (n×3), Δd (n,)."""
    Ae = eso_error_matrix(T, b1, beta)
    eps = np.zeros((len(ell) + 1, 3))
    eps[0] = eps0
    for i in range(len(ell)):
        eps[i + 1] = Ae @ eps[i] - T * ell[i] + np.array([0.0, 0.0, T * dd[i]])
    return eps


def consistency_error(lifted: LiftedModel, T: float, b1: float, beta: np.ndarray,
                      *, steps: int = 40, seed: int = 0, with_eta1: bool = True) -> float:
    """Largest relative error of the lifted model against the 3-state ESO error dynamics.

    Simulates (12)–(14) with random ε(0), l(i), Δd(i) and (``with_eta1``) the sampled-data
    residual η1(i) of the s1 row (docs/derivation.md §14), which enters ε1(i+1) as +T η1(i),
    i.e. like −l1(i). The lifted model must reproduce ε_s(i+1) =
    F_e(Ã ε_s(i) + B̃ l(i) + D̃ l̄(i) + J(i) + J_η(i)) for every i ≥ 3 (where the history is
    defined), with J_η(i) = J0 η1(i) + J1 η1(i−1) + J2 η1(i−2), J0 = [T, −2, 1/T, 0, 0, 0],
    J1 = [−2T, 1, 0, 0, 0, 0], J2 = [T, 0, 0, 0, 0, 0]. The error is relative to the largest
    |ε_s| entry of the step.
    """
    rng = np.random.default_rng(seed)
    scale = np.array([1.0, 1.0 / T, 1.0 / T**2])
    eps0 = rng.standard_normal(3) * scale * 1e-2
    ell = rng.standard_normal((steps, 3)) * scale * 1e-2
    dd = rng.standard_normal(steps) / T**3 * 1e-2
    eta = rng.standard_normal(steps) / T * 1e-2 if with_eta1 else np.zeros(steps)
    ell_plant = ell.copy()
    ell_plant[:, 0] -= eta  # + T η1 in the ε1 row is − T l1
    eps = simulate_eso_errors(T, b1, beta, eps0, ell_plant, dd)
    J0 = np.array([T, -2.0, 1.0 / T, 0.0, 0.0, 0.0])
    J1 = np.array([-2.0 * T, 1.0, 0.0, 0.0, 0.0, 0.0])
    J2 = np.array([T, 0.0, 0.0, 0.0, 0.0, 0.0])
    worst = 0.0
    for i in range(3, steps):
        es = np.array([*eps[i], eps[i - 1, 0], eps[i - 2, 0], eps[i - 3, 0]])
        es_next = np.array([*eps[i + 1], eps[i, 0], eps[i - 1, 0], eps[i - 2, 0]])
        lbar = np.concatenate([ell[i - 1], ell[i - 2]])
        J = np.array([T**3 * dd[i - 2], T**2 * dd[i - 1], T * dd[i], 0.0, 0.0, 0.0])
        J = J + J0 * eta[i] + J1 * eta[i - 1] + J2 * eta[i - 2]
        pred = lifted.A_eps @ es + lifted.B_eps @ ell[i] + lifted.D_eps @ lbar + lifted.Fe @ J
        err = np.max(np.abs(pred - es_next)) / max(np.max(np.abs(es_next)), 1e-300)
        worst = max(worst, err)
    return worst


@dataclass(frozen=True)
class ClosedLoop:
    """ζ(i+1) = A_ζ ζ(i) + B_ζ h(i) + C_ζ l̄(i) + D_ζ q(i)  (eq. 26), ζ = [r; ε_s] ∈ R⁸."""

    A: np.ndarray  # 8×8
    B: np.ndarray  # 8×4
    C: np.ndarray  # 8×6
    D: np.ndarray  # 8×1
    A_r: np.ndarray  # 2×2


def closed_loop(T: float, b0: float, k: np.ndarray, lifted: LiftedModel,
                beta: np.ndarray) -> ClosedLoop:
    """Assemble A_ζ, B_ζ, C_ζ, D_ζ of eq. (26) (docs/derivation.md §4)."""
    k1, k2 = (float(x) for x in k)
    A_r = np.array([[1.0, T], [-T * b0 * k1, 1 - T * b0 * k2]])
    B_r = np.zeros((2, 6))
    B_r[0, 0], B_r[1, 0] = -T * beta[0], -T * beta[1]
    C_r = np.array([[0.0], [-T * b0]])
    D_r = np.array([[-T, 0.0, 0.0], [0.0, -T, 0.0]])
    E_r = np.array([[0.0], [1.0]])
    A = np.block([[A_r, B_r], [np.zeros((6, 2)), lifted.A_eps]])
    B = np.block([[C_r, D_r], [np.zeros((6, 1)), lifted.B_eps]])
    C = np.vstack([np.zeros((2, 6)), lifted.D_eps])
    D = np.vstack([E_r, np.zeros((6, 1))])
    return ClosedLoop(A=A, B=B, C=C, D=D, A_r=A_r)


@dataclass(frozen=True)
class Pole:
    """A discrete pole with its equivalent continuous natural frequency and damping."""

    block: str  # "tracking" | "eso" | "structural"
    z: complex
    magnitude: float
    wn: float  # rad/s, |ln z| / T
    damping: float  # −Re(ln z)/|ln z|

    def to_dict(self) -> dict:
        return {"block": self.block, "re": self.z.real, "im": self.z.imag,
                "magnitude": self.magnitude, "wn": self.wn, "damping": self.damping}


def discrete_pole(block: str, z: complex, T: float) -> Pole:
    """Pole data as python-control's ``damp`` computes it for a discrete system."""
    z = complex(z)
    mag = abs(z)
    if mag == 0.0:
        return Pole(block, z, 0.0, math.inf, 1.0)
    s = complex(math.log(mag), math.atan2(z.imag, z.real)) / T
    wn = abs(s)
    return Pole(block, z, mag, wn, -s.real / wn if wn > 0 else -1.0)


def _sorted(z: np.ndarray) -> np.ndarray:
    return z[np.lexsort((z.imag, -np.abs(z)))]


@dataclass(frozen=True)
class Model:
    """Everything the certificate needs from a design (docs/derivation.md §1–4)."""

    T: float
    coefficients: PlantCoefficients
    w_max: float  # w̄d used: constraints.w_max if given, else the model's
    lifted: LiftedModel
    loop: ClosedLoop
    tracking_poles: np.ndarray  # eig(A_r), complex
    eso_poles: np.ndarray  # eig(A_e), complex
    spectral_radius: float

    def poles(self) -> list[Pole]:
        """Pole breakdown of A_ζ: tracking, ESO and the three structural zeros."""
        out = [discrete_pole("tracking", z, self.T) for z in self.tracking_poles]
        out += [discrete_pole("eso", z, self.T) for z in self.eso_poles]
        out += [discrete_pole("structural", 0.0, self.T) for _ in range(3)]
        return out


def build_model(design: Design) -> Model:
    """Model stage of the pipeline: coefficients, lifted model and A_ζ for a design.

    The ESO poles are the eigenvalues of the 3-state error matrix A_e; eig(A_ζ) is the union
    of eig(A_r), eig(A_e) and three structural zeros (A_ζ is block upper triangular).
    """
    c = design.constraints
    coef = plant_coefficients(design.plant, c.s1_max, c.u_max)
    beta = design.gains.beta
    lifted = lifted_model(design.T, coef.b1, beta)
    loop = closed_loop(design.T, coef.b0, design.gains.k, lifted, beta)
    tracking = _sorted(np.linalg.eigvals(loop.A_r))
    eso = _sorted(np.linalg.eigvals(eso_error_matrix(design.T, coef.b1, beta)))
    rho = float(max(np.max(np.abs(tracking)), np.max(np.abs(eso))))
    return Model(
        T=design.T,
        coefficients=coef,
        w_max=c.w_max if c.w_max is not None else coef.w_max_model,
        lifted=lifted,
        loop=loop,
        tracking_poles=tracking,
        eso_poles=eso,
        spectral_radius=rho,
    )


CONSISTENCY_TOL = 1e-9


def check_consistency(model: Model, beta: np.ndarray) -> Check:
    """``model.consistency``: the lifted model reproduces eqs. (12)–(14) to relative 1e-9."""
    err = consistency_error(model.lifted, model.T, model.coefficients.b1, beta)
    margin = (CONSISTENCY_TOL - err) / CONSISTENCY_TOL
    if err <= CONSISTENCY_TOL:
        return Check("model.consistency", "pass", margin,
                     f"lifted model (18)-(22) with J and J_eta reproduces the 3-state ESO error "
                     f"dynamics "
                     f"(12)-(14): worst relative error {err:.1e} <= {CONSISTENCY_TOL:.0e}",
                     key="gains.beta")
    return Check("model.consistency", "fail", margin,
                 f"lifted model disagrees with the ESO error dynamics (12)-(14): relative "
                 f"error {err:.1e} > {CONSISTENCY_TOL:.0e}; the lifted matrices are wrong "
                 f"(internal error, please report)", key="gains.beta")


def check_stability(model: Model, gains_beta: np.ndarray, gains_k: np.ndarray) -> Check:
    """``model.stability``: ρ(A_ζ) < 1, naming the block and the pole on failure."""
    rho = model.spectral_radius
    margin = 1.0 - rho
    T = model.T
    if rho < 1.0:
        return Check("model.stability", "pass", margin,
                     f"rho(A_zeta) = {rho:.6f} < 1 (tracking poles |z| <= "
                     f"{np.max(np.abs(model.tracking_poles)):.6f}, ESO poles |z| <= "
                     f"{np.max(np.abs(model.eso_poles)):.6f})", key="gains")
    problems = []
    key = "gains"
    for block, poles in (("ESO", model.eso_poles), ("tracking", model.tracking_poles)):
        bad = [z for z in poles if abs(z) >= 1.0]
        if not bad:
            continue
        z = max(bad, key=abs)
        zs = f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z.real:.6g}{z.imag:+.6g}j"
        if block == "ESO":
            key = "gains.beta"
            tb1 = T * float(gains_beta[0])
            hint = (f" (T*beta1 = {tb1:.3g} > 2: reduce beta1 below {2 / T:.4g})"
                    if tb1 > 2 else " (reduce the observer gains beta or the period T)")
        else:
            key = "gains.k" if key == "gains" else key
            hint = " (change k1, k2 so that A_r is Schur)"
        problems.append(f"{block} pole at {zs}, |z| = {abs(z):.6f} >= 1{hint}")
    return Check("model.stability", "fail", margin,
                 f"rho(A_zeta) = {rho:.6f} >= 1: " + "; ".join(problems), key=key)
