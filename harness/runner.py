"""The one train/eval loop. It owns budgets, the evaluation schedule, the run directory
(manifest, CSVs, checkpoint, done.json), progress, divergence and interruption; the paper's
trainer owns what a step is.

Run directory (DESIGN.md): manifest.json, eval.csv, train.csv, checkpoint.pt, done.json.
"""

from __future__ import annotations

import csv
import json
import io
import math
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from harness import checkpoint as ckpt
from harness import evaluation, locks, provenance, records, video
from harness.live import LiveRecorder
from harness.tensorboard import TensorBoardWriter
from harness.malloc import keep_freed_memory
from harness.progress import RunProgress as Progress
from harness.trainer import Diverged
from protocols.settings import RunSettings

EVAL_EPISODE_FRAMES = 1000
"""Frames an evaluation episode lasts at most (the DMC and MuJoCo limit): the first episode's ETA."""
EVAL_COLUMNS = ["env_steps", "agent_steps", "updates", "return_mean", "return_std", "episodes", "wall_s"]
TRAIN_COLUMNS = ["env_steps", "agent_steps", "updates", "episodes", "episode_return", "fps",
                 "updates_per_s", "collect_s", "update_s", "eval_s"]


class RunError(Exception):
    """Bad input found while preparing a run (exit 2): the message is one line."""


class Interrupted(KeyboardInterrupt):
    """The run was asked to stop (SIGINT/SIGTERM) and has written its checkpoint. A
    KeyboardInterrupt, so that no "a run raised" handler mistakes it for a failed run and the
    sweep stops instead of going on to the next run."""


@dataclass(frozen=True)
class RunSpec:
    paper: str
    tier: str
    arm: str
    task: str
    seed: int
    budget: int
    """Env steps (frames) to train for."""
    settings: dict
    """Resolved env/agent/run sections (protocols.Protocol.resolve)."""
    settings_hash: str
    protocol_sha: str
    run_dir: str
    device: str = "cpu"
    learner: str | None = None
    derived: dict | None = None
    """A derived arm's base arm, delta and delta hash (``protocols.variants``); None for the paper's arms."""

    @property
    def key(self) -> str:
        return f"{self.paper}/{self.tier}/{self.arm}/{self.task}/seed_{self.seed}"


def agent_steps_for(budget: int, action_repeat: int) -> int:
    return math.ceil(budget / action_repeat)


