"""The bounds behind the assumption ledger (docs/derivation.md §11–§14), against independent
references: the interval arithmetic against exact rationals, w̄ against dense sampling of the
plant box, Δ̄d and η̄1 against RK4 simulations of the plant, the grouped support against
brute-force enumeration of ± sign sequences, the J_η vectors against the 3-state error system.
"""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from conftest import EXAMPLES

import pamcert.certificate.disturbance_bounds as _bounds
import pamcert.certificate.support as _support
from pamcert.certificate.intervals import PI, Interval


class A:  # one namespace for the three modules, as the reference implementation had it
    pass


for _mod in (_bounds, _support):
    for _name in _mod.__all__:
        setattr(A, _name, getattr(_mod, _name))
A.PI = PI
A.Interval = Interval

DEG = math.pi / 180
NOMINAL = dict(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
CTRL = A.nominal_coefficients(NOMINAL)
T10 = 0.01
U_MAX = 1000.0
S1 = 15 * DEG
S2 = 30 * DEG
# a ±10 % box on the physical parameters that b0 depends on most (and l, which moves all)
RANGES10 = {"R": (0.095, 0.105), "k0": (90.0, 110.0), "p0": (900.0, 1100.0),
            "l": (0.29, 0.31), "m": (0.95, 1.05)}


def coefficients_float(p: dict) -> dict:
    """Vectorised float coefficients (for sampling): same formulas as docs/derivation.md §1."""
    den = np.pi * p["N"] ** 2 * p["m"] * p["l"] ** 2
    return {
        "b0": p["R"] * p["k0"] * (3 * p["L0"] ** 2 - p["b"] ** 2) / (2 * den),
        "b1": 3 * p["R"] ** 2 * p["L0"] * p["p0"] / den,
        "kw": 3 * p["R"] ** 3 * p["k0"] / (2 * den),
        "g_over_l": p["g"] / p["l"],
    }


def sample_parameters(rng, n: int, ranges: dict, vertex_fraction: float = 0.3) -> dict:
    """n parameter vectors from the box: uniform, and a fraction at random vertices."""
    out = {}
    nv = int(n * vertex_fraction)
    for k in A.PARAMETERS:
        if k in ranges:
            lo, hi = ranges[k]
            x = rng.uniform(lo, hi, n)
            x[:nv] = np.where(rng.random(nv) < 0.5, lo, hi)
        else:
            x = np.full(n, float(NOMINAL[k]))
        out[k] = x
    return out


def rk4(coef: dict, theta0, omega0, u, T: float, substeps: int):
    """Vectorised RK4 of θ'' = b0 u − b1 θ + kw θ² u − (g/l) sin θ, u held per period.

    coef: arrays (N,); theta0, omega0: (N,); u: (N, n_periods). Returns θ, θ', θ'' on the
    fine grid, shape (N, n_periods·substeps + 1) each (θ'' with the period's input; at a
    sample instant the value of the period that starts there).
    """
    b0, b1, kw, gl = (np.asarray(coef[k]) for k in ("b0", "b1", "kw", "g_over_l"))
    N, n = u.shape
    h = T / substeps
    th = np.empty((N, n * substeps + 1))
    om = np.empty_like(th)
    acc = np.empty_like(th)
    th[:, 0], om[:, 0] = theta0, omega0

    def f(x, v, uu):
        return b0 * uu - b1 * x + kw * x * x * uu - gl * np.sin(x)

    for i in range(n):
        uu = u[:, i]
        for k in range(substeps):
            j = i * substeps + k
            x, v = th[:, j], om[:, j]
            a1 = f(x, v, uu)
            acc[:, j] = a1
            x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
            a2 = f(x2, v2, uu)
            x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = f(x3, v3, uu)
            x4, v4 = x + h * v3, v + h * a3
            a4 = f(x4, v4, uu)
            th[:, j + 1] = x + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
            om[:, j + 1] = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    acc[:, -1] = f(th[:, -1], om[:, -1], u[:, -1])
    return th, om, acc


# ----------------------------------------------------------------------------------------------
# 1. Intervals
# ----------------------------------------------------------------------------------------------

def _rand_doubles(rng, n):
    return [float(x) for x in rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n)]


