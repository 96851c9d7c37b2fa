"""The assumption ledger A1–A6 of a certificate.

Theorem 1 and Lemma 1 speak about the discrete design model (3) and rest on bounds the paper
takes for granted (docs/derivation.md §11). This module derives what can be derived and gives
every assumption a status, *proved*, *given* or *neglected* (A4 in design-model scope is *out of
scope*), and turns the ledger into the ``assume.*`` checks:

* :func:`analyse_assumptions`, :func:`assumption_ledger`, :func:`assumption_checks`: the ledger
  and its checks (after simulation with the largest values seen).

The bounds it rests on (w̄, θ̄, θ̄', Δ̄d, η̄1 over the plant-parameter box) are computed by
:mod:`pamcert.certificate.disturbance_bounds`; the Δ̄d and η̄1 the sets use are read from the
design's :class:`~pamcert.certificate.disturbances.DisturbanceModel`, the one the tightening
reads too.

Units: SI, angles in radians.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from pamcert.certificate.disturbance_bounds import (
    BoundTerms,
    PlantBox,
    disturbance_rate_bound,
    envelope_box,
    lumped_disturbance_bound,
    nominal_coefficients,
    plant_coefficient_ranges,
    sampled_residual_bound,
)
from pamcert.certificate.disturbances import (
    DisturbanceModel,
    disturbance_model,
    nominal_parameters,
    plant_box_used,
)
from pamcert.certificate.witnesses import (
    INTEGRATED_REL,
    disturbance_rate_witness,
    exceeds,
    lumped_disturbance_witness,
    sampled_residual_witness,
)
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.jsonutil import finite_or_none, jsonable
from pamcert.model import Model

__all__ = [
    "Assumption",
    "AssumptionAnalysis",
    "AssumptionStatus",
    "Observation",
    "analyse_assumptions",
    "assumption_checks",
    "assumption_ledger",
]


# ----------------------------------------------------------------------------------------------
# The assumption ledger A1-A6 (docs/derivation.md §11)
# ----------------------------------------------------------------------------------------------

#: Statuses of an assumption (docs/derivation.md §11). "out_of_scope": A4 in design-model scope,
#: where the statement is about model (3), which has no sampled-data residual.
AssumptionStatus = Literal["proved", "given", "neglected", "out_of_scope"]

_LABELS = {"plant_box": "A1", "w_bound": "A2", "dw": "A3", "sampled_data": "A4",
           "initial_state": "A5", "parameter_ranges": "A6"}
_TITLES = {
    "plant_box": "plant box |θ| ≤ θ̄, |θ'| ≤ θ̄'",
    "w_bound": "lumped disturbance |w_d| ≤ w̄d",
    "dw": "disturbance rate |Δd| ≤ Δ̄d",
    "sampled_data": "sampled-data residual |η1| ≤ η̄1",
    "initial_state": "initial state inside the MPC's feasible set",
    "parameter_ranges": "true plant parameters inside their declared ranges",
}
_USED_BY = {
    "plant_box": "w̄d (§12), Δ̄d (§13), η̄1 (§14)",
    "w_bound": "input rows through ŝ3 (§6), terminal set (§7)",
    "dw": "tightening (§6), terminal set (§7), bound (§8)",
    "sampled_data": "tightening, terminal set and bound in sampled-plant scope (§14)",
    "initial_state": "recursive feasibility (Lemma 1, §7)",
    "parameter_ranges": "w̄d, Δ̄d, η̄1 (§12–§14)",
}
_KEYS = {"plant_box": "constraints.ref_max", "w_bound": "constraints.w_max",
         "dw": "constraints.dw_max", "sampled_data": "certificate.scope",
         "initial_state": "scenario", "parameter_ranges": "plant.range"}


@dataclass(frozen=True)
class Observation:
    """The largest value a simulation saw, and where (scenario, controller run, step)."""

    value: float
    scenario: str
    step: int | None = None

    def where(self) -> str:
        """``scenario 'step-8deg', step 93`` (step omitted when unknown)."""
        s = f"scenario {self.scenario!r}"
        return s if self.step is None else f"{s}, step {self.step}"

    def to_dict(self) -> dict:
        return {"value": float(self.value), "scenario": self.scenario, "step": self.step}


@dataclass(frozen=True)
class Assumption:
    """One line of the assumption ledger (docs/derivation.md §11).

    Attributes
    ----------
    name : str
        The check's name without ``assume.`` (``"dw"``), as ``[certificate] neglect`` lists it.
    label, title, used_by : str
        "A3", what is assumed, what uses it.
    status : {"proved", "given", "neglected", "out_of_scope"}
    value : float or None
        The value the certificate uses (None when neglected or not a number).
    derived : float or None
        The value derived from the design where one exists.
    unit : str
    observed : Observation or None
        The largest value seen in simulation (filled by :func:`assumption_checks`).
    note : str
        How the status was reached.
    accepted : bool
        A neglected assumption listed under ``[certificate] neglect``.
    """

    name: str
    label: str
    title: str
    used_by: str
    status: AssumptionStatus
    value: float | None
    derived: float | None
    unit: str
    note: str
    observed: Observation | None = None
    accepted: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def check_id(self) -> str:
        return f"assume.{self.name}"

    def to_dict(self) -> dict:
        """One entry of the JSON ``"assumptions"`` array."""
        return {
            "name": self.name, "check": self.check_id, "label": self.label, "title": self.title,
            "status": self.status, "value": self.value, "derived": self.derived,
            "unit": self.unit, "used_by": self.used_by, "note": self.note,
            "accepted": self.accepted,
            "observed": None if self.observed is None else self.observed.to_dict(),
            "extra": jsonable(self.extra),
        }


@dataclass(frozen=True)
class AssumptionAnalysis:
    """The numbers behind the ledger (docs/derivation.md §11–§14), before any simulation.

    Attributes
    ----------
    nominal : dict
        The controller's b0, b1, kw, g/l̃ (floats).
    box : dict of str to (lo, hi)
        Outward-rounded ranges of b0, b1, kw, g/l̃ over ``design.plant_range``.
    envelope : PlantBox or None
        θ̄, θ̄' from ``constraints.ref_max`` (None without it).
    theta_max, omega_max : float
        The plant box the bounds use: the envelope's θ̄, θ̄' when a reference envelope is
        declared and ``plant_box`` is not given, else s̄1, s̄2.
    w_derived : BoundTerms or None
        w̄ of §12 over the box (None when θ̄ > π/2).
    dd_derived : BoundTerms
        Δ̄d of §13 with Δū = ``constraints.du_max`` or 2ū.
    dd_used : float or None
        Δ̄d entering the sets: ``dw_max``, else the derived value when ``du_max`` is given,
        else None (neglected).
    eta1 : BoundTerms or None
        η̄1 of §14 (None when θ̄ > π/2).
    eta1_ratio : ndarray or None
        Grouped infinite-horizon support of η1 on each sound row divided by its bound.
    """

    nominal: dict[str, float]
    box: dict[str, tuple[float, float]]
    envelope: PlantBox | None
    theta_max: float
    omega_max: float
    w_derived: BoundTerms | None
    dd_derived: BoundTerms | None
    dd_used: float | None
    eta1: BoundTerms | None
    eta1_ratio: np.ndarray | None
    row_names: tuple[str, ...]


def analyse_assumptions(design: Design, model: Model, *, eta1_ratios: bool = True,
                        disturbances: DisturbanceModel | None = None) -> AssumptionAnalysis:
    """The bounds of docs/derivation.md §11–§14 for one design.

    Parameters
    ----------
    design : Design
    model : Model
        :func:`pamcert.model.build_model` of ``design`` (A_ζ, F_e).
    eta1_ratios : bool
        Compute the η1 support over an infinite horizon (the sampled-plant answer).
    disturbances : DisturbanceModel, optional
        :func:`pamcert.certificate.disturbances.disturbance_model` of ``design``: the Δ̄d and
        η̄1 the sets use (computed here when not given).
    """
    from pamcert.certificate.support import (
        eta1_directions,
        filtered_support_infinite,
        zeta_directions,
    )

    c = design.constraints
    dm = disturbance_model(design, model) if disturbances is None else disturbances
    nom = nominal_parameters(design)
    ctrl = nominal_coefficients(nom)
    box = plant_coefficient_ranges(nom, design.plant_range or None)
    env = (None if c.ref_max is None
           else envelope_box(c.ref_max, c.r_max, c.eps_max, (c.s1_max, c.s2_max)))
    th, om = plant_box_used(design)
    ok = th <= math.pi / 2
    w = lumped_disturbance_bound(box, ctrl, th, c.u_max) if ok else None
    dd = (disturbance_rate_bound(box, ctrl, th, om, c.u_max, design.T, du_max=c.du_max)
          if ok else None)
    eta = dm.eta1
    eps1 = float(c.eps_max[0])
    bounds = np.array([*c.r_max, *c.eps_max, eps1, eps1, eps1], dtype=float)
    ratio = None
    if eta1_ratios and eta is not None and model.spectral_radius < 1:
        E = zeta_directions(model.lifted.Fe, eta1_directions(design.T))
        try:
            sup = filtered_support_infinite(model.loop.A, np.eye(8), E, eta.total)
            ratio = np.asarray(sup.upper) / bounds
        except ValueError:
            ratio = None
    return AssumptionAnalysis(
        nominal=ctrl, box=box, envelope=env, theta_max=th, omega_max=om, w_derived=w,
        dd_derived=dd, dd_used=dm.dd_max, eta1=eta, eta1_ratio=ratio,
        row_names=("r1", "r2", "eps1", "eps2", "eps3", "eps1(i-1)", "eps1(i-2)", "eps1(i-3)"))


def _deg(x: float) -> str:
    return f"{math.degrees(x):.4g}"


def _assumption(name: str, status: AssumptionStatus, value: float | None,
                derived: float | None, unit: str, note: str, **extra: Any) -> Assumption:
    return Assumption(name=name, label=_LABELS[name], title=_TITLES[name],
                      used_by=_USED_BY[name], status=status, value=value, derived=derived,
                      unit=unit, note=note, extra=extra)


def _plant_box_assumption(design: Design, a: AssumptionAnalysis) -> Assumption:
    """A1: the plant stays in the box the bounds use (proved from the envelope, or given)."""
    c = design.constraints
    crt = design.certificate
    env = a.envelope
    if "plant_box" in crt.given or env is None:
        why = ('marked given ([certificate] given = ["plant_box"])' if env is not None
               else "no reference envelope constraints.ref_max")
        return _assumption(
            "plant_box", "given", c.s1_max, None if env is None else env.theta_max, "rad",
            f"{why}: the bounds use s̄1 = {_deg(c.s1_max)}°, s̄2 = {_deg(c.s2_max)}°/s as the "
            f"plant box; the simulation checks |θ|, |θ'| against them",
            theta_max=c.s1_max, omega_max=c.s2_max)
    else:
        if env.proved:
            note = (f"θ̄ = v̄1 + r̄1 + hε1 = {_deg(env.theta_max)}° ≤ s̄1 = {_deg(c.s1_max)}° and "
                    f"θ̄' = v̄2 + r̄2 + hε2 = {_deg(env.omega_max)}°/s ≤ s̄2 = "
                    f"{_deg(c.s2_max)}°/s (θ = v1 − r1 + ε1, θ' = v2 − r2 + ε2 exactly)")
        else:
            halves = []
            if not env.angle_proved:
                halves.append(f"θ̄ = {_deg(env.theta_max)}° > s̄1 = {_deg(c.s1_max)}°")
            if not env.rate_proved:
                halves.append(f"θ̄' = {_deg(env.omega_max)}°/s > s̄2 = {_deg(c.s2_max)}°/s")
            note = (f"the certified rows and the reference envelope give θ̄ = "
                    f"{_deg(env.theta_max)}°, θ̄' = {_deg(env.omega_max)}°/s; "
                    f"{' and '.join(halves)}, so every bound that needs the plant box "
                    f"(w̄d, Δ̄d, η̄1) uses θ̄, θ̄' instead of s̄1, s̄2")
        return _assumption("plant_box", "proved", env.theta_max, env.theta_max, "rad", note,
                           theta_max=env.theta_max, omega_max=env.omega_max,
                           angle_within_s1=env.angle_proved,
                           rate_within_s2=env.rate_proved)


def _w_bound_assumption(design: Design, model: Model, a: AssumptionAnalysis) -> Assumption:
    """A2: the bound w̄d on the lumped disturbance (with a witness when given)."""
    c = design.constraints
    w = a.w_derived
    wd = None if w is None else w.total
    box_text = ("the nominal plant" if not design.plant_range
                else "the plant box " + ", ".join(f"{k} ∈ [{lo:g}, {hi:g}]"
                                                 for k, (lo, hi) in design.plant_range.items()))
    if wd is None:
        entry = _assumption(
            "w_bound", "given", model.w_max, None, "rad/s^2",
            f"θ̄ = {_deg(a.theta_max)}° > 90°: no bound derived; w̄d = {model.w_max:.6g} is "
            f"taken as given")
    elif c.w_max is None:
        if model.w_max >= wd:
            entry = _assumption(
                "w_bound", "proved", model.w_max, wd, "rad/s^2",
                f"w̄d = {model.w_max:.6g} from the model; the bound over {box_text} with "
                f"θ̄ = {_deg(a.theta_max)}° is {wd:.6g} (rigorous interval arithmetic)",
                terms=w.terms)
        else:
            entry = _assumption(
                "w_bound", "given", model.w_max, wd, "rad/s^2",
                f"the certificate uses w̄d = {model.w_max:.6g} (the nominal model at s̄1), "
                f"below the bound {wd:.6g} over {box_text} with θ̄ = {_deg(a.theta_max)}°; "
                f"write constraints.w_max = {wd:.6g} to cover it", terms=w.terms)
    elif c.w_max >= wd:
        entry = _assumption(
            "w_bound", "proved", float(c.w_max), wd, "rad/s^2",
            f"given w̄d = {c.w_max:.6g} ≥ the derived bound {wd:.6g} over {box_text} with "
            f"θ̄ = {_deg(a.theta_max)}°", terms=w.terms)
    else:
        entry = _assumption(
            "w_bound", "given", float(c.w_max), wd, "rad/s^2",
            f"given w̄d = {c.w_max:.6g} is below the derived bound {wd:.6g} over {box_text} "
            f"with θ̄ = {_deg(a.theta_max)}°", terms=w.terms)
    if entry.status == "given" and wd is not None:
        # the derived bound is an upper bound: only a point of the box decides (a witness)
        wit = lumped_disturbance_witness(nominal_parameters(design), design.plant_range or None,
                                         a.theta_max, c.u_max)
        entry = dataclasses.replace(entry, extra={**entry.extra, "witness": wit.to_dict()})
    return entry


def _dw_assumption(design: Design, a: AssumptionAnalysis) -> Assumption:
    """A3: the bound Δ̄d on the disturbance's rate (docs/derivation.md §13)."""
    c = design.constraints
    dd = a.dd_derived
    ddv = None if dd is None else dd.total
    du_text = (f"Δū = {c.du_max:g}" if c.du_max is not None
               else f"Δū = 2ū = {2 * c.u_max:g} (no input-rate bound)")
    derived_text = ("" if ddv is None else
                    f"; the a-priori bound of §13 with {du_text}, θ̄ = {_deg(a.theta_max)}°, "
                    f"θ̄' = {_deg(a.omega_max)}°/s is {ddv:.6g} rad/s^3")
    if c.dw_max is not None:
        extra_dw: dict[str, Any] = {}
        if c.du_max is not None and ddv is not None and c.dw_max < ddv:
            # an input-rate bound makes the admissible input steps known: a witness decides
            wit_dd = disturbance_rate_witness(nominal_parameters(design),
                                              design.plant_range or None, a.theta_max,
                                              a.omega_max, c.u_max, design.T, c.du_max)
            if wit_dd is not None:
                extra_dw["witness"] = wit_dd.to_dict()
        return _assumption(
            "dw", "proved" if ddv is not None and c.dw_max >= ddv else "given",
            float(c.dw_max), ddv, "rad/s^3",
            f"dw_max = {c.dw_max:.6g} rad/s^3 enters the tightening, the terminal set and σ "
            f"through F_e J, one step at a time (§13)"
            + derived_text, terms=None if dd is None else dd.terms, **extra_dw)
    elif c.du_max is not None and a.dd_used is not None:
        return _assumption(
            "dw", "given", a.dd_used, ddv, "rad/s^3",
            f"Δ̄d = {a.dd_used:.6g} rad/s^3 derived from the input-rate bound du_max = "
            f"{c.du_max:g}, which the MPC does not enforce: the input rate is a given "
            f"assumption and the simulation checks |Δu| and |Δd|" + derived_text,
            terms=dd.terms if dd is not None else None, du_max=c.du_max)
    else:
        return _assumption(
            "dw", "neglected", None, ddv, "rad/s^3",
            "Δd = 0 as in the paper (deviation D2): neither constraints.dw_max nor "
            "constraints.du_max is given" + derived_text,
            terms=None if dd is None else dd.terms)


