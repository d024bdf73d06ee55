"""An evaluation's finished episodes survive a Ctrl-C (issue 28, item 3): the resumed run's
evaluation at the same point, with the same agent state, plays only the episodes left and returns
what a straight evaluation would have."""

import numpy as np
import pytest

from harness import evaluation
from harness.evaluation import kept_episodes, run_episodes


class Env:
    """Three steps an episode; the reward is the reset seed's, so each episode has its own value."""

    def __init__(self):
        self.resets = []

    def reset(self, seed=None):
        self.resets.append(seed)
        self.seed, self.t = seed, 0
        return np.zeros(1), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1), float((self.seed or 0) % 97), False, self.t >= 3, {}


class Agent:
    def __init__(self, w=1.0, stop_after=None):
        self.w, self.calls, self.stop_after = w, 0, stop_after

    def act(self, obs, agent_steps, eval_mode):
        self.calls += 1
        if self.stop_after is not None and self.calls > self.stop_after:
            raise KeyboardInterrupt  # Ctrl-C inside an episode
        return np.zeros(1)

    def state_dict(self):
        return {"w": np.array([self.w])}


def straight(episodes=5):
    return run_episodes(Env(), Agent(), 7, 0, episodes, 0).returns


def interrupted(path, stop_after=7, **k):
    with pytest.raises(KeyboardInterrupt), kept_episodes(path, 0, 0):
        run_episodes(Env(), Agent(stop_after=stop_after), 7, 0, 5, 0, **k)  # 2 episodes done, the third cut


def test_a_resumed_evaluation_plays_only_the_episodes_left(tmp_path):
    path = tmp_path / evaluation.PARTIAL
    interrupted(path)
    env, agent = Env(), Agent()
    with kept_episodes(path, 0, 0):
        out = run_episodes(env, agent, 7, 0, 5, 0)
    assert out.returns == straight() and out.kept == 2
    assert len(env.resets) == 3 and agent.calls == 9  # episodes 2-4 only


@pytest.mark.parametrize("change", ["agent", "point", "count"])
def test_nothing_is_reused_from_another_policy_or_point(tmp_path, change):
    path = tmp_path / evaluation.PARTIAL
    interrupted(path)
    env_steps, episodes, agent = (100 if change == "point" else 0), (6 if change == "count" else 5), \
        Agent(w=2.0 if change == "agent" else 1.0)
    with kept_episodes(path, env_steps, 0):
        out = run_episodes(Env(), agent, 7, 0, episodes, 0)
    assert out.kept == 0 and len(out.returns) == episodes


def test_a_traced_first_episode_and_a_shared_env_stream_are_played_again(tmp_path):
    path = tmp_path / evaluation.PARTIAL
    interrupted(path)
    with kept_episodes(path, 0, 0):
        out = run_episodes(Env(), Agent(), 7, 0, 5, 0, trace_first=True)
    assert out.kept == 1 and out.returns == straight() and len(out.trace) == 3
    path.unlink()
    interrupted(path, seed_each=False)
    assert not path.exists()  # a shared stream: episodes depend on those before, nothing is kept


def test_no_tmp_is_left_and_nothing_is_written_outside_the_runner(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_episodes(Env(), Agent(), 7, 0, 3, 0)
    assert not list(tmp_path.iterdir())
    interrupted(tmp_path / evaluation.PARTIAL)
    assert [p.name for p in tmp_path.iterdir()] == [evaluation.PARTIAL]
