"""JUnit XML renderer: one ``<testsuite>`` per design, one ``<testcase>`` per check.

The layout follows the JUnit XML that Jenkins (xunit-plugin ``junit-10.xsd``), GitLab
(``artifacts:reports:junit``) and the GitHub test-report actions read:

* ``<testsuites name="pamcert" tests failures errors time>`` around everything;
* per design ``<testsuite name=DESIGN-NAME file=PATH tests failures errors skipped time
  timestamp>`` with ``<properties>`` (verdict, sha256, pamcert version);
* per check ``<testcase classname=STAGE name=CHECK-ID file=PATH [line=N]>`` where STAGE is the
  part of the id before the first dot and ``line`` the design-file line of :attr:`Check.key`.

Check status → JUnit outcome:

==============  ===============================================================
pass            passed, the message in ``<system-out>``
warn            passed, ``warning: message`` in ``<system-out>``
fail            ``<failure type="fail" message=...>`` margin and message
inconclusive    ``<error type="inconclusive" message=...>`` margin and message
skip            ``<skipped message=...>``
==============  ===============================================================

A design file that gave no result is a suite with one ``design.load`` testcase carrying an
``<error type="bad_input">`` (or ``type="internal"``).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import TYPE_CHECKING

from pamcert._version import __version__
from pamcert.checks import Check
from pamcert.formatting import format_margin
from pamcert.render.common import InputError
from pamcert.result import CertificationResult

if TYPE_CHECKING:
    from pamcert.comparison import DesignDiff

__all__ = [
    "check_testcase",
    "design_testsuite",
    "diff_testsuite",
    "error_testsuite",
    "render_diff_junit",
    "render_junit",
    "render_suites",
    "xml_text",
]

# Characters XML 1.0 cannot carry at all (even escaped): C0 controls except TAB, LF, CR,
# surrogates, U+FFFE and U+FFFF.
_XML_INVALID = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def xml_text(text: str) -> str:
    """``text`` with ANSI colour codes and characters XML 1.0 cannot carry removed.

    Examples
    --------
    >>> xml_text("a\\x1b[31mb\\x1b[0m\\x00c")
    'abc'
    """
    return _XML_INVALID.sub("", _ANSI.sub("", text))


def _el(parent: ET.Element | None, tag: str, attrs: dict[str, object] | None = None,
        text: str | None = None) -> ET.Element:
    clean = {k: xml_text(str(v)) for k, v in (attrs or {}).items() if v is not None}
    el = ET.Element(tag, clean) if parent is None else ET.SubElement(parent, tag, clean)
    if text is not None:
        el.text = xml_text(text)
    return el


def _first_line(text: str, limit: int = 200) -> str:
    line = text.strip().splitlines()[0] if text.strip() else ""
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _detail(check: Check) -> str:
    lines = [f"status: {check.status}", f"margin: {format_margin(check.margin)}"]
    if check.key:
        lines.append(f"key: {check.key}")
    lines.append(check.message)
    return "\n".join(lines) + "\n"


def _seconds(t: float) -> str:
    return f"{max(float(t), 0.0):.3f}"


def check_testcase(suite: ET.Element, result: CertificationResult, check: Check) -> ET.Element:
    """Append the ``<testcase>`` of one check to ``suite``."""
    src = result.design.source
    case = _el(suite, "testcase", {"classname": check.stage, "name": check.id,
                                   "file": src.path, "line": src.line_of(check.key)})
    message = _first_line(check.message)
    if check.status == "fail":
        _el(case, "failure", {"type": "fail", "message": message}, _detail(check))
    elif check.status == "inconclusive":
        _el(case, "error", {"type": "inconclusive", "message": message}, _detail(check))
    elif check.status == "skip":
        _el(case, "skipped", {"message": message})
    else:  # pass, warn
        prefix = "warning: " if check.status == "warn" else ""
        _el(case, "system-out", None, prefix + _detail(check))
    return case


def design_testsuite(result: CertificationResult, index: int) -> ET.Element:
    """The ``<testsuite>`` of one design."""
    checks = result.checks
    src = result.design.source
    suite = _el(None, "testsuite", {
        "name": result.design.name,
        "file": src.path,
        "id": index,
        "package": "pamcert",
        "tests": len(checks),
        "failures": sum(c.status == "fail" for c in checks),
        "errors": sum(c.status == "inconclusive" for c in checks),
        "skipped": sum(c.status == "skip" for c in checks),
        "time": _seconds(sum(result.timings.values())),
        "timestamp": result.provenance.get("timestamp"),
    })
    props = _el(suite, "properties")
    for name, value in (("verdict", result.verdict), ("verdict_text", result.verdict_text),
                        ("simulated", "true" if result.simulated else "false"),
                        ("path", src.path),
                        ("sha256", src.sha256), ("pamcert_version", __version__)):
        _el(props, "property", {"name": name, "value": value})
    for c in checks:
        check_testcase(suite, result, c)
    out = "".join(f"warning: {w}\n" for w in result.design.warnings)
    if not result.simulated:
        out += f"{result.verdict_text}\n"
    if out:
        _el(suite, "system-out", None, out)
    return suite


def error_testsuite(error: InputError, index: int) -> ET.Element:
    """The ``<testsuite>`` of a design file that gave no result."""
    suite = _el(None, "testsuite", {"name": error.path, "file": error.path, "id": index,
                                    "package": "pamcert", "tests": 1, "failures": 0,
                                    "errors": 1, "skipped": 0, "time": _seconds(0.0)})
    case = _el(suite, "testcase", {"classname": "design", "name": "design.load",
                                   "file": error.path, "line": error.line})
    _el(case, "error", {"type": error.kind, "message": _first_line(error.one_line())},
        error.one_line() + "\n")
    return suite


def render_junit(results: Sequence[CertificationResult], errors: Sequence[InputError] = (),
                 *, name: str = "pamcert") -> str:
    """The JUnit XML document for a run (UTF-8 text with an XML declaration).

    Parameters
    ----------
    results : sequence of CertificationResult
        One test suite each, in order.
    errors : sequence of InputError
        Design files that gave no result; one test suite each, after the results.
    name : str
        The ``name`` of the ``<testsuites>`` root.
    """
    suites = [design_testsuite(r, i) for i, r in enumerate(results)]
    suites += [error_testsuite(e, len(results) + i) for i, e in enumerate(errors)]
    return render_suites(suites, name=name)


def render_suites(suites: Sequence[ET.Element], *, name: str = "pamcert") -> str:
    """Wrap ``<testsuite>`` elements in ``<testsuites>`` with the totals, serialised."""
    total = {k: sum(int(s.get(k, "0")) for s in suites) for k in ("tests", "failures",
                                                                   "errors")}
    root = _el(None, "testsuites", {
        "name": name, **total,
        "time": _seconds(sum(float(s.get("time", "0")) for s in suites))})
    root.extend(suites)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(
        root, encoding="unicode") + "\n"


def render_diff_junit(diffs: Sequence[DesignDiff], errors: Sequence[InputError] = (), *,
                      name: str = "pamcert diff") -> str:
    """JUnit XML for ``pamcert diff``: one suite per compared design, one testcase per check;
    a regression is a ``<failure type="regression">``.

    A suite is named ``diff <HEAD design name>``; each testcase's ``<system-out>`` gives the
    status and margin before and after, the suite's the changed parameters. Pairs that could
    not be compared are error suites as in :func:`render_junit`.
    """
    suites = [diff_testsuite(d, i) for i, d in enumerate(diffs)]
    suites += [error_testsuite(e, len(diffs) + i) for i, e in enumerate(errors)]
    return render_suites(suites, name=name)


def diff_testsuite(diff: DesignDiff, index: int = 0) -> ET.Element:
    """The ``<testsuite>`` of one compared design."""
    from pamcert.formatting import format_value

    head, base = diff.head, diff.base
    src = head.design.source
    reg = diff.regressions
    suite = _el(None, "testsuite", {
        "name": f"diff {head.design.name}", "file": src.path, "id": index,
        "package": "pamcert",
        "tests": len(diff.checks), "failures": len(reg), "errors": 0, "skipped": 0,
        "time": _seconds(sum(head.timings.values()) + sum(base.timings.values())),
        "timestamp": head.provenance.get("timestamp")})
    props = _el(suite, "properties")
    for pname, value in (("base", base.design.source.path), ("head", src.path),
                         ("base_verdict", base.verdict), ("head_verdict", head.verdict),
                         ("max_margin_drop", f"{diff.max_margin_drop:g}"),
                         ("pamcert_version", __version__)):
        _el(props, "property", {"name": pname, "value": value})
    for c in diff.checks:
        stage = c.id.split(".", 1)[0]
        case = _el(suite, "testcase", {"classname": stage, "name": c.id, "file": src.path,
                                       "line": src.line_of(c.key)})
        before = f"{c.old_status or 'not run'} {format_margin(c.old_margin)}"
        after = f"{c.new_status or 'not run'} {format_margin(c.new_margin)}"
        detail = f"before: {before}\nafter: {after}\n" + (f"{c.reason}\n" if c.reason else "")
        if c.regression:
            _el(case, "failure", {"type": "regression", "message": f"{c.id}: {c.reason}"},
                detail)
        else:
            _el(case, "system-out", None, detail)
    changed = "".join(f"{p.key}: {format_value(p.old)} -> {format_value(p.new)}\n"
                      for p in diff.parameters) or "no parameter changed\n"
    _el(suite, "system-out", None, "changed parameters:\n" + changed)
    return suite
