"""Falsifier against Monte Carlo: evaluations to the first counterexample and the lowest
margin reached at a fixed budget, over seeds, all methods in the same run.

Usage::

    python benchmarks/bench_falsify.py [--dw-max 16.4] [--rate-max 30] [--references step,sine]
                                       [--seeds 5] [--budget 150] [--methods cma,shapes,mc]

On ``examples/certified.toml`` with ``dw_max`` replaced (16.4 rad/s^3 by default: an 8.9 deg
step inside the envelope reaches 16.79; 17.6 makes counterexamples rare) and the envelope's
rate bound set to ``--rate-max`` deg/s (30 by default, the example's envelope before
falsification narrowed it to 28, where no counterexample to dw_max = 16.4 is known), and
optionally the searched reference kinds restricted (``[falsify] references``), runs every
method with the same evaluation function, in this process, for each seed, over the whole
budget, and prints per method the evaluations to the first counterexample (censored at the
budget: ">N"; median and mean) and the lowest assume.dw margin reached within the budget
(median and worst seed). Lower is better for both: a method that keeps lowering the worst
margin is what a falsifier needs.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dw-max", type=float, default=16.4)
    ap.add_argument("--rate-max", type=float, default=30.0,
                    help="the envelope's rate bound in deg/s (ref_max[1]; the shipped example "
                         "has 28, where dw_max = 16.4 has no counterexample)")
    ap.add_argument("--references", default="", help="e.g. step,sine (default: all kinds)")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--budget", type=int, default=150)
    ap.add_argument("--methods", default="cma,shapes,mc",
                    help="comma-separated: cma (the default search: CMA-ES per reference "
                         "shape), shapes (pattern search per shape), de (differential "
                         "evolution), mc (Monte Carlo)")
    args = ap.parse_args()

    import pamcert
    from pamcert.sweep import falsify as F

    text = (ROOT / "examples" / "certified.toml").read_text(encoding="utf-8")
    text = text.replace("\ndw_max = 20 ", f"\ndw_max = {args.dw_max!r} ", 1)
    text = text.replace('ref_max = ["10 deg", "28 deg/s"]',
                        f'ref_max = ["10 deg", "{args.rate_max!r} deg/s"]', 1)
    if args.references:
        kinds = ", ".join(f'"{k.strip()}"' for k in args.references.split(","))
        text += f"\n[falsify]\nreferences = [{kinds}]\n"
    design = pamcert.parse_design(text, name="bench.toml")
    result = pamcert.certify(design, simulate=False)
    ctx = F.context_of(result)
    targets = ("assume.dw",)
    base = F.make_falsify_base(text, "bench.toml", targets=targets)
    F.seed_context(base, ctx)
    dim = ctx["space"].dim
    print(f"dw_max = {args.dw_max} rad/s^3, search space {dim} coordinates "
          f"({', '.join(ctx['space'].names)}), target assume.dw, budget {args.budget}, "
          f"population {F.population_size(dim, args.budget)}")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    found: dict[str, list[float]] = {m: [] for m in methods}
    lowest: dict[str, list[float]] = {m: [] for m in methods}
    t0 = time.perf_counter()
    for seed in range(args.seeds):
        line = [f"seed {seed}:"]
        for method in methods:
            res = F.search(dim, F.serial_map(base), method=method, budget=args.budget,
                           seed=seed, space=ctx["space"], stop_at_first=False)
            n = res.first_violation
            found[method].append(float(n) if n is not None else float("inf"))
            best = res.best()
            lowest[method].append(best["objective"] if best else float("inf"))
            line.append(f"{method} {n if n is not None else f'>{args.budget}'} "
                        f"(lowest margin {best['objective']:.4g})")
        print("  ".join(line), flush=True)

    def stat(xs: list[float], fn) -> str:
        v = fn(xs)
        return f">{args.budget}" if v == float("inf") else f"{v:.1f}"

    labels = {"de": "differential evolution from a Latin hypercube",
              "cma": "per-shape Latin hypercubes, CMA-ES, successive halving (default)",
              "mc": "Monte Carlo baseline",
              "shapes": "per-shape Latin hypercubes, pattern search, successive halving"}
    for method in methods:
        label, xs = labels[method], found[method]
        print(f"{label}: median {stat(xs, statistics.median)}, mean {stat(xs, statistics.mean)}"
              f" evaluations to the first counterexample; found in "
              f"{sum(x != float('inf') for x in xs)}/{len(xs)} seeds; lowest margin after "
              f"{args.budget}: median {statistics.median(lowest[method]):.4g}, worst seed "
              f"{max(lowest[method]):.4g}")
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
