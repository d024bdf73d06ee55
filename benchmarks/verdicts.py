"""`replicate bench verdicts`: the calibration table of the verdict rules (README, "Verdicts").

Simulated sweeps (normal and skewed seeds, censoring, divergence; 2, 3, 5 and 10 seeds), each
judged by the real rules of reports.checks, with the rules the report used before beside them
for comparison. Seeds are in units of their sd, bands +-1 sd (the project's bands are about one
seed sd wide on each side). Fixed random seed: the same figures every run. Goals: coverage >= 93%,
false replicated <= 5% a quarter band outside, false not replicated <= 5% at the paper's value,
false ordering <= 5%, false regression <= 5% a night, power >= 80% where the tier's budget allows.
"""

from __future__ import annotations

import time

import numpy as np

from reports import calibration as K
from reports import checks as C
from reports import stats

REPS = 2000
"""Simulated experiments per interval figure (binomial noise about +-1% at 95%)."""
CHECK_REPS = 1000
"""Per verdict-rate figure."""
POWER_REPS = 200
"""Per check, for the power of each protocol tier."""


def _old_value_rule(x, value: float, band: tuple[float, float]) -> str:
    """The report's rule before: percentile bootstrap; replicated inside the band, or containing
    the paper's value when no wider than the band; not replicated wholly outside."""
    _, lo, hi = stats.bootstrap_ci(x, "mean", 1000, 0.95, 0)
    b_lo, b_hi = band
    if b_lo <= lo and hi <= b_hi:
        return C.REPLICATED
    if lo <= value <= hi and hi - lo <= b_hi - b_lo:
        return C.REPLICATED
    if hi < b_lo or lo > b_hi:
        return C.NOT_REPLICATED
    return C.INCONCLUSIVE


def _old_ordering_rule(a, b) -> bool:
    _, lo, _ = stats.probability_of_improvement_ci(a, b, 1000, 0.95, 0)
    return lo > 0.5


def _old_regression(rng: np.random.Generator, tasks: int, n: int, reps: int) -> float:
    flagged = 0
    for _ in range(reps):
        hit = False
        for _ in range(tasks):
            _, _, hi = stats.bootstrap_ci(rng.normal(0, 1, n), "mean", 1000, 0.95, rng)
            _, lo, _ = stats.bootstrap_ci(rng.normal(0, 1, n), "mean", 1000, 0.95, rng)
            hit |= hi < lo
        flagged += hit
    return flagged / reps


def _row(rows: list, rule: str, model: str, seeds, metric: str, value: float, goal: str) -> None:
    rows.append({"rule": rule, "model": model, "seeds": seeds, "metric": metric,
                 "value": round(float(value), 3), "goal": goal})


def _tier_power(rng: np.random.Generator, papers) -> list[dict]:
    """Per paper and tier: P(replicated) at the tier's seed count for every check a model exists
    for (the paper's seeds resampled, else N(value, published spread); ci gates: N(measured mean,
    measured spread)); the median over those checks, and how many reach 80%."""
    out = []
    for paper in sorted(papers):
        proto = papers[paper].protocol()
        for tier_name, tier in proto.tiers.items():
            n = len(tier.seeds)
            powers = []
            for check in proto.checks:
                if tier_name in check.tiers and check.arm in tier.arms and check.task in tier.tasks:
                    p = K.check_power(check, n, POWER_REPS, rng)
                    if p is not None:
                        powers.append((check.id, p))
            total = sum(tier_name in c.tiers for c in proto.checks)
            row = {"paper": paper, "tier": tier_name, "seeds": n, "checks": total, "modelled": len(powers)}
            if powers:
                vals = [p for _, p in powers]
                row.update(median_power=round(float(np.median(vals)), 3), min_power=round(min(vals), 3),
                           at_least_80=sum(v >= 0.8 for v in vals))
            out.append(row)
    return out


