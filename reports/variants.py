"""The report's section on derived arms (``--set``, ``--arm-file``): each against its base arm.

A derived arm is not the paper's, so no protocol check reads it; instead, per task, this section
compares its seeds with its base arm's seeds in the same sweep at the frames both reached:

- **probability of improvement** P(derived > base) of the return there, with a 95% percentile
  bootstrap interval over seeds (``reports.stats.probability_of_improvement_ci``, rliable's
  definition); "better" is claimed only when the whole interval lies above 0.5, "worse" only
  when it lies below;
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

from reports import inference, stats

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
    point, lo, hi = stats.probability_of_improvement_ci(a, b, n_resamples=n_resamples, confidence=0.95, seed=seed)
    verdict = "better" if lo > 0.5 else "worse" if hi < 0.5 else "no difference shown"
    row.update(frames=int(frames), mean=float(a.mean()), base_mean=float(b.mean()),
               probability_of_improvement={**_interval(point, lo, hi), "interval": "percentile bootstrap 95% over seeds"},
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
    word = {"better": "better than", "worse": "worse than", "no difference shown": "not shown different from"}[verdict]
    row["reason"] = (f"{arm} is {word} {base} at {int(frames)} frames: P(improvement) "
                     f"{point:.2f} [{lo:.2f}, {hi:.2f}] over {len(a)} vs {len(b)} seeds")
    return row


def _fmt(x, digits: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.{digits}g}"


INTRO = ("Arms made with `--set` or `--arm-file`: not the paper's, so no protocol check reads them. Each is "
         "compared with its base arm at the frames both reached: P(improvement) of the return, with a 95% "
         "bootstrap interval over seeds (better or worse only when the interval excludes 0.5), and the ratio of "
         "mean steps to a threshold (below 1: faster), with Fieller's 95% interval.")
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
        p, s = r["probability_of_improvement"], r["steps_to_threshold_ratio"]
        ratio = f"{_fmt(s['value'])} [{_fmt(s['ci95'][0])}, {_fmt(s['ci95'][1])}]" + (f" ({s['note']})" if s["note"] else "")
        out.append([r["arm"], r["task"], str(r["frames"]), f"{len(r['seeds'])} ({len(r['base_seeds'])})",
                    f"{_fmt(r['mean'], 4)} ({_fmt(r['base_mean'], 4)})",
                    f"{_fmt(p['value'], 2)} [{_fmt(p['ci95'][0], 2)}, {_fmt(p['ci95'][1], 2)}]", r["verdict"], ratio,
                    f"{_fmt(s['threshold'], 4)} ({s['threshold_from']})"])
    notes = [f"{r['arm']}/{r['task']}: left out (failed or no evaluation) derived seeds {r['left_out']['derived']}, "
             f"base seeds {r['left_out']['base']}" for r in rows if r["left_out"]["derived"] or r["left_out"]["base"]]
    return out, notes
