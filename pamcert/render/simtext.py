"""Console table of the closed-loop metrics, per scenario and controller."""

from __future__ import annotations

import math

from pamcert.result import CertificationResult

__all__ = [
    "DEG",
    "render_metrics",
]

DEG = 180.0 / math.pi


def _fmt(x, scale: float = 1.0, spec: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x * scale, spec)


def render_metrics(result: CertificationResult) -> str:
    """A table: cost J, tracking error after the settle time, max |u|, violations, QP.

    Angles are shown in degrees here (the JSON keeps radians); the cost J is the paper's
    ∫(|s1 − v0|² + 0.01 u²) dt with s1 − v0 in rad, as in the JSON.
    """
    sim = result.simulation
    if sim is None:
        return "no simulation\n"
    w = max([len("scenario"), *(len(r.scenario) for r in sim.runs)])  # names in full
    head = (f"{'scenario':<{w}} {'controller':<11} {'cost J':>10} {'max|e| deg':>11} "
            f"{'rms e deg':>10} {'max|u| [-]':>10} {'viol.':>6} {'QP fail':>7} "
            f"{'QP ms':>7} {'TV u /s':>9}")
    lines = [head, "-" * len(head)]
    for run in sim.runs:
        m = run.metrics  # pamcert.simulation.metrics.RunMetrics
        qp = m.qp
        mean = None if qp is None else qp.solve_time_mean_s
        sm = m.smoothness
        tv = None if sm is None else sm.signals["u"].tv_per_s_after_settle
        lines.append(
            f"{run.scenario:<{w}} {run.controller:<11} {_fmt(m.cost_J):>10} "
            f"{_fmt(m.max_tracking_error, DEG):>11} "
            f"{_fmt(m.rms_tracking_error, DEG):>10} {_fmt(m.max_abs_u):>10} "
            f"{m.constraints.violation_steps:>6} "
            f"{'-' if qp is None else qp.not_solved_steps:>7} "
            f"{_fmt(mean, 1e3, '.3f') if mean is not None else '-':>7} "
            f"{_fmt(tv):>9}")
    from pamcert.render.console import DEFAULT_WIDTH, wrap

    for c in sim.checks:
        head = f"  {c.status.upper():<12} {c.id}: "
        lines.append(head + "\n".join(wrap(c.message, DEFAULT_WIDTH, first=len(head),
                                             indent=6)))
    if sim.monte_carlo:
        lines.append(f"  Monte Carlo: {sim.monte_carlo.get('runs', '?')} runs "
                     f"(seed {sim.monte_carlo.get('seed', '?')})")
    lines.append("cost J in rad^2 s (+ 0.01 s x u^2, u dimensionless); errors in deg after "
                 "requirements.settle_time; viol. = steps violating a constraint; QP ms = mean "
                 "solve time; TV u /s = total variation of u per second after the settle time")
    return "\n".join(lines) + "\n"
