"""The controllers of the closed loop: RH-ESO + MPC (the paper's), ADRC and PD (§4.2).

Shared pieces (docs/derivation.md §2, §4):

- the RH-ESO (9)–(11), :func:`eso_step`, with e1 = y − ŝ1 and the decision l(i);
- the control law (25), u = k1 r1 + k2 r2 + c − ŝ3/b0 with r = (v1 − ŝ1, v2 − ŝ2);
- the reconstruction of ε2(i), ε3(i) from the measured ε1 history and the applied l's by
  rows 2–3 of the lifted model (18)–(22) with Δd = 0, :func:`reconstruct_eps`.

Every controller satisfies the :class:`Controller` protocol, and :func:`make_controller` maps
a scenario's controller name to one, once per run, so that the run loop
(:func:`pamcert.simulation.run.run_scenario`) calls ``decide`` without knowing which it is:

- :class:`RhEsoMpc` — Prob 1 solved every step (:class:`pamcert.simulation.mpc.MPCProblem`); on
  an infeasible or failed solve the shifted previous plan is used (h = 0 once it is used up, or
  when there is none) and the step is recorded with its status (:class:`QPRecords`);
- :class:`Adrc` — the same ESO and control law with l = 0 and c = 0;
- :class:`Pd` — u = k_p e + k_d ė with e = v0 − θ and ė the backward difference of e
  (e(−1) = e(0)); no observer.

Start of a run (i = 0): ε1(−1..−3) and l(−1), l(−2) do not exist. pamcert uses a *virtual
past*: l = 0 and the ESO error evolving autonomously (Δd = 0) into ε̂(0), i.e.
ε(−j) = A_e^{−j} ε̂(0) (A_e of eqs. 12–14). For ``initial_state = "oracle"`` ε̂(0) is the true
ε(0); for ``"reconstructed"`` it is [ε1(0), 0, 0] (ε1 is measured; ε2, ε3 are not). The
lifted-model rows then reproduce exactly these ε̂(0), and from i = 2 on the reconstruction uses
only measured history.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from pamcert.model import eso_error_matrix, lifted_coefficients

if TYPE_CHECKING:
    from pamcert.design.scenario import Scenario
    from pamcert.simulation.mpc import MPCProblem

__all__ = [
    "CONTROLLER_NAMES",
    "Adrc",
    "Controller",
    "Observation",
    "Pd",
    "QPRecords",
    "RhEsoMpc",
    "eso_step",
    "make_controller",
    "reconstruct_eps",
    "stack_rows",
    "virtual_history",
]

Vec3 = tuple[float, float, float]

CONTROLLER_NAMES: tuple[str, ...] = ("rh-eso-mpc", "adrc", "pd")
"""The names a scenario's ``controllers`` list may use (:func:`make_controller`)."""


def eso_step(s_hat: Vec3, e1: float, u: float, lv: Vec3, T: float, b0: float, b1: float,
             beta: Vec3) -> Vec3:
    """One RH-ESO step (9)–(11).

    Parameters
    ----------
    s_hat : (ŝ1, ŝ2, ŝ3)
        Estimates at step i.
    e1 : float
        Output error y(i) − ŝ1(i) [rad].
    u : float
        Applied (saturated) input u(i).
    lv : (l1, l2, l3)
        The decision l(i) (zero for the ADRC).
    T, b0, b1 : float
        Sampling period [s] and the coefficients of eq. (2).
    beta : (β1, β2, β3)
        Observer gains.

    Returns
    -------
    (ŝ1, ŝ2, ŝ3) at step i + 1.

    Examples
    --------
    >>> eso_step((0.0, 0.0, 0.0), 1.0, 0.0, (0.0, 0.0, 0.0), 0.01, 0.05, 0.5, (100, 0, 0))
    (1.0, 0.0, 0.0)
    """
    s1, s2, s3 = s_hat
    return (
        s1 + T * s2 + T * beta[0] * e1 + T * lv[0],
        -T * b1 * s1 + s2 + T * s3 + T * b0 * u + T * beta[1] * e1 + T * lv[1],
        s3 + T * beta[2] * e1 + T * lv[2],
    )


