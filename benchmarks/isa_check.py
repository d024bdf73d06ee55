"""The update benches' AVX-512 half (issue 31), sized for a borrowed machine.

This project's CI machines have AVX2 only, so the margins over the official updates under AVX-512,
and under the AVX2 cap on the same CPU, are measured where a loan brings an AVX-512 CPU (a GPU
machine's host). Such a loan is short (15 minutes, 10 a command) and its image holds torch, numpy
and scipy but no simulator, so this runs from the checkout with no install, the benches' loops
left out, pinned to two cores (the size of this project's machines, so the figures compare with
the README's), and in two commands that each end in minutes::

    python -m benchmarks.isa_check redq      # then: python -m benchmarks.isa_check drqv2
    python -m benchmarks.isa_check all --tiny  # one short round of each, on any CPU

The official checkouts are read from ``--official`` (``.official/drqv2`` and ``.official/REDQ``,
which .gitignore keeps out of the tree and a loan carries) unless ``DRQV2_OFFICIAL`` /
``REDQ_OFFICIAL`` are set. Each bench's full result goes to ``OUT/isa_<bench>.json`` as soon as it
ends; stdout gets the CPU's facts and one line per ISA (and shape) with the margins.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks import Progress, official
from harness import provenance

SIZES: dict[str, dict[str, dict[str, int]]] = {
    # The benches' own rounds, without the compiled variants (quick=True): their compilation adds
    # about 1 (REDQ) and 2 (DrQ-v2) minutes an ISA to the 2.5-3.2 and 1.8 these take on this project's
    # 2-core EPYC (from the full benches' times), which two ISAs could not spare in a loan.
    "loan": {"redq": {"rounds": 7, "min_updates": 40}, "drqv2": {"rounds": 3, "repeats": 2}},
    "tiny": {"redq": {"rounds": 1, "min_updates": 2}, "drqv2": {"rounds": 1, "repeats": 1}},
}
CHECKOUTS = {official.DRQV2_ENV: "drqv2", official.REDQ_ENV: "REDQ"}
# The ``roofline.by_round`` ratios each margins row carries, as their medians; EAGER only where the
# bench timed the eager limit (REDQ's).
BOUNDS = ("over_limit", "over_kernel_floor", "official_over_limit", "official_over_kernel_floor")
EAGER = ("over_eager_limit", "official_over_eager_limit")


def cpu_facts() -> dict[str, Any]:
    """The CPU's model and the instruction sets the margins depend on, and what torch runs."""
    import torch

    flags = provenance.cpu_flags()
    return {"model": provenance.machine()["cpu"], "avx2": "avx2" in flags, "avx512f": "avx512f" in flags,
            "avx512_bf16": "avx512_bf16" in flags, "amx": "amx_tile" in flags,
            "cpus_visible": len(os.sched_getaffinity(0)), "torch": torch.__version__,
            "aten_capability": provenance.cpu_capability()}


def _core(cpu: int) -> tuple[str, str] | None:
    topology = Path(f"/sys/devices/system/cpu/cpu{cpu}/topology")
    try:
        return (topology / "physical_package_id").read_text().strip(), (topology / "core_id").read_text().strip()
    except OSError:
        return None


def pin(cores: int) -> list[int]:
    """Run this process and the bench's children on ``cores`` CPUs of separate physical cores
    where the topology says which share one (two hyperthreads of one core are not two cores);
    torch then starts that many threads in each child."""
    chosen: list[int] = []
    seen: set = set()
    for cpu in sorted(os.sched_getaffinity(0)):
        core = _core(cpu)
        if core is None or core not in seen:
            chosen.append(cpu)
            seen.add(core)
        if len(chosen) == cores:
            break
    os.sched_setaffinity(0, chosen)
    return chosen


def point_at_checkouts(root: Path) -> dict[str, str]:
    """Set each official variable that is unset to its checkout under ``root``, where it is one."""
    for var, sub in CHECKOUTS.items():
        if not os.environ.get(var) and (root / sub / official.MARKS[var]).is_file():
            os.environ[var] = str((root / sub).resolve())
    return {var: os.environ.get(var, "not set: the official row is left out") for var in CHECKOUTS}


def _median(ratio: dict | None) -> float | None:
    return ratio.get("median") if isinstance(ratio, dict) else None


def _seconds(row: dict[str, Any], name: str) -> float | None:
    """A learner's fastest round: DrQ-v2's rows hold ``NAME_s_per_update_min``, REDQ's a dict per
    learner (absent, or the line saying why, where the official update was not run)."""
    if isinstance(row.get(name), dict):
        return row[name]["s_per_update_min"]
    return row.get(f"{name}_s_per_update_min")


