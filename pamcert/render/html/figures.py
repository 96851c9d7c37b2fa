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
The scenario figure (the closed-loop traces) is in :mod:`pamcert.render.html.scenario_figure`,
drawn with the helpers here. No string from a design file is ever put into a figure (names go
into the HTML, where they are escaped); the labels here are fixed texts and numbers.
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
    "Plane",
    "SetProjection",
    "bound_figure",
    "controller_style",
    "cost_figure",
    "falsification_figure",
    "decimate",
    "poles_figure",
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
