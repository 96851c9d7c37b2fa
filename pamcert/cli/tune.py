"""``pamcert tune BASE.toml --objective OBJ --out tuned.toml``: the best certified design.

A coarse grid through the sweep engine, then a compass search inside the certified region
(:mod:`pamcert.sweep.tune`); the winner is written as the base file with the tuned values and
a comment block, after it has been re-certified in this process exactly as ``pamcert check``
certifies it (all scenarios). When no better candidate passes that full check, the base design
is written unchanged if it passes (and the output says so); nothing is written otherwise.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pamcert.errors import UsageError

__all__ = ["add_parser", "default_data_dir", "run"]

EXAMPLES = """\
examples:
  pamcert tune examples/certified.toml --objective smoothness --out tuned.toml
      less input chatter (total variation of u after the settle time), over omega_c, omega_o
  pamcert tune examples/certified.toml --objective room --grid 9 --out roomy.toml
  pamcert tune gains.toml --objective bound --over omega_c,omega_o,mpc.horizon --out t.toml
  pamcert tune gains.toml --objective tracking --range omega_c=5:30 --scheduler tcp://h:8786

objectives: room (largest smallest tightened room), bound (smallest local bound, else sigma),
tracking (smallest simulated tracking error), smoothness (smallest total variation of u).
tracking and smoothness simulate one scenario per point (--scenario; default the design's
first). exit codes: 0 a certified design was written (the base itself when nothing better
passes the full check), 1 none certifies (nothing written), 2 bad input
"""


def add_parser(sub: Any, command: Any) -> None:
    from pamcert.cli.sweep import add_engine_options

    p = command("tune", help="find the best certified design for an objective and write it",
                description="Tune a design: a coarse grid over the axes through the sweep "
                            "engine, then a compass search with the verdict as a hard "
                            "constraint. Writes the base file with the tuned values (and a "
                            "comment block) only after re-certifying it in-process.",
                epilog=EXAMPLES)
    p.add_argument("file", metavar="BASE", help="the base design file")
    p.add_argument("--objective", required=True,
                   choices=("room", "bound", "tracking", "smoothness"))
    p.add_argument("--over", default="omega_c,omega_o", metavar="AXES",
                   help="comma-separated axes: omega_c, omega_o or dotted numeric design keys "
                        "(default omega_c,omega_o)")
    p.add_argument("--out", required=True, metavar="PATH", help="the tuned design file")
    p.add_argument("--grid", type=int, default=7, metavar="N",
                   help="coarse grid points per axis (default 7)")
    p.add_argument("--range", action="append", default=[], metavar="AXIS=LO:HI",
                   help="search range of an axis (default: bandwidths 1/4..4x the base's, "
                        "other keys 1/2..2x)")
    p.add_argument("--scenario", metavar="NAME",
                   help="the scenario simulated per point for tracking/smoothness")
    p.add_argument("--data", metavar="DIR",
                   help="the sweep dataset (default .pamcert-tune/<design>-<objective> in "
                        "the folder of --out, never the current directory)")
    p.add_argument("--rounds", type=int, default=12, metavar="N",
                   help="most compass-search rounds (default 12)")
    add_engine_options(p, out=False)


def default_data_dir(out: str, design: str, objective: str) -> Path:
    """Where ``tune`` keeps its sweep dataset without ``--data``: a hidden folder beside the
    tuned file (``designs/.pamcert-tune/<design>-<objective>`` for ``--out
    designs/tuned.toml``), so a run never writes into the current directory.

    Examples
    --------
    >>> default_data_dir("designs/tuned.toml", "arm", "room").as_posix()
    'designs/.pamcert-tune/arm-room'
    """
    return Path(out).parent / ".pamcert-tune" / f"{design}-{objective}"


def _ranges(items: Sequence[str]) -> dict[str, tuple[float, float]]:
    out = {}
    for it in items:
        name, sep, rng = it.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            a, b = float(lo), float(hi)
        except ValueError:
            a = b = float("nan")
        if not sep or not sep2 or not (a < b):
            raise UsageError(f"--range {it!r}: expected AXIS=LO:HI with LO < HI")
        out[name.strip()] = (a, b)
    return out


def _row_text(r: dict | None, key: str) -> str:
    if r is None:
        return "n/a"
    v = r.get(key)
    if isinstance(v, float):
        return f"{v:.6g}"
    return "n/a" if v is None else str(v)


def _side_by_side(before: dict | None, after: dict, obj: Any, keys: Sequence[str],
                  base_values: dict) -> str:
    rows = [(f"{obj.name}: {obj.column} [{obj.unit}]", obj.column)]
    rows += [(k, k) for k in keys]
    rows += [("verdict", "verdict"), ("k1", "k1"), ("k2", "k2"), ("beta1", "beta1"),
             ("beta2", "beta2"), ("beta3", "beta3"), ("rho(A_zeta)", "rho"),
             ("room_min", "room_min"), ("sigma", "sigma"), ("local_bound", "local_bound"),
             ("sim_tv_u [1/s]", "sim_tv_u"), ("sim_max_du", "sim_max_du"),
             ("sim_max_tracking_error [rad]", "sim_max_tracking_error"),
             ("sim_max_abs_u", "sim_max_abs_u")]
    width = max(len(a) for a, _ in rows)
    lines = [f"  {'':<{width}}  {'before':>14}  {'after':>14}"]
    for label, col in rows:
        b = (f"{base_values[col]:.6g}" if col in base_values and before is not None
             and before.get(col) is None else _row_text(before, col))
        lines.append(f"  {label:<{width}}  {b:>14}  {_row_text(after, col):>14}")
    return "\n".join(lines) + "\n"


def _print_empty_region(result, keys: list[str], closest_failing) -> None:
    """Say that no searched point certifies, and name the checks the closest point fails."""
    near = result.closest or closest_failing(result.search_rows)
    print(f"the certified region is empty on {', '.join(keys)} "
          f"({len(result.grid_rows)} grid points): nothing written")
    if result.base_row is not None and result.base_row.get("verdict") == "certified":
        print("(the base design certifies, but lies outside the searched ranges)")
    if near is not None:
        fails = [(k[len("check."):], near.get("margin." + k[len("check."):]))
                 for k, v in near.items() if k.startswith("check.") and v == "fail"]
        print("closest point: " + ", ".join(f"{k} = {near.get(k)}" for k in keys))
        for cid, m in fails:
            print(f"  fails {cid} (margin {m:.4g})" if isinstance(m, float)
                  else f"  fails {cid}")


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    import contextlib

    import pamcert
    from pamcert.cli.outputs import atomic_write_text
    from pamcert.cli.sweep import progress_printer, rows_of
    from pamcert.sweep.driver import base_of, run_points
    from pamcert.sweep.engine import open_client
    from pamcert.sweep.objectives import OBJECTIVES, objective_value
    from pamcert.sweep.tune import closest_failing, default_comment, tune, tuned_text

    if args.grid < 2:
        raise UsageError("--grid must be at least 2")
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be at least 1")
    over = [s.strip() for s in args.over.split(",") if s.strip()]
    if not over:
        raise UsageError("--over names no axis")
    obj = OBJECTIVES[args.objective]
    design = pamcert.load_design(args.file)
    scenario = None
    if obj.needs_simulation:
        if not design.scenarios:
            raise UsageError(f"--objective {obj.name} simulates, but {args.file} has no "
                             "[[scenario]]")
        scenario = args.scenario or design.scenarios[0].name
    base, _, key = base_of(args.file, simulate=obj.needs_simulation, scenario=scenario,
                           qp_solver=args.qp_solver)
    data = Path(args.data or default_data_dir(args.out, design.name, obj.name))
    print(f"tune {design.name}: objective {obj.name} ({obj.label}) over {', '.join(over)}"
          + (f", simulating scenario {scenario}" if scenario else "")
          + f"; dataset {data}", file=sys.stderr)
    first = [True]

    with contextlib.ExitStack() as stack:
        client = None
        if not args.serial:
            client = stack.enter_context(open_client(args.scheduler, args.workers))

        def evaluate(points: list[dict]) -> list[dict]:
            resume = not (args.no_resume and first[0])
            first[0] = False
            run_points(base, key, points, data, resume=resume, client=client,
                       serial=args.serial, progress=progress_printer())
            return rows_of(data, key, points)

        result = tune(design, evaluate, obj.name, over, grid=args.grid,
                      ranges=_ranges(args.range), max_rounds=args.rounds,
                      log=lambda s: print(s, file=sys.stderr))
    keys = [a.key for a in result.axes]
    if result.best is None:
        _print_empty_region(result, keys, closest_failing)
        return 1
    text = Path(args.file).read_text(encoding="utf-8")
    ranked = sorted((r for r in result.grid_rows + result.search_rows + [result.base_row]
                     if r is not None and r.get("verdict") == "certified"
                     and objective_value(r, obj) is not None),
                    key=lambda r: objective_value(r, obj), reverse=not obj.minimise)
    ranked = [result.best] + [r for r in ranked if r is not result.best]
    for cand in ranked[:3]:
        values = {k: float(cand[k]) if cand.get(k) is not None else result.base_values[k]
                  for k in keys}
        result.best = cand
        comment = default_comment(result, args.file, over)
        new_text = tuned_text(text, design.source.key_lines, values, comment)
        tuned = pamcert.parse_design(new_text, name=str(args.out))
        print(f"re-certifying {args.out} as pamcert check does (all scenarios)...",
              file=sys.stderr)
        check = pamcert.certify(tuned, jobs=args.workers or 1, qp_solver=args.qp_solver)
        if check.verdict == "certified":
            atomic_write_text(args.out, new_text, protected=(args.file,))
            print(f"{obj.name}: {obj.label}")
            sys.stdout.write(_side_by_side(result.base_row, cand, obj, keys,
                                           result.base_values))
            print(f"wrote {args.out}: CERTIFIED ({len(check.checks)} checks); "
                  f"{len(result.grid_rows)} grid + {len(result.search_rows)} search points "
                  f"in {result.elapsed_s:.0f} s")
            return 0
        bad = ", ".join(c.id for c in check.failing())
        print(f"candidate {values} does not pass the full check ({bad}); trying the next",
              file=sys.stderr)
    # fall back to the base design when it passes the full check: a tune never makes a
    # design worse, and says so instead of writing nothing
    print("no better candidate passes the full check; re-certifying the base design...",
          file=sys.stderr)
    base_check = pamcert.certify(design, jobs=args.workers or 1, qp_solver=args.qp_solver)
    if base_check.verdict == "certified":
        comment = [f"pamcert tune --objective {obj.name} over {', '.join(over)}: no "
                   f"candidate better than the base passes the full check",
                   f"(certificate with sampled.* and every scenario); this is the base design "
                   f"{Path(args.file).name}, unchanged."]
        new_text = tuned_text(text, design.source.key_lines, dict(result.base_values), comment)
        atomic_write_text(args.out, new_text, protected=(args.file,))
        print(f"no candidate better than the base passes the full check: wrote {args.out} = "
              f"the base design (CERTIFIED, {len(base_check.checks)} checks)")
        return 0
    print("no candidate passes the full check, nor does the base: nothing written")
    return 1
