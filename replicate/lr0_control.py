"""The learning-disabled control: every check must be able to fail.

    python -m replicate.lr0_control PAPER [--out DIR]      run the ci tier at lr 0: its gates must not pass
    python -m replicate.lr0_control PAPER --gates DIR      the ci tier under DIR: its gates must pass

A ci gate passes only when its verdict is *replicated* (its whole interval at or above the
threshold). The control runs the paper's `ci` tier with learning disabled (learning rate 0: the
networks never change) into a separate directory, writes its report, and exits 0 only if no
required check passes there (each reads not replicated, or inconclusive: it says which), so the
gates really do tell a learning agent from an untrained one. ``--gates`` is the other half: on
the real ci tier every required gate must read replicated, or CI is red (an inconclusive gate
has not shown learning). Each paper module states its ``LEARNING_DISABLED`` settings delta. Where
the learning rate is 0, gradient steps cannot change the policy, so a module may also skip them
(``seed_frames`` = budget) to make the control cost little more than the evaluations.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import protocols
from protocols.settings import RunSettings
from harness import runner, sweep
from replications import PAPERS, build_trainer
from reports import report as rep


def control_runs(paper: str, out: str, seeds: tuple[int, ...] | None = None) -> list[sweep.PlannedRun]:
    """The ci tier's runs of the arms its required gates read, with learning disabled (on
    ``seeds`` instead of the tier's when measuring a gate's calibration seeds)."""
    proto, runs = sweep.plan(PAPERS[paper], "ci", out, seeds=seeds)
    gated = {a for c in proto.checks if c.required and "ci" in c.tiers for a in (c.arm, c.other_arm) if a}
    planned = []
    for r in runs:
        if r.spec.arm not in gated:
            continue
        settings = disabled_settings(paper, protocols.Settings(**r.spec.settings), r.spec.budget)
        spec = replace(r.spec, settings=settings,
                       settings_hash=protocols.settings_hash({"settings": settings, "control": "lr0"}))
        planned.append(replace(r, spec=spec))
    return planned


def disabled_settings(paper: str, settings: protocols.Settings, budget: int) -> dict:
    """``settings`` with the paper's ``LEARNING_DISABLED`` delta, ``seed_frames = "budget"`` made
    the run's budget (no gradient step at all)."""
    out = settings.merged(PAPERS[paper].learning_disabled).as_dict()
    if out["run"].get("seed_frames") == "budget":
        out["run"]["seed_frames"] = budget
    return out


def evaluation_frames(budget: int, every: int, action_repeat: int) -> list[int]:
    """The env steps at which the runner evaluates: first at 0, then at the first agent step past
    each multiple of ``every``, and once more at the end if the last was earlier."""
    frames, next_eval, steps = [], 0, 0
    while steps < budget:
        if steps >= next_eval:
            frames.append(steps)
            next_eval += every
        steps += action_repeat
    if not frames or frames[-1] < steps:
        frames.append(steps)
    return frames


def gate_frames(spec, frames: list[int]) -> list[int]:
    """The evaluations of ``frames`` that the ci checks reading ``spec``'s arm and task use (every
    one for a check that is not read at named frames, such as steps to threshold), and the last.
    An untouched agent's evaluation depends only on its index, so the others would be identical
    work that no check reads."""
    checks = [c for c in PAPERS[spec.paper].protocol().checks
              if "ci" in c.tiers and c.task == spec.task and spec.arm in (c.arm, c.other_arm)]
    keep = {frames[-1]}
    for c in checks:
        if not protocols.reads_frames(c.metric, c.kind):
            return frames
        start, at = protocols.metric_span(c.metric)
        if start is None:
            keep.add(min(frames, key=lambda f: (abs(f - at), f)))  # the report's nearest evaluation
        else:
            keep.update(f for f in frames if start <= f <= at)
    return [f for f in frames if f in keep]


