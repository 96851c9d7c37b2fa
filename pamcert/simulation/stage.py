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
from dataclasses import dataclass, field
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

__all__ = ["SimulationOptions", "SimulationResult", "simulate_design"]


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


@dataclass(frozen=True)
class SimulationOptions:
    """How :func:`simulate_design` runs (every field a keyword of it too).

    Attributes
    ----------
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
    """

    jobs: int = 1
    progress: Progress | None = None
    scenario: str | None = None
    keep_trajectories: bool = True
    qp_solver: str = "daqp"
    certified: bool | None = None
    map_fn: MapFn | None = None
    max_seconds: float | None = None


class _MPCs:
    """One MPC per formulation, built when a scenario first needs it, reused by every run."""

    def __init__(self, setup: SimSetup) -> None:
        self.setup = setup
        self.by_formulation: dict[str, Any] = {}

    def for_scenario(self, s: Scenario):
        f = s.formulation or self.setup.design.mpc.formulation
        if f not in self.by_formulation:
            self.by_formulation[f] = self.setup.for_scenario(s).build_mpc()
        return self.by_formulation[f]

    def main(self):
        """The MPC of the design's formulation (or the first built; built when none is)."""
        mpcs = self.by_formulation
        return mpcs.get(self.setup.design.mpc.formulation) or (
            next(iter(mpcs.values())) if mpcs else self.setup.build_mpc())


@dataclass
class _Ledger:
    """What the stage has run so far: steps done of the total, runs, checks, the scenarios
    finished, and where the budget stopped it ((run, steps done, steps) or None)."""

    total: int
    done: int = 0
    runs: list[Run] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    finished: list[str] = field(default_factory=list)
    stopped: tuple[str, int, int] | None = None


def _scenario_runs(setup: SimSetup, s: Scenario, mpcs: _MPCs, opts: SimulationOptions,
                   deadline: float | None, ledger: _Ledger) -> list[Run] | None:
    """Every controller of one scenario (None when the budget stopped a run)."""
    runs: list[Run] = []
    done = ledger.done
    for ctrl in s.controllers:
        label = f"{s.name} / {ctrl}"

        def on_steps(k: int, n: int, label: str = label, done: int = done) -> None:
            if opts.progress:
                opts.progress(done + k, ledger.total, f"{label}: step {k:,}/{n:,}")

        try:
            run = run_scenario(setup, s, ctrl,
                               mpc=mpcs.for_scenario(s) if ctrl == "rh-eso-mpc" else None,
                               keep_trajectories=opts.keep_trajectories, deadline=deadline,
                               on_steps=on_steps)
        except SimulationBudgetExceeded as exc:
            ledger.stopped = (label, exc.steps_done, exc.steps)
            return None
        runs.append(run)
        done += steps_of(s.duration, setup.design.T)
    ledger.done = done
    return runs


def _all_scenarios(setup: SimSetup, scenarios: list[Scenario], mpcs: _MPCs,
                   opts: SimulationOptions, deadline: float | None, ledger: _Ledger) -> None:
    """The scenarios in file order, each cross-checked by its rh-eso-mpc run, until the budget
    stops one."""
    for s in scenarios:
        runs = _scenario_runs(setup, s, mpcs, opts, deadline, ledger)
        if runs is None:
            return
        ledger.runs += runs
        ledger.finished.append(s.name)
        mpc_run = next((r for r in reversed(runs) if r.controller == "rh-eso-mpc"), None)
        ledger.checks += scenario_checks(setup, s, mpc_run)
        ledger.checks.append(check_smoothness(setup.for_scenario(s), s, runs))


def _monte_carlo(setup: SimSetup, mc: MonteCarlo, scenario: Scenario, opts: SimulationOptions,
                 deadline: float | None, ledger: _Ledger) -> tuple[dict | None, str]:
    """The ``[monte_carlo]`` runs; their checks go to the ledger. Returns (summary, note on
    the runs the budget cut)."""
    per = steps_of(scenario.duration, setup.design.T)
    done, total = ledger.done, ledger.total

    def mc_progress(k: int, n: int, label: str) -> None:
        if opts.progress:
            opts.progress(done + (k - done) * per, total, label)

    summary, mc_checks = run_monte_carlo(setup, mc, scenario, jobs=opts.jobs,
                                         map_fn=opts.map_fn, progress=mc_progress, done0=done,
                                         total=total, deadline=deadline)
    ledger.checks += mc_checks
    completed = 0 if summary is None else summary["runs_completed"]
    if completed < mc.runs:
        ledger.stopped = ("monte carlo", completed, mc.runs)
        return summary, f"; Monte Carlo: {completed} of {mc.runs} runs finished"
    return summary, ""


