"""From (paper, tier, overrides) to a list of runs, their plan figures, and their execution."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import protocols
from harness import locks, settable
from harness.backends import Job, Resources, finished, run_jobs
from harness.paper import Paper
from harness.progress import SweepProgress
from harness.runner import RunError, RunSpec, agent_steps_for, execute
from harness.trainer import Trainer
from protocols import parse_budget  # noqa: F401  (the CLI's and tests' name for it)
from protocols.variants import format_value

def format_steps(n: int) -> str:
    for unit, size in (("M", 1_000_000), ("k", 1_000)):
        if n >= size:
            return f"{n / size:.4g}{unit}"
    return str(n)


MAX_RUNS = 10_000
"""Runs one sweep may plan (its plan prints within seconds)."""
MAX_EVALUATIONS = 10_000
"""Evaluations one run may take (the shipped protocols' most is about 3000: humanoid's 30M
frames every 10k), so ``run.eval_every_frames`` cannot turn a run into an evaluation loop."""


def _check_evaluations(spec: RunSpec) -> None:
    every = protocols.RunSettings.of(spec.settings).eval_every_frames
    n = spec.budget // every + 1
    if n > MAX_EVALUATIONS:
        raise ValueError(f"run.eval_every_frames = {every} makes {n} evaluations in a budget of {spec.budget} env "
                         f"steps; at most {MAX_EVALUATIONS} per run (raise eval_every_frames)")


@dataclass(frozen=True)
class PlannedRun:
    spec: RunSpec
    env_steps: int
    agent_steps: int
    action_repeat: int
    updates: int
    replay_bytes: int
    network_bytes: int = 0
    """The networks' memory while training (parameters, gradients, optimizer state, a batch's
    activations), where the paper's plan figures give it."""


def plan(paper: Paper, tier: str, out: str, budget: int | None = None, arms: list[str] | None = None,
         tasks: list[str] | None = None, seeds: tuple[int, ...] | None = None,
         device: str = "cpu", variant=None) -> tuple[protocols.Protocol, list[PlannedRun]]:
    """Every run of ``paper``'s ``tier`` (or the arms, tasks and seeds asked for), resolved and
    sized; RunError names the first bad name or a run its paper refuses. With a ``variant``
    (``protocols.variants.Variant``), each arm's derived arm follows it, the delta applied last."""
    proto = paper.protocol()
    check_names(proto, tier, arms, tasks)
    t = proto.tiers[tier]
    n = len(arms or t.arms) * len(tasks or t.tasks) * len(seeds if seeds is not None else t.seeds)
    if n > MAX_RUNS:
        raise RunError(f"{n} runs asked for ({len(arms or t.arms)} arm(s) x {len(tasks or t.tasks)} task(s) x "
                       f"{len(seeds if seeds is not None else t.seeds)} seed(s)); one sweep plans at most {MAX_RUNS}")
    runs = []
    base_specs: dict[tuple[str, str], RunSpec] = {}  # (base arm, task) -> a base run, for the no-op check
    arm_list = [(a, a, None) for a in arms or t.arms]
    if variant is not None:
        arm_list = [x for a, _, _ in arm_list for x in ((a, a, None), (variant.arm(a), a, variant))]
    for arm, base, var in arm_list:
        for task in tasks or t.tasks:
            resolved = proto.resolve(tier, base, task)
            settings = (resolved.merged(var.delta) if var else resolved).as_dict()
            b = budget if budget is not None else proto.budget(tier, task)
            figures = None  # a run's cost does not depend on its seed: asked once per arm and task
            for seed in seeds if seeds is not None else t.seeds:
                run_dir = Path(out) / paper.name / tier / arm / task / f"seed_{seed}"
                spec = RunSpec(paper=paper.name, tier=tier, arm=arm, task=task, seed=int(seed), budget=int(b),
                               settings=settings, settings_hash=protocols.settings_hash({"settings": settings}),
                               protocol_sha=proto.sha256, run_dir=str(run_dir.resolve()), device=device,
                               learner=proto.arms[base].learner, derived=var.record(base) if var else None)
                try:
                    _check_evaluations(spec)
                    figures = figures or paper.plan_figures(spec)  # refuses an action repeat out of range
                    ar = int(settings["env"].get("action_repeat", 1))
                    if ar < 1:
                        raise ValueError(f"env.action_repeat: {ar} is outside the allowed range [1, 1000]")
                    steps = agent_steps_for(spec.budget, ar)
                except ValueError as e:
                    if var:
                        raise RunError(f"{'; '.join(var.source)}: {e} (run {spec.key})") from None
                    raise RunError(f"{spec.key}: {e}") from None
                runs.append(PlannedRun(spec, spec.budget, steps, ar, figures["updates"], figures["replay_bytes"],
                                       int(figures.get("network_bytes", 0))))
                if var is None:
                    base_specs.setdefault((arm, task), spec)
    if variant is not None:
        _refuse_no_op(paper, variant, list(base_specs.values()))
    return proto, runs


