"""The real sampled loop's robust invariant outer bound (docs/derivation.md §17).

The remainder inputs of the loop (gravity curvature, kw θ²u, the parameter mismatch, model
(37)'s d and f; :func:`remainder_bound`, :func:`remainder_slopes`,
:func:`intersample_bounds`), the invariant outer bound at each reference level with every QP
row inactive on it, and the tracking bound |θ − v1| on the arm (:func:`sampled_local_bound`,
:func:`sampled_local_checks`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pamcert.certificate.sampled.loop import (
    LOOP_STATES,
    N_X,
    Array,
    ControllerMaps,
    SampledLoop,
    controller_maps,
    sampled_loop,
)
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.model import Model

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
    mc = design.monte_carlo
    out = []
    for sc in design.scenarios or ():
        if sc.plant != "model37" or (sc.d is None and sc.f is None):
            continue
        scale = 1.0
        if mc is not None and mc.scenario == sc.name and mc.disturbance_scale is not None:
            scale = max(1.0, abs(float(mc.disturbance_scale[0])),
                        abs(float(mc.disturbance_scale[1])))
        out.append((sc.name, (sc.d, sc.f), float(sc.duration), scale))
    fz = design.falsify
    if "model37" in tuple(fz.plants) and (fz.d is not None or fz.f is not None):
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
    from pamcert.plant import PlantModel

    return PlantModel.of(design.plant, design.plant_range).coefficient_ranges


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
