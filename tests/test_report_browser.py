"""The HTML report in a real browser: headless Chromium driven by Playwright.

Chromium is the Debian package (``/usr/bin/chromium``, or ``$PAMCERT_CHROMIUM``); Playwright
drives that binary through ``executable_path`` and downloads nothing. Network access is blocked:
every request that is not for the report's own ``file://`` URL is aborted and recorded, and
the test fails if there is any.

Without Chromium the tests are skipped with a reason that says how to install it, so the
README's test command passes on a fresh machine; when the environment variable ``CI`` is set
they fail instead, so a CI run can never pass without running them.
"""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import make_design
from test_report import XSS_DESC, XSS_NAME, fake_simulation, simulated_result

from pamcert.pipeline import certify
from pamcert.render.html.context import figure_count, render_html

pytestmark = pytest.mark.browser

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]
SHARED_SCREENSHOT = Path("/tmp/pamcert-report-screenshot.png")


def chromium_path() -> str:
    """The Chromium binary, or a failure that says how to get one."""
    candidates = [os.environ.get("PAMCERT_CHROMIUM"), "/usr/bin/chromium",
                  shutil.which("chromium"), shutil.which("chromium-browser")]
    for c in candidates:
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return c
    missing("headless Chromium was not found: install Debian's package "
            "(`apt-get install chromium`, as .ci/run does) or set PAMCERT_CHROMIUM to the "
            "binary")


def missing(reason: str) -> None:
    """Skip for a missing browser tool, or fail when running in CI (``CI`` is set)."""
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI is set, so the browser tests must run)", pytrace=False)
    pytest.skip(reason)


def inspect_report(path: Path, screenshot: Path) -> dict:
    """Open ``path`` in headless Chromium with the network blocked; measure what a test needs.

    Returns console errors, page errors, blocked/failed requests, the verdict text, the
    number of check rows, and the bounding box of every figure's SVG; saves a full-page
    screenshot to ``screenshot``.
    """
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:  # pragma: no cover - the test extra installs it
        missing("the browser test needs the `playwright` Python package "
                "(pip install -e '.[test]')")
    url = path.resolve().as_uri()
    out: dict = {"console_errors": [], "page_errors": [], "blocked": [], "failed": []}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})

            def route(r) -> None:
                if r.request.url.startswith("file://"):
                    r.continue_()
                else:
                    out["blocked"].append(r.request.url)
                    r.abort()

            page.route("**/*", route)
            page.on("console", lambda m: out["console_errors"].append(m.text)
                    if m.type == "error" else None)
            page.on("pageerror", lambda e: out["page_errors"].append(str(e)))
            page.on("requestfailed", lambda r: out["failed"].append(r.url))
            out["dialogs"] = []

            def dialog(d) -> None:  # an alert() would mean injected script ran
                out["dialogs"].append(d.message)
                d.dismiss()

            page.on("dialog", dialog)
            response = page.goto(url, wait_until="load")
            out["status_ok"] = response is None or response.ok
            out["verdict"] = page.inner_text("#verdict-text").strip()
            out["check_rows"] = page.locator("#checks-table tr.check-row").count()
            out["figures"] = page.eval_on_selector_all(
                "figure.fig", "els => els.map(f => { const s = f.querySelector('svg'); "
                "if (!s) return null; const b = s.getBoundingClientRect(); "
                "return {id: f.id, w: b.width, h: b.height, "
                "children: s.querySelectorAll('path, use, text').length}; })")
            out["scripts"] = page.locator("script").count()
            page.screenshot(path=str(screenshot), full_page=True)
            # print stylesheet: the page prints to PDF, figures kept whole (break-inside)
            page.emulate_media(media="print")
            out["print_break_inside"] = page.eval_on_selector_all(
                "figure.fig", "els => els.map(f => getComputedStyle(f).breakInside)")
            out["print_toc_display"] = page.eval_on_selector(
                "nav.toc", "n => getComputedStyle(n).display")
            pdf = page.pdf(format="A4", print_background=True)
            out["pdf_pages"] = len(re.findall(rb"/Type\s*/Page[^s]", pdf))
        finally:
            browser.close()
    return out


@pytest.fixture(scope="module")
def results():
    """A simulated certified design (scenario, Monte Carlo), Table 2 without simulation, and
    a design whose strings are script injections."""
    simulated, text = simulated_result()
    simulated = replace(simulated, provenance={"pamcert": "test",
                                               "timestamp": "2025-06-01T12:00:00+00:00"})
    table2 = certify(make_design("table2"), simulate=False)
    fast = certify(make_design("fast"), simulate=False)
    hostile_design = replace(fast.design, name=XSS_NAME, description=XSS_DESC)
    hostile = replace(fast, design=hostile_design, simulation=fake_simulation(
        hostile_design, scenario_names=(XSS_NAME, XSS_DESC)))
    return {"simulated": (simulated, text), "table2": (table2, None),
            "hostile": (hostile, f"name = '{XSS_NAME}'")}


@pytest.mark.parametrize("name", ["simulated", "table2", "hostile"])
def test_report_in_headless_chromium(results, name, tmp_path):
    result, design_text = results[name]
    path = tmp_path / f"{name}.html"
    path.write_text(render_html(result, design_text=design_text), encoding="utf-8")
    shot = tmp_path / f"{name}.png"
    seen = inspect_report(path, shot)

    assert seen["status_ok"]
    assert seen["console_errors"] == []
    assert seen["page_errors"] == []
    assert seen["dialogs"] == []
    assert seen["blocked"] == [], f"the report tried to fetch {seen['blocked']}"
    assert seen["failed"] == []
    assert seen["scripts"] == 0
    expected = {"certified": "CERTIFIED", "not_certified": "NOT CERTIFIED",
                "inconclusive": "INCONCLUSIVE"}[result.to_dict()["verdict"]]
    assert seen["verdict"] == result.verdict_text and result.verdict_text.startswith(expected)
    assert seen["check_rows"] == len(result.to_dict()["checks"])
    assert len(seen["figures"]) == figure_count(result) >= 4
    for fig in seen["figures"]:
        assert fig is not None, "a <figure> without an <svg>"
        assert fig["w"] > 100 and fig["h"] > 50, fig
        assert fig["children"] > 10, fig  # drawn, not an empty canvas
    assert shot.stat().st_size > 10_000
    assert seen["print_break_inside"] == ["avoid"] * len(seen["figures"])
    assert seen["print_toc_display"] == "none"
    assert seen["pdf_pages"] >= 3
    if name == "simulated":
        assert len(seen["figures"]) == 6  # 4 certificate figures, the scenario, the costs
        shutil.copyfile(shot, SHARED_SCREENSHOT)


def test_without_chromium_it_skips_locally_and_fails_in_ci(monkeypatch, tmp_path):
    monkeypatch.setenv("PAMCERT_CHROMIUM", str(tmp_path / "no-such-chromium"))
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setattr(Path, "is_file", lambda self: False)
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="apt-get install chromium"):
        chromium_path()
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI is set"):
        chromium_path()
