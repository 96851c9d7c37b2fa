"""pamcert diff: the regression rule, changed parameters, git revisions, and the CLI.

The CI scenario: a repository with a design file, a commit that worsens the gains
(k2 = 10 -> 3 pushes a tracking pole towards |z| = 1: the model.stability margin
1 - rho falls from 0.00192 to 0.00057, a 70 % drop > 50 %) and one that restores them.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from _results import make_result
from conftest import EXAMPLES

from pamcert.checks import Check
from pamcert.cli import app as cli
from pamcert.cli.exitcodes import diff_exit_code
from pamcert.cli.gitio import read_at_revision
from pamcert.comparison import (
    changed_parameters,
    compare_checks,
    diff_results,
    relative_margin_drop,
)
from pamcert.design.loader import parse_design_text
from pamcert.errors import DesignFileError, UsageError

TABLE2 = (EXAMPLES / "paper_table2.toml").read_text()


def C(id_, status, margin=None, key=None):
    return Check(id_, status, margin, "", key=key)


def by_id(changes):
    return {c.id: c for c in changes}


# ----------------------------------------------------------------------------------------
# Regression rule (pure)
# ----------------------------------------------------------------------------------------


def test_pass_to_not_pass_is_a_regression():
    base = [C("a.x", "pass", 1.0), C("a.y", "pass", 1.0), C("a.z", "pass", 1.0),
            C("a.w", "pass", 1.0)]
    head = [C("a.x", "fail", -1.0), C("a.y", "inconclusive"), C("a.z", "warn", 1.0)]
    ch = by_id(compare_checks(base, head))
    assert all(ch[i].regression for i in ("a.x", "a.y", "a.z", "a.w"))
    assert ch["a.w"].new_status is None and "no longer checked" in ch["a.w"].reason
    assert "pass -> fail" in ch["a.x"].reason


@pytest.mark.parametrize(("old", "new", "limit", "regressed"), [
    (0.02, 0.005, 0.5, True),     # (0.02 - 0.005)/0.02 = 0.75 > 0.5
    (0.02, 0.005, 0.8, False),    # 0.75 <= 0.8
    (0.02, 0.011, 0.5, False),    # 0.45
    (0.02, 0.01, 0.5, False),     # exactly 0.5: not more than the limit
    (0.02, 0.0099, 0.5, True),    # 0.505
    (0.02, 0.5, 0.5, False),      # a rise
    (0.02, 0.02, 0.0, False),     # no change, even with limit 0
    (0.02, 0.0199, 0.0, True),    # any drop with limit 0
])
def test_margin_drop_rule(old, new, limit, regressed):
    (c,) = compare_checks([C("m.x", "pass", old)], [C("m.x", "pass", new)],
                          max_margin_drop=limit)
    assert c.regression is regressed
    assert c.relative_drop == pytest.approx((old - new) / old, rel=1e-12)


def test_not_passing_before_cannot_regress_but_new_failures_do():
    base = [C("f.x", "fail", -0.1), C("f.y", "inconclusive"), C("f.z", "skip")]
    head = [C("f.x", "fail", -5.0), C("f.y", "fail", -1.0), C("f.z", "fail", -1.0),
            C("n.ok", "pass", 1.0), C("n.bad", "fail", -1.0), C("n.inc", "inconclusive")]
    ch = by_id(compare_checks(base, head))
    assert not ch["f.x"].regression and not ch["f.y"].regression and not ch["f.z"].regression
    assert not ch["n.ok"].regression
    assert ch["n.bad"].regression and ch["n.inc"].regression
    assert ch["n.ok"].change == "new"
    assert [c.id for c in compare_checks(base, head)][:3] == ["f.x", "f.y", "f.z"]


def test_improvement_is_not_a_regression():
    ch = by_id(compare_checks([C("a.x", "fail", -1.0), C("a.y", "pass", 0.1)],
                              [C("a.x", "pass", 0.2), C("a.y", "pass", 0.3)]))
    assert ch["a.x"].change == "improved" and ch["a.y"].change == "improved"
    assert not any(c.regression for c in ch.values())


def test_relative_margin_drop_by_hand():
    assert relative_margin_drop(4.0, 1.0) == pytest.approx(0.75)
    assert relative_margin_drop(4.0, -4.0) == pytest.approx(2.0)
    assert relative_margin_drop(0.0, -1.0) is None  # no positive margin to lose
    assert relative_margin_drop(None, 1.0) is None and relative_margin_drop(1.0, None) is None
    with pytest.raises(ValueError):
        compare_checks([], [], max_margin_drop=-0.1)


def test_diff_exit_code_and_json():
    base = make_result([C("lmi.exact", "pass", 0.02, "gains.k")])
    head = make_result([C("lmi.exact", "pass", 0.001, "gains.k")])
    d = diff_results(base, head)
    assert diff_exit_code(d) == 1 and [c.id for c in d.regressions] == ["lmi.exact"]
    payload = d.to_dict()
    assert payload["regression"] is True
    json.dumps(payload, allow_nan=False)
    assert payload["checks"][0]["before"] == {"status": "pass", "margin": 0.02}
    assert payload["checks"][0]["relative_margin_drop"] == pytest.approx(0.95)
    assert diff_exit_code(diff_results(base, base)) == 0


# ----------------------------------------------------------------------------------------
# Changed parameters, as written
# ----------------------------------------------------------------------------------------


def line_of(text: str, start: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if line.startswith(start))


def test_changed_parameters_as_written_with_lines():
    new_text = (TABLE2.replace('s2_max = "30 deg/s"', 's2_max = "40 deg/s"')
                .replace("k = [70, 10]", "k = [80.5, 10]")
                .replace('settle_time = "10 s"', 'settle_time = 10.0'))
    assert new_text.count("40 deg/s") == 1
    base = parse_design_text(TABLE2, path="a.toml")
    head = parse_design_text(new_text, path="b.toml")
    changes = changed_parameters(base, head)
    assert [(p.key, p.old, p.new) for p in changes] == [
        ("constraints.s2_max", "30 deg/s", "40 deg/s"),
        ("gains.k", [70, 10], [80.5, 10]),
        ("requirements.settle_time", "10 s", 10.0),  # same value, written differently
    ]
    assert changes[0].line == line_of(new_text, "s2_max")
    assert changes[1].line == line_of(new_text, "k = ")
    assert changes[0].describe() == 'constraints.s2_max: "30 deg/s" -> "40 deg/s"'
    assert changed_parameters(base, base) == []


def test_added_and_removed_keys():
    without = TABLE2.replace('h0 = "10 ms"', "")
    base = parse_design_text(TABLE2, path="a.toml")
    head = parse_design_text(without, path="b.toml")
    (p,) = changed_parameters(base, head)
    assert (p.key, p.kind, p.old, p.new) == ("td.h0", "removed", "10 ms", None)
    (q,) = changed_parameters(head, base)
    assert q.kind == "added"


# ----------------------------------------------------------------------------------------
# git revisions
# ----------------------------------------------------------------------------------------


def git(repo: Path, *args: str) -> str:
    out = subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True, text=True,
                         env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.invalid",
                              "GIT_COMMITTER_NAME": "t",
                              "GIT_COMMITTER_EMAIL": "t@example.invalid",
                              "HOME": str(repo), "PATH": "/usr/bin:/bin"})
    return out.stdout


@pytest.fixture
def repo(tmp_path):
    if shutil.which("git") is None:
        raise RuntimeError("git is needed by these tests")
    r = tmp_path / "repo"
    (r / "designs").mkdir(parents=True)
    git(r, "init", "-q", "-b", "main")
    (r / "designs" / "gains.toml").write_text(TABLE2)
    git(r, "add", ".")
    git(r, "commit", "-q", "-m", "table 2 gains")
    return r


def test_read_at_revision_no_checkout(repo):
    f = repo / "designs" / "gains.toml"
    f.write_text(TABLE2.replace("k = [70, 10]", "k = [70, 3]"))
    assert read_at_revision(f, "HEAD") == TABLE2
    assert "k = [70, 3]" in f.read_text()  # the work tree is untouched
    assert git(repo, "status", "--porcelain").strip() == "M designs/gains.toml"


def test_read_at_revision_errors(repo, tmp_path):
    f = repo / "designs" / "gains.toml"
    with pytest.raises(UsageError, match="unknown git revision"):
        read_at_revision(f, "no-such-branch")
    with pytest.raises(UsageError, match="not a usable git revision"):
        read_at_revision(f, "--output=/tmp/x")
    with pytest.raises(DesignFileError, match="does not exist at revision HEAD") as e:
        read_at_revision(repo / "designs" / "new.toml", "HEAD")
    assert e.value.path == f"HEAD:{repo / 'designs' / 'new.toml'}"
    outside = tmp_path / "outside"
    outside.mkdir()
    with pytest.raises(UsageError, match="not inside a git work tree"):
        read_at_revision(outside / "g.toml", "HEAD")


def test_report_names_the_commit_of_the_design_file_only_when_it_holds_it(repo, capsys,
                                                                         monkeypatch):
    """The report's "git commit of the file" is HEAD only while the file is committed there as
    it is (before the fix, HEAD was given for a modified or an untracked file too)."""
    import pamcert.pipeline
    import pamcert.render.html.context

    seen = []
    monkeypatch.setattr(pamcert, "certify", lambda design, **kw: make_result(
        [C("model.stability", "pass", 0.1)], path=design.source.path))
    monkeypatch.setattr(pamcert, "render_html", lambda result, *, design_text=None,
                        git_commit=None: seen.append(git_commit) or "<title>r</title>\n")
    monkeypatch.chdir(repo)
    head = git(repo, "rev-parse", "HEAD").strip()
    f = Path("designs/gains.toml")
    Path("designs/new.toml").write_text(TABLE2)
    for _ in range(2):
        code, _, err = run_cli(["check", str(f), "designs/new.toml", "--no-sim", "-q",
                                "--report", "out"], capsys)
        assert code == 0, err
        f.write_text(TABLE2.replace("k = [70, 10]", "k = [70, 3]"))
    assert seen == [head, f"not committed (HEAD {head})",
                    f"{head} (the file has uncommitted changes)", f"not committed (HEAD {head})"]


def run_cli(argv, capsys):
    code = cli.main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_issue_scenario_worsen_then_improve(repo, capsys, monkeypatch):
    """The CI gate end to end: diff --rev HEAD~1 exits 1 after a worse commit, 0 after a fix."""
    monkeypatch.chdir(repo)
    f = Path("designs/gains.toml")
    f.write_text(TABLE2.replace("k = [70, 10]", "k = [70, 3]"))
    git(repo, "commit", "-q", "-am", "worse gains")
    code, out, err = run_cli(["diff", "--rev", "HEAD~1", str(f), "--no-sim"], capsys)
    assert code == 1, err
    assert "gains.k  [70, 10] -> [70, 3]" in out
    assert "regressed  model.stability" in out
    # the design model's stability margin drops by 70 %; the real sampled loop stays stable
    # (largest rho 0.9939 over the box, proved), so it is not reported as a regression
    assert "REGRESSION: " in out and "model.stability: " in out
    assert "sampled.stability: no longer passes" not in out

    f.write_text(TABLE2)
    git(repo, "commit", "-q", "-am", "better gains")
    code, out, err = run_cli(["diff", "--rev", "HEAD~1", str(f), "--no-sim",
                              "--junit", "diff.xml", "--format", "json"], capsys)
    assert code == 0, err
    payload = json.loads(out)
    assert payload["kind"] == "diff" and payload["regression"] is False
    stab = next(c for c in payload["checks"] if c["id"] == "model.stability")
    assert stab["change"] == "improved"
    assert stab["before"]["margin"] < stab["after"]["margin"]
    assert Path("diff.xml").read_text().startswith("<?xml")


@pytest.fixture
def memo_certify(monkeypatch):
    """The real pipeline, run once per distinct design (results depend on the design only)."""
    import pamcert.pipeline

    real, cache = pamcert.pipeline.certify, {}

    def certify(design, **kw):
        key = (design.source.sha256, kw.get("simulate"), kw.get("scenario"))
        if key not in cache:
            cache[key] = real(design, **{k: v for k, v in kw.items() if k != "progress"})
        return cache[key]

    monkeypatch.setattr(pamcert, "certify", certify)
    return cache


def test_diff_two_files_and_formats(tmp_path, capsys, memo_certify):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(TABLE2)
    b.write_text(TABLE2.replace("u_max = 1000", "u_max = 300"))
    code, out, err = run_cli(["diff", str(a), str(b), "--no-sim", "--format", "github"],
                             capsys)
    assert code == 1
    ann = [ln for ln in out.splitlines() if ln.startswith("::error")]
    assert len(ann) == 1
    assert ann[0].startswith(f"::error file={b},line={line_of(TABLE2, 'u_max')},"
                             f"title=sets.input_nonempty regressed::")
    # a looser rule accepts the same change; exit code never depends on the format
    for fmt in ("text", "json", "github"):
        code, *_ = run_cli(["diff", str(a), str(b), "--no-sim", "--max-margin-drop", "0.9",
                            "--format", fmt], capsys)
        assert code == 0


def test_diff_bad_input_exit_2(tmp_path, capsys):
    a = tmp_path / "a.toml"
    a.write_text(TABLE2)
    code, out, err = run_cli(["diff", str(a)], capsys)
    assert code == 2 and "BASE and HEAD" in err
    code, out, err = run_cli(["diff", str(a), str(tmp_path / "missing.toml")], capsys)
    assert code == 2 and "missing.toml" in err and "no such file" in err
    code, out, err = run_cli(["diff", str(a), str(a), "--max-margin-drop", "-1"], capsys)
    assert code == 2 and "--max-margin-drop" in err
    code, out, err = run_cli(["diff", "--rev", "HEAD", str(a)], capsys)
    assert code == 2 and "not inside a git work tree" in err
    code, out, err = run_cli(["diff", str(a), str(a), "--junit", str(a)], capsys)
    assert code == 2 and "input file" in err
    assert a.read_text() == TABLE2
    assert "Traceback" not in err


def test_diff_new_file_at_rev_is_bad_input(repo, capsys, monkeypatch):
    monkeypatch.chdir(repo)
    Path("designs/new.toml").write_text(TABLE2)
    code, out, err = run_cli(["diff", "--rev", "HEAD", "designs/new.toml", "--no-sim"],
                             capsys)
    assert code == 2
    assert "HEAD:designs/new.toml" in err and "does not exist at revision HEAD" in err


def test_diff_subprocess_identical_file(repo):
    """Same content at REV: certified once, nothing changed, exit 0 (real entry point)."""
    p = subprocess.run([sys.executable, "-m", "pamcert", "diff", "--rev", "HEAD",
                        "designs/gains.toml", "--no-sim"], cwd=repo, capture_output=True,
                       text=True)
    assert p.returncode == 0, p.stderr
    assert "changed parameters: none" in p.stdout and "no regression" in p.stdout
