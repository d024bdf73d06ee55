"""Write constraints.txt: the exact version of every package CI installs, read from this environment.

Refresh (after a dependency change, or to move to newer releases on purpose):
    python -m venv /tmp/lock && . /tmp/lock/bin/activate
    pip install torch==2.13.0 && pip install -e ".[test,slurm,ray,driving,video]"   # no -c: resolve afresh
    python -m pytest -q -m "not slow" && python .ci/lock.py                  # pin what passed
Then commit constraints.txt; .ci/run and the README's set-up commands install with `-c constraints.txt`.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

EXTRAS = ("test", "slurm", "ray", "driving")
TOP = "replicate-rl"


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def requirements(dist: metadata.Distribution, extras: set[str]) -> list[str]:
    """The distribution names ``dist`` requires with ``extras`` on, markers evaluated here."""
    from packaging.requirements import Requirement

    names = []
    for line in dist.requires or []:
        req = Requirement(line)
        envs = [{"extra": e} for e in extras] or [{"extra": ""}]
        if req.marker is None or any(req.marker.evaluate(env) for env in envs):
            names.append((canonical(req.name), set(req.extras)))
    return names


def closure() -> dict[str, str]:
    pinned: dict[str, str] = {}
    todo = [(canonical(TOP), set(EXTRAS))]
    seen: set[tuple[str, frozenset]] = set()
    while todo:
        name, extras = todo.pop()
        if (name, frozenset(extras)) in seen:
            continue
        seen.add((name, frozenset(extras)))
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            sys.exit(f"lock: {name} is required but not installed here; install the extras first")
        if name != canonical(TOP):
            pinned[name] = dist.version
        todo += requirements(dist, extras)
    return pinned


def main() -> int:
    pins = closure()
    lines = [f"{name}=={version.split('+')[0]}" for name, version in sorted(pins.items())]
    header = (f"# Exact versions CI installs (python {sys.version.split()[0]}): written by .ci/lock.py,"
              " which says how to refresh it.\n# torch is installed first as the CPU wheel; its local"
              " version tag (+cpu) is dropped so the pin admits the CUDA build too.\n")
    Path(__file__).resolve().parents[1].joinpath("constraints.txt").write_text(header + "\n".join(lines) + "\n")
    print(f"constraints.txt: {len(lines)} packages")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
