"""The repository explains itself: no citations of documents a clone does not have.

The derivation pamcert certifies lives in docs/derivation.md; code, tests and docs cite its
sections and give reasons, never the tracker's issue numbers or the spec outside the
repository.
"""

from __future__ import annotations

import ast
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


MAX_FUNCTION_CODE_LINES = 100
# Functions still over the limit, in modules another line of work is changing; each is
# (path relative to the repository, function name). Remove an entry once it is split.
LONG_FUNCTIONS_ALLOWED: set[tuple[str, str]] = set()


def function_code_lines(source: str) -> list[tuple[str, int]]:
    """(name, lines of code) for every function in ``source``.

    Lines of code exclude the docstring, blank lines and lines holding only a comment.
    """
    lines = source.splitlines()
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        body = node.body
        if ast.get_docstring(node, clean=False) is not None:
            first = body[1].lineno if len(body) > 1 else node.end_lineno + 1
        else:
            first = body[0].lineno
        code = [ln for ln in lines[first - 1:node.end_lineno]
                if ln.strip() and not ln.strip().startswith("#")]
        out.append((node.name, len(code)))
    return out


def test_functions_have_at_most_100_lines_of_code():
    too_long = []
    for p in sorted((ROOT / "pamcert").rglob("*.py")):
        rel = p.relative_to(ROOT).as_posix()
        for name, n in function_code_lines(p.read_text(encoding="utf-8")):
            if n > MAX_FUNCTION_CODE_LINES and (rel, name) not in LONG_FUNCTIONS_ALLOWED:
                too_long.append(f"{rel}: {name} has {n} lines of code")
    assert not too_long, "split into named helpers:\n" + "\n".join(too_long)


def test_the_function_length_count_can_fail():
    body = "".join(f"    x{i} = {i}\n" for i in range(101))
    source = 'def f():\n    """Doc.\n\n    More doc.\n    """\n\n    # note\n' + body
    assert function_code_lines(source) == [("f", 101)]
    assert function_code_lines("def g():\n    return 1\n") == [("g", 1)]
