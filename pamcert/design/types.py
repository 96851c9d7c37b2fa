"""The typed, validated design: every quantity in SI units, angles in radians.

A :class:`Design` is what :func:`pamcert.design.loader.load_design` returns and what every later
stage consumes. It is immutable; numpy arrays are read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np


def _frozen(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Plant:
    """Plant parameters of eq. (1) (MATH.md §1), SI."""

    R: float  # moment arm R̃ [m]
    l: float  # noqa: E741 - driving-link length l̃ [m], the paper's name
    L0: float  # PAM rest length [m]
    b: float  # rayon length [m]
    p0: float  # preload pressure [Pa]
    m: float  # mass [kg]
    g: float  # gravity [m/s²]
    k0: float  # valve gain [-]
    N: int  # fibre turns [-]


@dataclass(frozen=True)
class Constraints:
    """Constraint bounds (MATH.md §1, §6), SI/radians."""

    s1_max: float  # |θ| bound [rad]
    s2_max: float  # |θ'| bound [rad/s]
    u_max: float  # |u| bound [-]
    w_max: float | None  # w̄d [rad/s²]; None: derived from the model (MATH.md §1)
    r_max: np.ndarray  # (r̄1 [rad], r̄2 [rad/s])
    eps_max: np.ndarray  # (hε1 [rad], hε2 [rad/s], hε3 [rad/s²])
    dw_max: float | None  # bound on |Δd| [rad/s³]; None: Δd neglected (correction 2)

    def __post_init__(self) -> None:
        object.__setattr__(self, "r_max", _frozen(self.r_max))
        object.__setattr__(self, "eps_max", _frozen(self.eps_max))


@dataclass(frozen=True)
class Gains:
    """Candidate gains: tracking k = (k1, k2), ESO β = (β1, β2, β3), SI."""

    k: np.ndarray
    beta: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "k", _frozen(self.k))
        object.__setattr__(self, "beta", _frozen(self.beta))


@dataclass(frozen=True)
class TrackingDifferentiator:
    """Han's TD (MATH.md §10): speed r_s [rad/s²] and filter step h0 [s]."""

    r: float
    h0: float


@dataclass(frozen=True)
class MPCSettings:
    """MPC settings (MATH.md §9): horizon Ts, weights Q (8×8) and R (4×4)."""

    horizon: int
    Q: np.ndarray
    R: np.ndarray
    formulation: Literal["sound", "paper"] = "sound"
    initial_state: Literal["reconstructed", "oracle"] = "reconstructed"

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _frozen(self.Q))
        object.__setattr__(self, "R", _frozen(self.R))


@dataclass(frozen=True)
class Requirements:
    """Optional performance requirements."""

    tracking_error_max: float | None = None  # [rad]
    settle_time: float | None = None  # [s]


@dataclass(frozen=True)
class Source:
    """Where a design came from: path, sha256 of the bytes, and a key → line map."""

    path: str
    sha256: str
    key_lines: dict[str, int] = field(default_factory=dict)
    as_written: dict[str, Any] = field(default_factory=dict)

    def line_of(self, key: str | None) -> int | None:
        """Line of ``key`` in the file, or of its nearest parent table; None if unknown."""
        while key:
            if key in self.key_lines:
                return self.key_lines[key]
            key = key.rpartition(".")[0]
        return None


@dataclass(frozen=True)
class Design:
    """A validated design file (schema 1)."""

    name: str
    description: str
    plant: Plant
    T: float  # sampling period [s]
    constraints: Constraints
    gains: Gains
    td: TrackingDifferentiator
    mpc: MPCSettings
    requirements: Requirements
    scenarios: tuple[Any, ...] = ()
    monte_carlo: Any = None
    source: Source = field(default_factory=lambda: Source(path="<memory>", sha256=""))
    warnings: tuple[str, ...] = ()
