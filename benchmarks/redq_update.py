"""Seconds per REDQ gradient update: the batched ensemble against its variants, SAC, the official
structure and the official update itself.

Every learner samples from a replay of 10,000 random transitions (ours from :class:`Replay`, the
official one from its own buffer), so the figures include the batch draw as a real update does:

* ``redq``: :class:`agents.sac.SACAgent` with N=10, M=2, G=20 (one policy update per 20 critic
  updates, as in REDQ), the ten critics stacked on a leading axis, with the kernel picks a run
  makes (``harness.kernels``, measured afresh per shape in each child: ``kernel_picks``); the
  update the tiers run. Its variants and ``sac`` have the picks too.
* ``redq_1thread``, ``redq_foreach_adam``, ``redq_compiled``, ``redq_bmm_head``: the same on one
  thread, with foreach Adam instead of fused, with its ensembles under ``torch.compile``, with the
  critics' one-output layer's gradient as autograd forms it (the ``critic_head`` pick's default).
* ``sac``: the same agent with N=2, G=1 (a policy update after every critic update).
* ``redq_bf16`` / ``sac_bf16``: the same two under bf16 autocast (``autocast_bf16``: the matmuls
  in bf16 on AMX, everything else fp32); not the papers' arithmetic, so not the goal's figure.
* ``reference``: REDQ written the way ``watchernyu/REDQ`` ``redq_sac.py`` is structured: N separate
  critic ``nn.Module`` s, N Adam optimizers, Python loops over members.
* ``official``: watchernyu/REDQ's ``REDQSACAgent.train`` itself (``benchmarks.official``), where
  ``REDQ_OFFICIAL`` names a checkout: the anchor of the speed goal.

Figures are "seconds per gradient update" (one critic update, the policy update amortized over G)
and "env steps per hour" at G=20 counting updates only. On a CPU each ISA (the machine's own and
the AVX2 cap) and allocator runs in its own child process (``benchmarks.isa``); within one the
variants run in interleaved rounds, and the report gives the fastest and the median round (wall
clock) and the fastest round's process CPU time per update. Then the roofline
(``benchmarks.roofline``: FLOPs per update against the update's own matmul shapes alone, timed
once more after every round for ``by_round``, with ``near_empty``'s time in each round for the
eager limit) and the profiler's top rows.
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import replace
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.replay import Replay, ReplayConfig
from agents.sac import Actor, SACAgent, SACConfig, actor_loss, critic_loss, target_q, temperature_loss
from benchmarks import isa, official, roofline
from harness import kernels

CONFIGS = {"redq": SACConfig(num_critics=10, num_min=2, utd=20, policy_loss="mean"), "sac": SACConfig()}
"""REDQ (N=10, M=2, G=20) and SAC (N=2, G=1): the two of ours every variant is one of."""

SHAPES = {"hopper": (11, 3), "humanoid": (348, 17)}
"""Observation and action sizes: Hopper-v5, and Humanoid-v5's full 348-dim observation (the
issue's size; MBPO's truncated Humanoid is 45-dim)."""


def mlp(in_dim: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))


class LoopREDQ:
    """REDQ in the official code's structure: one module and one optimizer per critic."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig) -> None:
        self.cfg = cfg
        self.gen = torch.Generator().manual_seed(0)
        self.actor = Actor(obs_dim, action_dim, cfg.hidden, cfg.depth, cfg.log_std_bounds)
        self.critics = [mlp(obs_dim + action_dim, cfg.hidden) for _ in range(cfg.num_critics)]
        self.targets = [mlp(obs_dim + action_dim, cfg.hidden) for _ in range(cfg.num_critics)]
        for target, critic in zip(self.targets, self.critics):
            target.load_state_dict(critic.state_dict())
        self.critic_opts = [torch.optim.Adam(c.parameters(), lr=cfg.lr) for c in self.critics]
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr)

    def update(self, sampler, agent_steps: int) -> dict:
        cfg = self.cfg
        for g in range(cfg.utd):
            b = sampler.sample(cfg.batch_size)
            alpha = self.log_alpha.detach().exp()
            with torch.no_grad():
                subset = torch.randperm(cfg.num_critics, generator=self.gen)[: cfg.num_min].tolist()
                a2, logp2 = self.actor.sample(b.next_obs, self.gen)
                x2 = torch.cat([b.next_obs, a2], 1)
                next_q = torch.stack([self.targets[i](x2) for i in subset])
                y = target_q(b.reward, b.discount, next_q, logp2, alpha)
            x = torch.cat([b.obs, b.action], 1)
            q = torch.stack([c(x) for c in self.critics])
            loss = critic_loss(q, y)
            for opt in self.critic_opts:
                opt.zero_grad()
            loss.backward()
            for opt in self.critic_opts:
                opt.step()
            with torch.no_grad():
                for target, critic in zip(self.targets, self.critics):
                    for pt, p in zip(target.parameters(), critic.parameters()):
                        pt.data.copy_(cfg.polyak * pt.data + (1 - cfg.polyak) * p.data)
            if g == cfg.utd - 1:
                a, logp = self.actor.sample(b.obs, self.gen)
                xa = torch.cat([b.obs, a], 1)
                q_pi = torch.stack([c(xa) for c in self.critics])
                pi_loss = actor_loss(q_pi, logp, alpha, cfg.policy_loss)
                self.actor_opt.zero_grad()
                pi_loss.backward(inputs=list(self.actor.parameters()))
                self.actor_opt.step()
                alpha_loss = temperature_loss(self.log_alpha, logp, -1.0)
                self.alpha_opt.zero_grad()
                alpha_loss.backward()
                self.alpha_opt.step()
        return {}


