"""Simulation scenarios: validation of ``[[scenario]]`` and ``[monte_carlo]`` tables.

:func:`parse_scenarios` and :func:`parse_monte_carlo` are the hooks that
:func:`pamcert.design.loader.load_design` calls; they apply the same rules as the rest of the
design file (pydantic models that reject unknown keys, quantities with units read by
:mod:`pamcert.design.units`, every problem reported as a :class:`~pamcert.errors.DesignFileError` with
the key, e.g. ``scenario.0.reference.value`` — indexes are 0-based, as in the key-line map —
and the scenario's name in the message).

A scenario (all values SI after validation, angles in radians)::

    [[scenario]]
    name = "sec4-1-step"            # letters, digits, - _ . ; used in check ids and file names
    duration = "50 s"
    plant = "model1"                # "model1" (eq. 1), "model37" (eq. 37), "design" (eq. 3)
    substeps = 4                    # RK4 substeps per sampling period (continuous plants)
    reference = { kind = "step", value = "10 deg" }
    # reference = { kind = "sine", amplitude = "10 deg", frequency = "0.06 Hz",
    #               phase = "90 deg", offset = "0 deg" }
    initial = { s = ["0 deg", "0 deg/s"], s_hat = ["0 deg", "0 deg/s", "0 rad/s^2"] }
    controllers = ["rh-eso-mpc", "adrc", "pd"]
    adrc = { k = [70, 10], beta = [150, 550, 100] }   # optional, default: [gains]
    pd = { kp = 100, kd = 2 }                          # required with "pd"
    d = "2*sin(t/20)"               # model37 / design only: expressions in t, theta, omega
    f = "sin(theta/2)"
    formulation = "paper"           # optional: override [mpc].formulation for this scenario
    initial_state = "oracle"        # optional: override [mpc].initial_state

``initial.v`` (optional, [angle, angular rate]) starts the TD; default ``initial.s``.
``initial.s_hat = "plant"`` starts the observer on the plant: ŝ(0) = (θ(0), θ'(0), w_d(0))
with w_d at u = 0, i.e. ε(0) = 0 (it then follows the Monte Carlo perturbations of ``s``).
A bare number for ``frequency`` is in Hz; a string may give ``Hz`` or an angular frequency
(``"0.377 rad/s"``, divided by 2π).

Monte Carlo::

    [monte_carlo]
    runs = 20
    seed = 1
    scenario = "sec4-1-step"        # the scenario it perturbs (default: the only one)
    initial_s = [["-1 deg", "1 deg"], ["-5 deg/s", "5 deg/s"]]     # uniform ranges
    initial_s_hat = [["-0.5 deg", "0.5 deg"], [0, 0], [0, 0]]
    disturbance_scale = [0.5, 1.5]  # multiplies d and f (needs a scenario with d or f)
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError, model_validator

from pamcert.design.expr import MAX_LENGTH as MAX_EXPRESSION_LENGTH
from pamcert.design.expr import Expression, parse_expression
from pamcert.design.units import NUMBER_TEXT, QuantityError, describe_value, finite_number, to_si
from pamcert.errors import DesignFileError

CONTROLLERS: tuple[str, ...] = ("rh-eso-mpc", "adrc", "pd")
PLANTS: tuple[str, ...] = ("model1", "model37", "design")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
MAX_DURATION = 3600.0
MAX_RUNS = 100_000
MAX_SCENARIOS = 1000


@dataclass(frozen=True)
class Reference:
    """The reference v0(t) [rad]: a step ``value`` or ``offset + amplitude sin(2π f t + φ)``.

    Examples
    --------
    >>> r = Reference("sine", amplitude=1.0, frequency=0.25, phase=0.0)
    >>> round(r(1.0), 12)
    1.0
    """

    kind: str
    value: float = 0.0
    amplitude: float = 0.0
    frequency: float = 0.0  # Hz
    phase: float = 0.0  # rad
    offset: float = 0.0  # rad

    def __call__(self, t: float) -> float:
        if self.kind == "step":
            return self.value
        return self.offset + self.amplitude * math.sin(
            2 * math.pi * self.frequency * t + self.phase)

    def to_dict(self) -> dict:
        if self.kind == "step":
            return {"kind": "step", "value_rad": self.value}
        return {"kind": "sine", "amplitude_rad": self.amplitude, "frequency_hz": self.frequency,
                "phase_rad": self.phase, "offset_rad": self.offset}


@dataclass(frozen=True)
class AdrcGains:
    """Gains of the ADRC baseline: tracking k = (k1, k2), ESO β = (β1, β2, β3)."""

    k: tuple[float, float]
    beta: tuple[float, float, float]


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
    formulation, initial_state : str or None
        Overrides of ``[mpc].formulation`` / ``[mpc].initial_state`` for this scenario (None:
        the design's). A scenario with another formulation than the design's is simulated with
        that formulation's rows; its checks then do not speak for the design's certificate.
    """

    name: str
    index: int
    duration: float
    plant: str
    reference: Reference
    s0: tuple[float, float] = (0.0, 0.0)
    s_hat0: tuple[float, float, float] | str = (0.0, 0.0, 0.0)
    v0: tuple[float, float] | None = None
    controllers: tuple[str, ...] = ("rh-eso-mpc",)
    adrc: AdrcGains | None = None
    pd: PdGains | None = None
    d: Expression | None = None
    f: Expression | None = None
    substeps: int = 4
    description: str = ""
    formulation: str | None = None
    initial_state: str | None = None

    @property
    def key(self) -> str:
        return f"scenario.{self.index}"

    def to_dict(self) -> dict:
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
            "adrc": None if self.adrc is None else {"k": list(self.adrc.k),
                                                    "beta": list(self.adrc.beta)},
            "pd": None if self.pd is None else {"kp": self.pd.kp, "kd": self.pd.kd},
            "d": None if self.d is None else self.d.source,
            "f": None if self.f is None else self.f.source,
            "formulation": self.formulation,
            "initial_state": self.initial_state,
        }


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

    def sample(self, run_seed: int, scenario: Scenario) -> dict:
        """The perturbation of one run: ``{"s0", "s_hat0", "disturbance_scale"}``."""
        rng = np.random.default_rng(run_seed)
        out: dict[str, Any] = {"s0": scenario.s0, "s_hat0": scenario.s_hat0,
                               "disturbance_scale": 1.0}
        if self.initial_s is not None:
            out["s0"] = tuple(float(rng.uniform(lo, hi)) for lo, hi in self.initial_s)
        if self.initial_s_hat is not None:
            out["s_hat0"] = tuple(float(rng.uniform(lo, hi)) for lo, hi in self.initial_s_hat)
        if self.disturbance_scale is not None:
            lo, hi = self.disturbance_scale
            out["disturbance_scale"] = float(rng.uniform(lo, hi))
        return out

    def to_dict(self) -> dict:
        def rng(x):
            return None if x is None else [list(r) for r in x]
        return {"runs": self.runs, "seed": self.seed, "scenario": self.scenario,
                "initial_s": rng(self.initial_s), "initial_s_hat": rng(self.initial_s_hat),
                "disturbance_scale": None if self.disturbance_scale is None
                else list(self.disturbance_scale)}


