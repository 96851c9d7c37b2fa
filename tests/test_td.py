"""Han's tracking differentiator (pamcert.simulation.td) against hand-computed fhan values
(docs/derivation.md §10)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.simulation.td import fhan, td_step


@pytest.mark.parametrize(
    ("x1", "x2", "r", "h0", "expected"),
    [
        # at rest on the target
        (0.0, 0.0, 1.0, 0.01, 0.0),
        # linear zone: ds = 0.001 <= d0 = r h0² = 0.01, a = ds/h0 = 0.01 <= d = 0.1,
        # fhan = −r a/d = −0.1
        (0.001, 0.0, 1.0, 0.1, -0.1),
        # far away: ds = 1 > d0, a0 = √(0.01 + 8) = 2.830194, a = (a0 − 0.1)/2 = 1.365097 > d
        (1.0, 0.0, 1.0, 0.1, -1.0),
        # ds = x1 + h0 x2 = 0.04 − 0.02 = 0.02 > d0 = 0.01: a0 = √(0.01 + 0.16) = 0.4123106,
        # a = −0.2 + (0.4123106 − 0.1)/2 = −0.0438447, |a| <= d = 0.1: fhan = 0.438447
        (0.04, -0.2, 1.0, 0.1, (0.2 - (math.sqrt(0.17) - 0.1) / 2) / 0.1),
        # ds = 0.05 − 0.05 = 0: a = x2 = −0.5, |a| > d = 0.2: fhan = −r sign(a) = +2
        (0.05, -0.5, 2.0, 0.1, 2.0),
        # moving away from the target: ds = 0.03 + 0.1·0.3 = 0.06 > d0 = 0.02,
        # a0 = √(0.04 + 8·2·0.06) = √1.0 = 1, a = 0.3 + (1 − 0.2)/2 = 0.7 > d: fhan = −2
        (0.03, 0.3, 2.0, 0.1, -2.0),
    ],
)
def test_fhan_hand_computed_points(x1, x2, r, h0, expected):
    assert fhan(x1, x2, r, h0) == pytest.approx(expected, rel=1e-12, abs=1e-15)
    # fhan is odd
    assert fhan(-x1, -x2, r, h0) == pytest.approx(-expected, rel=1e-12, abs=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.01, 100), st.floats(1e-3, 0.1))
def test_fhan_is_bounded_by_r(x1, x2, r, h0):
    v = fhan(x1, x2, r, h0)
    assert abs(v) <= r * (1 + 1e-12)


def test_td_reaches_a_step_in_about_the_time_optimal_time_without_overshoot():
    """From rest, the bang-bang time to move by D with |v1''| <= r is 2√(D/r)."""
    r, T, D = math.radians(100), 0.01, math.radians(10)
    v1 = v2 = 0.0
    t_reach, peak, vmax = None, 0.0, 0.0
    for i in range(400):
        v1, v2, fh = td_step(v1, v2, D, r, T, T)
        peak, vmax = max(peak, v1), max(vmax, v2)
        if t_reach is None and abs(v1 - D) < 1e-3 * D:
            t_reach = (i + 1) * T
    t_opt = 2 * math.sqrt(D / r)
    assert t_reach is not None
    assert t_opt - 2 * T <= t_reach <= t_opt + 0.1
    assert peak <= D * (1 + 1e-3)
    # peak speed of the bang-bang profile: √(D r)
    assert vmax == pytest.approx(math.sqrt(D * r), rel=0.02)
    assert abs(v1 - D) < 1e-9 and abs(v2) < 1e-9


def test_td_step_is_the_euler_update():
    v1, v2, fh = td_step(0.2, -0.1, 0.0, 3.0, 0.02, 0.01)
    assert fh == fhan(0.2, -0.1, 3.0, 0.02)
    assert v1 == pytest.approx(0.2 + 0.01 * -0.1, rel=1e-15)
    assert v2 == pytest.approx(-0.1 + 0.01 * fh, rel=1e-15)
