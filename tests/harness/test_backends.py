"""Every backend runs the same resumable runs to the same results, and a run whose worker is killed
or preempted resumes from its checkpoint instead of starting over. Real engines throughout: spawned
processes, submitit's local executor (the Slurm code path), a local Ray cluster."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.backends import BackendOptions, Job, Resources, run_jobs

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def toy_run(job: Job) -> str:
    """A resumable run in miniature: counts to payload["steps"], replacing checkpoint.pt every
    step and writing done.json last. Faults fired once (a marker file remembers): kill_at (SIGKILL
    to itself), preempt_at (SIGUSR2, what Slurm sends); raise_at (a bug) raises at every step from
    there on; abort_at takes the run's lock and aborts (SIGABRT) every time it gets there."""
    p = job.payload
    run = Path(job.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    done = run / "done.json"
    if done.exists():
        return json.loads(done.read_text())["status"]
    ckpt = run / "checkpoint.pt"
    count = json.loads(ckpt.read_text())["count"] if ckpt.exists() else 0
    _log(run, f"start {count} job={os.environ.get('SUBMITIT_LOCAL_JOB_ID', '-')}")
    while count < p["steps"]:
        time.sleep(p.get("sleep_s", 0.0))
        count += 1
        _write_atomic(ckpt, {"count": count})
        if count >= p.get("raise_at", count + 1):
            raise RuntimeError("toy bug")
        if count == p.get("lost_at"):  # its directory taken over by another host (harness.locks.check)
            from harness.locks import LockLost

            raise LockLost(f"{run}: this process lost its lock")
        if count == p.get("abort_at"):  # a native crash, every time (as a GL stack's abort)
            from harness import locks

            locks.acquire(run)
            os.abort()
        for fault, sig in (("kill_at", signal.SIGKILL), ("preempt_at", signal.SIGUSR2)):
            if p.get(fault) == count and not (run / fault).exists():
                (run / fault).write_text(str(os.getpid()))
                os.kill(os.getpid(), sig)
                time.sleep(30)  # SIGKILL never returns; submitit's SIGUSR2 handler exits from here
    status = p.get("status", "ok")
    _write_atomic(done, {"status": status, "count": count,
                         "threads": os.environ.get("OMP_NUM_THREADS"),
                         "cuda": os.environ.get("CUDA_VISIBLE_DEVICES")})
    _log(run, "finished")
    return status


def _write_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


def _log(run: Path, line: str) -> None:
    with open(run / "log.txt", "a") as f:
        f.write(line + "\n")


def _starts(job: Job) -> list[str]:
    """The log without job ids: what each call of toy_run did."""
    lines = (Path(job.run_dir) / "log.txt").read_text().splitlines()
    return [line.split(" job=")[0] for line in lines]


def _count(job: Job) -> int:
    return json.loads((Path(job.run_dir) / "done.json").read_text())["count"]


def _sweep(root: Path, specs: dict[str, dict],
           resources: Resources = Resources(mem_gb=0)) -> list[Job]:
    keys = {name: f"toy/ci/{name}/count/seed_0" for name in specs}
    return [Job(keys[n], str(root / keys[n]), payload, resources) for n, payload in specs.items()]


PLAIN = {"a": {"steps": 3}, "b": {"steps": 5}, "c": {"steps": 4, "status": "diverged"},
         "d": {"steps": 4, "raise_at": 2}}
PLAIN_STATUS = {"a": "ok", "b": "ok", "c": "diverged", "d": "failed"}


def _by_name(results: dict[str, str]) -> dict[str, str]:
    return {key.split("/")[2]: status for key, status in results.items()}


@pytest.fixture
def worker_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """Engines start fresh interpreters; let them import this module and the project by name."""
    paths = [str(HERE), str(ROOT), os.environ.get("PYTHONPATH", "")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))


