"""``DIR/sweep.html``: the map of a sweep, one self-contained file (inline SVG, no scripts).

Sections: a summary (points, verdicts, errors); heatmaps over the first two axes — the
verdict, with the first failing check as the category of a failing point, then each margin
as a colour scale with a legend and its unit — with the base design and the paper's Table 2
and Table 3 designs marked where they fall; the best certified design per objective
(:mod:`pamcert.sweep.objectives`); a Pareto plot of two metrics over the certified points.

Table 2 and 3 give raw gains, not bandwidths: on (ω_c, ω_o) axes they are placed at the
bandwidths their k1 and β1 imply, ω_c = √(k1 b0) and ω_o = β1/3 (docs/derivation.md §16
explains why they are far from any bandwidth design).

Examples
--------
>>> _colour_diverging(0.0, 1.0)
'rgb(247,247,247)'
"""

from __future__ import annotations

import html
import math
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from pamcert.design.loader import nominal_b0
from pamcert.sweep.objectives import OBJECTIVES, best_row, objective_value
from pamcert.sweep.spec import Axis, SweepSpec

__all__ = ["AXIS_SYMBOLS", "MARGIN_MAPS", "MARK_SHAPES", "MIN_MAP_WIDTH", "PAPER_DESIGNS",
           "axis_label", "column_label", "pareto_front", "render_sweep_html"]

#: The paper's gain tables (Xu et al. 2025): name -> (k, β).
PAPER_DESIGNS = {"Table 2": ((70.0, 10.0), (150.0, 550.0, 100.0)),
                 "Table 3": ((130.0, 10.0), (150.0, 550.0, 100.0))}

#: Heatmaps after the verdict: column, title, unit, kind ("diverging" around 0, or "log"),
#: and the factor from the column's value to the unit shown (100 for a fraction shown in %).
MARGIN_MAPS = (
    ("room_min", "smallest room", "%", "diverging", 100.0),
    ("margin.model.stability", "stability margin 1 − ρ(A_ζ)", "—", "diverging", 1.0),
    ("margin.terminal.sound", "terminal set: Chebyshev radius", "% of the tightened set's",
     "diverging", 100.0),
    ("sigma", "ultimate bound σ (§8)", "‖ζ‖²_P", "log", 1.0),
    ("local_bound", "local bound |θ − v1|, settled step (§15)", "rad", "log", 1.0),
    ("sim_max_tracking_error", "simulated max tracking error", "rad", "log", 1.0),
    ("sim_tv_u", "total variation of u after the settle time", "1/s", "log", 1.0),
)

#: How an axis is named on a map: the paper's symbol, then the unit in brackets.
AXIS_SYMBOLS = {"gains.omega_c": "ω_c", "gains.omega_o": "ω_o", "sampling.T": "T",
                "mpc.horizon": "Ts", "constraints.u_max": "ū", "constraints.w_max": "w̄d",
                "constraints.dw_max": "Δ̄d"}

#: Marker shape per marked design (the base, the paper's Table 2 and Table 3): distinct
#: shapes, so the two paper designs, which sit close together, are told apart without labels.
MARK_SHAPES = {"Table 2": "square", "Table 3": "triangle"}


def column_label(column: str) -> tuple[str, float]:
    """(label with unit, factor from the stored value to the unit shown) of a result column.

    Examples
    --------
    >>> column_label("room_min")
    ('smallest room [%]', 100.0)
    >>> column_label("sim_tv_u")
    ('total variation of u after the settle time [1/s]', 1.0)
    >>> column_label("my_metric")
    ('my_metric', 1.0)
    """
    for col, title, unit, _kind, factor in MARGIN_MAPS:
        if col == column:
            return (f"{title} [{unit}]" if unit != "—" else title), factor
    return column, 1.0


def axis_label(axis: Axis) -> str:
    """``ω_c [rad/s]`` — an axis's symbol and unit (its key when it has no symbol).

    Examples
    --------
    >>> from pamcert.sweep.spec import Axis
    >>> axis_label(Axis("gains.omega_c", (1.0, 2.0), unit="rad/s"))
    'ω_c [rad/s]'
    >>> axis_label(Axis("mpc.R", (1.0, 2.0)))
    'mpc.R'
    """
    name = AXIS_SYMBOLS.get(axis.key, axis.key)
    return f"{name} [{axis.unit}]" if axis.unit else name


