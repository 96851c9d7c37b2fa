"""Where outputs go and how they are written.

Every output is written atomically (a temporary file in the target folder, then a rename), so
a killed run leaves the old file or the new one, never half of one; an output path that is an
input design file is refused before any work.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from pamcert.errors import UsageError

__all__ = ["atomic_write_text", "json_dir_names", "refuse_outputs", "report_paths", "same_file"]


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether ``a`` and ``b`` name the same file: the same inode, or the same resolved path
    (for files that do not exist yet; symbolic links are followed)."""
    pa, pb = Path(a), Path(b)
    try:
        if pa.exists() and pb.exists() and os.path.samefile(pa, pb):
            return True
    except OSError:
        pass
    return pa.resolve() == pb.resolve()


def atomic_write_text(path: str | os.PathLike, text: str, *,
                      protected: tuple[str | os.PathLike, ...] = ()) -> Path:
    """Write ``text`` to ``path`` atomically; refuse to overwrite any of ``protected``.

    A killed process leaves either the old file or the new one, never half of one.
    """
    target = Path(path)
    if any(same_file(target, p) for p in protected):
        raise UsageError(f"refusing to write {target}: it is an input file")
    if target.is_dir():
        raise UsageError(f"cannot write {target}: it is a directory")
    parent = target.parent if str(target.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise UsageError(f"cannot write {target}: {exc.strerror or exc}") from exc
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would (umask), or the
        # mode of the file it replaces
        if target.exists():
            mode = target.stat().st_mode & 0o777
        else:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return target


def refuse_outputs(outputs: list[str], inputs: Sequence[str]) -> None:
    """Exit 2 before any work when an output path is an input file or used twice."""
    for i, out in enumerate(outputs):
        if any(same_file(out, src) for src in inputs):
            raise UsageError(f"refusing to write {out}: it is an input file")
        if any(same_file(out, other) for other in outputs[:i]):
            raise UsageError(f"{out} is given as two outputs")

def json_dir_names(paths: list[str]) -> list[str]:
    """File names in --json-dir: the design file's stem, or its path when stems collide."""

    stems = [Path(p).stem for p in paths]
    counts = Counter(stems)
    names = []
    for p, stem in zip(paths, stems, strict=True):
        if counts[stem] == 1:
            names.append(f"{stem}.json")
        else:
            rel = os.path.splitext(os.path.normpath(p))[0].lstrip(os.sep)
            names.append(rel.replace(os.sep, "__").replace("..", "_") + ".json")
    return names

def report_paths(target: str, names: list[str], option: str = "--report",
                 files: list[str] | None = None) -> list[str]:
    """HTML report paths: TARGET itself (.html, one design) or TARGET/<design-name>.html.

    When design names collide and the design ``files`` are given, each colliding design's
    report is named from its file path instead (``examples/a/certified.toml`` →
    ``examples__a__certified.html``), so the name says which file it came from; the numbered
    suffix ``-2`` remains only for designs of the same path.
    """

    if target.lower().endswith((".html", ".htm")):
        if len(names) > 1:
            raise UsageError(f"{option} {target}: several designs need a folder, "
                             f"e.g. {option} reports")
        return [target]
    if Path(target).exists() and not Path(target).is_dir():
        raise UsageError(f"{option} {target}: is a file; give a folder or a path ending "
                         f"in .html")
    safe = [re.sub(r"[^A-Za-z0-9._-]+", "-", n).strip("-.") or "design" for n in names]
    if files is not None and len(files) == len(names):
        counts = Counter(safe)
        for i, (n, f) in enumerate(zip(safe, files, strict=True)):
            if counts[n] > 1:
                rel = os.path.splitext(os.path.normpath(f))[0].lstrip(os.sep)
                rel = rel.replace(os.sep, "__").replace("..", "_")
                safe[i] = re.sub(r"[^A-Za-z0-9._-]+", "-", rel).strip("-.") or n
    out, seen = [], set()
    for n in safe:
        name, k = n, 2
        while name in seen:
            name, k = f"{n}-{k}", k + 1
        seen.add(name)
        out.append(str(Path(target) / f"{name}.html"))
    return out
