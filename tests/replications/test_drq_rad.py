"""DrQ and RAD through the real command line at a toy size; their protocols; the lr = 0 control."""

import csv
import json
from pathlib import Path

import pytest

import protocols
from protocols import derive
from replicate import cli
import replications
from harness.runner import RunSpec, execute
from reports import checks as C

# the toy runs update from agent step 100, inside the first 125-step episode, where DrQ-v2's official
# buffer has no ended episode to draw from (protocols/drqv2.toml replay_open_episode = false); these
# tests are about the harness, so they draw from the open episode (tests/harness/test_official_pixel_loop.py
# pins the official rule)
TINY_RUN = {"seed_frames": 800, "random_steps": 50, "eval_every_frames": 1000, "eval_episodes": 1,
            "checkpoint_every_frames": 1000, "train_log_every_frames": 500, "replay_open_episode": True}
TINY_AGENT = {"batch_size": 8, "hidden_dim": 16, "feature_dim": 8, "filters": 4}


def shrink(settings: protocols.Settings) -> protocols.Settings:
    """The same run at a toy size: 24x24 frames (28 rendered before a crop, a 32 canvas for a
    translate), tiny networks, one evaluation episode at the start and at 1000 env steps (one episode)."""
    env = {"image_size": 24, "action_repeat": 8, "shadow_size": 256, "shadows": False}
    agent = dict(TINY_AGENT)
    if "render_size" in settings.env:
        env["render_size"] = 28
        agent["image_size"] = 32 if "translate" in settings.agent.get("augmentations", ()) else 24
    elif "image_size" in settings.agent:
        agent["image_size"] = 24
    return settings.merged({"env": env, "agent": agent, "run": TINY_RUN})


@pytest.fixture
def toy(monkeypatch):
    real = protocols.Protocol.resolve
    monkeypatch.setattr(protocols.Protocol, "resolve", lambda self, *a: shrink(real(self, *a)))


