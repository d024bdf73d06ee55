"""Protocols: one TOML data file per paper, validated on load into frozen dataclasses.

A protocol states everything a run needs and everything a report checks: tasks (with per-task
overrides, each citing its source), arms (config deltas on the paper's base settings), tiers
(tasks, seeds, budgets, tier overrides) and checks (expected numbers with their sources).

Settings are three tables, ``env``, ``agent`` and ``run``; a run's resolved settings are the
base table updated, in order, by the task's preset, the task, the arm, the arm's delta for that
task (``[arms.A.tasks.T]``, e.g. DroQ's per-task dropout rate) and the tier. The
resolved settings are what the manifest records and hashes, so a protocol edit that changes a
run is caught on ``--resume``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocols.settings import MAX_FRAMES, RunSettings, RunSettingsError, did_you_mean

PROTOCOL_DIR = Path(__file__).parent
SECTIONS = ("env", "agent", "run")
TIERS = ("ci", "nightly", "paper")
VERDICT_STATISTICS = ("mean", "median")
"""Statistics a verdict can be decided on: each has an interval of known coverage at few seeds."""
CHECK_KINDS = ("value", "at_least", "steps_to_threshold", "ordering", "ratio", "cost_ratio")


class ProtocolError(ValueError):
    """A protocol file is invalid; the message names the file and the key."""


@dataclass(frozen=True)
class Settings:
    env: dict[str, Any]
    agent: dict[str, Any]
    run: dict[str, Any]

    def merged(self, delta: "Settings | dict") -> "Settings":
        d = delta if isinstance(delta, dict) else {s: getattr(delta, s) for s in SECTIONS}
        out = {s: {**getattr(self, s), **d.get(s, {})} for s in SECTIONS}
        return Settings(**out)

    def as_dict(self) -> dict[str, dict[str, Any]]:
        return {s: copy.deepcopy(getattr(self, s)) for s in SECTIONS}


@dataclass(frozen=True)
class Task:
    name: str
    preset: str | None
    delta: dict[str, dict[str, Any]]
    source: str


@dataclass(frozen=True)
class Arm:
    name: str
    description: str
    delta: dict[str, dict[str, Any]]
    learner: str | None = None
    """Learning rule when it differs from the paper's (e.g. DrQ-v2's SAC ablation)."""
    task_deltas: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    """Per-task deltas applied after the arm's own (``[arms.A.tasks.T]``): settings a method
    tunes per task, such as DroQ's dropout rate."""
    task_sources: dict[str, str] = field(default_factory=dict)
    """Where each per-task delta comes from."""


@dataclass(frozen=True)
class Tier:
    name: str
    tasks: tuple[str, ...]
    arms: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: int | None
    """Env steps per run; None means each task's preset budget."""
    delta: dict[str, dict[str, Any]]
    description: str


@dataclass(frozen=True)
class Expected:
    value: float
    source: str
    derivation: str = ""
    spread: float | None = None
    seeds: int | None = None
    per_seed: tuple[float, ...] = ()
    """The paper's per-seed values, where its runs are published (official curve files): the
    verdict then compares our seeds with these, so the paper's own uncertainty counts."""
    per_seed_censored: tuple[bool, ...] = ()
    """For per-seed steps-to-threshold values: the seeds that never crossed (censored)."""
    borrowed_relative_sd: float | None = None
    """Where the paper publishes no spread for this number: a seed sd borrowed from elsewhere, as
    a share of the value, with ``borrowed_from`` saying from where and why. It only states the
    check's power and false-replicated rate (reports.calibration.operating); no verdict reads it."""
    borrowed_from: str = ""


@dataclass(frozen=True)
class Stream:
    """One numerical stream's measured seeds of a per-commit gate: a CPU and the kernels it ran
    (``torch.backends.cpu.get_cpu_capability()``), learned and with learning disabled. A gate's
    power is computed on each stream and on all of them pooled (reports.calibration), since any
    change to the agent's arithmetic moves the stream as a new CPU does."""

    name: str
    isa: str
    learned: tuple[float, ...]
    lr0: tuple[float, ...]
    source: str


