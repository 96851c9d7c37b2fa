"""The cross-checks of one scenario: seven ``sim.<name>.<kind>`` checks from its rh-eso-mpc run.

One function per kind, each ``check_<kind>(setup, scenario, run, pre) -> Check`` with
``setup`` already specialised for the scenario (:meth:`SimSetup.for_scenario`) and ``pre``
the id prefix (``"sim.<name>"``, or ``"mc"`` inside Monte Carlo); :func:`scenario_checks` calls
them in the order of :data:`CHECK_KINDS`. Margins are positive when the condition holds:

- ``feasible``: None (a count; the message gives the steps and statuses);
- ``constraints``: −(largest relative excess |x|/bound − 1) over rows and steps;
- ``assumptions``: min over (w̄d − max|w_d|)/w̄d, (q̄ − max|q|)/q̄ [, (Δ̄d − max|Δd|)/Δ̄d];
- ``lyapunov``: −(worst slack)/σ (``warn`` with None when σ is vacuous on the design,
  :func:`vacuous_reason`: the check could not have failed),
  slack = J*(i+1) − J*(i) + ‖ζ̂(0,i)‖²_Q + ‖h*(0,i)‖²_R − σ;
- ``bound``: (bound − max ‖e_s‖ after first entry)/bound (``warn`` with None when vacuous);
- ``requirement``: (tracking_error_max − max error after settle_time)/tracking_error_max;
- ``local_bound``: 1 − max |quantity(i)|/B_{i−entry} after the first entry into the polytope O
  of the local bound (docs/derivation.md §15), −(row excess) when a step leaves O.

:func:`check_smoothness` adds ``sim.<name>.smoothness`` over every controller of the scenario
(not a Monte Carlo kind): with ``requirements.du_max`` it fails when the rh-eso-mpc run's
largest |Δu| after the settle time exceeds it (margin (du_max − max|Δu|)/du_max); without it,
chattering (alternation share above :data:`ALTERNATION_WARN`) is a warning with margin
ALTERNATION_WARN − share, and a smooth run is ``skip`` (nothing could have failed).

The baselines' runs are informational: they decide no check.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pamcert.checks import Check
from pamcert.design.scenario import Scenario
from pamcert.formatting import format_number
from pamcert.jsonutil import finite_or_none
from pamcert.simulation.metrics import LYAPUNOV_REL_TOL, RunMetrics
from pamcert.simulation.run import Run, SimSetup
from pamcert.simulation.sampled_crosscheck import check_sampled_local

__all__ = [
    "CHECK_KINDS",
    "CHECKS",
    "EXCEEDED_HINTS",
    "assumptions_hold",
    "exceeded_assumptions",
    "box_zeta_norm_max",
    "vacuous_reason",
    "check_assumptions",
    "check_bound",
    "check_constraints",
    "check_feasible",
    "check_local_bound",
    "check_lyapunov",
    "check_requirement",
    "check_smoothness",
    "ALTERNATION_WARN",
    "scenario_checks",
    "steady_offset",
]

ALTERNATION_WARN = 0.1
"""``sim.<name>.smoothness`` warns when more than this share of the step pairs after the settle
time reverse a large step (period-2 chattering gives 1.0, a smooth loop 0.0)."""

CHECK_KINDS = ("feasible", "constraints", "assumptions", "lyapunov", "bound", "requirement",
               "local_bound")
"""The kinds of cross-check, in report order."""


def _fmt(x: Any) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.4g}"


def _label(scenario: Scenario) -> str:
    return f"scenario {scenario.name!r}"


def _diverged(run: Run) -> str:
    """" The run diverged: …." or ""."""
    div = run.info.get("diverged")
    return f" The run diverged: {div}." if div else ""


def box_zeta_norm_max(setup: SimSetup) -> float:
    """max ‖ζ‖²_Q over the constraint box |ζ_k| ≤ b_k (b = r̄1, r̄2, hε1, hε2, hε3, hε1, hε1,
    hε1): a convex quadratic's maximum over a box is at one of its 2⁸ vertices."""
    import itertools

    import numpy as np

    c = setup.design.constraints
    r, e = np.asarray(c.r_max, dtype=float), np.asarray(c.eps_max, dtype=float)
    b = np.array([r[0], r[1], e[0], e[1], e[2], e[0], e[0], e[0]])
    Q = np.asarray(setup.design.mpc.Q, dtype=float)
    V = np.array(list(itertools.product((-1.0, 1.0), repeat=8))) * b
    return float(np.max(np.einsum("ij,jk,ik->i", V, Q, V)))


