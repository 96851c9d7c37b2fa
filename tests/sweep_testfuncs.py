"""Cheap deterministic evaluation functions for the sweep-engine tests and benchmark.

Importable by the workers: the tests put this folder on their PYTHONPATH (a LocalCluster's
spawned workers inherit the parent's sys.path)."""

from __future__ import annotations

import math
import os
import time


def evaluate(base: dict, overrides: dict) -> dict:
    """Deterministic, ~0.2 ms.  x < 0 raises (-> error row)."""
    x = float(overrides.get("x", base.get("x", 0.0)))
    k = int(overrides.get("k", base.get("k", 1)))
    if x < 0:
        raise ValueError(f"negative x={x}")
    s = sum(math.sin(x * i) / i for i in range(1, 200))
    return {"y": x * base.get("scale", 1.0) + k, "s": s, "k2": k * k, "label": f"x={x:g}"}


def evaluate_env(base: dict, overrides: dict) -> dict:
    """Reports where and how it ran: pid and BLAS thread settings."""
    row = {"pid": os.getpid(), "x": overrides.get("x")}
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        row[k.lower()] = os.environ.get(k)
    from pamcert.sweep.engine import _worker_probe
    blas = _worker_probe()["blas"]
    row["blas_threads"] = max(blas.values()) if blas else None
    return row


def evaluate_hetero(base: dict, overrides: dict) -> dict:
    """Column types and sets differ between points (schema unification)."""
    x = overrides["x"]
    if x % 3 == 0:
        return {"v": int(x), "tag": "int", "vec": [x, x + 1]}
    if x % 3 == 1:
        return {"v": f"text-{x}", "only_here": True}
    return {"v": float(x) + 0.5, "nested": {"a": x}}


def evaluate_crash(base: dict, overrides: dict) -> dict:
    """Kills its worker process for x == 13 (native-solver segfault stand-in)."""
    if overrides["x"] == 13:
        os._exit(3)
    return evaluate(base, overrides)


def trivial(base: dict, overrides: dict) -> dict:
    return {"v": overrides["i"]}


def work(base: dict, overrides: dict) -> dict:
    """A fixed amount of pure-Python CPU work (base['iterations'] loop turns):
    unlike a wall-clock busy loop, it takes longer when it gets less CPU."""
    x = 0
    for j in range(base.get("iterations", 100_000)):
        x = (x + j * j) % 1_000_003
    return {"i": overrides["i"], "x": x}


def busy(base: dict, overrides: dict) -> dict:
    """Spins for base['seconds'] of *wall-clock* time (CPU-bound, but not a
    throughput measure: it ends on time however little CPU it got)."""
    t_end = time.perf_counter() + base.get("seconds", 0.1)
    n = 0
    while time.perf_counter() < t_end:
        n += 1
    return {"i": overrides["i"], "spins": n}


def sleepy(base: dict, overrides: dict) -> dict:
    time.sleep(base.get("seconds", 0.1))
    return {"i": overrides["i"]}


def dask_log_level() -> int:
    """The effective level of the ``distributed`` logger where it runs (a worker)."""
    import logging

    return logging.getLogger("distributed").getEffectiveLevel()
