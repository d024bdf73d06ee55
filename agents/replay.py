"""Replay: each observation stored once, frame stacks and n-step returns assembled at sampling.

Layout. Slot ``t`` holds the observation ``o_t`` and, unless ``o_t`` ended its episode, the
action taken from it and what followed (``a_t, r_t, terminated_t``). An episode of T steps uses
T + 1 slots. For pixels only the newest frame of each stacked observation is stored (uint8,
``[C, H, W]``); the stack is rebuilt at sampling by reading back ``frame_stack - 1`` slots,
clamped at the episode's first frame as the env's stack does after reset. Nothing is ever
stored twice, so 1M pixel transitions cost 1M frames (DrQ-v2 PR #17's RAM complaint).

n-step targets (Sutton & Barto, 7.1): ``R = sum_k gamma^k r_{t+k}`` over at most n steps,
stopping at the episode's end; the bootstrap discount is ``gamma^m`` where m steps were summed,
and 0 when the episode *terminated* in them. A time-limit end (truncation) still bootstraps.
Which starts are drawn: by default only those with n transitions left in their episode, as the
official DrQ-v2 buffer draws them (facebookresearch/drqv2 ``replay_buffer.py`` ``_sample``:
``idx`` up to ``episode_len - nstep + 1``), so every target sums n rewards and the last n - 1
transitions of an episode are never a start; ``ReplayConfig.short_tails`` also draws those,
with their shortened returns. With n = 1 the two are the same.

Storage is a ring of ``capacity`` slots on any torch device (the GPU keeps sampling off the
host); indices are drawn from an explicit ``torch.Generator`` kept on the CPU so that the
same seed samples the same batches on every device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from agents.types import Batch


@dataclass(frozen=True)
class ReplayConfig:
    capacity: int
    """Slots in the ring (observations, not transitions; an episode of T steps uses T + 1)."""
    obs_shape: tuple[int, ...]
    """Shape of one *stored* observation: one frame ``[C, H, W]`` for pixels, ``[D]`` for states."""
    action_dim: int
    frame_stack: int = 1
    """Frames stacked on the channel axis at sampling time (1 for states)."""
    n_step: int = 1
    discount: float = 0.99
    pixels: bool = False
    """True stores uint8 frames; False float32 state vectors."""
    short_tails: bool = False
    """Also draw the last n - 1 transitions of each episode as starts, their n-step returns cut
    at the episode's end (this module's earlier sampling; about (n - 1) / T of the draws, 0.4% at
    n = 3 on a 500-step DMC episode). False [the official DrQ-v2 buffer]: only starts with n
    transitions left in the episode. Note that with n > 1 and False, a transition within n - 1
    steps of a *termination* is never drawn either, as in the official buffer (DMC episodes
    never terminate)."""
    open_episode: bool = True
    """Whether the episode being collected is drawn from while it is written. True: every stored
    transition is a candidate at once, as DrQ's, RAD's and REDQ's ring buffers hold it
    (denisyarats/drq and MishaLaskin/rad ``ReplayBuffer.sample`` draw up to the write index).
    False [the official DrQ-v2 buffer]: only episodes that have ended, as facebookresearch/drqv2
    ``replay_buffer.py`` writes an episode to the loader's store at its last time step."""


def replay_bytes(cfg: ReplayConfig) -> int:
    """Memory the ring will hold once full: what ``--dry-run`` shows and refuses on."""
    per_obs = int(np.prod(cfg.obs_shape)) * (1 if cfg.pixels else 4)
    per_slot = per_obs + 4 * cfg.action_dim + 4 + 1 + 1 + 8
    return cfg.capacity * per_slot


