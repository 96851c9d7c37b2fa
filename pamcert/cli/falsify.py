"""``pamcert falsify DESIGN.toml``: search the certified envelope for a failing scenario.

The search (:mod:`pamcert.sweep.falsify`) runs on the sweep engine (a LocalCluster by default,
``--scheduler`` for a cluster, ``--serial`` in-process); every evaluated point is stored in
``OUT/evaluations`` (Parquet). Each counterexample is written as ``OUT/falsify-<check>-1.toml``
(the input design plus one scenario that ``pamcert check`` fails), and ``OUT/falsify.html``
shows the convergence of the falsifier against the Monte Carlo baseline, the worst trace and
the counterexamples. :func:`falsify_result` is what ``pamcert check --falsify N`` runs.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pamcert.errors import UsageError

__all__ = ["add_parser", "falsification_section", "falsify_result", "run",
           "run_falsification", "run_search"]

EXAMPLES = """\
examples:
  pamcert falsify examples/certified.toml
      the default budget ([falsify] budget, 400) on a LocalCluster; writes falsify/certified/
  pamcert falsify design.toml --budget 100 --seed 3 --out cex/ --serial
  pamcert falsify design.toml --max-seconds 120 --target assume.dw --target sim.constraints
  pamcert check design.toml --falsify 400     the same search inside the certificate's checks

