"""How far an update is from what this CPU can do: its FLOPs, the FLOP/s its own convolution and
GEMM shapes reach alone, and the time those rates put under it.

* ``count_flops``: torch's ``FlopCounterMode`` over one update (forward and backward
  convolutions and matmuls, the ops that hold nearly all of an update's arithmetic), split into
  convolution and matmul FLOPs.
* ``conv_rates`` / ``gemm_rates``: each shape timed alone, fastest of a few repeats, in the
  layout the update uses: every encoder layer's forward, data gradient and weight gradient at the
  update's batch; the update's matmul shapes and a large square sgemm (the machine's GEMM peak).
* ``limit``: the update's convolution FLOPs at the fastest convolution rate plus its matmul
  FLOPs at the fastest matmul rate (the roofline limit), and the floor of the kernels as they
  are (each pass the update runs at its own measured time); ``over_limit`` is the measured time
  over the limit.
* ``by_round``: the same limits from rates measured again in every timing round, right after the
  learners' timings, and each round's time over its own round's limits (``isa.paired_ratio``):
  the machine's load moves a kernel alone as much as the update it bounds, so a limit timed once,
  minutes from the rounds, can land on a quieter or a busier moment than they did.
* ``fixed_s`` (where given): the update's cost with no arithmetic to speak of, the same op
  sequence on near-empty tensors (``op_count`` checks it is the same), i.e. what Python, the
  dispatcher, autograd and the allocator take per update. The peak limit plus it is the
  **eager limit**: no update that runs these ops one by one can beat it, since a CPU op's fixed
  cost and its arithmetic run one after the other on the calling thread. It matters where the
  ops are small (REDQ's, about 1.6 ms of a 14 ms update here), not for DrQ-v2's 0.9 s.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

import torch
import torch.nn.functional as F

from benchmarks import isa

CONV_OPS = ("convolution", "convolution_backward", "_convolution")


def count_flops(fn: Callable[[], object]) -> dict[str, float]:
    """FLOPs of one call of ``fn``: total, in convolutions, in matmuls (GFLOP)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    by_op = counter.get_flop_counts().get("Global", {})
    conv = sum(v for op, v in by_op.items() if str(op).split(".")[1] in CONV_OPS)
    total = counter.get_total_flops()
    return {"gflop": total / 1e9, "conv_gflop": conv / 1e9, "matmul_gflop": (total - conv) / 1e9}


