"""Ray casting on hand-made grids, the reward's fixed points, the env's timing and the checker."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envs.lidar.drives import Drive, SceneConfig, generate_drive
from envs.lidar.env import LidarEnv
from envs.lidar.geometry import TOY, CutoutTracer, bresenham_paths, cast, cutout_index
from envs.lidar.metrics import roc_curve, roc_summary, weighted_logistic_reward


def test_bresenham_is_round_half_down():
    axes, length = bresenham_paths(np.array([0, 0, 0]), np.array([[4, 2, 0]]))
    assert length.tolist() == [4]
    assert axes[0][0].tolist() == [0, 1, 2, 3, 4]
    assert axes[1][0].tolist() == [0, 0, 1, 1, 2]
    axes, _ = bresenham_paths(np.array([5, 5, 5]), np.array([[1, 3, 5]]))
    assert axes[0][0].tolist() == [5, 4, 3, 2, 1] and axes[1][0].tolist() == [5, 5, 4, 4, 3]


def test_ray_stops_at_wall():
    grid = np.zeros((20, 5, 5), dtype=bool)
    grid[10] = True
    res = cast(grid, np.array([2, 2, 2]), np.array([[17, 2, 2], [17, 4, 3]]))
    assert res.hit.all()
    assert res.stop_voxel[0].tolist() == [10, 2, 2] and res.stop[0] == 8
    assert res.stop_voxel[1][0] == 10


def test_empty_map_reaches_end_and_end_is_never_tested():
    grid = np.zeros((20, 5, 5), dtype=bool)
    res = cast(grid, np.array([2, 2, 2]), np.array([[17, 2, 2]]))
    assert not res.hit[0] and res.stop[0] == 15 and res.stop_voxel[0].tolist() == [17, 2, 2]
    grid[17, 2, 2] = True  # only the end voxel is occupied: voxel_map never checks it
    assert not cast(grid, np.array([2, 2, 2]), np.array([[17, 2, 2]])).hit[0]


def test_ray_leaving_the_grid_passes_as_unknown():
    grid = np.zeros((20, 5, 5), dtype=bool)
    res = cast(grid, np.array([2, 2, 2]), np.array([[2, 2, 30]]))
    assert not res.hit[0] and res.stop[0] == 28
    assert res.inside[0, :3].all() and not res.inside[0, 3:].any()


def test_reward_fixed_points():
    rng = np.random.default_rng(0)
    gt = rng.choice([-1, 0, 1], size=(80, 80, 8), p=[0.4, 0.5, 0.1]).astype(np.int8)
    assert weighted_logistic_reward(np.zeros(gt.shape), gt) == pytest.approx(-np.log(2), abs=1e-12)
    rewards = [weighted_logistic_reward(s * gt, gt) for s in (1.0, 5.0, 20.0, 1e4)]
    assert all(a < b for a, b in zip(rewards, rewards[1:])) and rewards[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.isfinite(weighted_logistic_reward(-1e4 * gt, gt))  # stable form: no overflow


def _wall_drive() -> tuple[Drive, LidarEnv]:
    """A free corridor with a wall 12 voxels ahead; a 3x3 ray grid so the centre ray is straight."""
    gt = -np.ones((60, 30, 12), dtype=np.int8)
    gt[32] = 1
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, :3, 3] = np.array([20.25, 15.25, 6.25]) * 0.8  # cutout and world grids align
    spec = dataclasses.replace(TOY, density=(3, 3), max_rays=1, cutout=(40, 20, 8))
    drive = Drive(gt=gt, origin=np.zeros(3, dtype=np.int64), voxel_size=0.8, poses=poses)
    return drive, LidarEnv([drive], spec=spec)


def test_env_measures_free_line_and_hit():
    _, env = _wall_drive()
    obs, info = env.reset(seed=0)
    rays = np.zeros((3, 3), dtype=bool)
    rays[1, 1] = True
    obs, _, _, _, _ = env.step({"map": np.zeros(env.lidar.cutout, np.float32), "rays": rays})
    s = env.lidar.sensor_voxel
    line = obs[s[0]: s[0] + 13, s[1], s[2]]
    assert (line[:12] == -1).all() and line[12] == 1  # wall at world x=32 = sensor x+12
    assert (obs != 0).sum() == 13


def test_env_scores_the_previous_pose_and_terminates():
    drive = generate_drive(3, SceneConfig(n_frames=12, scan_every=4))
    env = LidarEnv([drive])
    obs, info = env.reset(seed=1)
    prev_gt, n, done = info["gt"], 0, False
    while not done:
        rays = env.action_space["rays"].sample()
        obs, r, done, trunc, info = env.step({"map": 1e4 * prev_gt.astype(np.float32), "rays": rays})
        assert r == pytest.approx(0.0, abs=1e-9) and not trunc
        prev_gt, n = info["gt"], n + 1
    assert n == drive.n_frames - 1


def test_env_checker_passes():
    drive = generate_drive(4, SceneConfig(n_frames=8, scan_every=4))
    check_env(LidarEnv([drive]), skip_render_check=True)


def test_range_option_and_tracer_footprints():
    drive = generate_drive(5, SceneConfig(n_frames=4, scan_every=4))
    assert LidarEnv([drive], range_m=42.0).lidar.range_voxels == pytest.approx(52.5)
    fp, ok = CutoutTracer(TOY)(np.full(TOY.cutout, -1.0, np.float32), None)
    assert fp.shape[0] == 1200 and ok.any(axis=1).all()
    flat, inside = cutout_index(TOY, drive.poses[0], drive.origin, drive.gt.shape)
    assert flat.shape == (80 * 80 * 8,) and inside.mean() > 0.5


def test_roc():
    rng = np.random.default_rng(0)
    gt = rng.choice([-1, 1], 2000)
    perfect = roc_summary(*roc_curve(gt * 5.0, gt > 0, gt)[:2])
    chance = roc_summary(*roc_curve(rng.standard_normal(2000), gt > 0, gt)[:2])
    assert perfect["auc"] > 0.99 and perfect["tpr_at_fpr_0.01"] > 0.99
    assert abs(chance["auc"] - 0.5) < 0.06


def test_rerun_sink_writes_a_recording(tmp_path):
    from envs.lidar.viz import log_step, recording

    drive = generate_drive(6, SceneConfig(n_frames=4, scan_every=4))
    env = LidarEnv([drive])
    obs, info = env.reset(seed=0)
    rec = recording(str(tmp_path / "lidar.rrd"))
    for step in range(1, 3):
        rays = env.action_space["rays"].sample()
        obs, _, _, _, info = env.step({"map": np.zeros(TOY.cutout, np.float32), "rays": rays})
        log_step(rec, step, TOY, info["gt"], obs, 3.0 * info["gt"], rays)
    rec.flush()
    del rec
    assert (tmp_path / "lidar.rrd").stat().st_size > 1000