def vacuous_reason(setup: SimSetup) -> str | None:
    """Why the ultimate bound σ cannot decide anything on this design (None when it can).

    σ is vacuous when {‖ζ‖²_Q ≤ σ} contains the whole constraint box (every admissible ζ is
    inside, :func:`box_zeta_norm_max`) or when the tracking bound ‖M‖ (σ/λmin(Q))^½ exceeds
    s̄1 (docs/derivation.md §8): a simulation then passes the σ-based checks whatever it does.
    """
    sigma, tb = setup.sigma, setup.tracking_bound
    if sigma is None or tb is None:
        return None
    s1 = float(setup.design.constraints.s1_max)
    box = box_zeta_norm_max(setup)
    if sigma >= box:
        return (f"sigma = {sigma:.4g} >= max |zeta|_Q^2 = {box:.4g} over the constraint box, "
                f"so every admissible state is inside the ultimate-bound set")
    if tb > s1:
        return (f"the certified tracking bound {tb:.4g} rad exceeds the constraint "
                f"s1_max = {s1:.4g} rad")
    return None


def _contradiction(setup: SimSetup, assumptions_ok: bool) -> str:
    if setup.certified and assumptions_ok:
        return (" This is a certified certificate contradicted by the simulation: the "
                "certificate's assumptions held in this run.")
    if setup.certified is None and assumptions_ok:
        return (" The certificate's assumptions held in this run: if the certificate stages "
                "pass, this is a certified certificate contradicted by the simulation.")
    if not assumptions_ok:
        return " (The certificate's assumptions were violated in this run, see .assumptions.)"
    return ""


def _contradiction_of(setup: SimSetup, run: Run) -> str:
    return _contradiction(setup, assumptions_hold(setup, run.metrics)[0])


def assumptions_hold(setup: SimSetup, m: RunMetrics) -> tuple[bool, list[str], float]:
    """Whether the certificate's assumptions held in a run: |w_d| ≤ w̄d, |q| ≤ q̄, |Δd| ≤ Δ̄d.

    Parameters
    ----------
    setup : SimSetup
    m : RunMetrics

    Returns
    -------
    (all hold, descriptions, margin)
        The margin is the smallest relative room (NaN when nothing was measured); |Δd| is
        only described when ``constraints.dw_max`` is not given (neglected, as in the paper).
    """
    model, t = setup.model, setup.tightening
    items = []
    margins = []
    ok = True
    wmax = float(model.w_max)
    wd = m.max_abs_w_d
    if wd is not None:
        margins.append((wmax - wd) / wmax)
        ok &= wd <= wmax
        items.append(f"max |w_d| = {wd:.4g} {'<=' if wd <= wmax else '>'} w_max = "
                     f"{wmax:.4g} rad/s^2")
    qm = m.max_abs_q
    if qm is not None:
        margins.append((t.q_max - qm) / t.q_max)
        ok &= qm <= t.q_max
        items.append(f"max |q| = {qm:.4g} {'<=' if qm <= t.q_max else '>'} q_max = "
                     f"{t.q_max:.4g}")
    ddm = m.max_abs_dd
    dw = setup.design.constraints.dw_max
    if dw is not None and ddm is not None:
        margins.append((dw - ddm) / dw)
        ok &= ddm <= dw
        items.append(f"max |Δd| = {ddm:.4g} {'<=' if ddm <= dw else '>'} dw_max = {dw:.4g} "
                     f"rad/s^3")
    elif ddm is not None:
        items.append(f"Δd neglected, as in the paper: largest |Δd| seen = {ddm:.4g} rad/s^3 "
                     f"(give constraints.dw_max to include it in the tightening)")
    return bool(ok), items, (min(margins) if margins else math.nan)


#: an exceeded assumption of the simulation -> (the design-file key, what to change)
EXCEEDED_HINTS: dict[str, tuple[str, str]] = {
    "w_d": ("constraints.w_max",
            "Increase constraints.w_max (the bound w̄d of the lumped disturbance)"),
    "q": ("constraints.r_max",
          "Increase q_max = T r_s + T b1 (s1_max + r1_max) through constraints.r_max, "
          "constraints.s1_max or td.r"),
    "dd": ("constraints.dw_max",
           "Increase constraints.dw_max (the bound Δ̄d of the disturbance rate)"),
}