@dataclass(frozen=True)
class Check:
    id: str
    kind: str
    arm: str
    task: str
    metric: str
    budget: int
    """Env steps a run must reach for this check to be decidable."""
    expected: Expected
    band: tuple[float, float] | None
    statistic: str
    min_seeds: int
    required: bool
    tiers: tuple[str, ...]
    threshold: float | None = None
    threshold_column: str | None = None
    """steps_to_threshold against a per-evaluation threshold read from this eval.csv column of
    the same run (lidar: ``random_return_mean``, random rays under the same mapper)."""
    other_arm: str | None = None
    """For ordering/ratio checks: the arm compared against."""
    note: str = ""
    calibration: tuple[Stream, ...] = ()
    """A per-commit gate's measured seeds, stream by stream (``[[checks.calibration]]``)."""


@dataclass(frozen=True)
class SyntheticGate:
    """A pixel paper's per-commit learning gate (``[synthetic_gate]``, ours, never the paper's):
    its ci-tier arm on a synthetic pixel task (envs/pixel_reach.py) that a pixel agent learns in
    minutes on CI's CPUs, read by ``python -m replicate.pixel_gate``. It must read replicated,
    and must not with learning disabled."""

    arm: str
    task: str
    seeds: tuple[int, ...]
    budget: int
    """Env steps per run; the gate reads the evaluation at the budget."""
    threshold: float
    delta: dict[str, dict[str, Any]]
    """Applied after the ci tier's settings: the gate's own, each a departure from the ci tier."""
    expected: Expected
    min_seeds: int = 2
    calibration: tuple[Stream, ...] = ()
    """Measured seeds, stream by stream (``[[synthetic_gate.calibration]]``)."""

    def check(self, paper: str) -> Check:
        """The gate as the report's at-least check: the same rule, intervals and seed accounting."""
        return Check(id=f"{paper}/ci/{self.task}/learns@{self.budget}", kind="at_least", arm=self.arm,
                     task=self.task, metric=f"return@{self.budget}", budget=self.budget, expected=self.expected,
                     band=None, statistic="mean", min_seeds=self.min_seeds, required=True, tiers=("ci",),
                     threshold=self.threshold, calibration=self.calibration)


@dataclass(frozen=True)
class Protocol:
    name: str
    title: str
    citation: str
    base: Settings
    presets: dict[str, dict]
    tasks: dict[str, Task]
    arms: dict[str, Arm]
    tiers: dict[str, Tier]
    checks: tuple[Check, ...]
    substitutions: tuple[str, ...]
    path: Path
    sha256: str
    band_rule: str = ""
    substitution_tasks: tuple[tuple[str, ...] | None, ...] = ()
    """Per substitution, the tasks it concerns (None: the whole paper); a protocol file writes a
    task-specific one as ``{ text = "...", tasks = [...] }``."""
    synthetic_gate: SyntheticGate | None = None

    def resolve_gate(self) -> Settings:
        """The synthetic gate's settings: base <- its arm <- the ci tier <- the gate's delta."""
        g = self.synthetic_gate
        return self.base.merged(self.arms[g.arm].delta).merged(self.tiers["ci"].delta).merged(g.delta)

    def substitutions_for(self, tasks) -> list[str]:
        """The substitutions that concern a sweep of ``tasks``: the paper-wide ones and those
        naming one of them."""
        scopes = self.substitution_tasks or (None,) * len(self.substitutions)
        return [t for t, only in zip(self.substitutions, scopes) if only is None or set(only) & set(tasks)]

    def resolve(self, tier: str, arm: str, task: str) -> Settings:
        """The settings of one run: base <- preset <- task <- arm <- arm x task <- tier."""
        t = self.tasks[task]
        a = self.arms[arm]
        s = self.base
        if t.preset:
            s = s.merged({k: v for k, v in self.presets[t.preset].items() if k in SECTIONS})
        s = s.merged(t.delta).merged(a.delta).merged(a.task_deltas.get(task, {})).merged(self.tiers[tier].delta)
        return s

    def budget(self, tier: str, task: str) -> int:
        b = self.tiers[tier].budget
        if b is not None:
            return b
        preset = self.tasks[task].preset
        if preset is None or "budget" not in self.presets[preset]:
            raise ProtocolError(f"{self.path.name}: tier {tier!r} has no budget and task {task!r} no preset budget")
        return int(self.presets[preset]["budget"])


