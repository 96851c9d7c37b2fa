"""Closed-loop MPC steps per second: direct Clarabel loop vs a cvxpy Parameter loop (and DAQP).

The closed loop must be fast enough for long scenarios and Monte Carlo tables in CI. The §4.1
scenario (step to 10 deg on the plant of eq. 1, T = 10 ms) is run with
the design of ``examples/certified.toml`` (the paper's Table 1 gains have an unstable ESO, so
no terminal weight P exists for them and their MPC cannot be built). Every loop is the full
closed loop (plant RK4, TD, RH-ESO, Prob 1 every step); only the QP back end differs:

- ``clarabel``: pamcert.simulation.mpc — matrices built once, ``solver.update(q, b)`` per step;
- ``daqp``: the same condensed QP in DAQP's workspace, warm-started active set;
- ``cvxpy``: the same condensed QP as a cvxpy problem with Parameters, ``problem.solve`` per step
  (cvxpy caches the compiled problem; it is solved by Clarabel too; ``benchmarks/cvxpy_mpc.py``).

Targets on this machine: >= 3000 closed-loop steps/s on one core, >= 5x the cvxpy loop, and the
5000-step (50 s) scenario in under 2 s.

Run:  python benchmarks/bench_closed_loop.py [--steps 5000] [--cvxpy-steps 500]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from cvxpy_mpc import CvxpyMPC  # noqa: E402

from pamcert.certificate.lmi import certify_lmi  # noqa: E402
from pamcert.certificate.terminal import terminal_sets  # noqa: E402
from pamcert.certificate.tightening import tighten  # noqa: E402
from pamcert.design.loader import load_design  # noqa: E402
from pamcert.design.scenario import parse_scenarios  # noqa: E402
from pamcert.model import build_model  # noqa: E402
from pamcert.simulation.mpc import QPSolution  # noqa: E402
from pamcert.simulation.run import SimSetup, run_scenario  # noqa: E402


class CvxpyLoopMPC:
    """Adapter: the cvxpy Parameter problem behind the MPCProblem interface of the loop."""

    def __init__(self, mpc) -> None:
        self._mpc = mpc
        self._cvx = CvxpyMPC(mpc)
        self.horizon, self.notes, self.solver = mpc.horizon, mpc.notes, "cvxpy+clarabel"
        self.formulation = mpc.formulation

    def solve(self, x0, lbar, s3_hat) -> QPSolution:
        t0 = time.perf_counter()
        status, H = self._cvx.solve(x0, lbar, s3_hat)
        dt = time.perf_counter() - t0
        if status != "optimal" or H is None:
            return QPSolution("infeasible" if "infeasible" in status else "failed", None,
                              math.nan, status, math.nan, dt, 0)
        p = self._mpc.parameters(x0, lbar, s3_hat)
        return QPSolution("solved", H, self._mpc.cost(H, p), status,
                          self._mpc.residual(H[self._mpc.data.free], p), dt, 0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--design", default=str(ROOT / "examples" / "certified.toml"))
    ap.add_argument("--steps", type=int, default=5000, help="steps of the direct loops")
    ap.add_argument("--cvxpy-steps", type=int, default=500, help="steps of the cvxpy loop")
    ap.add_argument("--repeat", type=int, default=3, help="best of N for the direct loops")
    args = ap.parse_args()

    design = load_design(args.design)
    model = build_model(design)
    lmi, _ = certify_lmi(model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius)
    if lmi is None:
        print(f"{args.design}: no P (LMI infeasible); choose a certifiable design")
        return 2
    t_sound, _ = tighten(design, model, formulation="sound")
    t_paper, _ = tighten(design, model, formulation="paper")
    term, _ = terminal_sets(design, model, t_sound, t_paper)
    T = design.T

    def scenario(steps: int):
        return parse_scenarios([{
            "name": "sec4-1-step", "duration": steps * T, "plant": "model1",
            "reference": {"kind": "step", "value": "10 deg"}, "controllers": ["rh-eso-mpc"]}],
            path="bench", key_lines={})[0]

    d = dataclasses.replace(design, mpc=dataclasses.replace(design.mpc, formulation="sound"))
    rows = []
    results = {}
    setups = {solver: SimSetup(design=d, model=model, P=lmi.P, tightening=t_sound,
                               terminal=term, sigma=None, solver=solver)
              for solver in ("clarabel", "daqp")}
    mpcs = {}
    for solver, setup in setups.items():
        mpc = mpcs[solver] = setup.build_mpc()
        run_scenario(setup, scenario(50), "rh-eso-mpc", mpc=mpc)  # warm-up
        best, run = math.inf, None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            run = run_scenario(setup, scenario(args.steps), "rh-eso-mpc", mpc=mpc,
                               keep_trajectories=False)
            best = min(best, time.perf_counter() - t0)
        results[solver] = (args.steps / best, best, run)
        q = run.metrics.qp
        rows.append((f"direct {solver}", args.steps, best, args.steps / best,
                     q.solve_time_mean_s, q.not_solved_steps))
    setup, mpc = setups["clarabel"], mpcs["clarabel"]
    cvx = CvxpyLoopMPC(setup.build_mpc())
    run_scenario(setup, scenario(5), "rh-eso-mpc", mpc=cvx)  # compile + warm-up
    t0 = time.perf_counter()
    run = run_scenario(setup, scenario(args.cvxpy_steps), "rh-eso-mpc", mpc=cvx,
                       keep_trajectories=False)
    wall = time.perf_counter() - t0
    q = run.metrics.qp
    cvx_rate = args.cvxpy_steps / wall
    rows.append(("cvxpy Parameter (Clarabel)", args.cvxpy_steps, wall, cvx_rate,
                 q.solve_time_mean_s, q.not_solved_steps))

    # the same problem: the first steps of the three loops agree
    short = scenario(200)
    ref = run_scenario(setup, short, "rh-eso-mpc", mpc=mpc)
    other = run_scenario(setup, short, "rh-eso-mpc", mpc=cvx)
    agree = float(np.nanmax(np.abs(ref.u - other.u)))

    print(f"closed loop, scenario sec4-1-step (step 10 deg, model1, T = {T * 1e3:g} ms), design "
          f"{design.name}, QP: {results['clarabel'][2].info['qp_solver']} formulation sound, "
          f"{mpc.n} variables, {mpc.data.A.shape[0]} rows")
    print(f"{'loop':30s} {'steps':>6s} {'wall [s]':>9s} {'steps/s':>9s} {'QP mean [us]':>13s} "
          f"{'unsolved':>8s}")
    for name, steps, w, rate, qm, bad in rows:
        print(f"{name:30s} {steps:6d} {w:9.3f} {rate:9.0f} {1e6 * (qm or 0):13.1f} {bad:8d}")
    clar = results["clarabel"][0]
    daqp = results["daqp"][0]
    print(f"ratio direct clarabel / cvxpy: {clar / cvx_rate:.1f}x   (target >= 5x)")
    print(f"ratio direct daqp / cvxpy:     {daqp / cvx_rate:.1f}x")
    print(f"direct clarabel: {clar:.0f} steps/s (target >= 3000); {args.steps} steps in "
          f"{results['clarabel'][1]:.2f} s (target < 2 s)")
    print(f"direct daqp:     {daqp:.0f} steps/s; {args.steps} steps in "
          f"{results['daqp'][1]:.2f} s")
    print(f"max |u_clarabel - u_cvxpy| over 200 steps: {agree:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
