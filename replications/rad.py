"""RAD (Laskin et al. 2020) on the DMC pixel env: pixel SAC with K = M = 1 and RAD's augmentations.

Arms are config deltas in protocols/rad.toml; the learning rule and the trainer are DrQ's
(replications/drq.py), since RAD is DrQ with one augmentation per observation.
"""

from __future__ import annotations

from harness.paper import Paper
from replications.drq import LEARNING_DISABLED, agent_config, build_trainer, plan_figures, settings_configs

__all__ = ["LEARNING_DISABLED", "PAPER", "agent_config", "build_trainer", "plan_figures"]

PAPER = Paper("rad", build_trainer, plan_figures, LEARNING_DISABLED, ci_smoke_budget=6000,
              settings_configs=settings_configs)