def filled_replay(obs_dim: int, action_dim: int, n: int = 10_000) -> Replay:
    """Our replay holding ``n`` random transitions, as the official agent's holds its own."""
    rng = np.random.default_rng(0)
    r = Replay(ReplayConfig(capacity=n + 10, obs_shape=(obs_dim,), action_dim=action_dim), seed=0)
    r.start_episode(rng.normal(size=obs_dim).astype(np.float32))
    for _ in range(n):
        r.add(rng.uniform(-1, 1, action_dim).astype(np.float32), float(rng.normal()),
              rng.normal(size=obs_dim).astype(np.float32), False, False)
    return r


def _time_round(learner, sampler, utd: int, min_updates: int, threads: int | None = None) -> tuple[float, float]:
    """Wall and process-CPU seconds per gradient update over at least ``min_updates`` updates."""
    own = torch.get_num_threads()
    torch.set_num_threads(threads or own)
    calls = max(1, -(-min_updates // utd))
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(calls):
        learner.update(sampler, 0)
    n = calls * utd
    torch.set_num_threads(own)
    return (time.perf_counter() - wall) / n, (time.process_time() - cpu) / n


def kernel_picks(cfg: SACConfig, obs_dim: int, action_dim: int) -> dict[str, Any]:
    """The kernel picks a run of ``cfg`` would make in this process (``harness.kernels``), measured afresh."""
    return {c.name: kernels.measure(c) for c in SACAgent(obs_dim, action_dim, cfg, seed=0).kernel_choices()}


def learners(obs_dim: int, action_dim: int, quick: bool, glibc: bool,
             picks: dict[str, dict[str, str]]) -> dict[str, tuple[Any, int, int | None]]:
    """Name -> (learner, its G, torch threads or None for the process's own). ``redq`` is the
    update the tiers run; ``redq_1thread``, ``redq_foreach_adam``, ``redq_compiled`` (its
    ensembles under ``torch.compile``; not under ``quick``) and ``redq_bmm_head`` change one thing each; ``official`` is
    watchernyu/REDQ's where ``REDQ_OFFICIAL`` names a checkout. Under glibc's allocator only
    ``redq`` and ``official``. ``picks``: each of CONFIGS' kernel picks, what its runs would make."""
    redq_cfg, sac_cfg = CONFIGS["redq"], CONFIGS["sac"]

    def ours(which: str = "redq") -> SACAgent:
        agent = SACAgent(obs_dim, action_dim, CONFIGS[which], seed=0)
        agent.use_kernels(picks[which])
        return agent

    out: dict[str, tuple[Any, int, int | None]] = {"redq": (ours(), 20, None)}
    if official.where(official.REDQ_ENV):  # next to ours in every round
        out["official"] = (official.REDQOfficial(official.where(official.REDQ_ENV), obs_dim, action_dim), 20, None)
    if not glibc:
        out["redq_1thread"] = (ours(), 20, 1)
        foreach = ours()
        for name in ("actor_opt", "critic_opt"):
            opt = getattr(foreach, name)
            setattr(foreach, name, torch.optim.Adam(opt.param_groups[0]["params"], lr=redq_cfg.lr, foreach=True))
        out["redq_foreach_adam"] = (foreach, 20, None)
        if not quick and isa.can_compile():
            compiled = ours()
            compiled.critic, compiled.critic_target = torch.compile(compiled.critic), torch.compile(compiled.critic_target)
            out["redq_compiled"] = (compiled, 20, None)
        bmm_head = ours()
        bmm_head.use_kernels({"critic_head": "bmm"})
        out["redq_bmm_head"] = (bmm_head, 20, None)
        out["sac"] = (ours("sac"), 1, None)
        if isa.has_bf16():
            out["redq_bf16"] = (SACAgent(obs_dim, action_dim, replace(redq_cfg, autocast_bf16=True), seed=0), 20, None)
            out["sac_bf16"] = (SACAgent(obs_dim, action_dim, replace(sac_cfg, autocast_bf16=True), seed=0), 1, None)
        out["reference"] = (LoopREDQ(obs_dim, action_dim, redq_cfg), 20, None)
    return out


def near_empty(obs_dim: int, action_dim: int, picks: dict[str, str]) -> SACAgent:
    """Ours with 8 hidden units and a batch of 8: the same op sequence as ``redq`` (the bench
    checks it with ``roofline.op_count``) on tensors a thousandth the size, so its time per
    gradient update is the ops' fixed cost (``roofline``'s eager limit)."""
    agent = SACAgent(obs_dim, action_dim, replace(CONFIGS["redq"], hidden=8, batch_size=8), seed=0)
    agent.use_kernels(picks)
    return agent


def gemms(obs_dim: int, action_dim: int) -> tuple[tuple[int, ...], ...]:
    """The update's matmuls (the ten critics batched, the actor) and the square sgemm peak."""
    return ((10, 256, obs_dim + action_dim, 256), (10, 256, 256, 256), (256, obs_dim, 256), (256, 256, 256),
            (2048, 2048, 2048))


def measure(rounds: int = 7, min_updates: int = 40, quick: bool = False, progress=None) -> dict:
    """Interleaved timing of every learner on both shapes in this process (its ISA and allocator
    as set); under the tuned allocator also the roofline and the profile's top rows."""
    glibc = os.environ.get(isa.ALLOCATOR) == "glibc"
    results: dict = {"threads": torch.get_num_threads(), "batch_size": 256, "N": 10, "M": 2, "G": 20,
                     "rounds": rounds, "min_updates": min_updates, "sampler": "replay", "shapes": {},
                     "kernel_picks": {}}  # "shape/config/choice": the pick, where isa.summary compares them by ISA
    for shape, (obs_dim, action_dim) in SHAPES.items():
        replay = filled_replay(obs_dim, action_dim)
        measured = {which: kernel_picks(cfg, obs_dim, action_dim) for which, cfg in CONFIGS.items()}
        picks = {k: {name: p.option for name, p in m.items()} for k, m in measured.items()}
        learning = learners(obs_dim, action_dim, quick, glibc, picks)
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in learning}
        for name, (learner, utd, threads) in learning.items():  # warm-up (and compilation)
            wall, _ = _time_round(learner, replay, utd, utd, threads)
            if progress is not None:
                progress(f"{shape} {name} warm-up", {"s": round(wall * utd, 3)})
        rates: list[tuple[list[dict], list[dict]]] = []  # the matmul shapes alone, after each round
        fixed: list[float] = []  # and the op sequence's fixed cost (``near_empty``)
        empty = None if glibc else near_empty(obs_dim, action_dim, picks["redq"])
        if empty is not None:
            _time_round(empty, replay, 20, 20)
        for r in range(rounds):
            for name, (learner, utd, threads) in learning.items():
                times[name].append(_time_round(learner, replay, utd, min_updates, threads))
                if progress is not None:
                    progress(f"{shape} {name} round {r + 1}/{rounds}",
                             {"s_per_update": round(times[name][-1][0], 5), "cpu_s_per_update": round(times[name][-1][1], 5)})
            if empty is not None:
                rates.append(([], roofline.gemm_rates(gemms(obs_dim, action_dim), repeats=1 if quick else 2)))
                fixed.append(_time_round(empty, replay, 20, min_updates)[0])
        row: dict[str, Any] = {}
        for name, ts in times.items():
            wall, cpu = [t[0] for t in ts], [t[1] for t in ts]
            row[name] = {"s_per_update_min": min(wall), "s_per_update_median": statistics.median(wall),
                         "cpu_s_per_update_min": min(cpu), "env_steps_per_hour_G20_min": 3600.0 / (20 * min(wall))}
        best = lambda name: row[name]["s_per_update_min"]  # noqa: E731
        if "official" in row:
            row["official_over_redq_min"] = best("official") / best("redq")
            row["official_over_redq_rounds"] = isa.paired_ratio([t[0] for t in times["official"]],
                                                                [t[0] for t in times["redq"]])
        else:
            row.update(official.missing(official.REDQ_ENV, "watchernyu/REDQ"))
        if not glibc:
            row["redq_over_sac_min"] = best("redq") / best("sac")
            if "redq_bf16" in row:
                row["redq_bf16_over_sac_bf16_min"] = best("redq_bf16") / best("sac_bf16")
            else:
                row["bf16"] = isa.NO_BF16
            row["reference_over_redq_min"] = best("reference") / best("redq")
            row["bmm_head_over_redq_rounds"] = isa.paired_ratio([t[0] for t in times["redq_bmm_head"]],
                                                                [t[0] for t in times["redq"]])
            fp32 = [n for n in learning if n.startswith("redq") and "bf16" not in n]
            row["best_fp32_variant"] = min(fp32, key=best)
            ours = learning["redq"][0]
            flops = roofline.count_flops(lambda: ours.update(replay, 0))
            flops = {k: v / 20 for k, v in flops.items()}  # per gradient update
            ops = {"redq": roofline.op_count(lambda: ours.update(replay, 0)),
                   "near_empty": roofline.op_count(lambda: empty.update(replay, 0))}
            same_ops = ops["redq"] == ops["near_empty"]  # else its time bounds nothing
            fixed_s = fixed if same_ops else None
            gemm = roofline.gemm_rates(gemms(obs_dim, action_dim), repeats=3 if quick else 10)
            row["roofline"] = {"gemm": gemm, "ops_per_call": ops,
                               "fixed_s": [round(f, 6) for f in fixed] if same_ops else None,
                               "redq": roofline.limit(flops, [], gemm, best("redq"),
                                                      fixed_s=min(fixed) if same_ops else None)}
            if "official" in learning:
                off = learning["official"][0]
                off_flops = {k: v / 20 for k, v in roofline.count_flops(lambda: off.update(None, 0)).items()}
                row["roofline"]["official"] = roofline.limit(off_flops, [], gemm, best("official"))
            row["roofline"]["by_round"] = roofline.by_round(
                flops, rates, [t[0] for t in times["redq"]],
                official_s=[t[0] for t in times["official"]] if "official" in times else None, fixed_s=fixed_s)
            if progress is not None:
                progress(f"{shape} roofline by round", roofline.medians(row["roofline"]["by_round"]))
            row["profile_redq"] = roofline.profile_rows(lambda: ours.update(replay, 0))
        results["kernel_picks"].update({f"{shape}/{which}/{name}": isa.pick_row(p)
                                        for which, m in measured.items() for name, p in m.items()})
        results["shapes"][shape] = {"obs_dim": obs_dim, "action_dim": action_dim, **row}
    return {**results, **headline(results["shapes"]["hopper"])}


def headline(hopper: dict[str, Any]) -> dict[str, Any]:
    """The figures ``isa.summary`` reads, Hopper's; where the official update was not run its entry
    is the line that says why, and no figure of it is taken."""
    out = {"best_fp32_variant": hopper.get("best_fp32_variant")}
    for name in ("redq", "official"):
        if isinstance(hopper.get(name), dict):
            out[f"{name}_s_per_update_min"] = hopper[name]["s_per_update_min"]
    if "official_over_redq_rounds" in hopper:
        out["official_over_redq_rounds"] = hopper["official_over_redq_rounds"]
    return out


def run(rounds: int | None = None, min_updates: int | None = None, quick: bool = False, progress=None) -> dict:
    """Every learner on both shapes under this machine's own ISA and the AVX2 cap (a child
    process each, the tuned allocator and glibc's): 7 rounds of at least 40 updates, or under
    ``quick`` 2 of 20 and no compiled variant; ``rounds`` and ``min_updates``, where given, hold
    either way (``benchmarks.isa_check`` sizes a borrowed machine's run so)."""
    rounds = rounds if rounds is not None else (2 if quick else 7)
    min_updates = min_updates if min_updates is not None else (20 if quick else 40)
    kwargs = {"rounds": rounds, "min_updates": min_updates, "quick": quick}
    out: dict[str, Any] = {"isa": isa.measure_each(__name__, kwargs, ("tuned", "glibc"), progress)}
    out["summary"] = isa.summary(out["isa"], "redq")
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
