"""`replicate bench cli-latency`: how long the light commands take from a cold start.

Each command runs in a fresh interpreter (``python -m replicate ...``), as a user's shell starts
it, a few times; the figures are wall seconds (min and median), the machine's load average
beside them, and which heavy modules the command imported (none is the point: the goal is
under 1 s, which importing torch alone exceeds on this project's 2-core machines).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = (("--help",), ("--version",), ("list",), ("drqv2", "--help"), ("report", "--help"),
            ("bench", "--help"), ("nightly", "--help"), ("doctor", "--help"))
HEAVY = ("torch", "mujoco", "dm_control", "scipy", "rerun", "gymnasium")
PROBE = ("import sys; sys.argv = ['replicate', *sys.argv[1:]]\n"
         "from replicate.entry import main\n"
         "code = main()\n"
         "print('HEAVY', ' '.join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)\n"
         "sys.exit(code)\n")


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}


def heavy_imports(args: tuple[str, ...]) -> list[str]:
    """The heavy modules ``replicate ARGS`` has imported by the time it returns."""
    p = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY), *args], cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=600)
    line = [ln for ln in p.stderr.splitlines() if ln.startswith("HEAVY")]
    return line[-1].split()[1:] if line else ["?"]


def wall_s(args: tuple[str, ...]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "replicate", *args], cwd=ROOT, env=_env(), capture_output=True,
                   timeout=600)
    return time.perf_counter() - start


def run(quick: bool = False, progress: Callable[[str, dict], None] | None = None) -> dict:
    """Wall seconds per light command (``rounds`` cold starts each) and its heavy imports."""
    rounds = 2 if quick else 5
    out: dict = {"python": sys.version.split()[0], "rounds": rounds, "commands": {}}
    for args in COMMANDS:
        load = os.getloadavg()[0]
        times = [wall_s(args) for _ in range(rounds)]
        row = {"wall_s_min": round(min(times), 3), "wall_s_median": round(statistics.median(times), 3),
               "load_1min": round(load, 2), "heavy_imports": heavy_imports(args)}
        name = "replicate " + " ".join(args)
        out["commands"][name] = row
        if progress is not None:
            progress(name, row)
    return out
