"""--tensorboard (issue 28, item 9): each eval.csv and train.csv row as TensorBoard scalars, in
the events-file format TensorBoard reads, written without TensorFlow or the tensorboard package."""

import csv
import struct

import pytest

from harness import tensorboard as tb


def test_crc32c_and_the_masked_crc_are_tfrecords():
    assert tb.crc32c(b"123456789") == 0xE3069283  # the CRC-32C check value
    assert tb.crc32c(b"") == 0
    header = struct.pack("<Q", 0)
    assert tb.masked_crc(header) == (((tb.crc32c(header) >> 15) | (tb.crc32c(header) << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def test_events_round_trip(tmp_path):
    w = tb.TensorBoardWriter(tmp_path, 0)
    w.on_eval({"env_steps": 1000, "agent_steps": 500, "updates": 10, "return_mean": 12.5, "return_std": 1.0,
               "episodes": 5, "wall_s": 3.0, "note": "text"})
    w.on_train_row({"env_steps": 2000, "critic_loss": 0.25, "fps": float("nan")})
    w.close()
    (path,) = (tmp_path / "tb").glob("events.out.tfevents.*")
    events = tb.read_events(path)
    assert events[0]["file_version"] == "brain.Event:2" and events[0]["step"] == 0
    assert events[1]["step"] == 1000 and events[1]["scalars"] == {"eval/updates": 10.0, "eval/return_mean": 12.5,
                                                                  "eval/return_std": 1.0, "eval/wall_s": 3.0}
    assert events[2]["step"] == 2000 and events[2]["scalars"] == {"train/critic_loss": 0.25}  # NaN left out
    data = bytearray(path.read_bytes())
    data[-5] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="CRC"):
        tb.read_events(path)


def test_off_unless_asked(tmp_path, monkeypatch):
    monkeypatch.delenv(tb.ENV, raising=False)
    assert tb.TensorBoardWriter.for_run(tmp_path) is None and not (tmp_path / "tb").exists()


def test_a_run_writes_its_rows_as_scalars(tmp_path, monkeypatch):
    from harness.runner import execute
    from tests.harness.fault_toy import ToyTrainer, toy_spec

    monkeypatch.setenv(tb.ENV, "1")
    monkeypatch.delenv("TOY_FAULTS", raising=False)
    run = tmp_path / "run"
    assert execute(toy_spec(run, 30), ToyTrainer, quiet=True) == "ok"
    (path,) = (run / "tb").glob("events.out.tfevents.*")
    events = tb.read_events(path)
    evals = [(e["step"], e["scalars"]["eval/return_mean"]) for e in events if "eval/return_mean" in e.get("scalars", {})]
    with open(run / "eval.csv") as f:
        rows = [(int(r["env_steps"]), float(r["return_mean"])) for r in csv.DictReader(f)]
    assert [s for s, _ in evals] == [s for s, _ in rows]
    assert [v for _, v in evals] == pytest.approx([v for _, v in rows], rel=1e-6)  # float32 in the file
    assert any(k.startswith("train/") for e in events for k in e.get("scalars", {}))


def test_tensorboard_reads_the_file_where_it_is_installed(tmp_path):
    acc_mod = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    w = tb.TensorBoardWriter(tmp_path, 0)
    for step in (0, 1000, 2000):
        w.on_eval({"env_steps": step, "return_mean": step / 10})
    w.close()
    acc = acc_mod.EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    assert [(s.step, s.value) for s in acc.Scalars("eval/return_mean")] == [(0, 0.0), (1000, 100.0), (2000, 200.0)]
