"""`replicate bench gpu`: the figures a GPU night needs, in a few minutes on one GPU.

Device and CUDA facts; the DrQ-v2 update at batch 256 on 84x84x9 in fp32, under bf16 autocast, and
compiled (``torch.compile``; on CUDA in ``reduce-overhead`` mode, i.e. replayed as CUDA graphs);
and the replay's sample-plus-shift rate with both on the device, the part of the loop that moves
to the GPU with the update. ``benchmarks/gpu_check.sh`` adds a short drqv2 run through the CLI.

``--tiny`` runs every step at toy sizes so a CPU test proves the script works before it first
meets a GPU; its figures mean nothing.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from agents import augment
from agents.drqv2 import DrQv2Agent, DrQv2Config
from agents.replay import Replay, ReplayConfig


@dataclass(frozen=True)
class Sizes:
    frame: int = 84
    batch: int = 256
    replay: int = 3000
    rounds: int = 5
    repeats: int = 5
    samples: int = 50
    hidden: int = 1024


TINY = Sizes(frame=16, batch=8, replay=60, rounds=1, repeats=1, samples=2, hidden=32)


def device_facts(device: str) -> dict:
    facts = {"torch": torch.__version__, "python": platform.python_version(), "device": device,
             "threads": torch.get_num_threads()}
    if device.startswith("cuda"):
        index = torch.device(device).index or 0
        p = torch.cuda.get_device_properties(index)
        facts.update(cuda=torch.version.cuda, cudnn=torch.backends.cudnn.version(), name=p.name,
                     capability=f"{p.major}.{p.minor}", memory_gib=round(p.total_memory / 2**30, 1),
                     multiprocessors=p.multi_processor_count, bf16=torch.cuda.is_bf16_supported(),
                     tf32_matmul=torch.backends.cuda.matmul.allow_tf32, tf32_cudnn=torch.backends.cudnn.allow_tf32)
    else:
        facts["cpu"] = platform.processor() or platform.machine()
    return facts


def filled_replay(sizes: Sizes, device: str, action_dim: int = 1) -> Replay:
    shape = (3, sizes.frame, sizes.frame)
    r = Replay(ReplayConfig(capacity=sizes.replay + 10, obs_shape=shape, action_dim=action_dim, frame_stack=3,
                            n_step=3, discount=0.99, pixels=True), seed=0, device=device)
    rng = np.random.default_rng(0)
    episode = max(sizes.replay // 6, 10)
    r.start_episode(rng.integers(0, 256, shape, dtype=np.uint8))
    for t in range(sizes.replay):
        end = t % episode == episode - 1
        r.add(rng.uniform(-1, 1, action_dim).astype(np.float32), float(rng.normal()),
              rng.integers(0, 256, shape, dtype=np.uint8), False, end)
        if end and t + 1 < sizes.replay:
            r.start_episode(rng.integers(0, 256, shape, dtype=np.uint8))
    return r


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def compiled(agent: DrQv2Agent, device: str) -> DrQv2Agent:
    """The agent with its encoder, actor and critics compiled; the parameters (and so the
    optimizers) are shared with the eager modules, only the forward is replaced."""
    mode = "reduce-overhead" if device.startswith("cuda") else "default"
    for name in ("encoder", "actor", "critic", "critic_target"):
        setattr(agent, name, torch.compile(getattr(agent, name), mode=mode, dynamic=False))
    return agent


def time_updates(replay: Replay, sizes: Sizes, device: str, variants: tuple[str, ...], progress=None) -> dict:
    """Seconds per update of each variant, interleaved by round so drifting clocks hit all alike.
    The first round warms up (and compiles) and is not counted."""
    base = DrQv2Config(device=device, batch_size=sizes.batch, hidden_dim=sizes.hidden)
    configs = {"fp32": base, "bf16_autocast": replace(base, autocast_bf16=True), "compiled": base,
               "compiled_bf16": replace(base, autocast_bf16=True)}
    obs_shape = (9, sizes.frame, sizes.frame)
    agents = {}
    for name in variants:
        agent = DrQv2Agent(obs_shape, replay.cfg.action_dim, configs[name], seed=0)
        agents[name] = compiled(agent, device) if name.startswith("compiled") else agent
    times: dict[str, list[float]] = {name: [] for name in variants}
    warmup: dict[str, float] = {}
    step = 2
    for r in range(sizes.rounds + 1):
        for name, agent in agents.items():
            n = 3 if r == 0 else sizes.repeats  # CUDA graphs record after a couple of calls
            _sync(device)
            t = time.perf_counter()
            for _ in range(n):
                agent.update(replay, step)
                step += 2
            _sync(device)
            dt = time.perf_counter() - t
            if r == 0:
                warmup[name] = round(dt, 2)
            else:
                times[name].append(dt / n)
            if progress is not None:
                progress(f"{name} round {r}/{sizes.rounds}" if r else f"{name} warm-up",
                         {"s_per_update": round(dt / n, 5)} if r else {"warmup_s": warmup[name]})
    out = {}
    for name, ts in times.items():
        out[name] = {"s_per_update_min": round(min(ts), 5), "s_per_update_median": round(statistics.median(ts), 5),
                     "warmup_s": warmup[name]}
    return out


def sample_rate(replay: Replay, sizes: Sizes, device: str) -> dict:
    """Batches per second of replay sampling plus the random shift of obs and next_obs."""
    gen = torch.Generator(device=replay.device).manual_seed(0)

    def once() -> None:
        b = replay.sample(sizes.batch)
        augment.random_shift(b.obs, 4, gen)
        augment.random_shift(b.next_obs, 4, gen)

    once()
    _sync(device)
    t = time.perf_counter()
    for _ in range(sizes.samples):
        once()
    _sync(device)
    dt = time.perf_counter() - t
    return {"batches_per_s": round(sizes.samples / dt, 1), "batch": sizes.batch,
            "frames_per_s": round(sizes.samples * sizes.batch * 2 * 3 / dt)}


QUICK = Sizes(rounds=2, repeats=2, samples=10)
"""``--quick``: the real sizes, fewer rounds."""


def run(device: str = "cuda", tiny: bool = False, variants: tuple[str, ...] | None = None, quick: bool = False,
        progress=None) -> dict:
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("bench gpu: no CUDA device is visible (torch.cuda.is_available() is False)")
    sizes = TINY if tiny else QUICK if quick else Sizes()
    if variants is None:
        variants = ("fp32", "bf16_autocast", "compiled", "compiled_bf16")
    torch.manual_seed(0)
    replay = filled_replay(sizes, device)
    out: dict = {"benchmark": "gpu", "tiny": tiny, "sizes": sizes.__dict__, "facts": device_facts(device)}
    out["update"] = time_updates(replay, sizes, device, variants, progress)
    out["replay_sample_and_shift"] = sample_rate(replay, sizes, device)
    if progress is not None:
        progress("replay_sample_and_shift", out["replay_sample_and_shift"])
    if device.startswith("cuda"):
        out["facts"]["peak_memory_gib"] = round(torch.cuda.max_memory_allocated() / 2**30, 2)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.gpu", description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--tiny", action="store_true", help="toy sizes: proves the script runs, figures mean nothing")
    p.add_argument("--variants", nargs="+", choices=["fp32", "bf16_autocast", "compiled", "compiled_bf16"])
    a = p.parse_args(argv)
    print(json.dumps(run(a.device, a.tiny, tuple(a.variants) if a.variants else None), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
