"""`replicate nightly`: every paper's nightly tier and its full ci tier, each with its report, a
row per (arm, task) in the results history, and the comparison with the last good night."""

from __future__ import annotations

import json
import time
from pathlib import Path

from replicate import paper_sweep
from replicate.usage import Parser, UsageError
from replications import NAMES


def main(argv: list[str]) -> int:
    """`replicate nightly`: every paper's nightly tier and its full ci tier (per-commit CI runs some
    ci tiers only at a smoke budget, so their learning gates are run here), each with its report,
    history and comparison with the last good night."""
    p = Parser(prog="replicate nightly",
               description="Run every paper's nightly tier and its full ci tier into OUT/DATE, write each report,\n"
                           "append a row per (arm, task) to the history CSV and compare with the last good night\n"
                           "(exit 1 on a regression or a required check that does not hold).",
               examples=["replicate nightly", "replicate nightly --papers drqv2 redq --tiers ci --out /data/nightly"])
    p.add_argument("--papers", nargs="+", default=sorted(NAMES))
    p.add_argument("--tiers", nargs="+", default=["ci", "nightly"], choices=["ci", "nightly"])
    p.add_argument("--out", default="nightly")
    p.add_argument("--device", default="auto")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--history", default=None, help="history CSV (default: OUT/history.csv)")
    a = p.parse_args(argv)
    from reports.history import append_history, compare, keyed, last_good_night, print_comparison, read_history

    unknown = [x for x in a.papers if x not in NAMES]
    if unknown:
        raise UsageError(f"unknown paper(s) {', '.join(unknown)} (known: {', '.join(sorted(NAMES))})")
    out = Path(a.out) / time.strftime("%Y-%m-%d")
    history = Path(a.history) if a.history else Path(a.out) / "history.csv"
    code = 0
    for paper in a.papers:
        new, old = [], {}
        for tier in a.tiers:
            args = ["--tier", tier, "--out", str(out), "--device", a.device, "--quiet"]
            if a.workers:
                args += ["--workers", str(a.workers)]
            code = max(code, paper_sweep.cmd_paper(paper, args))
            tier_dir = out / paper / tier
            report = json.loads((tier_dir / "report.json").read_text())
            before = read_history(history)
            new += keyed(tier, append_history(history, tier_dir, report)).values()
            old.update(keyed(tier, last_good_night(before, paper, tier, report["generated"])))
        if print_comparison(f"{paper} against the last good night", compare(new, old)):
            code = 1
    return code
