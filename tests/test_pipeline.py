"""The pipeline's own rules: the simulation budget."""

import dataclasses

from conftest import EXAMPLES

from pamcert.design.loader import load_design
from pamcert.pipeline import certify, simulation_steps


def short_design(duration=0.5, runs=3):
    d = load_design(EXAMPLES / "certified.toml")
    step = next(s for s in d.scenarios if s.name == "step-8deg")  # rh-eso-mpc and adrc
    mc_base = next(s for s in d.scenarios if s.name == d.monte_carlo.scenario)
    return dataclasses.replace(
        d, scenarios=(dataclasses.replace(step, duration=duration),
                      dataclasses.replace(mc_base, duration=duration)),
        monte_carlo=dataclasses.replace(d.monte_carlo, runs=runs))


def test_simulation_steps_by_hand():
    d = short_design(duration=0.5, runs=3)  # T = 10 ms: 50 steps per run
    step, base = d.scenarios
    assert len(step.controllers) == 2
    expected = 50 * 2 + 50 * len(base.controllers) + 3 * 50
    assert simulation_steps(d) == expected
    assert simulation_steps(d, scenario="step-8deg") == 100


def test_a_design_over_the_budget_is_not_simulated():
    d = short_design()
    over = certify(d, max_sim_steps=simulation_steps(d) - 1)
    budget = [c for c in over.checks if c.id == "sim.budget"]
    assert len(budget) == 1 and budget[0].status == "inconclusive"
    assert budget[0].margin == -1.0 and "--max-sim-steps" in budget[0].message
    assert over.simulation is None and over.verdict == "inconclusive"
    within = certify(d, max_sim_steps=simulation_steps(d))
    assert within.simulation is not None
    assert not any(c.id == "sim.budget" for c in within.checks)
