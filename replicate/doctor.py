"""`replicate doctor`: what a run on this machine will use, measured rather than assumed.

Each GL backend is probed in its own subprocess, because MuJoCo binds one backend per
process at import time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

from envs.gl import DEBIAN_PACKAGES, available_backends
from harness import provenance
from replicate.usage import Parser

HEALTHY_RENDER = {"ci": ("48px_shadow_1024", 150.0), "nightly": ("84px_shadow_1024", 300.0),
                  "paper": ("84px_shadow_1024", 300.0)}
"""Per tier, the probe figure it renders at and the rate (frames/s) it is healthy at: on the ci tier
(CPU) rendering then takes under a tenth of the updates' time (README: 12.5k renders against 6k
updates at 0.115 s); on the GPU tiers, where an update takes milliseconds, rendering is the loop's
bound and 300 frames/s keeps a 100k-frame run's rendering (evaluations included) near 6 minutes."""


def backend_in_use(found: list[str]) -> str:
    """What a run will use: MUJOCO_GL when set, else the first headless backend found."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        return f"{chosen} (MUJOCO_GL is set)"
    return f"{found[0]} (MUJOCO_GL unset: the first found; set MUJOCO_GL to choose)" if found else "none"


def render_health(rates: dict) -> list[str]:
    """One line per tier: the rate it renders at, and whether that is healthy for it."""
    out = []
    for tier, (probe, need) in HEALTHY_RENDER.items():
        rate = rates.get(probe)
        if rate is None:
            continue
        word = "healthy" if rate >= need else "SLOW (rendering will bound the run; check the GL backend and drivers)"
        out.append(f"tier {tier}: {rate:g} frames/s at {probe.replace('_', ' ')} ({word}; healthy at >= {need:g})")
    return out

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
    best = 0.0
    for _ in range(3):  # the best of three rounds: a shared machine's neighbours only slow a round down
        n, t = 20, time.perf_counter()
        for _ in range(n):
            env.step(env.action_space.sample())
        best = max(best, n / (time.perf_counter() - t))
    out[f"{size}px_shadow_{shadow or 'model'}"] = round(best, 1)
    env.close()
print(json.dumps(out))
"""


_ONE_FRAME = r"""
import os, sys
os.environ["MUJOCO_GL"] = sys.argv[1]; os.environ["PYOPENGL_PLATFORM"] = sys.argv[1]
from envs.dmc import DMCConfig, DMCEnv
env = DMCEnv(DMCConfig("cartpole_balance", action_repeat=1, frame_stack=1, image_size=48, shadows=False), seed=0)
env.reset(seed=0)
env.close()
print("rendered")
"""
MUJOCO_BACKENDS = ("egl", "osmesa", "glfw")
"""The values of MUJOCO_GL mujoco itself accepts."""
ONE_FRAME_TIMEOUT_S = 60.0
"""Seconds the chosen backend has to render one small frame (imports included) before the doctor
refuses it: a backend that cannot render here fails or hangs, and must not keep the doctor."""


def renders_one_frame(backend: str, timeout_s: float = ONE_FRAME_TIMEOUT_S) -> str | None:
    """None when ``backend`` renders a 48 px frame in a subprocess within ``timeout_s``, else
    why not, in a few words (its last line of stderr, a signal, or the timeout)."""
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        p = subprocess.run([sys.executable, "-c", _ONE_FRAME, backend], capture_output=True, text=True,
                           timeout=timeout_s, env=env, cwd=str(provenance.REPO))
    except subprocess.TimeoutExpired:
        return f"no frame within {timeout_s:.0f} s"
    if p.returncode == 0 and "rendered" in p.stdout:
        return None
    if p.returncode < 0:
        return f"the renderer died with signal {signal.Signals(-p.returncode).name}"
    return (p.stderr.strip().splitlines() or [f"exit {p.returncode}"])[-1][:200]


def check_chosen(chosen: str | None) -> str | None:
    """Why the MUJOCO_GL a run would use cannot render here, found out in seconds (before any
    render-rate probe), or None."""
    if not chosen:
        return None
    if chosen not in MUJOCO_BACKENDS:
        return f"MUJOCO_GL={chosen} is not a backend mujoco knows ({', '.join(MUJOCO_BACKENDS)}); unset it or set one"
    why = renders_one_frame(chosen)
    return None if why is None else f"MUJOCO_GL={chosen} cannot render here ({why}); unset it or set another"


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
    Parser(prog="replicate doctor",
           description="Measure what a run on this machine will use: the GL backend (probed in a subprocess\n"
                       "each) and its render rate, with whether it is healthy for each tier; the torch device\n"
                       "and threads; package versions. JSON on stdout, one-line verdicts on stderr; exit 2\n"
                       "when no GL backend can render, or MUJOCO_GL names one that cannot.",
           examples=["replicate doctor", "MUJOCO_GL=osmesa replicate doctor"]).parse_args(argv)
    refused = check_chosen(os.environ.get("MUJOCO_GL"))
    if refused:
        print(f"doctor: {refused}", file=sys.stderr)
        return 2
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
    report["gl"]["runs_will_use"] = backend_in_use(found)
    in_use = report["gl"].get(f"{report['gl']['runs_will_use'].split()[0]}_frames_per_s")
    report["gl"]["render_health"] = render_health(in_use) if isinstance(in_use, dict) else []
    print(json.dumps(report, indent=2))
    print(f"doctor: cpu {report['machine']['cpu']}, {report['machine']['cores']} cores, torch kernels "
          f"{provenance.cpu_capability()}", file=sys.stderr)
    rates = {b: report["gl"].get(f"{b}_frames_per_s") for b in found}
    usable = {b: r for b, r in rates.items() if isinstance(r, dict)}
    if found and not usable:
        ok = False
        print("doctor: no GL backend could render; see the errors above", file=sys.stderr)
    for b, r in usable.items():
        print(f"doctor: {b}: " + ", ".join(f"{k} {v} frames/s" for k, v in r.items()), file=sys.stderr)
    print(f"doctor: runs will use GL backend {report['gl']['runs_will_use']}", file=sys.stderr)
    chosen = os.environ.get("MUJOCO_GL")
    if chosen and found and chosen not in usable:
        ok = False
        print(f"doctor: MUJOCO_GL={chosen} names no backend that renders here (rendering: "
              f"{', '.join(usable) or 'none'}); unset it or set one of those", file=sys.stderr)
    for line in report["gl"]["render_health"]:
        print(f"doctor: {line}", file=sys.stderr)
    return 0 if ok else 2
