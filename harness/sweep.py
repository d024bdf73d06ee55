"""From (paper, tier, overrides) to a list of runs, their plan figures, and their execution."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import protocols
from protocols import parse_budget  # noqa: F401  (the CLI's and tests' name for it)
from replications import registry
from harness.runner import RunError, RunSpec, agent_steps_for

def format_steps(n: int) -> str:
    for unit, size in (("M", 1_000_000), ("k", 1_000)):
        if n >= size:
            return f"{n / size:.4g}{unit}"
    return str(n)


@dataclass(frozen=True)
class PlannedRun:
    spec: RunSpec
    env_steps: int
    agent_steps: int
    action_repeat: int
    updates: int
    replay_bytes: int


def plan(paper: str, tier: str, out: str, budget: int | None = None, arms: list[str] | None = None,
         tasks: list[str] | None = None, seeds: tuple[int, ...] | None = None,
         device: str = "cpu") -> tuple[protocols.Protocol, list[PlannedRun]]:
    if paper not in registry.PAPERS:
        raise RunError(f"unknown paper {paper!r} (known: {', '.join(sorted(registry.PAPERS))})")
    proto = protocols.load_paper(paper)
    if tier not in proto.tiers:
        raise RunError(f"{paper} has no tier {tier!r} (tiers: {', '.join(proto.tiers)})")
    t = proto.tiers[tier]
    for a in arms or []:
        if a not in proto.arms:
            raise RunError(f"unknown arm {a!r} for {paper} (arms: {', '.join(proto.arms)})")
    for x in tasks or []:
        if x not in proto.tasks:
            raise RunError(f"unknown task {x!r} for {paper} (tasks: {', '.join(proto.tasks)})")
    mod = registry.module(paper)
    runs = []
    for arm in arms or t.arms:
        for task in tasks or t.tasks:
            settings = proto.resolve(tier, arm, task).as_dict()
            b = budget if budget is not None else proto.budget(tier, task)
            for seed in seeds if seeds is not None else t.seeds:
                run_dir = Path(out) / paper / tier / arm / task / f"seed_{seed}"
                spec = RunSpec(paper=paper, tier=tier, arm=arm, task=task, seed=int(seed), budget=int(b),
                               settings=settings, settings_hash=protocols.settings_hash({"settings": settings}),
                               protocol_sha=proto.sha256, run_dir=str(run_dir.resolve()), device=device,
                               learner=proto.arms[arm].learner)
                ar = int(settings["env"].get("action_repeat", 1))
                steps = agent_steps_for(spec.budget, ar)
                try:
                    figures = mod.plan_figures(spec)
                except ValueError as e:
                    raise RunError(f"{spec.key}: {e}") from None
                runs.append(PlannedRun(spec, spec.budget, steps, ar, figures["updates"], figures["replay_bytes"]))
    return proto, runs


def available_memory(device: str) -> tuple[int, str]:
    if device.startswith("cuda"):
        import torch

        if torch.cuda.is_available():
            free, _ = torch.cuda.mem_get_info(torch.device(device))
            return int(free), "GPU memory free"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024, "RAM available"
    except OSError:
        pass
    import psutil

    return int(psutil.virtual_memory().available), "RAM available"


MEMORY_FRACTION = 0.8  # leave room for the networks, the env and the OS


def check_memory(runs: list[PlannedRun], workers: int, device: str) -> None:
    """Refuse a plan whose concurrent replays would not fit, with the numbers."""
    if not runs:
        return
    biggest = sorted((r.replay_bytes for r in runs), reverse=True)[:max(1, workers)]
    need = sum(biggest)
    have, what = available_memory(device)
    if need > MEMORY_FRACTION * have:
        raise RunError(f"replay would need {need / 2**30:.1f} GiB for {len(biggest)} concurrent run(s) but "
                       f"{what} is {have / 2**30:.1f} GiB (limit {MEMORY_FRACTION:.0%}); lower --workers, the "
                       "budget or replay_size")


def print_plan(proto, runs: list[PlannedRun], file=None) -> None:
    file = file or sys.stdout
    total_env = sum(r.env_steps for r in runs)
    total_agent = sum(r.agent_steps for r in runs)
    print(f"{proto.name}: {len(runs)} run(s); {format_steps(total_env)} env steps (frames), "
          f"{format_steps(total_agent)} agent steps in all", file=file)
    for r in runs:
        print(f"  {r.spec.key}: {format_steps(r.env_steps)} env steps = {format_steps(r.agent_steps)} agent "
              f"steps x action repeat {r.action_repeat}; {format_steps(r.updates)} updates; replay "
              f"{r.replay_bytes / 2**20:.0f} MiB", file=file)


def execute_one(job) -> str:
    """Module-level so every backend can pickle it: run one backends.Job carrying a RunSpec."""
    from harness.runner import execute

    spec = RunSpec(**job.payload["spec"])
    return execute(spec, registry.build_trainer, quiet=job.payload.get("quiet", False))


def default_workers() -> int:
    return 1 if (os.cpu_count() or 1) <= 2 else 2


def resources(r: PlannedRun):
    """What a scheduler must reserve for one run: its replay plus room for nets and env,
    a GPU when it trains on one, and a wall-time limit (a preempted run resumes anyway)."""
    from harness.backends import Resources

    gpu = r.spec.device.startswith("cuda")
    return Resources(gpus=1.0 if gpu else 0.0, cpus=4 if gpu else 2,
                     mem_gb=round(r.replay_bytes / 2**30 * 1.25 + 4, 1), time_min=24 * 60)


def run(runs: list[PlannedRun], backend: str = "local", workers: int = 1, quiet: bool = False,
        options=None, fn=None) -> dict[str, str]:
    """Execute the planned runs on a backend; returns key -> status (ok, diverged, failed).
    ``fn``: a module-level function of one Job in place of ``execute_one`` (the lr=0 control's)."""
    from dataclasses import asdict

    from harness.backends import Job, run_jobs

    jobs = [Job(key=r.spec.key, run_dir=r.spec.run_dir,
                payload={"spec": asdict(r.spec), "quiet": quiet or workers > 1}, resources=resources(r))
            for r in runs]
    done = [0]

    def on_done(job, status):
        done[0] += 1
        if not quiet:
            print(f"[{done[0]}/{len(jobs)}] {job.key}: {status}", file=sys.stderr, flush=True)

    return run_jobs(jobs, fn or execute_one, backend=backend, workers=workers, options=options, on_done=on_done)
