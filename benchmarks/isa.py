"""Run a benchmark's measurement once per kernel ISA, each in a fresh process, and say which ran.

ATen picks its CPU kernels (``ATEN_CPU_CAPABILITY``) and oneDNN its JIT ISA
(``ONEDNN_MAX_CPU_ISA``) when torch is first imported, so a cap needs a new process. ``native`` is
the machine's own choice; ``avx2`` caps both at AVX2, which is how an AVX-512 machine measures what
AVX2-only machines (AMD Zen 2/3, older Intel) get. Where the machine's own ISA already is AVX2 the
capped run would run the same kernels, so it is recorded as ``same_as: native`` instead of being
timed twice. The allocator is a dimension too: ``tuned`` applies ``harness.malloc`` as every
``replicate`` entry point does, ``glibc`` leaves glibc's defaults, as the official scripts run.

``python -m benchmarks.isa MODULE JSON`` is the child: it calls ``MODULE.measure(**JSON)`` and
prints the result as JSON on its last stdout line (figures as they come go to stderr).
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
from typing import Any

CAPS: dict[str, dict[str, str]] = {
    "native": {},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"},
}
CAP_VARS = tuple(CAPS["avx2"])
ALLOCATOR = "REPLICATE_BENCH_ALLOCATOR"


def kernels() -> dict[str, str]:
    """The ISA ATen's kernels run and the one oneDNN's JIT reports (from its verbose header,
    printed once per process when a convolution primitive is first made)."""
    import torch

    out = {"aten": torch.backends.cpu.get_cpu_capability(), "onednn": "unknown"}
    if not torch.backends.mkldnn.is_available():
        return out
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as f:
        os.dup2(f.fileno(), 1)
        try:
            with torch.backends.mkldnn.verbose(torch.backends.mkldnn.VERBOSE_ON):
                torch.nn.functional.conv2d(torch.ones(8, 8, 16, 16), torch.ones(8, 8, 3, 3))
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        f.seek(0)
        for line in f.read().decode(errors="replace").splitlines():
            if ",isa:" in line:
                out["onednn"] = line.split(",isa:", 1)[1].strip()
                break
    return out


def has_bf16() -> bool:
    """Whether this CPU runs bf16 matmuls natively (AVX-512 BF16 or AMX); elsewhere oneDNN
    emulates them 10-20x slower than fp32, and a bf16 variant measures nothing worth a round."""
    import torch

    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def can_compile() -> bool:
    """Whether ``torch.compile``'s CPU backend has a C++ compiler to call here."""
    import shutil

    return shutil.which(os.environ.get("CXX", "g++")) is not None


NO_BF16 = "not run: this CPU has no bf16 instructions (oneDNN emulates them, 10-20x slower than fp32)"


def measure_each(module: str, kwargs: dict[str, Any], allocators: tuple[str, ...] = ("tuned",),
                 progress=None) -> dict[str, Any]:
    """``module.measure(**kwargs)`` under each ISA cap (and each allocator), one child apiece:
    ``{"native": {"tuned": {...}, "glibc": {...}}, "avx2": ...}``; each result carries
    ``kernels``, the ISAs that actually ran."""
    out: dict[str, Any] = {}
    for isa, caps in CAPS.items():
        native = next(iter(out.get("native", {}).values()), {})
        if isa == "avx2" and native.get("kernels", {}).get("aten") == "AVX2":
            out[isa] = {"same_as": "native", "why": "this machine's own ISA is AVX2: a capped run runs the same kernels"}
            if progress is not None:
                progress(f"{isa}", {"same_as": "native"})
            continue
        out[isa] = {}
        for allocator in allocators:
            env = {**{k: v for k, v in os.environ.items() if k not in CAP_VARS}, **caps, ALLOCATOR: allocator}
            r = subprocess.run([sys.executable, "-m", "benchmarks.isa", module, json.dumps(kwargs)], env=env,
                               stdout=subprocess.PIPE, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"bench child {module} ({isa}, {allocator}) exited {r.returncode}")
            out[isa][allocator] = json.loads(r.stdout.strip().splitlines()[-1])
            if progress is not None:
                progress(f"{isa} {allocator}", {"kernels": out[isa][allocator]["kernels"]})
    return out