targets: sim.feasible, sim.constraints, sim.assumptions, sim.lyapunov, sim.bound,
sim.local_bound, sim.requirement (not by default), assume.dw, assume.w_bound,
assume.plant_box (by default: every sim.* target but sim.requirement, and each assumption the
certificate relies on). exit codes: 1 a counterexample was found (written), 0 none within the
budget (the lowest margin per target is printed), 2 bad input
"""


def add_parser(sub: Any, command: Any) -> None:
    p = command("falsify", help="search the certified envelope for a scenario that fails a "
                                "check, and write it as a design file",
                description="Falsification: a Latin hypercube per reference shape and plant, "
                            "then CMA-ES in each with successive halving across them, over "
                            "the references, initial states, plants and disturbance "
                            "scales the certificate covers, minimising the smallest "
                            "normalised margin of the targeted checks, against a Monte "
                            "Carlo baseline. Counterexamples are written as design files "
                            "that pamcert check fails.",
                epilog=EXAMPLES)
    p.add_argument("file", metavar="DESIGN", help="the design file")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--budget", type=int, metavar="N",
                        help="simulations of the falsifier (default [falsify] budget, 400)")
    budget.add_argument("--max-seconds", type=float, metavar="S",
                        help="wall-clock budget of each search (falsifier, baseline) instead")
    p.add_argument("--target", action="append", default=[], metavar="CHECK",
                   help="a check to falsify (repeatable; default: see below)")
    p.add_argument("--out", metavar="DIR", help="output folder (default falsify/<design>)")
    p.add_argument("--seed", type=int, metavar="K",
                   help="seed of the search (default [falsify] seed, 0)")
    p.add_argument("--baseline", type=int, metavar="N",
                   help="Monte Carlo baseline simulations (default: half the budget; 0: none)")
    p.add_argument("--jobs", type=int, metavar="N",
                   help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="connect to this Dask scheduler instead of starting a LocalCluster")
    p.add_argument("--serial", action="store_true", help="run in this process, without Dask")
    p.add_argument("--keep-going", action="store_true",
                   help="use the whole budget (default: stop after the batch with the first "
                        "counterexample)")
    p.add_argument("--qp-solver", choices=("daqp", "clarabel"), default="daqp",
                   help="QP solver of the simulated MPC (default daqp, as pamcert check)")
    # literal here so that `pamcert --help` imports no numpy (pamcert.sweep.falsify_search.METHODS)
    p.add_argument("--method", choices=("cma", "shapes", "de", "mc"), default=None,
                   help="search method (default cma: a Latin hypercube per reference shape "
                        "and plant, then CMA-ES in each with successive halving; shapes: the "
                        "same with a pattern search; de: scipy's differential evolution; "
                        "mc: Monte Carlo only)")


def _printer(budgets: dict[str, int] | None) -> Callable[[Any], None]:
    def show(res: Any) -> None:
        b = res.best()
        tail = "" if b is None else (f", lowest margin {b['objective']:.4g} ({b['worst']}: "
                                     f"{b['describe']})")
        total = f"/{budgets[res.method]}" if budgets else ""
        print(f"falsify {res.method}: {len(res.rows)}{total} evaluations in "
              f"{res.elapsed_s:.0f} s{tail}", file=sys.stderr, flush=True)
    return show


def _search_settings(design: Any, *, budget: int | None, max_seconds: float | None,
                     baseline: int | None, jobs: int | None, seed: int | None,
                     method: str | None) -> tuple[int, int, int, str]:
    """The search's (budget, baseline, seed, method) from the options and ``[falsify]``.

    Raises
    ------
    pamcert.errors.UsageError
        A budget, baseline, job count or seed out of range, or a method that cannot run.
    """
    if max_seconds is not None:
        if not max_seconds > 0:
            raise UsageError("--max-seconds must be > 0")
        budget = 100_000
    budget = design.falsify.budget if budget is None else budget
    if budget < 1:
        raise UsageError("--budget must be at least 1")
    baseline = budget // 2 if baseline is None else baseline
    if baseline < 0:
        raise UsageError("--baseline must be >= 0")
    if jobs is not None and jobs < 1:
        raise UsageError("--jobs must be at least 1")
    seed = design.falsify.seed if seed is None else seed
    if seed < 0:
        raise UsageError("--seed must be >= 0")
    from pamcert.sweep import falsify as F
    from pamcert.sweep.falsify_search import import_cma

    method = F.DEFAULT_METHOD if method is None else method
    if method == "cma":
        try:
            import_cma()
        except ImportError as exc:
            raise UsageError(f"--method cma: {exc}") from None
    return budget, baseline, seed, method


def run_search(result: Any, design_text: str, *, targets: Sequence[str] | None,
               budget: int | None, max_seconds: float | None, seed: int | None,
               baseline: int | None, data: Path, jobs: int | None = None,
               scheduler: str | None = None, serial: bool = False, keep_going: bool = False,
               qp_solver: str = "daqp", quiet: bool = False, method: str | None = None
               ) -> tuple[Any, dict]:
    """Run the falsifier (and the baseline) for a certified result; (Outcome, context).

    The context's ``"search"`` holds the settings as resolved from the options and the
    design's ``[falsify]`` table: ``method``, ``seed``, ``budget``, ``baseline``.

    Raises
    ------
    pamcert.errors.UsageError
        An unknown target or a bad budget.
    pamcert.errors.DesignFileError
        The design cannot be searched (no reference envelope, no P).
    """
    import pamcert
    from pamcert.sweep import falsify as F
    from pamcert.sweep.engine import (
        Execution,
        content_hash,
        open_client,
        point_hash,
        run_sweep,
    )
    from pamcert.sweep.store import read_rows

    design = result.design
    ctx = F.context_of(result, qp_solver=qp_solver)
    known = F.SIM_TARGETS + F.ASSUMPTION_TARGETS
    targets = tuple(targets) if targets else F.default_targets(design, result.assumptions)
    bad = [t for t in targets if t not in known]
    if bad:
        raise UsageError(f"--target {bad[0]}: not a target (choose from {', '.join(known)})")
    budget, baseline, seed, method = _search_settings(design, budget=budget,
                                                      max_seconds=max_seconds,
                                                      baseline=baseline, jobs=jobs, seed=seed,
                                                      method=method)
    base = F.make_falsify_base(design_text, design.source.path, targets=targets,
                               qp_solver=qp_solver)
    key = content_hash({"base": base, "pamcert": pamcert.__version__, "falsify": 1})
    F.seed_context(base, ctx)
    with contextlib.ExitStack() as stack:
        client = None
        if not serial:
            client = stack.enter_context(open_client(scheduler, jobs))

        def map_points(points: list[dict]) -> list[dict]:
            run_sweep(F.EVALUATE, base, points, data, base_key=key,
                      execution=Execution(client=client, serial=serial))
            want = {point_hash(key, p): i for i, p in enumerate(points)}
            rows: list[dict | None] = [None] * len(points)
            for r in read_rows(data):
                i = want.get(r.get("point_hash"))
                if i is not None:
                    rows[i] = r
            out = []
            for p, r in zip(points, rows, strict=True):
                if r is None or r.get("status") != "ok":
                    msg = "not stored" if r is None else r.get("error")
                    print(f"falsify: evaluation {p['eval']} failed: {msg}", file=sys.stderr)
                    r = {**p, **(r or {}), "inside": False, "objective": math.inf,
                         "failed": ""}
                out.append(r)
            return out

        outcome = F.falsify(ctx["space"].dim, targets, map_points, budget=budget, seed=seed,
                            method=method, baseline=baseline, max_seconds=max_seconds,
                            stop_at_first=not keep_going, space=ctx["space"],
                            on_batch=None if quiet else _printer(
                                None if max_seconds is not None
                                else {"mc": baseline, method: budget}))
    ctx["search"] = {"method": method, "seed": seed, "budget": budget, "baseline": baseline}
    return outcome, ctx


def _where(lo: dict) -> str:
    if math.isinf(lo["margin"]):
        return "none: passed in every run (a check without a margin)"
    return f"{lo['margin']:.4g} at {lo['describe']}"


def write_outputs(outcome: Any, ctx: dict, design_text: str, out: Path, *, seed: int,
                  settings: dict, protected: Sequence[str]) -> list[dict]:
    """The counterexample files and the HTML page; returns the counterexamples written."""
    from pamcert.cli.outputs import atomic_write_text
    from pamcert.sweep import falsify as F
    from pamcert.sweep.falsify_report import render_falsify_html, worst_trace

    design = ctx["design"]
    written = []
    for target, row in outcome.found.items():
        name, text = F.counterexample_text(design_text, design, row, target, 1, seed=seed,
                                           method=str(row.get("method")))
        path = out / f"{name}.toml"
        atomic_write_text(path, text, protected=protected)
        written.append({"name": name, "target": target, "margin": row[f"margin.{target}"],
                        "describe": row.get("describe"), "file": path.name,
                        "path": str(path), "method": row.get("method"),
                        "eval": row.get("eval")})
    trace = None
    worst = outcome.worst()
    if worst is not None:
        target, row = worst
        x = [float(row[f"x{i}"]) for i in range(ctx["space"].dim)]
        cand = F.decode(ctx["space"], x, design)
        _, run = F.simulate_candidate(ctx, cand)
        trace = (*worst_trace(run, target, design, ctx["ledger"]), cand.describe(), target)
    page = render_falsify_html(design=design, targets=outcome.targets,
                               searches=outcome.searches, counterexamples=written,
                               lowest={t: v for t, v in outcome.lowest.items()},
                               trace=trace, settings=settings)
    atomic_write_text(out / "falsify.html", page, protected=protected)
    return written


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    import pamcert

    design = pamcert.load_design(args.file)
    text = Path(args.file).read_text(encoding="utf-8")
    out = Path(args.out or Path("falsify") / design.name)
    print(f"falsify {design.name}: certifying (no simulation)...", file=sys.stderr)
    result = pamcert.certify(design, simulate=False)
    outcome, ctx = run_search(result, text, targets=args.target, budget=args.budget,
                              max_seconds=args.max_seconds, seed=args.seed,
                              baseline=args.baseline, data=out / "evaluations",
                              jobs=args.jobs, scheduler=args.scheduler, serial=args.serial,
                              keep_going=args.keep_going, qp_solver=args.qp_solver,
                              method=args.method)
    seed = ctx["search"]["seed"]
    settings = {"method": ctx["search"]["method"], "seed": seed,
                "budget": args.budget or design.falsify.budget,
                "max_seconds": args.max_seconds,
                "workers": "serial" if args.serial else (args.scheduler or args.jobs or "all"),
                "search space": ", ".join(ctx["space"].names)}
    written = write_outputs(outcome, ctx, text, out, seed=seed, settings=settings,
                            protected=(args.file,))
    for s in outcome.searches:
        fv = s.first_violation
        print(f"{'Monte Carlo' if s.method == 'mc' else 'falsifier'}: {len(s.rows)} "
              f"evaluations ({s.stopped}), "
              + (f"first counterexample at evaluation {fv}" if fv else "no counterexample"))
    for t in outcome.targets:
        lo = outcome.lowest.get(t)
        print(f"  {t}: lowest margin " + (_where(lo) if lo else "n/a (never decided)"))
    for c in written:
        print(f"counterexample to {c['target']} (margin {c['margin']:.4g}): {c['path']}")
    print(f"evaluations: {out / 'evaluations'}; page: {out / 'falsify.html'}")
    return 1 if written else 0


def falsify_result(result: Any, n: int, *, out: Path, jobs: int | None = None,
                   seed: int | None = None) -> Any:
    """``pamcert check --falsify N``: ``result`` with the search's evidence in its checks.

    A counterexample fails the target's check (``assume.<name>``, or ``sim.falsify.<kind>``
    for a simulation check) with the path of the file written; without one the given
    assumptions' messages and ledger notes say the lowest margin reached
    ("falsification, 400 runs: lowest margin 0.021 at step 8.9° on model1").
    """
    return run_falsification(result, n, out=out, jobs=jobs, seed=seed)[0]


def _envelope(design: Any, space: Any) -> dict[str, str]:
    """What the search covered, in the design's terms (degrees, seconds)."""
    fs = design.falsify
    deg = math.degrees
    env = {"constraints.ref_max": f"[{deg(space.ref_max[0]):.4g}°, "
                                  f"{deg(space.ref_max[1]):.4g}°/s] (TD output v1, v2)",
           "references": ", ".join(fs.references)
           + (f" ({fs.steps} levels)" if "steps" in fs.references else ""),
           "plants": ", ".join(fs.plants),
           "duration": f"{fs.duration:.4g} s"}
    if "sine" in fs.references:
        env["sine frequency"] = f"[{fs.frequency[0]:.4g}, {fs.frequency[1]:.4g}] Hz"
    (t0, t1), (w0, w1) = fs.initial_s
    env["initial θ(0), θ'(0)"] = (f"[{deg(t0):.4g}°, {deg(t1):.4g}°] × [{deg(w0):.4g}°/s, "
                                  f"{deg(w1):.4g}°/s]")
    if fs.disturbance_scale != (1.0, 1.0):
        env["d, f scale"] = f"[{fs.disturbance_scale[0]:.4g}, {fs.disturbance_scale[1]:.4g}]"
    for k, lo, hi in space.plant_range:
        env[f"plant.range.{k}"] = f"[{lo:.6g}, {hi:.6g}]"
    return env


