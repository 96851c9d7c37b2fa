"""Closed-loop simulation of the scenarios, metrics, cross-check checks and Monte Carlo.

The simulation stage runs the real thing (issue 4, MATH.md §1, §2, §9, §10): the nonlinear
plant (:mod:`pamcert.simulation.plant`), Han's TD (:mod:`pamcert.simulation.td`), the RH-ESO (9)–(11) with the
decisions l(i), and Prob 1 solved every sampling period (:mod:`pamcert.simulation.mpc`), plus the ADRC and
PD baselines (:mod:`pamcert.simulation.controllers`).

One step i (t_i = iT), all SI, angles in radians:

1. measure y = θ(t_i); e1 = y − ŝ1; v0 = reference(t_i); fhan(v1 − v0, v2); q = T fhan + T b1 ŝ1;
2. r = (v1 − ŝ1, v2 − ŝ2); the controller returns (u, c, l) (:class:`~pamcert.simulation.controllers.RhEsoMpc`
   builds ζ̂(0, i), solves Prob 1 and applies ĥ*(0, i));
3. the plant applies clip(u, −ū, ū) over the period (a clip is a constraint violation);
4. the ESO is updated with the *applied* input (so that the ESO error obeys (12)–(14) exactly on
   the design plant), the TD with fhan.

True quantities recorded per step: ε = (θ − ŝ1, θ' − ŝ2, w_d − ŝ3) with w_d the lumped
disturbance at the applied input, Δd(i) = (w_d(i+1) − w_d(i))/T, q(i), and the true
ζ = [r; ε1, ε2, ε3, ε1(i−1..i−3)] (virtual past of the true ε(0) before i = 0). The oracle
initial state of the MPC uses ε3(i) = w_d(θ(i), u(i−1)) − ŝ3(i): u(i) itself depends on the
MPC's solution.

Metric units: angles rad, time s; the paper's cost J = ∫(|s1 − v0|²·1 + u²·0.01) dt is in
rad²·s for the tracking part (u is dimensionless), integrated with the rectangle rule on the
sampling grid (u is held over the period).

Start of a run: the TD starts at ``initial.v`` (default θ(0), θ'(0)); the MPC's history before
i = 0 is the virtual past of :mod:`pamcert.simulation.controllers`. A scenario may override
``[mpc].formulation`` and ``[mpc].initial_state`` (:meth:`SimSetup.for_scenario`); its checks
then speak for that formulation, never for the design's certificate.

Checks (per scenario, decided by its ``rh-eso-mpc`` run; baselines are informational):
``sim.<name>.feasible``, ``.constraints``, ``.assumptions``, ``.lyapunov``, ``.bound``,
``.requirement``; with ``[monte_carlo]`` the same six as ``sim.monte_carlo.<kind>`` over all
runs (worst case with its seed).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pamcert.certificate.bound import M_TRACKING
from pamcert.checks import Check
from pamcert.design.scenario import MonteCarlo, Scenario
from pamcert.jsonutil import finite_or_none, jsonable
from pamcert.simulation.controllers import Adrc, Pd, RhEsoMpc, eso_step, virtual_history
from pamcert.simulation.plant import PlantDiverged, make_plant
from pamcert.simulation.td import td_step

COST_WEIGHT_TRACKING = 1.0  # Q of the paper's J (§4.2)
COST_WEIGHT_INPUT = 0.01  # R of the paper's J
CHECK_KINDS = ("feasible", "constraints", "assumptions", "lyapunov", "bound", "requirement")
LYAPUNOV_REL_TOL = 1e-7
"""Slack accepted in the Lyapunov check, relative to |J*(i)| + |J*(i+1)| (QP accuracy)."""
CONSTRAINT_REL_TOL = 1e-9
DIVERGENCE_ANGLE = 1e3  # |θ| [rad] beyond which a run is declared diverged
DIVERGENCE_ESTIMATE = 1e12  # |ŝ| (SI) beyond which a run is declared diverged

Progress = Callable[[int, int, str], None]


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.asarray(a)
    a.setflags(write=False)
    return a


TRAJECTORY_FIELDS = ("t", "reference", "v1", "v2", "theta", "omega", "s_hat", "eps", "r", "u",
                     "u_applied", "c", "l", "J_star", "qp_status", "lyapunov_slack", "w_d", "q",
                     "dd", "zeta_hat", "zeta_norm_Q")
_ALWAYS_KEPT = ("qp_solve_time", "qp_iterations")


@dataclass(frozen=True)
class Run:
    """One closed-loop run of one controller on one scenario.

    Trajectories (length n = duration/T, sample i at t_i = iT; None when not kept):
    ``t``, ``reference`` (v0), ``v1``, ``v2`` (TD), ``theta``, ``omega``, ``s_hat`` (n, 3),
    ``eps`` (n, 3) true ESO errors, ``r`` (n, 2), ``u`` (commanded), ``u_applied`` (saturated),
    ``c``, ``l`` (n, 3), ``J_star`` (NaN when not solved), ``qp_status`` (str; "" for the
    baselines), ``lyapunov_slack`` (n; NaN where undefined), ``w_d``, ``q``, ``dd`` (Δd),
    ``zeta_hat`` (n, 8) the MPC's ζ̂(0, i), ``zeta_norm_Q`` (‖ζ(i)‖²_Q of the true ζ).
    Estimates and ESO quantities are NaN for the PD baseline.
    """

    scenario: str
    controller: str
    metrics: dict
    info: dict = field(default_factory=dict)
    t: np.ndarray | None = None
    reference: np.ndarray | None = None
    v1: np.ndarray | None = None
    v2: np.ndarray | None = None
    theta: np.ndarray | None = None
    omega: np.ndarray | None = None
    s_hat: np.ndarray | None = None
    eps: np.ndarray | None = None
    r: np.ndarray | None = None
    u: np.ndarray | None = None
    u_applied: np.ndarray | None = None
    c: np.ndarray | None = None
    l: np.ndarray | None = None  # noqa: E741 - the paper's name
    J_star: np.ndarray | None = None
    qp_status: np.ndarray | None = None
    lyapunov_slack: np.ndarray | None = None
    w_d: np.ndarray | None = None
    q: np.ndarray | None = None
    dd: np.ndarray | None = None
    zeta_hat: np.ndarray | None = None
    zeta_norm_Q: np.ndarray | None = None
    qp_solve_time: np.ndarray | None = None  # [s] per step (rh-eso-mpc), kept always
    qp_iterations: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in TRAJECTORY_FIELDS + _ALWAYS_KEPT:
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    @property
    def has_trajectories(self) -> bool:
        return self.t is not None

    def to_dict(self, include_trajectories: bool = False) -> dict:
        """JSON-native: scenario, controller, metrics, info (and trajectories if asked)."""
        out = {"scenario": self.scenario, "controller": self.controller,
               "metrics": jsonable(self.metrics), "info": jsonable(self.info)}
        if include_trajectories and self.has_trajectories:
            out["trajectories"] = {name: jsonable(getattr(self, name))
                                   for name in TRAJECTORY_FIELDS}
        return out


@dataclass(frozen=True)
class SimulationResult:
    """Everything the simulation stage produced.

    Attributes
    ----------
    runs : tuple of Run
        Scenario × controller runs, in file order.
    monte_carlo : dict or None
        Monte Carlo summary (per metric and check the worst run with its seed).
    qp_stats : dict
        QP size and solver, and over all rh-eso-mpc steps: solves, status counts, solve
        time mean/p99/max [s], iterations.
    checks : tuple of Check
        The ``sim.*`` checks (also returned separately by :func:`simulate_design`).
    scenarios : tuple of Scenario
    notes : tuple of str
    """

    runs: tuple[Run, ...]
    monte_carlo: dict | None
    qp_stats: dict
    checks: tuple[Check, ...] = ()
    scenarios: tuple[Scenario, ...] = ()
    notes: tuple[str, ...] = ()

    def run(self, scenario: str, controller: str = "rh-eso-mpc") -> Run:
        """The run of ``controller`` on ``scenario``."""
        for r in self.runs:
            if r.scenario == scenario and r.controller == controller:
                return r
        raise KeyError((scenario, controller))

    def to_dict(self, include_trajectories: bool = False) -> dict:
        """The JSON ``"simulation"`` section."""
        return {
            "units": {"angle": "rad", "time": "s", "cost_J": "rad^2 s (tracking) + "
                      "0.01 u^2 s (input, u dimensionless)"},
            "scenarios": [s.to_dict() for s in self.scenarios],
            "runs": [r.to_dict(include_trajectories) for r in self.runs],
            "monte_carlo": jsonable(self.monte_carlo),
            "qp": jsonable(self.qp_stats),
            "checks": [c.id for c in self.checks],
            "notes": list(self.notes),
        }


@dataclass(frozen=True)
class SimSetup:
    """What every run of a design needs, built once (picklable for worker processes)."""

    design: Any
    model: Any
    P: np.ndarray
    tightening: Any
    terminal: Any
    sigma: float | None
    solver: str = "clarabel"
    certified: bool | None = None

    @property
    def tracking_bound(self) -> float | None:
        """‖M‖₂ λ_min(Q)^{−1/2} σ^{1/2} (MATH.md §8) or None without σ."""
        if self.sigma is None or not math.isfinite(self.sigma):
            return None
        Q = np.asarray(self.design.mpc.Q, dtype=float)
        lam = float(np.linalg.eigvalsh(0.5 * (Q + Q.T))[0])
        return float(np.linalg.norm(M_TRACKING, 2) * math.sqrt(max(self.sigma, 0.0) / lam))

    def for_scenario(self, scenario: Scenario) -> SimSetup:
        """This setup with the scenario's ``formulation`` / ``initial_state`` overrides."""
        d = self.design
        f = scenario.formulation or d.mpc.formulation
        ist = scenario.initial_state or d.mpc.initial_state
        if f == self.tightening.formulation and ist == d.mpc.initial_state:
            return self
        design = dataclasses.replace(d, mpc=dataclasses.replace(d.mpc, formulation=f,
                                                                initial_state=ist))
        if f == self.tightening.formulation:
            return dataclasses.replace(self, design=design)
        from pamcert.certificate.bound import ultimate_bound
        from pamcert.certificate.tightening import tighten

        t, _ = tighten(design, self.model, formulation=f)
        sigma = ultimate_bound(design, self.model, t, self.P)[0].sigma
        # the certificate speaks for the design's formulation, not for this one
        return dataclasses.replace(self, design=design, tightening=t,
                                   sigma=float(sigma), certified=False)

    def build_mpc(self):
        from pamcert.simulation.mpc import problem_from_certificate

        d = self.design
        return problem_from_certificate(
            self.model, P=self.P, tightening=self.tightening, terminal=self.terminal,
            Q=d.mpc.Q, R=d.mpc.R, horizon=d.mpc.horizon, formulation=self.tightening.formulation,
            u_max=d.constraints.u_max, solver=self.solver)


