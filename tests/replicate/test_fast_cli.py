"""The commands a user types first answer at once (issue 28, item 5): ``--help``, ``--version``,
``list`` and every ``COMMAND --help`` import none of torch, scipy, rerun, gymnasium or mujoco
(importing torch alone takes 4-20 s on a loaded 2-core machine); a sweep on a locked ``--out`` is
refused before the plan. Speed itself is measured by ``replicate bench cli-latency``, not here."""

import subprocess
import sys
from pathlib import Path

import pytest

import protocols
from replicate import cli

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "scipy", "rerun", "gymnasium", "mujoco", "dm_control")
PROBE = ("import sys\n"
         "from replicate.entry import main\n"
         "code = main(sys.argv[1:])\n"
         "print('HEAVY:' + ','.join(m for m in %r if m in sys.modules), file=sys.stderr)\n"
         "sys.exit(code)\n") % (HEAVY,)
LIGHT = [["--help"], ["--version"], ["list"], ["drqv2", "--help"], ["redq", "--help"], ["report", "--help"],
         ["bench", "--help"], ["nightly", "--help"], ["doctor", "--help"]]


@pytest.mark.parametrize("args", LIGHT, ids=" ".join)
def test_a_light_command_imports_no_heavy_module(args):
    p = subprocess.run([sys.executable, "-c", PROBE, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip(), "answered nothing"
    heavy = [ln for ln in p.stderr.splitlines() if ln.startswith("HEAVY:")][-1][len("HEAVY:"):]
    assert heavy == "", f"replicate {' '.join(args)} imported {heavy}"


def test_the_names_are_the_papers_and_their_protocol_files():
    from replications import NAMES, PAPERS

    assert list(PAPERS) == list(NAMES)
    assert sorted(NAMES) == sorted(p.stem for p in protocols.PROTOCOL_DIR.glob("*.toml") if "_" not in p.stem)


def test_list_reads_the_protocol_files(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert "drqv2: " in out and "tier ci:" in out and "tasks:" in out


def test_a_locked_out_is_refused_before_the_plan(tmp_path, monkeypatch, capsys):
    from harness import sweep

    planned = []
    monkeypatch.setattr(sweep, "plan", lambda *a, **k: planned.append(a) or pytest.fail("planned"))
    tier = tmp_path / "redq" / "ci"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from harness import locks; "
                               "locks.acquire(sys.argv[1]); print('held', flush=True); time.sleep(60)", str(tier)],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        code = cli.main(["redq", "--tier", "ci", "--seeds", "0", "--budget", "1000", "--out", str(tmp_path)])
        err = capsys.readouterr().err
        assert code == 2 and f"in use by pid {holder.pid}" in err and err.count("\n") == 1, err
        assert not planned
    finally:
        holder.kill()
        holder.wait()


def test_a_refused_start_leaves_no_empty_directory(tmp_path, capsys):
    out = tmp_path / "fresh"
    code = cli.main(["redq", "--tier", "ci", "--arms", "nope", "--out", str(out)])
    assert code == 2 and "unknown arm 'nope'" in capsys.readouterr().err
    assert not out.exists()
