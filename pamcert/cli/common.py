"""What every command shares: loading files, certifying them (in worker processes when
asked), provenance, and the error and warning lines on stderr.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from pamcert._version import __version__
from pamcert.cli.progress import TerminalProgress
from pamcert.errors import UsageError
from pamcert.progress import ProgressEvent

__all__ = [
    "certify_all",
    "certify_options",
    "certify_worker",
    "check_scenario",
    "debug_enabled",
    "design_text",
    "load_all",
    "load_one",
    "monte_carlo_jobs",
    "pool_context",
    "print_error",
    "print_warnings",
    "provenance",
    "reproducible",
    "timestamp",
    "use_color",
    "write_report",
]


def text_width(stream) -> int:
    """Columns of the console report: the terminal's width, 100 when not a terminal."""
    import shutil

    if hasattr(stream, "isatty") and stream.isatty():
        return max(shutil.get_terminal_size((100, 24)).columns, 60)
    return 100


def use_color(choice: str, stream) -> bool:
    if choice == "always":
        return True
    if choice == "never" or os.environ.get("NO_COLOR"):
        return False
    return hasattr(stream, "isatty") and stream.isatty()

def timestamp() -> str:
    """Now, in UTC to the second, or the time of ``SOURCE_DATE_EPOCH`` when it is set.

    ``SOURCE_DATE_EPOCH`` (seconds since 1970, the reproducible-builds convention) makes two
    runs on the same inputs write the same bytes. A value that is not a whole number of
    seconds is bad input.
    """
    from datetime import UTC, datetime

    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is None:
        return datetime.now(UTC).isoformat(timespec="seconds")
    try:
        return datetime.fromtimestamp(int(epoch), UTC).isoformat(timespec="seconds")
    except (ValueError, OverflowError, OSError):
        raise UsageError(f"SOURCE_DATE_EPOCH={epoch!r}: expected a whole number of seconds "
                         f"since 1970-01-01 UTC") from None


def reproducible() -> bool:
    """Whether ``SOURCE_DATE_EPOCH`` asks for reproducible outputs (no wall-clock times)."""
    return "SOURCE_DATE_EPOCH" in os.environ


def provenance(argv: Sequence[str]) -> dict:
    import platform
    import shlex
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
        "timestamp": timestamp(),
    }

def print_error(error) -> None:
    """The ``error:`` line(s) of a file that gave no result, on stderr."""
    hint = " (run with --debug for the traceback)" if error.kind == "internal" else ""
    print(f"error: {error.text()}{hint}", file=sys.stderr)

def print_warnings(designs: list) -> None:
    for d in designs:
        for w in d.warnings:
            print(f"warning: {d.source.path}: {w}", file=sys.stderr)

def debug_enabled(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "debug", False))

def load_one(path: str, args: argparse.Namespace):
    """(Design, None) or (None, InputError); with --debug the exception propagates."""
    from pamcert import load_design
    from pamcert.cli.errors import input_error

    try:
        design = load_design(path)
        check_scenario(design, args.scenario)
        return design, None
    except Exception as exc:
        if debug_enabled(args):
            raise
        return None, input_error(path, exc)

def load_all(args: argparse.Namespace) -> tuple[list, list[int], list]:
    """Load every FILE (fast); a file that does not load is an error line, the others go on.

    Returns the designs that loaded, the position of each among the FILEs, and per FILE its
    InputError or None.
    """
    loaded = [load_one(f, args) for f in args.files]
    outcome = [e for _, e in loaded]
    for e in outcome:
        if e is not None:
            print_error(e)
    slots = [i for i, (d, _) in enumerate(loaded) if d is not None]
    return [loaded[i][0] for i in slots], slots, outcome

def check_scenario(design, scenario: str | None) -> None:
    """Refuse a --scenario the design does not have (the caller names the file)."""
    names = [s.name for s in design.scenarios]
    if scenario is not None and scenario not in names:
        raise UsageError(f"no scenario named {scenario!r} "
                         f"(scenarios: {', '.join(names) or 'none'})")

def monte_carlo_jobs(args: argparse.Namespace) -> int:
    """Monte Carlo workers of one design: --jobs, or every core when not given."""
    return args.jobs if args.jobs is not None else (os.cpu_count() or 1)