def falsification_section(outcome: Any, ctx: dict, written: Sequence[dict], *,
                          settings: dict) -> dict:
    """The report's falsification section as plain data
    (:func:`pamcert.render.html.context.render_html`'s ``falsification``)."""
    by_target = {c["target"]: c for c in written}
    targets = []
    for t in outcome.targets:
        lo = outcome.lowest.get(t)
        cex = by_target.get(t)
        targets.append({"target": t, "margin": None if lo is None else lo["margin"],
                        "where": None if lo is None else lo["describe"],
                        "file": None if cex is None else cex["file"]})
    labels = {"mc": "Monte Carlo baseline"}
    return {"settings": settings, "envelope": _envelope(ctx["design"], ctx["space"]),
            "targets": targets,
            "counterexamples": [{k: c[k] for k in ("name", "target", "margin", "describe",
                                                   "file")} for c in written],
            "convergence": [(f"{labels.get(s.method, f'falsifier ({s.method})')}: "
                             f"{len(s.rows)} evaluations", s.best_so_far())
                            for s in outcome.searches]}


def run_falsification(result: Any, n: int, *, out: Path, jobs: int | None = None,
                      seed: int | None = None, command: str = "pamcert check --falsify"
                      ) -> tuple[Any, dict]:
    """(``result`` with the search's evidence in its checks, the report's falsification
    section): what ``check --falsify N`` and ``report --falsify N`` run (see
    :func:`falsify_result`)."""
    from pamcert.checks import Check

    text = Path(result.design.source.path).read_text(encoding="utf-8")
    outcome, ctx = run_search(result, text, targets=None, budget=n, max_seconds=None,
                              seed=seed, baseline=0, data=out / "evaluations", jobs=jobs,
                              serial=jobs is None or jobs <= 1, quiet=True)
    seed = ctx["search"]["seed"]
    written = write_outputs(outcome, ctx, text, out, seed=seed,
                            settings={"budget": n, "from": command},
                            protected=(result.design.source.path,))
    runs = outcome.evaluations
    section = falsification_section(
        outcome, ctx, written,
        settings={"simulations": f"{runs} of a budget of {n}",
                  "search": _method_name(outcome), "seed": seed,
                  "stopped": outcome.searches[0].stopped if outcome.searches else "—",
                  "outputs": str(out)})
    by_target = {c["target"]: c for c in written}
    checks = list(result.checks)
    ids = {c.id: i for i, c in enumerate(checks)}
    notes: dict[str, str] = {}
    for t in outcome.targets:
        lo = outcome.lowest.get(t)
        cex = by_target.get(t)
        if cex is not None:
            text_t = (f"falsification, {runs} runs: counterexample {cex['describe']} (margin "
                      f"{cex['margin']:.4g}), written to {cex['path']}")
        elif lo is not None:
            text_t = f"falsification, {runs} runs: lowest margin {_where(lo)}"
        else:
            continue
        if t.startswith("assume."):
            notes[t[len("assume."):]] = text_t
            i = ids.get(t)
            if i is not None:
                c = checks[i]
                status = "fail" if cex is not None else c.status
                margin = cex["margin"] if cex is not None else c.margin
                checks[i] = dataclasses.replace(c, status=status, margin=margin,
                                                message=f"{c.message}; {text_t}")
        elif cex is not None:
            kind = t.split(".", 1)[1]
            checks.append(Check(f"sim.falsify.{kind}", "fail", cex["margin"],
                                f"{text_t}: pamcert check of that file fails its "
                                f"sim.{cex['name']}.{kind}", key="scenario"))
    ledger = tuple(dataclasses.replace(a, note=f"{a.note}; {notes[a.name]}")
                   if a.name in notes else a for a in result.assumptions)
    return (dataclasses.replace(result, checks=tuple(checks), assumptions=ledger),
            section)


def _method_name(outcome: Any) -> str:
    """The falsifier's method, as the report names it."""
    from pamcert.sweep.falsify_report import METHOD_NAMES

    if not outcome.searches:
        return "—"
    m = outcome.searches[0].method
    return METHOD_NAMES.get(m, m)
