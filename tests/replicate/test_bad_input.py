"""The smaller holes of issue 30 (item 7): ``--against`` a missing or foreign directory, a repeated
``--set`` key, an absurd ``--workers`` and ``--arm-file DIR`` each exit 2 with one line, at once."""

from __future__ import annotations

import os
import time

import pytest

from replicate import cli
from tests.helpers import flat_curve, write_run


def run_cli(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> bool:
    return len(err.strip().splitlines()) == 1 and "Traceback" not in err


def sweep(root, paper="drqv2", tier="paper", task="cartpole_balance"):
    write_run(root, paper, tier, paper, task, 0, flat_curve(900.0, 100_000, 10_000))
    return root


@pytest.mark.parametrize("against,needle", [
    ("nosuch", "no such directory"),
    ("empty", "no runs found"),
    ("other", "no paper/tier in common"),
])
def test_report_against_a_missing_or_foreign_directory_exits_2(tmp_path, capsys, against, needle):
    sweep(tmp_path / "mine")
    (tmp_path / "empty").mkdir()
    sweep(tmp_path / "other", paper="redq", tier="ci", task="InvertedPendulum-v5")
    code, _, err = run_cli(["report", str(tmp_path / "mine"), "--against", str(tmp_path / against)], capsys)
    assert code == 2 and one_line(err) and f"--against {tmp_path / against}: {needle}" in err


def test_report_against_a_like_sweep_still_compares(tmp_path, capsys):
    sweep(tmp_path / "mine")
    sweep(tmp_path / "theirs")
    code, out, err = run_cli(["report", str(tmp_path / "mine"), "--against", str(tmp_path / "theirs")], capsys)
    assert code != 2, err


def test_a_repeated_set_key_exits_2(tmp_path, capsys):
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--out", str(tmp_path),
                            "--set", "agent.lr=1e-3", "--set", "agent.lr=3e-4"], capsys)
    assert code == 2 and one_line(err) and "agent.lr is set twice" in err


def test_the_same_key_in_two_sections_is_not_a_repeat(tmp_path, capsys):
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--out", str(tmp_path),
                            "--set", "agent.discount=0.98", "--set", "run.discount=0.98"], capsys)
    assert "set twice" not in err


@pytest.mark.parametrize("workers", ["2000000000", str((os.cpu_count() or 1) + 1), "0", "-3"])
def test_workers_beyond_the_machine_are_refused_at_once(tmp_path, capsys, workers):
    t0 = time.monotonic()
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--out", str(tmp_path), "--workers", workers],
                           capsys)
    assert code == 2 and one_line(err) and "--workers" in err
    assert time.monotonic() - t0 < 5


def test_an_arm_file_that_is_a_directory_exits_2(tmp_path, capsys):
    code, _, err = run_cli(["redq", "--tier", "ci", "--dry-run", "--no-estimate", "--out", str(tmp_path / "runs"),
                            "--arm-file", str(tmp_path)], capsys)
    assert code == 2 and one_line(err) and "is a directory" in err
