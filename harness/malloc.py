"""Process settings that make the CPU learners fast and that every entry point applies.

glibc serves allocations above 32 MiB (its largest mmap threshold) with a fresh ``mmap`` and
unmaps them on free, so every 50-60 MiB activation of a pixel update (a [256, 32, 41, 41] conv
output, a float batch of 84x84x9 frames) is page-faulted in again on every update: about two
thirds of an elementwise op's time on this CPU (``sub`` on a 64 MiB tensor: 50 ms fresh, 16 ms
into a reused buffer). Serving them from the heap and never trimming it keeps those pages: the
DrQ-v2 update at batch 256 drops by 15-25%. The price is some fragmentation and a resident set
that does not shrink after a peak: that update's peak went from 1.0 to 1.2 GiB, then stayed
there over 30 updates.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_applied: bool | None = None


def keep_freed_memory() -> bool:
    """Ask glibc to serve large blocks from the heap and keep freed ones; True when it agreed.

    Idempotent; a no-op (False) on other C libraries and platforms.
    """
    global _applied
    if _applied is None:
        _applied = False
        if sys.platform.startswith("linux"):
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                _applied = bool(libc.mallopt(_M_MMAP_MAX, 0)) and bool(libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))
            except (OSError, AttributeError):  # musl and others have no mallopt
                _applied = False
    return _applied
