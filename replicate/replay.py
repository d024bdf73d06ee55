"""`replicate replay RUN_DIR`: a checkpoint's policy played again, its returns printed, its episodes
recorded as one MP4 with ``--out``.

The run is rebuilt from its manifest (the resolved settings, as the run had them) and the
checkpoint's state, and evaluated by the trainer's own ``evaluate``, with the index of the
evaluation made at the checkpoint's frames (a final checkpoint follows its evaluation; any other
precedes the one due there). Evaluation episodes are seeded by (seed, evaluation index, episode),
so on the CPU the returns are the run's eval.csv row at those frames, to the digit. Nothing in the
run directory is written.
"""

from __future__ import annotations

import sys
from pathlib import Path

from replicate.usage import EXIT_OK, Parser, UsageError, resolve_device


def _parser() -> Parser:
    p = Parser(prog="replicate replay",
               description="Play a run's checkpointed policy again: deterministic evaluation episodes seeded as the\n"
                           "run's evaluation at the checkpoint's frames was, so the returns are that eval.csv row's\n"
                           "(on the CPU). --out records every episode into one MP4. Nothing in RUN_DIR is written.",
               examples=["replicate replay runs/drqv2/ci/drqv2/cartpole_swingup/seed_0",
                         "replicate replay RUN_DIR --episodes 3 --out agent.mp4",
                         "replicate replay RUN_DIR --checkpoint RUN_DIR/aside-20261223-101500/checkpoint.pt"])
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (PAPER/TIER/ARM/TASK/seed_S)")
    p.add_argument("--checkpoint", help="the checkpoint to play (default: RUN_DIR/checkpoint.pt); it must be this run's")
    p.add_argument("--episodes", type=int, help="episodes to play (default: the run's eval_episodes)")
    p.add_argument("--out", metavar="FILE.mp4", help="record the episodes, one after another, into this MP4")
    p.add_argument("--device", default="cpu", help="cpu (default: exact returns), auto or cuda[:i]")
    return p


def _spec(run_dir: Path, device: str):
    """The run's RunSpec from its manifest (UsageError: not a run directory)."""
    from harness import records
    from harness.runner import RunSpec
    from replications import NAMES

    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: no such directory")
    try:
        m = records.read_manifest(run_dir)
    except records.Damaged as e:
        raise UsageError(f"{run_dir}: {e}") from None
    if m is None:
        raise UsageError(f"{run_dir}: not a run directory (no manifest.json; expected PAPER/TIER/ARM/TASK/seed_S)")
    if m["paper"] not in NAMES:
        raise UsageError(f"{run_dir}: manifest names an unknown paper {m['paper']!r}")
    return RunSpec(paper=m["paper"], tier=m["tier"], arm=m["arm"], task=m["task"], seed=int(m["seed"]),
                   budget=int(m["budget"]), settings=m["settings"], settings_hash=m.get("settings_hash", ""),
                   protocol_sha=m.get("protocol_sha256", ""), run_dir=str(run_dir), device=device,
                   learner=m.get("learner"), derived=m.get("derived"))


def main(argv: list[str]) -> int:
    a = _parser().parse_args(argv)
    if a.episodes is not None and not 1 <= a.episodes <= 1000:
        raise UsageError(f"--episodes {a.episodes}: expected 1 to 1000")
    out = Path(a.out) if a.out else None
    if out is not None and out.suffix.lower() != ".mp4":
        raise UsageError(f"--out {a.out}: expected a FILE.mp4")
    if out is not None and not out.parent.is_dir():
        raise UsageError(f"--out {a.out}: no such directory {out.parent}")
    run_dir = Path(a.run_dir)
    device = resolve_device(a.device)
    spec = _spec(run_dir, device)
    ckpt_path = Path(a.checkpoint) if a.checkpoint else run_dir / "checkpoint.pt"
    if not ckpt_path.is_file():
        raise UsageError(f"{ckpt_path}: no checkpoint" + ("" if a.checkpoint else " in this run directory (the run "
                                                            "never reached one; --checkpoint names another)"))
    from harness import video

    if out is not None:
        why = video.refusal(spec) or video.missing_encoder()
        if why:
            raise UsageError(f"--out: {why}")
    from envs.gl import select_backend

    try:
        select_backend()
    except Exception:  # noqa: BLE001 - a state task needs no GL; a pixel one says so when built
        pass
    from harness import checkpoint as ckpt
    from harness import evaluation
    from harness.runner import identity
    from replications import PAPERS

    try:
        saved = ckpt.load(ckpt_path, identity(spec))
    except ckpt.CorruptCheckpoint as e:
        raise UsageError(str(e)) from None
    trainer = PAPERS[spec.paper].build_trainer(spec)
    try:
        try:
            trainer.load_state_dict(saved["trainer"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as e:
            raise UsageError(f"{ckpt_path}: trainer state does not fit this run ({type(e).__name__}: "
                             f"{str(e)[:100]})") from None
        return _play(spec, trainer, saved, a.episodes, out, run_dir, evaluation, video)
    finally:
        trainer.close()


def _play(spec, trainer, saved, episodes, out, run_dir, evaluation, video) -> int:
    from harness import records

    last = (saved.get("runner") or {}).get("last_eval") or {}
    at = int(trainer.env_steps)
    evaluated_here = int(last.get("env_steps", -1)) == at
    if hasattr(trainer, "evaluations"):
        # the evaluation made at these frames: a final checkpoint follows it, any other precedes it
        trainer.evaluations = max(0, int(trainer.evaluations) - (1 if evaluated_here else 0))
    if episodes is not None:
        if hasattr(trainer, "eval_episodes"):
            trainer.eval_episodes = episodes
        elif hasattr(getattr(trainer, "cfg", None), "eval_episodes"):
            import dataclasses

            trainer.cfg = dataclasses.replace(trainer.cfg, eval_episodes=episodes)
        else:
            raise UsageError(f"--episodes: {spec.paper}'s trainer sets its own evaluation episodes")
    print(f"{spec.key}: replaying the checkpoint at {at} frames ({trainer.agent_steps} agent steps, "
          f"{trainer.updates} updates)", flush=True)
    if getattr(trainer, "episode_seeds", "each") != "each":
        print("  note: this protocol's evaluation episodes continue the env's own stream (not seeded one by one), "
              "so these are not the run's episodes", flush=True)

    def tell(ep, ret, n):
        print(f"  episode {ep}: return {ret:.6g} ({n} agent steps)", flush=True)

    with evaluation.watching(tell), video.recording(out, episodes=None) as rec:
        row = trainer.evaluate()
    print(f"return_mean {row['return_mean']:.6g}, return_std {row['return_std']:.6g} over {row['episodes']} episode(s)")
    try:
        rows = records.read_rows(run_dir / "eval.csv")
    except records.Damaged:
        rows = []
    same = [r for r in rows if int(float(r["env_steps"])) == at]
    if same:
        print(f"the run's evaluation at {at} frames: return_mean {same[-1]['return_mean']}, "
              f"over {same[-1]['episodes']} episode(s)")
    if rec is not None and rec.written is not None:
        print(f"video: {rec.written}")
    elif out is not None:
        print(f"replicate: warning: no frame could be drawn for {spec.task}; no video written", file=sys.stderr)
    return EXIT_OK
