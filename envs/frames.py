"""An RGB frame of one of our envs, for a video of the agent (``--video``, ``replicate replay``).

Pixel envs (DMC from pixels, pixel_reach) have rendered the frame already: it is the newest one of
the observation's stack, taken as it is. State envs are rendered here, at :data:`STATE_SIZE`, from
the physics the env steps (DMC state tasks through ``mujoco.Renderer`` on the suite's physics,
gymnasium MuJoCo tasks on ``model``/``data``, gymnasium's classic control through its own
``rgb_array`` drawing). Rendering reads the simulation state and never steps it or draws from a
random stream, so an evaluation recorded returns what it returns unrecorded
(tests/harness/test_video.py holds eval.csv equal with and without ``--video``).
"""

from __future__ import annotations

import os

import numpy as np

STATE_SIZE = 256
"""Side in pixels of a state task's rendered frame (Hopper: about 75 bytes a frame in the MP4)."""


def pixel_frame(obs) -> np.ndarray | None:
    """The newest RGB frame of a stacked uint8 observation (channels first), HxWx3; None if ``obs``
    is not one."""
    if isinstance(obs, np.ndarray) and obs.dtype == np.uint8 and obs.ndim == 3 and obs.shape[0] % 3 == 0:
        return np.ascontiguousarray(obs[-3:].transpose(1, 2, 0))
    return None


class Framer:
    """Frames of one env for the length of a recording; ``close`` releases its renderer."""

    def __init__(self, env, size: int = STATE_SIZE) -> None:
        self.env, self.size = env, size
        self._renderer = None
        self._render = None

    def frame(self, obs) -> np.ndarray | None:
        """HxWx3 uint8 of the env's current state (None where this env cannot be drawn)."""
        f = pixel_frame(obs)
        if f is not None:
            return f
        if self._render is None:
            self._render = self._pick()
        return self._render()

    def _pick(self):
        from envs.dmc import DMCEnv

        if isinstance(self.env, DMCEnv):
            physics = self.env._env.physics
            return lambda: self._mujoco(physics.model.ptr, physics.data.ptr, self.env._camera)
        inner = getattr(self.env, "unwrapped", self.env)
        if hasattr(inner, "model") and hasattr(inner, "data") and type(inner.model).__module__.startswith("mujoco"):
            camera = 0 if inner.model.ncam else -1  # the model's first camera (Hopper's tracks it), else the free one
            return lambda: self._mujoco(inner.model, inner.data, camera)
        if hasattr(inner, "render") and "rgb_array" in getattr(inner, "metadata", {}).get("render_modes", []):
            for key, value in (("PYGAME_HIDE_SUPPORT_PROMPT", "1"), ("SDL_AUDIODRIVER", "dummy")):
                os.environ.setdefault(key, value)  # no banner on stdout, no audio device looked for
            inner.render_mode = "rgb_array"  # classic control draws its state; nothing is stepped
            return lambda: np.ascontiguousarray(inner.render())
        return lambda: None

    def _mujoco(self, model, data, camera) -> np.ndarray:
        import mujoco

        r = self._renderer
        if r is None:
            # the offscreen buffer exactly the frame while the context is made (the models' 640x480
            # is cleared whole every frame); a visual option only, put back at once
            g = model.vis.global_
            old = (int(g.offwidth), int(g.offheight))
            g.offwidth = g.offheight = self.size
            try:
                r = self._renderer = mujoco.Renderer(model, self.size, self.size)
            finally:
                g.offwidth, g.offheight = old
        r.update_scene(data, camera=camera)
        # no shadow or reflection pass: on software GL Hopper at 256 px takes about 200 ms a frame
        # with them (the 4096^2 shadow map), 26 ms without them and with the 256 px buffer (this
        # project's 2-core machine under load; a GPU's EGL is far faster)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            r.scene.flags[flag] = 0
        return r.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def frames_per_second(env) -> float:
    """Real time: one frame per agent step of the env's control timestep times its action repeat
    (30 where the env names no timestep)."""
    from envs.dmc import DMCEnv

    dt = None
    if isinstance(env, DMCEnv):
        dt = float(env._env.control_timestep()) * env.action_repeat
    else:
        dt = getattr(getattr(env, "unwrapped", env), "dt", None)
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        return 30.0
    return float(min(120.0, max(1.0, 1.0 / dt))) if dt > 0 else 30.0
