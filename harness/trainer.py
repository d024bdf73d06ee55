"""The shape the runner drives: one agent step at a time, evaluation on demand, state for resume.

The runner (replications/runner.py) owns budgets, the evaluation schedule, CSV rows, checkpoints,
progress and interruption; a trainer owns what one step means for its paper (an off-policy
env/replay/agent step, a lidar mapping+planning step, a batch from parallel collectors).
"""

from __future__ import annotations

from typing import Protocol


class Trainer(Protocol):
    env_steps: int  # physics/control steps taken in training (frames, before action repeat)
    agent_steps: int  # decisions taken in training (= env_steps / action_repeat)
    updates: int  # gradient steps taken on the learner
    action_repeat: int

    def step(self) -> dict[str, float]:
        """Advance training by (at least) one agent step; return training diagnostics, possibly
        empty (losses, Q, entropy, ...). Must raise ``Diverged`` on non-finite losses."""

    def evaluate(self) -> dict[str, float]:
        """Run the evaluation protocol; return at least return_mean, return_std, episodes, and any
        paper-specific extras (e.g. q_bias, auc). Must not change training state or RNG streams."""

    def state_dict(self) -> dict:
        """Everything needed to resume exactly: agent, optimizers, replay, RNG states, counters."""

    def load_state_dict(self, state: dict) -> None: ...

    def close(self) -> None: ...


class Diverged(RuntimeError):
    """Raised by a trainer when a loss or Q estimate is non-finite or explodes."""
