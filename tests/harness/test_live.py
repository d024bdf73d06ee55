"""--live: a run streams its evaluations and training rows to RUN_DIR/live.rrd while it trains,
and to a rerun viewer when one listens."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.runner import RunSpec, execute
from replicate import paper_sweep
from harness import live
from harness.trainer import Trainer


def _print(path: Path) -> str:
    p = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", str(path)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return p.stdout


class Tiny(Trainer):
    """A trainer of the runner's shape: 250 env steps a step, a loss that falls."""

    action_repeat = 1

    def __init__(self, seen: list):
        self.env_steps = self.agent_steps = self.updates = 0
        self.seen = seen

    def step(self):
        self.env_steps += 250
        self.agent_steps = self.env_steps
        self.updates += 1
        # what a viewer would see by now: the recording as flushed so far
        path = self.run_dir / "live.rrd"
        if self.env_steps == 1500 and path.exists():
            self.seen.append(_print(path))
        return {"critic_loss": 1.0 / self.updates, "actor_loss": -0.1 * self.updates}

    def evaluate(self):
        return {"return_mean": self.env_steps / 10.0, "return_std": 1.0, "episodes": 1}

    def state_dict(self):
        return {"n": self.env_steps}

    def load_state_dict(self, state):
        self.env_steps = self.agent_steps = state["n"]

    def close(self):
        pass


def spec(tmp_path: Path) -> RunSpec:
    settings = {"env": {}, "agent": {}, "run": {"eval_every_frames": 1000, "train_log_every_frames": 500,
                                                "checkpoint_every_frames": 10_000}}
    return RunSpec(paper="drqv2", tier="ci", arm="drqv2", task="cartpole_balance", seed=3, budget=3000,
                   settings=settings, settings_hash="x", protocol_sha="y", run_dir=str(tmp_path / "run"))


def build(seen):
    def make(s):
        t = Tiny(seen)
        t.run_dir = Path(s.run_dir)
        return t
    return make


def test_live_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.delenv(live.ENV, raising=False)
    assert execute(spec(tmp_path), build([]), quiet=True) == "ok"
    assert not list((tmp_path / "run").glob("live*.rrd"))


def test_live_streams_evaluations_and_training_rows_while_the_run_trains(tmp_path, monkeypatch):
    monkeypatch.setenv(live.ENV, "1")
    seen: list[str] = []
    assert execute(spec(tmp_path), build(seen), quiet=True) == "ok"
    # mid-run (1500 of 3000 env steps), the file already held the first evaluations and losses
    assert seen and "/cartpole_balance/drqv2/seed_3" in seen[0] and "/train/cartpole_balance/drqv2/seed_3/critic_loss" in seen[0]
    final = _print(tmp_path / "run" / "live.rrd")
    for entity in ("/cartpole_balance/drqv2/seed_3 ", "/train/cartpole_balance/drqv2/seed_3/critic_loss",
                   "/train/cartpole_balance/drqv2/seed_3/actor_loss", "/train/cartpole_balance/drqv2/seed_3/fps",
                   "/train/cartpole_balance/drqv2/seed_3/eval/return_std"):
        assert entity in final, entity
    assert final.count("/cartpole_balance/drqv2/seed_3 ") > seen[0].count("/cartpole_balance/drqv2/seed_3 ")
    verify = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(tmp_path / "run" / "live.rrd")],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def test_live_flag_sets_the_switch_the_runner_reads(monkeypatch, capsys):
    monkeypatch.setenv(live.ENV, "0")  # restored (unset) after the test
    monkeypatch.delenv(live.ENV)
    a = paper_sweep._paper_parser("redq").parse_args(["--live", "--dry-run"])
    assert a.live is True
    assert paper_sweep.cmd_paper("redq", ["--tier", "ci", "--live", "--dry-run"]) == 0
    import os

    assert os.environ.get(live.ENV) == "1"


def test_no_viewer_listening_never_blocks_a_run(tmp_path, monkeypatch):
    """Connecting to no viewer blocks for seconds, so the recorder asks first, with a short
    timeout, and then never connects: counted, not timed."""
    import rerun as rr

    port = _free_port()
    monkeypatch.setenv(live.ENV, f"rerun+http://127.0.0.1:{port}/proxy")
    probes, real = [], socket.create_connection

    def probe(addr, timeout=None, *args, **kwargs):
        probes.append((addr, timeout))
        return real(addr, timeout, *args, **kwargs)

    def connect(self, *args, **kwargs):
        raise AssertionError("the recorder connected to a port where nothing listens")

    monkeypatch.setattr(live.socket, "create_connection", probe)
    monkeypatch.setattr(rr.RecordingStream, "connect_grpc", connect)
    rec = live.LiveRecorder.for_run(spec(tmp_path), tmp_path)
    assert rec is not None and rec.viewer is None  # nothing listens there: the file only
    rec.on_eval({"env_steps": 0, "return_mean": 1.0})
    rec.close()
    assert [addr for addr, _ in probes] == [("127.0.0.1", port)]  # asked once, then left alone
    assert 0 < probes[0][1] <= 1.0
    assert (tmp_path / "live.rrd").stat().st_size > 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_reaches_a_listening_viewer(tmp_path, monkeypatch):
    """A rerun server on this machine (``rerun --port P --save FILE`` keeps what it receives)."""
    port = _free_port()
    saved = tmp_path / "viewer.rrd"
    server = subprocess.Popen([sys.executable, "-m", "rerun", "--port", str(port), "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)  # its own group: the wrapper starts the viewer binary
    try:
        deadline = time.time() + 30
        while not live._viewer_listening(("127.0.0.1", port)):
            if time.time() > deadline:
                pytest.skip("the rerun server did not start")
            time.sleep(0.2)
        monkeypatch.setenv(live.ENV, f"rerun+http://127.0.0.1:{port}/proxy")
        rec = live.LiveRecorder.for_run(spec(tmp_path), tmp_path / "r")
        assert rec.viewer
        for i in range(3):
            rec.on_eval({"env_steps": 1000 * i, "return_mean": 10.0 * i})
        rec.close()
        time.sleep(1.0)
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # the viewer binary too, not only `python -m rerun`
        server.wait(timeout=30)
    assert "/cartpole_balance/drqv2/seed_3" in _print(saved)
