"""The plant of eqs. (1), (2) and (37): one object for its formulas (docs/derivation.md §1, §12).

    θ'' = b0 u − b1 θ + w_d,   w_d = kw θ² u − (g/l̃) sin θ [+ d(t) + f(θ, θ')]       (2), (37)
    den = π N² m l̃²,  b0 = R̃ k0 (3 L0² − b²)/(2 den),  b1 = 3 R̃² L0 p0/den,  kw = 3 R̃³ k0/(2 den)

Everything that needs the plant's physics takes it from here: the design model (b0, b1, kw and
the model's w̄d), the a-priori bounds of the assumption ledger (the same formulas evaluated in
outward-rounded :class:`~pamcert.intervals.Interval` arithmetic over ``[plant.range]``), the
bandwidth map of the design loader (b0) and the simulator (the lumped disturbance and the
continuous right-hand side it integrates). A new plant model changes this module only.

When the true plant differs from the controller's (a plant drawn from ``[plant.range]``), the
controller keeps the nominal b0, b1 and the lumped disturbance it sees is

    w = (b0' − b0) u − (b1' − b1) θ + kw' θ² u − (g/l̃') sin θ [+ d + f]

with primes on the true plant's coefficients; with the nominal plant it is w_d of (2).

This module sits below the design layer (it reads plant parameters by attribute or key, never a
design type), so the loader can use b0 for the bandwidth map. Units: SI, angles in radians.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any, Protocol, TypeVar

from pamcert.intervals import PI, Interval

__all__ = [
    "COEFFICIENTS",
    "PARAMETERS",
    "Coefficients",
    "PlantModel",
    "acceleration_fn",
    "acceleration_terms",
    "acceleration_theta_slope",
    "coefficient_intervals",
    "coefficients",
    "disturbance_terms",
    "lumped_disturbance",
    "lumped_disturbance_fn",
    "period_stepper",
]

PARAMETERS: tuple[str, ...] = ("R", "l", "L0", "b", "p0", "m", "g", "k0", "N")
"""Plant parameters of eq. (1), SI (docs/derivation.md §1): R̃, l̃, L0, b, p0 [Pa], m, g, k0, N."""

COEFFICIENTS: tuple[str, ...] = ("b0", "b1", "kw", "g_over_l", "den")
"""The coefficients of eq. (2) and their common denominator, in this order."""

Num = TypeVar("Num", float, Interval)
Extra = Callable[[float, float, float], float]
"""d + f of eq. (37) as ``(t, θ, θ') -> float`` [rad/s²]."""


class _HasPlantParameters(Protocol):
    R: float
    l: float  # noqa: E741 - the paper's name
    L0: float
    b: float
    p0: float
    m: float
    g: float
    k0: float
    N: int


# ----------------------------------------------------------------------------------------------
# The coefficient formulas (the only place they are written)
# ----------------------------------------------------------------------------------------------

def _formulas(p: Mapping[str, Num], pi: Num | float, sqr: Callable[[Num], Num],
              cube: Callable[[Num], Num]) -> dict[str, Num]:
    """b0, b1, kw, g/l̃, den of eq. (2) in the arithmetic of the operands (float or Interval)."""
    den = pi * sqr(p["N"]) * p["m"] * sqr(p["l"])
    geom = 3 * sqr(p["L0"]) - sqr(p["b"])
    return {
        "b0": p["R"] * p["k0"] * geom / (2 * den),
        "b1": 3 * sqr(p["R"]) * p["L0"] * p["p0"] / den,
        "kw": 3 * cube(p["R"]) * p["k0"] / (2 * den),
        "g_over_l": p["g"] / p["l"],
        "den": den,
        "geom": geom,
    }


@dataclass(frozen=True)
class Coefficients:
    """b0, b1, kw, g/l̃ of eq. (2) [1/s², 1/s², 1/(rad² s²), 1/s²] and den = π N² m l̃²."""

    b0: float
    b1: float
    kw: float
    g_over_l: float
    den: float

    def as_dict(self) -> dict[str, float]:
        """The coefficients keyed by :data:`COEFFICIENTS`."""
        return {k: getattr(self, k) for k in COEFFICIENTS}

    def model_disturbance_bound(self, s1_max: float, u_max: float) -> float:
        """w̄d = kw s̄1² ū + (g/l̃) sin(min(s̄1, π/2)) ≥ |w_d| for |θ| ≤ s̄1, |u| ≤ ū (§1).

        The plain double evaluation of the nominal plant; the rigorous version over a box is
        :func:`disturbance_terms`.
        """
        return (self.kw * s1_max**2 * u_max
                + self.g_over_l * math.sin(min(s1_max, math.pi / 2)))


def _parameter_values(parameters: Mapping[str, float] | _HasPlantParameters) -> dict[str, Any]:
    if isinstance(parameters, Mapping):
        return {k: parameters[k] for k in PARAMETERS}
    return {k: getattr(parameters, k) for k in PARAMETERS}


def coefficients(parameters: Mapping[str, float] | _HasPlantParameters) -> Coefficients:
    """The coefficients of eq. (2) in double arithmetic (the controller's values).

    Parameters
    ----------
    parameters : mapping or object
        The plant parameters :data:`PARAMETERS` [SI], by key or by attribute.

    Examples
    --------
    >>> c = coefficients(dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8,
    ...                       k0=100.0, N=8))
    >>> round(c.b0, 7), round(c.b1, 6), round(c.kw, 8)
    (0.0497359, 0.497359, 0.00828932)
    """
    f = _formulas(_parameter_values(parameters), math.pi, lambda x: x**2, lambda x: x**3)
    return Coefficients(**{k: f[k] for k in COEFFICIENTS})


def _param_interval(name: str, nominal: Mapping[str, float],
                    ranges: Mapping[str, tuple[float, float]] | None) -> Interval:
    if ranges is not None and name in ranges:
        lo, hi = ranges[name]
        iv = Interval(float(lo), float(hi))
    else:
        if name not in nominal:
            raise KeyError(f"plant parameter {name!r} missing from nominal")
        iv = Interval.point(float(nominal[name]))
    if iv.lo <= 0.0:
        raise ValueError(f"plant parameter {name} must be positive over its range, got {iv}")
    return iv


def coefficient_intervals(nominal: Mapping[str, float],
                          ranges: Mapping[str, tuple[float, float]] | None = None
                          ) -> dict[str, Interval]:
    """Rigorous enclosures of b0, b1, kw, g/l̃, den over a box of plant parameters.

    The formulas of :func:`coefficients` in outward-rounded interval arithmetic. Each
    parameter occurs once per expression, so the interval value is the exact range, widened
    only by the outward rounding.

    Parameters
    ----------
    nominal : mapping
        Values of :data:`PARAMETERS` (floats, taken as exact). A parameter without a range is
        the point of its nominal value.
    ranges : mapping of str to (lo, hi), optional
        Parameter ranges [SI]; keys from :data:`PARAMETERS`.

    Returns
    -------
    dict of str to Interval
        Keys :data:`COEFFICIENTS`.

    Raises
    ------
    ValueError
        A parameter range is not positive, or 3 L0² − b² is not positive on the box.
    KeyError
        Unknown range key, or missing nominal parameter.
    """
    if ranges is not None:
        unknown = set(ranges) - set(PARAMETERS)
        if unknown:
            raise KeyError(f"unknown plant parameter(s) {sorted(unknown)}; "
                           f"expected some of {PARAMETERS}")
    P = {k: _param_interval(k, nominal, ranges) for k in PARAMETERS}
    f = _formulas(P, PI, Interval.sqr, lambda x: x**3)
    if f["geom"].lo <= 0.0:
        raise ValueError(f"3 L0^2 - b^2 must be positive over the box, got {f['geom']}")
    return {k: f[k] for k in COEFFICIENTS}


@lru_cache(maxsize=256)
def _coefficient_box(parameters: tuple[tuple[str, float], ...],
                     ranges: tuple[tuple[str, tuple[float, float]], ...] | None
                     ) -> dict[str, Interval]:
    return coefficient_intervals(dict(parameters), None if ranges is None else dict(ranges))


# ----------------------------------------------------------------------------------------------
# The plant object
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PlantModel:
    """The plant of eq. (1): nominal parameters and the box ``[plant.range]`` around them.

    Parameters
    ----------
    parameters : dict of str to float
        The nominal parameters :data:`PARAMETERS` [SI] (the plant the controller is designed
        for).
    ranges : dict of str to (lo, hi), optional
        ``[plant.range]``: the box the true plant's parameters lie in (None: the nominal
        point).

    Examples
    --------
    >>> nom = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
    >>> plant = PlantModel(nom, {"k0": (90.0, 110.0)})
    >>> lo, hi = plant.coefficient_ranges["b0"]
    >>> round(lo / plant.nominal.b0, 6), round(hi / plant.nominal.b0, 6)
    (0.9, 1.1)
    """

    parameters: dict[str, float]
    ranges: dict[str, tuple[float, float]] | None = None

    @classmethod
    def of(cls, plant: _HasPlantParameters,
           ranges: Mapping[str, tuple[float, float]] | None = None) -> PlantModel:
        """The plant of a design's ``[plant]`` table (and ``[plant.range]``)."""
        return cls({k: float(v) for k, v in _parameter_values(plant).items()},
                   dict(ranges) if ranges else None)

    @cached_property
    def nominal(self) -> Coefficients:
        """The controller's coefficients (double arithmetic on the nominal parameters)."""
        return coefficients(self.parameters)

    @cached_property
    def coefficient_box(self) -> dict[str, Interval]:
        """Enclosures of b0, b1, kw, g/l̃, den over ``ranges`` (:func:`coefficient_intervals`).

        Memoised across instances by value: the certificate asks for the same box hundreds of
        times per design (every remainder bound of the sampled loop's local analysis).
        """
        ranges = (None if self.ranges is None else
                  tuple(sorted((k, (float(lo), float(hi))) for k, (lo, hi) in
                               self.ranges.items())))
        return dict(_coefficient_box(tuple(sorted(self.parameters.items())), ranges))

    @property
    def coefficient_ranges(self) -> dict[str, tuple[float, float]]:
        """(lo, hi) of :attr:`coefficient_box`."""
        return {k: v.as_tuple() for k, v in self.coefficient_box.items()}

    def drawn(self, overrides: Mapping[str, float]) -> Coefficients:
        """The coefficients of a true plant whose parameters ``overrides`` differ from nominal."""
        params = dict(self.parameters)
        params.update({k: float(v) for k, v in overrides.items()})
        return coefficients(params)


# ----------------------------------------------------------------------------------------------
# The lumped disturbance and the right-hand side, in doubles
# ----------------------------------------------------------------------------------------------

def lumped_disturbance_fn(true: Coefficients, controller: Coefficients | None = None,
                          extra: Extra | None = None
                          ) -> Callable[[float, float, float, float], float]:
    """The lumped disturbance as a fast ``w(t, θ, θ', u) -> float`` [rad/s²].

    w = (b0' − b0) u − (b1' − b1) θ + kw' θ² u − (g/l̃') sin θ + extra(t, θ, θ') with the true
    plant's coefficients ``true`` and the controller's ``controller`` (None: the same plant,
    then w = w_d of eq. (2) / (37)).
    """
    kw, gl, sin = true.kw, true.g_over_l, math.sin
    db0 = 0.0 if controller is None else true.b0 - controller.b0
    db1 = 0.0 if controller is None else true.b1 - controller.b1
    ex = extra if extra is not None else (lambda t, th, om: 0.0)
    if db0 == 0.0 and db1 == 0.0:
        def w_d(t: float, th: float, om: float, u: float) -> float:
            return kw * th * th * u - gl * sin(th) + ex(t, th, om)
    else:
        def w_d(t: float, th: float, om: float, u: float) -> float:
            return db0 * u - db1 * th + kw * th * th * u - gl * sin(th) + ex(t, th, om)
    return w_d


def lumped_disturbance(theta: float, u: float, true: Coefficients,
                       controller: Coefficients | None = None, extra: float = 0.0) -> float:
    """The lumped disturbance of :func:`lumped_disturbance_fn` at one instant [rad/s²]."""
    return lumped_disturbance_fn(true, controller)(0.0, theta, 0.0, u) + extra


def acceleration_fn(true: Coefficients, extra: Extra | None = None
                    ) -> Callable[[float, float, float, float], float]:
    """The continuous right-hand side θ'' = b0 u − b1 θ + kw θ² u − (g/l̃) sin θ + extra.

    Returns a fast ``(t, θ, θ', u) -> θ''`` of eq. (1) (``extra`` None) or eq. (37) (``extra``
    = d + f), with the true plant's coefficients: what the simulator integrates.
    """
    b0, b1, kw, gl, sin = true.b0, true.b1, true.kw, true.g_over_l, math.sin
    if extra is None:
        def acc(t: float, th: float, om: float, u: float) -> float:
            return b0 * u - b1 * th + kw * th * th * u - gl * sin(th)
    else:
        ex = extra

        def acc(t: float, th: float, om: float, u: float) -> float:
            return b0 * u - b1 * th + kw * th * th * u - gl * sin(th) + ex(t, th, om)
    return acc


# ----------------------------------------------------------------------------------------------
# Interval extensions over a coefficient box
# ----------------------------------------------------------------------------------------------

def _mag(x: Interval) -> Interval:
    return Interval.point(x.mag())


def disturbance_terms(box: Mapping[str, Interval], controller: Coefficients | Mapping[str, float],
                      theta: Interval, u: Interval) -> dict[str, Interval]:
    """Interval bounds on the magnitude of each term of the lumped disturbance w.

    For |θ| ≤ θ̄ (``theta`` = the point θ̄ ≤ π/2, where sin is increasing), |u| ≤ ū and true
    coefficients in ``box``: ``b0_mismatch`` max|b0' − b0| ū, ``b1_mismatch`` max|b1' − b1| θ̄,
    ``kw`` max kw' θ̄² ū, ``gravity`` max (g/l̃') sin θ̄. Their upper ends sum to w̄ ≥ |w|
    without d, f (docs/derivation.md §12).
    """
    b0c = Interval.point(float(_get(controller, "b0")))
    b1c = Interval.point(float(_get(controller, "b1")))
    return {
        "b0_mismatch": _mag(box["b0"] - b0c) * u,
        "b1_mismatch": _mag(box["b1"] - b1c) * theta,
        "kw": _mag(box["kw"]) * theta.sqr() * u,
        "gravity": _mag(box["g_over_l"]) * theta.sin(),
    }


def acceleration_terms(box: Mapping[str, Interval], theta: Interval, u: Interval
                       ) -> dict[str, Interval]:
    """Interval bounds on the magnitude of each term of θ'' = b0' u − b1' θ + w_d (without d, f).

    ``b0`` max b0' ū, ``b1`` max b1' θ̄, ``kw`` max kw' θ̄² ū, ``gravity`` max (g/l̃') sin θ̄
    (sin θ̄ ≤ 1 used beyond π/2). Their upper ends sum to a bound on |θ''| over |θ| ≤ θ̄,
    |u| ≤ ū.
    """
    sin_th = theta.sin() if theta.hi <= math.pi / 2 else Interval.point(1.0)
    return {
        "b0": _mag(box["b0"]) * u,
        "b1": _mag(box["b1"]) * theta,
        "kw": _mag(box["kw"]) * theta.sqr() * u,
        "gravity": _mag(box["g_over_l"]) * sin_th,
    }


def acceleration_theta_slope(box: Mapping[str, Interval], theta: Interval, u: Interval
                             ) -> Interval:
    """A bound on |∂θ''/∂θ| = |−b1' + 2 kw' θ u − (g/l̃') cos θ| (without f): b1' + 2 kw' θ̄ ū
    + g/l̃' (|cos| ≤ 1)."""
    return _mag(box["b1"]) + 2.0 * _mag(box["kw"]) * theta * u + _mag(box["g_over_l"])


def _get(c: Coefficients | Mapping[str, float], name: str) -> float:
    return c[name] if isinstance(c, Mapping) else getattr(c, name)


def period_stepper(true: Coefficients, T: float, substeps: int, extra: Extra | None = None,
                   on_nonfinite: Callable[[float, float, float], None] | None = None
                   ) -> Callable[[float, float, float, float], tuple[float, float]]:
    """Classical RK4 of :func:`acceleration_fn` over one period, the input held (zero-order hold).

    Returns ``step(t, θ, θ', u) -> (θ⁺, θ'⁺)`` after ``substeps`` RK4 steps of h = T/substeps.
    The right-hand side is written into the stepper (it is the closed loop's hot path; a call
    per evaluation would cost 16 calls a period): the arithmetic is :func:`acceleration_fn`'s,
    operation for operation, so the result is the same to the last bit as RK4 on that
    function. ``on_nonfinite(t, θ, θ')`` is called with the state at the start of a period that
    ends in a non-finite state (it should raise).
    """
    b0, b1, kw, gl, sin = true.b0, true.b1, true.kw, true.g_over_l, math.sin
    isfinite = math.isfinite
    n = int(substeps)
    h = T / n
    h2 = 0.5 * h
    h6 = h / 6.0
    ex = extra

    def bad(t: float, th: float, om: float) -> None:
        if on_nonfinite is not None:
            on_nonfinite(t, th, om)

    if ex is None:
        def step(t: float, th: float, om: float, u: float) -> tuple[float, float]:
            th0, om0 = th, om
            b0u = b0 * u
            for _ in range(n):
                a1 = b0u - b1 * th + kw * th * th * u - gl * sin(th)
                th2, om2 = th + h2 * om, om + h2 * a1
                a2 = b0u - b1 * th2 + kw * th2 * th2 * u - gl * sin(th2)
                th3, om3 = th + h2 * om2, om + h2 * a2
                a3 = b0u - b1 * th3 + kw * th3 * th3 * u - gl * sin(th3)
                th4, om4 = th + h * om3, om + h * a3
                a4 = b0u - b1 * th4 + kw * th4 * th4 * u - gl * sin(th4)
                th = th + h6 * (om + 2.0 * om2 + 2.0 * om3 + om4)
                om = om + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            if not (isfinite(th) and isfinite(om)):
                bad(t, th0, om0)
            return th, om

        return step

    def step_extra(t: float, th: float, om: float, u: float) -> tuple[float, float]:
        th0, om0, t0 = th, om, t
        b0u = b0 * u
        for k in range(n):
            tk = t0 + k * h
            tm = tk + h2
            a1 = b0u - b1 * th + kw * th * th * u - gl * sin(th) + ex(tk, th, om)
            th2, om2 = th + h2 * om, om + h2 * a1
            a2 = b0u - b1 * th2 + kw * th2 * th2 * u - gl * sin(th2) + ex(tm, th2, om2)
            th3, om3 = th + h2 * om2, om + h2 * a2
            a3 = b0u - b1 * th3 + kw * th3 * th3 * u - gl * sin(th3) + ex(tm, th3, om3)
            th4, om4 = th + h * om3, om + h * a3
            a4 = (b0u - b1 * th4 + kw * th4 * th4 * u - gl * sin(th4)
                  + ex(tk + h, th4, om4))
            th = th + h6 * (om + 2.0 * om2 + 2.0 * om3 + om4)
            om = om + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if not (isfinite(th) and isfinite(om)):
            bad(t0, th0, om0)
        return th, om

    return step_extra