def _refuse_no_op(paper: Paper, variant, bases: list[RunSpec]) -> None:
    """RunError for a changed key whose value is already every planned base run's: a derived arm
    of it would repeat the base arm's runs under another name."""
    for section, table in variant.delta.items():
        for key, value in table.items():
            seen = [(b, settable.base_value(paper, b, section, key)) for b in bases]
            if not seen or not all(known and settable.same_value(v, value) for _, (known, v) in seen):
                continue
            arms = ", ".join(dict.fromkeys(b.arm for b, _ in seen))
            where = next((src for src in reversed(variant.source) if src.startswith(f"--set {section}.{key}=")),
                         "; ".join(variant.source))
            raise RunError(f"{where}: {section}.{key} is already {format_value(seen[0][1][1])} in {arms} (the base value); "
                           "a derived arm would repeat the base arm's runs")


def check_names(proto: protocols.Protocol, tier: str, arms: list[str] | None, tasks: list[str] | None) -> None:
    if tier not in proto.tiers:
        raise RunError(f"{proto.name} has no tier {tier!r} (tiers: {', '.join(proto.tiers)})")
    for a in arms or []:
        if a not in proto.arms:
            raise RunError(f"unknown arm {a!r} for {proto.name} (arms: {', '.join(proto.arms)})")
    for x in tasks or []:
        if x not in proto.tasks:
            raise RunError(f"unknown task {x!r} for {proto.name} (tasks: {', '.join(proto.tasks)})")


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
    """Refuse a plan whose concurrent replays and networks would not fit, with the numbers."""
    if not runs:
        return
    biggest = sorted(runs, key=lambda r: r.replay_bytes + r.network_bytes, reverse=True)[:max(1, workers)]
    replay = sum(r.replay_bytes for r in biggest)
    nets = sum(r.network_bytes for r in biggest)
    have, what = available_memory(device)
    if replay + nets > MEMORY_FRACTION * have:
        lower = "the network sizes (agent.hidden, ...)" if nets > replay else "the budget or replay_size"
        raise RunError(f"replay would need {replay / 2**30:.1f} GiB and the networks {nets / 2**30:.1f} GiB for "
                       f"{len(biggest)} concurrent run(s) but {what} is {have / 2**30:.1f} GiB (limit "
                       f"{MEMORY_FRACTION:.0%}); lower --workers or {lower}")


PLAN_LINES = 12
"""Plans of at most this many runs list every run; larger ones a table by arm and task (``detail``)."""


