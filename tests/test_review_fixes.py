"""What a reviewer hit: times print as people write them, a check about an array element
points at that array's line, an empty terminal set is described in a sentence, and every
command states the same default QP solver."""

from __future__ import annotations

import re
from types import SimpleNamespace

from conftest import EXAMPLES

from pamcert.simulation.checks import check_constraints


def test_violation_time_prints_without_float_noise():
    T, step = 0.01, 35
    t = step * T
    assert repr(t) == "0.35000000000000003"  # the float the metrics hold
    row = SimpleNamespace(violations=3, max_abs=0.3, bound=0.26)
    cm = SimpleNamespace(worst_relative_excess=0.15, violation_steps=3, worst_row="theta",
                         rows={"theta": row}, first_violation_step=step,
                         first_violation_time=t, worst_step=36)
    metrics = SimpleNamespace(constraints=cm, qp=SimpleNamespace(not_solved_steps=0),
                              saturated_steps=0)
    run = SimpleNamespace(metrics=metrics, info={})
    c = check_constraints(None, SimpleNamespace(name="s"), run, "sim.s")
    assert c.status == "fail"
    assert "t = 0.35 s" in c.message and "0.3500000" not in c.message


def test_a_check_on_an_array_element_points_at_the_array_line():
    import pamcert

    design = pamcert.load_design(EXAMPLES / "certified.toml")
    lines = (EXAMPLES / "certified.toml").read_text().splitlines()
    eps_line = next(i for i, ln in enumerate(lines, 1) if re.match(r"eps_max\s*=", ln))
    header = next(i for i, ln in enumerate(lines, 1) if ln.strip() == "[constraints]")
    assert eps_line != header
    for k in ("constraints.eps_max[0]", "constraints.eps_max[2]", "constraints.eps_max"):
        assert design.source.line_of(k) == eps_line


def test_empty_terminal_set_is_a_sentence():
    from pamcert.certificate.qp import EMPTY_TERMINAL_ROW
    from pamcert.simulation.mpc import infeasible_row_text

    text = infeasible_row_text(EMPTY_TERMINAL_ROW, 1.0)
    assert "violates row" not in text and text.startswith("the terminal set")
    assert "is empty, so no state satisfies" in text


def test_one_default_qp_solver_everywhere():
    from pamcert.cli.app import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    defaults = {}
    for name in ("check", "diff", "report", "simulate", "sweep", "tune"):
        opt = next(a for a in sub[name]._actions if a.dest == "qp_solver")
        defaults[name] = opt.default
        assert "default daqp" in opt.help, name
    assert set(defaults.values()) == {"daqp"}, defaults
    readme = (EXAMPLES.parent / "README.md").read_text()
    assert "default stays Clarabel" not in readme
    # every README sentence that speaks of the solvers' default names DAQP as it
    sentences = re.split(r"(?<=[.;])\s", " ".join(readme.split()))
    about = [s for s in sentences if "default" in s and re.search(r"DAQP|[Cc]larabel", s)]
    assert about and all("DAQP" in s for s in about), about
