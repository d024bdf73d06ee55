"""The Ray backend: one task per run, each in a fresh worker process."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from types import ModuleType

from harness.backends.base import BackendOptions, BackendUnavailable, Job, limit_threads

log = logging.getLogger(__name__)


def _ray_task(fn: Callable[[Job], str], job: Job) -> str:
    """Body of every Ray task: fn with as many threads as CPUs the task reserved."""
    limit_threads(max(1, math.ceil(job.resources.cpus)))
    return fn(job)


def run_ray(jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
             done: Callable[[Job, str], None]) -> None:
    """One Ray task per run, each in a fresh worker process (max_calls=1: no state or GPU memory
    carried between runs); Ray restarts a task whose worker died (max_retries) and fn resumes."""
    try:
        import ray
    except ImportError:
        raise BackendUnavailable("--backend ray needs ray: pip install 'replicate-rl[ray]'") from None
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=options.ray_address)
        except Exception as err:  # ConnectionError, a timeout, a bad address: one line, no run started
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise BackendUnavailable(f"--backend ray: cannot join the Ray cluster at "
                                     f"{options.ray_address or 'a new local cluster'} ({first[:160]})") from None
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
