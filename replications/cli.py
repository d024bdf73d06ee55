"""`replicate`: the command line of DESIGN.md. Bad input exits 2 with one line, no traceback."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints usage and a second line)
        raise UsageError(message)


def _paper_parser(paper: str) -> argparse.ArgumentParser:
    p = _Parser(prog=f"replicate {paper}", description=f"run the {paper} sweep")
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
    return p


def parse_seeds(items: list[str] | None) -> tuple[int, ...] | None:
    if not items:
        return None
    from protocols import parse_seeds as parse

    out: list[int] = []
    for it in items:
        try:
            out += parse(it)
        except ValueError as e:
            raise UsageError(f"bad --seeds {it!r}: {e}") from None
    if any(s < 0 for s in out):
        raise UsageError(f"seeds must be >= 0, got {items}")
    return tuple(out)


def resolve_device(device: str) -> str:
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise UsageError(f"--device {device}: CUDA is not available on this machine")
        return device
    if device != "cpu":
        raise UsageError(f"--device {device!r}: expected auto, cpu or cuda[:i]")
    return device


def cmd_paper(paper: str, argv: list[str]) -> int:
    from replications import sweep
    from replications.registry import PAPERS
    from replications.runner import RunError

    if paper not in PAPERS:
        raise UsageError(f"unknown paper or command {paper!r} (papers: {', '.join(sorted(PAPERS))}; "
                         "commands: list, report, doctor, bench, nightly)")
    a = _paper_parser(paper).parse_args(argv)
    try:
        budget = sweep.parse_budget(a.budget) if a.budget is not None else None
    except ValueError as e:
        raise UsageError(str(e)) from None
    seeds = parse_seeds(a.seeds)
    if a.workers is not None and a.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {a.workers}")
    device = resolve_device(a.device)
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
        proto, runs = sweep.plan(paper, a.tier, a.out, budget, a.arms, a.tasks, seeds, device)
        sweep.print_plan(proto, runs, file=sys.stdout if a.dry_run else sys.stderr)
        sweep.check_memory(runs, workers if a.backend == "local" else 1, device)
    except RunError as e:
        raise UsageError(str(e)) from None
    if a.dry_run:
        return EXIT_OK
    from replications.runner import prepare

    for r in runs:  # refuse protocol mismatches before any run starts
        try:
            prepare(r.spec)
        except RunError as e:
            raise UsageError(str(e)) from None
    from replications.backends import BackendOptions

    from reports import report as rep

    tier_dir = out / paper / a.tier
    rep.record_request(tier_dir, {r.spec.arm for r in runs}, {r.spec.task for r in runs},
                       {r.spec.seed for r in runs}, max(r.spec.budget for r in runs))
    options = BackendOptions(partition=a.partition, account=a.account, array_parallelism=a.array_parallelism,
                             ray_address=a.ray_address, slurm_folder=str(out / paper / a.tier / ".slurm"))
    statuses = sweep.run(runs, a.backend, workers, quiet=a.quiet, options=options)
    code = EXIT_OK if all(s in ("ok", "skipped") for s in statuses.values()) else EXIT_FAILED

    report = rep.write(tier_dir)
    s = report["summary"]
    print(f"{paper}/{a.tier}: {s['replicated']} replicated, {s['not_replicated']} not replicated, "
          f"{s['inconclusive']} inconclusive of {s['checks']} checks; report: {tier_dir / 'report.md'}")
    if rep.failed(report):
        code = EXIT_FAILED
    return code


def cmd_report(argv: list[str]) -> int:
    p = _Parser(prog="replicate report", description="write the report for the sweep(s) under DIR")
    p.add_argument("dir")
    p.add_argument("--against", help="compare with another sweep (regressions exit 1)")
    a = p.parse_args(argv)
    from reports import report as rep

    root = Path(a.dir)
    if not root.exists():
        raise UsageError(f"{root}: no such directory")
    dirs = rep.sweep_dirs(root)
    if not dirs:
        raise UsageError(f"{root}: no runs found (expected PAPER/TIER/ARM/TASK/seed_S/manifest.json below it)")
    code = EXIT_OK
    for d in dirs:
        report = rep.write(d)
        s = report["summary"]
        print(f"{report['paper']}/{report['tier']}: {s['replicated']} replicated, {s['not_replicated']} not "
              f"replicated, {s['inconclusive']} inconclusive of {s['checks']} checks; {d / 'report.md'}")
        if rep.failed(report):
            code = EXIT_FAILED
    if a.against:
        from reports import history

        code = max(code, history.compare_dirs(root, Path(a.against)))
    return code


def cmd_list(argv: list[str]) -> int:
    import protocols
    from replications.registry import PAPERS

    for paper in sorted(PAPERS):
        proto = protocols.load_paper(paper)
        print(f"{paper}: {proto.title}")
        print(f"  arms:  {', '.join(proto.arms)}")
        for t in proto.tiers.values():
            b = "preset" if t.budget is None else t.budget
            print(f"  tier {t.name}: {len(t.tasks)} task(s), {len(t.seeds)} seed(s), budget {b}: {t.description}")
        print(f"  tasks: {', '.join(proto.tasks)}")
    return EXIT_OK


def cmd_doctor(argv: list[str]) -> int:
    from replications import doctor

    return doctor.main(argv)


def cmd_bench(argv: list[str]) -> int:
    from benchmarks import BENCHMARKS, run_benchmark

    p = _Parser(prog="replicate bench", description="throughput benchmarks; JSON on stdout")
    p.add_argument("name", help=", ".join(sorted(BENCHMARKS)))
    p.add_argument("--device", default="cpu")
    a = p.parse_args(argv)
    if a.name not in BENCHMARKS:
        raise UsageError(f"unknown benchmark {a.name!r} (known: {', '.join(sorted(BENCHMARKS))})")
    print(json.dumps(run_benchmark(a.name, device=resolve_device(a.device)), indent=2))
    return EXIT_OK


COMMANDS = {"list": cmd_list, "report": cmd_report, "doctor": cmd_doctor, "bench": cmd_bench}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    from replications.host import keep_freed_memory
    from replications.runner import Interrupted

    keep_freed_memory()
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.split("\n")[0].strip("`"))
        print("usage: replicate list | PAPER [options] | report DIR [--against DIR] | doctor | bench NAME | nightly")
        return EXIT_OK if argv else EXIT_USAGE
    try:
        cmd, rest = argv[0], argv[1:]
        if cmd in COMMANDS:
            return COMMANDS[cmd](rest)
        if cmd == "nightly":
            from reports import history

            return history.nightly_main(rest)
        return cmd_paper(cmd, rest)
    except UsageError as e:
        print(f"replicate: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except Interrupted as e:
        print(f"replicate: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("replicate: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # protocol errors and the like: one line, never a traceback
        from protocols import ProtocolError

        if isinstance(e, ProtocolError):
            print(f"replicate: error: invalid protocol: {e}", file=sys.stderr)
            return EXIT_USAGE
        from envs.gl import GLMissing

        if isinstance(e, GLMissing):
            print(f"replicate: error: {e}", file=sys.stderr)
            return EXIT_USAGE
        raise


if __name__ == "__main__":
    sys.exit(main())
