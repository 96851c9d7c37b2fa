"""How the certificate's time grows: with the MPC horizon and with terminal-set iterations.

Usage::

    python benchmarks/bench_scaling.py [--repeats 3]

1. ``pamcert.certify(..., simulate=False)`` on ``examples/certified.toml`` with
   ``mpc.horizon`` = Ts = 5, 10, 20, 50: best-of-N wall time per stage, and the exponent b of a
   least-squares fit t ≈ a·Ts^b (log-log) for the whole certificate and for each stage.
2. The sound terminal set's Kolmanovsky–Gilbert iteration capped at j = 4, 8, 16, 32, 64
   iterations on a slowly converging design (the certified example with ω_c = 8 rad/s and
   Ts = 20): time and rows vs j with the fitted exponent, the kernel (one incremental HiGHS
   model) beside the earlier path (a fresh ``scipy.optimize.linprog`` per LP) in the same run.

Figures are printed, never asserted (this is not a test).
"""

from __future__ import annotations

import argparse
import re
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


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    horizon_scaling(args.repeats)
    iteration_scaling(args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
