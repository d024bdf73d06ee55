"""Where a sweep's runs execute: this machine's cores, a Slurm cluster (submitit) or a Ray cluster.

Every backend calls the same ``fn(job) -> status`` on the same run directories, so a sweep gives the
same results wherever it runs. Nothing here makes a run resumable: ``fn`` is (it resumes from the
run's checkpoint.pt and returns at once for a finished run), so a backend only has to call it again
after a crash, a preemption or a resubmission of the whole sweep. Runs whose done.json says ``ok``
are skipped before submission, so a resubmitted sweep only queues what is left.

Failures come in two kinds, handled alike on every backend:
- the worker died (killed, out of memory, node lost): ``fn`` is called again, up to
  ``BackendOptions.max_retries`` times, and resumes from the checkpoint (a Slurm preemption or
  time-out is not a death: submitit requeues the task itself, see ``_SlurmTask``);
- ``fn`` raised: the run is reported ``failed`` with its traceback in the log, not retried (a bug
  does not go away by running it again).

GPUs on the local backend: each run that declares ``resources.gpus > 0`` is started with
``CUDA_VISIBLE_DEVICES`` set to the least-loaded visible device(s), so with more workers than GPUs
the runs are spread round-robin; ``fn`` should use ``cuda`` (device 0 of what it sees). A run that
declares no GPU sees none, as it would on Slurm. With ``workers=1`` runs execute in this process,
serially, with this process's environment (no pinning): the mode for debugging.
"""

from __future__ import annotations

import ctypes
import json
import logging
import math
import multiprocessing
import multiprocessing.connection
import os
import pickle
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

log = logging.getLogger(__name__)

BACKENDS = ("local", "slurm", "ray")
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_SLURM_ACTIVE = ("PENDING", "RUNNING", "REQUEUED", "CONFIGURING", "COMPLETING", "RESIZING",
                 "SUSPENDED", "REQUEUE_HOLD", "REQUEUE_FED")


@dataclass(frozen=True)
class Resources:
    """What one run needs; the request sent to Slurm or Ray, and the GPU pinning on local."""

    gpus: float = 0.0
    """GPUs per run. Fractional values share a GPU on Ray; Slurm and local round up."""
    cpus: int = 1
    """CPU cores per run (Slurm cpus_per_task, Ray num_cpus, and the run's thread count there)."""
    mem_gb: float = 4.0
    """Host memory per run in GiB (Slurm mem, Ray memory); 0 asks for nothing."""
    time_min: int = 60
    """Wall-clock limit of one Slurm job; a run that needs longer is requeued and resumes."""


@dataclass(frozen=True)
class Job:
    """One run, as a worker receives it: picklable, plain data only."""

    key: str
    """``paper/tier/arm/task/seed_S``: the run's name and its directory under the sweep root."""
    run_dir: str
    """Absolute path of the run directory (``fn`` writes it; backends only read done.json)."""
    payload: dict = field(hash=False)
    """Everything ``fn`` needs (the resolved config), JSON-able."""
    resources: Resources = Resources()
    """What to request for this run."""


