"""Falsification: search the certified envelope for a scenario that breaks a check.

The search space is what the certificate claims to cover, and nothing more:

* references whose TD output (v1, v2) stays inside ``constraints.ref_max``: one step, a
  staircase of ``[falsify] steps`` levels (the ``steps`` reference kind) or a sine (amplitude,
  frequency, phase, offset), chosen by ``[falsify] references``;
* initial plant states from ``[falsify] initial_s`` with the observer and the TD started on
  the plant, so that the MPC's initial state ζ̂(0) is 0, inside its feasible set (A5; a
  run whose step-0 QP is not solved is not counted);
* the plant (``[falsify] plants``) and model 37's d, f scaled within
  ``[falsify] disturbance_scale``.

A point of the search is a vector x ∈ [0, 1]^n (:class:`SearchSpace`); :func:`decode` maps it
to a scenario. The envelope is kept by construction: the reference's levels are scaled by the
largest α ∈ [0, 1] whose TD output stays inside ``ref_max`` (bisection on the TD alone, the
same TD and steps as the simulation, :func:`td_envelope`); a point for which even α = 0 (the
TD settling from the initial state to 0) leaves the envelope is not simulated.

The objective is the smallest normalised margin over the targeted checks
(:func:`target_margins`): the simulation checks ``sim.*`` that can fail (margins as in
:mod:`pamcert.simulation.checks`) and the simulated quantity of every given (or proved)
assumption, (bound − max)/bound: |Δd| against Δ̄d (and |Δu| against Δū when Δ̄d is derived from
it), |w_d| against w̄d, |θ|, |θ'| against the plant box. A check *fails* exactly when
``pamcert check`` would fail it on the same scenario, so a point with a failing target is a
counterexample (:func:`counterexample_text` writes it as a replayable design).

The optimisers (``cma``, the default, and ``shapes``, ``de``) are in
:mod:`pamcert.sweep.falsify_search`. The baseline is Monte Carlo (uniform x). Each batch
goes through a ``map_points`` callable: in-process (:func:`serial_map`) or the sweep engine's
Dask cluster (:func:`pamcert.sweep.driver.run_points` with :data:`EVALUATE`), which also
persists every evaluated point in the Parquet dataset.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from pamcert.sweep.falsify_search import (
    DEFAULT_METHOD,
    SearchResult,
    population_size,
    search,
    shape_arms,
)

__all__ = [
    "ASSUMPTION_TARGETS",
    "DEFAULT_METHOD",
    "EVALUATE",
    "SIM_TARGETS",
    "Candidate",
    "Outcome",
    "SearchResult",
    "SearchSpace",
    "population_size",
    "counterexample_text",
    "decode",
    "default_targets",
    "evaluate_falsify_point",
    "falsify",
    "make_falsify_base",
    "context_of",
    "seed_context",
    "simulate_candidate",
    "search",
    "serial_map",
    "shape_arms",
    "summarise",
    "target_margins",
    "td_envelope",
]

#: The worker function, by name (the engine imports it in the workers).
EVALUATE = "pamcert.sweep.falsify:evaluate_falsify_point"
#: Simulation checks a search may target (``sim.<kind>``), default first.
SIM_TARGETS = ("sim.feasible", "sim.constraints", "sim.assumptions", "sim.lyapunov",
               "sim.bound", "sim.local_bound", "sim.requirement")
#: Assumption checks whose simulated quantity a search may target.
ASSUMPTION_TARGETS = ("assume.dw", "assume.w_bound", "assume.plant_box")
#: Margin given to a failed check without a margin of its own (e.g. ``sim.feasible``).
FAILED_WITHOUT_MARGIN = -1.0


def _design_error(design: Any, message: str, key: str) -> Exception:
    from pamcert.errors import DesignFileError

    src = design.source
    return DesignFileError(message, path=src.path, key=key, line=src.line_of(key))


# --------------------------------------------------------------------------------------------
# The search space
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """The coordinates of x ∈ [0, 1]^n and what they mean (see the module docstring).

    ``names`` lists the coordinates in order: ``family``, ``plant`` (when there is a choice),
    ``level.k`` (k < steps; ``level.0`` is a step's value), ``gap.k`` (the staircase's
    switching times), ``amplitude``, ``frequency``, ``phase``, ``offset`` (a sine),
    ``theta0``, ``omega0``, ``scale`` (when their range is not a point), ``plant.<name>``
    (a true-plant parameter with a range in ``[plant.range]``).
    """

    names: tuple[str, ...]
    families: tuple[str, ...]
    plants: tuple[str, ...]
    steps: int
    duration: float
    T: float
    ref_max: tuple[float, float]
    frequency: tuple[float, float]
    initial_s: tuple[tuple[float, float], tuple[float, float]]
    disturbance_scale: tuple[float, float]
    plant_range: tuple[tuple[str, float, float], ...] = ()

    @classmethod
    def of(cls, design: Any) -> SearchSpace:
        """The search space of a design (its ``[falsify]`` table and ``ref_max``).

        Raises
        ------
        pamcert.errors.DesignFileError
            The design declares no reference envelope ``constraints.ref_max``.
        """
        c = design.constraints
        if c.ref_max is None:
            raise _design_error(design, "pamcert falsify searches the references the "
                                "certificate claims, inside the reference envelope: declare "
                                "constraints.ref_max = [angle, angular rate]",
                                "constraints.ref_max")
        fs = design.falsify
        names: list[str] = []
        if len(fs.references) > 1:
            names.append("family")
        if len(fs.plants) > 1:
            names.append("plant")
        levels = 1 if fs.references == ("step",) else max(
            1 if "step" in fs.references else 0, fs.steps if "steps" in fs.references else 0)
        names += [f"level.{k}" for k in range(levels)]
        if "steps" in fs.references:
            names += [f"gap.{k}" for k in range(fs.steps)]
        if "sine" in fs.references:
            names += ["amplitude", "frequency", "phase", "offset"]
        for name, (lo, hi) in zip(("theta0", "omega0"), fs.initial_s, strict=True):
            if hi > lo:
                names.append(name)
        if fs.disturbance_scale[1] > fs.disturbance_scale[0]:
            names.append("scale")
        from pamcert.certificate.disturbance_bounds import PARAMETERS

        prange = tuple((k, *design.plant_range[k]) for k in PARAMETERS
                       if k in design.plant_range
                       and design.plant_range[k][1] > design.plant_range[k][0])
        names += [f"plant.{k}" for k, _, _ in prange]
        return cls(names=tuple(names), families=tuple(fs.references), plants=tuple(fs.plants),
                   steps=fs.steps, duration=float(fs.duration), T=float(design.T),
                   ref_max=(float(c.ref_max[0]), float(c.ref_max[1])),
                   frequency=tuple(fs.frequency), initial_s=tuple(fs.initial_s),
                   disturbance_scale=tuple(fs.disturbance_scale), plant_range=prange)

    @property
    def dim(self) -> int:
        return len(self.names)


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One decoded point: a scenario's plant, reference and initial state, inside or not.

    ``alpha`` is the factor the reference's levels were scaled by to keep the TD inside the
    envelope (1: not scaled); ``inside`` is False when even α = 0 leaves it (not simulated);
    ``v_max`` the largest |v1|, |v2| of the TD output; ``params`` the readable parameters.
    """

    plant: str
    reference: Any
    s0: tuple[float, float]
    scale: float
    alpha: float
    inside: bool
    v_max: tuple[float, float]
    params: dict[str, Any]
    true_plant: tuple[tuple[str, float], ...] = ()

    def describe(self) -> str:
        """``step 8.9°`` / ``steps [1.0°, -3.2°] at [0, 4.1] s`` / ``sine 9.1° 0.12 Hz``."""
        r = self.reference
        if r.kind == "step":
            txt = f"step {math.degrees(r.value):.4g}°"
        elif r.kind == "steps":
            txt = ("steps [" + ", ".join(f"{math.degrees(v):.3g}°" for v in r.values)
                   + "] at [" + ", ".join(f"{t:.3g}" for t in r.times) + "] s")
        else:
            txt = (f"sine {math.degrees(r.amplitude):.4g}° at {r.frequency:.4g} Hz, phase "
                   f"{math.degrees(r.phase):.3g}°, offset {math.degrees(r.offset):.3g}°")
        extra = [f"on {self.plant}"]
        if self.s0 != (0.0, 0.0):
            extra.append(f"from θ(0) = {math.degrees(self.s0[0]):.3g}°, θ'(0) = "
                         f"{math.degrees(self.s0[1]):.3g}°/s")
        if self.scale != 1.0:
            extra.append(f"d, f × {self.scale:.4g}")
        if self.true_plant:
            extra.append("true plant " + ", ".join(f"{k} = {v:.4g}" for k, v in
                                                    self.true_plant))
        return txt + " " + ", ".join(extra)