def evaluate_untouched(spec, quiet: bool = True) -> str:
    """A learning-disabled run, evaluations only (``_runs_evaluations_only`` says where that is
    exact): the agent never changes, and evaluation runs on its own env seeded by the evaluation
    (off-policy: its index; lidar: the validation seed), so the budget's training steps cannot
    change one evaluation. Writes the run directory the runner would (manifest, eval.csv,
    done.json) with the evaluations the ci checks read (``gate_frames``), for the cost of those
    evaluations; ``test_lr0_control`` pins them equal to a full run's."""
    run_dir = Path(spec.run_dir)
    done = runner.read_done(run_dir)
    if done is not None and done.get("status") == "ok":
        return "skipped"
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in ("eval.csv", "train.csv", "done.json"):
        (run_dir / name).unlink(missing_ok=True)
    trainer = build_trainer(spec)
    ar = trainer.action_repeat
    runner.write_manifest(spec, run_dir, ar)
    log = runner.CsvLog(run_dir / "eval.csv", runner.EVAL_COLUMNS)
    t0 = time.time()
    frames = evaluation_frames(spec.budget, RunSettings.of(spec.settings).eval_every_frames, ar)
    needed = set(gate_frames(spec, frames))
    for i, f in enumerate(frames):
        if f not in needed:
            continue
        trainer.env_steps, trainer.agent_steps, trainer.evaluations = f, f // ar, i
        log.write({"env_steps": f, "agent_steps": f // ar, "updates": 0, **trainer.evaluate(),
                   "wall_s": time.time() - t0})
    log.close()
    trainer.close()
    runner.write_json_atomic(run_dir / "done.json", {
        "status": "ok", "reason": "", "wall_s": time.time() - t0, "env_steps": frames[-1],
        "agent_steps": frames[-1] // ar, "updates": 0, "action_repeat": ar,
        "control": "evaluations only (learning disabled; collection cannot change them)"})
    if not quiet:
        print(f"{spec.key}: control evaluated {len(needed)} of {len(frames)} times", file=sys.stderr)
    return "ok"


def evaluate_one(job) -> str:
    """Module-level, so the local pool can run it: one control Job, evaluations only."""
    return evaluate_untouched(runner.RunSpec(**job.payload["spec"]))


def _runs_evaluations_only(spec) -> bool:
    """Whether a control run may skip training because nothing training does can change an
    evaluation (``Trainer.trains_anything``: an off-policy trainer with no gradient step before the
    budget; the lidar trainer with its mapper at lr 0 and a planner that does not learn)."""
    trainer = build_trainer(spec)
    try:
        return not trainer.trains_anything(spec.budget)
    finally:
        trainer.close()


def run_control(paper: str, out: str, workers: int = 1, seeds: tuple[int, ...] | None = None) -> Path:
    """Run the control's runs (evaluations only where that is exact) and write its report."""
    runs = control_runs(paper, out, seeds)
    fast = bool(runs) and _runs_evaluations_only(runs[0].spec)
    sweep.run(runs, build_trainer, "local", workers, quiet=True, fn=evaluate_one if fast else None)
    tier_dir = Path(out) / paper / "ci"
    rep.write(tier_dir)
    return tier_dir


def has_required_gate(paper: str) -> bool:
    return any(c.required and "ci" in c.tiers for c in PAPERS[paper].protocol().checks)


def gates_pass(tier_dir: Path) -> int:
    """Exit status for ``--gates``: 0 when every required ci check under ``tier_dir`` replicated."""
    report = json.loads((tier_dir / "report.json").read_text())
    required = [c for c in report["checks"] if c["required"]]
    for c in required:
        print(f"ci gate {c['id']}: {c['verdict']}: {c['reason']}")
    short = [c for c in required if c["verdict"] != "replicated"]
    if short or not required:
        print(f"ci gates: {len(short)} of {len(required)} required check(s) did not pass (replicated)", file=sys.stderr)
        return 1
    print(f"ci gates: all {len(required)} required ci check(s) replicated")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m replicate.lr0_control")
    p.add_argument("paper")
    p.add_argument("--out", default="ci-runs-lr0")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--gates", metavar="DIR", help="check the finished ci tier under DIR instead: its gates must pass")
    p.add_argument("--seeds", type=protocols.parse_seeds, default=None,
                   help="other seeds than the tier's (e.g. 0-9), to measure a gate's calibration seeds")
    a = p.parse_args(argv)
    if not has_required_gate(a.paper):
        print(f"lr=0 control: {a.paper}'s ci tier has no required gate yet; nothing to show failing")
        return 0
    if a.gates:
        return gates_pass(Path(a.gates) / a.paper / "ci")
    tier_dir = run_control(a.paper, a.out, a.workers, a.seeds)
    report = json.loads((tier_dir / "report.json").read_text())
    required = [c for c in report["checks"] if c["required"]]
    passed = [c for c in required if c["verdict"] == "replicated"]
    for c in required:
        print(f"lr=0 control {c['id']}: {c['verdict']}: {c['reason']}")
    if passed:
        print(f"lr=0 control: {len(passed)} required check(s) passed with learning disabled", file=sys.stderr)
        return 1
    decided = sum(c["verdict"] == "not_replicated" for c in required)
    print(f"lr=0 control: none of {len(required)} required ci check(s) passes with learning disabled, as it must "
          f"({decided} not replicated, {len(required) - decided} inconclusive)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
