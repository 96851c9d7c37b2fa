"""Tests of the design-file stage: units, loading, validation, key lines, schema, fuzz.

Reference values are hand conversions (15 deg = 15·π/180 rad, 1 kPa = 1000 Pa, ...) and the
paper's Tables 1-3 (Xu et al. 2025); no value is taken from the code under test.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

import pamcert.design.loader as designfile
from pamcert.design.example import example_design_text
from pamcert.design.fields import StrictModel, quantity_type
from pamcert.design.keylines import flatten_values, scan_key_lines
from pamcert.design.loader import MAX_FILE_BYTES, load_design, parse_design_text
from pamcert.design.problems import MAX_PROBLEMS_LISTED, validation_error_to_design_error
from pamcert.design.schema import design_json_schema
from pamcert.design.types import Design
from pamcert.design.units import KINDS, QuantityError, parse_quantity, to_si
from pamcert.errors import DesignFileError

EXAMPLE_DESIGN = example_design_text()
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
DEG = math.pi / 180.0

# A minimal valid design with bare SI numbers (no units), used as a base for the bad inputs.
# Line numbers matter in some tests: keep the layout.
MINIMAL = """\
schema = 1
[design]
name = "minimal"
[plant]
R = 0.1
l = 0.3
L0 = 0.3
b = 0.3
p0 = 1000
m = 1
k0 = 100
N = 8
[sampling]
T = 0.01
[constraints]
s1_max = 0.25
s2_max = 0.5
u_max = 1000
r_max = [0.3, 0.8]
eps_max = [0.01, 0.1, 1.0]
[gains]
k = [70, 10]
beta = [150, 550, 100]
[td]
r = 1.5
[mpc]
horizon = 5
Q = 1
R = 0.5
"""


def replace_line(text: str, old: str, new: str) -> str:
    """Replace the line that starts with ``old`` (exactly one) by ``new``."""
    lines = text.split("\n")
    hits = [i for i, s in enumerate(lines) if s.startswith(old)]
    assert len(hits) == 1, (old, hits)
    lines[hits[0]] = new
    return "\n".join(lines)


def line_no(text: str, start: str) -> int:
    """1-based line of the line starting with ``start``."""
    for i, s in enumerate(text.split("\n"), start=1):
        if s.startswith(start):
            return i
    raise AssertionError(start)


def load_text(tmp_path: Path, text: str, name: str = "design.toml") -> Design:
    f = tmp_path / name
    f.write_text(text, encoding="utf-8")
    return load_design(f)


def expect_error(tmp_path: Path, text: str, key: str, *, name: str = "bad.toml") -> DesignFileError:
    """Load ``text`` from a file; it must raise a DesignFileError naming the file and ``key``."""
    with pytest.raises(DesignFileError) as info:
        load_text(tmp_path, text, name)
    err = info.value
    assert name in str(err)
    assert key in str(err), str(err)
    assert err.path is not None and err.path.endswith(name)
    return err


# ------------------------------------------------------------------------------------------
# Units
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "kind", "si"),
    [
        ("15 deg", "angle", 15 * math.pi / 180),
        ("1 kPa", "pressure", 1000.0),
        ("10 ms", "time", 0.01),
        ("30 deg/s", "angular_rate", 30 * math.pi / 180),
        ("100 deg/s^2", "angular_acceleration", 100 * math.pi / 180),
        ("100 deg/s**2", "angular_acceleration", 100 * math.pi / 180),
        ("1000 deg/s^3", "angular_jerk", 1000 * math.pi / 180),
        ("0.3 m", "length", 0.3),
        ("30 cm", "length", 0.3),
        ("1 kg", "mass", 1.0),
        ("500 g", "mass", 0.5),
        ("9.8 m/s^2", "acceleration", 9.8),
        ("2 rad/s", "angular_rate", 2.0),
        ("60 rpm", "angular_rate", 2 * math.pi),
        ("0.05 deg", "angle", 0.05 * math.pi / 180),
        ("1e-3 s", "time", 1e-3),
        (0.3, "length", 0.3),
        (8, "dimensionless", 8.0),
        (2, "angle", 2.0),
    ],
)
def test_quantity_conversions_match_hand_values(value, kind, si):
    got = parse_quantity(value, kind, path="d.toml", key="k")
    np.testing.assert_allclose(got, si, rtol=1e-12, atol=0)


def test_fifteen_degrees_in_radians():
    np.testing.assert_allclose(
        parse_quantity("15 deg", "angle", path="d.toml", key="k"), 0.2617993877991494, rtol=1e-15
    )


def test_wrong_dimension_message_names_key_expected_and_found():
    with pytest.raises(DesignFileError) as info:
        parse_quantity("30 deg", "angular_rate", path="d.toml", key="constraints.s2_max")
    msg = str(info.value)
    assert info.value.key == "constraints.s2_max"
    assert "d.toml" in msg
    assert 'expected an angular rate such as "30 deg/s", got "30 deg"' in msg


@pytest.mark.parametrize(
    ("value", "kind"),
    [
        ("30 Hz", "angular_rate"),  # a frequency has no angle unit
        ("15", "angle"),  # a string needs a unit
        ("1 kPa", "length"),
        ("1 m", "pressure"),
        ("15 deg", "dimensionless"),
        ("1 s", "angle"),
        ("1 foo", "length"),
        ("m", "length"),
        ("1 (m", "length"),
    ],
)
def test_wrong_or_unreadable_units_rejected(value, kind):
    with pytest.raises(DesignFileError, match="expected"):
        parse_quantity(value, kind, path="d.toml", key="a.b")


@pytest.mark.parametrize(
    "value",
    [float("nan"), float("inf"), -float("inf"), "nan deg", "inf deg", "-inf deg", "NaN",
     "1e999 deg", 10**400],
)
def test_non_finite_rejected(value):
    with pytest.raises(DesignFileError, match="finite|too large"):
        parse_quantity(value, "angle", path="d.toml", key="constraints.s1_max")


@pytest.mark.parametrize("value", [True, False, None, [1.0], {"a": 1}])
def test_non_numbers_rejected(value):
    with pytest.raises(DesignFileError, match="expected an angle"):
        parse_quantity(value, "angle", path="d.toml", key="constraints.s1_max")


def test_long_strings_rejected():
    with pytest.raises(DesignFileError, match="longer than"):
        parse_quantity("1" + " " * 120 + "m", "length", path="d.toml", key="plant.R")


def test_quantity_strings_are_never_executed(tmp_path):
    marker = tmp_path / "pwned"
    payloads = [
        f"1 open('{marker}', 'w')",
        f"__import__('pathlib').Path('{marker}').touch()",
        "1 m; import os",
        "9^9^9 s",  # would be a huge integer power if evaluated
        "1 s^(9^9^9)",
        "1 s**99999999999",
        "1 {m}",
    ]
    for p in payloads:
        with pytest.raises(DesignFileError):
            parse_quantity(p, "time", path="d.toml", key="sampling.T")
    assert not marker.exists()


def test_positive_flag():
    with pytest.raises(DesignFileError, match="must be > 0"):
        parse_quantity("-1 m", "length", path="d.toml", key="plant.R", positive=True)
    assert parse_quantity("-1 m", "length", path="d.toml", key="plant.R") == -1.0


# ------------------------------------------------------------------------------------------
# The examples and the commented template
# ------------------------------------------------------------------------------------------

TABLE_GAINS = {
    1: ([100, 30], [300, 7000, 1750]),
    2: ([70, 10], [150, 550, 100]),
    3: ([130, 10], [150, 550, 100]),
}


@pytest.mark.parametrize("n", [1, 2, 3])
def test_paper_examples_load_with_si_values(n):
    path = EXAMPLES / f"paper_table{n}.toml"
    d = load_design(path)
    p = d.plant
    assert (p.R, p.l, p.L0, p.b, p.p0, p.m, p.g, p.k0, p.N) == (
        0.1, 0.3, 0.3, 0.3, 1000.0, 1.0, 9.8, 100.0, 8,
    )
    np.testing.assert_allclose(d.T, 0.01, rtol=1e-15)
    c = d.constraints
    np.testing.assert_allclose(c.s1_max, 15 * DEG, rtol=1e-14)
    np.testing.assert_allclose(c.s2_max, 30 * DEG, rtol=1e-14)
    assert c.u_max == 1000.0
    assert c.w_max == 10.0
    assert c.dw_max is None
    np.testing.assert_allclose(c.r_max, [20 * DEG, 50 * DEG], rtol=1e-14)
    np.testing.assert_allclose(c.eps_max, [1 * DEG, 10 * DEG, 100 * DEG], rtol=1e-14)
    k, beta = TABLE_GAINS[n]
    np.testing.assert_array_equal(d.gains.k, k)
    np.testing.assert_array_equal(d.gains.beta, beta)
    np.testing.assert_allclose(d.td.r, 100 * DEG, rtol=1e-14)
    np.testing.assert_allclose(d.td.h0, 0.01, rtol=1e-15)
    assert d.mpc.horizon == 5
    np.testing.assert_array_equal(d.mpc.Q, np.eye(8))
    np.testing.assert_array_equal(d.mpc.R, 0.5 * np.eye(4))
    assert d.mpc.formulation == "sound"
    assert d.mpc.initial_state == "reconstructed"
    if n == 1:
        assert d.requirements.tracking_error_max is None
    else:
        np.testing.assert_allclose(d.requirements.tracking_error_max, 0.05 * DEG, rtol=1e-14)
        assert d.requirements.settle_time == 10.0
    assert d.scenarios and all(s.duration > 0 for s in d.scenarios)  # typed by scenario.py
    assert d.warnings == ()
    raw = path.read_bytes()
    assert d.source.sha256 == hashlib.sha256(raw).hexdigest()
    assert d.source.path == str(path)
    assert d.source.as_written["constraints.s1_max"] == "15 deg"
    assert d.source.as_written["plant.p0"] == "1 kPa"
    text = raw.decode()
    assert d.source.key_lines["constraints.s2_max"] == line_no(text, "s2_max")
    assert d.source.key_lines["gains.beta"] == line_no(text, "beta")


def test_example_design_template_is_table1_with_the_certified_bandwidths():
    # the template of `pamcert init`: the paper's plant and bounds (as in Table 2's file) and
    # the certified example's gains, written as bandwidths (docs/derivation.md §16)
    d = parse_design_text(EXAMPLE_DESIGN, path="init.toml")
    t2 = load_design(EXAMPLES / "paper_table2.toml")
    cert = load_design(EXAMPLES / "certified.toml")
    assert d.plant == t2.plant
    assert d.T == t2.T and d.td == t2.td
    assert (d.gains.omega_c, d.gains.omega_o) == (cert.gains.omega_c, cert.gains.omega_o)
    np.testing.assert_array_equal(d.gains.k, cert.gains.k)
    np.testing.assert_array_equal(d.gains.beta, cert.gains.beta)
    np.testing.assert_array_equal(d.mpc.R, cert.mpc.R)
    np.testing.assert_array_equal(d.constraints.eps_max, t2.constraints.eps_max)
    np.testing.assert_array_equal(d.constraints.r_max, cert.constraints.r_max)  # r̄1 = 4°
    assert d.requirements == cert.requirements
    assert d.warnings == ()
    # every key of the template carries a comment
    for line in EXAMPLE_DESIGN.splitlines():
        if "=" in line and not line.lstrip().startswith("#") and "[" not in line.split("=")[0]:
            assert "#" in line, line


def test_defaults_when_optional_keys_omitted():
    d = parse_design_text(MINIMAL)
    assert d.plant.g == 9.8
    assert d.td.h0 == d.T == 0.01
    assert d.constraints.w_max is None and d.constraints.dw_max is None
    assert d.mpc.formulation == "sound" and d.mpc.initial_state == "reconstructed"
    assert d.requirements.tracking_error_max is None and d.requirements.settle_time is None
    assert d.description == ""
    assert d.source.path == "<string>"
    assert d.source.sha256 == hashlib.sha256(MINIMAL.encode()).hexdigest()
    assert d.scenarios == () and d.monte_carlo is None


def test_weight_matrix_forms():
    q_diag = [1, 2, 3, 4, 5, 6, 7, 8]
    d = parse_design_text(replace_line(MINIMAL, "Q =", f"Q = {q_diag}"))
    np.testing.assert_array_equal(d.mpc.Q, np.diag(q_diag))
    full = np.eye(4) * 2 + 0.5 * (np.ones((4, 4)) - np.eye(4))  # SPD: eigenvalues 3.5, 1.5
    d = parse_design_text(replace_line(MINIMAL, "R = 0.5", f"R = {full.tolist()}"))
    np.testing.assert_array_equal(d.mpc.R, full)
    d = parse_design_text(replace_line(MINIMAL, "Q =", "Q = 3"))
    np.testing.assert_array_equal(d.mpc.Q, 3 * np.eye(8))
    assert not d.mpc.Q.flags.writeable


# ------------------------------------------------------------------------------------------
# Every bad-input class: one DesignFileError naming the file and the key
# ------------------------------------------------------------------------------------------


def test_malformed_toml_gives_line_and_column(tmp_path):
    text = replace_line(MINIMAL, "s2_max", "s2_max = 30 deg/s")
    err = expect_error(tmp_path, text, "constraints.s2_max")
    line = line_no(text, "s2_max")
    assert err.line == line
    assert isinstance(err.column, int) and err.column >= 1
    assert f"bad.toml:{line}:{err.column}:" in str(err)
    assert "TOML syntax error" in str(err)


def test_malformed_toml_unclosed_header(tmp_path):
    text = MINIMAL.replace("[gains]", "[gains")
    err = expect_error(tmp_path, text, "TOML syntax error")
    assert err.line == line_no(text, "[gains") and err.column is not None


def test_duplicate_key_names_the_key(tmp_path):
    text = MINIMAL.replace("k0 = 100\n", "k0 = 100\nk0 = 3\n")
    err = expect_error(tmp_path, text, "plant.k0")
    assert err.line == line_no(text, "k0 = 3")


def test_unknown_top_level_key(tmp_path):
    text = MINIMAL.replace("schema = 1\n", "schema = 1\nshema = 2\n")
    err = expect_error(tmp_path, text, "shema")
    assert err.key == "shema" and err.line == 2
    assert "unknown key" in str(err)


def test_unknown_nested_key_suggests_the_right_one(tmp_path):
    text = MINIMAL.replace("s2_max = 0.5\n", "s2_max = 0.5\ns2max = 0.5\n")
    err = expect_error(tmp_path, text, "constraints.s2max")
    assert 'did you mean "s2_max"' in str(err)


def test_unknown_table(tmp_path):
    err = expect_error(tmp_path, MINIMAL + "[plnat]\nx = 1\n", "plnat")
    assert "unknown key" in str(err)


def test_missing_key(tmp_path):
    text = MINIMAL.replace("s2_max = 0.5\n", "")
    err = expect_error(tmp_path, text, "constraints.s2_max")
    assert "missing required key" in str(err)
    assert "angular rate" in str(err)
    assert err.line == line_no(text, "[constraints]")  # nearest parent that exists


def test_missing_table(tmp_path):
    text = MINIMAL.replace("[td]\nr = 1.5\n", "")
    err = expect_error(tmp_path, text, "td")
    assert "missing required table [td]" in str(err)


def test_missing_schema(tmp_path):
    expect_error(tmp_path, MINIMAL.replace("schema = 1\n", ""), "schema")


@pytest.mark.parametrize("value", ["2", "true", "1.0", '"1"'])
def test_bad_schema_version(tmp_path, value):
    expect_error(tmp_path, MINIMAL.replace("schema = 1", f"schema = {value}"), "schema")


def test_wrong_dimension(tmp_path):
    text = replace_line(MINIMAL, "s2_max", 's2_max = "30 deg"')
    err = expect_error(tmp_path, text, "constraints.s2_max")
    assert 'expected an angular rate such as "30 deg/s", got "30 deg"' in str(err)
    assert err.line == line_no(text, "s2_max")


def test_wrong_dimension_in_a_list_names_the_item(tmp_path):
    text = replace_line(MINIMAL, "eps_max", 'eps_max = ["1 deg", "10 deg/s", "100 deg/s"]')
    err = expect_error(tmp_path, text, "constraints.eps_max.2")
    assert "angular acceleration" in str(err)


@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("s1_max = nan", "constraints.s1_max"),
        ("s1_max = inf", "constraints.s1_max"),
        ("s1_max = -inf", "constraints.s1_max"),
        ('s1_max = "nan deg"', "constraints.s1_max"),
        ('s1_max = "inf deg"', "constraints.s1_max"),
    ],
)
def test_nan_and_inf_rejected(tmp_path, line, key):
    err = expect_error(tmp_path, replace_line(MINIMAL, "s1_max", line), key)
    assert "finite" in str(err)


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("k =", "k = [70, nan]", "gains.k.1"),
        ("beta =", "beta = [150, inf, 100]", "gains.beta.1"),
        ("Q =", "Q = nan", "mpc.Q"),
        ("u_max", "u_max = inf", "constraints.u_max"),
        ("k0", "k0 = nan", "plant.k0"),
    ],
)
def test_nan_and_inf_rejected_in_numbers(tmp_path, old, new, key):
    expect_error(tmp_path, replace_line(MINIMAL, old, new), key)


@pytest.mark.parametrize("value", ["0", "-0.01", '"0 ms"', '"-10 ms"'])
def test_sampling_period_must_be_positive(tmp_path, value):
    err = expect_error(tmp_path, replace_line(MINIMAL, "T =", f"T = {value}"), "sampling.T")
    assert "must be > 0" in str(err)


def test_sampling_period_at_most_one_second(tmp_path):
    err = expect_error(tmp_path, replace_line(MINIMAL, "T =", 'T = "2 s"'), "sampling.T")
    assert "at most 1 s" in str(err)


@pytest.mark.parametrize("value", ["8.5", '"8"', "8.0", "true", "0", "-3", "[8]"])
def test_fibre_turns_must_be_a_positive_integer(tmp_path, value):
    expect_error(tmp_path, replace_line(MINIMAL, "N =", f"N = {value}"), "plant.N")


@pytest.mark.parametrize("value", ["0", "-1", "2.5", '"5"', "51"])
def test_horizon_must_be_an_integer_from_1_to_50(tmp_path, value):
    expect_error(tmp_path, replace_line(MINIMAL, "horizon", f"horizon = {value}"), "mpc.horizon")


def _matrix(rows: np.ndarray) -> str:
    return json.dumps(rows.tolist())


@pytest.mark.parametrize(
    ("old", "new", "key", "why"),
    [
        ("Q =", "Q = [1, 2, 3]", "mpc.Q", "8x8"),
        ("Q =", f"Q = {_matrix(np.eye(7))}", "mpc.Q", "8x8"),
        ("Q =", f"Q = {_matrix(np.ones((8, 7)))}", "mpc.Q", "8x8"),
        ("R = 0.5", "R = [1, 2, 3, 4, 5, 6, 7, 8]", "mpc.R", "4x4"),
        ("Q =", "Q = 0", "mpc.Q", "positive definite"),
        ("R = 0.5", "R = -0.5", "mpc.R", "positive definite"),
        ("Q =", "Q = [1, 1, 1, 1, 0, 1, 1, 1]", "mpc.Q.4", "positive definite"),
        # symmetric but indefinite: [[1, 2], [2, 1]] block has eigenvalue -1
        (
            "Q =",
            "Q = " + _matrix(np.block([[np.array([[1, 2], [2, 1]]), np.zeros((2, 6))],
                                       [np.zeros((6, 2)), np.eye(6)]])),
            "mpc.Q",
            "positive definite",
        ),
        ("Q =", "Q = " + _matrix(np.eye(8) + np.diag([0.1] * 7, 1)), "mpc.Q", "symmetric"),
        ("Q =", 'Q = "1"', "mpc.Q", "8x8"),
    ],
)
def test_weight_matrices_of_wrong_size_or_not_positive_definite(tmp_path, old, new, key, why):
    err = expect_error(tmp_path, replace_line(MINIMAL, old, new), key)
    assert why in str(err)


def test_nonpositive_bounds_and_parameters_rejected(tmp_path):
    for old, new, key in [
        ("s1_max", "s1_max = -0.1", "constraints.s1_max"),
        ("r_max", "r_max = [0.3, 0]", "constraints.r_max.1"),
        ("R = 0.5", "R = 0", "mpc.R"),
        ("p0", 'p0 = "-1 kPa"', "plant.p0"),
        ("k0", "k0 = 0", "plant.k0"),
        ("u_max", "u_max = -5", "constraints.u_max"),
        ("r = 1.5", "r = 0", "td.r"),
    ]:
        expect_error(tmp_path, replace_line(MINIMAL, old, new), key)


def test_rayon_longer_than_sqrt3_rest_length_rejected(tmp_path):
    err = expect_error(tmp_path, replace_line(MINIMAL, "b =", "b = 0.6"), "plant.b")
    assert "b0 > 0" in str(err)


def test_bad_choices_and_strings(tmp_path):
    expect_error(tmp_path, MINIMAL + 'formulation = "Sound"\n', "mpc.formulation")
    expect_error(tmp_path, MINIMAL + 'initial_state = 1\n', "mpc.initial_state")
    expect_error(tmp_path, replace_line(MINIMAL, "name", "name = 5"), "design.name")
    expect_error(tmp_path, replace_line(MINIMAL, "name", 'name = "  "'), "design.name")


def test_section_given_as_a_value(tmp_path):
    text = MINIMAL.replace("[td]\nr = 1.5\n", "").replace("schema = 1\n", "schema = 1\ntd = 5\n")
    err = expect_error(tmp_path, text, "td")
    assert "expected a table [td]" in str(err)


def test_all_problems_reported_together_first_in_file_is_the_key(tmp_path):
    text = MINIMAL
    text = replace_line(text, "horizon", "horizon = 0")
    text = replace_line(text, "N =", "N = 8.5")
    text = replace_line(text, "s2_max", 's2_max = "30 deg"')
    err = expect_error(tmp_path, text, "plant.N")
    msg = str(err)
    assert err.key == "plant.N" and err.line == line_no(text, "N =")
    assert "3 problems" in msg
    lines = msg.split("\n")
    assert lines[1].strip().startswith("plant.N: expected a positive integer")
    assert lines[2].strip().startswith('constraints.s2_max: expected an angular rate such as')
    assert lines[3].strip().startswith("mpc.horizon: must be >= 1")


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(DesignFileError, match="no such file") as info:
        load_design(path)
    assert "nope.toml" in str(info.value)


def test_directory_instead_of_a_file(tmp_path):
    d = tmp_path / "adir.toml"
    d.mkdir()
    with pytest.raises(DesignFileError, match="directory") as info:
        load_design(d)
    assert "adir.toml" in str(info.value)


def test_oversized_file(tmp_path):
    path = tmp_path / "big.toml"
    path.write_bytes(MINIMAL.encode() + b"#" * (MAX_FILE_BYTES - len(MINIMAL)) + b"\n")
    with pytest.raises(DesignFileError, match="1 MiB") as info:
        load_design(path)
    assert "big.toml" in str(info.value)
    with pytest.raises(DesignFileError, match="1 MiB"):
        parse_design_text(MINIMAL + "#" * MAX_FILE_BYTES)


def test_file_of_exactly_the_limit_is_read(tmp_path):
    path = tmp_path / "limit.toml"
    body = MINIMAL.encode()
    path.write_bytes(body + b"#" * (MAX_FILE_BYTES - len(body) - 1) + b"\n")
    assert path.stat().st_size == MAX_FILE_BYTES
    assert load_design(path).name == "minimal"


def test_unreadable_file(tmp_path, monkeypatch):
    path = tmp_path / "locked.toml"
    path.write_text(MINIMAL)

    def deny(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    # module-level name shadows the builtin inside pamcert.design.loader only
    monkeypatch.setattr(designfile, "open", deny, raising=False)
    with pytest.raises(DesignFileError, match="Permission denied") as info:
        load_design(path)
    assert "locked.toml" in str(info.value)


def test_not_utf8(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(MINIMAL.replace('"minimal"', '"caf\xe9"').encode("latin-1"))
    with pytest.raises(DesignFileError, match="UTF-8"):
        load_design(path)


def test_byte_order_mark_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    raw = b"\xef\xbb\xbf" + MINIMAL.encode()
    path.write_bytes(raw)
    d = load_design(path)
    assert d.source.sha256 == hashlib.sha256(raw).hexdigest()


def test_deep_nesting_is_a_design_file_error():
    with pytest.raises(DesignFileError):
        parse_design_text(MINIMAL + "x = " + "[" * 3000 + "]" * 3000 + "\n")
    with pytest.raises(DesignFileError):
        parse_design_text("x = " + "9" * 5000 + "\n")


# Each of these took from tens of seconds to hours before the limits (tomllib is quadratic in
# the parts of a dotted key; the error list was quadratic in the number of problems).
@pytest.mark.parametrize(
    ("tail", "key", "why"),
    [
        ("a." * 200_000 + "a = 1\n", "mpc.a.a", "nested more than 64 levels"),
        ("x = " + "{a = " * 100 + "1" + "}" * 100 + "\n", "mpc.x.a", "nested more than 64"),
        ("x = " + "[" * 100 + "]" * 100 + "\n", "mpc.x.0", "nested more than 64"),
        ("[" + ".".join(["t"] * 100) + "]\n", "t.t.t", "nested more than 64"),
        ("x = [" + "1, " * 300_000 + "1]\n", "mpc.x", "more than 1000 items"),
    ],
)
def test_deep_or_huge_structures_are_rejected_before_tomllib(tail, key, why):
    with pytest.raises(DesignFileError) as exc:
        parse_design_text(MINIMAL + tail, path="d.toml")
    assert exc.value.key == key and why in exc.value.message
    assert exc.value.line == MINIMAL.count("\n") + 1 and exc.value.path == "d.toml"


def test_thousands_of_problems_list_the_first_fifty_and_count_the_rest():
    n = 20_000
    extra = "".join(f"k{i} = 1\n" for i in range(n))
    text = MINIMAL.replace("[sampling]\n", "[sampling]\n" + extra)
    first = line_no(MINIMAL, "[sampling]") + 1
    with pytest.raises(DesignFileError) as exc:
        parse_design_text(text, path="d.toml")
    lines = exc.value.message.split("\n")
    assert lines[0] == f"{n} problems:"
    assert len(lines) == 1 + MAX_PROBLEMS_LISTED + 1
    assert lines[-1] == f"  ... and {n - MAX_PROBLEMS_LISTED} more"
    assert lines[1].startswith("  sampling.k0: unknown key") and f"(line {first})" in lines[1]
    assert exc.value.key == "sampling.k0" and exc.value.line == first


@pytest.mark.parametrize(
    "unit", ["(((min^99)^99)^99)^99", "((((((((((min^9)^9)^9)^9)^9)^9)^9)^9)^9)^9)", "s^13",
             "(km^99)^99"]
)
def test_huge_unit_powers_are_rejected_without_computing_them(unit):
    # (min^99)^99... is minute^96059601: pint would compute 60**96059601 exactly (hours)
    with pytest.raises(DesignFileError, match="unit power above 12") as exc:
        parse_quantity(f"1 {unit}", "time", path="d.toml", key="sampling.T")
    assert exc.value.key == "sampling.T"
    assert parse_quantity("1 (min^2)^2/min^3", "time", path="d.toml", key="k") == 60.0


_UNIT_TOKENS = st.sampled_from(
    ["min", "km", "s", "deg", "rad", "Hz", "rpm", "ms", "(", ")", "^", "**", "*", "/", " ",
     "99", "9", "2", "-3", "¹", "²", "⁻", "1", "x", ".", "e5"]
)


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=32),
       st.lists(_UNIT_TOKENS, max_size=25).map("".join),
       st.sampled_from(sorted(KINDS)))
def test_fuzz_unit_strings_give_a_float_or_a_quantity_error(number, unit, kind):
    try:
        x = to_si(f"{number} {unit}", kind)
    except QuantityError as exc:
        assert exc.message.startswith("expected ")
        return
    assert isinstance(x, float) and math.isfinite(x)


# ------------------------------------------------------------------------------------------
# Key lines and warnings
# ------------------------------------------------------------------------------------------


def test_key_lines_on_a_small_file():
    text = """\