def _steps(duration: float, T: float) -> int:
    return max(1, int(round(duration / T)))


def run_scenario(setup: SimSetup, scenario: Scenario, controller: str, *, mpc=None,
                 s0: tuple[float, float] | None = None,
                 s_hat0: tuple[float, float, float] | None = None,
                 disturbance_scale: float = 1.0, keep_trajectories: bool = True) -> Run:
    """Simulate ``controller`` on ``scenario`` and compute its metrics.

    Parameters
    ----------
    setup : SimSetup
    scenario : Scenario
    controller : {"rh-eso-mpc", "adrc", "pd"}
    mpc : pamcert.simulation.mpc.MPCProblem, optional
        Reused across runs (built from ``setup`` when None and needed).
    s0, s_hat0, disturbance_scale
        Monte Carlo perturbations (default: the scenario's).
    keep_trajectories : bool
        Keep the arrays on the Run (metrics are always computed).
    """
    setup = setup.for_scenario(scenario)
    d, model = setup.design, setup.model
    T = d.T
    coef = model.coefficients
    b0, b1 = coef.b0, coef.b1
    n = _steps(scenario.duration, T)
    s0 = scenario.s0 if s0 is None else s0
    s_hat0 = scenario.s_hat0 if s_hat0 is None else s_hat0
    plant = make_plant(scenario.plant, T=T, b0=b0, b1=b1, kw=coef.kw,
                       g_over_l=d.plant.g / d.plant.l, u_max=d.constraints.u_max,
                       d=scenario.d, f=scenario.f, substeps=scenario.substeps,
                       disturbance_scale=disturbance_scale, path=d.source.path,
                       key=scenario.key)
    step = plant.stepper()
    wd_of = plant.disturbance_fn()

    gains_k = tuple(float(x) for x in d.gains.k)
    gains_beta = tuple(float(x) for x in d.gains.beta)
    if controller == "rh-eso-mpc":
        if mpc is None:
            mpc = setup.build_mpc()
        ctrl: Any = RhEsoMpc(mpc, k=gains_k, beta=gains_beta, T=T, b0=b0, b1=b1,
                             initial_state=d.mpc.initial_state)
    elif controller == "adrc":
        a = scenario.adrc
        k = gains_k if a is None or a.k is None else tuple(a.k)
        beta = gains_beta if a is None or a.beta is None else tuple(a.beta)
        ctrl = Adrc(k=k, beta=beta, b0=b0)
    elif controller == "pd":
        if scenario.pd is None:
            raise ValueError(f"scenario {scenario.name!r} has no pd gains")
        ctrl = Pd(kp=scenario.pd.kp, kd=scenario.pd.kd, T=T)
    else:
        raise ValueError(f"unknown controller {controller!r}")
    beta = getattr(ctrl, "beta", gains_beta)

    ref = scenario.reference
    r_s, h0 = d.td.r, d.td.h0
    theta, omega = float(s0[0]), float(s0[1])
    if isinstance(s_hat0, str):  # "plant": the observer starts on the plant, ε(0) = 0
        s_hat0 = (theta, omega, wd_of(0.0, theta, omega, 0.0))
    sh = tuple(float(x) for x in s_hat0)
    v1, v2 = (theta, omega) if scenario.v0 is None else (float(scenario.v0[0]),
                                                          float(scenario.v0[1]))
    eps0 = (theta - sh[0], omega - sh[1], wd_of(0.0, theta, omega, 0.0) - sh[2])
    ctrl.start(n, eps0_true=eps0)
    true_past = virtual_history(eps0, T, b1, beta, 3) if ctrl.uses_eso else [math.nan] * 3

    tt = np.arange(n) * T
    A_ref = np.empty(n)
    A_v = np.empty((n, 2))
    A_s = np.empty((n, 2))
    A_sh = np.full((n, 3), np.nan)
    A_eps = np.full((n, 3), np.nan)
    A_r = np.full((n, 2), np.nan)
    A_u = np.full(n, np.nan)
    A_ua = np.full(n, np.nan)
    A_c = np.zeros(n)
    A_l = np.zeros((n, 3))
    A_wd = np.full(n, np.nan)
    A_q = np.full(n, np.nan)
    uses_eso = ctrl.uses_eso
    is_mpc = controller == "rh-eso-mpc"
    oracle = is_mpc and ctrl.initial_state == "oracle"
    eps_or = None
    u_prev = 0.0
    diverged_at: int | None = None
    diverged_msg = ""
    T_b1 = T * b1
    t_start = time.perf_counter()
    last = n
    for i in range(n):
        t = i * T
        v0 = ref(t)
        v1_next, v2_next, fh = td_step(v1, v2, v0, r_s, h0, T)
        A_ref[i] = v0
        A_v[i] = (v1, v2)
        A_s[i] = (theta, omega)
        if uses_eso:
            e1 = theta - sh[0]
            r1, r2 = v1 - sh[0], v2 - sh[1]
            A_q[i] = T * fh + T_b1 * sh[0]  # q = T fhan + T b1 ŝ1
            if oracle:  # ε3 at u(i−1): u(i) depends on the MPC's solution
                eps_or = (omega - sh[1], wd_of(t, theta, omega, u_prev) - sh[2])
            u, c, lv = ctrl.decide(i, r1, r2, e1, sh[2], eps_or)
            A_sh[i] = sh
            A_r[i] = (r1, r2)
            A_c[i] = c
            A_l[i] = lv
        else:
            u = ctrl.pd(v0 - theta)
        ua, _ = plant.saturate(u)
        A_u[i] = u
        A_ua[i] = ua
        wd = wd_of(t, theta, omega, ua)
        A_wd[i] = wd
        if uses_eso:
            A_eps[i] = (theta - sh[0], omega - sh[1], wd - sh[2])
        try:
            theta, omega = step(t, theta, omega, ua)
        except PlantDiverged as exc:
            diverged_at, diverged_msg, last = i, str(exc), i + 1
            break
        if not (abs(theta) < DIVERGENCE_ANGLE):
            diverged_at, last = i, i + 1
            diverged_msg = f"|theta| exceeded {DIVERGENCE_ANGLE:g} rad after step {i}"
            break
        if uses_eso:
            sh = eso_step(sh, e1, ua, lv, T, b0, b1, beta)
            if not max(abs(sh[0]), abs(sh[1]), abs(sh[2])) < DIVERGENCE_ESTIMATE:
                diverged_at, last = i, i + 1
                diverged_msg = (f"the ESO estimates exceeded {DIVERGENCE_ESTIMATE:g} after step "
                                f"{i} (t = {t:.4g} s): the observer is unstable")
                break
        v1, v2 = v1_next, v2_next
        u_prev = ua
    wall = time.perf_counter() - t_start

    if last < n:  # diverged: the rest of the run is undefined
        for arr in (A_ref, A_v, A_s, A_sh, A_eps, A_r, A_u, A_ua, A_c, A_l, A_wd, A_q):
            arr[last:] = np.nan

    dd = np.full(n, np.nan)
    dd[:-1] = np.diff(A_wd) / T
    # true ζ with the delayed ε1 copies (virtual past of the true ε(0) before i = 0)
    e1_all = np.concatenate([np.array(true_past[::-1]), A_eps[:, 0]])
    zeta = np.column_stack([A_r, A_eps, e1_all[2:n + 2], e1_all[1:n + 1], e1_all[0:n]])
    Q = np.asarray(d.mpc.Q, dtype=float)
    znq = np.einsum("ij,jk,ik->i", zeta, Q, zeta) if uses_eso else np.full(n, np.nan)

    J_star = np.full(n, np.nan)
    status = np.full(n, "", dtype=object)
    slack = np.full(n, np.nan)
    zeta_hat = None
    solve_time = None
    iterations = None
    worst_dec = None
    if is_mpc:
        J_star = ctrl.J_star
        status = np.array([s if s is not None else "not run" for s in ctrl.status], dtype=object)
        zeta_hat = ctrl.zeta_hat
        solve_time = ctrl.solve_time
        iterations = ctrl.iterations
        R = np.asarray(d.mpc.R, dtype=float)
        sigma = setup.sigma
        hR = np.einsum("ij,jk,ik->i", ctrl.h, R, ctrl.h)
        zQ = np.einsum("ij,jk,ik->i", zeta_hat, Q, zeta_hat)
        ok = status == "solved"
        both = ok[:-1] & ok[1:]
        # decrease: J*(i+1) − J*(i) + ‖ζ̂(0,i)‖²_Q + ‖h*(0,i)‖²_R (≤ σ by Theorem 1)
        dec = np.full(n, np.nan)
        dec[:-1] = np.where(both, J_star[1:] - J_star[:-1] + zQ[:-1] + hR[:-1], np.nan)
        slack = dec - (sigma if sigma is not None and math.isfinite(sigma) else math.nan)
        finite_dec = dec[np.isfinite(dec)]
        worst_dec = float(finite_dec.max()) if finite_dec.size else None
    metrics = compute_metrics(setup, scenario, tt, A_ref, A_s, A_u, A_ua, A_r, A_eps, A_wd, A_q,
                              dd, znq, status if is_mpc else None, J_star, slack, solve_time,
                              iterations, A_v, is_mpc, uses_eso, last, n,
                              detail=ctrl.solver_status if is_mpc else None)
    if is_mpc:
        metrics["lyapunov"]["worst_decrease"] = worst_dec
    metrics["wall_time_s"] = wall
    metrics["steps_per_second"] = last / wall if wall > 0 else None
    info = {
        "plant": scenario.plant,
        "substeps": scenario.substeps,
        "steps": n,
        "T": T,
        "diverged_at_step": diverged_at,
        "diverged": diverged_msg or None,
        "initial_state": d.mpc.initial_state if is_mpc else None,
        "formulation": setup.tightening.formulation if is_mpc else None,
        "qp_solver": setup.solver if is_mpc else None,
        "qp_notes": list(mpc.notes) if is_mpc else [],
        "gains": ({"k": list(ctrl.k), "beta": list(ctrl.beta)} if uses_eso
                  else {"kp": ctrl.kp, "kd": ctrl.kd}),
        "s0": list(s0),
        "s_hat0": list(s_hat0),
        "disturbance_scale": disturbance_scale,
    }
    qp_arrays = {"qp_solve_time": solve_time, "qp_iterations": iterations}
    if not keep_trajectories:
        return Run(scenario.name, controller, metrics, info, **qp_arrays)
    return Run(
        scenario.name, controller, metrics, info, **qp_arrays, t=tt, reference=A_ref, v1=A_v[:, 0],
        v2=A_v[:, 1], theta=A_s[:, 0], omega=A_s[:, 1], s_hat=A_sh, eps=A_eps, r=A_r, u=A_u,
        u_applied=A_ua, c=A_c, l=A_l, J_star=J_star, qp_status=status.astype(str),
        lyapunov_slack=slack, w_d=A_wd, q=A_q, dd=dd,
        zeta_hat=zeta_hat if zeta_hat is not None else np.full((n, 8), np.nan),
        zeta_norm_Q=znq)


