"""reports.stats against hand-computed answers and rliable's definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats

from reports import stats


def test_point_estimates_on_fixed_arrays() -> None:
    assert stats.iqm(np.arange(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert stats.iqm([1, 2, 3, 4]) == pytest.approx(2.5)
    assert stats.iqm([[1, 2], [3, 100]]) == pytest.approx(2.5)  # pooled over runs and tasks
    assert stats.mean([1, 2, 3, 10]) == pytest.approx(4.0)
    assert stats.median([1, 2, 3, 10]) == pytest.approx(2.5)
    assert stats.aggregate("iqm") is stats.iqm
    with pytest.raises(ValueError, match="unknown statistic"):
        stats.aggregate("max")


def test_vectorised_statistics_match_rowwise() -> None:
    rows = np.random.default_rng(3).normal(size=(5, 9))
    for name in ("mean", "median", "iqm"):
        stat = stats.aggregate(name)
        assert np.allclose(stat(rows, axis=-1), [stat(r) for r in rows])


def test_bootstrap_two_point_distribution_is_exact() -> None:
    # Means of two draws from {0, 1}: 0, 0.5, 1 with probability 1/4, 1/2, 1/4.
    point, lo, hi = stats.bootstrap_ci([0.0, 1.0], "mean", n_resamples=4000, seed=1)
    assert (point, lo, hi) == (0.5, 0.0, 1.0)
    _, lo40, hi40 = stats.bootstrap_ci([0.0, 1.0], "mean", n_resamples=4000, confidence=0.4, seed=1)
    assert (lo40, hi40) == (0.5, 0.5)


def test_bootstrap_is_deterministic_and_seeded() -> None:
    x = np.random.default_rng(0).normal(size=12)
    a = stats.bootstrap_ci(x, "iqm", n_resamples=2000, seed=7)
    b = stats.bootstrap_ci(x, "iqm", n_resamples=2000, seed=7)
    c = stats.bootstrap_ci(x, "iqm", n_resamples=2000, seed=8)
    assert a == b
    assert a[1:] != c[1:]
    g1, g2 = np.random.default_rng(7), np.random.default_rng(7)
    assert stats.bootstrap_ci(x, "iqm", 2000, seed=g1) == stats.bootstrap_ci(x, "iqm", 2000, seed=g2)


def test_bootstrap_mean_matches_normal_theory() -> None:
    x = np.random.default_rng(0).normal(10.0, 2.0, size=400)
    point, lo, hi = stats.bootstrap_ci(x, "mean", n_resamples=4000, seed=0)
    half = 1.96 * x.std(ddof=1) / math.sqrt(x.size)
    assert point == pytest.approx(x.mean())
    assert lo == pytest.approx(point - half, abs=0.03)
    assert hi == pytest.approx(point + half, abs=0.03)


def test_bootstrap_edge_sizes() -> None:
    assert stats.bootstrap_ci([5.0], "mean", n_resamples=100) == (5.0, 5.0, 5.0)
    assert all(math.isnan(v) for v in stats.bootstrap_ci([], "mean", n_resamples=100))
    assert all(math.isnan(v) for v in stats.bootstrap_ci({"a": [], "b": []}, "iqm", n_resamples=100))
    assert stats.bootstrap_ci({"a": [2.0], "b": []}, "mean", n_resamples=100) == (2.0, 2.0, 2.0)


def test_stratified_bootstrap_resamples_within_tasks() -> None:
    # Within-task resampling keeps three 0s and three 1s in every resample: the mean is fixed.
    strat = stats.bootstrap_ci({"a": [0, 0, 0], "b": [1, 1, 1]}, "mean", n_resamples=2000, seed=0)
    assert strat == (0.5, 0.5, 0.5)
    pooled = stats.bootstrap_ci([0, 0, 0, 1, 1, 1], "mean", n_resamples=2000, seed=0)
    assert pooled[1] < 0.2 and pooled[2] > 0.8


def test_bootstrap_accepts_a_plain_callable() -> None:
    point, lo, hi = stats.bootstrap_ci([1.0, 1.0, 4.0], np.max, n_resamples=500, seed=0)
    assert point == 4.0 and lo == 1.0 and hi == 4.0


def test_normalized_iqm() -> None:
    scores = {"a": [0, 50, 100, 100], "b": [10, 20]}
    ranges = {"a": (0, 100), "b": (10, 30)}
    # normalised, pooled and sorted: 0 0 .5 .5 1 1; trim one each side -> mean(0, .5, .5, 1)
    point, lo, hi = stats.normalized_iqm(scores, ranges, n_resamples=1000, seed=0)
    assert point == pytest.approx(0.5)
    assert 0.0 <= lo <= point <= hi <= 1.0
    with pytest.raises(KeyError):
        stats.normalized_iqm({"c": [1]}, ranges)


def test_probability_of_improvement() -> None:
    x, y = [1, 2, 3], [0, 2]
    # wins: 1>0, 2>0, 3>0, 3>2; one tie (2, 2): (4 + 0.5) / 6
    assert stats.probability_of_improvement(x, y) == pytest.approx(0.75)
    u = scipy.stats.mannwhitneyu(x, y, alternative="greater").statistic
    assert stats.probability_of_improvement(x, y) == pytest.approx(u / 6)
    assert stats.probability_of_improvement(y, x) == pytest.approx(0.25)
    assert stats.probability_of_improvement([1, 2], [1, 2]) == pytest.approx(0.5)
    # averaged over tasks, as rliable does
    assert stats.probability_of_improvement({"a": x, "b": [0]}, {"a": y, "b": [1]}) == pytest.approx(0.375)


def test_probability_of_improvement_ci() -> None:
    assert stats.probability_of_improvement_ci([5, 6, 7], [1, 2, 3], n_resamples=500) == (1.0, 1.0, 1.0)
    point, lo, hi = stats.probability_of_improvement_ci([1, 3, 5, 7], [2, 4, 6, 8], n_resamples=2000, seed=0)
    assert point == pytest.approx(6 / 16)
    assert lo < 0.5 < hi


def test_steps_to_threshold() -> None:
    steps, rets = [0, 10_000, 20_000, 30_000], [0, 400, 800, 900]
    assert stats.steps_to_threshold(steps, rets, 800, 30_000) == (20_000.0, False)
    assert stats.steps_to_threshold(steps, rets, 401, 30_000) == (20_000.0, False)
    assert stats.steps_to_threshold(steps, rets, 1000, 30_000) == (30_000.0, True)
    assert stats.steps_to_threshold(steps, rets, 800, 15_000) == (15_000.0, True)
    assert stats.steps_to_threshold(steps[::-1], rets[::-1], 800, 30_000) == (20_000.0, False)
    assert stats.steps_to_threshold([], [], 1, 100) == (100.0, True)


def test_steps_to_threshold_against_a_threshold_per_evaluation() -> None:
    """The lidar planners against the random planner's return at the same evaluation."""
    steps, rets, rand = [0, 100, 200, 300], [-0.70, -0.60, -0.52, -0.50], [-0.65, -0.55, -0.53, -0.49]
    assert stats.steps_to_threshold(steps, rets, rand, 300) == (200.0, False)  # -0.60 < -0.55 at 100
    assert stats.steps_to_threshold(steps, rets, -0.65, 300) == (100.0, False)  # a fixed one differs
    assert stats.steps_to_threshold(steps, rets, [r + 1 for r in rand], 300) == (300.0, True)
    with pytest.raises(ValueError):
        stats.steps_to_threshold(steps, rets, rand[:2], 300)


