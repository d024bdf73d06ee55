"""What a sweep will cost before it starts: the plan's summary and its wall time on this machine.

The estimate rests on a short measurement of one run per arm (the first planned task): its
trainer is built at a tiny budget, stepped through a short seed phase (the seconds per env step,
rendering and acting included, its first half not counted: the first reset,
rendering and caches warm up there) and then a few gradient updates (after one
to warm up) (the seconds per update, beyond
the env steps taken meanwhile), with the thread count a run of this sweep will have. Each figure
is a median over several samples (a sample per step or update), kept with its spread, the 1-min
load average and the date (one sample can be far off: one read "13 s an update" where the benchmark
measured 0.6-2 s). Measurements are cached per machine, device, package versions, threads and
resolved settings (``$REPLICATE_CACHE``, default ``~/.cache/replicate-rl/estimates.json``) and
reused only while they are younger than ``CACHE_MAX_AGE_S`` and the machine's load is comparable
(``comparable_load``); the plan prints each figure's age and conditions. A run's time is then::

    env_steps x s/frame + updates x s/update + evaluations x eval_episodes x EPISODE_FRAMES x s/frame

(evaluation episodes taken as ``EPISODE_FRAMES`` long, the DMC and MuJoCo limit: an upper bound
for tasks that end sooner), and the sweep's is the runs spread over the workers, longest first.
``REPLICATE_NO_ESTIMATE=1`` (or ``--no-estimate``) skips the measurement.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

from harness import provenance, records

EPISODE_FRAMES = 1000
WARN_HOURS = 24.0
MEASURE_SECONDS = 30.0
"""Wall-clock cap of one arm's measurement (trainer construction not counted)."""
SEED_AGENT_STEPS = 32
"""Agent steps of the measurement's seed phase (before its first update), at most the run's own."""
UPDATES = 5
"""Updates timed after the warm-up one, within MEASURE_SECONDS."""
MIN_SAMPLES = 3
"""Steps with updates timed, each a sample (a REDQ step holds G updates: one sample)."""
MAX_ARMS = 4
CACHE_MAX_AGE_S = 3 * 86400.0
"""A cached measurement older than this is measured again (code, drivers and neighbours change)."""
LOAD_RATIO = 2.0
"""Loads are comparable while (load + 1) differ by at most this factor: 3 and 5 are, 1 and 12 are not."""
CONFIRM_DAYS = 7.0
"""A real start estimated over this many days asks for confirmation on a terminal (``--yes`` skips)."""
"""Arms measured; any others take the mean of those measured."""


@dataclass(frozen=True)
class Measurement:
    frame_s: float
    """Seconds per env step (frame) outside updates: env, rendering, acting, replay writes."""
    update_s: float | None
    """Seconds per gradient update (the warm-up update's, an upper bound, when no other fitted in
    the time); None when none could be measured in time."""
    threads: int
    measured: str
    """When (ISO time); ``cached`` tells whether this plan measured it."""
    cached: bool = False
    update_bound: bool = False
    """True when ``update_s`` is the warm-up update's (first-call costs included: an upper bound)."""
    update_samples: tuple[float, ...] = ()
    """Seconds an update in each timed step that updated (``update_s`` is their median)."""
    frame_samples: tuple[float, ...] = ()
    """Seconds per frame of each timed seed-phase step (after the warm-up half)."""
    load: float | None = None
    """The 1-min load average when the measurement started; None: not recorded (never reused)."""
    at: float | None = None
    """When, in seconds since the epoch (``measured`` says it for people)."""
    cores: int | None = None
    remeasured: str = ""
    """Why a cached figure was not reused ("it was 4 days old", "at load 1.2, now 9.8"), or ""."""

    def spread(self, samples: tuple[float, ...]) -> tuple[float, float] | None:
        return (min(samples), max(samples)) if len(samples) > 1 else None


def load_average() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except (OSError, AttributeError):
        return None


def now() -> float:
    return time.time()


def comparable_load(then: float | None, current: float | None) -> bool:
    """Two load averages a timing taken at one is good for at the other (LOAD_RATIO)."""
    if then is None or current is None:
        return False
    lo, hi = sorted((then + 1.0, current + 1.0))
    return hi <= LOAD_RATIO * lo


