"""The evaluation loop every trainer runs: the deterministic policy for a number of episodes on an
env seeded by (root seed, evaluation index, episode), so evaluating never moves a training stream.

Finished episodes are kept across an interruption (without it a Ctrl-C in a 10-episode pixel
evaluation loses them all and the resumed run evaluates from episode 0). While the runner holds
:func:`kept_episodes` open, each episode's return and length go to ``RUN_DIR/eval_partial.json``
as it ends; the next evaluation at the same point (env steps, updates, evaluation index, episode
count) whose agent state hashes the same (its ``state_dict``: networks, optimizers and generators,
so the policy is the one that played them) takes them as they are and plays only the rest. Each
episode has its own seed, so that is what a straight evaluation would have returned; episodes of
a shared env stream (``seed_each=False``) and a traced first episode are played again, and so
is an episode being recorded (``--video``, harness/video.py).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.progress import eval_episode_done, eval_step_done
from harness.records import write_text_atomic
from harness import video
from harness.seeding import seed_stream

PARTIAL = "eval_partial.json"
_kept: dict | None = None
"""The evaluation in progress, while the runner keeps its episodes: path, env steps, updates."""
_watchers: list = []
"""Callables told ``(episode, return, agent steps)`` as each episode ends (``replicate replay``)."""


@contextlib.contextmanager
def watching(callback):
    """Tell ``callback(episode, return, length)`` of each evaluation episode as it ends, kept ones included."""
    _watchers.append(callback)
    try:
        yield
    finally:
        _watchers.remove(callback)


@contextlib.contextmanager
def kept_episodes(path: Path, env_steps: int, updates: int):
    """Keep the finished episodes of the evaluation run inside in ``path`` (see the module)."""
    global _kept
    _kept = {"path": Path(path), "env_steps": int(env_steps), "updates": int(updates)}
    try:
        yield
    finally:
        _kept = None


def _walk(h, obj) -> None:
    if isinstance(obj, dict):
        for k in sorted(obj, key=str):
            h.update(str(k).encode())
            _walk(h, obj[k])
    elif isinstance(obj, (list, tuple)):
        for x in obj:
            _walk(h, x)
    elif hasattr(obj, "detach") and hasattr(obj, "cpu"):  # a tensor
        t = obj.detach().cpu()
        h.update(str((t.dtype, tuple(t.shape))).encode())
        h.update(t.contiguous().view(-1).numpy().tobytes() if t.dtype.is_floating_point or t.numel() else b"")
    elif isinstance(obj, np.ndarray):
        h.update(obj.tobytes())
    else:
        h.update(repr(obj).encode())


def fingerprint(agent) -> str | None:
    """A hash of ``agent.state_dict()`` (None when it has none or it cannot be read)."""
    try:
        state = agent.state_dict()
    except Exception:  # noqa: BLE001 - no state to compare: nothing is reused
        return None
    h = hashlib.sha256()
    try:
        _walk(h, state)
    except Exception:  # noqa: BLE001
        return None
    return h.hexdigest()[:24]


def _load_kept(ctx: dict, evaluation: int, episodes: int, print_: str | None) -> dict:
    """Episode index -> (return, length) kept for this evaluation, or {}."""
    try:
        data = json.loads(ctx["path"].read_text())
    except (OSError, ValueError):
        return {}
    same = (data.get("env_steps") == ctx["env_steps"] and data.get("updates") == ctx["updates"]
            and data.get("evaluation") == evaluation and data.get("episodes") == episodes
            and print_ is not None and data.get("fingerprint") == print_)
    if not same:
        return {}
    return {int(i): (float(r), int(n)) for i, r, n in data.get("done", [])}


def _save_kept(ctx: dict, evaluation: int, episodes: int, print_: str | None, done: dict) -> None:
    data = {"env_steps": ctx["env_steps"], "updates": ctx["updates"], "evaluation": evaluation,
            "episodes": episodes, "fingerprint": print_, "done": [[i, r, n] for i, (r, n) in sorted(done.items())]}
    try:  # a Ctrl-C mid-write leaves no .tmp behind and goes on up
        write_text_atomic(ctx["path"], json.dumps(data) + "\n", unique=True)
    except OSError:
        pass  # a full disk costs the kept episodes, never the evaluation


@dataclass
class Episodes:
    """What one evaluation saw."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    """Agent steps per episode."""
    trace: list[tuple[Any, Any, float]] = field(default_factory=list)
    """(obs, action, reward) of the first episode, when traced (REDQ's Q bias reads it)."""
    kept: int = 0
    """Episodes taken from an interrupted evaluation at the same point (not played again)."""

    def summary(self) -> dict[str, float]:
        """eval.csv's return_mean, return_std and episodes."""
        return {"return_mean": float(np.mean(self.returns)), "return_std": float(np.std(self.returns)),
                "episodes": len(self.returns)}


def run_episodes(env, agent, seed: int, evaluation: int, episodes: int, agent_steps: int,
                 trace_first: bool = False, seed_each: bool = True) -> Episodes:
    """``episodes`` episodes of ``agent.act(..., eval_mode=True)`` on ``env``, episode ``ep`` of
    evaluation ``evaluation`` reset with ``seed_stream(seed, "eval_episode", evaluation, ep)``;
    with ``seed_each=False`` reset unseeded (the env's own stream continues, as the official
    REDQ ``test_agent`` resets its test env)."""
    out = Episodes()
    ctx = _kept if seed_each else None
    print_ = fingerprint(agent) if ctx is not None else None
    kept = _load_kept(ctx, evaluation, episodes, print_) if ctx is not None else {}
    if trace_first:
        kept.pop(0, None)  # its trace is not kept: played again
    tape = video.active()  # --video: the episodes it wants are played again, so their video is whole
    for ep in [i for i in kept if tape is not None and tape.wants(i)]:
        kept.pop(ep)
    finished: dict[int, tuple[float, int]] = dict(kept)
    for ep in range(episodes):
        if ep in kept:
            r, n = kept[ep]
            out.returns.append(r)
            out.lengths.append(n)
            _episode_ended(ep, r, n)
            continue
        taping = tape is not None and tape.wants(ep)
        obs, _ = env.reset(seed=seed_stream(seed, "eval_episode", evaluation, ep) if seed_each else None)
        if taping:
            tape.frame(env, obs)
        total, n, done = 0.0, 0, False
        while not done:
            action = agent.act(obs, agent_steps, eval_mode=True)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            if ep == 0 and trace_first:
                out.trace.append((obs, action, float(reward)))
            total, n, done = total + float(reward), n + 1, terminated or truncated
            obs = next_obs
            if taping:
                tape.frame(env, obs)
            eval_step_done()
        out.returns.append(total)
        out.lengths.append(n)
        if ctx is not None:
            finished[ep] = (total, n)
            _save_kept(ctx, evaluation, episodes, print_, finished)
        _episode_ended(ep, total, n)
    out.kept = len(kept)
    return out


def _episode_ended(ep: int, total: float, n: int) -> None:
    for tell in list(_watchers):
        tell(ep, total, n)
    eval_episode_done()
