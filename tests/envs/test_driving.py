"""The CPU driving stand-in (highway-env racetrack) and the CARLA adapter's failure path."""

from __future__ import annotations

import importlib.util
import socket
import sys
import types

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envs.carla_env import CarlaConfig, CarlaEnv, CarlaUnavailable
from envs.driving import HighwayDrivingConfig, make_driving

needs_highway = pytest.mark.skipif(importlib.util.find_spec("highway_env") is None,
                                   reason="highway-env not installed (pip install 'replicate-rl[driving]')")


def rollout(env, seed: int, steps: int, action_seed: int = 0):
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out.append(np.concatenate([obs, [reward, terminated, truncated]]))
        if terminated or truncated:
            out.append(env.reset()[0])
    return np.concatenate(out)


@needs_highway
@pytest.mark.parametrize("observation", ["lane", "occupancy"])
def test_env_passes_gymnasium_checker(observation):
    env = make_driving("highway", observation=observation)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert obs.dtype == np.float32 and obs.ndim == 1 and env.observation_space.contains(obs)
    assert env.action_space.shape == (2,) and env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    assert env.action_repeat == 1


@needs_highway
def test_steer_only_has_one_action():
    env = make_driving("highway", throttle=False)
    assert env.action_space.shape == (1,)
    env.step(np.zeros(1))


@needs_highway
def test_same_seed_same_trajectory_other_seed_differs():
    a, b = make_driving("highway"), make_driving("highway")
    np.testing.assert_array_equal(rollout(a, 7, 60), rollout(b, 7, 60))
    assert not np.array_equal(rollout(a, 7, 60)[:50], rollout(b, 8, 60)[:50])


@needs_highway
def test_time_limit_truncates_and_crashes_terminate():
    env = make_driving("highway", max_episode_steps=6)
    env.reset(seed=0)
    flags = [env.step(np.array([0.0, 0.0]))[2:4] for _ in range(6)]
    assert flags[:-1] == [(False, False)] * 5 and flags[-1] == (False, True)  # truncated, not terminated

    env = make_driving("highway", max_episode_steps=250)
    env.reset(seed=0)
    for n in range(1, 251):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 1.0]))  # full throttle, hard right
        if terminated or truncated:
            break
    assert terminated and not truncated and n < 250 and not info["on_road"]


def test_bad_config_and_sim_are_refused():
    with pytest.raises(ValueError):
        HighwayDrivingConfig(observation="pixels").validate()
    with pytest.raises(ValueError, match="sim must be"):
        make_driving("torcs")


def unused_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_carla_without_the_package_fails_in_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "carla", None)  # import carla -> ImportError
    with pytest.raises(CarlaUnavailable) as err:
        CarlaEnv("127.0.0.1", unused_port())
    msg = str(err.value)
    assert "\n" not in msg and "'carla' client package is not installed" in msg and "CarlaUE4.sh" in msg
    assert isinstance(err.value, ConnectionError)


def test_carla_without_a_server_fails_in_one_line(monkeypatch):
    """With the client package present (a module object is enough: the TCP probe comes first),
    a port nobody listens on is reported at once, in one line naming host and port."""
    monkeypatch.setitem(sys.modules, "carla", types.ModuleType("carla"))
    port = unused_port()
    with pytest.raises(CarlaUnavailable) as err:
        make_driving("carla", host="127.0.0.1", port=port, timeout_s=1.0)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"no CARLA server answered at 127.0.0.1:{port} within 1 s")
    assert "start CarlaUE4.sh there, or set env.host/env.port of the task" in msg and "--carla" not in msg


def test_carla_defaults_mirror_the_study():
    cfg = CarlaConfig()
    assert (cfg.task_mode, cfg.max_episode_steps, cfg.dt, cfg.desired_speed, cfg.obs_size) == (
        "Lane", 250, 0.025, 15.0, (160, 100))
