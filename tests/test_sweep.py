"""Design-space sweeps and tuning (pamcert.sweep, `pamcert sweep`, `pamcert tune`) with real
components: the real certificate in every point, a real `dask scheduler` with two `dask worker`
processes (the fixture of test_sweep_engine.py), the default LocalCluster, real Parquet files,
the sweep report in headless Chromium.

Grids are tiny and certificate-only; the base is the certified example without its scenarios
(docs/derivation.md §16). Reference points, from the certificate's own checks: ω_c = 1.5 rad/s
fails terminal.sound (tracking pole 0.985: the terminal iteration empties the set), ω_c = 220
rad/s fails model.stability (1 − Tω_c = −1.2, outside the unit circle), ω_o = 250 rad/s fails
model.stability (ESO poles outside the unit circle), ω_c = 10.5, ω_o = 40 certifies.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLES, ROOT
from test_report_browser import CHROMIUM_ARGS, chromium_path, missing
from test_sweep_engine import dask_cluster, no_leaked_processes  # noqa: F401 (fixtures)

from pamcert.cli import main
from pamcert.errors import DesignFileError
from pamcert.sweep import driver, engine, store
from pamcert.sweep.evaluate import evaluate_point, input_variation
from pamcert.sweep.points import apply_overrides, grid_points
from pamcert.sweep.report import pareto_front, render_sweep_html
from pamcert.sweep.spec import load_sweep, parse_axis_option, parse_sweep_text

# the base of the test sweeps: the q-only reference design of docs/derivation.md (fixed; the
# shipped example evolves), its gains written as bandwidths (ω_c = 10.5, ω_o = 40 rad/s)
SWEEP_BASE = re.sub(
    r"\[gains\]\n(?:.*\n)*?(?=\n\[)", '[gains]\nomega_c = "10.5 rad/s"\nomega_o = "40 rad/s"\n',
    (ROOT / "tests" / "data" / "reference_q_only.toml").read_text().split("[[scenario]]")[0]
).replace("R = 0.5\n", "R = [0.5, 50, 50, 50]\n")  # weight 0.5 on l: the real loop chatters

GRID4 = {"gains.omega_c": [1.5, 10.5, 150, 220], "gains.omega_o": [5, 40, 150, 250]}


@pytest.fixture
def base_file(tmp_path) -> Path:
    f = tmp_path / "base.toml"
    f.write_text(SWEEP_BASE, encoding="utf-8")
    return f


def spec_text(base: Path, axes: dict, extra: str = "") -> str:
    out = f'base = "{base.name}"\n{extra}'
    for key, values in axes.items():
        out += f'\n[[axis]]\nkey = "{key}"\nvalues = {values!r}\n'
    return out


def write_spec(folder: Path, base: Path, axes: dict, extra: str = "") -> Path:
    f = folder / "spec.toml"
    f.write_text(spec_text(base, axes, extra), encoding="utf-8")
    return f


def comparable(row: dict) -> dict:
    """A row without what legitimately differs between runs (times, engine bookkeeping)."""
    drop = {"eval_s", "certify_s", "point_hash", "base_key", "overrides", "status", "error"}
    return {k: v for k, v in row.items() if k not in drop}


def assert_rows_equal(stored: dict, local: dict) -> None:
    """A stored row equals an in-process row; the dataset's columns are the union over all
    points, so a column the point does not have is null in its stored row."""
    assert local.keys() <= stored.keys(), set(local) - set(stored)
    assert all(stored[k] is None for k in stored.keys() - local.keys())
    a, b = stored, local
    for k in b:
        if isinstance(a[k], float) and isinstance(b[k], float):
            np.testing.assert_allclose(a[k], b[k], rtol=1e-9, atol=1e-300, err_msg=k)
        else:
            assert a[k] == b[k], k


# ------------------------------------------------------------------------- sweep file


def test_spec_ranges_values_and_filters(tmp_path, base_file):
    spec = parse_sweep_text(
        f'base = "{base_file.name}"\n'
        '[[axis]]\nkey = "gains.omega_c"\nstart = 1\nstop = 100\nnum = 3\nscale = "log"\n'
        'unit = "rad/s"\n'
        '[[axis]]\nkey = "gains.omega_o"\nvalues = [5, 20, 40]\n'
        '[[filter]]\nleft = "gains.omega_o"\nop = ">="\nright = "gains.omega_c"\nscale = 2\n',
        path=str(tmp_path / "s.toml"))
    assert spec.base == base_file and spec.size == 9
    np.testing.assert_allclose(spec.axes[0].values, [1.0, 10.0, 100.0], rtol=1e-12)
    pts = list(grid_points(spec))
    # omega_o >= 2 omega_c keeps (1; 5, 20, 40) and (10; 20, 40), drops all of omega_c = 100
    assert pts == [{"gains.omega_c": "1 rad/s", "gains.omega_o": 5},
                   {"gains.omega_c": "1 rad/s", "gains.omega_o": 20},
                   {"gains.omega_c": "1 rad/s", "gains.omega_o": 40},
                   {"gains.omega_c": "10 rad/s", "gains.omega_o": 20},
                   {"gains.omega_c": "10 rad/s", "gains.omega_o": 40}]


@pytest.mark.parametrize("text, key, words", [
    ('[[axis]]\nkey = "gains.omega_c"\nvalues = [1]\n', "base", "path of the base design"),
    ('base = "b.toml"\n', "axis", "at least one"),
    ('base = "b.toml"\n[[axis]]\nkey = "x"\nvalues = [1]\nstart = 1\n', "axis.0",
     "exactly one"),
    ('base = "b.toml"\n[[axis]]\nkey = "x"\nstart = 1\nstop = 2\n', "axis.0", "missing num"),
    ('base = "b.toml"\n[[axis]]\nkey = "x"\nstart = 0\nstop = 2\nnum = 3\nscale = "log"\n',
     "axis.0.start", "log axis"),
    ('base = "b.toml"\nsimulate = "yes"\n[[axis]]\nkey = "x"\nvalues = [1]\n', "simulate",
     "true or false"),
    ('base = "b.toml"\n[[axis]]\nkey = "x"\nvalues = [1]\n[[filter]]\nleft = "y"\nop = ">"\n'
     'right = 1\n', "filter.0.left", "key of an axis"),
    ('base = "b.toml"\nbogus = 1\n[[axis]]\nkey = "x"\nvalues = [1]\n', "bogus",
     "unknown key"),
])
def test_spec_errors_name_the_key(text, key, words):
    with pytest.raises(DesignFileError) as ei:
        parse_sweep_text(text, path="s.toml")
    assert ei.value.key == key and words in str(ei.value) and "s.toml" in str(ei.value)


def test_axis_option_shorthand():
    a = parse_axis_option("gains.omega_c=5:40:36")
    assert a.key == "gains.omega_c" and len(a.values) == 36
    np.testing.assert_allclose([a.values[0], a.values[1], a.values[-1]], [5, 6, 40], rtol=1e-12)
    np.testing.assert_allclose(parse_axis_option("x=1:100:3:log").values, [1, 10, 100],
                               rtol=1e-12)
    assert parse_axis_option("mpc.horizon=3,5,8").values == (3, 5, 8)
    for bad in ("gains.omega_c", "=1:2:3", "x=1:2", "x=1:2:z", "x=0:2:3:log"):
        with pytest.raises(DesignFileError, match="--axis"):
            parse_axis_option(bad)


def test_overrides_switch_the_gain_form_and_index_lists():
    data = tomllib.loads(SWEEP_BASE)
    out = apply_overrides(data, {"gains.k": [70, 10], "constraints.r_max.1": "60 deg/s"})
    assert out["gains"] == {"k": [70, 10], "omega_o": "40 rad/s"}
    assert out["constraints"]["r_max"] == ["20 deg", "60 deg/s"]
    assert data["gains"]["omega_c"] == "10.5 rad/s"  # the base is untouched
    with pytest.raises(DesignFileError, match="list index"):
        apply_overrides(data, {"constraints.r_max.5": 1})
    with pytest.raises(DesignFileError, match="not a table"):
        apply_overrides(data, {"sampling.T.x": 1})


def test_input_variation_by_hand():
    t = np.arange(6) * 0.1
    u = np.array([0.0, 2.0, 2.0, -1.0, -1.0, 0.0])
    tv, du = input_variation(t, u, after=0.2)  # |Δu| from t = 0.2: 3 + 0 + 1 over 0.3 s
    np.testing.assert_allclose(tv, 4 / 0.3, rtol=1e-12)
    assert du == 3.0


def test_pareto_front_by_hand():
    pts = [(0.7, 10.0), (0.8, 20.0), (0.6, 5.0), (0.6, 30.0), (0.8, 25.0)]
    assert sorted(pareto_front(pts)) == [0, 1, 2]


# ---------------------------------------------------------------------- through the engine


def test_invalid_points_become_error_rows(tmp_path, base_file):
    base, _, key = driver.base_of(base_file)
    points = [{"sampling.T": "-1 ms"}, {"mpc.bogus": 1}, {"gains.omega_c": 10.5}]
    res = driver.run_points(base, key, points, tmp_path / "d", serial=True)
    assert (res.computed, res.errors) == (3, 2)
    rows = {r["overrides"]: r for r in store.read_rows(tmp_path / "d")}
    bad_t = rows[engine.canonical_json(points[0])]
    assert bad_t["status"] == "error" and "sampling.T: must be > 0" in bad_t["error"]
    assert "DesignFileError" in bad_t["error"]
    assert "mpc.bogus" in rows[engine.canonical_json(points[1])]["error"]
    ok = rows[engine.canonical_json(points[2])]
    assert ok["status"] == "ok" and ok["verdict"] == "certified"


def test_scheduler_sweep_equals_an_in_process_loop(dask_cluster, tmp_path, base_file):  # noqa: F811
    addr, _ = dask_cluster
    spec = write_spec(tmp_path, base_file, GRID4)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--scheduler", addr, "--out", str(out)]) == 0
    rows = store.read_rows(out)
    assert len(rows) == 16 and len({r["point_hash"] for r in rows}) == 16
    data = tomllib.loads(SWEEP_BASE)
    base = {"design": data, "name": "certified", "simulate": False, "scenario": None,
            "qp_solver": "daqp"}
    by = {(r["gains.omega_c"], r["gains.omega_o"]): r for r in rows}
    verdicts = {}
    for wc in GRID4["gains.omega_c"]:
        for wo in GRID4["gains.omega_o"]:
            local = evaluate_point(base, {"gains.omega_c": wc, "gains.omega_o": wo})
            assert_rows_equal(comparable(by[(wc, wo)]), comparable(
                {**local, "gains.omega_c": wc, "gains.omega_o": wo}))
            verdicts[(wc, wo)] = (local["verdict"], local["first_failing"])
    assert verdicts[(10.5, 40)] == ("certified", None)
    assert verdicts[(1.5, 40)] == ("not_certified", "terminal.sound")
    assert verdicts[(220, 40)] == ("not_certified", "model.stability")
    assert verdicts[(10.5, 250)] == ("not_certified", "model.stability")
    html = (out / "sweep.html").read_text(encoding="utf-8")
    assert html.count('class="heatmap"') >= 4 and "Table 2" in html and "Table 3" in html


def test_default_local_cluster_resume_and_csv(tmp_path, base_file, capsys):
    # three designs that certify on the base (its local bound meets the requirement)
    # (ω_c = 15 does not: its real sampled loop has |z| = 1.012, sampled.stability fails)
    spec = write_spec(tmp_path, base_file, {"gains.omega_c": [8, 9, 10.5],
                                            "gains.omega_o": [40]})
    out = tmp_path / "out"
    # interrupted after its first chunk (one point per chunk, in process) ...
    base, _, key = driver.base_of(base_file)
    sp = load_sweep(spec)
    calls = []

    def stop_after_one(p):
        calls.append(p)
        raise KeyboardInterrupt

    with pytest.raises(engine.SweepInterrupted) as ei:
        driver.run_points(base, key, list(grid_points(sp)), out, serial=True,
                          chunking=engine.Chunking(size=1), progress=stop_after_one)
    assert ei.value.result.computed == 1 and len(store.read_rows(out)) == 1
    # ... then the default path (LocalCluster, 2 workers) computes only the two missing points
    capsys.readouterr()
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2", "--export",
                 "csv"]) == 0
    err = capsys.readouterr().err
    assert "computed 2 points (1 already stored, 0 invalid)" in err and "on 2 workers" in err
    rows = store.read_rows(out)
    assert len(rows) == 3 and len({r["point_hash"] for r in rows}) == 3
    assert all(r["verdict"] == "certified" for r in rows)
    csv = (out / "sweep.csv").read_text().splitlines()
    assert len(csv) == 4 and "margin.terminal.sound" in csv[0]
    # a third run finds everything stored; --no-resume recomputes (and replaces) all
    assert main(["sweep", str(spec), "--out", str(out), "--serial"]) == 0
    assert "computed 0 points (3 already stored" in capsys.readouterr().err
    assert main(["sweep", str(spec), "--out", str(out), "--serial", "--no-resume"]) == 0
    assert "computed 3 points (0 already stored" in capsys.readouterr().err
    assert len(store.read_rows(out)) == 3


def test_ctrl_c_keeps_finished_chunks_and_the_rerun_computes_only_the_rest(tmp_path,
                                                                          base_file):
    # a real SIGINT to the process group, as a terminal sends it, during a LocalCluster sweep
    import os
    import signal
    import subprocess
    import sys
    import time

    spec = write_spec(tmp_path, base_file, {"gains.omega_c": [4, 6, 8, 10.5, 14, 20],
                                            "gains.omega_o": [30, 40]})
    out = tmp_path / "out"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).parents[1]),
                                                      env.get("PYTHONPATH")]))
    proc = subprocess.Popen([sys.executable, "-m", "pamcert", "sweep", str(spec), "--out",
                             str(out), "--workers", "2"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            # a test run started in the background (`cmd &`) ignores SIGINT,
                            # and children inherit that: give the sweep the default handling
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120  # a guard against a hang, not a speed limit
        while not list((out / "points").glob("part-*.parquet")):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if proc.returncode == 0:  # the sweep finished before the signal arrived: nothing to test
        pytest.fail(f"the sweep finished before Ctrl-C; make the grid larger\n{stderr}")
    assert proc.returncode == 130, stderr
    assert "interrupted: kept" in stderr and "Traceback" not in stderr
    kept = store.read_rows(out)
    assert 1 <= len(kept) < 12 and len({r["point_hash"] for r in kept}) == len(kept)
    assert (out / "sweep.html").exists()  # the map of what finished
    assert main(["sweep", str(spec), "--out", str(out), "--serial"]) == 0
    rows = store.read_rows(out)
    assert len(rows) == 12 and len({r["point_hash"] for r in rows}) == 12


def test_cli_axis_shorthand_on_a_design_file(tmp_path, base_file, capsys):
    out = tmp_path / "o"
    assert main(["sweep", str(base_file), "--axis", "gains.omega_c=1.5,10.5", "--serial",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 points: 1 certified, 1 not certified, 0 invalid designs" in text
    assert "certified region: gains.omega_c 10.5 .. 10.5" in text
    assert "first failing check outside it: terminal.sound (1)" in text
    assert main(["sweep", str(base_file), "--serial"]) == 2  # a design needs --axis
    assert "--axis" in capsys.readouterr().err


# --------------------------------------------------------------------------------- tune


def test_tune_room_is_certified_and_beats_every_grid_point(tmp_path, base_file, capsys):
    out, data = tmp_path / "tuned.toml", tmp_path / "data"
    code = main(["tune", str(base_file), "--objective", "room", "--grid", "3", "--rounds",
                 "2", "--range", "omega_c=8:30", "--range", "omega_o=30:80", "--serial",
                 "--data", str(data), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    tuned = out.read_text()
    assert tuned.startswith("# Tuned by `pamcert tune") and re.search(
        r'^omega_c = "[0-9.]+ rad/s"$', tuned, re.M)
    assert main(["check", str(out), "--no-sim"]) == 0
    capsys.readouterr()
    row = evaluate_point({"design": tomllib.loads(tuned), "name": "t", "simulate": False},
                         {})
    rows = [r for r in store.read_rows(data) if r["status"] == "ok"]
    grid = [r for r in rows if r["verdict"] == "certified"]
    assert len(rows) >= 10 and grid  # 3 x 3 grid + the base + search moves
    assert row["verdict"] == "certified"
    assert row["room_min"] >= max(r["room_min"] for r in grid) - 1e-12
    assert "before" in text and "after" in text and "room_min" in text


def test_tune_with_an_empty_region_says_so_and_writes_nothing(tmp_path, base_file, capsys):
    out = tmp_path / "tuned.toml"
    code = main(["tune", str(base_file), "--objective", "room", "--over", "omega_c",
                 "--grid", "2", "--range", "omega_c=1:1.5", "--serial", "--data",
                 str(tmp_path / "d"), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 1 and not out.exists()
    assert "certified region is empty on gains.omega_c" in text
    assert "closest point: gains.omega_c = 1.5" in text and "fails terminal.sound" in text


def test_tune_keeps_its_dataset_beside_the_output_not_in_the_current_directory(
        tmp_path, base_file, capsys, monkeypatch):
    work, out_dir = tmp_path / "cwd", tmp_path / "designs"
    work.mkdir()
    out_dir.mkdir()
    monkeypatch.chdir(work)
    code = main(["tune", str(base_file), "--objective", "room", "--over", "omega_c",
                 "--grid", "2", "--range", "omega_c=1:1.5", "--serial", "--out",
                 str(out_dir / "tuned.toml")])
    capsys.readouterr()
    assert code == 1  # the empty region: what matters here is where the dataset went
    assert list(work.iterdir()) == []
    datasets = list((out_dir / ".pamcert-tune").iterdir())
    assert len(datasets) == 1 and datasets[0].name.endswith("-room")
    assert store.read_rows(datasets[0])


# ------------------------------------------------------------------------------ report


def test_shipped_sweep_file_is_valid():
    spec = load_sweep(EXAMPLES / "sweep_bandwidth.toml")
    assert spec.base == EXAMPLES / "certified.toml" and spec.size == 144
    assert not spec.simulate
    np.testing.assert_allclose([spec.axes[0].values[0], spec.axes[0].values[-1]], [1, 250])


@pytest.mark.browser
def test_sweep_report_in_headless_chromium(tmp_path, base_file):
    base, design, key = driver.base_of(base_file)
    spec = load_sweep(write_spec(tmp_path, base_file, {"gains.omega_c": [1.5, 10.5, 220],
                                                      "gains.omega_o": [40, 250]}))
    pts = list(grid_points(spec))
    driver.run_points(base, key, pts, tmp_path / "d", serial=True)
    rows = store.read_rows(tmp_path / "d")
    html = render_sweep_html(spec, rows, design)
    assert "<script" not in html and not re.search(r"(src|href)\s*=\s*[\"']?https?:", html)
    page_file = tmp_path / "sweep.html"
    page_file.write_text(html, encoding="utf-8")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:  # pragma: no cover
        missing("the browser test needs the `playwright` Python package")
    seen: dict = {"errors": [], "blocked": []}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})

            def route(r) -> None:
                if r.request.url.startswith("file://"):
                    r.continue_()
                else:
                    seen["blocked"].append(r.request.url)
                    r.abort()

            page.route("**/*", route)
            page.on("console", lambda m: seen["errors"].append(m.text)
                    if m.type == "error" else None)
            page.on("pageerror", lambda e: seen["errors"].append(str(e)))
            page.goto(page_file.resolve().as_uri(), wait_until="load")
            boxes = page.eval_on_selector_all(
                "svg.heatmap", "els => els.map(s => { const b = s.getBoundingClientRect(); "
                "return {w: b.width, h: b.height, cells: s.querySelectorAll('rect').length, "
                "marks: s.querySelectorAll('g.mark').length}; })")
            legends = page.locator("div.legend").count()
            pareto = page.locator("svg.pareto circle").count()
            title = page.title()
            page.screenshot(path=str(tmp_path / "sweep.png"), full_page=True)
        finally:
            browser.close()
    assert not seen["errors"] and not seen["blocked"]
    assert title == f"pamcert sweep {spec.name}"
    assert len(boxes) >= 4 and all(b["w"] >= 480 and b["h"] > 50 for b in boxes)
    assert all(b["cells"] == 6 for b in boxes)  # 3 x 2 points, one cell each
    assert all(b["marks"] == 3 for b in boxes)  # the base, Table 2, Table 3
    assert legends >= len(boxes) and pareto >= 1
    assert not math.isnan(float(boxes[0]["w"]))


def test_rows_carry_the_local_bound_of_both_levels():
    # the "bound" objective ranks by the settled-step local bound (docs/derivation.md §15): the
    # row must carry the stage's numbers, not a placeholder
    from pamcert import certify, parse_design
    from pamcert.sweep.evaluate import certificate_row

    result = certify(parse_design(SWEEP_BASE, name="base.toml"), simulate=False)
    row = certificate_row(result)
    assert row["local_bound"] == result.local_bound.bound("theta-v1", "q_ss") > 0
    assert row["local_bound_moving"] == result.local_bound.bound("theta-v1", "q_max")
    assert row["local_bound"] < row["local_bound_moving"]
