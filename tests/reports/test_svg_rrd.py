"""The report's chart and recording sinks: valid SVG, and an .rrd that rerun itself accepts."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from reports import svg
from reports.rrd import write_rrd

NS = {"s": "http://www.w3.org/2000/svg"}


def test_format_steps() -> None:
    cases = {0: "0", 500: "500", 1500: "1.5k", 100_000: "100k", 250_000: "250k", 1e6: "1M", 2.5e6: "2.5M"}
    assert {k: svg.format_steps(k) for k in cases} == cases


def test_nice_ticks() -> None:
    assert svg.nice_ticks(0, 100_000, count=3) == [0, 50_000, 100_000]
    assert svg.nice_ticks(0, 100_000) == [0, 20_000, 40_000, 60_000, 80_000, 100_000]
    assert svg.nice_ticks(0, 1000, count=5) == [0, 200, 400, 600, 800, 1000]
    assert svg.nice_ticks(-3, 7) == [-2, 0, 2, 4, 6]
    assert svg.nice_ticks(5, 5) == [5]


def _parse(doc: str) -> ET.Element:
    root = ET.fromstring(doc)
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    return root


def test_learning_curve_svg_elements_and_escaping() -> None:
    steps = [0, 25_000, 50_000, 75_000, 100_000]
    series = [
        ("seed <0> & co", steps, [0, 200, 400, 600, 800]),
        ("seed 1", steps, [0, 100, 300, 500, 700]),
    ]
    doc = svg.learning_curve_svg(series, reference=750.0, band=(700.0, 800.0), title="cartpole <swingup>")
    root = _parse(doc)
    assert root.get("width") == "320" and root.get("height") == "180"
    seeds = root.findall("s:polyline[@class='seed']", NS)
    assert [p.find("s:title", NS).text for p in seeds] == ["seed <0> & co", "seed 1"]
    assert len(seeds[0].get("points").split()) == 5
    mean = root.find("s:polyline[@class='mean']", NS)
    assert mean is not None and len(mean.get("points").split()) == 5
    ref = root.find("s:line[@class='reference']", NS)
    assert ref is not None and ref.get("stroke-dasharray")
    band = root.find("s:rect[@class='band']", NS)
    assert band is not None and float(band.get("height")) > 0
    xticks = [t.text for t in root.findall("s:text[@class='xtick']", NS)]
    assert xticks == ["0", "50k", "100k"]
    assert root.find("s:title", NS).text == "cartpole <swingup>"
    assert "&lt;swingup&gt;" in doc


def test_reference_line_sits_in_the_band() -> None:
    root = _parse(svg.learning_curve_svg([("s", [0, 1e6], [0, 1000])], reference=500.0, band=(400.0, 600.0), mean=False))
    band = root.find("s:rect[@class='band']", NS)
    y = float(root.find("s:line[@class='reference']", NS).get("y1"))
    top, height = float(band.get("y")), float(band.get("height"))
    assert top < y < top + height
    assert root.find("s:polyline[@class='mean']", NS) is None
    assert [t.text for t in root.findall("s:text[@class='xtick']", NS)][-1] == "1M"


def test_svg_degenerate_inputs_stay_valid() -> None:
    for series in ([], [("empty", [], [])], [("nan", [0, 1, 2], [float("nan"), 1.0, 1.0])]):
        _parse(svg.learning_curve_svg(series))
    root = _parse(svg.learning_curve_svg([("a", [0, 10], [1, 2])], mean=([0, 10], [5, 5])))
    assert root.find("s:polyline[@class='mean']", NS) is not None


def test_svg_is_deterministic() -> None:
    series = [("a", [0, 10, 20], [1, 2, 3]), ("b", [0, 10, 20], [2, 3, 5])]
    assert svg.learning_curve_svg(series, reference=3.0) == svg.learning_curve_svg(series, reference=3.0)


def _rerun(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rerun", *args], capture_output=True, text=True, timeout=60)


def test_write_rrd_verifies(tmp_path: Path) -> None:
    curves = {
        "cartpole_swingup": {
            "drqv2": {0: [(0, 1.0), (10_000, 200.0), (20_000, 500.0)], 1: [(0, 2.0), (10_000, 180.0), (20_000, 520.0)]},
            "l2-0.001": {0: [(20_000, 300.0), (0, 1.0)]},
        },
        "walker walk": {"sac": {0: [(0, 5.0), (5_000, 50.0)], 1: []}},
    }
    expected = {("cartpole_swingup", "drqv2"): (510.0, 450.0, 570.0), ("walker walk", "sac"): None}
    path = write_rrd(tmp_path / "sub" / "report.rrd", curves, expected)
    assert path.is_file() and path.stat().st_size > 0

    verify = _rerun("rrd", "verify", str(path))
    assert verify.returncode == 0, verify.stderr
    printed = _rerun("rrd", "print", "-vvv", str(path))
    assert printed.returncode == 0, printed.stderr
    for entity in (
        "/cartpole_swingup/drqv2/seed_0 ",
        "/cartpole_swingup/drqv2/seed_1 ",
        "/cartpole_swingup/drqv2/mean ",
        "/cartpole_swingup/drqv2/expected ",
        "/cartpole_swingup/drqv2/expected_lo ",
        "/cartpole_swingup/drqv2/expected_hi ",
        "/cartpole_swingup/l2-0.001/seed_0 ",
        "/walker\\ walk/sac/mean ",
    ):
        assert entity in printed.stdout, entity
    assert "/walker\\ walk/sac/seed_1 " not in printed.stdout  # an empty curve logs nothing
    assert "/walker\\ walk/sac/expected" not in printed.stdout
    # the blueprint store rides along: one view per task
    assert "BlueprintActivationCommand" in printed.stdout
    assert printed.stdout.count("[TimeSeries]") == 2
    assert "[/cartpole_swingup]" in printed.stdout and "[/walker\\ walk]" in printed.stdout


def test_write_rrd_records_app_id(tmp_path: Path) -> None:
    path = write_rrd(tmp_path / "r.rrd", {"t": {"a": {0: [(0, 0.0), (1, 1.0)]}}}, app_id="nightly-ci")
    printed = _rerun("rrd", "print", str(path))
    assert '"nightly-ci"' in printed.stdout and '"replicate-rl"' not in printed.stdout


def test_report_rrd_carries_more_than_the_svg(tmp_path: Path) -> None:
    """Per task one view; each arm's seeds, mean and its interval; the official curves grey; every
    check's reference and threshold as series of their own; diverged seeds marked."""
    from reports import svg as s

    arm = s.ArmCurves("drqv2", [s.SeedCurve(0, [0, 10_000, 20_000], [1.0, 200.0, 500.0]),
                                s.SeedCurve(1, [0, 10_000], [2.0, 180.0], "diverged")])
    sac = s.ArmCurves("sac", [s.SeedCurve(0, [0, 20_000], [1.0, 100.0])])
    chart = s.Chart("cartpole", [arm, sac], official=[s.Official("DrQ-v2 official, 2 seeds", [([0, 20_000], [0, 600]),
                                                                                         ([0, 20_000], [0, 650])])],
                    points=[s.PointRef("c/return@20k", "drqv2", 20_000, 550.0, (500.0, 600.0), (500.0, 400.0, 600.0))],
                    thresholds=[s.Threshold("c/gate", "sac", 50.0, ">= 50")])
    path = write_rrd(tmp_path / "report.rrd", {"cartpole": chart})
    assert _rerun("rrd", "verify", str(path)).returncode == 0
    printed = _rerun("rrd", "print", "-vvv", str(path)).stdout
    for entity in ("/cartpole/drqv2/seed_0 ", "/cartpole/drqv2/seed_1 ", "/cartpole/drqv2/seed_1_diverged ",
                   "/cartpole/drqv2/mean ", "/cartpole/drqv2/mean_ci_lo ", "/cartpole/drqv2/mean_ci_hi ",
                   "/cartpole/sac/seed_0 ", "/cartpole/official/seed_0 ", "/cartpole/official/mean ",
                   "/cartpole/checks/c_return_20k/expected ", "/cartpole/checks/c_return_20k/band ",
                   "/cartpole/checks/c_return_20k/observed ", "/cartpole/checks/c_gate/threshold "):
        assert entity in printed, entity
    assert printed.count("[TimeSeries]") == 1
