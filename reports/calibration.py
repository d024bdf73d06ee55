"""Simulated sweeps whose answer is known: how often each verdict rule says what.

Every rate here runs the real rule (``reports.checks``, ``reports.inference``, ``reports.history``)
on seeds drawn from a stated model, with a fixed random seed, so the figures are reproducible:

- coverage: how often an interval holds the true value (goal >= 93% at every seed count);
- false replicated: a true value a quarter band outside the band, called replicated (goal <= 5%);
- false not replicated: a true value at the paper's, called not replicated (goal <= 5%);
- false ordering: no true difference, "A beats B" called (goal <= 5%);
- false regression: no true change, a paper's night flags a regression (goal <= 5% a night;
  reports.history.false_regression_rate);
- power: a method at the paper's value, called replicated, per protocol tier (goal >= 80%).

``replicate bench verdicts`` prints them; the README carries the table.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Callable

import numpy as np

from reports import checks as C
from reports import inference as I
from reports import stats

SEED_COUNTS = (2, 3, 5, 10)
STALL_FRACTION = 0.2
"""Skewed seeds: this share of seeds stalls, far below the others (a common RL failure)."""


def draw(rng: np.random.Generator, n: int, mean: float = 0.0, sd: float = 1.0, skewed: bool = False,
         size: int | None = None) -> np.ndarray:
    """Seeds from N(mean, sd), or with STALL_FRACTION of them stalled at mean - 4 sd (N(., sd/4))."""
    shape = (n,) if size is None else (size, n)
    x = rng.normal(mean, sd, shape)
    if skewed:
        stall = rng.random(shape) < STALL_FRACTION
        x = np.where(stall, rng.normal(mean - 4 * sd, sd / 4, shape), x)
    return x


def true_mean(mean: float = 0.0, sd: float = 1.0, skewed: bool = False) -> float:
    return mean - 4 * sd * STALL_FRACTION if skewed else mean


def rate(outcomes: list[bool]) -> float:
    return float(np.mean(outcomes)) if outcomes else math.nan


# ----------------------------------------------------------------------------- intervals


def coverage(n: int, reps: int, rng: np.random.Generator, skewed: bool = False, method: str = "t") -> float:
    """How often the interval for the mean of n seeds holds the true mean."""
    mu = true_mean(skewed=skewed)
    hits = []
    for x in draw(rng, n, skewed=skewed, size=reps):
        if method == "t":
            iv = I.t_interval(x)
            lo, hi = iv.lo, iv.hi
        else:  # the percentile bootstrap the report used before (rliable's, for comparison)
            _, lo, hi = stats.bootstrap_ci(x, "mean", 1000, 0.95, rng)
        hits.append(lo <= mu <= hi)
    return rate(hits)


def median_coverage(n: int, reps: int, rng: np.random.Generator, censor_at: float | None = None) -> float:
    """Order-statistic interval for the median (right-censored at ``censor_at``): coverage of the
    true median 0 of N(0, 1); an unbounded interval (too few seeds) covers trivially, so n < 6
    reads 1.0 and says nothing."""
    hits = []
    for x in draw(rng, n, size=reps):
        c = np.zeros(n, bool) if censor_at is None else x > censor_at
        t = np.where(c, censor_at if censor_at is not None else 0.0, x)
        iv = I.median_interval(t, c)
        hits.append(iv.lo <= 0.0 <= iv.hi if not iv.lo_open else iv.lo < 0.0 <= iv.hi)
    return rate(hits)


def welch_coverage(n: int, reps: int, rng: np.random.Generator, paper_n: int = 10, sd_ratio: float = 1.0) -> float:
    """The interval for ours minus the paper's (Welch's error, Hsu's df): coverage of the true
    difference 0, our seeds' sd ``sd_ratio`` times the paper's."""
    hits = []
    for paper, x in zip(draw(rng, paper_n, size=reps), draw(rng, n, 0.0, sd_ratio, size=reps)):
        iv = I.welch_interval(x, I.Reference(float(paper.mean()), samples=tuple(paper)))
        hits.append(iv.lo <= 0.0 <= iv.hi)
    return rate(hits)


def fieller_coverage(n: int, reps: int, rng: np.random.Generator) -> float:
    """Fieller's interval for a ratio of means 2 (N(20, 2) over N(10, 1)): coverage."""
    hits = []
    for a, b in zip(draw(rng, n, 20.0, 2.0, size=reps), draw(rng, n, 10.0, 1.0, size=reps)):
        iv = I.fieller_interval(a, b)
        hits.append(iv.lo <= 2.0 <= iv.hi)
    return rate(hits)


