"""Every kernel choice an agent offers is bitwise its default, alone and over whole updates: the
premise that lets a stopwatch pick among them (agents.kernels)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from agents import kernels
from agents.drqv2 import DrQv2Agent, DrQv2Config
from agents.pixel_sac import PixelSACAgent, PixelSACConfig
from agents.replay import Replay, ReplayConfig
from harness import kernels as picker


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
