"""The sweep engine (pamcert.sweep.engine) with real components: a `dask scheduler` and two
`dask worker` processes on 127.0.0.1 (random free ports, torn down after), a real LocalCluster,
real Parquet files. The evaluation functions are the cheap deterministic ones of
sweep_testfuncs.py, so that these tests check the engine, not the certificate."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import dask
import psutil
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
import sweep_testfuncs as tf
from distributed import Client

from pamcert.sweep import engine, store

HERE = Path(__file__).resolve().parent
DASK = Path(sys.executable).with_name("dask")
BASE = {"scale": 2.0, "k": 3}
POINTS16 = [{"x": 0.5 * i, "k": i % 4} for i in range(16)]


# ----------------------------------------------------------------------- fixtures


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _our_children() -> list[psutil.Process]:
    out = []
    for c in psutil.Process().children(recursive=True):
        try:
            if "resource_tracker" not in " ".join(c.cmdline()):  # multiprocessing helper
                out.append(c)
        except psutil.NoSuchProcess:
            pass
    return out


@pytest.fixture(scope="module", autouse=True)
def no_leaked_processes():
    before = {p.pid for p in _our_children()}
    yield
    deadline = time.monotonic() + 10
    while True:
        leaked = [p for p in _our_children() if p.pid not in before and p.is_running()
                  and p.status() != psutil.STATUS_ZOMBIE]
        if not leaked or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert not leaked, f"leaked processes: {[p.cmdline() for p in leaked]}"


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)  # own session: reaches the nanny's child too
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            with_kill = True
        else:
            with_kill = False
    else:
        with_kill = False
    try:  # whatever is left of its process group (e.g. an orphaned worker process)
        os.killpg(proc.pid, signal.SIGKILL if with_kill else 0)
        if not with_kill:
            time.sleep(0.2)
            os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait(5)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A real scheduler + 2 single-threaded workers (CLI processes), loopback only."""
    logdir = tmp_path_factory.mktemp("dask")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), str(HERE.parent),
                                                      env.get("PYTHONPATH")]))
    env.update(engine.BLAS_ENV)
    procs: list[subprocess.Popen] = []
    logs = []

    def start(name: str, args: list[str]) -> None:
        log = open(logdir / f"{name}.log", "wb")
        logs.append(log)
        procs.append(subprocess.Popen([str(DASK), *args], env=env, cwd=logdir, stdout=log,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True))

    client = None
    try:
        start("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                            "--no-dashboard", "--dashboard-address", "127.0.0.1:0"])
        for i in range(2):
            start(f"worker{i}", ["worker", addr, "--nworkers", "1", "--nthreads", "1",
                                 "--no-dashboard", "--host", "127.0.0.1",
                                 "--local-directory", str(logdir / f"w{i}")])
        try:
            client = Client(addr, timeout=30, set_as_default=False)
            client.wait_for_workers(2, timeout=30)
        except Exception as exc:
            text = "\n".join(p.read_text(errors="replace")[-2000:] for p in logdir.glob("*.log"))
            raise RuntimeError(f"dask cluster did not come up: {exc}\n{text}") from exc
        yield addr, client
    finally:
        if client is not None:
            client.close()
        for p in reversed(procs):  # workers first, then the scheduler
            _stop(p)
        for log in logs:
            log.close()


def _rows_by_hash(out_dir, base_key=None):
    rows = store.read_rows(out_dir)
    by = {r["point_hash"]: r for r in rows}
    assert len(by) == len(rows), "duplicate point_hash in dataset"
    return by


def _raw_row_count(out_dir) -> int:
    """Rows physically on disk (no read-side dedup)."""
    return sum(pq.ParquetFile(p).metadata.num_rows
               for p in (Path(out_dir) / "points").glob("part-*.parquet"))


def _no_temp_files(out_dir) -> bool:
    return not list((Path(out_dir) / "points").glob(".*tmp"))


# --------------------------------------------------------------------- pure tests


def test_point_hash_is_canonical():
    np = pytest.importorskip("numpy")
    a = engine.point_hash("k", {"a": 1.5, "b": [1, 2]})
    assert a == engine.point_hash("k", {"b": (1, 2), "a": np.float64(1.5)})
    assert a == engine.point_hash("k", {"b": np.array([1, 2]), "a": 1.5})
    assert a != engine.point_hash("k2", {"a": 1.5, "b": [1, 2]})
    assert engine.point_hash("k", {"a": 1}) != engine.point_hash("k", {"a": 1.0})
    assert len(a) == 64
    with pytest.raises(ValueError):
        engine.point_hash("k", {"a": float("nan")})
    with pytest.raises(TypeError):
        engine.point_hash("k", {"a": object()})


def test_adaptive_chunk_size():
    r = engine._Runner(out_dir=Path("."), base_key="k", spec="x:y", result=None, index=None,
                       supersede=set(), chunking=engine.Chunking(), progress=None,
                       fsync=False)
    assert r.next_size(1000, 4) == 1  # no measurement yet: probe with one point
    r.times.extend([0.05] * 9 + [3.0])  # one warm-up outlier does not matter (median)
    assert r.next_size(1000, 4) == 20  # ceil(1 s / 0.05 s)
    assert r.next_size(40, 4) == 10  # tail: never more than remaining / in-flight target
    r.times.extend([1e-6] * 100)
    assert r.next_size(10**6, 4) == 10_000  # capped
    assert r.next_size(2000, 4) == 2000  # trivial points: no tail splitting


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    (tmp_path / "points").mkdir()
    target = tmp_path / "points" / "part-x.parquet"

    def boom(table, where, **kw):
        where.write(b"PAR1 partial")
        raise OSError("disk full")

    monkeypatch.setattr(store.pq, "write_table", boom)
    with pytest.raises(OSError):
        store.atomic_write_table(store.rows_to_table([{"a": 1}]), target)
    assert list((tmp_path / "points").iterdir()) == []


def test_non_importable_evaluate_is_rejected_before_starting_a_cluster(tmp_path):
    with pytest.raises(ValueError, match="top-level"):
        engine.run_sweep(lambda b, o: {}, {}, [{"x": 1}], tmp_path)
    assert not list((tmp_path / "points").glob("*")) if (tmp_path / "points").exists() else True
    res = engine.run_sweep(lambda b, o: {"v": o["x"] + 1}, {}, [{"x": 1}], tmp_path,
                           execution=engine.Execution(serial=True))
    assert res.computed == 1 and store.read_rows(tmp_path)[0]["v"] == 2


def _returns_reserved(base, overrides):
    return {"status": "certified"}


def _returns_list(base, overrides):
    return [1, 2]


def test_bad_rows_become_error_rows_serial(tmp_path):
    res = engine.run_sweep(_returns_reserved, {}, [{"x": 1}], tmp_path / "a",
                           execution=engine.Execution(serial=True))
    [row] = store.read_rows(tmp_path / "a")
    assert res.errors == 1 and row["status"] == "error" and "reserved" in row["error"]
    engine.run_sweep(_returns_list, {}, [{"x": 1}], tmp_path / "b",
                     execution=engine.Execution(serial=True))
    [row] = store.read_rows(tmp_path / "b")
    assert row["status"] == "error" and "expected a dict" in row["error"]


def test_heterogeneous_schemas_unify_and_export_csv(tmp_path):
    pts = [{"x": i} for i in range(9)] + [{"x": 4}]  # one duplicate in the input
    res = engine.run_sweep(tf.evaluate_hetero, {}, pts, tmp_path,
                           execution=engine.Execution(serial=True),
                           chunking=engine.Chunking(size=1))
    assert (res.requested, res.duplicates, res.computed, res.chunks) == (9, 1, 9, 9)
    t = store.read_table(tmp_path, sort_by="x")
    assert t.num_rows == 9
    assert list(t.column_names[:6]) == list(store.META_COLUMNS)
    assert t.schema.field("v").type == "string"  # int / str / float across files -> text
    rows = t.to_pylist()
    assert [r["v"] for r in rows[:3]] == ["0", "text-1", "2.5"]
    assert rows[0]["vec"] == [0, 1] and rows[1]["vec"] is None
    assert rows[1]["only_here"] is True and rows[0]["only_here"] is None
    assert rows[2]["nested"] == {"a": 2}
    csv = store.export_csv(tmp_path, tmp_path / "out.csv", sort_by="x")
    back = pacsv.read_csv(csv)
    assert back.num_rows == 9
    assert json.loads(back.column("vec").to_pylist()[0]) == [0, 1]
    assert _no_temp_files(tmp_path)


def test_leftover_duplicates_resolve_newest_and_compact(tmp_path):
    engine.run_sweep(tf.evaluate, BASE, POINTS16[:6], tmp_path,
                     execution=engine.Execution(serial=True), chunking=engine.Chunking(size=3))
    files = sorted((tmp_path / "points").glob("part-*.parquet"))
    assert len(files) == 2
    # what a crash between "write new file" and "drop rows from the old file" leaves
    t = pq.read_table(files[0])
    newer = t.set_column(t.schema.get_field_index("label"), "label",
                         store.pa.array(["NEW"] * t.num_rows))
    store.atomic_write_table(store.with_meta(newer, time.time_ns()),
                               tmp_path / "points" / "part-zzzz.parquet")
    assert _raw_row_count(tmp_path) == 9
    rows = _rows_by_hash(tmp_path)  # read side: one row per hash, newest file wins
    assert len(rows) == 6 and sum(r["label"] == "NEW" for r in rows.values()) == 3
    assert store.stored_hashes(tmp_path) == set(rows)
    res = engine.run_sweep(tf.evaluate, BASE, POINTS16[:6], tmp_path,
                           execution=engine.Execution(serial=True))
    assert res.computed == 0 and _raw_row_count(tmp_path) == 6  # compacted on start
    assert store.compact(tmp_path) == 0
    assert sum(r["label"] == "NEW" for r in store.read_rows(tmp_path)) == 3


# -------------------------------------------------------- external cluster tests


def test_external_workers_are_pinned(dask_cluster):
    _, client = dask_cluster
    info = engine.check_workers(client)
    assert len(info) == 2
    for w in info.values():
        assert w["env"]["OMP_NUM_THREADS"] == "1"
        assert w["env"]["OPENBLAS_NUM_THREADS"] == "1"
        if w["blas"]:
            assert set(w["blas"].values()) == {1}


def test_scheduler_address_sweep_equals_serial_loop(dask_cluster, tmp_path):
    addr, _ = dask_cluster
    seen = []
    res = engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path, progress=seen.append,
                           execution=engine.Execution(scheduler_address=addr))
    assert (res.requested, res.computed, res.skipped, res.errors) == (16, 16, 0, 0)
    assert res.workers == 2 and res.chunks == len(seen) > 1 and sum(res.chunk_sizes) == 16
    assert seen[-1].done == seen[-1].total == 16 and seen[-1].eta_s == 0
    by = _rows_by_hash(tmp_path)
    base_key = engine.content_hash(BASE)
    assert len(by) == 16
    for p in POINTS16:  # the in-process serial loop
        expected = tf.evaluate(BASE, p)
        row = by[engine.point_hash(base_key, p)]
        assert row["status"] == "ok" and row["error"] is None
        assert {k: row[k] for k in expected} == expected
        assert {k: row[k] for k in p} == p and json.loads(row["overrides"]) == p
    files = list((tmp_path / "points").glob("part-*.parquet"))
    assert len(files) == res.chunks and _no_temp_files(tmp_path)
    # Same rows through the serial executor (minus timings).
    engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path / "serial",
                     execution=engine.Execution(serial=True))
    strip = lambda r: {k: v for k, v in r.items() if k != "eval_s"}  # noqa: E731
    ser = _rows_by_hash(tmp_path / "serial")
    assert {h: strip(r) for h, r in ser.items()} == {h: strip(r) for h, r in by.items()}