def settings_hash(settings: dict) -> str:
    blob = json.dumps(settings, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- loading
class _Reader:
    """Typed access to a TOML table that names the file and dotted key in every error."""

    def __init__(self, file: str, table: dict, where: str = "") -> None:
        self.file, self.table, self.where = file, table, where

    def _key(self, k: str) -> str:
        return f"{self.where}.{k}" if self.where else k

    def fail(self, k: str, msg: str):
        raise ProtocolError(f"{self.file}: {self._key(k)}: {msg}")

    def get(self, k: str, types, default=..., required=True):
        if k not in self.table:
            if default is not ...:
                return default
            self.fail(k, "missing")
        v = self.table[k]
        if not isinstance(v, types) or (isinstance(v, bool) and bool not in _tuple(types)):
            self.fail(k, f"expected {_names(types)}, got {type(v).__name__} {v!r}")
        return v

    def known(self, k: str, names, known, what: str) -> None:
        """Refuse the first of ``names`` (read from key ``k``) that is not in ``known``."""
        for x in names:
            if x not in known:
                self.fail(k, f"unknown {what} {x!r}")

    def sub(self, k: str, default=...) -> "_Reader":
        return _Reader(self.file, self.get(k, dict, default), self._key(k))

    def delta(self) -> dict[str, dict]:
        out = {}
        for s in SECTIONS:
            if s in self.table:
                out[s] = dict(self.get(s, dict))
        if "run" in out:
            self.sub("run").check_run()
        return out

    def check_run(self) -> None:
        """Refuse a ``run`` table key that is not a :class:`RunSettings` field, or a mistyped value."""
        for k in self.table:
            if k not in RunSettings.keys():
                self.fail(k, f"unknown run setting{did_you_mean(k, RunSettings.keys())} "
                             f"(known: {', '.join(RunSettings.keys())})")
        try:
            RunSettings.from_table(self.table)
        except RunSettingsError as e:
            raise ProtocolError(f"{self.file}: {self.where}.{e}") from None


_SUFFIX = {"k": 1_000, "m": 1_000_000, "g": 1_000_000_000}


MAX_BUDGET = MAX_FRAMES
"""Env steps per run beyond which nothing can be planned (replay sizes, counters, schedules)."""


def parse_budget(text: str, minimum: int = 1) -> int:
    """Env steps written as 100k, 1M, 1.1M, 2.5e5, 500_000 or 100000 (budgets, metric frames)."""
    s = str(text).strip().lower().replace("_", "")
    m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:e[0-9]+)?)([kmg]?)", s)
    if not m:
        raise ValueError(f"malformed budget {text!r}: use env steps such as 100k, 1M, 2.5e5 or 500_000")
    if "e" in m.group(1) and m.group(2):
        raise ValueError(f"malformed budget {text!r}: an exponent or a suffix (2.5e5, 250k), not both")
    value = float(m.group(1)) * _SUFFIX.get(m.group(2), 1)
    if not math.isfinite(value) or value != int(value):
        raise ValueError(f"budget {text!r} is not a whole number of env steps")
    if value > MAX_BUDGET:
        raise ValueError(f"budget {text!r} is {value:.3g} env steps; the most a run can plan is {MAX_BUDGET:.0e}")
    if value < minimum:
        raise ValueError(f"budget {text!r} must be positive" if minimum == 1 else f"{text!r} is below {minimum}")
    return int(value)


def reads_frames(metric: str, kind: str) -> bool:
    """Whether the metric names its frames (``return@F``, or ``NAME@F`` on a value, at_least or
    ordering check); other metrics (``steps_to_threshold@V``) are read at the check's budget."""
    return metric.startswith("return@") or ("@" in metric and kind in ("value", "at_least", "ordering"))