def stale_reason(m, current_load: float | None, t: float) -> str:
    """Why the cached ``m`` (a ``Measurement``, or any timing with ``at`` and ``load``: the kernel
    picks') must not be reused now, or "" when it may be."""
    if m.at is None or m.load is None:
        return "the cached one has no recorded conditions"
    age = t - m.at
    if age > CACHE_MAX_AGE_S or age < -60:
        return f"the cached one was {duration(max(age, 0.0))} old"
    if not comparable_load(m.load, current_load):
        return f"the cached one was taken at load {m.load:.1f}, now {current_load if current_load is not None else '?'}"
    return ""


def read_cache(path: Path) -> dict:
    """A timing cache's entries (this one, harness.kernels'); {} when missing or unreadable: it is
    only a cache."""
    try:
        cache = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return cache if isinstance(cache, dict) else {}


def write_cache(path: Path, cache: dict) -> None:
    """Replace a timing cache atomically; one that cannot be written is left (the next run measures)."""
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        records.write_text_atomic(path, json.dumps(cache, indent=1) + "\n", unique=True)


def cache_path() -> Path:
    root = os.environ.get("REPLICATE_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "replicate-rl")
    return Path(root) / "estimates.json"


def cache_key(spec, threads: int) -> str:
    blob = {"machine": provenance.machine(), "versions": provenance.versions(), "threads": threads,
            "device": provenance.device_name(spec.device), "paper": spec.paper, "task": spec.task,
            "learner": spec.learner, "settings_hash": spec.settings_hash}
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:20]