_CATEGORY_COLOURS = ("#d62728", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#bcbd22",
                     "#17becf", "#7f7f7f", "#aec7e8", "#ffbb78")
_CERTIFIED = "#2ca02c"
_INVALID = "#c7c7c7"
_MISSING = "#ffffff"

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:24px;color:#222;
max-width:1200px}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;font-size:.9em}td,th{border:1px solid #ddd;padding:3px 8px;
text-align:left}th{background:#f4f4f4}.num{text-align:right;font-variant-numeric:tabular-nums}
figure{display:inline-block;margin:8px 16px 16px 0;vertical-align:top}
figcaption{font-size:.85em;max-width:520px}.note{color:#555;font-size:.9em}
svg text{font-family:inherit}
"""


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "—"
        return f"{x:.{digits}g}"
    return str(x)


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _colour_diverging(v: float, vmax: float) -> str:
    """Red (negative) – near-white (0) – green (positive), |v| scaled by vmax."""
    t = max(-1.0, min(1.0, v / vmax)) if vmax > 0 else 0.0
    lo, mid, hi = (202, 0, 32), (247, 247, 247), (26, 150, 65)
    a, b = (mid, lo) if t < 0 else (mid, hi)
    s = abs(t)
    return "rgb({},{},{})".format(*(round(a[i] + (b[i] - a[i]) * s) for i in range(3)))


def _colour_sequential(t: float) -> str:
    """Light yellow (0) → dark blue (1)."""
    t = max(0.0, min(1.0, t))
    stops = ((255, 255, 204), (65, 182, 196), (37, 52, 148))
    if t < 0.5:
        a, b, s = stops[0], stops[1], t * 2
    else:
        a, b, s = stops[1], stops[2], (t - 0.5) * 2
    return "rgb({},{},{})".format(*(round(a[i] + (b[i] - a[i]) * s) for i in range(3)))


def _axis_number(axis: Axis, written: Any) -> Any:
    for v in axis.values:
        if axis.written(v) == written or v == written:
            return v
    return None


def _position(axis: Axis, value: float) -> float | None:
    """Fractional cell index of ``value`` on a numeric axis (interpolated; may be off-grid)."""
    vals = axis.values
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
        return None
    if len(vals) == 1:
        return 0.0
    log = axis.scale == "log" and value > 0 and all(v > 0 for v in vals)
    f = (lambda x: math.log(x)) if log else (lambda x: float(x))
    xs = [f(v) for v in vals]
    x = f(value)
    for i in range(len(xs) - 1):
        if (xs[i] - x) * (xs[i + 1] - x) <= 0 and xs[i + 1] != xs[i]:
            return i + (x - xs[i]) / (xs[i + 1] - xs[i])
    # outside: extrapolate from the nearest end
    if (x - xs[0]) * (xs[-1] - xs[0]) < 0:
        return (x - xs[0]) / (xs[1] - xs[0])
    return len(xs) - 1 + (x - xs[-1]) / (xs[-1] - xs[-2])


def _marks(spec: SweepSpec, base: Any, b0: float | None) -> list[tuple[str, dict[str, float]]]:
    """Designs to mark: the base and, on gains bandwidth axes, the paper's Tables 2 and 3."""
    out = []
    g = base.gains
    coords: dict[str, float] = {}
    keys = {a.key for a in spec.axes}
    if g.omega_c is not None:
        coords["gains.omega_c"] = g.omega_c
    elif b0:
        coords["gains.omega_c"] = math.sqrt(max(float(g.k[0]) * b0, 0.0))
    coords["gains.omega_o"] = g.omega_o if g.omega_o is not None else float(g.beta[0]) / 3
    simple = {"sampling.T": base.T, "mpc.horizon": base.mpc.horizon}
    coords.update({k: v for k, v in simple.items() if k in keys})
    out.append((f"base ({base.name})", coords))
    if b0 and {"gains.omega_c", "gains.omega_o"} & keys:
        for name, (k, beta) in PAPER_DESIGNS.items():
            out.append((name, {"gains.omega_c": math.sqrt(k[0] * b0),
                               "gains.omega_o": beta[0] / 3}))
    return out


class _Grid:
    """The rows placed on the cells of the first two axes (other axes: their first value)."""

    def __init__(self, spec: SweepSpec, rows: Sequence[Mapping[str, Any]]):
        self.ax = spec.axes[0]
        self.ay = spec.axes[1] if len(spec.axes) > 1 else None
        self.fixed = {a.key: a.values[0] for a in spec.axes[2:]}
        self.cells: dict[tuple[int, int], Mapping[str, Any]] = {}
        xi = {v: i for i, v in enumerate(self.ax.values)} if _hashable(self.ax.values) else {}
        yi = ({v: i for i, v in enumerate(self.ay.values)}
              if self.ay is not None and _hashable(self.ay.values) else {})
        for r in rows:
            if any(_axis_number(a, r.get(a.key)) != self.fixed[a.key] for a in spec.axes[2:]):
                continue
            x = _axis_number(self.ax, r.get(self.ax.key))
            y = _axis_number(self.ay, r.get(self.ay.key)) if self.ay is not None else 0
            if x in xi and (self.ay is None or y in yi):
                self.cells[(xi[x], yi[y] if self.ay is not None else 0)] = r

    @property
    def nx(self) -> int:
        return len(self.ax.values)

    @property
    def ny(self) -> int:
        return len(self.ay.values) if self.ay is not None else 1


def _hashable(vals: Sequence[Any]) -> bool:
    try:
        hash(tuple(vals))
    except TypeError:
        return False
    return True


_CELL, _LEFT, _TOP, _BOTTOM, _RIGHT = 26, 78, 10, 46, 12
MIN_MAP_WIDTH = 480
"""Smallest width of a map [px]: cells grow until the map is at least this wide."""


def _marker(shape: str, cx: float, cy: float) -> str:
    """An open marker (circle, square or triangle) of radius ~5 px centred at (cx, cy); paths,
    not rects, so a map's cells stay its only rects."""
    style = 'fill="none" stroke="#000" stroke-width="2"'
    if shape == "square":
        return (f'<path d="M{cx - 4.5:.1f} {cy - 4.5:.1f}h9v9h-9z" {style}/>')
    if shape == "triangle":
        return (f'<path d="M{cx:.1f} {cy - 6:.1f}L{cx + 5.5:.1f} {cy + 4:.1f}'
                f'H{cx - 5.5:.1f}z" {style}/>')
    return f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="5" {style}/>'


def _heatmap_svg(grid: _Grid, colour_of, title: str, marks, legend: str) -> str:
    cell = max(10, min(_CELL, 520 // max(grid.nx, 1)))
    cell = max(cell, math.ceil((MIN_MAP_WIDTH - _LEFT - _RIGHT) / max(grid.nx, 1)))
    w = _LEFT + grid.nx * cell + _RIGHT
    h = _TOP + grid.ny * cell + _BOTTOM
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" class="heatmap" width="{w}" '
             f'height="{h}" viewBox="0 0 {w} {h}" role="img" aria-label="{_esc(title)}">']
    for (i, j), r in grid.cells.items():
        colour, tip = colour_of(r)
        x = _LEFT + i * cell
        y = _TOP + (grid.ny - 1 - j) * cell
        parts.append(f'<rect x="{x}" y="{y}" width="{cell}" height="{cell}" fill="{colour}" '
                     f'stroke="#fff" stroke-width="0.5"><title>{_esc(tip)}</title></rect>')
    step_x = max(1, math.ceil(grid.nx * 38 / max(grid.nx * cell, 1)))  # ≥ 38 px per label
    for i, v in enumerate(grid.ax.values):
        if i % step_x == 0 or (i == grid.nx - 1 and i % step_x >= step_x / 2):
            parts.append(f'<text x="{_LEFT + (i + 0.5) * cell}" y="{_TOP + grid.ny * cell + 14}"'
                         f' font-size="10" text-anchor="middle">{_esc(_fmt(v, 3))}</text>')
    parts.append(f'<text x="{_LEFT + grid.nx * cell / 2}" y="{h - 8}" font-size="12" '
                 f'text-anchor="middle">{_esc(axis_label(grid.ax))}</text>')
    if grid.ay is not None:
        step_y = max(1, math.ceil(grid.ny * 14 / max(grid.ny * cell, 1)))
        for j, v in enumerate(grid.ay.values):
            if j % step_y == 0 or j == grid.ny - 1:
                y = _TOP + (grid.ny - 1 - j + 0.5) * cell + 3
                parts.append(f'<text x="{_LEFT - 4}" y="{y}" font-size="10" '
                             f'text-anchor="end">{_esc(_fmt(v, 3))}</text>')
        parts.append(f'<text x="14" y="{_TOP + grid.ny * cell / 2}" font-size="12" '
                     f'text-anchor="middle" transform="rotate(-90 14 '
                     f'{_TOP + grid.ny * cell / 2})">{_esc(axis_label(grid.ay))}</text>')
    for n_mark, (name, coords) in enumerate(marks):
        px = coords.get(grid.ax.key)
        py = coords.get(grid.ay.key) if grid.ay is not None else 0.0
        if px is None or py is None:
            continue
        fx = _position(grid.ax, px)
        fy = _position(grid.ay, py) if grid.ay is not None else 0.0
        if fx is None or fy is None:
            continue
        off = not (-0.5 <= fx <= grid.nx - 0.5 and -0.5 <= fy <= grid.ny - 0.5)
        fx = min(max(fx, -0.5), grid.nx - 0.5)
        fy = min(max(fy, -0.5), grid.ny - 0.5)
        cx = _LEFT + (fx + 0.5) * cell
        cy = _TOP + (grid.ny - 1 - fy + 0.5) * cell
        label = name + (" (off the map)" if off else "")
        # the label on the side with room (never cut at the map's edge), alternating above
        # and below so that neighbouring marks stay legible
        right_side = cx < _LEFT + grid.nx * cell / 2
        dy = -7 if n_mark % 2 == 0 else 16
        ty = min(max(cy + dy, _TOP + 11), _TOP + grid.ny * cell - 2)
        tx, anchor = (cx + 8, "start") if right_side else (cx - 8, "end")
        shape = MARK_SHAPES.get(name, "circle")
        parts.append(f'<g class="mark" data-shape="{shape}">{_marker(shape, cx, cy)}'
                     f'<text x="{tx:.1f}" y="{ty:.1f}" '
                     f'text-anchor="{anchor}" font-size="11" font-weight="bold" fill="#000" '
                     f'stroke="#fff" stroke-width="3" paint-order="stroke">{_esc(label)}'
                     f'</text><title>{_esc(label)} at {_esc(_fmt(px))}, {_esc(_fmt(py))}'
                     f'</title></g>')
    parts.append("</svg>")
    return (f'<figure><figcaption><b>{_esc(title)}</b></figcaption>{"".join(parts)}'
            f'<div class="legend">{legend}</div></figure>')


def _swatch(colour: str, text: str) -> str:
    return (f'<span style="display:inline-block;margin-right:10px"><span style="display:'
            f'inline-block;width:12px;height:12px;background:{colour};border:1px solid #999;'
            f'vertical-align:middle"></span> {_esc(text)}</span>')


def _verdict_map(grid: _Grid, marks) -> tuple[str, dict[str, str]]:
    cats: Counter[str] = Counter()
    for r in grid.cells.values():
        cats[_category(r)] += 1
    fails = [c for c, _ in cats.most_common() if c not in ("certified", "invalid design")]
    colours = {"certified": _CERTIFIED, "invalid design": _INVALID}
    for i, c in enumerate(fails):
        colours[c] = _CATEGORY_COLOURS[i % len(_CATEGORY_COLOURS)]

    def colour_of(r):
        c = _category(r)
        return colours[c], f"{_point_text(grid, r)}: {c}"

    legend = "".join(_swatch(colours[c], f"{c} ({cats[c]})") for c in colours if c in cats)
    return _heatmap_svg(grid, colour_of, "verdict (a failing point: its first failing check)",
                        marks, legend), colours


def _category(r: Mapping[str, Any]) -> str:
    if r.get("status") == "error":
        return "invalid design"
    if r.get("verdict") == "certified":
        return "certified"
    return r.get("first_failing") or str(r.get("verdict"))


def _point_text(grid: _Grid, r: Mapping[str, Any]) -> str:
    keys = [grid.ax.key] + ([grid.ay.key] if grid.ay is not None else [])
    return ", ".join(f"{k} = {r.get(k)}" for k in keys)


def _margin_map(grid: _Grid, column: str, title: str, unit: str, kind: str, marks,
                factor: float = 1.0) -> str:
    vals = [r.get(column) for r in grid.cells.values()]
    nums = [float(v) * factor for v in vals
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)]
    if kind == "log":
        nums = [math.log10(v) for v in nums if v > 0]
    if not nums:
        return ""
    lo, hi = min(nums), max(nums)
    # each sign on its own scale: one badly violated point must not wash out the others
    pos, neg = max(hi, 0.0), max(-lo, 0.0)
    shown = f" {unit}" if unit not in ("", "—") else ""

    def diverging(v: float) -> str:
        return _colour_diverging(v, pos) if v >= 0 else _colour_diverging(v, neg)

    def colour_of(r):
        v = r.get(column)
        if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v) or (
                kind == "log" and v <= 0):
            return _MISSING, f"{_point_text(grid, r)}: {column} not defined"
        v = float(v) * factor
        tip = f"{_point_text(grid, r)}: {column} = {_fmt(v)}{shown}"
        if kind == "log":
            t = (math.log10(v) - lo) / (hi - lo) if hi > lo else 0.5
            return _colour_sequential(t), tip
        return diverging(v), tip

    if kind == "log":  # the legend in the quantity's own unit; the colours are logarithmic
        legend = (_swatch(_colour_sequential(0), f"{_fmt(10 ** lo, 3)}{shown}")
                  + _swatch(_colour_sequential(0.5), f"{_fmt(10 ** ((lo + hi) / 2), 3)}{shown}")
                  + _swatch(_colour_sequential(1), f"{_fmt(10 ** hi, 3)}{shown}")
                  + _swatch(_MISSING, "not defined")
                  + f"<br>log colour scale; column {_esc(column)}")
    else:
        legend = ((_swatch(diverging(-neg), f"{_fmt(-neg, 3)}{shown} (violated)") if neg
                   else "")
                  + _swatch(diverging(0.0), "0")
                  + (_swatch(diverging(pos), f"{_fmt(pos, 3)}{shown} (holds)") if pos else "")
                  + _swatch(_MISSING, "not defined")
                  + f"<br>positive = holds by that much; column {_esc(column)}"
                  + (" = min(sets.state_nonempty, sets.input_nonempty)"
                     if column == "room_min" else ""))
    return _heatmap_svg(grid, colour_of, f"{title} [{unit}]", marks, legend)


def pareto_front(points: Sequence[tuple[float, float]], *, maximise_x: bool = True,
                 minimise_y: bool = True) -> list[int]:
    """Indices of the non-dominated points (x maximised, y minimised by default).

    Examples
    --------
    >>> pareto_front([(1, 1), (2, 2), (0.5, 3), (2, 1)])
    [3]
    >>> sorted(pareto_front([(1, 1), (2, 2), (0.5, 0.5)]))
    [0, 1, 2]
    """
    sx = 1 if maximise_x else -1
    sy = 1 if minimise_y else -1
    out = []
    for i, (x, y) in enumerate(points):
        dominated = any((sx * x2 >= sx * x and sy * y2 <= sy * y)
                        and (sx * x2 > sx * x or sy * y2 < sy * y)
                        for j, (x2, y2) in enumerate(points) if j != i)
        if not dominated:
            out.append(i)
    return out


def _pareto_svg(rows: Sequence[Mapping[str, Any]], xcol: str, ycol: str) -> str:
    xlabel, xfactor = column_label(xcol)
    ylabel, yfactor = column_label(ycol)
    pts, keep = [], []
    for r in rows:
        x, y = r.get(xcol), r.get(ycol)
        if (r.get("verdict") == "certified" and isinstance(x, int | float)
                and isinstance(y, int | float) and math.isfinite(x) and math.isfinite(y)
                and y > 0):
            pts.append((xfactor * float(x), yfactor * float(y)))
            keep.append(r)
    if len(pts) < 1:
        return (f'<p class="note">No certified point has both {_esc(xcol)} and '
                f'{_esc(ycol)}: no Pareto plot.</p>')
    front = set(pareto_front(pts))
    w, h, left, bottom, top, right = 560, 360, 70, 44, 10, 10
    xs = [p[0] for p in pts]
    ys = [math.log10(p[1]) for p in pts]
    x0, x1 = min(xs), max(xs)
    y0, y1 = min(ys), max(ys)
    if x1 == x0:
        x0, x1 = x0 - 0.5, x1 + 0.5
    if y1 == y0:
        y0, y1 = y0 - 0.5, y1 + 0.5

    def X(x: float) -> float:
        return left + (x - x0) / (x1 - x0) * (w - left - right)

    def Y(y: float) -> float:
        return top + (1 - (y - y0) / (y1 - y0)) * (h - top - bottom)

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" class="pareto" width="{w}" '
             f'height="{h}" viewBox="0 0 {w} {h}" role="img" aria-label="Pareto plot">',
             f'<rect x="{left}" y="{top}" width="{w - left - right}" '
             f'height="{h - top - bottom}" fill="none" stroke="#999"/>']
    for i, ((x, _y), ly, r) in enumerate(zip(pts, ys, keep, strict=True)):
        on = i in front
        parts.append(f'<circle cx="{X(x):.1f}" cy="{Y(ly):.1f}" r="{4 if on else 2.5}" '
                     f'fill="{"#d62728" if on else "#1f77b4"}" fill-opacity="0.8">'
                     f'<title>{_esc(r.get("overrides"))}: {_esc(xlabel)} = {_fmt(x)}, '
                     f'{_esc(ylabel)} = {_fmt(10 ** ly)}</title></circle>')
    for k in range(5):
        xv = x0 + (x1 - x0) * k / 4
        yv = y0 + (y1 - y0) * k / 4
        parts.append(f'<text x="{X(xv):.1f}" y="{h - bottom + 14}" font-size="10" '
                     f'text-anchor="middle">{_fmt(xv, 3)}</text>')
        parts.append(f'<text x="{left - 4}" y="{Y(yv) + 3:.1f}" font-size="10" '
                     f'text-anchor="end">{_fmt(10 ** yv, 3)}</text>')
    parts.append(f'<text x="{(left + w - right) / 2}" y="{h - 8}" font-size="12" '
                 f'text-anchor="middle">{_esc(xlabel)} (larger is better)</text>')
    parts.append(f'<text x="12" y="{h / 2}" font-size="12" text-anchor="middle" '
                 f'transform="rotate(-90 12 {h / 2})">{_esc(ylabel)} (log; smaller is better)'
                 f'</text></svg>')
    legend = (_swatch("#d62728", f"Pareto-optimal ({len(front)})")
              + _swatch("#1f77b4", f"other certified points ({len(pts) - len(front)})"))
    return (f'<figure><figcaption><b>Pareto plot: {_esc(xlabel)} against {_esc(ylabel)}</b> '
            f'over the certified points (columns {_esc(xcol)}, {_esc(ycol)})</figcaption>'
            f'{"".join(parts)}<div class="legend">{legend}</div></figure>')


