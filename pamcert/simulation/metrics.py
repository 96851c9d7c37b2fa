"""The metrics of one closed-loop run, as typed frozen dataclasses.

:class:`RunMetrics` is what :attr:`pamcert.simulation.run.Run.metrics` holds; its
:meth:`~RunMetrics.to_dict` is the run's ``"metrics"`` object of the JSON output. Groups that
exist only for some controllers are None otherwise: :attr:`RunMetrics.observer` for the
controllers with an ESO (rh-eso-mpc, adrc), :attr:`RunMetrics.qp` and
:attr:`RunMetrics.lyapunov` for rh-eso-mpc; their keys are then absent from the JSON.

Units: angles rad, time s; the paper's cost J = ∫(|s1 − v0|²·1 + u²·0.01) dt is in rad²·s for
the tracking part (u is dimensionless), integrated with the rectangle rule on the sampling grid
(u is held over the period). Errors "after the settle time" are over t_i ≥
``requirements.settle_time``.

Constraint rows are evaluated on the *true* state: θ, θ' and the commanded u for every
controller, and r, ε for the controllers with an ESO; a step violates a row when
|x|/bound − 1 > :data:`CONSTRAINT_REL_TOL`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcert.jsonutil import finite_or_none

__all__ = [
    "COST_WEIGHT_INPUT",
    "COST_WEIGHT_TRACKING",
    "CONSTRAINT_REL_TOL",
    "LYAPUNOV_REL_TOL",
    "ConstraintMetrics",
    "ConstraintRow",
    "InvariantSetMetrics",
    "LyapunovMetrics",
    "ObserverMetrics",
    "QPMetrics",
    "RunMetrics",
    "effective_disturbance",
    "SMOOTH_FRACTION",
    "SignalSmoothness",
    "SmoothnessMetrics",
    "constraint_metrics",
    "lyapunov_decrease",
    "lyapunov_metrics",
    "observer_metrics",
    "qp_metrics",
    "signal_smoothness",
    "smoothness_metrics",
    "tracking_metrics",
]

COST_WEIGHT_TRACKING = 1.0  # Q of the paper's J (§4.2)
COST_WEIGHT_INPUT = 0.01  # R of the paper's J
LYAPUNOV_REL_TOL = 1e-7
"""Slack accepted in the Lyapunov check, relative to |J*(i)| + |J*(i+1)| (QP accuracy)."""
CONSTRAINT_REL_TOL = 1e-9
"""Relative excess |x|/bound − 1 above which a step violates a constraint row."""
SMOOTH_FRACTION = 0.01
"""A step |Δx| counts as large above this fraction of the signal's scale: ū for u, β_k hε1
for l_k (the size of the ESO's own innovation term β_k e1 at |e1| = hε1)."""


@dataclass(frozen=True)
class SignalSmoothness:
    """Total variation and sign alternation of one sampled signal (u or l_k).

    Attributes
    ----------
    tv_per_s : float or None
        Σ|x(i+1) − x(i)| / (n T) over the run [unit of x per s].
    tv_per_s_after_settle : float or None
        The same over the steps after the settle time.
    alternation_share : float or None
        Among consecutive step pairs after the settle time, the share with
        Δx(i)·Δx(i−1) < 0 and both |Δx| > ``fraction``·``scale`` (1.0 for a period-2 swing
        above the threshold, 0.0 for a smooth signal).
    max_step_after_settle : float or None
        Largest |Δx| after the settle time (compared with ``requirements.du_max`` for u).
    scale, fraction : float
        The threshold of a "large" step is fraction·scale.
    """

    tv_per_s: float | None
    tv_per_s_after_settle: float | None
    alternation_share: float | None
    max_step_after_settle: float | None
    scale: float
    fraction: float

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of one signal."""
        return {"tv_per_s": self.tv_per_s, "tv_per_s_after_settle": self.tv_per_s_after_settle,
                "alternation_share": self.alternation_share,
                "max_step_after_settle": self.max_step_after_settle, "scale": self.scale,
                "fraction": self.fraction}


@dataclass(frozen=True)
class SmoothnessMetrics:
    """Chattering of the input and of the MPC's l (``"smoothness"`` in the JSON).

    Attributes
    ----------
    signals : dict of str to SignalSmoothness
        ``"u"`` (dimensionless input) and, for rh-eso-mpc, ``"l1"``, ``"l2"``, ``"l3"``.
    """

    signals: dict[str, SignalSmoothness]

    def to_dict(self) -> dict[str, Any]:
        """``{name: SignalSmoothness.to_dict()}``."""
        return {k: v.to_dict() for k, v in self.signals.items()}


@dataclass(frozen=True)
class ConstraintRow:
    """One constraint row over the run: largest |x|, its bound, steps over the bound."""

    max_abs: float | None
    bound: float
    violations: int

    def to_dict(self) -> dict[str, Any]:
        """``{"max_abs", "bound", "violations"}``."""
        return {"max_abs": self.max_abs, "bound": self.bound, "violations": self.violations}


@dataclass(frozen=True)
class ConstraintMetrics:
    """The constraint rows on the true state (``"constraints"`` in the JSON).

    Attributes
    ----------
    violation_steps : int
        Steps at which any row is violated.
    worst_relative_excess : float or None
        Largest |x|/bound − 1 over rows and steps (negative when every row holds).
    worst_row, worst_step
        Where it occurs.
    first_violation_step, first_violation_time
        First step (and t [s]) with a violation, None without one.
    rows : dict of str to ConstraintRow
        Per row, in the order θ, θ', u [, r1, r2, ε1, ε2, ε3].
    """

    violation_steps: int
    worst_relative_excess: float | None
    worst_row: str | None
    worst_step: int | None
    first_violation_step: int | None
    first_violation_time: float | None
    rows: dict[str, ConstraintRow]

    def to_dict(self) -> dict[str, Any]:
        """The JSON ``"constraints"`` object."""
        return {
            "violation_steps": self.violation_steps,
            "worst_relative_excess": self.worst_relative_excess,
            "worst_row": self.worst_row,
            "worst_step": self.worst_step,
            "first_violation_step": self.first_violation_step,
            "first_violation_time": self.first_violation_time,
            "rows": {name: row.to_dict() for name, row in self.rows.items()},
        }


@dataclass(frozen=True)
class InvariantSetMetrics:
    """The true ζ and the set {‖ζ‖²_Q ≤ σ} of the ultimate bound (only with a finite σ).

    Attributes
    ----------
    first_entry_time : float or None
        First t [s] with ‖ζ(i)‖²_Q ≤ σ (``set_first_entry_time``).
    time_in_set : float
        Total time inside [s].
    after_entry_fraction : float or None
        Share of the time after the first entry spent inside
        (``time_in_set_after_entry_fraction``).
    max_tracking_norm_after_entry : float or None
        Largest ‖e_s‖ = ‖(v1 − θ, v2 − θ')‖ from the first entry on.
    """

    first_entry_time: float | None
    time_in_set: float
    after_entry_fraction: float | None
    max_tracking_norm_after_entry: float | None


@dataclass(frozen=True)
class ObserverMetrics:
    """Quantities of the controllers with an ESO.

    ``max_abs_q`` the largest |q(i)|, q = T fhan + T b1 ŝ1; ``invariant_set`` (None without a
    finite σ); ``max_zeta_norm_Q`` the largest ‖ζ(i)‖²_Q of the true ζ.
    """

    max_abs_q: float | None
    invariant_set: InvariantSetMetrics | None
    max_zeta_norm_Q: float | None


@dataclass(frozen=True)
class QPMetrics:
    """Prob 1 over the run (``"qp"`` in the JSON; rh-eso-mpc only).

    ``steps`` solved-for steps, ``not_solved_steps`` those whose status is not "solved", the
    first of them (step, status, the solver's text), ``status_counts``, solve time mean/p99/max
    [s] and mean iterations.
    """

    steps: int
    not_solved_steps: int
    first_not_solved_step: int | None
    first_not_solved_status: str | None
    first_not_solved_detail: str | None
    status_counts: dict[str, int]
    solve_time_mean_s: float | None
    solve_time_p99_s: float | None
    solve_time_max_s: float | None
    iterations_mean: float | None

    def to_dict(self) -> dict[str, Any]:
        """The JSON ``"qp"`` object."""
        return {
            "steps": self.steps,
            "not_solved_steps": self.not_solved_steps,
            "first_not_solved_step": self.first_not_solved_step,
            "first_not_solved_status": self.first_not_solved_status,
            "first_not_solved_detail": self.first_not_solved_detail,
            "status_counts": dict(self.status_counts),
            "solve_time_mean_s": self.solve_time_mean_s,
            "solve_time_p99_s": self.solve_time_p99_s,
            "solve_time_max_s": self.solve_time_max_s,
            "iterations_mean": self.iterations_mean,
        }


@dataclass(frozen=True)
class LyapunovMetrics:
    """The decrease of Theorem 1 on consecutive solved steps (rh-eso-mpc only).

    slack(i) = J*(i+1) − J*(i) + ‖ζ̂(0,i)‖²_Q + ‖h*(0,i)‖²_R − σ ≤ 0 is the inequality;
    ``violations`` counts the steps whose slack exceeds :data:`LYAPUNOV_REL_TOL` ·
    (|J*(i)| + |J*(i+1)|). ``worst_decrease`` is the largest slack + σ (defined without σ).
    """

    steps_checked: int
    worst_slack: float | None
    worst_step: int | None
    violations: int
    sigma: float | None
    worst_decrease: float | None

    def to_dict(self) -> dict[str, Any]:
        """The JSON ``"lyapunov"`` object."""
        return {
            "steps_checked": self.steps_checked,
            "worst_slack": self.worst_slack,
            "worst_step": self.worst_step,
            "violations": self.violations,
            "sigma": self.sigma,
            "worst_decrease": self.worst_decrease,
        }


@dataclass(frozen=True)
class RunMetrics:
    """Every metric of one run (SI; see the module docstring).

    Attributes
    ----------
    cost_J, cost_J_tracking, cost_J_input : float
        The paper's cost and its two parts.
    settle_time_s : float or None
        ``requirements.settle_time``.
    max_tracking_error, rms_tracking_error : float or None
        |θ − v0| after the settle time (None when the run is shorter).
    final_tracking_error : float or None
        |θ − v0| at the last simulated step.
    max_abs_u : float or None
        Largest commanded |u|; ``saturated_steps`` the steps with |u| > ū.
    max_abs_theta, max_abs_omega, max_abs_w_d, max_abs_dd : float or None
        Largest |θ|, |θ'|, |w_d| and |Δd|.
    steps_simulated : int
        Steps before the end or a divergence.
    constraints : ConstraintMetrics
    observer : ObserverMetrics or None
    qp : QPMetrics or None
    lyapunov : LyapunovMetrics or None
    local_bound : pamcert.simulation.local.LocalBoundMetrics or None
        The run against the local bound's polytope O (rh-eso-mpc, when the certificate
        claims a local bound).
    sampled_local : pamcert.simulation.sampled_crosscheck.SampledLocalMetrics or None
        The run against the real sampled loop's invariant polytope O_s (rh-eso-mpc, when
        the certificate proved ``sampled.local_invariant``).
    smoothness : SmoothnessMetrics or None
        Total variation and chattering of u (and l for rh-eso-mpc).
    wall_time_s, steps_per_second : float or None
        Wall-clock time of the loop.
    """

    cost_J: float
    cost_J_tracking: float
    cost_J_input: float
    settle_time_s: float | None
    max_tracking_error: float | None
    rms_tracking_error: float | None
    final_tracking_error: float | None
    max_abs_u: float | None
    saturated_steps: int
    max_abs_theta: float | None
    max_abs_omega: float | None
    max_abs_w_d: float | None
    steps_simulated: int
    max_abs_dd: float | None
    constraints: ConstraintMetrics
    observer: ObserverMetrics | None = None
    qp: QPMetrics | None = None
    lyapunov: LyapunovMetrics | None = None
    local_bound: Any = None
    sampled_local: Any = None
    smoothness: SmoothnessMetrics | None = None
    wall_time_s: float | None = None
    steps_per_second: float | None = None

    def without_wall_clock(self) -> RunMetrics:
        """These metrics without the wall-clock measurements (loop time, steps/s, QP solve
        times), which differ from run to run: what a reproducible output shows."""
        qp = None if self.qp is None else dataclasses.replace(
            self.qp, solve_time_mean_s=None, solve_time_p99_s=None, solve_time_max_s=None)
        return dataclasses.replace(self, qp=qp, wall_time_s=None, steps_per_second=None)

    @property
    def max_abs_q(self) -> float | None:
        """Largest |q| (None without an observer)."""
        return None if self.observer is None else self.observer.max_abs_q

    @property
    def invariant_set(self) -> InvariantSetMetrics | None:
        """The {‖ζ‖²_Q ≤ σ} metrics (None without an observer or a finite σ)."""
        return None if self.observer is None else self.observer.invariant_set

    @property
    def max_tracking_norm_after_entry(self) -> float | None:
        """Largest ‖e_s‖ after the first entry into {‖ζ‖²_Q ≤ σ} (None if undefined)."""
        s = self.invariant_set
        return None if s is None else s.max_tracking_norm_after_entry

    def to_dict(self) -> dict[str, Any]:
        """The run's JSON ``"metrics"`` object (a group that is None leaves its keys out)."""
        out: dict[str, Any] = {
            "cost_J": self.cost_J,
            "cost_J_tracking": self.cost_J_tracking,
            "cost_J_input": self.cost_J_input,
            "settle_time_s": self.settle_time_s,
            "max_tracking_error": self.max_tracking_error,
            "rms_tracking_error": self.rms_tracking_error,
            "final_tracking_error": self.final_tracking_error,
            "max_abs_u": self.max_abs_u,
            "saturated_steps": self.saturated_steps,
            "max_abs_theta": self.max_abs_theta,
            "max_abs_omega": self.max_abs_omega,
            "max_abs_w_d": self.max_abs_w_d,
            "steps_simulated": self.steps_simulated,
            "max_abs_dd": self.max_abs_dd,
            "constraints": self.constraints.to_dict(),
        }
        ob = self.observer
        if ob is not None:
            out["max_abs_q"] = ob.max_abs_q
            s = ob.invariant_set
            if s is not None:
                out["set_first_entry_time"] = s.first_entry_time
                out["time_in_set"] = s.time_in_set
                out["time_in_set_after_entry_fraction"] = s.after_entry_fraction
                out["max_tracking_norm_after_entry"] = s.max_tracking_norm_after_entry
            out["max_zeta_norm_Q"] = ob.max_zeta_norm_Q
        if self.qp is not None:
            out["qp"] = self.qp.to_dict()
        if self.lyapunov is not None:
            out["lyapunov"] = self.lyapunov.to_dict()
        if self.local_bound is not None:
            out["local_bound"] = self.local_bound.to_dict()
        if self.sampled_local is not None:
            out["sampled_local"] = self.sampled_local.to_dict()
        if self.smoothness is not None:
            out["smoothness"] = self.smoothness.to_dict()
        out["wall_time_s"] = self.wall_time_s
        out["steps_per_second"] = self.steps_per_second
        return out


# --------------------------------------------------------------------------------------------
# computing them from the recorded arrays (n steps, the first ``last`` of them simulated)
# --------------------------------------------------------------------------------------------


def _finite(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x)]


