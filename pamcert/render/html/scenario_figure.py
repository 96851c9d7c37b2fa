"""The report's scenario figure: the closed-loop traces of one scenario, every controller.

One figure per scenario (:func:`scenario_figures`): θ against the reference and its bounds,
the tracking error against the local bounds, the ESO decisions l, the MPC's cost and its QP
margin, with tags on the bounds; below it, for an MPC run that settles, the last
:data:`WINDOW_SAMPLES` samples of u, ε1 and l, one marker per sample
(:func:`steady_window_figure`), where chattering shows. Drawn with the helpers and
conventions of :mod:`pamcert.render.html.figures` (inline SVG, no dates, salted ids).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcert.render.html.figures import (
    BOUND_COLOUR,
    LOCAL_COLOUR,
    REQUIREMENT_COLOUR,
    _fit_log,
    _has_data,
    _lean,
    _new_figure,
    _rc,
    _symlog_ticks,
    controller_style,
    decimate,
    svg_string,
)

__all__ = ["WINDOW_SAMPLES", "RunSeries", "ScenarioPlot", "scenario_figures",
           "steady_window_figure"]

@dataclass(frozen=True)
class RunSeries:
    """The trajectories of one run, as plain arrays (missing signals are None)."""

    controller: str
    t: np.ndarray
    reference: np.ndarray | None = None
    theta: np.ndarray | None = None
    error: np.ndarray | None = None  # |θ − reference|
    error_es: np.ndarray | None = None  # ‖e_s‖ = ‖(v1 − θ, v2 − θ')‖ (the bound's quantity)
    u: np.ndarray | None = None
    eps: np.ndarray | None = None  # (n, 3)
    l_decisions: np.ndarray | None = None  # (n, 3), the RH-ESO decisions l(i)
    J_star: np.ndarray | None = None
    lyapunov_slack: np.ndarray | None = None
    cost: float | None = None


def _finite_positive(y: np.ndarray) -> np.ndarray:
    y = np.abs(np.asarray(y, dtype=float))
    return np.where(np.isfinite(y) & (y > 0), y, np.nan)


def _t_for(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Time axis matching y (runs may record J* or the slack one sample shorter)."""
    return t[: len(y)] if len(y) <= len(t) else np.arange(len(y), dtype=float) * (
        t[1] - t[0] if len(t) > 1 else 1.0)


@dataclass(frozen=True)
class ScenarioPlot:
    """The inputs of one scenario figure (see :func:`scenario_figures`)."""

    runs: tuple[RunSeries, ...]
    key: str
    label: str
    u_max: float
    eps_max: np.ndarray
    tracking_bound: float | None
    requirement: float | None
    settle_time: float | None
    s1_max: float
    angle_unit: str = "rad"  # "deg" when the design file wrote its angles in degrees
    local_bounds: tuple[tuple[str, float], ...] = ()
    """(label, value) of the local bounds of |θ − v1| (docs/derivation.md §15)."""


WINDOW_SAMPLES = 24
"""Samples of the steady-state window (:func:`steady_window_figure`): a period-2 swing shows
as a zigzag of 12 periods."""


