"""The CARLA lane task of Wattanawong & Mo 2022 (docs/references/droq.md#carla-protocol), for
machines that have a CARLA server.

The study ran gym_carla's ``carla-v0`` (CARLA 0.9.6, task "Lane") on one GPU per env. This adapter
talks to a running CARLA server through the ``carla`` client package, imported only when an env
is built, so the rest of the project never needs it. Without a server (or the package) it fails at
once with one line that says what to do, instead of hanging in the client's own retry loop.

Observation: gym_carla's ``state`` vector (lateral distance to the lane centre, heading error,
speed, distance to the car in front), float32. Action [acceleration, steer] in [-1, 1], split into
throttle/brake as gym_carla does. Reward: gym_carla's lane-task terms (collision, speed, steering,
lateral offset, over-speed), weights as in its source, computed here from the same quantities.
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from envs import ranged


class CarlaUnavailable(ConnectionError):
    """No CARLA server answered, or the ``carla`` client package is not installed."""


@dataclass(frozen=True)
class CarlaConfig:
    """Defaults are the study's gym_carla settings (docs/references/droq.md#carla-protocol)."""

    host: str = "localhost"
    """Address of the CARLA server (``CarlaUE4.sh`` listens on port 2000 by default)."""
    port: int = ranged(2000, 1, 65535)
    """RPC port of the server; the study ran three servers on 2021/2023/2025."""
    timeout_s: float = ranged(5.0, 0.01, 3600)
    """Seconds to wait for the server before giving up with :class:`CarlaUnavailable`."""
    task_mode: str = "Lane"
    """gym_carla task; only lane following is wired."""
    max_episode_steps: int = ranged(250, 1, 1_000_000)
    """gym_carla ``max_time_episode``."""
    dt: float = ranged(0.025, 0.001, 10)
    """Seconds per synchronous tick (gym_carla ``dt``)."""
    desired_speed: float = ranged(15.0, 0.01, 100)
    """m/s the speed reward aims at (gym_carla ``desired_speed``)."""
    obs_size: tuple[int, int] = ranged((160, 100), 1, 4096)
    """Pixels of gym_carla's bird-eye/camera images, recorded for the protocol; this adapter
    observes the state vector, so it renders no image."""
    out_lane_thres: float = ranged(2.0, 0.01, 100)
    """Metres off the lane centre that end the episode (gym_carla ``out_lane_thres``)."""
    town: str = "Town03"
    """Map loaded on connect (gym_carla ``town``)."""

    def validate(self) -> "CarlaConfig":
        if self.task_mode != "Lane":
            raise ValueError(f"task_mode must be 'Lane', got {self.task_mode!r}")
        if not 0 < self.port < 65536:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if self.timeout_s <= 0 or self.dt <= 0 or self.max_episode_steps < 1:
            raise ValueError("timeout_s, dt and max_episode_steps must be positive")
        return self


def _unavailable(cfg: CarlaConfig, why: str) -> CarlaUnavailable:
    return CarlaUnavailable(
        f"no CARLA server answered at {cfg.host}:{cfg.port} within {cfg.timeout_s:g} s ({why}); "
        "start CarlaUE4.sh there, or set env.host/env.port of the task (protocols/droq.toml) to a running server"
    )


def connect(cfg: CarlaConfig):
    """A ``carla.Client`` bound to a live server, or :class:`CarlaUnavailable` in timeout_s.

    A plain TCP probe comes first: the client library otherwise blocks for its full timeout on
    every call and reports a multi-line RPC error."""
    try:
        import carla  # noqa: PLC0415 (optional dependency)
    except ImportError:
        raise CarlaUnavailable(
            f"the 'carla' client package is not installed, so no CARLA server at {cfg.host}:{cfg.port} "
            "can be reached; pip install carla (matching the server version) and start CarlaUE4.sh"
        ) from None
    try:
        with socket.create_connection((cfg.host, cfg.port), timeout=cfg.timeout_s):
            pass
    except OSError as err:
        raise _unavailable(cfg, type(err).__name__) from None
    client = carla.Client(cfg.host, cfg.port)
    client.set_timeout(cfg.timeout_s)
    try:
        client.get_server_version()
    except RuntimeError as err:
        raise _unavailable(cfg, str(err).splitlines()[0] if str(err) else "RPC time-out") from None
    return client


