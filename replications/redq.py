"""REDQ (Chen et al. 2021) on gymnasium MuJoCo: every arm is a SACConfig delta in protocols/redq.toml.

SAC, SAC-20, REDQ and its N/M/G ablations all run :class:`agents.sac.SACAgent` in the standard
off-policy trainer, which takes ``run.random_steps`` uniform actions and starts updating at
``run.seed_frames`` (REDQ: 5000 of each), and logs REDQ's normalized Q bias at every evaluation
because the agent has ``q_estimate``. Its cost figures (parameters, peak RSS) go to done.json, as
DroQ's do, so the report's cost table has no gaps.
"""

from __future__ import annotations

import functools

from agents.replay import ReplayConfig
from agents.sac import SACAgent, SACConfig, network_bytes as sac_network_bytes
from envs import EnvDims
from envs.mujoco import make_mujoco
from harness.configs import config_from
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from protocols.settings import RunSettings, did_you_mean

ENV_SETTINGS = frozenset({"full_observation"})
"""Env settings a protocol may give; anything else is a typo, refused at plan time."""


def make_env(spec: RunSpec):
    """``make_env(seed)`` for the run's gymnasium task."""
    env = dict(spec.settings["env"])
    unknown = set(env) - ENV_SETTINGS
    if unknown:
        raise ValueError(f"unknown env setting(s): {', '.join(sorted(unknown))}"
                         f"{did_you_mean(sorted(unknown)[0], ENV_SETTINGS)}")
    return functools.partial(make_mujoco, spec.task, full_observation=bool(env.get("full_observation", False)))


def agent_config(spec: RunSpec, run: RunSettings) -> SACConfig:
    """The arm's SACConfig, validated: N < M, M < 1, G < 1 or dropout outside [0, 1) raise here,
    so ``--dry-run`` and the sweep's plan refuse them before any run starts."""
    return config_from(SACConfig, {**spec.settings["agent"], "discount": run.discount}, device=spec.device).validate()


def make_agent(cfg: SACConfig, dims: EnvDims, spec: RunSpec) -> SACAgent:
    """SAC with the task's action bounds (the critics' action units)."""
    return SACAgent(dims.obs_dim, dims.action_dim, cfg, seed=spec.seed, action_bounds=dims.action_bounds)


def replay_config(spec: RunSpec, run: RunSettings, dims: EnvDims) -> ReplayConfig:
    """Slots for every transition the budget can store: T transitions need at most 2T slots,
    since every episode (one extra slot each) holds at least one transition."""
    return ReplayConfig(capacity=run.replay_capacity(spec.budget, shortest_episode=1), obs_shape=(dims.obs_dim,),
                        action_dim=dims.action_dim, n_step=run.n_step, discount=run.discount)


def network_bytes(cfg: SACConfig, dims: EnvDims) -> int:
    return sac_network_bytes(cfg, dims.obs_dim, dims.action_dim)


# Learning disabled for replicate.lr0_control: with lr 0 no gradient step changes a network, so
# the control also skips them (the whole budget is seed phase) and costs only env steps.
LEARNING_DISABLED = {"agent": {"lr": 0.0}, "run": {"seed_frames": "budget"}}


def settings_configs(spec: RunSpec) -> dict:
    """The agent table is a SACConfig (``discount`` comes from ``run.discount``); the env table
    has one key (ENV_SETTINGS), read by ``make_env``."""
    return {"agent": (SACConfig, frozenset({"discount"}))}


PAPER = Paper("redq", OffPolicyTrainer, agent_config, make_env=make_env, make_agent=make_agent,
              replay=replay_config, network_bytes=network_bytes, report_cost=True,
              learning_disabled=LEARNING_DISABLED, settings_configs=settings_configs)
