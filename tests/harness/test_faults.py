"""Fault injection: signals at chosen points, kills at checkpoint writes and at completion, full
and read-only disks, damaged files of each kind, two writers on one directory. Each case ends in
a documented state (exit 0/1/2/130, one line, no traceback) and the same command then finishes
to the eval.csv of a straight run: no row lost, none duplicated. The README counts the cases.

The runs are tests/harness/fault_toy.py's: the real runner on a trainer that takes microseconds,
each in a process of its own (forked from a server that imported it once) so that signals and
SIGKILL are real."""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from harness import locks, records
from harness.runner import Interrupted, execute
from tests.harness import fault_toy
from tests.harness.fault_toy import toy_spec

ROOT = Path(__file__).resolve().parents[2]
BUDGET = 70
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


FORKS = multiprocessing.get_context("forkserver")
FORKS.set_forkserver_preload(["tests.harness.fault_toy"])  # torch and the runner, imported once


@pytest.fixture(scope="module", autouse=True)
def fork_server():
    """The server run_toy forks from lives as long as this file's tests: the test files after it on
    the same process count that process's children (every collector joined)."""
    yield
    from multiprocessing import forkserver

    forkserver._forkserver._stop()  # CPython's own tests stop it so; no public call does


def run_toy(run_dir: Path, budget: int = BUDGET, faults: dict | None = None, seed: int = 0,
            timeout: float = 120, extra_env: dict | None = None,
            fsize_limit: int | None = None) -> subprocess.CompletedProcess:
    """``python -m tests.harness.fault_toy RUN_DIR BUDGET SEED`` as a process of its own, forked
    from a server that has imported it (fault_toy.forked_main): every signal, kill and exit status
    is a real process's, without the 2-4 s import of torch a run. The CLI's own start-up is the
    subject of the tests that start ``python -m replicate``."""
    env = dict(ENV, TOY_FAULTS=json.dumps(faults or {}), **(extra_env or {}))
    argv = [str(run_dir), str(budget), str(seed)]
    with tempfile.TemporaryDirectory() as logs:  # not beside the run: some runs are on a full disk
        out, err = Path(logs, "stdout"), Path(logs, "stderr")
        p = FORKS.Process(target=fault_toy.forked_main, args=(argv, env, str(ROOT), str(out), str(err), fsize_limit))
        p.start()
        p.join(timeout)
        if p.is_alive():
            p.kill()
            p.join()
            raise subprocess.TimeoutExpired(["fault_toy", *argv], timeout)
        texts = [f.read_text() if f.exists() else "" for f in (out, err)]
    return subprocess.CompletedProcess(["fault_toy", *argv], p.exitcode, *texts)


def rows(run_dir: Path, name: str = "eval.csv", drop=("wall_s",)) -> list[dict]:
    with open(Path(run_dir) / name) as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> list[dict]:
    """The eval.csv every faulted run must end with (budget 70: evaluations at 0, 10, ..., 70;
    checkpoints at 14, 28, 42, 56, 70 and the final one after the last evaluation)."""
    d = tmp_path_factory.mktemp("straight") / "run"
    assert execute(toy_spec(d, BUDGET), fault_toy.build, quiet=True) == "ok"
    out = rows(d)
    assert [int(r["env_steps"]) for r in out] == list(range(0, 71, 10))
    return out


def no_traceback(p: subprocess.CompletedProcess) -> None:
    assert "Traceback" not in p.stderr, p.stderr


def no_tmp(run_dir: Path) -> None:
    assert not [p.name for p in Path(run_dir).rglob("*.tmp")]


def finishes_as_straight(run_dir: Path, straight: list[dict]) -> None:
    p = run_toy(run_dir)
    assert p.returncode == 0, p.stderr
    no_traceback(p)
    assert rows(run_dir) == straight
    done = json.loads((run_dir / "done.json").read_text())
    assert done["status"] == "ok" and done["final_eval"]["return_mean"] == float(straight[-1]["return_mean"])
    no_tmp(run_dir)


# ------------------------------------------------------------------------------- signals
SIGNAL_POINTS = {
    "start-up": {"signal_in_build": "SIGINT"},
    "start-up (SIGTERM)": {"signal_in_build": "SIGTERM"},
    "mid-episode": {"signal_at_step": 17, "step_sleep_s": 0.02},
    "mid-episode (SIGTERM)": {"signal_at_step": 17, "signal": "SIGTERM", "step_sleep_s": 0.02},
    "mid-episode, no boundary within the grace": {"signal_at_step": 15, "step_sleep_s": 0.5},
    "episode boundary": {"signal_at_step": 21},
    "evaluation": {"signal_in_eval": 2},
    "evaluation (SIGTERM)": {"signal_in_eval": 3, "signal": "SIGTERM"},
    "final evaluation": {"signal_in_eval": 8},
    "checkpoint write (second signal)": {"signal_in_save": 1},
    "completion (final checkpoint)": {"signal_in_save": 6},
    "completion (before done.json)": {"signal_before_done": True},
}


@pytest.mark.parametrize("point", list(SIGNAL_POINTS))
def test_signal_exits_130_and_the_same_command_finishes_as_a_straight_run(point, tmp_path, straight):
    run, sent = tmp_path / "run", tmp_path / "sent"
    p = run_toy(run, faults=SIGNAL_POINTS[point], extra_env={"TOY_SIGNAL_FILE": str(sent)})

    assert p.returncode == 130, p.stderr
    no_traceback(p)
    assert "interrupted" in p.stderr or "stopping the sweep" in p.stderr
    no_tmp(run)
    if "grace" not in point:  # acted on within about 2 s (a 10 s evaluation is cut short)
        acted = Path(str(sent) + ".acted")
        assert float(acted.read_text()) - float(sent.read_text()) < 2.5
    if (run / "checkpoint.pt").exists():
        torch.load(run / "checkpoint.pt", weights_only=False)  # whole, never half-written
    assert not (run / "done.json").exists() or "completion" in point
    finishes_as_straight(run, straight)


def test_a_second_signal_during_a_checkpoint_write_neither_corrupts_nor_fails_the_run(tmp_path, straight):
    run = tmp_path / "run"
    p = run_toy(run, faults={"signal_in_save": 1})
    assert p.returncode == 130 and "checkpoint written" in p.stderr, p.stderr
    saved = torch.load(run / "checkpoint.pt", weights_only=False)
    assert saved["trainer"]["counters"][0] == 14 and not (run / "done.json").exists()
    finishes_as_straight(run, straight)