def test_interval_operations_enclose_the_exact_result():
    rng = np.random.default_rng(1)
    xs, ys = _rand_doubles(rng, 400), _rand_doubles(rng, 400)
    for x, y in zip(xs, ys, strict=True):
        X, Y = Interval.point(x), Interval.point(y)
        fx, fy = Fraction(x), Fraction(y)
        assert (X + Y).contains(fx + fy)
        assert (X - Y).contains(fx - fy)
        assert (X * Y).contains(fx * fy)
        assert (X / Y).contains(fx / fy)
        assert X.sqr().contains(fx * fx)
        assert (X ** 3).contains(fx**3)
        # at most one ulp wider than the rounded result on each side
        s = X * Y
        assert math.nextafter(s.lo, math.inf) >= x * y >= s.lo


def test_interval_ranges_and_dependency():
    a, b = Interval(-1.0, 2.0), Interval(3.0, 4.0)
    assert (a * b).contains(-4.0) and (a * b).contains(8.0)
    assert a.sqr().lo == 0.0 and a.sqr().contains(4.0)
    assert Interval(-3.0, -2.0).sqr().contains(9.0) and Interval(-3.0, -2.0).sqr().lo <= 4.0
    assert a.mag() == 2.0 and a.mig() == 0.0 and b.mig() == 3.0
    with pytest.raises(ZeroDivisionError):
        b / a
    with pytest.raises(ValueError):
        Interval(1.0, 0.0)
    with pytest.raises(ValueError):
        Interval(0.0, math.inf)


def test_decimal_and_pi_enclosures():
    x = Interval.from_decimal("0.1")
    assert x.contains(Fraction(1, 10)) and math.nextafter(x.lo, 1.0) == x.hi
    pi50 = Fraction("3.14159265358979323846264338327950288419716939937510")
    assert A.PI.contains(pi50) and math.nextafter(A.PI.lo, 4.0) == A.PI.hi
    # 3 is an int: enclosed exactly
    assert Interval.from_rational(Fraction(1, 3)).contains(Fraction(1, 3))


def test_sin_enclosure_is_tight_and_brackets_libm():
    rng = np.random.default_rng(2)
    for x in [0.0, 1e-300, 1e-8, 0.2617993877991494, 1.0, math.pi / 2, -0.7,
              *rng.uniform(-math.pi / 2, math.pi / 2, 200)]:
        s = Interval.point(float(x)).sin()
        # libm is not trusted, but it is accurate to ~1 ulp: it must be within one ulp
        ref = math.sin(x)
        assert math.nextafter(s.lo, -2) <= ref <= math.nextafter(s.hi, 2)
        assert s.hi - s.lo <= 2 * math.ulp(abs(ref) or 1e-300) or s.hi == s.lo
    with pytest.raises(ValueError):
        Interval(0.0, 2.0).sin()


def test_nominal_coefficients_match_math_md_and_pamcert():
    assert CTRL["b0"] == pytest.approx(0.0497359, rel=1e-6)
    assert CTRL["b1"] == pytest.approx(0.497359, rel=1e-6)
    assert CTRL["kw"] == pytest.approx(0.00828932, rel=1e-6)
    from pamcert import design, model

    c = model.plant_coefficients(design.Plant(**NOMINAL), S1, U_MAX)
    assert (c.b0, c.b1, c.kw) == (CTRL["b0"], CTRL["b1"], CTRL["kw"])  # bit for bit


def test_point_box_encloses_nominal_tightly():
    box = A.plant_coefficient_intervals(NOMINAL)
    for k in ("b0", "b1", "kw", "g_over_l"):
        assert box[k].lo <= CTRL[k] <= box[k].hi
        assert box[k].hi - box[k].lo <= 1e-14 * abs(CTRL[k])


def test_coefficient_ranges_contain_every_sample_and_are_tight_at_vertices():
    rng = np.random.default_rng(3)
    box = A.plant_coefficient_ranges(NOMINAL, RANGES10)
    p = sample_parameters(rng, 20000, RANGES10)
    vals = coefficients_float(p)
    verts = {k: [] for k in vals}
    for corner in itertools.product(*[RANGES10[k] for k in RANGES10]):
        q = dict(NOMINAL)
        q.update(zip(RANGES10, corner, strict=True))
        for k, v in coefficients_float(q).items():
            verts[k].append(v)
    for k in vals:
        lo, hi = box[k]
        # float evaluation of a sample can be off by a few ulps: allow 4 ulp
        assert np.all(vals[k] >= lo - 4 * np.spacing(lo))
        assert np.all(vals[k] <= hi + 4 * np.spacing(hi))
        assert min(verts[k]) == pytest.approx(lo, rel=1e-14)
        assert max(verts[k]) == pytest.approx(hi, rel=1e-14)


