"""A synthetic pixel task for per-commit learning checks: a dot on a dark square, moved by the
action, rewarded for nearing the centre.

It is not a paper's task. It exists because the pixel papers' own ci gates (DMC from pixels) take an
hour a tier on CI's 2 CPU cores, while a pixel agent learns this in a few hundred updates: the
agent sees only frames (stacked as DMCEnv stacks them, uint8, channels first), so the encoder,
augmentation, replay, n-step returns and actor-critic update all have to work for it to score,
and an untrained agent scores low. It renders with numpy (no GL) and is exact given its seed.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

TASK = "pixel_reach"
ACTION_DIM = 2
"""Steer the dot: a velocity in x and y."""
EPISODE_STEPS = 25
"""Env steps per episode (a time limit: episodes are truncated, never terminated)."""
SPEED = 0.15
"""How far a unit action moves the dot, the square spanning [-1, 1]."""
START = 0.9
"""The dot starts uniformly in [-START, START]^2."""
WIDTH = 0.02
"""Squared width of the dot's Gaussian profile."""


class PixelReach(gym.Env):
    """Reward 1 - min(1, |p|) a step for the dot's position p; an episode's return is at most 25.
    ``cfg`` is the pixel papers' env config (``envs.dmc.DMCConfig``: image or render size, frame
    stack and action repeat are read; the DMC-only fields are ignored)."""

    metadata = {"render_modes": []}

    def __init__(self, cfg, seed: int) -> None:
        size = cfg.render_size or cfg.image_size
        self.action_repeat = int(cfg.action_repeat)
        self.frame_stack = int(cfg.frame_stack)
        self.frame_shape = (3, size, size)
        self.observation_space = gym.spaces.Box(0, 255, (3 * self.frame_stack, size, size), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        grid = np.linspace(-1.0, 1.0, size)
        self._y, self._x = np.meshgrid(grid, grid, indexing="ij")
        self._rng = np.random.default_rng(seed)
        self._pos = np.zeros(2)
        self._t = 0
        self._frames: list[np.ndarray] = []

    def _frame(self) -> np.ndarray:
        dot = np.exp(-((self._x - self._pos[0]) ** 2 + (self._y - self._pos[1]) ** 2) / WIDTH)
        gray = np.round(255.0 * dot).astype(np.uint8)
        return np.stack([gray, gray, gray])

    def _obs(self) -> np.ndarray:
        return np.concatenate(self._frames, axis=0)

    def reset(self, *, seed: int | None = None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._pos = self._rng.uniform(-START, START, 2)
        self._t = 0
        frame = self._frame()
        self._frames = [frame] * self.frame_stack
        return self._obs(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        reward = 0.0
        for _ in range(self.action_repeat):
            self._pos = np.clip(self._pos + SPEED * a, -1.0, 1.0)
            self._t += 1
            reward += 1.0 - min(1.0, float(np.hypot(*self._pos)))
            if self._t >= EPISODE_STEPS:
                break
        self._frames = self._frames[1:] + [self._frame()]
        return self._obs(), reward, False, self._t >= EPISODE_STEPS, {}

    def close(self) -> None:
        pass


def episode_agent_steps(action_repeat: int) -> int:
    return -(-EPISODE_STEPS // action_repeat)
