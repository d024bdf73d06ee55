"""Every verdict boundary of reports.checks, on small fixed samples: the equivalence rule, the
paper's seeds in the comparison, the seed account, orderings, ratios, censored steps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.stats

from reports import checks
from reports.checks import CheckResult, SeedAccount
from reports.inference import Reference

BAND = (90.0, 110.0)


def value(samples, expected=100.0, band=BAND, **kw) -> CheckResult:
    return checks.value_check(samples, expected, band, **kw)


def with_moments(mean: float, sd: float, n: int) -> np.ndarray:
    """n values whose sample mean and sd are exactly ``mean`` and ``sd``."""
    z = scipy.stats.norm.ppf((np.arange(n) + 0.5) / n)
    z = (z - z.mean()) / z.std(ddof=1)
    return mean + sd * z


def test_result_is_frozen() -> None:
    res = value([100, 100, 100])
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.verdict = "replicated"  # type: ignore[misc]


@pytest.mark.parametrize("lo, hi, verdict", [
    (92, 108, "replicated"), (90, 110, "replicated"),          # inside, edges included
    (80, 89.9, "not_replicated"), (110.1, 130, "not_replicated"),  # wholly outside
    (85, 95, "inconclusive"), (105, 120, "inconclusive"), (80, 120, "inconclusive"),  # straddling
])
def test_the_equivalence_rule(lo, hi, verdict) -> None:
    assert checks.equivalence(lo, hi, *BAND) == verdict


def test_inside_the_band_replicates_with_a_student_t_interval() -> None:
    res = value([98, 100, 102, 99, 101])
    lo, hi = scipy.stats.t.interval(0.95, 4, loc=100, scale=np.std([98, 100, 102, 99, 101], ddof=1) / math.sqrt(5))
    assert res.verdict == "replicated" and res.ci95 == pytest.approx((lo, hi))
    assert res.interval == "Student-t 95%" and res.judged.startswith("the band [90, 110]")
    assert "no spread" in res.judged  # a bare published value is taken as exact, and the row says so


def test_containing_the_papers_value_is_no_longer_enough() -> None:
    """The old rule replicated [800, 850] against the band [821, 871] because it held 846; the
    interval straddles the band's edge, so it is inconclusive now."""
    x = with_moments(825.0, 20.0, 5)
    res = checks.value_check(x, 846.0, (821.0, 871.0))
    assert res.ci95[0] < 821.0 < 846.0 < res.ci95[1] < 871.0
    assert res.verdict == "inconclusive" and "straddles" in res.reason


def test_wholly_below_and_wholly_above() -> None:
    below = value([50, 51, 52])
    assert below.verdict == "not_replicated" and "below" in below.reason and "counting bug" not in below.reason
    above = value([150, 151, 152])
    assert above.verdict == "not_replicated" and "above" in above.reason and "counting bug" in above.reason


def test_more_seeds_figure_decides_under_the_same_rule() -> None:
    """'about N more seeds' is the plug-in figure: seeds with our mean and sd at n + N decide,
    at n + N - 1 they do not (the old sqrt(n) figure promised 66 and did not decide at 68)."""
    x = with_moments(93.0, 6.0, 4)
    res = value(x)
    assert res.verdict == "inconclusive" and res.more_seeds_needed is not None
    n = 4 + res.more_seeds_needed
    assert value(with_moments(93.0, 6.0, n)).verdict == "replicated"
    assert value(with_moments(93.0, 6.0, n - 1)).verdict == "inconclusive"
    assert f"about {res.more_seeds_needed} more seeds" in res.reason
    on_edge = value(with_moments(90.0, 6.0, 4))  # the centre on the band's edge: nothing decides it
    assert on_edge.more_seeds_needed is None and "would not decide it" in on_edge.reason


