"""The HTML report: content, escaping, graceful degradation, figures, polytopes."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import replace
from html.parser import HTMLParser
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import DEG, make_design
from scipy.optimize import linprog

from pamcert.checks import Check
from pamcert.design.types import Source
from pamcert.model import build_model
from pamcert.pipeline import certify
from pamcert.render.html import context as report
from pamcert.render.html import report_figures as figdata
from pamcert.render.html.context import render_html
from pamcert.render.html.geometry import project_polytope
from pamcert.result import CertificationResult

XSS_NAME = "<script>alert(1)</script>"
XSS_DESC = '"><img src=x onerror=alert(1)>'


# --------------------------------------------------------------------------- helpers


class Page(HTMLParser):
    """A parsed report: every element with its attributes, the text, and the check rows."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.elements: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self._stack: list[str] = []
        self.in_verdict = False
        self.verdict = ""
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.elements.append((tag, a))
        if a.get("id") == "verdict-text":
            self.in_verdict = True

    def handle_endtag(self, tag):
        if tag == "p" and self.in_verdict:
            self.in_verdict = False

    def handle_data(self, data):
        self.text.append(data)
        if self.in_verdict:
            self.verdict += data

    def tags(self, name: str) -> list[dict]:
        return [a for t, a in self.elements if t == name]

    def rows(self, cls: str) -> list[dict]:
        return [a for a in self.tags("tr") if cls in (a.get("class") or "").split()]

    @property
    def all_text(self) -> str:
        return "".join(self.text)


def fake_simulation(design, *, scenario_names=("step to 10 deg", "sine"), n=400,
                    monte_carlo=True):
    """A simulation section with the attributes the report reads (pamcert.simulation.run's shape).

    Trajectories are plausible but synthetic, so that names (which pamcert.design.scenario restricts
    to letters, digits and ``-_.``) can be anything here: the report is a pure function of
    them, and these tests check what it shows and how it escapes, not the closed loop. Every
    attribute the report reads is there, as in :class:`pamcert.simulation.run.Run` and
    :class:`pamcert.simulation.metrics.RunMetrics` (the report reads them directly: a missing
    one is an error, not an empty cell).
    """
    T = design.T
    t = np.arange(n) * T
    rng = np.random.default_rng(1)
    runs = []
    for k, name in enumerate(scenario_names):
        ref = np.full(n, 10 * DEG) if k == 0 else 10 * DEG * np.sin(0.06 * 2 * np.pi * t)
        for j, ctrl in enumerate(("rh-eso-mpc", "adrc", "pd")):
            lag = 1 - np.exp(-t / (0.3 + 0.2 * j))
            theta = ref * lag
            eps = np.column_stack([1e-3 * np.exp(-t) * (j + 1), 1e-2 * np.exp(-t),
                                   0.5 * np.exp(-t)]) * rng.uniform(0.8, 1.2, (n, 3))
            mpc = ctrl == "rh-eso-mpc"
            u = 200 * np.exp(-t) * (1 + j)
            traj = dict(
                t=t, reference=ref, v1=ref, v2=np.zeros(n), theta=theta,
                omega=np.gradient(theta, T), eps=eps, u=u,
                l=rng.normal(0, 1e-2, (n, 3)) if mpc else np.zeros((n, 3)),
                J_star=1e4 * np.exp(-t) + 1.0 if mpc else np.full(n, np.nan),
                qp_status=np.array(["solved"] * n if mpc else [""] * n),
                lyapunov_slack=-np.abs(rng.normal(1e3, 10, n)) if mpc else np.full(n, np.nan))
            err = np.abs(theta - ref)
            table = {"cost_J": float(np.sum(err**2 + 0.01 * u**2) * T),
                     "max_tracking_error": float(err.max()),
                     "constraints": {"violation_steps": 0, "worst_row": "u"},
                     "internal_detail": 1.5}
            metrics = SimpleNamespace(cost_J=table["cost_J"], local_bound=None,
                                      to_dict=lambda table=table: table)
            runs.append(SimpleNamespace(scenario=name, controller=ctrl, metrics=metrics,
                                        **traj))
    mc = {"runs": 16, "seed": 3, "scenario": scenario_names[0],
          "settings": {"runs": 16, "seed": 3, "initial_s": [[0.0, 0.01], [0.0, 0.0]]},
          "worst": {"max_tracking_error": {"value": 0.0234567, "run": 5, "seed": 987654321,
                                           "perturbation": {"s0": [0.01, 0.0]}}},
          "checks": {"feasible": {"status_counts": {"pass": 15, "fail": 1},
                                  "worst_margin": -0.5, "worst_seed": 987654321}},
          "per_run": [{"run": i, "seed": 1000 + i, "perturbation": {"s0": [0.0, 0.0]},
                       "statuses": {"feasible": "pass"}, "cost_J": 1.0,
                       "max_tracking_error": 0.01} for i in range(16)]}
    return SimpleNamespace(runs=runs, monte_carlo=mc if monte_carlo else None,
                           scenarios=(), notes=("a note from the simulator",),
                           qp_stats={"solver": "clarabel", "solves": 400},
                           to_dict=lambda include_trajectories=False: {"runs": len(runs)})


