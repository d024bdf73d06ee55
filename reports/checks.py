"""Verdicts: did we reproduce a paper's number, did we not, or can we not tell yet?

One decision rule, the equivalence rule: *replicated* only when the whole 95% interval lies
inside the tolerance band (for an at-least gate: at or above the threshold), *not replicated*
only when the whole interval lies outside it, *inconclusive* otherwise. Where the paper's seeds
are published the interval is for our value minus the paper's, so the paper's own uncertainty
counts, and the band becomes a margin around zero. Orderings ("A beats B") are decided by an
exact one-sided rank test at 5% each way. The intervals and tests live in reports.inference.

Seeds are accounted for, never filtered. A check reads the seeds its sweep asked for: any that
is missing, failed or unfinished makes it inconclusive, named. A diverged seed is a result: it
counts at its last finite evaluation (steps-to-threshold: as never crossing, unless it had), a
best case for that seed, so a verdict in its arm's favour is withheld while it is there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from reports import inference as I
from reports.inference import Interval, Reference
from reports.numbers import fmt

Verdict = Literal["replicated", "not_replicated", "inconclusive"]
REPLICATED: Verdict = "replicated"
NOT_REPLICATED: Verdict = "not_replicated"
INCONCLUSIVE: Verdict = "inconclusive"

ALPHA = 0.05
"""Level of the one-sided ordering tests, each way."""
MAX_SEEDS = 100
"""Beyond this many seeds in all we call a check undecidable rather than ask for more."""


@dataclass(frozen=True)
class SeedAccount:
    """What became of each seed a check asked for."""

    asked: tuple[int, ...]
    diverged: tuple[int, ...] = ()
    """In the estimate at their last finite evaluation; a best case for them."""
    failed: tuple[int, ...] = ()
    missing: tuple[int, ...] = ()
    """No run directory, or one the report could not read."""
    unfinished: tuple[int, ...] = ()
    """Running, interrupted, or stopped before the check's frames."""

    @classmethod
    def complete(cls, n: int, diverged: int = 0) -> "SeedAccount":
        """n seeds all read (the last ``diverged`` of them diverged): for callers with bare arrays."""
        return cls(tuple(range(n)), tuple(range(n - diverged, n)))

    @property
    def absent(self) -> tuple[int, ...]:
        return tuple(sorted(self.failed + self.missing + self.unfinished))

    def absent_note(self) -> str:
        parts = [f"{_seed_list(s)} {what}" for s, what in
                 ((self.missing, "missing"), (self.failed, "failed"), (self.unfinished, "unfinished")) if s]
        return "; ".join(parts)

    def as_dict(self) -> dict:
        return {"asked": len(self.asked), "diverged": list(self.diverged), "failed": list(self.failed),
                "missing": list(self.missing), "unfinished": list(self.unfinished)}


def _seed_list(seeds: tuple[int, ...]) -> str:
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(map(str, seeds))


@dataclass(frozen=True)
class CheckResult:
    """One check's outcome, in the shape report.json's ``observed`` and ``verdict`` need."""

    verdict: Verdict
    reason: str
    """One line a reader can act on."""
    value: float
    """Our point estimate (NaN when nothing usable was measured; inf for a censored median)."""
    ci95: tuple[float, float]
    """Our 95% interval of ``value`` (one sample); the verdict may use ``difference`` instead."""
    seeds: int
    """Seeds whose values are in the estimate (the smaller arm's for two-arm checks)."""
    interval: str = ""
    """Which interval or test decided: 'Student-t 95%', 'Welch t 95%, ours minus ...'."""
    judged: str = ""
    """What it was judged against, as the rule used it: a band, a margin, a threshold."""
    difference: tuple[float, float, float] | None = None
    """(point, lo, hi) of ours minus the paper's, when the paper's seeds are in the comparison."""
    p_value: float | None = None
    """Orderings: the one-sided p-value of the claimed direction."""
    more_seeds_needed: int | None = None
    """Inconclusive checks: additional seeds that would decide it if our mean and spread held."""
    accounts: tuple[SeedAccount, ...] = field(default_factory=tuple)
    """One per arm read (two for orderings and ratios)."""
    censored: int | None = None
    """Steps-to-threshold: seeds that never crossed within the budget."""

    @property
    def n_failed(self) -> int:
        return sum(len(a.diverged) + len(a.failed) for a in self.accounts)


