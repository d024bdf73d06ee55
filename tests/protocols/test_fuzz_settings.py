"""A property-based fuzz of the settings surface (issue 30, item 2), with hypothesis.

For every settable key (every ``run`` setting, every field of the paper's agent and env configs,
and a key no config has), boundary values (each end of the declared range and a step past it,
zero, -1, NaN, +-inf, 1e9, 2**63) and random values of every TOML type go through the real CLI
(``replicate PAPER --tier ci --dry-run --set SECTION.KEY=VALUE``). Each either plans (exit 0) or
is refused with exit 2 and one line on stderr; nothing else: no traceback, no other code, no hang.
A small sample of values that plan is then run, a real run at a toy budget, to a finished record
(done.json, every evaluation row in eval.csv) whose returns are finite.

Bounded for CI: a fixed number of examples, no shrinking past a few seconds, an alarm per
example; about half a minute in all on two cores.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import signal
from pathlib import Path

import pytest

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.drqv2 import DrQv2Config
from agents.sac import SACConfig
from envs.dmc import DMCConfig
from harness import settable, sweep
from harness.runner import execute
from protocols import variants
from protocols.settings import RunSettings
from replicate import cli
from replications import PAPERS

EXTRA = ("device", "task")  # given by the runner, not settable


def _fields(cls, section: str) -> list[tuple[str, str, object]]:
    return [(section, f.name, f.metadata.get("range")) for f in dataclasses.fields(cls) if f.name not in EXTRA]


KEYS = {
    "redq": _fields(RunSettings, "run") + _fields(SACConfig, "agent")
    + [("env", "full_observation", None), ("agent", "nosuch", None), ("env", "nosuch", None)],
    "drqv2": _fields(RunSettings, "run") + _fields(DrQv2Config, "agent") + _fields(DMCConfig, "env")
    + [("agent", "nosuch", None)],
}


def toml(v) -> str:
    """The value as ``--set`` reads it (a TOML value; a bare word is a string)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, list):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    return str(v)


def boundary(bounds) -> list:
    out = [0, -1, 1, 0.5, math.nan, math.inf, -math.inf, 1e9, 2**63, -(2**63), 1e300, True, "x", "", [], [1, 2],
           [[0, 1]], [[0, math.nan]]]
    if bounds:
        lo, hi = bounds
        out += [lo, hi, lo - 1, hi + 1, lo - 1e-9, hi * 10 + 1, (lo + hi) / 2]
    return out


def values(bounds):
    return st.one_of(
        st.sampled_from(boundary(bounds)),
        st.integers(min_value=-(2**70), max_value=2**70),
        st.floats(allow_nan=True, allow_infinity=True),
        st.booleans(),
        st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), max_size=6),
        st.lists(st.integers(min_value=-3, max_value=10**6), max_size=3),
    )


def setting(paper: str):
    return st.sampled_from(KEYS[paper]).flatmap(
        lambda k: st.tuples(st.just(k[0]), st.just(k[1]), values(k[2])))


class Hang(Exception):
    pass


@contextlib.contextmanager
def alarm(seconds: int):
    def fire(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def dry_run(paper: str, text: str, out: Path, where=("--tier", "ci")) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), alarm(30):
        code = cli.main([paper, *where, "--dry-run", "--no-estimate", "--seeds", "0", "--out", str(out),
                         "--set", text])
    return code, err.getvalue()


