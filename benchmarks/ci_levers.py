"""`replicate bench ci-levers`: what each speed lever buys the pixel papers' ci tiers on this CPU.

Each pixel paper's ci tier is built as CI runs it (its task, arm and resolved settings), on one
torch thread, the share of a run when two runs split CI's two cores. Per lever it times seconds
per update, per collected agent step (env step, render, act) and per evaluation episode:

- ``tier``: the tier's own settings;
- ``shadows on`` / ``shadows off``: the render's shadow pass, the largest cost of a software-GL frame;
- ``bf16``: bf16 autocast (fast only where the CPU has AMX; emulated, and slower, where it has not);
- ``compiled``: the agent's networks under ``torch.compile`` (the first calls, which compile, are
  not timed);
- ``filters 32`` / ``image 48``: the paper's encoder width and the tier's earlier frame size.

Two more figures: the update profile's top rows (torch.profiler, self CPU time per update), and
thread placement, two processes updating at once unpinned against pinned one to a core. The
``projected_tier_s`` of a lever is the plan's updates, agent steps and evaluation episodes at
these rates with ``workers`` runs at once: a projection, not a measurement of the tier
(``.ci/tiers`` prints those).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from typing import Any

import torch

from harness import provenance

PIXEL_PAPERS = ("drqv2", "drq", "rad")


def gated(paper) -> tuple[str, str]:
    """The arm and task the paper's ci tier runs (its first of each: every pixel ci tier has one)."""
    tier = paper.protocol().tiers["ci"]
    return tier.arms[0], tier.tasks[0]
LEVERS: dict[str, dict] = {
    "tier": {}, "shadows on": {"env": {"shadows": True}}, "shadows off": {"env": {"shadows": False}},
    "bf16": {"agent": {"autocast_bf16": True}}, "compiled": {},
    "filters 32": {"agent": {"filters": 32}}, "image 48": {"env": {"image_size": 48}},
}


def _spec(paper, delta: dict, seed_steps: int):
    from harness.runner import RunSpec

    arm, task = gated(paper)
    proto = paper.protocol()
    tier = proto.tiers["ci"]
    s = proto.resolve("ci", arm, task)
    ar = int(s.as_dict()["env"].get("action_repeat", 8))
    # A short seed phase: enough transitions for a batch, not the tier's full random phase. It ends
    # inside the first episode, so the replay draws from the open episode (DrQ-v2's official one
    # draws only from ended episodes and would have nothing yet; a batch costs the same).
    s = s.merged(delta).merged({"run": {"seed_frames": seed_steps * ar, "random_steps": seed_steps,
                                        "replay_open_episode": True}})
    return RunSpec(paper.name, "ci", arm, task, 0, tier.budget, s.as_dict(), "", "", "/tmp/unused", "cpu"), tier


def _same(settings: dict, delta: dict) -> bool:
    """Whether ``delta`` leaves the tier's settings as they are (the lever is the tier itself);
    a key the tier does not set has its config's default."""
    return all(settings.get(sec, {}).get(k, DEFAULTS.get((sec, k), _MISSING)) == v
               for sec, kv in delta.items() for k, v in kv.items())


_MISSING = object()
DEFAULTS = {("env", "shadows"): True, ("env", "image_size"): 84, ("agent", "filters"): 32,
            ("agent", "autocast_bf16"): False}
"""DMCConfig's and the agents' defaults for the keys a lever sets."""


def _compile(agent) -> None:
    for name in ("encoder", "actor", "critic", "critic_target"):
        if isinstance(getattr(agent, name, None), torch.nn.Module):
            setattr(agent, name, torch.compile(getattr(agent, name)))


def time_lever(paper, lever: str, steps: int) -> dict[str, Any]:
    delta = LEVERS[lever]
    spec, _ = _spec(paper, delta, seed_steps=80)
    trainer = paper.build_trainer(spec)
    try:
        if lever == "compiled":
            _compile(trainer.agent)
        while trainer.updates < 4:  # seed phase, then warm-up updates (allocator, oneDNN, compile)
            trainer.step()
        c0, u0 = dict(trainer.cost), trainer.updates
        for _ in range(steps):
            trainer.step()
        c1, updates = trainer.cost, trainer.updates - u0
        trainer.eval_episodes = 1
        t = time.perf_counter()
        trainer.evaluate()
        return {"s_per_update": (c1["update_s"] - c0["update_s"]) / max(updates, 1),
                "s_per_collected_step": (c1["collect_s"] - c0["collect_s"]) / steps,
                "s_per_eval_episode": time.perf_counter() - t}
    finally:
        trainer.close()


