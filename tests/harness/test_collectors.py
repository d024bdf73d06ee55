"""Parallel collectors: exactly-once delivery, clean shutdown, crash surfacing, UTD schedule.

The toy env and stand-in agent live at module level so that spawned collectors can import them.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import multiprocessing as mp
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import psutil
import pytest

from harness.collectors import (CollectorConfig, CollectorError, CollectorPool, ParallelCollectorTrainer,
                                     SequenceChecker, utd_at, validate_schedule)

MAIN = Path(__file__).resolve().parents[2]


class CounterEnv(gym.Env):
    """obs = [steps taken by this env since construction, steps in the episode]: ground truth for
    exactly-once checks. Episodes end by termination after 5 steps or truncation after 7."""

    action_repeat = 1

    def __init__(self, seed: int, fail_after: int | None = None) -> None:
        self.observation_space = gym.spaces.Box(-1e9, 1e9, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.total, self.t, self.fail_after = 0, 0, fail_after
        self.terminal_at = 5 + seed % 3  # 5..7, so episodes end both ways

    def _obs(self) -> np.ndarray:
        return np.array([self.total, self.t], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        if self.fail_after is not None and self.total >= self.fail_after:
            raise RuntimeError("boom: simulator lost")
        self.total += 1
        self.t += 1
        terminated = self.t >= self.terminal_at and self.terminal_at < 7
        truncated = self.t >= 7 and not terminated
        return self._obs(), float(action[0]), terminated, truncated, {}


def make_counter(seed: int, fail_after: int | None = None) -> CounterEnv:
    return CounterEnv(seed, fail_after)


class TinyAgent:
    """Stand-in learner and collector policy: acts with one weight, counts update() calls.
    numpy only, so that the toy collectors start without importing torch."""

    def __init__(self, cid: int = 0, fail_on_update: bool = False) -> None:
        self.w = np.zeros(1)
        self.calls = 0
        self.fail_on_update = fail_on_update

    def act(self, obs, agent_steps, eval_mode):
        return np.full(1, self.w[0], dtype=np.float32)

    def update(self, sampler, agent_steps):
        if self.fail_on_update:
            raise RuntimeError("learner bug")
        batch = sampler.sample(8)
        assert batch.obs.shape == (8, 2) and batch.discount.shape == (8, 1)
        self.calls += 1
        self.w[:] = 0.5
        return {"critic_loss": 0.0}

    def state_dict(self):
        return {"w": self.w.copy(), "calls": self.calls}

    def load_state_dict(self, state):
        self.w[:] = state["w"]
        self.calls = int(state["calls"])


def children() -> list[psutil.Process]:
    """Live children of this process, minus multiprocessing's resource tracker."""
    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(p.cmdline()):
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def assert_no_children() -> None:
    assert mp.active_children() == []
    assert children() == []


def trainer(a: int = 3, agent: TinyAgent | None = None, fail_after: int | None = None, **cfg) -> ParallelCollectorTrainer:
    cfg = {"num_collectors": a, "warmup_steps": 12, "replay_capacity": 600, "eval_episodes": 2, **cfg}
    return ParallelCollectorTrainer(agent or TinyAgent(), functools.partial(make_counter, fail_after=fail_after),
                                    TinyAgent, CollectorConfig(**cfg), seed=3)


# ----------------------------------------------------------------------------------------------


def test_utd_schedule_values_and_validation():
    sched = [(0, 20), (5000, 5), (50_000, 1)]
    assert [utd_at(s, sched) for s in (0, 4999, 5000, 49_999, 50_000, 10**7)] == [20, 20, 5, 5, 1, 1]
    for bad in ([], [(10, 1)], [(0, 2), (0, 1)], [(0, 2), (5, -1)]):
        with pytest.raises(ValueError):
            validate_schedule(bad)


def test_sequence_checker_flags_gaps_and_duplicates():
    c = SequenceChecker(2)
    for seq in range(3):
        c.check(0, seq)
    with pytest.raises(CollectorError, match="duplicate"):
        c.check(0, 1)
    with pytest.raises(CollectorError, match="gap"):
        c.check(1, 1)


def test_pool_delivers_every_transition_exactly_once():
    pool = CollectorPool(3, make_counter, TinyAgent, seed=0)
    got, counts = [], [0, 0, 0]
    try:
        while min(counts) < 30:  # collectors start one after another; wait for the slowest
            got.append(pool.recv())
            counts[got[-1].collector] += 1
    finally:
        pool.close()
    assert_no_children()
    by = {c: [t for t in got if t.collector == c] for c in range(3)}
    assert all(by[c] for c in range(3)), "every collector delivered"
    for c, ts in by.items():
        assert [t.seq for t in ts] == list(range(len(ts)))
        # Env-side ground truth: the env's own step counter advances by one per delivered step.
        assert [int(t.next_obs[0]) for t in ts] == list(range(1, len(ts) + 1))
        assert all(t.policy_version == -1 for t in ts)  # no broadcast yet: random actions
        ends = [t for t in ts if t.terminated or t.truncated]
        assert all(not (t.terminated and t.truncated) for t in ends)


