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

Both trainers report their cost in done.json (``final_figures``): wall time split into
collection, updates and evaluation, updates per second, parameter counts and peak memory, which
the report tabulates beside the returns (the study's point: sample efficiency costs compute).
"""

from __future__ import annotations

import dataclasses
import functools
import resource
import sys
from typing import Any

import numpy as np
import torch

from agents.replay import ReplayConfig, replay_bytes
from agents.networks import count_parameters
from agents.sac import Actor, SACAgent, SACConfig, network_bytes
from harness.collectors import CollectorConfig, ParallelCollectorTrainer, utd_at, validate_schedule
from harness.configs import config_from
from envs import probe
from harness.offpolicy import OffPolicyTrainer
from harness.paper import Paper
from harness.runner import RunSpec
from harness.seeding import seed_stream
from protocols.settings import RunSettings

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


def utd_schedule(spec: RunSpec) -> tuple[tuple[int, int], ...]:
    """The run's UTD schedule: ``run.utd_schedule`` when given, else the agent's fixed ``utd``."""
    sched = RunSettings.of(spec.settings).utd_schedule
    if sched is None:
        return ((0, int(spec.settings["agent"].get("utd", 1))),)
    return validate_schedule(list(sched))


def agent_config(spec: RunSpec) -> SACConfig:
    """The SAC config; on driving tasks and under a schedule the agent takes one critic step per
    ``update`` call unless the trainer asks for more (the schedule owns G)."""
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


# ------------------------------------------------------------------------------ MuJoCo side
class ScheduledUTD:
    """A SACAgent whose G follows a schedule of env steps: before each ``update`` call it takes
    the schedule's utd (0: no update). Everything else is the wrapped agent's."""

    def __init__(self, agent: SACAgent, schedule, action_repeat: int = 1) -> None:
        self.agent, self.schedule, self.action_repeat = agent, validate_schedule(schedule), action_repeat

    def update(self, sampler, agent_steps: int) -> dict[str, float]:
        g = utd_at(agent_steps * self.action_repeat, self.schedule)
        if g == 0:
            return {"utd": 0.0}
        if g != self.agent.cfg.utd:
            self.agent.cfg = dataclasses.replace(self.agent.cfg, utd=g)
        return {**self.agent.update(sampler, agent_steps), "utd": float(g)}

    @property
    def updates(self) -> int:
        return self.agent.updates

    def __getattr__(self, name: str):
        return getattr(self.agent, name)


def cost_figures(trainer, agent: SACAgent) -> dict[str, Any]:
    """Where a run's time and memory went: the runner merges this into done.json."""
    c = dict(trainer.cost)
    timed = sum(v for k, v in c.items() if k.endswith("_s"))
    c["updates_per_s"] = trainer.updates / c["update_s"] if c.get("update_s") else 0.0
    c["update_share"] = c["update_s"] / timed if timed else 0.0
    # ru_maxrss is KiB on Linux, bytes on macOS; it is this process's peak since it started.
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * (1 if sys.platform == "darwin" else 1024)
    return {
        "cost": c,
        "parameters": {"actor": count_parameters(agent.actor), "critic": count_parameters(agent.critic),
                       "temperature": 1, "total": count_parameters(agent.actor, agent.critic) + 1},
        "peak_rss_bytes": int(rss),
    }


class DroQTrainer(OffPolicyTrainer):
    """The standard off-policy trainer, plus its cost figures."""

    def final_figures(self) -> dict[str, Any]:
        return cost_figures(self, getattr(self.agent, "agent", self.agent))


def replay_config(spec: RunSpec, obs_dim: int, action_dim: int) -> ReplayConfig:
    """Slots = transitions + one per episode; MuJoCo episodes last at least ~10 steps."""
    run = RunSettings.of(spec.settings)
    return ReplayConfig(capacity=run.replay_capacity(spec.budget, shortest_episode=10), obs_shape=(obs_dim,),
                        action_dim=action_dim, discount=run.discount)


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


def collector_config(spec: RunSpec) -> CollectorConfig:
    run = RunSettings.of(spec.settings)
    return CollectorConfig(
        num_collectors=run.num_collectors, utd_schedule=utd_schedule(spec), warmup_steps=run.seed_frames,
        replay_capacity=run.replay_size, eval_episodes=run.eval_episodes, discount=run.discount,
    ).validate()


class DroQCollectorTrainer(ParallelCollectorTrainer):
    """The parallel-collector trainer, plus its cost figures (collectors' memory included)."""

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
def _probe_carla(spec: RunSpec) -> None:
    """Fail at planning, in one line, when the CARLA task has no server to talk to."""
    from envs.carla_env import CarlaConfig, CarlaUnavailable, connect

    names = {f.name for f in dataclasses.fields(CarlaConfig)}
    cfg = CarlaConfig(**{k: v for k, v in env_kwargs(spec).items() if k in names}).validate()
    try:
        connect(cfg)
    except CarlaUnavailable as e:
        raise ValueError(str(e)) from None


def build_trainer(spec: RunSpec):
    make_env = make_env_fn(spec)
    cfg = agent_config(spec)
    dims = probe(make_env)
    obs_dim, action_dim, ar = dims.obs_dim, dims.action_dim, dims.action_repeat
    bounds = dims.action_bounds  # MuJoCo's; the driving envs' own actions are [-1, 1]
    agent = SACAgent(obs_dim, action_dim, cfg, seed=spec.seed, action_bounds=bounds)
    replay_device = spec.device if torch.device(spec.device).type == "cuda" else "cpu"
    if suite(spec) == "driving":
        policy = functools.partial(make_actor_policy, obs_dim, action_dim, cfg.hidden, cfg.depth,
                                   cfg.log_std_bounds, spec.seed)
        return DroQCollectorTrainer(agent, make_env, policy, collector_config(spec), spec.seed,
                                    policy_state=actor_state, replay_device=replay_device)
    learner = agent
    if RunSettings.of(spec.settings).utd_schedule is not None:
        learner = ScheduledUTD(agent, utd_schedule(spec), ar)
    return DroQTrainer(make_env, learner, replay_config(spec, obs_dim, action_dim), RunSettings.of(spec.settings),
                       spec.seed, replay_device)


def planned_updates(spec: RunSpec) -> int:
    """Critic updates a run will take: the schedule summed over the steps that update."""
    run, sched = RunSettings.of(spec.settings), utd_schedule(spec)
    start = run.seed_frames
    if suite(spec) == "driving":
        # A round of the a collectors ends at env steps a, 2a, ..., up to the first at or past the
        # budget, and takes the utd in force there: count those rounds per schedule entry.
        a = run.num_collectors
        last = -(-spec.budget // a) * a
        ends = [s for s, _ in sched[1:]] + [last + 1]
        return sum(u * _multiples(a, max(s0, start, a), min(s1, last + 1)) for (s0, u), s1 in zip(sched, ends))
    # The off-policy trainer updates at the steps t = seed_frames..budget-1, with the utd in force
    # at t: before t's env step once env_steps >= seed_frames, or after storing t's transition once
    # the replay holds more than seed_frames (run.update_order); the same steps either way.
    bounds = [s for s, _ in sched] + [spec.budget]
    total = 0
    for (s0, u), s1 in zip(sched, bounds[1:]):
        lo, hi = max(s0, start), min(s1, spec.budget)
        total += max(0, hi - lo) * u
    return total


def _multiples(a: int, lo: int, hi: int) -> int:
    """How many multiples of ``a`` lie in [lo, hi)."""
    return max(0, -(-hi // a) - -(-lo // a))


@functools.lru_cache(maxsize=None)
def _mujoco_dims(env_id: str, full_observation: bool) -> tuple[int, int]:
    from envs.mujoco import make_mujoco

    dims = probe(lambda seed: make_mujoco(env_id, seed, full_observation=full_observation))
    return dims.obs_dim, dims.action_dim


def plan_figures(spec: RunSpec) -> dict:
    """What --dry-run shows: critic updates and the replay's memory once full. A CARLA task
    with no server is refused here, so the CLI exits 2 with the adapter's one line."""
    if suite(spec) == "driving":
        check_driving_env(spec)
    if suite(spec) == "driving" and spec.settings["env"].get("sim", "highway") == "carla":
        _probe_carla(spec)
    cfg = agent_config(spec)
    if suite(spec) == "driving":
        obs_dim, action_dim = 24, 2  # the lane observation: 24 floats
        rb = replay_bytes(ReplayConfig(capacity=RunSettings.of(spec.settings).replay_size, obs_shape=(obs_dim,),
                                       action_dim=action_dim))
    else:
        env = spec.settings["env"]
        obs_dim, action_dim = _mujoco_dims(env["id"], bool(env.get("full_observation", False)))
        rb = replay_bytes(replay_config(spec, obs_dim, action_dim))
    return {"updates": planned_updates(spec), "replay_bytes": rb,
            "network_bytes": network_bytes(cfg, obs_dim, action_dim)}


def settings_configs(spec: RunSpec) -> dict:
    """The agent table is a SACConfig (on driving tasks ``utd`` belongs to the trainer's schedule);
    the env table chooses the env (SUITE_KEYS) or, on driving tasks, is make_driving's keywords
    (the fields of :func:`driving_config`)."""
    if suite(spec) == "driving":
        return {"agent": (SACConfig, frozenset({"utd"})), "env": driving_config(spec)}
    return {"agent": (SACConfig, frozenset())}


PAPER = Paper("droq", build_trainer, plan_figures, LEARNING_DISABLED, settings_configs=settings_configs)
