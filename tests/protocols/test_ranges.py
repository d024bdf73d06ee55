"""Every setting has a declared range beside its type and docstring (issue 30, item 1): zero,
negative, NaN, inf and absurd sizes are refused on load, protocol file and ``--set`` alike, with
one line naming the key, its value and the range; the memory check counts the networks as well
as the replay; and every shipped protocol, every tier, arm and task, still plans."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

import protocols
from agents.drqv2 import DrQv2Config
from agents.lidar_mapper import MapperConfig
from agents.lidar_planners import PlannerConfig
from agents.pixel_sac import PixelSACConfig
from agents.sac import SACConfig
from envs.carla_env import CarlaConfig
from envs.dmc import DMCConfig
from envs.driving import HighwayDrivingConfig
from harness import sweep
from harness.configs import check_types, config_from, unranged_fields
from harness.lidar_trainer import LidarTrainerConfig
from protocols import ProtocolError
from protocols.settings import RunSettings, RunSettingsError
from replicate import cli
from replications import PAPERS

CONFIGS = (RunSettings, SACConfig, DrQv2Config, PixelSACConfig, DMCConfig, LidarTrainerConfig, HighwayDrivingConfig,
           CarlaConfig, PlannerConfig, MapperConfig)


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_every_numeric_field_declares_a_range_that_holds_its_default(cls):
    assert unranged_fields(cls) == []
    for f in dataclasses.fields(cls):
        bounds = f.metadata.get("range")
        if bounds is None or f.default is None:
            continue
        lo, hi = bounds
        for x in f.default if isinstance(f.default, tuple) else (f.default,):
            assert lo <= x <= hi, (cls.__name__, f.name, x, bounds)


@pytest.mark.parametrize("table,needle", [
    ({"eval_every_frames": 0}, "eval_every_frames: 0 is outside the allowed range [1, 1e10]"),
    ({"eval_episodes": 0}, "eval_episodes: 0 is outside the allowed range [1, 1000]"),
    ({"checkpoint_every_frames": -5}, "checkpoint_every_frames: -5 is outside the allowed range"),
    ({"checkpoint_every_s": -1.0}, "checkpoint_every_s: -1.0 is outside the allowed range [0, 1e7]"),
    ({"checkpoint_every_s": math.nan}, "checkpoint_every_s: nan is not a finite number"),
    ({"checkpoint_every_s": math.inf}, "checkpoint_every_s: inf is not a finite number"),
    ({"eval_episodes": math.inf}, "eval_episodes: inf is not a finite number"),
    ({"replay_size": math.nan}, "replay_size: nan is not a finite number"),
    ({"discount": 1.5}, "discount: 1.5 is outside the allowed range [0, 1]"),
    ({"utd_schedule": [[0, math.nan]]}, "utd_schedule: utd nan is not a finite number"),
    ({"utd_schedule": [[-1, 2]]}, "utd_schedule: env_steps -1 is outside the allowed range"),
])
def test_out_of_range_run_settings_are_refused(table, needle):
    with pytest.raises(RunSettingsError) as e:
        RunSettings.from_table(table)
    assert needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("cls,table,needle", [
    (SACConfig, {"hidden": 1e9}, "SACConfig.hidden: 1000000000.0 is outside the allowed range [1, 65536]"),
    (SACConfig, {"lr": math.nan}, "SACConfig.lr: nan is not a finite number"),
    (SACConfig, {"batch_size": 0}, "SACConfig.batch_size: 0 is outside"),
    (SACConfig, {"log_std_bounds": [-20.0, math.inf]}, "SACConfig.log_std_bounds: inf is not a finite number"),
    (DrQv2Config, {"critic_target_tau": -0.1}, "DrQv2Config.critic_target_tau: -0.1 is outside"),
    (PixelSACConfig, {"alpha_lr": math.inf}, "PixelSACConfig.alpha_lr: inf is not a finite number"),
    (DMCConfig, {"action_repeat": 0}, "DMCConfig.action_repeat: 0 is outside the allowed range [1, 1000]"),
    (LidarTrainerConfig, {"mapper_batch": -1}, "LidarTrainerConfig.mapper_batch: -1 is outside"),
    (HighwayDrivingConfig, {"max_episode_steps": 0}, "HighwayDrivingConfig.max_episode_steps: 0 is outside the allowed "
                                                     "range [1, 1e6]"),
    (HighwayDrivingConfig, {"policy_frequency": 0}, "HighwayDrivingConfig.policy_frequency: 0 is outside"),
    (HighwayDrivingConfig, {"target_speed": math.inf}, "HighwayDrivingConfig.target_speed: inf is not a finite number"),
    (CarlaConfig, {"port": 70000}, "CarlaConfig.port: 70000 is outside the allowed range [1, 65535]"),
])
def test_out_of_range_config_values_are_refused(cls, table, needle):
    with pytest.raises(ValueError) as e:
        check_types(cls, table)
    assert needle in str(e.value)


def test_a_whole_float_for_a_whole_number_field_becomes_that_int():
    """agent.hidden=256.0 (or 2.56e2) is 256, not a float that nn.Linear refuses at build time."""
    cfg = config_from(SACConfig, {"hidden": 256.0, "batch_size": 6.4e1})
    assert cfg.hidden == 256 and type(cfg.hidden) is int and type(cfg.batch_size) is int


def test_lidar_trainer_config_checks_its_ranges_on_load():
    with pytest.raises(ValueError, match="LidarTrainerConfig.memory: 0 is outside"):
        LidarTrainerConfig.from_dict({"memory": 0})


def test_a_nan_in_a_config_is_refused_even_where_the_config_takes_the_default():
    with pytest.raises(ValueError, match="nan is not a finite number"):
        config_from(SACConfig, {"polyak": math.nan})


def run_cli(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("setting,needle", [
    ("run.eval_every_frames=0", "eval_every_frames: 0 is outside the allowed range"),
    ("run.eval_episodes=0", "eval_episodes: 0 is outside the allowed range"),
    ("run.checkpoint_every_frames=-1", "checkpoint_every_frames: -1 is outside the allowed range"),
    ("run.checkpoint_every_s=-1", "checkpoint_every_s: -1.0 is outside the allowed range"),
    ("run.checkpoint_every_s=nan", "run.checkpoint_every_s: nan is not a finite number"),
    ("run.checkpoint_every_s=inf", "run.checkpoint_every_s: inf is not a finite number"),
    ("run.checkpoint_every_s=-inf", "run.checkpoint_every_s: -inf is not a finite number"),
    ("agent.lr=nan", "agent.lr: nan is not a finite number"),
    ("agent.hidden=1e9", "SACConfig.hidden: 1000000000.0 is outside the allowed range [1, 65536]"),
    ("agent.hidden=0", "SACConfig.hidden: 0 is outside the allowed range"),
    ("agent.lr=-1", "SACConfig.lr: -1 is outside the allowed range"),
    ("agent.utd_schedule=[[0,nan]]", "nan is not a finite number"),
    ("agent.log_std_bounds=0", "SACConfig.log_std_bounds: expected a list of 2 (float, float), got int 0"),
    ("agent.log_std_bounds=[1,2,3]", "SACConfig.log_std_bounds: expected a list of 2"),
])
def test_a_set_out_of_range_exits_2_with_one_line_naming_key_value_and_range(setting, needle, tmp_path, capsys):
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--out", str(tmp_path),
                            "--set", setting], capsys)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and needle in err and "Traceback" not in err


def test_an_arm_file_out_of_range_exits_2(tmp_path, capsys):
    arm = tmp_path / "bad.toml"
    arm.write_text("[run]\neval_episodes = 0\n")
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--out", str(tmp_path),
                            "--arm-file", str(arm)], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "eval_episodes: 0 is outside" in err


def test_an_eval_interval_that_makes_an_evaluation_loop_is_refused(tmp_path, capsys):
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--out", str(tmp_path),
                            "--budget", "100k", "--set", "run.eval_every_frames=1"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "100001 evaluations" in err and f"at most {sweep.MAX_EVALUATIONS}" in err


def test_networks_too_big_for_memory_are_refused_by_the_memory_check(tmp_path, capsys):
    """agent.hidden=60000 is in range, but its critics need hundreds of GiB: the memory check,
    which once counted only the replay, refuses it."""
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--out", str(tmp_path),
                            "--set", "agent.hidden=60000"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "the networks" in err and "GiB" in err and "agent.hidden" in err


def test_plan_figures_give_the_networks_memory(tmp_path):
    _, runs = sweep.plan(PAPERS["redq"], "ci", str(tmp_path), seeds=(0,))
    small = runs[0].network_bytes
    assert 0 < small < 2**30
    from protocols.variants import from_cli

    var = from_cli(PAPERS["redq"].protocol(), ["agent.hidden=4096"], None)
    _, runs = sweep.plan(PAPERS["redq"], "ci", str(tmp_path), seeds=(0,), variant=var)
    assert max(r.network_bytes for r in runs) > 100 * small


@pytest.mark.parametrize("edit,key", [
    (lambda s: s.replace("eval_episodes = 10\n", "eval_episodes = 0\n", 1), "settings.run.eval_episodes"),
    (lambda s: s.replace("[settings.run]\n", "[settings.run]\ncheckpoint_every_s = nan\n", 1),
     "settings.run.checkpoint_every_s"),
    (lambda s: s.replace("eval_every_frames = 20000, eval_episodes = 5", "eval_every_frames = -1, eval_episodes = 5", 1),
     "tiers.ci.run.eval_every_frames"),
])
def test_a_protocol_file_out_of_range_is_refused_on_load_naming_file_and_key(tmp_path, edit, key):
    src = (Path(protocols.PROTOCOL_DIR) / "drqv2.toml").read_text()
    assert edit(src) != src
    path = tmp_path / "drqv2.toml"
    path.write_text(edit(src))
    with pytest.raises(ProtocolError) as e:
        protocols.load(path)
    assert str(e.value).startswith(f"drqv2.toml: {key}: ") and "\n" not in str(e.value)


@pytest.mark.parametrize("paper", sorted(PAPERS))
def test_every_shipped_tier_arm_and_task_is_in_range(paper, tmp_path):
    """Every arm on every task of every tier plans (its run, agent and env settings within their
    ranges); CARLA's tasks need a server to plan and are judged by their run table only."""
    p = PAPERS[paper]
    proto = p.protocol()
    tasks = [t for t in proto.tasks if "carla" not in t]
    for tier in proto.tiers:
        _, runs = sweep.plan(p, tier, str(tmp_path), budget=100_000, arms=list(proto.arms), tasks=tasks, seeds=(0,))
        assert len(runs) == len(proto.arms) * len(tasks)
        for arm in proto.arms:
            for task in proto.tasks:
                RunSettings.of(proto.resolve(tier, arm, task).as_dict())


