"""The sum tree samples in proportion to priority; the replay round-trips its state."""

from __future__ import annotations

import numpy as np

from agents.prioritized import PrioritizedReplay, SumTree


def test_sum_tree_samples_proportionally():
    tree = SumTree(8)
    p = np.array([1.0, 2.0, 3.0, 4.0, 0.5, 0.0, 6.0, 1.5])
    tree.update(np.arange(8), p)
    assert tree.total == p.sum()
    counts = np.zeros(8)
    rng = np.random.default_rng(0)
    for _ in range(200):
        np.add.at(counts, tree.sample(100, rng), 1)
    expected = p / p.sum() * counts.sum()
    assert counts[5] == 0
    nz = expected > 0
    chi2 = (((counts - expected) ** 2)[nz] / expected[nz]).sum()
    assert chi2 < 24.3  # chi-square, 6 dof, p = 0.9995


def test_replay_priorities_and_state_round_trip():
    rb = PrioritizedReplay(4, {"x": ((2,), np.float32)}, alpha=1.0, eps=0.0)
    for i in range(6):
        rb.add(x=np.full(2, i, np.float32))
    assert len(rb) == 4 and rb.data["x"][:, 0].tolist() == [4, 5, 2, 3]
    rb.update_priorities(np.array([0, 1, 2, 3]), np.array([0.0, 0.0, 0.0, 5.0]))
    idx, batch, w = rb.sample(4, np.random.default_rng(1))
    assert (idx == 3).all() and (batch["x"][:, 0] == 3).all() and (w == 1).all()
    rb2 = PrioritizedReplay(4, {"x": ((2,), np.float32)})
    rb2.load_state_dict(rb.state_dict())
    assert np.array_equal(rb2.tree.tree, rb.tree.tree) and np.array_equal(rb2.data["x"], rb.data["x"])
    assert rb2.pos == rb.pos and rb2.max_priority == rb.max_priority