def _sampled_data_assumption(design: Design, a: AssumptionAnalysis) -> Assumption:
    """A4: the sampled-data residual η1 of the s1 row (docs/derivation.md §14)."""
    c = design.constraints
    crt = design.certificate
    eta = a.eta1
    etav = None if eta is None else eta.total
    ratio_text = ""
    if a.eta1_ratio is not None:
        r = a.eta1_ratio
        k = int(np.argmax(r))
        order = np.argsort(-r)[:2]
        ratio_text = ("; sampled-plant scope: " + ", ".join(
            f"{a.row_names[i]} row needs {r[i]:.2g}× its bound" for i in order)
            + f" at T = {design.T * 1e3:g} ms (grouped support, infinite horizon)")
        if r[k] < 1:
            ratio_text += " — every row fits"
    eta_text = ("" if etav is None else
                f"η̄1 = (T/2) θ̈̄ = {etav:.4g} rad/s (θ̈̄ = {eta.extra['theta_ddot_max']:.4g})")
    extra = {} if a.eta1_ratio is None else {
        "ratio": dict(zip(a.row_names, a.eta1_ratio.tolist(), strict=True))}
    if crt.scope == "design-model":
        return _assumption(
            "sampled_data", "out_of_scope", 0.0, etav, "rad/s",
            "design-model scope: the statement is about the Euler model (3), whose s1 row has "
            "no residual (η1 = 0)" + ("" if not eta_text else "; " + eta_text) + ratio_text,
            **extra)
    else:
        if etav is None:
            return _assumption(
                "sampled_data", "neglected", None, None, "rad/s",
                "sampled-plant scope, but θ̄ > 90° leaves η1 without a bound", **extra)
        else:
            if c.w_max is not None:  # θ̈̄ used the given w̄d: a witness checks it
                wit_eta = sampled_residual_witness(nominal_parameters(design),
                                                   design.plant_range or None, a.theta_max,
                                                   a.omega_max, c.u_max, design.T)
                if wit_eta is not None:
                    extra = {**extra, "witness": wit_eta.to_dict()}
            # with a given w̄d, θ̈̄ uses it in place of the plant's own terms (kw, gravity, d,
            # f): η̄1 is implied by the box only if that is not below their derived bound
            eta_box = (etav if c.w_max is None else
                       sampled_residual_bound(a.box, a.theta_max, c.u_max, design.T).total)
            if etav >= eta_box:
                return _assumption(
                    "sampled_data", "proved", etav, etav, "rad/s",
                    "sampled-plant scope: " + eta_text + " over the plant box enters the "
                    "tightening, the terminal set and σ through F_e J_η (§14)" + ratio_text,
                    **extra)
            else:
                return _assumption(
                    "sampled_data", "given", etav, eta_box, "rad/s",
                    "sampled-plant scope: " + eta_text + " enters the tightening, the terminal "
                    f"set and σ through F_e J_η (§14), but it uses the given w̄d = "
                    f"{c.w_max:.6g}, below the plant's own kw, gravity terms over the plant box: "
                    f"their bound gives η̄1 = {eta_box:.4g} rad/s; raise constraints.w_max"
                    + ratio_text, **extra)


