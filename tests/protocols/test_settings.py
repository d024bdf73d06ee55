"""The typed run table: one default per field, unknown keys refused on load, and the move to it
changed no run (every resolved run's settings hash and plan figures are those recorded at 2bba28b,
before the type existed, so runs recorded then resume and report as they did)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

import protocols
from protocols import ProtocolError
from protocols.settings import RunSettings, RunSettingsError
from replications import PAPERS
from tests.protocols import pins

DATA = Path(__file__).resolve().parents[1] / "data"


def test_every_field_has_one_default_and_a_docstring():
    src = Path(protocols.settings.__file__).read_text()
    for f in dataclasses.fields(RunSettings):
        assert f.default is not dataclasses.MISSING, f.name
        assert f'    {f.name}: ' in src and '"""' in src.split(f"    {f.name}: ", 1)[1].splitlines()[1], f.name


def test_resolved_settings_hashes_are_those_recorded_before_the_move():
    """Each recorded run's settings hash is unchanged; runs added since (a new paper, arm or task)
    are not in the record and do not break it (`python -m tests.protocols.pins` rewrites it
    where a change is meant)."""
    _compare(json.loads((DATA / "settings_hashes.json").read_text()), pins.settings_hashes())


def test_plan_figures_are_those_recorded_before_the_move(tmp_path):
    _compare(json.loads((DATA / "plan_figures.json").read_text()), pins.plan_figures(tmp_path))


def _compare(recorded: dict, now: dict) -> None:
    gone = sorted(set(recorded) - set(now))
    assert not gone, f"recorded runs no protocol plans any more (rewrite the record if meant): {gone[:5]}"
    changed = {k: (recorded[k], now[k]) for k in recorded if now[k] != recorded[k]}
    assert not changed, f"{len(changed)} recorded runs changed: {dict(list(changed.items())[:5])}"


def test_a_runs_plan_figures_do_not_depend_on_its_seed(tmp_path):
    """sweep.plan asks each arm and task once, for its first seed, and gives every seed those figures."""
    from harness import sweep

    for paper in PAPERS.values():
        proto = paper.protocol()
        for name, tier in proto.tiers.items():
            _, (first, other) = sweep.plan(paper, name, str(tmp_path), arms=tier.arms[:1], tasks=tier.tasks[:1],
                                           seeds=(0, 7))
            assert paper.plan_figures(other.spec) == paper.plan_figures(first.spec), (paper.name, name)
            assert (other.updates, other.replay_bytes) == (first.updates, first.replay_bytes)


def test_every_resolved_run_table_is_typed():
    for paper in PAPERS.values():
        proto = paper.protocol()
        for tier in proto.tiers:
            for arm in proto.arms:
                for task in proto.tasks:
                    run = RunSettings.of(proto.resolve(tier, arm, task).as_dict())
                    assert run.eval_every_frames > 0 and run.eval_episodes >= 1


@pytest.mark.parametrize("table,message", [
    ({"eval_every_frame": 5}, "unknown run setting 'eval_every_frame'"),
    ({"eval_episodes": 2.5}, "eval_episodes: expected a whole number"),
    ({"replay_short_tails": 1}, "replay_short_tails: expected a boolean"),
    ({"utd_schedule": [[0, 20, 3]]}, "utd_schedule: expected [[env_steps, utd], ...]"),
])
def test_bad_run_tables_are_refused(table, message):
    with pytest.raises(RunSettingsError) as e:
        RunSettings.from_table(table)
    assert message in str(e.value)


def test_replay_capacity_is_transitions_plus_one_slot_per_episode():
    run = RunSettings(replay_size=1000)
    assert run.replay_transitions(400) == 400 and run.replay_transitions(5000) == 1000
    assert run.replay_capacity(5000, shortest_episode=1) == 2 * 1000 + 2
    assert run.replay_capacity(5000, shortest_episode=500) == 1000 + 2 + 2


@pytest.mark.parametrize("where,edit", [
    ("settings.run", lambda s: s.replace("[settings.run]\n", "[settings.run]\neval_every_frame = 5\n", 1)),
    ("tiers.ci.run", lambda s: s.replace("run = { seed_frames = 4000, ", "run = { eval_every_frame = 5, seed_frames = 4000, ", 1)),
    ("tasks.cartpole_balance.run", lambda s: s + "\n[tasks.cartpole_balance.run]\neval_every_frame = 5\n"),
])
def test_a_run_table_typo_is_refused_on_load_naming_file_and_key(tmp_path, where, edit):
    src = edit((Path(protocols.PROTOCOL_DIR) / "drqv2.toml").read_text())
    path = tmp_path / "drqv2.toml"
    path.write_text(src)
    with pytest.raises(ProtocolError) as e:
        protocols.load(path)
    assert str(e.value).startswith(f"drqv2.toml: {where}.eval_every_frame: unknown run setting")
    assert "\n" not in str(e.value)


def test_the_cli_exits_2_with_one_line_on_a_run_table_typo(tmp_path, monkeypatch, capsys):
    from replicate import cli

    shutil.copytree(protocols.PROTOCOL_DIR, tmp_path / "protocols", ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    path = tmp_path / "protocols" / "drqv2.toml"
    path.write_text(path.read_text().replace("eval_every_frames", "eval_every_frame", 1))
    monkeypatch.setattr(protocols, "PROTOCOL_DIR", tmp_path / "protocols")
    assert cli.main(["drqv2", "--tier", "ci", "--dry-run", "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "drqv2.toml: " in err and "eval_every_frame: unknown run setting" in err
