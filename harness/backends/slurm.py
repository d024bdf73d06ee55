"""The Slurm backend (submitit): one job array per distinct Resources, one array task per run."""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from harness import records
from harness.backends.base import BackendOptions, BackendUnavailable, Job, Resources, done_status, limit_threads

log = logging.getLogger(__name__)

_SLURM_ACTIVE = ("PENDING", "RUNNING", "REQUEUED", "CONFIGURING", "COMPLETING", "RESIZING",
                 "SUSPENDED", "REQUEUE_HOLD", "REQUEUE_FED")


class _SlurmTask:
    """What submitit pickles for each array task: fn, with the thread limit of its allocation.

    On preemption or when the time limit comes near, Slurm signals the task and submitit calls
    ``checkpoint`` (it looks for the method, as on ``submitit.helpers.Checkpointable``). Returning
    a fresh submission of this same task makes submitit requeue it under the same job id; the
    requeued task calls fn again, which resumes from the run's own checkpoint.pt."""

    def __init__(self, fn: Callable[[Job], str]) -> None:
        self.fn = fn

    def __call__(self, job: Job) -> str:
        limit_threads(max(1, job.resources.cpus))
        return self.fn(job)

    def checkpoint(self, job: Job) -> object:
        from submitit.helpers import DelayedSubmission

        return DelayedSubmission(self, job)


def run_slurm(jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
              done: Callable[[Job, str], None]) -> None:
    """One job array per distinct Resources, one array task per run; tasks that died without a
    status are resubmitted (up to max_retries), and run ids are kept in a ledger so that calling
    again while the arrays still run waits for them instead of starting the runs twice."""
    try:
        import submitit  # noqa: F401
    except ImportError:
        raise BackendUnavailable("--backend slurm needs submitit: pip install 'replicate-rl[slurm]'") from None
    sweep = _SlurmSweep(jobs, fn, options, done)
    try:
        sweep.drain()
    except KeyboardInterrupt:
        sweep.interrupted()
        raise


class _SlurmSweep:
    """One call's submissions: the executor, the ledger, the tasks in flight and deaths per run."""

    def __init__(self, jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
                 done: Callable[[Job, str], None]) -> None:
        import submitit

        self.options, self.done = options, done
        self.folder = Path(options.slurm_folder or _sweep_root(jobs[0]) / ".submitit")
        try:
            self.executor = submitit.AutoExecutor(folder=self.folder / "%j", cluster=options.cluster or "slurm",
                                                  slurm_max_num_timeout=options.max_retries)
        except RuntimeError as e:  # no srun: submitit's SlurmExecutor refuses to start
            raise BackendUnavailable(f"--backend slurm: {e}") from None
        self.ledger = _Ledger(self.folder / "submitted.json") if self.executor.cluster == "slurm" else None
        self.task = _SlurmTask(fn)
        self.active: dict[str, tuple[Job, object]] = {}
        self.deaths: dict[str, int] = {}
        self.to_submit = self.attach(jobs)

    def attach(self, jobs: list[Job]) -> list[Job]:
        """Re-attach to the runs an earlier call left queued or running; return the others."""
        rest = []
        for job in jobs:
            attached = self.ledger.attach(job.key, self.folder) if self.ledger is not None else None
            if attached is not None:
                self.active[job.key] = (job, attached)
            else:
                rest.append(job)
        if self.active:
            log.info("%d runs are still queued or running from an earlier call; waiting for them",
                     len(self.active))
        return rest

    def drain(self) -> None:
        while self.to_submit or self.active:
            if self.to_submit:
                self.submit(self.to_submit)
                self.to_submit = []
            for key, (job, sjob) in list(self.active.items()):
                if sjob.done():
                    del self.active[key]
                    self.finish(job, sjob)
            if self.active and not self.to_submit:
                time.sleep(self.options.poll_s)

    def submit(self, batch: list[Job]) -> None:
        groups: dict[Resources, list[Job]] = {}
        for job in batch:
            groups.setdefault(job.resources, []).append(job)
        for resources, group in groups.items():
            self.executor.update_parameters(**_slurm_parameters(resources, self.options))
            submitted = _within(self.options.submit_timeout_s, lambda: self.executor.map_array(self.task, group))
            for job, sjob in zip(group, submitted):
                self.active[job.key] = (job, sjob)
            if self.ledger is not None:
                self.ledger.record({job.key: sjob.job_id for job, sjob in zip(group, submitted)})
            log.info("submitted %d runs as job array %s", len(group),
                     str(submitted[0].job_id).split("_")[0])

    def finish(self, job: Job, sjob) -> None:
        """Report a finished task's status, or resubmit a task that died without one."""
        status = _outcome(job, sjob)
        if status is not None:
            self.done(job, status)
            return
        key, retries = job.key, self.options.max_retries
        self.deaths[key] = self.deaths.get(key, 0) + 1
        if self.deaths[key] > retries:
            log.error("run %s: task %s died %d times; giving up (log: %s)", key,
                      sjob.job_id, self.deaths[key], sjob.paths.stderr)
            self.done(job, "failed")
        else:
            log.warning("run %s: task %s died (state %s); resubmitting it (%d/%d), it "
                        "resumes from its checkpoint", key, sjob.job_id, sjob.state,
                        self.deaths[key], retries)
            self.to_submit.append(job)

    def interrupted(self) -> None:
        if self.ledger is not None:
            log.warning("interrupted: %d runs stay queued or running on Slurm (ids in %s); run the "
                        "same command again to wait for them, or scancel them", len(self.active),
                        self.ledger.path)
        else:
            for _, sjob in self.active.values():
                sjob.cancel(check=False)