def exceeded_assumptions(setup: SimSetup, m: RunMetrics) -> list[str]:
    """Which of the run's assumptions were exceeded, in the order of
    :func:`assumptions_hold`: ``"w_d"`` (|w_d| > w̄d), ``"q"`` (|q| > q̄), ``"dd"``
    (|Δd| > Δ̄d, only when ``constraints.dw_max`` is given); keys of :data:`EXCEEDED_HINTS`."""
    out = []
    if m.max_abs_w_d is not None and m.max_abs_w_d > float(setup.model.w_max):
        out.append("w_d")
    if m.max_abs_q is not None and m.max_abs_q > setup.tightening.q_max:
        out.append("q")
    dw = setup.design.constraints.dw_max
    if dw is not None and m.max_abs_dd is not None and m.max_abs_dd > dw:
        out.append("dd")
    return out


def check_feasible(setup: SimSetup, scenario: Scenario, run: Run, pre: str) -> Check:
    """``<pre>.feasible``: Prob 1 solved (and verified) at every step, no divergence.

    Parameters
    ----------
    setup : SimSetup
        Specialised for the scenario.
    scenario : Scenario
    run : Run
        The scenario's rh-eso-mpc run.
    pre : str
        Id prefix.

    Returns
    -------
    Check
    """
    qp = run.metrics.qp
    label = _label(scenario)
    d = setup.design
    if qp.not_solved_steps == 0 and not run.info.get("diverged"):
        return Check(f"{pre}.feasible", "pass", None,
                     f"{label}: Prob 1 solved and verified at every one of the {qp.steps} "
                     f"steps ({setup.tightening.formulation} formulation, "
                     f"{d.mpc.initial_state} initial state)", key="mpc")
    fb = qp.first_not_solved_step
    counts = ", ".join(f"{k}: {v}" for k, v in qp.status_counts.items())
    first = ("" if fb is None else
             f"; first at step {fb} (t = {fb * d.T:.4g} s): {qp.first_not_solved_status} "
             f"({qp.first_not_solved_detail})")
    detail = str(qp.first_not_solved_detail or "")
    if "terminal set" in detail and "empty" in detail:
        hint = (" The sound terminal set is empty (terminal.sound): no state satisfies "
                "Prob 1's terminal constraint; change the gains or the bounds.")
    elif fb == 0:
        hint = (" The initial state is outside Prob 1's rows (e.g. |eps1(0)| > h_eps1, "
                "or the delayed eps1 copies): start the observer closer to the plant, or "
                "enlarge constraints.eps_max.")
    else:
        hint = (" Prob 1 was feasible at step 0 and lost feasibility later: recursive "
                "feasibility (Lemma 1 with deviation D5 of docs/derivation.md) did not hold in "
                "this run." + _contradiction_of(setup, run))
    return Check(
        f"{pre}.feasible", "fail", None,
        f"{label}: Prob 1 not solved at {qp.not_solved_steps} of {qp.steps} steps "
        f"({counts}){first}; those steps used the shifted previous plan (or h = 0).{hint}"
        f"{_diverged(run)}", key="mpc")


