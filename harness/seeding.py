"""Named random streams from one root seed: adding a stream never shifts another."""

from __future__ import annotations

import zlib

import numpy as np


def seed_stream(root: int, name: str, *index: int) -> int:
    """A 31-bit seed for stream ``name`` (and optional indices, e.g. episode numbers)."""
    entropy = [int(root), zlib.crc32(name.encode()), *map(int, index)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0] & 0x7FFFFFFF)
