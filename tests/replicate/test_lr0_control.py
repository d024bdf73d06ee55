"""The lr=0 control plans the ci tier with learning disabled, in its own directory."""

from replicate import lr0_control as control


def test_control_disables_learning_and_skips_pointless_updates(tmp_path):
    runs = control.control_runs("drqv2", str(tmp_path))
    assert runs
    for r in runs:
        assert r.spec.tier == "ci" and r.spec.arm == "drqv2"
        assert r.spec.settings["agent"]["lr"] == 0.0
        assert r.spec.settings["run"]["seed_frames"] == r.spec.budget
        assert r.spec.run_dir.startswith(str(tmp_path))


def test_gates_pass_only_when_every_required_gate_replicated(tmp_path, capsys):
    """`--gates`: CI is red unless the ci gates read replicated; inconclusive has shown nothing."""
    from reports import report as rep
    from tests.helpers import write_run

    def ci_sweep(root, finals):
        for seed, final in enumerate(finals):
            write_run(root, "redq", "ci", "redq", "InvertedPendulum-v5", seed, [(0, 5.0), (1000, final)])
        rep.write(root / "redq" / "ci")

    gate = next(c for c in control.protocols.load_paper("redq").checks if "ci" in c.tiers and c.required)
    n = len(control.protocols.load_paper("redq").tiers["ci"].seeds)
    ci_sweep(tmp_path / "learns", [gate.threshold + 20 + i for i in range(n)])
    assert control.gates_pass(tmp_path / "learns" / "redq" / "ci") == 0
    ci_sweep(tmp_path / "noisy", [gate.threshold + (60 if i % 2 else -40) for i in range(n)])
    assert control.gates_pass(tmp_path / "noisy" / "redq" / "ci") == 1
    assert "did not pass" in capsys.readouterr().err


def test_the_evaluation_only_control_writes_what_a_full_lr0_run_writes(tmp_path):
    """With lr 0 and no gradient step the agent never changes and evaluation has its own env
    seeded by the evaluation index: skipping the collection must leave every evaluation equal."""
    from dataclasses import replace

    import replications
    from harness.runner import execute
    from tests.helpers import TINY, eval_rows, tiny_spec

    spec = tiny_spec(tmp_path / "full", budget=2400, extra={"agent": {"lr": 0.0}, "run": {"seed_frames": 2400}})
    assert spec.settings["agent"]["lr"] == 0.0 and TINY["run"]["eval_every_frames"] == 1000
    assert execute(spec, replications.build_trainer, quiet=True) == "ok"
    quick = replace(spec, run_dir=str(tmp_path / "quick" / "seed_0"))
    assert control._runs_evaluations_only(quick)
    assert control.evaluate_untouched(quick) == "ok"
    full, fast = eval_rows(spec.run_dir), eval_rows(quick.run_dir)
    assert [r["env_steps"] for r in full] == ["0", "1000", "2000", "2400"]
    assert [r["env_steps"] for r in fast] == ["2400"]  # the gate (return@100k) reads the evaluation nearest 100k
    by_frames = {r["env_steps"]: r for r in full}
    assert all(r == by_frames[r["env_steps"]] for r in fast)
    assert control.evaluation_frames(100_000, 20_000, 8) == [0, 20_000, 40_000, 60_000, 80_000, 100_000]
    assert control.evaluation_frames(1000, 300, 8) == [0, 304, 600, 904, 1000]


def test_the_control_runs_only_the_arms_its_gates_read():
    runs = control.control_runs("lidar", "unused")
    assert runs and {r.spec.arm for r in runs} == {"random"}


def test_the_control_evaluates_what_the_gates_read(tmp_path, monkeypatch):
    """Only the evaluations a ci check reads (and the last); every one where a check is not read
    at named frames (steps to threshold)."""
    frames = control.evaluation_frames(100_000, 10_000, 8)
    drqv2 = control.control_runs("drqv2", str(tmp_path))[0].spec  # return@100000
    assert control.gate_frames(drqv2, frames) == [100_000]
    for paper in ("drq", "rad"):  # return@80000..100000, a window's mean
        spec = control.control_runs(paper, str(tmp_path))[0].spec
        assert control.gate_frames(spec, frames) == [80_000, 90_000, 100_000]
    from dataclasses import replace
    from types import SimpleNamespace

    steps = SimpleNamespace(tiers=("ci",), task=drqv2.task, arm="drqv2", other_arm=None,
                            kind="steps_to_threshold", metric="steps_to_threshold@500")
    paper = SimpleNamespace(protocol=lambda: SimpleNamespace(checks=[steps]))
    monkeypatch.setitem(control.PAPERS, "toy", paper)
    assert control.gate_frames(replace(drqv2, paper="toy"), frames) == frames


def test_the_lidar_control_may_skip_training_and_writes_what_a_full_lr0_run_writes(tmp_path):
    """Random rays train nothing but the mapper, and at mapper lr 0 Adam's step is exactly 0:
    every evaluation of a full lr=0 run equals the evaluations-only one; at the real lr it may not
    skip (the learning run is the gate)."""
    from dataclasses import replace

    import replications
    from harness.runner import RunSpec, execute
    from tests.harness.test_trainer_contract import CASES
    from tests.helpers import eval_rows

    arm, task, delta, budget, _ = CASES["lidar"]
    proto = control.protocols.load_paper("lidar")

    def spec(where, lr):
        s = proto.resolve("ci", arm, task).merged(delta).merged(
            {"agent": {"mapper_lr": lr}, "env": {"cache_dir": str(tmp_path / "cache")}}).as_dict()
        return RunSpec(paper="lidar", tier="ci", arm=arm, task=task, seed=0, budget=budget, settings=s,
                       settings_hash=control.protocols.settings_hash({"settings": s}), protocol_sha=proto.sha256,
                       run_dir=str(tmp_path / where / "seed_0"), learner=proto.arms[arm].learner)

    full = spec("full", 0.0)
    assert execute(full, replications.build_trainer, quiet=True) == "ok"
    quick = replace(full, run_dir=str(tmp_path / "quick" / "seed_0"))
    assert control._runs_evaluations_only(quick)
    assert not control._runs_evaluations_only(spec("learning", 3e-3))
    assert control.evaluate_untouched(quick) == "ok"
    drop = ("wall_s", "updates")  # the full run counts mapper updates it made at lr 0
    slow, fast = eval_rows(full.run_dir, drop), eval_rows(quick.run_dir, drop)
    by_frames = {r["env_steps"]: r for r in slow}
    assert fast and all(r == by_frames[r["env_steps"]] for r in fast)
    assert len({r["return_mean"] for r in slow}) == 1  # untouched: every evaluation the same
