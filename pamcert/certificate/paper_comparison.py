"""The "paper vs. derivation" comparison: every deviation from the paper that affects a design.

The deviations are listed in docs/derivation.md ("Deviations from the paper").

pamcert certifies with the derivation and shows the paper's printed number beside it.
"""

from __future__ import annotations

from dataclasses import dataclass

from pamcert.design.types import Design
from pamcert.formatting import format_number
from pamcert.model import Model, consistency_error, lifted_coefficients, lifted_model

__all__ = [
    "PaperComparison",
    "paper_vs_derivation",
]


@dataclass(frozen=True)
class PaperComparison:
    """One line of the "paper vs. derivation" table: a printed formula or number and ours."""

    item: str
    paper: str
    derived: str
    note: str

    def to_dict(self) -> dict:
        return {"item": self.item, "paper": self.paper, "derived": self.derived,
                "note": self.note}


def _num(x: float | None) -> str:
    return format_number(x, 6, missing="unbounded")


def paper_vs_derivation(design: Design, model: Model, *, lmi=None, tightening_sound=None,
                        tightening_paper=None, terminal=None,
                        bound=None) -> list[PaperComparison]:
    """The comparison lines for this design (deviations D1–D6 of docs/derivation.md and §1's w̄d)."""
    T, b1, beta = design.T, model.coefficients.b1, design.gains.beta
    m = lifted_coefficients(T, b1, beta)
    err_paper = consistency_error(lifted_model(T, b1, beta, paper_printed_B=True), T, b1, beta)
    err_ours = consistency_error(model.lifted, T, b1, beta)
    out = [PaperComparison(
        "B~eps row 2 (deviation D1)",
        f"[m24 0 0]: lifted model off by {err_paper:.2e} (relative)",
        f"[m24 m26 0] = [{m['m24']:g}, {m['m26']:g}, 0]: off by {err_ours:.1e}",
        "the paper's own eq. (22) for eps2 contains m26 l2(i)")]
    dd = design.constraints.dw_max
    out.append(PaperComparison(
        "disturbance rate Delta d (deviation D2)",
        "F_e J(i) dropped from the zeta model (26)",
        f"bounded by dw_max = {dd:g} rad/s^3, enters the tightening" if dd is not None
        else "neglected, as in the paper; reported as an assumption and measured in simulation",
        "J(i) = [T^3 Dd(i-2), T^2 Dd(i-1), T Dd(i), 0, 0, 0]"))
    c = model.coefficients
    out.append(PaperComparison(
        "disturbance bound w_d_max (section 1)",
        f"{design.constraints.w_max:g} rad/s^2 (design file)" if design.constraints.w_max
        is not None else "not given",
        f"{c.w_max_model:.6g} rad/s^2 from kw s1_max^2 u_max + (g/l) sin s1_max",
        f"certificate uses {model.w_max:.6g}"))
    if tightening_sound is not None and tightening_paper is not None:
        Ts = design.mpc.horizon
        out.append(PaperComparison(
            "state rows of the tightened set (deviation D3)",
            f"{2 * len(tightening_paper.row_names)} one-sided rows (no delayed eps1 copies)",
            f"{2 * len(tightening_sound.row_names)} one-sided rows incl. |eps1(i-k)| <= h_eps1,"
            f" k = 1..3",
            "without the delayed rows Theta(s) and sigma are unbounded"))
        out.append(PaperComparison(
            f"input room at s = Ts = {Ts} (deviation D4)",
            "u_max + (w_max + h_eps3) - chi = "
            f"{_num(float(tightening_paper.input_room_paper[Ts]))}",
            "u_max - (w_max + h_eps3)/b0 - chi = "
            f"{_num(float(tightening_sound.input_room[Ts]))}",
            f"|s_hat3|/b0 <= (w_max + h_eps3)/b0 = "
            f"{(model.w_max + float(design.constraints.eps_max[2])) / c.b0:.6g} must be "
            f"subtracted, not added"))
    if terminal is not None:
        p, s = terminal.paper, terminal.sound
        out.append(PaperComparison(
            "terminal set (deviation D5)",
            "tightened box at Ts: " + ("invariant" if p.invariant else
                                       f"NOT invariant (row {p.worst_row}, slack "
                                       f"{p.worst_slack:.3g})"),
            f"maximal robust positively invariant subset: {s.status} after {s.iterations} "
            f"iterations, {len(s.g)} rows",
            "Lemma 1 asserts invariance of the paper's set without proof; pamcert also "
            "requires l(Ts-2) = l(Ts-1) = 0"))
    if bound is not None:
        out.append(PaperComparison(
            "ultimate bound sigma (deviation D6)",
            f"with lambda_max(P)^2, lambda_max(Q)^2: {_num(bound.sigma_paper)}",
            f"with lambda_max(P), lambda_max(Q): {_num(bound.sigma)}",
            f"tracking bound ||e_s|| <= {_num(bound.tracking_bound)} rad"))
    if lmi is not None:
        out.append(PaperComparison(
            "LMI strictness (section 5)",
            "A'PA - P + Q < 0 with P from a solver",
            f"P = {lmi.method} solution with (1 + {lmi.delta:g}) Q, verified exactly: "
            f"{'yes' if lmi.exact_verified else 'no'}",
            "a P solved with Q exactly never certifies the strict inequality"))
    return out
