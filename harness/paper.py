"""What a replication is to the harness: a ``Paper`` declares the parts a paper differs in (which
trainer, how to make its env, its agent's config and its agent, its replay, its lr=0 delta and its
CI budget), and :class:`Parts` assembles one run from them, doing once what every paper shares:
the run settings parsed once, the env probed once, the replay's device, the UTD schedule. The
trainer class then builds itself from the parts (``Trainer.assemble``) and says what a run will
cost (``Trainer.plan``). ``replications.PAPERS`` is the one list of papers; the CLI, the tests
and ``.ci/tiers`` read it."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import envs
import protocols
from envs import EnvDims
from harness.utd import validate_schedule
from harness.runner import RunSpec
from harness.trainer import Trainer
from protocols.settings import RunSettings


@dataclass(frozen=True)
class Paper:
    """One replication module, as the harness and the CLI see it: data and module-level
    functions only (the backends pickle it with a run's job)."""

    name: str
    """The CLI's ``replicate NAME`` and the protocol's file stem (protocols/NAME.toml)."""
    trainer: type[Trainer] | Callable[[RunSpec], type[Trainer]]
    """The trainer class of a run (it builds itself from :class:`Parts`), or a function of the
    run's spec choosing one (DroQ: MuJoCo tasks off-policy, driving tasks parallel collectors)."""
    agent_config: Callable[[RunSpec, RunSettings], Any]
    """``(spec, run) -> config``: the frozen config the run's ``agent`` table becomes (the lidar
    trainer's whole config); ValueError refuses the run at plan time."""
    make_env: Callable[[RunSpec], Callable[[int], Any]] | None = None
    """``spec -> make_env(seed)``, picklable (module-level, or a partial of one); None where the
    trainer makes its own envs."""
    make_agent: Callable[[Any, EnvDims, RunSpec], Any] | None = None
    """``(config, dims, spec) -> agent`` (``agents.types.Agent``), from the probed env's sizes."""
    replay: Callable[[RunSpec, RunSettings, EnvDims], Any] | None = None
    """``(spec, run, dims) -> ReplayConfig``: its capacity for the budget (``run.replay_capacity``)."""
    network_bytes: Callable[[Any, EnvDims], int] | None = None
    """``(config, dims) -> bytes`` of the networks while training, for the plan's memory check."""
    plan_dims: Callable[[RunSpec], EnvDims] | None = None
    """The sizes the plan assumes without making an env (None: the plan probes the env once per
    task and env table)."""
    refuse: Callable[[RunSpec], None] | None = None
    """A plan-time check beyond the configs' (a server the env needs): ValueError refuses the run."""
    report_cost: bool = False
    """Whether done.json carries the run's cost figures (time by part, parameters, peak memory)."""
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

    def trainer_class(self, spec: RunSpec) -> type[Trainer]:
        return self.trainer if isinstance(self.trainer, type) else self.trainer(spec)

    def build_trainer(self, spec: RunSpec) -> Trainer:
        """One run's trainer from its resolved spec."""
        return self.trainer_class(spec).assemble(Parts(self, spec))

    def plan_figures(self, spec: RunSpec) -> dict[str, Any]:
        """What ``--dry-run`` shows: at least ``updates`` and ``replay_bytes``; ValueError refuses
        the run. The same for every seed (a sweep asks once per arm and task)."""
        if self.refuse is not None:
            self.refuse(spec)
        return self.trainer_class(spec).plan(Parts(self, spec))

    @property
    def ci_plan(self) -> str:
        """This paper's item of ``.ci/tiers``' plan: ``NAME:full`` or ``NAME:smoke:BUDGET``."""
        return f"{self.name}:full" if self.ci_smoke_budget is None else f"{self.name}:smoke:{self.ci_smoke_budget}"


_PLAN_DIMS: dict[tuple[str, str, str], EnvDims] = {}
"""The plan's env probes, by (paper, task, env table): a sweep plans many arms on one env."""


class Parts:
    """One run's parts, each made once, on first use, from its paper and resolved spec: what
    every paper shares is here, what a paper differs in comes from its :class:`Paper`."""

    def __init__(self, paper: Paper, spec: RunSpec) -> None:
        self.paper, self.spec = paper, spec

    @cached_property
    def run(self) -> RunSettings:
        """The ``run`` table, parsed once for the run's builders and trainer."""
        return RunSettings.of(self.spec.settings)

    @cached_property
    def agent_config(self) -> Any:
        return self.paper.agent_config(self.spec, self.run)

    @cached_property
    def make_env(self) -> Callable[[int], Any]:
        if self.paper.make_env is None:
            raise TypeError(f"paper {self.paper.name!r} declares no make_env")
        return self.paper.make_env(self.spec)

    @cached_property
    def dims(self) -> EnvDims:
        """The env's sizes, from one env built and closed (``envs.probe``)."""
        return envs.probe(self.make_env)

    @cached_property
    def plan_dims(self) -> EnvDims:
        """The sizes the plan sizes the replay and networks with: the paper's ``plan_dims``, else
        the env probed once per task and env table."""
        if self.paper.plan_dims is not None:
            return self.paper.plan_dims(self.spec)
        key = (self.paper.name, self.spec.task, json.dumps(self.spec.settings["env"], sort_keys=True, default=str))
        if key not in _PLAN_DIMS:
            _PLAN_DIMS[key] = self.dims
        return _PLAN_DIMS[key]

    def agent(self) -> Any:
        return self.paper.make_agent(self.agent_config, self.dims, self.spec)

    def replay(self, dims: EnvDims) -> Any:
        return self.paper.replay(self.spec, self.run, dims)

    def network_bytes(self, dims: EnvDims) -> int | None:
        return None if self.paper.network_bytes is None else self.paper.network_bytes(self.agent_config, dims)

    @cached_property
    def replay_device(self) -> str:
        """The run's device for a GPU run (the replay samples where the agent learns), else the CPU."""
        import torch

        return self.spec.device if torch.device(self.spec.device).type == "cuda" else "cpu"

    @cached_property
    def utd_schedule(self) -> tuple[tuple[int, int], ...] | None:
        """``run.utd_schedule`` validated (``[[env_steps_from, utd], ...]``), or None: the agent's own UTD."""
        sched = self.run.utd_schedule
        return None if sched is None else validate_schedule(list(sched))
