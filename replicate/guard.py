"""What a sweep says when it stops early: the command that resumes it, and a report write that
fails with one line (a full or read-only disk) instead of a traceback or a half-written file."""

from __future__ import annotations

import shlex
import sys
from contextlib import contextmanager
from pathlib import Path

from harness import records


def resume_command(paper: str, argv: list[str]) -> str:
    """The command that resumes this sweep: the same one (runs are idempotent)."""
    return shlex.join(["replicate", paper, *[a for a in argv if a != "--resume"]])


@contextmanager
def resume_hint(paper: str, argv: list[str]):
    """On SIGINT/SIGTERM (KeyboardInterrupt), add the resume command to the exit line."""
    from harness.runner import Interrupted

    try:
        yield
    except KeyboardInterrupt as e:
        msg = str(e) or "interrupted"
        raise Interrupted(f"{msg}; resume with: {resume_command(paper, argv)}") from None


def write_report(tier_dir: Path) -> dict | None:
    """The sweep's report; None (after one line on stderr) when it cannot be written."""
    from reports import report as rep

    try:
        return rep.write(tier_dir)
    except OSError as e:
        print(f"replicate: error: report not written: {records.fault_line(e)}", file=sys.stderr)
        return None
