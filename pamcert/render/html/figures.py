"""The report's figures: matplotlib drawn into inline SVG strings.

Every function here takes plain numbers and numpy arrays (prepared by
:mod:`pamcert.render.html.context`)
and returns one ``<svg>`` element as a string, ready to be inlined in HTML:

- no XML declaration, DOCTYPE or metadata block (no date: the same data gives the same bytes);
- ``role="img"`` and an ``aria-label``; ``width``/``height`` removed so that CSS sizes the
  figure from its ``viewBox``;
- text kept as text (``svg.fonttype = "none"``), nothing rasterised;
- element ids salted per figure (``svg.hashsalt``), so that several SVGs inlined in one page
  never share an id.

matplotlib is imported lazily (inside the functions) and without pyplot: figures are
:class:`matplotlib.figure.Figure` objects rendered by the SVG backend, no global state.
No string from a design file is ever put into a figure (names go into the HTML, where they are
escaped); the labels here are fixed texts and numbers.
"""

from __future__ import annotations

import html
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "BOUND_COLOUR",
    "CONTROLLER_STYLE",
    "LOCAL_COLOUR",
    "PAPER_COLOUR",
    "REQUIREMENT_COLOUR",
    "SOUND_COLOUR",
    "WINDOW_SAMPLES",
    "Plane",
    "RunSeries",
    "ScenarioPlot",
    "SetProjection",
    "bound_figure",
    "controller_style",
    "cost_figure",
    "falsification_figure",
    "decimate",
    "poles_figure",
    "scenario_figures",
    "steady_window_figure",
    "svg_string",
    "terminal_figure",
    "tightening_figure",
]

#: Colours and labels of the controllers (fixed, so every figure uses the same).
CONTROLLER_STYLE: dict[str, tuple[str, str]] = {
    "rh-eso-mpc": ("#1f77b4", "RH-ESO + MPC"),
    "adrc": ("#ff7f0e", "ADRC"),
    "pd": ("#2ca02c", "PD"),
}
_EXTRA_COLOURS = ("#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
BOUND_COLOUR = "#d62728"
REQUIREMENT_COLOUR = "#2ca02c"
LOCAL_COLOUR = "#7b2cbf"
"""The local bound of docs/derivation.md §15 (invariant set of the unconstrained MPC loop)."""
PAPER_COLOUR = "#ff7f0e"
SOUND_COLOUR = "#1f77b4"

_RC = {
    "svg.fonttype": "none",
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans", "Arial", "Helvetica", "sans-serif"],
    "font.size": 8.0,
    "axes.titlesize": 8.5,
    "axes.titley": 1.0,  # fixed title position: no tight-bbox pass per axes (speed)
    "axes.labelsize": 8.0,
    "legend.fontsize": 7.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "lines.linewidth": 1.0,
    "axes.linewidth": 0.6,
    "path.simplify": True,
    "axes.formatter.useoffset": False,
    "axes.formatter.limits": (-3, 4),
}


def controller_style(name: str, index: int = 0) -> tuple[str, str]:
    """(colour, label) of a controller; unknown names get a colour by position."""
    if name in CONTROLLER_STYLE:
        return CONTROLLER_STYLE[name]
    return _EXTRA_COLOURS[index % len(_EXTRA_COLOURS)], name


def _new_figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=72)


_SVG_ROOT = re.compile(r"<svg\b[^>]*>", re.S)
_METADATA = re.compile(r"\s*<metadata>.*?</metadata>", re.S)
_SIZE_ATTR = re.compile(r'\s(?:width|height)="[^"]*"')


