"""reports/ holds the report of every shipped example, exactly as a fresh run writes it.

The committed reports are reproducible outputs: generated with ``SOURCE_DATE_EPOCH`` set, they
depend only on the design files and the software, so the test regenerates them with the
command and the epoch the committed reports record (in a copy of the examples folder) and
compares every file byte for byte.
"""

from __future__ import annotations

import difflib
import shlex
import shutil
from datetime import datetime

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


@pytest.mark.parametrize("path", EXAMPLE_FILES, ids=lambda p: p.stem)
def test_committed_report_is_what_a_fresh_run_writes(path, fresh_reports):
    out, epoch = fresh_reports
    name = f"{load_design(path).name}.html"
    committed = (REPORTS / name).read_text(encoding="utf-8")
    fresh = (out / name).read_text(encoding="utf-8")
    if committed != fresh:
        diff = "".join(list(difflib.unified_diff(
            committed.splitlines(keepends=True), fresh.splitlines(keepends=True),
            f"reports/{name}", "fresh run", n=0))[:40])
        pytest.fail(f"reports/{name} differs from a fresh run; {regenerate_hint(epoch)}\n{diff}",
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
