"""The suite verdict on known-answer sweeps in the run-directory format (DrQ-v2's 24 tasks at
100k frames, 5 seeds a task), each bad case also judged by the rule without the guard it tests,
which passes it: the guard is what stops it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

import protocols
from protocols import derive
from replicate import cli
from reports import report as rep
from reports import suite as S
from tests.helpers import flat_curve, write_run

N = 5
BUDGET = 100_000
PROTO = protocols.load_paper("drqv2")
CHECKS = rep.suite_checks(PROTO, "paper")[("drqv2", "100k")]
PAPER = {c.task: np.asarray(c.expected.per_seed, float) for c in CHECKS}
SD = {t: float(np.std(y, ddof=1)) for t, y in PAPER.items()}
TOP3 = sorted(PAPER, key=lambda t: -PAPER[t].mean())[:3]


def like(mean: float, sd: float, n: int = N) -> list[float]:
    """n values whose sample mean and sd are exactly ``mean`` and ``sd``."""
    z = scipy.stats.norm.ppf((np.arange(n) + 0.5) / n)
    z = (z - z.mean()) / z.std(ddof=1)
    return [float(v) for v in mean + sd * z]


def resampled(seed: int = 0, n: int = N) -> dict[str, list[float]]:
    """A correct implementation: each task's seeds drawn from the paper's own."""
    rng = np.random.default_rng(seed)
    return {t: [float(v) for v in y[rng.integers(0, y.size, n)]] for t, y in PAPER.items()}


def sweep(root, values: dict[str, list[float]], diverged=(), asked=None):
    """Write the runs (a diverged one stops at 60k frames, after its curve reached its value) and
    the sweep's request (every task unless ``asked`` says otherwise)."""
    for task, vals in values.items():
        for seed, v in enumerate(vals):
            curve = flat_curve(round(v, 3), BUDGET, 20_000)
            status = "diverged" if (task, seed) in diverged else "ok"
            write_run(root, "drqv2", "paper", "drqv2", task, seed, curve[:4] if status == "diverged" else curve,
                      status, BUDGET)
    tier = root / "drqv2" / "paper"
    n = max(len(v) for v in values.values())
    rep.record_request(tier, {"drqv2"}, set(asked if asked is not None else PAPER), range(n), BUDGET)
    return tier


def suite_row(tier):
    report = rep.build(tier)
    rows = [r for r in report["suite"] if r["budget"] == "100k"]
    assert len(rows) == 1
    return report, rows[0]


def test_known_numbers():
    assert S.prob_beats(np.array([1.0, 2.0]), np.array([1.0, 0.0])) == pytest.approx(0.875)  # 3 wins, 1 tie of 4
    # Hanley-McNeil at A = 0.5: (1/4 + (n-1)/12 + (m-1)/12) / (n m)
    assert S.hanley_mcneil_var(0.5, 10, 10) == pytest.approx((0.25 + 18 / 12) / 100)
    assert S.hanley_mcneil_var(1.0, 5, 10) == 0.0


def test_correct_suite_is_replicated_first_in_the_report_and_the_last_line(tmp_path, capsys):
    tier = sweep(tmp_path, resampled())
    report, row = suite_row(tier)
    assert row["verdict"] == "replicated", row["reason"]
    assert len(row["tasks"]) == 24 and row["tasks_differ"] == [] and row["margin"] == [0.35, 0.65]
    lo, hi = row["interval"]
    assert 0.35 <= lo < row["estimate"] < hi <= 0.65
    assert not row["guards"]["consistency"]["fires"] and not row["guards"]["per_task"]["fires"]
    says = {t["verdict"] for t in row["tasks"]}
    assert says <= {"equivalent within the band", "consistent: no difference shown"} and len(says) == 2
    consistent = next(t for t in row["tasks"] if t["verdict"].startswith("consistent"))
    assert "smallest difference detectable at 80% power" in consistent["reason"] and consistent["detectable_80"] > 0
    md = rep.render.to_md(report, {})
    lines = md.splitlines()
    assert lines[0].startswith("# drqv2 / paper: ")  # the contract's first line stays
    assert lines[2] == "## Suite verdicts" and md.index("## Suite verdicts") < md.index("## Checks")
    html = rep.render.to_html(report, {}, {})
    assert html.index('id="suite"') < html.index('id="checks"')
    cli.main(["report", str(tmp_path)])
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert "suite: drqv2 @100k replicated on 24 tasks" in last, last


