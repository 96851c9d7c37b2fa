"""The real sampled loop (docs/derivation.md §17): the linear model against the simulator, the
zero-order hold, and the stability check.

The reference for the linear model is the simulator itself (RK4 on the nonlinear plant (1),
DAQP solving Prob 1 every step), run with a 0.2 deg step so that no QP row is active and the
input never saturates. The tolerance is derived, not chosen: every difference between the two
is an input to the linear loop whose size the run itself bounds (the plant remainder kw θ² u
and the gravity curvature, RK4's one-period error on the linear part, and the QP solver's
deviation from the closed-form law), and its effect after k steps is at most
Σ_j |g M^{k−1−j}| d(j) for an output g.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

import pamcert.certificate.sampled as sl
from pamcert.design.loader import load_design
from pamcert.design.scenario import parse_scenarios
from pamcert.pipeline import certify
from pamcert.simulation.run import SimSetup, run_scenario

ROOT = Path(__file__).resolve().parents[1]
CERTIFIED = ROOT / "examples" / "certified.toml"


def _design(tmp_path: Path, omega_c: float, omega_o: float):
    text = CERTIFIED.read_text(encoding="utf-8")
    text = re.sub(r'omega_c = "12 rad/s"', f'omega_c = "{omega_c} rad/s"', text)
    text = re.sub(r'omega_o = "80 rad/s"', f'omega_o = "{omega_o} rad/s"', text)
    p = tmp_path / f"d_{omega_c}_{omega_o}.toml"
    p.write_text(text, encoding="utf-8")
    return load_design(p)


@pytest.fixture(scope="module")
def shipped():
    d = load_design(CERTIFIED)
    return d, certify(d, simulate=False)


def _small_step_run(d, r, duration="3 s"):
    setup = SimSetup(design=d, model=r.model, P=r.lmi.P, tightening=r.tightening,
                     terminal=r.terminal, sigma=None, solver="daqp")
    sc = parse_scenarios([{"name": "small", "duration": duration, "plant": "model1",
                           "reference": {"kind": "step", "value": "0.2 deg"}}],
                         path="t.toml", key_lines={})[0]
    return run_scenario(setup, sc, "rh-eso-mpc")


def _states(run) -> np.ndarray:
    """X(i) of the simulator (16 columns of :data:`sl.STATE_NAMES`)."""
    n = len(run.t)
    X = np.zeros((n, 16))
    X[:, 0], X[:, 1] = run.theta, run.omega
    X[:, 2:5] = run.s_hat
    X[:, 5], X[:, 6] = run.v1, run.v2
    e1 = run.theta - run.s_hat[:, 0]
    for k in (1, 2, 3):  # ε1(i−k): zero before i = 0 (ε(0) = 0, virtual past zero)
        X[k:, 6 + k] = e1[:-k]
    X[1:, 10:13] = run.l[:-1]
    X[2:, 13:16] = run.l[:-2]
    return X


def _rk4_linear(a1: float, T: float, substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """The one-period map of classical RK4 (``substeps`` steps) on x' = A x + e2 v, v held:
    per substep x⁺ = R(hA) x + h S(hA) e2 v with R, S the degree-4 / degree-3 Taylor sums."""
    A = np.array([[0.0, 1.0], [-a1, 0.0]])
    h = T / substeps
    Z = h * A
    eye = np.eye(2)
    R = eye + Z + Z @ Z / 2 + Z @ Z @ Z / 6 + Z @ Z @ Z @ Z / 24
    S = eye + Z / 2 + Z @ Z / 6 + Z @ Z @ Z / 24
    Phi, Gam = eye, np.zeros(2)
    for _ in range(substeps):
        Phi, Gam = R @ Phi, R @ Gam + h * S @ np.array([0.0, 1.0])
    return Phi, Gam


def _error_bound(M: np.ndarray, g: np.ndarray, d: np.ndarray) -> np.ndarray:
    """e(k) = Σ_{j<k} |g M^{k−1−j}| d(j) for injected errors d (n, 16) (entry-wise bounds)."""
    n = len(d)
    G = np.empty((n, M.shape[0]))
    v = np.asarray(g, dtype=float)
    for m in range(n):
        G[m] = np.abs(v)
        v = v @ M
    out = np.zeros(n + 1)
    for k in range(1, n + 1):
        out[k] = float(np.sum(G[k - 1::-1] * d[:k]))
    return out


def test_zoh_matches_its_series_and_the_closed_form():
    for a1 in (0.0, 1.0, 33.1, 400.0):
        for T in (0.002, 0.01, 0.05):
            Phi, Gam = sl.plant_zoh(a1, T)
            Ps, Gs = sl.plant_zoh_series(a1, T)
            np.testing.assert_allclose(Phi, Ps, rtol=0, atol=1e-14)
            np.testing.assert_allclose(Gam, Gs, rtol=0, atol=1e-15)
            w = math.sqrt(a1)
            if w > 0:  # closed form: harmonic oscillator, ω T < π/2 here or not, any ω
                c, s = math.cos(w * T), math.sin(w * T)
                ref = np.array([[c, s / w], [-w * s, c]])
                np.testing.assert_allclose(Phi, ref, rtol=0, atol=1e-13)
                np.testing.assert_allclose(Gam, [(1 - c) / a1, s / w], rtol=1e-10, atol=0)


def test_linear_model_agrees_with_the_rk4_simulation(shipped):
    """Step by step, within the derived bound; and an Euler plant model does not."""
    d, r = shipped
    run = _small_step_run(d, r)
    coef = r.model.coefficients
    T = d.T
    gl = d.plant.g / d.plant.l
    maps = sl.controller_maps(d, r.model, r.local_bound.law.K0)
    a1 = coef.b1 + gl                       # linearised about θ0 = 0 (the 0.2 deg step)
    loop = sl.sampled_loop(maps, a1, coef.b0, T)
    Xs = _states(run)
    n = len(run.t)
    # precondition: no QP row active, no saturation (the MPC is the linear law)
    h_law = Xs @ maps.H_map.T
    h_sim = np.column_stack([run.c, run.l])
    dh = h_sim - h_law
    assert np.abs(dh).max() <= 1e-6 * np.abs(h_sim).max()
    assert np.abs(run.u).max() < d.constraints.u_max
    # the TD is an input (fhan recovered from q = T fhan + T b1 ŝ1)
    w = np.zeros((n, 3))
    w[:, 0] = run.q / T - coef.b1 * run.s_hat[:, 0]
    Xp = loop.simulate(np.zeros(16), w)[:n]
    # injected errors d(j) in X coordinates
    th = np.abs(run.theta)
    th_sup = np.maximum(th, np.roll(th, -1)) + T * np.maximum(np.abs(run.omega),
                                                             np.roll(np.abs(run.omega), -1))
    rho = coef.kw * th_sup**2 * np.abs(run.u) + gl * th_sup**3 / 6  # |θ − sin θ| ≤ θ³/6
    Phi_rk, Gam_rk = _rk4_linear(a1, T, 4)
    dPhi, dGam = np.abs(Phi_rk - loop.Phi), np.abs(Gam_rk - loop.Gamma)
    dist = np.zeros((n, 16))
    xp = np.abs(Xs[:, :2])
    dist[:, :2] = (loop.Gamma[None, :] * rho[:, None] + xp @ dPhi.T
                   + dGam[None, :] * coef.b0 * np.abs(run.u)[:, None])
    # the QP's deviation from the closed-form law enters where h does
    Nh = np.zeros((16, 4))
    Nh[:2, 0] = loop.Gamma * coef.b0
    Nh[3, 0] = T * coef.b0
    for k in range(3):
        Nh[2 + k, 1 + k] = T
        Nh[10 + k, 1 + k] = 1.0
    dist += np.abs(dh) @ np.abs(Nh).T
    dist *= 2.0   # the intersample |θ| bound above is first order; a factor 2 covers it
    outputs = {"theta": np.eye(16)[0], "dtheta": np.eye(16)[1], "s3_hat": np.eye(16)[4],
               "u": maps.K_u}
    for name, g in outputs.items():
        bound = _error_bound(loop.M, g, dist)[:n]
        sim, pred = Xs @ g, Xp @ g
        floor = 1e-12 * np.abs(sim).max()  # float rounding of the two recursions
        err = np.abs(sim - pred)
        assert np.all(err <= bound + floor), (name, float(np.max(err - bound)))
        # the bound is tight enough to mean something: far below the signal
        assert bound.max() < 1e-3 * np.abs(sim).max(), name
    # mutation: the Euler plant (Φ = I + A_c T, Γ = [0, T]) misses the feed-through
    Ac = np.array([[0.0, 1.0], [-a1, 0.0]])
    euler = sl.sampled_loop(maps, a1, coef.b0, T, zoh=(np.eye(2) + T * Ac, np.array([0.0, T])))
    Xe = euler.simulate(np.zeros(16), w)[:n]
    bound = _error_bound(loop.M, outputs["theta"], dist)[:n]
    assert np.max(np.abs(Xe[:, 0] - Xs[:, 0]) / (bound + 1e-300)) > 100.0


def test_the_td_is_an_autonomous_block(shipped):
    d, r = shipped
    maps = sl.controller_maps(d, r.model, r.local_bound.law.K0)
    M = sl.sampled_loop(maps, 33.0, r.model.coefficients.b0, d.T).M
    others = list(sl.LOOP_STATES)
    assert np.all(M[np.ix_([5, 6], others)] == 0.0)
    ev = np.linalg.eigvals(M[np.ix_([5, 6], [5, 6])])
    np.testing.assert_allclose(ev, [1.0, 1.0])


def test_shipped_design_passes_and_a_chattering_design_fails(shipped, tmp_path):
    d, r = shipped
    c = next(c for c in r.checks if c.id == "sampled.stability")
    assert c.status == "pass"
    assert r.sampled is not None and r.sampled.proved
    # the dominant mode of the nominal loop has |z| < 1 (decays on the arm)
    assert 0.95 < r.sampled.rho_max < 1.0
    d14 = _design(tmp_path, 14, 80)
    r14 = certify(d14, simulate=False)
    c14 = next(c for c in r14.checks if c.id == "sampled.stability")
    assert c14.status == "fail" and r14.verdict == "not_certified"
    assert r14.sampled.rho_max > 1.0
    assert "period" in c14.message and "omega_o" in c14.message


def test_unstable_mode_grows_in_simulation_as_predicted(tmp_path):
    """(14, 80): the linear loop predicts growth by |z| per sample; the simulator on the
    continuous plant shows it while no QP row is active."""
    d = _design(tmp_path, 14, 80)
    r = certify(d, simulate=False)
    rho = r.sampled.rho_max
    run = _small_step_run(d, r, duration="1.5 s")
    u = run.u
    alt = np.abs(u[1:-1] - 0.5 * (u[:-2] + u[2:]))
    # envelope over windows of 20 samples (a period-3.9 mode beats within a window)
    env = np.array([alt[k:k + 20].max() for k in range(40, 120, 20)])
    growth = (env[-1] / env[0]) ** (1.0 / (20 * (len(env) - 1)))
    assert growth > 1.0
    assert abs(growth - rho) < 0.03


def test_mode_description():
    m = sl.Mode(z=complex(-1.02, 0.0), T=0.01)
    assert m.alternating and m.period_samples == 2.0
    assert "alternates every sample" in m.describe()
    m2 = sl.Mode(z=complex(0.0, 1.0), T=0.01)
    assert not m2.alternating and abs(m2.period_samples - 4.0) < 1e-12


def test_box_contains_every_operating_point(shipped):
    d, r = shipped
    box = sl.parameter_box(d)
    c = r.model.coefficients
    gl = d.plant.g / d.plant.l
    for th in np.linspace(-d.constraints.s1_max, d.constraints.s1_max, 7):
        u0 = (c.b1 * th + gl * math.sin(th)) / (c.b0 + c.kw * th * th)
        a1 = c.b1 + gl * math.cos(th) - 2 * c.kw * th * u0
        assert box.a_lo <= a1 <= box.a_hi
        assert box.beta_lo <= c.b0 + c.kw * th * th <= box.beta_hi
    assert dataclasses.asdict(box)["ranges"] == {}


def test_sampled_local_bound_covers_simulated_trajectories(shipped):
    """Random bounded remainders and references within the envelope: the linear real loop
    never leaves the bound on |θ − v1| (the support is an upper bound of every trajectory
    from rest)."""
    d, r = shipped
    res = r.sampled_local
    assert res is not None
    lv = res.levels["q_ss"]
    maps = sl.controller_maps(d, r.model, r.local_bound.law.K0)
    coef = r.model.coefficients
    loop = sl.sampled_loop(maps, coef.b1 + d.plant.g / d.plant.l, coef.b0, d.T)
    rng = np.random.default_rng(7)
    v1 = 0.9 * lv.v_max[0]
    worst = 0.0
    for _ in range(5):
        X = np.zeros(16)
        X[5] = v1
        # start on the equilibrium of the constant reference (the linear loop from rest at v1)
        for _ in range(3000):
            X = loop.M @ X
        w = np.zeros(3)
        for _ in range(600):
            if lv.method == "rate":  # the level's premise: increments within lv.rate
                w[1:] = np.clip(w[1:] + rng.choice([-1.0, 1.0], 2) * lv.rate,
                                -lv.w_max[1], lv.w_max[1])
            else:
                w = np.array([0.0, *rng.choice([-1.0, 1.0], 2) * lv.w_max[1]])
            X = loop.M @ X + loop.N @ w
            worst = max(worst, abs(X[0] - X[5]))
    assert worst <= lv.theta_v1
    assert worst >= 1e-3 * lv.theta_v1  # the bound is not vacuous by orders of magnitude


def test_sampled_scope_makes_the_local_checks_decide(shipped):
    d, _ = shipped
    ds = dataclasses.replace(d, certificate=dataclasses.replace(d.certificate,
                                                                scope="sampled-plant"))
    res = sl.SampledLocalBound(levels={k: dataclasses.replace(v, invariant=False,
                                                              consistent=True)
                                       for k, v in shipped[1].sampled_local.levels.items()},
                               rho_bar=0.1, rho_terms={}, theta_max=0.1, omega_max=0.1,
                               spectral_radius=0.9)
    inv, bnd = sl.sampled_local_checks(ds, res)
    assert inv.status == "fail" and bnd.status == "skip"
    inv_dm, _ = sl.sampled_local_checks(d, res)
    assert inv_dm.status == "warn"


def test_effective_disturbance_is_the_lumped_one_on_the_design_plant(shipped):
    """On the Euler model (3) the s2 row is exact with the instantaneous w_d, so the measured
    effective disturbance equals it and η1 is zero; on the continuous plant they differ."""
    from pamcert.simulation.metrics import effective_disturbance

    d, r = shipped
    setup = SimSetup(design=d, model=r.model, P=r.lmi.P, tightening=r.tightening,
                     terminal=r.terminal, sigma=None, solver="daqp")
    coef = r.model.coefficients
    for plant, same in (("design", True), ("model1", False)):
        sc = parse_scenarios([{"name": "e", "duration": "1 s", "plant": plant,
                               "reference": {"kind": "step", "value": "4 deg"}}],
                             path="t.toml", key_lines={})[0]
        run = run_scenario(setup, sc, "rh-eso-mpc")
        w, dd, eta = effective_disturbance(run.theta, run.omega, run.u_applied, d.T, coef.b0,
                                           coef.b1)
        diff = np.nanmax(np.abs(w - run.w_d))
        # w_d ~ 1..10 rad/s^2: rounding of (θ'(i+1) − θ'(i))/T is ~1e-16 θ'/T
        assert (diff < 1e-9) == same, (plant, diff)
        assert (np.nanmax(np.abs(eta)) < 1e-12) == same