def _initial_state_assumption() -> Assumption:
    """A5: every use of the design starts where Prob 1 is feasible."""
    return _assumption(
        "initial_state", "given", None, None, "",
        "Lemma 1 is a statement for initial states at which Prob 1 is feasible; each use of "
        "the design must start there (the simulation checks step 0 of every scenario)")


def _parameter_ranges_assumption(design: Design, a: AssumptionAnalysis) -> Assumption:
    """A6: the true plant's parameters lie in [plant.range] (nominal without one)."""
    if design.plant_range:
        rng = ", ".join(f"{k} ∈ [{lo:g}, {hi:g}]" for k, (lo, hi) in design.plant_range.items())
        note = (f"the true plant has {rng} (SI; the designer's claim), the other parameters "
                f"nominal; the controller keeps the nominal b0 = {a.nominal['b0']:.6g}, "
                f"b1 = {a.nominal['b1']:.6g}")
    else:
        note = ("no [plant.range]: the true plant is assumed to have exactly the nominal "
                "parameters")
    return _assumption("parameter_ranges", "given", None, None, "", note,
                       ranges={k: list(v) for k, v in design.plant_range.items()},
                       coefficient_box={k: list(v) for k, v in a.box.items()})


def assumption_ledger(design: Design, model: Model,
                      analysis: AssumptionAnalysis | None = None) -> tuple[Assumption, ...]:
    """The ledger A1–A6 before simulation: status, value used, derived value, reason.

    Rules (docs/derivation.md §11): *proved* when implied by the design and the certified
    rows; *given* when the number is the design file's and the certificate cannot derive it
    (or it is smaller than the derived one); *neglected* when treated as zero.
    """
    a = analyse_assumptions(design, model) if analysis is None else analysis
    crt = design.certificate
    out = [_plant_box_assumption(design, a), _w_bound_assumption(design, model, a),
           _dw_assumption(design, a), _sampled_data_assumption(design, a),
           _initial_state_assumption(), _parameter_ranges_assumption(design, a)]
    neglect = set(crt.neglect)
    return tuple(dataclasses.replace(x, accepted=x.status == "neglected" and x.name in neglect)
                 for x in out)


