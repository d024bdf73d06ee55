"""The local backend: this machine's cores, serially in this process or in a pool of spawned workers."""

from __future__ import annotations

import ctypes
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
from dataclasses import dataclass

from harness.locks import LockLost
from harness.backends.base import (NATIVE_CRASHES, BackendOptions, Job, cores, exit_text, limit_threads,
                                   record_death)

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def run_serial(jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
                done: Callable[[Job, str], None]) -> None:
    """In this process, one run after another; Ctrl-C reaches fn directly, which checkpoints."""
    if options.threads_per_run:
        limit_threads(options.threads_per_run)
    for job in jobs:
        try:
            status = fn(job)
        except LockLost:
            raise  # the directory is another process's now: stop the sweep, one line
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
    try:
        limit_threads(threads)
        fn, job = pickle.loads(fn_bytes), pickle.loads(job_bytes)  # imports the run's modules
        status = fn(job)
    except KeyboardInterrupt as e:
        # interrupted after its checkpoint, or still starting (unpickling imports its modules, and
        # a Ctrl-C there must not print a traceback): no status, the parent is stopping; the run's
        # own exit line (where it stopped, what it kept) goes to the parent for its exit line
        if str(e):
            try:
                conn.send(INTERRUPTED + str(e))
            except (OSError, ValueError):
                pass
        sys.exit(130)
    except LockLost as e:  # the directory is another process's now: the parent stops the sweep
        status = LOST + str(e)
    except Exception:
        traceback.print_exc()
        status = "failed"
    conn.send(status)
    conn.close()


INTERRUPTED = "interrupted: "
"""Prefix of what a worker stopped by a signal sends instead of a status: its exit line."""
LOST = "lock lost: "
"""Prefix of what a worker whose run lost its lock sends instead of a status: LockLost's line."""


@dataclass
class _Worker:
    job: Job
    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    gpus: tuple[str, ...]


def run_pool(jobs: list[Job], fn: Callable[[Job], str], workers: int, options: BackendOptions,
             done: Callable[[Job, str], None], pin_gpus: bool = True) -> None:
    """At most ``workers`` runs at once, each in a fresh spawned process (no state leaks between
    runs, a crash takes down one run only and is retried). ``pin_gpus`` False leaves each run the
    devices this process sees (the supervisor of one run at a time: ``--device cuda:1`` stays)."""
    pool = _Pool(jobs, fn, workers, options, done, pin_gpus)
    try:
        pool.drain()
    except LockLost:
        pool.queue.clear()
        _stop_workers(pool.running, pool.reap, done, options.interrupt_grace_s)
        raise
    except KeyboardInterrupt as e:
        pool.queue.clear()
        _stop_workers(pool.running, pool.reap, done, options.interrupt_grace_s)
        said = "; ".join(pool.interrupted)
        if said and not str(e):  # the runs' own exit lines: where each stopped and what it kept
            raise KeyboardInterrupt(said) from None
        raise


def run_supervised(jobs: list[Job], fn: Callable[[Job], str], options: BackendOptions,
                   done: Callable[[Job, str], None]) -> None:
    """One run after another, each in a child process that this one supervises: a run that dies
    natively (SIGABRT, SIGSEGV, ...) or is killed (SIGKILL from the OOM killer) is recorded by this
    process, done.json ``failed`` with the signal and its lock released, instead of taking the
    sweep (and its record) down with it. Ctrl-C and SIGTERM reach this process, which forwards one
    SIGINT to the run, waits for its checkpoint and stops (KeyboardInterrupt, with the run's exit
    line); the run's output is the same as in this process."""
    run_pool(jobs, fn, 1, options, done, pin_gpus=False)


