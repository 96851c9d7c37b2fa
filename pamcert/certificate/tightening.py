"""Constraint tightening of Prob 1 (docs/derivation.md §6, eqs. 27–28).

The MPC predicts ζ̂(s) with the unknown q(i) = T fhan + T b1 ŝ1 (and, optionally, the disturbance
rate Δd) set to zero. The true state differs from the prediction by the response to those
disturbances, so the constraints on ζ̂(s) are tightened by the support function of that response:

    φ_k(s) = Σ_{j=0}^{s−1} Σ_m w̄_m |g_kᵀ A_ζ^j E_m|,   χ(s) = Σ_{j=0}^{s−1} Σ_m w̄_m |K_u A_ζ^j E_m|

with the disturbance generator E = [D_ζ] and w̄ = [q̄] (the paper's φ, χ), extended by the three
Δd columns of F_e J when ``constraints.dw_max`` is given (deviation D2).

Two row sets exist (:data:`SOUND_ROWS`, :data:`PAPER_ROWS`). Every row is *symmetric*,
|g_kᵀ ζ| ≤ bound_k; the paper writes them one-sided (its "10 rows" are the 5 symmetric pairs of
:data:`PAPER_ROWS`), :meth:`Tightening.one_sided` gives that representation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pamcert.certificate.disturbances import DisturbanceModel, disturbance_model, q_bound
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.errors import DesignFileError
from pamcert.model import Model

__all__ = [
    "DD_NEGLECTED",
    "FORMULATIONS",
    "PAPER_ROWS",
    "SOUND_ROWS",
    "Tightening",
    "disturbance_generator",
    "q_bound",
    "support_sums",
    "tighten",
]

SOUND_ROWS: tuple[str, ...] = (
    "r1", "r2", "eps1", "eps2", "eps3", "eps1(i-1)", "eps1(i-2)", "eps1(i-3)",
)
"""State rows of the sound formulation: the paper's five plus the delayed ε1 copies (corr. 3)."""

PAPER_ROWS: tuple[str, ...] = SOUND_ROWS[:5]
"""The paper's state rows |r1| ≤ r̄1, |r2| ≤ r̄2, |ε_m| ≤ hε_m (its 10 one-sided rows)."""

FORMULATIONS = ("sound", "paper")

DD_NEGLECTED = "Δd neglected, as in the paper (constraints.dw_max not given)"


