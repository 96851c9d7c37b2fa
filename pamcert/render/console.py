"""Console renderer: a readable summary of a result (verdict, then every check)."""

from __future__ import annotations

from pamcert.checks import Check
from pamcert.formatting import format_margin
from pamcert.result import CertificationResult

__all__ = ["paint", "render_text", "summary_line"]

_COLOURS = {"pass": "32", "fail": "31", "warn": "33", "inconclusive": "35", "skip": "90",
            "certified": "1;32", "not_certified": "1;31", "inconclusive_v": "1;35"}


def paint(text: str, code: str, color: bool) -> str:
    """``text`` in ANSI colour ``code`` (e.g. ``"1;31"``) when ``color``, else unchanged."""
    return f"\x1b[{code}m{text}\x1b[0m" if color else text


def summary_line(result: CertificationResult, *, color: bool = False) -> str:
    """One line per design: verdict, name, path and the failing check ids.

    Examples
    --------
    The line looks like ``NOT CERTIFIED  paper-table1  examples/paper_table1.toml  (failed:
    model.stability, lmi.feasible)``.
    """
    v = result.verdict
    code = _COLOURS["inconclusive_v" if v == "inconclusive" else v]
    text = f"{paint(result.verdict_text, code, color)}  {result.design.name}  " \
           f"{result.design.source.path}"
    bad = result.failing()
    if bad:
        text += "  (" + ("failed: " if bad[0].status == "fail" else "inconclusive: ")
        text += ", ".join(c.id for c in bad[:6]) + (", ..." if len(bad) > 6 else "") + ")"
    return text


def _check_line(c: Check, width: int, color: bool) -> str:
    status = paint(f"{c.status.upper():<12}", _COLOURS[c.status], color)
    return f"  {status} {c.id:<{width}}  {format_margin(c.margin):>10}  {c.message}"


def render_text(result: CertificationResult, *, color: bool = False) -> str:
    """The full console report of one design: the summary line, warnings, every check."""
    lines = [summary_line(result, color=color)]
    for w in result.design.warnings:
        lines.append(f"  warning: {w}")
    width = max((len(c.id) for c in result.checks), default=10)
    lines.append(f"  {'STATUS':<12} {'CHECK':<{width}}  {'MARGIN':>10}  MESSAGE")
    order = {"fail": 0, "inconclusive": 1, "warn": 2, "pass": 3, "skip": 4}
    for c in sorted(result.checks, key=lambda c: order[c.status]):
        lines.append(_check_line(c, width, color))
    total = sum(result.timings.values())
    lines.append(f"  {len(result.checks)} checks, {total:.2f} s")
    return "\n".join(lines) + "\n"
