"""Monte Carlo: the rh-eso-mpc controller on randomly perturbed copies of one scenario.

Run k perturbs the scenario (initial state, observer start, disturbance scale) with the seed
``mc.run_seeds()[k]`` (:meth:`pamcert.design.scenario.MonteCarlo.sample`), so the result does
not depend on how the runs are spread over worker processes. Every run is cross-checked like a
scenario (:func:`pamcert.simulation.checks.scenario_checks`); the summary keeps, per metric of
:data:`WORST_METRICS` and per check kind, the worst run with its seed, and the checks
``sim.monte_carlo.<kind>`` summarise the kinds over all runs.

The runs go through a ``map``-like callable (default :func:`pamcert.workers.process_map` with
``jobs`` workers), so that a caller with its own pool can lend it.
"""

from __future__ import annotations

import functools
import math
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcert.checks import Check
from pamcert.design.scenario import MonteCarlo, Scenario
from pamcert.jsonutil import finite_or_none, jsonable
from pamcert.progress import StageProgress
from pamcert.simulation.checks import CHECK_KINDS, scenario_checks
from pamcert.simulation.metrics import RunMetrics
from pamcert.simulation.run import SimSetup, SimulationBudgetExceeded, run_scenario
from pamcert.workers import process_map

__all__ = ["WORST_METRICS", "MapFn", "MonteCarloRun", "Progress", "perturbation_text",
           "run_monte_carlo", "sample_plant"]

Progress = StageProgress
"""``progress(done, total, label)``: :data:`pamcert.progress.StageProgress` (the simulation
stage's counter; the name stays for the modules that import it from here)."""

MapFn = Callable[[Callable[[Any], Any], Iterable[Any]], Iterable[Any]]
"""Like the built-in ``map(fn, items)``: the results in item order."""

WORST_METRICS: tuple[tuple[str, Callable[[RunMetrics], float | int | None]], ...] = (
    ("cost_J", lambda m: m.cost_J),
    ("max_tracking_error", lambda m: m.max_tracking_error),
    ("rms_tracking_error", lambda m: m.rms_tracking_error),
    ("max_abs_u", lambda m: m.max_abs_u),
    ("max_abs_w_d", lambda m: m.max_abs_w_d),
    ("max_abs_theta", lambda m: m.max_abs_theta),
    ("max_abs_omega", lambda m: m.max_abs_omega),
    ("max_abs_q", lambda m: m.max_abs_q),
    ("max_abs_dd", lambda m: m.max_abs_dd),
    ("constraints.violation_steps", lambda m: m.constraints.violation_steps),
    ("constraints.worst_relative_excess", lambda m: m.constraints.worst_relative_excess),
    ("qp.not_solved_steps", lambda m: None if m.qp is None else m.qp.not_solved_steps),
    ("qp.solve_time_max_s", lambda m: None if m.qp is None else m.qp.solve_time_max_s),
    ("lyapunov.worst_slack", lambda m: None if m.lyapunov is None else m.lyapunov.worst_slack),
    ("max_tracking_norm_after_entry", lambda m: m.max_tracking_norm_after_entry),
    ("local_bound.worst_ratio",
     lambda m: None if m.local_bound is None else m.local_bound.worst_ratio),
    ("local_bound.exits", lambda m: None if m.local_bound is None else m.local_bound.exits),
)
"""(name in the summary's ``"worst"`` table, metric of a run); the largest value is the worst."""


@dataclass(frozen=True)
class MonteCarloRun:
    """One Monte Carlo run: its index and seed, the perturbation, metrics and checks by kind."""

    run: int
    seed: int
    perturbation: dict[str, Any]
    metrics: RunMetrics
    checks: dict[str, Check]


_MPCS: dict[str, Any] = {}
"""The MPC of the current Monte Carlo in this process (built once per worker)."""


class _RunOne:
    """Picklable ``fn((k, seed)) -> MonteCarloRun`` that builds its MPC once per process."""

    def __init__(self, setup: SimSetup, scenario: Scenario, mc: MonteCarlo,
                 deadline: float | None = None) -> None:
        self.deadline = deadline
        self.setup = setup.for_scenario(scenario)
        self.scenario = scenario
        self.mc = mc
        self.key = uuid.uuid4().hex

    def mpc(self) -> Any:
        mpc = _MPCS.get(self.key)
        if mpc is None:
            _MPCS.clear()
            mpc = _MPCS[self.key] = self.setup.build_mpc()
        return mpc

    def __call__(self, task: tuple[int, int]) -> MonteCarloRun:
        k, seed = task
        pert: dict[str, Any] = dict(self.mc.sample(seed, self.scenario))
        plant = sample_plant(self.setup.design.plant_range, k, seed)
        if plant:
            pert["plant"] = plant
        run = run_scenario(self.setup, self.scenario, "rh-eso-mpc", mpc=self.mpc(),
                           s0=pert["s0"], s_hat0=pert["s_hat0"],
                           disturbance_scale=pert["disturbance_scale"],
                           keep_trajectories=False, plant_parameters=plant or None,
                           deadline=self.deadline)
        checks = scenario_checks(self.setup, self.scenario, run, prefix="mc")
        return MonteCarloRun(run=k, seed=seed, perturbation=jsonable(pert),
                             metrics=run.metrics,
                             checks={c.id.split(".", 1)[1]: c for c in checks})


