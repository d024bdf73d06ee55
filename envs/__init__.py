"""Environment adapters with the gymnasium API and an ``action_repeat`` attribute."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def ranged(default: Any, lo: float, hi: float) -> Any:
    """A config field whose numbers must lie in ``[lo, hi]`` (never NaN or inf), declared beside
    its type and docstring as ``metadata["range"]``; ``harness.configs.config_from`` checks it
    (the same convention as :func:`protocols.settings.ranged`, which this package may not import)."""
    return field(default=default, metadata={"range": (lo, hi)})


@dataclass(frozen=True)
class EnvDims:
    """What a builder needs to know about an env before making the agent."""

    obs_shape: tuple[int, ...]
    """The observation's shape (``(C, H, W)`` stacked frames, or ``(D,)`` states)."""
    action_dim: int
    """Action components."""
    action_bounds: Any = None
    """The task's (low, high) where the adapter rescales (MuJoCo); None where actions are [-1, 1]."""
    action_repeat: int = 1
    """Env steps per agent step."""

    @property
    def obs_dim(self) -> int:
        return int(np.prod(self.obs_shape))


def probe(make_env: Callable[[int], Any]) -> EnvDims:
    """Build one env (seed 0), read its sizes and close it: the one env probe every builder uses."""
    env = make_env(0)
    try:
        return EnvDims(tuple(env.observation_space.shape), int(np.prod(env.action_space.shape)),
                       getattr(env, "action_bounds", None), int(getattr(env, "action_repeat", 1)))
    finally:
        env.close()