def test_interrupt_then_resume_computes_only_missing(dask_cluster, tmp_path):
    addr, client = dask_cluster
    calls = []

    def stop_after_two(p):
        calls.append(p)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(engine.SweepInterrupted) as ei:
        engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path, progress=stop_after_two,
                         execution=engine.Execution(scheduler_address=addr),
                         chunking=engine.Chunking(size=2))
    part = ei.value.result
    assert isinstance(ei.value, KeyboardInterrupt) and part.interrupted
    assert part.computed == 4 and len(store.read_rows(tmp_path)) == 4
    res = engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path,
                           execution=engine.Execution(scheduler_address=addr))
    assert (res.skipped, res.computed, res.superseded) == (4, 12, 0)
    assert len(_rows_by_hash(tmp_path)) == 16 and _raw_row_count(tmp_path) == 16
    res = engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path)  # nothing left: no cluster
    assert (res.skipped, res.computed) == (16, 0)
    assert res.workers == 0 and res.startup_s == 0.0  # no LocalCluster was started
    # the shared cluster is still healthy and idle after the cancellation
    assert client.submit(sum, [1, 2], pure=False).result(timeout=10) == 3



class _SignalsOnCollection:
    """An object whose finaliser receives Ctrl-C, as pyarrow's ParquetWriter does when the
    signal lands while it closes its file: Python prints "Exception ignored" and drops it."""

    def __del__(self):
        signal.raise_signal(signal.SIGINT)


