"""DrQ-v2's equations on tiny tensors, and the agent's update wiring."""

import io

import numpy as np
import pytest
import torch

from agents.drqv2 import DrQv2Agent, DrQv2Config, actor_loss, critic_loss, critic_target
from agents.networks import linear_schedule, truncated_normal_sample
from agents.replay import Replay, ReplayConfig


def test_critic_target_is_reward_plus_discounted_min_of_twins():
    reward = torch.tensor([[1.0], [2.0]])
    discount = torch.tensor([[0.99 ** 3], [0.0]])  # second transition terminated inside its n steps
    target_qs = torch.tensor([[[5.0], [7.0]], [[4.0], [9.0]]])  # [2 heads, B, 1]
    out = critic_target(reward, discount, target_qs)
    assert out[0, 0].item() == pytest.approx(1.0 + 0.99 ** 3 * 4.0)
    assert out[1, 0].item() == pytest.approx(2.0)


def test_critic_loss_is_sum_of_the_two_mse():
    qs = torch.tensor([[[1.0], [2.0]], [[3.0], [0.0]]])
    target = torch.tensor([[1.5], [1.0]])
    expected = ((1 - 1.5) ** 2 + (2 - 1) ** 2) / 2 + ((3 - 1.5) ** 2 + (0 - 1) ** 2) / 2
    assert critic_loss(qs, target).item() == pytest.approx(expected)


def test_actor_loss_is_minus_mean_of_min():
    qs = torch.tensor([[[1.0], [5.0]], [[2.0], [3.0]]])
    assert actor_loss(qs).item() == pytest.approx(-(1.0 + 3.0) / 2)


def test_schedule_counts_agent_steps():
    assert linear_schedule("linear(1.0,0.1,100000)", 0) == 1.0
    assert linear_schedule("linear(1.0,0.1,100000)", 50_000) == pytest.approx(0.55)
    assert linear_schedule("linear(1.0,0.1,100000)", 10 ** 7) == pytest.approx(0.1)
    assert linear_schedule("0.2", 123) == 0.2
    with pytest.raises(ValueError):
        linear_schedule("cosine(1,2)", 0)


@pytest.mark.parametrize("step, expected", [(0, 1.0), (50, 0.75), (100, 0.5), (150, 0.3), (200, 0.1), (10 ** 6, 0.1)])
def test_step_linear_schedule_is_the_official_two_piece_form(step, expected):
    """utils.schedule's step_linear(init,final1,duration1,final2,duration2): 1.0 -> 0.5 over 100
    agent steps, then 0.5 -> 0.1 over the next 100; step 100 itself is the end of the first piece."""
    assert linear_schedule("step_linear(1.0,0.5,100,0.1,100)", step) == pytest.approx(expected)


@pytest.mark.parametrize("spec", ["step_linear(1,0.5,100)", "linear(1,2)", "linear(a,b,c)", "step_linear 1,2,3,4,5"])
def test_malformed_schedules_are_one_line_errors(spec):
    with pytest.raises(ValueError) as err:
        linear_schedule(spec, 0)
    assert "\n" not in str(err.value) and "bad schedule" in str(err.value)


def test_truncated_normal_clips_noise_and_keeps_gradient():
    mu = torch.full((1000, 2), 0.99, requires_grad=True)
    g = torch.Generator().manual_seed(0)
    a = truncated_normal_sample(mu, 1.0, 0.3, g)
    assert (a < 1.0).all() and (a > -1.0).all() and (a >= 0.69 - 1e-6).all()
    a.sum().backward()
    assert torch.allclose(mu.grad, torch.ones_like(mu))  # straight-through at the clamp


def tiny_agent(lr=1e-3):
    cfg = DrQv2Config(lr=lr, feature_dim=8, hidden_dim=16, batch_size=8, num_expl_steps=0, filters=4,
                      stddev_schedule="0.2")
    return DrQv2Agent((9, 24, 24), 2, cfg, seed=0)


def tiny_replay():
    r = Replay(ReplayConfig(capacity=100, obs_shape=(3, 24, 24), action_dim=2, frame_stack=3, n_step=3,
                            discount=0.99, pixels=True), seed=0)
    rng = np.random.default_rng(0)
    r.start_episode(rng.integers(0, 256, (3, 24, 24), dtype=np.uint8))
    for t in range(40):
        r.add(rng.uniform(-1, 1, 2).astype(np.float32), 1.0, rng.integers(0, 256, (3, 24, 24), dtype=np.uint8),
              False, t == 39)
    return r


