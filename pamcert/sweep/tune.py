"""Gain tuning: the best certified design for an objective, on a few axes.

:func:`tune` runs a coarse grid through the sweep engine (the same worker function, the same
Dask cluster, the same resumable dataset), then a local refinement from the best certified
grid point: a compass (pattern) search that moves along each axis by a step, keeps a move only
when the new point *certifies* and improves the objective (the verdict is a hard
constraint), and halves the step when no move helps. Each search round evaluates its 2·d
neighbours in parallel. The result is never worse than any certified grid point, because the
search starts from the best of them and accepts only improvements.

Axes are given by name: ``omega_c``/``omega_o`` (the bandwidths of docs/derivation.md §16,
searched on a log scale from a quarter to four times the base's, which for raw gains are those
that k1 and β1 imply: ω_c = √(k1 b0), ω_o = β1/3), or any dotted numeric design key (searched
from half to twice the base's value). :func:`write_tuned` writes the base file with the tuned
values and a comment block saying how they were found.

Examples
--------
>>> [m["a"] for m in compass_neighbours({"a": 1.0, "b": 2.0}, {"a": 0.5, "b": 1.0},
...                                     log={"a"})]
[1.64872, 0.606531, 1.0, 1.0]
>>> [m["b"] for m in compass_neighbours({"a": 1.0, "b": 2.0}, {"a": 0.5, "b": 1.0}, log={"a"})]
[2.0, 2.0, 3.0, 1.0]
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pamcert.design.loader import nominal_b0
from pamcert.sweep.objectives import OBJECTIVES, Objective, best_row, objective_value
from pamcert.sweep.spec import Axis

__all__ = ["TuneResult", "closest_failing", "compass_neighbours", "default_comment",
           "resolve_axes", "tune", "tuned_text"]

_ALIASES = {"omega_c": "gains.omega_c", "omega_o": "gains.omega_o"}
_UNITS = {"gains.omega_c": "rad/s", "gains.omega_o": "rad/s"}


@dataclasses.dataclass
class TuneResult:
    """What :func:`tune` found.

    ``best``: the best certified row (None: the certified region is empty on these axes);
    ``base_row``: the base design's row (same evaluation); ``closest``: without a certified
    point, the least violating one; ``grid_rows``, ``search_rows``: every row evaluated.
    """

    objective: Objective
    axes: tuple[Axis, ...]
    base_row: dict | None
    best: dict | None
    closest: dict | None
    grid_rows: list[dict]
    search_rows: list[dict]
    rounds: int
    elapsed_s: float
    base_values: dict = dataclasses.field(default_factory=dict)


def _base_value(design: Any, key: str) -> float:
    g = design.gains
    if key == "gains.omega_c":
        if g.omega_c is not None:
            return float(g.omega_c)
        p = design.plant
        return math.sqrt(max(float(g.k[0]) * nominal_b0(p.R, p.l, p.L0, p.b, p.m, p.k0, p.N),
                             1e-12))
    if key == "gains.omega_o":
        return float(g.omega_o) if g.omega_o is not None else float(g.beta[0]) / 3
    value = design.source.as_written.get(key)
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    simple = {"sampling.T": design.T, "mpc.horizon": design.mpc.horizon,
              "td.r": design.td.r, "constraints.u_max": design.constraints.u_max}
    if key in simple:
        return float(simple[key])
    raise ValueError(f"cannot tune {key}: not a number in the base design (tune omega_c, "
                     "omega_o or a numeric key such as mpc.horizon)")


def resolve_axes(design: Any, over: Sequence[str], grid: int,
                 ranges: Mapping[str, tuple[float, float]] | None = None) -> tuple[Axis, ...]:
    """The coarse grid's axes for the names in ``over`` (module docstring)."""
    axes = []
    for name in over:
        key = _ALIASES.get(name, name)
        lo_hi = (ranges or {}).get(name) or (ranges or {}).get(key)
        v = _base_value(design, key)
        log = key in _UNITS
        if lo_hi is None:
            lo_hi = (v / 4, v * 4) if log else (v / 2, v * 2)
        lo, hi = lo_hi
        if key == "mpc.horizon":
            vals = tuple(sorted({max(1, min(50, round(lo + (hi - lo) * i / max(grid - 1, 1))))
                                 for i in range(grid)}))
            axes.append(Axis(key=key, values=vals))
            continue
        if log:
            vals = tuple(_sig(math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * i
                                       / max(grid - 1, 1)), 4) for i in range(grid))
        else:
            vals = tuple(_sig(lo + (hi - lo) * i / max(grid - 1, 1), 4) for i in range(grid))
        axes.append(Axis(key=key, values=vals, scale="log" if log else "linear"))
    return tuple(axes)


