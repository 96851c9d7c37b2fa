"""Console form of a comparison (``pamcert diff``): verdicts, changed parameters, checks."""

from __future__ import annotations

from pamcert.comparison import DesignDiff
from pamcert.formatting import format_margin, format_value
from pamcert.render.console import paint

__all__ = ["render_diff_text"]


def _side(status: str | None, margin: float | None) -> str:
    if status is None:
        return "(not run)"
    return f"{status} {format_margin(margin)}"


def render_diff_text(diff: DesignDiff, *, color: bool = False) -> str:
    """The console form of a diff: verdicts, changed parameters, checks before → after."""
    b, h = diff.base, diff.head
    lines = [f"pamcert diff  {b.design.source.path}  ->  {h.design.source.path}",
             f"verdict: {b.verdict_text} -> {h.verdict_text}"]
    if diff.parameters:
        lines.append(f"changed parameters ({len(diff.parameters)}):")
        width = max(len(p.key) for p in diff.parameters)
        for p in diff.parameters:
            lines.append(f"  {p.key:<{width}}  {format_value(p.old)} -> {format_value(p.new)}")
    else:
        lines.append("changed parameters: none")
    if diff.checks:
        width = max(len(c.id) for c in diff.checks)
        lines.append(f"checks ({len(diff.checks)}):")
        lines.append(f"  {'CHANGE':<10} {'CHECK':<{width}}  {'BEFORE':<22} AFTER")
        codes = {"regressed": "1;31", "improved": "32", "changed": "33", "new": "36",
                 "gone": "33", "same": "0"}
        for c in diff.checks:
            change = paint(f"{c.change:<10}", codes[c.change], color)
            text = (f"  {change} {c.id:<{width}}  {_side(c.old_status, c.old_margin):<22} "
                    f"{_side(c.new_status, c.new_margin):<22}")
            lines.append((text + "  " + c.reason).rstrip())
    reg = diff.regressions
    if reg:
        lines.append(paint(f"REGRESSION: {len(reg)} check{'s' if len(reg) != 1 else ''} "
                           f"got worse", "1;31", color))
        for c in reg:
            lines.append(f"  {c.id}: {c.reason}")
    else:
        lines.append(paint("no regression", "1;32", color))
    return "\n".join(lines) + "\n"