def metric_span(metric: str) -> tuple[int | None, int]:
    """The frames a ``NAME@FRAMES`` metric reads: (None, F) for one evaluation, (A, B) for
    ``NAME@A..B``, the mean of the evaluations from A to B (frames as budgets are written:
    300k, 100000). ValueError when it is neither."""
    at = metric.split("@", 1)[1]
    if ".." in at:
        first, last = at.split("..", 1)
        return parse_budget(first, minimum=0), parse_budget(last, minimum=0)
    return None, parse_budget(at, minimum=0)


def _tuple(t):
    return t if isinstance(t, tuple) else (t,)


def _names(t) -> str:
    return " or ".join(x.__name__ for x in _tuple(t))


def parse_seeds(spec) -> tuple[int, ...]:
    """An int n (seeds 0..n-1), a list, or a string '0-4' / '0,3,7'."""
    if isinstance(spec, int) and not isinstance(spec, bool):
        if spec < 1:
            raise ValueError(f"seed count must be >= 1, got {spec}")
        return tuple(range(spec))
    if isinstance(spec, list):
        return tuple(int(s) for s in spec)
    s = str(spec).strip()
    if "-" in s:
        a, _, b = s.partition("-")
        lo, hi = int(a), int(b)
        if hi < lo:
            raise ValueError(f"seed range {s!r} is empty (end before start)")
        return tuple(range(lo, hi + 1))
    return tuple(int(x) for x in s.split(","))


def load(path: str | Path) -> Protocol:
    """Read and validate one protocol file (and its ``NAME_expected.toml`` sidecar, if any);
    ProtocolError names the file and the dotted key of the first problem."""
    path = Path(path)
    name = path.name
    data, extra_checks, raw_bytes = _read(path)
    r = _Reader(name, data)
    paper = r.sub("paper")
    for gone in ("trainer", "agent", "env"):
        if gone in data.get("paper", {}):
            paper.fail(gone, "no longer read: the paper's module (replications/) builds its trainer, agent and env")
    base = r.sub("settings")
    settings = Settings(**{s: dict(base.get(s, dict, {})) for s in SECTIONS})
    base.sub("run", {}).check_run()
    presets = {k: dict(v) for k, v in r.get("presets", dict, {}).items()}
    for k in presets:
        r.sub("presets").sub(k).delta()
    tasks = _tasks(r, presets)
    arms = _arms(r, tasks)
    tiers = _tiers(r, tasks, arms)
    checks = _checks(r, extra_checks, tasks, arms)
    subs = _substitutions(paper, tasks)
    gate = _synthetic_gate(r.sub("synthetic_gate"), arms, tiers) if "synthetic_gate" in data else None
    return Protocol(
        name=paper.get("name", str), title=paper.get("title", str), citation=paper.get("citation", str),
        base=settings, presets=presets, tasks=tasks, arms=arms,
        tiers=tiers, checks=checks, substitutions=tuple(t for t, _ in subs),
        path=path, sha256=hashlib.sha256(raw_bytes).hexdigest()[:16],
        band_rule=paper.get("band_rule", str, ""), substitution_tasks=tuple(only for _, only in subs),
        synthetic_gate=gate,
    )


SYNTHETIC_TASKS = ("pixel_reach",)


def _synthetic_gate(gr: _Reader, arms: dict[str, Arm], tiers: dict[str, Tier]) -> SyntheticGate:
    if "ci" not in tiers:
        gr.fail("arm", "a synthetic gate builds on the ci tier, and this protocol has none")
    arm = gr.get("arm", str, tiers["ci"].arms[0])
    if arm not in arms:
        gr.fail("arm", f"unknown arm {arm!r}")
    task = gr.get("task", str)
    gr.known("task", [task], SYNTHETIC_TASKS, "synthetic task")
    try:
        seeds = parse_seeds(gr.get("seeds", (int, list, str)))
    except ValueError as e:
        gr.fail("seeds", str(e))
    budget = gr.get("budget", int)
    if budget <= 0:
        gr.fail("budget", f"must be positive, got {budget}")
    min_seeds = gr.get("min_seeds", int, 2)
    if len(seeds) < min_seeds:
        gr.fail("seeds", f"{len(seeds)} seed(s), fewer than min_seeds = {min_seeds}")
    return SyntheticGate(arm=arm, task=task, seeds=seeds, budget=budget,
                         threshold=float(gr.get("threshold", (int, float))), delta=gr.delta(),
                         expected=_expected(gr.sub("expected")), min_seeds=min_seeds,
                         calibration=_calibration(gr))