# ----------------------------------------------------------------------- small pieces
class CsvLog:
    """Append rows, flushed as written. The header starts with the contract's columns; a key
    first seen later (losses appear once updates start, a paper's extra metrics) widens the
    header by rewriting the file once, so no diagnostic is silently dropped."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        self.path = path
        self.columns = list(columns)
        self.f = None
        if path.exists() and path.stat().st_size > 0:
            with path.open() as f:
                self.columns = next(csv.reader(f))
            self._open()

    def _open(self) -> None:
        self.f = self.path.open("a", newline="")
        self.w = csv.DictWriter(self.f, fieldnames=self.columns, extrasaction="ignore")

    def write(self, row: dict) -> None:
        new = [k for k in row if k not in self.columns]
        if new or self.f is None:
            self._widen(new)
        try:
            self.w.writerow({k: _fmt(v) for k, v in row.items()})
            self.f.flush()
        except OSError as e:
            if e.filename is None:
                e.filename = str(self.path)
            raise

    def _widen(self, new: list[str]) -> None:
        old_rows = []
        if self.f is not None:
            self.f.close()
            with self.path.open() as f:
                old_rows = list(csv.DictReader(f))
        self.columns += sorted(new)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns)
        w.writeheader()
        w.writerows(old_rows)
        records.write_text_atomic(self.path, buf.getvalue())
        self._open()

    def sync(self) -> None:
        if self.f is not None:
            self.f.flush()
            os.fsync(self.f.fileno())

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return v


def truncate_csv(path: Path, max_env_steps: float) -> None:
    """Drop rows written after the checkpoint being resumed from (they will be redone)."""
    if not path.exists():
        return
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    keep = [rows[0]] + [r for r in rows[1:] if r and float(r[0]) <= max_env_steps]
    if len(keep) == len(rows):
        return
    buf = io.StringIO()
    csv.writer(buf).writerows(keep)
    records.write_text_atomic(path, buf.getvalue())


def write_json_atomic(path: Path, obj: dict) -> None:
    records.write_json_atomic(path, obj)


def read_done(run_dir: Path) -> dict | None:
    """done.json when it is whole (None when absent or damaged: prepare moves a damaged one aside)."""
    try:
        return records.read_done(run_dir)
    except records.Damaged:
        return None


def diff_settings(old: dict, new: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<absent>"), new.get(k, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += diff_settings(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k} ({a!r} -> {b!r})")
    return out


STOP_GRACE_S = 1.5
"""After SIGINT/SIGTERM, how long training goes on looking for an episode boundary (where a
checkpoint resumes exactly) before it stops and leaves the previous checkpoint as the resume point."""


class StopFlag:
    """SIGINT/SIGTERM during one run, acted on by phase:

    - training (the default phase): the flag is set; the loop stops at the next episode boundary
      within ``STOP_GRACE_S`` and checkpoints there, else stops keeping the last checkpoint (which
      was taken at a boundary: a resume never cuts an episode). A second signal aborts at once;
    - ``abortable()`` (start-up, evaluation: nothing there is worth keeping): raises at once;
    - ``deferred()`` (a checkpoint or done.json being written): the write finishes first, whatever
      the number of signals; the loop stops right after.
    """

    def __init__(self) -> None:
        self.raised = False
        self.at: float | None = None
        self.phase = "train"
        self._old = {}

    def __enter__(self):
        if hasattr(signal, "SIGTERM") and _main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        second = self.raised
        self.raised = True
        if self.at is None:
            self.at = time.monotonic()
        if self.phase == "deferred":
            return
        if self.phase == "abortable" or second:
            raise KeyboardInterrupt

    def _in(self, phase: str):
        outer = self

        class _Phase:
            def __enter__(self_):
                self_.prev = outer.phase
                if outer.phase != "deferred":
                    outer.phase = phase
                if phase == "abortable" and outer.raised and self_.prev != "deferred":
                    raise KeyboardInterrupt

            def __exit__(self_, *exc):
                outer.phase = self_.prev

        return _Phase()

    def abortable(self):
        return self._in("abortable")

    def deferred(self):
        return self._in("deferred")

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


# ------------------------------------------------------------------------- the loop
@dataclass
class _LoopState:
    next_eval: int = 0
    next_ckpt: int = 0
    next_log: int = 0
    wall_s: float = 0.0
    last_eval: dict | None = None
    """The newest eval.csv row when the checkpoint was taken: a resume keeps exactly the rows up
    to it (and restores it if the file lost it), so no evaluation is ever recorded twice."""
    final_extra: bool = False
    """The last evaluation is the final one, off the evaluation schedule (the budget is not a
    multiple of eval_every_frames). Its checkpoint was then taken *before* it, with the row
    before it as last_eval, so a larger budget continues as a straight run would (the extra row
    is dropped; the manifest's ``extended`` keeps it) and the same budget re-evaluates it."""
    mid_episode: bool = False
    """Taken mid-episode: only the final checkpoint of a run that never reached a boundary one.
    A larger budget continues from it, but cuts that episode (not exactly a straight run)."""
    eval_rows: int | None = None
    """eval.csv rows up to and with ``last_eval``: a resume whose eval.csv holds fewer (the file
    lost, or cut short) moves the records aside and starts over rather than go on with rows
    missing. None in checkpoints written before it was recorded."""
    acc: dict = field(default_factory=dict)


def identity(spec: RunSpec) -> dict:
    """What a checkpoint must carry to be this run's (records.IDENTITY_KEYS)."""
    return {"paper": spec.paper, "tier": spec.tier, "arm": spec.arm, "task": spec.task, "seed": spec.seed,
            "settings_hash": spec.settings_hash}


def prepare(spec: RunSpec) -> tuple[Path, str]:
    """Check the run directory; returns (run_dir, state) with state 'done', 'resume' or 'fresh'.
    Raises RunError (exit 2, one line) for a protocol mismatch, a smaller budget than the run's,
    a manifest that cannot be read (the protocol cannot be verified: it is moved aside), a run
    directory another live process holds, or an unwritable directory. A larger budget than a
    finished run's continues it (execute records the extension in the manifest)."""
    run_dir = Path(spec.run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise RunError(f"output directory {run_dir} is not writable ({e.strerror})") from None
    _check_unlocked(run_dir)
    try:
        old = records.read_manifest(run_dir)
    except records.Damaged as e:
        aside = records.move_aside(run_dir, ("manifest.json",))
        raise RunError(f"{spec.key}: {e}: cannot verify the protocol, so the run is not resumed; the manifest "
                       f"is kept in {aside}/ (the next run checks the checkpoint's own identity instead)") from None
    if old is not None:
        if old.get("settings_hash") != spec.settings_hash or old.get("budget") > spec.budget:
            fields = diff_settings({"settings": old.get("settings", {}), "budget": old.get("budget")},
                                   {"settings": spec.settings, "budget": spec.budget})
            raise RunError(f"{spec.key}: the existing run's resolved protocol differs ({'; '.join(fields)}); "
                           "use another --out or remove the run directory (a larger budget continues a run)")
    try:
        done = records.read_done(run_dir)
    except records.Damaged as e:
        aside = records.move_aside(run_dir, ("done.json",))
        print(f"{spec.key}: {e}; moved it to {aside.name}/ and resuming the run", file=sys.stderr)
        done = None
    if done is not None and done["status"] == "diverged":
        return run_dir, "done"
    if done is not None and done["status"] == "ok" and int(done.get("env_steps", 0)) >= spec.budget:
        return run_dir, "done"
    return run_dir, "resume" if (run_dir / "checkpoint.pt").exists() else "fresh"


def _check_unlocked(run_dir: Path) -> None:
    path = run_dir / locks.LOCK_NAME
    info = locks._read(path)
    if info is not None and not locks.stale(path, info) and path.resolve().as_posix() not in locks._held:
        raise RunError(locks._describe(info, path))


def execute(spec: RunSpec, build_trainer, quiet: bool = False) -> str:
    """Run (or resume, continue to a larger budget, or skip) one run; returns its status: ok |
    diverged | failed | skipped. Raises Interrupted when asked to stop (SIGINT/SIGTERM), in any
    phase; a run that started always leaves a manifest and, unless interrupted, a done.json."""
    with StopFlag() as stop:
        with stop.abortable():
            run_dir, state = prepare(spec)
        if state == "done":
            return "skipped"
        try:
            lock = locks.acquire(run_dir)
        except locks.Locked as e:
            raise RunError(str(e)) from None
        try:
            return _execute(spec, build_trainer, quiet, stop, run_dir, state)
        finally:
            locks.release(lock)


def _execute(spec, build_trainer, quiet, stop: StopFlag, run_dir: Path, state: str) -> str:
    keep_freed_memory()  # also in sweep workers that never pass through the CLI
    try:
        with stop.deferred():
            extension = write_manifest(spec, run_dir, int(spec.settings.get("env", {}).get("action_repeat", 1)))
            (run_dir / "done.json").unlink(missing_ok=True)
    except OSError as e:
        return mark_failed(spec, run_dir, records.fault_line(e), quiet)
    _crash_if_asked()
    loop = None
    try:
        with stop.abortable():
            loop = _RunLoop(spec, run_dir, build_trainer, quiet, stop)
            loop.start(state, extension)
    except BaseException as e:
        if loop is not None:
            try:
                loop.close_all()
            except Exception:
                pass
        if isinstance(e, KeyboardInterrupt):
            raise Interrupted(f"{spec.key}: interrupted during start-up; nothing was lost") from None
        if isinstance(e, OSError):
            return mark_failed(spec, run_dir, records.fault_line(e), quiet)
        if isinstance(e, Exception):  # a run that cannot start is a failed run, with its one-line reason
            first = str(e).splitlines()[0] if str(e) else ""
            return mark_failed(spec, run_dir, f"{type(e).__name__}: {first}", quiet)
        raise
    status, reason = loop.train()
    return loop.finish(status, reason)


CRASH_VAR = "REPLICATE_TEST_CRASH"
"""Fault injection (tests): ``abort`` or ``segv`` kills the run's process natively, as a GL stack
or a driver does, once its lock is held and its manifest written; read here and nowhere else."""


def _crash_if_asked() -> None:
    how = os.environ.get(CRASH_VAR)
    if how == "abort":
        os.abort()
    if how == "segv":
        os.kill(os.getpid(), signal.SIGSEGV)


def mark_failed(spec: RunSpec, run_dir: Path, reason: str, quiet: bool = False) -> str:
    """done.json ``failed`` with its reason (the run did not start, or could not write)."""
    try:
        records.write_json_atomic(run_dir / "done.json", {"status": "failed", "reason": reason, "env_steps": 0})
    except OSError as e:
        reason += f" (and done.json could not be written: {e.strerror})"
    if not quiet:
        print(f"{spec.key}: failed: {reason}", file=sys.stderr)
    return "failed"


class _RunLoop:
    """One run's loop, in named steps: start (fresh or from its checkpoint), train (evaluate,
    step, log, checkpoint until the budget), finish (final evaluation, checkpoint, done.json)."""

    def __init__(self, spec: RunSpec, run_dir: Path, build_trainer, quiet: bool, stop: StopFlag) -> None:
        self.spec, self.run_dir, self.build_trainer, self.quiet = spec, run_dir, build_trainer, quiet
        self.stop = stop
        self.settings = RunSettings.of(spec.settings)
        self.ckpt_path = run_dir / "checkpoint.pt"
        self.trainer = build_trainer(spec)
        self.ls = self.fresh_state()
        self.saved_at: int | None = None
        self.last_save_t = time.monotonic()
        self.eval_since_save = False
        self.fault = False

    def fresh_state(self) -> _LoopState:
        return _LoopState(next_eval=0, next_ckpt=self.settings.checkpoint_every_frames,
                          next_log=self.settings.train_log_every_frames)

    @property
    def last_eval(self) -> dict | None:
        return self.ls.last_eval

    # ------------------------------------------------------------------------- start
    def start(self, state: str, extension: dict | None = None) -> None:
        """Restore the checkpoint of a run being resumed (a damaged or foreign one is moved aside
        with the CSVs and the run starts over); move a fresh run's leftover CSVs aside; open the logs."""
        restore = None
        if state == "resume":
            restore = self.resume(extension)
        else:
            self.move_leftovers("no checkpoint to resume from")
        if self.trainer.action_repeat != int(self.spec.settings.get("env", {}).get("action_repeat", 1)):
            write_manifest(self.spec, self.run_dir, self.trainer.action_repeat)
        self.eval_log = CsvLog(self.run_dir / "eval.csv", EVAL_COLUMNS)
        self.train_log = CsvLog(self.run_dir / "train.csv", TRAIN_COLUMNS)
        if restore is not None:
            self.eval_log.write(restore)
        ar = max(1, int(self.spec.settings["env"].get("action_repeat", 1)))
        self.progress = Progress(self.spec.key, self.spec.budget, self.trainer.env_steps, self.quiet,
                                 self.settings.eval_episodes, self.settings.seed_frames, self.settings.eval_every_frames,
                                 eval_episode_steps=-(-EVAL_EPISODE_FRAMES // ar))
        self.live = LiveRecorder.for_run(self.spec, self.run_dir, self.trainer.env_steps)  # --live: None unless asked
        self.tb = TensorBoardWriter.for_run(self.run_dir, self.trainer.env_steps)  # --tensorboard
        self.t_start = time.time() - self.ls.wall_s
        self.last_t, self.last_steps, self.last_updates = time.time(), self.trainer.env_steps, self.trainer.updates

    def move_leftovers(self, why: str) -> None:
        names = tuple(n for n in ("eval.csv", "train.csv") if (self.run_dir / n).exists())
        if names:
            aside = records.move_aside(self.run_dir, names)
            print(f"{self.spec.key}: {why}; moved {' and '.join(names)} to {aside.name}/ and starting over",
                  file=sys.stderr)

    def resume(self, extension: dict | None) -> dict | None:
        """Load the checkpoint; returns the eval row to put back when eval.csv lost it."""
        spec, trainer = self.spec, self.trainer
        try:
            saved = ckpt.load(self.ckpt_path, identity(spec))
            try:
                acc = {k: tuple(v) for k, v in dict(saved["runner"].get("acc") or {}).items()}
                ls = _LoopState(**{**saved["runner"], "acc": acc})
            except TypeError as e:
                raise ckpt.CorruptCheckpoint(f"{self.ckpt_path}: runner state has unknown fields ({e})") from None
            for name in ("eval.csv", "train.csv"):
                try:
                    records.read_rows(self.run_dir / name)
                except records.Damaged as e:
                    raise ckpt.CorruptCheckpoint(f"{self.run_dir / name}: {e}") from None
            self.check_eval_rows(ls)
            try:
                trainer.load_state_dict(saved["trainer"])
            except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, IndexError) as e:
                raise ckpt.CorruptCheckpoint(f"{self.ckpt_path}: trainer state does not fit "
                                             f"({type(e).__name__}: {str(e)[:100]})") from None
        except ckpt.CorruptCheckpoint as e:
            aside = records.move_aside(self.run_dir, ("checkpoint.pt", "eval.csv", "train.csv"))
            print(f"{spec.key}: {e}; moved it and the run's CSVs to {aside.name}/ and starting over",
                  file=sys.stderr)
            trainer.close()
            self.trainer = self.build_trainer(spec)
            self.ls = self.fresh_state()
            return None
        self.ls, self.saved_at = ls, trainer.env_steps
        restore = self.truncate_logs()
        if ls.mid_episode and trainer.env_steps < spec.budget:
            print(f"{spec.key}: continuing from a final state taken mid-episode (the run had no episode-boundary "
                  "checkpoint): that episode restarts, so this is not exactly a straight run", file=sys.stderr)
        if not self.quiet:
            print(f"{spec.key}: resuming from {trainer.env_steps} frames", file=sys.stderr)
        return restore

    def check_eval_rows(self, ls: _LoopState) -> None:
        """CorruptCheckpoint when eval.csv holds fewer rows up to the checkpoint's last evaluation
        than the checkpoint counted (the one row it can put back aside): the records disagree
        with the checkpoint, and going on would end ok with evaluations missing."""
        if ls.eval_rows is None or ls.last_eval is None:
            return
        path = self.run_dir / "eval.csv"
        have = [r for r in records.read_rows(path) if float(r["env_steps"]) <= ls.last_eval["env_steps"]]
        last_kept = bool(have) and float(have[-1]["env_steps"]) == ls.last_eval["env_steps"]
        if len(have) + (0 if last_kept else 1) < ls.eval_rows:
            what = f"has {len(have)}" if path.exists() else "is missing, with"
            raise ckpt.CorruptCheckpoint(f"{path} {what} of the {ls.eval_rows} evaluation rows the checkpoint "
                                         "knew; its records disagree with it")

    def truncate_logs(self) -> dict | None:
        """Keep the rows the checkpoint knew of; the eval row to restore when the file lost it."""
        ls, steps = self.ls, self.trainer.env_steps
        eval_csv = self.run_dir / "eval.csv"
        if ls.last_eval is not None:
            truncate_csv(eval_csv, ls.last_eval["env_steps"])
        else:  # a checkpoint written before last_eval was recorded
            truncate_csv(eval_csv, steps - 1 if ls.next_eval <= steps else steps)
        truncate_csv(self.run_dir / "train.csv", steps)
        rows = records.read_rows(eval_csv)
        if ls.last_eval is not None and (not rows or float(rows[-1]["env_steps"]) != ls.last_eval["env_steps"]):
            return ls.last_eval
        return None

    # ------------------------------------------------------------------------- train
    def train(self) -> tuple[str, str]:
        """Step to the budget; (status, reason) of a run that ended by itself. SIGINT/SIGTERM stop
        it as StopFlag says (raising Interrupted); a failed write stops it as failed, naming the
        path, the last good checkpoint kept."""
        trainer = self.trainer
        try:
            while trainer.env_steps < self.spec.budget:
                self.step_once()
                if self.stop.raised:
                    self.stop_now()
            if self.last_eval is None or self.last_eval["env_steps"] < trainer.env_steps:
                if trainer.env_steps < self.ls.next_eval and trainer.at_episode_boundary \
                        and self.saved_at != trainer.env_steps:
                    self.save()  # what a larger budget continues from: no evaluation a straight run lacks
                self.evaluate(final=True)
        except Diverged as e:
            return "diverged", str(e)
        except Interrupted:
            self.close_all()
            raise
        except SystemExit:
            # submitit's preemption handler exits from inside the run: keep the work done so far
            # where a checkpoint resumes exactly.
            if trainer.at_episode_boundary:
                self.save()
            self.close_all()
            raise
        except KeyboardInterrupt:
            self.close_all()
            raise Interrupted(f"{self.spec.key}: interrupted at {trainer.env_steps} frames; "
                              f"{self.resume_point()}") from None
        except OSError as e:
            self.fault = True
            return "failed", records.fault_line(e)
        except locks.LockLost:  # the directory is another's now: write nothing more, stop the sweep
            self.close_all()
            raise
        except Exception as e:  # a crash inside a run must not lose the others' results
            return "failed", f"{type(e).__name__}: {e}"
        return "ok", ""

    def resume_point(self) -> str:
        kept = self.kept_note()
        if self.saved_at is None:
            return "no checkpoint yet: it starts over" + kept
        return f"it resumes from the checkpoint at {self.saved_at} frames" + kept

    def kept_note(self) -> str:
        """What an interrupted evaluation left for the resumed run."""
        try:
            data = json.loads((self.run_dir / evaluation.PARTIAL).read_text())
            n = len(data.get("done", []))
        except (OSError, ValueError):
            return ""
        return (f"; the evaluation at {data.get('env_steps')} frames keeps its {n} finished episode(s) of "
                f"{data.get('episodes')}") if n else ""

    def stop_now(self, now: bool = False) -> None:
        """Asked to stop: checkpoint at an episode boundary, or give up on one after the grace (or
        at once, ``now``: an evaluation is due, and stepping past it would move it)."""
        trainer = self.trainer
        if trainer.at_episode_boundary:
            if self.saved_at != trainer.env_steps:
                self.save()
            raise Interrupted(f"{self.spec.key}: interrupted at {trainer.env_steps} frames; checkpoint written")
        if now or time.monotonic() - self.stop.at > STOP_GRACE_S:
            raise Interrupted(f"{self.spec.key}: interrupted at {trainer.env_steps} frames, mid-episode; "
                              f"{self.resume_point()}")

    def step_once(self) -> None:
        """Evaluate when due, take one trainer step, then log and checkpoint when due."""
        trainer, ls = self.trainer, self.ls
        if trainer.env_steps >= ls.next_eval:
            if self.stop.raised:
                self.stop_now(now=True)
            self.evaluate()
            self.progress.update(trainer.env_steps, f"return {self.last_eval['return_mean']:.1f}")
        metrics = trainer.step()
        self.progress.update(trainer.env_steps, updates=trainer.updates)
        for k, v in metrics.items():
            if isinstance(v, (int, float)):
                total, n = ls.acc.get(k, (0.0, 0))
                ls.acc[k] = (total + float(v), n + 1)
        if trainer.env_steps >= ls.next_log:
            self.log_train()
        if trainer.at_episode_boundary:
            by_frames = trainer.env_steps >= ls.next_ckpt
            every_s = self.settings.checkpoint_every_s
            if by_frames or (every_s > 0 and time.monotonic() - self.last_save_t >= every_s):
                if by_frames:  # before the save, so that a resume keeps the same schedule
                    ls.next_ckpt += self.settings.checkpoint_every_frames
                self.save()

    def evaluate(self, final: bool = False) -> None:
        """One evaluation row; a signal during it aborts it at once, its finished episodes kept
        (``harness.evaluation.kept_episodes``) for the same evaluation after a resume."""
        trainer = self.trainer
        self.progress.begin_eval(trainer.env_steps)
        partial = self.run_dir / evaluation.PARTIAL
        clip = video.path_for(self.run_dir, trainer.env_steps) if video.enabled() else None  # --video
        with self.stop.abortable(), evaluation.kept_episodes(partial, trainer.env_steps, trainer.updates), \
                video.recording(clip):
            row = trainer.evaluate()
        partial.unlink(missing_ok=True)
        due = trainer.env_steps >= self.ls.next_eval
        self.ls.last_eval = {"env_steps": trainer.env_steps, "agent_steps": trainer.agent_steps,
                             "updates": trainer.updates, **row, "wall_s": time.time() - self.t_start}
        self.ls.eval_rows = (self.ls.eval_rows or 0) + 1
        self.progress.end_eval(self.last_eval)
        self.check_lock()
        self.eval_log.write(self.last_eval)
        if self.live:
            self.live.on_eval(self.last_eval)
        if self.tb:  # --tensorboard
            self.tb.on_eval(self.last_eval)
        self.ls.final_extra = final and not due
        self.eval_since_save = True
        if due:
            self.ls.next_eval += self.settings.eval_every_frames

    def log_train(self) -> None:
        """One train.csv row: the mean of each diagnostic since the last row, rates and costs."""
        trainer, ls = self.trainer, self.ls
        now = time.time()
        dt = max(now - self.last_t, 1e-9)
        row = {k: total / n for k, (total, n) in ls.acc.items()}
        row.update(env_steps=trainer.env_steps, agent_steps=trainer.agent_steps,
                   updates=trainer.updates, episodes=trainer.episodes,
                   fps=(trainer.env_steps - self.last_steps) / dt,
                   updates_per_s=(trainer.updates - self.last_updates) / dt,
                   **trainer.cost)
        self.check_lock()
        self.train_log.write(row)
        if self.live:
            self.live.on_train_row(row)
        if self.tb:  # --tensorboard
            self.tb.on_train_row(row)
        ls.acc.clear()
        self.last_t, self.last_steps, self.last_updates = now, trainer.env_steps, trainer.updates
        ls.next_log += self.settings.train_log_every_frames
        self.progress.update(trainer.env_steps)

    def check_lock(self) -> None:
        """locks.LockLost before a write into a directory another process has taken over."""
        locks.check(self.run_dir / locks.LOCK_NAME)

    def save(self) -> None:
        """Checkpoint (state and the run's identity); signals wait until the write is whole."""
        self.check_lock()
        with self.stop.deferred():
            self.ls.wall_s = time.time() - self.t_start
            self.ls.mid_episode = not self.trainer.at_episode_boundary
            runner_state = {**asdict(self.ls), "acc": {k: list(v) for k, v in self.ls.acc.items()}}
            self.eval_log.sync()
            ckpt.save_atomic(self.ckpt_path, {"trainer": self.trainer.state_dict(), "runner": runner_state,
                                              "identity": identity(self.spec), "spec_key": self.spec.key,
                                              "settings_hash": self.spec.settings_hash})
        self.saved_at = self.trainer.env_steps
        self.last_save_t = time.monotonic()
        self.eval_since_save = False

    def close_live(self) -> None:
        live, self.live = getattr(self, "live", None), None
        if live:
            live.close()
        tb, self.tb = getattr(self, "tb", None), None
        if tb:
            tb.close()

    def close_all(self) -> None:
        self.close_live()
        for part in ("progress", "eval_log", "train_log"):
            if hasattr(self, part):
                getattr(self, part).close()
        self.trainer.close()

    # ------------------------------------------------------------------------ finish
    def finish(self, status: str, reason: str) -> str:
        """The completion commit: the final eval row (already in eval.csv), the final checkpoint
        (at an episode boundary; it records that row, so a kill before done.json resumes to
        done.json without evaluating again) and done.json, written with signals deferred. A signal
        that came during it stops the sweep once the run is recorded."""
        trainer = self.trainer
        try:
            self.check_lock()
        except locks.LockLost:
            self.close_all()
            raise
        with self.stop.deferred():
            fresh = self.saved_at != trainer.env_steps or (self.eval_since_save and not self.ls.final_extra)
            only = self.saved_at is None and not self.ckpt_path.exists()  # a run that never had one
            if status == "ok" and ((trainer.at_episode_boundary and fresh) or only):
                try:
                    self.save()
                except OSError as e:
                    status, reason, self.fault = "failed", records.fault_line(e), True
            self.close_live()
            for part in (self.progress, self.eval_log, self.train_log):
                part.close()
            done = {"status": status, "reason": reason, "wall_s": time.time() - self.t_start,
                    "env_steps": trainer.env_steps, "agent_steps": trainer.agent_steps, "updates": trainer.updates,
                    "action_repeat": trainer.action_repeat, "final_eval": self.last_eval, "cost": dict(trainer.cost)}
            done.update(trainer.final_figures())
            trainer.close()
            try:
                records.write_json_atomic(self.run_dir / "done.json", done)
            except OSError as e:
                status, reason = "failed", f"{reason + '; ' if reason else ''}{records.fault_line(e)} (run not marked)"
        if not self.quiet and status != "ok" or self.fault:
            print(f"{self.spec.key}: {status}: {reason}", file=sys.stderr)
        if self.stop.raised:
            raise Interrupted(f"{self.spec.key}: {status} at {trainer.env_steps} frames (done.json written); "
                              "stopping the sweep")
        return status


def write_manifest(spec: RunSpec, run_dir: Path, action_repeat: int) -> dict | None:
    """The manifest, written first; returns the extension record when a larger budget continues
    a run (the list ``extended`` in the manifest keeps each one, with the old done.json)."""
    from envs.gl import select_backend

    try:
        gl = select_backend()
    except Exception as e:  # a state-based run needs no GL
        gl = f"none ({e})"
    try:
        old = records.read_manifest(run_dir) or {}
    except records.Damaged:
        old = {}
    extended = list(old.get("extended", []))
    extension = None
    if old and int(old.get("budget", spec.budget)) < spec.budget:
        extension = {"from_budget": int(old["budget"]), "to_budget": spec.budget, "done_before": read_done(run_dir),
                     "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        extended.append(extension)
    manifest = {
        "key": spec.key, "paper": spec.paper, "tier": spec.tier, "arm": spec.arm, "task": spec.task,
        "seed": spec.seed, "budget": spec.budget, "env_steps": spec.budget,
        "agent_steps": agent_steps_for(spec.budget, action_repeat), "action_repeat": action_repeat,
        "settings": spec.settings, "settings_hash": spec.settings_hash, "protocol_sha256": spec.protocol_sha,
        "learner": spec.learner, "derived": spec.derived, "git_commit": provenance.git_commit(), "versions": provenance.versions(),
        "device": spec.device, "device_name": provenance.device_name(spec.device), "gl_backend": gl,
        "machine": provenance.machine(), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if extended:
        manifest["extended"] = extended
    records.write_json_atomic(run_dir / "manifest.json", manifest)
    return extension
