"""A critic ensemble as one set of batched tensors, member axis first.

``N`` critics of the same shape are stored as weights ``[E, in, out]`` and run with one
``torch.baddbmm`` per layer instead of a Python loop over ``nn.Module`` s, so an ensemble of ten
costs one kernel per layer. Everything that must stay per member does: initialization (drawn as E
independent ``nn.Linear`` s would be), dropout masks, LayerNorm gains and the spectral-norm power
iteration. ``tests/agents/test_ensemble.py`` pins the ensemble to a plain loop of critics.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from agents.networks import init_linear_


class EnsembleLinear(nn.Module):
    """E independent affine maps ``x @ W_e + b_e``, weight ``[E, in, out]``, bias ``[E, 1, out]``.

    With ``init="torch"`` member ``e`` is initialized exactly as ``nn.Linear(in, out)
    .reset_parameters()`` would be (U(-1/sqrt(in), 1/sqrt(in)) for weight then bias); with
    ``init="xavier"`` as the REDQ/DroQ codes' ``weights_init_`` does an ``nn.Linear``:
    ``xavier_uniform_`` weight (gain 1), zero bias. Members are drawn in order from ``generator``
    (the global RNG when None), so seeding once and building E ``nn.Linear`` s gives the same
    numbers. The weight is stored transposed relative to ``nn.Linear`` so that ``bmm`` needs no
    transpose in the forward pass.
    """

    def __init__(
        self,
        members: int,
        in_features: int,
        out_features: int,
        generator: torch.Generator | None = None,
        init: Literal["torch", "xavier"] = "torch",
    ) -> None:
        super().__init__()
        if init not in ("torch", "xavier"):
            raise ValueError(f"init must be 'torch' or 'xavier', got {init!r}")
        self.members, self.in_features, self.out_features = members, in_features, out_features
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        self.reset_parameters(generator, init)

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator | None = None, init: str = "torch") -> None:
        for e in range(self.members):
            w = torch.empty(self.out_features, self.in_features)
            b = torch.zeros(self.out_features)
            init_linear_(w, b, generator, init)
            self.weight[e].copy_(w.T)
            self.bias[e, 0].copy_(b)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return linear(x, self.weight, self.bias)

    def extra_repr(self) -> str:
        return f"members={self.members}, in={self.in_features}, out={self.out_features}"


def linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``[E, B, in]`` (or ``[B, in]``, shared by all members) -> ``[E, B, out]``."""
    if x.dim() == 2:
        x = x.unsqueeze(0).expand(weight.shape[0], -1, -1)
    return torch.baddbmm(bias, x, weight)


HEAD_BACKWARDS = ("bmm", "product")
"""How the gradient of the critics' one-output layer ``q = x @ w + b`` is formed. "bmm" is
autograd's: ``grad @ w^T`` and ``x^T @ grad``, batched GEMMs with K = 1 and N = 1, which MKL runs
at a few GB/s (0.7-0.8 ms each at [10, 256, 256] on an AVX2 EPYC). "product" writes the first as
the elementwise product it is, plus 0.0 because the GEMM returns +0.0 where the product is -0.0,
and the second as ``(grad^T @ x)^T``, the same dot products as an M = 1 GEMM (0.05 and 0.08 ms).
Only the first is exact by construction, so ``agents.kernels`` checks both on every machine."""


def _autocasting(device_type: str) -> bool:
    try:
        return torch.is_autocast_enabled(device_type)
    except TypeError:  # torch < 2.4 asks per device
        return torch.is_autocast_cpu_enabled() if device_type == "cpu" else torch.is_autocast_enabled()


