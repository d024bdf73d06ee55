"""Diagnostic: the official REDQ loop (train_redq_sac.py, unchanged, via the shared
runner's facade) driving OUR SACAgent and Replay instead of REDQSACAgent. Usage: SEED."""
import json, os, sys
import numpy as np
import torch
from _common import T, core, run_ci_tier
from agents.sac import SACAgent, SACConfig
from agents.replay import Replay, ReplayConfig

SEED = int(sys.argv[1])

class OurAgent:
    def __init__(self, env_name, obs_dim, act_dim, act_limit, device, hidden_sizes, replay_size, batch_size,
                 lr, gamma, polyak, alpha, auto_alpha, target_entropy, start_steps, delay_update_steps,
                 utd_ratio, num_Q, num_min, q_target_mode, policy_update_delay):
        if os.environ.get("OFFICIAL_INIT") == "1":
            from redq.algos.redq_sac import REDQSACAgent
            self._off = REDQSACAgent(env_name, obs_dim, act_dim, act_limit, device, hidden_sizes, replay_size, batch_size,
                               lr, gamma, polyak, alpha, auto_alpha, target_entropy, start_steps, delay_update_steps,
                               utd_ratio, num_Q, num_min, q_target_mode, policy_update_delay)
            _state = torch.get_rng_state()
        cfg = SACConfig(num_critics=num_Q, num_min=num_min, utd=utd_ratio, policy_loss="mean", batch_size=batch_size,
                        lr=lr, hidden=hidden_sizes[0], depth=len(hidden_sizes), polyak=polyak, init_temperature=1.0)
        self.limit = act_limit
        self.agent = SACAgent(obs_dim, act_dim, cfg, seed=SEED, action_bounds=(np.full(act_dim, -act_limit), np.full(act_dim, act_limit)))
        if os.environ.get("OFFICIAL_INIT") == "1":
            torch.set_rng_state(_state)
        self.replay = Replay(ReplayConfig(capacity=4000, obs_shape=(obs_dim,), action_dim=act_dim), SEED + 7)
        self.start_steps, self.size, self.t = start_steps, 0, 0
        if os.environ.get("OFFICIAL_INIT") == "1":  # build the official agent (the same torch draws) and copy its weights
            from redq.algos.redq_sac import REDQSACAgent
            off = self._off
            a = self.agent
            with torch.no_grad():
                pn = off.policy_net
                a.actor.trunk[0].weight.copy_(pn.hidden_layers[0].weight); a.actor.trunk[0].bias.copy_(pn.hidden_layers[0].bias)
                a.actor.trunk[2].weight.copy_(pn.hidden_layers[1].weight); a.actor.trunk[2].bias.copy_(pn.hidden_layers[1].bias)
                a.actor.head.weight.copy_(torch.cat([pn.last_fc_layer.weight, pn.last_fc_log_std.weight]))
                a.actor.head.bias.copy_(torch.cat([pn.last_fc_layer.bias, pn.last_fc_log_std.bias]))
                for ens in (a.critic, a.critic_target):
                    for e, q in enumerate(off.q_net_list):
                        layers = list(q.hidden_layers) + [q.last_fc_layer]
                        for lin, l in zip(ens.linears, layers):
                            lin.weight[e].copy_(l.weight.T); lin.bias[e, 0].copy_(l.bias)
        self.open_obs = None
        self.buf = core.ReplayBuffer(obs_dim=obs_dim, act_dim=act_dim, size=replay_size)
        buf, g = self.buf, gamma
        from agents.types import Batch
        class Sampler:  # the official ReplayBuffer.sample_batch: np.random.randint(0, size, batch), global RNG
            def sample(self, batch_size):
                b = buf.sample_batch(batch_size)
                return Batch(torch.as_tensor(b["obs1"]), torch.as_tensor(b["acts"]), torch.as_tensor(b["rews"])[:, None],
                             (g * (1 - torch.as_tensor(b["done"])))[:, None], torch.as_tensor(b["obs2"]))
        self.sampler = Sampler()
        if os.environ.get("GLOBAL_TORCH_RNG") == "1":  # policy noise and subsets from the global torch RNG, as the official code draws them
            a = self.agent
            a.update_gen = a.act_gen = torch.default_generator
            a.critic.generator = a.critic_target.generator = torch.default_generator
    def get_exploration_action(self, obs, env):
        if self.size > self.start_steps:
            return self.agent.act(np.asarray(obs, np.float32), self.t, eval_mode=False) * self.limit
        return env.action_space.sample()
    def get_test_action(self, obs):
        return self.agent.act(np.asarray(obs, np.float32), self.t, eval_mode=True) * self.limit
    def store_data(self, o, a, r, o2, d):
        if not self.replay._open:
            self.replay.start_episode(np.asarray(o, np.float32))
        self.replay.add(np.asarray(a, np.float32) / self.limit, r, np.asarray(o2, np.float32), bool(d), False)
        self.buf.store(o, np.asarray(a, np.float32) / self.limit, r, o2, d)
        self.size += 1
        self.t += 1
    def train(self, logger):
        if self.size > self.start_steps:
            self.agent.update(self.sampler if os.environ.get("OFFICIAL_SAMPLER") == "1" else self.replay, self.t - 1)
            if os.environ.get("DUMP_AT") and self.t == int(os.environ["DUMP_AT"]):
                torch.save({"actor": self.agent.actor.state_dict(), "critic": self.agent.critic.state_dict(),
                            "log_alpha": self.agent.log_alpha.detach().clone()}, os.environ["DUMP_TO"]); sys.exit(0)

if os.environ.get("NUMPY_SUBSETS") == "1":  # target subsets as np.random.choice(N, M, replace=False) draws them: permutation(N)[:M]
    _randperm = torch.randperm
    torch.randperm = lambda n, generator=None, device=None: torch.as_tensor(np.random.permutation(n))
T.REDQSACAgent = OurAgent
print(json.dumps({"seed": SEED, "return": run_ci_tier(SEED)}))