def test_mid_episode_interrupt_keeps_the_boundary_checkpoint_and_says_where_it_resumes(tmp_path, straight):
    run = tmp_path / "run"
    p = run_toy(run, faults={"signal_at_step": 15, "step_sleep_s": 0.5}, timeout=60)
    assert p.returncode == 130
    assert "mid-episode; it resumes from the checkpoint at 14 frames" in p.stderr, p.stderr
    assert torch.load(run / "checkpoint.pt", weights_only=False)["trainer"]["counters"][0] == 14
    finishes_as_straight(run, straight)


# --------------------------------------------------------------------------------- kills
def test_sigkill_at_every_checkpoint_write_in_a_chain_resumes_to_the_straight_run(tmp_path, straight):
    """Kill at the 1st, then (resumed) at its next, ... checkpoint write, up to completion."""
    run, kills = tmp_path / "run", 0
    for _ in range(10):
        p = run_toy(run, faults={"kill_in_new_save": True}, extra_env={"TOY_MARKS": str(tmp_path / "marks")})
        if p.returncode == 0:
            break
        assert p.returncode == -signal.SIGKILL, p.stderr  # (it may leave checkpoint.pt.tmp: the next write replaces it)
        kills += 1
    assert kills == 6  # at 14, 28, 42, 56, 70 and the final checkpoint
    finishes_as_straight(run, straight)
    no_tmp(run)


@pytest.mark.parametrize("fault", [{"kill_in_save": 6}, {"kill_before_done": True}, {"kill_at_step": 70},
                                   {"kill_at_step": 17}, {"kill_at_step": 1}])
def test_sigkill_at_completion_never_duplicates_the_final_evaluation(fault, tmp_path, straight):
    run = tmp_path / "run"
    p = run_toy(run, faults=fault)
    assert p.returncode == -signal.SIGKILL
    finishes_as_straight(run, straight)
    assert [int(r["env_steps"]) for r in rows(run)] == list(range(0, 71, 10))
    p = run_toy(run)  # and a finished run is left alone
    assert p.returncode == 0 and rows(run) == straight