class CarlaEnv(gym.Env):
    """One ego car following its lane in a synchronous CARLA world (gym_carla's Lane task)."""

    action_repeat = 1
    metadata = {"render_modes": []}

    def __init__(self, host: str = "localhost", port: int = 2000, cfg: CarlaConfig | None = None) -> None:
        base = cfg if cfg is not None else CarlaConfig()
        self.cfg = CarlaConfig(**{**base.__dict__, "host": host, "port": port}).validate()
        self.client = connect(self.cfg)
        import carla  # noqa: PLC0415 (connect() proved it importable)

        self._carla = carla
        self.world = self.client.load_world(self.cfg.town)
        settings = self.world.get_settings()
        settings.synchronous_mode = True
        settings.fixed_delta_seconds = self.cfg.dt
        self.world.apply_settings(settings)
        self.map = self.world.get_map()
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)
        self.ego = None
        self.collision = None
        self._collided = False
        self._steps = 0

    def _destroy(self) -> None:
        for actor in (self.collision, self.ego):
            if actor is not None:
                actor.destroy()
        self.ego = self.collision = None

    def _state(self) -> tuple[np.ndarray, float, float]:
        """(obs, lateral distance, speed) from the ego transform and its nearest lane waypoint."""
        tf, vel = self.ego.get_transform(), self.ego.get_velocity()
        wp = self.map.get_waypoint(tf.location)
        yaw, lane_yaw = math.radians(tf.rotation.yaw), math.radians(wp.transform.rotation.yaw)
        dx, dy = tf.location.x - wp.transform.location.x, tf.location.y - wp.transform.location.y
        lateral = -math.sin(lane_yaw) * dx + math.cos(lane_yaw) * dy
        delta_yaw = (yaw - lane_yaw + math.pi) % (2 * math.pi) - math.pi
        speed = math.hypot(vel.x, vel.y)
        front = 30.0  # gym_carla: distance to the car ahead, capped
        for other in self.world.get_actors().filter("vehicle.*"):
            if other.id == self.ego.id:
                continue
            d = other.get_location().distance(tf.location)
            ahead = math.cos(yaw) * (other.get_location().x - tf.location.x) + math.sin(yaw) * (
                other.get_location().y - tf.location.y)
            if ahead > 0 and d < front:
                front = d
        return np.array([lateral, -delta_yaw, speed, front], dtype=np.float32), lateral, speed

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._destroy()
        spawns = self.map.get_spawn_points()
        bp = self.world.get_blueprint_library().filter("vehicle.lincoln*")[0]
        order = self.np_random.permutation(len(spawns))
        for k in order:
            self.ego = self.world.try_spawn_actor(bp, spawns[int(k)])
            if self.ego is not None:
                break
        if self.ego is None:
            raise RuntimeError("CARLA could not spawn the ego vehicle at any spawn point")
        sensor_bp = self.world.get_blueprint_library().find("sensor.other.collision")
        self.collision = self.world.spawn_actor(sensor_bp, self._carla.Transform(), attach_to=self.ego)
        self._collided = False
        self.collision.listen(lambda event: setattr(self, "_collided", True))
        self.world.tick()
        self._steps = 0
        return self._state()[0], {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        acc, steer = (float(x) for x in np.clip(action, -1.0, 1.0))
        throttle, brake = (acc, 0.0) if acc > 0 else (0.0, -acc)
        self.ego.apply_control(self._carla.VehicleControl(throttle=throttle, steer=steer, brake=brake))
        self.world.tick()
        self._steps += 1
        obs, lateral, speed = self._state()
        out_of_lane = abs(lateral) > self.cfg.out_lane_thres
        # gym_carla lane reward: 200 r_collision + 1 lspeed_lon + 10 r_fast + 1 r_out + 5 r_steer
        # + 0.2 r_lat - 0.1, each term from the same quantities.
        lspeed_lon = speed * math.cos(float(obs[1]))
        r_fast = -1.0 if lspeed_lon > self.cfg.desired_speed else 0.0
        r_lat = -abs(steer) * lspeed_lon**2
        reward = (200.0 * -float(self._collided) + lspeed_lon + 10.0 * r_fast - float(out_of_lane)
                  + 5.0 * -(steer**2) + 0.2 * r_lat - 0.1)
        terminated = self._collided or out_of_lane
        truncated = self._steps >= self.cfg.max_episode_steps and not terminated
        return obs, float(reward), bool(terminated), bool(truncated), {"speed": speed}

    def close(self) -> None:
        self._destroy()
        settings = self.world.get_settings()
        settings.synchronous_mode = False
        self.world.apply_settings(settings)