def test_coefficient_ranges_reject_bad_boxes():
    with pytest.raises(ValueError):
        A.plant_coefficient_ranges(NOMINAL, {"b": (0.3, 0.6)})  # 3 L0² − b² ≤ 0
    with pytest.raises(ValueError):
        A.plant_coefficient_ranges(NOMINAL, {"m": (-1.0, 1.0)})
    with pytest.raises(KeyError):
        A.plant_coefficient_ranges(NOMINAL, {"mass": (0.9, 1.1)})


# ----------------------------------------------------------------------------------------------
# 2. w̄ (§12)
# ----------------------------------------------------------------------------------------------

def test_wbar_point_box_equals_nominal_formula():
    box = A.plant_coefficient_ranges(NOMINAL)
    w = A.lumped_disturbance_bound(box, CTRL, S1, U_MAX)
    wd = CTRL["kw"] * S1**2 * U_MAX + CTRL["g_over_l"] * math.sin(S1)
    assert w.total >= wd
    assert w.total == pytest.approx(wd, rel=1e-13)
    assert w.total == pytest.approx(9.023, abs=5e-4)  # docs/derivation.md §1 reference


@pytest.mark.parametrize("ranges", [{}, RANGES10, {"b": (0.2683, 0.3286)}])
def test_wbar_never_below_sampled_disturbance(ranges):
    rng = np.random.default_rng(4)
    box = A.plant_coefficient_ranges(NOMINAL, ranges)
    wbar = A.lumped_disturbance_bound(box, CTRL, S1, U_MAX, d_max=0.0).total
    n = 200_000
    c = coefficients_float(sample_parameters(rng, n, ranges))
    th = rng.uniform(-S1, S1, n)
    u = rng.uniform(-U_MAX, U_MAX, n)
    k = n // 4
    th[:k] = np.where(rng.random(k) < 0.5, -S1, S1)
    u[:k] = np.where(rng.random(k) < 0.5, -U_MAX, U_MAX)
    w = ((c["b0"] - CTRL["b0"]) * u - (c["b1"] - CTRL["b1"]) * th + c["kw"] * th**2 * u
         - c["g_over_l"] * np.sin(th))
    assert np.max(np.abs(w)) <= wbar
    assert np.max(np.abs(w)) >= 0.5 * wbar  # not vacuous


# ----------------------------------------------------------------------------------------------
# 3. A1 (§11)
# ----------------------------------------------------------------------------------------------

def _td_envelope(step: float, r_s: float = 100 * DEG, T: float = T10) -> tuple[float, float]:
    """max |v1|, |v2| of Han's TD (docs/derivation.md §10, h0 = T) for a step of the given size."""
    v1 = v2 = m1 = m2 = 0.0
    for _ in range(3000):
        ds = v1 - step + T * v2
        d = r_s * T
        if abs(ds) <= T * d:
            a = v2 + ds / T
        else:
            a = v2 + 0.5 * (math.sqrt(d * d + 8 * r_s * abs(ds)) - d) * math.copysign(1, ds)
        fh = -r_s * a / d if abs(a) <= d else -r_s * math.copysign(1, a)
        v1, v2 = v1 + T * v2, v2 + T * fh
        m1, m2 = max(m1, abs(v1)), max(m2, abs(v2))
    return m1, m2


def test_envelope_box_math_md_section_11_numbers():
    v1, v2 = _td_envelope(8 * DEG)
    assert v2 / DEG == pytest.approx(28.0, abs=1e-9)  # the discrete TD's peak rate
    eps = (1 * DEG, 10 * DEG, 100 * DEG)
    shipped = A.envelope_box((v1, v2), (20 * DEG, 50 * DEG), eps, (S1, S2))
    assert shipped.theta_max / DEG == pytest.approx(29.0, abs=2e-3)
    assert shipped.angle_proved is False and shipped.proved is False
    tight = A.envelope_box((v1, v2), (5 * DEG, 50 * DEG), eps, (S1, S2))
    assert tight.theta_max / DEG == pytest.approx(14.0, abs=2e-3)
    assert tight.angle_proved is True and tight.rate_proved is False
    assert tight.omega_max / DEG == pytest.approx(88.0, abs=1e-6)  # "≈ 88°/s"
    assert tight.status == "angle proved, rate given"
    both = A.envelope_box((v1, v2), (5 * DEG, 10 * DEG), (1 * DEG, 1 * DEG), (S1, 40 * DEG))
    assert both.proved is True and both.status == "proved"
    assert A.envelope_box((v1, v2), (5 * DEG, 10 * DEG), eps).proved is None


