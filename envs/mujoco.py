"""Gymnasium MuJoCo tasks for REDQ, DroQ and the regularization study, plus two cheap CI tasks.

Every env returned by :func:`make_mujoco` takes actions in [-1, 1]^A (rescaled linearly to the
task's bounds, which it exposes as ``action_bounds`` for critics that see actions in the task's
units), returns float32 observations, keeps ``terminated`` (a failure state: no bootstrap) apart
from ``truncated`` (the 1000-step time limit: bootstrap), has ``action_repeat = 1`` and seeds
itself on its first reset. ``gymnasium.utils.env_checker.check_env`` passes on each
(``tests/envs/test_mujoco.py``).

MBPO's truncated observations (``AntTruncatedObs-v2``, ``HumanoidTruncatedObs-v2``) are registered
by DroQ's fork of the REDQ code (TakuyaHiraoka/Dropout-Q-Functions-for-Doubly-Efficient-
Reinforcement-Learning ``customenvs/``, imported by ``OriginalREDQCodebase/main.py``), not by the
REDQ repository, whose ``train_redq_sac.py`` runs plain ``gym.make(env)``. They keep ``qpos[2:]``
and ``qvel`` only: Ant 13 + 14 = 27 dims (contact forces ``cfrc_ext`` dropped), Humanoid 22 + 23
= 45 dims (``cinert``, ``cvel``, ``qfrc_actuator`` and ``cfrc_ext`` dropped). Gymnasium v5 builds
the same vector from the same MuJoCo fields, in the same order, with its observation switches
``include_cfrc_ext_in_observation=False`` (Ant) and
``include_{cinert,cvel,qfrc_actuator,cfrc_ext}_in_observation=False`` (Humanoid); no wrapper is
needed. ``tests/envs/test_mujoco.py`` checks the content against ``data.qpos[2:]``, ``data.qvel``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

SUBSTITUTION = (
    "MuJoCo tasks are gymnasium v5 (mujoco>=3 bindings) in place of the papers' gym v2 under "
    "mujoco-py 2.0: same models and reward terms, but v5 fixes bugs (e.g. Ant and Humanoid "
    "contact forces, all zero under mujoco-py 2.0, so v2's contact costs were 0; v5 charges "
    "them), so returns are comparable in scale, not identical."
)


@dataclass(frozen=True)
class Task:
    """One registered task: the gymnasium id, its keyword arguments and tags."""

    gym_id: str
    kwargs: dict = field(default_factory=dict)
    tags: tuple[str, ...] = ()


TASKS: dict[str, Task] = {
    "Hopper-v5": Task("Hopper-v5", tags=("mujoco", "redq")),
    "Walker2d-v5": Task("Walker2d-v5", tags=("mujoco", "redq")),
    "Ant-v5": Task("Ant-v5", {"include_cfrc_ext_in_observation": False}, ("mujoco", "redq", "truncated_obs")),
    "Humanoid-v5": Task(
        "Humanoid-v5",
        {
            "include_cinert_in_observation": False,
            "include_cvel_in_observation": False,
            "include_qfrc_actuator_in_observation": False,
            "include_cfrc_ext_in_observation": False,
        },
        ("mujoco", "redq", "truncated_obs"),
    ),
    "Pendulum-v1": Task("Pendulum-v1", tags=("ci",)),
    "InvertedPendulum-v5": Task("InvertedPendulum-v5", tags=("mujoco", "ci")),
}
"""Task name -> recipe. Ant and Humanoid carry MBPO's truncated observations (27 and 45 dims)."""

class MujocoAdapter(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """[-1, 1] actions, float32 observations, seeding on the first reset, ``action_repeat``.
    ``action_bounds`` is the wrapped task's (low, high), float64."""

    action_repeat = 1

    def __init__(self, env: gym.Env, seed: int) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, seed=seed)
        gym.Wrapper.__init__(self, env)
        self._seed: int | None = seed
        inner = env.action_space
        self._low = inner.low.astype(np.float64)
        self._high = inner.high.astype(np.float64)
        self.action_bounds = (self._low.copy(), self._high.copy())
        self.action_space = gym.spaces.Box(-1.0, 1.0, inner.shape, np.float32)
        obs = env.observation_space
        self.observation_space = gym.spaces.Box(
            obs.low.astype(np.float32), obs.high.astype(np.float32), obs.shape, np.float32
        )
        self.action_space.seed(seed)
        self.observation_space.seed(seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._seed is not None:
            seed = self._seed
        self._seed = None
        obs, info = self.env.reset(seed=seed, options=options)
        return obs.astype(np.float32), info

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        scaled = self._low + 0.5 * (a + 1.0) * (self._high - self._low)
        obs, reward, terminated, truncated, info = self.env.step(scaled.astype(self.env.action_space.dtype))
        return obs.astype(np.float32), float(reward), bool(terminated), bool(truncated), info


def make_mujoco(task: str, seed: int, full_observation: bool = False, **kwargs) -> MujocoAdapter:
    """The named task (see :data:`TASKS`), seeded with ``seed``; ``kwargs`` go to ``gym.make``.

    ``full_observation=True`` gives Ant/Humanoid their untruncated v5 observation (105 and 348
    dims), as the regularization study ran plain ``Ant-v2``/``Humanoid-v2``.
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    spec = TASKS[task]
    options = dict(spec.kwargs)
    if full_observation:
        options = {k: v for k, v in options.items() if not k.startswith("include_")}
    options.update(kwargs)
    return MujocoAdapter(gym.make(spec.gym_id, **options), seed)