def steady_window_figure(p: ScenarioPlot, *, samples: int = WINDOW_SAMPLES) -> str | None:
    """u, ε1 and the RH-ESO decisions l1..l3 over the last ``samples`` samples of each run,
    one marker per sample, beside the full-run panels: chattering (u alternating every sample)
    is a solid band in the full run and a visible zigzag here. None without trajectories."""
    runs = [r for r in p.runs if r.u is not None and len(r.t) > 1]
    if not runs:
        return None
    with _rc():
        fig = _new_figure(7.2, 2.1)
        a_u, a_e, a_l = fig.subplots(1, 3)
        scale = math.degrees(1.0) if p.angle_unit == "deg" else 1.0
        for i, run in enumerate(runs):
            colour, _name = controller_style(run.controller, i)
            t = np.asarray(run.t, dtype=float)
            n = min(len(t), len(run.u))
            k0 = max(0, n - samples)
            a_u.plot(t[k0:n], np.asarray(run.u, dtype=float)[k0:n], ".-", color=colour, ms=3,
                     lw=0.8)
            if run.eps is not None:
                e1 = np.asarray(run.eps, dtype=float)[:, 0] * scale
                a_e.plot(t[k0:n], e1[k0:n], ".-", color=colour, ms=3, lw=0.8)
            if run.l_decisions is not None:
                lv = np.asarray(run.l_decisions, dtype=float)
                for m, st in enumerate(("-", "--", ":")):
                    a_l.plot(t[k0:n], lv[k0:n, m], marker=".", ls=st, ms=3, lw=0.8,
                             color=("#1f77b4", "#9467bd", "#8c564b")[m])
        a_u.set_title(f"u [-], last {samples} samples", pad=11)
        a_e.set_title(f"ε1 [{p.angle_unit}], last {samples} samples", pad=11)
        a_l.set_title("l1 solid, l2 dashed, l3 dotted", pad=11)
        if not a_l.lines:
            a_l.text(0.5, 0.5, "no MPC run", ha="center", va="center", transform=a_l.transAxes,
                     fontsize=7)
        for ax in (a_u, a_e, a_l):
            _lean(ax.xaxis, 3)
            _lean(ax.yaxis, 4)
            ax.ticklabel_format(axis="y", useOffset=False)  # values as they are, not +92
            ax.set_xlabel("time t [s]", labelpad=1)
        fig.subplots_adjust(left=0.09, right=0.99, bottom=0.22, top=0.8, wspace=0.36)
        return svg_string(fig, key=p.key + "w", label=p.label + ", steady-state window")


def scenario_figures(plots: Sequence[ScenarioPlot], *, reuse: bool = True) -> list[str]:
    """The six panels of every scenario, all controllers overlaid.

    θ and the reference; the tracking error (log) with the certified bound and the
    requirement band; u with ±ū; ε1, ε2, ε3 of every controller divided by hε1, hε2, hε3, with
    the ±1 bounds; the RH-ESO decisions l1..l3 (symlog); the MPC's J*(i) with the margin of
    the Lyapunov inequality σ − (J*(i+1) − J*(i) + ‖ζ(i)‖²_Q + ‖h*(0,i)‖²_R) (log; a step
    where the margin is negative is marked). The paper's cost J per controller is
    :func:`cost_figure`, one bar chart for all scenarios.

    The six axes are created once and cleared between scenarios (every artist removed, data
    limits and autoscaling reset), which halves the time of every scenario after the first:
    creating axes and their ticks is most of a figure's cost. The SVG is the same as a freshly
    created figure gives (tested), ``reuse=False`` draws each on a new figure.
    """
    out = []
    with _rc():
        fig = axs = None
        for p in plots:
            if fig is None or not reuse:
                fig = _new_figure(7.2, 6.9)
                axs = fig.subplots(3, 2)
            else:
                _clear_canvas(fig, axs)
            out.append(_draw_scenario(fig, axs, p))
    return out


def _clear_canvas(fig: Any, axs: np.ndarray) -> None:
    for legend in list(fig.legends):
        legend.remove()
    for ax in axs.ravel():
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        for artist in [*ax.lines, *ax.texts, *ax.patches, *ax.collections, *ax.images]:
            artist.remove()
        ax.set_title("")
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.set_yscale("linear")
        ax.relim()
        ax.set_autoscale_on(True)


#: height of a 6.3 pt label in a scenario panel, as a fraction of the panel's height (the
#: panels are about 115 pt high in the report's layout; 6.3 pt text with its padding ≈ 8 pt)
TAG_HEIGHT = 0.075


