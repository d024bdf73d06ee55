"""The figures the settings and plan pins record (tests/data/settings_hashes.json and
plan_figures.json): every resolved run's settings hash, with and without learning, and its plan
figures. ``python -m tests.protocols.pins`` rewrites both records from the code as it is, for a
change that is meant to move them (say which and why in the commit)."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import protocols
from replications import PAPERS

DATA = Path(__file__).resolve().parents[1] / "data"


def settings_hashes() -> dict[str, str]:
    now = {}
    for name, paper in PAPERS.items():
        proto = paper.protocol()
        for tier in proto.tiers:
            for arm in proto.arms:
                for task in proto.tasks:
                    s = proto.resolve(tier, arm, task).as_dict()
                    now[f"{name}/{tier}/{arm}/{task}"] = protocols.settings_hash({"settings": s})
                    s2 = protocols.Settings(**s).merged(paper.learning_disabled).as_dict()
                    if s2["run"].get("seed_frames") == "budget":
                        s2["run"]["seed_frames"] = 123456
                    now[f"{name}/{tier}/{arm}/{task}/lr0@123456"] = protocols.settings_hash(
                        {"settings": s2, "control": "lr0"})
    return now


def plan_figures(out: Path) -> dict[str, list[int]]:
    from harness import sweep

    now = {}
    for paper in PAPERS.values():
        for tier in paper.protocol().tiers:
            _, runs = sweep.plan(paper, tier, str(out), seeds=(0,))
            now.update({r.spec.key: [r.updates, r.replay_bytes, r.agent_steps, r.action_repeat] for r in runs})
    return now


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for name, figures in (("settings_hashes.json", settings_hashes()), ("plan_figures.json", plan_figures(Path(tmp)))):
            (DATA / name).write_text(json.dumps(figures, indent=0, sort_keys=True))
            print(f"{DATA / name}: {len(figures)} entries")


if __name__ == "__main__":
    main()