def test_local_pool_matches_serial(tmp_path: Path) -> None:
    finished: list[tuple[str, str]] = []
    pool_jobs, serial_jobs = _sweep(tmp_path / "pool", PLAIN), _sweep(tmp_path / "serial", PLAIN)
    pool = run_jobs(pool_jobs, toy_run, "local", workers=2,
                    on_done=lambda job, status: finished.append((job.key, status)))
    serial = run_jobs(serial_jobs, toy_run, "local", workers=1)
    assert _by_name(pool) == _by_name(serial) == PLAIN_STATUS
    assert sorted(finished) == sorted(pool.items())
    for pj, sj in zip(pool_jobs, serial_jobs):
        if pj.payload.get("raise_at") is None:
            assert _count(pj) == _count(sj) == pj.payload["steps"]
    assert _starts(pool_jobs[3]) == ["start 0"]  # an exception is a failure, not retried
    cores = len(os.sched_getaffinity(0))
    threads = json.loads((Path(pool_jobs[0].run_dir) / "done.json").read_text())["threads"]
    assert threads == str(max(1, cores // 2))


def test_local_pool_restarts_killed_worker(tmp_path: Path) -> None:
    jobs = _sweep(tmp_path, {"killed": {"steps": 6, "kill_at": 3}, "plain": {"steps": 2}})
    assert set(run_jobs(jobs, toy_run, "local", workers=2).values()) == {"ok"}
    assert _count(jobs[0]) == 6
    assert _starts(jobs[0]) == ["start 0", "start 3", "finished"]


def test_local_pool_spreads_gpus(tmp_path: Path) -> None:
    """Runs that want a GPU get one device each, least loaded first; runs that want none see none.
    The devices are named, not used, so this holds on a machine without any."""
    gpu, cpu = Resources(gpus=0.5, mem_gb=0), Resources(mem_gb=0)
    jobs = [*_sweep(tmp_path / "gpu", {"g1": {"steps": 3, "sleep_s": 0.2},
                                        "g2": {"steps": 3, "sleep_s": 0.2}}, gpu),
            *_sweep(tmp_path / "cpu", {"c": {"steps": 1}}, cpu)]
    run_jobs(jobs, toy_run, "local", workers=2, options=BackendOptions(gpus=("3", "5")))
    seen = [json.loads((Path(job.run_dir) / "done.json").read_text())["cuda"] for job in jobs]
    assert sorted(seen[:2]) == ["3", "5"] and seen[2] == ""


def test_finished_runs_are_skipped(tmp_path: Path) -> None:
    jobs = _sweep(tmp_path, PLAIN)
    first = run_jobs(jobs, toy_run, "local", workers=2)
    logs = [_starts(job) for job in jobs]
    seen: list[str] = []
    again = run_jobs(jobs, toy_run, "local", workers=2, on_done=lambda job, s: seen.append(job.key))
    assert again == first
    assert sorted(seen) == sorted(job.key for job in jobs)
    assert [_starts(job) for job in jobs[:3]] == logs[:3]  # ok: not started; diverged: returned
    assert _starts(jobs[3]) == ["start 0", "start 2"]  # the failed run resumed and failed again


def test_interrupted_local_sweep_resumes(tmp_path: Path) -> None:
    """Ctrl-C on the parent: the runs stop (their checkpoints stay), the parent re-raises; the same
    call again finishes them from where they stopped."""
    specs = {"x": {"steps": 100, "sleep_s": 0.1}, "y": {"steps": 100, "sleep_s": 0.1}}  # ~10 s: SIGINT lands mid-run
    # Python keeps SIGINT ignored when it starts so (any background job of a non-interactive
    # shell does); the parent here stands for a terminal's foreground job, where Ctrl-C raises.
    script = ("import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
              f"import sys; sys.path[:0] = [{str(HERE)!r}, {str(ROOT)!r}]\n"
              "from pathlib import Path\nimport test_backends as t\n"
              "from harness.backends import run_jobs\n"
              f"run_jobs(t._sweep(Path({str(tmp_path)!r}), {specs!r}), t.toy_run, workers=2)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    jobs = _sweep(tmp_path, specs)
    ckpts = [Path(job.run_dir) / "checkpoint.pt" for job in jobs]
    deadline = time.monotonic() + 180  # a loaded 2-core machine can take a minute to start the pool
    while not all(c.exists() for c in ckpts) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert all(c.exists() for c in ckpts), "the runs never started: nothing to interrupt"
    parent.send_signal(signal.SIGINT)
    _, err = parent.communicate(timeout=30)
    assert parent.returncode != 0 and "KeyboardInterrupt" in err
    assert not any((Path(job.run_dir) / "done.json").exists() for job in jobs)
    assert set(run_jobs(jobs, toy_run, "local", workers=2).values()) == {"ok"}
    for job in jobs:
        starts = _starts(job)
        assert _count(job) == 100 and starts[0] == "start 0" and starts[-1] == "finished"
        assert len(starts) == 3 and starts[1] != "start 0"  # resumed, not restarted


def test_slurm_code_path_requeues_and_resubmits(tmp_path: Path, worker_path: None) -> None:
    pytest.importorskip("submitit")
    specs = {"plain": {"steps": 3}, "killed": {"steps": 5, "kill_at": 2},
             "preempted": {"steps": 5, "preempt_at": 3, "sleep_s": 0.05},
             "diverged": {"steps": 2, "status": "diverged"}}
    jobs = _sweep(tmp_path, specs, Resources(cpus=1, mem_gb=1, time_min=5))
    options = BackendOptions(cluster="local", slurm_folder=str(tmp_path / ".submitit"), poll_s=0.2)
    results = run_jobs(jobs, toy_run, "slurm", options=options)
    assert _by_name(results) == {"plain": "ok", "killed": "ok", "preempted": "ok",
                                 "diverged": "diverged"}
    assert [_count(job) for job in jobs] == [3, 5, 5, 2]
    assert _starts(jobs[1]) == ["start 0", "start 2", "finished"]
    assert _starts(jobs[2]) == ["start 0", "start 3", "finished"]
    ids = {name: [line.split("job=")[1] for line in
                  (Path(job.run_dir) / "log.txt").read_text().splitlines() if "job=" in line]
           for name, job in zip(specs, jobs)}
    assert ids["preempted"][0] == ids["preempted"][1]  # requeued by submitit under the same job
    assert ids["killed"][0] != ids["killed"][1]  # died without a status: resubmitted by run_jobs


def test_a_native_crash_in_the_pool_is_recorded_failed_with_its_signal_and_its_lock_released(tmp_path: Path) -> None:
    """Before issue 30: retried, then 'failed' to the sweep with no done.json (the report read the
    run as unfinished) and its .lock left behind."""
    jobs = _sweep(tmp_path, {"crash": {"steps": 5, "abort_at": 2}, "fine": {"steps": 3}})
    results = run_jobs(jobs, toy_run, "local", workers=2, options=BackendOptions(max_retries=3))
    assert _by_name(results) == {"crash": "failed", "fine": "ok"}
    crash = Path(jobs[0].run_dir)
    done = json.loads((crash / "done.json").read_text())
    assert done["status"] == "failed" and "crashed natively (signal SIGABRT)" in done["reason"]
    assert not (crash / ".lock").exists()
    assert _starts(jobs[0]) == ["start 0"]  # not retried: it would crash again


def test_one_supervised_run_at_a_time_records_a_native_crash_and_resumes_after_a_kill(tmp_path: Path) -> None:
    """--workers 1 from the command line (BackendOptions.supervise): each run in a child this
    process watches. A native crash is recorded failed with its signal, its lock released, and not
    retried; a SIGKILL (the OOM killer's) restarts the run, which resumes from its checkpoint."""
    jobs = _sweep(tmp_path, {"crash": {"steps": 5, "abort_at": 2}, "killed": {"steps": 4, "kill_at": 2},
                             "fine": {"steps": 3}})
    results = run_jobs(jobs, toy_run, "local", workers=1, options=BackendOptions(max_retries=3, supervise=True))
    assert _by_name(results) == {"crash": "failed", "killed": "ok", "fine": "ok"}
    crash = Path(jobs[0].run_dir)
    done = json.loads((crash / "done.json").read_text())
    assert done["status"] == "failed" and "crashed natively (signal SIGABRT)" in done["reason"]
    assert not (crash / ".lock").exists()
    assert _starts(jobs[0]) == ["start 0"]  # not retried: it would crash again
    assert _starts(jobs[1]) == ["start 0", "start 2", "finished"] and _count(jobs[1]) == 4
    assert _starts(jobs[2]) == ["start 0", "finished"]
    assert all(json.loads((Path(j.run_dir) / "done.json").read_text())["count"] == j.payload["steps"]
               for j in jobs[1:])


@pytest.mark.parametrize("workers,supervise", [(1, False), (1, True), (2, False)])
def test_a_run_that_lost_its_lock_stops_the_sweep_with_its_line(workers, supervise, tmp_path: Path) -> None:
    """LockLost is no failed run to record (the directory is another's): every backend path stops
    the sweep with it, in this process, in a supervised child and in a pool worker."""
    jobs = _sweep(tmp_path, {"lost": {"steps": 4, "lost_at": 2}, "later": {"steps": 3}})
    from harness.locks import LockLost

    with pytest.raises(LockLost, match="lost its lock"):
        run_jobs(jobs, toy_run, "local", workers=workers, options=BackendOptions(supervise=supervise))
    assert not (Path(jobs[0].run_dir) / "done.json").exists()
    if workers == 1:
        assert not Path(jobs[1].run_dir).exists()  # never started


def test_supervised_runs_end_as_runs_in_this_process(tmp_path: Path) -> None:
    serial_jobs, supervised_jobs = _sweep(tmp_path / "serial", PLAIN), _sweep(tmp_path / "supervised", PLAIN)
    serial = run_jobs(serial_jobs, toy_run, "local", workers=1)
    supervised = run_jobs(supervised_jobs, toy_run, "local", workers=1, options=BackendOptions(supervise=True))
    assert _by_name(serial) == _by_name(supervised) == PLAIN_STATUS
    for a, b in zip(serial_jobs, supervised_jobs):
        if serial[a.key] != "failed":  # the toy bug's run never wrote done.json
            assert _count(a) == _count(b)
        assert _starts(a) == _starts(b)


def _fake_slurm(bin_dir: Path, sbatch: str) -> None:
    """An sbatch of the given body and an srun that does nothing, first on PATH."""
    bin_dir.mkdir()
    for name, body in (("sbatch", sbatch), ("srun", "exit 0")):
        (bin_dir / name).write_text(f"#!/bin/sh\n{body}\n")
        (bin_dir / name).chmod(0o755)


def test_slurm_that_cannot_submit_is_refused_with_sbatchs_message_not_run_here(tmp_path, monkeypatch):
    """Before issue 30: submitit's detection fell back to its local executor and trained the run
    on this machine, ignoring partition and account. Now the submission's failure is one line."""
    pytest.importorskip("submitit")
    from harness.backends import BackendUnavailable

    _fake_slurm(tmp_path / "bin", 'echo "sbatch: error: Batch job submission failed: Unable to contact slurm '
                                  'controller (connect failure)" >&2; exit 1')
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}")
    jobs = _sweep(tmp_path, {"a": {"steps": 3}}, Resources(cpus=1, mem_gb=1, time_min=5))
    with pytest.raises(BackendUnavailable) as e:
        run_jobs(jobs, toy_run, "slurm", options=BackendOptions(slurm_folder=str(tmp_path / ".submitit")))
    assert "Unable to contact slurm controller" in str(e.value) and "\n" not in str(e.value)
    assert not Path(jobs[0].run_dir).exists()  # nothing ran anywhere


def test_slurm_that_does_not_answer_is_refused_within_the_timeout(tmp_path, monkeypatch):
    pytest.importorskip("submitit")
    import psutil

    from harness.backends import BackendUnavailable

    _fake_slurm(tmp_path / "bin", "sleep 60")
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}")
    jobs = _sweep(tmp_path, {"a": {"steps": 3}}, Resources(cpus=1, mem_gb=1, time_min=5))
    t0 = time.monotonic()
    with pytest.raises(BackendUnavailable, match="sbatch did not accept the submission within 2 s"):
        run_jobs(jobs, toy_run, "slurm", options=BackendOptions(slurm_folder=str(tmp_path / ".submitit"),
                                                                submit_timeout_s=2))
    assert time.monotonic() - t0 < 20
    time.sleep(0.5)
    assert not [c for c in psutil.Process().children(recursive=True) if c.name() == "sbatch" and c.is_running()
                and c.status() != psutil.STATUS_ZOMBIE]


def test_slurm_without_srun_is_refused_before_any_run(tmp_path, monkeypatch):
    """Where srun is missing submitit would pick its local executor; only cluster="local",
    named, runs there."""
    pytest.importorskip("submitit")
    from harness.backends import BackendUnavailable, check_backend

    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "sbatch").write_text("#!/bin/sh\nexit 0\n")
    (tmp_path / "bin" / "sbatch").chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    with pytest.raises(BackendUnavailable, match="srun is not on PATH"):
        check_backend("slurm", BackendOptions())
    check_backend("slurm", BackendOptions(cluster="local"))


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(HERE), str(ROOT), old) if p)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
    if old is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old


