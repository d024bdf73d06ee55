"""`replicate bench` (issue 28, item 6): every benchmark takes ``quick`` and ``progress``, prints a
line per variant as it is measured, and on Ctrl-C prints what it measured so far (exit 130)."""

import importlib
import inspect
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import benchmarks
from replicate import cli

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", sorted(benchmarks.BENCHMARKS))
def test_every_benchmark_takes_quick_and_progress(name):
    params = inspect.signature(importlib.import_module(benchmarks.BENCHMARKS[name]).run).parameters
    assert "quick" in params and "progress" in params, name


def run(quick: bool = False, progress=None) -> dict:
    """A toy benchmark (this module stands in for one): two variants, then Ctrl-C."""
    progress("fast", {"s_per_update": 0.5})
    progress("slow round 1/3", {"s_per_update": 2.0, "quick": quick})
    raise KeyboardInterrupt


def test_ctrl_c_prints_what_was_measured_so_far(monkeypatch, capsys):
    monkeypatch.setitem(benchmarks.BENCHMARKS, "toy", __name__)
    code = cli.main(["bench", "toy", "--quick"])
    out, err = capsys.readouterr()
    assert code == 130
    partial = json.loads(out)
    assert partial["interrupted"] is True and partial["quick"] is True
    assert partial["measured"] == {"fast": {"s_per_update": 0.5}, "slow round 1/3": {"s_per_update": 2.0, "quick": True}}
    lines = err.splitlines()
    assert lines[0].startswith("bench toy [") and lines[0].endswith("] fast: s_per_update=0.5")
    assert "slow round 1/3: s_per_update=2 quick=True" in lines[1]
    assert lines[-1].startswith("replicate: bench toy interrupted after ") and "2 variant(s)" in lines[-1]
    assert "Traceback" not in err


def test_a_benchmark_prints_a_line_per_variant_and_json_at_the_end(capsys):
    assert cli.main(["bench", "gates"]) == 0
    out, err = capsys.readouterr()
    result = json.loads(out)
    progress = [ln for ln in err.splitlines() if ln.startswith("bench gates [")]
    gates = [r for r in result["rows"] if "seeds_for_goal" in r]
    assert len(progress) == len(gates) > 0


@pytest.mark.serial  # a signal once the first figure is out
def test_sigint_mid_benchmark_exits_130_with_its_figures():
    p = subprocess.Popen([sys.executable, "-m", "replicate", "bench", "verdicts", "--quick"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = p.stderr.readline()
        assert first.startswith("bench verdicts ["), first
        p.send_signal(signal.SIGINT)
        t = time.monotonic()
        out, err = p.communicate(timeout=120)
        waited = time.monotonic() - t
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    partial = json.loads(out)
    assert partial["interrupted"] and len(partial["measured"]) >= 1
    assert "Traceback" not in err and "interrupted after" in err.splitlines()[-1]
    print(f"exit {waited:.1f} s after SIGINT")