def tag_positions(fractions: Sequence[float], above: Sequence[bool],
                  height: float = TAG_HEIGHT, gap: float = 0.008) -> list[float]:
    """Lower edges (axes fraction) of labels for horizontal lines at ``fractions``: each
    label sits just above (or below) its line, and labels that would overlap are pushed
    apart, upward first, then back down from the top of the panel.

    Examples
    --------
    >>> [round(x, 3) for x in tag_positions([0.50, 0.51, 0.49], [True, True, False])]
    [0.51, 0.593, 0.405]
    """
    want = [f + 0.01 if up else f - 0.01 - height for f, up in zip(fractions, above,
                                                                     strict=True)]
    order = sorted(range(len(want)), key=lambda i: want[i])
    pos = list(want)
    for a, b in zip(order, order[1:], strict=False):
        pos[b] = max(pos[b], pos[a] + height + gap)
    top = 1.0 - height
    for a, b in zip(order[::-1], order[-2::-1], strict=False):
        pos[a] = min(pos[a], top)
        pos[b] = min(pos[b], pos[a] - height - gap)
    return [max(x, 0.0) for x in pos]


def _place_tags(ax: Any, tags: Sequence[tuple[float, str, str, str]]) -> None:
    """Draw the line labels of a log panel at the right edge without overlaps."""
    if not tags:
        return
    lo, hi = ax.get_ylim()
    span = math.log10(hi) - math.log10(lo)
    fracs = [(math.log10(y) - math.log10(lo)) / span if y > 0 else 0.0 for y, *_ in tags]
    pos = tag_positions(fracs, [va == "bottom" for *_, va in tags])
    for (_, text, colour, _), y in zip(tags, pos, strict=True):
        ax.text(0.99, y, text, transform=ax.transAxes, ha="right", va="bottom",
                fontsize=6.3, color=colour,
                bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.5})


def _plot_run_traces(axs: np.ndarray, runs: Sequence[RunSeries], ang: float,
                     eps_max: np.ndarray, styles: tuple[str, ...]) -> None:
    """θ (and the first reference), the tracking errors, u and ε/hε of every run."""
    (a_th, a_err), (a_u, a_eps), _ = axs
    ref_drawn = False
    for i, run in enumerate(runs):
        colour, name = controller_style(run.controller, i)
        t = np.asarray(run.t, dtype=float)
        if run.theta is not None:
            tt, yy = decimate(t[: len(run.theta)], np.asarray(run.theta, dtype=float) * ang)
            a_th.plot(tt, yy, color=colour)
        if run.reference is not None and not ref_drawn:
            tt, yy = decimate(t[: len(run.reference)],
                              np.asarray(run.reference, dtype=float) * ang)
            a_th.plot(tt, yy, color="k", ls="--", lw=0.9, zorder=3)
            ref_drawn = True
        if run.error is not None:
            tt, yy = decimate(t[: len(run.error)], _finite_positive(run.error))
            a_err.plot(tt, yy, color=colour)
        if run.error_es is not None:
            tt, yy = decimate(t[: len(run.error_es)], _finite_positive(run.error_es))
            a_err.plot(tt, yy, color=colour, ls=":", lw=0.9)
        if run.u is not None:
            tt, yy = decimate(t[: len(run.u)], run.u)
            a_u.plot(tt, yy, color=colour)
        if run.eps is not None:
            eps = np.asarray(run.eps, dtype=float)
            if eps.ndim == 2 and eps.shape[1] >= 3:
                scaled = eps[:, :3] / np.where(eps_max[:3] > 0, eps_max[:3], np.nan)
                cols = decimate(t[: len(eps)], *scaled.T)
                for m in range(3):
                    a_eps.plot(cols[0], cols[m + 1], color=colour, ls=styles[m])


