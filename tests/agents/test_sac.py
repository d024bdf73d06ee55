"""SAC/REDQ losses in the papers' notation, config validation, learning, and exact resume."""

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from agents.sac import (
    SACAgent,
    SACConfig,
    actor_loss,
    critic_loss,
    critic_penalty,
    target_q,
    temperature_loss,
)
from agents.types import Batch

torch.set_num_threads(1)


class ToySampler:
    """A 1-D contextual bandit: s ~ U(-1, 1), a ~ U(-1, 1), r = -(a - s)^2, episodes end at once."""

    def __init__(self, seed: int = 0, obs_dim: int = 1, action_dim: int = 1, discount: float = 0.0):
        self.gen = torch.Generator().manual_seed(seed)
        self.obs_dim, self.action_dim, self.discount = obs_dim, action_dim, discount

    def sample(self, batch_size: int) -> Batch:
        obs = torch.rand(batch_size, self.obs_dim, generator=self.gen) * 2 - 1
        action = torch.rand(batch_size, self.action_dim, generator=self.gen) * 2 - 1
        reward = -(action - obs[:, :1]).square().sum(-1, keepdim=True)
        next_obs = torch.rand(batch_size, self.obs_dim, generator=self.gen) * 2 - 1
        return Batch(obs, action, reward, torch.full((batch_size, 1), self.discount), next_obs)


# -- the losses ----------------------------------------------------------------------------------


def test_target_q_takes_the_min_over_the_fixed_subset():
    # four target critics, two transitions; the drawn subset is members {1, 3}
    all_q = torch.tensor([[[9.0], [9.0]], [[2.0], [5.0]], [[-9.0], [-9.0]], [[3.0], [4.0]]])
    subset = torch.tensor([1, 3])
    reward, discount = torch.tensor([[1.0], [0.5]]), torch.tensor([[0.99], [0.99]])
    log_pi, alpha = torch.tensor([[-1.0], [2.0]]), 0.1
    y = target_q(reward, discount, all_q[subset], log_pi, alpha)
    expected = torch.tensor([[1.0 + 0.99 * (2.0 + 0.1)], [0.5 + 0.99 * (4.0 - 0.2)]])
    torch.testing.assert_close(y, expected)


def test_bootstrap_mask_terminal_cuts_truncation_bootstraps():
    # Batch.discount = gamma * (1 - terminated): a terminal transition has 0, a time-limit one gamma
    reward = torch.tensor([[1.0], [1.0]])
    discount = torch.tensor([[0.0], [0.99]])
    next_q = torch.full((2, 2, 1), 10.0)
    y = target_q(reward, discount, next_q, torch.zeros(2, 1), 0.5)
    torch.testing.assert_close(y, torch.tensor([[1.0], [1.0 + 0.99 * 10.0]]))


def test_critic_loss_is_the_sum_of_member_mses():
    q = torch.tensor([[[1.0], [2.0]], [[0.0], [4.0]]])
    y = torch.tensor([[1.0], [1.0]])
    torch.testing.assert_close(critic_loss(q, y), torch.tensor(0.5 + 5.0))


@pytest.mark.parametrize("reduce, q_used", [("min", [1.0, -1.0]), ("mean", [2.0, 0.5])])
def test_actor_loss_min_or_mean(reduce, q_used):
    q_pi = torch.tensor([[[1.0], [2.0]], [[3.0], [-1.0]]])
    log_pi = torch.tensor([[0.5], [-0.5]])
    expected = torch.tensor(np.mean([0.2 * 0.5 - q_used[0], 0.2 * -0.5 - q_used[1]]), dtype=torch.float32)
    torch.testing.assert_close(actor_loss(q_pi, log_pi, 0.2, reduce), expected)


def test_temperature_loss_formula_and_direction():
    log_alpha = torch.tensor(math.log(0.5), requires_grad=True)
    log_pi = torch.tensor([[-1.0], [0.5]], requires_grad=True)
    loss = temperature_loss(log_alpha, log_pi, target_entropy=-1.0)
    torch.testing.assert_close(loss, -math.log(0.5) * torch.tensor((-1.0 - 1.0 + 0.5 - 1.0) / 2))
    loss.backward()
    # mean log pi + target = -1.25 < 0: entropy above target, so descent lowers alpha
    torch.testing.assert_close(log_alpha.grad, torch.tensor(1.25))
    assert log_pi.grad is None


