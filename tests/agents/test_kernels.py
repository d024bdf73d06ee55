"""Every kernel choice an agent offers is bitwise its default, alone and over whole updates: the
premise that lets a stopwatch pick among them (agents.kernels)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
import torch

from agents import ensemble, kernels
from agents.drqv2 import DrQv2Agent, DrQv2Config
from agents.pixel_sac import PixelSACAgent, PixelSACConfig
from agents.replay import Replay, ReplayConfig
from agents.sac import SACAgent, SACConfig
from harness import kernels as picker
from tests.agents.test_sac import ToySampler


def _drqv2():
    return DrQv2Agent((9, 20, 20), 2, DrQv2Config(batch_size=8, feature_dim=8, hidden_dim=16, filters=4), seed=0)


def _drq():
    return PixelSACAgent((9, 20, 20), 2, PixelSACConfig(batch_size=8, feature_dim=8, hidden_dim=16, filters=4,
                                                         augmentations=("shift",)), seed=0)


def _replay(size: int = 20) -> Replay:
    r = Replay(ReplayConfig(capacity=200, obs_shape=(3, size, size), action_dim=2, frame_stack=3, n_step=1,
                            discount=0.99, pixels=True), seed=0)
    rng = np.random.default_rng(0)
    r.start_episode(rng.integers(0, 256, (3, size, size), dtype=np.uint8))
    for _ in range(60):
        r.add(rng.uniform(-1, 1, 2).astype(np.float32), float(rng.normal()),
              rng.integers(0, 256, (3, size, size), dtype=np.uint8), False, False)
    return r


@pytest.mark.parametrize("make", [_drqv2, _drq], ids=["drqv2", "drq"])
def test_every_option_of_every_choice_returns_the_defaults_bits(make):
    agent = make()
    choices = agent.kernel_choices()
    assert {c.name for c in choices} == {"adam", "shift"}
    for c in choices:
        assert c.options == kernels.OPTIONS[c.name] and c.default in c.options
        pick = picker.measure(c, rounds=2)
        assert pick.refused == () and pick.option in c.options and set(pick.ms) == set(c.options)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_adams_foreach_path_steps_bitwise_as_its_for_loop(dtype):
    """The arithmetic the choice rests on, on tiny tensors with real hyper-parameters (RAD's alpha betas)."""
    gen = torch.Generator().manual_seed(0)
    start = [torch.randn(s, generator=gen, dtype=dtype) for s in [(4, 3, 3, 3), (4,), (64, 300), ()]]
    grads = [[torch.randn(p.shape, generator=gen, dtype=dtype) for p in start] for _ in range(4)]
    ends = []
    for option in kernels.ADAM_OPTIONS:
        ps = [p.clone().requires_grad_() for p in start]
        opt = torch.optim.Adam(ps, lr=3e-3, betas=(0.5, 0.999))
        kernels.use_adam([opt], option)
        for g in grads:
            for p, gi in zip(ps, g):
                p.grad = gi.clone()
            opt.step()
        ends.append(ps)
    assert all(torch.equal(a, b) for a, b in zip(*ends))
    assert not torch.equal(ends[0][0], start[0])  # it did step
    # and the comparison can tell: fused Adam, which rounds differently, is not bitwise the same
    ps = [p.clone().requires_grad_() for p in start]
    opt = torch.optim.Adam(ps, lr=3e-3, betas=(0.5, 0.999), fused=True)
    for g in grads:
        for p, gi in zip(ps, g):
            p.grad = gi.clone()
        opt.step()
    assert not all(torch.equal(a, b) for a, b in zip(ends[0], ps))


@pytest.mark.parametrize("make", [_drqv2, _drq], ids=["drqv2", "drq"])
def test_whole_updates_are_bitwise_the_same_under_every_combination_of_picks(make):
    results = []
    names = [c.name for c in make().kernel_choices()]
    for combo in itertools.product(*(kernels.OPTIONS[n] for n in names)):
        agent, replay = make(), _replay()
        agent.use_kernels(dict(zip(names, combo)))
        for step in range(0, 8, 2):
            agent.update(replay, 10_000 + step)
        assert agent.updates > 0
        results.append([p.detach().clone() for m in (agent.encoder, agent.actor, agent.critic) for p in m.parameters()])
    assert len(results) == 4
    assert all(all(torch.equal(a, b) for a, b in zip(results[0], r)) for r in results[1:])


def test_a_loaded_checkpoint_keeps_this_machines_pick_not_the_savers():
    saver = _drqv2()
    saver.use_kernels({"adam": "foreach"})
    loader = _drqv2()
    loader.use_kernels({"adam": "for-loop"})
    loader.load_state_dict(saver.state_dict())
    assert loader.kernels["adam"] == "for-loop"
    assert all(g["foreach"] is False for o in (loader.encoder_opt, loader.actor_opt, loader.critic_opt)
               for g in o.param_groups)


# -------------------------------------------------------------------- the critics' one-output layer

_SAC_CONFIGS = {
    "redq": SACConfig(num_critics=10, num_min=2, utd=4, hidden=32, batch_size=16, policy_loss="mean"),
    "droq": SACConfig(num_critics=2, utd=4, hidden=32, batch_size=16, dropout=0.01, layer_norm=True),
    "spectral-head": SACConfig(hidden=32, batch_size=16, spectral_norm_layer=-1),
}


def test_sac_offers_the_head_choice_and_each_option_is_the_defaults_bits():
    agent = SACAgent(3, 2, _SAC_CONFIGS["redq"], seed=0)
    (choice,) = agent.kernel_choices()
    assert choice.name == "critic_head" and choice.options == kernels.OPTIONS["critic_head"] and choice.default == "bmm"
    pick = picker.measure(choice, rounds=2)
    assert pick.refused == () and set(pick.ms) == set(choice.options)
    # no layer to offer it for: no hidden layer, or bf16 autocast (where autograd's always runs)
    assert SACAgent(3, 2, replace(_SAC_CONFIGS["redq"], depth=0), seed=0).kernel_choices() == []
    assert SACAgent(3, 2, replace(_SAC_CONFIGS["redq"], autocast_bf16=True), seed=0).kernel_choices() == []


def test_the_product_heads_gradient_is_autograds_bit_for_bit_signed_zeros_included():
    """The equations on tiny tensors: d/dx = grad w^T (one product each, +0.0 where the GEMM gives
    it), d/dw = x^T grad, d/db = the sum over the batch, against autograd's baddbmm backward."""
    gen = torch.Generator().manual_seed(0)
    x = torch.relu(torch.randn(3, 5, 4, generator=gen)).requires_grad_()
    w = torch.tensor([[[0.0], [-0.0], [-1e-30], [2.0]]]).repeat(3, 1, 1).requires_grad_()
    b = torch.randn(3, 1, 1, generator=gen).requires_grad_()
    grad = torch.randn(3, 5, 1, generator=gen)
    grad[0, 0], grad[1, 1], grad[2, 2] = 0.0, -0.0, 1e-30
    want = torch.autograd.grad(ensemble.head(x, w, b, "bmm"), (x, w, b), grad)
    got = torch.autograd.grad(ensemble.head(x, w, b, "product"), (x, w, b), grad)
    assert torch.equal(ensemble.head(x, w, b, "product"), ensemble.head(x, w, b, "bmm"))
    assert picker.bitwise_equal(got, want)
    assert torch.equal(got[0], grad * w.transpose(1, 2))  # the product it is, up to the sign of zeros
    assert (want[0] == 0).any() and not (torch.signbit(want[0]) & (want[0] == 0)).any()
    with pytest.raises(ValueError, match="not one of"):
        ensemble.head(x, w, b, "fused")


def test_a_product_without_the_plus_zero_is_refused(monkeypatch):
    """The check can fail: a bare product returns -0.0 where the GEMM returns +0.0, and the
    picker, comparing bits, never picks it, however fast."""
    class Bare(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x, weight, bias):
            ctx.save_for_backward(x, weight)
            return torch.baddbmm(bias, x, weight)

        @staticmethod
        def backward(ctx, grad):
            x, weight = ctx.saved_tensors
            return grad * weight.transpose(1, 2), torch.bmm(x.transpose(1, 2), grad), grad.sum(1, keepdim=True)

    monkeypatch.setattr(ensemble, "_ProductHead", Bare)
    pick = picker.measure(kernels.head_choice(2, 16, 8, "cpu"), rounds=1)
    assert pick.refused == ("product",) and pick.option == "bmm"


@pytest.mark.parametrize("name", list(_SAC_CONFIGS))
def test_whole_sac_updates_are_bitwise_the_same_under_either_head(name):
    """REDQ's ten critics, DroQ's dropout and LayerNorm, a spectral-normed head: three updates each."""
    start = [p.detach().clone() for p in SACAgent(3, 2, _SAC_CONFIGS[name], seed=0).critic.parameters()]
    results = []
    for option in kernels.OPTIONS["critic_head"]:
        agent = SACAgent(3, 2, _SAC_CONFIGS[name], seed=0)
        agent.use_kernels({"critic_head": option})
        assert agent.critic.head_backward == agent.critic_target.head_backward == option
        sampler = ToySampler(obs_dim=3, action_dim=2, discount=0.99)
        for _ in range(3):
            agent.update(sampler, 10_000)
        results.append([p.detach().clone() for m in (agent.actor, agent.critic, agent.critic_target)
                        for p in m.parameters()] + [agent.log_alpha.detach().clone()])
    assert picker.bitwise_equal(results[0], results[1])
    assert not any(torch.equal(a, b) for a, b in zip(start, list(agent.critic.parameters())))  # they moved
