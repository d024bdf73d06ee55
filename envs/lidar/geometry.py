"""Sizes, ray directions, cutout gathering and integer 3D Bresenham casting (lidar-gym's geometry).

Everything is dense numpy on integer voxel indices so that a step casts all rays at once: the
rays walk in lockstep along their major axis, and each ray's minor-axis offsets after k steps are
``floor((2*m*k + L - 1) / (2*L))`` (round-half-down of k*m/L), the voxel sequence of voxel_map's
Bresenham line. The end voxel of a ray is never tested, as in voxel_map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LidarSpec:
    """One lidar-gym environment size (docs/references/lidar.md#environments)."""

    name: str
    cutout: tuple[int, int, int]  # voxels (x forward, y left, z up)
    voxel_size: float  # metres
    fov_deg: tuple[float, float]  # (width, height)
    density: tuple[int, int]  # ray grid (W columns of azimuth, H rows of elevation)
    max_rays: int  # K, rays fired per step at most
    range_m: float = 48.0  # lidar-gym code and README; the thesis table says 42 m

    @property
    def sensor_voxel(self) -> np.ndarray:
        """Cutout voxel that holds the sensor: a quarter of x, half of y and z."""
        x, y, z = self.cutout
        return np.array([x // 4, y // 2, z // 2], dtype=np.int64)

    @property
    def range_voxels(self) -> float:
        return self.range_m / self.voxel_size


TOY = LidarSpec("toy", (80, 80, 8), 0.8, (120.0, 90.0), (40, 30), 15)
# lidar-gym's LidarSmallv0 fires 100 rays; the thesis table and README say 50 (docs/references/lidar.md#environments).
SMALL = LidarSpec("small", (160, 160, 16), 0.4, (120.0, 90.0), (120, 90), 100)
LARGE = LidarSpec("large", (320, 320, 32), 0.2, (120.0, 90.0), (160, 120), 200)
SPECS = {"toy": TOY, "small": SMALL, "large": LARGE}


def ray_directions(spec: LidarSpec) -> np.ndarray:
    """Unit directions (W, H, 3) in the sensor frame on lidar-gym's tangent-plane grid.

    Column 0 is the left edge (+y), row 0 the top edge (camera.py)."""
    w, h = spec.density
    fw, fh = np.deg2rad(spec.fov_deg[0]), np.deg2rad(spec.fov_deg[1])
    c = np.arange(w, dtype=np.float64)[:, None]
    r = np.arange(h, dtype=np.float64)[None, :]
    d = np.stack(
        np.broadcast_arrays(
            np.ones((w, h)), -np.tan((c - (w - 1) / 2) * fw / w), np.tan(((h - 1) / 2 - r) * fh / h)
        ),
        axis=-1,
    )
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def ray_ends(origin: np.ndarray, dirs: np.ndarray, range_voxels: float) -> np.ndarray:
    """End voxel ``floor(v0 + range*d + 0.5)`` for unit directions (N,3) from one integer origin."""
    return np.floor(origin[None, :] + range_voxels * dirs + 0.5).astype(np.int64)


def bresenham_paths(origins: np.ndarray, ends: np.ndarray) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
    """Voxel coordinates of every ray in lockstep, one (N, Lmax+1) int32 array per axis, and each
    ray's length L (N,). Entries past a ray's own L must be masked by the caller.

    The floor division is done in float32: numerator and denominator are exact integers below
    2**24, and a correctly rounded quotient never crosses an integer it does not equal."""
    origins = np.broadcast_to(np.asarray(origins, dtype=np.int64), ends.shape)
    d = ends - origins
    a = np.abs(d)
    length = a.max(axis=1)
    lmax = int(length.max()) if len(length) else 0
    k = np.arange(lmax + 1, dtype=np.float32)[None, :]
    safe = np.maximum(length, 1).astype(np.float32)[:, None]
    den = 2 * safe
    axes = []
    for i in range(3):
        num = (2 * a[:, i]).astype(np.float32)[:, None] * k + (safe - 1)
        off = np.floor(num / den).astype(np.int32)
        axes.append(origins[:, i, None].astype(np.int32) + np.sign(d[:, i]).astype(np.int32)[:, None] * off)
    return tuple(axes), length


def flat_index(axes: tuple[np.ndarray, ...], shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Row-major flat index of voxels given per-axis coordinates, and whether each lies inside."""
    x, y, z = axes
    inside = (
        (x.astype(np.uint32) < shape[0]) & (y.astype(np.uint32) < shape[1]) & (z.astype(np.uint32) < shape[2])
    )
    flat = (x.astype(np.int64) * shape[1] + y) * shape[2] + z
    return np.where(inside, flat, 0), inside


def split_axes(vox: np.ndarray) -> tuple[np.ndarray, ...]:
    """(..., 3) voxel coordinates as the per-axis tuple :func:`flat_index` takes."""
    return vox[..., 0], vox[..., 1], vox[..., 2]


@dataclass(frozen=True)
class CastResult:
    """Per-ray outcome of one cast, with the flat indices callers need to update maps along lines."""

    flat: np.ndarray  # (N, Lmax+1) flat index into the grid (0 where outside)
    inside: np.ndarray  # (N, Lmax+1) voxel inside the grid
    length: np.ndarray  # (N,) Bresenham length L (steps from origin to end voxel)
    stop: np.ndarray  # (N,) step index of the returned voxel (first occupied, else L)
    hit: np.ndarray  # (N,) a voxel with value > 0 stopped the ray
    stop_voxel: np.ndarray  # (N, 3) coordinates of the returned voxel

    def before_stop(self) -> np.ndarray:
        """(N, Lmax+1) mask of in-grid voxels strictly before the returned voxel (to be freed)."""
        k = np.arange(self.flat.shape[1])[None, :]
        return self.inside & (k < self.stop[:, None])


def cast(occupied: np.ndarray, origins: np.ndarray, ends: np.ndarray) -> CastResult:
    """Cast rays through a boolean grid, stopping at the first occupied voxel before the end.

    Voxels outside the grid count as unknown: the ray goes on through them, as voxel_map's filter
    lets unknown voxels pass."""
    axes, length = bresenham_paths(origins, ends)
    flat, inside = flat_index(axes, occupied.shape)
    k = np.arange(flat.shape[1])[None, :]
    blocked = occupied.reshape(-1)[flat] & inside & (k < length[:, None])
    hit = blocked.any(axis=1)
    stop = np.where(hit, blocked.argmax(axis=1), length)
    rows = np.arange(len(stop))
    stop_voxel = np.stack([ax[rows, stop] for ax in axes], -1).astype(np.int64)
    return CastResult(flat, inside, length, stop, hit, stop_voxel)


def cutout_centers(spec: LidarSpec) -> np.ndarray:
    """Local centres (X*Y*Z, 3) of the cutout voxels relative to the sensor, row-major."""
    x, y, z = spec.cutout
    v = spec.voxel_size
    i, j, k = np.meshgrid(np.arange(x), np.arange(y), np.arange(z), indexing="ij")
    c = np.stack([(i + 0.5) * v - 0.25 * x * v, (j + 0.5) * v - 0.5 * y * v, (k + 0.5) * v - 0.5 * z * v], -1)
    return c.reshape(-1, 3)


def cutout_index(
    spec: LidarSpec, pose: np.ndarray, origin: np.ndarray, shape: tuple[int, int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """World-grid flat index of every cutout voxel at ``pose`` (nearest voxel, full 6-DoF).

    The centres are affine in (i, j, k), so each world axis is a broadcast sum of three short
    vectors instead of a (X*Y*Z, 3) matrix product."""
    x, y, z = spec.cutout
    v = spec.voxel_size
    r = pose[:3, :3]
    ii = ((np.arange(x) + 0.5) * v - 0.25 * x * v)[:, None, None]
    jj = ((np.arange(y) + 0.5) * v - 0.5 * y * v)[None, :, None]
    kk = ((np.arange(z) + 0.5) * v - 0.5 * z * v)[None, None, :]
    axes = []
    for a in range(3):
        q = (ii * (r[a, 0] / v)).astype(np.float32) + (jj * (r[a, 1] / v)).astype(np.float32)
        q = q + (kk * (r[a, 2] / v) + pose[a, 3] / v).astype(np.float32)
        axes.append((np.floor(q).astype(np.int32) - np.int32(origin[a])).reshape(-1))
    return flat_index(tuple(axes), shape)


def sensor_world_voxel(pose: np.ndarray, voxel_size: float, origin: np.ndarray) -> np.ndarray:
    """World-grid index of the voxel holding the sensor (the ray origin is a voxel index)."""
    return np.floor(pose[:3, 3] / voxel_size).astype(np.int64) - origin


class CutoutTracer:
    """Footprints of all W*H rays inside a cutout, for the greedy planner.

    A ray fired from a pose given relative to the cutout's pose walks the cutout grid until the
    first voxel the reconstruction calls occupied (logit > 0), or its end."""

    def __init__(self, spec: LidarSpec):
        self.spec = spec
        self.dirs = ray_directions(spec).reshape(-1, 3)

    def __call__(self, recon: np.ndarray, rel_pose: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        spec = self.spec
        rel = np.eye(4) if rel_pose is None else rel_pose
        origin = np.floor(rel[:3, 3] / spec.voxel_size).astype(np.int64) + spec.sensor_voxel
        ends = ray_ends(origin, self.dirs @ rel[:3, :3].T, spec.range_voxels)
        res = cast(recon > 0, origin, ends)
        k = np.arange(res.flat.shape[1])[None, :]
        valid = res.inside & (k <= res.stop[:, None]) & (k <= res.length[:, None])
        return res.flat, valid