# ----------------------------------------------------------------------------- verdict rates

BAND_HALF = 1.0
"""Band half-width in units of the seeds' sd (the project's bands are about one seed sd)."""


def verdict_rates(rule: Callable[[np.ndarray], C.CheckResult], truth: float, n: int, reps: int,
                  rng: np.random.Generator, skewed: bool = False) -> dict[str, float]:
    """Share of each verdict when ``rule`` judges n seeds whose true mean is ``truth``."""
    offset = truth - true_mean(skewed=skewed)
    out = {C.REPLICATED: 0, C.NOT_REPLICATED: 0, C.INCONCLUSIVE: 0}
    for x in draw(rng, n, offset, skewed=skewed, size=reps):
        out[rule(x).verdict] += 1
    return {k: v / reps for k, v in out.items()}


def one_sample_rule(band_half: float = BAND_HALF):
    """A value check against a published value taken as exact: band [-h, h] around 0."""
    return lambda x: C.value_check(x, 0.0, (-band_half, band_half))


def two_sample_rule(paper: np.ndarray, band_half: float = BAND_HALF):
    """A value check against the paper's seeds ``paper`` (true mean 0), margin +-h."""
    ref = I.Reference(float(np.mean(paper)), samples=tuple(float(v) for v in paper))
    return lambda x: C.value_check(x, ref, (ref.value - band_half, ref.value + band_half))


def two_sample_rates(truth: float, n: int, reps: int, rng: np.random.Generator, paper_n: int = 10,
                     band_half: float = BAND_HALF, skewed: bool = False) -> dict[str, float]:
    """Verdict shares against the paper's seeds, a fresh paper drawn each time (both sides random)."""
    out = {C.REPLICATED: 0, C.NOT_REPLICATED: 0, C.INCONCLUSIVE: 0}
    offset = truth - true_mean(skewed=skewed)
    papers = draw(rng, paper_n, -true_mean(skewed=skewed), skewed=skewed, size=reps)
    for paper, x in zip(papers, draw(rng, n, offset, skewed=skewed, size=reps)):
        out[two_sample_rule(paper, band_half)(x).verdict] += 1
    return {k: v / reps for k, v in out.items()}


def at_least_rates(truth: float, n: int, reps: int, rng: np.random.Generator) -> dict[str, float]:
    """An at-least gate at threshold 0 on n seeds with true mean ``truth``."""
    return verdict_rates(lambda x: C.at_least_check(x, 0.0), truth, n, reps, rng)


def ordering_false_rate(n: int, reps: int, rng: np.random.Generator, skewed: bool = False) -> float:
    """No true difference: how often "A beats B" is called replicated."""
    hits = 0
    for a, b in zip(draw(rng, n, skewed=skewed, size=reps), draw(rng, n, skewed=skewed, size=reps)):
        hits += C.ordering_check(a, b).verdict == C.REPLICATED
    return hits / reps


def diverged_replicated_rate(n: int, reps: int, rng: np.random.Generator, diverged_fraction: float = 0.2) -> float:
    """Seeds at the paper's value, 20% of them (at least one) diverged and carried at a value the
    rule cannot tell from a good one: how often "replicated" comes out (the rule withholds it)."""
    hits = 0
    k = max(1, round(n * diverged_fraction))
    for x in draw(rng, n, size=reps):
        hits += C.value_check(x, 0.0, (-BAND_HALF, BAND_HALF),
                              account=C.SeedAccount.complete(n, diverged=k)).verdict == C.REPLICATED
    return hits / reps


def steps_rates(truth_median: float, n: int, reps: int, rng: np.random.Generator, budget: float,
                band: tuple[float, float]) -> dict[str, float]:
    """Steps-to-threshold: crossings ~ N(truth, 1) censored at ``budget``, judged against ``band``."""
    out = {C.REPLICATED: 0, C.NOT_REPLICATED: 0, C.INCONCLUSIVE: 0}
    for x in draw(rng, n, truth_median, size=reps):
        c = x > budget
        out[C.steps_to_threshold_check(np.where(c, budget, x), c, 0.0, band, budget).verdict] += 1
    return {k: v / reps for k, v in out.items()}


