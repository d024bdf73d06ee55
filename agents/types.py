"""The two shapes every learning rule and the runner agree on.

The runner owns the environment loop; an agent owns its update. They meet in two places:
the agent's ``act`` (observation in, action out) and ``update`` (it pulls as many batches as its
update-to-data ratio says from a :class:`Sampler`). Agents never see envs, files or loggers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch


def ranged(default: Any, lo: float, hi: float) -> Any:
    """A config field whose numbers must lie in ``[lo, hi]`` (never NaN or inf), declared beside
    its type and docstring as ``metadata["range"]``; ``harness.configs.config_from`` checks it
    (the same convention as :func:`protocols.settings.ranged`, which this package may not import)."""
    return field(default=default, metadata={"range": (lo, hi)})


@dataclass(frozen=True)
class Batch:
    """A batch of (n-step) transitions, every tensor on the learner's device.

    ``discount`` already folds the bootstrap mask: gamma**n for a transition that reached its
    n-th step or was truncated (time limit) on the way, 0 where the episode terminated.
    """

    obs: torch.Tensor  # [B, *obs_shape] uint8 frames (stacked on the channel axis) or float32 states
    action: torch.Tensor  # [B, A] float32
    reward: torch.Tensor  # [B, 1] float32, the discounted n-step sum
    discount: torch.Tensor  # [B, 1] float32, gamma**k * (1 - terminated)
    next_obs: torch.Tensor  # [B, *obs_shape]


class Sampler(Protocol):
    def sample(self, batch_size: int) -> Batch: ...


class Agent(Protocol):
    """What the runner needs from a learning rule."""

    updates: int
    """Gradient steps taken so far (the trainer's ``updates`` column)."""
    estimates_q: bool
    """Whether the agent has ``q_estimate(obs, action) -> np.ndarray`` (its critics' Q of each
    pair, REDQ's normalized Q bias): the trainer traces an evaluation episode only then."""

    def act(self, obs: np.ndarray, agent_steps: int, eval_mode: bool) -> np.ndarray:
        """An action in [-1, 1]^A for one observation (the env rescales)."""

    def update(self, sampler: Sampler, agent_steps: int) -> dict[str, float]:
        """Called by the runner once per agent step after the seed steps; the agent decides
        how many gradient steps that means (UTD, update_every, policy delay). Returns scalar
        diagnostics (may be empty when no gradient step was taken)."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...