def test_ray_retries_killed_task(tmp_path: Path, ray_cluster: object) -> None:
    jobs = _sweep(tmp_path, {**PLAIN, "killed": {"steps": 5, "kill_at": 2}})
    results = run_jobs(jobs, toy_run, "ray", options=BackendOptions(max_retries=2))
    assert _by_name(results) == {**PLAIN_STATUS, "killed": "ok"}
    assert _count(jobs[4]) == 5
    assert _starts(jobs[3]) == ["start 0"]  # fn raised: failed, not retried
    assert _starts(jobs[4]) == ["start 0", "start 2", "finished"]
    assert ray_cluster.is_initialized()  # a cluster the caller started is left running


def test_a_ray_address_is_probed_in_seconds_a_live_cluster_answers_a_dead_one_is_named(ray_cluster) -> None:
    """ray.init on an address where nothing listens retries for minutes (measured: still retrying
    after 150 s on 127.0.0.1:1); the sweep asks the port first (issue 30, item 3)."""
    from harness.backends.ray import _unanswered

    live = ray_cluster.get_runtime_context().gcs_address  # a real local cluster's GCS, host:port
    assert _unanswered(live) is None and _unanswered(f"ray://{live}") is None
    t0 = time.monotonic()
    why = _unanswered("127.0.0.1:1", timeout_s=3)
    assert why is not None and why.startswith("nothing answers at 127.0.0.1:1") and time.monotonic() - t0 < 5
    assert _unanswered("auto") is None and _unanswered(None) is None


def test_auto_is_probed_where_it_points_a_stale_cluster_file_is_refused_in_seconds(tmp_path, monkeypatch) -> None:
    """ray.init("auto") over a cluster file left by a dead head retried for over 35 s here; the
    sweep probes the recorded address first and names the file."""
    from harness.backends import ray as backend

    recorded = tmp_path / "ray" / "ray_current_cluster"
    monkeypatch.setattr(backend, "cluster_file", lambda: recorded)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert backend._unanswered("auto") is None  # no file: ray.init says at once that none runs
    recorded.parent.mkdir()
    recorded.write_text("127.0.0.1:1\n")
    t0 = time.monotonic()
    why = backend._unanswered("auto", timeout_s=3)
    assert why.startswith("nothing answers at 127.0.0.1:1") and str(recorded) in why and time.monotonic() - t0 < 5
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:2")
    assert "127.0.0.1:2" in backend._unanswered("auto", timeout_s=3) and "RAY_ADDRESS" in backend._unanswered("auto")


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))