def svg_string(fig: Any, *, key: str, label: str) -> str:
    """Render ``fig`` to an inline ``<svg>`` element (see the module docstring).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    key : str
        Salt of the element ids (unique per figure of a report).
    label : str
        Accessible name (``aria-label``); escaped here.
    """
    import matplotlib
    from matplotlib.ticker import AutoLocator, MaxNLocator

    for ax in fig.axes:  # at most 6 ticks per automatic axis: ticks dominate the drawing time
        for axis in (ax.xaxis, ax.yaxis):
            if type(axis.get_major_locator()) is AutoLocator:
                axis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": f"pamcert-{key}"}):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    text = buf.getvalue()
    start = text.find("<svg")
    if start < 0:  # pragma: no cover - matplotlib always writes an <svg> root
        raise RuntimeError("matplotlib did not produce an <svg> element")
    text = _METADATA.sub("", text[start:], count=1)
    text = _prefix_ids(text, f"{key}-")
    root = _SVG_ROOT.match(text)
    assert root is not None  # text starts with "<svg"
    attrs = _SIZE_ATTR.sub("", root.group(0)[4:-1])
    new_root = (f'<svg{attrs} role="img" aria-label="{html.escape(label, quote=True)}" '
                f'preserveAspectRatio="xMidYMid meet">')
    return new_root + text[root.end():].rstrip() + "\n"


_ID = re.compile(r'\bid="([^"]+)"')
_ID_REF = re.compile(r'(href="#|url\(#)([^")]+)')


def _prefix_ids(svg: str, prefix: str) -> str:
    """Prefix every element id, and every reference to one, so inlined SVGs never collide.

    matplotlib names groups ``figure_1``, ``axes_1``, … in every file.
    """
    ids = set(_ID.findall(svg))
    svg = _ID.sub(lambda m: f'id="{prefix}{m.group(1)}"', svg)
    return _ID_REF.sub(lambda m: m.group(1) + (prefix + m.group(2) if m.group(2) in ids
                                               else m.group(2)), svg)


