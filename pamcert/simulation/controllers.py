"""The controllers of the closed loop: RH-ESO + MPC (the paper's), ADRC and PD (§4.2).

Shared pieces (MATH.md §2, §4):

- the RH-ESO (9)–(11), :func:`eso_step`, with e1 = y − ŝ1 and the decision l(i);
- the control law (25), u = k1 r1 + k2 r2 + c − ŝ3/b0 with r = (v1 − ŝ1, v2 − ŝ2);
- the reconstruction of ε2(i), ε3(i) from the measured ε1 history and the applied l's by
  rows 2–3 of the lifted model (18)–(22) with Δd = 0, :func:`reconstruct_eps`.

Controllers (each keeps its own history and per-step records):

- :class:`RhEsoMpc` — Prob 1 solved every step (:class:`pamcert.simulation.mpc.MPCProblem`); on an
  infeasible or failed solve the shifted previous plan is used (h = 0 once it is used up, or
  when there is none) and the step is recorded with its status;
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

import numpy as np

from pamcert.model import eso_error_matrix, lifted_coefficients


def eso_step(s_hat: tuple[float, float, float], e1: float, u: float,
             lv: tuple[float, float, float], T: float, b0: float, b1: float,
             beta: tuple[float, float, float]) -> tuple[float, float, float]:
    """One RH-ESO step (9)–(11): returns ŝ(i+1).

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


def reconstruct_eps(e1: tuple[float, float, float], l1: tuple[float, float, float],
                    l2: tuple[float, float, float], m: dict[str, float]) -> tuple[float, float]:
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


