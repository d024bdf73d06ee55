"""What both diagnostics share: the shared runner's old-gym facade and an official snapshot on the
path, a no-op logger, the ci tier's 5-episode evaluation recorded, and the official loop
(experiments/train_redq_sac.py, unchanged) run at the redq ci-tier settings."""
import os
import sys

sys.path.insert(0, os.environ.get("SHARED_TOOLS", "/work/shared/tools") + "/official_loops/redq")  # gym.py, joblib.py
sys.path.insert(0, os.environ["REDQ_OFFICIAL"])  # an extracted snapshot of watchernyu/REDQ
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", ".."))  # this project
import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
from experiments import train_redq_sac as T  # noqa: E402
from redq.algos import core  # noqa: E402

returns = []


class Recorder:
    """The official EpochLogger's numpy handling breaks on modern numpy; nothing here reads it."""
    def __init__(self, **kw): pass
    def save_config(self, *a, **k): pass
    def store(self, **kw): pass
    def log_tabular(self, *a, **k): pass
    def dump_tabular(self, *a, **k): pass


def test_agent(agent, test_env, max_ep_len, logger, n_eval=1):
    rets = core.test_agent(agent, test_env, max_ep_len, logger, n_eval=5)
    returns.append(float(np.mean(rets)))
    return rets


def run_ci_tier(seed: int) -> float:
    """The official loop on InvertedPendulum-v5 for 1000 env steps, 500 random, N=10 M=2 G=5, batch
    64, 2x128, target entropy -act_dim; the return of its evaluation at 1000."""
    T.EpochLogger = Recorder
    T.test_agent = test_agent
    T.redq_sac("InvertedPendulum-v5", seed=seed, epochs=1, steps_per_epoch=1000, hidden_sizes=(128, 128),
               batch_size=64, start_steps=500, utd_ratio=5, num_Q=10, num_min=2, target_entropy="auto",
               policy_update_delay=20, evaluate_bias=False)
    return returns[-1]
