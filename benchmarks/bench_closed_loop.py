"""Closed-loop MPC steps per second, beside the bare DAQP solve of the same QPs.

The §4.1 scenario (step to 10 deg on the plant of eq. 1, T = 10 ms) is run with the design of
``examples/certified.toml`` (the paper's Table 1 gains have an unstable ESO, so no terminal
weight P exists for them and their MPC cannot be built). Every loop is the full closed loop
(plant RK4, TD, RH-ESO, Prob 1 every step, the metrics afterwards). Printed, all measured in
this run:

- ``bare DAQP``: DAQP's ``update`` + ``solve`` alone on the QPs of the run (their data
  precomputed, the warm start as in the loop) — the floor a step cannot go below;
- ``loop``: :func:`pamcert.simulation.run.run_scenario` with DAQP (the default: the fused QP
  step, the check of DAQP's solutions and their costs deferred to the end of the run), and the
  same loop with the MPC's general path (``MPCProblem(fast=False)``, every step checked);
- ``baseline``: the loop of an earlier revision of the package (``--baseline-rev``, extracted
  with ``git archive`` into a temporary folder and run in a subprocess), when git has it.

Target (issue: a closed loop near the QP's own speed): a step <= 3x the bare DAQP solve.
Times are CPU seconds of this process (``time.process_time``; on a loaded machine wall time
mostly measures the other processes) and, for reference, wall seconds; best of ``--repeat``.

``--solvers`` adds the older comparison: the same loop with Clarabel (state-space form) and
with a cvxpy Parameter problem (``benchmarks/cvxpy_mpc.py``).

Run:  python benchmarks/bench_closed_loop.py [--steps 5000] [--baseline-rev REV] [--solvers]

(``--baseline-rev`` with the revision before a change gives before and after in one run.)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from closed_loop_run import build, scenario, time_loop  # noqa: E402

from pamcert.simulation.mpc import MPCProblem, QPSolution  # noqa: E402
from pamcert.simulation.run import SimSetup, run_scenario  # noqa: E402

BASELINE_REV = "12bd08a"
"""The revision before the closed-loop speed-up (plain per-step arrays, RK4 calling the
right-hand side, the general QP path)."""


def baseline(rev: str, design: str, steps: int, repeat: int) -> dict | None:
    """CPU and wall seconds of the loop at revision ``rev`` (None if git cannot give it)."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "pamcert"],
                                     check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        except (OSError, subprocess.CalledProcessError) as exc:
            print(f"baseline {rev}: not measured ({exc})")
            return None
        env = {**os.environ, "PYTHONPATH": tmp}
        script = ROOT / "benchmarks" / "closed_loop_run.py"
        out = subprocess.run([sys.executable, str(script), design, str(steps), str(repeat)],
                             env=env, capture_output=True, text=True, cwd=tmp)
        if out.returncode != 0:
            print(f"baseline {rev}: failed\n{out.stderr[-2000:]}")
            return None
        return json.loads(out.stdout.strip().splitlines()[-1])


def bare_daqp(mpc: MPCProblem, setup: SimSetup, steps: int, repeat: int, T: float) -> float:
    """CPU seconds per step of DAQP's update + solve alone on the QPs of the loop."""
    fast = mpc.deferred
    captured: list[np.ndarray] = []
    solve = fast.solve_deferred

    def record(p: np.ndarray):
        captured.append(p.copy())
        return solve(p)

    fast.solve_deferred = record  # type: ignore[method-assign]
    try:
        run_scenario(setup, scenario(steps, T), "rh-eso-mpc", mpc=mpc, keep_trajectories=False)
    finally:
        del fast.solve_deferred
    k = fast.cuts
    data = [(y[:k[1]], y[k[1]:k[2]], y[k[2]:k[3]])
            for y in (fast.S.dot(p) + fast.c for p in captured)]
    model = fast.model
    best = math.inf
    for _ in range(repeat):
        c0 = time.process_time()
        for f, bu, bl in data:
            model.update(f=f, bupper=bu, blower=bl)
            model.solve()
        best = min(best, time.process_time() - c0)
    return best / len(data)


