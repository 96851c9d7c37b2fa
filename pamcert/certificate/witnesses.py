"""Witnesses: points of the design's own admissible set where a given bound is exceeded.

A bound that a design file gives (``constraints.w_max``, ``constraints.dw_max``) and that is
below the a-priori bound of :mod:`pamcert.certificate.disturbance_bounds` proves nothing by
itself: the a-priori bound is an upper bound and may be loose. A *witness* decides it: one
admissible point (true plant parameters in the declared box, |θ| ≤ θ̄, |θ'| ≤ θ̄', |u| ≤ ū,
|Δu| ≤ Δū) at which the quantity, computed directly, exceeds the given number. Then the
assumption is false on the design's own terms and its check fails, naming the point.

Candidates are the vertices of the parameter box (each monotone coefficient of
docs/derivation.md §12 has its extremes there, so the terms of the interval bound are each
maximised at a vertex), times ±ū and a grid of angles including ±θ̄ (the angle terms are not
monotone: sin θ and θ² u compete). A witness is evaluated in floating point and only counts
when it exceeds the given value by more than a relative 1e-9, far above the rounding of the
few operations involved (about 1e-15 relative), so a reported witness is never rounding; a
witness from integrating the plant (RK4, 20 substeps per period: a global error of order
(T/20)^4 times the fourth derivative, below 1e-9 rad/s for the plants here, and 1e-7 rad/s^3
after the division by T² of Δd) counts beyond a relative :data:`INTEGRATED_REL` = 1e-6.

* :func:`lumped_disturbance_witness`: |w_d| of §12 at a point (A2);
* :func:`disturbance_rate_witness`: |Δd(i)| of §13 from two periods of the true plant (RK4,
  input held), for a step of the input by at most Δū (A3);
* :func:`sampled_residual_witness`: |η1(i)| of §14 from one period of the true plant (A4).

Units: SI, angles in radians.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from pamcert.certificate.disturbance_bounds import PARAMETERS, nominal_coefficients

__all__ = [
    "EXCEEDS_REL",
    "INTEGRATED_REL",
    "Witness",
    "disturbance_rate_witness",
    "exceeds",
    "lumped_disturbance_witness",
    "parameter_vertices",
    "sampled_residual_witness",
]

EXCEEDS_REL = 1e-9
"""A witness counts when value > given·(1 + EXCEEDS_REL) (see the module docstring)."""

INTEGRATED_REL = 1e-6
"""The margin for witnesses from an integration of the plant (see the module docstring)."""

_UNITS = {"R": "m", "l": "m", "L0": "m", "b": "m", "p0": "Pa", "m": "kg", "g": "m/s^2",
          "k0": "", "N": ""}


def exceeds(value: float, given: float, rel: float = EXCEEDS_REL) -> bool:
    """Whether a witnessed ``value`` exceeds ``given`` beyond its error (relative ``rel``).

    Examples
    --------
    >>> exceeds(10.5, 10.0), exceeds(10.0 + 1e-12, 10.0)
    (True, False)
    """
    return bool(value > given * (1 + rel))


@dataclass(frozen=True)
class Witness:
    """The largest value of a quantity over the candidate points, and the point.

    Attributes
    ----------
    value : float
        |quantity| at the point.
    parameters : dict of str to float
        The ranged plant parameters at the point [SI] (empty for the nominal plant).
    state : dict of str to float
        ``theta`` [rad], ``omega`` [rad/s], ``u`` and, for Δd, ``u_next``.
    """

    value: float
    parameters: dict[str, float]
    state: dict[str, float] = field(default_factory=dict)

    def where(self) -> str:
        """``m = 0.2 kg, θ = -15°, u = 1000`` — the point, for a message."""
        parts = [f"{k} = {v:.4g}{(' ' + _UNITS[k]) if _UNITS.get(k) else ''}"
                 for k, v in self.parameters.items()]
        s = self.state
        if "theta" in s:
            parts.append(f"θ = {math.degrees(s['theta']):.4g}°")
        if s.get("omega"):
            parts.append(f"θ' = {math.degrees(s['omega']):.4g}°/s")
        if "u" in s:
            parts.append(f"u = {s['u']:.4g}")
        if "u_next" in s:
            parts.append(f"then u = {s['u_next']:.4g}")
        return ", ".join(parts)

    def to_dict(self) -> dict:
        return {"value": float(self.value), "parameters": dict(self.parameters),
                "state": dict(self.state), "where": self.where()}


def parameter_vertices(nominal: Mapping[str, float],
                       ranges: Mapping[str, tuple[float, float]] | None
                       ) -> list[tuple[dict[str, float], dict[str, float]]]:
    """Every vertex of the parameter box: (the ranged parameters, all parameters) pairs; the
    nominal point alone without ranges.

    Examples
    --------
    >>> nom = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
    >>> [v[0] for v in parameter_vertices(nom, {"m": (0.5, 2.0)})]
    [{'m': 0.5}, {'m': 2.0}]
    """
    base = {k: float(nominal[k]) for k in PARAMETERS}
    names = [k for k in PARAMETERS if ranges and k in ranges]
    out = []
    for ends in itertools.product(*[(float(ranges[k][0]), float(ranges[k][1]))
                                    for k in names]):
        ranged = dict(zip(names, ends, strict=True))
        out.append((ranged, {**base, **ranged}))
    return out


def _angles(theta_max: float, n: int = 16) -> np.ndarray:
    """±θ̄, 0 and a symmetric grid in between."""
    half = np.linspace(0.0, theta_max, n + 1)
    return np.unique(np.concatenate([-half, half]))


def lumped_disturbance_witness(nominal: Mapping[str, float],
                               ranges: Mapping[str, tuple[float, float]] | None,
                               theta_max: float, u_max: float) -> Witness:
    """The largest |w_d| = |(b0' − b0) u − (b1' − b1) θ + kw' θ² u − (g/l̃') sin θ| (§12)
    over the vertices of the parameter box, u = ±ū and angles |θ| ≤ θ̄.

    Parameters
    ----------
    nominal : mapping
        The design's plant parameters :data:`~pamcert.certificate.disturbance_bounds.PARAMETERS`
        [SI]; the controller keeps their b0, b1.
    ranges : mapping of str to (lo, hi) or None
        ``[plant.range]`` [SI].
    theta_max, u_max : float
        θ̄ [rad] and ū.

    Examples
    --------
    The nominal plant at θ̄ = 15°, ū = 1000 reaches the §1 bound kw θ̄² ū + (g/l̃) sin θ̄ at
    θ = −15°, u = 1000:

    >>> nom = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
    >>> w = lumped_disturbance_witness(nom, None, math.radians(15), 1000.0)
    >>> round(w.value, 4), w.where()
    (9.0229, 'θ = -15°, u = 1000')
    """
    ctrl = nominal_coefficients(nominal)
    th = _angles(float(theta_max))
    best: Witness | None = None
    for ranged, params in parameter_vertices(nominal, ranges):
        c = nominal_coefficients(params)
        for u in (float(u_max), -float(u_max)):
            w = ((c["b0"] - ctrl["b0"]) * u - (c["b1"] - ctrl["b1"]) * th
                 + c["kw"] * th * th * u - c["g_over_l"] * np.sin(th))
            k = int(np.argmax(np.abs(w)))
            if best is None or abs(w[k]) > best.value:
                best = Witness(float(abs(w[k])), ranged, {"theta": float(th[k]), "u": u})
    assert best is not None  # at least the nominal vertex
    return best


def _rk4_period(c: Mapping[str, float], th: float, om: float, u: float, T: float,
                substeps: int = 20) -> tuple[float, float]:
    """(θ, θ') after one period of θ'' = b0' u − b1' θ + kw' θ² u − (g/l̃') sin θ, u held."""
    b0, b1, kw, gl = c["b0"], c["b1"], c["kw"], c["g_over_l"]

    def acc(x: float) -> float:
        return b0 * u - b1 * x + kw * x * x * u - gl * math.sin(x)

    h = T / substeps
    for _ in range(substeps):
        a1 = acc(th)
        a2 = acc(th + 0.5 * h * om)
        a3 = acc(th + 0.5 * h * (om + 0.5 * h * a1))
        a4 = acc(th + h * (om + 0.5 * h * a2))
        th, om = (th + h * om + h * h / 6.0 * (a1 + a2 + a3),
                  om + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))
    return th, om


def _starts(theta_max: float, omega_max: float) -> list[tuple[float, float]]:
    fr = (1.0, 0.9, 0.5, 0.0)
    return [(s * a * theta_max, r * omega_max) for a in fr for s in (-1.0, 1.0)
            for r in (-0.5, 0.0, 0.5)]


def disturbance_rate_witness(nominal: Mapping[str, float],
                             ranges: Mapping[str, tuple[float, float]] | None,
                             theta_max: float, omega_max: float, u_max: float, T: float,
                             du_max: float) -> Witness | None:
    """The largest |Δd(i)| = |w(i+1) − w(i)|/T over two periods of the true plant (§13), with
    w(i) = (s2(i+1) − s2(i))/T + b1 s1(i) − b0 u(i) (the controller's b0, b1), from states
    inside the plant box, inputs |u| ≤ ū and an input step |u(i+1) − u(i)| ≤ Δū.

    A candidate counts only when the three samples it passes through stay in the plant box
    (|θ| ≤ θ̄, |θ'| ≤ θ̄'), so the point is admissible. None when no candidate does.

    Examples
    --------
    The nominal plant with Δū = 2ū: the full input swing at the edge of the box, below the
    a-priori bound of §13 (173.3 rad/s³ for this box):

    >>> nom = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
    >>> w = disturbance_rate_witness(nom, None, math.radians(15), math.radians(90), 1000.0,
    ...                              0.01, 2000.0)
    >>> round(w.value, 1), w.where()
    (142.6, "θ = -15°, θ' = 45°/s, u = 1000, then u = -1000")
    """
    ctrl = nominal_coefficients(nominal)
    b0n, b1n = ctrl["b0"], ctrl["b1"]
    tol = 1 + 1e-12
    best: Witness | None = None
    u_max, du_max = float(u_max), float(du_max)
    pairs = []
    for ua in (-u_max, u_max, 0.0):
        for sign in (-1.0, 1.0):
            ub = min(max(ua + sign * du_max, -u_max), u_max)
            if ub != ua:
                pairs.append((ua, ub))
    for ranged, params in parameter_vertices(nominal, ranges):
        c = nominal_coefficients(params)
        for th0, om0 in _starts(theta_max, omega_max):
            for ua, ub in pairs:
                th1, om1 = _rk4_period(c, th0, om0, ua, T)
                th2, om2 = _rk4_period(c, th1, om1, ub, T)
                if max(abs(th1), abs(th2)) > theta_max * tol \
                        or max(abs(om1), abs(om2)) > omega_max * tol:
                    continue
                w0 = (om1 - om0) / T + b1n * th0 - b0n * ua
                w1 = (om2 - om1) / T + b1n * th1 - b0n * ub
                dd = abs(w1 - w0) / T
                if best is None or dd > best.value:
                    best = Witness(dd, ranged, {"theta": th0, "omega": om0, "u": ua,
                                                "u_next": ub})
    return best


def sampled_residual_witness(nominal: Mapping[str, float],
                             ranges: Mapping[str, tuple[float, float]] | None,
                             theta_max: float, omega_max: float, u_max: float,
                             T: float) -> Witness | None:
    """The largest |η1(i)| = |(θ(i+1) − θ(i))/T − θ'(i)| over one period of the true plant
    (§14) from states inside the plant box with |u| ≤ ū (a candidate counts when the next
    sample stays in the box). None when no candidate does.

    Examples
    --------
    >>> nom = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
    >>> w = sampled_residual_witness(nom, None, math.radians(15), math.radians(90), 1000.0,
    ...                              0.01)
    >>> 0.25 < w.value <= 0.3
    True
    """
    tol = 1 + 1e-12
    best: Witness | None = None
    for ranged, params in parameter_vertices(nominal, ranges):
        c = nominal_coefficients(params)
        for th0, om0 in _starts(theta_max, omega_max):
            for u in (-float(u_max), float(u_max)):
                th1, om1 = _rk4_period(c, th0, om0, u, T)
                if abs(th1) > theta_max * tol or abs(om1) > omega_max * tol:
                    continue
                eta = abs((th1 - th0) / T - om0)
                if best is None or eta > best.value:
                    best = Witness(eta, ranged, {"theta": th0, "omega": om0, "u": u})
    return best
