"""The progress line of long computations, on a terminal only.

It is the command line's :class:`pamcert.progress.Progress` callback.
"""

from __future__ import annotations

import sys
import time

__all__ = ["TerminalProgress"]


class TerminalProgress:
    """A one-line progress display on stderr, only when stderr is a terminal."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = 0.0
        self._shown = False

    def __call__(self, stage: str, done: int, total: int | None, label: str) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and (total is None or done < total):
            return
        self._last = now
        if total:
            width = 24
            filled = int(width * done / total)
            bar = "#" * filled + "-" * (width - filled)
            text = f"{stage}: [{bar}] {done}/{total} {label}"
        else:
            text = f"{stage}: iteration {done} {label}"
        self.stream.write("\r\x1b[2K" + text[:120])
        self.stream.flush()
        self._shown = True

    def clear(self) -> None:
        if self._shown:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()
            self._shown = False

