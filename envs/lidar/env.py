"""LidarEnv: lidar-gym's Train environment (docs/references/lidar.md#measurement and #step-reward)
with the gymnasium 1.x API.

At step k the rays of the action are fired from pose k, the action's map is scored against the GT
cutout at pose k-1 (the pose of the last observation), and the observation is the accumulated
sparse cutout at pose k. The map action is therefore the reconstruction of the previous
observation, and the rays are planned for the next pose.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from envs.lidar.drives import Drive
from envs.lidar.geometry import (
    SPECS,
    LidarSpec,
    cast,
    cutout_index,
    ray_directions,
    ray_ends,
    sensor_world_voxel,
)
from envs.lidar.metrics import roc_curve, weighted_logistic_reward

OBS_LIMIT = 100.0


class RaySpace(gym.spaces.MultiBinary):
    """MultiBinary (W, H) whose samples fire at most K rays, as lidar-gym's LidarMultiBinary:
    K uniform cells drawn with replacement (duplicates fire fewer rays)."""

    def __init__(self, shape: tuple[int, int], max_rays: int, seed: int | None = None):
        super().__init__(shape, seed=seed)
        self.max_rays = max_rays

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        out = np.zeros(self.shape, dtype=np.int8)
        c = self.np_random.integers(0, self.shape[0], self.max_rays)
        r = self.np_random.integers(0, self.shape[1], self.max_rays)
        out[c, r] = 1
        return out


class LidarEnv(gym.Env):
    """One episode = one drive; ``info["gt"]`` is the GT cutout at the observation's pose."""

    metadata = {"render_modes": []}
    action_repeat = 1

    def __init__(
        self,
        drives: Sequence[Drive],
        spec: LidarSpec | str = "toy",
        range_m: float | None = None,
        max_range_hit_quirk: bool = True,
        reward_shift: float = 0.0,
        roc: bool = False,
    ):
        """``max_range_hit_quirk``: lidar-gym records a ray that ends in known-free GT at maximum
        range as a hit; ``reward_shift``: lidar-gym's Train env adds +1 since commit bbb99bd (we
        default to 0 so rewards read as -loss, the thesis' numbers); ``roc``: also keep the
        Fig.-13 bookkeeping (summed reconstruction and an all-rays helper map)."""
        spec = SPECS[spec] if isinstance(spec, str) else spec
        if range_m is not None:
            spec = dataclasses.replace(spec, range_m=float(range_m))
        if not drives:
            raise ValueError("LidarEnv needs at least one drive")
        self.lidar, self.drives = spec, list(drives)
        self.quirk, self.reward_shift, self.roc = max_range_hit_quirk, float(reward_shift), roc
        self.dirs = ray_directions(spec)
        self.observation_space = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, spec.cutout, np.float32)
        self.action_space = gym.spaces.Dict(
            {
                "map": gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, spec.cutout, np.float32),
                "rays": RaySpace(spec.density, spec.max_rays),
            }
        )
        self.drive: Drive | None = None
        self.frame = 0

    # --- gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        idx = (options or {}).get("drive")
        idx = int(self.np_random.integers(len(self.drives))) if idx is None else int(idx)
        self.drive = d = self.drives[idx]
        self.drive_index = idx
        self.shape = d.gt.shape
        self.gt_flat = d.gt.reshape(-1)
        self.occ = d.gt > 0
        self.sparse = np.zeros(d.gt.size, dtype=np.float32)
        if self.roc:
            self.all_rays = np.zeros(d.gt.size, dtype=np.float32)
            self.recon_sum = np.zeros(d.gt.size, dtype=np.float64)
            self.touched = np.zeros(d.gt.size, dtype=bool)
        self.frame = 0
        self._cut = cutout_index(self.lidar, d.poses[0], d.origin, self.shape)
        if self.roc:
            self._fire(np.ones(self.lidar.density, dtype=bool), self.all_rays, limit=False)
        obs = np.zeros(self.lidar.cutout, dtype=np.float32)
        return obs, self._info()

    def step(self, action: dict):
        if self.drive is None:
            raise RuntimeError("call reset() first")
        if self.frame >= self.drive.n_frames - 1:
            raise RuntimeError("episode is over; call reset()")
        recon = np.asarray(action["map"], dtype=np.float32).reshape(self.lidar.cutout)
        gt_prev = self._gather(self.gt_flat, self._cut)
        reward = weighted_logistic_reward(recon, gt_prev) + self.reward_shift
        if self.roc:
            flat, inside = self._cut
            vals = recon.reshape(-1)[inside]
            self.recon_sum += np.bincount(flat[inside], vals, minlength=self.recon_sum.size)
            self.touched[flat[inside]] = True
        self.frame += 1
        d = self.drive
        self._fire(np.asarray(action["rays"]).astype(bool), self.sparse, limit=True)
        if self.roc:
            self._fire(np.ones(self.lidar.density, dtype=bool), self.all_rays, limit=False)
        self._cut = cutout_index(self.lidar, d.poses[self.frame], d.origin, self.shape)
        obs = self.observation()
        terminated = self.frame == d.n_frames - 1
        return obs, float(reward), terminated, False, self._info()

    # --- pieces the trainer, planners and tests use ---------------------------------------------
    def observation(self) -> np.ndarray:
        """The accumulated sparse cutout at the current pose (raw counts, clipped to the space)."""
        obs = self._gather(self.sparse, self._cut).astype(np.float32)
        return np.clip(obs, -OBS_LIMIT, OBS_LIMIT, out=obs)

    def gt_cutout(self) -> np.ndarray:
        """GT labels of the cutout at the current pose."""
        return self._gather(self.gt_flat, self._cut)

    def relative_pose(self, frm: int, to: int) -> np.ndarray:
        poses = self.drive.poses
        to = min(to, len(poses) - 1)
        return np.linalg.inv(poses[frm]) @ poses[to]

    def roc_curve(self, n_thresholds: int = 1000):
        """Fig. 13 over the voxels the summed reconstruction touched."""
        t = self.touched
        return roc_curve(self.recon_sum[t], self.all_rays[t] > 0, self.gt_flat[t], n_thresholds)

    def fire_world(self, rays: np.ndarray, frame: int, limit: bool = True):
        """Cast ``rays`` from pose ``frame`` through the GT world; returns the cast and its voxels."""
        d = self.drive
        sel = np.argwhere(rays)
        if limit:
            sel = sel[: self.lidar.max_rays]
        pose = d.poses[frame]
        origin = sensor_world_voxel(pose, d.voxel_size, d.origin)
        dirs = self.dirs[sel[:, 0], sel[:, 1]] @ pose[:3, :3].T
        ends = ray_ends(origin, dirs, self.lidar.range_voxels)
        return cast(self.occ, origin, ends), sel

    def _fire(self, rays: np.ndarray, target: np.ndarray, limit: bool) -> None:
        """Add one step's measurement (free -1 before the returned voxel, +1 at a return) to
        ``target``; each voxel counted once per step and hit voxels not freed."""
        res, sel = self.fire_world(rays, self.frame, limit)
        if len(sel) == 0:
            return
        rows = np.arange(len(sel))
        stop_flat = res.flat[rows, res.stop]
        stop_in = res.inside[rows, res.stop]
        stop_val = np.where(stop_in, self.gt_flat[stop_flat], 0)
        # A return: an occupied voxel, or (quirk) maximum range inside known-free GT.
        returned = stop_in & (res.hit | ((stop_val < 0) if self.quirk else False))
        hits = np.unique(stop_flat[returned])
        freed = res.flat[res.before_stop()]
        no_return_end = stop_flat[stop_in & ~returned]
        freed = np.setdiff1d(np.unique(np.concatenate([freed, no_return_end])), hits, assume_unique=True)
        target[freed] -= 1.0
        target[hits] += 1.0

    def get_state(self) -> dict:
        """The episode in progress, for exact resume (the ROC bookkeeping is evaluation-only)."""
        return {"np_random": self.np_random.bit_generator.state, "drive": getattr(self, "drive_index", None),
                "frame": self.frame, "sparse": None if self.drive is None else self.sparse.copy()}

    def set_state(self, state: dict) -> None:
        self.np_random.bit_generator.state = state["np_random"]
        if state["drive"] is None:
            self.drive = None
            return
        self.reset(options={"drive": state["drive"]})
        self.np_random.bit_generator.state = state["np_random"]
        self.frame, self.sparse = int(state["frame"]), state["sparse"].copy()
        d = self.drive
        self._cut = cutout_index(self.lidar, d.poses[self.frame], d.origin, self.shape)

    def _gather(self, world: np.ndarray, cut: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        flat, inside = cut
        return np.where(inside, world[flat], 0).reshape(self.lidar.cutout)

    def _info(self) -> dict:
        return {
            "gt": self.gt_cutout(),
            "frame": self.frame,
            "next_pose_rel": self.relative_pose(self.frame, self.frame + 1),
        }