def _within(timeout_s: float, submit: Callable[[], list]) -> list:
    """``submit()`` (sbatch, through submitit), or BackendUnavailable with sbatch's own message
    when it fails or does not answer within ``timeout_s`` (its sbatch is then killed): one line,
    exit 2, nothing run anywhere else."""
    out: dict = {}

    def call() -> None:
        try:
            out["jobs"] = submit()
        except Exception as e:  # noqa: BLE001  (re-raised below as one line)
            out["error"] = e

    t = threading.Thread(target=call, name="replicate-sbatch", daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        _kill_children("sbatch")
        raise BackendUnavailable(f"--backend slurm: sbatch did not accept the submission within {timeout_s:.0f} s "
                                 "(is the Slurm controller reachable? try sinfo)")
    if "error" in out:
        raise BackendUnavailable(f"--backend slurm: submission failed: {_sbatch_message(out['error'])}")
    return out["jobs"]


def _sbatch_message(e: Exception) -> str:
    """The line of sbatch's output that says what went wrong (submitit wraps it in several)."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    said = [line for line in lines if "error" in line.lower() and "sbatch" in line.lower()]
    return (said or [line for line in lines if "rror" in line] or lines or [type(e).__name__])[-1][:300]


def _kill_children(name: str) -> None:
    try:
        import psutil

        for child in psutil.Process().children(recursive=True):
            if child.name() == name:
                child.kill()
    except Exception:  # noqa: BLE001  (best effort: the sweep exits 2 either way)
        pass


def _outcome(job: Job, sjob) -> str | None:
    """The status a finished task returned; None when it died before writing one."""
    from submitit.core.utils import FailedJobError, UncompletedJobError

    if sjob.paths.result_pickle.exists():
        try:
            return sjob.result()
        except FailedJobError as err:
            log.error("run %s raised:\n%s", job.key, err)
            return "failed"
        except UncompletedJobError:
            pass
    return done_status(job.run_dir)


def _slurm_parameters(resources: Resources, options: BackendOptions) -> dict[str, object]:
    params: dict[str, object] = {
        "name": options.job_name,
        "timeout_min": int(resources.time_min),
        "nodes": 1,
        "tasks_per_node": 1,
        "cpus_per_task": int(resources.cpus),
        "gpus_per_node": math.ceil(resources.gpus),
        "slurm_array_parallelism": options.array_parallelism,
        "slurm_signal_delay_s": options.signal_delay_s,
        "slurm_setup": list(options.slurm_setup),
        "slurm_partition": options.partition,
        "slurm_account": options.account,
        "slurm_qos": options.qos,
    }
    if resources.mem_gb > 0:
        params["mem_gb"] = resources.mem_gb
    if options.slurm_extra:
        params["slurm_additional_parameters"] = dict(options.slurm_extra)
    return params  # submitit drops the None values and, off Slurm, the slurm_ ones


def _sweep_root(job: Job) -> Path:
    run_dir = Path(job.run_dir)
    depth = len(Path(job.key).parts)
    if run_dir.parts[-depth:] == Path(job.key).parts:
        return run_dir.parents[depth - 1]
    return run_dir.parent


@dataclass(frozen=True)
class _Ledger:
    """key -> Slurm job id of the last submission of each run, so a later call can re-attach."""

    path: Path

    def read(self) -> dict[str, str]:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return {}

    def record(self, ids: dict[str, str]) -> None:
        merged = self.read() | {k: str(v) for k, v in ids.items()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        records.write_text_atomic(self.path, json.dumps(merged, indent=1, sort_keys=True), unique=True)

    def attach(self, key: str, folder: Path) -> object | None:
        import submitit

        job_id = self.read().get(key)
        if job_id is None:
            return None
        sjob = submitit.SlurmJob(folder=folder / "%j", job_id=job_id)
        return sjob if sjob.state.split(" ")[0] in _SLURM_ACTIVE else None