def _stats_and_notes(design, mpcs: _MPCs, runs: list[Run]) -> tuple[dict, list[str]]:
    """The QP statistics (per formulation) and the notes of the stage."""
    main = mpcs.main()
    stats = _qp_stats(main, [r for r in runs if r.info.get("formulation")
                             in (None, main.formulation)])
    if len(mpcs.by_formulation) > 1:
        stats["other_formulations"] = {
            f: _qp_stats(m, [r for r in runs if r.info.get("formulation") == f])
            for f, m in mpcs.by_formulation.items() if m is not main}
    notes = ["Δd neglected in the certificate (as in the paper); the simulation reports the "
             "largest |Δd|"] if design.constraints.dw_max is None else []
    for m in mpcs.by_formulation.values():
        notes += [f"{m.formulation}: {n}" for n in m.notes]
    return stats, notes


def _options(options: SimulationOptions | None, fields: dict[str, Any]) -> SimulationOptions:
    """``options`` with the keyword overrides ``fields`` (a TypeError names an unknown one)."""
    base = options if options is not None else SimulationOptions()
    return dataclasses.replace(base, **fields) if fields else base


def simulate_design(design, model, *, P, tightening, terminal, sigma, local=None,
                    sampled_local=None, options: SimulationOptions | None = None,
                    **option_fields: Any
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
    sampled_local : pamcert.certificate.sampled.SampledPolytope, optional
        The real sampled loop's invariant polytope, tested on every rh-eso-mpc run
        (``sim.<name>.sampled_local``).
    options : SimulationOptions, optional
        How to run (jobs, progress, scenario, keep_trajectories, qp_solver, certified,
        map_fn, max_seconds).
    **option_fields
        Any field of :class:`SimulationOptions` as a keyword (overrides ``options``).

    Returns
    -------
    (SimulationResult, list of Check)

    Raises
    ------
    ValueError
        ``scenario`` names no scenario of the design.
    TypeError
        A keyword that is no field of :class:`SimulationOptions`.
    """
    opts = _options(options, option_fields)
    scenarios = [s for s in design.scenarios if opts.scenario is None or s.name == opts.scenario]
    if opts.scenario is not None and not scenarios:
        raise ValueError(f"no scenario named {opts.scenario!r}")
    setup = SimSetup(design=design, model=model, P=np.asarray(P, dtype=float),
                     tightening=tightening, terminal=terminal,
                     sigma=None if sigma is None else float(sigma), solver=opts.qp_solver,
                     certified=opts.certified, local=LocalBoundTest.of(local),
                     sampled_local=sampled_local)
    mpcs = _MPCs(setup)
    mc = design.monte_carlo
    mc_scen = None
    if isinstance(mc, MonteCarlo):
        mc_scen = next((s for s in scenarios if s.name == mc.scenario), None)
    total = (sum(len(s.controllers) * steps_of(s.duration, design.T) for s in scenarios)
             + (mc.runs * steps_of(mc_scen.duration, design.T) if mc_scen else 0))
    t0 = time.monotonic()
    deadline = None if opts.max_seconds is None else t0 + float(opts.max_seconds)
    ledger = _Ledger(total=total)
    _all_scenarios(setup, scenarios, mpcs, opts, deadline, ledger)
    summary, mc_note = None, ""
    if mc_scen is not None and ledger.stopped is None:
        summary, mc_note = _monte_carlo(setup, mc, mc_scen, opts, deadline, ledger)
    if ledger.stopped is not None:
        ledger.checks.append(_budget_check(scenarios, ledger.finished, ledger.stopped,
                                           mc if mc_scen else None, summary,
                                           float(opts.max_seconds or 0.0),
                                           time.monotonic() - t0, mc_note))
    stats, notes = _stats_and_notes(design, mpcs, ledger.runs)
    checks = ledger.checks
    result = SimulationResult(runs=tuple(ledger.runs), monte_carlo=summary, qp_stats=stats,
                              checks=tuple(checks), scenarios=tuple(scenarios),
                              notes=tuple(notes))
    return result, checks
