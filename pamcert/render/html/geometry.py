"""Polytope geometry by linear programming: 2-D projections of H-polytopes {z : G z ≤ g}.

The terminal sets of the certificate are polytopes in R⁸; a reviewer sees them through their
projections onto pairs of coordinates. Each vertex found is an LP optimum, so the polygon lies
inside the true projection, and equals it when every edge is confirmed as a facet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Projection", "project_polytope"]


@dataclass(frozen=True)
class Projection:
    """The projection of a polytope {z : G z ≤ g} onto two coordinates.

    Attributes
    ----------
    status : {"ok", "empty", "unbounded", "failed"}
    vertices : ndarray, shape (m, 2)
        Counter-clockwise vertices (status "ok"); each is the projection of an LP optimum,
        so the polygon lies inside the true projection, and it equals it when ``exact``.
    exact : bool
        Every edge was confirmed as a facet of the projection (see :func:`project_polytope`).
    lp_count : int
    """

    status: str
    vertices: np.ndarray
    exact: bool
    lp_count: int


class _LPStop(Exception):
    def __init__(self, status: str) -> None:
        self.status = status


def project_polytope(G: np.ndarray, g: np.ndarray, axes: tuple[int, int] = (0, 1), *,
                     max_lps: int = 160) -> Projection:
    """Projection of {z : G z ≤ g} onto coordinates ``axes``, by LPs in chosen directions.

    The support function h(d) = max{dᵀ z_axes : G z ≤ g} is evaluated (scipy HiGHS) in eight
    directions; then every edge p → q of the current polygon is tested with its outward normal
    n: if h(n) > nᵀp the optimum is a new vertex between p and q, otherwise the edge is a facet
    of the projection. This finds the exact projection with one LP per vertex and per edge
    (up to ``max_lps``; beyond that the polygon is an inner approximation, ``exact=False``).
    When the rows come in ± pairs (every terminal set here) the set is centrally symmetric and
    only the directions of a half-plane are solved; the other half is the mirror image.

    Examples
    --------
    The unit box of R³ projects onto its first two coordinates as the unit square:

    >>> G = np.vstack([np.eye(3), -np.eye(3)]); g = np.ones(6)
    >>> p = project_polytope(G, g, (0, 1))
    >>> p.status, p.exact, sorted(map(tuple, np.round(p.vertices, 9).tolist()))
    ('ok', True, [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)])
    """
    from scipy.optimize import linprog

    G = np.asarray(G, dtype=float)
    g = np.asarray(g, dtype=float)
    n = G.shape[1] if G.ndim == 2 else 0
    i, j = axes
    if G.ndim != 2 or G.shape[0] == 0:
        return Projection("unbounded", np.zeros((0, 2)), False, 0)
    count = 0

    def support(d: np.ndarray) -> np.ndarray:
        nonlocal count
        c = np.zeros(n)
        c[i], c[j] = -d[0], -d[1]
        count += 1
        res = linprog(c, A_ub=G, b_ub=g, bounds=(None, None), method="highs",
                      options={"presolve": False})  # tiny LPs: presolve only costs time
        if res.status == 2:
            raise _LPStop("empty")
        if res.status == 3:
            raise _LPStop("unbounded")
        if res.status != 0:
            raise _LPStop("failed")
        return np.array([res.x[i], res.x[j]])

    symmetric = _is_symmetric(G, g)
    try:
        if symmetric:  # h(−d) = h(d): trace the half chain P(0) … P(π) = −P(0), mirror it
            verts = [support(np.array([math.cos(a), math.sin(a)]))
                     for a in np.arange(4) * (np.pi / 4)]
            verts.append(-verts[0])
        else:
            verts = [support(np.array([math.cos(a), math.sin(a)]))
                     for a in np.arange(8) * (np.pi / 4)]
        verts = _dedupe(verts, closed=not symmetric)
        span = max(float(np.ptp(np.array(verts), axis=0).max()), 1e-300)
        tol = 1e-6 * span  # a polygon edge within 1e-6 of the span is a facet (invisible)
        final = [False] * len(verts)
        k = 0
        exact = True
        while k < (len(verts) if not symmetric else len(verts) - 1):
            if final[k]:
                k += 1
                continue
            p, q = verts[k], verts[(k + 1) % len(verts)]
            e = q - p
            length = float(np.hypot(*e))
            if length <= tol:
                final[k] = True
                k += 1
                continue
            if count >= max_lps:
                exact = False
                break
            normal = np.array([e[1], -e[0]]) / length
            x = support(normal)
            if float(normal @ x) > float(normal @ p) + tol:
                verts.insert(k + 1, x)
                final.insert(k + 1, False)
            else:
                final[k] = True
                k += 1
    except _LPStop as stop:
        return Projection(stop.status, np.zeros((0, 2)), False, count)
    if symmetric:
        verts = verts[:-1] + [-v for v in verts[:-1]]
    return Projection("ok", np.array(_dedupe(verts)), exact, count)


def _is_symmetric(G: np.ndarray, g: np.ndarray) -> bool:
    """Whether the rows come in pairs (g_k, b), (−g_k, b): then the set is centrally symmetric."""
    rows = np.hstack([G, g[:, None]]) + 0.0  # + 0.0 turns −0.0 into 0.0
    mirrored = np.hstack([-G, g[:, None]]) + 0.0
    have = {r.tobytes() for r in rows}
    return all(r.tobytes() in have for r in mirrored)


def _dedupe(points: list[np.ndarray], *, closed: bool = True) -> list[np.ndarray]:
    """Drop consecutive repeated points (cyclically when ``closed``)."""
    if not points:
        return points
    span = max(float(np.ptp(np.array(points), axis=0).max()), 1e-300)
    out: list[np.ndarray] = []
    for p in points:
        if not out or float(np.max(np.abs(p - out[-1]))) > 1e-9 * span:
            out.append(p)
    while closed and len(out) > 1 and float(np.max(np.abs(out[0] - out[-1]))) <= 1e-9 * span:
        out.pop()
    return out
