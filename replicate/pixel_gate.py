"""The pixel papers' per-commit learning gates, on a synthetic pixel task.

    python -m replicate.pixel_gate PAPER [--out DIR] [--workers N]    the gate must read replicated
    python -m replicate.pixel_gate PAPER --lr0 [--out DIR]            ... and not with learning disabled

The pixel papers' own ci gates (DMC from pixels) take an hour a tier on CI's 2 CPU cores, so CI
runs them nightly. This gate runs on every commit: the paper's ci-tier agent, with the changes its
protocol's ``[synthetic_gate]`` table declares, trained from frames on envs/pixel_reach.py for a
few thousand env steps on each of the gate's seeds, through the same runner, run directories and
verdict rule (the report's at-least check) as a tier. Exit 0 when it reads replicated (with
``--lr0``: when it does not), 1 otherwise; a paper with no such gate says so and exits 0, as
the lr=0 control does for a paper with no gate (tests/replicate/test_pixel_gate.py pins which
papers have one).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import protocols
from harness import sweep
from harness.runner import RunSpec, agent_steps_for
from replications import PAPERS, build_trainer
from replicate import lr0_control
from reports import checks as C
from reports import report as rep


def gate_runs(proto: protocols.Protocol, out: str, learning: bool = True,
              seeds: tuple[int, ...] | None = None) -> list[sweep.PlannedRun]:
    """One planned run per gate seed (or per one of ``seeds``, to measure calibration seeds), under
    OUT/PAPER/synthetic[-lr0]/ (learning disabled: the paper's ``LEARNING_DISABLED`` delta, as the
    tiers' lr=0 control applies it)."""
    paper, g = proto.name, proto.synthetic_gate
    resolved = proto.resolve_gate()
    settings = resolved.as_dict() if learning else lr0_control.disabled_settings(paper, resolved, g.budget)
    ar = int(settings["env"].get("action_repeat", 1))
    shash = protocols.settings_hash({"settings": settings, "gate": "synthetic", "learning": learning})
    where = Path(out) / paper / ("synthetic" if learning else "synthetic-lr0")
    runs = []
    for seed in g.seeds if seeds is None else seeds:
        spec = RunSpec(paper=paper, tier="ci", arm=g.arm, task=g.task, seed=int(seed), budget=g.budget,
                       settings=settings, settings_hash=shash, protocol_sha=proto.sha256,
                       run_dir=str(where / g.arm / g.task / f"seed_{seed}"), learner=proto.arms[g.arm].learner)
        fig = PAPERS[paper].plan_figures(spec)
        runs.append(sweep.PlannedRun(spec, g.budget, agent_steps_for(g.budget, ar), ar, int(fig["updates"]),
                                     int(fig["replay_bytes"])))
    return runs


def verdict(proto: protocols.Protocol, gate_dir: Path, seeds: tuple[int, ...] | None = None) -> C.CheckResult:
    """The gate's verdict on the runs under ``gate_dir``, every asked seed accounted for."""
    g = proto.synthetic_gate
    return rep.evaluate_check(g.check(proto.name), rep.collect(gate_dir), {(g.arm, g.task): seeds or g.seeds})


def run_gate(proto: protocols.Protocol, out: str, workers: int, learning: bool,
             seeds: tuple[int, ...] | None = None) -> C.CheckResult:
    g = proto.synthetic_gate
    seeds = seeds or g.seeds
    runs = gate_runs(proto, out, learning, seeds)
    gate_dir = Path(runs[0].spec.run_dir).parents[2]
    rep.record_request(gate_dir, [g.arm], [g.task], seeds, g.budget)  # the report counts seeds that never ran
    fn = lr0_control.evaluate_one if not learning and lr0_control._runs_evaluations_only(runs[0].spec) else None
    sweep.run(runs, build_trainer, "local", workers, quiet=True, fn=fn)
    rep.write(gate_dir)  # report.md for readers: the same check, the same seeds
    res = verdict(proto, gate_dir, seeds)
    row = {"check": g.check(proto.name).id, "learning": learning,
           "verdict": res.verdict, "reason": res.reason, "value": res.value, "ci95": list(res.ci95),
           "seeds": res.seeds}
    (gate_dir / "gate.json").write_text(json.dumps(row, indent=1) + "\n")
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m replicate.pixel_gate", description=__doc__.split("\n\n")[0])
    p.add_argument("paper", choices=sorted(PAPERS))
    p.add_argument("--out", default="ci-runs-gate")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--lr0", action="store_true", help="learning disabled: the gate must not pass")
    p.add_argument("--seeds", type=protocols.parse_seeds, default=None,
                   help="other seeds than the gate's (e.g. 0-9), to measure its calibration seeds")
    a = p.parse_args(argv)
    proto = PAPERS[a.paper].protocol()
    gate = proto.synthetic_gate
    if gate is None:
        print(f"pixel gate: {a.paper} has no [synthetic_gate] in its protocol yet; nothing to run")
        return 0
    res = run_gate(proto, a.out, max(1, a.workers), learning=not a.lr0, seeds=a.seeds)
    name = gate.check(a.paper).id + (" at lr=0" if a.lr0 else "")
    print(f"pixel gate {name}: {res.verdict}: {res.reason}")
    ok = (res.verdict == C.REPLICATED) != a.lr0
    if not ok:
        print(f"pixel gate {name}: " + ("passed with learning disabled" if a.lr0 else "did not read replicated"),
              file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