def decimate(t: np.ndarray, *ys: np.ndarray, max_points: int = 600
             ) -> tuple[np.ndarray, ...]:
    """Thin long series for plotting, keeping each bucket's minimum and maximum.

    Every y keeps its extremes per bucket of consecutive samples (so spikes and constraint
    violations stay visible); all series use the same sample indices: the union of the argmin
    and argmax of every series per bucket.

    Examples
    --------
    >>> t = np.arange(10_000.0); y = np.zeros(10_000); y[4321] = 5.0
    >>> tt, yy = decimate(t, y, max_points=100)
    >>> len(tt) <= 100, float(yy.max())
    (True, 5.0)
    """
    n = len(t)
    if n <= max_points or not ys:
        return (t, *ys)
    n_buckets = max(1, (max_points - 2) // (2 * len(ys)))
    size = math.ceil(n / n_buckets)
    n_buckets = math.ceil(n / size)
    offsets = np.arange(n_buckets) * size
    keep = [np.array([0, n - 1])]
    for y in ys:
        y2 = np.asarray(y, dtype=float)
        padded = np.full(n_buckets * size, np.nan)
        padded[:n] = np.where(np.isfinite(y2), y2, np.nan)
        blocks = padded.reshape(n_buckets, size)
        lo = np.where(np.isnan(blocks), np.inf, blocks).argmin(axis=1)
        hi = np.where(np.isnan(blocks), -np.inf, blocks).argmax(axis=1)
        keep += [offsets + lo, offsets + hi]
    idx = np.unique(np.clip(np.concatenate(keep), 0, n - 1))
    return (t[idx], *(np.asarray(y)[idx] for y in ys))


# --------------------------------------------------------------------------- poles


def poles_figure(tracking: np.ndarray, eso: np.ndarray, n_structural: int, *,
                 label: str) -> str:
    """Poles of A_ζ in the z-plane with the unit circle: full view and a zoom near z = 1.

    Tracking poles (eig A_r) are blue circles, ESO poles (eig A_e) red crosses, the structural
    zeros of A_ζ grey plus signs; a pole outside the unit circle is annotated with |z|.
    """
    tracking = np.asarray(tracking, dtype=complex)
    eso = np.asarray(eso, dtype=complex)
    all_poles = np.concatenate([tracking, eso])
    with _rc():
        fig = _new_figure(7.2, 3.7)
        ax1, ax2 = fig.subplots(1, 2)
        circle = np.exp(1j * np.linspace(0, 2 * np.pi, 721))
        for ax in (ax1, ax2):
            ax.plot(circle.real, circle.imag, color="0.4", lw=0.8, label="unit circle |z| = 1")
            ax.axhline(0, color="0.6", lw=0.5)
            ax.axvline(0, color="0.6", lw=0.5)
            ax.plot(tracking.real, tracking.imag, "o", mfc="none", mec="#1f77b4", ms=7, mew=1.4,
                    label="tracking poles eig(A_r)")
            ax.plot(eso.real, eso.imag, "x", color=BOUND_COLOUR, ms=7, mew=1.4,
                    label="ESO poles eig(A_e)")
            if n_structural:
                ax.plot(np.zeros(n_structural), np.zeros(n_structural), "+", color="0.45",
                        ms=7, mew=1.2, label=f"structural zeros (x{n_structural})")
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("Re z")
            ax.set_ylabel("Im z")
        lim = max(1.15, 1.1 * float(np.max(np.abs(all_poles))) if all_poles.size else 1.15)
        ax1.set_xlim(-lim, lim)
        ax1.set_ylim(-lim, lim)
        rho = float(np.max(np.abs(all_poles))) if all_poles.size else 0.0
        ax1.set_title(f"z-plane, spectral radius ρ(A_ζ) = {rho:.6f}")
        for z in all_poles:
            if abs(z) >= 1.0:
                ax1.annotate(f"|z| = {abs(z):.4f}", (z.real, z.imag), xytext=(4, 6),
                             textcoords="offset points", color=BOUND_COLOUR, fontsize=7)
        # zoom on the poles closest to the unit circle
        near = all_poles[np.abs(all_poles) >= 0.5 * rho] if all_poles.size else all_poles
        if near.size:
            cx, cy = float(np.mean(near.real)), float(np.mean(near.imag))
            half = max(float(np.max(np.abs(near.real - cx))), float(np.max(np.abs(near.imag - cy))))
            gap = abs(1.0 - rho)
            half = max(1.4 * half, 3.0 * gap, 1e-3)
            ax2.set_xlim(cx - half, cx + half)
            ax2.set_ylim(cy - half, cy + half)
            ax2.set_title(f"zoom on the slowest poles (1 − ρ = {1.0 - rho:.3g})")
        # one legend below both panels: inside the zoom it would cover the poles it shows
        handles, labels = ax1.get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False,
                   bbox_to_anchor=(0.5, 0.0))
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.22, top=0.9, wspace=0.3)
        return svg_string(fig, key="poles", label=label)


# --------------------------------------------------------------------------- tightening


