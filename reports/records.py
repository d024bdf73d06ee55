"""The report's reading of run directories: every run directory that holds anything is a run, and
a damaged file (manifest, done.json, eval.csv) makes its run *failed* with a one-line reason that
names the file, instead of a traceback or a run silently left out. The report only reads: the next
``replicate PAPER`` on the run moves a damaged file aside (harness/records.py)."""

from __future__ import annotations

from pathlib import Path

from harness import records

EVAL_REQUIRED = ("env_steps", "return_mean")


def read_run(d: Path) -> tuple[dict, dict | None, list[dict]]:
    """(manifest, done, eval rows) of one run directory ``.../ARM/TASK/seed_S``. An unreadable
    manifest gives one made from the path (arm, task, seed) and done ``failed: unreadable ...``."""
    problems = []
    try:
        manifest = records.read_manifest(d, records.REPORT_KEYS)
        if manifest is None:
            problems.append("no manifest.json")
    except records.Damaged as e:
        manifest, problems = None, [str(e)]
    if manifest is None:
        manifest = {"paper": d.parents[3].name, "tier": d.parents[2].name, "arm": d.parents[1].name,
                    "task": d.parent.name, "seed": int(d.name[5:]), "settings": {"run": {}}}
    try:
        done = records.read_done(d)
    except records.Damaged as e:
        done, problems = None, problems + [str(e)]
    try:
        evals = records.read_rows(d / "eval.csv", EVAL_REQUIRED)
    except records.Damaged as e:
        evals, problems = [], problems + [str(e)]
    if problems:
        done = {**(done or {}), "status": "failed", "reason": "unreadable record: " + "; ".join(problems)}
    return manifest, done, evals


def run_dirs(tier_dir: Path) -> list[Path]:
    """``ARM/TASK/seed_S`` directories under a tier that hold any file (an empty one is a run that
    never started: the sweep's record names it missing)."""
    return [d for d in sorted(Path(tier_dir).glob("*/*/seed_*"))
            if d.is_dir() and d.name[5:].isdigit() and any(p.is_file() for p in d.iterdir())]


write_text_atomic = records.write_text_atomic