def _after(mask_t: np.ndarray, x: np.ndarray) -> np.ndarray:
    y = x[mask_t]
    return y[np.isfinite(y)]


def compute_metrics(setup: SimSetup, scenario: Scenario, t, ref, s, u, ua, r, eps, wd, q, dd,
                    znq, status, J_star, slack, solve_time, iterations, v, is_mpc: bool,
                    uses_eso: bool, last: int, n: int, detail=None) -> dict:
    """The metrics of issue 4 item 5 (SI units; see the module docstring)."""
    d = setup.design
    c = d.constraints
    T = d.T
    valid = np.arange(n) < last
    err = s[:, 0] - ref
    settle = d.requirements.settle_time
    after = valid & (t >= (settle or 0.0))
    e_after = _after(after, np.abs(err))
    Jt = float(np.nansum(err[valid] ** 2) * T * COST_WEIGHT_TRACKING)
    Ju = float(np.nansum(ua[valid] ** 2) * T * COST_WEIGHT_INPUT)
    m: dict[str, Any] = {
        "cost_J": Jt + Ju,
        "cost_J_tracking": Jt,
        "cost_J_input": Ju,
        "settle_time_s": settle,
        "max_tracking_error": float(e_after.max()) if e_after.size else None,
        "rms_tracking_error": float(np.sqrt(np.mean(e_after ** 2))) if e_after.size else None,
        "final_tracking_error": finite_or_none(abs(err[last - 1])),
        "max_abs_u": finite_or_none(np.nanmax(np.abs(u[valid]))),
        "saturated_steps": int(np.sum(np.abs(u[valid]) > c.u_max)),
        "max_abs_theta": finite_or_none(np.nanmax(np.abs(s[valid, 0]))),
        "max_abs_omega": finite_or_none(np.nanmax(np.abs(s[valid, 1]))),
        "max_abs_w_d": finite_or_none(np.nanmax(np.abs(wd[valid]))),
        "steps_simulated": int(last),
    }
    dd_v = dd[valid][np.isfinite(dd[valid])]
    m["max_abs_dd"] = float(np.max(np.abs(dd_v))) if dd_v.size else None
    # constraint rows on the true state
    rows = [("theta", s[:, 0], c.s1_max), ("omega", s[:, 1], c.s2_max), ("u", u, c.u_max)]
    if uses_eso:
        rows += [("r1", r[:, 0], float(c.r_max[0])), ("r2", r[:, 1], float(c.r_max[1])),
                 ("eps1", eps[:, 0], float(c.eps_max[0])), ("eps2", eps[:, 1],
                                                             float(c.eps_max[1])),
                 ("eps3", eps[:, 2], float(c.eps_max[2]))]
    worst_rel, worst_row, worst_step = -math.inf, None, None
    viol_any = np.zeros(n, dtype=bool)
    per_row = {}
    for name, x, bound in rows:
        rel = np.abs(x[:last]) / bound - 1.0
        rel = np.where(np.isfinite(rel), rel, np.inf)
        bad = rel > CONSTRAINT_REL_TOL
        viol_any[:last] |= bad
        k = int(np.argmax(rel))
        per_row[name] = {"max_abs": finite_or_none(np.nanmax(np.abs(x[:last]))), "bound": bound,
                         "violations": int(bad.sum())}
        if rel[k] > worst_rel:
            worst_rel, worst_row, worst_step = float(rel[k]), name, k
    first = int(np.argmax(viol_any)) if viol_any.any() else None
    m["constraints"] = {
        "violation_steps": int(viol_any.sum()),
        "worst_relative_excess": finite_or_none(worst_rel),
        "worst_row": worst_row,
        "worst_step": worst_step,
        "first_violation_step": first,
        "first_violation_time": None if first is None else float(first * T),
        "rows": per_row,
    }
    if uses_eso:
        m["max_abs_q"] = finite_or_none(np.nanmax(np.abs(q[valid])))
        sigma = setup.sigma
        if sigma is not None and math.isfinite(sigma):
            inside = (znq <= sigma) & valid
            entry = int(np.argmax(inside)) if inside.any() else None
            m["set_first_entry_time"] = None if entry is None else float(entry * T)
            m["time_in_set"] = float(inside.sum() * T)
            if entry is not None:
                span = (last - entry) * T
                m["time_in_set_after_entry_fraction"] = (
                    float(inside[entry:last].sum() * T / span) if span > 0 else None)
                es = np.stack([v[:, 0] - s[:, 0], v[:, 1] - s[:, 1]], axis=1)[entry:last]
                m["max_tracking_norm_after_entry"] = finite_or_none(
                    np.nanmax(np.linalg.norm(es, axis=1)))
            else:
                m["time_in_set_after_entry_fraction"] = None
                m["max_tracking_norm_after_entry"] = None
        m["max_zeta_norm_Q"] = finite_or_none(np.nanmax(znq[valid]))
    if is_mpc:
        st = status[:last]
        bad = st != "solved"
        counts = dict(Counter(st.astype(str).tolist()))
        fb = int(np.argmax(bad)) if bad.any() else None
        ts = solve_time[:last]
        ts = ts[np.isfinite(ts)]
        m["qp"] = {
            "steps": int(last),
            "not_solved_steps": int(bad.sum()),
            "first_not_solved_step": fb,
            "first_not_solved_status": None if fb is None else str(st[fb]),
            "first_not_solved_detail": None if fb is None or detail is None else str(detail[fb]),
            "status_counts": counts,
            "solve_time_mean_s": float(ts.mean()) if ts.size else None,
            "solve_time_p99_s": float(np.percentile(ts, 99)) if ts.size else None,
            "solve_time_max_s": float(ts.max()) if ts.size else None,
            "iterations_mean": float(iterations[:last].mean()) if last else None,
        }
        sl = slack[:last][np.isfinite(slack[:last])]
        Jp = np.abs(J_star[:last])
        tol = LYAPUNOV_REL_TOL * (Jp[:-1] + Jp[1:]) if last > 1 else np.array([])
        sl_full = slack[: max(last - 1, 0)]
        over = np.isfinite(sl_full) & (sl_full > tol[: len(sl_full)])
        k = int(np.nanargmax(sl_full)) if np.isfinite(sl_full).any() else None
        m["lyapunov"] = {
            "steps_checked": int(sl.size),
            "worst_slack": float(sl.max()) if sl.size else None,
            "worst_step": k,
            "violations": int(over.sum()),
            "sigma": finite_or_none(setup.sigma),
        }
    return m


