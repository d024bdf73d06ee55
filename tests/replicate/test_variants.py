"""Derived arms from the command line (issue 16, item 6): --set and --arm-file validated like the
protocol (exit 2, one line), a derived arm named by its delta, recorded and hashed in the
manifest, kept in its own arm directory, and compared with its base arm in the report's own
section while the protocol's checks stay about the paper's arms. Plus (item 8) the report's
warning when a sweep's runs were made under different package versions."""

import json

import pytest

import protocols
from harness import sweep
from harness.runner import write_manifest
from protocols import variants
from replicate import cli
from replications import PAPERS
from reports import report as rep
from tests.helpers import flat_curve, write_run


def run_cli(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("sets,needle", [
    (["agent.lrr=3"], "--set agent.lrr=3: unknown DrQv2Config setting(s): lrr; did you mean 'lr'?"),
    (["env.action_repat=3"], "unknown DMCConfig setting(s): action_repat; did you mean 'action_repeat'?"),
    (["run.eval_episode=3"], "unknown run setting 'eval_episode'; did you mean 'eval_episodes'?"),
    (["agent.lr=1e-4"], "--set agent.lr=1e-4: agent.lr is already 1e-4 in drqv2 (the base value)"),
    (["agent.filters=32"], "--set agent.filters=32: agent.filters is already 32 in drqv2 (the base value)"),
    (["run.n_step=3"], "--set run.n_step=3: run.n_step is already 3 in drqv2 (the base value)"),
    (["agent.lr=fast"], "--set agent.lr=fast: agent.lr: expected a number"),
    (["agent.filters=abc"], "DrQv2Config.filters: expected int, got str 'abc'"),
    (["env.action_repeat=2.5"], "env.action_repeat: expected a whole number, got 2.5"),
    (["run.eval_every=3"], "--set run.eval_every=3: unknown run setting 'eval_every'"),
    (["run.eval_episodes=true"], "eval_episodes: expected a number, got True"),
    (["foo.x=1"], "unknown section 'foo' (known: env, agent, run)"),
    (["agent.lr"], "expected SECTION.KEY=VALUE"),
    (["lr=3e-4"], "expected SECTION.KEY=VALUE"),
])
def test_bad_set_is_exit_2_with_one_line(sets, needle, capsys):
    args = ["drqv2", "--tier", "ci", "--dry-run", "--no-estimate"]
    for s in sets:
        args += ["--set", s]
    code, out, err = run_cli(args, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


def test_bad_arm_file_is_exit_2(tmp_path, capsys):
    f = tmp_path / "arm.toml"
    f.write_text("[agentt]\nlr = 3e-4\n")
    code, _, err = run_cli(["drqv2", "--tier", "ci", "--dry-run", "--no-estimate", "--arm-file", str(f)], capsys)
    assert code == 2 and "unknown table 'agentt'" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(["drqv2", "--tier", "ci", "--dry-run", "--arm-file", str(tmp_path / "no.toml")], capsys)
    assert code == 2 and "file not found" in err


def test_derived_arm_is_named_by_its_delta():
    proto = PAPERS["drqv2"].protocol()
    v = variants.from_cli(proto, ["env.action_repeat=4", "agent.lr=3e-4"], None)
    assert v.arm("drqv2") == "drqv2+action_repeat=4+lr=3e-4"
    assert v.delta == {"env": {"action_repeat": 4}, "agent": {"lr": 3e-4}}
    same = variants.from_cli(proto, ["agent.lr=0.0003", "env.action_repeat=4"], None)
    assert same.arm("drqv2") == v.arm("drqv2") and same.record("drqv2")["delta_hash"] == v.record("drqv2")["delta_hash"]
    assert variants.from_cli(proto, ["run.discount=0.98"], None).label == "discount=0.98"
    assert variants.from_cli(proto, [], None) is None


def test_arm_file_and_set_combine(tmp_path):
    f = tmp_path / "wide.toml"
    f.write_text('description = "wider critic"\n[agent]\nhidden_dim = 2048\nlr = 1e-3\n')
    v = variants.from_cli(PAPERS["drqv2"].protocol(), ["agent.lr=3e-4"], str(f))
    assert v.arm("drqv2") == "drqv2+wide+lr=3e-4"
    assert v.delta == {"agent": {"hidden_dim": 2048, "lr": 3e-4}}  # --set wins over the file
    assert v.source == (f"--arm-file {f}", "--set agent.lr=3e-4")


def test_derived_runs_are_planned_apart_hashed_and_recorded(tmp_path):
    paper = PAPERS["drqv2"]
    v = variants.from_cli(paper.protocol(), ["agent.lr=3e-4"], None)
    _, runs = sweep.plan(paper, "ci", str(tmp_path), 4000, None, None, (0,), "cpu", v)
    base = [r.spec for r in runs if r.spec.arm == "drqv2"]
    derived = [r.spec for r in runs if r.spec.arm == "drqv2+lr=3e-4"]
    assert len(base) == len(derived) == 1  # the base arm runs beside it (finished base runs are skipped)
    b, d = base[0], derived[0]
    assert d.run_dir.endswith("/drqv2/ci/drqv2+lr=3e-4/cartpole_balance/seed_0") and d.run_dir != b.run_dir
    assert d.settings["agent"]["lr"] == 3e-4 and b.settings["agent"]["lr"] != 3e-4
    assert d.settings_hash == protocols.settings_hash({"settings": d.settings}) != b.settings_hash
    assert b.derived is None and d.derived["base_arm"] == "drqv2" and d.derived["delta"] == {"agent": {"lr": 3e-4}}
    assert d.learner == b.learner
    write_manifest(d, tmp_path, 8)
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["arm"] == "drqv2+lr=3e-4" and m["derived"]["delta_hash"] == v.record("drqv2")["delta_hash"]
    assert m["settings_hash"] == d.settings_hash and m["settings"]["agent"]["lr"] == 3e-4


def test_dry_run_shows_the_derived_arm(capsys):
    code, out, _ = run_cli(["drqv2", "--tier", "ci", "--seeds", "0", "--budget", "4k", "--dry-run", "--no-estimate",
                            "--set", "env.action_repeat=4"], capsys)
    assert code == 0 and "drqv2/ci/drqv2+action_repeat=4/cartpole_balance/seed_0: 4k env steps = 1k agent steps" in out


def _sweep(tmp_path, base_final, derived_final, seeds=(0, 1, 2, 3), budget=20_000, versions=None):
    record = variants.from_cli(PAPERS["drqv2"].protocol(), ["agent.lr=3e-4"], None).record("drqv2")
    for s in seeds:
        write_run(tmp_path, "drqv2", "ci", "drqv2", "cartpole_balance", s, flat_curve(base_final + 3 * s, budget, 2000))
        write_run(tmp_path, "drqv2", "ci", "drqv2+lr=3e-4", "cartpole_balance", s,
                  flat_curve(derived_final + 3 * s, budget, 2000), derived=record,
                  versions=(versions or {}).get(s))
    return tmp_path / "drqv2" / "ci"


def test_report_compares_a_derived_arm_with_its_base_arm(tmp_path):
    tier = _sweep(tmp_path, base_final=100.0, derived_final=200.0)
    report = rep.write(tier)
    (row,) = report["variants"]
    assert row["arm"] == "drqv2+lr=3e-4" and row["base_arm"] == "drqv2" and row["frames"] == 20_000
    assert row["seeds"] == row["base_seeds"] == [0, 1, 2, 3]
    poi = row["probability_of_improvement"]
    assert poi["value"] == 1.0 and row["verdict"] == "better"  # the ordering checks' rule: p = 1/70 <= 0.05
    assert row["rank_test"]["p_greater"] == pytest.approx(1 / 70) and "beats drqv2" in row["reason"]
    assert poi["ci95"] == [None, None] and "every bootstrap resample" in poi["interval"]  # never [1, 1]
    ratio = row["steps_to_threshold_ratio"]  # 80% of the base's gain: the base crosses it at 10k, the derived arm at 6k
    assert ratio["value"] == pytest.approx(0.65, abs=0.05) and ratio["ci95"][0] <= ratio["value"] <= ratio["ci95"][1] < 1
    assert ratio["interval"].startswith("Fieller")
    assert all(c["arm"] == "drqv2" for c in report["checks"])  # protocol checks stay about the paper's arms
    md = (tier / "report.md").read_text()
    assert "## Derived arms against their base arm" in md and "| drqv2+lr=3e-4 | cartpole_balance | 20000 |" in md


def test_report_says_no_difference_when_the_derived_arm_is_the_same(tmp_path):
    tier = _sweep(tmp_path, base_final=100.0, derived_final=100.0, seeds=(0, 1, 2))
    (row,) = rep.build(tier)["variants"]
    assert row["verdict"] == "no difference shown" and row["probability_of_improvement"]["ci95"][0] <= 0.5


@pytest.mark.parametrize("derived_seeds,base_seeds", [((0,), (0, 1)), ((0, 1), (0, 1)), ((0, 1), (0, 1, 2, 3))])
def test_too_few_seeds_claim_nothing(tmp_path, derived_seeds, base_seeds):
    """Issue 28: 1 seed against 2 read `P(improvement) 1 [1, 1] ... better`. Below 2 a side, or where
    a rank test cannot reach 5% (2 vs 2, 2 vs 4), the row says too few seeds, with no interval."""
    record = variants.from_cli(PAPERS["drqv2"].protocol(), ["agent.lr=3e-4"], None).record("drqv2")
    for s in base_seeds:
        write_run(tmp_path, "drqv2", "ci", "drqv2", "cartpole_balance", s, flat_curve(100.0 + s, 20_000, 2000))
    for s in derived_seeds:
        write_run(tmp_path, "drqv2", "ci", "drqv2+lr=3e-4", "cartpole_balance", s, flat_curve(300.0 + s, 20_000, 2000),
                  derived=record)
    report = rep.write(tmp_path / "drqv2" / "ci")
    (row,) = report["variants"]
    assert row["verdict"] == "too few seeds" and row["probability_of_improvement"]["ci95"] == [None, None]
    assert f"{len(derived_seeds)} vs {len(base_seeds)}" in row["reason"]
    md = (tmp_path / "drqv2" / "ci" / "report.md").read_text()
    (line,) = [ln for ln in md.splitlines() if ln.startswith("| drqv2+lr=3e-4 |")]
    assert "too few seeds" in line and "[1, 1]" not in line and "| better |" not in line


def test_report_without_base_runs_says_so(tmp_path):
    record = variants.from_cli(PAPERS["drqv2"].protocol(), ["agent.lr=3e-4"], None).record("drqv2")
    write_run(tmp_path, "drqv2", "ci", "drqv2+lr=3e-4", "cartpole_balance", 0, flat_curve(100, 10_000, 2000),
              derived=record)
    (row,) = rep.build(tmp_path / "drqv2" / "ci")["variants"]
    assert row["verdict"] == "no comparison" and "no finished drqv2 run" in row["reason"]


def test_report_without_derived_arms_has_no_section(tmp_path):
    write_run(tmp_path, "drqv2", "ci", "drqv2", "cartpole_balance", 0, flat_curve(100, 10_000, 2000))
    report = rep.write(tmp_path / "drqv2" / "ci")
    assert report["variants"] == [] and report["version_mix"] == {}
    assert "Derived arms" not in (tmp_path / "drqv2" / "ci" / "report.md").read_text()


def test_report_warns_when_runs_used_different_versions(tmp_path, capsys):
    _sweep(tmp_path, 100.0, 100.0, seeds=(0, 1),
           versions={0: {"torch": "x", "mujoco": "4.0.1"}, 1: {"torch": "x", "mujoco": "4.1.0"}})
    code, out, err = run_cli(["report", str(tmp_path)], capsys)
    assert "warning" in err and "mujoco 4.0.1 (1 runs), 4.1.0 (1 runs)" in err
    report = json.loads((tmp_path / "drqv2" / "ci" / "report.json").read_text())
    assert report["version_mix"] == {"mujoco": {"4.0.1": 1, "4.1.0": 1}, "torch": {"x": 2}} or \
        report["version_mix"] == {"mujoco": {"4.0.1": 1, "4.1.0": 1}}
    assert "**warning**: runs were made under different package versions" in \
        (tmp_path / "drqv2" / "ci" / "report.md").read_text()


def test_a_set_that_changes_something_somewhere_is_kept(capsys):
    """Only a key equal to the base value on every planned run is refused: DrQ's action repeat is 8
    on cartpole_swingup and 2 on walker_walk (the paper's per-task values)."""
    args = ["drq", "--tier", "paper", "--arms", "drq", "--seeds", "0", "--dry-run", "--no-estimate",
            "--set", "env.action_repeat=2", "--tasks"]
    code, out, err = run_cli(args + ["cartpole_swingup", "walker_walk"], capsys)
    assert code == 0 and "drq+action_repeat=2" in out, err
    code, out, err = run_cli(args + ["walker_walk"], capsys)
    assert code == 2 and "env.action_repeat is already 2 in drq (the base value)" in err
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--set", "agent.lr=3e-4"], capsys)
    assert code == 2 and "agent.lr is already 3e-4 in redq (the base value)" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("paper", sorted(PAPERS))
def test_show_settings_lists_every_settable_key_with_value_and_doc(paper, capsys):
    code, out, err = run_cli([paper, "--tier", "ci", "--show-settings"], capsys)
    assert code == 0 and err == "", err
    lines = out.splitlines()
    assert lines[0].startswith(f"{paper}, tier ci: the keys --set SECTION.KEY=VALUE can change")
    keys = [ln.split("=")[0].strip() for ln in lines if ln.startswith("  ") and not ln.startswith("   ") and " = " in ln]
    assert "run.eval_episodes" in keys and "run.seed_frames" in keys
    from protocols.settings import RunSettings

    assert {f"run.{k}" for k in RunSettings.keys()} <= set(keys)
    if paper != "lidar":
        assert "agent.lr" in keys and "agent.batch_size" in keys
    assert not (tmp_files := [ln for ln in lines if "Traceback" in ln]), tmp_files


def test_show_settings_values_defaults_and_docs(capsys):
    code, out, _ = run_cli(["redq", "--tier", "ci", "--show-settings"], capsys)
    assert code == 0
    text = out.splitlines()
    i = next(i for i, ln in enumerate(text) if ln.strip().startswith("agent.lr "))
    assert text[i].split("=", 1)[1].strip() == "3e-4" and text[i + 1].strip().startswith("Adam learning rate")
    j = next(i for i, ln in enumerate(text) if ln.strip().startswith("agent.dropout "))
    assert text[j].rstrip().endswith("(default)")  # redq's protocol leaves it to SACConfig
    assert not any(ln.strip().startswith("agent.discount ") for ln in text)  # filled from run.discount
    assert not any(ln.strip().startswith(("agent.device ", "agent.seed ")) for ln in text)
    code, out, _ = run_cli(["drq", "--tier", "paper", "--arms", "drq", "pixel-sac", "--tasks", "cartpole_swingup",
                            "walker_walk", "--show-settings"], capsys)
    assert code == 0 and "arm pixel-sac: as drq, except:" in out
    (ar,) = [ln for ln in out.splitlines() if ln.strip().startswith("env.action_repeat")]
    assert ar.split("=", 1)[1].strip() == "8 (cartpole_swingup), 2 (walker_walk)"


def test_show_settings_refuses_an_unknown_arm(capsys):
    code, _, err = run_cli(["drqv2", "--tier", "ci", "--arms", "nope", "--show-settings"], capsys)
    assert code == 2 and "unknown arm 'nope'" in err
