"""Time of the real-sampled-loop stage (docs/derivation.md §17) against the rest of the
certificate, and of the parts of its stability proof.

Usage::

    python benchmarks/bench_sampled_loop.py [examples/certified.toml] [--repeat N]

Runs ``pamcert.certify(design, simulate=False)`` N times (default 5) and prints, per run, the
wall time of the ``sampled`` stage (the stability proof of ``sampled.stability`` and the
invariant outer bound of ``sampled.local_*``) and of everything else in the same call, then
min / median of both. Target: the stage under 100 ms (a sweep certifies thousands of
designs).

Then the parts of the stability proof (``RobustStability.parts``: corner matrices, evidence
grid, candidates (SDP included), SDP alone, exact checks), min over the runs, and beside the
exact checks the baseline measured in the same process on the same P and corners: the
previous way, one exact LDLᵀ per inequality with P ≻ 0 re-checked at every corner
(:func:`pamcert.certificate.exact.lmi_verify_exact`) and the λ bounds read as Fractions.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 0.100


def _exact_baseline(design, result, repeat: int) -> tuple[float, float]:
    """(new, baseline) seconds, min over ``repeat``, of the exact checks of the stability
    proof on the candidate the stage uses."""
    import numpy as np

    import pamcert.certificate.sampled as sl
    from pamcert.certificate.exact import lmi_verify_exact, positive_definite_exact
    from pamcert.certificate.local_bound import local_bound_inputs

    _, law, _, _ = local_bound_inputs(design, result.model, result.tightening,
                                      result.terminal, result.lmi.P)
    maps = sl.controller_maps(design, result.model, law.K0)
    box = sl.parameter_box(design)
    Ms, E = sl.stability._corner_matrices(maps, box, float(design.T))
    eps = float(np.linalg.norm(E))
    info = {"sdp": "not run", "sdp_tried": False}
    _, P, sc = next(sl.stability._candidates(Ms, max(result.sampled.rho_corners), eps, info,
                                   sdp=True))
    Q = sc.c * P
    n = P.shape[0]
    new, old = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        assert sl.stability._verify_exact(P, Ms, sc, eps, box.corners()) == ""
        new.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for M in Ms:
            rp, rs = lmi_verify_exact(M, P, Q)
            assert rp.positive_definite and rs.positive_definite
        for F in (P - sc.lam_lo * np.eye(n), sc.lam_hi * np.eye(n) - P):
            assert positive_definite_exact(np.asarray(F, dtype=object)).positive_definite
        old.append(time.perf_counter() - t0)
    return min(new), min(old)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("design", nargs="?", default=str(ROOT / "examples" / "certified.toml"))
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import pamcert

    design = pamcert.load_design(args.design)
    pamcert.certify(design, simulate=False)  # warm-up: imports, caches
    stage, rest, parts = [], [], []
    r = None
    for k in range(args.repeat):
        r = pamcert.certify(design, simulate=False)
        s = r.timings.get("sampled", float("nan"))
        total = sum(v for n, v in r.timings.items() if n != "sampled")
        stage.append(s)
        rest.append(total)
        if r.sampled is not None:
            parts.append(dict(r.sampled.parts, proof=r.sampled.seconds))
        print(f"run {k + 1}: sampled stage {1e3 * s:8.1f} ms   rest of certify "
              f"{1e3 * total:8.1f} ms")
    print(f"sampled stage: min {1e3 * min(stage):.1f} ms, median "
          f"{1e3 * statistics.median(stage):.1f} ms (target {1e3 * TARGET_S:.0f} ms); rest "
          f"of certify (baseline, same runs): min {1e3 * min(rest):.1f} ms, median "
          f"{1e3 * statistics.median(rest):.1f} ms")
    if parts and r is not None:
        keys = ("proof", "corners", "grid", "candidates", "sdp", "exact")
        print("stability proof, min over the runs: " + ", ".join(
            f"{k} {1e3 * min(p.get(k, 0.0) for p in parts):.1f} ms" for k in keys)
            + f" (method {r.sampled.method or 'none'}, {r.sampled.pieces} piece(s))")
        if r.sampled.proved:
            new, old = _exact_baseline(design, r, args.repeat)
            print(f"exact checks: {1e3 * new:.1f} ms; baseline (one LDL' per inequality, "
                  f"P > 0 at every corner, same P, same run): {1e3 * old:.1f} ms "
                  f"({old / new:.1f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