def _pick(u: float, options: Sequence[str]) -> str:
    return options[min(int(u * len(options)), len(options) - 1)]


def _scaled(ref: Any, alpha: float) -> Any:
    from pamcert.design.types import Reference

    if ref.kind == "step":
        return Reference("step", value=alpha * ref.value)
    if ref.kind == "steps":
        return Reference("steps", times=ref.times, values=tuple(alpha * v for v in ref.values))
    return Reference("sine", amplitude=alpha * ref.amplitude, frequency=ref.frequency,
                     phase=ref.phase, offset=alpha * ref.offset)


def td_envelope(design: Any, reference: Any, s0: tuple[float, float], duration: float
                ) -> tuple[float, float]:
    """The largest |v1|, |v2| of the TD over a run: the same TD, start and steps as
    :func:`pamcert.simulation.run.run_scenario` (TD started on θ(0), θ'(0)).

    Examples
    --------
    >>> import pamcert
    >>> from pamcert.design.types import Reference
    >>> d = pamcert.parse_design(pamcert.example_design_text(), name="example.toml")
    >>> v1, v2 = td_envelope(d, Reference("step", value=0.1), (0.0, 0.0), 3.0)
    >>> round(v1, 3), v2 > 0
    (0.1, True)
    """
    from pamcert.simulation.steps import steps_of
    from pamcert.simulation.td import td_step

    T, r_s, h0 = design.T, design.td.r, design.td.h0
    v1, v2 = float(s0[0]), float(s0[1])
    m1 = m2 = 0.0
    for i in range(steps_of(duration, T)):
        m1 = max(m1, abs(v1))
        m2 = max(m2, abs(v2))
        v1, v2, _ = td_step(v1, v2, reference(i * T), r_s, h0, T)
    return m1, m2


