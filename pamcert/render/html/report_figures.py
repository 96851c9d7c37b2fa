"""The report's figures from a result: which figures, the numbers each one plots, drawn once.

:func:`report_figures` draws every figure of a
:class:`~pamcert.result.CertificationResult` on its first call and caches them for that
object; :mod:`pamcert.render.html.figures` (and :mod:`pamcert.render.html.scenario_figure`
for the closed-loop traces) turns the numbers prepared here into SVG, and
:mod:`pamcert.render.html.context` puts the figures on the page next to the tables.
"""

from __future__ import annotations

import math
import re
import textwrap
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pamcert.formatting import format_number
from pamcert.jsonutil import finite_or_none
from pamcert.render.html.geometry import project_polytope
from pamcert.result import CertificationResult

if TYPE_CHECKING:
    from pamcert.simulation.metrics import RunMetrics
    from pamcert.simulation.run import Run

__all__ = [
    "TERMINAL_PLANES",
    "ZETA_NAMES",
    "ZETA_UNITS",
    "ReportFigure",
    "ReportFigures",
    "draw_figures",
    "figure_name",
    "report_figures",
    "room_of",
    "row_label",
    "runs_of",
    "scenario_groups",
]


#: ζ coordinates, their names and SI units (docs/derivation.md §4: ζ = [r; ε_s]).
ZETA_NAMES = ("r1", "r2", "ε1", "ε2", "ε3", "ε1(i−1)", "ε1(i−2)", "ε1(i−3)")


ZETA_UNITS = ("rad", "rad/s", "rad", "rad/s", "rad/s²", "rad", "rad", "rad")


#: Coordinate pairs of the terminal-set projections.
TERMINAL_PLANES: tuple[tuple[int, int], ...] = ((0, 1), (2, 3))


def _series(value: np.ndarray | None) -> np.ndarray | None:
    """A trajectory of a :class:`~pamcert.simulation.run.Run` as floats (None when the run did
    not keep it, or it is empty)."""
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    return arr if arr.size else None


def runs_of(result: CertificationResult) -> list[Run]:
    sim = result.simulation
    return [] if sim is None else list(sim.runs)


def scenario_groups(result: CertificationResult) -> list[tuple[str, list[Any]]]:
    """Runs grouped by scenario, in order of appearance."""
    groups: dict[str, list[Any]] = {}
    for run in runs_of(result):
        groups.setdefault(run.scenario, []).append(run)
    return list(groups.items())


def _cost(metrics: RunMetrics) -> float | None:
    """The paper's cost J of a run (``metrics.cost_J``), None when not finite."""
    v = metrics.cost_J
    if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
        return float(v)
    return None


@dataclass(frozen=True)
class ReportFigure:
    """One figure of the report: inline SVG, or the reason it is not there."""

    key: str
    title: str
    caption: str
    svg: str | None = None
    missing: str | None = None


@dataclass(frozen=True)
class ReportFigures:
    """All figures of one report, drawn once."""

    certificate: tuple[ReportFigure, ...]
    scenarios: tuple[tuple[str, ReportFigure], ...]
    costs: ReportFigure | None = None

    def all(self) -> list[ReportFigure]:
        """Every figure, in page order."""
        out = list(self.certificate) + [f for _, f in self.scenarios]
        return out + ([self.costs] if self.costs is not None else [])


_FIGURE_CACHE: dict[int, tuple[weakref.ref, ReportFigures]] = {}


def report_figures(result: CertificationResult) -> ReportFigures:
    """The figures of ``result``, drawn on the first call and cached for that object.

    The cache is keyed by the object's identity (a result is immutable) and its entry is
    dropped when the result is garbage-collected.
    """
    key = id(result)
    hit = _FIGURE_CACHE.get(key)
    if hit is not None and hit[0]() is result:
        return hit[1]
    figures = draw_figures(result)
    _FIGURE_CACHE[key] = (weakref.ref(result), figures)
    weakref.finalize(result, _FIGURE_CACHE.pop, key, None)
    return figures


