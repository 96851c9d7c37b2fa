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
from typing import Any

from pamcert.budget import DEFAULT_MAX_SIM_STEPS
from pamcert.checks import Check, verdict_of
from pamcert.design.types import Design
from pamcert.model import build_model, check_consistency, check_stability
from pamcert.progress import Progress
from pamcert.result import CertificationResult

__all__ = ["DEFAULT_MAX_SIM_STEPS", "certify", "simulate", "simulation_steps"]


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


def certify(
    design: Design | str | os.PathLike[str],
    *,
    simulate: bool = True,
    scenario: str | None = None,
    jobs: int = 1,
    progress: Progress | None = None,
    qp_solver: str = "clarabel",
    max_sim_steps: int | None = DEFAULT_MAX_SIM_STEPS,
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
        ``progress(stage, done, total, label)`` (:class:`pamcert.progress.Progress`).
    qp_solver : {"clarabel", "daqp"}
        QP solver of the simulated MPC (see :mod:`pamcert.simulation.mpc`).
    max_sim_steps : int or None
        Budget of closed-loop steps (:func:`simulation_steps`); a design asking for more is
        not simulated and gets an inconclusive ``sim.budget`` check. None: no budget.
    """
    design = _as_design(design)
    from pamcert.certificate.bound import ultimate_bound
    from pamcert.certificate.ledger import paper_vs_derivation
    from pamcert.certificate.lmi import certify_lmi
    from pamcert.certificate.terminal import terminal_sets
    from pamcert.certificate.tightening import tighten

    timings: dict[str, float] = {}
    checks: list[Check] = []

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        out = fn()
        timings[name] = time.perf_counter() - t0
        return out

    model = timed("model", lambda: build_model(design))
    checks += [
        timed("model.consistency", lambda: check_consistency(model, design.gains.beta)),
        check_stability(model, design.gains.beta, design.gains.k),
    ]
    lmi, lmi_checks = timed("lmi", lambda: certify_lmi(
        model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius))
    checks += lmi_checks

    formulation = design.mpc.formulation
    tight, tight_checks = timed("sets", lambda: tighten(design, model))
    checks += tight_checks
    other = "paper" if formulation == "sound" else "sound"
    tight_other, _ = tighten(design, model, formulation=other)
    tight_sound = tight if formulation == "sound" else tight_other
    tight_paper = tight if formulation == "paper" else tight_other

    def terminal_progress(iteration: int, rows: int) -> None:
        if progress is not None:
            progress("terminal", iteration, None, f"{rows} rows")

    terminal, terminal_checks = timed("terminal", lambda: terminal_sets(
        design, model, tight_sound, tight_paper, progress=terminal_progress))
    checks += terminal_checks

    bound = None
    P = None if lmi is None else lmi.P
    if P is not None:
        bound, bound_checks = timed("bound", lambda: ultimate_bound(design, model, tight, P))
        checks += bound_checks
    else:
        checks.append(Check("bound.finite", "skip", None,
                            "no ultimate bound: there is no Lyapunov matrix P (LMI infeasible)",
                            key="gains"))

    local = None
    term_sound = None if terminal is None else terminal.sound
    if P is None:
        why = "there is no Lyapunov matrix P (LMI infeasible): no MPC law to linearise"
    elif formulation != "sound":
        why = ("the local bound is derived for the sound formulation's QP (the paper's rows "
               "leave eps1(i-1..i-3) unbounded and its terminal box is not a certified RPI set)")
    elif term_sound is None or term_sound.status != "converged":
        why = (f"the sound terminal set did not converge (status "
               f"{getattr(term_sound, 'status', None)!r}): the QP's terminal rows are not final")
    else:
        why = ""
    if why:
        checks += [Check("bound.local_invariant", "skip", None, f"no local bound: {why}",
                         key="mpc"),
                   Check("bound.local", "skip", None, f"no local bound: {why}", key="mpc")]
    else:
        from pamcert.certificate.local_bound import local_bound

        local, local_checks = timed("local_bound", lambda: local_bound(
            design, model, tight, terminal, P))
        checks += local_checks

    simulation = None
    wanted = simulation_steps(design, scenario) if simulate else 0
    if simulate and design.scenarios and max_sim_steps is not None and wanted > max_sim_steps:
        checks.append(Check(
            "sim.budget", "inconclusive", float(max_sim_steps - wanted),
            f"scenarios not simulated: they ask for {wanted:,} closed-loop steps (every "
            f"controller and Monte Carlo run), more than the budget of {max_sim_steps:,}; "
            f"shorten the scenarios or fewer Monte Carlo runs, or raise --max-sim-steps",
            key="scenario"))
    elif simulate and design.scenarios:
        if P is None:
            checks.append(Check("sim.all", "skip", None,
                                "scenarios not simulated: the MPC needs the terminal weight P, "
                                "and the LMI is infeasible", key="scenario"))
        else:
            from pamcert.simulation import simulate_design

            def sim_progress(done: int, total: int, label: str) -> None:
                if progress is not None:
                    progress("simulation", done, total, label)

            certificate_verdict = verdict_of(checks)
            simulation, sim_checks = timed("simulation", lambda: simulate_design(
                design, model, P=P, tightening=tight, terminal=terminal,
                sigma=None if bound is None else bound.sigma, local=local, jobs=jobs,
                progress=sim_progress, scenario=scenario,
                certified=certificate_verdict == "certified", qp_solver=qp_solver))
            checks += sim_checks

    from pamcert.certificate.assumptions import (
        analyse_assumptions,
        assumption_checks,
        assumption_ledger,
    )

    analysis = timed("assumptions", lambda: analyse_assumptions(design, model))
    ledger, assume_checks = assumption_checks(
        design, assumption_ledger(design, model, analysis), simulation)
    checks += assume_checks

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
    qp_solver: str = "clarabel",
    max_sim_steps: int | None = DEFAULT_MAX_SIM_STEPS,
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
                   qp_solver=qp_solver, max_sim_steps=max_sim_steps).simulation
