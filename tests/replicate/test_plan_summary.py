"""Cost before you start (issue 16, item 1): the plan ends with a summary (runs, frames, updates,
replay memory, device) and an estimated wall time from a short, cached measurement; over 24 h a
warning names the alternatives; the per-run lines collapse to a table unless asked for."""

import os

import pytest

from harness import estimate
from replicate import cli


@pytest.fixture
def fake_measure(monkeypatch, tmp_path):
    calls = []

    def measure(build_trainer, spec, threads, max_s=estimate.MEASURE_SECONDS):
        calls.append((spec.arm, threads))
        return estimate.Measurement(frame_s=0.001, update_s=0.5, threads=threads, measured="now")

    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("REPLICATE_NO_ESTIMATE", raising=False)
    monkeypatch.setattr(estimate, "measure", measure)
    return calls


def run_cli(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_dry_run_ends_with_a_summary_and_an_estimate(fake_measure, capsys):
    code, out, _ = run_cli(["drqv2", "--tier", "ci", "--dry-run", "--workers", "2"], capsys)
    assert code == 0
    lines = out.splitlines()
    summary = next(ln for ln in lines if ln.startswith("summary:"))
    assert "5 run(s)" in summary and "500k frames = 62.5k agent steps" in summary and "30k updates" in summary
    assert "GiB a run" in summary and "for 2 at once" in summary
    assert any(ln.startswith("device: cpu") and "backend local, 2 worker(s)" in ln for ln in lines)
    # a run (ci tier): 100k frames + 6 evaluations x 5 episodes x 1000 frames at 1 ms, 6k updates at 0.5 s
    run_s = (100_000 + 6 * 5 * 1000) * 0.001 + 6000 * 0.5
    est = next(ln for ln in lines if ln.startswith("estimate:"))
    # 5 equal runs on 2 workers, longest first onto the least loaded: 3 runs one after another
    assert f"about {estimate.duration(3 * run_s)} on this machine for the 5 run(s) left, at 2 worker(s)" in est
    assert "WARNING" not in out and fake_measure == [("drqv2", 1)]  # one arm measured, at a worker's threads


def test_the_measurement_is_cached(fake_measure, capsys):
    run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    code, out, _ = run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    assert code == 0 and len(fake_measure) == 1 and "(cached, measured " in out
    run_cli(["drqv2", "--tier", "ci", "--dry-run", "--set", "agent.lr=3e-4"], capsys)
    assert [a for a, _ in fake_measure] == ["drqv2", "drqv2+lr=3e-4"]  # other settings: measured anew


def test_a_long_sweep_warns_with_the_alternatives(fake_measure, capsys):
    code, out, _ = run_cli(["drqv2", "--budget", "100k", "--tasks", "cartpole_swingup", "walker_walk", "--seeds", "0-9",
                            "--dry-run"], capsys)
    assert code == 0
    warning = next(ln for ln in out.splitlines() if ln.startswith("WARNING"))
    assert "over 24 h" in warning and "--tier ci" in warning and "--device cuda" in warning
    assert "--backend slurm" in warning and "--backend ray" in warning


def test_many_runs_collapse_to_a_table_unless_asked(fake_measure, capsys):
    args = ["drqv2", "--budget", "100k", "--tasks", "cartpole_swingup", "walker_walk", "--seeds", "0-9", "--dry-run",
            "--no-estimate"]
    code, out, _ = run_cli(args, capsys)
    assert code == 0 and "20 run(s)" in out and "/seed_3:" not in out
    assert any("drqv2" in ln and "walker_walk" in ln and "0-9" in ln and "50k" in ln for ln in out.splitlines())
    assert "--plan-detail lists every run" in out and "estimate: skipped" in out and not fake_measure
    code, out, _ = run_cli(args + ["--plan-detail"], capsys)
    assert "drqv2/paper/drqv2/walker_walk/seed_3: 100k env steps = 50k agent steps x action repeat 2" in out


def test_a_failing_measurement_never_stops_the_plan(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path))
    monkeypatch.delenv("REPLICATE_NO_ESTIMATE", raising=False)
    monkeypatch.setattr(estimate, "measure", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("no GL")))
    code, out, _ = run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    assert code == 0 and "estimate: could not measure drqv2: RuntimeError: no GL" in out


def test_measure_times_a_real_trainer_briefly(tmp_path):
    """The measurement itself, on a tiny DrQ-v2 run: a seed phase and a few updates, in seconds."""
    from harness.sweep import PlannedRun
    from replications import PAPERS
    from tests.helpers import tiny_spec

    spec = tiny_spec(tmp_path)
    m = estimate.measure(PAPERS["drqv2"].build_trainer, spec, threads=1, max_s=30)
    assert m.frame_s > 0 and m.update_s is not None and m.update_s > 0
    # several samples each, the median kept with its spread, and the conditions they were taken in
    assert len(m.update_samples) >= 2 and min(m.update_samples) <= m.update_s <= max(m.update_samples)
    assert len(m.frame_samples) >= 2 and m.at is not None and m.cores and (m.load is not None) == hasattr(os, "getloadavg")
    run = PlannedRun(spec, 3000, 375, 8, 100, 0)
    assert estimate.run_seconds(run, m) == pytest.approx((3000 + 4 * 1 * 1000) * m.frame_s + 100 * m.update_s)
    assert not any(tmp_path.iterdir())  # a scratch directory, not the run's


