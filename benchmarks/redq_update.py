"""Seconds per REDQ gradient update: the batched ensemble against SAC and the official structure.

Three learners on the same random tensors (a tiny in-memory sampler, so only the update is timed):

* ``redq``: :class:`agents.sac.SACAgent` with N=10, M=2, G=20 (one policy update per 20 critic
  updates, as in REDQ), the ten critics stacked on a leading axis.
* ``sac``: the same agent with N=2, G=1 (a policy update after every critic update).
* ``redq_bf16`` / ``sac_bf16``: the same two under bf16 autocast (``autocast_bf16``: the matmuls
  in bf16 on AMX, everything else fp32); not the papers' arithmetic, so not the goal's figure.
* ``reference``: REDQ written the way ``watchernyu/REDQ`` ``redq_sac.py`` is structured: N separate
  critic ``nn.Module`` s, N Adam optimizers, Python loops over members for the target, the
  predictions, the optimizer steps and a per-network Polyak copy.

Figures are "seconds per gradient update" (one critic update, the policy update amortized over G)
and "env steps per hour" at G=20 counting updates only. The variants run in interleaved rounds and
the report gives the fastest and the median round (wall clock) and the fastest round's process
CPU time per update (less sensitive to other jobs; with 2 threads it includes OpenMP spinning),
since the shared CPU is noisy.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import torch
from torch import nn

from agents.sac import Actor, SACAgent, SACConfig, actor_loss, critic_loss, target_q, temperature_loss
from agents.types import Batch

SHAPES = {"hopper": (11, 3), "humanoid": (348, 17)}
"""Observation and action sizes: Hopper-v5, and Humanoid-v5's full 348-dim observation (the
issue's size; MBPO's truncated Humanoid is 45-dim)."""


class RandomSampler:
    """Cycles through a few pre-drawn random batches (no replay cost in the timing)."""

    def __init__(self, obs_dim: int, action_dim: int, batch_size: int = 256, pool: int = 8) -> None:
        g = torch.Generator().manual_seed(0)
        self.batches = [
            Batch(
                obs=torch.randn(batch_size, obs_dim, generator=g),
                action=torch.rand(batch_size, action_dim, generator=g) * 2 - 1,
                reward=torch.randn(batch_size, 1, generator=g),
                discount=torch.full((batch_size, 1), 0.99),
                next_obs=torch.randn(batch_size, obs_dim, generator=g),
            )
            for _ in range(pool)
        ]
        self.i = 0

    def sample(self, batch_size: int) -> Batch:
        self.i = (self.i + 1) % len(self.batches)
        return self.batches[self.i]


def mlp(in_dim: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))


class LoopREDQ:
    """REDQ in the official code's structure: one module and one optimizer per critic."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig) -> None:
        self.cfg = cfg
        self.gen = torch.Generator().manual_seed(0)
        self.actor = Actor(obs_dim, action_dim, cfg.hidden, cfg.depth, cfg.log_std_bounds)
        self.critics = [mlp(obs_dim + action_dim, cfg.hidden) for _ in range(cfg.num_critics)]
        self.targets = [mlp(obs_dim + action_dim, cfg.hidden) for _ in range(cfg.num_critics)]
        for target, critic in zip(self.targets, self.critics):
            target.load_state_dict(critic.state_dict())
        self.critic_opts = [torch.optim.Adam(c.parameters(), lr=cfg.lr) for c in self.critics]
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)

    def update(self, sampler, agent_steps: int) -> dict:
        cfg = self.cfg
        for g in range(cfg.utd):
            b = sampler.sample(cfg.batch_size)
            alpha = self.log_alpha.detach().exp()
            with torch.no_grad():
                subset = torch.randperm(cfg.num_critics, generator=self.gen)[: cfg.num_min].tolist()
                a2, logp2 = self.actor.sample(b.next_obs, self.gen)
                x2 = torch.cat([b.next_obs, a2], 1)
                next_q = torch.stack([self.targets[i](x2) for i in subset])
                y = target_q(b.reward, b.discount, next_q, logp2, alpha)
            x = torch.cat([b.obs, b.action], 1)
            q = torch.stack([c(x) for c in self.critics])
            loss = critic_loss(q, y)
            for opt in self.critic_opts:
                opt.zero_grad()
            loss.backward()
            for opt in self.critic_opts:
                opt.step()
            with torch.no_grad():
                for target, critic in zip(self.targets, self.critics):
                    for pt, p in zip(target.parameters(), critic.parameters()):
                        pt.data.copy_(cfg.polyak * pt.data + (1 - cfg.polyak) * p.data)
            if g == cfg.utd - 1:
                a, logp = self.actor.sample(b.obs, self.gen)
                xa = torch.cat([b.obs, a], 1)
                q_pi = torch.stack([c(xa) for c in self.critics])
                pi_loss = actor_loss(q_pi, logp, alpha, cfg.policy_loss)
                self.actor_opt.zero_grad()
                pi_loss.backward(inputs=list(self.actor.parameters()))
                self.actor_opt.step()
                alpha_loss = temperature_loss(self.log_alpha, logp, -1.0)
                self.alpha_opt.zero_grad()
                alpha_loss.backward()
                self.alpha_opt.step()
        return {}


