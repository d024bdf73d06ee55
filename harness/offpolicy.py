"""The standard off-policy trainer: one env, one replay, one agent (DrQ-v2, SAC, REDQ, DroQ, DrQ, RAD).

Every random stream is derived from the run's root seed by name, and each episode's env seed
from its index, so a run restored from a checkpoint taken at an episode boundary continues
exactly as if it had never stopped (on the CPU).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
import torch

from agents.replay import Replay, ReplayConfig, replay_bytes
from protocols.settings import RunSettings
from harness import kernels
from harness.costs import cost_figures
from harness.evaluation import run_episodes
from harness.seeding import seed_stream
from harness.trainer import Diverged, Trainer
from harness.utd import planned_updates, utd_at
Q_EXPLODED = 1e6


class OffPolicyTrainer(Trainer):
    """``utd_schedule`` (``((env_steps_from, utd), ...)``, None: the agent's own UTD) gives the
    agent's critic steps per ``update`` call by env step (0: no update), and a ``utd`` column;
    ``report_cost`` puts the run's cost figures (harness/costs.py) in done.json, and the agent's
    kernel picks (harness.kernels), when it offers any, go there too."""

    def __init__(self, make_env: Callable[[int], object], agent, replay_cfg: ReplayConfig, run: RunSettings,
                 seed: int, replay_device: str = "cpu", utd_schedule: tuple[tuple[int, int], ...] | None = None,
                 report_cost: bool = False) -> None:
        self.make_env = make_env
        self.utd_schedule, self.report_cost = utd_schedule, report_cost
        self.seed = seed
        self.env = make_env(seed_stream(seed, "train_env"))
        self._eval_env = None
        self.agent = agent
        self.action_repeat = int(getattr(self.env, "action_repeat", 1))
        self.replay = Replay(replay_cfg, seed_stream(seed, "replay"), replay_device)
        self.stored_channels = replay_cfg.obs_shape[0]
        self.seed_frames = run.seed_frames
        self.random_steps = run.random_steps
        self.update_order = run.update_order
        self.random_phase = run.random_phase
        self.episode_seeds = run.episode_seeds
        self.eval_episodes = run.eval_episodes
        self.discount = run.discount
        self.action_rng = np.random.default_rng(seed_stream(seed, "random_actions"))
        self.env_steps = self.agent_steps = self.updates = 0
        self.episodes = self.evaluations = 0
        self._obs = None
        self.episode_return = 0.0
        self.last_episode_return = float("nan")
        self.cost = {"collect_s": 0.0, "update_s": 0.0, "eval_s": 0.0}
        self.kernels: dict[str, dict] = {}
        """The agent's kernel picks (harness.kernels), for done.json."""

    @classmethod
    def assemble(cls, parts) -> "OffPolicyTrainer":
        dims = parts.dims
        agent = parts.agent()
        picked = kernels.pick(agent, parts.spec.device)
        trainer = cls(parts.make_env, agent, parts.replay(dims), parts.run, parts.spec.seed,
                      parts.replay_device, parts.utd_schedule, parts.paper.report_cost)
        trainer.kernels = picked
        return trainer

    @classmethod
    def plan(cls, parts) -> dict[str, Any]:
        """Gradient updates from the agent's update rate (``config.update_rate``: steps per call,
        agent steps between calls) or the run's UTD schedule, after the seed frames; the replay's
        memory once full; the networks'."""
        cfg, dims, spec = parts.agent_config, parts.plan_dims, parts.spec
        out = {"updates": planned_updates(spec.budget, parts.run.seed_frames, dims.action_repeat,
                                          cfg.update_rate, parts.utd_schedule),
               "replay_bytes": replay_bytes(parts.replay(dims))}
        network = parts.network_bytes(dims)
        if network is not None:
            out["network_bytes"] = network
        return out

    def trains_anything(self, budget: int) -> bool:
        """No gradient step before ``budget`` (the seed phase is the whole run): collection alone
        never changes an evaluation, which runs on its own env and streams."""
        return self.seed_frames < budget

    def final_figures(self) -> dict[str, Any]:
        out = cost_figures(self, self.agent) if self.report_cost else {}
        return {**out, "kernels": self.kernels} if self.kernels else out

    @property
    def at_episode_boundary(self) -> bool:
        return self._obs is None

    def _store_view(self, obs: np.ndarray) -> np.ndarray:
        """Only the newest frame of a pixel stack goes to the replay."""
        return obs[-self.stored_channels:] if obs.ndim == 3 else obs

    def _random_phase(self) -> bool:
        if self.random_phase == "le":
            return self.agent_steps <= self.random_steps
        return self.agent_steps < self.random_steps

    def _update(self, metrics: dict[str, float], agent_steps: int) -> dict[str, float]:
        if self.utd_schedule is None:
            out = self.agent.update(self.replay, agent_steps)
        else:
            g = utd_at(agent_steps * self.action_repeat, self.utd_schedule)
            out = {"utd": 0.0} if g == 0 else {**self.agent.update(self.replay, agent_steps, utd=g), "utd": float(g)}
        self.updates = int(self.agent.updates)
        check_finite(out)
        return {**metrics, **out}

    def step(self) -> dict[str, float]:
        """One agent step in the order ``run.update_order`` names (see RunSettings): "after_store"
        acts, steps the env, stores the transition and then updates once the replay holds more
        than seed_frames transitions (REDQ's and DroQ's official loop); "before_env_step" acts,
        updates once env_steps >= seed_frames, then steps and stores (DrQ-v2's)."""
        t0 = time.perf_counter()
        if self._obs is None:
            seed = seed_stream(self.seed, "train_episode", self.episodes) if self.episode_seeds == "each" else None
            self._obs, _ = self.env.reset(seed=seed)
            self.replay.start_episode(self._store_view(self._obs))
            self.episode_return = 0.0
        if self._random_phase():
            action = self.action_rng.uniform(-1.0, 1.0, self.env.action_space.shape).astype(np.float32)
        else:
            action = self.agent.act(self._obs, self.agent_steps, eval_mode=False)
        t1 = time.perf_counter()
        metrics: dict[str, float] = {}
        step = self.agent_steps
        if self.update_order == "before_env_step" and self.env_steps >= self.seed_frames:
            metrics = self._update(metrics, step)
        t2 = time.perf_counter()
        obs, reward, terminated, truncated, _ = self.env.step(action)
        self.replay.add(action, reward, self._store_view(obs), terminated, truncated)
        self.episode_return += float(reward)
        self.agent_steps += 1
        self.env_steps += self.action_repeat
        t3 = time.perf_counter()
        if self.update_order == "after_store" and self.env_steps > self.seed_frames:
            metrics = self._update(metrics, step)
        t4 = time.perf_counter()
        if terminated or truncated:
            self._obs = None
            self.episodes += 1
            self.last_episode_return = self.episode_return
            metrics = {**metrics, "episode_return": self.episode_return}
        else:
            self._obs = obs
        t5 = time.perf_counter()
        self.cost["collect_s"] += (t1 - t0) + (t3 - t2) + (t5 - t4)
        self.cost["update_s"] += (t2 - t1) + (t4 - t3)
        return metrics

    def evaluate(self) -> dict[str, float]:
        """Deterministic policy for ``eval_episodes`` episodes on a separate env whose seeds are
        derived from the evaluation index, so evaluating never shifts a training stream."""
        t0 = time.perf_counter()
        if self._eval_env is None:
            self._eval_env = self.make_env(seed_stream(self.seed, "eval_env"))
        episodes = run_episodes(self._eval_env, self.agent, self.seed, self.evaluations, self.eval_episodes,
                                self.agent_steps, trace_first=self.agent.estimates_q,
                                seed_each=self.episode_seeds == "each")
        bias = normalized_q_bias(self.agent, episodes.trace, self.discount) if episodes.trace else []
        self.evaluations += 1
        self.cost["eval_s"] += time.perf_counter() - t0
        out = episodes.summary()
        if len(bias):
            out["q_bias_mean"], out["q_bias_std"] = float(np.mean(bias)), float(np.std(bias))
        return out

    def state_dict(self) -> dict:
        return {
            "agent": self.agent.state_dict(), "replay": self.replay.state_dict(),
            "counters": {"env_steps": self.env_steps, "agent_steps": self.agent_steps,
                         "updates": self.updates, "episodes": self.episodes,
                         "evaluations": self.evaluations},
            "action_rng": self.action_rng.bit_generator.state, "cost": dict(self.cost),
            "mid_episode": self._obs is not None,
        }

    def load_state_dict(self, s: dict) -> None:
        self.agent.load_state_dict(s["agent"])
        self.replay.load_state_dict(s["replay"])
        for k, v in s["counters"].items():
            setattr(self, k, int(v))
        self.action_rng.bit_generator.state = s["action_rng"]
        self.cost = dict(s["cost"])
        if s.get("mid_episode"):
            # Interrupted mid-episode: the env state is gone, so the stored part of the episode
            # ends here as a time-limit cut (it bootstraps) and training starts a new episode.
            self.replay.close_episode()
            self.episodes += 1
        self._obs = None

    def close(self) -> None:
        for env in (self.env, self._eval_env):
            if env is not None:
                env.close()


def check_finite(metrics: dict[str, float]) -> None:
    for k, v in metrics.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise Diverged(f"{k} is {v}")
    for k in ("q_mean", "target_q"):
        if abs(metrics.get(k, 0.0)) > Q_EXPLODED:
            raise Diverged(f"{k} = {metrics[k]:.3g} exceeds {Q_EXPLODED:.0g}")


def normalized_q_bias(agent, trace: list, discount: float) -> np.ndarray:
    """REDQ's normalized Q bias: (Q(s,a) - G_MC(s,a)) / |mean G_MC| along one evaluation episode."""
    rewards = np.array([r for _, _, r in trace])
    mc = np.zeros_like(rewards)
    acc = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        acc = rewards[i] + discount * acc
        mc[i] = acc
    obs = np.stack([o for o, _, _ in trace])
    act = np.stack([a for _, a, _ in trace])
    with torch.no_grad():
        q = np.asarray(agent.q_estimate(obs, act), dtype=np.float64).reshape(-1)
    return (q - mc) / max(abs(mc.mean()), 1e-8)
