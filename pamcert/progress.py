"""The one progress-callback signature of long computations.

A stage that takes long (terminal-set iterations, simulations, Monte Carlo, sweeps) accepts
an optional ``progress`` callable and calls it as ``progress(stage, done, total, label)``:
``stage`` names the work (``"terminal"``, ``"simulation"``), ``done`` counts finished units,
``total`` is their number (None when unknown, e.g. iterations until convergence) and
``label`` says what was just finished. Stages never print; the command line turns the calls
into a progress line.
"""

from __future__ import annotations

from typing import Protocol

__all__ = ["Progress"]


class Progress(Protocol):
    """``progress(stage, done, total, label)``."""

    def __call__(self, stage: str, done: int, total: int | None, label: str) -> None: ...
