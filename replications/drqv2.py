"""DrQ-v2 (Yarats et al. 2022) on the DMC pixel env: arms are config deltas in protocols/drqv2.toml."""

from __future__ import annotations

import dataclasses

import torch

from agents.drqv2 import DrQv2Agent, DrQv2Config
from agents.replay import ReplayConfig
from envs.dmc import DMCConfig, DMCEnv, episode_agent_steps
from harness.configs import config_from
from harness.offpolicy import OffPolicyTrainer
from harness.runner import RunSpec, agent_steps_for


def env_config(spec: RunSpec) -> DMCConfig:
    return config_from(DMCConfig, spec.settings["env"], task=spec.task)


def replay_config(spec: RunSpec, env_cfg: DMCConfig) -> ReplayConfig:
    """``run.replay_size`` counts transitions, as the official buffer does (it evicts whole
    episodes once their transitions pass ``replay_buffer_size``); the ring needs one slot more
    per episode (125 agent steps on reach_duplo, 1000 / action repeat on the suite). No more
    than the budget can ever fill. ``run.replay_short_tails``: :class:`ReplayConfig`'s
    ``short_tails`` (default False, the official sampling)."""
    run = spec.settings["run"]
    ar = env_cfg.action_repeat
    steps = agent_steps_for(spec.budget, ar)
    episode_steps = episode_agent_steps(env_cfg.task, ar)
    transitions = min(int(run["replay_size"]), steps)
    capacity = transitions + -(-transitions // episode_steps) + 2
    size = env_cfg.render_size or env_cfg.image_size
    return ReplayConfig(capacity=capacity, obs_shape=(3, size, size) if env_cfg.pixels else (0,),
                        action_dim=0, frame_stack=env_cfg.frame_stack if env_cfg.pixels else 1,
                        n_step=int(run["n_step"]), discount=float(run["discount"]), pixels=env_cfg.pixels,
                        short_tails=bool(run.get("replay_short_tails", False)))


def agent_config(spec: RunSpec) -> DrQv2Config:
    return config_from(DrQv2Config, spec.settings["agent"], device=spec.device)


def build_trainer(spec: RunSpec) -> OffPolicyTrainer:
    if spec.learner == "drq":  # the "SAC instead of DDPG" ablation arm
        from replications import drq

        return drq.build_trainer(spec)
    return dmc_trainer(spec, lambda obs_shape, action_dim: DrQv2Agent(obs_shape, action_dim, agent_config(spec),
                                                                      seed=spec.seed))


def dmc_trainer(spec: RunSpec, make_agent) -> OffPolicyTrainer:
    """The off-policy trainer on the DMC env, shared by every pixel paper (DrQ-v2, DrQ, RAD)."""
    env_cfg = env_config(spec)
    make_env = lambda seed: DMCEnv(env_cfg, seed)  # noqa: E731
    probe = make_env(0)
    obs_shape, action_dim = probe.observation_space.shape, probe.action_space.shape[0]
    probe.close()
    rcfg = dataclasses.replace(replay_config(spec, env_cfg), action_dim=action_dim)
    agent = make_agent(obs_shape, action_dim)
    replay_device = spec.device if torch.device(spec.device).type == "cuda" else "cpu"
    return OffPolicyTrainer(make_env, agent, rcfg, spec.settings["run"], spec.seed, replay_device)


def memory_bytes(spec: RunSpec) -> int:
    from agents.replay import replay_bytes

    env_cfg = env_config(spec)
    return replay_bytes(dataclasses.replace(replay_config(spec, env_cfg), action_dim=6))


def plan_figures(spec: RunSpec) -> dict:
    """What --dry-run shows: gradient updates and the replay's memory once full."""
    if spec.learner == "drq":
        from replications import drq

        return drq.plan_figures(spec)
    return dmc_plan_figures(spec, agent_config(spec).update_every_steps)


def dmc_plan_figures(spec: RunSpec, update_every_steps: int) -> dict:
    """Gradient updates (one per ``update_every_steps`` agent steps after the seed frames) and
    the replay's memory once full, for any pixel paper on the DMC trainer."""
    env_cfg = env_config(spec)
    steps = agent_steps_for(spec.budget, env_cfg.action_repeat)
    seed_steps = int(spec.settings["run"].get("seed_frames", 0)) // env_cfg.action_repeat
    updates = max(0, steps - seed_steps) // update_every_steps
    return {"updates": updates, "replay_bytes": memory_bytes(spec)}


# Learning disabled for replicate.lr0_control: with lr 0 no gradient step can change the policy,
# so the control also skips them (seed phase = the whole budget) and costs little beyond env steps.
LEARNING_DISABLED = {"agent": {"lr": 0.0}, "run": {"seed_frames": "budget"}}
