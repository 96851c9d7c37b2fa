"""pamcert diff: a warning that turns into a failure regresses; a margin change inside its
numerical noise is not a change."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _results import make_result

from pamcert.checks import Check
from pamcert.comparison import compare_checks, diff_results, margin_noise

EPS = np.finfo(float).eps


def C(id_, status, margin=None):
    return Check(id_, status, margin, "")


@pytest.mark.parametrize("before, after, regressed", [
    ("warn", "fail", True), ("warn", "inconclusive", True), ("pass", "fail", True),
    ("warn", "warn", False), ("warn", "pass", False), ("fail", "fail", False),
    ("skip", "fail", False),  # a skipped check claimed nothing
])
def test_warn_to_fail_is_a_regression(before, after, regressed):
    (c,) = compare_checks([C("a.x", before, 0.1)], [C("a.x", after, -0.1)])
    assert c.regression is regressed


def test_lmi_margin_noise_is_derived_from_the_loop_matrix():
    result = make_result([C("lmi.feasible", "pass", 3.4e-14)])  # no P: the normwise bound
    # independent: n eps (1 + ||A||_2^2) from the singular values of A
    A = np.asarray(result.model.loop.A, dtype=float)
    sv = np.linalg.svd(A, compute_uv=False)
    expected = A.shape[0] * EPS * (1 + sv[0] ** 2)
    assert margin_noise(result, result.checks[0]) == pytest.approx(expected, rel=1e-12)


@pytest.fixture(scope="module")
def certified():
    from conftest import EXAMPLES

    import pamcert

    return pamcert.certify(pamcert.load_design(EXAMPLES / "certified.toml"), simulate=False)


def test_change_inside_the_noise_is_not_shown_as_a_change(certified):
    base = certified
    lmi = next(c for c in base.checks if c.id == "lmi.feasible")
    noise = margin_noise(base, lmi)
    # independent: n eps || |A|'|P||A| + |P| ||_2 / lambda_max(P), by an explicit loop
    A, P = np.abs(base.model.loop.A), np.abs(base.lmi.P)
    n = A.shape[0]
    E = np.array([[sum(A[k, i] * P[k, m] * A[m, j] for k in range(n) for m in range(n))
                   + P[i, j] for j in range(n)] for i in range(n)])
    expected = n * EPS * np.linalg.svd(E, compute_uv=False)[0] / base.lmi.lambda_max_P
    assert noise == pytest.approx(expected, rel=1e-9)  # summation order differs only
    m0 = lmi.margin
    m_in = m0 * 1.0038  # the reviewer's "rose by 0.38 %"
    assert abs(m_in - m0) <= noise
    head = dataclasses.replace(base, checks=tuple(
        dataclasses.replace(c, margin=m_in) if c.id == "lmi.feasible" else c
        for c in base.checks))
    by_id = {c.id: c for c in diff_results(base, head).checks}
    c = by_id["lmi.feasible"]
    assert c.change == "same" and not c.regression and c.within_noise
    assert "rose" not in c.reason and c.new_margin == m_in  # shown as computed
    # a change far beyond the noise still counts
    head = dataclasses.replace(base, checks=tuple(
        dataclasses.replace(c, margin=m0 + 100 * noise) if c.id == "lmi.feasible" else c
        for c in base.checks))
    c = {c.id: c for c in diff_results(base, head).checks}["lmi.feasible"]
    assert c.change == "improved" and not c.within_noise and math.isfinite(c.relative_drop)


def test_ordinary_margins_keep_a_tight_noise():
    base = make_result([C("model.stability", "pass", 0.12)])
    head = make_result([C("model.stability", "pass", 0.12 * (1 - 1e-6))])
    (c,) = diff_results(base, head).checks
    assert c.change == "changed" and not c.within_noise  # 1e-6 >> 64 eps
    head = make_result([C("model.stability", "pass", 0.12 * (1 - 4 * EPS))])
    (c,) = diff_results(base, head).checks
    assert c.change == "same" and c.within_noise
