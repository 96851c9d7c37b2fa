"""Terminal sets of Prob 1 and recursive feasibility (docs/derivation.md §7, Lemma 1, deviation D5).

Shifting the optimal sequence of time i and appending h = 0 gives the candidate at i+1 with

    ζ̃(Ts, i+1) = A ζ̂*(Ts, i) + A^{Ts} E w(i),     |w_m| ≤ w̄_m

(E = D_ζ, w = q without Δd; with ``constraints.dw_max`` the Δd columns of
:func:`pamcert.certificate.tightening.disturbance_generator`), once the MPC imposes
l̂(Ts−2) = l̂(Ts−1) = 0 so that the delayed-l term C_ζ[l̂(Ts−1); l̂(Ts−2)] vanishes
(deviation D5). Recursive feasibility
therefore needs a terminal set X_T that is robustly positively invariant (RPI) under that map
and contained in the tightened constraints at Ts. Two sets are examined:

- the paper's X_T (:class:`PaperTerminal`): its tightened state rows at Ts and its input rows
  at Ts (the "H" set), whose invariance the proof of (35) asserts but does not show;
- the sound one (:class:`SoundTerminal`): the maximal RPI subset of the sound tightened set at
  Ts, computed by the Kolmanovsky–Gilbert iteration.

The terminal *cost* condition is the LMI A_ζᵀ P A_ζ − P + Q ≺ 0 (checks ``lmi.*``); it is not
repeated here.

All LP upper bounds that declare a row redundant or invariant are verified from the LP dual
(weak duality with the residual bounded on a box that contains the set), so a pass never rests
on the solver's status alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcert.certificate.sets.kg import kolmanovsky_gilbert
from pamcert.certificate.sets.lp import Backend, highs_backend
from pamcert.certificate.tightening import Tightening, tighten
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.errors import SolverError
from pamcert.jsonutil import finite_or_none
from pamcert.model import Model
from pamcert.progress import StageProgress

__all__ = [
    "PaperTerminal",
    "SoundTerminal",
    "TerminalSets",
    "chebyshev_radius",
    "paper_terminal",
    "sound_terminal",
    "terminal_sets",
    "zero_l_requirement",
]

@dataclass(frozen=True)
class PaperTerminal:
    """Invariance test of the paper's terminal set X_T (docs/derivation.md §7).

    X_T = {ζ : |g_kᵀ ζ| ≤ bound_k − φ_k(Ts), k ∈ PAPER_ROWS} ∩ {ζ : |K_u ζ| ≤ ū + (w̄d + hε3)
    − χ(Ts)}, the paper's 10 state rows and its (literal, deviation D4) input rows at Ts, is
    returned as the one-sided rows ``G ζ ≤ g`` (12 rows; names in ``row_names``).

    The test is, for every row (g_k, c_k) of X_T: max_{ζ ∈ X'} g_kᵀ A ζ + Σ_m w̄_m
    |g_kᵀ A^{Ts} E_m| ≤ c_k, where X' = X_T ∩ {|ε1(i−j)| ≤ hε1 − φ(Ts), j = 1..3}. The delayed
    copies, which the paper leaves unconstrained, are bounded here (they are past values of a
    constrained signal): without them the LP is unbounded for every ε row. Since X' ⊂ X_T, a
    row that fails here also fails for the literal X_T.

    Attributes
    ----------
    invariant : bool
        Every row holds (verified upper bound ≤ c_k).
    worst_row : str
        Row with the smallest relative slack (slack / c_k).
    worst_slack : float
        Its slack c_k − max(…) in the row's units (negative: not invariant).
    worst_relative_slack : float
    slacks : ndarray, shape (nrows/2,)
        Slack per symmetric row pair (the set is symmetric, so ±g_k have the same slack).
    pair_names : tuple of str
    witness : ndarray (8,) or None
        For a failing worst row: a point ζ ∈ X' with A ζ + A^{Ts} E w outside the row for an
        admissible w (a checkable counterexample).
    G, g : ndarray
        X_T as one-sided rows G ζ ≤ g.
    row_names : tuple of str
        Names of the rows of G.
    """

    invariant: bool
    worst_row: str
    worst_slack: float
    G: np.ndarray
    g: np.ndarray
    worst_relative_slack: float
    slacks: np.ndarray
    pair_names: tuple[str, ...]
    witness: np.ndarray | None
    row_names: tuple[str, ...]

    def to_dict(self) -> dict:
        return {
            "invariant": bool(self.invariant),
            "worst_row": self.worst_row,
            "worst_slack": finite_or_none(self.worst_slack),
            "worst_relative_slack": finite_or_none(self.worst_relative_slack),
            "rows": list(self.pair_names),
            "slacks": [finite_or_none(x) for x in self.slacks],
            "delayed_rows_assumed": True,
            "witness": None if self.witness is None else self.witness.tolist(),
            "G": self.G.tolist(),
            "g": self.g.tolist(),
            "row_names": list(self.row_names),
        }


@dataclass(frozen=True)
class SoundTerminal:
    """The maximal RPI subset O_∞ of the sound tightened set at Ts (deviation D5).

    The constraint set is X = {ζ : |g_kᵀ ζ| ≤ bound_k − φ_k(Ts), k ∈ SOUND_ROWS} ∩
    {ζ : |K_u ζ| ≤ ū − (w̄d + hε3)/b0 − χ(Ts)} (the 8 sound state rows and the sound input room
    at Ts; the input pair is needed because the shifted candidate applies ĉ = 0 at step Ts−1 of
    the next problem). O_∞ is the maximal subset of X with Aζ + A^{Ts} E w ∈ O_∞ for every
    ζ ∈ O_∞ and every |w_m| ≤ w̄_m. It is symmetric, so it is non-empty iff it contains 0.

    Attributes
    ----------
    status : {"converged", "empty", "cap", "not_schur"}
        converged: the rows of iteration ``iterations`` were all redundant, ``G ζ ≤ g`` is O_∞.
        empty: at iteration ``iterations`` a row has negative right-hand side (O_∞ = ∅).
        cap: ``max_iterations`` reached; ``G ζ ≤ g`` is then an outer approximation of O_∞
        and is not invariant (must not be used as a terminal set).
        not_schur: ρ(A_ζ) ≥ 1, the iteration is not run (for ρ > 1 no bounded RPI set has an
        interior: the nominal map A expands some direction of every such set).
    iterations : int
    G, g : ndarray, shapes (m, 8), (m,)
        One-sided rows, in ± pairs (empty arrays when status is "empty" or "not_schur"). The
        rows of X come first, unscaled; the rows added by the iteration have unit norm.
    chebyshev_radius : float or None
        Radius of the largest ball in the set (LP; for a symmetric set centred at 0).
    origin_inradius : float or None
        min_i g_i / ‖G_i‖, the radius of the largest ball centred at 0 (no solver); equals the
        Chebyshev radius for a symmetric set.
    lp_count : int
        LPs solved (one per new ± pair that a box bound could not already prove redundant).
    naive_lp_count : int
        LPs of a naive implementation: every one-sided row of the set, every iteration.
    empty_row : str or None
        The row that emptied the set (e.g. "eps3 A^57").
    row_names : tuple of str
        Names of the rows of G ("+r2 A^3": the row +e_r2ᵀ A^3 ζ ≤ …).
    base_inradius : float
        Inradius of X at 0 (normalises the check margin).
    binding_row : str or None
        The row that sets ``origin_inradius`` (e.g. "+eps3 A^1").
    """

    status: str
    iterations: int
    G: np.ndarray
    g: np.ndarray
    chebyshev_radius: float | None
    lp_count: int
    naive_lp_count: int
    empty_row: str | None
    row_names: tuple[str, ...] = ()
    origin_inradius: float | None = None
    base_inradius: float = 0.0
    max_iterations: int = 0
    empty_rhs: float | None = None
    binding_row: str | None = None

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "iterations": int(self.iterations),
            "rows": int(self.G.shape[0]),
            "G": self.G.tolist(),
            "g": self.g.tolist(),
            "row_names": list(self.row_names),
            "chebyshev_radius": finite_or_none(self.chebyshev_radius),
            "origin_inradius": finite_or_none(self.origin_inradius),
            "lp_count": int(self.lp_count),
            "naive_lp_count": int(self.naive_lp_count),
            "empty_row": self.empty_row,
            "max_iterations": int(self.max_iterations),
            "binding_row": self.binding_row,
        }


@dataclass(frozen=True)
class TerminalSets:
    """Both terminal sets: the paper's box set and the sound maximal RPI set."""

    paper: PaperTerminal
    sound: SoundTerminal

    def to_dict(self) -> dict:
        return {"paper": self.paper.to_dict(), "sound": self.sound.to_dict()}


def _symmetric(rows: np.ndarray, rhs: np.ndarray, names: list[str]
               ) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    G = np.vstack([rows, -rows]) if len(rows) else np.zeros((0, 8))
    g = np.concatenate([rhs, rhs])
    return G, g, tuple(f"+{n}" for n in names) + tuple(f"-{n}" for n in names)


def _inradius(G: np.ndarray, g: np.ndarray) -> float:
    return float(np.min(g / np.linalg.norm(G, axis=1)))


def chebyshev_radius(G: np.ndarray, g: np.ndarray) -> float:
    """Largest r with a ball of radius r inside {G ζ ≤ g} (LP: max t, G ζ + t‖G_i‖ ≤ g)."""
    from scipy.optimize import linprog

    n = G.shape[1]
    norms = np.linalg.norm(G, axis=1)
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    res = linprog(cost, A_ub=np.column_stack([G, norms]), b_ub=g,
                  bounds=[(None, None)] * n + [(0, None)], method="highs")
    if res.status == 2:
        return 0.0
    if res.status != 0:
        raise SolverError(f"HiGHS Chebyshev LP failed: {res.message}")
    return float(res.x[-1])


def _base_set(t: Tightening) -> tuple[np.ndarray, np.ndarray, list[str]]:
    Ts = t.horizon
    rows = np.vstack([t.G, t.K_u])
    rhs = np.concatenate([t.state_bounds(Ts), [t.room(Ts)]])
    return rows, rhs, [*t.row_names, "u"]


def sound_terminal(A: np.ndarray, t: Tightening, *, max_iterations: int = 500,
                   progress: StageProgress | None = None,
                   backend: Backend | None = None) -> SoundTerminal:
    """Kolmanovsky–Gilbert iteration for O_∞ of the sound tightened set (docs/derivation.md §7).

    O_0 = X, O_j = O_{j−1} ∩ {ζ : |g_kᵀ A^j ζ| ≤ c_k − Σ_{t<j} Σ_m w̄_m |g_kᵀ A^t A^{Ts} E_m|}
    for every row (g_k, c_k) of X. Only the new rows of iteration j are tested, against
    O_{j−1}; a new ± pair is redundant when a box bound (X lies in the box of the 8 state rows)
    or a dual-verified LP bound shows max g_kᵀ A^j ζ ≤ its right-hand side (an LP that fails
    keeps its row, which is always safe). When every new row
    is redundant, O_j = O_{j−1} = O_∞ (status "converged", ``iterations = j``). A negative
    right-hand side empties the symmetric set (status "empty"). By symmetry one LP decides a
    ± pair.

    Parameters
    ----------
    A : ndarray (8, 8)
        A_ζ.
    t : Tightening
        The sound tightening (all 8 coordinates boxed).
    max_iterations : int
        Iteration cap (status "cap" when reached).
    progress : callable, optional
        ``progress(iteration, None, "<rows> rows")`` after every iteration (rows: one-sided
        rows so far).
    backend : Backend, optional
        LP back end of :func:`pamcert.certificate.sets.kg.kolmanovsky_gilbert` (default: one
        incremental HiGHS model).
    """
    if t.formulation != "sound":
        raise ValueError("sound_terminal needs the sound tightening (all 8 coordinates boxed)")
    Ts = t.horizon
    base, c, base_names = _base_set(t)
    box = t.state_bounds(Ts)  # |ζ_i| ≤ box_i on X (G = I8)
    E_Ts = np.linalg.matrix_power(A, Ts) @ t.disturbance
    wmax = t.disturbance_max
    base_radius = _inradius(np.vstack([base, -base]), np.concatenate([c, c]))

    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    if rho >= 1:
        return SoundTerminal("not_schur", 0, np.zeros((0, 8)), np.zeros(0), None, 0, 0, None,
                             (), None, base_radius, max_iterations, None)
    if np.any(c < 0):
        k = int(np.argmin(c))
        return SoundTerminal("empty", 0, np.zeros((0, 8)), np.zeros(0), None, 0, 0,
                             base_names[k], (), None, base_radius, max_iterations,
                             float(c[k]))
    kg = kolmanovsky_gilbert(A, base, c, E_Ts, wmax, box, max_iterations=max_iterations,
                             backend=backend, skip_redundant=False, progress=progress)
    if kg.status == "empty":
        k = int(kg.empty_pair)
        row = f"{base_names[k]} A^{kg.iterations}"
        return SoundTerminal("empty", kg.iterations, np.zeros((0, 8)), np.zeros(0), None,
                             kg.lp_count, kg.naive_lp_count, row, (), None, base_radius,
                             max_iterations, kg.empty_rhs)
    rows = [*base, *(v for _, _, v, _ in kg.added)]
    rhs = [*(float(x) for x in c), *(b for _, _, _, b in kg.added)]
    names = [*base_names, *(f"{base_names[k]} A^{j}" for j, k, _, _ in kg.added)]
    G, g, row_names = _symmetric(np.array(rows), np.array(rhs), names)
    k_bind = int(np.argmin(g / np.linalg.norm(G, axis=1)))
    return SoundTerminal(kg.status, kg.iterations, G, g, chebyshev_radius(G, g), kg.lp_count,
                         kg.naive_lp_count, None, row_names, _inradius(G, g), base_radius,
                         max_iterations, binding_row=row_names[k_bind])


def paper_terminal(A: np.ndarray, t_paper: Tightening, t_sound: Tightening, *,
                   backend: Backend | None = None) -> PaperTerminal:
    """LP invariance test of the paper's terminal set (see :class:`PaperTerminal`).

    One LP per symmetric row pair (the set and the disturbance are symmetric, so +g_k and −g_k
    have the same slack): the paper's 10 state rows and 2 input rows need 6 LPs, solved on one
    LP region (``backend``, default one incremental HiGHS model) with verified upper bounds.
    """
    Ts = t_paper.horizon
    pair_rows, pair_rhs, pair_names = _base_set(t_paper)
    G, g, row_names = _symmetric(pair_rows, pair_rhs, pair_names)
    delayed = t_sound.state_bounds(Ts)[5:8]
    D_rows = np.eye(8)[5:8]
    H = np.vstack([G, D_rows, -D_rows])
    h = np.concatenate([g, delayed, delayed])
    box = np.concatenate([t_paper.state_bounds(Ts), delayed])  # X' lies in this box
    E_Ts = np.linalg.matrix_power(A, Ts) @ t_paper.disturbance
    wmax = t_paper.disturbance_max

    slacks = np.empty(len(pair_rows))
    witnesses: list[np.ndarray | None] = []
    if np.any(pair_rhs <= 0) or np.any(delayed <= 0):
        k = int(np.argmin(pair_rhs))
        slacks[:] = np.nan
        return PaperTerminal(False, pair_names[k], float(pair_rhs[k]), G, g,
                             -np.inf, slacks, tuple(pair_names), None, row_names)
    session = (backend or highs_backend)(H, h, box)  # one LP region, one objective per row
    for k, (v, ck) in enumerate(zip(pair_rows, pair_rhs, strict=True)):
        vA = v @ A
        push = float(np.abs(v @ E_Ts) @ wmax)
        res = session.maximize(vA)
        if res.upper == math.inf and res.x is None:  # the solver failed
            slacks[k] = -np.inf  # not verified
            witnesses.append(None)
            continue
        if res.upper + push <= ck:
            slacks[k] = ck - (res.upper + push)
            witnesses.append(None)
            continue
        x = _inside(res.x, H, h)
        slacks[k] = ck - (float(vA @ x) + push)
        witnesses.append(x)
    rel = slacks / pair_rhs
    k = int(np.argmin(rel))
    invariant = bool(np.all(slacks >= 0))
    return PaperTerminal(invariant, pair_names[k], float(slacks[k]), G, g, float(rel[k]),
                         slacks, tuple(pair_names), witnesses[k], row_names)


def _inside(x: np.ndarray | None, H: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Scale an LP point towards 0 (interior) until it satisfies H x ≤ h exactly."""
    if x is None:
        return np.zeros(H.shape[1])
    Hx = H @ x
    over = Hx > h
    if np.any(over):
        x = x * float(np.min(h[over] / Hx[over]))
    return x


def terminal_sets(design: Design, model: Model, tightening_sound: Tightening,
                  tightening_paper: Tightening | None = None, *, max_iterations: int = 500,
                  progress: StageProgress | None = None) -> tuple[TerminalSets, list[Check]]:
    """Terminal stage: the paper's X_T invariance test and the sound O_∞, with their checks.

    Checks
    ------
    ``terminal.paper_invariant``
        Margin: the worst relative slack (slack / right-hand side) over the rows of X_T;
        positive when X_T is invariant. Decides (pass/fail) when ``mpc.formulation = "paper"``,
        informational ("warn") otherwise.
    ``terminal.sound``
        Pass when O_∞ converged and contains 0 with positive inradius; margin = inradius of O_∞
        at 0 / inradius of X at 0 (in (0, 1]). Fail when empty (margin: the negative
        right-hand side relative to the row's bound in X), inconclusive at the iteration cap
        (margin None). Decides when ``mpc.formulation = "sound"``; with "paper" it is still
        computed and reported as "skip" (converged) or "warn".
    """
    if tightening_paper is None:
        tightening_paper, _ = tighten(design, model, formulation="paper")
    A = model.loop.A
    formulation = design.mpc.formulation
    paper = paper_terminal(A, tightening_paper, tightening_sound)
    sound = sound_terminal(A, tightening_sound, max_iterations=max_iterations,
                           progress=progress)
    return TerminalSets(paper, sound), [
        _paper_check(paper, formulation, tightening_paper.horizon),
        _sound_check(sound, formulation, tightening_sound),
    ]


def _paper_check(p: PaperTerminal, formulation: str, Ts: int) -> Check:
    deciding = formulation == "paper"
    what = (f"the paper's terminal set (its state rows and input rows at Ts = {Ts}, delayed "
            f"eps1 copies bounded by h_eps1)")
    if p.invariant:
        status = "pass" if deciding else "warn"
        msg = (f"{what} is positively invariant under zeta+ = A zeta + A^Ts D q: worst slack "
               f"{p.worst_slack:.4g} ({100 * p.worst_relative_slack:.3g} %) on row "
               f"{p.worst_row}")
    elif not math.isfinite(p.worst_relative_slack):
        # the row's own bound is not positive: the tightened set is empty at Ts, and the
        # relative slack has no meaning; the margin is the (negative) absolute slack
        status = "fail" if deciding else "warn"
        msg = (f"{what} is empty: row {p.worst_row} has a bound <= 0 at Ts (see "
               f"sets.state_nonempty / sets.input_nonempty) and misses it by "
               f"{-p.worst_slack:.4g}")
    else:
        status = "fail" if deciding else "warn"
        msg = (f"{what} is not positively invariant under zeta+ = A zeta + A^Ts D q: row "
               f"{p.worst_row} exceeds its bound by {-p.worst_slack:.4g} "
               f"({-100 * p.worst_relative_slack:.3g} % of it)")
        msg += ("; use mpc.formulation = \"sound\" (maximal RPI terminal set, deviation D5)"
                if deciding else "")
    if not deciding:
        msg += "; informational: the sound formulation uses terminal.sound"
    margin = (p.worst_relative_slack if math.isfinite(p.worst_relative_slack)
              else p.worst_slack)
    return Check("terminal.paper_invariant", status, margin, msg, key="mpc.formulation")


def zero_l_requirement(Ts: int) -> str:
    """What deviation D5 asks of the MPC at horizon Ts, in words (for the check messages).

    The shifted candidate of Lemma 1 reaches ζ̃(Ts, i+1) = A ζ̂*(Ts, i) + A^Ts D q(i)
    + C_ζ [l̂*(Ts−1, i); l̂*(Ts−2, i)]; for Ts = 1 the second entry is l(i−1), the l applied at
    the previous step, which no decision of step i can set.
    """
    if Ts >= 3:
        return (f"the MPC fixes l(s) = 0 for s = Ts-2, Ts-1 = {Ts - 2}, {Ts - 1} (deviation D5; "
                f"l(0..{Ts - 3}) stay free)")
    if Ts == 2:
        return ("the MPC fixes l(0) = l(1) = 0 (deviation D5): with Ts = 2 no l decision is "
                "left, the MPC chooses c only")
    return ("with Ts = 1 deviation D5 needs l(0) = 0 (fixed in the MPC) and l(i-1) = 0, the l "
            "applied at the previous step: it holds because with Ts = 1 every applied l is 0 "
            "(and the virtual past has l = 0); the MPC chooses c only")


def _horizon_note(s: SoundTerminal, t: Tightening) -> str:
    """Why the reported radius may not change with Ts: the ε rows are not tightened by q."""
    row = s.binding_row or ""
    base = row.lstrip("+-").split(" ")[0]
    if base.startswith("eps") and t.dd_max is None:
        return (f"; radius set by row {row}: q enters the r rows only (D_zeta = e_r2, A_zeta "
                f"block upper triangular), so without constraints.dw_max the eps rows, and this "
                f"radius, do not depend on Ts = {t.horizon} (the r rows do)")
    return f"; radius set by row {row}" if row else ""


def _sound_check(s: SoundTerminal, formulation: str, t: Tightening) -> Check:
    deciding = formulation == "sound"
    lmi = "; the terminal cost condition is the LMI (lmi.*)"
    lps = f" ({s.lp_count} LPs, naive {s.naive_lp_count})"
    if s.status == "converged" and s.origin_inradius is not None and s.origin_inradius > 0:
        margin = s.origin_inradius / s.base_inradius
        msg = (f"maximal RPI terminal set for Ts = {t.horizon} converged at iteration "
               f"{s.iterations} with {s.G.shape[0]} one-sided rows; contains 0 with Chebyshev "
               f"radius {s.chebyshev_radius:.4g} ({100 * margin:.3g} % of the tightened set's)"
               f"{_horizon_note(s, t)}{lps}; {zero_l_requirement(t.horizon)}{lmi}")
        if deciding:
            return Check("terminal.sound", "pass", margin, msg, key="gains")
        return Check("terminal.sound", "skip", margin,
                     msg + "; not used by mpc.formulation = \"paper\"", key="gains")
    if s.status == "not_schur":
        msg = ("maximal RPI terminal set not computed: A_zeta is not Schur (model.stability "
               "fails), so no bounded robust invariant set with interior exists; fix the "
               "gains first")
        return Check("terminal.sound", "fail" if deciding else "warn", None,
                     msg if deciding else msg + "; informational for mpc.formulation = "
                     "\"paper\"", key="gains")
    if s.status == "converged":
        margin = 0.0 if s.origin_inradius is None else s.origin_inradius / s.base_inradius
        msg = (f"maximal RPI terminal set converged at iteration {s.iterations} but has no "
               f"interior around 0 (inradius {s.origin_inradius}): widen the constraint "
               f"bounds or reduce the disturbance bound{lps}")
    elif s.status == "empty":
        base_row = (s.empty_row or "").split(" ")[0]
        bounds = dict(zip([*t.row_names, "u"],
                          [*t.state_bounds(t.horizon), t.room(t.horizon)], strict=True))
        ref = float(bounds.get(base_row, 1.0))
        # relative to the size of the row; the row itself may already be negative (an empty
        # tightened set at Ts), and the margin of a failure must stay negative
        margin = (s.empty_rhs or 0.0) / (abs(ref) or 1.0)
        msg = (f"maximal RPI terminal set is empty: at iteration {s.iterations} row "
               f"{s.empty_row} needs {s.empty_rhs:.4g} < 0 (the accumulated disturbance "
               f"A^t A^Ts D q exceeds the tightened bound of {base_row}, "
               f"{ref:.4g}){lps}; faster or better damped poles (gains), wider bounds, or a "
               f"smaller q_max (td.r) help")
    else:
        margin = None
        msg = (f"maximal RPI terminal set did not converge within {s.max_iterations} "
               f"iterations ({s.G.shape[0]} rows; rho(A) close to 1 converges slowly); raise "
               f"the iteration cap or use faster gains{lps}")
    if deciding:
        status = "inconclusive" if s.status == "cap" else "fail"
        return Check("terminal.sound", status, margin, msg, key="gains")
    return Check("terminal.sound", "warn", margin,
                 msg + "; informational for mpc.formulation = \"paper\"", key="gains")
