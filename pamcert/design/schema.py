"""The pydantic models of a design file (schema 1), and its JSON Schema.

:class:`DesignFileModel` is the whole file; its section models (:class:`PlantSection`, ...)
validate the quantities to SI floats with the field types of :mod:`pamcert.design.fields`.
The ``[[scenario]]`` and ``[monte_carlo]`` tables are kept as raw tables by
:class:`DesignFileModel` and validated one by one with :class:`ScenarioModel` and
:class:`MonteCarloModel` (:mod:`pamcert.design.scenario`), so that every message can name its
scenario. :func:`design_json_schema` is the JSON Schema of the whole file, for editors.

Examples
--------
>>> PlantSection.model_fields["R"].description.split(":")[0]
'Moment arm R̃'
"""

from __future__ import annotations

from typing import Annotated, Any, get_args

from pydantic import Field, PlainValidator, WithJsonSchema, model_validator

from pamcert.design.expr import MAX_LENGTH as MAX_EXPRESSION_LENGTH
from pamcert.design.fields import (
    Expect,
    StrictModel,
    choice_list_type,
    choice_type,
    described,
    expression_type,
    frequency_type,
    invalid_value,
    nonnegative_number_type,
    number_list_type,
    positive_int_type,
    quantity_array_type,
    quantity_list,
    quantity_list_type,
    quantity_type,
    seed_type,
    text_type,
    weight_matrix_type,
)
from pamcert.design.types import (
    ASSUMPTION_NAMES,
    CONTROLLERS,
    GIVEN_NAMES,
    PLANTS,
    SCOPES,
    Formulation,
    InitialState,
    ReferenceKind,
)
from pamcert.design.units import describe_value

__all__ = [
    "MAX_DURATION",
    "MAX_RUNS",
    "SCHEMA_VERSION",
    "AdrcModel",
    "CertificateSection",
    "ConstraintsSection",
    "DesignFileModel",
    "DesignSection",
    "FalsifyModel",
    "GainsSection",
    "InitialModel",
    "MPCSection",
    "MonteCarloModel",
    "PdModel",
    "PlantRangeSection",
    "PlantSection",
    "ReferenceModel",
    "RequirementsSection",
    "SamplingSection",
    "ScenarioModel",
    "TDSection",
    "TruePlantModel",
    "design_json_schema",
]

#: The design-file format version this module reads.
SCHEMA_VERSION = 1
#: Longest scenario accepted [s].
MAX_DURATION = 3600.0
#: Most Monte Carlo runs accepted.
MAX_RUNS = 100_000


def _schema_version(value: Any) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise invalid_value(f"expected the integer {SCHEMA_VERSION}, got {describe_value(value)}")
    if value != SCHEMA_VERSION:
        raise invalid_value(
            f"unsupported schema {value}: this version of pamcert reads schema {SCHEMA_VERSION}"
        )
    return value


Length = quantity_type("length")
Pressure = quantity_type("pressure")
Mass = quantity_type("mass")
Acceleration = quantity_type("acceleration")
Time = quantity_type("time")
Angle = quantity_type("angle")
AngularRate = quantity_type("angular_rate")
AngularAcceleration = quantity_type("angular_acceleration")
AngularJerk = quantity_type("angular_jerk")
PositiveNumber = quantity_type("dimensionless")
SamplingPeriod = quantity_type("time", maximum=1.0, maximum_text="1 s")
TrackingBounds = quantity_list_type(("angle", "angular_rate"), ["20 deg", "50 deg/s"])
ESOBounds = quantity_list_type(
    ("angle", "angular_rate", "angular_acceleration"), ["1 deg", "10 deg/s", "100 deg/s^2"]
)
TrackingGains = number_list_type(2, [70, 10])
ESOGains = number_list_type(3, [150, 550, 100])
PositiveInteger = positive_int_type(8)
Horizon = positive_int_type(5, maximum=50)
StateWeight = weight_matrix_type(8, "1")
InputWeight = weight_matrix_type(4, "0.5")
FormulationChoice = choice_type(get_args(Formulation))
InitialStateChoice = choice_type(get_args(InitialState))
Name = text_type(max_length=200, nonempty=True)
Text = text_type()


