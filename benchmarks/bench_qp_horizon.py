"""Time per closed-loop MPC step against the horizon Ts, for every QP solver.

``mpc.horizon = 50`` once made ``pamcert check`` run for 25 minutes: Clarabel on the condensed
QP (dense, 194 variables x 936 one-sided rows at Ts = 50) factorises a dense KKT system every
iteration, a cost growing like Ts³ (~0.3 s per step at Ts = 50). The state-space form
(pamcert.simulation.mpc.SparseQP, the ``clarabel`` solver) keeps the prediction model as sparse
equality rows (cost linear in Ts); DAQP (the default) works on the condensed form with a warm
start. The baseline is ``clarabel-condensed``, the old default.

For each Ts it builds the certified example with that horizon, runs 200 steps of its 8 deg
step scenario with each solver and prints the median QP time per step. Targets: at Ts = 50,
clarabel (state-space) >= 10x faster than the baseline and a 1,000-step scenario in under 10 s
with either default solver.

Run:  python benchmarks/bench_qp_horizon.py [--steps 200] [--horizons 5 20 50]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main() -> int:
    from pamcert.design.loader import load_design
    from pamcert.pipeline import certify
    from pamcert.simulation.run import SimSetup, run_scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--horizons", type=int, nargs="+", default=[5, 20, 50])
    args = ap.parse_args()
    base = load_design(ROOT / "examples" / "certified.toml")
    scen = next(s for s in base.scenarios if s.name == "step-8deg")
    scen = dataclasses.replace(scen, duration=args.steps * base.T, controllers=("rh-eso-mpc",))
    print(f"{'Ts':>4} {'solver':>20} {'QP ms/step (median)':>20} {'wall s':>8}")
    for N in args.horizons:
        d = dataclasses.replace(base, mpc=dataclasses.replace(base.mpc, horizon=N),
                                scenarios=(scen,), monte_carlo=None)
        cert = certify(d, simulate=False)
        times = {}
        for solver in ("clarabel-condensed", "clarabel", "daqp"):
            setup = SimSetup(design=d, model=cert.model, P=cert.lmi.P,
                             tightening=cert.tightening, terminal=cert.terminal,
                             sigma=cert.bound.sigma, solver=solver)
            t0 = time.perf_counter()
            run = run_scenario(setup, scen, "rh-eso-mpc", keep_trajectories=False)
            wall = time.perf_counter() - t0
            qp = np.asarray(run.qp_solve_time, dtype=float)
            times[solver] = float(np.median(qp[5:]))
            print(f"{N:>4} {solver:>20} {1e3 * times[solver]:>20.3f} {wall:>8.2f}")
        print(f"{N:>4} {'speed-up vs baseline':>20}   clarabel x"
              f"{times['clarabel-condensed'] / times['clarabel']:.1f}, daqp x"
              f"{times['clarabel-condensed'] / times['daqp']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