@dataclass(frozen=True)
class BackendOptions:
    """Knobs of the engines; every default works on a laptop and on a plain Slurm/Ray cluster."""

    max_retries: int = 3
    """Times a run is restarted after its worker died (it resumes from its checkpoint). On Slurm
    this also bounds requeues after a time-out; requeues after preemption are not counted."""
    threads_per_run: int | None = None
    """Local backend: intra-op threads per run; None gives max(1, cores // workers)."""
    gpus: tuple[str, ...] | None = None
    """Local backend: devices to share among runs (CUDA ids); None reads CUDA_VISIBLE_DEVICES, else
    asks torch how many there are."""
    interrupt_grace_s: float = 300.0
    """Local and Ray: after Ctrl-C, how long to wait for running runs to write their checkpoint."""
    slurm_folder: str | None = None
    """submitit's folder (pickles, logs per job id, the ledger of submitted runs); None gives
    ``<sweep root>/.submitit``."""
    cluster: str | None = None
    """submitit cluster: None detects Slurm; "local" runs the same code path (arrays, requeue,
    resubmission) with processes on this machine, for tests."""
    partition: str | None = None
    """Slurm partition (None: the cluster's default)."""
    account: str | None = None
    """Slurm account to charge (None: the user's default)."""
    qos: str | None = None
    """Slurm quality of service (None: the default)."""
    array_parallelism: int = 64
    """Most array tasks of one array running at once."""
    signal_delay_s: int = 120
    """Seconds before the time limit at which Slurm signals the run to requeue itself."""
    slurm_setup: tuple[str, ...] = ()
    """Shell lines run before each task (``module load cuda``, ``source .venv/bin/activate``)."""
    slurm_extra: tuple[tuple[str, str], ...] = ()
    """Further sbatch options as (name, value) pairs, e.g. (("constraint", "a100"),)."""
    job_name: str = "replicate"
    """Slurm job name."""
    poll_s: float = 5.0
    """Slurm: seconds between polls of job states."""
    ray_address: str | None = None
    """Ray cluster to join ("auto", "ray://host:10001"); None uses the cluster this process already
    joined, else starts a local one for the sweep."""