class DesignSection(StrictModel):
    """[design]: what the design is."""

    name: Name = described(
        "Short name of the design, used in reports.", "paper-table2"
    )
    description: Text = described(
        "Free text (optional).", "Table 2 gains of Xu et al. 2025", default=""
    )


def _range_type(kind: str, example: list[str]) -> Any:
    return quantity_list_type((kind, kind), example)


class PlantRangeSection(StrictModel):
    """[plant.range]: ranges [lo, hi] of the true plant's parameters (docs/derivation.md §12).

    The controller keeps the nominal values of [plant]; each range must contain its nominal
    value. A parameter without a range is exactly its nominal value.
    """

    R: _range_type("length", ["0.095 m", "0.105 m"]) = described(
        "Range of the moment arm R̃: [length, length].", ["0.095 m", "0.105 m"], default=None)
    l: _range_type("length", ["0.29 m", "0.31 m"]) = described(  # noqa: E741
        "Range of the driving-link length l̃.", ["0.29 m", "0.31 m"], default=None)
    L0: _range_type("length", ["0.29 m", "0.31 m"]) = described(
        "Range of the PAM rest length L0.", ["0.29 m", "0.31 m"], default=None)
    b: _range_type("length", ["0.29 m", "0.31 m"]) = described(
        "Range of the rayon length b (3 L0² − b² > 0 over the box).", ["0.29 m", "0.31 m"],
        default=None)
    p0: _range_type("pressure", ["0.9 kPa", "1.1 kPa"]) = described(
        "Range of the preload pressure p0.", ["0.9 kPa", "1.1 kPa"], default=None)
    m: _range_type("mass", ["0.9 kg", "1.1 kg"]) = described(
        "Range of the mass m (e.g. the payload).", ["0.9 kg", "1.1 kg"], default=None)
    g: _range_type("acceleration", ["9.78 m/s^2", "9.83 m/s^2"]) = described(
        "Range of g.", ["9.78 m/s^2", "9.83 m/s^2"], default=None)
    k0: _range_type("dimensionless", [90, 110]) = described(
        "Range of the valve gain k0.", [90, 110], default=None)
    N: _range_type("dimensionless", [8, 8]) = described(
        "Range of the fibre turns N (real numbers: a model spread).", [8, 8], default=None)


class PlantSection(StrictModel):
    """[plant]: parameters of the pneumatic-muscle manipulator, eq. (1) (docs/derivation.md §1)."""

    R: Length = described(
        "Moment arm R̃: a length (SI: m). Number in m or string with unit.", "0.1 m"
    )
    l: Length = described("Driving-link length l̃: a length (SI: m).", "0.3 m")  # noqa: E741
    L0: Length = described("PAM rest length L0: a length (SI: m).", "0.3 m")
    b: Length = described(
        "Rayon (fibre) length b: a length (SI: m); 3 L0² − b² must be > 0.", "0.3 m"
    )
    p0: Pressure = described("Preload pressure p0: a pressure (SI: Pa).", "1 kPa")
    m: Mass = described("Mass m: a mass (SI: kg).", "1 kg")
    g: Acceleration = described(
        "Gravitational acceleration g (SI: m/s^2); optional, default 9.8.", "9.8 m/s^2", default=9.8
    )
    k0: PositiveNumber = described("Valve gain k0: a plain number > 0.", 100)
    N: PositiveInteger = described("Number of fibre turns N: a positive integer.", 8)
    range: PlantRangeSection | None = described(
        "[plant.range] table (optional): ranges of the true plant's parameters "
        "(docs/derivation.md §12).", default=None)


class SamplingSection(StrictModel):
    """[sampling]: the discrete-time controller."""

    T: SamplingPeriod = described("Sampling period T: a time (SI: s), 0 < T <= 1 s.", "10 ms")


