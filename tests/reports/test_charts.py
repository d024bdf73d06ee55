"""Each element of the report's learning chart, on tiny data whose right drawing is known."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

from reports import figures, svg
from reports import report as rep
from tests.helpers import flat_curve, write_run

NS = {"s": "http://www.w3.org/2000/svg"}


def parse(doc: str) -> ET.Element:
    root = ET.fromstring(doc)
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    return root


def axis_maps(root: ET.Element):
    """value -> pixel on each axis, read back from the tick labels the chart printed."""
    def lin(ticks):
        (v0, p0), (v1, p1) = ticks[0], ticks[-1]
        return lambda v: p0 + (v - v0) * (p1 - p0) / (v1 - v0)

    def value(text: str) -> float:
        scale = {"k": 1e3, "M": 1e6}.get(text[-1], 1)
        return float(text[:-1] if scale != 1 else text) * scale

    ys = [(value(t.text), float(t.get("y")) - 3) for t in root.iter("{%s}text" % NS["s"]) if t.get("class") == "ytick"]
    xs = [(value(t.text), float(t.get("x"))) for t in root.iter("{%s}text" % NS["s"]) if t.get("class") == "xtick"]
    assert len(ys) >= 2 and len(xs) >= 2, "a chart has at least two ticks on each axis"
    return lin(xs), lin(ys), xs, ys


def plot_box(root: ET.Element) -> tuple[float, float, float, float]:
    """(left, top, right, bottom) of the plot area, from its clip rectangle."""
    r = root.find("s:defs/s:clipPath/s:rect", NS)
    x, y, w, h = (float(r.get(k)) for k in ("x", "y", "width", "height"))
    return x, y, x + w, y + h


def all_of(root, tag, cls):
    return [e for e in root.iter("{%s}%s" % (NS["s"], tag)) if (e.get("class") or "").split()[0:1] == [cls]]


def pts(el) -> list[tuple[float, float]]:
    return [tuple(map(float, p.split(","))) for p in el.get("points").split()]


def seeds(arm, finals, steps=(0, 1000, 2000, 3000), statuses=None):
    statuses = statuses or {}
    return svg.ArmCurves(arm, [svg.SeedCurve(i, list(steps), [f * k / (len(steps) - 1) for k in range(len(steps))],
                                             statuses.get(i, "ok")) for i, f in enumerate(finals)])


def test_threshold_is_drawn_at_its_value():
    chart = svg.Chart("t", [seeds("redq", [60, 70, 80])], thresholds=[svg.Threshold("gate", "redq", 45.0, ">= 45")])
    root = parse(svg.chart_svg(chart))
    _, y_of, _, _ = axis_maps(root)
    (line,) = all_of(root, "line", "threshold")
    assert float(line.get("y1")) == float(line.get("y2")) == pytest.approx(y_of(45.0), abs=0.15)
    left, _, right, _ = plot_box(root)
    assert float(line.get("x1")) == pytest.approx(left) and float(line.get("x2")) == pytest.approx(right)
    assert ">= 45" in "".join(t.text or "" for t in all_of(root, "text", "threshold-label"))


def test_legend_names_every_seed_of_every_arm_and_axes_are_labelled():
    chart = svg.Chart("pendulum", [seeds("droq", [1, 2, 3]), seeds("sac", [4, 5, 6, 7])])
    root = parse(svg.chart_svg(chart))
    legend = root.find("s:g[@class='legend']", NS)
    labels = [t.text for t in legend.iter("{%s}text" % NS["s"]) if t.get("class") == "legend-label"]
    assert any(lbl.startswith("droq: mean of 3 seeds") for lbl in labels)
    assert any(lbl.startswith("sac: mean of 4 seeds") for lbl in labels)
    named = [t.get("data-seed") for t in legend.iter("{%s}tspan" % NS["s"])]
    assert named == ["0", "1", "2", "0", "1", "2", "3"]
    assert root.find("s:text[@class='xlabel']", NS).text == "env steps (frames)"
    assert root.find("s:text[@class='ylabel']", NS).text == "episode return"
    # every seed thin, each arm's mean bold with its interval band
    assert len(all_of(root, "polyline", "seed")) == 7
    means = all_of(root, "polyline", "mean")
    assert len(means) == 2 and all(float(m.get("stroke-width")) > 2 for m in means)
    assert len(all_of(root, "polygon", "mean-band")) == 2


def test_arms_of_one_task_share_one_chart_in_the_report(tmp_path):
    for arm, final in (("droq", -200.0), ("sac", -400.0)):
        for seed in range(2):
            write_run(tmp_path, "droq", "ci", arm, "pendulum", seed, [(0, -1500.0), (2000, -900.0), (4000, final)])
    tier = tmp_path / "droq" / "ci"
    rep.write(tier)
    files = sorted(p.name for p in (tier / "report_svg").glob("*.svg"))
    assert files == ["pendulum__droq__sac.svg"]
    root = parse((tier / "report_svg" / files[0]).read_text())
    assert len(all_of(root, "polyline", "mean")) == 2
    # both ci gates' thresholds are drawn, merged into one line where they coincide
    report = json.loads((tier / "report.json").read_text())
    levels = {r["threshold"] for r in report["checks"] if r["kind"] == "at_least"}
    assert len(all_of(root, "line", "threshold")) == len(levels) >= 1
    assert f"report_svg/{files[0]}" in (tier / "report.md").read_text()


def test_official_curves_appear_where_they_ship(tmp_path):
    for seed in range(2):
        write_run(tmp_path, "drqv2", "nightly", "drqv2", "cartpole_swingup", seed, flat_curve(800.0, 100_000, 20_000))
    tier = tmp_path / "drqv2" / "nightly"
    report = rep.build(tier)
    chart = figures.task_charts(report, rep.collect(tier))["cartpole_swingup"]
    assert len(chart.official) == 1 and len(chart.official[0].curves) == 10  # the file's 10 seeds
    assert all(max(x) <= 120_000 for x, _ in chart.official[0].curves)  # trimmed to the sweep (+1 eval)
    root = parse(svg.chart_svg(chart))
    assert len(all_of(root, "polyline", "official")) == 10
    assert len(all_of(root, "polyline", "official-mean")) == 1
    assert any("DrQ-v2 official" in (t.text or "") for t in root.iter("{%s}text" % NS["s"]))
    # drawn first, behind ours
    data = root.find("s:g[@class='data']", NS)
    classes = [c.get("class") for c in data]
    assert classes.index("official") < classes.index("seed")
    # the value check at 100k: a diamond at x = 100k with its band, ours beside it
    x_of, y_of, _, _ = axis_maps(root)
    row = next(r for r in report["checks"] if r["id"] == "drqv2/cartpole_swingup/return@100k")
    ref = next(e for e in all_of(root, "path", "reference") if row["id"] in e.find("s:title", NS).text)
    start = ref.get("d").split()[0]  # "Mx,y-5"
    assert float(start[1:].split(",")[0]) == pytest.approx(x_of(100_000), abs=0.15)
    band = next(e for e in all_of(root, "rect", "ref-band") if row["id"] in e.find("s:title", NS).text)
    top, height = float(band.get("y")), float(band.get("height"))
    assert top == pytest.approx(y_of(row["band"][1]), abs=0.15)
    assert top + height == pytest.approx(y_of(row["band"][0]), abs=0.15)


def test_no_official_curves_where_none_ship(tmp_path):
    write_run(tmp_path, "redq", "ci", "redq", "InvertedPendulum-v5", 0, [(0, 20.0), (1000, 70.0)])
    tier = tmp_path / "redq" / "ci"
    chart = figures.task_charts(rep.build(tier), rep.collect(tier))["InvertedPendulum-v5"]
    assert chart.official == []
    assert not all_of(parse(svg.chart_svg(chart)), "polyline", "official")


def test_empty_data_gives_a_sensible_chart():
    root = parse(svg.chart_svg(svg.Chart("empty", [svg.ArmCurves("drqv2", [svg.SeedCurve(0, [], [])])], x_max=100_000)))
    assert root.find("s:text[@class='empty']", NS).text == "no evaluations yet"
    _, _, xs, ys = axis_maps(root)
    assert xs[0][0] == 0 and xs[-1][0] == 100_000
    parse(svg.chart_svg(svg.Chart("nothing", [])))


def test_one_point_out_of_the_references_range_is_drawn_inside_the_axes():
    """The interrupted drqv2 sweep: one evaluation (345.7 at step 0) below a 100k reference of
    ~900: before, x ticks read 0, 0.5, 1 and the point lay outside the y range."""
    chart = svg.Chart("one point", [svg.ArmCurves("drqv2", [svg.SeedCurve(0, [0], [345.7], "running")])],
                      points=[svg.PointRef("c", "drqv2", 100_000, 900.0, (850.0, 950.0))], x_max=100_000)
    root = parse(svg.chart_svg(chart))
    x_of, y_of, xs, ys = axis_maps(root)
    assert xs[-1][0] == 100_000 and [v for v, _ in xs] == [0, 20_000, 40_000, 60_000, 80_000, 100_000]
    (dot,) = all_of(root, "circle", "seed")
    left, top, right, bottom = plot_box(root)
    assert left <= float(dot.get("cx")) <= right and top <= float(dot.get("cy")) <= bottom
    assert float(dot.get("cy")) == pytest.approx(y_of(345.7), abs=0.15)
    (band,) = all_of(root, "rect", "ref-band")
    assert top <= float(band.get("y")) and float(band.get("y")) + float(band.get("height")) <= bottom


def test_all_equal_values_get_a_visible_range():
    chart = svg.Chart("flat", [svg.ArmCurves("a", [svg.SeedCurve(0, [0, 10, 20], [5, 5, 5]),
                                                   svg.SeedCurve(1, [0, 10, 20], [5, 5, 5])])])
    root = parse(svg.chart_svg(chart))
    _, y_of, _, ys = axis_maps(root)
    assert len(ys) >= 3 and ys[0][0] < 5 < ys[-1][0]
    left, top, right, bottom = plot_box(root)
    for line in all_of(root, "polyline", "seed"):
        assert all(top < y < bottom for _, y in pts(line))


def test_far_out_references_and_data_stay_inside_the_plot():
    chart = svg.Chart("far", [seeds("a", [50, 55])], points=[svg.PointRef("c", "a", 3000, 900.0, (800.0, 1000.0), (52.5, 40.0, 65.0))])
    root = parse(svg.chart_svg(chart))
    left, top, right, bottom = plot_box(root)
    band = all_of(root, "rect", "ref-band")[0]
    assert top - 0.1 <= float(band.get("y")) and float(band.get("y")) + float(band.get("height")) <= bottom + 0.1
    for line in all_of(root, "polyline", "seed"):
        assert all(top - 0.1 <= y <= bottom + 0.1 for _, y in pts(line))


def test_diverged_seeds_are_drawn_to_their_end_marked_and_kept_in_the_mean():
    arm = svg.ArmCurves("drqv2", [svg.SeedCurve(0, [0, 1000, 2000, 3000], [0, 10, 20, 30]),
                                  svg.SeedCurve(1, [0, 1000], [0, 40], "diverged"),
                                  svg.SeedCurve(2, [0, 1000, 2000, 3000], [0, 100, 200, 300], "failed")])
    root = parse(svg.chart_svg(svg.Chart("d", [arm])))
    x_of, y_of, _, _ = axis_maps(root)
    (cross,) = all_of(root, "path", "diverged")
    assert "seed 1" in cross.find("s:title", NS).text
    assert cross.get("d").startswith(f"M{x_of(1000) - 4:.1f},{y_of(40) - 4:.1f}")
    assert len(all_of(root, "line", "carried")) == 1
    # the mean reads seeds 0 and 1 (1 carried at 40 to the end), never the failed seed 2
    (mean,) = all_of(root, "polyline", "mean")
    got = pts(mean)
    assert got[-1][0] == pytest.approx(x_of(3000), abs=0.15)
    assert got[-1][1] == pytest.approx(y_of((30 + 40) / 2), abs=0.15)
    legend = root.find("s:g[@class='legend']", NS)
    assert [t.text for t in legend.iter("{%s}tspan" % NS["s"])] == ["0", "1\u2020", "2*"]


def test_steps_to_threshold_draws_its_band_and_both_medians():
    chart = svg.Chart("s", [seeds("drq", [500, 600])], x_max=3000,
                      thresholds=[svg.Threshold("steps", "drq", 400.0, "return 400")],
                      steps=[svg.StepsRef("steps", "drq", (1000.0, 2500.0), 1500.0, 3000.0, True, 3000.0)])
    root = parse(svg.chart_svg(chart))
    x_of, _, _, _ = axis_maps(root)
    (band,) = all_of(root, "rect", "xband")
    assert float(band.get("x")) == pytest.approx(x_of(1000), abs=0.15)
    assert float(band.get("x")) + float(band.get("width")) == pytest.approx(x_of(2500), abs=0.15)
    marks = {e.get("class"): e for e in root.iter("{%s}line" % NS["s"]) if (e.get("class") or "").startswith("xmark")}
    assert float(marks["xmark paper"].get("x1")) == pytest.approx(x_of(1500), abs=0.15)
    assert marks["xmark ours"].get("stroke-dasharray")  # censored: dashed, labelled beyond the budget
    assert any((t.text or "") == "ours >3k" for t in all_of(root, "text", "xmark-label"))


def test_chart_svg_is_deterministic_and_ids_are_unique_per_chart():
    a = svg.Chart("a", [seeds("x", [1, 2])])
    b = svg.Chart("b", [seeds("x", [1, 2])])
    assert svg.chart_svg(a) == svg.chart_svg(a)
    ids = [parse(svg.chart_svg(c)).find("s:defs/s:clipPath", NS).get("id") for c in (a, b)]
    assert ids[0] != ids[1]  # several charts inline in one HTML page


def test_aggregate_figures():
    est = {"drqv2": {"IQM": (0.9, 0.8, 1.0), "mean": (0.95, 0.85, 1.05), "optimality gap": (0.1, 0.05, 0.2)},
           "sac": {"IQM": (0.5, 0.4, 0.6), "mean": (0.5, 0.4, 0.6), "optimality gap": (0.5, 0.4, 0.6)}}
    root = parse(svg.interval_estimates_svg(est, "x"))
    assert len(all_of(root, "rect", "ci")) == 6 and len(all_of(root, "line", "point")) == 6
    assert [t.text for t in all_of(root, "text", "arm-label")] == ["drqv2", "sac"]
    prof = {"drqv2": ([0, 1, 2], [1.0, 0.5, 0.0], [1.0, 0.3, 0.0], [1.0, 0.7, 0.0])}
    root = parse(svg.performance_profile_svg(prof, "p"))
    assert len(all_of(root, "polyline", "profile")) == 1 and len(all_of(root, "polygon", "profile-band")) == 1


# ----------------------------------------------------------------------------- issue 28, item 7
def _texts(root):
    return [t for t in root.iter("{%s}text" % NS["s"])]


def test_the_legend_fits_the_svg_width_measured():
    """A derived arm's name beside two others and the official curves: the legend moves below the
    plot and every text's estimated extent stays inside the SVG's 640 px."""
    official = svg.Official("DrQ-v2 official, 10 seeds", [([0, 1000, 2000, 3000], [0, 5, 9, 12])] * 3, "x")
    chart = svg.Chart("t", [seeds("drqv2", [1, 2, 3]), seeds("drqv2+action_repeat=4+lr=3e-4+feature_dim=100", [2, 3]),
                            seeds("sac", [4, 5])], official=[official])
    root = parse(svg.chart_svg(chart))
    width, height = float(root.get("width")), float(root.get("height"))
    _, _, _, bottom = plot_box(root)
    legend = root.find("s:g[@class='legend']", NS)
    for t in legend.iter("{%s}text" % NS["s"]):
        text = "".join(t.itertext())
        x = float(t.get("x"))
        assert x >= 0 and x + svg.text_width(text, float(t.get("font-size") or 10)) <= width, text
        assert bottom < float(t.get("y")) <= height  # below the plot, inside the SVG
    assert height > 330  # the SVG grew by the legend's height instead of squeezing the plot


def test_a_short_legend_stays_right_of_the_plot():
    root = parse(svg.chart_svg(svg.Chart("t", [seeds("redq", [1, 2, 3])])))
    left, _, right, _ = plot_box(root)
    legend = root.find("s:g[@class='legend']", NS)
    assert all(float(t.get("x")) > right for t in legend.iter("{%s}text" % NS["s"]))
    assert root.get("height") == "330"


def test_every_drawn_series_has_a_legend_entry_the_official_mean_included():
    official = svg.Official("DrQ-v2 official, 10 seeds", [([0, 1000, 2000, 3000], [0, 5, 9, 12])] * 3, "x")
    root = parse(svg.chart_svg(svg.Chart("t", [seeds("drqv2", [1, 2, 3])], official=[official])))
    assert len(all_of(root, "polyline", "official-mean")) == 1
    legend = root.find("s:g[@class='legend']", NS)
    labels = ["".join(t.itertext()) for t in legend.iter("{%s}text" % NS["s"])]
    assert "DrQ-v2 official: mean" in labels and "DrQ-v2 official, 10 seeds" in labels


@pytest.mark.parametrize("evals,band", [(2, False), (3, True)])
def test_intervals_are_bands_from_three_evaluations_else_error_bars(evals, band):
    steps = tuple(range(0, 1000 * evals, 1000))
    root = parse(svg.chart_svg(svg.Chart("t", [seeds("drqv2", [100, 140, 190], steps=steps)])))
    assert bool(all_of(root, "polygon", "mean-band")) == band
    bars = all_of(root, "path", "mean-errorbar")
    assert (len(bars) == evals - 1) != band  # at x=0 every seed is 0: no interval to draw there
    legend = root.find("s:g[@class='legend']", NS)
    assert any("95% CI" in (t.text or "") and ("(bars)" in t.text) != band for t in legend.iter("{%s}text" % NS["s"]))


def test_error_bars_do_not_squash_the_curves():
    """Two seeds (t at 1 degree of freedom: 12.7) at two evaluations: the interval may not stretch
    the y axis to many times the data's range."""
    root = parse(svg.chart_svg(svg.Chart("t", [seeds("drqv2", [100, 300], steps=(0, 1000))])))
    _, _, _, ys = axis_maps(root)
    assert ys[-1][0] - ys[0][0] <= 2 * 300


