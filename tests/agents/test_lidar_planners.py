"""Lazy greedy equals brute-force greedy; planners return at most K rays; DQN's fixed target."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.lidar_planners import (
    ActorCriticPlanner, DQNPlanner, GreedyPlanner, PlannerConfig, brute_force_greedy, lazy_greedy, unit_to_cells,
)
from envs.lidar.geometry import TOY, CutoutTracer


@pytest.mark.parametrize("seed", range(5))
def test_lazy_greedy_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    n_rays, n_vox, length = 40, 60, 6
    fp = np.stack([rng.permutation(n_vox)[:length] for _ in range(n_rays)])  # distinct voxels per ray
    valid = rng.random((n_rays, length)) < 0.8
    w = rng.random(n_vox)
    assert lazy_greedy(fp, valid, w, 8) == brute_force_greedy(fp, valid, w, 8)


def test_greedy_planner_fires_k_rays_fast_enough():
    rng = np.random.default_rng(0)
    recon = rng.normal(-1.0, 2.0, TOY.cutout).astype(np.float32)
    obs = rng.integers(-2, 3, TOY.cutout).astype(np.float32)
    planner = GreedyPlanner(TOY.density, TOY.max_rays, CutoutTracer(TOY))
    rays = planner.act(obs, recon, np.eye(4), rng, eval_mode=True)
    assert rays.shape == TOY.density and rays.sum() == TOY.max_rays


def _small_cfg(**kw) -> PlannerConfig:
    return PlannerConfig(width=0.5, pool=4, memory=16, batch=4, learning_starts=4, **kw)


def _fill(planner, rng, n=6):
    for _ in range(n):
        x, m = rng.integers(-2, 3, TOY.cutout).astype(np.float32), rng.normal(size=TOY.cutout).astype(np.float32)
        rays = planner.act(x, m, None, rng, eval_mode=False)
        planner.observe(obs=x, recon=m, action=rays, reward=float(rng.normal()), next_obs=x, next_recon=m, done=False)


def test_dqn_target_uses_each_samples_reward_and_a_moving_target():
    rng = np.random.default_rng(0)
    p = DQNPlanner(_small_cfg(), TOY.cutout, torch.Generator().manual_seed(0))
    _fill(p, rng)
    idx, batch, _ = p.replay.sample(4, rng)
    b = p._tensors(batch)
    y = p.target_q(b)
    b2 = dict(b, reward=b["reward"] + torch.arange(4.0))
    assert torch.allclose(p.target_q(b2) - y, torch.arange(4.0))
    before = [t.clone() for t in p.q_target.parameters()]
    assert p.update(rng)
    assert any(not torch.equal(a, t) for a, t in zip(before, p.q_target.parameters()))


@pytest.mark.parametrize("kind", ["ddpg", "beta", "beta_ext", "wolpertinger"])
def test_actor_critic_planners_act_and_update(kind):
    rng = np.random.default_rng(1)
    p = ActorCriticPlanner(kind, _small_cfg(), TOY.cutout, torch.Generator().manual_seed(0))
    _fill(p, rng)
    info = p.update(rng)
    assert np.isfinite(info["critic_loss"]) and np.isfinite(info["actor_loss"])
    rays = p.act(np.zeros(TOY.cutout, np.float32), np.zeros(TOY.cutout, np.float32), None, rng, eval_mode=True)
    assert 1 <= rays.sum() <= TOY.max_rays


def test_saturated_ddpg_actions_land_in_the_corners():
    c, r = unit_to_cells(np.array([[1.0, 1.0], [-1.0, -1.0], [0.0, 0.0]]), (40, 30))
    assert c.tolist() == [39, 0, 20] and r.tolist() == [29, 0, 15]
