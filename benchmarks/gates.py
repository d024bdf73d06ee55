"""`replicate bench gates`: the per-commit gates' power and false pass, stream by stream.

A per-commit gate (a full ci tier's required at-least check, or a smoke-mode paper's synthetic
pixel gate) must pass a correct implementation at least 99% of the time and an untrained one at
most 1%, on every numerical stream it was measured on and on their pool (a gate with 88%
power fails a correct commit about one run in eight). Each gate's protocol lists its measured
seeds per stream (``[[checks.calibration]]``, ``[[synthetic_gate.calibration]]``); this prints,
for each, its power and false pass at the seeds CI runs (exact: noncentral t on a normal with the
stream's mean and sd, reports.calibration), and the fewest seeds that reach the goal.
tests/protocols/test_gate_power.py fails when a gate falls short; ``python -m
replicate.gate_seeds`` reads a measurement's per-seed values for a protocol's calibration table.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from protocols.settings import RunSettings
from reports import calibration as K
from reports import report as rep


def per_commit_gates(papers: Mapping[str, Any]) -> list[tuple[str, Any, int]]:
    """(paper, check, seeds CI runs it at) for every gate `.ci/tiers` runs on each commit."""
    out = []
    for name, paper in papers.items():
        proto = paper.protocol()
        if paper.ci_smoke_budget is None:
            n = len(proto.tiers["ci"].seeds)
            out += [(name, c, n) for c in proto.checks if c.required and "ci" in c.tiers and c.kind == "at_least"]
        elif proto.synthetic_gate is not None:
            out.append((name, proto.synthetic_gate.check(name), len(proto.synthetic_gate.seeds)))
    return out


def run(papers: Mapping[str, Any], quick: bool = False, progress=None) -> dict:
    """Exact figures, computed in seconds: ``quick`` changes nothing."""
    rows = []
    for name, check, n in per_commit_gates(papers):
        for r in K.gate_streams(check, n):
            rows.append({"paper": name, "check": check.id, "seeds": n, "threshold": check.threshold, **r})
        rows.append({"paper": name, "check": check.id, "seeds_for_goal": K.gate_seeds_needed(check)})
        if progress is not None:
            progress(f"{name} {check.id}", {"seeds": n, "seeds_for_goal": rows[-1]["seeds_for_goal"]})
    return {"goal": {"power": K.GATE_POWER_GOAL, "false_pass": K.GATE_FALSE_PASS_GOAL}, "rows": rows}


def seed_values(check, tier_dir: Path) -> dict[int, float | None]:
    """Each run's value of ``check``'s metric under ``tier_dir`` (None: it never got there)."""
    start, frames = rep._metric_span(check)
    col = rep._metric_column(check)
    out = {}
    for r in rep.collect(tier_dir):
        if r.arm == check.arm and r.task == check.task:
            every = RunSettings.of(r.manifest["settings"]).eval_every_frames
            out[r.seed] = rep._value_at(r, frames, every, col, start)
    return dict(sorted(out.items()))

