"""The shared pieces in agents/networks.py: seeding that leaves the caller's stream alone, and the
one linear init from a generator that both the plain layers and the ensemble draw."""

from __future__ import annotations

import torch
from torch import nn

from agents.ensemble import EnsembleLinear
from agents.networks import init_linear_, reset_linear, seeded_init
from agents.pixel_sac import PixelSACAgent
from tests.agents.test_pixel_sac import OBS, A, tiny


def test_seeded_init_draws_from_the_seed_and_leaves_the_global_stream():
    torch.manual_seed(7)
    before = torch.random.get_rng_state()
    with seeded_init(3):
        a = nn.Linear(4, 5).weight.detach().clone()
    assert torch.equal(torch.random.get_rng_state(), before)
    torch.manual_seed(3)
    assert torch.equal(nn.Linear(4, 5).weight, a)


def test_building_a_pixel_sac_agent_leaves_the_global_stream():
    torch.manual_seed(7)
    before = torch.random.get_rng_state()
    one = PixelSACAgent(OBS, A, tiny(), seed=0)
    assert torch.equal(torch.random.get_rng_state(), before)
    two = PixelSACAgent(OBS, A, tiny(), seed=0)
    for p, q in zip(one.critic.parameters(), two.critic.parameters()):
        assert torch.equal(p, q)


def test_the_ensemble_member_init_is_the_plain_layer_init():
    g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    ens = EnsembleLinear(2, 3, 4, generator=g1, init="torch")
    for e in range(2):
        layer = nn.Linear(3, 4)
        reset_linear(layer, g2)
        assert torch.equal(ens.weight[e], layer.weight.T) and torch.equal(ens.bias[e, 0], layer.bias)
    w, b = torch.empty(4, 3), torch.empty(4)
    init_linear_(w, b, torch.Generator().manual_seed(1), "xavier")
    assert torch.equal(b, torch.zeros(4))