# ----------------------------------------------------------------------------- power per tier


OPERATING_REPS = 200
"""Simulated sweeps per figure of a report row's operating characteristics (+-3% at 80%)."""
POWER_GOAL = 0.8
"""A check's own row reads replicated only where its power at its seeds reaches this."""


def spread_model(check) -> tuple[str, float | None, str]:
    """(model, sd, where it comes from) of the seeds a check's power is simulated with: the
    paper's per-seed values, its published sd, a borrowed one (``Expected.borrowed_relative_sd``),
    or none."""
    e = check.expected
    if e.per_seed:
        sd = float(np.std(e.per_seed, ddof=1)) if len(e.per_seed) >= 2 else None
        return "per_seed", sd, f"the paper's {len(e.per_seed)} per-seed values ({e.source})"
    if e.spread:
        seeds = f" over {e.seeds} seeds" if e.seeds else ""
        return "published", float(e.spread), f"published sd {e.spread:g}{seeds} ({e.source})"
    if e.borrowed_relative_sd:
        return ("borrowed", e.borrowed_relative_sd * abs(e.value),
                f"borrowed: {e.borrowed_relative_sd:g} x the expected value, {e.borrowed_from}")
    what = f"; the expected value is {e.derivation}" if e.derivation else ""
    return "none", None, f"none: no spread is published or borrowed for this number{what}"


def wrong_effect(check) -> tuple[str, Callable[[np.ndarray], np.ndarray]] | None:
    """The stated wrong implementation a check's false-replicated rate is measured at: one seed
    sd worse for a value, 20% more steps for a steps-to-threshold."""
    _, sd, _ = spread_model(check)
    if check.kind == "value" and sd:
        return f"one seed sd worse ({sd:.3g} lower)", lambda x: x - sd
    if check.kind == "steps_to_threshold":
        return "20% slower (1.2x the steps)", lambda x: 1.2 * x
    return None


def check_power(check, n: int, reps: int, rng: np.random.Generator, spread: float | None = None,
                wrong: Callable[[np.ndarray], np.ndarray] | None = None) -> float | None:
    """P(replicated) for one protocol check when our n seeds come from a method at the paper's
    value: resampled from the paper's own seeds where published, else N(value, sd) with the
    published spread, a borrowed one, or ``spread`` (e.g. a ci gate's measured sd). ``wrong``
    maps those seeds to a wrong method's (wrong_effect): then the rate is a false replicated.
    None where no model exists (orderings, ratios, or no spread known)."""
    e = check.expected
    if check.kind not in ("value", "at_least", "steps_to_threshold"):
        return None
    ref = I.Reference(e.value, e.spread, e.seeds, e.per_seed, e.per_seed_censored)
    sd = spread if spread is not None else spread_model(check)[1] if not e.per_seed else None
    if check.kind == "at_least" and check.calibration:
        # a calibrated per-commit gate: the worst of its streams and their pool
        return min(r["power"] for r in gate_streams(check, n))
    if check.kind == "at_least" and len(e.per_seed) >= 2:
        # a ci gate's measured seeds: too few to resample, so a normal with their mean and sd
        return _gate_power(check, float(np.mean(e.per_seed)), float(np.std(e.per_seed, ddof=1)), n, reps, rng)
    hits = 0
    for _ in range(reps):
        if e.per_seed:
            idx = rng.integers(0, len(e.per_seed), n)
            x = np.asarray(e.per_seed)[idx]
            cens = np.asarray(e.per_seed_censored or [False] * len(e.per_seed))[idx]
        elif sd:
            x = rng.normal(e.value, sd, n)
            cens = np.zeros(n, bool)
        else:
            return None
        if wrong is not None:
            x = wrong(x)
        if check.kind == "value":
            res = C.value_check(x, ref, check.band, check.statistic)
        elif check.kind == "at_least":
            res = C.at_least_check(x, check.threshold if check.threshold is not None else e.value, check.statistic)
        else:
            x = np.minimum(np.maximum(x, 0.0), check.budget)
            cens = cens | (x >= check.budget)
            res = C.steps_to_threshold_check(x, cens, ref, check.band, check.budget, statistic=check.statistic)
        hits += res.verdict == C.REPLICATED
    return hits / reps


