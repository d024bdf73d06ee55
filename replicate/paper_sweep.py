"""`replicate PAPER`: plan a paper's sweep, refuse bad input before any run starts, run it on a
backend and write its report."""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import ExitStack
from pathlib import Path

from replicate import standalone
from replicate.usage import (EXIT_FAILED, EXIT_OK, Parser, UsageError, check_out, check_workers, no_duplicates,
                             parse_seeds, resolve_device)
from replications import NAMES

# Light imports only above: ``replicate PAPER --help`` and bad arguments answer before torch is
# imported; cmd_paper imports the harness once the arguments parse.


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
    p.add_argument("--live", action="store_true",  # --live
                   help="stream each run's evaluations and training rows to RUN_DIR/live.rrd (and a listening rerun viewer)")
    p.add_argument("--tensorboard", action="store_true",
                   help="also write each run's eval.csv and train.csv rows as TensorBoard scalars (RUN_DIR/tb/)")
    p.add_argument("--video", action="store_true",
                   help="record one evaluation episode of every evaluation as MP4 (RUN_DIR/video/eval_FRAMES.mp4), "
                        "shown in report.html and report.rrd")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="sets",
                   help="change one setting (env., agent. or run.; a TOML value), repeatable: runs a derived arm "
                        "named by the change (drqv2+lr=3e-4) beside its base arm")
    p.add_argument("--arm-file", help="a TOML file of [env]/[agent]/[run] changes: a derived arm named BASE+STEM")
    p.add_argument("--show-settings", action="store_true",
                   help="list every key --set can change (for --tier, --arms, --tasks) with its value and doc, and exit")
    p.add_argument("--plan-detail", action="store_true", help="list every run in the plan (default: a table "
                                                              "by arm and task when there are many)")
    p.add_argument("--yes", action="store_true", help="start without asking when the estimate exceeds 7 days")
    p.add_argument("--no-estimate", action="store_true", help="skip the short measurement behind the wall-time "
                                                              "estimate")
    return p


def cmd_paper(paper: str, argv: list[str]) -> int:
    if paper not in NAMES:
        raise UsageError(f"unknown paper or command {paper!r} (papers: {', '.join(sorted(NAMES))}; "
                         "commands: list, report, doctor, bench, nightly, replay)")
    a = _paper_parser(paper).parse_args(argv)
    if a.show_settings:
        return _show_settings(paper, a)
    from harness import sweep

    try:
        budget = sweep.parse_budget(a.budget) if a.budget is not None else None
    except ValueError as e:
        raise UsageError(str(e)) from None
    seeds = parse_seeds(a.seeds)
    no_duplicates("--arms", a.arms)
    no_duplicates("--tasks", a.tasks)
    check_out(a.out)
    check_workers(a.workers)
    out = Path(a.out)
    tier_dir = out / paper / a.tier
    new_dirs = [d for d in (out, out / paper, tier_dir) if not d.exists()]
    try:
        return _locked(paper, argv, a, budget, seeds, out, tier_dir)
    except UsageError:  # refused: leave no empty directory behind that the lock made
        for d in reversed(new_dirs):
            try:
                d.rmdir()
            except OSError:
                pass
        raise


def _show_settings(paper: str, a) -> int:
    """``--show-settings``: the settable keys of the tier's runs, nothing planned or written."""
    from harness import settable, sweep
    from harness.runner import RunError
    from replications import PAPERS

    no_duplicates("--arms", a.arms)
    no_duplicates("--tasks", a.tasks)
    proto = PAPERS[paper].protocol()
    try:
        sweep.check_names(proto, a.tier, a.arms, a.tasks)
    except RunError as e:
        raise UsageError(str(e)) from None
    for line in settable.describe(PAPERS[paper], proto, a.tier, a.arms, a.tasks):
        print(line)
    return EXIT_OK


def _locked(paper: str, argv: list[str], a, budget, seeds, out: Path, tier_dir: Path) -> int:
    from harness import locks

    with ExitStack() as stack:
        if not a.dry_run:
            try:
                out.mkdir(parents=True, exist_ok=True)
                (out / ".write-test").write_text("")
                (out / ".write-test").unlink()
            except OSError as e:
                raise UsageError(f"output directory {out} is not writable ({e.strerror})") from None
            try:  # a second sweep on this --out is refused now, before the plan and its estimate
                stack.enter_context(locks.held(tier_dir))
            except locks.Locked as e:
                raise UsageError(str(e)) from None
        return _plan_and_run(paper, argv, a, budget, seeds, out, tier_dir)


