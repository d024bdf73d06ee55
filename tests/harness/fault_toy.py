"""A toy run for the fault-injection suite: the real runner (harness.runner.execute) driving a
trainer that takes microseconds a step, whose episodes carry state a mid-episode checkpoint would
lose (so a resume that cut an episode would show in eval.csv), and which fires faults at chosen
points from ``TOY_FAULTS`` (JSON): a signal at a step, during the k-th evaluation, during the
k-th checkpoint write (a second one) or at start-up; SIGKILL at the k-th checkpoint write, just
before done.json, or at a step.

``python -m tests.harness.fault_toy RUN_DIR BUDGET [SEED]`` runs one and exits as the CLI does
(0 ok, 1 failed, 2 refused, 130 interrupted), printing the exit line on stderr.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

import protocols
from harness.runner import Interrupted, RunError, RunSpec, execute
from harness.trainer import Trainer

SETTINGS = {"env": {"episode_length": 7}, "agent": {},
            "run": {"eval_every_frames": 10, "eval_episodes": 1, "checkpoint_every_frames": 14,
                    "train_log_every_frames": 5, "checkpoint_every_s": 0}}


def toy_spec(run_dir: Path | str, budget: int, seed: int = 0, settings: dict | None = None) -> RunSpec:
    settings = settings or SETTINGS
    return RunSpec(paper="toy", tier="ci", arm="toy", task="count", seed=seed, budget=budget, settings=settings,
                   settings_hash=protocols.settings_hash({"settings": settings}), protocol_sha="toy",
                   run_dir=str(run_dir))


def faults() -> dict:
    return json.loads(os.environ.get("TOY_FAULTS", "{}"))


def _signal(name: str) -> None:
    if os.environ.get("TOY_SIGNAL_FILE"):  # when it was sent, for the test that times the reaction
        Path(os.environ["TOY_SIGNAL_FILE"]).write_text(repr(time.time()))
    os.kill(os.getpid(), getattr(signal, name))


class ToyTrainer(Trainer):
    def __init__(self, spec: RunSpec) -> None:
        self.f = faults()
        self.seed = spec.seed
        self.rng = np.random.default_rng(spec.seed)
        self.L = int(spec.settings["env"]["episode_length"])
        self.w = 0.0
        self.t, self.ep = 0, 0.0  # inside the episode: not in the checkpoint, as an env's state is not
        self.env_steps = self.agent_steps = self.updates = self.episodes = 0
        self.evaluations = self.saves = 0
        self.cost = {}
        if "signal_in_build" in self.f:
            _signal(self.f["signal_in_build"])
            time.sleep(5)

    @property
    def at_episode_boundary(self) -> bool:
        return self.t == 0

    def step(self) -> dict:
        x = float(self.rng.normal())
        self.ep += x
        self.t += 1
        if self.t == self.L:
            self.w += 0.1 * self.ep
            self.t, self.ep = 0, 0.0
            self.episodes += 1
        self.env_steps += 1
        self.agent_steps += 1
        self.updates += 1
        if self.f.get("step_sleep_s"):
            time.sleep(self.f["step_sleep_s"])
        if self.f.get("signal_at_step") == self.env_steps:
            _signal(self.f.get("signal", "SIGINT"))
        if self.f.get("kill_at_step") == self.env_steps:
            _signal("SIGKILL")
        return {"loss": x * x}

    def evaluate(self) -> dict:
        self.evaluations += 1
        if self.f.get("signal_in_eval") == self.evaluations:
            _signal(self.f.get("signal", "SIGINT"))
            for _ in range(100):  # a long evaluation (10 s): the signal must cut it short
                time.sleep(0.1)
        r = np.random.default_rng(1000 + self.evaluations)
        return {"return_mean": round(self.w + float(r.normal()), 6), "return_std": 0.0, "episodes": 1}

    def state_dict(self) -> dict:
        self.saves += 1
        if self.f.get("kill_in_save") == self.saves:
            _signal("SIGKILL")
        if self.f.get("kill_in_new_save"):  # once per checkpoint: the chain of kill, resume, kill, ...
            marks = Path(os.environ["TOY_MARKS"])
            key = f"{self.env_steps}:{self.evaluations}"
            done = marks.read_text().split() if marks.exists() else []
            if key not in done:
                marks.write_text(" ".join(done + [key]))
                _signal("SIGKILL")
        if self.f.get("signal_in_save") == self.saves:
            _signal(self.f.get("signal", "SIGINT"))  # a second Ctrl-C while the checkpoint is written
            time.sleep(0.3)
            _signal(self.f.get("signal", "SIGINT"))
        return {"rng": self.rng.bit_generator.state, "w": self.w, "evaluations": self.evaluations,
                "counters": [self.env_steps, self.agent_steps, self.updates, self.episodes]}

    def load_state_dict(self, s: dict) -> None:
        self.rng.bit_generator.state = s["rng"]
        self.w, self.evaluations = float(s["w"]), int(s["evaluations"])
        self.env_steps, self.agent_steps, self.updates, self.episodes = (int(x) for x in s["counters"])

    def final_figures(self) -> dict:
        if self.f.get("kill_before_done"):
            _signal("SIGKILL")
        if self.f.get("signal_before_done"):
            _signal(self.f.get("signal", "SIGINT"))
        return {}


def build(spec: RunSpec) -> ToyTrainer:
    return ToyTrainer(spec)


def main(argv: list[str]) -> int:
    run_dir, budget = argv[0], int(argv[1])
    seed = int(argv[2]) if len(argv) > 2 else 0
    try:
        status = execute(toy_spec(run_dir, budget, seed), build, quiet=True)
    except Interrupted as e:
        if os.environ.get("TOY_SIGNAL_FILE"):  # when the signal was acted on (before interpreter teardown)
            Path(os.environ["TOY_SIGNAL_FILE"] + ".acted").write_text(repr(time.time()))
        print(f"replicate: {e}", file=sys.stderr)
        return 130
    except RunError as e:
        print(f"replicate: error: {e}", file=sys.stderr)
        return 2
    return 0 if status in ("ok", "skipped") else 1


def forked_main(argv: list[str], env: dict, cwd: str, out_path: str, err_path: str,
                fsize_limit: int | None = None) -> None:
    """``python -m tests.harness.fault_toy ARGV`` in a process forked from a server that imported
    this module (and torch) once (tests/harness/test_faults.py's ``run_toy``): the same process
    (real signals, SIGKILL, exit status, stdout and stderr in files) without the 2-4 s start-up."""
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    for fd, path in ((1, out_path), (2, err_path)):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(f, fd)
        os.close(f)
    if fsize_limit is not None:  # a full disk: the write fails with EFBIG instead of SIGXFSZ
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_limit, fsize_limit))
    sys.exit(main(argv))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
