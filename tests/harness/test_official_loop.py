"""Our off-policy loop against the official REDQ and DroQ training loops' order of operations
(issue #33), on tiny settings.

The official loop is watchernyu/REDQ ``experiments/train_redq_sac.py`` (DroQ's
``OriginalREDQCodebase/main.py`` is the same loop) with ``redq/algos/redq_sac.py``'s
``get_exploration_action`` (uniform while ``replay size <= start_steps``) and ``train`` (no update
while ``replay size <= delay_update_steps``, else G), transcribed below as ``official_loop``:

    for t in range(total_steps):
        a = agent.get_exploration_action(o, env)
        o2, r, d, _ = env.step(a)
        ep_len += 1
        d = False if ep_len == max_ep_len else d
        agent.store_data(o, a, r, o2, d)
        agent.train(logger)
        o = o2
        if d or (ep_len == max_ep_len): o, ep_len = env.reset(), 0
        if (t+1) % steps_per_epoch == 0: test_agent(...)

The transcription takes its random draws from our named streams (the uniform actions from the
trainer's ``random_actions`` stream, each episode's reset seed from ``train_episode``, the
batches from a :class:`Replay` seeded as ours, evaluation episodes from ``eval_episode``): where
those come from is a named deviation (replications/redq.md "Loop"), the order in which they are
used is what this pins. Both loops drive identically built agents wrapped in a recorder, so the
test compares the replay contents (the official buffer's (o, a, r, o2, d) rows), the sequence of
acts and updates (with the number of stored transitions at each update), the agents' parameters
after the run, and the evaluation returns. The last test shows that it fails for the loop order
before issue #33 (update before the env step, 500 random steps rather than 501).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

import protocols
import replications
from agents.replay import Replay
from envs import mujoco
from harness.evaluation import run_episodes
from harness.runner import RunSpec
from harness.seeding import seed_stream
from protocols.settings import RunSettings
from tests.helpers import run_recorded

torch.set_num_threads(1)

MAX_EP_LEN = 12  # a short time limit, so the tiny run sees truncations as well as terminations
BUDGET, START, EVERY = 60, 20, 20
TINY = {
    "agent": {"hidden": 16, "batch_size": 8, "utd": 2},
    "run": {"random_steps": START, "seed_frames": START, "eval_every_frames": EVERY, "eval_episodes": 2,
            "checkpoint_every_frames": 1000, "train_log_every_frames": 1000},
}
CASES = {  # paper: (tier, arm, task, gym id)
    "redq": ("ci", "redq", "InvertedPendulum-v5", "InvertedPendulum-v5"),
    "droq": ("ci", "droq", "pendulum", "Pendulum-v1"),
}


@pytest.fixture(autouse=True)
def short_time_limit(monkeypatch):
    for gym_id in ("InvertedPendulum-v5", "Pendulum-v1"):
        task = mujoco.TASKS[gym_id]
        monkeypatch.setitem(mujoco.TASKS, gym_id, replace(task, kwargs={**task.kwargs, "max_episode_steps": MAX_EP_LEN}))


def spec_for(paper: str, out: Path, extra: dict | None = None) -> RunSpec:
    tier, arm, task, _ = CASES[paper]
    proto = protocols.load_paper(paper)
    s = proto.resolve(tier, arm, task).merged(TINY)
    if extra:
        s = s.merged(extra)
    settings = s.as_dict()
    return RunSpec(paper=paper, tier=tier, arm=arm, task=task, seed=3, budget=BUDGET, settings=settings,
                   settings_hash=protocols.settings_hash({"settings": settings}), protocol_sha=proto.sha256,
                   run_dir=str(out / paper / tier / arm / task / "seed_3"))


class Recorder:
    """The agent, with every training act and update logged in order: ("act", agent_steps) and
    ("update", agent_steps, transitions stored, updates after it)."""

    def __init__(self, agent, stored) -> None:
        self.agent, self.stored, self.log = agent, stored, []

    def act(self, obs, agent_steps, eval_mode):
        if not eval_mode:
            self.log.append(("act", int(agent_steps)))
        return self.agent.act(obs, agent_steps, eval_mode)

    def update(self, sampler, agent_steps):
        out = self.agent.update(sampler, agent_steps)
        self.log.append(("update", int(agent_steps), self.stored(), int(self.agent.updates)))
        return out

    def __getattr__(self, name):
        return getattr(self.agent, name)


def stored_transitions(replay: Replay) -> int:
    """Transitions in our replay: every written slot but the newest that is not an episode's end."""
    return int((~replay.final[: replay.total - 1]).sum()) if replay.total else 0


