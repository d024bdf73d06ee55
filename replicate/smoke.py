"""A smoke check for runs too short to learn: they finished, their losses stayed finite, and
the critic's Q estimate moved up from its initial value (rewards are non-negative on DMC, so
a critic that learns anything raises Q), and each run directory and the tier's report hold the
files docs/DESIGN.md promises.

    python -m replicate.smoke DIR PAPER TIER

Used by per-commit CI where a paper's learning check does not fit in CI's time (the nightly
job runs the full `ci` tier and its learning gate instead). Exit 0 when every run passes.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

LOSS_COLUMNS = ("critic_loss", "actor_loss", "alpha_loss", "q_mean", "target_q")
RUN_FILES = ("manifest.json", "eval.csv", "train.csv", "checkpoint.pt", "done.json")
EVAL_HEADER = ("env_steps", "agent_steps", "updates", "return_mean", "return_std", "episodes", "wall_s")
"""eval.csv's first columns (docs/DESIGN.md, run directory)."""
REPORT_FILES = ("report.md", "report.json", "report.rrd")


def check_run(run_dir: Path) -> list[str]:
    problems = [f"no {name}" for name in RUN_FILES if not (run_dir / name).exists()]
    if (run_dir / "eval.csv").exists():
        header = tuple((run_dir / "eval.csv").read_text().partition("\n")[0].split(","))
        if header[:len(EVAL_HEADER)] != EVAL_HEADER:
            problems.append(f"eval.csv header {','.join(header)} does not start {','.join(EVAL_HEADER)}")
    if not (run_dir / "train.csv").exists():
        return problems
    done = json.loads((run_dir / "done.json").read_text()) if (run_dir / "done.json").exists() else {}
    if done.get("status") != "ok":
        problems.append(f"status {done.get('status', 'missing')}: {done.get('reason', '')}")
    with (run_dir / "train.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if float(r.get("updates") or 0) > 0]
    if not rows:
        return problems + ["no training row after updates started"]
    for r in rows:
        for k in LOSS_COLUMNS:
            if r.get(k) not in (None, "") and not math.isfinite(float(r[k])):
                problems.append(f"{k} = {r[k]} at {r['env_steps']} env steps")
    qs = [float(r["q_mean"]) for r in rows if r.get("q_mean") not in (None, "")]
    if len(qs) < 2:
        problems.append("fewer than two q_mean rows to see Q move")
    elif not qs[-1] > qs[0]:
        problems.append(f"Q did not rise: {qs[0]:.4g} -> {qs[-1]:.4g}")
    return problems


def main(argv: list[str]) -> int:
    root, paper, tier = Path(argv[0]), argv[1], argv[2]
    runs = sorted((root / paper / tier).glob("*/*/seed_*"))
    if not runs:
        print(f"smoke: no runs under {root / paper / tier}", file=sys.stderr)
        return 1
    bad = 0
    missing = [name for name in REPORT_FILES if not (root / paper / tier / name).exists()]
    if missing:
        print(f"smoke {paper}/{tier}: no {', '.join(missing)}")
        bad += 1
    for d in runs:
        problems = check_run(d)
        print(f"smoke {d.relative_to(root)}: {'ok' if not problems else '; '.join(problems)}")
        bad += bool(problems)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