def tightening_figure(row_names: Sequence[str], bounds: np.ndarray, phi: np.ndarray, *,
                      chi: np.ndarray, input_room: np.ndarray,
                      input_room_other: np.ndarray | None, other_label: str, u_max: float,
                      label: str) -> str:
    """φ_k(s) against the bound of every state row, and χ(s) with the input room, s = 0..Ts.

    Left: φ_k(s) / bound_k for every symmetric row |g_kᵀ ζ̂(s)| ≤ bound_k − φ_k(s), in percent
    on a log scale; the row is empty where its line reaches 100 %. Right: χ(s), the input room
    of this formulation (ū − (w̄d + hε3)/b0 − χ(s) in the sound form) and of the other one,
    against 0 and ū.
    """
    phi = np.asarray(phi, dtype=float)
    bounds = np.asarray(bounds, dtype=float)
    s = np.arange(phi.shape[0])
    with _rc():
        fig = _new_figure(7.2, 4.0)
        ax, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.35, 1.0]})
        used = 100.0 * phi / np.where(bounds > 0, bounds, np.nan)[None, :]
        colours = ("#1f77b4", "#17becf", "#d62728", "#ff7f0e", "#9467bd", "#8c564b",
                   "#e377c2", "#7f7f7f")
        markers = ("o", "s", "^", "v", "D", "<", ">", "x")
        for k, name in enumerate(row_names):
            y = np.where(used[:, k] > 0, used[:, k], np.nan)
            zero = not np.any(np.isfinite(y))
            ax.plot(s, y, marker=markers[k % 8], ms=3.5, color=colours[k % 8],
                    label=f"{name} (φ = 0)" if zero else name, ls="--" if k >= 5 else "-")
        ax.axhline(100.0, color=BOUND_COLOUR, lw=1.2, label="100 % = row empty")
        ax.set_yscale("log")
        finite = used[np.isfinite(used) & (used > 0)]
        lo = float(finite.min()) if finite.size else 1e-3
        ax.set_ylim(10 ** math.floor(math.log10(lo)), max(300.0, float(finite.max()) * 2
                                                          if finite.size else 300.0))
        _log_ticks(ax.yaxis)
        ax.set_xticks(s)
        ax.set_xlabel("prediction step s")
        ax.set_ylabel("φ_k(s) / bound_k  [%]")
        ax.set_title("state rows: share of each bound taken by the tightening")
        # legends below the axes, never over the data
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=3, fontsize=6.3,
                  frameon=False)
        room = np.asarray(input_room, dtype=float)
        ax2.plot(s, np.asarray(chi, dtype=float), "^-", color="#7f7f7f", ms=3.5, label="χ(s)")
        ax2.plot(s[1:], room[1:], "o-", color=SOUND_COLOUR, ms=3.5,
                 label="input room (this form)")
        if input_room_other is not None:
            other = np.asarray(input_room_other, dtype=float)
            ax2.plot(s[1:], other[1:], "s--", color=PAPER_COLOUR, ms=3.5, label=other_label)
        ax2.axhline(u_max, color="0.3", ls=":", lw=1.0, label="ū")
        ax2.axhline(0.0, color=BOUND_COLOUR, lw=1.2)
        ax2.set_xticks(s)
        _lean(ax2.yaxis)
        ax2.set_xlabel("prediction step s")
        ax2.set_title("input row [-]: room must stay > 0")
        # one column: two columns of these long labels are wider than the panel and were cut
        # at the figure's right edge
        ax2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=1, fontsize=6.3,
                   frameon=False)
        fig.subplots_adjust(left=0.085, right=0.985, bottom=0.33, top=0.92, wspace=0.22)
        return svg_string(fig, key="tightening", label=label)


def _lean(axis: Any, n: int = 5) -> None:
    """At most ``n`` major ticks, plain labels (drawing ticks dominates the figure time)."""
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(nbins=n))


def _log_ticks(axis: Any, n: int = 6) -> None:
    """Decade ticks with plain-text labels (no mathtext), no minor ticks."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    axis.set_major_locator(LogLocator(base=10, numticks=n))
    axis.set_minor_locator(NullLocator())
    axis.set_major_formatter(FuncFormatter(_decade_label))


def _decade_label(x: float, _pos: Any = None) -> str:
    if x <= 0 or not math.isfinite(x):
        return ""
    e = math.log10(x)
    if abs(e - round(e)) < 1e-9:
        e = int(round(e))
        return {0: "1", 1: "10", 2: "100", -1: "0.1", -2: "0.01"}.get(e, f"1e{e}")
    return f"{x:.2g}"


def _symlog_ticks(ax: Any, linthresh: float, max_ticks: int = 7) -> None:
    """Decade ticks of a symlog y axis, thinned to at most ``max_ticks`` (after plotting)."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    ys = [np.asarray(line.get_ydata(), dtype=float) for line in ax.lines]
    ys = [y[np.isfinite(y)] for y in ys]
    ys = [y for y in ys if y.size]
    hi = max((float(np.max(y)) for y in ys), default=linthresh)
    lo = min((float(np.min(y)) for y in ys), default=-linthresh)
    d0 = math.floor(math.log10(linthresh))

    def decades(v: float) -> list[int]:
        return list(range(d0, math.ceil(math.log10(v)) + 1)) if v > linthresh else []

    pos, neg = decades(hi), decades(-lo)
    step = max(1, math.ceil((len(pos) + len(neg) + 1) / max_ticks))
    ticks = [0.0] + [10.0**e for e in pos[::-1][::step]] + [-(10.0**e) for e in neg[::-1][::step]]
    ax.yaxis.set_major_locator(FixedLocator(sorted(ticks)))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(
        lambda x, _p=None: "0" if x == 0 else ("−" if x < 0 else "") + _decade_label(abs(x))))