def test_makespan_spreads_runs_over_workers():
    assert estimate.makespan([4, 3, 2, 1], 2) == 5 and estimate.makespan([5], 4) == 5
    assert estimate.makespan([1, 1, 1, 1], 1) == 4


def test_a_real_start_prints_the_summary_before_any_run(fake_measure, monkeypatch, tmp_path, capsys):
    seen = []

    def fake_run(runs, *a, **k):
        seen.append(capsys.readouterr().err)  # what was printed before the runs were handed over
        return {r.spec.key: "ok" for r in runs}

    summary = {"replicated": 0, "not_replicated": 0, "inconclusive": 0, "checks": 0}
    monkeypatch.setattr("harness.sweep.run", fake_run)
    monkeypatch.setattr("reports.report.write", lambda d: {"summary": summary})
    monkeypatch.setattr("reports.report.failed", lambda report: False)
    code = cli.main(["drqv2", "--tier", "ci", "--seeds", "0", "--budget", "4k", "--out", str(tmp_path)])
    assert code == 0 and len(seen) == 1
    assert "summary: 1 run(s)" in seen[0] and "estimate: about" in seen[0] and fake_measure
    code = cli.main(["drqv2", "--tier", "ci", "--seeds", "0", "--budget", "4k", "--out", str(tmp_path), "--quiet"])
    assert "estimate: skipped" in seen[1] and len(fake_measure) == 1  # scripts (--quiet) do not measure


# ------------------------------------------------------------------ issue 28, item 2: conditions
@pytest.fixture
def conditions(monkeypatch):
    """The machine's load and the clock, as the estimate reads them."""
    state = {"load": 3.0, "t": 1_000_000.0}
    monkeypatch.setattr(estimate, "load_average", lambda: state["load"])
    monkeypatch.setattr(estimate, "now", lambda: state["t"])
    return state


def test_a_cached_figure_is_reused_only_at_a_comparable_load_and_for_a_bounded_time(fake_measure, conditions, capsys):
    run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    conditions.update(load=4.5, t=conditions["t"] + 3600)  # an hour later, about as busy
    _, out, _ = run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    assert len(fake_measure) == 1
    line = next(ln for ln in out.splitlines() if ln.startswith("measured:"))
    assert "cached, measured 60 min ago" in line and "at load 3.0" in line and "load now 4.5" in line
    conditions.update(load=12.0)  # far busier: the figure would be wrong here
    _, out, _ = run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    assert len(fake_measure) == 2 and "measured now (the cached one was taken at load 3.0, now 12.0)" in out
    conditions.update(t=conditions["t"] + estimate.CACHE_MAX_AGE_S + 1)  # same load, but too old
    _, out, _ = run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    assert len(fake_measure) == 3 and "the cached one was 3.0 days old" in out


def test_the_plan_prints_each_figure_with_its_spread(conditions, monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("REPLICATE_NO_ESTIMATE", raising=False)
    monkeypatch.setattr(estimate, "measure", lambda *a, **k: estimate.Measurement(
        0.002, 0.61, 1, "2026-12-18T15:02:00+0000", update_samples=(0.55, 0.61, 0.8), frame_samples=(0.0018, 0.0024),
        load=4.2, at=conditions["t"], cores=2))
    _, out, _ = run_cli(["drqv2", "--tier", "ci", "--dry-run"], capsys)
    line = next(ln for ln in out.splitlines() if ln.startswith("measured:"))
    assert "2 ms a frame [1.8-2.4 over 2]" in line and "0.61 s an update [0.55-0.8 over 3]" in line
    assert "2026-12-18T15:02:00+0000 at load 4.2 on 2 cores" in line


def test_comparable_loads():
    assert estimate.comparable_load(3.0, 5.0) and not estimate.comparable_load(1.0, 12.0)
    assert not estimate.comparable_load(None, 1.0) and estimate.comparable_load(0.0, 0.9)


def test_a_start_estimated_over_a_week_asks_on_a_terminal(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("REPLICATE_NO_ESTIMATE", raising=False)
    monkeypatch.setattr(estimate, "measure", lambda *a, **k: estimate.Measurement(0.001, 400.0, 1, "now"))
    ran, asked = [], []
    monkeypatch.setattr("harness.sweep.run", lambda runs, *a, **k: ran.append(runs) or {r.spec.key: "ok" for r in runs})
    monkeypatch.setattr("reports.report.write", lambda d: {"summary": {"replicated": 0, "not_replicated": 0,
                                                                      "inconclusive": 0, "checks": 0}})
    monkeypatch.setattr("reports.report.failed", lambda report: False)
    monkeypatch.setattr("sys.stdin.isatty", lambda: True)
    monkeypatch.setattr("builtins.input", lambda prompt: asked.append(prompt) or "n")
    args = ["drqv2", "--tier", "ci", "--seeds", "0", "--out", str(tmp_path / "runs")]
    code, _, err = run_cli(args, capsys)
    assert code == 0 and not ran and "days on this machine; start it?" in asked[0] and "not started" in err
    code, _, _ = run_cli(args + ["--yes"], capsys)
    assert code == 0 and len(ran) == 1 and len(asked) == 1