def test_ctrl_c_swallowed_by_a_finaliser_still_stops_the_sweep(tmp_path, monkeypatch):
    # a test run started in the background (`cmd &` without job control) inherits SIGINT
    # ignored, and then no Ctrl-C reaches Python at all: give this process Python's handler
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _swallowed_ctrl_c_stops_the_sweep(tmp_path, monkeypatch)
    finally:
        signal.signal(signal.SIGINT, previous)


def _swallowed_ctrl_c_stops_the_sweep(tmp_path, monkeypatch):
    swallowed = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: swallowed.append(u.exc_type))

    def interrupt_in_a_finaliser(p):
        if p.chunks_done == 2:
            _SignalsOnCollection()  # collected at once: the KeyboardInterrupt is swallowed

    with pytest.raises(engine.SweepInterrupted) as ei:
        engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path, progress=interrupt_in_a_finaliser,
                         execution=engine.Execution(serial=True), chunking=engine.Chunking(size=2))
    assert swallowed == [KeyboardInterrupt]  # the finaliser really swallowed it
    part = ei.value.result
    assert part.interrupted and part.computed == 4 and len(store.read_rows(tmp_path)) == 4
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_resume_false_replaces_rows_without_duplicates(dask_cluster, tmp_path):
    addr, _ = dask_cluster
    engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path,
                     execution=engine.Execution(scheduler_address=addr),
                     chunking=engine.Chunking(size=3))
    assert _raw_row_count(tmp_path) == 16
    t_mid = time.time_ns()
    res = engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path, resume=False,
                           execution=engine.Execution(scheduler_address=addr),
                           chunking=engine.Chunking(size=5))  # different chunk boundaries
    assert (res.skipped, res.computed, res.superseded) == (0, 16, 16)
    assert _raw_row_count(tmp_path) == 16 and len(_rows_by_hash(tmp_path)) == 16
    for p in (tmp_path / "points").glob("part-*.parquet"):
        meta = pq.ParquetFile(p).schema_arrow.metadata
        assert int(meta[b"sweep.written_ns"]) >= t_mid  # every stored row is new
    # interrupted resume=False: old rows of points not yet recomputed stay, once
    with pytest.raises(engine.SweepInterrupted):
        engine.run_sweep(tf.evaluate, BASE, POINTS16, tmp_path, resume=False,
                         progress=lambda p: (_ for _ in ()).throw(KeyboardInterrupt),
                         execution=engine.Execution(scheduler_address=addr),
                         chunking=engine.Chunking(size=4))
    assert _raw_row_count(tmp_path) == 16 and len(_rows_by_hash(tmp_path)) == 16


