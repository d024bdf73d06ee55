"""Read a sweep's run directories, evaluate the protocol's checks, write report.md/json/rrd.

The CSVs and manifests are the record; this module only reads them, so a report can be
rebuilt at any time (``replicate report DIR``) and never changes a run.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import protocols
from protocols.settings import RunSettings
from harness import locks, provenance
from reports import checks as C
from reports import calibration, figures, records, render, stats, suite, variants, versions
from reports.rrd import write_rrd


@dataclass
class Run:
    arm: str
    task: str
    seed: int
    path: Path
    manifest: dict
    done: dict | None
    evals: list[dict] = field(default_factory=list)
    logged_steps: int = 0
    """The last env step train.csv logged: how far an unfinished run got, evaluated or not."""
    checkpoint: bool = False
    lock: dict | None = None
    """The live holder of the run's lock (pid, host, started), or None."""

    @property
    def status(self) -> str:
        """ok | diverged | failed from done.json; without one, running while a live process holds
        the run's lock, else interrupted (resumable where a checkpoint was kept)."""
        if self.done is not None:
            return self.done.get("status", "failed")
        return "running" if self.lock is not None else "interrupted"

    @property
    def budget(self) -> int:
        return int(self.manifest.get("budget", 0))

    @property
    def reached(self) -> int:
        if self.done is not None:
            return int(self.done.get("env_steps", 0))
        return max(int(self.evals[-1]["env_steps"]) if self.evals else 0, self.logged_steps)

    def state(self) -> str:
        """What the run is, in words: 'interrupted at 549 env steps, checkpoint kept (resume
        continues it)', 'running (pid 41 on host since ...)', 'failed at ...: reason'."""
        where = f"at {self.reached} env steps"
        if self.status == "running":
            return f"running {where} (pid {self.lock.get('pid')} on {self.lock.get('host')} since {self.lock.get('started')})"
        if self.status == "interrupted":
            return f"interrupted {where}, " + ("checkpoint kept (--resume continues it)" if self.checkpoint
                                                else "no checkpoint (--resume starts it over)")
        reason = (self.done or {}).get("reason", "")
        return f"{self.status} {where}" + (f": {reason}" if reason else "")

    def curve(self, column: str = "return_mean") -> list[tuple[float, float]]:
        return [(float(r["env_steps"]), float(r.get(column) or "nan")) for r in self.evals]


def read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return [r for r in csv.DictReader(f) if r.get("env_steps")]


