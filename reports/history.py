"""Nightly regression runs: a results history (CSV) and the comparison of two sweeps.

One history row per (paper, arm, task) and night: the return at the sweep's budget with its
95% bootstrap interval over seeds, and the worst verdict among that task's checks. A
regression is a new interval lying wholly below the last good night's (or the other sweep's);
an improvement wholly above. Overlapping intervals are "no change": noise is not news.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

from reports import report as rep
from reports import stats

HISTORY_COLUMNS = ["date", "commit", "paper", "tier", "arm", "task", "versions", "protocol_sha256", "budget",
                   "metric", "value", "ci_lo", "ci_hi", "seeds", "failed", "verdict"]
_VERDICT_ORDER = {"not_replicated": 0, "inconclusive": 1, "replicated": 2, "": 3}


def task_summaries(tier_dir: Path, report: dict | None = None) -> list[dict]:
    """Per (arm, task): return at the last evaluation every usable seed reached, with its CI."""
    report = report or rep.build(tier_dir)
    runs = rep.collect(tier_dir)
    groups: dict = defaultdict(list)
    for r in runs:
        groups[(r.arm, r.task)].append(r)
    worst: dict = {}
    for row in report["checks"]:
        k = (row["arm"], row["task"])
        if _VERDICT_ORDER[row["verdict"]] < _VERDICT_ORDER.get(worst.get(k, ""), 3):
            worst[k] = row["verdict"]
    out = []
    for (arm, task), rs in sorted(groups.items()):
        ok = [r for r in rs if r.status == "ok" and r.evals]
        finals = [float(r.evals[-1]["return_mean"]) for r in ok]
        at = min((int(r.evals[-1]["env_steps"]) for r in ok), default=0)
        point, lo, hi = stats.bootstrap_ci(finals, "mean", 10_000, 0.95, 0) if finals else (float("nan"),) * 3
        out.append({"arm": arm, "task": task, "metric": f"return@{at}", "value": point, "ci_lo": lo, "ci_hi": hi,
                    "seeds": len(finals), "failed": sum(r.status in ("failed", "diverged") for r in rs),
                    "verdict": worst.get((arm, task), "")})
    return out


def append_history(path: Path, tier_dir: Path, report: dict) -> list[dict]:
    rows = []
    versions = {}
    runs = rep.collect(tier_dir)
    if runs:
        v = runs[0].manifest.get("versions", {})
        versions = {k: v.get(k) for k in ("torch", "mujoco", "dm-control", "gymnasium") if k in v}
    for s in task_summaries(tier_dir, report):
        rows.append({"date": report["generated"], "commit": report["commit"], "paper": report["paper"],
                     "tier": report["tier"], "versions": json.dumps(versions, sort_keys=True),
                     "protocol_sha256": report["protocol_sha256"], "budget": report["budget"], **s})
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=HISTORY_COLUMNS)
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return rows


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
            return {(r["arm"], r["task"]): r for r in rows}
    return {}


def compare(new: list[dict], old: dict[tuple[str, str], dict]) -> list[dict]:
    """Rows of (arm, task, change) with change in regression | improvement | no change | new."""
    out = []
    for s in new:
        prev = old.get((s["arm"], s["task"]))
        if prev is None:
            change = "new"
        else:
            p_lo, p_hi = float(prev["ci_lo"]), float(prev["ci_hi"])
            if float(s["ci_hi"]) < p_lo:
                change = "regression"
            elif float(s["ci_lo"]) > p_hi:
                change = "improvement"
            else:
                change = "no change"
        out.append({**s, "change": change, "previous": prev})
    return out


def print_comparison(title: str, rows: list[dict], file=None) -> bool:
    """Print the table; True when something regressed."""
    file = file or sys.stdout
    print(f"{title}:", file=file)
    for r in rows:
        prev = r["previous"]
        was = (f"{float(prev['value']):.1f} [{float(prev['ci_lo']):.1f}, {float(prev['ci_hi']):.1f}]"
               if prev else "-")
        print(f"  {r['arm']}/{r['task']} {r['metric']}: {r['value']:.1f} [{r['ci_lo']:.1f}, {r['ci_hi']:.1f}] "
              f"was {was}: {r['change'].upper() if r['change'] == 'regression' else r['change']}", file=file)
    return any(r["change"] == "regression" for r in rows)


def compare_dirs(root: Path, other: Path) -> int:
    mine = {(d.parent.name, d.name): d for d in rep.sweep_dirs(root)}
    theirs = {(d.parent.name, d.name): d for d in rep.sweep_dirs(other)}
    regressed = False
    for key in sorted(set(mine) & set(theirs)):
        old = {(s["arm"], s["task"]): s for s in task_summaries(theirs[key])}
        rows = compare(task_summaries(mine[key]), old)
        regressed |= print_comparison(f"{key[0]}/{key[1]} against {other}", rows)
    if not set(mine) & set(theirs):
        print(f"nothing to compare: no paper/tier is in both {root} and {other}", file=sys.stderr)
    return 1 if regressed else 0


def nightly_main(argv: list[str]) -> int:
    """`replicate nightly`: every paper's nightly tier and its full ci tier (per-commit CI runs some
    ci tiers only at a smoke budget, so their learning gates are run here), each with its report,
    history and comparison with the last good night."""
    from replications import cli
    from replications.registry import PAPERS

    p = cli._Parser(prog="replicate nightly", description="run every paper's nightly and ci tiers and compare")
    p.add_argument("--papers", nargs="+", default=sorted(PAPERS))
    p.add_argument("--tiers", nargs="+", default=["ci", "nightly"], choices=["ci", "nightly"])
    p.add_argument("--out", default="nightly")
    p.add_argument("--device", default="auto")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--history", default=None, help="history CSV (default: OUT/history.csv)")
    a = p.parse_args(argv)
    unknown = [x for x in a.papers if x not in PAPERS]
    if unknown:
        raise cli.UsageError(f"unknown paper(s) {', '.join(unknown)} (known: {', '.join(sorted(PAPERS))})")
    out = Path(a.out) / time.strftime("%Y-%m-%d")
    history = Path(a.history) if a.history else Path(a.out) / "history.csv"
    code = 0
    for paper in a.papers:
        for tier in a.tiers:
            args = ["--tier", tier, "--out", str(out), "--device", a.device, "--quiet"]
            if a.workers:
                args += ["--workers", str(a.workers)]
            code = max(code, cli.cmd_paper(paper, args))
            tier_dir = out / paper / tier
            report = json.loads((tier_dir / "report.json").read_text())
            before = read_history(history)
            rows = append_history(history, tier_dir, report)
            old = last_good_night(before, paper, tier, report["generated"])
            if print_comparison(f"{paper}/{tier} against the last good night", compare(rows, old)):
                code = 1
    return code