# ----------------------------------------------------------------------------------------------
# Simulation evidence and the checks
# ----------------------------------------------------------------------------------------------

def _speaks_for(design: Design, scenario: Any) -> bool:
    f = getattr(scenario, "formulation", None)
    i = getattr(scenario, "initial_state", None)
    return (f is None or f == design.mpc.formulation) and (
        i is None or i == design.mpc.initial_state)


def _largest(simulation: Any, design: Design, field_name: str, metric: str
             ) -> Observation | None:
    """Largest |field| over the rh-eso-mpc runs of scenarios that speak for the design."""
    if simulation is None:
        return None
    scen = {s.name: s for s in simulation.scenarios}
    best: Observation | None = None
    for run in simulation.runs:
        if run.controller != "rh-eso-mpc" or not _speaks_for(design, scen.get(run.scenario)):
            continue
        arr = getattr(run, field_name, None) if field_name else None
        if arr is not None:
            x = np.abs(np.asarray(arr, dtype=float))
            x = np.where(np.isfinite(x), x, -np.inf)
            if x.size and np.isfinite(x.max()):
                k = int(np.argmax(x))
                cand = Observation(float(x[k]), run.scenario, k)
            else:
                continue
        else:
            v = getattr(run.metrics, metric, None)
            if v is None:
                continue
            cand = Observation(float(v), run.scenario)
        if best is None or cand.value > best.value:
            best = cand
    mc = getattr(simulation, "monte_carlo", None)
    if mc:
        w = mc.get("worst", {}).get(metric)
        if w is not None and (best is None or w["value"] > best.value):
            best = Observation(float(w["value"]),
                               f"{mc.get('scenario')} (Monte Carlo run {w['run']}, seed "
                               f"{w['seed']})")
    return best


