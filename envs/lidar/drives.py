"""Drives: poses plus a ground-truth voxel map built the way lidar-gym's map_parser built it.

KITTI cannot be downloaded here, so :func:`generate_drive` builds a KITTI-like city street
(facades, side streets, parked cars, poles, trees, pedestrians), drives an ego car through it at
10 Hz and simulates a roof-mounted Velodyne HDL-64E. The ground truth is *what the scanner saw*
(hit +2 at a return, -1 along each beam, -10 in the car's own box, label = sign), not the solid
scene: building interiors, space behind occluders and the sky stay unknown, as in lidar-gym.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from envs.lidar.geometry import bresenham_paths, cast, flat_index, split_axes

GENERATOR_VERSION = 1


@dataclass(frozen=True)
class Drive:
    """One episode's data: world-from-Velodyne poses and the GT sign grid they index."""

    gt: np.ndarray  # (nx, ny, nz) int8 in {-1, 0, +1}: free, unknown, occupied
    origin: np.ndarray  # (3,) int64 world voxel index of gt[0, 0, 0]
    voxel_size: float
    poses: np.ndarray  # (N, 4, 4) float64, x forward, y left, z up, sensor 1.73 m above the road
    name: str = ""

    @property
    def n_frames(self) -> int:
        return len(self.poses)