def solvers_comparison(d, model, lmi, ts, term, steps: int, cvxpy_steps: int,
                       repeat: int) -> None:
    """The older table: Clarabel (state-space form) and a cvxpy Parameter loop."""
    from cvxpy_mpc import CvxpyMPC

    T = d.T

    class CvxpyLoopMPC:
        """Adapter: the cvxpy Parameter problem behind the MPCProblem interface."""

        def __init__(self, mpc) -> None:
            self._mpc, self._cvx = mpc, CvxpyMPC(mpc)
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

    setup = SimSetup(design=d, model=model, P=lmi.P, tightening=ts, terminal=term,
                     sigma=None, solver="clarabel")
    cpu, wall = time_loop(setup, setup.build_mpc(), steps, repeat, T)
    cvx = CvxpyLoopMPC(setup.build_mpc())
    run_scenario(setup, scenario(5, T), "rh-eso-mpc", mpc=cvx)  # compile + warm-up
    t0 = time.perf_counter()
    run_scenario(setup, scenario(cvxpy_steps, T), "rh-eso-mpc", mpc=cvx,
                 keep_trajectories=False)
    cvx_rate = cvxpy_steps / (time.perf_counter() - t0)
    print(f"direct clarabel: {steps / wall:9.0f} steps/s wall ({steps / cpu:.0f} CPU; target "
          f">= 3000); cvxpy Parameter loop {cvx_rate:.0f} steps/s; ratio "
          f"{steps / wall / cvx_rate:.1f}x (target >= 5x)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--design", default=str(ROOT / "examples" / "certified.toml"))
    ap.add_argument("--steps", type=int, default=5000, help="steps of each loop")
    ap.add_argument("--repeat", type=int, default=3, help="best of N")
    ap.add_argument("--baseline-rev", default=BASELINE_REV,
                    help="git revision of the baseline loop ('' to skip)")
    ap.add_argument("--solvers", action="store_true",
                    help="also the Clarabel and cvxpy loops (the older comparison)")
    ap.add_argument("--cvxpy-steps", type=int, default=500)
    args = ap.parse_args()

    d, model, lmi, ts, term = build(args.design)
    if lmi is None:
        print(f"{args.design}: no P (LMI infeasible); choose a certifiable design")
        return 2
    T = d.T
    setup = SimSetup(design=d, model=model, P=lmi.P, tightening=ts, terminal=term, sigma=None,
                     solver="daqp")
    mpc = setup.build_mpc()
    general = MPCProblem(mpc.data, mpc.horizon, solver="daqp", formulation=mpc.formulation,
                         notes=mpc.notes, fast=False)
    rows = []
    base = baseline(args.baseline_rev, args.design, args.steps, args.repeat) \
        if args.baseline_rev else None
    cpu, wall = time_loop(setup, mpc, args.steps, args.repeat, T)
    rows.append(("loop (DAQP, fused QP step)", cpu, wall))
    gcpu, gwall = time_loop(setup, general, args.steps, args.repeat, T)
    rows.append(("loop, general QP path", gcpu, gwall))
    if base is not None:
        rows.append((f"baseline loop at {args.baseline_rev}", base["cpu"], base["wall"]))
    bare = bare_daqp(mpc, setup, args.steps, args.repeat, T)

    print(f"closed loop, scenario sec4-1-step (step 10 deg, model1, T = {T * 1e3:g} ms), design "
          f"{d.name}, QP: DAQP, formulation sound, {mpc.n} variables, "
          f"{mpc.data.A.shape[0]} two-sided rows; {args.steps} steps, best of {args.repeat}")
    print(f"{'':34s} {'CPU us/step':>12s} {'steps/s CPU':>12s} {'steps/s wall':>13s} "
          f"{'x bare DAQP':>12s}")
    print(f"{'bare DAQP update + solve':34s} {1e6 * bare:12.1f} {1 / bare:12.0f} {'':>13s} "
          f"{1.0:12.2f}")
    n = args.steps
    for name, c, w in rows:
        print(f"{name:34s} {1e6 * c / n:12.1f} {n / c:12.0f} {n / w:13.0f} "
              f"{c / n / bare:12.2f}")
    ratio = cpu / n / bare
    print(f"a step costs {ratio:.2f}x the bare DAQP solve (target <= 3x: "
          f"{'met' if ratio <= 3 else 'not met'}); {n / cpu:.0f} steps/s CPU")
    if base is not None:
        print(f"speed-up over the baseline loop: {base['cpu'] / cpu:.2f}x CPU, "
              f"{base['wall'] / wall:.2f}x wall")
    if args.solvers:
        solvers_comparison(d, model, lmi, ts, term, args.steps, args.cvxpy_steps,
                           args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