def _input_rate(simulation: Any, design: Design) -> Observation | None:
    if simulation is None:
        return None
    best = None
    scen = {s.name: s for s in simulation.scenarios}
    for run in simulation.runs:
        if run.controller != "rh-eso-mpc" or run.u_applied is None \
                or not _speaks_for(design, scen.get(run.scenario)):
            continue
        du = np.abs(np.diff(np.asarray(run.u_applied, dtype=float)))
        du = du[np.isfinite(du)]
        if du.size:
            k = int(np.argmax(du))
            if best is None or du[k] > best.value:
                best = Observation(float(du[k]), run.scenario, k)
    return best


def _sampled_residual(simulation: Any, design: Design) -> Observation | None:
    """Largest |η1(i)| = |(θ(i+1) − θ(i))/T − θ'(i)| over the runs on a continuous plant (§14)."""
    if simulation is None:
        return None
    best = None
    scen = {s.name: s for s in simulation.scenarios}
    for run in simulation.runs:
        sc = scen.get(run.scenario)
        if run.controller != "rh-eso-mpc" or run.theta is None or run.omega is None \
                or getattr(sc, "plant", "design") == "design" or not _speaks_for(design, sc):
            continue
        th = np.asarray(run.theta, dtype=float)
        om = np.asarray(run.omega, dtype=float)
        eta = np.abs((th[1:] - th[:-1]) / design.T - om[:-1])
        eta = np.where(np.isfinite(eta), eta, -np.inf)
        if eta.size and np.isfinite(eta.max()):
            k = int(np.argmax(eta))
            if best is None or eta[k] > best.value:
                best = Observation(float(eta[k]), run.scenario, k)
    return best