SIMULATED_DESIGN = """\
# the fast design of docs/derivation.md §7 with the paper's Table 1 bounds,
#, a 1 s step and 2 Monte Carlo runs
schema = 1

[design]
name = "report-test"
description = "fast gains, Table 1 bounds"

[plant]
R = "0.1 m"
l = "0.3 m"
L0 = "0.3 m"
b = "0.3 m"
p0 = "1 kPa"
m = "1 kg"
k0 = 100
N = 8

[sampling]
T = "10 ms"

[constraints]
s1_max = "15 deg"
s2_max = "30 deg/s"
u_max = 1000
w_max = 10
r_max = ["20 deg", "50 deg/s"]
eps_max = ["1 deg", "10 deg/s", "100 deg/s^2"]

[gains]
k = [2217, 422]
beta = [120, 4800, 64000]

[td]
r = "100 deg/s^2"

[mpc]
horizon = 5
Q = 1
R = 0.5

[requirements]
tracking_error_max = "0.5 deg"
settle_time = "0.5 s"

[[scenario]]
name = "step-10deg"
duration = "1 s"
reference = {kind = "step", value = "10 deg"}
controllers = ["rh-eso-mpc", "adrc", "pd"]
pd = {kp = 3000, kd = 400}

[monte_carlo]
runs = 2
seed = 1
scenario = "step-10deg"
"""


def simulated_result():
    """SIMULATED_DESIGN certified and simulated (scenario and Monte Carlo runs)."""
    from pamcert.design.loader import parse_design_text

    design = parse_design_text(SIMULATED_DESIGN, path="tests/report-test.toml")
    return certify(design), SIMULATED_DESIGN


def model_only_result(**design_changes) -> CertificationResult:
    design = replace(make_design("table2"), **design_changes)
    model = build_model(design)
    return CertificationResult(design=design, checks=(
        Check("model.stability", "pass", 1 - model.spectral_radius, "rho < 1", key="gains"),),
        model=model, provenance={"timestamp": "2025-06-01T12:00:00+00:00"})


@pytest.fixture(scope="module")
def certified():
    return certify(make_design("fast", l_weight=50.0), simulate=False)


@pytest.fixture(scope="module")
def table2():
    return certify(make_design("table2"), simulate=False)


# --------------------------------------------------------------------------- polytopes


def test_projection_of_a_cut_square_is_the_hexagon():
    # {|x| <= 1, |y| <= 1, |x + y| <= 1, |z| <= 5} projected on (x, y): vertices by hand
    G = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [1, 1, 0], [-1, -1, 0],
                  [0, 0, 1], [0, 0, -1]], dtype=float)
    g = np.array([1, 1, 1, 1, 1, 1, 5, 5], dtype=float)
    p = project_polytope(G, g, (0, 1))
    assert p.status == "ok" and p.exact
    got = sorted(map(tuple, np.round(p.vertices, 9).tolist()))
    assert got == sorted([(1.0, 0.0), (0.0, 1.0), (-1.0, 1.0), (-1.0, 0.0), (0.0, -1.0),
                          (1.0, -1.0)])
    # counter-clockwise: positive signed area 3 (square 4 minus two triangles of 1/2)
    v = p.vertices
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    np.testing.assert_allclose(area, 3.0, rtol=1e-9)


