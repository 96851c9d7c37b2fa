"""Sweep throughput: serial in-process loop against the Dask LocalCluster, engine overhead,
and the certificate time of one point in a warm worker.

Usage::

    python benchmarks/bench_sweep.py [--points 200] [--workers 2]

1. Per-point certificate time in a warm process (what a warm worker spends per point):
   ``pamcert.sweep.evaluate.evaluate_point`` on the certified example, median of 7 after a
   warm-up, with the share of each stage (``result.timings``). Baseline: 0.2 s.
2. A ``--points``-point certificate-only sweep (ω_c × ω_o around the certified example):
   a plain serial in-process loop, then ``run_sweep`` on a LocalCluster with ``--workers``
   single-threaded workers, in the same run: designs/s of each, speed-up and parallel
   efficiency (target: speed-up >= 1.6 on 2 cores), for the whole call and for the compute
   phase (cluster start-up excluded).
3. The machine's own ceiling for CPU-bound work: the same fixed pure-Python work in 1 and in
   ``--workers`` processes at once (on a shared VM two processes may get much less than two
   cores; the sweep cannot beat this ceiling).
4. Engine per-point overhead (target < 20 ms): a trivial evaluation over 2,000 points on the
   running cluster, adaptive chunks: wall time per point minus the evaluation's own time.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import shutil
import statistics
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # sweep_testfuncs: trivial evaluations the workers import

import sweep_testfuncs as tf  # noqa: E402

from pamcert.sweep import engine, store  # noqa: E402
from pamcert.sweep.driver import EVALUATE, base_of  # noqa: E402
from pamcert.sweep.evaluate import evaluate_point  # noqa: E402

BASELINE_POINT_S = 0.2
TARGET_SPEEDUP = 1.6
TARGET_OVERHEAD_MS = 20.0


def timed(fn, *a, **kw):
    t = time.perf_counter()
    out = fn(*a, **kw)
    return out, time.perf_counter() - t


def warm_point() -> None:
    import pamcert

    data = tomllib.loads((ROOT / "examples" / "certified.toml").read_text())
    base = {"design": data, "name": "certified", "simulate": False}
    evaluate_point(base, {})  # warm-up: imports, cvxpy compilation
    times = [timed(evaluate_point, base, {})[1] for _ in range(7)]
    res = pamcert.certify(pamcert.load_design(ROOT / "examples" / "certified.toml"),
                          simulate=False)
    total = sum(res.timings.values())
    shares = ", ".join(f"{k} {v / total:.0%}" for k, v in
                       sorted(res.timings.items(), key=lambda kv: -kv[1]) if v / total > 0.01)
    print("== per-point certificate time, warm process (certified example) ==")
    print(f"  median {statistics.median(times):.3f} s (min {min(times):.3f}, max "
          f"{max(times):.3f}) against the baseline {BASELINE_POINT_S} s; stages: {shares}")


def _burn(n: int) -> float:
    t = time.perf_counter()
    x = 0
    for j in range(n):
        x = (x + j * j) % 1_000_003
    return time.perf_counter() - t


def ceiling(workers: int) -> None:
    n = 3_000_000
    t1 = _burn(n)
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
        list(ex.map(_burn, [1000] * workers))
        _, dt = timed(lambda: list(ex.map(_burn, [n] * workers)))
    print(f"== machine ceiling: {workers} x fixed CPU work ==\n  1 process {t1:.2f} s, "
          f"{workers} at once {dt:.2f} s: speed-up {workers * t1 / dt:.2f} of {workers}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    W, N = args.workers, args.points
    tmp = Path(tempfile.mkdtemp(prefix="pamcert-bench-sweep-"))
    try:
        warm_point()
        ceiling(W)
        base, _, key = base_of(ROOT / "examples" / "certified.toml")
        n_c = max(1, N // 10)
        pts = [{"gains.omega_c": round(5 * (100 / 5) ** (i / max(n_c - 1, 1)), 6),
                "gains.omega_o": round(20 + 130 * j / 9, 6)}
               for i in range(n_c) for j in range(10)][:N]
        print(f"== {len(pts)}-point certificate-only sweep (omega_c 5..100 x omega_o 20..150) ==")
        evaluate_point(base, pts[0])  # this process warm too, as the workers get
        cpu0 = time.process_time()
        _, t_serial = timed(lambda: [evaluate_point(base, p) for p in pts])
        cpu_serial = time.process_time() - cpu0
        print(f"  serial in-process loop  : {t_serial:7.1f} s  {len(pts) / t_serial:5.2f} "
              f"designs/s  ({t_serial / len(pts) * 1e3:.0f} ms/point); CPU {cpu_serial:.1f} s "
              f"= {cpu_serial / len(pts) * 1e3:.0f} ms/point, {len(pts) / cpu_serial:.2f} "
              f"designs per CPU second (on a shared machine the CPU figure is the steadier)")
        with engine.open_client(n_workers=W) as client:
            wcpu0 = client.run(time.process_time)
            res, dt = timed(engine.run_sweep, EVALUATE, base, pts, tmp / "sweep",
                            base_key=key, execution=engine.Execution(client=client))
            wcpu = sum(client.run(time.process_time).values()) - sum(wcpu0.values())
            comp = res.compute_s
            print(f"  LocalCluster({W}) sweep : {dt:7.1f} s  {len(pts) / dt:5.2f} designs/s  "
                  f"speed-up {t_serial / dt:.2f} (target >= {TARGET_SPEEDUP}), efficiency "
                  f"{t_serial / dt / W:.0%}")
            print(f"    compute phase       : {comp:7.1f} s  {len(pts) / comp:5.2f} designs/s  "
                  f"speed-up {t_serial / comp:.2f}; {res.chunks} chunks, sizes "
                  f"{sorted(set(res.chunk_sizes))}")
            print(f"    worker CPU          : {wcpu:7.1f} s = {wcpu / len(pts) * 1e3:.0f} "
                  f"ms/point ({len(pts) / wcpu:.2f} designs per worker-CPU second)")
            rows = store.read_rows(tmp / "sweep")
            ev = sum(r["eval_s"] for r in rows)
            print(f"    sum of in-worker evaluation times {ev:.1f} s = "
                  f"{ev / len(rows) * 1e3:.0f} ms/point in the workers (vs "
                  f"{t_serial / len(pts) * 1e3:.0f} ms/point serially: the CPU each worker "
                  "gets)")
            M = 2000
            triv = [{"i": i} for i in range(M)]
            t_eval = timed(lambda: [tf.trivial({}, p) for p in triv])[1] / M
            r2, dt2 = timed(engine.run_sweep, tf.trivial, {}, triv, tmp / "trivial",
                            execution=engine.Execution(client=client))
            per = dt2 / M
            print(f"== engine overhead: {M} trivial points on the running cluster ==\n"
                  f"  {per * 1e3:.3f} ms/point wall ({r2.chunks} chunks), evaluation itself "
                  f"{t_eval * 1e6:.1f} us: overhead {(per - t_eval) * 1e3:.3f} ms/point "
                  f"(target < {TARGET_OVERHEAD_MS:g} ms)")
        res3, dt3 = timed(engine.run_sweep, EVALUATE, base, pts, tmp / "sweep", base_key=key,
                          execution=engine.Execution(n_workers=W))
        print(f"== resume: the same sweep again ==\n  {res3.skipped} of {len(pts)} points "
              f"already stored, {res3.computed} computed, {dt3 * 1e3:.0f} ms, no cluster "
              "started")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
