"""The sweep report's maps: at least MIN_MAP_WIDTH wide, axes named by symbol and unit,
distinct markers for the paper's Table 2 and Table 3, mark labels inside the map, and colour
legends in the quantity's unit (rows built by hand: the layout does not need a sweep run)."""

from __future__ import annotations

import math
import re

import pytest
from conftest import EXAMPLES

from pamcert.sweep.report import MIN_MAP_WIDTH, render_sweep_html
from pamcert.sweep.spec import load_sweep


@pytest.fixture(scope="module")
def page():
    import pamcert

    spec = load_sweep(EXAMPLES / "sweep_bandwidth.toml")
    base = pamcert.load_design(EXAMPLES / "certified.toml")
    rows = []
    for wc in spec.axes[0].values:
        for wo in spec.axes[1].values:
            ok = 5 < wc < 60 and 20 < wo < 200
            rows.append({"gains.omega_c": wc, "gains.omega_o": wo, "status": "ok",
                         "verdict": "certified" if ok else "not_certified",
                         "first_failing": None if ok else "terminal.sound",
                         "room_min": 0.5 - abs(math.log(wc / 15)) / 4,
                         "margin.model.stability": 0.01 * wc, "sigma": 10 ** (5 + wc / 100),
                         "overrides": f"{wc},{wo}"})
    return spec, render_sweep_html(spec, rows, base)


def _svgs(html):
    return re.findall(r'<svg[^>]*class="heatmap"[^>]*>.*?</svg>', html, re.S)


def test_maps_are_wide_enough_and_their_axes_carry_units(page):
    spec, html = page
    svgs = _svgs(html)
    assert len(svgs) >= 4
    for svg in svgs:
        width = float(re.search(r'width="([\d.]+)"', svg).group(1))
        assert width >= MIN_MAP_WIDTH
        assert ">ω_c [rad/s]</text>" in svg and ">ω_o [rad/s]</text>" in svg
        assert ">gains.omega_c</text>" not in svg
    assert "smallest room [%]" in html
    # the room legend in percent: the hand-made rows' largest room is 0.5 - 0 → 50 %
    largest = max(0.5 - abs(math.log(wc / 15)) / 4 for wc in spec.axes[0].values)
    assert f"{100 * largest:.3g} % (holds)" in html


def test_table2_and_table3_have_distinct_markers(page):
    _, html = page
    for svg in _svgs(html):
        marks = dict(re.findall(r'<g class="mark" data-shape="(\w+)">.*?>([^<>]+)</text>',
                                svg, re.S))
        by_name = {v.split(" (")[0]: k for k, v in marks.items()}
        assert set(by_name) >= {"Table 2", "Table 3"}
        assert len({by_name["Table 2"], by_name["Table 3"], by_name["base"]}) == 3


def test_mark_labels_stay_inside_the_map(page):
    _, html = page
    for svg in _svgs(html):
        width = float(re.search(r'width="([\d.]+)"', svg).group(1))
        for x, anchor, text in re.findall(r'<text x="([\d.]+)" y="[\d.]+" text-anchor="(\w+)" '
                                          r'font-size="11"[^>]*>([^<]+)</text>', svg):
            # bold 11 px text is at most ~7.5 px per character
            extent = 7.5 * len(text)
            if anchor == "start":
                assert float(x) + extent <= width, text
            else:
                assert float(x) - extent >= 0, text


def test_pareto_axes_are_named_in_words_and_units(page):
    spec, html = page
    svg = re.search(r'<svg[^>]*class="pareto"[^>]*>.*?</svg>', html, re.S).group(0)
    assert "smallest room [%] (larger is better)" in svg
    assert "ultimate bound σ (§8) [‖ζ‖²_P] (log; smaller is better)" in svg
    assert ">room_min" not in svg and ">sigma" not in svg
    # the x ticks are in percent: the certified rows' room spans 100 × (their min .. max)
    rooms = [0.5 - abs(math.log(wc / 15)) / 4 for wc in spec.axes[0].values if 5 < wc < 60]
    ticks = [float(t) for t in re.findall(r'text-anchor="middle">(-?[\d.]+)</text>', svg)]
    assert min(ticks) == pytest.approx(100 * min(rooms), rel=5e-3)
    assert max(ticks) == pytest.approx(100 * max(rooms), rel=5e-3)
