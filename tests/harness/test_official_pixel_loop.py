"""Our off-policy loop against the official pixel training loops' order of operations (issue #33),
on tiny settings: DrQ-v2 (facebookresearch/drqv2 ``train.py``, ``drqv2.py``, ``replay_buffer.py``),
DrQ (denisyarats/drq ``train.py``, ``replay_buffer.py``) and RAD (MishaLaskin/rad ``train.py``,
``utils.py`` ``ReplayBuffer``), each transcribed below as ``official_<paper>``.

The three loops, in the order that matters here (``step`` counts agent steps, frames = step x
action repeat; replications/drqv2.md, drq.md and rad.md have them as tables):

    DrQ-v2: reset; store the reset step              DrQ: done = True              RAD: done = True
    while step < num_train_frames // ar:             while step < num_train_steps: for step in range(num_train_steps):
        if last: reset; store the reset step             if done:                      if step % eval_freq == 0: evaluate
        if step % (eval_every_frames // ar) == 0:            if step % eval_frequency == 0: evaluate
            evaluate                                         reset                     if done: reset
        a = agent.act(obs, step)  # uniform below        a = uniform if step < num_seed_steps else act
            # num_expl_steps, inside the agent           (RAD: init_steps)
        if step >= num_seed_frames // ar:                if step >= num_seed_steps: agent.update(step)
            agent.update(step)  # every 2nd, inside      env.step; store (obs, a, r, next_obs, done_no_max)
        env.step; store the step                                     # a time-limit end bootstraps
        # an episode reaches the loader only when it ends

Both loops drive identically built agents (the paper's own, tiny) on the synthetic pixel task
``envs/pixel_reach.py`` (frames stacked as DMC's, 25 env steps an episode: 13 agent steps at action
repeat 2, the last of one env step), with our random streams for the draws (the env seeds, DrQ's
and RAD's uniform actions, the batches from a :class:`Replay` seeded as ours): where those come
from is a named deviation (the module READMEs), the order in which they are used is what this
pins. The test compares the sequence of acts and updates (with the agent's own update count), what
the replay could be sampling at each update (every (obs, action, n-step reward, discount,
next_obs) a batch may draw, against what the official buffer could draw), the replay's contents
at the end, the agents' parameters and the evaluation points and returns. The last tests show
that it fails for a loop or a replay that is not the official one.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import protocols
import replications
from agents.replay import Replay
from envs import pixel_reach
from harness.evaluation import run_episodes
from harness.runner import RunSpec
from harness.seeding import seed_stream
from protocols.settings import RunSettings
from tests.helpers import run_recorded

torch.set_num_threads(1)

AR = 2
EPISODE = pixel_reach.episode_agent_steps(AR)  # 13 agent steps
BUDGET = 3 * EPISODE * AR  # 78 frames, 39 agent steps
SIZES = {"env": {"image_size": 24, "action_repeat": AR, "frame_stack": 3},
         "agent": {"batch_size": 8, "hidden_dim": 16, "feature_dim": 8, "filters": 4}}
RUN = {"eval_episodes": 2, "checkpoint_every_frames": 1000, "train_log_every_frames": 1000}
CASES = {  # paper: (arm, settings beyond SIZES)
    # DrQ-v2: 8 uniform agent steps (num_expl_steps, in the agent), the first update at agent step 14
    # (28 seed frames: one episode has ended, the next holds one transition), an evaluation every 10
    # agent steps, mid-episode as the official Every(eval_every_frames, action_repeat) allows
    "drqv2": ("drqv2", {"agent": {"num_expl_steps": 8, "update_every_steps": 2},
                        "run": {"seed_frames": 28, "eval_every_frames": 20, "n_step": 3}}),
    # DrQ and RAD: one num_seed_steps / init_steps of 10 agent steps (uniform actions and no updates),
    # an evaluation every episode (their protocols evaluate every 10 DMC episodes)
    "drq": ("drq", {"run": {"random_steps": 10, "seed_frames": 10 * AR, "eval_every_frames": EPISODE * AR}}),
    "rad": ("rad-crop", {"env": {"render_size": 28}, "agent": {"image_size": 24},
                         "run": {"random_steps": 10, "seed_frames": 10 * AR, "eval_every_frames": EPISODE * AR}}),
}


def spec_for(paper: str, out, extra: dict | None = None) -> RunSpec:
    arm, delta = CASES[paper]
    proto = protocols.load_paper(paper)
    s = proto.base.merged(proto.arms[arm].delta).merged(SIZES).merged({"run": RUN}).merged(delta)
    if extra:
        s = s.merged(extra)
    settings = s.as_dict()
    return RunSpec(paper=paper, tier="ci", arm=arm, task=pixel_reach.TASK, seed=5, budget=BUDGET,
                   settings=settings, settings_hash=protocols.settings_hash({"settings": settings}),
                   protocol_sha=proto.sha256, run_dir=str(out / paper / "seed_5"))


def row(obs, action, reward, discount, next_obs) -> tuple:
    """One transition a batch may hold, comparable across the two buffers."""
    return (np.asarray(obs, np.uint8).tobytes(), tuple(np.round(np.asarray(action, np.float64), 6)),
            round(float(reward), 4), round(float(discount), 6), np.asarray(next_obs, np.uint8).tobytes())


def our_support(replay: Replay) -> list[tuple]:
    """Every transition our replay may draw now, with its n-step reward and discount."""
    lo, hi = replay._candidates()
    if hi <= lo:
        return []
    idx = torch.arange(lo, hi)
    idx = idx[replay._startable(idx)]
    if not len(idx):
        return []
    replay.sample_indices = lambda n: idx
    try:
        b = replay.sample(len(idx))
    finally:
        del replay.sample_indices
    return sorted(row(*x) for x in zip(b.obs.numpy(), b.action.numpy(), b.reward[:, 0].numpy(),
                                       b.discount[:, 0].numpy(), b.next_obs.numpy()))


def our_contents(replay: Replay, gamma: float) -> list[tuple]:
    """Every stored one-step transition, oldest first, as (o, a, r, gamma (1 - terminal), o')."""
    out = []
    for t in range(replay.total - 1):
        if bool(replay.final[t]):
            continue
        o, o2 = replay._stack(torch.tensor([t]))[0], replay._stack(torch.tensor([t + 1]))[0]
        out.append(row(o, replay.action[t], replay.reward[t], gamma * (1.0 - float(replay.terminated[t])), o2))
    return out


class Recorder:
    """The agent, with every training act and update logged in order: ("act", step) and
    ("update", step, the agent's gradient steps after it); at each update, what the replay could
    be sampling (``support()``)."""

    def __init__(self, agent, support) -> None:
        self.agent, self.support, self.log, self.supports = agent, support, [], []

    def act(self, obs, agent_steps, eval_mode):
        if not eval_mode:
            self.log.append(("act", int(agent_steps)))
        return self.agent.act(obs, agent_steps, eval_mode)

    def update(self, sampler, agent_steps):
        self.supports.append(self.support())
        out = self.agent.update(sampler, agent_steps)
        self.log.append(("update", int(agent_steps), int(self.agent.updates)))
        return out

    def __getattr__(self, name):
        return getattr(self.agent, name)


def ours(spec: RunSpec) -> dict:
    trainer, evals = run_recorded(spec, lambda t: Recorder(t.agent, lambda: our_support(t.replay)))
    gamma = RunSettings.of(spec.settings).discount
    return {"log": trainer.agent.log, "supports": trainer.agent.supports, "agent": trainer.agent.agent,
            "contents": our_contents(trainer.replay, gamma), "evals": evals}


class Harness:
    """What every transcription shares: the agent, env factory and replay layout built as our
    trainer builds them, our streams for the draws, our Replay as the batch source."""

    def __init__(self, spec: RunSpec, support) -> None:
        self.spec, self.run, self.seed = spec, RunSettings.of(spec.settings), spec.seed
        fresh = replications.build_trainer(spec)
        fresh.close()
        self.channels = fresh.replay.cfg.obs_shape[0]
        self.env = fresh.make_env(seed_stream(self.seed, "train_env"))
        self.eval_env = fresh.make_env(seed_stream(self.seed, "eval_env"))
        self.sampler = Replay(fresh.replay.cfg, seed_stream(self.seed, "replay"))
        self.action_rng = np.random.default_rng(seed_stream(self.seed, "random_actions"))
        self.agent = Recorder(fresh.agent, support)
        self.episodes, self.evaluations, self.evals = -1, 0, {}

    def reset(self):
        self.episodes += 1
        obs, _ = self.env.reset(seed=seed_stream(self.seed, "train_episode", self.episodes))
        self.sampler.start_episode(obs[-self.channels:])
        return obs

    def store(self, action, reward, next_obs, terminated, truncated):
        self.sampler.add(action, reward, next_obs[-self.channels:], terminated, truncated)

    def uniform(self):
        return self.action_rng.uniform(-1.0, 1.0, self.env.action_space.shape).astype(np.float32)

    def evaluate(self, step: int) -> None:
        eps = run_episodes(self.eval_env, self.agent, self.seed, self.evaluations, self.run.eval_episodes, step)
        self.evals[step * AR] = float(np.mean(eps.returns))
        self.evaluations += 1

    def result(self, contents: list[tuple]) -> dict:
        self.env.close()
        self.eval_env.close()
        return {"log": self.agent.log, "supports": self.agent.supports, "agent": self.agent.agent,
                "contents": contents, "evals": self.evals}


def official_drqv2(spec: RunSpec) -> dict:
    """facebookresearch/drqv2 train.py ``train``; the storage as replay_buffer.py's: an episode of
    time steps (the reset step with a zero action, reward 0, discount 1), handed to the loader
    when it ends, drawn as ``_sample`` draws (idx in 1 .. len - nstep + 1)."""
    run = RunSettings.of(spec.settings)
    n, gamma = run.n_step, run.discount
    episodes, current = [], []

    def support():
        out = []
        for ep in episodes:
            for idx in range(1, len(ep) - 1 - n + 2):
                reward, discount = np.float32(0.0), np.float32(1.0)
                for i in range(n):
                    reward += discount * ep[idx + i][2]
                    discount *= ep[idx + i][3] * gamma
                out.append(row(ep[idx - 1][0], ep[idx][1], reward, discount, ep[idx + n - 1][0]))
        return sorted(out)

    h = Harness(spec, support)
    ar = AR
    train_until, seed_until, every = spec.budget // ar, run.seed_frames // ar, run.eval_every_frames // ar
    obs = h.reset()
    current.append((obs, np.zeros(h.env.action_space.shape, np.float32), np.float32(0.0), np.float32(1.0)))
    last, step = False, 0
    while step < train_until:
        if last:
            obs = h.reset()
            current.append((obs, np.zeros(h.env.action_space.shape, np.float32), np.float32(0.0), np.float32(1.0)))
        if step % every == 0:
            h.evaluate(step)
        action = h.agent.act(obs, step, eval_mode=False)
        if step >= seed_until:
            h.agent.update(h.sampler, step)
        obs, reward, terminated, truncated, _ = h.env.step(action)
        last = terminated or truncated
        current.append((obs, action, np.float32(reward), np.float32(0.0 if terminated else 1.0)))
        h.store(action, reward, obs, terminated, truncated)
        if last:
            episodes.append(current)
            current = []
        step += 1
    contents = [row(ep[i - 1][0], ep[i][1], ep[i][2], gamma * ep[i][3], ep[i][0])
                for ep in episodes + [current] for i in range(1, len(ep))]
    return h.result(contents)


def _ring_loop(spec: RunSpec, evaluate_at_episode_start_only: bool) -> dict:
    """DrQ's and RAD's train.py: one ``num_seed_steps`` (``init_steps``) for the uniform actions
    and the first update, the update before the env step, a ring of (obs, a, r, next_obs,
    done_no_max) drawn up to its write index. DrQ evaluates at an episode's start only (inside
    ``if done``), RAD at the top of every step, before the reset."""
    run = RunSettings.of(spec.settings)
    gamma, ring = run.discount, []
    h = Harness(spec, lambda: sorted(ring))
    seed_steps, freq = run.random_steps, run.eval_every_frames // AR
    max_episode_steps = EPISODE  # dmc2gym: (episode frames + frame_skip - 1) // frame_skip
    done, step, episode_step = True, 0, 0
    while step < spec.budget // AR:
        if not evaluate_at_episode_start_only and step % freq == 0:
            h.evaluate(step)
        if done:
            if evaluate_at_episode_start_only and step % freq == 0:
                h.evaluate(step)
            obs, done, episode_step = h.reset(), False, 0
        action = h.uniform() if step < seed_steps else h.agent.act(obs, step, eval_mode=False)
        if step >= seed_steps:
            h.agent.update(h.sampler, step)
        next_obs, reward, terminated, truncated, _ = h.env.step(action)
        done = terminated or truncated
        done_no_max = 0.0 if episode_step + 1 == max_episode_steps else float(done)
        ring.append(row(obs, action, reward, gamma * (1.0 - done_no_max), next_obs))
        h.store(action, reward, next_obs, terminated, truncated)
        obs = next_obs
        episode_step += 1
        step += 1
    return h.result(list(ring))


def official_drq(spec: RunSpec) -> dict:
    return _ring_loop(spec, evaluate_at_episode_start_only=True)


def official_rad(spec: RunSpec) -> dict:
    return _ring_loop(spec, evaluate_at_episode_start_only=False)


OFFICIAL = {"drqv2": official_drqv2, "drq": official_drq, "rad": official_rad}


def tensors(state) -> list[torch.Tensor]:
    if isinstance(state, torch.Tensor):
        return [state]
    if isinstance(state, dict):
        return [t for k in sorted(state, key=str) for t in tensors(state[k])]
    if isinstance(state, (list, tuple)):
        return [t for v in state for t in tensors(v)]
    return []


def compare(a: dict, b: dict) -> None:
    assert a["log"] == b["log"], "acts and updates differ in number, order or step"
    assert len(a["supports"]) == len(b["supports"])
    for i, (x, y) in enumerate(zip(a["supports"], b["supports"])):
        assert x == y, f"what update {i} may sample differs ({len(x)} transitions against the official {len(y)})"
    assert a["contents"] == b["contents"], "the replay's contents differ"
    pa, pb = tensors(a["agent"].state_dict()), tensors(b["agent"].state_dict())
    assert len(pa) == len(pb) and all(torch.equal(p, q) for p, q in zip(pa, pb)), "the agents differ after the run"
    ours_evals = {k: v for k, v in a["evals"].items() if k < BUDGET}  # ours also evaluates at the budget
    assert sorted(ours_evals) == sorted(b["evals"]), "evaluation points differ"
    for k, v in b["evals"].items():  # eval.csv keeps 6 significant digits
        assert ours_evals[k] == pytest.approx(v, rel=1e-5, abs=1e-4), f"evaluation at {k} frames"


@pytest.mark.parametrize("paper", sorted(CASES))
def test_our_pixel_loop_is_the_official_loop(paper, tmp_path):
    spec = spec_for(paper, tmp_path)
    a, b = ours(spec), OFFICIAL[paper](spec)
    compare(a, b)
    run = RunSettings.of(spec.settings)
    steps = BUDGET // AR
    updates = [e for e in a["log"] if e[0] == "update"]
    first = run.seed_frames // AR
    # the official counts: an update call at every agent step from num_seed_frames // action_repeat
    # (DrQ, RAD: num_seed_steps) on, before that step's env step
    assert [e[1] for e in updates] == list(range(first, steps))
    assert a["log"].index(updates[0]) == a["log"].index(("act", first)) + 1
    if paper == "drqv2":
        # drqv2.py: a gradient step only at agent steps divisible by update_every_steps, the
        # policy acting at every step (uniform below num_expl_steps, inside act)
        assert updates[-1][2] == len([s for s in range(first, steps) if s % 2 == 0])
        assert [e[1] for e in a["log"] if e[0] == "act"] == list(range(steps))
        # the first update sees one ended episode only: 11 three-step starts of its 13 transitions,
        # not the new episode's first transition
        assert len(a["supports"][0]) == EPISODE - 2
        assert sorted(b["evals"]) == [0, 20, 40, 60]
    else:
        assert updates[-1][2] == steps - first
        assert [e[1] for e in a["log"] if e[0] == "act"] == list(range(run.random_steps, steps))
        assert len(a["supports"][0]) == first  # a ring: every stored transition, the newest included
        assert sorted(b["evals"]) == [0, EPISODE * AR, 2 * EPISODE * AR]
    assert sorted(a["evals"]) == sorted(b["evals"]) + [BUDGET]


@pytest.mark.parametrize("paper, delta", [
    ("drqv2", {"run": {"replay_open_episode": True}}),
    ("drqv2", {"run": {"update_order": "after_store"}}),
    ("drq", {"run": {"update_order": "after_store"}}),
    ("rad", {"run": {"random_phase": "le"}}),
], ids=["drqv2_samples_the_open_episode", "drqv2_updates_after_storing", "drq_updates_after_storing",
        "rad_one_more_random_step"])
def test_a_loop_that_is_not_the_official_one_fails(paper, delta, tmp_path):
    spec = spec_for(paper, tmp_path, delta)
    a, b = ours(spec), OFFICIAL[paper](spec)
    with pytest.raises(AssertionError):
        compare(a, b)


@pytest.mark.parametrize("paper", ["drqv2", "drq", "rad"])
def test_every_pixel_run_counts_as_the_official_loop_counts(paper):
    """Where the official loops count in agent steps and we in frames, the two agree for every
    run the protocol resolves: the seed frames, evaluation interval and budget are multiples of
    the action repeat (the official ``Until`` and ``Every`` floor-divide by it; we compare frames);
    DrQ's and RAD's uniform actions and first update share one count (``num_seed_steps``,
    ``init_steps``), so seed_frames = random_steps x action repeat; their evaluations fall at an
    episode's start (DrQ evaluates nowhere else), so the interval is a whole number of episodes."""
    from envs.dmc import episode_agent_steps

    proto = protocols.load_paper(paper)
    for tier in proto.tiers:  # each tier's own runs, and every task of the protocol at the paper tier
        tasks = proto.tasks if tier == "paper" else proto.tiers[tier].tasks
        for arm in proto.tiers[tier].arms:
            for task in tasks:
                s = proto.resolve(tier, arm, task).as_dict()
                run, ar = RunSettings.of(s), int(s["env"].get("action_repeat", 2))
                where = f"{paper}/{tier}/{arm}/{task}"
                assert run.seed_frames % ar == 0 and run.eval_every_frames % ar == 0, where
                assert proto.budget(tier, task) % ar == 0, where
                if paper != "drqv2" and arm != "sac":
                    assert run.seed_frames == run.random_steps * ar, where
                    assert run.eval_every_frames % (episode_agent_steps(task, ar) * ar) == 0, where
