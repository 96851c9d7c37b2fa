"""The exit-code rule, in one place.

0 certified (``check``) or no regression (``diff``); 1 not certified, inconclusive, or a
regression; 2 bad input, unusable arguments or an internal error. With several files the exit
code is the worst over all of them (2 > 1 > 0); it never depends on the output format.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["EXIT_BAD_INPUT", "EXIT_CERTIFIED", "EXIT_NOT_CERTIFIED", "exit_code_of",
           "result_exit_code", "diff_exit_code"]


EXIT_CERTIFIED, EXIT_NOT_CERTIFIED, EXIT_BAD_INPUT = 0, 1, 2


def result_exit_code(result) -> int:
    """0 when a certification result is certified, else 1."""
    return EXIT_CERTIFIED if result.verdict == "certified" else EXIT_NOT_CERTIFIED


def diff_exit_code(diff) -> int:
    """1 when a comparison has a regression, else 0."""
    return EXIT_NOT_CERTIFIED if diff.regressions else EXIT_CERTIFIED


def exit_code_of(codes: Iterable[int], errors: int = 0) -> int:
    """The worst exit code over per-item codes and ``errors`` files that gave no result.

    Examples
    --------
    >>> exit_code_of([0, 1]), exit_code_of([0], errors=1), exit_code_of([])
    (1, 2, 2)
    """
    codes = list(codes) + [EXIT_BAD_INPUT] * errors
    return max(codes, default=EXIT_BAD_INPUT)
