"""Diagnostic: the official REDQ loop (train_redq_sac.py and REDQSACAgent, unchanged) at the ci-tier
settings, with only the seeds of its random streams moved. Usage: SEED [VARIANT].

The official code seeds three Mersenne Twisters with the same integer (``seed_all``): torch's
(initial weights, policy noise), numpy's global one (batch indices, target subsets) and the
train env's action space (the random-phase actions), so the three read the same words. A
variant offsets some of them; any offset is just another seed of that stream:

- ``base``: as the official code does (the loop of ``_common.run_ci_tier``).
- ``act``: the action spaces' generators offset by 700000 (torch and numpy as official).
- ``torch``: torch's generator offset by 500000 (numpy and the action space as official).
- ``indep``: both offsets; the three streams differ.
- ``shift``: all three offset by 500000, so they are equal again, as the official code has them.

The env resets (gymnasium's own generator, seeded by SEED and SEED + 10000) are never moved.
Prints one JSON line with the return of the evaluation at 1000 env steps.
"""
import json
import sys

import numpy as np
import torch

from _common import run_ci_tier
import gym as facade  # noqa: E402  the shared runner's old-gym facade, put on the path by _common

TORCH_OFFSET = {"torch": 500000, "indep": 500000, "shift": 500000}
ACTION_OFFSET = {"act": 700000, "indep": 700000, "shift": 500000}
NUMPY_OFFSET = {"shift": 500000}


def offset_seeding(variant: str) -> None:
    """Wrap the three seeders the official ``seed_all`` calls so each adds its variant's offset."""
    if variant in TORCH_OFFSET:
        seed_torch, k = torch.manual_seed, TORCH_OFFSET[variant]
        torch.manual_seed = lambda s: seed_torch(int(s) + k)
    if variant in NUMPY_OFFSET:
        seed_numpy, k = np.random.seed, NUMPY_OFFSET[variant]
        np.random.seed = lambda s=None: seed_numpy(int(s) + k)
    if variant in ACTION_OFFSET:
        k = ACTION_OFFSET[variant]

        class OffsetState(np.random.RandomState):
            def seed(self, s=None):
                super().seed(int(s) + k)

        build = facade._Box.__init__

        def box_init(self, space):
            build(self, space)
            self.np_random = OffsetState(0)

        facade._Box.__init__ = box_init


if __name__ == "__main__":
    seed = int(sys.argv[1])
    variant = sys.argv[2] if len(sys.argv) > 2 else "base"
    if variant not in ("base", "act", "torch", "indep", "shift"):
        sys.exit(f"unknown variant {variant!r}: base, act, torch, indep or shift")
    offset_seeding(variant)
    print(json.dumps({"seed": seed, "variant": variant, "return": run_ci_tier(seed)}), flush=True)
