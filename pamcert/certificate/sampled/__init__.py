"""The real sampled loop near the reference (docs/derivation.md §17).

The certificate stages prove properties of the Euler design model (3). The arm is a continuous
plant under a zero-order hold, and near the reference, where no row of Prob 1 is active, the
whole loop — plant, RH-ESO, TD, the MPC's unconstrained law with its l̄ memory and the
reconstruction of ζ̂(0) — is linear. This package builds that loop exactly and proves (or
refutes) its stability over the plant-parameter box.

State (16 entries, :data:`STATE_NAMES`), one sample:

    X = [θ, θ' | ŝ1, ŝ2, ŝ3 | v1, v2 | ε1(i−1), ε1(i−2), ε1(i−3) | l(i−1) | l(i−2)]

Plant: on [t_i, t_i + T) with u(i) held, θ'' = −a1 θ + b0' u + ρ(t), a1 = b1' + (g/l̃') cos θ0
− 2 kw' θ0 u0 and b0' (+ kw' θ0²) the true plant linearised about an operating point (θ0, u0);
ρ collects the remainder (the gravity curvature, kw' (θ² u − θ0² u − 2 θ0 u0 (θ − θ0)),
model 37's d and f, the constant of the linearisation). Exact zero-order hold:

    [θ; θ'](i+1) = Φ(a1) [θ; θ'](i) + Γ(a1) (b0' u(i)) + diag(Γ(a1)) ρ̃(i),

Φ = expm(A_c T), Γ = ∫₀ᵀ expm(A_c τ) dτ e2, A_c = [[0, 1], [−a1, 0]], |ρ̃_k(i)| ≤ sup |ρ| on
the period (the two entries of Γ are positive for √a1 T < π/2, so the held-equivalent input of
each plant row is a weighted mean of ρ).

Controller (nominal b0, b1, as the simulator runs it): ε1(i) = θ − ŝ1; r = (v1 − ŝ1, v2 − ŝ2);
ε2(i), ε3(i) reconstructed from rows 2–3 of the lifted model (Δd = 0); p = [ζ̂(0); l̄; ŝ3];
[c; l] = K0 p (the first move of the unconstrained QP, :func:`~pamcert.certificate.local_bound
.unconstrained_law`); u = k1 r1 + k2 r2 + c − ŝ3/b0; the ESO (9)–(11) with e1 = ε1(i); the TD
v1⁺ = v1 + T v2, v2⁺ = v2 + T fhan with fhan a bounded input (|fhan| ≤ r_s).

Closed loop: X(i+1) = M(a1, b0') X(i) + N w(i), w = [fhan, ρ̃1, ρ̃2].

Stability over the box (:func:`robust_stability`): M is affine in the six plant numbers
(Φ11, Φ12, Φ21, Φ22, b0'Γ1, b0'Γ2); Φ and Γ are power series in a1 (entire functions), so on
the box a1 ∈ [a_lo, a_hi], b0' ∈ [β_lo, β_hi] every M equals a convex combination Σ λ_k M_k
of the four corner matrices (bilinear interpolation reproduces b0'·(linear function of a1)
exactly) plus a remainder Δ with ‖Δ‖₂ ≤ ε (the second-derivative bound of the series in the
plant rows, and the rounding of the corners to a short grid in every row). With P ≻ 0,
λ_ I ⪯ P ⪯ λ̄ I and M_kᵀ P M_k ⪯ r² P at every corner, all proved in exact rational
arithmetic, the P-norm ‖x‖_P = √(xᵀPx) gives, for every plant of the box,

    ‖M x‖_P ≤ Σ λ_k ‖M_k x‖_P + ‖Δ x‖_P ≤ (r + ε √(λ̄/λ_)) ‖x‖_P,

so ρ(M) ≤ r + ε √(λ̄/λ_) < 1 when the slack 1 − r − ε √(λ̄/λ_) is positive (decided exactly
too). The margins are relative to P, so they survive the rounding of P and small changes of
the corners. P comes first from Lyapunov equations of the mean corner matrix (fast), else from
an SDP that asks every corner for the decrease rate r² = 1 − δ (:func:`_sdp_candidates`); a
box without one such P is halved (the parameters are constants, so one P per piece is enough
for ρ(M) < 1 on the box) up to :data:`SPLIT_DEPTH` times. Without ``[plant.range]`` the box
still spans the operating angles |θ0| ≤ s̄1.
"""


from pamcert.certificate.sampled import local, loop, polytope, stability
from pamcert.certificate.sampled.local import (
    PlantTerms,
    SampledLevel,
    SampledLocalBound,
    intersample_bounds,
    plant_terms,
    remainder_bound,
    remainder_slopes,
    sampled_local_bound,
    sampled_local_checks,
)
from pamcert.certificate.sampled.loop import (
    INPUT_NAMES,
    LOOP_STATES,
    N_X,
    STATE_NAMES,
    ControllerMaps,
    Mode,
    ParameterBox,
    SampledLoop,
    controller_maps,
    dominant_mode,
    parameter_box,
    plant_zoh,
    plant_zoh_series,
    sampled_loop,
)
from pamcert.certificate.sampled.polytope import (
    SampledPolytope,
    sampled_polytope,
)
from pamcert.certificate.sampled.stability import (
    RobustStability,
    robust_stability,
    sampled_stability,
)

__all__ = [
    "ControllerMaps",
    "INPUT_NAMES",
    "LOOP_STATES",
    "Mode",
    "N_X",
    "ParameterBox",
    "PlantTerms",
    "RobustStability",
    "STATE_NAMES",
    "SampledLevel",
    "SampledLocalBound",
    "SampledLoop",
    "SampledPolytope",
    "controller_maps",
    "dominant_mode",
    "intersample_bounds",
    "parameter_box",
    "plant_terms",
    "plant_zoh",
    "plant_zoh_series",
    "remainder_bound",
    "remainder_slopes",
    "robust_stability",
    "sampled_local_bound",
    "sampled_local_checks",
    "sampled_loop",
    "sampled_polytope",
    "sampled_stability",
    "local",
    "loop",
    "polytope",
    "stability",
]
