"""Ray planners for the lidar task: random, prioritized (lazy) greedy, DQN and the actor-critics.

Every planner maps (sparse observation X, reconstruction CNN(X)) to a (W, H) boolean ray map with
at most K rays for the next pose. Randomness always comes from a ``np.random.Generator`` passed
to ``act`` (the trainer's stream in training, a fresh one in evaluation), so evaluation never
moves the training streams. Planners never see the environment: the greedy planner receives a
``tracer`` callable (the env's cutout ray tracer) at construction.
"""

from __future__ import annotations

import copy
import heapq
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.lidar_mapper import SameConv3d, glorot_init
from agents.networks import soft_update_
from agents.prioritized import PrioritizedReplay
from agents.types import ranged

Tracer = Callable[[np.ndarray, np.ndarray | None], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class PlannerConfig:
    """Hyper-parameters of the learned planners (docs/references/lidar.md#planners); None = the
    planner's own default."""

    density: tuple[int, int] = ranged((40, 30), 1, 10000)  # ray grid (W, H)
    max_rays: int = ranged(15, 1, 10**6)  # K
    gamma: float | None = ranged(None, 0, 1)  # DQN 0.99, DDPG 0.975, beta 0.9, beta_ext 0.975, wolpertinger 0.95
    tau: float | None = ranged(None, 0, 1)  # DQN/DDPG 0.01, beta/beta_ext 0.0025, wolpertinger 0.1
    lr_critic: float = ranged(1e-3, 0, 10)  # Q-network / critic (Adam)
    lr_actor: float = ranged(1e-4, 0, 10)  # actor (Adam)
    memory: int = ranged(4096, 1, 10**7)  # replay capacity (thesis 4096; Wolpertinger 1000)
    batch: int = ranged(8, 1, 4096)  # thesis 8 (Wolpertinger 7)
    learning_starts: int = ranged(8, 0, 10**7)  # transitions in replay before the first update
    width: float = ranged(1.0, 0.01, 64)  # channel multiplier of the thesis' conv branches (1 = 4/8/16 channels)
    pool: int = ranged(1, 1, 64)  # max-pool the two inputs by this factor first (a CPU budget knob; 1 = thesis)
    eps_start: float = ranged(1.0, 0, 1)  # DQN epsilon-greedy: start, multiplied per update, floor
    eps_decay: float = ranged(0.999, 0, 1)
    eps_min: float = ranged(0.25, 0, 1)
    noise: str = "ou"  # DDPG: "ou" (lidar-gym's mean-reverting form) or "gaussian" (corner collapse)
    noise_decay_steps: int = ranged(200_000, 1, 10**10)  # exploration scale goes linearly from 1 to 0 over these steps
    ou_theta: float = ranged(0.7, 0, 100)
    ou_sigma: float = ranged(0.35, 0, 100)
    gauss_sigma: float = ranged(0.35, 0, 100)
    beta_sigma: float | None = ranged(None, 1e-06, 1000)  # Beta planners' parameter noise: simple 2.0, extended 3.0
    beta_min: float = ranged(0.5, 0, 1000)  # noisy Beta parameters are clipped to at least this
    candidates: int = ranged(5, 1, 1000)  # Wolpertinger: candidate ray sets the critic chooses from
    per_alpha: float = ranged(1.1, 0, 10)  # prioritized replay exponent (lidar-gym 1.1)
    per_beta: float = ranged(0.0, 0, 10)  # importance-sampling exponent (lidar-gym: none)


DEFAULTS = {
    "dqn": (0.99, 0.01, None), "ddpg": (0.975, 0.01, None), "beta": (0.9, 0.0025, 2.0),
    "beta_ext": (0.975, 0.0025, 3.0), "wolpertinger": (0.95, 0.1, None),
}


def cells_to_rays(cols: np.ndarray, rows: np.ndarray, density: tuple[int, int]) -> np.ndarray:
    rays = np.zeros(density, dtype=bool)
    rays[cols, rows] = True
    return rays


def unit_to_cells(u: np.ndarray, density: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth, elevation) in [-1, 1] -> cell index int(u*W/2 + W/2), clipped (DDPG.py)."""
    w, h = density
    c = np.clip((u[..., 0] * w / 2 + w / 2).astype(np.int64), 0, w - 1)
    r = np.clip((u[..., 1] * h / 2 + h / 2).astype(np.int64), 0, h - 1)
    return c, r


def corner_fraction(rays: np.ndarray) -> float:
    """Share of fired rays in the grid's four corner cells: the symptom of tanh saturation."""
    n = rays.sum()
    if n == 0:
        return 0.0
    return float((rays[0, 0] + rays[0, -1] + rays[-1, 0] + rays[-1, -1]) / n)


# --- baselines ---------------------------------------------------------------------------------
class RandomPlanner:
    """lidar-gym's LidarMultiBinary.sample: K cells with replacement."""

    trainable = False

    def __init__(self, density: tuple[int, int], max_rays: int):
        self.density, self.max_rays = density, max_rays

    def act(self, obs, recon, pose_rel, rng: np.random.Generator, eval_mode: bool) -> np.ndarray:
        w, h = self.density
        return cells_to_rays(rng.integers(0, w, self.max_rays), rng.integers(0, h, self.max_rays), self.density)

    def observe(self, **transition) -> None:
        pass

    def update(self, rng: np.random.Generator) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


def voxel_weights(obs: np.ndarray, recon: np.ndarray, kind: str = "entropy") -> np.ndarray:
    """How much measuring a voxel is worth: uncertainty of sigma(recon), damped by 1/(1+|X|) where
    it was already measured. The exact weight of Zimmermann et al. is unverified
    (docs/references/lidar.md#zimmermann)."""
    p = 1.0 / (1.0 + np.exp(-np.clip(recon, -30, 30)))
    if kind == "entropy":
        eps = 1e-12
        u = -(p * np.log(p + eps) + (1 - p) * np.log(1 - p + eps)) / np.log(2)
    elif kind == "margin":
        u = 1.0 - np.abs(2 * p - 1)
    else:
        raise ValueError(f"unknown greedy weight {kind!r}")
    return (u / (1.0 + np.abs(obs))).reshape(-1)


def _gain(fp: np.ndarray, ok: np.ndarray, weights: np.ndarray, covered: np.ndarray) -> float:
    v = fp[ok]
    return float(weights[v[~covered[v]]].sum())


def lazy_greedy(footprints: np.ndarray, valid: np.ndarray, weights: np.ndarray, k: int) -> list[int]:
    """Weighted max coverage by lazy (prioritized) greedy: gains only shrink as the covered set
    grows (submodularity), so a popped ray whose refreshed gain still beats the next stored bound
    is the true argmax. Ties go to the lower index, as in :func:`brute_force_greedy`."""
    covered = np.zeros(weights.shape[0], dtype=bool)
    init = (weights[footprints] * valid).sum(axis=1)
    heap = [(-float(g), i) for i, g in enumerate(init)]
    heapq.heapify(heap)
    chosen: list[int] = []
    fresh = np.zeros(len(init), dtype=np.int64)  # round in which each stored gain was computed
    while heap and len(chosen) < k:
        neg, i = heapq.heappop(heap)
        if fresh[i] == len(chosen):
            chosen.append(i)
            covered[footprints[i][valid[i]]] = True
            continue
        g = _gain(footprints[i], valid[i], weights, covered)
        fresh[i] = len(chosen)
        if not heap or (-g, i) <= heap[0]:
            chosen.append(i)
            covered[footprints[i][valid[i]]] = True
        else:
            heapq.heappush(heap, (-g, i))
    return chosen


def brute_force_greedy(footprints: np.ndarray, valid: np.ndarray, weights: np.ndarray, k: int) -> list[int]:
    """Plain greedy (recompute every gain each round); the reference the lazy version must equal."""
    covered = np.zeros(weights.shape[0], dtype=bool)
    chosen: list[int] = []
    for _ in range(min(k, len(footprints))):
        gains = [(_gain(footprints[i], valid[i], weights, covered) if i not in chosen else -np.inf)
                 for i in range(len(footprints))]
        i = int(np.argmax(gains))
        chosen.append(i)
        covered[footprints[i][valid[i]]] = True
    return chosen


class GreedyPlanner(RandomPlanner):
    """Zimmermann et al.'s prioritized greedy planner as weighted max coverage
    (docs/references/lidar.md#greedy-spec)."""

    def __init__(self, density: tuple[int, int], max_rays: int, tracer: Tracer, weight: str = "entropy"):
        super().__init__(density, max_rays)
        self.tracer, self.weight = tracer, weight

    def act(self, obs, recon, pose_rel, rng, eval_mode) -> np.ndarray:
        fp, ok = self.tracer(recon, pose_rel)
        chosen = lazy_greedy(fp, ok, voxel_weights(obs, recon, self.weight), self.max_rays)
        rays = np.zeros(self.density[0] * self.density[1], dtype=bool)
        rays[chosen] = True
        return rays.reshape(self.density)


# --- networks ----------------------------------------------------------------------------------
class Pool2(nn.Module):
    """MaxPool by 2 along every axis still at least 2 long (thin z grids after input pooling)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.max_pool3d(x, tuple(2 if n >= 2 else 1 for n in x.shape[2:]))


class Branch(nn.Sequential):
    def __init__(self, c: tuple[int, int, int]):
        super().__init__(SameConv3d(1, c[0], 4), nn.ReLU(), Pool2(), SameConv3d(c[0], c[1], 4), nn.ReLU(),
                         SameConv3d(c[1], c[2], 4))


class Encoder(nn.Module):
    """Two conv branches (sparse input, reconstruction) merged by element-wise product (the thesis
    found it much better than a sum), more conv + pooling, then Dense(100)."""

    def __init__(self, cutout: tuple[int, int, int], width: float, pool: int):
        super().__init__()
        c = tuple(max(1, round(n * width)) for n in (4, 8, 16))
        self.pool = pool
        self.sparse, self.recon = Branch(c), Branch(c)
        self.post = nn.Sequential(SameConv3d(c[2], c[2], 4), nn.ReLU(), Pool2(),
                                  SameConv3d(c[2], c[1], 2), nn.ReLU(), Pool2())
        with torch.no_grad():
            n = self._conv(torch.zeros(1, *cutout), torch.zeros(1, *cutout)).shape[1]
        self.fc = nn.Linear(n, 100)

    def _conv(self, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        x, m = x.unsqueeze(1), m.unsqueeze(1)
        if self.pool > 1:
            x, m = F.max_pool3d(x, self.pool), F.max_pool3d(m, self.pool)
        return self.post(self.sparse(x) * self.recon(m)).flatten(1)

    def forward(self, x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
        return F.relu(self.fc(self._conv(x, m)))


class QNet(nn.Module):
    def __init__(self, cutout, n_out: int, width: float, pool: int):
        super().__init__()
        self.enc, self.head = Encoder(cutout, width, pool), nn.Linear(100, n_out)

    def forward(self, x, m):
        return self.head(self.enc(x, m))


class Critic(nn.Module):
    """Q(s, a): the action embedded by Dense(100)-Dense(100)-Dense(30), merged multiplicatively."""

    def __init__(self, cutout, action_dim: int, width: float, pool: int):
        super().__init__()
        self.enc = Encoder(cutout, width, pool)
        self.s = nn.Linear(100, 30)
        self.a = nn.Sequential(nn.Linear(action_dim, 100), nn.ReLU(), nn.Linear(100, 100), nn.ReLU(), nn.Linear(100, 30))
        self.q = nn.Linear(30, 1)

    def forward(self, x, m, a):
        return self.q(self.s(self.enc(x, m)) * self.a(a)).squeeze(-1)


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    soft_update_(target.parameters(), online.parameters(), tau)


def _replay(cfg: PlannerConfig, cutout, action_shape, action_dtype) -> PrioritizedReplay:
    """States stored compactly: counts as int8 (clipped), reconstructions as float16."""
    fields = {"obs": (cutout, np.int8), "recon": (cutout, np.float16), "action": (action_shape, action_dtype),
              "reward": ((), np.float32), "next_obs": (cutout, np.int8), "next_recon": (cutout, np.float16),
              "done": ((), np.float32)}
    return PrioritizedReplay(cfg.memory, fields, alpha=cfg.per_alpha, beta=cfg.per_beta)


class _Learned:
    """Shared plumbing: replay insert, batches to tensors, Diverged-friendly diagnostics."""

    trainable = True

    def _tensors(self, batch: dict) -> dict[str, torch.Tensor]:
        return {k: torch.as_tensor(v.astype(np.float32), device=self.device) for k, v in batch.items()}

    def observe(self, obs, recon, action, reward, next_obs, next_recon, done) -> None:
        self.replay.add(obs=np.clip(obs, -127, 127), recon=recon, action=action, reward=reward,
                        next_obs=np.clip(next_obs, -127, 127), next_recon=next_recon, done=float(done))

    def _state(self, x: np.ndarray, m: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """One (sparse, reconstruction) state as a batch of one."""
        return tuple(torch.as_tensor(np.asarray(a, dtype=np.float32), device=self.device)[None] for a in (x, m))


class DQNPlanner(_Learned):
    """DQN on a (W*H) Q-map, rays = top-K cells. Target (thesis eq. dql) with both lidar-gym bugs
    fixed: y_i = r_i + gamma * mean(Q_target(s')[top-K of Q_online(s')]), i.e. each sample's own
    reward (the code used a global ``reward``) and a target network that is actually updated (its
    ``target_train`` never called ``set_weights``). Double Q through the online top-K selection."""

    def __init__(self, cfg: PlannerConfig, cutout, generator: torch.Generator, device: str = "cpu"):
        self.cfg, self.device = cfg, torch.device(device)
        self.gamma = cfg.gamma if cfg.gamma is not None else DEFAULTS["dqn"][0]
        self.tau = cfg.tau if cfg.tau is not None else DEFAULTS["dqn"][1]
        n = cfg.density[0] * cfg.density[1]
        self.q = QNet(cutout, n, cfg.width, cfg.pool)
        glorot_init(self.q, generator)
        self.q.to(self.device)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr_critic)
        self.replay = _replay(cfg, cutout, (n,), np.bool_)
        self.eps, self.updates = cfg.eps_start, 0

    @torch.no_grad()
    def act(self, obs, recon, pose_rel, rng, eval_mode) -> np.ndarray:
        w, h = self.cfg.density
        if not eval_mode and rng.random() < self.eps:
            k = self.cfg.max_rays
            return cells_to_rays(rng.integers(0, w, k), rng.integers(0, h, k), self.cfg.density)
        q = self.q(*self._state(obs, recon))[0]
        rays = torch.zeros(w * h, dtype=torch.bool)
        rays[q.topk(self.cfg.max_rays).indices.cpu()] = True
        return rays.numpy().reshape(self.cfg.density)

    def observe(self, obs, recon, action, reward, next_obs, next_recon, done) -> None:
        super().observe(obs, recon, np.asarray(action).reshape(-1), reward, next_obs, next_recon, done)

    def target_q(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        with torch.no_grad():
            top = self.q(b["next_obs"], b["next_recon"]).topk(self.cfg.max_rays, dim=1).indices
            q_next = self.q_target(b["next_obs"], b["next_recon"]).gather(1, top).mean(1)
            return b["reward"] + self.gamma * (1 - b["done"]) * q_next

    def update(self, rng: np.random.Generator) -> dict[str, float]:
        if len(self.replay) < max(self.cfg.learning_starts, self.cfg.batch):
            return {}
        idx, batch, w = self.replay.sample(self.cfg.batch, rng)
        b = self._tensors(batch)
        y = self.target_q(b)
        q = self.q(b["obs"], b["recon"])
        a = b["action"]
        q_a = (q * a).sum(1) / a.sum(1).clamp(min=1)  # fired cells share the target (thesis eq. dql)
        td = ((q - y[:, None]) * a).abs().sum(1) / a.sum(1).clamp(min=1)
        loss = (torch.as_tensor(w, device=self.device)[:, None] * a * (q - y[:, None]) ** 2).sum() / a.sum().clamp(min=1)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        soft_update(self.q_target, self.q, self.tau)
        self.replay.update_priorities(idx, td.detach().cpu().numpy())
        self.eps = max(self.cfg.eps_min, self.eps * self.cfg.eps_decay)
        self.updates += 1
        return {"q_loss": float(loss.detach()), "q_mean": float(q_a.mean().detach()), "epsilon": self.eps}

    def state_dict(self) -> dict:
        return {"q": self.q.state_dict(), "q_target": self.q_target.state_dict(), "opt": self.opt.state_dict(),
                "replay": self.replay.state_dict(), "eps": self.eps, "updates": self.updates}

    def load_state_dict(self, s: dict) -> None:
        self.q.load_state_dict(s["q"])
        self.q_target.load_state_dict(s["q_target"])
        self.opt.load_state_dict(s["opt"])
        self.replay.load_state_dict(s["replay"])
        self.eps, self.updates = float(s["eps"]), int(s["updates"])


class ActorCriticPlanner(_Learned):
    """DDPG-style deterministic actor-critic over four action parametrisations (docs/references/lidar.md#planners).

    - ``ddpg``: tanh (2, K) = (azimuth, elevation) per ray in [-1, 1].
    - ``beta``: the thesis' "simple stochastic" agent: softplus+1 gives (alpha_az, alpha_el,
      beta_az, beta_el); K rays drawn i.i.d. from the two Betas. It is DDPG on the *distribution
      parameters* (critic Q(s, alpha, beta), actor moved along dQ/d(alpha, beta)), not a
      likelihood-ratio actor-critic.
    - ``beta_ext``: one Beta pair per ray (4K numbers).
    - ``wolpertinger``: a (W*H) score map in (0, 1) as (x/(|x|+50)+1)/2; the top 2K cells give
      ``candidates`` random K-subsets and the critic (on binary ray maps) picks the best.
    """

    def __init__(self, kind: str, cfg: PlannerConfig, cutout, generator: torch.Generator, device: str = "cpu"):
        if kind not in ("ddpg", "beta", "beta_ext", "wolpertinger"):
            raise ValueError(f"unknown actor-critic planner {kind!r}")
        self.kind, self.cfg, self.device = kind, cfg, torch.device(device)
        g, t, s = DEFAULTS[kind]
        self.gamma = cfg.gamma if cfg.gamma is not None else g
        self.tau = cfg.tau if cfg.tau is not None else t
        self.beta_sigma = cfg.beta_sigma if cfg.beta_sigma is not None else s
        k, (w, h) = cfg.max_rays, cfg.density
        self.action_dim = {"ddpg": 2 * k, "beta": 4, "beta_ext": 4 * k, "wolpertinger": w * h}[kind]
        self.actor = QNet(cutout, self.action_dim, cfg.width, cfg.pool)
        self.critic = Critic(cutout, self.action_dim, cfg.width, cfg.pool)
        for m in (self.actor, self.critic):
            glorot_init(m, generator)
            m.to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic)
        self.replay = _replay(cfg, cutout, (self.action_dim,), np.float32)
        self.agent_steps, self.updates = 0, 0
        self._last_action: np.ndarray | None = None

    def squash(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind == "ddpg":
            return torch.tanh(x)
        if self.kind in ("beta", "beta_ext"):
            return F.softplus(x) + 1.0
        return (x / (x.abs() + 50.0) + 1.0) / 2.0

    def mu(self, net: nn.Module, x, m) -> torch.Tensor:
        return self.squash(net(x, m))

    def _scale(self) -> float:
        return max(0.0, 1.0 - self.agent_steps / self.cfg.noise_decay_steps)

    def explore(self, a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Exploration on the continuous action. lidar-gym's "OU" is a + eps*(theta*(mu - a) +
        sigma*N(0,1)) with mu = 0 and eps decaying linearly; "gaussian" adds eps*sigma*N(0,1), which
        drives tanh actions into the corners (thesis)."""
        e, n = self._scale(), rng.standard_normal(a.shape)
        if self.kind in ("beta", "beta_ext"):
            return np.maximum(a + e * self.beta_sigma * n, self.cfg.beta_min)
        if self.cfg.noise == "ou":
            a = a + e * (self.cfg.ou_theta * (0.0 - a) + self.cfg.ou_sigma * n)
        elif self.cfg.noise == "gaussian":
            a = a + e * self.cfg.gauss_sigma * n
        else:
            raise ValueError(f"unknown noise {self.cfg.noise!r}")
        return np.clip(a, -1.0, 1.0) if self.kind == "ddpg" else np.clip(a, 0.0, 1.0)

    def decode(self, a: np.ndarray, x, m, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Rays from the continuous action, and the action the critic should be trained on."""
        k, dens = self.cfg.max_rays, self.cfg.density
        if self.kind == "ddpg":
            c, r = unit_to_cells(a.reshape(k, 2), dens)
            return cells_to_rays(c, r, dens), a
        if self.kind in ("beta", "beta_ext"):
            p = a.reshape(-1, 4) if self.kind == "beta_ext" else np.tile(a.reshape(1, 4), (k, 1))
            az, el = rng.beta(p[:, 0], p[:, 2]), rng.beta(p[:, 1], p[:, 3])
            c, r = unit_to_cells(np.stack([2 * az - 1, 2 * el - 1], -1), dens)
            return cells_to_rays(c, r, dens), a
        top = np.argsort(-a, kind="stable")[: 2 * k]
        cands = np.zeros((self.cfg.candidates, a.size), dtype=np.float32)
        for i in range(self.cfg.candidates):
            cands[i, rng.choice(top, k, replace=False)] = 1.0
        with torch.no_grad():
            q = self.critic(x.expand(len(cands), *x.shape[1:]), m.expand(len(cands), *m.shape[1:]),
                            torch.as_tensor(cands, device=self.device))
        best = cands[int(q.argmax())]
        return best.reshape(dens).astype(bool), best

    @torch.no_grad()
    def act(self, obs, recon, pose_rel, rng, eval_mode) -> np.ndarray:
        x, m = self._state(obs, recon)
        a = self.mu(self.actor, x, m)[0].cpu().numpy().astype(np.float64)
        if not eval_mode:
            a = self.explore(a, rng)
            self.agent_steps += 1
        rays, stored = self.decode(a, x, m, rng)
        if not eval_mode:  # evaluation must leave training state alone
            self._last_action = stored.astype(np.float32)
        return rays

    def observe(self, obs, recon, action, reward, next_obs, next_recon, done) -> None:
        """``action`` (the ray map) is ignored: the critic learns on the continuous action act() drew."""
        super().observe(obs, recon, self._last_action, reward, next_obs, next_recon, done)

    def update_critic(self, b: dict[str, torch.Tensor], w: torch.Tensor) -> tuple[dict[str, float], torch.Tensor]:
        with torch.no_grad():
            a_next = self.mu(self.actor_target, b["next_obs"], b["next_recon"])
            y = b["reward"] + self.gamma * (1 - b["done"]) * self.critic_target(b["next_obs"], b["next_recon"], a_next)
        q = self.critic(b["obs"], b["recon"], b["action"])
        loss = (w * (q - y) ** 2).mean()
        self.opt_critic.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_critic.step()
        return {"critic_loss": float(loss.detach()), "q_mean": float(q.mean().detach())}, (q - y).detach()

    def update_actor(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        loss = -self.critic(b["obs"], b["recon"], self.mu(self.actor, b["obs"], b["recon"])).mean()
        self.opt_actor.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_actor.step()
        return {"actor_loss": float(loss.detach())}

    def update(self, rng: np.random.Generator) -> dict[str, float]:
        """One critic fit and one actor step on separate batches, then soft target updates."""
        if len(self.replay) < max(self.cfg.learning_starts, self.cfg.batch):
            return {}
        idx, batch, w = self.replay.sample(self.cfg.batch, rng)
        info, td = self.update_critic(self._tensors(batch), torch.as_tensor(w, device=self.device))
        self.replay.update_priorities(idx, td.cpu().numpy())
        _, batch2, _ = self.replay.sample(self.cfg.batch, rng)
        info |= self.update_actor(self._tensors(batch2))
        soft_update(self.actor_target, self.actor, self.tau)
        soft_update(self.critic_target, self.critic, self.tau)
        self.updates += 1
        return info | {"noise_scale": self._scale()}

    def state_dict(self) -> dict:
        return {k: getattr(self, k).state_dict() for k in
                ("actor", "critic", "actor_target", "critic_target", "opt_actor", "opt_critic", "replay")} | {
            "agent_steps": self.agent_steps, "updates": self.updates, "last_action": self._last_action}

    def load_state_dict(self, s: dict) -> None:
        for k in ("actor", "critic", "actor_target", "critic_target", "opt_actor", "opt_critic", "replay"):
            getattr(self, k).load_state_dict(s[k])
        self.agent_steps, self.updates, self._last_action = int(s["agent_steps"]), int(s["updates"]), s["last_action"]


PLANNERS = ("random", "greedy", "dqn", "ddpg", "beta", "beta_ext", "wolpertinger")


def make_planner(name: str, cfg: PlannerConfig, cutout, generator: torch.Generator,
                 tracer: Tracer | None = None, device: str = "cpu", greedy_weight: str = "entropy"):
    """The planner registry the trainer uses."""
    if name == "random":
        return RandomPlanner(cfg.density, cfg.max_rays)
    if name == "greedy":
        if tracer is None:
            raise ValueError("the greedy planner needs the env's cutout tracer")
        return GreedyPlanner(cfg.density, cfg.max_rays, tracer, greedy_weight)
    if name == "dqn":
        return DQNPlanner(cfg, cutout, generator, device)
    if name in ("ddpg", "beta", "beta_ext", "wolpertinger"):
        return ActorCriticPlanner(name, cfg, cutout, generator, device)
    raise ValueError(f"unknown planner {name!r}; choose from {PLANNERS}")
