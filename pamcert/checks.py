"""The unit of a certificate: one :class:`Check` with a status, a margin and a message.

Every stage of the pipeline returns checks. A check that passes must be backed by a test that
could have failed; a check that fails says which condition, by how much, and what to change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = [
    "ROOT_CAUSE_STAGES",
    "STATUSES",
    "Check",
    "cause_rank",
    "verdict_of",
]

Status = Literal["pass", "fail", "warn", "inconclusive", "skip"]
STATUSES: tuple[Status, ...] = ("pass", "fail", "warn", "inconclusive", "skip")

Verdict = Literal["certified", "not_certified", "inconclusive"]

#: stages whose failures explain the others (a premise of the certificate that does not hold,
#: a sampled-data condition): listed first; the certificate's own stages (model, lmi, sets,
#: terminal, bound) follow in pipeline order, the simulation's cross-checks last
ROOT_CAUSE_STAGES: tuple[str, ...] = ("assume", "sampled")


@dataclass(frozen=True)
class Check:
    """One certificate condition and its outcome.

    Parameters
    ----------
    id : str
        Dotted identifier, the first part names the stage (``"lmi.exact"``).
    status : {"pass", "fail", "warn", "inconclusive", "skip"}
    margin : float or None
        Signed distance to failing, documented per check: positive when the condition holds.
    message : str
        What was checked, the numbers, and (on failure) what to change.
    key : str or None
        The design-file key the check is mainly about (used for CI annotations).

    Examples
    --------
    >>> Check("model.stability", "pass", 0.0019, "rho(A_zeta) = 0.998 < 1").stage
    'model'
    """

    id: str
    status: Status
    margin: float | None
    message: str
    key: str | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"unknown check status {self.status!r}")

    @property
    def stage(self) -> str:
        """The pipeline stage, the part of :attr:`id` before the first dot."""
        return self.id.split(".", 1)[0]

    def to_dict(self) -> dict:
        """JSON-serialisable form (schema 1 keys ``id, status, margin, message`` plus ``key``)."""
        margin = None if self.margin is None else float(self.margin)
        return {
            "id": self.id,
            "status": self.status,
            "margin": margin,
            "message": self.message,
            "key": self.key,
        }


def verdict_of(checks: list[Check] | tuple[Check, ...]) -> Verdict:
    """The verdict over a list of checks.

    "certified" only if every check that is not a warn or skip passes; "not_certified" if any
    fails; "inconclusive" otherwise (some check is inconclusive, or there are no checks).

    Examples
    --------
    >>> verdict_of([Check("a.b", "pass", 1.0, ""), Check("a.c", "warn", None, "")])
    'certified'
    >>> verdict_of([Check("a.b", "pass", 1.0, ""), Check("a.c", "inconclusive", None, "")])
    'inconclusive'
    """
    deciding = [c for c in checks if c.status not in ("warn", "skip")]
    if any(c.status == "fail" for c in deciding):
        return "not_certified"
    if not deciding or any(c.status != "pass" for c in deciding):
        return "inconclusive"
    return "certified"


def cause_rank(check: Check) -> int:
    """Where a failing check goes in a list of failures (a stable sort keeps pipeline order
    within a rank): 0 for a root cause (:data:`ROOT_CAUSE_STAGES`), 1 for the certificate's
    stages (``model``, ``lmi``, ``sets``, ``terminal``, ``bound``, ...), 2 for a simulation
    cross-check (``sim.*``), which the others explain.

    Examples
    --------
    >>> [cause_rank(Check(i, "fail", None, "")) for i in ("assume.w_bound", "sets.input_nonempty",
    ...                                                    "sim.a.assumptions")]
    [0, 1, 2]
    """
    if check.stage in ROOT_CAUSE_STAGES:
        return 0
    return 2 if check.stage == "sim" else 1
