"""lidar-gym (Rozsypálek 2018) rebuilt: sizes, ray casting, synthetic KITTI-like drives, the env,
the reward and Fig.-13 metrics, and a rerun sink."""

from envs.lidar.drives import Drive, SceneConfig, cached_drive, drive_stats, generate_drive
from envs.lidar.env import LidarEnv
from envs.lidar.geometry import LARGE, SMALL, SPECS, TOY, CutoutTracer, LidarSpec, cast
from envs.lidar.kitti import load_kitti_drive
from envs.lidar.metrics import roc_curve, roc_summary, weighted_logistic_reward

__all__ = [
    "Drive", "SceneConfig", "cached_drive", "drive_stats", "generate_drive", "LidarEnv", "LARGE", "SMALL",
    "SPECS", "TOY", "CutoutTracer", "LidarSpec", "cast", "load_kitti_drive", "roc_curve", "roc_summary",
    "weighted_logistic_reward",
]