def effective_disturbance(theta: np.ndarray, omega: np.ndarray, u_applied: np.ndarray,
                          T: float, b0: float, b1: float) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """The disturbances of the design model (3) as the sampled plant realises them.

    w_eff(i) = (θ'(i+1) − θ'(i))/T + b1 θ(i) − b0 u(i) makes the s2 row of (3) exact on the
    samples, Δd_eff(i) = (w_eff(i+1) − w_eff(i))/T, and η1(i) = (θ(i+1) − θ(i))/T − θ'(i) is
    the residual of the s1 row (docs/derivation.md §14): the quantities the sampled-plant
    certificate bounds, measured the same way (NaN where a next sample is missing).

    Examples
    --------
    >>> th = np.array([0.0, 0.5, 2.0]); om = np.array([1.0, 2.0, 3.0])
    >>> w, dd, eta = effective_disturbance(th, om, np.zeros(3), 0.5, 1.0, 0.0)
    >>> w.tolist()[:2], eta.tolist()[:2]
    ([2.0, 2.0], [0.0, 1.0])
    """
    n = len(theta)
    w = np.full(n, np.nan)
    w[:-1] = np.diff(omega) / T + b1 * theta[:-1] - b0 * u_applied[:-1]
    dd = np.full(n, np.nan)
    dd[:-1] = np.diff(w) / T
    eta = np.full(n, np.nan)
    eta[:-1] = np.diff(theta) / T - omega[:-1]
    return w, dd, eta


