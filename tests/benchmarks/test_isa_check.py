"""The AVX-512 check runs end to end at toy sizes on any CPU (about a minute on CI's two cores), so a
loan's first run of it is not its first run, and both update benches run on every commit; its margins
read each ISA child and shape of a bench's result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from benchmarks import isa_check, official

ROOT = Path(__file__).resolve().parents[2]


def test_isa_check_runs_both_benches_tiny_without_a_simulator_or_the_official_code(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in isa_check.CHECKOUTS}
    done = subprocess.run([sys.executable, "-m", "benchmarks.isa_check", "all", "--tiny", "--out", str(tmp_path),
                           "--official", str(tmp_path / "none")], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    lines = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    cpu = lines[0]["cpu"]
    assert len(cpu["pinned_to"]) == min(2, len(os.sched_getaffinity(0))) and cpu["aten_capability"]
    rows = [line for line in lines[1:] if "isa" in line]
    for bench in ("redq", "drqv2"):
        result = json.loads((tmp_path / f"isa_{bench}.json").read_text())
        assert result["isa_check"]["size"] == isa_check.SIZES["tiny"][bench]
        timed = [r for r in rows if r["bench"] == bench and "same_as" not in r]
        assert timed and all(r["ours_s"] > 0 and r["official_s"] is None for r in timed)
        assert all(r["over_limit"] > 0 for r in timed)  # the roofline by round came with each row
        assert len({r["isa"] for r in rows if r["bench"] == bench}) == 2  # native and the AVX2 cap
    assert {r["shape"] for r in rows if r["bench"] == "redq" and "shape" in r} == {"hopper", "humanoid"}
    # REDQ's rows carry the eager limit (its near-empty twin ran the same ops); DrQ-v2's do not
    assert all(r["over_eager_limit"] > 0 and r["official_over_eager_limit"] is None
               for r in rows if r["bench"] == "redq" and "same_as" not in r)
    assert not any("over_eager_limit" in r for r in rows if r["bench"] == "drqv2")


def _child(ours: float, theirs: float, glibc_theirs: float, by_round: float) -> tuple[dict, dict]:
    roof = {"by_round": {"over_limit": {"median": by_round}, "official_over_limit": {"median": by_round * theirs / ours}}}
    tuned = {"kernels": {"aten": "X"}, "fp32_s_per_update_min": ours, "official_s_per_update_min": theirs,
             "official_over_fp32_rounds": {"median": theirs / ours}, "roofline": roof}
    glibc = {"fp32_s_per_update_min": ours * 1.5, "official_s_per_update_min": glibc_theirs}
    return tuned, glibc


def test_margins_give_each_isa_its_own_speed_ups() -> None:
    native, capped = _child(0.5, 1.5, 3.0, 1.2), _child(1.0, 1.5, 3.0, 1.4)
    result = {"isa": {"native": dict(zip(("tuned", "glibc"), native)), "avx2": dict(zip(("tuned", "glibc"), capped))}}
    rows = {r["isa"]: r for r in isa_check.margins("drqv2", result)}
    assert rows["native"]["speedup"] == 3.0 and rows["avx2"]["speedup"] == 1.5  # the lead halves under the cap
    assert rows["native"]["speedup_vs_official_as_run"] == 6.0 and rows["avx2"]["speedup_vs_official_as_run"] == 3.0
    assert rows["avx2"]["over_limit"] == 1.4 and rows["avx2"]["speedup_round_by_round"] == 1.5
    assert isa_check.lead_kept_under_the_cap(list(rows.values())) == {"update": 0.5}
    same = isa_check.margins("drqv2", {"isa": {"native": result["isa"]["native"], "avx2": {"same_as": "native"}}})
    assert same[1] == {"isa": "avx2", "same_as": "native"}


def test_margins_read_redq_per_shape_and_say_where_the_official_was_not_run() -> None:
    shape = lambda ours, theirs: {"redq": {"s_per_update_min": ours}, "official": {"s_per_update_min": theirs},  # noqa: E731
                                  "official_over_redq_rounds": {"median": theirs / ours}}
    tuned = {"kernels": {"aten": "AVX512"}, "shapes": {"hopper": shape(0.01, 0.03), "humanoid": {
        "redq": {"s_per_update_min": 0.02}, "official": "not run: set REDQ_OFFICIAL ..."}}}
    glibc = {"shapes": {"hopper": shape(0.012, 0.033), "humanoid": {"redq": {"s_per_update_min": 0.025}}}}
    rows = isa_check.margins("redq", {"isa": {"native": {"tuned": tuned, "glibc": glibc}}})
    by_shape = {r["shape"]: r for r in rows}
    assert by_shape["hopper"]["speedup"] == 3.0 and by_shape["hopper"]["speedup_vs_official_as_run"] == 3.3
    assert by_shape["humanoid"]["official_s"] is None and by_shape["humanoid"]["speedup"] is None
    capped = [dict(r, isa="avx2", speedup=r["speedup"] and r["speedup"] * 0.9) for r in rows]
    assert isa_check.lead_kept_under_the_cap(rows + capped) == {"hopper": 0.9}  # humanoid: no official


def test_checkouts_under_the_official_folder_are_used_unless_a_variable_names_one(tmp_path: Path, monkeypatch) -> None:
    for var, sub in isa_check.CHECKOUTS.items():
        monkeypatch.delenv(var, raising=False)
        mark = tmp_path / sub / official.MARKS[var]
        mark.parent.mkdir(parents=True)
        mark.write_text("")
    monkeypatch.setenv(official.REDQ_ENV, "/elsewhere/REDQ")
    said = isa_check.point_at_checkouts(tmp_path)
    assert said[official.DRQV2_ENV] == str((tmp_path / "drqv2").resolve()) == os.environ[official.DRQV2_ENV]
    assert said[official.REDQ_ENV] == "/elsewhere/REDQ"
    monkeypatch.delenv(official.DRQV2_ENV)
    assert "not set" in isa_check.point_at_checkouts(tmp_path / "empty")[official.DRQV2_ENV]


def test_pinning_takes_separate_physical_cores_not_two_hyperthreads_of_one(monkeypatch) -> None:
    chosen: list = []
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    monkeypatch.setattr(os, "sched_setaffinity", lambda pid, cpus: chosen.append(list(cpus)))
    siblings = {0: ("0", "0"), 1: ("0", "0"), 2: ("0", "1"), 3: ("0", "1")}  # cpu 1 is cpu 0's hyperthread
    monkeypatch.setattr(isa_check, "_core", siblings.get)
    assert isa_check.pin(2) == [0, 2] == chosen[-1]
    monkeypatch.setattr(isa_check, "_core", lambda cpu: None)  # no topology to read: the first two
    assert isa_check.pin(2) == [0, 1]


def test_a_bench_that_fails_ends_the_check_with_one_line_and_keeps_what_ended(tmp_path: Path, monkeypatch,
                                                                             capsys) -> None:
    def run_bench(bench, size, progress):
        if bench == "drqv2":
            raise RuntimeError("bench child benchmarks.drqv2_update (native, tuned) exited 1")
        return {"isa": {"native": {"same_as": "native"}}}

    monkeypatch.setattr(isa_check, "run_bench", run_bench)
    monkeypatch.setattr(isa_check, "pin", lambda cores: [0])
    assert isa_check.main(["all", "--out", str(tmp_path), "--official", str(tmp_path)]) == 1
    assert json.loads((tmp_path / "isa_redq.json").read_text())["isa_check"]["size"] == isa_check.SIZES["loan"]["redq"]
    assert not (tmp_path / "isa_drqv2.json").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"isa_check: drqv2 bench child benchmarks.drqv2_update (native, tuned) exited 1; the benches "
                   f"that ended are in {tmp_path}"]
