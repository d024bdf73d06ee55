"""``--video``: one evaluation episode of every evaluation as an MP4, ``RUN_DIR/video/eval_<env steps>.mp4``.

The episode recorded is the evaluation's first (episode 0, seeded as every evaluation episode is),
its frames the ones the env shows (envs/frames.py: a pixel task's own observation, a state task
rendered once a step), one frame for the reset and one per agent step, at real time. Recording
reads frames and never touches a training or evaluation random stream: eval.csv and train.csv are
the same with it as without (tests/harness/test_video.py). ``replicate replay`` records through the
same :func:`recording`, every episode into one file.

Encoding is PyAV (H.264 in MP4, yuv420p, one thread: the run keeps its cores), in process and
streamed frame by frame, so an episode is never held in memory and a Ctrl-C stops it within a frame.
The file is written as ``NAME.<pid>.tmp`` and renamed when whole; an evaluation interrupted or
failed removes it. A resumed evaluation plays its episode 0 again rather than reuse it from
``eval_partial.json`` (the same seed and policy: the same return), so its video is whole too.

The switch is the environment variable ``REPLICATE_VIDEO`` (set by ``--video``), so it reaches the
sweep's worker processes, as ``--live`` and ``--tensorboard`` do.
"""

from __future__ import annotations

import contextlib
import os
import re
from fractions import Fraction
from pathlib import Path

import numpy as np

ENV = "REPLICATE_VIDEO"
DIR = "video"
_NAME = re.compile(r"eval_(\d+)\.mp4")
CRF = 28
"""x264's constant rate factor: small files (state tasks, 256 px, 1000 frames: a few hundred KB)."""
_active: "Recorder | None" = None
"""The recording open around the evaluation in progress (read by harness.evaluation.run_episodes)."""


def enabled() -> bool:
    return os.environ.get(ENV, "") not in ("", "0")


def refusal(spec) -> str | None:
    """Why ``spec``'s run cannot be recorded (one line), or None where it can."""
    if spec.paper == "lidar":
        return ("lidar: its runs map and plan on simulated lidar scans in a 2-D grid world; there is no "
                "camera or scene to render, so --video has nothing to show")
    env = spec.settings.get("env", {})
    if env.get("suite") == "driving":
        return (f"{spec.paper} {spec.task}: driving tasks draw their scene only in highway-env's pygame window "
                "or on the CARLA server, outside the evaluation's env; --video covers the DMC and MuJoCo tasks")
    return None


def missing_encoder() -> str | None:
    """One line when PyAV, the encoder, is not installed."""
    try:
        import av  # noqa: F401
    except ImportError:
        return "--video needs PyAV to encode MP4: pip install 'replicate-rl[video]' (or pip install av)"
    return None


def path_for(run_dir: Path, env_steps: int) -> Path:
    return Path(run_dir) / DIR / f"eval_{int(env_steps)}.mp4"


def videos(run_dir: Path) -> list[tuple[int, Path]]:
    """(env steps, path) of a run's evaluation videos, oldest first."""
    d = Path(run_dir) / DIR
    if not d.is_dir():
        return []
    out = [(int(m.group(1)), p) for p in d.iterdir() if (m := _NAME.fullmatch(p.name))]
    return sorted(out)


class Mp4Writer:
    """Frames in, an MP4 out: written to a ``.tmp`` beside ``path``, renamed by :meth:`close`."""

    def __init__(self, path: Path, fps: float) -> None:
        import av

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        self.fps = Fraction(fps).limit_denominator(1000)
        self.box = av.open(str(self.tmp), mode="w", format="mp4")
        self.stream = None
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        import av

        h, w = frame.shape[:2]
        if self.stream is None:
            self.stream = self.box.add_stream("libx264", rate=self.fps)
            self.stream.width, self.stream.height = w + w % 2, h + h % 2  # yuv420p wants even sides
            self.stream.pix_fmt = "yuv420p"
            self.stream.codec_context.thread_count = 1
            self.stream.options = {"crf": str(CRF), "preset": "veryfast"}
        if (w % 2) or (h % 2):
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        for packet in self.stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
            self.box.mux(packet)
        self.frames += 1

    def close(self) -> Path | None:
        """Flush and rename; the path (None when no frame came: nothing is left)."""
        try:
            if self.stream is not None:
                for packet in self.stream.encode():
                    self.box.mux(packet)
            self.box.close()
        except BaseException:
            self.abort()
            raise
        if not self.frames:
            self.tmp.unlink(missing_ok=True)
            return None
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        try:
            self.box.close()
        except Exception:  # noqa: BLE001 - the file is dropped anyway
            pass
        self.tmp.unlink(missing_ok=True)


class Recorder:
    """The episodes of one evaluation that go into one MP4 (``episodes`` None: all of them)."""

    def __init__(self, path: Path, episodes: frozenset[int] | None) -> None:
        self.path, self.episodes = Path(path), episodes
        self.writer: Mp4Writer | None = None
        self.framer = None
        self.written: Path | None = None

    def wants(self, episode: int) -> bool:
        return self.episodes is None or episode in self.episodes

    def frame(self, env, obs) -> None:
        if self.framer is None:
            from envs.frames import Framer

            self.framer = Framer(env)
        f = self.framer.frame(obs)
        if f is None:
            return
        if self.writer is None:
            from envs.frames import frames_per_second

            self.writer = Mp4Writer(self.path, frames_per_second(env))
        self.writer.add(f)

    def _release(self) -> None:
        if self.framer is not None:
            self.framer.close()
            self.framer = None

    def finish(self) -> None:
        self._release()
        if self.writer is not None:
            self.written = self.writer.close()

    def abort(self) -> None:
        self._release()
        if self.writer is not None:
            self.writer.abort()


def active() -> Recorder | None:
    return _active


@contextlib.contextmanager
def recording(path: Path | None, episodes=(0,)):
    """Record the evaluation run inside into ``path`` (None: nothing is recorded); ``episodes``
    the episode indices to record, None for all. Yields the Recorder (``written``: the file)."""
    global _active
    if path is None:
        yield None
        return
    rec = Recorder(path, None if episodes is None else frozenset(episodes))
    _active = rec
    try:
        yield rec
    except BaseException:
        rec.abort()
        raise
    else:
        rec.finish()
    finally:
        _active = None
