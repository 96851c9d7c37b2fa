"""Han's tracking differentiator (TD) with the nonlinear function fhan.

Derivation: docs/derivation.md §10, §2.3.

The TD turns the reference v0 into a smooth tracked signal v1 and its derivative v2:

    v1(i+1) = v1(i) + T v2(i),     v2(i+1) = v2(i) + T fhan(v1(i) − v0(i), v2(i), r_s, h0)

with r_s the speed factor [rad/s²] and h0 the filter step (the paper uses h0 = T).
"""

from __future__ import annotations

import math

__all__ = ["fhan", "td_step"]


def fhan(x1: float, x2: float, r: float, h0: float) -> float:
    """Han's time-optimal synthesis function fhan(x1, x2, r, h0) (docs/derivation.md §10).

    With x1 = v1 − v0 and x2 = v2:

        ds = x1 + h0 x2,  d = r h0,  d0 = h0 d,  a0 = √(d² + 8 r |ds|)
        a  = x2 + ds/h0                   if |ds| ≤ d0
             x2 + (a0 − d)/2 · sign(ds)   otherwise
        fhan = −r a/d if |a| ≤ d, else −r sign(a)

    Parameters
    ----------
    x1, x2 : float
        Tracking error v1 − v0 [rad] and rate v2 [rad/s].
    r : float
        Speed factor r_s > 0 [rad/s²]; |fhan| ≤ r.
    h0 : float
        Filter step h0 > 0 [s].

    Returns
    -------
    float
        The TD acceleration [rad/s²].

    Examples
    --------
    >>> fhan(0.0, 0.0, 1.0, 0.01) == 0.0   # at rest on the reference
    True
    >>> fhan(1.0, 0.0, 1.0, 0.01)   # far away: full deceleration towards v0
    -1.0
    """
    d = r * h0
    d0 = h0 * d
    ds = x1 + h0 * x2
    if abs(ds) <= d0:
        a = x2 + ds / h0
    else:
        a0 = math.sqrt(d * d + 8.0 * r * abs(ds))
        a = x2 + 0.5 * (a0 - d) * (1.0 if ds > 0 else -1.0)
    if abs(a) <= d:
        return -r * a / d
    return -r if a > 0 else r


def td_step(v1: float, v2: float, v0: float, r: float, h0: float, T: float
            ) -> tuple[float, float, float]:
    """One TD step.

    Parameters
    ----------
    v1, v2 : float
        TD state at step i [rad], [rad/s].
    v0 : float
        Reference at step i [rad].
    r, h0 : float
        Speed factor [rad/s²] and filter step [s] of :func:`fhan`.
    T : float
        Sampling period [s].

    Returns
    -------
    (v1(i+1), v2(i+1), fhan(i))

    Examples
    --------
    >>> td_step(0.0, 0.0, 1.0, 2.0, 0.01, 0.01)
    (0.0, 0.02, 2.0)
    """
    fh = fhan(v1 - v0, v2, r, h0)
    return v1 + T * v2, v2 + T * fh, fh
