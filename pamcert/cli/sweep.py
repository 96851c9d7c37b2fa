"""``pamcert sweep SPEC.toml | BASE.toml --axis ...``: certify a grid of designs on Dask.

Writes the Parquet dataset ``DIR/points/`` (one row per point, resumable), ``DIR/sweep.html``
(the map) and, with ``--export csv``, ``DIR/sweep.csv``; prints the certified region.
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pamcert.errors import DesignFileError, UsageError
from pamcert.progress import Progress, ProgressEvent

__all__ = ["add_parser", "load_spec", "rows_of", "run", "summary_lines"]

EXAMPLES = """\
examples:
  pamcert sweep examples/sweep_bandwidth.toml
      the shipped ω_c × ω_o map (certificate only) into sweeps/sweep_bandwidth/
  pamcert sweep examples/certified.toml --axis gains.omega_c=5:40:36 --axis gains.omega_o=10:200:39
      a quick map around a design: KEY=START:STOP:NUM[:log] or KEY=V1,V2,...
  pamcert sweep spec.toml --scheduler tcp://10.0.0.5:8786 --out runs/map
      on an existing Dask cluster (its workers need pamcert installed)
  pamcert sweep spec.toml --export csv        also DIR/sweep.csv for spreadsheets

Re-running the same sweep computes only the points not yet stored in DIR (--no-resume:
recompute all). Ctrl-C stops cleanly and keeps every finished chunk.
exit codes: 0 the sweep ran (whatever the verdicts), 130 interrupted (Ctrl-C), 2 bad input
"""


def add_parser(sub: Any, command: Any) -> None:
    p = command("sweep", help="certify a grid of designs on Dask: Parquet dataset + HTML map",
                description="Certify every point of a sweep: a sweep file (base design, "
                            "[[axis]] tables, filters), or a design file with --axis options. "
                            "Runs on a private Dask LocalCluster (one single-threaded worker "
                            "per core) or on an existing cluster (--scheduler).",
                epilog=EXAMPLES)
    p.add_argument("file", metavar="FILE", help="sweep file (has base = ...) or design file")
    add_engine_options(p)
    p.add_argument("--axis", action="append", default=[], metavar="KEY=RANGE",
                   help="an axis: KEY=START:STOP:NUM[:log] or KEY=V1,V2,... (numbers SI); "
                        "repeat for more axes")
    sim = p.add_mutually_exclusive_group()
    sim.add_argument("--simulate", action="store_true", default=None,
                     help="also run the design's scenarios at every point")
    sim.add_argument("--no-sim", dest="simulate", action="store_false",
                     help="certificate only (overrides the sweep file's simulate)")
    p.add_argument("--export", choices=("csv",), help="also write DIR/sweep.csv")
    p.add_argument("--pareto", metavar="X,Y",
                   help="columns of the report's Pareto plot, X maximised and Y minimised "
                        "(default room_min,sigma; simulated: room_min,sim_tv_u)")


def add_engine_options(p: argparse.ArgumentParser, *, out: bool = True) -> None:
    """Options shared with ``pamcert tune``: where and how the points run."""
    if out:
        p.add_argument("--out", metavar="DIR", help="the dataset folder (default: "
                       "sweeps/<sweep name>)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="connect to this Dask scheduler (e.g. tcp://host:8786) instead of "
                        "starting a LocalCluster")
    p.add_argument("--workers", type=int, metavar="N",
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--serial", action="store_true",
                   help="run in this process, without Dask (debugging, baselines)")
    p.add_argument("--no-resume", action="store_true",
                   help="recompute points already stored in DIR")
    p.add_argument("--qp-solver", choices=("clarabel", "daqp"), default="daqp",
                   help="QP solver of the simulated MPC (default daqp, as for check; "
                        "clarabel: the interior-point solver, same verdicts, slower)")


def load_spec(file: str, axes: Sequence[str], simulate: bool | None) -> Any:
    """The sweep of FILE: a sweep file, or a design file with ``--axis`` options."""
    import dataclasses

    from pamcert.sweep.spec import SweepSpec, load_sweep, parse_axis_option

    extra = tuple(parse_axis_option(a) for a in axes)
    try:
        data = tomllib.loads(Path(file).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DesignFileError("no such file", path=file) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignFileError(f"cannot read: {exc}", path=file) from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignFileError(f"TOML syntax error: {exc}", path=file) from None
    if "base" in data:
        spec = load_sweep(file, extra_axes=extra)
    else:
        if not extra:
            raise UsageError(f"{file} is a design file: give the axes with --axis KEY=RANGE "
                             "(e.g. --axis gains.omega_c=5:40:8), or pass a sweep file")
        keys = [a.key for a in extra]
        if len(set(keys)) != len(keys):
            raise UsageError("two --axis options sweep the same key")
        spec = SweepSpec(base=Path(file), axes=extra, name=Path(file).stem + "-sweep",
                         path=file)
    if simulate is not None:
        spec = dataclasses.replace(spec, simulate=simulate)
    return spec


def rows_of(out: Path, base_key: str, points: Sequence[dict]) -> list[dict]:
    """The stored rows of exactly these points (a folder may hold other sweeps too)."""
    from pamcert.sweep.engine import point_hash
    from pamcert.sweep.store import read_rows

    want = {point_hash(base_key, p) for p in points}
    return [r for r in read_rows(out) if r.get("point_hash") in want]


def _extent(spec: Any, rows: Sequence[dict]) -> list[str]:
    from pamcert.sweep.report import _axis_number

    out = []
    cert = [r for r in rows if r.get("verdict") == "certified"]
    for a in spec.axes:
        nums = [v for r in cert if isinstance(v := _axis_number(a, r.get(a.key)), int | float)]
        if nums:
            out.append(f"{a.key} {min(nums):g} .. {max(nums):g}")
    return out


def summary_lines(spec: Any, rows: Sequence[dict]) -> list[str]:
    """The console summary: counts, the certified region, failing checks, the best points."""
    from pamcert.sweep.objectives import OBJECTIVES, best_row, objective_value

    n = len(rows)
    cert = sum(r.get("verdict") == "certified" for r in rows)
    errors = sum(r.get("status") == "error" for r in rows)
    lines = [f"{n} points: {cert} certified, {n - cert - errors} not certified, "
             f"{errors} invalid designs"]
    ext = _extent(spec, rows)
    lines.append("certified region: " + ("; ".join(ext) if ext else "empty"))
    fails = Counter(r.get("first_failing") for r in rows
                    if r.get("status") == "ok" and r.get("verdict") != "certified")
    if fails:
        lines.append("first failing check outside it: "
                     + ", ".join(f"{k} ({v})" for k, v in fails.most_common()))
    for name, obj in OBJECTIVES.items():
        r = best_row(rows, obj)
        if r is None:
            continue
        v = objective_value(r, obj)
        where = ", ".join(f"{a.key} = {r.get(a.key)}" for a in spec.axes)
        lines.append(f"best {name}: {v:.4g} {obj.unit} at {where}  (k = ({r['k1']:.5g}, "
                     f"{r['k2']:.5g}), beta = ({r['beta1']:.5g}, {r['beta2']:.5g}, "
                     f"{r['beta3']:.5g}))")
    return lines


def format_sweep_progress(p: ProgressEvent) -> str:
    """One line for a sweep's :class:`~pamcert.progress.ProgressEvent`: points done of the
    points to compute, rate, ETA, and the skipped and error counts when there are any."""
    pct = 100.0 * p.done / p.total if p.total else 100.0
    eta = "?" if p.eta_s is None else f"{p.eta_s:.0f} s"
    s = f"{p.done}/{p.total} ({pct:.0f}%)  {p.rate or 0.0:.2f} pts/s  ETA {eta}"
    if p.skipped:
        s += f"  ({p.skipped} skipped)"
    if p.errors:
        s += f"  {p.errors} errors"
    return s


def progress_printer(stream: Any = None) -> Progress:
    """A progress callback: one self-overwriting line on a terminal, else a line per 10 %."""
    stream = stream or sys.stderr
    tty = hasattr(stream, "isatty") and stream.isatty()
    last = [-1]

    def show(p: ProgressEvent) -> None:
        if tty:
            stream.write(f"\r{format_sweep_progress(p)}\033[K"
                         + ("\n" if p.total is None or p.done >= p.total else ""))
        else:
            decile = math.floor(10 * p.done / p.total) if p.total else 10
            if decile == last[0]:
                return
            last[0] = decile
            stream.write(f"{format_sweep_progress(p)}\n")
        stream.flush()

    return show


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from pamcert.cli.outputs import atomic_write_text

    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be at least 1")
    spec = load_spec(args.file, args.axis, args.simulate)
    from pamcert.sweep.driver import base_of, run_points
    from pamcert.sweep.engine import SweepInterrupted
    from pamcert.sweep.points import grid_points
    from pamcert.sweep.report import render_sweep_html
    from pamcert.sweep.store import export_csv

    base, design, key = base_of(spec.base, simulate=spec.simulate, scenario=spec.scenario,
                                qp_solver=args.qp_solver)
    points = list(grid_points(spec))
    if not points:
        raise UsageError("the filters keep no point of the grid")
    out = Path(args.out or Path("sweeps") / spec.name)
    print(f"sweep {spec.name}: {len(points)} points of {design.name} "
          f"({'with simulation' if spec.simulate else 'certificate only'}) -> {out}",
          file=sys.stderr)
    interrupted = False
    try:
        res = run_points(base, key, points, out, resume=not args.no_resume,
                         scheduler=args.scheduler, workers=args.workers, serial=args.serial,
                         progress=progress_printer())
    except SweepInterrupted as exc:
        interrupted, res = True, exc.result
        print(f"\ninterrupted: kept {res.computed} points computed in this run "
              f"({res.skipped} were already stored) in {out}", file=sys.stderr)
    rows = rows_of(out, key, points)
    if not interrupted:
        print(f"computed {res.computed} points ({res.skipped} already stored, "
              f"{res.errors} invalid) in {res.elapsed_s:.1f} s on {res.workers} workers",
              file=sys.stderr)
    pareto = tuple(args.pareto.split(",", 1)) if args.pareto else None
    if pareto is not None and len(pareto) != 2:
        raise UsageError("--pareto needs two columns, X,Y")
    report = out / "sweep.html"
    atomic_write_text(report, render_sweep_html(spec, rows, design, pareto=pareto))
    for line in summary_lines(spec, rows):
        print(line)
    print(f"wrote {report}" + (f" and {len(rows)} rows under {out / 'points'}"))
    if args.export == "csv":
        csv = export_csv(out, out / "sweep.csv")
        print(f"wrote {csv}")
    return 130 if interrupted else 0
