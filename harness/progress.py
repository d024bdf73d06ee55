"""Progress a person can read: a run's bar and a sweep's line.

A run's bar says the phase it is in (seeding: before the first update; training; evaluating N/M),
its frames, rate, the latest evaluation and an ETA from the phase it is in: while seeding, when the
seed phase ends (the training rate is not known yet); while training or evaluating, the rest of
the budget at the training rate (evaluation time taken out) plus the evaluations left at their
mean duration. On a terminal it is one line redrawn about once a second, by a timer thread too,
so a long evaluation still moves; otherwise (a log file, a pipe) it prints plain lines: at each
phase change, each evaluation and every 10% of the budget.

The runner drives it (``update`` after each step, ``begin_eval``/``end_eval`` around each
evaluation); a trainer's evaluation loop calls :func:`eval_episode_done` after each episode,
which reaches the bar of the run in this process, if any.

A sweep's line (:class:`SweepProgress`) is printed as each run ends: runs done of total,
skipped, failures and an ETA from the runs finished so far in this invocation.
"""

from __future__ import annotations

import math
import sys
import threading
import time

REFRESH_S = 1.0
_active: "RunProgress | None" = None


def eval_episode_done() -> None:
    """Called by a trainer after each evaluation episode (a no-op when no bar is active)."""
    bar = _active
    if bar is not None:
        bar.episode_done()


def eval_step_done() -> None:
    """Called by a trainer after each evaluation agent step, so that a long episode moves the bar
    and gives the evaluation its ETA before its first episode ends (a no-op without a bar)."""
    bar = _active
    if bar is not None:
        bar.eval_steps += 1