def _time_round(learner, sampler, utd: int, min_updates: int) -> tuple[float, float]:
    """Wall and process-CPU seconds per gradient update over at least ``min_updates`` updates."""
    calls = max(1, -(-min_updates // utd))
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(calls):
        learner.update(sampler, 0)
    n = calls * utd
    return (time.perf_counter() - wall) / n, (time.process_time() - cpu) / n


def run(rounds: int = 7, min_updates: int = 40, threads: int = 2, quick: bool = False, progress=None) -> dict:
    """Interleaved timing of ``redq``, ``sac`` and ``reference`` on both shapes (``quick``: 2
    rounds of at least 20 updates)."""
    if quick:
        rounds, min_updates = 2, 20
    torch.set_num_threads(threads)
    redq_cfg = SACConfig(num_critics=10, num_min=2, utd=20, policy_loss="mean")
    sac_cfg = SACConfig()
    results: dict = {"threads": threads, "batch_size": 256, "N": 10, "M": 2, "G": 20, "rounds": rounds,
                     "min_updates": min_updates, "shapes": {}}
    for shape, (obs_dim, action_dim) in SHAPES.items():
        sampler = RandomSampler(obs_dim, action_dim)
        learners = {
            "redq": (SACAgent(obs_dim, action_dim, redq_cfg, seed=0), redq_cfg.utd),
            "sac": (SACAgent(obs_dim, action_dim, sac_cfg, seed=0), sac_cfg.utd),
            "redq_bf16": (SACAgent(obs_dim, action_dim, replace(redq_cfg, autocast_bf16=True), seed=0), redq_cfg.utd),
            "sac_bf16": (SACAgent(obs_dim, action_dim, replace(sac_cfg, autocast_bf16=True), seed=0), sac_cfg.utd),
            "reference": (LoopREDQ(obs_dim, action_dim, redq_cfg), redq_cfg.utd),
        }
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in learners}
        for name, (learner, utd) in learners.items():  # warm-up
            wall, _ = _time_round(learner, sampler, utd, utd)
            if progress is not None:
                progress(f"{shape} {name} warm-up", {"s": round(wall * utd, 3)})
        for r in range(rounds):
            for name, (learner, utd) in learners.items():
                times[name].append(_time_round(learner, sampler, utd, min_updates))
                if progress is not None:
                    progress(f"{shape} {name} round {r + 1}/{rounds}",
                             {"s_per_update": round(times[name][-1][0], 5), "cpu_s_per_update": round(times[name][-1][1], 5)})
        row = {}
        for name, ts in times.items():
            wall, cpu = [t[0] for t in ts], [t[1] for t in ts]
            row[name] = {
                "s_per_update_min": min(wall),
                "s_per_update_median": statistics.median(wall),
                "cpu_s_per_update_min": min(cpu),
                "env_steps_per_hour_G20_min": 3600.0 / (20 * min(wall)),
            }
        row["redq_over_sac_min"] = row["redq"]["s_per_update_min"] / row["sac"]["s_per_update_min"]
        row["redq_bf16_over_sac_bf16_min"] = row["redq_bf16"]["s_per_update_min"] / row["sac_bf16"]["s_per_update_min"]
        row["reference_over_redq_bf16_min"] = row["reference"]["s_per_update_min"] / row["redq_bf16"]["s_per_update_min"]
        row["reference_over_redq_min"] = row["reference"]["s_per_update_min"] / row["redq"]["s_per_update_min"]
        results["shapes"][shape] = {"obs_dim": obs_dim, "action_dim": action_dim, **row}
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
