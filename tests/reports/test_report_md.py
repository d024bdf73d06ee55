"""report.md reads top down; the aggregate renders; substitutions and costs concern this sweep."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

import protocols
from reports import report as rep
from tests.helpers import flat_curve, write_run


def drqv2_sweep(root: Path, finals=(985.0, 990.0, 995.0), budget=100_000) -> Path:
    for task in ("cartpole_balance", "cartpole_swingup"):
        for seed, final in enumerate(finals):
            write_run(root, "drqv2", "nightly", "drqv2", task, seed, flat_curve(final, budget, 20_000), budget=budget)
    return root / "drqv2" / "nightly"


def test_report_md_reads_top_down(tmp_path):
    tier = drqv2_sweep(tmp_path)
    report = rep.write(tier)
    md = (tier / "report.md").read_text()
    lines = md.splitlines()
    s = report["summary"]
    assert lines[0] == f"# drqv2 / nightly: {s['replicated']} replicated / {s['checks']} checks"  # the contract's line
    # the suite verdicts first (issue 27), then the checks' verdict count
    assert lines[2] == "## Suite verdicts"
    count = next(i for i, ln in enumerate(lines) if ln.startswith("**") and " replicated, " in ln)
    assert lines[count].startswith(f"**{s['replicated']} replicated, {s['not_replicated']} not replicated, "
                                   f"{s['inconclusive']} inconclusive**")
    assert count < lines.index("## Checks")
    heads = [ln for ln in lines if ln.startswith("## ")]
    assert heads == ["## Suite verdicts", "## Checks", "## Per task", "## Across tasks", "## Substitutions and deviations that concern this sweep",
                     "## Cost", "## Provenance", "## How to read this report"]
    # one table of every check, before any chart
    header = "| check | judged against | observed | seeds | power / false replicated | verdict |"
    assert md.count(header) == 1 and md.index(header) < md.index("![")
    table = md.split(header, 1)[1].split("\n\n", 1)[0].strip().splitlines()[1:]
    assert [r.split(" | ")[0].lstrip("| ") for r in table] == [c["id"] for c in report["checks"]]
    # per task: the chart, then each check's details with its reason
    for task in ("cartpole_balance", "cartpole_swingup"):
        section = md.split(f"### {task}\n", 1)[1].split("\n### ", 1)[0].split("\n## ", 1)[0]
        assert re.search(rf"!\[[^]]*\]\(report_svg/{task}__drqv2\.svg\)", section)
        for c in (c for c in report["checks"] if c["task"] == task):
            assert f"**{c['id']}**" in section and c["reason"].rstrip(".") in section
    assert "n/a" not in md


def test_the_table_shows_what_an_at_least_gate_tests(tmp_path):
    """redq's ci gate tests a threshold; the table says so, not the measured mean +- sd."""
    for seed in range(6):
        write_run(tmp_path, "redq", "ci", "redq", "InvertedPendulum-v5", seed, [(0, 20.0), (1000, 70.0 + seed)])
    tier = tmp_path / "redq" / "ci"
    report = rep.write(tier)
    md = (tier / "report.md").read_text()
    row = next(r for r in report["checks"] if r["kind"] == "at_least")
    cells = next(ln for ln in md.splitlines() if ln.startswith(f"| {row['id']} |")).split(" | ")
    assert cells[1] == f">= {rep.render.fmt(row['threshold'])}"
    assert "±" not in cells[1]


def test_substitutions_are_those_that_concern_the_sweep(tmp_path):
    write_run(tmp_path, "redq", "ci", "redq", "InvertedPendulum-v5", 0, [(0, 20.0), (1000, 70.0)])
    tier = tmp_path / "redq" / "ci"
    report = rep.write(tier)
    md = (tier / "report.md").read_text()
    section = md.split("## Substitutions and deviations that concern this sweep", 1)[1].split("\n## ", 1)[0]
    assert "gymnasium v5" in section  # every redq task is MuJoCo v5
    assert "MBPO's truncated observations" not in section  # Ant and Humanoid only
    assert "1 other substitution(s)" in section
    assert len(report["substitutions"]) == len(report["substitutions_in_sweep"]) + 1  # json keeps them all
    ant = rep.build(_with_task(tmp_path / "b", "Ant-v5"))
    assert any("truncated observations" in s for s in ant["substitutions_in_sweep"])