class ConstraintsSection(StrictModel):
    """[constraints]: bounds of docs/derivation.md §1 and §6 (all > 0)."""

    s1_max: Angle = described("Bound s̄1 on |θ|: an angle (SI: rad).", "15 deg")
    s2_max: AngularRate = described("Bound s̄2 on |θ'|: an angular rate (SI: rad/s).", "30 deg/s")
    u_max: PositiveNumber = described("Bound ū on |u|: a plain number (valve command).", 1000)
    w_max: AngularAcceleration = described(
        "Bound w̄d on |w_d|: an angular acceleration (SI: rad/s^2); optional, default: "
        "kw s̄1² ū + (g/l̃) sin s̄1 from the model (docs/derivation.md §1).",
        10,
        default=None,
    )
    r_max: TrackingBounds = described(
        "Bounds [r̄1, r̄2] on the tracking error r = (v1 − ŝ1, v2 − ŝ2): "
        "[angle (rad), angular rate (rad/s)].",
        ["20 deg", "50 deg/s"],
    )
    eps_max: ESOBounds = described(
        "Bounds [hε1, hε2, hε3] on the ESO errors ε: "
        "[angle (rad), angular rate (rad/s), angular acceleration (rad/s^2)].",
        ["1 deg", "10 deg/s", "100 deg/s^2"],
    )
    dw_max: AngularJerk = described(
        "Bound Δ̄d on the disturbance rate |Δd|: an angular jerk (SI: rad/s^3); optional: "
        "when absent Δd is neglected, as in the paper (deviation D2, docs/derivation.md).",
        "1000 deg/s^3",
        default=None,
    )
    du_max: PositiveNumber = described(
        "Bound Δū on the input rate |u(i+1) − u(i)| per step: a plain number; optional. When "
        "given (and dw_max is not) Δ̄d is derived from it (docs/derivation.md §13) and the "
        "input rate is a given assumption checked in simulation.",
        200,
        default=None,
    )
    ref_max: TrackingBounds = described(
        "Reference envelope [v̄1, v̄2]: the largest |v1|, |v2| of the TD output the design is "
        "used with: [angle (rad), angular rate (rad/s)]; optional. With it the plant box "
        "θ̄ = v̄1 + r̄1 + hε1, θ̄' = v̄2 + r̄2 + hε2 is derived (docs/derivation.md §11).",
        ["8 deg", "28.3 deg/s"],
        default=None,
    )


class GainsSection(StrictModel):
    """[gains]: the candidate gains, raw (k, beta) or as bandwidths (omega_c, omega_o).

    Exactly one of the two forms; the bandwidths map to the gains by docs/derivation.md §16
    (k = (ω_c²/b0, 2ω_c/b0), β = (3ω_o, 3ω_o², ω_o³), b0 of the nominal plant).
    """

    k: TrackingGains = described(
        "Tracking gains [k1, k2] (SI: per rad, per rad/s); or give omega_c.", [70, 10],
        default=None,
    )
    beta: ESOGains = described(
        "ESO gains [β1, β2, β3] (SI: 1/s, 1/s^2, 1/s^3); or give omega_o.", [150, 550, 100],
        default=None,
    )
    omega_c: AngularRate = described(
        "Tracking bandwidth ω_c (SI: rad/s): k = (ω_c²/b0, 2ω_c/b0), docs/derivation.md §16.",
        "10.5 rad/s", default=None,
    )
    omega_o: AngularRate = described(
        "Observer bandwidth ω_o (SI: rad/s): β = (3ω_o, 3ω_o², ω_o³), docs/derivation.md §16.",
        "40 rad/s", default=None,
    )

    @model_validator(mode="after")
    def _one_form(self) -> GainsSection:
        for raw, bw, what in (("k", "omega_c", "tracking"), ("beta", "omega_o", "ESO")):
            has_raw, has_bw = getattr(self, raw) is not None, getattr(self, bw) is not None
            if has_raw and has_bw:
                raise invalid_value(f"give the {what} gains either as {raw} or as {bw}, "
                                    "not both")
            if not (has_raw or has_bw):
                raise invalid_value(f"missing the {what} gains: give {raw} = [...] or "
                                    f"{bw} = \"... rad/s\"")
        return self


class TDSection(StrictModel):
    """[td]: Han's tracking differentiator (docs/derivation.md §10)."""

    r: AngularAcceleration = described(
        "TD speed r_s: an angular acceleration (SI: rad/s^2).", "100 deg/s^2"
    )
    h0: Time = described(
        "TD filter step h0: a time (SI: s); optional, default T.", "10 ms", default=None
    )


