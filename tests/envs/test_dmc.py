"""The DMC pixel env: stacking, action repeat, truncation (not termination), seeding, GL errors."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envs import gl
from envs.dmc import EPISODE_STEPS, SUITE_EPISODE_STEPS, DMCConfig, DMCEnv, episode_agent_steps, split_task


def make(task="cartpole_balance", **kw):
    cfg = dict(action_repeat=8, frame_stack=3, image_size=24, shadow_size=256)
    cfg.update(kw)
    return DMCEnv(DMCConfig(task, **cfg), seed=0)


def test_frame_stack_repeats_the_reset_frame_then_shifts():
    env = make()
    obs, _ = env.reset(seed=1)
    assert obs.shape == (9, 24, 24) and obs.dtype == np.uint8
    assert np.array_equal(obs[0:3], obs[3:6]) and np.array_equal(obs[3:6], obs[6:9])
    nxt, *_ = env.step(np.ones(1))
    assert np.array_equal(nxt[0:3], obs[3:6]) and np.array_equal(nxt[3:6], obs[6:9])
    assert not np.array_equal(nxt[6:9], obs[6:9])


def test_time_limit_is_truncation_and_counts_frames():
    env = make()
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, r, terminated, truncated, _ = env.step(np.zeros(1))
        steps += 1
    assert steps == 1000 // 8 and truncated and not terminated


def test_action_repeat_sums_rewards():
    one, eight = make(action_repeat=1), make(action_repeat=8)
    one.reset(seed=3)
    eight.reset(seed=3)
    total = sum(one.step(np.full(1, 0.3))[1] for _ in range(8))
    assert eight.step(np.full(1, 0.3))[1] == pytest.approx(total)


@pytest.mark.parametrize("task", ["cartpole_swingup", "walker_walk", "cup_catch", "quadruped_run"])
def test_same_seed_same_trajectory(task):
    a, b = make(task), make(task)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    assert np.array_equal(oa, ob)
    rng = np.random.default_rng(0)
    for _ in range(3):
        act = rng.uniform(-1, 1, a.action_space.shape)
        sa, sb = a.step(act), b.step(act)
        assert np.array_equal(sa[0], sb[0]) and sa[1] == sb[1]


def test_quadruped_uses_camera_2_and_names_split():
    assert make("quadruped_walk")._camera == 2 and make("walker_walk")._camera == 0
    assert split_task("cup_catch") == ("ball_in_cup", "catch")
    assert split_task("finger_turn_hard") == ("finger", "turn_hard")
    with pytest.raises(ValueError, match="unknown DMC task"):
        make("cartpole_fly")


def test_state_observations():
    env = DMCEnv(DMCConfig("cartpole_balance", action_repeat=2, pixels=False), seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (5,)


def test_missing_gl_is_one_line_naming_debian_packages(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl, "available_backends", lambda: [])
    monkeypatch.setitem(gl.sys.modules, "mujoco", None)
    monkeypatch.delitem(gl.sys.modules, "mujoco")
    with pytest.raises(gl.GLMissing) as e:
        gl.select_backend()
    msg = str(e.value)
    assert "\n" not in msg and "apt-get install -y libegl1 libgl1 libosmesa6" in msg


@pytest.mark.parametrize("pixels", [True, False])
def test_gymnasium_env_checker_passes(pixels):
    env = make() if pixels else DMCEnv(DMCConfig("cartpole_balance", pixels=False), seed=0)
    check_env(env, skip_render_check=True)
    env.reset(seed=5)
    draw = env.np_random.integers(1 << 30)
    env.reset(seed=5)
    assert env.np_random.integers(1 << 30) == draw  # reset(seed=...) seeds np_random, as the API requires


def test_reach_duplo_passes_the_checker_and_its_episode_is_125_agent_steps():
    """The manipulation task is another code path; its 10 s at a 0.04 s control step is 250 control
    steps (the suite's are 1000), so 125 agent steps at DrQ-v2's action repeat 2. (Stepping a whole
    episode renders 250 frames, minutes in software GL; test_time_limit_is_truncation_and_counts_frames
    covers the step loop's ending.)"""
    env = DMCEnv(DMCConfig("reach_duplo", action_repeat=2), seed=0)
    check_env(env, skip_render_check=True)
    inner = env._env
    assert round(inner._time_limit / inner.control_timestep()) == EPISODE_STEPS["reach_duplo"] == 250
    assert episode_agent_steps("reach_duplo", 2) == 125
    suite_env = make("walker_walk")
    assert suite_env._env._step_limit == SUITE_EPISODE_STEPS and episode_agent_steps("walker_walk", 8) == 125


def test_shadows_off_drops_only_the_shadow_and_every_frame_keeps_it_off():
    """``shadows=False`` (the pixel ci tiers' speed setting) renders the same scene without the
    shadow pass: frames differ a little, not wholly, and the flag holds on every frame, not just
    the first (``mujoco.Renderer.render`` restores the scene's flags after each call)."""
    on, off = make(image_size=48), make(image_size=48, shadows=False)
    a, _ = on.reset(seed=0)
    b, _ = off.reset(seed=0)
    diff = np.abs(a.astype(int) - b.astype(int))
    assert 0 < diff.mean() < 8 and (diff == 0).mean() > 0.5
    for _ in range(3):
        a2, *_ = on.step(np.ones(1))
        b2, *_ = off.step(np.ones(1))
    assert not np.array_equal(a2[6:9], b2[6:9])
    again = make(image_size=48, shadows=False)
    c, _ = again.reset(seed=0)
    assert np.array_equal(b, c)


@pytest.mark.parametrize("task,size,shadows", [("cartpole_swingup", 32, True), ("walker_walk", 48, False),
                                               ("quadruped_walk", 24, True)])
def test_the_frame_sized_offscreen_buffer_renders_the_models_default_buffers_frames(task, size, shadows):
    """DMCEnv sizes the offscreen buffer to the frame (a speed setting): the same physics state
    renders to the same bytes as in the models' own 640x480 buffer."""
    import mujoco

    env = make(task, image_size=size, shadows=shadows)
    env.reset(seed=3)
    for _ in range(2):
        env.step(np.full(env.action_space.shape, 0.5, np.float32))
    model, data = env._env.physics.model.ptr, env._env.physics.data.ptr
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (size, size)
    ours = env._render()
    model.vis.global_.offwidth, model.vis.global_.offheight = 640, 480
    wide = mujoco.Renderer(model, size, size)
    wide.update_scene(data, camera=env._camera)
    if not shadows:
        wide.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    theirs = np.ascontiguousarray(wide.render().transpose(2, 0, 1))
    wide.close()
    assert np.array_equal(ours, theirs)


def test_the_plans_action_sizes_are_the_loaded_envs():
    """envs.dmc.ACTION_DIMS, what plans size replay and networks with, against every DMC
    protocol task's loaded env (dm_control's action_spec)."""
    import tomllib
    from pathlib import Path

    from dm_control import manipulation, suite

    from envs.dmc import MANIPULATION, action_dim

    tasks = set()
    for name in ("drqv2", "drq", "rad"):
        proto = tomllib.loads((Path(__file__).resolve().parents[2] / "protocols" / f"{name}.toml").read_text())
        tasks |= set(proto["tasks"])
    assert len(tasks) >= 20
    for task in sorted(tasks):
        env = manipulation.load(MANIPULATION[task], seed=0) if task in MANIPULATION else suite.load(*split_task(task))
        assert action_dim(task) == env.action_spec().shape[0], task
    with pytest.raises(ValueError, match="no action size known for 'swimmer_swimmer6'"):
        action_dim("swimmer_swimmer6")
