"""The typed, validated design: every quantity in SI units, angles in radians.

A :class:`Design` is what :func:`pamcert.design.loader.load_design` returns and what every later
stage consumes; its ``scenarios`` are :class:`Scenario` objects and its ``monte_carlo`` a
:class:`MonteCarlo` (or None). Every object is immutable; numpy arrays are read-only.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, TypeAlias, TypedDict, get_args

import numpy as np

from pamcert.design.expr import Expression

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = [
    "ASSUMPTION_NAMES",
    "CONTROLLERS",
    "GIVEN_NAMES",
    "SCOPES",
    "CertificateSettings",
    "Scope",
    "PLANTS",
    "AdrcGains",
    "Constraints",
    "Controller",
    "Design",
    "FalsifySettings",
    "Formulation",
    "Gains",
    "InitialState",
    "MPCSettings",
    "MonteCarlo",
    "PdGains",
    "Perturbation",
    "Plant",
    "PlantModel",
    "Reference",
    "ReferenceKind",
    "Requirements",
    "Scenario",
    "Source",
    "TomlValue",
    "TrackingDifferentiator",
]

#: MPC constraint rows: the sound ones (deviations D3-D5, docs/derivation.md) or as printed.
Formulation: TypeAlias = Literal["sound", "paper"]
#: Initial ζ of the MPC: reconstructed from the observer (implementable) or the true ε.
InitialState: TypeAlias = Literal["reconstructed", "oracle"]
#: A controller a scenario simulates.
Controller: TypeAlias = Literal["rh-eso-mpc", "adrc", "pd"]
#: The plant a scenario simulates: eq. (1), eq. (37), or the design model eq. (3).
PlantModel: TypeAlias = Literal["model1", "model37", "design"]
#: The shape of a scenario's reference.
ReferenceKind: TypeAlias = Literal["step", "sine", "steps"]
#: What a certificate covers (docs/derivation.md §11).
Scope: TypeAlias = Literal["design-model", "sampled-plant"]
#: Every scope, default first.
SCOPES: tuple[Scope, ...] = get_args(Scope)
#: The assumptions A1-A6 of docs/derivation.md §11, by check name without "assume.".
ASSUMPTION_NAMES: tuple[str, ...] = (
    "plant_box", "w_bound", "dw", "sampled_data", "initial_state", "parameter_ranges")
#: Assumptions a design may mark given although they could be derived.
GIVEN_NAMES: tuple[str, ...] = ("plant_box",)
#: A value as written in a TOML file (dates and times as ISO strings).
TomlValue: TypeAlias = "str | int | float | bool | list[TomlValue] | dict[str, TomlValue]"

#: Every controller, in report order.
CONTROLLERS: tuple[Controller, ...] = get_args(Controller)
#: Every plant a scenario may name.
PLANTS: tuple[PlantModel, ...] = get_args(PlantModel)


def _frozen(a: ArrayLike) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Plant:
    """Plant parameters of eq. (1) (docs/derivation.md §1), SI."""

    R: float  # moment arm R̃ [m]
    l: float  # noqa: E741 - driving-link length l̃ [m], the paper's name
    L0: float  # PAM rest length [m]
    b: float  # rayon length [m]
    p0: float  # preload pressure [Pa]
    m: float  # mass [kg]
    g: float  # gravity [m/s²]
    k0: float  # valve gain [-]
    N: int  # fibre turns [-]


@dataclass(frozen=True)
class Constraints:
    """Constraint bounds (docs/derivation.md §1, §6), SI/radians."""

    s1_max: float  # |θ| bound [rad]
    s2_max: float  # |θ'| bound [rad/s]
    u_max: float  # |u| bound [-]
    w_max: float | None  # w̄d [rad/s²]; None: derived from the model (docs/derivation.md §1)
    r_max: np.ndarray  # (r̄1 [rad], r̄2 [rad/s])
    eps_max: np.ndarray  # (hε1 [rad], hε2 [rad/s], hε3 [rad/s²])
    # bound on |Δd| [rad/s³]; None: Δd neglected (deviation D2, docs/derivation.md)
    dw_max: float | None
    # bound Δū on |u(i+1) − u(i)| [-]; None: not bounded (docs/derivation.md §13)
    du_max: float | None = None
    # reference envelope (v̄1 [rad], v̄2 [rad/s]); None: not declared (docs/derivation.md §11)
    ref_max: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "r_max", _frozen(self.r_max))
        object.__setattr__(self, "eps_max", _frozen(self.eps_max))
        if self.ref_max is not None:
            object.__setattr__(self, "ref_max", _frozen(self.ref_max))


@dataclass(frozen=True)
class CertificateSettings:
    """[certificate] (docs/derivation.md §11): scope and the accepted assumptions."""

    scope: Scope = "design-model"
    neglect: tuple[str, ...] = ()
    given: tuple[str, ...] = ()


@dataclass(frozen=True)
class Gains:
    """Candidate gains: tracking k = (k1, k2), ESO β = (β1, β2, β3), SI.

    ``omega_c`` / ``omega_o`` [rad/s] are the bandwidths the gains were derived from when the
    design file gave them (docs/derivation.md §16), else None.
    """

    k: np.ndarray
    beta: np.ndarray
    omega_c: float | None = None
    omega_o: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "k", _frozen(self.k))
        object.__setattr__(self, "beta", _frozen(self.beta))


@dataclass(frozen=True)
class TrackingDifferentiator:
    """Han's TD (docs/derivation.md §10): speed r_s [rad/s²] and filter step h0 [s]."""

    r: float
    h0: float