class MPCSection(StrictModel):
    """[mpc]: the receding-horizon problem (docs/derivation.md §9)."""

    horizon: Horizon = described(
        "Prediction horizon Ts: an integer, 1 <= Ts <= 50.", 5
    )
    Q: StateWeight = described(
        "State weight Q (8x8, symmetric positive definite): a scalar s (s·I8), "
        "8 diagonal entries, or 8 rows of 8.",
        1,
    )
    R: InputWeight = described(
        "Input weight R (4x4, symmetric positive definite): a scalar s (s·I4), "
        "4 diagonal entries, or 4 rows of 4.",
        0.5,
    )
    formulation: FormulationChoice = described(
        'MPC constraint rows: "sound" (deviations D3-D5, docs/derivation.md) or "paper" '
        '(as printed); default "sound".',
        "sound",
        default="sound",
    )
    initial_state: InitialStateChoice = described(
        'Initial ζ of the MPC: "reconstructed" (implementable) or "oracle" (true ε, as the '
        'paper assumes); default "reconstructed".',
        "reconstructed",
        default="reconstructed",
    )


class RequirementsSection(StrictModel):
    """[requirements]: optional performance requirements, used by later stages."""

    tracking_error_max: Angle = described(
        "Largest acceptable |tracking error|: an angle (SI: rad); optional.",
        "0.05 deg",
        default=None,
    )
    tracking_error_max_moving: Angle = described(
        "Largest acceptable |θ − v1| for any reference the TD can produce (compared with the "
        "local bound at q_max, docs/derivation.md §15): an angle (SI: rad); optional.",
        "1.5 deg",
        default=None,
    )
    settle_time: Time = described(
        "Time after which the tracking requirement applies: a time (SI: s); optional.",
        "10 s",
        default=None,
    )
    du_max: PositiveNumber = described(
        "Largest acceptable per-step input change |u(i+1) - u(i)| after the settle time: a "
        "plain number (u is dimensionless); optional. Given, sim.<name>.smoothness fails when "
        "a scenario's rh-eso-mpc run exceeds it; without it chattering is a warning.",
        50,
        default=None,
    )


ScopeChoice = choice_type(SCOPES)
AssumptionList = choice_list_type(ASSUMPTION_NAMES)
GivenList = choice_list_type(GIVEN_NAMES)


class CertificateSection(StrictModel):
    """[certificate]: what the certificate covers (docs/derivation.md §11)."""

    scope: ScopeChoice = described(
        '"design-model" (the statement is about the Euler model (3)) or "sampled-plant" '
        '(the continuous plant under a zero-order hold; the sampled-data residual η1 enters '
        'the sets); default "design-model".', "design-model", default="design-model")
    neglect: AssumptionList = described(
        "Assumptions the verdict may neglect (a neglected assumption then warns instead of "
        'failing, and the verdict says "certified, neglecting ..."), e.g. ["dw"].',
        ["dw"], default=())
    given: GivenList = described(
        'Assumptions taken as given although the certificate could derive them: '
        '["plant_box"] uses s̄1, s̄2 as the plant box even when the reference envelope does '
        "not imply it (the simulation then checks it). The other assumptions are given by "
        "their number (constraints.w_max, constraints.dw_max).",
        ["plant_box"], default=())


class DesignFileModel(StrictModel):
    """A pamcert design file, schema 1 (TOML). Quantities: SI numbers or strings with a unit."""

    schema_version: Annotated[
        int,
        PlainValidator(_schema_version),
        WithJsonSchema({"type": "integer", "const": SCHEMA_VERSION}),
        Expect(f"schema = {SCHEMA_VERSION} (the design-file format version)"),
    ] = Field(alias="schema", description="Design-file format version: 1.", examples=[1])
    design: DesignSection = described("[design] table: name and description.")
    plant: PlantSection = described("[plant] table: plant parameters of eq. (1).")
    sampling: SamplingSection = described("[sampling] table: sampling period.")
    constraints: ConstraintsSection = described("[constraints] table: bounds.")
    gains: GainsSection = described("[gains] table: candidate gains.")
    td: TDSection = described("[td] table: tracking differentiator.")
    mpc: MPCSection = described("[mpc] table: MPC settings.")
    certificate: CertificateSection = Field(
        default_factory=CertificateSection,
        description="[certificate] table (optional): scope and accepted assumptions.",
    )
    requirements: RequirementsSection = Field(
        default_factory=RequirementsSection,
        description="[requirements] table (optional): performance requirements.",
    )
    scenario: list[dict[str, Any]] | None = Field(
        default=None,
        description="[[scenario]] tables (optional): simulation scenarios, validated by the "
        "simulation stage (pamcert.design.scenario).",
    )
    monte_carlo: dict[str, Any] | None = Field(
        default=None,
        description="[monte_carlo] table (optional): validated by the simulation stage.",
    )
    falsify: dict[str, Any] | None = Field(
        default=None,
        description="[falsify] table (optional): the search space of `pamcert falsify` "
        "beyond the certified envelope (pamcert.design.falsify_table).",
    )