def sample_plant(ranges: dict[str, tuple[float, float]], run: int, seed: int
                 ) -> dict[str, float]:
    """The true plant's parameters of Monte Carlo run ``run`` (docs/derivation.md §12).

    The first 2^p runs (p ranged parameters) take the vertices of the box in binary order
    (bit j of ``run`` picks the upper end of the j-th parameter), later runs draw uniformly
    from the box with their own seed. Empty without ``[plant.range]``.

    Examples
    --------
    >>> sample_plant({"m": (0.9, 1.1)}, 0, 1), sample_plant({"m": (0.9, 1.1)}, 1, 1)
    ({'m': 0.9}, {'m': 1.1})
    """
    if not ranges:
        return {}
    names = sorted(ranges)
    if run < 2 ** len(names):
        return {n: float(ranges[n][(run >> j) & 1]) for j, n in enumerate(names)}
    rng = np.random.default_rng([seed, 12])
    return {n: float(rng.uniform(*ranges[n])) for n in names}


def _worst(results: list[MonteCarloRun]) -> dict[str, Any]:
    worst: dict[str, Any] = {}
    for name, metric in WORST_METRICS:
        best: tuple[float, MonteCarloRun] | None = None
        for r in results:
            v = metric(r.metrics)
            if v is None or not isinstance(v, int | float) or not math.isfinite(v):
                continue
            if best is None or v > best[0]:
                best = (v, r)
        if best is not None:
            worst[name] = {"value": best[0], "run": best[1].run, "seed": best[1].seed,
                           "perturbation": best[1].perturbation}
    return worst


def _worst_plant(results: list[MonteCarloRun]) -> dict[str, Any] | None:
    """The sampled plant of the run with the largest |Δd| (None without ``[plant.range]``)."""
    best: tuple[float, MonteCarloRun] | None = None
    for r in results:
        v = r.metrics.max_abs_dd
        if "plant" in r.perturbation and v is not None and math.isfinite(v) \
                and (best is None or v > best[0]):
            best = (v, r)
    if best is None:
        return None
    r = best[1]
    return {"parameters": r.perturbation["plant"], "run": r.run, "seed": r.seed,
            "metric": "max_abs_dd", "value": best[0],
            "max_abs_w_d": r.metrics.max_abs_w_d}


def perturbation_text(pert: dict[str, Any]) -> str:
    """A Monte Carlo perturbation in words with units (angles in degrees), e.g. ``theta(0) =
    0.7315 deg, theta'(0) = -0.583 deg/s, observer on the plant, disturbance x 1.12``."""
    deg = 180.0 / math.pi
    parts = []
    s0 = pert.get("s0")
    if s0 is not None:
        parts.append(f"theta(0) = {float(s0[0]) * deg:.4g} deg, "
                     f"theta'(0) = {float(s0[1]) * deg:.4g} deg/s")
    sh = pert.get("s_hat0")
    if isinstance(sh, str):
        parts.append("observer on the plant" if sh == "plant" else f"observer start {sh}")
    elif sh is not None:
        parts.append(f"s_hat(0) = ({float(sh[0]) * deg:.4g} deg, {float(sh[1]) * deg:.4g} "
                     f"deg/s, {float(sh[2]):.4g} rad/s^2)")
    scale = pert.get("disturbance_scale")
    if scale is not None:
        parts.append(f"disturbance x {float(scale):.3g}")
    return ", ".join(parts)


