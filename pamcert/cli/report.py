"""``pamcert report FILE...``: certify, then write the HTML design reviews.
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
    use_color,
    write_report,
)
from pamcert.cli.exitcodes import exit_code_of, result_exit_code
from pamcert.cli.outputs import refuse_outputs, report_paths

__all__ = ['run']


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """``pamcert report FILE... [-o PATH] [--falsify N]``: certify (and falsify), then write
    the HTML reviews."""
    from pamcert.render import summary_line

    designs, _, outcome = load_all(args)
    paths = report_paths(args.out or "reports", [d.name for d in designs], option="--out",
                         files=[d.source.path for d in designs])
    refuse_outputs(paths, args.files)
    print_warnings(designs)
    color = use_color("auto", sys.stdout)
    results, errors = [], [e for e in outcome if e is not None]
    for j, result, error in certify_all(designs, args, provenance(argv)):
        if error is not None:
            print_error(error)
            errors.append(error)
            continue
        section = None
        if args.falsify:
            from pathlib import Path

            from pamcert.cli.falsify import run_falsification

            result, section = run_falsification(
                result, args.falsify, jobs=args.jobs, command="pamcert report --falsify",
                out=Path(args.falsify_out or Path("falsify") / result.design.name))
        write_report(result, paths[j], args.files, falsification=section)
        print(summary_line(result, color=color))
        print(f"{designs[j].source.path} -> {paths[j]}")
        results.append(result)
    return exit_code_of(map(result_exit_code, results), len(errors))
