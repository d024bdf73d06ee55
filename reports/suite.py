"""The suite verdict: did we reproduce a paper's tasks at one budget, taken together?

A per-task check against the paper's 10 seeds cannot say yes: at a margin of one paper sd the
paper's own sampling error uses up most of it, whatever our seed count (README, "Verdicts,
calibrated"). Deciding on the suite, as rliable and Jordan et al. 2020 argue for 3-10 runs, can:

- **statistic**: per task, the probability that one of our seeds beats one of the paper's (ties
  count 1/2; Mann-Whitney's A, rliable's probability of improvement), averaged over the tasks;
  0.5 when the two are alike. Its standard error is Hanley and McNeil's (1982), per task from A
  and both seed counts, the tasks independent. Rank-based, so tasks on every scale weigh alike.
- **replicated** when its 90% interval lies inside 0.5 +- MARGIN (two one-sided 5% tests: an
  equivalence claim, Lakens 2017) and neither guard fires; **not replicated** when the interval
  lies wholly outside, or a guard fires; **inconclusive** otherwise.
- guard (a), **consistency**: the sum over tasks of squared standardised differences of means,
  each task's paper sd (floored, below) times one suite-wide spread factor for ours (per-task sds
  of 3 seeds are too noisy to standardise by), against its 97.5% point found by redrawing both
  sides from the paper's own seeds: the differences are larger than the paper's own seeds make.
  Catches differences in both directions that cancel in the average.
- guard (b), **per task**: Welch's test with Hsu's df min(n, m) - 1 per task, Holm over the tasks
  at 2.5%: names the tasks that differ. Catches a few tasks far off that the average dilutes.

Seeds are accounted for as in reports.checks: a missing, failed or unfinished seed, or a task
with no run, makes the suite inconclusive, named; a diverged seed counts at its last finite
evaluation and withholds replicated. The rates of this rule are measured by ``replicate bench
verdicts`` (benchmarks/verdicts.py) on the shipped per-seed data; docs/DESIGN.md, "Suite verdicts".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.stats

from reports import inference as I
from reports.checks import INCONCLUSIVE, NOT_REPLICATED, REPLICATED, SeedAccount
from reports.numbers import fmt

MARGIN = 0.15
"""Equivalence margin on the mean P(ours > paper): 0.5 +- 0.15 is a shift of about 0.55 paper
sd on every task (P = Phi(d / sqrt 2)), half the seed-to-seed spread."""
CONFIDENCE = 0.90
"""The interval's confidence: two one-sided tests at 5% each, as equivalence is tested."""
GUARD_ALPHA = 0.025
"""Each guard's level; the two together keep a false "not replicated" at most about 5%."""
REDRAWS = 4000
"""Redraws of both sides from the paper's seeds for the consistency guard's critical value."""
SPREAD_FLOOR = 0.25
"""A task's sd is taken as at least this share of its band's half-width (DrQ-v2: 25 / 4 = 6.25
points), so a few points between seeds that all sit at a ceiling (1000 on every paper seed) do
not read as a difference; the band states the smallest difference that matters."""
REDRAW_SD_FLOOR = 0.5
"""In the consistency guard's redraws, a redrawn paper side's sd counts as at least this share of
the published seeds' sd."""
POWER = 0.8
MAX_SEEDS = 100


@dataclass(frozen=True)
class TaskData:
    """One task of a suite: our seeds' values and the paper's, as the task's value check reads them."""

    task: str
    check_id: str
    ours: np.ndarray
    paper: np.ndarray
    band: tuple[float, float]
    account: SeedAccount | None = None
    """What became of our seeds; None when the task has no run in the sweep at all."""
    env_steps: int = 0
    unreadable: int = 0
    """Seeds read whose value is not finite (a NaN in eval.csv): counted, never dropped."""


# ----------------------------------------------------------------------------- the numbers


def prob_beats(x: np.ndarray, y: np.ndarray) -> float:
    """P(a seed of x beats one of y), ties 1/2."""
    d = x[:, None] - y[None, :]
    return float((d > 0).mean() + 0.5 * (d == 0).mean())


def hanley_mcneil_var(a: float, n: int, m: int) -> float:
    """Hanley & McNeil's variance of A from n of our seeds and m of the paper's."""
    q1, q2 = a / (2.0 - a), 2.0 * a * a / (1.0 + a)
    return max(a * (1 - a) + (n - 1) * (q1 - a * a) + (m - 1) * (q2 - a * a), 0.0) / (n * m)


