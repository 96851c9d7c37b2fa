"""Validation of [[scenario]] and [monte_carlo] tables (pamcert.design.scenario) in design files."""

from __future__ import annotations

import math

import pytest
from conftest import DEG

from pamcert.design.example import example_design_text
from pamcert.design.loader import parse_design_text
from pamcert.design.scenario import (
    MonteCarlo,
    Scenario,
    parse_monte_carlo,
    parse_scenarios,
)
from pamcert.design.units import parse_frequency
from pamcert.errors import DesignFileError

# the certificate part of the packaged example (its own scenario and Monte Carlo table cut off,
# so that the tests can add theirs)
EXAMPLE_DESIGN = example_design_text().split("\n# Closed-loop scenarios")[0] + "\n"

SCENARIOS = '''
[[scenario]]
name = "step"
duration = "2 s"
plant = "model1"
reference = { kind = "step", value = "10 deg" }
controllers = ["rh-eso-mpc", "adrc"]

[[scenario]]
name = "sine"
duration = "3 s"
plant = "model37"
substeps = 8
reference = { kind = "sine", amplitude = "10 deg", frequency = "0.06 Hz", phase = "90 deg" }
initial = { s = ["1 deg", "2 deg/s"], s_hat = ["5 deg", 0, "1 rad/s^2"], v = ["0.5 deg", 0] }
controllers = ["rh-eso-mpc", "adrc", "pd"]
adrc = { k = [130, 10] }
pd = { kp = 100, kd = 2 }
d = "2*sin(t/20)"
f = "sin(theta/2)"

[monte_carlo]
runs = 4
seed = 7
scenario = "sine"
initial_s = [["-1 deg", "1 deg"], ["0 deg/s", "0 deg/s"]]
initial_s_hat = [["-2 deg", "2 deg"], [0, 0], [0, 0]]
disturbance_scale = [0.5, 1.5]
'''


def _load(extra: str):
    return parse_design_text(EXAMPLE_DESIGN + extra, path="d.toml")


def test_design_file_hook_builds_scenarios_in_si():
    d = _load(SCENARIOS)
    a, b = d.scenarios
    assert isinstance(a, Scenario) and isinstance(b, Scenario)
    assert (a.name, a.index, a.plant, a.controllers) == ("step", 0, "model1",
                                                          ("rh-eso-mpc", "adrc"))
    assert a.reference.kind == "step"
    assert a.reference(0.0) == pytest.approx(10 * DEG, rel=1e-15)
    assert a.d is None and a.f is None and a.pd is None and a.adrc is None
    assert b.duration == 3.0 and b.substeps == 8
    # 10 sin(0.06·2πt + π/2) deg
    for t in (0.0, 1.3, 7.0):
        assert b.reference(t) == pytest.approx(
            10 * DEG * math.sin(0.06 * 2 * math.pi * t + math.pi / 2), rel=1e-13, abs=1e-16)
    assert b.s0 == pytest.approx((1 * DEG, 2 * DEG))
    assert b.s_hat0 == pytest.approx((5 * DEG, 0.0, 1.0))
    assert b.v0 == pytest.approx((0.5 * DEG, 0.0))
    assert b.adrc.k == (130.0, 10.0) and b.adrc.beta is None
    assert (b.pd.kp, b.pd.kd) == (100.0, 2.0)
    assert b.d(t=10.0) == pytest.approx(2 * math.sin(0.5))
    assert b.f(theta=0.2) == pytest.approx(math.sin(0.1))
    mc = d.monte_carlo
    assert isinstance(mc, MonteCarlo)
    assert (mc.runs, mc.seed, mc.scenario) == (4, 7, "sine")
    assert mc.initial_s[0] == pytest.approx((-DEG, DEG))
    assert mc.disturbance_scale == (0.5, 1.5)


