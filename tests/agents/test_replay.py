"""Replay: frame stacks rebuilt at sampling, n-step targets, episode boundaries, ring wrap."""

import numpy as np
import pytest
import torch

from agents.replay import Replay, ReplayConfig, replay_bytes


def frame(v):
    return np.full((1, 2, 2), v, dtype=np.uint8)


def fill(replay, episodes):
    """episodes: list of (first_value, length, terminated); frame value = obs index tag."""
    for start, length, term in episodes:
        replay.start_episode(frame(start))
        for t in range(length):
            last = t == length - 1
            replay.add(np.array([start + t], np.float32), reward=float(start + t), next_obs=frame(start + t + 1),
                       terminated=term and last, truncated=(not term) and last)


def batch_at(replay, idx):
    replay.sample_indices = lambda n: torch.tensor(idx, dtype=torch.int64)
    return replay.sample(len(idx))


def make(n_step=1, stack=1, cap=100, gamma=0.5):
    return Replay(ReplayConfig(capacity=cap, obs_shape=(1, 2, 2), action_dim=1, frame_stack=stack,
                               n_step=n_step, discount=gamma, pixels=True), seed=0)


def test_stack_clamps_at_episode_start_and_crosses_no_boundary():
    r = make(stack=3)
    fill(r, [(10, 4, False), (50, 4, False)])  # slots 0-4: 10..14, slots 5-9: 50..54
    b = batch_at(r, [0, 1, 2, 5, 6])
    got = b.obs[:, :, 0, 0].tolist()
    assert got == [[10, 10, 10], [10, 10, 11], [10, 11, 12], [50, 50, 50], [50, 50, 51]]
    nxt = b.next_obs[:, :, 0, 0].tolist()
    assert nxt[2] == [11, 12, 13] and nxt[3] == [50, 50, 51]


def test_stack_keeps_each_frames_channels_together_oldest_frame_first():
    r = Replay(ReplayConfig(capacity=20, obs_shape=(3, 2, 2), action_dim=1, frame_stack=2, pixels=True), seed=0)
    rgb = lambda v: np.stack([np.full((2, 2), 10 * v + c, dtype=np.uint8) for c in range(3)])  # noqa: E731
    r.start_episode(rgb(1))
    for t in range(1, 4):
        r.add(np.zeros(1, np.float32), 0.0, rgb(t + 1), False, False)
    b = batch_at(r, [0, 2])
    assert b.obs.shape == (2, 6, 2, 2)
    assert b.obs[:, :, 1, 1].tolist() == [[10, 11, 12, 10, 11, 12], [20, 21, 22, 30, 31, 32]]


def test_n_step_return_and_discount_on_a_tiny_episode():
    gamma = 0.5
    r = make(n_step=3, gamma=gamma)
    fill(r, [(1, 5, True)])  # rewards 1,2,3,4,5 ; terminates after the 5th
    b = batch_at(r, [0, 2, 3])
    # from slot 0: 1 + .5*2 + .25*3 = 2.75, bootstrap gamma^3 from slot 3
    assert b.reward[0].item() == pytest.approx(2.75)
    assert b.discount[0].item() == pytest.approx(gamma ** 3)
    assert b.next_obs[0, 0, 0, 0].item() == 4
    # from slot 2: 3 + .5*4 + .25*5, terminated inside -> no bootstrap
    assert b.reward[1].item() == pytest.approx(3 + 2 + 1.25)
    assert b.discount[1].item() == 0.0
    # from slot 3: 4 + .5*5, terminated -> 0
    assert b.reward[2].item() == pytest.approx(6.5) and b.discount[2].item() == 0.0


def test_truncation_bootstraps_with_the_steps_taken():
    gamma = 0.5
    r = make(n_step=3, gamma=gamma)
    fill(r, [(1, 4, False), (20, 4, False)])  # first episode truncated after 4 steps
    b = batch_at(r, [2])
    assert b.reward[0].item() == pytest.approx(3 + 0.5 * 4)
    assert b.discount[0].item() == pytest.approx(gamma ** 2)  # two steps summed, then bootstrap
    assert b.next_obs[0, 0, 0, 0].item() == 5  # the final observation of the episode


def test_sampling_never_starts_at_an_episode_final_slot():
    r = make(n_step=1)
    fill(r, [(0, 3, False), (10, 3, False), (20, 3, False)])
    idx = r.sample_indices(2000)
    assert not r.final[idx % r.cfg.capacity].any()
    # slots 3, 7 and 11 hold final observations (no action follows them); 11 is also the newest
    assert set(idx.tolist()) == {0, 1, 2, 4, 5, 6, 8, 9, 10}


def test_ring_wraps_and_keeps_stacks_within_live_slots():
    r = make(stack=2, cap=7, n_step=1)
    fill(r, [(0, 3, False), (10, 3, False), (20, 3, False)])  # 12 slots into 7
    assert len(r) == 7
    lo, hi = r._candidates()
    assert lo == 12 - 7 + 1 and hi == 12 - 1
    b = r.sample(64)
    assert torch.isfinite(b.reward).all()


