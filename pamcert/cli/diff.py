"""``pamcert diff``: what a change did to every check (exit 1 on a regression).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pamcert.cli.common import (
    certify_all,
    check_scenario,
    debug_enabled,
    load_one,
    print_error,
    provenance,
    use_color,
)
from pamcert.cli.exitcodes import diff_exit_code, exit_code_of
from pamcert.cli.outputs import refuse_outputs
from pamcert.errors import UsageError

__all__ = ['diff_json', 'diff_pairs', 'run']


def diff_pairs(args: argparse.Namespace):
    """[(label, base Design | None, head Design | None, InputError | None)] per FILE."""
    from dataclasses import replace

    from pamcert import parse_design
    from pamcert.cli.errors import input_error

    if args.rev is None:
        if len(args.files) != 2:
            raise UsageError("diff needs BASE and HEAD (two files), or --rev REV FILE...")
        pairs = [(args.files[1], args.files[0], args.files[1])]
    else:
        from pamcert.cli.gitio import check_revision_name

        check_revision_name(args.rev)
        pairs = [(f, None, f) for f in args.files]
    out = []
    for label, base_path, head_path in pairs:
        head, err = load_one(head_path, args)
        if err is not None:
            out.append((label, None, None, err))
            continue
        try:
            if base_path is not None:
                base, err = load_one(base_path, args)
                if err is not None:
                    out.append((label, None, None, err))
                    continue
            else:
                from pamcert.cli.gitio import read_at_revision

                text = read_at_revision(head_path, args.rev)
                base = parse_design(text, name=f"{args.rev}:{head_path}")
                check_scenario(base, args.scenario)
        except Exception as exc:
            if debug_enabled(args):
                raise
            where = f"{args.rev}:{head_path}" if args.rev else str(base_path)
            out.append((label, None, None, input_error(where, exc)))
            continue
        if base.source.sha256 == head.source.sha256:
            base = replace(base, source=replace(head.source, path=base.source.path))
        out.append((label, base, head, None))
    return out

def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from dataclasses import replace

    from pamcert import compare
    from pamcert.cli.outputs import atomic_write_text
    from pamcert.render import InputError, render_diff_text

    if not args.max_margin_drop >= 0:
        raise UsageError(f"--max-margin-drop must be a number >= 0, got {args.max_margin_drop}")
    inputs = tuple(args.files)
    refuse_outputs([p for p in (args.json, args.junit) if p], inputs)
    fmt = args.format
    color = fmt == "text" and use_color(args.color, sys.stdout)
    pairs = diff_pairs(args)

    # Certify every distinct design once (identical files are certified once).
    designs, index = [], {}
    for _, base, head, _ in pairs:
        for d in (base, head):
            if d is not None and d.source.sha256 not in index:
                index[d.source.sha256] = len(designs)
                designs.append(d)
    computed: dict[int, object] = {}
    for j, result, error in certify_all(designs, args, provenance(argv)):
        computed[j] = result if error is None else error

    diffs, errors = [], []
    for _label, base, head, err in pairs:
        if err is None:
            rb = computed[index[base.source.sha256]]
            rh = computed[index[head.source.sha256]]
            err = next((r for r in (rb, rh) if isinstance(r, InputError)), None)
        if err is not None:
            errors.append(err)
            print_error(err)
            continue
        diffs.append(compare(replace(rb, design=base), replace(rh, design=head),
                                  max_margin_drop=args.max_margin_drop))

    payload = diff_json(diffs, errors) if fmt == "json" or args.json else None
    if fmt == "text":
        sys.stdout.write("\n".join(render_diff_text(d, color=color) for d in diffs))
        if len(diffs) + len(errors) > 1:
            n_reg = sum(bool(d.regressions) for d in diffs)
            print(f"\n{len(diffs) + len(errors)} designs compared: {n_reg} with a regression"
                  + (f", {len(errors)} with errors" if errors else ""))
    elif fmt == "json":
        sys.stdout.write(payload)
    else:
        from pamcert.render import error_annotation, render_diff_github

        for e in errors:
            print(error_annotation(e))
        sys.stdout.write("\n".join(render_diff_github(d) for d in diffs))
    sys.stdout.flush()
    if args.json:
        atomic_write_text(args.json, payload, protected=inputs)
    if args.junit:
        from pamcert.render import render_diff_junit

        atomic_write_text(args.junit, render_diff_junit(diffs, errors), protected=inputs)
    return exit_code_of(map(diff_exit_code, diffs), len(errors))

def diff_json(diffs: list, errors: list) -> str:
    import json

    from pamcert.result import RESULT_SCHEMA

    code = exit_code_of(map(diff_exit_code, diffs), len(errors))
    if len(diffs) == 1 and not errors:
        payload = {**diffs[0].to_dict(), "exit_code": code}
    else:
        payload = {"schema": RESULT_SCHEMA, "kind": "diff", "exit_code": code,
                   "diffs": [d.to_dict() for d in diffs],
                   "errors": [e.to_dict() for e in errors]}
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"