def test_monte_carlo_samples_are_deterministic_and_in_range():
    d = _load(SCENARIOS)
    mc, sc = d.monte_carlo, d.scenarios[1]
    seeds = mc.run_seeds()
    assert seeds == mc.run_seeds() and len(set(seeds)) == 4
    for s in seeds:
        p, q = mc.sample(s, sc), mc.sample(s, sc)
        assert p == q
        assert -DEG <= p["s0"][0] <= DEG and p["s0"][1] == 0.0
        assert -2 * DEG <= p["s_hat0"][0] <= 2 * DEG
        assert 0.5 <= p["disturbance_scale"] <= 1.5
    assert mc.sample(seeds[0], sc) != mc.sample(seeds[1], sc)


@pytest.mark.parametrize(
    ("table", "key", "text"),
    [
        ('name = "a"\nduration = "2 s"\nreference = { kind = "step" }\n',
         "scenario.0.reference", "needs value"),
        ('name = "a"\nduration = "2 deg"\nreference = { kind = "step", value = 1 }\n',
         "scenario.0.duration", "expected a time"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "step", value = "1 deg/s" }\n',
         "scenario.0.reference.value", "expected an angle"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "sine", amplitude = 1 }\n',
         "scenario.0.reference", "needs frequency"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "sine", amplitude = 1, '
         'frequency = "3 m" }\n', "scenario.0.reference.frequency", "frequency"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "step", value = 1 }\n'
         'd = "sin(t)"\n', "scenario.0.d", "model37"),
        ('name = "a"\nduration = "2 s"\nplant = "model37"\nreference = { kind = "step", '
         'value = 1 }\nd = "__import__(\'os\')"\n', "scenario.0.d", "'__import__'"),
        ('name = "a"\nduration = "2 s"\nplant = "model37"\nreference = { kind = "step", '
         'value = 1 }\nf = "theta.real"\n', "scenario.0.f", "attribute access"),
        ('name = "a"\nduration = "2 s"\nplant = "model37"\nreference = { kind = "step", '
         'value = 1 }\nf = "x*theta"\n', "scenario.0.f", "unknown name 'x'"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "step", value = 1 }\n'
         'controllers = ["pd"]\n', "scenario.0.pd", "kp"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "step", value = 1 }\n'
         'controllers = ["mpc"]\n', "scenario.0.controllers.0", "rh-eso-mpc"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "step", value = 1 }\n'
         'plant = "model2"\n', "scenario.0.plant", "model37"),
        ('name = "a"\nduration = "2 s"\nreference = { kind = "step", value = 1 }\n'
         'colour = "red"\n', "scenario.0.colour", "unknown key"),
        ('name = "a/b"\nduration = "2 s"\nreference = { kind = "step", value = 1 }\n',
         "scenario.0.name", "letters"),
        ('name = "a"\nduration = "2 h"\nreference = { kind = "step", value = 1 }\n',
         "scenario.0.duration", "at most"),
    ],
)
def test_bad_scenarios_are_design_file_errors_with_the_key(table, key, text):
    with pytest.raises(DesignFileError) as exc:
        _load("\n[[scenario]]\n" + table)
    assert exc.value.key == key
    assert text in str(exc.value)
    assert 'scenario "a' in str(exc.value)  # the message names the scenario
    assert exc.value.line is not None