def eval_rows(run_dir: Path) -> list[dict]:
    with (run_dir / "eval.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("paper,arms", [
    ("drq", ["drq", "drq-k1m1", "pixel-sac"]),
    ("rad", ["rad-crop", "rad-translate", "pixel-sac", "rad-window", "rad-crop-grayscale"]),
    ("drqv2", ["sac"]),
])
def test_every_arm_runs_end_to_end_through_the_cli(paper, arms, toy, tmp_path, capsys):
    code = cli.main([paper, "--tier", "paper", "--tasks", "cartpole_swingup", "--arms", *arms, "--seeds", "0",
                     "--budget", "1000", "--workers", "1", "--out", str(tmp_path), "--quiet"])
    assert code == 0, capsys.readouterr().err
    for arm in arms:
        run = tmp_path / paper / "paper" / arm / "cartpole_swingup" / "seed_0"
        done = json.loads((run / "done.json").read_text())
        assert done["status"] == "ok" and done["env_steps"] == 1000 and done["agent_steps"] == 125
        rows = eval_rows(run)
        assert [int(r["env_steps"]) for r in rows] == [0, 1000]
        every = 2 if paper == "drqv2" else 1  # DrQ-v2 updates every 2 agent steps, DrQ and RAD every step
        assert int(rows[-1]["updates"]) == -(-(125 - 800 // 8) // every)  # at agent steps 100, 100 + every, ..., 124
        manifest = json.loads((run / "manifest.json").read_text())
        assert manifest["action_repeat"] == 8
    assert (tmp_path / paper / "paper" / "report.json").exists()


def test_protocols_state_the_papers_settings():
    drq, rad = protocols.load_paper("drq"), protocols.load_paper("rad")
    repeats = {"finger_spin": 2, "cartpole_swingup": 8, "reacher_easy": 4, "cheetah_run": 4, "walker_walk": 2,
               "ball_in_cup_catch": 4}
    for proto in (drq, rad):
        assert proto.tiers["paper"].budget == 500_000 and len(proto.tiers["paper"].seeds) == 10
        assert set(proto.tiers["paper"].tasks) == set(repeats)
        for task, ar in repeats.items():
            s = proto.resolve("paper", proto.tiers["paper"].arms[0], task)
            assert s.env["action_repeat"] == ar and s.run["seed_frames"] == 1000 * ar
        assert proto.band_rule
    d = drq.resolve("paper", "drq", "walker_walk").agent
    assert (d["num_target_augs"], d["num_q_augs"], d["batch_size"], d["lr"]) == (2, 2, 512, 1e-3)
    k1 = drq.resolve("paper", "drq-k1m1", "walker_walk").agent
    assert (k1["num_target_augs"], k1["num_q_augs"]) == (1, 1)
    r = rad.resolve("paper", "rad-crop", "walker_walk")
    assert r.env["render_size"] == 100 and r.agent["image_size"] == 84 and r.agent["encoder_tau"] == 0.05
    assert rad.resolve("paper", "rad-translate", "walker_walk").agent["image_size"] == 108
    # Unverified RAD cells never gate; every expected number has a source.
    for c in rad.checks:
        assert c.expected.source
        if "UNVERIFIED" in c.expected.source:
            assert not c.required
    kinds = {c.kind for c in drq.checks}
    assert {"value", "ordering", "steps_to_threshold"} <= kinds
    assert any(c.kind == "ordering" and c.other_arm == "drq-k1m1" for c in drq.checks)
    assert any(c.kind == "ordering" and c.arm == "rad-crop" for c in rad.checks)


def test_drq_expected_file_is_what_the_curves_give():
    path = Path(protocols.PROTOCOL_DIR) / "drq_expected.toml"
    assert path.read_text() == derive.render("drq")


def test_drqv2_sac_arm_runs_the_pixel_sac_agent():
    from agents.pixel_sac import PixelSACConfig
    from harness.paper import Parts
    from harness.sweep import plan
    from replications import PAPERS

    _, runs = plan(PAPERS["drqv2"], "paper", "/tmp/unused", None, ["sac"], ["cheetah_run"], (0,))
    cfg = Parts(PAPERS["drqv2"], runs[0].spec).agent_config
    assert isinstance(cfg, PixelSACConfig) and runs[0].spec.learner == "drq"
    assert (cfg.num_target_augs, cfg.num_q_augs, cfg.lr) == (2, 2, 1e-4)


@pytest.mark.parametrize("paper,arm", [("drq", "drq"), ("rad", "rad-crop")])
def test_the_lr_zero_control_is_the_initial_policy_at_every_evaluation(paper, arm, tmp_path):
    """The ci tier's settings at lr = alpha_lr = 0: after updates, evaluation i of the run equals the
    initial agent evaluated with index i. This is why the lr = 0 control curve in the READMEs can be
    measured by evaluating the initial agent, without its (useless but costly) updates, and why a ci
    check's threshold must lie above the initial policy's returns."""
    proto = protocols.load_paper(paper)
    task = proto.tiers["ci"].tasks[0]
    s = proto.resolve("ci", arm, task).merged({"agent": {"lr": 0.0, "alpha_lr": 0.0}, "env": {"shadows": False},
                                                "run": {"eval_episodes": 1, "eval_every_frames": 2400}}).as_dict()
    spec = RunSpec(paper=paper, tier="ci", arm=arm, task=task, seed=0, budget=s["run"]["seed_frames"] + 400,
                   settings=s, settings_hash=protocols.settings_hash({"settings": s}), protocol_sha=proto.sha256,
                   run_dir=str(tmp_path / "seed_0"))
    assert execute(spec, replications.build_trainer, quiet=True) == "ok"
    rows = eval_rows(tmp_path / "seed_0")
    assert [int(r["env_steps"]) for r in rows] == [0, 2400] and int(rows[-1]["updates"]) == 50
    fresh = replications.build_trainer(spec)
    fresh.evaluations = 1
    assert fresh.evaluate()["return_mean"] == pytest.approx(float(rows[-1]["return_mean"]), rel=1e-5)
    fresh.close()


# slow: `.ci/tiers` runs this control in full (python -m replicate.lr0_control) on every commit;
# the nightly job runs the slow tests (docs/nightly/run-nightly.sh).
@pytest.mark.slow
@pytest.mark.parametrize("paper,arm", [("drq", "drq"), ("rad", "rad-crop")])
def test_the_ci_check_fails_at_learning_rate_zero(paper, arm, tmp_path):
    """The lr = 0 control on the ci tier's seeds at the ci check's last evaluation (by the
    equivalence above: the initial agent at that evaluation index) does not pass the ci check
    (a gate passes only when replicated). The check averages 80k-100k; at lr 0 each of those
    evaluations is the same network on other episodes (47-49 and 0.2-0.3 for DrQ's seeds 0 and
    1), so the last one stands for the window here, and `.ci/tiers` runs the whole control
    (python -m replicate.lr0_control) on every commit. DrQ's control is decisively not
    replicated; RAD's untrained seeds reach 125 (seeds 4 and 5), so at 6 seeds its interval can
    come near the threshold (130) and read inconclusive: not passed, but not shown false either."""
    proto = protocols.load_paper(paper)
    (check,) = [c for c in proto.checks if "ci" in c.tiers]
    task = proto.tiers["ci"].tasks[0]
    s = proto.resolve("ci", arm, task).merged({"agent": {"lr": 0.0, "alpha_lr": 0.0}}).as_dict()
    _, frames = protocols.metric_span(check.metric)
    every = s["run"]["eval_every_frames"]
    finals = []
    for seed in proto.tiers["ci"].seeds:
        spec = RunSpec(paper=paper, tier="ci", arm=arm, task=task, seed=seed, budget=check.budget, settings=s,
                       settings_hash="", protocol_sha=proto.sha256, run_dir=str(tmp_path))
        trainer = replications.build_trainer(spec)
        trainer.evaluations = frames // every
        finals.append(trainer.evaluate()["return_mean"])
        trainer.close()
    res = C.at_least_check(finals, check.threshold, check.statistic, check.min_seeds)
    assert res.verdict != C.REPLICATED, res.reason
    if paper == "drq":
        assert res.verdict == C.NOT_REPLICATED, res.reason
