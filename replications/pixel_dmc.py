"""The off-policy trainer on the DMC pixel env, shared by the pixel papers (DrQ-v2, DrQ, RAD):
the env config, the replay sized from the run settings, the trainer and its plan figures. A paper
module adds only its agent. The task ``pixel_reach`` is the synthetic pixel task of the papers'
per-commit learning gates (envs/pixel_reach.py, replicate/pixel_gate.py): the same trainer and
agent, another env."""

from __future__ import annotations

import dataclasses
import functools

import torch

from agents.replay import ReplayConfig, replay_bytes
from envs import probe
from envs import pixel_reach
from envs.dmc import DMCConfig, DMCEnv, episode_agent_steps
from harness.configs import config_from
from harness.offpolicy import OffPolicyTrainer
from harness.runner import RunSpec, agent_steps_for
from protocols.settings import RunSettings


def env_config(spec: RunSpec) -> DMCConfig:
    return config_from(DMCConfig, spec.settings["env"], task=spec.task)


def make_env(env_cfg: DMCConfig, seed: int):
    if env_cfg.task == pixel_reach.TASK:
        return pixel_reach.PixelReach(env_cfg, seed)
    return DMCEnv(env_cfg, seed)


def _episode_agent_steps(env_cfg: DMCConfig) -> int:
    if env_cfg.task == pixel_reach.TASK:
        return pixel_reach.episode_agent_steps(env_cfg.action_repeat)
    return episode_agent_steps(env_cfg.task, env_cfg.action_repeat)


def replay_config(spec: RunSpec, env_cfg: DMCConfig) -> ReplayConfig:
    """``run.replay_size`` counts transitions, as the official buffer does (it evicts whole
    episodes once their transitions pass ``replay_buffer_size``); the ring needs one slot more
    per episode (125 agent steps on reach_duplo, 1000 / action repeat on the suite). No more
    than the budget can ever fill. ``run.replay_short_tails``: :class:`ReplayConfig`'s
    ``short_tails`` (default False, the official sampling); ``run.replay_open_episode`` its
    ``open_episode`` (False in DrQ-v2's protocol: the official buffer samples ended episodes only)."""
    run = RunSettings.of(spec.settings)
    ar = env_cfg.action_repeat
    capacity = run.replay_capacity(agent_steps_for(spec.budget, ar), _episode_agent_steps(env_cfg))
    size = env_cfg.render_size or env_cfg.image_size
    return ReplayConfig(capacity=capacity, obs_shape=(3, size, size) if env_cfg.pixels else (0,),
                        action_dim=0, frame_stack=env_cfg.frame_stack if env_cfg.pixels else 1,
                        n_step=run.n_step, discount=run.discount, pixels=env_cfg.pixels,
                        short_tails=run.replay_short_tails, open_episode=run.replay_open_episode)


def dmc_trainer(spec: RunSpec, make_agent) -> OffPolicyTrainer:
    """The off-policy trainer on the DMC env; ``make_agent(obs_shape, action_dim)`` the paper's agent."""
    env_cfg = env_config(spec)
    env_of_seed = functools.partial(make_env, env_cfg)
    dims = probe(env_of_seed)
    rcfg = dataclasses.replace(replay_config(spec, env_cfg), action_dim=dims.action_dim)
    agent = make_agent(dims.obs_shape, dims.action_dim)
    replay_device = spec.device if torch.device(spec.device).type == "cuda" else "cpu"
    return OffPolicyTrainer(env_of_seed, agent, rcfg, RunSettings.of(spec.settings), spec.seed, replay_device)


def memory_bytes(spec: RunSpec) -> int:
    env_cfg = env_config(spec)
    return replay_bytes(dataclasses.replace(replay_config(spec, env_cfg), action_dim=6))


PLAN_ACTION_DIM = 6
"""The action size the plan assumes before any env is made (the suite's walker/cheetah)."""


def dmc_plan_figures(spec: RunSpec, update_every_steps: int, network_bytes=None) -> dict:
    """Gradient updates (one per ``update_every_steps`` agent steps after the seed frames), the
    replay's memory once full and (``network_bytes(obs_shape, action_dim)``, the agent's) the
    networks' while training, for any pixel paper on the DMC trainer."""
    env_cfg = env_config(spec)
    steps = agent_steps_for(spec.budget, env_cfg.action_repeat)
    seed_steps = RunSettings.of(spec.settings).seed_frames // env_cfg.action_repeat
    updates = max(0, steps - seed_steps) // update_every_steps
    out = {"updates": updates, "replay_bytes": memory_bytes(spec)}
    if network_bytes is not None:
        size = env_cfg.render_size or env_cfg.image_size
        out["network_bytes"] = network_bytes((3 * env_cfg.frame_stack, size, size), PLAN_ACTION_DIM)
    return out
