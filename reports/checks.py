"""Verdicts: did we reproduce a paper's number, did we not, or can we not tell yet?

Every check has three outcomes, never a bare pass/fail. "inconclusive" is the honest answer when
there are too few usable seeds, the budget was not reached, or our interval straddles the
tolerance band; it then says roughly how many more seeds would decide it. Failed or diverged seeds
are never silently dropped: they are counted and named in the reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from reports import stats

Verdict = Literal["replicated", "not_replicated", "inconclusive"]
REPLICATED: Verdict = "replicated"
NOT_REPLICATED: Verdict = "not_replicated"
INCONCLUSIVE: Verdict = "inconclusive"

MAX_SEEDS = 100
"""Beyond this many seeds in total we call a check undecidable rather than ask for more."""


@dataclass(frozen=True)
class CheckResult:
    """One check's outcome, in the shape report.json's `observed` and `verdict` need."""

    verdict: Verdict
    """replicated | not_replicated | inconclusive."""
    reason: str
    """One line a reader can act on."""
    value: float
    """Our point estimate (NaN when nothing usable was measured)."""
    ci95: tuple[float, float]
    """Our bootstrap interval of `value`."""
    seeds: int
    """Usable seeds the estimate rests on."""
    n_failed: int
    """Seeds that failed or diverged, excluded from the estimate but stated."""
    more_seeds_needed: int | None
    """For inconclusive checks: about how many *additional* seeds would decide it; None otherwise
    or when no sensible number would."""


def _fmt(x: float) -> str:
    if x is None or not math.isfinite(x):
        return "nan"
    ax = abs(x)
    if ax >= 1e6:
        return f"{x / 1e6:.3g}M"
    if ax >= 1e4:
        return f"{x / 1e3:.4g}k"
    return f"{x:.4g}"


def _interval(lo: float, hi: float) -> str:
    return f"[{_fmt(lo)}, {_fmt(hi)}]"


def _usable(samples: ArrayLike, n_failed: int) -> tuple[np.ndarray, int]:
    """Finite samples, with non-finite ones (a diverged seed's NaN) added to the failed count."""
    x = np.asarray(samples, dtype=float).ravel()
    keep = np.isfinite(x)
    return x[keep], int(n_failed) + int((~keep).sum())


def _failed_note(n_failed: int) -> str:
    return f"; {n_failed} seed{'s' if n_failed != 1 else ''} failed or diverged and excluded" if n_failed else ""


def _gate(n: int, n_failed: int, min_seeds: int, budget_reached: bool) -> str | None:
    """Why this check cannot be decided at all, or None when it can."""
    if n < min_seeds:
        return f"only {n} usable seed{'s' if n != 1 else ''}, {min_seeds} required" + _failed_note(n_failed)
    if not budget_reached:
        return "the runs stopped before the protocol's budget" + _failed_note(n_failed)
    return None


def _seeds_to_decide(n: int, ci: tuple[float, float], distance: float) -> int | None:
    """Additional seeds until the half-width, shrinking as sqrt(n / n'), falls below `distance`.

    A rough planning figure (it assumes the centre stays put), not a power analysis.
    """
    half = (ci[1] - ci[0]) / 2.0
    if not (math.isfinite(half) and math.isfinite(distance)) or distance <= 0 or n <= 0:
        return None
    if half <= 0:
        return None
    total = math.ceil(n * (half / distance) ** 2 - 1e-9)
    total = max(total, n + 1)
    return total - n if total <= MAX_SEEDS else None


def _more_note(more: int | None) -> str:
    return f"; about {more} more seeds would decide it" if more is not None else "; more seeds are unlikely to decide it"


def _banded(
    value: float,
    ci: tuple[float, float],
    expected: float,
    band: tuple[float, float],
    n: int,
    n_failed: int,
    what: str,
    higher_is_better: bool = True,
) -> CheckResult:
    """The shared rule for a number with a tolerance band around the paper's value."""
    lo, hi = ci
    b_lo, b_hi = min(band), max(band)
    ours = f"{what} {_fmt(value)} {_interval(lo, hi)}"
    paper = f"paper's band {_interval(b_lo, b_hi)} around {_fmt(expected)}"
    failed = _failed_note(n_failed)

    def result(verdict: Verdict, reason: str, more: int | None = None) -> CheckResult:
        return CheckResult(verdict, reason, value, (lo, hi), n, n_failed, more)

    if not (math.isfinite(lo) and math.isfinite(hi)):
        return result(INCONCLUSIVE, f"{what} has no finite interval (paper {_fmt(expected)})" + failed)
    if b_lo <= lo and hi <= b_hi:
        return result(REPLICATED, f"{ours} lies inside the {paper}" + failed)
    if lo <= expected <= hi:
        # Consistent with the paper, but only a verdict when we are at least as precise as the
        # band: an interval wider than the band would "replicate" almost anything.
        if hi - lo <= b_hi - b_lo:
            return result(REPLICATED, f"{ours} contains the paper's {_fmt(expected)} (band {_interval(b_lo, b_hi)})" + failed)
        more = _seeds_to_decide(n, ci, (b_hi - b_lo) / 2.0)
        return result(INCONCLUSIVE, f"{ours} contains the paper's {_fmt(expected)} but is wider than the band "
                      f"{_interval(b_lo, b_hi)}" + failed + _more_note(more), more)
    above = lo > b_hi
    if above or hi < b_lo:
        better = above == higher_is_better
        side = "above" if above else "below"
        tail = ": far better than the paper: suspect a counting bug" if better else ""
        return result(NOT_REPLICATED, f"{ours} lies wholly {side} the {paper}{tail}" + failed)
    centre = (lo + hi) / 2.0
    if b_lo < centre < b_hi:
        distance = min(centre - b_lo, b_hi - centre)
    else:
        distance = max(b_lo - centre, centre - b_hi)
    more = _seeds_to_decide(n, ci, distance)
    return result(INCONCLUSIVE, f"{ours} straddles an edge of the {paper}" + failed + _more_note(more), more)


def _undecided(reason: str, value: float, ci: tuple[float, float], n: int, n_failed: int) -> CheckResult:
    return CheckResult(INCONCLUSIVE, reason, value, ci, n, n_failed, None)


def _name(statistic: str | Callable) -> str:
    return statistic if isinstance(statistic, str) else getattr(statistic, "__name__", "statistic")


def value_check(
    samples: ArrayLike,
    expected: float,
    band: tuple[float, float],
    statistic: str | Callable = "mean",
    min_seeds: int = 3,
    budget_reached: bool = True,
    n_failed: int = 0,
    seed: int | np.random.Generator = 0,
    n_resamples: int = 10_000,
) -> CheckResult:
    """A paper's number (e.g. return@100k) against our seeds' bootstrap interval.

    Replicated when our interval lies inside the band, or contains the paper's value and is no
    wider than the band; not replicated when our interval misses the band entirely.
    """
    x, n_failed = _usable(samples, n_failed)
    value, lo, hi = stats.bootstrap_ci(x, statistic, n_resamples, 0.95, seed)
    why = _gate(x.size, n_failed, min_seeds, budget_reached)
    if why:
        return _undecided(why, value, (lo, hi), x.size, n_failed)
    return _banded(value, (lo, hi), expected, band, x.size, n_failed, _name(statistic))


def at_least_check(
    samples: ArrayLike,
    threshold: float,
    statistic: str | Callable = "mean",
    min_seeds: int = 3,
    budget_reached: bool = True,
    n_failed: int = 0,
    seed: int | np.random.Generator = 0,
    n_resamples: int = 10_000,
) -> CheckResult:
    """One-sided gate on our own measured numbers, e.g. the CI tier's "return >= X"."""
    x, n_failed = _usable(samples, n_failed)
    value, lo, hi = stats.bootstrap_ci(x, statistic, n_resamples, 0.95, seed)
    why = _gate(x.size, n_failed, min_seeds, budget_reached)
    if why:
        return _undecided(why, value, (lo, hi), x.size, n_failed)
    ours = f"{_name(statistic)} {_fmt(value)} {_interval(lo, hi)}"
    failed = _failed_note(n_failed)
    if lo >= threshold:
        return CheckResult(REPLICATED, f"{ours} is wholly >= {_fmt(threshold)}" + failed, value, (lo, hi), x.size, n_failed, None)
    if hi < threshold:
        return CheckResult(NOT_REPLICATED, f"{ours} is wholly < {_fmt(threshold)}" + failed, value, (lo, hi), x.size, n_failed, None)
    more = _seeds_to_decide(x.size, (lo, hi), abs((lo + hi) / 2.0 - threshold))
    reason = f"{ours} straddles {_fmt(threshold)}" + failed + _more_note(more)
    return CheckResult(INCONCLUSIVE, reason, value, (lo, hi), x.size, n_failed, more)


def ordering_check(
    a_samples: ArrayLike,
    b_samples: ArrayLike,
    names: tuple[str, str] = ("A", "B"),
    min_seeds: int = 3,
    budget_reached: bool = True,
    n_failed: int = 0,
    seed: int | np.random.Generator = 0,
    n_resamples: int = 10_000,
) -> CheckResult:
    """A claim "arm A beats arm B", judged on the probability of improvement P(A > B).

    `seeds` is the smaller arm's usable count, since that limits the comparison.
    """
    a, n_failed = _usable(a_samples, n_failed)
    b, n_failed = _usable(b_samples, n_failed)
    n = min(a.size, b.size)
    value, lo, hi = stats.probability_of_improvement_ci(a, b, n_resamples, 0.95, seed)
    why = _gate(n, n_failed, min_seeds, budget_reached)
    if why:
        return _undecided(why, value, (lo, hi), n, n_failed)
    name_a, name_b = names
    ours = f"P({name_a} > {name_b}) {_fmt(value)} {_interval(lo, hi)}"
    failed = _failed_note(n_failed)
    if lo > 0.5:
        return CheckResult(REPLICATED, f"{ours} lies above 0.5" + failed, value, (lo, hi), n, n_failed, None)
    if hi < 0.5:
        reason = f"{ours} lies below 0.5: {name_b} beats {name_a}" + failed
        return CheckResult(NOT_REPLICATED, reason, value, (lo, hi), n, n_failed, None)
    more = _seeds_to_decide(n, (lo, hi), abs((lo + hi) / 2.0 - 0.5))
    reason = f"{ours} straddles 0.5" + failed + _more_note(more)
    return CheckResult(INCONCLUSIVE, reason, value, (lo, hi), n, n_failed, more)


def ratio_check(
    a_samples: ArrayLike,
    b_samples: ArrayLike,
    expected_ratio: float,
    band: tuple[float, float],
    names: tuple[str, str] = ("A", "B"),
    min_seeds: int = 3,
    budget_reached: bool = True,
    n_failed: int = 0,
    seed: int | np.random.Generator = 0,
    n_resamples: int = 10_000,
) -> CheckResult:
    """A ratio of means (data efficiency, wall time) against the paper's, with a band.

    The wording "far better" assumes a larger ratio is the paper's favourable direction; pass the
    arms so that holds (e.g. REDQ return / SAC return, SAC wall time / REDQ wall time).
    """
    a, n_failed = _usable(a_samples, n_failed)
    b, n_failed = _usable(b_samples, n_failed)
    n = min(a.size, b.size)
    value, lo, hi = stats.ratio_of_means_ci(a, b, n_resamples, 0.95, seed)
    why = _gate(n, n_failed, min_seeds, budget_reached)
    if why:
        return _undecided(why, value, (lo, hi), n, n_failed)
    return _banded(value, (lo, hi), expected_ratio, band, n, n_failed, f"mean {names[0]} / mean {names[1]}")


def steps_to_threshold_check(
    values: ArrayLike,
    censored: ArrayLike,
    expected: float,
    band: tuple[float, float],
    budget: float,
    min_seeds: int = 3,
    budget_reached: bool = True,
    n_failed: int = 0,
    seed: int | np.random.Generator = 0,
    n_resamples: int = 10_000,
) -> CheckResult:
    """Env steps to reach a return threshold, with runs that never reached it censored.

    Fewer steps is better here, so "far better than the paper" means our interval lies below the
    band. Censored runs count at the budget, which biases our interval low (towards "faster").
    """
    t = np.asarray(values, dtype=float).ravel()
    c = np.asarray(censored, dtype=bool).ravel()
    if t.shape != c.shape:
        raise ValueError(f"values and censored differ in length: {t.size} vs {c.size}")
    keep = np.isfinite(t)
    t, c = t[keep], c[keep]
    n_failed = int(n_failed) + int((~keep).sum())
    n, k = int(t.size), int(c.sum())
    summary = stats.censored_summary(t, c, budget, n_resamples, 0.95, seed)
    value, ci = summary.median, summary.ci95
    why = _gate(n, n_failed, min_seeds, budget_reached)
    if why:
        return _undecided(why, value, ci, n, n_failed)
    b_lo, b_hi = min(band), max(band)
    failed = _failed_note(n_failed)
    censored_note = f"; {k} of {n} seeds censored at the budget" if k else ""
    if budget < b_lo:
        reason = f"budget {_fmt(budget)} is below the {_interval(b_lo, b_hi)} band of the paper's {_fmt(expected)}"
        return _undecided(reason + failed, value, ci, n, n_failed)
    if summary.median_censored:
        if expected <= budget and b_lo < budget:  # the paper got there within the budget; ours did not
            reason = (
                f"{k} of {n} seeds never reached the threshold within {_fmt(budget)} steps"
                f" (paper {_fmt(expected)})" + failed
            )
            return CheckResult(NOT_REPLICATED, reason, value, ci, n, n_failed, None)
        reason = f"median beyond the budget {_fmt(budget)}, as is the paper's {_fmt(expected)}" + failed
        return _undecided(reason, value, ci, n, n_failed)
    res = _banded(value, ci, expected, (b_lo, b_hi), n, n_failed, "median steps", higher_is_better=False)
    return CheckResult(res.verdict, res.reason + censored_note, value, ci, n, n_failed, res.more_seeds_needed)
