"""Compare two designs and their certification results (``pamcert diff``).

Pure functions of two :class:`~pamcert.result.CertificationResult` objects: which parameters
changed (as written in the files, with their units) and, per check, status and margin before
→ after.

Regression rule
---------------
A check ``c`` regresses from BASE to HEAD when

1. it passed in BASE and does not pass in HEAD (fail, inconclusive, warn, skip, or no longer
   run at all), or
2. it passes in both, its BASE margin ``m0`` is positive and its relative margin drop
   ``(m0 − m1) / |m0|`` exceeds ``max_margin_drop`` (default 0.5: the margin more than
   halved), or
3. it is new in HEAD (not run for BASE) and fails or is inconclusive, or
4. it warned in BASE and fails or is inconclusive in HEAD (a warning that turned into a
   failure: the change made it decide against certification).

A margin change inside the margin's numerical noise (:func:`margin_noise`) is no change: it
is neither an improvement, nor a drop, nor a regression.

``pamcert diff`` exits 1 when any check regresses, else 0. Checks that were not passing in
BASE cannot regress by rule 1 or 2: a design that was not certified and still is not is not
made worse by a change that does not touch what passed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pamcert.checks import Check
from pamcert.design.types import Design
from pamcert.formatting import format_value, written_values
from pamcert.jsonutil import jsonable
from pamcert.result import RESULT_SCHEMA, CertificationResult

__all__ = ["DEFAULT_MAX_MARGIN_DROP", "CheckChange", "DesignDiff", "ParameterChange",
           "changed_parameters", "compare", "compare_checks", "diff_results",
           "margin_noise", "relative_margin_drop", "typed_values"]

#: Default of ``--max-margin-drop``: a passing margin may shrink by at most half.
DEFAULT_MAX_MARGIN_DROP = 0.5


@dataclass(frozen=True)
class ParameterChange:
    """One design-file key whose value differs, as written (None: the key is absent)."""

    key: str
    old: Any
    new: Any
    line: int | None = None  # line of the key in HEAD (or BASE when removed)

    @property
    def kind(self) -> str:
        """``"added"``, ``"removed"`` or ``"changed"``."""
        if self.old is None:
            return "added"
        if self.new is None:
            return "removed"
        return "changed"

    def describe(self) -> str:
        """``key: old -> new`` with TOML-style values.

        Examples
        --------
        >>> ParameterChange("constraints.s2_max", "30 deg/s", "40 deg/s").describe()
        'constraints.s2_max: "30 deg/s" -> "40 deg/s"'
        >>> ParameterChange("gains.k", [70, 10], [80.5, 10]).describe()
        'gains.k: [70, 10] -> [80.5, 10]'
        """
        return f"{self.key}: {format_value(self.old)} -> {format_value(self.new)}"

    def to_dict(self) -> dict:
        return jsonable({"key": self.key, "kind": self.kind, "old": self.old, "new": self.new,
                         "line": self.line})


@dataclass(frozen=True)
class CheckChange:
    """One check before (BASE) and after (HEAD). ``None`` status: the check did not run."""

    id: str
    old_status: str | None
    new_status: str | None
    old_margin: float | None
    new_margin: float | None
    regression: bool
    reason: str  # why it regressed (or improved); "" when nothing changed
    key: str | None = None
    within_noise: bool = False  # the margins differ by no more than their numerical noise

    @property
    def relative_drop(self) -> float | None:
        """(m0 − m1)/|m0| (see :func:`relative_margin_drop`); 0 within the noise."""
        if self.within_noise:
            return 0.0
        return relative_margin_drop(self.old_margin, self.new_margin)

    @property
    def change(self) -> str:
        """``"regressed"``, ``"improved"``, ``"changed"``, ``"new"``, ``"gone"`` or ``"same"``."""
        if self.regression:
            return "regressed"
        if self.old_status is None:
            return "new"
        if self.new_status is None:
            return "gone"
        if self.old_status != "pass" and self.new_status == "pass":
            return "improved"
        if self.old_status != self.new_status:
            return "changed"
        if self.old_margin is not None and self.new_margin is not None \
                and not self.within_noise:
            if self.new_margin > self.old_margin:
                return "improved"
            if self.new_margin < self.old_margin:
                return "changed"
        return "same"

    def to_dict(self) -> dict:
        return jsonable({
            "id": self.id, "key": self.key, "change": self.change,
            "regression": self.regression, "reason": self.reason,
            "before": {"status": self.old_status, "margin": self.old_margin},
            "after": {"status": self.new_status, "margin": self.new_margin},
            "relative_margin_drop": self.relative_drop,
            "within_noise": self.within_noise,
        })


@dataclass(frozen=True)
class DesignDiff:
    """Everything ``pamcert diff`` reports for one pair of designs."""

    base: CertificationResult
    head: CertificationResult
    parameters: tuple[ParameterChange, ...]
    checks: tuple[CheckChange, ...]
    max_margin_drop: float

    @property
    def regressions(self) -> list[CheckChange]:
        return [c for c in self.checks if c.regression]

    def to_dict(self) -> dict:
        """JSON form: ``{"schema": RESULT_SCHEMA, "kind": "diff", "base", "head", "parameters",
        "checks", "regression", "max_margin_drop"}``."""

        def side(r: CertificationResult) -> dict:
            s = r.design.source
            return {"name": r.design.name, "path": s.path, "sha256": s.sha256,
                    "verdict": r.verdict, "simulated": r.simulated}

        return jsonable({
            "schema": RESULT_SCHEMA, "kind": "diff",
            "base": side(self.base), "head": side(self.head),
            "max_margin_drop": self.max_margin_drop,
            "regression": bool(self.regressions),
            "parameters": [p.to_dict() for p in self.parameters],
            "checks": [c.to_dict() for c in self.checks],
        })


def _written(design: Design) -> dict[str, Any]:
    """Key → value as written, arrays once (a design built in memory: its SI values)."""
    return written_values(design.source.as_written) or typed_values(design)


def typed_values(design: Design) -> dict[str, Any]:
    """Key → SI value of a design built in memory (no file, so nothing "as written")."""
    import dataclasses

    import numpy as np

    out: dict[str, Any] = {"design.name": design.name, "sampling.T": design.T}
    sections = {"plant": design.plant, "constraints": design.constraints,
                "gains": design.gains, "td": design.td, "mpc": design.mpc,
                "requirements": design.requirements}
    for section, obj in sections.items():
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            out[f"{section}.{f.name}"] = v
    return {k: v for k, v in out.items() if v is not None}


def changed_parameters(base: Design, head: Design) -> list[ParameterChange]:
    """The keys whose value as written differs, in HEAD's file order (removed keys last).

    A value written differently but meaning the same (``"0.5 s"`` → ``0.5``) counts as a
    change: the diff is of the files as a reviewer reads them.
    """
    old, new = _written(base), _written(head)
    keys = list(new) + [k for k in old if k not in new]
    out = []
    for key in keys:
        a, b = old.get(key), new.get(key)
        if a == b and type(a) is type(b):
            continue
        line = (head.source if key in new else base.source).line_of(key)
        out.append(ParameterChange(key, a, b, line))
    order = {k: i for i, k in enumerate(keys)}
    out.sort(key=lambda p: (p.new is None, p.line if p.line is not None else math.inf,
                            order[p.key]))
    return out


def relative_margin_drop(old: float | None, new: float | None) -> float | None:
    """(m0 − m1)/|m0|: the fraction of a positive margin lost (None if not comparable).

    Examples
    --------
    >>> relative_margin_drop(0.02, 0.005)
    0.75
    >>> relative_margin_drop(0.02, 0.04)
    -1.0
    >>> relative_margin_drop(-0.1, -0.2) is None, relative_margin_drop(None, 1.0) is None
    (True, True)
    """
    if old is None or new is None or not math.isfinite(old) or not math.isfinite(new):
        return None
    if old <= 0:
        return None
    return (old - new) / abs(old)


_EPS = 2.220446049250313e-16  # float64 machine epsilon

#: relative noise of a simulated margin: the QP solver's tolerance (DAQP and Clarabel solve to
#: about 1e-9 relative), which moves the trajectory and so the margins computed from it
SIM_MARGIN_REL_NOISE = 1e-9


def margin_noise(result: CertificationResult, check: Check) -> float:
    """The absolute numerical noise of ``check``'s margin in ``result``: two runs whose
    margins differ by less are the same to the precision the margin is computed with.

    * ``lmi.*``: the margin is λmin(S)/λmax(P) with S = P − AᵀPA − Q formed in floating
      point. Forming S from P (n = 8) commits an error of at most n·eps·(|A|ᵀ|P||A| + |P|)
      entrywise (the standard bound for a matrix product), so λmin(S)/λmax(P) is known to
      n·eps·‖|A|ᵀ|P||A| + |P|‖₂/λmax(P) (in units of λmin(P): that times cond(P)). With
      the result's P (otherwise the normwise n·eps·(1 + ‖A‖²)). The certified example: a
      margin 3.4e-14 with a noise of 4.5e-15, so a change by 0.4 % is no change.
    * ``sim.*``: relative :data:`SIM_MARGIN_REL_NOISE` of the margin (the QP tolerance).
    * the others: relative 64·eps of the margin (a few dozen operations on O(1) numbers).
    """
    m = check.margin
    scale = 0.0 if m is None or not math.isfinite(m) else abs(m)
    if check.stage == "lmi":
        import numpy as np

        A = np.asarray(result.model.loop.A, dtype=float)
        n = A.shape[0]
        lmi = result.lmi
        if lmi is not None and getattr(lmi, "P", None) is not None:
            P = np.abs(np.asarray(lmi.P, dtype=float))
            bound = np.linalg.norm(np.abs(A).T @ P @ np.abs(A) + P, 2)
            return n * _EPS * float(bound) / float(lmi.lambda_max_P)
        return n * _EPS * (1.0 + float(np.linalg.norm(A, 2)) ** 2)
    if check.stage == "sim":
        return SIM_MARGIN_REL_NOISE * scale
    return 64 * _EPS * scale


def _percent(fraction: float) -> str:
    """``0.734 -> '73%'``, ``2.65 -> '265%'``, ``1.2e-5 -> '0.0012%'``."""
    p = 100 * fraction
    return f"{p:.0f}%" if p >= 10 else f"{p:.2g}%"


def compare_checks(base: Sequence[Check], head: Sequence[Check], *,
                   max_margin_drop: float = DEFAULT_MAX_MARGIN_DROP,
                   noise: Mapping[str, float] | None = None) -> list[CheckChange]:
    """Pair the checks of BASE and HEAD by id and apply the regression rule (module doc).

    Parameters
    ----------
    base, head : sequence of Check
    max_margin_drop : float
        Largest tolerated relative drop of a passing margin, ``>= 0``.
    noise : mapping of check id to float, optional
        Absolute numerical noise of each margin (:func:`margin_noise`); a margin that moved by
        no more is reported unchanged. Default: no noise (every difference counts).

    Returns
    -------
    list of CheckChange
        BASE's order, then the checks new in HEAD.
    """
    if not max_margin_drop >= 0:
        raise ValueError(f"max_margin_drop must be >= 0, got {max_margin_drop!r}")
    old: Mapping[str, Check] = {c.id: c for c in base}
    new: Mapping[str, Check] = {c.id: c for c in head}
    ids = list(old) + [i for i in new if i not in old]
    out = []
    for cid in ids:
        a, b = old.get(cid), new.get(cid)
        m0 = None if a is None else a.margin
        m1 = None if b is None else b.margin
        s0 = None if a is None else a.status
        s1 = None if b is None else b.status
        regression, reason = False, ""
        tol = 0.0 if noise is None else float(noise.get(cid, 0.0))
        same = (m0 is not None and m1 is not None and math.isfinite(m0) and math.isfinite(m1)
                and m1 != m0 and abs(m1 - m0) <= tol)
        shown = m1
        if same:
            m1 = m0  # the same margin to its precision: no change to report
        if s0 == "pass" and s1 != "pass":
            regression = True
            reason = ("no longer passes: pass -> " + s1 if s1 is not None
                      else "no longer checked (passed in BASE)")
        elif s0 == "pass" and s1 == "pass":
            drop = relative_margin_drop(m0, m1)
            if drop is not None and drop > max_margin_drop:
                regression = True
                reason = (f"margin dropped by {_percent(drop)} ({m0:+.3g} -> {m1:+.3g}), "
                          f"more than the {100 * max_margin_drop:.0f}% allowed "
                          f"(--max-margin-drop {max_margin_drop:g})")
            elif drop is not None and drop != 0:
                reason = f"margin {'fell' if drop > 0 else 'rose'} by {_percent(abs(drop))}"
        elif s0 is None and s1 in ("fail", "inconclusive"):
            regression = True
            reason = f"new check, {s1}"
        elif s0 == "warn" and s1 in ("fail", "inconclusive"):
            regression = True
            reason = f"a warning now decides against certification: warn -> {s1}"
        elif s0 != s1:
            reason = f"{s0 or 'not run'} -> {s1 or 'not run'}"
        key = (b or a).key if (b or a) is not None else None
        if same:
            reason = reason or "within numerical noise"
        out.append(CheckChange(cid, s0, s1, m0, shown, regression, reason, key, same))
    return out


def _noise(base: CertificationResult, head: CertificationResult) -> dict[str, float]:
    """Per check id, the larger of the BASE and HEAD margin noises."""
    out: dict[str, float] = {}
    for r in (base, head):
        for c in r.checks:
            try:
                v = margin_noise(r, c)
            except (AttributeError, ValueError):  # a result without a model
                v = 0.0
            out[c.id] = max(out.get(c.id, 0.0), v)
    return out


def diff_results(base: CertificationResult, head: CertificationResult, *,
                 max_margin_drop: float = DEFAULT_MAX_MARGIN_DROP) -> DesignDiff:
    """Compare two results: changed parameters and every check before → after."""
    return DesignDiff(
        base=base, head=head,
        parameters=tuple(changed_parameters(base.design, head.design)),
        checks=tuple(compare_checks(base.checks, head.checks,
                                    max_margin_drop=max_margin_drop,
                                    noise=_noise(base, head))),
        max_margin_drop=float(max_margin_drop),
    )


def compare(base: Any, head: Any, *, max_margin_drop: float = DEFAULT_MAX_MARGIN_DROP,
            **certify_options: Any) -> DesignDiff:
    """What a change did: BASE and HEAD compared check by check (the regression rule above).

    Parameters
    ----------
    base, head : CertificationResult, Design or path
        Results are compared as they are; a design (or design-file path) is certified first
        with :func:`pamcert.certify` and ``certify_options`` (e.g. ``simulate=False``).
    max_margin_drop : float
        Largest tolerated relative drop of a passing margin.

    Examples
    --------
    >>> import pamcert
    >>> d = pamcert.compare("examples/paper_table2.toml", "examples/certified.toml",
    ...                     simulate=False)                                    # doctest: +SKIP
    >>> d.regressions, len(d.parameters) > 0                                   # doctest: +SKIP
    ([], True)
    """
    from pamcert.pipeline import certify

    def result_of(x: Any) -> CertificationResult:
        return x if isinstance(x, CertificationResult) else certify(x, **certify_options)

    return diff_results(result_of(base), result_of(head), max_margin_drop=max_margin_drop)