def test_trainer_counts_utd_schedule_broadcast_and_clean_close():
    agent = TinyAgent()
    tr = trainer(3, agent, utd_schedule=((0, 3), (30, 1)))
    calls = []
    try:
        while min(tr.delivered) < 5 and tr.rounds < 500:  # until the slowest collector is up
            before = agent.calls
            tr.step()
            calls.append((tr.env_steps, agent.calls - before))
        assert tr.env_steps == tr.agent_steps == 3 * tr.rounds
        assert sum(tr.delivered) == tr.agent_steps and tr.checker.expected == tr.delivered
        # warm-up (12 transitions = 4 rounds): no update; then 3 per round until 30 env steps, then 1.
        assert calls == [(s, 0 if s < 12 else 3 if s < 30 else 1) for s, _ in calls]
        assert tr.updates == agent.calls
        # The broadcast reached every collector: their newest actions come from w = 0.5.
        def newest_actions():
            return [float(sh.action[(sh.total - 2) % sh.cfg.capacity]) for sh in tr.replay.shards]

        for _ in range(300):  # bounded: the backlog queued before the broadcast drains first
            if newest_actions() == [0.5] * 3:
                break
            tr.step()
        assert newest_actions() == [0.5] * 3
        assert tr.cost_summary()["policy_lag_mean"] >= 0
        ev = tr.evaluate()
        assert ev["episodes"] == 2 and ev["return_mean"] == pytest.approx(0.5 * ev["length_mean"])
        cost = tr.cost_summary()
        assert cost["collect_s"] > 0 and cost["update_s"] > 0 and cost["updates_per_s"] > 0
    finally:
        tr.close()
    assert_no_children()


def test_agent_utd_would_multiply_is_refused():
    agent = TinyAgent()
    agent.cfg = type("Cfg", (), {"utd": 20})()
    with pytest.raises(ValueError, match="multiply"):
        trainer(1, agent, utd_schedule=((0, 20),))


def test_collector_crash_surfaces_with_its_traceback():
    tr = trainer(2, fail_after=25)
    with pytest.raises(CollectorError) as err:
        for _ in range(200):
            tr.step()
    text = str(err.value)
    assert text.startswith("collector ") and "Traceback" in text and "test_collectors.py" in text
    assert text.rstrip().endswith("RuntimeError: boom: simulator lost")
    assert_no_children()


def test_learner_exception_stops_collectors():
    tr = trainer(2, TinyAgent(fail_on_update=True))
    with pytest.raises(RuntimeError, match="learner bug"):
        for _ in range(50):
            tr.step()
    assert tr.pool is None
    assert_no_children()


def test_resume_starts_a_new_generation():
    tr = trainer(1)
    try:
        for _ in range(20):
            tr.step()
        state = tr.state_dict()
    finally:
        tr.close()
    tr2 = trainer(1)
    try:
        tr2.load_state_dict(state)
        assert tr2.agent_steps == 20 and tr2.generation == 1 and tr2.agent.calls == 9
        for _ in range(5):
            tr2.step()
        assert tr2.agent_steps == 25 and tr2.checker.expected == [5]  # seqs restart per generation
        assert tr2.broadcasts > state["counters"]["broadcasts"]  # past warm-up: weights at once
    finally:
        tr2.close()
    assert_no_children()


def test_collectors_exit_when_the_learner_is_killed(tmp_path):
    """SIGKILL leaves no chance for cleanup: collectors must notice their parent is gone."""
    script = textwrap.dedent(f"""
        import json, os, signal, sys
        sys.path[:0] = [{str(MAIN)!r}, {str(MAIN / 'tests' / 'harness')!r}]
        import multiprocessing as mp
        import test_collectors as tc
        tr = tc.trainer(1)
        for _ in range(3):
            tr.step()
        print(json.dumps([p.pid for p in mp.active_children()]), flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=MAIN)
    pids = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(pids) == 1

    def alive(pid: int) -> bool:
        try:
            return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return False

    deadline = time.monotonic() + 10
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if alive(p)]
    for p in left:  # don't leak them into the rest of the session
        os.kill(p, 9)
    assert left == []


@pytest.mark.skipif(importlib.util.find_spec("highway_env") is None, reason="highway-env not installed")
def test_sac_learner_on_the_driving_env():
    """The real pieces together: SACAgent learner, one driving-env collector process."""
    from agents.sac import SACAgent, SACConfig
    from envs.driving import make_driving

    sac_cfg = SACConfig(hidden=32, batch_size=16)
    agent = SACAgent(24, 2, sac_cfg, seed=0)
    make_policy = functools.partial(SACAgent, 24, 2, sac_cfg)
    cfg = CollectorConfig(num_collectors=1, utd_schedule=((0, 2),), warmup_steps=20, replay_capacity=500,
                          eval_episodes=1)
    tr = ParallelCollectorTrainer(agent, functools.partial(make_driving, "highway"), make_policy, cfg, seed=0)
    try:
        for _ in range(30):
            metrics = tr.step()
        assert tr.env_steps == 30 and tr.updates == 2 * 11
        assert np.isfinite(metrics["critic_loss"])
        assert tr.broadcasts > 0
        assert np.isfinite(tr.evaluate()["return_mean"])
    finally:
        tr.close()
    assert_no_children()
