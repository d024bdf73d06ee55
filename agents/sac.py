"""Soft actor-critic with an N-member critic ensemble: SAC, REDQ, DroQ and the regularized SACs.

One learning rule, several papers as config deltas (Haarnoja et al. 2018; Chen et al. 2021):

* SAC: ``num_critics=2, num_min=2, utd=1, policy_loss="min"``.
* REDQ: ``num_critics=10, num_min=2, utd=20, policy_loss="mean"``; the policy is updated once
  per agent step, at the last of the G critic updates (``policy_delay=None``).
* DroQ: SAC at ``utd=20`` with ``dropout=p, layer_norm=True``. The REDQ codebase (which DroQ
  and the regularization study fork) averages the critics in the actor loss for every variant,
  its N=2 "SAC" included, so replicating those runs means ``policy_loss="mean"``.
* Regularization study: REDQ or high-UTD SAC with ``l1``, ``l2`` or ``spectral_norm_layer``.

Every critic update draws a new random subset of M members for the target minimum:
``y = r + discount * (min_{i in M} Q_targ_i(s', a') - alpha log pi(a'|s'))``, ``a' ~ pi(.|s')``.
``Batch.discount`` is the already-masked bootstrap factor ``gamma^n (1 - terminated)``.
The target critics run in training mode, so DroQ's dropout also applies inside the target, as in
Hiraoka et al.'s REDQ-codebase implementation.

The defaults are the official code's (watchernyu/REDQ ``redq/algos/{core,redq_sac}.py`` and DroQ's
``OriginalREDQCodebase``, the same functions), each with the behaviour this module had before it
followed them kept as a named option:

* the critics see actions in the task's units, ``act_limit * tanh(u)`` (``critic_actions``);
* the actor and temperature losses of an agent step use the critics as they were before the
  gradient step of the critic update they share a batch with (``actor_update_order``);
* the tanh correction is ``log(1 - tanh(u)^2 + 1e-6)`` (``tanh_log_prob``);
* Xavier-uniform weights and zero biases (``init``);
* alpha is 0.2 until the temperature's first Adam step (``alpha_before_first_step``);
* the Q-bias diagnostic evaluates the critics with dropout on (``q_bias_dropout``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from agents import kernels
from agents.ensemble import EnsembleMLP, weight_penalty
from agents.networks import TRAINING_COPIES, mlp_parameters
from agents.networks import autocast, reset_linear, soft_update_, squashed_gaussian, xavier_linear
from agents.networks import TANH_EPSILON, tanh_log_det  # noqa: F401  (this module's names for them)
from agents.types import Batch, Sampler
from agents.types import ranged


@dataclass(frozen=True)
class SACConfig:
    """SAC/REDQ hyper-parameters. Defaults are SAC's; REDQ's official code defaults in brackets."""

    num_critics: int = ranged(2, 1, 1000)
    """N, critics in the ensemble [10]."""
    num_min: float = ranged(2, 1, 1000)
    """M, members drawn at random (without replacement) for the target minimum, anew each update [2].
    A fractional M (the paper's ablation values 1.5 and 2.5) takes floor(M) + 1 members with
    probability M - floor(M) and floor(M) otherwise, drawn per update (the official code's
    ``get_probabilistic_num_min``)."""
    utd: int = ranged(1, 1, 10_000)
    """G, critic updates per agent step (update-to-data ratio) [20]."""
    batch_size: int = ranged(256, 1, 2**20)
    """Transitions per gradient update."""
    lr: float = ranged(3e-4, 0, 10)
    """Adam learning rate for actor, critics and temperature; 0 disables learning."""
    hidden: int = ranged(256, 1, 65536)
    """Width of every hidden layer, actor and critic."""
    depth: int = ranged(2, 1, 64)
    """Hidden layers in actor and critic."""
    discount: float = ranged(0.99, 0, 1)
    """gamma; the replay folds it into ``Batch.discount``, kept here for the record."""
    polyak: float = ranged(0.995, 0, 1)
    """target <- polyak * target + (1 - polyak) * online after each critic update (tau = 0.005)."""
    init_temperature: float = ranged(1.0, 1e-12, 1e6)
    """exp of log_alpha's starting value (REDQ starts at log_alpha = 0, i.e. 1)."""
    alpha_before_first_step: float | None = ranged(0.2, 1e-12, 1e6)
    """The alpha that critic targets and the actor loss use until the temperature's first Adam
    step; after it, exp(log_alpha). The official REDQ constructor sets ``self.alpha`` from
    log_alpha and then overwrites it with its ``alpha=0.2`` argument, so its first G critic updates
    and first actor update run at 0.2 [0.2]. None: exp(log_alpha) from the start."""
    target_entropy: float | None = ranged(None, -1e6, 1e6)
    """Temperature target; None means -action_dim. Protocols pass REDQ's per-task "mbpo" values."""
    policy_loss: str = "min"
    """How the critics enter the actor loss: "min" over all N (SAC) or "mean" over all N (REDQ)."""
    policy_delay: int | None = ranged(None, 1, 10_000)
    """Actor/temperature updated at every policy_delay-th critic update and at the last one of
    each agent step; None means only at the last (REDQ's policy_update_delay = G)."""
    actor_update_order: str = "before_critic_step"
    """"before_critic_step" [official]: the actor and temperature losses are computed, and the
    actor's gradient taken, through the critics as they are *before* the gradient step of the
    critic update they share a batch with (REDQ's ``train`` loop builds the policy loss before
    ``q_optimizer.step()``; DroQ's fork also backpropagates it there). "after_critic_step": after
    that step and its Polyak update (this module's earlier order)."""
    critic_actions: str = "env"
    """"env" [official]: the critics see actions in the task's units, low + (a + 1)(high - low)/2
    for the policy's a in [-1, 1]^A, i.e. ``act_limit * tanh(u)`` on the symmetric MuJoCo tasks
    (REDQ's ``TanhGaussianPolicy`` returns ``action * action_limit``, and that is what the buffer
    stores and the critics eat). The bounds come from the env (``SACAgent(action_bounds=...)``);
    without them this is "unit". "unit": the [-1, 1] action (this module's earlier input). The two differ
    only off the +-1 tasks (InvertedPendulum +-3, Pendulum +-2, Humanoid +-0.4)."""
    tanh_log_prob: str = "epsilon"
    """The tanh change of variables in log pi: "epsilon" [official] subtracts
    log(1 - tanh(u)^2 + 1e-6) (``ACTION_BOUND_EPSILON``); "exact" subtracts
    2 (log 2 - u - softplus(-2u)), the exact log(1 - tanh(u)^2). They agree to 1e-6 relative for
    small |u| and part by about 1.2 nats per dimension at |u| = 8 (epsilon's floor is log 1e-6)."""
    init: str = "xavier"
    """Weights of actor and critics: "xavier" [official ``weights_init_``]: Xavier-uniform (gain
    1) weights and zero biases; the actor's one mean/log-std head is drawn as the official two
    layers (fan_out = A each). "torch": ``nn.Linear``'s default (Kaiming-uniform, a = sqrt(5)),
    this module's earlier init. LayerNorm gains start at 1 and biases at 0 either way."""
    q_bias_dropout: bool = True
    """Dropout on when ``q_estimate`` evaluates the critics for the normalized Q bias, as DroQ's
    ``get_ave_q_prediction_for_bias_evaluation`` leaves its critics in training mode [official];
    the masks come from a stream of their own, so the diagnostic never shifts training. False:
    dropout off (this module's earlier choice). No effect without dropout."""
    dropout: float = ranged(0.0, 0, 0.999)
    """Dropout rate in every critic hidden layer, independent masks per member (DroQ)."""
    layer_norm: bool = False
    """LayerNorm (per-member gain and bias) after dropout in each critic hidden layer (DroQ)."""
    spectral_norm_layer: int | None = ranged(None, -64, 64)
    """Index of the critic Linear layer to spectrally normalize (-2: second-to-last); None: off."""
    l1: float = ranged(0.0, 0, 1e6)
    """Coefficient of sum |w| over critic weight matrices added to the critic loss."""
    l2: float = ranged(0.0, 0, 1e6)
    """Coefficient of sum w^2 over critic weight matrices added to the critic loss."""
    log_std_bounds: tuple[float, float] = ranged((-20.0, 2.0), -100, 100)
    """Clamp of the actor's log standard deviation (SAC's and REDQ's values)."""
    random_steps: int = ranged(0, 0, 10**10)
    """Agent steps with uniform random actions before the policy acts (REDQ: 5000); 0 if the
    runner takes its own seed steps."""
    device: str = "cpu"
    """Torch device of networks and batches."""
    autocast_bf16: bool = False
    """Run the actor's and critics' matmuls under bf16 autocast (CPU AMX, GPU tensor cores); the
    networks' outputs, targets, losses and optimizer state stay fp32. Off: the papers' fp32."""

    @property
    def update_rate(self) -> tuple[int, int]:
        """(gradient steps per ``update`` call, agent steps between calls): G every step."""
        return self.utd, 1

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
        choices = {"actor_update_order": ("before_critic_step", "after_critic_step"),
                   "critic_actions": ("env", "unit"), "tanh_log_prob": ("epsilon", "exact"),
                   "init": ("xavier", "torch")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {getattr(self, name)!r}")
        if self.alpha_before_first_step is not None and not self.alpha_before_first_step > 0.0:
            raise ValueError(f"alpha_before_first_step must be > 0 or None, got {self.alpha_before_first_step}")
        return self


def network_bytes(cfg: SACConfig, obs_dim: int, action_dim: int) -> int:
    """Memory the actor and the N critics take while training, without building them: each
    parameter TRAINING_COPIES times (the critics' targets once more), and one batch's
    activations through every member, forward and backward (the memory check's network half)."""
    actor = mlp_parameters(obs_dim, cfg.hidden, 2 * action_dim, cfg.depth)
    critic = mlp_parameters(obs_dim + action_dim, cfg.hidden, 1, cfg.depth)
    params = TRAINING_COPIES * actor + (TRAINING_COPIES + 1) * cfg.num_critics * critic
    activations = 2 * cfg.batch_size * cfg.hidden * cfg.depth * (cfg.num_critics + 1)
    return 4 * (params + activations)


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


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy: an MLP giving the mean and the clamped log std."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: int, depth: int, log_std_bounds,
                 exact_log_prob: bool = False) -> None:
        super().__init__()
        layers, d = [], obs_dim
        for _ in range(depth):
            layers += [nn.Linear(d, hidden), nn.ReLU()]
            d = hidden
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(d, 2 * action_dim)
        self.log_std_min, self.log_std_max = log_std_bounds
        self.exact_log_prob = exact_log_prob

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.head(self.trunk(obs)).float().chunk(2, dim=-1)  # fp32 under autocast too
        return mean, log_std.clamp(self.log_std_min, self.log_std_max)

    def sample(self, obs: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterized action tanh(mu + sigma eps) in [-1, 1] and its log-probability [B, 1]:
        log N(u; mu, sigma) - log(1 - tanh(u)^2), summed over action dimensions."""
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        action, log_normal, log_det = squashed_gaussian(mean, log_std, eps, self.exact_log_prob)
        return action, (log_normal - log_det).sum(-1, keepdim=True)


class SACAgent:
    """SAC with an ensemble critic (``agents.types.Agent``). The policy acts in [-1, 1]^A; the
    env rescales. ``action_bounds`` = the env's (low, high), for critics that see actions in the
    task's units (``SACConfig.critic_actions = "env"``); None means the task's bounds are +-1."""

    estimates_q = True  # q_estimate below: REDQ's normalized Q bias

    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig, seed: int,
                 action_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.cfg = cfg.validate()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.device = torch.device(cfg.device)
        self.target_entropy = float(-action_dim if cfg.target_entropy is None else cfg.target_entropy)
        self._action_affine = self._critic_action_map(action_bounds)
        # Named random streams: "init" builds the networks, "update" drives subsets, policy noise
        # and dropout masks in update(), "act" drives exploration in act(), "diagnostic" the
        # dropout masks of q_estimate.
        init_gen = torch.Generator().manual_seed(seed)
        self.update_gen = torch.Generator(device=self.device).manual_seed(seed + 1)
        self.act_gen = torch.Generator(device=self.device).manual_seed(seed + 2)
        self.diagnostic_gen = torch.Generator(device=self.device).manual_seed(seed + 3)

        self.actor = Actor(obs_dim, action_dim, cfg.hidden, cfg.depth, cfg.log_std_bounds,
                           exact_log_prob=cfg.tanh_log_prob == "exact")
        for layer in self.actor.modules():
            if isinstance(layer, nn.Linear):
                if cfg.init == "xavier":
                    xavier_linear(layer, init_gen, chunks=2 if layer is self.actor.head else 1)
                else:
                    reset_linear(layer, init_gen)
        self.actor.to(self.device)
        critic_args = (cfg.num_critics, obs_dim + action_dim, cfg.hidden, cfg.depth, 1, cfg.dropout,
                       cfg.layer_norm, cfg.spectral_norm_layer)
        self.critic = EnsembleMLP(*critic_args, generator=init_gen, init=cfg.init).to(self.device)
        self.critic_target = EnsembleMLP(*critic_args, generator=init_gen, init=cfg.init).to(self.device)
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
        self.kernels = {"critic_head": "bmm"}

    def _critic_action_map(self, bounds) -> tuple[torch.Tensor | None, torch.Tensor | None] | None:
        """(offset, scale) with critic action = offset + scale * a, None for the identity. On a
        symmetric task offset is None and the map is ``act_limit * a``, the official product."""
        if self.cfg.critic_actions == "unit" or bounds is None:
            return None
        low, high = (np.asarray(b, dtype=np.float64).reshape(-1) for b in bounds)
        if low.shape != (self.action_dim,) or high.shape != (self.action_dim,) or not np.all(high > low):
            raise ValueError(f"action_bounds must be two arrays of {self.action_dim} values with high > low")
        half, mid = (high - low) / 2.0, (high + low) / 2.0
        if np.all(half == 1.0) and np.all(mid == 0.0):
            return None
        offset = None if np.all(mid == 0.0) else torch.as_tensor(mid, dtype=torch.float32, device=self.device)
        return offset, torch.as_tensor(half, dtype=torch.float32, device=self.device)

    def critic_action(self, action: torch.Tensor) -> torch.Tensor:
        """The action as the critics see it (``cfg.critic_actions``), from the policy's [-1, 1]."""
        if self._action_affine is None:
            return action
        offset, scale = self._action_affine
        return action * scale if offset is None else offset + action * scale

    @property
    def alpha(self) -> torch.Tensor:
        """The temperature the losses use now: ``alpha_before_first_step`` until the first
        temperature step, exp(log_alpha) after it."""
        if self.actor_updates == 0 and self.cfg.alpha_before_first_step is not None:
            return torch.tensor(self.cfg.alpha_before_first_step, dtype=self.log_alpha.dtype, device=self.device)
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
        """Mean over the ensemble of Q(s, a), [B], for REDQ's Q-bias plot; ``action`` is the
        policy's [-1, 1] action. Dropout stays on (``cfg.q_bias_dropout``), with the diagnostic
        stream's masks, or is turned off."""
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device).reshape(-1, self.obs_dim)
        act_t = torch.as_tensor(action, dtype=torch.float32, device=self.device).reshape(-1, self.action_dim)
        x = torch.cat([obs_t, self.critic_action(act_t)], -1)
        if self.cfg.q_bias_dropout:
            self.critic.generator = self.diagnostic_gen
            try:
                q = self.critic(x)
            finally:
                self.critic.generator = self.update_gen
        else:
            self.critic.eval()
            q = self.critic(x)
            self.critic.train()
        return q.mean(0).squeeze(-1).cpu().numpy()

    # -- learning ------------------------------------------------------------------------------

    def update(self, sampler: Sampler, agent_steps: int, utd: int | None = None) -> dict[str, float]:
        """G critic updates (``utd``, where a trainer's UTD schedule gives it, else ``cfg.utd``),
        each with a fresh target subset and a Polyak step; the actor and temperature at the last
        of them (and every ``policy_delay``-th), on that update's batch, before or after its
        critic step (``cfg.actor_update_order``)."""
        cfg, metrics = self.cfg, {}
        n = cfg.utd if utd is None else utd
        before = cfg.actor_update_order == "before_critic_step"
        for g in range(n):
            batch = sampler.sample(cfg.batch_size)
            with_actor = g == n - 1 or (cfg.policy_delay is not None and (g + 1) % cfg.policy_delay == 0)
            metrics.update(self.critic_gradient(batch))
            if with_actor and before:
                metrics.update(self.update_actor_and_alpha(batch))
            self.critic_step()
            if with_actor and not before:
                metrics.update(self.update_actor_and_alpha(batch))
        # one host sync per call: the losses stay tensors until here
        return {**{k: float(v) for k, v in metrics.items()}, "updates": float(self.updates)}

    def _autocast(self):
        return autocast(self.device, self.cfg.autocast_bf16)

    def subset_size(self) -> int:
        """M for this update: M itself when whole, else floor(M) or floor(M) + 1 at random."""
        low = math.floor(self.cfg.num_min)
        frac = self.cfg.num_min - low
        if frac <= 1e-3:  # the official code's tolerance for "whole"; draws nothing, as it does
            return int(low)
        u = torch.rand((), generator=self.update_gen, device=self.device)
        return int(low) + int(u.item() < frac)

    def update_critic(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One whole critic update: the gradient, the Adam step and the Polyak step."""
        metrics = self.critic_gradient(batch)
        self.critic_step()
        return metrics

    def critic_gradient(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The critic loss on ``batch`` (target from a freshly drawn subset) and its gradient in
        the critics' ``.grad``; no parameter moves."""
        obs, next_obs = batch.obs.float(), batch.next_obs.float()
        with torch.no_grad():
            m = self.subset_size()
            subset = torch.randperm(self.cfg.num_critics, generator=self.update_gen, device=self.device)[:m]
            with self._autocast():
                next_action, next_log_pi = self.actor.sample(next_obs, self.update_gen)
                next_q = self.critic_target(torch.cat([next_obs, self.critic_action(next_action)], -1), subset)
            y = target_q(batch.reward, batch.discount, next_q, next_log_pi, self.alpha)
        with self._autocast():
            q = self.critic(torch.cat([obs, self.critic_action(batch.action)], -1))
        bellman = critic_loss(q, y)
        penalty = critic_penalty(self.critic, self.cfg.l1, self.cfg.l2)
        self.critic_opt.zero_grad(set_to_none=True)
        (bellman + penalty).backward()
        return {
            "critic_loss": bellman.detach() / self.cfg.num_critics,
            "critic_penalty": penalty.detach() if torch.is_tensor(penalty) else torch.zeros(()),
            "q_mean": q.detach().mean(),
        }

    def critic_step(self) -> None:
        """Adam on the critics' gradient, then target <- polyak target + (1 - polyak) online."""
        self.critic_opt.step()
        soft_update_(self._target, self._online, 1.0 - self.cfg.polyak)
        self.updates += 1

    def update_actor_and_alpha(self, batch: Batch) -> dict[str, torch.Tensor]:
        """The actor loss through the critics as they are now, its step, then the temperature's."""
        obs, alpha = batch.obs.float(), self.alpha
        with self._autocast():
            action, log_pi = self.actor.sample(obs, self.update_gen)
            q_pi = self.critic(torch.cat([obs, self.critic_action(action)], -1))
        loss = actor_loss(q_pi, log_pi, alpha, self.cfg.policy_loss)
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward(inputs=list(self.actor.parameters()))
        self.actor_opt.step()

        alpha_loss = temperature_loss(self.log_alpha, log_pi, self.target_entropy)
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        self.actor_updates += 1
        return {"actor_loss": loss.detach(), "alpha": self.alpha, "entropy": -log_pi.detach().mean()}

    # -- kernels -------------------------------------------------------------------------------

    def kernel_choices(self) -> list[kernels.Choice]:
        """Steps with bitwise-equal implementations, timed by ``harness.kernels`` (agents.kernels):
        the gradient of the critics' one-output layer, where a hidden layer feeds it in fp32."""
        cfg = self.cfg
        if cfg.depth == 0 or cfg.autocast_bf16:
            return []
        return [kernels.head_choice(cfg.num_critics, cfg.batch_size, cfg.hidden, self.device)]

    def use_kernels(self, picks: dict[str, str]) -> None:
        self.kernels = {**self.kernels, **picks}
        self.critic.head_backward = self.critic_target.head_backward = self.kernels["critic_head"]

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
            "diagnostic_gen": self.diagnostic_gen.get_state(),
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
        self.diagnostic_gen.set_state(state["diagnostic_gen"])
        self.updates = int(state["updates"])
        self.actor_updates = int(state["actor_updates"])
