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

import logging
from collections.abc import Callable

from harness.backends.base import BackendOptions, BackendUnavailable, Job, Resources, finished
from harness.backends.local import run_pool, run_serial, run_supervised
from harness.backends.ray import run_ray
from harness.backends.slurm import run_slurm

__all__ = ["BACKENDS", "BackendOptions", "BackendUnavailable", "Job", "Resources", "check_backend", "finished",
           "run_jobs"]

log = logging.getLogger(__name__)

BACKENDS = ("local", "slurm", "ray")


def check_backend(backend: str, options: BackendOptions | None = None) -> None:
    """Refuse, before any run starts, a backend that cannot do what it says: the engine missing
    (submitit, ray), ``slurm`` where there is no Slurm (unless ``options.cluster`` names submitit's
    "local" executor explicitly, as the tests do), a Ray address that cannot be reached (checked
    when the sweep joins it: ``run_ray``). Raises BackendUnavailable with one line."""
    options = options or BackendOptions()
    if backend == "slurm":
        try:
            import submitit  # noqa: F401
        except ImportError:
            raise BackendUnavailable("--backend slurm needs submitit: pip install 'replicate-rl[slurm]'") from None
        if options.cluster is None:
            import shutil

            missing = [c for c in ("sbatch", "srun") if shutil.which(c) is None]
            if missing:
                verb = "is" if len(missing) == 1 else "are"
                raise BackendUnavailable(f"--backend slurm: no Slurm here ({' and '.join(missing)} {verb} not on PATH); "
                                         "run on a login node, or use --backend local")
    elif backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise BackendUnavailable("--backend ray needs ray: pip install 'replicate-rl[ray]'") from None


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
    check_backend(backend, options)
    results: dict[str, str] = {}

    def done(job: Job, status: str) -> None:
        results[job.key] = status
        if on_done is not None:
            on_done(job, status)

    pending = []
    for job in jobs:
        if finished(job.run_dir, (job.payload.get("spec") or {}).get("budget")):
            done(job, "ok")
        else:
            pending.append(job)
    if len(pending) < len(jobs):
        log.info("skipping %d finished runs, %d to run", len(jobs) - len(pending), len(pending))
    if pending:
        if backend == "local" and workers == 1 and options.supervise:
            run_supervised(pending, fn, options, done)
        elif backend == "local" and workers == 1:
            run_serial(pending, fn, options, done)
        elif backend == "local":
            run_pool(pending, fn, workers, options, done)
        elif backend == "slurm":
            run_slurm(pending, fn, options, done)
        else:
            run_ray(pending, fn, options, done)
    return {job.key: results[job.key] for job in jobs}
