"""Building blocks shared by the learning rules, each in one place: MLPs, the pixel encoders,
actor and twin-Q heads, the squashed Gaussian, linear init from a generator, seeded network
init, bf16 autocast and the soft target update.

Critic ensembles with dropout, LayerNorm and spectral norm live in ``agents/ensemble.py``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Iterator

import torch
import torch.nn.functional as F
from torch import nn


# ------------------------------------------------------------------ randomness and precision
@contextlib.contextmanager
def seeded_init(seed: int) -> Iterator[None]:
    """Build networks whose default init draws from ``seed``, leaving every caller's random
    stream where it was: torch's CPU generator is forked, seeded and restored on exit. The one
    idiom for modules whose constructors draw from torch's generator (``nn.Linear``,
    ``nn.Conv2d``, ``orthogonal_init``); draws after init use named ``torch.Generator`` streams."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def autocast(device: torch.device, enabled: bool):
    """bf16 autocast on ``device`` when ``enabled`` (CPU AMX / GPU tensor cores); a no-op otherwise."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=enabled)


@torch.no_grad()
def soft_update_(target: Iterable[torch.Tensor], online: Iterable[torch.Tensor], tau: float) -> None:
    """Polyak averaging, target <- target + tau (online - target), over matching parameter lists."""
    torch._foreach_lerp_(list(target), list(online), tau)


# --------------------------------------------------------------------------- initialization
@torch.no_grad()
def init_linear_(weight: torch.Tensor, bias: torch.Tensor, generator: torch.Generator | None,
                 init: str = "torch", chunks: int = 1) -> None:
    """One linear layer's ``weight`` ``[out, in]`` and ``bias`` drawn from ``generator``:
    ``"torch"`` is ``nn.Linear``'s default (kaiming uniform with a = sqrt(5), uniform bias);
    ``"xavier"`` the REDQ/DroQ codes' ``weights_init_`` (xavier uniform, gain 1, zero bias), with
    ``chunks`` > 1 drawing the output rows as that many stacked layers, one after the other."""
    if init == "xavier":
        for rows in weight.chunk(chunks, dim=0):
            nn.init.xavier_uniform_(rows, gain=1.0, generator=generator)
        bias.zero_()
        return
    fan_in = weight.shape[1]
    bound = 1.0 / math.sqrt(fan_in) if fan_in > 0 else 0.0
    nn.init.kaiming_uniform_(weight, a=math.sqrt(5), generator=generator)
    nn.init.uniform_(bias, -bound, bound, generator=generator)


def reset_linear(layer: nn.Linear, generator: torch.Generator) -> None:
    """``nn.Linear``'s default initialization, drawn from ``generator`` instead of the global RNG."""
    init_linear_(layer.weight, layer.bias, generator, "torch")


def xavier_linear(layer: nn.Linear, generator: torch.Generator, chunks: int = 1) -> None:
    """The official ``weights_init_``: ``xavier_uniform_`` weight (gain 1), zero bias. ``chunks``
    > 1 draws the output rows as that many stacked layers, one after the other (our actor's one
    mean/log-std head is the official separate mean and log-std layers, fan_out = A each)."""
    init_linear_(layer.weight, layer.bias, generator, "xavier", chunks)


# ------------------------------------------------------------------------ squashed Gaussian
TANH_EPSILON = 1e-6
"""REDQ's ``ACTION_BOUND_EPSILON`` (redq/algos/core.py)."""


def tanh_log_det(u: torch.Tensor, tanh_u: torch.Tensor, exact: bool) -> torch.Tensor:
    """log |d tanh(u) / du| = log(1 - tanh(u)^2), elementwise: exactly, as
    2 (log 2 - u - softplus(-2u)), or as the official ``log(1 - tanh(u)^2 + 1e-6)``."""
    if exact:
        return 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    return torch.log(1 - tanh_u.pow(2) + TANH_EPSILON)


