"""reports/ holds the report of every shipped example, as a fresh run decides it.

The committed reports are reproducible outputs: generated with ``SOURCE_DATE_EPOCH`` set, they
depend only on the design files and the software. Bytes, however, also depend on the exact
versions of numpy, scipy, the solvers and matplotlib (SVG coordinates and solver iterates move
in their last digits between releases), and a fresh install resolves the newest ones. So the
test regenerates the reports with the command and the epoch the committed ones record and
compares what the software *decides*: the verdict, every check's id and status in order, every
margin to the precision the report prints, the number of figures and the command line.
Byte-identity for the same software is tested separately (two runs, same bytes).
"""

from __future__ import annotations

import math
import shlex
import shutil
from datetime import datetime
from html.parser import HTMLParser

import pytest
from conftest import EXAMPLES, ROOT

from pamcert import load_design
from pamcert.cli import main
from pamcert.render.html.context import read_report_metadata

# the design files (sweep_*.toml are sweep files: pamcert sweep)
EXAMPLE_FILES = sorted(p for p in EXAMPLES.glob("*.toml") if not p.name.startswith("sweep_"))
REPORTS = ROOT / "reports"


COMMAND = "pamcert report examples/certified*.toml examples/paper_*.toml"


def regenerate_hint(epoch: int | str) -> str:
    return f"regenerate with: SOURCE_DATE_EPOCH={epoch} {COMMAND}"


def committed_run() -> tuple[int, list[str]]:
    """The ``SOURCE_DATE_EPOCH`` and the command line the committed reports were written with
    (both are recorded in every report; the command as the shell expanded it)."""
    runs = set()
    for report in REPORTS.glob("*.html"):
        meta = read_report_metadata(report.read_text(encoding="utf-8"))
        runs.add((meta.get("generated"), meta.get("command")))
    if len(runs) != 1 or None in next(iter(runs)):
        pytest.fail(f"the committed reports come from different runs or record no time stamp "
                    f"and command {sorted(map(str, runs))}; {regenerate_hint(1765000000)}",
                    pytrace=False)
    stamp, command = runs.pop()
    return int(datetime.fromisoformat(stamp).timestamp()), shlex.split(command)


def committed_epoch() -> int:
    return committed_run()[0]


def test_every_example_has_a_report():
    names = {load_design(f).name for f in EXAMPLE_FILES}
    have = {p.stem for p in REPORTS.glob("*.html")}
    assert names <= have, f"missing reports for {sorted(names - have)}; " \
                          f"{regenerate_hint(committed_epoch())}"


@pytest.fixture(scope="module")
def fresh_reports(tmp_path_factory):
    """The README's command run once in a copy of the examples folder, with the epoch of the
    committed reports."""
    epoch, command = committed_run()
    assert command[:2] == ["pamcert", "report"], command
    work = tmp_path_factory.mktemp("regenerate")
    (work / "examples").mkdir()
    for f in EXAMPLE_FILES:
        shutil.copy2(f, work / "examples" / f.name)
    mp = pytest.MonkeyPatch()
    mp.chdir(work)
    mp.setenv("SOURCE_DATE_EPOCH", str(epoch))
    try:
        code = main(command[1:])
    finally:
        mp.undo()
    assert code in (0, 1), f"pamcert report exited {code}"
    return work / "reports", epoch


# Margins are printed with 3 significant digits (formatting.format_margin): a difference below
# half a unit in the third digit cannot change what a reviewer reads, so margins agree when
# |a - b| <= MARGIN_RTOL * max(|a|, |b|). The LMI margins are the exception: they are
# lambda_min(S) / lambda_max(P) of an LMI proved in exact arithmetic, of order 1e-15..1e-17,
# i.e. at the float resolution of lambda_min(S) itself (eps * ||A||^2 relative to lambda_max(P));
# their value is solver noise and only their sign (the check's status) is a decision.
MARGIN_RTOL = 5e-3
SIGN_ONLY_PREFIXES = ("lmi.",)


