"""One writer per directory: the ``.lock`` file of a run directory (held by the run) and of a
sweep's tier directory (held by ``replicate PAPER`` and ``replicate report``).

The lock is a file created with ``O_CREAT | O_EXCL``, which is atomic on local filesystems and on
the shared ones Slurm sites use (NFSv3 and v4 with Linux clients, Lustre, GPFS/Spectrum Scale,
BeeGFS); it holds ``{"pid", "host", "started", "pid_started"}`` and a thread touches its mtime
every ``HEARTBEAT_S`` while it is held. Whether a lock is stale, and taken over, depends on where
its holder is. On this host, liveness alone decides: stale when its pid is gone or is now another
process (its start time differs from ``pid_started``), never for its age, so a sweep suspended
for an hour (Ctrl-Z, a Slurm suspend) stays the owner. On another host, whose pids cannot be
asked, the heartbeat decides: stale when it is older than ``STALE_S`` (a node that died). A lock
file that is not a lock's JSON (damaged, or another program's) is refused as unreadable, saying
so, unless its mtime is older than ``STALE_S``. A holder whose lock was taken over (it was
suspended, or its node cut off, past ``STALE_S``) finds out from :func:`check` before its next
write and stops with one line (:class:`LockLost`). Taking over goes through a second exclusive file (``.lock.break``), so two processes
that both find the same stale lock cannot both take it. Locks are re-entrant within a process
(the sweep writes its report under its own lock).
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from contextlib import contextmanager
from pathlib import Path

HEARTBEAT_S = 30.0
STALE_S = 300.0
LOCK_NAME = ".lock"

_held: dict[str, int] = {}
_mine: dict[str, dict] = {}
"""The record this process wrote into each lock it holds, to tell a lock taken over from its own."""
_guard = threading.Lock()


class Locked(RuntimeError):
    """Another live process holds the lock; the message is one line naming it."""


class LockLost(RuntimeError):
    """A lock this process held is now another's (a process on another host took it over after
    this one's heartbeat stopped for over ``STALE_S``: suspended, or cut off): the holder must stop
    without writing the directory again. The message is one line naming the new holder."""


def _describe(info: dict, path: Path) -> str:
    if not _readable(info):
        return (f"{path.parent} has an unreadable lock file {path} (not the pid/host record a replicate lock "
                f"holds); remove it if no replicate process is using {path.parent}")
    return (f"{path.parent} is in use by pid {info.get('pid')} on {info.get('host')} since "
            f"{info.get('started')} (lock {path}; remove it only if that process is gone)")


def _readable(info: dict) -> bool:
    return isinstance(info.get("host"), str) and isinstance(info.get("pid"), int) and not isinstance(info["pid"], bool)


def _start_time(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), or None where it cannot be told."""
    try:
        import psutil

        return float(psutil.Process(int(pid)).create_time())
    except Exception:  # gone, not permitted, or no psutil: judged by the pid alone
        return None


def _read(path: Path) -> dict | None:
    try:
        info = json.loads(path.read_text())
        return info if isinstance(info, dict) else {}
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {}  # being written, or damaged: judged by its age