def test_projection_support_function_matches_independent_lps():
    # random bounded polytope in R^6 (box plus random cuts); compare h(d) in 40 directions
    rng = np.random.default_rng(7)
    cuts = rng.standard_normal((30, 6))
    G = np.vstack([np.eye(6), -np.eye(6), cuts])
    g = np.concatenate([np.full(12, 2.0), rng.uniform(0.5, 1.5, 30)])
    p = project_polytope(G, g, (1, 4))
    assert p.status == "ok" and p.exact
    for a in np.linspace(0, 2 * np.pi, 40, endpoint=False):
        d = np.array([math.cos(a), math.sin(a)])
        c = np.zeros(6)
        c[1], c[4] = -d
        h = -linprog(c, A_ub=G, b_ub=g, bounds=(None, None), method="highs").fun
        np.testing.assert_allclose(np.max(p.vertices @ d), h, rtol=1e-7, atol=1e-9)


def test_projection_reports_empty_and_unbounded():
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    assert project_polytope(G, np.array([-1.0, -1.0])).status == "empty"  # x <= -1, x >= 1
    assert project_polytope(G, np.array([1.0, 1.0])).status == "unbounded"  # y free
    assert project_polytope(np.zeros((0, 3)), np.zeros(0)).status == "unbounded"


# --------------------------------------------------------------------------- content


@pytest.mark.parametrize("which, verdict_text", [("certified", "CERTIFIED"),
                                                  ("table2", "NOT CERTIFIED")])
def test_report_structure(request, which, verdict_text):
    result = request.getfixturevalue(which)
    html = render_html(result)
    page = Page(html)
    assert report.read_report_metadata(html) == {
        "verdict": result.to_dict()["verdict"], "design-sha256": "—",
        "checks": str(len(result.checks)), "figures": str(report.figure_count(result))}
    # every check row carries its decision in data attributes (what the committed-report
    # test compares)
    decided = [(r["data-check"], r["data-status"]) for r in page.rows("check-row")]
    assert decided == [(c.id, c.status) for c in result.checks]
    # the verdict as every output prints it (a design that lists neglected assumptions says
    # so: "CERTIFIED, NEGLECTING dw")
    assert page.verdict.strip() == result.verdict_text
    assert result.verdict_text.startswith(verdict_text) and verdict_text == {
        "certified": "CERTIFIED", "not_certified": "NOT CERTIFIED",
        "inconclusive": "INCONCLUSIVE"}[result.to_dict()["verdict"]]
    rows = page.rows("check-row")
    assert len(rows) == len(result.to_dict()["checks"])
    assert [r["id"] for r in rows] == [f"check-{i}" for i in range(1, len(rows) + 1)]
    # rows are grouped by stage, in pipeline order
    stages = [a["id"] for a in page.tags("tbody") if a.get("id", "").startswith("stage-")]
    assert stages[:6] == ["stage-model", "stage-lmi", "stage-sets", "stage-terminal",
                          "stage-bound", "stage-sim"]
    assert page.tags("script") == []
    figures = [a for a in page.tags("figure")]
    assert len(figures) == 4 == report.figure_count(result)
    assert len(page.tags("svg")) == 4
    for svg in page.tags("svg"):
        assert svg["role"] == "img" and svg["aria-label"]
        assert "width" not in svg and "viewbox" in svg
    for tag, attrs in page.elements:  # nothing is fetched from anywhere
        for name in ("src", "href", "xlink:href"):
            value = attrs.get(name) or ""
            assert not re.match(r"(https?:)?//", value), (tag, name, value)
    csp = [a for a in page.tags("meta") if a.get("http-equiv") == "Content-Security-Policy"]
    assert csp and "default-src 'none'" in csp[0]["content"]
    assert page.tags("style")  # CSS is inline
    text = page.all_text
    assert "@media print" in text and "break-inside: avoid" in text
    # sections in the order a design review reads them
    order = ["verdict", "design", "checks", "figures", "simulation", "paper", "assumptions",
             "provenance"]
    ids = [a["id"] for t, a in page.elements if t == "section"]
    assert ids == order
    # paper-vs-derivation rows, one per comparison
    assert len([a for a in page.tags("tr")]) > len(result.paper_vs_derivation)
    for comp in result.paper_vs_derivation:
        assert comp.item in text and comp.derived in text


def test_failing_checks_listed_first_in_the_banner(table2):
    html = render_html(table2)
    banner = html[html.index('id="verdict"'):html.index('id="design"')]
    failing = table2.failing()
    assert failing and failing[0].status == "fail"
    positions = [banner.index(f"<code>{c.id}</code>") for c in failing]
    assert positions == sorted(positions)
    numbers = {c.id: n for n, c in enumerate(table2.checks, start=1)}
    for c in failing:
        assert f'href="#check-{numbers[c.id]}"' in banner
    assert "Failing checks" in banner