def scan_lines_from_points(
    shape: tuple[int, int, int], origin: np.ndarray, voxel_size: float, sensor: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(freed, hit) flat voxel indices of one scan: Bresenham lines sensor -> each world point."""
    v0 = np.floor(sensor / voxel_size).astype(np.int64) - origin
    end = np.floor(points / voxel_size).astype(np.int64) - origin
    axes, length = bresenham_paths(v0, end)
    flat, inside = flat_index(axes, shape)
    k = np.arange(flat.shape[1])[None, :]
    hit_flat, hit_in = flat_index(split_axes(end), shape)
    return flat[inside & (k < length[:, None])], hit_flat[hit_in]


def accumulate_scans(
    shape: tuple[int, int, int],
    origin: np.ndarray,
    voxel_size: float,
    poses: np.ndarray,
    scans: list[tuple[np.ndarray, np.ndarray]],
) -> np.ndarray:
    """GT sign grid from per-scan (freed, hit) voxels, as map_parser._iterate_map did.

    Per scan: +2 at every returned point's voxel, -1 along each sensor-to-point line (voxels hit
    in the same scan are not freed; each voxel counted once per scan). At every pose the box
    x in [-0.8, 0.8), y in [-1.2, 1.2), z in [-1.6, 0) m around the Velodyne is set to -10."""
    counts = np.zeros(int(np.prod(shape)), dtype=np.int16)
    for freed, hit in scans:
        hits = np.unique(hit)
        free = np.setdiff1d(np.unique(freed), hits, assume_unique=True)
        counts[free] -= 1
        counts[hits] += 2
    box = _car_box_points(voxel_size)
    for pose in poses:
        p = box @ pose[:3, :3].T + pose[:3, 3]
        f, ins = flat_index(split_axes(np.floor(p / voxel_size).astype(np.int64) - origin), shape)
        counts[f[ins]] = -10
    return np.sign(counts).astype(np.int8).reshape(shape)


def _car_box_points(voxel_size: float) -> np.ndarray:
    step = voxel_size / 2
    xs = np.arange(-0.8, 0.8, step) + step / 2
    ys = np.arange(-1.2, 1.2, step) + step / 2
    zs = np.arange(-1.6, 0.0, step) + step / 2
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)


@dataclass(frozen=True)
class SceneConfig:
    """Knobs of the procedural street and scanner (docs/references/lidar.md#generator)."""

    n_frames: int = 200  # frames at 10 Hz (the thesis' mean episode is about 200 steps)
    voxel_size: float = 0.8  # rasterise at the env's voxel size
    scan_every: int = 2  # simulate a Velodyne scan every n-th frame (cost; the car moves ~1 m/frame)
    scan_range_m: float = 72.0  # HDL-64E reaches 80-120 m; 72 m covers every cutout voxel from a pose 20 m back
    azimuth_step_deg: float = 1.0  # 1 deg at 0.8 m voxels
    dropout: float = 0.015  # no-return probability (glass, dark surfaces)
    max_speed: float = 12.0  # m/s
    sensor_height: float = 1.73  # KITTI Velodyne above the road


def hdl64_elevations() -> np.ndarray:
    """64 beam elevations (deg): +2 to -8.33 in 1/3 deg steps, then -8.83 to -24.33 in 1/2 deg."""
    upper = 2.0 - np.arange(32) / 3.0
    lower = -8.83 - np.arange(32) * 0.5
    return np.concatenate([upper, lower])


def _intervals(rng: np.random.Generator, length: float, lo: float, hi: float, gap_lo: float, gap_hi: float):
    """Alternating occupied/empty stretches along the street, e.g. buildings and side streets."""
    x, out = -60.0, []
    while x < length:
        w = rng.uniform(lo, hi)
        out.append((x, x + w))
        x += w + (rng.uniform(gap_lo, gap_hi) if rng.random() < 0.35 else 0.0)
    return out


def generate_drive(seed: int, cfg: SceneConfig = SceneConfig(), name: str = "") -> Drive:
    """A seeded synthetic city drive: scene, 10 Hz ego trajectory, simulated HDL-64E, GT map."""
    rng = np.random.default_rng(seed)
    v = cfg.voxel_size

    # Ego trajectory: speed is a piecewise-constant random walk with occasional stops.
    speeds, s = [], rng.uniform(3.0, cfg.max_speed)
    for t in range(cfg.n_frames):
        if t % 20 == 0:
            s = float(np.clip(s + rng.normal(0.0, 2.5), 0.0, cfg.max_speed))
            if rng.random() < 0.08:
                s = 0.0
        speeds.append(s)
    xs = np.concatenate([[0.0], np.cumsum(np.asarray(speeds[:-1]) / 10.0)])
    length = float(xs[-1]) + 70.0

    amp, period, phase = rng.uniform(0.0, 6.0), rng.uniform(200.0, 500.0), rng.uniform(0, 2 * np.pi)
    slope, bump, bphase = rng.uniform(-0.01, 0.01), rng.uniform(0.0, 0.3), rng.uniform(0, 2 * np.pi)

    def centre(x):
        return amp * np.sin(2 * np.pi * x / period + phase)

    def ground(x, y):
        return slope * x + bump * np.sin(2 * np.pi * x / 50.0 + bphase) * np.cos(2 * np.pi * y / 70.0)

    half_road = rng.uniform(3.0, 6.0)
    sidewalk = rng.uniform(2.0, 4.0)
    lane_u = -half_road / 2

    # World grid: the street corridor around the path.
    y_half = amp + half_road + sidewalk + 45.0
    z_lo = min(ground(xs, 0.0).min(), 0.0) - 3.0 - abs(slope) * 80 - 0.5
    z_hi = max(ground(xs, 0.0).max(), 0.0) + 14.0 + abs(slope) * 80
    lo = np.floor(np.array([-60.0, -y_half, z_lo]) / v).astype(np.int64)
    hi = np.ceil(np.array([length + 10.0, y_half, z_hi]) / v).astype(np.int64)
    shape = tuple(int(n) for n in hi - lo)
    cx = (np.arange(shape[0]) + lo[0] + 0.5) * v
    cy = (np.arange(shape[1]) + lo[1] + 0.5) * v
    cz = (np.arange(shape[2]) + lo[2] + 0.5) * v
    X, Y = np.meshgrid(cx, cy, indexing="ij")
    U = Y - centre(X)
    G = ground(X, Y)
    Z = cz[None, None, :]
    H = Z - G[:, :, None]  # height above the local ground
    solid = H < 0.0

    def add_box(x0, x1, u0, u1, h0, h1):
        cols = (X >= x0) & (X < x1) & (U >= u0) & (U < u1)
        if cols.any():
            i, j = np.nonzero(cols)
            solid[i, j] |= (H[i, j] >= h0) & (H[i, j] < h1)

    curb = half_road + sidewalk
    for side in (-1.0, 1.0):
        for x0, x1 in _intervals(rng, length, 8.0, 30.0, 10.0, 60.0):
            setback, height = rng.uniform(0.0, 1.5), rng.uniform(8.0, 25.0)
            u0, u1 = curb + setback, curb + setback + 15.0
            add_box(x0, x1, *((u0, u1) if side > 0 else (-u1, -u0)), 0.0, height)
        slot_p = rng.uniform(0.4, 0.9)
        for x0 in np.arange(-50.0, length, 6.0):
            if rng.random() < slot_p:
                ln, wd, ht = rng.uniform(4.2, 4.8), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6)
                uc = side * (half_road - 1.1)
                add_box(x0, x0 + ln, uc - wd / 2, uc + wd / 2, 0.15, ht)
        x = rng.uniform(0.0, 20.0) - 50.0
        while x < length:  # poles and signs: the voxel column that holds the axis
            up = side * (half_road + 0.5)
            add_box(x - v / 2, x + v / 2, up - v / 2, up + v / 2, 0.0, rng.uniform(3.0, 8.0))
            x += rng.uniform(15.0, 40.0)
        if rng.random() < 0.6:  # a row of trees on this sidewalk
            x = rng.uniform(0.0, 10.0) - 50.0
            ut = side * (curb - 1.0)
            while x < length:
                add_box(x - v / 2, x + v / 2, ut - v / 2, ut + v / 2, 0.0, rng.uniform(2.0, 3.0))
                r, zc = rng.uniform(1.5, 3.0), rng.uniform(4.0, 7.0)
                cols = (X - x) ** 2 + (U - ut) ** 2 < r**2
                i, j = np.nonzero(cols)
                d2 = ((X[i, j] - x) ** 2 + (U[i, j] - ut) ** 2)[:, None] / r**2
                solid[i, j] |= d2 + (H[i, j] - zc) ** 2 / (0.8 * r) ** 2 < 1.0
                x += rng.uniform(8.0, 12.0)
        for _ in range(int(length / 40)):  # pedestrians
            xp, up = rng.uniform(-50, length), side * rng.uniform(half_road + 0.5, curb - 0.3)
            add_box(xp - 0.3, xp + 0.3, up - 0.3, up + 0.3, 0.0, 1.7)

    # Poses: world-from-Velodyne, yaw along the street, small roll/pitch noise.
    ys = centre(xs) + lane_u
    dcdx = 2 * np.pi * amp / period * np.cos(2 * np.pi * xs / period + phase)
    yaw = np.arctan(dcdx)
    rp = np.deg2rad(0.5) * rng.standard_normal((cfg.n_frames, 2))
    poses = np.stack([_pose(x, y, ground(x, y) + cfg.sensor_height, r, p, w)
                      for x, y, r, p, w in zip(xs, ys, rp[:, 0], rp[:, 1], yaw)])

    # Simulated HDL-64E scans through the solid scene.
    el = np.deg2rad(hdl64_elevations())
    az = np.deg2rad(np.arange(0.0, 360.0, cfg.azimuth_step_deg))
    E, A = np.meshgrid(el, az, indexing="ij")
    beam = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    scans = []
    for t in range(0, cfg.n_frames, cfg.scan_every):
        pose = poses[t]
        v0 = np.floor(pose[:3, 3] / v).astype(np.int64) - lo
        ends = np.floor(v0 + (cfg.scan_range_m / v) * (beam @ pose[:3, :3].T) + 0.5).astype(np.int64)
        res = cast(solid, v0, ends)
        keep = res.hit & (rng.random(len(beam)) >= cfg.dropout)
        # The beam's own voxels up to its return (the cast prefix) are the line sensor -> point.
        freed = res.flat[keep][res.before_stop()[keep]]
        hit = res.flat[np.nonzero(keep)[0], res.stop[keep]]
        scans.append((freed, hit))
    gt = accumulate_scans(shape, lo, v, poses, scans)
    return Drive(gt=gt, origin=lo, voxel_size=v, poses=poses, name=name)