def run_jobs(jobs: list[Job], fn: Callable[[Job], str], backend: str = "local", workers: int = 1,
             options: BackendOptions | None = None,
             on_done: Callable[[Job, str], None] | None = None) -> dict[str, str]:
    """Run every job through ``fn`` on ``backend``; return key -> status ("ok" | "diverged" |
    "failed"). ``fn`` must be a module-level function (workers import it by name). ``on_done``
    fires once per job as its status is known, skipped (already finished) runs included.
    Interrupting and calling again with the same arguments loses nothing."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    keys = [job.key for job in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("two jobs share a key (and so a run directory)")
    options = options or BackendOptions()
    results: dict[str, str] = {}

    def done(job: Job, status: str) -> None:
        results[job.key] = status
        if on_done is not None:
            on_done(job, status)

    pending = []
    for job in jobs:
        if finished(job.run_dir):
            done(job, "ok")
        else:
            pending.append(job)
    if len(pending) < len(jobs):
        log.info("skipping %d finished runs, %d to run", len(jobs) - len(pending), len(pending))
    if pending:
        if backend == "local" and workers == 1:
            _run_serial(pending, fn, options, done)
        elif backend == "local":
            _run_pool(pending, fn, workers, options, done)
        elif backend == "slurm":
            _run_slurm(pending, fn, options, done)
        else:
            _run_ray(pending, fn, options, done)
    return {job.key: results[job.key] for job in jobs}


def finished(run_dir: str) -> bool:
    """Whether the run completed: its done.json exists and says ok (diverged/failed runs are left
    to ``fn``, which decides whether they are final)."""
    return _done_status(run_dir) == "ok"


def _done_status(run_dir: str) -> str | None:
    try:
        return json.loads((Path(run_dir) / "done.json").read_text()).get("status")
    except (OSError, ValueError, AttributeError):
        return None


def _limit_threads(n: int) -> None:
    """Give this process n intra-op threads; env vars for libraries not loaded yet, torch directly
    if it is (importing torch just for this would cost every worker a second)."""
    for var in _THREAD_VARS:
        os.environ[var] = str(n)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


# ---------------------------------------------------------------------------------------- local


def _run_serial(jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
                done: Callable[[Job, str], None]) -> None:
    """In this process, one run after another; Ctrl-C reaches fn directly, which checkpoints."""
    if options.threads_per_run:
        _limit_threads(options.threads_per_run)
    for job in jobs:
        try:
            status = fn(job)
        except Exception:
            log.exception("run %s raised", job.key)
            status = "failed"
        done(job, status)


def _child(fn_bytes: bytes, job_bytes: bytes, threads: int, parent: int,
           conn: multiprocessing.connection.Connection) -> None:
    """Entry point of a local worker process: one run, its status sent back through conn."""
    os.setpgrp()  # Ctrl-C reaches only the parent, which forwards exactly one SIGINT
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even if started with it ignored
    if sys.platform == "linux":  # a parent killed outright interrupts its runs as Ctrl-C would
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGINT))
        if os.getppid() != parent:
            return
    _limit_threads(threads)
    fn, job = pickle.loads(fn_bytes), pickle.loads(job_bytes)
    try:
        status = fn(job)
    except KeyboardInterrupt:
        sys.exit(130)  # interrupted after its checkpoint: no status, the parent is stopping
    except Exception:
        traceback.print_exc()
        status = "failed"
    conn.send(status)
    conn.close()


@dataclass
class _Worker:
    job: Job
    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    gpus: tuple[str, ...]


def _run_pool(jobs: list[Job], fn: Callable[[Job], str], workers: int, options: BackendOptions,
              done: Callable[[Job, str], None]) -> None:
    """At most ``workers`` runs at once, each in a fresh spawned process (no state leaks between
    runs, a crash takes down one run only and is retried)."""
    ctx = multiprocessing.get_context("spawn")
    threads = options.threads_per_run or max(1, _cores() // workers)
    devices = _local_gpus(options) if any(job.resources.gpus > 0 for job in jobs) else ()
    if any(job.resources.gpus > 0 for job in jobs) and not devices:
        log.warning("runs ask for GPUs but none is visible; they run with the environment as is")
    load = dict.fromkeys(devices, 0)
    fn_bytes = pickle.dumps(fn)
    queue = deque(jobs)
    deaths: dict[str, int] = {}
    running: dict[int, _Worker] = {}

    def start(job: Job) -> None:
        gpus: tuple[str, ...] = ()
        env: dict[str, str | None] = {}
        if devices:
            want = min(len(devices), math.ceil(job.resources.gpus))
            gpus = tuple(sorted(devices, key=lambda d: (load[d], devices.index(d)))[:want])
            env["CUDA_VISIBLE_DEVICES"] = ",".join(gpus)
            for d in gpus:
                load[d] += 1
        elif job.resources.gpus == 0:
            env["CUDA_VISIBLE_DEVICES"] = ""
        recv, send = ctx.Pipe(duplex=False)
        process = ctx.Process(target=_child, name=f"run:{job.key}",
                              args=(fn_bytes, pickle.dumps(job), threads, os.getpid(), send))
        with _environ(env):  # a spawned child copies the environment at start, before any import
            process.start()
        send.close()
        running[process.sentinel] = _Worker(job, process, recv, gpus)

    def reap(sentinel: int) -> tuple[Job, str | None, int | None]:
        worker = running.pop(sentinel)
        worker.process.join()
        try:
            status = worker.conn.recv()
        except EOFError:  # died before sending: killed, or interrupted
            status = None
        worker.conn.close()
        for d in worker.gpus:
            load[d] -= 1
        return worker.job, status, worker.process.exitcode

    try:
        while queue or running:
            while queue and len(running) < workers:
                start(queue.popleft())
            for sentinel in multiprocessing.connection.wait(list(running)):
                job, status, exitcode = reap(sentinel)
                if status is not None:
                    done(job, status)
                    continue
                deaths[job.key] = deaths.get(job.key, 0) + 1
                if deaths[job.key] > options.max_retries:
                    log.error("run %s: worker died %d times (exit %s); giving up", job.key,
                              deaths[job.key], exitcode)
                    done(job, "failed")
                else:
                    log.warning("run %s: worker died (exit %s); restarting it (%d/%d), it resumes "
                                "from its checkpoint", job.key, exitcode, deaths[job.key],
                                options.max_retries)
                    queue.appendleft(job)
    except KeyboardInterrupt:
        queue.clear()
        _stop_workers(running, reap, done, options.interrupt_grace_s)
        raise


def _stop_workers(running: dict[int, _Worker],
                  reap: Callable[[int], tuple[Job, str | None, int | None]],
                  done: Callable[[Job, str], None], grace_s: float) -> None:
    """Forward one SIGINT to each running run so it checkpoints, wait for them to exit; a second
    Ctrl-C (or the grace period running out) kills them, losing only work since their last
    checkpoint."""
    log.warning("interrupted: waiting for %d running runs to checkpoint (Ctrl-C again to kill)",
                len(running))
    for worker in running.values():
        if worker.process.pid is not None:
            try:
                os.kill(worker.process.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace_s
    try:
        while running and time.monotonic() < deadline:
            left = max(0.0, deadline - time.monotonic())
            for sentinel in multiprocessing.connection.wait(list(running), timeout=left):
                job, status, _ = reap(sentinel)
                if status is not None:
                    done(job, status)
    except KeyboardInterrupt:
        pass
    for worker in running.values():
        worker.process.kill()
        worker.process.join()


@contextmanager
def _environ(changes: dict[str, str | None]) -> Iterator[None]:
    old = {k: os.environ.get(k) for k in changes}
    try:
        for k, v in changes.items():
            _setenv(k, v)
        yield
    finally:
        for k, v in old.items():
            _setenv(k, v)


def _setenv(key: str, value: str | None) -> None:
    if value is None:
        os.environ.pop(key, None)
    else:
        os.environ[key] = value


def _local_gpus(options: BackendOptions) -> tuple[str, ...]:
    if options.gpus is not None:
        return tuple(options.gpus)
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is not None:
        return tuple(d.strip() for d in visible.split(",") if d.strip())
    try:
        import torch
    except ImportError:
        return ()
    return tuple(str(i) for i in range(torch.cuda.device_count()))


# ---------------------------------------------------------------------------------------- slurm


class _SlurmTask:
    """What submitit pickles for each array task: fn, with the thread limit of its allocation.

    On preemption or when the time limit comes near, Slurm signals the task and submitit calls
    ``checkpoint`` (it looks for the method, as on ``submitit.helpers.Checkpointable``). Returning
    a fresh submission of this same task makes submitit requeue it under the same job id; the
    requeued task calls fn again, which resumes from the run's own checkpoint.pt."""

    def __init__(self, fn: Callable[[Job], str]) -> None:
        self.fn = fn

    def __call__(self, job: Job) -> str:
        _limit_threads(max(1, job.resources.cpus))
        return self.fn(job)

    def checkpoint(self, job: Job) -> object:
        from submitit.helpers import DelayedSubmission

        return DelayedSubmission(self, job)


