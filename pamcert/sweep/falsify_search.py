"""The falsifier's search: derivative-free minimisation of a batch objective over [0, 1]^n.

The search space is split into arms, one per reference shape and plant (:func:`shape_arms`), so
no coordinate is categorical and each arm searches only the coordinates its scenarios use.

Optimiser (``cma``, the default): a Latin hypercube in every arm
(:class:`scipy.stats.qmc.LatinHypercube`), then CMA-ES (the ``cma`` package, N. Hansen's
reference implementation) in every arm from its best sample, one generation of every live arm
per batch, a stopped strategy restarted from the arm's next-best sample; the worse half of the
arms is dropped each time another share of the budget is spent (successive halving).
``benchmarks/bench_falsify.py`` measures it against the others on the same evaluations.

Also available: ``shapes``, the same arms and halving with a pattern search (poll ± h along a
random orthonormal basis, move on improvement, halve h otherwise) in place of CMA-ES; scipy's
differential evolution (``de``, over the whole cube with the categorical coordinates, deferred
updating so that a generation is one batch). The baseline is Monte Carlo (``mc``, uniform x).

Nothing here knows what a point means: :func:`search` hands batches of points to a
``map_points`` callable (:mod:`pamcert.sweep.falsify` decodes and simulates them) and reads
back each row's ``inside``, ``objective`` and ``failed``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pamcert.sweep.falsify import SearchSpace

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "SearchResult",
    "import_cma",
    "population_size",
    "search",
    "shape_arms",
]

#: The search methods of :func:`search`.
METHODS = ("cma", "shapes", "de", "mc")
#: The falsifier's search method; measured against the others in
#: ``benchmarks/bench_falsify.py``.
DEFAULT_METHOD = "cma"


def import_cma() -> Any:
    """The ``cma`` package (CMA-ES), or an ImportError that says how to get it."""
    try:
        import cma
    except ImportError as exc:  # a dependency, so only a broken environment lands here
        raise ImportError("method 'cma' needs the package cma, a dependency of pamcert "
                          "(pip install cma); method 'shapes' needs nothing beyond scipy"
                          ) from exc
    return cma


@dataclasses.dataclass
class SearchResult:
    """Rows of one method's evaluations in order (``eval`` 0, 1, …) and how it ended."""

    method: str
    rows: list[dict]
    stopped: str  # "found", "budget", "time"
    elapsed_s: float

    @property
    def first_violation(self) -> int | None:
        """Evaluations up to and including the first counterexample (None: none)."""
        for i, r in enumerate(self.rows):
            if r.get("inside") and r.get("failed"):
                return i + 1
        return None

    def best(self) -> dict | None:
        """The inside row with the smallest objective."""
        rows = [r for r in self.rows if r.get("inside")]
        return min(rows, key=lambda r: r["objective"]) if rows else None

    def best_so_far(self) -> list[float]:
        """Smallest objective after each evaluation (inf before the first inside one)."""
        out, b = [], math.inf
        for r in self.rows:
            if r.get("inside"):
                b = min(b, float(r["objective"]))
            out.append(b)
        return out


class _Stop(Exception):
    def __init__(self, why: str) -> None:
        super().__init__(why)
        self.why = why