def margins(bench: str, result: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per ISA child (and per shape for REDQ): ours and the official update, the speed-ups
    (fastest rounds, round by round, against the official as it runs), and the roofline by round."""
    rows = []
    for isa, children in result["isa"].items():
        if "same_as" in children:
            rows.append({"isa": isa, "same_as": children["same_as"]})
            continue
        tuned, glibc = children["tuned"], children["glibc"]
        if bench == "drqv2":
            cases = [("", tuned, glibc, "fp32", tuned.get("roofline", {}))]
        else:
            cases = [(shape, row, glibc["shapes"][shape], "redq", row.get("roofline", {}))
                     for shape, row in tuned["shapes"].items()]
        for shape, t, g, ours, roof in cases:
            mine, theirs, theirs_glibc = _seconds(t, ours), _seconds(t, "official"), _seconds(g, "official")
            by_round = roof.get("by_round", {})
            rows.append({
                "isa": isa, **({"shape": shape} if shape else {}), "kernels": tuned["kernels"],
                "ours_s": mine, "official_s": theirs,
                "speedup": round(theirs / mine, 2) if theirs and mine else None,
                "speedup_round_by_round": _median(t.get(f"official_over_{ours}_rounds")),
                "speedup_vs_official_as_run": round(theirs_glibc / mine, 2) if theirs_glibc and mine else None,
                **{k: _median(by_round.get(k)) for k in BOUNDS + (EAGER if "eager_limit_s" in by_round else ())},
            })
    return rows


def lead_kept_under_the_cap(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Per shape, the speed-up under the AVX2 cap over the one under the machine's own ISA: 1.0
    is the issue's "the same margin on AVX2 as on AVX-512"; only where both children timed both."""
    speedups = {(r["isa"], r.get("shape", "")): r.get("speedup") for r in rows if "same_as" not in r}
    return {shape or "update": round(speedups[("avx2", shape)] / own, 2)
            for (isa, shape), own in speedups.items() if isa == "native" and own and speedups.get(("avx2", shape))}


def run_bench(bench: str, size: dict[str, int], progress: Progress) -> dict[str, Any]:
    if bench == "redq":
        from benchmarks import redq_update

        return redq_update.run(quick=True, progress=progress, **size)
    from benchmarks import drqv2_update

    return drqv2_update.run(device="cpu", papers=None, quick=True, progress=progress, **size)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.isa_check", description=__doc__.split("\n\n")[0])
    p.add_argument("bench", choices=("redq", "drqv2", "all"))
    p.add_argument("--tiny", action="store_true", help="one short round of each: proves the check runs")
    p.add_argument("--out", default=os.environ.get("OUT") or "isa-check")
    p.add_argument("--official", default=".official", help="folder holding drqv2/ and REDQ/")
    p.add_argument("--cores", type=int, default=2)
    a = p.parse_args(argv)
    if a.cores < 1:
        p.error(f"--cores must be at least 1, got {a.cores}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cores = pin(a.cores)
    facts = {**cpu_facts(), "pinned_to": cores, **point_at_checkouts(Path(a.official))}
    print(json.dumps({"cpu": facts}), flush=True)
    if not facts["avx512f"]:
        print("isa_check: this CPU has no AVX-512, so the AVX2-capped child is the native one", flush=True)
    size = SIZES["tiny" if a.tiny else "loan"]
    for bench in (("redq", "drqv2") if a.bench == "all" else (a.bench,)):
        start = time.monotonic()
        try:
            result = run_bench(bench, size[bench], Progress(f"{bench}-update"))
        except (KeyboardInterrupt, RuntimeError) as e:  # a bench child that failed says why on stderr
            print(f"isa_check: {bench} {'interrupted' if isinstance(e, KeyboardInterrupt) else e}; the benches "
                  f"that ended are in {out}", file=sys.stderr, flush=True)
            return 130 if isinstance(e, KeyboardInterrupt) else 1
        result["isa_check"] = {"cpu": facts, "size": size[bench], "seconds": round(time.monotonic() - start, 1)}
        (out / f"isa_{bench}.json").write_text(json.dumps(result, indent=2, default=str))
        rows = margins(bench, result)
        for row in rows:
            print(json.dumps({"bench": bench, **row}), flush=True)
        if kept := lead_kept_under_the_cap(rows):
            print(json.dumps({"bench": bench, "avx2_speedup_over_native_speedup": kept}), flush=True)
        print(f"isa_check: {bench} took {result['isa_check']['seconds']} s; {out / f'isa_{bench}.json'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
