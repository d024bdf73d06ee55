"""The sweep's learning curves as a rerun recording (report.rrd), from the same charts as the SVGs.

Per task: each arm's seeds (thin, in shades of the arm's colour), its mean (bold) and the mean's
95% interval (two thin lines), the official per-seed curves and their mean (grey), and every
check's reference as a series of its own: the expected value and its band at the check's budget
(points), an at-least threshold (a flat line), a steps-to-threshold band (points at the band's
ends on the threshold). All on an ``env_steps`` sequence timeline, with a blueprint of one
time-series view per task. Runs recorded with ``--video``: the last evaluation's MP4 as an
``AssetVideo`` at ``/TASK/video/ARM/seed_S``, its frames referenced on a ``video_time`` timeline
(rerun decodes the file itself; the blueprint adds a 2-D view per video). The stream goes straight
to a file: no viewer is spawned and no socket is opened. harness/live.py streams the same
entities while a run trains.
"""

from __future__ import annotations

import math
import re
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from reports import svg

Curve = Sequence[tuple[float, float]]
Curves = Mapping[str, Mapping[str, Mapping[int | str, Curve]]]
Expected = Mapping[tuple[str, str], tuple[float, float, float] | None]

TIMELINE = "env_steps"
OFFICIAL_RGB = (160, 160, 160)
OFFICIAL_MEAN_RGB = (110, 110, 110)
THRESHOLD_RGB = (178, 24, 43)
REFERENCE_RGB = (34, 34, 34)


def _part(name: object) -> str:
    return rr.escape_entity_path_part(str(name))


def _check_part(check: str, task: str) -> str:
    """A check id as one readable path part: ``drqv2/cartpole_swingup/return@100k`` under task
    cartpole_swingup is ``drqv2_return_100k``."""
    return re.sub(r"[^\w.-]+", "_", check.replace(f"/{task}/", "/")).strip("_") or "check"


def rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[k:k + 2], 16) for k in (1, 3, 5))  # type: ignore[return-value]


def _columns(rec: rr.RecordingStream, entity: str, steps: np.ndarray, values: np.ndarray) -> None:
    """One columnar send per curve: far fewer messages than a log call per evaluation."""
    rec.send_columns(
        entity,
        indexes=[rr.TimeColumn(TIMELINE, sequence=np.asarray(steps, dtype=float).astype(np.int64))],
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )


def _line(rec, entity, x, y, colour, width, name) -> None:
    x, y = svg._finite(x, y)
    if not x.size:
        return
    rec.log(entity, rr.SeriesLines(colors=[colour], widths=[width], names=[name]), static=True)
    _columns(rec, entity, x, y)


def _points(rec, entity, x, y, colour, name, marker="diamond", size=6.0) -> None:
    rec.log(entity, rr.SeriesPoints(colors=[colour], markers=[marker], marker_sizes=[size], names=[name]), static=True)
    _columns(rec, entity, np.asarray(x, dtype=float), np.asarray(y, dtype=float))


def blueprint(tasks: Sequence[str], videos: Sequence[tuple[str, str]] = ()) -> rrb.Blueprint:
    """One time-series view per task, so arms are compared on the same axes, legend shown; one
    2-D view per video (entity, name)."""
    views = [rrb.TimeSeriesView(origin=f"/{_part(task)}", name=str(task),
                                plot_legend=rrb.PlotLegend(visible=True)) for task in tasks]
    views += [rrb.Spatial2DView(origin=entity, name=name) for entity, name in videos]
    return rrb.Blueprint(rrb.Grid(*views), collapse_panels=True)


VIDEO_TIMELINE = "video_time"


def video_entity(task: str, arm: str, seed: int) -> str:
    return f"/{_part(task)}/video/{_part(arm)}/seed_{_part(seed)}"


def _log_video(rec: rr.RecordingStream, entity: str, path: Path) -> None:
    """An MP4 as rerun's own video: the asset once, a frame reference per frame on the video timeline."""
    asset = rr.AssetVideo(path=path)
    rec.log(entity, asset, static=True)
    ns = asset.read_frame_timestamps_nanos()
    rec.send_columns(entity, indexes=[rr.TimeColumn(VIDEO_TIMELINE, duration=1e-9 * ns)],
                     columns=rr.VideoFrameReference.columns_nanos(ns))


def _log_arm(rec, base: str, arm: svg.ArmCurves, colour: str, x_end: float) -> tuple[float, float] | None:
    """An arm's seeds, mean and interval; returns the env-step span it covered."""
    c = rgb(colour)
    span = None
    counted = []
    for i, s in enumerate(arm.seeds):
        x, y = svg._finite(s.x, s.y)
        if not x.size:
            continue
        status = "" if s.status == "ok" else f" ({s.status})"
        _line(rec, f"{base}/seed_{_part(s.seed)}", x, y, rgb(svg.shade(colour, i, len(arm.seeds))), 0.75,
              f"{arm.name} seed {s.seed}{status}")
        if s.status == "diverged":
            _points(rec, f"{base}/seed_{_part(s.seed)}_diverged", x[-1:], y[-1:], THRESHOLD_RGB,
                    f"{arm.name} seed {s.seed} diverged", marker="cross", size=8.0)
        if s.status in svg.COUNTED:
            counted.append((x, y, s.status == "diverged"))
        span = (min(span[0], x[0]), max(span[1], x[-1])) if span else (float(x[0]), float(x[-1]))
    if counted:
        mx, m, lo, hi = svg.mean_band(counted, x_end)
        _line(rec, f"{base}/mean", mx, m, c, 3.0, f"{arm.name} mean")
        if len(counted) > 1:
            faint = tuple(int(v + (255 - v) * 0.5) for v in c)
            _line(rec, f"{base}/mean_ci_lo", mx, lo, faint, 1.0, f"{arm.name} mean 95% CI low")
            _line(rec, f"{base}/mean_ci_hi", mx, hi, faint, 1.0, f"{arm.name} mean 95% CI high")
    return span