@dataclass(frozen=True)
class MPCSettings:
    """MPC settings (docs/derivation.md §9): horizon Ts, weights Q (8×8) and R (4×4)."""

    horizon: int
    Q: np.ndarray
    R: np.ndarray
    formulation: Formulation = "sound"
    initial_state: InitialState = "reconstructed"

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _frozen(self.Q))
        object.__setattr__(self, "R", _frozen(self.R))


@dataclass(frozen=True)
class Requirements:
    """Optional performance requirements."""

    tracking_error_max: float | None = None  # [rad]
    tracking_error_max_moving: float | None = None  # [rad], any reference (local bound, q̄)
    settle_time: float | None = None  # [s]
    du_max: float | None = None  # largest per-step |Δu| after the settle time (u dimensionless)


@dataclass(frozen=True)
class Source:
    """Where a design came from: path, sha256 of the bytes, key → line, and values as written."""

    path: str
    sha256: str
    key_lines: dict[str, int] = field(default_factory=dict)
    as_written: dict[str, TomlValue] = field(default_factory=dict)

    def line_of(self, key: str | None) -> int | None:
        """Line of ``key`` in the file, or of its nearest parent table; None if unknown. An
        array element (``constraints.eps_max[2]``) is on the line of its array.

        Examples
        --------
        >>> Source("d.toml", "", key_lines={"plant": 3}).line_of("plant.R")
        3
        >>> Source("d.toml", "", key_lines={"c": 1, "c.eps_max": 9}).line_of("c.eps_max[2]")
        9
        """
        while key:
            if key in self.key_lines:
                return self.key_lines[key]
            if key.endswith("]") and "[" in key:
                key = key[:key.rindex("[")]
                continue
            key = key.rpartition(".")[0]
        return None


# --------------------------------------------------------------------------------------------
# Simulation scenarios ([[scenario]], [monte_carlo])
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """The reference v0(t) [rad]: a step ``value``, ``offset + amplitude sin(2π f t + φ)``, or
    a staircase (``steps``): ``values[k]`` from ``times[k]`` on, 0 before ``times[0]``.

    Examples
    --------
    >>> r = Reference("sine", amplitude=1.0, frequency=0.25, phase=0.0)
    >>> round(r(1.0), 12)
    1.0
    >>> s = Reference("steps", times=(0.0, 2.0), values=(0.1, -0.1))
    >>> s(1.99), s(2.0), Reference("steps", times=(1.0,), values=(0.2,))(0.5)
    (0.1, -0.1, 0.0)
    """

    kind: ReferenceKind
    value: float = 0.0
    amplitude: float = 0.0
    frequency: float = 0.0  # Hz
    phase: float = 0.0  # rad
    offset: float = 0.0  # rad
    times: tuple[float, ...] = ()  # [s], increasing (steps)
    values: tuple[float, ...] = ()  # [rad] (steps)

    def __call__(self, t: float) -> float:
        if self.kind == "step":
            return self.value
        if self.kind == "steps":
            k = bisect.bisect_right(self.times, t)
            return self.values[k - 1] if k else 0.0
        return self.offset + self.amplitude * math.sin(
            2 * math.pi * self.frequency * t + self.phase)

    @property
    def peak(self) -> float:
        """The largest |v0(t)| over all t [rad]."""
        if self.kind == "step":
            return abs(self.value)
        if self.kind == "steps":
            return max((abs(v) for v in self.values), default=0.0)
        return abs(self.offset) + abs(self.amplitude)

    def to_dict(self) -> dict[str, object]:
        """The reference as JSON-ready data, SI units in the key names."""
        if self.kind == "step":
            return {"kind": "step", "value_rad": self.value}
        if self.kind == "steps":
            return {"kind": "steps", "times_s": list(self.times),
                    "values_rad": list(self.values)}
        return {"kind": "sine", "amplitude_rad": self.amplitude, "frequency_hz": self.frequency,
                "phase_rad": self.phase, "offset_rad": self.offset}


