"""Whole-process time of ``pamcert check examples/certified.toml --no-sim``, beside a baseline.

Each figure is measured in this run, the same command in fresh processes, best of
``--repeat``:

- ``now``: this checkout;
- ``baseline``: an earlier revision (``--baseline-rev``, extracted with ``git archive`` into a
  temporary folder), when git has it — the eager imports of pint's registry and cvxpy;
- ``OpenBLAS threads``: this checkout with ``OPENBLAS_NUM_THREADS`` = the number of cores
  (what OpenBLAS picks by itself; the command line now defaults it to 1) against 1.

Printed per row: wall seconds, CPU seconds of the child (user + system: on a loaded machine
wall time mostly measures the other processes) and the ratio to the baseline. Then the
largest imports of one run (``python -X importtime``, cumulative, top-level packages).

Target (issue): the whole process <= 1.5 s wall on an idle machine (3.6 s before).

Run:  python benchmarks/bench_startup.py [--repeat 5] [--baseline-rev REV]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASELINE_REV = "12bd08a"
"""The revision before the start-up work (pint's registry and cvxpy imported by every check)."""


def timed(cmd: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """(wall, child CPU) seconds of one run of ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode not in (0, 1):  # 1: a design that does not certify is still a run
        raise RuntimeError(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def best(cmd: list[str], env: dict[str, str], cwd: Path, repeat: int) -> tuple[float, float]:
    runs = [timed(cmd, env, cwd) for _ in range(repeat)]
    return min(r[0] for r in runs), min(r[1] for r in runs)


def import_profile(env: dict[str, str], design: str, top: int = 8) -> list[tuple[str, float]]:
    """The ``top`` largest top-level imports of one run [s, cumulative]."""
    out = subprocess.run([sys.executable, "-X", "importtime", "-m", "pamcert", "check", design,
                          "--no-sim"], env=env, cwd=ROOT, capture_output=True, text=True)
    rows = []
    for line in out.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split("|")
        if name.startswith("  ") or not cumulative.strip().isdigit():
            continue  # nested (imported by another module of the list)
        rows.append((name.strip(), int(cumulative) * 1e-6))
    return sorted(rows, key=lambda r: -r[1])[:top]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--design", default="examples/certified.toml")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline-rev", default=BASELINE_REV,
                    help="git revision of the baseline ('' to skip)")
    args = ap.parse_args()
    design = str((ROOT / args.design).resolve())
    cmd = [sys.executable, "-m", "pamcert", "check", design, "--no-sim"]
    base_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    here = {**base_env, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    rows: list[tuple[str, float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        baseline_env = None
        if args.baseline_rev:
            try:
                archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline_rev,
                                          "pamcert"], check=True, capture_output=True).stdout
                subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
                baseline_env = {**base_env, "PYTHONPATH": tmp, "OPENBLAS_NUM_THREADS": "1"}
            except (OSError, subprocess.CalledProcessError) as exc:
                print(f"baseline {args.baseline_rev}: not measured ({exc})")
        # interleave the rows so that a change of the machine's load hits all of them
        cores = str(os.cpu_count() or 1)
        threads = {**here, "OPENBLAS_NUM_THREADS": cores}
        plan = [("now (OPENBLAS_NUM_THREADS=1)", here, ROOT),
                (f"now, OPENBLAS_NUM_THREADS={cores}", threads, ROOT)]
        if baseline_env is not None:
            plan.append((f"baseline {args.baseline_rev} (OPENBLAS_NUM_THREADS=1)",
                         baseline_env, Path(tmp)))
        for _, env, cwd in plan:  # warm the file cache
            timed(cmd, env, cwd)
        results = {name: [] for name, _, _ in plan}
        for _ in range(args.repeat):
            for name, env, cwd in plan:
                results[name].append(timed(cmd, env, cwd))
        for name, _, _ in plan:
            rs = results[name]
            rows.append((name, min(r[0] for r in rs), min(r[1] for r in rs)))
    base = rows[2] if len(rows) > 2 else None
    print(f"pamcert check {args.design} --no-sim, best of {args.repeat} fresh processes")
    print(f"{'':44s} {'wall [s]':>9s} {'CPU [s]':>8s} {'wall/base':>10s} {'CPU/base':>9s}")
    for name, wall, cpu in rows:
        rel = (f"{wall / base[1]:10.2f} {cpu / base[2]:9.2f}" if base else "")
        print(f"{name:44s} {wall:9.2f} {cpu:8.2f} {rel}")
    now = rows[0]
    print(f"target: <= 1.5 s wall on an idle machine; here {now[1]:.2f} s wall, {now[2]:.2f} s "
          f"CPU (a loaded machine's wall time exceeds the CPU time)")
    print("largest top-level imports of one run (cumulative, this checkout):")
    for name, sec in import_profile(here, design):
        print(f"  {name:40s} {sec:6.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
