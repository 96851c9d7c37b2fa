"""The certification pipeline: model → LMI → sets → terminal → bounds → simulation.

:func:`certify` runs every stage on one design and returns one
:class:`~pamcert.result.CertificationResult`; :func:`simulate` returns only the closed-loop
part. Both accept a validated :class:`~pamcert.design.Design` or the path of a design file.
They know nothing of terminals or exit codes (that is :mod:`pamcert.cli`). Heavy modules are
imported here lazily, so that ``import pamcert`` stays fast.

Examples
--------
>>> import pamcert
>>> result = pamcert.certify("examples/certified.toml", simulate=False)  # doctest: +SKIP
>>> result.verdict, [c.id for c in result.failing()]                       # doctest: +SKIP
('certified', [])
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pamcert.budget import DEFAULT_MAX_SIM_STEPS
from pamcert.checks import Check, verdict_of
from pamcert.design.types import Design
from pamcert.model import build_model, check_consistency, check_stability
from pamcert.progress import Progress, ProgressEvent, stage_progress
from pamcert.result import CertificationResult

__all__ = ["DEFAULT_MAX_SIM_STEPS", "certify", "simulate", "simulation_estimate",
           "simulation_steps", "simulation_steps_split"]


def _as_design(design_or_path: Design | str | os.PathLike[str]) -> Design:
    if isinstance(design_or_path, Design):
        return design_or_path
    if isinstance(design_or_path, str | os.PathLike):
        from pamcert.design.loader import load_design

        return load_design(design_or_path)
    raise TypeError(f"expected a Design or the path of a design file, got "
                    f"{type(design_or_path).__name__}")


def simulation_steps(design: Design, scenario: str | None = None) -> int:
    """Closed-loop steps the design's scenarios ask for (every controller, Monte Carlo runs).

    A scenario of duration D simulates :func:`~pamcert.simulation.steps.steps_of` (D, T)
    steps per controller (D/T rounded half up, at least one: the count the runs use); the
    Monte Carlo table adds ``runs`` runs of its base scenario (the proposed controller only).
    """
    from pamcert.simulation.steps import steps_of

    steps = 0
    for s in design.scenarios:
        if scenario is None or s.name == scenario:
            steps += steps_of(s.duration, design.T) * len(s.controllers)
    mc = design.monte_carlo
    if mc is not None:
        base = next((s for s in design.scenarios if s.name == mc.scenario), None)
        if base is not None and (scenario is None or scenario == mc.scenario):
            steps += mc.runs * steps_of(base.duration, design.T)
    return steps


def simulation_steps_split(design: Design, scenario: str | None = None) -> tuple[int, int]:
    """(MPC steps, baseline steps) of :func:`simulation_steps`: the rh-eso-mpc runs (Monte Carlo
    included) solve a QP every step, the ADRC and PD runs do not."""
    from pamcert.simulation.steps import steps_of

    mpc = base = 0
    for s in design.scenarios:
        if scenario is None or s.name == scenario:
            n = steps_of(s.duration, design.T)
            k = sum(1 for c in s.controllers if c == "rh-eso-mpc")
            mpc += n * k
            base += n * (len(s.controllers) - k)
    mc = design.monte_carlo
    if mc is not None:
        b = next((s for s in design.scenarios if s.name == mc.scenario), None)
        if b is not None and (scenario is None or scenario == mc.scenario):
            mpc += mc.runs * steps_of(b.duration, design.T)
    return mpc, base


def simulation_estimate(design: Design, setup: Any, *, scenario: str | None = None,
                        probe_steps: int = 30, warmup: int = 5, jobs: int = 1) -> dict:
    """Seconds the scenarios will take, from a short timed probe (before the real runs).

    The QP is built once (``setup.build_mpc()``, a :class:`pamcert.simulation.run.SimSetup`) and the
    first scenario with an rh-eso-mpc run is simulated for ``probe_steps`` steps: t_qp is the
    median QP solve time after ``warmup`` steps (the first solves include the solver's setup),
    t_step the rest of a closed-loop step (wall time per step minus QP time). Then

        seconds ≈ n_mpc (t_qp + t_step) + n_base t_step,

    with n_mpc, n_base from :func:`simulation_steps_split` (Monte Carlo runs divided over
    min(jobs, runs) workers). The QP size is reported with it (variables, two-sided rows, and
    the nonzeros the solver factorises), which is what makes t_qp grow with the horizon.
    """
    import dataclasses
    import math

    import numpy as np

    from pamcert.simulation.run import run_scenario
    from pamcert.simulation.steps import steps_of

    mpc = setup.build_mpc()
    probe_s = next((s for s in design.scenarios if "rh-eso-mpc" in s.controllers
                    and (scenario is None or s.name == scenario)), None)
    n_mpc, n_base = simulation_steps_split(design, scenario)
    mc = design.monte_carlo
    if mc is not None and jobs > 1 and (scenario is None or scenario == mc.scenario):
        b = next((s for s in design.scenarios if s.name == mc.scenario), None)
        if b is not None:
            per = steps_of(b.duration, design.T)
            n_mpc -= mc.runs * per - math.ceil(mc.runs / min(jobs, mc.runs)) * per
    size = {"variables": int(mpc.n), "rows": int(mpc.data.A.shape[0]),
            "solver": mpc.solver}
    sq = mpc.data.sparse
    size["factorised_nonzeros"] = (int(sq.P.nnz + sq.A_eq.nnz + sq.A_in.nnz)
                                   if sq is not None and mpc.solver in ("clarabel", "auto")
                                   else int(mpc.n * (mpc.n + 1) // 2
                                            + np.count_nonzero(mpc.data.A)))
    if probe_s is None:
        return {"seconds": 0.0, "probe_steps": 0, **size}
    k = max(probe_steps, warmup + 5)
    probe = dataclasses.replace(probe_s, duration=k * design.T,
                                controllers=("rh-eso-mpc",))
    run = run_scenario(setup, probe, "rh-eso-mpc", mpc=mpc, keep_trajectories=False)
    qp = np.asarray(run.qp_solve_time, dtype=float)
    qp = qp[np.isfinite(qp)]
    t_qp = float(np.median(qp[warmup:])) if qp.size > warmup else float(np.median(qp))
    wall = float(run.metrics.wall_time_s)
    t_step = max(wall / k - float(qp.mean()), 0.0)
    return {"seconds": n_mpc * (t_qp + t_step) + n_base * t_step, "qp_seconds_per_step": t_qp,
            "other_seconds_per_step": t_step, "mpc_steps": n_mpc, "baseline_steps": n_base,
            "probe_steps": k, "probe_wall_s": wall, **size}


def _over_estimate_check(e: dict, budget: float) -> Check:
    """``sim.budget`` inconclusive: the probe's estimate is above the wall-clock budget."""
    per_step = 1e3 * (e["qp_seconds_per_step"] + e["other_seconds_per_step"])
    return Check(
        "sim.budget", "inconclusive", float(budget - e["seconds"]),
        f"scenarios not simulated (none of them was run): estimated {e['seconds']:.0f} s > "
        f"wall-clock budget {budget:.0f} s ({e['mpc_steps']:,} MPC steps x {per_step:.3g} ms "
        f"+ {e['baseline_steps']:,} baseline steps, from a {e['probe_steps']}-step probe; QP "
        f"{e['variables']} variables, {e['rows']} rows, {e['factorised_nonzeros']:,} "
        f"nonzeros, solver {e['solver']}); use --qp-solver daqp, a shorter mpc.horizon or "
        f"shorter scenarios, or raise --max-sim-seconds", key="scenario")


def certify(
    design: Design | str | os.PathLike[str],
    *,
    simulate: bool = True,
    scenario: str | None = None,
    jobs: int = 1,
    progress: Progress | None = None,
    qp_solver: str = "daqp",
    max_sim_steps: int | None = DEFAULT_MAX_SIM_STEPS,
    max_sim_seconds: float | None = None,
) -> CertificationResult:
    """Run every certificate stage (and, unless ``simulate=False``, the scenarios).

    Parameters
    ----------
    design : Design or path
        A validated design (:func:`pamcert.load_design`) or the path of a design file.
    simulate : bool
        Run the closed-loop cross-checks of the design's ``[[scenario]]`` tables.
    scenario : str, optional
        Only this scenario.
    jobs : int
        Worker processes for Monte Carlo runs.
    progress : callable, optional
        ``progress(event)`` with a :class:`pamcert.progress.ProgressEvent` per step of the
        terminal-set iteration and of the simulation (:class:`pamcert.progress.Progress`).
    qp_solver : {"daqp", "clarabel", "auto", "clarabel-condensed"}
        QP solver of the simulated MPC (see :mod:`pamcert.simulation.mpc`); default DAQP
        (same verdicts as Clarabel on every shipped scenario). Clarabel stays the SDP solver
        of the LMI stage.
    max_sim_steps : int or None
        Budget of closed-loop steps (:func:`simulation_steps`); a design asking for more is
        not simulated and gets an inconclusive ``sim.budget`` check. None: no budget.
    max_sim_seconds : float or None
        Wall-clock budget of the simulation stage. Before the runs, a timed probe
        (:func:`simulation_estimate`) predicts their time: a design estimated above the
        budget is not simulated; during the runs, the stage stops when the budget passes.
        Either way ``sim.budget`` is inconclusive and says what was and was not run. None: no
        time budget (``pamcert check`` uses :data:`pamcert.budget.DEFAULT_MAX_SIM_SECONDS`).
    """
    design = _as_design(design)
    run = _StageLog()
    model, lmi = _model_stages(design, run)
    P = None if lmi is None else lmi.P
    from pamcert.certificate.disturbances import disturbance_stage

    disturbances, _ = disturbance_stage(design, model)
    tight, tight_other, terminal = _set_stages(design, model, disturbances, run, progress)
    bound = _bound_stage(design, model, tight, P, run)
    local, why_no_local = _local_bound_stage(design, model, tight, terminal, P, run)
    sampled = _sampled_loop_stage(design, model, tight, terminal, P, local, why_no_local, run)
    stages = _Stages(model=model, lmi=lmi, tight=tight, tight_other=tight_other,
                     terminal=terminal, bound=bound, local=local, sampled=sampled,
                     disturbances=disturbances)
    simulation = _simulation_stage(
        design, stages, run, simulate=simulate, scenario=scenario, jobs=jobs,
        progress=progress, qp_solver=qp_solver, max_sim_steps=max_sim_steps,
        max_sim_seconds=max_sim_seconds)
    return _result(design, stages, run, simulation)


class _StageLog:
    """The checks and the per-stage wall-clock times collected by :func:`certify`."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self.checks: list[Check] = []

    def timed(self, name: str, fn: Callable[[], Any]) -> Any:
        """``fn()``, its time recorded under ``name``."""
        t0 = time.perf_counter()
        out = fn()
        self.timings[name] = time.perf_counter() - t0
        return out


def _model_stages(design: Design, run: _StageLog) -> tuple[Any, Any]:
    """The lifted model, its consistency and stability checks, and the LMI certificate."""
    from pamcert.certificate.lmi import lmi_stage

    model = run.timed("model", lambda: build_model(design))
    run.checks += [
        run.timed("model.consistency", lambda: check_consistency(model, design.gains.beta)),
        check_stability(model, design.gains.beta, design.gains.k),
    ]
    lmi, lmi_checks = run.timed("lmi", lambda: lmi_stage(design, model))
    run.checks += lmi_checks
    return model, lmi


def _set_stages(design: Design, model: Any, disturbances: Any, run: _StageLog,
                progress: Progress | None) -> tuple[Any, Any, Any]:
    """Tightened sets of both formulations (the design's checked), from the one disturbance
    model, and the terminal sets."""
    from pamcert.certificate.terminal import terminal_sets
    from pamcert.certificate.tightening import tighten

    formulation = design.mpc.formulation
    tight, tight_checks = run.timed("sets", lambda: tighten(design, model,
                                                            disturbances=disturbances))
    run.checks += tight_checks
    other = "paper" if formulation == "sound" else "sound"
    tight_other, _ = tighten(design, model, formulation=other, disturbances=disturbances)
    tight_sound = tight if formulation == "sound" else tight_other
    tight_paper = tight if formulation == "paper" else tight_other
    terminal, terminal_checks = run.timed("terminal", lambda: terminal_sets(
        design, model, tight_sound, tight_paper,
        progress=stage_progress(progress, "terminal")))
    run.checks += terminal_checks
    return tight, tight_other, terminal


def _bound_stage(design: Design, model: Any, tight: Any, P: Any, run: _StageLog) -> Any:
    """The ultimate bound (None, with a skipped check, when there is no P)."""
    from pamcert.certificate.bound import ultimate_bound

    if P is None:
        run.checks.append(Check("bound.finite", "skip", None,
                                "no ultimate bound: there is no Lyapunov matrix P (LMI "
                                "infeasible)", key="gains"))
        return None
    bound, bound_checks = run.timed("bound", lambda: ultimate_bound(design, model, tight, P))
    run.checks += bound_checks
    return bound


def _why_no_local_bound(design: Design, terminal: Any, P: Any) -> str:
    """Why the local bound cannot be derived ("" when it can)."""
    term_sound = None if terminal is None else terminal.sound
    if P is None:
        return "there is no Lyapunov matrix P (LMI infeasible): no MPC law to linearise"
    if design.mpc.formulation != "sound":
        return ("the local bound is derived for the sound formulation's QP (the paper's rows "
                "leave eps1(i-1..i-3) unbounded and its terminal box is not a certified RPI "
                "set)")
    if term_sound is None or term_sound.status != "converged":
        return (f"the sound terminal set did not converge (status "
                f"{None if term_sound is None else term_sound.status!r}): the QP's terminal "
                f"rows are not final")
    return ""


def _local_bound_stage(design: Design, model: Any, tight: Any, terminal: Any, P: Any,
                       run: _StageLog) -> tuple[Any, str]:
    """The local bound, or None and the reason (both its checks skipped)."""
    why = _why_no_local_bound(design, terminal, P)
    if why:
        run.checks += [Check("bound.local_invariant", "skip", None, f"no local bound: {why}",
                             key="mpc"),
                       Check("bound.local", "skip", None, f"no local bound: {why}", key="mpc")]
        return None, why
    from pamcert.certificate.local_bound import local_bound

    local, local_checks = run.timed("local_bound", lambda: local_bound(
        design, model, tight, terminal, P))
    run.checks += local_checks
    return local, why


def _sampled_loop_stage(design: Design, model: Any, tight: Any, terminal: Any, P: Any,
                        local: Any, why_no_local: str, run: _StageLog) -> Any:
    """The real sampled loop (:func:`_sampled_stage`); skipped checks when there is no P."""
    if P is None:
        run.checks += [Check(i, "skip", None, "the real sampled loop is not analysed: there "
                             "is no Lyapunov matrix P (LMI infeasible): no MPC law to "
                             "linearise", key="mpc")
                       for i in ("sampled.stability", "sampled.local_invariant",
                                 "sampled.local_bound")]
        return None
    sampled, sampled_checks = run.timed("sampled", lambda: _sampled_stage(
        design, model, tight, terminal, P, local, why_no_local))
    run.checks += sampled_checks
    return sampled


@dataclass(frozen=True)
class _Stages:
    """The results of the certificate stages, as :func:`certify` wires them (its results
    before the simulation: ``sampled`` is the pair (stability, local bound) of the real
    sampled loop, each None when not computed)."""

    model: Any
    lmi: Any
    tight: Any
    tight_other: Any
    terminal: Any
    bound: Any
    local: Any
    sampled: Any
    disturbances: Any

    @property
    def P(self) -> Any:
        return None if self.lmi is None else self.lmi.P


def _simulation_stage(design: Design, stages: _Stages, run: _StageLog, *, simulate: bool,
                      scenario: str | None, jobs: int, progress: Progress | None,
                      qp_solver: str, max_sim_steps: int | None,
                      max_sim_seconds: float | None) -> Any:
    """The closed-loop scenarios within the step and time budgets (None when not run)."""
    model, tight, terminal, P = stages.model, stages.tight, stages.terminal, stages.P
    bound, local, sampled = stages.bound, stages.local, stages.sampled
    wanted = simulation_steps(design, scenario) if simulate else 0
    if not (simulate and design.scenarios):
        return None
    if max_sim_steps is not None and wanted > max_sim_steps:
        run.checks.append(Check(
            "sim.budget", "inconclusive", float(max_sim_steps - wanted),
            f"scenarios not simulated: they ask for {wanted:,} closed-loop steps (every "
            f"controller and Monte Carlo run), more than the budget of {max_sim_steps:,}; "
            f"shorten the scenarios or fewer Monte Carlo runs, or raise --max-sim-steps",
            key="scenario"))
        return None
    if P is None:
        run.checks.append(Check("sim.all", "skip", None,
                                "scenarios not simulated: the MPC needs the terminal weight P, "
                                "and the LMI is infeasible", key="scenario"))
        return None
    from pamcert.simulation import SimSetup, simulate_design

    certificate_verdict = verdict_of(run.checks)
    sigma = None if bound is None else bound.sigma
    if max_sim_seconds is not None:
        setup = SimSetup(design=design, model=model, P=P, tightening=tight,
                         terminal=terminal, sigma=sigma, solver=qp_solver)
        if progress is not None:
            progress(ProgressEvent("simulation", 0, None, "estimating the simulation time"))
        estimate = run.timed("simulation.estimate", lambda: simulation_estimate(
            design, setup, scenario=scenario, jobs=jobs))
        if estimate is not None and estimate["seconds"] > max_sim_seconds:
            run.checks.append(_over_estimate_check(estimate, float(max_sim_seconds)))
            return None

    poly = run.timed("sampled.polytope", lambda: _sampled_polytope(design, model, sampled))
    simulation, sim_checks = run.timed("simulation", lambda: simulate_design(
        design, model, P=P, tightening=tight, terminal=terminal, sigma=sigma, local=local,
        sampled_local=poly, jobs=jobs, progress=stage_progress(progress, "simulation"),
        scenario=scenario,
        certified=certificate_verdict == "certified", qp_solver=qp_solver,
        max_seconds=max_sim_seconds))
    run.checks += sim_checks
    return simulation


def _sampled_polytope(design: Design, model: Any, sampled: Any) -> Any:
    """The real loop's invariant polytope O_s the simulation tests (None when the certificate
    proved no ``sampled.local_invariant``, or O_s is not found)."""
    if sampled is None or sampled[1] is None or not sampled[1].levels["q_ss"].invariant:
        return None
    from pamcert.certificate.sampled import sampled_polytope

    return sampled_polytope(design, model, sampled[1])


def _sampled_stage(design, model, tight, terminal, P, local, why_no_local=""):
    """The real sampled loop (docs/derivation.md §17): the unconstrained MPC law of the local
    bound stage (built here when that stage returned none: the QP's rows do not change its
    unconstrained minimiser, so the law exists whenever P does) closed around the continuous
    plant under a zero-order hold; checks ``sampled.stability`` and, when the QP's rows are
    final (the local bound's conditions), ``sampled.local_invariant``, ``sampled.local_bound``."""
    from pamcert.certificate.local_bound import local_bound_inputs
    from pamcert.certificate.sampled import (
        sampled_local_bound,
        sampled_local_checks,
        sampled_stability,
    )

    if local is not None:
        law, rows = local.law, local.rows
    else:
        _, law, rows, _ = local_bound_inputs(design, model, tight, terminal, P)
    stab, checks = sampled_stability(design, model, law.K0)
    if why_no_local:
        lb = None
        checks += sampled_local_checks(design, None, why_no_local)
    elif stab.rho_max < 1.0:
        try:
            lb = sampled_local_bound(design, model, law.K0, rows)
        except ValueError as exc:  # e.g. no contracting power of M within the search
            lb = None
            checks += sampled_local_checks(design, None, f"the support sums do not converge "
                                           f"({exc})", decided=True)
        else:
            checks += sampled_local_checks(design, lb)
    else:
        lb = None
        checks += sampled_local_checks(design, None, "the real sampled loop is unstable "
                                       "(sampled.stability)")
    return (stab, lb), checks


def _result(design: Design, stages: _Stages, run: _StageLog, simulation: Any
            ) -> CertificationResult:
    """The assumption ledger (with the simulation's evidence, when there is one), the
    paper-vs-derivation table, and the one result of every stage."""
    checks, timings = run.checks, run.timings
    model, lmi, tight, tight_other = stages.model, stages.lmi, stages.tight, stages.tight_other
    terminal, bound, local, sampled = stages.terminal, stages.bound, stages.local, stages.sampled
    disturbances = stages.disturbances
    from pamcert.certificate.assumptions import (
        analyse_assumptions,
        assumption_checks,
        assumption_ledger,
    )
    from pamcert.certificate.paper_comparison import paper_vs_derivation

    t0 = time.perf_counter()
    analysis = analyse_assumptions(design, model, disturbances=disturbances)
    ledger, assume_checks = assumption_checks(
        design, assumption_ledger(design, model, analysis), simulation)
    timings["assumptions"] = time.perf_counter() - t0
    checks = [*checks, *assume_checks]

    formulation = design.mpc.formulation
    tight_sound = tight if formulation == "sound" else tight_other
    tight_paper = tight if formulation == "paper" else tight_other
    comparisons = paper_vs_derivation(design, model, lmi=lmi, tightening_sound=tight_sound,
                                      tightening_paper=tight_paper, terminal=terminal,
                                      bound=bound)
    return CertificationResult(
        design=design,
        checks=tuple(checks),
        model=model,
        lmi=lmi,
        tightening=tight,
        tightening_other=tight_other,
        terminal=terminal,
        bound=bound,
        local_bound=local,
        sampled=None if sampled is None else sampled[0],
        sampled_local=None if sampled is None else sampled[1],
        simulation=simulation,
        paper_vs_derivation=tuple(comparisons),
        assumptions=ledger,
        timings=timings,
    )


def simulate(
    design: Design | str | os.PathLike[str],
    *,
    scenario: str | None = None,
    jobs: int = 1,
    progress: Progress | None = None,
    qp_solver: str = "daqp",
    max_sim_steps: int | None = DEFAULT_MAX_SIM_STEPS,
    max_sim_seconds: float | None = None,
):
    """Closed-loop runs of the design's scenarios (the certificate stages run first: the MPC
    needs the terminal weight P and the terminal set).

    Parameters are those of :func:`certify`.

    Returns
    -------
    pamcert.simulation.SimulationResult or None
        None when nothing was simulated (no scenario, no P, or over the budget); the
        certification result's checks say why (:func:`certify` returns them).
    """
    return certify(design, simulate=True, scenario=scenario, jobs=jobs, progress=progress,
                   qp_solver=qp_solver, max_sim_steps=max_sim_steps,
                   max_sim_seconds=max_sim_seconds).simulation