def _floor(band: tuple[float, float]) -> float:
    return SPREAD_FLOOR * (max(band) - min(band)) / 2.0


def _sd(x: np.ndarray, axis=-1) -> np.ndarray:
    return np.std(x, axis=axis, ddof=1)


def consistency_q(ours_mean, ours_sd, n, paper_mean, paper_sd, m, floor) -> np.ndarray:
    """Sum over tasks (axis 0) of squared standardised differences of means. Per task (shape [T],
    or [T, B] for B redraws): each difference over the paper's sd (at least ``floor``), ours
    spreading k times that, k^2 the median over tasks of (our sd / the paper's)^2: one suite-wide
    factor, since 3 seeds' sd per task is noise."""
    col = (-1, *([1] * (np.ndim(ours_mean) - 1)))
    n, m, floor = (np.asarray(v, float).reshape(col) for v in (n, m, floor))
    scale = np.maximum(paper_sd, floor)
    k2 = np.median((ours_sd / scale) ** 2, axis=0)
    z = (ours_mean - paper_mean) / (scale * np.sqrt(k2 / n + 1.0 / m))
    return np.sum(z * z, axis=0)


def consistency_null(papers: list[np.ndarray], ns: list[int], floors: list[float], rng: np.random.Generator,
                     redraws: int = REDRAWS) -> np.ndarray:
    """The guard's statistic when both sides are redrawn (with replacement) from the paper's seeds,
    each redraw standardised by its own paper side's sd, as the observed one is by the paper's:
    the scale's own sampling error counts. A redraw's sd is taken as at least REDRAW_SD_FLOOR of
    the published one, so the few redraws that repeat one seed (sparse tasks) do not make the
    yardstick vanish."""
    om, osd, pm, psd = [], [], [], []
    for y, n in zip(papers, ns):
        a = y[rng.integers(0, y.size, (redraws, n))]
        b = y[rng.integers(0, y.size, (redraws, y.size))]
        om.append(a.mean(1)), osd.append(_sd(a)), pm.append(b.mean(1))
        psd.append(np.maximum(_sd(b), REDRAW_SD_FLOOR * _sd(y)))
    return consistency_q(np.array(om), np.array(osd), ns, np.array(pm), np.array(psd), [y.size for y in papers],
                         floors)


def floors(bands: list[tuple[float, float]]) -> list[float]:
    return [_floor(b) for b in bands]


@dataclass(frozen=True)
class SuiteNumbers:
    """Every figure the verdict rests on, over the tasks with complete seeds."""

    a: np.ndarray
    """Per task P(ours > paper)."""
    estimate: float
    se: float
    interval: tuple[float, float]
    q: float
    q_critical: float
    q_p: float
    spread_factor: float
    p: np.ndarray
    """Per task two-sided Welch-Hsu p-value."""
    p_holm: np.ndarray
    differ: np.ndarray
    """Per task: Holm-significant at GUARD_ALPHA."""
    se_diff: np.ndarray
    df: np.ndarray

    @property
    def consistency_fires(self) -> bool:
        return bool(self.q > self.q_critical)


def numbers(ours: list[np.ndarray], papers: list[np.ndarray], bands: list[tuple[float, float]],
            rng: np.random.Generator, redraws: int = REDRAWS, q_null: np.ndarray | None = None) -> SuiteNumbers:
    """The suite's statistic, its interval and both guards (``q_null``: a precomputed
    consistency_null for these seed counts, for simulations that reuse one paper)."""
    ns = [x.size for x in ours]
    ms = [y.size for y in papers]
    fl = np.array(floors(bands))
    a = np.array([prob_beats(x, y) for x, y in zip(ours, papers)])
    var = np.array([hanley_mcneil_var(ai, n, m) for ai, n, m in zip(a, ns, ms)])
    t = len(ours)
    est = float(a.mean())
    se = float(math.sqrt(var.sum()) / t)
    z = float(scipy.stats.norm.ppf(1 - (1 - CONFIDENCE) / 2))
    om, osd = np.array([x.mean() for x in ours]), np.array([_sd(x) for x in ours])
    pm, psd = np.array([y.mean() for y in papers]), np.array([_sd(y) for y in papers])
    q = float(consistency_q(om, osd, ns, pm, psd, ms, fl))
    null = q_null if q_null is not None else consistency_null(papers, ns, list(fl), rng, redraws)
    crit = float(np.quantile(null, 1 - GUARD_ALPHA))
    k2 = float(np.median((osd / np.maximum(psd, fl)) ** 2))
    se_d = np.sqrt(np.maximum(osd, fl) ** 2 / np.array(ns) + np.maximum(psd, fl) ** 2 / np.array(ms))
    df = np.minimum(ns, ms) - 1.0
    p = 2 * scipy.stats.t.sf(np.abs(om - pm) / se_d, df)
    p_holm = np.array(I.holm(p))
    return SuiteNumbers(a, est, se, (est - z * se, est + z * se), q, crit, float(np.mean(null >= q)),
                        math.sqrt(k2), p, p_holm, p_holm <= GUARD_ALPHA, se_d, df)