# --------------------------------------------------------------------------- terminal sets


@dataclass(frozen=True)
class SetProjection:
    """A polytope's projection onto two coordinates, ready to draw."""

    label: str
    status: str  # "ok", or what is drawn instead of the set ("empty", "unbounded", ...)
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    colour: str = SOUND_COLOUR


@dataclass(frozen=True)
class Plane:
    """One panel of the terminal-set figure."""

    xlabel: str
    ylabel: str
    projections: tuple[SetProjection, ...]
    box: tuple[float, float] | None = None  # untightened bounds (x, y), drawn for context


def terminal_figure(planes: Sequence[Plane], *, label: str) -> str:
    """2-D projections of the terminal sets (one panel per coordinate pair)."""
    from matplotlib.patches import Polygon, Rectangle

    with _rc():
        fig = _new_figure(7.2, 3.5)
        axes = np.atleast_1d(fig.subplots(1, len(planes))).ravel()
        for ax, plane in zip(axes, planes, strict=True):
            xs: list[float] = []
            ys: list[float] = []
            notes = []
            if plane.box is not None:
                bx, by = plane.box
                ax.add_patch(Rectangle((-bx, -by), 2 * bx, 2 * by, fill=False, ls=":",
                                       ec="0.45", lw=0.9, label="constraint box"))
            for proj in plane.projections:
                if proj.status != "ok" or len(proj.vertices) == 0:
                    notes.append(f"{proj.label}: {proj.status}")
                    ax.plot([], [], color=proj.colour, label=f"{proj.label} ({proj.status})")
                    continue
                v = proj.vertices
                ax.add_patch(Polygon(v, closed=True, fc=proj.colour, ec="none",
                                     alpha=0.12 if proj.colour == PAPER_COLOUR else 0.3))
                ax.add_patch(Polygon(v, closed=True, fill=False, ec=proj.colour, lw=1.3,
                                     label=proj.label))
                xs += list(v[:, 0])
                ys += list(v[:, 1])
            if xs:
                # frame the sets (not the box, which may be far larger)
                xr = max(max(abs(x) for x in xs), 1e-12)
                yr = max(max(abs(y) for y in ys), 1e-12)
                ax.set_xlim(-1.15 * xr, 1.15 * xr)
                ax.set_ylim(-1.15 * yr, 1.15 * yr)
            elif plane.box is not None:
                ax.set_xlim(-1.15 * plane.box[0], 1.15 * plane.box[0])
                ax.set_ylim(-1.15 * plane.box[1], 1.15 * plane.box[1])
            if notes:
                ax.text(0.5, 0.04, "\n".join(notes), transform=ax.transAxes, ha="center",
                        va="bottom", fontsize=6.5, color=BOUND_COLOUR)
            ax.set_xlabel(plane.xlabel)
            ax.set_ylabel(plane.ylabel)
            ax.ticklabel_format(style="sci", scilimits=(-2, 3))
        # the legend below the panels, never over a set
        axes[0].legend(loc="upper center", bbox_to_anchor=(1.1, -0.17), ncol=4, fontsize=6,
                       frameon=False)
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.25, top=0.95, wspace=0.3)
        return svg_string(fig, key="terminal", label=label)


# --------------------------------------------------------------------------- bound


