"""`replicate`: the command line of DESIGN.md. Bad input exits 2 with one line, no traceback."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import protocols
from benchmarks import BENCHMARKS, run_benchmark
from envs.gl import GLMissing
from harness.malloc import keep_freed_memory
from harness.runner import Interrupted
from harness import locks
from replicate import doctor, guard, nightly, paper_sweep
from replicate.usage import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, Parser, UsageError, resolve_device
from replications import PAPERS
from reports import history
from reports import report as rep


def cmd_report(argv: list[str]) -> int:
    p = Parser(prog="replicate report", description="write the report for the sweep(s) under DIR")
    p.add_argument("dir")
    p.add_argument("--against", help="compare with another sweep (regressions exit 1)")
    a = p.parse_args(argv)
    root = Path(a.dir)
    if not root.exists():
        raise UsageError(f"{root}: no such directory")
    dirs = rep.sweep_dirs(root)
    if not dirs:
        raise UsageError(f"{root}: no runs found (expected PAPER/TIER/ARM/TASK/seed_S/manifest.json below it)")
    code = EXIT_OK
    for d in dirs:
        try:
            with locks.held(d):  # one report writer per sweep, never beside a running sweep
                report = guard.write_report(d)
        except locks.Locked as e:
            raise UsageError(str(e)) from None
        if report is None:
            return EXIT_FAILED
        s = report["summary"]
        print(f"{report['paper']}/{report['tier']}: {s['replicated']} replicated, {s['not_replicated']} not "
              f"replicated, {s['inconclusive']} inconclusive of {s['checks']} checks; {d / 'report.md'}")
        if rep.failed(report):
            code = EXIT_FAILED
    if a.against:
        code = max(code, history.compare_dirs(root, Path(a.against)))
    return code


def cmd_list(argv: list[str]) -> int:
    for paper in sorted(PAPERS):
        proto = PAPERS[paper].protocol()
        print(f"{paper}: {proto.title}")
        print(f"  arms:  {', '.join(proto.arms)}")
        for t in proto.tiers.values():
            b = "preset" if t.budget is None else t.budget
            print(f"  tier {t.name}: {len(t.tasks)} task(s), {len(t.seeds)} seed(s), budget {b}: {t.description}")
        print(f"  tasks: {', '.join(proto.tasks)}")
    return EXIT_OK


def cmd_bench(argv: list[str]) -> int:
    p = Parser(prog="replicate bench", description="throughput benchmarks; JSON on stdout")
    p.add_argument("name", help=", ".join(sorted(BENCHMARKS)))
    p.add_argument("--device", default="cpu")
    a = p.parse_args(argv)
    if a.name not in BENCHMARKS:
        raise UsageError(f"unknown benchmark {a.name!r} (known: {', '.join(sorted(BENCHMARKS))})")
    print(json.dumps(run_benchmark(a.name, device=resolve_device(a.device), papers=PAPERS), indent=2))
    return EXIT_OK


COMMANDS = {"list": cmd_list, "report": cmd_report, "doctor": doctor.main, "bench": cmd_bench,
            "nightly": nightly.main}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    keep_freed_memory()
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.split("\n")[0].strip("`"))
        print("usage: replicate list | PAPER [options] | report DIR [--against DIR] | doctor | bench NAME | nightly")
        return EXIT_OK if argv else EXIT_USAGE
    try:
        cmd, rest = argv[0], argv[1:]
        if cmd in COMMANDS:
            return COMMANDS[cmd](rest)
        return paper_sweep.cmd_paper(cmd, rest)
    except UsageError as e:
        print(f"replicate: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except Interrupted as e:
        print(f"replicate: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("replicate: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (protocols.ProtocolError, GLMissing) as e:  # one line, never a traceback
        what = "invalid protocol: " if isinstance(e, protocols.ProtocolError) else ""
        print(f"replicate: error: {what}{e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
