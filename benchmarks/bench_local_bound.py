"""Time of the local-bound stage (docs/derivation.md §15) against the rest of the certificate.

Usage::

    python benchmarks/bench_local_bound.py [examples/certified.toml] [--repeat N]

Runs ``pamcert.certify(design, simulate=False)`` N times (default 7) and prints, per run, the
wall time of the ``local_bound`` stage (QP construction, unconstrained law, both disturbance
levels with their support functions, the Raković comparison at q̄, the polytope O with DAQP) and of
everything else in the same call, then min / median of both. Target: the stage under
50 ms for the certified example, a small fraction of the rest of ``certify(simulate=False)``
(the baseline, measured in the same run). The split of the stage (QP + law, each level, O)
is printed from the stage's own timings. The transient bounds of the simulation's check are
computed by the simulation stage only (``pamcert check --no-sim`` does not pay for them); they
are timed last for reference.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 0.050


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("design", nargs="?", default=str(ROOT / "examples" / "certified.toml"))
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import pamcert
    from pamcert.certificate.local_bound import transient_bounds

    design = pamcert.load_design(args.design)
    pamcert.certify(design, simulate=False)  # warm-up: imports, caches
    stage, rest, parts = [], [], []
    result = None
    print(f"{'run':>4} {'local_bound [ms]':>17} {'rest of certify [ms]':>21} {'ratio':>7}")
    for k in range(args.repeat):
        t0 = time.perf_counter()
        result = pamcert.certify(design, simulate=False)
        total = time.perf_counter() - t0
        s = result.timings.get("local_bound")
        if s is None:
            print("the local bound did not run:",
                  next(c.message for c in result.checks if c.id == "bound.local_invariant"))
            return 1
        stage.append(s)
        rest.append(total - s)
        parts.append(result.local_bound.timings)
        print(f"{k:>4} {1e3 * s:>17.2f} {1e3 * (total - s):>21.1f} {s / (total - s):>7.1%}")
    ms, mr = statistics.median(stage), statistics.median(rest)
    print(f"min    {1e3 * min(stage):>14.2f} {1e3 * min(rest):>21.1f}")
    print(f"median {1e3 * ms:>14.2f} {1e3 * mr:>21.1f} {ms / mr:>7.1%}")
    print("stage split, median [ms]: " + ", ".join(
        f"{name} {1e3 * statistics.median(p[name] for p in parts):.2f}" for name in parts[0]))
    verdict = "meets" if ms < TARGET_S else "MISSES"
    print(f"target: local_bound < {1e3 * TARGET_S:.0f} ms: {verdict} it "
          f"(median {1e3 * ms:.1f} ms; rest of certify(simulate=False) {1e3 * mr:.0f} ms)")
    t0 = time.perf_counter()
    tr = transient_bounds(result.local_bound)
    dt = time.perf_counter() - t0
    print(f"transient bounds of the simulation check (not in --no-sim): {1e3 * dt:.1f} ms, "
          f"K = {', '.join(f'{q} {len(v) - 1}' for q, v in tr.items())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
