"""One module per ``replicate bench NAME``; each exposes ``run(...) -> dict``.

A benchmark that needs the papers (their protocols, a paper's trainer) takes ``papers``: the CLI
passes ``replications.PAPERS``, so benchmarks never import the replications themselves.

Every ``run`` also takes ``quick`` (fewer rounds and repeats: figures in minutes, noisier) and
``progress``, a :class:`Progress` it hands each figure to as soon as it is measured: one line on
stderr per variant (or per round of one), and kept, so that a Ctrl-C still returns what was
measured (``run_benchmark`` raises :class:`Interrupted` carrying it).
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import sys
import time
from collections.abc import Mapping
from typing import Any, TextIO

BENCHMARKS = {
    "drqv2-update": "benchmarks.drqv2_update",
    "augment": "benchmarks.augment",
    "redq-update": "benchmarks.redq_update",
    "drq-update": "benchmarks.drq_update",
    "verdicts": "benchmarks.verdicts",
    "lidar_env": "benchmarks.lidar_env",
    "gpu": "benchmarks.gpu",
    "ci-levers": "benchmarks.ci_levers",
    "gates": "benchmarks.gates",
    "cli-latency": "benchmarks.cli_latency",
}


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}={_short(x)}" for k, x in v.items()) + "}"
    return json.dumps(v) if isinstance(v, (list, tuple)) else str(v)


class Progress:
    """What a benchmark has measured so far. ``progress(variant, figures)`` prints one line
    (``bench NAME [12 s] VARIANT: key=value ...``) and keeps the figures under ``variant``
    (merged when the variant reports again)."""

    def __init__(self, name: str, stream: TextIO | None = None) -> None:
        self.name, self.stream, self.start = name, stream, time.monotonic()
        self.measured: dict[str, dict[str, Any]] = {}

    def __call__(self, variant: str, figures: Mapping[str, Any]) -> None:
        self.measured.setdefault(variant, {}).update(figures)
        line = " ".join(f"{k}={_short(v)}" for k, v in figures.items())
        print(f"bench {self.name} [{time.monotonic() - self.start:.0f} s] {variant}: {line}",
              file=self.stream or sys.stderr, flush=True)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) during a benchmark: ``partial`` is what it had measured."""

    def __init__(self, partial: dict) -> None:
        super().__init__(f"bench {partial.get('benchmark')} interrupted after {partial.get('seconds')} s; "
                         f"{len(partial.get('measured', {}))} variant(s) measured so far are on stdout")
        self.partial = partial


def run_benchmark(name: str, device: str = "cpu", papers: Mapping[str, Any] | None = None, quick: bool = False,
                  progress: Progress | None = None) -> dict:
    fn = importlib.import_module(BENCHMARKS[name]).run
    params = inspect.signature(fn).parameters
    progress = progress if progress is not None else Progress(name)
    kwargs: dict[str, Any] = {}
    if "device" in params:
        kwargs["device"] = device
    if "papers" in params:
        kwargs["papers"] = papers if papers is not None else {}
    if "quick" in params:
        kwargs["quick"] = quick
    if "progress" in params:
        kwargs["progress"] = progress
    try:
        return fn(**kwargs)
    except KeyboardInterrupt:
        raise Interrupted({"benchmark": name, "interrupted": True, "quick": quick,
                           "seconds": round(time.monotonic() - progress.start, 1),
                           "measured": progress.measured}) from None