def check_constraints(setup: SimSetup, scenario: Scenario, run: Run, pre: str) -> Check:
    """``<pre>.constraints``: every constraint row holds on the true state at every step.

    Parameters are those of :func:`check_feasible`.

    Returns
    -------
    Check
    """
    m = run.metrics
    cm = m.constraints
    label = _label(scenario)
    worst = cm.worst_relative_excess
    margin = None if worst is None else -worst
    if cm.violation_steps == 0 and not run.info.get("diverged"):
        return Check(f"{pre}.constraints", "pass", margin,
                     f"{label}: |theta| <= s1_max, |theta'| <= s2_max, |u| <= u_max, "
                     f"|r| <= r_max, |eps| <= h_eps at every step on the true state; "
                     f"tightest row {cm.worst_row} at {100 * (1 + worst):.1f} % of "
                     f"its bound (step {cm.worst_step})", key="constraints")
    row = cm.worst_row
    rowinfo = cm.rows.get(row) if row else None
    first = cm.first_violation_step
    bad_rows = [k for k, v in cm.rows.items() if v.violations]
    covered = [k for k in bad_rows if k not in ("theta", "omega")]
    if first == 0:
        why = (" The violation starts at step 0: the scenario's initial state is outside "
               "the constraints.")
    elif not covered:
        why = (" Only theta/theta' rows are violated; they are not rows of Prob 1 (the "
               "certificate bounds r, eps and u, not the plant state directly): keep the "
               "reference and the TD (td.r) inside s1_max, s2_max, e.g. a smaller step "
               "or a slower TD.")
    elif m.qp.not_solved_steps:
        why = (f" Prob 1 was not solved at {m.qp.not_solved_steps} steps (see .feasible): "
               f"the fallback plan is not covered by the certificate.")
    else:
        why = _contradiction_of(setup, run)
    return Check(
        f"{pre}.constraints", "fail", margin,
        f"{label}: constraints violated at {cm.violation_steps} steps (first at step "
        f"{first}, t = {format_number(cm.first_violation_time, 6)} s; rows "
        f"{', '.join(bad_rows)}); worst "
        f"row {row}: max |.| = {_fmt(None if rowinfo is None else rowinfo.max_abs)} vs bound "
        f"{_fmt(None if rowinfo is None else rowinfo.bound)} ({_fmt(100 * worst)} % over) at "
        f"step {cm.worst_step}; input saturated at {m.saturated_steps} steps."
        f"{_diverged(run)}{why}", key="constraints")


def check_assumptions(setup: SimSetup, scenario: Scenario, run: Run, pre: str) -> Check:
    """``<pre>.assumptions``: the certificate's assumptions (:func:`assumptions_hold`) held.

    Parameters are those of :func:`check_feasible`.

    Returns
    -------
    Check
    """
    ok, items, margin = assumptions_hold(setup, run.metrics)
    label = _label(scenario)
    txt = "; ".join(items)
    if ok and not run.info.get("diverged"):
        return Check(f"{pre}.assumptions", "pass", finite_or_none(margin),
                     f"{label}: the certificate's assumptions hold in simulation: {txt}",
                     key="constraints.w_max")
    exceeded = exceeded_assumptions(setup, run.metrics)
    hints = [EXCEEDED_HINTS[e][1] for e in exceeded]
    key = EXCEEDED_HINTS[exceeded[0]][0] if exceeded else "constraints.w_max"
    hint = "; ".join(hints) + ", or reduce" if hints else "Reduce"
    return Check(
        f"{pre}.assumptions", "fail", finite_or_none(margin),
        f"{label}: an assumption of the certificate is violated in this scenario, so the "
        f"certificate does not cover it: {txt}.{_diverged(run)} {hint} the disturbance of "
        f"the scenario", key=key)


def check_lyapunov(setup: SimSetup, scenario: Scenario, run: Run, pre: str) -> Check:
    """``<pre>.lyapunov``: Theorem 1's decrease holds on consecutive solved steps.

    Parameters are those of :func:`check_feasible`.

    Returns
    -------
    Check
    """
    m = run.metrics
    ly = m.lyapunov
    label = _label(scenario)
    sigma = setup.sigma
    if sigma is None or not math.isfinite(sigma):
        return Check(f"{pre}.lyapunov", "inconclusive", None,
                     f"{label}: no finite ultimate bound sigma, the Lyapunov inequality "
                     f"J*(i+1) - J*(i) <= -|zeta|_Q^2 - |h|_R^2 + sigma cannot be "
                     f"checked (largest J*(i+1) - J*(i) + |zeta|_Q^2 + |h|_R^2 seen: "
                     f"{_fmt(ly.worst_decrease)})", key="mpc")
    if ly.steps_checked == 0:
        return Check(f"{pre}.lyapunov", "fail" if m.qp.not_solved_steps else "inconclusive",
                     None, f"{label}: no two consecutive solved steps: the Lyapunov "
                     f"inequality could not be checked", key="mpc")
    ws = ly.worst_slack
    margin = -ws / sigma if sigma > 0 else -ws
    vac = vacuous_reason(setup)
    if ly.violations == 0 and vac is not None:
        return Check(
            f"{pre}.lyapunov", "warn", None,
            f"{label}: cannot decide on this design: {vac}; the decrease J*(i+1) - J*(i) <= "
            f"-|zeta_hat|_Q^2 - |h|_R^2 + sigma held at all {ly.steps_checked} consecutive "
            f"solved steps (worst slack {ws:.4g} at step {ly.worst_step}), but with this sigma "
            f"it could not have failed; a smaller sigma (faster gains, smaller w_max, larger "
            f"Q) makes it a test", key="mpc")
    if ly.violations == 0:
        return Check(
            f"{pre}.lyapunov", "pass", margin,
            f"{label}: J*(i+1) - J*(i) <= -|zeta_hat(0,i)|_Q^2 - |h*(0,i)|_R^2 + sigma at "
            f"all {ly.steps_checked} consecutive solved steps (sigma = {sigma:.4g}; "
            f"worst slack {ws:.4g} at step {ly.worst_step}; accepted QP accuracy "
            f"{LYAPUNOV_REL_TOL:.0e} x J*)", key="mpc")
    return Check(
        f"{pre}.lyapunov", "fail", margin,
        f"{label}: the Lyapunov inequality of Theorem 1 fails at {ly.violations} of "
        f"{ly.steps_checked} steps: worst J*(i+1) - J*(i) + |zeta|_Q^2 + |h|_R^2 "
        f"exceeds sigma = {sigma:.4g} by {ws:.4g} at step {ly.worst_step} "
        f"(t = {ly.worst_step * setup.design.T:.4g} s).{_diverged(run)}"
        + _contradiction_of(setup, run), key="mpc")


