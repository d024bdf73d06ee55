"""Wattanawong & Mo 2022 / DroQ replication: protocol overrides, the UTD schedule end to end, CLI smoke runs on
both trainers (MuJoCo and driving with a = 3 collectors), the CARLA task's one-line failure, and
the ci check failing at learning rate 0. Penalties and spectral norm are tested in test_sac.py."""

from __future__ import annotations

import csv
import importlib.util
import json
import socket
import subprocess
import sys
import types
from pathlib import Path

import psutil
import pytest

import protocols
from replicate import cli
from replications import droq
from harness.collectors import utd_at
from harness.paper import Parts
from replications.droq import DroQCollectorTrainer
from harness.runner import RunSpec, execute

REPO = Path(__file__).resolve().parents[2]
MUJOCO = ("hopper", "walker2d", "ant", "humanoid")


def spec_for(tmp: Path, tier: str, arm: str, task: str, seed: int = 0, budget: int | None = None,
             extra: dict | None = None) -> RunSpec:
    proto = protocols.load_paper("droq")
    s = proto.resolve(tier, arm, task)
    if extra:
        s = s.merged(extra)
    settings = s.as_dict()
    return RunSpec(paper="droq", tier=tier, arm=arm, task=task, seed=seed,
                   budget=budget if budget is not None else proto.budget(tier, task), settings=settings,
                   settings_hash=protocols.settings_hash({"settings": settings}), protocol_sha=proto.sha256,
                   run_dir=str(tmp / "droq" / tier / arm / task / f"seed_{seed}"))


def rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------------- protocol
def test_droq_dropout_rates_resolve_per_task():
    proto = protocols.load_paper("droq")
    want = {"hopper": 0.0001, "walker2d": 0.005, "ant": 0.01, "humanoid": 0.1, "racetrack_a3": 0.001}
    for task, rate in want.items():
        agent = proto.resolve("paper", "droq", task).agent
        assert agent["dropout"] == rate and agent["layer_norm"] is True, task
        assert proto.resolve("paper", "droq-0.01", task).agent["dropout"] == 0.01
        assert proto.resolve("paper", "sac-utd20", task).agent["dropout"] == 0.0
        assert proto.arms["droq"].task_sources.get(task), task
    # the arm's own rate where it has no per-task delta; the tier still applies last
    ci = proto.resolve("ci", "droq", "pendulum").agent
    assert ci["dropout"] == 0.01 and ci["utd"] == 3 and ci["hidden"] == 64


def test_arms_resolve_to_the_study_configs():
    proto = protocols.load_paper("droq")
    r = lambda arm, task="ant": proto.resolve("paper", arm, task).agent  # noqa: E731
    assert (r("sac")["utd"], r("sac-utd20")["utd"]) == (1, 20)
    assert (r("redq")["num_critics"], r("redq-n5")["num_critics"], r("redq")["num_min"]) == (10, 5, 2)
    assert r("sn")["spectral_norm_layer"] == -2 and r("l2-0.001")["l2"] == 0.001 and r("l1-0.5")["l1"] == 0.5
    # the REDQ codebase's actor loss on the ensemble mean for every MuJoCo arm; PARL's min on driving
    assert all(r(a)["policy_loss"] == "mean" for a in proto.arms)
    assert r("sac", "racetrack_a3")["policy_loss"] == "min" and r("redq", "racetrack_a1")["policy_loss"] == "mean"
    assert all(proto.resolve("paper", "sac", t).env["full_observation"] for t in MUJOCO)
    # on driving tasks the agent's G moves into the collector trainer's schedule
    spec = spec_for(Path("/tmp"), "paper", "redq", "racetrack_a3")
    assert Parts(droq.PAPER, spec).agent_config.utd == 1
    assert DroQCollectorTrainer.collector_config(Parts(droq.PAPER, spec)).utd_schedule == ((0, 20),)
    a1 = Parts(droq.PAPER, spec_for(Path("/tmp"), "paper", "sac", "racetrack_a1"))
    assert DroQCollectorTrainer.collector_config(a1).num_collectors == 1


