"""The one worker-pool implementation: an ordered ``map`` over worker processes.

:func:`process_map` is what the Monte Carlo runs (and the command line's one-design-per-worker
mode) use. Workers are started with the ``spawn`` method by default: a fresh interpreter that
shares no state (no inherited threads or open solver handles) with the caller, the same on
every platform. Functions and items must therefore be picklable, i.e. defined at module level.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

__all__ = ["process_map"]

T = TypeVar("T")
R = TypeVar("R")


def process_map(fn: Callable[[T], R], items: Iterable[T], *, jobs: int,
                initializer: Callable[..., Any] | None = None, initargs: tuple = (),
                mp_context: Any = None) -> Iterator[R]:
    """Yield ``fn(item)`` for every item, in the order of ``items``.

    Parameters
    ----------
    fn : callable
        Applied to each item; with ``jobs > 1`` it runs in a worker process, so it must be
        picklable (a module-level function or an instance of a module-level class).
    items : iterable
        Read in full before the first call.
    jobs : int
        Worker processes (at most one per item). ``jobs <= 1``, or at most one item: serial,
        in this process, one item at a time as the caller consumes the results.
    initializer : callable, optional
        Called as ``initializer(*initargs)`` once per worker process before its first item
        (once in this process when serial).
    initargs : tuple
    mp_context : multiprocessing context, optional
        The start method of the workers; default ``multiprocessing.get_context("spawn")``.

    Yields
    ------
    The results in item order. An exception raised by ``fn`` is raised here, at its item;
    closing the iterator early cancels the items not yet started.

    Examples
    --------
    >>> list(process_map(abs, [-2, 3, -1], jobs=1))
    [2, 3, 1]
    """
    todo = list(items)
    if jobs <= 1 or len(todo) <= 1:
        if initializer is not None:
            initializer(*initargs)
        for item in todo:
            yield fn(item)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp_context if mp_context is not None else multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx,
                               initializer=initializer, initargs=initargs)
    try:
        yield from pool.map(fn, todo, chunksize=1)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
