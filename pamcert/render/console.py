"""Console renderer: a readable summary of a result (verdict, then every check)."""

from __future__ import annotations

from typing import Any

from pamcert.checks import Check
from pamcert.formatting import format_margin, format_number, location
from pamcert.result import CertificationResult

__all__ = ["DEFAULT_WIDTH", "gains_line", "paint", "render_text", "summary_line", "wrap"]

DEFAULT_WIDTH = 100
"""Line width of the console report when the caller gives none (not a terminal)."""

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
        kind = "failed" if bad[0].status == "fail" else "inconclusive"
        text += f"  ({len(bad)} {kind}: " + ", ".join(c.id for c in bad) + ")"
    return text


def wrap(text: str, width: int, first: int = 0, indent: int = 6) -> list[str]:
    """``text`` in lines of at most ``width`` characters, never breaking a word (a word
    longer than a line stays whole): the first line has ``first`` characters already used, the
    others start with ``indent`` spaces (a hanging indent)."""
    import textwrap

    room = max(width - first, 20)
    lines = textwrap.wrap(text, width=room, break_long_words=False, break_on_hyphens=False)
    if not lines:
        return [""]
    rest = textwrap.wrap(" ".join(lines[1:]), width=max(width - indent, 20),
                         break_long_words=False, break_on_hyphens=False)
    return [lines[0]] + [" " * indent + ln for ln in rest]


def _check_line(result: CertificationResult, c: Check, width: int, color: bool,
                line_width: int) -> str:
    status = paint(f"{c.status.upper():<12}", _COLOURS[c.status], color)
    src = result.design.source
    where = ""
    if c.key:
        line = src.line_of(c.key)
        where = f" [{location(src.path, line, None, c.key).rstrip(':')}]"
    head = f"  {status} {c.id:<{width}}  {format_margin(c.margin):>10}"
    plain = len(f"  {c.status.upper():<12} {c.id:<{width}}  {format_margin(c.margin):>10}  ")
    text = c.message + where
    if plain + len(text) <= line_width:
        return f"{head}  {text}"
    # the message on its own lines under the check, with a hanging indent
    return head + "\n      " + "\n".join(wrap(text, line_width, first=6, indent=6))


def gains_line(g: Any) -> str:
    """The gains the certificate used, with the bandwidths they came from (docs/derivation.md
    §16) when the design file gave them.

    Examples
    --------
    >>> import numpy as np
    >>> from pamcert.design.types import Gains
    >>> gains_line(Gains(k=np.array([70, 10]), beta=np.array([150, 550, 100])))
    'gains k = (70, 10), beta = (150, 550, 100)'
    """
    def fmt(v: Any) -> str:
        return ", ".join(format_number(float(x)) for x in v)

    text = f"gains k = ({fmt(g.k)}), beta = ({fmt(g.beta)})"
    bw = [f"{name} = {format_number(w)} rad/s" for name, w in
          (("omega_c", g.omega_c), ("omega_o", g.omega_o)) if w is not None]
    return text + (f"  (from {', '.join(bw)})" if bw else "")


def render_text(result: CertificationResult, *, color: bool = False,
                width: int | None = None) -> str:
    """The full console report of one design: the summary line, warnings, every check.

    Messages are wrapped to ``width`` columns (default :data:`DEFAULT_WIDTH`) with a hanging
    indent, and each check line ends with the design-file key it is about and its line
    (``[examples/certified.toml:58: mpc.R]``).
    """
    line_width = int(width or DEFAULT_WIDTH)
    lines = [summary_line(result, color=color), "  " + gains_line(result.design.gains)]
    for w in result.design.warnings:
        lines.append("  warning: " + "\n".join(wrap(w, line_width, first=11, indent=6)))
    width = max((len(c.id) for c in result.checks), default=10)
    lines.append(f"  {'STATUS':<12} {'CHECK':<{width}}  {'MARGIN':>10}  MESSAGE")
    order = {"fail": 0, "inconclusive": 1, "warn": 2, "pass": 3, "skip": 4}
    for c in sorted(result.checks, key=lambda c: order[c.status]):
        lines.append(_check_line(result, c, width, color, line_width))
    total = sum(result.timings.values())
    lines.append(f"  {len(result.checks)} checks, {total:.2f} s")
    return "\n".join(lines) + "\n"
