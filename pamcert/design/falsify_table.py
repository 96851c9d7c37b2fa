"""The ``[falsify]`` table: the search space of ``pamcert falsify`` besides the envelope.

``pamcert falsify`` searches what the certificate claims to cover: references whose TD output
stays inside ``constraints.ref_max``, initial states inside the MPC's feasible set, true
plant parameters inside ``[plant.range]``. This table says how (all keys optional)::

    [falsify]
    budget = 400                       # simulations of one search
    seed = 0
    duration = "10 s"                  # every searched scenario
    plants = ["model1", "model37"]     # default: model1, and model37 when d or f are known
    references = ["step", "steps", "sine"]
    steps = 3                          # levels of a searched steps reference
    frequency = ["0.01 Hz", "0.5 Hz"]  # range of a searched sine's frequency
    initial_s = [["-2 deg", "2 deg"], ["-2 deg/s", "2 deg/s"]]   # θ(0), θ'(0)
    disturbance_scale = [0.5, 1.5]     # multiplies model 37's d and f
    d = "2*sin(t/20)"                  # model 37's terms (default: its first scenario's)
    f = "sin(theta/2)"

:func:`parse_falsify` validates it like the rest of the file: every problem in one
:class:`~pamcert.errors.DesignFileError` naming its key (``falsify.initial_s.0``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import ValidationError

from pamcert.design.expr import parse_expression
from pamcert.design.problems import Problem, error_problems, problems_to_error
from pamcert.design.scenario import _ranges, disturbance_scale_range
from pamcert.design.schema import FalsifyModel
from pamcert.design.types import Constraints, FalsifySettings, Scenario
from pamcert.design.units import QuantityError, describe_value, parse_frequency
from pamcert.errors import DesignFileError

__all__ = ["parse_falsify"]


def _falsify_terms(m: FalsifyModel, scenarios: Sequence[Scenario], path: str,
                   problems: list[Problem]) -> dict[str, Any]:
    """Model 37's d and f: parsed from the table, else the first model37 scenario's."""
    exprs: dict[str, Any] = {}
    for name in ("d", "f"):
        text = getattr(m, name)
        if text is None:
            donor = next((s for s in scenarios if s.plant == "model37"
                          and (s.d is not None or s.f is not None)), None)
            exprs[name] = None if donor is None else getattr(donor, name)
            continue
        try:
            exprs[name] = parse_expression(text, path=path, key=f"falsify.{name}")
        except DesignFileError as exc:
            problems.append((f"falsify.{name}", exc.message))
    return exprs


def _frequency_range(m: FalsifyModel, problems: list[Problem]) -> tuple[float, float]:
    """The sine-frequency range (lo, hi) as parsed; the default (0.01, 0.5) when not given."""
    freq = (0.01, 0.5)
    if m.frequency is not None:
        if not isinstance(m.frequency, list) or len(m.frequency) != 2:
            problems.append(("falsify.frequency", f"expected a range [lo, hi] such as "
                                                  f'["0.01 Hz", "0.5 Hz"], got '
                                                  f"{describe_value(m.frequency)}"))
        else:
            try:
                lo, hi = (parse_frequency(x) for x in m.frequency)
            except QuantityError as exc:
                problems.append(("falsify.frequency", exc.message))
            else:
                if not 0 < lo <= hi:
                    problems.append(("falsify.frequency", f"needs 0 < lo <= hi, got "
                                                          f"{describe_value(m.frequency)}"))
                freq = (lo, hi)
    return freq


def _disturbance_scale(m: FalsifyModel, has_terms: bool, problems: list[Problem]
                       ) -> tuple[float, float]:
    """The range of the factor on d and f; (1, 1) when not given."""
    if m.disturbance_scale is None:
        return (1.0, 1.0)
    got = disturbance_scale_range(
        m.disturbance_scale, "falsify.disturbance_scale", has_terms,
        "there is no d or f to scale: give falsify.d / falsify.f or a model37 scenario with "
        "them", problems)
    return (1.0, 1.0) if got is None else got


def parse_falsify(raw: dict[str, Any] | None, scenarios: Sequence[Scenario],
                  constraints: Constraints, *, path: str, key_lines: Mapping[str, int]
                  ) -> FalsifySettings:
    """Validate the ``[falsify]`` table (None: the defaults) against the rest of the design.

    Parameters
    ----------
    raw : dict or None
        The table as parsed by :mod:`tomllib`.
    scenarios : sequence of Scenario
        The design's scenarios: model 37's d and f default to its first model37 scenario's.
    constraints : Constraints
        The initial state must lie inside ``ref_max`` (the TD starts on it).
    path : str
        The design file, for messages.
    key_lines : mapping
        Key → line of the file.

    Returns
    -------
    FalsifySettings

    Raises
    ------
    DesignFileError
        Every problem of the table in one error, each at its key.
    """
    try:
        m = FalsifyModel.model_validate(raw or {})
    except ValidationError as exc:
        raise problems_to_error(error_problems(exc, key_prefix="falsify", model=FalsifyModel),
                                path=path, key_lines=key_lines) from None
    problems: list[Problem] = []
    exprs = _falsify_terms(m, scenarios, path, problems)
    has_terms = any(e is not None for e in exprs.values())
    plants = tuple(m.plants) if m.plants is not None else \
        (("model1", "model37") if has_terms else ("model1",))
    if not plants:
        problems.append(("falsify.plants", "plants is empty (choose from model1, model37, "
                                           "design)"))
    elif len(set(plants)) != len(plants):
        problems.append(("falsify.plants", "a plant is listed twice"))
    refs = tuple(m.references) if m.references is not None else ("step", "steps", "sine")
    if not refs:
        problems.append(("falsify.references", "references is empty (choose from step, "
                                               "steps, sine)"))
    elif len(set(refs)) != len(refs):
        problems.append(("falsify.references", "a reference kind is listed twice"))
    freq = _frequency_range(m, problems)
    s_rng = _ranges(m.initial_s, ("angle", "angular_rate"), "falsify.initial_s", problems)
    if s_rng is not None and constraints.ref_max is not None:
        for j, ((lo, hi), bound, what) in enumerate(zip(
                s_rng, constraints.ref_max, ("angle", "rate"), strict=True)):
            if max(abs(lo), abs(hi)) > float(bound):
                problems.append((f"falsify.initial_s.{j}",
                                 f"the initial {what} range {describe_value(m.initial_s[j])} "
                                 f"leaves the reference envelope constraints.ref_max "
                                 f"(±{float(bound):.4g} SI): the TD starts on the plant"))
    scale = _disturbance_scale(m, has_terms, problems)
    if has_terms and not any(p in ("model37", "design") for p in plants):
        problems.append(("falsify.plants", "d and f act on model37 (or design) only; "
                                           "add one of them to plants"))
    if problems:
        raise problems_to_error(problems, path=path, key_lines=key_lines)
    return FalsifySettings(
        budget=m.budget, seed=m.seed, duration=m.duration, plants=plants, references=refs,
        steps=m.steps, frequency=freq,
        initial_s=s_rng if s_rng is not None else ((0.0, 0.0), (0.0, 0.0)),
        disturbance_scale=scale, d=exprs.get("d"), f=exprs.get("f"))