# --------------------------------------------------------------------------------------------
# checks
# --------------------------------------------------------------------------------------------


def _fmt(x: Any) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.4g}"


def _contradiction(setup: SimSetup, assumptions_ok: bool) -> str:
    if setup.certified and assumptions_ok:
        return (" This is a certified certificate contradicted by the simulation: the "
                "certificate's assumptions held in this run.")
    if setup.certified is None and assumptions_ok:
        return (" The certificate's assumptions held in this run: if the certificate stages "
                "pass, this is a certified certificate contradicted by the simulation.")
    if not assumptions_ok:
        return " (The certificate's assumptions were violated in this run, see .assumptions.)"
    return ""


def assumptions_hold(setup: SimSetup, m: dict) -> tuple[bool, list[str], float]:
    """(all hold, descriptions, margin) for |w_d| ≤ w̄d, |q| ≤ q̄ and |Δd| ≤ Δ̄d."""
    model, t = setup.model, setup.tightening
    items = []
    margins = []
    ok = True
    wmax = float(model.w_max)
    wd = m.get("max_abs_w_d")
    if wd is not None:
        margins.append((wmax - wd) / wmax)
        ok &= wd <= wmax
        items.append(f"max |w_d| = {wd:.4g} {'<=' if wd <= wmax else '>'} w_max = "
                     f"{wmax:.4g} rad/s^2")
    qm = m.get("max_abs_q")
    if qm is not None:
        margins.append((t.q_max - qm) / t.q_max)
        ok &= qm <= t.q_max
        items.append(f"max |q| = {qm:.4g} {'<=' if qm <= t.q_max else '>'} q_max = "
                     f"{t.q_max:.4g}")
    ddm = m.get("max_abs_dd")
    dw = setup.design.constraints.dw_max
    if dw is not None and ddm is not None:
        margins.append((dw - ddm) / dw)
        ok &= ddm <= dw
        items.append(f"max |Δd| = {ddm:.4g} {'<=' if ddm <= dw else '>'} dw_max = {dw:.4g} "
                     f"rad/s^3")
    elif ddm is not None:
        items.append(f"Δd neglected, as in the paper: largest |Δd| seen = {ddm:.4g} rad/s^3 "
                     f"(give constraints.dw_max to include it in the tightening)")
    return bool(ok), items, (min(margins) if margins else math.nan)