def test_one_seed_has_no_interval() -> None:
    res = value([100.0], min_seeds=1)
    assert res.verdict == "inconclusive" and math.isinf(res.ci95[1]) and "one seed" in res.reason
    assert res.more_seeds_needed == 1
    assert value([100.0]).reason.startswith("only 1 seed asked for, 2 required")


def test_against_the_papers_seeds_the_papers_uncertainty_counts() -> None:
    """845 [841, 849] lies inside 864.7 +- 25, but the paper's mean is itself uncertain (10 seeds,
    sd 25): ours minus theirs straddles the margin, so it is not replicated by precision alone."""
    paper = tuple(with_moments(864.7, 25.0, 10))
    ours = with_moments(845.0, 10.0, 40)
    band = (839.7, 889.7)
    exact = checks.value_check(ours, 864.7, band)
    assert exact.verdict == "replicated"  # what the one-sample rule would say
    res = checks.value_check(ours, Reference(864.7, samples=paper), band)
    assert res.verdict == "inconclusive", res.reason
    assert res.difference is not None and res.difference[1] < -25.0 < res.difference[2] < 0
    se = math.sqrt(np.var(ours, ddof=1) / 40 + np.var(paper, ddof=1) / 10)
    half = scipy.stats.t.ppf(0.975, 9) * se  # Hsu's df: min(40, 10) - 1
    assert res.difference[1:] == pytest.approx((res.difference[0] - half, res.difference[0] + half))
    assert res.interval.startswith("Welch-Hsu t 95%") and "margin [-25, 25]" in res.judged
    near = checks.value_check(with_moments(864.7, 10.0, 40), Reference(864.7, samples=paper), band)
    assert near.verdict == "replicated", near.reason
    summary = checks.value_check(with_moments(864.7, 10.0, 40), Reference(864.7, 25.0, 10), band)
    assert summary.verdict == "replicated" and "mean and sd over 10 seeds" in summary.interval


def test_a_median_needs_six_seeds_for_any_interval() -> None:
    res = value([100, 100, 101, 99, 100], statistic="median")
    assert res.verdict == "inconclusive" and "needs 6 seeds" in res.reason and res.more_seeds_needed == 1
    res = value([100, 100, 101, 99, 100, 1000], statistic="median")  # one wild seed: the order statistics do not care
    assert res.value == 100.0 and res.ci95 == (99.0, 1000.0) and res.verdict == "inconclusive"
    assert value([100, 100, 101, 99, 100, 102, 98, 100, 101], statistic="median").verdict == "replicated"


def test_at_least_gate() -> None:
    assert checks.at_least_check([10, 11, 12], 5).verdict == "replicated"
    res = checks.at_least_check([10, 11, 12], 20)
    assert res.verdict == "not_replicated" and res.judged == ">= 20"
    res = checks.at_least_check([489.6, 560.1], 400)  # the drqv2 gate's two measured seeds
    assert res.verdict == "inconclusive" and res.ci95[0] < 400 and res.more_seeds_needed == 1


def test_missing_failed_and_unfinished_seeds_make_it_inconclusive_by_name() -> None:
    acct = SeedAccount(tuple(range(10)), missing=(3, 4, 5, 6, 7, 8, 9))
    res = value([100, 100.5, 99.5], account=acct)
    assert res.verdict == "inconclusive" and "7 of the 10 seeds asked for cannot be read" in res.reason
    assert "seeds 3, 4, 5, 6, 7, 8, 9 missing" in res.reason
    acct = SeedAccount((0, 1, 2, 3), failed=(1,), unfinished=(3,))
    res = value([100, 100.5], account=acct)
    assert res.verdict == "inconclusive" and "seed 1 failed" in res.reason and "seed 3 unfinished" in res.reason
    res = value([100, 100.5, 99.5], account=SeedAccount(tuple(range(5))))  # two values simply absent
    assert res.verdict == "inconclusive" and "2 without a value" in res.reason
    res = value([100, 100.5], min_seeds=3)
    assert res.verdict == "inconclusive" and res.reason.startswith("only 2 seeds asked for, 3 required")


