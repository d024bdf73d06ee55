"""``replicate PAPER --tensorboard``: every eval.csv and train.csv row also as TensorBoard scalars.

For users whose dashboards read TensorBoard: each run writes ``RUN_DIR/tb/events.out.tfevents.*``
(``tensorboard --logdir runs`` shows every run of a sweep, one per directory), each numeric
column of an eval.csv row as ``eval/<column>`` and of a train.csv row as ``train/<column>``, at
step = env steps (frames), flushed after every row. The CSVs stay the record; this is a sink built
from the same rows (house habit 7), like ``--live``. A resumed run starts a new events file at its
checkpoint's frames: TensorBoard reads a directory's files in order and drops the earlier file's
points past that step (its out-of-order purge), so the resumed run replaces them.

The file format is written here, without TensorFlow or the ``tensorboard`` package (neither is a
dependency): TFRecord framing (length, masked CRC-32C of the length, the record, its masked
CRC-32C) around ``Event`` protocol buffers holding a ``Summary`` of ``simple_value`` scalars, the
format every TensorBoard reads (``tensorboard/compat/proto/event.proto``, ``summary.proto``).

The switch is the environment variable ``REPLICATE_TENSORBOARD`` (set by ``--tensorboard``), so it
reaches the sweep's worker processes unchanged; the runner calls the methods marked "--tensorboard".
"""

from __future__ import annotations

import math
import os
import socket
import struct
import time
from pathlib import Path

ENV = "REPLICATE_TENSORBOARD"
SKIP = {"env_steps", "agent_steps", "episodes"}
"""Row keys that are the step or counters of it, not series (``updates`` is kept: a rate of it matters)."""


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), as TFRecord frames its records."""
    c = 0xFFFFFFFF
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def masked_crc(data: bytes) -> int:
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(n: int) -> bytes:
    out = bytearray()
    n &= (1 << 64) - 1
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _field_bytes(number: int, payload: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def event(wall_time: float, step: int | None = None, scalars: dict[str, float] | None = None,
          file_version: str | None = None) -> bytes:
    """One serialized ``Event``: wall_time (1, double), step (2, int64), file_version (3) or
    summary (5: repeated Value (1) of tag (1) and simple_value (2, float))."""
    out = b"\x09" + struct.pack("<d", wall_time)
    if step is not None:
        out += b"\x10" + _varint(int(step))
    if file_version is not None:
        out += _field_bytes(3, file_version.encode())
    if scalars:
        summary = b"".join(_field_bytes(1, _field_bytes(1, tag.encode()) + b"\x15" + struct.pack("<f", value))
                           for tag, value in scalars.items())
        out += _field_bytes(5, summary)
    return out


def record(data: bytes) -> bytes:
    header = struct.pack("<Q", len(data))
    return header + struct.pack("<I", masked_crc(header)) + data + struct.pack("<I", masked_crc(data))


def scalars_of(row: dict, prefix: str) -> dict[str, float]:
    out = {}
    for k, v in row.items():
        if k in SKIP or isinstance(v, bool):
            continue
        try:
            x = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(x):
            out[f"{prefix}/{k}"] = x
    return out


class TensorBoardWriter:
    """One run's events file: :meth:`on_eval` and :meth:`on_train_row` write a row each."""

    def __init__(self, run_dir: Path, start_env_steps: int = 0) -> None:
        d = Path(run_dir) / "tb"
        d.mkdir(parents=True, exist_ok=True)
        now = time.time()
        name = f"events.out.tfevents.{int(now)}.{socket.gethostname()}.{os.getpid()}.{int(start_env_steps)}"
        self.path = d / name
        self.f = open(self.path, "ab")
        self._write(event(now, step=int(start_env_steps), file_version="brain.Event:2"))

    @classmethod
    def for_run(cls, run_dir: Path, start_env_steps: int = 0) -> "TensorBoardWriter | None":
        if os.environ.get(ENV, "") in ("", "0"):
            return None
        return cls(run_dir, start_env_steps)

    def _write(self, data: bytes) -> None:
        self.f.write(record(data))
        self.f.flush()

    def _row(self, row: dict, prefix: str) -> None:
        values = scalars_of(row, prefix)
        if values and "env_steps" in row:
            self._write(event(time.time(), step=int(float(row["env_steps"])), scalars=values))

    def on_eval(self, row: dict) -> None:
        self._row(row, "eval")

    def on_train_row(self, row: dict) -> None:
        self._row(row, "train")

    def close(self) -> None:
        if not self.f.closed:
            self.f.close()


def read_events(path: Path) -> list[dict]:
    """The events of a file written here (for tests and for a look without TensorBoard): each
    ``{"wall_time", "step", "file_version"?, "scalars"?}``; a record whose CRC fails raises."""
    data = Path(path).read_bytes()
    out, i = [], 0
    while i < len(data):
        header = data[i:i + 8]
        (n,) = struct.unpack("<Q", header)
        if struct.unpack("<I", data[i + 8:i + 12])[0] != masked_crc(header):
            raise ValueError(f"{path}: bad length CRC at byte {i}")
        body = data[i + 12:i + 12 + n]
        if struct.unpack("<I", data[i + 12 + n:i + 16 + n])[0] != masked_crc(body):
            raise ValueError(f"{path}: bad record CRC at byte {i}")
        out.append(_parse_event(body))
        i += 16 + n
    return out


def _read_varint(b: bytes, i: int) -> tuple[int, int]:
    shift = n = 0
    while True:
        x = b[i]
        n |= (x & 0x7F) << shift
        i += 1
        if not x & 0x80:
            return n, i
        shift += 7


def _fields(b: bytes):
    i = 0
    while i < len(b):
        key, i = _read_varint(b, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _read_varint(b, i)
        elif wire == 1:
            v, i = b[i:i + 8], i + 8
        elif wire == 5:
            v, i = b[i:i + 4], i + 4
        elif wire == 2:
            n, i = _read_varint(b, i)
            v, i = b[i:i + n], i + n
        else:
            raise ValueError(f"wire type {wire}")
        yield number, v


def _parse_event(b: bytes) -> dict:
    ev: dict = {}
    for number, v in _fields(b):
        if number == 1:
            ev["wall_time"] = struct.unpack("<d", v)[0]
        elif number == 2:
            ev["step"] = v
        elif number == 3:
            ev["file_version"] = v.decode()
        elif number == 5:
            scalars = {}
            for vn, value in _fields(v):
                if vn == 1:
                    parts = dict(_fields(value))
                    scalars[parts[1].decode()] = struct.unpack("<f", parts[2])[0]
            ev["scalars"] = scalars
    return ev
