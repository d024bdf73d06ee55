"""Synthetic drives are seeded and cached; the KITTI loader round-trips a tiny drive it writes."""

from __future__ import annotations

import numpy as np
import pytest

from envs.lidar.drives import SceneConfig, cached_drive, drive_stats, generate_drive
from envs.lidar.kitti import EARTH_RADIUS, load_kitti_drive, read_velodyne_bin

CFG = SceneConfig(n_frames=10, scan_every=3)


def test_generator_is_seeded_and_cached(tmp_path):
    a = cached_drive(11, CFG, cache_dir=tmp_path)
    b = cached_drive(11, CFG, cache_dir=tmp_path)  # from the cache file
    c = generate_drive(11, CFG)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    for d in (b, c):
        assert np.array_equal(a.gt, d.gt) and np.array_equal(a.poses, d.poses)
    assert not np.array_equal(generate_drive(12, CFG).poses, a.poses)


def test_synthetic_gt_looks_like_a_scanned_street():
    d = generate_drive(13, SceneConfig(n_frames=30, scan_every=3))
    from envs.lidar.env import LidarEnv

    env = LidarEnv([d])
    _, info = env.reset(seed=0)
    s = drive_stats(d, info["gt"])
    assert 0.01 < s["occupied"] < 0.2 and 0.05 < s["free"] < 0.6 and s["unknown"] > 0.3
    by_layer = (info["gt"] > 0).mean(axis=(0, 1))
    assert by_layer.argmax() == 1  # the road lies in layer k = 1 of the Toy cutout
    assert np.abs(d.poses[:, 2, 3] - d.poses[0, 2, 3]).max() < 2.0


def _write_tiny_drive(root, n=3):
    """Three frames driving +x at 1 m/frame towards a wall of points 10 m ahead."""
    drive = root / "2011_09_26" / "2011_09_26_drive_0001_sync"
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    (drive / "oxts" / "data").mkdir(parents=True)
    (root / "2011_09_26" / "calib_imu_to_velo.txt").write_text(
        "calib_time: 25-May-2012 16:47:16\nR: 1 0 0 0 1 0 0 0 1\nT: -0.8 0.3 -0.9\n")
    lat, lon0 = 49.0, 8.4
    scale = np.cos(np.deg2rad(lat))
    ys, zs = np.meshgrid(np.arange(-3, 3, 0.2), np.arange(-1.5, 1.5, 0.2))
    clouds = []
    for i in range(n):
        pts = np.stack([np.full(ys.size, 10.0 - i), ys.ravel(), zs.ravel(), np.full(ys.size, 0.5)], -1)
        clouds.append(pts.astype(np.float32))
        pts.astype(np.float32).tofile(drive / "velodyne_points" / "data" / f"{i:010d}.bin")
        lon = lon0 + np.rad2deg(i / (scale * EARTH_RADIUS))
        row = [lat, lon, 110.0, 0.0, 0.0, 0.0] + [0.0] * 24
        (drive / "oxts" / "data" / f"{i:010d}.txt").write_text(" ".join(f"{v:.12f}" for v in row) + "\n")
    return drive, clouds


def test_kitti_loader_round_trips(tmp_path):
    drive_dir, clouds = _write_tiny_drive(tmp_path)
    assert np.array_equal(read_velodyne_bin(drive_dir / "velodyne_points" / "data" / "0000000001.bin"), clouds[1])
    d = load_kitti_drive(drive_dir, voxel_size=0.8)
    assert d.n_frames == 3
    steps = np.diff(d.poses[:, :3, 3], axis=0)
    assert np.allclose(steps, [[1.0, 0.0, 0.0]] * 2, atol=1e-3)
    assert np.allclose(d.poses[0, :3, 3], [0.8, -0.3, 0.9])  # T_w_imu . inv(T_velo_imu)
    wall = np.floor((d.poses[0, 0, 3] + 10.0) / 0.8).astype(int) - d.origin[0]
    sensor = np.floor(d.poses[0, :3, 3] / 0.8).astype(int) - d.origin
    assert d.gt[wall, sensor[1], sensor[2]] == 1
    assert (d.gt[sensor[0] + 3: wall - 1, sensor[1], sensor[2]] == -1).all()


def test_kitti_loader_skips_frames_without_oxts(tmp_path):
    drive_dir, _ = _write_tiny_drive(tmp_path)
    (drive_dir / "oxts" / "data" / "0000000001.txt").unlink()
    assert load_kitti_drive(drive_dir).n_frames == 2
    with pytest.raises(FileNotFoundError):
        load_kitti_drive(tmp_path / "missing")
