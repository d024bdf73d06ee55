"""Cost before you start (issue 16, item 1): the plan ends with a summary (runs, frames, updates,
replay memory, device) and an estimated wall time from a short, cached measurement; over 24 h a
warning names the alternatives; the per-run lines collapse to a table unless asked for."""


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
    assert code == 0 and len(fake_measure) == 1 and "(cached)" in out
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
