"""The per-commit pixel gates (replicate/pixel_gate.py): every pixel paper CI cannot run in full
has one, it is the report's at-least rule over every asked seed, and it can fail."""

import dataclasses
import json
from pathlib import Path

import pytest

import protocols
from replicate import pixel_gate
from replications import PAPERS


def fake_gate_runs(root: Path, paper: str, finals: dict[int, float | None], status: str = "ok") -> Path:
    """Run directories of the gate's seeds whose evaluation at the budget is ``finals[seed]``
    (None: no directory at all)."""
    proto = PAPERS[paper].protocol()
    g = proto.synthetic_gate
    settings = proto.resolve_gate().as_dict()
    gate_dir = root / paper / "synthetic"
    for seed, final in finals.items():
        if final is None:
            continue
        d = gate_dir / g.arm / g.task / f"seed_{seed}"
        d.mkdir(parents=True)
        (d / "manifest.json").write_text(json.dumps({
            "paper": paper, "tier": "ci", "arm": g.arm, "task": g.task, "seed": seed, "budget": g.budget,
            "action_repeat": 1, "settings": settings, "git_commit": "test", "versions": {}, "device_name": "cpu"}))
        (d / "eval.csv").write_text("env_steps,agent_steps,updates,return_mean,return_std,episodes,wall_s\n"
                                    f"0,0,0,3.0,1.0,5,0\n{g.budget},{g.budget},1,{final},1.0,5,1\n")
        (d / "done.json").write_text(json.dumps({"status": status, "reason": "", "wall_s": 1.0, "env_steps": g.budget}))
    return gate_dir


def test_the_pixel_papers_ci_cannot_run_in_full_have_measured_gates():
    """Each measured on at least 4 seeds with its lr=0 values; drqv2's needs a discount that fits
    the task's 25-step episodes (at the official 0.99 it read inconclusive, protocols/drqv2.toml)."""
    smoke = sorted(name for name, p in PAPERS.items() if p.ci_smoke_budget is not None)
    assert smoke == ["drq", "drqv2", "rad"]
    gated = [name for name in smoke if PAPERS[name].protocol().synthetic_gate is not None]
    assert gated == ["drq", "drqv2", "rad"]
    for name in gated:
        g = PAPERS[name].protocol().synthetic_gate
        assert g.expected.source.startswith("measured") and len(g.expected.per_seed) >= len(g.seeds) >= 4, name
        assert min(g.expected.per_seed) >= g.threshold, name  # every measured seed passes
        assert str(g.budget) in g.expected.source and "lr=0" in g.expected.source, name


@pytest.mark.parametrize("paper", ["drq", "drqv2", "rad"])
def test_the_gate_passes_on_learned_seeds_and_fails_on_untrained_or_missing_ones(tmp_path, paper):
    g = PAPERS[paper].protocol().synthetic_gate
    hi, lo = g.threshold + 6, g.threshold - 9
    learned = pixel_gate.verdict(PAPERS[paper].protocol(), fake_gate_runs(tmp_path / "a", paper, {s: hi + s % 2 for s in g.seeds}))
    assert learned.verdict == "replicated", learned.reason
    untrained = pixel_gate.verdict(PAPERS[paper].protocol(), fake_gate_runs(tmp_path / "b", paper, {s: lo + s % 2 for s in g.seeds}))
    assert untrained.verdict == "not_replicated", untrained.reason
    # a missing seed is a result: never dropped to let the others pass
    finals = {s: hi + s % 2 for s in g.seeds} | {g.seeds[-1]: None}
    missing = pixel_gate.verdict(PAPERS[paper].protocol(), fake_gate_runs(tmp_path / "c", paper, finals))
    assert missing.verdict == "inconclusive" and "missing" in missing.reason
    failed = pixel_gate.verdict(PAPERS[paper].protocol(), fake_gate_runs(tmp_path / "d", paper, {s: hi for s in g.seeds}, "failed"))
    assert failed.verdict != "replicated"


def test_a_tiny_gate_runs_end_to_end_and_its_exit_status_says_which_way(tmp_path, monkeypatch):
    """Two seeds, 520 env steps (20 updates after the 500 seed frames): far too little to learn,
    so the gate must fail, and the lr=0 gate (evaluations only) must pass as a control does; the
    runs are real run directories."""
    real = protocols.load_paper

    def tiny(name):
        p = real(name)
        if p.synthetic_gate is None:
            return p
        return dataclasses.replace(p, synthetic_gate=dataclasses.replace(
            p.synthetic_gate, seeds=(0, 1), budget=520, threshold=20.0))

    monkeypatch.setattr(protocols, "load_paper", tiny)
    out = str(tmp_path)
    assert pixel_gate.main(["drq", "--out", out, "--workers", "1"]) == 1
    assert pixel_gate.main(["drq", "--out", out, "--workers", "1", "--lr0"]) == 0
    for kind in ("synthetic", "synthetic-lr0"):
        gate = json.loads((tmp_path / "drq" / kind / "gate.json").read_text())
        assert gate["seeds"] == 2 and gate["verdict"] != "replicated"
        report = json.loads((tmp_path / "drq" / kind / "report.json").read_text())
        assert [(c["id"], c["verdict"]) for c in report["checks"]] == [("drq/ci/pixel_reach/learns@520", gate["verdict"])]
        done = json.loads((tmp_path / "drq" / kind / "drq" / "pixel_reach" / "seed_1" / "done.json").read_text())
        assert done["status"] == "ok" and done["env_steps"] == 520
        assert (done["updates"] > 0) == (kind == "synthetic")
    assert pixel_gate.main(["redq"]) == 0  # no synthetic gate: nothing to run, as the lr=0 control says


def test_drqv2_gate_changes_only_its_own_settings():
    """The gate's discount and update period are the gate's: the ci and paper tiers keep the
    official 0.99 and an update every 2nd step."""
    proto = PAPERS["drqv2"].protocol()
    gate = proto.resolve_gate().as_dict()
    assert gate["run"]["discount"] == 0.9 and gate["agent"]["update_every_steps"] == 1
    for tier in ("ci", "paper"):
        s = proto.resolve(tier, "drqv2", proto.tiers[tier].tasks[0]).as_dict()
        assert s["run"]["discount"] == 0.99 and s["agent"]["update_every_steps"] == 2, tier


def test_gate_seeds_reads_each_seed_as_the_gate_does(tmp_path, capsys):
    """``python -m replicate.gate_seeds``: the values a protocol's calibration table records."""
    from replicate import gate_seeds

    learned = fake_gate_runs(tmp_path / "l", "rad", {0: 19.5, 1: 21.25, 2: 16.0})
    lr0 = fake_gate_runs(tmp_path / "z", "rad", {0: 3.5, 1: 2.0, 2: 7.75})
    assert gate_seeds.main(["rad", str(learned), str(lr0)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("learned (seeds 0, 1, 2): [19.5, 21.25, 16]")
    assert out[1].endswith("lr0 (seeds 0, 1, 2): [3.5, 2, 7.75]")
    assert gate_seeds.main(["rad", str(learned), str(tmp_path / "missing")]) == 2
    assert "no rad-crop/pixel_reach runs under" in capsys.readouterr().err
