"""Simulation scenarios: validation of ``[[scenario]]`` and ``[monte_carlo]`` tables.

:func:`parse_scenarios` and :func:`parse_monte_carlo` are the steps of
:func:`pamcert.design.loader.load_design` that read these tables; they apply the same rules as
the rest of the design file (the models :class:`~pamcert.design.schema.ScenarioModel` and
:class:`~pamcert.design.schema.MonteCarloModel` reject unknown keys, quantities with units are
read by :mod:`pamcert.design.units`, every problem is reported in one
:class:`~pamcert.errors.DesignFileError` with its key, e.g. ``scenario.0.reference.value`` —
indexes are 0-based, as in the key-line map — and the scenario's name in the message). They
return the :class:`~pamcert.design.types.Scenario` and :class:`~pamcert.design.types.MonteCarlo`
dataclasses, re-exported here.

A scenario (all values SI after validation, angles in radians)::

    [[scenario]]
    name = "sec4-1-step"            # letters, digits, - _ . ; used in check ids and file names
    duration = "50 s"
    plant = "model1"                # "model1" (eq. 1), "model37" (eq. 37), "design" (eq. 3)
    substeps = 4                    # RK4 substeps per sampling period (continuous plants)
    reference = { kind = "step", value = "10 deg" }
    # reference = { kind = "sine", amplitude = "10 deg", frequency = "0.06 Hz",
    #               phase = "90 deg", offset = "0 deg" }
    # reference = { kind = "steps", times = ["0 s", "4 s"], values = ["5 deg", "-3 deg"] }
    #   (values[k] from times[k] on, 0 before times[0]; times increasing, before the end)
    initial = { s = ["0 deg", "0 deg/s"], s_hat = ["0 deg", "0 deg/s", "0 rad/s^2"] }
    controllers = ["rh-eso-mpc", "adrc", "pd"]
    adrc = { k = [70, 10], beta = [150, 550, 100] }   # optional, default: [gains]
    pd = { kp = 100, kd = 2 }                          # required with "pd"
    d = "2*sin(t/20)"               # model37 / design only: expressions in t, theta, omega
    f = "sin(theta/2)"
    formulation = "paper"           # optional: override [mpc].formulation for this scenario
    initial_state = "oracle"        # optional: override [mpc].initial_state
    true_plant = { m = "1.05 kg" }  # optional: the simulated plant's parameters that differ
                                    # from [plant], inside [plant.range] (the controller
                                    # keeps [plant])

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

import re
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import ValidationError

from pamcert.design.expr import Expression, parse_expression
from pamcert.design.problems import Problem, error_problems, problems_to_error
from pamcert.design.schema import MonteCarloModel, ScenarioModel
from pamcert.design.types import (
    CONTROLLERS,
    AdrcGains,
    MonteCarlo,
    PdGains,
    Reference,
    Scenario,
)
from pamcert.design.units import QuantityError, describe_value, to_si
from pamcert.errors import DesignFileError

__all__ = [
    "MAX_SCENARIOS",
    "NAME_RE",
    "MonteCarlo",
    "Scenario",
    "parse_monte_carlo",
    "parse_scenarios",
]

#: A scenario name: it is used in check ids and file names.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
#: Most ``[[scenario]]`` tables accepted.
MAX_SCENARIOS = 1000


def _check_name_and_controllers(m: Any, i: int, key: str, label: str, seen: dict[str, int],
                                local: list[Problem]) -> None:
    """Check the scenario's name (format, uniqueness via ``seen``) and controller list."""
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


def _disturbance_expressions(m: Any, key: str, label: str, path: str,
                             local: list[Problem]) -> dict[str, Expression | None]:
    """Parse a scenario's ``d`` and ``f`` expressions; append problems to ``local``."""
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
    return exprs


def _true_plant_values(m: Any, key: str, label: str,
                       plant_range: Mapping[str, tuple[float, float]] | None,
                       local: list[Problem]) -> list[tuple[str, float]]:
    """The scenario's ``true_plant`` entries inside ``[plant.range]``; problems to ``local``."""
    true_plant: list[tuple[str, float]] = []
    if m.true_plant is None:
        return true_plant
    for pname, value in m.true_plant.model_dump().items():
        if value is None:
            continue
        rng = (plant_range or {}).get(pname)
        if rng is None:
            local.append((f"{key}.true_plant.{pname}",
                          f"{label}: the true plant may differ from [plant] only "
                          f"inside a declared range: add [plant.range] {pname}"))
        elif not rng[0] <= value <= rng[1]:
            local.append((f"{key}.true_plant.{pname}",
                          f"{label}: {pname} = {value:.6g} (SI) is outside "
                          f"[plant.range] {pname} = [{rng[0]:.6g}, {rng[1]:.6g}]"))
        else:
            true_plant.append((pname, float(value)))
    return true_plant