def tracking_metrics(*, t: np.ndarray, reference: np.ndarray, theta: np.ndarray,
                     omega: np.ndarray, u: np.ndarray, u_applied: np.ndarray,
                     w_d: np.ndarray, dd: np.ndarray, T: float, u_max: float,
                     settle_time: float | None, last: int) -> dict[str, Any]:
    """The scalar metrics of every controller, as keyword arguments of :class:`RunMetrics`.

    Parameters
    ----------
    t, reference, theta, omega, u, u_applied, w_d, dd : ndarray (n,)
        The run's arrays (NaN after a divergence).
    T : float
        Sampling period [s].
    u_max : float
        ū; ``saturated_steps`` counts |u| > ū.
    settle_time : float or None
        Errors are taken over t ≥ settle_time (all steps when None).
    last : int
        Steps simulated.

    Returns
    -------
    dict
        ``cost_J`` … ``max_abs_dd`` (every field of :class:`RunMetrics` up to ``constraints``).
    """
    valid = np.arange(len(t)) < last
    err = theta - reference
    e_after = _finite(np.abs(err)[valid & (t >= (settle_time or 0.0))])
    Jt = float(np.nansum(err[valid] ** 2) * T * COST_WEIGHT_TRACKING)
    Ju = float(np.nansum(u_applied[valid] ** 2) * T * COST_WEIGHT_INPUT)
    dd_v = _finite(dd[valid])
    return {
        "cost_J": Jt + Ju,
        "cost_J_tracking": Jt,
        "cost_J_input": Ju,
        "settle_time_s": settle_time,
        "max_tracking_error": float(e_after.max()) if e_after.size else None,
        "rms_tracking_error": float(np.sqrt(np.mean(e_after ** 2))) if e_after.size else None,
        "final_tracking_error": finite_or_none(abs(err[last - 1])),
        "max_abs_u": finite_or_none(np.nanmax(np.abs(u[valid]))),
        "saturated_steps": int(np.sum(np.abs(u[valid]) > u_max)),
        "max_abs_theta": finite_or_none(np.nanmax(np.abs(theta[valid]))),
        "max_abs_omega": finite_or_none(np.nanmax(np.abs(omega[valid]))),
        "max_abs_w_d": finite_or_none(np.nanmax(np.abs(w_d[valid]))),
        "steps_simulated": int(last),
        "max_abs_dd": float(np.max(np.abs(dd_v))) if dd_v.size else None,
    }


