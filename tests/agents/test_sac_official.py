"""SACAgent against the official REDQ/DroQ forms, on tiny tensors (issue #14).

The official code is watchernyu/REDQ ``redq/algos/{core,redq_sac}.py`` @75e013d and DroQ's
``OriginalREDQCodebase`` (the same functions). Each test pins one of its forms and shows that
the option that keeps this project's earlier behaviour gives something else, so each can fail:
the critics' action input (``act_limit * tanh(u)``), the actor and temperature losses through the
critics before the critic step, ``log(1 - tanh(u)^2 + 1e-6)``, Xavier-uniform weights with zero
biases, and alpha = 0.2 until the first temperature step. The last test runs a whole REDQ update
written as the official ``train`` loop (N separate critics and Adams) beside ours.
"""

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn
from torch.distributions import Normal

import agents.sac as sac
from agents.ensemble import EnsembleLinear
from agents.sac import SACAgent, SACConfig
from agents.types import Batch

torch.set_num_threads(1)

OBS, ACT, B = 3, 2, 8
LIMIT = 3.0  # InvertedPendulum's bound; the official act_limit = action_space.high[0]
BOUNDS = (np.full(ACT, -LIMIT), np.full(ACT, LIMIT))


class FixedBatches:
    """Hands out pre-drawn batches in order, so two learners see the same data."""

    def __init__(self, n: int, seed: int = 0, discount: float = 0.99) -> None:
        g = torch.Generator().manual_seed(seed)
        self.batches = [Batch(torch.randn(B, OBS, generator=g), torch.rand(B, ACT, generator=g) * 2 - 1,
                              torch.randn(B, 1, generator=g), torch.full((B, 1), discount),
                              torch.randn(B, OBS, generator=g)) for _ in range(n)]
        self.i = 0

    def sample(self, batch_size: int) -> Batch:
        self.i += 1
        return self.batches[self.i - 1]


def small(**kw) -> SACConfig:
    return SACConfig(**{**dict(num_critics=4, num_min=2, utd=3, hidden=16, batch_size=B, policy_loss="mean"), **kw})


def clone(gen: torch.Generator) -> torch.Generator:
    g = torch.Generator()
    g.set_state(gen.get_state())
    return g


def recording_critic(agent: SACAgent) -> list[torch.Tensor]:
    """Every input the online critic sees, in order."""
    seen, forward = [], agent.critic.forward
    agent.critic.forward = lambda x, members=None: seen.append(x.detach().clone()) or forward(x, members)
    return seen


# ---------------------------------------------------------------------- the critics' action input
def test_critics_see_the_action_in_the_tasks_units():
    agent = SACAgent(OBS, ACT, small(utd=1), seed=0, action_bounds=BOUNDS)
    seen = recording_critic(agent)
    sampler = FixedBatches(1)
    batch = sampler.batches[0]
    gen = clone(agent.update_gen)
    actor = copy.deepcopy(agent.actor)
    agent.update(sampler, 0)
    # 1st input: the replay's action (stored in [-1, 1]) times act_limit, as the official buffer
    # holds the env's action; 2nd: the actor loss's act_limit * tanh(u)
    torch.testing.assert_close(seen[0][:, OBS:], LIMIT * batch.action, rtol=0, atol=0)
    torch.randperm(4, generator=gen)
    actor.sample(batch.next_obs, gen)
    a_pi, _ = actor.sample(batch.obs, gen)
    torch.testing.assert_close(seen[1][:, OBS:], LIMIT * a_pi, rtol=0, atol=0)
    assert seen[1][:, OBS:].abs().max() > 1.0
    # the Q-bias diagnostic scales the policy's action the same way
    agent.q_estimate(np.zeros((2, OBS)), np.full((2, ACT), 0.5))
    torch.testing.assert_close(seen[-1][:, OBS:], torch.full((2, ACT), 1.5))

    unit = SACAgent(OBS, ACT, small(utd=1, critic_actions="unit"), seed=0, action_bounds=BOUNDS)
    seen_unit = recording_critic(unit)
    unit.update(FixedBatches(1), 0)
    torch.testing.assert_close(seen_unit[0][:, OBS:], batch.action, rtol=0, atol=0)


