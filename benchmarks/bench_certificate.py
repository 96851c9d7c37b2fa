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
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 2.0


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


def main(argv: list[str]) -> int:
    files = [Path(a).resolve() for a in argv] or sorted((ROOT / "examples").glob("*.toml"))
    for f in files:
        bench_file(f)
    certified = ROOT / "examples" / "certified.toml"
    if certified.exists() and (ROOT / "pamcert" / "cli.py").exists():
        bench_cli(certified)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
