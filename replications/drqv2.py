"""DrQ-v2 (Yarats et al. 2022) on the DMC pixel env: arms are config deltas in protocols/drqv2.toml.

The agent is agents/drqv2.py; the env and replay are the pixel papers' (replications/pixel_dmc.py).
The ``sac`` arm (the paper's "SAC instead of DDPG" ablation, ``learner = "drq"``) runs DrQ's agent.
"""

from __future__ import annotations

from agents.drqv2 import DrQv2Agent, DrQv2Config, network_bytes as drqv2_network_bytes
from envs import EnvDims
from harness.configs import config_from
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from protocols.settings import RunSettings
from replications import drq
from replications.pixel_dmc import DMCConfig, env_config, env_factory, plan_dims, replay_config

__all__ = ["PAPER", "agent_config", "env_config", "replay_config"]

DDPG_ONLY = frozenset({"num_expl_steps", "stddev_schedule", "stddev_clip"})
"""DrQ-v2 agent settings with no meaning for SAC; the ``sac`` arm inherits and drops them."""


def agent_config(spec: RunSpec, run: RunSettings) -> DrQv2Config | drq.PixelSACConfig:
    if spec.learner == "drq":
        sac = {k: v for k, v in spec.settings["agent"].items() if k not in DDPG_ONLY}
        return config_from(drq.PixelSACConfig, sac, device=spec.device).validate()
    return config_from(DrQv2Config, spec.settings["agent"], device=spec.device)


def make_agent(cfg, dims: EnvDims, spec: RunSpec):
    if isinstance(cfg, drq.PixelSACConfig):
        return drq.make_agent(cfg, dims, spec)
    return DrQv2Agent(dims.obs_shape, dims.action_dim, cfg, seed=spec.seed)


def network_bytes(cfg, dims: EnvDims) -> int:
    if isinstance(cfg, drq.PixelSACConfig):
        return drq.network_bytes(cfg, dims)
    return drqv2_network_bytes(cfg, dims.obs_shape, dims.action_dim)


# Learning disabled for replicate.lr0_control: with lr 0 no gradient step can change the policy,
# so the control also skips them (seed phase = the whole budget) and costs little beyond env steps.
LEARNING_DISABLED = {"agent": {"lr": 0.0}, "run": {"seed_frames": "budget"}}


def settings_configs(spec: RunSpec) -> dict[str, type]:
    """The configs that read the env and agent tables (the ``sac`` arm: DrQ's agent)."""
    return drq.settings_configs(spec) if spec.learner == "drq" else {"env": DMCConfig, "agent": DrQv2Config}


PAPER = Paper("drqv2", OffPolicyTrainer, agent_config, make_env=env_factory, make_agent=make_agent,
              replay=replay_config, network_bytes=network_bytes, plan_dims=plan_dims,
              learning_disabled=LEARNING_DISABLED, ci_smoke_budget=12000, settings_configs=settings_configs)
