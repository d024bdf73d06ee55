"""One module per ``replicate bench NAME``; each exposes ``run(device=...) -> dict``."""

from __future__ import annotations

import importlib
import inspect

BENCHMARKS = {
    "drqv2-update": "benchmarks.drqv2_update",
    "augment": "benchmarks.augment",
    "redq-update": "benchmarks.redq_update",
    "drq-update": "benchmarks.drq_update",
    "verdicts": "benchmarks.verdicts",
    "gpu": "benchmarks.gpu",
}


def run_benchmark(name: str, device: str = "cpu") -> dict:
    fn = importlib.import_module(BENCHMARKS[name]).run
    if "device" in inspect.signature(fn).parameters:
        return fn(device=device)
    return fn()
