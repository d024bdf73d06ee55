"""The one train/eval loop. It owns budgets, the evaluation schedule, the run directory
(manifest, CSVs, checkpoint, done.json), progress, divergence and interruption; the paper's
trainer owns what a step is.

Run directory (DESIGN.md): manifest.json, eval.csv, train.csv, checkpoint.pt, done.json.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from harness import checkpoint as ckpt
from harness import provenance
from harness.live import LiveRecorder
from harness.malloc import keep_freed_memory
from harness.progress import RunProgress as Progress
from harness.trainer import Diverged
from protocols.settings import RunSettings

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
        self.w.writerow({k: _fmt(v) for k, v in row.items()})
        self.f.flush()

    def _widen(self, new: list[str]) -> None:
        old_rows = []
        if self.f is not None:
            self.f.close()
            with self.path.open() as f:
                old_rows = list(csv.DictReader(f))
        self.columns += sorted(new)
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns)
            w.writeheader()
            w.writerows(old_rows)
        os.replace(tmp, self.path)
        self._open()

    def close(self) -> None:
        if self.f is not None:
            self.f.close()


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else str(v)
    return v


def truncate_csv(path: Path, max_env_steps: int) -> None:
    """Drop rows written after the checkpoint being resumed from (they will be redone)."""
    if not path.exists():
        return
    with path.open() as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    keep = [rows[0]] + [r for r in rows[1:] if r and int(float(r[0])) <= max_env_steps]
    buf = io.StringIO()
    csv.writer(buf).writerows(keep)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)


def write_json_atomic(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
    os.replace(tmp, path)


def read_done(run_dir: Path) -> dict | None:
    try:
        return json.loads((run_dir / "done.json").read_text())
    except (OSError, ValueError):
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


class StopFlag:
    """First SIGINT/SIGTERM asks the loop to checkpoint and stop; a second one aborts at once."""

    def __init__(self) -> None:
        self.raised = False
        self._old = {}

    def __enter__(self):
        if hasattr(signal, "SIGTERM") and _main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.raised:
            raise KeyboardInterrupt
        self.raised = True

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
    acc: dict = field(default_factory=dict)


def prepare(spec: RunSpec) -> tuple[Path, str]:
    """Check the run directory; returns (run_dir, state) with state 'done', 'resume' or 'fresh'.
    Raises RunError for a protocol mismatch or an unwritable directory."""
    run_dir = Path(spec.run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise RunError(f"output directory {run_dir} is not writable ({e.strerror})") from None
    manifest = run_dir / "manifest.json"
    if manifest.exists():
        try:
            old = json.loads(manifest.read_text())
        except ValueError:
            old = None
        if old is not None and (old.get("settings_hash") != spec.settings_hash or old.get("budget") != spec.budget):
            fields = diff_settings({"settings": old.get("settings", {}), "budget": old.get("budget")},
                                   {"settings": spec.settings, "budget": spec.budget})
            raise RunError(f"{spec.key}: the existing run's resolved protocol differs ({'; '.join(fields)}); "
                           "use another --out or remove the run directory")
    done = read_done(run_dir)
    if done is not None and done.get("status") in ("ok", "diverged"):
        return run_dir, "done"
    return run_dir, "resume" if (run_dir / "checkpoint.pt").exists() else "fresh"


def execute(spec: RunSpec, build_trainer, quiet: bool = False) -> str:
    """Run (or resume, or skip) one run; returns its status: ok | diverged | failed | skipped.
    Raises Interrupted after checkpointing when asked to stop."""
    run_dir, state = prepare(spec)
    if state == "done":
        return "skipped"
    keep_freed_memory()  # also in sweep workers that never pass through the CLI
    (run_dir / "done.json").unlink(missing_ok=True)
    loop = _RunLoop(spec, run_dir, build_trainer, quiet)
    loop.start(state)
    status, reason = loop.train()
    return loop.finish(status, reason)


class _RunLoop:
    """One run's loop, in named steps: start (fresh or from its checkpoint), train (evaluate,
    step, log, checkpoint until the budget), finish (final checkpoint and done.json)."""

    def __init__(self, spec: RunSpec, run_dir: Path, build_trainer, quiet: bool) -> None:
        self.spec, self.run_dir, self.build_trainer, self.quiet = spec, run_dir, build_trainer, quiet
        self.settings = RunSettings.of(spec.settings)
        self.ckpt_path = run_dir / "checkpoint.pt"
        self.trainer = build_trainer(spec)
        self.ls = self.fresh_state()
        self.last_eval: dict | None = None

    def fresh_state(self) -> _LoopState:
        return _LoopState(next_eval=0, next_ckpt=self.settings.checkpoint_every_frames,
                          next_log=self.settings.train_log_every_frames)

    # ------------------------------------------------------------------------- start
    def start(self, state: str) -> None:
        """Restore the checkpoint of a run being resumed (a corrupt one is moved aside and the run
        starts over); clear a fresh run's CSVs; write the manifest and open the logs."""
        if state == "resume":
            self.resume()
        else:
            for p in ("eval.csv", "train.csv"):
                (self.run_dir / p).unlink(missing_ok=True)
        write_manifest(self.spec, self.run_dir, self.trainer.action_repeat)
        self.eval_log = CsvLog(self.run_dir / "eval.csv", EVAL_COLUMNS)
        self.train_log = CsvLog(self.run_dir / "train.csv", TRAIN_COLUMNS)
        self.progress = Progress(self.spec.key, self.spec.budget, self.trainer.env_steps, self.quiet,
                                 self.settings.eval_episodes, self.settings.seed_frames, self.settings.eval_every_frames)
        self.live = LiveRecorder.for_run(self.spec, self.run_dir, self.trainer.env_steps)  # --live: None unless asked
        self.t_start = time.time() - self.ls.wall_s
        self.last_t, self.last_steps, self.last_updates = time.time(), self.trainer.env_steps, self.trainer.updates

    def resume(self) -> None:
        spec, trainer = self.spec, self.trainer
        try:
            saved = ckpt.load(self.ckpt_path)
            trainer.load_state_dict(saved["trainer"])
            self.ls = _LoopState(**{**saved["runner"], "acc": {}})
            truncate_csv(self.run_dir / "eval.csv",
                         trainer.env_steps - 1 if self.ls.next_eval <= trainer.env_steps else trainer.env_steps)
            truncate_csv(self.run_dir / "train.csv", trainer.env_steps)
            if not self.quiet:
                print(f"{spec.key}: resuming from {trainer.env_steps} frames", file=sys.stderr)
        except ckpt.CorruptCheckpoint as e:
            aside = ckpt.move_aside(self.run_dir, ("checkpoint.pt", "eval.csv", "train.csv"))
            print(f"{spec.key}: {e}; moved it and the run's CSVs to {aside.name}/ and starting over",
                  file=sys.stderr)
            trainer.close()
            self.trainer = self.build_trainer(spec)
            self.ls = self.fresh_state()

    # ------------------------------------------------------------------------- train
    def train(self) -> tuple[str, str]:
        """Step to the budget; (status, reason) of a run that ended by itself. Ctrl-C, SIGTERM
        and submitit's preemption exit checkpoint (where the state is whole) and re-raise."""
        trainer = self.trainer
        try:
            with StopFlag() as stop:
                while trainer.env_steps < self.spec.budget:
                    self.step_once()
                    if stop.raised:
                        self.save()
                        raise Interrupted(f"{self.spec.key}: interrupted at {trainer.env_steps} frames; "
                                          "checkpoint written")
                if self.last_eval is None or self.last_eval["env_steps"] < trainer.env_steps:
                    self.evaluate()
        except Diverged as e:
            return "diverged", str(e)
        except Interrupted:
            self.close_all()
            raise
        except SystemExit:
            # submitit's preemption handler exits from inside the run: keep the work done so far.
            self.save()
            self.close_all()
            raise
        except KeyboardInterrupt:
            self.close_all()
            raise Interrupted(f"{self.spec.key}: aborted; the last periodic checkpoint is kept") from None
        except Exception as e:  # a crash inside a run must not lose the others' results
            return "failed", f"{type(e).__name__}: {e}"
        return "ok", ""

    def step_once(self) -> None:
        """Evaluate when due, take one trainer step, then log and checkpoint when due."""
        trainer, ls = self.trainer, self.ls
        if trainer.env_steps >= ls.next_eval:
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
        if trainer.env_steps >= ls.next_ckpt and trainer.at_episode_boundary:
            self.save()
            ls.next_ckpt += self.settings.checkpoint_every_frames

    def evaluate(self) -> None:
        trainer = self.trainer
        self.progress.begin_eval(trainer.env_steps)
        row = trainer.evaluate()
        self.last_eval = {"env_steps": trainer.env_steps, "agent_steps": trainer.agent_steps,
                          "updates": trainer.updates, **row, "wall_s": time.time() - self.t_start}
        self.progress.end_eval(self.last_eval)
        self.eval_log.write(self.last_eval)
        if self.live:
            self.live.on_eval(self.last_eval)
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
        self.train_log.write(row)
        if self.live:
            self.live.on_train_row(row)
        ls.acc.clear()
        self.last_t, self.last_steps, self.last_updates = now, trainer.env_steps, trainer.updates
        ls.next_log += self.settings.train_log_every_frames
        self.progress.update(trainer.env_steps)

    def save(self) -> None:
        self.ls.wall_s = time.time() - self.t_start
        runner_state = {k: v for k, v in asdict(self.ls).items() if k != "acc"}
        ckpt.save_atomic(self.ckpt_path, {"trainer": self.trainer.state_dict(), "runner": runner_state,
                                          "spec_key": self.spec.key, "settings_hash": self.spec.settings_hash})

    def close_all(self) -> None:
        if self.live:
            self.live.close()
            self.live = None
        self.progress.close()
        self.eval_log.close()
        self.train_log.close()
        self.trainer.close()

    # ------------------------------------------------------------------------ finish
    def finish(self, status: str, reason: str) -> str:
        """Close the logs, checkpoint a finished run (a longer budget continues from it) and
        write done.json; returns the status."""
        trainer = self.trainer
        if self.live:
            self.live.close()
            self.live = None
        self.progress.close()
        self.eval_log.close()
        self.train_log.close()
        if status == "ok":
            self.save()
        done = {"status": status, "reason": reason, "wall_s": time.time() - self.t_start,
                "env_steps": trainer.env_steps, "agent_steps": trainer.agent_steps, "updates": trainer.updates,
                "action_repeat": trainer.action_repeat, "final_eval": self.last_eval, "cost": dict(trainer.cost)}
        done.update(trainer.final_figures())
        trainer.close()
        write_json_atomic(self.run_dir / "done.json", done)
        if not self.quiet and status != "ok":
            print(f"{self.spec.key}: {status}: {reason}", file=sys.stderr)
        return status


def write_manifest(spec: RunSpec, run_dir: Path, action_repeat: int) -> None:
    from envs.gl import select_backend

    try:
        gl = select_backend()
    except Exception as e:  # a state-based run needs no GL
        gl = f"none ({e})"
    write_json_atomic(run_dir / "manifest.json", {
        "key": spec.key, "paper": spec.paper, "tier": spec.tier, "arm": spec.arm, "task": spec.task,
        "seed": spec.seed, "budget": spec.budget, "env_steps": spec.budget,
        "agent_steps": agent_steps_for(spec.budget, action_repeat), "action_repeat": action_repeat,
        "settings": spec.settings, "settings_hash": spec.settings_hash, "protocol_sha256": spec.protocol_sha,
        "learner": spec.learner, "derived": spec.derived, "git_commit": provenance.git_commit(), "versions": provenance.versions(),
        "device": spec.device, "device_name": provenance.device_name(spec.device), "gl_backend": gl,
        "machine": provenance.machine(), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    })
