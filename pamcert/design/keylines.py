"""Key lines of a TOML text, and its values as written, by dotted key path.

:func:`scan` runs a small scanner over the text before :mod:`tomllib` does: it records the
1-based line of every dotted key path (tables, arrays of tables, keys, array items and
inline-table keys), the keys defined twice, and stops with :class:`TooLarge` at a nesting deeper
than :data:`MAX_DEPTH` or an array longer than :data:`MAX_ARRAY_ITEMS` (tomllib is quadratic in
the length of a dotted key and recursive in nested arrays). :func:`flatten_values` maps the
parsed document to ``{key path: value as written}``.

Examples
--------
>>> scan_key_lines('[plant]\\nR = "0.1 m"\\n')
{'plant': 1, 'plant.R': 2}
"""

from __future__ import annotations

import datetime as _dt
import re
from collections.abc import Mapping
from typing import Any

from pamcert.design.types import TomlValue

__all__ = [
    "MAX_ARRAY_ITEMS",
    "MAX_DEPTH",
    "KeyLineScanner",
    "TooLarge",
    "flatten_values",
    "scan",
    "scan_key_lines",
]

#: Deepest nesting (parts of a key path, arrays, inline tables) and longest inline array
#: accepted; the scanner rejects more before tomllib sees it. The schema needs depth 5 and
#: arrays of 8.
MAX_DEPTH = 64
MAX_ARRAY_ITEMS = 1000


class _ScanError(Exception):
    """Text the scanner cannot read; it skips to the next line."""


class TooLarge(Exception):
    """Nesting deeper than :data:`MAX_DEPTH` or an array longer than :data:`MAX_ARRAY_ITEMS`."""

    def __init__(self, message: str, key: str, line: int) -> None:
        self.message = message
        self.key = key[:80]
        self.line = line
        super().__init__(message)

    @classmethod
    def too_deep(cls, key: str, line: int) -> TooLarge:
        """The error for ``key`` nested too deeply (named by its first three parts)."""
        return cls(
            f"nested more than {MAX_DEPTH} levels deep (tables, dotted keys, arrays or inline "
            "tables); a design file needs at most a few",
            ".".join(key.split(".", 3)[:3]),
            line,
        )


_WS_RE = re.compile(r"[ \t\r]*")
_PLAIN_VALUE_RE = re.compile(r"[^,\]}#\n]*")
_BASIC_STRING_RE = re.compile(r'"((?:[^"\\\n]|\\[^\n])*)"')
_LITERAL_STRING_RE = re.compile(r"'([^'\n]*)'")
_MULTILINE_BASIC_END_RE = re.compile(r'\\.|"""', re.DOTALL)
_ESCAPE_RE = re.compile(r"\\(u[0-9A-Fa-f]{4}|U[0-9A-Fa-f]{8}|.)", re.DOTALL)
_ESCAPES = {"b": "\b", "t": "\t", "n": "\n", "f": "\f", "r": "\r", '"': '"', "\\": "\\"}


def _unescape(m: re.Match[str]) -> str:
    code = m.group(1)
    if len(code) > 1:
        try:
            return chr(int(code[1:], 16))
        except (ValueError, OverflowError):
            return code
    return _ESCAPES.get(code, code)