def replay_rows(replay: Replay) -> dict[str, np.ndarray]:
    """Our replay as the official buffer's rows (obs1, acts, rews, obs2, done), oldest first."""
    idx = torch.arange(replay.total - 1)
    idx = idx[~replay.final[idx]]
    return {"obs1": replay.obs[idx].numpy(), "acts": replay.action[idx].numpy(),
            "rews": replay.reward[idx].numpy(), "obs2": replay.obs[idx + 1].numpy(),
            "done": replay.terminated[idx].numpy().astype(np.float32)}


def ours(spec: RunSpec, paper: str) -> dict:
    """Our runner and trainer, the agent wrapped in a Recorder."""
    trainer, evals = run_recorded(spec, lambda t: Recorder(t.agent, lambda: stored_transitions(t.replay)))
    return {"log": trainer.agent.log, "replay": replay_rows(trainer.replay), "agent": trainer.agent.agent,
            "evals": evals}


def official_loop(spec: RunSpec, paper: str) -> dict:
    """The official loop's order of operations (module docstring), on an agent and env built as
    our trainer builds them, with our streams for the draws."""
    run = RunSettings.of(spec.settings)
    fresh = replications.build_trainer(spec)  # the same agent, env factory and replay layout
    fresh.close()
    seed = spec.seed
    make_env = fresh.make_env
    env = make_env(seed_stream(seed, "train_env"))
    test_env = make_env(seed_stream(seed, "eval_env"))
    buf = {"obs1": [], "acts": [], "rews": [], "obs2": [], "done": []}  # redq/algos/core.py ReplayBuffer
    sampler = Replay(fresh.replay.cfg, seed_stream(seed, "replay"))  # what the batches are drawn from
    action_rng = np.random.default_rng(seed_stream(seed, "random_actions"))
    agent = Recorder(fresh.agent, lambda: len(buf["obs1"]))
    start_steps = delay_update_steps = run.random_steps  # delay_update_steps='auto' -> start_steps
    evals, episodes, ends = {}, 0, {"terminated": 0, "truncated": 0, "terminated_at_limit": []}

    o, _ = env.reset(seed=seed_stream(seed, "train_episode", episodes))
    sampler.start_episode(o)
    ep_len = 0
    for t in range(spec.budget):
        # get_exploration_action: the policy once the buffer holds more than start_steps
        if len(buf["obs1"]) > start_steps:
            a = agent.act(o, t, eval_mode=False)
        else:
            a = action_rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        o2, r, terminated, truncated, _ = env.step(a)
        d = terminated or truncated
        ep_len += 1
        d = False if ep_len == MAX_EP_LEN else d
        ends["terminated"] += terminated
        ends["truncated"] += truncated
        if terminated and ep_len == MAX_EP_LEN:  # official: bootstraps; ours: a termination
            ends["terminated_at_limit"].append(len(buf["obs1"]))
        for k, v in zip(buf, (o, a, r, o2, d)):
            buf[k].append(np.asarray(v, dtype=np.float32))
        sampler.add(a, r, o2, terminated, truncated)
        # train: G updates once the buffer holds more than delay_update_steps
        if len(buf["obs1"]) > delay_update_steps:
            agent.update(sampler, t)
        o = o2
        if d or ep_len == MAX_EP_LEN:
            episodes += 1
            o, _ = env.reset(seed=seed_stream(seed, "train_episode", episodes))
            sampler.start_episode(o)
            ep_len = 0
        if (t + 1) % run.eval_every_frames == 0:
            # test_agent; our evaluation index: the runner's first evaluation is at 0 env steps
            k = (t + 1) // run.eval_every_frames
            eps = run_episodes(test_env, agent, seed, k, run.eval_episodes, t + 1)
            evals[t + 1] = float(np.mean(eps.returns))
    env.close()
    test_env.close()
    return {"log": agent.log, "replay": {k: np.stack(v) for k, v in buf.items()}, "agent": agent.agent,
            "evals": evals, "ends": ends}


