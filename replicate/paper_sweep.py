"""`replicate PAPER`: plan a paper's sweep, refuse bad input before any run starts, run it on a
backend and write its report."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from harness import estimate, locks, sweep
from harness.backends import BackendOptions, BackendUnavailable, check_backend
from harness.runner import RunError, prepare
from protocols import variants
from replicate import guard
from replicate.usage import (EXIT_FAILED, EXIT_OK, Parser, UsageError, check_out, check_workers, no_duplicates,
                             parse_seeds, resolve_device)
from replications import PAPERS
from reports import report as rep
from harness.live import ENV as LIVE_ENV  # issue 17: --live flag


def _paper_parser(paper: str) -> argparse.ArgumentParser:
    p = Parser(prog=f"replicate {paper}",
               description=f"Run {paper}'s sweep: plan the tier's runs (arms x tasks x seeds), print the plan with\n"
                           "its estimated wall time on this machine, run them on a backend (finished runs are\n"
                           "skipped, interrupted ones resume) and write the report next to the runs.",
               examples=[f"replicate {paper} --tier ci --dry-run",
                         f"replicate {paper} --tier ci --workers 2",
                         f"replicate {paper} --tier nightly --device cuda --seeds 0-1",
                         f"replicate {paper} --tier ci --set agent.lr=3e-4   (a derived arm beside the base arm)",
                         f"replicate {paper} --tier paper --backend slurm --partition gpu"])
    p.add_argument("--tier", default="paper", choices=["ci", "nightly", "paper"], help="protocol tier")
    p.add_argument("--budget", help="env steps per run (frames, before action repeat): 100k, 1M, 2.5e5, 500_000")
    p.add_argument("--arms", nargs="+", help="arms to run (default: the tier's)")
    p.add_argument("--tasks", nargs="+", help="tasks to run (default: the tier's)")
    p.add_argument("--seeds", nargs="+", help="seeds: a list (0 1 2) or a range (0-4)")
    p.add_argument("--out", default="runs", help="sweep root directory")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda[:i]")
    p.add_argument("--backend", default="local", choices=["local", "slurm", "ray"])
    p.add_argument("--workers", type=int, default=None, help="runs in parallel (local backend)")
    p.add_argument("--partition", help="Slurm partition (--backend slurm)")
    p.add_argument("--account", help="Slurm account (--backend slurm)")
    p.add_argument("--array-parallelism", type=int, default=64, help="Slurm array tasks at once")
    p.add_argument("--ray-address", help="address of a running Ray cluster (--backend ray); default: a local one")
    p.add_argument("--resume", action="store_true", help="resume interrupted runs (always done; kept for scripts)")
    p.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--live", action="store_true",  # issue 17: --live flag
                   help="stream each run's evaluations and training rows to RUN_DIR/live.rrd (and a listening rerun viewer)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="sets",
                   help="change one setting (env., agent. or run.; a TOML value), repeatable: runs a derived arm "
                        "named by the change (drqv2+lr=3e-4) beside its base arm")
    p.add_argument("--arm-file", help="a TOML file of [env]/[agent]/[run] changes: a derived arm named BASE+STEM")
    p.add_argument("--plan-detail", action="store_true", help="list every run in the plan (default: a table "
                                                              "by arm and task when there are many)")
    p.add_argument("--no-estimate", action="store_true", help="skip the short measurement behind the wall-time "
                                                              "estimate")
    return p


def cmd_paper(paper: str, argv: list[str]) -> int:
    if paper not in PAPERS:
        raise UsageError(f"unknown paper or command {paper!r} (papers: {', '.join(sorted(PAPERS))}; "
                         "commands: list, report, doctor, bench, nightly)")
    a = _paper_parser(paper).parse_args(argv)
    try:
        budget = sweep.parse_budget(a.budget) if a.budget is not None else None
    except ValueError as e:
        raise UsageError(str(e)) from None
    seeds = parse_seeds(a.seeds)
    no_duplicates("--arms", a.arms)
    no_duplicates("--tasks", a.tasks)
    check_out(a.out)
    check_workers(a.workers)
    device = resolve_device(a.device)
    if a.live:  # issue 17: --live flag; the env var reaches the runner in every worker process
        os.environ[LIVE_ENV] = os.environ.get(LIVE_ENV) or "1"
    workers = a.workers or sweep.default_workers()
    out = Path(a.out)
    if not a.dry_run:
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / ".write-test").write_text("")
            (out / ".write-test").unlink()
        except OSError as e:
            raise UsageError(f"output directory {out} is not writable ({e.strerror})") from None
    try:
        variant = variants.from_cli(PAPERS[paper].protocol(), a.sets, a.arm_file)
    except variants.VariantError as e:
        raise UsageError(str(e)) from None
    try:
        proto, runs = sweep.plan(PAPERS[paper], a.tier, a.out, budget, a.arms, a.tasks, seeds, device, variant)
        plan_out = sys.stdout if a.dry_run else sys.stderr
        sweep.print_plan(proto, runs, file=plan_out, detail=True if a.plan_detail else None)
        sweep.check_memory(runs, workers if a.backend == "local" else 1, device)
    except RunError as e:
        raise UsageError(str(e)) from None
    # A real start under --quiet (CI, nightly, scripts) does not spend the measurement's seconds.
    skip = a.no_estimate or (a.quiet and not a.dry_run) or os.environ.get("REPLICATE_NO_ESTIMATE", "") not in ("", "0")
    est = None if skip else estimate.estimate(runs, PAPERS[paper].build_trainer, workers, a.backend)
    for line in estimate.summary(runs, est, workers, a.backend, device, a.tier):
        print(line, file=plan_out, flush=True)
    if a.dry_run:
        return EXIT_OK
    tier_dir = out / paper / a.tier
    options = BackendOptions(partition=a.partition, account=a.account, array_parallelism=a.array_parallelism,
                             ray_address=a.ray_address, slurm_folder=str(out / paper / a.tier / ".slurm"))
    try:
        check_backend(a.backend, options)
        with locks.held(tier_dir):
            return _sweep(paper, argv, a, runs, tier_dir, workers, options)
    except (BackendUnavailable, locks.Locked) as e:
        raise UsageError(str(e)) from None


def _sweep(paper: str, argv: list[str], a, runs, tier_dir: Path, workers: int, options: BackendOptions) -> int:
    """Under the sweep's lock: refuse mismatches, run, report (every exit says how to resume)."""
    for r in runs:  # refuse protocol mismatches before any run starts
        try:
            prepare(r.spec)
        except RunError as e:
            raise UsageError(str(e)) from None
    rep.record_request(tier_dir, {r.spec.arm for r in runs}, {r.spec.task for r in runs},
                       {r.spec.seed for r in runs}, max(r.spec.budget for r in runs))
    with guard.resume_hint(paper, argv):
        statuses = sweep.run(runs, PAPERS[paper].build_trainer, a.backend, workers, quiet=a.quiet, options=options)
    code = EXIT_OK if all(s in ("ok", "skipped") for s in statuses.values()) else EXIT_FAILED
    report = guard.write_report(tier_dir)
    if report is None:
        return EXIT_FAILED
    print(rep.summary_line(report, f"report: {tier_dir / 'report.md'}", f"{paper}/{a.tier}"))
    if rep.failed(report):
        code = EXIT_FAILED
    return code