def test_design_summary_shows_values_as_written_and_si(certified):
    written = {"constraints.s1_max": "15 deg", "constraints.r_max": ["20 deg", "50 deg/s"],
               "plant.p0": "1 kPa", "sampling.T": "10 ms", "scenario.0.name": "x"}
    d = replace(certified.design, source=Source(path="ex/fast.toml", sha256="cd" * 32,
                                                as_written=written))
    result = replace(certified, design=d)
    page = Page(render_html(result, git_commit="0123456789abcdef"))
    text = page.all_text
    html = render_html(result, git_commit="0123456789abcdef")
    row = re.search(r"<code>constraints.s1_max</code>.*?</tr>", html, re.S).group(0)
    assert "15 deg" in row and f"{15 * DEG:.6g}" in row and ">rad<" in row
    row = re.search(r"<code>plant.p0</code>.*?</tr>", html, re.S).group(0)
    assert "1 kPa" in row and ">1000<" in row
    row = re.search(r"<code>constraints.r_max</code>.*?</tr>", html, re.S).group(0)
    assert "[20 deg, 50 deg/s]" in row
    assert "scenario.0.name" in text  # keys outside the table are still listed
    assert "cd" * 32 in text and "ex/fast.toml" in text and "0123456789abcdef" in text
    # derived b0, b1, kw from docs/derivation.md §1 reference numbers
    for ref in ("0.0497359", "0.497359", "0.00828932"):
        assert ref in text
    q_max = 0.01 * 100 * DEG + 0.01 * 0.497359 * (15 * DEG + 20 * DEG)  # T r_s + T b1 (..)
    np.testing.assert_allclose(certified.tightening.q_max, q_max, rtol=1e-5)
    assert f"{certified.tightening.q_max:.6g}" in text


def test_other_keys_show_each_array_once(certified):
    """``Source.as_written`` holds an array and each of its elements; the page lists the array
    (before the fix, "scenario.0.initial.s.0" etc. were listed again after it)."""
    written = {"gains.k": [70, 10], "gains.k.0": 70, "gains.k.1": 10,
               "scenario.0.controllers": ["pd", "adrc"], "scenario.0.controllers.0": "pd",
               "scenario.0.controllers.1": "adrc",
               "monte_carlo.initial_s": [["-2 deg", "2 deg"]],
               "monte_carlo.initial_s.0": ["-2 deg", "2 deg"],
               "monte_carlo.initial_s.0.0": "-2 deg", "monte_carlo.initial_s.0.1": "2 deg"}
    d = replace(certified.design, source=Source(path="ex/fast.toml", sha256="cd" * 32,
                                                as_written=written))
    text = Page(render_html(replace(certified, design=d))).all_text
    assert "Other keys of the design file (2)" in text
    assert "[pd, adrc]" in text and "[[-2 deg, 2 deg]]" in text
    for element in ("gains.k.0", "scenario.0.controllers.0", "monte_carlo.initial_s.0"):
        assert element not in text


def test_sound_terminal_set_not_computed_is_not_drawn_as_unbounded():
    """Table 1's A_ζ is not Schur, so the sound terminal set was not computed: the figure and
    the key numbers say so (before the fix the figure called it "unbounded")."""
    result = certify(make_design("table1"), simulate=False)
    assert result.terminal.sound.status == "not_schur"
    svg = next(f.svg for f in figdata.draw_figures(result).certificate if f.key == "terminal")
    assert "unbounded" not in svg and "not computed" in svg and "Schur" in svg
    row = re.search(r"<th>sound terminal set</th><td[^>]*>([^<]*)</td>",
                    render_html(result)).group(1)
    assert row == "not computed: A_ζ is not Schur"


def test_vacuous_bound_is_said_with_orders_of_magnitude(table2):
    assert table2.bound is not None and table2.bound.vacuous
    page = Page(render_html(table2))
    orders = math.log10(table2.bound.tracking_bound / (15 * DEG))
    assert orders > 3  # docs/derivation.md §8: ~1e5 rad against 0.26 rad
    text = page.all_text
    assert f"by {orders:.1f} orders of magnitude" in text
    assert "vacuous" in text.lower()
    assert "Δd is neglected" in text
    assert "samples, not proofs" not in text  # no simulation ran
    assert "Simulation not run" in text