def test_diverged_seeds_withhold_replicated_but_not_a_miss() -> None:
    ok = value([100, 100.5, 99.5, 100.2], account=SeedAccount.complete(4, diverged=1))
    assert ok.verdict == "inconclusive" and "seed 3 diverged" in ok.reason and "best case" in ok.reason
    assert ok.n_failed == 1 and ok.seeds == 4
    low = value([50, 51, 52, 50.5], account=SeedAccount.complete(4, diverged=2))
    assert low.verdict == "not_replicated" and "seeds 2, 3 diverged" in low.reason


def test_ordering_needs_a_test_that_can_reach_five_percent() -> None:
    res = checks.ordering_check([1.01, 1.02], [1.0, 1.005], names=("droq", "sac"))
    assert res.verdict == "inconclusive" and "no ordering can be shown with 2 against 2 seeds" in res.reason
    assert res.value == 1.0 and math.isnan(res.ci95[0])  # P = 1, but no interval is claimed for it
    res = checks.ordering_check([5, 6, 7], [1, 2, 3], names=("redq", "sac"))
    assert res.verdict == "replicated" and res.p_value == pytest.approx(0.05)
    assert "redq beats sac" in res.reason
    res = checks.ordering_check([1, 2, 3], [5, 6, 7], names=("redq", "sac"))
    assert res.verdict == "not_replicated" and "sac beats redq" in res.reason
    res = checks.ordering_check([1, 3, 5, 7], [2, 4, 6, 8])
    assert res.verdict == "inconclusive" and res.value == pytest.approx(6 / 16)


def test_ordering_with_diverged_seeds_in_the_winner_is_withheld() -> None:
    acct_a = SeedAccount.complete(3, diverged=1)
    res = checks.ordering_check([5, 6, 7], [1, 2, 3], ("redq", "sac"), account_a=acct_a)
    assert res.verdict == "inconclusive" and "diverged" in res.reason
    res = checks.ordering_check([5, 6, 7], [1, 2, 3], ("redq", "sac"), account_b=SeedAccount.complete(3, diverged=1))
    assert res.verdict == "replicated"  # the loser's best case only strengthens the claim


def test_ratio_check_with_fieller() -> None:
    res = checks.ratio_check([20, 20.5, 19.5], [10, 10.2, 9.8], 2.0, (1.5, 2.5), names=("redq", "sac"))
    assert res.verdict == "replicated" and res.value == pytest.approx(2.0)
    assert "mean redq / mean sac" in res.reason and res.interval.startswith("Fieller")
    res = checks.ratio_check([20, 20.5, 19.5], [10, 10.2, 9.8], 5.0, (4.0, 6.0))
    assert res.verdict == "not_replicated" and "below" in res.reason
    res = checks.ratio_check([20, 20, 20], [0.1, -0.1, 0.05], 2.0, (1.5, 2.5))
    assert res.verdict == "inconclusive" and "unbounded" in res.reason


STEPS = dict(expected=50_000.0, band=(40_000.0, 60_000.0))


def test_steps_median_inside_the_band() -> None:
    res = checks.steps_to_threshold_check([45_000, 47_000, 50_000, 52_000, 53_000, 55_000], [0] * 6,
                                          budget=100_000, **STEPS)
    assert res.verdict == "replicated" and res.ci95 == (45_000.0, 55_000.0) and res.censored == 0


def test_steps_one_of_two_censored_is_never_replicated() -> None:
    """The old rule counted the censored seed as crossing at the budget and replicated it."""
    res = checks.steps_to_threshold_check([50_000, 100_000], [0, 1], budget=100_000, **STEPS)
    assert res.verdict == "inconclusive" and res.censored == 1
    assert ">100k" in res.reason and "needs 6 seeds" in res.reason