# comment with = and [brackets]
schema = 1
[plant]   # a table
R = "0.1 m"  # "#" inside a comment
name = "a # b = c"
dotted.key = 3
Q = [
  [1, 2],  # row 0
  [3, 4],
]
[[scenario]]
name = "step"
reference = {kind = "step", value = "10 deg"}
[scenario.extra]
t = '''multi
line'''
after = 1
[[scenario]]
name = "sine"
"""
    assert tomllib.loads(text)  # the fixture is valid TOML
    expected = {
        "schema": 2,
        "plant": 3,
        "plant.R": 4,
        "plant.name": 5,
        "plant.dotted": 6,
        "plant.dotted.key": 6,
        "plant.Q": 7,
        "plant.Q.0": 8,
        "plant.Q.0.0": 8,
        "plant.Q.0.1": 8,
        "plant.Q.1": 9,
        "plant.Q.1.0": 9,
        "plant.Q.1.1": 9,
        "scenario": 11,
        "scenario.0": 11,
        "scenario.0.name": 12,
        "scenario.0.reference": 13,
        "scenario.0.reference.kind": 13,
        "scenario.0.reference.value": 13,
        "scenario.0.extra": 14,
        "scenario.0.extra.t": 15,
        "scenario.0.extra.after": 17,
        "scenario.1": 18,
        "scenario.1.name": 19,
    }
    assert scan_key_lines(text) == expected


def test_key_lines_decode_escaped_keys_like_tomllib():
    text = '"\\u0041" = 1\n[t]\n"a\\tb".c = 2\n'
    assert set(tomllib.loads(text)) == {"A", "t"}
    assert scan_key_lines(text) == {"A": 1, "t": 2, "t.a\tb": 3, "t.a\tb.c": 3}


def test_key_lines_of_a_loaded_design_point_at_their_lines():
    d = parse_design_text(MINIMAL)
    lines = MINIMAL.split("\n")
    for key, n in d.source.key_lines.items():
        last = key.split(".")[-1]
        if last.isdigit():
            continue
        assert last in lines[n - 1], (key, n)
    assert d.source.line_of("constraints.r_max.1") == line_no(MINIMAL, "r_max")


def test_warnings_for_suspicious_values():
    text = replace_line(MINIMAL, "s1_max", "s1_max = 15")
    text = replace_line(text, "r = 1.5", "r = 20000")
    text = text.replace("[td]\n", "[td]\nh0 = 0.005\n")
    d = parse_design_text(text)
    assert len(d.warnings) == 3
    w_angle, w_rate, w_h0 = d.warnings
    assert w_angle.startswith("constraints.s1_max") and 'did you mean "15 deg"' in w_angle
    assert w_rate.startswith("td.r") and "20000 deg/s^2" in w_rate
    assert w_h0.startswith("td.h0") and "shorter than the sampling period" in w_h0


def test_angle_with_unit_above_a_full_turn_warns():
    d = parse_design_text(replace_line(MINIMAL, "s1_max", 's1_max = "400 deg"'))
    assert len(d.warnings) == 1 and "more than a full turn" in d.warnings[0]


def test_no_warnings_for_plain_si_design():
    assert parse_design_text(MINIMAL).warnings == ()


# ------------------------------------------------------------------------------------------
# Scenario tables and the reusable error converter
# ------------------------------------------------------------------------------------------

def test_scenario_must_be_an_array_of_tables():
    text = MINIMAL.replace("schema = 1\n", "schema = 1\nscenario = 3\n")
    with pytest.raises(DesignFileError, match="scenario"):
        parse_design_text(text)


def test_validation_error_converter_with_key_prefix():
    class Reference(StrictModel):
        value: quantity_type("angle")

    class Scenario(StrictModel):
        reference: Reference

    raw = {"reference": {"value": "10 deg/s", "kind": "step"}}
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(raw)
    err = validation_error_to_design_error(
        info.value,
        path="d.toml",
        key_prefix="scenario.1",
        key_lines={"scenario.1": 20, "scenario.1.reference": 22},
        model=Scenario,
    )
    assert isinstance(err, DesignFileError)
    assert err.key == "scenario.1.reference.value"
    assert err.line == 22
    msg = str(err)
    assert 'scenario.1.reference.value: expected an angle such as "15 deg", got "10 deg/s"' in msg
    assert "scenario.1.reference.kind: unknown key; allowed here: value" in msg


# ------------------------------------------------------------------------------------------
# JSON Schema
# ------------------------------------------------------------------------------------------


def test_json_schema_is_json_and_closed():
    schema = design_json_schema()
    again = json.loads(json.dumps(schema))
    assert again == schema
    assert schema["$schema"].startswith("https://json-schema.org/draft/2020-12")
    sections = ["DesignSection", "PlantSection", "SamplingSection", "ConstraintsSection",
                "GainsSection", "TDSection", "MPCSection", "RequirementsSection"]
    objects = [schema] + [schema["$defs"][name] for name in sections]
    assert all(obj["type"] == "object" for obj in objects)  # the file and its 8 tables
    for obj in objects:
        assert obj["additionalProperties"] is False
        for name, prop in obj["properties"].items():
            assert prop.get("description"), name
    # every key of the example is described by the schema, and nothing else is allowed
    data = tomllib.loads(EXAMPLE_DESIGN)
    defs = schema["$defs"]
    assert set(data) <= set(schema["properties"])
    for section, content in data.items():
        if not isinstance(content, dict) or "$ref" not in schema["properties"][section]:
            continue  # [[scenario]] and [monte_carlo] are validated by their own parser
        ref = schema["properties"][section]["$ref"]
        target = defs[ref.rsplit("/", 1)[-1]]
        assert set(content) <= set(target["properties"])
        assert "not_a_key" not in target["properties"]
    assert "not_a_key" not in schema["properties"]
    jsonschema.validate(data, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**data, "not_a_key": 1}, schema)


@pytest.mark.parametrize("path", sorted(p for p in EXAMPLES.glob("*.toml")
                                         if not p.name.startswith("sweep_")),  # sweep files
                         ids=lambda p: p.stem)
def test_json_schema_accepts_every_example_and_rejects_unknown_scenario_keys(path):
    """Editors validate with `pamcert schema`: it must agree with the loader."""
    schema = design_json_schema()
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator(schema).validate(data)
    load_design(path)  # and the loader accepts it too
    assert data.get("scenario"), "every shipped example has scenarios"
    data["scenario"][0]["not_a_key"] = 1
    with pytest.raises(jsonschema.ValidationError, match="not_a_key"):
        jsonschema.Draft202012Validator(schema).validate(data)
    text = path.read_text(encoding="utf-8").replace("[[scenario]]\n",
                                                    "[[scenario]]\nnot_a_key = 1\n", 1)
    with pytest.raises(DesignFileError, match="not_a_key"):
        parse_design_text(text)


def test_json_schema_descriptions_mention_units_and_examples():
    plant = design_json_schema()["$defs"]["PlantSection"]["properties"]
    assert "SI: m" in plant["R"]["description"]
    assert plant["p0"]["examples"] == ["1 kPa"]


# ------------------------------------------------------------------------------------------
# Fuzz: nothing but DesignFileError, ever
# ------------------------------------------------------------------------------------------

BASE = tomllib.loads(EXAMPLE_DESIGN)


def _toml_str(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # nan, inf, -inf and exponents are valid TOML
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_str(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump_toml(data: dict) -> str:
    """A small TOML writer for the fuzz (tables for top-level dicts, inline values below)."""
    lines = [f"{_toml_str(k)} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{_toml_str(k)}]")
            lines += [f"{_toml_str(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


UNIT_STRINGS = st.sampled_from(
    ["15 deg", "30 deg/s", "100 deg/s^2", "1 kPa", "10 ms", "0.3 m", "1 kg", "9.8 m/s^2",
     "nan deg", "inf m", "1e999 s", "9^9^9 s", "__import__('os')", "-1 m", "0 s", "1 foo",
     "", " ", "1 rad/s^3", "2 s", "8", "8.5", "sound", "paper", "oracle", "1 deg**2"]
)
SCALARS = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=20),
    UNIT_STRINGS,
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=9),
        st.dictionaries(st.text(min_size=1, max_size=8), inner, max_size=3),
    ),
    max_leaves=20,
)


def _paths(data: dict, prefix=()):
    for k, v in data.items():
        yield (*prefix, k)
        if isinstance(v, dict):
            yield from _paths(v, (*prefix, k))


def _scaled(v, factor: float):
    """``v`` with every number in it multiplied by ``factor`` (integers stay integers)."""
    if isinstance(v, bool):
        return v
    if isinstance(v, int):
        return max(1, round(v * factor))
    if isinstance(v, float):
        return v * factor
    if isinstance(v, str):
        number, _, unit = v.partition(" ")
        try:
            return f"{float(number) * factor:g} {unit}"
        except ValueError:
            return v
    if isinstance(v, list):
        return [_scaled(x, factor) for x in v]
    if isinstance(v, dict):
        return {k: _scaled(x, factor) for k, x in v.items()}
    return v


@st.composite
def mutated_designs(draw):
    data = json.loads(json.dumps(BASE))
    for _ in range(draw(st.integers(min_value=0, max_value=3))):
        paths = list(_paths(data))
        op = draw(st.sampled_from(["drop", "replace", "add", "scale", "scale"]))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = data
        for p in path[:-1]:
            parent = parent[p]
        if op == "scale":  # keeps the design valid most of the time
            parent[path[-1]] = _scaled(parent[path[-1]], draw(st.floats(0.01, 100)))
        elif op == "drop":
            parent.pop(path[-1], None)
        elif op == "replace":
            parent[path[-1]] = draw(VALUES)
        else:
            key = draw(st.sampled_from(["extra", "s3_max", "Q", "name", "T", "scenario_"]))
            parent[key] = draw(VALUES)
    return data


def _check_outcome(text: str) -> None:
    try:
        d = parse_design_text(text, path="fuzz.toml")
    except DesignFileError as exc:
        assert "fuzz.toml" in str(exc)
        return
    assert isinstance(d, Design)
    values = [d.T, d.td.r, d.td.h0, d.constraints.s1_max, d.constraints.u_max, *d.gains.k]
    assert all(math.isfinite(v) for v in values)
    assert d.T > 0 and d.mpc.horizon >= 1 and d.plant.N >= 1
    assert np.all(np.linalg.eigvalsh(d.mpc.Q) > 0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_designs())
def test_fuzz_mutated_designs_only_raise_design_file_errors(data):
    _check_outcome(dump_toml(data))


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=300))
def test_fuzz_random_text_only_raises_design_file_errors(text):
    _check_outcome(text)


TOML_FRAGMENTS = st.sampled_from(
    ["[plant]", "[[scenario]]", "[mpc]", "[constraints]", "[a.b]", "schema = 1", "x = [",
     "]", "Q = [[1, 2], [3, 4]]", 'name = "n"', "N = 8", "T = 0.01", "= 3", "k = {a = 1}",
     '"""', "'''", "# c", "r_max = [1, 2]", "t = 1979-05-27", "y = 0x1f", "inf", "a.b.c = 1"]
)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(TOML_FRAGMENTS, st.text(max_size=10)), max_size=25))
def test_fuzz_toml_like_documents_only_raise_design_file_errors(fragments):
    text = "\n".join(fragments)
    _check_outcome(text)
    # the key-line scanner must cope with whatever tomllib accepts or rejects
    assert isinstance(scan_key_lines(text), dict)


