"""`replicate bench augment`: the fast integer-crop shift against DrQ-v2's bilinear shift, and
the replay's frame gather.

The gather and the shift run on every sampled batch (twice per update in DrQ-v2: obs and
next_obs), so their cost is paid millions of times; this measures what the fast paths save at
DrQ-v2's batch shape. The gather reads the stacked frames back from a uint8 store of frames
as ``Replay`` does: ``index_select`` of whole frames against indexing by a ``[B, k]`` tensor, which
copies element by element (the two give the same bytes).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch

from agents.augment import draw_shifts, shift_by_gather, random_shift, random_shift_bilinear

BATCH, CHANNELS, SIZE, PAD = 256, 9, 84, 4  # DrQ-v2: batch 256, frame stack 3, 84x84, pad 4
STORED = 5_000  # frames in the store the gather reads from (3 channels each)


def _ms_per_call(fn: Callable[[], torch.Tensor], device: torch.device, calls: int,
                 warmup: int = 2) -> float:
    """Median wall time of single calls, synchronising CUDA so queued kernels are counted."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(calls):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append(time.perf_counter() - start)
    return 1e3 * sorted(times)[len(times) // 2]


def _bench_device(device: torch.device, calls: int, progress=None) -> dict[str, float]:
    gen = torch.Generator(device=device).manual_seed(0)
    frames = torch.randint(0, 256, (BATCH, CHANNELS, SIZE, SIZE), dtype=torch.uint8,
                           generator=gen, device=device)
    floats = frames.float()

    def timed(name: str, fn) -> float:
        ms = _ms_per_call(fn, device, calls)
        if progress is not None:
            progress(f"{device.type} {name}", {"ms_per_call": ms})
        return ms

    fast_u8 = timed("random_shift_uint8", lambda: random_shift(frames, PAD, gen))
    # the per-pixel gather (augment.SHIFT_METHODS' other option; the default on accelerators)
    gather_u8 = timed("gather_uint8", lambda: shift_by_gather(frames, draw_shifts(BATCH, PAD, gen, device), PAD))
    fast_f32 = timed("random_shift_float32", lambda: random_shift(floats, PAD, gen))
    # drqv2.py converts replay uint8 to float before the augmentation; that cast is counted.
    bilinear_u8 = timed("random_shift_bilinear_uint8", lambda: random_shift_bilinear(frames, PAD, gen))
    bilinear_f32 = timed("random_shift_bilinear_float32", lambda: random_shift_bilinear(floats, PAD, gen))
    store = torch.randint(0, 256, (STORED, 3, SIZE, SIZE), dtype=torch.uint8, generator=gen, device=device)
    slots = torch.randint(0, STORED, (BATCH, CHANNELS // 3), generator=gen, device=device)
    by_index = timed("frames_by_index", lambda: store[slots])
    by_rows = timed("frames_by_index_select", lambda: store.index_select(0, slots.flatten()))
    return {
        "random_shift_uint8_ms": fast_u8,
        "gather_uint8_ms": gather_u8,
        "random_shift_float32_ms": fast_f32,
        "random_shift_bilinear_uint8_ms": bilinear_u8,
        "random_shift_bilinear_float32_ms": bilinear_f32,
        "frames_by_index_ms": by_index,
        "frames_by_index_select_ms": by_rows,
        "speedup_uint8": bilinear_u8 / fast_u8,
        "speedup_float32": bilinear_f32 / fast_f32,
    }


def run(quick: bool = False, progress=None) -> dict:
    """ms per call (median) of the shift implementations and frame gathers at B=256, C=9, 84x84, pad 4,
    on CPU and, when present, on CUDA (``quick``: 3 and 10 calls instead of 7 and 50)."""
    result: dict = {
        "shape": [BATCH, CHANNELS, SIZE, SIZE],
        "pad": PAD,
        "torch": torch.__version__,
        "cpu_threads": torch.get_num_threads(),
        "cpu": _bench_device(torch.device("cpu"), calls=3 if quick else 7, progress=progress),
    }
    if torch.cuda.is_available():
        result["cuda_device"] = torch.cuda.get_device_name(0)
        result["cuda"] = _bench_device(torch.device("cuda"), calls=10 if quick else 50, progress=progress)
    return result


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
