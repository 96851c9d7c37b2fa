"""How much closed-loop work one certification may do, by default.

Design files may come from untrusted pull requests: a file that asks for hours of simulation
must not keep CI busy. The defaults live here, once, for the pipeline and the command line.
"""

from __future__ import annotations

__all__ = ["DEFAULT_MAX_SIM_SECONDS", "DEFAULT_MAX_SIM_STEPS"]

DEFAULT_MAX_SIM_STEPS = 2_000_000
"""Closed-loop steps a certification may simulate by default, over every scenario, controller
and Monte Carlo run (about 10 minutes with Clarabel on one core)."""

DEFAULT_MAX_SIM_SECONDS = 600.0
"""Wall-clock seconds ``pamcert check`` lets the simulation stage take by default: a timed
probe refuses a design estimated above it before the runs, and the runs stop when it passes
(``sim.budget`` is then inconclusive and says what was and was not run)."""