def population_size(dim: int, budget: int) -> int:
    """Points per generation: 3 per coordinate, at least 8, at most a fifth of the budget."""
    return max(8, min(3 * dim, budget // 5))


#: Coordinates each reference shape uses (``level.k``/``gap.k`` by prefix); the rest of a
#: shape's coordinates are inactive and held at 0.5.
_SHAPE_COORDS = {"step": ("level.0",), "steps": ("level.", "gap."),
                 "sine": ("amplitude", "frequency", "phase", "offset")}
_SHARED_COORDS = ("theta0", "omega0", "scale", "plant.")


def _uses(name: str, prefixes: Sequence[str]) -> bool:
    return any(name == p or (p.endswith(".") and name.startswith(p)) for p in prefixes)


def shape_arms(names: Sequence[str], families: Sequence[str], plants: Sequence[str]
               ) -> list[tuple[str, dict[int, float], list[int]]]:
    """The arms of the search: one per (reference shape, plant), its categorical coordinates
    fixed, as (label, {index: fixed value}, active indices).

    A categorical coordinate picks option k of n at x = (k + 0.5)/n (as :func:`decode`
    reads it); a shape's coordinates that it does not use (a step's ``level.1``, a sine's
    levels) and ``scale`` on model 1 (which has no d, f to scale) are fixed at 0.5, so an arm
    searches only the coordinates that change its scenario.
    """
    idx = {n: i for i, n in enumerate(names)}
    arms = []
    for fk, fam in enumerate(families):
        for pk, plant in enumerate(plants):
            fixed: dict[int, float] = {}
            if "family" in idx:
                fixed[idx["family"]] = (fk + 0.5) / len(families)
            if "plant" in idx:
                fixed[idx["plant"]] = (pk + 0.5) / len(plants)
            active = []
            for i, n in enumerate(names):
                if i in fixed:
                    continue
                use = _uses(n, _SHAPE_COORDS[fam]) or _uses(n, _SHARED_COORDS)
                if n == "scale" and plant == "model1":
                    use = False
                if fam == "step" and n.startswith("level.") and n != "level.0":
                    use = False
                if use:
                    active.append(i)
                else:
                    fixed[i] = 0.5
            arms.append((f"{fam} on {plant}", fixed, active))
    return arms


@dataclasses.dataclass
class _Arm:
    """One arm of a search: its incumbent, restart points and lowest margin, with the pattern
    search's poll step ``h`` or the CMA-ES strategy ``es`` that moves it."""

    label: str
    fixed: dict[int, float]
    active: list[int]
    x: np.ndarray | None = None
    f: float = math.inf
    h: float = 0.25
    best: float = math.inf
    starts: list[tuple[float, np.ndarray]] = dataclasses.field(default_factory=list)
    es: Any = None

    def full(self, z: Sequence[float], dim: int) -> np.ndarray:
        x = np.full(dim, 0.5)
        for i, v in self.fixed.items():
            x[i] = v
        x[self.active] = z
        return x

    def poll(self, rng: np.random.Generator) -> list[np.ndarray]:
        """x ± h along the columns of a random orthonormal basis of the active coordinates
        (clipped to [0, 1], repeats left out): fresh directions every poll, so the search does
        not stall at a kink of the smallest-margin objective that no coordinate direction
        descends from."""
        n = len(self.active)
        basis, _ = np.linalg.qr(rng.standard_normal((n, n)))
        out: list[np.ndarray] = []
        for j in range(n):
            for sgn in (1.0, -1.0):
                z = np.clip(self.x + sgn * self.h * basis[:, j], 0.0, 1.0)
                if not np.array_equal(z, self.x) and not any(np.array_equal(z, o) for o in out):
                    out.append(z)
        return out

    def update(self, zs: Sequence[np.ndarray], fs: Sequence[float],
               rng: np.random.Generator) -> None:
        """Move to the best polled point if it improves, else halve h; restart when h is
        below 1/128 (or nothing can be polled) from the next unused start, else a random
        point."""
        if fs:
            k = int(np.argmin(fs))
            self.best = min(self.best, float(fs[k]))
            if fs[k] < self.f:
                self.x, self.f = zs[k], float(fs[k])
                self.h = min(2.0 * self.h, 0.5)
                return
        self.h *= 0.5
        if self.h < 1 / 128 or not fs:
            if self.starts:
                self.f, self.x = self.starts.pop(0)
            else:
                self.x, self.f = rng.random(len(self.active)), math.inf
            self.h = 0.25


def _seed_arms(evaluate: Callable[[Sequence[Sequence[float]]], list[float]], dim: int,
               arms_of: Sequence[tuple[str, dict[int, float], list[int]]], budget: int,
               rng: np.random.Generator) -> tuple[list[_Arm], int]:
    """Phase 1 of both arm searches: a Latin hypercube of 2·(active coordinates) + 2 points in
    every arm (at most a third of the budget in all), arms interleaved so that every arm is
    sampled early; each arm's best point becomes its incumbent, the rest its restart points.
    Returns the arms and the evaluations spent."""
    from scipy.stats import qmc

    arms = [_Arm(label, dict(fixed), list(active)) for label, fixed, active in arms_of]
    sizes = [2 * len(a.active) + 2 for a in arms]
    cap = max(budget // 3, len(arms))
    if sum(sizes) > cap:
        sizes = [max(1, s * cap // sum(sizes)) for s in sizes]
    samples = [qmc.LatinHypercube(d=len(a.active), rng=rng).random(n) if a.active
               else np.zeros((1, 0)) for a, n in zip(arms, sizes, strict=True)]
    batch, owner = [], []
    for j in range(max(len(z) for z in samples)):
        for k, zs in enumerate(samples):
            if j < len(zs):
                batch.append(zs[j])
                owner.append(k)
    fs = evaluate([arms[k].full(z, dim) for k, z in zip(owner, batch, strict=True)])
    for k, a in enumerate(arms):
        mine = sorted(((f, z) for f, z, o in zip(fs, batch, owner, strict=False) if o == k),
                      key=lambda t: t[0])
        a.starts = mine[1:]
        a.f, a.x = mine[0] if mine else (math.inf, rng.random(len(a.active)))
        a.best = a.f
    return arms, len(fs)


def _halve(live: list[_Arm], spent: int, next_cut: int, budget: int) -> tuple[list[_Arm], int]:
    """Successive halving: each time another eighth of the budget is spent (the first cut
    after a sixth), keep the better half of the live arms by the lowest margin each has
    reached, down to one."""
    live.sort(key=lambda a: a.best)
    while spent >= next_cut and len(live) > 1:
        live = live[:(len(live) + 1) // 2]
        next_cut += budget // 8
    return live, next_cut


def _shapes_search(evaluate: Callable[[Sequence[Sequence[float]]], list[float]], dim: int,
                   arms_of: Sequence[tuple[str, dict[int, float], list[int]]], budget: int,
                   rng: np.random.Generator) -> None:
    """Per-arm Latin hypercubes, then pattern search with successive halving across arms.

    Phase 1 is :func:`_seed_arms`. Phase 2 polls every live arm's incumbent in one batch per
    round (:meth:`_Arm.poll`), the arms halved by :func:`_halve`. Runs until ``evaluate``
    raises.
    """
    arms, spent = _seed_arms(evaluate, dim, arms_of, budget, rng)
    live = [a for a in arms if a.active]
    if not live:
        return
    next_cut = spent + budget // 6
    while True:
        live, next_cut = _halve(live, spent, next_cut, budget)
        polls = [(a, z) for a in live for z in a.poll(rng)]
        fs = evaluate([a.full(z, dim) for a, z in polls]) if polls else []
        spent += len(fs)
        for a in live:
            mine = [(z, f) for (b, z), f in zip(polls, fs, strict=False) if b is a]
            a.update([z for z, _ in mine], [f for _, f in mine], rng)


def _cma_arms_search(evaluate: Callable[[Sequence[Sequence[float]]], list[float]], dim: int,
                     arms_of: Sequence[tuple[str, dict[int, float], list[int]]], budget: int,
                     rng: np.random.Generator) -> None:
    """Per-arm Latin hypercubes, then CMA-ES in every live arm with successive halving.

    Phase 1 is :func:`_seed_arms`. Phase 2 runs one CMA-ES (the ``cma`` package) per live
    arm over its active coordinates, started at the arm's best Latin-hypercube point with
    step 0.25; each round asks every live arm for one generation and evaluates them all in one
    batch. A strategy that stops restarts from the arm's next-best sample (then a random
    point); the arms are halved by :func:`_halve`. Runs until ``evaluate`` raises.

    The ``cma`` package draws from numpy's global random generator, which its ``seed`` option
    reseeds; the caller's global state is restored when the search ends.
    """
    # the legacy global generator is what cma uses: save and restore exactly that
    state = np.random.get_state()  # noqa: NPY002
    try:
        _cma_arms_run(import_cma(), evaluate, dim, arms_of, budget, rng)
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _cma_arms_run(cma: Any, evaluate: Callable[[Sequence[Sequence[float]]], list[float]],
                  dim: int, arms_of: Sequence[tuple[str, dict[int, float], list[int]]],
                  budget: int, rng: np.random.Generator) -> None:
    """The loop of :func:`_cma_arms_search` (``cma`` the imported package)."""
    arms, spent = _seed_arms(evaluate, dim, arms_of, budget, rng)
    live = [a for a in arms if a.active]
    if not live:
        return

    def strategy(a: _Arm) -> Any:
        """The arm's CMA-ES, started afresh (from its next restart point) when it stopped."""
        if a.es is None or a.es.stop():
            if a.es is not None:
                if a.starts:
                    a.f, a.x = a.starts.pop(0)
                else:
                    a.x, a.f = rng.random(len(a.active)), math.inf
            a.es = cma.CMAEvolutionStrategy(
                [float(v) for v in a.x], 0.25,
                {"bounds": [0.0, 1.0], "seed": int(rng.integers(1, 2**31)), "verbose": -9,
                 "tolfun": 0.0, "tolx": 1e-3, "CMA_stds": None,
                 # cma cannot rescale the step of a one-coordinate problem into the bounds'
                 # range (its diagonal decoding needs two), so no upper limit there: the
                 # bounds still hold through its boundary transformation
                 **({"maxstd": math.inf} if len(a.active) == 1 else {})})
        return a.es

    next_cut = spent + budget // 6
    while True:
        live, next_cut = _halve(live, spent, next_cut, budget)
        # every stopped strategy is replaced before any is asked: cma draws from numpy's
        # global generator, which each new strategy reseeds (this order is the measured one)
        strategies = [(a, strategy(a)) for a in live]
        asks = [(a, es, [np.clip(np.asarray(z, dtype=float), 0.0, 1.0) for z in es.ask()])
                for a, es in strategies]
        fs = evaluate([a.full(z, dim) for a, _, zs in asks for z in zs])
        spent += len(fs)
        k = 0
        for a, es, zs in asks:
            mine = fs[k:k + len(zs)]
            k += len(zs)
            es.tell(zs, mine)
            a.best = min(a.best, min(mine))


def search(dim: int, map_points: Callable[[list[dict]], list[dict]], *,
           method: str = DEFAULT_METHOD,
           budget: int = 400, seed: int = 0, max_seconds: float | None = None,
           stop_at_first: bool = True, space: SearchSpace | None = None,
           on_batch: Callable[[SearchResult], None] | None = None) -> SearchResult:
    """Minimise the objective over [0, 1]^dim in batches: CMA-ES per arm (the default,
    :func:`_cma_arms_search`), pattern search per arm ("shapes", :func:`_shapes_search`),
    differential evolution ("de") from a Latin hypercube, or the Monte Carlo baseline ("mc",
    uniform points).

    Parameters
    ----------
    dim : int
        Coordinates of a point (:attr:`SearchSpace.dim`).
    map_points : callable
        ``map_points(points) -> rows`` in the same order; a point is ``{"method", "eval",
        "x0", …}``, a row carries ``inside``, ``objective``, ``failed``.
    method : {"cma", "shapes", "de", "mc"}
        ``"cma"``: a Latin hypercube in each (reference shape, plant) arm, then CMA-ES (the
        ``cma`` package) from each arm's best sample with successive halving across arms
        (the arms come from ``space``; without it, one arm of every coordinate).
        ``"shapes"``: the same with a pattern search in place of CMA-ES.
    budget : int
        Most evaluations.
    seed : int
        Same seed, same points (whatever the workers).
    max_seconds : float, optional
        Stop before a batch that would start after this many seconds.
    stop_at_first : bool
        Stop after the batch in which the first counterexample was found.
    space : SearchSpace, optional
        The coordinates' meaning (the arms of ``"cma"`` and ``"shapes"``).
    on_batch : callable, optional
        Called with the result so far after every batch (progress).
    """
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    t0 = time.perf_counter()
    res = SearchResult(method=method, rows=[], stopped="budget", elapsed_s=0.0)
    pop = population_size(dim, budget)

    def evaluate(xs: Sequence[Sequence[float]]) -> list[float]:
        if len(res.rows) >= budget:
            raise _Stop("budget")
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            raise _Stop("time")
        xs = list(xs)[:budget - len(res.rows)]
        n0 = len(res.rows)
        points = [{"method": method, "eval": n0 + i,
                   **{f"x{j}": float(v) for j, v in enumerate(x)}} for i, x in enumerate(xs)]
        rows = map_points(points)
        res.rows.extend(rows)
        res.elapsed_s = time.perf_counter() - t0
        if on_batch is not None:
            on_batch(res)
        if stop_at_first and any(r.get("inside") and r.get("failed") for r in rows):
            raise _Stop("found")
        if len(res.rows) >= budget:  # a batch cut to the budget: the optimiser cannot go on
            raise _Stop("budget")
        # outside points get a penalty above any margin, so the search moves back inside
        return [float(r["objective"]) if r.get("inside") else 1e3 for r in rows]

    rng = np.random.default_rng(seed)
    try:
        if dim == 0:
            evaluate([[]])
        elif method == "mc":
            while True:
                evaluate(rng.random((pop, dim)))
        elif method in ("cma", "shapes"):
            arms = (shape_arms(space.names, space.families, space.plants) if space is not None
                    else [("all", {}, list(range(dim)))])
            arm_search = _cma_arms_search if method == "cma" else _shapes_search
            arm_search(evaluate, dim, arms, budget, rng)
        elif method == "de":
            init = qmc.LatinHypercube(d=dim, rng=rng).random(pop)

            def workers(_func: Any, xs: Any) -> list[float]:
                return evaluate(list(xs))

            differential_evolution(lambda x: 0.0, bounds=[(0.0, 1.0)] * dim, init=init,
                                   popsize=pop, maxiter=10**6, tol=0.0, atol=0.0,
                                   polish=False, updating="deferred", workers=workers,
                                   rng=rng, mutation=(0.5, 1.0), recombination=0.7)
        else:
            raise ValueError(f"unknown method {method!r} (shapes, de, cma or mc)")
    except _Stop as stop:
        res.stopped = stop.why
    res.elapsed_s = time.perf_counter() - t0
    return res
