"""Execution and persistence engine for design-space sweeps.

Generic over an evaluation function ``evaluate(base: dict, overrides: dict) -> dict``
that must be a *top-level importable* function (workers import it by name).

Execution
    Dask distributed.  By default a private ``LocalCluster`` with one
    single-threaded worker process per core, BLAS pools pinned to one thread,
    no dashboard, quiet logs.  :class:`Execution` says otherwise:
    ``scheduler_address`` connects to an existing cluster, ``client`` reuses a
    caller's client, ``serial`` runs in-process without Dask (debugging /
    baseline).

    Points are grouped into chunks of about ``Chunking.target_seconds`` of work.
    The chunk size is adaptive: the first wave is one single-point chunk per
    worker thread (probe + warm-up); afterwards each new chunk gets
    ``ceil(target / t_point)`` points, where ``t_point`` is the median of the
    per-point times measured *inside* the workers so far, capped so that the
    tail of the sweep stays balanced over the workers.  Only one chunk per
    live worker thread is in flight (the next is submitted as soon as one
    finishes, before its file is written), so Ctrl-C has little to cancel,
    huge sweeps do not flood the scheduler, and a worker that dies (e.g. a
    segfaulting solver) only takes its own chunk down: that chunk is split and
    its points re-run one per task, and the point that kills a worker again
    becomes an error row.

Persistence
    ``DIR/points/part-<chunk key>.parquet``: one Parquet file per completed
    chunk, written by the client process (workers need no shared file system)
    to a temp file in the same folder, fsync'ed, then ``os.replace``'d.  Every
    row has ``point_hash = sha256(canonical JSON {"base": base_key,
    "overrides": overrides})``.  Re-running skips points whose hash is already
    stored.  ``resume=False`` recomputes everything; rows that a new chunk
    supersedes are removed from the older files right after the new file is
    written (file rewritten atomically, or deleted when empty), and readers
    resolve any leftover duplicate by "newest file wins".

Row layout (reserved column names)
    point_hash, status ("ok" | "error"), error (message or null), eval_s,
    base_key, overrides (canonical JSON), then one column per override key,
    then the evaluation's own columns (which win over an override column of the
    same name).  Error rows also carry ``traceback`` and lack the evaluation's
    columns; schemas are unified when reading.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import hashlib
import importlib
import json
import logging
import math
import os
import signal
import statistics
import threading
import time
import traceback
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from pamcert.progress import Progress, ProgressEvent
from pamcert.sweep.store import (
    FORMAT_VERSION,
    META_COLUMNS,
    PART_PREFIX,
    PART_SUFFIX,
    POINTS_DIR,
    DatasetIndex,
    atomic_write_table,
    clean_stale_temps,
    fsync_dir,
    rows_to_table,
    with_meta,
)

__all__ = [
    "BLAS_ENV",
    "META_COLUMNS",
    "Chunking",
    "Execution",
    "SweepError",
    "SweepInterrupted",
    "SweepResult",
    "canonical_json",
    "check_workers",
    "content_hash",
    "open_client",
    "point_hash",
    "run_sweep",
]


#: Columns the engine adds to every row; an evaluation must not return them.
_RESERVED = frozenset(META_COLUMNS) | {"traceback"}

#: Environment pinning every BLAS / OpenMP pool in the workers to one thread.
BLAS_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}

_MAX_MESSAGE = 2000
_MAX_TRACEBACK = 8000

log = logging.getLogger(__name__)


class SweepError(RuntimeError):
    """The sweep could not go on (infrastructure failure, not a point's error).

    ``result`` holds the partial :class:`SweepResult`; finished chunks are on disk.
    """

    def __init__(self, message: str, result: SweepResult | None = None):
        super().__init__(message)
        self.result = result


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep: pending work cancelled, finished chunks kept.

    Subclasses KeyboardInterrupt so an uncaught one still stops a script;
    ``result`` holds the partial :class:`SweepResult`.
    """

    def __init__(self, result: SweepResult):
        super().__init__("sweep interrupted")
        self.result = result


class WorkerSetupError(RuntimeError):
    """Raised inside a worker when the evaluation function cannot be imported."""


# --------------------------------------------------------------------------- hashing


def _canon(obj: Any, path: str = "") -> Any:
    """Reduce *obj* to plain JSON types (numpy scalars/arrays included)."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise ValueError(f"non-finite number {obj!r} at {path or '<root>'}")
        return float(obj)
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"key {k!r} at {path or '<root>'} is not a string")
            out[k] = _canon(v, f"{path}.{k}" if path else k)
        return out
    if isinstance(obj, (list, tuple)):
        return [_canon(v, f"{path}[{i}]") for i, v in enumerate(obj)]
    mod = type(obj).__module__
    if mod == "numpy" or mod.startswith("numpy."):
        if hasattr(obj, "tolist"):  # ndarray and numpy scalars
            return _canon(obj.tolist(), path)
    raise TypeError(
        f"value of type {type(obj).__name__} at {path or '<root>'} is not JSON-like"
    )


def canonical_json(obj: Any) -> str:
    """Deterministic JSON: sorted keys, no spaces, shortest float repr, no NaN.

    ``1`` and ``1.0`` stay distinct (the evaluation receives what was hashed).
    """
    return json.dumps(
        _canon(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False
    )


def content_hash(obj: Any) -> str:
    """sha256 hex of bytes/str as given, or of the canonical JSON of anything else."""
    if isinstance(obj, bytes):
        data = obj
    elif isinstance(obj, str):
        data = obj.encode()
    else:
        data = canonical_json(obj).encode()
    return hashlib.sha256(data).hexdigest()


def point_hash(base_key: str, overrides: Mapping[str, Any]) -> str:
    """Identity of one sweep point: sha256 of canonical {"base": key, "overrides": ...}."""
    return content_hash({"base": base_key, "overrides": overrides})


def _chunk_key(hashes: Iterable[str]) -> str:
    return hashlib.sha256("\n".join(sorted(hashes)).encode()).hexdigest()[:32]


# ------------------------------------------------------------------- evaluation side


def _spec_of(evaluate: Callable[..., Any] | str, *, allow_any: bool) -> str | Callable[..., Any]:
    """Turn *evaluate* into "module:qualname" (checked importable), or keep it (serial)."""
    if isinstance(evaluate, str):
        _resolve(evaluate)  # fail early, in the client, with a clear message
        return evaluate
    if not callable(evaluate):
        raise TypeError(f"evaluate must be callable or 'module:function', got {evaluate!r}")
    mod = getattr(evaluate, "__module__", None)
    qual = getattr(evaluate, "__qualname__", None)
    ok = bool(mod and qual) and mod != "__main__" and "<" not in qual
    if ok:
        try:
            ok = _resolve(f"{mod}:{qual}") is evaluate
        except Exception:
            ok = False
    if ok:
        return f"{mod}:{qual}"
    if allow_any:
        return evaluate
    raise ValueError(
        f"evaluate={evaluate!r} is not a top-level function of an importable module "
        "(lambdas, nested functions and functions defined in __main__ cannot be "
        "imported by the workers); move it into a module on the workers' path"
    )


@functools.lru_cache(maxsize=32)
def _resolve(spec: str) -> Callable[..., Any]:
    mod_name, _, qual = spec.partition(":")
    if not mod_name or not qual:
        raise ValueError(f"evaluate spec {spec!r} is not of the form 'module:function'")
    obj: Any = importlib.import_module(mod_name)
    for part in qual.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise TypeError(f"{spec} is not callable")
    return obj


def _plain(value: Any, where: str) -> Any:
    """Row values: JSON-like plus datetime/Decimal/bytes; numpy reduced to Python."""
    if value is None or isinstance(value, (bool, int, float, str, bytes)):
        return value
    mod = type(value).__module__
    if mod == "numpy" or mod.startswith("numpy."):
        if hasattr(value, "tolist"):
            return _plain(value.tolist(), where)
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, where) for v in value]
    if mod in ("datetime", "decimal"):
        return value
    raise TypeError(
        f"column {where!r}: unsupported value of type {type(value).__name__} "
        "(rows must hold numbers, strings, bools, None, lists or dicts)"
    )


def _error_fields(exc: BaseException) -> dict[str, Any]:
    msg = f"{type(exc).__name__}: {exc}"
    if len(msg) > _MAX_MESSAGE:
        msg = msg[: _MAX_MESSAGE - 3] + "..."
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return {"status": "error", "error": msg, "traceback": tb[-_MAX_TRACEBACK:]}


def _error_row(base_key: str, h: str, ov: Mapping[str, Any], ov_json: str,
               exc: BaseException) -> dict[str, Any]:
    row: dict[str, Any] = {"point_hash": h, "status": "error", "error": None, "eval_s": None,
                           "base_key": base_key, "overrides": ov_json}
    row.update({k: _plain(v, k) for k, v in ov.items()})
    row.update(_error_fields(exc))
    return row


def _evaluate_one(
    fn: Callable[..., Any], base: Any, base_key: str, h: str, ov: dict[str, Any], ov_json: str
) -> tuple[dict[str, Any], float]:
    t0 = time.perf_counter()
    row: dict[str, Any] = {"point_hash": h, "status": "ok", "error": None, "eval_s": None,
                           "base_key": base_key, "overrides": ov_json}
    row.update({k: _plain(v, k) for k, v in ov.items()})
    try:
        t_eval = time.perf_counter()
        out = fn(copy.deepcopy(base), copy.deepcopy(ov))
        row["eval_s"] = time.perf_counter() - t_eval
        if not isinstance(out, Mapping):
            raise TypeError(f"evaluate returned {type(out).__name__}, expected a dict")
        clash = sorted(_RESERVED.intersection(out))
        if clash:
            raise ValueError(f"evaluate returned reserved column name(s) {clash}")
        row.update({str(k): _plain(v, str(k)) for k, v in out.items()})
    except Exception as exc:  # never BaseException: Ctrl-C must not become a row
        if row["eval_s"] is None:
            row["eval_s"] = time.perf_counter() - t_eval
        eval_s = row["eval_s"]
        row = _error_row(base_key, h, ov, ov_json, exc)
        row["eval_s"] = eval_s
    return row, time.perf_counter() - t0


def _run_chunk(
    evaluate: str | Callable[..., Any],
    base: Any,
    base_key: str,
    items: Sequence[tuple[str, dict[str, Any], str]],
) -> dict[str, Any]:
    """Worker task: evaluate one chunk, return plain rows + per-point timings."""
    t0 = time.perf_counter()
    if isinstance(evaluate, str):
        try:
            fn = _resolve(evaluate)
        except Exception as exc:
            raise WorkerSetupError(
                f"cannot import evaluate {evaluate!r} in worker pid {os.getpid()}: "
                f"{type(exc).__name__}: {exc} (is its module on the workers' PYTHONPATH?)"
            ) from exc
    else:
        fn = evaluate
    rows, times = [], []
    for h, ov, ov_json in items:
        row, dt = _evaluate_one(fn, base, base_key, h, ov, ov_json)
        rows.append(row)
        times.append(dt)
    return {"rows": rows, "times": times, "chunk_s": time.perf_counter() - t0, "pid": os.getpid()}


# -------------------------------------------------------------------- cluster side


def _cpu_count() -> int:
    f = getattr(os, "process_cpu_count", None)  # 3.13+: honours the affinity mask
    if f is not None:
        return f() or 1
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


@contextlib.contextmanager
def _pinned_spawn_env(env: Mapping[str, str]) -> Iterator[None]:
    """Make *env* visible when the nannies spawn worker processes, then restore.

    The nanny reads ``distributed.nanny.pre-spawn-environ`` but lets the parent's
    os.environ override it, and it writes the result into the parent's
    os.environ before spawning.  Variables given only via ``env=`` are applied
    in the child *after* numpy is already imported, i.e. too late for BLAS.
    """
    import dask

    saved = {k: os.environ.get(k) for k in env}
    pre = dict(dask.config.get("distributed.nanny.pre-spawn-environ") or {})
    pre.update(env)
    try:
        os.environ.update(env)
        with dask.config.set({"distributed.nanny.pre-spawn-environ": pre}):
            yield
    finally:
        _restore_env(saved)


def _restore_env(saved: Mapping[str, str | None]) -> None:
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


class IgnoreSigint(WorkerPlugin):
    """Worker plugin: the worker process ignores SIGINT.

    Ctrl-C in a terminal signals the whole foreground process group, so the
    LocalCluster worker processes would each get a KeyboardInterrupt and dump
    tracebacks while the client is still cancelling; with this plugin only the
    client reacts and shuts the cluster down in order.
    """

    name = "sweep-ignore-sigint"

    def setup(self, worker: Any) -> None:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


_NOISY_LOGGERS = ("distributed", "tornado", "bokeh")


#: Dask's own log level in a quiet sweep. Only CRITICAL gets through: while a cluster shuts
#: down after Ctrl-C a worker whose heartbeat finds the scheduler gone logs that at ERROR
#: level, traceback included, and the user sees a traceback for a clean interruption. The
#: engine reports real failures itself (error rows, SweepError, worker crashes).
QUIET_LOG_LEVEL = logging.CRITICAL


class QuietWorkerLogs(WorkerPlugin):
    """Worker plugin: the worker's Dask loggers let only ``level`` and above through
    (LocalCluster's ``silence_logs`` sets the handlers of the process it runs in, not the
    workers' loggers)."""

    name = "sweep-quiet-logs"

    def __init__(self, level: int) -> None:
        self.level = level

    def setup(self, worker: Any) -> None:
        for name in _NOISY_LOGGERS:
            logging.getLogger(name).setLevel(self.level)


@contextlib.contextmanager
def _quiet_logs(level: int = QUIET_LOG_LEVEL) -> Iterator[None]:
    saved = {}
    for name in _NOISY_LOGGERS:
        lg = logging.getLogger(name)
        saved[name] = lg.level
        if lg.getEffectiveLevel() < level:
            lg.setLevel(level)
    try:
        yield
    finally:
        for name, lvl in saved.items():
            logging.getLogger(name).setLevel(lvl)


@contextlib.contextmanager
def open_client(
    scheduler_address: str | None = None,
    n_workers: int | None = None,
    *,
    worker_env: Mapping[str, str] | None = None,
    quiet: bool = True,
    timeout: float = 30.0,
    **cluster_kwargs: Any,
) -> Iterator[Any]:
    """A ``distributed.Client``: connected to *scheduler_address*, or to a
    private LocalCluster (``n_workers`` processes, default one per core, each
    single-threaded, BLAS pinned, 127.0.0.1 only, no dashboard).  Closes what
    it opened (never shuts down an external cluster)."""
    from distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if quiet:
            stack.enter_context(_quiet_logs())
        if scheduler_address is not None:
            client = Client(scheduler_address, timeout=timeout, set_as_default=False)
            stack.callback(_close_quietly, client)
        else:
            env = {**BLAS_ENV, **(worker_env or {})}
            # The nanny writes the pre-spawn variables into this process's
            # os.environ again on every worker (re)start: restore at the end too.
            stack.callback(_restore_env, {k: os.environ.get(k) for k in env})
            kw: dict[str, Any] = dict(
                n_workers=n_workers or _cpu_count(),
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                worker_dashboard_address=None,
                # dashboard_address=None only drops the dashboard pages: the
                # scheduler still serves /health & metrics on :8787 (warning
                # "Port 8787 is already in use" when two clusters run).
                # Random loopback port instead, no dashboard.
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                silence_logs=QUIET_LOG_LEVEL if quiet else logging.WARN,
                env=env,
                plugins={IgnoreSigint(), *([QuietWorkerLogs(QUIET_LOG_LEVEL)] if quiet else [])},
            )
            kw.update(cluster_kwargs)
            with _pinned_spawn_env(env):
                cluster = LocalCluster(**kw)
            stack.callback(_close_quietly, cluster)
            client = Client(cluster, set_as_default=False, timeout=timeout)
            stack.callback(_close_quietly, client)  # LIFO: client first, then cluster
        yield client


def _close_quietly(obj: Any) -> None:
    try:
        obj.close(timeout=10)
    except Exception as exc:  # closing must not mask the sweep's own outcome
        log.debug("closing %r failed: %s", obj, exc)


def _worker_probe() -> dict[str, Any]:
    """Runs in a worker: BLAS thread counts and the relevant environment."""
    info: dict[str, Any] = {"pid": os.getpid(), "env": {k: os.environ.get(k) for k in BLAS_ENV}}
    try:
        import numpy  # noqa: F401  (loads its BLAS)
    except ImportError:
        pass
    try:
        from threadpoolctl import threadpool_info
        info["blas"] = {d.get("filepath", d.get("prefix")): d.get("num_threads")
                        for d in threadpool_info()}
        info["blas_probe"] = "threadpoolctl"
        return info
    except ImportError:
        pass
    import ctypes

    blas: dict[str, int] = {}
    try:
        with open("/proc/self/maps") as fh:
            libs = sorted({ln.split()[-1] for ln in fh
                           if ".so" in ln and ("blas" in ln.lower() or "mkl" in ln.lower())})
    except OSError:
        libs = []
    syms = ("openblas_get_num_threads", "scipy_openblas_get_num_threads64_",
            "scipy_openblas_get_num_threads", "openblas_get_num_threads64_", "MKL_Get_Max_Threads")
    for p in libs:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for s in syms:
            if hasattr(lib, s):
                blas[p] = int(getattr(lib, s)())
                break
    info["blas"] = blas
    info["blas_probe"] = "ctypes"
    return info


def check_workers(client: Any) -> dict[str, dict[str, Any]]:
    """Per worker address: pid, BLAS env vars, live BLAS thread counts
    (threadpoolctl if installed, else the OpenBLAS/MKL C API via ctypes)."""
    return client.run(_worker_probe)


# ------------------------------------------------------------------------ options


@dataclasses.dataclass(frozen=True)
class Execution:
    """Where a sweep's points are evaluated.

    The first that applies: ``client`` (the caller's, kept open) > ``scheduler_address``
    (connect to that Dask scheduler) > ``serial`` (in this process; any callable allowed) > a
    private LocalCluster of ``n_workers`` processes (default: one per usable core), started
    only when some point is left to compute.

    Attributes
    ----------
    client : distributed.Client or None
    scheduler_address : str or None
    n_workers : int or None
    serial : bool
    worker_env : dict of str to str, optional
        Extra environment of a private LocalCluster's workers (BLAS pools are always pinned
        to one thread, :data:`BLAS_ENV`).
    quiet : bool
        Silence Dask's own logging while the sweep runs.
    """

    client: Any = None
    scheduler_address: str | None = None
    n_workers: int | None = None
    serial: bool = False
    worker_env: Mapping[str, str] | None = None
    quiet: bool = True


@dataclasses.dataclass(frozen=True)
class Chunking:
    """How points are grouped into the Parquet chunks (one file, one task, each).

    Attributes
    ----------
    size : int or None
        Fixed points per chunk; None (default) adapts it so a chunk takes about
        ``target_seconds``.
    target_seconds : float
    max_points : int
        Upper limit of the adaptive size.
    inflight_per_thread : int
        Chunks submitted per worker thread (1: the next chunk is sent when one finishes, a
        few ms of scheduler round-trip per ~1 s chunk; 2 hides that, but a worker crash then
        also charges the queued chunk).
    """

    size: int | None = None
    target_seconds: float = 1.0
    max_points: int = 10_000
    inflight_per_thread: int = 1


# ------------------------------------------------------------------------ result


@dataclasses.dataclass
class SweepResult:
    out_dir: Path
    requested: int = 0        # unique points asked for
    duplicates: int = 0       # repeated points in the input (computed once)
    skipped: int = 0          # already stored (resume)
    to_compute: int = 0
    computed: int = 0         # rows written in this run (ok + error)
    errors: int = 0           # of which error rows
    superseded: int = 0       # older stored rows replaced (resume=False / retry_errors)
    chunks: int = 0
    chunk_sizes: list[int] = dataclasses.field(default_factory=list)
    files: list[Path] = dataclasses.field(default_factory=list)
    workers: int = 0          # worker threads used (1 for serial)
    startup_s: float = 0.0    # cluster start / connect
    compute_s: float = 0.0    # first submit .. last chunk written (no startup/shutdown)
    elapsed_s: float = 0.0
    interrupted: bool = False

    @property
    def rate(self) -> float:
        return self.computed / self.compute_s if self.compute_s > 0 else 0.0


# --------------------------------------------------------------------- the sweep



class _InterruptLatch:
    """Remembers a Ctrl-C that library code swallowed, so the sweep still stops.

    Python raises KeyboardInterrupt in whatever frame runs when SIGINT arrives.
    If that frame is a ``__del__`` (pyarrow's ParquetWriter closes its file in
    one, right inside every chunk write) the exception is printed as
    "Exception ignored" and lost, and the sweep would run to the end.  Inside
    the latch the SIGINT handler also records the signal; :meth:`check` raises
    it again at the next chunk boundary.  A handler other than Python's default
    (or SIGINT ignored) is left alone.
    """

    def __init__(self) -> None:
        self.hit = False
        self._previous: Any = None

    def __enter__(self) -> _InterruptLatch:
        if threading.current_thread() is threading.main_thread():
            previous = signal.getsignal(signal.SIGINT)
            if previous is signal.default_int_handler:
                self._previous = previous
                signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.hit = True
        raise KeyboardInterrupt

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None

    def check(self) -> None:
        """Raise the KeyboardInterrupt a library swallowed, once."""
        if self.hit:
            self.hit = False
            raise KeyboardInterrupt


class _Runner:
    def __init__(self, *, out_dir: Path, base_key: str, spec: Any, result: SweepResult,
                 index: DatasetIndex, supersede: set[str], chunking: Chunking,
                 progress: Progress | None, fsync: bool):
        self.out_dir, self.base_key, self.spec = out_dir, base_key, spec
        self.res, self.idx, self.supersede = result, index, supersede
        self.fixed, self.target_s = chunking.size, chunking.target_seconds
        self.max_chunk = chunking.max_points
        self.progress, self.fsync = progress, fsync
        self.inflight_per_thread = max(1, chunking.inflight_per_thread)
        self.worker_timeout = 60.0
        self.times: deque[float] = deque(maxlen=512)
        self.points_dir = out_dir / POINTS_DIR
        self.t_start = time.perf_counter()
        self.t_end: float | None = None
        self.interrupts = _InterruptLatch()

    def t_point(self) -> float | None:
        return statistics.median(self.times) if self.times else None

    def next_size(self, remaining: int, inflight_target: int) -> int:
        if self.fixed:
            return max(1, min(self.fixed, remaining))
        t = self.t_point()
        if t is None:
            return 1
        t = max(t, 1e-7)
        n = math.ceil(self.target_s / t)
        # Tail balance: never take more than remaining / (2 x threads) points,
        # but do not split below ~10 % of the target (pointless overhead).
        cap = max(math.ceil(remaining / max(1, inflight_target)),
                  math.ceil(0.1 * self.target_s / t))
        return max(1, min(n, cap, self.max_chunk, remaining))

    def write_chunk(self, rows: list[dict[str, Any]]) -> None:
        written = time.time_ns()
        hashes = {r["point_hash"] for r in rows}
        path = self.points_dir / f"{PART_PREFIX}{_chunk_key(hashes)}{PART_SUFFIX}"
        atomic_write_table(with_meta(rows_to_table(rows), written), path, fsync=self.fsync)
        # The new file supersedes older copies of these points.
        old = hashes & self.supersede
        if old:
            self.idx.files.pop(path, None)  # overwritten in place (same chunk key)
            for p in {self.idx.where[h] for h in old if h in self.idx.where} - {path}:
                self.idx.drop(p, old, fsync=self.fsync)
            self.res.superseded += len(old)
            self.supersede -= old
        self.idx.add(path, written, rows)
        r = self.res
        r.computed += len(rows)
        r.errors += sum(1 for x in rows if x.get("status") == "error")
        r.chunks += 1
        r.chunk_sizes.append(len(rows))
        r.files.append(path)
        if self.progress is not None:
            el = time.perf_counter() - self.t_start
            rate = r.computed / el if el > 0 else 0.0
            eta = (r.to_compute - r.computed) / rate if rate > 0 else None
            self.progress(ProgressEvent("sweep", r.computed, r.to_compute, "",
                                        skipped=r.skipped, errors=r.errors, chunks_done=r.chunks,
                                        elapsed_s=el, rate=rate, eta_s=eta))
        self.interrupts.check()

    # -- serial -------------------------------------------------------------------
    def run_serial(self, base: Any, todo: deque) -> None:
        while todo:
            n = self.next_size(len(todo), 1)
            items = [todo.popleft() for _ in range(n)]
            out = _run_chunk(self.spec, base, self.base_key, items)
            self.times.extend(out["times"])
            self.write_chunk(out["rows"])
        self.t_end = time.perf_counter()

    # -- dask ---------------------------------------------------------------------
    def run_dask(self, client: Any, base: Any, todo: deque) -> None:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        def live_slots() -> int:
            # Re-read after a worker death and once a second: with a stale count
            # two chunks would be queued on one worker, and a crash would then
            # charge the innocent queued chunk as well.
            try:
                return max(1, sum(client.nthreads().values()))
            except Exception:
                return 1

        try:
            client.wait_for_workers(1, timeout=self.worker_timeout)
        except (TimeoutError, OSError) as exc:
            raise SweepError(f"no worker connected within {self.worker_timeout:g} s "
                             f"({client.scheduler.address})", self.res) from exc
        slots = live_slots()
        self.res.workers = slots
        t_slots = time.monotonic()
        # The base goes inline with every chunk (it is small).  Not scattered:
        # scattered data dies with the worker holding it, and the scheduler then
        # cancels every task depending on it ("lost scattered data").
        inflight: dict[Any, list] = {}
        retry: deque = deque()  # single points of chunks whose worker died
        # with_results: the client's event loop fetches each result as soon as the
        # chunk finishes, concurrently (fut.result() here would cost a blocking
        # ~7 ms round-trip per chunk).  Explicit loop: the client is not default.
        ac = as_completed(loop=client.loop, with_results=True, raise_errors=False)
        serial_no = 0

        def submit(items: list) -> None:
            nonlocal serial_no
            serial_no += 1
            fut = client.submit(_run_chunk, self.spec, base, self.base_key, items,
                                key=f"sweep-chunk-{serial_no}-{uuid.uuid4().hex[:8]}",
                                pure=False)
            inflight[fut] = items
            ac.add(fut)

        def refill() -> None:
            limit = self.inflight_per_thread * slots
            while retry and len(inflight) < limit:
                submit([retry.popleft()])  # quarantined points, one per task
            while todo and len(inflight) < limit:
                n = self.next_size(len(todo), 2 * slots)
                submit([todo.popleft() for _ in range(n)])

        try:
            for _ in range(min(slots, len(todo))):  # probe wave: one chunk per worker thread
                n = self.next_size(len(todo), 2 * slots)  # 1 point unless chunk_size is fixed
                submit([todo.popleft() for _ in range(n)])
            for fut, out in ac:
                items = inflight.pop(fut)
                status = fut.status
                if time.monotonic() - t_slots > 1.0:
                    slots, t_slots = live_slots(), time.monotonic()
                if status == "finished":
                    fut.release()
                    self.times.extend(out["times"])
                    refill()  # keep the workers busy while this process writes the file
                    self.write_chunk(out["rows"])
                    continue
                exc = out[1] if status == "error" and isinstance(out, tuple) else None
                fut.release()
                if not isinstance(exc, KilledWorker):
                    what = f"{type(exc).__name__}: {exc}" if exc is not None else status
                    raise SweepError(f"chunk task failed: {what}", self.res) from exc
                if len(items) > 1:  # a worker died: isolate the point that kills it
                    retry.extend(items)
                else:
                    h, ov, ov_json = items[0]
                    row = _error_row(self.base_key, h, ov, ov_json, exc)
                    row["error"] = ("worker process died while evaluating this point "
                                    f"({row['error']})")
                    self.write_chunk([row])
                slots, t_slots = live_slots(), time.monotonic()
                refill()
        finally:
            self.t_end = time.perf_counter()
            if inflight:
                with contextlib.suppress(Exception):
                    client.cancel(list(inflight), force=True)


def _write_manifest(out_dir: Path, spec: Any, base_key: str, res: SweepResult) -> None:
    data = {
        "format": FORMAT_VERSION,
        "layout": f"{POINTS_DIR}/{PART_PREFIX}<chunk key>{PART_SUFFIX}, one file per chunk",
        "last_run": {
            "evaluate": spec if isinstance(spec, str) else repr(spec),
            "base_key": base_key,
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **{k: getattr(res, k) for k in ("requested", "duplicates", "skipped", "computed",
                                            "errors", "superseded", "chunks", "workers",
                                            "interrupted")},
            "elapsed_s": round(res.elapsed_s, 3),
        },
    }
    p = out_dir / "sweep.json"
    tmp = p.with_name(f".sweep.json.{uuid.uuid4().hex[:8]}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, p)


def run_sweep(
    evaluate: Callable[[dict, dict], dict] | str,
    base: Mapping[str, Any],
    points: Iterable[Mapping[str, Any]],
    out_dir: str | os.PathLike[str],
    *,
    base_key: str | None = None,
    resume: bool = True,
    retry_errors: bool = False,
    execution: Execution | None = None,
    chunking: Chunking | None = None,
    progress: Progress | None = None,
    fsync: bool = True,
) -> SweepResult:
    """Evaluate ``evaluate(base, overrides)`` for every point, persisting rows
    under *out_dir* and skipping points already stored.

    evaluate: top-level importable function (or ``"module:function"``); it runs
        in the workers and returns a flat dict.  An exception becomes an error
        row (status="error", error=message, traceback).
    base: the design as a (small, picklable) dict, sent inline with every
        chunk; evaluate gets a deep copy per point, so it may mutate it.
    points: override dicts (JSON-like values; numpy scalars accepted).
    base_key: content hash of everything besides the overrides that determines
        a result (design file bytes, evaluation options/version); default
        ``content_hash(base)``.  Part of every point_hash.
    resume: skip stored points (default); False recomputes all and replaces
        the stored rows.  retry_errors: also recompute stored error rows.
    execution: where the points run (:class:`Execution`; default a private
        LocalCluster, one worker per usable core).
    chunking: points per chunk (:class:`Chunking`; default adaptive, ~1 s).
    progress: called after every written chunk with a
        :class:`pamcert.progress.ProgressEvent` (stage "sweep": points computed of the
        points to compute, skipped, errors, chunks, elapsed time, rate, ETA).
    fsync: flush every chunk file and the folder to disk (tests may turn it off).

    Raises SweepInterrupted (a KeyboardInterrupt) on Ctrl-C and SweepError on
    infrastructure failure, both with ``.result``; chunks written so far stay.
    """
    ex = Execution() if execution is None else execution
    ch = Chunking() if chunking is None else chunking
    t0 = time.perf_counter()
    out = Path(out_dir)
    spec = _spec_of(evaluate, allow_any=ex.serial)
    if base_key is None:
        base_key = content_hash(base)
    res = SweepResult(out_dir=out)

    todo: deque = deque()
    seen: set[str] = set()
    for p in points:
        if not isinstance(p, Mapping):
            raise TypeError(f"a point must be a dict of overrides, got {type(p).__name__}")
        ov = _canon(p)
        clash = sorted(_RESERVED.intersection(ov))
        if clash:
            raise ValueError(f"override key(s) {clash} collide with reserved column names")
        ov_json = canonical_json(ov)
        h = point_hash(base_key, ov)
        if h in seen:
            res.duplicates += 1
            continue
        seen.add(h)
        todo.append((h, ov, ov_json))
    res.requested = len(seen)

    (out / POINTS_DIR).mkdir(parents=True, exist_ok=True)
    clean_stale_temps(out)
    idx = DatasetIndex(out)
    for p_, hs in list(idx.losers.items()):  # duplicates left by an interrupted replace
        idx.drop(p_, hs, fsync=fsync)
    if resume:
        keep = deque(it for it in todo
                     if it[0] not in idx.where or (retry_errors and idx.is_error(it[0])))
        res.skipped = len(todo) - len(keep)
        todo = keep
    supersede = {it[0] for it in todo if it[0] in idx.where}
    res.to_compute = len(todo)

    runner = _Runner(out_dir=out, base_key=base_key, spec=spec, result=res, index=idx,
                     supersede=supersede, chunking=ch, progress=progress, fsync=fsync)
    try:
        with runner.interrupts:
            _compute(runner, base, todo, ex, t0=t0)
    except KeyboardInterrupt as exc:
        res.interrupted = True
        _finish(out, spec, base_key, res, runner, t0)
        raise SweepInterrupted(res) from exc
    except SweepError:
        _finish(out, spec, base_key, res, runner, t0)
        raise
    _finish(out, spec, base_key, res, runner, t0)
    return res


def _compute(runner: _Runner, base: Any, todo: deque, ex: Execution, *, t0: float) -> None:
    """Evaluate *todo* in this process or on a Dask cluster (started here unless given)."""
    res = runner.res
    if not todo:
        return  # nothing to do: do not start a cluster
    if ex.serial:
        res.workers = 1
        runner.t_start = time.perf_counter()
        runner.run_serial(base, todo)
        return
    with contextlib.ExitStack() as stack:
        if ex.quiet:
            stack.enter_context(_quiet_logs())
        client = ex.client
        if client is None:
            client = stack.enter_context(open_client(
                ex.scheduler_address, ex.n_workers, worker_env=ex.worker_env, quiet=ex.quiet))
        res.startup_s = time.perf_counter() - t0
        runner.t_start = time.perf_counter()
        runner.run_dask(client, base, todo)


def _finish(out: Path, spec: Any, base_key: str, res: SweepResult, runner: _Runner,
            t0: float) -> None:
    res.elapsed_s = time.perf_counter() - t0
    if res.to_compute:  # cluster shutdown is not compute time
        res.compute_s = (runner.t_end or time.perf_counter()) - runner.t_start
    if runner.fsync:
        fsync_dir(out / POINTS_DIR)
    with contextlib.suppress(OSError):
        _write_manifest(out, spec, base_key, res)