def squashed_gaussian(mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor,
                      exact: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A reparameterized tanh-Gaussian draw a = tanh(mu + sigma eps), with the elementwise terms
    of its log-probability: (a, log N(u; mu, sigma), log |d tanh(u)/du|). log pi(a) is the sum
    over action dimensions of the second minus the third (callers keep their reduction order)."""
    u = mean + log_std.exp() * eps
    action = torch.tanh(u)
    log_normal = -0.5 * eps.square() - log_std - 0.5 * math.log(2 * math.pi)
    return action, log_normal, tanh_log_det(u, action, exact)


def mlp(in_dim: int, hidden: int, out_dim: int, depth: int = 2) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = in_dim
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def orthogonal_init(m: nn.Module) -> None:
    """DrQ-v2's ``utils.weight_init``: orthogonal weights, zero biases, ReLU gain for convs."""
    if isinstance(m, nn.Linear):
        nn.init.orthogonal_(m.weight.data)
        if m.bias is not None:
            m.bias.data.fill_(0.0)
    elif isinstance(m, nn.Conv2d):
        nn.init.orthogonal_(m.weight.data, nn.init.calculate_gain("relu"))
        if m.bias is not None:
            m.bias.data.fill_(0.0)


def conv_out_size(size: int, strides: tuple[int, ...]) -> int:
    for s in strides:
        size = (size - 3) // s + 1
    return size


TRAINING_COPIES = 4
"""Float32 tensors a trained parameter costs: itself, its gradient and Adam's two moments."""


def mlp_parameters(in_dim: int, hidden: int, out_dim: int, depth: int = 2) -> int:
    """Weights and biases of :func:`mlp` (``depth`` hidden layers of width ``hidden``)."""
    return in_dim * hidden + hidden + (depth - 1) * (hidden * hidden + hidden) + hidden * out_dim + out_dim


def encoder_parameters(in_channels: int, image_size: int, filters: int) -> tuple[int, int, int]:
    """(parameters, repr_dim, activations per frame) of :class:`PixelEncoder`, without building it."""
    params, c, side, acts = 0, in_channels, image_size, 0
    for s in PixelEncoder.strides:
        params += 9 * c * filters + filters
        side = (side - 3) // s + 1
        acts += filters * max(side, 0) ** 2
        c = filters
    return params, filters * max(side, 0) ** 2, acts


class PixelEncoder(nn.Module):
    """DrQ-v2's encoder: 4 conv layers of 32 3x3 filters (strides 2,1,1,1), ReLU, flattened.

    Inputs are uint8 or float frames in [0, 255]; the /255 - 0.5 scaling is done here, in one
    pass, so the replay can stay uint8. Kept in channels_last, the layout oneDNN's CPU
    convolutions prefer, and flattened in that (h, w, c) order, which costs no copy: the trunk
    after it sees the official (c, h, w) features relabelled by a fixed permutation, an equal
    model (its orthogonal init is permutation invariant and Adam is elementwise).
    """

    strides = (2, 1, 1, 1)

    def __init__(self, in_channels: int, image_size: int, filters: int = 32) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = in_channels
        for s in self.strides:
            layers += [nn.Conv2d(c, filters, 3, stride=s), nn.ReLU(inplace=True)]
            c = filters
        self.convnet = nn.Sequential(*layers)
        side = conv_out_size(image_size, self.strides)
        self.repr_dim = filters * side * side
        self.register_buffer("offset", torch.tensor(-0.5), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # float32 whatever obs' dtype, written channels-last in the same pass
        x = torch.empty(obs.shape, dtype=torch.result_type(self.offset, obs), device=obs.device,
                        memory_format=torch.channels_last)
        torch.add(self.offset, obs, alpha=1.0 / 255.0, out=x)
        return self.convnet(x).permute(0, 2, 3, 1).flatten(1)


class DDPGActor(nn.Module):
    """Trunk (Linear -> LayerNorm -> tanh) then an MLP to tanh-squashed action means."""

    def __init__(self, repr_dim: int, action_dim: int, feature_dim: int, hidden: int) -> None:
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())
        self.policy = mlp(feature_dim, hidden, action_dim, depth=2)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.policy(self.trunk(h)))


