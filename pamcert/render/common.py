"""What the renderers share: a design file that produced no result (bad input, internal error).

``pamcert check a.toml b.toml`` reports a bad file as an error line and still checks the
others; the renderers (console, JSON, JUnit, GitHub annotations) show such a file next to the
results of the good ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from pamcert.formatting import location, written_values

__all__ = ["VERDICT_TEXT", "InputError", "total_line", "written_values"]

if TYPE_CHECKING:
    from pamcert.result import CertificationResult

ErrorKind = Literal["bad_input", "internal"]

#: How every renderer spells a verdict.
VERDICT_TEXT = {"certified": "CERTIFIED", "not_certified": "NOT CERTIFIED",
                "inconclusive": "INCONCLUSIVE"}


@dataclass(frozen=True)
class InputError:
    """A design file that gave no result.

    Attributes
    ----------
    path : str
        The design file as given on the command line.
    message : str
        What went wrong, without the location (that is in ``path``, ``key``, ``line``).
    key : str or None
        Dotted key path the error is about (``"constraints.s2_max"``), if known.
    line, column : int or None
        Position in the file, if known.
    kind : {"bad_input", "internal"}
        Bad input (exit 2, the user's to fix) or an internal error (exit 2, a bug).

    Examples
    --------
    >>> e = InputError("g.toml", "expected a time", key="sampling.T", line=7)
    >>> e.one_line()
    'g.toml:7: sampling.T: expected a time'
    """

    path: str
    message: str
    key: str | None = None
    line: int | None = None
    column: int | None = None
    kind: ErrorKind = "bad_input"

    @property
    def label(self) -> str:
        """``"BAD INPUT"`` or ``"INTERNAL ERROR"`` (the summary line's verdict column)."""
        return "INTERNAL ERROR" if self.kind == "internal" else "BAD INPUT"

    def location(self) -> str:
        """``path[:line[:column]]:[ key:]``."""
        return location(self.path, self.line, self.column, self.key)

    def text(self) -> str:
        """The full message after the location; a multi-problem message keeps its lines."""
        prefix = "internal error: " if self.kind == "internal" else ""
        return f"{self.location()} {prefix}{self.message}"

    def one_line(self, limit: int = 240) -> str:
        """:meth:`text` on one line, cut to ``limit`` characters (summary lines)."""
        flat = _flat(self.text())
        return flat if len(flat) <= limit else flat[: limit - 3] + "..."

    def to_dict(self) -> dict:
        """JSON form: ``{"path", "key", "line", "column", "kind", "message"}``."""
        return {"path": self.path, "key": self.key, "line": self.line, "column": self.column,
                "kind": self.kind, "message": self.message}


def _flat(text: str) -> str:
    return " ".join(text.split())


def total_line(results: Sequence[CertificationResult], errors: Sequence[InputError] = ()) -> str:
    """``"2 of 4 designs certified (1 not certified, 1 with errors)"``-style total.

    Examples
    --------
    >>> total_line([], [])
    '0 of 0 designs certified'
    """
    n = len(results) + len(errors)
    ok = sum(r.verdict == "certified" for r in results)
    text = f"{ok} of {n} design{'s' if n != 1 else ''} certified"
    parts = []
    nc = sum(r.verdict == "not_certified" for r in results)
    inc = sum(r.verdict == "inconclusive" for r in results)
    if nc:
        parts.append(f"{nc} not certified")
    if inc:
        parts.append(f"{inc} inconclusive")
    if errors:
        parts.append(f"{len(errors)} with errors")
    return text + (f" ({', '.join(parts)})" if parts else "")