@functools.lru_cache(maxsize=2048)
def operating(check, n: int) -> dict:
    """What a check can say at n seeds, for its report row: where the spread its figures are
    simulated with comes from, its power (P(replicated) for a method at the paper's value) and
    its false-replicated rate at a stated wrong effect. Seeded by the check and n alone, so a
    row's figures do not depend on what else the report holds."""
    model, sd, source = spread_model(check)
    rng = _operating_rng(check, n)
    out = {"seeds": n, "spread_model": model, "spread": sd, "spread_source": source, "power": None,
           "power_goal": POWER_GOAL, "wrong_effect": None, "false_replicated": None, "note": ""}
    if check.kind == "at_least" and check.calibration:
        streams = gate_streams(check, n)
        learned = sum(len(st.learned) for st in check.calibration)
        out.update(spread_model="measured", spread_source=f"measured: {learned} learned and "
                   f"{sum(len(st.lr0) for st in check.calibration)} lr=0 seeds on {len(check.calibration)} "
                   "numerical streams (the protocol's calibration tables)",
                   power=min(r["power"] for r in streams), wrong_effect="learning disabled (lr = 0)",
                   false_replicated=max(r["false_pass"] for r in streams),
                   note="a per-commit gate: the worst stream's figures")
        return out
    if check.kind in ("ordering", "cost_ratio", "ratio"):
        out["note"] = ("an ordering: with no true difference it reads replicated at most 5% of the time (exact "
                       "one-sided rank test); the paper states no effect size, so no power is stated"
                       if check.kind == "ordering" else
                       "a ratio: no per-seed model of both arms, so no power is stated")
        return out
    out["power"] = check_power(check, n, OPERATING_REPS, rng)
    w = wrong_effect(check)
    if w is not None and out["power"] is not None:
        out["wrong_effect"] = w[0]
        out["false_replicated"] = check_power(check, n, OPERATING_REPS, rng, wrong=w[1])
    if out["power"] is None:
        out["note"] = "no spread, so no power or false-replicated rate can be stated"
    return out


def _gate_power(check, mean: float, sd: float, n: int, reps: int, rng: np.random.Generator) -> float:
    thr = check.threshold if check.threshold is not None else check.expected.value
    return float(np.mean([C.at_least_check(x, thr, check.statistic).verdict == C.REPLICATED
                          for x in rng.normal(mean, sd, (reps, n))]))


def _operating_rng(check, n: int) -> np.random.Generator:
    return np.random.default_rng([20261218, zlib.crc32(check.id.encode()), n])


@functools.lru_cache(maxsize=2048)
def stated_power(check, n: int) -> float | None:
    """operating(check, n)["power"] of a value or steps check, the same draws (its power comes
    first from the same seeded stream), without the false-replicated figure beside it."""
    return check_power(check, n, OPERATING_REPS, _operating_rng(check, n))


def seeds_for_goal(check, n: int, goal: float = POWER_GOAL, max_seeds: int = 60) -> int | None:
    """The fewest seeds above n at which a value or steps check's stated power reaches goal
    (None: not by max_seeds)."""
    power = lambda m: stated_power(check, m) or 0.0  # noqa: E731
    lo, hi = n + 1, n + 1
    while power(hi) < goal:
        if hi >= max_seeds:
            return None
        lo, hi = hi + 1, min(2 * hi, max_seeds)
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if power(mid) >= goal else (mid + 1, hi)
    return lo


def seeds_for_power(check, target: float, reps: int, rng: np.random.Generator, spread: float | None = None,
                    max_seeds: int = 60) -> int | None:
    """The fewest seeds (up to max_seeds) at which check_power reaches ``target``."""
    lo, hi = 2, max_seeds
    if (check_power(check, hi, reps, rng, spread) or 0.0) < target:
        return None
    while lo < hi:
        mid = (lo + hi) // 2
        if (check_power(check, mid, reps, rng, spread) or 0.0) >= target:
            hi = mid
        else:
            lo = mid + 1
    return lo


# ----------------------------------------------------------------------------- per-commit gates

