"""`replicate doctor`: what a run on this machine will use, measured rather than assumed.

Each GL backend is probed in its own subprocess, because MuJoCo binds one backend per
process at import time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from envs.gl import DEBIAN_PACKAGES, available_backends
from harness import provenance

_PROBE = r"""
import json, os, sys, time
os.environ["MUJOCO_GL"] = sys.argv[1]; os.environ["PYOPENGL_PLATFORM"] = sys.argv[1]
from envs.dmc import DMCConfig, DMCEnv
out = {}
for size, shadow in ((84, None), (84, 1024), (48, 1024)):
    env = DMCEnv(DMCConfig("cartpole_balance", action_repeat=1, frame_stack=1, image_size=size,
                           shadow_size=shadow), seed=0)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    n, t = 30, time.perf_counter()
    for _ in range(n):
        env.step(env.action_space.sample())
    out[f"{size}px_shadow_{shadow or 'model'}"] = round(n / (time.perf_counter() - t), 1)
    env.close()
print(json.dumps(out))
"""


def render_rates(backend: str) -> dict | str:
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE, backend], capture_output=True, text=True,
                           timeout=180, env=env, cwd=str(provenance.REPO))
    except subprocess.TimeoutExpired:
        return "timed out"
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not lines:
        err = (p.stderr.strip().splitlines() or ["failed"])[-1]
        return f"failed: {err[:200]}"
    return json.loads(lines[-1])


def main(argv: list[str]) -> int:
    import torch

    report: dict = {"versions": provenance.versions(), "machine": provenance.machine(),
                    "git_commit": provenance.git_commit()}
    report["torch"] = {"threads": torch.get_num_threads(), "cuda": torch.cuda.is_available(),
                       "devices": [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())],
                       "mkldnn": torch.backends.mkldnn.is_available()}
    found = available_backends()
    report["gl"] = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "(unset: replicate picks the first found)"),
                    "found": found}
    ok = True
    if not found:
        ok = False
        print(f"doctor: no headless OpenGL (EGL or OSMesa) found; install: apt-get install -y {DEBIAN_PACKAGES}",
              file=sys.stderr)
    for b in found:
        report["gl"][f"{b}_frames_per_s"] = render_rates(b)
    print(json.dumps(report, indent=2))
    rates = {b: report["gl"].get(f"{b}_frames_per_s") for b in found}
    usable = {b: r for b, r in rates.items() if isinstance(r, dict)}
    if found and not usable:
        ok = False
        print("doctor: no GL backend could render; see the errors above", file=sys.stderr)
    for b, r in usable.items():
        print(f"doctor: {b}: " + ", ".join(f"{k} {v} frames/s" for k, v in r.items()), file=sys.stderr)
    return 0 if ok else 2
