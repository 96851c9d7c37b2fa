"""Ultimate bound σ of Theorem 1 and the tracking-error bound (docs/derivation.md §8, deviation D6).

With V(i) = J*(i) the optimal cost of Prob 1 and the shifted candidate of Lemma 1,

    J*(i+1) − J*(i) ≤ −‖ζ(i)‖²_Q − ‖h*(0,i)‖²_R + σ,
    σ = λ̄(P)(2Θ(Ts)Ω(Ts) + Ω(Ts)²) + Σ_{s=1}^{Ts−1} λ̄(Q)(2Θ(s)Ω(s) + Ω(s)²),

from ‖a+b‖²_X − ‖a‖²_X ≤ λ̄(X)(2‖a‖ + ‖b‖)‖b‖. The paper prints λ̄²(P), λ̄²(Q) (σ_paper, shown
only). On {‖ζ‖²_Q ≤ σ} the tracking error e_s = M ζ satisfies ‖e_s‖ ≤ ‖M‖ λ_min(Q)^{−1/2} σ^{1/2}.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from pamcert.certificate.tightening import Tightening
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.jsonutil import finite_or_none
from pamcert.model import Model

__all__ = [
    "M_TRACKING",
    "UltimateBound",
    "box_radius",
    "disturbance_radius",
    "sigma_from",
    "ultimate_bound",
]

M_TRACKING = np.array([[1.0, 0, -1, 0, 0, 0, 0, 0], [0, 1.0, 0, -1, 0, 0, 0, 0]])
"""e_s = (v1 − s1, v2 − s2) = r − ε = M ζ (Theorem 1). The paper prints M with
+1 entries (the extraction lost the signs); ‖M‖₂ = √2 either way, so the bound is the same."""


@dataclass(frozen=True)
class UltimateBound:
    """Θ, Ω, σ and the tracking-error bound (docs/derivation.md §8).

    Attributes
    ----------
    Theta : ndarray, shape (Ts,)
        Θ(s), s = 1..Ts: max ‖ζ‖ over the tightened box at s, = ‖(bound − φ(s))₊‖₂ (inf when
        the box leaves a coordinate unbounded, as the paper's rows leave ε1(i−1..i−3)).
    Omega : ndarray, shape (Ts,)
        Ω(s), s = 1..Ts: max ‖A^{s−1} E w‖₂ over the one-step disturbance |w_m| ≤ w̄_m
        (= q̄ ‖A^{s−1} D‖₂ without Δd).
    sigma : float
        σ with λ̄(P), λ̄(Q) (derived).
    sigma_paper : float
        The paper's printed form with λ̄²(P), λ̄²(Q) (deviation D6).
    tracking_bound : float
        ‖M‖₂ λ_min(Q)^{−1/2} σ^{1/2} [rad, rad/s mixed: ‖(e_s1, e_s2)‖₂].
    vacuous : bool
        tracking_bound > s̄1 (or infinite): the bound says nothing the constraints do not.
    """

    Theta: np.ndarray
    Omega: np.ndarray
    sigma: float
    sigma_paper: float
    tracking_bound: float
    vacuous: bool
    lambda_max_P: float
    lambda_max_Q: float
    lambda_min_Q: float
    M_norm: float
    s1_max: float

    def to_dict(self) -> dict:
        """The ``"bound"`` JSON section; inf → None."""
        return {
            "Theta": [finite_or_none(x) for x in self.Theta],
            "Omega": [finite_or_none(x) for x in self.Omega],
            "sigma": finite_or_none(self.sigma),
            "sigma_paper": finite_or_none(self.sigma_paper),
            "tracking_bound": finite_or_none(self.tracking_bound),
            "vacuous": bool(self.vacuous),
            "lambda_max_P": float(self.lambda_max_P),
            "lambda_max_Q": float(self.lambda_max_Q),
            "lambda_min_Q": float(self.lambda_min_Q),
            "M_norm": float(self.M_norm),
            "s1_max": float(self.s1_max),
        }


def box_radius(t: Tightening, s: int) -> float:
    """Θ(s) = max ‖ζ‖₂ over {|g_kᵀ ζ| ≤ bound_k − φ_k(s)} for unit-vector rows g_k.

    The box is a product of intervals, so the maximum is at a vertex: ‖(bound − φ(s))₊‖₂. A
    coordinate no row bounds makes it infinite. The positive part keeps Θ an upper bound (a
    negative room means the set is empty, which ``sets.state_nonempty`` reports).
    """
    G = t.G
    if not np.all((np.abs(G) == 1).sum(axis=1) == 1) or not np.all(np.abs(G).sum(axis=1) == 1):
        raise ValueError("box_radius needs unit-vector rows")
    covered = np.abs(G).sum(axis=0) > 0
    if not np.all(covered):
        return math.inf
    half = np.full(G.shape[1], np.inf)
    for row, b in zip(G, t.state_bounds(s), strict=True):
        i = int(np.argmax(np.abs(row)))
        half[i] = min(half[i], max(float(b), 0.0))
    return float(np.linalg.norm(half))


def disturbance_radius(A: np.ndarray, E: np.ndarray, wmax: np.ndarray, s: int) -> float:
    """Ω(s) = max ‖A^{s−1} E w‖₂ over |w_m| ≤ w̄_m (a convex maximum: at a vertex of the box).

    Examples
    --------
    >>> round(disturbance_radius(np.eye(2), np.array([[0.0], [1.0]]), np.array([0.5]), 1), 3)
    0.5
    """
    V = np.linalg.matrix_power(A, s - 1) @ E * wmax  # columns scaled by w̄
    if V.shape[1] == 1:
        return float(np.linalg.norm(V[:, 0]))
    best = 0.0
    for signs in itertools.product((1.0, -1.0), repeat=V.shape[1] - 1):  # ± symmetry
        best = max(best, float(np.linalg.norm(V @ np.array([1.0, *signs]))))
    return best


def sigma_from(Theta: np.ndarray, Omega: np.ndarray, lam_P: float, lam_Q: float) -> float:
    """σ = lam_P (2Θ(Ts)Ω(Ts) + Ω(Ts)²) + Σ_{s<Ts} lam_Q (2Θ(s)Ω(s) + Ω(s)²).

    Index 0 of ``Theta``/``Omega`` is s = 1. inf·0 terms (Ω = 0) count as 0.

    Examples
    --------
    >>> sigma_from(np.array([1.0, 2.0]), np.array([0.5, 1.0]), 10.0, 1.0)
    51.25
    """
    def term(th: float, om: float) -> float:
        return 0.0 if om == 0 else 2 * th * om + om**2

    total = lam_P * term(float(Theta[-1]), float(Omega[-1]))
    for th, om in zip(Theta[:-1], Omega[:-1], strict=True):
        total += lam_Q * term(float(th), float(om))
    return float(total)


def ultimate_bound(design: Design, model: Model, tightening: Tightening, P: np.ndarray
                   ) -> tuple[UltimateBound, list[Check]]:
    """Bound stage: Θ(s), Ω(s), σ, σ_paper and the tracking-error bound, with two checks.

    Parameters
    ----------
    design, model
    tightening : Tightening
        The design's formulation (the paper's rows give Θ = inf, hence σ = inf).
    P : ndarray (8, 8)
        The certified Lyapunov matrix (symmetrized here before taking λ̄).

    Checks
    ------
    ``bound.finite``
        Pass when σ < inf. Margin: None (no natural distance; the numbers are in the message).
    ``bound.informative``
        Margin: log10(reference / tracking_bound), in decades, positive when the bound is below
        the reference. With ``requirements.tracking_error_max``: pass when the bound is below
        it; otherwise warn (a sufficient bound only: exceeding the requirement proves nothing).
        Without it the reference is s̄1: pass below s̄1, warn ("vacuous") above, with the number
        of orders of magnitude. Skip when σ is infinite.
    """
    Ts = tightening.horizon
    A = model.loop.A
    Q = np.asarray(design.mpc.Q, dtype=float)
    P = (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T) / 2
    lam_P = float(np.linalg.eigvalsh(P)[-1])
    eq = np.linalg.eigvalsh((Q + Q.T) / 2)
    lam_Q, lam_min_Q = float(eq[-1]), float(eq[0])
    Theta = np.array([box_radius(tightening, s) for s in range(1, Ts + 1)])
    Omega = np.array([disturbance_radius(A, tightening.disturbance, tightening.disturbance_max, s)
                      for s in range(1, Ts + 1)])
    sigma = sigma_from(Theta, Omega, lam_P, lam_Q)
    sigma_paper = sigma_from(Theta, Omega, lam_P**2, lam_Q**2)
    M_norm = float(np.linalg.norm(M_TRACKING, 2))
    tracking = M_norm * math.sqrt(sigma / lam_min_Q) if math.isfinite(sigma) else math.inf
    s1 = float(design.constraints.s1_max)
    b = UltimateBound(Theta, Omega, sigma, sigma_paper, tracking, not tracking <= s1, lam_P,
                      lam_Q, lam_min_Q, M_norm, s1)
    return b, [_finite_check(b, tightening), _informative_check(b, design)]


def _finite_check(b: UltimateBound, t: Tightening) -> Check:
    if math.isfinite(b.sigma):
        return Check("bound.finite", "pass", None,
                     f"sigma = {b.sigma:.4g} (with lambda_max(P) = {b.lambda_max_P:.4g}; the "
                     f"paper's lambda_max^2 form gives {b.sigma_paper:.4g}, deviation D6); "
                     f"Theta({t.horizon}) = {b.Theta[-1]:.4g}, Omega({t.horizon}) = "
                     f"{b.Omega[-1]:.4g}", key="mpc")
    unbounded = [i for i in range(8) if not np.any(t.G[:, i])]
    why = (f"Theta(s) is unbounded: the {t.formulation} rows do not bound zeta coordinates "
           f"{unbounded} (eps1(i-1..i-3): deviation D3); use mpc.formulation = \"sound\""
           if unbounded else "Theta or Omega is not finite")
    return Check("bound.finite", "fail", None, f"sigma is infinite: {why}",
                 key="mpc.formulation")


def _informative_check(b: UltimateBound, design: Design) -> Check:
    if not math.isfinite(b.tracking_bound):
        return Check("bound.informative", "skip", None,
                     "no tracking-error bound: sigma is infinite", key="mpc.formulation")
    req = design.requirements.tracking_error_max
    bound = b.tracking_bound
    head = (f"tracking-error bound ||e_s|| <= ||M|| lambda_min(Q)^-1/2 sigma^1/2 = "
            f"{bound:.4g} rad")
    if req is not None:
        margin = math.log10(req / bound)
        if bound <= req:
            return Check("bound.informative", "pass", margin,
                         f"{head} <= requirements.tracking_error_max = {req:.4g} rad "
                         f"({margin:.2g} orders of magnitude below)",
                         key="requirements.tracking_error_max")
        extra = (f"; vacuous: above s1_max = {b.s1_max:.4g} rad by "
                 f"{math.log10(bound / b.s1_max):.1f} orders of magnitude" if b.vacuous else "")
        return Check("bound.informative", "warn", margin,
                     f"{head} exceeds requirements.tracking_error_max = {req:.4g} rad by "
                     f"{-margin:.1f} orders of magnitude{extra} (a sufficient bound only: the "
                     f"simulation measures the actual error)",
                     key="requirements.tracking_error_max")
    margin = math.log10(b.s1_max / bound)
    if b.vacuous:
        return Check("bound.informative", "warn", margin,
                     f"{head} is vacuous: it exceeds s1_max = {b.s1_max:.4g} rad by "
                     f"{-margin:.1f} orders of magnitude (the state constraints already say "
                     f"more; the simulation measures the actual error)", key="mpc")
    return Check("bound.informative", "pass", margin,
                 f"{head} < s1_max = {b.s1_max:.4g} rad ({margin:.2g} orders of magnitude "
                 f"below); no requirements.tracking_error_max given", key="mpc")
