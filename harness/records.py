"""The run directory's files, written so that no crash, kill or full disk leaves a half-written one,
and read so that a damaged one is named instead of trusted.

Writes go to ``NAME.tmp`` beside the target, are fsynced and renamed over it; the temporary file
is removed whatever goes wrong (an OSError, a signal), so a failed write leaves the previous file
whole and nothing filling the disk. Reads validate the shape of what they read and raise
:class:`Damaged` with one line naming the file and what is wrong; the caller moves the file aside
(:func:`move_aside`), never deletes or rewrites it.
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

STATUSES = ("ok", "diverged", "failed")
MANIFEST_KEYS = ("paper", "tier", "arm", "task", "seed", "settings", "settings_hash", "budget")
"""What a resume reads from a manifest (the report needs fewer: REPORT_KEYS)."""
REPORT_KEYS = ("paper", "tier", "arm", "task", "seed", "settings")
IDENTITY_KEYS = ("paper", "tier", "arm", "task", "seed", "settings_hash")


class Damaged(ValueError):
    """A record that cannot be trusted; the message is one line naming the file."""


# --------------------------------------------------------------------------- writing
def write_bytes_atomic(path: Path, write, unique: bool = False) -> None:
    """``write(f)`` into ``path.tmp``, fsync, rename over ``path``; the .tmp never outlives a failure.
    ``unique``: ``path.PID.tmp`` instead, for a file several processes may write at once (a cache);
    a run's own files keep one ``.tmp`` name, which the next write replaces after a kill."""
    path = Path(path)
    tmp = path.with_name(path.name + (f".{os.getpid()}.tmp" if unique else ".tmp"))
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            tmp.unlink()
        except OSError:
            pass
        if isinstance(e, OSError) and e.filename is None:
            e.filename = str(path)  # name the file in the one-line message
        raise


def write_text_atomic(path: Path, text: str, unique: bool = False) -> None:
    data = text.encode("utf-8", "surrogateescape")
    write_bytes_atomic(path, lambda f: f.write(data), unique)


def write_json_atomic(path: Path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


def fault_line(e: OSError) -> str:
    """One line for a failed write: the path and the error (ENOSPC, EROFS, EACCES, EFBIG, ...)."""
    where = e.filename if e.filename is not None else "a run file"
    return f"cannot write {where}: {e.strerror or e}"


# --------------------------------------------------------------------------- reading
def read_json(path: Path):
    """The parsed JSON of ``path``; None when it does not exist; Damaged when it cannot be parsed."""
    try:
        text = Path(path).read_bytes()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise Damaged(f"{Path(path).name}: cannot be read ({e.strerror})") from None
    try:
        return json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise Damaged(f"{Path(path).name}: not valid JSON ({str(e).splitlines()[0][:80]})") from None


def read_manifest(run_dir: Path, required: tuple[str, ...] = MANIFEST_KEYS) -> dict | None:
    m = read_json(Path(run_dir) / "manifest.json")
    if m is None:
        return None
    if not isinstance(m, dict):
        raise Damaged(f"manifest.json: expected an object, found {type(m).__name__}")
    missing = [k for k in required if k not in m]
    if missing:
        raise Damaged(f"manifest.json: missing {', '.join(missing)}")
    if not isinstance(m["settings"], dict) or not isinstance(m["settings"].get("run", {}), dict):
        raise Damaged("manifest.json: settings is not a table of env/agent/run")
    if not _is_int(m["seed"]) or not _is_int(m.get("budget", 0)):
        raise Damaged("manifest.json: seed and budget must be whole numbers")
    return m


def read_done(run_dir: Path) -> dict | None:
    d = read_json(Path(run_dir) / "done.json")
    if d is None:
        return None
    if not isinstance(d, dict):
        raise Damaged(f"done.json: expected an object, found {type(d).__name__}")
    if d.get("status") not in STATUSES:
        raise Damaged(f"done.json: status {d.get('status')!r} is not one of {', '.join(STATUSES)}")
    if "env_steps" in d and not _is_number(d["env_steps"]):
        raise Damaged(f"done.json: env_steps {d['env_steps']!r} is not a number")
    return d


def read_rows(path: Path, required: tuple[str, ...] = ("env_steps",)) -> list[dict]:
    """The rows of a run CSV; Damaged names the first line with a missing or non-numeric cell
    (empty cells are allowed outside ``required``: a column that appeared later)."""
    path = Path(path)
    if not path.exists():
        return []
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            if not header:
                return []
            missing = [c for c in required if c not in header]
            if missing:
                raise Damaged(f"{path.name}: header lacks {', '.join(missing)}")
            rows = []
            for line, row in enumerate(reader, start=2):
                if None in row or any(v is None for v in row.values()):
                    raise Damaged(f"{path.name} line {line}: {len(header)} columns expected")
                for k, v in row.items():
                    if (v == "" and k not in required) or _is_number_text(v):
                        continue
                    raise Damaged(f"{path.name} line {line}: {k} = {v[:20]!r} is not a number")
                rows.append(row)
            return rows
    except UnicodeDecodeError:
        raise Damaged(f"{path.name}: not UTF-8 text") from None
    except csv.Error as e:
        raise Damaged(f"{path.name}: {e}") from None


def check_identity(saved: dict, identity: dict) -> None:
    """Refuse a checkpoint that belongs to another run (copied from another seed, arm or protocol)."""
    found = saved.get("identity")
    if not isinstance(found, dict):
        raise Damaged("checkpoint.pt carries no run identity (paper, tier, arm, task, seed, protocol hash)")
    diff = [f"{k} {found.get(k)!r} (this run: {identity[k]!r})" for k in IDENTITY_KEYS if found.get(k) != identity[k]]
    if diff:
        raise Damaged(f"checkpoint.pt belongs to another run: {'; '.join(diff)}")


def move_aside(run_dir: Path, names: tuple[str, ...]) -> Path:
    """Keep damaged files in ``aside-<UTC time>[-n]/`` (a new folder each time), never delete them."""
    run_dir = Path(run_dir)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    dest, n = run_dir / f"aside-{stamp}", 1
    while dest.exists():
        n += 1
        dest = run_dir / f"aside-{stamp}-{n}"
    dest.mkdir()
    for name in names:
        p = run_dir / name
        if p.exists():
            os.replace(p, dest / name)
    return dest


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_number_text(v: str) -> bool:
    try:
        float(v)
    except (TypeError, ValueError):
        return False
    return True

