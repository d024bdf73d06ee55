"""DrQ-v2 (Yarats et al. 2022) on the DMC pixel env: arms are config deltas in protocols/drqv2.toml.

The agent is agents/drqv2.py; the trainer is the shared pixel one (replications/pixel_dmc.py). The
``sac`` arm (the paper's "SAC instead of DDPG" ablation) runs DrQ's builder instead.
"""

from __future__ import annotations

import functools

from agents.drqv2 import DrQv2Agent, DrQv2Config, network_bytes
from harness.configs import config_from
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from replications import drq
from replications.pixel_dmc import DMCConfig, dmc_plan_figures, dmc_trainer, env_config, replay_config

__all__ = ["PAPER", "agent_config", "build_trainer", "env_config", "plan_figures", "replay_config"]


def agent_config(spec: RunSpec) -> DrQv2Config:
    return config_from(DrQv2Config, spec.settings["agent"], device=spec.device)


def build_trainer(spec: RunSpec) -> OffPolicyTrainer:
    if spec.learner == "drq":  # the "SAC instead of DDPG" ablation arm
        return drq.build_trainer(spec)
    return dmc_trainer(spec, lambda obs_shape, action_dim: DrQv2Agent(obs_shape, action_dim, agent_config(spec),
                                                                      seed=spec.seed))


def plan_figures(spec: RunSpec) -> dict:
    """What --dry-run shows: gradient updates and the replay's memory once full."""
    if spec.learner == "drq":
        return drq.plan_figures(spec)
    cfg = agent_config(spec)
    return dmc_plan_figures(spec, cfg.update_every_steps, functools.partial(network_bytes, cfg))


# Learning disabled for replicate.lr0_control: with lr 0 no gradient step can change the policy,
# so the control also skips them (seed phase = the whole budget) and costs little beyond env steps.
LEARNING_DISABLED = {"agent": {"lr": 0.0}, "run": {"seed_frames": "budget"}}

def settings_configs(spec: RunSpec) -> dict[str, type]:
    """The configs that read the env and agent tables (the ``sac`` arm: DrQ's agent)."""
    return drq.settings_configs(spec) if spec.learner == "drq" else {"env": DMCConfig, "agent": DrQv2Config}


PAPER = Paper("drqv2", build_trainer, plan_figures, LEARNING_DISABLED, ci_smoke_budget=12000,
              settings_configs=settings_configs)