@pytest.mark.parametrize("kind", ["l1", "l2"])
def test_each_regularizer_adds_exactly_its_formula(kind):
    coef = 0.3
    reg_cfg = SACConfig(num_critics=3, hidden=16, **{kind: coef})
    plain, reg = SACAgent(2, 1, SACConfig(num_critics=3, hidden=16), seed=0), SACAgent(2, 1, reg_cfg, seed=0)
    weights = [layer.weight.detach().clone() for layer in reg.critic.linears]
    m_plain = {k: float(v) for k, v in plain.update_critic(ToySampler(obs_dim=2).sample(32)).items()}
    m_reg = {k: float(v) for k, v in reg.update_critic(ToySampler(obs_dim=2).sample(32)).items()}
    formula = sum(w.abs().sum() for w in weights) if kind == "l1" else sum(w.square().sum() for w in weights)
    assert m_reg["critic_loss"] == m_plain["critic_loss"]
    assert m_reg["critic_penalty"] == pytest.approx(coef * formula.item(), rel=1e-6)
    for w, a, b in zip(weights, plain.critic.linears, reg.critic.linears):
        extra = coef * (w.sign() if kind == "l1" else 2 * w)
        torch.testing.assert_close(b.weight.grad - a.weight.grad, extra, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(b.bias.grad, a.bias.grad)
    assert critic_penalty(reg.critic, 0.0, 0.0) == 0.0


# -- configuration -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "fields",
    [dict(num_critics=2, num_min=3), dict(num_critics=2, num_min=2.5), dict(num_min=0), dict(num_min=0.5), dict(utd=0), dict(dropout=1.0), dict(dropout=-0.1),
     dict(policy_loss="max"), dict(policy_delay=0)],
)
def test_config_validation(fields):
    with pytest.raises(ValueError) as err:
        SACConfig(**fields).validate()
    assert "\n" not in str(err.value)


def test_config_is_frozen_and_target_entropy_defaults():
    cfg = SACConfig()
    with pytest.raises(AttributeError):
        cfg.utd = 20
    assert SACAgent(3, 2, cfg, seed=0).target_entropy == -2.0
    assert SACAgent(3, 2, SACConfig(target_entropy=-1.0), seed=0).target_entropy == -1.0


# -- the agent -----------------------------------------------------------------------------------


def test_act_and_q_estimate_shapes():
    agent = SACAgent(3, 2, SACConfig(hidden=16, random_steps=5), seed=0)
    obs = np.zeros(3, dtype=np.float32)
    for steps, eval_mode in [(0, False), (10, False), (10, True)]:
        a = agent.act(obs, steps, eval_mode)
        assert a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
    np.testing.assert_array_equal(agent.act(obs, 10, True), agent.act(obs, 10, True))
    assert agent.q_estimate(np.zeros((5, 3)), np.zeros((5, 2))).shape == (5,)


@pytest.mark.parametrize("delay, expected", [(None, 1), (2, 2), (1, 4)])
def test_policy_delay_counts_actor_updates(delay, expected):
    agent = SACAgent(1, 1, SACConfig(num_critics=4, utd=4, hidden=16, batch_size=8, policy_delay=delay), seed=0)
    metrics = agent.update(ToySampler(), agent_steps=0)
    assert agent.updates == 4 and agent.actor_updates == expected and metrics["updates"] == 4.0
    assert {"critic_loss", "actor_loss", "alpha", "entropy", "q_mean"} <= metrics.keys()


def test_subsets_are_redrawn_every_update():
    agent = SACAgent(1, 1, SACConfig(num_critics=10, num_min=2, hidden=8), seed=0)
    draws = {tuple(torch.randperm(10, generator=agent.update_gen)[:2].tolist()) for _ in range(20)}
    assert len(draws) > 10


@pytest.mark.parametrize("num_min, low, p_high", [(1.5, 1, 0.5), (2.25, 2, 0.25)])
def test_fractional_m_takes_the_larger_subset_at_its_fraction(num_min, low, p_high):
    """REDQ's M=1.5 / 2.5 ablations: floor(M) + 1 members with probability M - floor(M)."""
    agent = SACAgent(1, 1, SACConfig(num_critics=5, num_min=num_min, hidden=8, batch_size=4), seed=0)
    sizes = [agent.subset_size() for _ in range(4000)]
    assert set(sizes) == {low, low + 1}
    assert abs(np.mean(np.array(sizes) == low + 1) - p_high) < 0.03  # 4 binomial sd at 4000 draws


def test_a_whole_m_draws_no_random_number_and_reaches_the_target():
    agent = SACAgent(1, 1, SACConfig(num_critics=5, num_min=2, hidden=8, batch_size=4), seed=0)
    state = agent.update_gen.get_state()
    assert agent.subset_size() == 2 and torch.equal(agent.update_gen.get_state(), state)
    frac = SACAgent(1, 1, SACConfig(num_critics=5, num_min=1.5, hidden=8, batch_size=4), seed=0)
    seen, forward = [], frac.critic_target.forward
    frac.critic_target.forward = lambda x, members=None: seen.append(len(members)) or forward(x, members)
    for _ in range(40):
        frac.update_critic(ToySampler().sample(4))
    assert set(seen) == {1, 2}


