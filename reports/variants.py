"""The report's section on derived arms (``--set``, ``--arm-file``): each against its base arm.

A derived arm is not the paper's, so no protocol check reads it; instead, per task, this section
compares its seeds with its base arm's seeds in the same sweep at the frames both reached:

- **the ordering**, decided by the rule the report's ordering checks use
  (``reports.checks.ordering_check``: an exact one-sided Mann-Whitney test at 5% each way):
  "better" when it shows derived > base, "worse" when it shows base > derived, else "no
  difference shown". Below ``MIN_SEEDS`` finished seeds on a side, or where the seed counts
  cannot reach 5% at all (2 against 2: the smallest p is 1/6), the row says "too few seeds"
  and claims nothing (1 seed against 2 would read ``P(improvement) 1 [1, 1] ... better``);
- **probability of improvement** P(derived > base) of the return there (rliable's definition),
  with a 95% percentile bootstrap interval over seeds (``reports.stats.probability_of_improvement_ci``)
  where there are enough seeds and the resamples disagree; an interval that collapses to a point
  (every resample the same, as on fully separated seeds) is not printed as one;
- **steps-to-threshold ratio**, mean first-crossing frames of the derived arm over the base arm's,
  with Fieller's 95% interval (``reports.inference.fieller_interval``). The threshold is the
  protocol's steps-to-threshold check for the base arm, task and tier where there is one, else 80% of
  the way from the base arm's first to its last mean evaluation. A seed that never crosses counts
  at the frames compared (censored), so the ratio is then a bound, and the row says so.

Failed runs are left out and named; a diverged seed counts at its last finite evaluation.
``compare`` returns plain rows (report.json's ``variants``), ``markdown`` the section's lines.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from reports import checks, inference, stats
from reports.numbers import fmt

MIN_SEEDS = 2
"""Finished seeds each side needs before a comparison is made (the report's checks' default)."""
THRESHOLD_FRACTION = 0.8
"""Without a protocol threshold: this fraction of the base arm's mean gain from first to last evaluation."""


def _curve(run) -> tuple[np.ndarray, np.ndarray]:
    pts = [(float(r["env_steps"]), _float(r.get("return_mean"))) for r in run.evals]
    pts = [(f, v) for f, v in pts if math.isfinite(v)]
    if not pts:
        return np.zeros(0), np.zeros(0)
    f, v = zip(*sorted(pts))
    return np.array(f), np.array(v)