def virtual_history(eps0: tuple[float, float, float], T: float, b1: float,
                    beta: tuple[float, float, float], n: int = 3) -> list[float]:
    """ε1(−1), …, ε1(−n) of the virtual past ε(−j) = A_e^{−j} ε(0) (l = 0, Δd = 0).

    Falls back to zeros when A_e is singular (det A_e = m13 = 0).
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


class Adrc:
    """ADRC baseline: the ESO (9)–(11) with l = 0 and the law (25) with c = 0."""

    name = "adrc"
    uses_eso = True

    def __init__(self, *, k: tuple[float, float], beta: tuple[float, float, float],
                 b0: float) -> None:
        self.k = (float(k[0]), float(k[1]))
        self.beta = tuple(float(b) for b in beta)
        self.b0 = float(b0)

    def start(self, n: int, **_: object) -> None:
        """Prepare for a run of ``n`` steps."""

    def decide(self, i: int, r1: float, r2: float, e1: float, s3_hat: float,
               eps_oracle: tuple[float, float] | None
               ) -> tuple[float, float, tuple[float, float, float]]:
        """Return (u, c, l) for step i (``eps_oracle`` is not used)."""
        u = self.k[0] * r1 + self.k[1] * r2 - s3_hat / self.b0
        return u, 0.0, (0.0, 0.0, 0.0)


class Pd:
    """PD baseline u = k_p e + k_d ė, e = v0 − θ, ė = (e(i) − e(i−1))/T (e(−1) = e(0))."""

    name = "pd"
    uses_eso = False

    def __init__(self, *, kp: float, kd: float, T: float) -> None:
        self.kp, self.kd, self.T = float(kp), float(kd), float(T)
        self._e_prev: float | None = None

    def start(self, n: int, **_: object) -> None:
        self._e_prev = None

    def pd(self, e: float) -> float:
        """u for the tracking error e(i) [rad]."""
        de = 0.0 if self._e_prev is None else (e - self._e_prev) / self.T
        self._e_prev = e
        return self.kp * e + self.kd * de


class RhEsoMpc:
    """The paper's controller: RH-ESO (9)–(11), law (25) and Prob 1 every step.

    Parameters
    ----------
    mpc : pamcert.simulation.mpc.MPCProblem
    k, beta : gains (the design's)
    T, b0, b1 : floats
    initial_state : {"reconstructed", "oracle"}
        Where ζ̂(0, i) comes from (MATH.md §9).

    Per-step records (arrays of length n after :meth:`start`): ``J_star``, ``status``
    (QP status per step), ``solve_time``, ``zeta_hat`` (ζ̂(0, i) given to the MPC), ``h``.
    """

    name = "rh-eso-mpc"
    uses_eso = True

    def __init__(self, mpc, *, k: tuple[float, float], beta: tuple[float, float, float],
                 T: float, b0: float, b1: float, initial_state: str = "reconstructed") -> None:
        if initial_state not in ("reconstructed", "oracle"):
            raise ValueError(f"unknown initial_state {initial_state!r}")
        self.mpc = mpc
        self.k = (float(k[0]), float(k[1]))
        self.beta = tuple(float(b) for b in beta)
        self.T, self.b0, self.b1 = float(T), float(b0), float(b1)
        self.initial_state = initial_state
        self.m = lifted_coefficients(self.T, self.b1, np.asarray(self.beta))
        self.N = mpc.horizon

    def start(self, n: int, *, eps0_true: tuple[float, float, float]) -> None:
        """Reset the history for a run of ``n`` steps (virtual past, see the module doc)."""
        e1 = eps0_true[0]
        eps0 = eps0_true if self.initial_state == "oracle" else (e1, 0.0, 0.0)
        past = virtual_history(eps0, self.T, self.b1, self.beta, 3)
        self._e1 = [e1, *past]  # ε1(i), ε1(i−1), ε1(i−2), ε1(i−3) (index 0 refreshed in decide)
        self._l1 = (0.0, 0.0, 0.0)  # l(i−1)
        self._l2 = (0.0, 0.0, 0.0)  # l(i−2)
        self._plan: np.ndarray | None = None
        self._plan_age = 0
        self.J_star = np.full(n, np.nan)
        self.status = np.empty(n, dtype=object)
        self.solver_status = np.empty(n, dtype=object)
        self.solve_time = np.full(n, np.nan)
        self.iterations = np.zeros(n, dtype=int)
        self.zeta_hat = np.full((n, 8), np.nan)
        self.h = np.zeros((n, 4))

    def decide(self, i: int, r1: float, r2: float, e1: float, s3_hat: float,
               eps_oracle: tuple[float, float] | None
               ) -> tuple[float, float, tuple[float, float, float]]:
        """Solve Prob 1 for step i and return (u, c, l).

        ``eps_oracle`` is the true (ε2(i), ε3(i)), needed only when ``initial_state`` is
        ``"oracle"`` (None otherwise).
        """
        e = self._e1
        e[0] = e1
        if self.initial_state == "oracle":
            eps2, eps3 = eps_oracle
        else:
            eps2, eps3 = reconstruct_eps((e[0], e[1], e[2]), self._l1, self._l2, self.m)
        x0 = np.array([r1, r2, e[0], eps2, eps3, e[1], e[2], e[3]])
        lbar = np.array([*self._l1, *self._l2])
        sol = self.mpc.solve(x0, lbar, s3_hat)
        self.zeta_hat[i] = x0
        self.status[i] = sol.status
        self.solver_status[i] = sol.solver_status
        self.solve_time[i] = sol.solve_time
        self.iterations[i] = sol.iterations
        if sol.status == "solved":
            self.J_star[i] = sol.J
            self._plan = sol.H
            self._plan_age = 0
            h = sol.H[0:4]
        else:
            self._plan_age += 1
            if self._plan is not None and self._plan_age < self.N:
                h = self._plan[4 * self._plan_age: 4 * self._plan_age + 4]
            else:
                h = np.zeros(4)
        self.h[i] = h
        c, l1, l2, l3 = h.tolist()
        lv = (l1, l2, l3)
        u = self.k[0] * r1 + self.k[1] * r2 + c - s3_hat / self.b0
        # shift the histories for step i+1
        e[3], e[2], e[1] = e[2], e[1], e[0]
        self._l2, self._l1 = self._l1, lv
        return u, c, lv
