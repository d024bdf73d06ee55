"""The DMC pixel env's parts, shared by the pixel papers (DrQ-v2, DrQ, RAD): the env config and
factory, and the replay sized from the run settings. A paper module adds only its agent. The task
``pixel_reach`` is the synthetic pixel task of the papers' per-commit learning gates
(envs/pixel_reach.py, replicate/pixel_gate.py): the same trainer and agent, another env."""

from __future__ import annotations

import functools

from agents.replay import ReplayConfig
from envs import EnvDims
from envs import pixel_reach
from envs.dmc import DMCConfig, DMCEnv, action_dim, episode_agent_steps
from harness.configs import config_from
from harness.runner import RunSpec, agent_steps_for
from protocols.settings import RunSettings


def env_config(spec: RunSpec) -> DMCConfig:
    return config_from(DMCConfig, spec.settings["env"], task=spec.task)


def make_env(env_cfg: DMCConfig, seed: int):
    if env_cfg.task == pixel_reach.TASK:
        return pixel_reach.PixelReach(env_cfg, seed)
    return DMCEnv(env_cfg, seed)


def env_factory(spec: RunSpec):
    """``make_env(seed)`` for the run's task (picklable)."""
    return functools.partial(make_env, env_config(spec))


def _episode_agent_steps(env_cfg: DMCConfig) -> int:
    if env_cfg.task == pixel_reach.TASK:
        return pixel_reach.episode_agent_steps(env_cfg.action_repeat)
    return episode_agent_steps(env_cfg.task, env_cfg.action_repeat)


def replay_config(spec: RunSpec, run: RunSettings, dims: EnvDims) -> ReplayConfig:
    """``run.replay_size`` counts transitions, as the official buffer does (it evicts whole
    episodes once their transitions pass ``replay_buffer_size``); the ring needs one slot more
    per episode (125 agent steps on reach_duplo, 1000 / action repeat on the suite). No more
    than the budget can ever fill. ``run.replay_short_tails``: :class:`ReplayConfig`'s
    ``short_tails`` (default False, the official sampling); ``run.replay_open_episode`` its
    ``open_episode`` (False in DrQ-v2's protocol: the official buffer samples ended episodes only)."""
    env_cfg = env_config(spec)
    ar = env_cfg.action_repeat
    capacity = run.replay_capacity(agent_steps_for(spec.budget, ar), _episode_agent_steps(env_cfg))
    size = env_cfg.render_size or env_cfg.image_size
    return ReplayConfig(capacity=capacity, obs_shape=(3, size, size) if env_cfg.pixels else (0,),
                        action_dim=dims.action_dim, frame_stack=env_cfg.frame_stack if env_cfg.pixels else 1,
                        n_step=run.n_step, discount=run.discount, pixels=env_cfg.pixels,
                        short_tails=run.replay_short_tails, open_episode=run.replay_open_episode)


def plan_dims(spec: RunSpec) -> EnvDims:
    """What the plan sizes the replay and networks with, without making a DMC env: the stacked
    frames at the rendered size, the task's action size (``envs.dmc.ACTION_DIMS``) and the
    config's action repeat."""
    env_cfg = env_config(spec)
    size = env_cfg.render_size or env_cfg.image_size
    actions = pixel_reach.ACTION_DIM if env_cfg.task == pixel_reach.TASK else action_dim(env_cfg.task)
    return EnvDims((3 * env_cfg.frame_stack, size, size), actions, None, env_cfg.action_repeat)