GATE_POWER_GOAL = 0.99
"""A per-commit gate passes a correct implementation at least this often, on every stream."""
GATE_FALSE_PASS_GOAL = 0.01
"""... and passes with learning disabled at most this often."""


def at_least_pass_probability(mean: float, sd: float, n: int, threshold: float,
                              confidence: float = I.CONFIDENCE) -> float:
    """P(an at-least gate on n normal seeds reads replicated), exactly: the gate's Student-t
    interval lies at or above the threshold when the one-sample t statistic against it reaches
    the two-sided quantile, and that statistic is noncentral t (df n - 1, noncentrality
    (mean - threshold) sqrt(n) / sd). A deterministic stream (sd 0) passes or fails outright."""
    import scipy.stats

    if n < 2:
        return 0.0
    if sd <= 0.0:
        return float(mean >= threshold)
    crit = float(scipy.stats.t.ppf(1.0 - (1.0 - confidence) / 2.0, n - 1))
    return float(scipy.stats.nct.sf(crit, n - 1, (mean - threshold) * math.sqrt(n) / sd))


def gate_streams(check, n: int) -> list[dict]:
    """A calibrated gate at n seeds, stream by stream and pooled over its streams: power (a normal
    with the learned seeds' mean and sd) and false pass (the same, on the lr=0 seeds). Pooling
    adds the streams' spread between them, as a new stream (a CPU, or any change to the agent's
    arithmetic) would draw from it."""
    thr = check.threshold if check.threshold is not None else check.expected.value
    groups = [(s.name, s.isa, s.learned, s.lr0) for s in check.calibration]
    if len(groups) > 1:
        groups.append(("pooled", "+".join(s.isa for s in check.calibration),
                       tuple(x for s in check.calibration for x in s.learned),
                       tuple(x for s in check.calibration for x in s.lr0)))
    rows = []
    for name, isa, learned, lr0 in groups:
        a, b = np.asarray(learned), np.asarray(lr0)
        rows.append({"stream": name, "isa": isa, "learned": len(a), "lr0": len(b),
                     "mean": float(a.mean()), "sd": float(a.std(ddof=1)), "min": float(a.min()),
                     "lr0_mean": float(b.mean()), "lr0_max": float(b.max()),
                     "power": at_least_pass_probability(float(a.mean()), float(a.std(ddof=1)), n, thr),
                     "false_pass": at_least_pass_probability(float(b.mean()), float(b.std(ddof=1)), n, thr)})
    return rows


def gate_seeds_needed(check, goal: float = GATE_POWER_GOAL, max_seeds: int = 40) -> int | None:
    """The fewest seeds at which every stream and the pool reach ``goal`` (None: not by max_seeds,
    or no stream measured)."""
    if not check.calibration:
        return None
    for n in range(2, max_seeds + 1):
        if all(r["power"] >= goal for r in gate_streams(check, n)):
            return n
    return None


GATE_MIN_SEEDS = 10
GATE_MIN_STREAMS = 2


def gate_shortfalls(check, n: int) -> list[str]:
    """What keeps a per-commit gate at n seeds from its goals: too few streams or seeds measured,
    power below GATE_POWER_GOAL or false pass above GATE_FALSE_PASS_GOAL on a stream or the pool."""
    streams = check.calibration
    out = []
    if len({s.isa for s in streams}) < GATE_MIN_STREAMS:
        out.append(f"measured on {len({s.isa for s in streams})} ISA stream(s), needs {GATE_MIN_STREAMS}")
    for s in streams:
        if min(len(s.learned), len(s.lr0)) < GATE_MIN_SEEDS:
            out.append(f"stream {s.name}: {len(s.learned)} learned and {len(s.lr0)} lr=0 seeds, "
                       f"needs {GATE_MIN_SEEDS} of each")
    if not streams:
        return out
    for r in gate_streams(check, n):
        if r["power"] < GATE_POWER_GOAL:
            out.append(f"stream {r['stream']}: power {r['power']:.4f} at {n} seeds < {GATE_POWER_GOAL}")
        if r["false_pass"] > GATE_FALSE_PASS_GOAL:
            out.append(f"stream {r['stream']}: false pass {r['false_pass']:.4f} at {n} seeds > {GATE_FALSE_PASS_GOAL}")
    return out