def _age(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except FileNotFoundError:
        return 0.0


def _alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True
    return True


def stale(path: Path, info: dict) -> bool:
    """Whether the lock's holder is gone: on this host by its pid (and that pid's start time),
    however old the heartbeat; on another host, or unreadable, by the heartbeat's age."""
    if _readable(info) and info["host"] == socket.gethostname():
        if not _alive(info["pid"]):
            return True
        then, now = info.get("pid_started"), _start_time(info["pid"])
        return isinstance(then, (int, float)) and now is not None and abs(now - then) > 1.0  # pid reused
    return _age(path) > STALE_S


def holder(directory: Path) -> dict | None:
    """Who holds ``directory``'s lock now (its pid, host and start), or None when no live process
    does: a report tells a running run from an interrupted one by it."""
    path = Path(directory) / LOCK_NAME
    info = _read(path)
    if info is None or stale(path, info):
        return None
    return info


def _create(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        json.dump({"pid": os.getpid(), "host": socket.gethostname(),
                   "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "pid_started": _start_time(os.getpid())}, f)
        f.flush()
        os.fsync(f.fileno())
    return True


def _take_over(path: Path) -> bool:
    """Replace a stale lock, one taker at a time."""
    breaker = path.with_name(path.name + ".break")
    if breaker.exists() and _age(breaker) > 60:
        breaker.unlink(missing_ok=True)  # a taker that died mid-takeover
    if not _create(breaker):
        return False
    try:
        info = _read(path)
        if info is not None and not stale(path, info):
            return False
        path.unlink(missing_ok=True)
        return _create(path)
    finally:
        breaker.unlink(missing_ok=True)


def acquire(directory: Path) -> Path:
    """Take ``directory/.lock`` or raise Locked naming its holder."""
    path = Path(directory) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    key = str(path.resolve())
    with _guard:
        if key in _held:
            _held[key] += 1
            return path
        for _ in range(3):
            if _create(path):
                break
            info = _read(path)
            if info is None:
                continue  # released in between: try again
            if not _readable(info) and _age(path) < 1.0:
                time.sleep(0.2)  # created an instant ago and being written: read it again
                continue
            if not stale(path, info):
                raise Locked(_describe(info, path))
            if _take_over(path):
                break
        else:
            raise Locked(_describe(_read(path) or {}, path))
        _held[key] = 1
        _mine[key] = _read(path) or {}
    _start_heartbeat()
    return path


def _same(a: dict | None, b: dict) -> bool:
    return a is not None and all(a.get(k) == b.get(k) for k in ("pid", "host", "started"))


def check(path: Path) -> None:
    """LockLost (one line) when ``path``, a lock this process took, is now another's record or
    gone; a lock this process does not hold is not judged."""
    key = str(Path(path).resolve())
    with _guard:
        mine = _mine.get(key) if key in _held else None
    if mine is None:
        return
    now = _read(Path(path))
    if _same(now, mine):
        return
    who = (f"pid {now.get('pid')} on {now.get('host')} since {now.get('started')}" if now and _readable(now)
           else "nobody (the lock file was removed)" if now is None else "an unreadable lock file")
    raise LockLost(f"{Path(path).parent}: this process (pid {os.getpid()} on {socket.gethostname()}) lost its lock "
                   f"{path} to {who}: its heartbeat stopped for over {STALE_S:.0f} s (suspended, or cut off from "
                   "the disk); stopping without writing there again (run the command again once that process is done)")


def release(path: Path) -> None:
    key = str(Path(path).resolve())
    with _guard:
        n = _held.get(key, 0)
        if n > 1:
            _held[key] = n - 1
            return
        _held.pop(key, None)
        mine = _mine.pop(key, None)
    info = _read(path)
    if info is not None and (_same(info, mine) if mine else
                             info.get("pid") == os.getpid() and info.get("host") == socket.gethostname()):
        try:
            Path(path).unlink(missing_ok=True)
        except OSError:
            pass  # a read-only or vanished disk: the lock is stale once this process is gone


def clear_stale(directory: Path) -> bool:
    """Remove ``directory/.lock`` when its holder is gone (a parent whose run died natively
    releases the lock the run could not); True when one was removed."""
    path = Path(directory) / LOCK_NAME
    info = _read(path)
    if info is None or not _readable(info) or not stale(path, info):
        return False
    breaker = path.with_name(path.name + ".break")
    if not _create(breaker):
        return False
    try:
        path.unlink(missing_ok=True)
    finally:
        breaker.unlink(missing_ok=True)
    return True


@contextmanager
def held(directory: Path):
    path = acquire(directory)
    try:
        yield path
    finally:
        release(path)


_beat: threading.Thread | None = None


def _start_heartbeat() -> None:
    global _beat
    if _beat is not None and _beat.is_alive():
        return
    _beat = threading.Thread(target=_heartbeat, name="replicate-lock-heartbeat", daemon=True)
    _beat.start()


def _heartbeat() -> None:
    while True:
        time.sleep(HEARTBEAT_S)
        with _guard:
            keys = [(k, _mine.get(k)) for k in _held]
        for k, mine in keys:
            if mine is not None and not _same(_read(Path(k)), mine):
                continue  # taken over: never keep another's lock fresh (check() says so to the holder)
            try:
                os.utime(k)
            except OSError:
                pass
