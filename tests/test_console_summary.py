"""The short console report: verdict line, failures in full, warnings grouped by cause, the
other checks one line each; ``-v`` gives every message; the HTML verdict box groups the same way.
"""

from __future__ import annotations

import dataclasses
import re

import pytest
from conftest import EXAMPLES
from hypothesis import given
from hypothesis import strategies as st

from pamcert.checks import Check
from pamcert.render.console import failure_counts, render_text, summary_line
from pamcert.render.grouping import group_warnings

SIGMA = ("scenario '{s}': cannot decide on this design: sigma = {x} >= max |zeta|_Q^2 = 3.8 "
         "over the constraint box")


@pytest.fixture(scope="module")
def shipped():
    """The shipped example, certified with its scenarios (about 10 s)."""
    import pamcert

    return pamcert.certify(pamcert.load_design(EXAMPLES / "certified.toml"))


def test_shipped_example_reads_in_ten_seconds(shipped):
    text = render_text(shipped, width=100)
    lines = text.splitlines()
    assert len(lines) <= 130, len(lines)
    assert lines[0].startswith('CERTIFIED  design "certified"  ')
    assert "CERTIFIED  certified" not in text
    # every failing or undecided check in full; every warning named in its group's line (id
    # or its pattern with the scenario as *); every other check on its own line
    for c in shipped.failing():
        assert c.message.split()[0] in text
    groups = group_warnings(shipped.checks)
    assert sum(len(g.checks) for g in groups) == sum(c.status == "warn" for c in shipped.checks)
    for c in shipped.checks:
        if c.status in ("pass", "skip"):
            assert any(re.match(rf"\s+{c.status.upper()}\s+{re.escape(c.id)}\s", ln)
                       for ln in lines), c.id
    for g in groups:  # a group's line names its checks (the id, or the short pattern)
        assert (g.checks[0].id if len(g.checks) == 1 else g.ids) in text, g.label
    # the ten sigma-vacuous messages are one line (plus its wrap), not ten paragraphs
    assert text.count("cannot decide") == 1
    assert len([c for c in shipped.checks if "cannot decide on this design" in c.message]) >= 8


def test_verbose_gives_every_message(shipped):
    text = render_text(shipped, width=100, verbose=True)
    flat = " ".join(text.split())
    for c in shipped.checks:
        assert " ".join(c.message.split())[:60] in flat, c.id


def test_cli_verbose_flag(shipped, monkeypatch, capsys):
    import pamcert
    from pamcert.cli.app import main

    monkeypatch.setattr(pamcert, "certify", lambda design, **kw: shipped)
    path = str(EXAMPLES / "certified.toml")
    for argv, most in ((["check", path, "--no-sim"], 130), (["check", path, "--no-sim", "-v"],
                                                            10_000)):
        main(argv)
        out = capsys.readouterr().out
        assert 10 < len(out.splitlines()) <= most


def _checks(draw_ids):
    return [Check(f"sim.{s}.{kind}", "warn", None, SIGMA.format(s=s, x=x))
            for s, kind, x in draw_ids]


@given(st.lists(st.tuples(st.sampled_from(["a", "step-8deg", "mc"]),
                          st.sampled_from(["bound", "lyapunov"]),
                          st.floats(1, 1e9, allow_nan=False)), min_size=1, max_size=12),
       st.lists(st.sampled_from(["the paper's set is not invariant: row 3",
                                 "A3 rate |Δd| ≤ Δ̄d: given — dw_max = 20",
                                 "A6 ranges: given — no [plant.range]",
                                 "A4 sampled-data residual: out of scope — design model"]),
                max_size=4))
def test_every_warning_in_exactly_one_group(sigma_ids, others):
    checks = _checks(sigma_ids) + [Check(f"assume.x{i}", "warn", 0.1, m)
                                   for i, m in enumerate(others)]
    checks.append(Check("lmi.exact", "pass", 1.0, "ok"))
    groups = group_warnings(checks)
    members = [c for g in groups for c in g.checks]
    assert sorted(map(id, members)) == sorted(id(c) for c in checks if c.status == "warn")
    # the sigma messages differ in scenario and number only: one cause
    sigma_groups = [g for g in groups if "σ vacuous" in g.label]
    assert len(sigma_groups) == 1 and len(sigma_groups[0].checks) == len(sigma_ids)
    given_groups = [g for g in groups if g.label.startswith("assumptions given")]
    n_given = sum(": given — " in m for m in others)
    assert (len(given_groups) == 1 and len(given_groups[0].checks) == n_given) or n_given == 0


def test_generic_cause_groups_by_text_with_numbers_masked():
    a = Check("sampled.x.rate", "warn", None, "scenario 'x': residual 3.2 exceeds 1; more")
    b = Check("sampled.y.rate", "warn", None, "scenario 'y': residual 17 exceeds 1; other")
    c = Check("sampled.y.other", "warn", None, "scenario 'y': something else entirely")
    groups = group_warnings([a, b, c])
    assert [len(g.checks) for g in groups] == [2, 1]
    assert groups[0].ids == "sampled.*.rate"


def test_id_pattern_keeps_every_check_recoverable():
    from pamcert.render.grouping import id_pattern

    assert id_pattern(["sim.a.bound", "sim.b.bound"]) == "sim.*.bound"
    assert id_pattern(["assume.dw", "assume.x", "lmi.exact"]) == "assume.{dw, x}, lmi.exact"


def test_summary_line_counts_inconclusive_apart_and_puts_root_causes_first(shipped):
    bad = [Check("sim.a.constraints", "fail", -0.1, "x"), Check("lmi.exact", "fail", -1, "x"),
           Check("sim.budget", "inconclusive", None, "x"),
           Check("assume.w_bound", "fail", -0.5, "x"), Check("sets.input_nonempty", "fail", -2,
                                                            "x")]
    result = dataclasses.replace(shipped, checks=tuple(bad))
    line = summary_line(result)
    assert line.startswith("NOT CERTIFIED") and ' design "certified"  ' in line
    # assume first, the certificate's stages in pipeline order, the simulation last
    assert line.endswith("(4 failed, 1 inconclusive: assume.w_bound, lmi.exact, "
                         "sets.input_nonempty, sim.a.constraints, sim.budget)")
    assert failure_counts([bad[2]]) == "1 inconclusive"


def test_html_verdict_box_groups_warnings(shipped):
    from pamcert.render.html.context import _banner, _check_rows

    box = _banner(shipped, _check_rows(shipped))
    assert sum(g["count"] for g in box["warning_groups"]) == len(box["warnings"])
    assert len(box["warning_groups"]) < len(box["warnings"])
    sigma = [g for g in box["warning_groups"] if "σ vacuous" in g["label"]]
    assert len(sigma) == 1 and sigma[0]["count"] >= 8
