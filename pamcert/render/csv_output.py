"""Trajectory CSV of one simulated run (``pamcert simulate --out DIR``).

One row per sampling instant t_i = iT, SI units with angles in radians; every column name
ends with its unit (``_rad``, ``_rad_s`` = rad/s, ``_rad_s2`` = rad/s², ``_rad_s3`` =
rad/s³, ``_1`` = dimensionless: the valve command u, the MPC's c, the cost J*). The
l decisions enter the ESO (9)–(11) as ŝ_k += T l_k, so l1, l2, l3 carry the units of the
rates of ŝ1, ŝ2, ŝ3. Values that do not exist for a controller (estimates of the PD
baseline, J* of the baselines) are empty cells; the QP status column is empty for the
baselines.
"""

from __future__ import annotations

import csv
import io
import math

__all__ = [
    "COLUMNS",
    "trajectory_csv",
]

COLUMNS: tuple[tuple[str, str, int | None], ...] = (
    # (column name, Run attribute, index into a 2-D array or None)
    ("time_s", "t", None),
    ("reference_rad", "reference", None),
    ("v1_rad", "v1", None),
    ("v2_rad_s", "v2", None),
    ("theta_rad", "theta", None),
    ("omega_rad_s", "omega", None),
    ("s1_hat_rad", "s_hat", 0),
    ("s2_hat_rad_s", "s_hat", 1),
    ("s3_hat_rad_s2", "s_hat", 2),
    ("eps1_rad", "eps", 0),
    ("eps2_rad_s", "eps", 1),
    ("eps3_rad_s2", "eps", 2),
    ("r1_rad", "r", 0),
    ("r2_rad_s", "r", 1),
    ("u_1", "u", None),
    ("u_applied_1", "u_applied", None),
    ("c_1", "c", None),
    ("l1_rad_s", "l", 0),
    ("l2_rad_s2", "l", 1),
    ("l3_rad_s3", "l", 2),
    ("J_star_1", "J_star", None),
    ("qp_status", "qp_status", None),
)


def _cell(x) -> str:
    if isinstance(x, str):
        return x
    x = float(x)
    if not math.isfinite(x):
        return ""
    return repr(x)


def _column(a) -> list[str]:
    """The cells of one column (numeric columns converted in one pass)."""
    if a.dtype.kind in "fiub":
        isfinite = math.isfinite
        return [repr(x) if isfinite(x) else "" for x in a.astype(float).tolist()]
    return [_cell(x) for x in a.tolist()]


def trajectory_csv(run) -> str:
    """The trajectories of ``run`` (:class:`pamcert.simulation.run.Run`) as CSV text.

    Columns: time, reference, TD (v1, v2), θ, θ', the estimates ŝ1..ŝ3, the true ESO errors
    ε1..ε3, r1, r2, u (commanded) and u applied (saturated), c, l1..l3, J* and the QP status.

    Raises
    ------
    ValueError
        The run was made without trajectories (``keep_trajectories=False``).
    """
    if run.t is None:
        raise ValueError(f"run {run.scenario}/{run.controller} has no trajectories")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c[0] for c in COLUMNS])
    cols = []
    for _, attr, idx in COLUMNS:
        a = getattr(run, attr)
        cols.append(_column(a if idx is None else a[:, idx]))
    w.writerows(zip(*cols, strict=True))
    return buf.getvalue()