class _Decisions(HTMLParser):
    """The check rows of a report: (id, status, margin) from the rows' data attributes."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.rows: list[tuple[str, str, float | None]] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "tr" and a.get("data-check") is not None:
            margin = a.get("data-margin") or ""
            self.rows.append((a["data-check"], a.get("data-status") or "",
                              float(margin) if margin else None))


def decisions(html_text: str) -> dict:
    meta = read_report_metadata(html_text)
    parser = _Decisions()
    parser.feed(html_text)
    parser.close()
    return {"verdict": meta.get("verdict"), "checks": int(meta.get("checks", -1)),
            "figures": meta.get("figures"), "command": meta.get("command"),
            "rows": parser.rows}


def margins_agree(check_id: str, a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if check_id.startswith(SIGN_ONLY_PREFIXES):
        return math.copysign(1.0, a) == math.copysign(1.0, b)
    return abs(a - b) <= MARGIN_RTOL * max(abs(a), abs(b))


def decision_differences(committed: dict, fresh: dict) -> list[str]:
    out = [f"{k}: committed {committed[k]!r}, fresh {fresh[k]!r}"
           for k in ("verdict", "checks", "figures", "command") if committed[k] != fresh[k]]
    ids_c = [(i, st) for i, st, _ in committed["rows"]]
    ids_f = [(i, st) for i, st, _ in fresh["rows"]]
    if ids_c != ids_f:
        out.append(f"checks and statuses differ: committed {ids_c}, fresh {ids_f}")
        return out
    for (cid, _, a), (_, _, b) in zip(committed["rows"], fresh["rows"], strict=True):
        if not margins_agree(cid, a, b):
            out.append(f"{cid}: margin committed {a!r}, fresh {b!r}")
    return out


def test_decisions_can_differ():
    """The comparison sees a changed status, a moved margin and a changed figure count."""
    row = [("sets.state_nonempty", "pass", 0.25), ("lmi.feasible", "pass", 1.7e-17)]
    base = {"verdict": "certified", "checks": 2, "figures": "4", "command": "c", "rows": row}
    assert decision_differences(base, dict(base)) == []
    noisy = dict(base, rows=[("sets.state_nonempty", "pass", 0.2504),
                             ("lmi.feasible", "pass", 1.1e-17)])
    assert decision_differences(base, noisy) == []
    moved = dict(base, rows=[("sets.state_nonempty", "pass", 0.26), row[1]])
    assert decision_differences(base, moved) == [
        "sets.state_nonempty: margin committed 0.25, fresh 0.26"]
    failed = dict(base, rows=[("sets.state_nonempty", "fail", -0.1), row[1]])
    assert "checks and statuses differ" in decision_differences(base, failed)[0]
    assert decision_differences(base, dict(base, figures="5")) == [
        "figures: committed '4', fresh '5'"]
    sign = dict(base, rows=[row[0], ("lmi.feasible", "fail", -1e-17)])
    assert decision_differences(base, sign)


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_committed_report_decides_what_a_fresh_run_decides(path, fresh_reports):
    out, epoch = fresh_reports
    name = f"{load_design(path).name}.html"
    committed = decisions((REPORTS / name).read_text(encoding="utf-8"))
    fresh = decisions((out / name).read_text(encoding="utf-8"))
    assert committed["rows"], f"reports/{name} has no check rows; {regenerate_hint(epoch)}"
    differences = decision_differences(committed, fresh)
    if differences:
        pytest.fail(f"reports/{name} decides differently from a fresh run; "
                    f"{regenerate_hint(epoch)}\n" + "\n".join(differences[:20]),
                    pytrace=False)


def test_reports_are_reproducible_for_a_given_epoch(tmp_path, monkeypatch):
    # the property the comparison above rests on: two runs, the same bytes
    design = next(f for f in EXAMPLE_FILES if f.stem == "paper_table1")
    shutil.copy2(design, tmp_path / design.name)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1000000000")
    outs = []
    for _ in range(2):
        assert main(["report", design.name, "-o", "r.html"]) == 1
        outs.append((tmp_path / "r.html").read_bytes())
    assert outs[0] == outs[1]
    assert b'content="2001-09-09T01:46:40+00:00"' in outs[0]


def test_a_bad_source_date_epoch_is_bad_input(tmp_path, monkeypatch, capsys):
    design = next(f for f in EXAMPLE_FILES if f.stem == "paper_table1")
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    assert main(["report", str(design), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err
    assert "SOURCE_DATE_EPOCH='yesterday'" in err and "Traceback" not in err
    assert not (tmp_path / "r.html").exists()