def bound_figure(items: Sequence[tuple[str, float | None, str]], *, vacuous: bool | None,
                 label: str) -> str:
    """Horizontal bars on a log scale: certified bound vs constraint box, requirement, sims.

    ``items`` are (text, value, kind) with kind in {"bound", "box", "requirement", "sim",
    "local"} ("local": the local bound of docs/derivation.md §15);
    a value of None (unbounded) is drawn as an arrow to the right edge.
    """
    colours = {"bound": BOUND_COLOUR, "box": "0.45", "requirement": REQUIREMENT_COLOUR,
               "sim": "#1f77b4", "local": LOCAL_COLOUR}
    finite = [v for _, v, _ in items if v is not None and v > 0 and math.isfinite(v)]
    lo = min(finite) if finite else 1e-3
    hi = max(finite) if finite else 1.0
    lo, hi = 10 ** math.floor(math.log10(lo) - 0.5), 10 ** math.ceil(math.log10(hi) + 0.5)
    with _rc():
        fig = _new_figure(7.2, 0.4 * len(items) + 1.0)
        ax = fig.subplots()
        ypos = np.arange(len(items))[::-1]
        for y, (_text, value, kind) in zip(ypos, items, strict=True):
            c = colours.get(kind, "0.3")
            if value is None or not math.isfinite(value):
                ax.annotate("", xy=(hi, y), xytext=(lo, y),
                            arrowprops={"arrowstyle": "->", "color": c, "lw": 2})
                ax.text(lo * 1.3, y + 0.18, "unbounded", color=c, fontsize=7)
            elif value > 0:
                ax.barh(y, value - lo, left=lo, color=c, alpha=0.75, height=0.55)
                ax.text(value * 1.15, y, f"{value:.3g} rad", va="center", fontsize=7)
        ax.set_yticks(ypos)
        ax.set_yticklabels([t for t, _, _ in items])
        ax.set_xscale("log")
        ax.set_xlim(lo, hi * 10)
        _log_ticks(ax.xaxis, n=8)
        ax.set_xlabel("tracking error ‖e_s‖ [rad] (log scale)")
        box = [v for _, v, k in items if k == "box" and v]
        if box:
            ax.axvline(box[0], color="0.45", ls="--", lw=1.0)
        ax.grid(True, axis="x", which="major")
        ax.grid(False, axis="y")
        if vacuous:
            ax.set_title("certified bound exceeds the constraint box: VACUOUS\n"
                         "(it proves boundedness, not tracking performance)",
                         color=BOUND_COLOUR, fontsize=8)
        elif vacuous is not None:
            ax.set_title("certified bound lies inside the constraint box")
        height = 0.4 * len(items) + 1.0
        longest = max((len(name) for name, _, _ in items), default=10)
        left = min(0.45, max(0.25, 0.0105 * longest + 0.02))  # room for the longest label
        fig.subplots_adjust(left=left, right=0.97, bottom=0.5 / height,
                            top=1 - 0.45 / height)
        return svg_string(fig, key="bound", label=label)


# --------------------------------------------------------------------------- scenarios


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



def cost_figure(groups: Sequence[tuple[str, Sequence[tuple[str, float]]]], *,
                label: str) -> str:
    """The paper's cost J per controller (its Fig. 3d), grouped by scenario.

    ``groups`` are (scenario label, [(controller, J), …]). A log axis is used when the costs
    span more than a factor of 30.
    """
    values = [v for _, runs in groups for _, v in runs if v is not None and math.isfinite(v)]
    with _rc():
        fig = _new_figure(7.2, 2.6)
        ax = fig.subplots()
        controllers = list(dict.fromkeys(c for _, runs in groups for c, _ in runs))
        width = 0.8 / max(len(controllers), 1)
        positive = [v for v in values if v > 0]
        log = bool(positive) and max(positive) / min(positive) > 30
        for k, ctrl in enumerate(controllers):
            colour, name = controller_style(ctrl, k)
            xs, ys = [], []
            for g, (_, runs) in enumerate(groups):
                for c, v in runs:
                    if c == ctrl and v is not None and math.isfinite(v):
                        xs.append(g + (k - (len(controllers) - 1) / 2) * width)
                        ys.append(v)
            bars = ax.bar(xs, ys, width=width * 0.92, color=colour, label=name)
            for bar, v in zip(bars, ys, strict=True):
                ax.annotate(f"{v:.4g}", (bar.get_x() + bar.get_width() / 2, v),
                            xytext=(0, 1.5), textcoords="offset points", ha="center",
                            fontsize=6.3)
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels([g for g, _ in groups])
        ax.set_xlim(-0.5, len(groups) - 0.5)
        if log:
            ax.set_yscale("log")
            lo, hi = min(positive), max(positive)
            ax.set_ylim(10 ** math.floor(math.log10(lo / 2)), hi * 4)
            _log_ticks(ax.yaxis)
        elif values:
            ax.set_ylim(0, max(values) * 1.35 if max(values) > 0 else 1.0)
            _lean(ax.yaxis, 4)
        ax.grid(False, axis="x")
        ax.set_ylabel("J (log scale)" if log else "J")
        ax.set_title("paper's cost J = ∫ |θ − v0|² + 0.01 u² dt per controller (Fig. 3d)",
                     loc="right")
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=6.5,
                  ncol=len(controllers), frameon=False, borderaxespad=0.2)
        fig.subplots_adjust(left=0.09, right=0.985, bottom=0.12, top=0.8)
        return svg_string(fig, key="costs", label=label)


