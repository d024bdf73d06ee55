"""Sweeps whose right answer is known, written in the run-directory format and read by
`replicate report`: each case a reviewer once used to fool the report, and what it says now."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.stats

from replicate import cli
from reports import history
from reports import report as rep
from tests.helpers import flat_curve, write_run

BALANCE = "drqv2/cartpole_balance/return@100k"
"""The paper: 987.4 over facebookresearch/drqv2's 10 seeds (sd 13.0), band +-25."""


def like(mean: float, sd: float, n: int) -> list[float]:
    """n returns whose sample mean and sd are exactly ``mean`` and ``sd``."""
    z = scipy.stats.norm.ppf((np.arange(n) + 0.5) / n)
    z = (z - z.mean()) / z.std(ddof=1) if n > 1 else z * 0
    return [round(float(v), 4) for v in mean + sd * z]


def drqv2_sweep(root, finals, tier="nightly", task="cartpole_balance", statuses=None, budget=100_000):
    for seed, final in enumerate(finals):
        status = (statuses or {}).get(seed, "ok")
        curve = flat_curve(final, budget, 20_000)
        if status == "diverged":  # stopped at 60k frames, after its evaluation there
            curve = curve[:4]
        write_run(root, "drqv2", tier, "drqv2", task, seed, curve, status, budget)
    return root / "drqv2" / tier


def row(report, cid):
    return next(r for r in report["checks"] if r["id"] == cid)


@pytest.mark.parametrize("n, verdict", [(2, "inconclusive"), (3, "inconclusive"), (5, "inconclusive"),
                                        (10, "replicated")])
def test_at_the_papers_value(tmp_path, n, verdict):
    """Seeds spread like the paper's own: 2 or 3 cannot decide (the interval is wider than the
    margin, the paper's uncertainty included); 5 fall inside it, but at 5 seeds the check's power
    is under 80%, so its row does not claim the pass; 10 do. Never a false miss."""
    r = row(rep.build(drqv2_sweep(tmp_path, like(987.4, 13.0, n))), BALANCE)
    assert r["verdict"] == verdict, r["reason"]
    if n == 5:
        assert "lies inside the margin" in r["reason"] and "not claimed" in r["reason"]
    assert r["observed"]["interval"].startswith("Welch-Hsu t 95%, ours minus the paper's 10 seeds")
    assert r["judged"].startswith("the margin [-25, 25]") and r["observed"]["asked"] == n
    if verdict == "inconclusive":
        assert r["more_seeds_needed"] and "more seed" in r["reason"]


def test_wholly_below_exits_1(tmp_path, capsys):
    r = row(rep.build(drqv2_sweep(tmp_path, [500.0, 520.0, 480.0, 510.0])), BALANCE)
    assert r["verdict"] == "not_replicated" and "below" in r["reason"]
    assert cli.main(["report", str(tmp_path)]) == 1


def test_far_above(tmp_path):
    r = row(rep.build(drqv2_sweep(tmp_path, [990.0, 991.0, 992.0], task="quadruped_run")),
            "drqv2/quadruped_run/return@100k")
    assert r["verdict"] == "not_replicated" and "counting bug" in r["reason"]


def test_straddling_the_bands_edge_is_inconclusive(tmp_path):
    r = row(rep.build(drqv2_sweep(tmp_path, like(965.0, 10.0, 10))), BALANCE)
    assert r["verdict"] == "inconclusive" and "straddles" in r["reason"]
    assert r["observed"]["difference"]["ci95"][0] < -25 < r["observed"]["difference"]["ci95"][1]


def test_four_of_ten_diverged_is_never_replicated(tmp_path):
    """Before, the 4 diverged seeds were left out and the other 6 replicated."""
    finals = like(987.4, 8.0, 10)
    tier = drqv2_sweep(tmp_path, finals, tier="paper", statuses={s: "diverged" for s in (1, 3, 5, 7)})
    report = rep.build(tier)
    r = row(report, BALANCE)
    assert r["verdict"] == "inconclusive" and r["observed"]["diverged"] == [1, 3, 5, 7], r["reason"]
    assert r["observed"]["seeds"] == 10 and "diverged" in r["reason"]
    assert report["runs"]["diverged"] == 4
    md = (rep.write(tier) and (tier / "report.md").read_text())
    assert "seeds 1, 3, 5, 7 diverged" in md


def test_seven_of_ten_missing_is_named(tmp_path, capsys):
    """A paper-tier sweep that stopped after 3 of its 10 seeds: nothing said so before."""
    tier = drqv2_sweep(tmp_path, like(987.4, 8.0, 3), tier="paper")
    report = rep.build(tier)
    r = row(report, BALANCE)
    assert r["verdict"] == "inconclusive" and "seeds 3, 4, 5, 6, 7, 8, 9 missing" in r["reason"], r["reason"]
    assert r["observed"]["asked"] == 10 and r["observed"]["missing"] == list(range(3, 10))
    assert report["runs"]["missing"] == 7 and {m["seed"] for m in report["missing_runs"]} == set(range(3, 10))
    assert cli.main(["report", str(tmp_path)]) == 0  # inconclusive, not a failure


