"""The pre-commit hook of .pre-commit-hooks.yaml, with the real pre-commit tool.

pre-commit installs a ``repo: <url>`` hook with ``language: python`` by cloning the repository
and pip-installing it with its dependencies, which needs the network. The test therefore uses
the manifest's own ``id``, ``entry``, ``files`` and ``pass_filenames`` in a ``repo: local``
hook with ``language: system`` and the entry run by this interpreter (``python -m pamcert``
instead of the ``pamcert`` script): the same command on the same files, without the
install step. The manifest itself is validated with ``pre-commit validate-manifest``.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import EXAMPLES, ROOT

MANIFEST = ROOT / ".pre-commit-hooks.yaml"
CERTIFIED = (EXAMPLES / "certified.toml").read_text()
TABLE2 = (EXAMPLES / "paper_table2.toml").read_text()
# Table 2 with beta1 = 300: T beta1 = 3 > 2 puts an ESO pole outside the unit circle
UNSTABLE = TABLE2.replace("beta = [150, 550, 100]", "beta = [300, 550, 100]")


def hook(hook_id: str = "pamcert-check") -> dict:
    hooks = yaml.safe_load(MANIFEST.read_text())
    return next(h for h in hooks if h["id"] == hook_id)


def test_manifest_is_valid_for_pre_commit():
    p = subprocess.run([sys.executable, "-m", "pre_commit", "validate-manifest",
                        str(MANIFEST)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    h = hook()
    assert h["language"] == "python" and h["entry"].split()[:2] == ["pamcert", "check"]
    assert "--no-sim" in h["entry"].split()  # fast: the certificate only


@pytest.mark.parametrize(("path", "matches"), [
    ("gains.toml", True), ("designs/gains.toml", True), ("arm/gains-v2.toml", True),
    ("gains_fast.toml", True), ("robot.pamcert.toml", True), ("a/b/x.pamcert.toml", True),
    ("examples/paper_table2.toml", False), ("mygains.toml", False), ("gains.toml.bak", False),
    ("gains/other.toml", False), ("pamcert.toml", False), ("pyproject.toml", False),
])
def test_files_pattern(path, matches):
    """The issue's globs gains*.toml and *.pamcert.toml, on the file name."""
    for hook_id in ("pamcert-check", "pamcert-check-full"):
        assert bool(re.search(hook(hook_id)["files"], path)) is matches


def git(repo: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.invalid",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@example.invalid",
           "PRE_COMMIT_HOME": str(repo.parent / "pre-commit-home"), "HOME": str(repo.parent)}
    return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True,
                          env=env, check=check, timeout=600)


@pytest.fixture
def repo(tmp_path):
    r = tmp_path / "repo"
    r.mkdir()
    git(r, "init", "-q", "-b", "main")
    h = hook()
    argv = shlex.split(h["entry"])
    assert argv[0] == "pamcert"
    entry = shlex.join([sys.executable, "-m", "pamcert", *argv[1:]])
    config = {"repos": [{"repo": "local", "hooks": [{
        "id": h["id"], "name": h["name"], "entry": entry, "language": "system",
        "files": h["files"], "types": h["types"], "pass_filenames": h["pass_filenames"]}]}]}
    (r / ".pre-commit-config.yaml").write_text(yaml.safe_dump(config))
    (r / "README").write_text("designs\n")
    git(r, "add", ".")
    git(r, "commit", "-q", "-m", "start")
    env_py = {**os.environ, "PRE_COMMIT_HOME": str(tmp_path / "pre-commit-home")}
    p = subprocess.run([sys.executable, "-m", "pre_commit", "install"], cwd=r,
                       capture_output=True, text=True, env=env_py, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    return r


def test_hook_blocks_uncertifiable_and_passes_certifiable(repo):
    (repo / "designs").mkdir()
    bad = repo / "designs" / "gains.toml"
    bad.write_text(UNSTABLE)
    git(repo, "add", ".")
    p = git(repo, "commit", "-m", "unstable observer", check=False)
    assert p.returncode != 0, p.stdout + p.stderr
    out = p.stdout + p.stderr
    assert "pamcert check" in out and "Failed" in out
    assert "NOT CERTIFIED" in out and "model.stability" in out
    assert git(repo, "rev-list", "--count", "HEAD").stdout.strip() == "1"  # not committed

    bad.write_text(CERTIFIED)
    git(repo, "add", ".")
    p = git(repo, "commit", "-m", "certified gains", check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Passed" in p.stdout + p.stderr
    assert git(repo, "rev-list", "--count", "HEAD").stdout.strip() == "2"


def test_hook_ignores_other_toml_and_reports_bad_input(repo):
    (repo / "pyproject.toml").write_text("this is not a design = \n")
    git(repo, "add", ".")
    p = git(repo, "commit", "-m", "unrelated toml", check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Skipped" in p.stdout + p.stderr  # no file matched the hook
    (repo / "arm.pamcert.toml").write_text("schema = 1\n[plant\n")
    git(repo, "add", ".")
    p = git(repo, "commit", "-m", "broken design", check=False)
    assert p.returncode != 0
    assert "TOML syntax error" in p.stdout + p.stderr
