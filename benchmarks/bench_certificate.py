"""Time of each certificate stage for every example, and LP counts of the terminal set.

Usage::

    python benchmarks/bench_certificate.py [examples/*.toml]

For each design file: wall time of load, model, LMI, tightening (both formulations), terminal
sets (paper invariance test + sound Kolmanovsky–Gilbert iteration) and ultimate bound; for the
sound terminal set the LPs solved against the LPs a naive implementation would solve (every row
every iteration). Then the whole certificate for ``examples/certified.toml`` as a user runs it,
``python -m pamcert check examples/certified.toml --no-sim`` in a subprocess (interpreter start
and imports included; target < 2 s), next to the bare interpreter start measured in the same
run as the baseline.

Finally the certificate stage by stage as ``pamcert.certify(..., simulate=False)`` runs it, for
``examples/certified.toml`` and ``examples/paper_table2.toml``, with the terminal set's
Kolmanovsky–Gilbert iteration on today's kernel (one incremental HiGHS model, empty test from
the right-hand sides first) beside the earlier path measured in the same run: every LP a fresh
``scipy.optimize.linprog(method="highs")`` and the empty test only when its iteration is
reached (injected here as the iteration's back end; targets: Table 2 >= 15x, certified >= 4x).
The same designs are also certified by the package at revision ``BASELINE_REV`` (the code the
speed targets were set against, extracted with ``git archive`` with its own examples and run
in a subprocess), so "faster than then" is measured in the same run too; that revision had no
real-sampled-loop stage, which today's certificate runs in addition.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 2.0
TARGETS = {"certified.toml": 4.0, "paper_table2.toml": 15.0}
BASELINE_REV = "12bd08a"
"""The revision the speed targets were set against (before the incremental HiGHS kernel)."""

_BASELINE_SCRIPT = """
import json, sys, time
import pamcert
out = {}
for name in sys.argv[2:]:
    path = "examples/" + name
    pamcert.certify(path, simulate=False)
    best = float("inf")
    for _ in range(int(sys.argv[1])):
        t0 = time.process_time()
        pamcert.certify(path, simulate=False)
        best = min(best, time.process_time() - t0)
    out[name] = best