def withhold_underpowered(res: CheckResult, power: float | None, seeds: int, goal: float,
                          seeds_for_goal: Callable[[], int | None] = lambda: None) -> CheckResult:
    """A value or steps check reads replicated only where its power at its seeds (the chance a
    method at the paper's value reads replicated, reports.calibration.operating) reaches ``goal``:
    below it, "inside the band" is not told apart from the luck of a check that mostly cannot
    say yes (Anderson & Maxwell 2016), so the row says so and leaves the claim to the suite
    verdict or more seeds. Per-commit gates (at-least rules on our measured seeds) are not
    judged here."""
    if res.verdict != REPLICATED or power is None or power >= goal:
        return res
    enough = seeds_for_goal()
    more = (f"; about {enough - seeds} more seed{'s' if enough - seeds != 1 else ''} give it {goal:.0%}"
            if enough else "")
    return replace(res, verdict=INCONCLUSIVE, more_seeds_needed=enough - seeds if enough else None,
                   reason=(f"{res.reason.rstrip('.')}; but at {seeds} seeds this check reads replicated for a "
                           f"method at the paper's value only {power:.0%} of the time (< {goal:.0%}), so its pass "
                           f"is not claimed: the suite verdict or more seeds decide{more}"))


# ----------------------------------------------------------------------------- formatting


def _end(x: float, open_: bool = False, budget: float | None = None) -> str:
    if math.isinf(x) and x > 0 and budget is not None:
        return f">{fmt(budget)}"
    return (">" if open_ else "") + fmt(x)


def _interval(iv: Interval, budget: float | None = None) -> str:
    return f"[{_end(iv.lo, iv.lo_open, budget)}, {_end(iv.hi, budget=budget)}]"


def _band(lo: float, hi: float) -> str:
    return f">= {fmt(lo)}" if math.isinf(hi) else f"[{fmt(lo)}, {fmt(hi)}]"


def _diverged_note(accounts: tuple[SeedAccount, ...]) -> str:
    d = [s for a in accounts for s in a.diverged]
    if not d:
        return ""
    return f"; {_seed_list(tuple(d))} diverged, counted at {'its' if len(d) == 1 else 'their'} last finite evaluation"


# ----------------------------------------------------------------------------- the rule


def equivalence(lo: float, hi: float, b_lo: float, b_hi: float, lo_open: bool = False) -> Verdict:
    """The one decision rule: inside the band, wholly outside it, or neither."""
    if math.isnan(lo) or math.isnan(hi):
        return INCONCLUSIVE
    if b_lo <= lo and hi <= b_hi:
        return REPLICATED
    if hi < b_lo or lo > b_hi or (lo_open and lo >= b_hi):
        return NOT_REPLICATED
    return INCONCLUSIVE


def _seed_gate(accounts: tuple[SeedAccount, ...], used: tuple[int, ...], min_seeds: int) -> str | None:
    """Why the seeds alone keep this check from a verdict, or None. ``used``: values per arm."""
    asked = min(len(a.asked) for a in accounts)
    if asked < min_seeds:
        return f"only {asked} seed{'s' if asked != 1 else ''} asked for, {min_seeds} required"
    notes = [a.absent_note() for a in accounts if a.absent]
    short = sum(len(a.asked) - len(a.absent) - u for a, u in zip(accounts, used))
    if short > 0:
        notes.append(f"{short} without a value")
    if notes:
        n = sum(len(a.absent) for a in accounts) + max(short, 0)
        total = sum(len(a.asked) for a in accounts)
        return f"{n} of the {total} seeds asked for cannot be read ({'; '.join(notes)})"
    return None


