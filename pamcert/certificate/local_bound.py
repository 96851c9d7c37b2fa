"""A local ultimate bound that is not vacuous (docs/derivation.md §15): the stage.

Near the origin no row of Prob 1 is active, the MPC equals its *unconstrained* law and the
closed loop is linear in x = [ζ; l̄] ∈ R¹⁴. This module turns that observation into a
certificate, on the QP the simulation solves (one construction, :mod:`pamcert.certificate.qp`):

1. :func:`unconstrained_law` — z* = −P_qp⁻¹ F p, the first move h*(0) = K0 p, and A_cl with
   x⁺ = A_cl x + E w (E = [D_ζ; 0] for q, and the Δd columns of the tightening when
   ``constraints.dw_max`` is given);
2. the support function of the minimal RPI set F of that loop (exact sums with a proven
   geometric tail, :func:`pamcert.certificate.invariance.mrpi_support`; the Raković et al.
   (2005) (1 − α)⁻¹ form with α, s chosen automatically is reported beside it);
3. :func:`rows_from_qp`, :func:`row_margins` — every QP row at H*(x) is a linear function of x
   (plus the ŝ3 term of the exact s = 0 input row, taken at its worst |ŝ3| ≤ w̄d + hε3); when
   every row is inactive on F, F is invariant for the *constrained* MPC loop;
4. the tracking quantities (θ − v1 = ε1 − r1, θ' − v2 = ε2 − r2, r1, r2, ε1, ε2, ε3) are linear
   in x: their bound on F is a support function (:data:`TRACKING_DIRECTIONS`);
5. the polytope O = maximal RPI subset of the inactive-row region for the linear loop
   (:func:`pamcert.certificate.invariance.maximal_rpi`), the decidable membership test of the
   simulation's cross-check, and :func:`transient_bounds` for a trajectory that entered O.

:func:`local_bound` is the pipeline stage: two disturbance levels (any reference, q̄; settled
step reference, q̄_ss = T b1 θ̄), the checks ``bound.local_invariant`` and ``bound.local``.
What is proved is invariance of F (and of O) for the MPC loop of the design model with the
stated disturbances, not that a trajectory enters F: the simulation reports entry into O.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pamcert.certificate.invariance import (
    Disturbance,
    LPSolver,
    RakovicBound,
    RPIPolytope,
    SupportBound,
    daqp_lp,
    maximal_rpi,
    mrpi_support,
    rakovic_support,
    transient_bound,
)
from pamcert.certificate.qp import QPData, qp_from_certificate
from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.jsonutil import finite_or_none
from pamcert.model import Model

__all__ = [
    "CLAIM",
    "LEVELS",
    "TRACKING_DIRECTIONS",
    "ConstraintRows",
    "LevelBound",
    "LinearLaw",
    "LocalBoundResult",
    "RowMargins",
    "level_bound",
    "local_bound",
    "local_bound_inputs",
    "rows_from_qp",
    "row_margins",
    "tracking_directions",
    "transient_bounds",
    "unconstrained_law",
]

Array = np.ndarray

LEVELS = ("q_max", "q_ss")
"""The two disturbance levels: any reference within the TD's limits (q̄), and a settled step
reference (fhan = 0, q̄_ss = T b1 θ̄)."""

TRACKING_DIRECTIONS: dict[str, tuple[float, ...]] = {
    "theta-v1": (-1.0, 0.0, 1.0),     # θ − v1 = ε1 − r1
    "dtheta-v2": (0.0, -1.0, 0.0, 1.0),  # θ' − v2 = ε2 − r2
    "r1": (1.0,),
    "r2": (0.0, 1.0),
    "eps1": (0.0, 0.0, 1.0),
    "eps2": (0.0, 0.0, 0.0, 1.0),
    "eps3": (0.0, 0.0, 0.0, 0.0, 1.0),
}
"""Tracking quantities as leading entries of a direction g on x = [r1, r2, ε1, ε2, ε3, …]
(ζ = [r; ε_s], docs/derivation.md §4); θ = s1 = ŝ1 + ε1 and v1 = ŝ1 + r1, so θ − v1 = ε1 − r1."""


def tracking_directions(n_x: int, names: Sequence[str] | None = None) -> dict[str, Array]:
    """The :data:`TRACKING_DIRECTIONS` as vectors of length ``n_x`` (zero-padded)."""
    out = {}
    for name in names or TRACKING_DIRECTIONS:
        g = np.zeros(n_x)
        v = TRACKING_DIRECTIONS[name]
        g[: len(v)] = v
        out[name] = g
    return out


# ------------------------------------------------------------------------------------------
# 1. the unconstrained MPC law and the linear closed loop
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinearLaw:
    """The unconstrained MPC law and the linear closed loop in x = [ζ; l̄] (docs/derivation.md §15).

    Attributes
    ----------
    K_z : ndarray (n_free, n_p)
        z* = K_z p = −P_qp⁻¹ F p, the free decisions.
    K_H : ndarray (n_full, n_p)
        H* = K_H p (decisions fixed to zero are zero rows).
    K0 : ndarray (n_h, n_p)
        h*(0) = K0 p, the first move [c*(0); l*(0)].
    A_cl : ndarray (n_x, n_x)
        x⁺ = A_cl x + (disturbances), x = [ζ; l̄], n_x = n_ζ + 2 n_l.
    n_zeta, n_l : int
        Dimensions of ζ and of l (l̄ has 2 n_l entries).
    spectral_radius : float
        ρ(A_cl).
    eigenvalues : ndarray (n_x,), complex
        Sorted by decreasing modulus.
    ignored_parameters : tuple of int
        Indices of p on which H* does not depend at all (for pamcert: ε2(i), ε3(i), ε1(i−3)
        and ŝ3, see :func:`unconstrained_law`).
    """

    K_z: Array
    K_H: Array
    K0: Array
    A_cl: Array
    n_zeta: int
    n_l: int
    spectral_radius: float
    eigenvalues: Array
    ignored_parameters: tuple[int, ...]

    @property
    def n_x(self) -> int:
        """Dimension of x = [ζ; l̄]."""
        return self.n_zeta + 2 * self.n_l

    def lift(self, v_zeta: Array) -> Array:
        """A vector (or columns) in ζ coordinates as x coordinates ([v; 0])."""
        v = np.asarray(v_zeta, dtype=float)
        pad = np.zeros((2 * self.n_l,) + v.shape[1:])
        return np.concatenate([v, pad], axis=0)

    def parameters(self, x: Array, s3_hat: float) -> Array:
        """p = [ζ̂(0); l̄; ŝ3] of the state x (exact ζ̂(0) = ζ)."""
        return np.concatenate([np.asarray(x, dtype=float), [float(s3_hat)]])


def unconstrained_law(P_qp: Array, F: Array, free: Array, n_full: int, A: Array, B: Array,
                      C: Array, *, n_l: int | None = None) -> LinearLaw:
    """The unconstrained minimiser of the condensed QP and the closed loop it induces.

    The QP of :mod:`pamcert.certificate.qp` is minimize ½ zᵀ P_qp z + (F p)ᵀ z subject to
    rows that do not enter the unconstrained problem. With P_qp ≻ 0, z* = −P_qp⁻¹ F p; the full
    decision vector is H* = ``expand(z*)`` (entries fixed to zero, the l-parts of ĥ(Ts−2),
    ĥ(Ts−1) in the sound formulation, stay zero) and h*(0) = H*[0:n_h] = K0 p.

    The parameter vector is p = [ζ̂(0) (n_ζ); l̄ (2 n_l); ŝ3 (1)] and the linear cost term depends
    on p only through F (the QP's E p enters the bounds, not the cost). The closed loop uses
    ζ̂(0) = ζ (exact for q; see :func:`local_bound` for the reconstructed initial state):

        ζ⁺ = (A + B K0_ζ) ζ + (C + B K0_l̄) l̄ + D q
        l̄⁺ = [l*(0); l(i−1)] = [K0_l x; l̄[0:n_l]]

    where K0_l are the rows of K0 for l (the last n_l entries of h = [c; l]).

    Parameters
    ----------
    P_qp : ndarray (n_free, n_free)
        Hessian of the condensed QP (symmetric positive definite).
    F : ndarray (n_free, n_p)
        Linear cost term: (F p)ᵀ z.
    free : ndarray of int (n_free,)
        Indices of the free decisions within H.
    n_full : int
        Length of H (n_h · Ts).
    A, B, C : ndarray
        A_ζ (n_ζ×n_ζ), B_ζ (n_ζ×n_h), C_ζ (n_ζ×2n_l) of the prediction model.
    n_l : int, optional
        Dimension of l (default C.shape[1] // 2).

    Returns
    -------
    LinearLaw

    Raises
    ------
    ValueError
        When the shapes disagree or H* depends on ŝ3 (the loop would not be linear in x).
    """
    from scipy.linalg import cho_factor, cho_solve

    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    P_qp, F = np.asarray(P_qp, dtype=float), np.asarray(F, dtype=float)
    free = np.asarray(free, dtype=int)
    nz, nh = B.shape
    n_l = C.shape[1] // 2 if n_l is None else int(n_l)
    n_x = nz + 2 * n_l
    if C.shape != (nz, 2 * n_l) or A.shape != (nz, nz):
        raise ValueError(f"A, B, C shapes {A.shape}, {B.shape}, {C.shape} are inconsistent")
    if F.shape != (len(free), n_x + 1):
        raise ValueError(f"F has shape {F.shape}, expected ({len(free)}, {n_x + 1}) for "
                         f"p = [zeta(0); lbar; s3_hat]")
    K_z = -cho_solve(cho_factor(0.5 * (P_qp + P_qp.T)), F)
    if np.any(K_z[:, -1] != 0.0):
        raise ValueError("the unconstrained decision depends on s3_hat (F[:, -1] != 0): the "
                         "closed loop is not linear in x = [zeta; lbar]")
    K_H = np.zeros((int(n_full), n_x + 1))
    K_H[free] = K_z
    K0 = K_H[:nh]
    Kx = K0[:, :n_x]
    l_rows = slice(nh - n_l, nh)
    A_cl = np.zeros((n_x, n_x))
    A_cl[:nz, :nz] = A + B @ Kx[:, :nz]
    A_cl[:nz, nz:] = C + B @ Kx[:, nz:]
    A_cl[nz: nz + n_l] = Kx[l_rows]                      # l(i) = l*(0) becomes l(i−1)
    A_cl[nz + n_l:, nz: nz + n_l] = np.eye(n_l)          # l(i−1) becomes l(i−2)
    ev = np.linalg.eigvals(A_cl)
    ev = ev[np.argsort(-np.abs(ev), kind="stable")]
    ignored = tuple(int(j) for j in np.flatnonzero(~np.any(K_H != 0.0, axis=0)))
    return LinearLaw(K_z=K_z, K_H=K_H, K0=K0, A_cl=A_cl, n_zeta=nz, n_l=n_l,
                     spectral_radius=float(np.abs(ev[0])), eigenvalues=ev,
                     ignored_parameters=ignored)


# ------------------------------------------------------------------------------------------
# 3. QP rows at the unconstrained solution
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ConstraintRows:
    """Rows lo ≤ L_x x + l_s3 ŝ3 ≤ hi of the QP at H*(x) (±inf for a missing side).

    Attributes
    ----------
    L_x : ndarray (r, n_x)
    l_s3 : ndarray (r,)
        Coefficient of ŝ3 (nonzero only for the exact s = 0 input row of pamcert's QP).
    lo, hi : ndarray (r,)
    names : tuple of str
    kinds : tuple of str
        "qp" (a row of A z) or "parameter" (a row that does not depend on H, e.g. the delayed
        ε1 copies at s = 1..3 — when violated the QP is infeasible whatever H).
    """

    L_x: Array
    l_s3: Array
    lo: Array
    hi: Array
    names: tuple[str, ...]
    kinds: tuple[str, ...]

    def one_sided(self, s3_max: float) -> tuple[Array, Array, tuple[str, ...]]:
        """The region where every row holds for all |ŝ3| ≤ s3_max, as H x ≤ h.

        Upper sides L_x x ≤ hi − |l_s3| s3_max, lower sides −L_x x ≤ −lo − |l_s3| s3_max.
        """
        push = np.abs(self.l_s3) * float(s3_max)
        hi_k = np.flatnonzero(np.isfinite(self.hi))
        lo_k = np.flatnonzero(np.isfinite(self.lo))
        H = np.vstack([self.L_x[hi_k], -self.L_x[lo_k]])
        h = np.concatenate([self.hi[hi_k] - push[hi_k], -self.lo[lo_k] - push[lo_k]])
        names = tuple(f"{self.names[k]} (upper)" for k in hi_k) + tuple(
            f"{self.names[k]} (lower)" for k in lo_k)
        return H, h, names


def rows_from_qp(law: LinearLaw, A: Array, E: Array, lo0: Array, hi0: Array,
                 names: Sequence[str], *, M0: Array | None = None, lo_p: Array | None = None,
                 hi_p: Array | None = None, names_p: Sequence[str] = ()) -> ConstraintRows:
    """Every QP row as a linear function of x at the unconstrained solution.

    A QP row lo0 + E p ≤ A z ≤ hi0 + E p at z* = K_z p reads lo0 ≤ (A K_z − E) p ≤ hi0; with
    p = [x; ŝ3] the row value is L_x x + l_s3 ŝ3. Parameter-only rows lo_p ≤ M0 p ≤ hi_p are
    appended (kind "parameter").
    """
    n_x = law.n_x
    Lp = np.asarray(A, dtype=float) @ law.K_z - np.asarray(E, dtype=float)
    blocks = [Lp]
    lo = [np.asarray(lo0, dtype=float)]
    hi = [np.asarray(hi0, dtype=float)]
    kinds = ["qp"] * Lp.shape[0]
    all_names = list(names)
    if M0 is not None and len(M0):
        blocks.append(np.asarray(M0, dtype=float))
        lo.append(np.asarray(lo_p, dtype=float))
        hi.append(np.asarray(hi_p, dtype=float))
        kinds += ["parameter"] * len(M0)
        all_names += list(names_p)
    Lall = np.vstack(blocks)
    return ConstraintRows(L_x=Lall[:, :n_x], l_s3=Lall[:, n_x], lo=np.concatenate(lo),
                          hi=np.concatenate(hi), names=tuple(all_names), kinds=tuple(kinds))


@dataclass(frozen=True)
class RowMargins:
    """Rooms of the QP rows on F (see :func:`row_margins`).

    Attributes
    ----------
    sup : ndarray (r,)
        Upper bound of sup_{x∈F, |ŝ3|≤s̄3} |L_x x + l_s3 ŝ3| = h_F(L_x) + |l_s3| s̄3.
    room_hi, room_lo : ndarray (r,)
        hi − sup and −sup − lo (+inf for a missing side).
    room : ndarray (r,)
        min(room_hi, room_lo).
    relative_room : ndarray (r,)
        room / |bound of the binding side|.
    inactive : ndarray of bool (r,)
        room > 0.
    tightest : int
        Row with the smallest relative room.
    tightest_absolute : int
        Row with the smallest absolute room (units differ between rows!).
    scale_margin : float
        Largest factor by which every disturbance bound can be multiplied with all rows still
        inactive (the support is linear in w̄): min_k (bound_k − |l_s3,k| s̄3) / h_F(L_k);
        > 1 iff every row is inactive.
    scale_row : int
        The row that sets ``scale_margin``.
    """

    sup: Array
    room_hi: Array
    room_lo: Array
    room: Array
    relative_room: Array
    inactive: Array
    tightest: int
    tightest_absolute: int
    scale_margin: float = math.inf
    scale_row: int = -1

    @property
    def all_inactive(self) -> bool:
        """Every row strictly inactive on F."""
        return bool(np.all(self.inactive))


def row_margins(rows: ConstraintRows, h_rows: Array, s3_max: float) -> RowMargins:
    """Rooms b − sup_F(row) of every row, with the ŝ3 term at its worst value.

    Parameters
    ----------
    rows : ConstraintRows
    h_rows : ndarray (r,)
        Upper bounds of h_F(L_x[k]) (F symmetric, so also of h_F(−L_x[k])).
    s3_max : float
        Bound |ŝ3| ≤ s̄3 (pamcert: w̄d + hε3, as the tightening assumes).
    """
    sup = np.asarray(h_rows, dtype=float) + np.abs(rows.l_s3) * float(s3_max)
    with np.errstate(invalid="ignore"):
        room_hi = np.where(np.isfinite(rows.hi), rows.hi - sup, np.inf)
        room_lo = np.where(np.isfinite(rows.lo), -sup - rows.lo, np.inf)
    room = np.minimum(room_hi, room_lo)
    bound = np.where(room_hi <= room_lo, np.abs(rows.hi), np.abs(rows.lo))
    rel = room / np.where(bound > 0, bound, 1.0)
    hF = np.asarray(h_rows, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        free = np.minimum(room_hi, room_lo) + hF  # bound − ŝ3 part on the binding side
        factor = np.where(hF > 0, free / hF, np.where(free > 0, np.inf, -np.inf))
    k_s = int(np.argmin(factor))
    return RowMargins(sup=sup, room_hi=room_hi, room_lo=room_lo, room=room,
                      relative_room=rel, inactive=room > 0,
                      tightest=int(np.argmin(rel)), tightest_absolute=int(np.argmin(room)),
                      scale_margin=float(factor[k_s]), scale_row=k_s)


# ------------------------------------------------------------------------------------------
# 6. one disturbance level end to end
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LevelBound:
    """The local ultimate bound of docs/derivation.md §15 for one disturbance level.

    Attributes
    ----------
    label : str
        The disturbance level (e.g. "q_max", "q_ss").
    status : {"invariant", "not_invariant", "not_schur"}
        "invariant": every QP row is strictly inactive on F, so F is RPI for the constrained
        MPC loop and the bounds below hold on it.
    spectral_radius : float
        ρ(A_cl).
    disturbances : tuple of Disturbance
    support : SupportBound or None
        Exact sums + tail for [row directions; tracking directions] (the claim).
    rows : RowMargins or None
    row_names : tuple of str
    tracking : dict of str to float
        Upper bounds of |quantity| on F (the claim; F symmetric).
    tracking_partial : dict of str to float
        The exact partial sums (lower bounds of the same suprema).
    rakovic : RakovicBound or None
    rakovic_tracking : dict of str to float
        The Raković form of the same bounds (comparison).
    polytope : RPIPolytope or None
        O, the maximal RPI subset of the inactive-row region (None unless ``with_O``).
    claim : str
        Which bound carries the claim, in words.
    timings : dict of str to float
        Seconds per stage.
    """

    label: str
    status: str
    spectral_radius: float
    disturbances: tuple[Disturbance, ...]
    support: SupportBound | None
    rows: RowMargins | None
    row_names: tuple[str, ...]
    tracking: dict[str, float]
    tracking_partial: dict[str, float]
    rakovic: RakovicBound | None
    rakovic_tracking: dict[str, float]
    polytope: RPIPolytope | None
    claim: str
    timings: dict[str, float]
    assumption: str = ""

    @property
    def invariant(self) -> bool:
        """Every QP row inactive on F."""
        return self.status == "invariant"

    def tightest_row(self, absolute: bool = False) -> tuple[int, str, float, float]:
        """(index, name, room, relative room) of the tightest row."""
        k = self.rows.tightest_absolute if absolute else self.rows.tightest
        return k, self.row_names[k], float(self.rows.room[k]), float(self.rows.relative_room[k])

    def to_dict(self) -> dict:
        """JSON-native: status, disturbance bounds, assumption, bounds per quantity, rows."""
        out: dict = {
            "status": self.status,
            "assumption": self.assumption,
            "spectral_radius": float(self.spectral_radius),
            "disturbances": [{"name": d.name, "w_max": d.w_max.tolist()}
                             for d in self.disturbances],
            "claimed": self.invariant,
            "claim": self.claim,
            "bounds": {q: finite_or_none(v) for q, v in self.tracking.items()},
            "partial_sums": {q: finite_or_none(v) for q, v in self.tracking_partial.items()},
        }
        if self.support is not None:
            s = self.support
            out["support"] = {"terms": int(s.terms), "block_length": int(s.block_length),
                              "contraction": float(s.contraction),
                              "tail_factor": finite_or_none(s.tail_factor),
                              "converged": bool(s.converged),
                              "rounding_margin": float(s.rounding_margin)}
        if self.rakovic is not None:
            r = self.rakovic
            out["rakovic"] = {"s": int(r.s), "alpha": float(r.alpha),
                              "bounds": {q: finite_or_none(v)
                                         for q, v in self.rakovic_tracking.items()},
                              "method": r.method}
        if self.rows is not None:
            k, nm, room, rel = self.tightest_row()
            ka, nma, rooma, rela = self.tightest_row(absolute=True)
            out["tightest_row"] = {"name": nm, "room": finite_or_none(room),
                                   "relative_room": finite_or_none(rel)}
            out["tightest_row_absolute"] = {"name": nma, "room": finite_or_none(rooma),
                                            "relative_room": finite_or_none(rela)}
            out["disturbance_scale_margin"] = finite_or_none(self.rows.scale_margin)
            out["active_rows"] = [self.row_names[i]
                                  for i in np.flatnonzero(~self.rows.inactive)]
        return out

    def summary(self) -> str:
        """A few lines for a report."""
        if self.status == "not_schur":
            return f"[{self.label}] A_cl not Schur (rho = {self.spectral_radius:.6g})"
        w = ", ".join(f"{d.name} <= {d.w_max.max():.6g}" for d in self.disturbances)
        lines = [f"[{self.label}] {w}: rho(A_cl) = {self.spectral_radius:.6g}; {self.status}"]
        k, nm, room, rel = self.tightest_row()
        ka, nma, rooma, rela = self.tightest_row(absolute=True)
        lines.append(f"  tightest row (relative): #{k} {nm}: room {room:.4g} ({100 * rel:.3g} %)")
        lines.append(f"  tightest row (absolute): #{ka} {nma}: room {rooma:.4g} "
                     f"({100 * rela:.3g} %)")
        m = self.rows
        lines.append(f"  disturbance scale margin {m.scale_margin:.4g} (row #{m.scale_row} "
                     f"{self.row_names[m.scale_row]})")
        lines.append("  " + ", ".join(f"|{q}| <= {v:.4g}" for q, v in self.tracking.items()))
        s = self.support
        lines.append(f"  support: N = {s.terms} terms, L = {s.block_length}, "
                     f"||A^L||_inf <= {s.contraction:.4g}, tail/||g||_1 <= {s.tail_factor:.3g}")
        if self.rakovic is not None:
            r = self.rakovic
            lines.append(f"  Rakovic form: s = {r.s}, alpha = {r.alpha:.3g}: |theta-v1| <= "
                         f"{self.rakovic_tracking.get('theta-v1', math.nan):.6g}")
        if self.polytope is not None:
            o = self.polytope
            lines.append(f"  O: {o.status} at iteration {o.iterations}, {len(o.g)} rows in "
                         f"{o.basis.shape[0]} observable dimensions ({o.pruned} rows of X "
                         f"pruned, {o.lp_count} LPs)")
        return "\n".join(lines)


CLAIM = ("exact support sums of the minimal RPI set truncated at N terms, plus a proven "
         "geometric tail bound and a relative rounding margin (the Rakovic (1-alpha)^-1 form "
         "is reported for comparison only)")


def level_bound(law: LinearLaw, rows: ConstraintRows, disturbances: Sequence[Disturbance], *,
                s3_max: float, directions: Mapping[str, Array] | None = None,
                label: str = "", rtol: float = 1e-12, with_rakovic: bool = True,
                with_O: bool = False, O_max_iterations: int = 300,
                lp_solver: LPSolver | None = None) -> LevelBound:
    """docs/derivation.md §15 for one disturbance level: F, row rooms, tracking bounds (and O).

    Parameters
    ----------
    law : LinearLaw
        From :func:`unconstrained_law`.
    rows : ConstraintRows
        From :func:`rows_from_qp`.
    disturbances : sequence of Disturbance
        In x coordinates (use ``law.lift`` for ζ directions).
    s3_max : float
        |ŝ3| ≤ s3_max for the s = 0 input row.
    directions : mapping of str to ndarray, optional
        Quantities to bound (default :func:`tracking_directions`).
    label : str
    rtol : float
        Tail tolerance of :func:`mrpi_support` (relative to each partial sum).
    with_rakovic : bool
        Also compute :func:`rakovic_support` (comparison).
    with_O : bool
        Also compute O (:func:`maximal_rpi`), which needs LPs.
    lp_solver : LPSolver, optional
        LP back end for O (:func:`scipy_lp` by default, :func:`daqp_lp` is much faster).
    """
    timings: dict[str, float] = {}
    dist = tuple(disturbances)
    dirs = dict(directions) if directions is not None else tracking_directions(law.n_x)
    rho = law.spectral_radius
    if not rho < 1.0:
        return LevelBound(label, "not_schur", rho, dist, None, None, rows.names, {}, {}, None,
                          {}, None, CLAIM, timings)
    t0 = time.perf_counter()
    D = np.vstack([rows.L_x, *dirs.values()])
    sup = mrpi_support(law.A_cl, dist, D, rtol=rtol)
    nr = rows.L_x.shape[0]
    timings["support"] = time.perf_counter() - t0
    margins = row_margins(rows, sup.upper[:nr], s3_max)
    tracking = {q: float(v) for q, v in zip(dirs, sup.upper[nr:], strict=True)}
    partial = {q: float(v) for q, v in zip(dirs, sup.partial[nr:], strict=True)}
    rak, rak_tr = None, {}
    if with_rakovic:
        t1 = time.perf_counter()
        G_tr = np.vstack(list(dirs.values()))
        rak = rakovic_support(law.A_cl, dist, G_tr)
        rak_tr = {q: float(v) for q, v in zip(dirs, rak.upper, strict=True)}
        timings["rakovic"] = time.perf_counter() - t1
    poly = None
    if with_O:
        t2 = time.perf_counter()
        H, h, names = rows.one_sided(s3_max)
        poly = maximal_rpi(law.A_cl, dist, H, h, names=names, max_iterations=O_max_iterations,
                        lp_solver=lp_solver)
        timings["O"] = time.perf_counter() - t2
    status = "invariant" if margins.all_inactive else "not_invariant"
    return LevelBound(label, status, rho, dist, sup, margins, rows.names, tracking, partial,
                      rak, rak_tr, poly, CLAIM, timings)



# ------------------------------------------------------------------------------------------
# 7. the stage
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LocalBoundResult:
    """The local bound of docs/derivation.md §15 for one design (both disturbance levels).

    Attributes
    ----------
    law : LinearLaw
    rows : ConstraintRows
        The QP rows at H*(x), named as in the QP (terminal rows by the terminal set's rows).
    levels : dict of str to LevelBound
        ``"q_max"`` (any reference, q̄ of the tightening) and ``"q_ss"`` (settled step
        reference, q̄_ss = T b1 θ̄), each with the assumption it rests on.
    q_max, q_ss : float
    s3_max : float
        |ŝ3| ≤ w̄d + hε3 (the worst ŝ3 of the s = 0 input row).
    polytope : RPIPolytope or None
        O at the q̄ level (also RPI for the smaller q̄_ss); None when not computed.
    s1_max : float
    timings : dict of str to float
        Seconds: "qp", "law", one per level, "O".
    """

    law: LinearLaw
    rows: ConstraintRows
    levels: dict[str, LevelBound]
    q_max: float
    q_ss: float
    s3_max: float
    polytope: RPIPolytope | None
    s1_max: float
    timings: dict[str, float]

    @property
    def invariant(self) -> bool:
        """Every QP row inactive on F at every level (so every level's bound is claimed)."""
        return all(lv.invariant for lv in self.levels.values())

    def bound(self, quantity: str = "theta-v1", level: str = "q_max") -> float | None:
        """The claimed bound of |quantity| on F (None when that level is not invariant)."""
        lv = self.levels[level]
        return lv.tracking.get(quantity) if lv.invariant else None

    def to_dict(self) -> dict:
        """The ``"bound"["local"]`` JSON section."""
        o = self.polytope
        return {
            "method": CLAIM,
            "spectral_radius": float(self.law.spectral_radius),
            "ignored_parameters": list(self.law.ignored_parameters),
            "q_max": float(self.q_max),
            "q_ss": float(self.q_ss),
            "s3_max": float(self.s3_max),
            "invariant": self.invariant,
            "levels": {k: v.to_dict() for k, v in self.levels.items()},
            "O": None if o is None else {
                "status": o.status, "iterations": int(o.iterations), "rows": int(len(o.g)),
                "observable_dimensions": int(o.basis.shape[0]), "lp_count": int(o.lp_count),
                "level": "q_max"},
            "timings": dict(self.timings),
        }


def local_bound_inputs(design: Design, model: Model, tightening, terminal, P: Array
                       ) -> tuple[QPData, LinearLaw, ConstraintRows, dict[str, tuple]]:
    """The QP of the simulation, its law, rows, and the two disturbance levels.

    Returns
    -------
    (QPData, LinearLaw, ConstraintRows, levels)
        ``levels[name] = (disturbances, assumption)`` for the names of :data:`LEVELS`.
    """
    t, c = tightening, design.constraints
    data, _ = qp_from_certificate(model, P=P, tightening=t, terminal=terminal, Q=design.mpc.Q,
                                  R=design.mpc.R, horizon=design.mpc.horizon,
                                  formulation=t.formulation, u_max=c.u_max)
    loop = model.loop
    law = unconstrained_law(data.P_qp, data.F, data.free, data.n_full, loop.A, loop.B, loop.C)
    rows = rows_from_qp(law, data.A, data.E, data.lo0, data.hi0, data.row_names, M0=data.M0,
                        lo_p=data.lo_p, hi_p=data.hi_p, names_p=data.names_p)
    E = law.lift(np.asarray(t.disturbance, dtype=float))
    w = np.asarray(t.disturbance_max, dtype=float)
    theta = float(c.s1_max) + float(c.r_max[0])
    q_ss = design.T * model.coefficients.b1 * theta
    w_ss = w.copy()
    w_ss[0] = q_ss
    dd = ("" if t.dd_max is None else
          f"; |Δd| <= {t.dd_max:.4g} rad/s^3 (constraints.dw_max, its three taps as "
          f"independent inputs, as the tightening treats them)")
    levels = {
        "q_max": ((Disturbance.independent(E, w, "q"),),
                  f"any reference the TD can produce: |q| <= q_max = T r_s + T b1 (s1_max + "
                  f"r1_max) = {t.q_max:.6g} (|fhan| <= r_s, |s1_hat| <= s1_max + r1_max){dd}"),
        "q_ss": ((Disturbance.independent(E, w_ss, "q_ss"),),
                 f"settled step reference (v1 = v0 constant, v2 = 0, fhan = 0): |q| = T b1 "
                 f"|s1_hat| <= T b1 (s1_max + r1_max) = {q_ss:.6g}{dd}"),
    }
    return data, law, rows, levels


def local_bound(design: Design, model: Model, tightening, terminal, P: Array, *,
                with_O: bool = True, lp_solver: LPSolver | None = daqp_lp
                ) -> tuple[LocalBoundResult | None, list[Check]]:
    """Local-bound stage (docs/derivation.md §15): F, row rooms, bounds, O, two checks.

    Parameters
    ----------
    design, model
    tightening : Tightening
        The design's formulation (``"sound"``; the caller skips the paper's).
    terminal : TerminalSets
        With a converged sound terminal set (its rows are the QP's terminal rows).
    P : ndarray (8, 8)
        The LMI stage's terminal weight.
    with_O : bool
        Compute the polytope O (LPs; about 10 ms with DAQP).
    lp_solver : LPSolver
        LP back end of O (:func:`~pamcert.certificate.invariance.daqp_lp` by default).

    Returns
    -------
    (LocalBoundResult or None, [bound.local_invariant, bound.local])

    Checks
    ------
    ``bound.local_invariant``
        Pass when A_cl is Schur and every QP row is strictly inactive on F at both levels;
        margin: the smallest relative room of a row at the q̄ level (negative: the row is
        active). Fail names the row that becomes active; then no bound is claimed.
    ``bound.local``
        ``requirements.tracking_error_max`` against the settled-reference bound of
        |θ − v1| (q̄_ss), ``requirements.tracking_error_max_moving`` against the
        any-reference bound (q̄); pass below, fail above, with both numbers; margin: the
        smallest (requirement − bound)/requirement. Without a requirement the bounds are
        compared with s̄1 (pass below, warn above). Skip when the invariance fails.
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    data, law, rows, levels = local_bound_inputs(design, model, tightening, terminal, P)
    timings["qp_and_law"] = time.perf_counter() - t0
    s3_max = float(model.w_max + float(design.constraints.eps_max[2]))
    recon = design.mpc.initial_state == "reconstructed"
    if recon and tightening.dd_max is not None and not {3, 4} <= set(law.ignored_parameters):
        msg = ("not computed: with Δd the reconstructed eps2(i), eps3(i) differ from the true "
               "ones and the unconstrained law uses them, so the loop is not linear in x")
        return None, [Check("bound.local_invariant", "skip", None, msg,
                            key="mpc.initial_state"),
                      Check("bound.local", "skip", None, msg, key="mpc.initial_state")]
    out: dict[str, LevelBound] = {}
    for name, (dist, assumption) in levels.items():
        t1 = time.perf_counter()
        # the Raković form is a comparison: reported at the q̄ level only
        lv = level_bound(law, rows, dist, s3_max=s3_max, label=name,
                         with_rakovic=name == "q_max")
        out[name] = dataclasses.replace(lv, assumption=assumption)
        timings[name] = time.perf_counter() - t1
    poly = None
    if with_O and law.spectral_radius < 1.0:
        t2 = time.perf_counter()
        H, h, names = rows.one_sided(s3_max)
        poly = maximal_rpi(law.A_cl, levels["q_max"][0], H, h, names=names, lp_solver=lp_solver)
        timings["O"] = time.perf_counter() - t2
    q_ss = float(levels["q_ss"][0][0].w_max[0])
    res = LocalBoundResult(law=law, rows=rows, levels=out, q_max=float(tightening.q_max),
                           q_ss=q_ss, s3_max=s3_max, polytope=poly,
                           s1_max=float(design.constraints.s1_max), timings=timings)
    return res, [_invariant_check(res), _local_check(res, design)]


def _deg(x: float) -> str:
    return f"{x:.4g} rad ({math.degrees(x):.4g} deg)"


def _invariant_check(r: LocalBoundResult) -> Check:
    rho = r.law.spectral_radius
    key = "gains"
    if not rho < 1.0:
        return Check("bound.local_invariant", "fail", float(1.0 - rho),
                     f"the unconstrained MPC loop is not stable: rho(A_cl) = {rho:.6g} >= 1, "
                     f"so there is no minimal RPI set and no local bound; change the gains or "
                     f"the weights Q, R", key=key)
    lv = r.levels["q_max"]
    k, name, room, rel = lv.tightest_row()
    o = r.polytope
    o_txt = ("" if o is None else
             f"; O (maximal RPI subset of the inactive-row region, the simulation's membership "
             f"test) {o.status} after {o.iterations} iterations, {len(o.g)} rows")
    if r.invariant:
        ka, na, rooma, rela = lv.tightest_row(absolute=True)
        return Check("bound.local_invariant", "pass", float(rel),
                     f"rho(A_cl) = {rho:.6g}; every QP row is inactive on F at both "
                     f"disturbance levels, so F is invariant for the constrained MPC loop; "
                     f"tightest row {name}: room {room:.4g} ({100 * rel:.3g} % of its bound), "
                     f"smallest absolute room {rooma:.4g} on {na}; disturbances may grow by "
                     f"{lv.rows.scale_margin:.4g}x before a row becomes active{o_txt}", key=key)
    bad = next(n for n in LEVELS if not r.levels[n].invariant)
    lb = r.levels[bad]
    kb, nb, roomb, relb = lb.tightest_row()
    active = [lb.row_names[i] for i in np.flatnonzero(~lb.rows.inactive)]
    more = f" (and {len(active) - 1} more)" if len(active) > 1 else ""
    return Check("bound.local_invariant", "fail", float(rel),
                 f"at the {bad} level row {nb} becomes active on F: its supremum on F exceeds "
                 f"its bound by {-roomb:.4g} ({-100 * relb:.3g} %){more}; F is not invariant "
                 f"for the constrained MPC and no local bound is claimed at that level; the "
                 f"disturbance would have to shrink by {1 / max(lb.rows.scale_margin, 1e-300):.3g}x"
                 f" (smaller q_max: td.r or T), or loosen that constraint", key=key)


def _local_check(r: LocalBoundResult, design: Design) -> Check:
    if not r.invariant:
        return Check("bound.local", "skip", None,
                     "no local tracking-error bound claimed: bound.local_invariant fails",
                     key="requirements.tracking_error_max")
    b_ss = r.levels["q_ss"].tracking["theta-v1"]
    b_mv = r.levels["q_max"].tracking["theta-v1"]
    req = design.requirements
    both = (f"|theta - v1| <= {_deg(b_ss)} for a settled step reference (q_ss = "
            f"{r.q_ss:.4g}), <= {_deg(b_mv)} for any reference (q_max = {r.q_max:.4g})")
    compared = []
    if req.tracking_error_max is not None:
        compared.append(("requirements.tracking_error_max", req.tracking_error_max, b_ss,
                         "settled-reference"))
    moving = getattr(req, "tracking_error_max_moving", None)
    if moving is not None:
        compared.append(("requirements.tracking_error_max_moving", moving, b_mv,
                         "any-reference"))
    if not compared:
        s1 = r.s1_max
        margin = (s1 - max(b_ss, b_mv)) / s1
        if margin > 0:
            return Check("bound.local", "pass", margin,
                         f"{both}: both below s1_max = {_deg(s1)}; no "
                         f"requirements.tracking_error_max given", key="requirements")
        return Check("bound.local", "warn", margin,
                     f"{both}: above s1_max = {_deg(s1)} (the state constraints already say "
                     f"more); no requirements.tracking_error_max given", key="requirements")
    margin = min((lim - b) / lim for _, lim, b, _ in compared)
    parts = [f"{kind} bound {b:.4g} {'<=' if b <= lim else '>'} {key} = {lim:.4g}"
             for key, lim, b, kind in compared]
    worst_key = min(compared, key=lambda c: (c[1] - c[2]) / c[1])[0]
    if margin >= 0:
        return Check("bound.local", "pass", margin, f"{both}; " + "; ".join(parts),
                     key=worst_key)
    return Check("bound.local", "fail", margin,
                 f"{both}; " + "; ".join(parts) + ": the certified local bound is above the "
                 "requirement (faster tracking gains k, a smaller td.r for the moving "
                 "reference, or a looser requirement)", key=worst_key)


def transient_bounds(result: LocalBoundResult, quantities: Sequence[str] | None = None, *,
                     max_horizon: int = 400, rtol: float = 1e-3,
                     lp_solver: LPSolver | None = daqp_lp) -> dict[str, Array]:
    """B_k ≥ |quantity(j+k)| for a trajectory of the MPC loop that is in O at step j.

    b_k = max_{x∈O} |g A_cl^k x| + h_{F_k}(g) (as
    :func:`~pamcert.certificate.invariance.transient_bound`) bounds |g x(j+k)|; since every
    later state is in O as well, b_{k'} applied from step j + k − k' bounds it too, so
    B_k = min_{k'≤k} b_{k'} (nonincreasing).
    The array stops at the first K where b_K ≤ (1 + rtol) h_F(g) or at ``max_horizon``;
    B_K holds for every k ≥ K.

    Returns
    -------
    dict of str to ndarray (K+1,)
        Per quantity (default: every :data:`TRACKING_DIRECTIONS`).
    """
    o = result.polytope
    if o is None or o.status != "converged":
        raise ValueError("O is not available (not computed or not converged)")
    lv = result.levels["q_max"]
    dirs = tracking_directions(result.law.n_x, quantities)
    out = {}
    for name, g in dirs.items():
        b = transient_bound(o, result.law.A_cl, lv.disturbances, g, max_horizon,
                            lp_solver=lp_solver, stop_below=lv.tracking[name] * (1.0 + rtol))
        out[name] = np.minimum.accumulate(b)
    return out
