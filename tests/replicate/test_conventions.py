"""CLI conventions (issue 16, item 7): --version, --help with a description and examples for every
command, answered without running anything; doctor names the GL backend runs will use and judges
its render rate per tier."""

import pytest

from replicate import cli, doctor
from replications import PAPERS

COMMANDS = ["list", "report", "doctor", "bench", "nightly", *sorted(PAPERS)]


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("replicate-rl ") and "commit" in out and len(out.strip().splitlines()) == 1


def test_top_level_help_has_a_description_and_examples(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "replicate drqv2 --tier ci --dry-run" in out and "`" not in out
    for cmd in ("list", "report", "nightly", "doctor", "bench"):
        assert f"  {cmd}" in out


@pytest.mark.parametrize("cmd", COMMANDS)
def test_every_command_answers_help_without_running(cmd, capsys, monkeypatch):
    ran = []
    monkeypatch.setattr(doctor, "render_rates", lambda b: ran.append(b) or {})
    monkeypatch.setattr("benchmarks.run_benchmark", lambda *a, **k: ran.append("bench") or {})
    monkeypatch.setattr("reports.report.write", lambda *a, **k: ran.append("report") or {})
    assert cli.main([cmd, "--help"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith(f"usage: replicate {cmd}"), out
    assert "examples:" in out and err == "" and not ran
    description = out.split("\n\n")[1]
    assert description[0].isupper() and not description.startswith(("options", "positional")), description


def test_doctor_names_the_backend_and_judges_render_health(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    assert doctor.backend_in_use(["egl", "osmesa"]).startswith("egl (MUJOCO_GL is set)")
    monkeypatch.delenv("MUJOCO_GL")
    assert doctor.backend_in_use(["osmesa"]).startswith("osmesa (MUJOCO_GL unset")
    lines = doctor.render_health({"48px_shadow_1024": 400.0, "84px_shadow_1024": 120.0})
    assert any(ln.startswith("tier ci: 400") and "(healthy;" in ln for ln in lines)
    assert any(ln.startswith("tier paper: 120") and "SLOW" in ln for ln in lines)


@pytest.mark.parametrize("chosen,code", [("bogus", 2), ("osmesa", 2), ("egl", 0)])
def test_doctor_fails_when_mujoco_gl_names_a_backend_that_cannot_render(chosen, code, monkeypatch, capsys):
    """A run would fail to render under such a MUJOCO_GL, so doctor must not say all is well."""
    monkeypatch.setenv("MUJOCO_GL", chosen)
    monkeypatch.setattr(doctor, "available_backends", lambda: ["egl", "osmesa"])
    monkeypatch.setattr(doctor, "render_rates", lambda b: {"48px_shadow_1024": 400.0} if b == "egl" else "error: no")
    monkeypatch.setattr(doctor, "renders_one_frame", lambda b: None)  # the quick probe passes; the rates decide
    assert doctor.main([]) == code
    err = capsys.readouterr().err
    if chosen == "bogus":  # refused before any probe
        assert "MUJOCO_GL=bogus is not a backend mujoco knows (egl, osmesa, glfw)" in err
    else:
        assert ("names no backend that renders here (rendering: egl)" in err) == (code == 2)


def test_doctor_refuses_a_backend_that_cannot_render_one_frame_before_measuring_rates(monkeypatch, capsys):
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    measured = []
    monkeypatch.setattr(doctor, "render_rates", lambda b: measured.append(b) or {})
    monkeypatch.setattr(doctor, "renders_one_frame", lambda b: "no frame within 60 s")
    assert doctor.main([]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "doctor: MUJOCO_GL=glfw cannot render here (no frame within 60 s); unset it or set another"
    assert not measured