@pytest.mark.parametrize("setting,needle", [
    ("env.max_episode_steps=0", "HighwayDrivingConfig.max_episode_steps: 0 is outside the allowed range [1, 1e6]"),
    ("env.policy_frequency=4", "policy_frequency: 4 does not divide simulation_frequency 15"),
    ("env.target_speed=20", "target_speed: 20 is outside the allowed range (0, max_speed = 15.0]"),
    ("env.other_vehicles=-1", "HighwayDrivingConfig.other_vehicles: -1 is outside the allowed range [0, 20]"),
    ("env.nosuch=1", "unknown HighwayDrivingConfig setting(s): nosuch"),
    ("env.sim=x", "env.sim: 'x' is not a driving simulator (one of: highway, carla)"),
])
def test_a_driving_env_setting_out_of_range_exits_2_with_one_line(setting, needle, tmp_path, capsys):
    """The droq driving tasks' env table is make_driving's keywords: checked as a config on load,
    not at the first env the collectors build."""
    code, _, err = run_cli(["droq", "--tier", "nightly", "--tasks", "racetrack_a1", "--arms", "sac", "--dry-run",
                            "--no-estimate", "--seeds", "0", "--out", str(tmp_path), "--set", setting], capsys)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and needle in err and "Traceback" not in err


def test_an_action_repeat_of_zero_is_refused_before_the_plan_divides_by_it(tmp_path, capsys):
    code, _, err = run_cli(["drq", "--tier", "ci", "--dry-run", "--no-estimate", "--seeds", "0", "--out", str(tmp_path),
                            "--set", "env.action_repeat=0"], capsys)
    assert code == 2 and "DMCConfig.action_repeat: 0 is outside the allowed range [1, 1000]" in err, err
    assert len(err.strip().splitlines()) == 1