@dataclass(frozen=True)
class Tightening:
    """Tightened state and input constraints of Prob 1 for s = 0..Ts (docs/derivation.md §6).

    Attributes
    ----------
    formulation : {"sound", "paper"}
        "sound": the 8 symmetric rows of :data:`SOUND_ROWS` (16 one-sided rows: the paper's 10
        plus the delayed ε1 copies, deviation D3) and the input room with (w̄d + hε3)/b0
        (deviation D4). "paper": the 5 symmetric rows of :data:`PAPER_ROWS` (the paper's 10).
    q_max : float
        q̄ = T r_s + T b1 (s̄1 + r̄1), the bound on |q| (|fhan| ≤ r_s, |ŝ1| ≤ s̄1 + r̄1).
    row_names : tuple of str
        One name per symmetric row.
    G : ndarray, shape (nrows, 8)
        Row vectors g_k of the rows |g_kᵀ ζ| ≤ bound_k (unit vectors of ζ = [r; ε_s]).
    bounds : ndarray, shape (nrows,)
        Untightened bounds (r̄1, r̄2, hε1, hε2, hε3[, hε1, hε1, hε1]).
    phi : ndarray, shape (Ts+1, nrows)
        φ[s, k] = Σ_{j<s} Σ_m w̄_m |g_kᵀ A^j E_m| (= q̄ Σ_{j<s} |g_kᵀ A^j D| without Δd).
    K_u : ndarray, shape (8,)
        [k1 k2 0 … 0]: u = K_u ζ + c − ŝ3/b0.
    chi : ndarray, shape (Ts+1,)
        χ(s), the same support function for K_u.
    input_room : ndarray, shape (Ts+1,)
        Sound bound on |K_u ζ̂(s) + ĉ(s)|: ū − (w̄d + hε3)/b0 − χ(s) for s ≥ 1. Index 0 is ū:
        at s = 0 the input row |K_u ζ + c − ŝ3/b0| ≤ ū is exact (ŝ3(i) is known), so it is
        not of the form |K_u ζ + c| ≤ room and the MPC must impose it with ŝ3.
    input_room_paper : ndarray, shape (Ts+1,)
        The paper's literal ū + (w̄d + hε3) − χ(s) (deviation D4: a loosening, without 1/b0).
    dd_max : float or None
        Bound Δ̄d on |Δd| used [rad/s³]; None when Δd is neglected (as in the paper).
    disturbance : ndarray, shape (8, nw)
        Generator E of the one-step disturbance: the true ζ(i+1) is the nominal one plus E w with
        |w_m| ≤ disturbance_max[m]. Column 0 is D_ζ (w = q); with Δd the columns
        F_e[:, 0..2] (w = T³Δd(i−2), T²Δd(i−1), TΔd(i), treated as independent inputs).
    disturbance_max : ndarray, shape (nw,)
        w̄ = (q̄[, T³Δ̄d, T²Δ̄d, TΔ̄d]).
    input_offset : float
        (w̄d + hε3)/b0, the room the unknown ŝ3/b0 needs at s ≥ 1.
    u_max : float
    assumptions : tuple of str
    """

    formulation: str
    q_max: float
    row_names: tuple[str, ...]
    G: np.ndarray
    bounds: np.ndarray
    phi: np.ndarray
    K_u: np.ndarray
    chi: np.ndarray
    input_room: np.ndarray
    input_room_paper: np.ndarray
    dd_max: float | None
    assumptions: tuple[str, ...]
    disturbance: np.ndarray
    disturbance_max: np.ndarray
    input_offset: float
    u_max: float

    @property
    def horizon(self) -> int:
        """Ts."""
        return self.phi.shape[0] - 1

    def state_bounds(self, s: int) -> np.ndarray:
        """bound_k − φ_k(s): the tightened rows at step s are |g_kᵀ ζ̂(s)| ≤ this."""
        return self.bounds - self.phi[s]

    def room(self, s: int) -> float:
        """Room for |K_u ζ̂(s) + ĉ(s)| in this formulation (sound for s ≥ 1, or the paper's)."""
        if self.formulation == "paper":
            return float(self.input_room_paper[s])
        return float(self.input_room[s])

    def one_sided(self, s: int, *, with_input: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        """The tightened rows at step s as one-sided H ζ ≤ h (the paper's representation).

        Rows come in pairs (+g_k, −g_k). With ``with_input`` the pair ±K_u ζ ≤ room(s) is
        appended (the paper's H set; the MPC adds ĉ(s) to it).
        """
        G, b = self.G, self.state_bounds(s)
        names = tuple(f"+{n}" for n in self.row_names) + tuple(f"-{n}" for n in self.row_names)
        H, h = np.vstack([G, -G]), np.concatenate([b, b])
        if with_input:
            r = self.room(s)
            H = np.vstack([H, self.K_u, -self.K_u])
            h = np.concatenate([h, [r, r]])
            names = names + ("+u", "-u")
        return H, h, names

    def to_dict(self) -> dict:
        """The ``"sets"`` JSON section, in JSON-native types."""
        return {
            "formulation": self.formulation,
            "q_max": float(self.q_max),
            "rows": list(self.row_names),
            "rows_one_sided": [f"+{n}" for n in self.row_names]
            + [f"-{n}" for n in self.row_names],
            "G": self.G.tolist(),
            "bounds": self.bounds.tolist(),
            "phi": self.phi.tolist(),
            "K_u": self.K_u.tolist(),
            "chi": self.chi.tolist(),
            "input_room": self.input_room.tolist(),
            "input_room_paper": self.input_room_paper.tolist(),
            "input_offset": float(self.input_offset),
            "u_max": float(self.u_max),
            "dd_max": None if self.dd_max is None else float(self.dd_max),
            "disturbance_max": self.disturbance_max.tolist(),
            "assumptions": list(self.assumptions),
        }


def disturbance_generator(design: Design, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(E, w̄): the one-step disturbance of the ζ model (26) is E w with |w_m| ≤ w̄_m
    (:func:`pamcert.certificate.disturbances.disturbance_model`, whose docstring lists the
    columns and the assumption each rests on)."""
    dm = disturbance_model(design, model)
    return dm.E, dm.w_max


def support_sums(rows: np.ndarray, A: np.ndarray, E: np.ndarray, wmax: np.ndarray,
                 horizon: int) -> np.ndarray:
    """S[s, k] = Σ_{j<s} Σ_m w̄_m |rows_k A^j E_m| for s = 0..horizon (S[0] = 0).

    This is the support function of the reachable set of ζ(s) − ζ̂(s) in direction rows_k: the
    maximum of rows_k (Σ_{j<s} A^{s−1−j} E w(j)) over |w_m(j)| ≤ w̄_m.
    """
    rows = np.atleast_2d(rows)
    out = np.zeros((horizon + 1, rows.shape[0]))
    AjE = E.copy()
    for s in range(1, horizon + 1):
        out[s] = out[s - 1] + np.abs(rows @ AjE) @ wmax
        AjE = A @ AjE
    return out


def tighten(design: Design, model: Model, *, formulation: str | None = None,
            disturbances: DisturbanceModel | None = None) -> tuple[Tightening, list[Check]]:
    """Tightening stage: q̄, φ(s), χ(s) and the input room, with the two non-emptiness checks.

    Parameters
    ----------
    design : Design
    model : Model
        :func:`pamcert.model.build_model` of ``design``.
    formulation : {"sound", "paper"}, optional
        Default ``design.mpc.formulation``.
    disturbances : DisturbanceModel, optional
        :func:`pamcert.certificate.disturbances.disturbance_model` of ``design`` (computed
        here when not given).

    Returns
    -------
    Tightening, list of Check
        Checks ``sets.state_nonempty`` and ``sets.input_nonempty`` for ``formulation``.

        - ``sets.state_nonempty``: bound_k − φ_k(s) > 0 for every row and s = 0..Ts. Margin:
          min_{k,s} (bound_k − φ_k(s)) / bound_k (relative room, dimensionless; the absolute
          room is in the message). A failure names the first step s at which a row empties.
        - ``sets.input_nonempty``: sound: ū − (w̄d + hε3)/b0 − χ(s) > 0 for s = 1..Ts; paper:
          ū + (w̄d + hε3) − χ(s) > 0 for s = 0..Ts. Margin: smallest room / ū.
    """
    formulation = design.mpc.formulation if formulation is None else formulation
    if formulation not in FORMULATIONS:
        raise DesignFileError(f"expected 'sound' or 'paper', got {formulation!r}",
                              path=design.source.path, key="mpc.formulation")
    c = design.constraints
    Ts = int(design.mpc.horizon)
    A = model.loop.A
    b0 = model.coefficients.b0
    dm = disturbance_model(design, model) if disturbances is None else disturbances
    q_max, E, wmax = dm.q_max, dm.E, dm.w_max

    names = SOUND_ROWS if formulation == "sound" else PAPER_ROWS
    eps1 = float(c.eps_max[0])
    all_bounds = np.array([*c.r_max, *c.eps_max, eps1, eps1, eps1], dtype=float)
    G = np.eye(8)[: len(names)]
    bounds = all_bounds[: len(names)]
    phi = support_sums(G, A, E, wmax, Ts)
    K_u = np.zeros(8)
    K_u[:2] = design.gains.k
    chi = support_sums(K_u, A, E, wmax, Ts)[:, 0]

    s3_bound = model.w_max + float(c.eps_max[2])  # |ŝ3| ≤ w̄d + hε3
    offset = s3_bound / b0
    room = c.u_max - offset - chi
    room[0] = c.u_max
    room_paper = c.u_max + s3_bound - chi

    assumptions = [
        f"|q| <= q_max = T r_s + T b1 (s1_max + r1_max) = {q_max:.6g}: assumes |fhan| <= r_s "
        f"and |s1_hat| <= s1_max + r1_max (checked in simulation)",
    ]
    dd_used, eta_used = dm.dd_max, dm.eta1_max
    if dd_used is None:
        assumptions.append(DD_NEGLECTED)
    else:
        assumptions.append(
            f"|Δd| <= {dd_used:.6g} rad/s^3 enters through F_e J like q "
            f"(deviation D2); the entries T^3 Δd(i-2), T^2 Δd(i-1), T Δd(i) of J are "
            f"independent bounded inputs of one step (docs/derivation.md §13)")
    if eta_used is not None:
        assumptions.append(
            f"sampled-plant scope: the residual |η1| <= {eta_used:.6g} rad/s enters through "
            f"F_e J_η (docs/derivation.md §14)")
    if formulation == "sound":
        assumptions.append("delayed copies eps1(i-1..i-3) bounded by h_eps1 (deviation D3)")
        assumptions.append(
            f"input rows for s >= 1 use |s3_hat| <= w_max + h_eps3 = {s3_bound:.6g}, i.e. room "
            f"u_max - (w_max + h_eps3)/b0 - chi(s) with (w_max + h_eps3)/b0 = {offset:.6g} "
            f"(deviation D4); at s = 0 the input row is exact")
    else:
        assumptions.append(
            "paper's input room u_max + (w_max + h_eps3) - chi(s) (deviation D4: a loosening "
            "without 1/b0, not sound)")
        assumptions.append("delayed copies eps1(i-1..i-3) unconstrained (as in the paper)")

    t = Tightening(
        formulation=formulation, q_max=q_max, row_names=names, G=G, bounds=bounds, phi=phi,
        K_u=K_u, chi=chi, input_room=room, input_room_paper=room_paper,
        dd_max=dd_used,
        assumptions=tuple(assumptions), disturbance=E, disturbance_max=wmax,
        input_offset=offset, u_max=float(c.u_max),
    )
    return t, [_state_check(t), _input_check(t, model)]


def _state_check(t: Tightening) -> Check:
    rooms = t.bounds[None, :] - t.phi  # (Ts+1, nrows)
    rel = rooms / t.bounds[None, :]
    s_min, k_min = np.unravel_index(int(np.argmin(rel)), rel.shape)
    margin = float(rel[s_min, k_min])
    name = t.row_names[k_min]
    if np.all(rooms > 0):
        return Check(
            "sets.state_nonempty", "pass", margin,
            f"{t.formulation} tightened state rows non-empty for s = 0..{t.horizon}: smallest "
            f"room {rooms[s_min, k_min]:.4g} of bound {t.bounds[k_min]:.4g} "
            f"({100 * margin:.1f} %) on row {name} at s = {s_min} (q_max = {t.q_max:.4g})",
            key="constraints")
    bad = rooms <= 0
    s_first = int(np.argmax(bad.any(axis=1)))
    k_first = int(np.argmin(rooms[s_first]))
    row = t.row_names[k_first]
    key = _row_key(row)
    return Check(
        "sets.state_nonempty", "fail", margin,
        f"{t.formulation} tightened row |{row}| <= {t.bounds[k_first]:.4g} - phi(s) is empty "
        f"from step s = {s_first} on: phi = {t.phi[s_first, k_first]:.4g} exceeds the bound by "
        f"{-rooms[s_first, k_first]:.4g}; worst relative room {100 * margin:.1f} % ({name} at "
        f"s = {s_min}). Increase {key}, or reduce the disturbance bound q_max = {t.q_max:.4g} "
        f"(td.r, constraints.s1_max, constraints.r_max[0])"
        + ("" if t.dd_max is None else " or constraints.dw_max")
        + (", or (sampled-plant scope) the residual bound η̄1 = (T/2) θ̈̄: at s = 1 the ε3 row "
           "alone needs h_eps3 > θ̈̄ (docs/derivation.md §14)"
           if any(a.startswith("sampled-plant scope") for a in t.assumptions) else "")
        + ", or shorten mpc.horizon", key=key)


def _row_key(row: str) -> str:
    if row in ("r1", "r2"):
        return f"constraints.r_max[{int(row[1]) - 1}]"
    if row.startswith("eps1"):
        return "constraints.eps_max[0]"
    return f"constraints.eps_max[{int(row[3]) - 1}]"


def _input_check(t: Tightening, model: Model) -> Check:
    if t.formulation == "sound":
        steps = np.arange(1, t.horizon + 1)
        rooms = t.input_room[1:]
        what = "u_max - (w_max + h_eps3)/b0 - chi(s)"
    else:
        steps = np.arange(0, t.horizon + 1)
        rooms = t.input_room_paper
        what = "u_max + (w_max + h_eps3) - chi(s) (paper, deviation D4)"
    i = int(np.argmin(rooms))
    margin = float(rooms[i] / t.u_max)
    detail = (f"(w_max + h_eps3)/b0 = {t.input_offset:.4g} vs u_max = {t.u_max:.4g} "
              f"(b0 = {model.coefficients.b0:.4g}); chi({t.horizon}) = {t.chi[-1]:.4g}")
    if np.all(rooms > 0):
        return Check(
            "sets.input_nonempty", "pass", margin,
            f"input room {what} > 0 for s = {steps[0]}..{t.horizon}: smallest "
            f"{rooms[i]:.4g} ({100 * margin:.1f} % of u_max) at s = {steps[i]}; {detail}",
            key="constraints.u_max")
    s_first = int(steps[int(np.argmax(rooms <= 0))])
    return Check(
        "sets.input_nonempty", "fail", margin,
        f"input room {what} is empty from s = {s_first} on (smallest {rooms[i]:.4g} at "
        f"s = {steps[i]}); {detail}. Increase constraints.u_max, reduce constraints.w_max or "
        f"constraints.eps_max[2], or reduce the tracking gains (chi grows with k)",
        key="constraints.u_max")

