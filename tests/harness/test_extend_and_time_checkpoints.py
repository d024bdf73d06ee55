"""A larger --budget continues a finished run to what a run made at that budget from the start
gives (recorded in the manifest); checkpoints come by time as well as by frames, at episode
boundaries, without changing any protocol's settings hash."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

import protocols
from harness.runner import RunError, execute, prepare
from protocols.settings import RunSettings
from tests.harness import fault_toy
from tests.harness.fault_toy import toy_spec


def rows(run_dir) -> list[dict]:
    with open(Path(run_dir) / "eval.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def train_rows(run_dir) -> list[dict]:
    keep = ("env_steps", "agent_steps", "updates", "episodes", "loss")
    with open(Path(run_dir) / "train.csv") as f:
        return [{k: r[k] for k in keep} for r in csv.DictReader(f)]


@pytest.mark.parametrize("first,then", [(25, 70), (28, 70), (40, 70), (70, 140), (14, 21)])
def test_a_larger_budget_continues_a_finished_run_to_the_straight_runs_result(first, then, tmp_path):
    """25: final off both schedules; 28: at an episode boundary, off the eval schedule (its
    checkpoint is taken before the extra evaluation); 40: on the eval schedule mid-episode;
    70: both (the final checkpoint follows the final evaluation)."""
    straight, run = tmp_path / "straight", tmp_path / "run"
    assert execute(toy_spec(straight, then), fault_toy.build, quiet=True) == "ok"
    assert execute(toy_spec(run, first), fault_toy.build, quiet=True) == "ok"
    before = json.loads((run / "done.json").read_text())
    assert before["env_steps"] == first
    assert execute(toy_spec(run, first), fault_toy.build, quiet=True) == "skipped"
    assert execute(toy_spec(run, then), fault_toy.build, quiet=True) == "ok"
    assert rows(run) == rows(straight)
    assert train_rows(run) == train_rows(straight)
    done = json.loads((run / "done.json").read_text())
    assert done["env_steps"] == then and done["final_eval"]["return_mean"] == float(rows(straight)[-1]["return_mean"])
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["budget"] == then
    [ext] = manifest["extended"]
    assert ext["from_budget"] == first and ext["to_budget"] == then
    assert ext["done_before"]["final_eval"] == before["final_eval"]  # the dropped final evaluation is kept here


def test_a_smaller_budget_is_still_refused(tmp_path):
    run = tmp_path / "run"
    assert execute(toy_spec(run, 28), fault_toy.build, quiet=True) == "ok"
    with pytest.raises(RunError, match=r"budget \(28 -> 14\)"):
        prepare(toy_spec(run, 14))


def test_the_backends_skip_only_runs_finished_at_the_budget_asked(tmp_path):
    from harness.backends import finished

    run = tmp_path / "run"
    assert execute(toy_spec(run, 28), fault_toy.build, quiet=True) == "ok"
    assert finished(str(run)) and finished(str(run), 28) and not finished(str(run), 70)


def test_checkpoints_come_by_time_at_episode_boundaries(tmp_path, monkeypatch):
    """checkpoint_every_frames beyond the budget: only the clock triggers them."""
    clock = [0.0]
    import harness.runner as runner

    monkeypatch.setattr(runner.time, "monotonic", lambda: clock[0])
    settings = {**fault_toy.SETTINGS, "run": {**fault_toy.SETTINGS["run"], "checkpoint_every_frames": 10**6,
                                              "checkpoint_every_s": 30.0}}
    saved = []
    build = fault_toy.build

    def build_ticking(spec):
        trainer = build(spec)
        step, state_dict = trainer.step, trainer.state_dict

        def tick():
            clock[0] += 1.0  # one second a step
            return step()

        def record():
            saved.append((trainer.env_steps, trainer.at_episode_boundary))
            return state_dict()

        trainer.step, trainer.state_dict = tick, record
        return trainer

    assert execute(toy_spec(tmp_path / "run", 70, settings=settings), build_ticking, quiet=True) == "ok"
    assert [s for s, _ in saved] == [35, 70, 70] and all(b for _, b in saved)
    saved.clear()
    off = {**settings, "run": {**settings["run"], "checkpoint_every_s": 0}}
    assert execute(toy_spec(tmp_path / "off", 70, settings=off), build_ticking, quiet=True) == "ok"
    assert [s for s, _ in saved] == [70]  # the final one only


def test_time_checkpoints_default_to_ten_minutes_and_change_no_settings_hash():
    assert RunSettings().checkpoint_every_s == 600.0
    assert RunSettings.from_table({"checkpoint_every_s": 120}).checkpoint_every_s == 120.0
    for paper in ("drqv2", "redq", "lidar"):
        proto = protocols.load_paper(paper)
        for tier in proto.tiers:
            for task in proto.tiers[tier].tasks[:1]:
                for arm in proto.tiers[tier].arms[:1]:
                    assert "checkpoint_every_s" not in proto.resolve(tier, arm, task).as_dict()["run"]


def test_a_run_that_never_reached_a_boundary_checkpoint_still_keeps_its_final_state(tmp_path, capsys):
    settings = {**fault_toy.SETTINGS, "run": {**fault_toy.SETTINGS["run"], "checkpoint_every_frames": 10**6}}
    run = tmp_path / "run"
    assert execute(toy_spec(run, 25, settings=settings), fault_toy.build, quiet=True) == "ok"
    import torch

    saved = torch.load(run / "checkpoint.pt", weights_only=False)
    assert saved["runner"]["mid_episode"] is True and saved["trainer"]["counters"][0] == 25
    assert execute(toy_spec(run, 35, settings=settings), fault_toy.build, quiet=True) == "ok"
    assert "not exactly a straight run" in capsys.readouterr().err