def _pose(x, y, z, roll, pitch, yaw) -> np.ndarray:
    cr, sr, cp, sp, cw, sw = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rz = np.array([[cw, -sw, 0], [sw, cw, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    t = np.eye(4)
    t[:3, :3] = rz @ ry @ rx
    t[:3, 3] = (x, y, z)
    return t


def default_cache_dir() -> Path:
    return Path(os.environ.get("REPLICATE_LIDAR_CACHE", Path.home() / ".cache" / "replicate-rl" / "lidar"))


def cached_drive(seed: int, cfg: SceneConfig, name: str = "", cache_dir: Path | None = None) -> Drive:
    """:func:`generate_drive` through an ``.npz`` cache keyed by seed, config and generator version."""
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = "_".join(f"{k}{val}" for k, val in asdict(cfg).items())
    path = cache_dir / f"v{GENERATOR_VERSION}_seed{seed}_{key}.npz"
    if path.exists():
        z = np.load(path)
        return Drive(gt=z["gt"], origin=z["origin"], voxel_size=float(z["voxel_size"]), poses=z["poses"], name=name)
    drive = generate_drive(seed, cfg, name)
    cache_dir.mkdir(parents=True, exist_ok=True)
    # harness.records.write_bytes_atomic's idiom (envs sit below harness): a unique .tmp, fsync,
    # rename; a failed or interrupted write leaves no .tmp, and the drive is regenerated next time
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, gt=drive.gt, origin=drive.origin, voxel_size=drive.voxel_size, poses=drive.poses)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return drive


def drive_stats(drive: Drive, cutout: np.ndarray | None = None) -> dict[str, float]:
    """Occupied/free/unknown fractions (docs/references/lidar.md#statistics) of a GT cutout or the whole grid."""
    g = drive.gt if cutout is None else cutout
    n = g.size
    occ, free = float((g > 0).sum()) / n, float((g < 0).sum()) / n
    return {"occupied": occ, "free": free, "unknown": 1 - occ - free, "free_per_occupied": free / max(occ, 1e-9)}