def test_asymmetric_bounds_map_as_the_env_rescales_and_unit_bounds_are_the_identity():
    agent = SACAgent(OBS, ACT, small(), seed=0, action_bounds=(np.array([-1.0, 0.0]), np.array([3.0, 0.5])))
    a = torch.tensor([[-1.0, -1.0], [0.0, 1.0], [1.0, 0.0]])
    torch.testing.assert_close(agent.critic_action(a), torch.tensor([[-1.0, 0.0], [1.0, 0.5], [3.0, 0.25]]))
    same = SACAgent(OBS, ACT, small(), seed=0, action_bounds=(-np.ones(ACT), np.ones(ACT)))
    assert same.critic_action(a) is a
    with pytest.raises(ValueError, match="high > low"):
        SACAgent(OBS, ACT, small(), seed=0, action_bounds=(np.ones(ACT), np.ones(ACT)))


# --------------------------------------------------------------- the actor loss before the step
def _actor_loss_and_grads(actor, critic, obs, gen, alpha):
    """The official policy loss, (alpha log pi - mean_i Q_i(s, limit * a)).mean(), and its
    gradient in the actor's parameters, through ``critic`` as given."""
    actor = copy.deepcopy(actor)
    a, log_pi = actor.sample(obs, gen)
    q = critic(torch.cat([obs, LIMIT * a], -1)).mean(0)
    loss = (alpha * log_pi - q).mean()
    grads = torch.autograd.grad(loss, list(actor.parameters()))
    return loss.detach(), grads


@pytest.mark.parametrize("order", ["before_critic_step", "after_critic_step"])
def test_actor_loss_uses_the_critics_before_the_last_critic_step(order):
    agent = SACAgent(OBS, ACT, small(utd=2, lr=1e-2, actor_update_order=order), seed=1, action_bounds=BOUNDS)
    sampler = FixedBatches(2, seed=3)
    agent.update_critic(sampler.sample(B))  # the first of the G critic updates, by hand
    pre_critic, actor, alpha = copy.deepcopy(agent.critic), copy.deepcopy(agent.actor), agent.alpha
    gen = clone(agent.update_gen)
    batch = sampler.batches[1]
    # the same draws as the agent's last critic update: the subset, the target's noise
    torch.randperm(4, generator=gen)
    copy.deepcopy(actor).sample(batch.next_obs, gen)
    gen_state = gen.get_state()

    # what update() does for its last critic update, through the agent's own pieces
    agent.critic_gradient(batch)
    if order == "before_critic_step":
        metrics = agent.update_actor_and_alpha(batch)
        agent.critic_step()
    else:
        agent.critic_step()
        metrics = agent.update_actor_and_alpha(batch)
    post_critic = copy.deepcopy(agent.critic)

    gen.set_state(gen_state)
    loss_pre, grads_pre = _actor_loss_and_grads(actor, pre_critic, batch.obs, gen, alpha)
    gen.set_state(gen_state)
    loss_post, grads_post = _actor_loss_and_grads(actor, post_critic, batch.obs, gen, alpha)
    want, other = (loss_pre, loss_post) if order == "before_critic_step" else (loss_post, loss_pre)
    torch.testing.assert_close(metrics["actor_loss"], want, rtol=1e-5, atol=1e-6)
    assert abs(float(metrics["actor_loss"] - other)) > 1e-4  # the two orders are told apart
    grads = grads_pre if order == "before_critic_step" else grads_post
    for p, g in zip(agent.actor.parameters(), grads):
        torch.testing.assert_close(p.grad, g, rtol=1e-4, atol=1e-6)


def test_update_runs_the_actor_at_the_last_critic_update_before_its_step():
    """update() itself: the actor's critic forward happens between the last critic update's
    gradient and its step, so it sees the critics after G - 1 steps, not G."""
    agent = SACAgent(OBS, ACT, small(utd=3), seed=0, action_bounds=BOUNDS)
    steps_at_actor = []
    actor_update = agent.update_actor_and_alpha
    agent.update_actor_and_alpha = lambda b: steps_at_actor.append(agent.updates) or actor_update(b)
    agent.update(FixedBatches(3), 0)
    assert steps_at_actor == [2] and agent.updates == 3
    late = SACAgent(OBS, ACT, small(utd=3, actor_update_order="after_critic_step"), seed=0)
    seen = []
    late_update = late.update_actor_and_alpha
    late.update_actor_and_alpha = lambda b: seen.append(late.updates) or late_update(b)
    late.update(FixedBatches(3), 0)
    assert seen == [3]