# --------------------------------------------------------------------------------------------
# [[scenario]] and [monte_carlo]
# --------------------------------------------------------------------------------------------

AngleAny = quantity_type("angle", positive=False)
Duration = quantity_type("time", maximum=MAX_DURATION, maximum_text="3600 s")
Frequency = frequency_type()
ExpressionText = expression_type(MAX_EXPRESSION_LENGTH)
Gain = nonnegative_number_type()
Seed = seed_type()
ScenarioName = text_type(max_length=64, nonempty=True)
PlantChoice = choice_type(PLANTS)
ControllerChoice = choice_type(CONTROLLERS)
ReferenceKindChoice = choice_type(get_args(ReferenceKind))
Substeps = positive_int_type(4, maximum=1000)
Runs = positive_int_type(20, maximum=MAX_RUNS)
StepTimes = quantity_array_type("time", ["0 s", "4 s"], positive=False, max_items=1000)
StepValues = quantity_array_type("angle", ["5 deg", "-3 deg"], positive=False, max_items=1000)
InitialS = quantity_list_type(("angle", "angular_rate"), ["0 deg", "0 deg/s"], positive=False)

_OBSERVER_KINDS = ("angle", "angular_rate", "angular_acceleration")
_OBSERVER_WANT = ('a list [angle, angular rate, angular acceleration] such as ["0 deg", '
                  '"0 deg/s", "0 rad/s^2"], or "plant" (start on the plant: eps(0) = 0)')


def _observer_start(value: Any) -> Any:
    if value == "plant":
        return "plant"
    return quantity_list(value, _OBSERVER_KINDS, _OBSERVER_WANT, positive=False)


ObserverStart = Annotated[Any, PlainValidator(_observer_start),
                          WithJsonSchema({"anyOf": [{"type": "array", "minItems": 3,
                                                     "maxItems": 3},
                                                    {"const": "plant"}]})]


class ReferenceModel(StrictModel):
    """reference = { kind = "step", value }, { kind = "sine", amplitude, frequency, … } or
    { kind = "steps", times = [...], values = [...] }."""

    kind: ReferenceKindChoice = Field(description='"step", "sine" or "steps"')
    value: AngleAny = Field(default=None, description="step value: an angle")
    amplitude: AngleAny = Field(default=None, description="sine amplitude: an angle")
    frequency: Frequency = Field(default=None, description="sine frequency [Hz]")
    phase: AngleAny = Field(default=0.0, description="sine phase: an angle")
    offset: AngleAny = Field(default=0.0, description="sine offset: an angle")
    times: StepTimes = Field(
        default=None, description="steps: the times at which the reference switches to the "
        "matching entry of values (increasing, >= 0; before the first time it is 0)")
    values: StepValues = Field(
        default=None, description="steps: the angle held from each time on (as many as times)")

    @model_validator(mode="after")
    def _kind_keys(self) -> ReferenceModel:
        owners = {"value": "step", "amplitude": "sine", "frequency": "sine", "times": "steps",
                  "values": "steps"}
        extra = [k for k, kind in owners.items()
                 if kind != self.kind and getattr(self, k) is not None]
        if extra:
            verb = "belongs" if len(extra) == 1 else "belong"
            owner = " / ".join(dict.fromkeys(owners[k] for k in extra))
            raise invalid_value(f"{' and '.join(extra)} {verb} to a {owner} reference, not "
                                f"to kind = \"{self.kind}\"")
        if self.kind == "step":
            if self.value is None:
                raise invalid_value("a step reference needs value (an angle such as "
                                    "\"10 deg\")")
        elif self.kind == "sine":
            missing = [k for k in ("amplitude", "frequency") if getattr(self, k) is None]
            if missing:
                raise invalid_value(f"a sine reference needs {' and '.join(missing)}")
        else:
            missing = [k for k in ("times", "values") if getattr(self, k) is None]
            if missing:
                raise invalid_value(f"a steps reference needs {' and '.join(missing)} "
                                    '(e.g. times = ["0 s", "4 s"], values = ["5 deg", '
                                    '"-3 deg"])')
            if len(self.times) != len(self.values):
                raise invalid_value(f"a steps reference needs as many values as times, got "
                                    f"{len(self.times)} times and {len(self.values)} values",
                                    ("values",))
            for i, (a, b) in enumerate(zip(self.times, self.times[1:], strict=False)):
                if not b > a:
                    raise invalid_value(f"times must increase: times[{i + 1}] = {b:g} s is "
                                        f"not after times[{i}] = {a:g} s", ("times", i + 1))
            if self.times[0] < 0:
                raise invalid_value(f"times must be >= 0 s, got {self.times[0]:g} s",
                                    ("times", 0))
        return self