def test_performance_profile() -> None:
    prof, lo, hi = stats.performance_profile([1, 2, 3, 4], [0, 2.5, 4], n_resamples=500, seed=0)
    assert np.allclose(prof, [1.0, 0.5, 0.0])
    assert np.all(lo <= prof) and np.all(prof <= hi)
    assert lo[0] == hi[0] == 1.0 and lo[2] == hi[2] == 0.0
    prof, _, _ = stats.performance_profile({"a": [1, 2, 3, 4], "b": [10, 10]}, [2.5], n_resamples=200)
    assert prof[0] == pytest.approx(0.75)  # per-task fractions 0.5 and 1, averaged


def test_mean_curve() -> None:
    xs, ys = stats.mean_curve([([0, 10], [0, 10]), ([0, 10], [2, 20])])
    assert xs.tolist() == [0, 10] and ys.tolist() == [1, 15]
    xs, ys = stats.mean_curve([([0, 10], [0, 10]), ([0, 5, 10], [0, 5, 20])])
    assert xs.tolist() == [0, 5, 10] and ys.tolist() == [0, 5, 15]
    xs, ys = stats.mean_curve([([0, 10], [0, 10]), ([5, 20], [0, 30])])  # overlap only 5..10
    assert xs.tolist() == [5, 10] and ys.tolist() == [2.5, 10.0]  # second seed at 10: 30 * 5 / 15
    assert stats.mean_curve([])[0].size == 0