def check_bound(setup: SimSetup, scenario: Scenario, run: Run, pre: str) -> Check:
    """``<pre>.bound``: after entering {‖ζ‖²_Q ≤ σ}, ‖e_s‖ stays within the tracking bound.

    Parameters are those of :func:`check_feasible`.

    Returns
    -------
    Check
    """
    label = _label(scenario)
    tb = setup.tracking_bound
    if tb is None:
        return Check(f"{pre}.bound", "inconclusive", None,
                     f"{label}: no finite ultimate bound: the tracking-error bound "
                     f"cannot be compared", key="mpc.Q")
    inv = run.metrics.invariant_set
    entry = None if inv is None else inv.first_entry_time
    es = None if inv is None else inv.max_tracking_norm_after_entry
    vac = " (vacuous: larger than the constraint box)" if tb > setup.design.constraints.s1_max \
        else ""
    if entry is None or es is None:
        return Check(
            f"{pre}.bound", "inconclusive", None,
            f"{label}: the true zeta never entered {{|zeta|_Q^2 <= sigma = {setup.sigma:.4g}}} "
            f"(smallest |zeta|_Q^2 seen: see metrics); the bound {tb:.4g}{vac} is not "
            f"tested by this run", key="mpc.Q")
    margin = (tb - es) / tb if tb > 0 else -es
    why = vacuous_reason(setup)
    if es <= tb and why is not None:
        return Check(
            f"{pre}.bound", "warn", None,
            f"{label}: cannot decide on this design: {why}; after first entry into "
            f"{{|zeta|_Q^2 <= sigma}} at t = {entry:.4g} s the largest |e_s| = {es:.4g} rad is "
            f"below the bound {tb:.4g} rad, as any run inside the constraints would be",
            key="mpc.Q")
    if es <= tb:
        return Check(
            f"{pre}.bound", "pass", margin,
            f"{label}: after first entry into {{|zeta|_Q^2 <= sigma}} at t = {entry:.4g} s "
            f"the largest |e_s| = {es:.4g} <= certified bound {tb:.4g}{vac}", key="mpc.Q")
    return Check(
        f"{pre}.bound", "fail", margin,
        f"{label}: after first entry into {{|zeta|_Q^2 <= sigma}} at t = {entry:.4g} s "
        f"the tracking error reaches |e_s| = {es:.4g} > certified bound {tb:.4g}."
        + _contradiction_of(setup, run), key="mpc.Q")


