"""The thesis' mapping agent: a 3D CNN from sparse accumulated measurements to occupancy logits.

Toy architecture = thesis Fig. 8 (lidar-gym ``models.create_toy_supervised_model``); the
Small/Large one is ``create_supervised_model``. Trained supervised on the same weighted logistic
loss the environment uses as its reward, so ``-loss`` of a sample equals its reward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.types import ranged


@dataclass(frozen=True)
class MapperConfig:
    arch: str = "toy"  # "toy" (Fig. 8) or "large" (Small/Large envs' deeper model)
    lr: float = ranged(1e-3, 0, 10)  # Adam, as supervised_agent.py; 0 freezes the network (the no-learning control)
    batch: int = ranged(4, 1, 4096)  # consecutive steps per gradient step (supervised_agent.py, 1 epoch per batch)
    updates_per_batch: int = ranged(1, 1, 1000)  # gradient steps on each collected batch


class SameConv3d(nn.Module):
    """Conv3d with Keras 'same' padding, which for even kernels pads one more voxel after."""

    def __init__(self, cin: int, cout: int, k: int):
        super().__init__()
        self.conv = nn.Conv3d(cin, cout, k)
        lo, hi = (k - 1) // 2, k - 1 - (k - 1) // 2
        self.pad = (lo, hi, lo, hi, lo, hi)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(F.pad(x, self.pad))


class MapperNet(nn.Module):
    def __init__(self, arch: str = "toy"):
        super().__init__()
        if arch == "toy":
            self.body = nn.Sequential(
                SameConv3d(1, 2, 2), nn.ReLU(), SameConv3d(2, 4, 2), nn.ReLU(), SameConv3d(4, 8, 4), nn.ReLU(),
                nn.MaxPool3d(2),
                SameConv3d(8, 16, 2), nn.ReLU(), SameConv3d(16, 32, 2), nn.ReLU(), SameConv3d(32, 1, 2),
                nn.ConvTranspose3d(1, 1, 2, stride=2),
            )
        elif arch == "large":
            self.body = nn.Sequential(
                SameConv3d(1, 2, 4), nn.ReLU(), SameConv3d(2, 4, 4), nn.ReLU(), nn.MaxPool3d(2),
                SameConv3d(4, 8, 4), nn.ReLU(), nn.MaxPool3d(2),
                SameConv3d(8, 16, 4), nn.ReLU(), SameConv3d(16, 32, 4), nn.ReLU(), SameConv3d(32, 1, 4),
                nn.ConvTranspose3d(1, 1, 4, stride=4),
            )
        else:
            raise ValueError(f"unknown mapper arch {arch!r}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[B, X, Y, Z] raw counts -> [B, X, Y, Z] logits (channels-last 3D: ~30% faster on CPU)."""
        return self.body(x.unsqueeze(1).contiguous(memory_format=torch.channels_last_3d)).squeeze(1)


def glorot_init(module: nn.Module, generator: torch.Generator) -> None:
    """Keras defaults: Glorot-uniform kernels, zero biases, drawn from an explicit generator."""
    for m in module.modules():
        if isinstance(m, (nn.Conv3d, nn.ConvTranspose3d, nn.Linear)):
            nn.init.xavier_uniform_(m.weight, generator=generator)
            nn.init.zeros_(m.bias)


def weighted_logistic_loss(logits: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of sum_v w_v * log(1 + exp(-a_v y_v)), weights 0.5/N_occ and 0.5/N_free
    per sample (the environment's -reward)."""
    y = torch.sign(gt)
    occ, free = (y > 0).float(), (y < 0).float()
    dims = tuple(range(1, y.dim()))
    w = occ * (0.5 / occ.sum(dims, keepdim=True).clamp(min=1)) + free * (0.5 / free.sum(dims, keepdim=True).clamp(min=1))
    return (w * F.softplus(-logits * y)).sum(dims).mean()


class LidarMapper:
    """Owns the network and its optimizer; the trainer hands it batches of (observation, GT)."""

    def __init__(self, cfg: MapperConfig, generator: torch.Generator, device: str = "cpu"):
        self.cfg, self.device = cfg, torch.device(device)
        self.net = MapperNet(cfg.arch)
        glorot_init(self.net, generator)
        self.net.to(self.device, memory_format=torch.channels_last_3d)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.updates = 0

    @torch.no_grad()
    def predict(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)[None]
        return self.net(x)[0].cpu().numpy()

    def update(self, obs: np.ndarray, gt: np.ndarray) -> dict[str, float]:
        """Gradient steps on one batch [B, X, Y, Z] of observations and GT labels."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        y = torch.as_tensor(gt, dtype=torch.float32, device=self.device)
        for _ in range(self.cfg.updates_per_batch):
            loss = weighted_logistic_loss(self.net(x), y)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.updates += 1
        return {"mapper_loss": float(loss.detach())}

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
        self.updates = int(state["updates"])
