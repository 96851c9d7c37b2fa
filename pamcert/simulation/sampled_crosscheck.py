"""The simulation's test of the real sampled loop's invariant polytope (docs/derivation.md §17).

The certificate's ``sampled.local_invariant`` says that the real loop — the continuous plant
under a zero-order hold, the RH-ESO, the TD and the MPC — cannot leave the polytope O_s of
:func:`~pamcert.certificate.sampled.sampled_polytope` once it is in it, and
``sampled.local_bound`` that |θ − v1| then tends to within its bound (B_k k steps after entry,
:attr:`~pamcert.certificate.sampled.SampledPolytope.transient`). A run can contradict
both: this module rebuilds the real loop's state X(i)
(:data:`~pamcert.certificate.sampled.STATE_NAMES`) from the recorded samples, finds the
first step in O_s and tests every later step. It is a pure function of the trajectory and the
certificate's polytope; :func:`check_sampled_local` turns the result into
``sim.<name>.sampled_local``.

Only the steps where the polytope's premises hold are tested: the reference within its
envelope and, for the settled-reference level (``"q_ss"``), the TD at rest (v2 = 0 and
v1(i+1) = v1(i), i.e. fhan = 0). A step where they fail ends a tested stretch; entry is then
searched again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcert.checks import Check
from pamcert.jsonutil import finite_or_none
from pamcert.simulation.local import FIRST_TESTED_STEP, MEMBERSHIP_TOL

__all__ = [
    "REMAINDER_TOL",
    "SampledLocalMetrics",
    "TD_REST_TOL",
    "check_sampled_local",
    "real_loop_states",
    "sampled_local_metrics",
]

REMAINDER_TOL = 1e-6
"""Accepted error (rad/s²) of the remainder ρ̃(i) measured from the samples: the division by
Γ1 = T²/2 amplifies the integration error of a period (RK4, below 1e-12 rad here) to about
1e-8 rad/s² at T = 10 ms."""

TD_REST_TOL = 1e-12
"""|v2| and |fhan| T below this (rad/s) count as the TD at rest: Han's fhan reaches the
target exactly up to rounding of the order of 1e-16 · |v1| per step."""


def real_loop_states(theta: np.ndarray, omega: np.ndarray, s_hat: np.ndarray, v1: np.ndarray,
                     v2: np.ndarray, l_applied: np.ndarray) -> np.ndarray:
    """X(i) (n, 16) of the real loop from a run's samples.

    X = [θ, θ', ŝ1, ŝ2, ŝ3, v1, v2, ε1(i−1), ε1(i−2), ε1(i−3), l(i−1), l(i−2)] with
    ε1 = θ − ŝ1 measured; entries before i = 0 are zero (the MPC's virtual past differs: the
    caller tests from :data:`~pamcert.simulation.local.FIRST_TESTED_STEP` on).
    """
    n = len(theta)
    X = np.zeros((n, 16))
    X[:, 0], X[:, 1] = theta, omega
    X[:, 2:5] = s_hat
    X[:, 5], X[:, 6] = v1, v2
    e1 = np.asarray(theta) - np.asarray(s_hat)[:, 0]
    for k in (1, 2, 3):
        X[k:, 6 + k] = e1[:-k]
    X[1:, 10:13] = l_applied[:-1]
    X[2:, 13:16] = l_applied[:-2]
    return X


@dataclass(frozen=True)
class SampledLocalMetrics:
    """A run against the real loop's polytope O_s (``"sampled_local"`` in the run's metrics).

    Attributes
    ----------
    level : str
        The polytope's level (``"q_ss"`` or ``"q_max"``).
    tested_steps : int
        Steps where the premises held (reference in the envelope; TD at rest at ``"q_ss"``).
    entry_step : int or None
        First step in O_s (None: never).
    entry_time : float or None
    steps_after_entry : int
        Tested steps from an entry on.
    exits : int
        Steps after an entry outside O_s beyond :data:`~pamcert.simulation.local
        .MEMBERSHIP_TOL` (0 is the claim).
    first_exit_step : int or None
    worst_excess : float or None
        max (G X − g)/(1 + |g|) after entry (≤ 0 inside).
    transient_violations : int
        Steps after entry with |θ − v1| > B_k beyond the tolerance.
    worst_ratio : float or None
        max |θ − v1|/B_k after entry (≤ 1 holds).
    max_after_entry : float or None
        Largest |θ − v1| after entry.
    max_settled : float or None
        Largest |θ − v1| from K steps after entry on (B_K the last transient bound).
    bound : float
        The certificate's bound on |θ − v1| at the level (h_F).
    """

    level: str
    tested_steps: int
    entry_step: int | None
    entry_time: float | None
    steps_after_entry: int
    exits: int
    first_exit_step: int | None
    worst_excess: float | None
    transient_violations: int
    worst_ratio: float | None
    max_after_entry: float | None
    max_settled: float | None
    bound: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-native."""
        return {"level": self.level, "tested_steps": self.tested_steps,
                "entry_step": self.entry_step, "entry_time": self.entry_time,
                "steps_after_entry": self.steps_after_entry, "exits": self.exits,
                "first_exit_step": self.first_exit_step,
                "worst_excess": finite_or_none(self.worst_excess),
                "transient_violations": self.transient_violations,
                "worst_ratio": finite_or_none(self.worst_ratio),
                "max_after_entry": finite_or_none(self.max_after_entry),
                "max_settled": finite_or_none(self.max_settled),
                "bound": finite_or_none(self.bound)}


