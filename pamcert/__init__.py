"""pamcert: design verification and LMI certification for the RH-ESO + MPC controller.

The controller is the one of Xu et al., "Model Predictive Control for Pneumatic Manipulator
via Receding-Horizon-Based Extended State Observers", Actuators 2025, 14(7), 343.
The mathematics pamcert certifies is re-derived in ``shared/spec/MATH.md``.
"""

__version__ = "0.1.0"
