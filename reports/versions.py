"""Whether a sweep's runs were made under the same package versions (manifests record them).

Results can move with a package (mujoco 4.0.1 -> 4.1.0 changes the physics' numerics, a torch
release its kernels), so a report says when its runs disagree: ``mixed`` gives each package
whose recorded version differs between runs, with how many runs used each version.
"""

from __future__ import annotations

from collections import Counter, defaultdict


def mixed(runs: list) -> dict[str, dict[str, int]]:
    """package -> {version: runs} for every package recorded with more than one version."""
    seen: dict[str, Counter] = defaultdict(Counter)
    for r in runs:
        for pkg, v in (r.manifest.get("versions") or {}).items():
            seen[pkg][str(v)] += 1
    return {pkg: dict(sorted(c.items())) for pkg, c in sorted(seen.items()) if len(c) > 1}


def warning(mix: dict[str, dict[str, int]]) -> str | None:
    """One line naming the packages and versions, or None when every run agrees."""
    if not mix:
        return None
    parts = [f"{pkg} " + ", ".join(f"{v} ({n} runs)" for v, n in vs.items()) for pkg, vs in mix.items()]
    return ("runs were made under different package versions (results can move with them): " + "; ".join(parts))
