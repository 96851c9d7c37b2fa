"""Time of the real-sampled-loop stage (docs/derivation.md §17) against the rest of the
certificate.

Usage::

    python benchmarks/bench_sampled_loop.py [examples/certified.toml] [--repeat N]

Runs ``pamcert.certify(design, simulate=False)`` N times (default 5) and prints, per run, the
wall time of the ``sampled`` stage (the loop matrices at the four corners of the parameter box,
the Lyapunov candidates, the exact rational verification of the corners, the invariant outer
bound of ``sampled.local_*``) and of everything else in the same call, then min / median of
both. Target: the stage under 100 ms (a sweep certifies thousands of designs); the exact
verification of the four 14×14 corner inequalities dominates it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 0.100


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("design", nargs="?", default=str(ROOT / "examples" / "certified.toml"))
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import pamcert

    design = pamcert.load_design(args.design)
    pamcert.certify(design, simulate=False)  # warm-up: imports, caches
    stage, rest = [], []
    for k in range(args.repeat):
        r = pamcert.certify(design, simulate=False)
        s = r.timings.get("sampled", float("nan"))
        total = sum(v for n, v in r.timings.items() if n != "sampled")
        stage.append(s)
        rest.append(total)
        print(f"run {k + 1}: sampled stage {1e3 * s:8.1f} ms   rest of certify "
              f"{1e3 * total:8.1f} ms")
    print(f"sampled stage: min {1e3 * min(stage):.1f} ms, median "
          f"{1e3 * statistics.median(stage):.1f} ms (target {1e3 * TARGET_S:.0f} ms); rest "
          f"of certify (baseline, same runs): min {1e3 * min(rest):.1f} ms, median "
          f"{1e3 * statistics.median(rest):.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