def test_fuzz_writer_round_trips_the_base_design():
    # the fuzz's TOML writer is itself checked: unmutated, it gives back a valid design
    assert tomllib.loads(dump_toml(BASE)) == BASE
    assert parse_design_text(dump_toml(BASE)).name == "bandwidth-example"


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=8), VALUES, max_size=5))
def test_key_lines_cover_every_key_tomllib_reads(data):
    text = dump_toml(data)
    lines = scan_key_lines(text)
    missing = [k for k in flatten_values(tomllib.loads(text)) if k not in lines]
    assert missing == []


# --------------------------------------------------------------------------------------------
# Certificate scope keys (docs/derivation.md §11–§13)
# --------------------------------------------------------------------------------------------

def test_scope_keys_default_and_values(tmp_path):
    d = parse_design_text(MINIMAL)
    assert d.certificate.scope == "design-model"
    assert d.certificate.neglect == () and d.certificate.given == ()
    assert d.plant_range == {} and d.constraints.ref_max is None and d.constraints.du_max is None
    text = (MINIMAL.replace("[sampling]", '[plant.range]\nm = ["0.9 kg", "1.1 kg"]\n'
                            'k0 = [90, 110]\n[sampling]')
            .replace("eps_max =", 'du_max = 200\nref_max = ["8 deg", "30 deg/s"]\neps_max =')
            + '[certificate]\nscope = "sampled-plant"\nneglect = ["dw", "sampled_data"]\n'
            'given = ["plant_box"]\n')
    d = load_text(tmp_path, text)
    assert d.plant_range == {"m": (0.9, 1.1), "k0": (90.0, 110.0)}
    np.testing.assert_allclose(d.constraints.ref_max, [8 * DEG, 30 * DEG], rtol=1e-15)
    assert d.constraints.du_max == 200.0
    assert d.certificate.scope == "sampled-plant"
    assert d.certificate.neglect == ("dw", "sampled_data")
    assert d.certificate.given == ("plant_box",)


