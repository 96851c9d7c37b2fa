"""``pamcert check FILE...``: certify designs; console, JSON, JUnit, GitHub and HTML outputs.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pamcert.cli.common import (
    certify_all,
    load_all,
    print_error,
    print_warnings,
    provenance,
    text_width,
    use_color,
    write_report,
)
from pamcert.cli.exitcodes import exit_code_of, result_exit_code
from pamcert.cli.outputs import json_dir_names, refuse_outputs, report_paths
from pamcert.errors import UsageError

__all__ = ['print_summary', 'run']


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from pathlib import Path

    from pamcert.cli.outputs import atomic_write_text
    from pamcert.render import InputError, render_error_json, render_json

    if args.json_dir and Path(args.json_dir).exists() and not Path(args.json_dir).is_dir():
        raise UsageError(f"--json-dir {args.json_dir}: exists and is not a folder")
    fmt = args.format
    color = fmt == "text" and use_color(args.color, sys.stdout)
    inputs = tuple(args.files)
    json_dir_paths = ([str(Path(args.json_dir) / n) for n in json_dir_names(args.files)]
                      if args.json_dir else [])

    # Load every file first (fast): a bad file is an error line, the others are still checked.
    designs, slots, outcome = load_all(args)  # outcome: per file, InputError or the result
    html_paths = (report_paths(args.report, [d.name for d in designs],
                               files=[d.source.path for d in designs]) if args.report else [])
    refuse_outputs([p for p in (args.json, args.junit) if p] + json_dir_paths + html_paths,
                    inputs)
    if fmt == "json" or (fmt == "text" and args.quiet):  # else shown with each result
        print_warnings(designs)

    reports = []  # (result, its report path)
    for j, result, error in certify_all(designs, args, provenance(argv)):
        if error is not None:
            outcome[slots[j]] = error
            print_error(error)
            continue
        section = None
        if getattr(args, "falsify", None):
            from pamcert.cli.falsify import run_falsification

            result, section = run_falsification(result, args.falsify, jobs=args.jobs, out=Path(
                args.falsify_out or Path("falsify") / result.design.name))
        outcome[slots[j]] = result
        if html_paths:
            reports.append((result, html_paths[j], section))
        if fmt == "text" and not args.quiet:
            from pamcert.render import render_text

            sys.stdout.write(render_text(result, color=color, width=text_width(sys.stdout),
                                         verbose=getattr(args, "verbose", False)))
            sys.stdout.flush()

    results = [o for o in outcome if not isinstance(o, InputError)]
    errors = [o for o in outcome if isinstance(o, InputError)]
    code = exit_code_of(map(result_exit_code, results), len(errors))
    payload = (render_json(results, errors, include_trajectories=args.json_trajectories,
                           exit_code=code)
               if fmt == "json" or args.json else None)
    if fmt == "text":
        print_summary(outcome, quiet=args.quiet, color=color)
    elif fmt == "json":
        sys.stdout.write(payload)
    else:
        from pamcert.render import render_github

        sys.stdout.write(render_github(results, errors))
    sys.stdout.flush()

    # Outputs, each written atomically (temporary file + rename), never over an input.
    if args.json:
        atomic_write_text(args.json, payload, protected=inputs)
    for o, path in zip(outcome, json_dir_paths, strict=False):  # empty without --json-dir
        text = render_error_json(o) if isinstance(o, InputError) else render_json(
            [o], include_trajectories=args.json_trajectories)
        atomic_write_text(path, text, protected=inputs)
    if args.junit:
        from pamcert.render import render_junit

        atomic_write_text(args.junit, render_junit(results, errors), protected=inputs)
    for result, path, section in reports:
        write_report(result, path, inputs, falsification=section)
    return code

def print_summary(outcome: list, *, quiet: bool, color: bool) -> None:
    """Summary lines (one per file, in order) and the total, when there is more than one
    file or --quiet."""
    from pamcert.render import InputError, paint, summary_line, total_line

    if len(outcome) <= 1 and not quiet:
        return
    if not quiet:
        print()
    for o in outcome:
        if isinstance(o, InputError):
            print(f"{paint(o.label, '1;31', color)}  {o.one_line()}")
        else:
            print(summary_line(o, color=color))
    if len(outcome) > 1:
        results = [o for o in outcome if not isinstance(o, InputError)]
        print(total_line(results, [o for o in outcome if isinstance(o, InputError)]))