def _substitutions(paper: "_Reader", tasks: dict) -> list[tuple[str, tuple[str, ...] | None]]:
    """``paper.substitutions``: strings (the whole paper) or ``{ text, tasks }`` tables."""
    out = []
    for i, item in enumerate(paper.get("substitutions", list, [])):
        if isinstance(item, str):
            out.append((item, None))
            continue
        r = _Reader(paper.file, item if isinstance(item, dict) else {}, paper._key(f"substitutions[{i}]"))
        if not isinstance(item, dict):
            r.fail("", f"expected a string or a table, got {item!r}")
        named = tuple(r.get("tasks", list))
        unknown = [t for t in named if t not in tasks]
        if unknown:
            r.fail("tasks", f"unknown task(s) {', '.join(map(str, unknown))}")
        out.append((r.get("text", str), named))
    return out


def _read(path: Path) -> tuple[dict, list[tuple[str, dict]], bytes]:
    """The file's table, the sidecar's checks (file name, table) and the bytes ``sha256`` hashes."""
    name = path.name
    try:
        raw_bytes = path.read_bytes()
        data = tomllib.loads(raw_bytes.decode())
    except FileNotFoundError:
        raise ProtocolError(f"{name}: file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ProtocolError(f"{name}: not valid TOML: {e}") from None
    # A paper may keep derived expected numbers in a generated sidecar file.
    extra = path.with_name(path.stem + "_expected.toml")
    extra_checks: list = []
    if extra.exists():
        try:
            edata = tomllib.loads(extra.read_text())
        except tomllib.TOMLDecodeError as e:
            raise ProtocolError(f"{extra.name}: not valid TOML: {e}") from None
        extra_checks = [(extra.name, c) for c in edata.get("checks", [])]
        raw_bytes += extra.read_bytes()
    return data, extra_checks, raw_bytes


def _tasks(r: _Reader, presets: dict[str, dict]) -> dict[str, Task]:
    tasks: dict[str, Task] = {}
    for tname, t in r.get("tasks", dict).items():
        tr = _Reader(r.file, t, f"tasks.{tname}")
        preset = tr.get("preset", str, None)
        if preset is not None and preset not in presets:
            tr.fail("preset", f"unknown preset {preset!r} (known: {', '.join(presets)})")
        tasks[tname] = Task(tname, preset, tr.delta(), tr.get("source", str, ""))
    return tasks


def _arms(r: _Reader, tasks: dict[str, Task]) -> dict[str, Arm]:
    arms: dict[str, Arm] = {}
    for aname, a in r.get("arms", dict).items():
        ar = _Reader(r.file, a, f"arms.{aname}")
        task_deltas, task_sources = {}, {}
        for tname, t in ar.get("tasks", dict, {}).items():
            if tname not in tasks:
                ar.fail(f"tasks.{tname}", f"unknown task {tname!r}")
            tr = ar.sub("tasks").sub(tname)
            task_deltas[tname] = tr.delta()
            task_sources[tname] = tr.get("source", str, "")
        arms[aname] = Arm(aname, ar.get("description", str, ""), ar.delta(), ar.get("learner", str, None),
                          task_deltas, task_sources)
    return arms


def _tiers(r: _Reader, tasks: dict[str, Task], arms: dict[str, Arm]) -> dict[str, Tier]:
    tiers: dict[str, Tier] = {}
    for tier_name, t in r.get("tiers", dict).items():
        tr = _Reader(r.file, t, f"tiers.{tier_name}")
        if tier_name not in TIERS:
            r.fail(f"tiers.{tier_name}", f"unknown tier (known: {', '.join(TIERS)})")
        tt = tr.get("tasks", (list, str))
        ttasks = tuple(tasks) if tt == "all" else tuple(tt)
        tr.known("tasks", ttasks, tasks, "task")
        tarms = tuple(tr.get("arms", list))
        tr.known("arms", tarms, arms, "arm")
        try:
            seeds = parse_seeds(tr.get("seeds", (int, list, str)))
        except ValueError as e:
            tr.fail("seeds", str(e))
        tiers[tier_name] = Tier(tier_name, ttasks, tarms, seeds, _tier_budget(tr), tr.delta(),
                                tr.get("description", str, ""))
    return tiers


def _tier_budget(tr: _Reader) -> int | None:
    budget = tr.get("budget", (int, str), None)
    if budget == "preset":
        return None
    if isinstance(budget, str):
        tr.fail("budget", f"expected an integer number of env steps or 'preset', got {budget!r}")
    elif budget is not None and budget <= 0:
        tr.fail("budget", f"must be positive, got {budget}")
    return budget


def _checks(r: _Reader, extra_checks: list[tuple[str, dict]], tasks: dict[str, Task],
            arms: dict[str, Arm]) -> tuple[Check, ...]:
    checks, seen = [], set()
    for i, (fname, c) in enumerate([(r.file, c) for c in r.get("checks", list, [])] + extra_checks):
        check = _check(_Reader(fname, c, f"checks[{c.get('id', i)}]"), tasks, arms, seen)
        seen.add(check.id)
        checks.append(check)
    return tuple(checks)


def _check(cr: _Reader, tasks: dict[str, Task], arms: dict[str, Arm], seen: set[str]) -> Check:
    kind = cr.get("kind", str, "value")
    if kind not in CHECK_KINDS:
        cr.fail("kind", f"unknown kind {kind!r} (known: {', '.join(CHECK_KINDS)})")
    arm = cr.get("arm", str)
    if arm not in arms:
        cr.fail("arm", f"unknown arm {arm!r}")
    task = cr.get("task", str)
    if task not in tasks:
        cr.fail("task", f"unknown task {task!r}")
    other = cr.get("other_arm", str, None)
    if kind in ("ordering", "ratio", "cost_ratio") and other not in arms:
        cr.fail("other_arm", f"an {kind} check needs a known other_arm, got {other!r}")
    expected = _expected(cr.sub("expected"))
    band = _band(cr, kind)
    stat = cr.get("statistic", str, "mean")
    if stat not in VERDICT_STATISTICS:
        cr.fail("statistic", f"unknown statistic {stat!r}")
    ctiers = tuple(cr.get("tiers", list))
    cr.known("tiers", ctiers, TIERS, "tier")
    cid = cr.get("id", str)
    if cid in seen:
        cr.fail("id", "duplicate check id")
    threshold = cr.get("threshold", (int, float), None)
    column = cr.get("threshold_column", str, None)
    if column is not None and kind != "steps_to_threshold":
        cr.fail("threshold_column", "only a steps_to_threshold check reads its threshold from a column")
    if kind == "steps_to_threshold" and (threshold is None) == (column is None):
        cr.fail("threshold", "a steps_to_threshold check needs a threshold or a threshold_column (one of them)")
    metric, budget = cr.get("metric", str), cr.get("budget", int)
    _check_metric(cr, metric, kind, budget)
    return Check(
        id=cid, kind=kind, arm=arm, task=task, metric=metric, budget=budget, statistic=stat,
        expected=expected, band=band, min_seeds=cr.get("min_seeds", int, 3), required=cr.get("required", bool, True),
        tiers=ctiers, threshold=None if threshold is None else float(threshold), threshold_column=column,
        other_arm=other, note=cr.get("note", str, ""), calibration=_calibration(cr),
    )


def _calibration(r: _Reader) -> tuple[Stream, ...]:
    """``[[...calibration]]``: one table per stream, each with its learned and lr=0 seeds."""
    streams = []
    for i, t in enumerate(r.get("calibration", list, [])):
        sr = _Reader(r.file, t, r._key(f"calibration[{i}]"))
        vals = {}
        for k in ("learned", "lr0"):
            v = sr.get(k, list)
            if len(v) < 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                     for x in v):
                sr.fail(k, f"expected at least 2 finite numbers, got {v!r}")
            vals[k] = tuple(float(x) for x in v)
        source = sr.get("source", str)
        if not source.strip():
            sr.fail("source", "every measured seed needs a source")
        streams.append(Stream(sr.get("stream", str), sr.get("isa", str), vals["learned"], vals["lr0"], source))
    if len({s.name for s in streams}) != len(streams):
        r.fail("calibration", "two streams of one name")
    return tuple(streams)


