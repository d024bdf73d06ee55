"""The report on hand-made sweeps: verdicts, exit codes, SVG, rrd, and the regression rule."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import protocols
from replicate import cli, nightly, paper_sweep
from reports import history
from reports import report as rep


def make_sweep(root: Path, returns_at_100k, tier="nightly", task="cartpole_balance", status="ok", budget=100_000):
    proto = protocols.load_paper("drqv2")
    settings = proto.resolve(tier, "drqv2", task).as_dict()
    for seed, final in enumerate(returns_at_100k):
        d = root / "drqv2" / tier / "drqv2" / task / f"seed_{seed}"
        d.mkdir(parents=True)
        (d / "manifest.json").write_text(json.dumps({
            "paper": "drqv2", "tier": tier, "arm": "drqv2", "task": task, "seed": seed, "budget": budget,
            "action_repeat": 2, "settings": settings, "git_commit": "abc", "versions": {"torch": "x"},
            "device_name": "cpu"}))
        rows = ["env_steps,agent_steps,updates,return_mean,return_std,episodes,wall_s"]
        for i, f in enumerate(range(0, budget + 1, 10_000)):
            rows.append(f"{f},{f // 2},{max(0, f // 4 - 500)},{final * min(1.0, 2 * f / budget):.3f},1.0,10,{i * 10.0}")
        (d / "eval.csv").write_text("\n".join(rows) + "\n")
        st = status if seed == 0 else "ok"
        (d / "done.json").write_text(json.dumps({"status": st, "reason": "x" if st != "ok" else "",
                                                 "wall_s": 100.0, "env_steps": budget}))
    return root / "drqv2" / tier


def check_row(report, cid):
    return next(r for r in report["checks"] if r["id"] == cid)


def test_results_that_meet_the_paper_replicate_and_exit_0(tmp_path, capsys):
    tier = make_sweep(tmp_path, [988.0, 990.0, 986.0, 989.0, 987.0, 991.0, 985.0, 988.0, 990.0, 986.0])
    report = rep.write(tier)
    row = check_row(report, "drqv2/cartpole_balance/return@100k")
    assert row["verdict"] == "replicated", row["reason"]
    ops = row["operating"]
    assert ops["seeds"] == 10 and ops["power"] >= 0.8 and ops["spread_model"] == "per_seed"
    assert ops["wrong_effect"].startswith("one seed sd worse") and 0.0 <= ops["false_replicated"] <= 1.0
    assert row["expected"]["source"].startswith("facebookresearch/drqv2 curves/dmc_cartpole_balance.csv")
    assert report["checks_skipped_budget"] > 0  # the 500k/final checks need a longer sweep
    assert cli.main(["report", str(tmp_path)]) == 0


def test_an_underpowered_check_does_not_claim_its_pass(tmp_path):
    """4 seeds inside the margin: the interval rule alone says replicated, but at 4 seeds this
    check reads replicated for a correct method about 60% of the time, under the 80% a row needs
    (issue 27): inconclusive, saying why. Without the clause the same row reads replicated."""
    from reports import calibration, checks

    tier = make_sweep(tmp_path, [988.0, 990.0, 986.0, 989.0])
    row = check_row(rep.build(tier), "drqv2/cartpole_balance/return@100k")
    assert row["operating"]["seeds"] == 4 and row["operating"]["power"] < calibration.POWER_GOAL
    assert row["verdict"] == "inconclusive" and "lies inside the margin" in row["reason"]
    assert "only" in row["reason"] and "not claimed" in row["reason"]
    res = checks.value_check([988.0, 990.0, 986.0, 989.0], rep.reference(next(
        c for c in rep.protocols.load_paper("drqv2").checks if c.id == row["id"]).expected), tuple(row["band"]))
    assert res.verdict == "replicated"  # the rule that ignores power would claim it
    assert checks.withhold_underpowered(res, 0.95, 4, calibration.POWER_GOAL).verdict == "replicated"


def test_results_that_miss_the_paper_fail_the_report_with_exit_1(tmp_path, capsys):
    tier = make_sweep(tmp_path, [500.0, 520.0, 480.0, 510.0])
    report = rep.write(tier)
    row = check_row(report, "drqv2/cartpole_balance/return@100k")
    assert row["verdict"] == "not_replicated" and "below" in row["reason"]
    assert rep.failed(report)
    assert cli.main(["report", str(tmp_path)]) == 1


def test_far_better_than_the_paper_is_not_replicated_too(tmp_path):
    tier = make_sweep(tmp_path, [990.0, 991.0, 992.0], task="quadruped_run")  # paper: 154.5 +- 50 at 100k
    row = check_row(rep.build(tier), "drqv2/quadruped_run/return@100k")
    assert row["verdict"] == "not_replicated" and "counting bug" in row["reason"]


def test_diverged_seeds_are_counted_not_dropped(tmp_path):
    """Seed 0 diverged: it stays in the estimate at its last finite evaluation, and since that is a
    best case for it, the interval inside the band does not make the check replicated."""
    tier = make_sweep(tmp_path, [988.0, 990.0, 986.0], status="diverged")
    report = rep.build(tier)
    row = check_row(report, "drqv2/cartpole_balance/return@100k")
    assert row["observed"]["failed"] == 1 and row["observed"]["seeds"] == 3
    assert row["observed"]["diverged"] == [0]
    assert row["verdict"] == "inconclusive" and "diverged" in row["reason"], row["reason"]
    assert report["runs"]["diverged"] == 1


def test_too_few_seeds_is_inconclusive_never_replicated(tmp_path):
    tier = make_sweep(tmp_path, [988.0])  # the nightly tier asks for 2 seeds
    row = check_row(rep.build(tier), "drqv2/cartpole_balance/return@100k")
    assert row["verdict"] == "inconclusive" and "seed 1 missing" in row["reason"], row["reason"]
    assert row["observed"]["missing"] == [1] and row["observed"]["asked"] == 2


def test_report_files_svg_is_xml_and_rrd_written(tmp_path):
    tier = make_sweep(tmp_path, [988.0, 990.0])
    rep.write(tier)
    md = (tier / "report.md").read_text()
    assert md.startswith("# drqv2 / nightly: ") and "report_svg/cartpole_balance__drqv2.svg" in md
    ET.fromstring((tier / "report_svg" / "cartpole_balance__drqv2.svg").read_text())
    assert (tier / "report.rrd").stat().st_size > 0
    data = json.loads((tier / "report.json").read_text())
    assert {"paper", "tier", "generated", "commit", "checks"} <= set(data)
    c = data["checks"][0]
    assert {"id", "arm", "task", "metric", "expected", "observed", "verdict", "required", "reason"} <= set(c)


def test_against_flags_a_regression_with_exit_1(tmp_path, capsys):
    make_sweep(tmp_path / "good", [988.0, 990.0, 986.0, 989.0])
    make_sweep(tmp_path / "bad", [600.0, 610.0, 590.0, 605.0])
    assert history.compare_dirs(tmp_path / "bad", tmp_path / "good") == 1
    assert "REGRESSION" in capsys.readouterr().out
    assert history.compare_dirs(tmp_path / "good", tmp_path / "bad") == 0
    assert "improvement" in capsys.readouterr().out


def test_history_rows_and_last_good_night(tmp_path):
    hist = tmp_path / "history.csv"
    night1 = make_sweep(tmp_path / "n1", [988.0, 990.0, 986.0, 989.0])
    r1 = rep.build(night1)
    r1["generated"] = "2026-12-01T00:00:00"
    history.append_history(hist, night1, r1)
    night2 = make_sweep(tmp_path / "n2", [700.0, 710.0, 690.0, 705.0], status="failed")
    r2 = rep.build(night2)
    r2["generated"] = "2026-12-02T00:00:00"
    history.append_history(hist, night2, r2)
    rows = history.read_history(hist)
    assert len(rows) == 2 and rows[0]["paper"] == "drqv2" and rows[0]["task"] == "cartpole_balance"
    assert set(history.HISTORY_COLUMNS) <= set(rows[0])
    # night 2 had a failed run: the last good night before night 3 is night 1
    good = history.last_good_night(rows, "drqv2", "nightly", "2026-12-03T00:00:00")
    assert float(good[("drqv2", "cartpole_balance")]["value"]) == pytest.approx(988.25)


def make_lidar_sweep(root: Path, arm: str, curves: list[list[tuple[float, float]]], budget=20_000, tier="nightly"):
    """Lidar runs whose eval.csv rows carry (return_mean, random_return_mean) per evaluation."""
    proto = protocols.load_paper("lidar")
    settings = proto.resolve(tier, arm, "toy").as_dict()
    for seed, curve in enumerate(curves):
        d = root / "lidar" / tier / arm / "toy" / f"seed_{seed}"
        d.mkdir(parents=True)
        (d / "manifest.json").write_text(json.dumps({
            "paper": "lidar", "tier": tier, "arm": arm, "task": "toy", "seed": seed, "budget": budget,
            "action_repeat": 1, "settings": settings, "git_commit": "abc", "versions": {}, "device_name": "cpu"}))
        step = budget // (len(curve) - 1)
        rows = ["env_steps,agent_steps,updates,return_mean,random_return_mean,wall_s,corner_fraction"]
        rows += [f"{i * step},{i * step},{i * step},{p[0]},{p[1]},{i},{p[2] if len(p) > 2 else ''}"
                 for i, p in enumerate(curve)]
        (d / "eval.csv").write_text("\n".join(rows) + "\n")
        (d / "done.json").write_text(json.dumps({"status": "ok", "wall_s": 10.0, "env_steps": budget}))
    return root / "lidar" / tier


def test_lidar_steps_to_random_reads_each_evaluations_random_return(tmp_path):
    # Beta reaches the random planner's return at the 2nd, 3rd and 2nd evaluation (5k, 10k, 5k steps);
    # the returns alone are never above the *first* random value, so a fixed threshold would miss it.
    beats = [[(-0.70, -0.60), (-0.58, -0.58), (-0.55, -0.54)],
             [(-0.70, -0.60), (-0.60, -0.58), (-0.55, -0.56)],
             [(-0.70, -0.60), (-0.57, -0.58), (-0.56, -0.57)]]
    beats = [c + [(-0.55, -0.56)] * 2 for c in beats]
    row = check_row(rep.build(make_lidar_sweep(tmp_path / "a", "beta", beats)), "beta_steps_to_random@20k")
    assert row["threshold_column"] == "random_return_mean"
    # the check's statistic is the mean: (5k + 10k + 5k) / 3, its t-interval clipped at 0 steps
    assert row["observed"]["value"] == pytest.approx(20_000 / 3) and row["observed"]["censored"] == 0
    assert row["verdict"] == "replicated", row["reason"]  # within the thesis' ~230k steps

    never = [[(-0.70, -0.60)] + [(-0.58, -0.57)] * 4 for _ in range(3)]
    row = check_row(rep.build(make_lidar_sweep(tmp_path / "b", "beta", never)), "beta_steps_to_random@20k")
    assert row["observed"]["censored"] == 3 and row["verdict"] == "inconclusive"  # not yet, at 20k of 230k
    # never within the thesis' whole training: censored steps have no mean, so the median decides,
    # and the paper tier's 5 seeds are one short of any distribution-free interval for it...
    tier = make_lidar_sweep(tmp_path / "c", "beta", never + never[:2], budget=230_000, tier="paper")
    row = check_row(rep.build(tier), "beta_steps_to_random@230k")
    assert row["verdict"] == "inconclusive" and "needs 6 seeds" in row["reason"], row["reason"]
    # ... while 6 seeds that all never crossed put the median beyond the band: a miss
    tier = make_lidar_sweep(tmp_path / "d", "beta", never * 2, budget=230_000, tier="paper")
    row = check_row(rep.build(tier), "beta_steps_to_random@230k")
    assert row["verdict"] == "not_replicated", row["reason"]


def test_lidar_deterministic_planners_are_expected_never_to_reach_random(tmp_path):
    """DDPG's band [230k, 230k] says "not within the thesis' training": never crossing cannot
    contradict it (inconclusive), crossing early does (not replicated)."""
    never = [[(-0.70, -0.60)] + [(-0.58, -0.57)] * 4 for _ in range(5)]  # the paper tier's 5 seeds
    tier = make_lidar_sweep(tmp_path / "a", "ddpg", never, budget=230_000, tier="paper")
    row = check_row(rep.build(tier), "ddpg_steps_to_random@230k")
    assert row["observed"]["censored"] == 5 and row["verdict"] == "inconclusive", row["reason"]
    early = [[(-0.70, -0.60), (-0.50, -0.57)] + [(-0.50, -0.57)] * 3 for _ in range(5)]
    tier = make_lidar_sweep(tmp_path / "b", "ddpg", early, budget=230_000, tier="paper")
    row = check_row(rep.build(tier), "ddpg_steps_to_random@230k")
    assert row["observed"]["value"] == 57_500 and row["verdict"] == "not_replicated", row["reason"]


def test_lidar_steps_to_random_without_the_column_is_inconclusive(tmp_path):
    tier = make_lidar_sweep(tmp_path, "beta", [[(-0.6, -0.7)] * 5] * 3)
    for f in tier.rglob("eval.csv"):
        lines = f.read_text().splitlines()
        f.write_text("\n".join(",".join(x for i, x in enumerate(line.split(",")) if i != 4) for line in lines) + "\n")
    row = check_row(rep.build(tier), "beta_steps_to_random@20k")
    assert row["verdict"] == "inconclusive" and "random_return_mean" in row["reason"]


def test_a_check_on_another_eval_column_reads_that_column(tmp_path):
    """corner_fraction@20000 reads eval.csv's corner_fraction, not the return: DDPG with Gaussian
    noise that collapsed into the corners passes the collapse check, one that did not fails it."""
    collapsed = [[(-0.6, -0.6, 0.1)] * 4 + [(-0.6, -0.6, 0.9)]] * 3  # the nightly tier's 3 seeds
    spread = [[(-0.6, -0.6, 0.1)] * 4 + [(-0.6, -0.6, 0.05)]] * 3
    for curves, verdict in ((collapsed, "replicated"), (spread, "not_replicated")):
        tier = make_lidar_sweep(tmp_path / verdict, "ddpg_gaussian", curves)
        row = check_row(rep.build(tier), "ddpg_gaussian_corner_collapse@20k")
        assert row["verdict"] == verdict, row["reason"]



def test_a_window_metric_averages_the_evaluations_it_spans(tmp_path):
    """``return@80000..100000``: the mean of the 80k, 90k and 100k evaluations, not the last alone."""
    curve = [(0, 5.0), (70_000, 400.0), (80_000, 200.0), (90_000, 160.0), (100_000, 90.0)]
    evals = [{"env_steps": str(f), "return_mean": str(v)} for f, v in curve]
    run = rep.Run("drq", "cartpole_swingup", 0, tmp_path, {"budget": 100_000}, {"status": "ok", "env_steps": 100_000}, evals)
    assert protocols.metric_span("return@100000") == (None, 100_000)
    assert protocols.metric_span("return@80000..100000") == (80_000, 100_000)
    assert rep._value_at(run, 100_000, 10_000) == 90.0
    assert rep._value_at(run, 100_000, 10_000, start=80_000) == pytest.approx(150.0)
    short = rep.Run("drq", "cartpole_swingup", 1, tmp_path, {"budget": 100_000}, {"status": "ok", "env_steps": 90_000}, evals[:-1])
    assert rep._value_at(short, 100_000, 10_000, start=80_000) is None  # the window is not complete


def test_nightly_runs_each_papers_ci_tier_as_well(tmp_path, monkeypatch, capsys):
    """Per-commit CI runs some ci tiers only at a smoke budget: the nightly job runs their gates."""
    calls = []

    def fake_paper(paper, args):
        tier, out = args[args.index("--tier") + 1], Path(args[args.index("--out") + 1])
        calls.append((paper, tier))
        rep.write(make_sweep(out, [988.0, 990.0], tier=tier))
        return 0

    monkeypatch.setattr(paper_sweep, "cmd_paper", fake_paper)
    assert nightly.main(["--papers", "drqv2", "--out", str(tmp_path)]) == 0
    assert calls == [("drqv2", "ci"), ("drqv2", "nightly")]
    rows = history.read_history(tmp_path / "history.csv")
    assert {r["tier"] for r in rows} == {"ci", "nightly"}


def test_the_report_says_what_each_run_is(tmp_path):
    """Issue 28, item 4: no done.json and no live lock is *interrupted* (at the frames train.csv
    logged, with or without a checkpoint), a live lock is *running*; rows never print nan or an
    infinite interval, and no sentence counts zero things."""
    import json
    import os
    import socket

    from tests.helpers import write_run

    root = tmp_path
    write_run(root, "drqv2", "nightly", "drqv2", "cartpole_balance", 0, [(0, 10.0), (20_000, 500.0)], "ok",
              budget=20_000)
    stopped = write_run(root, "drqv2", "nightly", "drqv2", "cartpole_balance", 1, [(0, 10.0)], "running",
                        budget=20_000) / "drqv2" / "cartpole_balance" / "seed_1"
    (stopped / "train.csv").write_text("env_steps,loss\n500,1.0\n549,0.9\n")
    (stopped / "checkpoint.pt").write_bytes(b"x")
    live = write_run(root, "drqv2", "nightly", "drqv2", "cartpole_balance", 2, [(0, 10.0)], "running",
                     budget=20_000) / "drqv2" / "cartpole_balance" / "seed_2"
    (live / ".lock").write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": "now"}))
    tier = root / "drqv2" / "nightly"
    report = rep.write(tier)
    runs = {r["seed"]: r for r in report["run_list"]}
    assert runs[1]["status"] == "interrupted" and runs[1]["env_steps"] == 549 and runs[1]["checkpoint"]
    assert runs[1]["state"] == "interrupted at 549 env steps, checkpoint kept (--resume continues it)"
    assert runs[2]["status"] == "running" and f"pid {os.getpid()}" in runs[2]["state"]
    assert report["runs"]["interrupted"] == 1 and report["runs"]["running"] == 1
    md = (tier / "report.md").read_text()
    assert "seed_1: interrupted at 549 env steps, checkpoint kept" in md
    import re

    assert not re.search(r"\bnan\b", md) and "[-inf" not in md and "inf]" not in md
    body = md.split("\n", 1)[1]  # the first line is the contract's, for scripts: "0 replicated / 0 checks"
    assert "0 check" not in body and "0 required" not in body and "**No check applies to this sweep**" in body


def test_a_value_without_an_interval_says_why():
    from reports import checks as C

    one = C.value_check([63.2], 987.4, (962.4, 1012.4))
    assert C.display(one) == "63.2 (1 seed: no interval)"
    none = C.value_check([], 987.4, (962.4, 1012.4))
    assert "nan" not in C.display(none) and C.display(none).startswith("no value")