def draw_figures(result: CertificationResult) -> ReportFigures:
    """Draw every figure of the report (no caching; see :func:`report_figures`).

    The objects that exist before drawing are moved out of the garbage collector's reach
    for its duration (``gc.freeze``): matplotlib creates many small objects, and each full
    collection otherwise rescans everything the process holds (the solver stack, the result
    and its trajectories), which took a fifth of the drawing time. ``gc.unfreeze`` restores
    them afterwards.
    """
    import gc

    gc.freeze()
    try:
        return _draw_figures(result)
    finally:
        gc.unfreeze()


def _draw_figures(result: CertificationResult) -> ReportFigures:
    from pamcert.render.html import figures as F

    out = [_poles_figure(result, F), _tightening_figure(result, F),
           _terminal_figure(result, F), _bound_figure(result, F)]
    scen, costs = _scenario_and_cost_figures(result, F)
    return ReportFigures(tuple(out), tuple(scen), costs)


def _poles_figure(result: CertificationResult, F: Any) -> ReportFigure:
    """The poles of A_ζ in the z-plane."""
    model = result.model
    rho = float(model.spectral_radius)
    return ReportFigure(
        "poles", "Poles of the closed loop A_ζ",
        f"Eigenvalues of A_ζ in the z-plane: tracking poles eig(A_r) (circles), ESO poles "
        f"eig(A_e) (crosses) and the three structural zeros; ρ(A_ζ) = {rho:.6f} "
        f"({'inside' if rho < 1 else 'NOT inside'} the unit circle). Right: zoom on the "
        f"slowest poles.",
        svg=F.poles_figure(model.tracking_poles, model.eso_poles, 3,
                           label=f"Poles of A_zeta, spectral radius {rho:.6f}"))


def _tightening_figure(result: CertificationResult, F: Any) -> ReportFigure:
    """φ(s), χ(s) and the input room of both formulations."""
    t = result.tightening
    if t is None:
        return ReportFigure("tightening", "Tightening φ(s), χ(s)", "",
                            missing="not run: the tightening stage did not run")
    other = result.tightening_other
    other_room = None if other is None else room_of(other)
    other_label = "" if other is None else f"input room ({other.formulation} form)"
    return ReportFigure(
        "tightening", f"Tightening φ(s) and χ(s), {t.formulation} formulation",
        f"Left: φ_k(s), the part of each state bound that the unknown q (|q| ≤ q̄ = "
        f"{t.q_max:.4g}"
        + ("" if t.dd_max is None else f", and Δd, |Δd| ≤ {t.dd_max:.4g}")
        + ") may take, as a share of the bound, s = 0..Ts; a row is empty where its line "
        "reaches 100 % (numbers in the table below). Right: χ(s) and the input room at "
        "s ≥ 1 of this formulation and of the other one (deviation D4), against 0 and ū.",
        svg=F.tightening_figure(
            [row_label(n) for n in t.row_names], t.bounds, t.phi, chi=t.chi,
            input_room=room_of(t), input_room_other=other_room, other_label=other_label,
            u_max=float(t.u_max), label="Tightening phi(s) per row against its bound"))


def _terminal_figure(result: CertificationResult, F: Any) -> ReportFigure:
    """2-D projections of the paper's and the sound terminal sets."""
    term = result.terminal
    if term is None:
        return ReportFigure("terminal", "Terminal sets", "",
                            missing="not run: the terminal-set stage did not run")
    planes = _terminal_planes(result)
    sound_status = term.sound.status
    return ReportFigure(
        "terminal", "Terminal sets, 2-D projections",
        "Projections of the paper's terminal set X_T (tightened box at Ts with its input "
        "rows, orange) and of the sound terminal set (maximal robust positively invariant "
        f"subset, status “{sound_status}”, blue) onto r1–r2 and ε1–ε2, computed by "
        "LPs (exact projection polygons); dotted: the untightened constraint box.",
        svg=F.terminal_figure(planes, label="Projections of the paper's and the sound "
                                            "terminal sets"))


