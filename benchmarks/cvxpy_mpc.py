"""Prob 1's condensed QP as a cvxpy problem with Parameters: the closed-loop benchmark's baseline.

Not part of pamcert: only ``benchmarks/bench_closed_loop.py`` and ``tests/test_mpc.py`` use it,
to compare the direct solver loop of :class:`pamcert.simulation.mpc.MPCProblem` with the usual
cvxpy way of writing a parametric MPC.
"""

from __future__ import annotations

import numpy as np

from pamcert.simulation.mpc import NP, MPCProblem

__all__ = ["CvxpyMPC"]


class CvxpyMPC:
    """The same condensed QP as a cvxpy problem with Parameters.

    ``minimize ½HᵀP_qp H + (F p)ᵀH  s.t.  lo0 + E p ≤ A H ≤ hi0 + E p`` with p a cvxpy
    Parameter, solved with Clarabel through cvxpy (the compiled problem is cached by cvxpy
    between solves).

    Parameters
    ----------
    mpc : MPCProblem
        The problem whose data (:class:`pamcert.simulation.mpc.QPData`) is written in cvxpy.
    """

    def __init__(self, mpc: MPCProblem) -> None:
        import cvxpy as cp

        d = mpc.data
        self._p = cp.Parameter(NP)
        H = cp.Variable(mpc.n)
        cost = 0.5 * cp.quad_form(H, cp.psd_wrap(d.P_qp)) + (d.F @ self._p) @ H
        AH = d.A @ H
        fin_hi = np.flatnonzero(np.isfinite(d.hi0))
        fin_lo = np.flatnonzero(np.isfinite(d.lo0))
        cons = [AH[fin_hi] <= d.hi0[fin_hi] + d.E[fin_hi] @ self._p,
                AH[fin_lo] >= d.lo0[fin_lo] + d.E[fin_lo] @ self._p]
        self._H = H
        self._mpc = mpc
        self.problem = cp.Problem(cp.Minimize(cost), cons)

    def solve(self, x0: np.ndarray, lbar: np.ndarray, s3_hat: float
              ) -> tuple[str, np.ndarray | None]:
        """Solve for ζ̂(0) = x0, l̄ = lbar, ŝ3 = s3_hat.

        Returns
        -------
        (cvxpy status, full H or None)
        """
        self._p.value = self._mpc.parameters(x0, lbar, s3_hat)
        self.problem.solve(solver="CLARABEL")
        z = self._H.value
        return str(self.problem.status), (None if z is None
                                          else self._mpc.data.expand(np.asarray(z)))
