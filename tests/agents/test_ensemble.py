"""The batched critic ensemble equals a plain loop of independent critics, member by member."""

import pytest
import torch
from torch import nn

from agents.ensemble import EnsembleLinear, EnsembleMLP, SpectralNorm, dropout, weight_penalty

torch.set_num_threads(1)
E, B, IN, H = 4, 16, 7, 32


def loop_critics(layer_norm: bool) -> list[nn.Sequential]:
    """E plain critics drawn layer by layer, members in order: the ensemble's drawing order."""
    dims = [IN, H, H, 1]
    layers = [[nn.Linear(d_in, d_out) for _ in range(E)] for d_in, d_out in zip(dims[:-1], dims[1:])]
    critics = []
    for e in range(E):
        mods = []
        for i, row in enumerate(layers):
            mods.append(row[e])
            if i < len(layers) - 1:
                mods += ([nn.LayerNorm(H)] if layer_norm else []) + [nn.ReLU()]
        critics.append(nn.Sequential(*mods))
    return critics


def test_linear_init_equals_nn_linear():
    torch.manual_seed(3)
    ens = EnsembleLinear(E, IN, H)
    torch.manual_seed(3)
    ref = [nn.Linear(IN, H) for _ in range(E)]
    for e in range(E):
        torch.testing.assert_close(ens.weight[e], ref[e].weight.T, rtol=0, atol=0)
        torch.testing.assert_close(ens.bias[e, 0], ref[e].bias, rtol=0, atol=0)


def test_generator_init_is_reproducible():
    a = EnsembleMLP(E, IN, H, 2, generator=torch.Generator().manual_seed(1))
    b = EnsembleMLP(E, IN, H, 2, generator=torch.Generator().manual_seed(1))
    for pa, pb in zip(a.parameters(), b.parameters()):
        assert torch.equal(pa, pb)


@pytest.mark.parametrize("layer_norm", [False, True])
@pytest.mark.parametrize("shared_input", [True, False])
def test_ensemble_equals_loop_outputs_and_gradients(layer_norm, shared_input):
    torch.manual_seed(0)
    ens = EnsembleMLP(E, IN, H, 2, layer_norm=layer_norm)
    torch.manual_seed(0)
    critics = loop_critics(layer_norm)
    x = torch.randn(B, IN) if shared_input else torch.randn(E, B, IN)
    x_ens, x_ref = x.clone().requires_grad_(), x.clone().requires_grad_()

    q = ens(x_ens)
    q_ref = torch.stack([c(x_ref if shared_input else x_ref[e]) for e, c in enumerate(critics)])
    assert q.shape == (E, B, 1)
    torch.testing.assert_close(q, q_ref)

    target = torch.randn(E, B, 1)
    (q - target).square().mean(dim=(1, 2)).sum().backward()
    (q_ref - target).square().mean(dim=(1, 2)).sum().backward()
    torch.testing.assert_close(x_ens.grad, x_ref.grad)
    for i, layer in enumerate(ens.linears):
        for e, c in enumerate(critics):
            ref_linear = [m for m in c if isinstance(m, nn.Linear)][i]
            torch.testing.assert_close(layer.weight.grad[e], ref_linear.weight.grad.T)
            torch.testing.assert_close(layer.bias.grad[e, 0], ref_linear.bias.grad)
    if layer_norm:
        for i, norm in enumerate(ens.norms):
            for e, c in enumerate(critics):
                ref_norm = [m for m in c if isinstance(m, nn.LayerNorm)][i]
                torch.testing.assert_close(norm.weight.grad[e, 0], ref_norm.weight.grad)


def test_member_subset_equals_indexing_the_full_ensemble():
    ens = EnsembleMLP(E, IN, H, 2, layer_norm=True, spectral_norm_layer=-2,
                      generator=torch.Generator().manual_seed(0)).eval()
    x = torch.randn(B, IN)
    subset = torch.tensor([3, 1])
    torch.testing.assert_close(ens(x, subset), ens(x)[subset])


