"""The official REDQ training loop (watchernyu/REDQ experiments/train_redq_sac.py, unchanged) at the
project's redq ci-tier settings: InvertedPendulum-v5, 1000 env steps, 500 random, N=10 M=2 G=5,
batch 64, 2x128, target entropy -act_dim. Evaluation as the ci tier: 5 deterministic episodes at
1000 steps (the official test_agent with n_eval=5). The logger is replaced by a recorder (the
official EpochLogger's numpy handling breaks on modern numpy when start_steps falls in epoch 0).
Usage: REDQ_OFFICIAL=DIR python learn_official.py SEED  -> prints one JSON line {"seed": S, "return": R}.
"""
import json, os, sys
HERE = os.environ.get("SHARED_TOOLS", "/work/shared/tools") + "/official_loops/redq"
sys.path.insert(0, HERE)                           # gym.py (old-gym facade over gymnasium), joblib.py (stub)
sys.path.insert(0, os.environ["REDQ_OFFICIAL"])    # an extracted snapshot of watchernyu/REDQ
import numpy as np
import torch
torch.set_num_threads(1)
from experiments import train_redq_sac as T   # noqa: E402
from redq.algos import core                    # noqa: E402

returns = []

class Recorder:
    def __init__(self, **kw): pass
    def save_config(self, *a, **k): pass
    def store(self, **kw): pass
    def log_tabular(self, *a, **k): pass
    def dump_tabular(self, *a, **k): pass

def test_agent(agent, test_env, max_ep_len, logger, n_eval=1):
    rets = core.test_agent(agent, test_env, max_ep_len, logger, n_eval=5)
    returns.append(float(np.mean(rets)))
    return rets

from redq.algos.redq_sac import REDQSACAgent
_train = REDQSACAgent.train
def train(self, logger):
    _train(self, logger)
    if self.replay_buffer.size == int(os.environ["DUMP_AT"]):
        torch.save({"policy": self.policy_net.state_dict(), "q": [q.state_dict() for q in self.q_net_list],
                    "log_alpha": self.log_alpha.detach().clone()}, os.environ["DUMP_TO"]); sys.exit(0)
REDQSACAgent.train = train
T.EpochLogger = Recorder
T.test_agent = test_agent
seed = int(sys.argv[1])
T.redq_sac("InvertedPendulum-v5", seed=seed, epochs=1, steps_per_epoch=1000, hidden_sizes=(128, 128),
           batch_size=64, start_steps=500, utd_ratio=5, num_Q=10, num_min=2, target_entropy="auto",
           policy_update_delay=20, evaluate_bias=False)
print(json.dumps({"seed": seed, "return": returns[-1]}))
