"""examples/ci/github-actions.yml: parsed, and its run: steps executed on a local git repo.

The repository mimics a pull request: branch main holds designs/gains.toml (the certified
example), the feature branch worsens its gains (k2 = 422 -> 100: the tracking poles slow
down, the model.stability margin 1 - rho drops from 0.105 to 0.0195, -81 %, and the local
tracking bound exceeds the requirement) and adds arm.pamcert.toml. ``origin/main`` is a local
ref, as actions/checkout with fetch-depth: 0 leaves it. The steps run with the shell GitHub
uses for ``shell: bash``; ``${{ ... }}`` expressions are substituted; the install step is not
run (pamcert is already installed in this interpreter's environment, and installing would
change it) but checked to be a pip install of $PAMCERT_SPEC. The ``uses:`` actions
(checkout, setup-python, upload-artifact) are GitHub's and are checked for their settings
only.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import xmlschema
import yaml
from conftest import CERTIFIED_CORE, ROOT

WORKFLOW = ROOT / "examples" / "ci" / "github-actions.yml"
# the certified example with its gains written raw (k rounded from ω_c = 12 rad/s, β from
# ω_o = 80 rad/s), so that the feature branch can change one number of them
CERTIFIED = re.sub(r"omega_c = .*\n", "k = [2895, 483]\n",
                   re.sub(r"omega_o = .*\n", "beta = [240, 19200, 512000]\n", CERTIFIED_CORE))
assert "k = [2895, 483]" in CERTIFIED and "omega" not in CERTIFIED.split("[gains]")[1][:200]
# an overdamped k2: model.stability regresses (margin 0.115 -> 0.048) and the real sampled loop
# becomes unstable (sampled.stability fails, |z| = 1.068; the slower k2 = 200 would have a
# *better* real-loop margin than the certified gains, so it is no longer "worse" everywhere)
WORSE = CERTIFIED.replace("k = [2895, 483]", "k = [2895, 700]")
XSD = xmlschema.XMLSchema(Path(__file__).parent / "data" / "junit.xsd")


def workflow() -> dict:
    return yaml.safe_load(WORKFLOW.read_text())


def steps() -> list[dict]:
    return workflow()["jobs"]["certify"]["steps"]


def step(name_or_uses: str) -> dict:
    return next(s for s in steps() if name_or_uses in (s.get("name", ""), s.get("uses", "")))


def test_workflow_structure():
    wf = workflow()
    on = wf.get("on", wf.get(True))  # YAML 1.1 reads a bare `on` as true
    assert set(on["pull_request"]["paths"]) == {"**/gains*.toml", "**/*.pamcert.toml"}
    assert wf["permissions"] == {"contents": "read"}
    job = wf["jobs"]["certify"]
    assert job["env"]["BASE_REF"] == "${{ github.base_ref }}"
    assert step("actions/checkout@v4")["with"]["fetch-depth"] == 0
    assert step("Install pamcert")["run"].strip() == 'python -m pip install "$PAMCERT_SPEC"'
    up = step("actions/upload-artifact@v4")
    assert up["with"]["path"] == "reports/" and up["if"] == "${{ !cancelled() }}"
    assert "pamcert diff --rev \"origin/$BASE_REF\"" in step("pamcert diff against the "
                                                             "base branch")["run"]
    check = step("pamcert check")
    assert check["if"] == "${{ !cancelled() }}"  # runs after a failed diff step too
    assert "--report reports" in check["run"] and "--junit reports/junit.xml" in check["run"]
    for s in steps():  # no expression pasted into a script
        assert "${{" not in s.get("run", "")


def git(repo: Path, *args: str) -> str:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.invalid",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@example.invalid"}
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True,
                          text=True, env=env).stdout


def substitute(value: str, context: dict[str, str]) -> str:
    def repl(m: re.Match) -> str:
        expr = m.group(1).strip()
        if expr not in context:
            raise KeyError(f"no local value for ${{{{ {expr} }}}}")
        return context[expr]

    return re.sub(r"\$\{\{(.*?)\}\}", repl, value)


def run_steps(repo: Path, base_ref: str) -> dict[str, subprocess.CompletedProcess]:
    """Run the workflow's run: steps in order, as the runner would (bash -eo pipefail)."""
    context = {"github.base_ref": base_ref}
    job = workflow()["jobs"]["certify"]
    env = {**os.environ, **{k: substitute(str(v), context) for k, v in job["env"].items()}}
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env["PATH"]
    results = {}
    failed = False
    for i, s in enumerate(steps()):
        if "run" not in s or s["name"] == "Install pamcert":
            continue
        condition = s.get("if")
        if failed and condition != "${{ !cancelled() }}":
            continue
        assert s.get("shell") == "bash"
        script = repo.parent / f"step{i}.sh"
        script.write_text(substitute(s["run"], context))
        p = subprocess.run(["bash", "--noprofile", "--norc", "-eo", "pipefail", str(script)],
                           cwd=repo, env=env, capture_output=True, text=True, timeout=900)
        results[s["name"]] = p
        failed = failed or p.returncode != 0
    return results


