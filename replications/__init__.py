"""The replications: one module per paper (the :class:`harness.paper.Paper` it declares) beside its README.

``PAPERS`` is the one list of papers: the CLI's commands, the tests' parametrizations and
``.ci/tiers``' plan (``python -m replications``) all read it. A paper is found, not listed: a
module ``replications/NAME.py`` that defines ``PAPER`` beside a protocol ``protocols/NAME.toml``,
with its README ``replications/NAME.md`` and its reference page NAME.md in docs/references/; or
the same four files side by side in a folder named by ``$REPLICATE_PAPERS_PATH``
(``protocols.paper_dirs``), whose modules import as ``replications.NAME`` (so a pool worker or a
Slurm task, which inherits the variable, imports them the same way).

``NAMES`` costs nothing to import (file names only); ``PAPERS`` imports every paper module (and
with them torch, mujoco, ...) the first time it is read, so ``replicate --help``, ``list`` and
``PAPER --help``, which need only the names and the protocol files, answer at once.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING

import protocols

if TYPE_CHECKING:
    from harness.paper import Paper
    from harness.runner import RunSpec
    from harness.trainer import Trainer

CI_ORDER: tuple[str, ...] = ("drqv2", "redq", "droq", "lidar", "drq", "rad")
"""The order per-commit CI runs the shipped papers in (the fast full tiers between the smoke runs);
a paper not named here runs after them, by name."""


def _discover() -> tuple[str, ...]:
    """Every paper's name: each module beside a protocol of its name, here and in the paper folders."""
    found = {p.stem for p in Path(__file__).parent.glob("*.py")
             if not p.stem.startswith("_") and (protocols.PROTOCOL_DIR / f"{p.stem}.toml").is_file()}
    for d in protocols.paper_dirs():
        if str(d) not in __path__:
            __path__.append(str(d))
        found |= {p.stem for p in d.glob("*.py") if not p.stem.startswith("_") and (d / f"{p.stem}.toml").is_file()}
    return tuple(n for n in CI_ORDER if n in found) + tuple(sorted(found - set(CI_ORDER)))


NAMES: tuple[str, ...] = _discover()
"""Every paper, in the order per-commit CI runs them (CI_ORDER, then the others by name)."""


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
