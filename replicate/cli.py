"""`replicate`: the command line of DESIGN.md. Bad input exits 2 with one line, no traceback."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import protocols
from harness.malloc import keep_freed_memory
from replicate.usage import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, HelpShown, Parser, UsageError,
                             resolve_device)
from replications import NAMES

# Only light modules above: ``replicate --help``, ``--version``, ``list`` and every ``COMMAND --help``
# answer before torch, mujoco, scipy or rerun is imported (tests/replicate/test_fast_cli.py). Each
# command imports what it runs, after its arguments are parsed.


def cmd_report(argv: list[str]) -> int:
    p = Parser(prog="replicate report",
               description="Write report.md, report.json and report.rrd for every sweep (PAPER/TIER) under DIR:\n"
                           "the protocol's checks with their verdicts, derived arms (--set) against their base arm,\n"
                           "and a warning when the runs were made under different package versions. Exit 1 when a\n"
                           "required check reads not replicated, a run failed or (--against) a row regressed.",
               examples=["replicate report runs", "replicate report runs/drqv2/ci",
                         "replicate report nightly/2026-12-16 --against nightly/2026-12-15"])
    p.add_argument("dir", help="a sweep root, or a PAPER or PAPER/TIER directory below it")
    p.add_argument("--against", help="compare with another sweep (regressions exit 1)")
    a = p.parse_args(argv)
    from harness import locks
    from replicate import guard
    from reports import history
    from reports import report as rep
    from reports import versions

    root = Path(a.dir)
    if not root.exists():
        raise UsageError(f"{root}: no such directory")
    dirs = rep.sweep_dirs(root)
    if not dirs:
        raise UsageError(f"{root}: no runs found (expected PAPER/TIER/ARM/TASK/seed_S/manifest.json below it)")
    if a.against and history.against_problem(root, Path(a.against)):
        raise UsageError(history.against_problem(root, Path(a.against)))
    code = EXIT_OK
    for d in dirs:
        try:
            with locks.held(d):  # one report writer per sweep, never beside a running sweep
                report = guard.write_report(d)
        except locks.Locked as e:
            raise UsageError(str(e)) from None
        if report is None:
            return EXIT_FAILED
        mix = versions.warning(report.get("version_mix", {}))
        if mix:
            print(f"replicate: warning: {d}: {mix}", file=sys.stderr)
        print(rep.summary_line(report, str(d / "report.md")))
        if rep.failed(report):
            code = EXIT_FAILED
    if a.against:
        code = max(code, history.compare_dirs(root, Path(a.against)))
    return code


def cmd_list(argv: list[str]) -> int:
    Parser(prog="replicate list", description="List every paper with its arms, tiers (tasks, seeds, budget) and tasks.",
           examples=["replicate list"]).parse_args(argv)
    for paper in sorted(NAMES):
        proto = protocols.load_paper(paper)  # the protocol file alone: no paper module, no torch
        print(f"{paper}: {proto.title}")
        print(f"  arms:  {', '.join(proto.arms)}")
        for t in proto.tiers.values():
            b = "preset" if t.budget is None else t.budget
            print(f"  tier {t.name}: {len(t.tasks)} task(s), {len(t.seeds)} seed(s), budget {b}: {t.description}")
        print(f"  tasks: {', '.join(proto.tasks)}")
    return EXIT_OK


def cmd_bench(argv: list[str]) -> int:
    from benchmarks import BENCHMARKS, Interrupted as BenchInterrupted, run_benchmark

    p = Parser(prog="replicate bench",
               description="Run one throughput benchmark. Each variant's figures print on stderr as they are\n"
                           "measured; all of them go to stdout as JSON at the end, or on Ctrl-C what was measured so\n"
                           "far (exit 130).",
               examples=["replicate bench drqv2-update", "replicate bench redq-update --quick",
                         "replicate bench drqv2-update --device cuda", "replicate bench cli-latency"])
    p.add_argument("name", help=", ".join(sorted(BENCHMARKS)))
    p.add_argument("--device", default="cpu")
    p.add_argument("--quick", action="store_true", help="fewer rounds and repeats: figures in minutes, noisier")
    a = p.parse_args(argv)
    if a.name not in BENCHMARKS:
        raise UsageError(f"unknown benchmark {a.name!r} (known: {', '.join(sorted(BENCHMARKS))})")
    device = resolve_device(a.device)
    from replications import PAPERS

    try:
        result = run_benchmark(a.name, device=device, papers=PAPERS, quick=a.quick)
    except BenchInterrupted as e:
        print(json.dumps(e.partial, indent=2, default=str), flush=True)
        print(f"replicate: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(json.dumps(result, indent=2, default=str))
    return EXIT_OK


def cmd_doctor(argv: list[str]) -> int:
    from replicate import doctor

    return doctor.main(argv)


def cmd_replay(argv: list[str]) -> int:
    from replicate import replay

    return replay.main(argv)


def cmd_nightly(argv: list[str]) -> int:
    from replicate import nightly

    return nightly.main(argv)


COMMANDS = {"list": cmd_list, "report": cmd_report, "doctor": cmd_doctor, "bench": cmd_bench,
            "nightly": cmd_nightly, "replay": cmd_replay}


HELP = """replicate: run a paper's replication protocol and report, check by check, whether its
numbers were reproduced (docs/DESIGN.md is the contract).