def constraint_metrics(rows: list[tuple[str, np.ndarray, float]], *, T: float, last: int,
                       n: int) -> ConstraintMetrics:
    """The constraint rows ``(name, x (n,), bound)`` over the first ``last`` of ``n`` steps.

    Parameters
    ----------
    rows : list of (str, ndarray, float)
        A row is violated at a step where |x|/bound − 1 > :data:`CONSTRAINT_REL_TOL` (or x is
        not finite).
    T : float
    last, n : int

    Returns
    -------
    ConstraintMetrics
    """
    worst_rel, worst_row, worst_step = -math.inf, None, None
    viol_any = np.zeros(n, dtype=bool)
    per_row: dict[str, ConstraintRow] = {}
    for name, x, bound in rows:
        rel = np.abs(x[:last]) / bound - 1.0
        rel = np.where(np.isfinite(rel), rel, np.inf)
        bad = rel > CONSTRAINT_REL_TOL
        viol_any[:last] |= bad
        k = int(np.argmax(rel))
        per_row[name] = ConstraintRow(max_abs=finite_or_none(np.nanmax(np.abs(x[:last]))),
                                      bound=bound, violations=int(bad.sum()))
        if rel[k] > worst_rel:
            worst_rel, worst_row, worst_step = float(rel[k]), name, k
    first = int(np.argmax(viol_any)) if viol_any.any() else None
    return ConstraintMetrics(
        violation_steps=int(viol_any.sum()), worst_relative_excess=finite_or_none(worst_rel),
        worst_row=worst_row, worst_step=worst_step, first_violation_step=first,
        first_violation_time=None if first is None else float(first * T), rows=per_row)


