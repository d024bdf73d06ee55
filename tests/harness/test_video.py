"""--video (harness/video.py): one evaluation episode per evaluation as MP4, decoded back to the
frames it should hold, and numbers that do not move: eval.csv and train.csv are the same with
and without it, on a pixel task and a rendered state task, a resumed run included."""

import csv
import os
import signal
from pathlib import Path

import numpy as np
import pytest

import protocols
import replications
from envs import pixel_reach
from harness import evaluation, video
from harness.runner import Interrupted, RunSpec, execute
from tests.helpers import eval_rows, interrupting

av = pytest.importorskip("av")

PIXEL = {"env": {"image_size": 24, "action_repeat": 1, "frame_stack": 3},
         "agent": {"batch_size": 8, "hidden_dim": 16, "feature_dim": 8, "filters": 4, "num_expl_steps": 10},
         "run": {"seed_frames": 50, "eval_every_frames": 50, "eval_episodes": 2, "checkpoint_every_frames": 50,
                 "train_log_every_frames": 25, "replay_open_episode": True}}
"""DrQ-v2 on the synthetic pixel task: 25-step episodes, an evaluation every 2 episodes."""
STATE = {"agent": {"hidden": 16, "batch_size": 16, "utd": 1},
         "run": {"random_steps": 50, "seed_frames": 50, "eval_every_frames": 100, "eval_episodes": 2,
                 "checkpoint_every_frames": 100, "train_log_every_frames": 50}}
"""REDQ on InvertedPendulum-v5 (MuJoCo, rendered for the video)."""
TIMING = {"wall_s", "fps", "updates_per_s", "collect_s", "update_s", "eval_s"}


def pixel_spec(out: Path, budget: int = 150) -> RunSpec:
    proto = protocols.load_paper("drqv2")
    settings = proto.base.merged(proto.arms["drqv2"].delta).merged(PIXEL).as_dict()
    return RunSpec(paper="drqv2", tier="ci", arm="drqv2", task=pixel_reach.TASK, seed=3, budget=budget,
                   settings=settings, settings_hash=protocols.settings_hash({"settings": settings}),
                   protocol_sha=proto.sha256, run_dir=str(out / "drqv2" / "ci" / "drqv2" / pixel_reach.TASK / "seed_3"))


def state_spec(out: Path, budget: int = 200) -> RunSpec:
    proto = protocols.load_paper("redq")
    settings = proto.resolve("ci", "redq", "InvertedPendulum-v5").merged(STATE).as_dict()
    return RunSpec(paper="redq", tier="ci", arm="redq", task="InvertedPendulum-v5", seed=1, budget=budget,
                   settings=settings, settings_hash=protocols.settings_hash({"settings": settings}),
                   protocol_sha=proto.sha256, run_dir=str(out / "redq" / "ci" / "redq" / "InvertedPendulum-v5" / "seed_1"))


