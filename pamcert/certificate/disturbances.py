"""The disturbance model of the certificate: what enters the ζ model (26) each step, how large
it can be, and which assumption each bound rests on.

One step of the lifted model is ζ(i+1) = A_ζ ζ(i) + E w(i) with |w_m(i)| ≤ w̄_m. The columns
of E and their bounds come from three sources:

* q, through D_ζ, with q̄ = T r_s + T b1 (v̄1 + r̄1) (docs/derivation.md §4);
* Δd, the disturbance rate, when a bound Δ̄d is given (``constraints.dw_max``) or derived from
  ``constraints.du_max`` over the plant box (§13, deviation D2): three columns [0₂; F_e e_j]
  with bounds T³Δ̄d, T²Δ̄d, TΔ̄d (assumption A3, ``dw``);
* η1, the sampled-data residual, in ``sampled-plant`` scope (§14): three columns [0₂; F_e J_η]
  with bound η̄1 each (assumption A4, ``sampled_data``).

:func:`disturbance_model` computes them once per design; the tightening, the terminal set,
the ultimate and local bounds (through the tightening) and the assumption ledger all read the
same :class:`DisturbanceModel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcert.certificate.disturbance_bounds import (
    PARAMETERS,
    BoundTerms,
    disturbance_rate_bound,
    envelope_box,
    nominal_coefficients,
    plant_coefficient_ranges,
    sampled_residual_bound,
)
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.model import Model

__all__ = [
    "DisturbanceModel",
    "disturbance_model",
    "disturbance_stage",
    "effective_dd_max",
    "nominal_parameters",
    "plant_box_used",
    "q_bound",
    "sampled_residual",
    "sampled_residual_max",
]


@dataclass(frozen=True)
class DisturbanceModel:
    """The one-step disturbance E w, |w_m| ≤ w̄_m, of the ζ model (26) and its sources.

    Attributes
    ----------
    q_max : float
        q̄ (docs/derivation.md §4).
    dd_max : float or None
        Δ̄d entering the sets: ``constraints.dw_max``, else the bound derived from
        ``constraints.du_max`` (§13), else None (neglected).
    eta1 : BoundTerms or None
        η̄1 of §14 over the plant box (None when θ̄ > π/2), whatever the scope.
    eta1_max : float or None
        η̄1 entering the sets: ``eta1.total`` in ``sampled-plant`` scope, else None.
    E : ndarray (8, M)
        The directions in ζ: D_ζ, then the Δd columns, then the η1 columns.
    w_max : ndarray (M,)
        Their bounds w̄_m.
    sources : tuple of str
        Per column, what it carries: ``"q"``, ``"dw"`` (assumption A3) or ``"sampled_data"``
        (assumption A4).
    """

    q_max: float
    dd_max: float | None
    eta1: BoundTerms | None
    eta1_max: float | None
    E: np.ndarray
    w_max: np.ndarray
    sources: tuple[str, ...]


def nominal_parameters(design: Design) -> dict[str, float]:
    """The design's nominal plant parameters (the names of ``PARAMETERS``) as floats."""
    p = design.plant
    return {k: float(getattr(p, k)) for k in PARAMETERS}


def plant_box_used(design: Design) -> tuple[float, float]:
    """(θ̄, θ̄') the bounds use: the reference envelope's when ``constraints.ref_max`` is
    declared and ``plant_box`` is not given, else (s̄1, s̄2)."""
    c = design.constraints
    if c.ref_max is None or "plant_box" in design.certificate.given:
        return float(c.s1_max), float(c.s2_max)
    env = envelope_box(c.ref_max, c.r_max, c.eps_max, (c.s1_max, c.s2_max))
    return env.theta_max, env.omega_max