def certify_options(args: argparse.Namespace) -> dict:
    """Keyword arguments of :func:`pamcert.pipeline.certify` from the run options."""
    budget = args.max_sim_steps
    if budget is not None and budget < 0:
        raise UsageError("--max-sim-steps must be >= 0 (0: no budget)")
    seconds = getattr(args, "max_sim_seconds", None)
    if seconds is not None and not seconds >= 0:
        raise UsageError("--max-sim-seconds must be >= 0 (0: no budget)")
    return {"simulate": not getattr(args, "no_sim", False), "scenario": args.scenario,
            "qp_solver": args.qp_solver, "max_sim_steps": budget or None,
            "max_sim_seconds": seconds or None}

def certify_worker(design, options: dict):
    """Certify in a worker process: ("ok", result) or ("error", InputError, traceback)."""
    import traceback

    from pamcert import certify
    from pamcert.cli.errors import input_error

    try:
        return ("ok", certify(design, jobs=1, **options))
    except Exception as exc:  # reported per design; the others still run
        return ("error", input_error(design.source.path, exc), traceback.format_exc())

def pool_context():
    """forkserver (workers fork from a clean, single-threaded server that has pamcert and
    cvxpy imported) where available, else spawn."""
    import multiprocessing

    methods = multiprocessing.get_all_start_methods()
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["pamcert.pipeline", "pamcert.certificate.lmi", "cvxpy"])
        return ctx
    return multiprocessing.get_context("spawn")

def certify_all(designs: list, args: argparse.Namespace, provenance: dict):
    """Yield (index, result or None, InputError or None) in input order.

    One design (or --jobs 1): in this process, with a progress line, and --jobs goes to the
    Monte Carlo runs. Several designs with --jobs N > 1: N worker processes, one design each.
    """
    from dataclasses import replace

    from pamcert import certify
    from pamcert.cli.errors import input_error

    options = certify_options(args)
    todo = [(i, d) for i, d in enumerate(designs)]
    if args.jobs is not None and args.jobs > 1 and len(todo) > 1:
        from concurrent.futures import ProcessPoolExecutor

        progress = TerminalProgress()
        workers = min(args.jobs, len(todo))
        try:
            with ProcessPoolExecutor(max_workers=workers, mp_context=pool_context()) as pool:
                futures = [pool.submit(certify_worker, d, options) for _, d in todo]
                for n, ((i, d), fut) in enumerate(zip(todo, futures, strict=True)):
                    try:
                        out = fut.result()
                    except Exception as exc:  # e.g. a result that does not pickle
                        if debug_enabled(args):
                            raise
                        out = ("error", input_error(d.source.path, exc), "")
                    progress(ProgressEvent("designs", n + 1, len(todo), d.source.path))
                    if out[0] == "ok":
                        yield i, replace(out[1], provenance=provenance), None
                    else:
                        if debug_enabled(args) and out[2]:
                            progress.clear()
                            sys.stderr.write(out[2])
                        yield i, None, out[1]
        finally:
            progress.clear()
        return
    for i, d in todo:
        progress = TerminalProgress()
        try:
            result = certify(d, jobs=monte_carlo_jobs(args), progress=progress, **options)
        except Exception as exc:
            if debug_enabled(args):
                raise
            yield i, None, input_error(d.source.path, exc)
            continue
        finally:
            progress.clear()
        yield i, replace(result, provenance=provenance), None

def design_text(design) -> str | None:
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

def write_report(result, path: str, inputs: Sequence[str], *,
                 falsification: dict | None = None) -> None:
    """The HTML design review of one result (:func:`pamcert.render_html`), written atomically,
    never over an input.

    With ``SOURCE_DATE_EPOCH`` set the report is reproducible: the same design and software
    give the same bytes (its time stamp is that epoch; wall-clock measurements and the state of
    the git work tree, which are not inputs, are left out). ``falsification``: the section
    of ``--falsify N`` (:func:`pamcert.cli.falsify.falsification_section`).
    """
    from pamcert import render_html
    from pamcert.cli.gitio import design_commit
    from pamcert.cli.outputs import atomic_write_text

    if reproducible():
        result, commit = result.without_wall_clock(), None
    else:
        commit = design_commit(result.design.source.path)
    extra = {} if falsification is None else {"falsification": falsification}
    html = render_html(result, design_text=design_text(result.design), git_commit=commit,
                       **extra)
    atomic_write_text(path, html, protected=tuple(inputs))
