"""The sweep's results on disk: a Parquet dataset, one file per chunk, written atomically.

``DIR/points/part-<hash>.parquet`` holds the rows of one chunk (the point hash, status and the
evaluation's columns); files are written to a temporary name in the same folder, synced and
renamed, so an interrupted sweep leaves whole files only. :class:`DatasetIndex` knows which
point hashes are stored (resume) and supersedes older copies; :func:`read_table` /
:func:`read_rows` read the dataset back with the columns of all files unified, and
:func:`export_csv` writes it for spreadsheets. :mod:`pamcert.sweep.engine` runs the sweep and
writes through these functions.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
import uuid
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

__all__ = [
    "FORMAT_VERSION",
    "META_COLUMNS",
    "PART_PREFIX",
    "PART_SUFFIX",
    "POINTS_DIR",
    "DatasetIndex",
    "atomic_write_table",
    "clean_stale_temps",
    "compact",
    "export_csv",
    "fsync_dir",
    "read_rows",
    "read_table",
    "rows_to_table",
    "stored_hashes",
    "with_meta",
]

FORMAT_VERSION = "1"
POINTS_DIR = "points"
PART_PREFIX = "part-"
PART_SUFFIX = ".parquet"
_META_WRITTEN = b"sweep.written_ns"
_META_FORMAT = b"sweep.format"

META_COLUMNS = ("point_hash", "status", "error", "eval_s", "base_key", "overrides")


# ---------------------------------------------------------------------- arrow tables


def _text(v: Any) -> str | None:
    if v is None or isinstance(v, str):
        return v
    return json.dumps(v, sort_keys=True, default=str, allow_nan=True)


def rows_to_table(rows: Sequence[Mapping[str, Any]]) -> pa.Table:
    """Rows with heterogeneous keys -> Table (union of keys; from_pylist would
    silently keep only the first row's keys).  A column whose values do not
    share one Arrow type is stored as text (strings as-is, others as JSON)."""
    keys: dict[str, None] = {}
    for r in rows:
        keys.update(dict.fromkeys(r))
    cols = {}
    for k in keys:
        vals = [r.get(k) for r in rows]
        try:
            cols[k] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError,
                TypeError, ValueError, OverflowError):
            cols[k] = pa.array([_text(v) for v in vals], pa.string())
    return pa.table(cols)


def _stringify_column(t: pa.Table, name: str) -> pa.Table:
    i = t.schema.get_field_index(name)
    col = t.column(i)
    if pa.types.is_string(col.type):
        return t
    if pa.types.is_null(col.type):
        arr = pa.nulls(len(t), pa.string())
    else:
        arr = pa.array([_text(v) for v in col.to_pylist()], pa.string())
    return t.set_column(i, pa.field(name, pa.string()), arr)


def _unify(tables: list[pa.Table]) -> pa.Table:
    """Concatenate tables with differing schemas: missing columns -> null,
    numeric widening (int -> double, null -> anything); columns whose types
    cannot be merged (e.g. int in one file, string in another) become text."""
    tables = [t.replace_schema_metadata(None) for t in tables]
    try:
        return pa.concat_tables(tables, promote_options="permissive")
    except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError):
        pass
    types: dict[str, set[pa.DataType]] = {}
    for t in tables:
        for f in t.schema:
            types.setdefault(f.name, set()).add(f.type)
    bad = []
    for name, ts in types.items():
        if len(ts) > 1:
            try:
                pa.unify_schemas([pa.schema([pa.field(name, ty)]) for ty in ts],
                                 promote_options="permissive")
            except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError):
                bad.append(name)
    for name in bad:
        tables = [_stringify_column(t, name) if name in t.column_names else t for t in tables]
    return pa.concat_tables(tables, promote_options="permissive")


def fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write_table(table: pa.Table, path: Path, *, fsync: bool = True) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "wb") as f:
            pq.write_table(table, f)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def with_meta(table: pa.Table, written_ns: int) -> pa.Table:
    return table.replace_schema_metadata(
        {_META_FORMAT: FORMAT_VERSION.encode(), _META_WRITTEN: str(written_ns).encode()}
    )


# -------------------------------------------------------------------- dataset index


@dataclasses.dataclass
class _FileInfo:
    path: Path
    written_ns: int
    hashes: set[str]
    error_hashes: set[str]


def _part_files(out_dir: Path) -> list[Path]:
    d = Path(out_dir) / POINTS_DIR
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir()
                  if p.name.startswith(PART_PREFIX) and p.name.endswith(PART_SUFFIX))


def _written_ns(meta: Mapping[bytes, bytes] | None, path: Path) -> int:
    try:
        return int((meta or {})[_META_WRITTEN])
    except (KeyError, ValueError):
        return path.stat().st_mtime_ns


class DatasetIndex:
    """hash -> newest file holding it, built from the point_hash/status columns."""

    def __init__(self, out_dir: Path):
        self.files: dict[Path, _FileInfo] = {}
        self.where: dict[str, Path] = {}
        self.losers: dict[Path, set[str]] = {}  # duplicate rows to drop (older copies)
        for p in _part_files(out_dir):
            try:
                pf = pq.ParquetFile(p)
                names = pf.schema_arrow.names
                cols = [c for c in ("point_hash", "status") if c in names]
                if "point_hash" not in cols:
                    raise ValueError("no point_hash column")
                t = pf.read(columns=cols)
                wns = _written_ns(pf.schema_arrow.metadata, p)
            except Exception as exc:
                warnings.warn(f"sweep: ignoring unreadable file {p}: {exc}", stacklevel=3)
                continue
            hs = t.column("point_hash").to_pylist()
            st = t.column("status").to_pylist() if "status" in cols else [None] * len(hs)
            errs = {h for h, s in zip(hs, st, strict=True) if s == "error"}
            self.files[p] = _FileInfo(p, wns, set(hs), errs)
        for info in sorted(self.files.values(), key=lambda i: (i.written_ns, i.path.name)):
            for h in info.hashes:
                old = self.where.get(h)
                if old is not None:
                    self.losers.setdefault(old, set()).add(h)
                self.where[h] = info.path

    def is_error(self, h: str) -> bool:
        p = self.where.get(h)
        return p is not None and h in self.files[p].error_hashes

    def drop(self, path: Path, hashes: set[str], *, fsync: bool) -> int:
        """Remove rows *hashes* from an existing file (atomic rewrite / unlink)."""
        info = self.files.get(path)
        if info is None:
            return 0
        hashes = hashes & info.hashes
        if not hashes:
            return 0
        keep = info.hashes - hashes
        if not keep:
            path.unlink(missing_ok=True)
            del self.files[path]
        else:
            t = pq.read_table(path)
            mask = pc.invert(pc.is_in(t.column("point_hash"), value_set=pa.array(sorted(hashes))))
            atomic_write_table(with_meta(t.filter(mask), info.written_ns), path, fsync=fsync)
            info.hashes = keep
            info.error_hashes -= hashes
        for h in hashes:
            if self.where.get(h) == path:
                del self.where[h]
        return len(hashes)

    def add(self, path: Path, written_ns: int, rows: Sequence[Mapping[str, Any]]) -> None:
        hs = {r["point_hash"] for r in rows}
        self.files[path] = _FileInfo(path, written_ns, hs,
                                     {r["point_hash"] for r in rows if r.get("status") == "error"})
        for h in hs:
            self.where[h] = path


def compact(out_dir: str | os.PathLike[str], *, fsync: bool = True) -> int:
    """Remove duplicate rows (older copies of a point_hash); return rows removed."""
    idx = DatasetIndex(Path(out_dir))
    removed = sum(idx.drop(p, hs, fsync=fsync) for p, hs in list(idx.losers.items()))
    if removed:
        fsync_dir(Path(out_dir) / POINTS_DIR)
    return removed


def stored_hashes(out_dir: str | os.PathLike[str]) -> set[str]:
    """point_hash values present in the dataset."""
    return set(DatasetIndex(Path(out_dir)).where)


def clean_stale_temps(out_dir: Path, older_than_s: float = 600.0) -> None:
    d = out_dir / POINTS_DIR
    if not d.is_dir():
        return
    now = time.time()
    for p in d.glob(f".{PART_PREFIX}*.tmp"):
        with contextlib.suppress(OSError):
            if now - p.stat().st_mtime > older_than_s:
                p.unlink()


# ------------------------------------------------------------------------ reading


def read_table(
    out_dir: str | os.PathLike[str],
    *,
    columns: Sequence[str] | None = None,
    sort_by: Sequence[str] | str | None = None,
    status: str | None = None,
) -> pa.Table:
    """The whole dataset as one pyarrow Table (schemas unified, one row per point).

    Duplicates (possible only after an interrupted replacement) resolve to the
    newest file.  ``status="ok"|"error"`` filters; ``sort_by`` names columns
    (ascending) to order rows; ``columns`` selects columns (missing ones are
    null).  Column order: META_COLUMNS, then the rest by first appearance.
    """
    files = []
    for p in _part_files(Path(out_dir)):
        try:
            pf = pq.ParquetFile(p)
            t = pf.read()
            files.append((_written_ns(pf.schema_arrow.metadata, p), p.name, t))
        except Exception as exc:
            warnings.warn(f"sweep: ignoring unreadable file {p}: {exc}", stacklevel=2)
    files.sort(key=lambda x: (x[0], x[1]))
    if not files:
        t = pa.table({c: pa.array([], pa.string()) for c in ("point_hash", "status", "error")})
    else:
        t = _unify([f[2] for f in files])
    hs = t.column("point_hash").to_pylist()
    if len(set(hs)) != len(hs):  # newest (last) copy wins
        last = {h: i for i, h in enumerate(hs)}
        t = t.take(pa.array(sorted(last.values()), pa.int64()))
    if status is not None and "status" in t.column_names:
        t = t.filter(pc.equal(t.column("status"), status))
    order = [c for c in META_COLUMNS if c in t.column_names]
    order += [c for c in t.column_names if c not in order]
    t = t.select(order)
    if sort_by:
        keys = [sort_by] if isinstance(sort_by, str) else list(sort_by)
        t = t.sort_by([(k, "ascending") for k in keys])
    if columns is not None:
        t = pa.table({c: t.column(c) if c in t.column_names else pa.nulls(len(t))
                      for c in columns})
    return t


def read_rows(out_dir: str | os.PathLike[str], **kw: Any) -> list[dict[str, Any]]:
    """The dataset as a list of plain dicts (no pandas); see :func:`read_table`."""
    return read_table(out_dir, **kw).to_pylist()


def export_csv(out_dir: str | os.PathLike[str], csv_path: str | os.PathLike[str],
               **kw: Any) -> Path:
    """Write the dataset to CSV (pyarrow.csv), atomically.  Nested values
    (lists, dicts) are written as JSON text."""
    t = read_table(out_dir, **kw)
    for name, typ in zip(t.column_names, t.schema.types, strict=True):
        if pa.types.is_nested(typ) or pa.types.is_binary(typ) or pa.types.is_large_binary(typ):
            t = _stringify_column(t, name)
    csv_path = Path(csv_path)
    tmp = csv_path.with_name(f".{csv_path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        pacsv.write_csv(t, tmp)
        os.replace(tmp, csv_path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return csv_path