def hms(s: float) -> str:
    if s is None or not math.isfinite(s):
        return "?"
    s = int(max(0, s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def steps(n: float) -> str:
    for unit, size in (("M", 1_000_000), ("k", 1_000)):
        if n >= size:
            return f"{n / size:.4g}{unit}"
    return str(int(n))


class RunProgress:
    """One run's bar (see the module). ``stream``, ``tty`` and ``clock`` are for tests."""

    def __init__(self, label: str, total: int, start: int, quiet: bool, eval_episodes: int | None = None,
                 seed_frames: int = 0, eval_every: int | None = None, stream=None, tty: bool | None = None,
                 clock=time.monotonic, ticker: bool = True, eval_episode_steps: int | None = None) -> None:
        global _active
        self.label, self.total, self.quiet = label, int(total), quiet
        self.stream = stream or sys.stderr
        self.tty = (self.stream.isatty() if tty is None else tty) and not quiet
        self.clock = clock
        self.eval_episodes, self.seed_frames, self.eval_every = eval_episodes, int(seed_frames), eval_every
        self.env_steps = self.start = int(start)
        self.phase = "starting"
        self.t0 = clock()
        self.train_t = 0.0  # seconds spent stepping in the current phase (evaluations excluded)
        self.train_frames = 0
        self.seed_t, self.seed_frames_done = 0.0, 0
        self.last_step_t = clock()
        self.eval_start: float | None = None
        self.eval_done_eps = 0
        self.eval_steps = 0  # agent steps of the current evaluation (eval_step_done)
        self.eval_steps_at_episode = 0  # ... when its last episode ended
        self.eval_episode_steps = eval_episode_steps
        """An evaluation episode's agent steps at most (the task's limit), for the first episode's ETA."""
        self.eval_durations: list[float] = []
        self.latest: str = ""
        self.next_line = start + max(1, total // 10)
        self.last_draw = -math.inf
        self.closed = False
        self._lock = threading.Lock()
        self._timer = None
        if not quiet:
            _active = self
        if self.tty and ticker:
            self._timer = threading.Thread(target=self._tick, name=f"progress:{label}", daemon=True)
            self._timer.start()

    # ----------------------------------------------------------------- what the runner reports
    def update(self, env_steps: int, info: str = "", updates: int | None = None) -> None:
        """After a trainer step (``updates`` given) or a log row: frames now, and the phase."""
        now = self.clock()
        with self._lock:
            if updates is not None:
                dt, df = now - self.last_step_t, env_steps - self.env_steps
                phase = "training" if updates > 0 else "seeding"
                if phase != self.phase and self.phase in ("seeding", "training", "starting"):
                    self._phase_change(phase)
                if df > 0 and self.eval_start is None:
                    if phase == "seeding":
                        self.seed_t, self.seed_frames_done = self.seed_t + dt, self.seed_frames_done + df
                    else:
                        self.train_t, self.train_frames = self.train_t + dt, self.train_frames + df
                self.last_step_t = now
            self.env_steps = max(self.env_steps, int(env_steps))
        self._maybe_draw(now)

    def begin_eval(self, env_steps: int) -> None:
        with self._lock:
            self.before_eval = self.phase
            self.phase = "evaluating"
            self.eval_start, self.eval_done_eps = self.clock(), 0
            self.eval_steps = self.eval_steps_at_episode = 0
            self.env_steps = max(self.env_steps, int(env_steps))
        self._draw(force_line=not self.tty)

    def episode_done(self) -> None:
        with self._lock:
            self.eval_done_eps += 1
            self.eval_steps_at_episode = self.eval_steps
        self._maybe_draw(self.clock())

    def end_eval(self, row: dict) -> None:
        now = self.clock()
        with self._lock:
            if self.eval_start is not None:
                self.eval_durations.append(now - self.eval_start)
            self.eval_start = None
            self.phase = getattr(self, "before_eval", "seeding")
            if self.phase == "starting":
                self.phase = "seeding" if self.env_steps < self.seed_frames else "training"
            ret = row.get("return_mean")
            self.latest = f"eval {ret:.1f} at {steps(row.get('env_steps', self.env_steps))}" if isinstance(
                ret, (int, float)) else ""
            self.last_step_t = now
        if not self.tty and not self.quiet:
            self._print(f"{self.label}: evaluation at {steps(self.env_steps)} frames: return "
                        f"{row.get('return_mean', float('nan')):.1f} (took {hms(self.eval_durations[-1] if self.eval_durations else 0)})")
        else:
            self._draw()

    def close(self) -> None:
        global _active
        with self._lock:
            if self.closed:
                return
            self.closed = True
        if _active is self:
            _active = None
        if self.tty:
            self._draw()
            self.stream.write("\n")
            self.stream.flush()

    # ----------------------------------------------------------------------------- figures
    def eval_eta(self) -> float | None:
        """Seconds to the end of the evaluation in progress: the episodes left at the mean time of
        those done, or, inside the first, its agent steps left (at most the episode's limit) at
        the rate measured so far; None before anything is measured."""
        if self.eval_start is None or not self.eval_episodes:
            return None
        elapsed = self.clock() - self.eval_start
        if self.eval_done_eps:
            per_episode = elapsed / (self.eval_done_eps + self._episode_fraction())
            return max(0.0, per_episode * self.eval_episodes - elapsed)
        if self.eval_steps and self.eval_episode_steps:
            per_step = elapsed / self.eval_steps
            return max(0.0, per_step * (self.eval_episode_steps * self.eval_episodes - self.eval_steps))
        return None

    def _episode_fraction(self) -> float:
        """How far into the current episode, in episodes (0 without a limit to measure against)."""
        if not self.eval_episode_steps or not self.eval_done_eps:
            return 0.0
        mean_len = self.eval_steps_at_episode / self.eval_done_eps
        return min(1.0, (self.eval_steps - self.eval_steps_at_episode) / max(mean_len, 1.0))

    def eta(self) -> tuple[float | None, str]:
        """(seconds, what they are to) from the phase the run is in."""
        if self.phase == "evaluating":
            this = self.eval_eta()
            rest, to = self._eta_after_eval()
            if this is None:
                return rest, to
            if rest is None:
                return this, "to the end of this evaluation"
            return this + rest, to
        return self._eta_after_eval()

    def _eta_after_eval(self) -> tuple[float | None, str]:
        if self.phase in ("seeding", "starting") or (self.phase == "evaluating" and self.train_frames == 0):
            if self.seed_frames_done and self.env_steps < self.seed_frames:
                rate = self.seed_frames_done / max(self.seed_t, 1e-9)
                return (self.seed_frames - self.env_steps) / rate, "to the end of seeding"
            return None, ""
        rate = self.train_frames / max(self.train_t, 1e-9) if self.train_frames else 0.0
        if rate <= 0:
            return None, ""
        left = (self.total - self.env_steps) / rate
        if self.eval_every and self.eval_durations:
            evals_left = max(0, (self.total - self.env_steps) // self.eval_every) + (0 if self.phase == "evaluating" else 1)
            left += evals_left * sum(self.eval_durations) / len(self.eval_durations)
        return left, "to the end"

    def rate(self) -> float:
        if self.phase != "seeding" and self.train_frames:
            return self.train_frames / max(self.train_t, 1e-9)
        return self.seed_frames_done / max(self.seed_t, 1e-9) if self.seed_frames_done else 0.0

    def line(self) -> str:
        phase = self.phase
        if phase == "evaluating":
            n = f" {self.eval_done_eps}/{self.eval_episodes}" if self.eval_episodes else ""
            inside = self.eval_steps - self.eval_steps_at_episode
            at = f", episode {self.eval_done_eps + 1} at {inside} steps" if inside and (
                not self.eval_episodes or self.eval_done_eps < self.eval_episodes) else ""
            start = self.eval_start if self.eval_start is not None else self.clock()
            phase = f"evaluating{n} ({hms(self.clock() - start)}{at})"
        pct = 100.0 * self.env_steps / max(1, self.total)
        eta, to = self.eta()
        parts = [f"{self.label}: {phase}", f"{steps(self.env_steps)}/{steps(self.total)} frames ({pct:.0f}%)"]
        r = self.rate()
        if r:
            parts.append(f"{r:.0f} frames/s")
        parts.append(f"ETA {hms(eta)} {to}".rstrip() if eta is not None else "ETA ?")
        if self.latest:
            parts.append(self.latest)
        parts.append(f"elapsed {hms(self.clock() - self.t0)}")
        return " | ".join(parts)

    # ----------------------------------------------------------------------------- output
    def _phase_change(self, phase: str) -> None:
        self.phase = phase
        if not self.tty and not self.quiet:
            self._print(self.line())

    def _maybe_draw(self, now: float) -> None:
        if self.quiet:
            return
        if self.tty:
            if now - self.last_draw >= REFRESH_S:
                self._draw()
        elif self.env_steps >= self.next_line:
            while self.next_line <= self.env_steps:
                self.next_line += max(1, self.total // 10)
            self._print(self.line())

    def _draw(self, force_line: bool = False) -> None:
        if self.quiet:
            return
        self.last_draw = self.clock()
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line())
            self.stream.flush()
        elif force_line:
            self._print(self.line())

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def _tick(self) -> None:
        while not self.closed:
            time.sleep(REFRESH_S / 2)
            if not self.closed and time.monotonic() - self.last_draw >= REFRESH_S:
                with self._lock:
                    if not self.closed:
                        self._draw()


class SweepProgress:
    """The sweep's line, printed as each run ends (its status known)."""

    def __init__(self, total: int, quiet: bool = False, stream=None, clock=time.monotonic) -> None:
        self.total, self.quiet, self.stream, self.clock = total, quiet, stream or sys.stderr, clock
        self.t0 = clock()
        self.done = self.skipped = self.failed = self.ran = 0

    def run_done(self, key: str, status: str, skipped: bool = False) -> str:
        self.done += 1
        if skipped:
            self.skipped += 1
        else:
            self.ran += 1
        if status == "failed":
            self.failed += 1
        line = self.line() + f" | {key}: {status}"
        if not self.quiet:
            print(line, file=self.stream, flush=True)
        return line

    def eta(self) -> float | None:
        left = self.total - self.done
        if left == 0:
            return 0.0
        if not self.ran:
            return None
        return (self.clock() - self.t0) / self.ran * left

    def line(self) -> str:
        skipped = f" ({self.skipped} skipped, finished before)" if self.skipped else ""
        return (f"[sweep] {self.done}/{self.total} runs done{skipped}, {self.failed} failed, "
                f"ETA {hms(self.eta()) if self.eta() is not None else '?'}")
