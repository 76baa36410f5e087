"""The import graph of gala_core: layered (nothing imports upward) and without cycles.

Layers, bottom up: ``errors``; the utilities (``config``, ``embeddings``, ``provenance``), and
over them ``params`` (composing ``conf/``) and ``scratch``; ``data``; the paper's steps and the shared scoring (``scene``,
``tricl``, ``evaluation``: none imports another); ``planning`` (Step 3 decodes through the
simulator); ``benchmarks`` (what is specific to one benchmark, above everything it uses);
``pipeline`` (the stage functions); ``cli``. Every import counts, lazy ones inside functions too.
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.support.paths import REPO_ROOT

LAYERS = [("errors",), ("config", "embeddings", "provenance"), ("params", "scratch"), ("data",),
          ("scene", "tricl", "evaluation"), ("planning",), ("benchmarks",), ("pipeline",),
          ("cli",)]
RANK = {group: i for i, groups in enumerate(LAYERS) for group in groups}


def _module(path: Path) -> str:
    parts = path.relative_to(REPO_ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _group(module: str) -> str:
    return module.split(".")[1] if "." in module else ""


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("gala_core.")}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.startswith("gala_core."):
            found.add(node.module)
    return found


def _graph() -> dict[str, set[str]]:
    files = sorted((REPO_ROOT / "gala_core").rglob("*.py"))
    modules = {_module(p) for p in files}

    def resolve(name: str) -> str:  # `from gala_core.data import schema` names a package
        return name if name in modules else name.rsplit(".", 1)[0]

    return {_module(p): {resolve(m) for m in _imports(p)} for p in files}


def test_every_group_has_a_layer():
    groups = {_group(m) for m in _graph()} - {""}
    assert groups and groups <= set(RANK), sorted(groups - set(RANK))


def violations(graph: dict[str, set[str]]) -> tuple[list[str], int]:
    """(the edges that go up or across a layer, the number of cross-group edges checked)."""
    bad, edges = [], 0
    for module, imported in graph.items():
        for target in imported:
            src, dst = _group(module), _group(target)
            if src == dst or "" in (src, dst):
                continue
            edges += 1
            if RANK[dst] >= RANK[src]:
                bad.append(f"{module} -> {target}")
    return sorted(bad), edges


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle of ``graph`` (empty when there is none)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> list[str]:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [node, nxt] if nxt in path else [node, nxt]
            if state.get(nxt) is None and (found := visit(nxt, path + [node])):
                return found
        state[node] = 2
        return []

    for node in sorted(graph):
        if state.get(node) is None and (found := visit(node, [])):
            return found
    return []


def test_nothing_imports_upward_or_across_a_layer():
    bad, edges = violations(_graph())
    assert edges > 100  # the graph was read
    assert not bad, "imports that go up or across a layer:\n" + "\n".join(bad)


def test_the_module_graph_has_no_cycle():
    graph = _graph()
    assert len(graph) > 50
    assert not find_cycle(graph), " -> ".join(find_cycle(graph))


def test_the_checks_find_an_upward_import_and_a_cycle():
    graph = {"gala_core.evaluation.a": {"gala_core.pipeline.b", "gala_core.data.c"},
             "gala_core.scene.d": {"gala_core.tricl.e"}, "gala_core.data.c": set()}
    assert violations(graph)[0] == ["gala_core.evaluation.a -> gala_core.pipeline.b",
                                    "gala_core.scene.d -> gala_core.tricl.e"]
    ring = {"gala_core.data.a": {"gala_core.data.b"}, "gala_core.data.b": {"gala_core.data.a"}}
    assert find_cycle(ring) == ["gala_core.data.a", "gala_core.data.b", "gala_core.data.a"]