def pick_row(p) -> dict[str, Any]:
    """A ``harness.kernels.Pick`` as a bench child reports it (``summary`` reads its option)."""
    return {"option": p.option, "ms": p.ms, "refused": list(p.refused)}


def paired_ratio(slow: list[float], fast: list[float]) -> dict[str, Any]:
    """``slow / fast`` round by round, and its median. The benches time the official update right
    after ours in every round, so a round's two figures were taken seconds apart, under about the
    same load; the rounds' spread says how far the load moved the comparison, which the ratio of
    the minima (each learner's best round, the estimate when load only ever slows) does not show."""
    ratios = [a / b for a, b in zip(slow, fast)]
    return {"rounds": [round(r, 3) for r in ratios], "median": round(statistics.median(ratios), 2)}


def summary(results: dict[str, Any], ours: str) -> dict[str, Any]:
    """Per ISA: ours against the official update with the same allocator (the update's own lead;
    fastest round against fastest round, and ``_paired``: round by round, :func:`paired_ratio`)
    and against the official one under glibc's (the official script as it runs), and the fastest
    fp32 variant; ``best_differs_by_isa`` says whether the fastest variant changes with the ISA,
    ``kernel_picks_differ_by_isa`` whether the picks a run makes (``harness.kernels``) do."""
    out: dict[str, Any] = {}
    for isa, r in results.items():
        if "same_as" in r:
            out[isa] = {"same_as": r["same_as"]}
            continue
        tuned, glibc = r.get("tuned", {}), r.get("glibc", {})
        row = {"kernels": tuned.get("kernels"), "best_fp32_variant": tuned.get("best_fp32_variant"),
               f"{ours}_s": tuned.get(f"{ours}_s_per_update_min")}
        if tuned.get("kernel_picks"):
            row["kernel_picks"] = {name: p["option"] for name, p in tuned["kernel_picks"].items()}
        if "official_s_per_update_min" in tuned:
            row["official_s"] = tuned["official_s_per_update_min"]
            row["speedup_same_allocator"] = round(tuned["official_s_per_update_min"] / row[f"{ours}_s"], 2)
        if f"official_over_{ours}_rounds" in tuned:
            row["speedup_same_allocator_paired"] = tuned[f"official_over_{ours}_rounds"]
        if "official_s_per_update_min" in glibc:
            row["official_glibc_s"] = glibc["official_s_per_update_min"]
            row[f"{ours}_glibc_s"] = glibc[f"{ours}_s_per_update_min"]
            row["speedup_vs_official_as_run"] = round(glibc["official_s_per_update_min"] / row[f"{ours}_s"], 2)
        out[isa] = row
    bests = {r["best_fp32_variant"] for r in out.values() if r.get("best_fp32_variant")}
    out["best_differs_by_isa"] = len(bests) > 1
    picks = {json.dumps(r["kernel_picks"], sort_keys=True) for r in out.values() if isinstance(r, dict) and r.get("kernel_picks")}
    if picks:
        out["kernel_picks_differ_by_isa"] = len(picks) > 1
    return out


def child_main(module: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    import importlib

    from benchmarks import Progress

    allocator = os.environ.get(ALLOCATOR, "tuned")
    if allocator == "tuned":
        from harness.malloc import keep_freed_memory

        keep_freed_memory()
    ran = kernels()
    label = f"{module.rsplit('.', 1)[-1]} {ran['aten']}/{allocator}"
    result = importlib.import_module(module).measure(progress=Progress(label), **kwargs)
    return {"kernels": ran, "allocator": allocator, **result}


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        print(json.dumps(child_main(sys.argv[1], json.loads(sys.argv[2]))), flush=True)