# --------------------------------------------------------------------------------------------
# pydantic models (built lazily: pamcert.design.loader imports pydantic anyway)
# --------------------------------------------------------------------------------------------


_HZ_RE = re.compile(rf"^\s*({NUMBER_TEXT})\s*(Hz|hz|kHz|mHz)?\s*$")


def parse_frequency(value: Any) -> float:
    """A frequency in Hz: a bare number (Hz), ``"0.06 Hz"``, or ``"0.377 rad/s"`` (÷ 2π).

    Examples
    --------
    >>> parse_frequency("0.06 Hz"), parse_frequency(0.5)
    (0.06, 0.5)
    >>> round(parse_frequency("360 deg/s"), 12)
    1.0
    """
    if isinstance(value, bool):
        raise QuantityError(f"expected a frequency such as \"0.06 Hz\", got {value}")
    if isinstance(value, int | float):
        x = float(value)
    elif isinstance(value, str):
        m = _HZ_RE.match(value)
        if m:
            x = float(m.group(1)) * {"kHz": 1e3, "mHz": 1e-3}.get(m.group(2) or "", 1.0)
        else:
            try:
                x = to_si(value, "angular_rate") / (2 * math.pi)
            except QuantityError:
                raise QuantityError(
                    f"expected a frequency such as \"0.06 Hz\" (or an angular frequency such "
                    f"as \"0.377 rad/s\"), got {describe_value(value)}") from None
    else:
        raise QuantityError(f"expected a frequency such as \"0.06 Hz\", got "
                            f"{describe_value(value)}")
    if not math.isfinite(x) or x < 0:
        raise QuantityError(f"frequency must be finite and >= 0, got {describe_value(value)}")
    return x


