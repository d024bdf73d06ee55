"""The contract every paper's trainer keeps with the runner, one parametrized test per claim over
``replications.PAPERS``: a run interrupted (at an episode boundary) and resumed equals a straight
run, which is also "the same seed twice gives the same evaluations" (a second run in the same
process, all of whose later rows depend on its first half's training), and a finished run is skipped.

Each paper runs its ci tier's gated arm at a toy size (the deltas below); per-paper tests keep the
claims that are the paper's own (its update counts, its extra columns)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

import protocols
from harness.runner import Interrupted, RunSpec, execute
from replications import PAPERS
from tests.helpers import interrupting

# the toy runs update from agent step 100, inside the first 125-step episode, where DrQ-v2's official
# buffer has no ended episode to draw from (protocols/drqv2.toml replay_open_episode = false); these
# tests are about the harness, so they draw from the open episode (tests/harness/test_official_pixel_loop.py
# pins the official rule)
PIXEL = {"env": {"image_size": 24, "action_repeat": 8, "shadow_size": 256, "shadows": False},
         "agent": {"batch_size": 8, "hidden_dim": 16, "feature_dim": 8, "filters": 4},
         "run": {"seed_frames": 800, "eval_every_frames": 1000, "eval_episodes": 1,
                 "checkpoint_every_frames": 1000, "train_log_every_frames": 500, "replay_open_episode": True}}
STATE = {"agent": {"hidden": 16, "batch_size": 16},
         "run": {"seed_frames": 100, "random_steps": 100, "eval_every_frames": 200, "eval_episodes": 1,
                 "checkpoint_every_frames": 200, "train_log_every_frames": 100, "replay_size": 2000}}

# paper -> (arm, task, toy delta, budget, interrupted at: an episode boundary)
CASES = {
    "drqv2": ("drqv2", "cartpole_balance", PIXEL | {"agent": {**PIXEL["agent"], "num_expl_steps": 50}}, 2000, 1000),
    "drq": ("drq", "cartpole_swingup", PIXEL | {"run": {**PIXEL["run"], "random_steps": 50}}, 2000, 1000),
    "rad": ("rad-crop", "cartpole_swingup", PIXEL | {"run": {**PIXEL["run"], "random_steps": 50}}, 2000, 1000),
    "redq": ("redq", "Pendulum-v1", STATE | {"agent": {**STATE["agent"], "utd": 2}}, 400, 200),
    "droq": ("droq", "pendulum", STATE | {"agent": {**STATE["agent"], "utd": 2}}, 400, 200),
    "lidar": ("random", "toy", {"env": {"n_train_drives": 1, "train_frames": [10, 10], "val_frames": 6,
                                        "scan_every": 4},
                                "agent": {"memory": 32, "batch": 4, "learning_starts": 4, "mapper_updates_per_batch": 1},
                                "run": {"eval_every_frames": 20, "checkpoint_every_frames": 20,
                                        "train_log_every_frames": 10}}, 40, 20),
}


def test_every_paper_has_a_contract_case():
    assert sorted(CASES) == sorted(PAPERS)


def _pixel_sizes(paper: str, arm: str, settings: protocols.Settings) -> dict:
    """Crop and translate augmentations need a larger rendering than the 24x24 they train on."""
    if "render_size" not in settings.env:
        return {"agent": {"image_size": 24}} if "image_size" in settings.agent else {}
    canvas = 32 if "translate" in settings.agent.get("augmentations", ()) else 24
    return {"env": {"render_size": 28}, "agent": {"image_size": canvas}}


def spec_for(paper: str, out: Path, cache: Path) -> RunSpec:
    arm, task, delta, budget, _ = CASES[paper]
    proto = PAPERS[paper].protocol()
    s = proto.resolve("ci", arm, task).merged(delta)
    if paper in ("drq", "rad"):
        s = s.merged(_pixel_sizes(paper, arm, s))
    if paper == "lidar":
        s = s.merged({"env": {"cache_dir": str(cache)}})
    settings = s.as_dict()
    run_dir = out / paper / "ci" / arm / task / "seed_0"
    return RunSpec(paper=paper, tier="ci", arm=arm, task=task, seed=0, budget=budget, settings=settings,
                   settings_hash=protocols.settings_hash({"settings": settings}), protocol_sha=proto.sha256,
                   run_dir=str(run_dir), learner=proto.arms[arm].learner)


def evaluations(run_dir: str) -> list[dict]:
    """eval.csv without its timings (seconds differ between runs; nothing else may)."""
    with open(Path(run_dir) / "eval.csv") as f:
        return [{k: v for k, v in r.items() if not k.endswith("_s")} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("lidar_cache")


@pytest.mark.parametrize("paper", sorted(CASES))
def test_trainer_contract(paper, tmp_path, cache):
    build = PAPERS[paper].build_trainer
    a = spec_for(paper, tmp_path / "a", cache)
    assert execute(a, build, quiet=True) == "ok"
    straight = evaluations(a.run_dir)
    assert len(straight) >= 3
    assert json.loads((Path(a.run_dir) / "done.json").read_text())["env_steps"] >= a.budget
    manifest = json.loads((Path(a.run_dir) / "manifest.json").read_text())
    assert "torch" in manifest["versions"] and manifest["settings_hash"] == a.settings_hash

    resumed = spec_for(paper, tmp_path / "resumed", cache)
    with pytest.raises(Interrupted):
        execute(resumed, interrupting(build, CASES[paper][4]), quiet=True)
    assert not (Path(resumed.run_dir) / "done.json").exists()
    assert (Path(resumed.run_dir) / "checkpoint.pt").exists()
    assert evaluations(resumed.run_dir) == straight[:len(evaluations(resumed.run_dir))]  # rows so far kept
    assert execute(resumed, build, quiet=True) == "ok"
    # Resume equals a straight run. This is also the determinism check: the same seed a second time
    # in this process, whose first half's training (before the checkpoint) every later row depends on.
    assert evaluations(resumed.run_dir) == straight

    assert execute(a, build, quiet=True) == "skipped"  # a finished run is skipped