def test_error_point_becomes_error_row(dask_cluster, tmp_path):
    addr, _ = dask_cluster
    pts = POINTS16[:6] + [{"x": -1.0}, {"x": -2.0, "k": 1}]
    res = engine.run_sweep(tf.evaluate, BASE, pts, tmp_path,
                           execution=engine.Execution(scheduler_address=addr))
    assert (res.computed, res.errors) == (8, 2)
    errs = store.read_rows(tmp_path, status="error")
    assert len(errs) == 2
    for r in errs:
        assert r["error"].startswith("ValueError: negative x=")
        assert "sweep_testfuncs.py" in r["traceback"] and r["y"] is None
    assert len(store.read_rows(tmp_path, status="ok")) == 6
    assert engine.run_sweep(tf.evaluate, BASE, pts, tmp_path).computed == 0
    res = engine.run_sweep(tf.evaluate, BASE, pts, tmp_path, retry_errors=True,
                           execution=engine.Execution(scheduler_address=addr))
    assert (res.skipped, res.computed, res.errors, res.superseded) == (6, 2, 2, 2)
    assert _raw_row_count(tmp_path) == 8


def test_evaluate_not_importable_in_workers_is_a_sweep_error(dask_cluster, tmp_path,
                                                              monkeypatch):
    addr, _ = dask_cluster
    moddir = tmp_path / "clientonly"
    moddir.mkdir()
    (moddir / "clientonly_funcs.py").write_text("def f(base, ov):\n    return {'v': 1}\n")
    monkeypatch.syspath_prepend(str(moddir))  # importable here, not in the workers
    import clientonly_funcs

    with pytest.raises(engine.SweepError, match="cannot import evaluate") as ei:
        engine.run_sweep(clientonly_funcs.f, {}, POINTS16, tmp_path / "out",
                         execution=engine.Execution(scheduler_address=addr))
    assert ei.value.result.computed == 0
    assert store.read_rows(tmp_path / "out") == []  # no bogus error rows persisted


