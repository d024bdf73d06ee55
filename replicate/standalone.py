"""Whether this process is the ``replicate`` command itself (the console script or ``python -m
replicate``), set by ``replicate.entry``; a caller of ``cli.main`` from Python (a test) is not."""

from __future__ import annotations

import os

active = False


def supervising() -> bool:
    """Whether ``replicate PAPER`` runs each local run (``--workers 1``) in a child process that
    it supervises (``harness.backends.local.run_supervised``), so that a run dying natively is on
    the record: true under the command itself unless ``REPLICATE_SUPERVISE=0`` (a debugger wants
    the run in this process); false where ``cli.main`` is called from Python."""
    return active and os.environ.get("REPLICATE_SUPERVISE", "1") != "0"
