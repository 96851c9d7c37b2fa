"""Shared helpers of the certificate-stage tests (tightening, terminal sets, ultimate bound).

Designs come from :func:`conftest.make_design` (the paper's plant, Table 1 bounds in degrees);
the Lyapunov matrix P is the discrete Lyapunov solution with (1 + 1e-4) Q (docs/derivation.md §5),
which is
what the LMI stage certifies for these designs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from conftest import DEG, make_design

from pamcert.certificate.tightening import Tightening, tighten
from pamcert.design.types import Design
from pamcert.model import Model, build_model

__all__ = ["DEG", "Stages", "lyapunov_P", "make_design", "stages"]


def lyapunov_P(A: np.ndarray, Q: np.ndarray, delta: float = 1e-4) -> np.ndarray:
    """P solving Aᵀ P A − P + (1 + δ) Q = 0, symmetrized."""
    import warnings

    from scipy.linalg import LinAlgWarning, solve_discrete_lyapunov

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)  # cond(P) ~ 1e10 is expected here
        P = solve_discrete_lyapunov(A.T, (1 + delta) * Q)
    return (P + P.T) / 2


@dataclass(frozen=True)
class Stages:
    design: Design
    model: Model
    sound: Tightening
    paper: Tightening


def stages(design: Design) -> Stages:
    """Model and both tightenings of a design."""
    model = build_model(design)
    sound, _ = tighten(design, model, formulation="sound")
    paper, _ = tighten(design, model, formulation="paper")
    return Stages(design, model, sound, paper)
