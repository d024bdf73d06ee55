"""REDQ: tiny real runs (determinism, resume, Q bias logged), bad input through the CLI, the ci
check failing at learning rate 0, the steps-ratio check's censoring, and a CLI smoke run."""

import csv
import json
import math
from pathlib import Path

import pytest

import protocols
from reports import report as rep
from replicate import cli
import replications
from harness.runner import Interrupted, RunSpec, execute
from tests.helpers import eval_rows, interrupting

TINY = {
    "agent": {"hidden": 16, "batch_size": 16, "utd": 2},
    "run": {"random_steps": 100, "seed_frames": 100, "eval_every_frames": 200, "eval_episodes": 1,
            "checkpoint_every_frames": 200, "train_log_every_frames": 100},
}


def spec_for(out: Path, tier="ci", arm="redq", task="Pendulum-v1", seed=0, budget=600, extra=None) -> RunSpec:
    proto = protocols.load_paper("redq")
    s = proto.resolve(tier, arm, task)
    for delta in extra or ():
        s = s.merged(delta)
    settings = s.as_dict()
    run_dir = out / "redq" / tier / arm / task / f"seed_{seed}"
    return RunSpec(paper="redq", tier=tier, arm=arm, task=task, seed=seed, budget=budget, settings=settings,
                   settings_hash=protocols.settings_hash({"settings": settings}), protocol_sha=proto.sha256,
                   run_dir=str(run_dir))


def test_same_seed_twice_gives_identical_eval_csv_with_q_bias(tmp_path):
    a, b = spec_for(tmp_path / "a", extra=[TINY]), spec_for(tmp_path / "b", extra=[TINY])
    assert execute(a, replications.build_trainer, quiet=True) == "ok"
    assert execute(b, replications.build_trainer, quiet=True) == "ok"
    rows = eval_rows(a.run_dir)
    assert rows == eval_rows(b.run_dir)
    assert [int(r["env_steps"]) for r in rows] == [0, 200, 400, 600]
    # G=2 critic updates per env step from the 100th on
    assert int(rows[-1]["updates"]) == 2 * (600 - 100)
    assert all(math.isfinite(float(r["q_bias_mean"])) for r in rows)


def test_resume_after_interrupt_equals_a_straight_run(tmp_path):
    straight = spec_for(tmp_path / "straight", extra=[TINY])
    assert execute(straight, replications.build_trainer, quiet=True) == "ok"
    spec = spec_for(tmp_path / "resumed", extra=[TINY])

    with pytest.raises(Interrupted):  # at 400 env steps, a Pendulum episode boundary
        execute(spec, interrupting(replications.build_trainer, 400), quiet=True)
    assert [int(r["env_steps"]) for r in eval_rows(spec.run_dir)] == [0, 200]
    assert execute(spec, replications.build_trainer, quiet=True) == "ok"
    assert eval_rows(spec.run_dir) == eval_rows(straight.run_dir)


def test_arms_resolve_to_the_papers_configurations():
    proto = protocols.load_paper("redq")
    redq = proto.resolve("paper", "redq", "Hopper-v5").agent
    assert (redq["num_critics"], redq["num_min"], redq["utd"], redq["policy_loss"]) == (10, 2, 20, "mean")
    assert redq["target_entropy"] == -1.0 and proto.budget("paper", "Hopper-v5") == 125_000
    assert proto.budget("paper", "Humanoid-v5") == 300_000
    sac = proto.resolve("paper", "sac", "Ant-v5").agent
    assert (sac["num_critics"], sac["num_min"], sac["utd"], sac["policy_loss"]) == (2, 2, 1, "min")
    assert sac["target_entropy"] == -4.0
    m = {arm: proto.resolve("paper", arm, "Hopper-v5").agent["num_min"] for arm in ("redq-m1.5", "redq-m2.5")}
    assert m == {"redq-m1.5": 1.5, "redq-m2.5": 2.5}
    run = proto.resolve("paper", "redq", "Walker2d-v5").run
    assert (run["random_steps"], run["seed_frames"], run["eval_every_frames"], run["eval_episodes"]) == (5000, 5000, 1000, 1)
    ci = [c for c in proto.checks if "ci" in c.tiers]
    assert len(ci) == 1 and ci[0].kind == "at_least" and ci[0].expected.source.startswith("measured: commit")


# ------------------------------------------------------------------------- bad input, exit 2
def _cli(argv, capsys):
    code = cli.main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("argv, words", [
    (["--arms", "nope"], "unknown arm 'nope'"),
    (["--tasks", "Hopper-v2"], "unknown task 'Hopper-v2'"),
])
def test_unknown_arm_or_task_is_one_line_exit_2(argv, words, capsys):
    code, err = _cli(["redq", "--tier", "ci", "--dry-run", *argv], capsys)
    assert code == 2 and len(err) == 1 and words in err[0]