def test_arm_task_delta_with_an_unknown_task_names_the_key(tmp_path):
    src = (Path(protocols.PROTOCOL_DIR) / "droq.toml").read_text()
    bad = src.replace("[arms.droq.tasks.hopper]", "[arms.droq.tasks.hoper]", 1)
    (tmp_path / "droq.toml").write_text(bad)
    with pytest.raises(protocols.ProtocolError, match=r"droq.toml: arms.droq.tasks.hoper: unknown task 'hoper'"):
        protocols.load(tmp_path / "droq.toml")


# ---------------------------------------------------------------------------- UTD schedule
TINY = {"agent": {"hidden": 16, "batch_size": 16},
        "run": {"seed_frames": 100, "random_steps": 100, "eval_every_frames": 300, "eval_episodes": 1,
                "train_log_every_frames": 50, "checkpoint_every_frames": 10_000, "replay_size": 2000}}


def test_utd_schedule_arm_is_followed_end_to_end(tmp_path):
    schedule = [[0, 2], [250, 0], [400, 3]]
    extra = {**TINY, "run": {**TINY["run"], "utd_schedule": schedule}}
    spec = spec_for(tmp_path, "ci", "sac-utd-schedule", "pendulum", budget=600, extra=extra)
    assert execute(spec, droq.PAPER.build_trainer, quiet=True) == "ok"
    run = Path(spec.run_dir)
    sched = [tuple(x) for x in schedule]
    # one update call before each env step j >= seed_frames, taking utd_at(j) critic steps
    expected = lambda e: sum(utd_at(j, sched) for j in range(100, e))  # noqa: E731
    logged = [(int(r["env_steps"]), int(r["updates"])) for r in rows(run / "train.csv")]
    assert len(logged) == 12 and logged == [(e, expected(e)) for e, _ in logged]
    done = json.loads((run / "done.json").read_text())
    assert done["updates"] == expected(600) == droq.PAPER.plan_figures(spec)["updates"] == 300 + 0 + 600