def test_every_task_one_sd_worse_is_not_replicated(tmp_path):
    tier = sweep(tmp_path, {t: [v - SD[t] for v in vals] for t, vals in resampled().items()})
    _, row = suite_row(tier)
    assert row["verdict"] == "not_replicated", row["reason"]
    assert row["interval"][1] < 0.35


def test_three_tasks_untrained_is_not_replicated_naming_them(tmp_path):
    """The three tasks with the highest paper means at their untrained returns (the official
    curves at 0 frames), at the tier's 10 seeds: the mean over 24 tasks stays inside the margin,
    so the rule without its guards calls it replicated; the per-task guard names the three. (At 5
    seeds cartpole_swingup, 2.4 paper sd below on a spread of 254, is not named: Hsu's df 4.)"""
    values = resampled(n=10)
    for t in TOP3:
        values[t] = [p[0][1] for p in derive.read_drqv2(t).values()]
    _, row = suite_row(sweep(tmp_path, values))
    assert row["verdict"] == "not_replicated", row["reason"]
    assert set(TOP3) <= set(row["tasks_differ"]) and all(t in row["reason"] for t in TOP3)
    assert {t["task"] for t in row["tasks"] if t["verdict"] == "differs"} == set(row["tasks_differ"])
    assert 0.35 < row["interval"][0] and row["interval"][1] < 0.65
    assert row["guards"]["interval_alone"] == "replicated"  # without the guards it would pass


def test_differences_that_cancel_are_caught_by_the_consistency_guard(tmp_path):
    """Half the tasks 1.5 paper-sd better, half 1.5 sd worse: the average stays at 0.5 and no
    single task is Holm-significant at 5 seeds, so a rule with the per-task guard alone calls it
    replicated; the consistency guard sees differences larger than the paper's own seeds make.
    (At 1 sd and 5 seeds it sits just below its critical value here; the bench measures how often.)"""
    tasks = sorted(PAPER)
    values = {t: like(PAPER[t].mean() + 1.5 * (SD[t] if i % 2 else -SD[t]), SD[t]) for i, t in enumerate(tasks)}
    _, row = suite_row(sweep(tmp_path, values))
    assert row["verdict"] == "not_replicated", row["reason"]
    assert row["guards"]["consistency"]["fires"] and "consistency" in row["reason"]
    assert row["tasks_differ"] == []
    ours = [np.asarray(values[c.task]) for c in CHECKS]
    nums = S.numbers(ours, [PAPER[c.task] for c in CHECKS], [c.band for c in CHECKS], np.random.default_rng(0))
    assert S.decide(nums, guards=("per_task",)) == "replicated"
    assert S.decide(nums) == "not_replicated"


def test_a_missing_task_is_inconclusive_naming_it(tmp_path):
    values = resampled()
    gone = "walker_run"
    del values[gone]
    _, row = suite_row(sweep(tmp_path, values))
    assert row["verdict"] == "inconclusive" and row["tasks_incomplete"] == [gone]
    assert f"{gone}: seeds 0, 1, 2, 3, 4 missing" in row["reason"]
    assert "replicated on them" in row["reason"]  # a rule that dropped the task would say replicated


def test_a_task_the_sweep_never_asked_for_is_named(tmp_path):
    values = resampled()
    del values["hopper_hop"]
    _, row = suite_row(sweep(tmp_path, values, asked=set(values)))
    assert row["verdict"] == "inconclusive" and "hopper_hop: no run in this sweep" in row["reason"]