def compare(a: dict, b: dict) -> None:
    assert a["log"] == b["log"], "acts and updates differ in number or order"
    done = b["replay"]["done"].copy()
    done[b["ends"]["terminated_at_limit"]] = 1.0  # the one named deviation (replications/redq.md "Loop")
    for k in b["replay"]:
        np.testing.assert_array_equal(a["replay"][k], done if k == "done" else b["replay"][k], err_msg=f"replay {k}")
    for (name, p), q in zip(a["agent"].state_dict()["actor"].items(), b["agent"].state_dict()["actor"].values()):
        assert torch.equal(p, q), f"actor {name} differs after the run"
    for (name, p), q in zip(a["agent"].state_dict()["critic"].items(), b["agent"].state_dict()["critic"].values()):
        assert torch.equal(p, q), f"critic {name} differs after the run"
    ours_evals = {k: v for k, v in a["evals"].items() if k > 0}
    assert sorted(ours_evals) == sorted(b["evals"])
    for k, v in b["evals"].items():  # eval.csv keeps 6 significant digits
        assert ours_evals[k] == pytest.approx(v, rel=1e-5, abs=1e-4), f"evaluation at {k}"


@pytest.mark.parametrize("paper", sorted(CASES))
def test_our_loop_is_the_official_loop(paper, tmp_path):
    spec = spec_for(paper, tmp_path)
    a, b = ours(spec, paper), official_loop(spec, paper)
    compare(a, b)
    log, rows = b["log"], b["replay"]
    # the official counts: start_steps + 1 random actions, G updates at each step from the one
    # that stores transition start_steps + 1 on, the first policy act after those
    updates = [e for e in log if e[0] == "update"]
    assert len(updates) == (BUDGET - START) and updates[0][1:3] == (START, START + 1)
    assert updates[-1][3] == 2 * (BUDGET - START)
    assert [e for e in log if e[0] == "act"][0] == ("act", START + 1)
    assert log.index(("act", START + 1)) == 1 + log.index(updates[0])
    # the tiny run saw both episode ends: a termination (done, no bootstrap) and a time-limit cut
    # (not done), the official `d = False if ep_len == max_ep_len else d`
    assert len(rows["obs1"]) == BUDGET and sorted(a["evals"]) == [0, 20, 40, 60]
    assert b["ends"]["truncated"] > 0 and rows["done"].sum() == b["ends"]["terminated"] - len(b["ends"]["terminated_at_limit"])
    if paper == "redq":
        assert rows["done"].sum() > 0


@pytest.mark.parametrize("delta", [{"update_order": "before_env_step"}, {"random_phase": "lt"}],
                         ids=["update_before_env_step", "500_random_steps"])
def test_the_loop_before_issue_33_is_not_the_official_loop(delta, tmp_path):
    """Each of the two settings that kept our loop order before issue #33 makes the test fail."""
    spec = spec_for("redq", tmp_path, {"run": delta})
    a, b = ours(spec, "redq"), official_loop(spec, "redq")
    with pytest.raises(AssertionError):
        compare(a, b)
