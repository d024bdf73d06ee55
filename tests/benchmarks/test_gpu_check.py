"""The GPU check runs end to end at toy sizes on the CPU, so its first GPU session is not its first run."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_gpu_check_runs_tiny_on_cpu(tmp_path: Path) -> None:
    env = {**os.environ, "OUT": str(tmp_path), "DEVICE": "cpu"}
    done = subprocess.run([str(ROOT / "benchmarks" / "gpu_check.sh"), "--tiny"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    figures = json.loads((tmp_path / "bench_gpu.json").read_text())
    assert figures["tiny"] and figures["facts"]["device"] == "cpu"
    for variant in ("fp32", "bf16_autocast"):
        assert figures["update"][variant]["s_per_update_min"] > 0
    assert figures["replay_sample_and_shift"]["batches_per_s"] > 0
    assert "cartpole_balance" in done.stdout and "gpu_check:" in done.stdout  # the run's plan was printed


def test_bench_gpu_refuses_without_cuda() -> None:
    import torch

    from benchmarks import gpu

    if torch.cuda.is_available():
        return
    try:
        gpu.run("cuda", tiny=True)
    except SystemExit as e:
        assert "no CUDA device" in str(e)
    else:
        raise AssertionError("bench gpu ran on a machine without CUDA")
