"""The progress display of long computations: a bar on a terminal, plain lines in a log.

It is the command line's :class:`pamcert.progress.Progress` callback: it formats each
:class:`pamcert.progress.ProgressEvent`. On a terminal it redraws
one line; when stderr is not a terminal (CI logs, pipes) it writes a plain line when a stage
starts and then at least every :data:`LOG_INTERVAL` seconds while work is under way (from a
background thread, so that a slow step cannot leave the log silent), so a CI log never sits
without output for longer than that.
"""

from __future__ import annotations

import sys
import threading
import time

from pamcert.progress import ProgressEvent

__all__ = ["LOG_INTERVAL", "TerminalProgress"]

LOG_INTERVAL = 10.0
"""Longest silence [s] of the plain progress lines when stderr is not a terminal."""


class TerminalProgress:
    """Progress on stderr: a redrawn line on a terminal, plain timed lines otherwise.

    Parameters
    ----------
    stream : file, optional
        Default ``sys.stderr``.
    interval : float
        Seconds between plain lines when the stream is not a terminal (at most; a line is also
        written when a new stage starts).
    """

    def __init__(self, stream=None, interval: float = LOG_INTERVAL) -> None:
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.enabled = self.tty
        self.interval = float(interval)
        self._last = 0.0
        self._shown = False
        self._t0 = time.monotonic()
        self._text = ""
        self._stage = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._printed = 0.0

    @staticmethod
    def _format(stage: str, done: int, total: int | None, label: str, bar: bool) -> str:
        if total:
            if bar:
                width = 24
                filled = int(width * min(done, total) / total)
                bar_text = "#" * filled + "-" * (width - filled)
                return f"{stage}: [{bar_text}] {done:,}/{total:,} {label}"
            return f"{stage}: {done:,}/{total:,} ({100 * done / total:.0f} %) {label}"
        if done:
            return f"{stage}: iteration {done} {label}"
        return f"{stage}: {label}"

    def __call__(self, event: ProgressEvent) -> None:
        stage, done, total, label = event.stage, event.done, event.total, event.label
        if self.tty:
            now = time.monotonic()
            if now - self._last < 0.1 and (total is None or done < total):
                return
            self._last = now
            text = self._format(stage, done, total, label, bar=True)
            self.stream.write("\r\x1b[2K" + text[:120])
            self.stream.flush()
            self._shown = True
            return
        with self._lock:
            self._text = self._format(stage, done, total, label, bar=False)
            new_stage = stage != self._stage
            self._stage = stage
        if new_stage:
            self._emit()
        if self._thread is None:
            self._thread = threading.Thread(target=self._beat, name="pamcert-progress",
                                            daemon=True)
            self._thread.start()

    def _emit(self) -> None:
        with self._lock:
            text = self._text
            self._printed = time.monotonic()
        elapsed = self._printed - self._t0
        try:
            self.stream.write(f"pamcert: [{elapsed:5.0f} s] {text}\n")
            self.stream.flush()
        except (OSError, ValueError):  # closed stream: stop quietly
            self._stop.set()

    def _beat(self) -> None:
        tick = min(1.0, self.interval / 4)
        while not self._stop.wait(tick):
            if time.monotonic() - self._printed >= self.interval - tick:
                self._emit()

    def clear(self) -> None:
        """Remove the terminal line, or stop the plain lines."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._shown:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()
            self._shown = False
