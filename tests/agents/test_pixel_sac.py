"""Pixel SAC (DrQ / RAD): the K/M-averaged target and loss against the paper's formula, the
gradient routing (encoder from the critic only, actor on detached features), the target EMAs
with their own rates every 2 steps, lr = 0, and checkpoint round trips."""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from agents.pixel_sac import (PixelSACAgent, PixelSACConfig, augmented_target, critic_loss, soft_value,
                              temperature_loss)
from agents.types import Batch

OBS = (9, 16, 16)
A = 2
B = 4


def tiny(**kw) -> PixelSACConfig:
    base = dict(batch_size=B, hidden_dim=16, feature_dim=8, filters=4, aug_pad=2)
    return PixelSACConfig(**{**base, **kw})


class FixedSampler:
    """Always the same small batch of random uint8 frames."""

    def __init__(self, seed: int = 0) -> None:
        g = torch.Generator().manual_seed(seed)
        self.batch = Batch(
            obs=torch.randint(0, 256, (B, *OBS), generator=g, dtype=torch.uint8),
            action=torch.rand(B, A, generator=g) * 2 - 1,
            reward=torch.randn(B, 1, generator=g),
            discount=torch.tensor([[0.99], [0.99], [0.0], [0.99]]),
            next_obs=torch.randint(0, 256, (B, *OBS), generator=g, dtype=torch.uint8),
        )

    def sample(self, batch_size: int) -> Batch:
        assert batch_size == B
        return self.batch


def params(module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def same(a, b) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b))


# ------------------------------------------------------------------------------ the formula
def test_pure_losses_on_hand_numbers():
    values = torch.tensor([[[1.0], [3.0]], [[3.0], [5.0]]])  # K=2, B=2
    y = augmented_target(torch.tensor([[0.5], [1.0]]), torch.tensor([[0.5], [0.0]]), values)
    assert torch.allclose(y, torch.tensor([[0.5 + 0.5 * 2.0], [1.0]]))
    qs = torch.tensor([[[1.0], [2.0]], [[0.0], [4.0]]]).view(2, 1, 2, 1)  # 2 heads, M=1, B=2
    assert critic_loss(qs, torch.tensor([[1.0], [1.0]])).item() == pytest.approx((0 + 1) / 2 + (1 + 9) / 2)
    v = soft_value(torch.tensor([[[2.0]], [[1.0]]]), torch.tensor([[-1.0]]), torch.tensor(0.5))
    assert v.item() == pytest.approx(1.0 + 0.5)
    alpha = torch.tensor(0.2, requires_grad=True)
    temperature_loss(alpha, torch.tensor([[-1.0]]), -2.0).backward()
    assert alpha.grad.item() == pytest.approx(1.0 + 2.0)


@pytest.mark.parametrize("k,m", [(2, 2), (1, 1), (3, 2)])
def test_k_m_averaging_equals_the_papers_equation(k, m):
    """y_n = r_n + gamma (1/K) sum_k V(f(s'_n, nu_k)); L = (1/M) sum_m [MSE(Q1_m, y) + MSE(Q2_m, y)]."""
    agent = PixelSACAgent(OBS, A, tiny(num_target_augs=k, num_q_augs=m), seed=0)
    batch = FixedSampler().batch
    obs = agent.augmented(batch.obs, m)
    next_obs = agent.augmented(batch.next_obs, k)
    assert obs.shape == (m * B, *OBS) and next_obs.shape == (k * B, *OBS)
    gen_state = agent.learn_gen.get_state()
    before = copy.deepcopy(agent)

    metrics, _ = agent.update_critic(obs, batch.action, batch.reward, batch.discount, next_obs)

    # The same forward passes, reduced by an explicit loop over augmentations.
    g = torch.Generator().set_state(gen_state)
    with torch.no_grad():
        a_next, log_pi = before.actor.sample(before.encoder.conv(next_obs), g)
        q_t = before.critic_target(before.encoder_target(next_obs), a_next)
        alpha = before.alpha
        values = []
        for i in range(k):
            s = slice(i * B, (i + 1) * B)
            values.append(torch.minimum(q_t[0, s], q_t[1, s]) - alpha * log_pi[s])
        y = batch.reward + batch.discount * sum(values) / k
        loss = 0.0
        q = before.critic(before.encoder(obs), batch.action.repeat(m, 1))
        for i in range(m):
            s = slice(i * B, (i + 1) * B)
            loss += (F.mse_loss(q[0, s], y) + F.mse_loss(q[1, s], y)) / m
    assert metrics["target_q"] == pytest.approx(y.mean().item(), rel=1e-5, abs=1e-6)
    assert metrics["critic_loss"] == pytest.approx(float(loss), rel=1e-5, abs=1e-6)


