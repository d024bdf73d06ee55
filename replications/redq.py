"""REDQ (Chen et al. 2021) on gymnasium MuJoCo: every arm is a SACConfig delta in protocols/redq.toml.

SAC, SAC-20, REDQ and its N/M/G ablations all run :class:`agents.sac.SACAgent` in the standard
off-policy trainer, which takes ``run.random_steps`` uniform actions and starts updating at
``run.seed_frames`` (REDQ: 5000 of each), and logs REDQ's normalized Q bias at every evaluation
because the agent has ``q_estimate``.
"""

from __future__ import annotations

import torch

from agents.replay import ReplayConfig, replay_bytes
from agents.sac import SACAgent, SACConfig, network_bytes
from envs.mujoco import make_mujoco
from harness.configs import config_from
from envs import probe
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from protocols.settings import RunSettings, did_you_mean
from replications.droq import cost_figures

ENV_SETTINGS = frozenset({"full_observation"})
"""Env settings a protocol may give; anything else is a typo, refused at plan time."""


def env_factory(spec: RunSpec):
    env = dict(spec.settings["env"])
    unknown = set(env) - ENV_SETTINGS
    if unknown:
        raise ValueError(f"unknown env setting(s): {', '.join(sorted(unknown))}"
                         f"{did_you_mean(sorted(unknown)[0], ENV_SETTINGS)}")
    full = bool(env.get("full_observation", False))
    return lambda seed: make_mujoco(spec.task, seed, full_observation=full)  # noqa: E731


def agent_config(spec: RunSpec) -> SACConfig:
    """The arm's SACConfig, validated: N < M, M < 1, G < 1 or dropout outside [0, 1) raise here,
    so ``--dry-run`` and the sweep's plan refuse them before any run starts."""
    agent = {**spec.settings["agent"], "discount": RunSettings.of(spec.settings).discount}
    return config_from(SACConfig, agent, device=spec.device).validate()


def replay_config(spec: RunSpec, obs_dim: int, action_dim: int) -> ReplayConfig:
    """Slots for every transition the budget can store: T transitions need at most 2T slots,
    since every episode (one extra slot each) holds at least one transition."""
    run = RunSettings.of(spec.settings)
    return ReplayConfig(capacity=run.replay_capacity(spec.budget, shortest_episode=1), obs_shape=(obs_dim,),
                        action_dim=action_dim, n_step=run.n_step, discount=run.discount)


def _probe(spec: RunSpec) -> tuple[int, int, tuple]:
    """Observation and action sizes, and the task's action bounds (the critics' action units)."""
    dims = probe(env_factory(spec))
    return dims.obs_dim, dims.action_dim, dims.action_bounds


class REDQTrainer(OffPolicyTrainer):
    """The standard off-policy trainer, plus its cost figures (parameters, peak RSS) in done.json,
    as DroQ's trainer gives them, so the report's cost table has no gaps."""

    def final_figures(self) -> dict:
        return cost_figures(self, self.agent)


def build_trainer(spec: RunSpec) -> OffPolicyTrainer:
    cfg = agent_config(spec)
    obs_dim, action_dim, bounds = _probe(spec)
    agent = SACAgent(obs_dim, action_dim, cfg, seed=spec.seed, action_bounds=bounds)
    replay_device = spec.device if torch.device(spec.device).type == "cuda" else "cpu"
    return REDQTrainer(env_factory(spec), agent, replay_config(spec, obs_dim, action_dim),
                       RunSettings.of(spec.settings), spec.seed, replay_device)


def plan_figures(spec: RunSpec) -> dict:
    """What --dry-run shows: G critic updates per env step after the seed frames, and the replay."""
    cfg = agent_config(spec)
    obs_dim, action_dim, _ = _probe(spec)
    seed = RunSettings.of(spec.settings).seed_frames
    updates = max(0, spec.budget - seed) * cfg.utd
    return {"updates": updates, "replay_bytes": replay_bytes(replay_config(spec, obs_dim, action_dim)),
            "network_bytes": network_bytes(cfg, obs_dim, action_dim)}


# Learning disabled for replicate.lr0_control: with lr 0 no gradient step changes a network, so
# the control also skips them (the whole budget is seed phase) and costs only env steps.
LEARNING_DISABLED = {"agent": {"lr": 0.0}, "run": {"seed_frames": "budget"}}

def settings_configs(spec: RunSpec) -> dict:
    """The agent table is a SACConfig (``discount`` comes from ``run.discount``); the env table
    has one key (ENV_SETTINGS), read by ``env_factory``."""
    return {"agent": (SACConfig, frozenset({"discount"}))}


PAPER = Paper("redq", build_trainer, plan_figures, LEARNING_DISABLED, settings_configs=settings_configs)