def _more_seeds(n: int, decided_at: Callable[[int], bool] | None) -> int | None:
    """The fewest additional seeds at which the same rule, fed our current mean and spread,
    decides: a plug-in planning figure (about even odds), None when none up to MAX_SEEDS does.
    With the centre fixed the interval only narrows as seeds are added, so once decided a count
    stays decided, and a bisection finds the first."""
    lo, hi = max(n, 1) + 1, MAX_SEEDS
    if decided_at is None or lo > hi or not decided_at(hi):
        return None
    while lo < hi:
        mid = (lo + hi) // 2
        if decided_at(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo - n


def _more_note(more: int | None, computed: bool) -> str:
    if more is not None:
        return f"; about {more} more seed{'s' if more != 1 else ''} would decide it if our mean and spread held"
    return f"; even {MAX_SEEDS} seeds with our mean and spread would not decide it" if computed else ""


@dataclass(frozen=True)
class _Estimate:
    """An interval in the units the band is judged in, and how to say it."""

    iv: Interval
    margin: tuple[float, float]
    judged: str
    ours: str
    """'mean 845 [841, 849]' or 'ours - paper -19.7 [-35.7, -3.7]'."""
    plug_in: Callable[[int], tuple[float, float]] | None = None
    """(lo, hi) at n seeds with our mean and spread, for the more-seeds figure."""
    difference: tuple[float, float, float] | None = None
    budget: float | None = None
    """Steps checks: the runs' budget, to say when it stops short of deciding."""
    budget_at: float | None = None
    """The same budget in the margin's units (minus the paper's median on a difference)."""


def _judge(est: _Estimate, own: Interval, accounts: tuple[SeedAccount, ...], used: tuple[int, ...],
           min_seeds: int, higher_is_better: bool = True,
           suspicious: str = "far better than the paper: suspect a counting bug") -> CheckResult:
    """Apply the seed gate, the equivalence rule and the diverged-seed rule to one estimate."""
    iv = est.iv
    m_lo, m_hi = est.margin

    def result(verdict: Verdict, reason: str, more: int | None = None) -> CheckResult:
        return CheckResult(verdict, reason, own.value, (own.lo, own.hi), own.n, iv.kind, est.judged,
                           est.difference, None, more, accounts)

    diverged = _diverged_note(accounts)
    why = _seed_gate(accounts, used, min_seeds)
    if why:
        return result(INCONCLUSIVE, f"{why}; {est.ours}" + diverged)
    if math.isnan(iv.lo) or math.isnan(iv.hi):
        return result(INCONCLUSIVE, f"nothing finite to judge ({est.ours})" + diverged)
    verdict = equivalence(iv.lo, iv.hi, m_lo, m_hi, iv.lo_open)
    if verdict == REPLICATED:
        if any(a.diverged for a in accounts):
            return result(INCONCLUSIVE, f"{est.ours} lies inside {est.judged}, but a diverged seed's carried value is "
                                        "a best case for it, so no replication is claimed" + diverged)
        return result(REPLICATED, f"{est.ours} lies inside {est.judged}" + diverged)
    if verdict == NOT_REPLICATED:
        above = iv.lo > m_hi or (iv.lo_open and iv.lo >= m_hi)
        tail = f": {suspicious}" if above == higher_is_better else ""
        return result(NOT_REPLICATED, f"{est.ours} lies wholly {'above' if above else 'below'} {est.judged}{tail}"
                      + diverged)
    if iv.needs > iv.n:
        more = iv.needs - iv.n
        return result(INCONCLUSIVE, f"{est.ours}: {iv.kind}" + diverged + f"; at least {more} more "
                      f"seed{'s' if more != 1 else ''} needed", more)
    if math.isinf(iv.hi) and est.budget_at is not None and est.budget_at < m_hi:
        reason = (f"{est.ours} straddles {est.judged}: the runs' budget ({fmt(est.budget)}) stops short of "
                  "deciding, the median may lie beyond it")
        return result(INCONCLUSIVE, reason + diverged)
    more = _more_seeds(own.n, None if est.plug_in is None else
                       lambda n2: equivalence(*est.plug_in(n2), m_lo, m_hi) != INCONCLUSIVE)
    side = "is unbounded and straddles" if not iv.bounded else "straddles"
    return result(INCONCLUSIVE, f"{est.ours} {side} {est.judged}" + diverged + _more_note(more, est.plug_in is not None),
                  more)


# ----------------------------------------------------------------------------- value checks


def _usable(samples: ArrayLike) -> np.ndarray:
    x = np.asarray(samples, dtype=float).ravel()
    return x[np.isfinite(x)]


def _accounts(account: SeedAccount | None, n: int) -> tuple[SeedAccount, ...]:
    return (account if account is not None else SeedAccount.complete(n),)


def _own_interval(x: np.ndarray, statistic: str) -> Interval:
    if statistic == "median":
        return I.median_interval(x)
    if statistic != "mean":
        raise ValueError(f"unknown verdict statistic {statistic!r}; expected mean or median")
    return I.t_interval(x)


def value_check(samples: ArrayLike, expected: float | Reference, band: tuple[float, float],
                statistic: str = "mean", min_seeds: int = 2, account: SeedAccount | None = None) -> CheckResult:
    """A paper's number (e.g. return@100k) against our seeds.

    With the paper's seeds (or its mean and sd over n seeds) the interval is Welch's for our mean
    minus theirs (medians: order statistics, Bonferroni), judged against the band as a margin
    around zero; with a bare published value, our own interval against the band.
    """
    ref = expected if isinstance(expected, Reference) else Reference(float(expected))
    x = _usable(samples)
    own = _own_interval(x, statistic)
    b_lo, b_hi = min(band), max(band)
    stat = statistic
    if ref.has_spread and (statistic == "mean" or ref.samples):
        d_lo, d_hi = b_lo - ref.value, b_hi - ref.value
        if statistic == "mean":
            iv = I.welch_interval(x, ref)
            sd = float(x.std(ddof=1)) if x.size > 1 else math.nan
            plug = (lambda n2: I.welch_from_moments(own.value, sd, n2, ref)) if x.size > 1 else None
        else:
            iv, plug = I.median_difference_interval(x, None, ref), None
        judged = (f"the margin [{fmt(d_lo)}, {fmt(d_hi)}] (band {_band(b_lo, b_hi)} around the paper's "
                  f"{fmt(ref.value)})")
        ours = f"ours - paper {fmt(iv.value)} {_interval(iv)} ({stat} {fmt(own.value)})"
        est = _Estimate(iv, (d_lo, d_hi), judged, ours, plug, (iv.value, iv.lo, iv.hi))
    else:
        sd = float(x.std(ddof=1)) if x.size > 1 else math.nan
        plug = (lambda n2: I.t_from_moments(own.value, sd, n2)) if statistic == "mean" and x.size > 1 else None
        note = "" if ref.has_spread or statistic == "median" else "; the paper publishes no spread, its value taken as exact"
        judged = f"the band {_band(b_lo, b_hi)} around the paper's {fmt(ref.value)}{note}"
        est = _Estimate(own, (b_lo, b_hi), judged, f"{stat} {fmt(own.value)} {_interval(own)}", plug)
    return _judge(est, own, _accounts(account, x.size), (int(x.size),), min_seeds)


def at_least_check(samples: ArrayLike, threshold: float, statistic: str = "mean", min_seeds: int = 2,
                   account: SeedAccount | None = None) -> CheckResult:
    """A one-sided gate on our own measured numbers, e.g. the ci tier's "return >= X"."""
    x = _usable(samples)
    own = _own_interval(x, statistic)
    sd = float(x.std(ddof=1)) if x.size > 1 else math.nan
    plug = (lambda n2: I.t_from_moments(own.value, sd, n2)) if statistic == "mean" and x.size > 1 else None
    est = _Estimate(own, (float(threshold), math.inf), f">= {fmt(threshold)}",
                    f"{statistic} {fmt(own.value)} {_interval(own)}", plug)
    return _judge(est, own, _accounts(account, x.size), (int(x.size),), min_seeds)


def ratio_check(a_samples: ArrayLike, b_samples: ArrayLike, expected_ratio: float, band: tuple[float, float],
                names: tuple[str, str] = ("A", "B"), min_seeds: int = 2, account_a: SeedAccount | None = None,
                account_b: SeedAccount | None = None) -> CheckResult:
    """A ratio of means (data efficiency, wall time) against the paper's, with a band.

    "Far better" assumes a larger ratio is the paper's favourable direction; pass the arms so
    that holds (REDQ return / SAC return, SAC steps / REDQ steps).
    """
    a, b = _usable(a_samples), _usable(b_samples)
    iv = I.fieller_interval(a, b)
    b_lo, b_hi = min(band), max(band)
    accounts = _accounts(account_a, a.size) + _accounts(account_b, b.size)
    est = _Estimate(iv, (b_lo, b_hi), f"the band {_band(b_lo, b_hi)} around the paper's {fmt(expected_ratio)}",
                    f"mean {names[0]} / mean {names[1]} {fmt(iv.value)} {_interval(iv)}")
    return _judge(est, iv, accounts, (int(a.size), int(b.size)), min_seeds)


def steps_ratio_check(a: list[tuple[float, bool]], b: list[tuple[float, bool]], expected_ratio: float,
                      band: tuple[float, float], threshold: float | None, names: tuple[str, str] = ("A", "B"),
                      min_seeds: int = 2, account_a: SeedAccount | None = None,
                      account_b: SeedAccount | None = None) -> CheckResult:
    """Data efficiency: mean steps-to-threshold of arm A over arm B, from (steps, censored) per
    seed. A run that never crossed counts at its budget, never dropped, which makes the ratio
    only a bound: inconclusive then, saying which way."""
    res = ratio_check([t for t, _ in a], [t for t, _ in b], expected_ratio, band, names, min_seeds,
                      account_a, account_b)
    ca, cb = sum(c for _, c in a), sum(c for _, c in b)
    if (ca or cb) and res.verdict != INCONCLUSIVE:
        which = "; ".join(f"{k} of {n} {arm} runs" for k, n, arm in ((ca, len(a), names[0]), (cb, len(b), names[1])) if k)
        bound = "a lower bound on" if not cb else "an upper bound on" if not ca else "no bound on"
        reason = (f"{which} never reached {fmt(threshold)} and count at the budget, so the ratio "
                  f"{fmt(res.value)} is {bound} the true one (paper {fmt(expected_ratio)})")
        res = replace(res, verdict=INCONCLUSIVE, reason=reason)
    return res


def ordering_check(a_samples: ArrayLike, b_samples: ArrayLike, names: tuple[str, str] = ("A", "B"),
                   min_seeds: int = 2, account_a: SeedAccount | None = None, account_b: SeedAccount | None = None,
                   seed: int = 0) -> CheckResult:
    """A claim "arm A beats arm B": replicated when a one-sided exact rank test (Mann-Whitney)
    shows A > B at 5%, not replicated when it shows B > A at 5%, inconclusive otherwise. The value
    is the probability of improvement P(A > B) (rliable's); ``seeds`` the smaller arm's count."""
    a, b = _usable(a_samples), _usable(b_samples)
    name_a, name_b = names
    n = int(min(a.size, b.size))
    accounts = _accounts(account_a, a.size) + _accounts(account_b, b.size)
    from reports.stats import probability_of_improvement

    poi = probability_of_improvement(a, b) if n else math.nan
    p_gt = I.rank_test_greater(a, b, seed) if n else math.nan
    p_lt = I.rank_test_greater(b, a, seed) if n else math.nan
    kind = f"exact one-sided Mann-Whitney test at {ALPHA:.0%} each way"
    ours = f"P({name_a} > {name_b}) {fmt(poi)} (one-sided p {fmt(p_gt)}, {a.size} vs {b.size} seeds)"
    judged = f"{name_a} > {name_b} at p <= {ALPHA:g}"

    def result(verdict: Verdict, reason: str) -> CheckResult:
        return CheckResult(verdict, reason, poi, (math.nan, math.nan), n, kind, judged, None,
                           None if math.isnan(p_gt) else p_gt, None, accounts)

    diverged = _diverged_note(accounts)
    why = _seed_gate(accounts, (int(a.size), int(b.size)), min_seeds)
    if why:
        return result(INCONCLUSIVE, f"{why}; {ours}" + diverged)
    floor = I.smallest_p(a.size, b.size)
    if floor > ALPHA:
        return result(INCONCLUSIVE, f"no ordering can be shown with {a.size} against {b.size} seeds: the smallest "
                      f"one-sided p-value a rank test reaches is {floor:.3g} > {ALPHA:g}; {ours}" + diverged)
    if p_gt <= ALPHA:
        if accounts[0].diverged:
            return result(INCONCLUSIVE, f"{ours}, but {name_a} has diverged seeds counted at a best case" + diverged)
        return result(REPLICATED, f"{ours}: {name_a} beats {name_b}" + diverged)
    if p_lt <= ALPHA:
        if len(accounts) > 1 and accounts[1].diverged:
            return result(INCONCLUSIVE, f"{ours}, {name_b} ahead, but {name_b} has diverged seeds counted at a "
                          "best case" + diverged)
        return result(NOT_REPLICATED, f"{ours}: {name_b} beats {name_a} (p {fmt(p_lt)})" + diverged)
    return result(INCONCLUSIVE, f"{ours}: no ordering shown either way" + diverged)


# ----------------------------------------------------------------------------- steps to threshold


def steps_to_threshold_check(values: ArrayLike, censored: ArrayLike, expected: float | Reference,
                             band: tuple[float, float], budget: float, min_seeds: int = 2,
                             account: SeedAccount | None = None, statistic: str = "median") -> CheckResult:
    """Env steps to reach a return threshold, over seeds, with seeds that never crossed censored.

    A censored seed is only known to lie beyond the budget (printed '>125k'). The median's
    interval comes from order statistics and may run beyond the budget; with the paper's per-seed
    crossings it is for our median minus theirs (Bonferroni). A mean (Student-t, clipped at 0
    steps) needs every seed to have crossed: a censored seed's steps are unknown, so no interval
    bounds the mean. Fewer steps is better: "far better than the paper" is below the band.
    """
    ref = expected if isinstance(expected, Reference) else Reference(float(expected))
    t = np.asarray(values, dtype=float).ravel()
    c = np.asarray(censored, dtype=bool).ravel()
    if t.shape != c.shape:
        raise ValueError(f"values and censored differ in length: {t.size} vs {c.size}")
    keep = np.isfinite(t)
    t, c = t[keep], c[keep]
    b_lo, b_hi = min(band), max(band)
    k = int(c.sum())
    cens = f", {k} of {t.size} seeds censored at >{fmt(budget)}" if k else ""
    accounts = _accounts(account, t.size)
    if statistic == "mean" and not k:
        own = I.t_interval(t)
        own = replace(own, lo=max(own.lo, 0.0))  # steps are never negative: the clip keeps coverage
        sd = float(t.std(ddof=1)) if t.size > 1 else math.nan

        def plug(n2: int) -> tuple[float, float]:
            lo, hi = I.t_from_moments(own.value, sd, n2)
            return max(lo, 0.0), hi

        est = _Estimate(own, (b_lo, b_hi), f"the band {_band(b_lo, b_hi)} around the paper's {fmt(ref.value)}",
                        f"mean steps {fmt(own.value)} {_interval(own)}", plug if t.size > 1 else None)
        return replace(_judge(est, own, accounts, (int(t.size),), min_seeds, higher_is_better=False), censored=0)
    # A median, or a mean with censored seeds: their steps are unknown, so the median decides.
    instead = "; the mean of censored steps is unknown, so the median decides" if statistic == "mean" else ""
    own = I.median_interval(t, c)
    value = _end(own.value, budget=budget)
    if ref.samples:
        iv = I.median_difference_interval(t, c, ref)
        d_lo, d_hi = b_lo - ref.value, b_hi - ref.value
        judged = (f"the margin [{fmt(d_lo)}, {fmt(d_hi)}] (band {_band(b_lo, b_hi)} around the paper's median "
                  f"{fmt(ref.value)})")
        ours = f"median steps {value}{cens}{instead}; ours - paper {_interval(iv)}"
        est = _Estimate(iv, (d_lo, d_hi), judged, ours, None, (iv.value, iv.lo, iv.hi), budget, budget - ref.value)
    else:
        judged = f"the band {_band(b_lo, b_hi)} around the paper's {fmt(ref.value)}"
        est = _Estimate(own, (b_lo, b_hi), judged, f"median steps {value} {_interval(own, budget)}{cens}{instead}",
                        None, None, budget, budget)
    return replace(_judge(est, own, accounts, (int(t.size),), min_seeds, higher_is_better=False), censored=k)


def display(res: CheckResult, budget: float | None = None) -> str:
    """'845 [841, 849]', or '>125k' for a median beyond the budget; never a nan or an infinite
    interval: where there is no value or no interval it says why ('no seed with a value',
    '63.2 (1 seed: no interval)')."""
    if math.isinf(res.value) and res.value > 0:
        return f">{fmt(budget)}" if budget is not None else "beyond the budget"
    if math.isnan(res.value):
        return "no value (no seed reached these frames)" if res.seeds == 0 else "no value"
    lo, hi = res.ci95
    if math.isnan(lo) or math.isnan(hi) or (math.isinf(lo) and math.isinf(hi)):
        why = f"{res.seeds} seed{'s' if res.seeds != 1 else ''}: no interval" if res.seeds < 2 else "no interval"
        return f"{fmt(res.value)} ({why})"
    return f"{fmt(res.value)} [{_end(lo)}, {_end(hi, budget=budget)}]"