def steady_offset(setup: SimSetup, scenario: Scenario) -> tuple[float, float] | None:
    """(offset [rad], v0 [rad]): the steady tracking offset b1·θ/(k1·b0) of both ESO
    controllers at the scenario's largest reference |v0| (θ = v0 − offset, so the offset is
    b1·v0/(k1·b0 + b1)).

    In steady state e1 = 0 and ŝ3 estimates w_d only, so the law (25) leaves k1·b0·r1 = b1·θ
    (the −b1·θ term of the model (2) is not compensated): r1 = b1·θ/(k1·b0). Measured on the
    certified example's 8 deg step: 0.000626970544 rad, equal to b1θ/(k1b0) to 9 digits
    (docs/derivation.md §7). None for a reference whose size is not known.
    """
    ref = scenario.reference
    if ref.kind == "step":
        theta = abs(float(ref.value))
    elif ref.kind == "sine":
        theta = abs(float(ref.offset or 0.0)) + abs(float(ref.amplitude))
    elif ref.kind == "steps" and ref.values:
        theta = abs(float(ref.values[-1]))  # the level the run settles on
    else:
        return None
    c = setup.model.coefficients
    k1 = float(setup.design.gains.k[0])
    # θ itself settles at v0 − offset: offset = b1 (v0 − offset)/(k1 b0) = b1 v0/(k1 b0 + b1)
    return c.b1 * theta / (k1 * c.b0 + c.b1), theta


def _offset_text(setup: SimSetup, scenario: Scenario) -> str:
    off = steady_offset(setup, scenario)
    if off is None:
        return ""
    value, theta = off
    return (f"; both ESO controllers keep a steady offset b1*theta/(k1*b0) = {value:.4g} rad "
            f"({math.degrees(value):.3g} deg) at v0 = {math.degrees(theta):.4g} deg (law (25) "
            f"does not compensate the -b1*theta term of the model; a larger k1 shrinks it)")


def check_requirement(setup: SimSetup, scenario: Scenario, run: Run, pre: str) -> Check:
    """``<pre>.requirement``: |θ − v0| after the settle time within ``tracking_error_max``.

    Parameters are those of :func:`check_feasible`.

    Returns
    -------
    Check
    """
    label = _label(scenario)
    r = setup.design.requirements
    req = r.tracking_error_max
    err = run.metrics.max_tracking_error
    st = r.settle_time or 0.0
    if req is None:
        return Check(f"{pre}.requirement", "skip", None,
                     f"{label}: no requirements.tracking_error_max given (largest "
                     f"|theta - v0| after t = {st:g} s: {_fmt(err)} rad)",
                     key="requirements.tracking_error_max")
    if err is None:
        return Check(f"{pre}.requirement", "inconclusive", None,
                     f"{label}: the run is shorter than requirements.settle_time = "
                     f"{st:g} s", key="requirements.settle_time")
    if err <= req and not run.info.get("diverged"):
        return Check(f"{pre}.requirement", "pass", (req - err) / req,
                     f"{label}: |theta - v0| <= {err:.4g} rad ({math.degrees(err):.4g} "
                     f"deg) after t = {st:g} s, within tracking_error_max = {req:.4g} "
                     f"rad ({math.degrees(req):.4g} deg){_offset_text(setup, scenario)}",
                     key="requirements.tracking_error_max")
    return Check(f"{pre}.requirement", "fail", (req - err) / req,
                 f"{label}: |theta - v0| reaches {err:.4g} rad "
                 f"({math.degrees(err):.4g} deg) after t = {st:g} s, more than "
                 f"tracking_error_max = {req:.4g} rad ({math.degrees(req):.4g} deg)"
                 f"{_offset_text(setup, scenario)}.{_diverged(run)} Increase the tracking "
                 f"gains k, the settle time, or the requirement",
                 key="requirements.tracking_error_max")


def _smooth_text(run: Run) -> str:
    sm = run.metrics.smoothness
    if sm is None:
        return f"{run.controller}: n/a"
    parts = []
    for name, x in sm.signals.items():
        if x.alternation_share is None:
            continue
        parts.append(f"{name}: TV {_fmt(x.tv_per_s_after_settle)}/s, max |d{name}| "
                     f"{_fmt(x.max_step_after_settle)}, {100 * x.alternation_share:.0f} % "
                     f"reversals > {100 * x.fraction:g} % of {_fmt(x.scale)}")
    return f"{run.controller} ({'; '.join(parts) or 'n/a'})"


