"""The simulation layer: plant, tracking differentiator, controllers, the MPC QP, the run loop,
metrics, the scenario cross-checks and Monte Carlo."""
