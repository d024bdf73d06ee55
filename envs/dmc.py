"""DeepMind Control Suite from pixels (or states) with the gymnasium API.

Pixels follow DrQ-v2's ``dmc.py``: action repeat with summed rewards, a stack of the last k
RGB frames on the channel axis (the reset frame repeated to fill it), uint8, camera 0 (2 for
quadruped). DMC episodes end on a time limit, so they come back as ``truncated`` and targets
bootstrap through them; ``terminated`` is only set if a task's discount drops to 0.

Rendering uses ``mujoco.Renderer`` directly on the suite's physics. On software GL the shadow
map dominates the cost (about 100 ms a frame at the models' default 4096^2 here, 10 ms at
1024^2, with a mean absolute pixel difference below 0.05 of 255 at 84x84), so the shadow map
size is an explicit option that protocols set and manifests record.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from envs.gl import select_backend
from envs import ranged

# Tasks whose names differ from `domain_task` in the suite (DrQ-v2's naming).
_ALIASES = {"cup_catch": ("ball_in_cup", "catch"), "ball_in_cup_catch": ("ball_in_cup", "catch")}
# Manipulation tasks (dm_control.manipulation), as DrQ-v2's dmc.py loads them: the `_vision`
# variant, whose `front_close` camera observation is the frame (84x84, rendered by the env).
MANIPULATION = {"reach_duplo": "reach_duplo_vision"}

SUITE_EPISODE_STEPS = 1000
"""Control steps per episode of every control-suite task in DrQ-v2's list (time limit over the
control timestep, ``Environment._step_limit``)."""
EPISODE_STEPS = {"reach_duplo": 250}
"""Where an episode is not :data:`SUITE_EPISODE_STEPS` control steps: the manipulation tasks'
10 s time limit at a 0.04 s control timestep (``tests/envs/test_dmc.py`` reads both off the
loaded envs)."""


ACTION_DIMS = {"acrobot": 1, "ball_in_cup": 2, "cartpole": 1, "cheetah": 6, "finger": 2, "hopper": 4,
               "humanoid": 21, "pendulum": 1, "quadruped": 12, "reacher": 2, "walker": 6, "reach_duplo": 9}
"""Action size by suite domain (and manipulation task), for plans made without loading an env;
``tests/envs/test_dmc.py`` reads each off the loaded env of every protocol task."""


def action_dim(task: str) -> int:
    """``task``'s action size without loading it (a one-line error for a domain not listed)."""
    domain = task if task in MANIPULATION else split_task(task)[0]
    if domain not in ACTION_DIMS:
        raise ValueError(f"no action size known for {task!r}: add its domain to envs.dmc.ACTION_DIMS")
    return ACTION_DIMS[domain]