class KeyLineScanner:
    """A small scanner of TOML text that records the line of every dotted key path.

    It runs before :mod:`tomllib` and raises :class:`TooLarge` for a key path or a value nested
    deeper than :data:`MAX_DEPTH`, or an array longer than :data:`MAX_ARRAY_ITEMS` (tomllib is
    quadratic in the length of a dotted key and recursive in nested arrays).
    """

    _BARE = re.compile(r"[A-Za-z0-9_-]+")

    def __init__(self, text: str) -> None:
        self.s = text
        self.n = len(text)
        self.i = 0
        self.line = 1
        self.lines: dict[str, int] = {}
        self.duplicates: list[tuple[str, int]] = []
        self.arrays: dict[str, int] = {}
        self.explicit: set[str] = set()
        self.too_large: TooLarge | None = None

    # -- low level
    def peek(self, k: int = 0) -> str:
        """The character ``k`` places ahead ("" at the end)."""
        j = self.i + k
        return self.s[j] if j < self.n else ""

    def goto(self, j: int) -> None:
        """Move to offset ``j``, counting the newlines passed."""
        self.line += self.s.count("\n", self.i, j)
        self.i = j

    def skip_ws(self) -> None:
        """Skip spaces and tabs."""
        self.i = _WS_RE.match(self.s, self.i).end()  # type: ignore[union-attr]

    def skip_line(self) -> None:
        """Skip to the end of the line (its newline not included)."""
        j = self.s.find("\n", self.i)
        self.i = self.n if j < 0 else j

    def skip_ws_nl_comments(self) -> None:
        """Skip whitespace, newlines and comments."""
        while True:
            self.skip_ws()
            c = self.peek()
            if c == "#":
                self.skip_line()
            elif c == "\n":
                self.i += 1
                self.line += 1
            else:
                return

    def record(self, key: str, line: int) -> None:
        """Record an explicitly defined key (a second definition is a duplicate)."""
        if key in self.explicit:
            self.duplicates.append((key, line))
            return
        self.explicit.add(key)
        self.lines.setdefault(key, line)

    def check_depth(self, key: str) -> str:
        """``key``, unless it has more than :data:`MAX_DEPTH` parts."""
        if key.count(".") >= MAX_DEPTH:
            raise TooLarge.too_deep(key, self.line)
        return key

    # -- pieces
    def string(self) -> str:
        """Read a basic, literal or multi-line string; return its content."""
        s, i = self.s, self.i
        q = s[i]
        if s.startswith(q * 3, i):
            if q == "'":
                end = s.find("'''", i + 3)
            else:
                end, pos = -1, i + 3
                while (m := _MULTILINE_BASIC_END_RE.search(s, pos)) is not None:
                    if m.group() == '"""':
                        end = m.start()
                        break
                    pos = m.end()
            if end < 0:
                raise _ScanError("unterminated string")
            stop = end + 3
            while stop < end + 5 and s.startswith(q, stop):  # up to two quotes of content
                stop += 1
            self.goto(stop)
            return s[i + 3 : end]
        m = (_BASIC_STRING_RE if q == '"' else _LITERAL_STRING_RE).match(s, i)
        if m is None:
            raise _ScanError("unterminated string")
        self.i = m.end()
        text = m.group(1)
        return _ESCAPE_RE.sub(_unescape, text) if q == '"' and "\\" in text else text

    def key(self, prefix: str = "") -> list[str]:
        """The parts of a (dotted) key; ``prefix`` is the path it extends, for messages."""
        parts = []
        while True:
            self.skip_ws()
            if self.peek() in ('"', "'"):
                parts.append(self.string())
            else:
                m = self._BARE.match(self.s, self.i)
                if not m:
                    raise _ScanError("bad key")
                parts.append(m.group())
                self.i = m.end()
            if len(parts) > MAX_DEPTH:
                raise TooLarge.too_deep(".".join([prefix, *parts][not prefix :]), self.line)
            self.skip_ws()
            if self.peek() == ".":
                self.i += 1
                continue
            return parts

    def value(self, key: str) -> None:
        """Skip the value of ``key``, recording its array items and inline-table keys."""
        self.check_depth(key)
        self.skip_ws()
        c = self.peek()
        if c in ('"', "'"):
            self.string()
        elif c == "[":
            self.i += 1
            self._array_items(key)
        elif c == "{":
            self.i += 1
            self._inline_table_items(key)
        else:
            end = _PLAIN_VALUE_RE.match(self.s, self.i).end()  # type: ignore[union-attr]
            if end == self.i:
                raise _ScanError("missing value")
            self.i = end

    def _array_items(self, key: str) -> None:
        """Skip the items of an array after its ``[``, recording ``key.0``, ``key.1``, …"""
        idx = 0
        while True:
            self.skip_ws_nl_comments()
            if self.peek() == "]":
                self.i += 1
                return
            if not self.peek():
                raise _ScanError("unterminated array")
            if idx == MAX_ARRAY_ITEMS:
                raise TooLarge(
                    f"an array of more than {MAX_ARRAY_ITEMS} items; no design-file key "
                    "takes more than a few", key, self.line,
                )
            sub = f"{key}.{idx}"
            self.record(sub, self.line)
            self.value(sub)
            idx += 1
            self.skip_ws_nl_comments()
            if self.peek() == ",":
                self.i += 1
            elif self.peek() != "]":
                raise _ScanError("bad array")

    def _inline_table_items(self, key: str) -> None:
        """Skip the entries of an inline table after its ``{``, recording their keys."""
        while True:
            self.skip_ws()
            if self.peek() == "}":
                self.i += 1
                return
            parts = self.key(key)
            sub = self.check_depth(".".join([key, *parts]))
            for j in range(1, len(parts)):
                self.lines.setdefault(".".join([key, *parts[:j]]), self.line)
            self.record(sub, self.line)
            if self.peek() != "=":
                raise _ScanError("expected =")
            self.i += 1
            self.value(sub)
            self.skip_ws()
            if self.peek() == ",":
                self.i += 1
            elif self.peek() != "}":
                raise _ScanError("bad inline table")

    def resolve(self, parts: list[str]) -> str:
        """Dotted path of a header, with the current index of each array of tables on it."""
        path = ""
        for p in parts:
            path = f"{path}.{p}" if path else p
            if path in self.arrays:
                path = f"{path}.{self.arrays[path]}"
        return path

    def header(self) -> str:
        """Read a ``[table]`` or ``[[array]]`` header; return the key path it opens."""
        line = self.line
        self.i += 1
        is_array = self.peek() == "["
        if is_array:
            self.i += 1
        parts = self.key()
        if is_array:
            if not (self.peek() == "]" and self.peek(1) == "]"):
                raise _ScanError("bad header")
            self.i += 2
            parent = self.resolve(parts[:-1])
            base = f"{parent}.{parts[-1]}" if parent else parts[-1]
            idx = self.arrays.get(base, -1) + 1
            self.arrays[base] = idx
            self.lines.setdefault(base, line)
            prefix = f"{base}.{idx}"
            self.lines.setdefault(prefix, line)
        else:
            if self.peek() != "]":
                raise _ScanError("bad header")
            self.i += 1
            prefix = self.resolve(parts)
            for j in range(1, len(parts)):
                self.lines.setdefault(self.resolve(parts[:j]), line)
            self.record(prefix, line)
        return self.check_depth(prefix)

    def run(self) -> None:
        """Scan the whole text; a line it cannot read is skipped."""
        prefix = ""
        while self.i < self.n:
            start_line = self.line
            try:
                self.skip_ws_nl_comments()
                if not self.peek():
                    return
                if self.peek() == "[":
                    prefix = self.header()
                else:
                    line = self.line
                    parts = self.key(prefix)
                    full = [prefix, *parts] if prefix else parts
                    key = self.check_depth(".".join(full))
                    base = len(full) - len(parts)
                    for j in range(base + 1, len(full)):
                        self.lines.setdefault(".".join(full[:j]), line)
                    self.record(key, line)
                    if self.peek() != "=":
                        raise _ScanError("expected =")
                    self.i += 1
                    self.value(key)
                self.skip_ws()
                if self.peek() == "#":
                    self.skip_line()
            except _ScanError:
                if self.line == start_line or self.peek() != "\n":
                    self.skip_line()


