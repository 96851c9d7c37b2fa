"""``pamcert simulate FILE``: closed-loop runs, a metrics table, one CSV per run.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pamcert.cli.common import certify_all, load_one, print_error, provenance
from pamcert.cli.exitcodes import EXIT_BAD_INPUT, EXIT_NOT_CERTIFIED, result_exit_code
from pamcert.errors import UsageError

__all__ = ['run']


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from pathlib import Path

    from pamcert.cli.outputs import atomic_write_text
    from pamcert.render import render_metrics, trajectory_csv

    design, error = load_one(args.file, args)
    if design is not None and not design.scenarios:
        raise UsageError(f"{args.file}: the design has no [[scenario]] tables to simulate")
    if design is not None:
        ((_, result, error),) = certify_all([design], args, provenance(argv))
    if error is not None:
        print_error(error)
        return EXIT_BAD_INPUT
    if result.simulation is None:
        failing = ", ".join(c.id for c in result.failing()) or "no scenario ran"
        print(f"error: {args.file}: cannot simulate ({failing})", file=sys.stderr)
        return EXIT_NOT_CERTIFIED
    sys.stdout.write(render_metrics(result))
    if args.out:
        out = Path(args.out)
        for run in result.simulation.runs:
            name = f"{run.scenario}__{run.controller}.csv".replace("/", "_")
            atomic_write_text(out / name, trajectory_csv(run), protected=(args.file,))
        print(f"wrote {len(result.simulation.runs)} CSV files to {out}")
    return result_exit_code(result)