def deterministic_error(agent: SACAgent) -> float:
    obs = np.linspace(-0.9, 0.9, 19, dtype=np.float32)
    return float(np.mean([abs(agent.act(np.array([s]), 0, eval_mode=True)[0] - s) for s in obs]))


def test_sac_learns_a_toy_bandit():
    cfg = SACConfig(hidden=32, lr=3e-3, batch_size=64, init_temperature=0.05)
    agent = SACAgent(1, 1, cfg, seed=0)
    sampler = ToySampler(seed=1)
    before = deterministic_error(agent)
    for _ in range(250):
        metrics = agent.update(sampler, agent_steps=0)
    after = deterministic_error(agent)
    assert after < 0.3 * before and after < 0.1, (before, after)
    assert metrics["critic_loss"] < 0.05


def test_lr_zero_changes_no_parameter():
    agent = SACAgent(1, 1, SACConfig(num_critics=3, utd=3, hidden=16, batch_size=16, lr=0.0), seed=0)
    before = copy.deepcopy(agent.state_dict())
    for _ in range(3):
        agent.update(ToySampler(), agent_steps=0)
    after = agent.state_dict()
    for key in ("actor", "critic", "critic_target"):
        for name, tensor in before[key].items():
            torch.testing.assert_close(after[key][name], tensor, rtol=0, atol=0, msg=f"{key}.{name}")
    assert after["log_alpha"].item() == before["log_alpha"].item()


def rollout(agent: SACAgent, sampler: ToySampler, steps: int) -> list:
    out = []
    for t in range(steps):
        out.append(agent.act(np.array([0.3, -0.2], dtype=np.float32), agent_steps=t, eval_mode=False))
        out.append(agent.update(sampler, agent_steps=t))
    return out


def test_state_dict_round_trip_resumes_exactly():
    cfg = SACConfig(num_critics=4, num_min=2, utd=3, hidden=16, batch_size=16, dropout=0.1,
                    layer_norm=True, spectral_norm_layer=-2, l2=1e-4)
    agent, sampler = SACAgent(2, 1, cfg, seed=7), ToySampler(seed=3, obs_dim=2, discount=0.99)
    rollout(agent, sampler, 3)
    state = copy.deepcopy(agent.state_dict())
    sampler_state = sampler.gen.get_state()
    expected = rollout(agent, sampler, 3)

    resumed = SACAgent(2, 1, cfg, seed=123)
    resumed.load_state_dict(state)
    sampler.gen.set_state(sampler_state)
    got = rollout(resumed, sampler, 3)
    for a, b in zip(expected, got):
        if isinstance(a, dict):
            assert a == b
        else:
            np.testing.assert_array_equal(a, b)
    for key in ("actor", "critic", "critic_target"):
        for name, tensor in getattr(agent, key).state_dict().items():
            torch.testing.assert_close(getattr(resumed, key).state_dict()[name], tensor, rtol=0, atol=0)


def test_same_seed_same_agent_different_seed_different_agent():
    cfg = SACConfig(hidden=16)
    a, b, c = SACAgent(2, 1, cfg, seed=0), SACAgent(2, 1, cfg, seed=0), SACAgent(2, 1, cfg, seed=1)
    for name, pa in a.critic.named_parameters():
        pb, pc = b.critic.get_parameter(name), c.critic.get_parameter(name)
        # the official init zeroes every bias, so only the weight matrices depend on the seed
        assert torch.equal(pa, pb) and (name.endswith("bias") or not torch.equal(pa, pc)), name
    for pa, pb in zip(a.critic.parameters(), a.critic_target.parameters()):
        assert torch.equal(pa, pb)


def test_bf16_autocast_keeps_fp32_outputs_and_follows_the_fp32_update():
    cfg = SACConfig(num_critics=4, hidden=64, batch_size=32, utd=2)
    fp32 = SACAgent(3, 2, cfg, seed=0)
    bf16 = SACAgent(3, 2, replace(cfg, autocast_bf16=True), seed=0)
    with bf16._autocast():
        q = bf16.critic(torch.zeros(5, 5))
        mean, log_std = bf16.actor(torch.zeros(5, 3))
    assert q.dtype == mean.dtype == log_std.dtype == torch.float32
    before = [p.detach().clone() for p in fp32.critic.parameters()]
    m32 = fp32.update(ToySampler(obs_dim=3, action_dim=2), 0)
    m16 = bf16.update(ToySampler(obs_dim=3, action_dim=2), 0)
    assert m16["critic_loss"] == pytest.approx(m32["critic_loss"], rel=0.05)
    step32 = torch.cat([(p - b).flatten() for p, b in zip(fp32.critic.parameters(), before)])
    step16 = torch.cat([(p - b).flatten() for p, b in zip(bf16.critic.parameters(), before)])
    assert all(p.dtype == torch.float32 for p in bf16.critic.parameters())
    assert torch.nn.functional.cosine_similarity(step32, step16, dim=0) > 0.9