def project(paper, rates: dict[str, float], workers: int) -> dict[str, float]:
    """The tier's wall time at ``rates``: its plan's figures, ``workers`` runs at a time."""
    from harness.runner import RunSpec

    arm, task = gated(paper)
    proto = paper.protocol()
    tier = proto.tiers["ci"]
    s = proto.resolve("ci", arm, task).as_dict()
    spec = RunSpec(paper.name, "ci", arm, task, 0, tier.budget, s, "", "", "/tmp/unused", "cpu")
    updates = paper.plan_figures(spec)["updates"]
    steps = tier.budget // int(s["env"].get("action_repeat", 8))
    evals = tier.budget // int(s["run"]["eval_every_frames"]) + 1
    per_run = (updates * rates["s_per_update"] + steps * rates["s_per_collected_step"]
               + evals * int(s["run"]["eval_episodes"]) * rates["s_per_eval_episode"])
    return {"per_run_s": per_run, "tier_s": math.ceil(len(tier.seeds) / workers) * per_run}


def profile_rows(paper, rows: int = 8, updates: int = 10) -> list[dict]:
    from torch.profiler import ProfilerActivity, profile

    spec, _ = _spec(paper, {}, seed_steps=80)
    trainer = paper.build_trainer(spec)
    try:
        while trainer.updates < 4:
            trainer.step()
        step = _update_step(trainer)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for i in range(updates):
                trainer.agent.update(trainer.replay, step + 2 * i)
    finally:
        trainer.close()
    total = sum(e.self_cpu_time_total for e in prof.key_averages())
    top = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)[:rows]
    return [{"op": e.key, "self_ms_per_update": round(e.self_cpu_time_total / 1e3 / updates, 2),
             "share": round(e.self_cpu_time_total / total, 3)} for e in top]


def _update_step(trainer) -> int:
    """An even agent step past the current one: every agent here updates on even steps (DrQ-v2
    only on those, its update_every_steps being 2)."""
    return trainer.agent_steps + trainer.agent_steps % 2


def _placement_worker(paper, cpu: int | None, updates: int, out) -> None:
    from harness.malloc import keep_freed_memory

    keep_freed_memory()
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    torch.set_num_threads(1)
    spec, _ = _spec(paper, {}, seed_steps=80)
    trainer = paper.build_trainer(spec)
    while trainer.updates < 4:
        trainer.step()
    step = _update_step(trainer)
    t = time.perf_counter()
    for i in range(updates):
        trainer.agent.update(trainer.replay, step + 2 * i)
    out.put((time.perf_counter() - t) / updates)
    trainer.close()


def placement(paper, updates: int = 30) -> dict[str, float]:
    """Seconds per update with two such processes at once, unpinned and pinned to cores 0 and 1."""
    ctx = multiprocessing.get_context("spawn")
    out: dict[str, float] = {}
    cpus = sorted(os.sched_getaffinity(0))
    for label, pins in (("unpinned", (None, None)), ("pinned", tuple(cpus[:2]) if len(cpus) > 1 else (None, None))):
        q = ctx.Queue()
        procs = [ctx.Process(target=_placement_worker, args=(paper, c, updates, q)) for c in pins]
        for p in procs:
            p.start()
        times = [q.get() for _ in procs]
        for p in procs:
            p.join()
        out[label] = round(sum(times) / len(times), 4)
    return out


def run(papers=None, steps: int = 40, workers: int = 2, only: str | None = None, quick: bool = False,
        progress=None) -> dict:
    """Each pixel paper's levers at ``steps`` agent steps (``quick``: 16 steps, no profile or
    placement)."""
    if quick:
        steps = 16
    say = progress or (lambda variant, figures: None)
    from harness.malloc import keep_freed_memory

    keep_freed_memory()  # as every run does (harness.runner)
    torch.set_num_threads(1)
    names = [n for n in PIXEL_PAPERS if papers and n in papers and (only is None or n == only)]
    out: dict[str, Any] = {"threads": 1, "cpu": provenance.machine()["cpu"],
                           "bf16_matrix_units": "amx_bf16" in provenance.cpu_flags(), "workers": workers,
                           "steps_per_lever": steps}
    for name in names:
        paper = papers[name]
        tier_settings = paper.protocol().resolve("ci", *gated(paper)).as_dict()
        time_lever(paper, "tier", 8)  # warm-up, not reported: the first trainer of a process is slower
        levers: dict[str, Any] = {}
        for lever, delta in LEVERS.items():
            if lever not in ("tier", "compiled") and _same(tier_settings, delta):
                continue  # the tier already runs this way
            try:
                rates = time_lever(paper, lever, steps)
            except Exception as e:  # noqa: BLE001 - a lever a paper cannot take is a figure too
                levers[lever] = {"not_measured": f"{type(e).__name__}: {e}"[:160]}
                say(f"{name} {lever}", levers[lever])
                continue
            levers[lever] = {k: round(v, 4) for k, v in rates.items()}
            levers[lever]["projected_tier_s"] = round(project(paper, rates, workers)["tier_s"])
            say(f"{name} {lever}", levers[lever])
        out[name] = {"levers": levers, "profile": [] if quick else profile_rows(paper),
                     "placement_s_per_update": placement(paper) if workers > 1 and not quick else {}}
        if out[name]["placement_s_per_update"]:
            say(f"{name} placement", out[name]["placement_s_per_update"])
    return out
