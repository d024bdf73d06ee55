"""The runner on DrQ-v2 runs: divergence, unwritable places, mismatches. Determinism, resume equals
a straight run and finished runs skipped are every paper's contract (test_trainer_contract.py);
interruption and damaged files are the fault suite's (test_faults.py)."""

import json
import os

import pytest

import replications
from harness.runner import RunError, execute, prepare
from tests.helpers import tiny_spec


def test_resume_with_a_different_protocol_is_refused_naming_fields(tmp_path):
    spec = tiny_spec(tmp_path, budget=1000)
    assert execute(spec, replications.build_trainer, quiet=True) == "ok"
    changed = tiny_spec(tmp_path, budget=1000, extra={"agent": {"lr": 3e-4}})
    with pytest.raises(RunError, match=r"settings\.agent\.lr \(0\.0001 -> 0\.0003\)"):
        prepare(changed)


def test_non_finite_loss_stops_the_run_as_diverged(tmp_path):
    spec = tiny_spec(tmp_path, budget=2000)

    def build_diverging(s):
        trainer = replications.build_trainer(s)
        update = trainer.agent.update

        def bad_update(sampler, agent_steps):
            out = update(sampler, agent_steps)
            return {**out, "critic_loss": float("nan")} if out else out

        trainer.agent.update = bad_update
        return trainer

    assert execute(spec, build_diverging, quiet=True) == "diverged"
    done = json.loads(open(os.path.join(spec.run_dir, "done.json")).read())
    assert done["status"] == "diverged" and "critic_loss is nan" in done["reason"]


def test_unwritable_output_is_one_clear_error(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    spec = tiny_spec(ro / "sub", budget=1000)
    if os.geteuid() == 0:  # root writes anywhere; use a path under a file instead
        (tmp_path / "file").write_text("")
        spec = tiny_spec(tmp_path / "file" / "sub", budget=1000)
    with pytest.raises(RunError, match="not writable"):
        prepare(spec)