def _summary_check(kind: str, results: list[MonteCarloRun], mc: MonteCarlo,
                   scenario: Scenario) -> tuple[dict[str, Any], Check]:
    statuses = [r.checks[kind].status for r in results]
    counts = {s: statuses.count(s) for s in sorted(set(statuses))}
    fails = [r for r in results if r.checks[kind].status == "fail"]
    margins = [(r.checks[kind].margin, r) for r in results if r.checks[kind].margin is not None]
    wm = min(margins, key=lambda x: x[0]) if margins else None
    margin = None if wm is None else finite_or_none(wm[0])
    table = {"status_counts": counts, "worst_margin": margin,
             "worst_seed": None if wm is None else wm[1].seed}
    runs = f"{mc.runs}" if len(results) == mc.runs else f"{len(results)} of {mc.runs}"
    base = (f"Monte Carlo, {runs} runs of scenario {scenario.name!r} (seed {mc.seed}): "
            f"{', '.join(f'{k}: {v}' for k, v in counts.items())}")
    cid = f"sim.monte_carlo.{kind}"
    if fails:
        f0 = fails[0]
        return table, Check(cid, "fail", margin,
                            f"{base}; first failing run {f0.run} (seed {f0.seed}, "
                            f"{perturbation_text(f0.perturbation)}): {f0.checks[kind].message}",
                            key="monte_carlo")
    if all(s == "pass" for s in statuses):
        extra = ("" if wm is None else
                 f"; worst margin {wm[0]:.4g} (run {wm[1].run}, seed {wm[1].seed})")
        return table, Check(cid, "pass", margin, base + extra, key="monte_carlo")
    if all(s in ("pass", "warn") for s in statuses):
        w0 = next(r for r in results if r.checks[kind].status == "warn")
        return table, Check(cid, "warn", margin,
                            f"{base}; e.g. run {w0.run} (seed {w0.seed}): "
                            f"{w0.checks[kind].message}", key="monte_carlo")
    if all(s == "skip" for s in statuses):
        return table, Check(cid, "skip", None, base, key="monte_carlo")
    if all(s in ("pass", "warn", "skip") for s in statuses):
        w0 = next(r for r in results if r.checks[kind].status == "warn")
        return table, Check(cid, "warn", margin,
                            f"{base}; first warning, run {w0.run} (seed {w0.seed}): "
                            f"{w0.checks[kind].message}", key="monte_carlo")
    return table, Check(cid, "inconclusive", margin, base, key="monte_carlo")


def run_monte_carlo(setup: SimSetup, mc: MonteCarlo, scenario: Scenario, *, jobs: int = 1,
                    map_fn: MapFn | None = None, progress: Progress | None = None,
                    done0: int = 0, total: int | None = None,
                    deadline: float | None = None) -> tuple[dict | None, list[Check]]:
    """Monte Carlo runs of the rh-eso-mpc controller on the perturbed scenario.

    Parameters
    ----------
    setup : SimSetup
        The design's setup (specialised here for the scenario).
    mc : MonteCarlo
    scenario : Scenario
        The perturbed scenario (``mc.scenario``).
    jobs : int
        Worker processes of the default ``map_fn`` (:func:`pamcert.workers.process_map`).
    map_fn : callable, optional
        ``map_fn(fn, items)`` yielding ``fn(item)`` in item order, e.g. an executor's ``map``;
        ``fn`` is picklable and builds its MPC once per process. Overrides ``jobs``.
    progress : callable, optional
        ``progress(done0 + runs done, total, label)`` after each run.
    done0, total : int
        Offset and total for ``progress`` (default total: the number of runs).
    deadline : float, optional
        A :func:`time.monotonic` time: runs stop when it passes (the summary's
        ``runs_completed`` says how many finished; None summary when none did).

    Returns
    -------
    (summary, checks)
        The JSON-native summary (``runs``, ``seed``, ``scenario``, ``settings``, ``worst``,
        ``checks``, ``per_run``) and the seven ``sim.monte_carlo.<kind>`` checks.
    """
    tasks = list(enumerate(mc.run_seeds()))
    total = total if total is not None else len(tasks)
    one = _RunOne(setup, scenario, mc, deadline)
    mapper = map_fn if map_fn is not None else functools.partial(process_map, jobs=jobs)
    results: list[MonteCarloRun] = []
    it = iter(mapper(one, tasks))
    try:
        for j, res in enumerate(it):
            results.append(res)
            if progress:
                progress(done0 + j + 1, total, f"monte carlo {j + 1}/{len(tasks)}")
    except SimulationBudgetExceeded:
        close = getattr(it, "close", None)
        if close is not None:
            close()
    finally:
        _MPCS.pop(one.key, None)
    if not results:
        return None, []
    results.sort(key=lambda r: r.run)
    per_check: dict[str, Any] = {}
    checks: list[Check] = []
    for kind in CHECK_KINDS:
        per_check[kind], check = _summary_check(kind, results, mc, scenario)
        checks.append(check)
    summary = {"runs": mc.runs, "runs_completed": len(results), "seed": mc.seed,
               "scenario": scenario.name,
               "settings": mc.to_dict(), "worst": _worst(results), "checks": per_check,
               "worst_plant": _worst_plant(results),
               "per_run": [{"run": r.run, "seed": r.seed, "perturbation": r.perturbation,
                            "statuses": {k: c.status for k, c in r.checks.items()},
                            "cost_J": r.metrics.cost_J,
                            "max_tracking_error": r.metrics.max_tracking_error}
                           for r in results]}
    return summary, checks
