"""How the certificate's time grows: with the MPC horizon and with terminal-set iterations.

Usage::

    python benchmarks/bench_scaling.py [--repeats 3] [--points 500] [--only workers]

1. ``pamcert.certify(..., simulate=False)`` on ``examples/certified.toml`` with
   ``mpc.horizon`` = Ts = 5, 10, 20, 50: best-of-N wall time per stage, and the exponent b of a
   least-squares fit t ≈ a·Ts^b (log-log) for the whole certificate and for each stage.
2. The sound terminal set's Kolmanovsky–Gilbert iteration capped at j = 4, 8, 16, 32, 64
   iterations on a slowly converging design (the certified example with ω_c = 8 rad/s and
   Ts = 20): time and rows vs j with the fitted exponent, the kernel (one incremental HiGHS
   model) beside the earlier path (a fresh ``scipy.optimize.linprog`` per LP) in the same run.
3. Sweep throughput (certificate only, ``--points`` bandwidth points around the certified
   example) vs workers: an in-process serial loop (1), a LocalCluster with 1 and with 2
   single-threaded workers, and a 2-worker cluster started as separate processes with
   ``dask scheduler`` / ``dask worker`` on 127.0.0.1 (what ``--scheduler`` connects to):
   designs/s, parallel efficiency against the serial loop, the fitted exponent of
   throughput vs workers (1 = linear), and the extrapolated time of a 10,000-point map.

Figures are printed, never asserted (this is not a test).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_certificate import linprog_lp  # noqa: E402


def _design_text(horizon: int, omega_c: str | None = None) -> str:
    text = (ROOT / "examples" / "certified.toml").read_text().split("[[scenario]]")[0]
    text = re.sub(r"(?m)^horizon = \d+", f"horizon = {horizon}", text)
    if omega_c is not None:
        text = text.replace('omega_c = "12 rad/s"', f'omega_c = "{omega_c} rad/s"')
    return text


def _load(text: str):
    from pamcert.design.loader import load_design

    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(text)
    try:
        return load_design(f.name)
    finally:
        Path(f.name).unlink()


def fit_exponent(x, y) -> float:
    """b of the least-squares line log y = log a + b log x."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def horizon_scaling(repeats: int) -> None:
    import pamcert

    print("== certify(simulate=False) vs MPC horizon Ts (examples/certified.toml) ==")
    horizons = (5, 10, 20, 50)
    totals, stages_by_ts = [], []
    for Ts in horizons:
        d = _load(_design_text(Ts))
        pamcert.certify(d, simulate=False)  # warm
        best, best_t = None, np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            r = pamcert.certify(d, simulate=False)
            dt = time.perf_counter() - t0
            if dt < best_t:
                best, best_t = r, dt
        totals.append(best_t)
        st = dict(best.timings) if getattr(best, "timings", None) else {}
        stages_by_ts.append(st)
        s = best.terminal.sound
        parts = "  ".join(f"{k} {1e3 * v:6.1f}" for k, v in st.items())
        print(f"  Ts = {Ts:3d}: total {1e3 * best_t:7.1f} ms  [{parts}] ms; terminal "
              f"{s.status} at {s.iterations}, {s.G.shape[0]} rows, {s.lp_count} LPs")
    print(f"  fitted exponent of the total: t ~ Ts^{fit_exponent(horizons, totals):.2f}")
    keys = [k for k in stages_by_ts[0] if all(k in st and st[k] > 0 for st in stages_by_ts)]
    for k in keys:
        ys = [st[k] for st in stages_by_ts]
        print(f"    {k:>12s}: {' '.join(f'{1e3 * y:7.1f}' for y in ys)} ms  "
              f"exponent {fit_exponent(horizons, ys):.2f}")