class _Pool:
    """The local pool's state: the queue, the running workers, GPU load and deaths per run."""

    def __init__(self, jobs: list[Job], fn: Callable[[Job], str], workers: int,
                 options: BackendOptions, done: Callable[[Job, str], None], pin_gpus: bool = True) -> None:
        self.ctx = multiprocessing.get_context("spawn")
        self.workers, self.options, self.done = workers, options, done
        self.threads = options.threads_per_run or max(1, cores() // workers)
        self.interrupted: list[str] = []
        self.pin_gpus = pin_gpus
        wants_gpu = pin_gpus and any(job.resources.gpus > 0 for job in jobs)
        self.devices = _local_gpus(options) if wants_gpu else ()
        if wants_gpu and not self.devices:
            log.warning("runs ask for GPUs but none is visible; they run with the environment as is")
        self.load = dict.fromkeys(self.devices, 0)
        self.fn_bytes = pickle.dumps(fn)
        self.queue = deque(jobs)
        self.deaths: dict[str, int] = {}
        self.running: dict[int, _Worker] = {}

    def drain(self) -> None:
        """Keep ``workers`` runs going until every run has a status."""
        while self.queue or self.running:
            while self.queue and len(self.running) < self.workers:
                self.start(self.queue.popleft())
            for sentinel in multiprocessing.connection.wait(list(self.running)):
                job, status, exitcode = self.reap(sentinel)
                if status is not None:
                    self.done(job, status)
                else:
                    self.died(job, exitcode)

    def pin(self, job: Job) -> tuple[tuple[str, ...], dict[str, str | None]]:
        """The least-loaded devices for a run that wants GPUs, none for one that does not."""
        gpus: tuple[str, ...] = ()
        env: dict[str, str | None] = {}
        if self.devices:
            want = min(len(self.devices), math.ceil(job.resources.gpus))
            gpus = tuple(sorted(self.devices, key=lambda d: (self.load[d], self.devices.index(d)))[:want])
            env["CUDA_VISIBLE_DEVICES"] = ",".join(gpus)
            for d in gpus:
                self.load[d] += 1
        elif job.resources.gpus == 0 and self.pin_gpus:
            env["CUDA_VISIBLE_DEVICES"] = ""
        return gpus, env

    def start(self, job: Job) -> None:
        gpus, env = self.pin(job)
        recv, send = self.ctx.Pipe(duplex=False)
        process = self.ctx.Process(target=_child, name=f"run:{job.key}",
                                   args=(self.fn_bytes, pickle.dumps(job), self.threads, os.getpid(), send))
        with _environ(env):  # a spawned child copies the environment at start, before any import
            process.start()
        send.close()
        self.running[process.sentinel] = _Worker(job, process, recv, gpus)

    def reap(self, sentinel: int) -> tuple[Job, str | None, int | None]:
        worker = self.running.pop(sentinel)
        worker.process.join()
        try:
            status = worker.conn.recv()
        except EOFError:  # died before sending: killed, or interrupted
            status = None
        if isinstance(status, str) and status.startswith(INTERRUPTED):  # stopped by a signal, checkpointed
            self.interrupted.append(status[len(INTERRUPTED):])
            status = None
        worker.conn.close()
        for d in worker.gpus:
            self.load[d] -= 1
        if isinstance(status, str) and status.startswith(LOST):
            raise LockLost(status[len(LOST):])
        return worker.job, status, worker.process.exitcode

    def died(self, job: Job, exitcode: int | None) -> None:
        """A worker that sent no status is restarted (it resumes) up to max_retries times; one
        that crashed natively (SIGABRT, SIGSEGV, ...) would crash again and is not. A run given up
        is recorded failed, with how its worker died, in its done.json, and its lock released."""
        self.deaths[job.key] = self.deaths.get(job.key, 0) + 1
        how = exit_text(exitcode)
        if exitcode is not None and exitcode < 0 and -exitcode in NATIVE_CRASHES:
            reason = f"its process crashed natively ({how}); see the run's output above"
            log.error("run %s: %s", job.key, reason)
            record_death(job, reason)
            self.done(job, "failed")
        elif self.deaths[job.key] > self.options.max_retries:
            log.error("run %s: worker died %d times (%s); giving up", job.key,
                      self.deaths[job.key], how)
            record_death(job, f"its process died {self.deaths[job.key]} times (last: {how})")
            self.done(job, "failed")
        else:
            log.warning("run %s: worker died (exit %s); restarting it (%d/%d), it resumes "
                        "from its checkpoint", job.key, exitcode, self.deaths[job.key],
                        self.options.max_retries)
            self.queue.appendleft(job)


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
