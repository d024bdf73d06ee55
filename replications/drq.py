"""DrQ (Kostrikov, Yarats, Fergus 2021) on the DMC pixel env: arms are config deltas in protocols/drq.toml.

The same builder serves RAD (replications/rad.py) and DrQ-v2's "SAC instead of DDPG" ablation
(the ``sac`` arm of protocols/drqv2.toml, dispatched from replications/drqv2.py): all three run
:class:`agents.pixel_sac.PixelSACAgent` in the shared pixel trainer (replications/pixel_dmc.py).
"""

from __future__ import annotations

import functools

from agents.pixel_sac import PixelSACAgent, PixelSACConfig, network_bytes
from harness.configs import config_from
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from replications.pixel_dmc import DMCConfig, dmc_plan_figures, dmc_trainer

DDPG_ONLY = frozenset({"num_expl_steps", "stddev_schedule", "stddev_clip"})
"""DrQ-v2 agent settings with no meaning for SAC; the drqv2 ``sac`` arm inherits and drops them."""


def agent_config(spec: RunSpec) -> PixelSACConfig:
    agent = dict(spec.settings["agent"])
    if spec.paper == "drqv2":
        agent = {k: v for k, v in agent.items() if k not in DDPG_ONLY}
    return config_from(PixelSACConfig, agent, device=spec.device).validate()


def build_trainer(spec: RunSpec) -> OffPolicyTrainer:
    return dmc_trainer(spec, lambda obs_shape, action_dim: PixelSACAgent(obs_shape, action_dim, agent_config(spec),
                                                                         seed=spec.seed))


def plan_figures(spec: RunSpec) -> dict:
    """What --dry-run shows: critic updates (one per ``update_every_steps`` agent steps after the
    seed frames) and the replay's memory once full."""
    cfg = agent_config(spec)
    return dmc_plan_figures(spec, cfg.update_every_steps, functools.partial(network_bytes, cfg))


# Learning disabled for replicate.lr0_control: lr 0 for the networks and the temperature, so no
# gradient step can change the policy; the control skips them (seed phase = the whole budget).
LEARNING_DISABLED = {"agent": {"lr": 0.0, "alpha_lr": 0.0}, "run": {"seed_frames": "budget"}}

def settings_configs(spec: RunSpec) -> dict[str, type]:
    """The configs that read the env and agent tables."""
    return {"env": DMCConfig, "agent": PixelSACConfig}


PAPER = Paper("drq", build_trainer, plan_figures, LEARNING_DISABLED, ci_smoke_budget=6000,
              settings_configs=settings_configs)