def check_smoothness(setup: SimSetup, scenario: Scenario, runs: list[Run]) -> Check:
    """``sim.<name>.smoothness``: chattering of u and l after the settle time.

    Parameters
    ----------
    setup : SimSetup
    scenario : Scenario
    runs : list of Run
        Every controller's run of the scenario (the rh-eso-mpc run decides; the baselines'
        numbers are shown beside it).

    Returns
    -------
    Check
        Key ``requirements.du_max`` when given, else ``mpc.R``.
    """
    cid = f"sim.{scenario.name}.smoothness"
    label = _label(scenario)
    du_max = setup.design.requirements.du_max
    st = setup.design.requirements.settle_time or 0.0
    mpc = next((r for r in runs if r.controller == "rh-eso-mpc"), None)
    others = "; ".join(_smooth_text(r) for r in runs if r is not mpc)
    others = f"; for comparison {others}" if others else ""
    key = "requirements.du_max" if du_max is not None else "mpc.R"
    if mpc is None or mpc.metrics.smoothness is None:
        return Check(cid, "skip", None, f"{label}: no rh-eso-mpc run{others}", key=key)
    sig = mpc.metrics.smoothness.signals
    shares = [(x.alternation_share, n) for n, x in sig.items() if x.alternation_share is not None]
    if not shares:
        return Check(cid, "skip", None, f"{label}: no steps after the settle time {st:g} s",
                     key=key)
    worst, name = max(shares, key=lambda t: t[0])
    txt = f"after t = {st:g} s: {_smooth_text(mpc)}{others}"
    import numpy as np

    r_diag = [float(x) for x in np.diag(np.asarray(setup.design.mpc.R, dtype=float))]
    hint = (". On the sampled plant the MPC's l channel (lifted-model gains ~1/T, 1/T^2) can "
            "destabilise a loop that is stable on the Euler design model (3); a larger weight "
            f"on l in mpc.R (now diag {', '.join(f'{x:g}' for x in r_diag)}; e.g. "
            f"[{r_diag[0]:g}, {', '.join(f'{10 * max(x, 5.0):g}' for x in r_diag[1:])}]) "
            "removes it (docs/derivation.md, smoothness)")
    chatter = worst > ALTERNATION_WARN
    what = (f"{name} chatters ({100 * worst:.0f} % of the step pairs reverse a large step)"
            if chatter else "no chattering")
    if du_max is not None:
        du = sig["u"].max_step_after_settle
        if du is None:
            return Check(cid, "inconclusive", None, f"{label}: no input steps after "
                         f"t = {st:g} s to compare with du_max = {du_max:g}", key=key)
        margin = (du_max - du) / du_max
        if du <= du_max:
            return Check(cid, "pass", margin, f"{label}: largest |du| {du:.4g} <= "
                         f"requirements.du_max = {du_max:g}; {what}; {txt}", key=key)
        return Check(cid, "fail", margin, f"{label}: largest |du| {du:.4g} > "
                     f"requirements.du_max = {du_max:g} after t = {st:g} s; {what}; {txt}"
                     + (hint if chatter else ""), key=key)
    if chatter:
        return Check(cid, "warn", ALTERNATION_WARN - worst,
                     f"{label}: {what} {txt}{hint}; give requirements.du_max to make this a "
                     f"requirement", key=key)
    return Check(cid, "skip", None,
                 f"{label}: {what} (at most {100 * ALTERNATION_WARN:g} % reversals); no "
                 f"requirements.du_max given, so nothing to fail; {txt}", key=key)


_QUANTITY_TEXT = {"theta-v1": "|theta - v1|", "dtheta-v2": "|theta' - v2|", "r1": "|r1|",
                  "r2": "|r2|", "eps1": "|eps1|", "eps2": "|eps2|", "eps3": "|eps3|"}