def parse_scenarios(
    raw: list[dict[str, Any]], *, path: str, key_lines: Mapping[str, int],
    plant_range: Mapping[str, tuple[float, float]] | None = None,
) -> tuple[Scenario, ...]:
    """Validate the ``[[scenario]]`` tables; return :class:`Scenario` objects.

    Parameters
    ----------
    raw : list of dict
        The tables as parsed by :mod:`tomllib`, in file order.
    path : str
        The design file, for messages.
    key_lines : mapping
        Key → line of the file (:func:`pamcert.design.keylines.scan_key_lines`).
    plant_range : mapping, optional
        ``[plant.range]`` (SI): a scenario's ``true_plant`` must lie inside it.

    Returns
    -------
    tuple of Scenario
        SI units, angles in radians; ``index`` is the position in the file.

    Raises
    ------
    DesignFileError
        Every problem of every scenario in one error (key of the first), each naming the
        scenario, e.g. ``scenario.1.d: scenario "sec4-2": unknown name 'x' …``.
    """
    problems: list[Problem] = []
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
        local: list[Problem] = []
        _check_name_and_controllers(m, i, key, label, seen, local)
        ctrls = tuple(m.controllers)
        exprs = _disturbance_expressions(m, key, label, path, local)
        true_plant = _true_plant_values(m, key, label, plant_range, local)
        problems += local
        if local:
            continue
        ref = m.reference
        reference = Reference(kind=ref.kind, value=ref.value or 0.0,
                              amplitude=ref.amplitude or 0.0, frequency=ref.frequency or 0.0,
                              phase=ref.phase, offset=ref.offset,
                              times=tuple(ref.times or ()), values=tuple(ref.values or ()))
        if ref.kind == "steps" and ref.times[-1] >= m.duration:
            local.append((f"{key}.reference.times", f"{label}: the last step time "
                          f"{ref.times[-1]:g} s is not before the end of the run "
                          f"(duration = {m.duration:g} s)"))
            problems += local
            continue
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
            initial_state=m.initial_state, true_plant=tuple(true_plant),
        ))
    if problems:
        raise problems_to_error(problems, path=path, key_lines=key_lines)
    return tuple(out)


def _range(pair: Any, kind: str, key: str, problems: list[Problem]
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


def disturbance_scale_range(value: Any, key: str, has_terms: bool, no_terms: str,
                            problems: list[Problem]) -> tuple[float, float] | None:
    """A ``[lo, hi]`` range of the factor on d and f (``None`` when unreadable): both ends
    ``>= 0``, and something to scale (else ``no_terms`` is the problem at ``key``)."""
    scale = _range(value, "dimensionless", key, problems)
    if scale is not None:
        if scale[0] < 0:
            problems.append((key, f"scales must be >= 0, got {describe_value(value)}"))
        if not has_terms:
            problems.append((key, no_terms))
    return scale


def _ranges(value: Any, kinds: tuple[str, ...], key: str, problems: list[Problem]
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


def parse_monte_carlo(
    raw: dict[str, Any],
    scenarios: Sequence[Scenario],
    *,
    path: str,
    key_lines: Mapping[str, int],
) -> MonteCarlo:
    """Validate the ``[monte_carlo]`` table against the validated scenarios.

    Parameters
    ----------
    raw : dict
        The table as parsed by :mod:`tomllib`.
    scenarios : sequence of Scenario
        The design's scenarios (:func:`parse_scenarios`): the one perturbed must exist and
        simulate the certified controller.
    path : str
        The design file, for messages.
    key_lines : mapping
        Key → line of the file.

    Returns
    -------
    MonteCarlo
        Ranges in SI units.

    Raises
    ------
    DesignFileError
        Every problem of the table in one error.
    """
    try:
        m = MonteCarloModel.model_validate(raw)
    except ValidationError as exc:
        raise problems_to_error(error_problems(exc, key_prefix="monte_carlo",
                                               model=MonteCarloModel),
                                path=path, key_lines=key_lines) from None
    problems: list[Problem] = []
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
        no_terms = isinstance(scen, Scenario) and scen.d is None and scen.f is None
        scale = disturbance_scale_range(m.disturbance_scale, "monte_carlo.disturbance_scale",
                                        not no_terms, f"scenario {target!r} has no d or f to "
                                        f"scale", problems)
    if problems:
        raise problems_to_error(problems, path=path, key_lines=key_lines)
    return MonteCarlo(runs=m.runs, seed=m.seed, scenario=target, initial_s=s_rng,
                      initial_s_hat=sh_rng, disturbance_scale=scale)


