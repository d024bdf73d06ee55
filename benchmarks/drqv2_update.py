"""`replicate bench drqv2-update`: seconds per DrQ-v2 update at batch 256 on 84x84x9 frames,
and frames per hour of the whole loop (env, render, act, update).

Variants measured in the same process, on the same replay:
- ``fp32``: our update (channels_last encoder flattened without a copy, a uint8 integer-crop
  random shift scaled in one pass, the actor's backward restricted to the actor).
- ``fp32_encoder_only``: the encoder's share of it (two forwards, one backward), its floor.
- ``fp32_official_layout``: the same maths the way the official code runs it (NCHW, the
  grid_sample shift), the baseline the speed goal is stated against.
- ``bf16_autocast``: ours under bf16 autocast (AMX on recent Xeons, tensor cores on GPUs).
"""

from __future__ import annotations

import contextlib
import statistics
import time
from dataclasses import replace

import numpy as np
import torch

from agents import augment
from agents.drqv2 import DrQv2Agent, DrQv2Config
from agents.replay import Replay, ReplayConfig


def _replay(n: int, size: int, action_dim: int, device: str) -> Replay:
    r = Replay(ReplayConfig(capacity=n + 10, obs_shape=(3, size, size), action_dim=action_dim, frame_stack=3,
                            n_step=3, discount=0.99, pixels=True), seed=0, device=device)
    rng = np.random.default_rng(0)
    r.start_episode(rng.integers(0, 256, (3, size, size), dtype=np.uint8))
    for t in range(n):
        r.add(rng.uniform(-1, 1, action_dim).astype(np.float32), float(rng.normal()),
              rng.integers(0, 256, (3, size, size), dtype=np.uint8), False, t % 500 == 499)
        if t % 500 == 499 and t + 1 < n:
            r.start_episode(rng.integers(0, 256, (3, size, size), dtype=np.uint8))
    return r


@contextlib.contextmanager
def official_layout(agent: DrQv2Agent):
    """Run ``agent`` the way the official code does: NCHW encoder, grid_sample shift on floats,
    (c, h, w) flattening, and the actor's backward through the critic's parameters too."""
    import agents.drqv2 as ddpg

    saved_shift, saved_forward, saved_actor = ddpg.augment.random_shift, agent.encoder.forward, agent.update_actor
    agent.encoder.to(memory_format=torch.contiguous_format)
    ddpg.augment.random_shift = augment.random_shift_bilinear
    agent.encoder.forward = lambda obs: agent.encoder.convnet(obs.float().div(255.0).sub(0.5)).flatten(1)

    def update_actor(h, std):
        mu = agent.actor(h)
        loss = ddpg.actor_loss(agent.critic(h, ddpg.truncated_normal_sample(mu, std, agent.cfg.stddev_clip,
                                                                            agent.learn_gen)))
        agent.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        agent.actor_opt.step()
        return {"actor_loss": loss.item()}

    agent.update_actor = update_actor
    try:
        yield agent
    finally:
        ddpg.augment.random_shift, agent.encoder.forward, agent.update_actor = saved_shift, saved_forward, saved_actor
        agent.encoder.to(memory_format=torch.channels_last)


