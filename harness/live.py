"""``replicate PAPER --live``: stream each run's evaluations and training rows to a rerun recording
while it trains, so a long run can be watched.

Each run writes ``RUN_DIR/live.rrd`` (a resumed run ``live_from_<env steps>.rrd``: the same
recording id, so ``rerun RUN_DIR/live*.rrd`` shows the whole run as one), flushed after every
row, and also streams to a rerun viewer when one is listening (``rerun`` started on this machine,
default port 9876) or at the URL ``REPLICATE_LIVE`` names, when one listens there. Entities follow report.rrd's layout
(the return at ``/TASK/ARM/seed_S``; training diagnostics under ``/train/TASK/ARM/seed_S/``), so
every run of a sweep lines up in one viewer. Cost: one small message per evaluation and per
training-log row (train_log_every_frames), a flush each; no frames are recorded.

The harness calls three methods (harness/runner.py, marked "--live"); this module is the
only place that knows about rerun there. It is switched on by the environment variable
``REPLICATE_LIVE`` (set by ``--live``), so it reaches the sweep's worker processes unchanged.
"""

from __future__ import annotations

import math
import os
import socket
import uuid
from pathlib import Path

ENV = "REPLICATE_LIVE"
"""Unset or "0": off. "1": to RUN_DIR/live.rrd, and to a local viewer if one listens. A URL
(``rerun+http://host:9876/proxy``): to that viewer as well."""
DEFAULT_VIEWER = ("127.0.0.1", 9876)
SKIP = {"env_steps", "agent_steps", "updates", "episodes"}
"""Row keys that are counters (the timelines), not series."""


def _viewer_listening(addr: tuple[str, int] = DEFAULT_VIEWER, timeout: float = 0.2) -> bool:
    try:
        with socket.create_connection(addr, timeout=timeout):
            return True
    except OSError:
        return False


def _host_port(url: str) -> tuple[str, int]:
    """(host, port) of a rerun gRPC URL such as ``rerun+http://127.0.0.1:9876/proxy``."""
    rest = url.split("://", 1)[-1].split("/", 1)[0]
    host, _, port = rest.rpartition(":")
    return (host or rest or DEFAULT_VIEWER[0], int(port) if port.isdigit() else DEFAULT_VIEWER[1])


class LiveRecorder:
    """One run's live recording: :meth:`on_eval` and :meth:`on_train_row` log a row each,
    :meth:`close` ends the stream (the file stays readable at every flush)."""

    def __init__(self, run_dir: Path, task: str, arm: str, seed: int, start_env_steps: int = 0,
                 viewer_url: str | None = None, app_id: str = "replicate-rl") -> None:
        import rerun as rr

        self.rr = rr
        self.task, self.arm, self.seed = task, arm, seed
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        name = "live.rrd" if start_env_steps == 0 else f"live_from_{int(start_env_steps)}.rrd"
        self.path = run_dir / name
        rid = uuid.uuid5(uuid.NAMESPACE_URL, str(run_dir.resolve()))
        # Two streams of one recording: the file, flushed after every row, and the viewer, never
        # waited on (a viewer that goes away must not stall training; gRPC only ever blocks on flush).
        self.streams = [rr.RecordingStream(app_id, recording_id=rid, send_properties=False)]
        self.streams[0].save(self.path, default_blueprint=self._blueprint())
        self.viewer = viewer_url
        if viewer_url:
            view = rr.RecordingStream(app_id, recording_id=rid, send_properties=False)
            view.connect_grpc(viewer_url, default_blueprint=self._blueprint())
            self.streams.append(view)
        p = rr.escape_entity_path_part
        self.ret = f"/{p(task)}/{p(arm)}/seed_{p(str(seed))}"
        self.train = f"/train/{p(task)}/{p(arm)}/seed_{p(str(seed))}"
        self._log(self.ret, rr.SeriesLines(widths=[1.5], names=[f"{arm} seed {seed}"]), static=True)
        self._named: set[str] = set()

    def _log(self, entity: str, archetype, static: bool = False) -> None:
        for rec in self.streams:
            rec.log(entity, archetype, static=static)

    def _blueprint(self):
        import rerun.blueprint as rrb

        p = self.rr.escape_entity_path_part
        base = f"{p(self.task)}/{p(self.arm)}/seed_{p(str(self.seed))}"
        return rrb.Blueprint(rrb.Vertical(
            rrb.TimeSeriesView(origin=f"/{p(self.task)}", name=f"{self.task}: evaluation return",
                               plot_legend=rrb.PlotLegend(visible=True)),
            rrb.TimeSeriesView(origin=f"/train/{base}", name=f"{self.arm} seed {self.seed}: training",
                               plot_legend=rrb.PlotLegend(visible=True)),
        ), collapse_panels=True)

    @classmethod
    def for_run(cls, spec, run_dir: Path, start_env_steps: int = 0) -> "LiveRecorder | None":
        """The recorder ``REPLICATE_LIVE`` asks for (None when it is off); never fails a run:
        a recorder that cannot start says why on stderr and the run goes on without it."""
        mode = os.environ.get(ENV, "").strip()
        if mode in ("", "0"):
            return None
        url = mode if "://" in mode else "rerun+http://{}:{}/proxy".format(*DEFAULT_VIEWER)
        if not _viewer_listening(_host_port(url)):  # connecting to no viewer blocks for seconds
            url = None
        try:
            return cls(run_dir, spec.task, spec.arm, spec.seed, start_env_steps, url)
        except Exception as e:  # noqa: BLE001 - a live view is a convenience, never a reason to stop training
            import sys

            print(f"{spec.key}: --live off for this run: {type(e).__name__}: {e}", file=sys.stderr)
            return None

    def _set_time(self, row: dict) -> None:
        for rec in self.streams:
            rec.set_time("env_steps", sequence=int(float(row["env_steps"])))
            if row.get("agent_steps") is not None:
                rec.set_time("agent_steps", sequence=int(float(row["agent_steps"])))

    def _log_numbers(self, base: str, row: dict, skip: set[str]) -> None:
        for key, value in row.items():
            if key in skip or isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                continue
            entity = f"{base}/{self.rr.escape_entity_path_part(key)}"
            if entity not in self._named:
                self._log(entity, self.rr.SeriesLines(names=[key]), static=True)
                self._named.add(entity)
            self._log(entity, self.rr.Scalars(float(value)))

    def on_eval(self, row: dict) -> None:
        """An eval.csv row: the return at /TASK/ARM/seed_S, the other columns under eval/."""
        self._set_time(row)
        value = row.get("return_mean")
        if isinstance(value, (int, float)) and math.isfinite(value):
            self._log(self.ret, self.rr.Scalars(float(value)))
        self._log_numbers(f"{self.train}/eval", row, SKIP | {"return_mean"})
        self.streams[0].flush()

    def on_train_row(self, row: dict) -> None:
        """A train.csv row: losses, Q, entropy, fps, updates/s under /train/TASK/ARM/seed_S/."""
        self._set_time(row)
        self._log_numbers(self.train, row, SKIP)
        self.streams[0].flush()

    def close(self) -> None:
        """Flush the file; give a viewer a second, then let it go."""
        self.streams[0].flush()
        self.streams[0].disconnect()
        for rec in self.streams[1:]:
            try:
                rec.flush(timeout_sec=1.0)
            except Exception:  # noqa: BLE001 - the viewer went away: the file has everything
                pass
            rec.disconnect()
