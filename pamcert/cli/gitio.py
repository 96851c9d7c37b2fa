"""Read a file as it was at a git revision, without a checkout (``git show REV:./NAME``).

Used by ``pamcert diff --rev REV FILE``, and by the report for the commit of its design file.
git runs in the file's folder with a path relative to it, so the file may be anywhere inside a
work tree, and nothing in the work tree changes.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

from pamcert.errors import DesignFileError, UsageError

__all__ = [
    "MAX_BLOB_BYTES",
    "check_revision_name",
    "design_commit",
    "read_at_revision",
]

#: Largest blob read (the design-file limit, 1 MiB).
MAX_BLOB_BYTES = 1024 * 1024

_BAD_REV = re.compile(r"[\x00-\x20\x7f:]")


def _git(args: list[str], cwd: Path) -> subprocess.CompletedProcess[bytes]:
    env = {**os.environ, "LC_ALL": "C", "LANG": "C", "GIT_TERMINAL_PROMPT": "0",
           "GIT_PAGER": "cat"}
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, env=env,
                              timeout=120, check=False)
    except FileNotFoundError:
        raise UsageError("git is not installed (needed by --rev)") from None
    except subprocess.TimeoutExpired:
        raise UsageError(f"git {' '.join(args)} did not finish in 120 s") from None


def check_revision_name(rev: str) -> str:
    """Refuse revision names that git would read as an option or that cannot name a commit.

    Examples
    --------
    >>> check_revision_name("origin/main")
    'origin/main'
    """
    if not rev or rev.startswith("-") or _BAD_REV.search(rev):
        raise UsageError(f"not a usable git revision: {rev!r}")
    return rev


def read_at_revision(path: str | os.PathLike[str], rev: str) -> str:
    """The text of ``path`` at git revision ``rev`` (``git show REV:./NAME``, no checkout).

    Parameters
    ----------
    path : str or os.PathLike
        A file inside a git work tree (it need not exist in the work tree any more, but its
        folder must).
    rev : str
        Any revision git understands: ``HEAD~1``, ``origin/main``, a commit hash, a tag.

    Returns
    -------
    str
        The UTF-8 text of the file at ``rev``.

    Raises
    ------
    UsageError
        git missing, not a git work tree, unknown revision.
    DesignFileError
        The file does not exist at ``rev``, is larger than 1 MiB or is not UTF-8; its ``path``
        is ``"REV:PATH"``.
    """
    rev = check_revision_name(rev)
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    label = f"{rev}:{os.fspath(path)}"
    if not folder.is_dir():
        raise UsageError(f"{label}: folder {folder} does not exist")
    inside = _git(["rev-parse", "--is-inside-work-tree"], folder)
    if inside.returncode != 0 or inside.stdout.strip() != b"true":
        raise UsageError(f"{os.fspath(path)}: not inside a git work tree (needed by --rev)")
    commit = _git(["rev-parse", "--verify", "--quiet", "--end-of-options", f"{rev}^{{commit}}"],
                  folder)
    if commit.returncode != 0:
        raise UsageError(f"unknown git revision {rev!r} (for a pull request base, fetch it "
                         f"first, e.g. git fetch origin main; in GitHub Actions use "
                         f"actions/checkout with fetch-depth: 0)")
    sha = commit.stdout.decode().strip()
    size = _git(["cat-file", "-s", f"{sha}:./{target.name}"], folder)
    if size.returncode != 0:
        raise DesignFileError(f"the file does not exist at revision {rev} (a new file? check "
                              f"it with pamcert check)", path=label)
    if int(size.stdout.strip() or b"0") > MAX_BLOB_BYTES:
        raise DesignFileError(f"file is {int(size.stdout)} bytes at revision {rev}; design "
                              f"files are limited to 1 MiB", path=label)
    shown = _git(["show", "--no-textconv", f"{sha}:./{target.name}"], folder)
    if shown.returncode != 0:
        detail = shown.stderr.decode(errors="replace").strip().splitlines()
        raise DesignFileError(f"git show failed: {detail[-1] if detail else 'no output'}",
                              path=label)
    try:
        text = shown.stdout.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DesignFileError(f"not UTF-8 text at revision {rev} (invalid byte at offset "
                              f"{exc.start})", path=label) from None
    return text[1:] if text.startswith("\ufeff") else text


def design_commit(path: str | os.PathLike[str]) -> str | None:
    """The git commit that holds ``path`` as it is now, for a report's provenance.

    Returns
    -------
    str or None
        The hash of HEAD when the file is committed there with the content it has in the work
        tree; the hash followed by ``(the file has uncommitted changes)`` when it differs; ``not
        committed (HEAD <hash>)`` when HEAD does not hold the file; None outside a git work
        tree (or without git).
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        return None
    try:
        head = _git(["rev-parse", "--verify", "--quiet", "HEAD"], folder)
        if head.returncode != 0 or not head.stdout.strip():
            return None
        sha = head.stdout.decode().strip()
        committed = _git(["rev-parse", "--verify", "--quiet", f"HEAD:./{target.name}"], folder)
        if committed.returncode != 0:
            return f"not committed (HEAD {sha})"
        now = _git(["hash-object", "--", target.name], folder)
    except UsageError:
        return None
    if now.returncode != 0 or now.stdout.strip() != committed.stdout.strip():
        return f"{sha} (the file has uncommitted changes)"
    return sha