# ------------------------------------------------------------------------------- CLI smoke
def test_cli_smoke_mujoco_arm_writes_costs_and_report(tmp_path):
    p = subprocess.run([sys.executable, "-m", "replicate.cli", "droq", "--tier", "ci", "--arms", "droq",
                        "--budget", "1200", "--seeds", "0", "--out", str(tmp_path), "--quiet"],
                       cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    run = tmp_path / "droq" / "ci" / "droq" / "pendulum" / "seed_0"
    done = json.loads((run / "done.json").read_text())
    assert done["status"] == "ok" and done["env_steps"] == 1200 and done["updates"] == 3 * 200
    cost = done["cost"]
    assert cost["collect_s"] > 0 and cost["update_s"] > 0 and cost["updates_per_s"] > 0
    assert done["parameters"]["critic"] > done["parameters"]["actor"] > 0 and done["peak_rss_bytes"] > 2**20
    md = (tmp_path / "droq" / "ci" / "report.md").read_text()
    assert "## Cost" in md and "| pendulum | droq | 1 |" in md
    assert json.loads((tmp_path / "droq" / "ci" / "report.json").read_text())["costs"][0]["arm"] == "droq"


def _live_children() -> list[psutil.Process]:
    out = []
    for c in psutil.Process().children(recursive=True):
        try:
            if c.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(c.cmdline()):
                out.append(c)
        except psutil.NoSuchProcess:
            pass
    return out


@pytest.mark.skipif(importlib.util.find_spec("highway_env") is None, reason="highway-env not installed")
def test_cli_smoke_driving_arm_with_three_collectors(tmp_path, capsys):
    args = ["droq", "--tier", "ci", "--arms", "droq", "--tasks", "racetrack_a3", "--budget", "1200",
            "--seeds", "0", "--out", str(tmp_path), "--quiet"]
    assert cli.main(args) == 0, capsys.readouterr().err
    assert _live_children() == []  # every collector joined
    run = tmp_path / "droq" / "ci" / "droq" / "racetrack_a3" / "seed_0"
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["settings"]["run"]["num_collectors"] == 3 and manifest["settings"]["agent"]["dropout"] == 0.001
    done = json.loads((run / "done.json").read_text())
    spec = spec_for(tmp_path, "ci", "droq", "racetrack_a3", budget=1200)
    # 400 rounds of 3 transitions; after the 1000-transition warm-up, 3 updates per round
    assert done["status"] == "ok" and done["env_steps"] == 1200
    assert done["updates"] == droq.PAPER.plan_figures(spec)["updates"] == 3 * (400 - 333)
    assert done["cost"]["broadcast_s"] > 0 and done["cost"]["update_s"] > 0 and done["collectors_rss_bytes"] > 0


# ------------------------------------------------------------------------------------ CARLA
def _port_free(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


@pytest.mark.parametrize("package", [False, True])
def test_carla_task_without_a_server_is_exit_2_in_one_line(package, tmp_path, monkeypatch, capsys):
    if not _port_free(2000):
        pytest.skip("something listens on localhost:2000")
    monkeypatch.setitem(sys.modules, "carla", types.ModuleType("carla") if package else None)
    code = cli.main(["droq", "--tier", "ci", "--tasks", "carla_lane", "--arms", "sac", "--seeds", "0",
                     "--out", str(tmp_path)])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    want = "no CARLA server answered at localhost:2000" if package else "'carla' client package is not installed"
    assert want in lines[0] and "droq/ci/sac/carla_lane/seed_0" in lines[0]
    assert not (tmp_path / "droq").exists()  # refused before any run started


# --------------------------------------------------------------------------------- ci gate
def test_ci_check_fails_at_learning_rate_zero(tmp_path, capsys):
    """The real control (python -m replicate.lr0_control droq): the ci tier's gated arm with lr 0
    and no gradient steps, evaluations only; every required ci check must come out not replicated."""
    from replicate import lr0_control as control

    assert any(c.required and "ci" in c.tiers for c in protocols.load_paper("droq").checks)
    assert control.main(["droq", "--out", str(tmp_path)]) == 0, capsys.readouterr().err
    report = json.loads((tmp_path / "droq" / "ci" / "report.json").read_text())
    required = [c for c in report["checks"] if c["required"]]
    assert required and all(c["verdict"] == "not_replicated" for c in required)
    dones = [json.loads(p.read_text()) for p in tmp_path.glob("droq/ci/*/pendulum/seed_*/done.json")]
    gated = {c.arm for c in protocols.load_paper("droq").checks if c.required and "ci" in c.tiers}
    n = len(protocols.load_paper("droq").tiers["ci"].seeds)
    assert len(dones) == n * len(gated) and all(d["updates"] == 0 for d in dones)


@pytest.mark.parametrize("collectors,budget,seed_frames,schedule", [
    (3, 1200, 1000, [[0, 3]]), (3, 1201, 999, [[0, 20], [50, 5], [600, 1]]), (4, 1000, 0, [[0, 2], [8, 0], [9, 7]]),
    (1, 500, 100, [[0, 20], [100, 5], [150, 1]]), (7, 50, 49, [[0, 1], [49, 2], [56, 3]]),
])
def test_planned_updates_of_parallel_collectors_count_each_rounds_utd(collectors, budget, seed_frames, schedule,
                                                                        tmp_path):
    """The count per schedule entry (closed form, one term an entry) equals a round-by-round sum."""
    spec = spec_for(tmp_path, "ci", "droq", "racetrack_a3", budget=budget)
    spec.settings["run"].update(num_collectors=collectors, seed_frames=seed_frames, utd_schedule=schedule)
    rounds = range(collectors, budget + collectors, collectors)  # env steps at the end of each round
    assert droq.PAPER.plan_figures(spec)["updates"] == sum(utd_at(s, schedule) for s in rounds if s >= seed_frames)
