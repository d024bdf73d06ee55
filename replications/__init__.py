"""The replications: one module per paper (its trainer builder and plan figures) beside its README.

``PAPERS`` is the one list of papers: the CLI's commands, the tests' parametrizations and
``.ci/tiers``' plan (``python -m replications``) all read it. A paper module defines a
:class:`harness.paper.Paper` named ``PAPER``; adding a paper is that module, its protocol file
(protocols/NAME.toml) and its README (replications/NAME.md), plus one line here.
"""

from __future__ import annotations

from harness.paper import Paper
from harness.runner import RunSpec
from harness.trainer import Trainer
from replications import droq, drq, drqv2, lidar, rad, redq

PAPERS: dict[str, Paper] = {p.name: p for p in (drqv2.PAPER, redq.PAPER, droq.PAPER, lidar.PAPER,
                                                  drq.PAPER, rad.PAPER)}
"""Every paper, in the order per-commit CI runs them (the fast full tiers between the smoke runs)."""


def build_trainer(spec: RunSpec) -> Trainer:
    """The trainer of one run, by its paper (what ``harness.sweep.execute_one`` is given)."""
    return PAPERS[spec.paper].build_trainer(spec)


def ci_plan() -> str:
    """``.ci/tiers``' default plan: one ``NAME:full`` or ``NAME:smoke:BUDGET`` item per paper."""
    return " ".join(p.ci_plan for p in PAPERS.values())