def _step0_infeasible(simulation: Any, design: Design) -> list[str]:
    if simulation is None:
        return []
    bad = []
    scen = {s.name: s for s in simulation.scenarios}
    for run in simulation.runs:
        if run.controller != "rh-eso-mpc" or run.qp_status is None \
                or not _speaks_for(design, scen.get(run.scenario)) or not len(run.qp_status):
            continue
        if str(run.qp_status[0]) not in ("solved", "inaccurate"):
            bad.append(f"{run.scenario} ({run.qp_status[0]})")
    return bad


@dataclass
class _Evidence:
    """What the simulation says about one assumption (see :func:`assumption_checks`)."""

    obs: Observation | None = None
    margin: float | None = None
    text: str = ""
    exceeded: list[str] = field(default_factory=list)
    keys: list[str] = field(default_factory=list)  # the design-file key of each exceeded one

    def hit(self, text: str, key: str) -> None:
        """Record that the simulation exceeded the assumption (``key``: what to change)."""
        self.exceeded.append(text)
        self.keys.append(key)


def _plant_box_evidence(a: Assumption, design: Design, simulation: Any, ev: _Evidence) -> None:
    """A1: simulated |θ|, |θ'| against θ̄, θ̄' and the TD outputs against ref_max."""
    c = design.constraints
    th = float(a.extra.get("theta_max", c.s1_max))
    om = float(a.extra.get("omega_max", c.s2_max))
    o_th = _largest(simulation, design, "theta", "max_abs_theta")
    o_om = _largest(simulation, design, "omega", "max_abs_omega")
    ev.obs = o_th
    parts = []
    if o_th is not None:
        parts.append(f"|θ| ≤ {_deg(o_th.value)}° ({o_th.where()})")
        ev.margin = (th - o_th.value) / th
        if o_th.value > th:
            ev.hit(f"|θ| = {_deg(o_th.value)}° > θ̄ = {_deg(th)}°",
                   "constraints.ref_max" if a.status == "proved" else "constraints.s1_max")
    if o_om is not None:
        parts.append(f"|θ'| ≤ {_deg(o_om.value)}°/s ({o_om.where()})")
        m2 = (om - o_om.value) / om
        ev.margin = m2 if ev.margin is None else min(ev.margin, m2)
        if o_om.value > om:
            ev.hit(f"|θ'| = {_deg(o_om.value)}°/s > θ̄' = {_deg(om)}°/s",
                   "constraints.ref_max" if a.status == "proved" else "constraints.s2_max")
    if c.ref_max is not None:
        o_v1 = _largest(simulation, design, "v1", "")
        o_v2 = _largest(simulation, design, "v2", "")
        for o, lim, what, u in ((o_v1, c.ref_max[0], "|v1|", "°"),
                                (o_v2, c.ref_max[1], "|v2|", "°/s")):
            if o is not None:
                parts.append(f"{what} ≤ {_deg(o.value)}{u} ({o.where()})")
                if o.value > lim * (1 + 1e-9):
                    ev.hit(f"the TD output {what} = {_deg(o.value)}{u} exceeds "
                           f"constraints.ref_max = {_deg(lim)}{u} ({o.where()})",
                           "constraints.ref_max")
    ev.text = "; simulated " + ", ".join(parts) if parts else ""