@pytest.mark.parametrize("shift", [0.0, -1.0])
def test_a_diverged_seed_is_never_replicated(tmp_path, shift):
    """A diverged seed counts at its last finite evaluation, a best case for it: at the paper's
    value the suite is inconclusive (the interval alone would say replicated); one sd worse it is
    still not replicated."""
    values = {t: [v + shift * SD[t] for v in vals] for t, vals in resampled().items()}
    _, row = suite_row(sweep(tmp_path, values, diverged={("cheetah_run", 2)}))
    assert row["verdict"] != "replicated"
    assert row["diverged"] == {"cheetah_run": [2]} and "diverged" in row["reason"]
    if shift == 0.0:
        assert row["verdict"] == "inconclusive" and row["guards"]["interval_alone"] == "replicated"
    else:
        assert row["verdict"] == "not_replicated"


def test_no_suite_without_the_papers_seeds(tmp_path):
    """The ci tier's gate has no paper seeds: no suite row, the checks as before."""
    for seed in range(2):
        write_run(tmp_path, "drqv2", "ci", "drqv2", "cartpole_balance", seed, flat_curve(500.0, BUDGET, 20_000))
    report = rep.build(tmp_path / "drqv2" / "ci")
    assert report["suite"] == [] and report["checks"]


def test_too_few_seeds_straddle_and_say_how_many_more():
    """Four tasks at 2 seeds: the interval is wider than the margin, so inconclusive, with the
    extra seeds a task at which it would decide if each task's P held."""
    rng = np.random.default_rng(1)
    tasks = [S.TaskData(f"t{i}", f"c{i}", rng.normal(500, 50, 2), rng.normal(500, 50, 10), (450.0, 550.0),
                        S.SeedAccount.complete(2), BUDGET) for i in range(4)]
    row = S.verdict("a", "100k", tasks)
    assert row["verdict"] == "inconclusive" and "straddles" in row["reason"]
    assert row["more_seeds_needed"] and f"about {row['more_seeds_needed']} more seeds" in row["reason"]
    assert S.line(row).startswith("a @100k inconclusive on 4 tasks (")


def test_a_seed_without_a_finite_value_is_counted_not_dropped():
    rng = np.random.default_rng(2)
    tasks = [S.TaskData(f"t{i}", f"c{i}", rng.normal(500, 50, 10), rng.normal(500, 50, 10), (450.0, 550.0),
                        S.SeedAccount.complete(10), BUDGET, unreadable=int(i == 0)) for i in range(20)]
    row = S.verdict("a", "100k", tasks)
    assert row["verdict"] == "inconclusive" and "t0: 1 seed without a finite value" in row["reason"]


def _plan(proto, tier, n):
    t = proto.tiers[tier]
    return {(arm, task): (n, proto.budget(tier, task)) for arm in t.arms for task in t.tasks}


def test_each_paper_tier_seed_count_gives_the_suite_verdict_its_power():
    """Seeds by power (issue 27, item 5): at the paper tier's seeds, every suite verdict its
    report reads says replicated for a method at the paper's value at least 95% of the time, and
    the figure falls with the seeds (so it is not a constant that passes anything)."""
    for paper in ("drqv2", "drq", "rad", "redq", "droq", "lidar"):
        proto = protocols.load_paper(paper)
        n = len(proto.tiers["paper"].seeds)
        rows = rep.planned_suites(proto, "paper", _plan(proto, "paper", n))
        assert paper != "drqv2" or len(rows) == 4, rows  # 100k, 500k, 1M, final
        for r in rows:
            assert not r["missing"] and r["seeds"] == n and r["power"] >= 0.95, (paper, r)
    checks = rep.suite_checks(protocols.load_paper("drqv2"), "paper")[("drqv2", "1M")]
    papers, bands = [np.asarray(c.expected.per_seed, float) for c in checks], [c.band for c in checks]
    assert S.power(papers, bands, 2) < 0.8 < S.power(papers, bands, 10)


def test_the_dry_run_prints_the_suite_power_and_a_short_plan_is_named(capsys, monkeypatch):
    monkeypatch.setenv("REPLICATE_NO_ESTIMATE", "1")
    assert cli.main(["drqv2", "--budget", "100k", "--seeds", "0-2", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "suite verdicts this sweep's report will read" in out
    assert "drqv2 @100k on 24 tasks:" in out and "at 3 seeds a task" in out
    assert cli.main(["drqv2", "--budget", "100k", "--tasks", "cheetah_run", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "drqv2 @100k on 24 tasks: will read inconclusive, 23 task(s) not planned" in out
