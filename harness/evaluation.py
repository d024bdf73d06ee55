"""The evaluation loop every trainer runs: the deterministic policy for a number of episodes on an
env seeded by (root seed, evaluation index, episode), so evaluating never moves a training stream."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.progress import eval_episode_done, eval_step_done
from harness.seeding import seed_stream


@dataclass
class Episodes:
    """What one evaluation saw."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    """Agent steps per episode."""
    trace: list[tuple[Any, Any, float]] = field(default_factory=list)
    """(obs, action, reward) of the first episode, when traced (REDQ's Q bias reads it)."""

    def summary(self) -> dict[str, float]:
        """eval.csv's return_mean, return_std and episodes."""
        return {"return_mean": float(np.mean(self.returns)), "return_std": float(np.std(self.returns)),
                "episodes": len(self.returns)}


def run_episodes(env, agent, seed: int, evaluation: int, episodes: int, agent_steps: int,
                 trace_first: bool = False, seed_each: bool = True) -> Episodes:
    """``episodes`` episodes of ``agent.act(..., eval_mode=True)`` on ``env``, episode ``ep`` of
    evaluation ``evaluation`` reset with ``seed_stream(seed, "eval_episode", evaluation, ep)``;
    with ``seed_each=False`` reset unseeded (the env's own stream continues, as the official
    REDQ ``test_agent`` resets its test env)."""
    out = Episodes()
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed_stream(seed, "eval_episode", evaluation, ep) if seed_each else None)
        total, n, done = 0.0, 0, False
        while not done:
            action = agent.act(obs, agent_steps, eval_mode=True)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            if ep == 0 and trace_first:
                out.trace.append((obs, action, float(reward)))
            total, n, done = total + float(reward), n + 1, terminated or truncated
            obs = next_obs
            eval_step_done()
        out.returns.append(total)
        out.lengths.append(n)
        eval_episode_done()
    return out