def _log_refs(rec, root: str, task: str, chart: svg.Chart, span: tuple[float, float]) -> None:
    for p in chart.points:
        base = f"{root}/checks/{_check_part(p.check, task)}"
        if p.value is not None:
            _points(rec, f"{base}/expected", [p.x], [p.value], REFERENCE_RGB, f"{p.check} expected")
        if p.band:
            _points(rec, f"{base}/band", [p.x, p.x], [min(p.band), max(p.band)], REFERENCE_RGB,
                    f"{p.check} band", marker="asterisk", size=4.0)
        if p.observed:
            _points(rec, f"{base}/observed", [p.x] * 3, list(p.observed), REFERENCE_RGB, f"{p.check} ours [95% CI]",
                    marker="circle", size=3.0)
    for t in chart.thresholds:
        _line(rec, f"{root}/checks/{_check_part(t.check, task)}/threshold", list(span), [t.y, t.y], THRESHOLD_RGB, 1.5, t.label)
    for s in chart.steps:
        thr = next((t.y for t in chart.thresholds if t.check == s.check), None)
        if s.band and thr is not None and all(math.isfinite(v) for v in s.band):
            _points(rec, f"{root}/checks/{_check_part(s.check, task)}/steps_band", sorted(s.band), [thr, thr], THRESHOLD_RGB,
                    f"{s.check} band of env steps", marker="square", size=5.0)


def _legacy_charts(curves: Curves) -> dict[str, svg.Chart]:
    return {task: svg.Chart(str(task), [svg.ArmCurves(str(arm), [svg.SeedCurve(seed, [x for x, _ in c], [y for _, y in c])
                                                                  for seed, c in seeds.items()])
                                        for arm, seeds in arms.items()])
            for task, arms in curves.items()}


def write_rrd(
    path: str | Path,
    charts: Mapping[str, svg.Chart] | Curves,
    expected: Expected | None = None,
    app_id: str = "replicate-rl",
    videos: Sequence[tuple[str, str, int, Path]] = (),
) -> Path:
    """Write the report's charts (task -> :class:`svg.Chart`) to ``path``.

    Also accepts the older form: ``charts`` as task -> arm -> seed -> [(env_steps, return)] and
    ``expected`` as (task, arm) -> the paper's (value, lo, hi), drawn as flat lines across the
    arm's env steps. ``videos``: (task, arm, seed, MP4 path) of each recorded run's last video.
    The recording id is derived from the path, so rewriting a report does not scatter fresh ids.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not all(isinstance(c, svg.Chart) for c in charts.values()):
        charts = _legacy_charts(charts)  # type: ignore[arg-type]
    expected = expected or {}
    rec = rr.RecordingStream(
        app_id, recording_id=uuid.uuid5(uuid.NAMESPACE_URL, str(path.resolve())), send_properties=False
    )
    clips = [(video_entity(t, a, sd), f"{t} {a} seed {sd}", Path(p)) for t, a, sd, p in videos]
    rec.save(path, default_blueprint=blueprint(list(charts), [(e, n) for e, n, _ in clips]))
    try:
        for task, chart in charts.items():
            root = f"/{_part(task)}"
            x_end = max([float(np.max(np.asarray(s.x, dtype=float))) for a in chart.arms for s in a.seeds
                         if np.asarray(s.x).size] or [0.0])
            spans = []
            for i, arm in enumerate(chart.arms):
                colour = svg.ARM_COLOURS[i % len(svg.ARM_COLOURS)]
                span = _log_arm(rec, f"{root}/{_part(arm.name)}", arm, colour, x_end)
                if span is None:
                    continue
                spans.append(span)
                ref = expected.get((task, arm.name))
                if ref is not None:
                    for name, level, width in (("expected", ref[0], 1.5), ("expected_lo", ref[1], 0.75),
                                               ("expected_hi", ref[2], 0.75)):
                        label = f"{arm.name} paper" if name == "expected" else f"{arm.name} paper {name.split('_')[1]}"
                        _line(rec, f"{root}/{_part(arm.name)}/{name}", list(span), [level, level], rgb(colour), width, label)
            for off in chart.official:
                for k, (x, y) in enumerate(off.curves):
                    _line(rec, f"{root}/official/seed_{k}", x, y, OFFICIAL_RGB, 0.5, f"{off.label} seed {k}")
                gx, gy = svg.mean_curve([svg._finite(x, y) for x, y in off.curves])
                _line(rec, f"{root}/official/mean", gx, gy, OFFICIAL_MEAN_RGB, 2.0, f"{off.label} mean")
            span = (min([s[0] for s in spans] + [0.0]), max([s[1] for s in spans] + [chart.x_max or 0.0, 1.0]))
            _log_refs(rec, root, str(task), chart, span)
        for entity, _, clip in clips:
            _log_video(rec, entity, clip)
        rec.flush()
    finally:
        rec.disconnect()
    return path
