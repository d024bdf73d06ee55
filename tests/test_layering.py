"""The dependency rule, read from the source with ast (every import, function-local ones too):

    agents, envs, protocols   <- harness <- replications <- replicate
                  reports, benchmarks (beside harness: never the replications or the CLI)

A package imports only packages to its left; the module graph has no cycle, so no function-local
import can be hiding one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "envs", "protocols", "harness", "reports", "benchmarks", "replications", "replicate")
FORBIDDEN = {
    "agents": {"harness", "replications", "replicate", "reports", "benchmarks", "envs", "protocols"},
    "envs": {"harness", "replications", "replicate", "reports", "benchmarks", "agents", "protocols"},
    "protocols": {"harness", "replications", "replicate", "reports", "benchmarks", "agents", "envs"},
    "harness": {"replications", "replicate", "reports", "benchmarks"},
    "reports": {"replications", "replicate", "benchmarks"},
    "benchmarks": {"replications", "replicate"},
    "replications": {"replicate", "reports", "benchmarks"},
    "replicate": set(),
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The first-party module an imported name lives in (``a.b.c`` -> ``a.b`` if c is not a module)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def imports(module: str) -> set[str]:
    """First-party modules ``module`` imports anywhere in its body."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                base = ".".join(up[: len(up) - node.level + 1] + ([base] if base else []))
            # ``from pkg import mod`` imports the submodule; ``from mod import name`` the module
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        for n in names:
            target = _resolve(n)
            if target is not None and target != module:
                out.add(target)
    return out


GRAPH = {m: imports(m) for m in MODULES}


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_imports_only_what_sits_below_it(package):
    bad = sorted(f"{m} imports {t}" for m, ts in GRAPH.items() if m.split(".")[0] == package
                 for t in ts if t.split(".")[0] in FORBIDDEN[package])
    assert not bad, bad


def test_the_module_graph_has_no_cycle():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(GRAPH[m]):
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


def test_the_graph_sees_function_local_imports():
    """The rule above would be blind to a cycle hidden in a function body if the walk missed them."""
    assert "envs.gl" in GRAPH["harness.runner"]  # imported inside write_manifest
