"""Rozsypálek (2018) lidar-gym thesis: arms are planners, tasks are env sizes (protocols/lidar.toml).

The resolved ``env`` and ``agent`` tables are LidarTrainerConfig keys; of the ``run`` table the
trainer takes its own keys (evaluation switches) and leaves the runner's (eval/checkpoint/log
intervals) to the runner.
"""

from __future__ import annotations

from envs.lidar.geometry import SPECS
from harness.lidar_trainer import LidarTrainer, LidarTrainerConfig
from harness.paper import Paper
from harness.runner import RunSpec
from protocols.settings import RunSettings



def trainer_config(spec: RunSpec) -> LidarTrainerConfig:
    s = spec.settings
    run = RunSettings.of(s)
    cfg = {**s["env"], **s["agent"], "eval_random_baseline": run.eval_random_baseline, "eval_roc": run.eval_roc}
    cfg.setdefault("env", spec.task)
    return LidarTrainerConfig.from_dict({**cfg, "seed": spec.seed, "device": spec.device})


def build_trainer(spec: RunSpec) -> LidarTrainer:
    return LidarTrainer(trainer_config(spec))


def plan_figures(spec: RunSpec) -> dict:
    """What --dry-run shows: mapper updates and the planner replay's memory once full."""
    cfg = trainer_config(spec)
    voxels = 1
    for n in SPECS[cfg.env].cutout:
        voxels *= n
    learned = cfg.planner not in ("random", "greedy")
    # Per transition: two int8 count grids and two float16 reconstructions.
    replay = min(cfg.memory, spec.budget) * voxels * 6 if learned else 0
    updates = spec.budget // cfg.mapper_batch * cfg.mapper_updates_per_batch
    return {"updates": updates, "mapper_updates": updates, "replay_bytes": replay}


# Learning disabled for replicate.lr0_control: the mapper never changes, so its reconstruction
# stays at the untrained network's and the ci gate must fail.
LEARNING_DISABLED = {"agent": {"mapper_lr": 0.0}}

def settings_configs(spec: RunSpec) -> dict:
    """The env and agent tables are both LidarTrainerConfig keys (merged by ``trainer_config``):
    its fields are listed under ``agent``, less those the env table sets and those
    ``trainer_config`` fills from the task and the run table."""
    filled = frozenset({"env", "eval_random_baseline", "eval_roc"}) | frozenset(spec.settings["env"])
    return {"agent": (LidarTrainerConfig, filled)}


PAPER = Paper("lidar", build_trainer, plan_figures, LEARNING_DISABLED, settings_configs=settings_configs)