def scenario_checks(setup: SimSetup, scenario: Scenario, run: Run | None,
                    prefix: str | None = None) -> list[Check]:
    """The six ``sim.<name>.*`` checks from the scenario's rh-eso-mpc run.

    Margins (positive when the condition holds):

    - ``feasible``: None (a count; the message gives the steps and statuses);
    - ``constraints``: −(largest relative excess |x|/bound − 1) over rows and steps;
    - ``assumptions``: min over (w̄d − max|w_d|)/w̄d, (q̄ − max|q|)/q̄ [, (Δ̄d − max|Δd|)/Δ̄d];
    - ``lyapunov``: −(worst slack)/σ, slack = J*(i+1) − J*(i) + ‖ζ̂(0,i)‖²_Q + ‖h*(0,i)‖²_R − σ;
    - ``bound``: (bound − max ‖e_s‖ after first entry)/bound;
    - ``requirement``: (tracking_error_max − max error after settle_time)/tracking_error_max.
    """
    setup = setup.for_scenario(scenario)
    pre = prefix or f"sim.{scenario.name}"
    key = scenario.key
    if run is None:
        return [Check(f"{pre}.{k}", "skip", None,
                      f"scenario {scenario.name!r} has no rh-eso-mpc run (controllers: "
                      f"{', '.join(scenario.controllers)}): nothing to cross-check",
                      key=f"{key}.controllers") for k in CHECK_KINDS]
    m = run.metrics
    d = setup.design
    T = d.T
    checks: list[Check] = []
    a_ok, a_items, a_margin = assumptions_hold(setup, m)
    div = run.info.get("diverged")
    div_txt = f" The run diverged: {div}." if div else ""
    label = f"scenario {scenario.name!r}"

    # feasible
    qp = m["qp"]
    if qp["not_solved_steps"] == 0 and not div:
        checks.append(Check(f"{pre}.feasible", "pass", None,
                            f"{label}: Prob 1 solved and verified at every one of the "
                            f"{qp['steps']} steps ({setup.tightening.formulation} formulation, "
                            f"{d.mpc.initial_state} initial state)", key="mpc"))
    else:
        fb = qp["first_not_solved_step"]
        counts = ", ".join(f"{k}: {v}" for k, v in qp["status_counts"].items())
        first = ("" if fb is None else
                 f"; first at step {fb} (t = {fb * T:.4g} s): {qp['first_not_solved_status']} "
                 f"({qp['first_not_solved_detail']})")
        detail = str(qp.get("first_not_solved_detail") or "")
        if "terminal set" in detail and "empty" in detail:
            hint = (" The sound terminal set is empty (terminal.sound): no state satisfies "
                    "Prob 1's terminal constraint; change the gains or the bounds.")
        elif fb == 0:
            hint = (" The initial state is outside Prob 1's rows (e.g. |eps1(0)| > h_eps1, "
                    "or the delayed eps1 copies): start the observer closer to the plant, or "
                    "enlarge constraints.eps_max.")
        else:
            hint = (" Prob 1 was feasible at step 0 and lost feasibility later: recursive "
                    "feasibility (Lemma 1 with correction 5) did not hold in this run."
                    + _contradiction(setup, a_ok))
        checks.append(Check(
            f"{pre}.feasible", "fail", None,
            f"{label}: Prob 1 not solved at {qp['not_solved_steps']} of {qp['steps']} steps "
            f"({counts}){first}; those steps used the shifted previous plan (or h = 0).{hint}"
            f"{div_txt}", key="mpc"))

    # constraints
    cm = m["constraints"]
    worst = cm["worst_relative_excess"]
    margin = None if worst is None else -worst
    if cm["violation_steps"] == 0 and not div:
        checks.append(Check(f"{pre}.constraints", "pass", margin,
                            f"{label}: |theta| <= s1_max, |theta'| <= s2_max, |u| <= u_max, "
                            f"|r| <= r_max, |eps| <= h_eps at every step on the true state; "
                            f"tightest row {cm['worst_row']} at {100 * (1 + worst):.1f} % of "
                            f"its bound (step {cm['worst_step']})", key="constraints"))
    else:
        row = cm["worst_row"]
        rowinfo = cm["rows"].get(row, {}) if row else {}
        first = cm["first_violation_step"]
        sat = m["saturated_steps"]
        bad_rows = [k for k, v in cm["rows"].items() if v["violations"]]
        covered = [k for k in bad_rows if k not in ("theta", "omega")]
        if first == 0:
            why = (" The violation starts at step 0: the scenario's initial state is outside "
                   "the constraints.")
        elif not covered:
            why = (" Only theta/theta' rows are violated; they are not rows of Prob 1 (the "
                   "certificate bounds r, eps and u, not the plant state directly): keep the "
                   "reference and the TD (td.r) inside s1_max, s2_max, e.g. a smaller step "
                   "or a slower TD.")
        elif qp["not_solved_steps"]:
            why = (f" Prob 1 was not solved at {qp['not_solved_steps']} steps (see .feasible): "
                   f"the fallback plan is not covered by the certificate.")
        else:
            why = _contradiction(setup, a_ok)
        checks.append(Check(
            f"{pre}.constraints", "fail", margin,
            f"{label}: constraints violated at {cm['violation_steps']} steps (first at step "
            f"{first}, t = {cm['first_violation_time']} s; rows {', '.join(bad_rows)}); worst "
            f"row {row}: max |.| = {_fmt(rowinfo.get('max_abs'))} vs bound "
            f"{_fmt(rowinfo.get('bound'))} ({_fmt(100 * worst)} % over) at step "
            f"{cm['worst_step']}; input saturated at {sat} steps.{div_txt}{why}",
            key="constraints"))

    # assumptions
    txt = "; ".join(a_items)
    if a_ok and not div:
        checks.append(Check(f"{pre}.assumptions", "pass", finite_or_none(a_margin),
                            f"{label}: the certificate's assumptions hold in simulation: {txt}",
                            key="constraints.w_max"))
    else:
        checks.append(Check(
            f"{pre}.assumptions", "fail", finite_or_none(a_margin),
            f"{label}: an assumption of the certificate is violated in this scenario, so the "
            f"certificate does not cover it: {txt}.{div_txt} Increase constraints.w_max (or "
            f"r_max / s1_max for q_max), or reduce the disturbance of the scenario",
            key="constraints.w_max"))

    # lyapunov
    ly = m["lyapunov"]
    sigma = setup.sigma
    if sigma is None or not math.isfinite(sigma):
        checks.append(Check(f"{pre}.lyapunov", "inconclusive", None,
                            f"{label}: no finite ultimate bound sigma, the Lyapunov inequality "
                            f"J*(i+1) - J*(i) <= -|zeta|_Q^2 - |h|_R^2 + sigma cannot be "
                            f"checked (largest J*(i+1) - J*(i) + |zeta|_Q^2 + |h|_R^2 seen: "
                            f"{_fmt(ly.get('worst_decrease'))})", key="mpc"))
    elif ly["steps_checked"] == 0:
        checks.append(Check(f"{pre}.lyapunov", "fail" if qp["not_solved_steps"] else
                            "inconclusive", None,
                            f"{label}: no two consecutive solved steps: the Lyapunov "
                            f"inequality could not be checked", key="mpc"))
    else:
        ws = ly["worst_slack"]
        margin = -ws / sigma if sigma > 0 else -ws
        if ly["violations"] == 0:
            checks.append(Check(
                f"{pre}.lyapunov", "pass", margin,
                f"{label}: J*(i+1) - J*(i) <= -|zeta_hat(0,i)|_Q^2 - |h*(0,i)|_R^2 + sigma at "
                f"all {ly['steps_checked']} consecutive solved steps (sigma = {sigma:.4g}; "
                f"worst slack {ws:.4g} at step {ly['worst_step']}; accepted QP accuracy "
                f"{LYAPUNOV_REL_TOL:.0e} x J*)", key="mpc"))
        else:
            checks.append(Check(
                f"{pre}.lyapunov", "fail", margin,
                f"{label}: the Lyapunov inequality of Theorem 1 fails at {ly['violations']} of "
                f"{ly['steps_checked']} steps: worst J*(i+1) - J*(i) + |zeta|_Q^2 + |h|_R^2 "
                f"exceeds sigma = {sigma:.4g} by {ws:.4g} at step {ly['worst_step']} "
                f"(t = {ly['worst_step'] * T:.4g} s).{div_txt}" + _contradiction(setup, a_ok),
                key="mpc"))

    # bound
    tb = setup.tracking_bound
    if tb is None:
        checks.append(Check(f"{pre}.bound", "inconclusive", None,
                            f"{label}: no finite ultimate bound: the tracking-error bound "
                            f"cannot be compared", key="mpc.Q"))
    else:
        entry = m.get("set_first_entry_time")
        es = m.get("max_tracking_norm_after_entry")
        vac = (" (vacuous: larger than the constraint box)"
               if tb > d.constraints.s1_max else "")
        if entry is None or es is None:
            checks.append(Check(
                f"{pre}.bound", "inconclusive", None,
                f"{label}: the true zeta never entered {{|zeta|_Q^2 <= sigma = {sigma:.4g}}} "
                f"(smallest |zeta|_Q^2 seen: see metrics); the bound {tb:.4g}{vac} is not "
                f"tested by this run", key="mpc.Q"))
        elif es <= tb:
            checks.append(Check(
                f"{pre}.bound", "pass", (tb - es) / tb if tb > 0 else -es,
                f"{label}: after first entry into {{|zeta|_Q^2 <= sigma}} at t = {entry:.4g} s "
                f"the largest |e_s| = {es:.4g} <= certified bound {tb:.4g}{vac}",
                key="mpc.Q"))
        else:
            checks.append(Check(
                f"{pre}.bound", "fail", (tb - es) / tb if tb > 0 else -es,
                f"{label}: after first entry into {{|zeta|_Q^2 <= sigma}} at t = {entry:.4g} s "
                f"the tracking error reaches |e_s| = {es:.4g} > certified bound {tb:.4g}."
                + _contradiction(setup, a_ok), key="mpc.Q"))

    # requirement
    req = d.requirements.tracking_error_max
    err = m["max_tracking_error"]
    st = d.requirements.settle_time or 0.0
    if req is None:
        checks.append(Check(f"{pre}.requirement", "skip", None,
                            f"{label}: no requirements.tracking_error_max given (largest "
                            f"|theta - v0| after t = {st:g} s: {_fmt(err)} rad)",
                            key="requirements.tracking_error_max"))
    elif err is None:
        checks.append(Check(f"{pre}.requirement", "inconclusive", None,
                            f"{label}: the run is shorter than requirements.settle_time = "
                            f"{st:g} s", key="requirements.settle_time"))
    elif err <= req and not div:
        checks.append(Check(f"{pre}.requirement", "pass", (req - err) / req,
                            f"{label}: |theta - v0| <= {err:.4g} rad ({math.degrees(err):.4g} "
                            f"deg) after t = {st:g} s, within tracking_error_max = {req:.4g} "
                            f"rad ({math.degrees(req):.4g} deg)",
                            key="requirements.tracking_error_max"))
    else:
        checks.append(Check(f"{pre}.requirement", "fail", (req - err) / req,
                            f"{label}: |theta - v0| reaches {err:.4g} rad "
                            f"({math.degrees(err):.4g} deg) after t = {st:g} s, more than "
                            f"tracking_error_max = {req:.4g} rad ({math.degrees(req):.4g} deg)."
                            f"{div_txt} Increase the tracking gains k, the settle time, or the "
                            f"requirement", key="requirements.tracking_error_max"))
    return checks