def _bound_figure(result: CertificationResult, F: Any) -> ReportFigure:
    """The certified tracking bound against the constraint box."""
    design = result.design
    b = result.bound
    if b is None:
        return ReportFigure("bound", "Certified tracking bound", "",
                            missing="not run: no ultimate bound (no Lyapunov matrix P)")
    items, sim_names = _bound_items(result)
    vac = bool(b.vacuous)
    return ReportFigure(
        "bound", "Certified tracking bound against the constraint box",
        f"‖e_s‖ ≤ {format_number(b.tracking_bound, 4, missing='—')} rad from "
        f"σ = {format_number(b.sigma, 4, missing='—')}"
        f" (log scale) against s̄1 = {design.constraints.s1_max:.4g} rad"
        + (", the local bounds of |θ − v1| (docs/derivation.md §15: invariant set of the "
           "unconstrained MPC loop; the table gives every quantity)"
           if result.local_bound is not None and result.local_bound.invariant else "")
        + (", the requirement," if design.requirements.tracking_error_max is not None
           else "")
        + (" and the largest error seen in simulation (" + "; ".join(sim_names) + ")"
           if sim_names else "")
        + (". The bound is VACUOUS: larger than the constraint box." if vac else "."),
        svg=F.bound_figure(items, vacuous=vac,
                           label="Certified tracking bound against the constraint box"))


def _scenario_and_cost_figures(result: CertificationResult, F: Any
                               ) -> tuple[list[tuple[str, ReportFigure]], ReportFigure | None]:
    """(scenario name, figure) per scenario, and the cost figure (None: no costs)."""
    from pamcert.render.html import scenario_figure as S

    design = result.design
    scen: list[tuple[str, ReportFigure]] = []
    b = result.bound
    tb = None if b is None else finite_or_none(b.tracking_bound)
    c = design.constraints
    cost_groups = []
    plots = []
    groups = scenario_groups(result)
    written_s1 = str(design.source.as_written.get("constraints.s1_max", ""))
    angle_unit = "deg" if "deg" in written_s1 else "rad"
    for idx, (name, runs) in enumerate(groups, start=1):
        series = tuple(_run_series(r) for r in runs)
        shown = figure_name(name, f"scenario {idx}")
        cost_groups.append((textwrap.fill(shown, 22, break_on_hyphens=True),
                            [(r.controller, r.cost) for r in series if r.cost is not None]))
        plots.append(S.ScenarioPlot(
            series, key=f"scenario{idx}", label=f"Closed-loop trajectories of scenario {shown}",
            u_max=float(c.u_max), eps_max=np.asarray(c.eps_max), tracking_bound=tb,
            requirement=design.requirements.tracking_error_max,
            settle_time=design.requirements.settle_time, s1_max=float(c.s1_max),
            angle_unit=angle_unit, local_bounds=_local_lines(result)))
    for (name, _), plot, svg in zip(groups, plots, S.scenario_figures(plots), strict=True):
        window = S.steady_window_figure(plot)
        scen.append((name, ReportFigure(
            plot.key, f"Scenario {name}",
            f"θ against the reference per controller ({angle_unit}, with ±s̄1); tracking "
            "error |θ − reference| with the certified bound on ‖e_s‖, the local bounds of "
            "|θ − v1| (docs/derivation.md §15; any reference and settled step reference), s̄1 "
            "and the requirement band; u with ±ū; "
            "ε1..ε3 divided by hε1..hε3 (the bound is ±1); the RH-ESO decisions l1..l3; the "
            "MPC's optimal cost J*(i) and the margin σ − (J*(i+1) − J*(i) + ‖ζ(i)‖²_Q + "
            "‖h*(0,i)‖²_R) of the Lyapunov inequality of Theorem 1 (positive: it holds)."
            + (f" Below: u, ε1 and l over the last {S.WINDOW_SAMPLES} samples, one marker "
               "per sample, so that a swing from one sample to the next (chattering) is "
               "visible as one." if window else ""),
            svg=svg + (window or ""))))
    costs = None
    if any(g[1] for g in cost_groups):
        names = "; ".join(f"{n}" for n, _ in groups)
        costs = ReportFigure(
            "costs", "The paper's cost J per controller",
            f"J = ∫ |θ − v0|² dt + 0.01 ∫ u² dt (rad²·s and s; u is dimensionless) of every "
            f"run, as the paper's Fig. 3d ({names}).",
            svg=F.cost_figure(cost_groups, label="Cost J per controller and scenario"))
    return scen, costs