def _best_table(spec: SweepSpec, rows: Sequence[Mapping[str, Any]]) -> str:
    keys = [a.key for a in spec.axes]
    head = "".join(f"<th>{_esc(k)}</th>" for k in keys)
    out = [f"<table><tr><th>objective</th><th>value</th>{head}<th>k</th><th>β</th></tr>"]
    for name, obj in OBJECTIVES.items():
        r = best_row(rows, obj)
        if r is None:
            why = ("no simulation in this sweep (simulate = true)" if obj.needs_simulation
                   and not spec.simulate else "no certified point")
            out.append(f"<tr><td>{_esc(name)}: {_esc(obj.label)}</td>"
                       f"<td colspan='{len(keys) + 3}'>{_esc(why)}</td></tr>")
            continue
        v = objective_value(r, obj)
        cells = "".join(f"<td class='num'>{_esc(r.get(k))}</td>" for k in keys)
        k = f"({_fmt(r.get('k1'))}, {_fmt(r.get('k2'))})"
        b = f"({_fmt(r.get('beta1'))}, {_fmt(r.get('beta2'))}, {_fmt(r.get('beta3'))})"
        out.append(f"<tr><td>{_esc(name)}: {_esc(obj.label)}</td><td class='num'>"
                   f"{_esc(_fmt(v))} {_esc(obj.unit)}</td>{cells}<td>{_esc(k)}</td>"
                   f"<td>{_esc(b)}</td></tr>")
    out.append("</table>")
    return "".join(out)


