"""Error classes of pamcert.

Every error that pamcert raises on purpose is a :class:`PamcertError`. The subclasses also
derive from the built-in exception they refine (as python-control does), so callers may catch
either.
"""

from __future__ import annotations

__all__ = ["DesignFileError", "PamcertError", "SolverError", "UsageError"]


class PamcertError(Exception):
    """Base class of every error pamcert raises on purpose."""


class DesignFileError(PamcertError, ValueError):
    """A design file cannot be read or does not satisfy schema 1.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    path : str, optional
        The design file.
    key : str, optional
        Dotted key path inside the file, e.g. ``"constraints.s2_max"``.
    line, column : int, optional
        Position in the file (TOML syntax errors, or the line of ``key``).
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        key: str | None = None,
        line: int | None = None,
        column: int | None = None,
    ) -> None:
        self.message = message
        self.path = path
        self.key = key
        self.line = line
        self.column = column
        super().__init__(str(self))

    def __str__(self) -> str:
        from pamcert.formatting import location

        return f"{location(self.path, self.line, self.column, self.key)} {self.message}"


class UsageError(PamcertError, ValueError):
    """Command-line arguments that cannot be used (bad path, conflicting options)."""


class SolverError(PamcertError, RuntimeError):
    """A numerical solver failed in a way that prevents a result."""
