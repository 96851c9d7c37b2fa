"""The simulation layer: the closed loop that cross-checks the certificate.

Modules, in dependency order:

- :mod:`~pamcert.simulation.steps` — how many steps a run of a given duration has;
- :mod:`~pamcert.simulation.plant`, :mod:`~pamcert.simulation.td` — the simulated plants and
  Han's tracking differentiator;
- :mod:`~pamcert.simulation.mpc` — Prob 1 as a QP, solved every step;
- :mod:`~pamcert.simulation.controllers` — the :class:`Controller` protocol, RH-ESO + MPC,
  ADRC and PD;
- :mod:`~pamcert.simulation.metrics` — the typed metrics of a run;
- :mod:`~pamcert.simulation.run` — one closed-loop run;
- :mod:`~pamcert.simulation.checks` — the seven cross-checks of a scenario;
- :mod:`~pamcert.simulation.montecarlo` — the perturbed runs and their summary;
- :mod:`~pamcert.simulation.stage` — the stage entry :func:`simulate_design`.

The names below are imported on first use, so that importing a leaf module (the plant, the
TD, :func:`~pamcert.simulation.steps.steps_of`) does not import the whole stage.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pamcert.simulation.controllers import Controller, make_controller
    from pamcert.simulation.metrics import RunMetrics
    from pamcert.simulation.run import Run, SimSetup, run_scenario
    from pamcert.simulation.stage import SimulationOptions, SimulationResult, simulate_design
    from pamcert.simulation.steps import steps_of

__all__ = [
    "Controller",
    "Run",
    "RunMetrics",
    "SimSetup",
    "SimulationOptions",
    "SimulationResult",
    "make_controller",
    "run_scenario",
    "simulate_design",
    "steps_of",
]

_HOME = {
    "Controller": "controllers", "make_controller": "controllers", "RunMetrics": "metrics",
    "Run": "run", "SimSetup": "run", "run_scenario": "run", "SimulationResult": "stage",
    "SimulationOptions": "stage",
    "simulate_design": "stage", "steps_of": "steps",
}


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{home}"), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