@pytest.fixture
def pull_request(tmp_path):
    repo = tmp_path / "repo"
    (repo / "designs").mkdir(parents=True)
    git(repo, "init", "-q", "-b", "main")
    (repo / "designs" / "gains.toml").write_text(CERTIFIED)
    (repo / "notes.toml").write_text("not = 'a design'\n")
    git(repo, "add", ".")
    git(repo, "commit", "-q", "-m", "certified gains")
    git(repo, "update-ref", "refs/remotes/origin/main", "main")
    git(repo, "checkout", "-q", "-b", "feature")
    (repo / "designs" / "gains.toml").write_text(WORSE)
    (repo / "arm.pamcert.toml").write_text(CERTIFIED.replace('name = "certified"',
                                                             'name = "arm"'))
    (repo / "notes.toml").write_text("not = 'a design either'\n")
    git(repo, "add", ".")
    git(repo, "commit", "-q", "-m", "slower tracking gains, new arm design")
    return repo


def test_workflow_runs_locally(pull_request):
    repo = pull_request
    res = run_steps(repo, "main")
    find, diff, check = (res[n] for n in ("Find changed design files",
                                          "pamcert diff against the base branch",
                                          "pamcert check"))
    assert find.returncode == 0, find.stderr
    reports = repo / "reports"
    assert (reports / "modified.txt").read_text().split() == ["designs/gains.toml"]
    assert sorted((reports / "changed.txt").read_text().split()) == ["arm.pamcert.toml",
                                                                     "designs/gains.toml"]
    # the diff step fails on the regression and annotates the [gains] table (the key of
    # model.stability) and, as a notice, the changed k
    assert diff.returncode == 1, diff.stderr
    lines = WORSE.splitlines()
    gains_line = lines.index("[gains]") + 1
    k_line = next(i for i, ln in enumerate(lines, 1) if ln.startswith("k = "))
    assert (f"::error file=designs/gains.toml,line={gains_line},title=model.stability "
            f"regressed::" in diff.stdout)
    assert (f"::notice file=designs/gains.toml,line={k_line},title=changed parameter::"
            f"gains.k%3A" not in diff.stdout)  # messages escape only %, CR, LF
    assert (f"::notice file=designs/gains.toml,line={k_line},title=changed parameter::"
            f"gains.k: [2895, 483] -> [2895, 700]" in diff.stdout)
    assert "gains.k  [2895, 483] -> [2895, 700]" in diff.stdout
    assert json.loads((reports / "diff.json").read_text())["regression"] is True
    # the check step still runs; the overdamped gains no longer certify: their real sampled
    # loop (docs/derivation.md §17) has a mode outside the unit circle
    assert check.returncode == 1, check.stdout + check.stderr
    assert "1 of 2 designs certified" in check.stdout
    assert ('NOT CERTIFIED  design "certified"  designs/gains.toml  (1 failed: '
            'sampled.stability)'
            in check.stdout)
    for name in ("junit.xml", "diff-junit.xml"):
        XSD.validate(str(reports / name))
    suites = ET.parse(reports / "junit.xml").getroot().findall("testsuite")
    assert sorted(s.get("name") for s in suites) == ["arm", "certified"]
    html = sorted(p.name for p in reports.glob("*.html"))
    assert html == ["arm.html", "certified.html"]
    assert (reports / "certified.html").read_text().lstrip().lower().startswith("<!doctype")
    assert git(repo, "status", "--porcelain", "--untracked-files=no").strip() == ""


def test_workflow_improving_commit_passes(pull_request):
    repo = pull_request
    (repo / "designs" / "gains.toml").write_text(CERTIFIED)  # back to the certified gains
    git(repo, "commit", "-q", "-am", "faster again")
    git(repo, "update-ref", "refs/remotes/origin/main", "feature~1")  # base = the worse one
    res = run_steps(repo, "main")
    diff = res["pamcert diff against the base branch"]
    assert diff.returncode == 0, diff.stdout + diff.stderr
    assert "no regression" in diff.stdout and "::error" not in diff.stdout
    assert res["pamcert check"].returncode == 0