class InitialModel(StrictModel):
    """initial = { s = [θ, θ'], s_hat = [ŝ1, ŝ2, ŝ3], v = [v1, v2] }."""

    s: InitialS = Field(default=(0.0, 0.0))
    s_hat: ObserverStart = Field(default=(0.0, 0.0, 0.0))
    v: InitialS = Field(default=None)


class AdrcModel(StrictModel):
    """adrc = { k = [k1, k2], beta = [β1, β2, β3] } (defaults: the design's gains)."""

    k: TrackingGains = Field(default=None)
    beta: ESOGains = Field(default=None)


class PdModel(StrictModel):
    """pd = { kp, kd }."""

    kp: Gain
    kd: Gain


class TruePlantModel(StrictModel):
    """true_plant = { m = "1.05 kg", k0 = 95 }: the simulated plant's parameters that differ
    from [plant] (the controller keeps [plant]); each inside its [plant.range]."""

    R: Length = Field(default=None, description="moment arm R̃: a length")
    l: Length = Field(default=None, description="driving-link length l̃: a length")  # noqa: E741
    L0: Length = Field(default=None, description="PAM rest length L0: a length")
    b: Length = Field(default=None, description="rayon length b: a length")
    p0: Pressure = Field(default=None, description="preload pressure p0: a pressure")
    m: Mass = Field(default=None, description="mass m: a mass")
    g: Acceleration = Field(default=None, description="g: an acceleration")
    k0: PositiveNumber = Field(default=None, description="valve gain k0: a number")
    N: PositiveNumber = Field(default=None, description="fibre turns N: a number")


class ScenarioModel(StrictModel):
    """One [[scenario]] table."""

    name: ScenarioName
    description: Text = ""
    duration: Duration
    plant: PlantChoice = "model1"
    substeps: Substeps = 4
    reference: ReferenceModel
    initial: InitialModel = Field(default_factory=InitialModel)
    controllers: Annotated[
        list[ControllerChoice],
        Expect('an array of controllers such as ["rh-eso-mpc", "adrc", "pd"]'),
    ] = Field(default=["rh-eso-mpc"])
    adrc: AdrcModel | None = None
    pd: PdModel | None = None
    d: ExpressionText = None
    f: ExpressionText = None
    formulation: FormulationChoice = None
    initial_state: InitialStateChoice = None
    true_plant: TruePlantModel | None = None


class MonteCarloModel(StrictModel):
    """The [monte_carlo] table."""

    runs: Runs
    seed: Seed = 0
    scenario: ScenarioName = None
    initial_s: Annotated[list[list[Any]] | None, Expect(
        'ranges [[θ_lo, θ_hi], [ω_lo, ω_hi]] such as [["-1 deg", "1 deg"], [0, 0]]')] = None
    initial_s_hat: Annotated[list[list[Any]] | None, Expect(
        "ranges [[lo, hi], [lo, hi], [lo, hi]] for ŝ1, ŝ2, ŝ3")] = None
    disturbance_scale: Annotated[list[Any] | None, Expect(
        "a range [lo, hi] such as [0.5, 1.5]")] = None


FalsifyFamilyChoice = choice_type(("step", "steps", "sine"))
Budget = positive_int_type(400, maximum=MAX_RUNS)
StepCount = positive_int_type(3, maximum=20)


