"""`replicate bench ci-levers`: its projection is the tier's plan at the measured rates, and a
lever the tier already runs is not measured twice."""

from benchmarks import ci_levers
from replications import PAPERS


def test_projection_is_the_plan_at_the_measured_rates():
    paper = PAPERS["drqv2"]
    proto = paper.protocol()
    tier = proto.tiers["ci"]
    s = proto.resolve("ci", *ci_levers.gated(paper)).as_dict()
    rates = {"s_per_update": 0.1, "s_per_collected_step": 0.01, "s_per_eval_episode": 2.0}
    got = ci_levers.project(paper, rates, workers=2)
    steps = tier.budget // s["env"]["action_repeat"]
    updates = (steps - s["run"]["seed_frames"] // s["env"]["action_repeat"]) // 2
    evals = tier.budget // s["run"]["eval_every_frames"] + 1
    per_run = updates * 0.1 + steps * 0.01 + evals * s["run"]["eval_episodes"] * 2.0
    assert got["per_run_s"] == per_run
    assert got["tier_s"] == -(-len(tier.seeds) // 2) * per_run


def test_a_lever_equal_to_the_tier_is_recognised():
    s = {"env": {"shadows": False, "image_size": 32}, "agent": {"filters": 16}}
    assert ci_levers._same(s, {"env": {"shadows": False}})
    assert not ci_levers._same(s, {"env": {"shadows": True}})
    assert not ci_levers._same(s, {"agent": {"autocast_bf16": True}})  # absent: the default, False
    assert ci_levers._same({"env": {}}, {"env": {"shadows": True}})  # absent: the default, True