def decode(space: SearchSpace, x: Sequence[float], design: Any) -> Candidate:
    """The scenario of point ``x`` (module docstring), with the envelope kept."""
    from pamcert.design.types import Reference
    from pamcert.simulation.steps import steps_of

    u = {name: float(min(max(v, 0.0), 1.0)) for name, v in zip(space.names, x, strict=True)}
    family = _pick(u["family"], space.families) if "family" in u else space.families[0]
    plant = _pick(u["plant"], space.plants) if "plant" in u else space.plants[0]
    a1, _ = space.ref_max
    T, D = space.T, space.duration
    params: dict[str, Any] = {"family": family, "plant": plant}
    if family == "step":
        ref = Reference("step", value=(2 * u["level.0"] - 1) * a1)
    elif family == "steps":
        n = space.steps
        slot = max(steps_of(D, T) // n, 1)  # sample slots: switching k lies in slot k
        times = tuple((k * slot + int(u[f"gap.{k}"] * (slot - 1))) * T for k in range(n))
        ref = Reference("steps", times=times,
                        values=tuple((2 * u[f"level.{k}"] - 1) * a1 for k in range(n)))
    else:
        amp = u["amplitude"] * a1
        flo, fhi = space.frequency
        freq = flo * (fhi / flo) ** u["frequency"] if fhi > flo else flo
        ref = Reference("sine", amplitude=amp, frequency=freq, phase=2 * math.pi * u["phase"],
                        offset=(2 * u["offset"] - 1) * (a1 - amp))
    (tlo, thi), (wlo, whi) = space.initial_s
    s0 = (tlo + (thi - tlo) * u.get("theta0", 0.5), wlo + (whi - wlo) * u.get("omega0", 0.5))
    slo, shi = space.disturbance_scale
    scale = slo + (shi - slo) * u.get("scale", 0.5) if plant != "model1" else 1.0
    true_plant = tuple((k, lo + (hi - lo) * u[f"plant.{k}"]) for k, lo, hi in space.plant_range)
    params.update({f"plant.{k}": v for k, v in true_plant})

    def inside(r: Any) -> tuple[bool, tuple[float, float]]:
        m = td_envelope(design, r, s0, D)
        return m[0] <= space.ref_max[0] and m[1] <= space.ref_max[1], m

    ok, vm = inside(ref)
    alpha = 1.0
    if not ok:
        ok0, vm0 = inside(_scaled(ref, 0.0))
        if not ok0:
            return Candidate(plant, _scaled(ref, 0.0), s0, scale, 0.0, False, vm0, params,
                             true_plant)
        lo, hi, vm = 0.0, 1.0, vm0
        for _ in range(30):  # α to ~1e-9 of the levels: far below what the TD resolves
            mid = 0.5 * (lo + hi)
            ok_mid, vm_mid = inside(_scaled(ref, mid))
            if ok_mid:
                lo, vm = mid, vm_mid
            else:
                hi = mid
        alpha = lo
        ref = _scaled(ref, alpha)
    params.update(_reference_params(ref))
    params.update({"theta0": s0[0], "omega0": s0[1], "scale": scale, "alpha": alpha})
    return Candidate(plant, ref, s0, scale, alpha, True, vm, params, true_plant)


def _reference_params(ref: Any) -> dict[str, Any]:
    if ref.kind == "step":
        return {"value": ref.value}
    if ref.kind == "steps":
        return {"times": list(ref.times), "values": list(ref.values)}
    return {"amplitude": ref.amplitude, "frequency": ref.frequency, "phase": ref.phase,
            "offset": ref.offset}


# --------------------------------------------------------------------------------------------
# Evaluation: one point → one row
# --------------------------------------------------------------------------------------------


def default_targets(design: Any, ledger: Sequence[Any]) -> tuple[str, ...]:
    """The default targets: every simulation check that can fail, and every assumption whose
    simulated quantity the certificate relies on (given or proved, with a value).

    ``sim.requirement`` is left out: it compares θ with the raw reference v0 after the
    settle time, which any reference that still moves after it fails trivially (a
    performance requirement for settled steps, not a claim of the certificate); it can be
    targeted explicitly.
    """
    out = [t for t in SIM_TARGETS if t != "sim.requirement"]
    status = {a.name: a for a in ledger}
    for t in ASSUMPTION_TARGETS:
        a = status.get(t.split(".", 1)[1])
        if a is not None and a.status in ("given", "proved") and a.value:
            out.append(t)
    return tuple(out)


def _assumption_margins(design: Any, ledger: Sequence[Any], run: Any
                        ) -> dict[str, tuple[float, str]]:
    """(margin, what) of each assumption's simulated quantity in one run."""
    m = run.metrics
    c = design.constraints
    by = {a.name: a for a in ledger}
    out: dict[str, tuple[float, str]] = {}
    a = by.get("dw")
    if a is not None and a.value and m.max_abs_dd is not None:
        out["assume.dw"] = ((a.value - m.max_abs_dd) / a.value,
                            f"|Δd| = {m.max_abs_dd:.4g} vs Δ̄d = {a.value:.4g} rad/s^3")
        if c.du_max is not None and c.dw_max is None and run.u_applied is not None:
            du = np.abs(np.diff(np.asarray(run.u_applied, dtype=float)))
            du = du[np.isfinite(du)]
            if du.size:
                mu = (c.du_max - float(du.max())) / c.du_max
                if mu < out["assume.dw"][0]:
                    out["assume.dw"] = (mu, f"|Δu| = {float(du.max()):.4g} vs Δū = "
                                            f"{c.du_max:.4g}")
    a = by.get("w_bound")
    if a is not None and a.value and m.max_abs_w_d is not None:
        out["assume.w_bound"] = ((a.value - m.max_abs_w_d) / a.value,
                                 f"|w_d| = {m.max_abs_w_d:.4g} vs w̄d = {a.value:.4g} rad/s^2")
    a = by.get("plant_box")
    if a is not None and m.max_abs_theta is not None:
        th = float(a.extra.get("theta_max", c.s1_max))
        om = float(a.extra.get("omega_max", c.s2_max))
        cand = [((th - m.max_abs_theta) / th,
                 f"|θ| = {math.degrees(m.max_abs_theta):.4g}° vs θ̄ = {math.degrees(th):.4g}°")]
        if m.max_abs_omega is not None:
            cand.append(((om - m.max_abs_omega) / om,
                         f"|θ'| = {math.degrees(m.max_abs_omega):.4g}°/s vs θ̄' = "
                         f"{math.degrees(om):.4g}°/s"))
        out["assume.plant_box"] = min(cand)
    return out


def target_margins(setup: Any, ledger: Sequence[Any], scenario: Any, run: Any,
                   targets: Sequence[str]) -> dict[str, tuple[float, bool, str]]:
    """(normalised margin, failed, message) of every target that decides on this run.

    A simulation check decides when its status is pass or fail (a warning, skip or
    inconclusive says nothing here); an assumption's quantity fails when it exceeds its
    bound (margin < 0), as ``assume.<name>`` does in ``pamcert check``.
    """
    from pamcert.simulation.checks import scenario_checks

    out: dict[str, tuple[float, bool, str]] = {}
    sim = {c.id.rsplit(".", 1)[1]: c for c in scenario_checks(setup, scenario, run)}
    for t in targets:
        if t.startswith("sim."):
            c = sim.get(t[4:])
            if c is None or c.status not in ("pass", "fail"):
                continue
            margin = c.margin if c.margin is not None and math.isfinite(c.margin) else None
            if c.status == "fail":
                margin = FAILED_WITHOUT_MARGIN if margin is None else min(margin, 0.0)
            elif margin is None:
                margin = math.inf  # passed, without a margin (e.g. sim.feasible)
            out[t] = (float(margin), c.status == "fail", c.message)
    for t, (margin, what) in _assumption_margins(setup.design, ledger, run).items():
        if t in targets:
            out[t] = (float(margin), margin < 0, what)
    return out


def make_falsify_base(design_text: str, path: str, *, targets: Sequence[str],
                      qp_solver: str = "daqp") -> dict[str, Any]:
    """What every chunk carries: the design's text and how to evaluate a point."""
    return {"design_text": design_text, "path": path, "targets": list(targets),
            "qp_solver": qp_solver}


_CACHE: dict[str, Any] = {}


def _context(base: Mapping[str, Any]) -> dict[str, Any]:
    """The certified setup of the base design, built once per process."""
    key = hashlib.sha256((base["design_text"] + "\0" + base["qp_solver"]).encode()).hexdigest()
    ctx = _CACHE.get(key)
    if ctx is None:
        import pamcert

        design = pamcert.parse_design(base["design_text"], name=base["path"])
        result = pamcert.certify(design, simulate=False)
        ctx = context_of(result, qp_solver=base["qp_solver"])
        _CACHE.clear()
        _CACHE[key] = ctx
    return ctx


def context_of(result: Any, *, qp_solver: str = "daqp") -> dict[str, Any]:
    """The evaluation context of a :class:`~pamcert.result.CertificationResult`.

    Raises
    ------
    pamcert.errors.DesignFileError
        No Lyapunov matrix P (the LMI is infeasible): there is no MPC to simulate.
    """
    from pamcert.simulation.local import LocalBoundTest
    from pamcert.simulation.run import SimSetup

    if result.lmi is None or result.lmi.P is None:
        raise _design_error(result.design, "the design has no terminal weight P (the LMI is "
                            "infeasible): there is no MPC to simulate", "gains")
    design = result.design
    setup = SimSetup(design=design, model=result.model, P=np.asarray(result.lmi.P, dtype=float),
                     tightening=result.tightening, terminal=result.terminal,
                     sigma=None if result.bound is None else float(result.bound.sigma),
                     solver=qp_solver, certified=result.verdict == "certified",
                     local=LocalBoundTest.of(result.local_bound))
    return {"design": design, "setup": setup, "mpc": setup.build_mpc(),
            "ledger": tuple(result.assumptions), "space": SearchSpace.of(design)}


def seed_context(base: Mapping[str, Any], ctx: dict[str, Any]) -> None:
    """Use ``ctx`` for ``base`` in this process (``pamcert check --falsify`` has certified)."""
    key = hashlib.sha256((base["design_text"] + "\0" + base["qp_solver"]).encode()).hexdigest()
    _CACHE.clear()
    _CACHE[key] = ctx


def scenario_of(cand: Candidate, design: Any, name: str) -> Any:
    """The :class:`~pamcert.design.types.Scenario` of a candidate (scaled d, f as text)."""
    from pamcert.design.expr import parse_expression
    from pamcert.design.types import Scenario

    fs = design.falsify
    exprs = {}
    for k in ("d", "f"):
        e = getattr(fs, k)
        if e is None or cand.plant == "model1":
            exprs[k] = None
        elif cand.scale == 1.0:
            exprs[k] = e
        else:
            exprs[k] = parse_expression(f"{cand.scale!r}*({e.source})", path="<falsify>",
                                        key=f"falsify.{k}")
    return Scenario(name=name, index=len(design.scenarios), duration=fs.duration,
                    plant=cand.plant, reference=cand.reference, s0=cand.s0, s_hat0="plant",
                    controllers=("rh-eso-mpc",), d=exprs["d"], f=exprs["f"],
                    true_plant=cand.true_plant)


def simulate_candidate(ctx: Mapping[str, Any], cand: Candidate, name: str = "falsify"
                       ) -> tuple[Any, Any]:
    """(scenario, rh-eso-mpc run) of an inside candidate, trajectories kept."""
    from pamcert.simulation.run import run_scenario

    scen = scenario_of(cand, ctx["design"], name)
    run = run_scenario(ctx["setup"], scen, "rh-eso-mpc", mpc=ctx["mpc"], keep_trajectories=True)
    return scen, run


def evaluate_falsify_point(base: dict, overrides: dict) -> dict:
    """The worker function: one point x (``x0``, ``x1``, …) → one flat row.

    Columns: ``inside`` (the scenario is inside the envelope and A5 held at step 0; only
    such rows count), ``objective`` (smallest target margin; +inf outside), ``worst``
    (its target), ``failed`` (comma-separated failing targets), ``margin.<target>``,
    ``v1_max``, ``v2_max`` (TD output), ``step0_feasible``, ``describe`` and the decoded
    parameters (``family``, ``plant``, ``value`` / ``times`` / ``values`` / ``amplitude``,
    ``frequency``, ``phase``, ``offset``, ``theta0``, ``omega0``, ``scale``, ``alpha``).
    """
    import json

    ctx = _context(base)
    space: SearchSpace = ctx["space"]
    x = [float(overrides[f"x{i}"]) for i in range(space.dim)]
    cand = decode(space, x, ctx["design"])
    row: dict[str, Any] = {"inside": False, "objective": math.inf, "worst": None,
                           "failed": "", "v1_max": cand.v_max[0], "v2_max": cand.v_max[1],
                           "describe": cand.describe() if cand.inside else "outside",
                           "step0_feasible": None}
    params = dict(cand.params)
    for k in ("times", "values"):
        if k in params:
            params[k] = json.dumps(params[k])
    row.update(params)
    if not cand.inside:
        return row
    scen, run = simulate_candidate(ctx, cand)
    status0 = str(run.qp_status[0]) if run.qp_status is not None and len(run.qp_status) else ""
    row["step0_feasible"] = status0 in ("solved", "inaccurate")
    if not row["step0_feasible"]:
        return row
    margins = target_margins(ctx["setup"], ctx["ledger"], scen, run, base["targets"])
    row["inside"] = True
    for t, (m, _, _) in margins.items():
        row[f"margin.{t}"] = m
    if margins:
        worst = min(margins, key=lambda t: margins[t][0])
        row["objective"], row["worst"] = margins[worst][0], worst
    row["failed"] = ",".join(t for t, (_, bad, _) in margins.items() if bad)
    return row


def serial_map(base: dict) -> Callable[[list[dict]], list[dict]]:
    """A ``map_points`` that evaluates in this process (tests, ``--serial``)."""

    def run(points: list[dict]) -> list[dict]:
        return [{**p, **evaluate_falsify_point(base, p)} for p in points]

    return run


# --------------------------------------------------------------------------------------------
# Counterexamples as design files
# --------------------------------------------------------------------------------------------


def _toml_list(xs: Sequence[float]) -> str:
    return "[" + ", ".join(repr(float(v)) for v in xs) + "]"


def counterexample_text(design_text: str, design: Any, row: Mapping[str, Any], target: str,
                        n: int, *, seed: int, method: str) -> tuple[str, str]:
    """(scenario name, the design text with one more ``[[scenario]]``) replaying ``row``.

    The scenario is written in SI (radians, seconds) with the shortest text that reads back
    as exactly the evaluated numbers, so ``pamcert check`` simulates the same run; a comment
    gives the search parameters, the margin and the seed.
    """
    import json

    check = target.split(".", 1)[1]
    name = f"falsify-{check.replace('_', '-')}-{n}"
    fam = row["family"]
    if fam == "step":
        ref = f'{{ kind = "step", value = {float(row["value"])!r} }}'
    elif fam == "steps":
        times = json.loads(row["times"]) if isinstance(row["times"], str) else row["times"]
        values = json.loads(row["values"]) if isinstance(row["values"], str) else row["values"]
        ref = f'{{ kind = "steps", times = {_toml_list(times)}, values = {_toml_list(values)} }}'
    else:
        ref = (f'{{ kind = "sine", amplitude = {float(row["amplitude"])!r}, frequency = '
               f'{float(row["frequency"])!r}, phase = {float(row["phase"])!r}, offset = '
               f'{float(row["offset"])!r} }}')
    fs = design.falsify
    lines = [
        "",
        f"# --- counterexample {n} to {target}, found by `pamcert falsify` ({method}, seed "
        f"{seed}, evaluation {int(row['eval'])}) ---",
        f"# {row['describe']}",
        f"# margin of {target}: {float(row[f'margin.{target}']):.6g} (< 0: it fails); every "
        f"failing target: {row['failed']}",
        f"# TD output max |v1| = {math.degrees(float(row['v1_max'])):.6g}°, max |v2| = "
        f"{math.degrees(float(row['v2_max'])):.6g}°/s (inside constraints.ref_max); reference "
        f"levels scaled by {float(row['alpha']):.6g} to stay inside",
        "# search point x = [" + ", ".join(f"{float(row[k]):.6g}" for k in sorted(
            (k for k in row if k.startswith("x") and k[1:].isdigit()),
            key=lambda k: int(k[1:]))) + "]",
        "# values in SI units (rad, rad/s, s)",
        "[[scenario]]",
        f'name = "{name}"',
        f'description = "pamcert falsify: {row["describe"]}"',
        f"duration = {float(fs.duration)!r}",
        f'plant = "{row["plant"]}"',
        f"reference = {ref}",
        f"initial = {{ s = {_toml_list([row['theta0'], row['omega0']])}, s_hat = \"plant\" }}",
        'controllers = ["rh-eso-mpc"]',
    ]
    plant = {k[len("plant."):]: float(v) for k, v in row.items()
             if k.startswith("plant.") and v is not None
             and not (isinstance(v, float) and math.isnan(v))}
    if plant:
        lines.append("true_plant = { " + ", ".join(f"{k} = {v!r}" for k, v in plant.items())
                     + " }")
    if row["plant"] != "model1":
        scale = float(row["scale"])
        for k in ("d", "f"):
            e = getattr(fs, k)
            if e is not None:
                text = e.source if scale == 1.0 else f"{scale!r}*({e.source})"
                lines.append(f"{k} = {json.dumps(text)}")
    body = design_text if design_text.endswith("\n") else design_text + "\n"
    return name, body + "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# A whole falsification: the falsifier, the baseline, what they found
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Outcome:
    """What a falsification found.

    ``searches``: the falsifier's :class:`SearchResult` then the baseline's (if run);
    ``found``: target → the failing row with the lowest margin for it; ``lowest``: target →
    ``{"margin", "describe", "method", "row"}`` over every inside row.
    """

    targets: tuple[str, ...]
    searches: list[SearchResult]
    found: dict[str, dict]
    lowest: dict[str, dict]

    @property
    def evaluations(self) -> int:
        return sum(len(s.rows) for s in self.searches)

    def worst(self) -> tuple[str, dict] | None:
        """(target, row) of the lowest margin over all targets."""
        if not self.lowest:
            return None
        t = min(self.lowest, key=lambda k: self.lowest[k]["margin"])
        return t, self.lowest[t]["row"]


def summarise(targets: Sequence[str], searches: list[SearchResult]) -> Outcome:
    """The :class:`Outcome` of finished searches."""
    found: dict[str, dict] = {}
    lowest: dict[str, dict] = {}
    for s in searches:
        for r in s.rows:
            if not r.get("inside"):
                continue
            failed = set((r.get("failed") or "").split(",")) - {""}
            for t in targets:
                m = r.get(f"margin.{t}")
                if m is None or (isinstance(m, float) and math.isnan(m)):
                    continue
                if t not in lowest or m < lowest[t]["margin"]:
                    lowest[t] = {"margin": float(m), "describe": r.get("describe"),
                                 "method": s.method, "row": r}
                if t in failed and (t not in found or m < found[t][f"margin.{t}"]):
                    found[t] = r
    return Outcome(targets=tuple(targets), searches=searches, found=found, lowest=lowest)


def falsify(dim: int, targets: Sequence[str], map_points: Callable[[list[dict]], list[dict]],
            *, budget: int, seed: int, baseline: int = 0, max_seconds: float | None = None,
            stop_at_first: bool = True, space: SearchSpace | None = None,
            method: str = DEFAULT_METHOD,
            on_batch: Callable[[SearchResult], None] | None = None) -> Outcome:
    """The falsifier (``method``, ``budget`` evaluations) then the Monte Carlo baseline
    (``baseline`` evaluations; none when ``method`` is ``"mc"`` itself)."""
    searches = [search(dim, map_points, method=method, budget=budget, seed=seed,
                       max_seconds=max_seconds, stop_at_first=stop_at_first, space=space,
                       on_batch=on_batch)]
    if baseline > 0 and method != "mc":  # Monte Carlo as the method is its own baseline
        searches.append(search(dim, map_points, method="mc", budget=baseline, seed=seed,
                               max_seconds=max_seconds, stop_at_first=stop_at_first,
                               on_batch=on_batch))
    return summarise(targets, searches)