GUARDS = ("consistency", "per_task")


def decide(nums: SuiteNumbers, guards: tuple[str, ...] | bool = GUARDS) -> str:
    """The rule on complete seeds (no seed accounting). ``guards``: those applied (False: none),
    so the tests and the bench can show the rule without one passing what it stops."""
    guards = GUARDS if guards is True else () if guards is False else guards
    lo, hi = nums.interval
    if ("consistency" in guards and nums.consistency_fires) or ("per_task" in guards and nums.differ.any()):
        return NOT_REPLICATED
    if hi < 0.5 - MARGIN or lo > 0.5 + MARGIN:
        return NOT_REPLICATED
    if 0.5 - MARGIN <= lo and hi <= 0.5 + MARGIN:
        return REPLICATED
    return INCONCLUSIVE


def _more_seeds(nums: SuiteNumbers, ns: list[int], ms: list[int]) -> int | None:
    """Extra seeds a task at which the interval, with each task's A as now, would decide: a
    plug-in planning figure, None when MAX_SEEDS would not."""
    z = float(scipy.stats.norm.ppf(1 - (1 - CONFIDENCE) / 2))
    n0 = min(ns)
    for extra in range(1, MAX_SEEDS - n0 + 1):
        var = sum(hanley_mcneil_var(a, n + extra, m) for a, n, m in zip(nums.a, ns, ms))
        half = z * math.sqrt(var) / len(ns)
        lo, hi = nums.estimate - half, nums.estimate + half
        if (0.5 - MARGIN <= lo and hi <= 0.5 + MARGIN) or hi < 0.5 - MARGIN or lo > 0.5 + MARGIN:
            return extra
    return None


PLAN_REPS = 200
"""Simulated sweeps per planning figure (power): +-3% at 80%."""


def power(papers: list[np.ndarray], bands: list[tuple[float, float]], n: int, reps: int = PLAN_REPS,
          seed: int = 0) -> float:
    """P(replicated) of this rule for a method at the paper's value with n of our seeds a task:
    both sides drawn from a normal per task with the paper's mean and sd, so the paper's own
    sampling error counts (the consistency guard's critical value from the published seeds, once,
    for speed). benchmarks/verdicts.py measures this and the wrong methods in full; this is the
    planning figure a dry run prints and a tier's seed count is justified by."""
    rng = np.random.default_rng(seed)
    null = consistency_null(papers, [n] * len(papers), floors(bands), np.random.default_rng(seed + 1))
    mu, sd = [float(y.mean()) for y in papers], [float(_sd(y)) for y in papers]
    hits = 0
    for _ in range(reps):
        paper = [rng.normal(m_, s_, y.size) for m_, s_, y in zip(mu, sd, papers)]
        ours = [rng.normal(m_, s_, n) for m_, s_ in zip(mu, sd)]
        hits += decide(numbers(ours, paper, bands, rng, q_null=null)) == REPLICATED
    return hits / reps


def seeds_for_power(papers: list[np.ndarray], bands: list[tuple[float, float]], goal: float,
                    above: int = 1, max_seeds: int = 30) -> int | None:
    """The fewest seeds a task (above+1..max_seeds) at which power() reaches goal, by bisection
    (power grows with seeds); None when max_seeds does not."""
    if power(papers, bands, max_seeds) < goal:
        return None
    lo, hi = max(2, above + 1), max_seeds
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if power(papers, bands, mid) >= goal else (mid + 1, hi)
    return lo


def detectable(se: float, df: float, tasks: int) -> float:
    """The smallest true difference per-task Welch-Hsu + Holm (at its first step, GUARD_ALPHA /
    tasks) detects with probability POWER, in points."""
    if df < 1 or not math.isfinite(se):
        return math.inf
    return float((scipy.stats.t.ppf(1 - GUARD_ALPHA / tasks / 2, df) + scipy.stats.t.ppf(POWER, df)) * se)


# ----------------------------------------------------------------------------- the verdict row