def test_plant_range_must_contain_the_nominal_value(tmp_path):
    text = MINIMAL.replace("[sampling]", '[plant.range]\nm = ["1.1 kg", "1.5 kg"]\n[sampling]')
    err = expect_error(tmp_path, text, "plant.range.m")
    assert "must contain the nominal value plant.m = 1" in str(err)
    assert err.line == line_no(text, "m = [")


def test_plant_range_reversed_and_wrong_unit(tmp_path):
    text = MINIMAL.replace("[sampling]", '[plant.range]\nm = ["1.5 kg", "0.5 kg"]\n[sampling]')
    assert "lo <= hi" in str(expect_error(tmp_path, text, "plant.range.m"))
    text = MINIMAL.replace("[sampling]", '[plant.range]\nm = ["0.9 m", "1.1 kg"]\n[sampling]')
    assert "mass" in str(expect_error(tmp_path, text, "plant.range.m.0"))
    text = MINIMAL.replace("[sampling]", '[plant.range]\nmass = [0.9, 1.1]\n[sampling]')
    assert "unknown key" in str(expect_error(tmp_path, text, "plant.range.mass"))


def test_plant_range_keeps_b0_positive_over_the_box(tmp_path):
    text = MINIMAL.replace("[sampling]", '[plant.range]\nb = [0.2, 0.6]\n[sampling]')
    assert "3 L0² − b² must be > 0 over the whole box" in str(
        expect_error(tmp_path, text, "plant.range"))


