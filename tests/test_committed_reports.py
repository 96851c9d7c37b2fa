"""reports/ holds the report of every shipped example, and it is up to date.

Regenerate with ``pamcert report examples/*.toml``.
"""

import hashlib

import pytest
from conftest import EXAMPLES, ROOT

from pamcert.design.loader import load_design
from pamcert.pipeline import certify
from pamcert.render.html.context import read_report_metadata

REGENERATE = "regenerate with: pamcert report examples/*.toml"
# the design files (sweep_*.toml are sweep files: pamcert sweep)
EXAMPLE_FILES = sorted(p for p in EXAMPLES.glob("*.toml") if not p.name.startswith("sweep_"))


def test_every_example_has_a_report():
    names = {load_design(f).name for f in EXAMPLE_FILES}
    have = {p.stem for p in (ROOT / "reports").glob("*.html")}
    assert names <= have, f"missing reports for {sorted(names - have)}; {REGENERATE}"


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_committed_report_matches_a_fresh_run(path):
    design = load_design(path)
    report = ROOT / "reports" / f"{design.name}.html"
    meta = read_report_metadata(report.read_text(encoding="utf-8"))
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    assert meta.get("design-sha256") == sha, f"{report} is of another version of {path}; " \
                                              f"{REGENERATE}"
    fresh = certify(design)
    assert meta.get("verdict") == fresh.verdict, f"{report}: {REGENERATE}"
    assert int(meta.get("checks", -1)) == len(fresh.checks), f"{report}: {REGENERATE}"