class FalsifyModel(StrictModel):
    """The [falsify] table: what ``pamcert falsify`` searches besides the reference envelope."""

    budget: Budget = described("Simulations of one search (default 400).", 400, default=400)
    seed: Seed = described("Seed of the search (default 0).", 0, default=0)
    duration: Duration = described("Length of every searched scenario (default 10 s).",
                                   "10 s", default=10.0)
    plants: Annotated[list[PlantChoice] | None, Expect(
        'an array of plants such as ["model1", "model37"]')] = described(
        'Plants searched (default: "model1", and "model37" when d or f are known).',
        ["model1", "model37"], default=None)
    references: Annotated[list[FalsifyFamilyChoice] | None, Expect(
        'an array of reference kinds such as ["step", "steps", "sine"]')] = described(
        "Reference shapes searched (default all three).", ["step", "steps", "sine"],
        default=None)
    steps: StepCount = described("Levels of a searched steps reference (default 3).", 3,
                                 default=3)
    frequency: Annotated[list[Any] | None, Expect(
        'a range [lo, hi] such as ["0.01 Hz", "0.5 Hz"]')] = described(
        "Range of a searched sine's frequency (default 0.01 Hz to 0.5 Hz).",
        ["0.01 Hz", "0.5 Hz"], default=None)
    initial_s: Annotated[list[list[Any]] | None, Expect(
        'ranges [[θ_lo, θ_hi], [ω_lo, ω_hi]] such as [["-2 deg", "2 deg"], [0, 0]]')] = \
        described("Ranges of the initial plant state (θ(0), θ'(0)) searched (default 0); the "
                  "observer and the TD start on it, so the MPC's initial state is 0.",
                  [["-2 deg", "2 deg"], ["-2 deg/s", "2 deg/s"]], default=None)
    disturbance_scale: Annotated[list[Any] | None, Expect(
        "a range [lo, hi] such as [0.5, 1.5]")] = described(
        "Range of the factor on model 37's d and f (default [1, 1]).", [0.5, 1.5],
        default=None)
    d: ExpressionText = described(
        "Model 37's d (default: the first model37 scenario's).", "2*sin(t/20)", default=None)
    f: ExpressionText = described(
        "Model 37's f (default: the first model37 scenario's).", "sin(theta/2)", default=None)


# --------------------------------------------------------------------------------------------
# JSON Schema
# --------------------------------------------------------------------------------------------


def _scenario_json_schemas() -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """JSON Schemas of one ``[[scenario]]`` table and of ``[monte_carlo]``, and their $defs.

    The references point at ``#/$defs/…`` of the document the schemas are embedded in.
    """
    ref = "#/$defs/{model}"
    scenario = ScenarioModel.model_json_schema(by_alias=True, ref_template=ref)
    monte_carlo = MonteCarloModel.model_json_schema(by_alias=True, ref_template=ref)
    defs = {**scenario.pop("$defs", {}), **monte_carlo.pop("$defs", {})}
    return scenario, monte_carlo, defs


def design_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a schema-1 design file, for editor validation.

    Generated from the pydantic models: every key has a description with its unit and an
    example; objects have ``"additionalProperties": false``.

    Returns
    -------
    dict
        The schema, JSON-ready; ``[[scenario]]`` and ``[monte_carlo]`` are described by
        :class:`ScenarioModel` and :class:`MonteCarloModel`.

    Examples
    --------
    >>> s = design_json_schema()
    >>> s["additionalProperties"], "plant" in s["properties"], s["required"][0]
    (False, True, 'schema')
    """
    schema = DesignFileModel.model_json_schema(by_alias=True)
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://pamcert.invalid/schema/design-1.json",
        **schema,
    }
    schema["title"] = "pamcert design file, schema 1"
    scenario, monte_carlo, defs = _scenario_json_schemas()
    schema.setdefault("$defs", {}).update(defs)
    schema["properties"]["scenario"] = {
        "type": "array", "items": scenario,
        "description": schema["properties"]["scenario"].get("description", "")}
    schema["properties"]["monte_carlo"] = {
        **monte_carlo,
        "description": schema["properties"]["monte_carlo"].get("description", "")}
    falsify = FalsifyModel.model_json_schema(by_alias=True, ref_template="#/$defs/{model}")
    schema["$defs"].update(falsify.pop("$defs", {}))
    schema["properties"]["falsify"] = {
        **falsify, "description": schema["properties"]["falsify"].get("description", "")}
    return schema
