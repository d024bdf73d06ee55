"""Soft actor-critic with an N-member critic ensemble: SAC, REDQ, DroQ and the regularized SACs.

One learning rule, several papers as config deltas (Haarnoja et al. 2018; Chen et al. 2021):

* SAC: ``num_critics=2, num_min=2, utd=1, policy_loss="min"``.
* REDQ: ``num_critics=10, num_min=2, utd=20, policy_loss="mean"``; the policy is updated once
  per agent step, after the last of the G critic updates (``policy_delay=None``).
* DroQ: SAC at ``utd=20`` with ``dropout=p, layer_norm=True``. The REDQ codebase (which DroQ
  and the regularization study fork) averages the critics in the actor loss for every variant,
  its N=2 "SAC" included, so replicating those runs means ``policy_loss="mean"``.
* Regularization study: REDQ or high-UTD SAC with ``l1``, ``l2`` or ``spectral_norm_layer``.

Every critic update draws a new random subset of M members for the target minimum:
``y = r + discount * (min_{i in M} Q_targ_i(s', a') - alpha log pi(a'|s'))``, ``a' ~ pi(.|s')``.
``Batch.discount`` is the already-masked bootstrap factor ``gamma^n (1 - terminated)``.
The target critics run in training mode, so DroQ's dropout also applies inside the target, as in
Hiraoka et al.'s REDQ-codebase implementation; ``q_estimate`` turns dropout off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.ensemble import EnsembleMLP, weight_penalty
from agents.types import Batch, Sampler


@dataclass(frozen=True)
class SACConfig:
    """SAC/REDQ hyper-parameters. Defaults are SAC's; REDQ's official code defaults in brackets."""

    num_critics: int = 2
    """N, critics in the ensemble [10]."""
    num_min: float = 2
    """M, members drawn at random (without replacement) for the target minimum, anew each update [2].
    A fractional M (the paper's ablation values 1.5 and 2.5) takes floor(M) + 1 members with
    probability M - floor(M) and floor(M) otherwise, drawn per update (the official code's
    ``get_probabilistic_num_min``)."""
    utd: int = 1
    """G, critic updates per agent step (update-to-data ratio) [20]."""
    batch_size: int = 256
    """Transitions per gradient update."""
    lr: float = 3e-4
    """Adam learning rate for actor, critics and temperature; 0 disables learning."""
    hidden: int = 256
    """Width of every hidden layer, actor and critic."""
    depth: int = 2
    """Hidden layers in actor and critic."""
    discount: float = 0.99
    """gamma; the replay folds it into ``Batch.discount``, kept here for the record."""
    polyak: float = 0.995
    """target <- polyak * target + (1 - polyak) * online after each critic update (tau = 0.005)."""
    init_temperature: float = 1.0
    """Initial alpha (REDQ starts at log_alpha = 0, i.e. alpha = 1)."""
    target_entropy: float | None = None
    """Temperature target; None means -action_dim. Protocols pass REDQ's per-task "mbpo" values."""
    policy_loss: str = "min"
    """How the critics enter the actor loss: "min" over all N (SAC) or "mean" over all N (REDQ)."""
    policy_delay: int | None = None
    """Actor/temperature updated after every policy_delay-th critic update and after the last one
    of each agent step; None means only after the last (REDQ's policy_update_delay = G)."""
    dropout: float = 0.0
    """Dropout rate in every critic hidden layer, independent masks per member (DroQ)."""
    layer_norm: bool = False
    """LayerNorm (per-member gain and bias) after dropout in each critic hidden layer (DroQ)."""
    spectral_norm_layer: int | None = None
    """Index of the critic Linear layer to spectrally normalize (-2: second-to-last); None: off."""
    l1: float = 0.0
    """Coefficient of sum |w| over critic weight matrices added to the critic loss."""
    l2: float = 0.0
    """Coefficient of sum w^2 over critic weight matrices added to the critic loss."""
    log_std_bounds: tuple[float, float] = (-20.0, 2.0)
    """Clamp of the actor's log standard deviation (SAC's and REDQ's values)."""
    random_steps: int = 0
    """Agent steps with uniform random actions before the policy acts (REDQ: 5000); 0 if the
    runner takes its own seed steps."""
    device: str = "cpu"
    """Torch device of networks and batches."""
    autocast_bf16: bool = False
    """Run the actor's and critics' matmuls under bf16 autocast (CPU AMX, GPU tensor cores); the
    networks' outputs, targets, losses and optimizer state stay fp32. Off: the papers' fp32."""

    def validate(self) -> "SACConfig":
        if self.num_min < 1:
            raise ValueError(f"num_min (M) must be >= 1, got {self.num_min}")
        if self.num_critics < math.ceil(self.num_min):
            raise ValueError(f"num_critics (N={self.num_critics}) must be >= num_min (M={self.num_min})")
        if self.utd < 1:
            raise ValueError(f"utd (G) must be >= 1, got {self.utd}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout}")
        if self.policy_loss not in ("min", "mean"):
            raise ValueError(f"policy_loss must be 'min' or 'mean', got {self.policy_loss!r}")
        if self.policy_delay is not None and self.policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1 or None, got {self.policy_delay}")
        if self.lr < 0.0:
            raise ValueError(f"lr must be >= 0, got {self.lr}")
        return self


# ---------------------------------------------------------------------------------------------
# The losses, in the papers' notation. Shapes: q [E, B, 1], reward/discount/log_pi [B, 1].


def target_q(reward, discount, next_q, next_log_pi, alpha):
    """y = r + discount * (min over the drawn subset of Q_targ(s', a') - alpha log pi(a'|s'))."""
    return reward + discount * (next_q.min(0).values - alpha * next_log_pi)


def critic_loss(q, y):
    """Sum over members of each member's mean squared Bellman error (REDQ's N * MSE)."""
    return (q - y).square().mean(dim=(1, 2)).sum()


def critic_penalty(critic, l1: float, l2: float):
    """l1 * sum |w| + l2 * sum w^2 over the critic's weight matrices (biases excluded)."""
    penalty = 0.0
    if l1:
        penalty = penalty + l1 * weight_penalty(critic, "l1")
    if l2:
        penalty = penalty + l2 * weight_penalty(critic, "l2")
    return penalty


def actor_loss(q_pi, log_pi, alpha, reduce: str):
    """E[alpha log pi(a|s) - Q(s, a)], Q the min (SAC) or mean (REDQ) over the ensemble."""
    q = q_pi.min(0).values if reduce == "min" else q_pi.mean(0)
    return (alpha * log_pi - q).mean()


def temperature_loss(log_alpha, log_pi, target_entropy):
    """J(alpha) = E[-log_alpha (log pi(a|s) + target_entropy)], log pi held fixed (REDQ's form)."""
    return -(log_alpha * (log_pi.detach() + target_entropy)).mean()


# ---------------------------------------------------------------------------------------------


@torch.no_grad()
def reset_linear(layer: nn.Linear, generator: torch.Generator) -> None:
    """``nn.Linear``'s default initialization, drawn from ``generator`` instead of the global RNG."""
    bound = 1.0 / math.sqrt(layer.in_features)
    nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
    nn.init.uniform_(layer.bias, -bound, bound, generator=generator)


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy: an MLP giving the mean and the clamped log std."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int, depth: int, log_std_bounds) -> None:
        super().__init__()
        layers, d = [], obs_dim
        for _ in range(depth):
            layers += [nn.Linear(d, hidden), nn.ReLU()]
            d = hidden
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(d, 2 * action_dim)
        self.log_std_min, self.log_std_max = log_std_bounds

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.head(self.trunk(obs)).float().chunk(2, dim=-1)  # fp32 under autocast too
        return mean, log_std.clamp(self.log_std_min, self.log_std_max)

    def sample(self, obs: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterized action tanh(mu + sigma eps) and its log-probability [B, 1]."""
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        u = mean + log_std.exp() * eps
        # log N(u; mu, sigma) - log(1 - tanh(u)^2), the latter as 2 (log 2 - u - softplus(-2u))
        log_normal = -0.5 * eps.square() - log_std - 0.5 * math.log(2 * math.pi)
        log_jacobian = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
        return torch.tanh(u), (log_normal - log_jacobian).sum(-1, keepdim=True)


class SACAgent:
    """SAC with an ensemble critic (``agents.types.Agent``). Actions live in [-1, 1]^A."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig, seed: int) -> None:
        self.cfg = cfg.validate()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.device = torch.device(cfg.device)
        self.target_entropy = float(-action_dim if cfg.target_entropy is None else cfg.target_entropy)
        # Named random streams: "init" builds the networks, "update" drives subsets, policy noise
        # and dropout masks in update(), "act" drives exploration in act().
        init_gen = torch.Generator().manual_seed(seed)
        self.update_gen = torch.Generator(device=self.device).manual_seed(seed + 1)
        self.act_gen = torch.Generator(device=self.device).manual_seed(seed + 2)

        self.actor = Actor(obs_dim, action_dim, cfg.hidden, cfg.depth, cfg.log_std_bounds)
        for layer in self.actor.modules():
            if isinstance(layer, nn.Linear):
                reset_linear(layer, init_gen)
        self.actor.to(self.device)
        critic_args = (cfg.num_critics, obs_dim + action_dim, cfg.hidden, cfg.depth, 1, cfg.dropout,
                       cfg.layer_norm, cfg.spectral_norm_layer)
        self.critic = EnsembleMLP(*critic_args, generator=init_gen).to(self.device)
        self.critic_target = EnsembleMLP(*critic_args, generator=init_gen).to(self.device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.critic.generator = self.critic_target.generator = self.update_gen
        self.log_alpha = torch.tensor(math.log(cfg.init_temperature), device=self.device, requires_grad=True)

        # Fused Adam (one kernel over all tensors) is ~3x faster than foreach on CPU here.
        adam = dict(lr=cfg.lr, fused=True) if self.device.type in ("cpu", "cuda") else dict(lr=cfg.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), **adam)
        # One Adam over the stacked members equals N separate Adams: Adam is elementwise.
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), **adam)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], **adam)
        self._online = list(self.critic.parameters())
        self._target = list(self.critic_target.parameters())
        self.updates = 0
        self.actor_updates = 0

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    # -- acting --------------------------------------------------------------------------------

    @torch.no_grad()
    def act(self, obs: np.ndarray, agent_steps: int, eval_mode: bool) -> np.ndarray:
        """The tanh of the mean in eval mode, a sample otherwise (uniform before random_steps)."""
        if not eval_mode and agent_steps < self.cfg.random_steps:
            u = torch.rand(self.action_dim, generator=self.act_gen, device=self.device)
            return (2.0 * u - 1.0).cpu().numpy().astype(np.float32)
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        if eval_mode:
            action = torch.tanh(self.actor(obs_t)[0])
        else:
            action = self.actor.sample(obs_t, self.act_gen)[0]
        return action[0].cpu().numpy().astype(np.float32)

    @torch.no_grad()
    def q_estimate(self, obs, action) -> np.ndarray:
        """Mean over the ensemble of Q(s, a), [B], with dropout off (for REDQ's Q-bias plot)."""
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device).reshape(-1, self.obs_dim)
        act_t = torch.as_tensor(action, dtype=torch.float32, device=self.device).reshape(-1, self.action_dim)
        self.critic.eval()
        q = self.critic(torch.cat([obs_t, act_t], -1)).mean(0).squeeze(-1)
        self.critic.train()
        return q.cpu().numpy()

    # -- learning ------------------------------------------------------------------------------

    def update(self, sampler: Sampler, agent_steps: int) -> dict[str, float]:
        """G critic updates, each with a fresh target subset and a Polyak step, then the actor."""
        cfg, metrics = self.cfg, {}
        for g in range(cfg.utd):
            batch = sampler.sample(cfg.batch_size)
            metrics.update(self.update_critic(batch))
            torch._foreach_lerp_(self._target, self._online, 1.0 - cfg.polyak)
            last = g == cfg.utd - 1
            if last or (cfg.policy_delay is not None and (g + 1) % cfg.policy_delay == 0):
                metrics.update(self.update_actor_and_alpha(batch))
        # one host sync per call: the losses stay tensors until here
        return {**{k: float(v) for k, v in metrics.items()}, "updates": float(self.updates)}

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.autocast_bf16)

    def subset_size(self) -> int:
        """M for this update: M itself when whole, else floor(M) or floor(M) + 1 at random."""
        low = math.floor(self.cfg.num_min)
        frac = self.cfg.num_min - low
        if frac <= 1e-3:  # the official code's tolerance for "whole"; draws nothing, as it does
            return int(low)
        u = torch.rand((), generator=self.update_gen, device=self.device)
        return int(low) + int(u.item() < frac)

    def update_critic(self, batch: Batch) -> dict[str, torch.Tensor]:
        obs, next_obs = batch.obs.float(), batch.next_obs.float()
        with torch.no_grad():
            m = self.subset_size()
            subset = torch.randperm(self.cfg.num_critics, generator=self.update_gen, device=self.device)[:m]
            with self._autocast():
                next_action, next_log_pi = self.actor.sample(next_obs, self.update_gen)
                next_q = self.critic_target(torch.cat([next_obs, next_action], -1), subset)
            y = target_q(batch.reward, batch.discount, next_q, next_log_pi, self.alpha)
        with self._autocast():
            q = self.critic(torch.cat([obs, batch.action], -1))
        bellman = critic_loss(q, y)
        penalty = critic_penalty(self.critic, self.cfg.l1, self.cfg.l2)
        self.critic_opt.zero_grad(set_to_none=True)
        (bellman + penalty).backward()
        self.critic_opt.step()
        self.updates += 1
        return {
            "critic_loss": bellman.detach() / self.cfg.num_critics,
            "critic_penalty": penalty.detach() if torch.is_tensor(penalty) else torch.zeros(()),
            "q_mean": q.detach().mean(),
        }

    def update_actor_and_alpha(self, batch: Batch) -> dict[str, torch.Tensor]:
        obs = batch.obs.float()
        with self._autocast():
            action, log_pi = self.actor.sample(obs, self.update_gen)
            q_pi = self.critic(torch.cat([obs, action], -1))
        loss = actor_loss(q_pi, log_pi, self.alpha, self.cfg.policy_loss)
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward(inputs=list(self.actor.parameters()))
        self.actor_opt.step()

        alpha_loss = temperature_loss(self.log_alpha, log_pi, self.target_entropy)
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        self.actor_updates += 1
        return {"actor_loss": loss.detach(), "alpha": self.alpha, "entropy": -log_pi.detach().mean()}

    # -- checkpoints ---------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Everything a resume needs; tensors are shared with the live agent, so save at once."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "update_gen": self.update_gen.get_state(),
            "act_gen": self.act_gen.get_state(),
            "updates": self.updates,
            "actor_updates": self.actor_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.update_gen.set_state(state["update_gen"])
        self.act_gen.set_state(state["act_gen"])
        self.updates = int(state["updates"])
        self.actor_updates = int(state["actor_updates"])