def observer_metrics(*, q: np.ndarray, zeta_norm_Q: np.ndarray, v: np.ndarray, s: np.ndarray,
                     sigma: float | None, T: float, last: int) -> ObserverMetrics:
    """The metrics of a controller with an ESO.

    Parameters
    ----------
    q : ndarray (n,)
        q(i) = T fhan + T b1 ŝ1(i).
    zeta_norm_Q : ndarray (n,)
        ‖ζ(i)‖²_Q of the true ζ.
    v, s : ndarray (n, 2)
        TD outputs (v1, v2) and plant state (θ, θ').
    sigma : float or None
        Ultimate bound σ; the invariant-set metrics need it finite.
    T : float
    last : int

    Returns
    -------
    ObserverMetrics
    """
    n = len(q)
    valid = np.arange(n) < last
    inv = None
    if sigma is not None and math.isfinite(sigma):
        inside = (zeta_norm_Q <= sigma) & valid
        entry = int(np.argmax(inside)) if inside.any() else None
        fraction = track = None
        if entry is not None:
            span = (last - entry) * T
            fraction = float(inside[entry:last].sum() * T / span) if span > 0 else None
            es = np.stack([v[:, 0] - s[:, 0], v[:, 1] - s[:, 1]], axis=1)[entry:last]
            track = finite_or_none(np.nanmax(np.linalg.norm(es, axis=1)))
        inv = InvariantSetMetrics(first_entry_time=None if entry is None else float(entry * T),
                                  time_in_set=float(inside.sum() * T),
                                  after_entry_fraction=fraction,
                                  max_tracking_norm_after_entry=track)
    return ObserverMetrics(max_abs_q=finite_or_none(np.nanmax(np.abs(q[valid]))),
                           invariant_set=inv,
                           max_zeta_norm_Q=finite_or_none(np.nanmax(zeta_norm_Q[valid])))