usage: replicate COMMAND [options]      (replicate COMMAND --help for each command's options)

commands:
  PAPER        run a paper's sweep: {papers}
  list         papers, arms, tiers, tasks
  report DIR   the report for the sweep(s) under DIR (exit 1: a required check failed, a regression)
  nightly      every paper's ci and nightly tiers, history, comparison with the last good night
  doctor       GL backend runs will use, render rate and its health, torch device, versions
  bench NAME   throughput benchmarks; JSON on stdout
  replay RUN_DIR  play a run's checkpointed policy again: its returns, and an MP4 with --out

examples:
  replicate drqv2 --tier ci --dry-run               the plan and its estimated wall time
  replicate drqv2 --tier ci --workers 2             run the ci tier, then write its report
  replicate drqv2 --tier ci --set agent.lr=3e-4     a derived arm, drqv2+lr=3e-4, beside drqv2
  replicate report runs                             rebuild every report under runs/
  replicate doctor                                  what a run on this machine will use
  replicate replay RUN_DIR --out agent.mp4          the checkpoint's policy, on video

exit status: 0 done; 1 a run failed or a required check did not hold; 2 bad input (one line on
stderr); 130 interrupted after the checkpoint was written."""


def version() -> str:
    from harness import provenance  # package metadata and git: no package is imported

    v = provenance.versions()
    return f"replicate-rl {v['replicate-rl']} (commit {provenance.git_commit()}; python {v['python']}, torch {v['torch']})"


def _is_interrupted(e: BaseException) -> bool:
    """A run's ``harness.runner.Interrupted`` (only a command that imported the runner raises one)."""
    runner = sys.modules.get("harness.runner")
    return runner is not None and isinstance(e, runner.Interrupted)


def _one_line_errors() -> tuple[type[BaseException], ...]:
    """Errors printed as one line: an invalid protocol, and no GL backend (``envs.gl``, looked up
    only when an error is handled: a command that never imported it cannot raise it)."""
    gl = sys.modules.get("envs.gl")
    return (protocols.ProtocolError,) + ((gl.GLMissing,) if gl is not None else ())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    keep_freed_memory()
    if not argv or argv[0] in ("-h", "--help"):
        print(HELP.format(papers=", ".join(sorted(NAMES))), file=sys.stdout if argv else sys.stderr)
        return EXIT_OK if argv else EXIT_USAGE
    if argv[0] in ("-V", "--version"):
        print(version())
        return EXIT_OK
    try:
        cmd, rest = argv[0], argv[1:]
        if cmd in COMMANDS:
            return COMMANDS[cmd](rest)
        from replicate import paper_sweep

        return paper_sweep.cmd_paper(cmd, rest)
    except HelpShown as e:
        return e.status
    except UsageError as e:
        print(f"replicate: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as e:  # a run's Interrupted names its checkpoint and the resume command
        print(f"replicate: {e if _is_interrupted(e) else 'interrupted'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _one_line_errors() as e:  # one line, never a traceback
        what = "invalid protocol: " if isinstance(e, protocols.ProtocolError) else ""
        print(f"replicate: error: {what}{e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