def _w_bound_evidence(a: Assumption, design: Design, simulation: Any, ev: _Evidence) -> None:
    """A2: the simulated lumped disturbance |w_d| against w̄d."""
    ev.obs = obs = _largest(simulation, design, "w_d", "max_abs_w_d")
    if obs is not None and a.value:
        ev.text = f"; simulated |w_d| ≤ {obs.value:.4g} ({obs.where()})"
        ev.margin = (a.value - obs.value) / a.value
        if obs.value > a.value:
            ev.hit(f"|w_d| = {obs.value:.4g} > w̄d = {a.value:.4g}", "constraints.w_max")


def _dw_evidence(a: Assumption, design: Design, simulation: Any, ev: _Evidence) -> None:
    """A3: the simulated |Δd| against Δ̄d, and |Δu| against du_max when Δ̄d comes from it."""
    c = design.constraints
    ev.obs = obs = _largest(simulation, design, "dd", "max_abs_dd")
    if obs is not None:
        ev.text = f"; simulated |Δd| ≤ {obs.value:.4g} rad/s^3 ({obs.where()})"
        if a.value:
            ev.margin = (a.value - obs.value) / a.value
            if obs.value > a.value:
                ev.hit(f"|Δd| = {obs.value:.4g} > Δ̄d = {a.value:.4g} rad/s^3",
                       "constraints.dw_max" if c.dw_max is not None
                       else "constraints.du_max")
    if c.du_max is not None and c.dw_max is None:
        o_du = _input_rate(simulation, design)
        if o_du is not None:
            ev.text += f"; |Δu| ≤ {o_du.value:.4g} ({o_du.where()})"
            if o_du.value > c.du_max:
                ev.hit(f"|Δu| = {o_du.value:.4g} > du_max = {c.du_max:g}",
                       "constraints.du_max")


def _sampled_data_evidence(a: Assumption, design: Design, simulation: Any,
                           ev: _Evidence) -> None:
    """A4: the simulated sampled-data residual |η1| against the η̄1 the sets use."""
    ev.obs = obs = _sampled_residual(simulation, design)
    if obs is not None:
        ev.text = f"; simulated |η1| ≤ {obs.value:.4g} rad/s ({obs.where()})"
        # the value the sets use: the derived one when proved, the given-based one
        limit = a.value if a.status == "given" else a.derived
        if limit:
            ev.margin = (limit - obs.value) / limit
            if obs.value > limit and a.status in ("proved", "given"):
                ev.hit(f"|η1| = {obs.value:.4g} > η̄1 = {limit:.4g}", "certificate.scope")


def _initial_state_evidence(a: Assumption, design: Design, simulation: Any,
                            ev: _Evidence) -> None:
    """A5: Prob 1 feasible at step 0 of every simulated scenario."""
    bad = _step0_infeasible(simulation, design)
    if bad:
        ev.hit("Prob 1 is not feasible at step 0 of " + ", ".join(bad), "scenario")
    elif simulation is not None:
        ev.text = "; Prob 1 was feasible at step 0 of every scenario simulated"


def _parameter_ranges_evidence(a: Assumption, design: Design, simulation: Any,
                               ev: _Evidence) -> None:
    """A6: the worst Monte Carlo plant, when there is a simulation."""
    if simulation is None:
        return
    mc = getattr(simulation, "monte_carlo", None) or {}
    worst = mc.get("worst_plant")
    if worst:
        ev.text = (f"; worst Monte Carlo plant {worst.get('parameters')} "
                   f"(run {worst.get('run')}, {worst.get('metric')} = "
                   f"{worst.get('value'):.4g})")


_EVIDENCE = {"plant_box": _plant_box_evidence, "w_bound": _w_bound_evidence,
             "dw": _dw_evidence, "sampled_data": _sampled_data_evidence,
             "initial_state": _initial_state_evidence,
             "parameter_ranges": _parameter_ranges_evidence}