# ------------------------------------------------------------------------- the tanh log-prob
def test_log_prob_is_the_official_epsilon_form_and_exact_is_an_option():
    actor = sac.Actor(OBS, ACT, 16, 2, (-20.0, 2.0))
    obs = torch.randn(64, OBS, generator=torch.Generator().manual_seed(0)) * 3
    gen = torch.Generator().manual_seed(5)
    state = gen.get_state()
    a, log_pi = actor.sample(obs, gen)
    gen.set_state(state)
    mean, log_std = actor(obs)
    u = mean + log_std.exp() * torch.randn(mean.shape, generator=gen)
    official = (Normal(mean, log_std.exp()).log_prob(u) - torch.log(1 - torch.tanh(u).pow(2) + 1e-6)).sum(1, keepdim=True)
    torch.testing.assert_close(a, torch.tanh(u))
    torch.testing.assert_close(log_pi, official, rtol=1e-5, atol=1e-5)

    # the exact form at |u| = 8, in float64: the two part by about 1.2 nats per dimension
    u8 = torch.tensor([8.0, -8.0], dtype=torch.float64)
    eps = sac.tanh_log_det(u8, torch.tanh(u8), exact=False)
    exact = sac.tanh_log_det(u8, torch.tanh(u8), exact=True)
    torch.testing.assert_close(exact, torch.log(1 - torch.tanh(u8) ** 2))
    assert torch.allclose(eps - exact, torch.tensor(1.17, dtype=torch.float64), atol=0.01)
    small_u = torch.tensor([0.0, 0.5], dtype=torch.float64)
    torch.testing.assert_close(sac.tanh_log_det(small_u, torch.tanh(small_u), exact=False),
                               sac.tanh_log_det(small_u, torch.tanh(small_u), exact=True), rtol=3e-6, atol=1e-6)
    assert SACAgent(OBS, ACT, small(tanh_log_prob="exact"), seed=0).actor.exact_log_prob
    assert not SACAgent(OBS, ACT, small(), seed=0).actor.exact_log_prob


# ------------------------------------------------------------------------------ initialization
def test_xavier_init_is_the_official_weights_init():
    """Bitwise: an ensemble member is xavier_uniform_ + zero bias of an nn.Linear drawn in the
    same order; statistically: U(+-sqrt(6 / (fan_in + fan_out))), mean 0, var 2 / (fan_in + fan_out)."""
    gen = torch.Generator().manual_seed(4)
    ens = EnsembleLinear(3, 40, 200, generator=gen, init="xavier")
    gen.manual_seed(4)
    for e in range(3):
        ref = nn.Linear(40, 200)
        nn.init.xavier_uniform_(ref.weight, gain=1, generator=gen)
        nn.init.constant_(ref.bias, 0)
        torch.testing.assert_close(ens.weight[e], ref.weight.T, rtol=0, atol=0)
        torch.testing.assert_close(ens.bias[e, 0], ref.bias, rtol=0, atol=0)

    agent = SACAgent(11, 3, SACConfig(num_critics=10, hidden=256), seed=0)
    for layer in agent.critic.linears:
        w, fan = layer.weight, layer.in_features + layer.out_features
        assert w.abs().max() <= math.sqrt(6 / fan) and layer.bias.abs().max() == 0
        assert abs(w.mean().item()) < 0.01 and w.var().item() == pytest.approx(2 / fan, rel=0.05)
    head = agent.actor.head.weight  # the official mean and log-std layers: fan_out = A each
    assert head.abs().max() <= math.sqrt(6 / (256 + 3)) and head.abs().max() > math.sqrt(6 / (256 + 6))
    assert head.var().item() == pytest.approx(2 / (256 + 3), rel=0.1)
    trunk = agent.actor.trunk[0].weight
    assert trunk.var().item() == pytest.approx(2 / (11 + 256), rel=0.1)
    assert all(m.bias.abs().max() == 0 for m in agent.actor.modules() if isinstance(m, nn.Linear))

    torch_init = SACAgent(11, 3, SACConfig(num_critics=10, hidden=256, init="torch"), seed=0)
    w = torch_init.critic.linears[1].weight  # nn.Linear's default: U(+-1/sqrt(fan_in)), var 1/(3 fan_in)
    assert w.var().item() == pytest.approx(1 / (3 * 256), rel=0.05)
    assert torch_init.critic.linears[1].bias.abs().max() > 0


