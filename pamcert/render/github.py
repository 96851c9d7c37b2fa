"""GitHub Actions renderer: ``::error`` / ``::warning`` workflow commands (annotations).

GitHub shows an annotation on the pull request's "Files changed" tab at ``file`` and ``line``:
here the line of the design-file key the check is about (:attr:`pamcert.checks.Check.key`,
looked up with :meth:`pamcert.design.types.Source.line_of`). Escaping follows GitHub's toolkit
(``@actions/core`` ``command.ts``): in the message ``%`` → ``%25``, CR → ``%0D``, LF → ``%0A``;
in property values also ``:`` → ``%3A`` and ``,`` → ``%2C``.

Failing and inconclusive checks are errors (both keep a design from certifying), warns are
warnings; passes and skips emit nothing. After the annotations come the plain summary lines,
so the log stays readable.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from pamcert.checks import Check
from pamcert.formatting import format_margin
from pamcert.render.common import InputError, total_line
from pamcert.render.console import summary_line
from pamcert.result import CertificationResult

if TYPE_CHECKING:
    from pamcert.comparison import DesignDiff

__all__ = [
    "annotation",
    "check_annotation",
    "error_annotation",
    "escape_data",
    "escape_property",
    "render_diff_github",
    "render_github",
]


def escape_data(text: str) -> str:
    """Escape a workflow-command message.

    Examples
    --------
    >>> escape_data("100% done\\nnext")
    '100%25 done%0Anext'
    """
    return text.replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")


def escape_property(text: str) -> str:
    """Escape a workflow-command property value (``file``, ``line``, ``title``).

    Examples
    --------
    >>> escape_property("lmi.exact: a, b")
    'lmi.exact%3A a%2C b'
    """
    return escape_data(text).replace(":", "%3A").replace(",", "%2C")


def annotation(level: str, message: str, *, file: str | None = None, line: int | None = None,
               title: str | None = None) -> str:
    """One workflow command, e.g. ``::error file=g.toml,line=12,title=lmi.exact::message``.

    Parameters
    ----------
    level : {"error", "warning", "notice"}
    message : str
    file : str, optional
        Path relative to the repository root (as given on the command line).
    line : int, optional
        1-based line in ``file``.
    title : str, optional

    Examples
    --------
    >>> annotation("error", "rho = 1.7 >= 1", file="g.toml", line=3, title="model.stability")
    '::error file=g.toml,line=3,title=model.stability::rho = 1.7 >= 1'
    """
    if level not in ("error", "warning", "notice"):
        raise ValueError(f"unknown annotation level {level!r}")
    props = []
    if file is not None:
        props.append(f"file={escape_property(file)}")
        if line is not None:
            props.append(f"line={int(line)}")
    if title is not None:
        props.append(f"title={escape_property(title)}")
    head = f"::{level}" + (" " + ",".join(props) if props else "")
    return f"{head}::{escape_data(message)}"


def check_annotation(result: CertificationResult, check: Check) -> str | None:
    """The annotation for one check (None for pass and skip)."""
    level = {"fail": "error", "inconclusive": "error", "warn": "warning"}.get(check.status)
    if level is None:
        return None
    src = result.design.source
    margin = "" if check.margin is None else f" [margin {format_margin(check.margin)}]"
    status = "" if check.status != "inconclusive" else "inconclusive: "
    return annotation(level, f"{result.design.name}: {status}{check.message}{margin}",
                      file=src.path, line=src.line_of(check.key), title=check.id)


def error_annotation(error: InputError) -> str:
    """The annotation for a design file that gave no result."""
    title = "pamcert: internal error" if error.kind == "internal" else "pamcert: bad input"
    message = f"{error.key}: {error.message}" if error.key else error.message
    return annotation("error", message, file=error.path, line=error.line, title=title)


def render_github(results: Sequence[CertificationResult],
                  errors: Sequence[InputError] = ()) -> str:
    """Annotations for every design, then one summary line per design and the total."""
    lines: list[str] = [error_annotation(e) for e in errors]
    for r in results:
        src = r.design.source
        for w in r.design.warnings:
            key = w.split(" ", 1)[0]  # design warnings start with the key they are about
            lines.append(annotation("warning", f"{r.design.name}: {w}", file=src.path,
                                    line=src.key_lines.get(key),
                                    title="pamcert: design warning"))
        lines += [a for c in r.checks if (a := check_annotation(r, c)) is not None]
        if not r.simulated:
            lines.append(annotation(
                "notice", f"{r.design.name}: {r.verdict_text}: the closed-loop cross-checks "
                f"(sim.*) of {r.scenarios_not_run} scenario(s) were not run"
                + (" nor the Monte Carlo table" if r.monte_carlo_not_run else ""), file=src.path,
                line=src.key_lines.get("scenario"), title="pamcert: certificate only"))
    lines += [summary_line(r) for r in results]
    lines += [f"{e.label}  {e.one_line()}" for e in errors]
    lines.append(total_line(results, errors))
    return "\n".join(lines) + "\n"


def render_diff_github(diff: DesignDiff) -> str:
    """Annotations for a diff: an error per regressed check, a notice per changed parameter,
    at their lines in HEAD; then the console text of the diff."""
    from pamcert.formatting import format_value
    from pamcert.render.diff_text import render_diff_text

    src = diff.head.design.source
    lines = []
    for c in diff.regressions:
        lines.append(annotation("error", f"{diff.head.design.name}: {c.id} regressed: {c.reason}",
                                file=src.path, line=src.line_of(c.key),
                                title=f"{c.id} regressed"))
    if diff.regressions:
        for p in diff.parameters:
            lines.append(annotation(
                "notice", f"{p.key}: {format_value(p.old)} -> {format_value(p.new)}",
                file=src.path, line=p.line if p.new is not None else None,
                title="changed parameter"))
    return "\n".join(lines) + ("\n" if lines else "") + render_diff_text(diff)
