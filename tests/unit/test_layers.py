"""The packages import only downward, with no import cycle (docs/ARCHITECTURE.md, "Code map").

Every import counts, also one inside a function: a lazy import that dodged a
cycle would close the cycle here. The layers, top (imported by all below) first;
two packages of one layer may not import each other.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = (
    ("common", "common.errors"),
    ("common.kernels",),
    ("common.model",),
    ("common.contract",),
    ("common.net", "common.recording"),
    ("common.runtime",),
    ("common.campaign",),
    ("mts",),  # the public API (mts.policy, mts.env)
    ("common.bench",),  # mts bench steps the env
    ("common.cli",),
    ("server", "searcher", "target"),  # the roles, on top: nothing in common imports them
)
PACKAGES = ("common", "server", "searcher", "target", "mts")
GONE = ("common.transport", "common.launcher", "common.commands", "common.commands._shared", "common.policies",
        "common.config", "common.trace", "common.agents", "common.compiled", "common.campaign.campaign")


def modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports_of(path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules ``path`` imports (``from a import b`` is module ``a.b`` when that is one)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{alias.name}" if f"{node.module}.{alias.name}" in known else node.module
                     for alias in node.names]
        else:
            continue
        out.update(n for n in names if n.split(".")[0] in PACKAGES)
    return out


def layer_of(module: str) -> tuple[int, str]:
    """(rank, package) of the longest layer prefix of ``module``."""
    best = None
    for rank, packages in enumerate(LAYERS):
        for package in packages:
            if (module == package or module.startswith(package + ".")) and (best is None or len(package) > len(best[1])):
                best = (rank, package)
    assert best is not None, f"{module} is in no layer"
    return best


GRAPH = {name: imports_of(path, modules()) for name, path in modules().items()}


def test_the_graph_is_read():
    assert "common.model.agents" in GRAPH["common.model.sim"]
    assert "common.runtime.role" in GRAPH["server.main"]


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_go_only_downward(module):
    rank, package = layer_of(module)
    for dep in sorted(GRAPH[module]):
        dep_rank, dep_package = layer_of(dep)
        assert dep_rank < rank or dep_package == package or (package == "common" and dep_rank == 0), (
            f"{module} (layer {rank}, {package}) imports {dep} (layer {dep_rank}, {dep_package})")


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return path[path.index(dep):] + [dep]
            if dep not in state and (found := visit(dep)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_cycle():
    cycle = find_cycle(GRAPH)
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_finder_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.parametrize("module", GONE)
def test_no_shim_is_left_where_a_module_was(module):
    parent = module.rpartition(".")[0]
    gone = importlib.util.find_spec(parent) is None or importlib.util.find_spec(module) is None
    assert gone, f"{module} still exists"