def assert_planned_or_refused(text, code: int, err: str) -> None:
    """The CLI planned (0) or refused with exit 2 and one ``replicate: error:`` line; never a traceback."""
    assert code in (0, 2), (text, code, err)
    assert "Traceback" not in err, (text, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("replicate: error: "), (text, err)


FUZZ = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.mark.parametrize("paper", sorted(KEYS))
def test_every_setting_plans_or_is_refused_with_one_line(paper, tmp_path):
    @FUZZ
    @given(setting(paper))
    def check(kv):
        section, key, value = kv
        text = f"{section}.{key}={toml(value)}"
        code, err = dry_run(paper, text, tmp_path)
        assert_planned_or_refused(text, code, err)

    check()


TARGETS = {
    "droq-driving": ("droq", "nightly", "sac", "racetrack_a1"),
    "lidar": ("lidar", "ci", "random", "toy"),
    "drq": ("drq", "ci", "drq", "cartpole_swingup"),
    "rad": ("rad", "ci", "rad-crop", "cartpole_swingup"),
}
"""The other papers' settings surfaces, each on one run: (paper, tier, arm, task). The keys are
the run's own (``harness.settable``, as ``--show-settings`` lists them), so a field a config
gains is fuzzed without a change here."""


def surface(paper: str, tier: str, arm: str, task: str) -> list[tuple[str, str, object]]:
    """(section, key, declared range) of every key ``--set`` can change on that run, plus a key no
    config has in each section."""
    _, runs = sweep.plan(PAPERS[paper], tier, "/nonexistent", arms=[arm], tasks=[task], seeds=(0,))
    spec = runs[0].spec
    configs = [c for c, _ in settable.configs_of(PAPERS[paper], spec).values()]
    ranges = {}
    for cls in configs:  # lidar: the env table's keys are LidarTrainerConfig fields too
        for f in dataclasses.fields(cls):
            ranges.setdefault(f.name, f.metadata.get("range"))
    keys = [(s.section, s.key, ranges.get(s.key)) for s in settable.settings_of(PAPERS[paper], spec)]
    return keys + [(section, "nosuch", None) for section in ("env", "agent")]


def test_the_other_surfaces_hold_ranged_keys_of_each_section():
    """The fuzz below reaches the env and agent tables of every target, ranged keys among them."""
    for name, target in TARGETS.items():
        keys = surface(*target)
        assert {s for s, _, r in keys if r is not None} >= {"agent", "run"}, name
        assert any(s == "env" for s, k, _ in keys if k != "nosuch"), name
    assert any(k == "max_episode_steps" and r for s, k, r in surface(*TARGETS["droq-driving"]) if s == "env")


FUZZ_OTHER = settings(max_examples=80, deadline=None, derandomize=True, database=None,
                      suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_every_setting_of_the_other_papers_plans_or_is_refused_with_one_line(name, tmp_path):
    paper, tier, arm, task = TARGETS[name]
    keys = surface(paper, tier, arm, task)

    @FUZZ_OTHER
    @given(st.sampled_from(keys).flatmap(lambda k: st.tuples(st.just(k[0]), st.just(k[1]), values(k[2]))))
    def check(kv):
        section, key, value = kv
        text = f"{section}.{key}={toml(value)}"
        code, err = dry_run(paper, text, tmp_path, ["--tier", tier, "--arms", arm, "--tasks", task])
        assert_planned_or_refused(text, code, err)

    check()


def arm_file_text(kv) -> str:
    """An --arm-file holding one change, its value as TOML writes it."""
    section, key, value = kv
    return f'name = "fuzz"\n[{section}]\n{key} = {toml(value) if not isinstance(value, str) else repr(value)}\n'


GARBAGE = ["", "[agent", "name = 1\n", "[nosuch]\nx = 1\n", "[agent]\nlr = \"fast\"\n", "\x00\xff", "[run]\n[run]\n",
           "[agent]\nlr = 1e-3\nlr = 2e-3\n", "x = [\n", "[agent.deep]\nlr = 1\n", "agent = 3\n"]


@settings(max_examples=60, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.sampled_from(KEYS["redq"]).flatmap(
    lambda k: st.tuples(st.just(k[0]), st.just(k[1]), values(k[2]))).map(arm_file_text).map(str.encode),
    st.sampled_from(GARBAGE).map(lambda t: t.encode("latin-1")), st.binary(max_size=40)))
def test_every_arm_file_plans_or_is_refused_with_one_line(data, tmp_path_factory):
    """--arm-file is the other way in (issue 30, items 1-2): a file of any one change, a file that
    is not TOML, not UTF-8 or not an arm's tables, plans or exits 2 with one line, never a traceback."""
    d = tmp_path_factory.mktemp("arm")
    f = d / "arm.toml"
    f.write_bytes(data)
    text = data
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), alarm(30):
        code = cli.main(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--seeds", "0", "--out", str(d),
                         "--arm-file", str(f)])
    err = err.getvalue()
    assert_planned_or_refused(text, code, err)


TOY = {"run": {"seed_frames": 40, "random_steps": 40, "eval_every_frames": 30, "eval_episodes": 1,
               "checkpoint_every_frames": 30, "train_log_every_frames": 30, "replay_size": 1000},
       "agent": {"utd": 1, "batch_size": 8, "hidden": 8, "num_critics": 2}}
"""The toy run the sampled values go on top of: 60 env steps of InvertedPendulum, 20 updates."""


def small(bounds, default):
    """Values that plan and stay cheap for a real run: the low end of the range, the default."""
    lo, hi = bounds
    return st.sampled_from(sorted({x for x in (lo, min(hi, lo + 1), default) if x is not None}, key=str))


REAL = [k for k in _fields(RunSettings, "run") + _fields(SACConfig, "agent") if k[2] is not None]


