"""Diagnostic: the official REDQ loop and agent at the redq ci-tier settings, saving the
official agent's networks once the replay holds DUMP_AT transitions (to DUMP_TO), for cmp.py.
Usage: REDQ_OFFICIAL=DIR DUMP_AT=N DUMP_TO=FILE python learn_official_dump.py SEED."""
import json
import os
import sys

import torch
from _common import run_ci_tier

from redq.algos.redq_sac import REDQSACAgent
_train = REDQSACAgent.train
def train(self, logger):
    _train(self, logger)
    if self.replay_buffer.size == int(os.environ["DUMP_AT"]):
        torch.save({"policy": self.policy_net.state_dict(), "q": [q.state_dict() for q in self.q_net_list],
                    "log_alpha": self.log_alpha.detach().clone()}, os.environ["DUMP_TO"]); sys.exit(0)
REDQSACAgent.train = train
seed = int(sys.argv[1])
print(json.dumps({"seed": seed, "return": run_ci_tier(seed)}))
