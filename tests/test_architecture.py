"""docs/ARCHITECTURE.md's traces cannot drift: every function they name exists where they say,
and Trace 1 is the call chain a real `replicate drqv2` run goes through to an update."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "ARCHITECTURE.md").read_text()
NAMED = re.compile(r"`([\w/]+\.py): ([\w.]+)")


def _defined(path: Path) -> set[str]:
    """Top-level functions and classes of a module, and Class.method for their methods."""
    out = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        if isinstance(node, ast.ClassDef):
            out |= {f"{node.name}.{m.name}" for m in node.body if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef))}
    return out


def test_every_function_the_page_names_exists_where_it_says():
    named = NAMED.findall(DOC)
    assert len(named) >= 25  # the three traces and the layout name this many
    missing = [f"{path}: {name}" for path, name in named
               if not (ROOT / path).exists() or name not in _defined(ROOT / path)]
    assert not missing, missing


def _trace_1() -> list[str]:
    """Trace 1's numbered hops, 'path: name' (the method part only, as a stack frame names it)."""
    section = DOC.split("## Trace 1:", 1)[1].split("\n## ", 1)[0]
    hops = re.findall(r"\d+\. `([\w/]+\.py): ([\w.]+)`", section)
    return [f"{path}: {name.split('.')[-1]}" for path, name in hops]


def test_trace_1_counts_what_it_lists():
    hops = _trace_1()
    section = DOC.split("## Trace 1:", 1)[1].split("\n## ", 1)[0]
    words = {13: "Thirteen", 14: "Fourteen", 15: "Fifteen", 16: "Sixteen"}
    files = {h.split(":")[0] for h in hops}
    assert f"{words[len(hops)]} functions in {['', 'one', 'two', 'three', 'four', 'five', 'six', 'seven', 'eight', 'nine', 'ten'][len(files)]} files" in section


STACK = '''
import os, sys, traceback
os.environ["REPLICATE_NO_ESTIMATE"] = "1"
import agents.drqv2 as D
def update(self, *a, **k):
    for f in traceback.extract_stack()[:-1]:
        if f.filename.startswith(sys.argv[1]):
            print("FRAME " + f.filename[len(sys.argv[1]) + 1:] + ": " + f.name, flush=True)
    print("FRAME agents/drqv2.py: update", flush=True)
    os._exit(0)
D.DrQv2Agent.update = update
from replicate import cli
cli.main(["drqv2", "--tier", "ci", "--budget", "10k", "--seeds", "0", "--workers", "1", "--out", sys.argv[2],
          "--quiet", "--set", "run.seed_frames=800"])
'''


@pytest.mark.slow
def test_trace_1_is_the_real_call_chain(tmp_path):
    """A real `replicate drqv2` (ci tier, one seed, updates from 800 frames) stopped at its first
    DrQv2Agent.update: the project frames on the stack, from cli.main down, are Trace 1's hops."""
    out = subprocess.run([sys.executable, "-c", STACK, str(ROOT), str(tmp_path / "runs")], cwd=ROOT,
                         capture_output=True, text=True, timeout=900)
    frames = [ln[6:] for ln in out.stdout.splitlines() if ln.startswith("FRAME ")]
    assert frames, out.stderr[-2000:]
    frames = frames[frames.index("replicate/cli.py: main"):]
    assert frames == _trace_1()