def _expected(er: _Reader) -> Expected:
    ev = er.get("value", (int, float))
    source = er.get("source", str)
    if not source.strip():
        er.fail("source", "every expected number needs a source")
    per_seed = er.get("per_seed", list, [])
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in per_seed):
        er.fail("per_seed", f"expected a list of numbers, got {per_seed!r}")
    per_censored = er.get("per_seed_censored", list, [])
    if per_censored and (len(per_censored) != len(per_seed) or not all(isinstance(x, bool) for x in per_censored)):
        er.fail("per_seed_censored", f"expected {len(per_seed)} booleans, one per per_seed value")
    borrowed = er.get("borrowed_relative_sd", (int, float), None)
    borrowed_from = er.get("borrowed_from", str, "")
    if borrowed is not None and not (0 < borrowed < 10 and math.isfinite(borrowed)):
        er.fail("borrowed_relative_sd", f"expected a share of the value in (0, 10), got {borrowed!r}")
    if (borrowed is None) != (not borrowed_from.strip()):
        er.fail("borrowed_from", "a borrowed spread and the source it is borrowed from go together")
    if borrowed is not None and (per_seed or er.get("spread", (int, float), None) is not None):
        er.fail("borrowed_relative_sd", "a spread is borrowed only where the paper publishes none")
    return Expected(float(ev), source, er.get("derivation", str, ""), er.get("spread", (int, float), None),
                    er.get("seeds", int, None), tuple(float(x) for x in per_seed), tuple(per_censored),
                    None if borrowed is None else float(borrowed), borrowed_from)


