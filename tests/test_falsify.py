"""Falsification (pamcert.sweep.falsify, ``pamcert falsify``, ``pamcert check --falsify``).

The reference numbers come from the simulation itself, never from the falsifier: an 8.9 deg
step on model (1) of the certified example reaches |Δd| = 16.79 rad/s^3 (its TD output stays
at |v2| ≤ 29.67 deg/s < 30 deg/s), so with dw_max = 16.4 instead of 20 and the envelope
ref_max = [10 deg, 30 deg/s] (the example's envelope before falsification narrowed it to
28 deg/s) a counterexample exists inside the envelope; the tests check that a real optimiser
on a small budget finds one, and that ``pamcert check`` fails every file written.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLES
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pamcert
from pamcert import cli
from pamcert.design.types import Reference
from pamcert.sweep import falsify as F

CERTIFIED = (EXAMPLES / "certified.toml").read_text(encoding="utf-8")
ENVELOPE = 'ref_max = ["10 deg", "28 deg/s"]\n'
assert ENVELOPE in CERTIFIED
VARIANT = CERTIFIED.replace("\ndw_max = 20 ", "\ndw_max = 16.4 ", 1).replace(
    ENVELOPE, 'ref_max = ["10 deg", "30 deg/s"]\n')
# a search space with every kind of coordinate: initial states, both plants, scaled d and f
WIDE = CERTIFIED + '''
[falsify]
initial_s = [["-2 deg", "2 deg"], ["-3 deg/s", "3 deg/s"]]
disturbance_scale = [0.5, 1.5]
plants = ["model1", "model37", "design"]
steps = 3

[plant.range]
m = ["0.9 kg", "1.1 kg"]
k0 = [90, 110]
'''


def _context(text: str, name: str) -> tuple[dict, dict]:
    design = pamcert.parse_design(text, name=name)
    result = pamcert.certify(design, simulate=False)
    ctx = F.context_of(result)
    base = F.make_falsify_base(text, name, targets=F.default_targets(design,
                                                                        result.assumptions))
    F.seed_context(base, ctx)
    return ctx, base


@pytest.fixture(scope="module")
def wide():
    return _context(WIDE, "wide.toml")


@pytest.fixture(scope="module")
def variant():
    return _context(VARIANT, "variant.toml")


def test_variant_really_has_a_violation_inside_the_envelope(variant):
    # the premise of the search tests, from the simulation alone: an 8.9 deg step
    ctx, _ = variant
    ref = Reference("step", value=math.radians(8.9))
    cand = F.Candidate("model1", ref, (0.0, 0.0), 1.0, 1.0, True, (0.0, 0.0), {})
    _, run = F.simulate_candidate(ctx, cand)
    assert np.nanmax(np.abs(run.v2)) <= ctx["design"].constraints.ref_max[1]
    assert run.metrics.max_abs_dd > 16.4


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.floats(0.0, 1.0), min_size=24, max_size=24))
def test_every_evaluated_scenario_is_inside_the_envelope(wide, xs):
    ctx, _ = wide
    space, design = ctx["space"], ctx["design"]
    cand = F.decode(space, xs[:space.dim], design)
    if not cand.inside:  # not simulated, so not evaluated
        return
    scen, run = F.simulate_candidate(ctx, cand)
    v1, v2 = design.constraints.ref_max
    # the simulation's own TD record, not the falsifier's envelope computation
    assert np.nanmax(np.abs(run.v1)) <= v1
    assert np.nanmax(np.abs(run.v2)) <= v2
    (tlo, thi), (wlo, whi) = design.falsify.initial_s
    assert tlo <= scen.s0[0] <= thi and wlo <= scen.s0[1] <= whi
    assert scen.plant in design.falsify.plants
    lo, hi = design.falsify.disturbance_scale
    assert cand.scale == 1.0 if scen.plant == "model1" else lo <= cand.scale <= hi
    for name, value in scen.true_plant:
        plo, phi = design.plant_range[name]
        assert plo <= value <= phi
    assert str(run.qp_status[0]) in ("solved", "inaccurate")  # A5: feasible at step 0
    if scen.reference.kind == "steps":
        times = scen.reference.times
        assert all(b > a for a, b in zip(times, times[1:], strict=False))
        assert 0.0 <= times[0] and times[-1] < scen.duration


def test_search_space_names_every_searched_quantity(wide):
    ctx, _ = wide
    names = ctx["space"].names
    for n in ("family", "plant", "level.2", "gap.0", "amplitude", "frequency", "phase",
              "offset", "theta0", "omega0", "scale", "plant.m", "plant.k0"):
        assert n in names


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.floats(0.0, 1.0), min_size=24, max_size=24))
def test_counterexample_text_replays_the_evaluated_scenario_exactly(wide, xs):
    ctx, base = wide
    space, design = ctx["space"], ctx["design"]
    point = {"method": "de", "eval": 3, **{f"x{i}": x for i, x in enumerate(xs[:space.dim])}}
    row = {**point, **F.evaluate_falsify_point(base, point)}
    if not row["inside"]:
        return
    row["margin.assume.plant_box"] = row.get("margin.assume.plant_box", 0.5)
    name, text = F.counterexample_text(WIDE, design, row, "assume.plant_box", 1, seed=0,
                                       method="de")
    replay = pamcert.parse_design(text, name="replay.toml").scenarios[-1]
    want = F.scenario_of(F.decode(space, xs[:space.dim], design), design, name)
    assert replay.name == name == "falsify-plant-box-1"
    for field in ("duration", "plant", "reference", "s0", "s_hat0", "true_plant",
                  "controllers"):
        assert getattr(replay, field) == getattr(want, field), field
    for k in ("d", "f"):
        a, b = getattr(replay, k), getattr(want, k)
        assert (a is None and b is None) or a.source == b.source


def test_true_plant_must_lie_inside_the_plant_range(tmp_path):
    from pamcert.errors import DesignFileError

    scen = ('\n[[scenario]]\nname = "tp"\nduration = "1 s"\nreference = { kind = "step", '
            'value = "1 deg" }\ntrue_plant = { m = "%s" }\n')
    ok = pamcert.parse_design(WIDE + scen % "1.05 kg", name="a.toml")
    assert ok.scenarios[-1].true_plant == (("m", 1.05),)
    with pytest.raises(DesignFileError) as err:
        pamcert.parse_design(WIDE + scen % "1.2 kg", name="a.toml")
    assert err.value.key == "scenario.4.true_plant.m" and "outside" in str(err.value)
    with pytest.raises(DesignFileError) as err:
        pamcert.parse_design(CERTIFIED + scen % "1.05 kg", name="a.toml")
    assert err.value.key == "scenario.4.true_plant.m" and "[plant.range]" in str(err.value)


@pytest.mark.parametrize("method", ["cma", "shapes", "mc"])
def test_search_finds_the_dw_violation_and_stays_inside(variant, method):
    ctx, base = variant
    res = F.search(ctx["space"].dim, F.serial_map(base), method=method, budget=80, seed=0,
                   space=ctx["space"])
    assert res.first_violation is not None, "no counterexample in 80 evaluations"
    v1, v2 = ctx["design"].constraints.ref_max
    for r in res.rows:
        if r["inside"]:
            assert r["v1_max"] <= v1 and r["v2_max"] <= v2
    found = [r for r in res.rows if "assume.dw" in r["failed"].split(",")]
    assert found and all(r["margin.assume.dw"] < 0 for r in found)


@pytest.mark.parametrize("method", ["cma", "shapes", "de"])
def test_search_is_reproducible_with_its_seed(variant, method):
    ctx, base = variant
    runs = [F.search(ctx["space"].dim, F.serial_map(base), method=method, budget=16, seed=5,
                     stop_at_first=False, space=ctx["space"]) for _ in range(2)]
    assert [r["objective"] for r in runs[0].rows] == [r["objective"] for r in runs[1].rows]


def test_shape_arms_fix_the_categorical_coordinates_to_their_option(wide):
    # every (shape, plant) pair is one arm; decoding any point of an arm gives that shape and
    # plant, and moving an inactive coordinate does not change the scenario
    ctx, _ = wide
    space, design = ctx["space"], ctx["design"]
    arms = F.shape_arms(space.names, space.families, space.plants)
    assert len(arms) == len(space.families) * len(space.plants)
    rng = np.random.default_rng(1)
    seen = set()
    for label, fixed, active in arms:
        assert sorted([*fixed, *active]) == list(range(space.dim))
        x = np.full(space.dim, 0.5)
        for i, v in fixed.items():
            x[i] = v
        x[active] = rng.random(len(active))
        cand = F.decode(space, x, design)
        assert label == f"{cand.reference.kind} on {cand.plant}"
        seen.add(label)
        for i in fixed:
            if space.names[i] in ("family", "plant"):
                continue
            y = x.copy()
            y[i] = rng.random()
            other = F.decode(space, y, design)
            assert other.describe() == cand.describe(), space.names[i]
    assert len(seen) == len(arms)


@pytest.mark.parametrize("method", ["cma", "shapes"])
def test_arm_search_spends_exactly_the_budget_inside_the_unit_cube(variant, method):
    ctx, base = variant
    seen: list[list[float]] = []

    def recording(points: list[dict]) -> list[dict]:
        seen.extend([p[f"x{i}"] for i in range(ctx["space"].dim)] for p in points)
        return F.serial_map(base)(points)

    res = F.search(ctx["space"].dim, recording, method=method, budget=37, seed=3,
                   stop_at_first=False, space=ctx["space"])
    assert len(res.rows) == 37 == len(seen) and res.stopped == "budget"
    assert np.all((np.array(seen) >= 0.0) & (np.array(seen) <= 1.0))


def _check_json(path: Path, scenario: str, tmp_path: Path, capsys) -> dict:
    out = tmp_path / f"{path.stem}.json"
    code = cli.main(["check", str(path), "--scenario", scenario, "--quiet", "--json",
                     str(out)])
    capsys.readouterr()
    assert code == 1
    data = json.loads(out.read_text())
    data = data["results"][0] if "results" in data else data
    return {c["id"]: c for c in data["checks"]}


def test_cli_writes_counterexamples_that_check_fails(tmp_path, capsys):
    design = tmp_path / "variant.toml"
    design.write_text(VARIANT, encoding="utf-8")
    out = tmp_path / "out"
    code = cli.main(["falsify", str(design), "--budget", "40", "--baseline", "16",
                     "--serial", "--seed", "0", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 1, text
    files = sorted(out.glob("falsify-*.toml"))
    assert (out / "falsify-dw-1.toml") in files
    page = (out / "falsify.html").read_text()
    assert page.count("<svg") >= 2
    assert f"method = {F.DEFAULT_METHOD}" in page  # the default named, though not given
    assert list((out / "evaluations" / "points").glob("*.parquet"))
    for f in files:
        name = f.stem
        target = {"dw": "assume.dw", "assumptions": "sim.assumptions",
                  "constraints": "sim.constraints"}[name.split("-")[1]]
        checks = _check_json(f, name, tmp_path, capsys)
        cid = target if target.startswith("assume.") else f"sim.{name}.{target[4:]}"
        assert checks[cid]["status"] == "fail", checks[cid]["message"]
        # the replay is the evaluated run: its margin is the one in the file's comment
        written = float(f.read_text().split(f"# margin of {target}: ")[1].split()[0])
        assert checks[cid]["margin"] == pytest.approx(written, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize(("table", "key"), [
    ("budget = 0", "falsify.budget"),
    ('initial_s = [["-20 deg", "20 deg"], [0, 0]]', "falsify.initial_s.0"),
    ("disturbance_scale = [2, 1]", "falsify.disturbance_scale"),
    ('plants = ["model2"]', "falsify.plants"),
    ('frequency = ["0 Hz", "1 Hz"]', "falsify.frequency"),
    ("references = []", "falsify.references"),
    ('d = "2*sin(x)"', "falsify.d"),
    ("colour = 1", "falsify.colour"),
])
def test_bad_falsify_tables_exit_2_naming_the_key(tmp_path, capsys, table, key):
    f = tmp_path / "bad.toml"
    f.write_text(CERTIFIED + f"\n[falsify]\n{table}\n", encoding="utf-8")
    code = cli.main(["falsify", str(f), "--serial", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert key in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_no_reference_envelope_and_bad_targets_exit_2(tmp_path, capsys):
    f = tmp_path / "noenv.toml"
    f.write_text(CERTIFIED.replace(ENVELOPE, ""),
                 encoding="utf-8")
    assert cli.main(["falsify", str(f), "--serial", "--out", str(tmp_path / "o")]) == 2
    assert "constraints.ref_max" in capsys.readouterr().err
    g = tmp_path / "ok.toml"
    g.write_text(CERTIFIED, encoding="utf-8")
    assert cli.main(["falsify", str(g), "--serial", "--target", "sim.colour",
                     "--out", str(tmp_path / "o")]) == 2
    assert "sim.colour" in capsys.readouterr().err


def test_check_falsify_fails_the_given_assumption_with_the_file(tmp_path, capsys):
    from pamcert.cli.falsify import falsify_result

    design = tmp_path / "variant.toml"
    design.write_text(VARIANT, encoding="utf-8")
    result = pamcert.certify(pamcert.load_design(design), simulate=False)
    new = falsify_result(result, 40, out=tmp_path / "fz")
    dw = next(c for c in new.checks if c.id == "assume.dw")
    assert dw.status == "fail"
    assert "falsification, " in dw.message and str(tmp_path / "fz") in dw.message
    note = next(a for a in new.assumptions if a.name == "dw").note
    assert "falsification, " in note
    from pamcert.render.html.context import _ledger

    assert any("falsification, " in row["note"] for row in _ledger(new))


def test_cma_search_without_the_arms_respects_the_budget(variant):
    """Without the search space (no arms) CMA-ES runs over every coordinate and still stops
    at the budget."""
    ctx, base = variant
    res = F.search(ctx["space"].dim, F.serial_map(base), method="cma", budget=14, seed=2,
                   stop_at_first=False)
    assert len(res.rows) == 14 and res.stopped == "budget"


def test_cma_search_restarts_a_stopped_strategy_in_a_one_coordinate_arm():
    """A one-coordinate arm (a step's level) is where the cma package cannot rescale its step
    into the bounds: the search must run it to the budget, restarting each strategy that
    stops, and every point stays in the cube. A smooth 1-D objective with its minimum at 0.3
    is found to the strategy's tolerance."""
    seen: list[float] = []

    def quadratic(points: list[dict]) -> list[dict]:
        out = []
        for p in points:
            seen.append(p["x0"])
            f = (p["x0"] - 0.3) ** 2
            out.append({**p, "inside": True, "objective": f, "failed": ""})
        return out

    # cma reseeds numpy's legacy global generator: the caller's state must come back untouched
    np.random.seed(123)  # noqa: NPY002 - the legacy global state is what is tested
    expected = np.random.random()  # noqa: NPY002
    np.random.seed(123)  # noqa: NPY002
    res = F.search(1, quadratic, method="cma", budget=300, seed=4, stop_at_first=False)
    assert np.random.random() == expected  # noqa: NPY002
    assert len(res.rows) == 300 and res.stopped == "budget"
    assert min(seen) >= 0.0 and max(seen) <= 1.0
    assert abs(res.best()["x0"] - 0.3) < 1e-3


@pytest.mark.parametrize("method", ["de", "mc"])
def test_cli_method_option_runs_that_search(tmp_path, capsys, method):
    design = tmp_path / "variant.toml"
    design.write_text(VARIANT, encoding="utf-8")
    out = tmp_path / "out"
    cli.main(["falsify", str(design), "--method", method, "--budget", "16", "--baseline", "8",
              "--serial", "--keep-going", "--out", str(out)])
    err = capsys.readouterr().err
    assert f"falsify {method}: 16/16 evaluations" in err, err
    # Monte Carlo is the baseline itself: asked for as the method it runs once, not twice
    assert ("falsify mc: 8/8" in err) == (method != "mc"), err
    from pamcert.sweep.store import read_rows

    methods = {r["method"] for r in read_rows(out / "evaluations")}
    assert methods == ({method, "mc"} if method != "mc" else {"mc"})


def test_cli_method_cma_without_the_package_says_how_to_get_it(tmp_path, capsys,
                                                               monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "cma", None)  # what `import cma` sees when it is absent
    design = tmp_path / "variant.toml"
    design.write_text(VARIANT, encoding="utf-8")
    code = cli.main(["falsify", str(design), "--method", "cma", "--serial", "--out",
                     str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "pip install cma" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_check_option_falsify_reports_the_counterexample(tmp_path, capsys):
    design = tmp_path / "variant.toml"
    design.write_text(VARIANT, encoding="utf-8")
    out = tmp_path / "result.json"
    code = cli.main(["check", str(design), "--no-sim", "--falsify", "40", "--falsify-out",
                     str(tmp_path / "fz"), "--quiet", "--json", str(out)])
    capsys.readouterr()
    assert code == 1
    data = json.loads(out.read_text())
    dw = next(c for c in data["checks"] if c["id"] == "assume.dw")
    assert dw["status"] == "fail" and "falsify-dw-1.toml" in dw["message"]
    assert (tmp_path / "fz" / "falsify-dw-1.toml").exists()


def test_summarise_keeps_the_lowest_margin_failing_row_per_target():
    # hand-made rows: each refuted target gets its own counterexample, the row with its lowest
    # margin (not the first found, not one row for every target)
    rows = [
        {"inside": True, "failed": "assume.dw", "margin.assume.dw": -0.01,
         "margin.sim.constraints": 0.2, "describe": "a"},
        {"inside": True, "failed": "assume.dw,sim.constraints", "margin.assume.dw": -0.002,
         "margin.sim.constraints": -0.03, "describe": "b"},
        {"inside": True, "failed": "assume.dw", "margin.assume.dw": -0.05,
         "margin.sim.constraints": 0.1, "describe": "c"},
        {"inside": False, "failed": "assume.dw", "margin.assume.dw": -9.0, "describe": "out"},
        {"inside": True, "failed": "", "margin.assume.dw": 0.3, "margin.sim.constraints": 0.4,
         "margin.sim.bound": 0.5, "describe": "d"},
    ]
    res = F.SearchResult(method="shapes", rows=rows, stopped="budget", elapsed_s=0.0)
    out = F.summarise(("assume.dw", "sim.constraints", "sim.bound"), [res])
    assert {t: r["describe"] for t, r in out.found.items()} == {"assume.dw": "c",
                                                                  "sim.constraints": "b"}
    assert out.lowest["assume.dw"]["margin"] == -0.05
    assert out.lowest["sim.bound"]["margin"] == 0.5 and "sim.bound" not in out.found


def test_falsification_figure_draws_only_finite_searches():
    from pamcert.render.html.figures import falsification_figure

    assert falsification_figure([("a", [math.inf, math.inf])], label="x") is None
    svg = falsification_figure([("a", [math.inf, 0.3, 0.1]), ("b", [0.2, 0.2, -0.1])],
                               label="lowest margin")
    assert svg.startswith("<svg") and 'aria-label="lowest margin"' in svg


def test_report_falsify_adds_a_falsification_section(tmp_path, capsys):
    design = tmp_path / "variant.toml"
    design.write_text(VARIANT, encoding="utf-8")
    page, plain = tmp_path / "r.html", tmp_path / "plain.html"
    code = cli.main(["report", str(design), "--no-sim", "--falsify", "40", "--falsify-out",
                     str(tmp_path / "fz"), "-o", str(page)])
    capsys.readouterr()
    assert code == 1  # the counterexample fails assume.dw: not certified
    html = page.read_text(encoding="utf-8")
    section = html[html.index('<section id="falsification">'):]
    section = section[:section.index("</section>")]
    assert 'href="#falsification"' in html
    assert "[10°, 30°/s]" in section  # the searched envelope, from the design's ref_max
    row = section[section.index("<code>assume.dw</code>"):]
    row = row[:row.index("</tr>")]
    assert "REFUTED" in row and "falsify-dw-1.toml" in row
    assert (tmp_path / "fz" / "falsify-dw-1.toml").exists()
    assert "<svg" in section
    # every counterexample listed is a file that was written
    for name in {s.split("<")[0] for s in section.split('<td class="break mono">')[1:]}:
        if name.endswith(".toml"):
            assert (tmp_path / "fz" / name).exists(), name
    assert cli.main(["report", str(design), "--no-sim", "-o", str(plain)]) == 0
    capsys.readouterr()
    assert 'id="falsification"' not in plain.read_text(encoding="utf-8")