def test_report_degrades_gracefully_when_stages_did_not_run():
    result = model_only_result()
    page = Page(render_html(result))
    assert len(page.rows("check-row")) == 1
    assert report.figure_count(result) == 1  # the poles; the rest say why not
    missing = [a for a in page.tags("div") if "fig-missing" in (a.get("class") or "")]
    assert {a["id"] for a in missing} == {"fig-tightening", "fig-terminal", "fig-bound"}
    text = page.all_text
    assert text.count("not run") >= 5
    assert "LMI" in text and "Simulation not run" in text


def test_design_strings_are_escaped_everywhere(certified):
    design = replace(certified.design, name=XSS_NAME, description=XSS_DESC,
                     warnings=(f"warning {XSS_NAME}",),
                     source=Source(path=f"dir/{XSS_DESC}.toml", sha256="ab" * 32,
                                   as_written={"plant.p0": XSS_DESC, "design.name": XSS_NAME,
                                               f"scenario.0.{XSS_NAME}": XSS_DESC}))
    sim = fake_simulation(design, scenario_names=(XSS_NAME, XSS_DESC))
    result = replace(certified, design=design, simulation=sim, checks=certified.checks + (
        Check(f"sim.{XSS_NAME}.feasible", "fail", -1.0, f"scenario {XSS_DESC} infeasible"),))
    html = render_html(result, design_text=f"name = '{XSS_NAME}'\n{XSS_DESC}\n",
                       git_commit=XSS_DESC)
    page = Page(html)
    assert page.tags("script") == []
    assert page.tags("img") == []
    assert not any("onerror" in a for _, a in page.elements)
    text = page.all_text
    assert text.count(XSS_NAME) >= 5 and text.count(XSS_DESC) >= 5
    assert page.verdict.strip() == "NOT CERTIFIED"
    assert len(page.rows("check-row")) == len(result.checks)
    assert len(page.tags("figure")) == 7  # 4 certificate + 2 scenarios + the costs
    # no design-file string is ever drawn into a figure (names go to the escaped HTML only)
    for svg in re.findall(r"<svg\b.*?</svg>", html, re.S):
        assert "alert" not in svg and "onerror" not in svg


def test_scenarios_metrics_and_monte_carlo(certified):
    result = replace(certified, simulation=fake_simulation(certified.design))
    html = render_html(result)
    page = Page(html)
    assert len(page.tags("figure")) == 7
    labels = [a["aria-label"] for a in page.tags("svg")]
    # figures name scenarios by their (plain-text) names
    assert "Closed-loop trajectories of scenario step to 10 deg" in labels
    text = page.all_text
    for name in ("step to 10 deg", "sine", "RH-ESO + MPC", "ADRC", "PD"):
        assert name in text
    run = result.simulation.runs[0]
    assert f"{run.metrics.cost_J:.4g}" in text  # the cost table (and the bar annotation)
    # headline metrics first, the rest in the collapsed table
    assert "constraints.violation_steps" in text and "All 5 metrics" in text
    assert "internal_detail" in text
    assert "samples, not proofs" in text and "a note from the simulator" in text
    assert "RH-ESO + MPC: solved × 400" in text and "ADRC:" not in text.split("QP statuses")[1]
    # Monte Carlo: worst case with run and seed, per-check counts, every run
    assert "0.02346" in text and "987654321" in text and "pass 15, fail 1" in text
    assert len([r for r in page.tags("tr")]) > 16
    assert "Monte Carlo not run" not in text
    no_mc = replace(result, simulation=fake_simulation(certified.design, monte_carlo=False))
    assert "Monte Carlo not run" in Page(render_html(no_mc)).all_text


def test_report_of_a_real_simulation():
    result, text = simulated_result()
    assert result.simulation is not None and len(result.simulation.runs) == 3
    html = render_html(result, design_text=text)
    page = Page(html)
    assert len(page.rows("check-row")) == len(result.to_dict()["checks"])
    assert any(c.id.startswith("sim.step-10deg.") for c in result.checks)
    # 4 + scenario + costs figures; the scenario's holds two drawings (its steady-state window)
    assert report.figure_count(result) == 6 and len(page.tags("svg")) == 7
    body = page.all_text
    mc = result.simulation.monte_carlo
    worst = mc["worst"]["max_tracking_error"]
    assert fmt4(worst["value"]) in body and str(worst["seed"]) in body
    cost = result.simulation.run("step-10deg", "adrc").metrics.cost_J
    assert fmt4(cost) in body
    assert 'name = "report-test"' in body  # the design file, as read
    assert "15 deg" in body and "0.261799" in body  # as written and in SI
    # the bound figure's simulated ‖e_s‖ equals an independent computation from the run
    run = result.simulation.run("step-10deg", "rh-eso-mpc")
    es = np.hypot(run.v1 - run.theta, run.v2 - run.omega)
    items, _ = figdata._bound_items(result)
    sims = [it for it in items if it[2] == "sim"]
    np.testing.assert_allclose(sims[0][1], np.nanmax(es), rtol=1e-12)
    assert sims[0][0] == "step-10deg, RH-ESO + MPC"  # runs named by their scenario
    # the local bounds (docs/derivation.md §15) stand beside σ's bound when claimed
    local = [it for it in items if it[2] == "local"]
    lb = result.local_bound
    if lb is not None and lb.invariant:
        assert [v for _, v, _ in local] == [lb.bound("theta-v1", "q_max"),
                                            lb.bound("theta-v1", "q_ss")]
    else:
        assert local == []