def _band(cr: _Reader, kind: str) -> tuple[float, float] | None:
    band = cr.get("band", list, None)
    if band is not None:
        if len(band) != 2 or not all(isinstance(x, (int, float)) for x in band) or band[0] > band[1]:
            cr.fail("band", f"expected [lo, hi] with lo <= hi, got {band!r}")
        return float(band[0]), float(band[1])
    if kind in ("value", "steps_to_threshold", "ratio", "cost_ratio"):
        cr.fail("band", f"a {kind} check needs a tolerance band [lo, hi]")
    return None


def _check_metric(cr: _Reader, metric: str, kind: str, budget: int) -> None:
    if not reads_frames(metric, kind):
        return
    try:
        first, last = metric_span(metric)
    except ValueError:
        cr.fail("metric", f"expected NAME@FRAMES or NAME@FIRST..LAST in frames, got {metric!r}")
    if last > budget or (first is not None and not 0 <= first <= last):
        cr.fail("metric", f"{metric!r} reads outside 0..budget ({budget}) or ends before it starts")


PAPERS_PATH_ENV = "REPLICATE_PAPERS_PATH"
"""Folders, beyond the repository's, that hold papers (``os.pathsep``-separated): each paper there
is its module NAME.py, protocol NAME.toml, README NAME.md and reference page references/NAME.md,
side by side (``replications`` imports the modules from them as ``replications.NAME``)."""


def paper_dirs() -> list[Path]:
    """The folders ``$REPLICATE_PAPERS_PATH`` names, in its order (none when it is unset)."""
    return [Path(d).resolve() for d in os.environ.get(PAPERS_PATH_ENV, "").split(os.pathsep) if d]


def protocol_path(paper: str) -> Path:
    """protocols/PAPER.toml, else the first paper folder (``paper_dirs``) holding PAPER.toml."""
    for d in [PROTOCOL_DIR, *paper_dirs()]:
        if (d / f"{paper}.toml").is_file():
            return d / f"{paper}.toml"
    return PROTOCOL_DIR / f"{paper}.toml"


def load_paper(paper: str) -> Protocol:
    return load(protocol_path(paper))
