"""What a manifest records so a number can be traced to the code and machine that made it."""

from __future__ import annotations

import importlib.metadata as md
import os
import platform
import subprocess
import sys
from pathlib import Path

PACKAGES = ("replicate-rl", "torch", "numpy", "scipy", "mujoco", "dm-control", "gymnasium", "rerun-sdk")
REPO = Path(__file__).resolve().parent.parent


def git_commit() -> str:
    """HEAD of the checkout the code runs from, with '+dirty' when files differ; 'unknown'
    for an installed copy outside a git checkout."""
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=5)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = md.version(p)
        except md.PackageNotFoundError:
            out[p] = "not installed"
    return out


def _cpuinfo(key: str) -> str | None:
    """The first ``key`` line of /proc/cpuinfo (Linux), or None."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            name, _, value = line.partition(":")
            if name.strip() == key:
                return value.strip()
    except OSError:
        pass
    return None


def cpu_flags() -> set[str]:
    """The CPU's instruction-set flags as the kernel lists them (avx2, avx512f, amx_bf16, ...);
    empty where /proc/cpuinfo is not there."""
    return set((_cpuinfo("flags") or "").split())


def machine() -> dict[str, str | int]:
    cpu = _cpuinfo("model name") or platform.processor() or platform.machine()
    out = {"host": platform.node(), "platform": platform.platform(), "cpu": cpu, "cores": os.cpu_count() or 0}
    if "torch" in sys.modules:  # the kernels that ran: one numerical stream per ISA
        out["cpu_capability"] = cpu_capability()
    return out


def cpu_capability() -> str:
    """The ISA torch's CPU kernels run (``ATEN_CPU_CAPABILITY`` may cap it, and
    ``ONEDNN_MAX_CPU_ISA`` oneDNN's), e.g. ``AVX512`` or ``AVX2``, with any cap set."""
    import torch

    caps = [f"{k}={os.environ[k]}" for k in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA") if os.environ.get(k)]
    return torch.backends.cpu.get_cpu_capability() + (f" ({', '.join(caps)})" if caps else "")


def device_name(device: str) -> str:
    import torch

    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))
    return "cpu"
