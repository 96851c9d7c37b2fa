"""Console renderer: a readable summary of a result (verdict, then every check)."""

from __future__ import annotations

from typing import Any

from pamcert.checks import Check
from pamcert.formatting import format_margin, format_number, location
from pamcert.result import CertificationResult

__all__ = ["DEFAULT_WIDTH", "failure_counts", "gains_line", "paint", "render_text",
           "summary_line", "wrap"]

DEFAULT_WIDTH = 100
"""Line width of the console report when the caller gives none (not a terminal)."""

_COLOURS = {"pass": "32", "fail": "31", "warn": "33", "inconclusive": "35", "skip": "90",
            "certified": "1;32", "not_certified": "1;31", "inconclusive_v": "1;35"}


def paint(text: str, code: str, color: bool) -> str:
    """``text`` in ANSI colour ``code`` (e.g. ``"1;31"``) when ``color``, else unchanged."""
    return f"\x1b[{code}m{text}\x1b[0m" if color else text


def failure_counts(bad: list[Check]) -> str:
    """``"2 failed, 1 inconclusive"``: failing checks counted apart from undecided ones.

    Examples
    --------
    >>> failure_counts([Check("a.b", "fail", -1.0, ""), Check("a.c", "inconclusive", None, "")])
    '1 failed, 1 inconclusive'
    """
    n_fail = sum(c.status == "fail" for c in bad)
    n_inc = sum(c.status == "inconclusive" for c in bad)
    parts = ([f"{n_fail} failed"] if n_fail else []) + (
        [f"{n_inc} inconclusive"] if n_inc else [])
    return ", ".join(parts)


def summary_line(result: CertificationResult, *, color: bool = False) -> str:
    """One line per design: verdict, ``design "name"``, path and the failing check ids (root
    causes first, see :meth:`~pamcert.result.CertificationResult.failing`).

    Examples
    --------
    The line looks like ``NOT CERTIFIED  design "paper-table1"  examples/paper_table1.toml
    (2 failed: model.stability, lmi.feasible)``.
    """
    v = result.verdict
    code = _COLOURS["inconclusive_v" if v == "inconclusive" else v]
    text = f'{paint(result.verdict_text, code, color)}  design "{result.design.name}"  ' \
           f"{result.design.source.path}"
    bad = result.failing()
    if bad:
        text += f"  ({failure_counts(bad)}: " + ", ".join(c.id for c in bad) + ")"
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


def _short(text: str, room: int) -> str:
    """``text`` cut to ``room`` characters at a word, with an ellipsis when cut."""
    if len(text) <= room:
        return text
    cut = text[:max(room - 1, 1)].rsplit(" ", 1)[0]
    return cut.rstrip(" ,;:") + "…"


def render_text(result: CertificationResult, *, color: bool = False,
                width: int | None = None, verbose: bool = False) -> str:
    """The console report of one design.

    By default it reads in seconds: the summary line, every failing or undecided check with
    its message, the warnings grouped by cause (one line per group,
    :func:`pamcert.render.grouping.group_warnings`), then every other check on one line (id
    and margin). With ``verbose`` every check has its full message.

    Messages are wrapped to ``width`` columns (default :data:`DEFAULT_WIDTH`) with a hanging
    indent, and each full message ends with the design-file key it is about and its line
    (``[examples/certified.toml:58: mpc.R]``).
    """
    from pamcert.render.grouping import group_warnings

    line_width = int(width or DEFAULT_WIDTH)
    lines = [summary_line(result, color=color), "  " + gains_line(result.design.gains)]
    for w in result.design.warnings:
        lines.append("  warning: " + "\n".join(wrap(w, line_width, first=11, indent=6)))
    width = max((len(c.id) for c in result.checks), default=10)
    head = f"  {'STATUS':<12} {'CHECK':<{width}}  {'MARGIN':>10}"
    order = {"fail": 0, "inconclusive": 1, "warn": 2, "pass": 3, "skip": 4}
    if verbose:
        lines.append(head + "  MESSAGE")
        for c in sorted(result.checks, key=lambda c: order[c.status]):
            lines.append(_check_line(result, c, width, color, line_width))
    else:
        bad = result.failing()
        if bad:
            lines.append(head + "  MESSAGE")
        for c in bad:
            lines.append(_check_line(result, c, width, color, line_width))
        groups = group_warnings(result.checks)
        if groups:
            lines.append("  warnings (do not decide the verdict), by cause:")
        for g in groups:  # one line each (a group's long id list wraps, rarely)
            status = paint("WARN", _COLOURS["warn"], color)
            if len(g.checks) == 1:  # its message, cut to the line
                c = g.checks[0]
                text = _short(f"{c.id} (margin {format_margin(c.margin)}): {c.message}",
                              line_width - 8)
                lines.append(f"  {status}  {text}")
            else:
                text = f"{g.label} — {len(g.checks)} checks: {g.ids}"
                lines.append(f"  {status}  " + "\n".join(wrap(text, line_width, first=8,
                                                             indent=8)))
        rest = [c for c in result.checks if c.status in ("pass", "skip")]
        if rest:
            lines.append(head if not bad else "  the other checks:")
        for c in sorted(rest, key=lambda c: order[c.status]):
            status = paint(f"{c.status.upper():<12}", _COLOURS[c.status], color)
            lines.append(f"  {status} {c.id:<{width}}  {format_margin(c.margin):>10}")
    total = sum(result.timings.values())
    counts = ", ".join(f"{n} {s}" for s in ("pass", "fail", "inconclusive", "warn", "skip")
                       if (n := sum(c.status == s for c in result.checks)))
    tail = f"  {len(result.checks)} checks ({counts}), {total:.2f} s"
    if not verbose:
        tail += "; -v for every message"
    lines.append(tail)
    return "\n".join(lines) + "\n"