def _run_slurm(jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
               done: Callable[[Job, str], None]) -> None:
    """One job array per distinct Resources, one array task per run; tasks that died without a
    status are resubmitted (up to max_retries), and run ids are kept in a ledger so that calling
    again while the arrays still run waits for them instead of starting the runs twice."""
    try:
        import submitit
        from submitit.core.utils import FailedJobError, UncompletedJobError
    except ImportError as err:
        raise RuntimeError("the slurm backend needs submitit: pip install 'replicate-rl[slurm]'") \
            from err
    folder = Path(options.slurm_folder or _sweep_root(jobs[0]) / ".submitit")
    executor = submitit.AutoExecutor(folder=folder / "%j", cluster=options.cluster,
                                     slurm_max_num_timeout=options.max_retries)
    ledger = _Ledger(folder / "submitted.json") if executor.cluster == "slurm" else None
    task = _SlurmTask(fn)
    active: dict[str, tuple[Job, submitit.Job]] = {}
    deaths: dict[str, int] = {}
    to_submit: list[Job] = []
    for job in jobs:
        attached = ledger.attach(job.key, folder) if ledger is not None else None
        if attached is not None:
            active[job.key] = (job, attached)
        else:
            to_submit.append(job)
    if active:
        log.info("%d runs are still queued or running from an earlier call; waiting for them",
                 len(active))

    def submit(batch: list[Job]) -> None:
        groups: dict[Resources, list[Job]] = {}
        for job in batch:
            groups.setdefault(job.resources, []).append(job)
        for resources, group in groups.items():
            executor.update_parameters(**_slurm_parameters(resources, options))
            submitted = executor.map_array(task, group)
            for job, sjob in zip(group, submitted):
                active[job.key] = (job, sjob)
            if ledger is not None:
                ledger.record({job.key: sjob.job_id for job, sjob in zip(group, submitted)})
            log.info("submitted %d runs as job array %s", len(group),
                     str(submitted[0].job_id).split("_")[0])

    def outcome(job: Job, sjob: submitit.Job) -> str | None:
        if sjob.paths.result_pickle.exists():
            try:
                return sjob.result()
            except FailedJobError as err:
                log.error("run %s raised:\n%s", job.key, err)
                return "failed"
            except UncompletedJobError:
                pass
        return _done_status(job.run_dir)  # None: the task died before writing a status

    try:
        while to_submit or active:
            if to_submit:
                submit(to_submit)
                to_submit = []
            for key, (job, sjob) in list(active.items()):
                if not sjob.done():
                    continue
                del active[key]
                status = outcome(job, sjob)
                if status is not None:
                    done(job, status)
                    continue
                deaths[key] = deaths.get(key, 0) + 1
                if deaths[key] > options.max_retries:
                    log.error("run %s: task %s died %d times; giving up (log: %s)", key,
                              sjob.job_id, deaths[key], sjob.paths.stderr)
                    done(job, "failed")
                else:
                    log.warning("run %s: task %s died (state %s); resubmitting it (%d/%d), it "
                                "resumes from its checkpoint", key, sjob.job_id, sjob.state,
                                deaths[key], options.max_retries)
                    to_submit.append(job)
            if active and not to_submit:
                time.sleep(options.poll_s)
    except KeyboardInterrupt:
        if ledger is not None:
            log.warning("interrupted: %d runs stay queued or running on Slurm (ids in %s); run the "
                        "same command again to wait for them, or scancel them", len(active),
                        ledger.path)
        else:
            for _, sjob in active.values():
                sjob.cancel(check=False)
        raise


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
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(merged, indent=1, sort_keys=True))
        os.replace(tmp, self.path)

    def attach(self, key: str, folder: Path) -> object | None:
        import submitit

        job_id = self.read().get(key)
        if job_id is None:
            return None
        sjob = submitit.SlurmJob(folder=folder / "%j", job_id=job_id)
        return sjob if sjob.state.split(" ")[0] in _SLURM_ACTIVE else None