def test_augmentations_are_independent_draws_per_copy():
    agent = PixelSACAgent(OBS, A, tiny(), seed=0)
    x = FixedSampler().batch.obs
    two = agent.augmented(x, 2)
    assert not torch.equal(two[:B], two[B:])


# ------------------------------------------------------------------------ gradient routing
def test_encoder_learns_from_the_critic_only_and_the_actor_sees_detached_features():
    agent = PixelSACAgent(OBS, A, tiny(), seed=0)
    batch = FixedSampler().batch
    obs, next_obs = agent.augmented(batch.obs, 2), agent.augmented(batch.next_obs, 2)
    enc0, act0 = params(agent.encoder), params(agent.actor)
    _, conv = agent.update_critic(obs, batch.action, batch.reward, batch.discount, next_obs)
    assert all(p.grad is not None for p in agent.encoder.parameters())
    assert not same(enc0, params(agent.encoder))  # the critic step moved the encoder
    assert same(act0, params(agent.actor))  # ... and not the actor
    enc1, crit1 = params(agent.encoder), params(agent.critic)
    grads1 = [p.grad.clone() for p in agent.encoder.parameters()]
    agent.update_actor_and_alpha(conv[:B].detach())
    assert same(enc1, params(agent.encoder)) and same(crit1, params(agent.critic))
    assert all(torch.equal(p.grad, g) for p, g in zip(agent.encoder.parameters(), grads1))
    assert not same(act0, params(agent.actor))
    # The actor's own LayerNorm head exists and is separate from the critic's.
    assert agent.actor.head[0].weight is not agent.encoder.head[0].weight


def test_actor_and_targets_every_two_steps_with_their_own_rates():
    cfg = tiny(critic_target_tau=0.1, encoder_tau=0.3)
    agent = PixelSACAgent(OBS, A, cfg, seed=0)
    sampler = FixedSampler()
    tq0, te0 = params(agent.critic_target), params(agent.encoder_target)
    m1 = agent.update(sampler, agent_steps=1)  # odd step: critic only
    assert "actor_loss" not in m1
    assert same(tq0, params(agent.critic_target)) and same(te0, params(agent.encoder_target))
    m2 = agent.update(sampler, agent_steps=2)
    assert "actor_loss" in m2
    for t_old, t_new, p in zip(tq0, params(agent.critic_target), params(agent.critic)):
        assert torch.allclose(t_new, t_old + 0.1 * (p - t_old), atol=1e-7)
    for t_old, t_new, p in zip(te0, params(agent.encoder_target), params(agent.encoder)):
        assert torch.allclose(t_new, t_old + 0.3 * (p - t_old), atol=1e-7)
    assert agent.updates == 2


def test_learning_rate_zero_moves_nothing():
    agent = PixelSACAgent(OBS, A, tiny(lr=0.0, alpha_lr=0.0), seed=0)
    before = {n: params(getattr(agent, n)) for n in ("encoder", "critic", "actor")}
    alpha = agent.alpha.item()
    for t in range(4):
        agent.update(FixedSampler(), t)
    assert all(same(v, params(getattr(agent, n))) for n, v in before.items())
    assert agent.alpha.item() == alpha


def test_rad_crop_trains_on_crops_and_acts_on_the_centre_crop():
    obs_shape = (9, 20, 20)
    agent = PixelSACAgent(obs_shape, A, tiny(augmentations=("crop",), image_size=16, num_target_augs=1,
                                             num_q_augs=1), seed=0)
    x = torch.randint(0, 256, (3, *obs_shape), dtype=torch.uint8)
    assert agent.augmented(x, 1).shape == (3, 9, 16, 16)
    assert agent.eval_view(x).shape == (1 * 3, 9, 16, 16)
    a = agent.act(np.zeros(obs_shape, np.uint8), 0, eval_mode=True)
    assert a.shape == (A,) and np.all(np.abs(a) <= 1)
    translate = PixelSACAgent(obs_shape, A, tiny(augmentations=("translate",), image_size=24), seed=0)
    assert translate.augmented(x, 1).shape == (3, 9, 24, 24)


def test_checkpoint_round_trip_continues_identically():
    a = PixelSACAgent(OBS, A, tiny(), seed=3)
    for t in range(3):
        a.update(FixedSampler(), t)
    b = PixelSACAgent(OBS, A, tiny(), seed=99)
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    ma, mb = a.update(FixedSampler(), 4), b.update(FixedSampler(), 4)
    assert ma == mb
    o = np.full(OBS, 7, np.uint8)
    assert np.array_equal(a.act(o, 10, False), b.act(o, 10, False))
