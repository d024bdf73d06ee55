"""The replications: one module per paper (its trainer builder and plan figures) beside its README.

``PAPERS`` is the one list of papers: the CLI's commands, the tests' parametrizations and
``.ci/tiers``' plan (``python -m replications``) all read it. A paper module defines a
:class:`harness.paper.Paper` named ``PAPER``; adding a paper is that module, its protocol file
(protocols/NAME.toml) and its README (replications/NAME.md), plus its name in ``NAMES``.

``NAMES`` costs nothing to import; ``PAPERS`` imports every paper module (and with them torch,
mujoco, ...) the first time it is read, so ``replicate --help``, ``list`` and ``PAPER --help``,
which need only the names and the protocol files, answer at once.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from harness.paper import Paper
    from harness.runner import RunSpec
    from harness.trainer import Trainer

NAMES: tuple[str, ...] = ("drqv2", "redq", "droq", "lidar", "drq", "rad")
"""Every paper, in the order per-commit CI runs them (the fast full tiers between the smoke runs)."""


def _papers() -> dict[str, "Paper"]:
    papers = globals().get("PAPERS")
    if papers is None:
        papers = {name: importlib.import_module(f"replications.{name}").PAPER for name in NAMES}
        globals()["PAPERS"] = papers  # later reads find the attribute itself (and tests' setitem sticks)
    return papers


def __getattr__(name: str):
    """``PAPERS``, built on first use (PEP 562): the paper modules are imported only then."""
    if name == "PAPERS":
        return _papers()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def build_trainer(spec: "RunSpec") -> "Trainer":
    """The trainer of one run, by its paper (what ``harness.sweep.execute_one`` is given)."""
    return _papers()[spec.paper].build_trainer(spec)


def ci_plan() -> str:
    """``.ci/tiers``' default plan: one ``NAME:full`` or ``NAME:smoke:BUDGET`` item per paper."""
    return " ".join(p.ci_plan for p in _papers().values())