def episode_agent_steps(task: str, action_repeat: int) -> int:
    """Agent steps per episode of ``task`` at ``action_repeat`` (reach_duplo at 2: 125)."""
    return -(-EPISODE_STEPS.get(task, SUITE_EPISODE_STEPS) // action_repeat)


@dataclass(frozen=True)
class DMCConfig:
    task: str
    """DrQ-v2's task name, e.g. ``cartpole_swingup``, ``cup_catch``, ``humanoid_run``."""
    action_repeat: int = ranged(2, 1, 1000)
    """Physics control steps per agent step, the action held throughout (frames = agent steps x this)."""
    frame_stack: int = ranged(3, 1, 64)
    """Consecutive frames stacked into one observation (channels = 3 x this)."""
    image_size: int = ranged(84, 1, 2048)
    """Side of the square observation in pixels."""
    render_size: int | None = ranged(None, 1, 2048)
    """Rendered size before any crop (RAD renders 100 and crops 84); None means image_size."""
    camera: int | None = ranged(None, -1, 64)
    """None picks DrQ-v2's choice: 2 for quadruped, else 0."""
    pixels: bool = True
    """Observations are rendered frames; False: the task's state vector."""
    shadow_size: int | None = ranged(None, 1, 16384)
    """Shadow map size in pixels; None keeps the model's (4096 in the suite)."""
    shadows: bool = True
    """False skips the shadow pass (a ci-tier speed setting: on software GL a 48x48 frame takes
    about 8 ms without it against 25 ms with a 1024^2 map; ``replicate bench ci-levers``)."""


def split_task(task: str) -> tuple[str, str]:
    if task in _ALIASES:
        return _ALIASES[task]
    domain, _, name = task.partition("_")
    if not name:
        raise ValueError(f"task {task!r} is not DOMAIN_TASK")
    return domain, name


def known_tasks() -> list[str]:
    from dm_control import suite

    return sorted(f"{d}_{t}" for d, t in suite.ALL_TASKS)


class DMCEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, cfg: DMCConfig, seed: int) -> None:
        select_backend()
        import mujoco
        from dm_control import suite

        self.cfg = cfg
        self.action_repeat = cfg.action_repeat
        self._manip = cfg.task in MANIPULATION
        if self._manip:
            from dm_control import manipulation

            if cfg.pixels and (cfg.render_size or cfg.image_size) != 84:
                raise ValueError(f"{cfg.task} renders its own 84x84 camera; image_size must be 84")
            self._env = manipulation.load(MANIPULATION[cfg.task], seed=int(seed))
            domain = "manipulation"
        else:
            domain, name = split_task(cfg.task)
            if (domain, name) not in suite.ALL_TASKS:
                raise ValueError(f"unknown DMC task {cfg.task!r}")
            self._env = suite.load(domain, name, task_kwargs={"random": int(seed)})
        spec = self._env.action_spec()
        self._low, self._high = spec.minimum.astype(np.float64), spec.maximum.astype(np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, spec.shape, np.float32)
        self._camera = cfg.camera if cfg.camera is not None else (2 if domain == "quadruped" else 0)
        self._renderer = None
        if cfg.pixels and self._manip:
            self.frame_shape = (3, 84, 84)
            self.observation_space = gym.spaces.Box(0, 255, (3 * cfg.frame_stack, 84, 84), np.uint8)
            self._frames = []
        elif cfg.pixels:
            size = cfg.render_size or cfg.image_size
            model = self._env.physics.model.ptr
            if cfg.shadow_size is not None:
                model.vis.quality.shadowsize = int(cfg.shadow_size)
            # The offscreen buffer exactly the frame: the models' 640x480 default is cleared and
            # multisample-resolved whole on every frame, which on software GL costs more than the
            # 84x84 scene. Frames are bit-identical either way (tests/envs/test_dmc.py).
            model.vis.global_.offwidth = model.vis.global_.offheight = size
            self._renderer = mujoco.Renderer(model, size, size)
            self._shadow_flag = mujoco.mjtRndFlag.mjRND_SHADOW
            self.frame_shape = (3, size, size)
            shape = (3 * cfg.frame_stack, size, size)
            self.observation_space = gym.spaces.Box(0, 255, shape, np.uint8)
            self._frames: list[np.ndarray] = []
        else:
            dim = sum(int(np.prod(v.shape)) for v in self._env.observation_spec().values())
            self.frame_shape = (dim,)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)

    def _render(self, time_step=None) -> np.ndarray:
        if self._manip:
            return np.ascontiguousarray(time_step.observation["front_close"][0].transpose(2, 0, 1))
        r = self._renderer
        r.update_scene(self._env.physics.data.ptr, camera=self._camera)
        if not self.cfg.shadows:
            r.scene.flags[self._shadow_flag] = 0  # update_scene restores the model's flags
        return np.ascontiguousarray(r.render().transpose(2, 0, 1))

    def _observe(self, time_step, reset: bool) -> np.ndarray:
        if not self.cfg.pixels:
            return np.concatenate([np.asarray(v, np.float32).ravel()
                                   for v in time_step.observation.values()])
        frame = self._render(time_step)
        if reset:
            self._frames = [frame] * self.cfg.frame_stack
        else:
            self._frames = self._frames[1:] + [frame]
        return np.concatenate(self._frames, axis=0)

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)  # seeds gymnasium's np_random (unused here), as the API requires
        if seed is not None:
            if self._manip:
                self._env._random_state = np.random.RandomState(int(seed))
            else:
                self._env.task._random = np.random.RandomState(int(seed))
        ts = self._env.reset()
        return self._observe(ts, reset=True), {}

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        a = self._low + (a + 1.0) * 0.5 * (self._high - self._low)
        reward, terminated, truncated = 0.0, False, False
        for _ in range(self.action_repeat):
            ts = self._env.step(a)
            reward += ts.reward or 0.0
            if ts.last():
                terminated = ts.discount == 0.0
                truncated = not terminated
                break
        return self._observe(ts, reset=False), reward, terminated, truncated, {}

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