def falsification_figure(series: Sequence[tuple[str, Sequence[float]]], *, label: str
                         ) -> str | None:
    """The lowest normalised margin reached over the evaluations of each search (a step
    line per search: falsifier, Monte Carlo baseline), with the line 0 where a check fails.

    ``series`` are (search label, lowest margin after each evaluation; inf before the first
    evaluation inside the envelope). None when no search has a finite value.
    """
    lines = []
    for name, ys in series:
        y = np.asarray(ys, dtype=float)
        if y.size and np.isfinite(y).any():
            lines.append((name, np.arange(1, y.size + 1, dtype=float), y))
    if not lines:
        return None
    colours = (SOUND_COLOUR, "#ff7f0e", "#2ca02c")
    with _rc():
        fig = _new_figure(7.2, 2.6)
        ax = fig.subplots()
        for k, (name, x, y) in enumerate(lines):
            ok = np.isfinite(y)
            ax.step(x[ok], y[ok], where="post", color=colours[k % len(colours)], label=name)
        ax.axhline(0.0, color=BOUND_COLOUR, lw=0.8, ls="--", label="0: a check fails")
        ax.set_xlabel("evaluations")
        ax.set_ylabel("lowest margin")
        ax.set_title("lowest normalised margin of the targeted checks over evaluations",
                     loc="right")
        ax.legend(loc="upper right", fontsize=6.5, frameon=False)
        fig.subplots_adjust(left=0.09, right=0.985, bottom=0.17, top=0.88)
        return svg_string(fig, key="falsification", label=label)


def _has_data(ax: Any) -> bool:
    """Whether any line of ``ax`` has a finite point (drawable on its scale)."""
    log = ax.get_yscale() == "log"
    for line in ax.lines:
        y = np.asarray(line.get_ydata(), dtype=float)
        ok = np.isfinite(y) & (y > 0) if log else np.isfinite(y)
        if np.any(ok):
            return True
    return False


def _fit_log(ax: Any, extra: Sequence[float] = (), headroom: float = 0.3) -> None:
    """Decade ticks and limits covering the lines and the reference values."""
    vals = [v for v in extra if v and v > 0 and math.isfinite(v)]
    for line in ax.lines:
        y = np.asarray(line.get_ydata(), dtype=float)
        y = y[np.isfinite(y) & (y > 0)]
        if y.size:
            vals += [float(y.min()), float(y.max())]
    if vals:
        lo, hi = min(vals), max(vals)
        lo = max(lo, hi * 1e-12)
        ax.set_ylim(10 ** math.floor(math.log10(lo)),
                    10 ** math.ceil(math.log10(hi) + headroom))
    _log_ticks(ax.yaxis)


def _rc() -> Any:
    import matplotlib

    return matplotlib.rc_context(_RC)
