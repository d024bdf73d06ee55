"""Parallel data collection for the CARLA study (Wattanawong & Mo 2022,
docs/references/droq.md#carla-protocol): ``a`` collector processes, one learner.

The study (ja5087/sac_carla_exploration, PARL/xparl ``ParallelEnv``) stepped ``a`` envs per
collection round and then ran ``for _ in range(utd): agent.learn(...)``, so "UTD 1" with a = 3
meant one update per three transitions. :class:`ParallelCollectorTrainer` keeps that unit: one
``step()`` is one round of ``a`` transitions followed by ``utd_at(env_steps, schedule)`` calls of
``agent.update``. Give the agent its own ``utd = 1`` (one critic and one actor step per call, as
PARL's ``learn``); the trainer refuses a schedule above 1 on an agent that multiplies again.

Collectors are real processes (spawn context), each with its own env and a copy of the policy,
refreshed by a broadcast of the learner's weights every ``broadcast_every`` rounds; until the first
broadcast (the end of warm-up) they act uniformly at random, as the study did below 1000
transitions. Transport is two kinds of queue: one bounded data queue (its size bounds how far
collectors run ahead of the learner, hence the policy lag) and one weights queue per collector.

Guarantees, each with a test in tests/harness/test_collectors.py:
- every transition is delivered exactly once: per-collector sequence numbers, checked on arrival
  (:class:`SequenceChecker` raises on a gap or a duplicate);
- clean shutdown: collectors are daemonic, ignore Ctrl-C (the learner decides), exit when the
  shutdown event is set or their parent pid changes (learner killed), and ``close()`` joins them
  with a timeout, then terminates and kills; ``step()`` closes them before re-raising any error;
- a crash inside a collector surfaces in the learner as :class:`CollectorError` carrying the
  collector's traceback text; a collector that dies without a word is reported by exit code.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import pickle
import queue
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from harness.evaluation import run_episodes
from harness.seeding import seed_stream
from harness.trainer import Trainer
from harness.utd import collection_updates, utd_at, validate_schedule  # noqa: F401  (utd_at: tests' name)

# torch, the replay and the off-policy helpers are imported where the learner uses them: a
# spawned collector imports this module, and should load only what its env and policy need.

# ---------------------------------------------------------------------------------------------
# Messages and checks.


class CollectorError(RuntimeError):
    """A collector failed, died, stalled, or delivered out of sequence."""


@dataclass(frozen=True)
class Transition:
    """One env step as a collector saw it. ``first`` marks ``obs`` as a reset observation."""

    collector: int
    seq: int
    first: bool
    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    policy_version: int  # broadcast number of the weights that chose the action; -1: random


class SequenceChecker:
    """Exactly-once delivery: collector ``i`` must deliver seq 0, 1, 2, ... with no gap or repeat."""

    def __init__(self, num_collectors: int) -> None:
        self.expected = [0] * num_collectors

    def check(self, collector: int, seq: int) -> None:
        want = self.expected[collector]
        if seq != want:
            kind = "duplicate" if seq < want else "gap"
            raise CollectorError(f"collector {collector}: {kind} in transitions (got seq {seq}, expected {want})")
        self.expected[collector] = want + 1


class Policy(Protocol):
    """What a collector needs of its policy copy (any ``agents.types.Agent`` fits)."""

    def act(self, obs: np.ndarray, agent_steps: int, eval_mode: bool) -> np.ndarray: ...

    def load_state_dict(self, state: dict) -> None: ...


def _pack(state: dict) -> bytes:
    """A snapshot as bytes, pickled once for all collectors. Tensors put on a multiprocessing
    queue as they are would be moved to shared memory and keep aliasing the learner's live
    parameters; plain pickle copies them."""
    return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)


def _unpack(blob: bytes) -> dict:
    return pickle.loads(blob)  # noqa: S301 (bytes from our own learner process)


# ---------------------------------------------------------------------------------------------
# The collector process.


def _put(q: Any, item: Any, shutdown: Any, parent_pid: int, poll_s: float) -> bool:
    """Blocking put that still notices a shutdown or an orphaned collector."""
    while not shutdown.is_set() and os.getppid() == parent_pid:
        try:
            q.put(item, timeout=poll_s)
            return True
        except queue.Full:
            continue
    return False


def _collector_main(cid: int, make_env: Callable[[int], Any], make_policy: Callable[[int], Policy],
                    seed: int, generation: int, data_q: Any, weights_q: Any, err_q: Any,
                    shutdown: Any, parent_pid: int, poll_s: float) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the learner's to handle
    data_q.cancel_join_thread()  # never hang at exit on transitions nobody will read
    try:
        env = make_env(seed_stream(seed, "collector_env", generation, cid))
        policy = make_policy(cid)
        if "torch" in sys.modules:  # one thread per collector: the a collectors share the cores
            sys.modules["torch"].set_num_threads(1)
        rng = np.random.default_rng(seed_stream(seed, "collector_random_actions", generation, cid))
        version, agent_steps, episode, seq = -1, 0, 0, 0
        obs, _ = env.reset(seed=seed_stream(seed, "collector_episode", generation, cid, episode))
        first = True
        while not shutdown.is_set() and os.getppid() == parent_pid:
            latest = None
            while True:  # only the newest broadcast matters
                try:
                    latest = weights_q.get_nowait()
                except queue.Empty:
                    break
            if latest is not None:
                version, agent_steps, blob = latest
                policy.load_state_dict(_unpack(blob))
            if version < 0:
                action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            else:
                action = np.asarray(policy.act(obs, agent_steps, eval_mode=False), dtype=np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            item = Transition(cid, seq, first, np.asarray(obs), action, float(reward), np.asarray(next_obs),
                              bool(terminated), bool(truncated), version)
            if not _put(data_q, item, shutdown, parent_pid, poll_s):
                break
            seq += 1
            if terminated or truncated:
                episode += 1
                obs, _ = env.reset(seed=seed_stream(seed, "collector_episode", generation, cid, episode))
                first = True
            else:
                obs, first = next_obs, False
        env.close()
    except BaseException:  # noqa: BLE001 (every failure must reach the learner)
        err_q.put((cid, traceback.format_exc()[-20_000:]))
        err_q.close()
        err_q.join_thread()  # flush the traceback before the process exits
        raise SystemExit(1) from None


# ---------------------------------------------------------------------------------------------
# The pool, seen from the learner.


class CollectorPool:
    """``num_collectors`` spawned processes and their queues."""

    def __init__(self, num_collectors: int, make_env: Callable[[int], Any], make_policy: Callable[[int], Policy],
                 seed: int, generation: int = 0, queue_per_collector: int = 4, poll_s: float = 0.05,
                 stall_timeout_s: float = 120.0, join_timeout_s: float = 5.0) -> None:
        ctx = mp.get_context("spawn")
        self.num_collectors = num_collectors
        self.poll_s, self.stall_timeout_s, self.join_timeout_s = poll_s, stall_timeout_s, join_timeout_s
        self.data_q = ctx.Queue(maxsize=num_collectors * queue_per_collector)
        self.err_q = ctx.Queue()
        self.weights_qs = [ctx.Queue() for _ in range(num_collectors)]
        for q in self.weights_qs:
            q.cancel_join_thread()  # a dead collector must not hang the learner's exit
        self.shutdown = ctx.Event()
        self.procs = [
            ctx.Process(target=_collector_main, name=f"collector-{cid}", daemon=True,
                        args=(cid, make_env, make_policy, seed, generation, self.data_q, self.weights_qs[cid],
                              self.err_q, self.shutdown, os.getpid(), poll_s))
            for cid in range(num_collectors)
        ]
        for p in self.procs:
            p.start()
        self.closed = False
        self._last_arrival = time.monotonic()

    def _raise_if_failed(self) -> None:
        try:
            cid, tb = self.err_q.get_nowait()
        except queue.Empty:
            return
        raise CollectorError(f"collector {cid} failed; its traceback:\n{tb}")

    def recv(self) -> Transition:
        """The next transition from any collector; raises CollectorError on a failure."""
        while True:
            if not self.err_q.empty():
                self._raise_if_failed()
            try:
                item = self.data_q.get(timeout=self.poll_s)
                self._last_arrival = time.monotonic()
                return item
            except queue.Empty:
                pass
            for cid, p in enumerate(self.procs):
                if p.exitcode is not None:
                    try:  # give a dying collector's traceback a moment to arrive
                        cid, tb = self.err_q.get(timeout=1.0)
                        raise CollectorError(f"collector {cid} failed; its traceback:\n{tb}")
                    except queue.Empty:
                        raise CollectorError(f"collector {cid} exited with code {p.exitcode} "
                                             "and no traceback (killed?)") from None
            if time.monotonic() - self._last_arrival > self.stall_timeout_s:
                raise CollectorError(f"no transition from any collector in {self.stall_timeout_s:g} s")

    def broadcast(self, state: dict, version: int, agent_steps: int) -> None:
        blob = _pack(state)
        for q in self.weights_qs:
            q.put((version, agent_steps, blob))

    def close(self) -> None:
        """Stop every collector: signal, drain (so none blocks on a full queue), join with a
        timeout, then terminate and kill what is left. Safe to call twice."""
        if self.closed:
            return
        self.closed = True
        self.shutdown.set()
        deadline = time.monotonic() + self.join_timeout_s
        for p in self.procs:
            while p.is_alive() and time.monotonic() < deadline:
                try:
                    while True:
                        self.data_q.get_nowait()
                except (queue.Empty, OSError, EOFError):
                    pass
                p.join(timeout=0.05)
        for p in self.procs:
            if p.is_alive():
                p.terminate()
                p.join(timeout=1.0)
            if p.is_alive():
                p.kill()
                p.join(timeout=1.0)
        for q in (self.data_q, self.err_q, *self.weights_qs):
            q.cancel_join_thread()
            q.close()
        for p in self.procs:
            if p.exitcode is not None:
                p.close()


# ---------------------------------------------------------------------------------------------
# Replay: one shard of agents.replay.Replay per collector, so episodes never interleave.


class ShardedReplay:
    """``a`` episode-ordered replays behind one Sampler. A batch draws each transition from a
    shard with probability proportional to the shard's size: uniform over all transitions, as
    the study's single ReplayMemory was, while keeping n-step and episode bookkeeping per shard."""

    def __init__(self, cfg: Any, num_shards: int, seed: int, device: str = "cpu") -> None:
        import torch

        from agents.replay import Replay, ReplayConfig

        per = math.ceil(cfg.capacity / num_shards)
        shard_cfg = ReplayConfig(**{**cfg.__dict__, "capacity": per})
        self.shards = [Replay(shard_cfg, seed_stream(seed, "replay_shard", i), device) for i in range(num_shards)]
        self.generator = torch.Generator().manual_seed(seed_stream(seed, "replay_shard_choice"))

    def __len__(self) -> int:
        return sum(len(s) for s in self.shards)

    def add(self, t: Transition) -> None:
        shard = self.shards[t.collector]
        if t.first:
            shard.start_episode(t.obs)
        shard.add(t.action, t.reward, t.next_obs, t.terminated, t.truncated)

    def sample(self, batch_size: int) -> Any:
        import torch

        from agents.types import Batch

        margin = self.shards[0].cfg.n_step + self.shards[0].cfg.frame_stack
        sizes = torch.tensor([max(len(s) - margin, 0) for s in self.shards], dtype=torch.float64)
        if sizes.sum() <= 0:
            raise ValueError(f"replay holds too few transitions to sample ({len(self)} slots)")
        picks = torch.multinomial(sizes, batch_size, replacement=True, generator=self.generator)
        counts = torch.bincount(picks, minlength=len(self.shards)).tolist()
        parts = [s.sample(n) for s, n in zip(self.shards, counts) if n]
        if len(parts) == 1:
            return parts[0]
        return Batch(*(torch.cat([getattr(p, f) for p in parts]) for f in ("obs", "action", "reward",
                                                                            "discount", "next_obs")))

    def close_episodes(self) -> None:
        for s in self.shards:
            s.close_episode()

    def state_dict(self) -> dict:
        return {"shards": [s.state_dict() for s in self.shards], "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        for s, st in zip(self.shards, state["shards"]):
            s.load_state_dict(st)
        self.generator.set_state(state["generator"])


# ---------------------------------------------------------------------------------------------
# The trainer.


@dataclass(frozen=True)
class CollectorConfig:
    """The collection side of the study's CARLA protocol (docs/references/droq.md#carla-protocol)."""

    num_collectors: int = 3
    """a, parallel collector processes (the study ran 3, and 1 for the ``_a1`` runs)."""
    utd_schedule: tuple[tuple[int, int], ...] = ((0, 1),)
    """((env_steps_from, utd), ...): agent.update calls per collection round of a transitions."""
    warmup_steps: int = 1000
    """Transitions collected with uniform random actions before updates start (WARMUP_STEPS)."""
    replay_capacity: int = 10_000
    """Transitions kept, over all collectors (MEMORY_SIZE 1e4)."""
    broadcast_every: int = 1
    """Rounds between weight broadcasts once warm-up is over (1: every round, the closest to the
    study, whose actions always came from the learner's current policy)."""
    queue_per_collector: int = 4
    """Data-queue slots per collector: how many transitions a collector may run ahead."""
    eval_episodes: int = 3
    """Evaluation episodes (EVAL_EPISODES = 3)."""
    discount: float = 0.99
    """gamma, folded into Batch.discount by the replay."""
    stall_timeout_s: float = 120.0
    """Seconds without any transition before the learner gives up (start-up included)."""
    join_timeout_s: float = 5.0
    """Seconds close() waits for collectors to exit before terminating them."""

    def validate(self) -> "CollectorConfig":
        if self.num_collectors < 1:
            raise ValueError(f"num_collectors must be >= 1, got {self.num_collectors}")
        validate_schedule(self.utd_schedule)
        if self.broadcast_every < 1 or self.queue_per_collector < 1:
            raise ValueError("broadcast_every and queue_per_collector must be >= 1")
        if self.warmup_steps < 1:
            raise ValueError("warmup_steps must be >= 1 (the replay must hold data before updates)")
        return self


class ParallelCollectorTrainer(Trainer):
    """The Trainer (harness/trainer.py) for parallel collection: a learner agent, a sharded
    replay and ``a`` collector processes. ``make_env(seed)`` and ``make_policy(collector_id)``
    must be picklable (module-level functions or functools.partial of them): they run in the
    collectors. ``policy_state(agent)`` is what gets broadcast; ``make_policy``'s object must
    accept it in ``load_state_dict``."""

    def __init__(self, agent: Any, make_env: Callable[[int], Any], make_policy: Callable[[int], Policy],
                 cfg: CollectorConfig, seed: int, policy_state: Callable[[Any], dict] | None = None,
                 replay_device: str = "cpu") -> None:
        self.cfg = cfg.validate()
        self.agent, self.make_env, self.make_policy, self.seed = agent, make_env, make_policy, seed
        self.policy_state = policy_state or (lambda a: a.state_dict())
        agent_utd = getattr(getattr(agent, "cfg", None), "utd", 1)
        if agent_utd > 1 and any(u > 1 for _, u in cfg.utd_schedule):
            raise ValueError(f"the agent already takes utd={agent_utd} gradient steps per update() call; "
                             "with a trainer UTD schedule above 1 that would multiply: set the agent's utd to 1")
        from agents.replay import ReplayConfig

        self._eval_env = make_env(seed_stream(seed, "eval_env"))
        self.action_repeat = int(getattr(self._eval_env, "action_repeat", 1))
        obs_shape = tuple(self._eval_env.observation_space.shape)
        action_dim = int(np.prod(self._eval_env.action_space.shape))
        self.replay = ShardedReplay(ReplayConfig(capacity=cfg.replay_capacity, obs_shape=obs_shape,
                                                 action_dim=action_dim, discount=cfg.discount),
                                    cfg.num_collectors, seed_stream(seed, "replay"), replay_device)
        self.env_steps = self.agent_steps = self.updates = 0
        self.rounds = self.broadcasts = self.episodes = self.evaluations = 0
        self.generation = 0
        self.pool: CollectorPool | None = None
        self.checker = SequenceChecker(cfg.num_collectors)
        self.delivered = [0] * cfg.num_collectors
        self._returns = [0.0] * cfg.num_collectors
        self._lag_sum = 0.0
        self._need_broadcast = False
        self.cost = {"collect_s": 0.0, "update_s": 0.0, "broadcast_s": 0.0, "eval_s": 0.0}

    # -- assembly --------------------------------------------------------------------------------

    @staticmethod
    def utd_schedule(parts: Any) -> tuple[tuple[int, int], ...]:
        """The trainer's UTD: ``run.utd_schedule``, else the agent table's ``utd`` from the start
        (``agent.update`` calls per round of ``a`` transitions)."""
        return parts.utd_schedule or ((0, int(parts.spec.settings["agent"].get("utd", 1))),)

    @classmethod
    def collector_config(cls, parts: Any) -> CollectorConfig:
        """The run table's collection settings, with the trainer's UTD schedule."""
        run = parts.run
        return CollectorConfig(num_collectors=run.num_collectors, utd_schedule=cls.utd_schedule(parts),
                               warmup_steps=run.seed_frames, replay_capacity=run.replay_size,
                               eval_episodes=run.eval_episodes, discount=run.discount).validate()

    @classmethod
    def collector_policy(cls, parts: Any) -> tuple[Callable[[int], Policy], Callable[[Any], dict] | None]:
        """``(make_policy(collector), policy_state(agent))`` for the collectors (a paper's subclass)."""
        raise NotImplementedError

    @classmethod
    def assemble(cls, parts: Any) -> "ParallelCollectorTrainer":
        agent = parts.agent()
        make_policy, policy_state = cls.collector_policy(parts)
        return cls(agent, parts.make_env, make_policy, cls.collector_config(parts), parts.spec.seed,
                   policy_state=policy_state, replay_device=parts.replay_device)

    @classmethod
    def plan(cls, parts: Any) -> dict[str, Any]:
        """Updates: a round of the ``a`` collectors ends at env steps a, 2a, ..., up to the first at
        or past the budget, and takes the utd in force there (from the warm-up on); the replay's
        memory once full; the networks'."""
        from agents.replay import ReplayConfig, replay_bytes

        run, dims = parts.run, parts.plan_dims
        updates = collection_updates(parts.spec.budget, run.seed_frames, run.num_collectors, cls.utd_schedule(parts))
        out = {"updates": updates, "replay_bytes": replay_bytes(ReplayConfig(
            capacity=run.replay_size, obs_shape=dims.obs_shape, action_dim=dims.action_dim))}
        network = parts.network_bytes(dims)
        if network is not None:
            out["network_bytes"] = network
        return out

    # -- collection ----------------------------------------------------------------------------

    def _start(self) -> None:
        self.pool = CollectorPool(self.cfg.num_collectors, self.make_env, self.make_policy, self.seed,
                                  self.generation, self.cfg.queue_per_collector,
                                  stall_timeout_s=self.cfg.stall_timeout_s, join_timeout_s=self.cfg.join_timeout_s)
        self.checker = SequenceChecker(self.cfg.num_collectors)
        self._need_broadcast = self.agent_steps >= self.cfg.warmup_steps

    def _broadcast(self) -> None:
        t0 = time.perf_counter()
        self.broadcasts += 1
        self.pool.broadcast(self.policy_state(self.agent), self.broadcasts, self.agent_steps)
        self.cost["broadcast_s"] += time.perf_counter() - t0

    def step(self) -> dict[str, float]:
        """One round: a transitions in (any collectors), then utd_at(env_steps) updates."""
        try:
            return self._step()
        except BaseException:
            self._stop_collectors()
            raise

    def _step(self) -> dict[str, float]:
        if self.pool is None:
            self._start()
        if self._need_broadcast:
            self._need_broadcast = False
            self._broadcast()
        t0 = time.perf_counter()
        finished: list[float] = []
        for _ in range(self.cfg.num_collectors):
            t = self.pool.recv()
            self.checker.check(t.collector, t.seq)
            self.replay.add(t)
            self.delivered[t.collector] += 1
            self.agent_steps += 1
            self.env_steps += self.action_repeat
            self._lag_sum += (self.broadcasts - t.policy_version) if t.policy_version >= 0 else 0.0
            self._returns[t.collector] += t.reward
            if t.terminated or t.truncated:
                finished.append(self._returns[t.collector])
                self._returns[t.collector] = 0.0
                self.episodes += 1
        t1 = time.perf_counter()
        self.cost["collect_s"] += t1 - t0
        self.rounds += 1
        metrics: dict[str, float] = {}
        if self.agent_steps >= self.cfg.warmup_steps:
            utd = utd_at(self.env_steps, self.cfg.utd_schedule)
            from harness.offpolicy import check_finite

            for _ in range(utd):
                metrics = self.agent.update(self.replay, self.agent_steps)
                check_finite(metrics)
            self.updates = int(getattr(self.agent, "updates", self.updates + utd))
            self.cost["update_s"] += time.perf_counter() - t1
            metrics = {**metrics, "utd": float(utd)}
            if self.broadcasts == 0 or self.rounds % self.cfg.broadcast_every == 0:
                self._broadcast()
        if finished:
            metrics["episode_return"] = float(np.mean(finished))
        return metrics

    # -- evaluation ----------------------------------------------------------------------------

    def evaluate(self) -> dict[str, float]:
        """The deterministic policy for eval_episodes episodes on the learner's own env, seeded
        by the evaluation index: no training stream moves. Collectors keep running meanwhile
        (they block once the data queue is full)."""
        t0 = time.perf_counter()
        episodes = run_episodes(self._eval_env, self.agent, self.seed, self.evaluations, self.cfg.eval_episodes,
                                self.agent_steps)
        self.evaluations += 1
        self.cost["eval_s"] += time.perf_counter() - t0
        return {**episodes.summary(), "length_mean": float(np.mean(episodes.lengths))}

    def cost_summary(self) -> dict[str, float]:
        """Where the wall time went: waiting for collectors vs updating vs broadcasting."""
        c = self.cost
        return {**c, "updates_per_s": self.updates / c["update_s"] if c["update_s"] else 0.0,
                "env_steps_per_s_collect": self.env_steps / c["collect_s"] if c["collect_s"] else 0.0,
                "policy_lag_mean": self._lag_sum / self.agent_steps if self.agent_steps else 0.0}

    # -- checkpoints ---------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Agent, replay, counters and cost. Collector envs are not state: a resume starts a new
        generation of collectors (fresh episodes, new seeds) and cuts the open episodes."""
        return {
            "agent": self.agent.state_dict(), "replay": self.replay.state_dict(),
            "counters": {"env_steps": self.env_steps, "agent_steps": self.agent_steps, "updates": self.updates,
                         "rounds": self.rounds, "broadcasts": self.broadcasts, "episodes": self.episodes,
                         "evaluations": self.evaluations, "generation": self.generation},
            "delivered": list(self.delivered), "cost": dict(self.cost), "lag_sum": self._lag_sum,
        }

    def load_state_dict(self, s: dict) -> None:
        self.agent.load_state_dict(s["agent"])
        self.replay.load_state_dict(s["replay"])
        for k, v in s["counters"].items():
            setattr(self, k, int(v))
        self.delivered, self.cost, self._lag_sum = list(s["delivered"]), dict(s["cost"]), float(s["lag_sum"])
        self.replay.close_episodes()
        self._returns = [0.0] * self.cfg.num_collectors
        self._stop_collectors()
        self.generation += 1

    @property
    def at_episode_boundary(self) -> bool:
        """Always: a checkpoint cuts the collectors' open episodes, which bootstrap (truncation)."""
        return True

    def _stop_collectors(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool = None

    def close(self) -> None:
        self._stop_collectors()
        self._eval_env.close()

    def __del__(self) -> None:  # a trainer dropped without close() must not leave processes
        pool = getattr(self, "pool", None)
        if pool is not None:
            try:
                pool.close()
            except Exception:  # noqa: BLE001 (interpreter shutdown may have torn queues down)
                pass

