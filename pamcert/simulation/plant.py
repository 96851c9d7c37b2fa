"""The simulated plants: eq. (1), eq. (37) and the Euler design model (3) (docs/derivation.md §1).

    model1 :  θ'' = b0 u − b1 θ + w_d,   w_d = kw θ² u − (g/l̃) sin θ                    (1)
    model37:  θ'' = b0 u − b1 θ + w_d,   w_d = kw θ² u − (g/l̃) sin θ + d(t) + f(θ, θ')  (37)
    design :  s1(i+1) = s1 + T s2,  s2(i+1) = −T b1 s1 + s2 + T b0 u + T w_d(i)         (3)

The formulas (coefficients, w_d, the right-hand side) are :mod:`pamcert.plant`'s; this module
integrates them. The continuous models are integrated with classical RK4 over each sampling
period with a fixed number of substeps, the input held constant over the period (zero-order
hold). The input is saturated at ±ū *in the plant*; the caller records every saturation as a
constraint violation.
The ``design`` plant accepts d and f too (then it is the Euler model of (37)); ``model1``
does not.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from pamcert.design.expr import Expression
from pamcert.errors import DesignFileError
from pamcert.plant import (
    Coefficients,
    acceleration_fn,
    lumped_disturbance_fn,
    period_stepper,
)

__all__ = ["PLANT_KINDS", "HasCoefficients", "PlantDiverged", "PlantKind", "SimPlant",
           "make_plant"]

PlantKind = Literal["model1", "model37", "design"]
PLANT_KINDS: tuple[str, ...] = ("model1", "model37", "design")


class PlantDiverged(RuntimeError):
    """The simulated state left the finite numbers (the closed loop diverged)."""


@dataclass(frozen=True)
class SimPlant:
    """A plant ready to simulate, SI units, angles in radians.

    Parameters
    ----------
    kind : {"model1", "model37", "design"}
    T : float
        Sampling period [s].
    b0, b1, kw, g_over_l : float
        Coefficients of eq. (2) and g/l̃ [1/s²].
    u_max : float
        Saturation ±ū of the input in the plant.
    d, f : Expression, optional
        External disturbance d(t, θ, θ') and model uncertainty f(t, θ, θ') of eq. (37)
        [rad/s²]; multiplied by ``disturbance_scale``.
    substeps : int
        RK4 substeps per sampling period (continuous plants).
    b0_nominal, b1_nominal : float, optional
        The controller's b0, b1 when the true plant's differ (a plant drawn from
        ``[plant.range]``, docs/derivation.md §12): the lumped disturbance then contains
        (b0 − b0_nominal) u − (b1 − b1_nominal) θ. None: the same as ``b0``, ``b1``.
    """

    kind: PlantKind
    T: float
    b0: float
    b1: float
    kw: float
    g_over_l: float
    u_max: float
    d: Expression | None = None
    f: Expression | None = None
    substeps: int = 4
    disturbance_scale: float = 1.0
    path: str | None = None
    key: str | None = None
    b0_nominal: float | None = None
    b1_nominal: float | None = None

    def saturate(self, u: float) -> tuple[float, bool]:
        """The applied input clip(u, −ū, ū) and whether it was clipped."""
        if u > self.u_max:
            return self.u_max, True
        if u < -self.u_max:
            return -self.u_max, True
        return u, False

    def extra(self) -> Callable[[float, float, float], float]:
        """d + f as one callable ``(t, θ, θ') -> float`` (scaled), or a zero function."""
        fns = [e.fn for e in (self.d, self.f) if e is not None and not e.is_zero]
        scale = self.disturbance_scale
        if not fns:
            return lambda t, th, om: 0.0
        if len(fns) == 1:
            (f1,) = fns
            return lambda t, th, om: scale * f1(t, th, om)
        f1, f2 = fns
        return lambda t, th, om: scale * (f1(t, th, om) + f2(t, th, om))

    def coefficients(self) -> Coefficients:
        """The true plant's coefficients (den is not needed here: NaN)."""
        return Coefficients(b0=self.b0, b1=self.b1, kw=self.kw, g_over_l=self.g_over_l,
                            den=math.nan)

    def controller_coefficients(self) -> Coefficients | None:
        """The controller's b0, b1 when they differ from the true plant's, else None."""
        if self.b0_nominal is None and self.b1_nominal is None:
            return None
        b0n = self.b0 if self.b0_nominal is None else self.b0_nominal
        b1n = self.b1 if self.b1_nominal is None else self.b1_nominal
        return Coefficients(b0=b0n, b1=b1n, kw=self.kw, g_over_l=self.g_over_l, den=math.nan)

    def disturbance_fn(self) -> Callable[[float, float, float, float], float]:
        """The lumped disturbance w_d of eq. (2) / (37) as a fast ``(t, θ, θ', u) -> float``
        [rad/s²] (:func:`pamcert.plant.lumped_disturbance_fn`): kw θ² u − (g/l̃) sin θ
        (+ d + f, scaled), plus (b0 − b0_nominal) u − (b1 − b1_nominal) θ for a true plant that
        differs from the controller's model."""
        return lumped_disturbance_fn(self.coefficients(), self.controller_coefficients(),
                                     self.extra())

    def disturbance(self, t: float, theta: float, omega: float, u: float) -> float:
        """The lumped disturbance w_d of eq. (2) / (37) [rad/s²] at one instant and input."""
        return self.disturbance_fn()(t, theta, omega, u)

    def stepper(self, *, reference: bool = False
                ) -> Callable[[float, float, float, float], tuple[float, float]]:
        """A fast ``step(t, θ, θ', u_applied) -> (θ⁺, θ'⁺)`` over one period.

        Raises
        ------
        PlantDiverged
            The state after the step is not finite (the message gives t and the state).
        DesignFileError
            d or f evaluated to a non-finite number at a finite state.
        """
        T = self.T
        isfinite = math.isfinite
        w_d = self.disturbance_fn()

        def diagnose(t: float, th: float, om: float) -> None:
            for name, e in (("d", self.d), ("f", self.f)):
                if e is None:
                    continue
                v = e(t, th, om)
                if not isfinite(v):
                    key = f"{self.key}.{name}" if self.key else name
                    raise DesignFileError(
                        f"expression {e.source!r} is not finite ({v}) at t = {t:.6g} s, "
                        f"theta = {th:.6g} rad, omega = {om:.6g} rad/s", path=self.path, key=key)
            raise PlantDiverged(f"plant state not finite after the step from t = {t:.6g} s "
                                f"(theta = {th:.6g} rad, omega = {om:.6g} rad/s)")

        if self.kind == "design":
            nominal = self.controller_coefficients() or self.coefficients()
            b0n, b1n = nominal.b0, nominal.b1

            def step_euler(t: float, th: float, om: float, u: float) -> tuple[float, float]:
                th1 = th + T * om
                om1 = -T * b1n * th + om + T * b0n * u + T * w_d(t, th, om, u)
                if not (isfinite(th1) and isfinite(om1)):
                    diagnose(t, th, om)
                return th1, om1

            return step_euler

        fns = [e for e in (self.d, self.f) if e is not None and not e.is_zero]
        if reference:
            return _reference_rk4(self, diagnose)
        return period_stepper(self.coefficients(), T, self.substeps,
                              self.extra() if fns else None, diagnose)

    def reference_stepper(self) -> Callable[[float, float, float, float], tuple[float, float]]:
        """:meth:`stepper` written plainly: RK4 calling :func:`pamcert.plant.acceleration_fn`
        once per evaluation (slower; the same numbers, for the tests and the benchmark)."""
        return self.stepper(reference=True)


def _reference_rk4(plant: SimPlant, diagnose: Callable[[float, float, float], None]
                   ) -> Callable[[float, float, float, float], tuple[float, float]]:
    T, n, isfinite = plant.T, int(plant.substeps), math.isfinite
    h = T / n
    h2 = 0.5 * h
    h6 = h / 6.0
    fns = [e for e in (plant.d, plant.f) if e is not None and not e.is_zero]
    acc = acceleration_fn(plant.coefficients(), plant.extra() if fns else None)

    def step_rk4(t: float, th: float, om: float, u: float) -> tuple[float, float]:
        th0, om0, t0 = th, om, t
        for k in range(n):
            tk = t0 + k * h
            a1 = acc(tk, th, om, u)
            th2, om2 = th + h2 * om, om + h2 * a1
            a2 = acc(tk + h2, th2, om2, u)
            th3, om3 = th + h2 * om2, om + h2 * a2
            a3 = acc(tk + h2, th3, om3, u)
            th4, om4 = th + h * om3, om + h * a3
            a4 = acc(tk + h, th4, om4, u)
            th = th + h6 * (om + 2.0 * om2 + 2.0 * om3 + om4)
            om = om + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        if not (isfinite(th) and isfinite(om)):
            diagnose(t0, th0, om0)
        return th, om

    return step_rk4


class HasCoefficients(Protocol):
    """b0, b1, kw, g/l̃ of eq. (2): :class:`pamcert.plant.Coefficients` or the model's
    :class:`pamcert.model.PlantCoefficients`."""

    b0: float
    b1: float
    kw: float
    g_over_l: float


def make_plant(kind: str, *, T: float, true: HasCoefficients, u_max: float,
               d: Expression | None = None, f: Expression | None = None,
               substeps: int = 4, disturbance_scale: float = 1.0, path: str | None = None,
               key: str | None = None, nominal: HasCoefficients | None = None) -> SimPlant:
    """Build a :class:`SimPlant`, checking that the kind and the disturbance terms fit.

    Parameters
    ----------
    kind : {"model1", "model37", "design"}
    T, u_max, d, f, substeps, disturbance_scale
        As the attributes of :class:`SimPlant`.
    true : Coefficients
        The simulated plant's b0, b1, kw, g/l̃.
    nominal : Coefficients, optional
        The controller's, when the simulated plant differs from it (the lumped disturbance
        then carries the mismatch in b0 and b1); None: the same as ``true``.
    path, key : str, optional
        Design file and key of the scenario, for the error messages.

    Returns
    -------
    SimPlant

    Raises
    ------
    DesignFileError
        An unknown kind, d or f on ``model1``, or fewer than one substep.

    Examples
    --------
    >>> from pamcert.plant import Coefficients
    >>> c = Coefficients(b0=0.05, b1=0.5, kw=0.0, g_over_l=0.0, den=1.0)
    >>> p = make_plant("design", T=0.01, true=c, u_max=10.0)
    >>> p.stepper()(0.0, 0.0, 0.0, 1.0)
    (0.0, 0.0005)
    """
    if kind not in PLANT_KINDS:
        raise DesignFileError(f"plant must be one of {', '.join(PLANT_KINDS)}, found {kind!r}",
                              path=path, key=f"{key}.plant" if key else "plant")
    if kind == "model1" and any(e is not None and not e.is_zero for e in (d, f)):
        raise DesignFileError("d and f are the disturbance terms of eq. (37): use "
                              "plant = \"model37\" (or \"design\") to give them",
                              path=path, key=f"{key}.plant" if key else "plant")
    if int(substeps) < 1:
        raise DesignFileError(f"substeps must be >= 1, found {substeps}", path=path,
                              key=f"{key}.substeps" if key else "substeps")
    return SimPlant(kind=kind, T=T, b0=float(true.b0), b1=float(true.b1), kw=float(true.kw),
                    g_over_l=float(true.g_over_l), u_max=u_max, d=d, f=f,
                    substeps=int(substeps), disturbance_scale=disturbance_scale,
                    b0_nominal=None if nominal is None else float(nominal.b0),
                    b1_nominal=None if nominal is None else float(nominal.b1),
                    path=path, key=key)
