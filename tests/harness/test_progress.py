"""Progress you can read (issue 16, item 2): a run bar that names its phase (seeding, training,
evaluating N/M), shows the latest evaluation and an ETA from the phase it is in, redraws by time
on a terminal and prints plain lines otherwise; a sweep line with runs done, failures and an ETA."""

import io

from harness import progress
from harness.progress import RunProgress, SweepProgress


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_plain_lines_name_the_phase_the_evaluation_and_an_eta_from_the_phase():
    out, clock = io.StringIO(), Clock()
    bar = RunProgress("drqv2/ci/drqv2/cartpole_balance/seed_0", 10_000, 0, False, eval_episodes=2,
                      seed_frames=1000, eval_every=5000, stream=out, tty=False, clock=clock)
    bar.begin_eval(0)
    progress.eval_episode_done()  # what a trainer's evaluation loop calls
    assert "evaluating 1/2" in bar.line()
    clock.t = 4.0
    bar.end_eval({"env_steps": 0, "return_mean": 12.34})
    for f in range(100, 1001, 100):  # seeding at 100 frames/s
        clock.t += 1.0
        bar.update(f, updates=0)
    assert bar.phase == "seeding"
    for f in range(1100, 5001, 100):  # training at 50 frames/s
        clock.t += 2.0
        bar.update(f, updates=f // 100)
    assert bar.phase == "training"
    eta, to = bar.eta()
    # 5000 frames left at 50 frames/s, plus two more evaluations of 4 s each
    assert to == "to the end" and abs(eta - (5000 / 50 + 2 * 4.0)) < 1e-6
    bar.close()
    text = out.getvalue()
    assert "seed_0: evaluating 0/2" in text
    assert "evaluation at 0 frames: return 12.3" in text
    assert "| seeding |" not in text and ": seeding | " in text and ": training | " in text
    assert "eval 12.3 at 0" in text.splitlines()[-1]  # the latest evaluation stays on the line
    assert "ETA" in text and "\r" not in text


def test_seeding_eta_is_to_the_end_of_the_seed_phase():
    clock = Clock()
    bar = RunProgress("r", 100_000, 0, False, seed_frames=4000, stream=io.StringIO(), tty=False, clock=clock)
    for f in range(200, 2001, 200):
        clock.t += 1.0
        bar.update(f, updates=0)
    eta, to = bar.eta()
    assert to == "to the end of seeding" and abs(eta - 2000 / 200) < 1e-6
    assert "ETA 0:00:10 to the end of seeding" in bar.line()


def test_terminal_bar_redraws_by_time_not_by_frames():
    out, clock = io.StringIO(), Clock()
    bar = RunProgress("r", 10_000, 0, False, stream=out, tty=True, clock=clock, ticker=False)
    bar.update(10, updates=0)
    first = out.getvalue().count("\r")
    for f in range(11, 60):  # many steps inside one second: no redraw
        clock.t += 0.01
        bar.update(f, updates=0)
    assert out.getvalue().count("\r") == first
    clock.t += 1.0
    bar.update(61, updates=0)
    assert out.getvalue().count("\r") == first + 1
    bar.close()
    assert out.getvalue().endswith("\n")


def test_quiet_prints_nothing():
    out = io.StringIO()
    bar = RunProgress("r", 100, 0, True, stream=out, tty=False)
    bar.update(50, updates=1)
    bar.begin_eval(50)
    bar.end_eval({"return_mean": 1.0})
    bar.close()
    assert out.getvalue() == ""


def test_sweep_line_counts_runs_failures_and_eta():
    out, clock = io.StringIO(), Clock()
    s = SweepProgress(4, stream=out, clock=clock)
    s.run_done("a/seed_0", "ok", skipped=True)
    assert "[sweep] 1/4 runs done (1 skipped, finished before), 0 failed, ETA ?" in out.getvalue()
    clock.t = 100.0
    s.run_done("a/seed_1", "failed")
    line = out.getvalue().splitlines()[-1]
    assert line.startswith("[sweep] 2/4 runs done") and "1 failed" in line and "ETA 0:03:20" in line
    assert line.endswith("a/seed_1: failed")


def test_a_real_run_prints_plain_progress_when_not_a_tty(tmp_path, capsys):
    from harness.runner import execute
    from replications import PAPERS
    from tests.helpers import tiny_spec

    assert execute(tiny_spec(tmp_path, budget=2000), PAPERS["drqv2"].build_trainer) == "ok"
    err = capsys.readouterr().err
    assert "seed_0: evaluating 0/1" in err and "evaluation at 0 frames: return" in err
    assert ": seeding | " in err and ": training | " in err and "\r" not in err


def test_the_first_evaluation_has_an_eta_and_moves_inside_an_episode():
    """Issue 28: `evaluating 1/10 (0:05:20) | 0/100k frames | ETA ?` for the whole first
    evaluation (10 pixel episodes at frame 0). Now: the steps inside the episode show, and the
    evaluation's ETA comes from the rate so far (the episode's limit bounds the first), then from
    the episodes done."""
    clock = Clock()
    bar = RunProgress("r", 100_000, 0, False, eval_episodes=10, seed_frames=4000, eval_every=20_000,
                      stream=io.StringIO(), tty=False, clock=clock, eval_episode_steps=500)
    bar.begin_eval(0)
    assert bar.eta() == (None, "")
    for _ in range(100):  # 100 agent steps in 12.5 s
        clock.t += 0.125
        progress.eval_step_done()
    assert "evaluating 0/10 (0:00:12, episode 1 at 100 steps)" in bar.line()
    eta, to = bar.eta()
    assert to == "to the end of this evaluation" and abs(eta - (10 * 500 - 100) * 0.125) < 1e-6
    for _ in range(400):
        clock.t += 0.125
        progress.eval_step_done()
    progress.eval_episode_done()  # the first episode: 500 steps in 62.5 s
    eta, _ = bar.eta()
    assert abs(eta - 9 * 62.5) < 1e-6 and "ETA 0:09:22 to the end of this evaluation" in bar.line()
    bar.end_eval({"env_steps": 0, "return_mean": 1.0})
    bar.close()


def test_an_evaluation_after_training_adds_its_eta_to_the_runs():
    clock = Clock()
    bar = RunProgress("r", 10_000, 0, False, eval_episodes=2, seed_frames=0, eval_every=5000,
                      stream=io.StringIO(), tty=False, clock=clock, eval_episode_steps=100)
    for f in range(100, 5001, 100):  # training at 50 frames/s
        clock.t += 2.0
        bar.update(f, updates=f // 100)
    bar.begin_eval(5000)
    for _ in range(100):
        clock.t += 0.125
        progress.eval_step_done()
    progress.eval_episode_done()  # 12.5 s an episode: one more left
    eta, to = bar.eta()
    assert to == "to the end" and abs(eta - (12.5 + 5000 / 50)) < 1e-6
    bar.close()