def test_duplicate_names_and_monte_carlo_errors():
    two = ('\n[[scenario]]\nname = "a"\nduration = "1 s"\nreference = { kind = "step", '
           'value = 1 }\n') * 2
    with pytest.raises(DesignFileError, match="duplicate") as exc:
        _load(two)
    assert exc.value.key == "scenario.1.name"
    one = two[: len(two) // 2]
    with pytest.raises(DesignFileError, match="no scenario named") as exc:
        _load(one + '\n[monte_carlo]\nruns = 2\nscenario = "b"\n')
    assert exc.value.key == "monte_carlo.scenario"
    with pytest.raises(DesignFileError, match="no d or f"):
        _load(one + '\n[monte_carlo]\nruns = 2\ndisturbance_scale = [0.5, 1]\n')
    with pytest.raises(DesignFileError, match="lo <= hi") as exc:
        _load(one + '\n[monte_carlo]\nruns = 2\ninitial_s = [[1, 0], [0, 0]]\n')
    assert exc.value.key == "monte_carlo.initial_s.0"
    with pytest.raises(DesignFileError, match="expected an angular rate"):
        _load(one + '\n[monte_carlo]\nruns = 2\ninitial_s = [[0, 1], ["0 deg", "1 deg"]]\n')
    with pytest.raises(DesignFileError, match="seed"):
        _load(one + '\n[monte_carlo]\nruns = 2\nseed = -1\n')
    with pytest.raises(DesignFileError) as exc:
        _load(one + '\n[monte_carlo]\nruns = 0\n')
    assert exc.value.key == "monte_carlo.runs"
    mc = _load(one + '\n[monte_carlo]\nruns = 2\n').monte_carlo
    assert mc.scenario == "a" and mc.initial_s is None


def test_direct_hooks_without_a_file():
    sc = parse_scenarios([{"name": "x", "duration": 1.5, "reference": {"kind": "step",
                                                                         "value": 0.1}}],
                         path="p", key_lines={})
    assert sc[0].duration == 1.5 and sc[0].controllers == ("rh-eso-mpc",)
    assert sc[0].s0 == (0.0, 0.0) and sc[0].v0 is None
    mc = parse_monte_carlo({"runs": 3}, sc, path="p", key_lines={})
    assert mc.runs == 3 and mc.seed == 0


def test_frequency_forms():
    assert parse_frequency(0.06) == 0.06
    assert parse_frequency("0.06 Hz") == 0.06
    assert parse_frequency("2 mHz") == pytest.approx(0.002)
    assert parse_frequency("0.06 rad/s") == pytest.approx(0.06 / (2 * math.pi))
    from pamcert.design.units import QuantityError

    for bad in ("-1 Hz", "1 m", True, "fast"):
        with pytest.raises(QuantityError):
            parse_frequency(bad)


def test_observer_started_on_the_plant_and_per_scenario_overrides():
    d = _load('\n[[scenario]]\nname = "a"\nduration = "1 s"\nreference = { kind = "step", '
              'value = 1 }\ninitial = { s = ["1 deg", 0], s_hat = "plant" }\n'
              'formulation = "paper"\ninitial_state = "oracle"\n')
    sc = d.scenarios[0]
    assert sc.s_hat0 == "plant" and sc.s0 == pytest.approx((DEG, 0.0))
    assert (sc.formulation, sc.initial_state) == ("paper", "oracle")
    assert sc.to_dict()["initial_s_hat"] == "plant"
    for bad, key in (('s_hat = "observer"', "scenario.0.initial.s_hat"),
                     ('s_hat = [0, 0, "1 deg"]', "scenario.0.initial.s_hat.2")):
        with pytest.raises(DesignFileError) as exc:
            _load('\n[[scenario]]\nname = "a"\nduration = "1 s"\nreference = { kind = "step", '
                  f'value = 1 }}\ninitial = {{ {bad} }}\n')
        assert exc.value.key == key
    with pytest.raises(DesignFileError) as exc:
        _load('\n[[scenario]]\nname = "a"\nduration = "1 s"\nreference = { kind = "step", '
              'value = 1 }\nformulation = "printed"\n')
    assert exc.value.key == "scenario.0.formulation"


_STEP = '\n[[scenario]]\nname = "a"\nduration = "1 s"\nreference = { kind = "step", value = 1 }\n'


def test_a_plain_array_is_not_called_an_array_of_tables():
    # the message used to read 'expected an array of tables [[scenario.0.controllers]]'
    for extra, key, want in (
            ('controllers = "pd"\n', "scenario.0.controllers",
             'expected an array of controllers such as ["rh-eso-mpc", "adrc", "pd"], got "pd"'),
            ('[monte_carlo]\nruns = 2\ninitial_s = 5\n', "monte_carlo.initial_s",
             'expected ranges [[θ_lo, θ_hi], [ω_lo, ω_hi]] such as [["-1 deg", "1 deg"], '
             '[0, 0]], got 5'),
            ('[monte_carlo]\nruns = 2\ndisturbance_scale = 1\n', "monte_carlo.disturbance_scale",
             "expected a range [lo, hi] such as [0.5, 1.5], got 1")):
        with pytest.raises(DesignFileError) as exc:
            _load(_STEP + extra)
        assert exc.value.key == key
        assert exc.value.message.endswith(want)
    with pytest.raises(DesignFileError, match=r"expected an array of tables \[\[scenario\]\]"):
        parse_design_text(EXAMPLE_DESIGN.replace("[design]\n", "scenario = 3\n[design]\n", 1))


def test_reference_rules_read_as_plain_messages():
    with pytest.raises(DesignFileError) as exc:
        _load(_STEP.replace("value = 1 }", "value = 1, amplitude = 2 }"))
    assert exc.value.key == "scenario.0.reference"
    assert exc.value.message == ('scenario "a": amplitude belongs to a sine reference, not to '
                                 'kind = "step"')


def test_monte_carlo_scale_range_is_reported_at_its_own_key():
    with pytest.raises(DesignFileError) as exc:
        _load(_STEP + '[monte_carlo]\nruns = 2\ndisturbance_scale = [1]\n')
    assert exc.value.key == "monte_carlo.disturbance_scale"
    assert "expected a range [lo, hi], got [1]" in exc.value.message


def test_values_in_messages_are_quoted_like_toml_and_shortened():
    with pytest.raises(DesignFileError) as exc:
        _load(_STEP.replace("value = 1 }", "value = 1 }\ncontrollers = [\"pd\"]\n"
                            "pd = { kp = \"x\", kd = 1 }"))
    assert exc.value.message.endswith('got "x"')
    with pytest.raises(DesignFileError) as exc:
        _load(_STEP + '[monte_carlo]\nruns = 2\ninitial_s = [' + "[0, 1], " * 500 + "[0, 1]]\n")
    assert len(exc.value.message) < 200
    # a long name is shortened in each message (it used to be repeated whole, 11 MB here)
    with pytest.raises(DesignFileError) as exc:
        _load(_STEP.replace('"a"', '"' + "x" * 900_000 + '"') + "".join(
            f"k{i} = 1\n" for i in range(10)))
    assert len(exc.value.message) < 3000 and 'scenario "xxxxxxxx' in exc.value.message


def test_more_than_max_scenarios_is_one_error():
    from pamcert.design.scenario import MAX_SCENARIOS

    tables = [_STEP.replace('"a"', f'"s{i}"') for i in range(MAX_SCENARIOS + 1)]
    with pytest.raises(DesignFileError, match=f"at most {MAX_SCENARIOS}") as exc:
        _load("".join(tables))
    assert exc.value.key == "scenario" and exc.value.line is not None
    assert len(_load("".join(tables[:MAX_SCENARIOS])).scenarios) == MAX_SCENARIOS


def test_bare_scenario_angles_beyond_a_full_turn_warn():
    d = _load('\n[[scenario]]\nname = "a"\nduration = "1 s"\nreference = { kind = "sine", '
              'amplitude = 10, frequency = 0.06, offset = "-400 deg" }\n'
              'initial = { s = [-7, 0] }\n')
    assert d.warnings == (
        'scenario.0.reference.amplitude = 10 is read as 10 rad (SI), more than a full turn; '
        'did you mean "10 deg"?',
        'scenario.0.reference.offset = "-400 deg" is -6.981 rad, more than a full turn (2π rad)',
        'scenario.0.initial.s.0 = -7 is read as -7 rad (SI), more than a full turn; '
        'did you mean "-7 deg"?',
    )
    assert _load(SCENARIOS).warnings == ()