def _box(t, size=9.0):
    x, y = float(t.get("x")), float(t.get("y"))
    w = svg.text_width(t.text, size)
    x0 = {"end": x - w, "middle": x - w / 2}.get(t.get("text-anchor"), x)
    return x0, y - size, x0 + w, y + 2


def _curve_points(root):
    out = []
    for line in all_of(root, "polyline", "seed") + all_of(root, "polyline", "mean"):
        p = pts(line)
        for (x0, y0), (x1, y1) in zip(p, p[1:]):
            out += [(x0 + k / 20 * (x1 - x0), y0 + k / 20 * (y1 - y0)) for k in range(21)]
    return out


def test_the_threshold_label_avoids_the_curves():
    """The curves settle just above the gate on the right, where the label used to sit."""
    arm = svg.ArmCurves("redq", [svg.SeedCurve(i, [0, 1000, 2000, 3000], [0, 101 + i, 103 + i, 103 + i]) for i in range(3)])
    chart = svg.Chart("t", [arm], thresholds=[svg.Threshold("gate", "redq", 100.0, ">= 100 (gate)")])
    root = parse(svg.chart_svg(chart))
    (label,) = all_of(root, "text", "threshold-label")
    x0, y0, x1, y1 = _box(label)
    assert not [p for p in _curve_points(root) if x0 <= p[0] <= x1 and y0 <= p[1] <= y1]
    left, top, right, bottom = plot_box(root)
    assert left <= x0 and x1 <= right and top <= y0 and y1 <= bottom


def test_report_draws_the_papers_curves_for_every_task_before_our_runs(tmp_path):
    """drqv2's paper tier with one task run: each of its 24 tasks gets a chart, the 23 others the
    official curves alone (before, 23 said "No chart")."""
    import protocols

    for seed in range(2):
        write_run(tmp_path, "drqv2", "paper", "drqv2", "cartpole_swingup", seed, flat_curve(800.0, 100_000, 20_000))
    tier = tmp_path / "drqv2" / "paper"
    report = rep.write(tier)
    charts = figures.task_charts(report, rep.collect(tier))
    tasks = protocols.load_paper("drqv2").tiers["paper"].tasks
    assert set(charts) == set(tasks) and len(tasks) == 24
    only = charts["walker_walk"]
    assert only.arms == [] and len(only.official) == 1 and "no run of ours yet" in only.title
    root = parse(svg.chart_svg(only))
    assert len(all_of(root, "polyline", "official")) == 10 and not all_of(root, "polyline", "seed")
    md = (tier / "report.md").read_text()
    assert "No chart" not in md and "report_svg/walker_walk.svg" in md
