"""What the report draws, as data: per task one chart (every arm, the official curves where they
ship, each check's reference where it applies) and the across-task aggregate figures. The SVG
(reports/svg.py), the rerun recording (reports/rrd.py) and the HTML page draw from these."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import protocols
from protocols import derive
from reports import svg

CURVE_SOURCES = {
    ("drqv2", "drqv2"): ("DrQ-v2 official", "facebookresearch/drqv2 curves"),
    ("drq", "drq"): ("DrQ official", "denisyarats/drq data"),
}


def official_curves(paper: str, arm: str, task: str, x_max: float | None = None) -> svg.Official | None:
    """The published per-seed curves of (paper, arm, task) from protocols/curves/, trimmed to
    ``x_max`` (plus one evaluation beyond, so a line reaches the edge); None where none ship."""
    if (paper, arm) not in CURVE_SOURCES:
        return None
    seeds: dict = {}
    if paper == "drqv2" and (derive.CURVES / "drqv2" / f"dmc_{task}.csv").exists():
        seeds = derive.read_drqv2(task)
    elif paper == "drq":
        seeds = derive.read_drq(task, "planet") or derive.read_drq(task, "dreamer")
    if not seeds:
        return None
    curves = []
    for curve in seeds.values():
        if x_max is not None:
            beyond = [p for p in curve if p[0] > x_max][:1]
            curve = [p for p in curve if p[0] <= x_max] + beyond
        curves.append(([f for f, _ in curve], [v for _, v in curve]))
    name, src = CURVE_SOURCES[(paper, arm)]
    return svg.Official(f"{name}, {len(seeds)} seeds", curves, f"{src}, protocols/curves/{paper}/")


def chart_name(task: str, arms) -> str:
    """report_svg/<task>__<arm>[__<arm>...].svg: the task and the arms the chart compares."""
    return "__".join([task, *sorted(arms)]) + ".svg"


def _refs(rows: list[dict]):
    """Each check's reference where it applies: value and at-least checks on the return at their
    budget, at-least thresholds, steps-to-threshold bands and medians."""
    points, thresholds, steps = [], [], []
    for row in rows:
        o = row["observed"]
        observed = (o.get("value"), *(o.get("ci95") or (None, None)))
        observed = observed if all(v is not None for v in observed) else None
        reads_return = row["metric"].startswith("return@")
        if row["kind"] in ("value", "at_least") and reads_return:
            start, frames = protocols.metric_span(row["metric"])
            value = row["expected"]["value"] if row["kind"] == "value" else None
            points.append(svg.PointRef(row["id"], row["arm"], frames, value,
                                       tuple(row["band"]) if row.get("band") else None, observed, start))
            if row["kind"] == "at_least":
                thr = row["threshold"] if row.get("threshold") is not None else row["expected"]["value"]
                thresholds.append(svg.Threshold(row["id"], row["arm"], float(thr), f">= {svg.format_value(thr)} ({row['id']})"))
        elif row["kind"] == "steps_to_threshold" and row.get("threshold_column") is None:
            display = o.get("display") or ""
            ours = o.get("value")
            censored = display.startswith(">") or (ours is not None and math.isinf(ours))
            budget = row.get("budget")
            if censored and (ours is None or math.isinf(ours)):
                ours = budget  # beyond the budget: drawn at it, labelled >budget
            steps.append(svg.StepsRef(row["id"], row["arm"], tuple(row["band"]) if row.get("band") else None,
                                      row["expected"]["value"], ours, censored, budget))
            if row.get("threshold") is not None:
                thresholds.append(svg.Threshold(row["id"], row["arm"], float(row["threshold"]),
                                                f"return {svg.format_value(row['threshold'])} ({row['id']})"))
    return points, thresholds, steps


def task_charts(report: dict, runs) -> dict[str, svg.Chart]:
    """task -> its chart, every arm of the task in one; and, for every task of the tier (or of
    the report's checks) that no run of ours reached yet, the paper's curves where they ship: the
    chart a user opens first."""
    by_task: dict = defaultdict(lambda: defaultdict(list))
    for r in runs:
        by_task[r.task][r.arm].append(r)
    rows_by_task: dict = defaultdict(list)
    for row in report["checks"]:
        rows_by_task[row["task"]].append(row)
    repeat = sorted({int(r.manifest.get("action_repeat", 1)) for r in runs})
    x_label = "env steps (frames)" + (f"; agent steps = frames / {repeat[0]}" if repeat and repeat != [1] and len(repeat) == 1 else "")
    out = {}
    for task in sorted(by_task):
        arms = by_task[task]
        x_max = max(r.budget for rs in arms.values() for r in rs)
        curves = []
        for arm in sorted(arms):
            seeds = [svg.SeedCurve(r.seed, [x for x, _ in r.curve()], [y for _, y in r.curve()], r.status)
                     for r in sorted(arms[arm], key=lambda r: r.seed)]
            curves.append(svg.ArmCurves(arm, seeds))
        official = [o for arm in sorted(arms) if (o := official_curves(report["paper"], arm, task, x_max))]
        points, thresholds, steps = _refs(rows_by_task.get(task, []))
        out[task] = svg.Chart(f"{task}: {' vs '.join(sorted(arms))}", curves, official, points, thresholds, steps,
                              x_label=x_label, x_max=x_max)
    out.update(paper_only_charts(report, set(by_task), rows_by_task))
    return dict(sorted(out.items()))


def paper_only_charts(report: dict, done: set[str], rows_by_task: dict) -> dict[str, svg.Chart]:
    """task -> a chart of the published curves alone, for the tier's tasks (and the report's
    checks' tasks) outside ``done`` whose arms have curves in protocols/curves/."""
    try:
        proto = protocols.load_paper(report["paper"])
    except (protocols.ProtocolError, OSError, KeyError):
        return {}
    tier = proto.tiers.get(report.get("tier", ""))
    if tier is None:
        return {}
    tasks = [t for t in dict.fromkeys([*tier.tasks, *sorted(rows_by_task)]) if t not in done and t in proto.tasks]
    arms = [a for a in tier.arms if (report["paper"], a) in CURVE_SOURCES]
    out = {}
    for task in tasks:
        try:
            x_max = float(proto.budget(tier.name, task))
        except protocols.ProtocolError:
            x_max = None
        official = [o for arm in arms if (o := official_curves(report["paper"], arm, task, x_max))]
        if not official:
            continue
        points, thresholds, steps = _refs(rows_by_task.get(task, []))
        out[task] = svg.Chart(f"{task}: the paper's curves (no run of ours yet)", [], official, points, thresholds,
                              steps, x_max=x_max)
    return out


def aggregate_svgs(report: dict) -> dict[str, str]:
    """file name -> SVG of the across-task figures, where the report has an aggregate."""
    agg = report.get("aggregate") or {}
    if not agg:
        return {}
    estimates = {arm: {"IQM": tuple(a["iqm"]), "mean": tuple(a["mean"]), "optimality gap": tuple(a["optimality_gap"])}
                 for arm, a in agg.items()}
    profiles = {arm: (a["profile"]["tau"], a["profile"]["fraction"], a["profile"]["lo"], a["profile"]["hi"])
                for arm, a in agg.items()}
    title = f"{report['paper']} / {report['tier']}: scores / the paper's value, 95% stratified bootstrap"
    return {"aggregate_intervals.svg": svg.interval_estimates_svg(estimates, title),
            "aggregate_profile.svg": svg.performance_profile_svg(profiles, f"{report['paper']} / {report['tier']}: performance profile")}


def write_svgs(svg_dir: Path, report: dict, charts: dict[str, svg.Chart]) -> dict[str, str]:
    """Write every chart; returns task -> file name (and the aggregate figures by their names)."""
    svg_dir.mkdir(exist_ok=True)
    names = {}
    for task, chart in charts.items():
        name = chart_name(task, [a.name for a in chart.arms])
        (svg_dir / name).write_text(svg.chart_svg(chart))
        names[task] = name
    for name, doc in aggregate_svgs(report).items():
        (svg_dir / name).write_text(doc)
        names[name] = name
    return names