def test_the_sweeps_own_request_sets_the_seeds_asked(tmp_path):
    """`replicate drqv2 --seeds 0-2` on the paper tier asks for 3 seeds, and says so; a request
    for 0-4 with only 3 written names the 2 missing."""
    tier = drqv2_sweep(tmp_path, like(987.4, 5.0, 3), tier="paper")
    rep.record_request(tier, ["drqv2"], ["cartpole_balance"], [0, 1, 2], 100_000)
    r = row(rep.build(tier), BALANCE)
    assert r["observed"]["asked"] == 3 and not r["observed"]["missing"]
    rep.record_request(tier, ["drqv2"], ["cartpole_balance"], [0, 1, 2, 3, 4], 100_000)
    r = row(rep.build(tier), BALANCE)
    assert r["observed"]["missing"] == [3, 4] and r["verdict"] == "inconclusive"


def test_an_unfinished_run_is_named(tmp_path):
    tier = drqv2_sweep(tmp_path, like(987.4, 5.0, 5), statuses={4: "running"})
    r = row(rep.build(tier), BALANCE)
    assert r["verdict"] == "inconclusive" and "seed 4 unfinished" in r["reason"]


REDQ_STEPS = "redq/Hopper-v5/redq/steps@3500"
"""REDQ's Hopper: 116k steps to 3500 (Wu et al. 2021 Table), band [58k, 174k]; the nightly
tier's budget is Hopper's 125k, so the band reaches past the budget."""


def redq_sweep(root, crossings, budget=125_000):
    for seed, c in enumerate(crossings):
        curve = [(f, 3600.0 if c is not None and f >= c else 500.0) for f in range(0, budget + 1, 5_000)]
        write_run(root, "redq", "nightly", "redq", "Hopper-v5", seed, curve, budget=budget)
    return root / "redq" / "nightly"


def test_steps_one_of_two_censored(tmp_path):
    """Before: the censored seed counted as crossing at the budget, and the check replicated."""
    r = row(rep.build(redq_sweep(tmp_path, [100_000, None])), REDQ_STEPS)
    assert r["verdict"] == "inconclusive" and r["observed"]["censored"] == 1, r["reason"]
    assert ">125k" in r["reason"]


def test_steps_none_crossing_with_the_band_past_the_budget_is_not_a_miss(tmp_path, capsys):
    """Before: 'not replicated', exit 1, though the paper's band reaches past the budget."""
    tmp = tmp_path / "many"
    r = row(rep.build(redq_sweep(tmp, [None] * 6)), REDQ_STEPS)
    assert r["verdict"] == "inconclusive" and "stops short of deciding" in r["reason"], r["reason"]
    assert r["observed"]["display"] == ">125k"
    assert cli.main(["report", str(tmp)]) == 0


def test_steps_five_of_ten_censored(tmp_path):
    """drqv2 cartpole_balance: the paper's seeds cross 790 at a median of 40k (band [20k, 75k]);
    half of ours never do by the check's 75k: our median may lie beyond it."""
    for seed in range(10):
        cross = 40_000 if seed < 5 else None
        curve = [(f, 900.0 if cross is not None and f >= cross else 300.0) for f in range(0, 100_001, 10_000)]
        write_run(tmp_path, "drqv2", "paper", "drqv2", "cartpole_balance", seed, curve, budget=100_000)
    r = row(rep.build(tmp_path / "drqv2" / "paper"), "drqv2/cartpole_balance/steps_to_790")
    assert r["verdict"] == "inconclusive" and r["observed"]["censored"] == 5, r["reason"]
    assert "Bonferroni" in r["observed"]["interval"]


def test_two_against_two_seeds_one_percent_apart_show_no_ordering(tmp_path):
    """Before: P = 1 [1, 1], an ordering 'shown' by four runs 1% apart."""
    for arm, finals in (("droq", [1010.0, 1020.0]), ("sac-utd20", [1000.0, 1005.0])):
        for seed, final in enumerate(finals):
            write_run(tmp_path, "droq", "nightly", arm, "ant", seed, flat_curve(final, 100_000, 10_000))
    r = row(rep.build(tmp_path / "droq" / "nightly"), "nightly-ant-droq-beats-sac-utd20")
    assert r["verdict"] == "inconclusive" and "no ordering can be shown with 2 against 2 seeds" in r["reason"]
    assert r["observed"]["value"] == 1.0 and r["observed"]["ci95"] == [None, None]