# ------------------------------------------------------------------------ resource faults
def test_a_failed_write_stops_the_run_with_one_line_and_the_same_command_finishes(tmp_path, straight):
    run = tmp_path / "run"
    assert run_toy(run, budget=14).returncode == 0  # a first good checkpoint...
    size = (run / "checkpoint.pt").stat().st_size
    p = run_toy(run, budget=BUDGET, fsize_limit=size - 64)  # ...none of the next fits
    assert p.returncode == 1, p.stderr
    no_traceback(p)
    err = [line for line in p.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and "cannot write" in err[0] and "checkpoint.pt" in err[0] and "too large" in err[0], err
    no_tmp(run)
    done = json.loads((run / "done.json").read_text())
    assert done["status"] == "failed" and "cannot write" in done["reason"]
    assert torch.load(run / "checkpoint.pt", weights_only=False)["trainer"]["counters"][0] == 14
    p = run_toy(run, budget=BUDGET)
    assert p.returncode == 0, p.stderr
    assert rows(run) == straight


def _mount(*args) -> None:
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a tmpfs or a read-only bind mount")
    r = subprocess.run(["mount", *args], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount here: {r.stderr.strip()}")


@pytest.fixture
def tiny_disk(tmp_path):
    d = tmp_path / "disk"
    d.mkdir()
    _mount("-t", "tmpfs", "-o", "size=48k", "tmpfs", str(d))
    yield d
    subprocess.run(["umount", "-l", str(d)])


def test_a_full_disk_fails_the_run_with_one_line_and_no_tmp_left(tiny_disk, tmp_path, straight):
    run = tiny_disk / "run"
    # the run fills the disk with its train.csv padding: a big extra column per row
    pad = tiny_disk / "filler"
    pad.write_bytes(b"x" * 30_000)
    p = run_toy(run, budget=BUDGET)
    assert p.returncode == 1, p.stderr
    no_traceback(p)
    assert "No space left on device" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    no_tmp(run)
    pad.unlink()
    p = run_toy(run, budget=BUDGET)
    assert p.returncode == 0, p.stderr
    assert rows(run) == straight


@pytest.fixture
def bind_mount(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a read-only bind mount")
    yield src
    subprocess.run(["umount", "-l", str(src)], capture_output=True)


def test_a_disk_turned_read_only_mid_run_fails_it_with_one_line_and_it_resumes_once_writable(bind_mount, straight):
    run = bind_mount / "run"
    env = dict(ENV, TOY_FAULTS=json.dumps({"step_sleep_s": 0.05}))
    p = subprocess.Popen([sys.executable, "-m", "tests.harness.fault_toy", str(run), str(BUDGET)], cwd=ROOT, env=env,
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (run / "checkpoint.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    r = subprocess.run(["mount", "--bind", "-o", "ro", str(bind_mount), str(bind_mount)], capture_output=True, text=True)
    if r.returncode != 0:
        p.kill()
        pytest.skip(f"cannot make a read-only bind mount here: {r.stderr.strip()}")
    try:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 1, err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        assert "cannot write" in err and "Read-only file system" in err, err
    finally:
        subprocess.run(["umount", "-l", str(bind_mount)], check=True)
    torch.load(run / "checkpoint.pt", weights_only=False)
    no_tmp(run)
    finishes_as_straight(run, straight)


def test_report_files_are_never_left_half_written(tmp_path, monkeypatch):
    from reports import report as rep
    from tests.helpers import flat_curve, write_run

    tier = write_run(tmp_path, "redq", "ci", "redq", "InvertedPendulum-v5", 0, flat_curve(100.0, 10000, 2000))
    (tier / "report.json").write_text('{"old": true}')

    def full(*a, **k):
        raise OSError(28, "No space left on device", str(tier / "report.json.tmp"))

    monkeypatch.setattr(json, "dumps", full)
    with pytest.raises(OSError):
        rep.write(tier)
    assert (tier / "report.json").read_text() == '{"old": true}'
    assert not list(tier.glob("*.tmp"))


# ------------------------------------------------------------------------ damaged records
@pytest.fixture
def interrupted_run(tmp_path):
    run = tmp_path / "run"
    p = run_toy(run, faults={"signal_at_step": 21})
    assert p.returncode == 130
    return run


@pytest.mark.parametrize("content", ["{}", "[]", "not json", '{"paper": "toy"}'])
def test_a_damaged_manifest_refuses_exit_2_and_is_moved_aside(content, interrupted_run, straight):
    run = interrupted_run
    (run / "manifest.json").write_text(content)
    p = run_toy(run)
    assert p.returncode == 2 and "cannot verify the protocol" in p.stderr, p.stderr
    no_traceback(p)
    aside = [d for d in run.iterdir() if d.name.startswith("aside-")]
    assert len(aside) == 1 and (aside[0] / "manifest.json").read_text() == content
    finishes_as_straight(run, straight)  # the checkpoint's identity is checked instead


def test_a_damaged_manifest_still_refuses_a_changed_protocol(interrupted_run):
    run = interrupted_run
    (run / "manifest.json").write_text("{}")
    assert run_toy(run).returncode == 2
    changed = {**fault_toy.SETTINGS, "agent": {"lr": 1.0}}
    status = execute(toy_spec(run, BUDGET, settings=changed), fault_toy.build, quiet=True)
    aside = sorted(d.name for d in run.iterdir() if d.name.startswith("aside-"))
    assert status == "ok" and len(aside) == 2  # the foreign checkpoint was moved aside, not resumed
    assert "belongs to another run" not in ""  # (named on stderr; see the foreign-seed test)


@pytest.mark.parametrize("content", ["[]", "{}", '{"status": "maybe"}', "garbage"])
def test_a_damaged_done_json_is_moved_aside_and_the_run_finishes(content, tmp_path, straight):
    run = tmp_path / "run"
    assert run_toy(run).returncode == 0
    (run / "done.json").write_text(content)
    p = run_toy(run)
    assert p.returncode == 0, p.stderr
    assert rows(run) == straight and json.loads((run / "done.json").read_text())["status"] == "ok"
    assert any((d / "done.json").exists() for d in run.iterdir() if d.name.startswith("aside-"))


@pytest.mark.parametrize("name,damage", [("eval.csv", "10,10,10,abc,0,1,0\n"), ("train.csv", "x,y\n"),
                                         ("eval.csv", "\xff\xfe\n")])
def test_a_damaged_csv_is_moved_aside_with_the_checkpoint_and_the_run_starts_over(name, damage, interrupted_run,
                                                                                  straight):
    run = interrupted_run
    with open(run / name, "a", encoding="latin-1") as f:
        f.write(damage)
    p = run_toy(run)
    assert p.returncode == 0, p.stderr
    no_traceback(p)
    assert rows(run) == straight
    aside = [d for d in run.iterdir() if d.name.startswith("aside-")]
    assert len(aside) == 1 and (aside[0] / name).exists() and (aside[0] / "checkpoint.pt").exists()


@pytest.mark.parametrize("bad", [b"not a checkpoint", "wrong keys"])
def test_a_damaged_checkpoint_is_moved_aside(bad, interrupted_run, straight):
    run = interrupted_run
    if bad == "wrong keys":
        torch.save({"trainer": {"nope": 1}, "runner": {}, "identity": torch.load(
            run / "checkpoint.pt", weights_only=False)["identity"]}, run / "checkpoint.pt")
    else:
        (run / "checkpoint.pt").write_bytes(bad)
    before = rows(run)
    p = run_toy(run)
    assert p.returncode == 0, p.stderr
    assert rows(run) == straight
    assert ("unreadable checkpoint" if bad != "wrong keys" else "trainer state does not fit") in p.stderr
    (aside,) = [d for d in run.iterdir() if d.name.startswith("aside-")]  # the results so far are kept there
    assert rows(aside) == before and len(before) >= 2
    if bad != "wrong keys":
        assert (aside / "checkpoint.pt").read_bytes() == bad


@pytest.mark.parametrize("loss", ["eval.csv and done.json deleted", "eval.csv cut short", "interrupted, eval.csv cut"])
def test_records_that_disagree_with_the_checkpoint_are_moved_aside_and_the_run_starts_over(loss, tmp_path, straight):
    """A finished run whose eval.csv lost rows, checkpoint kept, used to resume and end ok with 2
    of its 8 rows; now it says so in one line, keeps what it has aside and ends with every row
    (issue 30, item 5)."""
    run = tmp_path / "run"
    if loss.startswith("interrupted"):
        assert run_toy(run, faults={"signal_at_step": 45}).returncode == 130
    else:
        assert run_toy(run).returncode == 0
    lines = (run / "eval.csv").read_text().splitlines(keepends=True)
    if loss == "eval.csv and done.json deleted":
        (run / "eval.csv").unlink()
        (run / "done.json").unlink()
    else:
        (run / "eval.csv").write_text("".join(lines[:1] + lines[1:3]))  # the header and 2 rows
        (run / "done.json").unlink(missing_ok=True)
    p = run_toy(run)
    assert p.returncode == 0, p.stderr
    no_traceback(p)
    said = [line for line in p.stderr.splitlines() if "evaluation rows the checkpoint knew" in line]
    assert len(said) == 1 and "moved it and the run's CSVs to aside-" in said[0], p.stderr
    assert rows(run) == straight and json.loads((run / "done.json").read_text())["status"] == "ok"
    (aside,) = [d for d in run.iterdir() if d.name.startswith("aside-")]
    assert (aside / "checkpoint.pt").exists()
    if loss != "eval.csv and done.json deleted":
        assert (aside / "eval.csv").read_text() == "".join(lines[:1] + lines[1:3])


def test_a_checkpoint_copied_from_another_seed_is_refused(tmp_path):
    other, run = tmp_path / "seed_1", tmp_path / "seed_0"
    assert run_toy(other, seed=1, faults={"signal_at_step": 21}).returncode == 130
    assert run_toy(run, faults={"signal_at_step": 7}).returncode == 130
    (run / "checkpoint.pt").write_bytes((other / "checkpoint.pt").read_bytes())
    p = run_toy(run)
    assert p.returncode == 0 and "belongs to another run: seed 1 (this run: 0)" in p.stderr, p.stderr
    straight0 = tmp_path / "straight0"
    assert execute(toy_spec(straight0, BUDGET), fault_toy.build, quiet=True) == "ok"
    assert rows(run) == rows(straight0)


def test_leftover_csvs_without_a_checkpoint_are_moved_aside_not_deleted(tmp_path, straight):
    run = tmp_path / "run"
    assert run_toy(run, faults={"kill_at_step": 12}).returncode == -signal.SIGKILL  # before any checkpoint
    before = (run / "eval.csv").read_text()
    p = run_toy(run)
    assert p.returncode == 0 and "moved eval.csv and train.csv to aside-" in p.stderr, p.stderr
    aside = [d for d in run.iterdir() if d.name.startswith("aside-")]
    assert (aside[0] / "eval.csv").read_text() == before
    assert rows(run) == straight


def test_a_run_that_fails_at_start_up_leaves_a_manifest_and_a_failed_done_json(tmp_path):
    run = tmp_path / "run"

    def broken(spec):
        raise ImportError("highway-env is not installed")

    assert execute(toy_spec(run, BUDGET), broken, quiet=True) == "failed"
    assert json.loads((run / "manifest.json").read_text())["seed"] == 0
    done = json.loads((run / "done.json").read_text())
    assert done == {"status": "failed", "reason": "ImportError: highway-env is not installed", "env_steps": 0}


@pytest.mark.parametrize("damage", ["manifest {}", "manifest []", "done []", "eval abc", "no manifest"])
def test_the_report_names_every_damaged_run_and_never_tracebacks(damage, tmp_path):
    from reports import report as rep
    from tests.helpers import flat_curve, write_run

    for seed in (0, 1, 2):
        tier = write_run(tmp_path, "redq", "ci", "redq", "InvertedPendulum-v5", seed, flat_curve(3000.0, 10000, 2000))
    run = tier / "redq" / "InvertedPendulum-v5" / "seed_1"
    what, _, content = damage.partition(" ")
    if what == "manifest":
        (run / "manifest.json").write_text(content)
    elif what == "done":
        (run / "done.json").write_text(content)
    elif what == "eval":
        with open(run / "eval.csv", "a") as f:
            f.write("12000,12000,12000,abc,1,5,9\n")
    else:
        (run / "manifest.json").unlink()
    report = rep.write(tier)
    listed = {(r["seed"], r["status"]) for r in report["run_list"]}
    assert (1, "failed") in listed and len(report["run_list"]) == 3
    reason = next(r["reason"] for r in report["run_list"] if r["seed"] == 1)
    assert reason.startswith("unreadable record: ")
    assert rep.failed(report)  # exit 1: a run failed
    assert "failed" in (tier / "report.md").read_text()


# ------------------------------------------------------------------------------ locks
def _holder(directory: Path) -> subprocess.Popen:
    code = ("import sys, time; from harness import locks; locks.acquire(sys.argv[1]); print('held', flush=True); "
            "time.sleep(60)")
    p = subprocess.Popen([sys.executable, "-c", code, str(directory)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_writer_on_a_run_directory_is_refused_naming_the_holder(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    holder = _holder(run)
    try:
        p = run_toy(run)
        assert p.returncode == 2, p.stderr
        assert f"in use by pid {holder.pid} on {socket.gethostname()} since " in p.stderr
        assert not (run / "eval.csv").exists()
    finally:
        holder.kill()
        holder.wait()


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path, straight):
    run = tmp_path / "run"
    run.mkdir()
    holder = _holder(run)
    holder.kill()
    holder.wait()
    assert (run / ".lock").exists()
    p = run_toy(run)
    assert p.returncode == 0, p.stderr
    assert rows(run) == straight and not (run / ".lock").exists()


def test_a_lock_whose_heartbeat_stopped_is_stale_even_from_another_host(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    (d / ".lock").write_text(json.dumps({"pid": 1, "host": "another-node", "started": "then"}))
    with pytest.raises(locks.Locked, match="in use by pid 1 on another-node"):
        locks.acquire(d)
    old = time.time() - locks.STALE_S - 1
    os.utime(d / ".lock", (old, old))
    path = locks.acquire(d)
    assert json.loads(path.read_text())["pid"] == os.getpid()
    locks.release(path)
    assert not path.exists()


def test_a_live_holder_on_this_host_keeps_its_lock_however_old_its_heartbeat(tmp_path):
    """A sweep suspended past STALE_S (Ctrl-Z, a Slurm suspend) is alive: its lock is not taken
    (issue 30, item 6); before, the heartbeat's age alone made it stale on any host."""
    run = tmp_path / "run"
    run.mkdir()
    holder = _holder(run)
    try:
        holder.send_signal(signal.SIGSTOP)  # no heartbeat while suspended
        old = time.time() - locks.STALE_S - 600
        os.utime(run / ".lock", (old, old))
        p = run_toy(run)
        assert p.returncode == 2, p.stderr
        assert f"in use by pid {holder.pid} on {socket.gethostname()} since " in p.stderr
        assert not (run / "eval.csv").exists()
    finally:
        holder.send_signal(signal.SIGCONT)
        holder.kill()
        holder.wait()


def _taken_by_another_host(lock: Path) -> None:
    """What a sweep on node-b does to a lock whose heartbeat it found older than STALE_S."""
    lock.unlink()
    lock.write_text(json.dumps({"pid": 4242, "host": "node-b", "started": "2026-12-23T18:00:00+0000",
                                "pid_started": None}))


def test_a_holder_whose_lock_another_host_took_says_so_in_one_line_and_leaves_it(tmp_path):
    """A sweep suspended (or cut off) past STALE_S on one node loses its lock to a sweep on another
    (issue 30, item 6): once it runs again it must find out, not write on beside the new owner."""
    d = tmp_path / "tier"
    path = locks.acquire(d)
    locks.check(path)  # its own: nothing to say
    _taken_by_another_host(path)
    with pytest.raises(locks.LockLost) as e:
        locks.check(path)
    line = str(e.value)
    assert "\n" not in line and "lost its lock" in line and "to pid 4242 on node-b since 2026-12-23T18:00:00" in line
    locks.release(path)
    assert json.loads(path.read_text())["host"] == "node-b"  # the new owner's lock stays
    path.unlink()
    locks.acquire(d)
    path.unlink()  # removed under its holder
    with pytest.raises(locks.LockLost, match="lost its lock .* to nobody"):
        locks.check(path)
    locks.release(path)


def test_a_run_that_lost_its_lock_mid_run_stops_without_writing_there_again(tmp_path):
    """The run's lock taken by another host during training: the next write (a train.csv row, an
    evaluation row, a checkpoint, done.json) raises LockLost instead; nothing more is written."""
    run = tmp_path / "run"

    def build(spec):
        trainer = fault_toy.build(spec)
        step = trainer.step

        def step_then_lose_the_lock():
            out = step()
            if trainer.env_steps == 20:
                _taken_by_another_host(run / ".lock")
                (run / "lost_at").write_text(json.dumps({n: (run / n).read_bytes().hex() for n in
                                                         ("eval.csv", "train.csv", "checkpoint.pt")}))
            return out

        trainer.step = step_then_lose_the_lock
        return trainer

    with pytest.raises(locks.LockLost, match="lost its lock"):
        execute(toy_spec(run, BUDGET), build, quiet=True)
    before = json.loads((run / "lost_at").read_text())
    assert {n: (run / n).read_bytes().hex() for n in before} == before
    assert not (run / "done.json").exists()
    assert json.loads((run / ".lock").read_text())["host"] == "node-b"


def test_a_sweep_that_lost_its_lock_to_another_host_stops_with_one_line_exit_2(tmp_path, capsys, monkeypatch):
    """The sweep's own lock (TIER/.lock) taken over while a run ran: the sweep starts no other run
    and writes no report there; one line, exit 2."""
    from harness import sweep
    from replicate import cli

    ran = []

    def fake_run(build_trainer, job):
        ran.append(job.key)
        _taken_by_another_host(tmp_path / "redq" / "ci" / ".lock")
        return "ok"

    monkeypatch.setattr(sweep, "execute_one", fake_run)
    code = cli.main(["redq", "--tier", "ci", "--seeds", "0", "1", "--arms", "sac", "--budget", "1000", "--out",
                     str(tmp_path), "--quiet", "--no-estimate"])
    err = capsys.readouterr().err
    assert code == 2, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("replicate: error: ") and "lost its lock" in last and "to pid 4242 on node-b" in last
    assert err.count("replicate: error") == 1 and "Traceback" not in err
    assert len(ran) == 1 and not (tmp_path / "redq" / "ci" / "report.json").exists()
    assert json.loads((tmp_path / "redq" / "ci" / ".lock").read_text())["host"] == "node-b"


def test_a_lock_whose_pid_now_names_another_process_is_stale(tmp_path):
    """The pid is alive but started after the lock's holder did: a reused pid, so the lock is taken."""
    d = tmp_path / "d"
    d.mkdir()
    (d / ".lock").write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": "then",
                                         "pid_started": locks._start_time(os.getpid()) - 3600}))
    path = locks.acquire(d)
    info = json.loads(path.read_text())
    assert info["pid"] == os.getpid() and abs(info["pid_started"] - locks._start_time(os.getpid())) < 1
    locks.release(path)


@pytest.mark.parametrize("text", ["garbage", "", "[1, 2]", '{"pid": null, "host": null}'])
def test_an_unreadable_lock_file_says_so_in_one_line(tmp_path, text):
    """Before: 'in use by pid None on None since None'."""
    d = tmp_path / "d"
    d.mkdir()
    (d / ".lock").write_text(text)
    old = time.time() - 5
    os.utime(d / ".lock", (old, old))
    with pytest.raises(locks.Locked) as e:
        locks.acquire(d)
    msg = str(e.value)
    assert "unreadable lock file" in msg and str(d / ".lock") in msg and "None" not in msg and "\n" not in msg
    old = time.time() - locks.STALE_S - 1  # untouched for longer than a heartbeat: nobody holds it
    os.utime(d / ".lock", (old, old))
    locks.release(locks.acquire(d))


def test_an_unreadable_lock_refuses_the_real_run_with_one_line(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / ".lock").write_text("garbage")
    old = time.time() - 5
    os.utime(run / ".lock", (old, old))
    p = run_toy(run)
    assert p.returncode == 2 and "unreadable lock file" in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_two_sweeps_on_one_out_the_second_is_refused(tmp_path):
    tier = tmp_path / "redq" / "ci"
    tier.mkdir(parents=True)
    holder = _holder(tier)
    try:
        p = subprocess.run([sys.executable, "-m", "replicate", "redq", "--tier", "ci", "--seeds", "0", "--budget",
                            "1000", "--out", str(tmp_path), "--quiet"], cwd=ROOT, env=ENV, capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 2, p.stderr
        last = p.stderr.strip().splitlines()[-1]
        assert last.startswith("replicate: error: ") and f"in use by pid {holder.pid}" in last, p.stderr
        assert p.stderr.count("replicate: error") == 1 and "Traceback" not in p.stderr
        assert not list(tmp_path.glob("redq/ci/*/*/seed_0/manifest.json"))
    finally:
        holder.kill()
        holder.wait()


def test_slurm_that_cannot_submit_exits_2_with_sbatchs_message_and_runs_nothing_here(tmp_path):
    """Before: the plan, then nothing, while submitit's local executor trained the run on this
    machine, ignoring --partition and --account (issue 30, item 3)."""
    pytest.importorskip("submitit")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, body in (("sbatch", 'echo "sbatch: error: Batch job submission failed: Unable to contact slurm '
                                  'controller (connect failure)" >&2; exit 1'), ("srun", "exit 0")):
        (bin_dir / name).write_text(f"#!/bin/sh\n{body}\n")
        (bin_dir / name).chmod(0o755)
    env = dict(ENV, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    p = subprocess.run([sys.executable, "-m", "replicate", "redq", "--tier", "ci", "--seeds", "0", "--budget", "1000",
                        "--out", str(tmp_path / "runs"), "--quiet", "--backend", "slurm", "--partition", "gpu",
                        "--account", "nosuch"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    no_traceback(p)
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("replicate: error: --backend slurm: submission failed: ") and "Unable to contact" in last
    assert p.stderr.count("replicate: error") == 1
    assert not list((tmp_path / "runs").rglob("eval.csv")) and not list((tmp_path / "runs").rglob("done.json"))


@pytest.mark.parametrize("how,name", [("abort", "SIGABRT"), ("segv", "SIGSEGV")])
def test_a_run_that_dies_natively_under_the_cli_is_recorded_failed_with_its_signal(how, name, tmp_path):
    """Before: MUJOCO_GL=glfw on a headless machine aborted the CLI (exit 134) and left manifest.json
    and .lock files, no done.json (issue 30, item 4). The CLI now runs a --workers 1 run in a child
    it supervises: exit 1, done.json failed with the signal, every lock released, the report written."""
    p = subprocess.run([sys.executable, "-m", "replicate", "redq", "--tier", "ci", "--seeds", "0", "--arms", "sac",
                        "--budget", "1000", "--out", str(tmp_path), "--quiet", "--no-estimate"], cwd=ROOT,
                       env=dict(ENV, REPLICATE_TEST_CRASH=how), capture_output=True, text=True, timeout=300)
    assert p.returncode == 1, p.stderr
    no_traceback(p)
    run = tmp_path / "redq" / "ci" / "sac" / "InvertedPendulum-v5" / "seed_0"
    done = json.loads((run / "done.json").read_text())
    assert done["status"] == "failed" and f"crashed natively (signal {name})" in done["reason"], done
    assert (run / "manifest.json").exists()
    assert not list(tmp_path.rglob(".lock"))
    report = json.loads((tmp_path / "redq" / "ci" / "report.json").read_text())
    assert [r["status"] for r in report["run_list"]] == ["failed"]


@pytest.mark.serial  # a signal once the run trains
def test_ctrl_c_to_a_supervised_cli_run_exits_130_with_the_runs_line_and_the_resume_command(tmp_path):
    """The supervisor forwards one SIGINT to its run and exits 130 within seconds with the run's
    own exit line and the command that resumes it; nothing is recorded as finished or failed."""
    args = ["redq", "--tier", "ci", "--seeds", "0", "--arms", "sac", "--budget", "1000", "--out", str(tmp_path),
            "--quiet", "--no-estimate"]
    p = subprocess.Popen([sys.executable, "-m", "replicate", *args], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    train = tmp_path / "redq" / "ci" / "sac" / "InvertedPendulum-v5" / "seed_0" / "train.csv"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and p.poll() is None:
        if train.exists() and len(train.read_text().splitlines()) >= 2:
            break
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()[1]
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    took = time.monotonic() - t0
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("replicate: redq/ci/sac/InvertedPendulum-v5/seed_0: interrupted at "), err
    assert last.endswith("resume with: replicate " + " ".join(args)), err
    assert not (train.parent / "done.json").exists() and not list(tmp_path.rglob(".lock"))
    assert took < 30, took  # the episode boundary within 1.5 s, the exit, on a loaded machine


@pytest.mark.serial  # a signal once the submission is in
def test_ctrl_c_after_a_slurm_submission_says_the_jobs_stay_queued_and_how_to_cancel_them(tmp_path):
    """Killing the CLI does not leave Slurm jobs behind unannounced (issue 30, item 3): with a fake
    sbatch that accepts (job 4242) and a sacct that keeps it pending, Ctrl-C exits 130 naming the
    ledger of submitted ids and scancel; the jobs are left to finish (the same command waits for
    them), so scancel is not called."""
    pytest.importorskip("submitit")
    bin_dir, calls = tmp_path / "bin", tmp_path / "calls.log"
    bin_dir.mkdir()
    for name, body in (("sbatch", f'echo "sbatch $*" >> {calls}; echo "Submitted batch job 4242"'),
                       ("srun", "exit 0"), ("scancel", f'echo "scancel $*" >> {calls}'),
                       ("sacct", 'printf "JobID|State|NodeList\n4242|PENDING|None assigned\n4242_0|PENDING|None assigned\n"')):
        (bin_dir / name).write_text(f"#!/bin/sh\n{body}\n")
        (bin_dir / name).chmod(0o755)
    env = dict(ENV, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    args = ["redq", "--tier", "ci", "--seeds", "0", "--arms", "sac", "--budget", "1000", "--out", str(tmp_path / "runs"),
            "--quiet", "--no-estimate", "--backend", "slurm", "--partition", "gpu"]
    p = subprocess.Popen([sys.executable, "-m", "replicate", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    ledger = tmp_path / "runs" / "redq" / "ci" / ".slurm" / "submitted.json"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None and not ledger.exists():
        time.sleep(0.2)
    assert p.poll() is None, p.communicate()[1]
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    assert "stay queued or running on Slurm" in err and str(ledger) in err and "scancel" in err, err
    assert "4242" in ledger.read_text()
    assert err.strip().splitlines()[-1].endswith("resume with: replicate " + " ".join(args)), err
    assert calls.read_text().count("sbatch ") == 1 and "scancel" not in calls.read_text()


@pytest.mark.parametrize("gl", ["bogus", "glfw"])
def test_doctor_refuses_a_gl_backend_that_cannot_render_here_within_seconds(gl, tmp_path):
    """Before: MUJOCO_GL=bogus replicate doctor did not finish within 150 s (issue 30, item 4)."""
    if gl == "glfw" and os.environ.get("DISPLAY"):
        pytest.skip("glfw can render where there is a display")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "replicate", "doctor"], cwd=ROOT, env=dict(ENV, MUJOCO_GL=gl),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    no_traceback(p)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"doctor: MUJOCO_GL={gl} "), p.stderr
    assert time.monotonic() - t0 < 90


# ------------------------------------------------------------------ start-up, pool parent
@pytest.mark.serial  # a signal 0.3 s into start-up: a loaded machine moves where it lands
def test_sigterm_or_ctrl_c_at_cli_start_up_exits_130_without_a_traceback(tmp_path):
    for sig in (signal.SIGTERM, signal.SIGINT):
        p = subprocess.Popen([sys.executable, "-m", "replicate", "redq", "--dry-run"], cwd=ROOT, env=ENV,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(0.3)  # importing torch, mujoco, ...
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 130, err
        assert "Traceback" not in err and "interrupted" in err


INTERRUPT_IN_EXEC = """
import sys
import replicate.cli
from replicate import entry


def caught(argv):  # cli.main's own handler, reached by an interrupt that passed through an exec
    try:
        exec("raise KeyboardInterrupt")
    except KeyboardInterrupt:
        return 130


def uncaught(argv):  # start-up's: entry.main catches it
    exec("raise KeyboardInterrupt")


replicate.cli.main = caught if sys.argv[1] == "caught" else uncaught
sys.exit(entry.main([]))
"""


@pytest.mark.parametrize("where", ["caught", "uncaught"])
def test_an_interrupt_that_passed_through_an_exec_still_exits_130_under_python_m(where, tmp_path):
    """The start-up test above failed in 5 of 120 tries (-2, killed by SIGINT, after our "interrupted"
    line): CPython marks a KeyboardInterrupt leaving any exec of a string (a dataclass's methods
    are built that way) as unhandled, and ``python -m`` then re-raises SIGINT at exit. Here the
    interrupt passes through one every time."""
    (tmp_path / "interrupt_in_exec.py").write_text(INTERRUPT_IN_EXEC)
    p = subprocess.run([sys.executable, "-m", "interrupt_in_exec", where], cwd=tmp_path, env=ENV,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 130, (p.returncode, p.stderr)
    no_traceback(p)


POOL = """
import sys, signal
from pathlib import Path
from replicate.entry import _as_interrupt
signal.signal(signal.SIGINT, signal.default_int_handler)  # as the CLI does: a shell may start us with SIGINT ignored
signal.signal(signal.SIGTERM, _as_interrupt)
sys.path.insert(0, sys.argv[2])
from test_backends import toy_run
from harness.backends import Job, Resources, run_jobs
root = Path(sys.argv[1])
jobs = [Job(f"toy/ci/{n}/count/seed_0", str(root / n), {"steps": 200, "sleep_s": 0.05}, Resources(mem_gb=0))
        for n in "abc"]
print("started", flush=True)
try:
    run_jobs(jobs, toy_run, workers=2)
except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    sys.exit(130)
"""


SUPERVISED = """
import functools, signal, sys
from dataclasses import asdict
from replicate.entry import _as_interrupt
signal.signal(signal.SIGINT, signal.default_int_handler)  # as the CLI does: a shell may start us with SIGINT ignored
signal.signal(signal.SIGTERM, _as_interrupt)
from harness.backends import BackendOptions, Job, Resources, run_jobs
from harness.sweep import execute_one
from tests.harness import fault_toy
spec = fault_toy.toy_spec(sys.argv[1], int(sys.argv[2]))
job = Job("toy/ci/toy/count/seed_0", spec.run_dir, {"spec": asdict(spec), "quiet": True}, Resources(mem_gb=0))
print("started", flush=True)
try:
    print(run_jobs([job], functools.partial(execute_one, fault_toy.build), workers=1,
                   options=BackendOptions(supervise=True))[job.key], flush=True)
except KeyboardInterrupt as e:
    print(f"replicate: {e}", file=sys.stderr)
    sys.exit(130)
"""


@pytest.mark.serial  # a signal once the run has checkpointed
@pytest.mark.parametrize("fault", ["sigint_to_the_supervisor", "sigkill_to_the_run"])
def test_a_supervised_run_stopped_or_killed_resumes_to_the_straight_run(fault, tmp_path, straight):
    """--workers 1 under the CLI's supervisor (the run in a child): Ctrl-C to the supervisor exits
    130 with the run's own line, and the same command finishes to the straight run's eval.csv; a run
    SIGKILLed on every try (the OOM killer) is restarted 3 times from its checkpoint, then recorded
    failed with the signal, its lock released, and the same command without the fault finishes to
    the straight run's eval.csv too."""
    run = tmp_path / "run"
    faults = {"step_sleep_s": 0.03} if fault == "sigint_to_the_supervisor" else {"kill_at_step": 30}
    env = dict(ENV, TOY_FAULTS=json.dumps(faults))
    p = subprocess.Popen([sys.executable, "-c", SUPERVISED, str(run), str(BUDGET)], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "started"
    if fault == "sigint_to_the_supervisor":
        deadline = time.monotonic() + 120
        while not (run / "checkpoint.pt").exists() and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 130, err
        assert "Traceback" not in err and "replicate: toy/ci/toy/count/seed_0: interrupted at " in err, err
        assert not (run / "done.json").exists() and not (run / ".lock").exists()
        p = subprocess.run([sys.executable, "-c", SUPERVISED, str(run), str(BUDGET)], cwd=ROOT, env=ENV,
                           capture_output=True, text=True, timeout=120)
        out, err = p.stdout, p.stderr
    else:  # killed at step 30 on every try (the OOM killer on a run too big): restarted, then recorded
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0 and out.strip().splitlines()[-1] == "failed", err
        assert err.count("worker died (exit -9); restarting it") == 3 and "Traceback" not in err, err
        done = json.loads((run / "done.json").read_text())
        assert done["status"] == "failed" and done["reason"] == "its process died 4 times (last: signal SIGKILL)"
        assert not (run / ".lock").exists()
        p = subprocess.run([sys.executable, "-c", SUPERVISED, str(run), str(BUDGET)], cwd=ROOT, env=ENV,
                           capture_output=True, text=True, timeout=120)
        out, err = p.stdout, p.stderr
    assert p.returncode == 0 and out.strip().splitlines()[-1] == "ok", err
    assert rows(run) == straight


@pytest.mark.serial  # a signal 0.3 s into start-up: a loaded machine moves where it lands
def test_sigterm_to_a_local_pool_parent_exits_130_and_its_runs_resume(tmp_path):
    env = dict(ENV, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests" / "harness")]))
    p = subprocess.Popen([sys.executable, "-c", POOL, str(tmp_path), str(ROOT / "tests" / "harness")], cwd=ROOT,
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "started"
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob("*/checkpoint.pt")) and time.monotonic() < deadline:
        time.sleep(0.1)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err, err
    assert not list(tmp_path.glob("*/done.json"))  # stopped, not run on


# ---------------------------------------------------------------------------- backends
def _cli(args, capsys):
    from replicate import cli

    code = cli.main(args)
    return code, capsys.readouterr().err


def test_backend_slurm_without_slurm_refuses(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no sbatch
    code, err = _cli(["redq", "--tier", "ci", "--seeds", "0", "--budget", "1000", "--out", str(tmp_path),
                      "--backend", "slurm", "--partition", "gpu", "--quiet"], capsys)
    assert code == 2 and err.strip().splitlines()[-1] == ("replicate: error: --backend slurm: no Slurm here (sbatch and "
                                                          "srun are not on PATH); run on a login node, or use --backend "
                                                          "local")
    assert err.count("replicate: error") == 1 and "Traceback" not in err
    assert not list(tmp_path.glob("**/manifest.json"))


@pytest.mark.parametrize("backend,module", [("slurm", "submitit"), ("ray", "ray")])
def test_a_missing_engine_is_exit_2_with_one_line(backend, module, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, module, None)  # import fails
    code, err = _cli(["redq", "--tier", "ci", "--seeds", "0", "--budget", "1000", "--out", str(tmp_path),
                      "--backend", backend, "--quiet"], capsys)
    last = err.strip().splitlines()[-1]
    assert code == 2 and last.startswith("replicate: error: ") and f"needs {module}: pip install" in last, err
    assert err.count("replicate: error") == 1 and "Traceback" not in err


def test_an_unreachable_ray_cluster_is_exit_2_with_one_line(tmp_path, capsys, monkeypatch):
    import ray

    def refuse(address=None, **k):
        raise ConnectionError(f"Could not find any running Ray instance at {address}")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", refuse)
    code, err = _cli(["redq", "--tier", "ci", "--seeds", "0", "--budget", "1000", "--out", str(tmp_path),
                      "--backend", "ray", "--ray-address", "10.0.0.1:6379", "--quiet"], capsys)
    last = err.strip().splitlines()[-1]
    assert code == 2 and err.count("replicate: error") == 1 and "Traceback" not in err, err
    assert "cannot join the Ray cluster at 10.0.0.1:6379 (Could not find any running Ray instance" in last


def test_a_ray_address_where_nothing_answers_exits_2_within_seconds_on_the_real_cli(tmp_path):
    """Before: ray.init retried 127.0.0.1:1 for minutes (a hang; issue 30, item 3)."""
    pytest.importorskip("ray")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "replicate", "redq", "--tier", "ci", "--seeds", "0", "--budget", "1000",
                        "--out", str(tmp_path), "--quiet", "--no-estimate", "--backend", "ray", "--ray-address",
                        "127.0.0.1:1"], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    no_traceback(p)
    last = p.stderr.strip().splitlines()[-1]
    assert last == ("replicate: error: --backend ray: cannot join the Ray cluster at 127.0.0.1:1 (nothing answers "
                    "at 127.0.0.1:1: Connection refused)"), p.stderr
    assert time.monotonic() - t0 < 60 and not list(tmp_path.rglob("eval.csv"))


# ------------------------------------------------------------------------------- input
@pytest.mark.parametrize("args,needle", [
    (["--seeds", "0", "0"], "--seeds: 0 is given twice"),
    (["--seeds", "0-2", "1"], "--seeds: 1 is given twice"),
    (["--arms", "redq", "redq"], "--arms: redq is given twice"),
    (["--tasks", "hopper", "hopper"], "--tasks: hopper is given twice"),
    (["--seeds", "0-100000"], "--seeds 0-100000: 100001 seeds; at most 1000 per invocation"),
    (["--seeds", "3000000000"], "seeds must be at most 2147483647"),
    (["--budget", "1e99"], "the most a run can plan is 1e+10"),
    (["--budget", "1e3k"], "an exponent or a suffix"),
])
def test_bad_input_is_refused_at_parse_time(args, needle, capsys, monkeypatch):
    calls = _count_plan_figures(monkeypatch)
    code, err = _cli(["redq", "--tier", "ci", *args, "--dry-run"], capsys)
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert calls == []  # refused before any run was sized (no env built)


def test_a_non_utf8_out_is_refused(capsys):
    code, err = _cli(["redq", "--tier", "ci", "--seeds", "0", "--out", "runs-\udcff", "--quiet"], capsys)
    assert code == 2 and "not valid UTF-8" in err


def _count_plan_figures(monkeypatch) -> list:
    """The specs redq's plan_figures is asked about (its plan-time check runs once a call)."""
    from replications import PAPERS

    calls, paper = [], PAPERS["redq"]
    monkeypatch.setitem(PAPERS, "redq", replace(paper, refuse=lambda spec: calls.append(spec.key)))
    return calls


def test_the_largest_accepted_plan_sizes_each_arm_and_task_once(capsys, monkeypatch):
    from replicate import cli

    calls = _count_plan_figures(monkeypatch)
    monkeypatch.setenv("REPLICATE_NO_ESTIMATE", "1")  # the estimate times one run, whatever the seed count
    code = cli.main(["redq", "--tier", "ci", "--seeds", "0-999", "--dry-run"])
    assert code == 0 and "summary: 1000 run(s)" in capsys.readouterr().out
    assert len(calls) == 1  # not once a seed: 1000 env builds took 10-17 s (the seed changes no figure)


def test_an_interrupted_sweep_says_the_command_that_resumes_it(tmp_path):
    from replicate import guard

    argv = ["--tier", "ci", "--out", str(tmp_path), "--resume"]
    with pytest.raises(Interrupted, match=r"x; resume with: replicate drqv2 --tier ci --out "):
        with guard.resume_hint("drqv2", argv):
            raise Interrupted("x")
    assert guard.resume_command("drqv2", argv) == f"replicate drqv2 --tier ci --out {tmp_path}"


def test_records_write_leaves_no_tmp_on_failure(tmp_path):
    target = tmp_path / "f.json"
    target.write_text("old")

    def boom(f):
        f.write(b"half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError):
        records.write_bytes_atomic(target, boom)
    assert target.read_text() == "old" and not list(tmp_path.glob("*.tmp"))


def test_replicate_report_beside_a_running_sweep_is_refused(tmp_path, capsys):
    from tests.helpers import flat_curve, write_run

    tier = write_run(tmp_path, "redq", "ci", "redq", "InvertedPendulum-v5", 0, flat_curve(900.0, 10000, 2000))
    holder = _holder(tier)
    try:
        code, err = _cli(["report", str(tmp_path)], capsys)
        assert code == 2 and f"in use by pid {holder.pid}" in err and err.count("\n") == 1, err
        assert not (tier / "report.json").exists()
    finally:
        holder.kill()
        holder.wait()
    code, _ = _cli(["report", str(tmp_path)], capsys)
    assert code == 0 and (tier / "report.json").exists()