# ------------------------------------------------------------------- alpha's first value
def test_alpha_is_point_two_until_the_first_temperature_step(monkeypatch):
    agent = SACAgent(OBS, ACT, small(utd=3), seed=0)
    assert agent.alpha.item() == pytest.approx(0.2) and agent.log_alpha.item() == 0.0
    used = []
    real = sac.target_q
    monkeypatch.setattr(sac, "target_q", lambda r, d, q, lp, alpha: used.append(float(alpha)) or real(r, d, q, lp, alpha))
    metrics = agent.update(FixedBatches(3), 0)
    assert metrics["alpha"] == pytest.approx(math.exp(agent.log_alpha.item()))
    agent.update(FixedBatches(3, seed=1), 1)
    # the first G = 3 targets at 0.2; after the first temperature step exp(log_alpha), near 1
    assert used[:3] == pytest.approx([0.2] * 3) and all(a == pytest.approx(1.0, abs=0.01) for a in used[3:])
    assert agent.alpha.item() == pytest.approx(math.exp(agent.log_alpha.item()))
    # the switch is part of the checkpoint (it counts temperature steps)
    resumed = SACAgent(OBS, ACT, small(utd=3), seed=9)
    resumed.load_state_dict(copy.deepcopy(agent.state_dict()))
    assert resumed.alpha.item() == agent.alpha.item()
    assert SACAgent(OBS, ACT, small(alpha_before_first_step=None), seed=0).alpha.item() == 1.0


def test_actor_loss_of_the_first_update_uses_point_two(monkeypatch):
    agent = SACAgent(OBS, ACT, small(utd=1), seed=0)
    seen = []
    real = sac.actor_loss
    monkeypatch.setattr(sac, "actor_loss", lambda q, lp, alpha, reduce: seen.append(float(alpha)) or real(q, lp, alpha, reduce))
    agent.update(FixedBatches(1), 0)
    agent.update(FixedBatches(1), 1)
    assert seen[0] == pytest.approx(0.2) and seen[1] == pytest.approx(1.0, abs=0.01)


# --------------------------------------------------------- the Q-bias diagnostic's dropout
def test_q_bias_keeps_dropout_on_without_touching_the_update_stream():
    cfg = small(dropout=0.5, layer_norm=True)
    agent = SACAgent(OBS, ACT, cfg, seed=0)
    rng = np.random.default_rng(0)
    obs, act = rng.normal(size=(4, OBS)), rng.uniform(-1, 1, (4, ACT))
    state = agent.update_gen.get_state()
    q1, q2 = agent.q_estimate(obs, act), agent.q_estimate(obs, act)
    assert not np.allclose(q1, q2)  # dropout masks differ call to call, as in training mode
    assert torch.equal(agent.update_gen.get_state(), state) and agent.critic.generator is agent.update_gen
    off = SACAgent(OBS, ACT, replace(cfg, q_bias_dropout=False), seed=0)
    np.testing.assert_array_equal(off.q_estimate(obs, act), off.q_estimate(obs, act))


