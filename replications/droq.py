"""Wattanawong & Mo 2022 (regularized SAC, with DroQ) on MuJoCo and on a driving task:
protocols/droq.toml; sources in docs/references/droq.md.

Every arm is a delta on one SAC config (agents/sac.py). What a task's ``env.suite`` decides is
the trainer: MuJoCo tasks run the standard off-policy trainer (one env, UTD = critic updates per
env step); driving tasks run the parallel-collector trainer (``run.num_collectors`` = a processes,
UTD = ``agent.update`` calls per collection round of a transitions, the study's unit), where the
agent's own ``utd`` moves into the trainer's schedule and the agent takes one step per call.

``run.utd_schedule`` (``[[env_steps_from, utd], ...]``) replaces the fixed UTD on either trainer:
the study's proposal of high UTD early and low UTD late (Wattanawong & Mo 2022 §5.3, Fig. 8;
docs/references/droq.md#study-claims).

Both trainers report their cost in done.json (``Paper.report_cost``, harness/costs.py): wall time
split into collection, updates and evaluation, updates per second, parameter counts and peak
memory, which the report tabulates beside the returns (the study's point: sample efficiency
costs compute).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np
import torch

from agents.replay import ReplayConfig
from agents.sac import Actor, SACAgent, SACConfig
from envs import EnvDims
from harness.collectors import ParallelCollectorTrainer
from harness.configs import config_from
from harness.costs import cost_figures
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from harness.seeding import seed_stream
from protocols.settings import RunSettings
from replications.redq import make_agent, network_bytes

LEARNING_DISABLED = {"agent": {"lr": 0.0}, "run": {"seed_frames": "budget"}}
"""The ci control (replicate/lr0_control.py): lr 0, and no gradient steps, which could not move
the policy anyway (driving: warm-up to the budget, so collectors act at random throughout)."""

SUITES = ("mujoco", "driving")
SUITE_KEYS = {"suite", "id", "full_observation", "sim"}
"""Env settings that choose the env; the rest of a driving env table goes to make_driving."""


def suite(spec: RunSpec) -> str:
    s = spec.settings["env"].get("suite", "mujoco")
    if s not in SUITES:
        raise ValueError(f"env.suite must be one of {', '.join(SUITES)}, got {s!r}")
    return s


def agent_config(spec: RunSpec, run: RunSettings) -> SACConfig:
    """The SAC config; on driving tasks the agent takes one critic step per ``update`` call (the
    trainer's schedule owns G: the agent table's ``utd``, or ``run.utd_schedule``)."""
    agent = dict(spec.settings["agent"])
    if suite(spec) == "driving":
        agent["utd"] = 1
    return config_from(SACConfig, agent, device=spec.device).validate()


def env_kwargs(spec: RunSpec) -> dict[str, Any]:
    return {k: v for k, v in spec.settings["env"].items() if k not in SUITE_KEYS}


def driving_config(spec: RunSpec):
    """The config class that reads a driving task's env table (HighwayDrivingConfig, or
    CarlaConfig for ``sim = "carla"``)."""
    sim = spec.settings["env"].get("sim", "highway")
    if sim not in ("highway", "carla"):
        raise ValueError(f"env.sim: {sim!r} is not a driving simulator (one of: highway, carla)")
    if sim == "carla":
        from envs.carla_env import CarlaConfig

        return CarlaConfig
    from envs.driving import HighwayDrivingConfig

    return HighwayDrivingConfig


def check_driving_env(spec: RunSpec) -> None:
    """ValueError (one line: the key, its value and the range) for a driving env table its
    config refuses: an unknown key, a value of another type, outside its range, or not finite."""
    config_from(driving_config(spec), env_kwargs(spec)).validate()


def make_env_fn(spec: RunSpec):
    """A picklable ``make_env(seed)`` for the run's task."""
    env = spec.settings["env"]
    if suite(spec) == "mujoco":
        from envs.mujoco import make_mujoco

        return functools.partial(make_mujoco, env["id"], full_observation=bool(env.get("full_observation", False)))
    from envs.driving import make_driving

    return functools.partial(make_driving, env.get("sim", "highway"), **env_kwargs(spec))