# --------------------------------------------------------------------------------------------
# Monte Carlo
# --------------------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _worker_init(setup: SimSetup, scenario: Scenario | None = None) -> None:
    _WORKER["setup"] = setup
    _WORKER["mpcs"] = {} if scenario is None else {
        scenario.name: setup.for_scenario(scenario).build_mpc()}


def _mc_one(args: tuple[Scenario, MonteCarlo, int, int]) -> dict:
    scenario, mc, k, seed = args
    setup = _WORKER["setup"]
    pert = mc.sample(seed, scenario)
    run = run_scenario(setup, scenario, "rh-eso-mpc", mpc=_WORKER["mpcs"].get(scenario.name),
                       s0=pert["s0"],
                       s_hat0=pert["s_hat0"], disturbance_scale=pert["disturbance_scale"],
                       keep_trajectories=False)
    checks = scenario_checks(setup, scenario, run, prefix="mc")
    return {"run": k, "seed": seed, "perturbation": jsonable(pert), "metrics": run.metrics,
            "checks": {c.id.split(".", 1)[1]: (c.status, c.margin, c.message) for c in checks}}


MC_WORST_METRICS = (  # (metric path, larger is worse)
    ("cost_J", True), ("max_tracking_error", True), ("rms_tracking_error", True),
    ("max_abs_u", True), ("max_abs_w_d", True), ("max_abs_q", True), ("max_abs_dd", True),
    ("constraints.violation_steps", True), ("constraints.worst_relative_excess", True),
    ("qp.not_solved_steps", True), ("qp.solve_time_max_s", True), ("lyapunov.worst_slack", True),
    ("max_tracking_norm_after_entry", True),
)


