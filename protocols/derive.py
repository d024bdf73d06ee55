"""Derive expected numbers from published per-seed curves and write them as protocol data.

    python -m protocols.derive drqv2        # rewrites protocols/drqv2_expected.toml
    python -m protocols.derive drq          # rewrites protocols/drq_expected.toml (steps-to-threshold)

The recipe (the same as docs/references/drqv2.md#official-curves): per seed, the evaluation
nearest to the target frame; then the mean and population std (or the median and interquartile
range) over seeds. "final" is the largest frame every seed reaches. Steps-to-threshold per seed is
the first evaluated frame whose return reaches the threshold, censored at the seed's last
frame. A test regenerates the file and compares, so the numbers cannot drift from the curves.
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

CURVES = Path(__file__).parent / "curves"
BAND_FLOOR = 25.0  # return points on DMC's 0-1000 scale; see band_rule in drqv2.toml
DRQV2_EVAL_INTERVAL = 20_000
# walker_walk has one failed seed (24 at 1M frames), so its checks use the median
# (docs/references/drqv2.md#walker-walk-median).
MEDIAN_TASKS = {"walker_walk"}
# Thresholds for steps-to-threshold checks: a stated return per task (rounded 80% of the final
# mean), chosen so that most official seeds reach it well before the final frame.
THRESHOLD_FRACTION = 0.8


def read_drqv2(task: str) -> dict[int, list[tuple[int, float]]]:
    path = CURVES / "drqv2" / f"dmc_{task}.csv"
    seeds: dict[int, list[tuple[int, float]]] = defaultdict(list)
    with path.open() as f:
        for row in csv.DictReader(f):
            seeds[int(row["seed"])].append((int(float(row["frame"])), float(row["episode_reward"])))
    return {s: sorted(v) for s, v in seeds.items()}


def nearest(curve: list[tuple[int, float]], frame: int) -> tuple[int, float]:
    return min(curve, key=lambda p: (abs(p[0] - frame), p[0]))


def first_crossing(curve: list[tuple[int, float]], threshold: float) -> tuple[int, bool]:
    for frame, ret in curve:
        if ret >= threshold:
            return frame, False
    return curve[-1][0], True


def _fmt(x: float) -> str:
    return f"{x:.1f}"


def drqv2_checks() -> list[dict]:
    tasks = sorted(p.stem.removeprefix("dmc_") for p in (CURVES / "drqv2").glob("dmc_*.csv"))
    out = []
    for task in tasks:
        seeds = read_drqv2(task)
        n = len(seeds)
        final = min(c[-1][0] for c in seeds.values())
        stat = "median" if task in MEDIAN_TASKS else "mean"
        src = f"facebookresearch/drqv2 curves/dmc_{task}.csv ({n} seeds) [derived]"
        targets = [(100_000, "100k"), (500_000, "500k"), (1_000_000, "1M")]
        if final not in {t for t, _ in targets}:
            targets.append((final, "final"))
        for frame, label in targets:
            if frame > final + DRQV2_EVAL_INTERVAL // 2:
                continue
            pts = [nearest(c, frame) for c in seeds.values()]
            vals = np.array([v for _, v in pts])
            got = sorted({f for f, _ in pts})
            at = f"{got[0]}" if len(got) == 1 else f"{got[0]}-{got[-1]}"
            if stat == "mean":
                value, spread = float(vals.mean()), float(vals.std())
                half = max(spread, BAND_FLOOR)
                band = [value - half, value + half]
                how = f"per seed the eval nearest {frame} frames (at {at}); mean and population std over {n} seeds"
            else:
                value = float(np.median(vals))
                q25, q75 = np.percentile(vals, [25, 75])
                spread = float(q75 - q25)
                band = [float(q25) - BAND_FLOOR, float(q75) + BAND_FLOOR]
                how = (f"per seed the eval nearest {frame} frames (at {at}); median and IQR over {n} seeds "
                       "(one seed failed, so the median)")
            tag = "final" if label == "final" else label
            out.append({
                "id": f"drqv2/{task}/return@{tag}", "kind": "value", "arm": "drqv2", "task": task,
                "metric": f"return@{frame}", "budget": int(frame), "statistic": stat,
                "expected": {"value": round(value, 1), "spread": round(spread, 1), "seeds": n,
                             "source": src, "derivation": how, "per_seed": [float(v) for v in vals]},
                "band": [round(band[0], 1), round(band[1], 1)],
                "min_seeds": 3 if label == "final" or frame >= 1_000_000 else 2,
                "required": True, "tiers": ["paper", "nightly"],
            })
        # Steps to threshold.
        final_mean = float(np.mean([nearest(c, final)[1] for c in seeds.values()]))
        thr = float(np.floor(THRESHOLD_FRACTION * final_mean / 10.0) * 10.0)
        if thr < 50:
            continue
        crossings = [first_crossing(c, thr) for c in seeds.values()]
        frames = np.array([f for f, _ in crossings], dtype=float)
        censored = sum(c for _, c in crossings)
        med = float(np.median(frames))
        q25, q75 = np.percentile(frames, [25, 75])
        lo = max(0.0, float(q25) - DRQV2_EVAL_INTERVAL)
        hi = float(q75) + DRQV2_EVAL_INTERVAL
        out.append({
            "id": f"drqv2/{task}/steps_to_{int(thr)}", "kind": "steps_to_threshold", "arm": "drqv2",
            "task": task, "metric": f"steps_to_threshold@{int(thr)}", "threshold": thr,
            "budget": int(min(hi, final)), "statistic": "median",
            "expected": {"value": med, "spread": float(q75 - q25), "seeds": n, "source": src,
                         "derivation": (f"threshold = 80% of the final-frame mean ({_fmt(final_mean)}) rounded "
                                        f"down to 10; per seed the first eval frame reaching it, censored at "
                                        f"{final} ({censored} of {n} censored); median and IQR over seeds"),
                         "per_seed": [float(f) for f, _ in crossings],
                         "per_seed_censored": [bool(c) for _, c in crossings]},
            "band": [lo, hi], "min_seeds": 3, "required": True, "tiers": ["paper", "nightly"],
        })
    return out


def to_toml(checks: list[dict], header: str) -> str:
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, float):
            return repr(round(v, 1))
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        return str(v)

    lines = [header, ""]
    for c in checks:
        lines.append("[[checks]]")
        lines += [f"{k} = {val(v)}" for k, v in c.items()]
        lines.append("")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------- DrQ
DRQ_TASKS = ("finger_spin", "cartpole_swingup", "reacher_easy", "cheetah_run", "walker_walk", "ball_in_cup_catch")
DRQ_BUDGET = 500_000  # the paper tier's budget (Table 1's 500k column)
DRQ_OUR_EVAL_INTERVAL = 10_000  # protocols/drq.toml eval_every_frames
# A stated return per task: 80% of the official seeds' mean at 500k env steps, rounded down to
# 10, so that the threshold lies on the rising part of the curve and most seeds cross it by 500k.
DRQ_THRESHOLD_FRACTION = 0.8


def read_drq(task: str, bench: str = "planet") -> dict[int, list[tuple[int, float]]]:
    """Per seed, (env steps, eval return) from denisyarats/drq data/dmc_<bench>_bench.csv."""
    seeds: dict[int, list[tuple[int, float]]] = defaultdict(list)
    with (CURVES / "drq" / f"dmc_{bench}_bench.csv").open() as f:
        for row in csv.DictReader(f):
            if row["env"] == task:
                seeds[int(row["seed"])].append((int(float(row["step"])), float(row["episode_reward"])))
    return {s: sorted(v) for s, v in seeds.items()}


def drq_checks() -> list[dict]:
    """Steps-to-threshold per PlaNet task from DrQ's official per-seed curves (arm ``drq``)."""
    out = []
    for task in DRQ_TASKS:
        seeds = read_drq(task)
        n = len(seeds)
        spacing = min(c[1][0] - c[0][0] for c in seeds.values())
        at_budget = [nearest(c, DRQ_BUDGET) for c in seeds.values()]
        mean_500k = float(np.mean([v for _, v in at_budget]))
        thr = float(np.floor(DRQ_THRESHOLD_FRACTION * mean_500k / 10.0) * 10.0)
        # Only evaluations up to the budget count: a seed that first crosses later is censored there.
        crossings = [first_crossing([p for p in c if p[0] <= DRQ_BUDGET], thr) for c in seeds.values()]
        frames = np.array([min(f, DRQ_BUDGET) if cen else f for f, cen in crossings], dtype=float)
        censored = sum(c for _, c in crossings)
        med = float(np.median(frames))
        q25, q75 = np.percentile(frames, [25, 75])
        widen = spacing + DRQ_OUR_EVAL_INTERVAL
        lo, hi = max(0.0, float(q25) - widen), float(q75) + widen
        out.append({
            "id": f"drq/{task}/steps_to_{int(thr)}", "kind": "steps_to_threshold", "arm": "drq",
            "task": task, "metric": f"steps_to_threshold@{int(thr)}", "threshold": thr,
            "budget": int(min(hi, DRQ_BUDGET)), "statistic": "median",
            "expected": {"value": med, "spread": float(q75 - q25), "seeds": n,
                         "source": f"denisyarats/drq data/dmc_planet_bench.csv ({task}, {n} seeds) [derived]",
                         "derivation": (f"threshold = 80% of the mean return at {DRQ_BUDGET} env steps "
                                        f"({_fmt(mean_500k)}, per seed the eval nearest) rounded down to 10; "
                                        f"per seed the first eval (every {spacing} env steps) reaching it, "
                                        f"censored at {DRQ_BUDGET} ({censored} of {n} censored); median and "
                                        f"IQR over seeds; band = IQR widened by {spacing} + "
                                        f"{DRQ_OUR_EVAL_INTERVAL} env steps each side"),
                         "per_seed": [float(f) for f in frames],
                         "per_seed_censored": [bool(c) for _, c in crossings]},
            "band": [lo, hi], "min_seeds": 3, "required": True, "tiers": ["paper"],
        })
    return out


DERIVERS = {"drqv2": drqv2_checks, "drq": drq_checks}


def render(paper: str) -> str:
    header = (f"# GENERATED by `python -m protocols.derive {paper}` from protocols/curves/; do not edit by hand.\n"
              "# Each check's derivation states the recipe; the band rule is in the paper's protocol file.")
    return to_toml(DERIVERS[paper](), header)


def main(argv: list[str]) -> int:
    for paper in argv or list(DERIVERS):
        path = Path(__file__).parent / f"{paper}_expected.toml"
        path.write_text(render(paper))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
