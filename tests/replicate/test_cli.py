"""The command line: budgets, bad input (exit 2, one line, no traceback), dry runs, a smoke run."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import protocols
from replicate import cli
from harness.sweep import parse_budget

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("text,value", [("100k", 100_000), ("1M", 1_000_000), ("1.1M", 1_100_000),
                                        ("2.5e5", 250_000), ("500_000", 500_000), ("100000", 100_000),
                                        ("30.1M", 30_100_000)])
def test_budgets(text, value):
    assert parse_budget(text) == value


@pytest.mark.parametrize("text", ["0", "-5", "100q", "1.5", "", "k", "1e-3", "abc"])
def test_bad_budgets(text):
    with pytest.raises(ValueError):
        parse_budget(text)


def run_cli(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("args,needle", [
    (["nopaper"], "unknown paper or command 'nopaper'"),
    (["drqv2", "--arms", "nope", "--dry-run"], "unknown arm 'nope'"),
    (["drqv2", "--tasks", "nope", "--dry-run"], "unknown task 'nope'"),
    (["drqv2", "--budget", "0", "--dry-run"], "must be positive"),
    (["drqv2", "--budget=-100k", "--dry-run"], "malformed budget"),
    (["drqv2", "--budget", "100q", "--dry-run"], "malformed budget '100q'"),
    (["drqv2", "--seeds", "3-1", "--dry-run"], "bad --seeds '3-1'"),
    (["drqv2", "--tier", "weekly"], "invalid choice"),
    (["drqv2", "--device", "tpu", "--dry-run"], "--device 'tpu'"),
    (["bench", "nope"], "unknown benchmark 'nope'"),
    (["report", "/nonexistent/dir"], "no such directory"),
])
def test_bad_input_is_exit_2_with_one_line(args, needle, capsys):
    code, out, err = run_cli(args, capsys)
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err


def test_unwritable_out_is_exit_2(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("")
    code, _, err = run_cli(["drqv2", "--tier", "ci", "--budget", "1k", "--seeds", "0", "--out", str(f / "x")], capsys)
    assert code == 2 and "not writable" in err and len(err.strip().splitlines()) == 1


def test_dry_run_echoes_env_and_agent_steps_and_memory(capsys):
    code, out, _ = run_cli(["drqv2", "--budget", "100k", "--tasks", "cartpole_swingup", "walker_walk",
                            "--seeds", "0-1", "--dry-run"], capsys)
    assert code == 0
    assert "4 run(s); 400k env steps (frames), 200k agent steps in all" in out
    assert "drqv2/paper/drqv2/walker_walk/seed_1: 100k env steps = 50k agent steps x action repeat 2" in out
    assert "replay" in out and "MiB" in out


def test_plan_that_does_not_fit_in_ram_is_refused_with_numbers(capsys):
    code, out, err = run_cli(["drqv2", "--tasks", "humanoid_run", "--seeds", "0", "--workers", "1",
                              "--dry-run"], capsys)
    assert code == 2 and "replay would need" in err and "GiB" in err and "RAM available" in err


def test_list_shows_papers_arms_tiers(capsys):
    code, out, _ = run_cli(["list"], capsys)
    assert code == 0 and "drqv2:" in out and "fixed-noise" in out and "tier ci" in out


def test_broken_protocol_is_exit_2_naming_file_and_key(tmp_path, monkeypatch, capsys):
    import protocols

    src = (Path(protocols.PROTOCOL_DIR) / "drqv2.toml").read_text()
    (tmp_path / "drqv2.toml").write_text(src.replace("preset = \"easy\"\n[tasks.cartpole_balance_sparse]",
                                                     "preset = \"eazy\"\n[tasks.cartpole_balance_sparse]", 1))
    monkeypatch.setattr(protocols, "PROTOCOL_DIR", tmp_path)
    code, _, err = run_cli(["drqv2", "--dry-run"], capsys)
    assert code == 2
    assert err.strip() == ("replicate: error: invalid protocol: drqv2.toml: tasks.cartpole_balance.preset: "
                           "unknown preset 'eazy' (known: easy, medium, hard)")


# slow: `.ci/tiers` runs the same command at a larger budget on every commit and
# `python -m replicate.smoke` checks these files (tests/replicate/test_smoke.py shows it can fail).
@pytest.mark.slow
def test_cli_smoke_run_writes_the_run_directory_and_report(tmp_path):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    p = subprocess.run([sys.executable, "-m", "replicate.cli", "drqv2", "--tier", "ci", "--budget", "4800",
                        "--seeds", "0", "--out", str(tmp_path), "--quiet"], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    task = protocols.load_paper("drqv2").tiers["ci"].tasks[0]
    run = tmp_path / "drqv2" / "ci" / "drqv2" / task / "seed_0"
    for name in ("manifest.json", "eval.csv", "train.csv", "checkpoint.pt", "done.json"):
        assert (run / name).exists(), name
    header = (run / "eval.csv").read_text().splitlines()[0].split(",")
    assert header[:7] == ["env_steps", "agent_steps", "updates", "return_mean", "return_std", "episodes", "wall_s"]
    done = json.loads((run / "done.json").read_text())
    assert done["status"] == "ok" and done["env_steps"] == 4800 and done["agent_steps"] == 600
    tier = tmp_path / "drqv2" / "ci"
    for name in ("report.md", "report.json", "report.rrd"):
        assert (tier / name).exists(), name
    assert "drqv2/ci" in p.stdout
