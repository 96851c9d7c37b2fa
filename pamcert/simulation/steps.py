"""How many sampling periods a run of a given duration has: one rule for the run and the budget.

A scenario of duration D at sampling period T simulates the steps i = 0, …, n − 1 (t_i = iT)
with n = :func:`steps_of` (D, T): D/T rounded half up to a whole number of steps, at least one.
The division is allowed a relative float error of 1e-9 before rounding, so that a duration
written as a whole or half multiple of T (0.3 s at 0.1 s, 0.015 s at 10 ms) counts the steps
it means even when D/T comes out as 2.9999999999999996 or 1.4999999999999998.

The simulation budget (:func:`pamcert.pipeline.simulation_steps`) counts with the same rule,
so the steps budgeted are the steps run.
"""

from __future__ import annotations

import math

__all__ = ["STEP_TOLERANCE", "steps_of"]

STEP_TOLERANCE = 1e-9
"""Relative float error of D/T accepted before rounding half up."""


def steps_of(duration: float, T: float) -> int:
    """The number of closed-loop steps of a run of ``duration`` seconds at period ``T``.

    Parameters
    ----------
    duration : float
        Run length [s], > 0.
    T : float
        Sampling period [s], > 0.

    Returns
    -------
    int
        ``max(1, floor(x + 1/2 + 1e-9 max(1, x)))`` with ``x = duration / T``.

    Examples
    --------
    >>> steps_of(0.014, 0.01), steps_of(0.015, 0.01), steps_of(0.3, 0.1), steps_of(1e-4, 0.01)
    (1, 2, 3, 1)
    """
    x = duration / T
    return max(1, math.floor(x + 0.5 + STEP_TOLERANCE * max(1.0, x)))