def _models():
    """Build (and cache) the pydantic models of a scenario and of the Monte Carlo table."""
    global _MODELS
    if _MODELS is not None:
        return _MODELS
    from typing import Annotated

    from pydantic import Field, PlainValidator, WithJsonSchema

    from pamcert.design.loader import (
        Expect,
        StrictModel,
        choice_type,
        invalid_value,
        number_list_type,
        positive_int_type,
        quantity_list,
        quantity_list_type,
        quantity_type,
        text_type,
    )

    AngleAny = quantity_type("angle", positive=False)
    DurationT = quantity_type("time", maximum=MAX_DURATION, maximum_text="3600 s")

    def freq(value: Any) -> float:
        try:
            return parse_frequency(value)
        except QuantityError as exc:
            raise invalid_value(exc.message) from None

    Frequency = Annotated[float, PlainValidator(freq),
                          WithJsonSchema({"anyOf": [{"type": "number", "minimum": 0},
                                                    {"type": "string"}]})]

    def expression(value: Any) -> Any:
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise invalid_value(f"expected an expression such as \"2*sin(t/20)\" (a string) or "
                                f"a number, got {describe_value(value)}")
        return value  # vetted later by pamcert.design.expr, with the scenario's name

    ExprText = Annotated[Any, PlainValidator(expression),
                         WithJsonSchema({"anyOf": [{"type": "string",
                                                    "maxLength": MAX_EXPRESSION_LENGTH},
                                                   {"type": "number"}]})]

    def nonneg_number(value: Any) -> float:
        x = finite_number(value)
        if x is None or x < 0:
            raise invalid_value(f"expected a finite plain number >= 0, got "
                                f"{describe_value(value)}")
        return x

    Gain = Annotated[float, PlainValidator(nonneg_number),
                     WithJsonSchema({"type": "number", "minimum": 0})]

    def seed_value(value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < 0 \
                or value >= 2**63:
            raise invalid_value(f"expected an integer seed >= 0, got {describe_value(value)}")
        return int(value)

    Seed = Annotated[int, PlainValidator(seed_value),
                     WithJsonSchema({"type": "integer", "minimum": 0})]

    class ReferenceModel(StrictModel):
        """reference = { kind = "step", value } or { kind = "sine", amplitude, frequency, … }."""

        kind: choice_type(("step", "sine")) = Field(description='"step" or "sine"')
        value: AngleAny = Field(default=None, description="step value: an angle")
        amplitude: AngleAny = Field(default=None, description="sine amplitude: an angle")
        frequency: Frequency = Field(default=None, description="sine frequency [Hz]")
        phase: AngleAny = Field(default=0.0, description="sine phase: an angle")
        offset: AngleAny = Field(default=0.0, description="sine offset: an angle")

        @model_validator(mode="after")
        def _kind_keys(self):
            if self.kind == "step":
                if self.value is None:
                    raise invalid_value("a step reference needs value (an angle such as "
                                        "\"10 deg\")")
                extra = [k for k in ("amplitude", "frequency") if getattr(self, k) is not None]
                if extra:
                    verb = "belongs" if len(extra) == 1 else "belong"
                    raise invalid_value(f"{' and '.join(extra)} {verb} to a sine reference, not "
                                        f"to kind = \"step\"")
            else:
                missing = [k for k in ("amplitude", "frequency") if getattr(self, k) is None]
                if missing:
                    raise invalid_value(f"a sine reference needs {' and '.join(missing)}")
                if self.value is not None:
                    raise invalid_value("value belongs to a step reference; a sine reference "
                                        "has amplitude, frequency, phase, offset")
            return self

    kinds3 = ("angle", "angular_rate", "angular_acceleration")

    def observer_start(value: Any) -> Any:
        if value == "plant":
            return "plant"
        want = ('a list [angle, angular rate, angular acceleration] such as ["0 deg", '
                '"0 deg/s", "0 rad/s^2"], or "plant" (start on the plant: eps(0) = 0)')
        return quantity_list(value, kinds3, want, positive=False)

    ObserverStart = Annotated[Any, PlainValidator(observer_start),
                              WithJsonSchema({"anyOf": [{"type": "array", "minItems": 3,
                                                         "maxItems": 3},
                                                        {"const": "plant"}]})]

    class InitialModel(StrictModel):
        """initial = { s = [θ, θ'], s_hat = [ŝ1, ŝ2, ŝ3], v = [v1, v2] }."""

        s: quantity_list_type(("angle", "angular_rate"), ["0 deg", "0 deg/s"],
                              positive=False) = Field(default=(0.0, 0.0))
        s_hat: ObserverStart = Field(default=(0.0, 0.0, 0.0))
        v: quantity_list_type(("angle", "angular_rate"), ["0 deg", "0 deg/s"],
                              positive=False) = Field(default=None)

    class AdrcModel(StrictModel):
        """adrc = { k = [k1, k2], beta = [β1, β2, β3] } (defaults: the design's gains)."""

        k: number_list_type(2, [70, 10]) = Field(default=None)
        beta: number_list_type(3, [150, 550, 100]) = Field(default=None)

    class PdModel(StrictModel):
        """pd = { kp, kd }."""

        kp: Gain
        kd: Gain

    class ScenarioModel(StrictModel):
        """One [[scenario]] table."""

        name: text_type(max_length=64, nonempty=True)
        description: text_type() = ""
        duration: DurationT
        plant: choice_type(PLANTS) = "model1"
        substeps: positive_int_type(4, maximum=1000) = 4
        reference: ReferenceModel
        initial: InitialModel = Field(default_factory=InitialModel)
        controllers: Annotated[
            list[choice_type(CONTROLLERS)],
            Expect('an array of controllers such as ["rh-eso-mpc", "adrc", "pd"]'),
        ] = Field(default=["rh-eso-mpc"])
        adrc: AdrcModel | None = None
        pd: PdModel | None = None
        d: ExprText = None
        f: ExprText = None
        formulation: choice_type(("sound", "paper")) = None
        initial_state: choice_type(("reconstructed", "oracle")) = None

    class MonteCarloModel(StrictModel):
        """The [monte_carlo] table."""

        runs: positive_int_type(20, maximum=MAX_RUNS)
        seed: Seed = 0
        scenario: text_type(max_length=64, nonempty=True) = None
        initial_s: Annotated[list[list[Any]] | None, Expect(
            'ranges [[θ_lo, θ_hi], [ω_lo, ω_hi]] such as [["-1 deg", "1 deg"], [0, 0]]')] = None
        initial_s_hat: Annotated[list[list[Any]] | None, Expect(
            "ranges [[lo, hi], [lo, hi], [lo, hi]] for ŝ1, ŝ2, ŝ3")] = None
        disturbance_scale: Annotated[list[Any] | None, Expect(
            "a range [lo, hi] such as [0.5, 1.5]")] = None

    _MODELS = (ScenarioModel, MonteCarloModel)
    return _MODELS


_MODELS = None


def scenario_json_schemas() -> tuple[dict, dict, dict]:
    """JSON Schemas of one ``[[scenario]]`` table and of ``[monte_carlo]``, and their $defs.

    The references point at ``#/$defs/…`` of the document the schemas are embedded in
    (:func:`pamcert.design.loader.design_json_schema`).
    """
    scenario_model, monte_carlo_model = _models()
    ref = "#/$defs/{model}"
    scenario = scenario_model.model_json_schema(by_alias=True, ref_template=ref)
    monte_carlo = monte_carlo_model.model_json_schema(by_alias=True, ref_template=ref)
    defs = {**scenario.pop("$defs", {}), **monte_carlo.pop("$defs", {})}
    return scenario, monte_carlo, defs


def parse_scenarios(raw: list[dict], *, path: str, key_lines: dict) -> tuple[Scenario, ...]:
    """Validate the ``[[scenario]]`` tables; return :class:`Scenario` objects.

    Raises
    ------
    DesignFileError
        Every problem of every scenario in one error (key of the first), each naming the
        scenario, e.g. ``scenario.1.d: scenario "sec4-2": unknown name 'x' …``.
    """
    from pamcert.design.loader import error_problems, problems_to_error

    ScenarioModel, _ = _models()
    problems: list[tuple[str, str]] = []
    out: list[Scenario] = []
    seen: dict[str, int] = {}
    if not isinstance(raw, list):
        raise DesignFileError("[[scenario]] must be an array of tables", path=path,
                              key="scenario")
    if len(raw) > MAX_SCENARIOS:
        raise DesignFileError(f"{len(raw)} scenarios; at most {MAX_SCENARIOS} are accepted",
                              path=path, key="scenario", line=key_lines.get("scenario"))
    for i, table in enumerate(raw):
        key = f"scenario.{i}"
        label = table.get("name") if isinstance(table, dict) else None
        label = f"scenario {describe_value(label, 40)}" if isinstance(label, str) \
            else f"scenario {i}"
        if not isinstance(table, dict):
            problems.append((key, f"{label}: expected a table"))
            continue
        try:
            m = ScenarioModel.model_validate(table)
        except ValidationError as exc:
            for k, msg in error_problems(exc, key_prefix=key, model=ScenarioModel):
                problems.append((k, f"{label}: {msg}"))
            continue
        local: list[tuple[str, str]] = []
        if not NAME_RE.match(m.name):
            local.append((f"{key}.name", f"{label}: a scenario name is 1-64 letters, digits, "
                                         f"'-', '_' or '.', starting with a letter or digit "
                                         f"(it is used in check ids and file names)"))
        elif m.name in seen:
            local.append((f"{key}.name", f"{label}: duplicate scenario name (also "
                                         f"scenario.{seen[m.name]})"))
        else:
            seen[m.name] = i
        ctrls = tuple(m.controllers)
        if not ctrls:
            local.append((f"{key}.controllers", f"{label}: controllers is empty (choose from "
                                                f"{', '.join(CONTROLLERS)})"))
        if len(set(ctrls)) != len(ctrls):
            local.append((f"{key}.controllers", f"{label}: a controller is listed twice"))
        if "pd" in ctrls and m.pd is None:
            local.append((f"{key}.pd", f"{label}: controllers include \"pd\": give "
                                       f"pd = {{ kp = ..., kd = ... }}"))
        exprs: dict[str, Expression | None] = {}
        for name in ("d", "f"):
            text = getattr(m, name)
            if text is None:
                exprs[name] = None
                continue
            if m.plant == "model1":
                local.append((f"{key}.{name}", f"{label}: {name} is a disturbance term of eq. "
                                               f"(37); set plant = \"model37\" (or \"design\")"))
                continue
            try:
                exprs[name] = parse_expression(text, path=path, key=f"{key}.{name}")
            except DesignFileError as exc:
                local.append((f"{key}.{name}", f"{label}: {exc.message}"))
        problems += local
        if local:
            continue
        ref = m.reference
        reference = Reference(kind=ref.kind, value=ref.value or 0.0,
                              amplitude=ref.amplitude or 0.0, frequency=ref.frequency or 0.0,
                              phase=ref.phase, offset=ref.offset)
        adrc = None
        if m.adrc is not None and (m.adrc.k is not None or m.adrc.beta is not None):
            adrc = AdrcGains(k=m.adrc.k, beta=m.adrc.beta)  # None entries: design's gains
        out.append(Scenario(
            name=m.name, index=i, description=m.description, duration=m.duration,
            plant=m.plant, substeps=m.substeps, reference=reference,
            s0=tuple(m.initial.s),
            s_hat0=m.initial.s_hat if isinstance(m.initial.s_hat, str)
            else tuple(m.initial.s_hat),
            v0=None if m.initial.v is None else tuple(m.initial.v),
            controllers=ctrls, adrc=adrc,
            pd=None if m.pd is None else PdGains(kp=m.pd.kp, kd=m.pd.kd),
            d=exprs.get("d"), f=exprs.get("f"), formulation=m.formulation,
            initial_state=m.initial_state,
        ))
    if problems:
        raise problems_to_error(problems, path=path, key_lines=key_lines)
    return tuple(out)


def _range(pair: Any, kind: str, key: str, problems: list[tuple[str, str]]
           ) -> tuple[float, float] | None:
    """One uniform range [lo, hi] of ``kind`` in SI, or None (with the problem recorded)."""
    if not isinstance(pair, list) or len(pair) != 2:
        problems.append((key, f"expected a range [lo, hi], got {describe_value(pair)}"))
        return None
    try:
        lo, hi = (to_si(x, kind) for x in pair)
    except QuantityError as exc:
        problems.append((key, exc.message))
        return None
    if lo > hi:
        problems.append((key, f"range [lo, hi] needs lo <= hi, got {describe_value(pair)}"))
        return None
    return lo, hi


def _ranges(value: Any, kinds: tuple[str, ...], key: str, problems: list[tuple[str, str]]
            ) -> tuple[tuple[float, float], ...] | None:
    """One range per state (``kinds``), or None if absent or wrong (problems recorded)."""
    if value is None:
        return None
    n = len(kinds)
    if not isinstance(value, list) or len(value) != n:
        problems.append((key, f"expected {n} ranges [[lo, hi], ...], one per state, got "
                              f"{describe_value(value)}"))
        return None
    out = [_range(pair, kind, f"{key}.{j}", problems)
           for j, (pair, kind) in enumerate(zip(value, kinds, strict=True))]
    return None if None in out else tuple(out)  # type: ignore[arg-type]


def parse_monte_carlo(raw: dict, scenarios: tuple, *, path: str, key_lines: dict
                      ) -> MonteCarlo:
    """Validate the ``[monte_carlo]`` table against the validated scenarios."""
    from pamcert.design.loader import error_problems, problems_to_error

    _, MonteCarloModel = _models()
    try:
        m = MonteCarloModel.model_validate(raw)
    except ValidationError as exc:
        raise problems_to_error(error_problems(exc, key_prefix="monte_carlo",
                                               model=MonteCarloModel),
                                path=path, key_lines=key_lines) from None
    problems: list[tuple[str, str]] = []
    names = [getattr(s, "name", None) for s in scenarios]
    target = m.scenario
    scen = None
    if target is None:
        if len(names) == 1:
            target = names[0]
        else:
            problems.append(("monte_carlo.scenario",
                             "name the scenario to perturb (scenario = \"...\"): the design "
                             f"has {len(names)} scenarios"))
    elif target not in names:
        problems.append(("monte_carlo.scenario",
                         f"no scenario named {target!r} (scenarios: "
                         f"{', '.join(str(n) for n in names) or 'none'})"))
    if target in names:
        scen = scenarios[names.index(target)]
        if isinstance(scen, Scenario) and "rh-eso-mpc" not in scen.controllers:
            problems.append(("monte_carlo.scenario",
                             f"scenario {target!r} has no \"rh-eso-mpc\" controller: Monte "
                             f"Carlo perturbs the certified controller"))
    s_rng = _ranges(m.initial_s, ("angle", "angular_rate"), "monte_carlo.initial_s", problems)
    sh_rng = _ranges(m.initial_s_hat, ("angle", "angular_rate", "angular_acceleration"),
                     "monte_carlo.initial_s_hat", problems)
    scale = None
    if m.disturbance_scale is not None:
        scale = _range(m.disturbance_scale, "dimensionless", "monte_carlo.disturbance_scale",
                       problems)
        if scale is not None:
            if scale[0] < 0:
                problems.append(("monte_carlo.disturbance_scale",
                                 f"scales must be >= 0, got "
                                 f"{describe_value(m.disturbance_scale)}"))
            if isinstance(scen, Scenario) and scen.d is None and scen.f is None:
                problems.append(("monte_carlo.disturbance_scale",
                                 f"scenario {target!r} has no d or f to scale"))
    if problems:
        raise problems_to_error(problems, path=path, key_lines=key_lines)
    return MonteCarlo(runs=m.runs, seed=m.seed, scenario=target, initial_s=s_rng,
                      initial_s_hat=sh_rng, disturbance_scale=scale)


