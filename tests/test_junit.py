"""JUnit XML output: structure, status mapping, counts, escaping, and the JUnit XSD.

tests/data/junit.xsd is the Jenkins xunit-plugin structure made stricter (fixed child order,
at most one outcome per testcase, numeric counters): what validates there validates for
Jenkins, GitLab and the GitHub JUnit report actions.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import xmlschema
from _results import ALL_STATUSES, KEY_LINES, make_result
from hypothesis import given, settings
from hypothesis import strategies as st

from pamcert.checks import Check
from pamcert.cli.errors import input_error
from pamcert.comparison import diff_results
from pamcert.errors import DesignFileError
from pamcert.render.junit import render_diff_junit, render_junit

XSD = xmlschema.XMLSchema(Path(__file__).parent / "data" / "junit.xsd")


def parse(xml: str) -> ET.Element:
    XSD.validate(xml)  # raises XMLSchemaValidationError with the reason
    return ET.fromstring(xml.encode())


def test_status_mapping_and_attributes():
    root = parse(render_junit([make_result()]))
    assert root.tag == "testsuites"
    (suite,) = root.findall("testsuite")
    assert suite.get("name") == "arm"
    assert suite.get("file") == "designs/gains.toml"
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert list(cases) == [c.id for c in ALL_STATUSES]
    for c in ALL_STATUSES:
        assert cases[c.id].get("classname") == c.id.split(".")[0]
        assert cases[c.id].get("file") == "designs/gains.toml"
    # fail -> <failure type="fail"> with margin and message
    (failure,) = cases["lmi.exact"].findall("failure")
    assert failure.get("type") == "fail"
    assert failure.get("message") == "S has a negative pivot -0.25: reduce k1"
    assert "margin: -0.25" in failure.text and "reduce k1" in failure.text
    assert cases["lmi.exact"].get("line") == str(KEY_LINES["gains.k"])
    # inconclusive -> <error>
    (error,) = cases["sets.state_nonempty"].findall("error")
    assert error.get("type") == "inconclusive" and "inaccurate" in error.text
    assert cases["sets.state_nonempty"].get("line") is None  # key without a known line
    # skip -> <skipped>
    assert cases["bound.finite"].find("skipped").get("message") == "no P"
    # warn -> a pass with the warning in system-out
    warn = cases["bound.informative"]
    assert warn.find("failure") is None and warn.find("error") is None
    assert warn.find("skipped") is None
    assert warn.find("system-out").text.startswith("warning: ")
    # pass -> no outcome element
    ok = cases["model.stability"]
    assert [e.tag for e in ok] == ["system-out"]
    assert ok.get("line") == str(KEY_LINES["gains"])


def test_counts_match_the_checks():
    r1 = make_result()
    r2 = make_result([Check("model.stability", "pass", 0.1, "ok", key="gains")], name="b",
                     path="b.toml", timings={"model": 0.5})
    root = parse(render_junit([r1, r2]))
    suites = root.findall("testsuite")
    assert [s.get("name") for s in suites] == ["arm", "b"]
    expected = [(5, 1, 1, 1), (1, 0, 0, 0)]  # tests, failures, errors, skipped (by hand)
    for s, (n, f, e, k) in zip(suites, expected, strict=True):
        assert (int(s.get("tests")), int(s.get("failures")), int(s.get("errors")),
                int(s.get("skipped"))) == (n, f, e, k)
        assert len(s.findall("testcase")) == n
        assert len(s.findall("testcase/failure")) == f
        assert len(s.findall("testcase/error")) == e
        assert len(s.findall("testcase/skipped")) == k
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("6", "1", "1")
    assert float(suites[0].get("time")) == pytest.approx(1.75, abs=1e-3)
    assert float(root.get("time")) == pytest.approx(2.25, abs=1e-3)
    props = {p.get("name"): p.get("value") for p in suites[0].iter("property")}
    assert props["verdict"] == "not_certified"
    assert props["sha256"] == "ab" * 32


def test_bad_input_file_is_an_error_suite():
    err = input_error("bad.toml", DesignFileError('expected a time such as "10 ms", got 3 m',
                                                  path="bad.toml", key="sampling.T", line=7))
    root = parse(render_junit([make_result()], [err]))
    suite = root.findall("testsuite")[1]
    assert suite.get("name") == "bad.toml" and suite.get("errors") == "1"
    (case,) = suite.findall("testcase")
    assert (case.get("name"), case.get("line")) == ("design.load", "7")
    e = case.find("error")
    assert e.get("type") == "bad_input"
    assert "sampling.T" in e.get("message") and "10 ms" in e.text
    assert root.get("errors") == "2"


def test_internal_error_kind():
    err = input_error("x.toml", ZeroDivisionError("boom"))
    root = parse(render_junit([], [err]))
    assert root.find("testsuite/testcase/error").get("type") == "internal"


def test_schema_rejects_what_reporters_would_misread():
    """The XSD is strict enough to fail: two outcomes in one testcase, a missing counter."""
    good = render_junit([make_result()])
    two = good.replace('<skipped message="no P" />',
                       '<skipped message="no P" /><failure message="x" />')
    assert two != good
    with pytest.raises(xmlschema.XMLSchemaValidationError):
        XSD.validate(two)
    no_tests = good.replace('package="pamcert" tests="5"', 'package="pamcert"')
    assert no_tests != good
    with pytest.raises(xmlschema.XMLSchemaValidationError):
        XSD.validate(no_tests)


def test_hostile_text_is_escaped():
    nasty = 'a <b> & "c" \'d\' ]]> \x1b[31mred\x1b[0m nul\x00 bell\x07 \ud800 ok\n2nd line'
    r = make_result([Check("lmi.exact", "fail", -1.0, nasty, key="gains"),
                     Check("lmi.feasible", "warn", None, nasty)], name='n<a>me"&',
                    path="dir with space/g&.toml")
    root = parse(render_junit([r]))
    f = root.find("testsuite/testcase/failure")
    assert f.get("message") == 'a <b> & "c" \'d\' ]]> red nul bell  ok'  # first line, cleaned
    assert "2nd line" in f.text and "\x1b" not in f.text
    assert root.find("testsuite").get("name") == 'n<a>me"&'


@settings(max_examples=40, deadline=None)
@given(message=st.text(max_size=60), name=st.text(min_size=1, max_size=20),
       margin=st.one_of(st.none(), st.floats(allow_nan=False, allow_infinity=False)))
def test_any_text_gives_valid_junit(message, name, margin):
    r = make_result([Check("lmi.exact", "fail", margin, message, key="gains.k"),
                     Check("sets.x", "pass", margin, message)], name=name)
    root = parse(render_junit([r]))
    assert root.find("testsuite/testcase").get("name") == "lmi.exact"


def test_diff_junit_marks_regressions_as_failures():
    base = make_result([Check("lmi.exact", "pass", 0.02, "ok", key="gains.k"),
                        Check("model.stability", "pass", 0.01, "ok", key="gains")])
    head = make_result([Check("lmi.exact", "fail", -0.01, "bad", key="gains.k"),
                        Check("model.stability", "pass", 0.009, "ok", key="gains")])
    root = parse(render_diff_junit([diff_results(base, head)]))
    suite = root.find("testsuite")
    assert suite.get("name") == "diff arm" and suite.get("failures") == "1"
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    f = cases["lmi.exact"].find("failure")
    assert f.get("type") == "regression" and "pass -> fail" in f.get("message")
    assert "before: pass +0.02" in f.text and "after: fail -0.01" in f.text
    assert cases["model.stability"].find("failure") is None
