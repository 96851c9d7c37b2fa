"""Shared test fixtures: designs built directly (no design file), examples folder."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pamcert.design.types import (
    CertificateSettings,
    Constraints,
    Design,
    Gains,
    MPCSettings,
    Plant,
    Requirements,
    TrackingDifferentiator,
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
DEG = math.pi / 180
# the certificate part of the shipped certified example, without its (slow) scenarios
CERTIFIED_CORE = (EXAMPLES / "certified.toml").read_text().split("[[scenario]]")[0]

PAPER_PLANT = Plant(R=0.1, l=0.3, L0=0.3, b=0.3, p0=1000.0, m=1.0, g=9.8, k0=100.0, N=8)
GAINS = {
    "table1": ((100.0, 30.0), (300.0, 7000.0, 1750.0)),
    "table2": ((70.0, 10.0), (150.0, 550.0, 100.0)),
    "table3": ((130.0, 10.0), (150.0, 550.0, 100.0)),
    "fast": ((2217.0, 422.0), (90.0, 2700.0, 27000.0)),
}


def make_design(gains: str | tuple = "table2", *, T: float = 0.01, horizon: int = 5,
                formulation: str = "sound", neglect: tuple[str, ...] | None = None,
                l_weight: float = 0.5, **constraint_overrides) -> Design:
    """A design with the paper's plant and Table 1 bounds (read in degrees).

    ``l_weight`` is the weight of the RH-ESO decisions l in R (the c weight stays 0.5): the
    certified examples use 50, because with 0.5 the real sampled loop of the "fast" gains has
    the mode z = −1.31 (``sampled.stability`` fails; u alternates every sample on the arm).

    Without ``dw_max`` Δd is neglected as in the paper, and (unless ``neglect`` says
    otherwise) the design accepts that neglect, as the paper examples do.
    """
    k, beta = GAINS[gains] if isinstance(gains, str) else gains
    c = {
        "s1_max": 15 * DEG, "s2_max": 30 * DEG, "u_max": 1000.0, "w_max": 10.0,
        "r_max": (20 * DEG, 50 * DEG), "eps_max": (1 * DEG, 10 * DEG, 100 * DEG),
        "dw_max": None,
    }
    c.update(constraint_overrides)
    return Design(
        name=f"test-{gains}", description="", plant=PAPER_PLANT, T=T,
        constraints=Constraints(**c),
        gains=Gains(k=np.array(k), beta=np.array(beta)),
        td=TrackingDifferentiator(r=100 * DEG, h0=T),
        mpc=MPCSettings(horizon=horizon, Q=np.eye(8), R=np.diag([0.5, *[l_weight] * 3]),
                        formulation=formulation),
        requirements=Requirements(),
        certificate=CertificateSettings(
            neglect=(("dw",) if c["dw_max"] is None else ()) if neglect is None else neglect),
    )


@pytest.fixture
def design_factory():
    return make_design


@pytest.fixture(scope="session")
def sampled_k200(tmp_path_factory):
    """(design, result, polytope O_s) of the certified example with k2 = 200, where both
    sampled local checks are proved in the direct form (tests/_sampled.py)."""
    from _sampled import k200_case

    return k200_case(tmp_path_factory.mktemp("k200"))


@pytest.fixture(scope="session")
def sampled_shipped():
    """(design, result, polytope) of examples/certified.toml: its settled level is proved in
    the increment form only (tests/_sampled.py)."""
    from _sampled import shipped_case

    return shipped_case()