def _premises(poly: Any, X: np.ndarray) -> np.ndarray:
    """Steps where the polytope's premises hold (reference envelope; TD at rest at q_ss)."""
    v1, v2 = X[:, 5], X[:, 6]
    ok = np.all(np.isfinite(X), axis=1)
    ok &= np.abs(v1) <= poly.v_max[0] * (1 + 1e-12)
    if poly.level == "q_ss":
        dv2 = np.full(len(v2), np.inf)              # T fhan(i) = v2(i+1) − v2(i)
        dv2[:-1] = np.abs(np.diff(v2))
        ok &= (np.abs(v2) <= TD_REST_TOL) & (dv2 <= TD_REST_TOL)
    else:
        ok &= np.abs(v2) <= poly.v_max[1] * (1 + 1e-12)
    ok[:FIRST_TESTED_STEP] = False
    return ok


def _remainder_excess(poly: Any, X: np.ndarray, u: np.ndarray | None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The increment form's extra coordinates: ρ̃(i−1) (n, 2) measured from the samples
    (:meth:`~pamcert.certificate.sampled.SampledPolytope.held_remainder`) and, per step,
    the excess of |ρ̃(i−1)| over ρ_O and of |Δρ̃(i−1)| over D_O relative to them (≤ 0:
    within; inf where not measured)."""
    n = len(X)
    rho_prev = np.zeros((n, 2))
    over = np.full(n, np.inf)
    if u is None:
        return rho_prev, over
    rho = poly.held_remainder(X[:, :2], np.asarray(u, dtype=float)[:n])   # ρ̃(0..n−2)
    rho_prev[1:] = rho
    d_rho = np.full((n, 2), np.inf)
    d_rho[2:] = np.abs(np.diff(rho, axis=0))
    tol = REMAINDER_TOL
    over[1:] = (np.abs(rho).max(axis=1) - poly.rho_O - tol) / poly.rho_O
    over = np.maximum(over, (d_rho.max(axis=1) - poly.rate_O - tol) / poly.rate_O)
    return rho_prev, np.where(np.isfinite(over), over, np.inf)


def sampled_local_metrics(poly: Any, X: np.ndarray, *, T: float, last: int,
                          u: np.ndarray | None = None) -> SampledLocalMetrics:
    """Entries into O_s, exits after them and the transient bound of |θ − v1| on a run.

    Parameters
    ----------
    poly : pamcert.certificate.sampled.SampledPolytope
    X : ndarray (n, 16)
        :func:`real_loop_states` of the run.
    T : float
    last : int
        Steps simulated.
    u : ndarray (n,), optional
        The applied input; needed by a polytope of the increment form (``poly.method ==
        "rate"``), whose coordinates include the previous remainder ρ̃(i−1), measured from
        the samples; there the remainder's value and increment must also stay within
        ρ_O and D_O after entry (beyond :data:`REMAINDER_TOL` they count as exits).
    """
    X = np.asarray(X, dtype=float)[:last]
    ok = _premises(poly, X)
    ex = np.full(len(X), np.inf)
    if poly.method == "rate":
        rho_prev, over = _remainder_excess(poly, X, None if u is None else u[:last])
        ex[ok] = np.maximum(poly.excess(X[ok], rho_prev[ok]), over[ok])
    else:
        ex[ok] = poly.excess(X[ok])
    err = np.abs(X[:, 0] - X[:, 5])
    B = np.asarray(poly.transient)
    entry, after, exits, first_exit = None, 0, 0, None
    worst_ex, worst_ratio, viol = -math.inf, -math.inf, 0
    max_after, max_settled = -math.inf, -math.inf
    i = 0
    n = len(X)
    while i < n:
        if not (ok[i] and ex[i] <= 0.0):
            i += 1
            continue
        j = i                                   # an entry: test while the premises hold
        entry = j if entry is None else entry
        while i < n and ok[i]:
            k = i - j
            Bk = B[min(k, len(B) - 1)]
            after += 1
            worst_ex = max(worst_ex, float(ex[i]))
            if ex[i] > MEMBERSHIP_TOL:
                exits += 1
                first_exit = i if first_exit is None else first_exit
            worst_ratio = max(worst_ratio, float(err[i] / Bk))
            viol += int(err[i] > Bk * (1 + MEMBERSHIP_TOL) + 1e-15)
            max_after = max(max_after, float(err[i]))
            if k >= len(B) - 1:
                max_settled = max(max_settled, float(err[i]))
            i += 1
    fin = (lambda x: None if not math.isfinite(x) else x)  # noqa: E731
    return SampledLocalMetrics(
        level=poly.level, tested_steps=int(ok.sum()), entry_step=entry,
        entry_time=None if entry is None else entry * T, steps_after_entry=after, exits=exits,
        first_exit_step=first_exit, worst_excess=fin(worst_ex), transient_violations=viol,
        worst_ratio=fin(worst_ratio), max_after_entry=fin(max_after),
        max_settled=fin(max_settled), bound=float(poly.bound))


def _outside(scenario: Any, poly: Any) -> list[str]:
    """Why a scenario's plant is outside the polytope's remainder bound ([] when inside)."""
    out = []
    if scenario.plant == "design":
        out.append("the plant is the Euler design model (3), not the continuous plant the "
                   "real loop is built from")
    if (scenario.d is not None or scenario.f is not None) and \
            scenario.name not in getattr(poly, "covered", ()):
        out.append("the scenario's d, f (model (37)) are not in the remainder bound")
    return out


def check_sampled_local(setup: Any, scenario: Any, run: Any, pre: str) -> list[Check]:
    """``<pre>.sampled_local`` when the certificate proved the real loop's invariance.

    [] when the setup carries no polytope (nothing proved, nothing to cross-check). Inside
    the polytope's premises a step outside O_s after entry, or |θ − v1| above its transient
    bound, contradicts ``sampled.local_invariant`` / ``sampled.local_bound`` and fails; never
    entering is a skip that says so; a plant outside the remainder bound turns a violation into a
    warning.
    """
    poly = getattr(setup, "sampled_local", None)
    if poly is None:
        return []
    m = run.metrics.sampled_local
    cid, key = f"{pre}.sampled_local", "requirements.tracking_error_max"
    label = f"{scenario.name} (rh-eso-mpc)"
    lvl = ("settled reference (tested while the TD is at rest)" if poly.level == "q_ss"
           else "any reference in the envelope")
    if m is None:
        return [Check(cid, "skip", None, f"{label}: no record of the real loop's state",
                      key="mpc")]
    if m.entry_step is None:  # nothing tested: says so, and does not decide the verdict
        return [Check(cid, "skip", None,
                      f"{label}: the real loop's state never entered its invariant polytope "
                      f"O_s ({lvl}; {m.tested_steps} steps where its premises held); "
                      f"sampled.local_invariant is not tested by this run", key=key)]
    head = (f"{label}: the real loop's state entered O_s ({lvl}) at t = {m.entry_time:.4g} s "
            f"(step {m.entry_step}); over the {m.steps_after_entry} tested steps from there")
    outside = _outside(scenario, poly)
    status = "warn" if outside else "fail"
    why = (" The run is outside the real loop's remainder bound (" + "; ".join(outside)
           + "), so this does not contradict the certificate." if outside else
           " This contradicts the certificate (sampled.local_invariant): its premises held.")
    if m.exits:
        return [Check(cid, status, -float(m.worst_excess),
                      f"{head} it left O_s at {m.exits} steps (first at step "
                      f"{m.first_exit_step}, worst row excess {m.worst_excess:.3g})." + why,
                      key=key)]
    if m.transient_violations:
        return [Check(cid, status, 1.0 - float(m.worst_ratio),
                      f"{head} |theta - v1| exceeded its transient bound by a factor "
                      f"{m.worst_ratio:.4g} ({m.transient_violations} steps)." + why, key=key)]
    settled = ("" if m.max_settled is None else
               f", {m.max_settled:.4g} rad once the transient bound has settled")
    return [Check(cid, "pass", 1.0 - float(m.worst_ratio),
                  f"{head} every step stayed in O_s and |theta - v1| within its transient "
                  f"bound (at most {m.worst_ratio:.3g} of it); largest |theta - v1| after "
                  f"entry {m.max_after_entry:.4g} rad{settled}, against the certified "
                  f"sampled.local_bound {m.bound:.4g} rad", key=key)]