def test_intersample_box_bounds_simulated_trajectories():
    rng = np.random.default_rng(5)
    box = A.plant_coefficient_ranges(NOMINAL, RANGES10)
    ib = A.intersample_box(S1, S2, box, U_MAX, T10)
    assert ib.theta_max < ib.coarse_theta_max and ib.omega_max < ib.coarse_omega_max
    assert ib.omega_max < S2 * 1.001  # the refinement costs ~0.05 % here
    n = 40000
    c = coefficients_float(sample_parameters(rng, n, RANGES10))
    th0 = rng.uniform(-S1, S1, n)
    om0 = rng.uniform(-S2, S2, n)
    u = rng.choice([-U_MAX, U_MAX], (n, 1)) * rng.uniform(0.5, 1.0, (n, 1))
    th, om, acc = rk4(c, th0, om0, u, T10, 100)
    keep = (np.abs(th[:, -1]) <= S1) & (np.abs(om[:, -1]) <= S2)  # samples in the box
    assert keep.sum() > 1000
    assert np.max(np.abs(th[keep])) <= ib.theta_max
    assert np.max(np.abs(om[keep])) <= ib.omega_max
    assert np.max(np.abs(acc[keep])) <= ib.theta_ddot_max


# ----------------------------------------------------------------------------------------------
# 4. Δ̄d (§13)
# ----------------------------------------------------------------------------------------------

def test_delta_d_reference_numbers():
    box = A.plant_coefficient_ranges(NOMINAL)
    first = A.disturbance_rate_bound(box, CTRL, S1, 0.0, U_MAX, T10)
    # docs/derivation.md's 113.6 rad/s³ is the input-rate term alone (θ̄' = 0) ...
    assert first.total == pytest.approx(113.6, abs=0.05)
    assert first.extra["du_max"] == 2 * U_MAX
    full = A.disturbance_rate_bound(box, CTRL, S1, S2, U_MAX, T10)
    # ... with θ̄' = s̄2 = 30°/s the motion terms add ~19.9 rad/s³
    assert full.total == pytest.approx(133.53, abs=0.01)
    assert full.terms["input_rate"] == pytest.approx(113.628, abs=1e-3)
    b10 = dict(box, b0=(0.9 * CTRL["b0"], 1.1 * CTRL["b0"]))
    assert A.disturbance_rate_bound(b10, CTRL, S1, 0.0, U_MAX, T10).total > 1000
    # the same through the physical parameter b (it enters b0 only): 3L0² − b² ± 10 %
    bb = (math.sqrt(0.27 - 0.18 * 1.1), math.sqrt(0.27 - 0.18 * 0.9))
    boxb = A.plant_coefficient_ranges(NOMINAL, {"b": bb})
    assert boxb["b0"][0] == pytest.approx(0.9 * CTRL["b0"], rel=1e-12)
    assert boxb["kw"] == box["kw"]
    assert A.disturbance_rate_bound(boxb, CTRL, S1, S2, U_MAX, T10).total > 1000


