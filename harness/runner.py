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
from harness.malloc import keep_freed_memory
from harness.trainer import Diverged
from reports.live import LiveRecorder  # issue 17: --live hook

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


class Progress:
    """tqdm with ETA on a terminal; a plain line every 10% (and at the end) otherwise."""

    def __init__(self, label: str, total: int, start: int, quiet: bool) -> None:
        self.label, self.total, self.quiet = label, total, quiet
        self.tty = sys.stderr.isatty() and not quiet
        self.t0, self.start = time.time(), start
        self.next_line = start + total // 10
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=start, unit="frame", unit_scale=True, desc=label,
                            dynamic_ncols=True, leave=True)

    def update(self, env_steps: int, info: str = "") -> None:
        if self.bar is not None:
            self.bar.n = env_steps
            if info:
                self.bar.set_postfix_str(info, refresh=False)
            self.bar.refresh()
        elif not self.quiet and env_steps >= self.next_line:
            self.next_line += max(1, self.total // 10)
            rate = (env_steps - self.start) / max(time.time() - self.t0, 1e-9)
            eta = (self.total - env_steps) / rate if rate > 0 else float("inf")
            print(f"{self.label}: {env_steps}/{self.total} frames, {rate:.0f} frames/s, "
                  f"ETA {_hms(eta)} {info}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(s)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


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
    for p in ("done.json",):
        (run_dir / p).unlink(missing_ok=True)
    trainer = build_trainer(spec)
    run = spec.settings["run"]
    ar = trainer.action_repeat
    eval_every = int(run.get("eval_every_frames", 10_000))
    ckpt_every = int(run.get("checkpoint_every_frames", 100_000))
    log_every = int(run.get("train_log_every_frames", 2_000))
    ls = _LoopState(next_eval=0, next_ckpt=ckpt_every, next_log=log_every)
    ckpt_path = run_dir / "checkpoint.pt"

    if state == "resume":
        try:
            saved = ckpt.load(ckpt_path)
            trainer.load_state_dict(saved["trainer"])
            ls = _LoopState(**{**saved["runner"], "acc": {}})
            truncate_csv(run_dir / "eval.csv", trainer.env_steps - 1 if ls.next_eval <= trainer.env_steps else trainer.env_steps)
            truncate_csv(run_dir / "train.csv", trainer.env_steps)
            if not quiet:
                print(f"{spec.key}: resuming from {trainer.env_steps} frames", file=sys.stderr)
        except ckpt.CorruptCheckpoint as e:
            aside = ckpt.move_aside(run_dir, ("checkpoint.pt", "eval.csv", "train.csv"))
            print(f"{spec.key}: {e}; moved it and the run's CSVs to {aside.name}/ and starting over",
                  file=sys.stderr)
            trainer.close()
            trainer = build_trainer(spec)
            ls = _LoopState(next_eval=0, next_ckpt=ckpt_every, next_log=log_every)
    else:
        for p in ("eval.csv", "train.csv"):
            (run_dir / p).unlink(missing_ok=True)

    write_manifest(spec, run_dir, ar)
    eval_log = CsvLog(run_dir / "eval.csv", EVAL_COLUMNS)
    train_log = CsvLog(run_dir / "train.csv", TRAIN_COLUMNS)
    progress = Progress(spec.key, spec.budget, trainer.env_steps, quiet)
    live = LiveRecorder.for_run(spec, run_dir, trainer.env_steps)  # issue 17: --live hook (None unless REPLICATE_LIVE)
    t_start = time.time() - ls.wall_s
    last_t, last_steps, last_updates = time.time(), trainer.env_steps, trainer.updates
    status, reason, last_eval = "ok", "", None

    def save():
        ls.wall_s = time.time() - t_start
        runner_state = {k: v for k, v in asdict(ls).items() if k != "acc"}
        ckpt.save_atomic(ckpt_path, {"trainer": trainer.state_dict(), "runner": runner_state,
                                     "spec_key": spec.key, "settings_hash": spec.settings_hash})

    def evaluate():
        nonlocal last_eval
        row = trainer.evaluate()
        last_eval = {"env_steps": trainer.env_steps, "agent_steps": trainer.agent_steps,
                     "updates": trainer.updates, **row, "wall_s": time.time() - t_start}
        eval_log.write(last_eval)
        if live:  # issue 17: --live hook
            live.on_eval(last_eval)
        ls.next_eval += eval_every

    def close_all():
        if live:  # issue 17: --live hook
            live.close()
        progress.close()
        eval_log.close()
        train_log.close()
        trainer.close()

    try:
        with StopFlag() as stop:
            while trainer.env_steps < spec.budget:
                if trainer.env_steps >= ls.next_eval:
                    evaluate()
                    progress.update(trainer.env_steps, f"return {last_eval['return_mean']:.1f}")
                metrics = trainer.step()
                for k, v in metrics.items():
                    if isinstance(v, (int, float)):
                        s, n = ls.acc.get(k, (0.0, 0))
                        ls.acc[k] = (s + float(v), n + 1)
                if trainer.env_steps >= ls.next_log:
                    now = time.time()
                    dt = max(now - last_t, 1e-9)
                    row = {k: s / n for k, (s, n) in ls.acc.items()}
                    row.update(env_steps=trainer.env_steps, agent_steps=trainer.agent_steps,
                               updates=trainer.updates, episodes=getattr(trainer, "episodes", 0),
                               fps=(trainer.env_steps - last_steps) / dt,
                               updates_per_s=(trainer.updates - last_updates) / dt,
                               **getattr(trainer, "cost", {}))
                    train_log.write(row)
                    if live:  # issue 17: --live hook
                        live.on_train_row(row)
                    ls.acc.clear()
                    last_t, last_steps, last_updates = now, trainer.env_steps, trainer.updates
                    ls.next_log += log_every
                    progress.update(trainer.env_steps)
                boundary = getattr(trainer, "at_episode_boundary", True)
                if trainer.env_steps >= ls.next_ckpt and boundary:
                    save()
                    ls.next_ckpt += ckpt_every
                if stop.raised:
                    save()
                    raise Interrupted(f"{spec.key}: interrupted at {trainer.env_steps} frames; checkpoint written")
            if last_eval is None or last_eval["env_steps"] < trainer.env_steps:
                evaluate()
    except Diverged as e:
        status, reason = "diverged", str(e)
    except Interrupted:
        close_all()
        raise
    except SystemExit:
        # submitit's preemption handler exits from inside the run: keep the work done so far.
        save()
        close_all()
        raise
    except KeyboardInterrupt:
        close_all()
        raise Interrupted(f"{spec.key}: aborted; the last periodic checkpoint is kept") from None
    except Exception as e:  # a crash inside a run must not lose the others' results
        status, reason = "failed", f"{type(e).__name__}: {e}"
    if live:  # issue 17: --live hook
        live.close()
    progress.close()
    eval_log.close()
    train_log.close()
    if status == "ok":
        save()  # the final state, so a longer budget can continue from here
    done = {"status": status, "reason": reason, "wall_s": time.time() - t_start,
            "env_steps": trainer.env_steps, "agent_steps": trainer.agent_steps, "updates": trainer.updates,
            "action_repeat": ar, "final_eval": last_eval, "cost": getattr(trainer, "cost", {})}
    done.update(getattr(trainer, "final_figures", lambda: {})())
    trainer.close()
    write_json_atomic(run_dir / "done.json", done)
    if not quiet and status != "ok":
        print(f"{spec.key}: {status}: {reason}", file=sys.stderr)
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
        "learner": spec.learner, "git_commit": provenance.git_commit(), "versions": provenance.versions(),
        "device": spec.device, "device_name": provenance.device_name(spec.device), "gl_backend": gl,
        "machine": provenance.machine(), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    })
