"""Command-line interface. The only module that knows about files, terminals and exit codes.

Exit codes: 0 certified, 1 not certified or inconclusive, 2 bad input, unusable arguments
or internal error. With several design files the exit code is the worst over all of them
(2 > 1 > 0); it never depends on the output format. ``pamcert diff`` exits 1 on a regression
(:mod:`pamcert.compare`), 0 otherwise, 2 on bad input.

Nothing heavy (numpy, cvxpy) is imported at module level: ``pamcert --help`` stays fast.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence

from pamcert import __version__
from pamcert.errors import PamcertError, UsageError

EXIT_CERTIFIED, EXIT_NOT_CERTIFIED, EXIT_BAD_INPUT = 0, 1, 2

EPILOG = """\
examples:
  pamcert check examples/paper_table2.toml              certify one design
  pamcert check examples/*.toml --no-sim --quiet        certificate only, one line per design
  pamcert check gains.toml --json out.json              also write the JSON result
  pamcert check designs/*.toml --jobs 2 --junit junit.xml   CI: many designs, JUnit XML
  pamcert check gains.toml --format github              CI: GitHub annotations
  pamcert diff --rev origin/main gains.toml             what a change did to the margins
  pamcert diff old.toml new.toml                        compare two design files
  pamcert report examples/certified.toml                HTML review in reports/
  pamcert simulate examples/certified.toml --out runs/  closed-loop runs to CSV
  pamcert init gains.toml                               write a commented example design
  pamcert schema > pamcert.schema.json                  JSON Schema for editor validation

exit codes: 0 certified, 1 not certified or inconclusive, 2 bad input or internal error
            (several files: the worst of them); diff: 1 on a regression, 0 otherwise
"""

FORMATS = ("text", "json", "github")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # exit 2 with a one-line message, as argparse does
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=FORMATS, default="text",
                   help="console output: text (default), json (the JSON result on stdout) "
                        "or github (GitHub Actions ::error/::warning annotations)")
    p.add_argument("--json", metavar="PATH",
                   help="write the JSON result to PATH (several designs: one file with all)")
    p.add_argument("--junit", metavar="PATH",
                   help="write JUnit XML to PATH (one testsuite per design, one testcase "
                        "per check)")
    p.add_argument("--color", choices=("auto", "always", "never"), default="auto",
                   help="colour the console output (default: auto, only on a terminal)")


JOBS_HELP = ("worker processes: several designs are checked N at a time (default 1); a "
             "single design uses them for its Monte Carlo runs (default: all cores; results "
             "do not depend on N)")


def _add_run_options(p: argparse.ArgumentParser, *, no_sim: bool = True,
                     scenario_help: str = "simulate only this scenario",
                     jobs_help: str = JOBS_HELP) -> None:
    if no_sim:
        p.add_argument("--no-sim", action="store_true",
                       help="certificate only: skip the closed-loop simulation")
    p.add_argument("--scenario", metavar="NAME", help=scenario_help)
    p.add_argument("--jobs", type=int, default=None, metavar="N", help=jobs_help)
    p.add_argument("--qp-solver", choices=("clarabel", "daqp"), default="clarabel",
                   help="QP solver of the simulated MPC (default clarabel; daqp is a "
                        "warm-started active-set solver, several times faster here)")
    p.add_argument("--max-sim-steps", type=int, default=2_000_000, metavar="N",
                   help="budget of closed-loop steps per design (default 2,000,000, about "
                        "10 min); a design asking for more is not simulated (sim.budget is "
                        "inconclusive); 0: no budget")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (importing nothing heavy)."""
    parser = _Parser(
        prog="pamcert",
        description="Design verification and LMI certification of the RH-ESO + MPC "
                    "controller for a pneumatic-muscle manipulator (Xu et al. 2025).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"pamcert {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def command(name: str, **kw) -> argparse.ArgumentParser:
        return sub.add_parser(name, formatter_class=argparse.RawDescriptionHelpFormatter, **kw)

    check = command(
        "check", help="certify design files (exit 0 only when every design certifies)",
        description="Certify one or more design files: model, LMI, tightened sets, terminal "
                    "set, ultimate bound, and closed-loop simulation of the scenarios. A "
                    "file that does not load is reported and the others are still checked; "
                    "the exit code is the worst over all files (2 > 1 > 0) whatever the "
                    "--format.",
        epilog="examples:\n"
               "  pamcert check examples/paper_table2.toml --json out.json\n"
               "  pamcert check designs/*.toml -q --jobs 2\n"
               "  pamcert check designs/*.toml --format github --junit reports/junit.xml "
               "--report reports\n"
               "\nexit codes: 0 every design certified, 1 some design not certified or "
               "inconclusive, 2 bad input\n")
    check.add_argument("files", nargs="+", metavar="FILE", help="design file(s) (TOML)")
    _add_output_options(check)
    check.add_argument("--json-dir", metavar="DIR",
                       help="write one JSON result per design to DIR/<file stem>.json")
    check.add_argument("--json-trajectories", action="store_true",
                       help="include simulated trajectories in the JSON result")
    check.add_argument("--report", metavar="PATH",
                       help="also write the HTML design review: PATH ending in .html (one "
                            "design) or a folder for <design-name>.html (e.g. reports)")
    _add_run_options(check)
    check.add_argument("-q", "--quiet", action="store_true",
                       help="print one summary line per design")

    diff = command(
        "diff", help="compare two designs: changed parameters, checks before -> after "
                     "(exit 1 on a regression)",
        description="Compare BASE and HEAD: the parameters that changed (as written) and, "
                    "per check, status and margin before -> after. A regression is a check "
                    "that passed in BASE and no longer does, a passing margin that dropped "
                    "by more than --max-margin-drop (relative), or a new check that fails. "
                    "Exit 1 on a regression, 0 otherwise, 2 on bad input.",
        epilog="examples:\n"
               "  pamcert diff old.toml new.toml\n"
               "  pamcert diff --rev HEAD~1 gains.toml\n"
               "  pamcert diff --rev origin/main designs/*.toml --no-sim --junit diff.xml\n")
    diff.add_argument("files", nargs="+", metavar="FILE",
                      help="BASE HEAD, or with --rev one or more files compared with their "
                           "version at REV")
    diff.add_argument("--rev", metavar="REV",
                      help="compare each FILE with its version at git revision REV "
                           "(read with git show, no checkout)")
    diff.add_argument("--max-margin-drop", type=float, default=0.5, metavar="FRACTION",
                      help="largest tolerated relative drop (m0 - m1)/|m0| of a passing "
                           "margin (default 0.5)")
    _add_output_options(diff)
    _add_run_options(diff)

    report = command(
        "report", help="certify designs and write their HTML design reviews",
        description="Certify designs and write a self-contained HTML report for each "
                    "(verdict, checks, poles, sets, bound, simulation, the design file). "
                    "Exit code as for check.",
        epilog="examples:\n  pamcert report examples/certified.toml\n"
               "  pamcert report examples/*.toml          (regenerates reports/)\n"
               "  pamcert report gains.toml -o review.html --no-sim\n")
    report.add_argument("files", nargs="+", metavar="FILE")
    report.add_argument("-o", "--out", metavar="PATH",
                        help="the HTML file (one design) or a folder for "
                             "<design-name>.html (default: reports)")
    _add_run_options(report)

    sim = command(
        "simulate", help="simulate the scenarios of a design and write CSV trajectories",
        epilog="example:\n  pamcert simulate examples/certified.toml --out runs/\n")
    sim.add_argument("file", metavar="FILE")
    sim.add_argument("--out", metavar="DIR", help="write one CSV per scenario and controller")
    _add_run_options(sim, no_sim=False, scenario_help="only this scenario",
                     jobs_help="Monte Carlo worker processes (default: all cores)")
    sim.set_defaults(no_sim=False)

    init = command("init", help="write a commented example design file",
                   epilog="example:\n  pamcert init gains.toml\n")
    init.add_argument("path", metavar="PATH")
    init.add_argument("--force", action="store_true", help="overwrite an existing file")

    command("schema", help="print the JSON Schema of the design file")
    for p in sub.choices.values():  # after the command, too; SUPPRESS keeps the global one
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks on errors")
    return parser


class TerminalProgress:
    """A one-line progress display on stderr, only when stderr is a terminal."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = 0.0
        self._shown = False

    def __call__(self, stage: str, done: int, total: int | None, label: str) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and (total is None or done < total):
            return
        self._last = now
        if total:
            width = 24
            filled = int(width * done / total)
            bar = "#" * filled + "-" * (width - filled)
            text = f"{stage}: [{bar}] {done}/{total} {label}"
        else:
            text = f"{stage}: iteration {done} {label}"
        self.stream.write("\r\x1b[2K" + text[:120])
        self.stream.flush()
        self._shown = True

    def clear(self) -> None:
        if self._shown:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()
            self._shown = False


def _use_color(choice: str, stream) -> bool:
    if choice == "always":
        return True
    if choice == "never" or os.environ.get("NO_COLOR"):
        return False
    return hasattr(stream, "isatty") and stream.isatty()


def _provenance(argv: Sequence[str]) -> dict:
    import platform
    import shlex
    from datetime import UTC, datetime
    from importlib import metadata

    versions = {}
    for dist in ("numpy", "scipy", "cvxpy", "clarabel", "control", "pydantic", "pint"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return {
        "pamcert": __version__,
        "python": platform.python_version(),
        "dependencies": versions,
        "command": shlex.join(["pamcert", *argv]),
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _print_error(error) -> None:
    """The ``error:`` line(s) of a file that gave no result, on stderr."""
    hint = " (run with --debug for the traceback)" if error.kind == "internal" else ""
    print(f"error: {error.text()}{hint}", file=sys.stderr)


def _print_warnings(designs: list) -> None:
    for d in designs:
        for w in d.warnings:
            print(f"warning: {d.source.path}: {w}", file=sys.stderr)


def _debug(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "debug", False))


def _exit_code(items: list, errors: list) -> int:
    """The worst exit code (2 > 1 > 0) over results or diffs and the files that gave none."""
    return max([x.exit_code for x in items] + [EXIT_BAD_INPUT] * len(errors),
               default=EXIT_BAD_INPUT)


def _load(path: str, args: argparse.Namespace):
    """(Design, None) or (None, InputError); with --debug the exception propagates."""
    from pamcert.design.loader import load_design
    from pamcert.render.common import input_error

    try:
        design = load_design(path)
        _check_scenario(design, args.scenario)
        return design, None
    except Exception as exc:
        if _debug(args):
            raise
        return None, input_error(path, exc)


def _load_all(args: argparse.Namespace) -> tuple[list, list[int], list]:
    """Load every FILE (fast); a file that does not load is an error line, the others go on.

    Returns the designs that loaded, the position of each among the FILEs, and per FILE its
    InputError or None.
    """
    loaded = [_load(f, args) for f in args.files]
    outcome = [e for _, e in loaded]
    for e in outcome:
        if e is not None:
            _print_error(e)
    slots = [i for i, (d, _) in enumerate(loaded) if d is not None]
    return [loaded[i][0] for i in slots], slots, outcome


def _check_scenario(design, scenario: str | None) -> None:
    """Refuse a --scenario the design does not have (the caller names the file)."""
    names = [s.name for s in design.scenarios]
    if scenario is not None and scenario not in names:
        raise UsageError(f"no scenario named {scenario!r} "
                         f"(scenarios: {', '.join(names) or 'none'})")


def _monte_carlo_jobs(args: argparse.Namespace) -> int:
    """Monte Carlo workers of one design: --jobs, or every core when not given."""
    return args.jobs if args.jobs is not None else (os.cpu_count() or 1)


def _certify_options(args: argparse.Namespace) -> dict:
    """Keyword arguments of :func:`pamcert.pipeline.certify` from the run options."""
    budget = args.max_sim_steps
    if budget is not None and budget < 0:
        raise UsageError("--max-sim-steps must be >= 0 (0: no budget)")
    return {"simulate": not args.no_sim, "scenario": args.scenario,
            "qp_solver": args.qp_solver, "max_sim_steps": budget or None}


def _certify_worker(design, options: dict):
    """Certify in a worker process: ("ok", result) or ("error", InputError, traceback)."""
    import traceback

    from pamcert.pipeline import certify
    from pamcert.render.common import input_error

    try:
        return ("ok", certify(design, jobs=1, **options))
    except Exception as exc:  # reported per design; the others still run
        return ("error", input_error(design.source.path, exc), traceback.format_exc())


def _pool_context():
    """forkserver (workers fork from a clean, single-threaded server that has pamcert and
    cvxpy imported) where available, else spawn."""
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["pamcert.pipeline", "pamcert.certificate.lmi", "cvxpy"])
        return ctx
    return multiprocessing.get_context("spawn")


def _certify_all(designs: list, args: argparse.Namespace, provenance: dict):
    """Yield (index, result or None, InputError or None) in input order.

    One design (or --jobs 1): in this process, with a progress line, and --jobs goes to the
    Monte Carlo runs. Several designs with --jobs N > 1: N worker processes, one design each.
    """
    from dataclasses import replace

    from pamcert.pipeline import certify
    from pamcert.render.common import input_error

    options = _certify_options(args)
    todo = [(i, d) for i, d in enumerate(designs)]
    if args.jobs is not None and args.jobs > 1 and len(todo) > 1:
        from concurrent.futures import ProcessPoolExecutor

        progress = TerminalProgress()
        workers = min(args.jobs, len(todo))
        try:
            with ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context()) as pool:
                futures = [pool.submit(_certify_worker, d, options) for _, d in todo]
                for n, ((i, d), fut) in enumerate(zip(todo, futures, strict=True)):
                    try:
                        out = fut.result()
                    except Exception as exc:  # e.g. a result that does not pickle
                        if _debug(args):
                            raise
                        out = ("error", input_error(d.source.path, exc), "")
                    progress("designs", n + 1, len(todo), d.source.path)
                    if out[0] == "ok":
                        yield i, replace(out[1], provenance=provenance), None
                    else:
                        if _debug(args) and out[2]:
                            progress.clear()
                            sys.stderr.write(out[2])
                        yield i, None, out[1]
        finally:
            progress.clear()
        return
    for i, d in todo:
        progress = TerminalProgress()
        try:
            result = certify(d, jobs=_monte_carlo_jobs(args), progress=progress, **options)
        except Exception as exc:
            if _debug(args):
                raise
            yield i, None, input_error(d.source.path, exc)
            continue
        finally:
            progress.clear()
        yield i, replace(result, provenance=provenance), None


def _refuse_outputs(outputs: list[str], inputs: Sequence[str]) -> None:
    """Exit 2 before any work when an output path is an input file or used twice."""
    from pamcert.cli.outputs import same_file

    for i, out in enumerate(outputs):
        if any(same_file(out, src) for src in inputs):
            raise UsageError(f"refusing to write {out}: it is an input file")
        if any(same_file(out, other) for other in outputs[:i]):
            raise UsageError(f"{out} is given as two outputs")


def _json_dir_names(paths: list[str]) -> list[str]:
    """File names in --json-dir: the design file's stem, or its path when stems collide."""
    from collections import Counter
    from pathlib import Path

    stems = [Path(p).stem for p in paths]
    counts = Counter(stems)
    names = []
    for p, stem in zip(paths, stems, strict=True):
        if counts[stem] == 1:
            names.append(f"{stem}.json")
        else:
            rel = os.path.splitext(os.path.normpath(p))[0].lstrip(os.sep)
            names.append(rel.replace(os.sep, "__").replace("..", "_") + ".json")
    return names


def _report_paths(target: str, names: list[str], option: str = "--report") -> list[str]:
    """HTML report paths: TARGET itself (.html, one design) or TARGET/<design-name>.html."""
    import re
    from pathlib import Path

    if target.lower().endswith((".html", ".htm")):
        if len(names) > 1:
            raise UsageError(f"{option} {target}: several designs need a folder, "
                             f"e.g. {option} reports")
        return [target]
    if Path(target).exists() and not Path(target).is_dir():
        raise UsageError(f"{option} {target}: is a file; give a folder or a path ending "
                         f"in .html")
    safe = [re.sub(r"[^A-Za-z0-9._-]+", "-", n).strip("-.") or "design" for n in names]
    out, seen = [], set()
    for n in safe:
        name, k = n, 2
        while name in seen:
            name, k = f"{n}-{k}", k + 1
        seen.add(name)
        out.append(str(Path(target) / f"{name}.html"))
    return out


def _design_text(design) -> str | None:
    """The design file's text for its report; None when the file is gone or no longer holds
    the bytes that were certified (their sha256), so that the page never shows other text."""
    import hashlib
    from pathlib import Path

    try:
        raw = Path(design.source.path).read_bytes()
    except OSError:
        return None
    if hashlib.sha256(raw).hexdigest() != design.source.sha256:
        print(f"warning: {design.source.path} changed while it was checked; its text is left "
              f"out of the report", file=sys.stderr)
        return None
    return raw.decode("utf-8", errors="replace").replace("\r\n", "\n")


def _write_report(result, path: str, inputs: Sequence[str]) -> None:
    """The HTML design review of one result (:func:`pamcert.render.html.context.render_html`), written
    atomically, never over an input."""
    from pamcert.cli.gitio import design_commit
    from pamcert.cli.outputs import atomic_write_text
    from pamcert.render.html.context import render_html

    html = render_html(result, design_text=_design_text(result.design),
                       git_commit=design_commit(result.design.source.path))
    atomic_write_text(path, html, protected=tuple(inputs))


def _cmd_check(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from pathlib import Path

    from pamcert.cli.outputs import atomic_write_text
    from pamcert.render.common import InputError
    from pamcert.render.json_output import render_error_json, render_json

    if args.json_dir and Path(args.json_dir).exists() and not Path(args.json_dir).is_dir():
        raise UsageError(f"--json-dir {args.json_dir}: exists and is not a folder")
    fmt = args.format
    color = fmt == "text" and _use_color(args.color, sys.stdout)
    inputs = tuple(args.files)
    json_dir_paths = ([str(Path(args.json_dir) / n) for n in _json_dir_names(args.files)]
                      if args.json_dir else [])

    # Load every file first (fast): a bad file is an error line, the others are still checked.
    designs, slots, outcome = _load_all(args)  # outcome: per file, InputError or the result
    report_paths = _report_paths(args.report, [d.name for d in designs]) if args.report else []
    _refuse_outputs([p for p in (args.json, args.junit) if p] + json_dir_paths + report_paths,
                    inputs)
    if fmt == "json" or (fmt == "text" and args.quiet):  # else shown with each result
        _print_warnings(designs)

    reports = []  # (result, its report path)
    for j, result, error in _certify_all(designs, args, _provenance(argv)):
        if error is not None:
            outcome[slots[j]] = error
            _print_error(error)
            continue
        outcome[slots[j]] = result
        if report_paths:
            reports.append((result, report_paths[j]))
        if fmt == "text" and not args.quiet:
            from pamcert.render.console import render_text

            sys.stdout.write(render_text(result, color=color))
            sys.stdout.flush()

    results = [o for o in outcome if not isinstance(o, InputError)]
    errors = [o for o in outcome if isinstance(o, InputError)]
    payload = (render_json(results, errors, include_trajectories=args.json_trajectories)
               if fmt == "json" or args.json else None)
    if fmt == "text":
        _print_summary(outcome, quiet=args.quiet, color=color)
    elif fmt == "json":
        sys.stdout.write(payload)
    else:
        from pamcert.render.github import render_github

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
        from pamcert.render.junit import render_junit

        atomic_write_text(args.junit, render_junit(results, errors), protected=inputs)
    for result, path in reports:
        _write_report(result, path, inputs)
    return _exit_code(results, errors)


def _print_summary(outcome: list, *, quiet: bool, color: bool) -> None:
    """Summary lines (one per file, in order) and the total, when there is more than one
    file or --quiet."""
    from pamcert.render.common import InputError, total_line
    from pamcert.render.console import paint, summary_line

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


def _diff_pairs(args: argparse.Namespace):
    """[(label, base Design | None, head Design | None, InputError | None)] per FILE."""
    from dataclasses import replace

    from pamcert.design.loader import parse_design_text
    from pamcert.render.common import input_error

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
        head, err = _load(head_path, args)
        if err is not None:
            out.append((label, None, None, err))
            continue
        try:
            if base_path is not None:
                base, err = _load(base_path, args)
                if err is not None:
                    out.append((label, None, None, err))
                    continue
            else:
                from pamcert.cli.gitio import read_at_revision

                text = read_at_revision(head_path, args.rev)
                base = parse_design_text(text, path=f"{args.rev}:{head_path}")
                _check_scenario(base, args.scenario)
        except Exception as exc:
            if _debug(args):
                raise
            where = f"{args.rev}:{head_path}" if args.rev else str(base_path)
            out.append((label, None, None, input_error(where, exc)))
            continue
        if base.source.sha256 == head.source.sha256:
            base = replace(base, source=replace(head.source, path=base.source.path))
        out.append((label, base, head, None))
    return out


def _cmd_diff(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from dataclasses import replace

    from pamcert.cli.outputs import atomic_write_text
    from pamcert.compare import diff_results, render_diff_text
    from pamcert.render.common import InputError

    if not args.max_margin_drop >= 0:
        raise UsageError(f"--max-margin-drop must be a number >= 0, got {args.max_margin_drop}")
    inputs = tuple(args.files)
    _refuse_outputs([p for p in (args.json, args.junit) if p], inputs)
    fmt = args.format
    color = fmt == "text" and _use_color(args.color, sys.stdout)
    pairs = _diff_pairs(args)

    # Certify every distinct design once (identical files are certified once).
    designs, index = [], {}
    for _, base, head, _ in pairs:
        for d in (base, head):
            if d is not None and d.source.sha256 not in index:
                index[d.source.sha256] = len(designs)
                designs.append(d)
    computed: dict[int, object] = {}
    for j, result, error in _certify_all(designs, args, _provenance(argv)):
        computed[j] = result if error is None else error

    diffs, errors = [], []
    for _label, base, head, err in pairs:
        if err is None:
            rb = computed[index[base.source.sha256]]
            rh = computed[index[head.source.sha256]]
            err = next((r for r in (rb, rh) if isinstance(r, InputError)), None)
        if err is not None:
            errors.append(err)
            _print_error(err)
            continue
        diffs.append(diff_results(replace(rb, design=base), replace(rh, design=head),
                                  max_margin_drop=args.max_margin_drop))

    payload = _diff_json(diffs, errors) if fmt == "json" or args.json else None
    if fmt == "text":
        sys.stdout.write("\n".join(render_diff_text(d, color=color) for d in diffs))
        if len(diffs) + len(errors) > 1:
            n_reg = sum(bool(d.regressions) for d in diffs)
            print(f"\n{len(diffs) + len(errors)} designs compared: {n_reg} with a regression"
                  + (f", {len(errors)} with errors" if errors else ""))
    elif fmt == "json":
        sys.stdout.write(payload)
    else:
        from pamcert.render.github import error_annotation, render_diff_github

        for e in errors:
            print(error_annotation(e))
        sys.stdout.write("\n".join(render_diff_github(d) for d in diffs))
    sys.stdout.flush()
    if args.json:
        atomic_write_text(args.json, payload, protected=inputs)
    if args.junit:
        from pamcert.render.junit import render_diff_junit

        atomic_write_text(args.junit, render_diff_junit(diffs, errors), protected=inputs)
    return _exit_code(diffs, errors)


def _diff_json(diffs: list, errors: list) -> str:
    import json

    if len(diffs) == 1 and not errors:
        payload = diffs[0].to_dict()
    else:
        payload = {"schema": 1, "kind": "diff", "exit_code": _exit_code(diffs, errors),
                   "diffs": [d.to_dict() for d in diffs],
                   "errors": [e.to_dict() for e in errors]}
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"


def _cmd_report(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """``pamcert report FILE... [-o PATH]``: certify, then write the HTML reviews."""
    from pamcert.render.console import summary_line

    designs, _, outcome = _load_all(args)
    paths = _report_paths(args.out or "reports", [d.name for d in designs], option="--out")
    _refuse_outputs(paths, args.files)
    _print_warnings(designs)
    color = _use_color("auto", sys.stdout)
    results, errors = [], [e for e in outcome if e is not None]
    for j, result, error in _certify_all(designs, args, _provenance(argv)):
        if error is not None:
            _print_error(error)
            errors.append(error)
            continue
        _write_report(result, paths[j], args.files)
        print(summary_line(result, color=color))
        print(f"wrote {paths[j]}")
        results.append(result)
    return _exit_code(results, errors)


def _cmd_simulate(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from pathlib import Path

    from pamcert.cli.outputs import atomic_write_text
    from pamcert.render.csv_output import trajectory_csv
    from pamcert.render.simtext import render_metrics

    design, error = _load(args.file, args)
    if design is not None and not design.scenarios:
        raise UsageError(f"{args.file}: the design has no [[scenario]] tables to simulate")
    if design is not None:
        ((_, result, error),) = _certify_all([design], args, _provenance(argv))
    if error is not None:
        _print_error(error)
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
    return result.exit_code


def _cmd_init(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from pathlib import Path

    from pamcert.cli.outputs import atomic_write_text
    from pamcert.design.loader import EXAMPLE_DESIGN

    path = Path(args.path)
    if path.exists() and not args.force:
        raise UsageError(f"{path} exists; use --force to overwrite it")
    atomic_write_text(path, EXAMPLE_DESIGN)
    print(f"wrote {path}; check it with: pamcert check {path}")
    return 0


def _cmd_schema(args: argparse.Namespace, argv: Sequence[str]) -> int:
    import json

    from pamcert.design.loader import design_json_schema

    print(json.dumps(design_json_schema(), indent=2))
    return 0


COMMANDS = {"check": _cmd_check, "diff": _cmd_diff, "report": _cmd_report,
            "simulate": _cmd_simulate, "init": _cmd_init, "schema": _cmd_schema}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        if getattr(args, "jobs", None) is not None and args.jobs < 1:
            raise UsageError("--jobs must be at least 1")
        return COMMANDS[args.command](args, argv)
    except PamcertError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_BAD_INPUT
    except Exception as exc:  # internal error: a message, no traceback unless --debug
        if args.debug:
            raise
        print(f"internal error: {type(exc).__name__}: {exc} (run with --debug for the "
              f"traceback)", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