def iteration_scaling(repeats: int) -> None:
    from pamcert.certificate import terminal
    from pamcert.certificate.sets import lp
    from pamcert.certificate.tightening import tighten
    from pamcert.model import build_model

    d = _load(_design_text(20, omega_c="8"))
    model = build_model(d)
    t, _ = tighten(d, model, formulation="sound")
    A = model.loop.A
    full = terminal.sound_terminal(A, t)
    print(f"\n== terminal-set iterations (certified example, omega_c = 8 rad/s, Ts = 20: "
          f"{full.status} at {full.iterations}, {full.G.shape[0]} rows) ==")
    caps = [j for j in (4, 8, 16, 32, 64) if j <= max(full.iterations, 4)]
    earlier = lp.stateless_backend(linprog_lp)
    res = {"kernel": [], "earlier": []}
    for j in caps:
        row = []
        for name, backend in (("kernel", None), ("earlier", earlier)):
            best = np.inf
            for _ in range(repeats):
                t0 = time.perf_counter()
                s = terminal.sound_terminal(A, t, max_iterations=j, backend=backend)
                best = min(best, time.perf_counter() - t0)
            res[name].append(best)
            row.append(f"{name} {1e3 * best:7.1f} ms")
        print(f"  j = {j:3d} ({s.status}, {s.G.shape[0]} rows, {s.lp_count} LPs): "
              + "  ".join(row) + f"  ratio {res['earlier'][-1] / res['kernel'][-1]:.1f}x")
    if len(caps) >= 2:
        print(f"  fitted exponents: kernel t ~ j^{fit_exponent(caps, res['kernel']):.2f}, "
              f"earlier t ~ j^{fit_exponent(caps, res['earlier']):.2f}")


def _points(n: int) -> list[dict]:
    n_c = max(1, n // 10)
    return [{"gains.omega_c": round(5 * (40 / 5) ** (i / max(n_c - 1, 1)), 6),
             "gains.omega_o": round(40 + 100 * j / 9, 6)}
            for i in range(n_c) for j in range(10)][:n]


@contextlib.contextmanager
def _external_cluster(n_workers: int):
    """``dask scheduler`` and ``n_workers`` ``dask worker`` processes on 127.0.0.1."""
    from pamcert.sweep import engine

    dask = Path(sys.executable).with_name("dask")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, **engine.BLAS_ENV}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    tmp = Path(tempfile.mkdtemp(prefix="pamcert-bench-dask-"))
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], env=env, cwd=tmp,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    try:
        for i in range(n_workers):
            procs.append(subprocess.Popen(
                [str(dask), "worker", addr, "--nworkers", "1", "--nthreads", "1",
                 "--no-dashboard", "--host", "127.0.0.1", "--local-directory", str(tmp / str(i))],
                env=env, cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                start_new_session=True))
        yield addr
    finally:
        for p in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        shutil.rmtree(tmp, ignore_errors=True)


def worker_scaling(n_points: int) -> None:
    from pamcert.sweep import engine
    from pamcert.sweep.driver import EVALUATE, base_of
    from pamcert.sweep.evaluate import evaluate_point

    base, _, key = base_of(ROOT / "examples" / "certified.toml")
    pts = _points(n_points)
    print(f"\n== sweep throughput vs workers ({len(pts)} certificate-only points, "
          "omega_c 5..40 x omega_o 40..140 rad/s) ==")
    evaluate_point(base, pts[0])  # warm, as a worker is after its first point
    t0 = time.perf_counter()
    for p in pts:
        evaluate_point(base, p)
    t_serial = time.perf_counter() - t0
    rates = {1: len(pts) / t_serial}
    print(f"  serial in-process loop        : {t_serial:7.1f} s  {rates[1]:6.2f} designs/s")

    def run(label: str, workers: int, **kw) -> float:
        with tempfile.TemporaryDirectory() as tmp, engine.open_client(**kw) as client:
            client.wait_for_workers(workers, timeout=60)
            res = engine.run_sweep(EVALUATE, base, pts, Path(tmp) / "s", base_key=key,
                                   execution=engine.Execution(client=client))
        rate = len(pts) / res.compute_s
        print(f"  {label:30s}: {res.compute_s:7.1f} s  {rate:6.2f} designs/s (compute phase), "
              f"efficiency {rate / rates[1] / workers:.0%}")
        return rate

    run("LocalCluster, 1 worker", 1, n_workers=1)
    rates[2] = run("LocalCluster, 2 workers", 2, n_workers=2)
    with _external_cluster(2) as addr:
        ext = run("dask scheduler + 2 dask worker", 2, scheduler_address=addr)
    xs = sorted(rates)
    print(f"  throughput ~ workers^{fit_exponent(xs, [rates[x] for x in xs]):.2f} (1 = linear)")
    best = max(rates[2], ext)
    print(f"  a 10,000-point map at {best:.2f} designs/s: {10_000 / best / 60:.1f} min "
          f"(target <= 10 min)")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--points", type=int, default=500,
                    help="sweep points of the workers part (default 500)")
    ap.add_argument("--only", choices=("horizon", "iterations", "workers"),
                    help="run one part only")
    args = ap.parse_args(argv)
    if args.only in (None, "horizon"):
        horizon_scaling(args.repeats)
    if args.only in (None, "iterations"):
        iteration_scaling(args.repeats)
    if args.only in (None, "workers"):
        worker_scaling(args.points)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