def compass_neighbours(x: Mapping[str, float], step: Mapping[str, float],
                       log: set[str]) -> list[dict[str, float]]:
    """The 2·d compass moves of ``x``: ± step per key (multiplicative by e^step for log keys)."""
    out = []
    for k in x:
        for sign in (1, -1):
            y = dict(x)
            y[k] = _sig(x[k] * math.exp(sign * step[k]) if k in log else x[k] + sign * step[k])
            out.append(y)
    return out


def closest_failing(rows: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The not-certified row whose worst failing margin is least negative."""
    best, best_v = None, -math.inf
    for r in rows:
        if r.get("status") != "ok" or r.get("verdict") == "certified":
            continue
        ms = [v for k, v in r.items() if k.startswith("margin.") and isinstance(v, float)
              and r.get("check." + k[len("margin."):]) == "fail"]
        v = min(ms) if ms else -1e300
        if v > best_v:
            best, best_v = r, v
    return best


def _better(a: float | None, b: float | None, obj: Objective) -> bool:
    if a is None:
        return False
    if b is None:
        return True
    return a < b if obj.minimise else a > b


def tune(design: Any, run_points: Callable[[list[dict]], list[dict]], objective: str,
         over: Sequence[str] = ("omega_c", "omega_o"), *, grid: int = 7,
         ranges: Mapping[str, tuple[float, float]] | None = None, max_rounds: int = 12,
         min_step: float = 0.01, log: Callable[[str], None] | None = None) -> TuneResult:
    """Coarse grid, then compass search inside the certified region.

    Parameters
    ----------
    design : pamcert.Design
        The base design.
    run_points : callable
        ``run_points(points) -> rows``: evaluates override dicts (through the engine) and
        returns their rows, in any order.
    objective : {"room", "bound", "tracking", "smoothness"}
    over : sequence of str
        Axis names (``omega_c``, ``omega_o`` or dotted design keys).
    grid : int
        Coarse points per axis.
    max_rounds, min_step
        Search budget: rounds of 2·d evaluations; stop when every step (log-units for the
        bandwidths, fraction of the range otherwise) is below ``min_step``.
    """
    t0 = time.perf_counter()
    obj = OBJECTIVES[objective]
    say = log or (lambda s: None)
    axes = resolve_axes(design, over, grid, ranges)
    keys = [a.key for a in axes]
    logkeys = {a.key for a in axes if a.scale == "log"}
    import itertools

    points = [dict(zip(keys, combo, strict=True))
              for combo in itertools.product(*(a.values for a in axes))]
    base_point: dict[str, float] = {}
    rows = run_points([base_point, *points])
    key_of = _key_function(keys)
    by_key = {key_of(r): r for r in rows}
    base_row = by_key.get(key_of({}))
    grid_rows = [by_key[key_of(p)] for p in points if key_of(p) in by_key]
    inside = all(float(a.values[0]) <= _base_value(design, a.key) <= float(a.values[-1])
                 for a in axes)  # the base competes only when it lies in the searched box
    candidates = grid_rows + ([base_row] if base_row is not None and inside else [])
    best = best_row(candidates, obj)
    say(f"coarse grid: {len(points)} points, "
        f"{sum(r.get('verdict') == 'certified' for r in grid_rows)} certified")
    search_rows: list[dict] = []
    rounds = 0
    if best is not None and not (best is base_row and not keys):
        x = {k: _num(best, k, base_point, design) for k in keys}
        step = {}
        for a in axes:
            vals = [float(v) for v in a.values]
            if a.key in logkeys:
                step[a.key] = (math.log(vals[-1]) - math.log(vals[0])) / max(len(vals) - 1, 1) / 2
            else:
                step[a.key] = (vals[-1] - vals[0]) / max(len(vals) - 1, 1) / 2
        span = {a.key: (1.0 if a.key in logkeys else
                        max(abs(float(a.values[-1]) - float(a.values[0])), 1e-12)) for a in axes}
        best_v = objective_value(best, obj)
        integer = {k for k in keys if k == "mpc.horizon"}
        while rounds < max_rounds and any(step[k] / span[k] >= min_step for k in keys):
            rounds += 1
            moves = compass_neighbours(x, step, logkeys)
            for m in moves:
                for k in integer:
                    m[k] = max(1, round(m[k]))
            new = run_points(moves)
            search_rows += new
            improved = None
            for r in new:
                v = objective_value(r, obj)
                if r.get("verdict") == "certified" and _better(v, best_v, obj):
                    improved, best_v = r, v
            if improved is not None:
                best = improved
                x = {k: float(improved[k]) for k in keys}
                say(f"round {rounds}: {obj.name} {best_v:.6g} {obj.unit} at "
                    + ", ".join(f"{k} = {x[k]:.6g}" for k in keys))
            else:
                step = {k: s / 2 for k, s in step.items()}
    closest = None if best is not None else closest_failing(grid_rows)
    return TuneResult(objective=obj, axes=axes, base_row=base_row, best=best, closest=closest,
                      grid_rows=grid_rows, search_rows=search_rows, rounds=rounds,
                      elapsed_s=time.perf_counter() - t0,
                      base_values={k: _base_value(design, k) for k in keys})


def _num(row: Mapping[str, Any], key: str, base_point: Mapping[str, Any], design: Any) -> float:
    v = row.get(key)
    return float(v) if isinstance(v, int | float) else _base_value(design, key)


def _key_function(keys: Sequence[str]) -> Callable[[Mapping[str, Any]], tuple]:
    def key_of(r: Mapping[str, Any]) -> tuple:
        return tuple(None if r.get(k) is None else round(float(r[k]), 9) for k in keys)
    return key_of


def _sig(x: float, digits: int = 6) -> float:
    """``x`` rounded to ``digits`` significant digits: the values a tuned file can show."""
    return float(f"{x:.{digits}g}")


def _toml_value(key: str, value: float) -> str:
    # repr: the shortest text that reads back as exactly the evaluated value
    if key in _UNITS:
        return f'"{value!r} {_UNITS[key]}"'
    if key == "mpc.horizon":
        return str(int(value))
    return repr(float(value))


def tuned_text(base_text: str, key_lines: Mapping[str, int], values: Mapping[str, float],
               comment: Sequence[str]) -> str:
    """The base file's text with ``values`` set and ``comment`` lines on top.

    A key's line is replaced (its trailing comment is dropped, the value changed); setting a
    bandwidth replaces the line of the raw gains it stands for (``k`` for ``omega_c``, ``beta``
    for ``omega_o``); a key the file does not have is added under its table's header.

    Examples
    --------
    >>> text = "[gains]\\nk = [1, 2]   # raw\\nbeta = [1, 2, 3]\\n"
    >>> print(tuned_text(text, {"gains": 1, "gains.k": 2, "gains.beta": 3},
    ...                  {"gains.omega_c": 12.5}, ["tuned"]), end="")
    # tuned
    [gains]
    omega_c = "12.5 rad/s"
    beta = [1, 2, 3]
    """
    from pamcert.sweep.points import GAIN_FORMS

    lines = base_text.split("\n")
    inserts: dict[int, list[str]] = {}
    for key, value in values.items():
        section, _, leaf = key.rpartition(".")
        new = f"{leaf} = {_toml_value(key, value)}"
        line = key_lines.get(key) or key_lines.get(GAIN_FORMS.get(key, ""))
        if line:
            old = lines[line - 1]
            leaves = {leaf, GAIN_FORMS.get(key, "").rpartition(".")[2]} - {""}
            m = re.match(r"\s*([A-Za-z0-9_]+)\s*=(.*)$", old)
            if m is None or m.group(1) not in leaves:
                raise ValueError(f"line {line} of the base is not {key}: {old!r}")
            if "[" in m.group(2) and "]" not in m.group(2):
                raise ValueError(f"{key} spans several lines in the base file; edit it by hand")
            lines[line - 1] = new
            continue
        head = key_lines.get(section)
        if head is None:
            raise ValueError(f"the base file has no [{section}] table for {key}")
        inserts.setdefault(head, []).append(new)
    for head in sorted(inserts, reverse=True):
        lines[head:head] = inserts[head]
    return "\n".join([f"# {c}" if c else "#" for c in comment] + lines)


def default_comment(result: TuneResult, base_path: str | Path, over: Sequence[str],
                    when: str | None = None) -> list[str]:
    """The comment block of a tuned file: how it was found."""
    obj = result.objective
    when = when or time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    bv = objective_value(result.base_row, obj) if result.base_row else None
    nv = objective_value(result.best, obj) if result.best else None
    n_cert = sum(r.get("verdict") == "certified" for r in result.grid_rows)
    grid = " x ".join(str(len(a.values)) for a in result.axes)
    out = [f"Tuned by `pamcert tune {base_path} --objective {obj.name} --over "
           f"{','.join(over)}` ({when}).",
           f"Objective: {obj.label} [{obj.unit}], {'smaller' if obj.minimise else 'larger'} "
           "is better; the verdict is a hard constraint.",
           f"Coarse grid {grid} ({len(result.grid_rows)} points, {n_cert} certified), then "
           f"{result.rounds} rounds of compass search ({len(result.search_rows)} points).",
           f"Objective: base {bv:.6g} -> tuned {nv:.6g} {obj.unit}." if bv is not None
           and nv is not None else "Objective: base n/a."]
    for a in result.axes:
        b = result.base_values.get(a.key)
        t = result.best.get(a.key) if result.best else None
        out.append(f"  {a.key}: {a.values[0]:.6g} .. {a.values[-1]:.6g} searched; tuned "
                   + (f"{float(t):.6g}" if t is not None else "= base")
                   + (f" (base {b:.6g})" if b is not None else ""))
    out.append("")
    return out
