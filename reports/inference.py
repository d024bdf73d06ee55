"""The intervals and tests a verdict rests on, chosen for their coverage at 2 to 10 seeds.

rliable's percentile bootstrap (``reports.stats``) describes a sweep, but with 2 or 3 seeds its
interval is exactly [min, max] and covers the true mean about half the time. Each interval here
has a known coverage at small n, measured by ``replicate bench verdicts``: Student-t for a mean,
Welch's standard error with Hsu's conservative degrees of freedom for a difference of
means (ours against the paper's seeds), order statistics for a
median (distribution-free, with right-censored values), Fieller's for a ratio of means. Orderings
use an exact one-sided rank test, regressions a one-sided Welch test with Holm's correction.
Every interval is 95%. Nothing here reads files, keeps state or draws random numbers unseeded.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats
from numpy.typing import ArrayLike

CONFIDENCE = 0.95
INF = math.inf


@dataclass(frozen=True)
class Interval:
    """A point estimate and its interval; an end is -inf/inf where the data cannot bound it."""

    value: float
    lo: float
    hi: float
    n: int
    """Seeds the estimate rests on (ours; the paper's are in ``kind``)."""
    kind: str
    """What the interval is, for the report row: 'Student-t 95%', 'Welch t 95% ...'."""
    lo_open: bool = False
    """True when ``lo`` is a censoring time the value lies strictly beyond ('>125k')."""
    needs: int = 0
    """Seeds any interval of this kind needs (2 for a mean, 6 for a median at 95%), when ``n`` is short."""

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.lo) and math.isfinite(self.hi)


@dataclass(frozen=True)
class Reference:
    """The paper's side of a comparison: its seeds' values where they are published, else the
    mean with its standard deviation over ``n`` seeds, else a bare value (taken as exact)."""

    value: float
    sd: float | None = None
    n: int | None = None
    samples: tuple[float, ...] = ()
    censored: tuple[bool, ...] = ()
    """For per-seed steps-to-threshold values: which seeds never crossed (censored)."""

    @property
    def has_spread(self) -> bool:
        if self.samples:
            return len(self.samples) >= 2
        return self.sd is not None and self.n is not None and self.n >= 2

    def moments(self) -> tuple[float, float, int]:
        """(mean, sample sd, n) of the paper's seeds."""
        if self.samples:
            x = np.asarray(self.samples, dtype=float)
            return float(x.mean()), float(x.std(ddof=1)), int(x.size)
        return float(self.value), float(self.sd), int(self.n)

    def describe(self) -> str:
        if self.samples:
            return f"the paper's {len(self.samples)} seeds"
        if self.has_spread:
            return f"the paper's mean and sd over {self.n} seeds"
        return "the paper's value, taken as exact (no spread published)"


def _finite(x: ArrayLike) -> np.ndarray:
    a = np.asarray(x, dtype=float).ravel()
    return a[np.isfinite(a)]


def _two_sided(confidence: float) -> float:
    return 1.0 - (1.0 - confidence) / 2.0


@functools.lru_cache(maxsize=4096)
def t_quantile(q: float, df: float) -> float:
    """Student-t quantile, cached: the simulations that measure the rules (reports.calibration)
    ask for the same few (q, df) pairs hundreds of thousands of times."""
    return float(scipy.stats.t.ppf(q, df))


# ----------------------------------------------------------------------------- means