def replay_config(spec: RunSpec, run: RunSettings, dims: EnvDims) -> ReplayConfig:
    """Slots = transitions + one per episode; MuJoCo episodes last at least ~10 steps."""
    return ReplayConfig(capacity=run.replay_capacity(spec.budget, shortest_episode=10), obs_shape=(dims.obs_dim,),
                        action_dim=dims.action_dim, discount=run.discount)


# ----------------------------------------------------------------------------- driving side
class ActorPolicy:
    """What a collector runs: SAC's actor alone, refreshed from the learner's broadcast actor
    weights (critics never cross the process boundary: REDQ's ten would dominate every round)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int, depth: int, log_std_bounds, seed: int) -> None:
        torch.set_num_threads(1)
        self.actor = Actor(obs_dim, action_dim, hidden, depth, tuple(log_std_bounds))
        self.generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def act(self, obs: np.ndarray, agent_steps: int, eval_mode: bool) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32).unsqueeze(0)
        if eval_mode:
            return torch.tanh(self.actor(obs_t)[0])[0].numpy().astype(np.float32)
        return self.actor.sample(obs_t, self.generator)[0][0].numpy().astype(np.float32)

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])


def make_actor_policy(obs_dim: int, action_dim: int, hidden: int, depth: int, log_std_bounds, seed: int,
                      collector: int) -> ActorPolicy:
    return ActorPolicy(obs_dim, action_dim, hidden, depth, log_std_bounds, seed_stream(seed, "collector_policy", collector))


def actor_state(agent: SACAgent) -> dict:
    return {"actor": {k: v.detach().cpu() for k, v in agent.actor.state_dict().items()}}


class DroQCollectorTrainer(ParallelCollectorTrainer):
    """The parallel-collector trainer with SAC's actor in the collectors, plus its cost figures
    (collectors' memory included)."""

    @classmethod
    def collector_policy(cls, parts):
        cfg, dims = parts.agent_config, parts.dims
        return (functools.partial(make_actor_policy, dims.obs_dim, dims.action_dim, cfg.hidden, cfg.depth,
                                  cfg.log_std_bounds, parts.spec.seed), actor_state)

    def final_figures(self) -> dict[str, Any]:
        out = cost_figures(self, self.agent)
        out["cost"].update({k: v for k, v in self.cost_summary().items() if k not in out["cost"]})
        rss = 0
        if self.pool is not None:
            import psutil

            for p in self.pool.procs:
                try:
                    rss += psutil.Process(p.pid).memory_info().rss
                except (psutil.NoSuchProcess, ValueError):
                    pass
        out["collectors_rss_bytes"] = int(rss)
        return out


# ---------------------------------------------------------------------------------- registry
def trainer(spec: RunSpec) -> type:
    """MuJoCo tasks: one env and its replay; driving tasks: ``run.num_collectors`` collectors."""
    return DroQCollectorTrainer if suite(spec) == "driving" else OffPolicyTrainer


def refuse(spec: RunSpec) -> None:
    """Fail at planning, in one line, on a driving env table its config refuses, or when the
    CARLA task has no server to talk to."""
    if suite(spec) == "driving":
        check_driving_env(spec)
    if suite(spec) != "driving" or spec.settings["env"].get("sim", "highway") != "carla":
        return
    from envs.carla_env import CarlaConfig, CarlaUnavailable, connect

    names = {f.name for f in dataclasses.fields(CarlaConfig)}
    cfg = CarlaConfig(**{k: v for k, v in env_kwargs(spec).items() if k in names}).validate()
    try:
        connect(cfg)
    except CarlaUnavailable as e:
        raise ValueError(str(e)) from None


def settings_configs(spec: RunSpec) -> dict:
    """The agent table is a SACConfig (on driving tasks ``utd`` belongs to the trainer's schedule);
    the env table chooses the env (SUITE_KEYS) or, on driving tasks, is make_driving's keywords
    (the fields of :func:`driving_config`)."""
    if suite(spec) == "driving":
        return {"agent": (SACConfig, frozenset({"utd"})), "env": driving_config(spec)}
    return {"agent": (SACConfig, frozenset())}


PAPER = Paper("droq", trainer, agent_config, make_env=make_env_fn, make_agent=make_agent, replay=replay_config,
              network_bytes=network_bytes, refuse=refuse, report_cost=True, learning_disabled=LEARNING_DISABLED,
              settings_configs=settings_configs)
