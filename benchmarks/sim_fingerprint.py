"""Record, or compare with a recording, every closed-loop trajectory of the shipped examples.

A refactoring or speed-up of the simulation loop must leave the runs bit-identical. This script
runs the simulation stage of every ``examples/*.toml`` design (its scenarios, each controller,
and the Monte Carlo table) and stores, per run, every trajectory array and the metrics without
wall-clock values, plus every ``sim.*`` check (status, margin, message) and the Monte Carlo
summary. ``--compare`` reruns and reports each array that is not identical (``np.array_equal``,
NaN equal to NaN) and each differing metric or check.

Run:  python benchmarks/sim_fingerprint.py --save before.pkl
      python benchmarks/sim_fingerprint.py --compare before.pkl
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pamcert.pipeline import certify  # noqa: E402
from pamcert.simulation.run import TRAJECTORY_FIELDS  # noqa: E402


def _no_timing(obj):
    """``obj`` with every wall-clock entry (keys naming a time in seconds or a rate) removed."""
    if isinstance(obj, dict):
        return {k: _no_timing(v) for k, v in obj.items()
                if not any(w in str(k) for w in ("solve_time", "wall", "per_second"))}
    if isinstance(obj, list | tuple):
        return [_no_timing(v) for v in obj]
    return obj


def fingerprint(path: Path) -> dict:
    """Every run's arrays, metrics and checks of the simulation stage of one design."""
    res = certify(str(path), simulate=True, max_sim_steps=None)
    sim = res.simulation
    out: dict = {"checks": [(c.id, c.status, c.margin, c.message) for c in res.checks
                            if c.id.startswith("sim.")]}
    if sim is None:
        return out
    sim = sim.without_wall_clock()
    for r in sim.runs:
        key = f"{r.scenario}/{r.controller}"
        arrays = {name: np.asarray(getattr(r, name)) for name in TRAJECTORY_FIELDS
                  if getattr(r, name) is not None}
        arrays["qp_iterations"] = np.asarray(r.qp_iterations)
        out[key] = {"arrays": arrays, "metrics": _no_timing(r.metrics.to_dict()),
                    "info": r.info}
    out["monte_carlo"] = _no_timing(sim.monte_carlo)
    return out


def _equal(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype.kind in "fc" and b.dtype.kind in "fc":
            return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))
        return a.shape == b.shape and bool(np.array_equal(a, b))
    return a == b


def _relative(a, b) -> str:
    """`` (max relative difference r)`` of two float arrays of one shape, else ``""``."""
    try:
        x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    except (TypeError, ValueError):
        return ""
    if x.shape != y.shape:
        return ""
    both = np.isfinite(x) & np.isfinite(y)
    if not both.any():
        return ""
    scale = np.maximum(np.abs(x[both]), np.abs(y[both]))
    rel = np.abs(x[both] - y[both]) / np.where(scale > 0, scale, 1.0)
    return f" (max relative difference {rel.max():.2g})"


def _leaf_diffs(a, b, path: str = ""):
    """(path, a, b) of every differing leaf of two nested dicts."""
    if isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys():
        for k in a:
            yield from _leaf_diffs(a[k], b[k], f"{path}.{k}" if path else str(k))
    elif not _equal(a, b):
        yield path, a, b


def compare(old: dict, new: dict) -> list[str]:
    """Every difference between two recordings, as lines."""
    diffs = []
    for design in sorted(old.keys() | new.keys()):
        o, n = old.get(design, {}), new.get(design, {})
        for key in sorted(o.keys() | n.keys()):
            if key not in o or key not in n:
                diffs.append(f"{design}: {key} only in one recording")
                continue
            a, b = o[key], n[key]
            if isinstance(a, dict) and "arrays" in a:
                for name in sorted(a["arrays"].keys() | b["arrays"].keys()):
                    x, y = a["arrays"].get(name), b["arrays"].get(name)
                    if not _equal(x, y):
                        diffs.append(f"{design}: {key}: array {name} differs"
                                     f"{_relative(x, y)}")
                for part in ("metrics", "info"):
                    diffs += [f"{design}: {key}: {part} {path} differs{_relative(x, y)}"
                              for path, x, y in _leaf_diffs(a[part], b[part])]
            elif not _equal(a, b):
                diffs.append(f"{design}: {key} differ")
    return diffs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--save", type=Path)
    g.add_argument("--compare", type=Path)
    ap.add_argument("designs", nargs="*", type=Path)
    args = ap.parse_args()
    designs = args.designs or [p for p in sorted((ROOT / "examples").glob("*.toml"))
                               if "[design]" in p.read_text()]  # not the sweep files
    rec = {}
    for p in designs:
        rec[p.name] = fingerprint(p)
        runs = sum(1 for k in rec[p.name] if "/" in k)
        print(f"{p.name}: {runs} runs, {len(rec[p.name]['checks'])} sim checks", flush=True)
    if args.save:
        args.save.write_bytes(pickle.dumps(rec))
        return 0
    diffs = compare(pickle.loads(args.compare.read_bytes()), rec)
    print("\n".join(diffs) if diffs else "bit-identical: every array, metric and check")
    return 1 if diffs else 0


if __name__ == "__main__":
    raise SystemExit(main())