class _ProductHead(torch.autograd.Function):
    """``baddbmm(b, x, w)`` for ``w`` of shape ``[E, in, 1]`` with the "product" backward."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        return torch.baddbmm(bias, x, weight)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x, weight = ctx.saved_tensors
        need_x, need_w, need_b = ctx.needs_input_grad
        grad_x = (grad * weight.transpose(1, 2)).add_(0.0) if need_x else None
        grad_w = torch.bmm(grad.transpose(1, 2), x).transpose(1, 2) if need_w else None
        grad_b = grad.sum(1, keepdim=True) if need_b else None  # autograd's sum over the broadcast
        return grad_x, grad_w, grad_b


def head(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, backward: str = "bmm") -> torch.Tensor:
    """:func:`linear` for the last layer, its gradient formed as ``backward`` (HEAD_BACKWARDS) says
    where the layer has one output and runs in its own dtype (under autocast autograd's always);
    with no gradient to form, the forward alone."""
    if backward not in HEAD_BACKWARDS:
        raise ValueError(f"head backward {backward!r} is not one of {HEAD_BACKWARDS}")
    if (backward == "bmm" or not torch.is_grad_enabled() or x.dim() != 3 or weight.shape[-1] != 1
            or _autocasting(x.device.type)):
        return linear(x, weight, bias)
    return _ProductHead.apply(x, weight, bias)


class SpectralNorm(nn.Module):
    """Per-member spectral normalization of a batched weight ``[E, in, out]``.

    Keeps one persistent pair of power-iteration vectors per member (buffers ``u`` [E, out] and
    ``v`` [E, in]); each training-mode call does ``n_power_iterations`` steps and returns
    ``W_e / sigma_e`` with ``sigma_e = v_e^T W_e u_e``, the gradient flowing through sigma as in
    Miyato et al. (2018) and ``torch.nn.utils.parametrizations.spectral_norm``, which cannot treat
    the leading member axis as a batch of separate matrices.
    """

    def __init__(
        self,
        members: int,
        in_features: int,
        out_features: int,
        n_power_iterations: int = 1,
        eps: float = 1e-12,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        self.n_power_iterations, self.eps = n_power_iterations, eps
        u = torch.randn(members, out_features, generator=generator)
        v = torch.randn(members, in_features, generator=generator)
        self.register_buffer("u", F.normalize(u, dim=-1, eps=eps))
        self.register_buffer("v", F.normalize(v, dim=-1, eps=eps))

    def forward(self, weight: torch.Tensor) -> torch.Tensor:
        if self.training:
            with torch.no_grad():
                for _ in range(self.n_power_iterations):
                    # weight_e is [in, out]: v <- W u / |W u|, u <- W^T v / |W^T v|
                    v = torch.bmm(weight, self.u.unsqueeze(-1)).squeeze(-1)
                    self.v.copy_(F.normalize(v, dim=-1, eps=self.eps))
                    u = torch.bmm(self.v.unsqueeze(1), weight).squeeze(1)
                    self.u.copy_(F.normalize(u, dim=-1, eps=self.eps))
        u, v = self.u.clone(), self.v.clone()
        sigma = torch.einsum("ei,eio,eo->e", v, weight, u)
        return weight / sigma.view(-1, 1, 1)


class EnsembleLayerNorm(nn.Module):
    """LayerNorm over the feature axis with a separate gain and bias per member."""

    def __init__(self, members: int, features: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(members, 1, features))
        self.bias = nn.Parameter(torch.zeros(members, 1, features))

    def forward(self, x: torch.Tensor, members: torch.Tensor | None = None) -> torch.Tensor:
        w, b = (self.weight, self.bias) if members is None else (self.weight[members], self.bias[members])
        return F.layer_norm(x, x.shape[-1:], eps=self.eps) * w + b


def dropout(x: torch.Tensor, p: float, generator: torch.Generator | None) -> torch.Tensor:
    """Inverted dropout with a mask drawn per element of ``[E, B, H]``, hence per member.

    Written out (instead of ``F.dropout``) so the mask comes from the agent's own generator.
    """
    keep = torch.empty_like(x).bernoulli_(1.0 - p, generator=generator)
    return x * keep / (1.0 - p)


class EnsembleMLP(nn.Module):
    """E independent MLP critics: ``[E, B, in]`` or ``[B, in]`` -> ``[E, B, out_dim]``.

    Each hidden layer is Linear -> Dropout -> LayerNorm -> ReLU, DroQ's order (Hiraoka et al.,
    ``OriginalREDQCodebase/redq/algos/core.py`` ``Mlp``), each stage only when enabled.
    ``spectral_norm_layer`` indexes the Linear layers Python-style (``-2`` is the second-to-last,
    the choice of the regularization study); None disables it. ``generator`` drives the
    initialization and, when set as ``self.generator``, the dropout masks; ``init`` is
    :class:`EnsembleLinear`'s ("torch" or "xavier").
    """

    def __init__(
        self,
        members: int,
        in_dim: int,
        hidden: int,
        depth: int,
        out_dim: int = 1,
        dropout: float = 0.0,
        layer_norm: bool = False,
        spectral_norm_layer: int | None = None,
        generator: torch.Generator | None = None,
        init: Literal["torch", "xavier"] = "torch",
    ) -> None:
        super().__init__()
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {dropout}")
        self.members, self.dropout = members, dropout
        self.generator = generator
        self.head_backward = "bmm"
        """The last layer's gradient (HEAD_BACKWARDS): a kernel pick, set by the agent's ``use_kernels``."""
        dims = [in_dim] + [hidden] * depth + [out_dim]
        self.linears = nn.ModuleList(
            EnsembleLinear(members, d_in, d_out, generator, init) for d_in, d_out in zip(dims[:-1], dims[1:])
        )
        self.norms = nn.ModuleList(EnsembleLayerNorm(members, hidden) for _ in range(depth)) if layer_norm else None
        self.spectral_index: int | None = None
        self.spectral: SpectralNorm | None = None
        if spectral_norm_layer is not None:
            n = len(self.linears)
            if not -n <= spectral_norm_layer < n:
                raise ValueError(f"spectral_norm_layer {spectral_norm_layer} outside the {n} linear layers")
            self.spectral_index = spectral_norm_layer % n
            layer = self.linears[self.spectral_index]
            self.spectral = SpectralNorm(members, layer.in_features, layer.out_features, generator=generator)

    def forward(self, x: torch.Tensor, members: torch.Tensor | None = None) -> torch.Tensor:
        """``members`` (a long tensor of member indices) evaluates only that subset."""
        last = len(self.linears) - 1
        for i, layer in enumerate(self.linears):
            weight, bias = layer.weight, layer.bias
            if i == self.spectral_index:
                weight = self.spectral(weight)
            if members is not None:
                weight, bias = weight[members], bias[members]
            if i == last:
                x = head(x, weight, bias, self.head_backward)
                break
            x = linear(x, weight, bias)
            if self.dropout > 0.0 and self.training:
                x = dropout(x, self.dropout, self.generator)
            if self.norms is not None:
                x = self.norms[i](x, members)
            x = F.relu(x, inplace=True)  # safe: no backward here needs x before the ReLU
        return x.float()  # fp32 out even under bf16 autocast (a no-op otherwise)


def weight_penalty(module: nn.Module, kind: Literal["l1", "l2"]) -> torch.Tensor:
    """L1 = sum |w| or L2 = sum w^2 over every weight matrix in ``module``, biases excluded.

    Weight matrices are those of ``EnsembleLinear`` and ``nn.Linear`` layers (LayerNorm gains are
    excluded too). L2 is the squared Frobenius norm; the regularization study prints its L2
    formula as a sum of absolute values, which we read as a typo.
    """
    weights = [m.weight for m in module.modules() if isinstance(m, (EnsembleLinear, nn.Linear))]
    if kind == "l1":
        return sum(w.abs().sum() for w in weights)
    if kind == "l2":
        return sum(w.square().sum() for w in weights)
    raise ValueError(f"unknown penalty {kind!r}; expected 'l1' or 'l2'")