def _with_task(root: Path, task: str) -> Path:
    write_run(root, "redq", "paper", "redq", task, 0, [(0, 20.0), (5000, 70.0)])
    return root / "redq" / "paper"


def test_the_aggregate_renders_with_its_figures(tmp_path):
    tier = drqv2_sweep(tmp_path, budget=100_000)
    report = rep.write(tier)
    agg = report["aggregate"]["drqv2"]
    assert agg["tasks"] == 2 and agg["runs"] == 6
    assert set(agg) >= {"normalized_iqm", "ci95", "iqm", "mean", "optimality_gap", "profile"}
    lo, hi = agg["iqm"][1], agg["iqm"][2]
    assert lo <= agg["iqm"][0] <= hi
    assert 0.0 <= agg["optimality_gap"][0] <= 1.0
    prof = agg["profile"]
    assert prof["tau"][0] == 0.0 and prof["fraction"][0] == 1.0 and prof["fraction"] == sorted(prof["fraction"], reverse=True)
    md = (tier / "report.md").read_text()
    section = md.split("## Across tasks", 1)[1].split("\n## ", 1)[0]
    assert "| drqv2 | 2 | 6 |" in section
    assert "report_svg/aggregate_intervals.svg" in section and "report_svg/aggregate_profile.svg" in section
    for name in ("aggregate_intervals.svg", "aggregate_profile.svg"):
        assert (tier / "report_svg" / name).stat().st_size > 0


def test_a_sweep_without_scores_says_why_there_is_no_aggregate(tmp_path):
    write_run(tmp_path, "redq", "ci", "redq", "InvertedPendulum-v5", 0, [(0, 20.0), (1000, 70.0)])
    tier = tmp_path / "redq" / "ci"
    report = rep.write(tier)
    assert report["aggregate"] == {} and report["aggregate_note"]
    assert f"No aggregate: {report['aggregate_note']}" in (tier / "report.md").read_text()


def test_cost_figures_not_recorded_say_why(tmp_path):
    tier = drqv2_sweep(tmp_path)
    run = tier / "drqv2" / "cartpole_balance" / "seed_0" / "done.json"
    done = json.loads(run.read_text())
    done.update(cost={"collect_s": 10.0, "update_s": 80.0}, updates=800, parameters={"total": 12345}, peak_rss_bytes=2**30)
    run.write_text(json.dumps(done))
    rep.write(tier)
    md = (tier / "report.md").read_text()
    cost = md.split("## Cost", 1)[1].split("\n## ", 1)[0]
    assert "| cartpole_balance | drqv2 | 3 | 100 | 10 | 80 | 10 | 12,345 | 1024 |" in cost
    assert "| cartpole_swingup | drqv2 | 3 | 100 | not recorded |" in cost
    assert "- collect s: not in done.json of these runs (made at test)" in cost
    assert "n/a" not in cost


def test_protocol_substitution_scopes_are_validated(tmp_path):
    src = (Path(protocols.PROTOCOL_DIR) / "redq.toml").read_text()
    bad = src.replace('{ tasks = ["Ant-v5", "Humanoid-v5"]', '{ tasks = ["Ant-v9", "Humanoid-v5"]', 1)
    assert bad != src
    path = tmp_path / "redq.toml"
    path.write_text(bad)
    with pytest.raises(protocols.ProtocolError, match=r"substitutions\[1\]\.tasks: unknown task\(s\) Ant-v9"):
        protocols.load(path)
