"""What every backend shares: the job, its resources, the engines' options, and two helpers."""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")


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
    supervise: bool = False
    """Local backend, one worker: each run in a child process that this one supervises, so that a
    native crash or a kill (SIGABRT, SIGSEGV, the OOM killer's SIGKILL) is recorded as the run's
    failure, with its signal, and its lock released (``replicate PAPER`` from the command line);
    False runs them in this process (tests that patch it, the lr=0 control)."""
    interrupt_grace_s: float = 300.0
    """Local and Ray: after Ctrl-C, how long to wait for running runs to write their checkpoint."""
    slurm_folder: str | None = None
    """submitit's folder (pickles, logs per job id, the ledger of submitted runs); None gives
    ``<sweep root>/.submitit``."""
    cluster: str | None = None
    """submitit cluster: None is Slurm, never anything else (submitit's own detection falls back
    to its local executor where ``srun`` is missing, which ran sweeps on the login node); "local"
    runs the same code path (arrays, requeue, resubmission) with processes on this machine, only
    when named, for tests."""
    submit_timeout_s: float = 120.0
    """Slurm: seconds sbatch may take to accept a submission before the sweep gives up (exit 2)."""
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


class BackendUnavailable(RuntimeError):
    """The engine is not installed or the cluster cannot be reached: exit 2, one line, no run started."""


def finished(run_dir: str, budget: int | None = None) -> bool:
    """Whether the run completed: its done.json exists and says ok, at ``budget`` frames or more
    when given (a larger budget continues the run; diverged/failed runs are left to ``fn``, which
    decides whether they are final)."""
    try:
        done = json.loads((Path(run_dir) / "done.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(done, dict) or done.get("status") != "ok":
        return False
    steps = done.get("env_steps")
    return budget is None or (isinstance(steps, (int, float)) and steps >= budget)


def done_status(run_dir: str) -> str | None:
    try:
        status = json.loads((Path(run_dir) / "done.json").read_text()).get("status")
        return status if isinstance(status, str) else None
    except (OSError, ValueError, AttributeError):
        return None


NATIVE_CRASHES = frozenset({signal.SIGABRT, signal.SIGSEGV, signal.SIGBUS, signal.SIGILL, signal.SIGFPE})
"""Signals of a process that crashed in native code (abort, segfault): running it again gives the
same crash, so a backend records it as failed at once instead of retrying."""


def exit_text(exitcode: int | None) -> str:
    """``signal SIGABRT`` for a process killed by a signal, ``exit 3`` otherwise."""
    if exitcode is not None and exitcode < 0:
        try:
            return f"signal {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit {exitcode}"


def record_death(job: Job, reason: str) -> None:
    """The parent's record of a run whose process died without a status: done.json ``failed``
    with ``reason`` (the run's own could not be written), and the run's lock, whose holder is
    gone, released. A run that finished ok, or never made its directory, is left alone."""
    from harness import locks, records

    run_dir = Path(job.run_dir)
    if not run_dir.is_dir() or done_status(job.run_dir) == "ok":
        return
    try:
        records.write_json_atomic(run_dir / "done.json", {"status": "failed", "reason": reason, "env_steps": 0})
    except OSError as e:
        log.error("run %s: done.json could not be written (%s)", job.key, e.strerror)
    locks.clear_stale(run_dir)


def limit_threads(n: int) -> None:
    """Give this process n intra-op threads; env vars for libraries not loaded yet, torch directly
    if it is (importing torch just for this would cost every worker a second)."""
    for var in _THREAD_VARS:
        os.environ[var] = str(n)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)


def cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