def t_from_moments(mean: float, sd: float, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """(lo, hi) of the Student-t interval for a mean from its sample mean, sd and count."""
    if n < 2:
        return -INF, INF
    half = t_quantile(_two_sided(confidence), n - 1) * sd / math.sqrt(n)
    return mean - half, mean + half


def t_interval(x: ArrayLike, confidence: float = CONFIDENCE) -> Interval:
    """Student-t interval for the mean: exact coverage on normal seeds at any n >= 2."""
    a = _finite(x)
    if a.size == 0:
        return Interval(math.nan, math.nan, math.nan, 0, "no seeds")
    m = float(a.mean())
    sd = float(a.std(ddof=1)) if a.size > 1 else math.nan
    lo, hi = t_from_moments(m, sd, a.size, confidence)
    kind = f"Student-t {confidence:.0%}" if a.size > 1 else "none (one seed has no spread)"
    return Interval(m, lo, hi, int(a.size), kind, needs=2 if a.size < 2 else 0)


def welch_from_moments(mean: float, sd: float, n: int, ref: Reference,
                       confidence: float = CONFIDENCE) -> tuple[float, float]:
    """(lo, hi) of the unequal-variance interval for our mean minus the paper's, from our moments.

    Welch's standard error with Hsu's degrees of freedom, min(n, n_paper) - 1: Welch-Satterthwaite
    covers only 89-91% when one side has 2 seeds (measured), Hsu's never less than 95% on
    normal seeds, at the price of width at 2 or 3 seeds.
    """
    if n < 2:
        return -INF, INF
    p_mean, p_sd, p_n = ref.moments()
    va, vb = sd * sd / n, p_sd * p_sd / p_n
    se = math.sqrt(va + vb)
    if se == 0:
        d = mean - p_mean
        return d, d
    half = t_quantile(_two_sided(confidence), min(n, p_n) - 1) * se
    d = mean - p_mean
    return d - half, d + half


def welch_interval(x: ArrayLike, ref: Reference, confidence: float = CONFIDENCE) -> Interval:
    """Interval for mean(ours) - mean(paper's seeds): Welch's standard error, Hsu's df."""
    a = _finite(x)
    p_mean = ref.moments()[0]
    if a.size == 0:
        return Interval(math.nan, math.nan, math.nan, 0, "no seeds")
    m = float(a.mean())
    sd = float(a.std(ddof=1)) if a.size > 1 else math.nan
    lo, hi = welch_from_moments(m, sd, a.size, ref, confidence)
    return Interval(m - p_mean, lo, hi, int(a.size), f"Welch-Hsu t {confidence:.0%}, ours minus {ref.describe()}",
                    needs=2 if a.size < 2 else 0)


# ----------------------------------------------------------------------------- medians, censoring


@functools.lru_cache(maxsize=1024)
def order_statistic_rank(n: int, confidence: float = CONFIDENCE) -> int:
    """The largest k with P(x(k) <= median <= x(n-k+1)) >= confidence, or 0 when none exists
    (fewer than 6 seeds at 95%: even [min, max] covers only 1 - 2^(1-n))."""
    alpha = (1.0 - confidence) / 2.0
    k = 0
    while k + 1 <= (n + 1) // 2 and scipy.stats.binom.cdf(k, n, 0.5) <= alpha:
        k += 1
    return k


@functools.lru_cache(maxsize=64)
def min_seeds_for_median(confidence: float = CONFIDENCE) -> int:
    n = 1
    while order_statistic_rank(n, confidence) == 0:
        n += 1
    return n


def km_median(values: ArrayLike, censored: ArrayLike) -> float:
    """Kaplan-Meier median (scipy's ``ecdf`` on ``CensoredData``); inf when the survival never
    falls to one half, i.e. at least half the seeds are censored."""
    t = np.asarray(values, dtype=float).ravel()
    c = np.asarray(censored, dtype=bool).ravel()
    if t.size == 0:
        return math.nan
    if not (~c).any():
        return INF
    sf = scipy.stats.ecdf(scipy.stats.CensoredData(uncensored=t[~c], right=t[c])).sf
    below = sf.quantiles[sf.probabilities <= 0.5 + 1e-12]
    return float(below[0]) if below.size else INF


def median_interval(values: ArrayLike, censored: ArrayLike | None = None,
                    confidence: float = CONFIDENCE) -> Interval:
    """Distribution-free interval [x(k), x(n-k+1)] for the median from order statistics.

    A censored value is only known to lie beyond its censoring time, so the lower end is the k-th
    smallest observed value (censored ones at their censoring time: then 'beyond' it, lo_open)
    and the upper end the (n-k+1)-th smallest *uncensored* value, or inf when too few crossed.
    Valid whatever the censoring times, exact coverage >= ``confidence`` for continuous data.
    """
    t = np.asarray(values, dtype=float).ravel()
    c = np.zeros(t.shape, bool) if censored is None else np.asarray(censored, dtype=bool).ravel()
    keep = ~np.isnan(t)
    t, c = t[keep], c[keep]
    n = int(t.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, "no seeds")
    point = km_median(t, c) if c.any() else float(np.median(t))
    k = order_statistic_rank(n, confidence)
    need = min_seeds_for_median(confidence)
    if k == 0:
        return Interval(point, -INF, INF, n, f"none (a median's {confidence:.1%} interval needs {need} seeds)",
                        needs=need)
    order = np.argsort(t, kind="stable")
    lo = float(t[order][k - 1])
    lo_open = bool(c[order][k - 1])
    crossed = np.sort(t[~c])
    hi = float(crossed[n - k]) if crossed.size >= n - k + 1 else INF
    kind = f"order statistics {confidence:.0%} (x({k}), x({n - k + 1}) of {n})"
    if c.any():
        kind += f", {int(c.sum())} censored"
    return Interval(point, lo, hi, n, kind, lo_open)


def median_difference_interval(values: ArrayLike, censored: ArrayLike | None, ref: Reference,
                               confidence: float = CONFIDENCE) -> Interval:
    """Interval for median(ours) - median(paper's seeds): each side's order-statistic interval at
    1 - (1 - confidence) / 2, combined (Bonferroni), so the difference covers at >= confidence."""
    each = _two_sided(confidence)
    ours = median_interval(values, censored, each)
    theirs = median_interval(ref.samples, ref.censored or None, each)
    lo, hi = ours.lo - theirs.hi, ours.hi - theirs.lo  # infinite ends stay infinite
    kind = (f"order statistics, ours minus the paper's {len(ref.samples)} seeds, each side at {each:.1%} "
            f"(Bonferroni: the difference >= {confidence:.0%})")
    if ours.needs > ours.n or theirs.needs > theirs.n:
        kind = ours.kind if ours.needs > ours.n else f"none (the paper's {theirs.kind[6:-1]})"
    return Interval(ours.value - theirs.value, lo, hi, ours.n, kind, ours.lo_open, max(ours.needs, theirs.needs))


# ----------------------------------------------------------------------------- ratios


def fieller_interval(a: ArrayLike, b: ArrayLike, confidence: float = CONFIDENCE) -> Interval:
    """Fieller's interval for mean(a) / mean(b), two independent samples, with min(n) - 1
    degrees of freedom (conservative). Unbounded when mean(b) is not clearly away from zero."""
    x, y = _finite(a), _finite(b)
    if x.size == 0 or y.size == 0 or y.mean() == 0:
        return Interval(math.nan, math.nan, math.nan, int(min(x.size, y.size)), "no seeds")
    ma, mb = float(x.mean()), float(y.mean())
    n = int(min(x.size, y.size))
    point = ma / mb
    kind = f"Fieller {confidence:.0%} (df {n - 1})"
    if n < 2:
        return Interval(point, -INF, INF, n, "none (one seed has no spread)", needs=2)
    va, vb = float(x.var(ddof=1)) / x.size, float(y.var(ddof=1)) / y.size
    t2 = t_quantile(_two_sided(confidence), n - 1) ** 2
    qa = mb * mb - t2 * vb
    qb = -2.0 * ma * mb
    qc = ma * ma - t2 * va
    if qa <= 0:
        return Interval(point, -INF, INF, n, kind + ": the denominator is not clearly away from 0")
    disc = qb * qb - 4 * qa * qc
    root = math.sqrt(max(disc, 0.0))
    return Interval(point, (-qb - root) / (2 * qa), (-qb + root) / (2 * qa), n, kind)


# ----------------------------------------------------------------------------- tests


def smallest_p(n_a: int, n_b: int) -> float:
    """The smallest one-sided p-value a rank test can reach with these seed counts."""
    return 1.0 / math.comb(n_a + n_b, n_a) if n_a and n_b else 1.0


EXACT_PARTITIONS = 200_000
"""Above this many ways to split the seeds, a tied rank test is a seeded Monte Carlo one."""


def rank_test_greater(a: ArrayLike, b: ArrayLike, seed: int = 0) -> float:
    """One-sided p-value that A's values tend to exceed B's (Mann-Whitney U).

    Exact: scipy's exact U distribution without ties, a permutation test over the midranks with
    ties (every split enumerated up to EXACT_PARTITIONS, else 99,999 seeded resamples).
    """
    x, y = _finite(a), _finite(b)
    if x.size == 0 or y.size == 0:
        return math.nan
    pooled = np.concatenate([x, y])
    if np.unique(pooled).size == pooled.size:
        return float(scipy.stats.mannwhitneyu(x, y, alternative="greater", method="exact").pvalue)
    ranks = scipy.stats.rankdata(pooled)
    exact = math.comb(pooled.size, x.size)
    if min(x.size, y.size) < 2:  # scipy's permutation_test wants two or more a side: enumerate the splits
        from itertools import combinations

        observed = ranks[: x.size].sum()
        sums = np.array([ranks[list(c)].sum() for c in combinations(range(pooled.size), x.size)])
        return float(np.mean(sums >= observed - 1e-9))
    res = scipy.stats.permutation_test(
        (ranks[: x.size], ranks[x.size:]), lambda u, v, axis: np.sum(u, axis=axis), vectorized=True,
        permutation_type="independent", alternative="greater",
        n_resamples=exact if exact <= EXACT_PARTITIONS else 99_999, rng=np.random.default_rng(seed))
    return float(res.pvalue)


def welch_test_less(new: ArrayLike, old: ArrayLike) -> float:
    """One-sided Welch p-value that the new seeds' mean is below the old ones'; nan when either
    side has fewer than two seeds."""
    x, y = _finite(new), _finite(old)
    if x.size < 2 or y.size < 2:
        return math.nan
    if x.std() == 0 and y.std() == 0:
        return 0.0 if x.mean() < y.mean() else 1.0
    return float(scipy.stats.ttest_ind(x, y, equal_var=False, alternative="less").pvalue)


def welch_detectable_drop(new: ArrayLike, old: ArrayLike, alpha: float, power: float = 0.8) -> float:
    """The smallest true drop of the mean that the one-sided Welch test at level ``alpha`` detects
    with probability ``power``, if both sides spread as their seeds do (Welch-Satterthwaite df): a
    planning figure a "no change" is read against. inf when either side has fewer than two seeds."""
    x, y = _finite(new), _finite(old)
    if x.size < 2 or y.size < 2:
        return math.inf
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    se = math.sqrt(vx + vy)
    if se == 0.0:
        return 0.0
    df = (vx + vy) ** 2 / (vx * vx / (x.size - 1) + vy * vy / (y.size - 1))
    return float((scipy.stats.t.ppf(1 - alpha, df) + scipy.stats.t.ppf(power, df)) * se)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values: rejecting where adjusted p <= alpha keeps the chance of
    any false rejection in the family at most alpha. NaNs stay NaN and do not count."""
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, math.nan)
    idx = np.flatnonzero(~np.isnan(p))
    m = idx.size
    running = 0.0
    for rank, i in enumerate(idx[np.argsort(p[idx], kind="stable")]):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()
