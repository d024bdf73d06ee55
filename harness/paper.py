"""What a replication is to the harness: a ``Paper`` names its protocol, how to build one run's
trainer and what a run will cost. ``replications.PAPERS`` is the one list of them; the CLI, the
tests and ``.ci/tiers`` read it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import protocols
from harness.runner import RunSpec
from harness.trainer import Trainer


@dataclass(frozen=True)
class Paper:
    """One replication module, as the harness and the CLI see it."""

    name: str
    """The CLI's ``replicate NAME`` and the protocol's file stem (protocols/NAME.toml)."""
    build_trainer: Callable[[RunSpec], Trainer]
    """One run's trainer from its resolved spec (module-level, so the backends can pickle it)."""
    plan_figures: Callable[[RunSpec], dict[str, Any]]
    """What ``--dry-run`` shows: at least ``updates`` and ``replay_bytes``; ValueError refuses the run.
    The same for every seed (a sweep asks once per arm and task: some papers build an env to answer)."""
    learning_disabled: dict[str, dict[str, Any]] = field(default_factory=dict)
    """The settings delta of the lr=0 control (``replicate.lr0_control``)."""
    ci_smoke_budget: int | None = None
    """Per-commit CI (``.ci/tiers``): None runs the full ci tier with its gates; a budget runs a
    smoke run of that many env steps while the nightly job runs the full ci tier."""
    settings_configs: Callable[[RunSpec], dict[str, Any]] | None = None
    """The typed config (a dataclass, or (dataclass, fields the harness fills itself)) that reads
    each of a run's ``env`` and ``agent`` tables: its fields are the keys ``--set`` may change,
    their defaults the values a protocol leaves unset and their docstrings what
    ``--show-settings`` prints (``harness.settable``). None, or a section left out: only the keys
    the protocol sets are known."""

    def protocol(self) -> protocols.Protocol:
        return protocols.load_paper(self.name)

    @property
    def ci_plan(self) -> str:
        """This paper's item of ``.ci/tiers``' plan: ``NAME:full`` or ``NAME:smoke:BUDGET``."""
        return f"{self.name}:full" if self.ci_smoke_budget is None else f"{self.name}:smoke:{self.ci_smoke_budget}"