def _names(tasks) -> str:
    tasks = list(tasks)
    return ", ".join(tasks[:8]) + (f" and {len(tasks) - 8} more" if len(tasks) > 8 else "")


def _task_problem(t: TaskData) -> str | None:
    if t.account is None:
        return "no run in this sweep"
    acc = t.account
    if acc.absent:
        return acc.absent_note()
    if t.unreadable:
        return f"{t.unreadable} seed{'s' if t.unreadable != 1 else ''} without a finite value"
    if t.ours.size < 2:
        return f"{t.ours.size} seed{'s' if t.ours.size != 1 else ''} with a value, 2 needed"
    return None


def verdict(arm: str, budget: str, tasks: list[TaskData], seed: int = 0, redraws: int = REDRAWS) -> dict:
    """One report.json ``suite`` row for ``arm`` at ``budget`` over ``tasks``."""
    problems = {t.task: p for t in tasks if (p := _task_problem(t))}
    good = [t for t in tasks if t.task not in problems]
    diverged = {t.task: t.account.diverged for t in good if t.account and t.account.diverged}
    rows = {t.task: {"task": t.task, "check": t.check_id, "env_steps": t.env_steps,
                     "seeds": int(t.ours.size), "paper_seeds": int(t.paper.size),
                     "asked": len(t.account.asked) if t.account else 0,
                     "ours_mean": _num(t.ours.mean()) if t.ours.size else None,
                     "paper_mean": _num(t.paper.mean()), "verdict": "inconclusive",
                     "reason": problems.get(t.task, "")} for t in tasks}
    out = {"arm": arm, "budget": budget, "verdict": INCONCLUSIVE,
           "statistic": "P(our seed beats the paper's), mean over tasks (ties 1/2); Hanley-McNeil standard error",
           "estimate": None, "interval": [None, None], "confidence": CONFIDENCE,
           "margin": [0.5 - MARGIN, 0.5 + MARGIN], "tasks": [], "tasks_differ": [],
           "tasks_incomplete": sorted(problems), "diverged": {k: list(v) for k, v in diverged.items()},
           "guards": {}, "more_seeds_needed": None, "reason": ""}
    env = sorted({t.env_steps for t in tasks})
    out["env_steps"] = env[0] if len(env) == 1 else None
    if not good:
        out["tasks"] = [rows[t.task] for t in tasks]
        out["reason"] = f"no task has the seeds to judge ({_problems(problems)})"
        return out
    nums = numbers([t.ours for t in good], [t.paper for t in good], [t.band for t in good],
                   np.random.default_rng(seed), redraws)
    ns, ms = [t.ours.size for t in good], [t.paper.size for t in good]
    for i, t in enumerate(good):
        rows[t.task].update(_task_row(t, nums, i, len(good)))
    out["tasks"] = [rows[t.task] for t in tasks]
    differ = [t.task for t, d in zip(good, nums.differ) if d]
    out.update(estimate=nums.estimate, interval=[nums.interval[0], nums.interval[1]], se=nums.se,
               tasks_differ=differ)
    out["guards"] = {
        "consistency": {"statistic": nums.q, "critical": nums.q_critical, "p_value": nums.q_p, "level": GUARD_ALPHA,
                        "spread_factor": nums.spread_factor, "fires": nums.consistency_fires,
                        "critical_from": f"{redraws} redraws of both sides from the paper's seeds"},
        "per_task": {"test": "Welch, Hsu's df min(n, m) - 1, two-sided; Holm over the tasks", "level": GUARD_ALPHA,
                     "fires": bool(differ), "tasks": differ},
        "interval_alone": decide(nums, guards=False),
    }
    est = (f"mean P(ours > paper) {nums.estimate:.3f} [{nums.interval[0]:.3f}, {nums.interval[1]:.3f}] "
           f"({CONFIDENCE:.0%}) on {len(good)} task{'s' if len(good) != 1 else ''}")
    band = f"0.5 +- {MARGIN:g}"
    guard_notes = []
    if differ:
        guard_notes.append(f"{_names(differ)} differ{'s' if len(differ) == 1 else ''} from the paper (Welch-Hsu, "
                           f"Holm over {len(good)} tasks at {GUARD_ALPHA:.1%})")
    if nums.consistency_fires:
        guard_notes.append(f"the tasks' differences are larger than the paper's own seeds make (consistency "
                           f"{fmt(nums.q)} > {fmt(nums.q_critical)}, p {nums.q_p:.3g})")
    rule = decide(nums)
    div = (f"; diverged seeds counted at their last finite evaluation on {_names(diverged)}" if diverged else "")
    if problems:
        shown = f"{rule.replace('_', ' ')} on them" if rule != INCONCLUSIVE else "undecided on them"
        out["reason"] = (f"{len(problems)} of {len(tasks)} tasks cannot be read ({_problems(problems)}); on the "
                         f"{len(good)} complete: {est}, {shown}" + (f"; {'; '.join(guard_notes)}" if guard_notes else "")
                         + div)
        return out
    if rule == NOT_REPLICATED:
        out["verdict"] = NOT_REPLICATED
        if guard_notes:
            out["reason"] = f"{'; '.join(guard_notes)}; {est}" + div
        else:
            above = nums.interval[0] > 0.5 + MARGIN
            out["reason"] = (f"{est} lies wholly {'above' if above else 'below'} {band}"
                             + (": far better than the paper, suspect a counting bug" if above else "") + div)
        return out
    if rule == REPLICATED:
        if diverged:
            out["reason"] = (f"{est} lies inside {band} and no guard fires, but a diverged seed's carried value is a "
                             "best case for it, so no replication is claimed" + div)
            return out
        out["verdict"] = REPLICATED
        out["reason"] = f"{est} lies inside {band}; no task differs, the differences are as the paper's seeds make"
        return out
    more = _more_seeds(nums, ns, ms)
    out["more_seeds_needed"] = more
    tail = (f"; about {more} more seed{'s' if more != 1 else ''} a task would decide it if each task's P held"
            if more else f"; even {MAX_SEEDS} seeds a task would not decide it if each task's P held")
    out["reason"] = f"{est} straddles {band}; no guard fires" + div + tail
    return out