def check_local_bound(setup: SimSetup, scenario: Scenario, run: Run, pre: str) -> Check:
    """``<pre>.local_bound``: after entering O, the run stays in O and within B_k.

    O is the local bound's polytope (docs/derivation.md §15), tested exactly on the true
    x = [ζ; l̄]; B_k the transient bound k steps after entry. A step outside O, or a tracking
    quantity above its transient bound, disproves the certificate when its assumptions held.

    Parameters are those of :func:`check_feasible`.

    Returns
    -------
    Check
    """
    label = _label(scenario)
    m = run.metrics.local_bound
    key = "requirements.tracking_error_max"
    if setup.local is None or m is None:
        why = ("the certificate claims no local bound for this formulation (see "
               "bound.local_invariant)" if setup.local is None else "no rh-eso-mpc record")
        return Check(f"{pre}.local_bound", "skip", None, f"{label}: {why}", key="mpc")
    if m.entry_step is None:
        return Check(f"{pre}.local_bound", "inconclusive", None,
                     f"{label}: the true state x = [zeta; lbar] never entered O (the maximal "
                     f"RPI set where every QP row is inactive); the local bound is not "
                     f"tested by this run", key=key)
    b = m.bounds.get("theta-v1", math.nan)
    seen = m.max_after_entry.get("theta-v1", math.nan)
    head = (f"{label}: x entered O at t = {m.entry_time:.4g} s (step {m.entry_step}); over "
            f"the {m.steps_after_entry} steps from there")
    held, items, _ = assumptions_hold(setup, run.metrics)
    outside = [] if held else [i for i in items if " > " in i]
    ddm = run.metrics.max_abs_dd
    if setup.design.constraints.dw_max is None and ddm is not None and ddm > 0.0:
        outside.append(f"Δd, which the certificate neglects (no constraints.dw_max), reached "
                       f"{ddm:.4g} rad/s^3")
    if scenario.plant != "design":
        outside.append(f"the plant is {scenario.plant!r}, not the Euler design model (3): the "
                       f"sampled-data residual eta1 (docs/derivation.md §14) is not in the "
                       f"certificate's disturbances")
    # outside its assumptions a run cannot disprove the local bound: the result is a warning
    status = "warn" if outside else "fail"
    why = ("" if not outside else
           " The run is outside the local bound's assumptions (" + "; ".join(outside)
           + "), so this does not contradict the certificate (constraints.dw_max includes Δd "
           "in F and O; only the design plant has no sampled-data residual).")
    contra = ("" if outside else
              " This contradicts the certificate: its assumptions held in this run.")
    if m.exits:
        return Check(f"{pre}.local_bound", status, -float(m.worst_row_excess),
                     f"{head} it left O at {m.exits} steps (first at step "
                     f"{m.first_exit_step}, worst row excess {m.worst_row_excess:.3g}), although "
                     f"O is invariant for the MPC loop under the certificate's disturbances."
                     + why + contra, key=key)
    ratio = float(m.worst_ratio)
    q = _QUANTITY_TEXT.get(m.worst_quantity or "", m.worst_quantity)
    if m.transient_violations:
        return Check(f"{pre}.local_bound", status, 1.0 - ratio,
                     f"{head} {q} exceeds its transient bound by a factor {ratio:.4g} at step "
                     f"{m.worst_step} ({m.transient_violations} step/quantity pairs over)."
                     + why + contra, key=key)
    return Check(f"{pre}.local_bound", "pass", 1.0 - ratio,
                 f"{head} every step stayed in O and every tracking quantity within its "
                 f"transient bound (tightest: {q} at {ratio:.3g} of it, step {m.worst_step}); "
                 f"largest |theta - v1| after entry {seen:.4g} rad against the local bound "
                 f"{b:.4g} rad", key=key)


CHECKS: tuple[tuple[str, Callable[[SimSetup, Scenario, Run, str], Check]], ...] = (
    ("feasible", check_feasible),
    ("constraints", check_constraints),
    ("assumptions", check_assumptions),
    ("lyapunov", check_lyapunov),
    ("bound", check_bound),
    ("requirement", check_requirement),
    ("local_bound", check_local_bound),
)
"""(kind, check function) in the order of :data:`CHECK_KINDS`."""


def scenario_checks(setup: SimSetup, scenario: Scenario, run: Run | None,
                    prefix: str | None = None) -> list[Check]:
    """The seven ``sim.<name>.*`` checks from the scenario's rh-eso-mpc run.

    Parameters
    ----------
    setup : SimSetup
        The design's setup (specialised here for the scenario).
    scenario : Scenario
    run : Run or None
        The scenario's rh-eso-mpc run; None (no such controller): seven skipped checks.
    prefix : str, optional
        Id prefix, default ``"sim.<name>"``.

    Returns
    -------
    list of Check
        In the order of :data:`CHECK_KINDS`; margins as in the module docstring.
    """
    setup = setup.for_scenario(scenario)
    pre = prefix or f"sim.{scenario.name}"
    if run is None:
        return [Check(f"{pre}.{k}", "skip", None,
                      f"scenario {scenario.name!r} has no rh-eso-mpc run (controllers: "
                      f"{', '.join(scenario.controllers)}): nothing to cross-check",
                      key=f"{scenario.key}.controllers") for k in CHECK_KINDS]
    return ([check(setup, scenario, run, pre) for _, check in CHECKS]
            + check_sampled_local(setup, scenario, run, pre))
