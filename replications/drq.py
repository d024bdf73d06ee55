"""DrQ (Kostrikov, Yarats, Fergus 2021) on the DMC pixel env: arms are config deltas in protocols/drq.toml.

The same parts serve RAD (replications/rad.py) and DrQ-v2's "SAC instead of DDPG" ablation
(the ``sac`` arm of protocols/drqv2.toml, dispatched from replications/drqv2.py): all three run
:class:`agents.pixel_sac.PixelSACAgent` in the off-policy trainer on the DMC env
(replications/pixel_dmc.py).
"""

from __future__ import annotations

from agents.pixel_sac import PixelSACAgent, PixelSACConfig, network_bytes as pixel_sac_network_bytes
from envs import EnvDims
from harness.configs import config_from
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from protocols.settings import RunSettings
from replications.pixel_dmc import DMCConfig, env_factory, plan_dims, replay_config


def agent_config(spec: RunSpec, run: RunSettings) -> PixelSACConfig:
    return config_from(PixelSACConfig, spec.settings["agent"], device=spec.device).validate()


def make_agent(cfg: PixelSACConfig, dims: EnvDims, spec: RunSpec) -> PixelSACAgent:
    return PixelSACAgent(dims.obs_shape, dims.action_dim, cfg, seed=spec.seed)


def network_bytes(cfg: PixelSACConfig, dims: EnvDims) -> int:
    return pixel_sac_network_bytes(cfg, dims.obs_shape, dims.action_dim)


# Learning disabled for replicate.lr0_control: lr 0 for the networks and the temperature, so no
# gradient step can change the policy; the control skips them (seed phase = the whole budget).
LEARNING_DISABLED = {"agent": {"lr": 0.0, "alpha_lr": 0.0}, "run": {"seed_frames": "budget"}}


def settings_configs(spec: RunSpec) -> dict[str, type]:
    """The configs that read the env and agent tables."""
    return {"env": DMCConfig, "agent": PixelSACConfig}


PAPER = Paper("drq", OffPolicyTrainer, agent_config, make_env=env_factory, make_agent=make_agent,
              replay=replay_config, network_bytes=network_bytes, plan_dims=plan_dims,
              learning_disabled=LEARNING_DISABLED, ci_smoke_budget=6000, settings_configs=settings_configs)