def _plot_tracking_error(a_err: Any, p: ScenarioPlot) -> None:
    """The tracking-error panel's scale, reference lines (labelled in place) and title."""
    tracking_bound, s1_max = p.tracking_bound, p.s1_max
    requirement, settle_time = p.requirement, p.settle_time
    a_err.set_yscale("log")

    tags: list[tuple[float, str, str, str]] = []

    def tag(y: float, text: str, colour: str, va: str = "bottom") -> None:
        tags.append((y, text, colour, va))  # placed once the limits are known

    if tracking_bound is not None:
        a_err.axhline(tracking_bound, color=BOUND_COLOUR, ls="--", lw=1.0)
        tag(tracking_bound, f"certified bound {tracking_bound:.3g}"
            + (" (vacuous)" if tracking_bound > s1_max else ""), BOUND_COLOUR)
    else:
        a_err.text(0.02, 0.95, "no certified bound", transform=a_err.transAxes,
                   va="top", fontsize=7, color=BOUND_COLOUR)
    for text, value in p.local_bounds:
        a_err.axhline(value, color=LOCAL_COLOUR, ls="-.", lw=1.0)
        tag(value, f"{text} {value:.3g}", LOCAL_COLOUR)
    a_err.axhline(s1_max, color="0.45", ls=":", lw=1.0)
    tag(s1_max, f"s̄1 = {s1_max:.3g}", "0.35")
    if requirement is not None:
        a_err.axhspan(requirement * 1e-12, requirement, color=REQUIREMENT_COLOUR,
                      alpha=0.13, lw=0)
        tag(requirement, f"requirement ≤ {requirement:.3g}", "#1a7f37", va="top")
    if settle_time is not None:
        a_err.axvline(settle_time, color="0.3", ls="-.", lw=0.8)
        a_err.text(settle_time, 0.02, " settle time", transform=a_err.get_xaxis_transform(),
                   ha="left", va="bottom", fontsize=6.3, color="0.3")
    _fit_log(a_err, extra=[v for v in (tracking_bound, requirement, s1_max,
                                       *(b for _, b in p.local_bounds)) if v],
             headroom=0.8)
    _place_tags(a_err, tags)
    a_err.set_title("tracking error [rad] (log)")


def _plot_eso_decisions(a_l: Any, mpc_runs: Sequence[RunSeries],
                        styles: tuple[str, ...]) -> None:
    """The RH-ESO decisions l1..l3 of the MPC runs (symlog)."""
    for run in mpc_runs:
        if run.l_decisions is None:
            continue
        lv = np.asarray(run.l_decisions, dtype=float)
        if lv.ndim != 2:
            continue
        cols = decimate(np.asarray(run.t, dtype=float)[: len(lv)], *lv[:, :3].T)
        for m in range(min(3, lv.shape[1])):
            a_l.plot(cols[0], cols[m + 1], ls=styles[m],
                     color=("#1f77b4", "#9467bd", "#8c564b")[m])
    a_l.set_title("RH-ESO l: l1 solid, l2 dashed, l3 dotted (symlog)")
    a_l.set_yscale("symlog", linthresh=1e-3)
    _symlog_ticks(a_l, 1e-3)


def _plot_cost_and_margin(a_J: Any, mpc_runs: Sequence[RunSeries]) -> None:
    """J*(i) and the Lyapunov margin on one log axis, marking steps where it fails."""
    violated = False
    for run in mpc_runs:
        t = np.asarray(run.t, dtype=float)
        if run.J_star is not None:
            js = _finite_positive(run.J_star)
            tt, yy = decimate(_t_for(t, js), js)
            a_J.plot(tt, yy, color="#1f77b4")
        if run.lyapunov_slack is not None:
            margin = -np.asarray(run.lyapunov_slack, dtype=float)
            tt, yy = decimate(_t_for(t, margin), margin)
            a_J.plot(tt, np.where(yy > 0, yy, np.nan), color="#9467bd", ls="--")
            bad = np.isfinite(yy) & (yy <= 0)
            if np.any(bad):
                violated = True
                a_J.plot(tt[bad], np.zeros(int(bad.sum())), "^", color=BOUND_COLOUR, ms=4,
                         transform=a_J.get_xaxis_transform(), clip_on=False)
    a_J.set_yscale("log")
    _fit_log(a_J)
    a_J.set_title("J*(i) solid; Lyapunov margin dashed (> 0: holds)")
    if violated:
        a_J.text(0.01, 0.03, "▲ steps where the inequality fails (margin ≤ 0)",
                 transform=a_J.transAxes, fontsize=6.3, color=BOUND_COLOUR)