def run(papers) -> dict:
    """Every rule's coverage and error rates; ``papers`` (``replications.PAPERS``) for the tiers' power."""
    t0 = time.time()
    rng = np.random.default_rng(20261216)
    rows: list[dict] = []
    for n in K.SEED_COUNTS:
        for skewed in (False, True):
            model = "skewed (20% stall)" if skewed else "normal"
            _row(rows, "mean: Student-t (now)", model, n, "coverage", K.coverage(n, REPS, rng, skewed), ">= 0.93")
            _row(rows, "mean: percentile bootstrap (before)", model, n, "coverage",
                 K.coverage(n, REPS // 4, rng, skewed, method="bootstrap"), ">= 0.93")
    for n in K.SEED_COUNTS:
        for ratio in (1.0, 3.0):
            _row(rows, "ours - paper's 10 seeds: Welch-Hsu", f"normal, our sd {ratio:g}x the paper's", n, "coverage",
                 K.welch_coverage(n, REPS, rng, sd_ratio=ratio), ">= 0.93")
    for n in (6, 10):
        _row(rows, "median: order statistics", "normal", n, "coverage", K.median_coverage(n, REPS, rng), ">= 0.93")
    _row(rows, "median: order statistics", "normal, ~30% censored", 10, "coverage",
         K.median_coverage(10, REPS, rng, censor_at=0.5), ">= 0.93")
    for n in K.SEED_COUNTS:
        _row(rows, "ratio: Fieller", "normal", n, "coverage", K.fieller_coverage(n, REPS, rng), ">= 0.93")

    edge = K.BAND_HALF * 1.5  # a quarter of the band's width outside it
    for n in K.SEED_COUNTS:
        for skewed in (False, True):
            model = "skewed (20% stall)" if skewed else "normal"
            out = K.verdict_rates(K.one_sample_rule(), edge, n, CHECK_REPS, rng, skewed)
            _row(rows, "value vs a published value (now)", model, n, "false replicated", out[C.REPLICATED], "<= 0.05")
            at = K.verdict_rates(K.one_sample_rule(), 0.0, n, CHECK_REPS, rng, skewed)
            _row(rows, "value vs a published value (now)", model, n, "false not replicated", at[C.NOT_REPLICATED], "<= 0.05")
            _row(rows, "value vs a published value (now)", model, n, "power at the paper's value", at[C.REPLICATED], ">= 0.8")
            two = K.two_sample_rates(edge, n, CHECK_REPS, rng, skewed=skewed)
            _row(rows, "value vs the paper's 10 seeds (now)", model, n, "false replicated", two[C.REPLICATED], "<= 0.05")
            two0 = K.two_sample_rates(0.0, n, CHECK_REPS, rng, skewed=skewed)
            _row(rows, "value vs the paper's 10 seeds (now)", model, n, "false not replicated",
                 two0[C.NOT_REPLICATED], "<= 0.05")
            _row(rows, "value vs the paper's 10 seeds (now)", model, n, "power at the paper's value",
                 two0[C.REPLICATED], ">= 0.8")
        old = [_old_value_rule(x, 0.0, (-K.BAND_HALF, K.BAND_HALF)) for x in K.draw(rng, n, edge, size=CHECK_REPS // 2)]
        _row(rows, "value: bootstrap + contains-value (before)", "normal", n, "false replicated",
             np.mean([v == C.REPLICATED for v in old]), "<= 0.05")
        old0 = [_old_value_rule(x, 0.0, (-K.BAND_HALF, K.BAND_HALF)) for x in K.draw(rng, n, 0.0, size=CHECK_REPS // 2)]
        _row(rows, "value: bootstrap + contains-value (before)", "normal", n, "false not replicated",
             np.mean([v == C.NOT_REPLICATED for v in old0]), "<= 0.05")
        gate = K.at_least_rates(0.0, n, CHECK_REPS, rng)
        _row(rows, "at-least gate", "normal, true mean at the threshold", n, "false replicated",
             gate[C.REPLICATED], "<= 0.05")
        for skewed in (False, True):
            _row(rows, "ordering: exact rank test (now)", "skewed (20% stall)" if skewed else "normal", n,
                 "false replicated", K.ordering_false_rate(n, CHECK_REPS, rng, skewed), "<= 0.05")
        pairs = zip(K.draw(rng, n, size=CHECK_REPS // 4), K.draw(rng, n, size=CHECK_REPS // 4))
        _row(rows, "ordering: bootstrap P(A>B) > 0.5 (before)", "normal", n, "false replicated",
             np.mean([_old_ordering_rule(a, b) for a, b in pairs]), "<= 0.05")
        _row(rows, "diverged seeds (20%, at least one)", "normal, carried at a plausible value", n,
             "replicated", K.diverged_replicated_rate(n, CHECK_REPS // 2, rng), "0 by rule")
    band = (-1.0, 1.0)
    for n in (6, 10):
        slow = K.steps_rates(1.5, n, CHECK_REPS, rng, budget=1.0, band=band)
        _row(rows, "steps: censored median, budget at the band's top", "normal, censored at the budget", n,
             "false replicated", slow[C.REPLICATED], "<= 0.05")
        at = K.steps_rates(0.0, n, CHECK_REPS, rng, budget=1.0, band=band)
        _row(rows, "steps: censored median, budget at the band's top", "normal, censored at the budget", n,
             "false not replicated", at[C.NOT_REPLICATED], "<= 0.05")
    for tasks, n in ((4, 2), (4, 5), (8, 2)):
        _row(rows, "regression: Welch + Holm over the paper's rows (now)", f"{tasks} rows, no true change", n,
             "false regression a night", K.false_regression_rate(tasks, n, CHECK_REPS, rng), "<= 0.05")
        _row(rows, "regression: Welch per row, no correction", f"{tasks} rows, no true change", n,
             "false regression a night", K.false_regression_rate(tasks, n, CHECK_REPS, rng, holm=False), "<= 0.05")
        _row(rows, "regression: bootstrap intervals apart (before)", f"{tasks} rows, no true change", n,
             "false regression a night", _old_regression(rng, tasks, n, CHECK_REPS // 4), "<= 0.05")
    return {"benchmark": "verdicts", "seed": 20261216, "reps": {"interval": REPS, "verdict": CHECK_REPS,
            "power": POWER_REPS}, "rows": rows, "tier_power": _tier_power(rng, papers),
            "seconds": round(time.time() - t0, 1)}


def markdown(result: dict) -> str:
    """The README's tables from a result of run(): one line per rule, model and metric, one column
    per seed count; then the power of each protocol tier."""
    cells: dict = {}
    counts: list = []
    for r in result["rows"]:
        key = (r["rule"], r["model"], r["metric"], r["goal"])
        cells.setdefault(key, {})[r["seeds"]] = r["value"]
        if r["seeds"] not in counts:
            counts.append(r["seeds"])
    counts.sort()
    lines = ["| rule | model | metric | " + " | ".join(f"{n} seeds" for n in counts) + " | goal |",
             "|---|---|---|" + "---|" * len(counts) + "---|"]
    for (rule, model, metric, goal), by_n in cells.items():
        vals = " | ".join(f"{by_n[n]:.3f}" if n in by_n else "" for n in counts)
        lines.append(f"| {rule} | {model} | {metric} | {vals} | {goal} |")
    lines += ["", "| paper | tier | seeds | checks | with a model | median power | min | >= 80% |",
              "|---|---|---|---|---|---|---|---|"]
    for t in result["tier_power"]:
        if t["modelled"]:
            lines.append(f"| {t['paper']} | {t['tier']} | {t['seeds']} | {t['checks']} | {t['modelled']} | "
                         f"{t['median_power']:.2f} | {t['min_power']:.2f} | {t['at_least_80']} |")
        else:
            lines.append(f"| {t['paper']} | {t['tier']} | {t['seeds']} | {t['checks']} | 0 | | | |")
    return "\n".join(lines)


if __name__ == "__main__":  # replicate bench verdicts | python -m benchmarks.verdicts: the README's tables
    import json
    import sys

    print(markdown(json.load(sys.stdin)))
