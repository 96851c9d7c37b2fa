"""The repository explains itself: no citations of documents a clone does not have.

The derivation pamcert certifies lives in docs/derivation.md; code, tests and docs cite its
sections and give reasons, never the tracker's issue numbers or the spec outside the
repository.
"""

from __future__ import annotations

import re

from conftest import ROOT

FORBIDDEN = re.compile("MATH" r"\.md|shared/" "spec|[Ii]ssue" r" [0-9]|correction [0-9]")
SCANNED = ["pamcert", "tests", "docs", "benchmarks", "examples"]


def offending_lines() -> list[str]:
    files = [ROOT / "README.md"] + [p for d in SCANNED for p in (ROOT / d).rglob("*")
                                    if p.is_file() and p.suffix in {".py", ".md", ".toml",
                                                                    ".j2", ".yml", ".yaml"}]
    out = []
    for f in files:
        for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            if FORBIDDEN.search(line):
                out.append(f"{f.relative_to(ROOT)}:{n}: {line.strip()}")
    return out


def test_no_citation_of_documents_outside_the_repository():
    bad = offending_lines()
    assert not bad, "cite docs/derivation.md instead:\n" + "\n".join(bad[:20])


def test_the_pattern_can_fail():
    assert FORBIDDEN.search("see " + "MATH" + ".md §6")
    assert FORBIDDEN.search("as " + "issue" + " 4 requires")
    assert not FORBIDDEN.search("see docs/derivation.md §6 (deviation D3)")


def test_every_cited_section_exists():
    sections = set(re.findall(r"^## (\d+)\.", (ROOT / "docs" / "derivation.md")
                              .read_text(encoding="utf-8"), flags=re.M))
    cited = set()
    for d in ("pamcert", "tests"):
        for p in (ROOT / d).rglob("*.py"):
            cited |= set(re.findall(r"derivation(?:\.md)? §(\d+)", p.read_text(encoding="utf-8")))
    assert cited and cited <= sections, f"cited sections missing from docs: {cited - sections}"
