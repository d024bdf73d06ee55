"""RAD (Laskin et al. 2020) on the DMC pixel env: pixel SAC with K = M = 1 and RAD's augmentations.

Arms are config deltas in protocols/rad.toml; the agent and the trainer are DrQ's
(replications/drq.py), since RAD is DrQ with one augmentation per observation.
"""

from __future__ import annotations

import dataclasses

from replications.drq import PAPER as DRQ

PAPER = dataclasses.replace(DRQ, name="rad")
