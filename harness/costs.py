"""A run's cost figures for done.json (the trainers whose paper sets ``Paper.report_cost``): where
the wall time went, the parameter counts and the peak memory, which the report tabulates beside
the returns (DroQ's point: sample efficiency costs compute)."""

from __future__ import annotations

import resource
import sys
from typing import Any

from agents.networks import count_parameters


def cost_figures(trainer, agent) -> dict[str, Any]:
    """Seconds by part with updates per second and the updates' share, the actor's, critics' and
    temperature's parameters (SAC's family), and this process's peak RSS since it started."""
    c = dict(trainer.cost)
    timed = sum(v for k, v in c.items() if k.endswith("_s"))
    c["updates_per_s"] = trainer.updates / c["update_s"] if c.get("update_s") else 0.0
    c["update_share"] = c["update_s"] / timed if timed else 0.0
    # ru_maxrss is KiB on Linux, bytes on macOS.
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * (1 if sys.platform == "darwin" else 1024)
    return {
        "cost": c,
        "parameters": {"actor": count_parameters(agent.actor), "critic": count_parameters(agent.critic),
                       "temperature": 1, "total": count_parameters(agent.actor, agent.critic) + 1},
        "peak_rss_bytes": int(rss),
    }