def test_same_seed_same_batches_and_state_round_trip():
    a, b = make(stack=2), make(stack=2)
    for r in (a, b):
        fill(r, [(0, 20, False), (40, 20, True)])
    assert torch.equal(a.sample(16).obs, b.sample(16).obs)
    state = a.state_dict()
    c = make(stack=2)
    c.load_state_dict(state)
    assert torch.equal(a.sample(16).obs, c.sample(16).obs)


def test_replay_bytes_counts_frames_once():
    cfg = ReplayConfig(capacity=1000, obs_shape=(3, 84, 84), action_dim=6, frame_stack=3, pixels=True)
    assert 1000 * 3 * 84 * 84 <= replay_bytes(cfg) < 1000 * (3 * 84 * 84 + 64)


def test_starts_need_n_transitions_left_in_their_episode_as_the_official_buffer():
    """facebookresearch/drqv2 replay_buffer.py _sample draws idx up to episode_len - nstep + 1:
    the last n - 1 transitions of an episode never start a sample. short_tails draws them too."""
    def starts(short_tails):
        r = Replay(ReplayConfig(capacity=100, obs_shape=(1, 2, 2), action_dim=1, n_step=2, discount=0.5,
                                pixels=True, short_tails=short_tails), seed=0)
        fill(r, [(0, 3, False), (10, 3, True), (20, 3, False)])  # slots 0-3, 4-7, 8-11; finals 3, 7, 11
        return r, set(r.sample_indices(3000).tolist())

    r, official = starts(False)
    assert official == {0, 1, 4, 5, 8, 9}  # each episode's last transition (from 2, 6, 10) left out
    b = batch_at(r, sorted(official))  # every target sums two rewards; from 5 it ends in the termination
    assert b.discount[:, 0].tolist() == [0.25, 0.25, 0.25, 0.0, 0.25, 0.25]
    _, tails = starts(True)
    assert tails == {0, 1, 2, 4, 5, 6, 8, 9}


def test_open_episode_false_draws_only_from_episodes_that_have_ended():
    """facebookresearch/drqv2 replay_buffer.py: an episode reaches the loader's store at its last
    time step, so the one being collected is never drawn. True (DrQ's and RAD's ring buffers)
    draws it as it is written."""
    def starts(open_episode):
        r = Replay(ReplayConfig(capacity=100, obs_shape=(1, 2, 2), action_dim=1, n_step=2, discount=0.5,
                                pixels=True, open_episode=open_episode), seed=0)
        fill(r, [(0, 3, False)])  # slots 0-3, ended
        r.start_episode(frame(10))  # slots 4-7, being written
        for t in range(3):
            r.add(np.array([10 + t], np.float32), reward=1.0, next_obs=frame(11 + t), terminated=False, truncated=False)
        return r

    assert set(starts(False).sample_indices(2000).tolist()) == {0, 1}
    assert set(starts(True).sample_indices(2000).tolist()) == {0, 1, 4, 5}
    r = Replay(ReplayConfig(capacity=100, obs_shape=(1, 2, 2), action_dim=1, open_episode=False, pixels=True), seed=0)
    r.start_episode(frame(0))
    r.add(np.array([0.0], np.float32), reward=1.0, next_obs=frame(1), terminated=False, truncated=False)
    with pytest.raises(ValueError, match="none in an episode that has ended") as err:
        r.sample_indices(4)
    assert "\n" not in str(err.value)


def test_no_episode_long_enough_for_n_steps_is_a_one_line_error():
    r = make(n_step=3)
    fill(r, [(0, 2, False), (10, 2, False)])
    with pytest.raises(ValueError, match="no episode with 3 transitions") as err:
        r.sample_indices(4)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("task, episode_slots", [("reach_duplo", 8000), ("cheetah_run", 2000)])
def test_drqv2_replay_holds_the_official_million_transitions(task, episode_slots):
    """run.replay_size counts transitions (the official replay_buffer_size); the ring adds one slot
    per episode: 1M / 125 agent steps on reach_duplo, 1M / 500 on the suite at action repeat 2."""
    import protocols
    from replications import drqv2
    from harness.runner import RunSpec

    proto = protocols.load_paper("drqv2")
    settings = proto.resolve("paper", "drqv2", task).as_dict()
    spec = RunSpec(paper="drqv2", tier="paper", arm="drqv2", task=task, seed=0, budget=proto.budget("paper", task),
                   settings=settings, settings_hash="x", protocol_sha=proto.sha256, run_dir="/tmp/unused")
    from harness.paper import Parts

    cfg = Parts(drqv2.PAPER, spec).replay(drqv2.PAPER.plan_dims(spec))
    assert cfg.capacity == 1_000_000 + episode_slots + 2 and cfg.n_step == 3 and not cfg.short_tails
    settings["run"]["replay_short_tails"] = True
    assert Parts(drqv2.PAPER, spec).replay(drqv2.PAPER.plan_dims(spec)).short_tails
