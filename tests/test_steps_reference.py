"""The ``steps`` reference kind of a [[scenario]]: validation, units, the signal, the schema."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.design.example import example_design_text
from pamcert.design.loader import parse_design_text
from pamcert.design.schema import design_json_schema
from pamcert.design.types import Reference
from pamcert.errors import DesignFileError

EXAMPLE_DESIGN = example_design_text().split("\n# Closed-loop scenarios")[0] + "\n"


def _scenario(reference: str, duration: str = '"10 s"') -> str:
    return (f'\n[[scenario]]\nname = "st"\nduration = {duration}\nplant = "model1"\n'
            f"reference = {reference}\n")


def _load(reference: str, duration: str = '"10 s"'):
    return parse_design_text(EXAMPLE_DESIGN + _scenario(reference, duration), path="d.toml")


def test_steps_read_in_si_units():
    d = _load('{ kind = "steps", times = ["0 s", "1500 ms", 4], '
              'values = ["5 deg", "-3 deg", 0.1] }')
    ref = d.scenarios[0].reference
    assert ref.kind == "steps"
    assert ref.times == (0.0, 1.5, 4.0)
    # degrees → radians by the definition 1 deg = π/180 rad; exact to rounding
    assert ref.values == pytest.approx((5 * math.pi / 180, -3 * math.pi / 180, 0.1),
                                       rel=1e-15)


def test_steps_signal_holds_each_value_from_its_time():
    ref = Reference("steps", times=(1.0, 2.0, 3.5), values=(0.1, -0.2, 0.05))
    # hand-written table of the staircase, including both sides of every switching time
    table = [(0.0, 0.0), (0.999, 0.0), (1.0, 0.1), (1.5, 0.1), (2.0, -0.2), (3.49, -0.2),
             (3.5, 0.05), (100.0, 0.05)]
    for t, want in table:
        assert ref(t) == want
    assert ref.peak == 0.2


@pytest.mark.parametrize(("reference", "key", "words"), [
    ('{ kind = "steps", times = ["0 s"] }', "scenario.0.reference", "needs values"),
    ('{ kind = "steps", values = ["1 deg"] }', "scenario.0.reference", "needs times"),
    ('{ kind = "steps", times = ["0 s", "1 s"], values = ["1 deg"] }',
     "scenario.0.reference.values", "as many values as times"),
    ('{ kind = "steps", times = ["2 s", "1 s"], values = ["1 deg", "2 deg"] }',
     "scenario.0.reference.times.1", "must increase"),
    ('{ kind = "steps", times = ["-1 s"], values = ["1 deg"] }',
     "scenario.0.reference.times.0", ">= 0"),
    ('{ kind = "steps", times = ["0 s"], values = ["1 m"] }',
     "scenario.0.reference.values.0", "angle"),
    ('{ kind = "steps", times = [], values = [] }', "scenario.0.reference.times",
     "expected a list"),
    ('{ kind = "steps", times = ["0 s"], values = ["1 deg"], value = "1 deg" }',
     "scenario.0.reference", "value belongs to a step reference, not to kind = \"steps\""),
    ('{ kind = "step", value = "1 deg", times = ["0 s"] }', "scenario.0.reference",
     "times belongs to a steps reference"),
    ('{ kind = "steps", times = ["0 s", "12 s"], values = ["1 deg", "2 deg"] }',
     "scenario.0.reference.times", "before the end of the run"),
])
def test_bad_steps_name_the_key(reference, key, words):
    with pytest.raises(DesignFileError) as err:
        _load(reference)
    assert err.value.key == key, err.value
    assert words in str(err.value)


def test_more_than_a_turn_warns():
    d = _load('{ kind = "steps", times = [0], values = [8] }')
    assert any("scenario.0.reference.values.0" in w for w in d.warnings)


def test_schema_describes_steps():
    ref = design_json_schema()["$defs"]["ReferenceModel"]
    assert "steps" in ref["properties"]["kind"]["enum"]
    assert ref["properties"]["times"]["type"] == "array"
    assert ref["properties"]["values"]["minItems"] == 1


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.001, 3.0), st.floats(-0.2, 0.2)), min_size=1,
                max_size=6), st.floats(0.0, 20.0))
def test_steps_value_is_the_last_switched_to(parts, t):
    times, acc = [], 0.0
    for dt, _ in parts:
        acc += dt
        times.append(acc)
    values = [v for _, v in parts]
    ref = Reference("steps", times=tuple(times), values=tuple(values))
    before = [v for ti, v in zip(times, values, strict=True) if ti <= t]
    assert ref(t) == (before[-1] if before else 0.0)