@pytest.mark.parametrize("delta, words", [
    ("num_critics = 2, num_min = 3", "num_critics (N=2) must be >= num_min (M=3)"),
    ("num_min = 0", "SACConfig.num_min: 0 is outside the allowed range [1, 1000]"),  # its declared range
    ("utd = 0", "SACConfig.utd: 0 is outside the allowed range [1, 10000]"),
    ("dropout = 1.0", "SACConfig.dropout: 1.0 is outside the allowed range [0, 0.999]"),
    ("num_min = 1.5, num_critics = 1", "num_critics (N=1) must be >= num_min (M=1.5)"),
])
def test_invalid_learner_in_a_protocol_arm_is_one_line_exit_2(delta, words, tmp_path, monkeypatch, capsys):
    path = tmp_path / "redq.toml"
    text = (protocols.PROTOCOL_DIR / "redq.toml").read_text()
    path.write_text(text + f'\n[arms.bad]\ndescription = "invalid"\nagent = {{ {delta} }}\n')
    real = protocols.load_paper
    monkeypatch.setattr(protocols, "load_paper", lambda p: protocols.load(path) if p == "redq" else real(p))
    code, err = _cli(["redq", "--tier", "paper", "--arms", "bad", "--tasks", "Hopper-v5", "--seeds", "0",
                      "--dry-run"], capsys)
    assert code == 2 and len(err) == 1 and words in err[0] and "redq/paper/bad/Hopper-v5/seed_0" in err[0]


# -------------------------------------------------------------- the ci check fails at lr 0
@pytest.mark.slow  # `.ci/tiers` runs this control (python -m replicate.lr0_control redq) on every commit
def test_ci_check_is_not_replicated_at_learning_rate_zero(tmp_path):
    """The ci config with lr=0 through the runner and the report. With lr=0 no parameter ever
    moves, so G and the batch size cannot change the outcome; they are cut for speed."""
    proto = protocols.load_paper("redq")
    (check,) = [c for c in proto.checks if "ci" in c.tiers]
    frozen = {"agent": {"lr": 0.0, "utd": 1, "batch_size": 16}, "run": {"eval_every_frames": check.budget}}
    for seed in proto.tiers["ci"].seeds:
        spec = spec_for(tmp_path, task=check.task, seed=seed, budget=check.budget, extra=[frozen])
        assert execute(spec, replications.build_trainer, quiet=True) == "ok"
    report = rep.build(tmp_path / "redq" / "ci")
    (row,) = [r for r in report["checks"] if r["id"] == check.id]
    assert row["verdict"] == "not_replicated", row["reason"]
    assert row["observed"]["value"] < check.threshold


# ---------------------------------------------------------- steps ratio: censored is a bound
def _fake_run(tier_dir: Path, arm: str, seed: int, budget: int, crossing: int | None) -> None:
    d = tier_dir / arm / "Hopper-v5" / f"seed_{seed}"
    d.mkdir(parents=True)
    (d / "manifest.json").write_text(json.dumps({
        "paper": "redq", "tier": "paper", "arm": arm, "task": "Hopper-v5", "seed": seed, "budget": budget,
        "action_repeat": 1, "settings": {"run": {"eval_every_frames": 1000}}}))
    (d / "done.json").write_text(json.dumps({"status": "ok", "env_steps": budget, "wall_s": 1.0}))
    with open(d / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "return_mean"])
        for e in range(0, budget + 1, 1000):
            w.writerow([e, 3600.0 if crossing is not None and e >= crossing else 100.0])


@pytest.mark.parametrize("sac_budget, sac_crossings, verdict", [
    (1_400_000, [900_000, 930_000, 960_000, 915_000, 945_000], "replicated"),
    (125_000, [None] * 5, None),  # a paper-budget sweep: the ratio check needs 1.4M
    (1_400_000, [900_000, None, 960_000, 915_000, 945_000], "inconclusive"),
])
def test_sac_over_redq_steps_ratio(tmp_path, sac_budget, sac_crossings, verdict):
    tier_dir = tmp_path / "redq" / "paper"
    for seed, crossing in enumerate(sac_crossings):
        _fake_run(tier_dir, "sac", seed, sac_budget, crossing)
    for seed, crossing in enumerate([113_000, 116_000, 119_000, 114_500, 117_500]):  # the paper tier's 5 seeds
        _fake_run(tier_dir, "redq", seed, 125_000, crossing)
    report = rep.build(tier_dir)
    rows = {r["id"]: r for r in report["checks"]}
    ratio = rows.get("redq/Hopper-v5/sac-over-redq/steps@3500")
    if verdict is None:
        assert ratio is None and "redq/Hopper-v5/sac/steps@3500" not in rows
        assert report["checks_skipped_budget"] >= 2
        # inside its band, but at 5 seeds (with the borrowed spread, 116k against a 125k budget) the
        # check reads replicated for a REDQ at the paper's value about 5% of the time: not claimed
        hopper = rows["redq/Hopper-v5/redq/steps@3500"]
        assert hopper["verdict"] == "inconclusive" and "not claimed" in hopper["reason"], hopper["reason"]
        assert hopper["operating"]["spread_model"] == "borrowed" and hopper["operating"]["power"] < 0.8
        return
    assert ratio["verdict"] == verdict, ratio["reason"]
    if verdict == "inconclusive":
        assert "1 of 5 sac runs never reached 3500" in ratio["reason"] and "lower bound" in ratio["reason"]


# ------------------------------------------------------------------------------ CLI smoke
def test_cli_smoke_ci_tier_at_a_toy_budget(tmp_path, capsys):
    code = cli.main(["redq", "--tier", "ci", "--budget", "600", "--seeds", "0", "--workers", "1",
                     "--out", str(tmp_path), "--quiet"])
    assert code == 0, capsys.readouterr().err
    tier_dir = tmp_path / "redq" / "ci"
    rows = eval_rows(tier_dir / "redq" / "InvertedPendulum-v5" / "seed_0")
    assert int(rows[-1]["env_steps"]) == 600 and "q_bias_mean" in rows[-1]
    assert (tier_dir / "report.md").exists()
    report = json.loads((tier_dir / "report.json").read_text())
    assert report["q_bias"] and any("v5 in place of" in s or "gymnasium v5" in s for s in report["substitutions"])
