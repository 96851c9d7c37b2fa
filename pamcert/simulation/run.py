"""One closed-loop run: :class:`SimSetup`, :func:`run_scenario` and its record :class:`Run`.

The simulation runs the real thing (docs/derivation.md §1, §2, §9, §10): the nonlinear plant
(:mod:`pamcert.simulation.plant`), Han's TD (:mod:`pamcert.simulation.td`), the RH-ESO (9)–(11)
with the decisions l(i), and Prob 1 solved every sampling period
(:mod:`pamcert.simulation.mpc`), plus the ADRC and PD baselines; every controller is a
:class:`~pamcert.simulation.controllers.Controller` built once before the loop.

One step i (t_i = iT), all SI, angles in radians:

1. measure y = θ(t_i); v0 = reference(t_i); fhan(v1 − v0, v2); q = T fhan + T b1 ŝ1;
2. the controller returns (u, c, l) from the :class:`~pamcert.simulation.controllers.Observation`
   (RH-ESO + MPC: r = (v1 − ŝ1, v2 − ŝ2), e1 = y − ŝ1, builds ζ̂(0, i), solves Prob 1 and
   applies ĥ*(0, i));
3. the plant applies clip(u, −ū, ū) over the period (a clip is a constraint violation);
4. the ESO is updated with the *applied* input (so that the ESO error obeys (12)–(14) exactly on
   the design plant), the TD with fhan.

True quantities recorded per step: ε = (θ − ŝ1, θ' − ŝ2, w_d − ŝ3) with w_d the lumped
disturbance at the applied input, Δd(i) = (w_d(i+1) − w_d(i))/T, q(i), and the true
ζ = [r; ε1, ε2, ε3, ε1(i−1..i−3)] (virtual past of the true ε(0) before i = 0). The oracle
initial state of the MPC uses ε3(i) = w_d(θ(i), u(i−1)) − ŝ3(i): u(i) itself depends on the
MPC's solution.

A run of duration D has :func:`~pamcert.simulation.steps.steps_of` (D, T) steps. It starts
with the TD at ``initial.v`` (default θ(0), θ'(0)); the MPC's history before i = 0 is the
virtual past of :mod:`pamcert.simulation.controllers`. A scenario may override
``[mpc].formulation`` and ``[mpc].initial_state`` (:meth:`SimSetup.for_scenario`); its checks
then speak for that formulation, never for the design's certificate. The metrics are
:class:`~pamcert.simulation.metrics.RunMetrics`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pamcert.certificate.bound import M_TRACKING
from pamcert.design.scenario import Scenario
from pamcert.jsonutil import jsonable
from pamcert.plant import PlantModel
from pamcert.simulation.controllers import (
    Observation,
    eso_step,
    make_controller,
    stack_rows,
    virtual_history,
)
from pamcert.simulation.local import local_bound_metrics, state_history
from pamcert.simulation.metrics import (
    RunMetrics,
    constraint_metrics,
    effective_disturbance,
    lyapunov_decrease,
    lyapunov_metrics,
    observer_metrics,
    qp_metrics,
    smoothness_metrics,
    tracking_metrics,
)
from pamcert.simulation.plant import PlantDiverged, make_plant
from pamcert.simulation.sampled_crosscheck import real_loop_states, sampled_local_metrics
from pamcert.simulation.steps import steps_of
from pamcert.simulation.td import td_step

__all__ = [
    "PROGRESS_EVERY",
    "SimulationBudgetExceeded",
    "DIVERGENCE_ANGLE",
    "DIVERGENCE_ESTIMATE",
    "TRAJECTORY_FIELDS",
    "Run",
    "SimSetup",
    "run_scenario",
]

DIVERGENCE_ANGLE = 1e3
"""|θ| [rad] beyond which a run is declared diverged."""
DIVERGENCE_ESTIMATE = 1e12
"""|ŝ| (SI) beyond which a run is declared diverged (the observer is unstable)."""


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.asarray(a)
    a.setflags(write=False)
    return a


TRAJECTORY_FIELDS = ("t", "reference", "v1", "v2", "theta", "omega", "s_hat", "eps", "r", "u",
                     "u_applied", "c", "l", "J_star", "qp_status", "lyapunov_slack", "w_d", "q",
                     "dd", "zeta_hat", "zeta_norm_Q")
"""The trajectories of a :class:`Run` written to the JSON with ``include_trajectories``."""
_ALWAYS_KEPT = ("qp_solve_time", "qp_iterations")


@dataclass(frozen=True)
class Run:
    """One closed-loop run of one controller on one scenario.

    Trajectories (length n = :func:`~pamcert.simulation.steps.steps_of` (duration, T),
    sample i at t_i = iT; None when not kept):
    ``t``, ``reference`` (v0), ``v1``, ``v2`` (TD), ``theta``, ``omega``, ``s_hat`` (n, 3),
    ``eps`` (n, 3) true ESO errors, ``r`` (n, 2), ``u`` (commanded), ``u_applied`` (saturated),
    ``c``, ``l`` (n, 3), ``J_star`` (NaN when not solved), ``qp_status`` (str; "" for the
    baselines), ``lyapunov_slack`` (n; NaN where undefined), ``w_d``, ``q``, ``dd`` (Δd),
    ``zeta_hat`` (n, 8) the MPC's ζ̂(0, i), ``zeta_norm_Q`` (‖ζ(i)‖²_Q of the true ζ).
    Estimates and ESO quantities are NaN for the PD baseline.
    """

    scenario: str
    controller: str
    metrics: RunMetrics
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
        """Whether the trajectories were kept (``keep_trajectories``)."""
        return self.t is not None

    def to_dict(self, include_trajectories: bool = False) -> dict:
        """JSON-native: scenario, controller, metrics, info (and trajectories if asked)."""
        out = {"scenario": self.scenario, "controller": self.controller,
               "metrics": jsonable(self.metrics.to_dict()), "info": jsonable(self.info)}
        if include_trajectories and self.has_trajectories:
            out["trajectories"] = {name: jsonable(getattr(self, name))
                                   for name in TRAJECTORY_FIELDS}
        return out


@dataclass(frozen=True)
class SimSetup:
    """What every run of a design needs, built once (picklable for worker processes).

    Parameters
    ----------
    design : Design
    model : pamcert.model.Model
    P : ndarray (8, 8)
        Terminal weight (LMI stage).
    tightening : pamcert.certificate.tightening.Tightening
        Of the formulation the runs use.
    terminal : pamcert.certificate.terminal.TerminalSets or None
    sigma : float or None
        Ultimate bound σ of that tightening.
    solver : {"clarabel", "daqp"}
        QP solver of the MPC.
    certified : bool or None
        Whether the certificate stages certified the design (None: not known), for the
        wording of a failed cross-check.
    local : pamcert.simulation.local.LocalBoundTest or None
        O and the transient bounds of the local bound (docs/derivation.md §15); None when
        the certificate claims none. Dropped for a scenario of another formulation.
    sampled_local : pamcert.certificate.sampled_loop.SampledPolytope or None
        The real sampled loop's invariant polytope (``sim.<name>.sampled_local``); None when
        the certificate proved no ``sampled.local_invariant``. Dropped for a scenario of
        another formulation or initial state (another controller).
    """

    design: Any
    model: Any
    P: np.ndarray
    tightening: Any
    terminal: Any
    sigma: float | None
    solver: str = "clarabel"
    certified: bool | None = None
    local: Any = None
    sampled_local: Any = None

    @property
    def tracking_bound(self) -> float | None:
        """‖M‖₂ λ_min(Q)^{−1/2} σ^{1/2} (docs/derivation.md §8) or None without σ."""
        if self.sigma is None or not math.isfinite(self.sigma):
            return None
        Q = np.asarray(self.design.mpc.Q, dtype=float)
        lam = float(np.linalg.eigvalsh(0.5 * (Q + Q.T))[0])
        return float(np.linalg.norm(M_TRACKING, 2) * math.sqrt(max(self.sigma, 0.0) / lam))

    def for_scenario(self, scenario: Scenario) -> SimSetup:
        """This setup with the scenario's ``formulation`` / ``initial_state`` overrides.

        Returns ``self`` when the scenario overrides nothing (or the setup is already the
        scenario's). Another formulation is tightened and bounded anew and marked
        ``certified=False``: the certificate speaks for the design's formulation only.
        """
        d = self.design
        f = scenario.formulation or d.mpc.formulation
        ist = scenario.initial_state or d.mpc.initial_state
        if f == self.tightening.formulation and ist == d.mpc.initial_state:
            return self
        design = dataclasses.replace(d, mpc=dataclasses.replace(d.mpc, formulation=f,
                                                                initial_state=ist))
        if f == self.tightening.formulation:  # another ζ̂(0): not the real loop certified
            return dataclasses.replace(self, design=design, sampled_local=None)
        from pamcert.certificate.bound import ultimate_bound
        from pamcert.certificate.tightening import tighten

        t, _ = tighten(design, self.model, formulation=f)
        sigma = ultimate_bound(design, self.model, t, self.P)[0].sigma
        return dataclasses.replace(self, design=design, tightening=t,
                                   sigma=float(sigma), certified=False, local=None,
                                   sampled_local=None)

    def build_mpc(self):
        """Prob 1 of this setup (:func:`pamcert.simulation.mpc.problem_from_certificate`)."""
        from pamcert.simulation.mpc import problem_from_certificate

        d = self.design
        return problem_from_certificate(
            self.model, P=self.P, tightening=self.tightening, terminal=self.terminal,
            Q=d.mpc.Q, R=d.mpc.R, horizon=d.mpc.horizon, formulation=self.tightening.formulation,
            u_max=d.constraints.u_max, solver=self.solver)


PROGRESS_EVERY = 50
"""Steps between two ``on_steps`` calls (and deadline checks) of :func:`run_scenario`."""


class SimulationBudgetExceeded(Exception):
    """A run passed the wall-clock deadline of the simulation stage.

    Attributes
    ----------
    steps_done, steps : int
        Steps simulated before the deadline, and the run's total.
    """

    def __init__(self, steps_done: int, steps: int) -> None:
        super().__init__(f"deadline passed after {steps_done} of {steps} steps")
        self.steps_done = steps_done
        self.steps = steps


def run_scenario(setup: SimSetup, scenario: Scenario, controller: str, *, mpc=None,
                 s0: tuple[float, float] | None = None,
                 s_hat0: tuple[float, float, float] | None = None,
                 disturbance_scale: float = 1.0, keep_trajectories: bool = True,
                 plant_parameters: dict[str, float] | None = None,
                 deadline: float | None = None,
                 on_steps: Callable[[int, int], None] | None = None) -> Run:
    """Simulate ``controller`` on ``scenario`` and compute its metrics.

    Parameters
    ----------
    setup : SimSetup
    scenario : Scenario
    controller : {"rh-eso-mpc", "adrc", "pd"}
        See :func:`~pamcert.simulation.controllers.make_controller`.
    mpc : pamcert.simulation.mpc.MPCProblem, optional
        Reused across runs (built from ``setup`` when None and needed).
    s0, s_hat0, disturbance_scale
        Monte Carlo perturbations (default: the scenario's).
    keep_trajectories : bool
        Keep the arrays on the Run (metrics are always computed).
    plant_parameters : dict, optional
        Parameters of the true plant that differ from ``[plant]`` (a Monte Carlo draw from
        ``[plant.range]``); the controller keeps the nominal b0, b1 (docs/derivation.md §12).
        Default: the scenario's ``true_plant``.
    deadline : float, optional
        A :func:`time.monotonic` time; checked every :data:`PROGRESS_EVERY` steps.
    on_steps : callable, optional
        ``on_steps(steps_done, steps)`` every :data:`PROGRESS_EVERY` steps and at the end.

    Returns
    -------
    Run

    Raises
    ------
    SimulationBudgetExceeded
        The deadline passed before the last step (the partial run is discarded).
    """
    setup = setup.for_scenario(scenario)
    d, model = setup.design, setup.model
    T = d.T
    coef = model.coefficients
    b0, b1 = coef.b0, coef.b1
    n = steps_of(scenario.duration, T)
    s0 = scenario.s0 if s0 is None else s0
    s_hat0 = scenario.s_hat0 if s_hat0 is None else s_hat0
    true_b0, true_b1, true_kw, true_gl = b0, b1, coef.kw, coef.g_over_l
    if plant_parameters is None and scenario.true_plant:
        plant_parameters = dict(scenario.true_plant)
    if plant_parameters:
        tc = PlantModel.of(d.plant).drawn(plant_parameters)
        true_b0, true_b1, true_kw, true_gl = tc.b0, tc.b1, tc.kw, tc.g_over_l
    plant = make_plant(scenario.plant, T=T, b0=true_b0, b1=true_b1, kw=true_kw,
                       g_over_l=true_gl, u_max=d.constraints.u_max,
                       d=scenario.d, f=scenario.f, substeps=scenario.substeps,
                       disturbance_scale=disturbance_scale, path=d.source.path,
                       key=scenario.key,
                       b0_nominal=b0 if plant_parameters else None,
                       b1_nominal=b1 if plant_parameters else None)
    step = plant.stepper()
    wd_of = plant.disturbance_fn()
    ctrl = make_controller(controller, setup, scenario, mpc)
    beta = ctrl.beta

    ref = scenario.reference
    r_s, h0 = d.td.r, d.td.h0
    theta, omega = float(s0[0]), float(s0[1])
    if isinstance(s_hat0, str):  # "plant": the observer starts on the plant, ε(0) = 0
        s_hat0 = (theta, omega, wd_of(0.0, theta, omega, 0.0))
    sh = tuple(float(x) for x in s_hat0)
    v1, v2 = (theta, omega) if scenario.v0 is None else (float(scenario.v0[0]),
                                                          float(scenario.v0[1]))
    eps0 = (theta - sh[0], omega - sh[1], wd_of(0.0, theta, omega, 0.0) - sh[2])
    ctrl.start(n, eps0)
    uses_eso = ctrl.uses_eso
    true_past = virtual_history(eps0, T, b1, beta, 3) if uses_eso else [math.nan] * 3

    tt = np.arange(n) * T
    # per-step values go to flat lists (an append costs a fraction of a numpy row assignment)
    # and become the (n, ·) arrays after the loop; a step not reached is NaN
    L_ref: list[float] = []
    L_v: list[float] = []
    L_s: list[float] = []
    L_u: list[float] = []
    L_ua: list[float] = []
    L_wd: list[float] = []
    L_sh: list[float] = []
    L_eps: list[float] = []
    L_r: list[float] = []
    L_c: list[float] = []
    L_l: list[float] = []
    L_q: list[float] = []
    decide = ctrl.decide
    saturate = plant.saturate
    oracle = ctrl.needs_oracle
    eps_or = None
    u_prev = 0.0
    diverged_at: int | None = None
    diverged_msg = ""
    T_b1 = T * b1
    t_start = time.perf_counter()
    last = n
    for i in range(n):
        if i % PROGRESS_EVERY == 0 and i:
            if on_steps is not None:
                on_steps(i, n)
            if deadline is not None and time.monotonic() > deadline:
                raise SimulationBudgetExceeded(i, n)
        t = i * T
        v0 = ref(t)
        v1_next, v2_next, fh = td_step(v1, v2, v0, r_s, h0, T)
        L_ref.append(v0)
        L_v += (v1, v2)
        L_s += (theta, omega)
        if oracle:  # ε3 at u(i−1): u(i) depends on the MPC's solution
            eps_or = (omega - sh[1], wd_of(t, theta, omega, u_prev) - sh[2])
        u, c, lv = decide(i, Observation(v0, v1, v2, theta, sh, eps_or))
        ua, _ = saturate(u)
        L_u.append(u)
        L_ua.append(ua)
        wd = wd_of(t, theta, omega, ua)
        L_wd.append(wd)
        if uses_eso:
            e1 = theta - sh[0]
            L_q.append(T * fh + T_b1 * sh[0])  # q = T fhan + T b1 ŝ1
            L_sh += sh
            L_r += (v1 - sh[0], v2 - sh[1])
            L_c.append(c)
            L_l += lv
            L_eps += (e1, omega - sh[1], wd - sh[2])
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
    if on_steps is not None:
        on_steps(n, n)

    def filled(flat: list[float], *tail: int, default: float = np.nan) -> np.ndarray:
        arr = np.full((n, *tail), np.nan)
        if flat:
            width = tail[0] if tail else 1
            arr[:len(flat) // width] = stack_rows(flat, *tail)
        elif default == 0.0:  # not recorded (no observer): zero over the steps reached
            arr[:last] = 0.0
        return arr

    A_ref, A_v, A_s = filled(L_ref), filled(L_v, 2), filled(L_s, 2)
    A_u, A_ua, A_wd = filled(L_u), filled(L_ua), filled(L_wd)
    A_sh, A_eps, A_r, A_q = filled(L_sh, 3), filled(L_eps, 3), filled(L_r, 2), filled(L_q)
    A_c, A_l = filled(L_c, default=0.0), filled(L_l, 3, default=0.0)

    dd = np.full(n, np.nan)
    dd[:-1] = np.diff(A_wd) / T
    if d.certificate.scope == "sampled-plant" and scenario.plant != "design":
        # the sampled-plant certificate bounds the effective disturbance of the samples
        # (the one that makes row 2 of (3) exact), so that is what the run measures
        A_wd, dd, _eta1 = effective_disturbance(A_s[:, 0], A_s[:, 1], A_ua, T, b0, b1)
    # true ζ with the delayed ε1 copies (virtual past of the true ε(0) before i = 0)
    e1_all = np.concatenate([np.array(true_past[::-1]), A_eps[:, 0]])
    zeta = np.column_stack([A_r, A_eps, e1_all[2:n + 2], e1_all[1:n + 1], e1_all[0:n]])
    Q = np.asarray(d.mpc.Q, dtype=float)
    znq = np.einsum("ij,jk,ik->i", zeta, Q, zeta) if uses_eso else np.full(n, np.nan)

    c = d.constraints
    rows = [("theta", A_s[:, 0], c.s1_max), ("omega", A_s[:, 1], c.s2_max), ("u", A_u, c.u_max)]
    if uses_eso:
        rows += [("r1", A_r[:, 0], float(c.r_max[0])), ("r2", A_r[:, 1], float(c.r_max[1])),
                 ("eps1", A_eps[:, 0], float(c.eps_max[0])),
                 ("eps2", A_eps[:, 1], float(c.eps_max[1])),
                 ("eps3", A_eps[:, 2], float(c.eps_max[2]))]
    kw: dict[str, Any] = tracking_metrics(
        t=tt, reference=A_ref, theta=A_s[:, 0], omega=A_s[:, 1], u=A_u, u_applied=A_ua,
        w_d=A_wd, dd=dd, T=T, u_max=c.u_max, settle_time=d.requirements.settle_time, last=last)
    kw["constraints"] = constraint_metrics(rows, T=T, last=last, n=n)
    if uses_eso:
        kw["observer"] = observer_metrics(q=A_q, zeta_norm_Q=znq, v=A_v, s=A_s,
                                          sigma=setup.sigma, T=T, last=last)

    beta_arr = np.asarray(d.gains.beta, dtype=float)
    h1 = float(c.eps_max[0])
    kw["smoothness"] = smoothness_metrics(
        t=tt, u=A_u, l=A_l if ctrl.qp is not None else None, T=T, u_max=c.u_max,
        settle_time=d.requirements.settle_time, last=last,
        l_scales=tuple(float(b * h1) for b in beta_arr))
    rec = ctrl.qp
    J_star = np.full(n, np.nan)
    status = np.full(n, "", dtype=object)
    slack = np.full(n, np.nan)
    if rec is not None:
        J_star = rec.J_star
        status = np.array([s if s is not None else "not run" for s in rec.status], dtype=object)
        slack, worst_dec = lyapunov_decrease(J_star=J_star, zeta_hat=rec.zeta_hat, h=rec.h,
                                             status=status, Q=Q,
                                             R=np.asarray(d.mpc.R, dtype=float),
                                             sigma=setup.sigma)
        kw["qp"] = qp_metrics(status=status, detail=rec.solver_status,
                              solve_time=rec.solve_time, iterations=rec.iterations, last=last)
        kw["lyapunov"] = lyapunov_metrics(slack=slack, J_star=J_star, sigma=setup.sigma,
                                          worst_decrease=worst_dec, last=last)
        if setup.local is not None:
            kw["local_bound"] = local_bound_metrics(
                setup.local, state_history(zeta, A_l), T=T, last=last)
        if setup.sampled_local is not None:
            kw["sampled_local"] = sampled_local_metrics(setup.sampled_local, real_loop_states(
                A_s[:, 0], A_s[:, 1], A_sh, A_v[:, 0], A_v[:, 1], A_l), T=T, last=last, u=A_ua)
    metrics = RunMetrics(**kw, wall_time_s=wall,
                         steps_per_second=last / wall if wall > 0 else None)
    is_mpc = rec is not None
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
        "qp_notes": list(rec.notes) if is_mpc else [],
        "gains": ctrl.gains(),
        "s0": list(s0),
        "s_hat0": list(s_hat0),
        "disturbance_scale": disturbance_scale,
    }
    qp_arrays = {"qp_solve_time": None if rec is None else rec.solve_time,
                 "qp_iterations": None if rec is None else rec.iterations}
    if not keep_trajectories:
        return Run(scenario.name, controller, metrics, info, **qp_arrays)
    return Run(
        scenario.name, controller, metrics, info, **qp_arrays, t=tt, reference=A_ref, v1=A_v[:, 0],
        v2=A_v[:, 1], theta=A_s[:, 0], omega=A_s[:, 1], s_hat=A_sh, eps=A_eps, r=A_r, u=A_u,
        u_applied=A_ua, c=A_c, l=A_l, J_star=J_star, qp_status=status.astype(str),
        lyapunov_slack=slack, w_d=A_wd, q=A_q, dd=dd,
        zeta_hat=rec.zeta_hat if rec is not None else np.full((n, 8), np.nan),
        zeta_norm_Q=znq)