def reconstruct_eps(e1: Vec3, l1: Vec3, l2: Vec3, m: dict[str, float]) -> tuple[float, float]:
    """ε2(i), ε3(i) from rows 2–3 of the lifted model (18)–(22) with Δd = 0.

    Parameters
    ----------
    e1 : (ε1(i), ε1(i−1), ε1(i−2))
        Measured ESO output errors.
    l1, l2 : l(i−1), l(i−2)
        The decisions applied at the two previous steps.
    m : dict
        :func:`pamcert.model.lifted_coefficients`.

    Returns
    -------
    (ε2(i), ε3(i))
        ε2(i) = m21 ε1(i) + m22 ε1(i−1) + m23 ε1(i−2) + m24 l1(i−1) + m25 l1(i−2)
        + m26 l2(i−1) + m27 l2(i−2) + m28 l3(i−2);
        ε3(i) = m31 ε1(i) + m32 ε1(i−1) + m33 ε2(i) + m34 l1(i−1) + m35 l2(i−1) + m36 l3(i−1).
        The neglected terms are +T²Δd(i−2) in ε2 and +T(Δd(i−2) + Δd(i−1)) in ε3.
    """
    eps2 = (m["m21"] * e1[0] + m["m22"] * e1[1] + m["m23"] * e1[2]
            + m["m24"] * l1[0] + m["m25"] * l2[0] + m["m26"] * l1[1] + m["m27"] * l2[1]
            + m["m28"] * l2[2])
    eps3 = (m["m31"] * e1[0] + m["m32"] * e1[1] + m["m33"] * eps2
            + m["m34"] * l1[0] + m["m35"] * l1[1] + m["m36"] * l1[2])
    return eps2, eps3


def virtual_history(eps0: Vec3, T: float, b1: float, beta: Vec3, n: int = 3) -> list[float]:
    """ε1(−1), …, ε1(−n) of the virtual past ε(−j) = A_e^{−j} ε(0) (l = 0, Δd = 0).

    Parameters
    ----------
    eps0 : (ε1(0), ε2(0), ε3(0))
    T, b1 : float
    beta : (β1, β2, β3)
    n : int
        How many past values.

    Returns
    -------
    list of float
        Zeros when A_e is singular (det A_e = m13 = 0) or not finite.
    """
    Ae = eso_error_matrix(T, b1, np.asarray(beta, dtype=float))
    det = float(np.linalg.det(Ae))
    if not abs(det) >= 1e-12:  # singular, or not finite
        return [0.0] * n
    inv = np.linalg.inv(Ae)
    out = []
    e = np.asarray(eps0, dtype=float)
    for _ in range(n):
        e = inv @ e
        out.append(float(e[0]))
    return out


class Observation(NamedTuple):
    """What a controller may use at step i (SI, angles in radians).

    ``v0`` the reference, ``v1``, ``v2`` the TD outputs, ``theta`` the measured angle,
    ``s_hat`` the ESO estimates (ŝ1, ŝ2, ŝ3) (meaningless without an observer) and
    ``eps_oracle`` the true (ε2(i), ε3(i)) with ε3 at u(i−1), given only to a controller with
    ``needs_oracle`` (None otherwise).
    """

    v0: float
    v1: float
    v2: float
    theta: float
    s_hat: Vec3
    eps_oracle: tuple[float, float] | None


@dataclass
class QPRecords:
    """Per-step records of a controller that solves Prob 1 every step (arrays of length n).

    ``J_star`` (NaN when not solved), ``status`` (QP status, None for a step not reached),
    ``solver_status`` (the solver's text), ``solve_time`` [s], ``iterations``, ``zeta_hat``
    (n, 8) the ζ̂(0, i) given to the QP, ``h`` (n, 4) the applied ĥ(0, i) = [c; l]; ``notes``
    of the QP.
    """

    J_star: np.ndarray
    status: np.ndarray
    solver_status: np.ndarray
    solve_time: np.ndarray
    iterations: np.ndarray
    zeta_hat: np.ndarray
    h: np.ndarray
    notes: tuple[str, ...] = ()

    n_recorded: int = 0

    @classmethod
    def empty(cls, n: int, notes: tuple[str, ...] = ()) -> QPRecords:
        """Records for a run of ``n`` steps, nothing recorded yet."""
        return cls(J_star=np.full(n, np.nan), status=np.empty(n, dtype=object),
                   solver_status=np.empty(n, dtype=object), solve_time=np.full(n, np.nan),
                   iterations=np.zeros(n, dtype=int), zeta_hat=np.full((n, 8), np.nan),
                   h=np.zeros((n, 4)), notes=tuple(notes))

    @classmethod
    def from_steps(cls, n: int, steps: list[tuple], zeta_flat: list[float],
                   h_flat: list[float], notes: tuple[str, ...] = ()) -> QPRecords:
        """Records of the first ``len(steps)`` steps, each ``(J*, status, solver_status,
        solve_time, iterations)``, with ζ̂(0) and ĥ(0) of every step in the flat lists
        ``zeta_flat`` (8 a step) and ``h_flat`` (4 a step); the later steps stay "not
        recorded"."""
        rec = cls.empty(n, notes)
        k = len(steps)
        if k:
            J, st, text, dt, it = zip(*steps, strict=True)
            rec.J_star[:k] = stack_rows(J)
            rec.status[:k] = st
            rec.solver_status[:k] = text
            rec.solve_time[:k] = stack_rows(dt)
            rec.iterations[:k] = it
            rec.zeta_hat[:k] = stack_rows(zeta_flat, 8)
            rec.h[:k] = stack_rows(h_flat, 4)
        return dataclasses.replace(rec, n_recorded=k)