def row_label(name: str) -> str:
    return name.replace("eps", "ε").replace("-", "−")


def room_of(t: Any) -> np.ndarray:
    """Input room of a tightening in its own formulation, s = 0..Ts."""
    if t.formulation == "paper":
        return np.asarray(t.input_room_paper, dtype=float)
    return np.asarray(t.input_room, dtype=float)


def _box_bounds(t: Any) -> dict[int, float]:
    """Untightened bound per ζ coordinate, from the rows that are unit vectors."""
    out: dict[int, float] = {}
    if t is None:
        return out
    G = np.asarray(t.G, dtype=float)
    for k, row in enumerate(G):
        nz = np.flatnonzero(row)
        if len(nz) == 1 and abs(abs(row[nz[0]]) - 1.0) < 1e-12:
            out.setdefault(int(nz[0]), float(t.bounds[k]))
    return out


#: What the figure says for a sound terminal set without a polytope to draw.
_NO_SOUND_SET = {"empty": "empty", "not_schur": "not computed: A_ζ is not Schur"}


def _terminal_planes(result: CertificationResult) -> list[Any]:
    from pamcert.render.html import figures as F

    term = result.terminal
    box = _box_bounds(result.tightening if result.tightening is not None
                      and result.tightening.formulation == "sound"
                      else result.tightening_other) or _box_bounds(result.tightening)
    sound = term.sound
    sound_status = sound.status
    sound_label = {"converged": "sound (maximal RPI)",
                   "cap": "sound, cap (not invariant)"}.get(sound_status, "sound")
    sets = [("paper's X_T", term.paper, F.PAPER_COLOUR, None),
            (sound_label, sound, F.SOUND_COLOUR, _NO_SOUND_SET.get(sound_status))]
    planes = []
    for i, j in TERMINAL_PLANES:
        projs = []
        for label, obj, colour, no_set in sets:
            G, g = obj.G, obj.g
            if no_set is not None or G is None or g is None:
                projs.append(F.SetProjection(label, no_set or "missing", colour=colour))
                continue
            p = project_polytope(np.asarray(G), np.asarray(g), (i, j))
            projs.append(F.SetProjection(label, p.status, p.vertices, colour))
        bx = (box[i], box[j]) if i in box and j in box else None
        planes.append(F.Plane(f"{ZETA_NAMES[i]} [{ZETA_UNITS[i]}]",
                              f"{ZETA_NAMES[j]} [{ZETA_UNITS[j]}]", tuple(projs), bx))
    return planes


def _tracking_error(run: Run) -> np.ndarray | None:
    theta, ref = _series(run.theta), _series(run.reference)
    if theta is None or ref is None:
        return None
    n = min(len(theta), len(ref))
    return np.abs(theta[:n] - ref[:n])


def _es_norm(run: Run) -> np.ndarray | None:
    """‖e_s‖ = ‖(v1 − θ, v2 − θ')‖, the quantity the certified bound is about
    (docs/derivation.md §8).

    Falls back to |θ − reference| when the run does not record the TD outputs.
    """
    v1, v2 = _series(run.v1), _series(run.v2)
    theta, omega = _series(run.theta), _series(run.omega)
    if v1 is None or v2 is None or theta is None or omega is None:
        return None
    n = min(len(v1), len(v2), len(theta), len(omega))
    return np.hypot(v1[:n] - theta[:n], v2[:n] - omega[:n])


