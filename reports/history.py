"""Nightly regression runs: a results history (CSV) and the comparison of two sweeps.

One history row per (paper, tier, arm, task) and night: the per-seed returns at the sweep's
budget, their mean with a Student-t interval, the seeds that diverged or failed, and the worst
verdict among that task's checks. A comparison is made only between like and like (same budget,
protocol and checks, else "not comparable", named). A regression is a one-sided Welch test of
"lower than before" that holds after Holm's correction over all of a paper's rows that night, so
the chance of any false alarm per paper and night stays at most 5%; a seed newly diverged or
failed is a regression too. Improvements are tested the same way, the other side.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from harness import records
from reports import inference as I
from reports import report as rep

ALPHA = 0.05
HISTORY_COLUMNS = ["date", "commit", "paper", "tier", "arm", "task", "versions", "protocol_sha256", "budget",
                   "metric", "value", "ci_lo", "ci_hi", "seeds", "failed", "verdict",
                   "values", "diverged_seeds", "failed_seeds", "checks"]
"""The last four were added with the Welch/Holm rule; rows written before them cannot be tested
against (their comparison reads "not comparable")."""
_VERDICT_ORDER = {"not_replicated": 0, "inconclusive": 1, "replicated": 2, "": 3}


def _checks_key(ids: list[str]) -> str:
    return hashlib.sha256(",".join(sorted(ids)).encode()).hexdigest()[:12]


def task_summaries(tier_dir: Path, report: dict | None = None) -> list[dict]:
    """Per (arm, task): each finished seed's return at the last evaluation of its run, with the
    diverged and failed seeds named (never averaged in: they are flagged instead)."""
    runs = rep.collect(tier_dir)
    report = report or rep.build(tier_dir, runs)
    groups: dict = defaultdict(list)
    for r in runs:
        groups[(r.arm, r.task)].append(r)
    worst: dict = {}
    ids: dict = defaultdict(list)
    for row in report["checks"]:
        k = (row["arm"], row["task"])
        ids[k].append(row["id"])
        if _VERDICT_ORDER[row["verdict"]] < _VERDICT_ORDER.get(worst.get(k, ""), 3):
            worst[k] = row["verdict"]
    out = []
    for (arm, task), rs in sorted(groups.items()):
        ok = sorted((r for r in rs if r.status == "ok" and r.evals), key=lambda r: r.seed)
        values = [rep._float(r.evals[-1].get("return_mean")) for r in ok]
        at = min((int(r.evals[-1]["env_steps"]) for r in ok), default=0)
        iv = I.t_interval(values)
        out.append({"arm": arm, "task": task, "metric": f"return@{at}", "value": iv.value, "ci_lo": iv.lo,
                    "ci_hi": iv.hi, "seeds": len(values),
                    "failed": sum(r.status in ("failed", "diverged") for r in rs),
                    "verdict": worst.get((arm, task), ""), "values": values,
                    "diverged_seeds": sorted(r.seed for r in rs if r.status == "diverged"),
                    "failed_seeds": sorted(r.seed for r in rs if r.status == "failed"),
                    "ok_seeds": [r.seed for r in ok], "budget": report["budget"],
                    "protocol_sha256": report["protocol_sha256"], "checks": _checks_key(ids[(arm, task)])})
    return out


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return ";".join(f"{x:.6g}" if isinstance(x, float) else str(x) for x in v)
    return v


def append_history(path: Path, tier_dir: Path, report: dict) -> list[dict]:
    rows = []
    versions = {}
    runs = rep.collect(tier_dir)
    if runs:
        v = runs[0].manifest.get("versions", {})
        versions = {k: v.get(k) for k in ("torch", "mujoco", "dm-control", "gymnasium") if k in v}
    for s in task_summaries(tier_dir, report):
        rows.append({"date": report["generated"], "commit": report["commit"], "paper": report["paper"],
                     "tier": report["tier"], "versions": json.dumps(versions, sort_keys=True), **s})
    old = read_history(path)
    if path.exists() and (not old or list(old[0]) != HISTORY_COLUMNS):
        _rewrite(path, old)  # a history from before the newer columns: keep every row, widen the header
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=HISTORY_COLUMNS, extrasaction="ignore")
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({k: _cell(v) for k, v in r.items()})
    return rows


def _rewrite(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=HISTORY_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k) or "" for k in HISTORY_COLUMNS})
    records.write_text_atomic(path, buf.getvalue())


def read_history(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def last_good_night(history: list[dict], paper: str, tier: str, before: str) -> dict[tuple[str, str], dict]:
    """The latest earlier night of this paper/tier in which no run failed."""
    nights: dict = defaultdict(list)
    for r in history:
        if r["paper"] == paper and r["tier"] == tier and r["date"] < before:
            nights[r["date"]].append(r)
    for date in sorted(nights, reverse=True):
        rows = nights[date]
        if all(int(r["failed"] or 0) == 0 for r in rows):
            return {(r["arm"], r["task"]): _parsed(r) for r in rows}
    return {}


def _parsed(row: dict) -> dict:
    """A history CSV row with its list cells as lists (None where the row predates them)."""
    out = dict(row)
    for key, cast in (("values", float), ("diverged_seeds", int), ("failed_seeds", int)):
        cell = row.get(key)
        out[key] = None if cell is None else [cast(x) for x in cell.split(";") if x != ""]
    if out["values"] is not None and not out["values"] and row.get("seeds") not in (None, "", "0"):
        out["values"] = None
    return out


def _not_comparable(new: dict, old: dict) -> str | None:
    for key, what in (("budget", "budget"), ("protocol_sha256", "protocol"), ("checks", "checks")):
        a, b = str(new.get(key, "")), str(old.get(key, "") or "")
        if not b:
            return f"the earlier row has no {what} recorded (written before comparisons were made like with like)"
        if _norm(a) != _norm(b):
            return f"{what} differs ({b} then, {a} now)"
    if old.get("values") is None:
        return "the earlier row has no per-seed values (written before the Welch rule)"
    return None


def _norm(x: str) -> str:
    try:
        return repr(float(x))
    except ValueError:
        return x


def compare(new: list[dict], old: dict[tuple[str, str, str], dict]) -> list[dict]:
    """Rows with ``change`` in regression | improvement | no change | new | not comparable, for
    one family (all of one paper's rows of a night, keyed (tier, arm, task)): Holm's correction
    runs over the family."""
    out = []
    for s in new:
        prev = old.get((s["tier"], s["arm"], s["task"]))
        row = {**s, "previous": prev, "p_lower": math.nan, "p_higher": math.nan, "note": ""}
        if prev is None:
            row["change"] = "new"
        elif (why := _not_comparable(s, prev)) is not None:
            row["change"], row["note"] = "not comparable", why
        else:
            bad_before = set(prev.get("diverged_seeds") or []) | set(prev.get("failed_seeds") or [])
            newly = sorted((set(s["diverged_seeds"]) | set(s["failed_seeds"])) - bad_before)
            row["p_lower"] = I.welch_test_less(s["values"], prev["values"])
            row["p_higher"] = I.welch_test_less(prev["values"], s["values"])
            if newly:
                row["change"], row["note"] = "regression", f"newly diverged or failed: seed {', '.join(map(str, newly))}"
            elif math.isnan(row["p_lower"]):
                row["change"], row["note"] = "no change", "fewer than 2 seeds on a side: nothing can be tested"
            else:
                row["change"] = "no change"
        out.append(row)
    tested = sum(not math.isnan(r["p_lower"]) for r in out)
    for r in out:  # at Holm's first step, the strictest: what a "no change" can rule out
        r["detectable_drop_80"] = (I.welch_detectable_drop(r["values"], r["previous"]["values"], ALPHA / tested)
                                   if not math.isnan(r["p_lower"]) else math.nan)
    for key, change in (("p_lower", "regression"), ("p_higher", "improvement")):
        adjusted = I.holm([r[key] for r in out])
        for r, p in zip(out, adjusted):
            if r["change"] == "no change" and not math.isnan(p) and p <= ALPHA:
                r["change"] = change
                r["note"] = f"one-sided Welch p {r[key]:.3g}, {p:.3g} after Holm over {len(out)} rows"
    return out


def keyed(tier: str, rows) -> dict[tuple[str, str, str], dict]:
    """Summaries or history rows (a list, or a dict by (arm, task)) keyed (tier, arm, task)."""
    rows = rows.values() if isinstance(rows, dict) else rows
    return {(tier, r["arm"], r["task"]): {**r, "tier": tier} for r in rows}


def _iv(value, lo, hi) -> str:
    def f(x):
        x = float(x)
        return f"{x:.1f}" if math.isfinite(x) else ("inf" if x > 0 else "-inf") if not math.isnan(x) else "nan"
    return f"{f(value)} [{f(lo)}, {f(hi)}]"


def print_comparison(title: str, rows: list[dict], file=None) -> bool:
    """Print the table; True when something regressed."""
    file = file or sys.stdout
    print(f"{title}:", file=file)
    for r in rows:
        prev = r["previous"]
        was = _iv(prev["value"], prev["ci_lo"], prev["ci_hi"]) if prev else "-"
        change = r["change"].upper() if r["change"] == "regression" else r["change"]
        note = f" ({r['note']})" if r["note"] else ""
        mdd = r.get("detectable_drop_80", math.nan)
        if r["change"] == "no change" and not math.isnan(mdd):
            note += (f" (a drop of {mdd:.1f} or more would be flagged 80% of the time at these seeds)"
                     if math.isfinite(mdd) else "")
        print(f"  {r['tier']}/{r['arm']}/{r['task']} {r['metric']}: {_iv(r['value'], r['ci_lo'], r['ci_hi'])} "
              f"({r['seeds']} seeds) was {was}: {change}{note}", file=file)
    return any(r["change"] == "regression" for r in rows)


def against_problem(root: Path, other: Path) -> str | None:
    """Why ``--against OTHER`` cannot be compared with ROOT (missing, no sweep below it, no
    paper/tier in common), or None: a nightly whose baseline has a typo must not pass."""
    if not other.is_dir():
        return f"--against {other}: no such directory"
    theirs = {(d.parent.name, d.name) for d in rep.sweep_dirs(other)}
    if not theirs:
        return f"--against {other}: no runs found (expected PAPER/TIER/ARM/TASK/seed_S/manifest.json below it)"
    mine = {(d.parent.name, d.name) for d in rep.sweep_dirs(root)}
    if not mine & theirs:
        return (f"--against {other}: no paper/tier in common with {root} (it has "
                f"{', '.join(sorted(f'{p}/{t}' for p, t in theirs))})")
    return None


def compare_dirs(root: Path, other: Path) -> int:
    """``replicate report ROOT --against OTHER``: every paper/tier in both, like with like."""
    mine = {(d.parent.name, d.name): d for d in rep.sweep_dirs(root)}
    theirs = {(d.parent.name, d.name): d for d in rep.sweep_dirs(other)}
    shared = sorted(set(mine) & set(theirs))
    if not shared:
        print(f"nothing to compare: no paper/tier is in both {root} and {other}", file=sys.stderr)
        return 0
    regressed = False
    for paper in sorted({p for p, _ in shared}):
        new, old = [], {}
        for tier in sorted(t for p, t in shared if p == paper):
            new += keyed(tier, task_summaries(mine[(paper, tier)])).values()
            old.update(keyed(tier, task_summaries(theirs[(paper, tier)])))
        regressed |= print_comparison(f"{paper} against {other}", compare(new, old))
    return 1 if regressed else 0


def false_regression_rate(tasks: int, n: int, reps: int, rng: np.random.Generator, holm: bool = True) -> float:
    """No true change: how often one night of a paper (``tasks`` rows, n seeds each side) flags a
    regression, through history.compare (Welch + Holm), or per row at 5% without Holm."""
    flagged = 0
    for _ in range(reps):
        new, old = [], {}
        for t in range(tasks):
            row = {"tier": "nightly", "arm": "a", "task": f"t{t}", "metric": "return@1", "budget": 1,
                   "protocol_sha256": "p", "checks": "c", "diverged_seeds": [], "failed_seeds": [],
                   "seeds": n, "value": 0.0, "ci_lo": 0.0, "ci_hi": 0.0}
            new.append({**row, "values": list(rng.normal(0, 1, n))})
            old[("nightly", "a", f"t{t}")] = {**row, "values": list(rng.normal(0, 1, n))}
        if holm:
            flagged += any(r["change"] == "regression" for r in compare(new, old))
        else:
            flagged += any(I.welch_test_less(r["values"], old[(r["tier"], r["arm"], r["task"])]["values"]) <= 0.05
                           for r in new)
    return flagged / reps
