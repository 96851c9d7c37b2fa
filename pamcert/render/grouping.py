"""Warnings grouped by their cause, for the short console report and the HTML verdict box.

Many warnings of a certified design say the same thing about different scenarios ("cannot
decide on this design: sigma = ..." for every sigma-based cross-check of every scenario). A
reader needs the cause once, with the checks it concerns, not the message ten times. The
grouping is generic: the cause of a warning is read from its message (the scenario prefix
removed, numbers masked), so a new stage or a new scenario needs no entry here; a few known
causes only get a shorter, clearer label.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from pamcert.checks import Check

__all__ = ["WarningGroup", "cause_of", "group_warnings", "id_pattern"]

#: "Monte Carlo, 8 runs of scenario 'x' (seed 1): warn: 8; e.g. run 0 (seed 2): " and
#: "scenario 'x': " — the part of a message that names where, not why.
_PREFIXES = (
    re.compile(r"^Monte Carlo, \d+ runs of scenario '[^']*' \(seed [^)]*\): [^;]*; "
               r"e\.g\. run \d+ \(seed [^)]*\): "),
    re.compile(r"^scenario '[^']*': "),
)
#: the assumption ledger's form "A3 disturbance rate |Δd| ≤ Δ̄d: given — ..."
_LEDGER = re.compile(r"^A\d+ [^:]*: (\w[\w -]*?) — ")
_NUMBER = re.compile(r"[-+]?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?")

#: known causes (a phrase of the message) -> the label a reader understands at once
KNOWN_CAUSES: tuple[tuple[str, str], ...] = (
    ("cannot decide on this design",
     "σ-based cross-checks: cannot decide (σ vacuous)"),
    ("is outside the local bound's assumptions",
     "local-bound cross-checks: plant outside their assumptions"),
    ("informational", "informational comparison with the paper"),
)


def _strip_prefix(message: str) -> str:
    for rx in _PREFIXES:
        message = rx.sub("", message, count=1)
    return message


def cause_of(check: Check) -> tuple[str, str]:
    """The cause of a (warning) check: a grouping key and a one-line label.

    Examples
    --------
    >>> cause_of(Check("sim.a.bound", "warn", None, "scenario 'a': cannot decide on this "
    ...                "design: sigma = 3 >= 2"))[0]
    'known:cannot decide on this design'
    >>> cause_of(Check("assume.dw", "warn", None, "A3 rate |Δd| ≤ Δ̄d: given — dw_max = 2"))
    ('ledger:given', 'assumptions given, not proved')
    """
    text = _strip_prefix(check.message)
    for phrase, label in KNOWN_CAUSES:
        if phrase in text:
            return f"known:{phrase}", label
    m = _LEDGER.match(text)
    if m:
        status = m.group(1)
        label = ("assumptions given, not proved" if status == "given"
                 else f"assumptions {status}")
        return f"ledger:{status}", label
    # the first clause of the message, its numbers masked: the same sentence about another
    # scenario or another value is the same cause
    first = re.split(r"[:;]| — |\. ", text, maxsplit=1)[0].strip()
    key = _NUMBER.sub("#", first)
    return f"text:{check.stage}:{key}", first


def id_pattern(ids: Sequence[str]) -> str:
    """The check ids of a group, short: the middle parts of three-part ids (the scenario)
    become ``*``, and two-part ids of one stage share it in braces.

    Examples
    --------
    >>> id_pattern(["sim.a.bound", "sim.b.bound", "sim.a.lyapunov"])
    'sim.*.bound, sim.*.lyapunov'
    >>> id_pattern(["assume.dw", "assume.initial_state"])
    'assume.{dw, initial_state}'
    >>> id_pattern(["assume.dw"])
    'assume.dw'
    """
    out: list[str] = []
    by_stage: dict[str, list[str]] = {}
    for i in ids:
        parts = i.split(".")
        if len(parts) >= 3:
            out.append(f"{parts[0]}.*.{parts[-1]}")
        elif len(parts) == 2:
            by_stage.setdefault(parts[0], []).append(parts[1])
            out.append(f"stage:{parts[0]}")
        else:
            out.append(i)
    text = []
    for item in dict.fromkeys(out):
        if item.startswith("stage:"):
            stage = item[len("stage:"):]
            names = list(dict.fromkeys(by_stage[stage]))
            text.append(f"{stage}.{names[0]}" if len(names) == 1
                        else f"{stage}.{{{', '.join(names)}}}")
        else:
            text.append(item)
    return ", ".join(text)


@dataclass(frozen=True)
class WarningGroup:
    """Warnings with one cause.

    Attributes
    ----------
    key : str
        Grouping key (see :func:`cause_of`).
    label : str
        The cause, in one line.
    checks : tuple of Check
        The checks of the group, in result order.
    """

    key: str
    label: str
    checks: tuple[Check, ...]

    @property
    def ids(self) -> str:
        """The group's check ids, short (:func:`id_pattern`)."""
        return id_pattern([c.id for c in self.checks])


def group_warnings(checks: Sequence[Check]) -> list[WarningGroup]:
    """The ``warn`` checks of ``checks`` grouped by cause, groups in order of first
    appearance, every warning in exactly one group."""
    groups: dict[str, list[Check]] = {}
    labels: dict[str, str] = {}
    for c in checks:
        if c.status != "warn":
            continue
        key, label = cause_of(c)
        groups.setdefault(key, []).append(c)
        labels.setdefault(key, label)
    return [WarningGroup(k, labels[k], tuple(cs)) for k, cs in groups.items()]