@dataclass(frozen=True)
class AdrcGains:
    """Gains of the ADRC baseline: tracking k = (k1, k2), ESO β = (β1, β2, β3).

    A None entry stands for the design's own ``[gains]``.
    """

    k: tuple[float, float] | None
    beta: tuple[float, float, float] | None


@dataclass(frozen=True)
class PdGains:
    """PD baseline u = k_p e + k_d ė, e = v0 − θ [rad]."""

    kp: float
    kd: float


@dataclass(frozen=True)
class Scenario:
    """One validated ``[[scenario]]`` table (SI, radians).

    Attributes
    ----------
    name, description : str
    index : int
        Position in the file (0-based); ``key`` is ``"scenario.<index>"``.
    duration : float [s]
    plant : {"model1", "model37", "design"}
    substeps : int
    reference : Reference
    s0 : tuple (θ(0) [rad], θ'(0) [rad/s])
    s_hat0 : tuple (ŝ1(0) [rad], ŝ2(0) [rad/s], ŝ3(0) [rad/s²]) or "plant"
        "plant": ŝ(0) = (θ(0), θ'(0), w_d(0)) (ε(0) = 0).
    v0 : tuple or None
        TD initial state (v1, v2); None: equal to s0.
    controllers : tuple of str
    adrc : AdrcGains or None
        None: the design's [gains].
    pd : PdGains or None
    d, f : Expression or None
    true_plant : tuple of (str, float)
        Parameters of the simulated plant that differ from ``[plant]`` (inside
        ``[plant.range]``); the controller keeps the nominal ones.
    formulation, initial_state : str or None
        Overrides of ``[mpc].formulation`` / ``[mpc].initial_state`` for this scenario (None:
        the design's). A scenario with another formulation than the design's is simulated with
        that formulation's rows; its checks then do not speak for the design's certificate.
    """

    name: str
    index: int
    duration: float
    plant: PlantModel
    reference: Reference
    s0: tuple[float, float] = (0.0, 0.0)
    s_hat0: tuple[float, float, float] | Literal["plant"] = (0.0, 0.0, 0.0)
    v0: tuple[float, float] | None = None
    controllers: tuple[Controller, ...] = ("rh-eso-mpc",)
    adrc: AdrcGains | None = None
    pd: PdGains | None = None
    d: Expression | None = None
    f: Expression | None = None
    substeps: int = 4
    description: str = ""
    formulation: Formulation | None = None
    initial_state: InitialState | None = None
    #: (name, SI value) of the simulated plant's parameters that differ from [plant]
    true_plant: tuple[tuple[str, float], ...] = ()

    @property
    def key(self) -> str:
        """The key path of the table in the design file, ``"scenario.<index>"``."""
        return f"scenario.{self.index}"

    def to_dict(self) -> dict[str, object]:
        """The scenario as JSON-ready data (expressions as their text)."""
        adrc = None
        if self.adrc is not None:
            adrc = {"k": None if self.adrc.k is None else list(self.adrc.k),
                    "beta": None if self.adrc.beta is None else list(self.adrc.beta)}
        return {
            "name": self.name,
            "description": self.description,
            "duration_s": self.duration,
            "plant": self.plant,
            "substeps": self.substeps,
            "reference": self.reference.to_dict(),
            "initial_s": list(self.s0),
            "initial_s_hat": (self.s_hat0 if isinstance(self.s_hat0, str)
                              else list(self.s_hat0)),
            "initial_v": None if self.v0 is None else list(self.v0),
            "controllers": list(self.controllers),
            "adrc": adrc,
            "pd": None if self.pd is None else {"kp": self.pd.kp, "kd": self.pd.kd},
            "d": None if self.d is None else self.d.source,
            "f": None if self.f is None else self.f.source,
            "formulation": self.formulation,
            "initial_state": self.initial_state,
            **({"true_plant": dict(self.true_plant)} if self.true_plant else {}),
        }


class Perturbation(TypedDict):
    """The initial states and disturbance scale of one Monte Carlo run."""

    s0: tuple[float, ...]
    s_hat0: tuple[float, ...] | Literal["plant"]
    disturbance_scale: float


