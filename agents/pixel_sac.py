"""Pixel SAC with image augmentation: DrQ (Kostrikov, Yarats, Fergus 2021) and RAD (Laskin et al. 2020).

One learning rule, two papers as config deltas:

* DrQ: random shift (pad 4, replicate) with K augmentations of the next observation averaged in
  the target and M augmentations of the observation averaged in the critic loss (K = M = 2).
* RAD: K = M = 1 and one of RAD's augmentations (crop, translate, ...) or a pair of them.
* Pixel SAC: K = M = 1 and no augmentation.

Equations (DrQ paper §3, Eq. 3 and Algorithm 1), for a batch of N transitions:

  V(s')   = min_j Q_bar_j(s', a') - alpha log pi(a'|s'),        a' ~ pi(.|s')
  y_n     = r_n + gamma (1/K) sum_k V(f(s'_n, nu'_{n,k}))
  L_Q     = (1/(N M)) sum_{n,m} sum_j (Q_j(f(s_n, nu_{n,m}), a_n) - y_n)^2
  L_pi    = E[alpha log pi(a|s) - min_j Q_j(s, a)],   a ~ pi(.|s) on detached conv features
  L_alpha = E[alpha (-log pi(a|s) - H_target)]         (log pi held fixed, the official form)

The encoder (SAC-AE's convs + LayerNorm head) belongs to the critic and learns only through L_Q;
the actor has its own head on the detached conv output (the official codes tie only the convs).
Every ``target_update_every`` agent steps the target critic moves by ``critic_target_tau`` and
its encoder by ``encoder_tau``. ``Batch.discount`` already folds gamma and the terminal mask.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from agents import augment, kernels
from agents.networks import TRAINING_COPIES, encoder_parameters, mlp_parameters
from agents.networks import (SACAEEncoder, TwinQ, autocast, feature_head, mlp, orthogonal_init, seeded_init,
                             soft_update_, squashed_gaussian)
from agents.types import Batch, Sampler
from agents.types import ranged


@dataclass(frozen=True)
class PixelSACConfig:
    """Defaults are DrQ's (denisyarats/drq ``config.yaml``); RAD's differences come from its protocol."""

    lr: float = ranged(1e-3, 0, 10)
    """Adam learning rate of actor, critic and encoder; 0 freezes the networks (the CI control)."""
    alpha_lr: float | None = ranged(None, 0, 10)
    """Adam learning rate of log alpha; None means ``lr`` (DrQ). RAD: 1e-4."""
    alpha_beta: float = ranged(0.9, 0, 0.9999)
    """Adam beta1 of the temperature optimizer (RAD: 0.5)."""
    batch_size: int = ranged(512, 1, 2**20)
    """Transitions per update (DrQ paper §5.2 and RAD's paper: 512)."""
    feature_dim: int = ranged(50, 1, 65536)
    """Width of the encoder's LayerNorm head."""
    feature_tanh: bool = True
    """tanh after the LayerNorm (DrQ); RAD's encoders output the LayerNorm directly."""
    hidden_dim: int = ranged(1024, 1, 65536)
    """Width of the two hidden layers of each Q head and of the policy."""
    filters: int = ranged(32, 1, 4096)
    """Conv filters per encoder layer."""
    init_temperature: float = ranged(0.1, 1e-12, 1e6)
    """Initial alpha."""
    target_entropy: float | None = ranged(None, -1e6, 1e6)
    """Temperature target; None means -action_dim."""
    log_std_min: float = ranged(-10.0, -100, 100)
    """Lower bound of the policy's log std (see ``log_std_max``)."""
    log_std_max: float = ranged(2.0, -100, 100)
    """Bounds the policy's log std is squashed into (tanh rescaling, as both official codes)."""
    critic_target_tau: float = ranged(0.01, 0, 1)
    """EMA rate of the target Q heads."""
    encoder_tau: float = ranged(0.05, 0, 1)
    """EMA rate of the target encoder (RAD's 0.05; DrQ moves its whole critic at 0.01)."""
    update_every_steps: int = ranged(1, 1, 10_000)
    """One critic update every this many agent steps (both papers: every step)."""
    actor_update_every: int = ranged(2, 1, 10_000)
    """Actor and temperature updated on agent steps divisible by this."""
    target_update_every: int = ranged(2, 1, 10_000)
    """Target critic and encoder EMA on agent steps divisible by this."""
    num_target_augs: int = ranged(2, 1, 64)
    """K: augmentations of the next observation averaged in the target."""
    num_q_augs: int = ranged(2, 1, 64)
    """M: augmentations of the observation averaged in the critic loss."""
    augmentations: tuple[str, ...] = ("shift",)
    """Names from ``agents.augment.AUGMENTATIONS`` applied in order; () for pixel SAC."""
    aug_pad: int = ranged(4, 0, 256)
    """Shift amplitude in pixels for "shift" (DrQ's image_pad)."""
    image_size: int | None = ranged(None, 1, 2048)
    """Size argument of a crop, window or translate (RAD: crop 84 from 100, translate 100 into a
    108 canvas); None means the observation's size."""
    autocast_bf16: bool = False
    """Run encoder and heads under bf16 autocast (CPU AMX / GPU); fp32 otherwise."""
    device: str = "cpu"

    @property
    def update_rate(self) -> tuple[int, int]:
        """(gradient steps per ``update`` call, agent steps between calls)."""
        return 1, self.update_every_steps

    def validate(self) -> "PixelSACConfig":
        if self.num_target_augs < 1 or self.num_q_augs < 1:
            raise ValueError(f"K and M must be >= 1, got K={self.num_target_augs}, M={self.num_q_augs}")
        if self.lr < 0 or (self.alpha_lr is not None and self.alpha_lr < 0):
            raise ValueError("learning rates must be >= 0")
        for n in ("update_every_steps", "actor_update_every", "target_update_every"):
            if getattr(self, n) < 1:
                raise ValueError(f"{n} must be >= 1")
        return self


def network_bytes(cfg: PixelSACConfig, obs_shape: tuple[int, ...], action_dim: int) -> int:
    """Memory encoder (and its target), actor and twin Q (and its target) take while training,
    without building them: each parameter TRAINING_COPIES times, and one batch's activations
    through the encoder for every augmentation (K + M + 1), forward and backward."""
    enc, repr_dim, enc_acts = encoder_parameters(obs_shape[0], cfg.image_size or obs_shape[-1], cfg.filters)
    head = repr_dim * cfg.feature_dim + 3 * cfg.feature_dim
    actor = head + mlp_parameters(cfg.feature_dim, cfg.hidden_dim, 2 * action_dim)
    critic = enc + head + 2 * mlp_parameters(cfg.feature_dim + action_dim, cfg.hidden_dim, 1)
    params = TRAINING_COPIES * actor + (TRAINING_COPIES + 1) * critic
    passes = cfg.num_target_augs + cfg.num_q_augs + 1
    activations = 2 * cfg.batch_size * passes * (enc_acts + 6 * cfg.hidden_dim)
    return 4 * (params + activations)


# ---------------------------------------------------------------------------------------------
# The losses. Shapes: q [2, ..., B, 1] (twin heads first), reward/discount/log_pi [B, 1].


def soft_value(target_qs: torch.Tensor, log_pi: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """V(s') = min_j Q_bar_j(s', a') - alpha log pi(a'|s')."""
    return target_qs.min(dim=0).values - alpha * log_pi


def augmented_target(reward: torch.Tensor, discount: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """y = r + gamma (1/K) sum_k V_k, ``values`` [K, B, 1]: the target averaged over K augmentations."""
    return reward + discount * values.mean(dim=0)


def critic_loss(qs: torch.Tensor, target_q: torch.Tensor) -> torch.Tensor:
    """(1/(N M)) sum_{n,m} sum_j (Q_j - y_n)^2 for ``qs`` [2, M, B, 1]: the mean over the M
    augmentations of each head's mean squared TD error, summed over the two heads."""
    return (qs - target_q).square().mean(dim=(1, 2, 3)).sum()


def actor_loss(qs: torch.Tensor, log_pi: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    return (alpha * log_pi - qs.min(dim=0).values).mean()


def temperature_loss(alpha: torch.Tensor, log_pi: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """alpha * (-log pi - H_target) with log pi fixed (denisyarats/drq and rad: gradient via alpha)."""
    return (alpha * (-log_pi - target_entropy).detach()).mean()


# ---------------------------------------------------------------------------------------------


class SquashedGaussianActor(nn.Module):
    """Its own LayerNorm head on (detached) conv features, then an MLP to a tanh-Gaussian."""

    def __init__(self, repr_dim: int, action_dim: int, cfg: PixelSACConfig) -> None:
        super().__init__()
        self.head = feature_head(repr_dim, cfg.feature_dim, cfg.feature_tanh)
        self.policy = mlp(cfg.feature_dim, cfg.hidden_dim, 2 * action_dim, depth=2)
        self.log_std_min, self.log_std_max = cfg.log_std_min, cfg.log_std_max

    def forward(self, conv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_std = self.policy(self.head(conv)).chunk(2, dim=-1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(log_std) + 1)
        return mu, log_std

    def sample(self, conv: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """a = tanh(mu + std eps) with its log-probability (tanh change of variables)."""
        mu, log_std = self(conv)
        eps = torch.randn(mu.shape, generator=generator, device=generator.device).to(mu)
        a, log_normal, log_det = squashed_gaussian(mu, log_std, eps, exact=True)
        return a, log_normal.sum(-1, keepdim=True) - log_det.sum(-1, keepdim=True)


class PixelSACAgent:
    estimates_q = False  # no q_estimate (agents.types.Agent)

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, cfg: PixelSACConfig, seed: int) -> None:
        self.cfg = cfg.validate()
        self.action_dim = action_dim
        self.device = dev = torch.device(cfg.device)
        names = tuple(cfg.augmentations)
        size = cfg.image_size or obs_shape[-1]
        pre = obs_shape[-1] if any(n in ("crop", "translate", "window") for n in names) else None
        self._augmentation = (names, size, pre, cfg.aug_pad)
        self.augment = augment.make_augmentation(*self._augmentation)
        self.obs_shape = tuple(obs_shape)
        self.eval_view = augment.eval_transform(names, size, pre)
        # What the encoder sees: 84 after a crop of 100, the 108 canvas after a translate, the
        # rendered size after a window or a pixel augmentation.
        size = self.eval_view(torch.zeros((1, *obs_shape), dtype=torch.uint8)).shape[-1]
        with seeded_init(seed):  # network init only; every later draw uses the named generators
            self.encoder = SACAEEncoder(obs_shape[0], size, cfg.filters, cfg.feature_dim, cfg.feature_tanh).to(dev)
            self.critic = TwinQ(cfg.feature_dim, action_dim, cfg.hidden_dim).to(dev)
            self.actor = SquashedGaussianActor(self.encoder.repr_dim, action_dim, cfg).to(dev)
            for m in (self.encoder, self.critic, self.actor):
                m.apply(orthogonal_init)
            self.encoder_target = SACAEEncoder(obs_shape[0], size, cfg.filters, cfg.feature_dim,
                                               cfg.feature_tanh).to(dev)
            self.critic_target = TwinQ(cfg.feature_dim, action_dim, cfg.hidden_dim).to(dev)
        self.encoder_target.load_state_dict(self.encoder.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.log_alpha = torch.tensor(math.log(cfg.init_temperature), device=dev, requires_grad=True)
        self.target_entropy = -float(action_dim) if cfg.target_entropy is None else cfg.target_entropy
        self.critic_opt = torch.optim.Adam([*self.encoder.parameters(), *self.critic.parameters()], lr=cfg.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        alpha_lr = cfg.lr if cfg.alpha_lr is None else cfg.alpha_lr
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=alpha_lr, betas=(cfg.alpha_beta, 0.999))
        self.kernels = {"adam": kernels.default_adam(dev), "shift": augment.default_shift_method(dev)}
        # Named random streams: acting on the CPU; augmentation on the CPU (so every device draws
        # the same shifts); the policy's reparameterisation noise on the learner's device.
        self.act_gen = torch.Generator(device="cpu").manual_seed(seed + 1)
        self.aug_gen = torch.Generator(device="cpu").manual_seed(seed + 2)
        self.learn_gen = torch.Generator(device=dev).manual_seed(seed + 3)
        self.updates = 0

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    def _autocast(self):
        return autocast(self.device, self.cfg.autocast_bf16)

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, agent_steps: int, eval_mode: bool) -> np.ndarray:
        o = self.eval_view(torch.as_tensor(obs, device=self.device).unsqueeze(0))
        with self._autocast():
            conv = self.encoder.conv(o)
            if eval_mode:
                return torch.tanh(self.actor(conv)[0]).float()[0].cpu().numpy()
            a, _ = self.actor.sample(conv, self.act_gen)
        return a.float()[0].cpu().numpy()

    # ---------------------------------------------------------------- learning
    def augmented(self, obs: torch.Tensor, copies: int) -> torch.Tensor:
        """``copies`` independent augmentations of a batch, stacked ``[copies * B, C, H, W]``."""
        return torch.cat([self.augment(obs, self.aug_gen) for _ in range(copies)])

    def update(self, sampler: Sampler, agent_steps: int) -> dict[str, float]:
        cfg = self.cfg
        if agent_steps % cfg.update_every_steps != 0:
            return {}
        batch: Batch = sampler.sample(cfg.batch_size)
        obs = self.augmented(batch.obs, cfg.num_q_augs)  # f(s, nu_m), m = 1..M
        next_obs = self.augmented(batch.next_obs, cfg.num_target_augs)  # f(s', nu'_k), k = 1..K
        metrics, conv = self.update_critic(obs, batch.action, batch.reward, batch.discount, next_obs)
        if agent_steps % cfg.actor_update_every == 0:
            metrics.update(self.update_actor_and_alpha(conv[: batch.action.shape[0]].detach()))
        if agent_steps % cfg.target_update_every == 0:
            self.update_targets()
        self.updates += 1
        return metrics

    def update_critic(self, obs, action, reward, discount, next_obs) -> tuple[dict[str, float], torch.Tensor]:
        cfg = self.cfg
        k, m, b = cfg.num_target_augs, cfg.num_q_augs, action.shape[0]
        with torch.no_grad(), self._autocast():
            a_next, log_pi_next = self.actor.sample(self.encoder.conv(next_obs), self.learn_gen)
            target_qs = self.critic_target(self.encoder_target(next_obs), a_next).float()
            values = soft_value(target_qs, log_pi_next.float(), self.alpha.detach()).view(k, b, 1)
            target_q = augmented_target(reward, discount, values)
        with self._autocast():
            conv = self.encoder.conv(obs)
            qs = self.critic(self.encoder.head(conv), action.repeat(m, 1)).float().view(2, m, b, 1)
        loss = critic_loss(qs, target_q)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return {"critic_loss": loss.item(), "q_mean": qs.mean().item(), "target_q": target_q.mean().item()}, conv

    def update_actor_and_alpha(self, conv: torch.Tensor) -> dict[str, float]:
        """Actor on detached conv features; the critic is only read (its parameters get no grad)."""
        with self._autocast():
            a, log_pi = self.actor.sample(conv, self.learn_gen)
            qs = self.critic(self.encoder.head(conv), a).float()
        log_pi = log_pi.float()
        loss = actor_loss(qs, log_pi, self.alpha.detach())
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward(inputs=list(self.actor.parameters()))
        self.actor_opt.step()
        a_loss = temperature_loss(self.alpha, log_pi, self.target_entropy)
        self.alpha_opt.zero_grad(set_to_none=True)
        a_loss.backward(inputs=[self.log_alpha])
        self.alpha_opt.step()
        return {"actor_loss": loss.item(), "alpha": self.alpha.item(), "entropy": -log_pi.mean().item()}

    @torch.no_grad()
    def update_targets(self) -> None:
        """Q_bar <- tau Q + (1 - tau) Q_bar; the encoder with its own (larger) rate."""
        soft_update_(self.critic_target.parameters(), self.critic.parameters(), self.cfg.critic_target_tau)
        soft_update_(self.encoder_target.parameters(), self.encoder.parameters(), self.cfg.encoder_tau)

    # ----------------------------------------------------------------- kernels
    def kernel_choices(self) -> list[kernels.Choice]:
        """Steps with bitwise-equal implementations, timed by ``harness.kernels`` (agents.kernels):
        Adam, and the shift's crop where the augmentations hold DrQ's shift (K + M of them an update)."""
        out = [kernels.adam_choice(self._optimizers, self.device)]
        names, size, _, pad = self._augmentation
        if "shift" in names:
            image = (self.obs_shape[0], size, size)
            out.append(kernels.shift_choice(self.cfg.batch_size, image, pad, self.device))
        return out

    def use_kernels(self, picks: dict[str, str]) -> None:
        self.kernels = {**self.kernels, **picks}
        kernels.use_adam(self._optimizers, self.kernels["adam"])
        self.augment = augment.make_augmentation(*self._augmentation, shift_method=self.kernels["shift"])

    @property
    def _optimizers(self) -> tuple[torch.optim.Optimizer, ...]:
        return self.critic_opt, self.actor_opt, self.alpha_opt

    # -------------------------------------------------------------- checkpoint
    _MODULES = ("encoder", "critic", "actor", "encoder_target", "critic_target", "critic_opt", "actor_opt",
                "alpha_opt")

    def state_dict(self) -> dict:
        s = {name: getattr(self, name).state_dict() for name in self._MODULES}
        s.update(log_alpha=self.log_alpha.detach().clone(), updates=self.updates,
                 act_gen=self.act_gen.get_state(), aug_gen=self.aug_gen.get_state(),
                 learn_gen=self.learn_gen.get_state())
        return s

    def load_state_dict(self, s: dict) -> None:
        for name in self._MODULES:
            getattr(self, name).load_state_dict(s[name])
        with torch.no_grad():
            self.log_alpha.copy_(s["log_alpha"])
        self.act_gen.set_state(s["act_gen"])
        self.aug_gen.set_state(s["aug_gen"])
        self.learn_gen.set_state(s["learn_gen"])
        self.updates = int(s["updates"])
        self.use_kernels({})  # the loaded optimizers keep this machine's pick, not the saver's
