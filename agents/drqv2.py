"""DrQ-v2 (Yarats et al. 2022): DDPG from pixels with n-step targets, clipped double Q,
random-shift augmentation and a scheduled exploration std.

Equations (paper §3, official ``drqv2.py``), h = f_xi(aug(o)):
  target_q = r^(n) + gamma^n * min_k Q_bar_k(h', a'),   a' = clip(mu(h') + clip(eps, c), -1, 1)
  L_critic = sum_k (Q_k(h, a) - target_q)^2               (encoder trained through this loss)
  L_actor  = -min_k Q_k(sg(h), mu(sg(h)) + clip(eps, c))
  Q_bar <- tau Q + (1 - tau) Q_bar
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from agents import augment, kernels
from agents.networks import TRAINING_COPIES, encoder_parameters, mlp_parameters
from agents.networks import (DDPGActor, PixelEncoder, TwinCritic, autocast, linear_schedule, orthogonal_init,
                             seeded_init, soft_update_, truncated_normal_sample)
from agents.types import Batch, Sampler
from agents.types import ranged


@dataclass(frozen=True)
class DrQv2Config:
    lr: float = ranged(1e-4, 0, 10)
    """Adam learning rate for encoder, actor and critic (humanoid: 8e-5)."""
    feature_dim: int = ranged(50, 1, 65536)
    """Width of the LayerNorm-tanh trunk after the encoder (humanoid: 100)."""
    hidden_dim: int = ranged(1024, 1, 65536)
    """Width of the hidden layers of the actor and of each critic head."""
    batch_size: int = ranged(256, 1, 2**20)
    """Per update (walker: 512)."""
    critic_target_tau: float = ranged(0.01, 0, 1)
    """EMA rate of the target critic after each update."""
    update_every_steps: int = ranged(2, 1, 10_000)
    """One gradient step every this many agent steps."""
    num_expl_steps: int = ranged(2000, 0, 10**10)
    """Agent steps of uniform random actions at the start (4000 frames at action repeat 2)."""
    stddev_schedule: str = "linear(1.0,0.1,100000)"
    """Exploration std, a constant or linear(init,final,duration) in agent steps."""
    stddev_clip: float = ranged(0.3, 0, 100)
    """Clip of the noise in the policy samples of the critic target and the actor loss."""
    aug_pad: int = ranged(4, 0, 256)
    """Random-shift padding in pixels (0 disables augmentation)."""
    filters: int = ranged(32, 1, 4096)
    """Conv filters per encoder layer."""
    autocast_bf16: bool = False
    """Run the encoder and heads under bf16 autocast (CPU AMX / GPU); fp32 otherwise."""
    device: str = "cpu"

    @property
    def update_rate(self) -> tuple[int, int]:
        """(gradient steps per ``update`` call, agent steps between calls)."""
        return 1, self.update_every_steps


def network_bytes(cfg: DrQv2Config, obs_shape: tuple[int, ...], action_dim: int) -> int:
    """Memory encoder, actor, twin critic (and its target) take while training, without building
    them: each parameter TRAINING_COPIES times, and one batch's activations, encoder included
    (twice: the observation and the next one), forward and backward."""
    enc, repr_dim, enc_acts = encoder_parameters(obs_shape[0], obs_shape[-1], cfg.filters)
    trunk = repr_dim * cfg.feature_dim + 3 * cfg.feature_dim
    actor = trunk + mlp_parameters(cfg.feature_dim, cfg.hidden_dim, action_dim)
    critic = trunk + 2 * mlp_parameters(cfg.feature_dim + action_dim, cfg.hidden_dim, 1)
    params = TRAINING_COPIES * (enc + actor) + (TRAINING_COPIES + 1) * critic
    activations = 2 * cfg.batch_size * (2 * enc_acts + 6 * cfg.hidden_dim)
    return 4 * (params + activations)


def critic_target(reward: torch.Tensor, discount: torch.Tensor, target_qs: torch.Tensor) -> torch.Tensor:
    """r^(n) + gamma^n (1 - terminal) min_k Q_bar_k: ``discount`` carries gamma^n and the mask."""
    return reward + discount * target_qs.min(dim=0).values


def critic_loss(qs: torch.Tensor, target_q: torch.Tensor) -> torch.Tensor:
    """Sum over the twin heads of the mean squared TD error (the official MSE(Q1)+MSE(Q2))."""
    return F.mse_loss(qs, target_q.expand_as(qs), reduction="none").mean(dim=(1, 2)).sum()


def actor_loss(qs: torch.Tensor) -> torch.Tensor:
    return -qs.min(dim=0).values.mean()


class DrQv2Agent:
    estimates_q = False  # no q_estimate (agents.types.Agent)

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, cfg: DrQv2Config, seed: int) -> None:
        self.cfg = cfg
        self.action_dim = action_dim
        self.device = torch.device(cfg.device)
        dev = self.device
        with seeded_init(seed):  # seed the init without touching global state
            self.encoder = PixelEncoder(obs_shape[0], obs_shape[-1], cfg.filters)
            rd = self.encoder.repr_dim
            self.actor = DDPGActor(rd, action_dim, cfg.feature_dim, cfg.hidden_dim)
            self.critic = TwinCritic(rd, action_dim, cfg.feature_dim, cfg.hidden_dim)
            for m in (self.encoder, self.actor, self.critic):
                m.apply(orthogonal_init)
        for m in (self.encoder, self.actor, self.critic):
            m.to(dev)
        self.encoder.to(memory_format=torch.channels_last)
        self.critic_target = copy.deepcopy(self.critic)
        self.encoder_opt = torch.optim.Adam(self.encoder.parameters(), lr=cfg.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.obs_shape = tuple(obs_shape)
        self.kernels = {"adam": kernels.default_adam(dev), "shift": augment.default_shift_method(dev)}
        # Named random streams: acting on the CPU, learning on the device.
        self.act_gen = torch.Generator(device="cpu").manual_seed(seed + 1)
        self.learn_gen = torch.Generator(device=dev).manual_seed(seed + 2)
        self.updates = 0

    # ------------------------------------------------------------------ acting
    def _autocast(self):
        return autocast(self.device, self.cfg.autocast_bf16)

    @torch.no_grad()
    def act(self, obs: np.ndarray, agent_steps: int, eval_mode: bool) -> np.ndarray:
        if not eval_mode and agent_steps < self.cfg.num_expl_steps:
            return torch.rand(self.action_dim, generator=self.act_gen).mul(2).sub(1).numpy()
        o = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        with self._autocast():
            mu = self.actor(self.encoder(o)).float().cpu()
        if eval_mode:
            return mu[0].numpy()
        std = linear_schedule(self.cfg.stddev_schedule, agent_steps)
        return truncated_normal_sample(mu, std, None, self.act_gen)[0].numpy()

    # ---------------------------------------------------------------- learning
    def update(self, sampler: Sampler, agent_steps: int) -> dict[str, float]:
        if agent_steps % self.cfg.update_every_steps != 0:
            return {}
        cfg = self.cfg
        batch: Batch = sampler.sample(cfg.batch_size)
        std = linear_schedule(cfg.stddev_schedule, agent_steps)
        obs, next_obs = batch.obs, batch.next_obs
        if cfg.aug_pad > 0:  # uint8 in, uint8 out: the encoder scales in one pass
            obs = augment.random_shift(obs, cfg.aug_pad, self.learn_gen, self.kernels["shift"])
            next_obs = augment.random_shift(next_obs, cfg.aug_pad, self.learn_gen, self.kernels["shift"])
        with self._autocast():
            h = self.encoder(obs)
            with torch.no_grad():
                h_next = self.encoder(next_obs)
        metrics = self.update_critic(h, batch.action, batch.reward, batch.discount, h_next, std)
        metrics.update(self.update_actor(h.detach(), std))
        soft_update_(self.critic_target.parameters(), self.critic.parameters(), cfg.critic_target_tau)
        self.updates += 1
        return metrics

    def update_critic(self, h, action, reward, discount, h_next, std) -> dict[str, float]:
        with torch.no_grad(), self._autocast():
            mu_next = self.actor(h_next)
            a_next = truncated_normal_sample(mu_next, std, self.cfg.stddev_clip, self.learn_gen)
            target_q = critic_target(reward, discount, self.critic_target(h_next, a_next).float())
        with self._autocast():
            qs = self.critic(h, action).float()
        loss = critic_loss(qs, target_q)
        self.encoder_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        self.encoder_opt.step()
        return {"critic_loss": loss.item(), "q_mean": qs.mean().item(), "target_q": target_q.mean().item()}

    def update_actor(self, h, std) -> dict[str, float]:
        with self._autocast():
            mu = self.actor(h)
            a = truncated_normal_sample(mu, std, self.cfg.stddev_clip, self.learn_gen)
            qs = self.critic(h, a).float()
        loss = actor_loss(qs)
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward(inputs=list(self.actor.parameters()))  # the critic is only read
        self.actor_opt.step()
        return {"actor_loss": loss.item(), "actor_std": std}

    # ----------------------------------------------------------------- kernels
    def kernel_choices(self) -> list[kernels.Choice]:
        """Steps with bitwise-equal implementations, timed by ``harness.kernels`` (agents.kernels)."""
        out = [kernels.adam_choice((self.encoder_opt, self.actor_opt, self.critic_opt), self.device)]
        if self.cfg.aug_pad > 0:
            out.append(kernels.shift_choice(self.cfg.batch_size, self.obs_shape, self.cfg.aug_pad, self.device))
        return out

    def use_kernels(self, picks: dict[str, str]) -> None:
        self.kernels = {**self.kernels, **picks}
        kernels.use_adam((self.encoder_opt, self.actor_opt, self.critic_opt), self.kernels["adam"])

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict:
        return {
            "encoder": self.encoder.state_dict(), "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(), "critic_target": self.critic_target.state_dict(),
            "encoder_opt": self.encoder_opt.state_dict(), "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(), "act_gen": self.act_gen.get_state(),
            "learn_gen": self.learn_gen.get_state(), "updates": self.updates,
        }

    def load_state_dict(self, s: dict) -> None:
        for name in ("encoder", "actor", "critic", "critic_target", "encoder_opt", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(s[name])
        self.act_gen.set_state(s["act_gen"])
        self.learn_gen.set_state(s["learn_gen"])
        self.updates = int(s["updates"])
        self.use_kernels({})  # the loaded optimizers keep this machine's pick, not the saver's
