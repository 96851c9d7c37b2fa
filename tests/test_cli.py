"""The command line: exit codes, bad input, many files, formats, outputs.

Most tests call :func:`pamcert.cli.app.main` in-process (fast); a few run ``python -m pamcert`` in
a subprocess to see exactly what a user sees. Where only the CLI's bookkeeping is under test,
``pamcert.pipeline.certify`` is replaced by a stand-in that returns hand-built results.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import CERTIFIED_CORE, EXAMPLES
from hypothesis import given, settings
from hypothesis import strategies as st

import pamcert.pipeline
from pamcert import __version__, cli
from pamcert.checks import Check
from pamcert.design.loader import EXAMPLE_DESIGN, load_design
from pamcert.model import build_model
from pamcert.render.github import annotation
from pamcert.result import CertificationResult

TABLE2 = (EXAMPLES / "paper_table2.toml").read_text()
PY = sys.executable


def run(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def pamcert_subprocess(*argv, cwd=None, timeout=300):
    return subprocess.run([PY, "-m", "pamcert", *map(str, argv)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def design_text(name: str, **replacements: str) -> str:
    text = TABLE2.replace('name = "paper-table2"', f'name = "{name}"')
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def write(tmp_path: Path, filename: str, text: str) -> Path:
    p = tmp_path / filename
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def line_of(text: str, start: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if ln.startswith(start))


# ----------------------------------------------------------------------------------------
# Bad input: exit 2, one line naming the key, no traceback
# ----------------------------------------------------------------------------------------

BAD_INPUTS = {
    # case: (text or None, key the message must name, extra text the message must contain)
    "malformed TOML": ("schema = 1\n[plant\nR = 1\n", None, "TOML syntax error"),
    "unknown key": (TABLE2.replace("[sampling]\n", "[sampling]\nTT = 1\n"), "sampling.TT",
                    "unknown key"),
    "missing key": (TABLE2.replace("u_max = 1000\n", ""), "constraints.u_max", "missing"),
    "wrong dimension": (TABLE2.replace('s2_max = "30 deg/s"', 's2_max = "30 deg"'),
                        "constraints.s2_max", "angular rate"),
    "NaN": (TABLE2.replace('T = "10 ms"', "T = nan"), "sampling.T", ""),
    "inf": (TABLE2.replace("u_max = 1000", "u_max = inf"), "constraints.u_max", ""),
    "T <= 0": (TABLE2.replace('T = "10 ms"', 'T = "0 ms"'), "sampling.T", ""),
    "N not an integer": (TABLE2.replace("N = 8", "N = 8.5"), "plant.N", "integer"),
    "horizon < 1": (TABLE2.replace("horizon = 5", "horizon = 0"), "mpc.horizon", ""),
    "Q wrong size": (TABLE2.replace("Q = 1  ", "Q = [1, 1, 1]  "), "mpc.Q", ""),
    "Q not positive definite": (TABLE2.replace("Q = 1  ", "Q = -1  "), "mpc.Q", ""),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_design_exit_2_names_key(case, tmp_path, capsys):
    text, key, needle = BAD_INPUTS[case]
    assert text != TABLE2
    f = write(tmp_path, "gains.toml", text)
    code, out, err = run(["check", f, "--no-sim"], capsys)
    assert code == 2
    assert "Traceback" not in err and out == ""
    assert len(err.strip().splitlines()) == 1, err  # one line
    assert err.startswith(f"error: {f}")
    if key:
        assert key in err
    assert needle in err
    if case == "malformed TOML":
        assert f"{f}:2:" in err  # line (and column) of the syntax error


def test_file_problems_exit_2(tmp_path, capsys):
    big = write(tmp_path, "big.toml", "# " + "x" * (1024 * 1024) + "\n")
    notdir = write(tmp_path, "plain.toml", TABLE2)
    cases = {
        "missing": (tmp_path / "nope.toml", "no such file"),
        "directory": (tmp_path, "is a directory"),
        "oversized": (big, "1 MiB"),
        "unreadable": (notdir / "x.toml", "cannot read"),  # ENOTDIR (root can read 0o000)
    }
    for name, (path, needle) in cases.items():
        code, out, err = run(["check", path], capsys)
        assert code == 2, name
        assert needle in err and "Traceback" not in err, (name, err)
        assert len(err.strip().splitlines()) == 1, (name, err)


def test_bad_input_in_subprocess_and_debug_traceback(tmp_path):
    f = write(tmp_path, "g.toml", TABLE2.replace('s2_max = "30 deg/s"', 's2_max = "30 deg"'))
    p = pamcert_subprocess("check", f)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "constraints.s2_max" in p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""
    for argv in (("--debug", "check", f), ("check", f, "--debug")):
        p = pamcert_subprocess(*argv)
        assert p.returncode != 0
        assert "Traceback (most recent call last)" in p.stderr
        assert "DesignFileError" in p.stderr


def test_unusable_arguments_exit_2(tmp_path, capsys):
    f = write(tmp_path, "g.toml", TABLE2)
    with pytest.raises(SystemExit) as e:
        cli.main(["check"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        cli.main(["check", str(f), "--format", "xml"])
    assert e.value.code == 2
    code, out, err = run(["check", f, "--jobs", "0"], capsys)
    assert code == 2 and "--jobs" in err
    assert cli.main([]) == 2  # no command: help, exit 2


def test_internal_error_message_no_traceback(tmp_path, capsys, monkeypatch):
    def broken(*a, **k):
        raise ZeroDivisionError("division by zero in a stage")

    monkeypatch.setattr(pamcert, "certify", broken)
    f = write(tmp_path, "g.toml", TABLE2)
    code, out, err = run(["check", f], capsys)
    assert code == 2
    assert "internal error: ZeroDivisionError: division by zero" in err
    assert "Traceback" not in err
    with pytest.raises(ZeroDivisionError):
        cli.main(["--debug", "check", str(f)])


# ----------------------------------------------------------------------------------------
# init, --version, --help
# ----------------------------------------------------------------------------------------


def test_init_refuses_to_overwrite(tmp_path, capsys):
    f = tmp_path / "gains.toml"
    code, out, _ = run(["init", f], capsys)
    assert code == 0 and f.read_text() == EXAMPLE_DESIGN
    assert load_design(f).name  # the example is a valid design
    f.write_text("mine")
    code, _, err = run(["init", f], capsys)
    assert code == 2 and "--force" in err and f.read_text() == "mine"
    code, _, _ = run(["init", f, "--force"], capsys)
    assert code == 0 and f.read_text() == EXAMPLE_DESIGN


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"pamcert {__version__}"


def test_help_imports_nothing_heavy():
    code = textwrap.dedent("""
        import sys, contextlib, io
        from pamcert.cli.app import main
        for argv in (["--help"], ["check", "--help"], ["diff", "--help"]):
            with contextlib.redirect_stdout(io.StringIO()) as out:
                try:
                    main(argv)
                except SystemExit as e:
                    assert e.code == 0, e.code
            assert "example" in out.getvalue(), argv
        heavy = [m for m in ("numpy", "cvxpy", "scipy", "pydantic", "matplotlib", "control")
                 if m in sys.modules]
        print(",".join(heavy) or "none")
    """)
    p = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "none"
    # the same through the real entry point, with -X importtime
    p = subprocess.run([PY, "-X", "importtime", "-m", "pamcert", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "pamcert diff" in p.stdout
    imported = {ln.split("|")[-1].strip() for ln in p.stderr.splitlines() if "|" in ln}
    assert "pamcert.cli.app" in imported
    assert not imported & {"numpy", "cvxpy"}


# ----------------------------------------------------------------------------------------
# The real pipeline: JSON schema 1, several files, --jobs
# ----------------------------------------------------------------------------------------


def test_check_table2_json_schema_1(tmp_path, capsys):
    out_json = tmp_path / "out.json"
    code, out, err = run(["check", EXAMPLES / "paper_table2.toml", "--json", out_json,
                          "--no-sim"], capsys)
    data = json.loads(out_json.read_text())
    assert code == (0 if data["verdict"] == "certified" else 1)
    assert {"schema", "pamcert_version", "design", "verdict", "checks", "model", "lmi",
            "paper_vs_derivation"} <= set(data)
    assert data["schema"] == 1 and data["pamcert_version"] == __version__
    assert set(data["design"]) == {"name", "path", "sha256", "gains"}
    assert data["design"]["gains"] == {"k": [70.0, 10.0], "beta": [150.0, 550.0, 100.0],
                                       "omega_c": None, "omega_o": None}
    assert data["verdict"] in ("certified", "not_certified", "inconclusive")
    for c in data["checks"]:
        assert {"id", "status", "margin", "message"} <= set(c)
        assert c["status"] in ("pass", "fail", "warn", "inconclusive", "skip")
    assert {"b0", "b1", "kw", "w_max_model", "spectral_radius", "tracking_poles",
            "eso_poles", "A_zeta"} <= set(data["model"])
    assert {"method", "solver_status", "delta", "P", "lambda_max_P", "lambda_min_P",
            "max_eig_residual", "exact_verified"} <= set(data["lmi"])
    lmi_exact = next(c for c in data["checks"] if c["id"] == "lmi.exact")
    assert lmi_exact["status"] == "pass"  # the exact proof carries the certificate


def comparable(x):
    """A JSON result without what depends on the clock (timings, provenance, "14 ms")."""
    import re

    if isinstance(x, dict):
        return {k: comparable(v) for k, v in x.items()
                if k not in ("timings", "provenance") and "time" not in k}
    if isinstance(x, list):
        return [comparable(v) for v in x]
    if isinstance(x, str):
        return re.sub(r"[0-9.]+ m?s\b", "<time>", x)
    return x


def test_jobs_parallel_gives_the_same_results(tmp_path, capsys):
    files = [write(tmp_path, "a.toml", design_text("a")),
             write(tmp_path, "b.toml", design_text("b", **{"k = [70, 10]": "k = [130, 10]"}))]
    code1, out1, _ = run(["check", *files, "--no-sim", "--format", "json"], capsys)
    code2, out2, err2 = run(["check", *files, "--no-sim", "--format", "json", "--jobs", "2"],
                            capsys)
    assert code1 == code2 and code1 in (0, 1), err2
    d1, d2 = json.loads(out1), json.loads(out2)
    assert [comparable(d) for d in d1["designs"]] == [comparable(d) for d in d2["designs"]]
    assert [d["design"]["name"] for d in d2["designs"]] == ["a", "b"]  # input order


SCENARIO = """
[[scenario]]
name = "step"
duration = "1 s"
plant = "model1"
reference = { kind = "step", value = "5 deg" }
controllers = ["rh-eso-mpc", "pd"]
pd = { kp = 100, kd = 2 }
"""


def test_results_pickle(tmp_path):
    """--jobs sends results between processes: a real result, simulation included, must
    survive pickling."""
    import pickle

    d = load_design(write(tmp_path, "a.toml", CERTIFIED_CORE + SCENARIO))
    r = pamcert.pipeline.certify(d)
    assert r.simulation is not None
    r2 = pickle.loads(pickle.dumps(r))
    assert comparable(r2.to_dict(include_trajectories=True)) == comparable(
        r.to_dict(include_trajectories=True))


# ----------------------------------------------------------------------------------------
# Many files, exit code = worst, formats (stand-in pipeline: fast and exact)
# ----------------------------------------------------------------------------------------

OUTCOMES = {
    "good": [Check("model.stability", "pass", 0.01, "rho = 0.99 < 1", key="gains"),
             Check("lmi.exact", "pass", 0.5, "proved", key="gains.k")],
    "weak": [Check("model.stability", "pass", 0.01, "rho = 0.99 < 1", key="gains"),
             Check("lmi.exact", "fail", -0.5, "S not PD: reduce k1, now 70", key="gains.k"),
             Check("bound.informative", "warn", -1.0, "vacuous, 100% over",
                   key="requirements.tracking_error_max")],
    "unsure": [Check("lmi.exact", "inconclusive", None, "solver inaccurate",
                     key="gains.beta")],
}


@pytest.fixture
def stand_in(monkeypatch):
    calls = []

    def certify(design, *, simulate=True, scenario=None, jobs=1, progress=None,
                qp_solver="clarabel", max_sim_steps=None, max_sim_seconds=None):
        calls.append((design.name, simulate, jobs))
        # a stand-in for a full run: the design's scenarios count as run only when simulated
        shown = design if not simulate else dataclasses.replace(design, scenarios=(),
                                                                monte_carlo=None)
        return CertificationResult(design=shown, checks=tuple(OUTCOMES[design.name]),
                                   model=build_model(design), timings={"model": 0.1})

    monkeypatch.setattr(pamcert, "certify", certify)
    return calls


@pytest.fixture
def files(tmp_path):
    return {name: write(tmp_path, f"{name}.toml", design_text(name)) for name in OUTCOMES}


@pytest.mark.parametrize(("names", "expected"), [
    (["good"], 0), (["weak"], 1), (["unsure"], 1), (["good", "weak"], 1),
    (["good", "good"], 0), (["good", "BAD", "weak"], 2), (["BAD"], 2),
])
@pytest.mark.parametrize("fmt", ["text", "json", "github"])
def test_exit_code_is_the_worst_and_format_free(names, expected, fmt, files, tmp_path,
                                                stand_in, capsys):
    bad = write(tmp_path, "BAD.toml", TABLE2.replace("N = 8", "N = 8.5"))
    paths = [bad if n == "BAD" else files[n] for n in names]
    code, out, err = run(["check", *paths, "--format", fmt], capsys)
    assert code == expected
    assert [c[0] for c in stand_in] == [n for n in names if n != "BAD"]  # others still run


def test_many_files_text_summary(files, tmp_path, stand_in, capsys):
    bad = write(tmp_path, "bad.toml", TABLE2.replace("N = 8", "N = 8.5"))
    paths = [files["good"], bad, files["weak"], files["unsure"]]
    code, out, err = run(["check", *paths, "-q"], capsys)
    assert code == 2
    lines = out.strip().splitlines()
    assert lines[0].startswith('CERTIFIED  design "good"')
    assert lines[1].startswith(f"BAD INPUT  {bad}:{line_of(TABLE2, 'N = ')}: plant.N:")
    assert lines[2].startswith('NOT CERTIFIED  design "weak"') and "failed: lmi.exact" in lines[2]
    assert lines[3].startswith('INCONCLUSIVE  design "unsure"')
    assert lines[4] == ("1 of 4 designs certified (1 not certified, 1 inconclusive, "
                        "1 with errors)")
    assert f"error: {bad}" in err and "plant.N" in err
    # without -q: the full report of each design, then the summary
    code, out, _ = run(["check", files["good"], files["weak"]], capsys)
    assert out.count("STATUS") == 2 and out.rstrip().endswith("1 of 2 designs certified "
                                                              "(1 not certified)")


def test_jobs_means_monte_carlo_workers_for_one_design(files, stand_in, capsys):
    run(["check", files["good"], "--jobs", "3", "--no-sim"], capsys)
    assert stand_in == [("good", False, 3)]


def test_json_stdout_and_files(files, tmp_path, stand_in, capsys):
    bad = write(tmp_path, "bad.toml", "schema = 1\n[plant\n")
    out_json = tmp_path / "out" / "all.json"
    jdir = tmp_path / "per-design"
    code, out, err = run(["check", files["good"], bad, files["weak"], "--format", "json",
                          "--json", out_json, "--json-dir", jdir], capsys)
    assert code == 2
    payload = json.loads(out)
    assert json.loads(out_json.read_text()) == payload
    assert payload["exit_code"] == 2
    assert [d["design"]["name"] for d in payload["designs"]] == ["good", "weak"]
    (e,) = payload["errors"]
    assert e["path"] == str(bad) and e["kind"] == "bad_input" and e["line"] == 2
    assert sorted(os.listdir(jdir)) == ["bad.json", "good.json", "weak.json"]
    assert json.loads((jdir / "good.json").read_text())["verdict"] == "certified"
    assert json.loads((jdir / "bad.json").read_text())["error"]["path"] == str(bad)
    # one design: --json is the plain schema-1 result object
    code, out, _ = run(["check", files["good"], "--json", out_json], capsys)
    assert json.loads(out_json.read_text())["design"]["name"] == "good"


def test_json_dir_names_when_stems_collide(tmp_path, stand_in, capsys):
    a = write(tmp_path, "x/good.toml", design_text("good"))
    b = write(tmp_path, "y/good.toml", design_text("good"))
    jdir = tmp_path / "j"
    code, _, err = run(["check", a, b, "--json-dir", jdir], capsys)
    assert code == 0, err
    names = sorted(os.listdir(jdir))
    assert len(names) == 2 and all(n.endswith("__good.json") for n in names)
    assert names[0] != names[1]


# GitHub's own parser of workflow commands (runner ActionCommand), written from its rules
def parse_command(line: str):
    assert line.startswith("::")
    end = line.index("::", 2)
    head, message = line[2:end], line[end + 2:]
    name, _, props = head.partition(" ")
    unprop = {}
    for kv in props.split(",") if props else []:
        k, _, v = kv.partition("=")
        unprop[k] = (v.replace("%0D", "\r").replace("%0A", "\n").replace("%3A", ":")
                     .replace("%2C", ",").replace("%25", "%"))
    message = message.replace("%0D", "\r").replace("%0A", "\n").replace("%25", "%")
    return name, unprop, message


def test_github_annotations_point_at_key_lines(files, stand_in, capsys):
    code, out, err = run(["check", files["weak"], files["good"], "--format", "github"],
                         capsys)
    assert code == 1
    cmds = [parse_command(ln) for ln in out.splitlines() if ln.startswith("::")]
    assert [(n, p["title"]) for n, p, _ in cmds] == [("error", "lmi.exact"),
                                                     ("warning", "bound.informative")]
    _, props, msg = cmds[0]
    assert props["file"] == str(files["weak"])
    assert props["line"] == str(line_of(TABLE2, "k = "))  # gains.k
    assert msg == "weak: S not PD: reduce k1, now 70 [margin -0.5]"
    assert cmds[1][1]["line"] == str(line_of(TABLE2, "tracking_error_max"))
    assert 'NOT CERTIFIED  design "weak"' in out and "1 of 2 designs certified" in out


def test_github_bad_input_annotation(tmp_path, capsys):
    bad = write(tmp_path, "bad.toml", TABLE2.replace('s2_max = "30 deg/s"', 's2_max = "30 deg"'))
    code, out, _ = run(["check", bad, "--format", "github"], capsys)
    assert code == 2
    name, props, msg = parse_command(out.splitlines()[0])
    assert name == "error" and props["line"] == str(line_of(TABLE2, "s2_max"))
    assert props["title"] == "pamcert: bad input"
    assert msg.startswith("constraints.s2_max: expected an angular rate")


@settings(max_examples=60, deadline=None)
@given(message=st.text(max_size=40), title=st.text(max_size=20), file=st.text(max_size=20))
def test_annotation_escaping_round_trips(message, title, file):
    line = annotation("warning", message, file=file, line=3, title=title)
    assert "\n" not in line and "\r" not in line
    name, props, msg = parse_command(line)
    assert (name, props["file"], props["title"], props["line"], msg) == (
        "warning", file, title, "3", message)


def test_annotation_escapes_by_hand():
    assert annotation("error", "50% of\nbound", file="a,b:c.toml", title="t") == \
        "::error file=a%2Cb%3Ac.toml,title=t::50%25 of%0Abound"


# ----------------------------------------------------------------------------------------
# Outputs: never over an input, atomic
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("option", ["--json", "--junit"])
def test_output_equal_to_input_refused_before_work(option, files, stand_in, capsys):
    f = files["good"]
    before = f.read_text()
    alias = f.parent / "." / f.name
    code, out, err = run(["check", f, option, alias], capsys)
    assert code == 2 and "input file" in err and "Traceback" not in err
    assert f.read_text() == before and stand_in == []  # refused before any work


def test_output_symlink_to_input_refused(files, tmp_path, stand_in, capsys):
    link = tmp_path / "link.json"
    link.symlink_to(files["good"])
    code, _, err = run(["check", files["good"], "--json", link], capsys)
    assert code == 2 and "input file" in err


def test_same_output_twice_refused(files, tmp_path, stand_in, capsys):
    code, _, err = run(["check", files["good"], "--json", tmp_path / "o",
                        "--junit", tmp_path / "o"], capsys)
    assert code == 2 and "two outputs" in err


KILLER = textwrap.dedent('''
    """Run pamcert check with a file writer that stops half-way (marker file), to be killed."""
    import os, sys, time
    marker, naive = sys.argv[1], sys.argv[2] == "naive"
    real_fdopen = os.fdopen

    def slow_fdopen(fd, *a, **k):
        fh = real_fdopen(fd, *a, **k)
        real_write = fh.write

        def write(text):
            real_write(text[: len(text) // 2])
            fh.flush()
            open(marker, "w").close()
            time.sleep(120)
            return real_write(text[len(text) // 2:])

        fh.write = write
        return fh

    os.fdopen = slow_fdopen
    import pamcert.cli.outputs

    if naive:  # control: a writer that is NOT atomic, to show the test can fail
        def naive_write(path, text, protected=()):
            fd = os.open(path, os.O_WRONLY | os.O_TRUNC | os.O_CREAT)
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
        pamcert.cli.outputs.atomic_write_text = naive_write
    from pamcert.cli.app import main
    sys.exit(main(sys.argv[3:]))
''')


def kill_mid_write(tmp_path: Path, target: Path, mode: str, design: Path) -> str:
    script = write(tmp_path, "killer.py", KILLER)
    marker = tmp_path / f"marker-{mode}"
    proc = subprocess.Popen([PY, script, marker, mode, "check", design, "--no-sim", "-q",
                             "--json", target], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not marker.exists():
            if proc.poll() is not None:
                raise AssertionError(f"exited early: {proc.stderr.read()}")
            if time.monotonic() > deadline:
                raise AssertionError("never reached the write")
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return target.read_text()


def test_killed_mid_write_leaves_old_or_new(tmp_path):
    design = write(tmp_path, "g.toml", TABLE2)
    target = tmp_path / "out.json"
    old = json.dumps({"old": True}) + "\n"
    target.write_text(old)
    assert kill_mid_write(tmp_path, target, "atomic", design) == old
    # the control: a plain write killed at the same point leaves half a file
    half = kill_mid_write(tmp_path, target, "naive", design)
    assert half != old and half.startswith("{")
    with pytest.raises(json.JSONDecodeError):
        json.loads(half)
    # and an unhindered run replaces it with the complete new file
    p = pamcert_subprocess("check", design, "--no-sim", "-q", "--json", target)
    assert p.returncode in (0, 1), p.stderr
    assert json.loads(target.read_text())["design"]["path"] == str(design)


# ----------------------------------------------------------------------------------------
# HTML reports (pamcert.render.html.context): check --report, pamcert report
# ----------------------------------------------------------------------------------------


def test_check_report_folder_and_refusals(files, tmp_path, stand_in, capsys, monkeypatch):
    import pamcert.render.html.context

    seen = []

    def fake_html(result, *, design_text=None, git_commit=None):
        seen.append((result.design.name, design_text, git_commit))
        return f"<!doctype html><title>{result.design.name}</title>\n"

    monkeypatch.setattr(pamcert, "render_html", fake_html)
    out_dir = tmp_path / "reports"
    code, _, err = run(["check", files["good"], files["weak"], "--report", out_dir], capsys)
    assert code == 1, err
    assert sorted(os.listdir(out_dir)) == ["good.html", "weak.html"]
    assert (out_dir / "good.html").read_text().startswith("<!doctype html><title>good")
    assert seen[0][1] == files["good"].read_text() and seen[0][2] is None  # not in git
    # a single .html path is for one design only; an input file is never a target
    code, _, err = run(["check", files["good"], files["weak"], "--report",
                        tmp_path / "r.html"], capsys)
    assert code == 2 and "need a folder" in err
    before = files["good"].read_text()
    for target in (files["good"], files["good"].with_suffix(".html")):
        if target.suffix == ".html":
            target.symlink_to(files["good"])
        code, _, err = run(["check", files["good"], "--report", target], capsys)
        assert code == 2 and "Traceback" not in err, err
    assert files["good"].read_text() == before


def test_check_report_skips_a_design_whose_certification_failed(files, tmp_path, monkeypatch,
                                                                capsys):
    """A design that loads but whose certification raises gets no report; the others get their
    own (before the fix, the next design's report was written under its name and the run then
    crashed on a zip of unequal lengths)."""
    import pamcert.render.html.context

    def certify(design, **kw):
        if design.name == "good":
            raise RuntimeError("a stage crashed")
        return CertificationResult(design=design, checks=tuple(OUTCOMES[design.name]),
                                   model=build_model(design), timings={"model": 0.1})

    monkeypatch.setattr(pamcert, "certify", certify)
    monkeypatch.setattr(pamcert, "render_html",
                        lambda result, **kw: f"<title>{result.design.name}</title>\n")
    out_dir = tmp_path / "reports"
    code, out, err = run(["check", files["good"], files["weak"], "--report", out_dir, "-q"],
                         capsys)
    assert code == 2
    assert os.listdir(out_dir) == ["weak.html"]
    assert (out_dir / "weak.html").read_text() == "<title>weak</title>\n"
    assert "internal error: RuntimeError: a stage crashed" in err and "zip()" not in err
    assert out.splitlines()[0].startswith("INTERNAL ERROR  ")


def test_report_command_goes_on_after_a_bad_file(files, tmp_path, stand_in, monkeypatch,
                                                 capsys):
    import pamcert.render.html.context

    monkeypatch.setattr(pamcert, "render_html",
                        lambda result, **kw: f"<title>{result.design.name}</title>\n")
    bad = write(tmp_path, "bad.toml", TABLE2.replace("N = 8", "N = 8.5"))
    code, out, err = run(["report", bad, files["weak"], "-o", tmp_path / "r"], capsys)
    assert code == 2 and f"error: {bad}:" in err and "plant.N" in err
    assert os.listdir(tmp_path / "r") == ["weak.html"] and 'NOT CERTIFIED  design "weak"' in out
    code, _, err = run(["report", files["good"], files["weak"], "-o", tmp_path / "r.html"],
                       capsys)
    assert code == 2 and "e.g. --out reports" in err


def test_scenario_option_names_the_file_once(files, capsys):
    code, _, err = run(["check", files["good"], "--scenario", "nope"], capsys)
    assert code == 2
    assert err.count(str(files["good"])) == 1 and "no scenario named 'nope'" in err


def test_report_command(tmp_path, capsys):
    f = write(tmp_path, "gains.toml", (EXAMPLES / "certified.toml").read_text())
    out = tmp_path / "review.html"
    code, stdout, err = run(["report", f, "-o", out, "--no-sim"], capsys)
    assert code == 0, err
    assert f"{f} -> {out}" in stdout
    html = out.read_text()
    assert html.lstrip().lower().startswith("<!doctype html")
    assert "CERTIFIED" in html.upper()
    code, _, err = run(["report", f, "-o", f], capsys)
    assert code == 2 and f.read_text() == (EXAMPLES / "certified.toml").read_text()


def test_report_names_colliding_designs_from_their_paths(tmp_path, stand_in, monkeypatch,
                                                        capsys):
    """Two files whose designs are both named "good": each report is named from its file's
    path, and every line says which file went where."""
    monkeypatch.setattr(pamcert, "render_html",
                        lambda result, **kw: f"<title>{result.design.source.path}</title>\n")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    fa = write(tmp_path / "a", "good.toml", design_text("good"))
    fb = write(tmp_path / "b", "good.toml", design_text("good"))
    code, out, err = run(["report", fa, fb, "-o", tmp_path / "r"], capsys)
    assert code == 0, err
    names = sorted(os.listdir(tmp_path / "r"))
    assert len(names) == 2 and all(n.endswith(("a__good.html", "b__good.html")) for n in names)
    for f in (fa, fb):
        line = next(x for x in out.splitlines() if x.startswith(f"{f} -> "))
        report = line.split(" -> ", 1)[1]
        assert Path(report).read_text() == f"<title>{f}</title>\n"
