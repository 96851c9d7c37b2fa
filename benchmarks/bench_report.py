"""Time to render the HTML report from an in-memory result (target < 1 s).

Usage::

    python benchmarks/bench_report.py [DESIGN.toml ...] [--repeat N] [--with-step]

For every design (default: examples/certified.toml and examples/paper_table2.toml) the
certificate and the design's scenarios are computed once (not timed); then, in the same run:

- ``first render``: the first :func:`pamcert.render_html` of the process (lazy imports
  of matplotlib, scipy.optimize and jinja2 included);
- ``render``: a fresh result object, so every figure is drawn (once) — the number the target is
  about (median and best of ``--repeat``);
- ``render, cached``: the same object again (figures cached per result, template only);
- baseline ``naive 2x``: the naive path of drawing the figures on every template pass (two
  renders of one result without the cache);
- baseline ``no reuse``: every scenario figure on a new matplotlib figure instead of one
  reused canvas (:func:`pamcert.render.html.figures.scenario_figures`);
- projections of the terminal sets: the edge-refinement LPs used by the report against a
  64-direction support-function sweep (LP count and time).

``--with-step`` appends a 5 s step scenario (three controllers) to designs without scenarios,
so that the scenario figures are part of the measurement.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STEP = """
[[scenario]]
name = "bench-step"
duration = "5 s"
reference = {kind = "step", value = "10 deg"}
controllers = ["rh-eso-mpc", "adrc", "pd"]
pd = {kp = 3000, kd = 400}
"""


def _median_best(fn, repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def _sweep(G, g, axes, n=64):
    import math

    import numpy as np
    from scipy.optimize import linprog

    i, j = axes
    pts = []
    for a in np.arange(n) * (2 * math.pi / n):
        c = np.zeros(G.shape[1])
        c[i], c[j] = -math.cos(a), -math.sin(a)
        res = linprog(c, A_ub=G, b_ub=g, bounds=(None, None), method="highs")
        if res.status == 0:
            pts.append(res.x[[i, j]])
    return pts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("designs", nargs="*", default=[str(ROOT / "examples" / "certified.toml"),
                                                  str(ROOT / "examples" / "paper_table2.toml")])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--with-step", action="store_true",
                    help="add a 5 s step scenario to designs that have none")
    args = ap.parse_args(argv)

    from pamcert.design.loader import load_design, parse_design_text
    from pamcert.pipeline import certify

    results = []
    for path in args.designs:
        text = Path(path).read_text(encoding="utf-8")
        design = load_design(path)
        if args.with_step and not design.scenarios:
            text += STEP
            design = parse_design_text(text, path=path)
        t0 = time.perf_counter()
        result = certify(design, simulate=True)
        print(f"{path}: certify + simulate {time.perf_counter() - t0:.2f} s (not part of the "
              f"report time), {len(design.scenarios)} scenario(s), verdict {result.verdict}")
        results.append((path, result, text))

    from pamcert.render.html import context as report
    from pamcert.render.html import geometry
    from pamcert.render.html import report_figures as figdata
    from pamcert.render.html import scenario_figure as F

    t0 = time.perf_counter()
    first = report.render_html(replace(results[0][1]), design_text=results[0][2])
    print(f"\nfirst render of the process (imports included): {time.perf_counter() - t0:.3f} s"
          f" ({len(first) / 1e3:.0f} kB)")

    print(f"\n{'design':<24} {'render':>22} {'cached':>8} {'naive 2x':>9} "
          f"{'no reuse':>9}  figures   kB")
    worst = 0.0
    for path, result, text in results:
        def fresh(result=result, text=text):
            return report.render_html(replace(result), design_text=text)

        med, best = _median_best(fresh, args.repeat)
        same = replace(result)
        report.render_html(same, design_text=text)
        cached, _ = _median_best(lambda same=same, text=text: report.render_html(
            same, design_text=text), args.repeat)

        def naive(result=result, text=text):  # figures drawn on every template pass
            for _ in range(2):
                figs = figdata.draw_figures(result)
                ctx = report.build_context(result, figs, design_text=text)
                report.environment().get_template(report.TEMPLATE_NAME).render(**ctx)

        naive_med, _ = _median_best(naive, max(1, args.repeat // 2))
        real = F.scenario_figures
        F.scenario_figures = functools.partial(real, reuse=False)
        try:
            fresh_axes, _ = _median_best(fresh, max(1, args.repeat // 2))
        finally:
            F.scenario_figures = real
        html = fresh()
        worst = max(worst, med)
        print(f"{Path(path).name:<24} {med:>8.3f} s (best {best:.3f}) {cached:>8.4f} "
              f"{naive_med:>9.3f} {fresh_axes:>9.3f}  {report.figure_count(result):>7}  "
              f"{len(html) / 1e3:>4.0f}")

    print(f"\nterminal-set projections ({len(figdata.TERMINAL_PLANES)} planes x 2 sets): edge "
          "refinement vs 64-direction sweep")
    for path, result, _ in results:
        term = result.terminal
        if term is None:
            continue
        sets = [("paper", term.paper.G, term.paper.g)]
        if term.sound.status != "empty":
            sets.append(("sound", term.sound.G, term.sound.g))
        t0 = time.perf_counter()
        lps = 0
        for _, G, g in sets:
            for axes in figdata.TERMINAL_PLANES:
                lps += geometry.project_polytope(G, g, axes).lp_count
        t_ref = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _, G, g in sets:
            for axes in figdata.TERMINAL_PLANES:
                _sweep(G, g, axes)
        t_sweep = time.perf_counter() - t0
        n_sweep = 64 * len(sets) * len(figdata.TERMINAL_PLANES)
        print(f"{Path(path).name:<40} refinement {lps:>4} LPs {t_ref:.3f} s   sweep "
              f"{n_sweep:>4} LPs {t_sweep:.3f} s   ({t_sweep / max(t_ref, 1e-9):.1f}x)")

    print(f"\nslowest median render: {worst:.3f} s (target < 1 s): "
          f"{'met' if worst < 1.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