def qp_metrics(*, status: np.ndarray, detail: np.ndarray, solve_time: np.ndarray,
               iterations: np.ndarray, last: int) -> QPMetrics:
    """Prob 1's statuses, solve times and iterations over the first ``last`` steps.

    Parameters
    ----------
    status : ndarray (n,) of str
        "solved", "infeasible", "inaccurate", "failed" ("not run" after a divergence).
    detail : ndarray (n,)
        The solver's text per step.
    solve_time : ndarray (n,)
        [s], NaN where no solver ran.
    iterations : ndarray (n,) of int
    last : int

    Returns
    -------
    QPMetrics
    """
    st = status[:last]
    bad = st != "solved"
    fb = int(np.argmax(bad)) if bad.any() else None
    ts = _finite(solve_time[:last])
    return QPMetrics(
        steps=int(last), not_solved_steps=int(bad.sum()), first_not_solved_step=fb,
        first_not_solved_status=None if fb is None else str(st[fb]),
        first_not_solved_detail=None if fb is None else str(detail[fb]),
        status_counts=dict(Counter(st.astype(str).tolist())),
        solve_time_mean_s=float(ts.mean()) if ts.size else None,
        solve_time_p99_s=float(np.percentile(ts, 99)) if ts.size else None,
        solve_time_max_s=float(ts.max()) if ts.size else None,
        iterations_mean=float(iterations[:last].mean()) if last else None)


def lyapunov_decrease(*, J_star: np.ndarray, zeta_hat: np.ndarray, h: np.ndarray,
                      status: np.ndarray, Q: np.ndarray, R: np.ndarray,
                      sigma: float | None) -> tuple[np.ndarray, float | None]:
    """The slack of Theorem 1's inequality per step, and the largest decrease.

    decrease(i) = J*(i+1) − J*(i) + ‖ζ̂(0,i)‖²_Q + ‖h*(0,i)‖²_R on consecutive solved steps
    (NaN elsewhere, and at the last step); slack(i) = decrease(i) − σ (NaN without a finite σ).

    Parameters
    ----------
    J_star, status : ndarray (n,)
    zeta_hat : ndarray (n, 8)
    h : ndarray (n, 4)
    Q, R : ndarray (8, 8), (4, 4)
    sigma : float or None

    Returns
    -------
    (slack (n,), largest finite decrease or None)
    """
    n = len(J_star)
    hR = np.einsum("ij,jk,ik->i", h, R, h)
    zQ = np.einsum("ij,jk,ik->i", zeta_hat, Q, zeta_hat)
    ok = status == "solved"
    both = ok[:-1] & ok[1:]
    dec = np.full(n, np.nan)
    dec[:-1] = np.where(both, J_star[1:] - J_star[:-1] + zQ[:-1] + hR[:-1], np.nan)
    slack = dec - (sigma if sigma is not None and math.isfinite(sigma) else math.nan)
    finite_dec = _finite(dec)
    return slack, (float(finite_dec.max()) if finite_dec.size else None)