def train_rows(run_dir):
    with open(Path(run_dir) / "train.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


def decoded(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as box:
        return [f.to_ndarray(format="rgb24") for f in box.decode(video=0)]


def run(spec, monkeypatch, with_video: bool, build=None):
    if with_video:
        monkeypatch.setenv(video.ENV, "1")
    else:
        monkeypatch.delenv(video.ENV, raising=False)
    lengths = []
    with evaluation.watching(lambda ep, r, n: lengths.append((ep, n))):
        status = execute(spec, build or replications.build_trainer, quiet=True)
    return status, [n for ep, n in lengths if ep == 0]


def test_pixel_run_records_episode_0_of_each_evaluation_and_moves_no_number(tmp_path, monkeypatch):
    plain, taped, resumed = pixel_spec(tmp_path / "plain"), pixel_spec(tmp_path / "taped"), pixel_spec(tmp_path / "resumed")
    assert run(plain, monkeypatch, False)[0] == "ok"
    status, first_lengths = run(taped, monkeypatch, True)
    assert status == "ok"
    assert eval_rows(taped.run_dir) == eval_rows(plain.run_dir)
    assert train_rows(taped.run_dir) == train_rows(plain.run_dir)
    assert not (Path(plain.run_dir) / "video").exists()
    clips = video.videos(taped.run_dir)
    assert [n for n, _ in clips] == [0, 50, 100, 150]
    for (_, path), length in zip(clips, first_lengths):
        frames = decoded(path)
        assert len(frames) == length + 1 == 26  # the reset frame and one an agent step
        assert frames[0].shape == (24, 24, 3)
    # the first frame is the env's own reset frame (H.264 is lossy: close, not equal)
    env = pixel_reach.PixelReach(type("C", (), {"image_size": 24, "render_size": None, "action_repeat": 1,
                                                "frame_stack": 3})(), 0)
    from harness.seeding import seed_stream
    obs, _ = env.reset(seed=seed_stream(3, "eval_episode", 0, 0))
    assert np.abs(decoded(clips[0][1])[0].astype(float) - obs[-3:].transpose(1, 2, 0)).mean() < 8
    assert not list(Path(taped.run_dir).rglob("*.tmp"))

    # interrupted at 100 frames (an episode boundary) and resumed, with --video: the straight run's numbers
    with pytest.raises(Interrupted):
        run(resumed, monkeypatch, True, build=interrupting(replications.build_trainer, 100))
    assert run(resumed, monkeypatch, True)[0] == "ok"
    assert eval_rows(resumed.run_dir) == eval_rows(plain.run_dir)
    assert train_rows(resumed.run_dir) == train_rows(plain.run_dir)
    assert [n for n, _ in video.videos(resumed.run_dir)] == [0, 50, 100, 150]


def test_state_run_renders_its_video_and_moves_no_number(tmp_path, monkeypatch):
    plain, taped = state_spec(tmp_path / "plain"), state_spec(tmp_path / "taped")
    assert run(plain, monkeypatch, False)[0] == "ok"
    status, first_lengths = run(taped, monkeypatch, True)
    assert status == "ok"
    assert eval_rows(taped.run_dir) == eval_rows(plain.run_dir)
    assert train_rows(taped.run_dir) == train_rows(plain.run_dir)
    clips = video.videos(taped.run_dir)
    assert [n for n, _ in clips] == [0, 100, 200]
    for (_, path), length in zip(clips, first_lengths):
        frames = decoded(path)
        assert len(frames) == length + 1
        assert frames[0].shape == (256, 256, 3)
        assert frames[0].std() > 1  # a scene, not a blank buffer


class _Pixels:
    """An env stand-in whose observation is a stacked frame: the recorder takes it as it is."""

    action_repeat = 1


def test_an_interrupted_recording_leaves_no_file(tmp_path):
    path = tmp_path / "video" / "eval_0.mp4"
    with pytest.raises(KeyboardInterrupt):
        with video.recording(path):
            rec = video.active()
            for i in range(5):
                rec.frame(_Pixels(), np.full((3, 16, 16), 40 * i, np.uint8))
            raise KeyboardInterrupt
    assert video.active() is None
    assert not path.exists() and not list(tmp_path.rglob("*.tmp"))
    with video.recording(path) as rec:
        for i in range(5):
            rec.frame(_Pixels(), np.full((3, 15, 17), 40 * i, np.uint8))  # odd sides are padded
    assert rec.written == path and len(decoded(path)) == 5 and decoded(path)[0].shape == (16, 18, 3)


class _Env:
    """Three steps an episode of 8x8 frames; the reward is the reset seed's."""

    action_repeat = 1

    def __init__(self):
        self.resets = []

    def reset(self, seed=None):
        self.resets.append(seed)
        self.seed, self.t = seed, 0
        return np.zeros((3, 8, 8), np.uint8), {}

    def step(self, action):
        self.t += 1
        return np.full((3, 8, 8), 60 * self.t, np.uint8), float(self.seed % 97), False, self.t >= 3, {}


class _Agent:
    def __init__(self, stop_after=None):
        self.calls, self.stop_after = 0, stop_after

    def act(self, obs, agent_steps, eval_mode):
        self.calls += 1
        if self.stop_after is not None and self.calls > self.stop_after:
            raise KeyboardInterrupt  # Ctrl-C inside episode 2, episodes 0 (taped) and 1 kept
        return np.zeros(1)

    def state_dict(self):
        return {"w": np.array([1.0])}


def test_a_resumed_evaluation_plays_its_taped_episode_again(tmp_path):
    partial, clip = tmp_path / evaluation.PARTIAL, tmp_path / "video" / "eval_0.mp4"
    straight = evaluation.run_episodes(_Env(), _Agent(), 7, 0, 3, 0)
    with pytest.raises(KeyboardInterrupt):
        with evaluation.kept_episodes(partial, 0, 0), video.recording(clip):
            evaluation.run_episodes(_Env(), _Agent(stop_after=6), 7, 0, 3, 0)
    assert partial.exists() and not clip.exists() and not list(tmp_path.rglob("*.tmp"))
    env = _Env()
    with evaluation.kept_episodes(partial, 0, 0), video.recording(clip) as rec:
        again = evaluation.run_episodes(env, _Agent(), 7, 0, 3, 0)
    assert again.returns == straight.returns
    assert again.kept == 1 and len(env.resets) == 2  # episode 0 again (taped), 1 kept, 2 played
    assert rec.written == clip and len(decoded(clip)) == 4


def test_ctrl_c_in_a_recorded_evaluation_stops_at_once_and_the_resume_is_a_straight_run(tmp_path, monkeypatch):
    import time

    plain, spec = pixel_spec(tmp_path / "plain"), pixel_spec(tmp_path / "stopped")
    assert run(plain, monkeypatch, False)[0] == "ok"
    sent = {}

    def build(s):
        trainer = replications.build_trainer(s)
        act, calls = trainer.agent.act, [0]

        def act_and_maybe_interrupt(obs, agent_steps, eval_mode=False):
            if eval_mode:
                calls[0] += 1
                if calls[0] == 80:  # evaluation 1 (at 50 frames), episode 1, its 5th step: episode 0 taped
                    sent["t"] = time.monotonic()
                    os.kill(os.getpid(), signal.SIGINT)
            return act(obs, agent_steps, eval_mode=eval_mode)

        trainer.agent.act = act_and_maybe_interrupt
        return trainer

    with pytest.raises(Interrupted) as stopped:
        run(spec, monkeypatch, True, build=build)
    assert time.monotonic() - sent["t"] < 2.0
    assert "keeps its 1 finished episode(s) of 2" in str(stopped.value)
    d = Path(spec.run_dir)
    assert [n for n, _ in video.videos(d)] == [0] and not list(d.rglob("*.tmp"))  # the cut video is gone
    assert run(spec, monkeypatch, True)[0] == "ok"
    assert eval_rows(spec.run_dir) == eval_rows(plain.run_dir)
    assert train_rows(spec.run_dir) == train_rows(plain.run_dir)
    assert [n for n, _ in video.videos(d)] == [0, 50, 100, 150]