def _controller_legend(fig: Any, runs: Sequence[RunSeries]) -> None:
    """One legend of the controllers' colours (and the reference, ‖e_s‖) for the figure."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=controller_style(r.controller, i)[0])
               for i, r in enumerate(runs)] + [Line2D([], [], color="k", ls="--", lw=0.9)]
    labels = [controller_style(r.controller, i)[1] for i, r in enumerate(runs)]
    labels += ["reference"]
    if any(r.error_es is not None for r in runs):
        handles.append(Line2D([], [], color="0.3", ls=":", lw=0.9))
        labels.append("‖e_s‖ = ‖(v1 − θ, v2 − θ')‖ (MPC)")
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, 1.0))


def _draw_scenario(fig: Any, axs: np.ndarray, p: ScenarioPlot) -> str:
    runs, key, label = p.runs, p.key, p.label
    u_max, s1_max = p.u_max, p.s1_max
    eps_max = np.asarray(p.eps_max, dtype=float)
    styles = ("-", "--", ":")
    ang = math.degrees(1.0) if p.angle_unit == "deg" else 1.0
    (a_th, a_err), (a_u, a_eps), (a_l, a_J) = axs
    mpc_runs = [r for r in runs if r.l_decisions is not None or r.J_star is not None]
    _plot_run_traces(axs, runs, ang, eps_max, styles)
    for ax, val in ((a_u, u_max), (a_eps, 1.0)):
        ax.axhline(val, color=BOUND_COLOUR, ls="--", lw=1.0)
        ax.axhline(-val, color=BOUND_COLOUR, ls="--", lw=1.0)
    for sign in (1.0, -1.0):
        a_th.axhline(sign * s1_max * ang, color="0.45", ls=":", lw=1.0)
    a_th.set_title(f"θ and reference (dashed) [{p.angle_unit}], ±s̄1 dotted")
    a_u.set_title("control input u [-], ±ū dashed")
    a_eps.set_title("ESO errors ε/hε: ε1 solid, ε2 dashed, ε3 dotted")
    # tracking error; reference lines labelled in place (a legend would hide them)
    _plot_tracking_error(a_err, p)
    # RH-ESO decisions
    _plot_eso_decisions(a_l, mpc_runs, styles)
    # J* and the Lyapunov margin on one log axis
    _plot_cost_and_margin(a_J, mpc_runs)
    for ax in (a_J, a_l):
        if not ax.lines:
            ax.text(0.5, 0.5, "no MPC run in this scenario", ha="center", va="center",
                    transform=ax.transAxes, fontsize=7)
    if mpc_runs and not _has_data(a_J):
        a_J.text(0.5, 0.5, "no solved MPC step: J*(i) and the margin are undefined",
                 ha="center", va="center", transform=a_J.transAxes, fontsize=7,
                 color=BOUND_COLOUR)
    t_end = max((float(np.nanmax(r.t)) for r in runs if len(r.t)), default=None)
    if t_end is not None and t_end > 0:
        for ax in axs.ravel():  # a panel without finite data keeps the scenario's time span
            if not _has_data(ax):
                ax.set_xlim(0.0, t_end)
    # the controllers' colours once, for the whole figure
    _controller_legend(fig, runs)
    for ax in axs.ravel():
        _lean(ax.xaxis, 5)
        if ax.get_yscale() == "linear":
            _lean(ax.yaxis, 4)
    for ax in axs[-1]:
        ax.set_xlabel("time t [s]", labelpad=1)
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.065, top=0.93, wspace=0.24,
                        hspace=0.42)
    return svg_string(fig, key=key, label=label)



