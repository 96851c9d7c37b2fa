"""An explicit invariant polytope of the real sampled loop (docs/derivation.md §17).

:func:`sampled_polytope` builds the polytope O_s and the transient bounds of |θ − v1| that
the simulation tests a run against (``sim.<scenario>.sampled_local``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcert.certificate.sampled.local import (
    _OUTPUTS,
    SampledLevel,
    SampledLocalBound,
    _loop_coordinates,
    _terms_increment,
    intersample_bounds,
    plant_terms,
    remainder_bound,
    remainder_slopes,
)
from pamcert.certificate.sampled.loop import (
    Array,
)
from pamcert.design.types import Design
from pamcert.model import Model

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
