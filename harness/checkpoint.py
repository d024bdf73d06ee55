"""Checkpoints are state (tensors, arrays, RNG states, counters), written atomically."""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch


class CorruptCheckpoint(RuntimeError):
    pass


def save_atomic(path: Path, state: dict) -> None:
    """Write beside the target and rename over it: a crash mid-write leaves the old file."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load(path: Path) -> dict:
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # any unpickling/zip error means the file cannot be trusted
        raise CorruptCheckpoint(f"{path}: unreadable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(state, dict) or "trainer" not in state or "runner" not in state:
        raise CorruptCheckpoint(f"{path}: not a replicate-rl checkpoint")
    return state


def move_aside(run_dir: Path, names: tuple[str, ...]) -> Path:
    """Keep a damaged run's files in ``aside-<time>/`` rather than overwrite them."""
    dest = run_dir / f"aside-{time.strftime('%Y%m%d-%H%M%S')}"
    dest.mkdir(exist_ok=True)
    for n in names:
        p = run_dir / n
        if p.exists():
            os.replace(p, dest / n)
    return dest