def _task_row(t: TaskData, nums: SuiteNumbers, i: int, tasks: int) -> dict:
    """What a task can say: differs (Holm), equivalent within the band (TOST: the 90% Welch-Hsu
    interval inside the band's margin), else consistent with the smallest detectable difference."""
    ref = I.Reference(float(t.paper.mean()), samples=tuple(float(v) for v in t.paper))
    sd = float(_sd(t.ours))
    lo, hi = I.welch_from_moments(float(t.ours.mean()), sd, int(t.ours.size), ref, confidence=CONFIDENCE)
    d = float(t.ours.mean() - t.paper.mean())
    m_lo, m_hi = min(t.band) - ref.value, max(t.band) - ref.value
    mdd = detectable(float(nums.se_diff[i]), float(nums.df[i]), tasks)
    if nums.differ[i]:
        label = "differs"
        reason = f"ours - paper {fmt(d)} (Welch-Hsu p {nums.p[i]:.3g}, Holm {nums.p_holm[i]:.3g} <= {GUARD_ALPHA:g})"
    elif m_lo <= lo and hi <= m_hi:
        label = "equivalent within the band"
        reason = f"ours - paper {fmt(d)} [{fmt(lo)}, {fmt(hi)}] (90%) inside the margin [{fmt(m_lo)}, {fmt(m_hi)}]"
    else:
        label = "consistent: no difference shown"
        reason = (f"ours - paper {fmt(d)} [{fmt(lo)}, {fmt(hi)}] (90%); the smallest difference detectable at "
                  f"{POWER:.0%} power at these seeds is {fmt(mdd)} points")
    return {"verdict": label, "reason": reason, "p_beats": float(nums.a[i]), "difference": _num(d),
            "ci90": [_num(lo), _num(hi)], "margin": [_num(m_lo), _num(m_hi)], "p_value": _num(nums.p[i]),
            "p_holm": _num(nums.p_holm[i]), "detectable_80": _num(mdd)}


def _problems(problems: dict[str, str]) -> str:
    items = list(problems.items())
    text = "; ".join(f"{k}: {v}" for k, v in items[:6])
    return text + (f"; and {len(items) - 6} more" if len(items) > 6 else "")


def _num(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def line(row: dict) -> str:
    """'@100k replicated on 24 tasks (0.50 [0.46, 0.54])', for the command's last line."""
    est = "" if row["estimate"] is None else f" ({row['estimate']:.2f} [{row['interval'][0]:.2f}, {row['interval'][1]:.2f}])"
    what = row["verdict"].replace("_", " ")
    n = len(row["tasks"])
    extra = "".join(f", {word}: {_names(row[key])}" for key, word in
                    (("tasks_incomplete", "incomplete"), ("tasks_differ", "differ")) if row[key])
    return f"{row['arm']} @{row['budget']} {what} on {n} tasks{est}{extra}"
