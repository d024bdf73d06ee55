"""A driving task that runs on CPUs, standing in for the CARLA lane task of Wattanawong & Mo 2022
(docs/references/droq.md#carla-protocol).

CARLA needs its own GPU server. highway-env's ``racetrack-v0`` (a kinematic bicycle car on a
closed two-lane track with one IDM car ahead) is the closest real simulator that installs from
PyPI and steps on a laptop core: continuous steering and throttle, leaving the road or crashing
ends the episode, and a time limit truncates it. :func:`make_driving` is the one factory; pass
``sim="carla"`` for the real thing (``envs/carla_env.py``) when a CARLA server is at hand.

Observation ("lane", the default): a flat float32 state in the spirit of gym_carla's ``state``
vector (lateral offset, heading error, speed, car in front), computed from the simulator in
numpy. highway-env's own observers build pandas frames or rasterise every lane each step and
cap the env at 60-90 steps/s; this one keeps it near the simulator's own speed.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from envs import ranged

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # highway-env imports pygame

LOOKAHEAD_M = (10.0, 20.0, 30.0)
"""Distances along the lane at which the heading of the road ahead is observed."""
NEIGHBOURS = 2
"""Other cars observed, nearest first (the racetrack holds one IDM car, sometimes two)."""
PERCEPTION_M = 50.0
"""Range beyond which another car reads as absent."""


@dataclass(frozen=True)
class HighwayDrivingConfig:
    """Task settings for the racetrack stand-in. Defaults follow the study's CARLA run where the
    two simulators share a notion (episode length 250 decisions), highway-env's elsewhere."""

    track: str = "racetrack-v0"
    """Registered highway-env racetrack id; only the two-lane ``racetrack-v0`` map is wired."""
    throttle: bool = True
    """Control acceleration as well as steering (action [throttle, steer]); False: steer only,
    at the track's speed, as highway-env's racetrack-v0 ships."""
    observation: str = "lane"
    """"lane": the flat state described in the module docstring; "occupancy": highway-env's
    racetrack occupancy grid (presence, on_road; 12 x 12), flattened (slow: ~60 steps/s)."""
    max_episode_steps: int = ranged(250, 1, 1_000_000)
    """Decisions before truncation (the study's gym_carla ``max_time_episode``)."""
    simulation_frequency: int = ranged(15, 1, 1000)
    """Physics steps per simulated second (highway-env default)."""
    policy_frequency: int = ranged(5, 1, 1000)
    """Decisions per simulated second; each decision holds for 3 physics steps."""
    target_speed: float = ranged(10.0, 0.01, 100)
    """m/s the speed reward saturates at (the track's speed limit)."""
    max_speed: float = ranged(15.0, 0.01, 100)
    """m/s the ego car cannot exceed (the study's desired speed); it cannot reverse."""
    speed_weight: float = ranged(0.5, 0, 100)
    """Weight of the progress term on_road * clip(v_along_lane / target_speed, 0, 1) added to
    racetrack's own reward (lane centring, action cost, collision); ignored without throttle,
    where the car cannot stop and the native reward is already the task."""
    other_vehicles: int = ranged(1, 0, 20)
    """highway-env's ``other_vehicles`` (1 places the car ahead)."""

    def validate(self) -> "HighwayDrivingConfig":
        if self.track != "racetrack-v0":
            raise ValueError(f"track must be 'racetrack-v0', got {self.track!r}")
        if self.observation not in ("lane", "occupancy"):
            raise ValueError(f"observation must be 'lane' or 'occupancy', got {self.observation!r}")
        if self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {self.max_episode_steps}")
        if self.simulation_frequency % self.policy_frequency:
            raise ValueError(f"policy_frequency: {self.policy_frequency} does not divide simulation_frequency "
                             f"{self.simulation_frequency} (each decision holds a whole number of physics steps)")
        if not 0.0 < self.target_speed <= self.max_speed:
            raise ValueError(f"target_speed: {self.target_speed} is outside the allowed range (0, max_speed = "
                             f"{self.max_speed}]")
        return self


OBS_BOUND = 10.0
"""Observations are clipped to [-OBS_BOUND, OBS_BOUND] (every feature is O(1) by design)."""


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _racetrack_class(own_observation: bool) -> type:
    """highway-env's RacetrackEnv, with its per-step observer silenced when this wrapper builds
    its own (the native occupancy grid costs ~15 ms a step even when nobody reads it)."""
    from highway_env.envs.racetrack_env import RacetrackEnv  # heavy (pandas, pygame)

    if not own_observation:
        return RacetrackEnv

    class _Silent:
        def __init__(self, env: Any) -> None:
            self.env = env

        def space(self) -> gym.spaces.Box:
            return gym.spaces.Box(0.0, 0.0, shape=(0,), dtype=np.float32)

        def observe(self) -> np.ndarray:
            return np.zeros(0, dtype=np.float32)

    class QuietRacetrack(RacetrackEnv):
        def define_spaces(self) -> None:
            super().define_spaces()
            self.observation_type = _Silent(self)
            self.observation_space = self.observation_type.space()

    return QuietRacetrack


