"""The synthetic pixel task of the per-commit pixel gates: exact given its seed, its reward the
formula it states, its frames stacked as DMCEnv stacks them."""

import numpy as np
import pytest

from envs import pixel_reach as pr
from envs.dmc import DMCConfig


def env(**kw):
    return pr.PixelReach(DMCConfig(pr.TASK, **{"action_repeat": 1, "image_size": 32, **kw}), 0)


def test_frames_are_stacked_uint8_channels_first_and_show_the_dot_where_it_is():
    e = env()
    obs, _ = e.reset(seed=3)
    assert obs.shape == (9, 32, 32) and obs.dtype == np.uint8 and e.observation_space.contains(obs)
    assert (obs[:3] == obs[6:]).all()  # a fresh episode repeats its first frame
    y, x = np.unravel_index(np.argmax(obs[-1, :, :]), (32, 32))
    grid = np.linspace(-1, 1, 32)
    assert abs(grid[x] - e._pos[0]) <= 2 / 31 and abs(grid[y] - e._pos[1]) <= 2 / 31
    obs2, *_ = e.step(np.array([1.0, 0.0], np.float32))
    assert (obs2[:6] == obs[3:]).all() and not (obs2[6:] == obs[6:]).all()  # the newest frame last


def test_reward_is_one_minus_the_distance_to_the_centre_and_episodes_are_cut_at_25():
    e = env()
    e.reset(seed=0)
    start = e._pos.copy()
    _, r, terminated, truncated, _ = e.step(np.array([0.5, -0.5]))
    pos = np.clip(start + pr.SPEED * np.array([0.5, -0.5]), -1, 1)
    assert r == pytest.approx(1 - min(1, np.hypot(*pos))) and not terminated and not truncated
    for t in range(2, pr.EPISODE_STEPS + 1):
        _, r, terminated, truncated, _ = e.step(np.array([5.0, 5.0]))  # clipped to the unit action
        assert 0.0 <= r <= 1.0 and not terminated and truncated == (t == pr.EPISODE_STEPS)
    assert e._pos.tolist() == [1.0, 1.0] and r == 0.0  # pinned in a corner: no reward


def test_the_same_seed_gives_the_same_episode_and_action_repeat_sums_rewards():
    a, b = env(), env(action_repeat=5)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    assert (oa == ob).all()
    act = np.array([-0.3, 0.2])
    total = sum(a.step(act)[1] for _ in range(5))
    _, r, _, _, _ = b.step(act)
    assert r == pytest.approx(total)
    assert pr.episode_agent_steps(5) == 5 and pr.episode_agent_steps(2) == 13
    c = env(render_size=38)
    assert c.reset(seed=7)[0].shape == (9, 38, 38)
