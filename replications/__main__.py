"""``python -m replications``: the papers' per-commit CI plan, one item per paper (``.ci/tiers``)."""

from replications import ci_plan

print(ci_plan())