class HighwayDrivingEnv(gym.Env):
    """highway-env's racetrack behind the house env contract: actions in [-1, 1], flat float32
    observations, ``terminated`` (crash or off road) kept apart from ``truncated`` (time limit),
    ``action_repeat`` = 1, all randomness from ``reset(seed=)``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}
    action_repeat = 1

    def __init__(self, cfg: HighwayDrivingConfig = HighwayDrivingConfig(), render_mode: str | None = None) -> None:
        self.cfg = cfg.validate()
        self.render_mode = render_mode
        action: dict[str, Any] = {"type": "ContinuousAction", "longitudinal": cfg.throttle, "lateral": True,
                                  "speed_range": [0.0, cfg.max_speed]}
        config: dict[str, Any] = {
            "action": action,
            "simulation_frequency": cfg.simulation_frequency,
            "policy_frequency": cfg.policy_frequency,
            # The wrapper counts decisions itself; the inner clock (float seconds) never fires.
            "duration": 10.0 * cfg.max_episode_steps / cfg.policy_frequency,
            "other_vehicles": cfg.other_vehicles,
            "terminate_off_road": True,
        }
        self.sim = _racetrack_class(cfg.observation == "lane")(config=config, render_mode=render_mode)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=self.sim.action_space.shape, dtype=np.float32)
        obs_dim = 8 + 2 * len(LOOKAHEAD_M) + 5 * NEIGHBOURS if cfg.observation == "lane" else int(
            np.prod(self.sim.observation_space.shape))
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(obs_dim,), dtype=np.float32)
        self._steps = 0

    # -- observation -------------------------------------------------------------------------

    def _lane_ahead(self, lane_index: tuple, longitudinal: float, distance: float) -> float:
        """Heading of the road ``distance`` metres ahead, following the track's lane graph (each
        node of the racetrack has one successor, so no choice and no RNG is involved)."""
        net = self.sim.road.network
        _from, _to, _id = lane_index
        s = longitudinal + distance
        lane = net.get_lane(lane_index)
        for _ in range(16):
            if s <= lane.length:
                break
            s -= lane.length
            _from, _to = _to, next(iter(net.graph[_to]))
            lanes = net.graph[_from][_to]
            lane = lanes[min(_id, len(lanes) - 1)]
        return lane.heading_at(s)

    def _observe(self) -> np.ndarray:
        if self.cfg.observation == "occupancy":
            grid = np.asarray(self.sim.observation_type.observe(), dtype=np.float32).reshape(-1)
            return np.clip(grid, -OBS_BOUND, OBS_BOUND)
        ego = self.sim.vehicle
        lane = ego.lane
        long, lat = lane.local_coordinates(ego.position)
        err = _wrap(ego.heading - lane.heading_at(long))
        feats = [
            ego.position[0] / 100.0, ego.position[1] / 100.0, math.cos(ego.heading), math.sin(ego.heading),
            ego.speed / self.cfg.target_speed, lat / lane.width_at(long), math.sin(err), math.cos(err),
        ]
        for d in LOOKAHEAD_M:
            ahead = _wrap(self._lane_ahead(ego.lane_index, long, d) - ego.heading)
            feats += [math.sin(ahead), math.cos(ahead)]
        c, s = math.cos(ego.heading), math.sin(ego.heading)
        rot = np.array([[c, s], [-s, c]])  # world -> ego frame
        others = sorted((v for v in self.sim.road.vehicles if v is not ego),
                        key=lambda v: float(np.linalg.norm(v.position - ego.position)))
        for k in range(NEIGHBOURS):
            if k < len(others) and np.linalg.norm(others[k].position - ego.position) < PERCEPTION_M:
                dp = rot @ (others[k].position - ego.position) / PERCEPTION_M
                dv = rot @ (others[k].velocity - ego.velocity) / self.cfg.target_speed
                feats += [1.0, dp[0], dp[1], dv[0], dv[1]]
            else:
                feats += [0.0] * 5
        return np.clip(np.asarray(feats, dtype=np.float32), -OBS_BOUND, OBS_BOUND)

    # -- gymnasium API -----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.sim.reset(seed=seed)
        self._steps = 0
        return self._observe(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = np.clip(np.asarray(action, dtype=np.float32).reshape(self.action_space.shape), -1.0, 1.0)
        _, reward, terminated, _, info = self.sim.step(action)
        self._steps += 1
        ego = self.sim.vehicle
        long, _ = ego.lane.local_coordinates(ego.position)
        v_along = ego.speed * math.cos(_wrap(ego.heading - ego.lane.heading_at(long)))
        if self.cfg.throttle and self.cfg.speed_weight:
            reward += self.cfg.speed_weight * float(ego.on_road) * min(max(v_along / self.cfg.target_speed, 0.0), 1.0)
        truncated = self._steps >= self.cfg.max_episode_steps and not terminated
        out = {"speed": float(ego.speed), "crashed": bool(ego.crashed), "on_road": bool(ego.on_road),
               "rewards": info.get("rewards", {})}
        return self._observe(), float(reward), bool(terminated), bool(truncated), out

    def render(self) -> np.ndarray | None:
        return self.sim.render()

    def close(self) -> None:
        self.sim.close()


def make_driving(sim: str = "highway", seed: int | None = None, **kwargs: Any) -> gym.Env:
    """The one driving factory: ``sim="highway"`` (CPU stand-in, kwargs = HighwayDrivingConfig
    fields plus render_mode) or ``sim="carla"`` (kwargs = CarlaConfig fields; host and port name
    the server). ``seed`` seeds the action-space sampler; episodes are seeded by ``reset(seed=)``.
    ``functools.partial(make_driving, "highway", **kw)`` is a picklable ``make_env(seed)``."""
    if sim == "highway":
        render_mode = kwargs.pop("render_mode", None)
        env: gym.Env = HighwayDrivingEnv(HighwayDrivingConfig(**kwargs), render_mode=render_mode)
    elif sim == "carla":
        from envs.carla_env import CarlaConfig, CarlaEnv

        cfg = CarlaConfig(**kwargs)
        env = CarlaEnv(cfg.host, cfg.port, cfg)
    else:
        raise ValueError(f"sim must be 'highway' or 'carla', got {sim!r}")
    if seed is not None:
        env.action_space.seed(seed)
    return env
