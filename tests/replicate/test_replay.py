"""`replicate replay` and the report's videos, on one tiny real run recorded with --video:
replay's returns are the run's evaluation at the checkpoint's frames to the digit (the same
seeds), --out decodes to every episode's frames, report.html embeds the video, report.md links it,
report.rrd carries it as rerun's own video; bad input is one line, exit 2."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from harness import video
from harness.runner import execute
from replicate import cli
from tests.helpers import eval_rows
from tests.harness.test_video import decoded, pixel_spec

av = pytest.importorskip("av")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    import replications

    out = tmp_path_factory.mktemp("replay")
    spec = pixel_spec(out)
    old = os.environ.get(video.ENV)
    os.environ[video.ENV] = "1"
    try:
        assert execute(spec, replications.build_trainer, quiet=True) == "ok"
    finally:
        if old is None:
            os.environ.pop(video.ENV)
        else:
            os.environ[video.ENV] = old
    return spec


def test_replay_returns_are_the_runs_last_evaluation(recorded, tmp_path, capsys):
    last = eval_rows(recorded.run_dir)[-1]
    assert last["env_steps"] == "150"  # the final checkpoint follows the final evaluation
    mp4 = tmp_path / "agent.mp4"
    assert cli.main(["replay", recorded.run_dir, "--out", str(mp4)]) == 0
    out = capsys.readouterr().out
    assert f"return_mean {last['return_mean']}, return_std {last['return_std']} over 2 episode(s)" in out
    assert out.count("  episode ") == 2
    assert len(decoded(mp4)) == 2 * 26  # both episodes, one after the other
    assert not (Path(recorded.run_dir) / "eval_partial.json").exists()


def test_replay_of_a_mid_run_checkpoint_is_the_evaluation_due_there(recorded, tmp_path, capsys):
    """A checkpoint taken mid-run precedes the evaluation due at its frames: replay plays that one."""
    import replications
    from harness.runner import Interrupted
    from tests.helpers import interrupting

    spec = pixel_spec(tmp_path)
    with pytest.raises(Interrupted):  # Ctrl-C at 100 frames: the checkpoint there, its evaluation not yet made
        execute(spec, interrupting(replications.build_trainer, 100), quiet=True)
    assert [r["env_steps"] for r in eval_rows(spec.run_dir)] == ["0", "50"]
    rows = {r["env_steps"]: r for r in eval_rows(recorded.run_dir)}
    assert cli.main(["replay", recorded.run_dir, "--checkpoint", str(Path(spec.run_dir) / "checkpoint.pt")]) == 0
    assert f"return_mean {rows['100']['return_mean']}," in capsys.readouterr().out


def test_report_embeds_links_and_records_the_last_video(recorded, tmp_path):
    tier = tmp_path / "drqv2" / "ci"
    shutil.copytree(Path(recorded.run_dir).parents[2], tier)
    assert cli.main(["report", str(tier)]) in (0, 1)
    rows = json.loads((tier / "report.json").read_text())["videos"]
    assert [(r["arm"], r["seed"], r["env_steps"], r["evaluations_recorded"]) for r in rows] == [("drqv2", 3, 150, 4)]
    assert (tier / rows[0]["path"]).is_file()
    page = (tier / "report.html").read_text()
    assert page.count('<video controls') == 1 and "data:video/mp4;base64," in page
    assert f"]({rows[0]['path']})" in (tier / "report.md").read_text()
    printed = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", "-vvv", str(tier / "report.rrd")],
                             capture_output=True, text=True, timeout=60)
    assert printed.returncode == 0, printed.stderr
    assert "/pixel_reach/video/drqv2/seed_3" in printed.stdout
    assert "AssetVideo" in printed.stdout and "VideoFrameReference" in printed.stdout


@pytest.mark.parametrize("args, words", [
    (["{tmp}/nowhere"], "no such directory"),
    (["{tmp}"], "not a run directory"),
    (["{run}", "--checkpoint", "{tmp}/none.pt"], "no checkpoint"),
    (["{run}", "--out", "{tmp}/agent.avi"], "expected a FILE.mp4"),
    (["{run}", "--episodes", "0"], "expected 1 to 1000"),
])
def test_bad_input_is_one_line_exit_2(recorded, tmp_path, capsys, args, words):
    argv = [a.format(tmp=tmp_path, run=recorded.run_dir) for a in args]
    assert cli.main(["replay", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err


def test_a_checkpoint_of_another_run_is_refused(recorded, tmp_path, capsys):
    other = tmp_path / "seed_9"
    shutil.copytree(recorded.run_dir, other)
    manifest = json.loads((other / "manifest.json").read_text())
    (other / "manifest.json").write_text(json.dumps({**manifest, "seed": 9}))
    assert cli.main(["replay", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another run" in err


def test_video_is_refused_where_nothing_can_be_drawn(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(video.ENV, raising=False)
    assert cli.main(["lidar", "--tier", "ci", "--video", "--dry-run", "--no-estimate", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--video: lidar:" in err
    assert video.ENV not in os.environ


def test_report_html_keeps_its_videos_within_the_bound(tmp_path):
    from reports import render
    from reports import report as rep

    clips = []
    for i, size in enumerate([render.VIDEO_INLINE_BYTES + 1] + [700_000] * 14):
        (tmp_path / f"v{i}.mp4").write_bytes(b"\0" * size)
        clips.append({"path": f"v{i}.mp4", "bytes": size})
    inline = rep._inline_videos(tmp_path, clips)
    assert "v0.mp4" not in inline  # over 1 MiB: linked
    assert sum(len(b) for b in inline.values()) <= render.VIDEO_INLINE_TOTAL
    assert len(inline) == render.VIDEO_INLINE_TOTAL // 700_000
    linked = render._html_block(render.Video("v0.mp4", "a seed 0"), {}, inline)
    shown = render._html_block(render.Video("v1.mp4", "a seed 1"), {}, inline)
    assert '<a href="v0.mp4">' in linked and "<video" not in linked
    assert "<video" in shown and "data:video/mp4;base64," in shown
