"""The CI-log progress lines and the up-front simulation estimate."""

from __future__ import annotations

import dataclasses
import io
import time

from conftest import EXAMPLES

from pamcert.cli.progress import TerminalProgress
from pamcert.progress import ProgressEvent


def test_plain_progress_lines_when_not_a_terminal():
    """Not a terminal: a plain line when a stage starts, then repeated lines from the
    heartbeat while the work goes on (here every 0.05 s), none after clear()."""
    out = io.StringIO()
    p = TerminalProgress(out, interval=0.05)
    p(ProgressEvent("terminal", 1, None, "30 rows"))
    assert out.getvalue().splitlines()[-1].endswith("terminal: iteration 1 30 rows")
    p(ProgressEvent("simulation", 250, 26800, "step-8deg / rh-eso-mpc: step 250/1,000"))
    lines = out.getvalue().splitlines()
    assert lines[-1].startswith("pamcert: [") and "250/26,800 (1 %)" in lines[-1]
    for _ in range(400):  # the heartbeat repeats the last state
        if out.getvalue().count("250/26,800") >= 3:
            break
        time.sleep(0.01)
    assert out.getvalue().count("250/26,800") >= 3
    p.clear()
    n = len(out.getvalue())
    time.sleep(0.2)
    assert len(out.getvalue()) == n
    assert "\r" not in out.getvalue() and "\x1b" not in out.getvalue()


def test_an_over_budget_estimate_refuses_the_simulation_up_front():
    """A budget below the timed probe's estimate: no scenario runs and sim.budget
    (inconclusive) explains the estimate and what to change; a large budget runs them."""
    from pamcert.design.loader import load_design
    from pamcert.pipeline import certify, simulation_steps_split

    d = load_design(EXAMPLES / "certified.toml")
    d = dataclasses.replace(d, monte_carlo=None, scenarios=tuple(
        dataclasses.replace(s, duration=1.0) for s in d.scenarios[:2]))
    assert simulation_steps_split(d) == (200, 300)  # step: mpc + adrc; sine: mpc + adrc + pd
    res = certify(d, max_sim_seconds=1e-9)
    budget = {c.id: c for c in res.checks}["sim.budget"]
    assert budget.status == "inconclusive" and budget.margin < 0
    assert "none of them was run" in budget.message and "200 MPC steps" in budget.message
    assert res.simulation is None and res.verdict == "inconclusive" and not res.simulated
    assert not any(c.id.startswith("sim.step-8deg") for c in res.checks)
    res = certify(d, max_sim_seconds=1e6)
    assert "sim.budget" not in {c.id for c in res.checks} and res.simulated
    assert "simulation.estimate" in res.timings


def test_sweep_progress_line():
    """The sweep's progress line: points done of those to compute, rate, ETA, and the skipped
    and error counts only when there are any (the strings are written out by hand)."""
    from pamcert.cli.sweep import format_sweep_progress

    e = ProgressEvent("sweep", 3, 12, skipped=0, errors=0, elapsed_s=6.0, rate=0.5, eta_s=18.0)
    assert format_sweep_progress(e) == "3/12 (25%)  0.50 pts/s  ETA 18 s"
    e = ProgressEvent("sweep", 12, 12, skipped=4, errors=2, rate=2.0, eta_s=None)
    assert format_sweep_progress(e) == "12/12 (100%)  2.00 pts/s  ETA ?  (4 skipped)  2 errors"
    assert format_sweep_progress(ProgressEvent("sweep", 0, 0, rate=0.0)).startswith("0/0 (100%)")