def _get(m: dict, path: str) -> Any:
    for p in path.split("."):
        if not isinstance(m, dict):
            return None
        m = m.get(p)
    return m


def run_monte_carlo(setup: SimSetup, mc: MonteCarlo, scenario: Scenario, *, jobs: int = 1,
                    progress: Progress | None = None, done0: int = 0, total: int | None = None
                    ) -> tuple[dict, list[Check]]:
    """Monte Carlo runs of the rh-eso-mpc controller on the perturbed scenario.

    Run k uses the seed ``mc.run_seeds()[k]`` whatever the number of workers, so the result
    is the same for any ``jobs``. Returns (summary, checks ``sim.monte_carlo.*``).
    """
    seeds = mc.run_seeds()
    tasks = [(scenario, mc, k, s) for k, s in enumerate(seeds)]
    total = total if total is not None else len(tasks)
    results: list[dict] = []
    if jobs <= 1 or len(tasks) <= 1:
        _worker_init(setup, scenario)
        for j, tsk in enumerate(tasks):
            results.append(_mc_one(tsk))
            if progress:
                progress(done0 + j + 1, total, f"monte carlo {j + 1}/{len(tasks)}")
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx,
                                 initializer=_worker_init, initargs=(setup, scenario)) as ex:
            for j, res in enumerate(ex.map(_mc_one, tasks, chunksize=1)):
                results.append(res)
                if progress:
                    progress(done0 + j + 1, total, f"monte carlo {j + 1}/{len(tasks)}")
    results.sort(key=lambda r: r["run"])
    worst: dict[str, Any] = {}
    for path, _larger in MC_WORST_METRICS:
        best = None
        for r in results:
            v = _get(r["metrics"], path)
            if v is None or not isinstance(v, int | float) or not math.isfinite(v):
                continue
            if best is None or v > best[0]:
                best = (v, r)
        if best is not None:
            worst[path] = {"value": best[0], "run": best[1]["run"], "seed": best[1]["seed"],
                           "perturbation": best[1]["perturbation"]}
    per_check: dict[str, Any] = {}
    checks: list[Check] = []
    for kind in CHECK_KINDS:
        statuses = [r["checks"][kind][0] for r in results]
        counts = {s: statuses.count(s) for s in sorted(set(statuses))}
        fails = [r for r in results if r["checks"][kind][0] == "fail"]
        margins = [(r["checks"][kind][1], r) for r in results
                   if r["checks"][kind][1] is not None]
        wm = min(margins, key=lambda x: x[0]) if margins else None
        per_check[kind] = {"status_counts": counts,
                           "worst_margin": None if wm is None else finite_or_none(wm[0]),
                           "worst_seed": None if wm is None else wm[1]["seed"]}
        base = (f"Monte Carlo, {mc.runs} runs of scenario {scenario.name!r} (seed {mc.seed}): "
                f"{', '.join(f'{k}: {v}' for k, v in counts.items())}")
        cid = f"sim.monte_carlo.{kind}"
        margin = None if wm is None else finite_or_none(wm[0])
        if fails:
            f0 = fails[0]
            checks.append(Check(cid, "fail", margin,
                                f"{base}; first failing run {f0['run']} (seed {f0['seed']}, "
                                f"perturbation {f0['perturbation']}): {f0['checks'][kind][2]}",
                                key="monte_carlo"))
        elif all(s == "pass" for s in statuses):
            extra = ("" if wm is None else
                     f"; worst margin {wm[0]:.4g} (run {wm[1]['run']}, seed {wm[1]['seed']})")
            checks.append(Check(cid, "pass", margin, base + extra, key="monte_carlo"))
        elif all(s == "skip" for s in statuses):
            checks.append(Check(cid, "skip", None, base, key="monte_carlo"))
        else:
            checks.append(Check(cid, "inconclusive", margin, base, key="monte_carlo"))
    summary = {"runs": mc.runs, "seed": mc.seed, "scenario": scenario.name,
               "settings": mc.to_dict(), "worst": worst, "checks": per_check,
               "per_run": [{"run": r["run"], "seed": r["seed"],
                            "perturbation": r["perturbation"],
                            "statuses": {k: v[0] for k, v in r["checks"].items()},
                            "cost_J": r["metrics"].get("cost_J"),
                            "max_tracking_error": r["metrics"].get("max_tracking_error")}
                           for r in results]}
    return summary, checks