def test_encoder_learns_only_through_the_critic():
    agent = tiny_agent()
    seen = {}
    for name, p in agent.encoder.named_parameters():
        p.register_hook(lambda grad, name=name: seen.setdefault(name, []).append(grad.norm().item()))
    agent.update(tiny_replay(), agent_steps=2)
    # one backward pass reached the encoder (the critic's); the actor's loss uses detached features
    assert seen and all(len(v) == 1 for v in seen.values())


def test_encoder_features_are_the_official_ones_in_hwc_order():
    """The copy-free flatten is the official (c, h, w) flatten under a fixed permutation."""
    agent = tiny_agent()
    x = torch.randint(0, 256, (2, 9, 24, 24), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    official = agent.encoder.convnet(x.float() / 255.0 - 0.5)  # [2, 32, h, w]
    torch.testing.assert_close(agent.encoder(x), official.permute(0, 2, 3, 1).flatten(1))
    torch.testing.assert_close(agent.encoder(x.float()), agent.encoder(x))  # uint8 or float frames


def test_actor_step_reads_the_critic_without_touching_its_gradients():
    """The actor's backward is restricted to the actor: the critic's gradients (from its own step)
    are untouched, and the actor gets the gradient a full backward would give it."""
    agent, replay = tiny_agent(), tiny_replay()
    agent.update(replay, agent_steps=2)
    h = agent.encoder(replay.sample(8).obs).detach()
    critic_grads = [p.grad.clone() for p in agent.critic.parameters()]
    agent.update_actor(h, 0.2)
    assert all(torch.equal(g, p.grad) for g, p in zip(critic_grads, agent.critic.parameters()))

    state = agent.learn_gen.get_state()

    def actor_grads(**backward_kwargs):
        agent.learn_gen.set_state(state)
        agent.actor_opt.zero_grad(set_to_none=True)
        a = truncated_normal_sample(agent.actor(h), 0.2, agent.cfg.stddev_clip, agent.learn_gen)
        actor_loss(agent.critic(h, a)).backward(**backward_kwargs)
        return [p.grad.clone() for p in agent.actor.parameters()]

    for full, restricted in zip(actor_grads(), actor_grads(inputs=list(agent.actor.parameters()))):
        torch.testing.assert_close(full, restricted)


def test_update_every_two_steps_and_target_ema():
    agent = tiny_agent()
    replay = tiny_replay()
    before = [p.clone() for p in agent.critic_target.parameters()]
    assert agent.update(replay, agent_steps=3) == {} and agent.updates == 0
    online_before = [p.clone() for p in agent.critic.parameters()]
    m = agent.update(replay, agent_steps=4)
    assert agent.updates == 1 and {"critic_loss", "actor_loss", "q_mean"} <= set(m)
    tau = agent.cfg.critic_target_tau
    for t0, o_new, t_new in zip(before, agent.critic.parameters(), agent.critic_target.parameters()):
        assert torch.allclose(t_new, t0 + tau * (o_new - t0), atol=1e-6)
    assert any(not torch.equal(a, b) for a, b in zip(online_before, agent.critic.parameters()))


def test_lr_zero_changes_nothing():
    agent = tiny_agent(lr=0.0)
    params = [p.clone() for p in list(agent.encoder.parameters()) + list(agent.actor.parameters())]
    for step in range(2, 12, 2):
        agent.update(tiny_replay(), agent_steps=step)
    after = list(agent.encoder.parameters()) + list(agent.actor.parameters())
    assert all(torch.equal(a, b) for a, b in zip(params, after))


def test_state_dict_round_trip_gives_identical_updates():
    a, b = tiny_agent(), tiny_agent()
    ra, rb = tiny_replay(), tiny_replay()
    a.update(ra, 2)
    buf = io.BytesIO()  # through bytes, as a checkpoint is: state dicts share live tensors
    torch.save({"agent": a.state_dict(), "replay": ra.state_dict()}, buf)
    buf.seek(0)
    saved = torch.load(buf, weights_only=False)
    b.load_state_dict(saved["agent"])
    rb.load_state_dict(saved["replay"])
    ma, mb = a.update(ra, 4), b.update(rb, 4)
    assert ma == mb
    obs = np.zeros((9, 24, 24), np.uint8)
    assert np.array_equal(a.act(obs, 100, False), b.act(obs, 100, False))