def scan(text: str) -> KeyLineScanner:
    """Scan ``text``; too deep a nesting or too long an array stops it (``too_large`` set).

    Parameters
    ----------
    text : str
        A TOML document, possibly malformed.

    Returns
    -------
    KeyLineScanner
        ``lines`` (key path → line), ``duplicates`` (keys defined twice, with the line of the
        second definition) and ``too_large`` (the :class:`TooLarge` that stopped it, or None).

    Examples
    --------
    >>> s = scan("a = 1\\na = 2\\n")
    >>> s.lines, s.duplicates, s.too_large
    ({'a': 1}, [('a', 2)], None)
    """
    scanner = KeyLineScanner(text)
    try:
        scanner.run()
    except TooLarge as exc:
        scanner.too_large = exc
    return scanner


def scan_key_lines(text: str) -> dict[str, int]:
    """Map every dotted key path of a TOML text to its 1-based line.

    Table headers (``[plant]`` → ``"plant"``), arrays of tables (``[[scenario]]`` →
    ``"scenario"``, ``"scenario.0"``, ...), ``key = value`` lines (``"plant.R"``), and the
    items of arrays and inline tables (``"constraints.r_max.1"``). A line scanner, exact for
    well-formed files; on malformed text it skips what it cannot read.

    Examples
    --------
    >>> scan_key_lines('schema = 1\\n[plant]\\nR = "0.1 m"\\n[[scenario]]\\nname = "a"\\n')
    {'schema': 1, 'plant': 2, 'plant.R': 3, 'scenario': 4, 'scenario.0': 4, 'scenario.0.name': 5}
    """
    return scan(text).lines


def flatten_values(data: Mapping[str, Any], prefix: str = "") -> dict[str, TomlValue]:
    """Dotted key path → value as written (tables are descended into; lists kept and indexed).

    Dates and times are given as ISO strings.

    Examples
    --------
    >>> flatten_values({"constraints": {"s1_max": "15 deg", "r_max": ["20 deg", 1.0]}})
    {'constraints.s1_max': '15 deg', 'constraints.r_max': ['20 deg', 1.0], \
'constraints.r_max.0': '20 deg', 'constraints.r_max.1': 1.0}
    """
    out: dict[str, TomlValue] = {}

    def plain(v: Any) -> Any:
        if isinstance(v, (_dt.date, _dt.time)):
            return v.isoformat()
        if isinstance(v, list):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    def walk(v: Any, key: str, depth: int) -> None:
        if depth > MAX_DEPTH:
            return
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{key}.{k}" if key else str(k), depth + 1)
        elif isinstance(v, list):
            if not all(isinstance(x, dict) for x in v) or not v:
                out[key] = plain(v)
            for i, x in enumerate(v):
                walk(x, f"{key}.{i}", depth + 1)
        else:
            out[key] = plain(v)

    walk(dict(data), prefix.rstrip("."), 0)  # depth bounded by MAX_DEPTH
    return out
