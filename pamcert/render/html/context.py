"""The self-contained HTML certification report.

:func:`render_html` is a pure function of a :class:`~pamcert.result.CertificationResult`: it
draws the figures once (cached per result object, see
:func:`pamcert.render.html.report_figures.report_figures`), builds a plain
context of strings and numbers (:func:`build_context`) and renders the jinja2 template
``pamcert/templates/report.html.j2`` with autoescaping on. Every string that comes from the
design file reaches the page through the template's escaping; the only markup inserted
verbatim is the SVG that :mod:`pamcert.render.html.figures` produced from numbers and fixed labels.

The page fetches nothing: CSS is inline, figures are inline SVG, there is no script and no
web font, and it prints to PDF with figures kept whole (``@media print``).

A stage that did not run (its section of the result is None) is shown as "not run" with the
reason, never silently dropped.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pamcert._version import __version__
from pamcert.formatting import format_margin, format_number
from pamcert.jsonutil import finite_or_none
from pamcert.render.common import written_values
from pamcert.render.html.report_figures import (
    ReportFigures,
    report_figures,
    room_of,
    row_label,
    runs_of,
    scenario_groups,
)
from pamcert.result import CertificationResult

if TYPE_CHECKING:
    pass

__all__ = [
    "HEADLINE_METRICS",
    "MC_RUN_ROWS",
    "METRIC_LABELS",
    "STAGES",
    "TEMPLATE_DIR",
    "TEMPLATE_NAME",
    "build_context",
    "environment",
    "figure_count",
    "fmt",
    "metric_label",
    "read_report_metadata",
    "render_html",
]

TEMPLATE_DIR = Path(__file__).resolve().parent / "templates"
TEMPLATE_NAME = "report.html.j2"

#: Pipeline stages in report order, with their headings.
STAGES: tuple[tuple[str, str], ...] = (
    ("model", "Model (docs/derivation.md §1–4)"),
    ("lmi", "LMI certificate (Theorem 1, docs/derivation.md §5)"),
    ("sets", "Tightened sets (eqs. 27–28, docs/derivation.md §6)"),
    ("terminal", "Terminal set (Lemma 1, docs/derivation.md §7)"),
    ("bound", "Ultimate bound σ (Theorem 1, docs/derivation.md §8)"),
    ("sim", "Closed-loop simulation (cross-checks)"),
)

_ROW_UNITS = {"r1": "rad", "r2": "rad/s", "eps1": "rad", "eps2": "rad/s", "eps3": "rad/s²"}


# --------------------------------------------------------------------------- formatting


def fmt(x: Any, digits: int = 6) -> str:
    """A number for a table: ``digits`` significant digits, "—" for None, "∞"/"NaN" spelt out.

    Examples
    --------
    >>> fmt(0.0497359213), fmt(None), fmt(float("inf")), fmt(3), fmt(True)
    ('0.0497359', '—', '∞', '3', 'yes')
    """
    if x is None:
        return "—"
    if isinstance(x, bool | np.bool_):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        return str(int(x))
    if isinstance(x, float | np.floating):
        x = float(x)
        if math.isnan(x):
            return "NaN"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        return format_number(x, digits)
    if isinstance(x, complex):
        return f"{x.real:.{digits}g}{x.imag:+.{digits}g}j"
    if isinstance(x, np.ndarray):
        return fmt(x.tolist(), digits)
    if isinstance(x, list | tuple):
        return "[" + ", ".join(fmt(v, digits) for v in x) + "]"
    return str(x)


def _written(x: Any) -> str:
    """A value as written in the TOML file (strings keep their units)."""
    if x is None:
        return "—"
    if isinstance(x, str):
        return x
    if isinstance(x, list):
        return "[" + ", ".join(_written(v) for v in x) + "]"
    if isinstance(x, float):
        return repr(x)
    return str(x)


# --------------------------------------------------------------------------- result access


def _flatten(d: Any, prefix: str = "", depth: int = 0) -> list[tuple[str, Any]]:
    """Nested dicts → (dotted key, leaf value) pairs."""
    if hasattr(d, "to_dict") and not isinstance(d, Mapping):
        d = d.to_dict()
    if isinstance(d, Mapping) and depth < 6:
        out: list[tuple[str, Any]] = []
        for k, v in d.items():
            out += _flatten(v, f"{prefix}.{k}" if prefix else str(k), depth + 1)
        return out
    return [(prefix, d)]


def _leaf_text(v: Any) -> str:
    if isinstance(v, list) and len(v) > 12:
        return f"[{len(v)} values]"
    return fmt(v, 4)


# --------------------------------------------------------------------------- local-bound table


_QUANTITY_LABELS = {"theta-v1": "θ − v1", "dtheta-v2": "θ' − v2", "r1": "r1", "r2": "r2",
                    "eps1": "ε1", "eps2": "ε2", "eps3": "ε3"}
_QUANTITY_UNITS = {"theta-v1": "rad", "dtheta-v2": "rad/s", "r1": "rad", "r2": "rad/s",
                   "eps1": "rad", "eps2": "rad/s", "eps3": "rad/s²"}


def _local_bound_rows(result: CertificationResult) -> list[dict]:
    """Per tracking quantity: local bounds (both levels), σ's bound, simulated max, ratio.

    σ's bound is ‖M‖ λ_min(Q)^{−1/2} σ^{1/2} for θ − v1, θ' − v2 (components of e_s) and
    λ_min(Q)^{−1/2} σ^{1/2} for the components of ζ (docs/derivation.md §8). The simulated
    maximum is over the rh-eso-mpc runs, from K steps after the first entry into O on (K: the
    transient bound has decayed to the local bound within 0.1 %).
    """
    lb = result.local_bound
    if lb is None:
        return []
    b = result.bound
    sig = None if b is None else finite_or_none(b.tracking_bound)
    seen: dict[str, float] = {}
    for run in runs_of(result):
        m = run.metrics.local_bound
        after = {} if m is None else m.max_settled
        for q, v in dict(after).items():
            if v is not None and math.isfinite(float(v)):
                seen[q] = max(seen.get(q, 0.0), float(v))
    rows = []
    for q, v in lb.levels["q_max"].tracking.items():
        claimed = lb.levels["q_max"].invariant
        vs = lb.levels["q_ss"].tracking.get(q)
        s_b = None if sig is None else (sig if q in ("theta-v1", "dtheta-v2")
                                        else sig / float(b.M_norm))
        mx = seen.get(q)
        rows.append({
            "quantity": _QUANTITY_LABELS.get(q, q), "unit": _QUANTITY_UNITS.get(q, ""),
            "local": fmt(v, 4) if claimed else f"{fmt(v, 4)} (not claimed)",
            "local_ss": fmt(vs, 4) if lb.levels["q_ss"].invariant else "not claimed",
            "sigma": fmt(s_b, 4) if s_b is not None else "—",
            "sim": fmt(mx, 4) if mx is not None else "—",
            "ratio": fmt(mx / v, 3) if mx is not None and v > 0 else "—",
            "ok": bool(mx is None or mx <= v)})
    return rows


def _local_bound_note(result: CertificationResult) -> str:
    """Which scenarios' runs are outside the local bound's assumptions (their maxima can
    exceed it without contradicting the certificate)."""
    warned = [c.id.split(".")[1] for c in result.checks
              if c.id.startswith("sim.") and c.id.endswith(".local_bound") and c.status == "warn"]
    if not warned:
        return ""
    return ("Outside the local bound's assumptions (Δd neglected by the certificate, or a "
            "plant with a sampled-data residual; see the sim.<name>.local_bound checks): "
            + ", ".join(warned) + ". Their maxima may exceed the local bound without "
            "contradicting it.")


# --------------------------------------------------------------------------- context


def _parameters(result: CertificationResult) -> tuple[list[dict], list[dict]]:
    d = result.design
    p, c, g = d.plant, d.constraints, d.gains
    written = written_values(d.source.as_written)

    def mat(m: np.ndarray) -> str:
        m = np.asarray(m)
        if np.allclose(m, np.diag(np.diag(m))):
            diag = np.diag(m)
            if np.allclose(diag, diag[0]):
                return f"{fmt(float(diag[0]))} · I{len(diag)}"
            return "diag" + fmt(diag)
        return fmt(m)

    rows = [
        ("plant.R", "R̃, moment arm", p.R, "m"),
        ("plant.l", "l̃, driving-link length", p.l, "m"),
        ("plant.L0", "L0, PAM rest length", p.L0, "m"),
        ("plant.b", "b, rayon length", p.b, "m"),
        ("plant.p0", "p0, preload pressure", p.p0, "Pa"),
        ("plant.m", "m, mass", p.m, "kg"),
        ("plant.g", "g, gravity", p.g, "m/s²"),
        ("plant.k0", "k0, valve gain", p.k0, "—"),
        ("plant.N", "N, fibre turns", p.N, "—"),
        ("sampling.T", "T, sampling period", d.T, "s"),
        ("constraints.s1_max", "s̄1, bound on |θ|", c.s1_max, "rad"),
        ("constraints.s2_max", "s̄2, bound on |θ'|", c.s2_max, "rad/s"),
        ("constraints.u_max", "ū, bound on |u|", c.u_max, "—"),
        ("constraints.w_max", "w̄d, bound on |w_d| (empty: derived)", c.w_max, "rad/s²"),
        ("constraints.r_max", "(r̄1, r̄2), tracking-error bounds", c.r_max, "rad, rad/s"),
        ("constraints.eps_max", "(hε1, hε2, hε3), ESO-error bounds", c.eps_max,
         "rad, rad/s, rad/s²"),
        ("constraints.dw_max", "Δ̄d, bound on |Δd| (empty: neglected)", c.dw_max, "rad/s³"),
        *([("gains.omega_c", "ω_c, tracking bandwidth (§16)", g.omega_c, "rad/s")]
          if g.omega_c is not None else []),
        ("gains.k", "(k1, k2), tracking gains" + (" = (ω_c²/b0, 2ω_c/b0)"
                                                  if g.omega_c is not None else ""),
         g.k, "1/rad, s/rad"),
        *([("gains.omega_o", "ω_o, observer bandwidth (§16)", g.omega_o, "rad/s")]
          if g.omega_o is not None else []),
        ("gains.beta", "(β1, β2, β3), ESO gains" + (" = (3ω_o, 3ω_o², ω_o³)"
                                                     if g.omega_o is not None else ""),
         g.beta, "1/s, 1/s², 1/s³"),
        ("td.r", "r_s, TD speed", d.td.r, "rad/s²"),
        ("td.h0", "h0, TD filter step", d.td.h0, "s"),
        ("mpc.horizon", "Ts, prediction horizon", d.mpc.horizon, "steps"),
        ("mpc.Q", "Q, state weight (8×8)", mat(d.mpc.Q), "—"),
        ("mpc.R", "R, input weight (4×4)", mat(d.mpc.R), "—"),
        ("mpc.formulation", "formulation of Prob 1", d.mpc.formulation, "—"),
        ("mpc.initial_state", "initial MPC state", d.mpc.initial_state, "—"),
        ("requirements.tracking_error_max", "required tracking error",
         d.requirements.tracking_error_max, "rad"),
        ("requirements.settle_time", "settle time for the requirement",
         d.requirements.settle_time, "s"),
    ]
    out = []
    for key, what, si, unit in rows:
        if key in written:
            as_w = _written(written[key])
        elif key == "gains.k" and g.omega_c is not None:
            as_w = "(derived from omega_c)"
        elif key == "gains.beta" and g.omega_o is not None:
            as_w = "(derived from omega_o)"
        elif d.source.as_written or d.source.path != "<memory>":
            as_w = "(not in file: default)" if si is not None else "(not given)"
        else:
            as_w = "—"
        out.append({"key": key, "what": what, "written": as_w,
                    "si": si if isinstance(si, str) else fmt(si), "unit": unit})
    used = {key for key, *_ in rows} | {"schema", "design.name", "design.description"}
    others = [{"key": k, "written": _written(v)} for k, v in written.items() if k not in used]
    return out, others


def _derived(result: CertificationResult) -> list[dict]:
    m = result.model
    coef = m.coefficients
    d = result.design
    rows = [
        ("b0", "input gain of eq. (2): R̃ k0 (3L0² − b²) / (2π N² m l̃²)", coef.b0, "rad/s²"),
        ("b1", "stiffness of eq. (2): 3 R̃² L0 p0 / (π N² m l̃²)", coef.b1, "1/s²"),
        ("kw", "coupling of w_d = kw θ² u − (g/l̃) sin θ", coef.kw, "1/s²"),
        ("w̄d (model)", "kw s̄1² ū + (g/l̃) sin s̄1 (derivation §1)", coef.w_max_model,
         "rad/s²"),
        ("w̄d (used)", "the certificate's bound on |w_d|"
         + (" (design file)" if d.constraints.w_max is not None else " (derived)"),
         m.w_max, "rad/s²"),
    ]
    t = result.tightening
    if t is not None:
        rows.append(("q̄", "T r_s + T b1 (s̄1 + r̄1), bound on |q| (derivation §4)", t.q_max,
                     "rad/s"))
        rows.append(("(w̄d + hε3)/b0", "input room the unknown ŝ3/b0 needs (deviation D4)",
                     t.input_offset, "—"))
    else:
        rows.append(("q̄", "bound on |q| (tightening not run)", None, "rad/s"))
    rows.append(("ρ(A_ζ)", "spectral radius of the closed loop", m.spectral_radius, "—"))
    return [{"name": a, "what": b, "value": fmt(v), "unit": u} for a, b, v, u in rows]


def _key_numbers(result: CertificationResult) -> list[dict]:
    rows: list[tuple[str, Any]] = [("ρ(A_ζ)", result.model.spectral_radius)]
    lmi = result.lmi
    if lmi is None:
        rows.append(("LMI", "not run"))
    else:
        rows += [("P computed by", f"{lmi.method} (strictness δ = {fmt(lmi.delta, 3)})"),
                 ("SDP solver status (informational)", lmi.solver_status),
                 ("λmax(P), λmin(P)", f"{fmt(lmi.lambda_max_P, 4)}, {fmt(lmi.lambda_min_P, 4)}"),
                 ("λmax(AᵀPA − P + Q) (float)", fmt(lmi.max_eig_residual, 4)),
                 ("exact rational LDLᵀ verification", "proved" if lmi.exact_verified
                  else "NOT proved")]
    t = result.tightening
    if t is not None:
        room = np.asarray(t.bounds)[None, :] - np.asarray(t.phi)
        k = np.unravel_index(int(np.argmin(room / np.asarray(t.bounds)[None, :])), room.shape)
        input_room = room_of(t)
        rows += [("q̄", t.q_max),
                 ("smallest state room", f"{fmt(float(room[k]), 4)} on {t.row_names[k[1]]} at "
                  f"s = {k[0]} ({fmt(100 * float(room[k]) / float(t.bounds[k[1]]), 3)}% of "
                  f"its bound)"),
                 ("smallest input room (s ≥ 1)", fmt(float(np.min(input_room[1:])), 4)
                  if len(input_room) > 1 else "—")]
    term = result.terminal
    if term is not None:
        s = term.sound
        rows += [("sound terminal set", "not computed: A_ζ is not Schur"
                  if s.status == "not_schur" else
                  f"{s.status} after {s.iterations} iterations, {np.asarray(s.g).size} rows, "
                  f"Chebyshev radius {fmt(s.chebyshev_radius, 3)}"),
                 ("paper's terminal set", "invariant" if term.paper.invariant else
                  f"NOT invariant (row {term.paper.worst_row}, slack "
                  f"{fmt(term.paper.worst_slack, 3)})")]
    lb = result.local_bound
    if lb is not None:
        ref = lb.levels["q_max"]
        rows += [("ρ(A_cl), unconstrained MPC loop", lb.law.spectral_radius),
                 ("local bound |θ − v1| (any reference; settled step) [rad]",
                  f"{fmt(lb.bound('theta-v1', 'q_max'), 4)}; "
                  f"{fmt(lb.bound('theta-v1', 'q_ss'), 4)}" if lb.invariant else
                  "not claimed (a QP row becomes active on F)"),
                 ("tightest QP row on F", f"{ref.tightest_row()[1]} "
                  f"({fmt(100 * ref.tightest_row()[3], 3)}% room)" if ref.rows is not None
                  else "—")]
    b = result.bound
    if b is not None:
        rows += [("σ (derived, λ̄)", b.sigma), ("σ (paper's λ̄²)", b.sigma_paper),
                 ("certified ‖e_s‖ bound [rad]",
                  f"{fmt(finite_or_none(b.tracking_bound), 4)}"
                  + (" (vacuous)" if b.vacuous else ""))]
    return [{"name": a, "value": v if isinstance(v, str) else fmt(v)} for a, v in rows]


def _tightening_rows(result: CertificationResult) -> list[dict]:
    """Per row: bound, φ(Ts), room at Ts and the smallest room over s (the figure's numbers)."""
    t = result.tightening
    if t is None:
        return []
    phi = np.asarray(t.phi, dtype=float)
    bounds = np.asarray(t.bounds, dtype=float)
    Ts = phi.shape[0] - 1
    rows = []
    for k, name in enumerate(t.row_names):
        room = bounds[k] - phi[:, k]
        s_min = int(np.argmin(room))
        rows.append({"row": row_label(name), "unit": _ROW_UNITS.get(name, "rad"),
                     "bound": fmt(bounds[k], 4), "phi_Ts": fmt(phi[Ts, k], 4),
                     "room_Ts": fmt(room[Ts], 4),
                     "room_min": f"{fmt(room[s_min], 4)} (s = {s_min})",
                     "ok": bool(np.all(room > 0))})
    room = room_of(t)
    chi = np.asarray(t.chi, dtype=float)
    s_min = int(np.argmin(room[1:])) + 1 if len(room) > 1 else 0
    rows.append({"row": "input |K_u ζ̂ + ĉ| (s ≥ 1)", "unit": "—", "bound": fmt(t.u_max, 4),
                 "phi_Ts": f"χ = {fmt(chi[Ts], 4)}", "room_Ts": fmt(room[Ts], 4),
                 "room_min": f"{fmt(room[s_min], 4)} (s = {s_min})",
                 "ok": bool(np.all(room[1:] > 0))})
    return rows


def _margin_value(margin: float | None) -> str:
    """A margin as a machine-readable attribute: the shortest round-trip decimal, or empty."""
    if margin is None or not np.isfinite(margin):
        return ""
    return repr(float(margin))


def _check_rows(result: CertificationResult) -> dict[int, dict]:
    """The table row of every check, by ``id(check)``; a check's number is its position."""
    return {id(c): {"number": n, "id": c.id, "status": c.status,
                    "margin": format_margin(c.margin, "—"), "message": c.message, "key": c.key,
                    "margin_value": _margin_value(c.margin)}
            for n, c in enumerate(result.checks, start=1)}


def _checks(result: CertificationResult, rows: dict[int, dict]) -> list[dict]:
    groups = []
    known = [s for s, _ in STAGES]
    extra = [c.stage for c in result.checks if c.stage not in known]
    for stage, title in list(STAGES) + [(s, s) for s in dict.fromkeys(extra)]:
        cs = [c for c in result.checks if c.stage == stage]
        counts = Counter(c.status for c in cs)
        groups.append({
            "stage": stage, "title": title,
            "summary": ", ".join(f"{n} {s}" for s, n in counts.items()) or "not run",
            "checks": [rows[id(c)] for c in cs]})
    return groups


def _banner(result: CertificationResult, rows: dict[int, dict]) -> dict:
    from pamcert.render.grouping import group_warnings

    v = result.verdict
    counts = Counter(c.status for c in result.checks)
    summary = ", ".join(f"{counts[s]} {s}" for s in ("pass", "fail", "inconclusive", "warn",
                                                      "skip") if counts.get(s))
    if v == "certified":
        headline = "every deciding check passed"
    elif v == "not_certified":
        n_fail = counts.get("fail", 0)
        headline = f"{n_fail} check{'s' if n_fail != 1 else ''} failed"
    else:
        n_inc = counts.get("inconclusive", 0)
        headline = "no check failed, but " + (
            f"{n_inc} check{'s' if n_inc != 1 else ''} could not be decided" if n_inc
            else "nothing was decided")
    conditional = [{"label": a.label, "name": a.name, "status": a.status,
                    "title": a.title, "accepted": a.accepted}
                   for a in result.assumptions if a.status in ("given", "neglected")]
    conditional.sort(key=lambda a: a["status"] != "neglected")
    return {
        "verdict": v, "text": result.verdict_text, "headline": headline,
        "verdict_text": result.verdict_text,
        "scope": result.design.certificate.scope,
        "conditional": conditional,
        "summary": summary or "no checks",
        "failing": [rows[id(c)] for c in result.failing()],
        "warnings": [rows[id(c)] for c in result.checks if c.status == "warn"],
        "warning_groups": [{"label": g.label, "count": len(g.checks), "ids": g.ids,
                            "checks": [rows[id(c)] for c in g.checks]}
                           for g in group_warnings(result.checks)],
    }


def _scenario_tables(result: CertificationResult, figs: ReportFigures) -> list[dict]:
    from pamcert.render.html.figures import controller_style

    fig_by_name = dict(figs.scenarios)
    out = []
    for idx, (name, runs) in enumerate(scenario_groups(result), start=1):
        controllers = [controller_style(r.controller, k)[1]
                       for k, r in enumerate(runs)]
        per_run = [dict(_flatten(r.metrics)) for r in runs]
        keys = list(dict.fromkeys(k for m in per_run for k in m))
        rows = [{"metric": k, "label": metric_label(k),
                 "cells": [_leaf_text(m.get(k)) for m in per_run]} for k in keys]
        headline = [r for k in HEADLINE_METRICS for r in rows if r["metric"] == k]
        if not headline:
            headline = rows
        statuses = []
        for r, ctrl in zip(runs, controllers, strict=True):
            qp = r.qp_status
            if qp is not None and not isinstance(qp, str):
                tally: dict[str, int] = {}
                for x in list(qp):
                    if x is not None and str(x):
                        tally[str(x)] = tally.get(str(x), 0) + 1
                if tally:
                    statuses.append(f"{ctrl}: " + ", ".join(f"{k} × {n}"
                                                            for k, n in tally.items()))
        scenario_obj = _scenario_of(result, name)
        out.append({"index": idx, "name": name, "controllers": controllers,
                    "metrics": headline, "all_metrics": rows if headline is not rows else [],
                    "qp_statuses": statuses, "figure": fig_by_name.get(name),
                    "settings": _scenario_settings(scenario_obj)})
    return out


#: Readable name and unit of the run metrics (by key of the JSON ``"metrics"`` object).
METRIC_LABELS: dict[str, str] = {
    "cost_J": "paper's cost J [rad²·s + 0.01·s]",
    "cost_J_tracking": "cost J, tracking part [rad²·s]",
    "cost_J_input": "cost J, input part 0.01∫u² [s]",
    "settle_time_s": "settle time [s]",
    "max_tracking_error": "largest |θ − v0| after the settle time [rad]",
    "rms_tracking_error": "RMS |θ − v0| after the settle time [rad]",
    "final_tracking_error": "|θ − v0| at the end [rad]",
    "max_abs_u": "largest |u| [-]",
    "saturated_steps": "steps with |u| > ū [steps]",
    "max_abs_theta": "largest |θ| [rad]",
    "max_abs_omega": "largest |θ'| [rad/s]",
    "max_abs_w_d": "largest |w_d| [rad/s²]",
    "steps_simulated": "steps simulated [steps]",
    "max_abs_dd": "largest |Δd| [rad/s³]",
    "max_abs_q": "largest |q| [rad/s]",
    "set_first_entry_time": "first entry into {‖ζ‖²_Q ≤ σ} [s]",
    "time_in_set": "time in {‖ζ‖²_Q ≤ σ} [s]",
    "time_in_set_after_entry_fraction": "share of time in the set after entry [-]",
    "max_tracking_norm_after_entry": "largest ‖e_s‖ after entry [rad]",
    "max_zeta_norm_Q": "largest ‖ζ‖²_Q [-]",
    "wall_time_s": "wall time [s]",
    "steps_per_second": "steps per second [1/s]",
    "constraints.violation_steps": "steps violating a constraint [steps]",
    "constraints.worst_relative_excess": "worst |x|/bound − 1 [-]",
    "constraints.worst_row": "tightest constraint row",
    "constraints.worst_step": "step of the tightest row [step]",
    "constraints.first_violation_step": "first violating step [step]",
    "constraints.first_violation_time": "first violation [s]",
    "qp.not_solved_steps": "QP steps not solved [steps]",
    "qp.solve_time_mean_s": "QP solve time, mean [s]",
    "qp.solve_time_max_s": "QP solve time, max [s]",
    "lyapunov.worst_slack": "worst Lyapunov slack [-] (≤ 0 holds)",
    "lyapunov.violations": "Lyapunov violations [steps]",
}

_SIGNAL_UNITS = {"u": "", "l1": " rad/s", "l2": " rad/s²", "l3": " rad/s³"}


def metric_label(key: str) -> str:
    """Readable name with unit of a run metric key (``"qp.solve_time_mean_s"`` → "QP solve
    time, mean [s]"); smoothness keys are spelled out; unknown keys are shown as they are."""
    if key in METRIC_LABELS:
        return METRIC_LABELS[key]
    parts = key.split(".")
    if parts[0] == "smoothness" and len(parts) == 3:
        sig, what = parts[1], parts[2]
        unit = _SIGNAL_UNITS.get(sig, "")
        names = {"tv_per_s": f"total variation of {sig} [{unit.strip() or '-'}/s]",
                 "tv_per_s_after_settle": f"total variation of {sig} after settle "
                                          f"[{unit.strip() or '-'}/s]",
                 "alternation_share": f"share of reversing large steps of {sig} [-]",
                 "max_step_after_settle": f"largest |Δ{sig}| after settle "
                                          f"[{unit.strip() or '-'}]",
                 "scale": f"scale of {sig} for 'large' [{unit.strip() or '-'}]",
                 "fraction": "a large step is this fraction of the scale [-]"}
        return names.get(what, key)
    if key.endswith("_s"):
        return f"{key[:-2].replace('_', ' ')} [s]"
    return key


#: Metrics shown first in a scenario's table (the rest are in a collapsed table).
HEADLINE_METRICS = (
    "cost_J", "J", "max_tracking_error", "rms_tracking_error", "final_tracking_error",
    "max_abs_u", "saturated_steps", "constraints.violation_steps", "constraints.worst_row",
    "constraints.worst_relative_excess", "constraints.first_violation_time", "max_abs_w_d",
    "max_abs_q", "max_abs_dd", "set_first_entry_time", "max_tracking_norm_after_entry",
    "qp.not_solved_steps", "qp.solve_time_mean_s", "qp.solve_time_max_s",
    "lyapunov.worst_slack", "lyapunov.violations",
    "smoothness.u.tv_per_s_after_settle", "smoothness.u.alternation_share",
    "smoothness.u.max_step_after_settle",
)


def _scenario_of(result: CertificationResult, name: str) -> Any:
    simulated = () if result.simulation is None else result.simulation.scenarios
    for s in (*simulated, *result.design.scenarios):
        if s.name == name:
            return s
    return None


def _scenario_settings(s: Any) -> list[dict]:
    if s is None:
        return []
    if hasattr(s, "to_dict"):
        s = s.to_dict()
    elif hasattr(s, "__dataclass_fields__"):
        from dataclasses import asdict

        try:
            s = asdict(s)
        except TypeError:
            return []
    if not isinstance(s, Mapping):
        return []
    return [{"key": k, "value": _leaf_text(v) if not isinstance(v, str) else v}
            for k, v in _flatten(s) if k != "name"][:40]


def _monte_carlo(result: CertificationResult) -> dict | None:
    """Monte Carlo summary: settings, worst case per metric (with seed), per-check counts."""
    mc = None if result.simulation is None else result.simulation.monte_carlo
    if mc is None:
        return None
    if hasattr(mc, "to_dict") and not isinstance(mc, Mapping):
        mc = mc.to_dict()
    if not isinstance(mc, Mapping):
        return {"settings": [{"key": "summary", "value": str(mc)}], "worst": [], "checks": [],
                "runs": [], "other": [], "truncated": 0}
    structured = {"worst", "checks", "per_run", "settings"}
    settings = [{"key": k, "value": _leaf_text(v) if not isinstance(v, str) else v}
                for k, v in _flatten(mc.get("settings") or {
                    k: v for k, v in mc.items() if k not in structured})]
    worst = []
    for metric, w in (mc.get("worst") or {}).items():
        if isinstance(w, Mapping):
            worst.append({"metric": metric, "value": fmt(w.get("value"), 4),
                          "run": fmt(w.get("run")), "seed": fmt(w.get("seed")),
                          "perturbation": _perturbation_text(w.get("perturbation"))})
        else:
            worst.append({"metric": metric, "value": _leaf_text(w), "run": "—", "seed": "—",
                          "perturbation": "—"})
    checks = []
    for kind, c in (mc.get("checks") or {}).items():
        if isinstance(c, Mapping):
            counts = c.get("status_counts") or {}
            checks.append({"kind": kind,
                           "counts": ", ".join(f"{k} {v}" for k, v in counts.items()) or "—",
                           "margin": fmt(c.get("worst_margin"), 4),
                           "seed": fmt(c.get("worst_seed"))})
    per_run = list(mc.get("per_run") or [])
    runs = []
    for r in per_run[:MC_RUN_ROWS]:
        if not isinstance(r, Mapping):
            continue
        st = r.get("statuses") or {}
        runs.append({"run": fmt(r.get("run")), "seed": fmt(r.get("seed")),
                     "perturbation": _perturbation_text(r.get("perturbation")),
                     "failed": ", ".join(k for k, v in st.items() if v == "fail") or "none",
                     "cost": fmt(r.get("cost_J"), 4),
                     "error": fmt(r.get("max_tracking_error"), 4)})
    known = structured | {"runs", "seed", "scenario"}
    other = [{"key": k, "value": _leaf_text(v)} for k, v in _flatten(
        {k: v for k, v in mc.items() if k not in known})]
    return {"settings": settings, "worst": worst, "checks": checks, "runs": runs,
            "other": other, "truncated": max(0, len(per_run) - MC_RUN_ROWS)}


MC_RUN_ROWS = 50


def _perturbation_text(p: Any) -> str:
    if not isinstance(p, Mapping):
        return "—" if p is None else _leaf_text(p)
    from pamcert.simulation.montecarlo import perturbation_text

    return perturbation_text(p) or "—"


def _assumptions(result: CertificationResult) -> tuple[list[str], list[str]]:
    """(assumptions the certificate rests on, things it does not prove)."""
    d = result.design
    c = d.constraints
    assumed: list[str] = []
    unproven: list[str] = []
    assumed.append(
        "The certificate is about the discrete design model (3) (forward Euler, period "
        f"T = {d.T:g} s) with the nonlinearity w_d treated as a bounded disturbance; the "
        "continuous nonlinear plant is only simulated.")
    assumed.append(
        f"|w_d| ≤ w̄d = {result.model.w_max:.6g} rad/s² "
        + ("(from the design file; the model's own bound is "
           f"{result.model.coefficients.w_max_model:.6g})" if c.w_max is not None
           else "(derived from |θ| ≤ s̄1 and |u| ≤ ū)")
        + "; it holds only while the state and input constraints hold.")
    t = result.tightening
    if t is not None:
        for a in t.assumptions:
            if a not in assumed:
                assumed.append(a)
    elif c.dw_max is None:
        assumed.append("Δd neglected, as in the paper (constraints.dw_max not given).")
    if c.dw_max is None:
        unproven.append("The disturbance rate Δd is neglected (as in the paper, deviation D2):"
                        " the certificate says nothing about its effect; set "
                        "constraints.dw_max to include it.")
    assumed.append("Recursive feasibility (Lemma 1) starts from a feasible first MPC problem; "
                   "whether a given initial state is feasible is not part of the certificate.")
    b = result.bound
    if b is None:
        unproven.append("No ultimate bound was computed (there is no Lyapunov matrix P).")
    else:
        tb = finite_or_none(b.tracking_bound)
        if tb is None:
            unproven.append("The ultimate bound σ is not finite: nothing is proven about the "
                            "tracking error.")
        elif b.vacuous:
            orders = math.log10(tb / c.s1_max) if c.s1_max > 0 else math.inf
            unproven.append(
                f"The certified tracking bound ‖e_s‖ ≤ {tb:.3g} rad is vacuous: it exceeds "
                f"s̄1 = {c.s1_max:.3g} rad by {orders:.1f} orders of magnitude. It proves "
                "boundedness, not tracking performance.")
        unproven.append("Theorem 1 gives J*(i+1) − J*(i) ≤ −‖ζ‖²_Q − ‖h*‖²_R + σ: J* "
                        "decreases outside {‖ζ‖²_Q ≤ σ}; it does not prove that ζ stays in "
                        "that set once it has entered it.")
    if result.lmi is not None and not result.lmi.exact_verified:
        unproven.append("The LMI was not verified in exact arithmetic: Theorem 1's terminal-"
                        "cost condition is not proven.")
    if d.mpc.formulation == "paper":
        unproven.append("Formulation “paper”: the paper's terminal set is used; its "
                        "invariance is asserted in the paper, not proven, and its input room "
                        "is a loosening (deviation D4).")
    term = result.terminal
    if term is not None and term.sound.status != "converged":
        unproven.append(f"The sound terminal set did not converge (status "
                        f"“{term.sound.status}”): recursive feasibility is not proven.")
    if result.simulation is None:
        unproven.append("No closed-loop simulation was run: the certificate's assumptions "
                        "(|w_d| ≤ w̄d, |q| ≤ q̄, initial feasibility) were not cross-checked.")
    else:
        unproven.append("Simulated scenarios and Monte Carlo runs are samples, not proofs: "
                        "they can refute the certificate's assumptions, never establish them.")
    for w in d.warnings:
        unproven.append(f"Design-file warning: {w}")
    return assumed, unproven


def _provenance(result: CertificationResult, git_commit: str | None) -> list[dict]:
    prov = dict(result.provenance)
    d = result.design
    rows: list[tuple[str, Any]] = [
        ("pamcert", prov.get("pamcert")),
        ("Python", prov.get("python")),
    ]
    deps = prov.get("dependencies") or {}
    rows += [(k, "not installed" if v is None else v) for k, v in deps.items()]
    rows += [
        ("command line", prov.get("command")),
        ("time stamp", prov.get("timestamp")),
        ("design file", d.source.path),
        ("design sha256", d.source.sha256 or None),
        ("design git commit", git_commit or "not in a git repository (or not given)"),
    ]
    if result.lmi is not None:
        rows.append(("LMI: P from", result.lmi.method))
        rows.append(("LMI: SDP solver status", result.lmi.solver_status))
        rows.append(("LMI: exact verification", "proved" if result.lmi.exact_verified
                     else "not proved"))
    if result.terminal is not None:
        rows.append(("terminal set: status", f"{result.terminal.sound.status}, "
                     f"{result.terminal.sound.iterations} iterations"))
    timings = result.timings
    if timings:
        rows.append(("stage times", ", ".join(f"{k} {v:.3g} s" for k, v in timings.items())))
    known = {"pamcert", "python", "dependencies", "command", "timestamp"}
    for k, v in prov.items():
        if k not in known:
            rows.append((str(k), v))
    return [{"name": a, "value": "—" if v is None else str(v)} for a, v in rows]


def _number_text(x: float | None, unit: str) -> str:
    if x is None:
        return "—"
    if unit == "rad":
        return f"{x:.6g} rad ({math.degrees(x):.4g}°)"
    return f"{x:.6g} {unit}".strip()


def _ledger(result: CertificationResult) -> list[dict]:
    """The assumption table (docs/derivation.md §11): one row per assumption A1–A6."""
    out = []
    for a in result.assumptions:
        obs = a.observed
        out.append({
            "label": a.label, "name": a.name, "check": a.check_id, "title": a.title,
            "status": a.status.replace("_", " "), "status_class": a.status,
            "accepted": a.accepted,
            "value": _number_text(a.value, a.unit), "derived": _number_text(a.derived, a.unit),
            "observed": "not simulated" if result.simulation is None else (
                "—" if obs is None else f"{_number_text(obs.value, a.unit)} ({obs.where()})"),
            "used_by": a.used_by, "note": a.note})
    return out


def _falsification(section: Mapping[str, Any] | None) -> dict | None:
    """The falsification section (``pamcert report --falsify N``) as the template shows it.

    ``section`` is plain data from the command line: ``settings`` and ``envelope`` ({key:
    value}), ``targets`` ([{"target", "margin", "where", "file"}]), ``counterexamples``
    ([{"name", "target", "margin", "describe", "file"}]) and ``convergence`` ([(search label,
    lowest margin after each evaluation)]).
    """
    if section is None:
        return None
    from pamcert.render.html import figures as F

    targets = []
    for t in section.get("targets", ()):
        m = t.get("margin")
        finite = m is not None and math.isfinite(m)
        status = ("refuted" if t.get("file") else "never decided" if m is None
                  else "not refuted")
        targets.append({"target": t["target"], "status": status,
                        "margin": fmt(m, 4) if finite else ("—" if m is None else "no margin"),
                        "where": t.get("where") or "—", "file": t.get("file") or ""})
    svg = F.falsification_figure(list(section.get("convergence", ())),
                                 label="lowest margin over falsification evaluations")
    return {
        "settings": [{"key": k, "value": _leaf_text(v) if not isinstance(v, str) else v}
                     for k, v in (section.get("settings") or {}).items()],
        "envelope": [{"key": k, "value": _leaf_text(v) if not isinstance(v, str) else v}
                     for k, v in (section.get("envelope") or {}).items()],
        "targets": targets,
        "counterexamples": [{"name": c["name"], "target": c["target"],
                             "margin": fmt(c.get("margin"), 4),
                             "describe": c.get("describe") or "—", "file": c.get("file") or ""}
                            for c in section.get("counterexamples", ())],
        "figure": svg,
    }


def build_context(result: CertificationResult, figures: ReportFigures, *,
                  design_text: str | None = None, git_commit: str | None = None,
                  falsification: Mapping[str, Any] | None = None) -> dict:
    """Everything the template shows, as plain strings, numbers, lists and dicts.

    Strings from the design file stay plain strings here: the template escapes them.
    """
    d = result.design
    params, others = _parameters(result)
    rows = _check_rows(result)
    assumed, unproven = _assumptions(result)
    sim = result.simulation
    return {
        "title": f"pamcert report: {d.name}",
        "design": {"name": d.name, "description": d.description, "path": d.source.path,
                   "sha256": d.source.sha256 or "—", "git_commit": git_commit,
                   "warnings": list(d.warnings), "formulation": d.mpc.formulation},
        "banner": _banner(result, rows),
        "parameters": params,
        "other_keys": others,
        "derived": _derived(result),
        "key_numbers": _key_numbers(result),
        "tightening_rows": _tightening_rows(result),
        "local_bound_rows": _local_bound_rows(result),
        "local_bound_note": _local_bound_note(result),
        "check_groups": _checks(result, rows),
        "n_checks": len(result.checks),
        "n_figures": sum(1 for f in figures.all() if f.svg is not None),
        "figures": list(figures.certificate),
        "cost_figure": figures.costs,
        "simulation_run": sim is not None,
        "simulation_reason": _simulation_reason(result),
        "scenarios": _scenario_tables(result, figures),
        "simulation_notes": [] if sim is None else [str(n) for n in sim.notes],
        "qp_stats": [] if sim is None else [
            {"key": k, "value": _leaf_text(v) if not isinstance(v, str) else v}
            for k, v in _flatten(sim.qp_stats)],
        "monte_carlo": _monte_carlo(result),
        "falsification": _falsification(falsification),
        "paper_vs_derivation": [p.to_dict() for p in result.paper_vs_derivation],
        "assumptions": assumed,
        "ledger": _ledger(result),
        "not_proven": unproven,
        "provenance": _provenance(result, git_commit),
        "design_text": design_text,
        "generated": result.provenance.get("timestamp"),
        "command": result.provenance.get("command"),
        "pamcert_version": result.provenance.get("pamcert") or __version__,
    }


def _simulation_reason(result: CertificationResult) -> str:
    if result.simulation is not None:
        return ""
    for c in result.checks:
        if c.id == "sim.all" and c.status == "skip":
            return c.message
    if not result.design.scenarios:
        return "the design file has no [[scenario]] tables"
    return "simulation not requested (pamcert check --no-sim)"


@functools.lru_cache(maxsize=1)
def environment() -> Any:
    """The jinja2 environment over ``pamcert/templates`` (autoescape on, strict undefined)."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )
    env.filters["svg"] = _svg_markup
    return env


def _svg_markup(svg: str | None) -> Any:
    """Mark an SVG produced by :mod:`pamcert.render.html.figures` safe for inlining (only those)."""
    from markupsafe import Markup

    if svg is None:
        return ""
    if not svg.startswith("<svg") or "<script" in svg.lower() or "<foreignobject" in \
            svg.lower():
        raise ValueError("refusing to inline an SVG that pamcert.render.html.figures did "
                         "not produce")
    return Markup(svg)


def render_html(result: CertificationResult, *, design_text: str | None = None,
                git_commit: str | None = None,
                falsification: Mapping[str, Any] | None = None) -> str:
    """The complete, self-contained HTML report of one result.

    Parameters
    ----------
    result : CertificationResult
    design_text : str, optional
        The design file's text, shown (escaped) in the report for the record.
    git_commit : str, optional
        Commit of the design file when it is in a git repository.
    falsification : mapping, optional
        A falsification's summary (``pamcert report --falsify N``, plain data: see
        :func:`_falsification`): adds the report's falsification section.

    Returns
    -------
    str
        One HTML document: inline CSS and SVG, no script, nothing fetched.
    """
    figures = report_figures(result)
    ctx = build_context(result, figures, design_text=design_text, git_commit=git_commit,
                        falsification=falsification)
    return environment().get_template(TEMPLATE_NAME).render(**ctx)


def read_report_metadata(html_text: str) -> dict[str, str]:
    """The machine-readable facts of a written report: verdict, design sha256, check count.

    They are ``<meta name="pamcert-…">`` elements of the page head, so that a test can compare
    a committed report with a fresh run without parsing the page.

    Examples
    --------
    >>> read_report_metadata('<meta name="pamcert-verdict" content="certified">')
    {'verdict': 'certified'}
    """
    from html.parser import HTMLParser

    found: dict[str, str] = {}

    class _Meta(HTMLParser):
        def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
            a = dict(attrs)
            name = a.get("name") or ""
            if tag == "meta" and name.startswith("pamcert-") and a.get("content") is not None:
                found.setdefault(name.removeprefix("pamcert-"), a["content"] or "")

    parser = _Meta(convert_charrefs=True)
    parser.feed(html_text)
    parser.close()
    return found


def figure_count(result: CertificationResult) -> int:
    """Number of figures with an inline SVG the report of ``result`` contains (a scenario's
    figure holds two drawings: the full run and its steady-state window)."""
    return sum(1 for f in report_figures(result).all() if f.svg is not None)


