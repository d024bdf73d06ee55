"""Checkpoints are state (tensors, arrays, RNG states, counters) and the identity of the run they
belong to, written atomically (no ``.tmp`` outlives a failed or interrupted write)."""

from __future__ import annotations

from pathlib import Path

import torch

from harness import records
from harness.records import move_aside  # noqa: F401  (the runner's and tests' name for it)


class CorruptCheckpoint(RuntimeError):
    pass


def save_atomic(path: Path, state: dict) -> None:
    """Write beside the target and rename over it: a crash mid-write leaves the old file."""
    records.write_bytes_atomic(path, lambda f: torch.save(state, f))


def load(path: Path, identity: dict | None = None) -> dict:
    """The checkpoint's state; CorruptCheckpoint when it is unreadable, lacks the runner's keys or
    (given ``identity``) belongs to another run."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # any unpickling/zip error means the file cannot be trusted
        raise CorruptCheckpoint(f"{path}: unreadable checkpoint ({type(e).__name__}: {str(e)[:120]})") from None
    if not isinstance(state, dict) or not isinstance(state.get("trainer"), dict) \
            or not isinstance(state.get("runner"), dict):
        raise CorruptCheckpoint(f"{path}: not a replicate-rl checkpoint (trainer and runner state expected)")
    if identity is not None and "identity" not in state and isinstance(state.get("spec_key"), str):
        parts = state["spec_key"].split("/")  # written before checkpoints carried their identity
        if len(parts) == 5 and parts[4].startswith("seed_") and parts[4][5:].isdigit():
            state["identity"] = dict(zip(("paper", "tier", "arm", "task"), parts[:4]), seed=int(parts[4][5:]),
                                     settings_hash=state.get("settings_hash"))
    if identity is not None:
        try:
            records.check_identity(state, identity)
        except records.Damaged as e:
            raise CorruptCheckpoint(f"{path}: {e}") from None
    return state
