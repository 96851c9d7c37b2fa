"""Verdict logic and atomic output."""

import os

import pytest

from pamcert.checks import Check, verdict_of
from pamcert.cli.outputs import atomic_write_text
from pamcert.errors import UsageError


def c(status, id_="x.y"):
    return Check(id_, status, None, "")


@pytest.mark.parametrize(
    ("statuses", "verdict"),
    [
        (["pass", "pass"], "certified"),
        (["pass", "warn", "skip"], "certified"),
        (["pass", "fail", "inconclusive"], "not_certified"),
        (["pass", "inconclusive"], "inconclusive"),
        (["warn", "skip"], "inconclusive"),  # nothing decided: never certified
        ([], "inconclusive"),
    ],
)
def test_verdict(statuses, verdict):
    assert verdict_of([c(s) for s in statuses]) == verdict


def test_unknown_status_rejected():
    with pytest.raises(ValueError, match="unknown check status"):
        Check("a.b", "ok", None, "")


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert os.listdir(tmp_path) == ["out.json"]


def test_atomic_write_failure_keeps_old_file(tmp_path, monkeypatch):
    target = tmp_path / "out.json"
    target.write_text("old")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["out.json"]


def test_atomic_write_refuses_input_file(tmp_path):
    design = tmp_path / "gains.toml"
    design.write_text("schema = 1\n")
    with pytest.raises(UsageError, match="input file"):
        atomic_write_text(tmp_path / "." / "gains.toml", "x", protected=(design,))
    assert design.read_text() == "schema = 1\n"


def test_atomic_write_refuses_directory(tmp_path):
    with pytest.raises(UsageError, match="directory"):
        atomic_write_text(tmp_path, "x")
