"""The simulation stage: every scenario for each of its controllers, then Monte Carlo.

:func:`simulate_design` is the stage entry of the pipeline: it runs the scenarios
(:func:`pamcert.simulation.run.run_scenario`), cross-checks each by its rh-eso-mpc run
(:func:`pamcert.simulation.checks.scenario_checks`), runs the ``[monte_carlo]`` table
(:func:`pamcert.simulation.montecarlo.run_monte_carlo`) and returns a
:class:`SimulationResult` with the ``sim.*`` checks. One MPC is built per formulation and
reused by every run of it.

Checks: ``sim.<name>.feasible``, ``.constraints``, ``.assumptions``, ``.lyapunov``, ``.bound``,
``.requirement`` per scenario (decided by its ``rh-eso-mpc`` run; baselines are
informational); with ``[monte_carlo]`` the same seven as ``sim.monte_carlo.<kind>`` over all
runs (worst case with its seed).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcert.checks import Check
from pamcert.design.scenario import MonteCarlo, Scenario
from pamcert.jsonutil import jsonable
from pamcert.simulation.checks import check_smoothness, scenario_checks
from pamcert.simulation.local import LocalBoundTest
from pamcert.simulation.montecarlo import MapFn, Progress, run_monte_carlo
from pamcert.simulation.run import Run, SimSetup, SimulationBudgetExceeded, run_scenario
from pamcert.simulation.steps import steps_of

__all__ = ["SimulationResult", "simulate_design"]


@dataclass(frozen=True)
class SimulationResult:
    """Everything the simulation stage produced.

    Attributes
    ----------
    runs : tuple of Run
        Scenario × controller runs, in file order.
    monte_carlo : dict or None
        Monte Carlo summary (per metric and check the worst run with its seed).
    qp_stats : dict
        QP size and solver, and over all rh-eso-mpc steps: solves, status counts, solve
        time mean/p99/max [s], iterations.
    checks : tuple of Check
        The ``sim.*`` checks (also returned separately by :func:`simulate_design`).
    scenarios : tuple of Scenario
    notes : tuple of str
    """

    runs: tuple[Run, ...]
    monte_carlo: dict | None
    qp_stats: dict
    checks: tuple[Check, ...] = ()
    scenarios: tuple[Scenario, ...] = ()
    notes: tuple[str, ...] = ()

    def run(self, scenario: str, controller: str = "rh-eso-mpc") -> Run:
        """The run of ``controller`` on ``scenario``.

        Raises
        ------
        KeyError
            No such run.
        """
        for r in self.runs:
            if r.scenario == scenario and r.controller == controller:
                return r
        raise KeyError((scenario, controller))

    def without_wall_clock(self) -> SimulationResult:
        """This result without wall-clock measurements (per-run loop times, QP solve times and
        their statistics, the Monte Carlo worst solve time): what a reproducible output shows.
        Every number that remains is a function of the design and the software."""
        timing_keys = ("solve_time_mean_s", "solve_time_p99_s", "solve_time_max_s")
        runs = tuple(dataclasses.replace(r, metrics=r.metrics.without_wall_clock(),
                                         qp_solve_time=None) for r in self.runs)

        def drop(stats: dict) -> dict:
            out = {k: v for k, v in stats.items() if k not in timing_keys}
            if isinstance(out.get("other_formulations"), dict):
                out["other_formulations"] = {f: drop(v)
                                             for f, v in out["other_formulations"].items()}
            return out

        mc = self.monte_carlo
        if mc is not None:
            worst = {k: v for k, v in mc.get("worst", {}).items()
                     if not k.endswith(timing_keys)}
            mc = {**mc, "worst": worst}
        return dataclasses.replace(self, runs=runs, qp_stats=drop(self.qp_stats),
                                   monte_carlo=mc)

    def to_dict(self, include_trajectories: bool = False) -> dict:
        """The JSON ``"simulation"`` section."""
        return {
            "units": {"angle": "rad", "time": "s", "cost_J": "rad^2 s (tracking) + "
                      "0.01 u^2 s (input, u dimensionless)"},
            "scenarios": [s.to_dict() for s in self.scenarios],
            "runs": [r.to_dict(include_trajectories) for r in self.runs],
            "monte_carlo": jsonable(self.monte_carlo),
            "qp": jsonable(self.qp_stats),
            "checks": [c.id for c in self.checks],
            "notes": list(self.notes),
        }


def _qp_stats(mpc: Any, runs: list[Run]) -> dict:
    data = mpc.data
    times, iters, counts = [], [], {}
    for r in runs:
        q = r.metrics.qp
        if r.controller != "rh-eso-mpc" or q is None:
            continue
        for k, v in q.status_counts.items():
            counts[k] = counts.get(k, 0) + v
        if r.qp_solve_time is not None:
            times.append(r.qp_solve_time)
            iters.append(r.qp_iterations)
    all_t = np.concatenate(times) if times else np.array([])
    all_t = all_t[np.isfinite(all_t)]
    all_i = np.concatenate(iters) if iters else np.array([])
    return {
        "solver": mpc.solver,
        "formulation": mpc.formulation,
        "variables": int(mpc.n),
        "variables_full": int(data.n_full),
        "rows": int(data.A.shape[0]),
        "parameter_only_rows": len(data.names_p),
        "solves": int(all_t.size),
        "status_counts": counts,
        "solve_time_mean_s": float(all_t.mean()) if all_t.size else None,
        "solve_time_p99_s": float(np.percentile(all_t, 99)) if all_t.size else None,
        "solve_time_max_s": float(all_t.max()) if all_t.size else None,
        "iterations_mean": float(all_i.mean()) if all_i.size else None,
        "iterations_max": int(all_i.max()) if all_i.size else None,
        "notes": list(mpc.notes),
    }


def _budget_check(scenarios: list[Scenario], finished: list[str], stopped: tuple[str, int, int],
                  mc: MonteCarlo | None, summary: dict | None, budget: float, elapsed: float,
                  mc_note: str) -> Check:
    """``sim.budget`` inconclusive: the wall-clock budget ran out; what ran and what did not."""
    not_run = [s.name for s in scenarios if s.name not in finished]
    what, k, n = stopped
    if what == "monte carlo":
        where = f"stopped in the Monte Carlo runs ({k} of {n} finished)"
    else:
        where = f"stopped in {what} at step {k:,} of {n:,} (that scenario's checks dropped)"
    ran = ", ".join(finished) if finished else "none"
    missing = ", ".join(not_run) if not_run else "none"
    if mc is not None and (summary is None or summary.get("runs_completed", 0) < mc.runs):
        missing += f"; Monte Carlo ({mc.runs} runs)" if summary is None else ""
    return Check("sim.budget", "inconclusive", float(budget - elapsed),
                 f"simulation stopped after {elapsed:.0f} s, over the wall-clock budget of "
                 f"{budget:.0f} s: {where}; scenarios checked: {ran}; not run: {missing}"
                 f"{mc_note}; use --qp-solver daqp, a shorter mpc.horizon or shorter "
                 f"scenarios, or raise --max-sim-seconds", key="scenario")


def simulate_design(design, model, *, P, tightening, terminal, sigma, local=None,
                    sampled_local=None, jobs: int = 1,
                    progress: Progress | None = None, scenario: str | None = None,
                    keep_trajectories: bool = True, qp_solver: str = "daqp",
                    certified: bool | None = None, map_fn: MapFn | None = None,
                    max_seconds: float | None = None
                    ) -> tuple[SimulationResult, list[Check]]:
    """Simulation stage: every scenario (or the named one) for each of its controllers,
    plus Monte Carlo when ``design.monte_carlo`` is set.

    Parameters
    ----------
    design : Design
        With validated :class:`~pamcert.design.scenario.Scenario` objects in ``design.scenarios``.
    model : pamcert.model.Model
    P : ndarray (8, 8)
        Terminal weight (LMI stage).
    tightening : pamcert.certificate.tightening.Tightening
        For the design's formulation.
    terminal : pamcert.certificate.terminal.TerminalSets or None
    sigma : float or None
        Ultimate bound σ (bound stage).
    local : pamcert.certificate.local_bound.LocalBoundResult, optional
        The local bound (docs/derivation.md §15); its polytope O and transient bounds are
        tested on every rh-eso-mpc run (``sim.<name>.local_bound``).
    sampled_local : pamcert.certificate.sampled_loop.SampledPolytope, optional
        The real sampled loop's invariant polytope, tested on every rh-eso-mpc run
        (``sim.<name>.sampled_local``).
    jobs : int
        Worker processes for the Monte Carlo runs (:func:`pamcert.workers.process_map`).
    progress : callable, optional
        ``progress(done, total, label)``.
    scenario : str, optional
        Only this scenario (Monte Carlo runs only if it is the perturbed one).
    keep_trajectories : bool
    qp_solver : {"daqp", "clarabel", "auto", "clarabel-condensed"}
        QP solver of the MPC (:data:`pamcert.simulation.mpc.SOLVERS`; default DAQP, which
        agrees with Clarabel on every shipped scenario, tests/test_mpc.py).
    certified : bool, optional
        Whether the certificate stages certified the design; a failing cross-check of a
        certified design under its assumptions is then reported as a contradiction.
    map_fn : callable, optional
        ``map_fn(fn, items)`` for the Monte Carlo runs, results in item order (e.g. the
        ``map`` of a caller's process pool); overrides ``jobs``.
    max_seconds : float, optional
        Wall-clock budget of the stage: when it passes, the run under way is dropped, the
        remaining runs are not started, and an inconclusive ``sim.budget`` check lists what
        was and was not run (the checks of the finished scenarios stay).

    Returns
    -------
    (SimulationResult, list of Check)

    Raises
    ------
    ValueError
        ``scenario`` names no scenario of the design.
    """
    scenarios = [s for s in design.scenarios if scenario is None or s.name == scenario]
    if scenario is not None and not scenarios:
        raise ValueError(f"no scenario named {scenario!r}")
    setup = SimSetup(design=design, model=model, P=np.asarray(P, dtype=float),
                     tightening=tightening, terminal=terminal,
                     sigma=None if sigma is None else float(sigma), solver=qp_solver,
                     certified=certified, local=LocalBoundTest.of(local),
                     sampled_local=sampled_local)
    mpcs: dict[str, Any] = {}

    def mpc_for(s: Scenario):
        f = s.formulation or design.mpc.formulation
        if f not in mpcs:
            mpcs[f] = setup.for_scenario(s).build_mpc()
        return mpcs[f]

    mc = design.monte_carlo
    mc_scen = None
    if isinstance(mc, MonteCarlo):
        mc_scen = next((s for s in scenarios if s.name == mc.scenario), None)
    steps_of_run = {s.name: steps_of(s.duration, design.T) for s in scenarios}
    total = (sum(len(s.controllers) * steps_of_run[s.name] for s in scenarios)
             + (mc.runs * steps_of_run[mc_scen.name] if mc_scen else 0))
    t0 = time.monotonic()
    deadline = None if max_seconds is None else t0 + float(max_seconds)
    done = 0
    runs: list[Run] = []
    checks: list[Check] = []
    finished: list[str] = []
    stopped: tuple[str, int, int] | None = None  # (run, steps done, steps) when over budget
    for s in scenarios:
        mpc_run = None
        scenario_runs: list[Run] = []
        for ctrl in s.controllers:
            is_mpc = ctrl == "rh-eso-mpc"
            label = f"{s.name} / {ctrl}"

            def on_steps(k: int, n: int, label: str = label, done: int = done) -> None:
                if progress:
                    progress(done + k, total, f"{label}: step {k:,}/{n:,}")

            try:
                run = run_scenario(setup, s, ctrl, mpc=mpc_for(s) if is_mpc else None,
                                   keep_trajectories=keep_trajectories, deadline=deadline,
                                   on_steps=on_steps)
            except SimulationBudgetExceeded as exc:
                stopped = (label, exc.steps_done, exc.steps)
                break
            if is_mpc:
                mpc_run = run
            scenario_runs.append(run)
            done += steps_of_run[s.name]
        if stopped is not None:
            break
        runs += scenario_runs
        finished.append(s.name)
        checks += scenario_checks(setup, s, mpc_run)
        checks.append(check_smoothness(setup.for_scenario(s), s, scenario_runs))
    summary = None
    mc_note = ""
    if mc_scen is not None and stopped is None:
        per = steps_of_run[mc_scen.name]

        def mc_progress(k: int, n: int, label: str) -> None:
            if progress:
                progress(done + (k - done) * per, total, label)

        summary, mc_checks = run_monte_carlo(setup, mc, mc_scen, jobs=jobs, map_fn=map_fn,
                                             progress=mc_progress, done0=done, total=total,
                                             deadline=deadline)
        completed = 0 if summary is None else summary["runs_completed"]
        if completed < mc.runs:
            mc_note = f"; Monte Carlo: {completed} of {mc.runs} runs finished"
            stopped = ("monte carlo", completed, mc.runs)
        checks += mc_checks
    if stopped is not None:
        checks.append(_budget_check(scenarios, finished, stopped, mc if mc_scen else None,
                                    summary, float(max_seconds or 0.0),
                                    time.monotonic() - t0, mc_note))
    main = mpcs.get(design.mpc.formulation) or (next(iter(mpcs.values())) if mpcs
                                                  else setup.build_mpc())
    stats = _qp_stats(main, [r for r in runs if r.info.get("formulation")
                             in (None, main.formulation)])
    if len(mpcs) > 1:
        stats["other_formulations"] = {
            f: _qp_stats(m, [r for r in runs if r.info.get("formulation") == f])
            for f, m in mpcs.items() if m is not main}
    notes = ["Δd neglected in the certificate (as in the paper); the simulation reports the "
             "largest |Δd|"] if design.constraints.dw_max is None else []
    for m in mpcs.values():
        notes += [f"{m.formulation}: {n}" for n in m.notes]
    result = SimulationResult(runs=tuple(runs), monte_carlo=summary, qp_stats=stats,
                              checks=tuple(checks), scenarios=tuple(scenarios),
                              notes=tuple(notes))
    return result, checks
