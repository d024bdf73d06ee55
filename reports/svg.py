"""Standalone SVG charts for the report, written by hand from our CSVs (no plotting library).

The charts must render anywhere a markdown viewer or a browser shows an image, stay small, and come
out byte-identical for identical data so reports diff cleanly. Three kinds:

- :func:`chart_svg`: one task's learning curves, every arm in one chart: every seed thin, the mean
  of the seeds the checks read bold with its 95% interval band, the official per-seed curves grey
  behind where they ship, and each check's reference where it applies (a marker with its band at
  the check's budget, a threshold line for an at-least gate, a vertical band and medians for a
  steps-to-threshold check). Diverged seeds are drawn to their end and marked with a cross. A
  mean's interval is a band over at least three evaluations, else error bars; every drawn series
  has a legend row; the legend, measured with :func:`text_width`, goes right of the plot where it
  fits and below it otherwise (the SVG grows), and reference labels go where the curves are not.
  A chart may hold the official curves alone (a task no run of ours reached yet).
- :func:`interval_estimates_svg`: rliable-style interval estimates (IQM, mean, optimality gap).
- :func:`performance_profile_svg`: the fraction of runs above each normalized score.

:func:`learning_curve_svg` is the older one-arm entry point, kept for its callers.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

import numpy as np
import scipy.stats
from numpy.typing import ArrayLike

from reports.stats import mean_curve

Series = tuple[str, ArrayLike, ArrayLike]

ARM_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3", "#8c8c8c")
SEED_COLOURS = ARM_COLOURS  # kept for callers of the one-arm chart
MEAN_COLOUR = "#111111"
REFERENCE_COLOUR = "#c44e52"
BAND_COLOUR = "#c44e52"
OFFICIAL_COLOUR = "#a0a0a0"
OFFICIAL_MEAN_COLOUR = "#6e6e6e"
THRESHOLD_COLOUR = "#b2182b"
DIVERGED_COLOUR = "#b2182b"
MIN_BAND_EVALS = 3
"""A mean's interval is drawn as a band only over at least this many evaluations; with fewer (a band
between two points is a wedge across the chart) it is drawn as error bars at each evaluation."""
COUNTED = ("ok", "diverged")
"""Run statuses whose seeds a check reads (a diverged one at its last finite evaluation)."""


# ----------------------------------------------------------------------------- numbers
def format_steps(x: float) -> str:
    """Env steps as people write them: 0, 500, 2.5k, 100k, 1M, 2.5M."""
    if not math.isfinite(x):
        return "nan"
    ax = abs(x)
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if ax >= scale:
            return f"{x / scale:.3g}{suffix}"
    return f"{x:.3g}"


def format_value(x: float) -> str:
    """Returns on the y axis: short, without scientific notation for the usual ranges."""
    if not math.isfinite(x):
        return "nan"
    if abs(x) >= 1e4:
        return format_steps(x)
    return f"{x:.4g}"


# Helvetica/Arial advance widths (1/1000 em) of ASCII 32..126, the metrics sans-serif falls back
# to in browsers and rsvg; TEXT_SAFETY covers wider faces (DejaVu Sans runs about 12% wider).
_WIDTHS = (278, 278, 355, 556, 556, 889, 667, 191, 333, 333, 389, 584, 278, 333, 278, 278, *(556,) * 10,
           278, 278, 584, 584, 584, 556, 1015, 667, 667, 722, 722, 667, 611, 778, 722, 278, 500, 667, 556, 833,
           722, 778, 667, 778, 722, 667, 611, 722, 667, 944, 667, 667, 611, 278, 278, 278, 469, 556, 333, 556,
           556, 500, 556, 556, 278, 556, 556, 222, 222, 500, 222, 833, 556, 556, 556, 556, 333, 500, 278, 556,
           500, 722, 500, 500, 500, 334, 260, 334, 584)
TEXT_SAFETY = 1.15


def text_width(text: str, size: float = 10.0) -> float:
    """Pixels ``text`` takes at ``size`` px in a sans-serif face (an upper estimate: legends and
    labels are laid out with it so that they stay inside the SVG)."""
    units = sum(_WIDTHS[ord(c) - 32] if 32 <= ord(c) <= 126 else 600 for c in text)
    return size * TEXT_SAFETY * units / 1000.0


def wrap_text(text: str, width: float, size: float = 10.0) -> list[str]:
    """``text`` in lines of at most ``width`` px, broken at spaces (a word longer than a line is cut
    with an ellipsis)."""
    lines: list[str] = []
    line = ""
    for word in text.split(" "):
        trial = f"{line} {word}" if line else word
        if text_width(trial, size) <= width or not line:
            line = trial
        else:
            lines.append(line)
            line = word
        while text_width(line, size) > width and len(line) > 1:
            cut = len(line)
            while cut > 1 and text_width(line[:cut] + "\u2026", size) > width:
                cut -= 1
            lines.append(line[:cut] + "\u2026")
            line = ""
            break
    if line:
        lines.append(line)
    return lines or [""]


def nice_ticks(lo: float, hi: float, count: int = 4) -> list[float]:
    """About `count` intervals of a round step (1, 2 or 5 times a power of ten) inside [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / max(count, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = min((m * power for m in (1, 2, 5, 10)), key=lambda s: abs(math.log(s / raw)))
    first = math.ceil(lo / step - 1e-9) * step
    ticks = []
    k = 0
    while first + k * step <= hi + 1e-9 * step:
        ticks.append(round(first + k * step, 12))
        k += 1
    return ticks


def _finite(xs: ArrayLike, ys: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(xs, dtype=float).ravel()
    y = np.asarray(ys, dtype=float).ravel()
    n = min(x.size, y.size)
    x, y = x[:n], y[:n]
    keep = np.isfinite(x) & np.isfinite(y)
    order = np.argsort(x[keep], kind="stable")
    return x[keep][order], y[keep][order]


def shade(colour: str, i: int, n: int) -> str:
    """The i-th of n seed shades of an arm's colour: mixed with white from 0% to 45%."""
    t = 0.45 * i / max(n - 1, 1)
    rgb = [int(colour[k:k + 2], 16) for k in (1, 3, 5)]
    return "#" + "".join(f"{round(c + (255 - c) * t):02x}" for c in rgb)


def mean_band(curves: Sequence[tuple[ArrayLike, ArrayLike, bool]], x_end: float | None = None,
              confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, mean, lo, hi) over seeds: a Student-t interval at each step every seed covers.

    Each curve is (env_steps, returns, carried): a carried curve (a diverged seed) keeps its last
    finite value to ``x_end``, as the checks count it, so one diverged seed neither cuts the mean
    short nor drops out of it. Seeds off a shared schedule are interpolated, never extrapolated.
    """
    cleaned = []
    for xs, ys, carried in curves:
        x, y = _finite(xs, ys)
        if x.size:
            if carried and x_end is not None and x_end > x[-1]:
                x, y = np.append(x, x_end), np.append(y, y[-1])
            cleaned.append((x, y))
    if not cleaned:
        empty = np.zeros(0)
        return empty, empty, empty, empty
    grid, m = mean_curve(cleaned)
    if not grid.size:
        return grid, m, m, m
    vals = np.array([np.interp(grid, x, y) for x, y in cleaned])
    n = vals.shape[0]
    if n < 2:
        return grid, m, m.copy(), m.copy()
    half = scipy.stats.t.ppf(0.5 + confidence / 2, n - 1) * vals.std(axis=0, ddof=1) / math.sqrt(n)
    return grid, m, m - half, m + half


# ----------------------------------------------------------------------------- chart content
@dataclass
class SeedCurve:
    seed: int | str
    x: ArrayLike
    y: ArrayLike
    status: str = "ok"
    """ok | diverged | failed | running: only ok and diverged seeds enter the mean (as in the checks)."""
    label: str = ""


@dataclass
class ArmCurves:
    name: str
    seeds: list[SeedCurve]
    mean: bool = True


@dataclass
class Official:
    """Published per-seed curves, drawn grey behind ours."""
    label: str
    curves: list[tuple[ArrayLike, ArrayLike]]
    source: str = ""


@dataclass
class PointRef:
    """A value or at-least check read at ``x`` (or the mean over ``x_start``..``x``): the expected
    value with its band, and ours with its interval."""
    check: str
    arm: str
    x: float
    value: float | None
    band: tuple[float, float] | None = None
    observed: tuple[float, float, float] | None = None
    x_start: float | None = None


@dataclass
class Threshold:
    """An at-least gate's threshold (or a steps check's return threshold): a horizontal line."""
    check: str
    arm: str
    y: float
    label: str


@dataclass
class StepsRef:
    """A steps-to-threshold check: the band of env steps (vertical), the paper's median and ours."""
    check: str
    arm: str
    band: tuple[float, float] | None
    paper: float | None
    ours: float | None
    censored: bool = False
    budget: float | None = None


@dataclass
class Chart:
    title: str
    arms: list[ArmCurves]
    official: list[Official] = field(default_factory=list)
    points: list[PointRef] = field(default_factory=list)
    thresholds: list[Threshold] = field(default_factory=list)
    steps: list[StepsRef] = field(default_factory=list)
    x_label: str = "env steps (frames)"
    y_label: str = "episode return"
    x_max: float | None = None
    """At least this much x range (the sweep's budget), so a run that stopped early shows how far."""
    width: int = 640
    height: int = 330
    legend: bool = True


# ----------------------------------------------------------------------------- frame
class _Frame:
    """Ranges, pixel transforms, axes and ticks of one plot area."""

    def __init__(self, x_rng, y_rng, left, top, plot_w, plot_h):
        (self.x_lo, self.x_hi), (self.y_lo, self.y_hi) = x_rng, y_rng
        self.left, self.top, self.w, self.h = left, top, plot_w, plot_h

    def px(self, x: float) -> float:
        return self.left + (x - self.x_lo) / (self.x_hi - self.x_lo) * self.w

    def py(self, y: float) -> float:
        return self.top + (1.0 - (y - self.y_lo) / (self.y_hi - self.y_lo)) * self.h

    def points(self, x, y) -> str:
        return " ".join(f"{self.px(a):.1f},{self.py(b):.1f}" for a, b in zip(x, y))

    def axes(self, x_label: str, y_label: str, x_fmt=format_steps, y_fmt=format_value) -> list[str]:
        L, T, W, H = self.left, self.top, self.w, self.h
        out = [f'<path class="axes" d="M{L:.1f},{T:.1f} V{T + H:.1f} H{L + W:.1f}" stroke="#333" fill="none" stroke-width="1"/>']
        for t in nice_ticks(self.x_lo, self.x_hi, count=3 if W < 300 else 5):
            x = self.px(t)
            out.append(f'<line x1="{x:.1f}" y1="{T + H:.1f}" x2="{x:.1f}" y2="{T + H + 3:.1f}" stroke="#333"/>')
            out.append(f'<text class="xtick" x="{x:.1f}" y="{T + H + 12:.1f}" text-anchor="middle">{x_fmt(t)}</text>')
        for t in nice_ticks(self.y_lo, self.y_hi, count=4 if H < 150 else 5):
            y = self.py(t)
            out.append(f'<line x1="{L - 3:.1f}" y1="{y:.1f}" x2="{L:.1f}" y2="{y:.1f}" stroke="#333"/>')
            out.append(f'<line class="grid" x1="{L:.1f}" y1="{y:.1f}" x2="{L + W:.1f}" y2="{y:.1f}" stroke="#eee"/>')
            out.append(f'<text class="ytick" x="{L - 5:.1f}" y="{y + 3:.1f}" text-anchor="end">{y_fmt(t)}</text>')
        out.append(f'<text class="xlabel" x="{L + W / 2:.1f}" y="{T + H + 25:.1f}" text-anchor="middle" fill="#333">'
                   f'{escape(x_label)}</text>')
        cx, cy = L - 36, T + H / 2
        out.append(f'<text class="ylabel" x="{cx:.1f}" y="{cy:.1f}" text-anchor="middle" fill="#333" '
                   f'transform="rotate(-90 {cx:.1f} {cy:.1f})">{escape(y_label)}</text>')
        return out


class _Occupied:
    """Pixels the curves pass through (sampled every few px along each drawn line) and boxes
    already taken by labels: where a label may go without sitting on the data."""

    STEP = 3.0

    def __init__(self) -> None:
        self.points: list[tuple[float, float]] = []
        self.boxes: list[tuple[float, float, float, float]] = []

    def add_line(self, f: "_Frame", x: np.ndarray, y: np.ndarray) -> None:
        px = [f.px(v) for v in x]
        py = [f.py(v) for v in y]
        for i in range(len(px)):
            self.points.append((px[i], py[i]))
            if i + 1 < len(px):
                n = int(math.hypot(px[i + 1] - px[i], py[i + 1] - py[i]) // self.STEP)
                for k in range(1, n):
                    t = k / n
                    self.points.append((px[i] + t * (px[i + 1] - px[i]), py[i] + t * (py[i + 1] - py[i])))

    def cost(self, box: tuple[float, float, float, float]) -> int:
        x0, y0, x1, y1 = box
        hits = sum(1 for x, y in self.points if x0 <= x <= x1 and y0 <= y <= y1)
        return hits + 1000 * sum(1 for b in self.boxes if b[0] < x1 and x0 < b[2] and b[1] < y1 and y0 < b[3])

    def place(self, candidates: list[tuple[float, float, str]], width: float, size: float,
              bounds: tuple[float, float, float, float]) -> tuple[float, float, str]:
        """The first of ``candidates`` (x, baseline y, anchor) whose box covers the fewest curve
        points and no other label, inside ``bounds``; its box is then taken."""
        best, best_cost = candidates[0], None
        for x, y, anchor in candidates:
            x0 = x - width if anchor == "end" else x - width / 2 if anchor == "middle" else x
            box = (x0, y - size, x0 + width, y + 2)
            outside = box[0] < bounds[0] - 0.5 or box[2] > bounds[2] + 0.5 or box[1] < bounds[1] - 0.5 or \
                box[3] > bounds[3] + 0.5
            c = self.cost(box) + (10_000 if outside else 0)
            if best_cost is None or c < best_cost:
                best, best_cost = (x, y, anchor), c
        x, y, anchor = best
        x0 = x - width if anchor == "end" else x - width / 2 if anchor == "middle" else x
        self.boxes.append((x0, y - size, x0 + width, y + 2))
        return best


def _range(values: list[float], lo_floor: float | None = None) -> tuple[float, float]:
    """[lo, hi] covering ``values`` with 5% padding; one value or all equal get a visible span."""
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return (0.0, 1.0)
    lo, hi = min(vals), max(vals)
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        half = max(1.0, 0.1 * abs(hi))
        lo, hi = lo - half, hi + half
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    if lo_floor is not None:
        lo = max(lo, lo_floor) if min(vals) >= lo_floor else lo
    return lo, hi


def _uid(*parts: object) -> str:
    return "c" + hashlib.sha1(repr(parts).encode()).hexdigest()[:10]


def _open_svg(width: int, height: int, title: str) -> list[str]:
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="10">',
           f'<rect x="0" y="0" width="{width}" height="{height}" fill="white"/>']
    if title:
        out.append(f'<title>{escape(title)}</title>')
        out.append(f'<text class="title" x="{width / 2:.1f}" y="14" text-anchor="middle" font-size="12">{escape(title)}</text>')
    return out


# ----------------------------------------------------------------------------- the learning chart
def _prepared(chart: Chart):
    """Per arm: (colour, seeds as finite arrays, mean band) and the data's x end."""
    x_end = max([float(np.max(np.asarray(s.x, dtype=float))) for a in chart.arms for s in a.seeds
                 if np.asarray(s.x).size and np.isfinite(np.asarray(s.x, dtype=float)).any()] or [0.0])
    arms = []
    for i, arm in enumerate(chart.arms):
        colour = ARM_COLOURS[i % len(ARM_COLOURS)]
        seeds = [(s, *_finite(s.x, s.y)) for s in arm.seeds]
        counted = [(x, y, s.status == "diverged") for s, x, y in seeds if s.status in COUNTED]
        band = mean_band(counted, x_end) if arm.mean and len(counted) > 1 else None
        arms.append((arm, colour, seeds, band))
    return arms, x_end


def _ranges(chart: Chart, arms, x_end: float) -> tuple[tuple[float, float], tuple[float, float]]:
    xs = [0.0, x_end, chart.x_max or 0.0]
    xs += [p.x for p in chart.points] + [v for s in chart.steps for v in (s.band or ()) + (s.paper, s.ours)
                                         if v is not None and math.isfinite(v)]
    x_lo, x_hi = min(xs), max(xs)
    if x_hi <= x_lo:
        x_hi = x_lo + 1.0
    if chart.points:  # room for the markers drawn beside a check's budget, one per arm
        x_hi += (0.03 + 0.015 * len(chart.arms)) * (x_hi - x_lo)
    ys: list[float] = []
    bars: list[float] = []
    for _, _, seeds, band in arms:
        ys += [float(v) for _, _, y in seeds for v in y]
        if band is not None and band[0].size:
            if band[0].size >= MIN_BAND_EVALS:
                ys += [float(band[2].min()), float(band[3].max())]
            else:  # error bars: shown up to a quarter of the data's span beyond it, clipped there
                bars += [float(band[2].min()), float(band[3].max())]
    for off in chart.official:
        for x, y in off.curves:
            xa, ya = _finite(x, y)
            ys += [float(v) for v in ya[(xa >= x_lo) & (xa <= x_hi)]]
    for p in chart.points:
        ys += [v for v in (p.value, *(p.band or ()), *(p.observed or ())) if v is not None]
    ys += [t.y for t in chart.thresholds]
    finite = [v for v in ys if math.isfinite(v)]
    if bars and finite:
        lo, hi = min(finite), max(finite)
        reach = 0.25 * max(hi - lo, 1e-9)
        ys += [max(min(bars), lo - reach), min(max(bars), hi + reach)]
    return (x_lo, x_hi), _range(ys)


def _draw_official(f: _Frame, chart: Chart) -> list[str]:
    out = []
    for off in chart.official:
        curves = [_finite(x, y) for x, y in off.curves]
        for x, y in curves:
            if x.size > 1:
                out.append(f'<polyline class="official" points="{f.points(x, y)}" fill="none" stroke="{OFFICIAL_COLOUR}" '
                           f'stroke-width="0.7" stroke-opacity="0.7"><title>{escape(off.label)} ({escape(off.source)})</title></polyline>')
        gx, gy = mean_curve(curves)
        if gx.size > 1:
            out.append(f'<polyline class="official-mean" points="{f.points(gx, gy)}" fill="none" '
                       f'stroke="{OFFICIAL_MEAN_COLOUR}" stroke-width="1.6" stroke-dasharray="5 2">'
                       f'<title>{escape(off.label)}: mean</title></polyline>')
    return out


def _draw_arm(f: _Frame, arm: ArmCurves, colour: str, seeds, band, x_end: float) -> list[str]:
    out = []
    if band is not None and band[0].size >= MIN_BAND_EVALS:
        x, _, lo, hi = band
        poly = f.points(np.concatenate([x, x[::-1]]), np.concatenate([hi, lo[::-1]]))
        out.append(f'<polygon class="mean-band" points="{poly}" fill="{colour}" fill-opacity="0.18" stroke="none">'
                   f'<title>{escape(arm.name)}: 95% interval of the mean</title></polygon>')
    elif band is not None and band[0].size:
        for x, m, lo, hi in zip(*band):
            if not (lo < hi):
                continue
            px = f.px(x)
            out.append(f'<path class="mean-errorbar" d="M{px:.1f},{f.py(hi):.1f} V{f.py(lo):.1f} M{px - 4:.1f},'
                       f'{f.py(hi):.1f} H{px + 4:.1f} M{px - 4:.1f},{f.py(lo):.1f} H{px + 4:.1f}" stroke="{colour}" '
                       f'stroke-width="1.4" fill="none"><title>{escape(arm.name)}: 95% interval of the mean at '
                       f'{format_steps(x)}: [{format_value(lo)}, {format_value(hi)}]</title></path>')
    for i, (s, x, y) in enumerate(seeds):
        if not x.size:
            continue
        c = shade(colour, i, len(seeds))
        label = escape(s.label or f"{arm.name} seed {s.seed}" + ("" if s.status == "ok" else f" ({s.status})"))
        dash = "" if s.status in COUNTED else ' stroke-dasharray="2 2"'
        if x.size == 1:
            out.append(f'<circle class="seed" cx="{f.px(x[0]):.1f}" cy="{f.py(y[0]):.1f}" r="2.5" fill="{c}">'
                       f'<title>{label}</title></circle>')
        else:
            out.append(f'<polyline class="seed" points="{f.points(x, y)}" fill="none" stroke="{c}" '
                       f'stroke-width="0.9" stroke-opacity="0.85"{dash}><title>{label}</title></polyline>')
        if s.status == "diverged":
            cx, cy = f.px(x[-1]), f.py(y[-1])
            if x_end > x[-1]:
                out.append(f'<line class="carried" x1="{cx:.1f}" y1="{cy:.1f}" x2="{f.px(x_end):.1f}" y2="{cy:.1f}" '
                           f'stroke="{c}" stroke-width="0.8" stroke-dasharray="1 2"/>')
            out.append(f'<path class="diverged" d="M{cx - 4:.1f},{cy - 4:.1f} L{cx + 4:.1f},{cy + 4:.1f} '
                       f'M{cx - 4:.1f},{cy + 4:.1f} L{cx + 4:.1f},{cy - 4:.1f}" stroke="{DIVERGED_COLOUR}" stroke-width="1.8">'
                       f'<title>{label} at {format_steps(x[-1])} env steps</title></path>')
    if band is not None and band[0].size:
        x, m = band[0], band[1]
        n = sum(1 for s, _, _ in seeds if s.status in COUNTED)
        if x.size == 1:
            out.append(f'<circle class="mean" cx="{f.px(x[0]):.1f}" cy="{f.py(m[0]):.1f}" r="3.5" fill="{colour}"/>')
        else:
            out.append(f'<polyline class="mean" points="{f.points(x, m)}" fill="none" stroke="{colour}" '
                       f'stroke-width="2.4"><title>{escape(arm.name)}: mean of {n} seeds</title></polyline>')
    return out


def _draw_refs(f: _Frame, chart: Chart, colours: Mapping[str, str], occ: "_Occupied | None" = None) -> list[str]:
    """Each check's reference where it applies, over the data; labels where the curves are not."""
    occ = occ if occ is not None else _Occupied()
    return _draw_steps(f, chart, colours, occ) + _draw_thresholds(f, chart, occ) + _draw_points(f, chart, colours)


LABEL_SIZE = 9.0


def _draw_steps(f: _Frame, chart: Chart, colours: Mapping[str, str], occ: "_Occupied") -> list[str]:
    """Steps to threshold: the band of env steps (vertical), the paper's and our medians."""
    out = []
    bottom = f.top + f.h
    for s in chart.steps:
        c = colours.get(s.arm, MEAN_COLOUR)
        if s.band is not None and all(math.isfinite(v) for v in s.band):
            x0, x1 = f.px(max(min(s.band), f.x_lo)), f.px(min(max(s.band), f.x_hi))
            out.append(f'<rect class="xband" x="{x0:.1f}" y="{f.top:.1f}" width="{max(x1 - x0, 1.0):.1f}" height="{f.h:.1f}" '
                       f'fill="{c}" fill-opacity="0.10" stroke="{c}" stroke-opacity="0.4" stroke-dasharray="3 2">'
                       f'<title>{escape(s.check)}: band of env steps [{format_steps(min(s.band))}, '
                       f'{format_steps(max(s.band))}]</title></rect>')
        for cls, x, stroke, dash, what in (("xmark paper", s.paper, "#222", "4 2", "the paper's median"),
                                           ("xmark ours", s.ours, c, "1.5 1.5" if s.censored else "", "our median")):
            if x is None or not math.isfinite(x):
                continue
            xx = f.px(min(x, f.x_hi))
            shown = f">{format_steps(s.budget or x)}" if cls.endswith("ours") and s.censored else format_steps(x)
            dash_attr = f' stroke-dasharray="{dash}"' if dash else ""
            out.append(f'<line class="{cls}" x1="{xx:.1f}" y1="{f.top:.1f}" x2="{xx:.1f}" y2="{bottom:.1f}" stroke="{stroke}" '
                       f'stroke-width="1.4"{dash_attr}><title>{escape(s.check)}: {what} {shown}</title></line>')
            text = f"{'paper' if cls.endswith('paper') else 'ours'} {shown}"
            w = text_width(text, LABEL_SIZE)
            tops = (f.top + 10, f.top + 20, f.top + 30)
            bottoms = (bottom - 4, bottom - 14, bottom - 24)
            cands = [(xx + 2, y, "start") for y in tops + bottoms] + [(xx - 2, y, "end") for y in tops + bottoms]
            tx, ty, anchor = occ.place(cands, w, LABEL_SIZE, (f.left, f.top, f.left + f.w, bottom))
            out.append(f'<text class="xmark-label" x="{tx:.1f}" y="{ty:.1f}" text-anchor="{anchor}" fill="{stroke}" '
                       f'font-size="9">{text}</text>')
    return out


def _draw_thresholds(f: _Frame, chart: Chart, occ: "_Occupied") -> list[str]:
    """At-least thresholds (and steps checks' return thresholds) across the plot, one line a level."""
    out = []
    merged: dict[float, list[Threshold]] = {}
    for t in chart.thresholds:
        merged.setdefault(t.y, []).append(t)
    for level, same in merged.items():
        checks = ", ".join(t.check for t in same)
        t = Threshold(checks, same[0].arm, level, same[0].label.split(" (")[0] + f" ({checks})")
        y = f.py(t.y)
        out.append(f'<line class="threshold" x1="{f.left:.1f}" y1="{y:.1f}" x2="{f.left + f.w:.1f}" y2="{y:.1f}" '
                   f'stroke="{THRESHOLD_COLOUR}" stroke-width="1.3" stroke-dasharray="6 3">'
                   f'<title>{escape(t.check)}: {escape(t.label)}</title></line>')
        w = text_width(t.label, LABEL_SIZE)
        right, left, mid = f.left + f.w - 2, f.left + 2, f.left + f.w / 2
        cands = [(right, y - 3, "end"), (right, y + 10, "end"), (left, y - 3, "start"), (left, y + 10, "start"),
                 (mid, y - 3, "middle"), (mid, y + 10, "middle")]
        tx, ty, anchor = occ.place(cands, w, LABEL_SIZE, (f.left, f.top, f.left + f.w, f.top + f.h))
        out.append(f'<text class="threshold-label" x="{tx:.1f}" y="{ty:.1f}" text-anchor="{anchor}" '
                   f'fill="{THRESHOLD_COLOUR}" font-size="9">{escape(t.label)}</text>')
    return out


def _draw_points(f: _Frame, chart: Chart, colours: Mapping[str, str]) -> list[str]:
    """Value checks at their budget: the expected value (a diamond), its band, ours beside it."""
    out = []
    for p in chart.points:
        c = colours.get(p.arm, MEAN_COLOUR)
        x = f.px(p.x)
        if p.x_start is not None:
            y = f.py(p.value) if p.value is not None else None
            if y is not None:
                out.append(f'<line class="ref-window" x1="{f.px(p.x_start):.1f}" y1="{y:.1f}" x2="{x:.1f}" y2="{y:.1f}" '
                           f'stroke="#222" stroke-width="1.2"/>')
        if p.band is not None and all(math.isfinite(v) for v in p.band):
            top, bot = f.py(max(p.band)), f.py(min(p.band))
            out.append(f'<rect class="ref-band" x="{x - 5:.1f}" y="{top:.1f}" width="10" height="{max(bot - top, 1.0):.1f}" '
                       f'fill="{c}" fill-opacity="0.25" stroke="{c}" stroke-width="0.8">'
                       f'<title>{escape(p.check)}: band [{format_value(min(p.band))}, {format_value(max(p.band))}]</title></rect>')
        if p.value is not None and math.isfinite(p.value):
            y = f.py(p.value)
            out.append(f'<path class="reference" d="M{x:.1f},{y - 5:.1f} L{x + 5:.1f},{y:.1f} L{x:.1f},{y + 5:.1f} '
                       f'L{x - 5:.1f},{y:.1f} Z" fill="white" stroke="#222" stroke-width="1.3">'
                       f'<title>{escape(p.check)}: expected {format_value(p.value)}</title></path>')
        if p.observed is not None and all(v is not None and math.isfinite(v) for v in p.observed):
            v, lo, hi = p.observed
            ox = x + 9 + 6 * list(colours).index(p.arm) if p.arm in colours else x + 9  # arms side by side
            out.append(f'<g class="observed"><line x1="{ox:.1f}" y1="{f.py(lo):.1f}" x2="{ox:.1f}" y2="{f.py(hi):.1f}" '
                       f'stroke="{c}" stroke-width="2"/><circle cx="{ox:.1f}" cy="{f.py(v):.1f}" r="2.8" fill="{c}"/>'
                       f'<title>{escape(p.check)}: ours {format_value(v)} [{format_value(lo)}, {format_value(hi)}]</title></g>')
    return out


LEGEND_LINE = 12.0
LEGEND_SIZE = 10.0
SEED_SIZE = 9.0
SWATCH = 20.0
"""The swatch's column: a row's text starts this far right of its x."""


@dataclass
class _Row:
    """One legend line: a swatch (an SVG fragment with {x}, {y}, {x2}) and its text, or a line of
    seed numbers (``seeds``: (text, colour, seed) each, in their shades)."""
    swatch: str
    text: str = ""
    cls: str = "legend-label"
    seeds: list[tuple[str, str, str]] = field(default_factory=list)
    lead: str = ""

    def width(self) -> float:
        if self.seeds:
            words = [self.lead.strip()] if self.lead else []
            return SWATCH + text_width(" ".join(words + [t for t, _, _ in self.seeds]), SEED_SIZE)
        return SWATCH + text_width(self.text, LEGEND_SIZE)


def _legend_rows(chart: Chart, arms, width: float) -> list[_Row]:
    """Every drawn series and mark, in ``width`` px a row (long texts wrapped at spaces, seed
    numbers wrapped onto as many rows as they need): one block per arm (its mean and interval, its
    seeds by number in their shades, diverged ones marked), the official curves and their mean,
    then the reference marks present."""
    rows: list[_Row] = []
    text_w = max(width - SWATCH, 40.0)

    def add(swatch: str, text: str, cls: str = "legend-label") -> None:
        for i, line in enumerate(wrap_text(text, text_w, LEGEND_SIZE)):
            rows.append(_Row(swatch if i == 0 else "", line, cls))

    for arm, colour, seeds, band in arms:
        n = sum(1 for s, _, _ in seeds if s.status in COUNTED)
        if band is not None:
            bars = band[0].size < MIN_BAND_EVALS
            mean_txt = f"{arm.name}: mean of {n} seeds, 95% CI" + (" (bars)" if bars else "")
        else:
            mean_txt = arm.name
        add(f'<line x1="{{x}}" y1="{{y}}" x2="{{x2}}" y2="{{y}}" stroke="{colour}" stroke-width="2.4"/>', mean_txt)
        tokens = []
        for j, (s, _, _) in enumerate(seeds):
            mark = "" if s.status == "ok" else ("\u2020" if s.status == "diverged" else "*")
            tokens.append((f"{s.label or s.seed}{mark}", shade(colour, j, len(seeds)), str(s.seed)))
        line: list[tuple[str, str, str]] = []
        first = True
        for tok in tokens:
            if line and _Row("", seeds=line + [tok], lead="seeds " if first else "").width() > width:
                rows.append(_Row("", seeds=line, lead="seeds " if first else "", cls="legend-seeds"))
                first, line = False, []
            line.append(tok)
        if line:
            rows.append(_Row("", seeds=line, lead="seeds " if first else "", cls="legend-seeds"))
    if any(s.status == "diverged" for _, _, seeds, _ in arms for s, _, _ in seeds):
        add(f'<path d="M{{x}},{{y}} m4,-4 l8,8 m0,-8 l-8,8" stroke="{DIVERGED_COLOUR}" stroke-width="1.6"/>',
            "\u2020 diverged: counted at its last value")
    if any(s.status not in COUNTED for _, _, seeds, _ in arms for s, _, _ in seeds):
        add('<line x1="{x}" y1="{y}" x2="{x2}" y2="{y}" stroke="#777" stroke-dasharray="2 2"/>', "* not read by the checks")
    for off in chart.official:
        add(f'<line x1="{{x}}" y1="{{y}}" x2="{{x2}}" y2="{{y}}" stroke="{OFFICIAL_COLOUR}" stroke-width="1"/>', off.label,
            "legend-label legend-official")
        if len(off.curves) > 1 and any(np.asarray(x).size > 1 for x, _ in off.curves):
            add(f'<line x1="{{x}}" y1="{{y}}" x2="{{x2}}" y2="{{y}}" stroke="{OFFICIAL_MEAN_COLOUR}" stroke-width="1.6" '
                f'stroke-dasharray="5 2"/>', f"{off.label.split(',')[0]}: mean", "legend-label legend-official-mean")
    if any(p.value is not None for p in chart.points):
        window = any(p.x_start is not None for p in chart.points)
        add('<path d="M{x},{y} m8,-5 l5,5 l-5,5 l-5,-5 z" fill="white" stroke="#222"/>',
            "expected at a check's budget, band" + ("; a line: over its window" if window else ""))
    if any(p.observed for p in chart.points):
        add('<g transform="translate({x},{y})"><line x1="8" y1="-5" x2="8" y2="5" stroke="#444" stroke-width="2"/>'
            '<circle cx="8" cy="0" r="2.5" fill="#444"/></g>', "ours, 95% interval")
    if chart.thresholds:
        add(f'<line x1="{{x}}" y1="{{y}}" x2="{{x2}}" y2="{{y}}" stroke="{THRESHOLD_COLOUR}" stroke-dasharray="6 3"/>',
            "threshold: at-least gate, steps check")
    if chart.steps:
        add('<rect x="{x}" y="{y}" width="16" height="7" transform="translate(0,-3.5)" fill="#888" fill-opacity="0.2"/>',
            "steps band; paper / our median")
    return rows


def _legend(rows: list[_Row], x0: float, y0: float, columns: int = 1, col_w: float = 0.0) -> list[str]:
    """The rows, top to bottom in ``columns`` columns ``col_w`` px apart (an arm's block kept whole
    where it can be)."""
    out = ['<g class="legend">']
    per_col = math.ceil(len(rows) / max(columns, 1))
    for i, r in enumerate(rows):
        x = x0 + (i // per_col) * col_w
        y = y0 + (i % per_col) * LEGEND_LINE
        if r.swatch:
            out.append(r.swatch.format(x=f"{x:.1f}", y=f"{y - 3:.1f}", x2=f"{x + 16:.1f}"))
        if r.seeds:
            parts = [f'<tspan class="legend-seed" fill="{c}" data-seed="{escape(seed)}">{escape(t)}</tspan>'
                     for t, c, seed in r.seeds]
            out.append(f'<text x="{x + SWATCH:.1f}" y="{y:.1f}" font-size="9">{r.lead}{" ".join(parts)}</text>')
        else:
            out.append(f'<text class="{r.cls}" x="{x + SWATCH:.1f}" y="{y:.1f}">{escape(r.text)}</text>')
    out.append("</g>")
    return out


RIGHT_LEGEND = 200.0
"""Width of the legend column right of the plot, where every row fits in it."""


def _legend_layout(chart: Chart, arms, top: float) -> tuple[str, list[_Row], int, float, float]:
    """("right" | "below" | "none", rows, columns, column width, legend height)."""
    if not chart.legend:
        return "none", [], 1, 0.0, 0.0
    if chart.width >= 480:
        rows = _legend_rows(chart, arms, RIGHT_LEGEND - 14)
        unwrapped = [r for r in _legend_rows(chart, arms, 10_000) if not r.seeds]
        fits = len([r for r in rows if not r.seeds]) == len(unwrapped) and all(r.width() <= RIGHT_LEGEND - 14
                                                                               for r in rows)
        if fits and LEGEND_LINE * len(rows) <= chart.height - top - 20:
            return "right", rows, 1, 0.0, LEGEND_LINE * len(rows)
    avail = chart.width - 20.0
    rows = _legend_rows(chart, arms, avail)
    col_w = max((r.width() for r in rows), default=0.0) + 14.0
    columns = max(1, min(len(rows), int((avail + 14.0) // col_w))) if col_w > 0 else 1
    per_col = math.ceil(len(rows) / columns) if rows else 0
    return "below", rows, columns, col_w, LEGEND_LINE * per_col + 8.0


def chart_svg(chart: Chart) -> str:
    """One task's learning curves: see the module docstring for what is drawn. The legend goes
    right of the plot where every row fits there (measured with :func:`text_width`), else below
    it in as many columns as fit, the SVG growing by its height: nothing is drawn past the edges."""
    arms, x_end = _prepared(chart)
    x_rng, y_rng = _ranges(chart, arms, x_end)
    top = 22.0 if chart.title else 10.0
    left, bottom = 58.0, 34.0
    where, rows, columns, col_w, legend_h = _legend_layout(chart, arms, top)
    right = RIGHT_LEGEND if where == "right" else 10.0
    below = legend_h if where == "below" else 0.0
    height = chart.height + below
    f = _Frame(x_rng, y_rng, left, top, chart.width - left - right, chart.height - top - bottom)
    uid = _uid(chart.title, [(a.name, [(s.seed, len(np.asarray(s.x))) for s in a.seeds]) for a in chart.arms], x_rng, y_rng)
    out = _open_svg(chart.width, int(math.ceil(height)), chart.title)
    out.append(f'<defs><clipPath id="{uid}"><rect x="{f.left:.1f}" y="{f.top:.1f}" width="{f.w:.1f}" height="{f.h:.1f}"/>'
               '</clipPath></defs>')
    out += f.axes(chart.x_label, chart.y_label)
    if not chart.official and not any(x.size for _, _, seeds, _ in arms for _, x, _ in seeds):
        out.append(f'<text class="empty" x="{f.left + f.w / 2:.1f}" y="{f.top + f.h / 2:.1f}" text-anchor="middle" '
                   'fill="#888">no evaluations yet</text>')
    occ = _Occupied()
    for off in chart.official:
        curves = [_finite(x, y) for x, y in off.curves]
        for x, y in curves:
            occ.add_line(f, x, y)
    for _, _, seeds, band in arms:
        for _, x, y in seeds:
            occ.add_line(f, x, y)
        if band is not None and band[0].size:
            occ.add_line(f, band[0], band[1])
    out.append(f'<g class="data" clip-path="url(#{uid})">')
    out += _draw_official(f, chart)
    colours = {}
    for arm, colour, seeds, band in arms:
        colours[arm.name] = colour
        out += _draw_arm(f, arm, colour, seeds, band, x_end)
    out.append("</g>")
    out += _draw_refs(f, chart, colours, occ)
    if where == "right":
        out += _legend(rows, chart.width - right + 10, top + 8)
    elif where == "below":
        out += _legend(rows, 10.0, chart.height + 4, columns, col_w)
    out.append("</svg>")
    return "\n".join(out) + "\n"


def learning_curve_svg(
    series: Sequence[Series],
    reference: float | None = None,
    band: tuple[float, float] | None = None,
    title: str = "",
    width: int = 320,
    height: int = 180,
    mean: bool | tuple[ArrayLike, ArrayLike] = True,
) -> str:
    """One arm: a thin line per seed, a bold mean, the paper's value dashed across, its band shaded.

    `series` holds (label, env_steps, returns) per seed. `mean` is True to draw the mean over seeds,
    False for none, or an explicit (env_steps, returns) pair. Kept for its callers: the report
    draws :func:`chart_svg`, which places each reference at its check's budget.
    """
    curves = [(str(label), *_finite(xs, ys)) for label, xs, ys in series]
    if mean is True:
        mean_xy = mean_curve([(x, y) for _, x, y in curves]) if len(curves) > 1 else None
    elif mean is False or mean is None:
        mean_xy = None
    else:
        mean_xy = _finite(*mean)
    xs = [0.0] + [float(v) for _, x, _ in curves for v in x] + ([float(v) for v in mean_xy[0]] if mean_xy else [])
    ys = [float(v) for _, _, y in curves for v in y] + ([float(v) for v in mean_xy[1]] if mean_xy else [])
    ys += [v for v in ([reference] if reference is not None else []) + list(band or ()) if math.isfinite(v)]
    x_lo, x_hi = min(xs), max(xs)
    f = _Frame((x_lo, x_hi if x_hi > x_lo else x_lo + 1.0), _range(ys), 50.0, 20.0 if title else 8.0,
               width - 58.0, height - (20.0 if title else 8.0) - 32.0)
    out = _open_svg(width, height, title)
    if band is not None and all(math.isfinite(v) for v in band):
        top, bot = f.py(max(band)), f.py(min(band))
        out.append(f'<rect class="band" x="{f.left:.1f}" y="{top:.1f}" width="{f.w:.1f}" height="{bot - top:.1f}" '
                   f'fill="{BAND_COLOUR}" fill-opacity="0.12"/>')
    out += f.axes("env steps (frames)", "return")
    for i, (label, x, y) in enumerate(curves):
        if x.size:
            out.append(f'<polyline class="seed" points="{f.points(x, y)}" fill="none" stroke="{SEED_COLOURS[i % 8]}" '
                       f'stroke-width="0.8" stroke-opacity="0.7"><title>{escape(label)}</title></polyline>')
    if mean_xy is not None and mean_xy[0].size:
        out.append(f'<polyline class="mean" points="{f.points(*mean_xy)}" fill="none" stroke="{MEAN_COLOUR}" '
                   'stroke-width="1.8"><title>mean</title></polyline>')
    if reference is not None and math.isfinite(reference):
        y = f.py(reference)
        out.append(f'<line class="reference" x1="{f.left:.1f}" y1="{y:.1f}" x2="{f.left + f.w:.1f}" y2="{y:.1f}" '
                   f'stroke="{REFERENCE_COLOUR}" stroke-width="1.2" stroke-dasharray="4 3">'
                   f"<title>{escape(f'paper: {format_value(reference)}')}</title></line>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- aggregate figures
AGGREGATE_METRICS = ("IQM", "mean", "optimality gap")


def interval_estimates_svg(estimates: Mapping[str, Mapping[str, tuple[float, float, float]]], title: str = "",
                           metrics: Sequence[str] = AGGREGATE_METRICS, width: int = 640) -> str:
    """rliable's interval-estimate plot: one panel per metric, one row per arm, the point and its
    95% stratified-bootstrap interval; 1 (the paper's value) marked on the score panels."""
    arms = list(estimates)
    row_h, top, left = 22.0, 26.0 if title else 10.0, 110.0
    height = int(top + row_h * max(len(arms), 1) + 40)
    panel_w = (width - left - 10) / len(metrics)
    out = _open_svg(width, height, title)
    for k, metric in enumerate(metrics):
        vals = [v for a in arms for v in estimates[a].get(metric, ()) if v is not None and math.isfinite(v)]
        lo, hi = _range(vals + ([1.0] if metric != "optimality gap" else [0.0]))
        x0 = left + k * panel_w + 6
        f = _Frame((lo, hi), (0.0, 1.0), x0, top, panel_w - 14, row_h * max(len(arms), 1))
        out.append(f'<g class="panel" data-metric="{escape(metric)}">')
        out.append(f'<rect x="{f.left:.1f}" y="{f.top:.1f}" width="{f.w:.1f}" height="{f.h:.1f}" fill="#fafafa" stroke="#ccc"/>')
        for t in nice_ticks(lo, hi, count=3):
            x = f.px(t)
            out.append(f'<text class="xtick" x="{x:.1f}" y="{f.top + f.h + 12:.1f}" text-anchor="middle">{t:g}</text>')
        ref = 1.0 if metric != "optimality gap" else 0.0
        if lo <= ref <= hi:
            out.append(f'<line class="paper-line" x1="{f.px(ref):.1f}" y1="{f.top:.1f}" x2="{f.px(ref):.1f}" '
                       f'y2="{f.top + f.h:.1f}" stroke="#222" stroke-dasharray="3 2"/>')
        out.append(f'<text class="xlabel" x="{f.left + f.w / 2:.1f}" y="{f.top + f.h + 26:.1f}" text-anchor="middle">'
                   f'{escape(metric)}</text>')
        for i, arm in enumerate(arms):
            est = estimates[arm].get(metric)
            y = f.top + row_h * (i + 0.5)
            colour = ARM_COLOURS[i % len(ARM_COLOURS)]
            if est is None or not all(v is not None and math.isfinite(v) for v in est):
                continue
            p, a, b = est
            out.append(f'<rect class="ci" x="{f.px(a):.1f}" y="{y - 6:.1f}" width="{max(f.px(b) - f.px(a), 1.0):.1f}" '
                       f'height="12" fill="{colour}" fill-opacity="0.45"><title>{escape(arm)} {escape(metric)}: '
                       f'{p:.3g} [{a:.3g}, {b:.3g}]</title></rect>')
            out.append(f'<line class="point" x1="{f.px(p):.1f}" y1="{y - 7:.1f}" x2="{f.px(p):.1f}" y2="{y + 7:.1f}" '
                       f'stroke="{colour}" stroke-width="2.5"/>')
        out.append("</g>")
    for i, arm in enumerate(arms):  # cut to the label column, the whole name in its tooltip
        shown = wrap_text(arm, left - 8)[0] if text_width(arm) > left - 8 else arm
        shown = shown if shown == arm or shown.endswith("\u2026") else shown + "\u2026"
        out.append(f'<text class="arm-label" x="{left - 4:.1f}" y="{top + row_h * (i + 0.5) + 3:.1f}" text-anchor="end">'
                   f'{escape(shown)}<title>{escape(arm)}</title></text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def performance_profile_svg(profiles: Mapping[str, tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike]],
                            title: str = "", width: int = 640, height: int = 300) -> str:
    """The fraction of runs whose normalized score exceeds tau, per arm, with its bootstrap band."""
    taus = [float(v) for t, *_ in profiles.values() for v in np.asarray(t, dtype=float)]
    x_rng = (min(taus, default=0.0), max(taus, default=2.0))
    f = _Frame(x_rng if x_rng[1] > x_rng[0] else (0.0, 2.0), (0.0, 1.05), 58.0, 22.0 if title else 10.0,
               width - 58.0 - 170.0, height - (22.0 if title else 10.0) - 34.0)
    out = _open_svg(width, height, title)
    out += f.axes("normalized score \u03c4 (1 = the paper's value)", "fraction of runs > \u03c4",
                  x_fmt=lambda t: f"{t:g}", y_fmt=lambda t: f"{t:g}")
    if f.x_lo <= 1.0 <= f.x_hi:
        out.append(f'<line class="paper-line" x1="{f.px(1):.1f}" y1="{f.top:.1f}" x2="{f.px(1):.1f}" y2="{f.top + f.h:.1f}" '
                   'stroke="#222" stroke-dasharray="3 2"/>')
    for i, (arm, (tau, p, lo, hi)) in enumerate(profiles.items()):
        colour = ARM_COLOURS[i % len(ARM_COLOURS)]
        tau, p, lo, hi = (np.asarray(v, dtype=float) for v in (tau, p, lo, hi))
        out.append(f'<polygon class="profile-band" points="{f.points(np.concatenate([tau, tau[::-1]]), np.concatenate([hi, lo[::-1]]))}" '
                   f'fill="{colour}" fill-opacity="0.18"/>')
        out.append(f'<polyline class="profile" points="{f.points(tau, p)}" fill="none" stroke="{colour}" stroke-width="2">'
                   f'<title>{escape(arm)}</title></polyline>')
        y = f.top + 10 + 14 * i
        out.append(f'<line x1="{width - 160:.1f}" y1="{y - 3:.1f}" x2="{width - 144:.1f}" y2="{y - 3:.1f}" stroke="{colour}" stroke-width="2"/>')
        shown = wrap_text(arm, 136)[0] if text_width(arm) > 136 else arm
        shown = shown if shown == arm or shown.endswith("\u2026") else shown + "\u2026"
        out.append(f'<text class="legend-label" x="{width - 140:.1f}" y="{y:.1f}">{escape(shown)}'
                   f'<title>{escape(arm)}</title></text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"