def time_updates(replay: Replay, device: str, rounds: int, repeats: int, progress=None) -> dict[str, list[float]]:
    """Seconds per update of each variant, in interleaved rounds so a noisy CPU slows them alike."""
    base = DrQv2Config(device=device)
    variants = {"fp32": (base, False), "fp32_official_layout": (base, True),
                "bf16_autocast": (replace(base, autocast_bf16=True), False)}
    agents = {name: DrQv2Agent((9, 84, 84), 1, cfg, seed=0) for name, (cfg, _) in variants.items()}
    times: dict[str, list[float]] = {name: [] for name in variants}
    step = 2
    for r in range(rounds + 1):  # round 0 warms up (allocator, oneDNN primitive cache)
        for name, agent in agents.items():
            with official_layout(agent) if variants[name][1] else contextlib.nullcontext():
                _sync(device)
                t = time.perf_counter()
                for _ in range(1 if r == 0 else repeats):
                    agent.update(replay, step)
                    step += 2
                _sync(device)
            if r > 0:
                times[name].append((time.perf_counter() - t) / repeats)
            if progress is not None:
                what = f"{name} round {r}/{rounds}" if r else f"{name} warm-up"
                progress(what, {"s_per_update": round(times[name][-1], 4)} if r else
                         {"s": round(time.perf_counter() - t, 3)})
    return times


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def time_encoder(replay: Replay, repeats: int) -> float:
    """The update's floor: its encoder work alone (obs forward and backward, next_obs forward)."""
    enc = DrQv2Agent((9, 84, 84), 1, DrQv2Config(device=replay.device.type), seed=0).encoder
    gen = torch.Generator(device=replay.device).manual_seed(0)

    def once() -> None:
        b = replay.sample(256)
        enc(augment.random_shift(b.obs, 4, gen)).sum().backward()
        with torch.no_grad():
            enc(augment.random_shift(b.next_obs, 4, gen))

    once()
    t = time.perf_counter()
    for _ in range(repeats):
        once()
    return (time.perf_counter() - t) / repeats


def loop_frames_per_hour(paper, device: str, agent_steps: int = 200, progress=None) -> dict:
    """The whole training loop on cartpole_balance at 84x84, timed after a short seed phase
    (``paper``: the DrQ-v2 :class:`harness.paper.Paper`)."""
    from harness.runner import RunSpec

    proto = paper.protocol()
    seed_steps = 100
    s = proto.resolve("paper", "drqv2", "cartpole_balance").merged(
        # the seed phase ends inside the first episode: draw from it (the official DrQ-v2 replay
        # draws from ended episodes only and would have nothing yet; a batch costs the same)
        {"run": {"seed_frames": 2 * seed_steps, "replay_open_episode": True}, "agent": {"num_expl_steps": 0},
         "env": {"shadow_size": 1024}}).as_dict()
    spec = RunSpec("drqv2", "paper", "drqv2", "cartpole_balance", 0, 100_000, s, "", "", "/tmp/unused", device)
    trainer = paper.build_trainer(spec)
    for _ in range(seed_steps + 2):
        trainer.step()
    t = time.perf_counter()
    for i in range(agent_steps):
        trainer.step()
        if progress is not None and (i + 1) % 50 == 0 and i + 1 < agent_steps:
            progress("loop (so far)", {"agent_steps": i + 1, "seconds": round(time.perf_counter() - t, 2)})
    dt = time.perf_counter() - t
    ar = trainer.action_repeat
    trainer.close()
    return {"agent_steps": agent_steps, "seconds": round(dt, 2),
            "frames_per_hour": round(agent_steps * ar / dt * 3600),
            "note": "env + render (shadow_size 1024) + act + an update every 2 agent steps at batch 256"}


def run(device: str = "cpu", papers=None, rounds: int = 3, repeats: int = 2, quick: bool = False,
        progress=None) -> dict:
    """Seconds per update of each variant, the encoder's floor and the loop's frames per hour
    (``quick``: 1 round of 1 update, a 50-step loop)."""
    if quick:
        rounds, repeats = 1, 1
    torch.manual_seed(0)
    replay = _replay(3000, 84, 1, device)
    out = {"device": device, "threads": torch.get_num_threads(), "batch": 256, "frames": "84x84x9",
           "rounds": rounds, "updates_per_round": repeats}
    for name, ts in time_updates(replay, device, rounds, repeats, progress).items():
        out[f"{name}_s_per_update_min"] = round(min(ts), 4)
        out[f"{name}_s_per_update_median"] = round(statistics.median(ts), 4)
    out["fp32_encoder_only_s_per_update"] = round(time_encoder(replay, repeats), 4)
    if progress is not None:
        progress("fp32_encoder_only", {"s_per_update": out["fp32_encoder_only_s_per_update"]})
    if papers and "drqv2" in papers:
        out["loop"] = loop_frames_per_hour(papers["drqv2"], device, 50 if quick else 200, progress)
        if progress is not None:
            progress("loop", out["loop"])
    return out