class Replay:
    def __init__(self, cfg: ReplayConfig, seed: int, device: str | torch.device = "cpu") -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        cap = cfg.capacity
        dtype = torch.uint8 if cfg.pixels else torch.float32
        self.obs = torch.zeros((cap, *cfg.obs_shape), dtype=dtype, device=self.device)
        self.action = torch.zeros((cap, cfg.action_dim), dtype=torch.float32, device=self.device)
        self.reward = torch.zeros(cap, dtype=torch.float32, device=self.device)
        self.terminated = torch.zeros(cap, dtype=torch.bool, device=self.device)
        self.final = torch.zeros(cap, dtype=torch.bool, device=self.device)  # o_t ended its episode
        self.episode_start = torch.zeros(cap, dtype=torch.int64, device=self.device)  # absolute slot
        self.total = 0  # absolute index of the next slot to write
        self._start = 0  # absolute index of the current episode's first slot
        self._open = False  # an episode is being written
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))

    # ----------------------------------------------------------------- writing
    def _put_obs(self, obs: np.ndarray) -> None:
        i = self.total % self.cfg.capacity
        self.obs[i] = torch.as_tensor(np.asarray(obs), device=self.device)
        self.final[i] = False
        self.terminated[i] = False
        self.episode_start[i] = self._start
        self.total += 1

    def start_episode(self, obs: np.ndarray) -> None:
        """Store the reset observation (for pixels: its newest frame only)."""
        if self._open:
            self.close_episode()
        self._start = self.total
        self._open = True
        self._put_obs(obs)

    def add(self, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool,
            truncated: bool) -> None:
        """Record ``a_t, r_t`` after the last stored observation, then ``o_{t+1}``."""
        assert self._open, "start_episode() first"
        i = (self.total - 1) % self.cfg.capacity
        self.action[i] = torch.as_tensor(np.asarray(action, dtype=np.float32), device=self.device)
        self.reward[i] = float(reward)
        self.terminated[i] = bool(terminated)
        self._put_obs(next_obs)
        if terminated or truncated:
            self.close_episode()

    def close_episode(self) -> None:
        """Mark the newest observation as its episode's last (a time-limit end, or a run
        interrupted mid-episode and resumed: both bootstrap)."""
        if self._open:
            self.final[(self.total - 1) % self.cfg.capacity] = True
            self._open = False

    def __len__(self) -> int:
        return min(self.total, self.cfg.capacity)

    # ---------------------------------------------------------------- sampling
    def _candidates(self) -> tuple[int, int]:
        """Absolute index range [lo, hi) from which a transition start may be drawn: the
        stack must not reach overwritten slots and the n steps must already be written."""
        cap, k, n = self.cfg.capacity, self.cfg.frame_stack, self.cfg.n_step
        oldest = max(0, self.total - cap)
        lo = oldest + (k - 1 if self.total > cap else 0)
        hi = self.total - n  # slots t..t+n must exist
        if not self.cfg.open_episode and self._open:
            hi = min(hi, self._start)  # the episode being written is not drawn from yet
        return lo, hi

    def _startable(self, cand: torch.Tensor) -> torch.Tensor:
        """Which absolute slots may start a transition: not an episode's final observation and,
        unless ``short_tails``, with no final observation among the next n - 1 slots either."""
        cap = self.cfg.capacity
        span = 1 if self.cfg.short_tails else self.cfg.n_step
        ended = torch.zeros(cand.shape, dtype=torch.bool)
        for k in range(span):
            ended |= self.final[((cand + k) % cap).to(self.device)].cpu()
        return ~ended

    def sample_indices(self, batch_size: int) -> torch.Tensor:
        lo, hi = self._candidates()
        if hi <= lo:
            what = "" if self.cfg.open_episode else ", none in an episode that has ended (open_episode=False)"
            raise ValueError(f"replay holds too few transitions to sample ({len(self)} slots{what})")
        out = torch.empty(0, dtype=torch.int64)
        while out.numel() < batch_size:  # rejection of slots that cannot start (about n in 500)
            cand = torch.randint(lo, hi, (2 * batch_size,), generator=self.generator)
            ok = self._startable(cand)
            if not ok.any() and not self._startable(torch.arange(lo, hi)).any():
                raise ValueError(f"replay holds no episode with {self.cfg.n_step} transitions to sample")
            out = torch.cat([out, cand[ok]])
        return out[:batch_size]

    def _stack(self, idx: torch.Tensor) -> torch.Tensor:
        """Observation at absolute slots ``idx`` with its frame stack, oldest frame first."""
        # index_select, not obs[slots]: whole rows are copied instead of element by element, the
        # pixel batch's gather 4x faster on a CPU (benchmarks/augment.py prints both)
        k, cap = self.cfg.frame_stack, self.cfg.capacity
        if k == 1:
            return self.obs.index_select(0, idx % cap)
        start = self.episode_start[idx % cap]
        offsets = torch.arange(k - 1, -1, -1, device=idx.device)  # k-1 ... 0
        slots = torch.maximum(idx[:, None] - offsets[None, :], start[:, None])  # [B, k]
        frames = self.obs.index_select(0, (slots % cap).flatten())  # [B * k, C, H, W]
        return frames.view(idx.shape[0], k * self.obs.shape[1], *self.obs.shape[2:])

    def sample(self, batch_size: int) -> Batch:
        idx = self.sample_indices(batch_size).to(self.device)
        cap, n, gamma = self.cfg.capacity, self.cfg.n_step, self.cfg.discount
        ret = torch.zeros(batch_size, device=self.device)
        discount = torch.ones(batch_size, device=self.device)
        alive = torch.ones(batch_size, dtype=torch.bool, device=self.device)
        nxt = idx + 1
        for k in range(n):
            t = (idx + k) % cap
            ret = ret + torch.where(alive, discount * self.reward[t], torch.zeros_like(ret))
            nxt = torch.where(alive, idx + k + 1, nxt)
            cut = alive & self.terminated[t]
            discount = torch.where(alive, discount * gamma, discount)
            discount = torch.where(cut, torch.zeros_like(discount), discount)
            alive = alive & ~self.terminated[t] & ~self.final[(idx + k + 1) % cap]
        return Batch(
            obs=self._stack(idx),
            action=self.action[idx % cap],
            reward=ret[:, None],
            discount=discount[:, None],
            next_obs=self._stack(nxt),
        )

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict:
        """Only the filled slots, so a 1M ring checkpointed at 50k costs 50k frames."""
        n = len(self)
        return {
            "total": self.total, "start": self._start, "open": self._open,
            "generator": self.generator.get_state(),
            "obs": self.obs[:n].cpu().clone(), "action": self.action[:n].cpu().clone(),
            "reward": self.reward[:n].cpu().clone(), "terminated": self.terminated[:n].cpu().clone(),
            "final": self.final[:n].cpu().clone(), "episode_start": self.episode_start[:n].cpu().clone(),
        }

    def load_state_dict(self, s: dict) -> None:
        n = s["obs"].shape[0]
        for name in ("obs", "action", "reward", "terminated", "final", "episode_start"):
            getattr(self, name)[:n] = s[name].to(self.device)
        self.total, self._start, self._open = int(s["total"]), int(s["start"]), bool(s["open"])
        self.generator.set_state(s["generator"])
