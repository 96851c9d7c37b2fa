"""The README's Python example runs as written (so it cannot rot)."""

from __future__ import annotations

import re

from conftest import ROOT


def python_blocks(markdown: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", markdown, flags=re.S)


def test_readme_python_example_runs(monkeypatch, capsys):
    blocks = python_blocks((ROOT / "README.md").read_text(encoding="utf-8"))
    assert blocks, "the README has no Python example"
    monkeypatch.chdir(ROOT)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - our own README
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "certified"
    assert namespace["table2"].verdict == "not_certified"
    assert namespace["html"].lstrip().lower().startswith("<!doctype html")
    assert namespace["data"]["verdict"] == "certified"
