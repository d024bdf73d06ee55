"""report.html: one self-contained page, checked as markup and rendered in headless Chromium.

The browser test fails when the page is broken (the checks table missing, a chart not drawn, a
console error, the sorting script not run) and is skipped only where no Chromium is installed
(`.ci/run` installs Debian's `chromium`)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import pytest

from reports import report as rep
from tests.helpers import flat_curve, write_run


def sweep(root: Path) -> Path:
    """drqv2 nightly on two tasks: value and steps checks, official curves, a diverged seed."""
    for task, final in (("cartpole_swingup", 800.0), ("cartpole_balance", 990.0)):
        for seed in range(3):
            curve = flat_curve(final + 10 * seed, 100_000, 20_000)
            status = "ok"
            if task == "cartpole_swingup" and seed == 2:
                curve, status = curve[:3], "diverged"
            write_run(root, "drqv2", "nightly", "drqv2", task, seed, curve, status=status, budget=100_000)
    tier = root / "drqv2" / "nightly"
    rep.write(tier)
    return tier


class Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_html_is_self_contained_with_the_checks_table_and_every_chart(tmp_path):
    tier = sweep(tmp_path)
    page = (tier / "report.html").read_text()
    report = rep.build(tier)
    p = Collect()
    p.feed(page)
    tags = p.tags
    # nothing fetched from anywhere: no external script, style sheet, image or frame
    assert not [a for t, a in tags if t in ("script", "img", "iframe", "link") and (a.get("src") or a.get("href"))]
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page)
    assert page.splitlines()[0] == "<!DOCTYPE html>"
    assert f"<h1>{rep.render.first_line(report)[2:]}</h1>" in page
    assert sum(1 for t, a in tags if t == "table" and a.get("class") == "checks") == 1
    body = page.split('<table class="checks">', 1)[1].split("</table>", 1)[0]
    assert body.count("<tr>") == len(report["checks"]) + 1
    # every chart of report_svg inline, as parseable SVG
    figures = re.findall(r'<figure class="chart" data-chart="([^"]+)">(.*?)</figure>', page, flags=re.S)
    assert sorted(n for n, _ in figures) == sorted(p.name for p in (tier / "report_svg").glob("*.svg"))
    for _, doc in figures:
        ET.fromstring(doc)
    ids = re.findall(r'<clipPath id="([^"]+)"', page)
    assert len(ids) == len(set(ids))  # charts inline together keep their ids apart


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def render(url: str, profile: Path) -> tuple[str, list[str]]:
    """(the DOM after scripts ran, the console lines Chromium logged) for ``url``."""
    exe = _chromium()
    cmd = [exe, "--headless", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
           f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0", "--virtual-time-budget=5000",
           "--dump-dom", url]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.insert(1, "--no-sandbox")
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    console = [line for line in p.stderr.splitlines() if ":CONSOLE" in line]
    return p.stdout, console


needs_chromium = pytest.mark.skipif(_chromium() is None, reason="no Chromium on this machine (.ci/run installs it)")


@needs_chromium
def test_the_console_check_catches_a_broken_page(tmp_path):
    """The browser test can fail: a script error on a page shows in what render() returns."""
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><script>undefinedFunction();</script></body></html>")
    _, console = render(bad.as_uri(), tmp_path / "profile")
    assert console and "undefinedFunction" in " ".join(console)


@needs_chromium
def test_report_html_renders_in_chromium(tmp_path):
    tier = sweep(tmp_path / "runs")
    report = rep.build(tier)
    url = (tier / "report.html").resolve().as_uri()
    dom, console = render(url, tmp_path / "profile")
    assert console == [], console
    # the script ran to its end over the whole table
    assert f'data-ready="{len(report["checks"])}"' in dom
    assert dom.count('<table class="checks">') == 1
    charts = re.findall(r'<figure class="chart" data-chart="([^"]+)">(.*?)</figure>', dom, flags=re.S)
    assert len(charts) == len(list((tier / "report_svg").glob("*.svg"))) >= 3
    for name, doc in charts:
        assert "<svg" in doc and ("<polyline" in doc or "<rect class=\"ci\"" in doc), name
    # a #sort link sorts the table: by verdict, descending
    dom, console = render(url + "#sort-4-desc", tmp_path / "profile")
    assert console == [], console
    table = dom.split('<table class="checks">', 1)[1].split("</table>", 1)[0]
    assert 'class="sorted-desc"' in table
    verdicts = re.findall(r"<td><b>(\w+)</b>", table)
    assert len(verdicts) == len(report["checks"]) and verdicts == sorted(verdicts, reverse=True)


MEASURE = r"""<script>(function(){
  var out = [];
  document.querySelectorAll('figure.chart svg').forEach(function(svg){
    var r = svg.getBoundingClientRect(), min = 1e9, outside = [];
    svg.querySelectorAll('text').forEach(function(t){
      var b = t.getBoundingClientRect();
      if (!(b.height > 0)) return;
      min = Math.min(min, b.height);
      if (b.left < r.left - 1 || b.right > r.right + 1 || b.top < r.top - 1 || b.bottom > r.bottom + 1)
        outside.push(t.textContent.slice(0, 40));
    });
    out.push(svg.parentNode.getAttribute('data-chart') + '|' + r.width.toFixed(0) + '|' + min.toFixed(1) + '|' +
             outside.join('/'));
  });
  document.body.setAttribute('data-measure', out.join(';'));
})();</script>"""


@needs_chromium
def test_charts_are_readable_at_a_laptops_width_and_nothing_leaves_its_svg(tmp_path):
    """Issue 28: at 1280 px report.html drew charts with about 7-px text and legends ran off the
    SVG. Measured in Chromium at 1280 px: every chart at least 800 px wide, its smallest text at
    least 12 px tall, and no text outside its SVG (a long derived arm's name included)."""
    tier = sweep(tmp_path / "runs")
    from protocols import variants
    from replications import PAPERS

    record = variants.from_cli(PAPERS["drqv2"].protocol(), ["agent.lr=3e-4", "env.action_repeat=4"], None).record("drqv2")
    for seed in range(2):
        write_run(tmp_path / "runs", "drqv2", "nightly", "drqv2+action_repeat=4+lr=3e-4", "cartpole_balance", seed,
                  flat_curve(900.0 + seed, 100_000, 20_000), derived=record, budget=100_000)
    rep.write(tier)
    page = (tier / "report.html").read_text().replace("</body>", MEASURE + "</body>")
    probe = tier / "measure.html"
    probe.write_text(page)
    exe = _chromium()
    cmd = [exe, "--headless", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
           f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,2000", "--virtual-time-budget=5000",
           "--dump-dom", probe.resolve().as_uri()]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.insert(1, "--no-sandbox")
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    measured = re.search(r'data-measure="([^"]*)"', p.stdout).group(1).split(";")
    assert len(measured) == len(list((tier / "report_svg").glob("*.svg")))
    for entry in measured:
        name, width, min_text, outside = entry.split("|")
        assert float(width) >= 800, entry
        assert float(min_text) >= 12.0, entry
        assert outside == "", entry
    shot = tmp_path / "shot.png"
    cmd[cmd.index("--dump-dom")] = f"--screenshot={shot}"
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(shot.read_bytes()[16:20], "big") == 1280  # the PNG's width: the laptop's
