"""`replicate bench drqv2-update`: seconds per DrQ-v2 update at batch 256 on 84x84x9 frames,
and frames per hour of the whole loop (env, render, act, update).

On a CPU each variant is timed in a child process per kernel ISA (the machine's own and the AVX2
cap, ``benchmarks.isa``) and per allocator (``tuned``: ``harness.malloc`` as ``replicate`` runs;
``glibc``: its defaults, as the official scripts run), all variants of a child on one replay in
interleaved rounds:
- ``fp32``: our update as every tier runs it (channels_last encoder flattened without a copy, a
  uint8 integer-crop random shift scaled in one pass, the actor's backward restricted to the actor),
  with the kernel picks a run makes (``harness.kernels``, measured afresh in each child:
  ``kernel_picks``).
- ``fp32_1thread``, ``fp32_fused_adam``, ``fp32_compiled``: the same with one thread, with fused
  Adam, with the encoder under ``torch.compile``; ``best_fp32_variant`` is the fastest of them.
- ``fp32_official_layout``: the same maths the way the official code runs it (NCHW, the
  grid_sample shift, the actor's backward through the critic).
- ``bf16_autocast``: ours under bf16 autocast (AMX on recent Xeons, tensor cores on GPUs); not
  run on a CPU without bf16 instructions.
- ``official``: facebookresearch/drqv2's own update, unchanged (``benchmarks.official``), where
  ``DRQV2_OFFICIAL`` names a checkout: the anchor of the speed goal.
- ``fp32_encoder_only``: the encoder's share of ``fp32`` (two forwards, one backward).
Then the roofline (``benchmarks.roofline``; its kernels timed once more after every round for
``by_round``) and the profiler's top rows for ``fp32``.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from agents import augment
from agents.drqv2 import DrQv2Agent, DrQv2Config
from agents.replay import Replay, ReplayConfig
from benchmarks import isa, official, roofline
from harness import kernels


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
    ddpg.augment.random_shift = lambda x, pad, gen, method=None: augment.random_shift_bilinear(x, pad, gen)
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


def kernel_picks(device: str) -> dict[str, Any]:
    """The kernel picks a run would make in this process (``harness.kernels``), measured afresh."""
    agent = DrQv2Agent((9, 84, 84), 1, DrQv2Config(device=device), seed=0)
    return {c.name: kernels.measure(c) for c in agent.kernel_choices()}


def variants(device: str, quick: bool, glibc: bool,
             picks: dict[str, str]) -> dict[str, tuple[Any, Callable[[Any], Any], int | None]]:
    """Name -> (learner, context to run it in, torch threads or None for the process's own).

    ``fp32`` is the update as every tier runs it, with the kernel ``picks`` a run makes (the
    variants of ours have them too); the others each change one thing: one thread,
    fused Adam, the encoder under ``torch.compile`` (needs a C++ compiler; not under ``quick``),
    the official code's structure, bf16 autocast, and the official update itself where
    ``DRQV2_OFFICIAL`` names a checkout. Under glibc's allocator only ``fp32`` and ``official``.
    """
    base = DrQv2Config(device=device)
    none = lambda agent: contextlib.nullcontext()  # noqa: E731

    def ours(cfg: DrQv2Config = base) -> DrQv2Agent:
        agent = DrQv2Agent((9, 84, 84), 1, cfg, seed=0)
        agent.use_kernels(picks)
        return agent

    out: dict[str, tuple[Any, Callable[[Any], Any], int | None]] = {"fp32": (ours(), none, None)}
    if device == "cpu" and official.where(official.DRQV2_ENV):  # next to ours in every round
        out["official"] = (official.DrQv2Official(official.where(official.DRQV2_ENV)), none, None)
    if not glibc:
        out["fp32_1thread"] = (ours(), none, 1)
        fused = ours()
        for name in ("encoder", "actor", "critic"):
            setattr(fused, f"{name}_opt", torch.optim.Adam(getattr(fused, name).parameters(), lr=base.lr, fused=True))
        out["fp32_fused_adam"] = (fused, none, None)
        if not quick and isa.can_compile() and device == "cpu":
            compiled = ours()
            compiled.encoder = torch.compile(compiled.encoder)
            out["fp32_compiled"] = (compiled, none, None)
        out["fp32_official_layout"] = (DrQv2Agent((9, 84, 84), 1, base, seed=0), official_layout, None)
        if device != "cpu" or isa.has_bf16():
            out["bf16_autocast"] = (ours(replace(base, autocast_bf16=True)), none, None)
    return out


def time_updates(replay: Replay, learners: dict, rounds: int, repeats: int, progress=None,
                 after_round: Callable[[], None] | None = None) -> dict[str, list[float]]:
    """Seconds per update of each learner, in interleaved rounds so a noisy CPU slows them alike;
    ``after_round`` runs after each timed round (the roofline's kernels, timed in the same load)."""
    times: dict[str, list[float]] = {name: [] for name in learners}
    own = torch.get_num_threads()
    step = 2
    for r in range(rounds + 1):  # round 0 warms up (allocator, oneDNN primitive cache, compilation)
        for name, (learner, context, threads) in learners.items():
            torch.set_num_threads(threads or own)
            with context(learner):
                _sync(replay.device.type)
                t = time.perf_counter()
                for _ in range(1 if r == 0 else repeats):
                    learner.update(replay, step)
                    step += 2
                _sync(replay.device.type)
            torch.set_num_threads(own)
            if r > 0:
                times[name].append((time.perf_counter() - t) / repeats)
            if progress is not None:
                what = f"{name} round {r}/{rounds}" if r else f"{name} warm-up"
                progress(what, {"s_per_update": round(times[name][-1], 4)} if r else
                         {"s": round(time.perf_counter() - t, 3)})
        if r > 0 and after_round is not None:
            after_round()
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


LAYERS = ((9, 84, 2), (32, 41, 1), (32, 39, 1), (32, 37, 1))
"""The encoder's convolutions on 84x84x9 frames: (in channels, input side, stride)."""
GEMMS = ((256, 39200, 50), (256, 50, 39200), (50, 256, 39200), (256, 1024, 1024), (256, 51, 1024),
         (2048, 2048, 2048))
"""The update's matmuls (the trunk's forward, data and weight gradients, the 1024-wide MLPs) and a
large square sgemm, the machine's GEMM peak."""


def conv_uses(row: dict) -> int:
    """How often an update runs a pass of a layer: two forwards (obs, next_obs), one weight
    gradient, and a data gradient for every layer but the first (the frames need none)."""
    return {"forward": 2, "weight_grad": 1, "data_grad": int(row["layer"] > 1)}[row["pass"]]


def measure(rounds: int = 3, repeats: int = 2, quick: bool = False, progress=None, device: str = "cpu") -> dict:
    """Every variant's seconds per update in this process (its ISA and allocator as set), and,
    under the tuned allocator, the encoder's floor, the roofline and the profile's top rows."""
    glibc = os.environ.get(isa.ALLOCATOR) == "glibc"
    torch.manual_seed(0)
    replay = _replay(3000, 84, 1, device)
    picks = kernel_picks(device)
    learners = variants(device, quick, glibc, {name: p.option for name, p in picks.items()})
    out: dict[str, Any] = {"device": device, "threads": torch.get_num_threads(), "batch": 256,
                           "frames": "84x84x9", "rounds": rounds, "updates_per_round": repeats,
                           "kernel_picks": {name: isa.pick_row(p) for name, p in picks.items()}}
    rates: list[tuple[list[dict], list[dict]]] = []  # the encoder's passes and the matmuls alone, after each round

    def kernels_alone() -> None:
        rates.append((roofline.conv_rates(LAYERS, 256, repeats=1), roofline.gemm_rates(GEMMS, repeats=1)))

    with_roofline = not glibc and device == "cpu"
    times = time_updates(replay, learners, rounds, repeats, progress, kernels_alone if with_roofline else None)
    for name, ts in times.items():
        out[f"{name}_s_per_update_min"] = round(min(ts), 4)
        out[f"{name}_s_per_update_median"] = round(statistics.median(ts), 4)
    if "official_s_per_update_min" in out:
        out["official_over_fp32_min"] = round(out["official_s_per_update_min"] / out["fp32_s_per_update_min"], 2)
        out["official_over_fp32_rounds"] = isa.paired_ratio(times["official"], times["fp32"])
    else:
        out.update(official.missing(official.DRQV2_ENV, "facebookresearch/drqv2"))
    if not with_roofline:
        return out
    if "bf16_autocast" not in learners:
        out["bf16_autocast"] = isa.NO_BF16
    out["fp32_encoder_only_s_per_update"] = round(time_encoder(replay, repeats), 4)
    fp32 = [n for n in learners if n.startswith("fp32") and not n.endswith("official_layout")]
    out["best_fp32_variant"] = min(fp32, key=lambda n: out[f"{n}_s_per_update_min"])
    ours = learners["fp32"][0]
    flops = roofline.count_flops(lambda: ours.update(replay, 2))
    conv = roofline.conv_rates(LAYERS, 256, repeats=2 if quick else 3)
    gemm = roofline.gemm_rates(GEMMS, repeats=2 if quick else 3)
    out["roofline"] = {"conv": conv, "gemm": gemm,
                       "fp32": roofline.limit(flops, conv, gemm, out["fp32_s_per_update_min"], conv_uses)}
    if "official" in learners:
        off = learners["official"][0]
        out["roofline"]["official"] = roofline.limit(roofline.count_flops(lambda: off.update(replay, 2)), conv, gemm,
                                                     out["official_s_per_update_min"], conv_uses)
    out["roofline"]["by_round"] = roofline.by_round(flops, rates, times["fp32"], conv_uses,
                                                    times["official"] if "official" in times else None)
    out["profile_fp32"] = roofline.profile_rows(lambda: ours.update(replay, 4))
    if progress is not None:
        progress("roofline", {k: v for k, v in out["roofline"]["fp32"].items() if not isinstance(v, list)})
        progress("roofline by round", roofline.medians(out["roofline"]["by_round"]))
    return out


def run(device: str = "cpu", papers=None, rounds: int | None = None, repeats: int | None = None,
        quick: bool = False, progress=None) -> dict:
    """Each variant under this machine's own ISA and the AVX2 cap (a child process each, the
    tuned allocator and glibc's), the roofline, and the loop's frames per hour: 3 rounds of 2
    updates, or under ``quick`` 1 of 1, no compiled variant and a 50-step loop; ``rounds`` and
    ``repeats``, where given, hold either way. Without ``papers`` (no simulator), no loop."""
    rounds = rounds if rounds is not None else (1 if quick else 3)
    repeats = repeats if repeats is not None else (1 if quick else 2)
    kwargs = {"rounds": rounds, "repeats": repeats, "quick": quick}
    if device == "cpu":
        out: dict[str, Any] = {"device": device, "isa": isa.measure_each(__name__, kwargs, ("tuned", "glibc"), progress)}
        out["summary"] = isa.summary(out["isa"], "fp32")
    else:
        out = measure(device=device, progress=progress, **kwargs)
    if papers and "drqv2" in papers:
        out["loop"] = loop_frames_per_hour(papers["drqv2"], device, 50 if quick else 200, progress)
        if progress is not None:
            progress("loop", out["loop"])
    return out