# ------------------------------------------------------------ LocalCluster tests


def test_quiet_local_cluster_workers_log_only_critical_messages():
    """A worker whose heartbeat finds the scheduler gone (the cluster shutting down after
    Ctrl-C) logs an ERROR with a traceback: a quiet sweep's workers must not print it."""
    import logging

    with engine.open_client(n_workers=1) as client:
        levels = client.run(tf.dask_log_level)
    assert list(levels.values()) == [logging.CRITICAL]
    with engine.open_client(n_workers=1, quiet=False) as client:
        assert list(client.run(tf.dask_log_level).values())[0] < logging.ERROR


def test_local_cluster_default_path_pins_blas(tmp_path, monkeypatch):
    # a parent that asks for 4 BLAS threads must still get 1 in the workers
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.setenv(k, "4")
    pts = [{"x": i} for i in range(16)]
    res = engine.run_sweep(tf.evaluate_env, {}, pts, tmp_path,
                           execution=engine.Execution(n_workers=2))
    assert (res.computed, res.errors, res.workers) == (16, 0, 2)
    rows = store.read_rows(tmp_path)
    assert len(rows) == 16
    for r in rows:
        assert r["pid"] != os.getpid()
        assert r["omp_num_threads"] == r["openblas_num_threads"] == r["mkl_num_threads"] == "1"
        if r["blas_threads"] is not None:
            assert r["blas_threads"] == 1
    assert len({r["pid"] for r in rows}) <= 2
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"  # parent environment restored


def test_worker_crash_isolated_to_one_error_row(tmp_path):
    pts = [{"x": i} for i in range(16)]
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        res = engine.run_sweep(tf.evaluate_crash, BASE, pts, tmp_path,
                               execution=engine.Execution(n_workers=2),
                               chunking=engine.Chunking(size=4))
    assert (res.computed, res.errors) == (16, 1)
    [err] = store.read_rows(tmp_path, status="error")
    assert err["x"] == 13 and "worker process died" in err["error"]
    assert len(store.read_rows(tmp_path, status="ok")) == 15


def test_canonical_json_names_where_a_value_is_not_json_like():
    with pytest.raises(ValueError, match=r"non-finite number nan at a\.b\[1\]"):
        engine.canonical_json({"a": {"b": [1.0, float("nan")]}})
    with pytest.raises(ValueError, match="non-finite number inf at <root>"):
        engine.canonical_json(float("inf"))
    with pytest.raises(TypeError, match=r"key 1 at x is not a string"):
        engine.canonical_json({"x": {1: 2}})
    # sorted keys, no spaces, 1 and 1.0 distinct
    assert engine.canonical_json({"b": 1, "a": [1.0, True, None]}) == '{"a":[1.0,true,null],"b":1}'
