"""The lidar trainer: one ``step()`` = one environment step of mapping and planning.

Drives the thesis' loop: the mapper reconstructs the current sparse observation (that
reconstruction is the map action and the planner's input), the planner picks the next pose's rays,
the env scores the map and returns the next observation; then the mapper takes its supervised
update (every ``mapper_batch`` steps, on consecutive steps) and the planner its RL update.
``evaluate()`` runs the fixed validation drive with a fresh generator and returns reward per step
and the Fig.-13 ROC numbers, with the random planner's numbers under the same mapper beside them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from agents.lidar_mapper import LidarMapper, MapperConfig
from agents.lidar_planners import PLANNERS, PlannerConfig, RandomPlanner, corner_fraction, make_planner
from envs.lidar.drives import Drive, SceneConfig, cached_drive
from envs.lidar.env import LidarEnv
from envs.lidar.geometry import SPECS, CutoutTracer
from envs.lidar.metrics import roc_summary
from harness.configs import check_types
from harness.trainer import Diverged, Trainer
from protocols.settings import ranged

TRAIN_DRIVE_SEED0 = 1000  # train drive i is generated from seed 1000 + i: a fixed data set, like KITTI
VALIDATION_SEED = 9  # the stand-in for KITTI drive 0009


@dataclass(frozen=True)
class LidarTrainerConfig:
    """Every key the trainer accepts; ``from_dict`` rejects others."""

    env: str = "toy"  # "toy", "small" or "large" (lidar-gym sizes)
    planner: str = "random"  # one of agents.lidar_planners.PLANNERS
    seed: int = ranged(0, 0, 2**31 - 1)  # root seed: network init, drive order, exploration
    device: str = "cpu"
    range_m: float = ranged(48.0, 1, 1000)  # lidar-gym code; the thesis table says 42
    max_range_hit_quirk: bool = True  # lidar-gym records max-range rays in known-free GT as hits
    n_train_drives: int = ranged(20, 1, 1000)  # KITTI city drives used by lidar-gym
    train_frames: tuple[int, int] = ranged((80, 320), 1, 10000)  # frames per train drive ~ U[lo, hi] (thesis mean ~200)
    val_frames: int = ranged(440, 1, 10000)  # validation drive length (KITTI 0009 has ~443 usable frames)
    scan_every: int = ranged(3, 1, 100)  # simulated Velodyne scan every n-th frame when building GT
    cache_dir: str | None = None  # drive cache (default $REPLICATE_LIDAR_CACHE or ~/.cache/replicate-rl/lidar)
    mapper_arch: str | None = None  # None: "toy" (Fig. 8) for the toy env, "large" for small/large
    mapper_lr: float = ranged(1e-3, 0, 10)
    mapper_batch: int = ranged(4, 1, 4096)
    mapper_updates_per_batch: int = ranged(1, 1, 1000)
    train_mapper: bool = True  # False: the mapper is frozen (e.g. loaded pretrained) while planners learn
    planner_lr_critic: float = ranged(1e-3, 0, 10)
    planner_lr_actor: float = ranged(1e-4, 0, 10)
    gamma: float | None = ranged(None, 0, 1)  # None: the planner's lidar-gym default
    tau: float | None = ranged(None, 0, 1)
    memory: int = ranged(4096, 1, 10**7)
    batch: int = ranged(8, 1, 4096)
    learning_starts: int = ranged(8, 0, 10**7)
    planner_width: float = ranged(1.0, 0.01, 64)
    planner_pool: int = ranged(1, 1, 64)
    eps_start: float = ranged(1.0, 0, 1)
    eps_decay: float = ranged(0.999, 0, 1)
    eps_min: float = ranged(0.25, 0, 1)
    noise: str = "ou"
    noise_decay_steps: int = ranged(200_000, 1, 10**10)
    beta_sigma: float | None = ranged(None, 1e-06, 1000)
    candidates: int = ranged(5, 1, 1000)
    per_beta: float = ranged(0.0, 0, 10)
    greedy_weight: str = "entropy"
    eval_random_baseline: bool = True  # also evaluate random rays under the same mapper
    eval_roc: bool = True
    eval_seed: int = ranged(12345, 0, 2**31 - 1)  # evaluation generator seed (fresh each evaluate())
    torch_threads: int | None = ranged(None, 1, 1024)

    @classmethod
    def from_dict(cls, d: dict) -> "LidarTrainerConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown lidar trainer keys: {sorted(unknown)}")
        d = dict(d)
        check_types(cls, d)
        if "train_frames" in d:
            d["train_frames"] = tuple(int(x) for x in d["train_frames"])
        cfg = cls(**d)
        if cfg.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {PLANNERS}")
        if cfg.env not in SPECS:
            raise ValueError(f"env must be one of {tuple(SPECS)}")
        return cfg


def build_drives(cfg: LidarTrainerConfig) -> tuple[list[Drive], Drive]:
    """The seeded train drives and the fixed validation drive (generated once, then cached)."""
    v = SPECS[cfg.env].voxel_size
    cache = Path(cfg.cache_dir) if cfg.cache_dir else None
    lo, hi = cfg.train_frames
    train = []
    for i in range(cfg.n_train_drives):
        seed = TRAIN_DRIVE_SEED0 + i
        n = int(np.random.default_rng([seed, 7]).integers(lo, hi + 1))
        train.append(cached_drive(seed, SceneConfig(n_frames=n, voxel_size=v, scan_every=cfg.scan_every),
                                  f"train{i:02d}", cache))
    val = cached_drive(VALIDATION_SEED, SceneConfig(n_frames=cfg.val_frames, voxel_size=v, scan_every=cfg.scan_every),
                       "val0009", cache)
    return train, val


class LidarTrainer(Trainer):
    """Implements harness.trainer.Trainer for the lidar thesis."""

    action_repeat = 1

    def __init__(self, config: dict | LidarTrainerConfig):
        cfg = config if isinstance(config, LidarTrainerConfig) else LidarTrainerConfig.from_dict(config)
        self.cfg = cfg
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        spec = dataclasses.replace(SPECS[cfg.env], range_m=cfg.range_m)
        self.spec = spec
        self.train_drives, self.val_drive = build_drives(cfg)
        env_kw = dict(spec=spec, max_range_hit_quirk=cfg.max_range_hit_quirk)
        self.env = LidarEnv(self.train_drives, **env_kw)
        self.val_env = LidarEnv([self.val_drive], roc=cfg.eval_roc, **env_kw)
        self.tracer = CutoutTracer(spec)
        root = np.random.SeedSequence(cfg.seed)
        init_seed, self._env_seed, rng_seed = (int(s.generate_state(1)[0]) for s in root.spawn(3))
        gen = torch.Generator().manual_seed(init_seed)
        arch = cfg.mapper_arch or ("toy" if cfg.env == "toy" else "large")
        self.mapper = LidarMapper(MapperConfig(arch, cfg.mapper_lr, cfg.mapper_batch,
                                               cfg.mapper_updates_per_batch), gen, cfg.device)
        pcfg = PlannerConfig(
            density=spec.density, max_rays=spec.max_rays, gamma=cfg.gamma, tau=cfg.tau,
            lr_critic=cfg.planner_lr_critic, lr_actor=cfg.planner_lr_actor, memory=cfg.memory, batch=cfg.batch,
            learning_starts=cfg.learning_starts, width=cfg.planner_width, pool=cfg.planner_pool,
            eps_start=cfg.eps_start, eps_decay=cfg.eps_decay, eps_min=cfg.eps_min, noise=cfg.noise,
            noise_decay_steps=cfg.noise_decay_steps, beta_sigma=cfg.beta_sigma, candidates=cfg.candidates,
            per_beta=cfg.per_beta)
        self.planner = make_planner(cfg.planner, pcfg, spec.cutout, gen, self.tracer, cfg.device, cfg.greedy_weight)
        self.rng = np.random.default_rng(rng_seed)
        self.env_steps = self.agent_steps = self.updates = 0
        self.episodes = 0
        self._obs = self._recon = self._pose_rel = None
        self._first_reset = True
        self._buf_obs: list[np.ndarray] = []
        self._buf_gt: list[np.ndarray] = []

    # --- training ------------------------------------------------------------------------------
    @classmethod
    def assemble(cls, parts) -> "LidarTrainer":
        """The paper's config is the trainer's whole config (``Paper.agent_config``): the trainer
        makes its own drives, envs, mapper and planner."""
        return cls(parts.agent_config)

    @classmethod
    def plan(cls, parts) -> dict:
        """Mapper updates and the planner replay's memory once full (per transition: two int8
        count grids and two float16 reconstructions of the cutout)."""
        cfg, budget = parts.agent_config, parts.spec.budget
        voxels = 1
        for n in SPECS[cfg.env].cutout:
            voxels *= n
        learned = cfg.planner not in ("random", "greedy")
        replay = min(cfg.memory, budget) * voxels * 6 if learned else 0
        updates = budget // cfg.mapper_batch * cfg.mapper_updates_per_batch
        return {"updates": updates, "mapper_updates": updates, "replay_bytes": replay}

    def trains_anything(self, budget: int) -> bool:
        """Whether the mapper can move (at lr 0 Adam's step is exactly 0) or the planner learns;
        the validation drive and its rays are seeded by the evaluation."""
        return self.cfg.mapper_lr != 0 or self.planner.trainable

    def _reset_episode(self) -> None:
        obs, info = self.env.reset(seed=self._env_seed if self._first_reset else None)
        self._first_reset = False
        self._obs, self._recon, self._pose_rel = obs, self.mapper.predict(obs), info["next_pose_rel"]

    def step(self) -> dict[str, float]:
        if self._obs is None:
            self._reset_episode()
        obs, recon = self._obs, self._recon
        rays = self.planner.act(obs, recon, self._pose_rel, self.rng, eval_mode=False)
        next_obs, reward, terminated, truncated, info = self.env.step({"map": recon, "rays": rays})
        out = {"reward": reward, "rays_fired": float(rays.sum()), "corner_fraction": corner_fraction(rays)}
        if self.cfg.train_mapper:
            self._buf_obs.append(next_obs)
            self._buf_gt.append(info["gt"])
            if len(self._buf_obs) == self.cfg.mapper_batch:
                out |= self.mapper.update(np.stack(self._buf_obs), np.stack(self._buf_gt))
                self._buf_obs, self._buf_gt = [], []
                self.updates += self.cfg.mapper_updates_per_batch
        next_recon = self.mapper.predict(next_obs)
        if self.planner.trainable:
            self.planner.observe(obs=obs, recon=recon, action=rays, reward=reward, next_obs=next_obs,
                                 next_recon=next_recon, done=terminated)
            info_p = self.planner.update(self.rng)
            if info_p:
                self.updates += 1
            out |= info_p
        bad = [k for k, v in out.items() if not np.isfinite(v)]
        if bad:
            raise Diverged(f"non-finite {bad} at env step {self.env_steps}")
        self.env_steps += 1
        self.agent_steps += 1
        if terminated or truncated:
            self.episodes += 1
            self._obs = None
        else:
            self._obs, self._recon, self._pose_rel = next_obs, next_recon, info["next_pose_rel"]
        return out

    # --- evaluation ----------------------------------------------------------------------------
    def run_validation(self, planner, seed: int, recorder=None) -> dict[str, float]:
        """One pass over the validation drive; ``recorder(step, env, obs, recon, rays)`` may log it."""
        rng = np.random.default_rng(seed)
        env = self.val_env
        obs, info = env.reset(seed=seed, options={"drive": 0})
        recon, rewards, corners, done = self.mapper.predict(obs), [], [], False
        while not done:
            rays = planner.act(obs, recon, info["next_pose_rel"], rng, eval_mode=True)
            obs, r, done, _, info = env.step({"map": recon, "rays": rays})
            rewards.append(r)
            corners.append(corner_fraction(rays))
            recon = self.mapper.predict(obs)
            if recorder is not None:
                recorder(len(rewards), env, obs, recon, rays)
        out = {"return_mean": float(np.mean(rewards)), "return_std": float(np.std(rewards)),
               "return_sum": float(np.sum(rewards)), "episodes": 1.0, "eval_steps": float(len(rewards)),
               "corner_fraction": float(np.mean(corners))}
        if self.cfg.eval_roc:
            fpr, tpr, _ = env.roc_curve()
            out |= roc_summary(fpr, tpr)
        return out

    def evaluate(self) -> dict[str, float]:
        """Validation drive with the current planner in eval mode (return_std is over steps of the
        single drive), plus ``random_*`` numbers for random rays under the same mapper."""
        out = self.run_validation(self.planner, self.cfg.eval_seed)
        if self.cfg.eval_random_baseline:
            if self.cfg.planner == "random":
                base = dict(out)
            else:
                base = self.run_validation(RandomPlanner(self.spec.density, self.spec.max_rays), self.cfg.eval_seed)
            out |= {f"random_{k}": v for k, v in base.items() if k not in ("episodes", "eval_steps")}
            out["advantage_vs_random"] = out["return_mean"] - base["return_mean"]
        return out

    # --- state ---------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "config": dataclasses.asdict(self.cfg),
            "mapper": self.mapper.state_dict(),
            "planner": self.planner.state_dict(),
            "rng": self.rng.bit_generator.state,
            "env": self.env.get_state(),
            "counters": {"env_steps": self.env_steps, "agent_steps": self.agent_steps, "updates": self.updates,
                         "episodes": self.episodes, "first_reset": self._first_reset},
            "episode": {"obs": self._obs, "recon": self._recon, "pose_rel": self._pose_rel,
                        "buf_obs": list(self._buf_obs), "buf_gt": list(self._buf_gt)},
        }

    def load_state_dict(self, state: dict) -> None:
        self.mapper.load_state_dict(state["mapper"])
        self.planner.load_state_dict(state["planner"])
        self.rng.bit_generator.state = state["rng"]
        self.env.set_state(state["env"])
        c = state["counters"]
        self.env_steps, self.agent_steps, self.updates = int(c["env_steps"]), int(c["agent_steps"]), int(c["updates"])
        self.episodes, self._first_reset = int(c["episodes"]), bool(c["first_reset"])
        e = state["episode"]
        self._obs, self._recon, self._pose_rel = e["obs"], e["recon"], e["pose_rel"]
        self._buf_obs, self._buf_gt = list(e["buf_obs"]), list(e["buf_gt"])

    def close(self) -> None:
        self.env.close()
        self.val_env.close()
