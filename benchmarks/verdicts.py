"""`replicate bench verdicts`: the calibration table of the verdict rules (README, "Verdicts").

Simulated sweeps (normal and skewed seeds, censoring, divergence; 2, 3, 5 and 10 seeds), each
judged by the real rules of reports.checks, with the rules the report used before beside them
for comparison. Seeds are in units of their sd, bands +-1 sd (the project's bands are about one
seed sd wide on each side). Then the suite verdict (reports.suite) on the shipped per-seed data
of DrQ-v2 and DrQ, "ours" resampled from the paper's seeds or both sides drawn from a per-task
normal, at 3, 5 and 10 seeds: correct, and wrong in five stated ways. Fixed random seeds: the
same figures every run. Goals: coverage >= 93%, false replicated <= 5% a quarter band outside,
false not replicated <= 5% at the paper's value, false ordering <= 5%, false regression <= 5% a
night, power >= 80% where the tier's budget allows; the suite: replicated >= 95% when correct at
the paper's seeds (>= 80% at 5), <= 5% when wrong.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import protocols
from reports import calibration as K
from reports import checks as C
from reports import history
from reports import stats
from reports import suite as S

REPS = 2000
"""Simulated experiments per interval figure (binomial noise about +-1% at 95%)."""
CHECK_REPS = 1000
"""Per verdict-rate figure."""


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


def _tier_power(papers, progress=None) -> list[dict]:
    """Per paper and tier: each check's operating figures at the tier's seed count, as its report
    row states them (reports.calibration.operating: the paper's seeds resampled, else a normal
    with the published or borrowed spread; ci gates: their measured streams): the median power
    over the checks with a model, how many reach 80%, how many borrow their spread, and the
    median false-replicated rate at each check's stated wrong effect. Not scaled by --quick:
    a row's figures are the report's own (cached, seeded by the check)."""
    out = []
    for paper in sorted(papers):
        proto = papers[paper].protocol()
        for tier_name, tier in proto.tiers.items():
            n = len(tier.seeds)
            ops = [K.operating(c, n) for c in proto.checks
                   if tier_name in c.tiers and c.arm in tier.arms and c.task in tier.tasks]
            powered = [o for o in ops if o["power"] is not None]
            total = sum(tier_name in c.tiers for c in proto.checks)
            row = {"paper": paper, "tier": tier_name, "seeds": n, "checks": total, "modelled": len(powered),
                   "borrowed": sum(o["spread_model"] == "borrowed" for o in powered)}
            if powered:
                vals = [o["power"] for o in powered]
                false = [o["false_replicated"] for o in powered if o["false_replicated"] is not None]
                row.update(median_power=round(float(np.median(vals)), 3), min_power=round(min(vals), 3),
                           at_least_80=sum(v >= K.POWER_GOAL for v in vals),
                           median_false=round(float(np.median(false)), 3) if false else None)
            out.append(row)
            if progress is not None:
                progress(f"tier power {paper}/{tier_name}", {k: v for k, v in row.items() if k not in ("paper", "tier")})
    return out


class _Rows(list):
    """The figures' rows, each handed to ``progress`` as it is appended."""

    def __init__(self, progress) -> None:
        super().__init__()
        self.progress = progress

    def append(self, row: dict) -> None:
        super().append(row)
        if self.progress is not None:
            what = {k: v for k, v in row.items() if k not in ("rule", "model", "seeds")}
            self.progress(f"{len(self)}: {row.get('rule', row.get('set'))} | {row.get('model')} | n={row.get('seeds')}",
                          what)