def _status_and_message(a: Assumption, msg: str, ev: _Evidence, simulated: bool
                        ) -> tuple[str, str]:
    """The check's status by the ledger rules of :func:`assumption_checks`, and its message."""
    exceeded = ev.exceeded
    if a.status == "proved":
        if exceeded:
            status, msg = "fail", (msg + "; but a simulation contradicts it: "
                                   + "; ".join(exceeded) + " (a modelling error: the "
                                   "certificate's premises do not hold in that scenario)")
        else:
            status = "pass"
    elif a.status == "given":
        if exceeded:
            status = "fail"
            msg += "; exceeded in simulation: " + "; ".join(exceeded) + ". " + (
                "Start each scenario where Prob 1 is feasible (its initial state, "
                "mpc.initial_state), or make Prob 1 feasible there (the terminal.* and "
                "sets.* checks say what is empty)" if a.name == "initial_state" else
                f"Raise or derive the value ({ev.keys[0]}) or change the scenario")
        else:
            status = "warn"
            if not simulated:
                msg += " (not simulated: no evidence)"
    elif a.status == "out_of_scope":
        status = "warn"
    else:  # neglected
        if a.accepted:
            status = "warn"
            msg += f' (accepted: [certificate] neglect lists "{a.name}")'
        else:
            status = "fail"
            msg += (f'. Give a bound ({_KEYS[a.name]}) or accept the neglect explicitly '
                    f'with [certificate] neglect = ["{a.name}"]')
    return status, msg


def assumption_checks(design: Design, ledger: tuple[Assumption, ...],
                      simulation: Any = None) -> tuple[tuple[Assumption, ...], list[Check]]:
    """The ``assume.*`` checks, with the simulation evidence when there is a simulation.

    Rules (docs/derivation.md §11): *proved* passes; *given* warns with the simulation evidence
    and fails when a simulation exceeds it; *neglected* fails unless ``[certificate] neglect``
    lists it (then it warns); *out_of_scope* warns. Margins: (value used − simulated max) /
    value used where both exist, else None.
    """
    out_ledger: list[Assumption] = []
    checks: list[Check] = []
    simulated = simulation is not None
    for a in ledger:
        ev = _Evidence()
        gather = _EVIDENCE.get(a.name)
        if gather is not None:
            gather(a, design, simulation, ev)
        margin = ev.margin
        a = dataclasses.replace(a, observed=ev.obs)
        out_ledger.append(a)
        msg = f"{a.label} {a.title}: {a.status.replace('_', ' ')} — {a.note}{ev.text}"
        refuted = _refuting_witness(a, design)
        if refuted is not None:
            text, key = refuted
            margin = _witness_margin(a)
            status = "fail"
            msg += "; refuted by the design itself: " + text
            checks.append(Check(a.check_id, status, finite_or_none(margin), msg, key=key))
            continue
        status, msg = _status_and_message(a, msg, ev, simulated)
        key = ev.keys[0] if status == "fail" and ev.keys else _KEYS[a.name]
        checks.append(Check(a.check_id, status, finite_or_none(margin), msg, key=key))
    return tuple(out_ledger), checks


#: assumption -> (the quantity, the value it is compared with, the key to change, the
#: witness's error margin)
_WITNESSED = {
    "w_bound": ("|w_d|", "w̄d", "constraints.w_max", None),
    "dw": ("|Δd|", "Δ̄d", "constraints.dw_max", INTEGRATED_REL),
    "sampled_data": ("|η1|", "η̄1", "constraints.w_max", INTEGRATED_REL),
}


def _refuting_witness(a: Assumption, design: Design) -> tuple[str, str] | None:
    """(message, key) when the ledger's witness exceeds the value the certificate uses."""
    wit = a.extra.get("witness")
    if not wit or a.value is None or a.name not in _WITNESSED:
        return None
    what, sym, key, rel = _WITNESSED[a.name]
    value = float(wit["value"])
    if not (exceeds(value, a.value) if rel is None else exceeds(value, a.value, rel)):
        return None
    unit = f" {a.unit}" if a.unit else ""
    if a.name == "w_bound":
        where = "a point of the plant box: |θ| ≤ θ̄, |u| ≤ ū"
        where += ", parameters in [plant.range]" if design.plant_range else ""
        fix = (f"Raise constraints.w_max to at least {value:.4g}"
               + (" or narrow [plant.range]" if design.plant_range else ""))
        if design.constraints.w_max is None:
            fix = f"Write constraints.w_max = {a.derived:.6g} (the derived bound)"
    elif a.name == "dw":
        where = (f"two periods of the true plant from the plant box, input step |Δu| ≤ "
                 f"du_max = {design.constraints.du_max:g}")
        fix = f"Raise constraints.dw_max to at least {value:.4g} or lower constraints.du_max"
    else:
        where = "one period of the true plant from the plant box; θ̈̄ used the given w̄d"
        fix = "Raise constraints.w_max (θ̈̄ uses it) or remove it to use the derived bound"
    return (f"at {wit['where']} ({where}): {what} = {value:.4g} > {sym} = {a.value:.4g}{unit}. "
            f"{fix}", key)


def _witness_margin(a: Assumption) -> float | None:
    """(value used − witnessed value) / value used, negative for a refuting witness."""
    wit = a.extra.get("witness")
    if not wit or not a.value:
        return None
    return (a.value - float(wit["value"])) / a.value