def run_to_record(paper: str, tier: str, out: Path, budget: int, sets: list[str], refused=(sweep.RunError,),
                  seconds: int = 120, **where) -> tuple[object, dict] | None:
    """The derived arm ``sets`` makes, planned and run for real: (its run, done.json) once it has
    a finished record (ok or diverged, finite final returns when ok), None when ``refused`` at
    plan time with one line, as the CLI prints it."""
    try:
        var = variants.from_cli(PAPERS[paper].protocol(), sets, None)
        _, runs = sweep.plan(PAPERS[paper], tier, str(out), budget=budget, seeds=(0,), variant=var, **where)
    except refused as e:
        assert "\n" not in str(e), (sets[-1], str(e))
        return None
    run = next(r for r in runs if r.spec.derived)
    with alarm(seconds):
        status = execute(run.spec, PAPERS[paper].build_trainer, quiet=True)
    done = json.loads((Path(run.spec.run_dir) / "done.json").read_text())
    assert status == done["status"] and status in ("ok", "diverged"), (sets[-1], done.get("reason"))
    if status == "ok":
        assert math.isfinite(done["final_eval"]["return_mean"]), sets[-1]
    return run, done


@settings(max_examples=4, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(kv=st.sampled_from(REAL).flatmap(lambda k: st.tuples(st.just(k), small(k[2], next(
    f.default for f in dataclasses.fields(RunSettings if k[0] == "run" else SACConfig) if f.name == k[1])))))
def test_a_sample_of_values_that_plan_runs_to_a_finished_record(kv, tmp_path_factory):
    (section, key, _), value = kv
    sets = [f"{s}.{k}={toml(v)}" for s, t in TOY.items() for k, v in t.items() if (s, k) != (section, key)]
    sets.append(f"{section}.{key}={toml(value)}")
    if (ran := run_to_record("redq", "ci", tmp_path_factory.mktemp("run"), 60, sets)) is None:
        return
    run, _ = ran
    rows = (Path(run.spec.run_dir) / "eval.csv").read_text().strip().splitlines()[1:]
    every = RunSettings.of(run.spec.settings).eval_every_frames
    assert len(rows) == len(range(0, 60, every)) + 1, (sets[-1], rows)


TINY = {
    "lidar": (20, {"run": {"eval_every_frames": 10, "eval_episodes": 1, "checkpoint_every_frames": 10},
                   "env": {"val_frames": 10, "train_frames": [10, 20], "n_train_drives": 1}}),
    "droq-driving": (40, {"run": {"eval_every_frames": 20, "eval_episodes": 1, "seed_frames": 20, "random_steps": 20,
                                  "checkpoint_every_frames": 20},
                          "agent": {"batch_size": 8, "hidden": 8}, "env": {"max_episode_steps": 10}}),
}
"""Budget and toy settings of one tiny real run per surface (20 lidar env steps on one 10-20
frame drive; 40 driving steps in 10-step episodes), the sampled value on top."""


def tiny_values(name: str) -> list[tuple[str, str, object]]:
    """(section, key, value) of the surface's ranged env and agent keys: the low end of each range
    and one above it (what plans and stays cheap), but never the value the run has now, which a
    derived arm refuses as a repeat of its base."""
    paper, tier, arm, task = TARGETS[name]
    _, runs = sweep.plan(PAPERS[paper], tier, "/nonexistent", arms=[arm], tasks=[task], seeds=(0,))
    now = {(s.section, s.key): s.value for s in settable.settings_of(PAPERS[paper], runs[0].spec)}
    out = []
    for section, key, bounds in surface(paper, tier, arm, task):
        if section not in ("env", "agent") or bounds is None or key in TINY[name][1].get(section, {}):
            continue
        lo, hi = bounds
        for v in sorted({x for x in (lo, min(hi, lo + 1)) if x is not None and x != now.get((section, key))}, key=str):
            out.append((section, key, v))
    return out


@pytest.mark.parametrize("name", sorted(TINY))
def test_a_sample_of_the_lidar_and_driving_values_runs_to_a_finished_record(name, tmp_path_factory):
    """The fuzz above plans every value of these surfaces; here a few of them run for real (issue
    30, item 2): each ends in a finished record with finite returns, or is refused at plan time
    with one line."""
    paper, tier, arm, task = TARGETS[name]
    budget, toy = TINY[name]
    ran = []

    @settings(max_examples=3, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(st.sampled_from(tiny_values(name)))
    def check(kv):
        section, key, value = kv
        sets = [f"{s}.{k}={toml(v)}" for s, t in toy.items() for k, v in t.items()] + [f"{section}.{key}={toml(value)}"]
        if run_to_record(paper, tier, tmp_path_factory.mktemp("run"), budget, sets, (sweep.RunError, ValueError),
                         180, arms=[arm], tasks=[task]) is not None:
            ran.append(sets[-1])

    check()
    assert ran, "every sampled value was refused: the sample ran nothing"
    print(ran)
