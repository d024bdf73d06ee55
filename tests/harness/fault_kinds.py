"""The fault-injection cases counted by kind, the README's table: ``python -m tests.harness.fault_kinds``
prints it from the collected cases of tests/harness/test_faults.py and
test_extend_and_time_checkpoints.py (test_fault_kinds.py holds that every case has one kind)."""

from __future__ import annotations

import collections
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FILES = ("tests/harness/test_faults.py", "tests/harness/test_extend_and_time_checkpoints.py")
KINDS = (
    ("SIGINT or SIGTERM at a point of a run or of the CLI", ("test_signal_exits_130", "sigterm_or_ctrl_c_at_cli_start_up",
     "sigterm_to_a_local_pool_parent", "mid_episode_interrupt", "a_second_signal_during_a_checkpoint_write",
     "an_interrupted_sweep_says", "interrupt_that_passed_through_an_exec")),
    ("SIGKILL (at completion, at every checkpoint write of a chain)", ("sigkill_at",)),
    ("a native death, kill or Ctrl-C of a supervised run", ("dies_natively", "supervised_run_stopped_or_killed",
                                                           "ctrl_c_to_a_supervised")),
    ("a disk that fills, fails or turns read-only; half-written files", ("full_disk", "failed_write", "read_only",
                                                                         "leaves_no_tmp", "never_left_half_written")),
    ("damaged records, or records that disagree with the checkpoint", ("damaged", "another_seed", "leftover_csvs",
                                                                       "records_that_disagree")),
    ("locks and concurrent writers", ("lock", "second_writer", "two_sweeps", "beside_a_running_sweep")),
    ("backends: missing, Slurm, Ray", ("missing_engine", "slurm", "ray")),
    ("start-up failures and bad input", ("fails_at_start_up", "bad_input", "non_utf8", "largest_accepted_plan",
                                         "doctor_refuses")),
    ("budget extension and time checkpoints", ("test_extend_and_time_checkpoints",)),
)


def cases() -> list[str]:
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", *FILES], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    return [line for line in out.split() if "::" in line]


def kind_of(case: str) -> str | None:
    return next((kind for kind, keys in KINDS if any(key in case for key in keys)), None)


def counts(ids: list[str]) -> collections.Counter:
    return collections.Counter(kind_of(i) for i in ids)


if __name__ == "__main__":
    ids = cases()
    c = counts(ids)
    print("| kind | cases |\n| --- | --- |")
    for kind, _ in KINDS:
        print(f"| {kind} | {c[kind]} |")
    print(f"| all | {len(ids)} |")