def stack_rows(flat: Sequence[float], width: int | None = None) -> np.ndarray:
    """A flat list of floats as a float array, of shape (len/width, width) with ``width``.

    The loops record rows by extending one flat list (``values += (a, b)``): ``np.array`` on
    a list of short tuples converts each row as a sequence (about a microsecond a row),
    :func:`numpy.fromiter` on the flat list does not.
    """
    arr = np.fromiter(flat, dtype=float, count=len(flat))
    return arr if width is None else arr.reshape(len(flat) // width, width)


class Controller(Protocol):
    """What the run loop needs of a controller.

    Attributes
    ----------
    name : str
        The scenario's name for it (``"rh-eso-mpc"``, ``"adrc"``, ``"pd"``).
    uses_eso : bool
        The loop runs the RH-ESO (9)–(11) with the controller's ``beta`` and its decisions l;
        False: no observer (the estimates are recorded as NaN).
    beta : (β1, β2, β3)
        ESO gains (used only when ``uses_eso``).
    needs_oracle : bool
        ``decide`` wants the true (ε2, ε3) in :attr:`Observation.eps_oracle` (an extra
        evaluation of the disturbance per step).
    qp : QPRecords or None
        After :meth:`start`: the per-step QP records, None for a controller without a QP.
    """

    name: str
    uses_eso: bool
    beta: Vec3
    needs_oracle: bool
    qp: QPRecords | None

    def start(self, n: int, eps0_true: Vec3, *, defer_checks: bool = False) -> None:
        """Reset for a run of ``n`` steps; ``eps0_true`` is the true ε(0). ``defer_checks``:
        the controller may leave per-step verification to :meth:`finish`."""
        ...

    def finish(self) -> bool:
        """After the run's last step: False when a check deferred to the end failed (the run
        must then be repeated from :meth:`start` without ``defer_checks``)."""
        ...

    def decide(self, i: int, obs: Observation) -> tuple[float, float, Vec3]:
        """(u, c, l) for step i: the commanded input, the MPC's c and its l (zeros if none)."""
        ...

    def gains(self) -> dict[str, Any]:
        """The gains for the run's info (``{"k", "beta"}`` or ``{"kp", "kd"}``)."""
        ...


_NO_L: Vec3 = (0.0, 0.0, 0.0)


class Adrc:
    """ADRC baseline: the ESO (9)–(11) with l = 0 and the law (25) with c = 0.

    Parameters
    ----------
    k : (k1, k2)
        Tracking gains.
    beta : (β1, β2, β3)
        ESO gains.
    b0 : float
    """

    name = "adrc"
    uses_eso = True
    needs_oracle = False
    qp = None

    def __init__(self, *, k: tuple[float, float], beta: Vec3, b0: float) -> None:
        self.k = (float(k[0]), float(k[1]))
        self.beta = (float(beta[0]), float(beta[1]), float(beta[2]))
        self.b0 = float(b0)

    def start(self, n: int, eps0_true: Vec3, *, defer_checks: bool = False) -> None:
        """Nothing to reset: the ADRC keeps no history."""

    def finish(self) -> bool:
        """Nothing is deferred: True."""
        return True

    def decide(self, i: int, obs: Observation) -> tuple[float, float, Vec3]:
        """u = k1 r1 + k2 r2 − ŝ3/b0, c = 0, l = 0."""
        sh = obs.s_hat
        u = self.k[0] * (obs.v1 - sh[0]) + self.k[1] * (obs.v2 - sh[1]) - sh[2] / self.b0
        return u, 0.0, _NO_L

    def gains(self) -> dict[str, Any]:
        """``{"k": [k1, k2], "beta": [β1, β2, β3]}``."""
        return {"k": list(self.k), "beta": list(self.beta)}


class Pd:
    """PD baseline u = k_p e + k_d ė, e = v0 − θ, ė = (e(i) − e(i−1))/T (e(−1) = e(0)).

    Parameters
    ----------
    kp, kd : float
        Gains (u per rad, u per rad/s).
    T : float
        Sampling period [s].
    beta : (β1, β2, β3)
        Not used (the PD has no observer); kept for the :class:`Controller` protocol.
    """

    name = "pd"
    uses_eso = False
    needs_oracle = False
    qp = None

    def __init__(self, *, kp: float, kd: float, T: float, beta: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self.kp, self.kd, self.T = float(kp), float(kd), float(T)
        self.beta = beta
        self._e_prev: float | None = None

    def start(self, n: int, eps0_true: Vec3, *, defer_checks: bool = False) -> None:
        """Forget the previous error (ė(0) = 0)."""
        self._e_prev = None

    def finish(self) -> bool:
        """Nothing is deferred: True."""
        return True

    def decide(self, i: int, obs: Observation) -> tuple[float, float, Vec3]:
        """u for the tracking error e(i) = v0 − θ [rad]; c = 0, l = 0."""
        e = obs.v0 - obs.theta
        de = 0.0 if self._e_prev is None else (e - self._e_prev) / self.T
        self._e_prev = e
        return self.kp * e + self.kd * de, 0.0, _NO_L

    def gains(self) -> dict[str, Any]:
        """``{"kp": k_p, "kd": k_d}``."""
        return {"kp": self.kp, "kd": self.kd}


class RhEsoMpc:
    """The paper's controller: RH-ESO (9)–(11), law (25) and Prob 1 every step.

    Parameters
    ----------
    mpc : pamcert.simulation.mpc.MPCProblem
        Or any object with ``horizon``, ``notes`` and ``solve(x0, lbar, s3_hat)`` returning a
        :class:`~pamcert.simulation.mpc.QPSolution` (the benchmark's cvxpy loop).
    k, beta : gains (the design's)
    T, b0, b1 : floats
    initial_state : {"reconstructed", "oracle"}
        Where ζ̂(0, i) comes from (docs/derivation.md §9).

    After :meth:`start`, :attr:`qp` holds the per-step records (:class:`QPRecords`).
    """

    name = "rh-eso-mpc"
    uses_eso = True

    def __init__(self, mpc: MPCProblem, *, k: tuple[float, float], beta: Vec3, T: float,
                 b0: float, b1: float, initial_state: str = "reconstructed") -> None:
        if initial_state not in ("reconstructed", "oracle"):
            raise ValueError(f"unknown initial_state {initial_state!r}")
        self.mpc = mpc
        self.k = (float(k[0]), float(k[1]))
        self.beta = (float(beta[0]), float(beta[1]), float(beta[2]))
        self.T, self.b0, self.b1 = float(T), float(b0), float(b1)
        self.initial_state = initial_state
        self.needs_oracle = initial_state == "oracle"
        self.m = lifted_coefficients(self.T, self.b1, np.asarray(self.beta))
        self._m_eps = tuple(self.m[f"m{j}"] for j in (21, 22, 23, 24, 25, 26, 27, 28,
                                                       31, 32, 33, 34, 35, 36))
        self.N = mpc.horizon
        self._solve_p = getattr(mpc, "solve_augmented", None)
        self._steps: list[tuple] | None = None
        self._records: QPRecords | None = None

    @property
    def qp(self) -> QPRecords | None:
        """The per-step records of the current run (None before :meth:`start`).

        The loop appends one tuple a step (cheaper than writing seven arrays); the arrays are
        built here, once per run, when first read after a step.
        """
        steps = self._steps
        if steps is None:
            return None
        rec = self._records
        if rec is None or rec.n_recorded != len(steps):
            rec = self._records = QPRecords.from_steps(self._n, steps, self._zeta, self._h,
                                                       tuple(self.mpc.notes))
            if self._deferred_J is not None:  # J of the steps verified after the run
                rec.J_star[self._deferred_J[0]] = self._deferred_J[1]
        return rec

    def start(self, n: int, eps0_true: Vec3, *, defer_checks: bool = False) -> None:
        """Reset the history for a run of ``n`` steps (virtual past, see the module doc).

        ``defer_checks``: with DAQP's fused step (:attr:`MPCProblem.deferred`), check DAQP's
        solutions (their rows) and compute their costs once, after the run (:meth:`finish`),
        instead of at every step; the parameter-only rows are still checked at every step
        (a violated one means no solve at that step).
        """
        e1 = eps0_true[0]
        eps0 = eps0_true if self.needs_oracle else (e1, 0.0, 0.0)
        past = virtual_history(eps0, self.T, self.b1, self.beta, 3)
        self._e1 = [e1, *past]  # ε1(i), ε1(i−1), ε1(i−2), ε1(i−3) (index 0 refreshed in decide)
        self._l1: Vec3 = _NO_L  # l(i−1)
        self._l2: Vec3 = _NO_L  # l(i−2)
        self._plan: np.ndarray | None = None  # H of the last solved step (or its z, see below)
        self._plan_is_z = False
        self._plan_age = 0
        self._n = n
        self._steps = []
        self._zeta: list[float] = []
        self._h: list[float] = []
        self._records = None
        self._dq = getattr(self.mpc, "deferred", None) if defer_checks else None
        self._p_rows: list[np.ndarray] = []  # deferred: p, z and step of each solved step
        self._z_rows: list[np.ndarray] = []
        self._z_steps: list[int] = []
        self._deferred_J: tuple[np.ndarray, np.ndarray] | None = None

    def finish(self) -> bool:
        """Verify the deferred steps (:meth:`_FastDaqpStep.verify_deferred`) and record their
        costs; False when the run must be repeated with the per-step checks."""
        dq, self._dq = self._dq, None
        if dq is None:
            return True
        if not self._z_steps:
            return True
        k = len(self._z_steps)  # (one concatenation is cheaper than np.array on the rows)
        J = dq.verify_deferred(np.concatenate(self._p_rows).reshape(k, -1),
                               np.concatenate(self._z_rows).reshape(k, -1))
        if J is None:
            return False
        self._deferred_J = (np.array(self._z_steps, dtype=int), J)
        self._records = None
        return True

    def _shifted_plan(self) -> list[float]:
        """ĥ of a step without a solution: the previous plan shifted, or zero."""
        self._plan_age += 1
        plan = self._plan
        if plan is None or self._plan_age >= self.N:
            return [0.0, 0.0, 0.0, 0.0]
        if self._plan_is_z:
            plan = self._plan = self.mpc.data.expand(plan)
            self._plan_is_z = False
        return plan[4 * self._plan_age: 4 * self._plan_age + 4].tolist()

    def _solved(self, sol) -> list[float]:
        """ĥ(0) of a solution (its plan kept), or the shifted plan; the step recorded."""
        self._steps.append((sol.J if sol.status == "solved" else math.nan, sol.status,
                            sol.solver_status, sol.solve_time, sol.iterations))
        if sol.status == "solved":
            self._plan, self._plan_is_z = sol.H, False
            self._plan_age = 0
            return sol.H[0:4].tolist()
        return self._shifted_plan()

    def _solve(self, x0: list[float], l1p: Vec3, l2p: Vec3, s3_hat: float) -> list[float]:
        """Solve Prob 1 with every check at the step: ĥ(0) (or the shifted plan), recorded."""
        if self._solve_p is not None:  # p̃ = [ζ̂(0); l̄; ŝ3; 1] in one array
            return self._solved(self._solve_p(np.array([*x0, *l1p, *l2p, s3_hat, 1.0])))
        return self._solved(self.mpc.solve(np.array(x0), np.array([*l1p, *l2p]), s3_hat))

    def _solve_deferred(self, i: int, x0: list[float], l1p: Vec3, l2p: Vec3, s3_hat: float
                        ) -> list[float]:
        """:meth:`_solve` with the check of DAQP's optimum left to :meth:`finish`."""
        dq = self._dq
        p = np.array([*x0, *l1p, *l2p, s3_hat])
        z, dt, iters, sol = dq.solve_deferred(p)
        if z is None:
            return self._solved(sol)
        self._steps.append((math.nan, "solved", dq.optimal, dt, iters))  # J: in finish
        self._p_rows.append(p)
        self._z_rows.append(z)
        self._z_steps.append(i)
        self._plan, self._plan_is_z = z, True
        self._plan_age = 0
        return z[0:4].tolist() if dq.head_free else self.mpc.data.expand(z)[0:4].tolist()

    def decide(self, i: int, obs: Observation) -> tuple[float, float, Vec3]:
        """Solve Prob 1 for step i and return (u, c, l).

        ζ̂(0, i) = [r1, r2, ε1(i), ε2, ε3, ε1(i−1..i−3)] with (ε2, ε3) reconstructed from the
        history (:func:`reconstruct_eps`, written out here with its operations in its order),
        or ``obs.eps_oracle`` for the oracle initial state. Steps are decided in order,
        i = 0, 1, … after :meth:`start`.
        """
        s1, s2, s3_hat = obs.s_hat
        r1 = obs.v1 - s1
        r2 = obs.v2 - s2
        e = self._e1
        e0 = e[0] = obs.theta - s1
        l1p, l2p = self._l1, self._l2
        if self.needs_oracle:
            eps2, eps3 = obs.eps_oracle
        else:
            m21, m22, m23, m24, m25, m26, m27, m28, m31, m32, m33, m34, m35, m36 = self._m_eps
            eps2 = (m21 * e0 + m22 * e[1] + m23 * e[2] + m24 * l1p[0] + m25 * l2p[0]
                    + m26 * l1p[1] + m27 * l2p[1] + m28 * l2p[2])
            eps3 = (m31 * e0 + m32 * e[1] + m33 * eps2 + m34 * l1p[0] + m35 * l1p[1]
                    + m36 * l1p[2])
        x0 = [r1, r2, e0, eps2, eps3, e[1], e[2], e[3]]
        if self._dq is not None:
            h = self._solve_deferred(i, x0, l1p, l2p, s3_hat)
        else:
            h = self._solve(x0, l1p, l2p, s3_hat)
        self._zeta += x0
        self._h += h
        c, l1, l2, l3 = h
        lv = (l1, l2, l3)
        u = self.k[0] * r1 + self.k[1] * r2 + c - s3_hat / self.b0
        # shift the histories for step i+1
        e[3], e[2], e[1] = e[2], e[1], e0
        self._l2, self._l1 = l1p, lv
        return u, c, lv

    def gains(self) -> dict[str, Any]:
        """``{"k": [k1, k2], "beta": [β1, β2, β3]}``."""
        return {"k": list(self.k), "beta": list(self.beta)}


def make_controller(name: str, setup: Any, scenario: Scenario,
                    mpc: MPCProblem | None = None) -> Controller:
    """The controller a scenario names, built from the design and the scenario's gains.

    Parameters
    ----------
    name : {"rh-eso-mpc", "adrc", "pd"}
    setup : pamcert.simulation.run.SimSetup
        Already specialised for the scenario
        (:meth:`~pamcert.simulation.run.SimSetup.for_scenario`).
    scenario : Scenario
        Its ``adrc`` gains override the design's for the ADRC; ``pd`` gives the PD's.
    mpc : pamcert.simulation.mpc.MPCProblem, optional
        The QP of ``rh-eso-mpc`` (built from ``setup`` when None).

    Returns
    -------
    Controller

    Raises
    ------
    ValueError
        An unknown name, or ``"pd"`` for a scenario without pd gains.
    """
    d = setup.design
    coef = setup.model.coefficients
    k = (float(d.gains.k[0]), float(d.gains.k[1]))
    beta = (float(d.gains.beta[0]), float(d.gains.beta[1]), float(d.gains.beta[2]))
    if name == "rh-eso-mpc":
        return RhEsoMpc(setup.build_mpc() if mpc is None else mpc, k=k, beta=beta, T=d.T,
                        b0=coef.b0, b1=coef.b1, initial_state=d.mpc.initial_state)
    if name == "adrc":
        a = scenario.adrc
        return Adrc(k=k if a is None or a.k is None else tuple(a.k),
                    beta=beta if a is None or a.beta is None else tuple(a.beta), b0=coef.b0)
    if name == "pd":
        if scenario.pd is None:
            raise ValueError(f"scenario {scenario.name!r} has no pd gains")
        return Pd(kp=scenario.pd.kp, kd=scenario.pd.kd, T=d.T, beta=beta)
    raise ValueError(f"unknown controller {name!r} (one of {', '.join(CONTROLLER_NAMES)})")
