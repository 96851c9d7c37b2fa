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

The loop is a :class:`_StepKernel` (everything bound once, the steps run in blocks of
:data:`PROGRESS_EVERY` with the progress call and the deadline check between blocks); what can
be formed from the recorded values (ε, r, Δd, ζ, the metrics) is formed after the loop, and the
RH-ESO + MPC controller checks DAQP's solutions once after the run
(:meth:`~pamcert.simulation.controllers.Controller.finish`): when that check fails the run is
repeated with every step checked as it is taken, so each step's status is the one the per-step
check gives.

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
    QPRecords,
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
from pamcert.simulation.td import fhan, td_step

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
    sampled_local : pamcert.certificate.sampled.SampledPolytope or None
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


@dataclass
class _Trace:
    """The per-step values of one run, as flat lists (an append costs a fraction of a numpy row
    assignment; :meth:`arrays` makes the (n, ·) arrays after the loop)."""

    ref: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)  # v1, v2 a step
    s: list[float] = field(default_factory=list)  # θ, θ' a step
    u: list[float] = field(default_factory=list)
    ua: list[float] = field(default_factory=list)
    wd: list[float] = field(default_factory=list)
    sh: list[float] = field(default_factory=list)  # ŝ1..ŝ3 a step (observer only)
    c: list[float] = field(default_factory=list)  # (a controller without QP records)
    l: list[float] = field(default_factory=list)  # noqa: E741 - l1..l3 a step (likewise)
    q: list[float] = field(default_factory=list)

    def arrays(self, n: int, last: int, h: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The (n, ·) arrays; a step not reached is NaN. c, l are the QP records' ĥ = [c; l]
        (``h``, (n, 4)) when given, else what was recorded, else zero over the steps reached.
        ε = (θ − ŝ1, θ' − ŝ2, w_d − ŝ3) and r = (v1 − ŝ1, v2 − ŝ2) are formed here from the
        recorded values (the loop's own differences, element by element: the same numbers)."""

        def filled(flat: list[float], *tail: int, default: float = np.nan) -> np.ndarray:
            arr = np.full((n, *tail), np.nan)
            if flat:
                width = tail[0] if tail else 1
                arr[:len(flat) // width] = stack_rows(flat, *tail)
            elif default == 0.0:  # not recorded (no observer): zero over the steps reached
                arr[:last] = 0.0
            return arr

        A = {"reference": filled(self.ref), "v": filled(self.v, 2), "s": filled(self.s, 2),
             "u": filled(self.u), "u_applied": filled(self.ua), "w_d": filled(self.wd),
             "s_hat": filled(self.sh, 3), "q": filled(self.q),
             "c": filled(self.c, default=0.0), "l": filled(self.l, 3, default=0.0)}
        if h is not None:
            A["c"][:last] = h[:last, 0]
            A["l"][:last] = h[:last, 1:4]
        sh, s = A["s_hat"], A["s"]
        A["eps"] = np.column_stack([s[:, 0] - sh[:, 0], s[:, 1] - sh[:, 1],
                                    A["w_d"] - sh[:, 2]])
        A["r"] = A["v"] - sh[:, :2]
        return A


@dataclass(frozen=True)
class _LoopEnd:
    """How a loop ended: steps reached (``last``), the divergence (step and message) and the
    loop's wall-clock time [s]."""

    last: int
    diverged_at: int | None
    diverged: str
    wall: float


@dataclass
class _LoopState:
    """The loop's state at step 0: plant (θ, θ'), observer ŝ, TD (v1, v2)."""

    theta: float
    omega: float
    s_hat: tuple[float, float, float]
    v1: float
    v2: float


class _StepKernel:
    """One closed loop ready to run: the plant's period map, the TD, the controller and the
    RH-ESO with their constants, all bound once (the loop is the simulation's hot path).

    Parameters
    ----------
    setup : SimSetup
        Already specialised for the scenario.
    scenario : Scenario
    ctrl : pamcert.simulation.controllers.Controller
    plant : pamcert.simulation.plant.SimPlant
        The true plant.
    """

    def __init__(self, setup: SimSetup, scenario: Scenario, ctrl, plant) -> None:
        d = setup.design
        coef = setup.model.coefficients
        self.T, self.b0, self.b1 = d.T, coef.b0, coef.b1
        self.reference = scenario.reference
        self.td = (d.td.r, d.td.h0)
        self.ctrl = ctrl
        self.step = plant.stepper()
        self.saturate, self.u_max = plant.saturate, plant.u_max
        self.wd_of = plant.disturbance_fn()
        self._keep_h = True  # record c, l in the loop (set per run: not when the QP records them)

    def run(self, x: _LoopState, n: int, eps0: tuple[float, float, float], *,
            deadline: float | None = None, on_steps: Callable[[int, int], None] | None = None
            ) -> tuple[_Trace, _LoopEnd]:
        """Run ``n`` steps from ``x`` (true ε(0) ``eps0``): the trace and how the loop ended.

        The controller may defer its per-step checks to the end of the run
        (:meth:`~pamcert.simulation.controllers.Controller.finish`); when one fails there, the
        run is repeated with every step checked as it is taken.

        Raises
        ------
        SimulationBudgetExceeded
            The deadline passed before the last step.
        """
        ctrl = self.ctrl
        finish = getattr(ctrl, "finish", None)  # (a controller of the older protocol: none)
        if finish is None:
            ctrl.start(n, eps0)
            return self._loop(x, n, deadline, on_steps)
        ctrl.start(n, eps0, defer_checks=True)
        trace, end = self._loop(x, n, deadline, on_steps)
        if finish():
            return trace, end
        ctrl.start(n, eps0)
        trace, again = self._loop(x, n, deadline, on_steps)
        return trace, dataclasses.replace(again, wall=end.wall + again.wall)

    def _loop(self, x: _LoopState, n: int, deadline: float | None,
              on_steps: Callable[[int, int], None] | None) -> tuple[_Trace, _LoopEnd]:
        """The steps of :meth:`run` (the controller started), :data:`PROGRESS_EVERY` at a
        time, with the progress call and the deadline check between two blocks."""
        tr = _Trace()
        block = self._observer_steps if self.ctrl.uses_eso else self._plain_steps
        self._keep_h = self.ctrl.qp is None
        state = [x.theta, x.omega, x.s_hat, x.v1, x.v2, 0.0]
        t_start = time.perf_counter()
        stop = None
        for start in range(0, n, PROGRESS_EVERY):
            if start:
                if on_steps is not None:
                    on_steps(start, n)
                if deadline is not None and time.monotonic() > deadline:
                    raise SimulationBudgetExceeded(start, n)
            stop = block(tr, state, start, min(start + PROGRESS_EVERY, n))
            if stop is not None:
                break
        wall = time.perf_counter() - t_start
        if on_steps is not None:
            on_steps(n, n)
        if stop is None:
            return tr, _LoopEnd(n, None, "", wall)
        return tr, _LoopEnd(stop[0] + 1, stop[0], stop[1], wall)

    def _observer_steps(self, tr: _Trace, state: list, i0: int, i1: int
                        ) -> tuple[int, str] | None:
        """Steps i0..i1−1 of a controller with the RH-ESO, recorded into ``tr``; ``state``
        (θ, θ', ŝ, v1, v2, u(i−1)) updated. Returns (step, message) when the loop diverged.

        The TD step (:func:`~pamcert.simulation.td.td_step`), the saturation
        (:meth:`~pamcert.simulation.plant.SimPlant.saturate`) and the ESO step
        (:func:`~pamcert.simulation.controllers.eso_step`) are written out here with the same
        operations in the same order (the products of constants, T β1 and the like, are the
        left-most factors there too), so the numbers are theirs to the last bit.
        """
        T, T_b1 = self.T, self.T * self.b1
        Tb0, mTb1 = T * self.b0, -T * self.b1
        ctrl, ref, (r_s, h0), u_max = self.ctrl, self.reference, self.td, self.u_max
        Tbeta1, Tbeta2, Tbeta3 = (T * b for b in ctrl.beta)
        step, wd_of, decide, oracle = self.step, self.wd_of, ctrl.decide, ctrl.needs_oracle
        L_ref, L_u, L_ua, L_wd, L_q = tr.ref, tr.u, tr.ua, tr.wd, tr.q
        L_v, L_s, L_sh, L_c, L_l = tr.v, tr.s, tr.sh, tr.c, tr.l
        keep_h = self._keep_h  # c, l not in QP records: recorded here
        DA, DE = DIVERGENCE_ANGLE, DIVERGENCE_ESTIMATE
        theta, omega, sh, v1, v2, u_prev = state
        for i in range(i0, i1):
            t = i * T
            v0 = ref(t)
            fh = fhan(v1 - v0, v2, r_s, h0)
            L_ref.append(v0)
            L_v += (v1, v2)
            L_s += (theta, omega)
            s1, s2, s3 = sh
            # the oracle's ε3 is at u(i−1): u(i) depends on the MPC's solution
            eps_or = (omega - s2, wd_of(t, theta, omega, u_prev) - s3) if oracle else None
            u, c, lv = decide(i, Observation(v0, v1, v2, theta, sh, eps_or))
            ua = u_max if u > u_max else (-u_max if u < -u_max else u)
            L_u.append(u)
            L_ua.append(ua)
            wd = wd_of(t, theta, omega, ua)
            L_wd.append(wd)
            e1 = theta - s1
            L_q.append(T * fh + T_b1 * s1)  # q = T fhan + T b1 ŝ1
            L_sh += sh
            if keep_h:
                L_c.append(c)
                L_l += lv
            try:
                theta, omega = step(t, theta, omega, ua)
            except PlantDiverged as exc:
                return i, str(exc)
            if not -DA < theta < DA:
                return i, f"|theta| exceeded {DA:g} rad after step {i}"
            l1, l2, l3 = lv
            sh = (s1 + T * s2 + Tbeta1 * e1 + T * l1,
                  mTb1 * s1 + s2 + T * s3 + Tb0 * ua + Tbeta2 * e1 + T * l2,
                  s3 + Tbeta3 * e1 + T * l3)
            if not (-DE < sh[0] < DE and -DE < sh[1] < DE and -DE < sh[2] < DE):
                return i, (f"the ESO estimates exceeded {DE:g} after step {i} "
                           f"(t = {t:.4g} s): the observer is unstable")
            v1, v2 = v1 + T * v2, v2 + T * fh
            u_prev = ua
        state[:] = theta, omega, sh, v1, v2, u_prev
        return None

    def _plain_steps(self, tr: _Trace, state: list, i0: int, i1: int
                     ) -> tuple[int, str] | None:
        """:meth:`_observer_steps` for a controller without an observer (nothing of the ESO
        recorded; ŝ stays at its initial value)."""
        T, ctrl, ref, (r_s, h0) = self.T, self.ctrl, self.reference, self.td
        step, saturate, wd_of, oracle = self.step, self.saturate, self.wd_of, ctrl.needs_oracle
        theta, omega, sh, v1, v2, u_prev = state
        for i in range(i0, i1):
            t = i * T
            v0 = ref(t)
            v1_next, v2_next, _fh = td_step(v1, v2, v0, r_s, h0, T)
            tr.ref.append(v0)
            tr.v += (v1, v2)
            tr.s += (theta, omega)
            eps_or = ((omega - sh[1], wd_of(t, theta, omega, u_prev) - sh[2]) if oracle
                      else None)
            u, _c, _lv = ctrl.decide(i, Observation(v0, v1, v2, theta, sh, eps_or))
            ua, _ = saturate(u)
            tr.u.append(u)
            tr.ua.append(ua)
            tr.wd.append(wd_of(t, theta, omega, ua))
            try:
                theta, omega = step(t, theta, omega, ua)
            except PlantDiverged as exc:
                return i, str(exc)
            if not (abs(theta) < DIVERGENCE_ANGLE):
                return i, f"|theta| exceeded {DIVERGENCE_ANGLE:g} rad after step {i}"
            v1, v2 = v1_next, v2_next
            u_prev = ua
        state[:] = theta, omega, sh, v1, v2, u_prev
        return None


def _true_plant(setup: SimSetup, scenario: Scenario, plant_parameters: dict[str, float] | None,
                disturbance_scale: float):
    """The simulated plant of a run: the design's, or one drawn from ``[plant.range]``
    (``plant_parameters``, default the scenario's ``true_plant``) with the controller's nominal
    b0, b1."""
    d, coef = setup.design, setup.model.coefficients
    if plant_parameters is None and scenario.true_plant:
        plant_parameters = dict(scenario.true_plant)
    true = PlantModel.of(d.plant).drawn(plant_parameters) if plant_parameters else coef
    return make_plant(scenario.plant, T=d.T, true=true, u_max=d.constraints.u_max,
                      d=scenario.d, f=scenario.f, substeps=scenario.substeps,
                      disturbance_scale=disturbance_scale, path=d.source.path,
                      key=scenario.key, nominal=coef if plant_parameters else None)


def _initial_state(scenario: Scenario, s0: tuple[float, float],
                   s_hat0: tuple[float, float, float] | str, wd_of
                   ) -> tuple[_LoopState, tuple[float, float, float]]:
    """The loop's state at step 0 and the true ε(0) (``s_hat0 = "plant"``: ŝ(0) on the plant,
    ε(0) = 0; the TD at ``scenario.v0``, default θ(0), θ'(0))."""
    theta, omega = float(s0[0]), float(s0[1])
    if isinstance(s_hat0, str):  # "plant": the observer starts on the plant, ε(0) = 0
        s_hat0 = (theta, omega, wd_of(0.0, theta, omega, 0.0))
    sh = tuple(float(x) for x in s_hat0)
    v1, v2 = (theta, omega) if scenario.v0 is None else (float(scenario.v0[0]),
                                                          float(scenario.v0[1]))
    eps0 = (theta - sh[0], omega - sh[1], wd_of(0.0, theta, omega, 0.0) - sh[2])
    return _LoopState(theta, omega, sh, v1, v2), eps0


def _derived(setup: SimSetup, scenario: Scenario, A: dict[str, np.ndarray],
             true_past: list[float], uses_eso: bool) -> None:
    """Add Δd, the true ζ (with the delayed ε1 copies) and ‖ζ‖²_Q to the arrays ``A``; the
    sampled-plant certificate's runs measure the effective disturbance of the samples."""
    d, coef = setup.design, setup.model.coefficients
    T, n = d.T, len(A["u"])
    dd = np.full(n, np.nan)
    dd[:-1] = np.diff(A["w_d"]) / T
    if d.certificate.scope == "sampled-plant" and scenario.plant != "design":
        # the sampled-plant certificate bounds the effective disturbance of the samples
        # (the one that makes row 2 of (3) exact), so that is what the run measures
        A["w_d"], dd, _eta1 = effective_disturbance(A["s"][:, 0], A["s"][:, 1], A["u_applied"],
                                                    T, coef.b0, coef.b1)
    A["dd"] = dd
    # true ζ with the delayed ε1 copies (virtual past of the true ε(0) before i = 0)
    eps = A["eps"]
    e1_all = np.concatenate([np.array(true_past[::-1]), eps[:, 0]])
    A["zeta"] = np.column_stack([A["r"], eps, e1_all[2:n + 2], e1_all[1:n + 1], e1_all[0:n]])
    Q = np.asarray(d.mpc.Q, dtype=float)
    A["zeta_norm_Q"] = (np.einsum("ij,jk,ik->i", A["zeta"], Q, A["zeta"]) if uses_eso
                        else np.full(n, np.nan))


def _constraint_rows(c, A: dict[str, np.ndarray], uses_eso: bool
                     ) -> list[tuple[str, np.ndarray, float]]:
    """The constraint rows (name, values, bound) a run is measured on."""
    rows = [("theta", A["s"][:, 0], c.s1_max), ("omega", A["s"][:, 1], c.s2_max),
            ("u", A["u"], c.u_max)]
    if uses_eso:
        r, eps = A["r"], A["eps"]
        rows += [("r1", r[:, 0], float(c.r_max[0])), ("r2", r[:, 1], float(c.r_max[1])),
                 ("eps1", eps[:, 0], float(c.eps_max[0])),
                 ("eps2", eps[:, 1], float(c.eps_max[1])),
                 ("eps3", eps[:, 2], float(c.eps_max[2]))]
    return rows


def _qp_part(setup: SimSetup, rec: QPRecords | None, A: dict[str, np.ndarray], last: int,
             kw: dict[str, Any]) -> None:
    """J*, the QP statuses and the Lyapunov slack into ``A``; their metrics (and the local
    bounds', design-model and sampled) into ``kw`` (nothing but NaN / "" arrays without a QP)."""
    d = setup.design
    n = len(A["u"])
    A["J_star"] = np.full(n, np.nan)
    A["qp_status"] = np.full(n, "", dtype=object)
    A["lyapunov_slack"] = np.full(n, np.nan)
    if rec is None:
        return
    A["J_star"] = J_star = rec.J_star
    status = np.array([s if s is not None else "not run" for s in rec.status], dtype=object)
    A["qp_status"] = status
    A["lyapunov_slack"], worst_dec = lyapunov_decrease(
        J_star=J_star, zeta_hat=rec.zeta_hat, h=rec.h, status=status,
        Q=np.asarray(d.mpc.Q, dtype=float), R=np.asarray(d.mpc.R, dtype=float),
        sigma=setup.sigma)
    kw["qp"] = qp_metrics(status=status, detail=rec.solver_status, solve_time=rec.solve_time,
                          iterations=rec.iterations, last=last)
    kw["lyapunov"] = lyapunov_metrics(slack=A["lyapunov_slack"], J_star=J_star,
                                      sigma=setup.sigma, worst_decrease=worst_dec, last=last)
    if setup.local is not None:
        kw["local_bound"] = local_bound_metrics(
            setup.local, state_history(A["zeta"], A["l"]), T=d.T, last=last)
    if setup.sampled_local is not None:
        s, v = A["s"], A["v"]
        kw["sampled_local"] = sampled_local_metrics(setup.sampled_local, real_loop_states(
            s[:, 0], s[:, 1], A["s_hat"], v[:, 0], v[:, 1], A["l"]), T=d.T, last=last,
            u=A["u_applied"])


def _run_metrics(setup: SimSetup, A: dict[str, np.ndarray], ctrl, end: _LoopEnd) -> RunMetrics:
    """The metrics of a run from its arrays (and the QP arrays added to ``A``)."""
    d = setup.design
    T, c, last, n = d.T, d.constraints, end.last, len(A["u"])
    tt, s = A["t"], A["s"]
    kw: dict[str, Any] = tracking_metrics(
        t=tt, reference=A["reference"], theta=s[:, 0], omega=s[:, 1], u=A["u"],
        u_applied=A["u_applied"], w_d=A["w_d"], dd=A["dd"], T=T, u_max=c.u_max,
        settle_time=d.requirements.settle_time, last=last)
    kw["constraints"] = constraint_metrics(_constraint_rows(c, A, ctrl.uses_eso), T=T,
                                           last=last, n=n)
    if ctrl.uses_eso:
        kw["observer"] = observer_metrics(q=A["q"], zeta_norm_Q=A["zeta_norm_Q"], v=A["v"], s=s,
                                          sigma=setup.sigma, T=T, last=last)
    beta_arr = np.asarray(d.gains.beta, dtype=float)
    h1 = float(c.eps_max[0])
    rec = ctrl.qp
    kw["smoothness"] = smoothness_metrics(
        t=tt, u=A["u"], l=A["l"] if rec is not None else None, T=T, u_max=c.u_max,
        settle_time=d.requirements.settle_time, last=last,
        l_scales=tuple(float(b * h1) for b in beta_arr))
    _qp_part(setup, rec, A, last, kw)
    wall = end.wall
    return RunMetrics(**kw, wall_time_s=wall,
                      steps_per_second=last / wall if wall > 0 else None)


def _run_info(setup: SimSetup, scenario: Scenario, ctrl, end: _LoopEnd, n: int, s0, s_hat0,
              disturbance_scale: float) -> dict[str, Any]:
    """The ``info`` of a :class:`Run`."""
    d, rec = setup.design, ctrl.qp
    is_mpc = rec is not None
    return {
        "plant": scenario.plant,
        "substeps": scenario.substeps,
        "steps": n,
        "T": d.T,
        "diverged_at_step": end.diverged_at,
        "diverged": end.diverged or None,
        "initial_state": d.mpc.initial_state if is_mpc else None,
        "formulation": setup.tightening.formulation if is_mpc else None,
        "qp_solver": setup.solver if is_mpc else None,
        "qp_notes": list(rec.notes) if is_mpc else [],
        "gains": ctrl.gains(),
        "s0": list(s0),
        "s_hat0": list(s_hat0),
        "disturbance_scale": disturbance_scale,
    }


def _make_run(scenario: Scenario, controller: str, metrics: RunMetrics, info: dict,
              A: dict[str, np.ndarray], rec: QPRecords | None, keep_trajectories: bool) -> Run:
    """The :class:`Run` record (the trajectories only when kept)."""
    qp_arrays = {"qp_solve_time": None if rec is None else rec.solve_time,
                 "qp_iterations": None if rec is None else rec.iterations}
    if not keep_trajectories:
        return Run(scenario.name, controller, metrics, info, **qp_arrays)
    n = len(A["u"])
    v, s = A["v"], A["s"]
    return Run(
        scenario.name, controller, metrics, info, **qp_arrays, t=A["t"],
        reference=A["reference"], v1=v[:, 0], v2=v[:, 1], theta=s[:, 0], omega=s[:, 1],
        s_hat=A["s_hat"], eps=A["eps"], r=A["r"], u=A["u"], u_applied=A["u_applied"], c=A["c"],
        l=A["l"], J_star=A["J_star"], qp_status=A["qp_status"].astype(str),
        lyapunov_slack=A["lyapunov_slack"], w_d=A["w_d"], q=A["q"], dd=A["dd"],
        zeta_hat=rec.zeta_hat if rec is not None else np.full((n, 8), np.nan),
        zeta_norm_Q=A["zeta_norm_Q"])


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
    d = setup.design
    n = steps_of(scenario.duration, d.T)
    s0 = scenario.s0 if s0 is None else s0
    s_hat0 = scenario.s_hat0 if s_hat0 is None else s_hat0
    plant = _true_plant(setup, scenario, plant_parameters, disturbance_scale)
    ctrl = make_controller(controller, setup, scenario, mpc)
    kernel = _StepKernel(setup, scenario, ctrl, plant)
    x0, eps0 = _initial_state(scenario, s0, s_hat0, kernel.wd_of)
    if isinstance(s_hat0, str):
        s_hat0 = x0.s_hat
    b1 = setup.model.coefficients.b1
    true_past = (virtual_history(eps0, d.T, b1, ctrl.beta, 3) if ctrl.uses_eso
                 else [math.nan] * 3)
    trace, end = kernel.run(x0, n, eps0, deadline=deadline, on_steps=on_steps)
    A = trace.arrays(n, end.last, None if ctrl.qp is None else ctrl.qp.h)
    A["t"] = np.arange(n) * d.T
    _derived(setup, scenario, A, true_past, ctrl.uses_eso)
    metrics = _run_metrics(setup, A, ctrl, end)
    info = _run_info(setup, scenario, ctrl, end, n, s0, s_hat0, disturbance_scale)
    return _make_run(scenario, controller, metrics, info, A, ctrl.qp, keep_trajectories)
