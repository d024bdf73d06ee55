"""The lidar trainer: a CI-sized learning check against lr = 0, exact resume, the protocol shape."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from harness.lidar_trainer import LidarTrainer, LidarTrainerConfig

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("lidar_cache"))


def tiny(cache, **kw) -> dict:
    base = dict(n_train_drives=1, train_frames=(40, 40), val_frames=24, scan_every=4, cache_dir=cache,
                planner_pool=4, planner_width=0.5, memory=32, batch=4, learning_starts=4, seed=0)
    return base | kw


def test_mapper_learns_and_lr_zero_does_not(cache):
    """Mapper with learning beats the same run at lr = 0 on the validation drive's reward."""
    results = {}
    for lr in (3e-3, 0.0):
        tr = LidarTrainer(tiny(cache, mapper_lr=lr, mapper_updates_per_batch=3, eval_random_baseline=False))
        before = tr.evaluate()["return_mean"]
        for _ in range(24):
            tr.step()
        results[lr] = (before, tr.evaluate())
    (b_learn, learn), (b_zero, zero) = results[3e-3], results[0.0]
    assert b_learn == b_zero  # same seed, same initial network
    assert zero["return_mean"] == pytest.approx(b_zero, abs=1e-12)  # lr = 0: nothing moves
    assert learn["return_mean"] > zero["return_mean"] + 0.02
    assert {"return_mean", "return_std", "episodes", "auc", "tpr_at_fpr_0.01", "tpr_at_fpr_0.1"} <= set(learn)


def _params(tr: LidarTrainer) -> list[torch.Tensor]:
    return [p.detach().clone() for p in tr.mapper.net.parameters()] + [
        p.detach().clone() for p in tr.planner.q.parameters()]


def test_state_dict_resumes_exactly(cache):
    cfg = tiny(cache, planner="dqn", train_frames=(12, 12), eval_random_baseline=False)
    a = LidarTrainer(cfg)
    for _ in range(13):  # crosses an episode boundary and fills the replay
        a.step()
    state = copy.deepcopy(a.state_dict())
    out_a = [a.step() for _ in range(5)]
    b = LidarTrainer(cfg)
    b.load_state_dict(state)
    out_b = [b.step() for _ in range(5)]
    assert out_a == out_b
    assert all(torch.equal(x, y) for x, y in zip(_params(a), _params(b)))
    assert (a.env_steps, a.updates, a.episodes) == (b.env_steps, b.updates, b.episodes)


def test_evaluate_leaves_training_streams_alone(cache):
    cfg = tiny(cache, planner="beta", val_frames=8)
    a, b = LidarTrainer(cfg), LidarTrainer(cfg)
    a.step(), b.step()
    extras = a.evaluate()
    assert "random_return_mean" in extras and np.isfinite(extras["advantage_vs_random"])
    assert a.step() == b.step()


def test_config_rejects_unknown_keys_and_planners(cache):
    with pytest.raises(ValueError):
        LidarTrainerConfig.from_dict({"planer": "dqn"})
    with pytest.raises(ValueError):
        LidarTrainerConfig.from_dict({"planner": "ppo"})


def test_protocol_resolves_into_a_trainer(cache):
    import protocols
    from replications.lidar import PAPER
    from harness.runner import RunSpec

    proto = protocols.load(protocols.PROTOCOL_DIR / "lidar.toml")

    def spec_for(tier: str, arm: str) -> RunSpec:
        s = proto.resolve(tier, arm, "toy").as_dict()
        s["env"] |= {"n_train_drives": 1, "train_frames": [10, 10], "val_frames": 6, "scan_every": 4,
                     "cache_dir": cache}
        return RunSpec(paper="lidar", tier=tier, arm=arm, task="toy", seed=0, budget=proto.budget(tier, "toy"),
                       settings=s, settings_hash="", protocol_sha="", run_dir="")

    for tier in proto.tiers.values():
        for arm in tier.arms:
            assert PAPER.plan_figures(spec_for(tier.name, arm))["mapper_updates"] > 0
    tr = PAPER.build_trainer(spec_for("ci", "beta"))
    assert tr.cfg.planner == "beta" and tr.cfg.range_m == 48.0 and tr.cfg.mapper_updates_per_batch == 4
    tr.step()


def test_validation_drive_logs_to_rerun(cache, tmp_path):
    from envs.lidar.viz import make_recorder, recording

    tr = LidarTrainer(tiny(cache, planner="greedy", val_frames=6, eval_random_baseline=False))
    rec = recording(str(tmp_path / "val.rrd"))
    out = tr.run_validation(tr.planner, seed=0, recorder=make_recorder(rec, tr.spec))
    rec.flush()
    assert out["eval_steps"] == 5 and (tmp_path / "val.rrd").stat().st_size > 1000
