"""The official updates, unchanged, as the anchors of the update benches' speed goals.

``DRQV2_OFFICIAL`` names a checkout of facebookresearch/drqv2 (measured at c0c650b) and
``REDQ_OFFICIAL`` one of watchernyu/REDQ (at 75e013d); the benches time their ``drqv2.py``
``DrQV2Agent.update`` and ``redq/algos/redq_sac.py`` ``REDQSACAgent.train`` beside ours, in the same
process and rounds, with the official configs' settings. Nothing of theirs is edited or copied: the
two modules the official DrQ-v2 imports and never calls in its agent (``hydra``, ``omegaconf``, whose
pinned versions do not install on this Python) are empty stand-ins, and the official replay
iterator (DataLoader workers reading episode files) is replaced by a plain iterator over batches
already drawn, so the official figure leaves its sampling out while ours keeps it in.
"""

from __future__ import annotations

import importlib
import os
import sys
import types
from collections.abc import Iterator
from typing import Any

import numpy as np

DRQV2_ENV, REDQ_ENV = "DRQV2_OFFICIAL", "REDQ_OFFICIAL"


MARKS = {DRQV2_ENV: "drqv2.py", REDQ_ENV: os.path.join("redq", "algos", "redq_sac.py")}
"""The file a checkout must hold for the bench to import it."""


def where(var: str) -> str | None:
    """The checkout ``var`` names, or None (the bench then says how to add the official row)."""
    path = os.environ.get(var)
    return path if path and os.path.isfile(os.path.join(path, MARKS[var])) else None


def missing(var: str, repo: str) -> dict[str, str]:
    if os.environ.get(var):
        return {"official": f"not run: {var}={os.environ[var]} holds no {MARKS[var]} (a checkout of {repo})"}
    return {"official": f"not run: set {var} to a checkout of {repo} to time it beside ours"}


def _import_from(path: str, name: str) -> Any:
    if path not in sys.path:
        sys.path.insert(0, path)
    return importlib.import_module(name)


def drqv2_agent(path: str, action_dim: int = 1) -> Any:
    """The official ``DrQV2Agent`` on 84x84x9 frames with cfgs/config.yaml's agent settings
    (lr 1e-4, feature 50, hidden 1024, tau 0.01, clip 0.3, use_tb true) and medium.yaml's schedule."""
    sys.modules.setdefault("hydra", types.ModuleType("hydra"))
    if "omegaconf" not in sys.modules:
        stand_in = types.ModuleType("omegaconf")
        stand_in.OmegaConf = None  # type: ignore[attr-defined]
        sys.modules["omegaconf"] = stand_in
    drqv2 = _import_from(path, "drqv2")
    return drqv2.DrQV2Agent(obs_shape=(9, 84, 84), action_shape=(action_dim,), device="cpu", lr=1e-4,
                            feature_dim=50, hidden_dim=1024, critic_target_tau=0.01, num_expl_steps=2000,
                            update_every_steps=2, stddev_schedule="linear(1.0,0.1,500000)", stddev_clip=0.3,
                            use_tb=True)


def drqv2_batches(replay, pool: int = 4) -> Iterator[tuple[np.ndarray, ...]]:
    """What the official replay iterator yields (uint8 frames, float32 the rest), drawn from ours."""
    drawn = []
    for _ in range(pool):
        b = replay.sample(256)
        drawn.append(tuple(t.cpu().numpy() for t in (b.obs, b.action, b.reward, b.discount, b.next_obs)))
    i = 0
    while True:
        yield drawn[i % pool]
        i += 1


class DrQv2Official:
    """``DrQV2Agent.update`` (``drqv2_agent``), fed batches drawn once from the replay it is handed."""

    def __init__(self, path: str) -> None:
        self.agent, self.batches = drqv2_agent(path), None

    def update(self, replay: Any, step: int) -> dict:
        if self.batches is None:
            self.batches = drqv2_batches(replay)
        return self.agent.update(self.batches, step)


class _NoLogger:
    def store(self, **kw: Any) -> None:
        pass


class REDQOfficial:
    """``REDQSACAgent`` as experiments/train_redq_sac.py builds it (hidden 256x256, batch 256,
    N, M, G as given, policy_update_delay 20), its replay filled with random transitions;
    ``update`` runs one ``train`` call: G critic updates and one policy update."""

    def __init__(self, path: str, obs_dim: int, action_dim: int, num_q: int = 10, num_min: int = 2,
                 utd: int = 20, fill: int = 10_000) -> None:
        redq_sac = _import_from(path, "redq.algos.redq_sac")
        self.agent = redq_sac.REDQSACAgent("Hopper-v4", obs_dim, action_dim, 1.0, "cpu", start_steps=0,
                                           delay_update_steps=0, utd_ratio=utd, num_Q=num_q, num_min=num_min,
                                           replay_size=fill, target_entropy="auto")
        rng = np.random.default_rng(0)
        for _ in range(fill):
            self.agent.store_data(rng.normal(size=obs_dim), rng.uniform(-1, 1, action_dim), rng.normal(),
                                  rng.normal(size=obs_dim), False)
        self.logger = _NoLogger()

    def update(self, sampler: Any, agent_steps: int) -> dict:
        self.agent.train(self.logger)
        return {}
