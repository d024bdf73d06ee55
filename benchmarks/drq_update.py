"""`replicate bench drq-update`: seconds per DrQ update (K=2, M=2, batch 512) and per RAD update
(K=M=1, crop 100 -> 84, batch 512) beside a DrQ-v2 update (batch 256), on 84x84x9 random frames.

All three learners pull from the same tiny in-memory sampler (a few pre-drawn random uint8
batches), so only the update is timed. They run in interleaved rounds, so a noisy shared CPU
slows them alike; the report gives the fastest and the median round and the ratios of the
fastest rounds. The goal: a DrQ update costs at most 2.5x a DrQ-v2 update.

Why DrQ costs more per update, whatever the implementation: at batch 512 with K = M = 2 it
encodes 4 x 512 next observations without gradient (the online encoder for the policy's next
action and the target encoder for Q_bar, K each) and 2 x 512 observations with gradient, where
DrQ-v2 encodes 256 and 256 (one encoder, no target encoder). In conv work that is about
5x DrQ-v2's update, which is the floor the measured ratio should be read against.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import torch

from agents.drqv2 import DrQv2Agent, DrQv2Config
from agents.pixel_sac import PixelSACAgent, PixelSACConfig
from agents.types import Batch


class RandomFrames:
    """Cycles through ``pool`` pre-drawn batches of random frames ``[B, 9, size, size]``."""

    def __init__(self, batch: int, size: int, action_dim: int, device: str, pool: int = 2) -> None:
        g = torch.Generator().manual_seed(0)
        self.batches = [Batch(
            obs=torch.randint(0, 256, (batch, 9, size, size), generator=g, dtype=torch.uint8).to(device),
            action=(torch.rand(batch, action_dim, generator=g) * 2 - 1).to(device),
            reward=torch.randn(batch, 1, generator=g).to(device),
            discount=torch.full((batch, 1), 0.99, device=device),
            next_obs=torch.randint(0, 256, (batch, 9, size, size), generator=g, dtype=torch.uint8).to(device),
        ) for _ in range(pool)]
        self.i = 0

    def sample(self, batch_size: int) -> Batch:
        self.i = (self.i + 1) % len(self.batches)
        return self.batches[self.i]


def _round(agent, sampler, repeats: int, step: int, device: str) -> float:
    """Seconds per update call, actor and target included on every other call (both rules' cadence)."""
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    t = time.perf_counter()
    for i in range(repeats):
        agent.update(sampler, step + i * agent.cfg.update_every_steps)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return (time.perf_counter() - t) / repeats


def run(device: str = "cpu", rounds: int = 3, repeats: int = 2, action_dim: int = 6, quick: bool = False,
        progress=None) -> dict:
    """Seconds per update of DrQ, RAD and DrQ-v2 in interleaved rounds (``quick``: 1 round of 1)."""
    if quick:
        rounds, repeats = 1, 1
    torch.manual_seed(0)
    drq_cfg = PixelSACConfig(device=device)  # DrQ's defaults: K=2, M=2, batch 512, shift +/-4
    rad_cfg = replace(drq_cfg, num_target_augs=1, num_q_augs=1, augmentations=("crop",), image_size=84,
                      feature_tanh=False, encoder_tau=0.05, alpha_lr=1e-4, alpha_beta=0.5)
    v2_cfg = DrQv2Config(device=device, num_expl_steps=0)
    learners = {
        "drq": (PixelSACAgent((9, 84, 84), action_dim, drq_cfg, seed=0), RandomFrames(512, 84, action_dim, device)),
        "rad": (PixelSACAgent((9, 100, 100), action_dim, rad_cfg, seed=0), RandomFrames(512, 100, action_dim, device)),
        "drqv2": (DrQv2Agent((9, 84, 84), action_dim, v2_cfg, seed=0), RandomFrames(256, 84, action_dim, device)),
    }
    times: dict[str, list[float]] = {k: [] for k in learners}
    for agent, sampler in learners.values():  # warm-up: allocator, oneDNN primitive cache
        agent.update(sampler, 2)
    for r in range(rounds):
        for name, (agent, sampler) in learners.items():
            times[name].append(_round(agent, sampler, repeats, 2, device))
            if progress is not None:
                progress(f"{name} round {r + 1}/{rounds}", {"s_per_update": round(times[name][-1], 4)})
    out: dict = {"device": device, "threads": torch.get_num_threads(), "frames": "84x84x9 (RAD: 100x100x9 cropped)",
                 "action_dim": action_dim, "rounds": rounds, "updates_per_round": repeats,
                 "batch": {"drq": 512, "rad": 512, "drqv2": 256}, "K_M": {"drq": [2, 2], "rad": [1, 1]}}
    for name, ts in times.items():
        out[f"{name}_s_per_update_min"] = round(min(ts), 4)
        out[f"{name}_s_per_update_median"] = round(statistics.median(ts), 4)
    out["drq_over_drqv2"] = round(min(times["drq"]) / min(times["drqv2"]), 2)
    out["rad_over_drqv2"] = round(min(times["rad"]) / min(times["drqv2"]), 2)
    out["goal_drq_over_drqv2_at_most"] = 2.5
    out["conv_work_ratio_drq_over_drqv2"] = round((4 * 512 + 3 * 2 * 512) / (256 + 3 * 256), 2)
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