def test_certificate_names_are_checked(tmp_path):
    err = expect_error(tmp_path, MINIMAL + '[certificate]\nneglect = ["dww"]\n',
                       "certificate.neglect.0")
    assert "'dw'" in str(err) and '"dww"' in str(err)
    err = expect_error(tmp_path, MINIMAL + '[certificate]\nneglect = ["dw", "dw"]\n',
                       "certificate.neglect.1")
    assert "listed twice" in str(err)
    err = expect_error(tmp_path, MINIMAL + '[certificate]\ngiven = ["dw"]\n',
                       "certificate.given.0")
    assert "'plant_box'" in str(err)
    err = expect_error(tmp_path, MINIMAL + '[certificate]\nscope = "plant"\n',
                       "certificate.scope")
    assert '"design-model"' in str(err) and '"sampled-plant"' in str(err)
    err = expect_error(tmp_path, MINIMAL + '[certificate]\nneglect = ["plant_box"]\n'
                       'given = ["plant_box"]\n', "certificate.given")
    assert "both given and neglected" in str(err)


def test_ref_max_and_du_max_validation(tmp_path):
    text = MINIMAL.replace("eps_max =", 'ref_max = ["8 deg"]\neps_max =')
    expect_error(tmp_path, text, "constraints.ref_max")
    text = MINIMAL.replace("eps_max =", "du_max = -1\neps_max =")
    assert "> 0" in str(expect_error(tmp_path, text, "constraints.du_max"))


def test_json_schema_lists_the_scope_keys():
    schema = design_json_schema()
    text = json.dumps(schema)
    for key in ("ref_max", "du_max", "neglect", "sampled-plant", "PlantRangeSection"):
        assert key in text
