"""The sweep's Parquet dataset (pamcert.sweep.store): tables, atomic writes, the index that
decides which copy of a point is current, compaction, reading back and CSV export.

Files are written here with pyarrow directly (not through the engine), with chosen
``written_ns`` stamps, so which copy must win is known in advance.
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pamcert.sweep import store


def _part(out: Path, name: str, rows: list[dict], written_ns: int | None) -> Path:
    d = out / store.POINTS_DIR
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{store.PART_PREFIX}{name}{store.PART_SUFFIX}"
    t = store.rows_to_table(rows)
    if written_ns is not None:
        t = store.with_meta(t, written_ns)
    store.atomic_write_table(t, path, fsync=False)
    return path


def _row(h: str, status: str = "ok", **cols) -> dict:
    return {"point_hash": h, "status": status, "error": None, **cols}


# ----------------------------------------------------------------------------------------------
# tables
# ----------------------------------------------------------------------------------------------

def test_rows_to_table_takes_the_union_of_keys_in_first_appearance_order():
    t = store.rows_to_table([{"a": 1}, {"b": 2.5}, {"a": 3, "c": "x"}])
    assert t.column_names == ["a", "b", "c"]
    assert t.to_pylist() == [{"a": 1, "b": None, "c": None}, {"a": None, "b": 2.5, "c": None},
                             {"a": 3, "b": None, "c": "x"}]
    assert pa.types.is_integer(t.schema.field("a").type)


def test_rows_to_table_stores_mixed_columns_as_text():
    t = store.rows_to_table([{"v": 1}, {"v": "two"}, {"v": [1, 2]}, {"v": None},
                             {"v": {"b": 1, "a": 2}}])
    assert pa.types.is_string(t.schema.field("v").type)
    assert t.column("v").to_pylist() == ["1", "two", "[1, 2]", None, '{"a": 2, "b": 1}']


def test_atomic_write_leaves_no_temporary_file(tmp_path):
    p = tmp_path / "x.parquet"
    store.atomic_write_table(store.rows_to_table([{"a": 1}]), p)
    assert [f.name for f in tmp_path.iterdir()] == ["x.parquet"]
    assert pq.read_table(p).to_pylist() == [{"a": 1}]
    store.atomic_write_table(store.rows_to_table([{"a": 2}]), p)  # replaces
    assert pq.read_table(p).to_pylist() == [{"a": 2}]


# ----------------------------------------------------------------------------------------------
# the index: which copy is current
# ----------------------------------------------------------------------------------------------

def test_index_newest_written_copy_wins_whatever_the_file_name(tmp_path):
    old = _part(tmp_path, "zzz", [_row("h1", v=1), _row("h2", v=2)], written_ns=100)
    new = _part(tmp_path, "aaa", [_row("h1", v=10)], written_ns=200)
    idx = store.DatasetIndex(tmp_path)
    assert idx.where == {"h1": new, "h2": old}
    assert idx.losers == {old: {"h1"}}
    rows = {r["point_hash"]: r["v"] for r in store.read_rows(tmp_path)}
    assert rows == {"h1": 10, "h2": 2}


def test_index_ties_in_written_time_go_to_the_later_file_name(tmp_path):
    a = _part(tmp_path, "a", [_row("h", v=1)], written_ns=5)
    b = _part(tmp_path, "b", [_row("h", v=2)], written_ns=5)
    idx = store.DatasetIndex(tmp_path)
    assert idx.where == {"h": b} and idx.losers == {a: {"h"}}
    assert store.read_rows(tmp_path)[0]["v"] == 2


def test_index_without_metadata_falls_back_to_the_file_time(tmp_path):
    a = _part(tmp_path, "b", [_row("h", v=1)], written_ns=None)
    b = _part(tmp_path, "a", [_row("h", v=2)], written_ns=None)
    os.utime(a, ns=(10**18, 10**18))
    os.utime(b, ns=(2 * 10**18, 2 * 10**18))
    assert store.DatasetIndex(tmp_path).where == {"h": b}
    assert store.read_rows(tmp_path)[0]["v"] == 2


def test_index_knows_error_rows_and_ignores_unreadable_files(tmp_path):
    _part(tmp_path, "a", [_row("ok1"), _row("bad", status="error")], written_ns=1)
    (tmp_path / store.POINTS_DIR / "part-broken.parquet").write_bytes(b"not parquet")
    _part(tmp_path, "nohash", [{"status": "ok"}], written_ns=2)  # no point_hash column
    with pytest.warns(UserWarning, match="ignoring unreadable") as rec:
        idx = store.DatasetIndex(tmp_path)
    assert len(rec) == 2
    assert set(idx.where) == {"ok1", "bad"}
    assert idx.is_error("bad") and not idx.is_error("ok1") and not idx.is_error("missing")
    with pytest.warns(UserWarning, match="ignoring unreadable"):
        assert store.stored_hashes(tmp_path) == {"ok1", "bad"}


def test_an_error_superseded_by_an_ok_copy_is_not_an_error(tmp_path):
    _part(tmp_path, "a", [_row("h", status="error")], written_ns=1)
    _part(tmp_path, "b", [_row("h", status="ok")], written_ns=2)
    assert not store.DatasetIndex(tmp_path).is_error("h")
    _part(tmp_path, "c", [_row("h", status="error")], written_ns=3)
    assert store.DatasetIndex(tmp_path).is_error("h")


def test_drop_rewrites_or_removes_a_file(tmp_path):
    p = _part(tmp_path, "a", [_row("h1"), _row("h2", status="error"), _row("h3")],
              written_ns=7)
    idx = store.DatasetIndex(tmp_path)
    assert idx.drop(p, {"h2", "nope"}, fsync=False) == 1
    assert sorted(r["point_hash"] for r in pq.read_table(p).to_pylist()) == ["h1", "h3"]
    assert not idx.is_error("h2") and "h2" not in idx.where
    assert store.DatasetIndex(tmp_path).files[p].written_ns == 7  # the stamp is kept
    assert idx.drop(p, {"h1", "h3"}, fsync=False) == 2
    assert not p.exists() and idx.where == {}
    assert idx.drop(p, {"h1"}, fsync=False) == 0


def test_compact_removes_exactly_the_older_copies(tmp_path):
    _part(tmp_path, "a", [_row("h1", v=1), _row("h2", v=2)], written_ns=1)
    _part(tmp_path, "b", [_row("h2", v=20), _row("h3", v=3)], written_ns=2)
    c = _part(tmp_path, "c", [_row("h1", v=100)], written_ns=3)
    before = {r["point_hash"]: r["v"] for r in store.read_rows(tmp_path)}
    assert before == {"h1": 100, "h2": 20, "h3": 3}
    assert store.compact(tmp_path, fsync=False) == 2
    assert store.compact(tmp_path, fsync=False) == 0
    files = store._part_files(tmp_path)
    assert [f.name for f in files] == ["part-b.parquet", "part-c.parquet"]  # a emptied
    assert {r["point_hash"]: r["v"] for r in store.read_rows(tmp_path)} == before
    assert c.exists()


# ----------------------------------------------------------------------------------------------
# reading back
# ----------------------------------------------------------------------------------------------

def test_read_table_unifies_schemas(tmp_path):
    _part(tmp_path, "a", [_row("h1", x=1, s=5)], written_ns=1)
    _part(tmp_path, "b", [_row("h2", x=2.5, s="text", extra=True)], written_ns=2)
    t = store.read_table(tmp_path, sort_by="point_hash")
    assert pa.types.is_floating(t.schema.field("x").type)  # int and double: widened
    assert pa.types.is_string(t.schema.field("s").type)  # int and string: text
    assert t.to_pylist() == [
        {"point_hash": "h1", "status": "ok", "error": None, "x": 1.0, "s": "5", "extra": None},
        {"point_hash": "h2", "status": "ok", "error": None, "x": 2.5, "s": "text",
         "extra": True}]


def test_read_table_filters_sorts_selects_and_orders_columns(tmp_path):
    _part(tmp_path, "a", [{"x": 3, **_row("h3")}, {"x": 1, **_row("h1", status="error")},
                          {"x": 2, **_row("h2")}], written_ns=1)
    t = store.read_table(tmp_path, sort_by="x")
    assert t.column_names[:3] == ["point_hash", "status", "error"] and "x" in t.column_names
    assert t.column("x").to_pylist() == [1, 2, 3]
    assert store.read_table(tmp_path, status="ok", sort_by=["x"]).column("x").to_pylist() == [
        2, 3]
    assert store.read_table(tmp_path, status="error").column("point_hash").to_pylist() == ["h1"]
    sel = store.read_table(tmp_path, columns=["x", "missing"], sort_by="x")
    assert sel.column_names == ["x", "missing"] and sel.column("missing").null_count == 3


def test_read_table_of_an_empty_dataset(tmp_path):
    t = store.read_table(tmp_path)
    assert t.num_rows == 0 and t.column_names == ["point_hash", "status", "error"]
    assert store.read_rows(tmp_path) == [] and store.stored_hashes(tmp_path) == set()
    assert store.compact(tmp_path) == 0


def test_export_csv_writes_nested_values_as_json(tmp_path):
    _part(tmp_path, "a", [_row("h1", v=[1.5, 2.0], n=1), _row("h2", v=[3.0], n=2)],
          written_ns=1)
    out = store.export_csv(tmp_path, tmp_path / "out.csv", sort_by="n")
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["point_hash"] for r in rows] == ["h1", "h2"]
    assert [json.loads(r["v"]) for r in rows] == [[1.5, 2.0], [3.0]]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_clean_stale_temps_removes_only_old_temporaries(tmp_path):
    d = tmp_path / store.POINTS_DIR
    d.mkdir()
    old, fresh = d / ".part-a.parquet.1.x.tmp", d / ".part-b.parquet.1.y.tmp"
    keep = d / "part-c.parquet"
    for p in (old, fresh, keep):
        p.write_bytes(b"")
    past = time.time() - 3600
    os.utime(old, (past, past))
    os.utime(keep, (past, past))
    store.clean_stale_temps(tmp_path, older_than_s=600)
    assert not old.exists() and fresh.exists() and keep.exists()
    store.clean_stale_temps(tmp_path / "nowhere")  # no points folder: nothing to do


@pytest.mark.parametrize("n_files", [1, 3])
def test_round_trip_of_many_rows(tmp_path, n_files):
    rows = [_row(f"h{i:03d}", i=i, f=i / 7, tag=f"t{i % 3}") for i in range(60)]
    for k in range(n_files):
        _part(tmp_path, f"{k}", rows[k::n_files], written_ns=k + 1)
    back = store.read_rows(tmp_path, sort_by="i")
    assert back == rows
