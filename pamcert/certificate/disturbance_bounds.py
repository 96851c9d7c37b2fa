"""A-priori bounds behind the assumption ledger: plant coefficients over a parameter box, the
lumped disturbance w̄, the plant box θ̄, θ̄', the disturbance rate Δ̄d and the sampled-data
residual η̄1 (docs/derivation.md §11–§14).

* :func:`plant_coefficient_ranges`: rigorous ranges of b0, b1, kw, g/l̃ over a box of plant
  parameters (outward-rounded :class:`~pamcert.intervals.Interval` arithmetic);
* :func:`lumped_disturbance_bound`: w̄ of §12 (A2);
* :func:`envelope_box`, :func:`intersample_box`: θ̄, θ̄' of A1 (§11);
* :func:`disturbance_rate_bound`: Δ̄d of §13 (A3);
* :func:`sampled_residual_bound`: η̄1 of §14 (A4).

Pure functions of numbers and intervals; :mod:`pamcert.certificate.assumptions` turns them into
the ledger and its checks. Units: SI, angles in radians.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from pamcert.intervals import Interval
from pamcert.plant import (
    COEFFICIENTS,
    PARAMETERS,
    acceleration_terms,
    acceleration_theta_slope,
    coefficient_intervals,
    coefficients,
    disturbance_terms,
)

__all__ = [
    "COEFFICIENTS",
    "PARAMETERS",
    "BoundTerms",
    "IntersampleBox",
    "PlantBox",
    "disturbance_rate_bound",
    "envelope_box",
    "intersample_box",
    "lumped_disturbance_bound",
    "nominal_coefficients",
    "plant_coefficient_intervals",
    "plant_coefficient_ranges",
    "sampled_residual_bound",
]


# ----------------------------------------------------------------------------------------------
# Plant coefficients of docs/derivation.md §1 over a parameter box (formulas: pamcert.plant)
# ----------------------------------------------------------------------------------------------

def nominal_coefficients(nominal: Mapping[str, float]) -> dict[str, float]:
    """The controller's float coefficients (:func:`pamcert.plant.coefficients` as a dict).

    These are the b0, b1 the ESO and the control law use (§12: the controller keeps the
    nominal values); as doubles they are exact points for the interval arithmetic.

    Parameters
    ----------
    nominal : mapping
        The parameters :data:`PARAMETERS` [SI].

    Returns
    -------
    dict
        ``b0``, ``b1``, ``kw``, ``g_over_l``, ``den`` (floats).

    Examples
    --------
    >>> c = nominal_coefficients(dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8,
    ...                               k0=100.0, N=8))
    >>> round(c["b0"], 7), round(c["b1"], 6), round(c["kw"], 8)
    (0.0497359, 0.497359, 0.00828932)
    """
    return coefficients(nominal).as_dict()


def plant_coefficient_intervals(nominal: Mapping[str, float],
                                ranges: Mapping[str, tuple[float, float]] | None = None
                                ) -> dict[str, Interval]:
    """Rigorous enclosures of b0, b1, kw, g/l̃, den over a box of plant parameters.

    The same as :func:`pamcert.plant.coefficient_intervals` (which holds the formulas).
    """
    return coefficient_intervals(nominal, ranges)


def plant_coefficient_ranges(nominal: Mapping[str, float],
                             ranges: Mapping[str, tuple[float, float]] | None = None
                             ) -> dict[str, tuple[float, float]]:
    """(lo, hi) of b0, b1, kw, g/l̃, den over a parameter box (outward rounded).

    See :func:`plant_coefficient_intervals` (same arguments); this returns plain tuples.

    Examples
    --------
    >>> nom = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
    >>> lo, hi = plant_coefficient_ranges(nom, {"k0": (90.0, 110.0)})["b0"]
    >>> round(lo / 0.0497359197162173, 6), round(hi / 0.0497359197162173, 6)
    (0.9, 1.1)
    """
    return {k: v.as_tuple() for k, v in plant_coefficient_intervals(nominal, ranges).items()}


def _box(box: Mapping[str, Interval | tuple[float, float]]) -> dict[str, Interval]:
    out = {}
    for k in ("b0", "b1", "kw", "g_over_l"):
        if k not in box:
            raise KeyError(f"coefficient box needs {k!r}")
        v = box[k]
        out[k] = v if isinstance(v, Interval) else Interval(float(v[0]), float(v[1]))
    return out


def _nonneg(x: float, name: str) -> Interval:
    x = float(x)
    if not (x >= 0.0 and math.isfinite(x)):
        raise ValueError(f"{name} must be a finite number >= 0, got {x}")
    return Interval.point(x)


def _sum(terms: Mapping[str, Interval]) -> Interval:
    total = Interval.point(0.0)
    for v in terms.values():
        total = total + v
    return total


def _sum_upper(terms: Mapping[str, Interval]) -> float:
    return _sum(terms).hi


@dataclass(frozen=True)
class BoundTerms:
    """A rigorous upper bound and its additive terms.

    Attributes
    ----------
    total : float
        Upper bound (the outward-rounded sum of the terms' upper ends).
    terms : dict of str to float
        Upper end of each term (for the report's breakdown).
    extra : dict of str to float
        Intermediate quantities (e.g. θ̈̄ for η̄1, Δū for Δ̄d).
    """

    total: float
    terms: dict[str, float]
    extra: dict[str, float] = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------
# 2. w̄ of §12 (A2)
# ----------------------------------------------------------------------------------------------

def lumped_disturbance_bound(box: Mapping[str, Interval | tuple[float, float]],
                             controller: Mapping[str, float], theta_max: float,
                             u_max: float, *, d_max: float = 0.0, f_max: float = 0.0
                             ) -> BoundTerms:
    """w̄ ≥ |w| for the lumped disturbance of docs/derivation.md §12 (assumption A2).

    w = (b0' − b0) u − (b1' − b1) θ + kw' θ² u − (g/l̃') sin θ [+ d + f], so for |θ| ≤ θ̄ ≤ π/2,
    |u| ≤ ū and plant coefficients (b0', b1', kw', g/l̃') in the box:

        w̄ = max|b0' − b0| ū + max|b1' − b1| θ̄ + max kw' θ̄² ū + max (g/l̃') sin θ̄ [+ d̄ + f̄]

    Each maximum is the upper end of an outward-rounded interval, so w̄ is a rigorous bound.
    With a point box at the nominal values it equals w̄d = kw s̄1² ū + (g/l̃) sin s̄1 of §1 (up
    to the outward rounding, a few ulps).

    Parameters
    ----------
    box : mapping
        Ranges of ``b0``, ``b1``, ``kw``, ``g_over_l`` (:func:`plant_coefficient_ranges` or
        :func:`plant_coefficient_intervals`, or a hand-made box such as b0 ± 10 %).
    controller : mapping
        The controller's nominal ``b0`` and ``b1`` (floats; :func:`nominal_coefficients`).
    theta_max : float
        θ̄ [rad], 0 ≤ θ̄ ≤ π/2: a bound on |θ| valid where w is evaluated (continuous time if
        w is needed between samples).
    u_max : float
        ū, bound on |u|.
    d_max, f_max : float, optional
        Bounds on |d| and |f| of eq. (37) [rad/s²].

    Returns
    -------
    BoundTerms
        ``terms``: ``b0_mismatch``, ``b1_mismatch``, ``kw``, ``gravity``, ``d``, ``f``.
    """
    B = _box(box)
    th = _nonneg(theta_max, "theta_max")
    u = _nonneg(u_max, "u_max")
    if th.hi > math.pi / 2:
        raise ValueError(f"theta_max must be <= pi/2 (sin is then increasing), got {th.hi}")
    terms = {
        **disturbance_terms(B, controller, th, u),
        "d": _nonneg(d_max, "d_max"),
        "f": _nonneg(f_max, "f_max"),
    }
    return BoundTerms(total=_sum_upper(terms), terms={k: v.hi for k, v in terms.items()})


# ----------------------------------------------------------------------------------------------
# 3. The plant box A1 (§11)
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PlantBox:
    """θ̄, θ̄' implied by the certified rows and a reference envelope (assumption A1, §11).

    Attributes
    ----------
    theta_max, omega_max : float
        θ̄ = v̄1 + r̄1 + hε1 [rad] and θ̄' = v̄2 + r̄2 + hε2 [rad/s]: bounds on |θ(i)|, |θ'(i)|
        at the samples (θ = v1 − r1 + ε1 and θ' = v2 − r2 + ε2 exactly).
    s1_max, s2_max : float or None
        The design's declared box s̄1, s̄2 (None: not compared).
    angle_proved, rate_proved : bool or None
        θ̄ ≤ s̄1, θ̄' ≤ s̄2 (None without s̄).
    """

    theta_max: float
    omega_max: float
    s1_max: float | None
    s2_max: float | None
    angle_proved: bool | None
    rate_proved: bool | None

    @property
    def proved(self) -> bool | None:
        """A1 is *proved* iff both halves are (None if s̄ was not given)."""
        if self.angle_proved is None or self.rate_proved is None:
            return None
        return self.angle_proved and self.rate_proved

    @property
    def status(self) -> str:
        """'proved', 'angle proved, rate given', 'rate proved, angle given', 'given'."""
        if self.proved:
            return "proved"
        if self.angle_proved:
            return "angle proved, rate given"
        if self.rate_proved:
            return "rate proved, angle given"
        return "given"


def envelope_box(v_max: np.ndarray | tuple[float, float], r_max: np.ndarray | tuple[float, float],
                 eps_max: np.ndarray | tuple[float, ...],
                 s_max: np.ndarray | tuple[float, float] | None = None) -> PlantBox:
    """θ̄ = v̄1 + r̄1 + hε1 and θ̄' = v̄2 + r̄2 + hε2, and the 'proved' test of A1 (§11).

    Parameters
    ----------
    v_max : array_like, shape (2,)
        Reference envelope (v̄1 [rad], v̄2 [rad/s]) of the TD output: |v1| ≤ v̄1, |v2| ≤ v̄2.
    r_max : array_like, shape (2,)
        Certified tracking-error rows (r̄1, r̄2).
    eps_max : array_like, shape (≥ 2,)
        Certified ESO-error rows (hε1, hε2[, hε3]).
    s_max : array_like, shape (2,), optional
        Declared plant box (s̄1, s̄2).

    Returns
    -------
    PlantBox
        The sums are rounded upward (a rigorous bound for the given doubles).

    Examples
    --------
    >>> d = math.radians
    >>> b = envelope_box((d(8), d(28.28)), (d(5), d(50)), (d(1), d(10)), (d(15), d(30)))
    >>> round(math.degrees(b.theta_max), 6), b.angle_proved, b.rate_proved, b.status
    (14.0, True, False, 'angle proved, rate given')
    """
    v = np.asarray(v_max, dtype=float)
    r = np.asarray(r_max, dtype=float)
    e = np.asarray(eps_max, dtype=float)
    th = (Interval.point(v[0]) + Interval.point(r[0]) + Interval.point(e[0])).hi
    om = (Interval.point(v[1]) + Interval.point(r[1]) + Interval.point(e[1])).hi
    if s_max is None:
        return PlantBox(th, om, None, None, None, None)
    s = np.asarray(s_max, dtype=float)
    # Bounds written in degrees are not exact in radians: 10° + 4° + 1° summed as doubles (and
    # rounded up) may exceed the double of 15° by an ulp or two. A relative 1e-12 absorbs that
    # conversion and nothing a design could mean.
    tol = 1 + 1e-12
    return PlantBox(th, om, float(s[0]), float(s[1]), bool(th <= s[0] * tol),
                    bool(om <= s[1] * tol))


@dataclass(frozen=True)
class IntersampleBox:
    """Continuous-time bounds on |θ(t)|, |θ'(t)|, |θ''(t)|, |θ'''(t)| from sample bounds.

    Attributes
    ----------
    theta_max, omega_max : float
        Θ, Ω with |θ(t)| ≤ Θ and |θ'(t)| ≤ Ω for every t (not only at the samples).
    theta_ddot_max, jerk_max : float
        θ̈̄ ≥ |θ''(t)| and a bound on |θ'''(t)| inside each period (u is held, so θ'' is C¹
        there); ``jerk_max`` is inf when d or f is present without its rate bound.
    coarse_theta_max, coarse_omega_max : float
        The first, one-sided Taylor bounds θ̄ + T θ̄' + (T²/2) θ̈̄ and θ̄' + T θ̈̄ (§11's
        "add T·θ̈̄ to θ̄'"), from which the refinement starts.
    """

    theta_max: float
    omega_max: float
    theta_ddot_max: float
    jerk_max: float
    coarse_theta_max: float
    coarse_omega_max: float


def _theta_ddot_upper(B: dict[str, Interval], theta: float, u: Interval,
                      extra: Interval) -> float:
    """max |b0'u − b1'θ + kw'θ²u − (g/l̃')sin θ| + extra over |θ| ≤ theta, |u| ≤ ū, the box."""
    return (_sum(acceleration_terms(B, Interval.point(theta), u)) + extra).hi


def _jerk_upper(B: dict[str, Interval], theta: float, omega: float, u: Interval,
                d_rate: Interval, f_lip: Interval) -> float:
    """max |θ'''| = |(−b1' + 2 kw' θ u − (g/l̃') cos θ + f'(θ)) θ' + ḋ| with u constant."""
    th, om = Interval.point(theta), Interval.point(omega)
    return ((acceleration_theta_slope(B, th, u) + f_lip) * om + d_rate).hi


def intersample_box(theta_max: float, omega_max: float,
                    box: Mapping[str, Interval | tuple[float, float]], u_max: float, T: float,
                    *, d_max: float = 0.0, f_max: float = 0.0,
                    d_rate_max: float | None = None, f_lipschitz: float | None = None,
                    refinements: int = 3, max_iter: int = 100
                    ) -> IntersampleBox:
    """Bounds between the samples from the sample bounds θ̄, θ̄' (completes A1 of §11).

    Given |θ(iT)| ≤ θ̄ and |θ'(iT)| ≤ θ̄' at every sample, u held over each period:

    1. *Coarse (one-sided Taylor).* While |θ| ≤ Θ on the period, |θ''| ≤ θ̈̄(Θ) :=
       max b0' ū + max b1' Θ + max kw' Θ² ū + max (g/l̃') sin Θ + d̄ + f̄, so
       |θ(t)| ≤ θ̄ + T θ̄' + (T²/2) θ̈̄(Θ) and |θ'(t)| ≤ θ̄' + T θ̈̄(Θ). A Θ that the map sends
       strictly inside itself is a valid bound (first-exit-time argument: |θ| cannot reach Θ
       first at any instant of the period); it is found by fixed-point iteration.
    2. *Refinement (two-sided interpolation).* With |θ''| ≤ θ̈̄ and u constant on the whole
       period, the linear interpolation error between the two samples gives
       |θ(t)| ≤ θ̄ + (T²/8) θ̈̄ and, with |θ'''| ≤ (max b1' + 2 max kw' Θ ū + max g/l̃' + L_f) Ω
       + ḋ̄, |θ'(t)| ≤ θ̄' + (T²/8) θ'''‾. Each refinement only uses bounds already proved,
       so every iterate is valid; ``refinements`` passes are made.

    For the Table 1 plant at T = 10 ms, ū = 1000 the coarse rate bound doubles θ̄'
    (T θ̈̄ ≈ 0.59 rad/s) while the refined one adds ~0.05 %.

    Parameters
    ----------
    theta_max, omega_max : float
        Sample bounds θ̄ [rad], θ̄' [rad/s] (e.g. from :func:`envelope_box`).
    box : mapping
        Coefficient ranges (``b0``, ``b1``, ``kw``, ``g_over_l``) of the true plant.
    u_max, T : float
        ū and the sampling period [s].
    d_max, f_max : float, optional
        |d| and |f| bounds of eq. (37) [rad/s²].
    d_rate_max, f_lipschitz : float, optional
        |ḋ| bound and Lipschitz constant of f(θ), needed for the jerk bound of the rate
        refinement when d̄ > 0 or f̄ > 0 (without them the rate keeps its coarse bound).
    refinements : int
        Passes of step 2 (0: return the coarse bounds).
    max_iter : int
        Fixed-point iterations of step 1.

    Returns
    -------
    IntersampleBox

    Raises
    ------
    ValueError
        No fixed point in step 1 (period too long for the box), or Θ > π/2.
    """
    B = _box(box)
    u = _nonneg(u_max, "u_max")
    extra = _nonneg(d_max, "d_max") + _nonneg(f_max, "f_max")
    jerk_known = not ((float(d_max) > 0 and d_rate_max is None)
                      or (float(f_max) > 0 and f_lipschitz is None))
    d_rate = _nonneg(0.0 if d_rate_max is None else d_rate_max, "d_rate_max")
    f_lip = _nonneg(0.0 if f_lipschitz is None else f_lipschitz, "f_lipschitz")
    th_s, om_s = _nonneg(theta_max, "theta_max"), _nonneg(omega_max, "omega_max")
    Ti = Interval.point(float(T))
    th0 = th_s + Ti * om_s
    half_T2 = Ti.sqr() * 0.5
    eighth_T2 = Ti.sqr() * 0.125

    def coarse_map(x: float) -> float:
        return (th0 + half_T2 * _theta_ddot_upper(B, x, u, extra)).hi

    cand = th0.hi
    for _ in range(max_iter):
        nxt = coarse_map(cand)
        trial = math.nextafter(nxt * (1 + 1e-12), math.inf)
        if trial > math.pi / 2:
            raise ValueError("the inter-sample angle bound exceeds pi/2")
        if coarse_map(trial) < trial:
            break
        cand = nxt
    else:
        raise ValueError("no inter-sample fixed point found (period too long for the box?)")
    Th = trial
    acc = _theta_ddot_upper(B, Th, u, extra)
    Om = (om_s + Ti * acc).hi
    coarse = (Th, Om)
    jerk = _jerk_upper(B, Th, Om, u, d_rate, f_lip) if jerk_known else math.inf
    for _ in range(refinements):
        Th = min(Th, (th_s + eighth_T2 * acc).hi)
        acc = min(acc, _theta_ddot_upper(B, Th, u, extra))
        if jerk_known:
            jerk = min(jerk, _jerk_upper(B, Th, Om, u, d_rate, f_lip))
            Om = min(Om, (om_s + eighth_T2 * jerk).hi)
    return IntersampleBox(Th, Om, acc, jerk, *coarse)


# ----------------------------------------------------------------------------------------------
# 4. Δ̄d of §13 (A3)
# ----------------------------------------------------------------------------------------------

def disturbance_rate_bound(box: Mapping[str, Interval | tuple[float, float]],
                           controller: Mapping[str, float], theta_max: float,
                           omega_max: float, u_max: float, T: float, *,
                           du_max: float | None = None, d_rate_max: float = 0.0,
                           f_lipschitz: float = 0.0) -> BoundTerms:
    """Δ̄d ≥ |Δd(i)| for the sampled loop (docs/derivation.md §13, assumption A3).

    Derivation (done again here; it agrees with §13). With the samples s1(i) = θ(iT),
    s2(i) = θ'(iT), u held over each period, the equivalent disturbance of step i is
    w(i) = (s2(i+1) − s2(i))/T + b1 s1(i) − b0 u(i). Integrating θ'' over the period,

        w(i) = (b0' − b0) u(i) + kw' u(i) ⟨θ²⟩_i − b1' ⟨θ⟩_i + b1 θ(i) − (g/l̃') ⟨sin θ⟩_i

    with ⟨·⟩_i the mean over [iT, (i+1)T]. Hence, with Δu = u(i+1) − u(i),

        T Δd(i) = [(b0' − b0) + kw' ⟨θ²⟩_{i+1}] Δu + kw' u(i) (⟨θ²⟩_{i+1} − ⟨θ²⟩_i)
                  − b1' (⟨θ⟩_{i+1} − ⟨θ⟩_i) + b1 (θ(i+1) − θ(i)) − (g/l̃')(⟨sin θ⟩_{i+1} − ⟨sin θ⟩_i)

    and |θ(t+T) − θ(t)| ≤ T θ̄', |θ(t+T)² − θ(t)²| ≤ 2 θ̄ T θ̄', |sin a − sin b| ≤ |a − b| give

        Δ̄d = (max|b0' − b0| + max kw' θ̄²) Δū/T + 2 max kw' ū θ̄ θ̄'
             + (max b1' + b1 + max g/l̃') θ̄' [+ ḋ̄ + L_f θ̄']

    Valid when θ̄, θ̄' bound |θ(t)|, |θ'(t)| for *all* t in [iT, (i+2)T] — use
    :func:`intersample_box` for sample bounds (the difference is O(T²) here). Without an
    input-rate bound Δū = 2ū.

    Parameters
    ----------
    box : mapping
        Coefficient ranges (``b0``, ``b1``, ``kw``, ``g_over_l``) of the true plant.
    controller : mapping
        Nominal ``b0``, ``b1`` used by the ESO.
    theta_max, omega_max : float
        θ̄ [rad], θ̄' [rad/s] (continuous-time bounds).
    u_max, T : float
    du_max : float, optional
        Δū, bound on |u(i+1) − u(i)|; default 2ū.
    d_rate_max : float, optional
        ḋ̄, bound on |ḋ| of eq. (37)'s d(t) [rad/s³].
    f_lipschitz : float, optional
        L_f with |f(θa) − f(θb)| ≤ L_f |θa − θb| (f = f(θ) only) [1/s²].

    Returns
    -------
    BoundTerms
        ``terms``: ``input_rate``, ``kw_motion``, ``motion``, ``d_rate``, ``f_motion``;
        ``extra``: ``du_max``.
    """
    B = _box(box)
    th = _nonneg(theta_max, "theta_max")
    om = _nonneg(omega_max, "omega_max")
    u = _nonneg(u_max, "u_max")
    du = Interval.point(2.0) * u if du_max is None else _nonneg(du_max, "du_max")
    Ti = Interval.point(float(T))
    b0c = Interval.point(float(controller["b0"]))
    b1c = float(controller["b1"])
    kw_hi = Interval.point(B["kw"].mag())
    terms = {
        "input_rate": (Interval.point((B["b0"] - b0c).mag()) + kw_hi * th.sqr()) * du / Ti,
        "kw_motion": 2.0 * kw_hi * u * th * om,
        "motion": (Interval.point(B["b1"].mag()) + abs(b1c)
                   + Interval.point(B["g_over_l"].mag())) * om,
        "d_rate": _nonneg(d_rate_max, "d_rate_max"),
        "f_motion": _nonneg(f_lipschitz, "f_lipschitz") * om,
    }
    return BoundTerms(total=_sum_upper(terms), terms={k: v.hi for k, v in terms.items()},
                      extra={"du_max": du.hi})


# ----------------------------------------------------------------------------------------------
# 5. η̄1 of §14 (A4)
# ----------------------------------------------------------------------------------------------

def sampled_residual_bound(box: Mapping[str, Interval | tuple[float, float]], theta_max: float,
                           u_max: float, T: float, *, d_max: float = 0.0, f_max: float = 0.0,
                           w_plant_max: float | None = None) -> BoundTerms:
    """η̄1 = (T/2) θ̈̄ ≥ |η1(i)|, the s1-row residual of the sampled plant (§14, A4).

    s1(i+1) = s1(i) + T s2(i) + T η1(i), η1(i) = (1/T)∫₀ᵀ (θ'(iT+t) − θ'(iT)) dt, and
    |θ'(iT+t) − θ'(iT)| ≤ t θ̈̄ gives |η1| ≤ (T/2) θ̈̄ with

        θ̈̄ = max b0' ū + max b1' θ̄ + max kw' θ̄² ū + max (g/l̃') sin θ̄ [+ d̄ + f̄]

    (the plant's own terms; the last three are w̄_plant ≥ |kw' θ² u − (g/l̃') sin θ + d + f|).
    θ̄ must bound |θ(t)| over the period (continuous time: :func:`intersample_box`).

    docs/derivation.md §14's measured ratios (4.7×, 3.0× at T = 10 ms, …) are reproduced with
    ``w_plant_max`` = the design file's given w̄d = 10 rad/s² (θ̈̄ = 59.87); the derived
    w̄_plant = 9.023 gives θ̈̄ = 58.89 and ratios 1.6 % smaller.

    Parameters
    ----------
    box : mapping
        Coefficient ranges of the true plant.
    theta_max : float
        θ̄ [rad] ≤ π/2.
    u_max, T : float
    d_max, f_max : float, optional
    w_plant_max : float, optional
        A given bound w̄_plant (e.g. the design's w̄d) used *instead of* the derived
        kw/gravity/d/f terms (status "given" in the ledger; it must be ≥ the derived value
        for the result to be implied by the box).

    Returns
    -------
    BoundTerms
        ``total`` = η̄1 [rad/s]; ``terms`` (of θ̈̄): ``b0``, ``b1``, ``kw``, ``gravity``, ``d``,
        ``f`` (or ``w_plant`` when given); ``extra``: ``theta_ddot_max``.
    """
    B = _box(box)
    th = _nonneg(theta_max, "theta_max")
    if th.hi > math.pi / 2:
        raise ValueError(f"theta_max must be <= pi/2, got {th.hi}")
    u = _nonneg(u_max, "u_max")
    terms = {
        **acceleration_terms(B, th, u),
        "d": _nonneg(d_max, "d_max"),
        "f": _nonneg(f_max, "f_max"),
    }
    if w_plant_max is not None:
        for k in ("kw", "gravity", "d", "f"):
            del terms[k]
        terms["w_plant"] = _nonneg(w_plant_max, "w_plant_max")
    acc = _sum_upper(terms)
    eta = (Interval.point(float(T)) * 0.5 * Interval.point(acc)).hi
    return BoundTerms(total=eta, terms={k: v.hi for k, v in terms.items()},
                      extra={"theta_ddot_max": acc})
