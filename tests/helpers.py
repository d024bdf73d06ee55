"""Tiny DrQ-v2 runs: real env, real agent, real runner, at a size that takes seconds."""

from __future__ import annotations

import csv
from pathlib import Path

import protocols
from harness.runner import RunSpec

# the toy runs update from agent step 100, inside the first 125-step episode, where DrQ-v2's official
# buffer has no ended episode to draw from (protocols/drqv2.toml replay_open_episode = false); these
# tests are about the harness, so they draw from the open episode (tests/harness/test_official_pixel_loop.py
# pins the official rule)
TINY = {
    "env": {"image_size": 24, "action_repeat": 8, "shadow_size": 256, "shadows": False},
    "agent": {"batch_size": 16, "hidden_dim": 32, "feature_dim": 16, "num_expl_steps": 50, "filters": 8},
    "run": {"seed_frames": 800, "eval_every_frames": 1000, "eval_episodes": 1, "checkpoint_every_frames": 1000,
            "train_log_every_frames": 500, "replay_open_episode": True},
}


def tiny_spec(out: Path, seed: int = 0, budget: int = 3000, extra: dict | None = None, task="cartpole_balance") -> RunSpec:
    proto = protocols.load_paper("drqv2")
    s = proto.resolve("ci", "drqv2", task).merged(TINY)
    if extra:
        s = s.merged(extra)
    settings = s.as_dict()
    run_dir = out / "drqv2" / "ci" / "drqv2" / task / f"seed_{seed}"
    return RunSpec(paper="drqv2", tier="ci", arm="drqv2", task=task, seed=seed, budget=budget, settings=settings,
                   settings_hash=protocols.settings_hash({"settings": settings}), protocol_sha=proto.sha256,
                   run_dir=str(run_dir))


def eval_rows(run_dir, drop=("wall_s",)):
    with open(Path(run_dir) / "eval.csv") as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def interrupting(build, at_env_steps: int):
    """A trainer builder whose trainer sends itself SIGINT (what Ctrl-C does) once it has
    reached ``at_env_steps``: the runner must checkpoint and raise Interrupted."""
    import os
    import signal

    def build_with_interrupt(spec):
        trainer = build(spec)
        step = trainer.step

        def step_and_maybe_interrupt():
            out = step()
            if trainer.env_steps == at_env_steps:
                os.kill(os.getpid(), signal.SIGINT)
            return out

        trainer.step = step_and_maybe_interrupt
        return trainer

    return build_with_interrupt


def write_run(root, paper: str, tier: str, arm: str, task: str, seed: int, curve, status: str = "ok",
              budget: int | None = None, reached: int | None = None, derived: dict | None = None,
              versions: dict | None = None) -> Path:
    """One run directory in the contract's format (manifest.json, eval.csv, done.json) for a
    synthetic curve of (env_steps, return_mean) pairs, so a report can be tested on a sweep whose
    right answer is known. ``status`` "running" writes no done.json; ``reached`` defaults to the
    last evaluation (a diverged run stops there). ``derived``: a derived arm's record (base_arm,
    delta), as ``protocols.variants.Variant.record`` makes it; ``versions``: the manifest's."""
    import json

    proto = protocols.load_paper(paper)
    resolved = proto.resolve(tier, derived["base_arm"] if derived else arm, task)
    settings = (resolved.merged(derived.get("delta", {})) if derived else resolved).as_dict()
    budget = int(budget if budget is not None else curve[-1][0])
    d = Path(root) / paper / tier / arm / task / f"seed_{seed}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "manifest.json").write_text(json.dumps({
        "paper": paper, "tier": tier, "arm": arm, "task": task, "seed": seed, "budget": budget,
        "action_repeat": int(settings["env"].get("action_repeat", 1)), "settings": settings,
        "git_commit": "test", "versions": versions or {"torch": "x"}, "device_name": "cpu",
        **({"derived": derived} if derived else {})}))
    rows = ["env_steps,agent_steps,updates,return_mean,return_std,episodes,wall_s"]
    rows += [f"{int(f)},{int(f)},{int(f)},{v},1.0,5,{i}" for i, (f, v) in enumerate(curve)]
    (d / "eval.csv").write_text("\n".join(rows) + "\n")
    if status != "running":
        (d / "done.json").write_text(json.dumps({
            "status": status, "reason": "" if status == "ok" else f"{status} (test)", "wall_s": 100.0,
            "env_steps": int(reached if reached is not None else curve[-1][0])}))
    return Path(root) / paper / tier


def flat_curve(final: float, budget: int, every: int) -> list[tuple[int, float]]:
    """A curve that rises linearly to ``final`` at half the budget and stays there."""
    return [(f, round(final * min(1.0, 2 * f / budget), 3)) for f in range(0, budget + 1, every)]


def run_recorded(spec: RunSpec, wrap):
    """One real run of ``spec`` through the runner, its trainer's agent replaced by
    ``wrap(trainer)`` (a recorder): (the trainer, eval.csv's returns by env step)."""
    import replications
    from harness.runner import execute

    held = {}

    def build(s):
        trainer = replications.build_trainer(s)
        trainer.agent = wrap(trainer)
        held["trainer"] = trainer
        return trainer

    assert execute(spec, build, quiet=True) == "ok"
    return held["trainer"], {int(r["env_steps"]): float(r["return_mean"]) for r in eval_rows(spec.run_dir)}
