"""The timed closed loop of ``bench_closed_loop.py``, importable by any revision of pamcert.

Run as a script (``python closed_loop_run.py DESIGN STEPS REPEAT``) it times the loop with
whichever ``pamcert`` is first on the path and prints ``{"cpu": s, "wall": s}`` as JSON: the
benchmark runs it on an earlier revision (``git archive``) for its baseline.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time

from pamcert.certificate.lmi import certify_lmi
from pamcert.certificate.terminal import terminal_sets
from pamcert.certificate.tightening import tighten
from pamcert.design.loader import load_design
from pamcert.design.scenario import parse_scenarios
from pamcert.model import build_model
from pamcert.simulation.run import SimSetup, run_scenario


def build(path: str):
    """(design with the sound formulation, model, LMI result, sound tightening, terminal)."""
    design = load_design(path)
    model = build_model(design)
    lmi, _ = certify_lmi(model.loop.A, design.mpc.Q, spectral_radius=model.spectral_radius)
    ts, _ = tighten(design, model, formulation="sound")
    tp, _ = tighten(design, model, formulation="paper")
    term, _ = terminal_sets(design, model, ts, tp)
    d = dataclasses.replace(design, mpc=dataclasses.replace(design.mpc, formulation="sound"))
    return d, model, lmi, ts, term


def scenario(steps: int, T: float):
    """The §4.1 step to 10 deg on the plant of eq. (1), ``steps`` periods long."""
    return parse_scenarios([{
        "name": "sec4-1-step", "duration": steps * T, "plant": "model1",
        "reference": {"kind": "step", "value": "10 deg"}, "controllers": ["rh-eso-mpc"]}],
        path="bench", key_lines={})[0]


def time_loop(setup, mpc, steps: int, repeat: int, T: float) -> tuple[float, float]:
    """Best (CPU, wall) seconds of ``repeat`` runs of ``steps`` closed-loop steps."""
    run_scenario(setup, scenario(50, T), "rh-eso-mpc", mpc=mpc)  # warm-up
    cpu = wall = float("inf")
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        run_scenario(setup, scenario(steps, T), "rh-eso-mpc", mpc=mpc, keep_trajectories=False)
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    return cpu, wall


def main(argv: list[str]) -> int:
    path, steps, repeat = argv[0], int(argv[1]), int(argv[2])
    d, model, lmi, ts, term = build(path)
    setup = SimSetup(design=d, model=model, P=lmi.P, tightening=ts, terminal=term, sigma=None,
                     solver="daqp")
    cpu, wall = time_loop(setup, setup.build_mpc(), steps, repeat, d.T)
    print(json.dumps({"cpu": cpu, "wall": wall}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
