"""The HTML page of a falsification: convergence, the worst trace, the counterexamples.

:func:`render_falsify_html` is self-contained (inline SVG, no scripts): the best margin over
evaluations for the falsifier and the Monte Carlo baseline, the worst trace found plotted
against its bound (:func:`worst_trace`), the lowest margin per target, and the parameters of
each counterexample written.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["METHOD_NAMES", "render_falsify_html", "worst_trace"]

#: What each search method is (:func:`pamcert.sweep.falsify.search`).
METHOD_NAMES = {"cma": "a Latin hypercube per reference shape and plant, then CMA-ES in "
                       "each with successive halving",
                "shapes": "a Latin hypercube per reference shape and plant, then pattern "
                          "search with successive halving",
                "de": "differential evolution from a Latin hypercube",
                "mc": "Monte Carlo baseline (uniform)"}

_W, _H, _PAD = 640, 260, 48
_COLOURS = {"shapes": "#1f6fb4", "de": "#1f6fb4", "cma": "#1f6fb4", "mc": "#e07b00",
            "bound": "#b00020", "trace": "#1f6fb4"}


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return "—" if not math.isfinite(x) else f"{x:.{digits}g}"
    return str(x)


def _line_svg(series: Sequence[tuple[str, np.ndarray, np.ndarray, str]], *, title: str,
              xlabel: str, ylabel: str, hlines: Sequence[tuple[float, str, str]] = ()) -> str:
    """A line chart: ``series`` of (label, x, y, colour), horizontal lines (y, label, colour)."""
    xs = [np.asarray(x, dtype=float) for _, x, _, _ in series]
    ys = [np.asarray(y, dtype=float) for _, _, y, _ in series]
    fin = [v[np.isfinite(v)] for v in ys] + [np.array([h for h, _, _ in hlines])]
    allx = np.concatenate([x[np.isfinite(x)] for x in xs]) if xs else np.array([0.0, 1.0])
    ally = np.concatenate(fin) if fin else np.array([0.0, 1.0])
    if not allx.size:
        allx = np.array([0.0, 1.0])
    if not ally.size:
        ally = np.array([0.0, 1.0])
    x0, x1 = float(allx.min()), float(allx.max())
    y0, y1 = float(ally.min()), float(ally.max())
    if x1 <= x0:
        x1 = x0 + 1.0
    if y1 <= y0:
        y0, y1 = y0 - 0.5, y1 + 0.5
    pad = 0.05 * (y1 - y0)
    y0, y1 = y0 - pad, y1 + pad

    def px(v: float) -> float:
        return _PAD + (v - x0) / (x1 - x0) * (_W - 2 * _PAD)

    def py(v: float) -> float:
        return _H - _PAD + (v - y0) / (y1 - y0) * (2 * _PAD - _H)

    # the series' labels go in a key under the chart, where they cannot cover a curve (a long
    # label may run past the right edge: the page has room, so the SVG does not clip it)
    height = _H + 16 * len(series)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{_W}" height="{height}" '
             f'viewBox="0 0 {_W} {height}" role="img" aria-label="{_esc(title)}" '
             'style="overflow:visible">',
             f'<text x="{_W / 2}" y="16" text-anchor="middle" font-size="13">{_esc(title)}'
             "</text>",
             f'<rect x="{_PAD}" y="{_PAD}" width="{_W - 2 * _PAD}" height="{_H - 2 * _PAD}" '
             'fill="none" stroke="#888"/>']
    for v in (y0 + pad, 0.5 * (y0 + y1), y1 - pad):
        parts.append(f'<text x="{_PAD - 4}" y="{py(v) + 4:.1f}" text-anchor="end" '
                     f'font-size="10">{_fmt(v, 3)}</text>')
    for v in (x0, 0.5 * (x0 + x1), x1):
        parts.append(f'<text x="{px(v):.1f}" y="{_H - _PAD + 14}" text-anchor="middle" '
                     f'font-size="10">{_fmt(v, 4)}</text>')
    parts.append(f'<text x="{_W / 2}" y="{_H - 8}" text-anchor="middle" font-size="11">'
                 f"{_esc(xlabel)}</text>")
    parts.append(f'<text x="12" y="{_H / 2}" text-anchor="middle" font-size="11" '
                 f'transform="rotate(-90 12 {_H / 2})">{_esc(ylabel)}</text>')
    for h, label, colour in hlines:
        parts.append(f'<line x1="{_PAD}" x2="{_W - _PAD}" y1="{py(h):.1f}" y2="{py(h):.1f}" '
                     f'stroke="{colour}" stroke-dasharray="5,4"/>')
        parts.append(f'<text x="{_W - _PAD - 2}" y="{py(h) - 4:.1f}" text-anchor="end" '
                     f'font-size="10" fill="{colour}">{_esc(label)}</text>')
    for k, ((label, _, _, colour), x, y) in enumerate(zip(series, xs, ys, strict=True)):
        keep = np.isfinite(x) & np.isfinite(y)
        pts = " ".join(f"{px(a):.1f},{py(b):.1f}" for a, b in zip(x[keep], y[keep],
                                                                 strict=True))
        if pts:
            parts.append(f'<polyline fill="none" stroke="{colour}" stroke-width="1.6" '
                         f'points="{pts}"/>')
        key_y = _H + 6 + 16 * k
        parts.append(f'<line x1="{_PAD}" x2="{_PAD + 18}" y1="{key_y - 4}" y2="{key_y - 4}" '
                     f'stroke="{colour}" stroke-width="1.6"/>')
        parts.append(f'<text x="{_PAD + 24}" y="{key_y}" font-size="11" '
                     f'fill="{colour}">{_esc(label)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def worst_trace(run: Any, target: str, design: Any, ledger: Sequence[Any]
                ) -> tuple[np.ndarray, np.ndarray, float, str]:
    """(t, the target's quantity over the run, its bound, label) for the chart."""
    t = np.asarray(run.t, dtype=float)
    c = design.constraints
    by = {a.name: a for a in ledger}
    if target in ("assume.dw", "sim.assumptions") and c.dw_max is not None:
        bound = float(by["dw"].value) if "dw" in by and by["dw"].value else float(c.dw_max)
        return t, np.abs(np.asarray(run.dd, dtype=float)), bound, "|Δd| [rad/s^3]"
    if target == "assume.w_bound" and "w_bound" in by and by["w_bound"].value:
        return (t, np.abs(np.asarray(run.w_d, dtype=float)), float(by["w_bound"].value),
                "|w_d| [rad/s^2]")
    if target == "assume.plant_box" and "plant_box" in by:
        th = float(by["plant_box"].extra.get("theta_max", c.s1_max))
        return t, np.degrees(np.abs(np.asarray(run.theta, dtype=float))), math.degrees(th), \
            "|θ| [deg]"
    if target == "sim.constraints":
        cm = run.metrics.constraints
        row = cm.worst_row or "theta"
        series = {"theta": run.theta, "omega": run.omega, "u": run.u,
                  "r1": None if run.r is None else run.r[:, 0],
                  "r2": None if run.r is None else run.r[:, 1],
                  "eps1": None if run.eps is None else run.eps[:, 0],
                  "eps2": None if run.eps is None else run.eps[:, 1],
                  "eps3": None if run.eps is None else run.eps[:, 2]}.get(row)
        info = cm.rows.get(row)
        if series is not None and info is not None and info.bound:
            return (t, np.abs(np.asarray(series, dtype=float)) / float(info.bound), 1.0,
                    f"|{row}| / its bound")
    err = np.abs(np.asarray(run.theta, dtype=float) - np.asarray(run.v1, dtype=float))
    return t, np.degrees(err), math.nan, "|θ − v1| [deg]"


def render_falsify_html(*, design: Any, targets: Sequence[str],
                        searches: Sequence[Any], counterexamples: Sequence[Mapping[str, Any]],
                        lowest: Mapping[str, Mapping[str, Any]], trace: Any | None,
                        settings: Mapping[str, Any]) -> str:
    """The page (module docstring).

    Parameters
    ----------
    design : Design
    targets : sequence of str
    searches : sequence of SearchResult
        The falsifier's and the baseline's (in that order; the baseline may be missing).
    counterexamples : sequence of dict
        ``{"name", "target", "margin", "describe", "file", "method", "eval"}``.
    lowest : mapping
        Target → ``{"margin", "describe", "method"}``: the lowest margin reached.
    trace : tuple or None
        :func:`worst_trace` of the worst point, with its description and target:
        ``(t, y, bound, label, describe, target)``.
    settings : mapping
        Shown as given (budget, seed, workers, ...).
    """
    names = {k: (v if k == "mc" else f"falsifier ({v})") for k, v in METHOD_NAMES.items()}
    curves = []
    for s in searches:
        best = np.array(s.best_so_far(), dtype=float)
        curves.append((f"{names.get(s.method, s.method)}: {len(s.rows)} evaluations"
                       + (f", first violation at {s.first_violation}" if s.first_violation
                          else ""),
                       np.arange(1, len(best) + 1, dtype=float), best,
                       _COLOURS.get(s.method, "#444")))
    conv = _line_svg(curves, title="best (lowest) normalised margin over evaluations",
                     xlabel="evaluations", ylabel="lowest margin",
                     hlines=[(0.0, "0: a check fails", _COLOURS["bound"])])
    parts = ["<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">",
             f"<title>pamcert falsify: {_esc(design.name)}</title>",
             "<style>body{font-family:sans-serif;max-width:60em;margin:1em auto;padding:0 1em}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;"
             "text-align:left;font-size:90%}.fail{color:#b00020}.pass{color:#1a7f37}</style>"
             "</head><body>",
             f"<h1>pamcert falsify: {_esc(design.name)}</h1>",
             f"<p>{_esc(design.source.path)} — search of the certified envelope "
             "(references whose TD output stays inside constraints.ref_max, initial states "
             "inside the MPC's feasible set, the [falsify] plants and disturbance scales) for "
             "a scenario that fails a targeted check.</p>",
             "<p>" + ", ".join(f"{_esc(k)} = {_esc(v)}" for k, v in settings.items()
                                 if v is not None) + "</p>",
             f"<p>Targets: {_esc(', '.join(targets))}.</p>",
             "<h2>Verdict</h2>"]
    if counterexamples:
        parts.append(f'<p class="fail">{len(counterexamples)} counterexample(s) found: '
                     "each file below is the input design plus one scenario that "
                     "<code>pamcert check</code> fails.</p>")
    else:
        parts.append('<p class="pass">No counterexample inside the envelope within the '
                     "budget (evidence, not a proof).</p>")
    parts += ["<h2>Convergence</h2>", conv]
    if trace is not None:
        t, y, bound, label, describe, target = trace
        h = [] if not math.isfinite(bound) else [(bound, f"bound {bound:.4g}",
                                                  _COLOURS["bound"])]
        parts += ["<h2>Worst trace</h2>",
                  f"<p>{_esc(target)}: {_esc(describe)}</p>",
                  _line_svg([(label, t, y, _COLOURS["trace"])], title=f"{label} over the run",
                            xlabel="t [s]", ylabel=label, hlines=h)]
    parts += ["<h2>Lowest margin per target</h2>",
              "<table><tr><th>target</th><th>lowest margin</th><th>where</th>"
              "<th>found by</th></tr>"]
    for tgt in targets:
        lo = lowest.get(tgt)
        if lo is None:
            parts.append(f"<tr><td>{_esc(tgt)}</td><td>—</td><td>never decided (warn, skip "
                         "or inconclusive in every run)</td><td></td></tr>")
            continue
        if math.isinf(lo["margin"]):
            parts.append(f"<tr><td>{_esc(tgt)}</td><td class=\"pass\">no margin</td>"
                         "<td>passed in every run</td><td></td></tr>")
            continue
        cls = "fail" if lo["margin"] < 0 else "pass"
        parts.append(f"<tr><td>{_esc(tgt)}</td><td class=\"{cls}\">{_fmt(lo['margin'])}</td>"
                     f"<td>{_esc(lo['describe'])}</td><td>{_esc(lo['method'])}</td></tr>")
    parts.append("</table>")
    if counterexamples:
        parts += ["<h2>Counterexamples</h2>",
                  "<table><tr><th>scenario</th><th>fails</th><th>margin</th><th>parameters"
                  "</th><th>found by</th><th>file</th></tr>"]
        for c in counterexamples:
            parts.append(f"<tr><td>{_esc(c['name'])}</td><td>{_esc(c['target'])}</td>"
                         f"<td class=\"fail\">{_fmt(c['margin'])}</td>"
                         f"<td>{_esc(c['describe'])}</td>"
                         f"<td>{_esc(c['method'])}, evaluation {_esc(c['eval'])}</td>"
                         f"<td><a href=\"{_esc(c['file'])}\">{_esc(c['file'])}</a></td></tr>")
        parts.append("</table>")
    parts.append("</body></html>\n")
    return "".join(parts)
