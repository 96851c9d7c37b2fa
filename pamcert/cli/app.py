"""The command line's parser and dispatch: ``pamcert COMMAND ...``.

Nothing heavy (numpy, cvxpy) is imported at module level, so ``pamcert --help`` is instant;
each command lives in its own module and imports what it needs when it runs.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Container, MutableMapping, Sequence

from pamcert._version import __version__
from pamcert.budget import DEFAULT_MAX_SIM_SECONDS, DEFAULT_MAX_SIM_STEPS
from pamcert.cli.exitcodes import EXIT_BAD_INPUT
from pamcert.errors import PamcertError, UsageError

__all__ = ['build_parser', 'main']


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
  pamcert sweep examples/sweep_bandwidth.toml           map the certified region (Dask)
  pamcert tune examples/certified.toml --objective room --out tuned.toml
                                                        best certified design on the axes
  pamcert falsify examples/certified.toml               search the envelope for a
                                                        scenario that fails a check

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
    p.add_argument("--qp-solver", choices=("clarabel", "daqp", "auto", "clarabel-condensed"),
                   default="daqp",
                   help="QP solver of the simulated MPC (default daqp, a warm-started "
                        "active-set solver; clarabel: the interior-point solver on the sparse "
                        "state-space form, same verdicts, ~4x slower here; auto: daqp, "
                        "clarabel where daqp does not solve)")
    p.add_argument("--max-sim-steps", type=int, default=DEFAULT_MAX_SIM_STEPS, metavar="N",
                   help="budget of closed-loop steps per design (default 2,000,000, about "
                        "10 min); a design asking for more is not simulated (sim.budget is "
                        "inconclusive); 0: no budget")
    p.add_argument("--max-sim-seconds", type=float, default=DEFAULT_MAX_SIM_SECONDS,
                   metavar="S",
                   help="wall-clock budget of the simulation per design (default "
                        f"{DEFAULT_MAX_SIM_SECONDS:.0f} s): a timed probe of 30 closed-loop "
                        "steps refuses a design estimated above it, and the runs stop when it "
                        "passes (sim.budget is inconclusive and says what ran); 0: no budget")

def _add_falsify_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--falsify", type=int, metavar="N",
                   help="after the checks, search the certified envelope with N "
                        "simulations (pamcert falsify): a counterexample fails its "
                        "check; otherwise the lowest margin joins the assumptions (and the "
                        "report gets a falsification section)")
    p.add_argument("--falsify-out", metavar="DIR",
                   help="where --falsify writes (default falsify/<design name>)")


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

    _add_check_parser(command)
    _add_diff_parser(command)
    _add_report_parser(command)
    _add_simulate_parser(command)
    _add_init_parser(command)
    command("schema", help="print the JSON Schema of the design file")
    from pamcert.cli import falsify as falsify_cli
    from pamcert.cli import sweep as sweep_cli
    from pamcert.cli import tune as tune_cli

    sweep_cli.add_parser(sub, command)
    tune_cli.add_parser(sub, command)
    falsify_cli.add_parser(sub, command)
    for p in sub.choices.values():  # after the command, too; SUPPRESS keeps the global one
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks on errors")
    return parser


def _add_check_parser(command: Callable[..., argparse.ArgumentParser]) -> None:
    """``pamcert check``."""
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
    check.add_argument("-v", "--verbose", action="store_true",
                       help="print every check with its full message (default: failing and "
                            "undecided checks in full, warnings grouped by cause, the other "
                            "checks one line each)")
    _add_falsify_options(check)


def _add_diff_parser(command: Callable[..., argparse.ArgumentParser]) -> None:
    """``pamcert diff``."""
    diff = command(
        "diff", help="compare two designs: changed parameters, checks before -> after "
                     "(exit 1 on a regression)",
        description="Compare BASE and HEAD: the parameters that changed (as written) and, "
                    "per check, status and margin before -> after. A regression is a check "
                    "that passed in BASE and no longer does, a passing margin that dropped "
                    "by more than --max-margin-drop (relative), a warning that now fails, "
                    "or a new check that fails; a margin change inside its numerical noise "
                    "is no change. "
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


def _add_report_parser(command: Callable[..., argparse.ArgumentParser]) -> None:
    """``pamcert report``."""
    report = command(
        "report", help="certify designs and write their HTML design reviews",
        description="Certify designs and write a self-contained HTML report for each "
                    "(verdict, checks, poles, sets, bound, simulation, the design file). "
                    "Exit code as for check.",
        epilog="examples:\n  pamcert report examples/certified.toml\n"
               "  SOURCE_DATE_EPOCH=1765000000 pamcert report examples/certified*.toml "
               "examples/paper_*.toml\n"
               "                                          (regenerates reports/, reproducibly)\n"
               "  pamcert report gains.toml -o review.html --no-sim\n"
               "  pamcert report examples/certified.toml --falsify 200   with a falsification "
               "section\n")
    report.add_argument("files", nargs="+", metavar="FILE")
    report.add_argument("-o", "--out", metavar="PATH",
                        help="the HTML file (one design) or a folder for "
                             "<design-name>.html (default: reports)")
    _add_run_options(report)
    _add_falsify_options(report)


def _add_simulate_parser(command: Callable[..., argparse.ArgumentParser]) -> None:
    """``pamcert simulate``."""
    sim = command(
        "simulate", help="simulate the scenarios of a design and write CSV trajectories",
        epilog="example:\n  pamcert simulate examples/certified.toml --out runs/\n")
    sim.add_argument("file", metavar="FILE")
    sim.add_argument("--out", metavar="DIR", help="write one CSV per scenario and controller")
    _add_run_options(sim, no_sim=False, scenario_help="only this scenario",
                     jobs_help="Monte Carlo worker processes (default: all cores)")
    sim.set_defaults(no_sim=False)


def _add_init_parser(command: Callable[..., argparse.ArgumentParser]) -> None:
    """``pamcert init``."""
    init = command("init", help="write a commented example design file",
                   epilog="example:\n  pamcert init gains.toml\n")
    init.add_argument("path", metavar="PATH")
    init.add_argument("--force", action="store_true", help="overwrite an existing file")


#: command -> (module, function); a command's module is imported only when it runs.
COMMANDS = {"check": ("check", "run"), "diff": ("diff", "run"), "report": ("report", "run"),
            "simulate": ("simulate", "run"), "init": ("init", "run_init"),
            "schema": ("init", "run_schema"), "sweep": ("sweep", "run"),
            "tune": ("tune", "run"), "falsify": ("falsify", "run")}


def _command(name: str):
    import importlib

    module, function = COMMANDS[name]
    return getattr(importlib.import_module(f"pamcert.cli.{module}"), function)


#: BLAS / OpenMP thread-count variables the command line defaults to 1 (see
#: :func:`pin_blas_threads`).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def pin_blas_threads(environ: MutableMapping[str, str] = os.environ,
                     modules: Container[str] = sys.modules) -> bool:
    """Default the BLAS thread pools to one thread, before numpy is imported.

    pamcert's matrices are 8×8 to a few hundred rows: threads cost more than they save (the
    whole ``pamcert check --no-sim`` measured 1.55 s with OpenBLAS choosing its threads
    against 1.31 s with one, ``benchmarks/bench_startup.py``), and Monte Carlo and sweep
    workers are separate processes. A variable the user set is kept. Returns False (and
    changes nothing) once numpy is imported, when the pools exist already.
    """
    if "numpy" in modules:
        return False
    for name in BLAS_THREAD_VARIABLES:
        environ.setdefault(name, "1")
    return True


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    pin_blas_threads()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        if getattr(args, "jobs", None) is not None and args.jobs < 1:
            raise UsageError("--jobs must be at least 1")
        return _command(args.command)(args, argv)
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