def _plan_and_run(paper: str, argv: list[str], a, budget, seeds, out: Path, tier_dir: Path) -> int:
    """Plan, print the plan and its estimate, then (not --dry-run, under the sweep's lock) run it."""
    from harness import estimate, kernels, sweep
    from harness.backends import BackendOptions, BackendUnavailable, check_backend
    from harness.locks import LockLost
    from harness.live import ENV as LIVE_ENV  # --live
    from harness.runner import RunError
    from protocols import variants
    from replications import PAPERS

    device = resolve_device(a.device)
    if a.live:  # --live: the env var reaches the runner in every worker process
        os.environ[LIVE_ENV] = os.environ.get(LIVE_ENV) or "1"
    if a.tensorboard:  # --tensorboard: the same way
        from harness.tensorboard import ENV as TB_ENV

        os.environ[TB_ENV] = "1"
    workers = a.workers or sweep.default_workers()
    try:
        variant = variants.from_cli(PAPERS[paper].protocol(), a.sets, a.arm_file)
    except variants.VariantError as e:
        raise UsageError(str(e)) from None
    try:
        kernels.forced()  # a bad REPLICATE_KERNELS is refused before any run starts
    except ValueError as e:
        raise UsageError(str(e)) from None
    try:
        proto, runs = sweep.plan(PAPERS[paper], a.tier, a.out, budget, a.arms, a.tasks, seeds, device, variant)
        plan_out = sys.stdout if a.dry_run else sys.stderr
        if a.video:  # --video: refused before anything is printed or run where no frame can be drawn
            _check_video(runs)
        sweep.print_plan(proto, runs, file=plan_out, detail=True if a.plan_detail else None)
        _print_suite_power(proto, a.tier, runs, plan_out, a.quiet and not a.dry_run)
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
    if estimate.confirm_needed(est) and not a.yes and sys.stdin.isatty():
        answer = input(f"this sweep would take about {estimate.duration(est['sweep_s'])} on this machine; start it? "
                       "[y/N] ")
        if answer.strip().lower() not in ("y", "yes"):
            print("replicate: not started (--yes starts without asking)", file=sys.stderr)
            return EXIT_OK
    options = BackendOptions(partition=a.partition, account=a.account, array_parallelism=a.array_parallelism,
                             ray_address=a.ray_address, slurm_folder=str(out / paper / a.tier / ".slurm"),
                             supervise=standalone.supervising())
    if a.video:  # after the estimate (its scratch runs record nothing); the env var reaches every worker process
        from harness.video import ENV as VIDEO_ENV

        os.environ[VIDEO_ENV] = "1"
    try:  # a backend that is not there, unreachable or refusing the submission is bad input: exit 2
        check_backend(a.backend, options)
        return _sweep(paper, argv, a, runs, tier_dir, workers, options)
    except (BackendUnavailable, LockLost) as e:  # LockLost: another host took this sweep's directory over
        raise UsageError(str(e)) from None


def _check_video(runs) -> None:
    """``--video``: one line (exit 2) for a run that cannot be recorded or a missing encoder."""
    from harness import video

    why = next((w for w in (video.refusal(r.spec) for r in runs) if w), None) or video.missing_encoder()
    if why:
        raise UsageError(f"--video: {why}")


def _print_suite_power(proto, tier: str, runs, file, skip: bool) -> None:
    """The suite verdicts the plan's report will read, and their power at the planned seeds."""
    if skip:
        return
    from reports import report as rep

    plan: dict[tuple[str, str], tuple[int, int]] = {}
    for r in runs:
        n, b = plan.get((r.spec.arm, r.spec.task), (0, r.spec.budget))
        plan[(r.spec.arm, r.spec.task)] = (n + 1, min(b, r.spec.budget))
    for line in rep.planned_suite_lines(rep.planned_suites(proto, tier, plan)):
        print(line, file=file, flush=True)


def _sweep(paper: str, argv: list[str], a, runs, tier_dir: Path, workers: int, options) -> int:
    """Under the sweep's lock: refuse mismatches, run, report (every exit says how to resume)."""
    from harness import sweep
    from harness.runner import RunError, prepare
    from replicate import guard
    from replications import PAPERS
    from reports import report as rep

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
