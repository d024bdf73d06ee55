"""The kernel picker (harness.kernels): the fastest option bitwise equal to the default wins, an
option that is not is refused however fast, picks are cached on the estimates' terms, and
REPLICATE_KERNELS forces or refuses with one line."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import torch

from agents.kernels import Choice
from harness import estimate, kernels
from replicate.cli import main
from tests.helpers import eval_rows, interrupting, tiny_spec


def _choice(delays: dict[str, float], wrong: tuple[str, ...] = (), default: str = "slow") -> Choice:
    def trial(option):
        def run():
            time.sleep(delays[option])
            x = torch.arange(6.0)
            return (x + 1e-6 if option in wrong else x,)
        return run
    return Choice("toy", tuple(delays), default, trial, "6")


def test_the_fastest_option_with_the_defaults_bits_wins_and_a_faster_wrong_one_is_refused():
    pick = kernels.measure(_choice({"slow": 0.02, "fast": 0.005, "wrong": 0.0}, wrong=("wrong",)), rounds=3)
    assert pick.option == "fast" and pick.why == "fastest" and pick.refused == ("wrong",)
    assert pick.ms["wrong"] < pick.ms["fast"] < pick.ms["slow"]
    # where nothing else is equal, the default stays
    assert kernels.measure(_choice({"slow": 0.01, "wrong": 0.0}, wrong=("wrong",)), rounds=2).option == "slow"


class _Agent:
    def __init__(self):
        self.used = None
        self.measured = 0

    def kernel_choices(self):
        def trial(option):
            self.measured += 1
            return lambda: (torch.ones(2),)
        return [Choice("adam", ("for-loop", "foreach"), "for-loop", trial, "2")]

    def use_kernels(self, picks):
        self.used = picks


def test_picks_are_cached_and_remeasured_when_the_load_changes(tmp_path, monkeypatch):
    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path))
    monkeypatch.setattr(estimate, "load_average", lambda: 0.5)
    a = _Agent()
    first = kernels.pick(a, "cpu")
    assert a.measured == 2 and not first["adam"]["cached"] and a.used == {"adam": first["adam"]["option"]}
    assert json.loads((tmp_path / "kernels.json").read_text())
    again = kernels.pick(a, "cpu")
    assert a.measured == 2 and again["adam"]["cached"]
    monkeypatch.setattr(estimate, "load_average", lambda: 9.0)
    kernels.pick(a, "cpu")
    assert a.measured == 4


def test_a_measurement_that_fails_runs_the_default_and_says_why(tmp_path, monkeypatch):
    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path))

    class Broken(_Agent):
        def kernel_choices(self):
            def trial(option):
                raise RuntimeError("out of memory")
            return [Choice("adam", ("for-loop", "foreach"), "for-loop", trial, "2")]

    a = Broken()
    got = kernels.pick(a, "cpu")["adam"]
    assert got["option"] == "for-loop" and got["why"] == "default" and "out of memory" in got["note"]
    assert a.used == {"adam": "for-loop"}


def test_replicate_kernels_forces_runs_defaults_or_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path))
    a = _Agent()
    monkeypatch.setenv(kernels.ENV, "adam=foreach")
    assert kernels.pick(a, "cpu") == {"adam": {"option": "foreach", "why": "forced", "cached": False}}
    monkeypatch.setenv(kernels.ENV, "default")
    assert kernels.pick(a, "cpu")["adam"]["why"] == "default" and a.used == {"adam": "for-loop"} and a.measured == 0
    for bad, says in (("adam=fused", "no option 'fused'"), ("adma=foreach", "no kernel choice 'adma'"),
                      ("adam", "expected 'default'")):
        monkeypatch.setenv(kernels.ENV, bad)
        with pytest.raises(ValueError, match=says):
            kernels.forced()
        assert main(["drqv2", "--tier", "ci", "--out", str(tmp_path / "o"), "--dry-run", "--no-estimate"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0] and "Traceback" not in err[0]


def test_a_run_resumed_under_other_picks_equals_a_straight_run_and_done_json_says_what_ran(tmp_path, monkeypatch):
    from harness.runner import Interrupted, execute
    from replications import PAPERS

    monkeypatch.setenv("REPLICATE_CACHE", str(tmp_path / "cache"))
    build = PAPERS["drqv2"].build_trainer
    monkeypatch.setenv(kernels.ENV, "adam=for-loop,shift=gather")
    straight = tiny_spec(tmp_path / "straight", budget=2000)
    assert execute(straight, build, quiet=True) == "ok"
    done = json.loads((Path(straight.run_dir) / "done.json").read_text())
    assert {k: v["option"] for k, v in done["kernels"].items()} == {"adam": "for-loop", "shift": "gather"}

    resumed = tiny_spec(tmp_path / "resumed", budget=2000)
    monkeypatch.setenv(kernels.ENV, "adam=foreach,shift=slice-copy")
    with pytest.raises(Interrupted):
        execute(resumed, interrupting(build, 1504), quiet=True)
    monkeypatch.setenv(kernels.ENV, "adam=for-loop,shift=gather")
    assert execute(resumed, build, quiet=True) == "ok"
    assert len(eval_rows(straight.run_dir)) >= 2 and eval_rows(resumed.run_dir) == eval_rows(straight.run_dir)
    monkeypatch.delenv(kernels.ENV)
    measured = tiny_spec(tmp_path / "measured", budget=2000)
    assert execute(measured, build, quiet=True) == "ok"
    assert eval_rows(measured.run_dir) == eval_rows(straight.run_dir)
    assert {v["why"] for v in json.loads((Path(measured.run_dir) / "done.json").read_text())["kernels"].values()} \
        == {"fastest"}
