"""reports.inference pinned to scipy's own forms and to exact small cases; coverage measured on a
fixed simulation seed (the full calibration is `replicate bench verdicts`)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.stats

from reports import calibration as K
from reports import inference as I


def test_t_interval_is_scipys_student_t() -> None:
    x = np.array([3.0, 5.0, 4.0, 8.0])
    iv = I.t_interval(x)
    lo, hi = scipy.stats.t.interval(0.95, 3, loc=x.mean(), scale=scipy.stats.sem(x))
    assert (iv.value, iv.n) == (5.0, 4) and (iv.lo, iv.hi) == pytest.approx((lo, hi))
    assert iv.kind == "Student-t 95%"
    one = I.t_interval([7.0])
    assert one.value == 7.0 and math.isinf(one.lo) and math.isinf(one.hi) and one.needs == 2
    assert math.isnan(I.t_interval([]).value)


def test_welch_interval_has_welchs_error_and_hsus_degrees_of_freedom() -> None:
    ours, paper = np.array([10.0, 12.0, 11.5]), np.array([9.0, 9.5, 10.0, 12.0, 8.0])
    iv = I.welch_interval(ours, I.Reference(paper.mean(), samples=tuple(paper)))
    welch = scipy.stats.ttest_ind(ours, paper, equal_var=False)
    d = ours.mean() - paper.mean()
    se = d / welch.statistic  # scipy's Welch standard error
    half = scipy.stats.t.ppf(0.975, 2) * se  # Hsu: min(3, 5) - 1 degrees of freedom
    assert iv.value == pytest.approx(d) and (iv.lo, iv.hi) == pytest.approx((d - half, d + half))
    ci = welch.confidence_interval(0.95)  # Welch-Satterthwaite's df is larger: a narrower interval
    assert iv.lo < ci.low and ci.high < iv.hi
    summary = I.Reference(paper.mean(), float(paper.std(ddof=1)), 5)
    iv2 = I.welch_interval(ours, summary)
    assert (iv2.lo, iv2.hi) == pytest.approx((iv.lo, iv.hi)) and "mean and sd over 5 seeds" in iv2.kind


def test_order_statistic_ranks_and_their_coverage() -> None:
    assert [I.order_statistic_rank(n) for n in (5, 6, 8, 9, 10, 12)] == [0, 1, 1, 2, 2, 3]
    assert I.min_seeds_for_median() == 6 and I.min_seeds_for_median(0.975) == 7
    for n in (6, 10, 20):
        k = I.order_statistic_rank(n)
        cover = 1 - 2 * scipy.stats.binom.cdf(k - 1, n, 0.5)
        assert cover >= 0.95 and 1 - 2 * scipy.stats.binom.cdf(k, n, 0.5) < 0.95  # the largest such k


def test_median_interval_with_censoring() -> None:
    iv = I.median_interval([1, 2, 3, 4, 5, 6, 7, 8, 9, 10])
    assert (iv.value, iv.lo, iv.hi) == (5.5, 2.0, 9.0)
    # 4 of 10 never crossed by 100: the upper end is the 9th smallest crossing, which does not exist
    iv = I.median_interval([10, 20, 30, 40, 50, 60, 100, 100, 100, 100], [0] * 6 + [1] * 4)
    assert (iv.lo, iv.hi, iv.lo_open) == (20.0, math.inf, False)
    # most never crossed: the lower end itself is censored, the median lies beyond 100
    iv = I.median_interval([10] + [100] * 9, [0] + [1] * 9)
    assert iv.lo == 100.0 and iv.lo_open and math.isinf(iv.value)
    assert math.isinf(I.median_interval([1, 2, 3]).hi)  # no 95% interval at 3 seeds


def test_km_median_is_scipys_ecdf() -> None:
    assert I.km_median([10, 20, 30, 100, 100], [0, 0, 0, 1, 1]) == 30.0
    assert I.km_median([10, 20, 100, 100], [0, 0, 1, 1]) == 20.0
    assert math.isinf(I.km_median([10, 100, 100], [0, 1, 1]))


def test_median_difference_is_bonferroni() -> None:
    ours = np.arange(10, 20, dtype=float)
    paper = I.Reference(4.5, samples=tuple(float(x) for x in range(10)))
    iv = I.median_difference_interval(ours, None, paper)
    a, b = I.median_interval(ours, None, 0.975), I.median_interval(list(paper.samples), None, 0.975)
    assert (iv.lo, iv.hi) == (a.lo - b.hi, a.hi - b.lo) and iv.value == 10.0


def test_fieller_interval() -> None:
    a, b = np.array([20.0, 21.0, 19.0, 20.5]), np.array([10.0, 10.5, 9.5, 10.2])
    iv = I.fieller_interval(a, b)
    assert iv.value == pytest.approx(a.mean() / b.mean()) and iv.lo < iv.value < iv.hi
    # Fieller's set: every ratio inside makes the t statistic of mean(a) - r mean(b) at most t
    t = scipy.stats.t.ppf(0.975, 3)
    for r in (iv.lo, iv.hi):
        z = (a.mean() - r * b.mean()) / math.sqrt(a.var(ddof=1) / 4 + r * r * b.var(ddof=1) / 4)
        assert abs(z) == pytest.approx(t)
    unbounded = I.fieller_interval([1.0, 2.0, 3.0], [0.1, -0.1, 0.2])
    assert math.isinf(unbounded.lo) and math.isinf(unbounded.hi)


def test_rank_test_is_exact() -> None:
    a, b = [5.0, 6.0, 7.0], [1.0, 2.0, 3.0]
    assert I.rank_test_greater(a, b) == pytest.approx(1 / 20)
    assert I.smallest_p(2, 2) == pytest.approx(1 / 6) and I.smallest_p(3, 3) == pytest.approx(1 / 20)
    # with ties: enumerate every split of the pooled values by hand
    a, b = [1.0, 2.0, 2.0], [1.0, 1.0, 2.0]
    pooled = np.array(a + b)
    ranks = scipy.stats.rankdata(pooled)
    observed = ranks[:3].sum()
    splits = [ranks[list(c)].sum() for c in itertools.combinations(range(6), 3)]
    assert I.rank_test_greater(a, b) == pytest.approx(np.mean([s >= observed - 1e-12 for s in splits]))


@pytest.mark.parametrize("a,b", [([1.0], [1.0]), ([1.0], [1.0, 2.0]), ([2.0, 2.0, 1.0], [2.0])])
def test_rank_test_with_ties_and_one_seed_a_side_is_exact_not_an_error(a, b) -> None:
    """scipy's permutation_test refuses a side of one value; a derived arm run on one seed beside its
    base arm's one seed, both returning the same value, made the sweep's report a traceback."""
    pooled = np.array(a + b)
    ranks = scipy.stats.rankdata(pooled)
    observed = ranks[:len(a)].sum()
    splits = [ranks[list(c)].sum() for c in itertools.combinations(range(len(pooled)), len(a))]
    assert I.rank_test_greater(a, b) == pytest.approx(np.mean([s >= observed - 1e-12 for s in splits]))
    assert I.rank_test_greater([1.0], [1.0]) == 1.0


def test_welch_test_and_holm() -> None:
    p = I.welch_test_less([1.0, 1.1, 0.9], [2.0, 2.1, 1.9])
    assert p == pytest.approx(scipy.stats.ttest_ind([1.0, 1.1, 0.9], [2.0, 2.1, 1.9], equal_var=False,
                                                     alternative="less").pvalue)
    assert math.isnan(I.welch_test_less([1.0], [2.0, 3.0]))
    assert I.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert math.isnan(I.holm([0.01, math.nan])[1]) and I.holm([0.01, math.nan])[0] == pytest.approx(0.01)


@pytest.mark.parametrize("n", K.SEED_COUNTS)
def test_student_t_covers_at_every_seed_count(n) -> None:
    """At least 93% on normal seeds (the percentile bootstrap it replaced: 51% at 2 seeds)."""
    rng = np.random.default_rng(n)
    assert K.coverage(n, 600, rng) >= 0.93
    assert K.coverage(n, 200, rng, method="bootstrap") < (0.7 if n == 2 else 1.0)


def test_order_statistics_cover_with_censoring() -> None:
    rng = np.random.default_rng(1)
    assert K.median_coverage(10, 600, rng, censor_at=0.5) >= 0.93