def _is_mpc(run: Run) -> bool:
    if run.controller == "rh-eso-mpc":
        return True
    js = _series(run.J_star)
    return js is not None and bool(np.any(np.isfinite(js)))


def _worst(values: np.ndarray | None) -> float | None:
    if values is None:
        return None
    v = values[np.isfinite(values)]
    return float(v.max()) if v.size else None


def _bound_items(result: CertificationResult) -> tuple[list[tuple[str, float | None, str]],
                                                       list[str]]:
    from pamcert.render.html.figures import controller_style

    d = result.design
    b = result.bound
    items: list[tuple[str, float | None, str]] = [
        ("certified bound on ‖e_s‖", finite_or_none(b.tracking_bound), "bound"),
        ("constraint box s̄1", float(d.constraints.s1_max), "box"),
    ]
    for text, value in _local_lines(result):
        items.append((f"{text} (|θ − v1|)", value, "local"))
    if d.requirements.tracking_error_max is not None:
        items.append(("requirement", float(d.requirements.tracking_error_max), "requirement"))
    names = []
    fallback = False
    for idx, (name, runs) in enumerate(scenario_groups(result), start=1):
        for k, run in enumerate(runs):
            worst = _worst(_es_norm(run))
            if worst is None:
                worst = _worst(_tracking_error(run))
                fallback = fallback or worst is not None
            if worst is None:
                continue
            label = controller_style(run.controller, k)[1]
            shown = figure_name(str(name), f"scenario {idx}")
            items.append((f"{shown}, {label}", worst, "sim"))
            names.append(shown if shown == str(name) else f"{shown} = {name}")
    uniq = list(dict.fromkeys(names))
    if uniq:
        uniq[-1] += ("; the largest ‖e_s‖ = ‖(v1 − θ, v2 − θ')‖ of each run"
                     + (" (|θ − reference| where the TD outputs were not recorded)"
                        if fallback else ""))
    return items, uniq


def _local_lines(result: CertificationResult) -> tuple[tuple[str, float], ...]:
    """The claimed local bounds of |θ − v1| (docs/derivation.md §15), both levels."""
    lb = result.local_bound
    if lb is None:
        return ()
    out = []
    for level, text in (("q_max", "local bound, any reference"),
                        ("q_ss", "local bound, settled step")):
        v = lb.bound("theta-v1", level)
        if v is not None and math.isfinite(v):
            out.append((text, float(v)))
    return tuple(out)


def _run_series(run: Run) -> Any:
    from pamcert.render.html.scenario_figure import RunSeries

    t = _series(run.t)
    if t is None:
        t = np.zeros(0)
    mpc = _is_mpc(run)
    return RunSeries(
        controller=run.controller,
        t=t,
        reference=_series(run.reference),
        theta=_series(run.theta),
        error=_tracking_error(run),
        error_es=_es_norm(run) if mpc else None,
        u=_series(run.u),
        eps=_series(run.eps),
        l_decisions=_series(run.l) if mpc else None,
        J_star=_series(run.J_star) if mpc else None,
        lyapunov_slack=_series(run.lyapunov_slack) if mpc else None,
        cost=_cost(run.metrics),
    )


_FIGURE_SAFE = re.compile(r"[A-Za-z0-9 ._,+()/-]{1,60}")


def figure_name(name: str, fallback: str) -> str:
    """A design-file name as drawn into a figure: itself when it is plain text (letters,
    digits, spaces and ``._,+()/-``, at most 60 characters), else ``fallback``; anything
    else stays in the escaped HTML around the figure only."""
    return name if _FIGURE_SAFE.fullmatch(name) else fallback
