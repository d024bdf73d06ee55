"""`replicate bench lidar_env`: Toy env throughput without networks, the greedy planner's time per
step, and our time per Toy training episode beside the thesis' 1.5 min on a GTX 1080Ti."""

from __future__ import annotations

import time

import numpy as np
import torch

from agents.lidar_mapper import LidarMapper, MapperConfig
from agents.lidar_planners import GreedyPlanner, PlannerConfig, make_planner
from envs.lidar.drives import SceneConfig, cached_drive
from envs.lidar.env import LidarEnv
from envs.lidar.geometry import TOY, CutoutTracer

TRAIN_SEED = 1000  # the first train drive of the lidar trainer
THESIS_TOY_EPISODE_MIN = 1.5  # thesis Table "Description of environments", GTX 1080Ti
EPISODE_STEPS = 200  # the thesis' average drive length


def _timeit(fn, n: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def run(env_steps: int = 300, planner_steps: int = 6, seed: int = 0, quick: bool = False, progress=None) -> dict:
    """Toy-env steps per second, planner and mapper costs, and the thesis-comparable episode
    minutes (``quick``: 100 env steps, 2 planner steps)."""
    if quick:
        env_steps, planner_steps = 100, 2
    say = progress or (lambda variant, figures: None)
    torch.set_num_threads(1)
    drive = cached_drive(TRAIN_SEED, SceneConfig(n_frames=env_steps + 1, scan_every=3), "bench")
    env = LidarEnv([drive])
    rng = np.random.default_rng(seed)
    zero = np.zeros(TOY.cutout, np.float32)
    obs, info = env.reset(seed=seed)
    t = time.perf_counter()
    for _ in range(env_steps):
        obs, _, done, _, info = env.step({"map": zero, "rays": env.action_space["rays"].sample()})
    env_sps = env_steps / (time.perf_counter() - t)
    say("toy env", {"steps_per_s": env_sps})

    recon = (4.0 * info["gt"] - 1.0).astype(np.float32)  # a plausible reconstruction
    greedy = GreedyPlanner(TOY.density, TOY.max_rays, CutoutTracer(TOY))
    greedy_s = _timeit(lambda: greedy.act(obs, recon, info["next_pose_rel"], rng, True), 10 if quick else 30)
    say("greedy planner", {"ms_per_step": 1e3 * greedy_s})

    gen = torch.Generator().manual_seed(seed)
    mapper = LidarMapper(MapperConfig(), gen)
    fwd_s = _timeit(lambda: mapper.predict(obs), 10)
    batch_o, batch_y = np.stack([obs] * 4), np.stack([info["gt"]] * 4)
    upd_s = _timeit(lambda: mapper.update(batch_o, batch_y), 3)
    say("mapper", {"forward_ms": 1e3 * fwd_s, "update_ms_batch4": 1e3 * upd_s})
    mapper_step_s = fwd_s + upd_s / 4 + 1.0 / env_sps  # random planner: one forward, 1/4 update

    out = {
        "toy_env_steps_per_s": env_sps,
        "greedy_ms_per_step": 1e3 * greedy_s,
        "mapper_forward_ms": 1e3 * fwd_s,
        "mapper_update_ms_batch4": 1e3 * upd_s,
        "toy_episode_min_mapper_random": mapper_step_s * EPISODE_STEPS / 60,
        "thesis_toy_episode_min_gtx1080ti": THESIS_TOY_EPISODE_MIN,
        "torch_threads": 1,
    }
    for name, width, pool in (("beta", 1.0, 1), ("beta", 1.0, 2)):
        p = make_planner(name, PlannerConfig(learning_starts=1, memory=64, width=width, pool=pool), TOY.cutout, gen)
        for _ in range(8):
            rays = p.act(obs, recon, None, rng, False)
            p.observe(obs=obs, recon=recon, action=rays, reward=0.0, next_obs=obs, next_recon=recon, done=False)
        p_s = _timeit(lambda: (p.act(obs, recon, None, rng, False), p.update(rng)), planner_steps)
        key = f"toy_episode_min_{name}_width{width:g}_pool{pool}"
        out[key] = (mapper_step_s + fwd_s + p_s) * EPISODE_STEPS / 60
        say(key, {"minutes": out[key]})
    return out

if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}")
