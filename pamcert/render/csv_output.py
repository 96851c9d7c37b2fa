"""Trajectory CSV of one simulated run (``pamcert simulate --out DIR``).

One row per sampling instant t_i = iT, SI units with angles in radians (the column names carry
the unit). Values that do not exist for a controller (estimates of the PD baseline, J* of the
baselines) are empty cells; the QP status column is empty for the baselines.
"""

from __future__ import annotations

import csv
import io
import math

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
    ("u", "u", None),
    ("u_applied", "u_applied", None),
    ("c", "c", None),
    ("l1", "l", 0),
    ("l2", "l", 1),
    ("l3", "l", 2),
    ("J_star", "J_star", None),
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
    if getattr(run, "t", None) is None:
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