print(json.dumps(out))
"""


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def bench_file(path: Path) -> None:
    from pamcert.certificate.bound import ultimate_bound
    from pamcert.certificate.lmi import certify_lmi
    from pamcert.certificate.terminal import terminal_sets
    from pamcert.certificate.tightening import tighten
    from pamcert.design.loader import load_design
    from pamcert.model import build_model

    times: dict[str, float] = {}
    design, times["load"] = _timed(lambda: load_design(path))
    model, times["model"] = _timed(lambda: build_model(design))
    (lmi, _), times["lmi"] = _timed(lambda: certify_lmi(
        model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius))
    (sound, _), t1 = _timed(lambda: tighten(design, model, formulation="sound"))
    (paper, _), t2 = _timed(lambda: tighten(design, model, formulation="paper"))
    times["sets"] = t1 + t2
    (term, _), times["terminal"] = _timed(lambda: terminal_sets(design, model, sound, paper))
    t = sound if design.mpc.formulation == "sound" else paper
    bound = None
    if lmi is not None and getattr(lmi, "P", None) is not None:
        (bound, _), times["bound"] = _timed(lambda: ultimate_bound(design, model, t, lmi.P))
    total = sum(times.values())
    print(f"\n{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}"
          f"  (rho = {model.spectral_radius:.6f}, formulation {design.mpc.formulation})")
    print("  " + "  ".join(f"{k} {1e3 * v:7.1f} ms" for k, v in times.items())
          + f"  | total {1e3 * total:7.1f} ms")
    rooms = t.input_room[1:] if t.formulation == "sound" else t.input_room_paper
    rel = (t.bounds[None, :] - t.phi) / t.bounds[None, :]
    s_min, k_min = divmod(int(rel.argmin()), rel.shape[1])
    print(f"  sets: smallest state room {100 * rel.min():.1f} % ({t.row_names[k_min]}, "
          f"s = {s_min}); smallest input room {rooms.min():.1f} of u_max {t.u_max:.0f}")
    s = term.sound
    print(f"  terminal.sound: {s.status}, iterations {s.iterations}, rows {s.G.shape[0]}, "
          f"LPs {s.lp_count} vs naive {s.naive_lp_count}"
          + (f" ({s.naive_lp_count / s.lp_count:.1f}x fewer)" if s.lp_count else "")
          + (f", emptied by {s.empty_row}" if s.empty_row else ""))
    p = term.paper
    print(f"  terminal.paper: invariant {p.invariant}, worst row {p.worst_row} "
          f"(slack {p.worst_slack:.4g})")
    if bound is not None:
        print(f"  bound: sigma {bound.sigma:.4g}, sigma_paper {bound.sigma_paper:.4g}, "
              f"tracking bound {bound.tracking_bound:.4g} rad"
              + (" (vacuous)" if bound.vacuous else ""))


def bench_cli(path: Path, repeats: int = 3) -> None:
    def wall(cmd: list[str]) -> tuple[float, int]:
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, cwd=ROOT, capture_output=True).returncode
        return time.perf_counter() - t0, rc

    base = min(wall([sys.executable, "-c", "pass"])[0] for _ in range(repeats))
    runs = [wall([sys.executable, "-m", "pamcert", "check", str(path), "--no-sim"])
            for _ in range(repeats)]
    best = min(t for t, _ in runs)
    rcs = sorted({rc for _, rc in runs})
    print(f"\nwhole certificate, `python -m pamcert check {path.name} --no-sim`: best of "
          f"{repeats} {best:.2f} s (exit {rcs}); target < {TARGET_S:.1f} s "
          f"{'met' if best < TARGET_S else 'NOT met'}; bare interpreter start {base:.3f} s")


def linprog_lp(c, H, h, box):
    """The earlier LP of the terminal set: a fresh scipy ``linprog`` per LP, free variables."""
    from scipy.optimize import linprog

    res = linprog(-c, A_ub=H, b_ub=h, bounds=[(None, None)] * H.shape[1], method="highs")
    if res.status == 2:
        return "infeasible", None, None
    if res.status != 0:
        return "failed", None, None
    return "optimal", res.x, np.maximum(-res.ineqlin.marginals, 0.0)


@contextmanager
def earlier_terminal_path():
    """The terminal stage's earlier LP path: a fresh linprog per LP, the empty test in the loop.

    Both terminal sets are switched: the sound set's iteration (its back end forced, whatever
    the caller passes) and the paper set's invariance LPs.
    """
    from pamcert.certificate import terminal
    from pamcert.certificate.sets import kg, lp

    earlier = lp.stateless_backend(linprog_lp)

    def iteration(*args, **kwargs):
        kwargs.update(backend=earlier, prescan=False)
        return kg.kolmanovsky_gilbert(*args, **kwargs)

    saved = terminal.kolmanovsky_gilbert, terminal.highs_backend
    terminal.kolmanovsky_gilbert, terminal.highs_backend = iteration, earlier
    try:
        yield
    finally:
        terminal.kolmanovsky_gilbert, terminal.highs_backend = saved


def bench_certify(path: Path, repeats: int = 3) -> None:
    import pamcert

    def run() -> tuple[float, object]:
        t0 = time.perf_counter()
        r = pamcert.certify(path, simulate=False)
        return time.perf_counter() - t0, r

    run()  # imports and caches warm
    new, old, stage_new, stage_old = [], [], [], []
    for _ in range(repeats):  # interleaved, so load changes hit both
        t, r_new = run()
        new.append(t)
        stage_new.append(r_new.timings["terminal"])
        with earlier_terminal_path():
            t, r_old = run()
        old.append(t)
        stage_old.append(r_old.timings["terminal"])
    same = [(c.id, c.status, c.margin) for c in r_new.checks] == [
        (c.id, c.status, c.margin) for c in r_old.checks]
    sn, so = r_new.terminal.sound, r_old.terminal.sound
    rows = sn.G.shape == so.G.shape and bool(np.all(sn.G == so.G)) and bool(
        np.all(sn.g == so.g))
    ratio = min(old) / min(new)
    target = TARGETS.get(path.name)
    verdict = "" if target is None else (
        f"; target >= {target:g}x {'met' if ratio >= target else 'NOT met'}")
    print(f"\ncertify(simulate=False) {path.name}: best of {repeats}: {1e3 * min(new):.0f} ms "
          f"(kernel: incremental HiGHS, prescan) vs {1e3 * min(old):.0f} ms (earlier: linprog "
          f"per LP, empty test in the loop): {ratio:.1f}x{verdict}")
    st_ratio = min(stage_old) / min(stage_new)
    print(f"  terminal stage alone (both terminal sets): {1e3 * min(stage_new):.1f} ms vs "
          f"{1e3 * min(stage_old):.1f} ms: {st_ratio:.1f}x" + ("" if target is None else (
              f"; target >= {target:g}x {'met' if st_ratio >= target else 'NOT met'}")))
    print(f"  terminal.sound {sn.status} at {sn.iterations}: {sn.lp_count} LPs vs "
          f"{so.lp_count}; rows identical {rows}; every check's status and margin identical "
          f"{same}")


def baseline_certify(rev: str, names: list[str], repeats: int = 5) -> dict[str, float] | None:
    """Best-of-``repeats`` CPU seconds of ``certify(simulate=False)`` on ``examples/<name>``
    with the package and examples of revision ``rev`` (None when git cannot give them). CPU
    time, because on a shared machine wall time mostly measures the other processes."""
    with tempfile.TemporaryDirectory() as tmp:
        try:
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "pamcert",
                                      "examples"], check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        except (OSError, subprocess.CalledProcessError) as exc:
            print(f"\nbaseline {rev}: not measured ({exc})")
            return None
        out = subprocess.run([sys.executable, "-c", _BASELINE_SCRIPT, str(repeats), *names],
                             env={**__import__("os").environ, "PYTHONPATH": tmp},
                             capture_output=True, text=True, cwd=tmp)
        if out.returncode != 0:
            print(f"\nbaseline {rev}: failed\n{out.stderr[-2000:]}")
            return None
        return json.loads(out.stdout.strip().splitlines()[-1])


def bench_against_revision(rev: str, names: list[str], repeats: int = 5) -> None:
    """Today's certificate beside revision ``rev``'s on the same example files, same run."""
    import pamcert

    then = baseline_certify(rev, names, repeats)
    if then is None:
        return
    print(f"\nagainst revision {rev} (its own package and examples in a subprocess, same run; "
          f"CPU time, best of {repeats}):")
    for name in names:
        path = ROOT / "examples" / name
        pamcert.certify(path, simulate=False)
        now = float("inf")
        for _ in range(repeats):
            t0 = time.process_time()
            pamcert.certify(path, simulate=False)
            now = min(now, time.process_time() - t0)
        target = TARGETS.get(name)
        ratio = then[name] / now
        verdict = "" if target is None else (
            f"; target >= {target:g}x {'met' if ratio >= target else 'NOT met'}")
        print(f"  {name}: {1e3 * then[name]:.0f} ms then, {1e3 * now:.0f} ms now: "
              f"{ratio:.1f}x{verdict}")


def main(argv: list[str]) -> int:
    files = [Path(a).resolve() for a in argv] or sorted((ROOT / "examples").glob("*.toml"))
    for f in files:
        try:
            bench_file(f)
        except Exception as exc:  # noqa: BLE001 (a file that is not a design, e.g. a sweep)
            print(f"\n{f.name}: skipped ({type(exc).__name__})")
    for name in TARGETS:
        if (ROOT / "examples" / name).exists():
            bench_certify(ROOT / "examples" / name)
    bench_against_revision(BASELINE_REV, [n for n in TARGETS if (ROOT / "examples" / n).exists()])
    certified = ROOT / "examples" / "certified.toml"
    if certified.exists():
        bench_cli(certified)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
