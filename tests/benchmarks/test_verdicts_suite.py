"""bench verdicts' suite table: the shipped per-seed sets load, and a tiny run gives rates."""

from __future__ import annotations

import numpy as np

from benchmarks import verdicts as V


def test_the_sets_are_the_shipped_per_seed_data():
    sets = {s.name: s for s in V.suite_sets()}
    assert {k: len(s.tasks) for k, s in sets.items()} == {
        "drqv2 @100k": 24, "drqv2 @500k": 24, "drqv2 @final": 24,  # walker_walk's at 1M, its last frame
        "drq planet @100k": 6, "drq planet @500k": 6, "drq dreamer @100k": 15, "drq dreamer @500k": 15}
    s = sets["drqv2 @100k"]
    assert all(y.size >= 8 for y in s.paper) and all(u.size == y.size for u, y in zip(s.untrained, s.paper))


def test_a_tiny_table_reads_the_real_rule():
    """Twelve made-up tasks, paper seeds N(500, 50): a correct suite at 10 seeds replicates, one sd
    worse never does; each scenario's shares add up to 1."""
    rng = np.random.default_rng(0)
    paper = tuple(rng.normal(500, 50, 10) for _ in range(12))
    s = V.SuiteSet("toy", tuple(f"t{i}" for i in range(12)), paper, tuple((450.0, 550.0) for _ in paper),
                   tuple(np.full(10, 5.0) for _ in paper))
    rates = V.suite_rates(s, 10, "resampled", 20, rng)
    assert rates["correct"]["replicated"] >= 0.9
    assert rates["every task 1 paper-sd worse"]["replicated"] == 0.0
    assert rates["3 top tasks untrained"]["not_replicated"] == 1.0
    for r in rates.values():
        assert abs(r["replicated"] + r["not_replicated"] + r["inconclusive"] - 1.0) < 1e-9
    md = V.suite_markdown(V.suite_table(reps=2, sets=[s]))
    assert md.count("| toy (12) |") == 6  # one line a scenario, both models in it