def test_steps_five_of_ten_censored_runs_beyond_the_budget() -> None:
    t = [40_000, 42_000, 45_000, 48_000, 50_000] + [60_000] * 5
    res = checks.steps_to_threshold_check(t, [0] * 5 + [1] * 5, budget=60_000, **STEPS)
    assert res.verdict == "inconclusive" and math.isinf(res.ci95[1]) and res.censored == 5
    assert "[42k, >60k]" in res.reason


def test_steps_none_crossing() -> None:
    never = dict(values=[100_000] * 6, censored=[1] * 6, budget=100_000)
    past = checks.steps_to_threshold_check(**never, expected=120_000.0, band=(90_000.0, 150_000.0))
    assert past.verdict == "inconclusive" and "stops short of deciding" in past.reason  # the band reaches past it
    assert checks.display(past, 100_000) == ">100k"
    beyond = checks.steps_to_threshold_check(**never, **STEPS)
    assert beyond.verdict == "not_replicated" and "above" in beyond.reason  # certainly slower than the band


def test_steps_faster_is_the_suspicious_side() -> None:
    fast = checks.steps_to_threshold_check([1_000, 1_000, 1_100, 1_050, 1_020, 1_010], [0] * 6,
                                           budget=100_000, **STEPS)
    assert fast.verdict == "not_replicated" and "counting bug" in fast.reason


def test_steps_mean_statistic() -> None:
    res = checks.steps_to_threshold_check([1_000, 5_000, 30_000], [0, 0, 0], budget=100_000,
                                          statistic="mean", **STEPS)
    assert res.value == 12_000 and res.interval == "Student-t 95%" and res.ci95[0] == 0.0  # clipped at 0
    assert res.verdict == "inconclusive"
    res = checks.steps_to_threshold_check([45_000, 50_000, 100_000], [0, 0, 1], budget=100_000,
                                          statistic="mean", **STEPS)
    assert "median decides" in res.reason and res.verdict == "inconclusive"


def test_steps_against_the_papers_seeds() -> None:
    paper = Reference(50_000.0, samples=tuple(float(x) for x in np.linspace(44_000, 56_000, 10)))
    ours = np.linspace(45_000, 55_000, 12)
    res = checks.steps_to_threshold_check(ours, [0] * 12, paper, (20_000.0, 80_000.0), 100_000)
    assert res.verdict == "replicated" and "Bonferroni" in res.interval, res.reason
    res = checks.steps_to_threshold_check(ours[:6], [0] * 6, paper, (20_000.0, 80_000.0), 100_000)
    assert res.verdict == "inconclusive" and "needs 7 seeds" in res.reason  # 97.5% each side


def test_results_are_deterministic() -> None:
    samples = np.random.default_rng(0).normal(95, 8, size=7)
    assert value(samples) == value(samples)
    assert checks.ordering_check(samples, samples - 1) == checks.ordering_check(samples, samples - 1)


def test_a_censored_steps_ratio_is_only_a_bound():
    """SAC steps over REDQ steps with one SAC run that never crossed (counted at its budget): the
    interval alone would decide, but the true ratio is only bounded below, so inconclusive."""
    sac = [(900.0, False), (950.0, False), (1000.0, True)]
    redq = [(110.0, False), (120.0, False), (115.0, False)]
    res = checks.steps_ratio_check(sac, redq, 8.0, (4.0, 12.0), 3500, names=("sac", "redq"))
    plain = checks.ratio_check([t for t, _ in sac], [t for t, _ in redq], 8.0, (4.0, 12.0), names=("sac", "redq"))
    assert plain.verdict == "replicated" and res.verdict == "inconclusive"
    assert "1 of 3 sac runs never reached 3500" in res.reason and "a lower bound on" in res.reason
    both = checks.steps_ratio_check(sac, [(110.0, True)] + redq[1:], 8.0, (4.0, 12.0), 3500, names=("sac", "redq"))
    assert "no bound on" in both.reason or both.verdict == "inconclusive"
