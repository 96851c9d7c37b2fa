"""Gains given as bandwidths (docs/derivation.md §16): [gains] omega_c, omega_o.

Reference values: b0 = R̃ k0 (3 L0² − b²) / (2π N² m l̃²) = 0.0497359 for the paper's plant
(computed here by hand and, independently, by pamcert.model.plant_coefficients);
k = (ω_c²/b0, 2ω_c/b0) and β = (3ω_o, 3ω_o², ω_o³). With these exact gains the discrete
tracking poles (§4) are the double pole 1 − Tω_c.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from conftest import CERTIFIED_CORE, EXAMPLES
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.cli import main
from pamcert.design.loader import load_design, parse_design_text
from pamcert.errors import DesignFileError
from pamcert.model import build_model, plant_coefficients

B0_HAND = 0.1 * 100 * (3 * 0.3**2 - 0.3**2) / (2 * math.pi * 8**2 * 1.0 * 0.3**2)


def with_gains(lines: str) -> str:
    """The certified example's core with its [gains] table replaced by ``lines``."""
    return re.sub(r"\[gains\]\n(?:.*\n)*?(?=\n\[td\])", "[gains]\n" + lines, CERTIFIED_CORE)


def test_certified_example_is_exactly_the_bandwidth_design():
    d = load_design(EXAMPLES / "certified.toml")
    assert (d.gains.omega_c, d.gains.omega_o) == (12.0, 80.0)
    b0 = plant_coefficients(d.plant, d.constraints.s1_max, d.constraints.u_max).b0
    np.testing.assert_allclose(b0, B0_HAND, rtol=1e-14)
    np.testing.assert_allclose(d.gains.k, [12.0**2 / B0_HAND, 24 / B0_HAND], rtol=1e-12)
    np.testing.assert_allclose(d.gains.beta, [240.0, 19200.0, 512000.0], rtol=1e-12)


def test_units_and_the_raw_form_of_the_other_pair():
    d = parse_design_text(with_gains('omega_c = "601.6056848 deg/s"\nbeta = [90, 2700, 27000]\n'))
    np.testing.assert_allclose(d.gains.omega_c, 10.5, rtol=1e-9)  # deg/s read as rad/s
    assert d.gains.omega_o is None
    np.testing.assert_array_equal(d.gains.beta, [90, 2700, 27000])
    np.testing.assert_allclose(d.gains.k[1], 21 / B0_HAND, rtol=1e-9)


@pytest.mark.parametrize("lines, key, words", [
    ('k = [2217, 422]\nomega_c = "10 rad/s"\nomega_o = "40 rad/s"\n', "gains",
     "either as k or as omega_c, not both"),
    ('omega_c = "10 rad/s"\n', "gains", "missing the ESO gains"),
    ('omega_c = "-10 rad/s"\nomega_o = "40 rad/s"\n', "gains.omega_c", "> 0"),
    ('omega_c = "10 m"\nomega_o = "40 rad/s"\n', "gains.omega_c", "angular rate"),
    ('omega_c = "10 rad/s"\nomega_o = "1e120 rad/s"\n', "gains.omega_o", "not finite"),
])
def test_bad_gain_forms_are_design_file_errors(lines, key, words):
    with pytest.raises(DesignFileError) as ei:
        parse_design_text(with_gains(lines), path="g.toml")
    assert ei.value.key == key and words in str(ei.value), str(ei.value)


@settings(max_examples=15, deadline=None)
@given(wc=st.floats(1.0, 90.0), wo=st.floats(1.0, 150.0))
def test_exact_bandwidth_gains_place_the_tracking_double_pole(wc, wo):
    d = parse_design_text(with_gains(f"omega_c = {wc!r}\nomega_o = {wo!r}\n"))
    m = build_model(d)
    poles = np.sort_complex(np.asarray(m.tracking_poles, dtype=complex))
    # a double pole is only determined to ~sqrt(machine eps) relative to the spread
    np.testing.assert_allclose(poles.real, [1 - d.T * wc] * 2, atol=1e-6)
    np.testing.assert_allclose(poles.imag, [0, 0], atol=1e-6)
    np.testing.assert_allclose(d.gains.beta, [3 * wo, 3 * wo**2, wo**3], rtol=1e-12)


def test_derived_gains_in_console_and_json(tmp_path, capsys):
    f = tmp_path / "g.toml"
    f.write_text(CERTIFIED_CORE)
    out_json = tmp_path / "r.json"
    code = main(["check", str(f), "--no-sim", "--json", str(out_json)])
    out = capsys.readouterr().out
    assert code == 0
    assert "gains k = (2895, 482.5), beta = (240, 1.92e+04, 5.12e+05)" in out
    assert "(from omega_c = 12 rad/s, omega_o = 80 rad/s)" in out
    g = json.loads(out_json.read_text())["design"]["gains"]
    np.testing.assert_allclose(g["k"], [12.0**2 / B0_HAND, 24 / B0_HAND], rtol=1e-12)
    assert g["beta"] == [240.0, 19200.0, 512000.0] and g["omega_c"] == 12.0