def _delta_d_experiment(rng, ranges, du_max, n=30000, substeps=40):
    """Largest |Δd(0)| over random sampled-plant windows of two periods inside the box."""
    c = coefficients_float(sample_parameters(rng, n, ranges))
    th0 = rng.uniform(-S1, S1, n)
    k = n // 3
    th0[:k] = np.where(rng.random(k) < 0.5, -S1, S1) * rng.uniform(0.97, 1.0, k)
    om0 = rng.uniform(-S2, S2, n)
    u0 = rng.uniform(-U_MAX, U_MAX, n)
    u0[: n // 2] = np.where(rng.random(n // 2) < 0.5, -U_MAX, U_MAX)
    step = du_max * np.where(rng.random(n) < 0.6, np.sign(rng.standard_normal(n)),
                             rng.uniform(-1, 1, n))
    u1 = np.clip(u0 + step, -U_MAX, U_MAX)
    u = np.column_stack([u0, u1])
    th, om, _ = rk4(c, th0, om0, u, T10, substeps)
    inside = (np.max(np.abs(th), axis=1) <= S1) & (np.max(np.abs(om), axis=1) <= S2)
    s1 = th[:, ::substeps]
    s2 = om[:, ::substeps]
    w0 = (s2[:, 1] - s2[:, 0]) / T10 + CTRL["b1"] * s1[:, 0] - CTRL["b0"] * u0
    w1 = (s2[:, 2] - s2[:, 1]) / T10 + CTRL["b1"] * s1[:, 1] - CTRL["b0"] * u1
    dd = (w1 - w0) / T10
    return np.max(np.abs(dd[inside])), int(inside.sum())


@pytest.mark.parametrize("ranges", [{}, RANGES10], ids=["nominal", "10pct"])
@pytest.mark.parametrize("du_max", [2 * U_MAX, 200.0, 0.0], ids=["2u", "200", "0"])
def test_delta_d_bound_never_below_simulation(ranges, du_max):
    rng = np.random.default_rng(6)
    box = A.plant_coefficient_ranges(NOMINAL, ranges)
    bound = A.disturbance_rate_bound(box, CTRL, S1, S2, U_MAX, T10, du_max=du_max).total
    worst, kept = _delta_d_experiment(rng, ranges, du_max)
    assert kept > 500
    assert worst <= bound
    assert worst >= 0.5 * bound  # the bound is not vacuous (it is within 2× in every case)


def test_delta_d_bound_with_sample_only_box_via_intersample():
    """With the box known only at the samples, Δ̄d with the inter-sample Θ, Ω still holds."""
    rng = np.random.default_rng(7)
    box = A.plant_coefficient_ranges(NOMINAL)
    ib = A.intersample_box(S1, S2, box, U_MAX, T10)
    bound = A.disturbance_rate_bound(box, CTRL, ib.theta_max, ib.omega_max, U_MAX, T10,
                                     du_max=0.0).total
    n, sub = 30000, 40
    c = coefficients_float(sample_parameters(rng, n, {}))
    th0 = rng.uniform(-S1, S1, n)
    om0 = rng.uniform(-S2, S2, n)
    u0 = rng.uniform(-U_MAX, U_MAX, n)
    th, om, _ = rk4(c, th0, om0, np.column_stack([u0, u0]), T10, sub)
    s1, s2 = th[:, ::sub], om[:, ::sub]
    inside = np.all(np.abs(s1) <= S1, axis=1) & np.all(np.abs(s2) <= S2, axis=1)
    w0 = (s2[:, 1] - s2[:, 0]) / T10 + CTRL["b1"] * s1[:, 0] - CTRL["b0"] * u0
    w1 = (s2[:, 2] - s2[:, 1]) / T10 + CTRL["b1"] * s1[:, 1] - CTRL["b0"] * u0
    assert np.max(np.abs((w1 - w0) / T10)[inside]) <= bound


# ----------------------------------------------------------------------------------------------
# 5. η̄1 (§14)
# ----------------------------------------------------------------------------------------------

def test_eta1_reference_and_simulation():
    box0 = A.plant_coefficient_ranges(NOMINAL)
    r0 = A.sampled_residual_bound(box0, S1, U_MAX, T10)
    assert r0.extra["theta_ddot_max"] == pytest.approx(58.889, abs=1e-3)
    assert r0.total == pytest.approx(0.29445, abs=1e-5)
    rng = np.random.default_rng(8)
    for ranges in ({}, RANGES10):
        box = A.plant_coefficient_ranges(NOMINAL, ranges)
        bound = A.sampled_residual_bound(box, S1, U_MAX, T10).total
        n, sub = 40000, 50
        c = coefficients_float(sample_parameters(rng, n, ranges))
        th0 = rng.uniform(-S1, S1, n)
        th0[: n // 3] = np.where(rng.random(n // 3) < 0.5, -S1, S1)
        om0 = rng.uniform(-S2, S2, n)
        u = rng.uniform(-U_MAX, U_MAX, (n, 1))
        u[: n // 2] = np.where(rng.random((n // 2, 1)) < 0.5, -U_MAX, U_MAX)
        th, om, _ = rk4(c, th0, om0, u, T10, sub)
        inside = np.max(np.abs(th), axis=1) <= S1
        eta = (th[:, -1] - th[:, 0]) / T10 - om[:, 0]
        worst = np.max(np.abs(eta[inside]))
        assert worst <= bound
        assert worst >= 0.9 * bound  # nearly tight: u = ±ū at θ = ∓θ̄


# ----------------------------------------------------------------------------------------------
# 6. Filtered supports
# ----------------------------------------------------------------------------------------------

def _random_system(rng, n=4, rows=3, L=3, schur=True):
    M = rng.standard_normal((n, n))
    if schur:
        M *= 0.9 / max(abs(np.linalg.eigvals(M)))
    return M, rng.standard_normal((rows, n)), rng.standard_normal((n, L))


def _brute_force(Am, G, E, w, s):
    L = E.shape[1]
    best = np.full(G.shape[0], -np.inf)
    ms = list(range(-(L - 1), s))
    for signs in itertools.product((-w, w), repeat=len(ms)):
        d = dict(zip(ms, signs, strict=True))
        x = np.zeros(Am.shape[0])
        for j in range(s):
            x = Am @ x + sum(E[:, t] * d[j - t] for t in range(L))
        best = np.maximum(best, G @ x)
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grouped_support_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    Am, G, E = _random_system(rng, schur=seed != 2)  # also a non-Schur A
    w = 0.7
    S = A.filtered_support(Am, G, E, w, 5)
    assert np.all(S[0] == 0.0)
    for s in range(1, 6):
        np.testing.assert_allclose(S[s], _brute_force(Am, G, E, w, s), rtol=1e-12)
    # a list of taps works too, and the cumulative table agrees with shorter horizons
    np.testing.assert_allclose(A.filtered_support(Am, G, list(E.T), w, 3), S[:4], rtol=0)


def test_grouped_never_above_independent():
    rng = np.random.default_rng(10)
    for _ in range(50):
        Am, G, E = _random_system(rng, n=int(rng.integers(2, 7)), rows=4,
                                  L=int(rng.integers(1, 5)), schur=bool(rng.random() < 0.7))
        Sg = A.filtered_support(Am, G, E, 1.3, 12)
        Si = A.independent_support(Am, G, E, 1.3, 12)
        assert np.all(Sg <= Si * (1 + 1e-12) + 1e-300)
    # one tap: the two forms coincide
    Am, G, E = _random_system(rng, L=1)
    np.testing.assert_allclose(A.filtered_support(Am, G, E, 1.0, 8),
                               A.independent_support(Am, G, E, 1.0, 8), rtol=1e-13)


def test_infinite_support_encloses_long_finite_sums():
    rng = np.random.default_rng(11)
    Am, G, E = _random_system(rng, n=5, rows=3)
    inf = A.filtered_support_infinite(Am, G, E, 2.0, rtol=1e-13)
    long = A.filtered_support(Am, G, E, 2.0, 2000)[-1]  # boundary terms ~ρ^2000 = 0
    assert np.all(inf.lower <= long * (1 + 1e-12)) and np.all(long <= inf.upper * (1 + 1e-12))
    assert np.all(inf.upper - inf.lower <= 1e-12 * inf.lower)
    ex = A.filtered_support_infinite(Am, G, E, 2.0, rtol=1e-13, exact=True)
    assert ex.exact and np.all(ex.lower <= ex.upper)
    np.testing.assert_allclose(ex.upper, inf.upper, rtol=1e-12)
    with pytest.raises(ValueError):
        A.filtered_support_infinite(1.01 * np.eye(3), np.eye(3), np.ones((3, 3)), 1.0)


# ----------------------------------------------------------------------------------------------
# 7. The certified example: J vectors, impulse responses, the η1 ratios
# ----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def example():
    from pamcert import model
    from pamcert.design.loader import load_design

    # the reference design of docs/derivation.md §11–§14 (fixed; the shipped example evolves)
    d = load_design(EXAMPLES.parent / "tests" / "data" / "reference_dw_given.toml")
    return d, model.build_model(d), model


def _physical_response(d, m, eta, dd):
    """ζ(k) of the 'physical' error system: 3-state ESO error (12)–(14) with η1 in ε1, Δd in
    ε3, the tracking error r+ = A_r r + B_r ε_s (no plant in r), delayed ε1 copies."""
    T = d.T
    b1 = m.coefficients.b1
    beta = d.gains.beta
    Ae = np.array([[1 - T * beta[0], T, 0], [-T * b1 - T * beta[1], 1, T], [-T * beta[2], 0, 1]])
    Ar = m.loop.A_r
    n = len(eta)
    z = np.zeros((n + 1, 8))
    eps = np.zeros(3)
    r = np.zeros(2)
    hist = [0.0, 0.0, 0.0]
    for k in range(n):
        r_next = Ar @ r + np.array([-T * beta[0], -T * beta[1]]) * eps[0]
        eps_next = Ae @ eps + np.array([T * eta[k], 0.0, T * dd[k]])
        hist = [eps[0], hist[0], hist[1]]
        r, eps = r_next, eps_next
        z[k + 1] = [*r, *eps, *hist]
    return z


def _lifted_response(m, E_eta, E_dd, eta, dd):
    n = len(eta)
    z = np.zeros((n + 1, 8))
    ext = lambda x, k: x[k] if k >= 0 else 0.0  # noqa: E731
    for k in range(n):
        z[k + 1] = (m.loop.A @ z[k]
                    + sum(E_eta[:, t] * ext(eta, k - t) + E_dd[:, t] * ext(dd, k - t)
                          for t in range(3)))
    return z


def test_eta1_directions_cancel_and_leave_r_alone(example):
    d, m, _ = example
    T = d.T
    E = A.zeta_directions(m.lifted.Fe, A.eta1_directions(T))
    assert np.all(E[:2] == 0.0)  # r = v − ŝ holds no plant signal: no direct η1 in r
    # F_e J0 = T e1: the 1/T and −2 entries cancel against rows 2–3 of G
    np.testing.assert_allclose(E[:, 0], [0, 0, T, 0, 0, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(E[:, 1], [0, 0, -2 * T, -3, -1 / T, 0, 0, 0], rtol=1e-13)
    np.testing.assert_allclose(E[:, 2], [0, 0, T, 2, 1 / T, 0, 0, 0], rtol=1e-13)
    Edd = A.zeta_directions(m.lifted.Fe, A.delta_d_directions(T))
    np.testing.assert_allclose(Edd[2:, :], m.lifted.Fe[:, [2, 1, 0]] * [T, T**2, T**3],
                               rtol=1e-15)


@pytest.mark.parametrize("which", ["eta", "dd", "both"])
def test_lifted_impulse_response_equals_eso_error_response(example, which):
    d, m, _ = example
    T = d.T
    E_eta = A.zeta_directions(m.lifted.Fe, A.eta1_directions(T))
    E_dd = A.zeta_directions(m.lifted.Fe, A.delta_d_directions(T))
    n = 120
    rng = np.random.default_rng(12)
    eta = np.zeros(n)
    dd = np.zeros(n)
    if which == "eta":
        eta[0] = 1.0
    elif which == "dd":
        dd[0] = 1.0
    else:
        eta = rng.standard_normal(n) * 0.3
        dd = rng.standard_normal(n) * 20.0
    zl = _lifted_response(m, E_eta, E_dd, eta, dd)
    zp = _physical_response(d, m, eta, dd)
    scale = np.max(np.abs(zp), axis=0)
    np.testing.assert_array_less(np.max(np.abs(zl - zp), axis=0), 1e-12 * scale + 1e-300)


def test_independent_form_is_todays_tightening(example):
    d, m, _ = example
    from pamcert.certificate import tightening
    T = d.T
    E_dd = A.zeta_directions(m.lifted.Fe, A.delta_d_directions(T))
    ours = A.independent_support(m.loop.A, np.eye(8), E_dd, 20.0, 5)
    EJ = np.vstack([np.zeros((2, 3)), m.lifted.Fe[:, :3]])
    today = tightening.support_sums(np.eye(8), m.loop.A, EJ,
                                    np.array([T**3, T**2, T]) * 20.0, 5)
    np.testing.assert_allclose(ours, today, rtol=1e-12)


def test_eta1_ratios_of_the_certified_example(example):
    """§14: at T = 10 ms the ε3 row needs 4.7× hε3, ε2 3.0× (θ̄ = s̄1, ū = 1000)."""
    d, m, _ = example
    T = d.T
    box = A.plant_coefficient_ranges(NOMINAL)
    eta_max = A.sampled_residual_bound(box, d.constraints.s1_max, d.constraints.u_max, T).total
    E = A.zeta_directions(m.lifted.Fe, A.eta1_directions(T))
    rows = np.eye(8)[[3, 4]]
    sup = A.filtered_support_infinite(m.loop.A, rows, E, eta_max)
    ratio = sup.upper / np.asarray(d.constraints.eps_max[1:3])
    assert round(ratio[1], 1) == 4.7 and round(ratio[0], 1) == 3.0
    # docs/derivation.md's numbers use θ̈̄ = b0 ū + b1 θ̄ + w̄d with the design's given w̄d = 10 rad/s²:
    # then all six references (T = 10, 5, 2 ms) come out to the printed digits
    from pamcert.model import closed_loop, lifted_model
    c = m.coefficients
    refs = {0.01: (4.7, 3.0, 1), 0.005: (2.1, 1.4, 1), 0.002: (0.77, 0.53, 2)}
    for TT, (r3, r2, nd) in refs.items():
        lm = lifted_model(TT, c.b1, d.gains.beta)
        cl = closed_loop(TT, c.b0, d.gains.k, lm, d.gains.beta)
        eta_g = A.sampled_residual_bound(box, d.constraints.s1_max, d.constraints.u_max, TT,
                                         w_plant_max=d.constraints.w_max).total
        ET = A.zeta_directions(lm.Fe, A.eta1_directions(TT))
        rr = A.filtered_support_infinite(cl.A, rows, ET, eta_g).upper / np.asarray(
            d.constraints.eps_max[1:3])
        assert (round(rr[1], nd), round(rr[0], nd)) == (r3, r2)
    # the rigorous (exact-arithmetic) enclosure agrees with the float sums
    ex = A.filtered_support_infinite(m.loop.A, rows, E, eta_max, exact=True)
    np.testing.assert_allclose(ex.upper, sup.upper, rtol=1e-12)
    # the independent form overstates the η1 effect: measured 24× (ε1) .. 72× (ε3) .. 323× (r1)
    # at T = 10 ms; the overstatement grows like 1/T² as T shrinks
    ind = A.independent_support(m.loop.A, np.eye(8), E, eta_max, 800)[-1]
    grp = A.filtered_support_infinite(m.loop.A, np.eye(8), E, eta_max).upper
    ratio = ind / grp
    np.testing.assert_allclose(ratio[[0, 1, 2, 3, 4]], [322.8, 93.78, 23.56, 38.25, 72.35],
                               rtol=1e-3)


def test_directed_rounding_is_tight():
    """Exact operations stay points; inexact ones are exactly one ulp wide (directed rounding)."""
    assert Interval.point(2.0) * 1000.0 == Interval(2000.0, 2000.0)
    assert Interval.point(0.5) + 0.25 == Interval(0.75, 0.75)
    assert Interval.point(1.0) / 4.0 == Interval(0.25, 0.25)
    rng = np.random.default_rng(13)
    for x, y in zip(_rand_doubles(rng, 2000), _rand_doubles(rng, 2000), strict=True):
        for op in ("add", "mul", "div"):
            X, Y = Interval.point(x), Interval.point(y)
            r = {"add": X + Y, "mul": X * Y, "div": X / Y}[op]
            exact = {"add": Fraction(x) + Fraction(y), "mul": Fraction(x) * Fraction(y),
                     "div": Fraction(x) / Fraction(y)}[op]
            assert r.contains(exact)
            if Fraction(r.lo) == exact:
                assert r.lo == r.hi
            else:
                assert math.nextafter(r.lo, math.inf) == r.hi
    # extreme exponents fall back to a one-ulp outward step on both sides, still enclosing
    tiny, huge = 1e-300, 1e300
    for a, b in ((tiny, tiny * 3.3), (huge, 1.7), (tiny, 7.1)):
        assert (Interval.point(a) * b).contains(Fraction(a) * Fraction(b))
        assert (Interval.point(a) / b).contains(Fraction(a) / Fraction(b))


def test_finite_horizon_boundary_terms_of_eta1_and_delta_d_grouping(example):
    """Two structural facts of the lifted model, measured on the certified example.

    - η1: at s = 1 the pre-horizon values η1(i−1), η1(i−2) enter ε3 with weight 1/T each
      (their 1/T entries only cancel through the state later), so the finite-horizon grouped
      support of the ε3 row is 2 η̄1/T ≈ 34× hε3 at s = 1, much more than the stationary 4.7×.
    - Δd: the ε2, ε3 columns of A_ζ are zero (the lifted model propagates only the ε1 history),
      so the taps never overlap after one step and the grouped support *equals* the
      independent one: grouping gains nothing for Δd here.
    """
    d, m, _ = example
    T = d.T
    box = A.plant_coefficient_ranges(NOMINAL)
    eta = A.sampled_residual_bound(box, d.constraints.s1_max, d.constraints.u_max, T).total
    E = A.zeta_directions(m.lifted.Fe, A.eta1_directions(T))
    S = A.filtered_support(m.loop.A, np.eye(8)[[4]], E, eta, 5)
    assert S[1, 0] == pytest.approx(2 * eta / T, rel=1e-12)
    assert S[1, 0] / d.constraints.eps_max[2] == pytest.approx(33.74, abs=0.01)
    assert np.all(m.loop.A[:, 3:5] == 0.0)
    Edd = A.zeta_directions(m.lifted.Fe, A.delta_d_directions(T))
    np.testing.assert_allclose(A.filtered_support(m.loop.A, np.eye(8), Edd, 20.0, 40),
                               A.independent_support(m.loop.A, np.eye(8), Edd, 20.0, 40),
                               rtol=1e-14)
