"""The "paper vs. derivation" table (``pamcert.certificate.paper_comparison``).

Each line states a number the paper prints and the one pamcert certifies with; the tests
recompute both sides from the design's own numbers (not from the table's code) and check the
decision each line reports: the paper's printed B̃ε row is inconsistent, the paper adds the
observer's share of the input room where it must be subtracted, the delayed ε1 rows are the
six extra rows, a neglected Δd says so.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from conftest import EXAMPLES

import pamcert
from pamcert.certificate.paper_comparison import paper_vs_derivation


@pytest.fixture(scope="module")
def certified():
    return pamcert.certify(EXAMPLES / "certified.toml", simulate=False)


def _line(result, prefix):
    (line,) = [c for c in result.paper_vs_derivation if c.item.startswith(prefix)]
    return line


def _numbers(text):
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", text)]


def test_every_deviation_of_the_derivation_has_its_line(certified):
    items = " ".join(c.item for c in certified.paper_vs_derivation)
    for tag in ("D1", "D2", "D3", "D4", "D5", "D6", "section 1", "section 5"):
        assert tag in items
    assert all(c.to_dict()["item"] == c.item for c in certified.paper_vs_derivation)


def test_printed_b_row_is_inconsistent_and_ours_is_exact(certified):
    line = _line(certified, "B~eps row 2")
    paper_err = float(line.paper.split("off by ")[1].split()[0])
    ours_err = float(line.derived.split("off by ")[1].split()[0])
    # the printed row drops m26·l2(i): an O(1) relative error, not rounding; ours is the model
    # reproduced to a few ulps of its O(1e2) entries
    assert paper_err > 1e-2 and ours_err < 1e-12


def test_input_room_subtracts_the_observer_share(certified):
    d, c = certified.design, certified.model.coefficients
    Ts = d.mpc.horizon
    line = _line(certified, f"input room at s = Ts = {Ts}")
    paper_room = _numbers(line.paper.split("=")[-1])[0]
    ours_room = _numbers(line.derived.split("=")[-1])[0]
    share = certified.model.w_max + float(d.constraints.eps_max[2])
    # paper: u_max + share − χ, ours: u_max − share/b0 − χ; the same χ on both sides, so the
    # difference is share·(1 + 1/b0); both printed to 6 significant digits
    assert paper_room - ours_room == pytest.approx(share * (1 + 1 / c.b0), rel=2e-5)
    assert _numbers(line.note.split("=")[-1])[0] == pytest.approx(share / c.b0, rel=1e-5)


def test_disturbance_bound_line_is_the_section_1_formula(certified):
    d, c = certified.design, certified.model.coefficients
    s1 = d.constraints.s1_max
    w_model = c.kw * s1 ** 2 * d.constraints.u_max + d.plant.g / d.plant.l * math.sin(s1)
    line = _line(certified, "disturbance bound w_d_max")
    assert _numbers(line.derived)[0] == pytest.approx(w_model, rel=1e-5)
    assert f"{d.constraints.w_max:g}" in line.paper


def test_delayed_eps1_rows_are_the_six_extra_rows(certified):
    line = _line(certified, "state rows of the tightened set")
    paper_rows, ours_rows = _numbers(line.paper)[0], _numbers(line.derived)[0]
    # |ε1(i−k)| ≤ h_ε1 for k = 1..3, two one-sided rows each
    assert ours_rows - paper_rows == 6
    assert ours_rows == 2 * len(certified.tightening.row_names)


def test_neglected_rate_and_missing_stages_change_the_table(certified):
    d = certified.design
    neglected = dataclasses.replace(d, constraints=dataclasses.replace(d.constraints,
                                                                       dw_max=None))
    lines = paper_vs_derivation(neglected, certified.model)
    rate = [c for c in lines if c.item.startswith("disturbance rate")][0]
    assert "neglected" in rate.derived
    # without the later stages' results only the model's lines are there
    assert len(lines) == 3 and not any("D4" in c.item or "D6" in c.item for c in lines)


def test_sigma_line_shows_the_squared_eigenvalues_as_larger(certified):
    line = _line(certified, "ultimate bound sigma")
    sigma_paper, sigma = _numbers(line.paper.split(":")[1])[0], _numbers(line.derived.split(":")
                                                                         [1])[0]
    b = certified.bound
    np.testing.assert_allclose([sigma_paper, sigma], [b.sigma_paper, b.sigma], rtol=1e-5)
    # λ_max(P) ≫ 1 here, so squaring it can only make the paper's σ larger
    assert np.linalg.eigvalsh(certified.lmi.P).max() > 1 and sigma_paper > sigma