def _last_logged(d: Path) -> int:
    """The last env_steps train.csv logged (0 when none): read from its tail, as a long run's
    log is long."""
    path = d / "train.csv"
    try:
        with path.open("rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 4096))
            tail = f.read().decode("utf-8", "replace").splitlines()
        with path.open() as f:
            header = f.readline().strip().split(",")
    except OSError:
        return 0
    if "env_steps" not in header:
        return 0
    col = header.index("env_steps")
    for line in reversed(tail[1:] if len(tail) > 1 else []):
        cells = line.split(",")
        if len(cells) == len(header):
            try:
                return int(float(cells[col]))
            except ValueError:
                continue
    return 0


def collect(tier_dir: Path) -> list[Run]:
    runs = []
    for d in records.run_dirs(tier_dir):
        m, done, evals = records.read_run(d)
        unfinished = done is None
        runs.append(Run(m["arm"], m["task"], int(m["seed"]), d, m, done, evals,
                        _last_logged(d) if unfinished else 0, (d / "checkpoint.pt").exists(),
                        locks.holder(d) if unfinished else None))
    return runs


def sweep_dirs(root: Path) -> list[Path]:
    """PAPER/TIER directories under ``root`` (which may itself be a tier or paper directory)."""
    found = {m.parents[3] for m in root.glob("**/seed_*/manifest.json")}
    return sorted(found)


# ------------------------------------------------------------------- what the sweep asked for
SWEEP_RECORD = "sweep.json"


def record_request(tier_dir: Path, arms, tasks, seeds, budget: int) -> None:
    """Append what one ``replicate PAPER`` invocation asked for to TIER/sweep.json, so the report
    can name the seeds that never produced a run (a sweep that stopped early, a lost node)."""
    path = tier_dir / SWEEP_RECORD
    requests = read_requests(tier_dir)
    requests.append({"arms": sorted(arms), "tasks": sorted(tasks), "seeds": sorted(int(s) for s in seeds),
                     "budget": int(budget), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    tier_dir.mkdir(parents=True, exist_ok=True)
    records.write_text_atomic(path, json.dumps({"requests": requests}, indent=1) + "\n")


def read_requests(tier_dir: Path) -> list[dict]:
    try:
        data = json.loads((tier_dir / SWEEP_RECORD).read_text())
        return [r for r in data.get("requests", []) if isinstance(r, dict)]
    except (OSError, ValueError, AttributeError):
        return []


def asked_seeds(tier_dir: Path, proto: protocols.Protocol, tier: str, runs: list[Run]) -> dict[tuple[str, str], tuple[int, ...]]:
    """(arm, task) -> the seeds a check there must read: those the sweep's requests named (the
    tier's own seeds where no request covers the pair), plus any seed that has a run."""
    out: dict[tuple[str, str], set[int]] = defaultdict(set)
    for req in read_requests(tier_dir):
        for arm in req.get("arms", []):
            for task in req.get("tasks", []):
                out[(arm, task)].update(int(s) for s in req.get("seeds", []))
    tier_seeds = set(proto.tiers[tier].seeds) if tier in proto.tiers else set()
    for r in runs:
        if (r.arm, r.task) not in out:
            out[(r.arm, r.task)] = set(tier_seeds)
    for r in runs:
        out[(r.arm, r.task)].add(r.seed)
    return {k: tuple(sorted(v)) for k, v in out.items()}


# ------------------------------------------------------------------- per-check samples
def _value_at(run: Run, frames: int, eval_every: int, column: str = "return_mean",
              start: int | None = None) -> float | None:
    """``column`` (the return) at the evaluation nearest ``frames`` (within half an interval), as
    the curves' recipe does, or its mean over the evaluations from ``start`` to ``frames``; None
    when the run has not got there or did not log the column."""
    if run.reached < frames or not run.evals:
        return None
    if start is not None:
        vals = [float(r[column]) for r in run.evals if start <= float(r["env_steps"]) <= frames and r.get(column)]
        return float(np.mean(vals)) if vals else None
    best = min(run.evals, key=lambda r: (abs(float(r["env_steps"]) - frames), float(r["env_steps"])))
    if abs(float(best["env_steps"]) - frames) > max(eval_every // 2, 1) or not best.get(column):
        return None
    return float(best[column])


def _carried(run: Run, frames: int, column: str = "return_mean", start: int | None = None) -> float | None:
    """A diverged run's value: its evaluations up to ``frames`` (the window's mean for a window
    metric), else its last finite evaluation before them, carried forward."""
    rows = [(float(r["env_steps"]), _float(r.get(column))) for r in run.evals]
    rows = [(f, v) for f, v in rows if f <= frames and math.isfinite(v)]
    if not rows:
        return None
    if start is not None:
        window = [v for f, v in rows if f >= start]
        if window:
            return float(np.mean(window))
    return rows[-1][1]


def _float(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _first_crossing(run: Run, threshold, budget: int) -> tuple[float, bool]:
    """(env steps of ``run``'s first evaluation at or above ``threshold``, censored), within the
    smaller of the check's budget and what the run reached."""
    curve = run.curve()
    return stats.steps_to_threshold([e for e, _ in curve], [v for _, v in curve], threshold, min(run.reached, budget))


def _metric_column(check: protocols.Check) -> str:
    """The eval.csv column a value, at_least or ordering check reads: ``return@100k`` reads
    return_mean, ``corner_fraction@20000`` (any other NAME@FRAMES) reads NAME."""
    name = check.metric.split("@", 1)[0]
    return "return_mean" if name == "return" else name


def _metric_span(check: protocols.Check) -> tuple[int | None, int]:
    """(start, frames) a metric reads: ``return@100k`` is (None, 100k), one evaluation;
    ``return@80000..100000`` is (80k, 100k), the mean of the evaluations from 80k to 100k frames,
    a steadier read of a noisy curve. Other metrics read at the check's budget."""
    if protocols.reads_frames(check.metric, check.kind):
        return protocols.metric_span(check.metric)
    return None, check.budget


def reference(e: protocols.Expected) -> C.Reference:
    """The paper's side of a check: its seeds where published, else its mean, sd and seed count."""
    return C.Reference(e.value, e.spread, e.seeds, e.per_seed, e.per_seed_censored)


def _read_arm(runs: list[Run], arm: str, task: str, asked: tuple[int, ...], needed: int,
              read: Callable[[Run, bool], object]) -> tuple[list, C.SeedAccount]:
    """The values of every asked seed of (arm, task) and what became of the others. ``read(run,
    diverged)`` gives a run's value (None: it has none); ``needed``: frames a finished run must
    have reached to count."""
    by_seed = {r.seed: r for r in runs if r.arm == arm and r.task == task}
    values, diverged, failed, missing, unfinished = [], [], [], [], []
    for s in asked:
        r = by_seed.get(s)
        if r is None:
            missing.append(s)
        elif r.status == "failed":
            failed.append(s)
        elif r.status == "diverged":
            diverged.append(s)
            v = read(r, True)
            if v is not None:
                values.append(v)
        elif r.status == "ok" and r.reached >= needed:
            v = read(r, False)
            if v is None:
                unfinished.append(s)
            else:
                values.append(v)
        else:
            unfinished.append(s)
    return values, C.SeedAccount(tuple(asked), tuple(diverged), tuple(failed), tuple(missing), tuple(unfinished))


def _value_reader(check: protocols.Check, eval_every: int) -> Callable[[Run, bool], float | None]:
    """How a value, at_least or ordering check reads one run: at its frames, or a diverged run's
    value carried from its last finite evaluation."""
    start, frames = _metric_span(check)
    col = _metric_column(check)

    def read(r: Run, diverged: bool):
        return _carried(r, frames, col, start) if diverged else _value_at(r, frames, eval_every, col, start)

    return read


def _eval_every(rs: list[Run]) -> int:
    return RunSettings.of(rs[0].manifest["settings"]).eval_every_frames if rs else RunSettings.eval_every_frames


def value_samples(check: protocols.Check, runs: list[Run], asked: dict[tuple[str, str], tuple[int, ...]]
                  ) -> tuple[list, C.SeedAccount]:
    """The values a value check reads, and its seed account: the suite verdict reads the same."""
    rs = [r for r in runs if r.arm == check.arm and r.task == check.task]
    read = _value_reader(check, _eval_every(rs))
    return _read_arm(runs, check.arm, check.task, asked.get((check.arm, check.task), ()), _metric_span(check)[1], read)


def evaluate_check(check: protocols.Check, runs: list[Run], asked: dict[tuple[str, str], tuple[int, ...]],
                   seed: int = 0) -> C.CheckResult:
    rs = [r for r in runs if r.arm == check.arm and r.task == check.task]
    eval_every = _eval_every(rs)
    frames = _metric_span(check)[1]
    seeds_a = asked.get((check.arm, check.task), ())
    seeds_b = asked.get((check.other_arm, check.task), ()) if check.other_arm else ()
    if check.kind in ("value", "at_least", "ordering") or (check.kind == "ratio" and check.threshold is None):
        read = _value_reader(check, eval_every)
        a, acc_a = _read_arm(runs, check.arm, check.task, seeds_a, frames, read)
        if check.kind == "value":
            return C.value_check(a, reference(check.expected), check.band, check.statistic, check.min_seeds, acc_a)
        if check.kind == "at_least":
            thr = check.threshold if check.threshold is not None else check.expected.value
            return C.at_least_check(a, thr, check.statistic, check.min_seeds, acc_a)
        b, acc_b = _read_arm(runs, check.other_arm, check.task, seeds_b, frames, read)
        if check.kind == "ordering":
            return C.ordering_check(a, b, (check.arm, check.other_arm), check.min_seeds, acc_a, acc_b, seed)
        return C.ratio_check(a, b, check.expected.value, check.band, (check.arm, check.other_arm),
                             check.min_seeds, acc_a, acc_b)
    if check.kind == "cost_ratio":
        def wall(r: Run, diverged: bool):
            return None if diverged else _float((r.done or {}).get("wall_s"))

        a, acc_a = _read_arm(runs, check.arm, check.task, seeds_a, check.budget, wall)
        b, acc_b = _read_arm(runs, check.other_arm, check.task, seeds_b, check.budget, wall)
        return C.ratio_check(a, b, check.expected.value, check.band, (check.arm, check.other_arm),
                             check.min_seeds, acc_a, acc_b)
    col = check.threshold_column
    if col and any(col not in e for r in rs for e in r.evals):
        reason = f"eval.csv has no {col!r} column to read the threshold from"
        return C.CheckResult(C.INCONCLUSIVE, reason, math.nan, (math.nan, math.nan), 0)

    def crossing(r: Run, diverged: bool):
        thr = check.threshold if col is None else [v for _, v in r.curve(col)]
        t, censored = _first_crossing(r, thr, check.budget)
        return (t, censored) if not (diverged and censored) else (float(check.budget), True)

    # A finished run is read whatever its budget: one that stopped short of the check's budget
    # without crossing is censored where it stopped (the arms of a ratio run to their own budgets).
    a, acc_a = _read_arm(runs, check.arm, check.task, seeds_a, 0, crossing)
    if check.kind == "steps_to_threshold":
        return C.steps_to_threshold_check([t for t, _ in a], [c for _, c in a], reference(check.expected),
                                          check.band, check.budget, check.min_seeds, acc_a, check.statistic)
    b, acc_b = _read_arm(runs, check.other_arm, check.task, seeds_b, 0, crossing)
    return C.steps_ratio_check(a, b, check.expected.value, check.band, check.threshold,
                               (check.arm, check.other_arm), check.min_seeds, acc_a, acc_b)


def _row(check: protocols.Check, res: C.CheckResult) -> dict:
    """One report.json check row: the contract's fields, plus how it was judged and its seeds."""
    accounts = [a.as_dict() for a in res.accounts]
    first = accounts[0] if accounts else {"asked": 0, "diverged": [], "failed": [], "missing": [], "unfinished": []}
    diff = res.difference
    return {
        "id": check.id, "kind": check.kind, "arm": check.arm, "task": check.task, "metric": check.metric,
        "budget": check.budget,
        "expected": {"value": check.expected.value, "spread": check.expected.spread,
                     "seeds": check.expected.seeds, "source": check.expected.source,
                     "derivation": check.expected.derivation, "per_seed": len(check.expected.per_seed) or None},
        "band": list(check.band) if check.band else None,
        "threshold": check.threshold, "threshold_column": check.threshold_column,
        "other_arm": check.other_arm, "statistic": check.statistic,
        "observed": {"value": _num(res.value), "ci95": [_num(res.ci95[0]), _num(res.ci95[1])],
                     "display": C.display(res, check.budget if check.kind == "steps_to_threshold" else None),
                     "seeds": res.seeds, "failed": res.n_failed, "asked": first["asked"],
                     "diverged": first["diverged"], "failed_seeds": first["failed"], "missing": first["missing"],
                     "unfinished": first["unfinished"], "other_arm_seeds": accounts[1] if len(accounts) > 1 else None,
                     "interval": res.interval, "censored": res.censored,
                     "difference": None if diff is None else {"value": _num(diff[0]), "ci95": [_num(diff[1]), _num(diff[2])]},
                     "p_value": res.p_value},
        "judged": res.judged, "verdict": res.verdict, "required": check.required, "reason": res.reason,
        "more_seeds_needed": res.more_seeds_needed,
    }


def _asked_n(res: C.CheckResult) -> int:
    """The seeds a check asked for (its first arm's): the count its power is stated at."""
    return len(res.accounts[0].asked) if res.accounts else res.seeds


# ------------------------------------------------------------------------- the report
def build(tier_dir: Path, runs: list[Run] | None = None) -> dict:
    """report.json's content from the run directories under ``tier_dir`` (``runs``: read already)."""
    runs = collect(tier_dir) if runs is None else runs
    if not runs:
        raise FileNotFoundError(f"no runs under {tier_dir}")
    paper, tier = runs[0].manifest["paper"], runs[0].manifest["tier"]
    proto = protocols.load_paper(paper)
    asked = asked_seeds(tier_dir, proto, tier, runs)
    pairs = set(asked)
    sweep_budget = max([r.budget for r in runs] + [int(q.get("budget", 0)) for q in read_requests(tier_dir)])
    rows, skipped = [], 0
    gate = (proto.synthetic_gate.check(paper),) if proto.synthetic_gate else ()  # its runs: replicate.pixel_gate
    for check in proto.checks + gate:
        if tier not in check.tiers or (check.arm, check.task) not in pairs:
            continue
        if check.other_arm and (check.other_arm, check.task) not in pairs:
            continue
        if check.budget > sweep_budget:
            skipped += 1
            continue
        res = evaluate_check(check, runs, asked)
        ops = calibration.operating(check, _asked_n(res))
        if check.kind in ("value", "steps_to_threshold"):
            n = _asked_n(res)
            res = C.withhold_underpowered(res, ops["power"], n, calibration.POWER_GOAL,
                                          lambda: calibration.seeds_for_goal(check, n))
        rows.append({**_row(check, res), "operating": ops})
    statuses = defaultdict(int)
    for r in runs:
        statuses[r.status] += 1
    present = {(r.arm, r.task, r.seed) for r in runs}
    missing = [{"arm": arm, "task": task, "seed": s} for (arm, task), seeds in sorted(asked.items())
               for s in seeds if (arm, task, s) not in present]
    manifest0 = runs[0].manifest
    agg = aggregate(runs, rows)
    suite_rows = suites(proto, tier, runs, asked, sweep_budget)
    return {
        "paper": paper, "tier": tier, "title": proto.title, "citation": proto.citation,
        "generated": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "commit": provenance.git_commit(),
        "run_commits": sorted({r.manifest.get("git_commit", "unknown") for r in runs}),
        "protocol_sha256": proto.sha256, "band_rule": proto.band_rule, "verdict_rule": VERDICT_RULE,
        "substitutions": list(proto.substitutions),
        "substitutions_in_sweep": proto.substitutions_for({r.task for r in runs}), "budget": sweep_budget,
        "action_repeat": sorted({int(r.manifest.get("action_repeat", 1)) for r in runs}),
        "device": manifest0.get("device_name", manifest0.get("device")), "machine": manifest0.get("machine"),
        "runs": {"total": len(runs), **statuses, "missing": len(missing)},
        "run_list": [{"arm": r.arm, "task": r.task, "seed": r.seed, "status": r.status,
                      "env_steps": r.reached, "wall_s": (r.done or {}).get("wall_s"),
                      "reason": (r.done or {}).get("reason", ""), "checkpoint": r.checkpoint,
                      "state": r.state()} for r in runs],
        "missing_runs": missing,
        "checks_skipped_budget": skipped,
        "q_bias": _q_bias(runs),
        "costs": _costs(runs),
        "aggregate": agg,
        "aggregate_note": "" if agg else AGGREGATE_NONE,
        "suite": suite_rows,
        "suite_rule": SUITE_RULE if suite_rows else "",
        "summary": _summary(rows),
        "checks": rows,
        "version_mix": versions.mixed(runs),
        "variants": variants.compare(runs, proto),
        "videos": _videos(runs, tier_dir),
    }


def _videos(runs: list[Run], tier_dir: Path) -> list[dict]:
    """Each recorded run's last evaluation video (``--video``), its path relative to the tier directory."""
    from harness import video

    out = []
    for r in runs:
        clips = video.videos(r.path)
        if clips:
            frames, path = clips[-1]
            out.append({"arm": r.arm, "task": r.task, "seed": r.seed, "env_steps": frames,
                        "path": path.relative_to(tier_dir).as_posix(), "bytes": path.stat().st_size,
                        "evaluations_recorded": len(clips)})
    return out


SUITE_RULE = (f"per task P(our seed beats the paper's), ties 1/2, averaged over the tasks with a Hanley-McNeil "
              f"standard error; replicated when its {suite.CONFIDENCE:.0%} interval lies inside 0.5 +- {suite.MARGIN:g} "
              f"and neither guard fires (consistency of the tasks' differences against redraws of the paper's "
              f"seeds, and per-task Welch-Hsu with Holm, each at {suite.GUARD_ALPHA:.1%}); not replicated when it "
              "lies wholly outside or a guard fires; inconclusive otherwise, or when a task's seeds cannot all be "
              "read (docs/DESIGN.md, Suite verdicts)")


def suite_checks(proto: protocols.Protocol, tier: str) -> dict[tuple[str, str], list[protocols.Check]]:
    """(arm, budget label) -> the tier's value checks whose expected has the paper's per-seed
    values, one per task: the checks a suite verdict reads. The label is the check id's metric
    part after '@' ('100k', 'final'), so each task's final budget forms one suite."""
    t = proto.tiers.get(tier)
    groups: dict[tuple[str, str], list[protocols.Check]] = defaultdict(list)
    if t is None:
        return {}
    last: dict[tuple[str, str], protocols.Check] = {}
    for c in proto.checks:
        if (c.kind == "value" and len(c.expected.per_seed) >= 2 and tier in c.tiers and c.arm in t.arms
                and c.task in t.tasks and c.band):
            groups[(c.arm, c.id.rsplit("@", 1)[-1])].append(c)
            if (c.arm, c.task) not in last or c.budget > last[(c.arm, c.task)].budget:
                last[(c.arm, c.task)] = c
    for (arm, label), checks in list(groups.items()):
        if label == "final":  # a task whose last frame is a round budget (walker_walk: 1M) has no @final
            have = {c.task for c in checks}
            checks += [c for (a, task), c in sorted(last.items()) if a == arm and task not in have]
            checks.sort(key=lambda c: c.task)
    return dict(groups)


def suites(proto: protocols.Protocol, tier: str, runs: list[Run], asked: dict[tuple[str, str], tuple[int, ...]],
           sweep_budget: int) -> list[dict]:
    """report.json's ``suite``: one row per arm and budget the sweep reached on some task. A task
    without a run, or short of the budget, is read as such and makes the row inconclusive."""
    out = []
    for (arm, label), checks in suite_checks(proto, tier).items():
        if all(c.budget > sweep_budget for c in checks):
            continue
        tasks = []
        for c in checks:
            paper = np.asarray(c.expected.per_seed, dtype=float)
            if (c.arm, c.task) not in asked:
                tasks.append(suite.TaskData(c.task, c.id, np.array([]), paper, c.band, None, c.budget))
                continue
            values, account = value_samples(c, runs, asked)
            x = np.asarray(values, dtype=float)
            tasks.append(suite.TaskData(c.task, c.id, x[np.isfinite(x)], paper, c.band, account, c.budget,
                                        int((~np.isfinite(x)).sum())))
        out.append(suite.verdict(arm, label, tasks))
    return out


SUITE_POWER_GOALS = (0.80, 0.95)
"""What a plan's suite figures are read against: the issue's goals at 5 seeds and at the paper tier's."""


def planned_suites(proto: protocols.Protocol, tier: str, plan: dict[tuple[str, str], tuple[int, int]]) -> list[dict]:
    """For a plan (``plan``: (arm, task) -> (seeds, budget) planned): each suite verdict its
    report will read, with P(replicated) for a method at the paper's value at the planned seeds,
    and, where that falls short of SUITE_POWER_GOALS, the seeds a task that reach them. A suite
    with a task not planned, or not to its budget, is named as one that will read inconclusive."""
    out = []
    for (arm, label), checks in suite_checks(proto, tier).items():
        reached = [c for c in checks if (arm, c.task) in plan and plan[(arm, c.task)][1] >= c.budget]
        if not reached:
            continue
        papers = [np.asarray(c.expected.per_seed, float) for c in checks]
        bands = [c.band for c in checks]
        row = {"arm": arm, "budget": label, "tasks": len(checks), "seeds": None, "power": None, "seeds_for": {},
               "missing": sorted({c.task for c in checks} - {c.task for c in reached})}
        n = min(plan[(arm, c.task)][0] for c in reached)
        if not row["missing"]:
            row.update(seeds=n, power=suite.power(papers, bands, n) if n >= 2 else 0.0)
        row["seeds_for"] = {g: suite.seeds_for_power(papers, bands, g, above=n if row["power"] is not None else 1)
                            for g in SUITE_POWER_GOALS if row["power"] is None or row["power"] < g}
        out.append(row)
    return out


def planned_suite_lines(rows: list[dict]) -> list[str]:
    """The plan's lines for planned_suites()."""
    if not rows:
        return []
    lines = ["suite verdicts this sweep's report will read: P(replicated) for a method at the paper's value "
             f"(both sides drawn per task from the paper's mean and sd, {suite.PLAN_REPS} simulated sweeps):"]
    for r in rows:
        need = "; ".join(f"{g:.2f} from {n} seeds a task" if n else f"{g:.2f} not by 30 seeds a task"
                         for g, n in r["seeds_for"].items())
        head = f"  {r['arm']} @{r['budget']} on {r['tasks']} tasks"
        if r["missing"]:
            lines.append(f"{head}: will read inconclusive, {len(r['missing'])} task(s) not planned to this budget "
                         f"({', '.join(r['missing'][:4])}{' ...' if len(r['missing']) > 4 else ''}); {need}")
        else:
            lines.append(f"{head}: {r['power']:.2f} at {r['seeds']} seeds a task" + (f"; {need}" if need else ""))
    return lines


def summary_line(report: dict, where: str, sweep: str | None = None) -> str:
    """The command's last line: the checks' count, then each suite verdict. ``sweep``: 'PAPER/TIER'
    (default: the report's own)."""
    s = report["summary"]
    sweep = sweep or f"{report['paper']}/{report['tier']}"
    text = (f"{sweep}: {s['replicated']} replicated, {s['not_replicated']} not "
            f"replicated, {s['inconclusive']} inconclusive of {s['checks']} checks" if s["checks"] else
            f"{sweep}: no check applies to these runs")
    if report.get("suite"):
        text += "; suite: " + "; ".join(suite.line(r) for r in report["suite"])
    return f"{text}; {where}"


VERDICT_RULE = ("equivalence: replicated only when the whole 95% interval lies inside the band (at or above an "
                "at-least threshold), not replicated only when it lies wholly outside, inconclusive otherwise; "
                "against the paper's seeds the interval is for ours minus theirs (docs/DESIGN.md, Verdicts)")


def _q_bias(runs: list[Run]) -> list[dict]:
    """REDQ's normalized Q bias at each (arm, task)'s last evaluation, over its finished seeds, where
    the runs logged it (eval.csv q_bias_mean)."""
    groups = defaultdict(list)
    for r in runs:
        last = r.evals[-1] if r.evals else {}
        if r.status == "ok" and last.get("q_bias_mean") not in (None, ""):
            groups[(r.arm, r.task)].append((float(last["env_steps"]), float(last["q_bias_mean"])))
    return [{"arm": arm, "task": task, "env_steps": min(e for e, _ in v), "seeds": len(v),
             "mean": float(np.mean([b for _, b in v])), "std": float(np.std([b for _, b in v]))}
            for (arm, task), v in sorted(groups.items())]


COST_FIGURES = ("wall_s", "collect_s", "update_s", "updates_per_s", "parameters", "peak_rss_bytes")


def _costs(runs: list[Run]) -> list[dict]:
    """Mean cost figures per (task, arm) over finished runs: wall time always; its split into
    collection and updates, parameters and peak memory where done.json has them (trainers that
    add ``final_figures``). ``not_recorded`` says, per figure no run recorded, why."""
    groups: dict = defaultdict(list)
    for r in runs:
        d = r.done or {}
        if r.status != "ok":
            continue
        cost = d.get("cost") or {}
        params = d.get("parameters")
        update_s = cost.get("update_s")
        ups = cost.get("updates_per_s")
        if ups is None and update_s and d.get("updates") is not None:
            ups = d["updates"] / update_s
        groups[(r.task, r.arm)].append({
            "wall_s": d.get("wall_s"), "collect_s": cost.get("collect_s"), "update_s": update_s,
            "updates_per_s": ups, "parameters": params.get("total") if isinstance(params, dict) else params,
            "peak_rss_bytes": d.get("peak_rss_bytes"), "commit": r.manifest.get("git_commit", "unknown"),
        })
    out = []
    for (task, arm), rows in sorted(groups.items()):
        mean, why = {}, {}
        for k in COST_FIGURES:
            vals = [float(x[k]) for x in rows if x[k] is not None]
            mean[k] = float(np.mean(vals)) if vals else None
            if not vals:
                commits = ", ".join(sorted({x["commit"] for x in rows}))
                why[k] = (f"not in done.json of these runs (made at {commits}): their trainer did not record it; "
                          "a run made with the current trainers does" if k in ("parameters", "peak_rss_bytes", "collect_s",
                                                                              "update_s", "updates_per_s")
                          else "not in done.json of these runs")
        out.append({"task": task, "arm": arm, "seeds": len(rows), **mean, "not_recorded": why})
    return out


AGGREGATE_NONE = ("no value check with a positive paper value at a budget this sweep reached (at-least gates, "
                  "orderings and steps-to-threshold checks have no score to normalize)")
PROFILE_TAUS = 41


def _normalized_scores(runs: list[Run], rows: list[dict]) -> dict[str, dict[str, np.ndarray]]:
    """arm -> {task@frames: each counted seed's return / the paper's value there}: finished seeds
    at the check's evaluation, diverged ones at their last finite value (as the checks count them)."""
    by_arm: dict = defaultdict(dict)
    for row in rows:
        value = row["expected"]["value"]
        if row["kind"] != "value" or not row["metric"].startswith("return@") or not value or value <= 0:
            continue
        start, frames = protocols.metric_span(row["metric"])
        vals = []
        for r in runs:
            if r.arm != row["arm"] or r.task != row["task"] or r.status not in ("ok", "diverged"):
                continue
            eval_every = int(r.manifest["settings"]["run"].get("eval_every_frames", 10_000))
            v = _carried(r, frames, start=start) if r.status == "diverged" else _value_at(r, frames, eval_every, start=start)
            if v is not None:
                vals.append(v / value)
        if vals:
            by_arm[row["arm"]][f"{row['task']}@{frames}"] = np.array(vals)
    return by_arm


def aggregate(runs: list[Run], rows: list[dict]) -> dict:
    """Across tasks, per arm: rliable's IQM, mean and optimality gap (stratified bootstrap over
    seeds within task/budget cells) and performance profile of scores normalized by the paper's
    value at the same budget (1.0 = the paper's number), from the value checks this sweep
    reached. A summary; the per-task checks decide."""
    out = {}
    for arm, scores in sorted(_normalized_scores(runs, rows).items()):
        iqm = stats.bootstrap_ci(scores, "iqm", 5_000, 0.95, 0)
        mean = stats.bootstrap_ci(scores, "mean", 5_000, 0.95, 0)
        gap = stats.bootstrap_ci(scores, stats.optimality_gap, 5_000, 0.95, 0)
        top = max(2.0, float(np.ceil(max(float(v.max()) for v in scores.values()))))
        taus = np.linspace(0.0, top, PROFILE_TAUS)
        frac, lo, hi = stats.performance_profile(scores, taus, 2_000, 0.95, 0)
        out[arm] = {"normalized_iqm": _num(iqm[0]), "ci95": [_num(iqm[1]), _num(iqm[2])], "tasks": len(scores),
                    "runs": int(sum(v.size for v in scores.values())),
                    "normalization": "score / the paper's value at the same budget",
                    "iqm": [_num(v) for v in iqm], "mean": [_num(v) for v in mean],
                    "optimality_gap": [_num(v) for v in gap],
                    "profile": {"tau": [float(t) for t in taus], "fraction": [float(v) for v in frac],
                                "lo": [float(v) for v in lo], "hi": [float(v) for v in hi]}}
    return out


def _num(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _summary(rows: list[dict]) -> dict:
    out = {"checks": len(rows)}
    for v in ("replicated", "not_replicated", "inconclusive"):
        out[v] = sum(r["verdict"] == v for r in rows)
    out["required_failed"] = sum(r["required"] and r["verdict"] == "not_replicated" for r in rows)
    return out


def failed(report: dict) -> bool:
    """DESIGN.md exit 1: a required check did not hold, or a run failed."""
    return report["summary"]["required_failed"] > 0 or report["runs"].get("failed", 0) > 0


def write(tier_dir: Path, report: dict | None = None) -> dict:
    """report.json, report_svg/ (one chart per task, the aggregate figures), report.md,
    report.html and report.rrd, all rebuilt from the run directories."""
    runs = collect(tier_dir)  # read once: the verdicts and the charts see the same records
    report = report or build(tier_dir, runs)
    records.write_text_atomic(tier_dir / "report.json", json.dumps(report, indent=2) + "\n")
    charts = figures.task_charts(report, runs)
    names = figures.write_svgs(tier_dir / "report_svg", report, charts)
    for stale in (tier_dir / "report_svg").glob("*.svg"):  # charts of an earlier layout or sweep
        if stale.name not in names.values():
            stale.unlink()
    svgs = {n: (tier_dir / "report_svg" / n).read_text() for n in names.values()}
    clips = report.get("videos", [])
    write_rrd(tier_dir / "report.rrd", charts,
              videos=[(v["task"], v["arm"], v["seed"], tier_dir / v["path"]) for v in clips])
    records.write_text_atomic(tier_dir / "report.md", render.to_md(report, names))
    records.write_text_atomic(tier_dir / "report.html", render.to_html(report, names, svgs, _inline_videos(tier_dir, clips)))
    return report


def _inline_videos(tier_dir: Path, clips: list[dict]) -> dict[str, bytes]:
    """The videos report.html carries inline (path -> MP4 bytes), in report order, each at most
    render.VIDEO_INLINE_BYTES and all together at most render.VIDEO_INLINE_TOTAL; the rest are linked."""
    out, total = {}, 0
    for v in clips:
        if v["bytes"] <= render.VIDEO_INLINE_BYTES and total + v["bytes"] <= render.VIDEO_INLINE_TOTAL:
            try:
                out[v["path"]] = (tier_dir / v["path"]).read_bytes()
            except OSError:
                continue
            total += v["bytes"]
    return out


def render_md(report: dict, charts: dict[str, str]) -> str:
    """report.md: reports/render.py's sections (``charts``: task -> chart file under report_svg/)."""
    return render.to_md(report, charts)
