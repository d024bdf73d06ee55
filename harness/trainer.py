"""The shape the runner drives: one agent step at a time, evaluation on demand, state for resume.

The runner (harness/runner.py) owns budgets, the evaluation schedule, CSV rows, checkpoints,
progress and interruption; a trainer owns what one step means for its paper (an off-policy
env/replay/agent step, a lidar mapping+planning step, a batch from parallel collectors).
:class:`Trainer` declares every member the runner reads, with the default a trainer that has no
such notion gets, so the runner reads them directly and never probes.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

class Trainer:
    """Base of every paper's trainer; subclasses implement the methods that raise."""

    env_steps: int = 0
    """Physics/control steps taken in training (frames, before action repeat)."""
    agent_steps: int = 0
    """Decisions taken in training (= env_steps / action_repeat)."""
    updates: int = 0
    """Gradient steps taken on the learner."""
    episodes: int = 0
    """Training episodes finished (train.csv's ``episodes``)."""
    action_repeat: int = 1
    """Env steps per agent step."""
    cost: Mapping[str, float] = MappingProxyType({})
    """Seconds spent so far by part (``collect_s``, ``update_s``, ``eval_s``, ...): train.csv
    columns and done.json's ``cost``."""

    @classmethod
    def assemble(cls, parts) -> "Trainer":
        """One run's trainer from its parts (``harness.paper.Parts``: the run settings, the env
        factory and its probed sizes, the agent, the replay, its device, the UTD schedule)."""
        raise NotImplementedError

    @classmethod
    def plan(cls, parts) -> dict[str, Any]:
        """What a run will cost, before it is built: at least ``updates`` and ``replay_bytes``
        (and ``network_bytes`` where known); ValueError refuses the run."""
        raise NotImplementedError

    def trains_anything(self, budget: int) -> bool:
        """Whether training up to ``budget`` env steps can change an evaluation. False lets the
        lr=0 control evaluate without training (``replicate.lr0_control``); the default,
        True, is always safe."""
        return True

    @property
    def at_episode_boundary(self) -> bool:
        """Whether a checkpoint taken now resumes exactly (the runner checkpoints only then)."""
        return True

    def step(self) -> dict[str, float]:
        """Advance training by (at least) one agent step; return training diagnostics, possibly
        empty (losses, Q, entropy, ...). Must raise ``Diverged`` on non-finite losses."""
        raise NotImplementedError

    def evaluate(self) -> dict[str, float]:
        """Run the evaluation protocol; return at least return_mean, return_std, episodes, and any
        paper-specific extras (e.g. q_bias, auc). Must not change training state or RNG streams."""
        raise NotImplementedError

    def state_dict(self) -> dict:
        """Everything needed to resume exactly: agent, optimizers, replay, RNG states, counters."""
        raise NotImplementedError

    def load_state_dict(self, state: dict) -> None:
        raise NotImplementedError

    def final_figures(self) -> dict[str, Any]:
        """Extra figures merged into done.json when the run ends (cost, parameters, memory)."""
        return {}

    def close(self) -> None:
        """Release envs, processes and files."""


class Diverged(RuntimeError):
    """Raised by a trainer when a loss or Q estimate is non-finite or explodes."""
