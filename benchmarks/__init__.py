"""One module per ``replicate bench NAME``; each exposes ``run(device=...) -> dict``.

A benchmark that needs the papers (their protocols, a paper's trainer) takes ``papers``: the CLI
passes ``replications.PAPERS``, so benchmarks never import the replications themselves.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from typing import Any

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


def run_benchmark(name: str, device: str = "cpu", papers: Mapping[str, Any] | None = None) -> dict:
    fn = importlib.import_module(BENCHMARKS[name]).run
    params = inspect.signature(fn).parameters
    kwargs: dict[str, Any] = {}
    if "device" in params:
        kwargs["device"] = device
    if "papers" in params:
        kwargs["papers"] = papers if papers is not None else {}
    return fn(**kwargs)