# ------------------------------------------------------------------------------------------ ray


def _ray_task(fn: Callable[[Job], str], job: Job) -> str:
    """Body of every Ray task: fn with as many threads as CPUs the task reserved."""
    _limit_threads(max(1, math.ceil(job.resources.cpus)))
    return fn(job)


def _run_ray(jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
             done: Callable[[Job, str], None]) -> None:
    """One Ray task per run, each in a fresh worker process (max_calls=1: no state or GPU memory
    carried between runs); Ray restarts a task whose worker died (max_retries) and fn resumes."""
    try:
        import ray
    except ImportError as err:
        raise RuntimeError("the ray backend needs ray: pip install 'replicate-rl[ray]'") from err
    started = not ray.is_initialized()
    if started:
        ray.init(address=options.ray_address)
    try:
        remote = ray.remote(max_calls=1)(_ray_task)
        fn_ref = ray.put(fn)
        refs = {}
        for job in jobs:
            r = job.resources
            request: dict[str, object] = {"num_cpus": r.cpus, "num_gpus": r.gpus,
                                          "max_retries": options.max_retries,
                                          "retry_exceptions": False}
            if r.mem_gb > 0:
                request["memory"] = int(r.mem_gb * 2**30)
            refs[remote.options(**request).remote(fn_ref, job)] = job
        try:
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
                for ref in ready:
                    job = refs.pop(ref)
                    done(job, _ray_outcome(ray, ref, job))
        except KeyboardInterrupt:
            log.warning("interrupted: cancelling %d runs (running ones get KeyboardInterrupt and "
                        "checkpoint)", len(refs))
            for ref in refs:
                ray.cancel(ref)
            ray.wait(list(refs), num_returns=len(refs), timeout=options.interrupt_grace_s)
            raise
    finally:
        if started:
            ray.shutdown()


def _ray_outcome(ray: ModuleType, ref: object, job: Job) -> str:
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as err:
        log.error("run %s raised:\n%s", job.key, err)
        return "failed"
    except ray.exceptions.RayError as err:
        log.error("run %s: its worker died more than max_retries times: %s", job.key, err)
        return "failed"
