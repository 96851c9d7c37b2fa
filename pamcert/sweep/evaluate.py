"""The worker function of a sweep: one point → one flat row.

:func:`evaluate_point` runs in the Dask workers (the engine imports it by name): it applies the
point's overrides to the base design's TOML data, validates the design with the loader,
certifies it with the public :func:`pamcert.certify` and flattens the result into one row of
plain numbers and strings (one Parquet row). Nothing but the small override dict and the base
data crosses the wire; solver objects stay in the worker.

Row columns
-----------
verdict, first_failing (id of the first failing or inconclusive check, else null),
first_failing_message, n_fail; design_name, design_hash (sha256 of the point's canonical
design data); k1, k2, beta1, beta2, beta3 (the gains the certificate used), omega_c, omega_o
(when given as bandwidths, rad/s); ``check.<id>`` (status) and ``margin.<id>`` (margin, null
when none) of every check; rho (ρ(A_ζ)), lambda_max_P (λmax(P)); room_state, room_input (the
relative margins of ``sets.state_nonempty`` and ``sets.input_nonempty``) and room_min (the
smaller: the smallest tightened room, a fraction of its bound); terminal_status,
terminal_iterations, terminal_rows (the sound terminal set, §7); sigma (σ, §8),
tracking_bound (its tracking-error bound [rad]), local_bound and local_bound_moving
(|θ − v1| [rad] for a settled step and for any reference, §15, when the result has them);
sampled_rho (the largest ρ of the real sampled loop over the parameter box, §17),
sampled_proved (its stability proved), sampled_local_bound (|θ − v1| on the sampled plant
for a settled step, when its invariance is proved);
certify_s (wall-clock seconds of certify).

With ``simulate = true``, over the rh-eso-mpc runs (the worst run): sim_max_tracking_error,
sim_rms_tracking_error [rad] (after the settle time), sim_max_abs_u, sim_tv_u (total
variation of u per second after the settle time, Σ|u(i+1) − u(i)| / duration [1/s]),
sim_max_du (largest |u(i+1) − u(i)|), sim_infeasible_steps (QP steps not solved).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

import pamcert
from pamcert.sweep.points import design_of_point

__all__ = ["certificate_row", "evaluate_point", "input_variation", "make_base"]


def make_base(data: dict, *, name: str, simulate: bool = False, scenario: str | None = None,
              qp_solver: str = "daqp") -> dict[str, Any]:
    """What every chunk carries: the base design data and how to certify each point."""
    return {"design": data, "name": name, "simulate": bool(simulate), "scenario": scenario,
            "qp_solver": qp_solver}


def _finite(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def input_variation(t: np.ndarray, u: np.ndarray, after: float) -> tuple[float, float]:
    """Total variation of u per second after time ``after``, and the largest |Δu|.

    TV = Σ_{t_i >= after} |u(i+1) − u(i)| / (t_end − after): the average rate at which the
    command moves, a measure of chatter (zero for a constant input).

    Examples
    --------
    >>> t = np.arange(5) * 0.5
    >>> input_variation(t, np.array([0.0, 1.0, 0.0, 1.0, 1.0]), after=0.0)
    (1.5, 1.0)
    """
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    keep = np.isfinite(u)
    t, u = t[keep], u[keep]
    if len(u) < 2:
        return 0.0, 0.0
    du = np.abs(np.diff(u))
    sel = t[:-1] >= after
    span = t[-1] - max(after, t[0])
    tv = float(du[sel].sum() / span) if span > 0 and sel.any() else 0.0
    return tv, float(du.max())


def _local_bound(result: Any, level: str) -> float | None:
    """The local bound of |θ − v1| [rad] at ``level`` ("q_ss": a settled step reference, the
    level compared with ``requirements.tracking_error_max``; "q_max": any reference), or None
    when the stage did not run or F is not invariant at that level (docs/derivation.md §15)."""
    lb = getattr(result, "local_bound", None)
    if lb is None:
        return None
    return _finite(lb.bound("theta-v1", level))


def certificate_row(result: Any) -> dict[str, Any]:
    """The flat row of one :class:`pamcert.CertificationResult` (see the module docstring)."""
    d = result.design
    g = d.gains
    row: dict[str, Any] = {"verdict": result.verdict}
    bad = result.failing()
    row["first_failing"] = bad[0].id if bad else None
    row["first_failing_message"] = bad[0].message if bad else None
    row["n_fail"] = sum(c.status == "fail" for c in result.checks)
    row["design_name"] = d.name
    row["design_hash"] = d.source.sha256
    row.update({"k1": float(g.k[0]), "k2": float(g.k[1]), "beta1": float(g.beta[0]),
                "beta2": float(g.beta[1]), "beta3": float(g.beta[2]),
                "omega_c": g.omega_c, "omega_o": g.omega_o})
    margins = {}
    for c in result.checks:
        row[f"check.{c.id}"] = c.status
        row[f"margin.{c.id}"] = _finite(c.margin)
        margins[c.id] = _finite(c.margin)
    row["rho"] = _finite(result.model.spectral_radius) if result.model is not None else None
    row["lambda_max_P"] = _finite(result.lmi.lambda_max_P) if result.lmi is not None else None
    rs, ri = margins.get("sets.state_nonempty"), margins.get("sets.input_nonempty")
    row["room_state"], row["room_input"] = rs, ri
    row["room_min"] = min(rs, ri) if rs is not None and ri is not None else None
    term = getattr(result.terminal, "sound", None) if result.terminal is not None else None
    row["terminal_status"] = getattr(term, "status", None)
    row["terminal_iterations"] = getattr(term, "iterations", None)
    G = getattr(term, "G", None)
    row["terminal_rows"] = int(np.shape(G)[0]) if G is not None else None
    b = result.bound
    row["sigma"] = _finite(b.sigma) if b is not None else None
    row["tracking_bound"] = _finite(b.tracking_bound) if b is not None else None
    row["local_bound"] = _local_bound(result, "q_ss")
    row["local_bound_moving"] = _local_bound(result, "q_max")
    smp = getattr(result, "sampled", None)
    row["sampled_rho"] = _finite(smp.rho_max) if smp is not None else None
    row["sampled_proved"] = bool(smp.proved) if smp is not None else None
    sl = getattr(result, "sampled_local", None)
    lv = None if sl is None else sl.levels.get("q_ss")
    row["sampled_local_bound"] = (_finite(lv.theta_v1) if lv is not None and lv.invariant
                                  else None)
    return row


def _simulation_row(result: Any) -> dict[str, Any]:
    sim = result.simulation
    out: dict[str, Any] = {k: None for k in (
        "sim_max_tracking_error", "sim_rms_tracking_error", "sim_max_abs_u", "sim_tv_u",
        "sim_max_du", "sim_infeasible_steps")}
    if sim is None:
        return out
    worst: dict[str, float] = {}
    infeasible = 0
    settle = result.design.requirements.settle_time or 0.0

    def bump(key: str, value: Any) -> None:
        v = _finite(value)
        if v is not None:
            worst[key] = max(worst.get(key, -math.inf), v)

    for run in sim.runs:
        if run.controller != "rh-eso-mpc":
            continue
        m = run.metrics
        bump("sim_max_tracking_error", m.max_tracking_error)
        bump("sim_rms_tracking_error", m.rms_tracking_error)
        bump("sim_max_abs_u", m.max_abs_u)
        smooth = getattr(m, "smoothness", None)  # a typed metric, when the simulation has it
        tv = getattr(smooth, "total_variation_per_s", None) if smooth is not None else None
        if tv is None and run.u is not None and run.t is not None:
            tv, du = input_variation(run.t, run.u, after=settle)
            bump("sim_max_du", du)
        bump("sim_tv_u", tv)
        if m.qp is not None:
            infeasible += int(m.qp.not_solved_steps)
    out.update(worst)
    out["sim_infeasible_steps"] = infeasible
    return out


def evaluate_point(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Certify one point of a sweep (runs in a worker).

    Parameters
    ----------
    base : dict
        :func:`make_base`'s dict: the base design's TOML data and the certify options.
    overrides : dict
        ``{dotted key: value}`` of this point.

    Returns
    -------
    dict
        One flat row (module docstring).

    Raises
    ------
    pamcert.errors.DesignFileError
        The point makes an invalid design (the sweep writes it as an error row).
    """
    design = design_of_point(base["design"], overrides, name=base.get("name", "<sweep point>"))
    t0 = time.perf_counter()
    result = pamcert.certify(design, simulate=bool(base.get("simulate")),
                             scenario=base.get("scenario"),
                             qp_solver=base.get("qp_solver", "daqp"))
    row = certificate_row(result)
    if base.get("simulate"):
        row.update(_simulation_row(result))
    row["certify_s"] = time.perf_counter() - t0
    return row
