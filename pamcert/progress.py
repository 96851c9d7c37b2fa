"""The one progress event of long computations, and the callbacks that carry it.

Long work (terminal-set iterations, simulations, Monte Carlo, a batch of designs, sweeps)
reports its progress as a :class:`ProgressEvent`: ``stage`` names the work (``"terminal"``,
``"simulation"``, ``"designs"``, ``"sweep"``), ``done`` counts finished units, ``total`` is
their number (None when unknown, e.g. iterations until convergence) and ``label`` says what
was just finished; a sweep adds its counts and rates. A consumer is a :class:`Progress`
callback, ``progress(event)``. Inside one stage the stage name is fixed, so the stage's
functions take the shorter :data:`StageProgress` counter ``progress(done, total, label)``,
which :func:`stage_progress` binds to a :class:`Progress` callback. Computations never print;
the command line formats the events (``pamcert.cli.progress``, ``pamcert.cli.sweep``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

__all__ = ["Progress", "ProgressEvent", "StageProgress", "stage_progress"]


@dataclass(frozen=True)
class ProgressEvent:
    """One progress report.

    Attributes
    ----------
    stage : str
        The work under way (``"terminal"``, ``"simulation"``, ``"designs"``, ``"sweep"``).
    done : int
        Units finished so far (iterations, closed-loop steps, designs, sweep points).
    total : int or None
        Units to do; None when unknown (an iteration that runs until it converges).
    label : str
        What was just finished (e.g. ``"30 rows"``, ``"step-8deg / rh-eso-mpc: step 250/1,000"``).
    skipped, errors, chunks_done : int
        Sweep counts: points already stored (not recomputed), error rows written, chunks
        written (0 for the other stages).
    elapsed_s, rate, eta_s : float or None
        Seconds since the work started, units per second, and the estimated seconds left
        (None when not measured or not yet known).
    """

    stage: str
    done: int
    total: int | None = None
    label: str = ""
    skipped: int = 0
    errors: int = 0
    chunks_done: int = 0
    elapsed_s: float | None = None
    rate: float | None = None
    eta_s: float | None = None


class Progress(Protocol):
    """``progress(event)``: receives every :class:`ProgressEvent`."""

    def __call__(self, event: ProgressEvent, /) -> None: ...


StageProgress = Callable[[int, "int | None", str], None]
"""``progress(done, total, label)``: the progress of one stage, its name bound by
:func:`stage_progress`."""


def stage_progress(progress: Progress | None, stage: str) -> StageProgress | None:
    """The counter of one stage that sends :class:`ProgressEvent` s named ``stage`` to
    ``progress`` (None when there is no ``progress``).

    Examples
    --------
    >>> seen = []
    >>> stage_progress(seen.append, "terminal")(3, None, "30 rows")
    >>> seen[0].stage, seen[0].done, seen[0].total, seen[0].label
    ('terminal', 3, None, '30 rows')
    """
    if progress is None:
        return None

    def report(done: int, total: int | None, label: str) -> None:
        progress(ProgressEvent(stage, done, total, label))

    return report
