"""A seventh paper is four files: a test adds one from a fixture folder, tests/data/seventh_paper/
(its module, protocol, README and reference page: plain SAC on Pendulum-v1 from REDQ's parts),
named by ``REPLICATE_PAPERS_PATH`` and nothing else, and takes it through the real CLI: listed,
planned, run at a tiny budget and reported."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "tests" / "data" / "seventh_paper"


def _cli(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "REPLICATE_PAPERS_PATH": str(FOLDER), "REPLICATE_CACHE": str(tmp_path / "cache"),
           "REPLICATE_NO_ESTIMATE": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "replicate.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)


def test_the_fixture_is_four_files():
    files = sorted(p.relative_to(FOLDER).as_posix() for p in FOLDER.rglob("*") if p.is_file()
                   and "__pycache__" not in p.parts)
    assert files == ["references/sac_pendulum.md", "sac_pendulum.md", "sac_pendulum.py", "sac_pendulum.toml"]


def test_a_seventh_paper_from_a_folder_plans_runs_and_reports(tmp_path):
    listed = _cli(["list"], tmp_path)
    assert listed.returncode == 0 and "sac_pendulum" in listed.stdout, listed.stderr[-2000:]

    plan = _cli(["sac_pendulum", "--tier", "ci", "--dry-run", "--out", str(tmp_path / "runs")], tmp_path)
    assert plan.returncode == 0, plan.stderr[-2000:]
    # the updates come from the agent's rate (G = 1 a step after the 100 seed frames), not a hand count
    assert "sac_pendulum/ci/sac/Pendulum-v1/seed_1: 400 env steps" in plan.stdout and "300 updates" in plan.stdout

    out = tmp_path / "runs"
    run = _cli(["sac_pendulum", "--tier", "ci", "--out", str(out), "--quiet"], tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    tier = out / "sac_pendulum" / "ci"
    for seed in (0, 1):
        done = json.loads((tier / "sac" / "Pendulum-v1" / f"seed_{seed}" / "done.json").read_text())
        assert done["status"] == "ok" and done["env_steps"] == 400 and done["updates"] == 300
    assert (tier / "report.md").read_text().startswith("# sac_pendulum / ci: ")

    again = _cli(["report", str(out)], tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    checks = json.loads((tier / "report.json").read_text())["checks"]
    assert [c["id"] for c in checks] == ["sac_pendulum/Pendulum-v1/sac/return@400"]
    assert checks[0]["verdict"] in ("replicated", "inconclusive")