# --------------------------------------------------------------------------------------------
# entry point
# --------------------------------------------------------------------------------------------


def _qp_stats(mpc, runs: list[Run]) -> dict:
    data = mpc.data
    times, iters, counts = [], [], {}
    for r in runs:
        if r.controller != "rh-eso-mpc":
            continue
        q = r.metrics.get("qp", {})
        for k, v in q.get("status_counts", {}).items():
            counts[k] = counts.get(k, 0) + v
        if r.qp_solve_time is not None:
            times.append(r.qp_solve_time)
            iters.append(r.qp_iterations)
    all_t = np.concatenate(times) if times else np.array([])
    all_t = all_t[np.isfinite(all_t)]
    all_i = np.concatenate(iters) if iters else np.array([])
    return {
        "solver": mpc.solver,
        "formulation": mpc.formulation,
        "variables": int(mpc.n),
        "variables_full": int(data.n_full),
        "rows": int(data.A.shape[0]),
        "parameter_only_rows": len(data.names_p),
        "solves": int(all_t.size),
        "status_counts": counts,
        "solve_time_mean_s": float(all_t.mean()) if all_t.size else None,
        "solve_time_p99_s": float(np.percentile(all_t, 99)) if all_t.size else None,
        "solve_time_max_s": float(all_t.max()) if all_t.size else None,
        "iterations_mean": float(all_i.mean()) if all_i.size else None,
        "iterations_max": int(all_i.max()) if all_i.size else None,
        "notes": list(mpc.notes),
    }


def simulate_design(design, model, *, P, tightening, terminal, sigma, jobs: int = 1,
                    progress: Progress | None = None, scenario: str | None = None,
                    keep_trajectories: bool = True, qp_solver: str = "clarabel",
                    certified: bool | None = None) -> tuple[SimulationResult, list[Check]]:
    """Simulation stage: every scenario (or the named one) for each of its controllers,
    plus Monte Carlo when ``design.monte_carlo`` is set.

    Parameters
    ----------
    design : Design
        With validated :class:`~pamcert.design.scenario.Scenario` objects in ``design.scenarios``.
    model : pamcert.model.Model
    P : ndarray (8, 8)
        Terminal weight (LMI stage).
    tightening : pamcert.certificate.tightening.Tightening
        For the design's formulation.
    terminal : pamcert.certificate.terminal.TerminalSets or None
    sigma : float or None
        Ultimate bound σ (bound stage).
    jobs : int
        Worker processes for the Monte Carlo runs.
    progress : callable, optional
        ``progress(done, total, label)``.
    scenario : str, optional
        Only this scenario (Monte Carlo runs only if it is the perturbed one).
    keep_trajectories : bool
    qp_solver : {"clarabel", "daqp"}
        QP solver of the MPC (default Clarabel; DAQP is a warm-started active-set option).
    certified : bool, optional
        Whether the certificate stages certified the design; a failing cross-check of a
        certified design under its assumptions is then reported as a contradiction.

    Returns
    -------
    (SimulationResult, list of Check)
    """
    scenarios = [s for s in design.scenarios if scenario is None or s.name == scenario]
    if scenario is not None and not scenarios:
        raise ValueError(f"no scenario named {scenario!r}")
    setup = SimSetup(design=design, model=model, P=np.asarray(P, dtype=float),
                     tightening=tightening, terminal=terminal,
                     sigma=None if sigma is None else float(sigma), solver=qp_solver,
                     certified=certified)
    mpcs: dict[str, Any] = {}

    def mpc_for(s: Scenario):
        f = s.formulation or design.mpc.formulation
        if f not in mpcs:
            mpcs[f] = setup.for_scenario(s).build_mpc()
        return mpcs[f]

    mc = design.monte_carlo
    mc_scen = None
    if isinstance(mc, MonteCarlo):
        mc_scen = next((s for s in scenarios if s.name == mc.scenario), None)
    total = sum(len(s.controllers) for s in scenarios) + (mc.runs if mc_scen else 0)
    done = 0
    runs: list[Run] = []
    checks: list[Check] = []
    for s in scenarios:
        mpc_run = None
        for ctrl in s.controllers:
            run = run_scenario(setup, s, ctrl, mpc=mpc_for(s) if ctrl == "rh-eso-mpc" else None,
                               keep_trajectories=keep_trajectories)
            if ctrl == "rh-eso-mpc":
                mpc_run = run
            runs.append(run)
            done += 1
            if progress:
                progress(done, total, f"{s.name} / {ctrl}")
        checks += scenario_checks(setup, s, mpc_run)
    summary = None
    if mc_scen is not None:
        summary, mc_checks = run_monte_carlo(setup, mc, mc_scen, jobs=jobs, progress=progress,
                                             done0=done, total=total)
        checks += mc_checks
    main = mpcs.get(design.mpc.formulation) or (next(iter(mpcs.values())) if mpcs
                                                  else setup.build_mpc())
    stats = _qp_stats(main, [r for r in runs if r.info.get("formulation")
                             in (None, main.formulation)])
    if len(mpcs) > 1:
        stats["other_formulations"] = {
            f: _qp_stats(m, [r for r in runs if r.info.get("formulation") == f])
            for f, m in mpcs.items() if m is not main}
    notes = ["Δd neglected in the certificate (as in the paper); the simulation reports the "
             "largest |Δd|"] if design.constraints.dw_max is None else []
    for m in mpcs.values():
        notes += [f"{m.formulation}: {n}" for n in m.notes]
    result = SimulationResult(runs=tuple(runs), monte_carlo=summary, qp_stats=stats,
                              checks=tuple(checks), scenarios=tuple(scenarios),
                              notes=tuple(notes))
    return result, checks