def _best(fn: Callable[[], object], repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def conv_rates(layers: Iterable[tuple[int, int, int]], batch: int, filters: int = 32,
               repeats: int = 3) -> list[dict]:
    """Every pass of each ``(in_channels, side, stride)`` 3x3 layer alone, channels-last fp32."""
    rows = []
    for i, (cin, side, stride) in enumerate(layers):
        x = torch.randn(batch, cin, side, side).contiguous(memory_format=torch.channels_last)
        w = torch.randn(filters, cin, 3, 3).contiguous(memory_format=torch.channels_last)
        y = F.conv2d(x, w, stride=stride)
        g = torch.randn_like(y)
        flop = 2.0 * y.numel() * cin * 9

        def backward(mask: list[bool]) -> Callable[[], object]:
            return lambda: torch.ops.aten.convolution_backward(g, x, w, [filters], [stride] * 2, [0, 0], [1, 1],
                                                               False, [0, 0], 1, mask)

        for name, fn in (("forward", lambda: F.conv2d(x, w, stride=stride)),
                         ("data_grad", backward([True, False, False])),
                         ("weight_grad", backward([False, True, True]))):
            s = _best(fn, repeats)
            rows.append({"layer": i + 1, "in": cin, "side": side, "stride": stride, "pass": name,
                         "ms": round(s * 1e3, 2), "gflop_per_s": round(flop / s / 1e9, 1)})
    return rows


def gemm_rates(shapes: Iterable[tuple[int, ...]], repeats: int = 3) -> list[dict]:
    """``(m, k, n)`` matmuls, or ``(b, m, k, n)`` batched ones, alone."""
    rows = []
    for shape in shapes:
        *b, m, k, n = shape
        a, w = torch.randn(*b, m, k), torch.randn(*b, k, n)
        s = _best(lambda: torch.matmul(a, w), repeats)
        flop = 2.0 * (b[0] if b else 1) * m * k * n
        rows.append({"shape": "x".join(map(str, shape)), "ms": round(s * 1e3, 3),
                     "gflop_per_s": round(flop / s / 1e9, 1)})
    return rows


def op_count(fn: Callable[[], object]) -> int:
    """ATen ops one call of ``fn`` calls (torch.profiler), not counting those an ATen op calls
    itself (``cat`` narrows its inputs into slices only above a size): two calls that count the
    same run the same op sequence, whatever their tensors' sizes."""
    from torch.profiler import ProfilerActivity, profile

    def aten(e) -> bool:
        return e is not None and e.name.startswith("aten::")

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    return sum(1 for e in prof.events() if aten(e) and not aten(e.cpu_parent))


def _bounds(flops: dict[str, float], conv: list[dict], gemm: list[dict],
            conv_uses: Callable[[dict], int] | None) -> tuple[float, float]:
    """(peak limit, kernel floor) in seconds, unrounded: :func:`limit`'s two bounds."""
    conv_peak = max((r["gflop_per_s"] for r in conv), default=0.0)
    gemm_peak = max(r["gflop_per_s"] for r in gemm)
    own_gemm = max(r["gflop_per_s"] for r in gemm[:-1]) if len(gemm) > 1 else gemm_peak
    peak = (flops["conv_gflop"] / conv_peak if conv_peak else 0.0) + flops["matmul_gflop"] / gemm_peak
    floor = sum(r["ms"] / 1e3 * conv_uses(r) for r in conv) if conv_uses else 0.0
    return peak, floor + flops["matmul_gflop"] / own_gemm


def limit(flops: dict[str, float], conv: list[dict], gemm: list[dict], measured_s: float,
          conv_uses: Callable[[dict], int] | None = None, fixed_s: float | None = None) -> dict:
    """The update's limits on these kernels and where the measured time stands against them.

    ``limit_s``: every convolution FLOP at the fastest convolution pass's rate and every matmul
    FLOP at the fastest matmul's (the peak: what the CPU shows it can do on these shapes).
    ``kernel_floor_s``: the convolution passes the update runs (``conv_uses(row)`` of each
    measured pass) at their own measured times, plus the matmuls at the fastest of the update's
    own shapes (the last ``gemm`` row, the square peak, left out): what these kernels cost alone.
    ``eager_limit_s``, with ``fixed_s``: the peak limit plus the op sequence's fixed cost.
    """
    peak, floor = _bounds(flops, conv, gemm, conv_uses)
    eager = {} if fixed_s is None else {"fixed_s": round(fixed_s, 5), "eager_limit_s": round(peak + fixed_s, 4),
                                        "over_eager_limit": round(measured_s / (peak + fixed_s), 2)}
    return {"gflop": round(flops["gflop"], 2), "conv_gflop": round(flops["conv_gflop"], 2),
            "matmul_gflop": round(flops["matmul_gflop"], 2),
            "achievable_conv_gflop_per_s": max((r["gflop_per_s"] for r in conv), default=0.0),
            "achievable_gemm_gflop_per_s": max(r["gflop_per_s"] for r in gemm),
            "achieved_gflop_per_s": round(flops["gflop"] / measured_s, 1), "measured_s": round(measured_s, 4),
            "limit_s": round(peak, 4), "over_limit": round(measured_s / peak, 2),
            "kernel_floor_s": round(floor, 4), "over_kernel_floor": round(measured_s / floor, 2), **eager}


def by_round(flops: dict[str, float], rates: list[tuple[list[dict], list[dict]]], measured_s: list[float],
             conv_uses: Callable[[dict], int] | None = None, official_s: list[float] | None = None,
             fixed_s: list[float] | None = None) -> dict:
    """:func:`limit` round by round: ``rates`` holds each round's (conv, gemm) rows, measured
    right after that round's ``measured_s``. ``over_limit`` and ``over_kernel_floor``: each
    round's time over its own round's bounds. With ``official_s`` (the official update's rounds),
    ``official_over_limit`` / ``official_over_kernel_floor``: the official's time over the bounds
    of ``flops`` (ours), i.e. the most any update of this arithmetic could lead it by in that
    round (ours at the peak limit, or every kernel at its rate alone). With ``fixed_s`` (each
    round's fixed cost of the op sequence) the same for the eager limit: ``over_eager_limit``,
    ``official_over_eager_limit`` (the most an update running these ops one by one could lead by)."""
    bounds = [_bounds(flops, conv, gemm, conv_uses) for conv, gemm in rates]
    peaks, floors = [b[0] for b in bounds], [b[1] for b in bounds]
    out = {"limit_s": [round(b, 5) for b in peaks], "kernel_floor_s": [round(b, 5) for b in floors],
           "over_limit": isa.paired_ratio(measured_s, peaks),
           "over_kernel_floor": isa.paired_ratio(measured_s, floors)}
    eager = None if fixed_s is None else [p + f for p, f in zip(peaks, fixed_s, strict=True)]
    if eager is not None:
        out["eager_limit_s"] = [round(b, 5) for b in eager]
        out["over_eager_limit"] = isa.paired_ratio(measured_s, eager)
    if official_s is not None:
        out["official_over_limit"] = isa.paired_ratio(official_s, peaks)
        out["official_over_kernel_floor"] = isa.paired_ratio(official_s, floors)
        if eager is not None:
            out["official_over_eager_limit"] = isa.paired_ratio(official_s, eager)
    return out


def medians(rounds: dict) -> dict[str, float]:
    """:func:`by_round`'s ratios, the median of each (the bench's progress line)."""
    return {k: v["median"] for k, v in rounds.items() if isinstance(v, dict)}


def profile_rows(fn: Callable[[], object], rows: int = 10) -> list[dict]:
    """The top ``rows`` ops by self CPU time over one call of ``fn`` (torch.profiler)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    return [{"op": e.key, "calls": e.count, "self_ms": round(e.self_cpu_time_total / 1e3, 1),
             "share": round(e.self_cpu_time_total / total, 3)} for e in events[:rows]]
