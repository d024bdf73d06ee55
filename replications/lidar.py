"""Rozsypálek (2018) lidar-gym thesis: arms are planners, tasks are env sizes (protocols/lidar.toml).

The resolved ``env`` and ``agent`` tables are LidarTrainerConfig keys; of the ``run`` table the
trainer takes its own keys (evaluation switches) and leaves the runner's (eval/checkpoint/log
intervals) to the runner. The trainer makes its own drives, envs, mapper and planner.
"""

from __future__ import annotations

from harness.lidar_trainer import LidarTrainer, LidarTrainerConfig
from harness.paper import Paper
from harness.runner import RunSpec
from protocols.settings import RunSettings


def trainer_config(spec: RunSpec, run: RunSettings) -> LidarTrainerConfig:
    s = spec.settings
    cfg = {**s["env"], **s["agent"], "eval_random_baseline": run.eval_random_baseline, "eval_roc": run.eval_roc}
    cfg.setdefault("env", spec.task)
    return LidarTrainerConfig.from_dict({**cfg, "seed": spec.seed, "device": spec.device})


# Learning disabled for replicate.lr0_control: the mapper never changes, so its reconstruction
# stays at the untrained network's and the ci gate must fail.
LEARNING_DISABLED = {"agent": {"mapper_lr": 0.0}}


def settings_configs(spec: RunSpec) -> dict:
    """The env and agent tables are both LidarTrainerConfig keys (merged by ``trainer_config``):
    its fields are listed under ``agent``, less those the env table sets and those
    ``trainer_config`` fills from the task and the run table."""
    filled = frozenset({"env", "eval_random_baseline", "eval_roc"}) | frozenset(spec.settings["env"])
    return {"agent": (LidarTrainerConfig, filled)}


PAPER = Paper("lidar", LidarTrainer, trainer_config, learning_disabled=LEARNING_DISABLED,
              settings_configs=settings_configs)
