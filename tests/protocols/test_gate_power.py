"""The guard's guard (issue 32): every per-commit gate passes a correct implementation at least
99% of the time and an untrained one at most 1%, at the seeds CI runs it at, on each numerical
stream it was measured on and on their pool; and the power figure is the report's own rule."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from benchmarks.gates import per_commit_gates
from protocols import Stream
from replications import PAPERS
from reports import calibration as K
from reports import checks as C

GATES = per_commit_gates(PAPERS)


def test_every_paper_has_its_per_commit_gates():
    names = {name for name, _, _ in GATES}
    assert names == set(PAPERS)  # a full tier's at-least checks, or a smoke paper's synthetic gate


@pytest.mark.parametrize("paper,check,n", GATES, ids=[c.id for _, c, _ in GATES])
def test_per_commit_gate_meets_its_goals_on_every_stream(paper, check, n):
    assert K.gate_shortfalls(check, n) == []


def test_the_guard_fails_a_gate_short_of_its_goals():
    """The AVX2 failure that filed issue 32: rad's synthetic gate at its old 4 seeds."""
    _, rad, _ = next(g for g in GATES if g[0] == "rad")
    short = K.gate_shortfalls(rad, 4)
    assert any("power" in s for s in short)
    one_stream = replace(rad, calibration=rad.calibration[:1])
    assert any("ISA stream" in s for s in K.gate_shortfalls(one_stream, 40))
    few = replace(rad, calibration=tuple(replace(s, lr0=s.lr0[:5]) for s in rad.calibration))
    assert any("lr=0 seeds" in s for s in K.gate_shortfalls(few, 40))
    untrained = replace(rad, calibration=tuple(replace(s, lr0=s.learned) for s in rad.calibration))
    assert any("false pass" in s for s in K.gate_shortfalls(untrained, 40))


@pytest.mark.parametrize("mean,sd,n", [(20.0, 2.2, 4), (19.0, 2.5, 8), (70.0, 13.0, 6), (16.0, 3.0, 10)])
def test_the_exact_power_is_the_at_least_rule_on_normal_seeds(mean, sd, n):
    rng = np.random.default_rng(0)
    draws = rng.normal(mean, sd, (4000, n))
    simulated = np.mean([C.at_least_check(x, 15.0 if mean < 50 else 48.0).verdict == C.REPLICATED for x in draws])
    exact = K.at_least_pass_probability(mean, sd, n, 15.0 if mean < 50 else 48.0)
    assert abs(simulated - exact) < 4 * np.sqrt(exact * (1 - exact) / 4000) + 1e-3


def test_pooling_counts_the_spread_between_streams():
    """Two streams each tight but apart: the pool's sd is wider than either's."""
    _, rad, _ = next(g for g in GATES if g[0] == "rad")
    a = Stream("a", "AVX512", (20.0, 20.5, 19.5) * 4, (1.0, 2.0) * 5, "test")
    b = Stream("b", "AVX2", (17.0, 17.5, 16.5) * 4, (1.0, 2.0) * 5, "test")
    rows = {r["stream"]: r for r in K.gate_streams(replace(rad, calibration=(a, b)), 4)}
    assert rows["pooled"]["sd"] > 3 * max(rows["a"]["sd"], rows["b"]["sd"])
    assert rows["pooled"]["power"] < min(rows["a"]["power"], rows["b"]["power"])