# ------------------------------------------------------- a whole update, the official loop beside
class OfficialREDQ:
    """The official ``train`` loop's arithmetic, written as that code is structured: N critic
    modules with N Adams, the target from a random subset, the policy and alpha losses after the
    critics' backward and before their step, alpha = 0.2 until log_alpha's first step, the
    actions scaled by act_limit, ``log(1 - tanh^2 + 1e-6)``. Random draws are taken from the
    agent's generator in the agent's order (the official code's global RNG cannot be shared)."""

    def __init__(self, agent: SACAgent) -> None:
        cfg = agent.cfg
        self.cfg, self.te = cfg, agent.target_entropy
        self.actor = copy.deepcopy(agent.actor)
        self.critics = [self._member(agent.critic, e) for e in range(cfg.num_critics)]
        self.targets = [self._member(agent.critic_target, e) for e in range(cfg.num_critics)]
        self.q_opts = [torch.optim.Adam(c.parameters(), lr=cfg.lr) for c in self.critics]
        self.pi_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)
        self.alpha = 0.2
        self.gen = agent.update_gen

    @staticmethod
    def _member(ens, e: int) -> nn.Sequential:
        layers = []
        for i, lin in enumerate(ens.linears):
            layer = nn.Linear(lin.in_features, lin.out_features)
            with torch.no_grad():
                layer.weight.copy_(lin.weight[e].T)
                layer.bias.copy_(lin.bias[e, 0])
            layers += [layer] + ([nn.ReLU()] if i < len(ens.linears) - 1 else [])
        return nn.Sequential(*layers)

    def policy(self, obs):
        mean, log_std = self.actor(obs)
        std = log_std.exp()
        pre_tanh = mean + std * torch.randn(mean.shape, generator=self.gen)
        action = torch.tanh(pre_tanh)
        log_prob = Normal(mean, std).log_prob(pre_tanh) - torch.log(1 - action.pow(2) + 1e-6)
        return action * LIMIT, log_prob.sum(1, keepdim=True)

    def train(self, sampler) -> None:
        cfg = self.cfg
        for i in range(cfg.utd):
            b = sampler.sample(cfg.batch_size)
            idx = torch.randperm(cfg.num_critics, generator=self.gen)[: int(cfg.num_min)].tolist()
            with torch.no_grad():
                a2, logp2 = self.policy(b.next_obs)
                q2 = torch.cat([self.targets[k](torch.cat([b.next_obs, a2], 1)) for k in idx], 1)
                y = b.reward + b.discount * (q2.min(1, keepdim=True).values - self.alpha * logp2)
            q = torch.cat([c(torch.cat([b.obs, LIMIT * b.action], 1)) for c in self.critics], 1)
            q_loss = ((q - y) ** 2).mean() * cfg.num_critics
            for opt in self.q_opts:
                opt.zero_grad()
            q_loss.backward()
            last = i == cfg.utd - 1
            if last:
                a, logp = self.policy(b.obs)
                for c in self.critics:
                    c.requires_grad_(False)
                ave_q = torch.cat([c(torch.cat([b.obs, a], 1)) for c in self.critics], 1).mean(1, keepdim=True)
                pi_loss = (self.alpha * logp - ave_q).mean()
                self.pi_opt.zero_grad()
                pi_loss.backward()
                for c in self.critics:
                    c.requires_grad_(True)
                alpha_loss = -(self.log_alpha * (logp + self.te).detach()).mean()
                self.alpha_opt.zero_grad()
                alpha_loss.backward()
                self.alpha_opt.step()
                self.alpha = self.log_alpha.exp().item()
            for opt in self.q_opts:
                opt.step()
            if last:
                self.pi_opt.step()
            with torch.no_grad():
                for t, c in zip(self.targets, self.critics):
                    for pt, p in zip(t.parameters(), c.parameters()):
                        pt.copy_(cfg.polyak * pt + (1 - cfg.polyak) * p)


def _max_diff(agent: SACAgent, official: OfficialREDQ) -> dict[str, float]:
    actor = max((p - q).abs().max().item() for p, q in zip(agent.actor.parameters(), official.actor.parameters()))
    critic = 0.0
    for ens, refs in ((agent.critic, official.critics), (agent.critic_target, official.targets)):
        for e, ref in enumerate(refs):
            ref_linears = [m for m in ref if isinstance(m, nn.Linear)]
            for lin, r in zip(ens.linears, ref_linears):
                critic = max(critic, (lin.weight[e].T - r.weight).abs().max().item(),
                             (lin.bias[e, 0] - r.bias).abs().max().item())
    return {"actor": actor, "critics": critic, "alpha": abs(agent.alpha.item() - official.alpha)}


@pytest.mark.parametrize("delta", [{}, {"actor_update_order": "after_critic_step"}, {"critic_actions": "unit"},
                                   {"alpha_before_first_step": None}])
def test_whole_updates_follow_the_official_loop(delta):
    """Three agent steps of G = 4 at act_limit 3. In fp32 the official defaults agree to a few
    ulps (measured 3e-8 on the actor, 6e-8 on the critics); each pre-issue option moves the
    actor by far more (the old update order by about 1e-2)."""
    cfg = small(utd=4, lr=3e-3, **delta)
    agent = SACAgent(OBS, ACT, cfg, seed=2, action_bounds=BOUNDS)
    official = OfficialREDQ(agent)
    official.gen = clone(agent.update_gen)
    ours_data, official_data = FixedBatches(12, seed=7), FixedBatches(12, seed=7)
    for step in range(3):
        agent.update(ours_data, step)
        official.train(official_data)
    diff = _max_diff(agent, official)
    if not delta:
        assert max(diff.values()) < 1e-6, diff
    else:
        assert diff["actor"] > 1e-3, diff