def render_sweep_html(spec: SweepSpec, rows: Sequence[Mapping[str, Any]], base: Any, *,
                      b0: float | None = None, pareto: tuple[str, str] | None = None) -> str:
    """The sweep report as one HTML document.

    Parameters
    ----------
    spec : SweepSpec
    rows : sequence of dict
        The dataset's rows (:func:`pamcert.sweep.store.read_rows`) of this sweep's points.
    base : pamcert.Design
        The base design (marked on the maps).
    b0 : float, optional
        The nominal b0, to place the paper's raw-gain designs on bandwidth axes (default:
        that of the base design's plant).
    pareto : (str, str), optional
        Columns of the Pareto plot: x maximised, y minimised (default: room_min against the
        smoothness column when simulated, else σ).
    """
    if b0 is None:
        p = base.plant
        b0 = nominal_b0(p.R, p.l, p.L0, p.b, p.m, p.k0, p.N)
    cats = Counter(_category(r) for r in rows)
    n_cert = cats.get("certified", 0)
    axes_html = "".join(
        f"<tr><td>{_esc(a.key)}</td><td class='num'>{len(a.values)}</td><td>"
        f"{_esc(_fmt(a.values[0]))} … {_esc(_fmt(a.values[-1]))}</td><td>"
        f"{_esc(a.unit or 'as written (SI numbers)')}</td><td>{_esc(a.scale)}</td></tr>"
        for a in spec.axes)
    cert_rows = [r for r in rows if r.get("verdict") == "certified"]
    region = ""
    for a in spec.axes:
        vals = [_axis_number(a, r.get(a.key)) for r in cert_rows]
        nums = [v for v in vals if isinstance(v, int | float)]
        if nums:
            region += (f"<li>{_esc(a.key)}: certified from {_esc(_fmt(min(nums)))} to "
                       f"{_esc(_fmt(max(nums)))}</li>")
    fails = Counter(r.get("first_failing") for r in rows
                    if r.get("status") == "ok" and r.get("verdict") != "certified")
    fails_html = ", ".join(f"{_esc(k)} ({v})" for k, v in fails.most_common())
    sections = [f"<h1>Sweep {_esc(spec.name)}</h1>",
                f"<p>Base design <code>{_esc(spec.base)}</code> ({_esc(base.name)}); "
                f"{len(rows)} points, {n_cert} certified, "
                f"{sum(v for k, v in cats.items() if k not in ('certified', 'invalid design'))}"
                f" not certified, {cats.get('invalid design', 0)} invalid designs; "
                f"simulation: {'yes' if spec.simulate else 'no (certificate only)'}. "
                f"Generated {_esc(time.strftime('%Y-%m-%d %H:%M:%S %Z'))}.</p>",
                f"<table><tr><th>axis</th><th>points</th><th>range</th><th>unit</th>"
                f"<th>scale</th></tr>{axes_html}</table>",
                f"<ul>{region or '<li>no certified point</li>'}</ul>",
                f"<p>First failing checks outside the certified region: "
                f"{fails_html or 'none'}.</p>"]
    grid = _Grid(spec, rows)
    marks = _marks(spec, base, b0)
    note = ""
    if grid.fixed:
        note = ("<p class='note'>More than two axes: the maps show the slice "
                + ", ".join(f"{_esc(k)} = {_esc(_fmt(v))}" for k, v in grid.fixed.items())
                + ".</p>")
    maps = [_verdict_map(grid, marks)[0]]
    for column, title, unit, kind, factor in MARGIN_MAPS:
        maps.append(_margin_map(grid, column, title, unit, kind, marks, factor))
    sections.append(f"<h2>Maps</h2>{note}<p class='note'>Marked: "
                    + ", ".join(_esc(n) for n, _ in marks)
                    + ". Table 2 and 3 give raw gains; on bandwidth axes they sit at "
                      "ω_c = √(k1 b0), ω_o = β1/3.</p>" + "".join(m for m in maps if m))
    sections.append("<h2>Best certified designs per objective</h2>" + _best_table(spec, rows))
    if pareto is None:
        pareto = ("room_min", "sim_tv_u" if spec.simulate else "sigma")
    sections.append("<h2>Pareto plot</h2>" + _pareto_svg(rows, pareto[0], pareto[1]))
    errors = [r for r in rows if r.get("status") == "error"]
    if errors:
        items = "".join(f"<li><code>{_esc(r.get('overrides'))}</code>: {_esc(r.get('error'))}"
                        f"</li>" for r in errors[:50])
        sections.append(f"<h2>Invalid designs ({len(errors)})</h2><ul>{items}</ul>")
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>pamcert sweep {_esc(spec.name)}</title><meta name='pamcert-sweep-points' "
            f"content='{len(rows)}'><style>{_CSS}</style></head><body>"
            + "".join(sections) + "</body></html>\n")