def print_plan(proto, runs: list[PlannedRun], file=None, detail: bool | None = None) -> None:
    """The plan's head line, then every run (``detail``, or a plan of at most PLAN_LINES runs) or
    one row per (arm, task) with its seeds."""
    file = file or sys.stdout
    total_env = sum(r.env_steps for r in runs)
    total_agent = sum(r.agent_steps for r in runs)
    print(f"{proto.name}: {len(runs)} run(s); {format_steps(total_env)} env steps (frames), "
          f"{format_steps(total_agent)} agent steps in all", file=file)
    if detail or (detail is None and len(runs) <= PLAN_LINES):
        for r in runs:
            print(f"  {r.spec.key}: {format_steps(r.env_steps)} env steps = {format_steps(r.agent_steps)} agent "
                  f"steps x action repeat {r.action_repeat}; {format_steps(r.updates)} updates; replay "
                  f"{r.replay_bytes / 2**20:.0f} MiB", file=file)
        return
    groups: dict[tuple[str, str], list[PlannedRun]] = {}
    for r in runs:
        groups.setdefault((r.spec.arm, r.spec.task), []).append(r)
    rows = [("arm", "task", "seeds", "env steps", "agent steps", "repeat", "updates", "replay")]
    for (arm, task), rs in groups.items():
        r = rs[0]
        rows.append((arm, task, _seed_text([x.spec.seed for x in rs]), format_steps(r.env_steps),
                     format_steps(r.agent_steps), str(r.action_repeat), format_steps(r.updates),
                     f"{r.replay_bytes / 2**20:.0f} MiB"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip(), file=file)
    print(f"  ({len(groups)} arm x task rows, seeds per row; --plan-detail lists every run)", file=file)


def _seed_text(seeds: list[int]) -> str:
    s = sorted(seeds)
    if s == list(range(s[0], s[-1] + 1)) and len(s) > 2:
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))


def execute_one(build_trainer: Callable[[RunSpec], Trainer], job: Job) -> str:
    """Run one backends.Job carrying a RunSpec. Module-level, and bound to a module-level
    ``build_trainer`` with functools.partial, so every backend can pickle it."""
    spec = RunSpec(**job.payload["spec"])
    return execute(spec, build_trainer, quiet=job.payload.get("quiet", False))


def default_workers() -> int:
    return 1 if (os.cpu_count() or 1) <= 2 else 2


def resources(r: PlannedRun) -> Resources:
    """What a scheduler must reserve for one run: its replay plus room for nets and env,
    a GPU when it trains on one, and a wall-time limit (a preempted run resumes anyway)."""
    gpu = r.spec.device.startswith("cuda")
    return Resources(gpus=1.0 if gpu else 0.0, cpus=4 if gpu else 2,
                     mem_gb=round(r.replay_bytes / 2**30 * 1.25 + 4, 1), time_min=24 * 60)


def run(runs: list[PlannedRun], build_trainer: Callable[[RunSpec], Trainer] | None = None, backend: str = "local",
        workers: int = 1, quiet: bool = False, options=None, fn=None) -> dict[str, str]:
    """Execute the planned runs on a backend; returns key -> status (ok, diverged, failed).
    Each run's trainer comes from ``build_trainer`` (a paper's, module-level); ``fn``: a
    module-level function of one Job in its place (the lr=0 control's)."""
    if fn is None:
        if build_trainer is None:
            raise ValueError("sweep.run needs build_trainer or fn")
        fn = functools.partial(execute_one, build_trainer)
    jobs = [Job(key=r.spec.key, run_dir=r.spec.run_dir,
                payload={"spec": asdict(r.spec), "quiet": quiet or workers > 1}, resources=resources(r))
            for r in runs]
    before = {job.key for job in jobs if finished(job.run_dir)}
    line = SweepProgress(len(jobs), quiet=quiet)

    def on_done(job, status):
        line.run_done(job.key, status, skipped=job.key in before or status == "skipped")
        locks.check(Path(job.run_dir).parents[2] / locks.LOCK_NAME)  # the sweep's: still this process's

    return run_jobs(jobs, fn, backend=backend, workers=workers, options=options, on_done=on_done)