def test_against_compares_like_with_like(tmp_path, capsys):
    """A 100k sweep against a 500k one is 'not comparable', not a regression."""
    drqv2_sweep(tmp_path / "short", like(900.0, 5.0, 2))
    drqv2_sweep(tmp_path / "long", like(990.0, 5.0, 2), budget=500_000)
    assert cli.main(["report", str(tmp_path / "short"), "--against", str(tmp_path / "long")]) == 0
    out = capsys.readouterr().out
    assert "not comparable" in out and "budget differs" in out and "REGRESSION" not in out


def test_against_flags_a_newly_diverged_seed(tmp_path, capsys):
    drqv2_sweep(tmp_path / "before", like(987.0, 5.0, 3))
    drqv2_sweep(tmp_path / "after", like(987.0, 5.0, 3), statuses={2: "diverged"})
    assert history.compare_dirs(tmp_path / "after", tmp_path / "before") == 1
    assert "newly diverged or failed: seed 2" in capsys.readouterr().out


def test_against_regression_and_noise(tmp_path, capsys):
    drqv2_sweep(tmp_path / "good", like(988.0, 2.0, 4))
    drqv2_sweep(tmp_path / "bad", like(600.0, 10.0, 4))
    drqv2_sweep(tmp_path / "same", like(986.0, 3.0, 4))
    assert history.compare_dirs(tmp_path / "bad", tmp_path / "good") == 1
    assert "REGRESSION" in capsys.readouterr().out
    assert history.compare_dirs(tmp_path / "good", tmp_path / "bad") == 0
    assert "improvement" in capsys.readouterr().out
    assert history.compare_dirs(tmp_path / "same", tmp_path / "good") == 0
    assert "no change" in capsys.readouterr().out


def test_report_rows_show_the_rule_used(tmp_path):
    tier = drqv2_sweep(tmp_path, like(987.4, 5.0, 5))
    rep.write(tier)
    data = json.loads((tier / "report.json").read_text())
    r = row(data, BALANCE)
    assert {"judged", "verdict", "reason"} <= set(r)
    assert {"interval", "asked", "diverged", "missing", "unfinished", "difference"} <= set(r["observed"])
    md = (tier / "report.md").read_text()
    assert "| judged against |" in md and "Welch-Hsu t 95%" in md and "5 of 5" in md


def test_a_no_change_row_states_the_drop_it_would_have_flagged(tmp_path, capsys):
    drqv2_sweep(tmp_path / "a", like(986.0, 3.0, 4))
    drqv2_sweep(tmp_path / "b", like(987.0, 4.0, 4))
    assert history.compare_dirs(tmp_path / "a", tmp_path / "b") == 0
    out = capsys.readouterr().out
    assert "no change" in out and "a drop of" in out and "would be flagged 80% of the time" in out


@pytest.mark.parametrize("rows", [1, 3])
def test_the_stated_detectable_drop_is_flagged_80_percent_of_the_time(rows):
    """Simulated nights at the stated drop on every row: the first row flagged about 80% of the
    time (Holm's first step is the bound, so at least 80%), and a drop half as large far less."""
    rng = np.random.default_rng(7)
    n, sd = 5, 10.0

    def night(drop):
        new, old = [], {}
        for t in range(rows):
            base = {"tier": "nightly", "arm": "a", "task": f"t{t}", "metric": "return@1", "budget": 1,
                    "protocol_sha256": "p", "checks": "c", "diverged_seeds": [], "failed_seeds": [],
                    "seeds": n, "value": 0.0, "ci_lo": 0.0, "ci_hi": 0.0}
            old[("nightly", "a", f"t{t}")] = {**base, "values": list(rng.normal(0, sd, n))}
            new.append({**base, "values": list(rng.normal(-drop, sd, n))})
        return history.compare(new, old)

    # the figure a row states depends on its own seeds' spread; at sd as drawn, its expectation:
    stated = float(np.median([night(0.0)[0]["detectable_drop_80"] for _ in range(100)]))
    hit = np.mean([night(stated)[0]["change"] == "regression" for _ in range(250)])
    half = np.mean([night(stated / 2)[0]["change"] == "regression" for _ in range(250)])
    assert 0.70 <= hit <= 0.97, (hit, half)
    assert half < 0.6, half


def test_the_false_regression_rate_runs_the_real_comparison():
    """reports.history.false_regression_rate (the bench's figure) on a few nights: Holm keeps
    any false alarm rare, one test per row at 5% raises it."""
    from reports import calibration as K

    rng = np.random.default_rng(3)
    holm = history.false_regression_rate(8, 3, 150, rng)
    per_row = history.false_regression_rate(8, 3, 150, rng, holm=False)
    assert holm <= 0.08 and per_row > holm