def effective_dd_max(design: Design) -> float | None:
    """Δ̄d the sets use: ``dw_max`` if given, else derived from ``du_max`` (§13), else None."""
    c = design.constraints
    if c.dw_max is not None:
        return float(c.dw_max)
    if c.du_max is None:
        return None
    th, om = plant_box_used(design)
    if th > math.pi / 2:
        return None
    nom = nominal_parameters(design)
    box = plant_coefficient_ranges(nom, design.plant_range or None)
    return disturbance_rate_bound(box, nominal_coefficients(nom), th, om, c.u_max, design.T,
                                  du_max=c.du_max).total


def sampled_residual(design: Design) -> BoundTerms | None:
    """η̄1 of §14 for the design's plant box and θ̄ (None when θ̄ > π/2).

    θ̈̄ uses the design's w̄d when ``constraints.w_max`` is given, else the derived bound.
    """
    c = design.constraints
    th, _ = plant_box_used(design)
    if th > math.pi / 2:
        return None
    nom = nominal_parameters(design)
    box = plant_coefficient_ranges(nom, design.plant_range or None)
    w_plant = None if c.w_max is None else float(c.w_max)
    return sampled_residual_bound(box, th, c.u_max, design.T, w_plant_max=w_plant)


def sampled_residual_max(design: Design) -> float | None:
    """η̄1 of §14 (:func:`sampled_residual`'s total; None when θ̄ > π/2)."""
    eta = sampled_residual(design)
    return None if eta is None else eta.total


def q_bound(design: Design, model: Model) -> float:
    """q̄ = T r_s + T b1 (s̄1 + r̄1) (docs/derivation.md §4).

    Examples
    --------
    >>> import math  # Table 1: T = 0.01, r_s = 100°/s², b1 = 0.497359, s̄1 = 15°, r̄1 = 20°
    >>> round(0.01 * math.radians(100) + 0.01 * 0.497359 * math.radians(35), 6)
    0.020491
    """
    c = design.constraints
    T = design.T
    # |ŝ1| = |v1 − r1| ≤ v̄1 + r̄1: the paper takes v̄1 = s̄1; a declared reference envelope
    # above s̄1 (constraints.ref_max, docs/derivation.md §11) must be used instead
    v1_max = c.s1_max if c.ref_max is None else max(c.s1_max, float(c.ref_max[0]))
    return T * design.td.r + T * model.coefficients.b1 * (v1_max + float(c.r_max[0]))


def disturbance_model(design: Design, model: Model) -> DisturbanceModel:
    """The disturbance model of ``design`` (see the module docstring).

    Within one step the three Δd taps carry three different values (Δd(i), Δd(i−1),
    Δd(i−2)), so treating them as independent is exact for one step; across steps the same
    value recurs, and the exact ("grouped") support of §13 is smaller, but the shift argument
    of Lemma 1 needs the per-step form (§13).
    """
    T = design.T
    q_max = q_bound(design, model)
    cols, w_max = [model.loop.D[:, 0].reshape(8, 1)], [q_max]
    sources = ["q"]
    dd = effective_dd_max(design)
    if dd is not None:
        cols.append(np.vstack([np.zeros((2, 3)), model.lifted.Fe[:, :3]]))
        w_max += [T**3 * dd, T**2 * dd, T * dd]
        sources += ["dw"] * 3
    eta = sampled_residual(design)
    eta_max = None
    if design.certificate.scope == "sampled-plant" and eta is not None:
        from pamcert.certificate.support import eta1_directions, zeta_directions

        eta_max = eta.total
        cols.append(zeta_directions(model.lifted.Fe, eta1_directions(T)))
        w_max += [eta_max] * 3
        sources += ["sampled_data"] * 3
    return DisturbanceModel(q_max=q_max, dd_max=dd, eta1=eta, eta1_max=eta_max,
                            E=np.column_stack(cols), w_max=np.array(w_max),
                            sources=tuple(sources))


def disturbance_stage(design: Design, model: Model) -> tuple[DisturbanceModel, list[Check]]:
    """The disturbance stage in the common shape ``stage(design, model) -> (result, [Check])``
    (it has no checks of its own: the assumption ledger checks what its bounds rest on)."""
    return disturbance_model(design, model), []