@dataclass(frozen=True)
class MonteCarlo:
    """A validated ``[monte_carlo]`` table: uniform ranges, SI.

    ``initial_s`` is ((θ_lo, θ_hi), (ω_lo, ω_hi)) or None (keep the scenario's); likewise
    ``initial_s_hat`` (3 ranges) and ``disturbance_scale`` (lo, hi).
    """

    runs: int
    seed: int
    scenario: str
    initial_s: tuple[tuple[float, float], ...] | None = None
    initial_s_hat: tuple[tuple[float, float], ...] | None = None
    disturbance_scale: tuple[float, float] | None = None

    def run_seeds(self) -> list[int]:
        """One independent seed per run, from ``seed`` (same whatever the number of workers)."""
        return [int(x) for x in
                np.random.SeedSequence(self.seed).generate_state(self.runs, dtype=np.uint32)]

    def sample(self, run_seed: int, scenario: Scenario) -> Perturbation:
        """The perturbation of one run: ``{"s0", "s_hat0", "disturbance_scale"}``."""
        rng = np.random.default_rng(run_seed)
        out = Perturbation(s0=scenario.s0, s_hat0=scenario.s_hat0, disturbance_scale=1.0)
        if self.initial_s is not None:
            out["s0"] = tuple(float(rng.uniform(lo, hi)) for lo, hi in self.initial_s)
        if self.initial_s_hat is not None:
            out["s_hat0"] = tuple(float(rng.uniform(lo, hi)) for lo, hi in self.initial_s_hat)
        if self.disturbance_scale is not None:
            lo, hi = self.disturbance_scale
            out["disturbance_scale"] = float(rng.uniform(lo, hi))
        return out

    def to_dict(self) -> dict[str, object]:
        """The table as JSON-ready data (ranges as lists)."""
        def ranges(x: tuple[tuple[float, float], ...] | None) -> list[list[float]] | None:
            return None if x is None else [list(r) for r in x]

        return {"runs": self.runs, "seed": self.seed, "scenario": self.scenario,
                "initial_s": ranges(self.initial_s), "initial_s_hat": ranges(self.initial_s_hat),
                "disturbance_scale": None if self.disturbance_scale is None
                else list(self.disturbance_scale)}


@dataclass(frozen=True)
class FalsifySettings:
    """A validated ``[falsify]`` table (SI): the search space of ``pamcert falsify`` besides
    the reference envelope ``constraints.ref_max`` and ``[plant.range]``.

    ``initial_s``: ((θ_lo, θ_hi), (ω_lo, ω_hi)); ``frequency`` and ``disturbance_scale``:
    (lo, hi); ``d``, ``f``: model 37's terms (None: none).
    """

    budget: int = 400
    seed: int = 0
    duration: float = 10.0
    plants: tuple[PlantModel, ...] = ("model1",)
    references: tuple[str, ...] = ("step", "steps", "sine")
    steps: int = 3
    frequency: tuple[float, float] = (0.01, 0.5)
    initial_s: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0))
    disturbance_scale: tuple[float, float] = (1.0, 1.0)
    d: Expression | None = None
    f: Expression | None = None

    def to_dict(self) -> dict[str, object]:
        """The table as JSON-ready data."""
        return {"budget": self.budget, "seed": self.seed, "duration_s": self.duration,
                "plants": list(self.plants), "references": list(self.references),
                "steps": self.steps, "frequency_hz": list(self.frequency),
                "initial_s": [list(r) for r in self.initial_s],
                "disturbance_scale": list(self.disturbance_scale),
                "d": None if self.d is None else self.d.source,
                "f": None if self.f is None else self.f.source}


@dataclass(frozen=True)
class Design:
    """A validated design file (schema 1)."""

    name: str
    description: str
    plant: Plant
    T: float  # sampling period [s]
    constraints: Constraints
    gains: Gains
    td: TrackingDifferentiator
    mpc: MPCSettings
    requirements: Requirements
    scenarios: tuple[Scenario, ...] = ()
    monte_carlo: MonteCarlo | None = None
    source: Source = field(default_factory=lambda: Source(path="<memory>", sha256=""))
    warnings: tuple[str, ...] = ()
    #: Ranges (lo, hi) [SI] of the true plant's parameters, by [plant] name (§12); a parameter
    #: not listed is exactly its nominal value.
    plant_range: dict[str, tuple[float, float]] = field(default_factory=dict)
    certificate: CertificateSettings = field(default_factory=CertificateSettings)
    #: The validated ``[falsify]`` table (defaults when the file has none).
    falsify: FalsifySettings = field(default_factory=FalsifySettings)
