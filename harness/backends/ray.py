"""The Ray backend: one task per run, each in a fresh worker process."""

from __future__ import annotations

import logging
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

from harness.backends.base import BackendOptions, BackendUnavailable, Job, limit_threads

log = logging.getLogger(__name__)


def _ray_task(fn: Callable[[Job], str], job: Job) -> str:
    """Body of every Ray task: fn with as many threads as CPUs the task reserved."""
    limit_threads(max(1, math.ceil(job.resources.cpus)))
    return fn(job)


PROBE_TIMEOUT_S = 5.0
"""Seconds a Ray address's port may take to accept a TCP connection (ray.init itself retries a
dead address for minutes)."""


def cluster_file() -> Path:
    """Where a running Ray head records its address, which ``ray.init(address="auto")`` reads."""
    return Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"


def _auto_address() -> tuple[str | None, str]:
    """The address "auto" stands for, and where it came from: ``RAY_ADDRESS``, else the cluster
    file a head left (a stale one makes ray.init retry a dead head for minutes); None when
    neither says (ray.init then fails at once: no running instance)."""
    env = os.environ.get("RAY_ADDRESS")
    if env and env != "auto":
        return env, "RAY_ADDRESS"
    try:
        recorded = cluster_file().read_text().split()
    except OSError:
        return None, ""
    return (recorded[0], str(cluster_file())) if recorded else (None, "")


def _unanswered(address: str | None, timeout_s: float = PROBE_TIMEOUT_S) -> str | None:
    """Why nothing answers at a ``host:port`` or ``ray://host:port`` address, in a few words;
    None when its port accepts a connection, or for no address (a new local cluster). "auto" is
    probed at the address it stands for (``_auto_address``)."""
    import socket

    if not address:
        return None
    source = ""
    if address == "auto":
        address, source = _auto_address()
        if address is None:
            return None
        source = f" (--ray-address auto, from {source})"
    hostport = address.split("://", 1)[-1].rsplit("/", 1)[0]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        return None  # not host:port: ray.init says what it makes of it
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return None
    except socket.timeout:
        return f"nothing answers at {host}:{port} within {timeout_s:g} s{source}"
    except OSError as e:
        return f"nothing answers at {host}:{port}: {e.strerror or e}{source}"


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
        unanswered = _unanswered(options.ray_address)
        if unanswered:
            raise BackendUnavailable(f"--backend ray: cannot join the Ray cluster at {options.ray_address} "
                                     f"({unanswered})")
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