def _float(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _value_at(steps: np.ndarray, values: np.ndarray, frames: float) -> float | None:
    """The last finite evaluation at or before ``frames`` (a diverged seed's last finite one)."""
    keep = steps <= frames
    return float(values[keep][-1]) if keep.any() else None


def _threshold(proto, tier: str, base: str, task: str, base_curves: list) -> tuple[float, str]:
    for c in getattr(proto, "checks", ()):
        if (c.kind == "steps_to_threshold" and c.arm == base and c.task == task and c.threshold is not None
                and tier in c.tiers):
            return float(c.threshold), f"the protocol's {c.id} threshold"
    first = np.mean([v[0] for _, v in base_curves])
    last = np.mean([v[-1] for _, v in base_curves])
    return float(first + THRESHOLD_FRACTION * (last - first)), \
        f"{THRESHOLD_FRACTION:.0%} of {base}'s mean gain from its first to its last evaluation"


def _interval(x: float, lo: float, hi: float) -> dict:
    num = lambda v: None if v is None or not math.isfinite(v) else float(v)  # noqa: E731
    return {"value": num(x), "ci95": [num(lo), num(hi)]}


def compare(runs: list, proto=None, n_resamples: int = 5_000, seed: int = 0) -> list[dict]:
    """One row per (derived arm, task) whose manifests name a base arm (``derived.base_arm``)."""
    derived: dict[str, dict] = {}
    for r in runs:
        d = r.manifest.get("derived")
        if isinstance(d, dict) and d.get("base_arm"):
            derived.setdefault(r.arm, d)
    by = defaultdict(list)
    for r in runs:
        by[(r.arm, r.task)].append(r)
    rows = []
    for arm, d in sorted(derived.items()):
        base = d["base_arm"]
        for task in sorted({t for (a, t) in by if a == arm}):
            rows.append(_compare_one(arm, base, d, task, by[(arm, task)], by.get((base, task), []), proto,
                                     n_resamples, seed))
    return rows


def _usable(runs: list) -> tuple[list, list[int]]:
    ok, failed = [], []
    for r in sorted(runs, key=lambda r: r.seed):
        if r.status in ("ok", "diverged") and len(_curve(r)[0]):
            ok.append(r)
        else:
            failed.append(r.seed)
    return ok, failed


def _compare_one(arm, base, d, task, ours_runs, base_runs, proto, n_resamples, seed) -> dict:
    ours, ours_left = _usable(ours_runs)
    theirs, base_left = _usable(base_runs)
    row = {"arm": arm, "base_arm": base, "task": task, "delta": d.get("delta", {}), "delta_hash": d.get("delta_hash"),
           "seeds": [r.seed for r in ours], "base_seeds": [r.seed for r in theirs],
           "left_out": {"derived": ours_left, "base": base_left}}
    if not ours or not theirs:
        missing = arm if not ours else base
        row.update(frames=None, verdict="no comparison",
                   reason=f"no finished {missing} run on {task}" + (
                       f" (run `replicate PAPER --arms {base}` for the base arm)" if missing == base else ""))
        return row
    curves_a, curves_b = [_curve(r) for r in ours], [_curve(r) for r in theirs]
    frames = min(float(f[-1]) for f, _ in curves_a + curves_b)
    a = np.array([_value_at(f, v, frames) for f, v in curves_a], dtype=float)
    b = np.array([_value_at(f, v, frames) for f, v in curves_b], dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    order = checks.ordering_check(a, b, (arm, base), min_seeds=MIN_SEEDS, seed=seed)
    few = (min(a.size, b.size) < MIN_SEEDS) or inference.smallest_p(a.size, b.size) > checks.ALPHA
    point = stats.probability_of_improvement(a, b) if a.size and b.size else math.nan
    if few:
        lo = hi = math.nan
        how = "none: too few seeds"
    else:
        point, lo, hi = stats.probability_of_improvement_ci(a, b, n_resamples=n_resamples, confidence=0.95, seed=seed)
        how = "percentile bootstrap 95% over seeds"
        if lo == hi:
            lo = hi = math.nan
            how = "none: every bootstrap resample gives the same value (no spread to resample)"
    if few:
        verdict = "too few seeds"
    else:
        verdict = {checks.REPLICATED: "better", checks.NOT_REPLICATED: "worse"}.get(order.verdict, "no difference shown")
    row.update(frames=int(frames), mean=float(a.mean()), base_mean=float(b.mean()),
               probability_of_improvement={**_interval(point, lo, hi), "interval": how},
               rank_test={"p_greater": order.p_value, "p_less": _p_less(a, b, seed), "smallest_p":
                          inference.smallest_p(a.size, b.size), "alpha": checks.ALPHA, "rule": order.interval},
               verdict=verdict)
    thr, how = _threshold(proto, ours[0].manifest.get("tier", ""), base, task, curves_b)
    steps_a = [stats.steps_to_threshold(f, v, thr, frames) for f, v in curves_a]
    steps_b = [stats.steps_to_threshold(f, v, thr, frames) for f, v in curves_b]
    ratio = inference.fieller_interval([s for s, _ in steps_a], [s for s, _ in steps_b])
    ca, cb = sum(c for _, c in steps_a), sum(c for _, c in steps_b)
    note = ""
    if ca or cb:
        bound = "a lower bound" if not cb else "an upper bound" if not ca else "no bound"
        note = (f"{ca} derived and {cb} base seeds never reached it and count at {int(frames)} frames: "
                f"the ratio is {bound}")
    row["steps_to_threshold_ratio"] = {**_interval(ratio.value, ratio.lo, ratio.hi), "threshold": thr,
                                       "threshold_from": how, "interval": ratio.kind,
                                       "censored": {"derived": ca, "base": cb}, "note": note}
    if verdict == "too few seeds":
        row["reason"] = (f"too few seeds to compare {arm} with {base} at {int(frames)} frames: {len(a)} vs {len(b)} "
                         f"(at least {MIN_SEEDS} each, and enough that a rank test can reach p <= "
                         f"{checks.ALPHA:g}: 3 vs 3, or 2 vs 5)")
        return row
    word = {"better": "better than", "worse": "worse than", "no difference shown": "not shown different from"}[verdict]
    shown = f"; P(improvement) 95% bootstrap interval [{lo:.2f}, {hi:.2f}]" if math.isfinite(lo) else ""
    row["reason"] = f"{arm} is {word} {base} at {int(frames)} frames: {order.reason}{shown}"
    return row


def _p_less(a: np.ndarray, b: np.ndarray, seed: int) -> float | None:
    return float(inference.rank_test_greater(b, a, seed)) if a.size and b.size else None


INTRO = ("Arms made with `--set` or `--arm-file`: not the paper's, so no protocol check reads them. Each is "
         "compared with its base arm at the frames both reached, by the report's ordering rule (better or worse "
         "only when a one-sided Mann-Whitney test shows it at 5%; too few seeds when the counts cannot), with "
         "P(improvement) of the return and its 95% bootstrap interval over seeds, and the ratio of mean steps to a "
         "threshold (below 1: faster), with Fieller's 95% interval.")
HEADER = ["derived arm", "task", "frames", "seeds (base)", "mean (base)", "P(improvement) [95%]", "verdict",
          "steps-to-threshold ratio [95%]", "threshold"]


def table(rows: list[dict]) -> tuple[list[list[str]], list[str]]:
    """(table rows under HEADER, notes on seeds left out) for report.md and report.html."""
    out = []
    for r in rows:
        if r.get("frames") is None:
            out.append([r["arm"], r["task"], "n/a", f"{len(r['seeds'])} ({len(r['base_seeds'])})", "n/a", "n/a",
                        r["verdict"], "n/a", r["reason"]])
            continue
        if r["verdict"] == "too few seeds":
            out.append([r["arm"], r["task"], str(r["frames"]), f"{len(r['seeds'])} ({len(r['base_seeds'])})",
                        f"{fmt(r['mean'], 4)} ({fmt(r['base_mean'], 4)})", "n/a (too few seeds)", r["verdict"],
                        "n/a (too few seeds)", r["reason"]])
            continue
        p, s = r["probability_of_improvement"], r["steps_to_threshold_ratio"]
        poi = (f"{fmt(p['value'], 2)} [{fmt(p['ci95'][0], 2)}, {fmt(p['ci95'][1], 2)}]" if p["ci95"][0] is not None
               else f"{fmt(p['value'], 2)} (no interval: every resample agrees)")
        ratio = f"{fmt(s['value'], 3)} [{fmt(s['ci95'][0], 3)}, {fmt(s['ci95'][1], 3)}]" + (f" ({s['note']})" if s["note"] else "")
        out.append([r["arm"], r["task"], str(r["frames"]), f"{len(r['seeds'])} ({len(r['base_seeds'])})",
                    f"{fmt(r['mean'], 4)} ({fmt(r['base_mean'], 4)})",
                    poi, r["verdict"], ratio,
                    f"{fmt(s['threshold'], 4)} ({s['threshold_from']})"])
    notes = [f"{r['arm']}/{r['task']}: left out (failed or no evaluation) derived seeds {r['left_out']['derived']}, "
             f"base seeds {r['left_out']['base']}" for r in rows if r["left_out"]["derived"] or r["left_out"]["base"]]
    return out, notes