def test_dropout_masks_differ_across_members():
    ens = EnsembleMLP(E, IN, H, 2, dropout=0.5, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():  # make every member the same network, so only the masks can differ
        for p in ens.parameters():
            p.copy_(p[:1].expand_as(p))
    ens.generator = torch.Generator().manual_seed(1)
    x = torch.randn(B, IN)
    q = ens(x)
    for e in range(1, E):
        assert not torch.allclose(q[0], q[e])
    ens.eval()
    q = ens(x)
    for e in range(1, E):
        torch.testing.assert_close(q[0], q[e])


def test_dropout_is_inverted_and_seeded():
    x = torch.ones(E, 2000, H)
    y = dropout(x, 0.25, torch.Generator().manual_seed(0))
    torch.testing.assert_close(y.unique(), torch.tensor([0.0, 1.0 / 0.75]))
    assert abs((y == 0).float().mean().item() - 0.25) < 0.01
    assert torch.equal(y, dropout(x, 0.25, torch.Generator().manual_seed(0)))
    assert not torch.equal(y[0], y[1])


def test_spectral_norm_bounds_each_members_largest_singular_value():
    ens = EnsembleMLP(E, IN, H, 2, spectral_norm_layer=-2, generator=torch.Generator().manual_seed(0))
    layer = ens.linears[ens.spectral_index]
    assert ens.spectral_index == 1
    with torch.no_grad():
        layer.weight.mul_(torch.arange(1.0, E + 1).view(-1, 1, 1) * 3)  # distinct norms per member
    raw = torch.linalg.svdvals(layer.weight.detach()).max(-1).values
    assert (raw > 1.5).all()
    x = torch.randn(B, IN)
    for _ in range(100):
        ens(x)
    ens.eval()
    normalized = ens.spectral(layer.weight.detach())
    torch.testing.assert_close(torch.linalg.svdvals(normalized).max(-1).values, torch.ones(E), atol=1e-3, rtol=0)


def test_spectral_norm_matches_torch_for_one_member():
    """One member against ``torch.nn.utils.parametrizations.spectral_norm`` on the same matrix."""
    w = torch.randn(1, IN, H)
    sn = SpectralNorm(1, IN, H, n_power_iterations=50, generator=torch.Generator().manual_seed(0))
    ours = sn(w)[0]
    lin = nn.Linear(IN, H, bias=False)
    with torch.no_grad():
        lin.weight.copy_(w[0].T)
    ref = nn.utils.parametrizations.spectral_norm(lin, n_power_iterations=50)
    torch.testing.assert_close(ours, ref.weight.T.detach(), atol=1e-4, rtol=1e-4)


def test_weight_penalty_sums_weight_matrices_only():
    ens = EnsembleMLP(E, IN, H, 2, layer_norm=True, generator=torch.Generator().manual_seed(0))
    weights = [layer.weight for layer in ens.linears]
    l1 = sum(w.abs().sum() for w in weights)
    l2 = sum((w * w).sum() for w in weights)
    torch.testing.assert_close(weight_penalty(ens, "l1"), l1)
    torch.testing.assert_close(weight_penalty(ens, "l2"), l2)
    with torch.no_grad():  # biases and LayerNorm gains do not count
        for layer in ens.linears:
            layer.bias.fill_(100.0)
        for norm in ens.norms:
            norm.weight.fill_(100.0)
    torch.testing.assert_close(weight_penalty(ens, "l1"), l1)
    with pytest.raises(ValueError):
        weight_penalty(ens, "l3")


def test_bad_arguments_raise():
    with pytest.raises(ValueError):
        EnsembleMLP(E, IN, H, 2, dropout=1.0)
    with pytest.raises(ValueError):
        EnsembleMLP(E, IN, H, 2, spectral_norm_layer=3)