def run(papers, quick: bool = False, progress=None) -> dict:
    """Every rule's coverage and error rates; ``papers`` (``replications.PAPERS``) for the tiers'
    power. ``quick``: a tenth of the simulated experiments (figures noisier by about 3x)."""
    t0 = time.time()
    scale = 10 if quick else 1
    reps, check_reps, suite_reps = REPS // scale, CHECK_REPS // scale, SUITE_REPS // scale
    power_reps = K.OPERATING_REPS
    rng = np.random.default_rng(20261216)
    rows: list[dict] = _Rows(progress)
    for n in K.SEED_COUNTS:
        for skewed in (False, True):
            model = "skewed (20% stall)" if skewed else "normal"
            _row(rows, "mean: Student-t (now)", model, n, "coverage", K.coverage(n, reps, rng, skewed), ">= 0.93")
            _row(rows, "mean: percentile bootstrap (before)", model, n, "coverage",
                 K.coverage(n, reps // 4, rng, skewed, method="bootstrap"), ">= 0.93")
    for n in K.SEED_COUNTS:
        for ratio in (1.0, 3.0):
            _row(rows, "ours - paper's 10 seeds: Welch-Hsu", f"normal, our sd {ratio:g}x the paper's", n, "coverage",
                 K.welch_coverage(n, reps, rng, sd_ratio=ratio), ">= 0.93")
    for n in (6, 10):
        _row(rows, "median: order statistics", "normal", n, "coverage", K.median_coverage(n, reps, rng), ">= 0.93")
    _row(rows, "median: order statistics", "normal, ~30% censored", 10, "coverage",
         K.median_coverage(10, reps, rng, censor_at=0.5), ">= 0.93")
    for n in K.SEED_COUNTS:
        _row(rows, "ratio: Fieller", "normal", n, "coverage", K.fieller_coverage(n, reps, rng), ">= 0.93")

    edge = K.BAND_HALF * 1.5  # a quarter of the band's width outside it
    for n in K.SEED_COUNTS:
        for skewed in (False, True):
            model = "skewed (20% stall)" if skewed else "normal"
            out = K.verdict_rates(K.one_sample_rule(), edge, n, check_reps, rng, skewed)
            _row(rows, "value vs a published value (now)", model, n, "false replicated", out[C.REPLICATED], "<= 0.05")
            at = K.verdict_rates(K.one_sample_rule(), 0.0, n, check_reps, rng, skewed)
            _row(rows, "value vs a published value (now)", model, n, "false not replicated", at[C.NOT_REPLICATED], "<= 0.05")
            _row(rows, "value vs a published value (now)", model, n, "power at the paper's value", at[C.REPLICATED], ">= 0.8")
            two = K.two_sample_rates(edge, n, check_reps, rng, skewed=skewed)
            _row(rows, "value vs the paper's 10 seeds (now)", model, n, "false replicated", two[C.REPLICATED], "<= 0.05")
            two0 = K.two_sample_rates(0.0, n, check_reps, rng, skewed=skewed)
            _row(rows, "value vs the paper's 10 seeds (now)", model, n, "false not replicated",
                 two0[C.NOT_REPLICATED], "<= 0.05")
            _row(rows, "value vs the paper's 10 seeds (now)", model, n, "power at the paper's value",
                 two0[C.REPLICATED], ">= 0.8")
        old = [_old_value_rule(x, 0.0, (-K.BAND_HALF, K.BAND_HALF)) for x in K.draw(rng, n, edge, size=check_reps // 2)]
        _row(rows, "value: bootstrap + contains-value (before)", "normal", n, "false replicated",
             np.mean([v == C.REPLICATED for v in old]), "<= 0.05")
        old0 = [_old_value_rule(x, 0.0, (-K.BAND_HALF, K.BAND_HALF)) for x in K.draw(rng, n, 0.0, size=check_reps // 2)]
        _row(rows, "value: bootstrap + contains-value (before)", "normal", n, "false not replicated",
             np.mean([v == C.NOT_REPLICATED for v in old0]), "<= 0.05")
        gate = K.at_least_rates(0.0, n, check_reps, rng)
        _row(rows, "at-least gate", "normal, true mean at the threshold", n, "false replicated",
             gate[C.REPLICATED], "<= 0.05")
        for skewed in (False, True):
            _row(rows, "ordering: exact rank test (now)", "skewed (20% stall)" if skewed else "normal", n,
                 "false replicated", K.ordering_false_rate(n, check_reps, rng, skewed), "<= 0.05")
        pairs = zip(K.draw(rng, n, size=check_reps // 4), K.draw(rng, n, size=check_reps // 4))
        _row(rows, "ordering: bootstrap P(A>B) > 0.5 (before)", "normal", n, "false replicated",
             np.mean([_old_ordering_rule(a, b) for a, b in pairs]), "<= 0.05")
        _row(rows, "diverged seeds (20%, at least one)", "normal, carried at a plausible value", n,
             "replicated", K.diverged_replicated_rate(n, check_reps // 2, rng), "0 by rule")
    band = (-1.0, 1.0)
    for n in (6, 10):
        slow = K.steps_rates(1.5, n, check_reps, rng, budget=1.0, band=band)
        _row(rows, "steps: censored median, budget at the band's top", "normal, censored at the budget", n,
             "false replicated", slow[C.REPLICATED], "<= 0.05")
        at = K.steps_rates(0.0, n, check_reps, rng, budget=1.0, band=band)
        _row(rows, "steps: censored median, budget at the band's top", "normal, censored at the budget", n,
             "false not replicated", at[C.NOT_REPLICATED], "<= 0.05")
    for tasks, n in ((4, 2), (4, 5), (8, 2)):
        _row(rows, "regression: Welch + Holm over the paper's rows (now)", f"{tasks} rows, no true change", n,
             "false regression a night", history.false_regression_rate(tasks, n, check_reps, rng), "<= 0.05")
        _row(rows, "regression: Welch per row, no correction", f"{tasks} rows, no true change", n,
             "false regression a night", history.false_regression_rate(tasks, n, check_reps, rng, holm=False), "<= 0.05")
        _row(rows, "regression: bootstrap intervals apart (before)", f"{tasks} rows, no true change", n,
             "false regression a night", _old_regression(rng, tasks, n, check_reps // 4), "<= 0.05")
    tier_power = _tier_power(papers, progress)
    t1 = time.time()
    suite = list(suite_table(suite_reps, rows=_Rows(progress)))  # its own fixed seed: the rows above keep their stream
    return {"benchmark": "verdicts", "seed": 20261216, "quick": quick, "reps": {"interval": reps, "verdict": check_reps,
            "power": power_reps, "suite": suite_reps}, "rows": list(rows), "tier_power": tier_power,
            "suite": suite, "suite_seconds": round(time.time() - t1, 1), "seconds": round(time.time() - t0, 1)}


# ----------------------------------------------------------------------------- the suite verdict

SUITE_SEEDS = (3, 5, 10)
SUITE_REPS = 400
"""Simulated sweeps per suite figure (binomial noise about +-1.1% at 95%, +-2.5% at 50%)."""
SUITE_NULL_REDRAWS = 1000
"""The consistency guard's redraws in the simulations with a fresh paper each sweep (the report: 4000)."""
TOP = 3
"""The tasks with the highest paper means that a broken suite leaves untrained."""


@dataclass(frozen=True)
class SuiteSet:
    """One paper's per-seed values at one budget: the paper's seeds per task, the band, the untrained returns."""

    name: str
    tasks: tuple[str, ...]
    paper: tuple[np.ndarray, ...]
    bands: tuple[tuple[float, float], ...]
    untrained: tuple[np.ndarray, ...]


def suite_sets() -> list[SuiteSet]:
    """DrQ-v2's 24 tasks at 100k, 500k and each task's final frame (the protocol's per-seed checks),
    DrQ's PlaNet (6 tasks) and Dreamer (15) sets at 100k and 500k (the official curves, band
    mean +- max(sd, 25) as DrQ's protocol states it). Untrained: each seed's evaluation at 0 frames."""
    from protocols import derive
    from reports import report as R

    proto = protocols.load_paper("drqv2")
    out = []
    for (arm, label), checks in R.suite_checks(proto, "paper").items():
        if label not in ("100k", "500k", "final"):
            continue
        untrained = [np.array([c_[0][1] for c_ in derive.read_drqv2(c.task).values()]) for c in checks]
        out.append(SuiteSet(f"drqv2 @{label}", tuple(c.task for c in checks),
                            tuple(np.asarray(c.expected.per_seed, float) for c in checks),
                            tuple(c.band for c in checks), tuple(untrained)))
    for bench in ("planet", "dreamer"):
        tasks = sorted(_drq_tasks(bench))
        curves = {t: derive.read_drq(t, bench) for t in tasks}
        for frames, label in ((100_000, "100k"), (500_000, "500k")):
            paper = [np.array([derive.nearest(c, frames)[1] for c in curves[t].values()]) for t in tasks]
            bands = [(float(y.mean() - max(y.std(), 25.0)), float(y.mean() + max(y.std(), 25.0))) for y in paper]
            untrained = [np.array([c[0][1] for c in curves[t].values()]) for t in tasks]
            out.append(SuiteSet(f"drq {bench} @{label}", tuple(tasks), tuple(paper), tuple(bands), tuple(untrained)))
    return out


def _drq_tasks(bench: str) -> set[str]:
    import csv

    from protocols import derive

    with (derive.CURVES / "drq" / f"dmc_{bench}_bench.csv").open() as f:
        return {row["env"] for row in csv.DictReader(f)}


def _scenarios(s: SuiteSet) -> dict[str, Callable]:
    """name -> f(ours drawn as correct, task index, rng) -> ours as the scenario has them."""
    sd = [float(np.std(y, ddof=1)) for y in s.paper]
    top = set(np.argsort([-float(y.mean()) for y in s.paper])[:TOP].tolist())
    return {
        "correct": lambda x, i, rng: x,
        "every task 1 paper-sd worse": lambda x, i, rng: x - sd[i],
        "every task 20% worse": lambda x, i, rng: 0.8 * x,
        f"{TOP} top tasks untrained": lambda x, i, rng: (s.untrained[i][rng.integers(0, s.untrained[i].size, x.size)]
                                                        if i in top else x),
        f"{TOP} top tasks 1 paper-sd worse": lambda x, i, rng: x - sd[i] if i in top else x,
        "half the tasks 1 sd better, half 1 sd worse": lambda x, i, rng: x + (sd[i] if i % 2 else -sd[i]),
    }


def suite_rates(s: SuiteSet, n: int, model: str, reps: int, rng: np.random.Generator) -> dict:
    """P(each verdict) per scenario for ``n`` of our seeds a task. ``model`` 'resampled': the
    paper's seeds as published, ours resampled from them; 'normal': both sides drawn from a normal
    per task with the paper's mean and sd, a fresh paper each sweep, so its sampling error counts.
    Beside each, the rule without guards (reports.suite.decide(guards=False))."""
    scen = _scenarios(s)
    counts = {k: {"replicated": 0, "not_replicated": 0, "inconclusive": 0, "replicated_no_guards": 0,
                  "replicated_per_task_guard_only": 0} for k in scen}
    mu = [float(y.mean()) for y in s.paper]
    sd = [float(np.std(y, ddof=1)) for y in s.paper]
    fixed_null = None
    if model == "resampled":
        fixed_null = S.consistency_null(list(s.paper), [n] * len(s.paper), S.floors(list(s.bands)),
                                        np.random.default_rng(0), S.REDRAWS)
    for _ in range(reps):
        if model == "resampled":
            paper = list(s.paper)
            base = [y[rng.integers(0, y.size, n)] for y in paper]
            null = fixed_null
        else:
            paper = [rng.normal(m_, s_, y.size) for m_, s_, y in zip(mu, sd, s.paper)]
            base = [rng.normal(m_, s_, n) for m_, s_ in zip(mu, sd)]
            null = S.consistency_null(paper, [n] * len(paper), S.floors(list(s.bands)), rng, SUITE_NULL_REDRAWS)
        for name, f in scen.items():
            ours = [np.asarray(f(x, i, rng), float) for i, x in enumerate(base)]
            nums = S.numbers(ours, paper, list(s.bands), rng, q_null=null)
            counts[name][S.decide(nums)] += 1
            counts[name]["replicated_no_guards"] += S.decide(nums, guards=False) == C.REPLICATED
            counts[name]["replicated_per_task_guard_only"] += S.decide(nums, guards=("per_task",)) == C.REPLICATED
    return {k: {v: c / reps for v, c in d.items()} for k, d in counts.items()}


SUITE_GOALS = {"correct": ">= 0.95 at 10 seeds, >= 0.80 at 5", "every task 1 paper-sd worse": "<= 0.05",
               "every task 20% worse": "<= 0.05", f"{TOP} top tasks untrained": "<= 0.05",
               f"{TOP} top tasks 1 paper-sd worse": "(reported)",
               "half the tasks 1 sd better, half 1 sd worse": "<= 0.05"}


def suite_table(reps: int = SUITE_REPS, seed: int = 20261218, sets: list[SuiteSet] | None = None,
                rows: list | None = None) -> list[dict]:
    """Rows: set, model, scenario, seeds, P(replicated), P(not replicated), P(replicated) without guards
    (appended to ``rows`` when given: a list that reports each as it comes)."""
    rows = [] if rows is None else rows
    for s in sets if sets is not None else suite_sets():
        rng = np.random.default_rng([seed, zlib.crc32(s.name.encode())])  # each set its own stream
        for model in ("resampled", "normal"):
            for n in SUITE_SEEDS:
                for name, r in suite_rates(s, n, model, reps, rng).items():
                    rows.append({"set": s.name, "tasks": len(s.tasks), "model": model, "scenario": name, "seeds": n,
                                 "replicated": round(r["replicated"], 3), "not_replicated": round(r["not_replicated"], 3),
                                 "replicated_no_guards": round(r["replicated_no_guards"], 3),
                                 "replicated_per_task_guard_only": round(r["replicated_per_task_guard_only"], 3),
                                 "goal": SUITE_GOALS[name]})
    return rows


def suite_markdown(rows: list[dict]) -> str:
    """The README's suite table: one line per scenario and set; each cell P at 3 / 5 / 10 seeds,
    ours resampled from the paper's seeds, then both sides from a per-task normal (its false
    alarms, and the rule without its guards, or without the consistency guard, beside it)."""
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["scenario"], r["set"], r["tasks"], r["goal"]), {})[(r["model"], r["seeds"])] = r

    def col(c, model, key):
        return " / ".join(f"{c[(model, n)][key]:.2f}" if (model, n) in c else "" for n in SUITE_SEEDS)

    seeds = " / ".join(map(str, SUITE_SEEDS))
    lines = [f"| scenario | set (tasks) | P(replicated), ours resampled: {seeds} seeds | P(replicated), both normal | "
             "P(not replicated), both normal | without guards: P(replicated), both normal | "
             "without the consistency guard | goal (P(replicated)) |",
             "|---|---|---|---|---|---|---|---|"]
    for (scen, name, tasks, goal), c in cells.items():
        lines.append(f"| {scen} | {name} ({tasks}) | {col(c, 'resampled', 'replicated')} | "
                     f"{col(c, 'normal', 'replicated')} | {col(c, 'normal', 'not_replicated')} | "
                     f"{col(c, 'normal', 'replicated_no_guards')} | "
                     f"{col(c, 'normal', 'replicated_per_task_guard_only')} | {goal} |")
    return "\n".join(lines)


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
    lines += ["", "| paper | tier | seeds | checks | with a model (spread borrowed) | median power | min | >= 80% "
              "| median false replicated at the stated wrong effect |", "|---|---|---|---|---|---|---|---|---|"]
    for t in result["tier_power"]:
        if t["modelled"]:
            false = "" if t.get("median_false") is None else f"{t['median_false']:.2f}"
            lines.append(f"| {t['paper']} | {t['tier']} | {t['seeds']} | {t['checks']} | {t['modelled']} "
                         f"({t.get('borrowed', 0)}) | {t['median_power']:.2f} | {t['min_power']:.2f} | "
                         f"{t['at_least_80']} | {false} |")
        else:
            lines.append(f"| {t['paper']} | {t['tier']} | {t['seeds']} | {t['checks']} | 0 | | | | |")
    if result.get("suite"):
        lines += ["", suite_markdown(result["suite"])]
    return "\n".join(lines)


if __name__ == "__main__":  # replicate bench verdicts | python -m benchmarks.verdicts: the README's tables
    import json
    import sys

    result = json.load(sys.stdin)
    print(markdown(result) if "rows" in result else suite_markdown(result["suite"]))  # or suite_table's rows alone
