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
    assert [r["env_steps"] for r in full] == [r["env_steps"] for r in fast] == ["0", "1000", "2000", "2400"]
    assert [r["return_mean"] for r in full] == [r["return_mean"] for r in fast]
    assert control.evaluation_frames(100_000, 20_000, 8) == [0, 20_000, 40_000, 60_000, 80_000, 100_000]
    assert control.evaluation_frames(1000, 300, 8) == [0, 304, 600, 904, 1000]


def test_the_control_runs_only_the_arms_its_gates_read():
    runs = control.control_runs("lidar", "unused")
    assert runs and {r.spec.arm for r in runs} == {"random"}