def fmt4(x: float) -> str:
    return f"{x:.4g}"


def test_figures_are_drawn_once_per_result(certified, monkeypatch):
    calls = []
    real = figdata.draw_figures

    def counting(result):
        calls.append(result)
        return real(result)

    monkeypatch.setattr(figdata, "draw_figures", counting)
    fresh = replace(certified)  # a new object: not in the cache yet
    first = render_html(fresh)
    second = render_html(fresh, git_commit="abc")
    assert len(calls) == 1 and first != second
    other = replace(certified)
    render_html(other)
    assert len(calls) == 2


def test_svg_figures_are_well_formed_and_deterministic(certified):
    a = figdata.draw_figures(certified)
    b = figdata.draw_figures(certified)
    ids: set[str] = set()
    for fa, fb in zip(a.all(), b.all(), strict=True):
        assert fa.svg == fb.svg  # no date, fixed id salt: same data, same bytes
        assert fa.svg.startswith("<svg") and "<?xml" not in fa.svg
        root = ET.fromstring(fa.svg)
        assert root.tag == "{http://www.w3.org/2000/svg}svg"
        assert root.get("role") == "img" and root.get("aria-label")
        assert root.get("width") is None and len(root.get("viewBox").split()) == 4
        assert not root.findall(".//{http://www.w3.org/2000/svg}image")  # nothing raster
        texts = root.findall(".//{http://www.w3.org/2000/svg}text")
        assert texts  # svg.fonttype = "none": labels stay text
        own = {e.get("id") for e in root.iter() if e.get("id")}
        assert not own & ids, "two figures share an element id"
        ids |= own


def test_decimate_keeps_extremes_and_alignment():
    from pamcert.render.html.figures import decimate

    rng = np.random.default_rng(3)
    t = np.arange(20_000) * 0.01
    y1 = rng.standard_normal(20_000)
    y2 = np.cumsum(rng.standard_normal(20_000))
    tt, a, b = decimate(t, y1, y2, max_points=1000)
    assert len(tt) <= 1000
    assert a.max() == y1.max() and a.min() == y1.min()
    assert b.max() == y2.max() and b.min() == y2.min()
    idx = np.searchsorted(t, tt)
    np.testing.assert_array_equal(y1[idx], a)
    np.testing.assert_array_equal(y2[idx], b)
    assert tt[0] == t[0] and tt[-1] == t[-1]


def test_reused_scenario_canvas_draws_what_a_fresh_figure_draws(certified):
    from pamcert.render.html import scenario_figure as F

    sim = fake_simulation(certified.design, scenario_names=("a", "b", "c"))
    result = replace(certified, simulation=sim)
    c = certified.design.constraints
    plots = [F.ScenarioPlot(tuple(figdata._run_series(r) for r in runs), f"s{i}", "x",
                            c.u_max, np.asarray(c.eps_max), 5e3, 1e-3, 1.0, c.s1_max)
             for i, (_, runs) in enumerate(figdata.scenario_groups(result))]
    # the second scenario differs (a sine): leftovers of the first would show
    reused = F.scenario_figures(plots, reuse=True)
    fresh = F.scenario_figures(plots, reuse=False)

    def rounded(svg: str) -> str:  # coordinates may differ in the 6th decimal
        return re.sub(r"-?\d+\.\d+", lambda m: f"{float(m.group(0)):.3f}", svg)

    assert len(reused) == 3
    for a, b in zip(reused, fresh, strict=True):
        assert rounded(a) == rounded(b)
    assert rounded(reused[0]) != rounded(reused[1])
