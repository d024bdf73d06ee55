"""MuJoCo adapters: spaces, seeding, action rescaling, MBPO's truncated observations, done flags."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envs.mujoco import SUBSTITUTION, TASKS, make_mujoco

ALL = list(TASKS)


@pytest.mark.parametrize("task", ALL)
def test_spaces_dtypes_and_action_repeat(task):
    env = make_mujoco(task, seed=0)
    obs, _ = env.reset()
    assert env.action_repeat == 1
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert obs.dtype == np.float32 and isinstance(reward, float)
    assert isinstance(terminated, bool) and isinstance(truncated, bool)


@pytest.mark.parametrize("task", ALL)
def test_same_seed_same_trajectory(task):
    def trajectory(seed):
        env = make_mujoco(task, seed=seed)
        first, _ = env.reset()
        actions = [env.action_space.sample() for _ in range(10)]
        return [first] + [env.step(a)[0] for a in actions]

    a, b, c = trajectory(3), trajectory(3), trajectory(4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("task, dim", [("Hopper-v5", 11), ("Walker2d-v5", 17), ("Ant-v5", 27), ("Humanoid-v5", 45)])
def test_observation_sizes(task, dim):
    assert make_mujoco(task, seed=0).observation_space.shape == (dim,)


@pytest.mark.parametrize("task, full_dim", [("Ant-v5", 105), ("Humanoid-v5", 348)])
def test_truncated_observation_is_mbpo_qpos_qvel(task, full_dim):
    env = make_mujoco(task, seed=0)
    obs, _ = env.reset()
    for _ in range(3):
        obs, *_ = env.step(env.action_space.sample())
    data = env.unwrapped.data
    np.testing.assert_array_equal(obs, np.concatenate([data.qpos[2:], data.qvel]).astype(np.float32))
    assert make_mujoco(task, seed=0, full_observation=True).observation_space.shape == (full_dim,)


@pytest.mark.parametrize("task, bound", [("Humanoid-v5", 0.4), ("InvertedPendulum-v5", 3.0), ("Hopper-v5", 1.0)])
def test_actions_rescale_to_the_task_bounds(task, bound):
    env = make_mujoco(task, seed=0)
    env.reset()
    a = np.ones(env.action_space.shape, dtype=np.float32)
    a[0] = -1.0
    env.step(a)
    ctrl = env.unwrapped.data.ctrl
    assert ctrl[0] == pytest.approx(-bound) and np.allclose(ctrl[1:], bound)
    env.step(np.zeros_like(a))
    np.testing.assert_allclose(env.unwrapped.data.ctrl, 0.0, atol=1e-7)


def test_terminated_and_truncated_stay_apart():
    env = make_mujoco("InvertedPendulum-v5", seed=0)  # falls over: terminated, not truncated
    env.reset()
    for _ in range(1000):
        _, _, terminated, truncated, _ = env.step(np.ones(1, dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and not truncated
    env = make_mujoco("Pendulum-v1", seed=0)  # never fails: truncated at its 200-step limit
    env.reset()
    flags = [env.step(np.zeros(1, dtype=np.float32))[2:4] for _ in range(200)]
    assert not any(t for t, _ in flags) and flags[-1][1] and not any(tr for _, tr in flags[:-1])


def test_unknown_task_is_one_line_value_error():
    with pytest.raises(ValueError) as err:
        make_mujoco("HalfCheetah-v2", seed=0)
    assert "\n" not in str(err.value)
    assert "v5" in SUBSTITUTION


@pytest.mark.parametrize("task", ALL)
def test_gymnasium_env_checker_passes(task):
    check_env(make_mujoco(task, seed=0), skip_render_check=True)


@pytest.mark.parametrize("task, bound", [("InvertedPendulum-v5", 3.0), ("Humanoid-v5", 0.4), ("Pendulum-v1", 2.0)])
def test_action_bounds_are_the_tasks(task, bound):
    low, high = make_mujoco(task, seed=0).action_bounds
    assert low == pytest.approx(np.full(low.shape, -bound)) and high == pytest.approx(np.full(high.shape, bound))
    assert low.dtype == high.dtype == np.float64
