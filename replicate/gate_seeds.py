"""A measurement's per-seed values, as a per-commit gate reads them, for its calibration table.

    python -m replicate.gate_seeds PAPER LEARNED_DIR LR0_DIR

LEARNED_DIR and LR0_DIR are tier (or synthetic gate) directories, e.g. from ``replicate PAPER
--tier ci --seeds 0-9`` and ``python -m replicate.lr0_control PAPER --seeds 0-9``, or
``python -m replicate.pixel_gate PAPER --seeds 0-9 [--lr0]``. A seed that never reached the
gate's budget prints nan: it is a result, to be recorded, not dropped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from benchmarks.gates import per_commit_gates, seed_values
from replications import PAPERS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m replicate.gate_seeds", description=__doc__.split("\n\n")[0])
    p.add_argument("paper", choices=sorted(PAPERS))
    p.add_argument("learned_dir", type=Path)
    p.add_argument("lr0_dir", type=Path)
    a = p.parse_args(argv)
    gates = [c for name, c, _ in per_commit_gates(PAPERS) if name == a.paper]
    if not gates:
        print(f"gate seeds: {a.paper} has no per-commit gate", file=sys.stderr)
        return 2
    for check in gates:
        for label, d in (("learned", a.learned_dir), ("lr0", a.lr0_dir)):
            vals = seed_values(check, d) if d.is_dir() else {}
            if not vals:
                print(f"gate seeds: no {check.arm}/{check.task} runs under {d}", file=sys.stderr)
                return 2
            shown = ", ".join("nan" if v is None else f"{v:.4g}" for v in vals.values())
            print(f"{check.id} {label} (seeds {', '.join(map(str, vals))}): [{shown}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
