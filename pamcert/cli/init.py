"""``pamcert init PATH`` and ``pamcert schema``: a design to start from, and the schema for editors.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from pamcert.errors import UsageError

__all__ = ['run_init', 'run_schema']


def run_init(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from pathlib import Path

    from pamcert import example_design_text
    from pamcert.cli.outputs import atomic_write_text

    path = Path(args.path)
    if path.exists() and not args.force:
        raise UsageError(f"{path} exists; use --force to overwrite it")
    atomic_write_text(path, example_design_text())
    print(f"wrote {path}; check it with: pamcert check {path}")
    return 0

def run_schema(args: argparse.Namespace, argv: Sequence[str]) -> int:
    import json

    from pamcert import design_json_schema

    print(json.dumps(design_json_schema(), indent=2))
    return 0