@contextlib.contextmanager
def _threads(n: int):
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(max(1, n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


def measure(build_trainer, spec, threads: int, max_s: float = MEASURE_SECONDS) -> Measurement:
    """Time a short seed phase and ``UPDATES`` updates of ``spec``'s trainer (in a scratch directory)."""
    run = dict(spec.settings["run"])
    most = SEED_AGENT_STEPS * int(spec.settings["env"].get("action_repeat", 1))
    seed = min(int(run.get("seed_frames", 0) or 0), most) or most
    run.update(seed_frames=seed, random_steps=min(int(run.get("random_steps", 0) or 0), seed))
    # The shortened seed phase ends inside the first episode, where a replay drawing only from
    # ended episodes (DrQ-v2's, run.replay_open_episode = false) has nothing yet; a batch from
    # the open episode costs the same to draw and learn from.
    run["replay_open_episode"] = True
    load, at = load_average(), now()
    with tempfile.TemporaryDirectory(prefix="replicate-estimate-") as tmp, _threads(threads):
        small = replace(spec, budget=seed + 20_000, settings={**spec.settings, "run": run}, run_dir=tmp)
        trainer = build_trainer(small)
        try:
            start = time.perf_counter()
            seen = []  # (frames, seconds) of each seed-phase step; the first half warms up (reset, GL, caches)
            while trainer.updates == 0 and time.perf_counter() - start < max_s / 2:
                t, f = time.perf_counter(), trainer.env_steps
                trainer.step()
                if trainer.updates == 0:
                    seen.append((trainer.env_steps - f, time.perf_counter() - t))
            late = seen[len(seen) // 2:] or seen
            frame_s = sum(t for _, t in late) / max(1, sum(f for f, _ in late))
            frame_samples = tuple(round(t / f, 6) for f, t in late if f)
            u_first, tw, fw = trainer.updates, time.perf_counter(), trainer.env_steps
            while trainer.updates <= u_first and time.perf_counter() - start < max_s:  # one update to warm up
                trainer.step()
            t1, frames1, u0 = time.perf_counter(), trainer.env_steps, trainer.updates
            warm = (u0 - u_first, max(0.0, (t1 - tw) - (frames1 - fw) * frame_s))
            samples: list[float] = []  # one per step that updated: its time beyond its frames, per update
            while ((trainer.updates < u0 + UPDATES or len(samples) < MIN_SAMPLES)
                   and time.perf_counter() - start < max_s):
                t, f, u = time.perf_counter(), trainer.env_steps, trainer.updates
                trainer.step()
                if trainer.updates > u:
                    dt = time.perf_counter() - t - (trainer.env_steps - f) * frame_s
                    samples.append(max(0.0, dt) / (trainer.updates - u))
            updates = trainer.updates - u0
            bound = not updates
            if samples:
                update_s = _median(samples)
            else:  # out of time after the warm-up: its update (first-call costs included) is an upper bound
                update_s = warm[1] / warm[0] if warm[0] else None
        finally:
            trainer.close()
    return Measurement(frame_s, update_s, threads, time.strftime("%Y-%m-%dT%H:%M:%S%z"), update_bound=bound,
                       update_samples=tuple(round(x, 6) for x in samples), frame_samples=frame_samples, load=load,
                       at=at, cores=os.cpu_count())


def measured(build_trainer, spec, threads: int) -> Measurement:
    """``measure``, through the cache."""
    path, key = cache_path(), cache_key(spec, threads)
    cache = read_cache(path)
    current, t = load_average(), now()
    why = ""
    if isinstance(cache.get(key), dict):
        with contextlib.suppress(TypeError):
            entry = {k: tuple(v) if isinstance(v, list) else v for k, v in cache[key].items()}
            old = Measurement(**{**entry, "cached": True})
            why = stale_reason(old, current, t)
            if not why:
                return old
    m = measure(build_trainer, spec, threads)
    m = replace(m, load=m.load if m.load is not None else current, at=m.at if m.at is not None else t,
                cores=m.cores or os.cpu_count(), remeasured=why)
    cache[key] = {k: v for k, v in dataclasses.asdict(m).items() if k not in ("cached", "remeasured")}
    write_cache(path, cache)
    return m


def run_seconds(run, m: Measurement) -> float:
    """One planned run's wall time from a measurement (see the module's formula)."""
    s = run.spec.settings["run"]
    every = int(s.get("eval_every_frames", 10_000)) or run.env_steps
    evals = run.env_steps // every + 1
    eval_frames = evals * int(s.get("eval_episodes", 10)) * EPISODE_FRAMES
    return (run.env_steps + eval_frames) * m.frame_s + run.updates * (m.update_s or 0.0)


def makespan(seconds: list[float], slots: int) -> float:
    """Wall time of runs spread over ``slots`` workers, longest first onto the least loaded."""
    load = [0.0] * max(1, slots)
    for s in sorted(seconds, reverse=True):
        i = load.index(min(load))
        load[i] += s
    return max(load) if seconds else 0.0


def threads_per_run(workers: int, backend: str) -> int:
    import torch

    if backend == "local" and workers > 1:
        return max(1, (os.cpu_count() or 1) // workers)
    return torch.get_num_threads()


def estimate(runs: list, build_trainer, workers: int, backend: str) -> dict:
    """{"per_arm": {arm: Measurement}, "run_s": [...], "sweep_s": float, "left": runs to do,
    "threads": n} for the runs not yet finished; measurement failures come back as "error"."""
    from harness.backends import finished

    todo = [r for r in runs if not finished(r.spec.run_dir)]
    threads = threads_per_run(workers, backend)
    first: dict[str, object] = {}
    for r in todo:
        first.setdefault(r.spec.arm, r.spec)
    per_arm: dict[str, Measurement] = {}
    errors = []
    for arm, spec in list(first.items())[:MAX_ARMS]:
        try:
            per_arm[arm] = measured(build_trainer, spec, threads)
        except Exception as e:  # an estimate must never stop a plan
            errors.append(f"{arm}: {type(e).__name__}: {e}")
    out = {"per_arm": per_arm, "left": len(todo), "done": len(runs) - len(todo), "threads": threads,
           "errors": errors, "run_s": [], "sweep_s": None}
    if per_arm:
        mean = Measurement(sum(m.frame_s for m in per_arm.values()) / len(per_arm),
                           _mean([m.update_s for m in per_arm.values()]), threads, "", True)
        out["run_s"] = [run_seconds(r, per_arm.get(r.spec.arm, mean)) for r in todo]
        out["sweep_s"] = makespan(out["run_s"], workers if backend == "local" else 1)
        out["updates_unmeasured"] = [a for a, m in per_arm.items() if m.update_s is None]
    return out


def _median(xs: list[float]) -> float:
    ys = sorted(xs)
    n = len(ys)
    return ys[n // 2] if n % 2 else 0.5 * (ys[n // 2 - 1] + ys[n // 2])


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    if s < 48 * 3600:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


def _range_of(samples: tuple[float, ...], scale: float = 1.0) -> str:
    if len(samples) < 2:
        return " (1 sample)" if samples else ""
    return f" [{min(samples) * scale:.3g}-{max(samples) * scale:.3g} over {len(samples)}]"


def describe(m: Measurement, t: float | None = None, current_load: float | None = None) -> str:
    """One arm's figures with their spread and conditions: ``1.2 ms a frame [1.1-1.4 over 12], 0.61
    s an update [0.55-0.8 over 5] (cached, measured 3.0 h ago, 2026-12-18T15:02, at load 4.2 on 2
    cores; load now 3.9)``."""
    t = now() if t is None else t
    current_load = load_average() if current_load is None else current_load
    frame = f"{m.frame_s * 1e3:.3g} ms a frame{_range_of(m.frame_samples, 1e3)}"
    if m.update_s is None:
        upd = "updates not measured in time"
    else:
        upd = f"{m.update_s:.3g} s an update" + (" (the warm-up update's: an upper bound)" if m.update_bound
                                                else _range_of(m.update_samples))
    when = m.measured or "?"
    age = f"{duration(max(0.0, t - m.at))} ago, " if m.at is not None and m.cached else ""
    load = f" at load {m.load:.1f}" if m.load is not None else " (load not recorded)"
    cores = f" on {m.cores} cores" if m.cores else ""
    now_load = f"; load now {current_load:.1f}" if current_load is not None else ""
    how = "cached, measured " if m.cached else "measured now" + (f" ({m.remeasured})" if m.remeasured else "") + ", "
    return f"{frame}, {upd} ({how}{age}{when}{load}{cores}{now_load})"


def confirm_needed(est: dict | None) -> bool:
    """A real start whose estimate exceeds CONFIRM_DAYS on this machine."""
    return bool(est and est.get("sweep_s") and est["sweep_s"] > CONFIRM_DAYS * 86400)


def summary(runs: list, est: dict | None, workers: int, backend: str, device: str, tier: str) -> list[str]:
    """The plan's closing lines: totals, device, the estimate and, over WARN_HOURS, the alternatives."""
    from harness.sweep import format_steps

    frames = sum(r.env_steps for r in runs)
    agent = sum(r.agent_steps for r in runs)
    updates = sum(r.updates for r in runs)
    biggest = max((r.replay_bytes for r in runs), default=0)
    at_once = sorted((r.replay_bytes for r in runs), reverse=True)[:max(1, workers if backend == "local" else 1)]
    arms = sorted({r.spec.arm for r in runs})
    m = provenance.machine()
    lines = [
        f"summary: {len(runs)} run(s) ({len(arms)} arm(s), {len({r.spec.task for r in runs})} task(s), "
        f"{len({r.spec.seed for r in runs})} seed(s)); {format_steps(frames)} frames = {format_steps(agent)} agent "
        f"steps; {format_steps(updates)} updates; replay up to {biggest / 2**30:.2f} GiB a run, "
        f"{sum(at_once) / 2**30:.2f} GiB for {len(at_once)} at once",
        f"device: {device} ({provenance.device_name(device) if device != 'cpu' else m['cpu']}; {m['cores']} cores), "
        f"backend {backend}, {workers} worker(s)" + (f", {est['threads']} thread(s) a run" if est else ""),
    ]
    if est is None:
        lines.append("estimate: skipped (--no-estimate, REPLICATE_NO_ESTIMATE, or a real start under --quiet)")
        return lines
    for e in est["errors"]:
        lines.append(f"estimate: could not measure {e}")
    if est["sweep_s"] is None:
        return lines
    parts = []
    for arm, mm in est["per_arm"].items():
        parts.append(f"{arm}: {describe(mm)}")
    lines.append("measured: " + "; ".join(parts))
    done = f" ({est['done']} finished, skipped)" if est["done"] else ""
    longest = max(est["run_s"], default=0.0)
    where = f"at {workers} worker(s)" if backend == "local" else "one run at a time here (the cluster runs many)"
    lines.append(f"estimate: about {duration(est['sweep_s'])} on this machine for the {est['left']} run(s) left{done}, "
                 f"{where}; the longest run about {duration(longest)}"
                 + (" (a lower bound: updates not measured)" if est.get("updates_unmeasured") else ""))
    if est["sweep_s"] > WARN_HOURS * 3600:
        alts = [] if tier == "ci" else ["--tier ci (minutes on 2 CPU cores)"]
        if not device.startswith("cuda"):
            alts.append("a GPU (--device cuda)")
        alts.append("--backend slurm or --backend ray (many runs at once)")
        lines.append(f"WARNING: this sweep would take about {duration(est['sweep_s'])} here, over {WARN_HOURS:.0f} h; "
                     f"consider {', '.join(alts)}, or fewer --tasks/--seeds, a smaller --budget")
    return lines
