"""The smoke check `.ci/tiers` runs on short pixel runs: each way a run can be broken fails it."""

import csv
import json
from pathlib import Path

import pytest

from replicate import smoke


def _run(root: Path, q=(0.1, 0.5), critic_loss=(1.0, 0.5), status="ok", skip=()) -> Path:
    d = root / "drqv2" / "ci" / "drqv2" / "cartpole_swingup" / "seed_0"
    d.mkdir(parents=True)
    for name in smoke.REPORT_FILES:
        (root / "drqv2" / "ci" / name).write_text("x")
    (d / "manifest.json").write_text("{}")
    (d / "checkpoint.pt").write_bytes(b"x")
    (d / "done.json").write_text(json.dumps({"status": status, "reason": "boom" if status != "ok" else ""}))
    (d / "eval.csv").write_text(",".join(smoke.EVAL_HEADER) + "\n0,0,0,1.0,0.0,1,0.1\n")
    with (d / "train.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "updates", "critic_loss", "q_mean"])
        for i, (qv, lv) in enumerate(zip(q, critic_loss)):
            w.writerow([1000 * (i + 1), 10 * (i + 1), lv, qv])
    for name in skip:
        (d / name).unlink()
    return d


def test_a_sound_run_passes(tmp_path):
    assert smoke.check_run(_run(tmp_path)) == []
    assert smoke.main([str(tmp_path), "drqv2", "ci"]) == 0


@pytest.mark.parametrize("kw,problem", [
    ({"q": (0.5, 0.1)}, "Q did not rise"),
    ({"critic_loss": (1.0, float("nan"))}, "critic_loss = nan"),
    ({"status": "diverged"}, "status diverged"),
    ({"skip": ("checkpoint.pt",)}, "no checkpoint.pt"),
    ({"skip": ("manifest.json",)}, "no manifest.json"),
])
def test_each_broken_run_fails(tmp_path, kw, problem):
    problems = smoke.check_run(_run(tmp_path, **kw))
    assert any(problem in p for p in problems), problems
    assert smoke.main([str(tmp_path), "drqv2", "ci"]) == 1


def test_a_wrong_eval_header_and_a_missing_report_fail(tmp_path, capsys):
    d = _run(tmp_path)
    (d / "eval.csv").write_text("step,return\n0,1.0\n")
    assert any("eval.csv header" in p for p in smoke.check_run(d))
    (tmp_path / "drqv2" / "ci" / "report.rrd").unlink()
    assert smoke.main([str(tmp_path), "drqv2", "ci"]) == 1
    assert "no report.rrd" in capsys.readouterr().out
