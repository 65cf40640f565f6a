"""No module of ``btfstore`` is part of an import cycle (imports inside functions included).

The graph is read from the source with :mod:`ast`: an edge ``a -> b`` for every import in
``a`` of module ``b`` (``from pkg import name`` counts ``pkg.name`` where that is a module,
else ``pkg``); a cycle is a strongly connected component of more than one module.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return "cgstore." + ".".join(parts)


def import_graph(root: Path, sources: dict[str, str] | None = None) -> dict[str, set[str]]:
    """``{module: modules of the same tree it imports}`` for the package folder ``root``.

    ``sources`` (``{relative path: text}``) replaces reading the folder (for the probe test).
    """
    files = sources or {
        str(p.relative_to(root)): p.read_text(encoding="utf-8") for p in root.rglob("*.py")
    }
    names = {_module_name(root / rel, root): (rel, text) for rel, text in files.items()}
    graph: dict[str, set[str]] = {}
    for module, (rel, text) in names.items():
        is_init = rel.endswith("__init__.py")
        package = module if is_init else module.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(text, rel)):
            if isinstance(node, ast.Import):
                candidates = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    stem = ".".join(base + ([node.module] if node.module else []))
                else:
                    stem = node.module or ""
                candidates = [f"{stem}.{a.name}" for a in node.names] + [stem]
            else:
                continue
            for c in candidates:
                # the longest prefix that is a module of this tree
                parts = c.split(".")
                while parts and ".".join(parts) not in names:
                    parts.pop()
                if parts:
                    targets.add(".".join(parts))
                    if isinstance(node, ast.ImportFrom):
                        break  # `from pkg import mod`: the module, not also its package
        targets.discard(module)
        graph[module] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_no_btfstore_module_is_part_of_an_import_cycle():
    graph = import_graph(ROOT / "btfstore")
    assert "cgstore.btfstore.factorize.matrix" in graph  # the walk found the sub-packages
    assert "cgstore.btfstore.factorize.block_cache" in graph["cgstore.btfstore.factorize.matrix"]
    assert cycles(graph) == []


def test_the_cycle_checker_finds_cycles_through_function_level_imports():
    sources = {
        "__init__.py": "",
        "sub/__init__.py": "",
        "sub/a.py": "from .b import f\n",
        "sub/b.py": "def f():\n    from cgstore.btfstore.sub import c\n",
        "sub/c.py": "from . import a\n",
        "d.py": "from .sub import a\n",
    }
    graph = import_graph(ROOT / "btfstore", sources)
    assert graph["cgstore.btfstore.d"] == {"cgstore.btfstore.sub.a"}
    assert cycles(graph) == [
        ["cgstore.btfstore.sub.a", "cgstore.btfstore.sub.b", "cgstore.btfstore.sub.c"]
    ]