class TwinQ(nn.Module):
    """Two Q heads on features and action; outputs stacked member-first ``[2, ..., 1]``."""

    def __init__(self, feature_dim: int, action_dim: int, hidden: int) -> None:
        super().__init__()
        self._heads(feature_dim + action_dim, hidden)

    def _heads(self, in_dim: int, hidden: int) -> None:
        self.q1 = mlp(in_dim, hidden, 1, depth=2)
        self.q2 = mlp(in_dim, hidden, 1, depth=2)

    def forward(self, h: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([h, action], dim=-1)
        return torch.stack([self.q1(x), self.q2(x)])


class TwinCritic(TwinQ):
    """:class:`TwinQ` on one shared trunk (DrQ-v2's critic); outputs stacked member-first [2, B, 1].
    The trunk is built before the heads, as the official critic draws its init."""

    def __init__(self, repr_dim: int, action_dim: int, feature_dim: int, hidden: int) -> None:
        nn.Module.__init__(self)
        self.trunk = nn.Sequential(nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())
        self._heads(feature_dim + action_dim, hidden)

    def forward(self, h: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return super().forward(self.trunk(h), action)


def truncated_normal_sample(mu: torch.Tensor, std: float, clip: float | None,
                            generator: torch.Generator | None = None, eps: float = 1e-6) -> torch.Tensor:
    """DrQ-v2's ``TruncatedNormal.sample``: noise clipped to [-clip, clip], the action clamped
    to (-1, 1) with a straight-through gradient so the actor still learns at the boundary."""
    noise = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype) * std
    if clip is not None:
        noise = noise.clamp(-clip, clip)
    x = mu + noise
    clamped = x.clamp(-1.0 + eps, 1.0 - eps)
    return x - x.detach() + clamped.detach()


def linear_schedule(spec: str | float, step: int) -> float:
    """DrQ-v2's ``utils.schedule`` in agent steps: a constant, ``linear(init,final,duration)``, or
    ``step_linear(init,final1,duration1,final2,duration2)`` (linear to final1 over duration1, then
    to final2 over the next duration2; step = duration1 still belongs to the first piece)."""
    if isinstance(spec, (int, float)):
        return float(spec)
    s = spec.strip()
    try:
        return float(s)
    except ValueError:
        pass
    name, _, rest = s.partition("(")
    arity = {"linear": 3, "step_linear": 5}
    args = rest[:-1].split(",") if rest.endswith(")") else []
    if name.strip() not in arity or len(args) != arity[name.strip()]:
        raise ValueError(f"bad schedule {spec!r}: expected a number, linear(init,final,duration) or "
                         "step_linear(init,final1,duration1,final2,duration2)")
    try:
        values = [float(v) for v in args]
    except ValueError:
        raise ValueError(f"bad schedule {spec!r}: its arguments must be numbers") from None
    if name.strip() == "linear":
        init, final, duration = values
        return _mix(init, final, step / duration if duration > 0 else 1.0)
    init, final1, duration1, final2, duration2 = values
    if step <= duration1:
        return _mix(init, final1, step / duration1 if duration1 > 0 else 1.0)
    return _mix(final1, final2, (step - duration1) / duration2 if duration2 > 0 else 1.0)


def _mix(start: float, end: float, fraction: float) -> float:
    mix = min(max(fraction, 0.0), 1.0)
    return (1.0 - mix) * start + mix * end


def count_parameters(*modules: nn.Module) -> int:
    """Parameters of the modules together (done.json's ``parameters``)."""
    return sum(p.numel() for m in modules for p in m.parameters())


class SACAEEncoder(nn.Module):
    """SAC-AE's encoder as DrQ and RAD use it: :class:`PixelEncoder`'s 4 conv layers of 32 filters,
    then a head Linear -> LayerNorm (-> tanh) to ``feature_dim``.

    ``conv`` and ``head`` are kept apart because the official codes (denisyarats/drq ``drq.py``,
    MishaLaskin/rad ``curl_sac.py``) tie only the convolutions between actor and critic: the actor
    puts its own head on the critic's *detached* conv output. RAD's encoders skip the tanh
    (``output_logits=True``), DrQ's apply it.
    """

    def __init__(self, in_channels: int, image_size: int, filters: int = 32, feature_dim: int = 50,
                 tanh: bool = True) -> None:
        super().__init__()
        self.conv = PixelEncoder(in_channels, image_size, filters)
        self.repr_dim = self.conv.repr_dim
        self.feature_dim = feature_dim
        self.head = feature_head(self.repr_dim, feature_dim, tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.conv(obs))


def feature_head(repr_dim: int, feature_dim: int, tanh: bool = True) -> nn.Sequential:
    """SAC-AE's Linear -> LayerNorm (-> tanh) projection of flattened conv features."""
    layers: list[nn.Module] = [nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim)]
    if tanh:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)