def lyapunov_metrics(*, slack: np.ndarray, J_star: np.ndarray, sigma: float | None,
                     worst_decrease: float | None, last: int) -> LyapunovMetrics:
    """The Lyapunov metrics from the slack of :func:`lyapunov_decrease`.

    Parameters
    ----------
    slack, J_star : ndarray (n,)
    sigma : float or None
    worst_decrease : float or None
    last : int

    Returns
    -------
    LyapunovMetrics
    """
    sl = _finite(slack[:last])
    Jp = np.abs(J_star[:last])
    tol = LYAPUNOV_REL_TOL * (Jp[:-1] + Jp[1:]) if last > 1 else np.array([])
    sl_full = slack[: max(last - 1, 0)]
    over = np.isfinite(sl_full) & (sl_full > tol[: len(sl_full)])
    k = int(np.nanargmax(sl_full)) if np.isfinite(sl_full).any() else None
    return LyapunovMetrics(steps_checked=int(sl.size),
                           worst_slack=float(sl.max()) if sl.size else None, worst_step=k,
                           violations=int(over.sum()), sigma=finite_or_none(sigma),
                           worst_decrease=worst_decrease)


def signal_smoothness(x: np.ndarray, T: float, after: np.ndarray, scale: float,
                      fraction: float = SMOOTH_FRACTION) -> SignalSmoothness:
    """:class:`SignalSmoothness` of a sampled signal x (length n; NaN where not simulated).

    ``after`` (bool, n) marks the steps after the settle time; a step Δx(i) = x(i+1) − x(i)
    belongs to them when ``after[i+1]``.

    Examples
    --------
    >>> import numpy as np
    >>> m = signal_smoothness(np.array([0., 1., 0., 1., 0.]), 0.5, np.ones(5, bool), 1.0)
    >>> m.tv_per_s, m.alternation_share, m.max_step_after_settle
    (1.6, 1.0, 1.0)
    """
    x = np.asarray(x, dtype=float)
    dx = np.diff(x)
    ok = np.isfinite(dx)
    tv = tv_after = share = max_step = None
    if ok.any():
        tv = float(np.abs(dx[ok]).sum() / (len(x) * T))
        a = ok & np.asarray(after[1:], dtype=bool)
        if a.any():
            tv_after = float(np.abs(dx[a]).sum() / (a.sum() * T))
            max_step = float(np.abs(dx[a]).max())
            big = a & (np.abs(dx) > fraction * scale)
            pairs = a[1:] & a[:-1]
            if pairs.any():
                flips = (dx[1:] * dx[:-1] < 0) & big[1:] & big[:-1]
                share = float(flips[pairs].sum() / pairs.sum())
    return SignalSmoothness(tv, tv_after, share, max_step, float(scale), float(fraction))


def smoothness_metrics(*, t: np.ndarray, u: np.ndarray, l: np.ndarray | None,  # noqa: E741
                       T: float, u_max: float, settle_time: float | None, last: int,
                       l_scales: tuple[float, float, float] | None = None
                       ) -> SmoothnessMetrics:
    """:class:`SmoothnessMetrics` of u (scale ū) and, when given, l_1..l_3 (scales
    ``l_scales``, default β_k hε1 passed by the caller)."""
    valid = np.arange(len(t)) < last
    after = valid & (t >= (settle_time or 0.0))
    sig = {"u": signal_smoothness(np.where(valid, u, np.nan), T, after, u_max)}
    if l is not None and l_scales is not None:
        for k in range(3):
            sig[f"l{k + 1}"] = signal_smoothness(np.where(valid, l[:, k], np.nan), T, after,
                                                 float(l_scales[k]))
    return SmoothnessMetrics(sig)
